"""The clocks that pace the host loop (injectable, so tests run in lockstep)."""

from __future__ import annotations

import time


class LockstepClock:
    """Simulated time: ``advance()`` moves it one control period; no waiting. The host
    and the emulator share it, so a test runs as fast as the CPU allows."""

    realtime = False

    def __init__(self, dt_s: float) -> None:
        self.dt_s = float(dt_s)
        self.ticks = 0

    def now(self) -> float:
        return self.ticks * self.dt_s  # ticks x dt: no drift from summing

    def advance(self) -> None:
        self.ticks += 1

    def sleep_until(self, t_s: float) -> float:
        return self.now()


class RealClock:
    """``time.monotonic`` since construction. ``sleep_until`` sleeps to ~0.2 ms before
    the deadline, then spins: Linux oversleeps a plain ``sleep`` by 50-100 µs."""

    realtime = True
    SPIN_S = 0.0002

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def advance(self) -> None:  # real time advances by itself
        pass

    def sleep_until(self, t_s: float) -> float:
        """Wait until ``t_s``; returns the time woken."""
        rest = t_s - self.now()
        if rest > self.SPIN_S:
            time.sleep(rest - self.SPIN_S)
        while (now := self.now()) < t_s:
            pass
        return now
