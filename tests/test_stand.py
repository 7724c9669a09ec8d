"""trial=stand in simulation (issue 3, items 1/2): rise from seated, balance on the one leg
at x₀ with the body level, sit down — through EKF + Madgwick + QP + motor model, no
simulator truth in the loop. Results are checked from the Parquet files with plain
pandas/pyarrow (DESIGN.md §4)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from ramiel_lab.control.stand import leg_world_tilt, lqr_gain, planar_models
from ramiel_lab.kinematics import WireKinematics
from ramiel_lab.runner import compose_config, run_trial

SHORT = ["trial.hold_s=2.0", "trial.sit_s=2.0"]  # ~7.5 s simulated (rise 2 s + align 0.6)
TS_COLUMNS = (["t", "phase", "foot_contact"]
              + [f"{p}_{j}" for p in ("q_est", "qd_est", "q_true", "qd_true")
                 for j in ("roll", "pitch", "slide")]
              + [f"{p}_{i}" for p in ("wire_len", "wire_speed", "tension_cmd", "tension_meas",
                                      "current") for i in range(6)]
              + [f"cog_{a}" for a in "xyz"] + [f"imu_acc_{a}" for a in "xyz"]
              + [f"imu_gyro_{a}" for a in "xyz"])


@pytest.fixture(scope="module")
def stand_run(tmp_path_factory):
    """One real `ramiel-lab run trial=stand` (auto-calibrates into the tmp results_dir)."""
    root = tmp_path_factory.mktemp("stand")
    exe = Path(sys.executable).with_name("ramiel-lab")
    cmd = [str(exe) if exe.exists() else "ramiel-lab", "run", "trial=stand",
           f"results_dir={root}", *SHORT]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    runs = sorted(root.glob("*-stand-s0"))
    assert len(runs) == 1, (list(root.iterdir()), p.stdout)
    return root, runs[0], p.stdout


def test_stand_completes_and_holds_level(stand_run):
    root, run, out = stand_run
    assert "running the jig routine first" in out  # fresh results_dir → calibrated first
    summary = pq.read_table(run / "summary.parquet").to_pandas().iloc[0]
    assert summary["status"] == "completed", summary["status_reason"]
    assert summary["calibration_id"] and summary["trial"] == "stand"
    ts = pd.read_parquet(run / "timeseries.parquet")
    assert set(TS_COLUMNS) <= set(ts.columns)
    assert list(pd.unique(ts["phase"])) == ["pretension", "align", "rise", "hold", "sit",
                                            "release", "limp"]
    hold = ts[ts["phase"] == "hold"]
    x0 = float(summary["slide_target_m"])
    assert len(hold) == 2000
    # the foot alone carries the robot while holding (truth, logged beside the estimate)
    assert hold["foot_contact"].all() and not hold["body_contact"].any()
    # acceptance: slide within 5 mm of x0, body level within 0.02 rad (truth)
    assert (hold["q_true_slide"] - x0).abs().max() < 0.005
    tilt = np.hypot(hold["body_roll_true"], hold["body_pitch_true"])
    assert tilt.max() < 0.02, tilt.max()
    # the estimate within its RMS bounds vs truth
    for j in ("roll", "pitch"):
        err = hold[f"q_est_{j}"] - hold[f"q_true_{j}"]
        assert np.sqrt(np.mean(err**2)) < 0.01
    err = hold["q_est_slide"] - hold["q_true_slide"]
    assert np.sqrt(np.mean(err**2)) < 0.002
    # summary metrics agree with the time series
    assert summary["hold_body_tilt_max_true_rad"] == pytest.approx(tilt.max(), rel=1e-6)
    # seated again at the end, limp
    end = ts.iloc[-1]
    assert end["phase"] == "limp" and end["body_contact"]
    # limp really applied zero current (tension_cmd_* is logged as zeros there regardless):
    # the applied current per tick and the measured current
    limp = ts[ts["phase"] == "limp"]
    assert len(limp) > 0
    assert (limp[[f"current_cmd_{i}" for i in range(6)]] == 0).all().all()
    assert (limp[[f"current_{i}" for i in range(6)]].abs() < 1e-9).all().all(), \
        limp[[f"current_{i}" for i in range(6)]]
    # provenance in the Parquet key-value metadata
    md = pq.read_schema(run / "timeseries.parquet").metadata
    assert b"ramiel_lab.config" in md and b"slide_target_m" in md[b"ramiel_lab.config"]


def test_stand_fall_limit_from_estimates(stand_run):
    """An absurdly tight tilt limit trips the estimate-based fall detection: status fell,
    the robot limp, the data kept."""
    root, _, _ = stand_run
    cfg = compose_config(["trial=stand", f"results_dir={root}", "trial.max_body_tilt_rad=0.002",
                          "trial.hold_s=0.5", "trial.sit_s=0.5", "seed=1"])
    res = run_trial(cfg, echo=lambda s: None)
    assert res.status == "fell" and "estimate" in res.summary["status_reason"]
    ts = pd.read_parquet(res.run_dir / "timeseries.parquet")
    assert ts["phase"].iloc[-1] == "limp"


def test_balance_model_closed_loop_stable(cfg, robot):
    kin = WireKinematics(robot)
    for model in planar_models(robot, kin, float(cfg.trial.get("slide_target_m", 0.30))):
        a, b = model.state_space()
        assert np.linalg.eigvals(a).real.max() > 3.0  # the pendulum is unstable open loop
        k = lqr_gain(model, cfg.controller.stand)
        assert np.linalg.eigvals(a - b @ k[None, :]).real.max() < -0.5


def test_leg_world_tilt_composes_body_and_joint():
    assert leg_world_tilt(0.1, 0.0, -0.1, 0.0) == pytest.approx((0.0, 0.0), abs=1e-12)
    r, p = leg_world_tilt(0.0, 0.05, 0.0, 0.02)
    assert r == pytest.approx(0.0, abs=1e-12) and p == pytest.approx(0.07, abs=1e-12)
    r, p = leg_world_tilt(0.02, 0.0, 0.03, 0.0)
    assert r == pytest.approx(0.05, abs=1e-12) and p == pytest.approx(0.0, abs=1e-12)


def test_loop_log_row_matches_log_tick(tmp_path):
    """The closed loop's fast log row has log_tick's DESIGN.md §4 columns, same order and
    values, followed by the loop's own columns."""
    import logging

    from ramiel_lab import calibration as calib
    from ramiel_lab.backend import Command, instance_key
    from ramiel_lab.registry import load_backend, load_trial
    from ramiel_lab.robot import robot_params
    from ramiel_lab.trial import TrialContext

    class Rec:
        rows: list = []

        def log(self, r):
            self.rows.append(r)

    cfg = compose_config(["trial=stand", f"results_dir={tmp_path}"])
    robot = robot_params(cfg.robot)
    kin = WireKinematics(robot)
    be_cls = load_backend("mujoco")
    be = be_cls(cfg.backend, robot, control_rate_hz=1000.0, rng=np.random.default_rng(0))
    be.connect()
    q_jig = np.array([0.0, 0.0, 0.4])
    cal = calib.Calibration("c", "", "mujoco", robot.cfg.name, instance_key(be_cls, robot),
                            q_jig.tolist(), be.truth_initial_winding_m(q_jig).tolist(),
                            kin.lengths(q_jig).tolist(), [0.0] * 6)
    rec = Rec()
    ctx = TrialContext(cfg=cfg, robot=robot, kin=kin, backend=be, recorder=rec,
                       rng=np.random.default_rng(0), run_dir=tmp_path, calibration=cal,
                       log=logging.getLogger("t"), echo=lambda s: None)
    trial = load_trial("stand")(cfg.trial, ctx)
    try:
        be.enable()
        st = trial.start()
        trial.apply(np.array([0.1, -0.2, 5.0]), "x", extra={"slide_ref": 0.2})
        reading = be.read()
        applied = be.command(Command.tensions(np.full(6, 5.0)))
        st = trial.est.step(reading)  # the state of this very reading (as in apply)
        trial._log(reading, applied, "y", np.full(6, 5.0), None, None, st, {})
        fast = rec.rows[-1]
        ctx.log_tick(reading, applied, phase="y", tension_cmd_n=np.full(6, 5.0), q_est=st.q,
                     qd_est=st.qd)
        ref = rec.rows[-1]
    finally:
        be.shutdown()
    keys = list(fast)
    assert keys[: len(ref)] == list(ref)
    for k, v in ref.items():
        w = fast[k]
        assert (w == v) or (isinstance(v, float) and np.isnan(v) and np.isnan(w)) \
            or w == pytest.approx(v, rel=1e-12, abs=1e-12), k
