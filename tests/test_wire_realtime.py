"""One run of backend=wire_modules on the real clock (time.monotonic, 1 kHz deadlines):
its summary records the deadline misses and the loop's wake-up jitter (p50/p99). The
emulator runs inside the host's tick (one thread), so its CPU is part of every period;
limits that would trip on a loaded CI machine are relaxed — this run measures, the
lockstep tests judge. The figure for an idle machine is in plugins/wire_modules/README.md."""

from __future__ import annotations

import numpy as np

from ramiel_lab.results import read_summary, read_timeseries
from ramiel_lab.runner import compose_config, run_trial


def test_real_clock_run_records_deadline_misses_and_jitter(tmp_path):
    cfg = compose_config(["trial=calibration", "backend=wire_modules",
                          "backend.interface=virtual", "backend.pacing=realtime",
                          "backend.max_overruns=1000000", "backend.max_feedback_age_ms=1000",
                          "backend.heartbeat_missed_periods=1000",
                          "trial.check_move_s=0.3", "trial.check_settle_s=0.2",
                          f"results_dir={tmp_path}"])
    res = run_trial(cfg, echo=lambda s: None)
    s = read_summary(res.run_dir).iloc[0]
    n_rows = len(read_timeseries(res.run_dir))
    assert n_rows > 100
    # every tick of the trial was paced on the real clock (+ the stop tick)
    assert n_rows <= s["ticks_paced"] <= n_rows + 5
    assert 0 <= s["deadline_misses"] <= s["ticks_paced"]
    assert 0.0 <= s["loop_jitter_p50_us"] <= s["loop_jitter_p99_us"]
    assert np.isfinite(s["loop_jitter_p99_us"])
    assert res.summary["deadline_misses"] == s["deadline_misses"]
    # the trial's clock is the wall clock: trial time ~ ticks x 1 ms or more (misses)
    assert s["duration_s"] >= 0.95 * s["ticks_paced"] * 1e-3
