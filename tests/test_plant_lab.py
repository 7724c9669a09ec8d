"""The fitted ``plant=lab`` preset against the paper's Sec. V (issue 9, part 4), by real
simulated trials, the way ``analysis/fit_lab_plant.py`` scores them:

- ``high_jump`` commanded 1 m: CoG jump 0.73 ± 0.07 m against the TRUTH columns (the
  paper measured it with motion capture), take-off CoG ≈ 0.90 m;
- ``high_jump`` commanded 2 m: 1.59 ± 0.10 m against the SENSED columns (the paper measured
  it with the robot's T265), sensed take-off ≈ 0.57 m, the heights measured (status
  ``fell`` after the apex accepted: the paper's landing failed);
- ``continuous_hop trial.hops=8 trial.until_failure=true`` over 16 seeds (slow): median
  2–3 hops, 3–8 of 16 with ≥ 5, not all equal, falls by horizontal speed / joint range.

Plus the hop count's rule (a foot lifted while the robot sinks onto / sits on its landing
legs after the last hop is no hop), on a synthetic log.

The trials run in 2 spawned processes (the fit script's own job runner).
"""

from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from ramiel_lab_analysis.fit_lab_plant import (
    HOP_GE5_RANGE,
    HOP_MEDIAN_RANGE,
    JUMP_TARGETS_M,
    Job,
    _jobs,
    _run_job,
    score,
)
from ramiel_lab_trials.hop import summarize_hops

WORKERS = 2


def _run(jobs: list[Job]) -> list[dict]:
    with mp.get_context("spawn").Pool(min(WORKERS, len(jobs))) as pool:
        return sorted(pool.imap_unordered(_run_job, jobs), key=lambda r: (r["kind"], r["seed"]))


# --------------------------------------------------------------------------- hop count


def _log(phases: list[tuple[str, bool, float, float]]) -> pd.DataFrame:
    """A synthetic hop-trial log: (phase, foot_contact, cog_z, seconds) segments at 1 kHz."""
    rows = []
    t = 0.0
    for phase, contact, z, dur in phases:
        for _ in range(round(dur * 1000)):
            rows.append({"t": t, "phase": phase, "foot_contact": contact,
                         "cog_x": 0.0, "cog_y": 0.0, "cog_z": z, "cog_true_x": 0.0,
                         "cog_true_y": 0.0, "cog_true_z": z})
            t += 0.001
    ts = pd.DataFrame(rows)
    ts["commanded_cog_height_m"] = 0.4
    return ts


def test_hop_count_ignores_foot_lifted_while_landing():
    """Two hops, then in ``land`` the robot tips on its landing legs: the foot leaves the
    floor for 0.1 s and the true CoG rises 2 cm (what made hops=8 trials report 9). That
    is not a hop; the same lift in ``flight`` is."""
    hops = [("stance", True, 0.9, 0.2), ("flight", False, 1.2, 0.3),
            ("stance", True, 0.9, 0.2), ("flight", False, 1.2, 0.3)]
    tail = [("land", True, 0.40, 0.3), ("land", False, 0.42, 0.1), ("land", True, 0.35, 0.3),
            ("sit", True, 0.35, 0.2)]
    out, events = summarize_hops(_log(hops + tail))
    assert out["hop_count"] == 2 and list(events["hop"]) == [1, 2]
    assert out["hop_count_detector"] == 2
    # the same lift while hopping counts (a third hop)
    tail_hop = [("stance", True, 0.40, 0.3), ("flight", False, 0.42, 0.1),
                ("land", True, 0.35, 0.3)]
    out3, _ = summarize_hops(_log(hops + tail_hop))
    assert out3["hop_count"] == 3


# --------------------------------------------------------------------------- the jumps


#: the high jumps' seed: the paper's 1 m jump landed; the cable's push at the landing is
#: drawn per trial, 15 N at seed 2 (110 N at seed 0 fells both landings: docs/plant.md
#: "Fit"; the heights are the same). The fit script's --jump-seed.
JUMP_SEED = 2


def check_jumps(root: Path, params: dict | None = None) -> dict:
    """Run both high jumps under plant=lab (+ ``params``) and assert the paper's targets;
    returns what was achieved. Also used by hand to show a wrong preset fails."""
    jobs = _jobs(0, params or {}, ["plant=lab"], "jumps", 0, root, JUMP_SEED)
    trials = _run(jobs)
    ach, _ = score(trials, 0)
    print("\n", {k: (v["cog_jump_height_m"], v["takeoff_cog_height_m"], v["status"])
                  for k, v in ach.items()})
    j1, j2 = ach["jump1"], ach["jump2"]
    assert j1["measure"] == "true" and j2["measure"] == "sensed"
    t1, tol1 = JUMP_TARGETS_M[1.0]
    assert j1["cog_jump_height_m"] is not None, j1
    assert abs(j1["cog_jump_height_m"] - t1) <= tol1, j1
    assert abs(j1["takeoff_cog_height_m"] - 0.90) <= 0.05, j1
    assert j1["status"] == "completed", j1["status_reason"]  # the paper's landed fine
    t2, tol2 = JUMP_TARGETS_M[2.0]
    assert j2["status"] in ("completed", "fell"), j2["status_reason"]
    assert j2["cog_jump_height_m"] is not None, j2
    assert abs(j2["cog_jump_height_m"] - t2) <= tol2, j2
    assert abs(j2["takeoff_cog_height_m"] - 0.57) <= 0.05, j2
    # the T265's lag reads the take-off low, the apex right: the true jump is lower
    assert j2["true"]["cog_jump_height_m"] < j2["cog_jump_height_m"] - 0.2, j2
    return ach


def test_lab_high_jumps_match_the_paper(tmp_path: Path):
    """1 m: the truth (motion capture) 0.73 ± 0.07 m, take-off ≈ 0.90 m, landed; 2 m: the
    T265 (sensed) 1.59 ± 0.10 m, sensed take-off 0.57 ± 0.05 m, heights measured."""
    check_jumps(tmp_path)


# --------------------------------------------------------------------------- the hops


@pytest.mark.slow
def test_lab_hop_distribution_matches_the_paper(tmp_path: Path):
    """16 seeds of continuous_hop hops=8 until_failure: median 2-3, 3-8 with >= 5 hops,
    not all equal, and the paper's failure (horizontal speed / joint range) among the
    end reasons."""
    jobs = _jobs(0, {}, ["plant=lab"], "hops", 16, tmp_path)
    trials = _run(jobs)
    ach, _ = score(trials, 16)
    h = ach["hops"]
    print("\nhop counts", h["counts"], "end reasons", h["end_reasons"])
    assert not any(t["status"] == "error" for t in trials), [t["status_reason"] for t in trials]
    lo, hi = HOP_MEDIAN_RANGE
    assert lo <= h["median"] <= hi, h["counts"]
    lo5, hi5 = HOP_GE5_RANGE
    assert lo5 <= h["ge5"] <= hi5, h["counts"]
    assert not h["all_equal"]
    assert max(h["counts"]) <= 8, h["counts"]  # hops=8: never a 9th (hop-count rule)
    paper_kind = h["end_reasons"].get("horizontal_speed", 0) + h["end_reasons"].get(
        "joint_range", 0)
    assert paper_kind >= int(np.ceil(0.5 * sum(c < 8 for c in h["counts"]))), h["end_reasons"]
