# MuJoCo simulation of RAMIEL (the default backend). Schema and field docs:
# plugins/mujoco/config.py (MujocoBackendConfig). Physical parameters are NOT here: they
# are all in conf/robot/ramiel.yaml.
defaults:
  - base_mujoco
  - _self_

physics_rate_hz: 2000.0        # MuJoCo timestep 0.5 ms; integer multiple of control_rate_hz
integrator: implicitfast       # euler | implicit | implicitfast
start_pose: seated             # on the landing legs, foot resting on the floor, wires slack
settle_time_s: 1.0

# sensor models (noise from the trial rng, `seed`)
encoder_quantise: true         # robot.motor.encoder_counts_per_rev at the motor shaft
encoder_noise_m: 0.0            # quantisation (above) is the length error
encoder_speed_noise_mps: 0.0005 # speed from 1 kHz count differences (~1.5 mm/s steps)
imu_acc_noise_std_mps2: 0.05
imu_gyro_noise_std_radps: 0.003
t265_vel_noise_std_mps: 0.01
t265_latency_s: 0.0
