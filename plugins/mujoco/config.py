"""Configuration schema of the MuJoCo backend (``backend=mujoco``).

Only simulator settings live here: solver/integration numerics, the virtual parts of the
model that have no physical counterpart (spool slider mass, wire reserve length, the jig
height) and the sensor models. Every physical number of the robot is in
``conf/robot/ramiel.yaml`` (:class:`ramiel_lab.schemas.RobotConfig`). Units are in the
field names.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ramiel_lab.schemas import BackendConfig


@dataclass
class MujocoBackendConfig(BackendConfig):
    name: str = "mujoco"

    # ---- numerics ---------------------------------------------------------------------
    physics_rate_hz: float = 2000.0  # MuJoCo timestep = 1 / physics_rate_hz
    integrator: str = "implicitfast"  # euler | implicit | implicitfast (mj_step1/2 split)
    solver_iterations: int = 100
    solver_tolerance: float = 1e-8
    check_warnings: bool = True  # any MuJoCo warning (bad qacc, contact overflow, ...) -> fault

    # ---- virtual model parts (no physical counterpart) -------------------------------
    spool_mass_kg: float = 1e-5  # mass of each spool slider body (the rotor is the armature)
    wire_reserve_m: float = 0.1  # L_ref = max path over the joint range + this reserve
    spool_min_m: float = -1.35  # spool slider lower end stop (> -D0, keeps the segment D0+s)
    spool_max_m: float = 1000.0  # spool slider upper end stop (effectively none)

    # ---- start pose ---------------------------------------------------------------------
    start_pose: str = "seated"  # seated: on the landing legs, leg resting on its foot
    settle_time_s: float = 1.0  # physics time to let the seated robot come to rest
    # jig (calibration): gimbal-centre height while the jig holds the robot in the air
    jig_height_m: float = 1.5
    jig_solref: list[float] = field(default_factory=lambda: [0.002, 1.0])
    jig_solimp: list[float] = field(default_factory=lambda: [0.95, 0.99, 0.001, 0.5, 2.0])
    # the sensor models and the plant's deviations: ramiel_lab.schemas.PlantConfig (plant=)
