"""The jig routine end to end in simulation, and how trials find their calibration."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from ramiel_lab import calibration as calib
from ramiel_lab.errors import CalibrationError
from ramiel_lab.registry import load_backend
from ramiel_lab.robot import robot_params
from ramiel_lab.runner import compose_config, resolve_calibration, run_trial


def _calibrate(tmp_path, instance_seed: int, *extra: str):
    cfg = compose_config(["trial=calibration", f"robot.instance.seed={instance_seed}",
                          f"results_dir={tmp_path}", *extra])
    return run_trial(cfg, echo=lambda s: None)


@pytest.mark.parametrize("instance_seed", range(10))
def test_calibration_accuracy_over_seeds(tmp_path, instance_seed):
    res = _calibrate(tmp_path, instance_seed)
    assert res.status == "completed", res.summary["status_reason"]
    cal = calib.Calibration.from_file(res.run_dir / "calibration.json")
    # every wire's initial length within 1 mm of the truth (simulator's instance truth)
    assert cal.truth_error_m is not None
    assert np.max(np.abs(cal.truth_error_m)) < 1e-3, cal.truth_error_m
    # the joint pose recovered from the calibrated lengths, at a second (check) pose
    err = np.asarray(cal.check_pose_recovered) - np.asarray(cal.check_pose)
    assert np.max(np.abs(err[:2])) < 0.005 and abs(err[2]) < 0.001, err
    # record readable without the project's code
    data = json.loads((tmp_path / "calibrations" / f"{cal.calibration_id}.json").read_text())
    assert len(data["winding_at_jig_m"]) == 6 and data["jig_pose"] == [0.0, 0.0, 0.4]
    s = pq.read_table(res.run_dir / "summary.parquet").to_pylist()[0]
    assert s["status"] == "completed" and s["calibration_id"] == cal.calibration_id


def test_latest_pointer_per_instance_and_stale_warning(tmp_path):
    a = _calibrate(tmp_path, 1)
    b = _calibrate(tmp_path, 2)
    cfg1 = compose_config(["robot.instance.seed=1", f"results_dir={tmp_path}"])
    be = load_backend("mujoco")
    robot1 = robot_params(cfg1.robot)
    msgs: list[str] = []
    cal = resolve_calibration(cfg1, be, robot1, echo=msgs.append)
    assert cal.calibration_id == a.run_dir.name and not msgs
    # instance 2's record used for instance 1: warned
    cfg_wrong = compose_config(["robot.instance.seed=1", f"results_dir={tmp_path}",
                                f"calibration={b.run_dir / 'calibration.json'}"])
    cal = resolve_calibration(cfg_wrong, be, robot1, echo=msgs.append)
    assert cal.calibration_id == b.run_dir.name
    assert msgs and "residual" in msgs[0]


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
    with pytest.raises(CalibrationError, match="bad.json"):
        calib.Calibration.from_file(bad)
    bad.write_text(json.dumps({"calibration_id": "x"}))
    with pytest.raises(CalibrationError, match="bad.json"):
        calib.Calibration.from_file(bad)
    cfg = compose_config([f"calibration={bad}", f"results_dir={tmp_path}"])
    with pytest.raises(CalibrationError, match="bad.json"):
        resolve_calibration(cfg, load_backend("mujoco"), robot_params(cfg.robot), echo=print)


def test_real_robot_without_calibration_refuses_and_says_how(tmp_path):
    class RealRobot:  # only what resolve_calibration looks at: a hardware backend class
        name = "wire_modules"
        is_simulation = False

    cfg = compose_config([f"results_dir={tmp_path}"])
    with pytest.raises(CalibrationError, match="trial=calibration backend=wire_modules"):
        resolve_calibration(cfg, RealRobot, robot_params(cfg.robot), echo=print)
    assert not (tmp_path / "calibrations").exists()
