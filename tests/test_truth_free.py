"""A truth-free run that can fail (issue 14 item 8; the sensing rule, README 'Trials').

:class:`GuardedTruthMujoco` is the MuJoCo backend as the loop would see a real robot: its
readings carry no truth (``SensorReading.truth`` is None, the hardware contract), and
every part of its truth API — ``truth()``, the MuJoCo ``data``/``model``, the plant, the
sensor model, ``truth_initial_winding_m``, ``plant_events`` … — raises
:class:`TruthAccessed` when anything outside the backend's own module touches it (the
loop, the trials, the estimators, the detectors). The truth is still recorded, for judging
only, by the backend itself after every step (``truth_log``): the test reads it after the
run, never the loop.

Each case runs twice with the same seed under ``plant=lab``: once on the ordinary backend
(truth in every reading: logged, judging the final status) and once guarded. The robot
must do exactly the same: every measured summary column, every estimate and command in
the time series bit-identical. The cases make the truth matter: a fall (the robot goes
limp on its own estimate), an ``until_failure`` stop, and a snapped wire (the plant breaks
it; only the encoders can tell). A truth-driven detector in any of them — a fall detector
that limps on the simulator's contact, events timed by the foot contact, a snap detector
reading the plant — either raises here or makes the two runs differ.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from ramiel_lab_plugins.mujoco import MujocoBackend

from ramiel_lab import runner
from ramiel_lab.results.contract import SUMMARY_TRUTH_COLUMNS
from ramiel_lab.robot import robot_params
from ramiel_lab.runner import compose_config, run_trial

#: the default run keeps one truth-free trial (a snapped wire, one hop: the shortest) as
#: its guard of the sensing rule; the fall and the until_failure stop run in CI
#: (``make test``)
SLOW_CASES = {"fall", "until_failure"}

_BACKEND_DIR = str(Path(sys.modules[MujocoBackend.__module__].__file__).resolve().parent)

#: the backend's truth API: what only a simulator has
TRUTH_API = frozenset({
    "truth", "truth_initial_winding_m", "plant_events", "data", "model", "plant",
    "sensors", "plant_robot", "encoder_offset_m", "initial_slack_m", "_snapped", "idx",
    "_contacts", "_seated_qpos", "_body_vel_world",
})


class TruthAccessed(RuntimeError):
    """Something outside the backend read the simulator's truth."""


class GuardedTruthMujoco(MujocoBackend):
    """The MuJoCo backend whose truth only it can see (module docstring)."""

    def __getattribute__(self, name: str) -> Any:
        if name in TRUTH_API:
            caller = sys._getframe(1).f_code.co_filename
            if not caller.startswith(_BACKEND_DIR):
                raise TruthAccessed(f"truth API {name!r} read from {caller}")
        return super().__getattribute__(name)

    def _read(self):
        r = super()._read()
        if r.truth is None:
            return r
        self.__dict__.setdefault("truth_log", []).append(r.truth)  # for judging only
        import dataclasses

        return dataclasses.replace(r, truth=None)


def test_the_guard_raises_on_truth_access_from_outside():
    """The guard itself: outside the backend every truth name raises; inside it works."""
    cfg = compose_config(["trial=stand"])
    be = GuardedTruthMujoco(cfg.backend, robot_params(cfg.robot), control_rate_hz=1000.0,
                            rng=np.random.default_rng(0), plant=cfg.plant)
    be.connect()
    try:
        r = be.read()
        assert r.truth is None  # the reading: what hardware gives
        assert len(be.__dict__["truth_log"]) == 1  # recorded by the backend itself
        for name in ("truth", "data", "model", "plant_events", "truth_initial_winding_m"):
            with pytest.raises(TruthAccessed, match=name):
                getattr(be, name)
        with pytest.raises(TruthAccessed):
            be.truth()
        be.step()  # the backend's own use of its truth is fine
    finally:
        be.shutdown()


def _run(root: Path, *overrides: str) -> Path:
    cfg = compose_config([f"results_dir={root}", "plant=lab", *overrides])
    return run_trial(cfg, echo=lambda *a: None).run_dir


def _summary(d: Path) -> dict:
    return pq.read_table(d / "summary.parquet").to_pylist()[0]


#: not measurements: who/when/how long on the wall clock
_IDENTITY = {"trial_id", "series_id", "calibration_id", "wall_time_s"}


def _measured(s: dict) -> dict:
    return {k: v for k, v in s.items()
            if k not in _IDENTITY and k not in SUMMARY_TRUTH_COLUMNS
            and not k.startswith("loop_") and "_true" not in k}


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


CASES = {
    # a fall: the landing drives the gimbal to its range (limp, on the estimate); on the
    # refitted plant 1 m jumps land (seeds 0-11 all sat), so a 2 m one
    "fall": ("trial=high_jump", "trial.commanded_height=2.0", "seed=3"),
    # until_failure: the early-warning detector stops the hopping (horizontal speed);
    # the landing then tips the body past the tilt limit (limp, on the estimate)
    "until_failure": ("trial=continuous_hop", "trial.hops=8", "trial.until_failure=true",
                      "seed=1"),
    # a wire the plant breaks at the first push: found from the encoders alone
    "snapped_wire": ("trial=continuous_hop", "trial.hops=1",
                     "robot.wire.breaking_tension_n=231", "seed=0"),
}


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.slow) if c in SLOW_CASES
                                  else c for c in CASES])
def test_a_truth_free_run_does_exactly_what_the_run_with_truth_does(tmp_path, monkeypatch,
                                                                     case):
    ov = CASES[case]
    root = tmp_path / "runs"
    _run(root, "trial=calibration")  # one calibration for both (it checks itself on truth)
    with_truth = _run(root, *ov)
    made: list[GuardedTruthMujoco] = []

    class Recorded(GuardedTruthMujoco):
        def __init__(self, *a: Any, **k: Any) -> None:
            super().__init__(*a, **k)
            made.append(self)

    monkeypatch.setattr(runner, "load_backend", lambda name: Recorded)
    without = _run(root, *ov)
    a, b = _summary(with_truth), _summary(without)

    # what the case is about happened (judged on the truth run and the backend's own log)
    if case == "fall":
        assert a["status"] == "fell" and b["end_state"] == "limp", a["status_reason"]
    elif case == "until_failure":
        assert a["end_reason"] in ("horizontal_speed", "joint_range", "tilt"), a
        assert b["hop_count"] < 8
    else:
        assert b["status"] == "fault" and "snapped (length signature" in b["status_reason"]
        log = made[-1].__dict__["truth_log"]
        assert log[-1].snapped, "the plant broke no wire (truth)"

    ma, mb = _measured(a), _measured(b)
    assert set(ma) == set(mb), set(ma) ^ set(mb)
    assert len(ma) >= 12, sorted(ma)
    diff = {k: (ma[k], mb[k]) for k in ma if not _same(ma[k], mb[k])}
    if "truth:" in str(a["status_reason"]):  # the truth judged the status: not measured
        for k in ("status", "status_reason", "end_reason"):
            diff.pop(k, None)
    assert not diff, diff
    # no truth reached the record
    tb = pd.read_parquet(without / "timeseries.parquet")
    assert not [c for c in tb.columns if "_true" in c or c.endswith("_contact")]
    eb = pd.read_parquet(without / "events.parquet")
    assert not [c for c in eb.columns if "_true" in c]
    # the loop never saw the truth: every estimate and command bit-identical
    ta = pd.read_parquet(with_truth / "timeseries.parquet")
    own = [c for c in tb.columns if c.startswith(("q_est", "qd_est", "tension_cmd",
                                                   "tension_meas", "cog_", "current_",
                                                   "foot_height_est"))]
    assert len(own) >= 30
    assert len(ta) == len(tb)
    pd.testing.assert_frame_equal(ta[own], tb[own])
    ea = pd.read_parquet(with_truth / "events.parquet")
    pd.testing.assert_frame_equal(ea[list(eb.columns)], eb)
