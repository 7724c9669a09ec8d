"""The results store piece by piece, without a simulator or a subprocess: the Arrow
tables of the contract (built in memory, written and read back with plain pyarrow),
the holes in a folder's parts (hand-made parts with the metadata keys the contract
names), the folder-state functions, and recovery of hand-made killed folders.
``tests/test_results.py`` covers the same store end to end (recorder, kill -9)."""

from __future__ import annotations

import datetime as dt
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ramiel_lab.results import contract, readers, recover, tables
from ramiel_lab.results.contract import (
    EVENT_COLUMNS,
    RECOVERED_REASON,
    SUMMARY_COLUMNS,
    NotATrialFolderError,
    TrialInProgressError,
)
from ramiel_lab.results.readers import DataGap, Part, PartsView
from ramiel_lab.results.recorder import FileLock, TrialRecorder

PROV = {"trial_id": "t-1", "trial": "continuous_hop", "backend": "mujoco", "seed": 7,
        "series_id": None, "calibration_id": "cal-1", "git_commit": "abc"}


def _roundtrip(table: pa.Table, tmp_path: Path, name: str = "x.parquet") -> pa.Table:
    p = tmp_path / name
    pq.write_table(table, p)
    return pq.read_table(p)


# ---------------------------------------------------------------------------- contract


def test_part_names_match_the_part_pattern():
    assert contract.part_name(1) == "part-000001.arrow"
    assert contract.part_name(1234567) == "part-1234567.arrow"
    # older recorders' Parquet parts are parts too (read and recovered the same)
    assert contract.PART_RE.match("part-000001.parquet")
    assert not contract.PART_RE.match(".part-000001.arrow.123.tmp")
    for i in (1, 42, 999_999, 1_000_000):
        m = contract.PART_RE.match(contract.part_name(i))
        assert m and int(m.group(1)) == i


# ---------------------------------------------------------------------------- metadata


def test_jsonable_makes_provenance_json_friendly():
    when = dt.datetime(2026, 12, 16, 9, 30, tzinfo=dt.UTC)
    v = tables.jsonable({"a": np.int64(3), "b": np.float32(0.5), "c": (1, np.bool_(True)),
                         "d": Path("/x/y"), "e": when, 5: None, "f": [True, "s"],
                         "g": {"h": np.float64(2.5)}})
    assert v == {"a": 3, "b": 0.5, "c": [1, True], "d": "/x/y", "e": when.isoformat(),
                 "5": None, "f": [True, "s"], "g": {"h": 2.5}}
    assert type(v["a"]) is int and type(v["c"][1]) is bool and type(v["b"]) is float
    json.dumps(v)
    assert tables.jsonable(True) is True and tables.jsonable(None) is None


def test_build_metadata_keys_and_values():
    md = tables.build_metadata({"trial_id": "t-1", "seed": 7, "series_id": None,
                                "extra": {"b": 1, "a": [1, 2]}}, "seed: 7\n", "summary")
    assert md["ramiel_lab.trial_id"] == "t-1"  # strings verbatim
    assert md["ramiel_lab.seed"] == "7"  # others JSON-encoded
    assert md["ramiel_lab.series_id"] == "null"
    assert json.loads(md["ramiel_lab.extra"]) == {"b": 1, "a": [1, 2]}
    assert json.loads(md["ramiel_lab.provenance"]) == {"trial_id": "t-1", "seed": 7,
                                                       "series_id": None,
                                                       "extra": {"b": 1, "a": [1, 2]}}
    assert md["ramiel_lab.provenance"].index('"extra"') < md["ramiel_lab.provenance"].index(
        '"seed"')  # sorted keys: the same provenance gives the same bytes
    assert md["ramiel_lab.config"] == "seed: 7\n"
    assert md["ramiel_lab.kind"] == "summary"
    assert md["ramiel_lab.format_version"] == "1"


def test_with_kind_drops_part_keys_and_marks_the_kind():
    md = {"ramiel_lab.kind": "timeseries", "ramiel_lab.part_index": "3",
          "ramiel_lab.part_wall_elapsed_s": "0.5", "ramiel_lab.part_first_row": "10",
          "ramiel_lab.first_t": "0.0", b"ramiel_lab.trial_id": b"t-1", "other": "x"}
    out = tables.with_kind(md, "summary", recovered="true")
    assert out == {b"ramiel_lab.kind": b"summary", b"ramiel_lab.trial_id": b"t-1",
                   b"other": b"x", b"ramiel_lab.recovered": b"true"}


# ---------------------------------------------------------------------------- summary


def _summary(**kw):
    s = {"status": "completed"}
    s.update(kw)
    return tables.summary_table(s, PROV, {"ramiel_lab.trial_id": "t-1"}, **{})


def test_summary_table_types_identity_and_order(tmp_path):
    t = tables.summary_table({"status": "fell", "hop_count": 3.0, "duration_s": 2,
                              "status_reason": "tipped", "zz_extra": 1.5, "aa_extra": "x"},
                             PROV, {"ramiel_lab.trial_id": "t-1"},
                             defaults={"wall_time_s": 9.5, "duration_s": 1.0},
                             extra_meta={"recovered": "true"})
    back = _roundtrip(t, tmp_path)
    assert back.column_names == [*SUMMARY_COLUMNS, "zz_extra", "aa_extra"]
    row = back.to_pylist()[0]
    assert row["trial_id"] == "t-1" and row["trial"] == "continuous_hop"
    assert row["seed"] == 7 and row["calibration_id"] == "cal-1" and row["series_id"] is None
    assert row["status"] == "fell" and row["status_reason"] == "tipped"
    assert row["hop_count"] == 3 and row["duration_s"] == 2.0  # summary beats the default
    assert row["wall_time_s"] == 9.5  # the default for a missing column
    assert row["takeoff_cog_height_m"] is None  # missing: null
    assert row["zz_extra"] == 1.5 and row["aa_extra"] == "x"
    types = {f.name: f.type for f in back.schema}
    assert types["seed"] == pa.int64() and types["hop_count"] == pa.int64()
    assert types["trial_id"] == pa.string() and types["status_reason"] == pa.string()
    assert types["duration_s"] == pa.float64() and types["cog_jump_height_m"] == pa.float64()
    md = back.schema.metadata
    assert md[b"ramiel_lab.kind"] == b"summary" and md[b"ramiel_lab.recovered"] == b"true"
    assert md[b"ramiel_lab.trial_id"] == b"t-1"
    assert back.to_pandas()["hop_count"].dtype == "Int64"  # pandas metadata kept


def test_summary_table_identity_comes_from_the_provenance_and_must_agree():
    row = _summary(trial_id=None, seed=7, backend="mujoco").to_pylist()[0]
    assert row["trial_id"] == "t-1" and row["seed"] == 7
    with pytest.raises(ValueError, match=r"summary seed=8 disagrees with the trial's provenance "
                                         r"seed=7"):
        _summary(seed=8)
    with pytest.raises(ValueError, match="disagrees"):
        _summary(trial="other")
    # a column the provenance leaves open is the summary's
    assert _summary(series_id="s-9").to_pylist()[0]["series_id"] == "s-9"


def test_summary_table_required_identity():
    with pytest.raises(ValueError, match=r"missing required column\(s\) \['trial_id', 'trial'\]"):
        tables.summary_table({"status": "fault", "backend": "b"}, {}, {})
    with pytest.raises(ValueError, match=r"\['backend'\]"):
        tables.summary_table({"status": "fault", "trial_id": "a", "trial": "b", "backend": ""},
                             {}, {})
    ok = tables.summary_table({"status": "fault", "trial_id": "a", "trial": "b", "backend": "c"},
                              {}, {}).to_pylist()[0]
    assert (ok["trial_id"], ok["trial"], ok["backend"], ok["seed"]) == ("a", "b", "c", None)


@pytest.mark.parametrize("status", [None, "ok", "COMPLETED", ""])
def test_summary_table_status_must_be_known(status):
    with pytest.raises(ValueError, match=r"summary status must be one of \('completed', 'fell', "
                                         r"'aborted', 'fault'\)"):
        _summary(status=status)


@pytest.mark.parametrize("status", ["completed", "fell", "aborted", "fault"])
def test_summary_table_every_status(status):
    assert _summary(status=status).column("status").to_pylist() == [status]


def test_summary_table_value_conversions():
    row = _summary(hop_count=np.int32(4), duration_s=np.float32(0.5), wall_time_s=None,
                   apex_cog_height_m=3, status_reason=float("nan")).to_pylist()[0]
    assert row["hop_count"] == 4 and row["duration_s"] == 0.5 and row["apex_cog_height_m"] == 3.0
    assert row["wall_time_s"] is None and row["status_reason"] is None  # NaN: a null
    row = _summary(hop_count=float("nan"), trial_id=None).to_pylist()[0]
    assert row["hop_count"] is None and row["trial_id"] == "t-1"
    assert _summary(hop_count=None).to_pylist()[0]["hop_count"] is None
    assert _summary(hop_count=pd.NA).to_pylist()[0]["hop_count"] is None
    assert _summary(duration_s=pd.NA).to_pylist()[0]["duration_s"] is None
    assert _summary(status_reason=12).to_pylist()[0]["status_reason"] == "12"


@pytest.mark.parametrize("col,value,msg", [
    ("hop_count", True, r"summary column 'hop_count' must be an integer or None, got bool True"),
    ("hop_count", np.bool_(False), "got bool"),
    ("hop_count", 2.5, r"must be an integer or None, got 2.5"),
    ("hop_count", "3", r"must be an integer or None, got '3'"),
    ("duration_s", True, r"summary column 'duration_s' must be a number or None, got True"),
    ("duration_s", np.bool_(True), "must be a number"),
    ("duration_s", "1.0", r"must be a number or None, got '1.0'"),
])
def test_summary_table_rejects_values_of_the_wrong_type(col, value, msg):
    with pytest.raises(ValueError, match=msg):
        _summary(**{col: value})


def test_summary_table_extra_columns_typed_by_extra_schema(tmp_path):
    t = tables.summary_table({"status": "fault", "data_gap_rows": None, "data_gap_s": None,
                              "data_gap_parts": 2.0, "info": {"k": np.int64(1)},
                              "n": np.float32(1.5)},
                             PROV, {}, extra_schema=contract.GAP_SCHEMA)
    back = _roundtrip(t, tmp_path)
    types = {f.name: f.type for f in back.schema}
    assert types["data_gap_rows"] == pa.int64() and types["data_gap_parts"] == pa.int64()
    assert types["data_gap_s"] == pa.float64()
    row = back.to_pylist()[0]
    assert row["data_gap_rows"] is None and row["data_gap_parts"] == 2
    assert row["data_gap_s"] is None  # NaN is written as a null
    assert row["info"] == {"k": 1} and row["n"] == 1.5
    with pytest.raises(ValueError, match="data_gap_rows"):
        tables.summary_table({"status": "fault", "data_gap_rows": 1.5}, PROV, {},
                             extra_schema=contract.GAP_SCHEMA)
    with pytest.raises(ValueError, match="data_gap_s"):
        tables.summary_table({"status": "fault", "data_gap_s": "x"}, PROV, {},
                             extra_schema=contract.GAP_SCHEMA)


# ---------------------------------------------------------------------------- events


def _ev_rows(n=2):
    return [dict(hop=k + 1, liftoff_t=k + 0.5, touchdown_t=k + 0.75, takeoff_cog_height_m=0.5,
                 apex_cog_height_m=0.75 + k, cog_jump_height_m=0.25 + k) for k in range(n)]


def test_events_frame_orders_and_types(tmp_path):
    rows = [{"note": "a", **r} for r in _ev_rows()]
    rows[0]["liftoff_t"] = 1  # an int is a float time
    df = tables.events_frame(pd.DataFrame(rows, index=[5, 3]))
    assert df.columns.tolist() == [*EVENT_COLUMNS, "note"]
    assert df.index.tolist() == [0, 1]
    assert str(df["hop"].dtype) == "Int64"
    assert all(df[c].dtype == np.float64 for c in EVENT_COLUMNS[1:])
    assert df["liftoff_t"].tolist() == [1.0, 1.5]
    for empty in (None, [], pd.DataFrame()):
        e = tables.events_frame(empty)
        assert e.columns.tolist() == EVENT_COLUMNS and len(e) == 0
        assert str(e["hop"].dtype) == "Int64"
    assert tables.empty_events_frame().columns.tolist() == EVENT_COLUMNS


def test_events_frame_errors():
    rows = _ev_rows()
    for r in rows:
        del r["apex_cog_height_m"]
    with pytest.raises(ValueError, match=r"missing column\(s\) \['apex_cog_height_m'\]"):
        tables.events_frame(rows)
    rows = _ev_rows()
    rows[1]["touchdown_t"] = "later"
    with pytest.raises(ValueError, match="non-numeric value"):
        tables.events_frame(rows)
    rows = _ev_rows()
    rows[0]["hop"] = "first"
    with pytest.raises(ValueError, match="non-numeric value"):
        tables.events_frame(rows)


def test_events_table_schema_and_metadata(tmp_path):
    rows = [{**r, "note": "n"} for r in _ev_rows()]
    back = _roundtrip(tables.events_table(rows, {"ramiel_lab.trial_id": "t-1"}), tmp_path)
    assert back.column_names == [*EVENT_COLUMNS, "note"]
    assert back.schema.field("hop").type == pa.int64()
    assert all(back.schema.field(c).type == pa.float64() for c in EVENT_COLUMNS[1:])
    assert pa.types.is_string(back.schema.field("note").type) or pa.types.is_large_string(
        back.schema.field("note").type)
    assert back.column("hop").to_pylist() == [1, 2]
    assert back.column("apex_cog_height_m").to_pylist() == [0.75, 1.75]
    assert back.schema.metadata[b"ramiel_lab.kind"] == b"events"
    assert back.schema.metadata[b"ramiel_lab.trial_id"] == b"t-1"
    empty = _roundtrip(tables.events_table(None, {}), tmp_path, "e.parquet")
    assert empty.column_names == EVENT_COLUMNS and empty.num_rows == 0
    assert empty.schema.field("hop").type == pa.int64()


# ---------------------------------------------------------------------------- merge_parts


def test_merge_parts_same_and_differing_schemas():
    md = {b"ramiel_lab.kind": b"timeseries", b"ramiel_lab.part_index": b"1", b"x": b"y"}
    a = pa.table({"t": [0.0, 0.5], "phase": ["s", "f"]}).replace_schema_metadata({b"k": b"1"})
    b = pa.table({"t": [1.0], "phase": ["s"]})
    m = tables.merge_parts([a, b], md, None)
    assert m.column("t").to_pylist() == [0.0, 0.5, 1.0]
    assert m.column("phase").to_pylist() == ["s", "f", "s"]
    assert m.schema.metadata == {b"ramiel_lab.kind": b"timeseries", b"x": b"y"}
    c = pa.table({"t": [1.5], "extra": [True]})
    m = tables.merge_parts([a, c], md, None)
    assert m.column_names == ["t", "phase", "extra"]
    assert m.column("phase").to_pylist() == ["s", "f", None]
    assert m.column("extra").to_pylist() == [None, None, True]
    assert m.column("t").to_pylist() == [0.0, 0.5, 1.5]
    assert m.schema.metadata == {b"ramiel_lab.kind": b"timeseries", b"x": b"y"}


def test_merge_parts_without_parts():
    fb = pa.schema([pa.field("t", pa.float64()), pa.field("ok", pa.bool_())],
                   metadata={b"a": b"b"})
    m = tables.merge_parts([], {"ramiel_lab.trial_id": "t-1"}, fb)
    assert m.num_rows == 0 and m.schema.remove_metadata().equals(fb.remove_metadata())
    assert m.schema.metadata == {b"ramiel_lab.trial_id": b"t-1",
                                 b"ramiel_lab.kind": b"timeseries"}
    m = tables.merge_parts([], {}, None)
    assert m.num_rows == 0 and m.schema.remove_metadata().equals(
        pa.schema([pa.field("t", pa.float64())]))


# ---------------------------------------------------------------------------- holes


def _part(index, t, first_row=None, first_t=None, wall=math.nan):
    return Part(index=index, path=Path(contract.part_name(index)),
                table=pa.table({"t": np.asarray(t, float)}), first_row=first_row,
                first_t=first_t, wall_elapsed_s=wall)


def _t(a, b, dt=0.25):  # rows a..b-1 at dt
    return [k * dt for k in range(a, b)]


def test_no_holes():
    v = PartsView(good=[_part(1, _t(0, 4), 0, 0.0), _part(2, _t(4, 8), 4, 0.0)])
    assert readers.find_gaps(v) == []
    assert readers.find_gaps(PartsView()) == []
    assert readers.gap_fields([]) == {"data_gap_s": 0.0, "data_gap_rows": 0, "data_gap_parts": 0}
    assert readers.gap_text([]) == ""


def test_a_missing_middle_part():
    v = PartsView(good=[_part(1, _t(0, 4), 0, 0.0), _part(3, _t(10, 12), 10, 0.0)])
    (g,) = readers.find_gaps(v)
    # rows 4..9 are lost: 6 rows; t from 0.75 to 2.5, less one step: 1.5 s
    assert g == DataGap(("part-000002.arrow",), 6, 0.75, 2.5, 1.5)
    assert g.describe() == ("1 unreadable or missing part file(s) (part-000002.arrow): "
                            "6 rows, 1.500 s, between t=0.750 s and t=2.500 s")
    # parts written before part_first_row: the rows are unknown, the time is not
    v = PartsView(good=[_part(1, _t(0, 4)), _part(3, _t(10, 12))])
    (g,) = readers.find_gaps(v)
    assert g.rows is None and g.seconds == 1.5


def test_a_bad_part_keeps_its_own_name_and_consecutive_holes_are_one():
    v = PartsView(good=[_part(1, _t(0, 4), 0, 0.0), _part(4, _t(12, 16), 12, 0.0)],
                  bad=[Path("/r/timeseries.parts/part-000003.arrow")],
                  set_aside=[Path("/r/timeseries.corrupt/part-000002.arrow")])
    (g,) = readers.find_gaps(v)
    assert g.parts == ("part-000002.arrow", "part-000003.arrow")
    assert g.rows == 8 and g.t_before == 0.75 and g.t_after == 3.0 and g.seconds == 2.0
    assert readers.gap_fields([g]) == {"data_gap_s": 2.0, "data_gap_rows": 8,
                                       "data_gap_parts": 2}


def test_a_leading_hole():
    # part 1 missing; part 2 starts at row 4, t = 1.0; the trial's first t was 0.0
    v = PartsView(good=[_part(2, _t(4, 8), 4, 0.0), _part(3, _t(8, 10), 8, 0.0)])
    (g,) = readers.find_gaps(v)
    assert g == DataGap(("part-000001.arrow",), 4, None, 1.0, 1.0)
    assert g.describe().endswith("4 rows, 1.000 s, before t=1.000 s")
    # without first_t: rows x the typical step
    v = PartsView(good=[_part(2, _t(4, 8), 4, None), _part(3, _t(8, 10), 8, None)])
    assert readers.find_gaps(v)[0].seconds == 1.0
    # neither: unknown
    v = PartsView(good=[_part(2, _t(4, 8)), _part(3, _t(8, 10))])
    (g,) = readers.find_gaps(v)
    assert g.rows is None and math.isnan(g.seconds)
    assert g.describe().endswith("rows unknown, length unknown, before t=1.000 s")


def test_a_trailing_hole_is_of_unknown_size():
    v = PartsView(good=[_part(1, _t(0, 4), 0, 0.0)],
                  bad=[Path("part-000002.arrow"), Path("part-000003.arrow")])
    (g,) = readers.find_gaps(v)
    assert g == DataGap(("part-000002.arrow", "part-000003.arrow"), None, 0.75, None,
                        g.seconds)
    assert math.isnan(g.seconds)
    assert g.describe() == ("2 unreadable or missing part file(s) (part-000002.arrow, "
                            "part-000003.arrow): rows unknown, length unknown, "
                            "after t=0.750 s")
    assert readers.gap_fields([g]) == {"data_gap_s": g.seconds, "data_gap_rows": None,
                                       "data_gap_parts": 2}
    assert math.isnan(readers.gap_fields([g])["data_gap_s"])


def test_rows_dropped_by_the_recorder():
    # every part readable, but the first rows of the trial and rows 4..5 never got written
    v = PartsView(good=[_part(1, _t(2, 4), 2, 0.0), _part(2, _t(6, 8), 6, 0.0)])
    lead, mid = readers.find_gaps(v)
    assert lead == DataGap((), 2, None, 0.5, 0.5)
    assert mid == DataGap((), 2, 0.75, 1.5, 0.5)
    assert mid.describe() == ("rows dropped by the recorder: 2 rows, 0.500 s, "
                              "between t=0.750 s and t=1.500 s")
    assert readers.gap_fields([lead, mid]) == {"data_gap_s": 1.0, "data_gap_rows": 4,
                                               "data_gap_parts": 0}
    assert readers.gap_text([lead, mid]) == lead.describe() + "; " + mid.describe()


def test_only_unreadable_parts():
    v = PartsView(bad=[Path("part-000002.arrow"), Path("part-000001.arrow")])
    (g,) = readers.find_gaps(v)
    assert g.parts == ("part-000001.arrow", "part-000002.arrow")
    assert g.rows is None and g.t_before is None and g.t_after is None
    assert math.isnan(g.seconds)
    assert g.describe() == ("2 unreadable or missing part file(s) (part-000001.arrow, "
                            "part-000002.arrow): rows unknown, length unknown")


def test_typical_step_is_the_median_positive_step():
    parts = [_part(1, [0.0, 0.25, 0.5, 0.5, 3.0]), _part(2, [4.0, 4.25]), _part(3, [])]
    assert readers._typical_dt(parts) == 0.25
    assert math.isnan(readers._typical_dt([_part(1, [1.0])]))
    assert math.isnan(readers._typical_dt([]))


def test_part_time_bounds():
    assert _part(1, [0.5, 0.75, 1.0]).t_bounds() == (0.5, 1.0)
    assert _part(1, []).t_bounds() == (None, None)
    p = Part(1, Path("p"), pa.table({"x": [1.0]}), None, None, math.nan)
    assert p.t_bounds() == (None, None) and p.rows == 1
    p = Part(1, Path("p"), pa.table({"t": pa.array([None, None], pa.float64())}), 0, None, 0.0)
    assert p.t_bounds() == (None, None)


# ---------------------------------------------------------------------------- folder state


def _write_part(parts: Path, index: int, t: list[float], first_row: int | None,
                first_t: float | None = 0.0, wall: float | None = None) -> None:
    parts.mkdir(exist_ok=True)
    md = {b"ramiel_lab.kind": b"timeseries", b"ramiel_lab.part_index": str(index).encode(),
          b"ramiel_lab.trial_id": b"t-1",
          b"ramiel_lab.provenance": json.dumps(PROV).encode(),
          b"ramiel_lab.config": b"seed: 7\n"}
    if first_row is not None:
        md[b"ramiel_lab.part_first_row"] = str(first_row).encode()
    if first_t is not None:
        md[b"ramiel_lab.first_t"] = repr(first_t).encode()
    md[b"ramiel_lab.part_wall_elapsed_s"] = repr(wall if wall is not None else index / 2).encode()
    table = pa.table({"t": t, "x": [2.0 * v for v in t]}).replace_schema_metadata(md)
    pq.write_table(table, parts / contract.part_name(index))


def _killed(run: Path, n_parts: int = 3, rows: int = 4, prov_json: bool = True) -> Path:
    """A folder as kill -9 leaves it, written by hand: provenance, config, parts."""
    run.mkdir()
    if prov_json:
        (run / "provenance.json").write_text(json.dumps(PROV))
    (run / "config.yaml").write_text("seed: 7\n")
    for i in range(n_parts):
        _write_part(run / "timeseries.parts", i + 1, _t(i * rows, (i + 1) * rows), i * rows)
    (run / ".ramiel_lab.lock").write_text("pid=1\n")  # the dead recorder's marker
    return run


def test_folder_state_of_a_killed_and_of_a_finished_folder(tmp_path):
    assert not readers.is_trial_dir(tmp_path) and not readers.is_incomplete(tmp_path)
    for name in ("provenance.json", "config.yaml", "summary.parquet", "timeseries.parquet",
                 "timeseries.parts"):
        d = tmp_path / name.replace(".", "_")
        d.mkdir()
        (d / name).mkdir() if name == "timeseries.parts" else (d / name).write_text("")
        assert readers.is_trial_dir(d) and readers.is_incomplete(d)
    run = _killed(tmp_path / "run")
    assert readers.is_incomplete(run) and not readers.is_running(run)
    recover(run)
    assert not readers.is_incomplete(run)
    (run / ".timeseries.parquet.9.tmp").write_bytes(b"half")
    assert readers.is_incomplete(run)
    (run / ".timeseries.parquet.9.tmp").unlink()
    (run / "timeseries.parts").mkdir()
    assert readers.is_incomplete(run)


def test_is_running_follows_the_lock_holder(tmp_path):
    assert not readers.is_running(tmp_path)  # no lock file
    lock = FileLock(tmp_path / ".ramiel_lab.lock")
    assert lock.acquire(blocking=False)
    assert readers.is_running(tmp_path)
    other = FileLock(tmp_path / ".ramiel_lab.lock")
    assert not other.acquire(blocking=False)  # exclusive
    lock.release()
    assert not readers.is_running(tmp_path)  # the file is still there, nobody holds it
    assert other.acquire(blocking=False)
    other.release()


def test_list_parts_and_temp_files(tmp_path):
    parts = tmp_path / "timeseries.parts"
    assert readers.list_parts(parts) == []
    parts.mkdir()
    for name in ("part-000010.arrow", "part-000002.arrow", "part-1.parquet",
                 "part-000003.arrow.tmp", ".part-000004.arrow.77.tmp", "notes.txt"):
        (parts / name).write_text("")
    (parts / "part-000005.arrow").mkdir()
    (tmp_path / ".summary.parquet.5.tmp").write_text("")
    (tmp_path / "x.tmp").write_text("")  # not ours: no leading dot
    (tmp_path / ".hidden").write_text("")
    assert readers.list_parts(parts) == [(2, parts / "part-000002.arrow"),
                                         (10, parts / "part-000010.arrow")]
    assert sorted(p.name for p in readers.temp_files(tmp_path)) == [
        ".part-000004.arrow.77.tmp", ".summary.parquet.5.tmp"]


def test_provenance_from_the_json_or_any_parquet_file(tmp_path):
    run = _killed(tmp_path / "run", prov_json=False)
    assert readers.load_provenance(run) == PROV  # from a part's metadata
    (run / "provenance.json").write_text("{broken")
    assert readers.read_provenance(run) == PROV
    (run / "provenance.json").write_text(json.dumps({"trial_id": "from-json"}))
    assert readers.read_provenance(run) == {"trial_id": "from-json"}
    empty = tmp_path / "empty"
    empty.mkdir()
    assert readers.load_provenance(empty) is None
    with pytest.raises(FileNotFoundError, match="no provenance found"):
        readers.read_provenance(empty)


def test_read_file_metadata_strips_the_prefix(tmp_path):
    p = tmp_path / "f.parquet"
    pq.write_table(pa.table({"a": [1]}).replace_schema_metadata(
        {b"ramiel_lab.kind": b"events", b"other": b"x", b"ramiel_lab.seed": b"7"}), p)
    assert readers.read_file_metadata(p) == {"kind": "events", "seed": "7"}


# ---------------------------------------------------------------------------- read / recover


def test_readers_show_the_killed_folder_as_recovery_will_make_it(tmp_path):
    run = _killed(tmp_path / "run")
    (run / "timeseries.parts" / "part-000002.arrow").write_bytes(b"not parquet")
    before = sorted((p.relative_to(run), p.stat().st_mtime_ns) for p in run.rglob("*"))
    ts = readers.read_timeseries(run)
    assert ts["t"].tolist() == _t(0, 4) + _t(8, 12)
    assert readers.read_timeseries(run, columns=["x"]).columns.tolist() == ["x"]
    s = readers.read_summary(run).iloc[0]
    assert s["status"] == "fault" and s["trial_id"] == "t-1" and s["seed"] == 7
    assert s["duration_s"] == 2.75  # the last t
    assert s["wall_time_s"] == 1.5  # part 3's wall time at its flush
    assert s["data_gap_parts"] == 1 and s["data_gap_rows"] == 4 and s["data_gap_s"] == 1.0
    assert s["status_reason"] == (f"{RECOVERED_REASON}; data missing: 1 unreadable or missing "
                                  "part file(s) (part-000002.arrow): 4 rows, 1.000 s, between "
                                  "t=0.750 s and t=2.000 s")
    assert readers.read_events(run).columns.tolist() == EVENT_COLUMNS
    assert sorted((p.relative_to(run), p.stat().st_mtime_ns) for p in run.rglob("*")) == before

    rep = recover(run)
    assert rep.was_incomplete and rep.summary_written and rep.timeseries_written
    assert rep.parts_merged == 2 and rep.rows == 8 and rep.status == "fault"
    assert [p.name for p in rep.bad_parts] == ["part-000002.arrow"]
    assert [g.parts for g in rep.gaps] == [("part-000002.arrow",)]
    assert rep.data_missing.startswith("1 unreadable or missing part file(s)")
    assert str(rep).startswith("recovered 8 timeseries rows from 2 part(s); wrote summary "
                               "(status fault); moved 1 unreadable part(s) to "
                               "timeseries.corrupt/; DATA MISSING: 1 unreadable")
    assert "\n  warning: 1 unreadable part file(s) moved to timeseries.corrupt/" in str(rep)
    on_disk = pq.read_table(run / "summary.parquet").to_pandas().iloc[0]
    assert on_disk.equals(s)
    assert pq.read_table(run / "timeseries.parquet").column("t").to_pylist() == ts["t"].tolist()
    assert sorted(p.name for p in run.iterdir()) == [
        ".ramiel_lab.recover.lock", "config.yaml", "provenance.json", "summary.parquet",
        "timeseries.corrupt", "timeseries.parquet"]
    md = pq.read_schema(run / "summary.parquet").metadata
    assert md[b"ramiel_lab.recovered"] == b"true" and md[b"ramiel_lab.kind"] == b"summary"
    assert md[b"ramiel_lab.config"] == b"seed: 7\n"
    assert b"ramiel_lab.summarized" not in md
    ts_md = pq.read_schema(run / "timeseries.parquet").metadata
    assert ts_md[b"ramiel_lab.kind"] == b"timeseries"
    assert b"ramiel_lab.part_index" not in ts_md and b"ramiel_lab.first_t" not in ts_md

    again = recover(run)
    assert not again.was_incomplete and not again.summary_written
    assert again.rows == 8 and again.status == "fault"
    assert again.data_missing == rep.data_missing
    assert str(again) == ("complete, nothing to recover (status fault, 8 rows); DATA MISSING: "
                          + rep.data_missing)


def test_recover_a_whole_killed_folder(tmp_path):
    run = _killed(tmp_path / "run")
    (run / "timeseries.parts" / ".part-000004.arrow.3.tmp").write_bytes(b"PAR1")
    rep = recover(run)
    assert rep.rows == 12 and rep.parts_merged == 3 and not rep.bad_parts and not rep.gaps
    assert [p.name for p in rep.temp_files_removed] == [".part-000004.arrow.3.tmp"]
    assert rep.data_missing == "" and rep.warnings == []
    assert str(rep) == ("recovered 12 timeseries rows from 3 part(s); wrote summary (status "
                        "fault); removed 1 half-written temp file(s)")
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert s["status_reason"] == RECOVERED_REASON
    assert (s["data_gap_s"], s["data_gap_rows"], s["data_gap_parts"]) == (0.0, 0, 0)
    assert not (run / ".ramiel_lab.lock").exists()


def test_recover_with_summarize_writes_its_fields_and_events(tmp_path):
    run = _killed(tmp_path / "run")
    seen = {}

    def summarize(df, prov):
        seen.update(rows=len(df), trial_id=prov["trial_id"], cols=list(df.columns))
        return {"hop_count": 2, "apex_cog_height_m": 1.25}, pd.DataFrame(_ev_rows(2))

    ev = readers.read_events(run, summarize=summarize)
    assert ev["hop"].tolist() == [1, 2]
    assert readers.read_summary(run, summarize=summarize)["hop_count"].tolist() == [2]
    assert not (run / "summary.parquet").exists()
    rep = recover(run, summarize)
    assert seen == {"rows": 12, "trial_id": "t-1", "cols": ["t", "x"]}
    assert rep.events_written and rep.events == 2 and rep.summary_written
    assert "wrote 2 event(s)" in str(rep)
    ev = pq.read_table(run / "events.parquet")
    assert ev.column("hop").to_pylist() == [1, 2]
    assert ev.schema.metadata[b"ramiel_lab.kind"] == b"events"
    assert ev.schema.metadata[b"ramiel_lab.config"] == b"seed: 7\n"
    assert ev.schema.metadata[b"ramiel_lab.trial_id"] == b"t-1"
    s = pq.read_table(run / "summary.parquet")
    assert s.schema.metadata[b"ramiel_lab.summarized"] == b"true"
    row = s.to_pylist()[0]
    assert row["hop_count"] == 2 and row["apex_cog_height_m"] == 1.25
    assert row["status"] == "fault" and row["status_reason"] == RECOVERED_REASON
    # a complete folder is not redone, with or without summarize
    assert not recover(run, summarize).summary_written


def test_a_failing_summarize_does_not_stop_recovery(tmp_path):
    run = _killed(tmp_path / "run")

    def broken(df, prov):
        raise KeyError("cog_z")

    rep = recover(run, broken)
    assert rep.summary_written and not rep.events_written
    assert rep.warnings == ["summarize() failed: KeyError: 'cog_z'"]
    s = pq.read_table(run / "summary.parquet")
    assert s.to_pylist()[0]["status_reason"] == (f"{RECOVERED_REASON} (summarize() failed: "
                                                 "KeyError: 'cog_z')")
    assert b"ramiel_lab.summarized" not in s.schema.metadata


def test_summarize_redoes_only_a_recovery_without_it(tmp_path):
    run = _killed(tmp_path / "run")
    (run / "timeseries.parts" / "part-000003.arrow").write_bytes(b"x")
    first = recover(run)
    s1 = pq.read_table(run / "summary.parquet").to_pylist()[0]
    rep = recover(run, lambda df, prov: {"hop_count": 1})
    assert rep.summary_written and not rep.timeseries_written and not rep.events_written
    s2 = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert s2["hop_count"] == 1
    for c in ("data_gap_s", "data_gap_rows", "data_gap_parts", "wall_time_s", "duration_s"):
        assert s2[c] == s1[c] or (s1[c] is None and s2[c] is None), c
    assert s2["data_gap_parts"] == 1
    assert rep.data_missing == first.data_missing != ""
    # a summary the trial wrote itself is never replaced
    done = tmp_path / "done"
    with TrialRecorder(done, PROV, "seed: 7\n", background=False, fsync=False) as rec:
        rec.log({"t": 0.0})
        rec.finish({"status": "completed", "hop_count": 3})
    rep = recover(done, lambda df, prov: {"hop_count": 9})
    assert not rep.summary_written and rep.status == "completed"
    assert readers.read_summary(done, lambda df, prov: {"hop_count": 9})["hop_count"].tolist() \
        == [3]


def test_recover_refuses_a_live_folder_and_a_non_trial(tmp_path):
    with pytest.raises(NotATrialFolderError, match="is not a trial folder"):
        recover(tmp_path)
    with pytest.raises(NotATrialFolderError):
        recover(tmp_path / "nope")
    with pytest.raises(NotATrialFolderError):
        readers.read_summary(tmp_path)
    with pytest.raises(NotATrialFolderError):
        readers.recovered_view(tmp_path)
    run = _killed(tmp_path / "run")
    lock = FileLock(run / ".ramiel_lab.lock")
    assert lock.acquire(blocking=False)
    try:
        with pytest.raises(TrialInProgressError, match="still being recorded"):
            recover(run)
        with pytest.raises(TrialInProgressError, match="no summary yet"):
            readers.read_summary(run)
        assert len(readers.read_timeseries(run)) == 12
        # the events of a live trial: summarize is not run on it
        assert readers.read_events(run, summarize=lambda df, p: ({}, pd.DataFrame(_ev_rows()))
                                   ).empty
    finally:
        lock.release()
    assert (run / "timeseries.parts").exists()  # nothing was written


def test_a_consolidation_that_died_before_removing_the_parts(tmp_path):
    run = _killed(tmp_path / "run")
    merged = pa.concat_tables([readers.read_part_table(p).replace_schema_metadata(None)
                               for p in sorted((run / "timeseries.parts").iterdir())])
    pq.write_table(merged, run / "timeseries.parquet")
    view = readers.read_parts_view(run)
    assert view.final_is_current and view.rows == 12
    rep = recover(run)
    assert not rep.timeseries_written and rep.rows == 12
    assert not (run / "timeseries.parts").exists()
    # a final file with fewer rows than the parts is rebuilt from them
    run2 = _killed(tmp_path / "run2")
    pq.write_table(merged.slice(0, 5), run2 / "timeseries.parquet")
    assert not readers.read_parts_view(run2).final_is_current
    assert recover(run2).timeseries_written
    assert pq.read_table(run2 / "timeseries.parquet").num_rows == 12


# ---------------------------------------------------------------------------- edge cases


def test_events_frame_empty_frames_keep_their_columns_and_are_checked():
    e = tables.events_frame(pd.DataFrame(columns=[*EVENT_COLUMNS, "note"]))
    assert e.columns.tolist() == [*EVENT_COLUMNS, "note"] and len(e) == 0
    with pytest.raises(ValueError, match=r"missing column\(s\)"):
        tables.events_frame(pd.DataFrame(columns=["hop", "liftoff_t"]))


def test_events_frame_whole_number_times_are_floats():
    rows = [dict(hop=1, liftoff_t=1, touchdown_t=2, takeoff_cog_height_m=0,
                 apex_cog_height_m=1, cog_jump_height_m=1)]
    df = tables.events_frame(rows)
    assert all(df[c].dtype == np.float64 for c in EVENT_COLUMNS[1:])


def test_events_round_trip_through_the_readers_keeps_the_types(tmp_path):
    run = _killed(tmp_path / "run")
    pq.write_table(tables.events_table(_ev_rows(), {}), run / "events.parquet")
    back = readers.read_events(run)
    pd.testing.assert_frame_equal(back, tables.events_frame(_ev_rows()))
    assert str(back["hop"].dtype) == "Int64"


def _folder(run: Path, *, config: str | None = "seed: 7\n", parts_config: bool = True,
            ts: list[list[float | None]] | None = None, t_column: bool = True) -> Path:
    """A killed folder with parts of the given ``t`` values (hand-made)."""
    run.mkdir()
    (run / "provenance.json").write_text(json.dumps(PROV))
    if config is not None:
        (run / "config.yaml").write_text(config)
    parts = run / "timeseries.parts"
    parts.mkdir()
    first = 0
    for i, t in enumerate(ts or []):
        md = {b"ramiel_lab.part_first_row": str(first).encode(),
              b"ramiel_lab.part_wall_elapsed_s": b"0.5"}
        if parts_config:
            md[b"ramiel_lab.config"] = b"from: parts\n"
        cols = {"t": pa.array(t, pa.float64())} if t_column else {}
        cols["x"] = pa.array([1.0] * len(t))
        pq.write_table(pa.table(cols).replace_schema_metadata(md),
                       parts / contract.part_name(i + 1))
        first += len(t)
    return run


def test_the_summary_config_comes_from_config_yaml_else_from_the_parts(tmp_path):
    run = _folder(tmp_path / "a", config="from: yaml\n", parts_config=False, ts=[[0.0, 0.5]])
    recover(run)
    assert pq.read_schema(run / "summary.parquet").metadata[b"ramiel_lab.config"] == \
        b"from: yaml\n"
    run = _folder(tmp_path / "b", config=None, ts=[[0.0, 0.5]])
    recover(run)
    assert pq.read_schema(run / "summary.parquet").metadata[b"ramiel_lab.config"] == \
        b"from: parts\n"


def test_duration_of_odd_timeseries(tmp_path):
    one = _folder(tmp_path / "one", ts=[[0.75]])
    assert readers.read_summary(one)["duration_s"].tolist() == [0.75]
    no_t = _folder(tmp_path / "no_t", ts=[[0.0, 0.5]], t_column=False)
    assert readers.read_summary(no_t)["duration_s"].isna().all()
    null_last = _folder(tmp_path / "null", ts=[[0.0, None]])
    assert readers.read_summary(null_last)["duration_s"].isna().all()


def test_a_killed_folder_without_parts(tmp_path):
    run = _folder(tmp_path / "run")  # the trial died before its first flush
    assert readers.read_timeseries(run).empty
    s = readers.read_summary(run).iloc[0]
    assert s["status"] == "fault" and math.isnan(s["duration_s"]) and math.isnan(s["wall_time_s"])
    rep = recover(run)
    assert rep.rows == 0 and rep.timeseries_written and rep.parts_merged == 0
    t = pq.read_table(run / "timeseries.parquet")
    assert t.num_rows == 0 and t.column_names == ["t"]
    md = t.schema.metadata
    assert md[b"ramiel_lab.config"] == b"seed: 7\n" and md[b"ramiel_lab.kind"] == b"timeseries"
    assert json.loads(md[b"ramiel_lab.provenance"]) == PROV


def test_hole_lengths_when_the_step_is_unknown(tmp_path):
    # one row per part: no step to measure, so a missing middle part's length is unknown
    v = PartsView(good=[_part(1, [0.0], 0, 0.0), _part(3, [0.75], 2, 0.0)])
    (g,) = readers.find_gaps(v)
    assert g.rows == 1 and math.isnan(g.seconds)
    assert g.describe().endswith("1 rows, length unknown, between t=0.000 s and t=0.750 s")
    v = PartsView(good=[_part(1, [0.0]), _part(3, [0.75])])  # and no row numbers either
    (g,) = readers.find_gaps(v)
    assert g.rows is None and math.isnan(g.seconds)
    # a leading hole: the time since the trial's first t, whatever the step
    v = PartsView(good=[_part(2, _t(4, 8), 4, -0.5)])
    assert readers.find_gaps(v)[0].seconds == 1.5


def test_summary_flags_of_an_unreadable_file(tmp_path):
    p = tmp_path / "summary.parquet"
    p.write_bytes(b"junk")
    assert readers.summary_flags(p) == (False, False)
    assert readers.summary_flags(tmp_path / "missing.parquet") == (False, False)


def test_readers_refuse_a_folder_that_is_not_a_trial(tmp_path):
    for read in (readers.read_timeseries, readers.read_events, readers.read_summary):
        with pytest.raises(NotATrialFolderError, match="is not a trial folder"):
            read(tmp_path)
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(NotATrialFolderError):
        readers.read_events(f)


def test_read_timeseries_columns_of_a_finished_folder(tmp_path):
    run = _killed(tmp_path / "run")
    recover(run)
    assert readers.read_timeseries(run, columns=["x"]).columns.tolist() == ["x"]
    assert readers.read_timeseries(run).columns.tolist() == ["t", "x"]


def test_readers_with_summarize_after_a_recovery_without_it(tmp_path):
    run = _killed(tmp_path / "run")
    recover(run)

    def summarize(df, prov):
        return {"hop_count": 2}, pd.DataFrame(_ev_rows(2))

    assert readers.read_summary(run)["hop_count"].isna().all()  # as written
    assert readers.read_summary(run, summarize)["hop_count"].tolist() == [2]  # as redone
    assert readers.read_events(run, summarize)["hop"].tolist() == [1, 2]
    assert readers.read_events(run).empty  # none on disk
    assert not (run / "events.parquet").exists()


def test_summarize_without_a_reason_and_a_hole(tmp_path):
    run = _killed(tmp_path / "run")
    (run / "timeseries.parts" / "part-000002.arrow").unlink()
    s = readers.read_summary(run, lambda df, prov: {"status": "fell", "status_reason": None})
    reason = s["status_reason"].iloc[0]
    assert reason.startswith("data missing: 1 unreadable or missing part file(s) "
                             "(part-000002.arrow): 4 rows")


def test_report_of_a_crash_between_summary_and_consolidation(tmp_path):
    run = _killed(tmp_path / "run")
    pq.write_table(tables.summary_table({"status": "completed"}, PROV, {}),
                   run / "summary.parquet")
    rep = recover(run)
    assert rep.was_incomplete and not rep.summary_written and rep.status == "completed"
    assert str(rep) == "recovered 12 timeseries rows from 3 part(s)"


def test_every_warning_is_on_its_own_line(tmp_path):
    run = _killed(tmp_path / "run")
    (run / "timeseries.parts" / "part-000001.arrow").write_bytes(b"x")

    def broken(df, prov):
        raise RuntimeError("no")

    lines = str(recover(run, broken)).split("\n")
    assert lines[1:] == ["  warning: summarize() failed: RuntimeError: no",
                         "  warning: 1 unreadable part file(s) moved to timeseries.corrupt/"]


def test_recover_a_complete_folder_with_an_unreadable_summary(tmp_path):
    run = _killed(tmp_path / "run")
    recover(run)
    (run / "summary.parquet").write_bytes(b"junk")
    rep = recover(run)
    assert not rep.was_incomplete and rep.status is None and rep.data_missing == ""
    assert rep.rows == 12


def test_a_summary_recovered_with_summarize_is_not_redone_by_the_readers(tmp_path):
    run = _killed(tmp_path / "run")
    recover(run, lambda df, prov: ({"hop_count": 1}, pd.DataFrame(_ev_rows(1))))
    later = lambda df, prov: ({"hop_count": 5}, pd.DataFrame(_ev_rows(5)))  # noqa: E731
    assert readers.read_summary(run, later)["hop_count"].tolist() == [1]
    assert readers.read_events(run, later)["hop"].tolist() == [1]


def test_report_of_a_crash_between_summary_and_consolidation_with_a_hole(tmp_path):
    run = _killed(tmp_path / "run")
    pq.write_table(tables.summary_table({"status": "completed", "hop_count": 2}, PROV, {}),
                   run / "summary.parquet")
    (run / "timeseries.parts" / "part-000002.arrow").write_bytes(b"x")
    # the trial's own summary is kept even when summarize is given
    rep = recover(run, lambda df, prov: {"hop_count": 9})
    assert not rep.summary_written and rep.status == "completed"
    assert pq.read_table(run / "summary.parquet").column("hop_count").to_pylist() == [2]
    assert [g.parts for g in rep.gaps] == [("part-000002.arrow",)]
    assert rep.data_missing.startswith("1 unreadable or missing part file(s) "
                                       "(part-000002.arrow): 4 rows")
    assert "; DATA MISSING: 1 unreadable" in str(rep)
    assert rep.warnings == ["1 unreadable part file(s) moved to timeseries.corrupt/"]


def test_recover_report_names_the_folder(tmp_path):
    run = _killed(tmp_path / "run")
    rep = recover(run)
    assert rep.run_dir == run and rep.was_incomplete is True
    again = recover(run)
    assert again.run_dir == run and again.was_incomplete is False


def test_concurrent_recoveries_take_turns(tmp_path):
    import threading
    import time

    run = _killed(tmp_path / "run")
    lock = FileLock(run / ".ramiel_lab.recover.lock")
    assert lock.acquire(blocking=False)  # another recovery is at work
    done = threading.Event()
    th = threading.Thread(target=lambda: (recover(run), done.set()))
    th.start()
    time.sleep(0.2)
    assert not done.is_set() and not (run / "summary.parquet").exists()
    lock.release()
    th.join(10)
    assert done.is_set() and (run / "summary.parquet").exists()


def test_a_folder_killed_before_its_first_part(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "provenance.json").write_text(json.dumps(PROV))  # no config.yaml, no parts
    assert readers.read_timeseries(run).empty
    rep = recover(run)
    assert rep.timeseries_written and rep.rows == 0
    assert pq.read_schema(run / "timeseries.parquet").metadata[b"ramiel_lab.config"] == b""
    assert pq.read_schema(run / "summary.parquet").metadata[b"ramiel_lab.config"] == b""


def test_recovered_summary_without_any_config(tmp_path):
    run = _folder(tmp_path / "run", config=None, parts_config=False, ts=[[0.0, 0.5]])
    recover(run)
    assert pq.read_schema(run / "summary.parquet").metadata[b"ramiel_lab.config"] == b""


def test_provenance_of_a_finished_folder_without_provenance_json(tmp_path):
    run = _killed(tmp_path / "run")
    recover(run)
    (run / "provenance.json").unlink()
    assert readers.read_provenance(run) == PROV  # from timeseries.parquet's metadata


def test_recovered_view_of_a_non_trial_says_so(tmp_path):
    with pytest.raises(NotATrialFolderError, match=r"is not a trial folder \(no provenance.json"):
        readers.recovered_view(tmp_path)


def test_typical_step_ignores_zero_and_negative_steps():
    parts = [_part(1, [0.0, 0.0, 0.0, 0.0, 0.25]), _part(2, [4.0, 4.25]),
             _part(3, [3.0, 2.0, 1.0, 0.0])]
    assert readers._typical_dt(parts) == 0.25
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "Mean of empty slice" from the median
        assert math.isnan(readers._typical_dt([_part(1, [1.0]), _part(2, [2.0, 2.0])]))


def test_more_holes():
    # one dropped row is a hole too
    v = PartsView(good=[_part(1, _t(0, 4), 0, 0.0), _part(2, _t(5, 8), 5, 0.0)])
    (g,) = readers.find_gaps(v)
    assert g.rows == 1 and g.seconds == 0.25
    # rows dropped before the first part, without the trial's first t: rows x step
    v = PartsView(good=[_part(1, _t(2, 6), 2, None)])
    (g,) = readers.find_gaps(v)
    assert g == DataGap((), 2, None, 0.5, 0.5)
    # the part after a missing one is checked too
    v = PartsView(good=[_part(1, _t(0, 4), 0, 0.0), _part(3, _t(8, 10), 8, 0.0),
                        _part(4, _t(12, 14), 12, 0.0)])
    gaps = readers.find_gaps(v)
    assert [(g.parts, g.rows) for g in gaps] == [(("part-000002.arrow",), 4), ((), 2)]
    # a lost file keeps its own name
    v = PartsView(good=[_part(1, _t(0, 4), 0, 0.0), _part(3, _t(8, 10), 8, 0.0)],
                  bad=[Path("part-0000002.arrow")])
    assert readers.find_gaps(v)[0].parts == ("part-0000002.arrow",)


def test_hole_after_a_part_whose_last_time_is_null():
    prev = Part(1, Path("p1"), pa.table({"t": pa.array([0.0, 0.25, 0.5, None], pa.float64())}),
                0, 0.0, 0.5)
    nxt = _part(3, [2.5, 2.75], 10, 0.0)
    (g,) = readers.find_gaps(PartsView(good=[prev, nxt]))
    assert g.rows == 6 and g.t_before is None and g.seconds == 1.5  # 6 rows x 0.25 s


def test_summary_types_do_not_depend_on_the_values(tmp_path):
    """Nulls keep the contract's types: a summary of Nones reads back as one of values."""
    t = tables.summary_table({"status": "fault", "hop_count": None, "data_gap_rows": None,
                              "data_gap_s": None, "data_gap_parts": 0},
                             {"trial_id": "a", "trial": "b", "backend": "c"}, {},
                             extra_schema=contract.GAP_SCHEMA)
    p = tmp_path / "s.parquet"
    pq.write_table(t, p)
    schema = pq.read_schema(p)
    assert [schema.field(c).type for c in SUMMARY_COLUMNS] == [
        contract.SUMMARY_SCHEMA.field(c).type for c in SUMMARY_COLUMNS]
    assert schema.field("data_gap_rows").type == pa.int64()
    df = pd.read_parquet(p)
    assert str(df["hop_count"].dtype) == "Int64" and str(df["seed"].dtype) == "Int64"
    assert str(df["data_gap_rows"].dtype) == "Int64"
    assert df["duration_s"].dtype == np.float64


def test_summary_extra_values_of_numpy_and_datetime_types(tmp_path):
    when = dt.datetime(2026, 12, 16, 9, 30)
    t = tables.summary_table({"status": "fault", "f32": np.float32(1.5), "when": when},
                             PROV, {})
    assert t.schema.field("f32").type == pa.float64()  # numpy scalars become Python values
    assert pa.types.is_timestamp(t.schema.field("when").type)  # the type pandas infers
    assert t.column("when").to_pylist() == [when]


def test_summary_messages_in_full():
    with pytest.raises(ValueError, match=r"^summary is missing required column\(s\) \['trial'\] "
                                         r"\(not in the summary nor in the provenance\)$"):
        tables.summary_table({"status": "fault", "trial_id": "a", "backend": "c"}, {}, {})
    with pytest.raises(ValueError, match=r"^summary column 'data_gap_rows' must be an integer or "
                                         r"None, got 1.5$"):
        tables.summary_table({"status": "fault", "data_gap_rows": 1.5}, PROV, {},
                             extra_schema=contract.GAP_SCHEMA)
    with pytest.raises(ValueError, match=r"^summary column 'data_gap_s' must be a number or "
                                         r"None, got 'x'$"):
        tables.summary_table({"status": "fault", "data_gap_s": "x"}, PROV, {},
                             extra_schema=contract.GAP_SCHEMA)


def test_recover_on_a_truncated_timeseries_is_one_error_naming_it(tmp_path):
    """Issue 16 item 8: a truncated consolidated timeseries.parquet (no parts left) made
    ``recover`` end in a raw ArrowInvalid traceback."""
    from ramiel_lab.errors import RamielError
    from ramiel_lab.results import TrialRecorder, recover

    run = tmp_path / "run"
    with TrialRecorder(run, {"trial_id": "t-1", "trial": "continuous_hop", "backend": "mujoco",
                             "seed": 0}, "seed: 0\n", background=False, fsync=False) as rec:
        rec.log({"t": 0.0, "x": 1.0})
        rec.finish({"status": "completed"})
    final = run / "timeseries.parquet"
    final.write_bytes(final.read_bytes()[:40])
    summary = (run / "summary.parquet").read_bytes()
    with pytest.raises(RamielError) as e:
        recover(run)
    assert e.value.exit_code == 2 and "\n" not in str(e.value)
    assert str(e.value).startswith("timeseries.parquet is unreadable (truncated or corrupt: "
                                   "ArrowInvalid")
    assert "no timeseries.parts/ is left to rebuild it from" in str(e.value)
    assert (run / "summary.parquet").read_bytes() == summary  # what was recorded is kept


def test_the_cli_gets_pyarrows_system_allocator_unless_the_user_chose():
    """ramiel_lab/__init__.py sets ARROW_DEFAULT_MEMORY_POOL=system (issue 15: one trial's
    peak memory 40-55 MB lower). pyarrow fixes its pool when it is imported, so the line
    only works while nothing imports pyarrow before it: the console script's import path
    (ramiel_lab.cli) is checked here, and a user's own choice must win."""
    import os
    import subprocess
    import sys

    code = ("import ramiel_lab.cli, pyarrow, os; "
            "print(pyarrow.default_memory_pool().backend_name, "
            "os.environ['ARROW_DEFAULT_MEMORY_POOL'])")
    env = {k: v for k, v in os.environ.items() if k != "ARROW_DEFAULT_MEMORY_POOL"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120, check=True).stdout.split()
    assert out == ["system", "system"]
    import pyarrow as pa

    other = next((b for b in pa.supported_memory_backends() if b != "system"), None)
    if other is not None:
        env["ARROW_DEFAULT_MEMORY_POOL"] = other
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, timeout=120, check=True).stdout.split()
        assert out == [other, other]
