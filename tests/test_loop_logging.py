"""The hop trial's time-series row is built the cheap way (issue 15: logging ≤ 10 % of the
loop) but records what the straightforward way recorded: the same columns, in the same
order, with the same values, and the same summary and events from the in-memory copy.

The reference is the row-building code as it was before (commit fee4218), copied here
verbatim and patched into the trial for one run; the same fixed-seed trial is then run
with the shipped code and the two ``timeseries.parquet`` compared exactly."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

_NAN = float("nan")
_NAN3L = np.full(3, _NAN)


def _old_loop_log(self, reading, applied, phase, f, tau, sol, state, extra) -> None:
    from ramiel_lab.control.loop import _KEYS_TAU
    from ramiel_lab.estimation import roll_pitch_rad

    tau3 = tau if tau is not None else _NAN3L
    ach3 = sol.tau_achieved if sol is not None else _NAN3L
    vals = np.concatenate((tau3, ach3)).tolist()
    row: dict[str, Any] = dict(zip(_KEYS_TAU, vals, strict=True))
    row["qp_feasible"] = True if sol is None else bool(sol.feasible)
    alloc = getattr(self, "alloc", None)
    row["qp_infeasible_count"] = float(alloc.infeasible_ticks if alloc is not None else 0)
    row["body_roll_est"] = _NAN if state is None else float(state.body_roll_rad)
    row["body_pitch_est"] = _NAN if state is None else float(state.body_pitch_rad)
    tr = reading.truth
    if tr is not None:
        r, p = roll_pitch_rad(tr.body_quat)
        row["body_roll_true"], row["body_pitch_true"] = float(r), float(p)
    if self.extra_columns:
        row.update(self.extra_columns)
    if extra:
        row.update(extra)
    if state is not None:
        self.ctx.log_tick(reading, applied, phase=phase, tension_cmd_n=f, q_est=state.q,
                          qd_est=state.qd, wire_len_m=state.wire_len_m,
                          wire_speed_mps=state.wire_speed_mps, cog_m=state.cog_m, extra=row)
    else:
        self.ctx.log_tick(reading, applied, phase=phase, tension_cmd_n=f, extra=row)


_MEM_COG = ("cog_x", "cog_y", "cog_z", "cog_true_x", "cog_true_y", "cog_true_z")


def _old_hop_log(self, reading, applied, phase, f, tau, sol, state, extra) -> None:
    from ramiel_lab.estimation.phase import FOOT_HEIGHT_COLUMN, FootHeight, foot_height_m

    keys = ("t", "phase", "foot_contact", *_MEM_COG, FOOT_HEIGHT_COLUMN)
    tr = self._last_truth = reading.truth
    self._t265_z = float(reading.body_pos_m[2])
    mem = self.__dict__.setdefault("_old_mem", {k: [] for k in keys})
    mem["t"].append(float(reading.t_s))
    mem["phase"].append(phase)
    mem["foot_contact"].append(bool(tr.foot_contact) if tr is not None else None)
    cog = state.cog_m if state is not None else (_NAN, _NAN, _NAN)
    cog_true = tr.cog_m if tr is not None else (_NAN, _NAN, _NAN)
    for k, x in zip(_MEM_COG, [*np.asarray(cog, float).tolist(),
                               *np.asarray(cog_true, float).tolist()], strict=True):
        mem[k].append(x)
    foot = _NAN
    if state is not None:
        fh = self.__dict__.get("_old_foot_height")
        if fh is None:
            fh = self._old_foot_height = FootHeight(self.ctx.robot)
        # the reference formula, not the inlined FootHeight the new row uses
        foot = foot_height_m(fh.cog, fh.foot_z_leg_m, float(state.cog_m[2]), state.q,
                             reading.body_quat)
    mem[FOOT_HEIGHT_COLUMN].append(foot)
    extra = {**extra, FOOT_HEIGHT_COLUMN: foot}
    if tr is not None:
        extra["body_z_true"] = float(tr.body_pos_m[2])
    _old_loop_log(self, reading, applied, phase, f, tau, sol, state, extra)


def _old_timeseries(self) -> pd.DataFrame:
    mem = dict(self.__dict__.get("_old_mem", {}))
    if mem and all(x is None for x in mem["foot_contact"]):
        del mem["foot_contact"]
        for k in _MEM_COG[3:]:
            del mem[k]
    ts = pd.DataFrame(mem)
    ts["commanded_cog_height_m"] = self.extra_columns.get("commanded_cog_height_m", _NAN)
    return ts


def _run(overrides: list[str], root: Path) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    from ramiel_lab.runner import compose_config, run_trial

    cfg = compose_config([*overrides, f"results_dir={root}"])
    run_dir = run_trial(cfg, echo=lambda *a: None).run_dir
    return (pd.read_parquet(run_dir / "timeseries.parquet"),
            pd.read_parquet(run_dir / "summary.parquet"),
            pd.read_parquet(run_dir / "events.parquet"))


@pytest.mark.parametrize("overrides", [
    # one hop with simulator truth: seated, pretension, push, flight, landing, limp
    ["trial=continuous_hop", "trial.hops=1", "seed=2", "plant=ideal"],
    # stopped by the time limit mid-hop (the limp ticks after the loop's last); slow: two
    # whole trials, and the hop case above already runs every phase's row by default
    pytest.param(["trial=high_jump", "seed=0", "trial.max_duration_s=2.0"],
                 marks=pytest.mark.slow),
])
def test_the_row_records_what_the_straightforward_row_did(overrides, tmp_path, monkeypatch):
    from ramiel_lab_trials.hop import _HopTrial

    from ramiel_lab.control.loop import ClosedLoopTrial

    mem: dict[str, Any] = {}  # the in-memory copy summarize() reads

    def kept(fn: Any, name: str) -> Any:
        def timeseries(self: Any) -> Any:
            mem[name] = fn(self)
            return mem[name]
        return timeseries

    with monkeypatch.context() as m:
        m.setattr(_HopTrial, "_timeseries", kept(_HopTrial._timeseries, "new"))
        new_ts, new_sum, new_ev = _run(overrides, tmp_path / "new")
    with monkeypatch.context() as m:
        m.setattr(_HopTrial, "_log", _old_hop_log)
        m.setattr(_HopTrial, "_timeseries", kept(_old_timeseries, "old"))
        m.setattr(ClosedLoopTrial, "_log", _old_loop_log)
        old_ts, old_sum, old_ev = _run(overrides, tmp_path / "old")
    # the new copy is numpy columns (a run imports no pandas): the same names and values
    assert len(mem["new"]["t"]) == len(new_ts) and "foot_height_est_m" in mem["new"]
    assert list(mem["new"]) == list(mem["old"].columns)
    for c, x in mem["new"].items():
        np.testing.assert_array_equal(x, mem["old"][c].to_numpy(), err_msg=c)
    assert len(new_ts) > 300 and len(new_ts.columns) > 100
    assert list(new_ts.columns) == list(old_ts.columns)
    pd.testing.assert_frame_equal(new_ts, old_ts, check_exact=True)
    pd.testing.assert_frame_equal(new_ev, old_ev, check_exact=True)
    # the summary from the in-memory copy (the run's ids and wall time differ)
    varying = ["trial_id", "calibration_id", "wall_time_s"]
    assert {*varying, "hop_count", "drift_true_m"} <= set(new_sum.columns)
    pd.testing.assert_frame_equal(new_sum.drop(columns=varying),
                                  old_sum.drop(columns=varying), check_exact=True)
