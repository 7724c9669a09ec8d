# The lab's RAMIEL as the paper reports it: transit-point friction, a compliant rope,
# the power cable hung from 2 m, sensor biases, the T265's latency and drift. Each value below is
# marked FITTED (analysis/fit_lab_plant.py against the paper's Sec. V; result and rerun
# command in docs/plant.md "Fit", output in docs/fit/), DATA SHEET or ASSUMED.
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
  # DATA SHEET / published: pose latency ~6 ms (realsenseai/librealsense#6840, measured
  # "generally stable, at around 6 ms"; Intel in #5439: not ~100 ms), at the fixed 200 Hz
  # pose rate (#4592). The pose is in the T265's odometry frame (origin: the seated start,
  # plugins/mujoco/sensors.py); the estimator adds the seated gimbal height back and
  # extrapolates the stamped pose to the tick (estimator.t265_origin_height_m).
  t265_latency_s: 0.006
  t265_pos_noise_std_m: 0.002
  t265_vel_noise_std_mps: 0.02
  t265_vel_bias_std_mps: 0.01
  t265_pos_drift_mps_per_sqrt_s: 0.002
# ---- losses and disturbances (plugins/mujoco/plant.py; sources in docs/plant.md) ----
# Transit-point friction, capstan + viscous: the paper (Sec. V-A) blames it for jumping
# 0.3-0.4 m short of the command.
transit_friction:
  enabled: true
  mu: 0.24                       # FITTED: 1 m jump (truth, the paper's motion capture) 0.73 m
  wrap_angle_rad: 1.5708         # a quarter turn around the transit bearing (not published)
  viscous_ns_per_m: 0.0          # FITTED at 0: not needed once the T265 lag is modelled
  coulomb_n: 0.0                 # ASSUMED 0 (> 8 N breaks the 0.5 N calibration, plant.md)
  smooth_speed_mps: 0.01         # ASSUMED (numerical smoothing of the slip direction)
# DATA SHEET (Table I): ~1 % elongation at 230 N (stiffness EA/L of the current free length)
rope:
  compliance_enabled: true
  elongation_at_max_tension: 0.01
  damping_ratio: 0.5
# The power cable hung from 2 m (Sec. V-B: blamed for pushing the robot over). Offset and
# swing are drawn per trial from the trial rng: trials differ by seed.
tether:
  enabled: true
  anchor_m: [0.0, 0.0, 2.0]      # DATA (paper Sec. V-B: hung from 2 m)
  length_m: 1.7                  # ASSUMED: seated, the cable hangs ~15 cm slack
  stiffness_n_per_m: 300.0       # ASSUMED (only acts taut: never while hopping)
  damping_ns_per_m: 10.0         # ASSUMED
  mass_kg_per_m: 0.15            # ASSUMED (a 70 V power pair)
  attach_body_m: [0.0, 0.0, 0.1] # ASSUMED
  anchor_offset_std_m: 0.2       # ASSUMED (where the cable hangs varies by trial)
  swing_force_std_n: 0.1         # ASSUMED (2 N fells stand and both jumps, plant.md)
  # FITTED (the 16-seed hop distribution): the cable's push at every landing, amplitude
  # |N(0, this)| per trial, away from the hanging point (see docs/plant.md: a lumped
  # disturbance, larger than a cable's weight alone explains)
  contact_force_std_n: 150.0
  contact_duration_s: 0.1        # ASSUMED (about a stance)
  contact_min_air_s: 0.1
  contact_min_sink_mps: 0.5
