"""What "the same closed-loop behaviour" means for tests/test_loop_regression.py (issue 15).

The closed loop carries any last-bit change of its arithmetic (a dot product summed in
another order, ``math.tanh`` for ``np.tanh``) along a slightly different trajectory: the
trial may end a few ticks earlier or later, and its very last tick's state moves by
millimetres (the robot settling on its landing legs, or falling), while what a summary
reports — status, hop count, take-off and apex heights — stays put to far below a
millimetre. So these checks compare what the behaviour is, each within a tolerance
measured against round-off (``tests/data/roundoff_spread.py``: the start state moved by
±1e-12 / 1e-11 m or rad, main's code, stored in ``loop_roundoff.json``) and against real
changes (the stance attitude gain or the feed-forward slide force 1 % up, roll and pitch
torque swapped): ``tests/test_loop_regression.py`` checks that every stored round-off run
passes and every stored real change fails, and docs/benchmarks.md has the table.

Per case (:func:`case_mismatches`):

* status, hop count: exact; the status reason exact except the time in it
  (``at t=… s``), which the tick window covers;
* tick count and ``duration_s`` within ``TICK_WINDOW`` ticks: round-off moved them by up to
  3 ticks (``hop_ideal_s2``: the sit phase's end), the optimised loop (branch ``fast``) by 1;
  the 1 % thrust change by 2–25 (so the window alone would not catch it: the heights do);
* take-off, apex and jump heights within ``HEIGHT_TOL_M`` = 0.1 mm: round-off moved them by
  ≤ 4e-8 m, the optimised loop by ≤ 1.1e-11 m; a 1 % thrust change by ≥ 5.4e-4 m in every
  case;
* the mean commanded tension of wire 0 within ``MEAN_TENSION_TOL_N`` = 0.03 N: round-off
  moved it by ≤ 0.017 N (a few ticks more or less of the seated end), the 1 % attitude
  gain by 0.049 / 0.053 / 0.17 N in the three continuous hops (the one check that catches
  it under ``plant=ideal``; the ideal high jump shows it nowhere: apex +0.3 µm);
* the last tick's joints, CoG height and tension within ``LAST_TOL``: coarse, since that
  state is the most sensitive (round-off moved it by up to 2.8e-3 rad, 2.8e-3 m, 4.3 N);
  it still catches a controller that leaves the robot somewhere else (swapped torques:
  ≥ 0.7 rad).

Over a set of seeds (:func:`seed_set_mismatches`, ``plant=lab`` where the trials are the most
chaotic, three hops each): how many completed and the total hop count exactly, and the
mean take-off and apex heights over the seeds within ``SEED_MEAN_HEIGHT_TOL_M``; the tick
counts within the window. A behaviour change that shifts every seed a little (a gain)
moves the means; one seed's round-off is far below it.
"""

from __future__ import annotations

import math
import re
from typing import Any

CONTROL_DT_S = 1e-3
TICK_WINDOW = 10  # ticks
HEIGHT_TOL_M = 1e-4
MEAN_TENSION_TOL_N = 0.03
#: last-tick fingerprints: unit of the key -> absolute tolerance
LAST_TOL = {"rad": 0.015, "m": 0.015, "N": 20.0}
SEED_MEAN_HEIGHT_TOL_M = 2e-4
HEIGHTS = ("takeoff_cog_height_m", "apex_cog_height_m", "cog_jump_height_m")
_T_IN_REASON = re.compile(r"at t=[-+0-9.eE]+ s")


def _last_unit(key: str) -> str:
    if "tension" in key:
        return "N"
    if key.endswith(("_slide", "_z")):
        return "m"
    return "rad"


def _reason(text: Any) -> str:
    return _T_IN_REASON.sub("at t=… s", str(text))


def _num_off(got: Any, want: Any, tol: float) -> bool:
    """True when two summary numbers differ by more than ``tol`` (None/NaN: must match)."""
    if want is None or got is None:
        return (want is None) != (got is None)
    if math.isnan(want) or math.isnan(got):
        return math.isnan(want) != math.isnan(got)
    return abs(got - want) > tol


def case_mismatches(want: dict[str, Any], got: dict[str, Any]) -> list[str]:
    """Everything in ``got`` (one :func:`run_case` result) that is not ``want``'s behaviour."""
    bad: list[str] = []
    for k in ("status", "hop_count", "commanded_cog_height_m"):
        if got.get(k) != want.get(k):
            bad.append(f"{k} = {got.get(k)!r}, before {want.get(k)!r}")
    if _reason(got.get("status_reason")) != _reason(want.get("status_reason")):
        bad.append(f"status_reason = {got.get('status_reason')!r}, "
                   f"before {want.get('status_reason')!r}")
    if abs(got["ticks"] - want["ticks"]) > TICK_WINDOW:
        bad.append(f"ticks = {got['ticks']}, before {want['ticks']} (window ±{TICK_WINDOW})")
    if _num_off(got.get("duration_s"), want.get("duration_s"),
                (TICK_WINDOW + 0.5) * CONTROL_DT_S):
        bad.append(f"duration_s = {got.get('duration_s')}, before {want.get('duration_s')}")
    for k in HEIGHTS:
        if _num_off(got.get(k), want.get(k), HEIGHT_TOL_M):
            bad.append(f"{k} = {got.get(k)}, before {want.get(k)} (±{HEIGHT_TOL_M} m)")
    if _num_off(got.get("mean_tension_cmd_0"), want.get("mean_tension_cmd_0"),
                MEAN_TENSION_TOL_N):
        bad.append(f"mean_tension_cmd_0 = {got.get('mean_tension_cmd_0')}, "
                   f"before {want.get('mean_tension_cmd_0')} (±{MEAN_TENSION_TOL_N} N)")
    for k in sorted(want):
        if k.startswith("last_"):
            tol = LAST_TOL[_last_unit(k)]
            if _num_off(got.get(k), want[k], tol):
                bad.append(f"{k} = {got.get(k)}, before {want[k]} (±{tol})")
    return bad


def _mean(xs: list[Any]) -> float:
    vals = [x for x in xs if x is not None]
    return sum(vals) / len(vals) if vals else math.nan


def seed_set_mismatches(want: list[dict[str, Any]], got: list[dict[str, Any]]) -> list[str]:
    """The seed set's aggregate behaviour (same seeds, same order in both lists)."""
    bad: list[str] = []
    for what, f in (("completed trials", lambda rs: sum(r["status"] == "completed" for r in rs)),
                    ("total hops", lambda rs: sum(r["hop_count"] or 0 for r in rs))):
        if f(got) != f(want):
            bad.append(f"{what} = {f(got)}, before {f(want)}")
    for k in HEIGHTS[:2]:
        g, w = _mean([r.get(k) for r in got]), _mean([r.get(k) for r in want])
        if _num_off(g, w, SEED_MEAN_HEIGHT_TOL_M):
            bad.append(f"mean {k} = {g}, before {w} (±{SEED_MEAN_HEIGHT_TOL_M} m)")
    for i, (g, w) in enumerate(zip(got, want, strict=True)):
        if abs(g["ticks"] - w["ticks"]) > TICK_WINDOW:
            bad.append(f"seed #{i}: ticks = {g['ticks']}, before {w['ticks']}")
    return bad
