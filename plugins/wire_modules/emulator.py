"""The wire modules' firmware, emulated on a python-can bus and backed by the MuJoCo plant.

Each module answers exactly as the DBC says: it follows COMMAND frames in CLOSED_LOOP
(current clipped to the frame's ``current_limit`` and the drive's 50 A), sends
FEEDBACK_A/B every control period and a HEARTBEAT every 10 ms, latches FAULT on an e-stop,
a malformed frame or its watchdog (no COMMAND for ``watchdog_ms``, default 20), and clears
it on CLEAR_ERRORS. The body node sends the IMU frames. The T265 is a USB device: its
samples are handed over in-process (:meth:`Emulator.t265`), not on the bus.

Behind it is a :class:`plugins.mujoco.backend.MujocoBackend`, used only through its
public API (connect/enable/command/step/read, the jig, cut_wire): the same plant and
sensor models as ``backend=mujoco``, so the two backends differ only in transport — the
frames' quantisation (2 mA current, 0.5 mm/s speed, one encoder count, 0.01 m/s² and
1 mrad/s IMU). The command's one-period transport delay is the plant's
``command_delay_ticks`` on both (the emulator hands a COMMAND to the plant as it arrives).

Fault injection (``backend.emulator.inject``, from ``inject_at_s`` on, at module
``inject_module``): drop (no feedback), delay (feedback ``delay_ms`` late), freeze (the
same feedback bytes again), garbage (a frame with an id the DBC does not define),
bad_dlc (a feedback frame of the wrong length), wrong_node (another module's feedback id
on this bus), bus_off (an error frame, then silence), stop_heartbeat, snap (the plant cuts
the module's first wire), drive_fault (the module latches DRIVE_FAULT).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field, replace
from typing import Any

import can
import numpy as np

from ramiel_lab.backend import Command
from ramiel_lab.robot import N_WIRES, RobotParams

from . import protocol as p
from .bus import CanBuses
from .config import EmulatorConfig, WireModulesBackendConfig

_I_MAX_A = 50.0  # the drive's peak current


@dataclass
class _Module:
    node: int
    bus: int
    wires: tuple[int, int]
    state: p.State = p.State.BOOT
    error: int = 0
    setpoint_a: np.ndarray = field(default_factory=lambda: np.zeros(2))
    enable: list[bool] = field(default_factory=lambda: [False, False])
    seq: int = 0
    limit_a: float = 0.0
    last_cmd_t: float = float("-inf")
    next_hb_t: float = 0.0

    def fault(self, bit: p.ErrorBit) -> None:
        self.error |= int(bit)
        self.state = p.State.FAULT


class Emulator:
    """The firmware of every module and the body node on ``channels`` (one per
    ``cfg.buses`` entry), over ``interface`` (virtual: in-process), paced by ``clock``
    (the host's, in lockstep: :meth:`service` runs one control period)."""

    def __init__(self, cfg: WireModulesBackendConfig, robot: RobotParams, *,
                 control_rate_hz: float, rng: np.random.Generator, plant: Any,
                 channels: list[str], clock: Any, interface: str = "virtual",
                 buses: CanBuses | None = None) -> None:
        from ramiel_lab_plugins.mujoco import MujocoBackend, MujocoBackendConfig

        self.cfg = cfg
        self.ecfg: EmulatorConfig = cfg.emulator
        self.clock = clock
        self.dt_s = 1.0 / float(control_rate_hz)
        self.inner = MujocoBackend(
            MujocoBackendConfig(physics_rate_hz=float(self.ecfg.physics_rate_hz),
                                jig_height_m=float(self.ecfg.jig_height_m)),
            robot, control_rate_hz=control_rate_hz, rng=rng, plant=plant)
        m = robot.cfg.motor
        self.counts_per_m = float(m.encoder_counts_per_rev) * robot.motor_rad_per_wire_m \
            / (2.0 * np.pi)
        bus_cfgs = [replace(b, channel=ch, interface=None)
                    for b, ch in zip(cfg.buses, channels, strict=True)]
        self.modules: dict[int, _Module] = {}
        self.body_bus = 0
        for i, b in enumerate(bus_cfgs):
            for node in b.modules:
                w = 2 * (int(node) - 1)
                self.modules[int(node)] = _Module(int(node), i, (w, w + 1))
            if b.body:
                self.body_bus = i
        self._bus_cfgs = bus_cfgs
        self._interface = interface
        # buses handed in (ramiel-lab emulate: they outlive one powered-on robot) are the
        # caller's to close
        self.buses: CanBuses | None = buses
        self._own_buses = buses is None
        self.body_state = p.State.BOOT
        self.imu_counter = 0
        self.body_next_hb_t = 0.0
        self.fw = tuple(int(x) for x in self.ecfg.firmware_version)
        self.reading: Any = None
        self._codec = p.codecs()
        self._injected = False
        self._frozen: dict[int, bytes] = {}
        self._delayed: collections.deque[tuple[float, int, int, bytes]] = collections.deque()
        self._silent: set[int] = set()  # nodes that say nothing any more (bus_off)
        self._no_hb: set[int] = set()
        self._drop: set[int] = set()
        self._clipped = np.zeros(N_WIRES, bool)
        self.garbage_rng = np.random.default_rng(12345)

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Power on: the plant (at its seated start pose), the buses, the nodes' boot.
        The first heartbeats and feedback go out at once (state IDLE)."""
        if self.buses is None:
            self.buses = CanBuses(self._interface, self._bus_cfgs, record=False)
        self.inner.connect()
        self.inner.enable()  # the plant follows the modules' currents; they gate it
        for mod in self.modules.values():
            mod.state = p.State.IDLE
        self.body_state = p.State.IDLE
        if self.ecfg.inject != "none" and float(self.ecfg.inject_at_s) <= self.clock.now():
            self._inject_once()  # broken from power-on (a pre-flight check's subject)
        self._publish(self.inner.read(), self.clock.now())

    def shutdown(self) -> None:
        if self.buses is not None and self._own_buses:
            self.buses.shutdown()
        self.buses = None
        self.inner.shutdown()

    # ------------------------------------------------------------------ one period
    def service(self) -> None:
        """One firmware cycle: take the frames that came, run the watchdogs, hand the
        currents to the plant, step it one control period, send what the DBC says."""
        t = self.clock.now()
        assert self.buses is not None
        for i, msg in self.buses.receive():
            self._handle(i, msg, t)
        wd = float(self.ecfg.watchdog_ms) / 1e3
        for mod in self.modules.values():
            if mod.state is p.State.CLOSED_LOOP and t - mod.last_cmd_t > wd + 1e-9:
                mod.fault(p.ErrorBit.WATCHDOG)
        if not self._injected and self.ecfg.inject != "none" and \
                t >= float(self.ecfg.inject_at_s) - 1e-9:
            self._inject_once()
        cur = np.zeros(N_WIRES)
        req = np.zeros(N_WIRES)
        for mod in self.modules.values():
            if mod.state is p.State.CLOSED_LOOP:
                lim = min(mod.limit_a, _I_MAX_A)
                for j, w in enumerate(mod.wires):
                    if mod.enable[j]:
                        req[w] = mod.setpoint_a[j]
                        cur[w] = min(max(req[w], -lim), lim)
        applied = self.inner.command(Command.currents(cur))
        # current_limited: the module's limit or the drive's torque-speed limit clipped it
        self._clipped = np.asarray(applied.clipped, bool) | (np.abs(cur - req) > 1e-9)
        self.inner.step()
        self.reading = self.inner.read()
        self._publish(self.reading, t)

    def _handle(self, bus: int, msg: can.Message, t: float) -> None:
        if msg.is_error_frame:
            return
        node, cmd = p.split_id(msg.arbitration_id)
        if msg.arbitration_id == 0:  # e-stop: every node, whatever the length
            for m in self.modules.values():
                m.fault(p.ErrorBit.ESTOP)
            return
        mod = self.modules.get(node)
        if mod is None or mod.bus != bus:
            return  # not addressed to a node here
        codec = self._codec.get(msg.arbitration_id)
        if codec is None or cmd in (p.Cmd.FEEDBACK_A, p.Cmd.FEEDBACK_B, p.Cmd.HEARTBEAT):
            return
        try:
            vals = codec.decode(bytes(msg.data))
        except p.MalformedFrame:
            mod.fault(p.ErrorBit.BAD_FRAME)
            return
        if cmd == p.Cmd.COMMAND:
            ia, ib, ea, eb, mode, seq, limit = vals
            if mode != p.MODE_CURRENT:
                mod.fault(p.ErrorBit.BAD_FRAME)
                return
            mod.setpoint_a[:] = (ia, ib)
            mod.enable[:] = [bool(ea), bool(eb)]
            mod.seq = int(seq)
            mod.limit_a = float(limit)
            mod.last_cmd_t = t
        elif cmd == p.Cmd.SET_STATE:
            want = int(vals[0])
            if want == p.State.IDLE and mod.state is not p.State.FAULT:
                mod.state = p.State.IDLE
            elif want == p.State.CLOSED_LOOP and mod.error == 0:
                mod.state = p.State.CLOSED_LOOP
                mod.last_cmd_t = t  # the watchdog starts now
        elif cmd == p.Cmd.CLEAR_ERRORS:
            mod.error = 0
            mod.state = p.State.IDLE

    # ------------------------------------------------------------------ frames out
    def _send(self, bus: int, node: int, cmd: int, data: bytes, t: float) -> None:
        assert self.buses is not None
        self.buses.send(bus, p.can_id(node, cmd), data)

    def _publish(self, r: Any, t: float) -> None:
        assert self.buses is not None
        self.buses.clock = self.clock
        while self._delayed and self._delayed[0][0] <= t + 1e-9:
            _, bus, fid, data = self._delayed.popleft()
            self.buses.send(bus, fid, data)
        half = 1 << 23
        for node, mod in self.modules.items():
            if node in self._silent:
                continue
            for j, cmd in enumerate((p.Cmd.FEEDBACK_A, p.Cmd.FEEDBACK_B)):
                w = mod.wires[j]
                counts = round(float(r.winding_m[w]) * self.counts_per_m)
                counts = (counts + half) % (2 * half) - half  # 24 bits, wraps
                vals = (counts, _clip(r.winding_speed_mps[w], 16.3835),
                        _clip(r.current_a[w], 65.534), mod.seq,
                        int(mod.state is p.State.CLOSED_LOOP and mod.enable[j]),
                        int(bool(self._clipped[w])), int(mod.state is p.State.FAULT),
                        int(bool(mod.error & p.ErrorBit.ESTOP)))
                fid = p.can_id(node, cmd)
                data = self._codec[fid].encode(vals)
                if node in self._drop:
                    continue
                if self._injected and self.ecfg.inject == "freeze" and \
                        node == int(self.ecfg.inject_module):
                    data = self._frozen.setdefault(fid, data)
                if self._injected and self.ecfg.inject == "delay" and \
                        node == int(self.ecfg.inject_module):
                    self._delayed.append((t + float(self.ecfg.delay_ms) / 1e3, mod.bus,
                                          fid, data))
                    continue
                self.buses.send(mod.bus, fid, data)
            if t >= mod.next_hb_t - 1e-9:
                mod.next_hb_t = t + p.cycle_time_s(node, p.Cmd.HEARTBEAT)
                if node not in self._no_hb:
                    self._send(mod.bus, node, p.Cmd.HEARTBEAT, self._codec[
                        p.can_id(node, p.Cmd.HEARTBEAT)].encode(
                            (mod.error, int(mod.state), *self.fw)), t)
        # the body node: IMU every period, heartbeat every 10 ms
        if p.BODY_NODE not in self._silent:
            b = p.BODY_NODE
            self.imu_counter = (self.imu_counter + 1) % 256
            acc, gyro = r.imu_acc_mps2, r.imu_gyro_radps
            self._send(self.body_bus, b, p.Cmd.IMU_ACC, self._codec[p.can_id(b, p.Cmd.IMU_ACC)]
                       .encode([*(_clip(x, 327.67) for x in acc), self.imu_counter]), t)
            self._send(self.body_bus, b, p.Cmd.IMU_GYRO, self._codec[
                p.can_id(b, p.Cmd.IMU_GYRO)].encode(
                    [*(_clip(x, 32.767) for x in gyro), self.imu_counter]), t)
            if t >= self.body_next_hb_t - 1e-9:
                self.body_next_hb_t = t + p.cycle_time_s(b, p.Cmd.HEARTBEAT)
                self._send(self.body_bus, b, p.Cmd.HEARTBEAT, self._codec[
                    p.can_id(b, p.Cmd.HEARTBEAT)].encode((0, int(self.body_state), *self.fw)), t)

    def _inject_once(self) -> None:
        self._injected = True
        e = self.ecfg
        node = int(e.inject_module)
        mod = self.modules.get(node)
        if mod is None:
            return
        assert self.buses is not None
        if e.inject == "drop":
            self._drop.add(node)
        elif e.inject == "garbage":  # cmd id 0x1F: not in the DBC
            self.buses.send(mod.bus, p.can_id(node, 0x1F),
                            bytes(self.garbage_rng.integers(0, 256, 8, dtype=np.uint8)))
        elif e.inject == "bad_dlc":
            self.buses.send(mod.bus, p.can_id(node, p.Cmd.FEEDBACK_A),
                            bytes(self.garbage_rng.integers(0, 256, 5, dtype=np.uint8)))
        elif e.inject == "wrong_node":
            other = next((n for n in p.MODULE_NODES if n != node), node)
            self.buses.send(mod.bus, p.can_id(other, p.Cmd.FEEDBACK_A), bytes(8))
        elif e.inject == "bus_off":
            self.buses.send_raw(mod.bus, can.Message(is_error_frame=True,
                                                     arbitration_id=0x20000000, dlc=8,
                                                     data=bytes(8)))
            for n, m in self.modules.items():
                if m.bus == mod.bus:
                    self._silent.add(n)
            if self.body_bus == mod.bus:
                self._silent.add(p.BODY_NODE)
        elif e.inject == "stop_heartbeat":
            self._no_hb.add(node)
        elif e.inject == "snap":
            self.inner.cut_wire(mod.wires[0], reason="snapped (injected)")
        elif e.inject == "drive_fault":
            mod.fault(p.ErrorBit.DRIVE_FAULT)

    # ------------------------------------------------------------------ the operator's hands
    def t265(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """The latest T265 sample (when taken, position, attitude w x y z, velocity)."""
        r = self.reading if self.reading is not None else self.inner.read()
        return float(r.t265_t_s), r.body_pos_m, r.body_quat, r.body_vel_mps

    def attach_jig(self, q_jig: np.ndarray) -> None:
        self.inner.attach_jig(q_jig)
        self._refresh()

    def move_jig(self, q_jig: np.ndarray) -> None:
        self.inner.move_jig(q_jig)

    def release_jig(self) -> None:
        self.inner.release_jig()
        self._refresh()

    def _refresh(self) -> None:
        """The robot was moved by hand: the sensors read the new still state now."""
        self.reading = self.inner.read()
        self._publish(self.reading, self.clock.now())

    def set_module_fault(self, node: int, bit: p.ErrorBit = p.ErrorBit.DRIVE_FAULT) -> None:
        """A module in FAULT (for a broken-robot check)."""
        self.modules[int(node)].fault(bit)

    def silence_heartbeat(self, node: int) -> None:
        self._no_hb.add(int(node))


def _clip(x: float, hi: float) -> float:
    return min(max(float(x), -hi), hi)


def _own_ids() -> frozenset[int]:
    """The ids the emulated nodes send (heard back on udp_multicast: dropped)."""
    return frozenset(p.can_id(n, cmd) for n in p.MODULE_NODES
                     for cmd in (p.Cmd.FEEDBACK_A, p.Cmd.FEEDBACK_B, p.Cmd.HEARTBEAT)) | \
        frozenset(p.can_id(p.BODY_NODE, cmd)
                  for cmd in (p.Cmd.IMU_ACC, p.Cmd.IMU_GYRO, p.Cmd.HEARTBEAT))


def serve(cfg: Any, *, echo: Any = print, duration_s: float | None = None,
          stop: Any = None) -> None:
    """Run the emulator on ``cfg.backend.interface`` (not virtual: another process is the
    host) and ``cfg.backend.buses`` until Ctrl-C / SIGTERM (or ``duration_s``, or
    ``stop``: a ``threading.Event``, for a test serving from a thread).

    ``backend.pacing=lockstep``: one plant period per host tick (:mod:`.link`), on the
    host's clock, the T265 sample in step — a full trial from another process, the same
    as in-process. Otherwise (``auto``/``realtime``): paced by the wall clock at
    ``control_rate_hz`` (what a host on the real clock expects; the T265 is not served:
    the host uses ``backend.pose_source=none``)."""
    from ramiel_lab.errors import ConfigError
    from ramiel_lab.robot import robot_params
    from ramiel_lab.schemas import as_dataclass

    from .topology import check_bus_budget, topology

    c = as_dataclass(cfg.backend, WireModulesBackendConfig)
    if c.interface == "virtual":
        raise ConfigError("ramiel-lab emulate serves another process: python-can's virtual "
                          "bus is in-process only; use backend.interface=socketcan (vcan) "
                          "or udp_multicast (a loopback bridge)")
    rate = float(cfg.control_rate_hz)
    topology(c)
    check_bus_budget(c, rate)
    robot = robot_params(cfg.robot)

    # (the CLI makes SIGTERM a KeyboardInterrupt: both stop it the same clean way)
    if c.pacing == "lockstep":
        _serve_lockstep(cfg, c, robot, rate, echo, duration_s, stop)
    else:
        _serve_realtime(cfg, c, robot, rate, echo, duration_s, stop)


def _serve_realtime(cfg: Any, c: WireModulesBackendConfig, robot: RobotParams, rate: float,
                    echo: Any, duration_s: float | None, stop: Any) -> None:
    from .clock import RealClock

    clock = RealClock()
    emu = Emulator(c, robot, control_rate_hz=rate,
                   rng=np.random.default_rng(int(cfg.seed)), plant=cfg.get("plant"),
                   channels=[b.channel for b in c.buses], clock=clock, interface=c.interface)
    try:
        emu.start()
        assert emu.buses is not None
        emu.buses.drop_ids = _own_ids()
        echo(f"emulating modules {sorted(emu.modules)} and the body node on {c.interface} "
             f"{', '.join(b.channel for b in c.buses)} at {rate:g} Hz on the wall clock; "
             "Ctrl-C stops")
        dt = 1.0 / rate
        deadline = clock.now()
        while (duration_s is None or clock.now() < duration_s) and \
                not (stop is not None and stop.is_set()):
            emu.service()
            deadline += dt
            if clock.now() > deadline:
                deadline = clock.now()  # behind: no burst of catch-up periods
            clock.sleep_until(deadline)
    except KeyboardInterrupt:
        echo("emulator stopped")
    finally:
        emu.shutdown()


def _serve_lockstep(cfg: Any, c: WireModulesBackendConfig, robot: RobotParams, rate: float,
                    echo: Any, duration_s: float | None, stop: Any) -> None:
    """Wait for the host's TICK on every bus (with the frames it announces), run that
    period, answer with the T265 sample and a TOCK on every bus. TICK 0 (a host's hello)
    powers a fresh robot on with the host's seed: every trial starts from the seated pose
    and draws its own noise, as in-process; a host with another plant is refused."""
    import time

    from .clock import LockstepClock
    from .link import (
        REFUSE_ID,
        REFUSE_NAME_ID,
        T265_BASE_ID,
        TOCK_ID,
        Link,
        LinkError,
        encode_t265,
        plant_hash,
        plant_label,
    )

    clock = LockstepClock(1.0 / rate)
    bus_cfgs = [replace(b, interface=None) for b in c.buses]
    buses = CanBuses(c.interface, bus_cfgs, record=False)
    buses.drop_ids = _own_ids()
    link = buses.link = Link(len(buses.buses), "emulator")
    emu: Emulator | None = None
    sessions = 0
    own_plant = plant_hash(cfg.get("plant"))
    own_name = plant_label(cfg.get("plant")).rsplit("-", 1)[0].encode("ascii", "replace")[:8]
    echo(f"emulating modules {sorted(int(n) for b in c.buses for n in b.modules)} and the "
         f"body node on {c.interface} {', '.join(b.channel for b in c.buses)}, in lock-step "
         f"with the host (one {1e3 / rate:g} ms period per host tick); Ctrl-C stops")
    t_end = None if duration_s is None else time.monotonic() + float(duration_s)
    try:
        while (t_end is None or time.monotonic() < t_end) and \
                not (stop is not None and stop.is_set()):
            buses.poll()
            try:
                k = link.ready()
            except LinkError as e:
                # e.g. two hosts at once (a parallel series): this session is over, the
                # host stops on its own timeout; the emulator keeps serving the next hello
                echo(f"lock-step lost ({e}); the session is dropped, waiting for a host's "
                     "hello (one host at a time: run a series with hydra.launcher.n_jobs=1)")
                buses.discard_held()
                link.reset()
                if emu is not None:
                    emu.shutdown()
                    emu = None
                continue
            if k is None:
                buses.wait(0.05)
                continue
            link.take()
            if k == 0:  # a host's hello: power a fresh robot on, with the host's seed
                seed, host_plant = link.hello_seed, link.hello_plant
                buses.discard_held()
                link.reset()
                if emu is not None:
                    emu.shutdown()
                    emu = None
                if seed is None or host_plant is None:
                    echo("a host's TICK 0 without its seed and plant hash: ignored")
                    continue
                if host_plant != own_plant:
                    # not our robot: say so (the host stops naming both plants), no TOCK
                    # the name first: the host stops when the hash is here
                    buses.send_link(0, REFUSE_NAME_ID, own_name)
                    buses.send_link(0, REFUSE_ID, own_plant)
                    echo(f"refused a host with plant hash {host_plant.hex()[:8]}: this "
                         f"emulator's plant is {plant_label(cfg.get('plant'))}")
                    continue
                sessions += 1
                clock.ticks = 0
                emu = Emulator(c, robot, control_rate_hz=rate,
                               rng=np.random.default_rng(seed),
                               plant=cfg.get("plant"), channels=[b.channel for b in c.buses],
                               clock=clock, interface=c.interface, buses=buses)
                emu.start()
                echo(f"host {sessions} connected: robot powered on (seed {seed})")
            elif emu is None:
                buses.discard_held()  # a host from before this emulator: it must say hello
                continue
            else:
                clock.ticks = k
                emu.service()
            t, pos, quat, vel = emu.t265()
            for j, part in enumerate(encode_t265(t, pos, quat, vel)):
                buses.send_link(0, T265_BASE_ID + j, part)
                link.count_link_tx(0)  # counted in the TOCK: the host finds a lost piece
            for i in range(len(buses.buses)):
                buses.send_link(i, TOCK_ID, link.marker(i, k))
    except KeyboardInterrupt:
        echo("emulator stopped")
    finally:
        if emu is not None:
            emu.shutdown()
        buses.shutdown()
        echo(f"{sessions} host session(s); {link.frames_received} frames received, "
             f"{link.frames_sent} sent")
