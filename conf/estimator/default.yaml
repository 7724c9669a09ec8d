# Joint EKF (wire encoders → q, q̇) and Madgwick attitude filter (IMU → body quaternion).
# Schema: ramiel_lab.estimation.schemas.EstimatorConfig (DESIGN.md §2). Joint lists are
# (roll, pitch, slide); units per element are in the field names.
defaults:
  - base_estimator
  - _self_

implementation: fast                  # "fast" (tested equal to filterpy) or "filterpy"
# Random-walk process noise, Q = diag(sigma^2) dt: q̇ must follow hopping accelerations
process_noise_q_rad_rad_m_per_sqrt_s: [0.01, 0.01, 0.01]
process_noise_qd_radps_radps_mps_per_sqrt_s: [10.0, 10.0, 10.0]
wire_length_std_m: 2.0e-4             # quantisation 1.5e-6 m/count + stretch (~0.6 mm at 230 N) + calibration
wire_speed_std_mps: 0.02
touchdown_downweight_s: 0.1           # retracting wires (3-5) go slack at touchdown
downweight_factor: 1.0e4              # variance multiplier while weighted down (std x100)
slack_tension_threshold_n: 2.0        # measured tension below this flags a wire slack
initial_std_q_rad_rad_m: [0.05, 0.05, 0.02]
initial_std_qd_radps_radps_mps: [0.5, 0.5, 0.5]

attitude_implementation: lean         # "lean" (tested equal to ahrs' Madgwick.updateIMU) or "ahrs"
t265_origin_height_m: 0.336           # the T265's odometry origin: the seated gimbal height (schema: how measured)
t265_latency_s: 0.0                   # pose age beyond its stamp (the pose is extrapolated by its stamped age anyway)
madgwick_beta: 0.04                   # gradient step gain [1/s]
