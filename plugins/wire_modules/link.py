"""Lock-step between the host and ``ramiel-lab emulate`` in another process, over the bus.

In one process (``backend.interface=virtual``) the host calls the emulator's
``service()`` once per control period on their shared simulated clock. Across processes
(``backend.pacing=lockstep`` on a real python-can interface: udp_multicast on
127.0.0.1, socketcan vcan) the same hand-over goes over the bus, as frames outside the
robot's protocol — 29-bit extended ids, which the DBC's 11-bit protocol never uses and
a real module ignores:

- ``TICK(k, n)`` host → emulator, on every bus, after the period's COMMAND frames:
  "run period k; I sent you n frames on this bus since my last TICK". ``k = 0`` is the
  host's hello: the emulator powers its robot on afresh (a new trial) and publishes the
  power-on frames.
- ``TOCK(k, n)`` emulator → host, on every bus, after the period's feedback, IMU and
  heartbeats: "period k is done; n frames on this bus since your TICK".
- ``HELLO(seed)`` and ``PLANT(hash)`` host → emulator, on the first bus before TICK 0
  (and counted in it): the host's trial seed and the first 8 bytes of a SHA-256 of its
  plant's parameters. The emulator powers on with the host's seed (so ``run -m seed=0,1,2``
  gives three draws of the noise, as in-process), and refuses a host whose plant is not
  its own: it answers with ``REFUSE(its hash)`` and ``REFUSE_NAME(its plant's name)``
  instead of a TOCK, and the host stops naming both plants.
- ``T265`` emulator → host, eleven 8-byte frames on the first bus before its TOCK, and
  counted in it: the emulated camera's sample (USB on the robot, so not a CAN message;
  here it rides the link so the host gets it in step). A lost piece is a lost frame like
  any other; the host decodes the sample only when the period closes with all eleven
  pieces of that period, so it never keeps the last period's sample or mixes two.

Each side waits at the marker until it has the marker of every bus *and* the n frames it
announces (so a frame that arrived late is still in its period, and a lost one is found:
the wait times out naming the bus and the count, instead of running on with stale data).
Both clocks are the host's tick count × the control period, so a run across processes is
the in-process run with the frames on a real transport. None of these frames go into the
trial's frame log (they are the emulation's clock, not the robot's bus).
"""

from __future__ import annotations

import struct
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

TICK_ID = 0x1FE00001  # host -> emulator (extended id)
TOCK_ID = 0x1FE00002  # emulator -> host
T265_BASE_ID = 0x1FE00010  # + 0..10: the camera sample in eleven 8-byte pieces
_T265_PARTS = 11
T265_IDS = frozenset(range(T265_BASE_ID, T265_BASE_ID + _T265_PARTS))
HELLO_ID = 0x1FE00003  # host -> emulator: the host's seed (uint64)
PLANT_ID = 0x1FE00004  # host -> emulator: 8 bytes of a SHA-256 of the host's plant
REFUSE_ID = 0x1FE00005  # emulator -> host: the emulator's plant hash (it is not the host's)
REFUSE_NAME_ID = 0x1FE00006  # emulator -> host: its plant's name (8 ASCII bytes)
LINK_IDS = frozenset({TICK_ID, TOCK_ID, HELLO_ID, PLANT_ID, REFUSE_ID, REFUSE_NAME_ID}) \
    | T265_IDS

_MARK = struct.Struct("<IH")  # tick (uint32), frames since the last marker (uint16)
# t [s], pos xyz [m], quat wxyz, vel xyz [m/s] as float64 (88 bytes): bit for bit what
# the in-process pose source hands over
_T265 = struct.Struct("<11d")


def plant_hash(plant: Any = None) -> bytes:
    """The first 8 bytes of a SHA-256 of the plant's resolved parameters (the default
    plant included): both sides must emulate the same robot."""
    import hashlib
    import json
    from dataclasses import asdict

    from ramiel_lab.schemas import plant_config

    params = json.dumps(asdict(plant_config(plant)), sort_keys=True, default=str)
    return hashlib.sha256(params.encode()).digest()[:8]


def plant_label(plant: Any = None) -> str:
    """``lab-1a2b3c4d``: the plant's name and its hash, for messages."""
    from ramiel_lab.schemas import plant_config

    return f"{plant_config(plant).name}-{plant_hash(plant).hex()[:8]}"


def encode_seed(seed: int) -> bytes:
    if not 0 <= int(seed) < 2 ** 64:
        raise ValueError(f"seed {seed}: the link carries 0 <= seed < 2**64")
    return struct.pack("<Q", int(seed))


class LinkError(Exception):
    """The two sides fell out of step (a marker with another tick than expected)."""


@dataclass
class Marker:
    tick: int
    frames: int


def encode_mark(tick: int, frames: int) -> bytes:
    return _MARK.pack(int(tick) & 0xFFFFFFFF, min(int(frames), 0xFFFF))


def decode_mark(data: bytes) -> Marker:
    tick, frames = _MARK.unpack(bytes(data[:_MARK.size]))
    return Marker(int(tick), int(frames))


def encode_t265(t_s: float, pos_m: np.ndarray, quat: np.ndarray,
                vel_mps: np.ndarray) -> list[bytes]:
    """The camera sample as eleven 8-byte payloads (classic CAN frames: any interface)."""
    raw = _T265.pack(float(t_s), *(float(x) for x in pos_m), *(float(x) for x in quat),
                     *(float(x) for x in vel_mps))
    return [raw[8 * i:8 * i + 8] for i in range(_T265_PARTS)]


def decode_t265(parts: list[bytes]) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    v = _T265.unpack(b"".join(parts))
    return float(v[0]), np.array(v[1:4]), np.array(v[4:8]), np.array(v[8:11])


class Link:
    """One side's bookkeeping: frames sent and received per bus between markers, the
    peer's markers as they arrive, the latest T265 sample (host side)."""

    def __init__(self, n_buses: int, role: str) -> None:
        if role not in ("host", "emulator"):
            raise ValueError(f"role {role!r}: host or emulator")
        self.role = role
        self.send_id = TICK_ID if role == "host" else TOCK_ID
        self.hear_id = TOCK_ID if role == "host" else TICK_ID
        self.tx = [0] * n_buses  # protocol frames sent on bus i since our last marker
        self.rx = [0] * n_buses  # the peer's protocol frames on bus i not yet accounted
        self.marks: list[deque[Marker]] = [deque() for _ in range(n_buses)]
        # the camera pieces heard since the last period closed (host side)
        self._t265_parts: list[bytes | None] = [None] * _T265_PARTS
        self.t265: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.t265_tick: int | None = None  # the period whose sample ``t265`` is
        self.hello_seed: int | None = None  # emulator side: the host's hello
        self.hello_plant: bytes | None = None
        self.refused: bytes | None = None  # host side: the emulator's plant hash
        self.refused_name = ""
        self.frames_sent = 0  # totals, for the report
        self.frames_received = 0

    # ------------------------------------------------------------------ counting
    def count_tx(self, bus: int) -> None:
        self.tx[bus] += 1
        self.frames_sent += 1

    def count_link_tx(self, bus: int) -> None:
        """A link frame the peer counts too (camera pieces, the hello): in the marker's
        count, not in the protocol totals."""
        self.tx[bus] += 1

    def on_rx(self, bus: int, arbitration_id: int, is_extended_id: bool,
              data: bytes) -> bool:
        """Account one received frame; True if it was a link frame (consumed here)."""
        if not is_extended_id or arbitration_id not in LINK_IDS:
            self.rx[bus] += 1
            self.frames_received += 1
            return False
        if arbitration_id == self.hear_id:
            self.marks[bus].append(decode_mark(data))
        elif self.role == "host":
            if arbitration_id in T265_IDS:
                self.rx[bus] += 1  # counted in the TOCK: a lost piece is a lost frame
                self._t265_parts[arbitration_id - T265_BASE_ID] = bytes(data)
            elif arbitration_id == REFUSE_ID:
                self.refused = bytes(data)
            elif arbitration_id == REFUSE_NAME_ID:
                self.refused_name = bytes(data).rstrip(b"\0").decode("ascii", "replace")
        elif arbitration_id in (HELLO_ID, PLANT_ID):  # emulator: counted in TICK 0
            self.rx[bus] += 1
            if arbitration_id == HELLO_ID:
                self.hello_seed = int(struct.unpack("<Q", bytes(data[:8]))[0])
            else:
                self.hello_plant = bytes(data)
        return True  # our own markers / camera frames heard back: ignored

    # ------------------------------------------------------------------ markers
    def marker(self, bus: int, tick: int) -> bytes:
        """Our marker for ``bus`` (the frames sent since the last one), and reset."""
        data = encode_mark(tick, self.tx[bus])
        self.tx[bus] = 0
        return data

    def ready(self) -> int | None:
        """The tick the peer has completed on every bus, with all its announced frames
        here; None while waiting. Raises LinkError if the buses disagree on the tick."""
        heads = []
        for q, got in zip(self.marks, self.rx, strict=True):
            if not q or got < q[0].frames:
                return None
            heads.append(q[0].tick)
        if len(set(heads)) != 1:
            raise LinkError(f"the buses' markers disagree: ticks {heads}")
        return heads[0]

    def take(self) -> None:
        """Close the period :meth:`ready` returned: its frames are accounted. Host side,
        the period's camera sample is decoded now, from this period's pieces only;
        LinkError if one is missing (never the last period's sample, never two mixed)."""
        tick = self.marks[0][0].tick
        for i, q in enumerate(self.marks):
            m = q.popleft()
            self.rx[i] -= m.frames
        if self.role == "host":
            parts, self._t265_parts = self._t265_parts, [None] * _T265_PARTS
            missing = [j for j, part in enumerate(parts) if part is None]
            if missing:
                raise LinkError(f"tick {tick}: the T265 sample lacks piece(s) {missing} "
                                f"of {_T265_PARTS}")
            self.t265 = decode_t265([part for part in parts if part is not None])
            self.t265_tick = tick

    def reset(self) -> None:
        """A new session (the host's hello): nothing before it counts."""
        self.rx = [0] * len(self.rx)
        for q in self.marks:
            q.clear()
        self.hello_seed = self.hello_plant = None

    def waiting_for(self) -> str:
        """What is missing, for an error message."""
        out = []
        for i, (q, got) in enumerate(zip(self.marks, self.rx, strict=True)):
            if not q:
                out.append(f"bus {i}: no marker yet ({got} frames since the last)")
            elif got < q[0].frames:
                out.append(f"bus {i}: tick {q[0].tick}, {got} of {q[0].frames} frames "
                           f"({q[0].frames - got} lost)")
        return "; ".join(out) or "nothing"
