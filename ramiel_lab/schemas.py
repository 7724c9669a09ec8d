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


# --------------------------------------------------------------------------- plant

# The simulated plant: how the robot a simulation (or the CAN emulator) moves and senses
# differs from the nominal model ``robot`` that the estimator and controller use.
# ``conf/plant/ideal.yaml`` (the default) is the nominal robot with honest, mildly noisy
# sensors; ``conf/plant/lab.yaml`` adds the losses and disturbances fitted to the paper
# (``analysis/fit_lab_plant.py``, docs/plant.md). Every loss has an ``enabled`` switch.


@dataclass
class PlantSensorsConfig:
    """What the robot's sensors report, and how badly (noise from the trial rng)."""

    # motor encoders: wound length quantised to robot.motor.encoder_counts_per_rev
    encoder_quantise: bool = True
    encoder_noise_m: float = 0.0  # extra white noise on the wound length (std)
    # winding speed from 1 kHz count differences: ~1.5 mm/s steps, ~0.5 mm/s RMS
    encoder_speed_noise_mps: float = 0.0005
    current_noise_a: float = 0.05  # measured motor current, white (std)
    # body IMU, sampled at imu_rate_hz and held between samples
    imu_rate_hz: float = 1000.0
    imu_acc_noise_std_mps2: float = 0.05
    imu_gyro_noise_std_radps: float = 0.003
    imu_acc_bias_std_mps2: float = 0.0  # constant per trial, drawn at connect()
    imu_gyro_bias_std_radps: float = 0.0  # constant per trial, drawn at connect()
    # RealSense T265 visual-inertial odometry: body pose and velocity at t265_rate_hz,
    # reported t265_latency_s late, with white noise, a constant bias and a random-walk drift
    t265_rate_hz: float = 200.0
    t265_latency_s: float = 0.0
    t265_pos_noise_std_m: float = 0.001
    t265_vel_noise_std_mps: float = 0.01
    t265_vel_bias_std_mps: float = 0.0  # constant per trial
    t265_pos_drift_mps_per_sqrt_s: float = 0.0  # position random walk (std after 1 s)
    t265_att_noise_std_rad: float = 0.002


@dataclass
class TransitFrictionConfig:
    """Friction where a wire passes its transit point (a bearing in the wire module):
    capstan-type, T_motor side = T_leg side * exp(mu * wrap * sign(winding speed)), plus a
    viscous force on the wire. The paper blames it for its 0.3-0.4 m jump shortfall."""

    enabled: bool = False
    mu: float = 0.0  # capstan friction coefficient
    wrap_angle_rad: float = 1.5708  # wrap of the wire around the transit bearing
    viscous_ns_per_m: float = 0.0  # viscous wire force per wire speed
    coulomb_n: float = 0.0  # tension-independent drag (bearing seal, guide): F_c tanh(v/v_s)
    smooth_speed_mps: float = 0.01  # sign(v) ~ tanh(v / this): no chatter at rest
    # Stribeck: the friction coefficient falls with the wire's sliding speed v, from
    # mu + stribeck_mu at rest to mu when fast: mu(v) = mu + stribeck_mu exp(-(v/v_S)^2)
    stribeck_mu: float = 0.0
    stribeck_speed_mps: float = 0.5


@dataclass
class RopeConfig:
    """Rope compliance. Disabled: the model's stiff default (robot.wire.solreflimit_*)."""

    compliance_enabled: bool = False
    elongation_at_max_tension: float = 0.01  # Table I: ~1 % at 230 N
    damping_ratio: float = 0.5  # of the rope's axial mode


@dataclass
class TetherConfig:
    """The power cable hung from a point at height ``anchor_m[2]`` (the paper: 2 m): slack
    it pulls with its hanging weight only; taut it pulls like a spring towards the anchor."""

    enabled: bool = False
    anchor_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 2.0])  # world
    length_m: float = 1.6  # cable length from the hanging point to the body
    stiffness_n_per_m: float = 300.0  # once taut
    damping_ns_per_m: float = 10.0
    mass_kg_per_m: float = 0.15  # its hanging weight pulls down on the body
    attach_body_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.1])  # body frame
    # per trial, from the trial rng (so trials differ by seed): the hanging point off its
    # nominal place horizontally (std per axis), and the cable swinging at its pendulum
    # mode with a horizontal force of this amplitude (std per axis, random phase)
    anchor_offset_std_m: float = 0.0
    swing_force_std_n: float = 0.0
    # the cable contacting the robot (the paper, Sec. V-B: "the power cable contacts RAMIEL
    # and generates a disturbance force"): at every landing (foot touching down after a
    # flight, body falling) a horizontal half-sine push of amplitude A for
    # contact_duration_s, away from the hanging point; A per trial = |N(0, this)|
    contact_force_std_n: float = 0.0
    contact_duration_s: float = 0.1
    contact_min_air_s: float = 0.1  # a landing: the foot was off the ground this long …
    contact_min_sink_mps: float = 0.5  # … and the body comes down faster than this
    # per EVENT (each landing, and the start push with contact_at_start): a horizontal
    # half-sine push of impulse J = min(|N(0, contact_impulse_std_ns)|, contact_impulse_max_ns)
    # over contact_duration_s, in a direction of its own (uniform), drawn at the event
    contact_impulse_std_ns: float = 0.0
    contact_impulse_max_ns: float = 1.0  # bound: the cable's mass x (relative speed + g T)
    contact_at_start: bool = False  # also at the seated start push (body rising > min_sink)
    contact_start_impulse_max_ns: float = 0.25  # … bounded by the cable's weight x T only
    # per trial: the probability that the slack cable lies draped over the seated robot;
    # the start push then lifts and drags it like a landing does: its bound is
    # contact_impulse_max_ns instead of contact_start_impulse_max_ns (0 = never, no draw)
    contact_start_draped_prob: float = 0.0
    # the FIRST landing's draw (the loop hung at rest through the seated start, so the robot
    # meets it at its full sink speed): |N(0, this)| instead of contact_impulse_std_ns,
    # still capped at contact_impulse_max_ns (0 = the same as every landing's; like the
    # start drag below, only with the per-event pushes on: contact_impulse_std_ns > 0)
    contact_first_landing_std_ns: float = 0.0
    # the cable lying against the seated robot, dragged up by the start stance: a constant
    # horizontal force min(|N(0, std)|, max) from the start push until the foot first
    # leaves the floor (direction uniform; a stream of its own; 0 = off, no draw)
    start_drag_force_std_n: float = 0.0
    start_drag_force_max_n: float = 0.5


@dataclass
class PlantConfig:
    name: str = "ideal"
    # ---- the robot as built, against the nominal model (robot.*) ----
    body_mass_scale: float = 1.0
    leg_mass_scale: float = 1.0
    inertia_scale: float = 1.0  # body and leg moments of inertia
    anchor_error_m: float = 0.0  # each anchor coordinate off by up to +- this (robot.instance.seed)
    rotor_inertia_scale: float = 1.0
    landing_spring_scale: float = 1.0
    # ---- transport: a command reaches the motors this many control ticks later ----
    command_delay_ticks: int = 1  # the CAN round trip, one control period
    sensors: PlantSensorsConfig = field(default_factory=PlantSensorsConfig)
    transit_friction: TransitFrictionConfig = field(default_factory=TransitFrictionConfig)
    rope: RopeConfig = field(default_factory=RopeConfig)
    tether: TetherConfig = field(default_factory=TetherConfig)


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
    plant: PlantConfig = field(default_factory=PlantConfig)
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


def plant_config(plant: Any = None) -> PlantConfig:
    """A :class:`PlantConfig` from ``cfg.plant`` (DictConfig), a (nested) mapping, a
    PlantConfig, or None (``plant=ideal``'s defaults). Unknown keys raise ConfigError."""
    if isinstance(plant, PlantConfig):
        return plant
    if plant is None:
        return PlantConfig()
    try:
        merged = OmegaConf.merge(OmegaConf.structured(PlantConfig), plant)
    except Exception as e:  # noqa: BLE001 - OmegaConf's key/type errors vary
        raise ConfigError(f"plant: {one_line_omegaconf(e)}") from None
    obj = OmegaConf.to_object(merged)
    assert isinstance(obj, PlantConfig)
    return obj


def one_line_omegaconf(e: Exception) -> str:
    """The first line of an OmegaConf error (its full message spans several)."""
    return str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__

