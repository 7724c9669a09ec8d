"""State estimation: joint EKF from the wire encoders, body attitude from the IMU."""

from .attitude import (
                       AttitudeEstimator,
                       madgwick_imu_update,
                       quat_from_accel,
                       quat_from_roll_pitch,
                       roll_pitch_rad,
                       tilt_rad,
)
from .ekf import EstimatorConfig, JointEKF, measurement_model

__all__ = [
    "AttitudeEstimator",
    "EstimatorConfig",
    "JointEKF",
    "madgwick_imu_update",
    "measurement_model",
    "quat_from_accel",
    "quat_from_roll_pitch",
    "roll_pitch_rad",
    "tilt_rad",
]
