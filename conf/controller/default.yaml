# The controller (paper Sec. IV; DESIGN.md §2): one for every backend.
defaults:
  - base_controller
  - stand: default
  - hop: default
  - _self_

qp:
  solver: daqp              # hot path; "cvxpy" = cvxpy + Clarabel reference (slow)
  f_min_n: 5.0              # keep every wire taut
  f_max_n: ${robot.wire.max_tension_n}   # the wire/drive limit (one number: robot.wire); may only be lowered
  eq_tol: 1.0e-6
  fallback_weights: [1000.0, 1000.0, 1.0]   # infeasible tau: keep attitude over thrust
  fallback_reg: 1.0e-4
pretension_n: 5.0
pretension_s: 0.4
gyro_bias_s: 1.0             # seated, limp, still: the gyro's mean rate is its bias (trial=stand needs ~1e-4 rad/s)
stale_residual_m: 0.003
