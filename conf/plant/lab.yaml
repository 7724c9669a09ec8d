# The lab's RAMIEL as the paper reports it: transit-point friction, a compliant rope,
# the power cable hung from 2 m, sensor biases, the T265's latency and drift. Each value below is
# marked FITTED (analysis/fit_lab_plant.py against the paper's Sec. V, its trials driven by
# the paper's energy shaping, controller/hop=paper; result and rerun command in
# docs/plant.md "Fit", every evaluated point in docs/fit/), DATA / DATA SHEET or ASSUMED.
defaults:
  - base_plant
  - _self_

name: lab
command_delay_ticks: 1           # ASSUMED: the CAN round trip, one control period
sensors:
  encoder_quantise: true          # ASSUMED (the encoders count; their resolution is the robot config's)
  encoder_speed_noise_mps: 0.0005 # ASSUMED (not published)
  current_noise_a: 0.1            # ASSUMED (not published; the drives' current sense)
  imu_rate_hz: 1000.0             # ASSUMED (the control rate; the IMU model is not published)
  imu_acc_noise_std_mps2: 0.05    # ASSUMED (a MEMS IMU's order of magnitude; model not published)
  imu_gyro_noise_std_radps: 0.003 # ASSUMED (same)
  imu_acc_bias_std_mps2: 0.05     # ASSUMED (same; per trial)
  imu_gyro_bias_std_radps: 0.005  # ASSUMED (same; per trial)
  t265_rate_hz: 200.0             # DATA SHEET (see below)
  # DATA SHEET / published: pose latency ~6 ms (realsenseai/librealsense#6840, measured
  # "generally stable, at around 6 ms"; Intel in #5439: not ~100 ms), at the fixed 200 Hz
  # pose rate (#4592). The pose is in the T265's odometry frame (origin: the seated start,
  # plugins/mujoco/sensors.py); the estimator adds the seated gimbal height back and
  # extrapolates the stamped pose to the tick (estimator.t265_origin_height_m).
  t265_latency_s: 0.006
  t265_pos_noise_std_m: 0.002     # ASSUMED (not published for this use)
  t265_vel_noise_std_mps: 0.02    # ASSUMED
  t265_vel_bias_std_mps: 0.01     # ASSUMED (per trial)
  t265_pos_drift_mps_per_sqrt_s: 0.002  # ASSUMED (visual-inertial odometry drifts; not published)
# ---- losses and disturbances (plugins/mujoco/plant.py; sources in docs/plant.md) ----
# Transit-point friction, capstan with a Stribeck coefficient mu(v) = mu + stribeck_mu
# exp(-(v/stribeck_speed)^2): the paper (Sec. V-A) blames it for jumping 0.3-0.4 m short.
# FITTED = analysis/fit_lab_plant.py stage A (bounded Nelder-Mead on both jumps' true
# rises under controller/hop=paper) then stage B (the hop counts): docs/fit/fit_points.csv
# point 24 (stage A's point 6, its third best; docs/plant.md "Fit")
transit_friction:
  enabled: true                  # (on/off switch)
  mu: 0.1333                     # FITTED (stage A, bounds 0-0.4): mu at speed
  wrap_angle_rad: 1.5708         # a quarter turn around the transit bearing (not published)
  viscous_ns_per_m: 0.0          # ASSUMED 0 (issue 14: viscous drag costs the 2 m jump most)
  coulomb_n: 0.0                 # ASSUMED 0 (> 8 N breaks the 0.5 N calibration, plant.md)
  smooth_speed_mps: 0.01         # ASSUMED (numerical smoothing of the slip direction)
  stribeck_mu: 0.2667            # FITTED (stage A, bounds 0-0.6): extra mu at rest
  stribeck_speed_mps: 0.6111     # FITTED (stage A, bounds 0.2-3 m/s): where the extra has fallen to 1/e
# DATA SHEET (Table I): ~1 % elongation at 230 N (stiffness EA/L of the current free length)
rope:
  compliance_enabled: true       # (on/off switch)
  elongation_at_max_tension: 0.01  # DATA SHEET (above)
  damping_ratio: 0.5             # ASSUMED (the rope's axial mode)
# The power cable hung from 2 m (Sec. V-B: blamed for pushing the robot over). Offset and
# swing are drawn per trial from the trial rng: trials differ by seed.
tether:
  enabled: true                  # (on/off switch)
  anchor_m: [0.0, 0.0, 2.0]      # DATA (paper Sec. V-B: hung from 2 m)
  length_m: 1.7                  # ASSUMED: seated, the cable hangs ~15 cm slack
  stiffness_n_per_m: 300.0       # ASSUMED (only acts taut: never while hopping)
  damping_ns_per_m: 10.0         # ASSUMED
  mass_kg_per_m: 0.15            # ASSUMED (a 70 V power pair)
  attach_body_m: [0.0, 0.0, 0.1] # ASSUMED
  anchor_offset_std_m: 0.2       # ASSUMED (where the cable hangs varies by trial)
  swing_force_std_n: 0.1         # ASSUMED (2 N fells stand and both jumps, plant.md)
  # the per-trial landing push of the earlier fit: off (replaced by the per-event one)
  contact_force_std_n: 0.0
  # The cable's contact per EVENT (every landing and the seated start push), drawn at the
  # event: impulse |N(0, std)| capped by what a 0.255 kg cable (1.7 m x 0.15 kg/m) can give
  contact_impulse_std_ns: 2.0    # FITTED at the search bound: stage B grid 0.45-2.0 N s over stage A's 3 best points; values >= 0.9 cannot be told apart (losses within 1 unit); at 2.0 ~62 % of contacts sit at the 1.0 N s cap (docs/plant.md §5)
  contact_impulse_max_ns: 1.0    # ASSUMED bound: 0.255 kg x (3 m/s relative speed) + 0.255 kg x g x 0.1 s
  contact_at_start: true         # DATA (Sec. V-B: the cable is there from the start; Table II has a 0)
  contact_start_impulse_max_ns: 0.25  # ASSUMED bound: the cable at rest, its weight over 0.1 s
  # ASSUMED (not measured; chosen, not searched, for about Table II's one 0 in 16): in 1
  # trial in 10 the slack cable lies draped over the seated robot; its start push then
  # lifts and drags it like a landing (bound contact_impulse_max_ns); a push > ~0.5 N s
  # leaves the start stance sideways and the robot never leaves the ground (docs/plant.md)
  contact_start_draped_prob: 0.1
  contact_duration_s: 0.1        # ASSUMED (about a stance)
  contact_min_air_s: 0.1         # ASSUMED (what counts as a landing: this long in the air …)
  contact_min_sink_mps: 0.5      # ASSUMED (… then meeting the floor this fast)
  # Two candidate structures for Table II's mode at 2, measured and NOT adopted (off; the
  # values below are the schema's defaults; docs/plant.md "Item 3, again"): the first
  # landing's own spread (the loop met at rest: bound still contact_impulse_max_ns), and
  # the cable lying against the seated robot, dragged up through the start stance
  # (ASSUMED bound if used: the weight of the lying part, 0.5 m x 0.15 kg/m x g = 0.74 N)
  contact_first_landing_std_ns: 0.0
  start_drag_force_std_n: 0.0
  start_drag_force_max_n: 0.5
