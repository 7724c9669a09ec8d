"""Configuration schema of the real robot's backend (``backend=wire_modules``).

The bus topology (which python-can buses, which wire modules on each), the safety limits
of the host and the emulator's settings (``backend.interface=virtual``). The protocol
itself (ids, layouts, rates, timeouts) is the DBC's, not configuration. Units are in the
field names.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ramiel_lab.schemas import BackendConfig

INJECTIONS = ("none", "drop", "delay", "freeze", "garbage", "bus_off", "stop_heartbeat",
              "snap", "drive_fault", "wrong_node", "bad_dlc")
POSE_SOURCES = ("auto", "emulated", "realsense", "none")
PACINGS = ("auto", "lockstep", "realtime")


@dataclass
class BusConfig:
    """One CAN bus: a python-can channel and the nodes on it."""

    channel: str = "can0"  # python-can channel (socketcan: can0; virtual: any name)
    bitrate: int = 1_000_000  # nominal (arbitration) bit rate [bit/s]
    fd: bool = False  # CAN FD frames (bit-rate switch to data_bitrate)
    data_bitrate: int = 5_000_000  # CAN FD data-phase bit rate [bit/s]
    modules: list[int] = field(default_factory=lambda: [1])  # wire-module node ids (1..3)
    body: bool = False  # the body node (IMU) is on this bus
    interface: str | None = None  # None: backend.interface
    kwargs: dict[str, Any] = field(default_factory=dict)  # extra python-can args of this bus


@dataclass
class EmulatorConfig:
    """The wire modules' firmware emulated on the bus, backed by the MuJoCo plant."""

    watchdog_ms: float = 20.0  # no COMMAND this long in CLOSED_LOOP -> FAULT (WATCHDOG)
    firmware_version: list[int] = field(default_factory=lambda: [1, 0, 0])
    boot_ms: float = 2.0  # BOOT -> IDLE after this long (first heartbeat says IDLE)
    inject: str = "none"  # none|drop|delay|freeze|garbage|bus_off|stop_heartbeat|snap|...
    inject_at_s: float = 0.5  # emulator time of the injection
    inject_module: int = 1  # which module (node id) misbehaves
    delay_ms: float = 5.0  # inject=delay: feedback this late
    physics_rate_hz: float = 2000.0  # the MuJoCo plant behind it (backend=mujoco's setting)
    jig_height_m: float = 1.5
    operator_answers: bool = True  # the emulator confirms the calibration prompts itself


@dataclass
class WireModulesBackendConfig(BackendConfig):
    name: str = "wire_modules"
    interface: str = "socketcan"  # python-can interface of every bus; virtual = emulator
    buses: list[BusConfig] = field(default_factory=lambda: [
        BusConfig(channel="can0", modules=[1], body=True),
        BusConfig(channel="can1", modules=[2]),
        BusConfig(channel="can2", modules=[3])])
    bus_kwargs: dict[str, Any] = field(default_factory=dict)  # extra python-can Bus(...) args
    bus_load_budget: float = 0.8  # refuse a topology whose worst-case load is above this
    # ---- bring-up and safety limits (host side) ----------------------------------------
    max_tension_n: float = 230.0  # every commanded tension capped here (bring-up: 30)
    max_current_a: float = 50.0  # the drives' peak current; also sent as current_limit
    max_feedback_age_ms: float = 3.0  # older feedback -> fault
    heartbeat_missed_periods: int = 3  # missed heartbeats -> fault
    hold_tension_n: float = 0.0  # the safe state's tension (0: limp, drives idle, e-stop)
    max_overruns: int = 5  # consecutive missed deadlines (real clock) -> fault
    max_tension_est_n: float = 600.0  # estimated rope force above this for 3 periods -> fault
    # (a hard landing reads ~400 N for a few periods; the model's wire breaks at 1000 N)
    joint_margin: float = 0.15  # joint estimate beyond its range by this (rad / m) -> fault
    configure_timeout_s: float = 0.5  # heartbeats of every node within this at connect
    # auto (virtual: lockstep, else realtime) | lockstep | realtime; lockstep on a real
    # interface: with `ramiel-lab emulate backend.pacing=lockstep` in another process
    pacing: str = "auto"
    link_timeout_s: float = 10.0  # lockstep across processes: the emulator's answer [s]
    # T265: auto (virtual: emulated, else realsense) | emulated | realsense | none
    pose_source: str = "auto"
    log_frames: bool = True  # every frame into <trial>/frames.blf
    emulator: EmulatorConfig = field(default_factory=EmulatorConfig)
