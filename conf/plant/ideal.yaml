# The nominal robot as the plant (the default): no losses, no disturbances, and the
# robot's own sensors only, honestly modelled (quantised encoders, noisy currents, the IMU,
# the T265 at 200 Hz). Schema and field docs: ramiel_lab.schemas.PlantConfig.
defaults:
  - base_plant
  - _self_

name: ideal
command_delay_ticks: 1           # the CAN round trip: one control period
sensors:
  encoder_quantise: true
  encoder_speed_noise_mps: 0.0005
  current_noise_a: 0.05
  imu_rate_hz: 1000.0
  imu_acc_noise_std_mps2: 0.05
  imu_gyro_noise_std_radps: 0.003
  t265_rate_hz: 200.0            # T265 pose/velocity output rate
  t265_latency_s: 0.0
  t265_pos_noise_std_m: 0.001
  t265_vel_noise_std_mps: 0.01
