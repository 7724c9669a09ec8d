"""Arrow tables of the contract, built in memory: metadata, summary and events
validation, merging parts.  No file is read or written here."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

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


def _none_or_str(v: Any) -> str | None:
    if v is None or (isinstance(v, float) and math.isnan(v)) or v is pd.NA:
        return None
    return v if isinstance(v, str) else str(v)


def _none_or_int(col: str, v: Any) -> int | None:
    if v is None or v is pd.NA or (isinstance(v, (float, np.floating)) and math.isnan(v)):
        return None
    if isinstance(v, (bool, np.bool_)):
        raise ValueError(f"summary column {col!r} must be an integer or None, got bool {v!r}")
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)) and float(v).is_integer():
        return int(v)
    raise ValueError(f"summary column {col!r} must be an integer or None, got {v!r}")


def _float_or_nan(col: str, v: Any) -> float:
    if v is None or v is pd.NA:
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


def events_frame(events: pd.DataFrame | list[dict] | None) -> pd.DataFrame:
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


def events_table(events: pd.DataFrame | list[dict] | None, metadata: Mapping[str, str]) -> pa.Table:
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
