"""The wire-module protocol: the DBC (``ramiel_wire_modules.dbc``, the one source), its ids,
precompiled codecs for the hot path, and the bus-load arithmetic.

Ids follow ODrive's CANSimple: ``node_id << 5 | cmd_id`` (11-bit standard ids). Node 0 is
the broadcast (id 0 = the e-stop, which wins every arbitration); wire modules are nodes
1..3, the body node (IMU) is node 8. Every layout, scale, rate (``GenMsgCycleTime``) and
timeout (``RamielTimeoutMs``) is read from the DBC; nothing here restates them.

:class:`Codec` is generated from a cantools message: one ``struct`` unpack of the frame
as a little-endian integer, then a shift, mask, sign extension and scale per signal,
compiled once (~1 µs a frame against cantools' ~10 µs encode / ~4 µs decode).
tests/test_wire_protocol.py checks it equal to cantools on every message and edge value.
"""

from __future__ import annotations

import enum
import functools
import hashlib
import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DBC_PATH = Path(__file__).with_name("ramiel_wire_modules.dbc")

BROADCAST_NODE = 0
BODY_NODE = 8
MODULE_NODES = (1, 2, 3)  # the nodes the DBC defines
N_MOTORS_PER_MODULE = 2


class Cmd(enum.IntEnum):
    ESTOP = 0x00  # only with node 0: id 0x000
    COMMAND = 0x01
    FEEDBACK_A = 0x02
    FEEDBACK_B = 0x03
    SET_STATE = 0x04
    CLEAR_ERRORS = 0x05
    HEARTBEAT = 0x06
    IMU_ACC = 0x08
    IMU_GYRO = 0x09


class State(enum.IntEnum):
    BOOT = 0
    IDLE = 1
    CLOSED_LOOP = 2
    FAULT = 3


class ErrorBit(enum.IntFlag):
    """The heartbeat's ``error_word`` (any bit set: the module is in FAULT, current zero)."""

    ESTOP = 1 << 0  # an e-stop frame was received
    WATCHDOG = 1 << 1  # no COMMAND for watchdog_ms while CLOSED_LOOP
    BAD_FRAME = 1 << 2  # a frame to this node with a wrong length
    BUS_ERROR = 1 << 3  # the node's controller went error-passive / bus-off
    DRIVE_FAULT = 1 << 4  # the motor drive reported a fault (over-temperature, phase)
    ENCODER_FAULT = 1 << 5


MODE_CURRENT = 0  # COMMAND.mode: the setpoints are motor currents [A]


def can_id(node: int, cmd: int) -> int:
    return (int(node) << 5) | int(cmd)


def split_id(arbitration_id: int) -> tuple[int, int]:
    return arbitration_id >> 5, arbitration_id & 0x1F


@functools.cache
def database() -> Any:
    """The DBC loaded with cantools (once per process)."""
    import cantools

    return cantools.database.load_file(str(DBC_PATH))


@functools.cache
def dbc_sha256() -> str:
    """The DBC's hash: written beside every frame log so a log decodes with its protocol."""
    return hashlib.sha256(DBC_PATH.read_bytes()).hexdigest()


def message_name(node: int, cmd: int) -> str:
    return database().get_message_by_frame_id(can_id(node, cmd)).name


# --------------------------------------------------------------------------- codecs


class MalformedFrame(ValueError):
    """A frame that does not fit the DBC (length, id, value out of range)."""


@dataclass(frozen=True)
class _Signal:
    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None

    @property
    def raw_min(self) -> int:
        return -(1 << (self.length - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        return (1 << (self.length - 1)) - 1 if self.signed else (1 << self.length) - 1


class Codec:
    """Encoder/decoder of one DBC message, generated from its cantools description
    (little-endian signals of any width). ``decode(data)`` returns the physical values in
    :attr:`names` order; ``encode(values)`` takes them in that order and raises
    :class:`MalformedFrame` for a value outside the signal's DBC range (never wraps)."""

    def __init__(self, message: Any) -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = int(message.length)
        sigs = []
        for s in message.signals:
            if s.byte_order != "little_endian" or s.is_float:
                raise ValueError(f"{message.name}.{s.name}: only little-endian integers")
            sigs.append(_Signal(s.name, s.start, s.length, s.is_signed, float(s.scale),
                                float(s.offset), s.minimum, s.maximum))
        self.signals: tuple[_Signal, ...] = tuple(sigs)
        self.names: tuple[str, ...] = tuple(s.name for s in sigs)
        self.decode = self._compile_decode()
        self.encode = self._compile_encode()

    def _struct(self) -> str:
        return {1: "<B", 2: "<H", 4: "<I", 8: "<Q"}.get(self.length, "")

    def _compile_decode(self) -> Any:
        fmt = self._struct()
        lines = ["def decode(data):",
                 f"    if len(data) != {self.length}:",
                 f"        raise MalformedFrame(f'{self.name}: length {{len(data)}}, "
                 f"expected {self.length}')"]
        lines.append("    (v,) = _unpack(data)" if fmt else
                     "    v = int.from_bytes(data, 'little')")
        out = []
        for k, s in enumerate(self.signals):
            mask = (1 << s.length) - 1
            lines.append(f"    r{k} = (v >> {s.start}) & {mask}")
            if s.signed:
                lines.append(f"    if r{k} & {1 << (s.length - 1)}: r{k} -= {1 << s.length}")
            if s.scale == 1.0 and s.offset == 0.0:
                out.append(f"r{k}")
            else:
                out.append(f"r{k} * {s.scale!r} + {s.offset!r}")
        lines.append(f"    return ({', '.join(out)},)")
        ns: dict[str, Any] = {"MalformedFrame": MalformedFrame,
                              "_unpack": struct.Struct(fmt).unpack if fmt else None}
        exec("\n".join(lines), ns)  # code generated from the DBC above
        return ns["decode"]

    def _compile_encode(self) -> Any:
        fmt = self._struct()
        args = ", ".join(f"x{k}" for k in range(len(self.signals)))
        lines = [f"def encode({args}):", "    v = 0"]
        for k, s in enumerate(self.signals):
            if s.scale == 1.0 and s.offset == 0.0:
                lines.append(f"    r = round(x{k})")
            else:
                lines.append(f"    r = round((x{k} - {s.offset!r}) / {s.scale!r})")
            lines.append(f"    if not {s.raw_min} <= r <= {s.raw_max}:")
            lines.append(f"        raise MalformedFrame(f'{self.name}.{s.name}={{x{k}!r}} "
                         f"outside its range')")
            lines.append(f"    v |= (r & {(1 << s.length) - 1}) << {s.start}")
        lines.append("    return _pack(v)" if fmt else
                     f"    return v.to_bytes({self.length}, 'little')")
        ns: dict[str, Any] = {"MalformedFrame": MalformedFrame,
                              "_pack": struct.Struct(fmt).pack if fmt else None}
        exec("\n".join(lines), ns)  # code generated from the DBC above
        fn = ns["encode"]

        def encode(values: Sequence[float]) -> bytes:
            try:
                return bytes(fn(*values))
            except (ValueError, OverflowError, TypeError) as e:  # round(nan/inf)
                if isinstance(e, MalformedFrame):
                    raise
                raise MalformedFrame(f"{self.name}: {e}") from None

        return encode

    def decode_dict(self, data: bytes) -> dict[str, float]:
        return dict(zip(self.names, self.decode(data), strict=True))

    def encode_dict(self, values: dict[str, float]) -> bytes:
        return self.encode([values.get(n, 0) for n in self.names])


@functools.cache
def codecs() -> dict[int, Codec]:
    """A :class:`Codec` for every message in the DBC, by frame id."""
    return {m.frame_id: Codec(m) for m in database().messages}


def codec(node: int, cmd: int) -> Codec:
    return codecs()[can_id(node, cmd)]


def cycle_time_s(node: int, cmd: int) -> float:
    """The message's period from the DBC (0: sent on events only)."""
    ct = database().get_message_by_frame_id(can_id(node, cmd)).cycle_time
    return float(ct or 0) / 1e3


def timeout_s(node: int, cmd: int) -> float:
    """``RamielTimeoutMs`` of a message (0 if none)."""
    m = database().get_message_by_frame_id(can_id(node, cmd))
    a = m.dbc.attributes.get("RamielTimeoutMs") if m.dbc is not None else None
    return float(a.value) / 1e3 if a is not None else 0.0


# --------------------------------------------------------------------------- bus load


def classic_frame_bits(n_bytes: int) -> int:
    """Worst-case length of a classic CAN standard (11-bit) data frame with ``n_bytes`` of
    data, stuff bits included: 8n + 47 + ⌊(34 + 8n − 1)/4⌋ (the 34 + 8n bits from SOF to
    the CRC are stuffed, worst case one stuff bit per 4 after the first; 3 bits of
    interframe space included in the 47)."""
    n = int(n_bytes)
    return 8 * n + 47 + (34 + 8 * n - 1) // 4


def fd_frame_time_s(n_bytes: int, nominal_bps: float, data_bps: float) -> float:
    """Worst-case time of a CAN FD standard (11-bit) frame (ISO 11898-1:2015), ``n_bytes``
    a valid FD length. Nominal bit rate: SOF, 11-bit id, RRS, IDE, FDF, res, BRS (17 bits,
    dynamically stuffed: +⌊(17 − 1)/4⌋) and CRC delimiter, ACK, ACK delimiter, EOF, IFS
    (1 + 1 + 1 + 7 + 3 = 13 bits). Data bit rate: ESI, DLC, data (5 + 8n, stuffed:
    +⌊(5 + 8n − 1)/4⌋), stuff count (4) and CRC (17 bits up to 16 bytes, else 21) with
    their fixed stuff bits (one per 4 bits: +⌈(4 + CRC)/4⌉). ``data_bps = nominal_bps``
    for an FD frame without bit-rate switch."""
    n = int(n_bytes)
    arb = 17 + (17 - 1) // 4 + 13
    crc = 17 if n <= 16 else 21
    data = 5 + 8 * n + (5 + 8 * n - 1) // 4 + 4 + crc + math.ceil((4 + crc) / 4)
    return arb / float(nominal_bps) + data / float(data_bps)


def frame_time_s(n_bytes: int, bitrate: float, fd: bool = False,
                 data_bitrate: float | None = None) -> float:
    if fd:
        return fd_frame_time_s(n_bytes, bitrate, data_bitrate or bitrate)
    return classic_frame_bits(n_bytes) / float(bitrate)


def bus_traffic(module_nodes: Iterable[int], body: bool,
                control_rate_hz: float) -> list[tuple[str, int, float]]:
    """The periodic frames on a bus carrying ``module_nodes`` (and the body node if
    ``body``): (message name, data bytes, frames per second). The control-period messages
    (DBC cycle time 1 ms) go at ``control_rate_hz``; the others at their DBC cycle time.
    Event frames (e-stop, set-state, clear-errors) are not periodic and not counted."""
    db = database()
    out = []
    ids = [can_id(n, c) for n in module_nodes
           for c in (Cmd.COMMAND, Cmd.FEEDBACK_A, Cmd.FEEDBACK_B, Cmd.HEARTBEAT)]
    if body:
        ids += [can_id(BODY_NODE, c) for c in (Cmd.IMU_ACC, Cmd.IMU_GYRO, Cmd.HEARTBEAT)]
    for i in ids:
        m = db.get_message_by_frame_id(i)
        ct_ms = float(m.cycle_time or 0)
        rate = float(control_rate_hz) if ct_ms == 1 else (1e3 / ct_ms if ct_ms else 0.0)
        out.append((m.name, int(m.length), rate))
    return out


def bus_load(module_nodes: Iterable[int], body: bool, control_rate_hz: float, *,
             bitrate: float, fd: bool = False, data_bitrate: float | None = None) -> float:
    """Worst-case load (0..1+) of one bus: Σ frames/s × worst-case frame time."""
    return sum(rate * frame_time_s(n, bitrate, fd, data_bitrate)
               for _, n, rate in bus_traffic(module_nodes, body, control_rate_hz))
