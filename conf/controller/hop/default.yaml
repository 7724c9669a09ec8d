# Gains of the hopping controller (paper Sec. IV; DESIGN.md §2), every backend.
# Schema and the meaning of every key: ramiel_lab.control.schemas.HopGains (laws: hopping.py).
# Units are in the key names.
defaults:
  - base_hop
  - _self_

# ---- phase detection: estimated slide against x0 (the paper's rule) ----
x0_m: 0.72                  # slide held in flight; lift-off at x0 - threshold
phase_threshold_m: 0.02     # lift-off
touchdown_threshold_m: 0.01
min_flight_s: 0.06
min_stance_s: 0.03
liftoff_min_speed_mps: 0.3
# ---- stance: body level, F_F + energy shaping ----
kp_att_nm_per_rad: 60.0
kd_att_nms_per_rad: 10.0
ff_force_n: 450.0
k_energy: 8.0
energy_adapt_gain: 1.5       # hop-to-hop energy adaptation (hopping.py _adapt_energy; 0 = off)
energy_adapt_deadband: 0.1
energy_adapt_max_j: 150.0
f_slide_max_n: 2000.0
stance_min_force_n: 20.0
use_spool_mass: true
leg_pickup_compensation: true   # xd_des x M/m_B (DESIGN.md §5); controller/hop=paper turns it and use_spool_mass off
# ---- flight: hold x0, foot placement p0 = k v_H ----
kp_slide_n_per_m: 4000.0
kd_slide_ns_per_m: 150.0
kp_leg_nm_per_rad: 150.0
kd_leg_nms_per_rad: 6.0
k_foot_s: 0.12
k_vel_s: 0.08
k_pos_per_s: 1.0
v_des_max_mps: 0.2
max_foot_angle_rad: 0.35
# ---- start from seated: fixed-time push ----
align_time_s: 0.25
align_slide_force_n: -3.0
push_force_n: 450.0
push_time_s: 0.06
# ---- end: large D gain onto the landing legs ----
land_kd_ns_per_m: 3000.0
land_descent_mps: 1.0
land_min_force_n: 15.0
land_leg_hold_m: 0.1
land_level: true
seated_slide_tol_m: 0.06
seated_speed_mps: 0.05
seated_hold_s: 0.3
sit_time_s: 0.5
# (the seated slide and the stroke end come from the robot: conf/robot seated_slide_m,
#  geometry.slide_range_m)
# ---- end stop, wire-level slack take-up ----
endstop_guard_m: 0.08
endstop_k_n_per_m: 20000.0
k_wire_ns_per_m: 50.0
k_slack_per_s: 5.0
slack_close_max_mps: 0.3
slack_deadband_m: 0.003
wire_extra_max_n: 150.0
# ---- until failure (trial.until_failure=true only): the early-warning detector ----
# a failing hop seen coming (estimates only) ends the hopping with land-and-sit instead of
# limp; the hard limits (trial.tilt_limit_rad, trial.joint_margin_rad) still go limp
warn_speed_mps: 0.8         # flight: T265 horizontal speed above this ...
warn_joint_margin_rad: 0.15 # ... or a gimbal joint within this of its range ...
warn_tilt_rad: 0.5          # ... or the estimated body tilt above this ...
warn_persist_s: 0.02        # ... for this long
