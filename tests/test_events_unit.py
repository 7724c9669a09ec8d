"""Hop events on small hand-made series with hand-computed answers (no simulator).

Times are multiples of 0.25 s or 1/64 s and heights binary fractions, so that the
boundaries (``<`` against ``<=``) are compared exactly.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
import pytest

from ramiel_lab.events import (
    EVENT_COLUMNS,
    _debounce,
    compare_events,
    detect_hops,
    drift_m,
    ground_signal,
    hop_summary,
)

T, F = True, False


def _g(*runs: tuple[bool, int]) -> np.ndarray:
    return np.concatenate([np.full(n, v, dtype=bool) for v, n in runs])


def _t(n: int, dt: float = 0.25) -> np.ndarray:
    return np.arange(n) * dt


# ---------------------------------------------------------------------------- _debounce


def test_debounce_fills_a_short_interior_flight_and_keeps_a_long_one():
    g = _g((T, 3), (F, 2), (T, 3), (F, 4), (T, 3))
    t = _t(len(g))
    out = _debounce(g, t, 0.5, 0.0)
    # the 2-sample flight spans 0.25 s < 0.5 s: filled; the 4-sample one spans 0.75 s
    np.testing.assert_array_equal(out, _g((T, 8), (F, 4), (T, 3)))
    assert out.dtype == bool


def test_debounce_keeps_a_run_exactly_as_long_as_the_minimum():
    g = _g((T, 2), (F, 3), (T, 2))  # the flight spans t[4] - t[2] = 0.5 s
    t = _t(len(g))
    np.testing.assert_array_equal(_debounce(g, t, 0.5, 0.0), g)
    np.testing.assert_array_equal(_debounce(g, t, 0.5 + 1e-9, 0.0), np.ones(len(g), bool))


def test_debounce_fills_a_short_interior_stance():
    g = _g((F, 4), (T, 2), (F, 4))
    t = _t(len(g))
    np.testing.assert_array_equal(_debounce(g, t, 0.0, 0.5), np.zeros(len(g), bool))
    np.testing.assert_array_equal(_debounce(g, t, 0.0, 0.25), g)  # spans exactly 0.25 s


def test_debounce_keeps_short_runs_touching_either_end():
    for g in (_g((F, 1), (T, 6)), _g((T, 6), (F, 1)), _g((T, 1), (F, 6)), _g((F, 6), (T, 1)),
              _g((F, 2), (T, 6)), _g((T, 2), (F, 6)), _g((T, 6), (F, 2))):
        np.testing.assert_array_equal(_debounce(g, _t(len(g)), 0.5, 0.5), g)


def test_debounce_a_run_starting_at_the_second_sample_is_bounded():
    g = _g((T, 1), (F, 1), (T, 6))
    np.testing.assert_array_equal(_debounce(g, _t(len(g)), 0.5, 0.0), np.ones(len(g), bool))
    g = _g((F, 1), (T, 1), (F, 6))
    np.testing.assert_array_equal(_debounce(g, _t(len(g)), 0.0, 0.5), np.zeros(len(g), bool))


def test_debounce_fills_flights_before_stances():
    # a 1-sample flight then a 1-sample stance before a long flight: filling the short
    # flight first joins the short stance to the ground before it, so the long flight
    # keeps its start; filling the stance first would start the flight 2 samples early
    g = _g((T, 4), (F, 1), (T, 1), (F, 5), (T, 4))
    out = _debounce(g, _t(len(g)), 0.5, 0.5)
    np.testing.assert_array_equal(out, _g((T, 6), (F, 5), (T, 4)))


def test_debounce_fills_every_short_run_not_only_the_first():
    g = _g((T, 3), (F, 1), (T, 3), (F, 1), (T, 3), (F, 1), (T, 3))
    np.testing.assert_array_equal(_debounce(g, _t(len(g)), 0.5, 0.0), np.ones(len(g), bool))
    g = _g((F, 3), (T, 1), (F, 3), (T, 1), (F, 3))
    np.testing.assert_array_equal(_debounce(g, _t(len(g)), 0.0, 0.5), np.zeros(len(g), bool))


def test_debounce_does_not_modify_its_input():
    g = _g((T, 3), (F, 1), (T, 3))
    before = g.copy()
    _debounce(g, _t(len(g)), 0.5, 0.5)
    np.testing.assert_array_equal(g, before)


# ---------------------------------------------------------------------------- ground_signal


def test_ground_signal_from_contact_truth():
    ts = pd.DataFrame({"foot_contact": [1, 0, 0, 1], "phase": ["flight"] * 4})
    g = ground_signal(ts, "contact")
    assert g.dtype == bool
    np.testing.assert_array_equal(g, [T, F, F, T])


def test_ground_signal_from_detector_phase():
    ts = pd.DataFrame({"phase": ["stance", "flight", "flight", "landing", "sitting"],
                       "foot_contact": True})
    g = ground_signal(ts, "detector")
    assert g.dtype == bool
    np.testing.assert_array_equal(g, [T, F, F, T, T])
    # categorical phases are compared as text too
    ts["phase"] = ts["phase"].astype("category")
    np.testing.assert_array_equal(ground_signal(ts, "detector"), [T, F, F, T, T])


def test_ground_signal_errors_name_the_problem():
    with pytest.raises(ValueError, match=r"^no foot_contact column \(only simulated trials log "
                                         r"contact truth\)$"):
        ground_signal(pd.DataFrame({"phase": ["stance"]}), "contact")
    with pytest.raises(ValueError, match=r"^no phase column$"):
        ground_signal(pd.DataFrame({"foot_contact": [True]}), "detector")
    with pytest.raises(ValueError, match=r"unknown event source 'truth'; valid: contact, detector"):
        ground_signal(pd.DataFrame({"foot_contact": [True], "phase": ["x"]}), "truth")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- detect_hops

DT = 1 / 64  # exact in binary


def _series(contact: np.ndarray, z: list[float] | np.ndarray | None = None,
            phase: list[str] | None = None) -> pd.DataFrame:
    d: dict[str, object] = {"t": np.arange(len(contact)) * DT, "foot_contact": contact}
    if z is not None:
        d["cog_z"] = np.asarray(z, float)
    if phase is not None:
        d["phase"] = phase
    return pd.DataFrame(d)


def _one_hop() -> pd.DataFrame:
    # ground 0..9, air 10..19, ground 20..29 (flight 10 samples = 0.14 s, stances 0.14 s)
    c = _g((T, 10), (F, 10), (T, 10))
    z = np.full(30, 0.5)
    z[8] = 0.4375  # a lower sample before the last ground one
    z[9] = 0.5  # take-off height: the last sample on the ground
    z[10:20] = [0.5625, 0.625, 0.6875, 0.75, 0.8125, 0.75, 0.6875, 0.625, 0.5625, 0.53125]
    z[20] = 0.875  # the touchdown sample is not airborne: not the apex
    return _series(c, z)


def test_detect_hops_one_hop_hand_computed():
    ev = detect_hops(_one_hop())
    assert list(ev.columns) == EVENT_COLUMNS
    assert len(ev) == 1
    row = ev.iloc[0]
    assert row["hop"] == 1
    assert row["liftoff_t"] == 10 * DT  # first airborne sample
    assert row["touchdown_t"] == 20 * DT  # first sample back on the ground
    assert row["takeoff_cog_height_m"] == 0.5  # last sample on the ground
    assert row["apex_cog_height_m"] == 0.8125  # highest airborne sample
    assert row["cog_jump_height_m"] == 0.3125
    assert str(ev["hop"].dtype) == "int64"
    assert all(str(ev[c].dtype) == "float64" for c in EVENT_COLUMNS[1:])


def test_detect_hops_log_ending_in_the_air():
    ts = _one_hop().iloc[:16]  # ends at the airborne sample 15
    ev = detect_hops(ts)
    assert len(ev) == 1
    assert math.isnan(ev["touchdown_t"].iloc[0])
    assert ev["apex_cog_height_m"].iloc[0] == 0.8125
    assert ev["liftoff_t"].iloc[0] == 10 * DT


def test_detect_hops_apex_only_before_the_next_touchdown():
    # two hops; the second is higher: the first hop's apex must not see it
    c = _g((T, 10), (F, 10), (T, 10), (F, 10), (T, 10))
    z = np.full(50, 0.5)
    z[10:20] = 0.75
    z[30:40] = 1.0
    ev = detect_hops(_series(c, z))
    assert ev["hop"].tolist() == [1, 2]
    assert ev["apex_cog_height_m"].tolist() == [0.75, 1.0]
    assert ev["liftoff_t"].tolist() == [10 * DT, 30 * DT]
    assert ev["touchdown_t"].tolist() == [20 * DT, 40 * DT]


def test_detect_hops_default_source_is_contact_and_detector_uses_phase():
    c = _g((T, 10), (F, 10), (T, 10))
    phase = ["stance"] * 12 + ["flight"] * 10 + ["stance"] * 8  # 2 samples late
    z = np.full(30, 0.5)
    z[12:20] = 0.75  # airborne for both signals
    ts = _series(c, z, phase)
    assert detect_hops(ts)["liftoff_t"].tolist() == [10 * DT]
    assert detect_hops(ts)["touchdown_t"].tolist() == [20 * DT]
    ev = detect_hops(ts, "detector")
    assert ev["liftoff_t"].tolist() == [12 * DT]
    assert ev["touchdown_t"].tolist() == [22 * DT]


def test_detect_hops_debounces_with_the_defaults():
    # a 2-sample (1/64 s < 0.03 s) flight is chatter; a 2-sample (< 0.02 s) stance
    # inside a flight is a blip: one hop
    c = _g((T, 10), (F, 2), (T, 10), (F, 5), (T, 2), (F, 5), (T, 10))
    z = np.where(c, 0.5, 0.75)
    ev = detect_hops(_series(c, z))
    assert ev["liftoff_t"].tolist() == [22 * DT]
    assert ev["touchdown_t"].tolist() == [34 * DT]
    # the minimum durations are the caller's: with 0 every run counts
    ev = detect_hops(_series(c, z), min_flight_s=0.0, min_stance_s=0.0)
    assert ev["liftoff_t"].tolist() == [10 * DT, 22 * DT, 29 * DT]


def test_detect_hops_long_runs_are_kept_with_the_defaults():
    # 0.25 s flight and 0.25 s stance between two hops: both well above the defaults
    c = _g((T, 16), (F, 16), (T, 16), (F, 16), (T, 16))
    ev = detect_hops(_series(c, np.where(c, 0.5, 0.625)))
    assert len(ev) == 2
    assert ev["cog_jump_height_m"].tolist() == [0.125, 0.125]


def test_detect_hops_drops_flights_below_min_jump_and_numbers_the_rest():
    c = _g((T, 10), (F, 10), (T, 10), (F, 10), (T, 10), (F, 10), (T, 10))
    z = np.full(70, 0.5)
    z[10:20] = 0.75  # 0.25 m jump
    z[30:40] = 0.5 + 1 / 256  # 3.9 mm: the foot lifted by the pretension, no hop
    z[50:60] = 0.625  # 0.125 m
    ev = detect_hops(_series(c, z))
    assert ev["hop"].tolist() == [1, 2]
    assert ev["liftoff_t"].tolist() == [10 * DT, 50 * DT]
    assert ev["cog_jump_height_m"].tolist() == [0.25, 0.125]
    # a jump exactly min_jump_m high is a hop
    ev = detect_hops(_series(c, z), min_jump_m=0.125)
    assert ev["cog_jump_height_m"].tolist() == [0.25, 0.125]
    ev = detect_hops(_series(c, z), min_jump_m=0.125 + 1e-9)
    assert ev["cog_jump_height_m"].tolist() == [0.25]


def test_detect_hops_unknown_cog_counts_every_flight():
    c = _g((T, 10), (F, 10), (T, 10), (F, 10), (T, 10))
    ev = detect_hops(_series(c))  # no cog_z column
    assert ev["hop"].tolist() == [1, 2]
    assert ev[EVENT_COLUMNS[3:]].isna().all().all()
    assert ev["liftoff_t"].tolist() == [10 * DT, 30 * DT]
    # NaN take-off (but a known apex) and NaN apex (but a known take-off): kept
    z = np.full(50, 0.5)
    z[9] = np.nan
    z[30:40] = np.nan
    ev = detect_hops(_series(c, z))
    assert len(ev) == 2
    assert math.isnan(ev["takeoff_cog_height_m"].iloc[0])
    assert ev["apex_cog_height_m"].iloc[0] == 0.5
    assert ev["takeoff_cog_height_m"].iloc[1] == 0.5
    assert math.isnan(ev["apex_cog_height_m"].iloc[1])


def test_detect_hops_unknown_cog_gives_no_numpy_warnings():
    c = _g((T, 10), (F, 10), (T, 10))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # e.g. "All-NaN slice encountered"
        ev = detect_hops(_series(c, np.full(30, np.nan)))
    assert len(ev) == 1 and math.isnan(ev["apex_cog_height_m"].iloc[0])


def test_detect_hops_apex_ignores_nan_samples():
    ts = _one_hop()
    ts.loc[13, "cog_z"] = np.nan
    ts.loc[14, "cog_z"] = np.nan  # the apex sample is missing: the next highest one
    assert detect_hops(ts)["apex_cog_height_m"].tolist() == [0.75]


def test_detect_hops_a_log_starting_in_the_air_has_no_liftoff_there():
    c = _g((F, 10), (T, 10), (F, 10), (T, 10))
    ev = detect_hops(_series(c, np.where(c, 0.5, 0.75)))
    assert ev["liftoff_t"].tolist() == [20 * DT]


def test_detect_hops_empty_and_no_hop_are_typed():
    for ts in (_one_hop().iloc[:0], _series(np.ones(20, bool), np.full(20, 0.5))):
        ev = detect_hops(ts)
        assert len(ev) == 0
        assert list(ev.columns) == EVENT_COLUMNS
        assert str(ev["hop"].dtype) == "int64"
        assert all(str(ev[c].dtype) == "float64" for c in EVENT_COLUMNS[1:])


# ---------------------------------------------------------------------------- hop_summary


def _events(jumps: list[float], index: list[int] | None = None) -> pd.DataFrame:
    n = len(jumps)
    take = [0.5 + k / 64 for k in range(n)]
    return pd.DataFrame({"hop": list(range(1, n + 1)), "liftoff_t": [float(k) for k in range(n)],
                         "touchdown_t": [k + 0.5 for k in range(n)],
                         "takeoff_cog_height_m": take,
                         "apex_cog_height_m": [a + j for a, j in zip(take, jumps, strict=True)],
                         "cog_jump_height_m": jumps}, index=index)


def test_hop_summary_reports_the_highest_jump():
    s = hop_summary(_events([0.25, 0.5, 0.375], index=[7, 3, 5]))
    assert s == {"hop_count": 3, "takeoff_cog_height_m": 0.5 + 1 / 64,
                 "apex_cog_height_m": 1.0 + 1 / 64, "cog_jump_height_m": 0.5}
    assert all(type(s[k]) is float for k in ("takeoff_cog_height_m", "apex_cog_height_m",
                                             "cog_jump_height_m"))


def test_hop_summary_counts_hops_without_heights_but_ignores_them_for_the_best():
    s = hop_summary(_events([np.nan, 0.125, np.nan]))
    assert s["hop_count"] == 3
    assert s["cog_jump_height_m"] == 0.125
    assert s["takeoff_cog_height_m"] == 0.5 + 1 / 64
    s = hop_summary(_events([np.nan, np.nan]))
    assert s == {"hop_count": 2, "takeoff_cog_height_m": None, "apex_cog_height_m": None,
                 "cog_jump_height_m": None}


def test_hop_summary_best_hop_may_have_no_touchdown():
    ev = _events([0.25, 0.5])
    ev.loc[1, "touchdown_t"] = np.nan  # the log ended in the air after the best hop
    assert hop_summary(ev)["cog_jump_height_m"] == 0.5


def test_hop_summary_of_no_events():
    s = hop_summary(detect_hops(_one_hop().iloc[:0]))
    assert s == {"hop_count": 0, "takeoff_cog_height_m": None, "apex_cog_height_m": None,
                 "cog_jump_height_m": None}


# ---------------------------------------------------------------------------- compare_events


def _ev(liftoff: list[float], touchdown: list[float]) -> pd.DataFrame:
    return pd.DataFrame({"liftoff_t": liftoff, "touchdown_t": touchdown})


def test_compare_events_hand_computed():
    truth = _ev([1.0, 2.0, 3.0], [1.5, 2.5, 3.5])
    # detections in another order than the truth: 2.0 + 3/32, 1.0 - 1/16, a spurious one
    det = _ev([2.09375, 5.0, 0.9375], [2.53125, 5.5, 1.5625])
    r = compare_events(truth, det)
    assert r["matched"] == 2 and r["missed"] == 1 and r["spurious"] == 1
    assert all(type(r[k]) is int for k in ("matched", "missed", "spurious"))
    assert r["liftoff_lag_ms"] == pytest.approx((-0.0625 + 0.09375) / 2 * 1e3, abs=1e-9)
    assert r["touchdown_lag_ms"] == pytest.approx((0.0625 + 0.03125) / 2 * 1e3, abs=1e-9)
    assert r["liftoff_lag_max_ms"] == pytest.approx(0.09375 * 1e3, abs=1e-9)
    assert r["touchdown_lag_max_ms"] == pytest.approx(0.0625 * 1e3, abs=1e-9)
    assert set(r) == {"matched", "missed", "spurious", "liftoff_lag_ms", "touchdown_lag_ms",
                      "liftoff_lag_max_ms", "touchdown_lag_max_ms"}


def test_compare_events_lag_window():
    truth = _ev([1.0], [1.5])
    assert compare_events(truth, _ev([1.125], [1.5]), max_lag_s=0.125)["matched"] == 1
    assert compare_events(truth, _ev([1.125], [1.5]), max_lag_s=0.124)["matched"] == 0
    # default 0.1 s
    assert compare_events(truth, _ev([1.09375], [1.5]))["matched"] == 1
    r = compare_events(truth, _ev([1.15625], [1.5]))
    assert (r["matched"], r["missed"], r["spurious"]) == (0, 1, 1)
    assert math.isnan(r["liftoff_lag_ms"]) and math.isnan(r["touchdown_lag_ms"])


def test_compare_events_takes_the_nearest_detection_once():
    truth = _ev([1.0], [1.5])
    r = compare_events(truth, _ev([0.9375, 1.03125], [1.5, 1.5625]))
    assert (r["matched"], r["spurious"]) == (1, 1)
    assert r["liftoff_lag_ms"] == pytest.approx(31.25)
    assert r["touchdown_lag_ms"] == pytest.approx(62.5)
    # two truth hops near one detection: only the first gets it
    r = compare_events(_ev([1.0, 1.0625], [1.5, 1.5625]), _ev([1.03125], [1.5]))
    assert (r["matched"], r["missed"], r["spurious"]) == (1, 1, 0)
    assert r["liftoff_lag_ms"] == pytest.approx(31.25)
    assert r["touchdown_lag_ms"] == pytest.approx(0.0)


def test_compare_events_touchdown_lag_skips_unknown_touchdowns():
    truth = _ev([1.0, 2.0, 3.0], [1.5, np.nan, 3.5])
    det = _ev([1.0, 2.0, 3.0], [1.5625, 2.5, np.nan])
    r = compare_events(truth, det)
    assert r["matched"] == 3
    assert r["liftoff_lag_ms"] == 0.0
    assert r["touchdown_lag_ms"] == pytest.approx(62.5)  # only the first pair
    r = compare_events(_ev([1.0], [np.nan]), _ev([1.0], [1.5]))
    assert r["matched"] == 1 and math.isnan(r["touchdown_lag_ms"])


def test_compare_events_with_nothing_on_one_side():
    truth = _ev([1.0, 2.0], [1.5, 2.5])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "Mean of empty slice"
        r = compare_events(truth, _ev([], []))
        compare_events(truth, _ev([5.0], [np.nan]))
    assert (r["matched"], r["missed"], r["spurious"]) == (0, 2, 0)
    assert math.isnan(r["liftoff_lag_ms"]) and math.isnan(r["touchdown_lag_ms"])
    r = compare_events(_ev([], []), truth)
    assert (r["matched"], r["missed"], r["spurious"]) == (0, 0, 2)


# ---------------------------------------------------------------------------- drift_m


def test_drift_is_the_largest_distance_from_the_first_known_position():
    ts = pd.DataFrame({"cog_x": [np.nan, 1.0, 4.0, 1.5, 7.0],
                       "cog_y": [0.0, 1.0, 5.0, 1.0, np.nan]})
    # first row with both known: (1, 1); (4, 5) is 5 m away; (7, nan) is unknown
    assert drift_m(ts) == 5.0


def test_drift_unknown():
    assert math.isnan(drift_m(pd.DataFrame({"cog_x": [0.0, 1.0]})))
    assert math.isnan(drift_m(pd.DataFrame({"cog_y": [0.0, 1.0]})))
    assert math.isnan(drift_m(pd.DataFrame({"cog_x": [], "cog_y": []})))
    assert math.isnan(drift_m(pd.DataFrame({"cog_x": [np.nan, 1.0], "cog_y": [1.0, np.nan]})))
    assert drift_m(pd.DataFrame({"cog_x": [2.0], "cog_y": [3.0]})) == 0.0


# ---------------------------------------------------------------------------- measured vs true


def test_true_name_keeps_the_unit_last():
    from ramiel_lab.events import true_name

    assert true_name("apex_cog_height_m") == "apex_cog_height_true_m"
    assert true_name("drift_m") == "drift_true_m"
    assert true_name("hop") == "hop_true"


def test_heights_from_another_cog_column_on_the_same_hops():
    """The truth's hops measured with the robot's own CoG column: same lift-offs and
    touchdowns, take-off = the last sample before lift-off, apex = the highest until
    touchdown, from ``cog_z`` instead of ``cog_true_z``."""
    from ramiel_lab.events import heights_from, with_true_heights

    t = _t(12)
    g = _g((T, 3), (F, 4), (T, 5))  # lift-off at t[3], touchdown at t[7]
    true_z = np.array([0.5, 0.5, 0.5, 0.75, 1.0, 1.25, 0.75, 0.5, 0.5, 0.5, 0.5, 0.5])
    meas_z = true_z + np.array([0, 0, -0.125, 0, 0, -0.0625, 0.25, 0, 0, 0, 0, 0])
    ts = pd.DataFrame({"t": t, "foot_contact": g, "cog_z": meas_z, "cog_true_z": true_z,
                       "phase": "stance"})
    true_ev = detect_hops(ts, "contact", min_flight_s=0.5, min_stance_s=0.5, cog="cog_true")
    assert true_ev["takeoff_cog_height_m"].tolist() == [0.5]
    assert true_ev["apex_cog_height_m"].tolist() == [1.25]
    meas = heights_from(ts, true_ev, "cog")
    assert meas["liftoff_t"].tolist() == true_ev["liftoff_t"].tolist()
    assert meas["takeoff_cog_height_m"].tolist() == [0.375]  # the sample at t[2]
    assert meas["apex_cog_height_m"].tolist() == [1.1875]  # max of t[3..6]: 1.25 - 1/16
    assert meas["cog_jump_height_m"].tolist() == [1.1875 - 0.375]
    both = with_true_heights(meas, true_ev)
    assert both["apex_cog_height_true_m"].tolist() == [1.25]
    assert both["cog_jump_height_true_m"].tolist() == [0.75]
    s = hop_summary(both)
    assert s["cog_jump_height_m"] == 0.8125 and s["cog_jump_height_true_m"] == 0.75


def test_heights_from_a_hop_still_in_the_air_and_a_missing_column():
    from ramiel_lab.events import heights_from

    t = _t(6)
    ts = pd.DataFrame({"t": t, "foot_contact": _g((T, 2), (F, 4)),
                       "cog_z": [0.5, 0.5, 0.75, 1.0, 1.5, 1.25]})
    ev = detect_hops(ts, "contact", min_flight_s=0.5, min_stance_s=0.5)
    assert math.isnan(ev["touchdown_t"].iloc[0])
    assert heights_from(ts, ev, "cog")["apex_cog_height_m"].tolist() == [1.5]  # to the end
    assert heights_from(ts, ev, "cog_true")["apex_cog_height_m"].isna().all()


def test_drift_from_the_named_cog_columns():
    ts = pd.DataFrame({"cog_x": [0.0, 3.0], "cog_y": [0.0, 4.0],
                       "cog_true_x": [0.0, 0.0], "cog_true_y": [0.0, 1.0]})
    assert drift_m(ts) == 5.0
    assert drift_m(ts, cog="cog_true") == 1.0
    assert math.isnan(drift_m(ts, cog="nope"))


def test_heights_from_stops_at_each_touchdown_and_knows_no_take_off_before_the_log():
    """The apex of a hop is searched up to its own touchdown only (a later, higher hop is
    not its apex); a lift-off at the log's first sample has no take-off sample."""
    from ramiel_lab.events import heights_from

    t = _t(8)
    ts = pd.DataFrame({"t": t, "cog_z": [0.5, 0.75, 1.0, 0.5, 0.5, 2.0, 3.0, 0.5]})
    hops = pd.DataFrame({"hop": [1, 2], "liftoff_t": [t[1], t[5]], "touchdown_t": [t[3], t[7]],
                         "takeoff_cog_height_m": np.nan, "apex_cog_height_m": np.nan,
                         "cog_jump_height_m": np.nan})
    out = heights_from(ts, hops, "cog")
    assert out["apex_cog_height_m"].tolist() == [1.0, 3.0]
    assert out["takeoff_cog_height_m"].tolist() == [0.5, 0.5]
    first = hops.iloc[:1].assign(liftoff_t=t[0])
    assert math.isnan(heights_from(ts, first, "cog")["takeoff_cog_height_m"].iloc[0])


def test_heights_from_an_unknown_column_warns_nothing():
    from ramiel_lab.events import heights_from

    t = _t(6)
    ts = pd.DataFrame({"t": t, "foot_contact": _g((T, 2), (F, 2), (T, 2)), "cog_z": 0.5})
    ev = detect_hops(ts, "contact", min_flight_s=0.25, min_stance_s=0.25)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "All-NaN slice" RuntimeWarning
        out = heights_from(ts, ev, "cog_true")
    assert out["apex_cog_height_m"].isna().all()


def test_hop_summary_with_true_columns_but_no_known_height():
    from ramiel_lab.events import true_name

    ev = pd.DataFrame({"hop": [1], "liftoff_t": [1.0], "touchdown_t": [1.5],
                       "takeoff_cog_height_m": [np.nan], "apex_cog_height_m": [np.nan],
                       "cog_jump_height_m": [np.nan]})
    for c in ("takeoff_cog_height_m", "apex_cog_height_m", "cog_jump_height_m"):
        ev[true_name(c)] = np.nan
    s = hop_summary(ev)
    assert s["hop_count"] == 1 and s["cog_jump_height_m"] is None
    assert s["cog_jump_height_true_m"] is None and s["apex_cog_height_true_m"] is None
