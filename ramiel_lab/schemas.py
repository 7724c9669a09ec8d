"""Core config schemas: the robot, the top level, the bases of trial and backend configs.

A leaf module (it imports nothing of ``ramiel_lab`` but the exception tree): everything
else reads its settings through these classes, so nothing here may depend on what uses
it. The estimator's and controller's schemas are the same kind of leaf in their own
packages (:mod:`ramiel_lab.estimation.schemas`, :mod:`ramiel_lab.control.schemas`);
:mod:`ramiel_lab.config` stores them all in Hydra's ConfigStore. YAML files in ``conf/``
inherit them through their defaults list (``- base_<name>``), so a mistyped key or a
wrong type fails while composing. Units are in the field names.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, TypeVar

from omegaconf import MISSING, DictConfig, OmegaConf

from .errors import ConfigError

# --------------------------------------------------------------------------- robot


@dataclass
class BodyConfig:
    mass_kg: float = MISSING  # body incl. motors, gimbal frame and landing legs
    inertia_kgm2: list[float] = MISSING  # diagonal, about the body CoM
    com_m: list[float] = MISSING  # CoM in the body frame (origin = gimbal centre)
    half_size_m: list[float] = MISSING  # visual/collision box half extents
    box_center_m: list[float] = MISSING
    imu_pos_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # IMU site, body frame


@dataclass
class GimbalConfig:
    roll_range_rad: list[float] = MISSING
    pitch_range_rad: list[float] = MISSING
    slide_range_m: list[float] = MISSING  # slide 0 = leg fully retracted
    hinge_damping_nms_per_rad: float = 0.0
    slide_damping_ns_per_m: float = 0.0
    slide_friction_n: float = 0.0  # Coulomb friction of the slide bearing
    ring_mass_kg: float = 1e-3  # the two gimbal rings, counted inside body.mass_kg
    ring_radius_m: float = 0.04  # ring size, only for the rings' (tiny) inertia


@dataclass
class LegConfig:
    mass_kg: float = MISSING
    inertia_kgm2: list[float] = MISSING  # diagonal, about the leg CoM
    com_z_m: float = MISSING  # along the leg axis, leg frame
    top_z_m: float = MISSING  # pipe top, leg frame (+z towards the body)
    foot_z_m: float = MISSING  # foot centre, leg frame
    pipe_half_width_m: float = 0.01
    foot_radius_m: float = 0.025
    foot_friction: float = 1.0  # rubber on the lab floor
    foot_solref: list[float] = field(default_factory=lambda: [0.005, 1.0])


@dataclass
class LandingLegConfig:
    count: int = 3
    azimuth_deg: list[float] = MISSING
    hinge_radius_m: float = MISSING  # hinge position from the slide axis
    hinge_z_m: float = MISSING
    length_m: float = MISSING
    rest_angle_rad: float = MISSING  # from straight down, splayed outwards
    spring_stiffness_nm_per_rad: float = MISSING
    spring_damping_nms_per_rad: float = MISSING
    range_rad: list[float] = MISSING
    mass_kg: float = 0.05  # each, counted inside body.mass_kg
    foot_radius_m: float = 0.02


@dataclass
class WireConfig:
    body_anchor_m: list[float] = MISSING  # transit point on the body, body frame
    leg_anchor_m: list[float] = MISSING  # attachment on the leg, leg frame


@dataclass
class WireMaterialConfig:
    diameter_m: float = 0.002
    max_tension_n: float = 230.0  # drive limit (50 A); the paper's rated tension
    breaking_tension_n: float = 1000.0  # beyond this a simulated wire is reported snapped
    elongation_at_max_tension: float = 0.01  # Zylon: ~1 % at 230 N
    solreflimit_timeconst_s: float = 0.003  # rope stiffness as MuJoCo sees it
    solreflimit_dampratio: float = 1.0
    spool_virtual_length_m: float = 1.5  # D0: virtual segment spool→transit point


@dataclass
class MotorConfig:
    supply_voltage_v: float = MISSING
    current_limit_a: float = MISSING
    torque_constant_nm_per_a: float = MISSING
    back_emf_v_s_per_rad: float = MISSING
    winding_resistance_ohm: float = MISSING
    rotor_inertia_kgm2: float = MISSING  # rotor + pulleys, at the motor shaft
    reduction: float = MISSING  # timing-pulley ratio, motor turns per spool turn
    pulley_radius_m: float = MISSING  # winding pulley
    spool_friction_n: float = 0.0  # Coulomb friction, as wire force
    spool_damping_ns_per_m: float = 0.0  # viscous, as wire force per wire speed
    encoder_counts_per_rev: int = 16384  # at the motor shaft


@dataclass
class InstanceConfig:
    """What changes at every power-up of the robot (drawn in simulation)."""

    seed: int = 0
    encoder_offset_range_m: list[float] = field(default_factory=lambda: [-1.0, 1.0])
    initial_slack_range_m: list[float] = field(default_factory=lambda: [0.005, 0.04])


@dataclass
class RobotConfig:
    name: str = MISSING
    body: BodyConfig = field(default_factory=BodyConfig)
    gimbal: GimbalConfig = field(default_factory=GimbalConfig)
    leg: LegConfig = field(default_factory=LegConfig)
    landing_legs: LandingLegConfig = field(default_factory=LandingLegConfig)
    wires: list[WireConfig] = MISSING  # 0-2 extend the leg (lift), 3-5 retract it
    wire: WireMaterialConfig = field(default_factory=WireMaterialConfig)
    motor: MotorConfig = field(default_factory=MotorConfig)
    instance: InstanceConfig = field(default_factory=InstanceConfig)
    seated_height_m: float = MISSING  # gimbal height when seated, for the start pose
    seated_slide_m: float = MISSING


# --------------------------------------------------------------------------- calibration

#: RMS misfit of six calibrated wire lengths to one pose above which a calibration looks
#: stale (the calibration trial's own check, and ``controller.stale_residual_m``'s default)
STALE_RESIDUAL_M = 0.003


# --------------------------------------------------------------------------- backends


@dataclass
class BackendConfig:
    """Common to every backend; plugins subclass it."""

    name: str = MISSING


# --------------------------------------------------------------------------- trials


@dataclass
class TrialConfig:
    """Common to every trial; trial plugins subclass it."""

    name: str = MISSING
    max_duration_s: float = 60.0


# --------------------------------------------------------------------------- top level


@dataclass
class RamielConfig:
    trial: Any = MISSING
    backend: Any = MISSING
    robot: RobotConfig = MISSING
    estimator: Any = MISSING
    controller: Any = MISSING
    seed: int = 0  # trial RNG: sensor noise, disturbances
    results_dir: str = "runs"
    calibration: str = "latest"  # "latest" or a path to a calibration.json / its folder
    control_rate_hz: float = 1000.0
    series_id: str | None = None  # set for trial series (multirun)
    viewer: bool = False


# --------------------------------------------------------------------------- reading a node

T = TypeVar("T")


def as_dataclass(cfg: Any, cls: type[T]) -> T:
    """A plain ``cls`` instance from a composed node (DictConfig), a mapping, another
    dataclass instance, None (the defaults) or a ``cls`` instance (returned as is).

    The one way the package turns a config into a schema instance: hot loops read their
    settings from the result, since attribute access on a DictConfig costs microseconds.
    Keys ``cls`` does not have are ignored, missing ones take the schema default;
    ``cls.__post_init__`` (if any) runs on the values.
    """
    if isinstance(cfg, cls):
        return cfg
    if cfg is None:
        return cls()
    if isinstance(cfg, DictConfig):
        obj = OmegaConf.to_object(cfg)  # a structured node gives a cls instance directly
        if isinstance(obj, cls):
            return obj
        cfg = obj
    if is_dataclass(cfg) and not isinstance(cfg, type):
        cfg = {f.name: getattr(cfg, f.name) for f in fields(cfg)}
    if isinstance(cfg, Mapping):
        known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        return cls(**{k: v for k, v in cfg.items() if k in known})
    raise ConfigError(f"expected a {cls.__name__} config, got {type(cfg).__name__}")
