"""The robot's own event detector (ramiel_lab.estimation.phase) and the truth beside its
events (ramiel_lab.events.with_truth_events), on hand-made series (no simulator).

Times are multiples of 1/1024 s and heights binary fractions: the crossings compare exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from ramiel_lab.estimation.phase import FOOT_HEIGHT_COLUMN, foot_height_m, refine_events
from ramiel_lab.events import EVENT_TRUTH_COLUMNS, detect_hops, with_truth_events
from ramiel_lab.kinematics import CogModel

DT = 1.0 / 1024


def _series(foot: np.ndarray, flight: tuple[int, int]) -> pd.DataFrame:
    n = len(foot)
    phase = np.array(["stance"] * n, dtype=object)
    phase[flight[0]:flight[1]] = "flight"
    return pd.DataFrame({"t": np.arange(n) * DT, "phase": phase,
                         FOOT_HEIGHT_COLUMN: foot, "cog_z": 1.0 + foot})


def _hop(n: int = 200, lo: int = 60, td: int = 140, rise: float = 1 / 64) -> np.ndarray:
    """The foot on the ground (1/32 m) until ``lo``, in the air (a triangle of ``rise``
    per sample up, then down) and back on the ground at ``td``."""
    f = np.full(n, 1 / 32)
    for i in range(lo, td):
        f[i] = 1 / 32 + rise * (min(i - lo, td - i) + 1)
    return f


def test_refine_moves_the_declared_instants_to_where_the_foot_leaves_and_lands():
    foot = _hop()
    # the controller declares flight 6 samples early and touchdown 9 samples late
    ts = _series(foot, (54, 149))
    det = detect_hops(ts, "detector", min_flight_s=0.0, min_stance_s=0.0)
    assert det["liftoff_t"].tolist() == [54 * DT] and det["touchdown_t"].tolist() == [149 * DT]
    ref = refine_events(ts, det, rise_m=1 / 128)
    # lift-off: the first sample more than 1/128 m above the ground, staying up
    assert ref["liftoff_t"].tolist() == [60 * DT]
    # touchdown: the first sample after the apex back within 1/128 m of the ground
    assert ref["touchdown_t"].tolist() == [140 * DT]


def test_refine_keeps_an_instant_whose_signal_is_missing_or_never_crosses():
    foot = _hop()
    ts = _series(foot, (54, 149))
    det = detect_hops(ts, "detector", min_flight_s=0.0, min_stance_s=0.0)
    nan = ts.copy()
    nan[FOOT_HEIGHT_COLUMN] = math.nan
    pd.testing.assert_frame_equal(refine_events(nan, det), det)
    assert refine_events(ts.drop(columns=[FOOT_HEIGHT_COLUMN]), det) is det
    flat = ts.copy()
    flat[FOOT_HEIGHT_COLUMN] = 1 / 32  # the foot never leaves (a flicker of the phase)
    pd.testing.assert_frame_equal(refine_events(flat, det), det)


def test_refine_ignores_a_blip_that_falls_back_before_the_declared_flight():
    foot = _hop()
    foot[40] = 1.0  # one wild sample well before: not the lift-off (it drops back)
    ts = _series(foot, (54, 149))
    det = detect_hops(ts, "detector", min_flight_s=0.0, min_stance_s=0.0)
    assert refine_events(ts, det, rise_m=1 / 128)["liftoff_t"].tolist() == [60 * DT]


def test_foot_height_is_the_cog_height_plus_the_foot_offset(robot):
    cog = CogModel(robot)
    foot_z = float(robot.cfg.leg.foot_z_m)
    q = (0.0, 0.0, 0.5)
    level = (1.0, 0.0, 0.0, 0.0)
    cz = cog.body_frame_xyz(q)[2]
    # level and upright: the foot hangs (slide − foot_z) below the gimbal centre
    assert foot_height_m(cog, foot_z, 1.0, q, level) == pytest.approx(
        1.0 - cz - (0.5 - foot_z), abs=1e-12)
    # the body turned upside down (180° about x): the foot is above
    flip = (0.0, 1.0, 0.0, 0.0)
    assert foot_height_m(cog, foot_z, 1.0, q, flip) == pytest.approx(
        1.0 + cz + (0.5 - foot_z), abs=1e-12)
    # the leg pitched by p: its vertical reach shrinks by cos p
    p = 0.5
    got = foot_height_m(cog, foot_z, 1.0, (0.0, p, 0.5), level)
    c = cog.body_frame_xyz((0.0, p, 0.5))[2]
    assert got == pytest.approx(1.0 - c - (0.5 - foot_z) * math.cos(p), abs=1e-12)


def test_truth_events_sit_beside_the_matched_hop_and_nan_where_none():
    ev = pd.DataFrame({"hop": [1, 2], "liftoff_t": [1.0, 3.0], "touchdown_t": [1.5, 3.5],
                       "takeoff_cog_height_m": [0.5, 0.5], "apex_cog_height_m": [1.0, 0.75],
                       "cog_jump_height_m": [0.5, 0.25]})
    truth = pd.DataFrame({"hop": [1], "liftoff_t": [1.0078125], "touchdown_t": [1.4921875],
                          "takeoff_cog_height_m": [0.515625], "apex_cog_height_m": [1.0],
                          "cog_jump_height_m": [0.484375]})
    out = with_truth_events(ev, truth)
    assert tuple(out.columns[len(ev.columns):]) == EVENT_TRUTH_COLUMNS
    assert out["liftoff_t_true"].iloc[0] == 1.0078125
    assert out["touchdown_t_true"].iloc[0] == 1.4921875
    assert out["cog_jump_height_true_m"].iloc[0] == 0.484375
    assert out.iloc[1][list(EVENT_TRUTH_COLUMNS)].isna().all()  # no truth hop near 3.0 s
    pd.testing.assert_frame_equal(out[ev.columns], ev)
