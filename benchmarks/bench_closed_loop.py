"""The closed loop against the physics it drives (issue 15), measured in one run.

For ``plant=ideal`` and ``plant=lab``: one ordinary ``trial=continuous_hop seed=2`` through
:func:`ramiel_lab.runner.run_trial` (estimator, attitude, QP, controller at 1 kHz, plant and
sensor models, the recorder writing its parts: everything a run does), then the
raw-physics floor: the same compiled model (the trial's own backend, connected the same
way: seated start pose) stepped with ``mj_step`` and no controller for as many physics
steps as the trial's ``duration_s`` holds. The floor is timed before and after the trial
and averaged, so a change of machine load during the run shows in both.

Printed (notes): the loop's wall time over the floor's (target <= 3x), real-time factor
``duration_s / wall_time_s`` and the logging share: the trial's per-tick log calls
(``_log``: row dict, ``TrialContext.log_tick``, ``TrialRecorder.log``) plus the recorder's
part writes (``_flush_once``, on its writer thread), over the loop's CPU time (the
trial's thread plus the writer's; target <= 10 %). The loop/floor ratio is given in wall
time (the issue's definition) and in CPU time (far less sensitive to other processes).
Also printed: MuJoCo's own share of the loop, the CPU time of the backend's
``mj_step1``/``mj_step2``/``mj_forward`` calls inside the trial (timed around each call),
against the floor: what the physics costs *in* the loop, with the Python work between
the calls (which, by all appearances, evicts MuJoCo's working set from the caches) and
``mj_forward`` once a tick on top of the steps (the reading's consistent state). And, to
tell the state's own cost apart, the
trial's own states replayed: every 10th tick's full state is saved during the trial
(``mj_getState``) and afterwards each is stepped twice in a tight loop (``mj_setState``,
then ``mj_step`` × 2, timed around the steps): what the same physics costs without the
Python between the calls.
Rows: per tick, the loop and the floor [µs].

The calibration each trial needs is run first (not timed). ``python -m benchmarks
closed_loop``; the machine is shared: compare the ratios, and state ``uptime``.
"""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from . import Row

SEED = 2
TARGET_RATIO = 3.0
TARGET_LOG_SHARE = 0.10
_notes: list[str] = []


def _floor_s(cfg: Any, n_steps: int) -> tuple[float, float]:
    """Wall and CPU time of ``n_steps`` bare ``mj_step`` on the trial's compiled model, from the
    backend's start pose (zero controls, no plant or sensor code)."""
    import mujoco
    import numpy as np

    from ramiel_lab.registry import load_backend
    from ramiel_lab.robot import robot_params

    be = load_backend(cfg.backend.name)(cfg.backend, robot_params(cfg.robot),
                                        control_rate_hz=cfg.control_rate_hz,
                                        rng=np.random.default_rng(SEED), plant=cfg.get("plant"))
    be.connect()
    try:
        m, d = be.model, be.data
        d.ctrl[:] = 0.0
        step = mujoco.mj_step
        t0, c0 = time.perf_counter(), time.thread_time()
        for _ in range(n_steps):
            step(m, d)
        return time.perf_counter() - t0, time.thread_time() - c0
    finally:
        be.shutdown()


_REPLAY_EVERY = 10  # ticks between saved states (saving one costs ~µs: every 10th only)


def _replay_cpu_s(model: Any, states: list[Any]) -> tuple[float, int]:
    """CPU time of two ``mj_step`` from each saved state, in a tight loop; (s, steps)."""
    import mujoco

    d = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    step, total = mujoco.mj_step, 0.0
    for st in states:
        mujoco.mj_setState(model, d, st, spec)
        c0 = time.thread_time()
        step(model, d)
        step(model, d)
        total += time.thread_time() - c0
    return total, 2 * len(states)


class _Timer:
    """Accumulates the wall time and the calling thread's CPU time of calls to a method
    (any thread: the recorder writes its parts on its own)."""

    def __init__(self) -> None:
        self.total_s = 0.0
        self.cpu_s = 0.0
        self.calls = 0
        self._lock = threading.Lock()

    def wrap(self, fn: Any) -> Any:
        def timed(*a: Any, **k: Any) -> Any:
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                dt, dc = time.perf_counter() - t0, time.thread_time() - c0
                with self._lock:
                    self.total_s += dt
                    self.cpu_s += dc
                    self.calls += 1
        return timed


def _one(plant: str, root: Path) -> dict[str, float]:
    import mujoco

    from ramiel_lab.registry import load_trial
    from ramiel_lab.results.recorder import TrialRecorder
    from ramiel_lab.runner import compose_config, run_trial

    cfg = compose_config(["trial=continuous_hop", f"seed={SEED}", f"plant={plant}",
                          f"results_dir={root / plant}"])
    cal_cfg = compose_config(["trial=calibration", f"plant={plant}",
                              f"results_dir={root / plant}"])
    run_trial(cal_cfg, echo=lambda *a: None)  # the calibration the trial will use
    trial_cls = load_trial("continuous_hop")
    log_t, write_t = _Timer(), _Timer()
    orig_log, orig_flush = trial_cls._log, TrialRecorder._flush_once
    physics_hz = float(cfg.backend.physics_rate_hz)
    n_pre = round(8.0 * physics_hz)
    pre_wall, pre_cpu = _floor_s(cfg, n_pre)  # the floor before the trial...
    run_t = _Timer()
    orig_run = trial_cls.run
    trial_cls.run = run_t.wrap(orig_run)
    trial_cls._log = log_t.wrap(orig_log)
    TrialRecorder._flush_once = write_t.wrap(orig_flush)
    # the backend calls these through the module (the floor calls mj_step: not wrapped)
    mj_orig = {n: getattr(mujoco, n) for n in ("mj_step1", "mj_step2", "mj_forward")}
    mj_t = {n: _Timer() for n in mj_orig}
    for n, fn in mj_orig.items():
        setattr(mujoco, n, mj_t[n].wrap(fn))
    from ramiel_lab_plugins.mujoco.backend import MujocoBackend

    states: list[Any] = []
    saved: dict[str, Any] = {}
    orig_steps = MujocoBackend.physics_steps
    spec = mujoco.mjtState.mjSTATE_INTEGRATION

    def physics_steps(be: Any, n: int) -> None:
        if be._tick % _REPLAY_EVERY == 0:
            import numpy as np

            st = np.empty(mujoco.mj_stateSize(be.model, spec))
            mujoco.mj_getState(be.model, be.data, st, spec)
            states.append(st)
            saved["model"] = be.model
        orig_steps(be, n)

    MujocoBackend.physics_steps = physics_steps  # type: ignore[method-assign]
    try:
        res = run_trial(cfg, echo=lambda *a: None)
    finally:
        trial_cls._log = orig_log
        trial_cls.run = orig_run
        TrialRecorder._flush_once = orig_flush
        for n, fn in mj_orig.items():
            setattr(mujoco, n, fn)
        MujocoBackend.physics_steps = orig_steps  # type: ignore[method-assign]
    replay_s, replay_steps = _replay_cpu_s(saved["model"], states)
    s = res.summary
    duration_s, wall_s = float(s["duration_s"]), float(s["wall_time_s"])
    n_steps = round(duration_s * physics_hz)
    # ... and after it, for the trial's own number of steps: their mean
    post_wall, post_cpu = _floor_s(cfg, n_steps)
    floor_s = 0.5 * (pre_wall / n_pre * n_steps + post_wall)
    floor_cpu_s = 0.5 * (pre_cpu / n_pre * n_steps + post_cpu)
    ticks = round(duration_s * float(cfg.control_rate_hz))
    return {"duration_s": duration_s, "wall_s": wall_s, "floor_s": floor_s,
            "n_steps": n_steps, "ticks": ticks, "log_s": log_t.cpu_s,
            "write_s": write_t.cpu_s, "status": s["status"], "hops": s["hop_count"],
            # CPU time: the trial's thread plus the writer's; much less sensitive to the
            # load of a shared machine than wall time
            "loop_cpu_s": run_t.cpu_s + write_t.cpu_s, "floor_cpu_s": floor_cpu_s,
            "mujoco_cpu_s": sum(t.cpu_s for t in mj_t.values()),
            "forward_cpu_s": mj_t["mj_forward"].cpu_s,
            # the replayed states' CPU per step, scaled to the floor's steps
            "replay_cpu_s": replay_s / replay_steps * n_steps}


def run() -> list[Row]:
    import os

    rows: list[Row] = []
    _notes.clear()
    _notes.append("load average at the start (1, 5, 15 min): "
                  + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    with tempfile.TemporaryDirectory(prefix="bench_closed_loop_") as tmp:
        for plant in ("ideal", "lab"):
            r = _one(plant, Path(tmp))
            ratio = r["wall_s"] / r["floor_s"]
            # in CPU time: the wall time of a short call on a loaded machine is mostly
            # the time the thread waited for a core
            log_share = (r["log_s"] + r["write_s"]) / r["loop_cpu_s"]
            cpu_ratio = r["loop_cpu_s"] / r["floor_cpu_s"]
            per_tick_us = 1e6 * r["wall_s"] / r["ticks"]
            floor_tick_us = 1e6 * r["floor_s"] / r["ticks"]
            rows.append(Row(f"plant={plant}: closed-loop tick (run_trial wall / ticks)",
                            per_tick_us, float("nan"), int(r["ticks"])))
            rows.append(Row(f"plant={plant}: raw-physics floor per tick (mj_step only)",
                            floor_tick_us, float("nan"), int(r["n_steps"])))
            _notes.append(
                f"plant={plant}: loop {r['wall_s']:.2f} s for {r['duration_s']:.2f} s of "
                f"trial ({r['status']}, {r['hops']} hops; real time x"
                f"{r['duration_s'] / r['wall_s']:.2f}), floor {r['floor_s']:.3f} s for "
                f"{r['n_steps']} mj_step -> loop/floor {ratio:.2f}x (target <= "
                f"{TARGET_RATIO:g}x: {'MET' if ratio <= TARGET_RATIO else 'NOT MET'}; in CPU "
                f"time {cpu_ratio:.2f}x); "
                f"logging {100 * log_share:.1f} % of the loop's CPU time (rows "
                f"{r['log_s']:.2f} s + part writes {r['write_s']:.2f} s of "
                f"{r['loop_cpu_s']:.2f} s; target <= "
                f"{100 * TARGET_LOG_SHARE:g} %: "
                f"{'MET' if log_share <= TARGET_LOG_SHARE else 'NOT MET'}); "
                f"MuJoCo inside the loop {r['mujoco_cpu_s']:.2f} s CPU = "
                f"{r['mujoco_cpu_s'] / r['floor_cpu_s']:.2f}x the floor's CPU (of which "
                f"mj_forward {r['forward_cpu_s'] / r['floor_cpu_s']:.2f}x), "
                f"{100 * r['mujoco_cpu_s'] / r['loop_cpu_s']:.0f} % of the loop's; the trial's "
                f"own states replayed in a tight loop: "
                f"{r['replay_cpu_s'] / r['floor_cpu_s']:.2f}x the floor's CPU")
    _notes.append("load average at the end (1, 5, 15 min): "
                  + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    return rows


def notes() -> list[str]:
    return list(_notes)
