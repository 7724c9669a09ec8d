"""Schema of the ``estimator`` config group (``conf/estimator/*.yaml``).

A leaf module: it imports nothing of ``ramiel_lab``, so the config layer
(:mod:`ramiel_lab.config`) can register it without importing the estimators.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class EstimatorConfig:
    """Settings of the joint EKF and the Madgwick attitude filter.

    Joint-indexed lists are ordered (roll, pitch, slide); their units are spelled out per
    element in the field name (``rad_rad_m`` = [rad, rad, m]).
    """

    # ---- joint EKF ------------------------------------------------------------------
    implementation: str = "fast"  # "fast" (tested equal to filterpy) or "filterpy"
    # Process noise as random walks, Q = diag(σ_q², σ_q̇²)·dt (independent of the rate):
    process_noise_q_rad_rad_m_per_sqrt_s: list[float] = field(
        default_factory=lambda: [0.01, 0.01, 0.01])
    process_noise_qd_radps_radps_mps_per_sqrt_s: list[float] = field(
        default_factory=lambda: [10.0, 10.0, 10.0])
    wire_length_std_m: float = 2.0e-4  # encoder quantisation, wire stretch, calibration
    wire_speed_std_mps: float = 0.02
    touchdown_downweight_s: float = 0.1  # retracting wires weighted down after touchdown
    downweight_factor: float = 1.0e4  # variance inflation of a down-weighted wire
    slack_tension_threshold_n: float = 2.0  # measured tension below this = slack wire
    initial_std_q_rad_rad_m: list[float] = field(default_factory=lambda: [0.05, 0.05, 0.02])
    initial_std_qd_radps_radps_mps: list[float] = field(
        default_factory=lambda: [0.5, 0.5, 0.5])
    # ---- the CoG the robot measures (T265 pose + joint estimate) ---------------------
    # The T265 reports its pose in its own odometry frame, from where it started tracking
    # (the robot seated, plugins/mujoco/sensors.py): world = that frame + the start-up
    # position of the gimbal centre, which the robot knows of itself — its seated gimbal
    # height (measured: 0.3357 m in the MuJoCo model, the landing legs' 0.346 m unloaded
    # geometry sunk by the torsion springs under the robot's weight; on the robot, a tape
    # measure). Horizontal: the start is x = y = 0.
    t265_origin_height_m: float = 0.336
    # The pose is brought forward to the tick by its velocity × its age (the tick's time
    # less the sample's stamp, SensorReading.t265_t_s: latency + the 200 Hz hold), plus
    # this extra delay the stamp does not contain (0: the T265 stamps its own frames).
    t265_latency_s: float = 0.0
    # ---- body attitude (Madgwick IMU filter) ----------------------------------------
    attitude_implementation: str = "lean"  # "lean" (tested equal to ahrs) or "ahrs"
    madgwick_beta: float = 0.04  # gradient-step gain [1/s] (ahrs' ``gain``)
