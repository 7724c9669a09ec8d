"""A high jump whose leg lands splayed (issue 14 item 7): the foot planted out to the side
holds the slide above the controller's seated slide, so its ``sit`` never comes, while the
body already sits level on its landing legs. Before: the landing push crept the leg out
for 8 s to the joint range (``high_jump 1 m plant=lab seed=1``: fell at t = 11.2 s, landed
at 2.8 s) or ran to the time limit. On today's plant seed 3 lands splayed (and 11). Now
the trial sees it seated (estimates and the T265 only) and ends within
``trial.splayed_seated_s`` of that, seated."""

from __future__ import annotations

import pandas as pd
import pyarrow.parquet as pq
import pytest

from ramiel_lab.runner import compose_config, run_trial

pytestmark = pytest.mark.slow


def test_a_splayed_landing_ends_seated_within_two_seconds(tmp_path):
    cfg = compose_config([f"results_dir={tmp_path}", "plant=lab", "trial=high_jump",
                          "trial.commanded_height=1.0", "seed=3"])
    d = run_trial(cfg, echo=lambda *a: None).run_dir
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    ts = pd.read_parquet(d / "timeseries.parquet")
    assert s["status"] == "completed", s["status_reason"]
    assert s["status_reason"].startswith("seated with the leg splayed"), s["status_reason"]
    assert s["end_state"] == "seated" and s["end_reason"] == "planned_hops"
    # the landing: the first tick of the controller's land phase
    landed = float(ts.loc[ts["phase"] == "land", "t"].iloc[0])
    assert s["duration_s"] - landed < 2.0, (landed, s["duration_s"])
    # it was splayed: the slide stayed above the seated one (estimate) …
    last = ts[ts["phase"] == "land"].iloc[-1]
    seated_x = float(cfg.robot.seated_slide_m) + float(cfg.controller.hop.seated_slide_tol_m)
    assert last["q_est_slide"] > seated_x
    assert "sit" not in set(ts["phase"])
    # … and the body sat on its landing legs, level (truth, judging only)
    assert abs(last["body_z_true"] - 0.336) < 0.01
    assert abs(last["body_roll_true"]) < 0.05 and abs(last["body_pitch_true"]) < 0.05
