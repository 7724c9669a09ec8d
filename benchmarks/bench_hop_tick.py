"""The controller tick of the main job: a real ``continuous_hop`` trial (7 hops, MuJoCo),
timed per tick across every phase (align, push, stance, flight, land, sit).

* "hop controller tick" = estimate + HopController.step + QP + command + log row
  = (ClosedLoopTrial.apply − the backend's tick) + HopController.step;
* "closed-loop tick incl. MuJoCo" adds the backend (2 physics steps, sensors).

The timing wraps the methods for this one run only (a benchmark, not a test).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks import Row

_notes: list[str] = []


def run() -> list[Row]:
    from ramiel_lab.control.hopping import HopController
    from ramiel_lab.control.loop import ClosedLoopTrial
    from ramiel_lab.runner import compose_config, run_trial
    from ramiel_lab.trial import TrialContext

    step0, apply0, tick0 = HopController.step, ClosedLoopTrial.apply, TrialContext.tick
    t_step: list[int] = []
    t_apply: list[int] = []
    t_tick: list[int] = []

    def timed(fn, out):
        def wrapper(*a, **k):
            t0 = time.perf_counter_ns()
            r = fn(*a, **k)
            out.append(time.perf_counter_ns() - t0)
            return r
        return wrapper

    tmp = Path(tempfile.mkdtemp(prefix="bench_hop_"))
    cfg = compose_config(["trial=continuous_hop", f"results_dir={tmp}"])
    run_trial(cfg, echo=lambda s: None)  # calibration first, untimed
    t_step.clear()
    t_apply.clear()
    t_tick.clear()
    HopController.step = timed(step0, t_step)
    ClosedLoopTrial.apply = timed(apply0, t_apply)
    TrialContext.tick = timed(tick0, t_tick)
    try:
        res = run_trial(cfg, echo=lambda s: None)
    finally:
        HopController.step, ClosedLoopTrial.apply, TrialContext.tick = step0, apply0, tick0
    # apply() calls tick() once; the pretension ticks before the loop are not in apply()
    n = min(len(t_step), len(t_apply))
    ticks_in_apply = np.array(t_tick[-len(t_apply):][:n], float)
    step = np.array(t_step[:n], float)
    apply = np.array(t_apply[:n], float)
    ctrl = (apply - ticks_in_apply + step) / 1e3
    closed = (apply + step) / 1e3

    def row(name, us):
        return Row(name, float(np.median(us)), float(np.percentile(us, 99)), len(us))

    rows = [row("hop controller tick (estimate+HopController+QP+command+log), no physics",
                ctrl),
            row("closed-loop hop tick incl. MuJoCo backend", closed),
            row("  HopController.step", step / 1e3)]
    _notes[:] = [f"continuous_hop: {res.summary['hop_count']} hops, status "
                 f"{res.summary['status']}; controller tick median {rows[0].median_us:.1f} us; "
                 f"wall {res.summary['wall_time_s']:.2f} s for {res.summary['duration_s']:.2f} s"
                 f" of trial time ({res.summary['duration_s'] / res.summary['wall_time_s']:.1f}x"
                 " real time)"]
    return rows


def notes() -> list[str]:
    return list(_notes)
