# Standing on the one leg (trial=stand): gains of ramiel_lab.control.schemas.StandGains.
# Balance is an LQR on the reaction-wheel pendulum of each plane (see stand.py), computed
# at the trial's stand slide from conf/robot/ramiel.yaml; these are its weights.
defaults:
  - base_stand
  - _self_

# slide: PD on a minimum-jerk reference, body weight + m_B * xdd_ref fed forward
slide_kp_n_per_m: 4000.0
slide_kd_ns_per_m: 300.0
slide_ki_n_per_m_s: 0.0
slide_ff_ramp_s: 0.3
# LQR weights, x = [leg angle, body angle, leg rate, body rate, integral of joint angle]
lqr_q_leg_per_rad2: 300.0
lqr_q_body_per_rad2: 1000.0
lqr_q_leg_rate: 3.0
lqr_q_body_rate: 3.0
lqr_q_joint_integral: 300.0
lqr_r_per_nm2: 1.0
# seated (landing legs carry the body): PD that keeps the leg aligned with the body
joint_kp_nm_per_rad: 200.0
joint_kd_nms_per_rad: 10.0
max_attitude_torque_nm: 20.0
# Madgwick gain while balancing (the accelerometer reads the pendulum's sway as tilt);
# seated, estimator.madgwick_beta applies. 0: pure gyro from the seated level reference
# (fine in simulation, whose gyro has no bias; on the real robot an unestimated gyro bias
# drifts the attitude while standing: estimate the bias while seated first)
madgwick_beta_standing: 0.0
rate_filter_tc_s: 0.01          # low-pass on gyro and joint rates for the LQR
