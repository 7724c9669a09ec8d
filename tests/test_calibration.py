"""The jig routine end to end in simulation, and how trials find their calibration."""

from __future__ import annotations

import json
import re

import mujoco
import numpy as np
import pyarrow.parquet as pq
import pytest
from ramiel_lab_plugins.mujoco.model import ModelIndex, build_model, pose_wire_kinematics

from ramiel_lab import calibration as calib
from ramiel_lab.errors import CalibrationError
from ramiel_lab.registry import load_backend
from ramiel_lab.robot import robot_params
from ramiel_lab.runner import compose_config, resolve_calibration, run_trial

# What the jig routine achieves over instance seeds 0-9 (measured 2026-12-16): initial-length
# error vs the simulator's truth 4.4-5.1 um (systematic; probably the rope stretch at 0.5 N);
# check-pose error <= 2.5e-6 rad and <= 0.46 um; six-wire residual <= 0.9 um. The bounds
# are 10-20x that, so a real regression fails them (the trial's own acceptance, 0.005 rad /
# 1 mm, is ~2000x looser and is what the trial itself enforces).
MAX_TRUTH_ERROR_M = 5e-5
MAX_CHECK_ERROR_RAD = 5e-5
MAX_CHECK_ERROR_M = 1e-5
MAX_RESIDUAL_M = 2e-5
SHORT_STAND = ["trial=stand", "trial.hold_s=0.5", "trial.sit_s=0.5"]


def _calibrate(tmp_path, instance_seed: int, *extra: str):
    cfg = compose_config(["trial=calibration", f"robot.instance.seed={instance_seed}",
                          f"results_dir={tmp_path}", *extra])
    return run_trial(cfg, echo=lambda s: None)


@pytest.mark.parametrize("instance_seed", range(10))
def test_calibration_accuracy_over_seeds(tmp_path, instance_seed):
    res = _calibrate(tmp_path, instance_seed)
    assert res.status == "completed", res.summary["status_reason"]
    cal = calib.Calibration.from_file(res.run_dir / "calibration.json")
    # every wire's initial length against the simulator's instance truth
    assert cal.truth_error_m is not None
    assert np.max(np.abs(cal.truth_error_m)) < MAX_TRUTH_ERROR_M, cal.truth_error_m
    # the joint pose recovered from the calibrated lengths, at a second (check) pose
    err = np.asarray(cal.check_pose_recovered) - np.asarray(cal.check_pose)
    assert np.max(np.abs(err[:2])) < MAX_CHECK_ERROR_RAD and abs(err[2]) < MAX_CHECK_ERROR_M, err
    assert np.max(np.abs(cal.residual_m)) < MAX_RESIDUAL_M, cal.residual_m
    # record readable without the project's code; g(q_jig) in it is the wire path of the
    # compiled MuJoCo model at the jig pose (MuJoCo's tendon lengths, not our kinematics)
    data = json.loads((tmp_path / "calibrations" / f"{cal.calibration_id}.json").read_text())
    assert len(data["winding_at_jig_m"]) == 6 and data["jig_pose"] == [0.0, 0.0, 0.4]
    robot = robot_params(compose_config([f"robot.instance.seed={instance_seed}"]).robot)
    model = build_model(robot)
    g_jig, _ = pose_wire_kinematics(model, mujoco.MjData(model), ModelIndex.of(model, robot),
                                    np.array(data["jig_pose"]))
    np.testing.assert_allclose(data["wire_path_at_jig_m"], g_jig, rtol=0, atol=1e-9)
    s = pq.read_table(res.run_dir / "summary.parquet").to_pylist()[0]
    assert s["status"] == "completed" and s["calibration_id"] == cal.calibration_id


@pytest.fixture(scope="module")
def two_instances(tmp_path_factory):
    """One results root with a calibration of robot instance 1 and one of instance 2."""
    root = tmp_path_factory.mktemp("cal2")
    return root, _calibrate(root, 1), _calibrate(root, 2)


def _stale_residual_mm(msgs: list[str]) -> list[float]:
    return [float(m) for x in msgs if "fit no pose" in x
            for m in re.findall(r"residual ([0-9.]+) mm RMS", x)]


def test_latest_pointer_per_instance(two_instances):
    root, a, b = two_instances
    for seed, run in ((1, a), (2, b)):
        cfg = compose_config([f"robot.instance.seed={seed}", f"results_dir={root}"])
        msgs: list[str] = []
        cal = resolve_calibration(cfg, load_backend("mujoco"), robot_params(cfg.robot),
                                  echo=msgs.append)
        assert cal.calibration_id == run.run_dir.name and cal.instance_key.endswith(
            f"instance{seed}") and not msgs


def test_other_instance_record_is_stale_in_a_real_trial(two_instances):
    """Instance 2's record used on instance 1 through run_trial: the mismatch is named, the
    closed loop's start (ClosedLoopTrial.start) finds that the six seated wire lengths fit
    no pose (the encoder zero offsets differ by up to 2 m) and refuses before any
    controlled motion: only the pretension was applied, the record ends with the
    zero-current stop tick and says aborted."""
    root, _a, b = two_instances
    cfg = compose_config([*SHORT_STAND, "robot.instance.seed=1", f"results_dir={root}",
                          f"calibration={b.run_dir / 'calibration.json'}"])
    msgs: list[str] = []
    with pytest.raises(CalibrationError) as ei:
        run_trial(cfg, echo=msgs.append)
    assert any("was made for mujoco-ramiel-instance2, not mujoco-ramiel-instance1" in m
               for m in msgs), msgs
    (residual,) = _stale_residual_mm([str(ei.value)])
    assert residual > 50.0  # measured 976 mm
    (d,) = [p for p in root.iterdir() if p.name.endswith("-stand-s0")
            and pq.read_table(p / "summary.parquet").to_pylist()[0]["calibration_id"]
            == b.run_dir.name]
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["status"] == "aborted" and "fit no pose" in s["status_reason"], s
    ts = pq.read_table(d / "timeseries.parquet").to_pandas()
    f_max = float(ts[[f"tension_cmd_{i}" for i in range(6)]].max().max())
    assert f_max <= float(cfg.controller.pretension_n) + 1e-9, f_max
    assert ts["phase"].iloc[-1] == "stopped"
    assert (ts[[f"current_cmd_{i}" for i in range(6)]].iloc[-1] == 0).all()


@pytest.mark.parametrize("rms_mm, warned", [(1.5, False), (6.0, True)])
def test_perturbed_record_warns_with_the_residual_it_causes(two_instances, rms_mm, warned):
    """Instance 1's own record with its initial lengths shifted by a pattern no pose can
    absorb (orthogonal to the columns of J_m at the seated pose, from MuJoCo's tendon
    Jacobian): the seated six-length fit misses by exactly that pattern's RMS, and the
    loop warns above controller.stale_residual_m (3 mm) only. The warning comes at the
    start (after 0.4 s of pretension), so the trial is stopped at 1 s of trial time.
    (Run to the end, the 6 mm case still reports completed, with a true body tilt of
    0.11 rad while holding: the warning is the only sign of it.)"""
    root, a, _b = two_instances
    robot = robot_params(compose_config(["robot.instance.seed=1"]).robot)
    model = build_model(robot)
    _, jac = pose_wire_kinematics(model, mujoco.MjData(model), ModelIndex.of(model, robot),
                                  np.array([0.0, 0.0, float(robot.cfg.seated_slide_m)]))
    u, _, _ = np.linalg.svd(jac)
    delta = u[:, 3:] @ np.array([1.0, -0.5, 0.7])  # the left null space of J_m
    delta *= rms_mm * 1e-3 / np.sqrt(np.mean(delta**2))
    rec = json.loads((a.run_dir / "calibration.json").read_text())
    # l = g(q_jig) - (w - w_jig): a smaller w_jig makes every length delta shorter
    rec["winding_at_jig_m"] = (np.asarray(rec["winding_at_jig_m"]) - delta).tolist()
    rec["calibration_id"] = f"perturbed-{rms_mm}mm"
    path = root / f"perturbed-{rms_mm}mm.json"
    path.write_text(json.dumps(rec))
    cfg = compose_config([*SHORT_STAND, "robot.instance.seed=1", f"results_dir={root}",
                          f"calibration={path}", "trial.max_duration_s=2.0"])
    msgs: list[str] = []
    res = run_trial(cfg, echo=msgs.append)
    assert res.summary["calibration_id"] == f"perturbed-{rms_mm}mm"
    assert not any("was made for" in m for m in msgs)  # same instance: only the fit tells
    if warned:
        (residual,) = _stale_residual_mm(msgs)
        assert residual == pytest.approx(rms_mm, abs=0.15)
    else:
        assert _stale_residual_mm(msgs) == [] and not any("stale" in m for m in msgs), msgs
    # only warned about: the trial goes on until the time limit stops it
    assert res.status == "aborted" and "time limit" in res.summary["status_reason"]


def test_missing_instance_calibrates_first_in_simulation(tmp_path):
    cfg = compose_config(["robot.instance.seed=7", f"results_dir={tmp_path}"])
    msgs: list[str] = []
    cal = resolve_calibration(cfg, load_backend("mujoco"), robot_params(cfg.robot),
                              echo=msgs.append)
    assert any("running the jig routine first" in m for m in msgs)
    assert cal.instance_key.endswith("instance7")
    assert (tmp_path / "calibrations" / f"latest-{cal.instance_key}.json").exists()


def test_malformed_calibration_names_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"calibration_id": "x", "jig_pose": [0, 0]')
    with pytest.raises(CalibrationError, match=r"bad\.json"):
        calib.Calibration.from_file(bad)
    bad.write_text(json.dumps({"calibration_id": "x"}))
    with pytest.raises(CalibrationError, match=r"bad\.json"):
        calib.Calibration.from_file(bad)
    cfg = compose_config([f"calibration={bad}", f"results_dir={tmp_path}"])
    with pytest.raises(CalibrationError, match=r"bad\.json"):
        resolve_calibration(cfg, load_backend("mujoco"), robot_params(cfg.robot), echo=print)


def test_real_robot_without_calibration_refuses_and_says_how(tmp_path):
    class RealRobot:  # only what resolve_calibration looks at: a hardware backend class
        name = "wire_modules"
        is_simulation = False

    cfg = compose_config([f"results_dir={tmp_path}"])
    with pytest.raises(CalibrationError, match="trial=calibration backend=wire_modules"):
        resolve_calibration(cfg, RealRobot, robot_params(cfg.robot), echo=print)
    assert not (tmp_path / "calibrations").exists()


def test_the_automatic_calibration_calibrates_the_plant_being_simulated(tmp_path):
    """Issue 16 item 4: the automatic calibration of a ``plant=lab`` (or perturbed-plant)
    trial ran on the ideal plant and was stored under the ideal plant's key. Now it runs
    on the trial's own plant, under that plant's instance key, and the default plant does
    not find (or share) the record."""
    cfg = compose_config(["trial=continuous_hop", "trial.max_duration_s=0.5",
                          f"results_dir={tmp_path}", "plant=lab"])
    msgs: list[str] = []
    res = run_trial(cfg, echo=msgs.append)
    assert any("running the jig routine first" in m for m in msgs), msgs
    assert not any("does not fit" in m for m in msgs), msgs
    (cal_dir,) = [d for d in tmp_path.iterdir() if d.name.endswith("-calibration-s0")]
    cal_cfg = pq.read_schema(cal_dir / "summary.parquet").metadata[b"ramiel_lab.config"]
    assert b"name: lab" in cal_cfg  # the calibration trial ran on that plant
    cal = calib.Calibration.from_file(cal_dir / "calibration.json")
    assert re.fullmatch(r"mujoco-ramiel-instance0-lab-[0-9a-f]{8}", cal.instance_key)
    assert res.summary["calibration_id"] == cal.calibration_id
    prov = json.loads((res.run_dir / "provenance.json").read_text())
    assert prov["robot_instance"] == cal.instance_key
    assert calib.find_latest(tmp_path, "mujoco-ramiel-instance0") is None


def test_a_plant_too_far_from_the_model_fails_its_own_calibration(tmp_path):
    """``plant.anchor_error_m=0.015`` (the issue's case): calibrated on the ideal plant,
    the trial then warned the fresh record "does not fit" (5.3 mm RMS) and ran anyway. On
    its own plant the jig routine's check finds the misfit itself (~3 mm residual) and
    stores nothing: the trial refuses, naming the calibration."""
    cfg = compose_config(["trial=continuous_hop", f"results_dir={tmp_path}",
                          "plant.anchor_error_m=0.015"])
    with pytest.raises(CalibrationError, match=r"automatic calibration failed \(check pose "
                       r"not recovered"):
        run_trial(cfg, echo=lambda s: None)
    (cal_dir,) = [d for d in tmp_path.iterdir() if d.name.endswith("-calibration-s0")]
    cal_cfg = pq.read_schema(cal_dir / "summary.parquet").metadata[b"ramiel_lab.config"]
    assert b"anchor_error_m: 0.015" in cal_cfg
    assert not list((tmp_path / "calibrations").glob("latest-*.json"))
