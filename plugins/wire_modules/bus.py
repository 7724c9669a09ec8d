"""The python-can side: buses from the configuration, and the frame log.

:class:`CanBuses` opens one python-can bus per ``backend.buses`` entry (any interface:
socketcan, pcan, kvaser, slcan, gs_usb, ..., virtual), sends and receives raw frames, and
hands every frame to :class:`FrameLog`. The log is python-can's own ``BLFWriter``
(``frames.blf`` in the trial folder; BLF channel = bus index + 1), and beside it
``frames.json`` with the DBC's SHA-256, file name and the bus map (BLF's header has no
free-text field for it), plus a copy of the DBC itself, so a log decodes later with
cantools and the exact protocol it was written with.

On ``interface=virtual`` every channel name gets a per-backend suffix: python-can's
virtual buses are process-wide queues by name, and two backends in one process (a test
suite, a calibration followed by a trial) must not hear each other.
"""

from __future__ import annotations

import json
import select
import shutil
import time
from collections import deque
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import can

from ramiel_lab.errors import BackendFault, ConfigError, interrupts_deferred

from . import protocol
from .config import BusConfig
from .link import Link

_MAX_EARLY_FRAMES = 200_000  # ~1 min of connect-phase traffic; beyond it they are dropped


def open_bus(interface: str, bus_cfg: BusConfig, channel: str,
             extra: dict[str, Any] | None = None) -> can.BusABC:
    """One python-can bus. A missing interface/driver/channel is a ConfigError (one
    line), since it is the configuration that names it."""
    kwargs: dict[str, Any] = {**(extra or {}), **dict(bus_cfg.kwargs or {})}
    if interface == "virtual":
        kwargs.setdefault("receive_own_messages", False)
        kwargs.setdefault("preserve_timestamps", True)  # the sender's clock, as a log wants
    else:
        kwargs.setdefault("bitrate", int(bus_cfg.bitrate))
        if bus_cfg.fd:
            kwargs.setdefault("fd", True)
            kwargs.setdefault("data_bitrate", int(bus_cfg.data_bitrate))
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ImportError, ValueError, TypeError) as e:
        raise ConfigError(f"backend.buses: cannot open {interface} channel {channel!r}: "
                          f"{type(e).__name__}: {e}") from None


class _WholeContainerBLFWriter(can.BLFWriter):
    """python-can's BLFWriter whose containers and final header are written whole: a
    Ctrl-C in the middle of one (header written, data not) left the frame log unreadable
    from there on ("BLFParseError: Could not find next object"; seen once in CI)."""

    def _flush(self) -> None:
        with interrupts_deferred():
            super()._flush()

    def stop(self) -> None:
        with interrupts_deferred():
            super().stop()


class FrameLog:
    """Every frame sent and received, into ``<dir>/frames.blf`` (python-can BLFWriter),
    with ``frames.json`` (DBC hash, bus map) and ``frames.dbc`` beside it."""

    BLF = "frames.blf"
    META = "frames.json"
    DBC = "frames.dbc"

    def __init__(self, directory: Path, bus_map: list[dict[str, Any]], epoch_s: float) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        self.path = directory / self.BLF
        self._writer: can.BLFWriter | None = _WholeContainerBLFWriter(str(self.path))
        self.epoch_s = epoch_s
        meta = {"dbc_sha256": protocol.dbc_sha256(), "dbc_file": protocol.DBC_PATH.name,
                "dbc_copy": self.DBC, "blf_channel": "bus index + 1", "buses": bus_map,
                "timestamps": "epoch_s + backend clock time [s] (lockstep: simulated time)",
                "epoch_s": epoch_s}
        (directory / self.META).write_text(json.dumps(meta, indent=2))
        shutil.copyfile(protocol.DBC_PATH, directory / self.DBC)

    def write(self, bus_index: int, msg: can.Message, t_s: float, rx: bool) -> None:
        """Log ``msg`` (re-stamped in place: the caller's own copy, already sent)."""
        w = self._writer
        if w is None:
            return
        msg.timestamp = self.epoch_s + t_s
        msg.channel = bus_index
        msg.is_rx = rx
        w.on_message_received(msg)

    def close(self) -> None:
        w, self._writer = self._writer, None
        if w is not None:
            w.stop()


class CanBuses:
    """The configured buses, opened; frames in and out (and into the log)."""

    def __init__(self, interface: str, buses: Sequence[BusConfig], *,
                 channel_suffix: str = "", extra: dict[str, Any] | None = None,
                 record: bool = True) -> None:
        self.cfgs = list(buses)
        self.interfaces = [b.interface or interface for b in self.cfgs]
        self.channels = [f"{b.channel}{channel_suffix}" if itf == "virtual" else b.channel
                         for b, itf in zip(self.cfgs, self.interfaces, strict=True)]
        # python-can's udp_multicast (a loopback bridge between processes) hears its own
        # frames: they are dropped here, by sender id (a real controller does not echo)
        self.drop_ids: frozenset[int] = frozenset()
        self.buses: list[can.BusABC] = []
        self.log: FrameLog | None = None
        # frames before the trial folder exists (connect, configure): kept, then logged
        self._early: list[tuple[int, can.Message, float, bool]] = []
        self.clock: Any = None  # set by the owner: now() for the log's timestamps
        self.record = record  # False: no frame log at all (the emulator's side)
        # lock-step with the emulator in another process (link.py): counts every frame,
        # takes the link's own frames out of the stream
        self.link: Link | None = None
        self._held: deque[tuple[int, can.Message]] = deque()  # polled, not yet handled
        try:
            for b, itf, ch in zip(self.cfgs, self.interfaces, self.channels, strict=True):
                self.buses.append(open_bus(itf, b, ch, extra))
        except BaseException:
            self.shutdown()
            raise

    def bus_map(self) -> list[dict[str, Any]]:
        return [{"index": i, "blf_channel": i + 1, "interface": itf, "channel": ch,
                 "bitrate": b.bitrate, "fd": b.fd, "data_bitrate": b.data_bitrate,
                 "modules": list(b.modules), "body": b.body}
                for i, (b, itf, ch) in enumerate(zip(self.cfgs, self.interfaces,
                                                     self.channels, strict=True))]

    def start_log(self, directory: Path) -> FrameLog:
        if self.log is None:
            self.log = FrameLog(directory, self.bus_map(), float(int(time.time())))
            for i, msg, t, rx in self._early:
                self.log.write(i, msg, t, rx)
            self._early = []
        return self.log

    def _record(self, i: int, msg: can.Message, rx: bool) -> None:
        if not self.record:
            return
        if self.log is not None:
            self.log.write(i, msg, self._now(), rx)
        elif len(self._early) < _MAX_EARLY_FRAMES:
            self._early.append((i, msg, self._now(), rx))

    def _now(self) -> float:
        return float(self.clock.now()) if self.clock is not None else 0.0

    def send(self, bus_index: int, arbitration_id: int, data: bytes) -> None:
        b = self.cfgs[bus_index]
        msg = can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=data,
                          is_fd=b.fd, bitrate_switch=b.fd)
        self.send_raw(bus_index, msg)

    def send_raw(self, bus_index: int, msg: can.Message) -> None:
        """Send a prepared message (also an error frame), counted and logged."""
        try:
            self.buses[bus_index].send(msg, timeout=0.0)
        except can.CanError as e:  # bus-off, TX buffer full: the bus is not usable
            raise BackendFault(f"bus {self.channels[bus_index]}: send failed: {e}") from None
        if self.link is not None:
            self.link.count_tx(bus_index)
        self._record(bus_index, msg, rx=False)

    def send_link(self, bus_index: int, arbitration_id: int, data: bytes) -> None:
        """A lock-step frame (link.py): extended id, neither counted nor logged."""
        msg = can.Message(arbitration_id=arbitration_id, is_extended_id=True, data=data)
        try:
            self.buses[bus_index].send(msg, timeout=0.0)
        except can.CanError as e:
            raise BackendFault(f"bus {self.channels[bus_index]}: send failed: {e}") from None

    def receive(self) -> Iterator[tuple[int, can.Message]]:
        """Every frame waiting on every bus (non-blocking); first those :meth:`poll`
        took."""
        while self._held:
            yield self._held.popleft()
        yield from self._receive_live()

    def _receive_live(self) -> Iterator[tuple[int, can.Message]]:
        link = self.link
        for i, bus in enumerate(self.buses):
            while True:
                msg = bus.recv(0.0)
                if msg is None:
                    break
                if msg.arbitration_id in self.drop_ids and self.interfaces[i] == "udp_multicast":
                    continue
                if link is not None and link.on_rx(i, msg.arbitration_id, msg.is_extended_id,
                                                   bytes(msg.data)):
                    continue  # a lock-step frame: the link's, not the protocol's
                self._record(i, msg, rx=True)
                yield i, msg

    def poll(self) -> None:
        """Take every waiting frame now (the link sees its markers), to be handled
        later by :meth:`receive`."""
        self._held.extend(self._receive_live())

    def discard_held(self) -> None:
        self._held.clear()

    def wait(self, timeout_s: float) -> None:
        """Block until a bus has a frame or ``timeout_s`` passed (select on the buses'
        sockets; a short sleep where an interface has no file descriptor)."""
        fds = []
        for bus in self.buses:
            try:
                fd = bus.fileno()
            except NotImplementedError:
                fd = -1
            if fd < 0:
                time.sleep(min(timeout_s, 0.0005))
                return
            fds.append(fd)
        if fds:
            select.select(fds, [], [], timeout_s)

    def states(self) -> list[can.BusState]:
        out = []
        for bus in self.buses:
            try:
                out.append(bus.state)
            except NotImplementedError:  # pragma: no cover - interface without it
                out.append(can.BusState.ACTIVE)
        return out

    def shutdown(self) -> None:
        """Idempotent: close the log, then every bus."""
        if self.log is not None:
            self.log.close()
        for bus in self.buses:
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001 - releasing the rest matters more
                pass
        self.buses = []
