"""Honest sensing (issue 9 part 1): what the loop reads is what the robot measures.

- The rope-force estimate (:mod:`ramiel_lab.sensing`) against its formula and against the
  simulator's rope force (``tension_true_*``) over a whole hop trial. Bound, measured on
  ``continuous_hop`` seed 0 (plant=ideal): median error 0.2 N, 90 % of ticks < 0.7 N; the
  99th percentile is 13 N (lifting wires) / 37 N (retracting), from the ticks when a rope
  snaps taut at touchdown (the estimate is one tick late, docstring of
  :class:`RopeForceEstimator`). Asserted: median < 0.5 N, 90th percentile < 1.5 N.
- The sensed CoG (T265 pose + joint estimate) against the truth.
- A snapped wire is found from the encoders, not reported by the simulator.
- The sensing rule end to end: a backend whose readings carry no truth at all runs every
  trial to the same status, with bit-identical estimates and commands.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from ramiel_lab_plugins.mujoco import MujocoBackend

from ramiel_lab import runner
from ramiel_lab.kinematics import cog_body_frame_m
from ramiel_lab.robot import N_WIRES, robot_params
from ramiel_lab.runner import compose_config, run_trial
from ramiel_lab.sensing import RopeForceEstimator, SnapDetector, rope_force_estimate_n

W = [f"{p}_{i}" for p in ("tension_meas",) for i in range(N_WIRES)]
T = [f"tension_true_{i}" for i in range(N_WIRES)]


def _run(root: Path, *overrides: str) -> Path:
    cfg = compose_config([f"results_dir={root}", *overrides])
    return run_trial(cfg, echo=lambda *a: None).run_dir


def _summary(d: Path) -> dict:
    return pq.read_table(d / "summary.parquet").to_pylist()[0]


# ----------------------------------------------------------------- the estimate, by hand


def test_rope_force_estimate_is_motor_force_less_inertia_and_friction(robot):
    # Table I: 230 N at 50 A -> 4.6 N/A; the armature is the rotor reflected to the wire
    k = robot.wire_force_per_amp_n
    a = robot.spool_armature_kg
    fc = float(robot.cfg.motor.spool_friction_n)
    assert 4.5 < k < 4.7 and 0.3 < a < 1.0
    cur = np.array([10.0, 10.0, 10.0, 0.0, 0.0, -2.0])
    speed = np.array([0.0, 1.0, -1.0, 0.0, 0.0, 0.0])  # +: winding in
    acc = np.array([0.0, 0.0, 0.0, 20.0, -20.0, 0.0])
    f = rope_force_estimate_n(cur, speed, acc, robot)
    assert f[0] == pytest.approx(10 * k)  # still: the motor's force is the rope's
    # winding in, friction takes from the rope; paying out, the rope also pulls friction
    assert f[1] == pytest.approx(10 * k - fc, abs=1e-6)
    assert f[2] == pytest.approx(10 * k + fc, abs=1e-6)
    # accelerating the spool in costs force, decelerating gives it
    assert f[3] == pytest.approx(-20 * a) and f[4] == pytest.approx(20 * a)
    assert f[5] == pytest.approx(-2 * k)


def test_estimator_differences_successive_speeds(robot):
    est = RopeForceEstimator(robot, dt_s=0.001)
    cur = np.full(N_WIRES, 5.0)
    first = est(cur, np.zeros(N_WIRES))
    np.testing.assert_allclose(first, 5.0 * robot.wire_force_per_amp_n)  # no history: a=0
    second = est(cur, np.full(N_WIRES, 0.01))  # +10 m/s² over one tick
    expected = rope_force_estimate_n(cur, np.full(N_WIRES, 0.01), np.full(N_WIRES, 10.0),
                                     robot)
    np.testing.assert_allclose(second, expected)
    est.reset()
    np.testing.assert_allclose(est(cur, np.full(N_WIRES, 0.5)),
                               rope_force_estimate_n(cur, np.full(N_WIRES, 0.5),
                                                     np.zeros(N_WIRES), robot))


def test_snap_detector_needs_a_held_shortfall():
    det = SnapDetector(dt_s=0.001, shortfall_m=0.05, hold_s=0.005)
    path = np.full(N_WIRES, 0.6)
    slack = path + 0.2  # slack: longer than the path, never a snap
    assert det.check(slack, path) == ()
    short = path.copy()
    short[2] -= 0.06
    for _ in range(4):
        assert det.check(short, path) == ()
    (msg,) = det.check(short, path)
    assert msg.startswith("wire 2 snapped") and "60 mm shorter" in msg
    assert det.check(path, path) == ()  # the count restarts once it is back


def test_estimator_on_floats_equals_the_numpy_formula(robot):
    """RopeForceEstimator runs on Python floats (issue 15); over random currents and
    speeds, with 1- and 3-tick differencing, it gives rope_force_estimate_n's values."""
    rng = np.random.default_rng(5)
    # the default robot has no viscous spool damping: a damped one exercises that term too
    damped = robot_params(compose_config(["robot.motor.spool_damping_ns_per_m=0.4"]).robot)
    for rb, n_avg in ((robot, 1), (robot, 3), (damped, 1)):
        est = RopeForceEstimator(rb, dt_s=0.001, n_avg=n_avg)
        speeds: list[np.ndarray] = []
        for _ in range(50):
            cur = rng.uniform(-50.0, 50.0, N_WIRES)
            v = rng.normal(0.0, 2.0, N_WIRES)
            v[0] = 0.0  # the smoothed Coulomb term at rest
            speeds.append(v)
            hist = speeds[-(n_avg + 1):]
            k = len(hist) - 1
            acc = (v - hist[0]) / (k * 0.001) if k else np.zeros(N_WIRES)
            got = est(cur, v)
            assert isinstance(got, np.ndarray) and got.shape == (N_WIRES,)
            np.testing.assert_allclose(got, rope_force_estimate_n(cur, v, acc, rb),
                                       rtol=1e-12, atol=1e-9)


def test_snap_detector_sees_a_short_wire_beside_a_nan():
    """A NaN in the path estimate (one wire) must not hide another wire's shortfall: the
    per-tick test on floats compares each wire, as numpy's did (NaN compares False)."""
    det = SnapDetector(dt_s=0.001, shortfall_m=0.05, hold_s=0.002)
    path = np.full(N_WIRES, 0.6)
    path[0] = np.nan
    short = np.full(N_WIRES, 0.6)
    short[4] -= 0.06
    assert det.check(short, path) == ()
    (msg,) = det.check(short, path)
    assert msg.startswith("wire 4 snapped")


# ----------------------------------------------------------------- against the simulator


@pytest.fixture(scope="module")
def hop_run(tmp_path_factory) -> Path:
    return _run(tmp_path_factory.mktemp("sensing"), "trial=continuous_hop", "trial.hops=3")


def test_rope_force_estimate_against_truth(hop_run):
    ts = pd.read_parquet(hop_run / "timeseries.parquet")
    err = np.abs(ts[W].to_numpy() - ts[T].to_numpy())
    assert np.median(err) < 0.5, np.median(err)
    assert np.percentile(err, 90) < 1.5, np.percentile(err, 90)
    # and it is no copy of the truth: noisy everywhere
    assert (err > 1e-6).mean() > 0.95


def test_sensed_cog_tracks_the_truth(hop_run):
    ts = pd.read_parquet(hop_run / "timeseries.parquet")
    ctrl = ts[~ts["phase"].isin(["gyro_bias", "pretension"])]
    assert len(ctrl) > 3000 and ctrl["cog_z"].notna().all()  # once the estimator runs
    err = np.abs(ctrl[["cog_x", "cog_y", "cog_z"]].to_numpy()
                 - ctrl[["cog_true_x", "cog_true_y", "cog_true_z"]].to_numpy())
    assert err.max() < 0.02, err.max(axis=0)  # 1 mm T265 noise + the joint estimate
    assert err.max() > 1e-4  # a measurement, not the truth
    # per hop: the T265 pose is held up to 5 ms (200 Hz) and the CoG rises at ~2.8 m/s at
    # take-off, so the measured take-off is up to 14 mm low, the jump height as much high
    s = _summary(hop_run)
    assert abs(s["cog_jump_height_m"] - s["cog_jump_height_true_m"]) < 0.02
    assert s["cog_jump_height_m"] != s["cog_jump_height_true_m"]
    ev = pd.read_parquet(hop_run / "events.parquet")
    assert {"cog_jump_height_true_m", "takeoff_cog_height_true_m"} <= set(ev.columns)


def test_body_frame_cog_matches_mujoco(make_backend, robot):
    """The nominal mass model's CoG at the true joints and body pose is MuJoCo's
    ``subtree_com`` (spools and gimbal rings, 1e-5 / 1e-3 kg, are the difference)."""
    be = make_backend()
    for q in ([0.0, 0.0, 0.3], [0.5, -0.4, 0.7], [-0.7, 0.2, 0.1]):
        be.attach_jig(np.array(q))
        tr = be.truth()
        w, x, y, z = tr.body_quat
        rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(tr.body_pos_m + rot @ cog_body_frame_m(robot, tr.q),
                                   tr.cog_m, atol=5e-4)
        be.release_jig()


def test_t265_pose_arrives_at_its_rate_and_latency(cfg):
    """200 Hz, 20 ms late: the reported sample is the pose of 20 ms ago, updated every
    5 control ticks."""
    rb = robot_params(cfg.robot)
    be = MujocoBackend(cfg.backend, rb, control_rate_hz=1000.0, rng=np.random.default_rng(0),
                       plant={"sensors": {"t265_latency_s": 0.02, "t265_pos_noise_std_m": 0.0}})
    be.connect()
    try:
        be.hold_body([0.0, 0.0, 1.0], place=True)
        be.enable()
        stamps, pos, true_z = [], [], []
        be.release_body()  # falls freely: the height changes every tick
        for _ in range(60):
            be.step()
            r = be.read()
            stamps.append(r.t265_t_s)
            pos.append(r.body_pos_m[2])
            true_z.append((r.t_s, r.truth.body_pos_m[2]))
        stamps = np.array(stamps)
        t = np.array([a for a, _ in true_z])
        assert len(np.unique(stamps[30:])) in (6, 7)  # 30 ticks at 200 Hz
        assert np.all(t[30:] - stamps[30:] >= 0.02 - 1e-9)
        assert np.all(t[30:] - stamps[30:] < 0.025 + 1e-9)
        # the reported height is the true one at the stamp (noise off), in the T265's
        # odometry frame: from where it started tracking (the placed body, 1 m up)
        k = 45
        assert pos[k] == pytest.approx(
            float(np.interp(stamps[k], t, [z for _, z in true_z])) - 1.0, abs=1e-9)
        assert pos[k] + 1.0 > true_z[k][1] + 1e-4  # falling: 20 ms ago it was higher
    finally:
        be.shutdown()


def test_t265_reports_in_its_odometry_frame_from_the_start_up_pose(cfg):
    """Origin and heading: the pose at start-up (here a body placed 1 m up, turned 0.5 rad
    about z); a later pose reads relative to it. The estimator adds the known start-up
    height back (estimator.t265_origin_height_m) — never the truth."""
    from ramiel_lab.control.pipeline import measured_cog_m
    from ramiel_lab.kinematics import CogModel

    rb = robot_params(cfg.robot)
    be = MujocoBackend(cfg.backend, rb, control_rate_hz=1000.0, rng=np.random.default_rng(0),
                       plant={"sensors": {"t265_pos_noise_std_m": 0.0,
                                          "t265_att_noise_std_rad": 0.0,
                                          "t265_vel_noise_std_mps": 0.0}})
    be.connect()
    try:
        yaw = 0.5
        q0 = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        p0 = np.array([0.3, -0.2, 1.0])
        be.hold_body(p0, q0, place=True)
        be.enable()
        r0 = be.read()
        np.testing.assert_allclose(r0.body_pos_m, 0.0, atol=1e-12)
        np.testing.assert_allclose(r0.body_quat, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
        p1 = p0 + np.array([0.1, 0.0, 0.05])  # 10 cm along the world's x, 5 cm up
        for _ in range(300):
            be.hold_body(p1, q0)
            be.step()
        r = be.read()
        c, sn = np.cos(yaw), np.sin(yaw)
        # the T265's axes are its start-up heading's: world x reads as (cos, -sin)
        want = np.array([[c, sn, 0.0], [-sn, c, 0.0], [0.0, 0.0, 1.0]]) @ (
            r.truth.body_pos_m - p0)
        assert r.t265_t_s == pytest.approx(r.t_s, abs=0.005)
        np.testing.assert_allclose(r.body_pos_m, want, atol=2e-3)  # the 5 ms hold
        assert r.body_pos_m[2] == pytest.approx(0.05, abs=2e-3)
        # the estimator: odometry + the start-up height → the world CoG height
        cog = measured_cog_m(CogModel(rb), r, r.truth.q, origin_m=(0.0, 0.0, 1.0))
        assert cog[2] == pytest.approx(r.truth.cog_m[2], abs=3e-3)
    finally:
        be.shutdown()


def test_commands_reach_the_drives_one_tick_late(make_backend):
    from ramiel_lab.backend import Command

    be = make_backend()
    be.enable()
    cur = np.zeros(N_WIRES)
    cur[0] = 3.0
    a1 = be.command(Command.currents(cur))
    assert a1.current_a[0] == 0.0  # the CAN round trip: not yet
    be.step()
    a2 = be.command(Command.currents(np.zeros(N_WIRES)))
    assert a2.current_a[0] == 3.0  # the previous request arrives now
    be.step()
    be.disable()  # limp is immediate
    assert not be._cmd_current.any()


def test_a_snapped_wire_is_found_from_the_encoders(tmp_path):
    """A wire that breaks above 231 N breaks at the first push of a hop: the simulator
    reports nothing; the loop's detector sees the wire wound in far past its path."""
    d = _run(tmp_path, "trial=continuous_hop", "trial.hops=1",
             "robot.wire.breaking_tension_n=231")
    s = _summary(d)
    assert s["status"] == "fault", s
    assert "snapped (length signature" in s["status_reason"], s["status_reason"]
    ts = pd.read_parquet(d / "timeseries.parquet")
    assert ts["phase"].iloc[-1] == "stopped"  # the zero-current tick that ends it


# ----------------------------------------------------------------- the sensing rule


class NoTruthMujoco(MujocoBackend):
    """The MuJoCo backend with the truth removed from every reading (and from the
    calibration's truth check): what the loop gets from a real robot."""

    truth_initial_winding_m = None  # type: ignore[assignment]

    def _read(self):
        return dataclasses.replace(super()._read(), truth=None)


@pytest.mark.slow
@pytest.mark.parametrize("overrides", [
    ("trial=calibration",),
    ("trial=stand", "trial.hold_s=1.0"),
    ("trial=high_jump", "trial.commanded_height=1.0"),
    ("trial=continuous_hop", "trial.hops=3"),
], ids=lambda o: o[0].split("=")[1])
def test_without_truth_every_trial_runs_the_same(tmp_path, monkeypatch, overrides):
    # plant=ideal, every trial type, truth stripped from the readings; under plant=lab, a
    # backend whose truth API raises, a fall, until_failure and a snapped wire:
    # tests/test_truth_free.py
    with_truth = _run(tmp_path / "a", *overrides)
    monkeypatch.setattr(runner, "load_backend", lambda name: NoTruthMujoco)
    without = _run(tmp_path / "b", *overrides)
    a, b = _summary(with_truth), _summary(without)
    assert a["status"] == b["status"] == "completed", (a["status_reason"], b["status_reason"])
    assert a["hop_count"] == b["hop_count"]
    ta = pd.read_parquet(with_truth / "timeseries.parquet")
    tb = pd.read_parquet(without / "timeseries.parquet")
    assert not [c for c in tb.columns if c.endswith(("_true", "_contact"))
                or "_true_" in c], "truth columns without truth"
    # the loop never saw the truth: every estimate and command is bit-identical
    own = [c for c in tb.columns if c.startswith(("q_est", "qd_est", "tension_cmd",
                                                   "tension_meas", "cog_", "current_"))]
    assert len(own) >= 30
    assert len(ta) == len(tb)
    pd.testing.assert_frame_equal(ta[own], tb[own])


def test_a_stale_t265_pose_is_not_extrapolated(cfg):
    """Review: the CoG brought the pose forward by v·age + ½·a·age² whatever its age, so a
    pose source that stopped (or pose_source=none, stamped 0) drifted the CoG by metres
    in seconds. Within MAX_POSE_EXTRAPOLATION_S it is brought forward; beyond, used as is."""
    from types import SimpleNamespace

    from ramiel_lab.control.pipeline import MAX_POSE_EXTRAPOLATION_S, measured_cog_m
    from ramiel_lab.kinematics import CogModel

    cog = CogModel(robot_params(cfg.robot))
    q = np.array([0.0, 0.0, 0.16])
    tilt = [np.cos(0.015), np.sin(0.015), 0.0, 0.0]  # 0.03 rad: gravity leaks into a

    def at(t_s: float, stamp_s: float) -> np.ndarray:
        r = SimpleNamespace(t_s=t_s, t265_t_s=stamp_s, body_pos_m=[0.0, 0.0, 0.0],
                            body_quat=tilt, body_vel_mps=[0.1, 0.0, 0.2],
                            imu_acc_mps2=[0.04, 0.0, 9.81])
        return measured_cog_m(cog, r, q)

    still = at(0.0, 0.0)
    fresh = at(0.01, 0.0)  # 10 ms old: brought forward by ~v·age
    assert fresh[2] - still[2] == pytest.approx(0.2 * 0.01, abs=2e-4)
    np.testing.assert_allclose(at(5.0, 0.0), still, atol=1e-12)  # 5 s old: as it is
    np.testing.assert_allclose(at(MAX_POSE_EXTRAPOLATION_S + 1e-3, 0.0), still, atol=1e-12)
