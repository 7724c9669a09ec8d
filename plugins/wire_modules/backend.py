"""``backend=wire_modules``: the real robot over CAN (python-can), or its emulator.

The :class:`ramiel_lab.backend.Backend` lifecycle mapped onto ros2_control's:

- configure = ``connect()``: the buses up (load within budget), the emulator started on
  ``interface=virtual``, a heartbeat from every node, none in FAULT; no torque.
- activate = ``enable()``: SET_STATE CLOSED_LOOP to every module; COMMAND frames from now.
- deactivate = ``disable()``: zero-current COMMAND and SET_STATE IDLE to every module.
- error = a safety trip (:mod:`plugins.wire_modules.safety`): e-stop, IDLE, zero
  current from the same period on, the reason in :attr:`SensorReading.faults` (the trial
  ends ``status=fault`` with it); the sensors still read and the data is kept.
- ``shutdown()``: idempotent, IDLE to every module, log closed, buses released.

Pacing: a monotonic clock, injectable. ``pacing=lockstep`` (default on ``virtual``):
``step()`` runs one emulator period and returns, as fast as the CPU allows; ``realtime``:
``step()`` waits for the next 1/control_rate_hz deadline on ``time.monotonic``, counts
missed deadlines and records the wake-up jitter (p50/p99 in the trial summary).

``AppliedCommand`` is what was sent (the quantised COMMAND setpoints); the feedback's
current is what the drive applied. :attr:`SensorReading.truth` is None.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import can
import numpy as np

from ramiel_lab.backend import AppliedCommand, Backend, Command, CommandMode, SensorReading
from ramiel_lab.errors import BackendFault, ConfigError
from ramiel_lab.robot import N_WIRES, RobotParams
from ramiel_lab.schemas import as_dataclass
from ramiel_lab.sensing import RopeForceEstimator

from . import protocol as p
from . import safety
from .bus import CanBuses
from .clock import LockstepClock, RealClock
from .config import INJECTIONS, PACINGS, POSE_SOURCES, WireModulesBackendConfig
from .pose import (
    EmulatedPoseSource,
    LinkPoseSource,
    NoPoseSource,
    PoseSource,
    RealSensePoseSource,
)
from .topology import bus_loads, check_bus_budget, topology

log = logging.getLogger("ramiel_lab.wire_modules")

_CURRENT_LSB_A = 0.002  # COMMAND.current_x_sp resolution (the DBC's scale)
_ENABLE_GRACE_TICKS = 3  # periods a module may take to report CLOSED_LOOP after enable


class WireModulesBackend(Backend):
    """The real robot over CAN (python-can); backend.interface=virtual: its emulator."""

    name = "wire_modules"
    config_schema = WireModulesBackendConfig
    is_simulation = False  # truth is None, even on the emulator
    #: connect() refuses a no-go (``ramiel-lab check`` clears it to report the table)
    raise_on_no_go = True

    def __init__(self, cfg: Any, robot: RobotParams, *, control_rate_hz: float,
                 rng: np.random.Generator, plant: Any = None, clock: Any = None) -> None:
        super().__init__(cfg, robot, control_rate_hz=control_rate_hz, rng=rng, plant=plant)
        c = self.cfg = as_dataclass(cfg, WireModulesBackendConfig)
        self.control_rate_hz = float(control_rate_hz)
        self.node_bus = topology(c)
        check_bus_budget(c, self.control_rate_hz)
        self.virtual = c.interface == "virtual"
        pacing = c.pacing if c.pacing != "auto" else ("lockstep" if self.virtual
                                                       else "realtime")
        # lockstep on a real interface: with `ramiel-lab emulate` in another process, one
        # period per TICK over the bus (link.py); a real robot never answers it
        self.bus_lockstep = pacing == "lockstep" and not self.virtual and clock is None
        self.clock = clock if clock is not None else (
            LockstepClock(self.control_dt_s) if pacing == "lockstep" else RealClock())
        m = robot.cfg.motor
        self.k_f = robot.wire_force_per_amp_n
        self.m_per_count = 2.0 * np.pi / float(m.encoder_counts_per_rev) \
            / robot.motor_rad_per_wire_m
        self.limits = safety.Limits(
            max_feedback_age_s=c.max_feedback_age_ms / 1e3,
            heartbeat_timeout_s=c.heartbeat_missed_periods * p.cycle_time_s(1, p.Cmd.HEARTBEAT),
            max_overruns=int(c.max_overruns), max_tension_est_n=float(c.max_tension_est_n),
            over_tension_ticks=3, max_tension_n=float(robot.cfg.wire.max_tension_n),
            max_current_a=float(c.max_current_a), q_min=robot.q_min, q_max=robot.q_max,
            joint_margin=float(c.joint_margin))
        self.rope_force = RopeForceEstimator(robot, self.control_dt_s)
        self.buses: CanBuses | None = None
        self.emulator: Any = None
        self.pose: PoseSource | None = None
        self._codecs = p.codecs()
        self._fb_codec = {(n, j): self._codecs[p.can_id(n, cmd)] for n in p.MODULE_NODES
                          for j, cmd in enumerate((p.Cmd.FEEDBACK_A, p.Cmd.FEEDBACK_B))}
        self._cmd_codec = {n: self._codecs[p.can_id(n, p.Cmd.COMMAND)] for n in p.MODULE_NODES}
        self._handlers: dict[tuple[int, int], tuple[Any, Any]] = {}
        self._build_handlers()
        # what the feedback said (per wire)
        self.raw_pos = np.zeros(N_WIRES, np.int64)
        self.counts = np.zeros(N_WIRES, np.int64)
        self._seen = np.zeros(N_WIRES, bool)
        self.speed = np.zeros(N_WIRES)
        self.current = np.zeros(N_WIRES)
        self.fb_rx_t = np.full(N_WIRES, -np.inf)
        self.fb_echo = np.zeros(N_WIRES, int)
        self.fb_enabled = np.zeros(N_WIRES, bool)
        self.fb_fault = np.zeros(N_WIRES, bool)
        self.fb_limited = np.zeros(N_WIRES, bool)
        self.imu_acc = np.zeros(3)
        self.imu_gyro = np.zeros(3)
        self.imu_rx_t = -np.inf
        self.hb_t: dict[int, float] = {}
        self.hb_state: dict[int, int] = {}
        self.hb_error: dict[int, int] = {}
        self.firmware: dict[int, tuple[int, int, int]] = {}
        # what was sent
        self.seq = 0
        self._sent_t = np.full(16, np.nan)  # when the COMMAND with seq k went out
        self._commanding = False
        self._arm_pending = False  # enable()d: CLOSED_LOOP is sent with the first COMMAND
        self._ticks_enabled = 0
        self._tick = 0
        self._reading: SensorReading | None = None
        # safety
        self._faults: list[str] = []
        self.trip_reason = ""
        self.trip_tick: int | None = None
        self._over_tension = safety.OverTension(self.limits)
        self._overruns = safety.Overruns(self.limits)
        self._jig_moved = False  # robot: the operator has set the check pose
        self._calibration: Any = None
        self._kin: Any = None
        self._q_est: np.ndarray | None = None
        # pacing statistics (real clock)
        self._deadline = 0.0
        self.deadline_misses = 0
        self.ticks_paced = 0
        self._jitter_s: list[float] = []

    # ------------------------------------------------------------------ config checks
    @classmethod
    def check_config(cls, cfg: Any) -> None:
        """Range checks and the bus-load budget, before anything opens (ConfigError)."""
        from ramiel_lab import validation as v

        b = "backend"
        v.number(cfg, f"{b}.bus_load_budget", gt=0, le=(1.0, "1"))
        v.number(cfg, f"{b}.max_tension_n", gt=0)
        v.number(cfg, f"{b}.max_current_a", gt=0, le=(63.75, "63.75 (the DBC's limit)"))
        v.number(cfg, f"{b}.max_feedback_age_ms", gt=0)
        v.number(cfg, f"{b}.hold_tension_n", ge=0)
        v.number(cfg, f"{b}.max_overruns", ge=1, integer=True)
        v.number(cfg, f"{b}.heartbeat_missed_periods", ge=1, integer=True)
        v.choice(cfg, f"{b}.pacing", PACINGS)
        v.choice(cfg, f"{b}.pose_source", POSE_SOURCES)
        v.choice(cfg, f"{b}.emulator.inject", INJECTIONS)
        v.number(cfg, f"{b}.emulator.watchdog_ms", gt=0)
        v.number(cfg, f"{b}.link_timeout_s", gt=0)
        c = as_dataclass(cfg.backend, WireModulesBackendConfig)
        topology(c)
        check_bus_budget(c, float(v.get(cfg, "control_rate_hz")))
        if c.pose_source == "emulated" and c.interface != "virtual" and \
                c.pacing != "lockstep":
            raise ConfigError("backend.pose_source=emulated needs backend.interface=virtual "
                              "(or backend.pacing=lockstep with `ramiel-lab emulate`); on the "
                              "robot use backend.pose_source=realsense")

    @classmethod
    def preflight_check(cls, cfg: Any, echo: Any = print) -> bool:
        """``ramiel-lab check``: print the go/no-go table; True on go."""
        from .check import preflight_rows, print_table

        return print_table(preflight_rows(cfg, cls), echo)

    @classmethod
    def emulate(cls, cfg: Any, echo: Any = print, duration_s: float | None = None) -> None:
        """``ramiel-lab emulate``: serve the emulated modules on ``backend.interface`` /
        ``backend.buses`` to another process, on the real clock, until Ctrl-C."""
        from .emulator import serve

        serve(cfg, echo=echo, duration_s=duration_s)

    @classmethod
    def auto_calibrates(cls, backend_cfg: Any) -> bool:
        """On the emulator the jig is applied by the emulator: calibrate automatically."""
        return str(backend_cfg.get("interface", "")) == "virtual" \
            if hasattr(backend_cfg, "get") else getattr(backend_cfg, "interface", "") == "virtual"

    # ------------------------------------------------------------------ lifecycle hooks
    def _connect(self) -> None:
        try:
            self._configure()
        except BaseException:  # connect() failed: the base class will not call _shutdown
            self._shutdown()
            raise

    def _configure(self) -> None:
        c = self.cfg
        suffix = f"-{id(self):x}" if self.virtual else ""
        self.buses = CanBuses(c.interface, c.buses, channel_suffix=suffix, extra=c.bus_kwargs)
        self.buses.clock = self.clock
        self.buses.drop_ids = frozenset(
            [0] + [p.can_id(n, c) for n in p.MODULE_NODES
                   for c in (p.Cmd.COMMAND, p.Cmd.SET_STATE, p.Cmd.CLEAR_ERRORS)])
        if self.bus_lockstep:
            from .link import Link

            self.buses.link = Link(len(self.buses.buses), "host")
            self._hello()
            self._tick_link(0, float(c.link_timeout_s))  # hello: the emulator powers on
        if self.virtual:
            from .emulator import Emulator

            self.emulator = Emulator(c, self.robot, control_rate_hz=self.control_rate_hz,
                                     rng=self.rng, plant=self.plant_cfg,
                                     channels=self.buses.channels, clock=self.clock)
            self.emulator.start()
        source = c.pose_source if c.pose_source != "auto" else (
            "emulated" if self.emulator is not None or self.bus_lockstep else "realsense")
        if source == "emulated":
            if self.emulator is not None:
                self.pose = EmulatedPoseSource(self.emulator)
            elif self.buses.link is not None:
                self.pose = LinkPoseSource(self.buses.link)
            else:
                raise ConfigError("backend.pose_source=emulated needs backend.interface="
                                  "virtual or backend.pacing=lockstep")
        elif source == "realsense":
            self.pose = RealSensePoseSource()
        else:
            self.pose = NoPoseSource()
        self._wait_for_nodes(float(c.configure_timeout_s))
        problems = [f"{row[0]}: {row[2]}" for row in self.go_no_go() if not row[1]]
        if problems and self.raise_on_no_go:
            raise BackendFault(f"{self.name}: configure failed (no-go): {'; '.join(problems)}")
        self._reading = self._make_reading()

    def _hello(self) -> None:
        """Before TICK 0: this trial's seed and plant hash to the emulator (link.py), so
        it powers on the host's robot, not one of its own config."""
        from .link import HELLO_ID, PLANT_ID, encode_seed, plant_hash

        assert self.buses is not None and self.buses.link is not None
        # the runner's generator is default_rng(cfg.seed): its entropy is the seed
        seed = getattr(self.rng.bit_generator, "seed_seq", None)
        entropy = getattr(seed, "entropy", None)
        if not isinstance(entropy, int) or not 0 <= entropy < 2 ** 64:
            raise ConfigError(f"{self.name}: backend.pacing=lockstep across processes needs "
                              "a generator made by numpy.random.default_rng(seed), "
                              "0 <= seed < 2**64 (the emulator draws the same noise)")
        self.link_seed = entropy
        for arb, data in ((HELLO_ID, encode_seed(entropy)),
                          (PLANT_ID, plant_hash(self.plant_cfg))):
            self.buses.send_link(0, arb, data)
            self.buses.link.count_link_tx(0)  # counted in TICK 0: a lost one is found

    def _tick_link(self, tick: int, timeout_s: float) -> None:
        """Lock-step across processes: TICK ``tick`` on every bus, then take frames
        until the emulator's TOCK of it and every frame it announces are here."""
        import time

        from .link import TICK_ID, LinkError

        assert self.buses is not None and self.buses.link is not None
        link, buses = self.buses.link, self.buses
        for i in range(len(buses.buses)):
            buses.send_link(i, TICK_ID, link.marker(i, tick))
        t_end = time.monotonic() + timeout_s
        while True:
            self._receive()
            if link.refused is not None:
                from .link import plant_label

                for _ in range(20):  # its name is sent first; a late one, a moment more
                    if link.refused_name:
                        break
                    buses.wait(0.01)
                    self._receive()
                raise BackendFault(
                    f"{self.name}: the emulator refused this host: its plant is "
                    f"{link.refused_name or '?'}-{link.refused.hex()[:8]}, this trial's is "
                    f"{plant_label(self.plant_cfg)} (start `ramiel-lab emulate` with the "
                    "same plant=... and plant.* overrides as the run)")
            try:
                done = link.ready()
            except LinkError as e:
                raise BackendFault(f"{self.name}: lock-step with the emulator lost: {e}") \
                    from None
            if done is not None:
                try:
                    link.take()
                except LinkError as e:
                    raise BackendFault(f"{self.name}: lock-step with the emulator lost: "
                                       f"{e}") from None
                if done != tick:
                    raise BackendFault(f"{self.name}: lock-step with the emulator lost: "
                                       f"answer to tick {done}, expected {tick}")
                return
            if time.monotonic() > t_end:
                if tick == 0:
                    raise BackendFault(
                        f"{self.name}: no emulator answered on {self.cfg.interface} "
                        f"({', '.join(buses.channels)}) within {timeout_s:g} s "
                        "(backend.pacing=lockstep on a real interface needs `ramiel-lab "
                        "emulate` running with the same backend settings, e.g. `ramiel-lab "
                        "emulate backend=wire_modules_udp`)")
                raise BackendFault(f"{self.name}: the emulator did not finish tick {tick} "
                                   f"within {timeout_s:g} s: {link.waiting_for()}")
            buses.wait(0.005)

    def _wait_for_nodes(self, timeout_s: float) -> None:
        """Take frames until every node's heartbeat and every feedback has been seen."""
        import time

        t_end = time.monotonic() + timeout_s
        while True:
            self._receive()
            if len(self.hb_t) == len(self.node_bus) and self._seen.all():
                return
            if time.monotonic() > t_end:
                return
            time.sleep(0.001)

    def _enable(self) -> None:
        # armed: CLOSED_LOOP goes out with the first COMMAND, not now — the trial may take
        # longer than the modules' 20 ms watchdog before it sends one
        self._arm_pending = True
        self._ticks_enabled = 0

    def _disable(self) -> None:
        self._arm_pending = False
        if self.buses is None:
            return
        self._send_commands(np.zeros(N_WIRES), enable=False)
        self._send_all(p.Cmd.SET_STATE, (int(p.State.IDLE),))
        self._commanding = False

    def _shutdown(self) -> None:
        try:
            if self.buses is not None and self.buses.buses:
                try:
                    self._send_all(p.Cmd.SET_STATE, (int(p.State.IDLE),))
                except BackendFault:
                    pass
        finally:
            if self.buses is not None:
                self.buses.shutdown()
            if self.pose is not None:
                self.pose.close()
            if self.emulator is not None:
                self.emulator.shutdown()
                self.emulator = None
            self.buses = None

    # ------------------------------------------------------------------ trial hooks
    def attach_trial(self, run_dir: Path, calibration: Any = None) -> None:
        """The trial folder exists: the frame log starts there (with every frame since
        connect). With a calibration the joint estimate is range-checked every tick."""
        if self.cfg.log_frames and self.buses is not None:
            self.buses.start_log(Path(run_dir))
        if calibration is not None:
            from ramiel_lab.kinematics import WireKinematics

            self._calibration = calibration
            self._kin = WireKinematics(self.robot)

    def summary_fields(self) -> dict[str, Any]:
        """Columns for the trial summary: the loop's timing and the trip."""
        j = np.asarray(self._jitter_s) * 1e6
        return {"deadline_misses": int(self.deadline_misses),
                "ticks_paced": int(self.ticks_paced),
                "loop_jitter_p50_us": float(np.percentile(j, 50)) if j.size else None,
                "loop_jitter_p99_us": float(np.percentile(j, 99)) if j.size else None,
                "bus_load_max": float(max(bus_loads(self.cfg, self.control_rate_hz))),
                "safety_trip": self.trip_reason or None}

    # ------------------------------------------------------------------ jig (calibration)
    @property
    def jig_movable(self) -> bool:
        """The calibration's check pose: the emulator moves its jig; on the robot the
        operator sets the jig to the check pose when asked (:meth:`move_jig`)."""
        return True

    @property
    def operator_prompts(self) -> bool:
        """The operator confirms each calibration step (always on the robot; on the
        emulator unless ``backend.emulator.operator_answers``)."""
        return self.emulator is None or not bool(self.cfg.emulator.operator_answers)

    def attach_jig(self, q_jig: np.ndarray) -> None:
        """Robot: the operator fits the jig and confirms. Emulator: it fits it."""
        self._jig_moved = False
        if self.operator_prompts:
            self.confirm(f"fit the calibration jig (roll={q_jig[0]:+.3f} rad, pitch="
                         f"{q_jig[1]:+.3f} rad, slide={q_jig[2]:.3f} m) and confirm", abort=True)
        if self.emulator is not None:
            self.emulator.attach_jig(q_jig)
            self._receive()
            self._reading = self._make_reading(restart=True)

    def move_jig(self, q_jig: np.ndarray) -> None:
        """Emulator: the jig follows ``q_jig``. Robot: the first call after
        :meth:`attach_jig` asks the operator to set the jig to the calibration's check
        pose (``trial.check_pose``) and confirm; the later calls of the smooth move are
        ticks at the winding tension that take the slack up again."""
        if self.operator_prompts and not self._jig_moved:
            self._jig_moved = True
            self.confirm("set the jig to the calibration check pose (trial.check_pose) and "
                         "confirm", abort=True)
        if self.emulator is not None:  # (with prompts: the emulator's hands move it)
            self.emulator.move_jig(q_jig)

    def release_jig(self) -> None:
        if self.operator_prompts:
            self.confirm("remove the jig and seat the robot on its landing legs, then "
                         "confirm", abort=False)
        if self.emulator is not None:
            self.emulator.release_jig()
            self._receive()
            self._reading = self._make_reading(restart=True)

    def confirm(self, what: str, *, abort: bool = False) -> bool:
        """Ask the operator (``[y/N]`` on the terminal) with the drives idle meanwhile (a
        prompt outlasts the modules' 20 ms watchdog): torque comes back after the answer.
        ``abort``: a "no" raises BackendFault (the trial ends, nothing stored)."""
        import click

        was_on = self.enabled and self.buses is not None
        if was_on:
            self._send_commands(np.zeros(N_WIRES), enable=False)
            self._send_all(p.Cmd.SET_STATE, (int(p.State.IDLE),))
        try:
            ok = bool(click.confirm(f"operator: {what}", default=False))
        except click.Abort:
            ok = False
        if was_on:  # the idle pause must not read as stale feedback or a missed deadline
            self._arm_pending = True  # CLOSED_LOOP again with the next COMMAND
            self._sent_t[:] = np.nan
            self._commanding = False
            self._deadline = self.clock.now()
            self._receive()
        if not ok and abort:
            raise BackendFault(f"{self.name}: the operator did not confirm: {what}")
        return ok

    # ------------------------------------------------------------------ frames
    def _build_handlers(self) -> None:
        for node, bus in self.node_bus.items():
            if node == p.BODY_NODE:
                self._handlers[(bus, p.can_id(node, p.Cmd.IMU_ACC))] = (
                    self._codecs[p.can_id(node, p.Cmd.IMU_ACC)], self._on_acc)
                self._handlers[(bus, p.can_id(node, p.Cmd.IMU_GYRO))] = (
                    self._codecs[p.can_id(node, p.Cmd.IMU_GYRO)], self._on_gyro)
            else:
                for j, cmd in enumerate((p.Cmd.FEEDBACK_A, p.Cmd.FEEDBACK_B)):
                    w = 2 * (node - 1) + j
                    self._handlers[(bus, p.can_id(node, cmd))] = (
                        self._codecs[p.can_id(node, cmd)],
                        lambda v, now, w=w: self._on_feedback(w, v, now))
            self._handlers[(bus, p.can_id(node, p.Cmd.HEARTBEAT))] = (
                self._codecs[p.can_id(node, p.Cmd.HEARTBEAT)],
                lambda v, now, node=node: self._on_heartbeat(node, v, now))

    def _receive(self) -> None:
        assert self.buses is not None
        now = self.clock.now()
        for i, msg in self.buses.receive():
            if msg.is_error_frame:
                self._trip(f"bus {self.buses.channels[i]}: error frame")
                continue
            h = self._handlers.get((i, msg.arbitration_id))
            if h is None:
                node, cmd = p.split_id(msg.arbitration_id)
                if msg.arbitration_id in self._codecs:
                    what = (f"frame {p.message_name(node, cmd)} (id 0x{msg.arbitration_id:03x}) "
                            f"on bus {self.buses.channels[i]}, where no such sender is")
                else:
                    what = (f"unknown id 0x{msg.arbitration_id:03x} on bus "
                            f"{self.buses.channels[i]}")
                self._trip(f"malformed frame: {what}")
                continue
            try:
                vals = h[0].decode(bytes(msg.data))
            except p.MalformedFrame as e:
                self._trip(f"malformed frame on bus {self.buses.channels[i]}: {e}")
                continue
            h[1](vals, now)

    def _on_feedback(self, w: int, v: tuple[Any, ...], now: float) -> None:
        pos, speed, cur, echo, enabled, limited, fault, _estop = v
        if self._seen[w]:  # 24-bit position: unwrap against the last one
            d = (pos - self.raw_pos[w] + (1 << 23)) % (1 << 24) - (1 << 23)
            self.counts[w] += d
        else:
            self.counts[w] = pos
            self._seen[w] = True
        self.raw_pos[w] = pos
        self.speed[w] = speed
        self.current[w] = cur
        self.fb_echo[w] = echo
        self.fb_enabled[w] = bool(enabled)
        self.fb_limited[w] = bool(limited)
        self.fb_fault[w] = bool(fault)
        self.fb_rx_t[w] = now

    def _on_heartbeat(self, node: int, v: tuple[Any, ...], now: float) -> None:
        err, state, *fw = v
        self.hb_t[node] = now
        self.hb_state[node] = int(state)
        self.hb_error[node] = int(err)
        self.firmware[node] = (int(fw[0]), int(fw[1]), int(fw[2]))

    def _on_acc(self, v: tuple[Any, ...], now: float) -> None:
        self.imu_acc[:] = v[:3]
        self.imu_rx_t = now

    def _on_gyro(self, v: tuple[Any, ...], now: float) -> None:
        self.imu_gyro[:] = v[:3]

    def _send_all(self, cmd: int, values: tuple[float, ...]) -> None:
        assert self.buses is not None
        for node, bus in self.node_bus.items():
            if node != p.BODY_NODE:
                self.buses.send(bus, p.can_id(node, cmd), self._codecs[
                    p.can_id(node, cmd)].encode(values))

    def _send_commands(self, current_a: np.ndarray, enable: bool = True) -> None:
        assert self.buses is not None
        self.seq = (self.seq + 1) % 16
        self._sent_t[self.seq] = self.clock.now()
        limit = float(self.cfg.max_current_a)
        for node, bus in self.node_bus.items():
            if node == p.BODY_NODE:
                continue
            w = 2 * (node - 1)
            self.buses.send(bus, p.can_id(node, p.Cmd.COMMAND), self._cmd_codec[node].encode(
                (current_a[w], current_a[w + 1], int(enable), int(enable), p.MODE_CURRENT,
                 self.seq, limit)))

    # ------------------------------------------------------------------ command / step
    def _command(self, cmd: Command) -> AppliedCommand:
        if self.trip_reason:  # the safe state holds whatever is asked
            hold = np.full(N_WIRES, self.cfg.hold_tension_n / self.k_f)
            cur = _quantise(hold)
            self._send_safe(cur)
            return AppliedCommand(cur, cur * self.k_f, np.ones(N_WIRES, bool))
        tension = cmd.mode is CommandMode.TENSION
        refused = safety.check_command(cmd.values, tension, self.limits)
        if refused:
            self._trip(refused)
            raise BackendFault(f"{self.name}: {refused}")
        vals = np.asarray(cmd.values, float)
        req = vals / self.k_f if tension else vals.copy()
        cap = min(float(self.cfg.max_current_a), float(self.cfg.max_tension_n) / self.k_f)
        cur = _quantise(np.clip(req, -cap, cap))
        if self._arm_pending:  # activate: the modules go CLOSED_LOOP with this COMMAND
            self._arm_pending = False
            self._send_all(p.Cmd.SET_STATE, (int(p.State.CLOSED_LOOP),))
            self._ticks_enabled = 0
        self._send_commands(cur)
        self._commanding = True
        return AppliedCommand(cur, cur * self.k_f, np.abs(cur - req) > _CURRENT_LSB_A)

    def _send_safe(self, cur: np.ndarray) -> None:
        try:
            self._send_commands(cur, enable=bool(np.any(cur)))
        except BackendFault as e:  # the bus is gone: nothing more to send
            log.error("%s", e)

    def _step(self) -> None:
        clock = self.clock
        if not clock.realtime:
            clock.advance()
            if self.emulator is not None:
                self.emulator.service()
            elif self.bus_lockstep:
                self._tick_link(round(clock.now() / self.control_dt_s),
                                float(self.cfg.link_timeout_s))
        else:
            if self.emulator is not None:  # in-thread emulator: its cycle is in the tick
                self.emulator.service()
            if self.ticks_paced == 0 and self._tick == 0:
                self._deadline = clock.now()
            self._deadline += self.control_dt_s
            late = clock.now() > self._deadline
            woke = clock.sleep_until(self._deadline)
            self._jitter_s.append(woke - self._deadline)
            self.ticks_paced += 1
            if late:
                self.deadline_misses += 1
                self._deadline = woke  # resynchronise: no burst of catch-up ticks
            reason = self._overruns.check(late)
            if reason:
                self._trip(reason)
        self._tick += 1
        if self.enabled:
            self._ticks_enabled += 1
        self._receive()
        self._reading = self._make_reading()
        self._check(self._reading)

    def _check(self, r: SensorReading) -> None:
        if self.trip_reason:
            return
        now = self.clock.now()
        lim = self.limits
        echo_t = self._sent_t[self.fb_echo] if self._commanding else np.full(N_WIRES, np.nan)
        reason = (safety.feedback_age(now, self.fb_rx_t, echo_t, lim)
                  or safety.heartbeats(now, self.hb_t, lim)
                  or safety.bus_states(self.buses.states() if self.buses else [],
                                       self.buses.channels if self.buses else [])
                  or safety.module_faults(self.hb_state, self.hb_error, self.fb_fault)
                  or self._over_tension.check(r.tension_est_n))
        if reason is None and self.enabled and self._commanding and \
                self._ticks_enabled > _ENABLE_GRACE_TICKS and not self.fb_enabled.all():
            w = int(np.flatnonzero(~self.fb_enabled)[0])
            reason = f"module {w // 2 + 1} is not in CLOSED_LOOP (wire {w} not enabled)"
        if reason is None and self._kin is not None:
            reason = self._check_joints(r)
        if reason:
            self._trip(reason)

    def _check_joints(self, r: SensorReading) -> str | None:
        """One Gauss-Newton step per tick from the last estimate (the trial's EKF is not
        the backend's to read): the pose that fits the six calibrated wire lengths."""
        cal, kin = self._calibration, self._kin
        lengths = cal.wire_lengths(r.winding_m)
        q = self._q_est if self._q_est is not None else \
            np.array([0.0, 0.0, float(self.robot.cfg.seated_slide_m)])
        res = kin.lengths(q) - lengths
        jac = kin.jacobian(q)
        dq, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        self._q_est = q + dq
        return safety.joints(self._q_est, self.limits)

    def _trip(self, reason: str) -> None:
        """The safe state, now: e-stop on every bus (limp), every module IDLE, zero current
        (or backend.hold_tension_n) in every COMMAND from here on; the reason becomes the
        reading's fault (status=fault). Never raises: the bus may be the thing that failed."""
        if self.trip_reason:
            return
        self.trip_reason = reason
        self.trip_tick = self._tick
        self._faults.append(f"{self.name}: {reason}")
        log.error("safety trip: %s", reason)
        if self.buses is None:
            return
        hold = float(self.cfg.hold_tension_n)
        for i in range(len(self.buses.buses)):
            try:
                if hold <= 0:
                    self.buses.send(i, p.can_id(p.BROADCAST_NODE, p.Cmd.ESTOP),
                                    self._codecs[0].encode((1,)))
            except BackendFault as e:
                log.error("%s", e)
        self._send_safe(_quantise(np.full(N_WIRES, hold / self.k_f)))
        if hold <= 0:
            try:
                self._send_all(p.Cmd.SET_STATE, (int(p.State.IDLE),))
            except BackendFault as e:
                log.error("%s", e)
        if self._reading is not None:
            self._reading = self._make_reading(reuse=self._reading)

    # ------------------------------------------------------------------ read
    def _read(self) -> SensorReading:
        if self._reading is None:
            self._reading = self._make_reading()
        return self._reading

    def _make_reading(self, restart: bool = False,
                      reuse: SensorReading | None = None) -> SensorReading:
        if reuse is not None:
            from dataclasses import replace

            return replace(reuse, faults=tuple(self._faults))
        if restart:
            self.rope_force.reset()
        now = self.clock.now()
        winding = self.counts * self.m_per_count
        speed = self.speed.copy()
        cur = self.current.copy()
        assert self.pose is not None
        cam = self.pose.sample(now)
        return SensorReading(
            t_s=now, winding_m=winding, winding_speed_mps=speed, current_a=cur,
            tension_est_n=self.rope_force(cur, speed), imu_acc_mps2=self.imu_acc.copy(),
            imu_gyro_radps=self.imu_gyro.copy(), body_vel_mps=cam.vel_mps.copy(),
            body_pos_m=cam.pos_m.copy(), body_quat=cam.quat.copy(), t265_t_s=cam.t_s,
            truth=None, faults=tuple(self._faults))

    # ------------------------------------------------------------------ go / no-go
    def go_no_go(self) -> list[tuple[str, bool, str]]:
        """The pre-flight rows (item, go, detail) from what the buses said so far."""
        rows: list[tuple[str, bool, str]] = []
        assert self.buses is not None
        loads = bus_loads(self.cfg, self.control_rate_hz)
        names = [b.channel for b in self.cfg.buses]
        for ch, st, load in zip(names, self.buses.states(), loads, strict=True):
            ok = st is can.BusState.ACTIVE and load <= self.cfg.bus_load_budget
            rows.append((f"bus {ch}", ok, f"{st.name.lower()}, load {load * 100:.0f} % "
                         f"(budget {self.cfg.bus_load_budget * 100:.0f} %)"))
        for node in sorted(self.node_bus):
            name = safety.node_name(node)
            if node not in self.hb_t:
                rows.append((f"{name} heartbeat", False, "none received"))
                continue
            fw = ".".join(str(x) for x in self.firmware.get(node, ()))
            state = p.State(self.hb_state[node]).name
            rows.append((f"{name} heartbeat", True, f"state {state}, firmware {fw}"))
            err = self.hb_error.get(node, 0)
            rows.append((f"{name} faults", err == 0 and state != "FAULT",
                         f"error word 0x{err:08x} ({safety.error_names(err)})"))
        for w in range(N_WIRES):
            rows.append((f"encoder {w}", bool(self._seen[w]),
                         f"{int(self.counts[w])} counts" if self._seen[w] else "no feedback"))
        estop = [n for n, e in self.hb_error.items() if e & p.ErrorBit.ESTOP]
        rows.append(("e-stop", not estop, "released" if not estop else
                     f"latched on {', '.join(safety.node_name(n) for n in estop)}"))
        return rows

    def encoders_counting(self, n_ticks: int = 20) -> list[tuple[str, bool, str]]:
        """Encoders alive: positions or speeds change over ``n_ticks`` idle periods (the
        noise of a live encoder, or a wire still settling)."""
        before = self.counts.copy()
        speeds = []
        for _ in range(n_ticks):
            self.step()
            speeds.append(self.speed.copy())
        moved = (self.counts != before) | (np.ptp(np.array(speeds), axis=0) > 0)
        return [(f"encoder {w} counting", bool(moved[w]),
                 "changing" if moved[w] else f"frozen at {int(self.counts[w])} counts")
                for w in range(N_WIRES)]

    def describe(self) -> dict[str, Any]:
        c = self.cfg
        loads = bus_loads(c, self.control_rate_hz)
        return {"backend": self.name, "interface": c.interface,
                "pacing": "realtime" if self.clock.realtime else "lockstep",
                "dbc_sha256": p.dbc_sha256(), "control_rate_hz": self.control_rate_hz,
                "buses": [{"channel": b.channel, "bitrate": b.bitrate, "fd": b.fd,
                           "modules": list(b.modules), "body": b.body,
                           "load": round(ld, 4)} for b, ld in zip(c.buses, loads, strict=True)],
                "firmware": {str(k): list(v) for k, v in self.firmware.items()},
                "max_tension_n": c.max_tension_n, "emulator": self.emulator is not None,
                "inject": c.emulator.inject if self.emulator is not None else None}

    @property
    def faults(self) -> tuple[str, ...]:
        return tuple(self._faults)


def _quantise(current_a: np.ndarray) -> np.ndarray:
    """The setpoint as the COMMAND frame carries it (2 mA steps)."""
    return np.round(np.asarray(current_a, float) / _CURRENT_LSB_A) * _CURRENT_LSB_A
