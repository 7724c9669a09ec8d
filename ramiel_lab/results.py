"""The results store of one trial folder (DESIGN.md §4), crash-safe.

Layout of a trial folder ``RUN``::

    RUN/
      config.yaml           resolved config (written when the recorder starts)
      provenance.json       git commit, versions, seed, ids, host, start time (at start)
      summary.parquet       one row (SUMMARY_COLUMNS first, extras after)   -- at finish
      events.parquet        a row per hop (EVENT_COLUMNS first)      -- write_events()
      timeseries.parquet    one row per control tick, flat columns          -- at finish
      timeseries.parts/     while running: part-000001.parquet, part-000002.parquet, ...
      timeseries.corrupt/   only if recovery found an unreadable part (set aside)
      .ramiel_lab.lock      flock held by the live recorder (removed by finish/recover)
      .ramiel_lab.recover.lock   left by recover(); serialises concurrent recoveries

Column types: timeseries ``float64`` for numbers, ``bool`` for flags, ``string`` for
``phase`` and other text (fixed by the first logged row); summary ``seed`` and
``hop_count`` ``int64`` (nullable; pandas reads them as ``Int64``), heights/times
``float64``, ids/status ``string``; a missing summary value is a Parquet null (NaN
in pandas).  events ``hop`` ``int64``, the rest ``float64``.

Every Parquet file (parts too) carries the provenance and the resolved config in its
key-value metadata, keys prefixed ``ramiel_lab.``: ``ramiel_lab.config`` (YAML text),
``ramiel_lab.provenance`` (the whole dict as JSON), one key per provenance field
(``ramiel_lab.git_commit``, ``ramiel_lab.version``, ``ramiel_lab.seed``,
``ramiel_lab.calibration_id``, ``ramiel_lab.trial_id``, ...; strings verbatim, other
values JSON-encoded, so ``None`` is ``null``), plus ``ramiel_lab.kind``
(summary/events/timeseries) and ``ramiel_lab.format_version``.  Plain pyarrow reads it:
``pq.read_schema(path).metadata[b"ramiel_lab.config"]``.

Crash safety
------------
:meth:`TrialRecorder.log` appends to an in-memory buffer; every ``flush_interval_s``
of wall time (checked in ``log``; default 0.5 s, at most 1 s) and every ``flush_rows``
rows the buffer is written as one complete Parquet part file (temp name in the same
directory, fsync, ``os.replace``; by a background writer thread unless
``background=False``), so a trial killed even with SIGKILL leaves all rows up to the
last flush as valid Parquet.  :meth:`TrialRecorder.finish` writes
``summary.parquet`` (atomically), then concatenates the parts into
``timeseries.parquet`` (atomically) and removes the parts folder.

A folder left by a killed or crashed trial is repaired by :func:`recover`
**automatically on next read** (:func:`read_timeseries`, :func:`read_summary`,
:func:`read_events`), **or by ``ramiel-lab recover RUN``**: parts are consolidated
(half-written temp files are ignored and removed, unreadable parts are moved to
``timeseries.corrupt/``) and a ``summary.parquet`` with ``status="fault"`` is written
if there is none.  Recovery is idempotent and refuses to touch a trial that is still
being recorded (:class:`TrialInProgressError`; the readers then return a live,
read-only view instead).
"""

from __future__ import annotations

import contextlib
import json
import math
import operator
import os
import queue
import re
import shutil
import threading
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ramiel_lab.errors import RamielError

try:  # POSIX advisory locks; released by the kernel when the process dies (even SIGKILL)
    import fcntl
except ImportError:  # pragma: no cover - Windows: no liveness detection
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "SUMMARY_COLUMNS",
    "EVENT_COLUMNS",
    "STATUSES",
    "RECOVERED_REASON",
    "META_PREFIX",
    "TrialRecorder",
    "RecoveryReport",
    "TrialInProgressError",
    "NotATrialFolderError",
    "recover",
    "is_incomplete",
    "is_running",
    "read_timeseries",
    "read_summary",
    "read_events",
    "read_provenance",
    "read_file_metadata",
]

_IDENTITY = ("trial_id", "trial", "backend", "seed", "series_id", "calibration_id")
SUMMARY_COLUMNS = [
    *_IDENTITY,
    "status",
    "status_reason",
    "hop_count",
    "commanded_cog_height_m",
    "takeoff_cog_height_m",
    "apex_cog_height_m",
    "cog_jump_height_m",
    "duration_s",
    "wall_time_s",
]  # DESIGN.md §4; extra columns allowed after these
EVENT_COLUMNS = [
    "hop",
    "liftoff_t",
    "touchdown_t",
    "takeoff_cog_height_m",
    "apex_cog_height_m",
    "cog_jump_height_m",
]
STATUSES = ("completed", "fell", "aborted", "fault")

RECOVERED_REASON = (
    "recovered: trial process ended without finishing (killed or crashed); "
    "data up to the last flush"
)

META_PREFIX = "ramiel_lab."
FORMAT_VERSION = "1"

SUMMARY_FILE = "summary.parquet"
EVENTS_FILE = "events.parquet"
TIMESERIES_FILE = "timeseries.parquet"
PARTS_DIR = "timeseries.parts"
CORRUPT_DIR = "timeseries.corrupt"
CONFIG_FILE = "config.yaml"
PROVENANCE_FILE = "provenance.json"
LOCK_FILE = ".ramiel_lab.lock"  # held by the live recorder
RECOVER_LOCK_FILE = ".ramiel_lab.recover.lock"  # serialises concurrent recoveries

_PART_RE = re.compile(r"^part-(\d{6,})\.parquet$")
_TMP_SUFFIX = ".tmp"
# per-part keys that do not belong in the consolidated file
_PART_ONLY_KEYS = (META_PREFIX + "part_index", META_PREFIX + "part_wall_elapsed_s")

_STR_SUMMARY = ("trial_id", "trial", "backend", "series_id", "calibration_id", "status", "status_reason")
_INT_SUMMARY = ("seed", "hop_count")
_FLOAT_SUMMARY = tuple(c for c in SUMMARY_COLUMNS if c not in _STR_SUMMARY and c not in _INT_SUMMARY)
_REQUIRED_IDENTITY = ("trial_id", "trial", "backend")

_SUMMARY_SCHEMA_FIXED = pa.schema(
    [
        pa.field(
            c,
            pa.string() if c in _STR_SUMMARY else pa.int64() if c in _INT_SUMMARY else pa.float64(),
        )
        for c in SUMMARY_COLUMNS
    ]
)
_EVENT_SCHEMA_FIXED = pa.schema(
    [pa.field("hop", pa.int64())] + [pa.field(c, pa.float64()) for c in EVENT_COLUMNS[1:]]
)


class TrialInProgressError(RamielError):
    """The trial folder is still being written by a live recorder."""


class NotATrialFolderError(RamielError, FileNotFoundError):
    """The folder holds no trial (no provenance.json, summary or timeseries)."""

    exit_code = 2  # the user named the wrong folder


# --------------------------------------------------------------------------- helpers


def _jsonable(v: Any) -> Any:
    """Make provenance values JSON-friendly (numpy scalars, paths, datetimes...)."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if hasattr(v, "isoformat"):
        return v.isoformat()
    return str(v)


def _build_metadata(prov: Mapping[str, Any], config_yaml: str, kind: str) -> dict[str, str]:
    md: dict[str, str] = {}
    for k, v in prov.items():
        md[META_PREFIX + str(k)] = v if isinstance(v, str) else json.dumps(v)
    md[META_PREFIX + "provenance"] = json.dumps(prov, sort_keys=True)
    md[META_PREFIX + "config"] = config_yaml
    md[META_PREFIX + "kind"] = kind
    md[META_PREFIX + "format_version"] = FORMAT_VERSION
    return md


def _with_kind(md: Mapping[bytes | str, bytes | str], kind: str, **extra: str) -> dict[bytes, bytes]:
    out = {(k.encode() if isinstance(k, str) else k): (v.encode() if isinstance(v, str) else v) for k, v in md.items()}
    for k in _PART_ONLY_KEYS:
        out.pop(k.encode(), None)
    out[(META_PREFIX + "kind").encode()] = kind.encode()
    for k, v in extra.items():
        out[(META_PREFIX + k).encode()] = v.encode()
    return out


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}{_TMP_SUFFIX}")


def _atomic_write_table(table: pa.Table, path: Path, *, fsync: bool = True) -> None:
    tmp = _tmp_name(path)
    try:
        with open(tmp, "wb") as f:
            pq.write_table(table, f)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    if fsync:
        _fsync_dir(path.parent)


def _atomic_write_text(text: str, path: Path) -> None:
    tmp = _tmp_name(path)
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)


class _FileLock:
    """Non-blocking (or blocking) exclusive flock on a file; no-op without fcntl."""

    def __init__(self, path: Path):
        self.path = path
        self._fh: Any = None

    def acquire(self, *, blocking: bool) -> bool:
        if fcntl is None:  # pragma: no cover
            return True
        fh = open(self.path, "a+b")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            fh.close()
            return False
        except BaseException:
            fh.close()
            raise
        self._fh = fh
        return True

    def write_info(self, text: str) -> None:
        if self._fh is not None:
            with contextlib.suppress(OSError):
                self._fh.seek(0)
                self._fh.truncate()
                self._fh.write(text.encode())
                self._fh.flush()

    def release(self) -> None:
        if self._fh is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._fh.fileno(), fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None


def is_running(run_dir: str | os.PathLike[str]) -> bool:
    """True while a live :class:`TrialRecorder` (any process on this host) holds the folder."""
    if fcntl is None:  # pragma: no cover
        return False
    p = Path(run_dir) / LOCK_FILE
    try:
        fh = open(p, "rb")
    except OSError:
        return False
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:  # pragma: no cover - e.g. filesystem without flock
        return False
    finally:
        fh.close()  # closing drops our shared lock
    return False


# --------------------------------------------------------------------------- tables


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


def _summary_table(
    summary: Mapping[str, Any],
    prov: Mapping[str, Any],
    metadata: Mapping[str, str] | Mapping[bytes, bytes],
    *,
    defaults: Mapping[str, Any] | None = None,
    extra_meta: Mapping[str, str] | None = None,
) -> pa.Table:
    """Validate one summary mapping and turn it into a one-row Arrow table."""
    summary = dict(summary)
    status = summary.get("status")
    if status not in STATUSES:
        raise ValueError(f"summary status must be one of {STATUSES}, got {status!r}")
    row: dict[str, Any] = {}
    for c in _IDENTITY:
        in_sum, in_prov = c in summary, prov.get(c) is not None
        if in_sum and in_prov and summary[c] is not None and _none_or_str(summary[c]) != _none_or_str(prov[c]):
            raise ValueError(
                f"summary {c}={summary[c]!r} disagrees with the trial's provenance {c}={prov[c]!r}"
            )
        row[c] = summary[c] if in_sum and summary[c] is not None else prov.get(c)
    missing = [c for c in _REQUIRED_IDENTITY if _none_or_str(row[c]) in (None, "")]
    if missing:
        raise ValueError(f"summary is missing required column(s) {missing} (not in the summary nor in the provenance)")
    for c in SUMMARY_COLUMNS:
        if c not in row:
            row[c] = summary.get(c, (defaults or {}).get(c))
    for c in _STR_SUMMARY:
        row[c] = _none_or_str(row[c])
    for c in _INT_SUMMARY:
        row[c] = _none_or_int(c, row[c])
    for c in _FLOAT_SUMMARY:
        row[c] = _float_or_nan(c, row[c])

    extras = [c for c in summary if c not in SUMMARY_COLUMNS]
    fixed = {
        c: pd.array([row[c]], dtype="Int64") if c in _INT_SUMMARY else pd.Series([row[c]], dtype=object if c in _STR_SUMMARY else "float64")
        for c in SUMMARY_COLUMNS
    }
    df = pd.DataFrame(fixed)
    schema = _SUMMARY_SCHEMA_FIXED
    if extras:
        xdf = pd.DataFrame({c: [_jsonable(summary[c]) if isinstance(summary[c], (Mapping, np.generic)) else summary[c]] for c in extras})
        xschema = pa.Schema.from_pandas(xdf, preserve_index=False)
        df = pd.concat([df, xdf], axis=1)
        schema = pa.schema(list(schema) + [xschema.field(c) for c in extras])
    table = pa.Table.from_pandas(df, schema=schema, preserve_index=False)
    md = dict(table.schema.metadata or {})  # keeps pandas' metadata (Int64 round trip)
    md.update(_with_kind(metadata, "summary", **(extra_meta or {})))
    return table.replace_schema_metadata(md)


def _events_frame(events: pd.DataFrame | list[dict] | None) -> pd.DataFrame:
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
        df["hop"] = pd.array(df["hop"].tolist(), dtype="Int64") if len(df) else pd.array([], dtype="Int64")
        for c in EVENT_COLUMNS[1:]:
            df[c] = pd.to_numeric(df[c], errors="raise").astype("float64")
    except (TypeError, ValueError) as e:
        raise ValueError(f"events have a non-numeric value in a required column: {e}") from e
    extras = [c for c in df.columns if c not in EVENT_COLUMNS]
    return df[EVENT_COLUMNS + extras]


def _events_table(events: pd.DataFrame | list[dict] | None, metadata: Mapping[str, str]) -> pa.Table:
    df = _events_frame(events)
    extras = [c for c in df.columns if c not in EVENT_COLUMNS]
    schema = _EVENT_SCHEMA_FIXED
    if extras:
        xschema = pa.Schema.from_pandas(df[extras], preserve_index=False)
        schema = pa.schema(list(schema) + [xschema.field(c) for c in extras])
    table = pa.Table.from_pandas(df, schema=schema, preserve_index=False)
    md = dict(table.schema.metadata or {})
    md.update(_with_kind(metadata, "events"))
    return table.replace_schema_metadata(md)


def _empty_events_frame() -> pd.DataFrame:
    return _events_frame([])


# --------------------------------------------------------------------------- recorder

_KIND_FLOAT, _KIND_BOOL, _KIND_STR = "f", "b", "s"


def _kind_of(name: str, v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return _KIND_BOOL
    if v is None or isinstance(v, (int, float, np.integer, np.floating)):
        return _KIND_FLOAT
    if isinstance(v, str):
        return _KIND_STR
    raise TypeError(f"timeseries column {name!r}: value {v!r} of type {type(v).__name__} is not a float, int, bool or str")


class TrialRecorder:
    """Writes one trial folder while the trial runs (see the module docstring).

    ``log(row)`` is the 1 kHz hot path: one ``itemgetter`` call and one list append
    (~1.3 µs for 80 float columns).  The column set and each column's type are fixed
    by the first row: bool -> ``bool``, str -> ``string``, any other number
    (int/float/numpy, or None) -> ``float64``.  Values are converted when a batch is
    written; a value that does not fit its column's type raises ``ValueError``
    naming the column (from the next ``log``/``flush``/``finish`` when written in
    the background) and that batch is dropped.

    Flushing: every ``flush_interval_s`` of wall time (checked on each ``log`` call)
    and every ``flush_rows`` rows the buffer is handed over as one part file.  With
    ``background=True`` (default) a writer thread converts and writes it, so the
    control loop does not pay the ~5-20 ms Parquet encode + fsync; with
    ``background=False`` the part is written inside ``log()``.  An explicit
    :meth:`flush` is always synchronous: when it returns, every row logged so far is
    on disk (``rows_flushed == rows_logged``).  A caller that stops logging for a
    while (waiting on hardware) can call :meth:`flush` itself.

    Use as a context manager; leaving it without :meth:`finish` (exception, Ctrl-C)
    flushes what is buffered and leaves the parts for :func:`recover`.
    """

    def __init__(
        self,
        run_dir: Path,
        provenance: dict[str, Any],
        config_yaml: str,
        *,
        flush_interval_s: float = 0.5,
        flush_rows: int = 2000,
        background: bool = True,
        fsync: bool = True,
    ):
        if not (0 < flush_interval_s <= 1.0):
            raise ValueError(f"flush_interval_s must be in (0, 1] s, got {flush_interval_s!r}")
        if int(flush_rows) < 1:
            raise ValueError(f"flush_rows must be >= 1, got {flush_rows!r}")
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        existing = [n for n in (SUMMARY_FILE, TIMESERIES_FILE, PARTS_DIR, PROVENANCE_FILE) if (self.run_dir / n).exists()]
        if existing:
            raise FileExistsError(f"{self.run_dir} already holds a trial ({', '.join(existing)}); refusing to overwrite")
        self._lock = _FileLock(self.run_dir / LOCK_FILE)
        if not self._lock.acquire(blocking=False):
            raise TrialInProgressError(f"{self.run_dir} is already being recorded by another process")
        self._lock.write_info(f"pid={os.getpid()}\n")

        self.provenance: dict[str, Any] = _jsonable(dict(provenance))
        self.config_yaml = str(config_yaml)
        self._flush_interval = float(flush_interval_s)
        self._flush_rows = int(flush_rows)
        self._fsync = fsync
        self._metadata = _build_metadata(self.provenance, self.config_yaml, "timeseries")
        try:
            _atomic_write_text(self.config_yaml, self.run_dir / CONFIG_FILE)
            _atomic_write_text(json.dumps(self.provenance, indent=2, sort_keys=True) + "\n", self.run_dir / PROVENANCE_FILE)
        except BaseException:
            self._lock.release()
            raise

        self._parts_dir = self.run_dir / PARTS_DIR
        self._columns: tuple[str, ...] | None = None
        self._kinds: tuple[str, ...] = ()
        self._schema: pa.Schema | None = None
        self._getter: Callable[[Any], tuple] | None = None
        self._t_index: int | None = None
        self._ncols = 0
        self._rows: list[tuple] = []
        self._n_logged = 0
        self._n_flushed = 0  # rows durably on disk (updated by the writer)
        self._parts = 0  # part indices handed out
        self._last_t: float | None = None
        self._t0_wall = time.monotonic()
        self._next_flush = self._t0_wall + self._flush_interval
        self._closed = False
        self._finished = False
        self._background = bool(background)
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    # -- hot path -------------------------------------------------------------------

    def log(self, row: Mapping[str, float | int | bool | str]) -> None:
        """Append one control tick.  Cheap; may hand a batch to the writer (see class doc)."""
        getter = self._getter
        if getter is None:
            self._first_row(row)
            getter = self._getter
        try:
            vals = getter(row)
        except KeyError:
            self._raise_mismatch(row)
        if len(row) != self._ncols:
            self._raise_mismatch(row)
        rows = self._rows
        rows.append(vals)
        self._n_logged += 1
        if len(rows) >= self._flush_rows or time.monotonic() >= self._next_flush:
            if self._background:
                self._submit()
            else:
                self.flush()

    def _first_row(self, row: Mapping[str, Any]) -> None:
        if self._closed:
            raise RuntimeError("TrialRecorder is closed")
        if not row:
            raise ValueError("the first timeseries row has no columns")
        cols = tuple(str(k) for k in row.keys())
        if len(set(cols)) != len(cols):
            raise ValueError("duplicate column names in the first timeseries row")
        self._kinds = tuple(_kind_of(c, row[c]) for c in cols)
        self._columns = cols
        self._ncols = len(cols)
        if len(cols) == 1:
            k0 = cols[0]
            self._getter = lambda r: (r[k0],)
        else:
            self._getter = operator.itemgetter(*cols)
        types = {_KIND_FLOAT: pa.float64(), _KIND_BOOL: pa.bool_(), _KIND_STR: pa.string()}
        self._schema = pa.schema([pa.field(c, types[k]) for c, k in zip(cols, self._kinds)])
        self._t_index = cols.index("t") if "t" in cols else None
        # Pay the one-off costs (Parquet writer set-up, thread start) before the loop
        # is up to speed rather than in the middle of it.
        with contextlib.suppress(Exception):
            warm = self._batch_table([self._getter(row)])
            pq.write_table(warm, pa.BufferOutputStream())
        if self._background:
            self._start_writer()

    def _raise_mismatch(self, row: Mapping[str, Any]) -> None:
        if self._closed:
            raise RuntimeError("TrialRecorder is closed")
        cols = set(self._columns or ())
        keys = set(row.keys())
        missing = sorted(cols - keys)
        extra = sorted(map(str, keys - cols))
        parts = []
        if missing:
            parts.append(f"missing {missing}")
        if extra:
            parts.append(f"unexpected {extra}")
        raise ValueError(
            "timeseries row does not match the columns fixed by the first row: " + "; ".join(parts or ["?"])
        )

    # -- flushing -------------------------------------------------------------------

    def _batch_table(self, rows: list[tuple]) -> pa.Table:
        assert self._schema is not None and self._columns is not None
        arrays = []
        for name, kind, col in zip(self._columns, self._kinds, zip(*rows)):
            try:
                if kind == _KIND_FLOAT:
                    arrays.append(pa.array(np.array(col, dtype=np.float64)))
                elif kind == _KIND_BOOL:
                    arrays.append(pa.array(col, type=pa.bool_()))
                else:
                    arrays.append(pa.array(col, type=pa.string()))
            except (TypeError, ValueError, pa.ArrowException) as e:
                raise ValueError(f"timeseries column {name!r} ({self._schema.field(name).type}): bad value ({e})") from e
        return pa.Table.from_arrays(arrays, schema=self._schema)

    def _take_batch(self) -> tuple[int, list[tuple], float] | None:
        """Detach the buffer as the next part: (part index, rows, wall elapsed) or None."""
        now = time.monotonic()
        self._next_flush = now + self._flush_interval
        rows = self._rows
        if not rows:
            return None
        self._rows = []  # a bad batch is dropped rather than failing every later flush
        self._parts += 1
        return self._parts, rows, now - self._t0_wall

    def _write_part(self, index: int, rows: list[tuple], elapsed: float) -> None:
        table = self._batch_table(rows)
        md = dict(self._metadata)
        md[META_PREFIX + "part_index"] = str(index)
        md[META_PREFIX + "part_wall_elapsed_s"] = repr(elapsed)
        self._parts_dir.mkdir(exist_ok=True)
        _atomic_write_table(
            table.replace_schema_metadata(md),
            self._parts_dir / f"part-{index:06d}.parquet",
            fsync=self._fsync,
        )
        if self._t_index is not None:
            with contextlib.suppress(TypeError, ValueError):
                self._last_t = float(rows[-1][self._t_index])
        self._n_flushed += len(rows)

    def _raise_writer_error(self) -> None:
        err, self._error = self._error, None
        if err is not None:
            raise err

    def _submit(self) -> None:
        """Hand the buffer to the background writer (starting it on first use)."""
        self._raise_writer_error()
        batch = self._take_batch()
        if batch is None:
            return
        if self._thread is None:
            self._start_writer()
        assert self._queue is not None
        self._queue.put(batch)

    def _start_writer(self) -> None:
        self._queue = queue.Queue(maxsize=8)  # back-pressure if the disk cannot keep up
        self._thread = threading.Thread(
            target=self._writer_loop, name=f"ramiel-lab-writer:{self.run_dir.name}", daemon=True
        )
        self._thread.start()

    def _writer_loop(self) -> None:
        q = self._queue
        assert q is not None
        while True:
            item = q.get()
            try:
                if item is None:
                    return
                try:
                    self._write_part(*item)
                except BaseException as e:  # surfaced on the caller's thread
                    if self._error is None:
                        self._error = e
            finally:
                q.task_done()

    def _stop_writer(self) -> None:
        if self._thread is not None:
            assert self._queue is not None
            self._queue.put(None)
            self._thread.join()
            self._thread = None
            self._queue = None

    def flush(self) -> None:
        """Write everything logged so far to disk (synchronous, atomic part files).

        Raises a conversion error of an earlier background batch, if any.
        """
        if self._queue is not None:
            self._queue.join()
        self._raise_writer_error()
        batch = self._take_batch()
        if batch is not None:
            self._write_part(*batch)

    # -- other files ----------------------------------------------------------------

    def write_events(self, events: pd.DataFrame | list[dict]) -> None:
        """(Re)write ``events.parquet`` (atomic).  Must hold EVENT_COLUMNS; may be empty.

        Can be called again as hops happen (it rewrites the whole small file), so
        the events up to the last call survive a crash.
        """
        self._check_open()
        table = _events_table(events, _build_metadata(self.provenance, self.config_yaml, "events"))
        _atomic_write_table(table, self.run_dir / EVENTS_FILE, fsync=self._fsync)

    def finish(self, summary: Mapping[str, Any]) -> Path:
        """Write summary.parquet and the consolidated timeseries.parquet; return run_dir.

        ``summary`` must have ``status`` (one of STATUSES).  The identity columns
        (trial_id, trial, backend, seed, series_id, calibration_id) default to the
        provenance's values (and must agree with them; trial_id, trial and backend
        must be known); ``status_reason`` and the other missing SUMMARY_COLUMNS
        become null/NaN, except ``duration_s`` (defaults to the last logged ``t``)
        and ``wall_time_s`` (defaults to the wall time since the recorder started).
        Extra keys become extra columns after SUMMARY_COLUMNS.  A summary that does
        not validate raises ``ValueError`` with nothing written and the recorder
        still open.
        """
        self._check_open()
        wall = time.monotonic() - self._t0_wall
        md = _build_metadata(self.provenance, self.config_yaml, "summary")
        self.flush()  # after this, _last_t is the last logged t
        defaults = {"duration_s": self._last_t, "wall_time_s": wall}
        table = _summary_table(summary, self.provenance, md, defaults=defaults)
        self._stop_writer()
        # order matters for crash safety: the summary (the real status) first, then the
        # timeseries; a crash in between is repaired by recover() without losing either.
        _atomic_write_table(table, self.run_dir / SUMMARY_FILE, fsync=self._fsync)
        _consolidate_timeseries(self.run_dir, self._metadata, schema=self._schema, fsync=self._fsync)
        self._finished = True
        with contextlib.suppress(OSError):  # a finished folder needs no liveness marker
            (self.run_dir / LOCK_FILE).unlink()
        self._release()
        return self.run_dir

    # -- lifecycle ------------------------------------------------------------------

    @property
    def rows_logged(self) -> int:
        """Rows passed to :meth:`log` so far."""
        return self._n_logged

    @property
    def rows_flushed(self) -> int:
        """Rows durably written to part files so far (what survives a SIGKILL now)."""
        return self._n_flushed

    @property
    def parts_written(self) -> int:
        """Part files handed out so far (written or queued)."""
        return self._parts

    @property
    def finished(self) -> bool:
        return self._finished

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("TrialRecorder is closed")

    def _release(self) -> None:
        self._closed = True
        self._getter = None  # log() after close goes to _first_row, which raises
        try:
            self._stop_writer()
        finally:
            self._lock.release()

    def close(self) -> None:
        """Flush what is buffered and release the folder; without finish() the parts stay for recover()."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._release()

    def __enter__(self) -> TrialRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._closed:
            return
        if exc_type is None:
            self.close()
            return
        try:
            self.flush()
        except Exception as e:  # do not hide the original exception
            warnings.warn(f"TrialRecorder: final flush failed while handling {exc_type.__name__}: {e}", stacklevel=2)
        finally:
            self._release()


# --------------------------------------------------------------------------- consolidation


def _list_parts(parts_dir: Path) -> list[Path]:
    if not parts_dir.is_dir():
        return []
    found = []
    for p in parts_dir.iterdir():
        m = _PART_RE.match(p.name)
        if m and p.is_file():
            found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found)]


def _temp_files(run_dir: Path) -> list[Path]:
    out = []
    for d in (run_dir, run_dir / PARTS_DIR):
        if d.is_dir():
            out += [p for p in d.iterdir() if p.name.endswith(_TMP_SUFFIX) and p.name.startswith(".")]
    return out


def _read_parts(parts_dir: Path) -> tuple[list[tuple[Path, pa.Table]], list[Path]]:
    good, bad = [], []
    for p in _list_parts(parts_dir):
        try:
            good.append((p, pq.read_table(p)))
        except Exception:  # noqa: BLE001 - anything unreadable is "corrupt"
            bad.append(p)
    return good, bad


def _conform(table: pa.Table, schema: pa.Schema) -> pa.Table:
    cols = []
    for f in schema:
        if f.name in table.column_names:
            cols.append(table.column(f.name).cast(f.type))
        else:
            cols.append(pa.nulls(len(table), f.type))
    return pa.Table.from_arrays(cols, schema=schema)


def _merge_parts(tables: list[pa.Table], metadata: Mapping[Any, Any], fallback_schema: pa.Schema | None) -> pa.Table:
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
        schema = fallback_schema.remove_metadata() if fallback_schema is not None else pa.schema([pa.field("t", pa.float64())])
        merged = schema.empty_table()
    return merged.replace_schema_metadata(_with_kind(metadata, "timeseries"))


def _consolidate_timeseries(
    run_dir: Path,
    metadata: Mapping[Any, Any] | None,
    *,
    schema: pa.Schema | None = None,
    fsync: bool = True,
) -> tuple[int, int, list[Path], bool]:
    """Parts -> timeseries.parquet (atomic), then remove the parts.

    Returns (parts merged, rows in timeseries.parquet, unreadable parts, wrote it)."""
    parts_dir = run_dir / PARTS_DIR
    final = run_dir / TIMESERIES_FILE
    good, bad = _read_parts(parts_dir)
    n_part_rows = sum(t.num_rows for _, t in good)
    if final.exists() and good:
        # a previous consolidation finished writing but died before removing the parts
        try:
            if pq.ParquetFile(final).metadata.num_rows >= n_part_rows:
                good = []
        except Exception:  # noqa: BLE001 - unreadable final: rebuild it from the parts
            pass
    n_rows = None
    wrote = False
    if good or not final.exists():
        if metadata is None:
            metadata = dict(good[0][1].schema.metadata or {}) if good else _metadata_from_folder(run_dir)
        table = _merge_parts([t for _, t in good], metadata, schema)
        _atomic_write_table(table, final, fsync=fsync)
        n_rows = table.num_rows
        wrote = True
    if bad:
        corrupt = run_dir / CORRUPT_DIR
        corrupt.mkdir(exist_ok=True)
        for p in bad:
            os.replace(p, corrupt / p.name)
    if parts_dir.exists():
        shutil.rmtree(parts_dir)
    if n_rows is None:
        n_rows = pq.ParquetFile(final).metadata.num_rows
    return len(good), n_rows, bad, wrote


def _metadata_from_folder(run_dir: Path) -> dict[str, str]:
    prov = _load_provenance(run_dir) or {}
    cfg = run_dir / CONFIG_FILE
    config_yaml = cfg.read_text(encoding="utf-8") if cfg.is_file() else ""
    return _build_metadata(prov, config_yaml, "timeseries")


def _load_provenance(run_dir: Path) -> dict[str, Any] | None:
    p = run_dir / PROVENANCE_FILE
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        pass
    # fall back on any Parquet file of the folder (they all carry it)
    candidates = [run_dir / TIMESERIES_FILE, run_dir / SUMMARY_FILE, run_dir / EVENTS_FILE] + _list_parts(run_dir / PARTS_DIR)
    for c in candidates:
        try:
            md = pq.read_schema(c).metadata or {}
            return json.loads(md[(META_PREFIX + "provenance").encode()])
        except Exception:  # noqa: BLE001
            continue
    return None


# --------------------------------------------------------------------------- recovery


@dataclass
class RecoveryReport:
    """What :func:`recover` found and did."""

    run_dir: Path
    was_incomplete: bool
    parts_merged: int = 0
    rows: int = 0
    timeseries_written: bool = False
    summary_written: bool = False
    status: str | None = None
    bad_parts: list[Path] = field(default_factory=list)
    temp_files_removed: list[Path] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def __str__(self) -> str:  # one line (plus warnings); callers prefix the folder
        if not self.was_incomplete and not self.summary_written:
            return f"complete, nothing to recover (status {self.status}, {self.rows} rows)"
        bits = [f"recovered {self.rows} timeseries rows from {self.parts_merged} part(s)"]
        if self.summary_written:
            bits.append(f"wrote summary (status {self.status})")
        if self.temp_files_removed:
            bits.append(f"removed {len(self.temp_files_removed)} half-written temp file(s)")
        if self.bad_parts:
            bits.append(f"moved {len(self.bad_parts)} unreadable part(s) to {CORRUPT_DIR}/")
        return "; ".join(bits) + "".join(f"\n  warning: {w}" for w in self.warnings)


def _is_trial_dir(run_dir: Path) -> bool:
    return any((run_dir / n).exists() for n in (PROVENANCE_FILE, CONFIG_FILE, SUMMARY_FILE, TIMESERIES_FILE, PARTS_DIR))


def is_incomplete(run_dir: str | os.PathLike[str]) -> bool:
    """True if the folder is not a finished trial: no summary, no timeseries, or parts left over.

    Also True while the trial is still running (see :func:`is_running`).
    """
    d = Path(run_dir)
    if not _is_trial_dir(d):
        return False
    return (
        not (d / SUMMARY_FILE).is_file()
        or not (d / TIMESERIES_FILE).is_file()
        or (d / PARTS_DIR).exists()
        or bool(_temp_files(d))
    )


def _last_t(table: pa.Table) -> float:
    if "t" not in table.column_names or table.num_rows == 0:
        return math.nan
    t = table.column("t").to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
    return float(t[-1])


def _part_wall_elapsed(run_dir: Path) -> float:
    """wall_time_s at the last flush, from the last part's metadata (before consolidation)."""
    parts = _list_parts(run_dir / PARTS_DIR)
    for p in reversed(parts):
        try:
            md = pq.read_schema(p).metadata or {}
            return float(md[(META_PREFIX + "part_wall_elapsed_s").encode()])
        except Exception:  # noqa: BLE001
            continue
    return math.nan


def _fault_summary_table(
    run_dir: Path,
    ts: pa.Table,
    prov: dict[str, Any],
    summarize: Callable[[pd.DataFrame, dict], Mapping[str, Any]] | None,
    wall_time_s: float,
    report_warnings: list[str],
) -> pa.Table:
    summary: dict[str, Any] = {c: prov.get(c) for c in _IDENTITY}
    summary.update(status="fault", status_reason=RECOVERED_REASON, duration_s=_last_t(ts), wall_time_s=wall_time_s)
    extra_meta = {"recovered": "true"}
    if summarize is not None:
        try:
            got = dict(summarize(ts.to_pandas(), dict(prov)) or {})
        except Exception as e:  # noqa: BLE001 - recovery must not fail on an analysis bug
            msg = f"summarize() failed: {type(e).__name__}: {e}"
            report_warnings.append(msg)
            summary["status_reason"] = f"{RECOVERED_REASON} ({msg})"
        else:
            summary.update(got)
            extra_meta["summarized"] = "true"
    cfg = run_dir / CONFIG_FILE
    config_yaml = cfg.read_text(encoding="utf-8") if cfg.is_file() else ""
    if not config_yaml:
        config_yaml = (ts.schema.metadata or {}).get((META_PREFIX + "config").encode(), b"").decode()
    md = _build_metadata(prov, config_yaml, "summary")
    return _summary_table(summary, prov, md, extra_meta=extra_meta)


def _summary_is_recovered(path: Path) -> tuple[bool, bool]:
    try:
        md = pq.read_schema(path).metadata or {}
    except Exception:  # noqa: BLE001
        return False, False
    return (
        md.get((META_PREFIX + "recovered").encode()) == b"true",
        md.get((META_PREFIX + "summarized").encode()) == b"true",
    )


def recover(
    run_dir: str | os.PathLike[str],
    summarize: Callable[[pd.DataFrame, dict], Mapping[str, Any]] | None = None,
) -> RecoveryReport:
    """Repair a folder left by a killed/crashed trial; harmless on a complete one.

    - half-written temp files (``.*.tmp``) are removed, never read;
    - ``timeseries.parts/part-*.parquet`` are concatenated into ``timeseries.parquet``
      (atomic) and the parts folder removed; unreadable parts go to ``timeseries.corrupt/``;
    - without ``summary.parquet``, one is written with ``status="fault"``,
      ``status_reason=RECOVERED_REASON``, ``duration_s`` = the last ``t``,
      ``wall_time_s`` = wall time at the last flush, identity columns from the
      provenance and every other column null/NaN.  If ``summarize(timeseries_df,
      provenance) -> dict`` is given, its fields are merged in (status stays
      ``fault`` unless it supplies one).  A summary written by an earlier recovery
      *without* ``summarize`` is redone when ``summarize`` is given.

    Raises :class:`TrialInProgressError` if a live recorder holds the folder,
    :class:`NotATrialFolderError` (a ``FileNotFoundError``) if it is not a trial folder.
    """
    d = Path(run_dir)
    if not d.is_dir() or not _is_trial_dir(d):
        raise NotATrialFolderError(f"{d} is not a trial folder (no {PROVENANCE_FILE}, {SUMMARY_FILE} or timeseries)")
    if is_running(d):
        raise TrialInProgressError(f"{d} is still being recorded (a live process holds {LOCK_FILE})")
    summary_path = d / SUMMARY_FILE
    if not is_incomplete(d) and not (summarize is not None and _summary_is_recovered(summary_path) == (True, False)):
        # complete: touch nothing (works on a read-only copy, too)
        report = RecoveryReport(run_dir=d, was_incomplete=False, rows=pq.ParquetFile(d / TIMESERIES_FILE).metadata.num_rows)
        with contextlib.suppress(Exception):
            report.status = pq.read_table(summary_path, columns=["status"]).column(0)[0].as_py()
        return report
    rlock = _FileLock(d / RECOVER_LOCK_FILE)
    rlock.acquire(blocking=True)
    try:
        if is_running(d):  # pragma: no cover - raced with a recorder start
            raise TrialInProgressError(f"{d} is still being recorded")
        report = RecoveryReport(run_dir=d, was_incomplete=is_incomplete(d))
        for p in _temp_files(d):
            with contextlib.suppress(OSError):
                p.unlink()
                report.temp_files_removed.append(p)

        wall = _part_wall_elapsed(d)  # read before the parts are consolidated away
        if (d / PARTS_DIR).exists() or not (d / TIMESERIES_FILE).exists():
            n_parts, rows, bad, wrote = _consolidate_timeseries(d, None)
            report.parts_merged, report.rows, report.bad_parts = n_parts, rows, bad
            report.timeseries_written = wrote
            if bad:
                report.warnings.append(f"{len(bad)} unreadable part file(s) moved to {CORRUPT_DIR}/")
        ts = pq.read_table(d / TIMESERIES_FILE)
        report.rows = ts.num_rows

        recovered, summarized = _summary_is_recovered(summary_path) if summary_path.exists() else (False, False)
        if not summary_path.exists() or (summarize is not None and recovered and not summarized):
            prov = _load_provenance(d) or {}
            if recovered and math.isnan(wall):
                with contextlib.suppress(Exception):
                    wall = float(pq.read_table(summary_path, columns=["wall_time_s"]).column(0)[0].as_py())
            table = _fault_summary_table(d, ts, prov, summarize, wall, report.warnings)
            _atomic_write_table(table, summary_path)
            report.summary_written = True
        with contextlib.suppress(Exception):
            report.status = pq.read_table(summary_path, columns=["status"]).column(0)[0].as_py()
        with contextlib.suppress(OSError):  # stale marker of the dead recorder
            (d / LOCK_FILE).unlink()
        return report
    finally:
        rlock.release()


# --------------------------------------------------------------------------- readers


def _auto_recover(d: Path) -> bool:
    """Recover if needed; False if the trial is live (caller gives a read-only view)."""
    if not is_incomplete(d):
        return True
    if is_running(d):
        return False
    recover(d)
    return True


def read_timeseries(run_dir: str | os.PathLike[str], columns: list[str] | None = None) -> pd.DataFrame:
    """The timeseries as a DataFrame.  A crashed folder is recovered first; for a
    trial that is still running, the rows flushed so far (read-only view)."""
    d = Path(run_dir)
    if not _auto_recover(d):
        good, _ = _read_parts(d / PARTS_DIR)
        table = _merge_parts([t for _, t in good], {}, None)
        return table.select(columns).to_pandas() if columns else table.to_pandas()
    return pq.read_table(d / TIMESERIES_FILE, columns=columns).to_pandas()


def read_summary(run_dir: str | os.PathLike[str]) -> pd.DataFrame:
    """The one-row summary DataFrame (a crashed folder is recovered first).

    Raises :class:`TrialInProgressError` while the trial is still running.
    """
    d = Path(run_dir)
    if not _auto_recover(d):
        raise TrialInProgressError(f"{d} is still running; it has no summary yet")
    return pq.read_table(d / SUMMARY_FILE).to_pandas()


def read_events(run_dir: str | os.PathLike[str]) -> pd.DataFrame:
    """The events DataFrame; empty (EVENT_COLUMNS, typed) if the trial wrote none."""
    d = Path(run_dir)
    _auto_recover(d)
    p = d / EVENTS_FILE
    if not p.is_file():
        return _empty_events_frame()
    return pq.read_table(p).to_pandas()


def read_provenance(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """provenance.json (or, failing that, the provenance carried by the Parquet files)."""
    prov = _load_provenance(Path(run_dir))
    if prov is None:
        raise FileNotFoundError(f"no provenance found in {run_dir}")
    return prov


def read_file_metadata(path: str | os.PathLike[str]) -> dict[str, str]:
    """The ``ramiel_lab.*`` key-value metadata of one Parquet file, prefix stripped."""
    md = pq.read_schema(path).metadata or {}
    pre = META_PREFIX.encode()
    return {k[len(pre):].decode(): v.decode() for k, v in md.items() if k.startswith(pre)}
