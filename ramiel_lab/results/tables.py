"""Arrow tables of the contract, built in memory: metadata, summary and events
validation, merging parts.  No file is read or written here."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping
from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa

from . import arrow
from .contract import (
    CONFIG_KEY,
    EVENT_COLUMNS,
    EVENT_SCHEMA,
    FLOAT_SUMMARY,
    FORMAT_KEY,
    FORMAT_VERSION,
    IDENTITY_COLUMNS,
    INT_SUMMARY,
    KIND_KEY,
    META_PREFIX,
    PART_ONLY_KEYS,
    PROVENANCE_KEY,
    REQUIRED_IDENTITY,
    STATUSES,
    STR_SUMMARY,
    SUMMARY_COLUMNS,
    SUMMARY_SCHEMA,
)

if TYPE_CHECKING:
    import pandas as pd

#: events as a single run passes them: equal-length columns by name, in order (numpy
#: arrays or lists), e.g. :func:`ramiel_lab.events.detect_hops` of a column mapping
EventColumns = Mapping[str, Any]


def jsonable(v: Any) -> Any:
    """Make provenance values JSON-friendly (numpy scalars, paths, datetimes...)."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Mapping):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if hasattr(v, "isoformat"):
        return v.isoformat()
    return str(v)


def build_metadata(prov: Mapping[str, Any], config_yaml: str, kind: str) -> dict[str, str]:
    """The ``ramiel_lab.*`` key-value metadata every file of a trial carries."""
    md: dict[str, str] = {}
    for k, v in prov.items():
        md[META_PREFIX + str(k)] = v if isinstance(v, str) else json.dumps(v)
    md[PROVENANCE_KEY] = json.dumps(prov, sort_keys=True)
    md[CONFIG_KEY] = config_yaml
    md[KIND_KEY] = kind
    md[FORMAT_KEY] = FORMAT_VERSION
    return md


def with_kind(md: Mapping[Any, Any], kind: str, **extra: str) -> dict[bytes, bytes]:
    """``md`` as bytes, without per-part keys, marked as ``kind`` (plus ``extra`` keys)."""
    out = {
        (k.encode() if isinstance(k, str) else k): (v.encode() if isinstance(v, str) else v)
        for k, v in md.items()
    }
    for k in PART_ONLY_KEYS:
        out.pop(k.encode(), None)
    out[KIND_KEY.encode()] = kind.encode()
    for k, v in extra.items():
        out[(META_PREFIX + k).encode()] = v.encode()
    return out


# --------------------------------------------------------------------------- summary


def _is_pd_na(v: Any) -> bool:
    """``v is pandas.NA``, without importing pandas (a single run never does)."""
    pd_ = sys.modules.get("pandas")
    return pd_ is not None and v is pd_.NA


def _none_or_str(v: Any) -> str | None:
    if v is None or (isinstance(v, float) and math.isnan(v)) or _is_pd_na(v):
        return None
    return v if isinstance(v, str) else str(v)


def _none_or_int(col: str, v: Any) -> int | None:
    if v is None or _is_pd_na(v) or (isinstance(v, (float, np.floating)) and math.isnan(v)):
        return None
    if isinstance(v, (bool, np.bool_)):
        raise ValueError(f"summary column {col!r} must be an integer or None, got bool {v!r}")
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)) and float(v).is_integer():
        return int(v)
    raise ValueError(f"summary column {col!r} must be an integer or None, got {v!r}")


def _float_or_nan(col: str, v: Any) -> float:
    if v is None or _is_pd_na(v):
        return math.nan
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"summary column {col!r} must be a number or None, got {v!r}")
    return float(v)


def summary_table(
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
    typed = {f.name: f for f in (extra_schema or [])}
    built = _summary_arrow(row, {c: summary[c] for c in extras}, typed)
    if built is None:  # an extra of a kind only pandas types the same: its own path
        built = _summary_pandas(row, {c: summary[c] for c in extras}, typed)
    table, md = built
    md.update(with_kind(metadata, "summary", **(extra_meta or {})))
    return table.replace_schema_metadata(md)


# --------------------------------------------------------------------------- pandas metadata
# The "pandas" schema metadata pyarrow writes for a DataFrame (Table.from_pandas): the
# readers' ``to_pandas()`` needs it to read a nullable int column back as ``Int64``. A
# single run builds its tables without pandas (issue 15: +45 MB and ~0.3 s of imports)
# and writes the same JSON, byte for byte, for the column kinds it builds itself;
# tests/test_tables_arrow.py holds it against ``Table.from_pandas``.

#: (pandas_type, numpy_type) of a column, by what it holds
_PD_INT64_NULLABLE = ("int64", "Int64")
_PD_FLOAT = ("float64", "float64")
_PD_INT = ("int64", "int64")
_PD_BOOL = ("bool", "bool")
_PD_OBJECT_STR = ("unicode", "object")  # object column of str (the contract's strings)
_PD_NONE = ("empty", "object")  # object column of one None: arrow type null
_PD_STR = ("object", "str")  # pandas >= 3's inferred ``str`` column (large_string)


@cache
def _versions() -> tuple[str, str] | None:
    """(pyarrow's, pandas') version strings, without importing pandas; None if pandas is
    not installed or older than 3 (its inferred string dtype differs: its own path)."""
    from importlib import metadata

    try:
        pd_version = metadata.version("pandas")
    except metadata.PackageNotFoundError:
        return None
    major = pd_version.split(".", 1)[0]
    if not major.isdigit() or int(major) < 3:
        return None
    return pa.__version__, pd_version


def _pandas_metadata(fields: list[tuple[str, tuple[str, str]]]) -> dict[bytes, bytes]:
    versions = _versions()
    assert versions is not None
    cols = [{"name": name, "field_name": name, "pandas_type": kind[0],
             "numpy_type": kind[1], "metadata": None} for name, kind in fields]
    md = {"index_columns": [], "column_indexes": [], "columns": cols, "attributes": {},
          "creator": {"library": "pyarrow", "version": versions[0]},
          "pandas_version": versions[1]}
    return {b"pandas": json.dumps(md).encode()}


def _scalar_column(v: Any) -> tuple[pa.Array, tuple[str, str]] | None:
    """A one-row column of ``v`` typed as pandas infers ``[v]``, or None where this does
    not know the answer (the caller takes the pandas path)."""
    if isinstance(v, np.generic):
        v = v.item()
    got: pa.Array | None
    if v is None:
        return arrow.nulls(1), _PD_NONE
    if isinstance(v, bool):
        got, kind = arrow.bool_array([v]), _PD_BOOL
    elif isinstance(v, int):
        got, kind = arrow.int64_array([v]), _PD_INT
    elif isinstance(v, float):
        got, kind = arrow.float64_array([v], nan_is_null=True), _PD_FLOAT
    elif isinstance(v, str):
        got, kind = arrow.string_array([v], large=True), _PD_STR
    else:
        return None
    return None if got is None else (got, kind)


def _summary_arrow(
    row: Mapping[str, Any], extras: Mapping[str, Any], typed: Mapping[str, pa.Field]
) -> tuple[pa.Table, dict[bytes, bytes]] | None:
    """The one-row summary table without pandas, or None (then :func:`_summary_pandas`)."""
    if _versions() is None:
        return None
    arrays: list[pa.Array] = []
    fields: list[pa.Field] = []
    kinds: list[tuple[str, tuple[str, str]]] = []
    for f in SUMMARY_SCHEMA:
        c = f.name
        if c in INT_SUMMARY:
            got, kind = arrow.int64_array([row[c]]), _PD_INT64_NULLABLE
        elif c in STR_SUMMARY:
            got, kind = arrow.string_array([row[c]]), _PD_OBJECT_STR
        else:
            got, kind = arrow.float64_array([row[c]], nan_is_null=True), _PD_FLOAT
        if got is None:
            return None
        arrays.append(got)
        kinds.append((c, kind))
        fields.append(f)
    for c, v in extras.items():
        f = typed.get(c)
        if f is not None and f.type == pa.int64():
            got, kind = arrow.int64_array([_none_or_int(c, v)]), _PD_INT64_NULLABLE
        elif f is not None and f.type == pa.float64():
            got, kind = arrow.float64_array([_float_or_nan(c, v)], nan_is_null=True), _PD_FLOAT
        elif f is not None and (pa.types.is_integer(f.type) or pa.types.is_floating(f.type)):
            return None  # (another width: pandas' conversion)
        else:
            scalar = _scalar_column(v)
            got, kind = (None, _PD_NONE) if scalar is None else scalar
        if got is None:
            return None
        arr = got
        f = pa.field(c, arr.type) if f is None else f
        if not arr.type.equals(f.type):
            return None
        arrays.append(arr)
        fields.append(f)
        kinds.append((c, kind))
    if len({f.name for f in fields}) != len(fields):
        return None  # (a name twice: what pandas makes of it, pandas decides)
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    return table, _pandas_metadata(kinds)


def _summary_pandas(
    row: Mapping[str, Any], extras: Mapping[str, Any], typed: Mapping[str, pa.Field]
) -> tuple[pa.Table, dict[bytes, bytes]]:
    """The one-row summary table through pandas (how every summary was built before
    issue 15; now for the extras :func:`_summary_arrow` does not type)."""
    import pandas as pd

    fixed = {
        c: pd.array([row[c]], dtype="Int64")
        if c in INT_SUMMARY
        else pd.Series([row[c]], dtype=object if c in STR_SUMMARY else "float64")
        for c in SUMMARY_COLUMNS
    }
    df = pd.DataFrame(fixed)
    schema = SUMMARY_SCHEMA
    if extras:
        xcols: dict[str, Any] = {}
        for c, v in extras.items():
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
    return table, dict(table.schema.metadata or {})  # pandas' metadata: the Int64 round trip


# --------------------------------------------------------------------------- events


def events_frame(events: pd.DataFrame | EventColumns | list[dict] | None) -> pd.DataFrame:
    """``events`` as a DataFrame with EVENT_COLUMNS first, typed; raises ValueError."""
    import pandas as pd

    if events is None:
        events = []
    if isinstance(events, Mapping):
        events = {c: list(v) for c, v in events.items()}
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


def _events_arrow(events: EventColumns) -> pa.Table | None:
    """Event columns (numpy arrays, as the hop trials give them) as the events table
    without pandas; None where only pandas types them the same (then its path)."""
    if _versions() is None:
        return None
    cols = {c: np.asarray(v) for c, v in events.items()}
    if not cols:  # no events (a trial without a hop): the same empty, typed table
        cols = {c: np.zeros(0, np.int64 if c == "hop" else float) for c in EVENT_COLUMNS}
    missing = [c for c in EVENT_COLUMNS if c not in cols]
    if missing:
        raise ValueError(f"events are missing column(s) {missing}; required: {EVENT_COLUMNS}")
    n = {len(x) for x in cols.values()}
    if len(n) != 1 or any(x.ndim != 1 for x in cols.values()):
        return None
    arrays: list[pa.Array] = []
    fields: list[pa.Field] = []
    kinds: list[tuple[str, tuple[str, str]]] = []
    for c in EVENT_COLUMNS + [c for c in cols if c not in EVENT_COLUMNS]:
        x = cols[c]
        got: pa.Array | None
        if c == "hop":
            if x.dtype.kind not in "iu":
                return None  # floats with NaN, objects: pandas' Int64 conversion decides
            got, kind = arrow.int64_array(x.tolist()), _PD_INT64_NULLABLE
        elif c in EVENT_COLUMNS or x.dtype.kind == "f":
            if x.dtype.kind not in "fiub":
                return None  # (strings to parse: pd.to_numeric's)
            got, kind = arrow.float64_array(x, nan_is_null=True), _PD_FLOAT
        elif x.dtype == np.int64:
            got, kind = arrow.int64_array(x.tolist()), _PD_INT
        elif x.dtype == np.bool_:
            got, kind = arrow.bool_array(x), _PD_BOOL
        else:
            return None
        if got is None:
            return None
        arr = got
        arrays.append(arr)
        fields.append(pa.field(c, arr.type))
        kinds.append((c, kind))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    return table.replace_schema_metadata(_pandas_metadata(kinds))


def events_table(
    events: pd.DataFrame | EventColumns | list[dict] | None, metadata: Mapping[str, str]
) -> pa.Table:
    """The events.parquet table: EVENT_COLUMNS first (``hop`` nullable int, the rest
    float64), then any extra columns. Column mappings (what a run passes) are built
    with pyarrow alone; a DataFrame or a list of rows through pandas, as before."""
    if events is None or (isinstance(events, list) and not events):
        events = {}  # no events: pyarrow's empty table, not pandas' (a run imports none)
    table = _events_arrow(events) if isinstance(events, Mapping) else None
    if table is None:
        df = events_frame(events)
        extras = [c for c in df.columns if c not in EVENT_COLUMNS]
        schema = EVENT_SCHEMA
        if extras:
            xschema = pa.Schema.from_pandas(df[extras], preserve_index=False)
            schema = pa.schema(list(schema) + [xschema.field(c) for c in extras])
        table = pa.Table.from_pandas(df, schema=schema, preserve_index=False)
    md = dict(table.schema.metadata or {})
    md.update(with_kind(metadata, "events"))
    return table.replace_schema_metadata(md)


def empty_events_frame() -> pd.DataFrame:
    return events_frame([])


# --------------------------------------------------------------------------- timeseries


def _conform(table: pa.Table, schema: pa.Schema) -> pa.Table:
    cols = []
    for f in schema:
        if f.name in table.column_names:
            cols.append(table.column(f.name).cast(f.type))
        else:
            cols.append(pa.nulls(len(table), f.type))
    return pa.Table.from_arrays(cols, schema=schema)


def merge_parts(
    tables: list[pa.Table], metadata: Mapping[Any, Any], fallback_schema: pa.Schema | None
) -> pa.Table:
    """Concatenate part tables (in order) into one timeseries table with ``metadata``."""
    if tables:
        schemas = [t.schema.remove_metadata() for t in tables]
        schema = schemas[0]
        if any(not s.equals(schema) for s in schemas[1:]):
            schema = pa.unify_schemas(schemas)
            tables = [_conform(t, schema) for t in tables]
        else:
            tables = [t.replace_schema_metadata(None) for t in tables]
        merged = pa.concat_tables(tables)
    else:
        schema = (
            fallback_schema.remove_metadata()
            if fallback_schema is not None
            else pa.schema([pa.field("t", pa.float64())])
        )
        merged = schema.empty_table()
    return merged.replace_schema_metadata(with_kind(metadata, "timeseries"))
