"""The backend plugin interface: one robot (simulated or real) behind one lifecycle.

Modelled on python-can's ``BusABC``: public methods are template methods that check
the lifecycle state and wrap a small set of ``_abstract`` hooks a plugin implements.
The core never imports a backend; plugins are found through the entry-point group
``ramiel_lab.backends`` (see :mod:`ramiel_lab.registry`).

Lifecycle::

    with Backend(cfg, robot, control_rate_hz=1000, rng=rng) as be:   # connect()
        be.enable()                     # drives on (zero command)
        while ...:
            s = be.read()               # SensorReading of this tick
            applied = be.command(Command.tensions(f))  # what was really applied
            be.step()                   # advance one control tick / wait for it
        be.disable()                    # drives limp (zero current)
    # shutdown(): idempotent, also on errors; always leaves the robot limp

Units: metres, seconds, newtons, amperes, radians. Wire index 0-2 extend the leg,
3-5 retract it. "Winding" length grows as a motor winds its wire in.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .errors import BackendStateError
from .robot import N_WIRES, RobotParams
from .schemas import plant_config


class CommandMode(str, enum.Enum):
    TENSION = "tension"  # wire tension setpoints [N], converted to current by the drive model
    CURRENT = "current"  # motor current setpoints [A]


@dataclass(frozen=True)
class Command:
    """Six setpoints for the wire modules, one per wire (+ = winding in / pulling)."""

    mode: CommandMode
    values: np.ndarray  # (6,)

    @staticmethod
    def tensions(tension_n: np.ndarray) -> Command:
        return Command(CommandMode.TENSION, _vec6(tension_n))

    @staticmethod
    def currents(current_a: np.ndarray) -> Command:
        return Command(CommandMode.CURRENT, _vec6(current_a))

    @staticmethod
    def zero() -> Command:
        return Command(CommandMode.CURRENT, np.zeros(N_WIRES))


@dataclass(frozen=True)
class AppliedCommand:
    """What the drives actually applied this tick, after every clip."""

    current_a: np.ndarray  # (6,) motor currents
    tension_n: np.ndarray  # (6,) wire force the motors produce (current x force/amp)
    clipped: np.ndarray  # (6,) bool: the request was limited (current or torque-speed)


@dataclass
class SimTruth:
    """Simulator ground truth. For logging and judging results only: controllers,
    estimators and fault detectors never read it (a reading without it runs the same).

    Not frozen (nor :class:`SensorReading`): one of each is built every control tick, and
    a frozen dataclass's ``__init__`` (``object.__setattr__`` per field) cost 3.6–6.8 µs
    against 1.0 µs for these 13 fields (issue 15). Nothing assigns to either after it is
    built (their arrays were always mutable; ``dataclasses.replace`` makes changed copies,
    as the truth-free tests do): treat them as values."""

    q: np.ndarray  # (3,) roll, pitch [rad], slide [m]
    qd: np.ndarray  # (3,)
    foot_contact: bool
    cog_m: np.ndarray  # (3,) whole-robot centre of gravity, world frame
    body_pos_m: np.ndarray  # (3,) gimbal centre, world
    body_quat: np.ndarray  # (4,) w, x, y, z, world
    wire_tension_n: np.ndarray  # (6,) rope force in the wire (logged as tension_true_*)
    wire_path_m: np.ndarray  # (6,) true g(q): transit point → leg anchor length
    winding_m: np.ndarray  # (6,) true spool position (no offset, no quantisation)
    body_contact: bool = False  # body or landing leg touching the floor
    snapped: tuple[int, ...] = ()  # wires the plant has broken (the detector must find them)
    # the plant's losses and disturbances (plugins/mujoco/plant.py); None if not modelled
    tether_force_n: np.ndarray | None = None  # (3,) power cable on the body, world
    motor_side_tension_n: np.ndarray | None = None  # (6,) wire force at the spool (friction)


@dataclass
class SensorReading:
    """Everything the robot's own sensors give at one control tick, and nothing else.

    The T265 fields hold its latest sample (``t265_t_s`` is when that pose was true: it
    arrives ``t265`` latency late, at its own rate); the IMU fields its latest sample.
    ``tension_est_n`` is no sensor: it is the rope force a wire module estimates from its
    current and encoder (:class:`ramiel_lab.sensing.RopeForceEstimator`, the same on every
    backend)."""

    t_s: float
    winding_m: np.ndarray  # (6,) encoder wound length, arbitrary zero per power-up
    winding_speed_mps: np.ndarray  # (6,)
    current_a: np.ndarray  # (6,) measured motor current
    tension_est_n: np.ndarray  # (6,) rope-force estimate from current and encoder
    imu_acc_mps2: np.ndarray  # (3,) body frame, specific force
    imu_gyro_radps: np.ndarray  # (3,) body frame
    body_vel_mps: np.ndarray  # (3,) world frame, visual-inertial odometry (T265)
    body_pos_m: np.ndarray  # (3,) T265 pose: gimbal centre in its world frame
    body_quat: np.ndarray  # (4,) T265 pose: body attitude w, x, y, z
    t265_t_s: float = float("nan")  # when the T265 sample above was taken
    truth: SimTruth | None = None  # None on hardware
    faults: tuple[str, ...] = ()  # what the backend itself reports (drive, bus, simulator)


def _vec6(x: Any) -> np.ndarray:
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.shape != (N_WIRES,):
        raise ValueError(f"expected {N_WIRES} values, got shape {np.shape(x)}")
    return a


class _State(enum.Enum):
    NEW = 0
    CONNECTED = 1
    ENABLED = 2
    SHUT_DOWN = 3


class Backend(ABC):
    """Abstract robot backend. Subclass, implement the ``_hooks``, register an entry point.

    Class attributes a plugin sets:
        name: the ``backend=`` choice.
        config_schema: a dataclass subclass of :class:`ramiel_lab.config.BackendConfig`.
        is_simulation: True if :attr:`SensorReading.truth` is filled and the jig can be
            applied programmatically (calibration without an operator).
    """

    name: ClassVar[str] = "abstract"
    config_schema: ClassVar[type] = object
    is_simulation: ClassVar[bool] = False

    def __init__(self, cfg: Any, robot: RobotParams, *, control_rate_hz: float,
                 rng: np.random.Generator, plant: Any = None) -> None:
        """``robot``: the nominal model (what the controller believes). ``plant``: how a
        simulated robot differs from it and what its sensors do (``cfg.plant``,
        :class:`ramiel_lab.schemas.PlantConfig`; None = ``plant=ideal``'s defaults).
        A hardware backend ignores ``plant``: the real robot is the plant."""
        self.cfg = cfg
        self.robot = robot
        self.plant_cfg = plant_config(plant)
        self.control_dt_s = 1.0 / float(control_rate_hz)
        self.rng = rng
        self._state = _State.NEW

    # ---- lifecycle (template methods) -------------------------------------------
    def connect(self) -> None:
        if self._state is _State.SHUT_DOWN:
            raise BackendStateError(f"{self.name}: connect() after shutdown()")
        if self._state is _State.NEW:
            self._connect()
            self._state = _State.CONNECTED

    def enable(self) -> None:
        self._require(_State.CONNECTED, _State.ENABLED, what="enable()")
        if self._state is _State.CONNECTED:
            try:
                self._enable()
            except BaseException:
                self._disable()  # a half-enabled drive must not stay powered
                raise
            self._state = _State.ENABLED

    def read(self) -> SensorReading:
        self._require(_State.CONNECTED, _State.ENABLED, what="read()")
        return self._read()

    def command(self, cmd: Command) -> AppliedCommand:
        """Send setpoints; returns what was actually applied after clipping."""
        self._require(_State.ENABLED, what="command()")
        return self._command(cmd)

    def step(self) -> None:
        """Simulation: advance one control tick. Hardware: block until the next tick."""
        self._require(_State.CONNECTED, _State.ENABLED, what="step()")
        self._step()

    def disable(self) -> None:
        """Drives limp (zero current). Safe to call in any state; if it raises, the backend
        stays enabled so that the next disable()/shutdown() tries again."""
        if self._state is _State.ENABLED:
            self._disable()
            self._state = _State.CONNECTED

    def shutdown(self) -> None:
        """Disable and release everything. Idempotent."""
        if self._state is _State.SHUT_DOWN:
            return
        try:
            try:
                self.disable()
            except BaseException:  # noqa: BLE001 - a failed disable is retried, then raised
                self.disable()  # one retry before the connection is released
        finally:
            try:
                if self._state is not _State.NEW:
                    self._shutdown()
            finally:
                self._state = _State.SHUT_DOWN

    @property
    def enabled(self) -> bool:
        return self._state is _State.ENABLED

    def __enter__(self) -> Backend:
        self.connect()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.shutdown()

    # ---- jig and pose (calibration / trial start) -------------------------------
    def attach_jig(self, q_jig: np.ndarray) -> None:
        """Fix roll, pitch, slide at ``q_jig`` (simulation: a constraint; hardware: the
        operator mounts the jig and the backend confirms)."""
        raise NotImplementedError(f"backend {self.name!r} has no jig")

    def release_jig(self) -> None:
        raise NotImplementedError(f"backend {self.name!r} has no jig")

    def move_jig(self, q_jig: np.ndarray) -> None:
        """Move an attached jig (simulation only; a real jig holds one pose)."""
        raise NotImplementedError(f"backend {self.name!r} cannot move its jig")

    def describe(self) -> dict[str, Any]:
        """Key facts for the result metadata (rates, model hash, bus, ...)."""
        return {"backend": self.name}

    # ---- optional hooks the runner calls (defaults: nothing) --------------------------
    @classmethod
    def auto_calibrates(cls, backend_cfg: Any) -> bool:
        """Whether ``run`` may calibrate this robot itself before a first trial (the jig
        applied programmatically: a simulation, or an emulator of the hardware)."""
        return cls.is_simulation

    def attach_trial(self, run_dir: Any, calibration: Any = None) -> None:  # noqa: B027
        """The trial folder exists (e.g. for a hardware frame log) and the calibration
        the trial uses is known. Called once, before ``enable()``."""

    def summary_fields(self) -> dict[str, Any]:
        """Extra summary columns the backend measured (e.g. loop timing)."""
        return {}

    # ---- hooks -----------------------------------------------------------------
    @abstractmethod
    def _connect(self) -> None: ...

    @abstractmethod
    def _enable(self) -> None: ...

    @abstractmethod
    def _read(self) -> SensorReading: ...

    @abstractmethod
    def _command(self, cmd: Command) -> AppliedCommand: ...

    @abstractmethod
    def _step(self) -> None: ...

    @abstractmethod
    def _disable(self) -> None: ...

    @abstractmethod
    def _shutdown(self) -> None: ...

    # ---- helpers -----------------------------------------------------------------
    def _require(self, *states: _State, what: str) -> None:
        if self._state not in states:
            raise BackendStateError(
                f"{self.name}: {what} needs state {'/'.join(s.name for s in states)}, "
                f"backend is {self._state.name}")


def instance_key(backend_cls: type[Backend], robot: RobotParams, plant: Any = None) -> str:
    """Which calibration fits this robot: one per power-up of the real robot; in
    simulation the power-up is drawn from ``robot.instance.seed`` and the robot as built
    is the plant (``cfg.plant``: anchors off, sensor biases, ...), so the key also names
    the plant and a hash of its parameters (``mujoco-ramiel-instance0-lab-1a2b3c4d``):
    two plants never share a calibration. The default plant (``plant=ideal`` with no
    ``plant.*`` override) keeps the key without it, so its existing records stay valid.
    A hardware backend ignores ``plant``: the real robot is the plant."""
    key = f"{backend_cls.name}-{robot.cfg.name}"
    if backend_cls.is_simulation:
        key += f"-instance{robot.cfg.instance.seed}"
        suffix = plant_key(plant)
        if suffix:
            key += f"-{suffix}"
    return key


def plant_key(plant: Any = None) -> str:
    """``<name>-<8 hex of a SHA-256 of its parameters>`` of a simulated plant, '' for the
    default one (:class:`~ramiel_lab.schemas.PlantConfig` as it is)."""
    import hashlib
    import json
    from dataclasses import asdict

    from .schemas import PlantConfig

    cfg = plant_config(plant)
    if cfg == PlantConfig():
        return ""
    params = json.dumps(asdict(cfg), sort_keys=True, default=str)
    return f"{cfg.name}-{hashlib.sha256(params.encode()).hexdigest()[:8]}"
