"""The fitted ``plant=lab`` preset against the paper's Sec. V (issue 14), by real simulated
trials through the fit script's own job runner (``analysis/fit_lab_plant.py``), on seeds
that neither the fit (training 0-15, held-out 100-115) nor the other tests use:

- the fit's statistics on hand-made data (energy distance, Cramér-von Mises and
  Anderson-Darling against Table II; the jumps' loss);
- ``high_jump`` 1 m and 2 m under the paper's controller (the fit's base overrides): the
  TRUE CoG rises (both of the paper's rises are true rises, DESIGN.md §3) within the
  paper's (docs/plant.md "Fit"); the default controller higher at 1 m;
- (slow) ``continuous_hop trial.hops=8 trial.until_failure=true`` over 16 seeds: the
  hop-count distribution not rejected against Table II, and the paper's failure path.

Plus the hop count's rule (a foot lifted while the robot sinks onto / sits on its landing
legs after the last hop is no hop), on a synthetic log.
"""

from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from ramiel_lab_analysis.fit_lab_plant import (
    BASE_OVERRIDES,
    JUMP_TARGETS_M,
    PAPER_HOPS,
    Job,
    _run_job,
    hop_stats,
    jobs_for,
    jump_loss,
    jump_stats,
)
from ramiel_lab_trials.hop import summarize_hops

WORKERS = 2


def _run(jobs: list[Job]) -> list[dict]:
    with mp.get_context("spawn").Pool(min(WORKERS, len(jobs))) as pool:
        return sorted(pool.imap_unordered(_run_job, jobs), key=lambda r: (r["kind"], r["seed"]))


# --------------------------------------------------------------------------- fit statistics


def _hop_rows(counts: list[int]) -> list[dict]:
    return [{"kind": "hop", "seed": i, "hop_count": c, "end_reason": "horizontal_speed"}
            for i, c in enumerate(counts)]


def test_hop_statistics_against_table_ii():
    """Table II against itself: distance 0, not rejected; all 8s (the old preset's
    survivors) or all 2s: rejected by both tests, a large energy distance."""
    same = hop_stats(_hop_rows(list(PAPER_HOPS)))
    assert same["energy_distance"] == pytest.approx(0.0, abs=1e-12)
    assert same["cvm_pvalue"] > 0.5 and same["ad_pvalue"] >= 0.25
    assert same["median"] == 2.0 and same["ge5"] == 5 and same["distinct"] == 7
    assert same["n_3_to_6"] == 4
    for bad in ([8] * 16, [2] * 16):
        h = hop_stats(_hop_rows(bad))
        assert h["cvm_pvalue"] < 0.05 and h["ad_pvalue"] < 0.05, h
        assert h["energy_distance"] > 0.3, h
    # a near miss (one 2 made a 4) is far closer than the all-2 sample
    near = list(PAPER_HOPS)
    near[0] = 4
    assert hop_stats(_hop_rows(near))["energy_distance"] < 0.2


def test_jump_loss_hand_values():
    """((rise - target)/tol)^2 per jump + ((take-off - 0.90)/0.05)^2 for the 1 m one."""
    trials = [{"kind": "jump1", "seed": 0, "cog_jump_height_true_m": 0.80,
               "takeoff_cog_height_true_m": 0.85, "status": "completed", "end_state": "seated"},
              {"kind": "jump2", "seed": 0, "cog_jump_height_true_m": 1.39,
               "takeoff_cog_height_true_m": 0.88, "status": "fell", "end_state": "fallen"}]
    js = jump_stats(trials)
    assert js["jump1"]["sat"] == 1 and js["jump2"]["sat"] == 0
    assert jump_loss(js) == pytest.approx(1.0 + 4.0 + 1.0)
    js["jump2"]["rise_true_m"] = None
    assert jump_loss(js) == pytest.approx(1.0 + 100.0 + 1.0)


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

#: seeds of these tests: neither the fit's training (0-15) nor its held-out (100-115) ones
JUMP_SEEDS = (60, 61)
HOP_SEEDS = tuple(range(200, 216))


def test_lab_high_jumps_reach_the_papers_rises(tmp_path: Path):
    """Driven by the paper's energy shaping as we read it (``controller/hop=paper``, the
    fit's base: the paper's numbers are its experiments), both jumps' TRUE CoG rise (mean
    of two seeds) within issue 14's tolerances around the paper's 0.73 / 1.59 m (± 0.07 /
    ± 0.10 m; the 2 m rise sits 6 mm inside: the fit's point is at the band's lower edge, a
    deterministic trial on a fixed seed, so only a change of the model moves it), the 1 m
    take-off at its 0.90 m (± 0.05), relatively less loss at the harder jump than the
    constant-μ capstan gave (1 m 0.763 / 2 m 1.183, the issue's measurement). The default
    controller (the leg's pick-up and the spools' inertia made up, DESIGN.md §5) jumps
    higher at 1 m on the same robot: what the lab's runs predict (docs/plant.md §5)."""
    trials = _run(jobs_for(0, {}, list(BASE_OVERRIDES), tmp_path, jump_seeds=JUMP_SEEDS))
    js = jump_stats(trials)
    print("\n", {k: (v["rise_true_m"], v["takeoff_true_m"], v["sat"]) for k, v in js.items()})
    assert not any(t["status"] == "error" for t in trials), trials
    r1, r2 = js["jump1"]["rise_true_m"], js["jump2"]["rise_true_m"]
    for h, r in ((1.0, r1), (2.0, r2)):
        want, tol = JUMP_TARGETS_M[h]
        assert abs(r - want) <= tol, (h, r)
    assert r2 / r1 > 1.183 / 0.763 + 0.05, (r1, r2)
    assert abs(js["jump1"]["takeoff_true_m"] - 0.90) <= 0.05
    # measured 2026-12-25: 1 m 0.717 m, 2 m 1.496 m (0.006 m inside the paper's band: the
    # fit's point sits at its lower edge, docs/plant.md §5), the default controller 0.923 m
    ours = _run(jobs_for(1, {}, ["plant=lab"], tmp_path, jump_seeds=JUMP_SEEDS,
                         jump2_seeds=()))
    r1_ours = jump_stats(ours)["jump1"]["rise_true_m"]
    print(" default controller, 1 m:", r1_ours)
    assert r1_ours > r1 + 0.1, (r1_ours, r1)


@pytest.mark.slow
def test_lab_hop_distribution_is_table_ii_like(tmp_path: Path):
    """16 seeds of continuous_hop hops=8 until_failure under the fit's base overrides (the
    paper's energy shaping): the issue's shape targets that the fit reaches (>= 5 hops in
    3-9 of 16, >= 4 distinct counts, >= 2 trials with 3-6 hops), the median within Table
    II's 2 ± 1, the Cramér-von Mises two-sample test against Table II not rejecting at 5 %
    (measured 2026-12-25 on these seeds: counts 3, 0, 2, 7, 8, 1, 0, 2, 3, 0, 7, 1, 4, 8, 6,
    0, median 2.5, p = 0.214; 0.062 and 0.151 on seeds 300-315 and 500-515, 0.077 on the
    held-out 100-115, 0.149 on the training 0-15: with 16 trials a seed set alone moves p
    by that much, so this is a check of these seeds, not a proof of the model), never a
    9th hop, and the paper's failure (horizontal speed / joint range) ending most early
    trials."""
    trials = _run(jobs_for(0, {}, list(BASE_OVERRIDES), tmp_path, hop_seeds=HOP_SEEDS))
    h = hop_stats(trials)
    print("\nhop counts", h["counts"], "end reasons", h["end_reasons"], "CvM p",
          h["cvm_pvalue"])
    assert not any(t["status"] == "error" for t in trials), [t["status_reason"] for t in trials]
    assert h["cvm_pvalue"] >= 0.05, h["counts"]
    assert 3 <= h["ge5"] <= 9 and h["distinct"] >= 4 and h["n_3_to_6"] >= 2, h["counts"]
    assert h["median"] <= 3 and max(h["counts"]) <= 8, h["counts"]
    paper_kind = h["end_reasons"].get("horizontal_speed", 0) + h["end_reasons"].get(
        "joint_range", 0)
    assert paper_kind >= int(np.ceil(0.5 * sum(c < 8 for c in h["counts"]))), h["end_reasons"]


# --------------------------------------------------------------------------- the paper's 0
# (Table II's 0: the trial failed at the start push, the leg never left the ground)


def test_draped_start_bound_and_rate():
    """A cable draped over the seated robot bounds the start push like a landing (1.0 N s),
    a cable hanging clear by its weight only (0.25 N s); the draped trials come at the
    stated rate, from a stream of their own."""
    from ramiel_lab_plugins.mujoco.plant import draw_event_impulse_ns, start_draped

    from ramiel_lab.schemas import TetherConfig

    t = TetherConfig(enabled=True, contact_impulse_std_ns=5.0, contact_impulse_max_ns=1.0,
                     contact_start_impulse_max_ns=0.25)
    rng = np.random.default_rng(0)
    assert max(draw_event_impulse_ns(rng, t, "start_draped") for _ in range(500)) == \
        pytest.approx(1.0)
    assert max(draw_event_impulse_ns(rng, t, "start") for _ in range(500)) == \
        pytest.approx(0.25)
    rate = np.mean([start_draped(s, 0.1) for s in range(4000)])
    assert rate == pytest.approx(0.1, abs=0.015)
    assert not any(start_draped(s, 0.0) for s in range(200))
    assert all(start_draped(s, 1.0) for s in range(200))


def _lab_backend(overrides: list[str], seed: int):
    from ramiel_lab_plugins.mujoco.backend import MujocoBackend

    from ramiel_lab.robot import robot_params
    from ramiel_lab.runner import compose_config

    cfg = compose_config(["plant=lab", *overrides])
    be = MujocoBackend(cfg.backend, robot_params(cfg.robot), control_rate_hz=1000.0,
                       rng=np.random.default_rng(seed), plant=cfg.plant)
    be.connect()
    return be


def test_draped_start_changes_only_the_start_bound():
    """Draped or not, the per-event stream draws the same impulses and directions; only
    the start push's cap differs (kind "start_draped"), and describe() records it."""
    evs = {}
    for p in (0.0, 1.0):
        be = _lab_backend(["plant.tether.contact_impulse_std_ns=5.0",
                           f"plant.tether.contact_start_draped_prob={p}"], seed=7)
        try:
            pl = be.plant
            pl._event_push(0.5, True, 1.0)  # the start push (body rising, foot down)
            pl._event_push(0.8, False, 2.0)  # lift-off
            pl._event_push(1.2, True, -2.0)  # a landing
            evs[p] = list(pl.draws.events)
            assert pl.describe()["tether_start_draped"] is (p == 1.0)
        finally:
            be.shutdown()
    (k0, j0), (k1, j1) = [(e[0][1], e[0][2]) for e in (evs[0.0], evs[1.0])]
    assert (k0, k1) == ("start", "start_draped")
    assert j0 == pytest.approx(0.25) and j1 == pytest.approx(1.0)  # |N(0, 5)| > both caps
    assert evs[0.0][0][3] == evs[1.0][0][3]  # same direction
    assert evs[0.0][1][1:] == evs[1.0][1][1:]  # the landing: the same draw


def test_start_push_stance_warns_on_horizontal_speed():
    """The early warning watches the start push's stance (no lift-off yet) for horizontal
    speed: a start push that leaves sideways faster than warn_speed_mps is not completed
    (the paper's 0); in a later stance the speed is being absorbed and does not count."""
    from ramiel_lab.control.hopping import HopController
    from ramiel_lab.kinematics import WireKinematics
    from ramiel_lab.robot import robot_params
    from ramiel_lab.runner import compose_config

    cfg = compose_config(["trial=continuous_hop"])
    robot = robot_params(cfg.robot)
    kin = WireKinematics(robot)
    q, rot = np.array([0.0, 0.0, 0.5]), np.eye(3)
    for hops, v, fires in ((0, 0.85, True), (1, 0.85, False), (0, 0.79, False)):
        ctrl = HopController(cfg.controller.hop, robot, kin, 1e-3, height_m=0.4, hops=8,
                             until_failure=True)
        ctrl.mode, ctrl.hops = "stance", hops
        vel = np.array([v / np.sqrt(2), v / np.sqrt(2), 0.0])
        got = [ctrl.failing_hop(k * 1e-3, q, rot, vel) for k in range(40)]
        if fires:
            assert got[19] is None and got[20] is not None, (hops, v)
            assert got[20][0] == "horizontal_speed"
        else:
            assert got == [None] * 40, (hops, v)


def test_draped_start_push_can_end_a_trial_with_no_hop(tmp_path: Path):
    """The paper's 0: a draped cable's start push at its 1.0 N s bound (std 40 N s: every
    draw at the cap) leaves the start stance sideways, the early warning lands the robot
    from that stance and the leg never leaves the ground (hop_count 0, detector and
    contact truth); the same trial with the cable hanging clear (0.25 N s) hops."""
    base = ["plant=lab", "plant.tether.contact_impulse_std_ns=40",
            "plant.tether.contact_impulse_max_ns=1.0"]
    rows = _run([Job(i, "hop", 60, (*base, f"plant.tether.contact_start_draped_prob={p}",
                                    "trial=continuous_hop", "trial.hops=8",
                                    "trial.until_failure=true", "seed=60"),
                     str(tmp_path / f"p{p}")) for i, p in enumerate((1.0, 0.0))])
    draped, clear = sorted(rows, key=lambda r: r["point"])
    print("\n", [(r["hop_count"], r["end_reason"], r["status_reason"][:90]) for r in rows])
    assert draped["hop_count"] == 0 and draped["hop_count_detector"] == 0, draped
    assert draped["end_reason"] == "horizontal_speed", draped
    assert "after 0 lift-off" in draped["status_reason"], draped
    assert clear["hop_count"] >= 1, clear
