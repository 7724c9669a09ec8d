"""A single run builds summary.parquet and events.parquet with pyarrow alone (issue 15: a
run imports no pandas, +45 MB and ~0.3 s) and writes what the pandas-built tables held:
the same columns, types, values and the same ``pandas`` schema metadata (the readers'
``to_pandas()`` reads ``seed``/``hop_count``/``hop`` back as nullable ``Int64`` from it).

The reference is the pandas code as it was before (main at dc8efdf), copied here verbatim
(``_old_*``) and patched in for one run of the same fixed-seed trial."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ramiel_lab.results import arrow
from ramiel_lab.results import tables as T
from ramiel_lab.results.contract import (
    EVENT_COLUMNS,
    EVENT_SCHEMA,
    FLOAT_SUMMARY,
    GAP_SCHEMA,
    IDENTITY_COLUMNS,
    INT_SUMMARY,
    REQUIRED_IDENTITY,
    STATUSES,
    STR_SUMMARY,
    SUMMARY_COLUMNS,
    SUMMARY_SCHEMA,
)
from ramiel_lab.results.tables import (
    _float_or_nan,
    _none_or_int,
    _none_or_str,
    jsonable,
    with_kind,
)


# --------------------------------------------------------------------------- the old code
def _old_summary_table(
    summary: Mapping[str, Any],
    prov: Mapping[str, Any],
    metadata: Mapping[str, str] | Mapping[bytes, bytes],
    *,
    defaults: Mapping[str, Any] | None = None,
    extra_meta: Mapping[str, str] | None = None,
    extra_schema: pa.Schema | None = None,
) -> pa.Table:
    """Validate one summary mapping and turn it into a one-row Arrow table.

    ``extra_schema`` fixes the types of some extra columns (e.g. the nullable int
    ``data_gap_rows``); other extras get the type pandas infers."""
    summary = dict(summary)
    status = summary.get("status")
    if status not in STATUSES:
        raise ValueError(f"summary status must be one of {STATUSES}, got {status!r}")
    row: dict[str, Any] = {}
    for c in IDENTITY_COLUMNS:
        in_sum, in_prov = c in summary, prov.get(c) is not None
        if (
            in_sum
            and in_prov
            and summary[c] is not None
            and _none_or_str(summary[c]) != _none_or_str(prov[c])
        ):
            raise ValueError(
                f"summary {c}={summary[c]!r} disagrees with the trial's provenance {c}={prov[c]!r}"
            )
        row[c] = summary[c] if in_sum and summary[c] is not None else prov.get(c)
    missing = [c for c in REQUIRED_IDENTITY if _none_or_str(row[c]) in (None, "")]
    if missing:
        raise ValueError(
            f"summary is missing required column(s) {missing} (not in the summary nor in the "
            "provenance)"
        )
    for c in SUMMARY_COLUMNS:
        if c not in row:
            row[c] = summary.get(c, (defaults or {}).get(c))
    for c in STR_SUMMARY:
        row[c] = _none_or_str(row[c])
    for c in INT_SUMMARY:
        row[c] = _none_or_int(c, row[c])
    for c in FLOAT_SUMMARY:
        row[c] = _float_or_nan(c, row[c])

    extras = [c for c in summary if c not in SUMMARY_COLUMNS]
    fixed = {
        c: pd.array([row[c]], dtype="Int64")
        if c in INT_SUMMARY
        else pd.Series([row[c]], dtype=object if c in STR_SUMMARY else "float64")
        for c in SUMMARY_COLUMNS
    }
    df = pd.DataFrame(fixed)
    schema = SUMMARY_SCHEMA
    if extras:
        typed = {f.name: f for f in (extra_schema or [])}
        xcols: dict[str, Any] = {}
        for c in extras:
            v = summary[c]
            f = typed.get(c)
            if f is not None and pa.types.is_integer(f.type):
                xcols[c] = pd.array([_none_or_int(c, v)], dtype="Int64")
            elif f is not None and pa.types.is_floating(f.type):
                xcols[c] = pd.Series([_float_or_nan(c, v)], dtype="float64")
            else:
                xcols[c] = [jsonable(v) if isinstance(v, (Mapping, np.generic)) else v]
        xdf = pd.DataFrame(xcols)
        xschema = pa.Schema.from_pandas(xdf, preserve_index=False)
        df = pd.concat([df, xdf], axis=1)
        schema = pa.schema(list(schema) + [typed.get(c) or xschema.field(c) for c in extras])
    table = pa.Table.from_pandas(df, schema=schema, preserve_index=False)
    md = dict(table.schema.metadata or {})  # keeps pandas' metadata (Int64 round trip)
    md.update(with_kind(metadata, "summary", **(extra_meta or {})))
    return table.replace_schema_metadata(md)


# --------------------------------------------------------------------------- events


def _old_events_frame(events: pd.DataFrame | list[dict] | None) -> pd.DataFrame:
    """``events`` as a DataFrame with EVENT_COLUMNS first, typed; raises ValueError."""
    if events is None:
        events = []
    df = pd.DataFrame(events) if not isinstance(events, pd.DataFrame) else events.copy()
    if len(df.columns) == 0 and len(df) == 0:
        df = pd.DataFrame({c: [] for c in EVENT_COLUMNS})
    missing = [c for c in EVENT_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"events are missing column(s) {missing}; required: {EVENT_COLUMNS}")
    df = df.reset_index(drop=True)
    try:
        df["hop"] = (
            pd.array(df["hop"].tolist(), dtype="Int64") if len(df) else pd.array([], dtype="Int64")
        )
        for c in EVENT_COLUMNS[1:]:
            df[c] = pd.to_numeric(df[c], errors="raise").astype("float64")
    except (TypeError, ValueError) as e:
        raise ValueError(f"events have a non-numeric value in a required column: {e}") from e
    extras = [c for c in df.columns if c not in EVENT_COLUMNS]
    return df[EVENT_COLUMNS + extras]


def _old_events_table(events: pd.DataFrame | list[dict] | None,
                      metadata: Mapping[str, str]) -> pa.Table:
    df = _old_events_frame(events)
    extras = [c for c in df.columns if c not in EVENT_COLUMNS]
    schema = EVENT_SCHEMA
    if extras:
        xschema = pa.Schema.from_pandas(df[extras], preserve_index=False)
        schema = pa.schema(list(schema) + [xschema.field(c) for c in extras])
    table = pa.Table.from_pandas(df, schema=schema, preserve_index=False)
    md = dict(table.schema.metadata or {})
    md.update(with_kind(metadata, "events"))
    return table.replace_schema_metadata(md)


_MEM_COG = ("cog_x", "cog_y", "cog_z", "cog_true_x", "cog_true_y", "cog_true_z")


def _old_timeseries(self) -> pd.DataFrame:  # trials/hop.py's _HopTrial._timeseries
    from ramiel_lab_trials.hop import _MEM_KEYS

    rows = self._mem_rows
    mem = dict(zip(_MEM_KEYS, map(list, zip(*rows, strict=True)), strict=True)) \
        if rows else {}
    if mem and all(x is None for x in mem["foot_contact"]):
        del mem["foot_contact"]  # hardware: no truth
        for k in _MEM_COG[3:]:
            del mem[k]
    ts = pd.DataFrame(mem)
    ts["commanded_cog_height_m"] = self.extra_columns.get("commanded_cog_height_m",
                                                           float("nan"))
    return ts


# --------------------------------------------------------------------------- a real trial


def _run(overrides: list[str], root: Path) -> Path:
    from ramiel_lab.runner import compose_config, run_trial

    cfg = compose_config([*overrides, f"results_dir={root}"])
    return run_trial(cfg, echo=lambda *a: None).run_dir


#: differ between two runs of the same trial: the run's ids, its wall time
VARYING = ("trial_id", "calibration_id", "wall_time_s")


@pytest.mark.parametrize("overrides", [
    # one hop with simulator truth: events with the truth's columns, ~40 summary columns
    ["trial=continuous_hop", "trial.hops=1", "seed=2", "plant=ideal"],
    # stopped in the pretension (the runner's partial summary, from the file): no events
    ["trial=continuous_hop", "seed=1", "trial.max_duration_s=0.05"],
    # stopped by the time limit mid-hop
    ["trial=high_jump", "seed=0", "trial.max_duration_s=2.0"],
])
def test_a_run_writes_the_tables_pandas_built(overrides, tmp_path, monkeypatch):
    from ramiel_lab_trials.hop import _HopTrial

    from ramiel_lab import results
    from ramiel_lab.results import recorder

    new = _run(overrides, tmp_path / "new")
    with monkeypatch.context() as m:  # the old way: DataFrames throughout, pandas' tables
        m.setattr(recorder, "summary_table", _old_summary_table)
        m.setattr(recorder, "events_table", _old_events_table)
        m.setattr(_HopTrial, "_timeseries", _old_timeseries)
        m.setattr(_HopTrial, "summarizes_columns", False)
        old = _run(overrides, tmp_path / "old")
    for name in ("summary.parquet", "events.parquet"):
        a, b = pq.read_table(new / name), pq.read_table(old / name)
        assert a.schema.remove_metadata() == b.schema.remove_metadata(), name
        # pandas' metadata (the Int64 round trip), byte for byte
        assert a.schema.metadata[b"pandas"] == b.schema.metadata[b"pandas"], name
        assert a.schema.metadata[b"ramiel_lab.kind"] == b.schema.metadata[b"ramiel_lab.kind"]
        keep = [c for c in a.column_names if c not in VARYING]
        assert a.select(keep).equals(b.select(keep)), name
    # the same through the project's readers: the dtypes as pandas sees them
    s_new, s_old = results.read_summary(new), results.read_summary(old)
    assert str(s_new["seed"].dtype) == "Int64" and str(s_new["hop_count"].dtype) == "Int64"
    assert len(s_new.columns) > 20
    pd.testing.assert_frame_equal(s_new.drop(columns=list(VARYING)),
                                  s_old.drop(columns=list(VARYING)), check_exact=True)
    e_new, e_old = results.read_events(new), results.read_events(old)
    assert str(e_new["hop"].dtype) == "Int64"
    pd.testing.assert_frame_equal(e_new, e_old, check_exact=True)
    if "trial.hops=1" in overrides:
        assert len(e_new) == 1 and "liftoff_t_true" in e_new
        assert s_new["hop_count"].iloc[0] == 1


# --------------------------------------------------------------------------- by kind of value

PROV = {"trial_id": "t1", "trial": "x", "backend": "mujoco", "seed": 3}
SUMMARIES = [
    {"status": "completed", "hop_count": 3, "s": "a", "none": None, "i": 4, "f": 1.5,
     "b": True, "nan": math.nan, "f32": np.float32(2.5), "i64": np.int64(-3),
     "nb": np.bool_(False), "empty": "", "uni": "héllo ✓"},
    {"status": "fell", "hop_count": None, "duration_s": math.nan, "status_reason": None,
     "seed": 3, "series_id": "s-1", "calibration_id": None},
    {"status": "aborted", "data_gap_rows": None, "data_gap_s": math.nan, "data_gap_parts": 0},
    {"status": "fault", "data_gap_rows": 5, "data_gap_s": 1.0, "data_gap_parts": 2,
     "hop_count": 2.0, "big": 2**62},
    # kinds the arrow path leaves to pandas: the result is still pandas'
    {"status": "completed", "lst": [1, 2], "d": {"a": 1}},
]


@pytest.mark.parametrize("summary", SUMMARIES)
def test_the_summary_table_is_pandas_table(summary):
    got = T.summary_table(summary, PROV, {"k": "v"}, extra_schema=GAP_SCHEMA)
    want = _old_summary_table(summary, PROV, {"k": "v"}, extra_schema=GAP_SCHEMA)
    assert got.equals(want, check_metadata=True), (got.schema, want.schema)
    pd.testing.assert_frame_equal(got.to_pandas(), want.to_pandas())


def test_the_summary_of_a_run_needs_no_pandas_path():
    """The kinds a run's summary holds (str, int, float, bool, None) take the arrow path."""
    row = {c: None for c in SUMMARY_COLUMNS}
    built = T._summary_arrow(row, {k: v for k, v in SUMMARIES[0].items()
                                   if k not in SUMMARY_COLUMNS}, {})
    assert built is not None
    assert T._summary_arrow(row, {"lst": [1]}, {}) is None  # left to pandas


def _events(n: int, truth: bool) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(n)
    ev = {"hop": np.arange(1, n + 1, dtype=np.int64)}
    for c in EVENT_COLUMNS[1:]:
        ev[c] = rng.normal(size=n)
    if n:
        ev["touchdown_t"][-1] = np.nan
    if truth:
        for c in ("liftoff_t_true", "touchdown_t_true", "takeoff_cog_height_true_m"):
            ev[c] = np.where(rng.random(n) < 0.3, np.nan, rng.normal(size=n))
    return ev


@pytest.mark.parametrize("events", [
    _events(3, True), _events(0, True), _events(5, False), _events(0, False), {},
    {**_events(2, False), "ok": np.array([True, False]), "n": np.array([1, 2])},
    {**_events(2, False), "hop": np.array([1.0, np.nan])},  # to pandas: Int64 with NA
    {**_events(1, False), "name": np.array(["a"], object)},  # to pandas
])
def test_the_events_table_is_pandas_table(events):
    got = T.events_table(events, {"k": "v"})
    want = _old_events_table(pd.DataFrame(events) if events else [], {"k": "v"})
    assert got.equals(want, check_metadata=True), (got.schema, want.schema)


@pytest.mark.parametrize("empty", [{}, [], None])
def test_no_events_are_built_without_pandas_and_equal_its_table(empty):
    """A trial without a hop (a stopped calibration, a 0-hop trial) writes an empty events
    table: pyarrow's own (a run imports no pandas), equal to the pandas-built one."""
    assert T._events_arrow({}) is not None
    got = T.events_table(empty, {"k": "v"})
    want = _old_events_table([], {"k": "v"})
    assert got.num_rows == 0
    assert got.equals(want, check_metadata=True), (got.schema, want.schema)


def test_events_columns_missing_a_required_one_are_refused():
    ev = _events(2, False)
    del ev["apex_cog_height_m"]
    with pytest.raises(ValueError, match="missing column"):
        T.events_table(ev, {})


# --------------------------------------------------------------------------- the builders


def _same(got: pa.Array | None, want: pa.Array) -> None:
    assert got is not None
    got.validate(full=True)
    assert got.type == want.type and got.null_count == want.null_count
    assert repr(got.to_pylist()) == repr(want.to_pylist())  # (NaN == NaN here)


def test_the_buffer_builders_make_pa_array():
    x = np.array([1.0, np.nan, -0.0, np.inf])
    _same(arrow.float64_array(x), pa.array(x))
    _same(arrow.float64_array(x, nan_is_null=True), pa.array(x, from_pandas=True))
    _same(arrow.float64_array([]), pa.array([], pa.float64()))
    _same(arrow.int64_array([1, None, -(2**63), 2**63 - 1]),
          pa.array([1, None, -(2**63), 2**63 - 1], pa.int64()))
    flags = [True, None, False] * 7
    _same(arrow.bool_array(flags), pa.array(flags, pa.bool_()))
    _same(arrow.bool_array(np.array([True, False] * 9)), pa.array([True, False] * 9))
    words = ["a", None, "héllo ✓", "", "b" * 300]
    _same(arrow.string_array(words), pa.array(words, pa.string()))
    _same(arrow.string_array(words, large=True), pa.array(words, pa.large_string()))
    _same(arrow.nulls(2), pa.nulls(2))
    # what they do not lay out is left to pa.array (its conversion, its error)
    assert arrow.int64_array([True]) is None and arrow.int64_array([2**63]) is None
    assert arrow.bool_array([1]) is None and arrow.string_array([1]) is None
    assert arrow.string_array(["\ud800"]) is None


def test_to_numpy_reads_what_arrow_holds():
    t = pa.table({"f": pa.array([1.0, None, 3.0]), "b": pa.array([True, False]).take([0, 1, 1]),
                  "bn": pa.array([True, None, False]), "s": pa.array(["x", None, "z"])})
    chunked = pa.concat_tables([t, t.slice(1)])
    f = arrow.to_numpy(chunked.column("f"))
    assert f.dtype == np.float64
    np.testing.assert_array_equal(f, [1.0, np.nan, 3.0, np.nan, 3.0])
    assert arrow.to_numpy(chunked.column("b")).dtype == np.bool_
    assert arrow.to_numpy(chunked.column("bn")).tolist() == [True, None, False, None, False]
    assert arrow.to_numpy(chunked.column("s")).tolist() == ["x", None, "z", None, "z"]
    assert arrow.to_numpy(t.slice(1).column("f")).tolist()[1] == 3.0
