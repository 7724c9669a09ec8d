"""``continuous_hop`` with ``trial.until_failure=true`` (issue 8, part 2): hop until the
controller's own early-warning detector sees a failing hop coming, then land and sit;
limp only once a hard limit is crossed. docs/hopping.md 'Until failure'.

The MuJoCo model is ideal (7 of 7 hops in every seed), so the failure paths are driven by
the trial's own disturbance, a push on the body at the second lift-off: 75 N for 0.1 s
(≈ 0.7 m/s) is caught in time and the robot sits; 150 N (≈ 1.5 m/s) tumbles it past the
tilt limit in the air, so it goes limp. Without the detector the 75 N push is not caught
(the robot hops on). Every check reads the trial folder with plain pandas/pyarrow; the hop
count is recounted from the ``foot_contact`` truth column, not with ramiel_lab.events.

Runtime: four short simulated trials (≈ 3–10 s of wall time each) and fast unit tests.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from ramiel_lab.control.hopping import HopController
from ramiel_lab.kinematics import WireKinematics
from ramiel_lab.robot import robot_params
from ramiel_lab.runner import compose_config, run_trial

EXE = str(Path(sys.executable).parent / "ramiel-lab")
SEATED_Z = 0.35  # robot.seated_height_m (gimbal centre; the settled seat is ~0.336)
SEATED_TOL = 0.06  # trial.seated_height_tol_m
Q_HARD = 0.79 - 0.02  # gimbal range minus trial.joint_margin_rad
TILT_HARD = 0.6  # trial.tilt_limit_rad
WARN = {"speed": 0.8, "q": 0.79 - 0.15, "tilt": 0.5}  # the HopGains warn_* defaults
PUSH = ["trial.push_at_hop=2", "trial.push_duration_s=0.1"]


# ------------------------------------------------------------------ helpers

def liftoffs(ts: pd.DataFrame, min_rise_m: float = 0.05) -> list[float]:
    """Times the foot left the ground, from the ``foot_contact`` truth column: every
    contact → no-contact change after which the CoG rises at least ``min_rise_m`` before
    the next contact (or the end of the log). The wire pretension lifting the resting foot
    by a millimetre and the leg retracting after the landing raise the CoG by < 1 cm."""
    fc = ts["foot_contact"].astype(bool).to_numpy()
    z = ts["cog_true_z"].to_numpy(float)
    t = ts["t"].to_numpy(float)
    out = []
    for i in np.flatnonzero(fc[:-1] & ~fc[1:]) + 1:
        nxt = np.flatnonzero(fc[i:])
        j = i + int(nxt[0]) if len(nxt) else len(fc)
        if np.nanmax(z[i:j]) - z[i - 1] >= min_rise_m:
            out.append(float(t[i]))
    return out


def _summary(d: Path) -> dict:
    return pq.read_table(d / "summary.parquet").to_pylist()[0]


def _ts(d: Path) -> pd.DataFrame:
    return pd.read_parquet(d / "timeseries.parquet")


def _est_signals(ts: pd.DataFrame) -> pd.DataFrame:
    """The estimate-side quantities the detector and the hard limits look at."""
    return pd.DataFrame({
        "t": ts["t"], "phase": ts["phase"],
        "speed": np.hypot(ts["body_vel_x"], ts["body_vel_y"]),
        "q": np.maximum(ts["q_est_roll"].abs(), ts["q_est_pitch"].abs()),
        # the body tilt from the logged roll/pitch estimate (exact for a pure roll or
        # pitch; the pushes here are along x)
        "tilt": np.hypot(ts["body_roll_est"], ts["body_pitch_est"]),
    })


def _assert_sat(ts: pd.DataFrame) -> None:
    """Seated at the end by the simulator's truth: gimbal near the seated height, level."""
    last = ts.iloc[-1]
    assert abs(last["body_z_true"] - SEATED_Z) < SEATED_TOL, last["body_z_true"]
    assert abs(last["body_roll_true"]) < 0.2 and abs(last["body_pitch_true"]) < 0.2
    assert last["q_true_slide"] < 0.25  # leg back in
    phases = list(dict.fromkeys(ts["phase"]))  # in order of appearance
    assert phases[-3:] == ["land", "sit", "done"], phases
    assert "fell" not in phases


# ------------------------------------------------------------------ the detector (fast)

@pytest.fixture(scope="module")
def parts():
    cfg = compose_config(["trial=continuous_hop"])
    robot = robot_params(cfg.robot)
    return cfg, robot, WireKinematics(robot)


def _ctrl(parts, until: bool) -> HopController:
    cfg, robot, kin = parts
    return HopController(cfg.controller.hop, robot, kin, 1e-3, height_m=0.4, hops=8,
                         until_failure=until)


def test_warn_defaults_are_the_documented_ones(parts):
    g = _ctrl(parts, True).g
    assert (g.warn_speed_mps, g.warn_joint_margin_rad, g.warn_tilt_rad, g.warn_persist_s) == \
        (0.8, 0.15, 0.5, 0.02)


@pytest.mark.parametrize("cat, q, tilt, vel, modes", [
    ("horizontal_speed", (0.0, 0.0), 0.0, (0.6, 0.6), ("flight",)),  # 0.85 m/s
    ("joint_range", (0.0, -0.66), 0.0, (0.0, 0.0), ("flight", "stance")),
    ("tilt", (0.0, 0.0), 0.52, (0.0, 0.0), ("flight", "stance")),
])
def test_failing_hop_categories_and_persistence(parts, cat, q, tilt, vel, modes):
    c = np.cos(tilt)
    s = np.sin(tilt)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])  # body pitched by `tilt`
    qv, v = np.array([*q, 0.5]), np.array([*vel, 0.0])
    for mode in ("flight", "stance"):
        ctrl = _ctrl(parts, True)
        ctrl.mode = mode
        ctrl.hops = 1  # a stance after a landing (the start push's stance: test_plant_lab)
        got = [ctrl.failing_hop(k * 1e-3, qv, rot, v) for k in range(40)]
        if mode not in modes:  # horizontal speed counts in flight (and the start push) only
            assert got == [None] * 40
            continue
        first = next(k for k, w in enumerate(got) if w)
        assert first == 20  # held for warn_persist_s = 20 ms, not on the first tick
        assert got[first][0] == cat
    # a warning that does not persist resets
    ctrl = _ctrl(parts, True)
    ctrl.mode = "flight"
    calm = (np.zeros(3), np.eye(3), np.zeros(3))
    for k in range(200):
        args = (qv, rot, v) if k % 10 else calm  # 9 ms on, 1 ms off
        assert ctrl.failing_hop(k * 1e-3, *args) is None
    # just under every threshold: nothing
    ctrl = _ctrl(parts, True)
    ctrl.mode = "flight"
    a = 0.49
    rot_ok = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    for k in range(100):
        assert ctrl.failing_hop(k * 1e-3, np.array([0.63, -0.63, 0.5]), rot_ok,
                                np.array([0.56, 0.56, 0.0])) is None


def _state(t, q=(0.0, 0.0, 0.72), qd=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0)):
    return SimpleNamespace(t_s=t, q=np.array(q, float), qd=np.array(qd, float),
                           quat=np.array([1.0, 0.0, 0.0, 0.0]), body_vel_mps=np.array(vel),
                           body_roll_rad=0.0, body_pitch_rad=0.0, body_rate_radps=np.zeros(3),
                           slack=np.zeros(6, bool), wire_len_m=np.zeros(6),
                           wire_speed_mps=np.zeros(6), jac_m=None)


@pytest.mark.parametrize("until", [True, False])
def test_warning_lands_only_with_until_failure(parts, until):
    """Flight: a warning makes the next touchdown a landing; stance: land at once. Off, the
    same estimates change nothing."""
    ctrl = _ctrl(parts, until)
    ctrl.step(_state(0.0))
    ctrl.mode, ctrl._t_mode0, ctrl.hops = "flight", 0.0, 2
    for k in range(1, 100):  # 1 m/s in the air
        ctrl.step(_state(k * 1e-3, vel=(1.0, 0.0, 0.0)))
    assert ctrl.finishing is until and (ctrl.end_cause == "horizontal_speed") is until
    # touchdown: the held leg pushed in
    cmd = ctrl.step(_state(0.1, q=(0.0, 0.0, 0.70), qd=(0.0, 0.0, -1.0)))
    assert cmd.touchdown and cmd.phase == ("land" if until else "stance")

    ctrl = _ctrl(parts, until)
    ctrl.step(_state(0.0))
    ctrl.mode, ctrl._t_mode0, ctrl.hops = "stance", 0.0, 2
    phases = [ctrl.step(_state(k * 1e-3, q=(0.0, 0.7, 0.5), qd=(0.0, 0.0, 0.5))).phase
              for k in range(1, 40)]  # the gimbal at 0.70 rad: 0.09 rad from its range
    assert phases[-1] == ("land" if until else "stance")
    assert (ctrl.end_cause == "joint_range") is until


# ------------------------------------------------------------------ simulated trials

@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("until_failure_runs")


def _run(runs: Path, *overrides: str) -> Path:
    cfg = compose_config([f"results_dir={runs}", "trial=continuous_hop", "seed=0",
                          "robot.instance.seed=0", *overrides])
    return run_trial(cfg, echo=lambda *a: None).run_dir


@pytest.fixture(scope="module")
def no_push(runs) -> Path:
    """The front door: `ramiel-lab run trial=continuous_hop trial.hops=8
    trial.until_failure=true`."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    p = subprocess.run([EXE, "run", "trial=continuous_hop", "trial.hops=8",
                        "trial.until_failure=true", f"results_dir={runs}", "seed=0",
                        "robot.instance.seed=0"],
                       capture_output=True, text=True, timeout=300, cwd=runs, env=env)
    assert p.returncode == 0, p.stderr
    assert "until failure" in p.stdout and "status=completed" in p.stdout
    return Path(p.stdout.strip().splitlines()[-1].removeprefix("results: ").strip())


def test_no_push_completes_eight_hops(no_push):
    s, ts = _summary(no_push), _ts(no_push)
    assert len(liftoffs(ts)) == 8
    assert s["hop_count"] == 8 and s["hop_count_detector"] == 8
    assert (s["status"], s["status_reason"]) == ("completed", "")
    assert (s["end_reason"], s["end_state"]) == ("planned_hops", "seated")
    sig = _est_signals(ts)
    hopping = sig[sig["phase"].isin(["stance", "flight"])]
    assert hopping["q"].max() < WARN["q"] and hopping["tilt"].max() < WARN["tilt"]
    assert (hopping["phase"].eq("flight") & hopping["speed"].gt(WARN["speed"])).sum() == 0
    _assert_sat(ts)


def test_push_caught_lands_and_sits(runs):
    d = _run(runs, "trial.until_failure=true", "trial.push_force_n=[75,0,0]", *PUSH)
    s, ts = _summary(d), _ts(d)
    lifts = liftoffs(ts)
    assert s["hop_count"] == len(lifts) == 2  # the pushed hop was the last
    assert s["status"] == "fell"
    assert s["end_state"] == "seated"
    # what the detector saw, recomputed from the logged estimates: the gimbal came within
    # the warning margin of its range before the landing started, at the touchdown of
    # the pushed hop, and no hard limit was crossed
    sig = _est_signals(ts)
    t_land = float(ts.loc[ts["phase"] == "land", "t"].iloc[0])
    seen = sig[(sig["q"] > WARN["q"]) & sig["phase"].isin(["flight", "stance"])]
    assert len(seen) and seen["t"].iloc[0] <= t_land
    assert s["end_reason"] == "joint_range"
    assert lifts[-1] < seen["t"].iloc[0]
    assert sig["q"].max() < Q_HARD and sig["tilt"].max() < TILT_HARD
    r = s["status_reason"]
    assert r.startswith("hopping stopped after 2 lift-off(s): gimbal near its range")
    assert "until_failure" in r and r.endswith("landed and sat")
    _assert_sat(ts)


def test_push_not_caught_without_until_failure(runs):
    """The same push with the default (until_failure=false): the robot hops on."""
    d = _run(runs, "trial.push_force_n=[75,0,0]", *PUSH)
    s, ts = _summary(d), _ts(d)
    assert s["hop_count"] == len(liftoffs(ts)) > 2
    assert "until_failure" not in s["status_reason"]
    assert "land" not in set(ts.loc[ts["t"] < 3.0, "phase"])


def test_push_too_hard_goes_limp(runs):
    d = _run(runs, "trial.until_failure=true", "trial.push_force_n=[150,0,0]", *PUSH)
    s, ts = _summary(d), _ts(d)
    lifts = liftoffs(ts)
    assert s["hop_count"] == len(lifts) == 2
    assert (s["status"], s["end_state"]) == ("fell", "limp")
    sig = _est_signals(ts)
    # the speed warning came first, in the pushed flight …
    fast = sig[(sig["speed"] > WARN["speed"]) & (sig["phase"] == "flight")]
    assert len(fast) and fast["t"].iloc[0] > lifts[-1]
    assert s["end_reason"] == "horizontal_speed"
    # … then the body tumbled past the hard tilt limit in the air: limp, at once
    assert ts["phase"].iloc[-1] == "fell"
    before = sig.iloc[-2]  # the last controlled tick
    assert before["tilt"] > TILT_HARD - 0.02 or before["q"] > Q_HARD
    assert not ts["foot_contact"].iloc[-1]  # still in the air
    assert abs(ts["body_z_true"].iloc[-1] - SEATED_Z) > SEATED_TOL  # not seated
    r = s["status_reason"]
    assert r.startswith("hopping stopped after 2 lift-off(s): horizontal speed")
    assert "trial.tilt_limit_rad=0.6" in r and r.endswith("limp")
