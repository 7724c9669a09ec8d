"""trial=stand in simulation (issue 3, items 1/2): rise from seated, balance on the one leg
at x₀ with the body level, sit down — through EKF + Madgwick + QP + motor model, no
simulator truth in the loop. Results are checked from the Parquet files with plain
pandas/pyarrow (DESIGN.md §4)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from ramiel_lab.control.stand import leg_world_tilt, lqr_gain, planar_models
from ramiel_lab.kinematics import WireKinematics
from ramiel_lab.runner import compose_config, run_trial

SHORT = ["trial.hold_s=2.0", "trial.sit_s=2.0"]  # ~7.5 s simulated (rise 2 s + align 0.6)
_J = ("roll", "pitch", "slide")
# DESIGN.md §4, timeseries.parquet, written out: what every backend logs ...
TS_COLUMNS = (["t", "phase"]
              + [f"q_est_{j}" for j in _J] + [f"qd_est_{j}" for j in _J]
              + [f"wire_len_{i}" for i in range(6)] + [f"wire_speed_{i}" for i in range(6)]
              + [f"tension_cmd_{i}" for i in range(6)] + [f"tension_meas_{i}" for i in range(6)]
              + [f"current_{i}" for i in range(6)]
              + ["cog_x", "cog_y", "cog_z"]
              + ["imu_acc_x", "imu_acc_y", "imu_acc_z", "imu_gyro_x", "imu_gyro_y", "imu_gyro_z"]
              # ... and, in simulation, the truth beside it
              + [f"q_true_{j}" for j in _J] + [f"qd_true_{j}" for j in _J] + ["foot_contact"])
# §4 also names these truth columns: the rope force beside the wire modules' estimate
# tension_meas_*, and the CoG beside the sensor-based cog_*
TS_TRUTH_COLUMNS = ([f"tension_true_{i}" for i in range(6)]
                    + ["cog_true_x", "cog_true_y", "cog_true_z"])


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
    assert summary["trial"] == "stand"
    # the record the automatic jig routine just wrote is the one the trial used
    (record,) = (root / "calibrations").glob("*-calibration-s0.json")
    assert summary["calibration_id"] == record.stem
    ts = pd.read_parquet(run / "timeseries.parquet")
    assert set(TS_COLUMNS) <= set(ts.columns)
    assert list(pd.unique(ts["phase"])) == ["gyro_bias", "pretension", "align", "rise", "hold",
                                            "sit", "release", "limp"]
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
    # (the first limp tick still applies the previous command: the one-tick transport
    # delay; from the next one on the drives apply zero)
    limp = ts[ts["phase"] == "limp"]
    assert 2 <= len(limp) <= 3
    assert (limp[[f"current_cmd_{i}" for i in range(6)]].iloc[1:] == 0).all().all()
    # the measured current: zero within the current sensor's noise (0.05 A, 5 sigma)
    assert (limp[[f"current_{i}" for i in range(6)]].iloc[1:].abs() < 0.25).all().all(), \
        limp[[f"current_{i}" for i in range(6)]]
    # provenance in the Parquet key-value metadata
    md = pq.read_schema(run / "timeseries.parquet").metadata
    from omegaconf import OmegaConf

    logged_cfg = OmegaConf.create(md[b"ramiel_lab.config"].decode())
    assert logged_cfg.trial.name == "stand" and logged_cfg.seed == 0
    assert logged_cfg.trial.hold_s == 2.0 and logged_cfg.trial.sit_s == 2.0  # the overrides
    assert md[b"ramiel_lab.calibration_id"].decode() == summary["calibration_id"]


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


def test_timeseries_has_the_truth_columns_design_names(stand_run):
    _, run, _ = stand_run
    names = set(pq.read_schema(run / "timeseries.parquet").names)
    assert not set(TS_TRUTH_COLUMNS) - names, sorted(set(TS_TRUTH_COLUMNS) - names)


def _cols(prefix: str) -> list[str]:
    return [f"{prefix}_{i}" for i in range(6)]


def test_logged_values_trace_to_their_sources(stand_run, robot, backend_cfg):
    """The logged row against the facts it came from, not against the code that wrote it:
    the calibration record file, MuJoCo's own wire geometry at the true joint angles,
    the encoder, Table I's 230 N at 50 A, gravity."""
    from ramiel_lab_plugins.mujoco.model import ModelIndex, build_model, pose_wire_kinematics

    root, run, _ = stand_run
    ts = pd.read_parquet(run / "timeseries.parquet")
    cal_id = pq.read_table(run / "summary.parquet").to_pylist()[0]["calibration_id"]
    rec = json.loads((root / "calibrations" / f"{cal_id}.json").read_text())
    # one row per 1 kHz control tick, from the first tick on
    t = ts["t"].to_numpy()
    assert t[0] == pytest.approx(1e-3) and np.allclose(np.diff(t), 1e-3, rtol=0, atol=1e-9)

    # wire_len_i = g_i(q_jig) - (winding_i - winding_i at the jig), from the record file
    winding = ts[_cols("winding")].to_numpy()
    wire_len = ts[_cols("wire_len")].to_numpy()
    expect = np.asarray(rec["wire_path_at_jig_m"]) - (winding - np.asarray(rec["winding_at_jig_m"]))
    np.testing.assert_allclose(wire_len, expect, rtol=0, atol=1e-12)

    # ... and that is the true wire path (MuJoCo's tendon geometry at q_true) less the rope
    # stretch: taut at 5-41 N, the model's rope stretches 0.01-0.17 mm; never longer
    model = build_model(robot, backend_cfg)
    data, idx = mujoco.MjData(model), ModelIndex.of(model, robot)
    ctrl = ts[ts["phase"].isin(["align", "rise", "hold", "sit"])].iloc[::5]
    q_true = ctrl[[f"q_true_{j}" for j in _J]].to_numpy()
    path = np.array([pose_wire_kinematics(model, data, idx, q)[0] for q in q_true])
    stretch = path - ctrl[_cols("wire_len")].to_numpy()
    assert stretch.min() > -2e-5 and stretch.max() < 3e-4, (stretch.min(), stretch.max())
    hold = (ctrl["phase"] == "hold").to_numpy()
    tension = ctrl[_cols("tension_true")].to_numpy()
    # more load, more stretch: the lifting wires (~40 N while holding) vs the others (~5 N)
    assert tension[hold][:, :3].min() > 3 * tension[hold][:, 3:].max()
    assert stretch[hold][:, :3].min() > 3 * stretch[hold][:, 3:].max()

    # wire_speed_i is the rate of wire_len_i: its time integral is the length change
    for phase in ("rise", "hold", "sit"):
        ph = ts[ts["phase"] == phase]
        tt = ph["t"].to_numpy()
        v = ph[_cols("wire_speed")].to_numpy()
        length = ph[_cols("wire_len")].to_numpy() - ph[_cols("wire_len")].to_numpy()[0]
        integral = np.vstack([np.zeros(6), np.cumsum(0.5 * (v[1:] + v[:-1])
                                                     * np.diff(tt)[:, None], axis=0)])
        assert np.abs(integral - length).max() < 5e-4, phase  # measured <= 0.07 mm
    rise = ts[ts["phase"] == "rise"][_cols("wire_len")]
    assert (rise.max() - rise.min()).min() > 0.1  # every wire moved > 10 cm while rising

    # the current the drives applied is the tension asked for one tick earlier (the CAN
    # round trip, plant.command_delay_ticks=1) at Table I's 230 N / 50 A (wire speeds far
    # below 10.7 m/s: the torque-speed limit never clips); the measured current is it
    # plus the current sensor's 0.05 A noise
    tension_cmd = ts[_cols("tension_cmd")].to_numpy()
    applied = ts[_cols("current_cmd")].to_numpy()
    np.testing.assert_allclose(applied[1:],
                               np.clip(tension_cmd[:-1] * 50.0 / 230.0, -50.0, 50.0), rtol=1e-9)
    noise = ts[_cols("current")].to_numpy() - applied
    assert 0.04 < noise.std() < 0.06 and abs(noise.mean()) < 0.005, (noise.std(), noise.mean())

    # the IMU of the seated, level body: specific force = g straight up, no rotation
    seated = ts[ts["phase"] == "pretension"]
    acc = seated[["imu_acc_x", "imu_acc_y", "imu_acc_z"]].mean().to_numpy()
    np.testing.assert_allclose(acc, [0.0, 0.0, 9.81], atol=0.03)
    gyro = seated[["imu_gyro_x", "imu_gyro_y", "imu_gyro_z"]].mean().to_numpy()
    np.testing.assert_allclose(gyro, 0.0, atol=0.003)
