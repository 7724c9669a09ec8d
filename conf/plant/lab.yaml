# The lab's RAMIEL as the paper reports it: transit-point friction, a compliant rope,
# the power cable hung from 2 m, sensor biases, latency and drift. The loss and
# disturbance parameters are a FIT (analysis/fit_lab_plant.py, result in docs/plant.md),
# not guesses; the sensor parameters are data-sheet values (sources in docs/plant.md).
defaults:
  - base_plant
  - _self_

name: lab
command_delay_ticks: 1
sensors:
  encoder_quantise: true
  encoder_speed_noise_mps: 0.0005
  current_noise_a: 0.1
  imu_rate_hz: 1000.0
  imu_acc_noise_std_mps2: 0.05
  imu_gyro_noise_std_radps: 0.003
  imu_acc_bias_std_mps2: 0.05
  imu_gyro_bias_std_radps: 0.005
  t265_rate_hz: 200.0
  t265_latency_s: 0.01
  t265_pos_noise_std_m: 0.002
  t265_vel_noise_std_mps: 0.02
  t265_vel_bias_std_mps: 0.01
  t265_pos_drift_mps_per_sqrt_s: 0.002
# ---- losses and disturbances (plugins/mujoco/plant.py; sources in docs/plant.md) ----
# Transit-point friction, capstan + viscous: the paper (Sec. V-A) blames it for jumping
# 0.3-0.4 m short of the command. mu is a FIT parameter (analysis/fit_lab_plant.py).
transit_friction:
  enabled: true
  mu: 0.15
  wrap_angle_rad: 1.5708         # a quarter turn around the transit bearing (not published)
  viscous_ns_per_m: 0.0
  coulomb_n: 0.0
  smooth_speed_mps: 0.01
# Table I: ~1 % elongation at 230 N (stiffness EA/L of the rope's current free length)
rope:
  compliance_enabled: true
  elongation_at_max_tension: 0.01
  damping_ratio: 0.5
# The power cable hung from 2 m (Sec. V-B: blamed for pushing the robot over). Offset and
# swing are drawn per trial from the trial rng: trials differ by seed. FIT parameters.
tether:
  enabled: true
  anchor_m: [0.0, 0.0, 2.0]
  length_m: 1.7                  # seated, the cable hangs ~15 cm slack
  stiffness_n_per_m: 300.0
  damping_ns_per_m: 10.0
  mass_kg_per_m: 0.15
  attach_body_m: [0.0, 0.0, 0.1]
  anchor_offset_std_m: 0.2
  swing_force_std_n: 0.1
