"""The host's safety trips: each check returns the reason to trip (a one-line string) or
None. :class:`plugins.wire_modules.backend.WireModulesBackend` runs them every control
period and, on the first reason, goes to the safe state in the same period (e-stop on
every bus, every module IDLE, zero current — or ``hold_tension_n`` — in every COMMAND
from then on, ``status=fault`` with the reason, the sensors still read and logged).

The firmware mirrors the ones it can see itself (watchdog, e-stop, malformed frame):
plugins/wire_modules/emulator.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import can
import numpy as np

from . import protocol as p

#: a request this far beyond the hardware's limit is a bug, not a setpoint: refused
#: (smaller excesses are clipped to the limit and flagged, as on every backend)
ABSURD_FACTOR = 2.0


@dataclass(frozen=True)
class Limits:
    max_feedback_age_s: float
    heartbeat_timeout_s: float
    max_overruns: int
    max_tension_est_n: float
    over_tension_ticks: int
    max_tension_n: float  # the robot's rated wire tension (refusal is ABSURD_FACTOR x)
    max_current_a: float
    q_min: np.ndarray
    q_max: np.ndarray
    joint_margin: float


def check_command(values: np.ndarray, tension: bool, lim: Limits) -> str | None:
    """Why a command must be refused before it is encoded (NaN, inf, absurd), or None."""
    v = np.asarray(values, float)
    if not np.all(np.isfinite(v)):
        return f"command refused before encoding: non-finite setpoint {v.tolist()}"
    top = ABSURD_FACTOR * (lim.max_tension_n if tension else lim.max_current_a)
    if np.any(np.abs(v) > top):
        unit = "N" if tension else "A"
        return (f"command refused before encoding: setpoint {float(np.max(np.abs(v))):.1f} "
                f"{unit} beyond {top:.0f} {unit}")
    return None


def feedback_age(now_s: float, rx_t: np.ndarray, echo_sent_t: np.ndarray,
                 lim: Limits) -> str | None:
    """Feedback too old: by when it arrived, or (while commanding) by the command whose
    sequence number it echoes (a frozen or delayed stream keeps arriving)."""
    age = now_s - rx_t
    age_echo = now_s - echo_sent_t  # NaN where no command to echo
    worst = np.fmax(age, age_echo)
    if np.any(worst > lim.max_feedback_age_s + 1e-9):
        w = int(np.nanargmax(worst))
        echo = "" if np.isnan(age_echo[w]) else \
            f", echoing the COMMAND of {age_echo[w] * 1e3:.1f} ms ago"
        return (f"feedback of wire {w} (module {w // 2 + 1}) is {worst[w] * 1e3:.1f} ms old "
                f"(last frame {age[w] * 1e3:.1f} ms ago{echo}) > "
                f"backend.max_feedback_age_ms={lim.max_feedback_age_s * 1e3:g}")
    return None


def heartbeats(now_s: float, hb_t: dict[int, float], lim: Limits) -> str | None:
    for node, t in hb_t.items():
        if now_s - t > lim.heartbeat_timeout_s + 1e-9:
            return (f"heartbeat of {node_name(node)} missed for {(now_s - t) * 1e3:.0f} ms "
                    f"(> {lim.heartbeat_timeout_s * 1e3:g} ms)")
    return None


def bus_states(states: list[can.BusState], channels: list[str]) -> str | None:
    for st, ch in zip(states, channels, strict=True):
        if st is can.BusState.ERROR:
            return f"bus {ch}: bus-off"
        if st is can.BusState.PASSIVE:
            return f"bus {ch}: error-passive"
    return None


def module_faults(hb_state: dict[int, int], hb_error: dict[int, int],
                  fb_fault: np.ndarray) -> str | None:
    for node, st in hb_state.items():
        if st == p.State.FAULT or hb_error.get(node, 0):
            return (f"{node_name(node)} in FAULT: error word 0x{hb_error.get(node, 0):08x} "
                    f"({error_names(hb_error.get(node, 0))})")
    if np.any(fb_fault):
        w = int(np.flatnonzero(fb_fault)[0])
        return f"module {w // 2 + 1} reports a fault (feedback of wire {w})"
    return None


class OverTension:
    """Estimated rope force above the limit for ``over_tension_ticks`` periods in a row
    (one period of a hard landing reads a few hundred N of estimator error)."""

    def __init__(self, lim: Limits) -> None:
        self.lim = lim
        self.count = np.zeros(6, int)

    def check(self, tension_est_n: np.ndarray) -> str | None:
        over = np.asarray(tension_est_n) > self.lim.max_tension_est_n
        self.count = np.where(over, self.count + 1, 0)
        if np.any(self.count >= self.lim.over_tension_ticks):
            w = int(np.argmax(self.count))
            return (f"wire {w} over-tension: estimated {float(tension_est_n[w]):.0f} N > "
                    f"backend.max_tension_est_n={self.lim.max_tension_est_n:g} N for "
                    f"{self.lim.over_tension_ticks} periods")
        return None


def joints(q: np.ndarray, lim: Limits) -> str | None:
    """The joint estimate from the calibrated wire lengths outside its range."""
    lo, hi = lim.q_min - lim.joint_margin, lim.q_max + lim.joint_margin
    bad = (q < lo) | (q > hi)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        name = ("roll", "pitch", "slide")[k]
        return (f"joint estimate {name}={float(q[k]):+.3f} outside its range "
                f"[{lim.q_min[k]:+.2f}, {lim.q_max[k]:+.2f}] by more than "
                f"backend.joint_margin={lim.joint_margin:g}")
    return None


class Overruns:
    def __init__(self, lim: Limits) -> None:
        self.lim = lim
        self.consecutive = 0

    def check(self, missed: bool) -> str | None:
        self.consecutive = self.consecutive + 1 if missed else 0
        if self.consecutive >= self.lim.max_overruns:
            return (f"{self.consecutive} consecutive loop overruns (backend.max_overruns="
                    f"{self.lim.max_overruns})")
        return None


def node_name(node: int) -> str:
    return "body node" if node == p.BODY_NODE else f"module {node}"


def error_names(word: int) -> str:
    names = [b.name or "?" for b in p.ErrorBit if word & int(b)]
    return ", ".join(names) if names else "none"
