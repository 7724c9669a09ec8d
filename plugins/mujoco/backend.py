"""MuJoCo backend: RAMIEL in simulation, behind the :class:`ramiel_lab.backend.Backend` API.

Per control tick ``step()`` runs ``physics_rate_hz / control_rate_hz`` physics steps. In
each physics step the motor currents are clamped to the torque-speed limit of the drive
at the *current* spool speed (``RobotParams.current_limits_a``) between ``mj_step1`` and
``mj_step2``, so back-EMF is physics, not a clip of the command. After the last substep
``mj_forward`` makes every derived quantity (tendon lengths, rope forces, sensors,
contacts) consistent with the state that ``read()`` reports.

Robot instance (one power-up): encoder zero offsets and initial wire slack are drawn from
``robot.instance.seed`` alone (the same seed gives the same robot). Sensor noise comes from
the ``rng`` the trial passes in.
"""

from __future__ import annotations

import collections
import math
from typing import Any

import mujoco
import numpy as np

from ramiel_lab.backend import (
    AppliedCommand,
    Backend,
    Command,
    CommandMode,
    SensorReading,
    SimTruth,
)
from ramiel_lab.errors import BackendFault, BackendStateError, ConfigError
from ramiel_lab.robot import N_WIRES, RobotParams
from ramiel_lab.schemas import as_dataclass
from ramiel_lab.sensing import RopeForceEstimator

from .config import MujocoBackendConfig
from .model import ModelIndex, compiled_scene, scene_xml
from .plant import Plant, as_index, plant_robot
from .sensors import SensorModel

_START_POSES = ("seated",)
_SETTLE_SLACK_M = 0.5  # extra slack on every wire while the seated robot settles


def _display_usable() -> bool:
    """Whether GLFW can initialise on this display (without printing GLFW's warnings)."""
    import warnings

    try:
        import glfw
    except ImportError:  # pragma: no cover - glfw ships with mujoco
        return False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ok = bool(glfw.init())
        if ok:
            glfw.terminate()
    return ok


def missing_display() -> str:
    """Why MuJoCo's viewer cannot open here ('' if it may): on Linux it needs DISPLAY or
    WAYLAND_DISPLAY."""
    import os
    import sys

    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        return ("viewer=true needs a display, and neither DISPLAY nor WAYLAND_DISPLAY is set "
                "(run it in a desktop session or over `ssh -X`, or drop viewer=true)")
    return ""


def substeps(physics_rate_hz: float, control_rate_hz: float) -> int:
    """Physics steps per control tick; ConfigError unless a whole number >= 1."""
    ratio = float(physics_rate_hz) / float(control_rate_hz)
    n = round(ratio) if np.isfinite(ratio) else 0
    if n < 1 or abs(ratio - n) > 1e-9:
        raise ConfigError(f"backend.physics_rate_hz ({physics_rate_hz}) must be an integer "
                          f"multiple of control_rate_hz ({control_rate_hz})")
    return n


class MujocoBackend(Backend):
    name = "mujoco"
    config_schema = MujocoBackendConfig
    is_simulation = True

    def __init__(self, cfg: Any, robot: RobotParams, *, control_rate_hz: float,
                 rng: np.random.Generator, plant: Any = None) -> None:
        super().__init__(cfg, robot, control_rate_hz=control_rate_hz, rng=rng, plant=plant)
        self.sensors_cfg = self.plant_cfg.sensors
        # a command reaches the drives this many ticks after command() (the CAN round trip)
        self.command_delay_ticks = int(self.plant_cfg.command_delay_ticks)
        cfg = self.cfg = as_dataclass(cfg, MujocoBackendConfig)  # DictConfig access costs µs
        n = substeps(cfg.physics_rate_hz, control_rate_hz)
        if cfg.start_pose not in _START_POSES:
            raise ConfigError(f"backend.start_pose: {cfg.start_pose!r} not in {_START_POSES}")
        self.n_substeps = n
        self._check_warnings = bool(cfg.check_warnings)
        self.current_limits_a = robot.current_limits_a
        # the clamp's constants as floats (physics_steps runs it in every physics step)
        self._emf = (float(robot.i_emf_per_mps), float(robot.i_max_a), float(robot.i_stall_a))
        self.gear = robot.wire_force_per_amp_n  # N of wire force per A
        self.breaking_tension_n = float(robot.cfg.wire.breaking_tension_n)
        m = robot.cfg.motor
        self.encoder_resolution_m = (2.0 * np.pi / float(m.encoder_counts_per_rev)
                                     / robot.motor_rad_per_wire_m)
        # the instance: same robot.instance.seed -> same encoder offsets and slack
        inst = robot.cfg.instance
        irng = np.random.default_rng(int(inst.seed))
        self.encoder_offset_m = irng.uniform(*inst.encoder_offset_range_m, size=N_WIRES)
        self.initial_slack_m = irng.uniform(*inst.initial_slack_range_m, size=N_WIRES)
        # the robot as built (plugins/mujoco/plant.py); self.robot stays the nominal model
        self.plant_robot = plant_robot(robot, self.plant_cfg)
        self.plant: Plant | None = None
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.idx: ModelIndex | None = None
        self.xml_hash = ""
        self._cmd_current = np.zeros(N_WIRES)
        self._applied_current = np.zeros(N_WIRES)
        self._snapped = np.zeros(N_WIRES, bool)
        self._any_snapped = False
        self._faults: list[str] = []
        self._plant_events: list[str] = []
        self._jig = False
        self._seated_qpos: np.ndarray | None = None
        self.sensors = SensorModel(self.sensors_cfg, control_dt_s=self.control_dt_s,
                                   encoder_resolution_m=self.encoder_resolution_m, rng=rng)
        # the wire modules' own rope-force estimate (nominal motor model, as on hardware)
        self.rope_force = RopeForceEstimator(robot, self.control_dt_s)
        # commands on their way to the drives: (control tick they arrive, currents)
        self._pending: collections.deque[tuple[int, np.ndarray]] = collections.deque()
        self._tick = 0  # control ticks stepped since connect
        self._reading: SensorReading | None = None  # this tick's reading (read() repeats it)

    # ------------------------------------------------------------------ lifecycle hooks
    def _connect(self) -> None:
        # compiled once per process: run's range check compiled this scene already
        self.model, self.xml_hash = compiled_scene(self.plant_robot, self.cfg)
        self.data = mujoco.MjData(self.model)
        self.idx = ModelIndex.of(self.model, self.plant_robot)
        self._dof_ix = as_index(self.idx.spool_dof)
        self._tadr_ix = as_index(self.idx.tension_adr)
        self._sq_ix = as_index(self.idx.spool_qpos)
        self._jq_ix = as_index(self.idx.joint_qpos)
        self._jdof_ix = as_index(self.idx.joint_dof)
        self._ten_ix = as_index(self.idx.tendon)
        self.sensors.draw_biases()
        # per-trial disturbances (drawn only when enabled: plant=ideal draws nothing)
        self.plant = Plant(self.plant_cfg, self.model, self.idx, self.plant_robot, self.rng)
        self.reset()

    def _enable(self) -> None:
        self._set_current(np.zeros(N_WIRES))

    def _disable(self) -> None:
        self._set_current(np.zeros(N_WIRES))  # at once: limp does not wait for the queue
        if self.data is not None:
            self.data.ctrl[:] = 0.0

    def _shutdown(self) -> None:
        self._cmd_current[:] = 0.0
        if self.data is not None:
            self.data.ctrl[:] = 0.0
            self.data.xfrc_applied[:] = 0.0
        self.close_viewer()

    # ------------------------------------------------------------------ start pose
    def reset(self) -> None:
        """Back to the start pose: seated on the landing legs, settled, the leg resting on
        its foot, every wire slack by its instance slack, t = 0, drives at zero, no push,
        every wire intact, faults cleared. ``connect()`` calls it."""
        self._require_model()
        m, d, ix, r = self.model, self.data, self.idx, self.robot
        mujoco.mj_resetData(m, d)
        if self.plant is not None:
            self.plant.reset(d)  # mj_resetData zeroed qfrc_applied; the plant forgets too
        d.eq_active[:] = 0
        m.tendon_limited[ix.tendon] = 1  # reconnect cut/snapped wires
        self._snapped[:] = False
        self._any_snapped = False  # (the truth's per-tick tuple is () until one snaps)
        self._faults = []
        self._plant_events = []
        self._jig = False
        self._cmd_current[:] = 0.0
        self._applied_current[:] = 0.0
        q0 = np.array([0.0, 0.0, float(r.cfg.seated_slide_m)])
        d.qpos[ix.root_qpos:ix.root_qpos + 7] = [0.0, 0.0, float(r.cfg.seated_height_m),
                                                 1.0, 0.0, 0.0, 0.0]
        d.qpos[ix.joint_qpos] = q0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        self._set_slack(np.full(N_WIRES, _SETTLE_SLACK_M))
        mujoco.mj_forward(m, d)
        n_settle = round(float(self.cfg.settle_time_s) / m.opt.timestep)
        for _ in range(n_settle):
            mujoco.mj_step(m, d)
        self._check_health("settling the seated start pose")
        self._seated_qpos = d.qpos.copy()
        d.qvel[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(m, d)
        self._set_slack(self.initial_slack_m)
        d.time = 0.0
        mujoco.mj_forward(m, d)
        if self.plant is not None:
            self.plant.reset(d)  # the rope's stiffness at the start pose
        self._restart_sensors()

    def _set_slack(self, slack_m: np.ndarray) -> None:
        """Move the spools so that wire i has ``slack_m[i]`` of slack at the current pose
        (needs tendon lengths of the current qpos: call after mj_forward/mj_tendon)."""
        ix, d = self.idx, self.data
        s = d.qpos[ix.spool_qpos]
        path = d.ten_length[ix.tendon] - ix.d0_m - s
        d.qpos[ix.spool_qpos] = ix.l_ref_m - path - np.asarray(slack_m)
        d.qvel[ix.spool_dof] = 0.0
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_tendon(self.model, d)

    # ------------------------------------------------------------------ jig
    def attach_jig(self, q_jig: np.ndarray) -> None:
        """Hold the robot in the air (body welded level at ``jig_height_m``) with roll,
        pitch, slide fixed at ``q_jig``; nothing touches the floor. The limp spools are left
        so every wire has its instance slack at the jig pose (calibration winds it taut)."""
        self._require_model()
        q_jig = np.asarray(q_jig, float).reshape(3)
        if np.any(q_jig < self.robot.q_min - 1e-12) or np.any(q_jig > self.robot.q_max + 1e-12):
            raise ValueError(f"jig pose {q_jig} outside the joint range")
        m, d, ix = self.model, self.data, self.idx
        pos = d.qpos[ix.root_qpos:ix.root_qpos + 3].copy()
        pos[2] = float(self.cfg.jig_height_m)
        quat = np.array([1.0, 0.0, 0.0, 0.0])
        d.qpos[ix.root_qpos:ix.root_qpos + 7] = [*pos, *quat]
        d.qpos[ix.joint_qpos] = q_jig
        d.qpos[ix.landing_qpos] = 0.0
        d.qvel[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        self._set_slack(self.initial_slack_m)
        for k, e in enumerate(ix.eq_joint):
            m.eq_data[e, 0] = q_jig[k]  # joint equality: q = polycoef[0]
            m.eq_data[e, 1:5] = 0.0
        # weld: relpose = pose of body2 (world) in body1 (the robot body) = inverse pose
        m.eq_data[ix.eq_weld, 0:3] = 0.0
        m.eq_data[ix.eq_weld, 3:6] = -pos
        m.eq_data[ix.eq_weld, 6:10] = quat
        m.eq_data[ix.eq_weld, 10] = 1.0
        d.eq_active[ix.eq_joint] = 1
        d.eq_active[ix.eq_weld] = 1
        self._jig = True
        mujoco.mj_forward(m, d)
        self._restart_sensors()

    #: the ``plant.*`` keys an exported model holds: the robot as built (:func:`plant_robot`).
    #: The rest of a plant (friction, rope, tether, sensors, delay) acts while the
    #: simulation runs, in Python, and is not part of the MJCF
    exported_plant_keys = ("name", "body_mass_scale", "leg_mass_scale", "inertia_scale",
                           "anchor_error_m", "rotor_inertia_scale", "landing_spring_scale")

    @classmethod
    def export_model(cls, backend_cfg: Any, robot: RobotParams, plant: Any = None) -> str:
        """The compiled scene (robot + floor) as MJCF, for ``ramiel-lab model export``:
        the robot as ``plant`` (``cfg.plant``; None: the nominal robot) builds it."""
        from ramiel_lab.schemas import plant_config

        if plant is not None:
            robot = plant_robot(robot, plant_config(plant))
        try:
            return scene_xml(robot, backend_cfg)
        except ValueError as e:  # MuJoCo's compiler rejects the model
            raise ConfigError(f"MuJoCo cannot compile the model from this config: "
                              f"{'; '.join(str(e).split(chr(10)))}") from None

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        """Range checks of ``cfg.backend`` (the whole composed config for context), then
        the model built and compiled from ``cfg.robot``: MuJoCo's own checks run before
        anything is written. Raises ConfigError naming the key."""
        from ramiel_lab import validation as v
        from ramiel_lab.robot import robot_params

        b = "backend"
        v.number(cfg, f"{b}.physics_rate_hz", gt=0)
        substeps(float(v.get(cfg, f"{b}.physics_rate_hz")), float(v.get(cfg, "control_rate_hz")))
        v.number(cfg, f"{b}.solver_iterations", ge=1, integer=True)
        v.number(cfg, f"{b}.solver_tolerance", gt=0)
        v.number(cfg, f"{b}.spool_mass_kg", gt=0)
        v.number(cfg, f"{b}.wire_reserve_m", ge=0)
        v.number(cfg, f"{b}.spool_max_m", gt=0)
        v.choice(cfg, f"{b}.start_pose", _START_POSES)
        v.number(cfg, f"{b}.settle_time_s", ge=0)
        v.number(cfg, f"{b}.jig_height_m", gt=0)
        v.numbers(cfg, f"{b}.jig_solref", 2, gt=0, unit="", what="time constant, damping ratio")
        v.numbers(cfg, f"{b}.jig_solimp", 5, unit="")
        if bool(v.get(cfg, "viewer", False)) and missing_display():
            raise ConfigError(missing_display())
        try:
            bcfg = as_dataclass(cfg.backend, MujocoBackendConfig)
            compiled_scene(robot_params(cfg.robot), bcfg)  # the backend reuses it
        except ValueError as e:
            raise ConfigError(
                f"MuJoCo cannot compile the model from this config: "
                f"{'; '.join(str(e).split(chr(10)))}"
            ) from None

    def move_jig(self, q_jig: np.ndarray) -> None:
        """Move the attached jig's joint targets to ``q_jig`` (the joints follow through the
        equality constraints; wires and spools are left as they are). Call every tick for
        a smooth move."""
        if not self._jig:
            raise RuntimeError("move_jig() needs attach_jig() first")
        q_jig = np.asarray(q_jig, float).reshape(3)
        for k, e in enumerate(self.idx.eq_joint):
            self.model.eq_data[e, 0] = q_jig[k]

    def truth_initial_winding_m(self, q_jig: np.ndarray) -> np.ndarray:
        """Simulation truth of a calibration: the encoder reading at which each wire is
        exactly taut (rope at its rest length) with the joints at ``q_jig``."""
        from ramiel_lab.kinematics import WireKinematics

        path = WireKinematics(self.plant_robot).lengths(np.asarray(q_jig, float))  # as built
        return self.idx.l_ref_m - path + self.encoder_offset_m

    def release_jig(self, reseat: bool = True) -> None:
        """Remove the jig. With ``reseat`` (default) the operator puts the robot back on
        its landing legs: body and leg return to the settled seated pose; a limp spool
        that the move would over-stretch pays wire out (it is left with 1 mm of slack)."""
        self._require_model()
        m, d, ix = self.model, self.data, self.idx
        d.eq_active[ix.eq_joint] = 0
        d.eq_active[ix.eq_weld] = 0
        self._jig = False
        if reseat and self._seated_qpos is not None:
            s = d.qpos[ix.spool_qpos].copy()
            d.qpos[:] = self._seated_qpos
            d.qpos[ix.spool_qpos] = s
            d.qvel[:] = 0.0
            d.qacc_warmstart[:] = 0.0
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_tendon(m, d)
            path = d.ten_length[ix.tendon] - ix.d0_m - s
            d.qpos[ix.spool_qpos] = np.minimum(s, ix.l_ref_m - path - 1e-3)
        mujoco.mj_forward(m, d)
        self._restart_sensors()

    @property
    def jig_attached(self) -> bool:
        return self._jig

    # ------------------------------------------------------------------ body hold (tests)
    def hold_body(self, pos: Any, quat: Any = (1.0, 0.0, 0.0, 0.0), *, place: bool = False) -> None:
        """Hold the robot body at a world pose (pos (3,), quat w, x, y, z) with the jig's
        weld, the gimbal joints left FREE (only the wires move the leg). Call every tick
        to script a moving/tilting body (the weld follows with its ``jig_solref`` time
        constant). ``place=True`` first puts the body exactly there at rest (velocities
        zeroed; the wire geometry is relative to the body, so nothing stretches).
        Simulation/test helper: a real robot has no such fixture."""
        self._require_model()
        m, d, ix = self.model, self.data, self.idx
        pos = np.asarray(pos, float).reshape(3)
        quat = np.asarray(quat, float).reshape(4)
        quat = quat / np.linalg.norm(quat)
        if place:
            d.qpos[ix.root_qpos : ix.root_qpos + 7] = [*pos, *quat]
            d.qvel[:] = 0.0
            d.qacc_warmstart[:] = 0.0
        # weld relpose = pose of the world in the body frame: (-R^T p, conj(quat))
        conj = np.array([quat[0], -quat[1], -quat[2], -quat[3]])
        rel = np.empty(3)
        mujoco.mju_rotVecQuat(rel, -pos, conj)
        m.eq_data[ix.eq_weld, 0:3] = 0.0
        m.eq_data[ix.eq_weld, 3:6] = rel
        m.eq_data[ix.eq_weld, 6:10] = conj
        m.eq_data[ix.eq_weld, 10] = 1.0
        d.eq_active[ix.eq_joint] = 0
        d.eq_active[ix.eq_weld] = 1
        self._jig = False
        if place:
            mujoco.mj_forward(m, d)
            self._restart_sensors()

    def release_body(self) -> None:
        """Let go of a :meth:`hold_body` hold (the robot falls freely from where it is)."""
        self._require_model()
        self.data.eq_active[self.idx.eq_weld] = 0

    # ------------------------------------------------------------------ disturbances / faults
    def set_external_wrench(
        self, force_n: Any = (0.0, 0.0, 0.0), torque_nm: Any = (0.0, 0.0, 0.0)
    ) -> None:
        """A push on the robot body (world frame, at the body CoM) held until changed."""
        self._require_model()
        self.data.xfrc_applied[self.idx.body, :3] = np.asarray(force_n, float).reshape(3)
        self.data.xfrc_applied[self.idx.body, 3:] = np.asarray(torque_nm, float).reshape(3)

    def clear_external_wrench(self) -> None:
        self.set_external_wrench()

    def cut_wire(self, i: int, reason: str = "cut") -> None:
        """Make wire ``i`` limp for good (its rope limit is removed); the spool runs free.
        Only the truth says so (:attr:`SimTruth.snapped`): like a real wire module, the
        backend reports nothing, and the trial's detector must find it from the encoders
        (:class:`ramiel_lab.sensing.SnapDetector`)."""
        self._require_model()
        if not self._snapped[i]:
            self._snapped[i] = True
            self._any_snapped = True
            self.model.tendon_limited[self.idx.tendon[i]] = 0
            self._plant_events.append(f"wire {i} {reason}")

    @property
    def faults(self) -> tuple[str, ...]:
        """What the backend itself reports: simulator failures, bad commands."""
        return tuple(self._faults)

    @property
    def plant_events(self) -> tuple[str, ...]:
        """What happened to the simulated robot (truth: a snapped wire, ...)."""
        return tuple(self._plant_events)

    # ------------------------------------------------------------------ command / step
    def _command(self, cmd: Command) -> AppliedCommand:
        vals = np.asarray(cmd.values, float)
        if not all(map(math.isfinite, vals.tolist())):  # six floats: cheaper than numpy's
            self._fault("non-finite command")
        if cmd.mode is CommandMode.TENSION:
            req = vals / self.gear
        elif cmd.mode is CommandMode.CURRENT:
            req = vals.copy()
        else:  # pragma: no cover
            raise ValueError(f"unknown command mode {cmd.mode}")
        # the transport delay: the drives get it command_delay_ticks control ticks later
        self._pending.append((self._tick + self.command_delay_ticks, req))
        req = self._current_due()
        # the torque-speed clamp at the current spool speed (RobotParams.current_limits_a),
        # on floats as in physics_steps (the same operations as the numpy formula)
        k_emf, i_max, i_stall = self._emf
        gear = self.gear
        cur, ten, clipped = [], [], []
        for r, v in zip(req.tolist(), self.data.qvel[self._dof_ix].tolist(), strict=True):
            i_emf = k_emf * v
            c = min(max(r, max(-i_max, -i_stall - i_emf)), min(i_max, i_stall - i_emf))
            cur.append(c)
            ten.append(c * gear)
            clipped.append(abs(c - r) > 1e-9)
        return AppliedCommand(current_a=np.array(cur), tension_n=np.array(ten),
                              clipped=np.array(clipped))

    def _set_current(self, current_a: np.ndarray) -> None:
        """What the drives apply from now on (zero: also forget the queued commands)."""
        self._cmd_current = np.array(current_a, float)
        if not self._cmd_current.any():
            self._pending.clear()

    def _current_due(self) -> np.ndarray:
        """The request the drives work on in this tick's step (the latest one arrived)."""
        cur = self._cmd_current
        for due, c in self._pending:
            if due > self._tick:
                break
            cur = c
        return cur

    def _step(self) -> None:
        self._require_model()
        while self._pending and self._pending[0][0] <= self._tick:
            self._cmd_current = self._pending.popleft()[1]
        self.physics_steps(self.n_substeps)
        self._tick += 1
        if getattr(self, "_viewer", None) is not None:
            self._viewer_sync()

    # ------------------------------------------------------------------ viewer (viewer=true)
    def open_viewer(self) -> None:
        """Open MuJoCo's passive viewer on this simulation (``ramiel-lab run … viewer=true``).

        While it is open the simulation is paced to real time and the viewer is synced at
        ~60 Hz; closing the window lets the trial run on at full speed. Needs a display:
        without one (no ``DISPLAY``/``WAYLAND_DISPLAY`` on Linux) this raises
        :class:`ConfigError` with a one-line message. Not used in CI."""
        import os
        import time

        self._require_model()
        problem = missing_display()
        if problem:
            raise ConfigError(problem)
        if not _display_usable():  # MuJoCo's viewer would end the process on a dead display
            raise ConfigError(
                "viewer=true: cannot open the display "
                f"{os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY')!r}"
                " (GLFW could not initialise); drop viewer=true or fix the display"
            )
        try:
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
        except Exception as e:  # noqa: BLE001 - GL/display problems vary by platform
            raise ConfigError(
                f"viewer=true: MuJoCo's viewer could not open ({type(e).__name__}: {e})"
            ) from None
        self._viewer_wall0 = time.monotonic() - float(self.data.time)
        self._viewer_last = 0.0

    def _viewer_sync(self) -> None:
        import time

        v = self._viewer
        if not v.is_running():
            self.close_viewer()
            return
        now = time.monotonic()
        lag = (self._viewer_wall0 + float(self.data.time)) - now
        if lag > 0:
            time.sleep(lag)  # real-time pace while watching
        if now - self._viewer_last > 1.0 / 60.0:
            v.sync()
            self._viewer_last = now

    def close_viewer(self) -> None:
        v = getattr(self, "_viewer", None)
        self._viewer = None
        if v is not None:
            try:
                v.close()
            except Exception:  # noqa: BLE001
                pass

    def physics_steps(self, n: int) -> None:
        """Advance ``n`` physics steps with the current command (the torque-speed clamp in
        every step); leaves the data forward-consistent. Used by ``step()`` and tests.

        The per-step clamp is :meth:`RobotParams.current_limits_a` on Python floats (the
        same operations; six-element numpy calls cost more than the arithmetic)."""
        m, d = self.model, self.data
        qvel, sens = d.qvel, d.sensordata
        dof, tadr = self._dof_ix, self._tadr_ix
        req = self._cmd_current.tolist()
        k_emf, i_max, i_stall = self._emf
        brk = self.breaking_tension_n
        plant = self.plant if self.plant is not None and self.plant.active else None
        cur: list[float] | None = None
        for k in range(n):
            cur = []
            for r, v in zip(req, qvel[dof].tolist(), strict=True):
                i_emf = k_emf * v
                lo = max(-i_max, -i_stall - i_emf)
                hi = min(i_max, i_stall - i_emf)
                cur.append(min(max(r, lo), hi))
            d.ctrl[:] = cur
            if plant is not None:
                plant.apply(d)  # friction, rope compliance, tether (plugins/mujoco/plant.py)
            mujoco.mj_step2(m, d)
            if max(sens[tadr].tolist()) > brk:
                ten = sens[tadr]
                for i in np.flatnonzero(ten > brk):
                    self.cut_wire(int(i), reason="snapped")
            if k + 1 < n:
                mujoco.mj_step1(m, d)
        if cur is not None:
            self._applied_current = np.array(cur)
        mujoco.mj_forward(m, d)
        self._reading = None  # a new state: the next read() samples the sensors
        self._check_health("physics step")

    # ------------------------------------------------------------------ read
    def _read(self) -> SensorReading:
        """The sensors at this tick (sampled once per state: repeated reads repeat it)."""
        self._require_model()
        if self._reading is not None:
            return self._reading
        d, ix, sn = self.data, self.idx, self.sensors
        t = float(d.time)
        sens = d.sensordata
        enc, speed = sn.encoders(d.qpos[self._sq_ix], d.qvel[self._dof_ix],
                                 self.encoder_offset_m)
        cur = sn.currents(self._applied_current)
        acc, gyro = sn.imu(t, sens[ix.acc_adr:ix.acc_adr + 3],
                           sens[ix.gyro_adr:ix.gyro_adr + 3])
        if sn.t265_due(t):  # a sample every 5th tick: the true state only then
            cam = sn.t265(t, d.xpos[ix.body], d.xquat[ix.body], self._body_vel_world())
        else:
            cam = sn.t265(t, None, None, None)
        # one copy of the small fields (views of it), not five
        buf = np.concatenate((acc, gyro, cam.vel_mps, cam.pos_m, cam.quat))
        self._reading = SensorReading(
            t_s=t,
            winding_m=enc,
            winding_speed_mps=speed,
            current_a=cur,
            tension_est_n=self.rope_force(cur, speed),
            imu_acc_mps2=buf[0:3],
            imu_gyro_radps=buf[3:6],
            body_vel_mps=buf[6:9],
            body_pos_m=buf[9:12],
            body_quat=buf[12:16],
            t265_t_s=cam.t_s,
            truth=self.truth(),
            faults=tuple(self._faults),
        )
        return self._reading

    def truth(self) -> SimTruth:
        """Ground truth at the current state (consistent: data is forward-fresh)."""
        d, ix = self.data, self.idx
        qpos = d.qpos.copy()  # one copy; the fields below are views of it
        s = qpos[self._sq_ix]
        foot, body = self._contacts()
        b = ix.body
        # one buffer for the small fields (views of it), not a copy each
        buf = np.concatenate((d.subtree_com[b], d.xpos[b], d.xquat[b],
                              d.sensordata[self._tadr_ix], d.qvel[self._jdof_ix]))
        return SimTruth(
            q=qpos[self._jq_ix],
            qd=buf[10 + N_WIRES:],
            foot_contact=foot,
            cog_m=buf[0:3],
            body_pos_m=buf[3:6],
            body_quat=buf[6:10],
            wire_tension_n=buf[10:10 + N_WIRES],
            wire_path_m=d.ten_length[self._ten_ix] - ix.d0_m - s,
            winding_m=s,
            body_contact=body,
            snapped=(tuple(i for i, cut in enumerate(self._snapped.tolist()) if cut)
                     if self._any_snapped else ()),
            **self._plant_truth(),
        )

    def _plant_truth(self) -> dict[str, Any]:
        p = self.plant
        if p is None:
            return {}
        return {"tether_force_n": p.tether_force_n.copy(),
                "motor_side_tension_n": p.motor_side_tension_n.copy()}

    def _contacts(self) -> tuple[bool, bool]:
        """(foot on the floor, another robot geom on the floor) from the contact list."""
        d, ix = self.data, self.idx
        n = d.ncon
        if n == 0:
            return False, False
        floor, foot_g = ix.floor_geom, ix.foot_geom
        foot = body = False
        for g0, g1 in d.contact.geom[:n].tolist():  # a few contacts: floats beat numpy
            if g0 == floor:
                other = g1
            elif g1 == floor:
                other = g0
            else:
                continue
            if other == foot_g:
                foot = True
            else:
                body = True
        return foot, body

    def _body_vel_world(self) -> np.ndarray:
        d, ix = self.data, self.idx
        v_site = d.sensordata[ix.vel_adr : ix.vel_adr + 3]
        return d.site_xmat[ix.imu_site].reshape(3, 3) @ v_site

    def _restart_sensors(self) -> None:
        """A new still state (reset, jig, reseat, placed body): the sensors start over."""
        d, ix = self.data, self.idx
        self.sensors.restart(float(d.time), d.xpos[ix.body], d.xquat[ix.body],
                             self._body_vel_world())
        self.rope_force.reset()
        self._reading = None

    # ------------------------------------------------------------------ health
    def warning_counts(self) -> dict[str, int]:
        """Non-zero MuJoCo warning counters of the data."""
        out = {}
        for name, w in mujoco.mjtWarning.__members__.items():
            if name == "mjNWARNING":
                continue
            n = int(self.data.warning[int(w)].number)
            if n:
                out[name] = n
        return out

    def _check_health(self, what: str) -> None:
        d = self.data
        bad = None
        # a NaN or inf anywhere makes the sum non-finite (on floats: ndarray.sum and .any
        # go through numpy's Python-level wrappers, several µs a call)
        if not math.isfinite(sum(d.qpos.tolist()) + sum(d.qvel.tolist())):
            bad = "non-finite state"
        elif self._check_warnings and any(d.warning.number.tolist()):
            w = self.warning_counts()
            if w:
                bad = "MuJoCo warnings " + ", ".join(f"{k}={v}" for k, v in w.items())
        if bad:
            self._fault(f"simulation unstable during {what}: {bad}")

    def _fault(self, msg: str) -> None:
        self._cmd_current = np.zeros(N_WIRES)
        if self.data is not None:
            self.data.ctrl[:] = 0.0
        self._faults.append(msg)
        raise BackendFault(f"{self.name}: {msg}")

    def _require_model(self) -> None:
        if self.model is None:
            raise BackendStateError(f"{self.name}: not connected")

    def describe(self) -> dict[str, Any]:
        return {
            "backend": self.name,
            "mujoco_version": mujoco.__version__,
            "model_hash": self.xml_hash,
            "physics_rate_hz": float(self.cfg.physics_rate_hz),
            "control_rate_hz": 1.0 / self.control_dt_s,
            "substeps": self.n_substeps,
            "integrator": str(self.cfg.integrator),
            "instance_seed": int(self.robot.cfg.instance.seed),
            "encoder_offset_m": [float(x) for x in self.encoder_offset_m],
            "initial_slack_m": [float(x) for x in self.initial_slack_m],
            **(self.plant.describe() if self.plant is not None else {"plant": self.plant_cfg.name}),
        }
