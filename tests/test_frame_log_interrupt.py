"""A Ctrl-C while the wire modules' frame log writes a BLF container leaves the log
readable: the container is written whole and the stop is raised right after it
(``ramiel_lab.errors.interrupts_deferred``; CI once saw ``frames.blf`` unreadable after a
Ctrl-C: "BLFParseError: Could not find next object")."""

from __future__ import annotations

import signal

import can
import pytest
from ramiel_lab_plugins.wire_modules.bus import FrameLog

from ramiel_lab import errors


class _SignalOnWrite:
    """The log's file: the ``n``-th write delivers SIGINT to this process first (between
    a container's header and its data)."""

    def __init__(self, f, n: int):
        self._f, self._n, self.writes = f, n, 0

    def write(self, b):
        self.writes += 1
        if self.writes == self._n:
            signal.raise_signal(signal.SIGINT)  # the handler runs before the next bytecode
        return self._f.write(b)

    def __getattr__(self, name):
        return getattr(self._f, name)


@pytest.fixture
def our_sigint_handler():
    old = signal.signal(signal.SIGINT, errors.raise_keyboard_interrupt)
    yield
    signal.signal(signal.SIGINT, old)
    errors.reset_interrupted()


def test_ctrl_c_inside_a_container_write_leaves_the_log_readable(tmp_path, our_sigint_handler):
    log = FrameLog(tmp_path, [], epoch_s=0.0)
    w = log._writer
    w.file = _SignalOnWrite(w.file, n=2)  # after the container's first header
    sent = 0
    with pytest.raises(KeyboardInterrupt):
        for i in range(100_000):  # until a container is flushed (and interrupted)
            sent += 1  # (the frame whose write flushes the container is logged whole too)
            log.write(0, can.Message(arbitration_id=i % 0x7FF, data=bytes(8),
                                     is_extended_id=False), i * 1e-3, rx=False)
    assert w.file.writes >= 4, "the stop came before the container was written whole"
    log.close()
    got = list(can.BLFReader(str(tmp_path / FrameLog.BLF)))
    assert len(got) == sent  # every frame logged before the stop, readable
