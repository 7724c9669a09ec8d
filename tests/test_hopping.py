"""Hopping controller and the two hop trials in simulation (issue 4), disturbances off.

Acceptance: high_jump commanded 0.5/1.0/1.5/2.0 m reaches each within ±10 % and sits back
down; a height beyond the physics bound is refused (or saturated) with a clear message;
continuous_hop completes 7 hops and sits in 16 of 16 seeds, drifting < 0.5 m, and the
phase detector agrees with the foot-contact truth on the hop count in every run.
Results are read from the trial folders with plain pyarrow/pandas.

Runtime: one trial is 3–8 s of simulated time, ≈ 2–6 s of wall time. Seed 0 of the
16-seed series runs through the real CLI (the front door) and is not marked slow; seeds
1–15 exercise the same path and are marked ``slow`` (CI runs them: ``make test``).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from omegaconf import OmegaConf

from ramiel_lab import events as ev
from ramiel_lab.control.hopping import HopGains, as_gains, physics_bound
from ramiel_lab.kinematics import WireKinematics
from ramiel_lab.robot import robot_params
from ramiel_lab.runner import compose_config, run_trial

EXE = str(Path(sys.executable).parent / "ramiel-lab")
SEEDS = 16
SEATED_Z = 0.35  # robot.seated_height_m (gimbal centre); the settled seat is ~0.336


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    """One results root for the module: each robot instance is calibrated once."""
    return tmp_path_factory.mktemp("hop_runs")


def _run(runs: Path, *overrides: str) -> Path:
    cfg = compose_config([f"results_dir={runs}", *overrides])
    return run_trial(cfg, echo=lambda *a: None).run_dir


def _summary(run_dir: Path) -> dict:
    return pq.read_table(run_dir / "summary.parquet").to_pylist()[0]


def _assert_seated(run_dir: Path) -> None:
    ts = pd.read_parquet(run_dir / "timeseries.parquet",
                         columns=["phase", "q_true_slide", "body_roll_true", "body_pitch_true"])
    assert "sit" in set(ts["phase"]), "never reached the sit phase"
    last = ts.iloc[-1]
    assert last["q_true_slide"] < 0.25  # leg back in, body on the landing legs
    assert abs(last["body_roll_true"]) < 0.2 and abs(last["body_pitch_true"]) < 0.2


# ------------------------------------------------------------------ units (fast)

def test_gains_schema_matches_yaml():
    cfg = compose_config(["trial=continuous_hop"])
    g = as_gains(cfg.controller.hop)
    assert isinstance(g, HopGains)
    assert set(cfg.controller.hop.keys()) == set(HopGains.__dataclass_fields__)
    # the dataclass defaults are the YAML's values (one set of default gains)
    yaml_values = OmegaConf.to_container(cfg.controller.hop)
    assert dataclasses.asdict(HopGains()) == yaml_values
    # physical numbers come from the robot config, not the gains
    assert "seated_slide_m" not in yaml_values and "slide_max_m" not in yaml_values
    robot = robot_params(cfg.robot)
    assert 0.6 < g.x0_m - g.phase_threshold_m < robot.q_max[2] - 0.05  # stop room left


def test_physics_bound_from_robot_parameters():
    cfg = compose_config([])
    robot = robot_params(cfg.robot)
    seated = float(cfg.robot.seated_slide_m)
    assert seated == pytest.approx(0.161)  # the settled seated slide (robot config)
    b = physics_bound(robot, WireKinematics(robot), x_start_m=seated, x_lo_m=0.70)
    # stroke and force bind, not the torque-speed limit (DESIGN.md §5: peak wire 5-7 m/s)
    assert 1.9 < b.stroke_force_bound_m < 2.3
    assert b.motor_speed_bound_m > 5.8 > b.bound_m == b.stroke_force_bound_m
    assert b.peak_wire_speed_mps < 10.7
    # a heavier rotor lowers it (DESIGN.md §5: armature 1.0 kg -> 1.85 m at the prototype)
    heavy = robot_params(compose_config(["robot.motor.rotor_inertia_kgm2=1.6e-5"]).robot)
    assert physics_bound(heavy, WireKinematics(heavy), x_start_m=seated,
                         x_lo_m=0.70).bound_m < b.bound_m - 0.1


def test_events_helpers():
    t = np.arange(0, 2.0, 1e-3)
    z = np.full_like(t, 0.8)
    contact = np.ones_like(t, bool)
    contact[100:300] = False  # a pretension blip: the foot lifts, the CoG does not rise
    fl = (t > 1.0) & (t < 1.5)
    contact[fl] = False
    z[fl] = 0.8 + 2.45 * (t[fl] - 1.0) - 4.905 * (t[fl] - 1.0) ** 2
    phase = np.where(fl, "flight", "stance")
    phase[(t > 1.2) & (t < 1.205)] = "stance"  # a flicker the debounce removes
    ts = pd.DataFrame({"t": t, "cog_z": z, "cog_x": 0.3 * t, "cog_y": 0.0,
                       "foot_contact": contact, "phase": phase})
    truth = ev.detect_hops(ts, "contact")
    det = ev.detect_hops(ts, "detector")
    assert len(truth) == 1 == len(det)  # the blip is no hop
    cmp = ev.compare_events(truth, det)
    assert cmp["matched"] == 1 and cmp["missed"] == 0 and cmp["spurious"] == 0
    assert abs(cmp["liftoff_lag_ms"]) < 2
    assert ev.drift_m(ts) == pytest.approx(0.3 * t[-1])


# ------------------------------------------------------------------ trials

@pytest.mark.parametrize("height", [0.5, 1.0, 1.5, 2.0])
def test_high_jump_reaches_commanded_height_and_sits(runs, height):
    d = _run(runs, "trial=high_jump", f"trial.commanded_height={height}")
    s = _summary(d)
    assert s["status"] == "completed", s["status_reason"]
    assert s["commanded_cog_height_m"] == height
    assert abs(s["cog_jump_height_m"] - height) <= 0.10 * height, s["cog_jump_height_m"]
    assert s["hop_count"] == 1 == s["hop_count_detector"]
    events = pd.read_parquet(d / "events.parquet")
    assert list(events.columns[:6]) == ev.EVENT_COLUMNS and len(events) == 1
    row = events.iloc[0]
    assert row["apex_cog_height_m"] - row["takeoff_cog_height_m"] == \
        pytest.approx(s["cog_jump_height_m"])
    assert s["physics_bound_m"] > height
    _assert_seated(d)


def test_high_jump_beyond_physics_is_refused(runs):
    d = _run(runs, "trial=high_jump", "trial.commanded_height=5.8")
    s = _summary(d)
    assert s["status"] == "aborted"
    assert s["status_reason"].startswith("refused: commanded CoG jump height 5.80 m")
    assert "physics bound" in s["status_reason"] and "torque-speed" in s["status_reason"]
    assert s["duration_s"] < 0.01  # nothing moved


def test_high_jump_beyond_physics_saturates_when_asked(runs):
    d = _run(runs, "trial=high_jump", "trial.commanded_height=4.0",
             "trial.beyond_bound=saturate")
    s = _summary(d)
    assert s["status"] == "completed", s["status_reason"]
    assert s["status_reason"].startswith("saturated to ")
    assert s["cog_jump_height_m"] <= s["physics_bound_m"] + 0.02
    assert s["cog_jump_height_m"] > 0.9 * s["physics_bound_m"]


def _check_continuous(d: Path) -> dict:
    s = _summary(d)
    assert s["status"] == "completed", s["status_reason"]
    assert s["event_source"] == "contact"
    assert s["hop_count"] == 7, s
    assert s["hop_count_detector"] == s["hop_count"]  # the detector agrees with the truth
    assert s["drift_m"] < 0.5
    events = pd.read_parquet(d / "events.parquet")
    assert len(events) == 7 and (events["cog_jump_height_m"] > 0.25).all()
    ts = pd.read_parquet(d / "timeseries.parquet")
    det = ev.detect_hops(ts, "detector")
    cmp = ev.compare_events(events, det)
    assert cmp["matched"] == 7 and cmp["spurious"] == 0
    assert abs(cmp["liftoff_lag_ms"]) < 20 and abs(cmp["touchdown_lag_ms"]) < 30
    _assert_seated(d)
    return s


def test_continuous_hop_front_door_seed0(runs):
    """`ramiel-lab run trial=continuous_hop` prints hops, best CoG jump, status, folder."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    p = subprocess.run([EXE, "run", "trial=continuous_hop", f"results_dir={runs}",
                        "seed=0", "robot.instance.seed=0"],
                       capture_output=True, text=True, timeout=300, cwd=runs, env=env)
    assert p.returncode == 0, p.stderr
    out = p.stdout
    assert "status=completed" in out and "hops=7" in out and "best CoG jump=" in out
    folder = Path(out.strip().splitlines()[-1].removeprefix("results: ").strip())
    assert folder.is_dir()
    s = _check_continuous(folder)
    # recovery path: summarize() from the time series alone gives the same metrics
    from ramiel_lab_trials.hop import ContinuousHopTrial

    ts = pd.read_parquet(folder / "timeseries.parquet")
    got = ContinuousHopTrial.summarize(ts, {})
    assert got["hop_count"] == s["hop_count"]
    assert got["cog_jump_height_m"] == pytest.approx(s["cog_jump_height_m"])
    half = ContinuousHopTrial.summarize(ts.iloc[: len(ts) // 2], {})
    assert 0 < half["hop_count"] < s["hop_count"]  # a killed trial: hops so far


@pytest.mark.parametrize("seed", [pytest.param(s, marks=pytest.mark.slow)
                                  for s in range(1, SEEDS)])
def test_continuous_hop_16_seeds(runs, seed):
    d = _run(runs, "trial=continuous_hop", f"seed={seed}", f"robot.instance.seed={seed % 4}")
    _check_continuous(d)


def test_viewer_without_display_is_one_clear_line(runs):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    p = subprocess.run([EXE, "run", "trial=continuous_hop", "viewer=true",
                        f"results_dir={runs}"], capture_output=True, text=True, timeout=120,
                       cwd=runs, env=env)
    assert p.returncode == 2
    err = p.stderr.strip().splitlines()
    assert err[-1].startswith("ramiel-lab: error: viewer=true needs a display")
    assert "Traceback" not in p.stderr
