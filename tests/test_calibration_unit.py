"""Calibration records without a simulator: the length formula, validation, the JSON
record and its ``latest`` pointer on disk (read back with :mod:`json`), the geometry
check against a robot, and the per-instance lock."""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from ramiel_lab import calibration as calib
from ramiel_lab.calibration import Calibration
from ramiel_lab.errors import CalibrationError

PATH = [0.5, 0.625, 0.75, 0.875, 1.0, 1.125]
WIND = [0.125, 0.25, 0.375, 0.5, 0.625, 0.75]


def _record(**kw) -> Calibration:
    base = dict(calibration_id="cal-1", created_utc="2026-12-16T00:00:00Z", backend="mujoco",
                robot="ramiel", instance_key="sim/seed 3", jig_pose=[0.0, 0.0, 0.25],
                winding_at_jig_m=list(WIND), wire_path_at_jig_m=list(PATH),
                residual_m=[0.0] * 6)
    base.update(kw)
    return Calibration(**base)


# ---------------------------------------------------------------------------- use


def test_wire_lengths_follow_the_encoder():
    cal = _record()
    # winding in by 1/8 m shortens the path by 1/8 m; paying out lengthens it
    winding = np.array(WIND) + np.array([0.125, -0.125, 0.0, 0.25, -0.25, 0.0625])
    np.testing.assert_array_equal(
        cal.wire_lengths(winding),
        np.array(PATH) - np.array([0.125, -0.125, 0.0, 0.25, -0.25, 0.0625]))
    np.testing.assert_array_equal(cal.wire_lengths(np.array(WIND)), PATH)  # at the jig
    np.testing.assert_array_equal(Calibration.wire_speeds(np.array([1.0, -2.0, 0.0])),
                                  [-1.0, 2.0, 0.0])


# ---------------------------------------------------------------------------- validate


def test_a_good_record_validates():
    _record().validate()
    _record(check_pose=[0.0, 0.0, 0.3], check_pose_recovered=[0, 0, 0.3],
            truth_error_m=[0.001] * 6).validate()


@pytest.mark.parametrize("field,value", [
    ("calibration_id", ""), ("calibration_id", "   "), ("calibration_id", 3),
    ("schema_version", 2), ("schema_version", 0),
    ("instance_key", None), ("backend", 1), ("robot", None),
    ("jig_pose", [0.0, 0.0]), ("jig_pose", None), ("jig_pose", [0.0, "a", 0.0]),
    ("jig_pose", [0.0, float("nan"), 0.0]), ("jig_pose", [[0.0, 0.0, 0.0]]),
    ("winding_at_jig_m", [0.1] * 5), ("winding_at_jig_m", [0.1] * 5 + [float("inf")]),
    ("wire_path_at_jig_m", [0.5] * 7), ("residual_m", None), ("residual_m", [0.0] * 3),
    ("check_pose", [0.0] * 6), ("check_pose_recovered", [0.0, 0.0, float("nan")]),
    ("truth_error_m", [0.0] * 3), ("truth_error_m", {"a": 1}),
    ("winding_at_jig_m", None), ("wire_path_at_jig_m", None),
    ("wire_path_at_jig_m", [0.5] * 5 + [0.0]), ("wire_path_at_jig_m", [-0.5] + [0.5] * 5),
])
def test_validate_names_the_bad_field(field, value):
    cal = dataclasses.replace(_record(), **{field: value})
    with pytest.raises(ValueError, match=rf"^{field}="):
        cal.validate()


def test_validate_messages_say_what_is_expected():
    with pytest.raises(ValueError, match="must be a non-empty string"):
        _record(calibration_id="").validate()
    with pytest.raises(ValueError, match=r"schema_version=2 is not 1 \(made by another version"):
        _record(schema_version=2).validate()
    with pytest.raises(ValueError, match=r"^backend=1 must be a string$"):
        _record(backend=1).validate()
    with pytest.raises(ValueError, match=r"^jig_pose=\[0\.0\] must be 3 finite numbers$"):
        _record(jig_pose=[0.0]).validate()
    with pytest.raises(ValueError, match=r"^residual_m=None must be 6 finite numbers$"):
        _record(residual_m=None).validate()
    with pytest.raises(ValueError, match=r"must be > 0 m \(wire path lengths\)"):
        _record(wire_path_at_jig_m=[0.0] * 6).validate()


# ---------------------------------------------------------------------------- check_robot


def _kin(lengths, q_min=(-0.5, -0.5, 0.0), q_max=(0.5, 0.5, 0.5), at=(0.0, 0.0, 0.25)):
    """A stand-in robot whose g(q) is ``lengths`` at the pose ``at`` and grows by 1 m per
    unit of pose coordinate away from it (so that the pose passed in matters)."""
    def g(q):
        return np.array(lengths, float) + float(np.sum(np.asarray(q, float) - np.array(at)))
    return SimpleNamespace(q_min=np.array(q_min), q_max=np.array(q_max), lengths=g)


def test_check_robot_accepts_a_matching_robot_within_the_tolerance():
    _record().check_robot(_kin(PATH))
    # 1e-4 m exactly is still a match (paths 0 against lengths 1e-4: the difference is exact)
    _record(wire_path_at_jig_m=[0.0] * 6).check_robot(_kin([1e-4] * 6))
    # on the joint limits is inside the range
    _record(jig_pose=[-0.5, 0.5, 0.0]).check_robot(_kin(PATH, at=(-0.5, 0.5, 0.0)))
    _record(jig_pose=[0.5, -0.5, 0.5]).check_robot(_kin(PATH, at=(0.5, -0.5, 0.5)))


def test_check_robot_evaluates_g_at_the_jig_pose():
    # the same record on a robot whose g matches at another pose only: refused
    with pytest.raises(CalibrationError, match=r"by up to 10\.00 mm"):
        _record().check_robot(_kin(PATH, at=(0.0, 0.0, 0.24)))


def test_check_robot_refuses_another_geometry_and_says_how_much():
    lengths = list(PATH)
    lengths[3] += 0.0005
    with pytest.raises(CalibrationError) as e:
        _record().check_robot(_kin(lengths), where="from latest-sim.json")
    msg = str(e.value)
    assert msg.startswith("calibration cal-1 (from latest-sim.json) does not match this robot's "
                          "wire geometry")
    assert "by up to 0.50 mm" in msg
    assert msg.endswith("run `ramiel-lab run trial=calibration` to make a new one")
    lengths[3] = PATH[3] - 0.0005  # shorter counts the same
    with pytest.raises(CalibrationError, match=r"0\.50 mm"):
        _record().check_robot(_kin(lengths))
    with pytest.raises(CalibrationError, match="does not match"):
        _record(wire_path_at_jig_m=[0.0] * 6).check_robot(_kin([1.0001e-4] * 6))


@pytest.mark.parametrize("pose", [[-0.5001, 0.0, 0.25], [0.0, 0.5001, 0.25], [0.0, 0.0, -0.01],
                                  [0.0, 0.0, 0.6]])
def test_check_robot_refuses_a_jig_pose_outside_the_joint_range(pose):
    with pytest.raises(CalibrationError) as e:
        _record(jig_pose=pose).check_robot(_kin(PATH))
    msg = str(e.value)
    assert msg.startswith(f"calibration cal-1: jig_pose={pose} is outside the joint range "
                          "[-0.5, -0.5, 0.0]..[0.5, 0.5, 0.5]; run `ramiel-lab run")


# ---------------------------------------------------------------------------- files


def _files(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def test_save_creates_the_results_folder_and_keeps_letters(tmp_path):
    cal = _record(calibration_id="Cal-B.2", instance_key="Lab_Robot-A")
    path = calib.save(cal, tmp_path / "new" / "results")
    d = tmp_path / "new" / "results" / "calibrations"
    assert path == d / "Cal-B.2.json"
    assert _files(d) == ["Cal-B.2.json", "latest-Lab_Robot-A.json"]
    assert calib.find_latest(tmp_path / "new" / "results", "Lab_Robot-A") == cal
    # readable by hand: one field per line
    lines = path.read_text().splitlines()
    assert lines[0] == "{" and lines[1].strip() == '"calibration_id": "Cal-B.2",'
    assert (d / "latest-Lab_Robot-A.json").read_text().splitlines()[1].strip() == (
        '"calibration_id": "Cal-B.2",')


def test_save_when_the_calibrations_folder_is_a_file(tmp_path):
    (tmp_path / "calibrations").write_text("")
    with pytest.raises(CalibrationError, match=r"^cannot store the calibration in .*calibrations"
                                               r": '.*calibrations' is a file, not a folder$"):
        calib.save(_record(), tmp_path)


def test_save_writes_the_record_and_the_pointer(tmp_path):
    cal = _record(calibration_id="cal/2 x", check_pose=[0.0, 0.0, 0.3])
    path = calib.save(cal, tmp_path)
    d = tmp_path / "calibrations"
    assert path == d / "cal_2_x.json"
    assert calib.calibrations_dir(tmp_path) == d
    assert _files(d) == ["cal_2_x.json", "latest-sim_seed_3.json"]  # no temp file left
    assert json.loads(path.read_text()) == dataclasses.asdict(cal)
    assert json.loads((d / "latest-sim_seed_3.json").read_text()) == {
        "calibration_id": "cal/2 x", "path": "cal_2_x.json", "instance_key": "sim/seed 3"}
    assert Calibration.from_file(path) == cal  # round trip


def test_find_latest_follows_the_pointer_per_instance(tmp_path):
    assert calib.find_latest(tmp_path, "sim/seed 3") is None
    a = _record(calibration_id="a")
    b = _record(calibration_id="b")
    other = _record(calibration_id="c", instance_key="hw-1")
    calib.save(a, tmp_path)
    assert calib.find_latest(tmp_path, "sim/seed 3") == a
    calib.save(b, tmp_path)
    calib.save(other, tmp_path)
    assert calib.find_latest(tmp_path, "sim/seed 3") == b
    assert calib.find_latest(tmp_path, "hw-1") == other
    assert calib.find_latest(tmp_path, "hw-2") is None
    assert Calibration.from_file(tmp_path / "calibrations" / "a.json") == a  # kept


@pytest.mark.parametrize("text", ["{", "[]", '{"calibration_id": "a"}', '"a.json"'])
def test_find_latest_malformed_pointer(tmp_path, text):
    d = tmp_path / "calibrations"
    d.mkdir()
    (d / "latest-k.json").write_text(text)
    with pytest.raises(CalibrationError, match=r"^malformed calibration pointer .*latest-k\.json"):
        calib.find_latest(tmp_path, "k")


def test_save_into_an_unwritable_place_is_one_calibration_error(tmp_path):
    blocker = tmp_path / "results"
    blocker.write_text("a file where the results folder should be")
    with pytest.raises(CalibrationError, match=r"^cannot store the calibration in .*is a file"):
        calib.save(_record(), blocker)
    with pytest.raises(CalibrationError, match=r"^cannot store calibrations in .*is a file.*"
                                               r"choose another results_dir$"):
        calib.check_writable(blocker)
    calib.check_writable(tmp_path / "new")  # fine; creates nothing
    assert not (tmp_path / "new").exists()


def test_from_file_of_a_folder_reads_its_calibration_json(tmp_path):
    cal = _record()
    (tmp_path / "calibration.json").write_text(cal.to_json())
    assert Calibration.from_file(tmp_path) == cal
    assert Calibration.from_file(str(tmp_path / "calibration.json")) == cal


@pytest.mark.parametrize("content,why", [
    (None, "calibration file not found: "),
    ("{not json", "malformed calibration file "),
    ("[1, 2]", "not a JSON object"),
    ('{"calibration_id": "a", "bogus": 1}', "malformed calibration file "),
    ("BAD_RECORD", "residual_m="),
])
def test_from_file_errors_name_the_file(tmp_path, content, why):
    p = tmp_path / "rec.json"
    if content == "BAD_RECORD":
        content = json.dumps(dataclasses.asdict(_record()) | {"residual_m": [0.0]})
    if content is not None:
        p.write_text(content)
    with pytest.raises(CalibrationError) as e:
        Calibration.from_file(p)
    assert why in str(e.value)
    assert str(p) in str(e.value)
    # one error, not a chain (``from None``): the user sees one line
    assert e.value.__cause__ is None
    assert e.value.__context__ is None or e.value.__suppress_context__


# ---------------------------------------------------------------------------- instance_lock


def test_instance_lock_serialises_one_instance(tmp_path):
    order: list[str] = []
    waited = []
    inside = threading.Event()

    def second():
        with calib.instance_lock(tmp_path, "sim/seed 3", on_wait=lambda: waited.append(1)):
            order.append("second in")

    with calib.instance_lock(tmp_path, "sim/seed 3", on_wait=lambda: order.append("bad")):
        assert (tmp_path / "calibrations" / ".latest-sim_seed_3.lock").is_file()
        th = threading.Thread(target=second)
        th.start()
        deadline = time.monotonic() + 5
        while not waited and time.monotonic() < deadline:
            time.sleep(0.005)
        assert waited == [1]  # the other one saw it held, and waits
        time.sleep(0.05)
        assert order == []
        order.append("first out")
        inside.set()
    th.join(5)
    assert not th.is_alive()
    assert order == ["first out", "second in"]
    assert waited == [1]


def test_instance_lock_other_instances_and_release_on_error(tmp_path):
    called = []
    with calib.instance_lock(tmp_path, "a"), \
            calib.instance_lock(tmp_path, "b", on_wait=lambda: called.append("b")):
        pass  # another instance's lock is another file: no wait
    assert called == []
    with pytest.raises(RuntimeError), calib.instance_lock(tmp_path, "a"):
        raise RuntimeError("calibration failed")
    # released: taken again without waiting, without on_wait
    with calib.instance_lock(tmp_path, "a", on_wait=lambda: called.append("a")):
        pass
    assert called == []


def test_instance_lock_without_on_wait_still_waits(tmp_path):
    done = threading.Event()

    def second():
        with calib.instance_lock(tmp_path, "k"):
            done.set()

    with calib.instance_lock(tmp_path, "k"):
        th = threading.Thread(target=second)
        th.start()
        time.sleep(0.1)
        assert not done.is_set()
    th.join(5)
    assert done.is_set()


def test_instance_lock_in_an_unwritable_place(tmp_path):
    blocker = tmp_path / "results"
    blocker.write_text("")
    with pytest.raises(CalibrationError, match=r"^cannot store calibrations in .*is a file"), \
            calib.instance_lock(blocker, "k"):
        pass
