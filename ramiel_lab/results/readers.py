"""Reading a trial folder.  Nothing here writes, renames or removes a file.

A finished folder is read as it is.  A folder a killed or crashed trial left (parts
in ``timeseries.parts/``, perhaps no summary) is read as :func:`recovered_view`
shows it: the readable parts merged in memory and, without a summary, the fault
summary :func:`ramiel_lab.results.recover` would write — the folder is not touched;
only ``recover`` (``ramiel-lab recover RUN``) and the recorder write.  A trial that is
still running reads the same way (the rows flushed so far), except that it has no
summary yet (:class:`TrialInProgressError`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from . import arrow
from .contract import (
    CONFIG_FILE,
    CONFIG_KEY,
    CORRUPT_DIR,
    DISK_FULL_FILE,
    DISK_FULL_REASON,
    EVENTS_FILE,
    FIRST_T_KEY,
    GAP_COLUMNS,
    GAP_KEY,
    GAP_SCHEMA,
    IDENTITY_COLUMNS,
    LOCK_FILE,
    META_PREFIX,
    PART_FIRST_ROW_KEY,
    PART_RE,
    PART_WALL_KEY,
    PARTS_DIR,
    PROVENANCE_FILE,
    PROVENANCE_KEY,
    RECOVERED_KEY,
    RECOVERED_REASON,
    SUMMARIZED_KEY,
    SUMMARY_FILE,
    TIMESERIES_FILE,
    TMP_SUFFIX,
    NotATrialFolderError,
    TrialInProgressError,
    part_name,
)
from .tables import (
    build_metadata,
    empty_events_frame,
    events_frame,
    merge_parts,
    summary_table,
)

if TYPE_CHECKING:
    import pandas as pd

try:  # POSIX advisory locks; released by the kernel when the process dies (even SIGKILL)
    import fcntl
except ImportError:  # pragma: no cover - Windows: no liveness detection
    fcntl = None  # type: ignore[assignment]

#: ``summarize(timeseries_df, provenance)``: the trial's metrics from a (partial) time
#: series, as a mapping of summary fields or as ``(fields, events_df_or_None)``.
Summarizer = Callable[
    ["pd.DataFrame", dict[str, Any]],
    "Mapping[str, Any] | tuple[Mapping[str, Any], pd.DataFrame | None]",
]


# --------------------------------------------------------------------------- folder state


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


def is_trial_dir(run_dir: Path) -> bool:
    return any(
        (run_dir / n).exists()
        for n in (PROVENANCE_FILE, CONFIG_FILE, SUMMARY_FILE, TIMESERIES_FILE, PARTS_DIR)
    )


def list_parts(parts_dir: Path) -> list[tuple[int, Path]]:
    """``(index, path)`` of the part files in ``parts_dir``, in index order."""
    if not parts_dir.is_dir():
        return []
    found = []
    for p in parts_dir.iterdir():
        m = PART_RE.match(p.name)
        if m and p.is_file():
            found.append((int(m.group(1)), p))
    return sorted(found)


def temp_files(run_dir: Path) -> list[Path]:
    out = []
    for d in (run_dir, run_dir / PARTS_DIR):
        if d.is_dir():
            out += [
                p for p in d.iterdir() if p.name.endswith(TMP_SUFFIX) and p.name.startswith(".")
            ]
    return out


def is_incomplete(run_dir: str | os.PathLike[str]) -> bool:
    """True if the folder is not a finished trial: no summary, no timeseries, or parts left over.

    Also True while the trial is still running (see :func:`is_running`).
    """
    d = Path(run_dir)
    if not is_trial_dir(d):
        return False
    return (
        not (d / SUMMARY_FILE).is_file()
        or not (d / TIMESERIES_FILE).is_file()
        or (d / PARTS_DIR).exists()
        or bool(temp_files(d))
    )


# --------------------------------------------------------------------------- parts


@dataclass(frozen=True)
class Part:
    """One readable part file."""

    index: int
    path: Path
    table: pa.Table
    first_row: int | None  # index of its first row in the trial (None: written before this key)
    first_t: float | None  # ``t`` of the trial's first row, if recorded
    wall_elapsed_s: float  # wall time since the recorder started, at the flush

    @property
    def rows(self) -> int:
        return self.table.num_rows

    def t_bounds(self) -> tuple[float | None, float | None]:
        if "t" not in self.table.column_names or self.table.num_rows == 0:
            return None, None
        t = self.table.column("t")
        a, b = t[0].as_py(), t[-1].as_py()
        return (float(a) if a is not None else None), (float(b) if b is not None else None)


def _md_float(md: Mapping[bytes, bytes], key: str) -> float | None:
    try:
        return float(md[key.encode()])
    except (KeyError, ValueError):
        return None


_PARQUET_MAGIC = b"PAR1"


def _is_parquet(path: Path) -> bool:
    """Parquet (older recorders' parts, or hand-made ones) or Arrow IPC, by the file's
    first bytes whatever its name says."""
    with open(path, "rb") as f:
        return f.read(4) == _PARQUET_MAGIC


def read_part_table(path: Path) -> pa.Table:
    """One part file's table, Arrow IPC (what the recorder writes) or Parquet.  Read
    into memory, not memory-mapped: a file changed while mapped would crash the reader
    (SIGBUS), not raise."""
    if _is_parquet(path):
        return pq.read_table(path)
    with pa.OSFile(str(path)) as f:
        table = pa.ipc.open_file(f).read_all()
    table.validate()
    return table


def read_part_schema(path: Path) -> pa.Schema:
    """One part file's schema (with its metadata), without reading its rows."""
    if _is_parquet(path):
        return pq.read_schema(path)
    with pa.OSFile(str(path)) as f:
        return pa.ipc.open_file(f).schema


def _read_part(index: int, path: Path) -> Part:
    table = read_part_table(path)
    md = table.schema.metadata or {}
    first_row = _md_float(md, PART_FIRST_ROW_KEY)
    wall = _md_float(md, PART_WALL_KEY)
    return Part(
        index=index,
        path=path,
        table=table,
        first_row=int(first_row) if first_row is not None else None,
        first_t=_md_float(md, FIRST_T_KEY),
        wall_elapsed_s=wall if wall is not None else math.nan,
    )


@dataclass
class PartsView:
    """The parts of a folder as they are on disk."""

    good: list[Part] = field(default_factory=list)
    bad: list[Path] = field(default_factory=list)  # unreadable part files in timeseries.parts/
    set_aside: list[Path] = field(default_factory=list)  # already in timeseries.corrupt/
    final_is_current: bool = False  # timeseries.parquet exists and already holds the parts' rows

    @property
    def rows(self) -> int:
        return sum(p.rows for p in self.good)


def read_parts_view(run_dir: Path) -> PartsView:
    """Read every part (unreadable ones are listed, never opened twice or moved)."""
    view = PartsView()
    for index, p in list_parts(run_dir / PARTS_DIR):
        try:
            view.good.append(_read_part(index, p))
        except Exception:  # noqa: BLE001 - anything unreadable is "corrupt"
            view.bad.append(p)
    corrupt = run_dir / CORRUPT_DIR
    if corrupt.is_dir():
        view.set_aside = sorted(p for p in corrupt.iterdir() if PART_RE.match(p.name))
    final = run_dir / TIMESERIES_FILE
    if final.is_file():
        if not view.good:
            view.final_is_current = True
        else:
            try:  # a consolidation that wrote it but died before removing the parts
                view.final_is_current = pq.ParquetFile(final).metadata.num_rows >= view.rows
            except Exception:  # noqa: BLE001 - unreadable final: rebuild it from the parts
                view.final_is_current = False
    return view


# --------------------------------------------------------------------------- holes


@dataclass(frozen=True)
class DataGap:
    """Rows recovery cannot bring back: unreadable/missing parts or dropped rows."""

    parts: tuple[str, ...]  # part files unreadable or missing (empty: rows dropped by the recorder)
    rows: int | None  # rows lost, None if not knowable
    t_before: float | None  # ``t`` of the last row before the hole (None: at the start)
    t_after: float | None  # ``t`` of the first row after it (None: at the end)
    seconds: float  # trial time the lost rows covered; NaN if not knowable
    cause: str = ""  # why, where the parts cannot tell (e.g. a full disk)

    def describe(self) -> str:
        what = (
            f"{len(self.parts)} unreadable or missing part file(s) ({', '.join(self.parts)})"
            if self.parts
            else self.cause or "rows dropped by the recorder"
        )
        bits = [f"{self.rows} rows" if self.rows is not None else "rows unknown"]
        bits.append(f"{self.seconds:.3f} s" if math.isfinite(self.seconds) else "length unknown")
        if self.t_before is not None and self.t_after is not None:
            bits.append(f"between t={self.t_before:.3f} s and t={self.t_after:.3f} s")
        elif self.t_after is not None:
            bits.append(f"before t={self.t_after:.3f} s")
        elif self.t_before is not None:
            bits.append(f"after t={self.t_before:.3f} s")
        return f"{what}: {', '.join(bits)}"


def _typical_dt(good: list[Part]) -> float:
    ts = [
        p.table.column("t").to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
        for p in good
        if "t" in p.table.column_names and p.rows
    ]
    if not ts:
        return math.nan
    d = np.concatenate([np.diff(t) for t in ts])
    d = d[np.isfinite(d) & (d > 0)]
    return float(np.median(d)) if len(d) else math.nan


def _index_of(p: Path) -> int | None:
    m = PART_RE.match(p.name)
    return int(m.group(1)) if m else None


def find_gaps(view: PartsView) -> list[DataGap]:
    """The holes in the parts: part indices missing or unreadable between/before/after
    the readable ones, and jumps in ``part_first_row`` (rows the recorder dropped)."""
    good = {p.index: p for p in view.good}
    lost = {i: p.name for p in (*view.set_aside, *view.bad) if (i := _index_of(p)) is not None}
    if not good:
        if not lost:
            return []
        return [DataGap(tuple(sorted(set(lost.values()))), None, None, None, math.nan)]
    dt = _typical_dt(view.good)
    gaps: list[DataGap] = []
    top = max([*good, *lost])
    i = 1
    while i <= top:
        if i in good:
            nxt = good.get(i + 1)
            cur = good[i]
            if i == 1 and cur.first_row:  # rows dropped before the first part
                gaps.append(_leading_gap((), cur, cur.first_row, dt))
            if nxt is not None and cur.first_row is not None and nxt.first_row is not None:
                dropped = nxt.first_row - (cur.first_row + cur.rows)
                if dropped > 0:
                    gaps.append(_middle_gap((), cur, nxt, dropped, dt))
            i += 1
            continue
        j = i
        while j + 1 <= top and j + 1 not in good:
            j += 1
        names = tuple(lost.get(k, part_name(k)) for k in range(i, j + 1))
        prev, nxt = good.get(i - 1), good.get(j + 1)
        if prev is None and nxt is not None:
            gaps.append(_leading_gap(names, nxt, nxt.first_row, dt))
        elif prev is not None and nxt is not None:
            rows = (
                nxt.first_row - (prev.first_row + prev.rows)
                if nxt.first_row is not None and prev.first_row is not None
                else None
            )
            gaps.append(_middle_gap(names, prev, nxt, rows, dt))
        else:  # at the end: nothing after it tells how much it held
            assert prev is not None
            gaps.append(DataGap(names, None, prev.t_bounds()[1], None, math.nan))
        i = j + 1
    return gaps


def _leading_gap(names: tuple[str, ...], nxt: Part, rows: int | None, dt: float) -> DataGap:
    t_after = nxt.t_bounds()[0]
    if t_after is not None and nxt.first_t is not None:
        seconds = max(0.0, t_after - nxt.first_t)
    elif rows is not None and math.isfinite(dt):
        seconds = rows * dt
    else:
        seconds = math.nan
    return DataGap(names, rows, None, t_after, seconds)


def _middle_gap(
    names: tuple[str, ...], prev: Part, nxt: Part, rows: int | None, dt: float
) -> DataGap:
    t_before, t_after = prev.t_bounds()[1], nxt.t_bounds()[0]
    if t_before is not None and t_after is not None and math.isfinite(dt):
        seconds = max(0.0, t_after - t_before - dt)
    elif rows is not None and math.isfinite(dt):
        seconds = rows * dt
    else:
        seconds = math.nan
    return DataGap(names, rows, t_before, t_after, seconds)


def gap_fields(gaps: list[DataGap]) -> dict[str, Any]:
    """The GAP_COLUMNS of a recovered summary (totals; unknown if any hole's size is)."""
    rows = [g.rows for g in gaps]
    secs = [g.seconds for g in gaps]
    return {
        "data_gap_s": float(sum(secs)) if all(math.isfinite(s) for s in secs) else math.nan,
        "data_gap_rows": (int(sum(r for r in rows if r is not None))
                          if all(r is not None for r in rows) else None),
        "data_gap_parts": int(sum(len(g.parts) for g in gaps)),
    }


def gap_text(gaps: list[DataGap]) -> str:
    return "; ".join(g.describe() for g in gaps)


# --------------------------------------------------------------------------- provenance


def load_provenance(run_dir: Path) -> dict[str, Any] | None:
    p = run_dir / PROVENANCE_FILE
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        pass
    # fall back on the folder's other files (they all carry it; of the parts, the first)
    candidates = [run_dir / TIMESERIES_FILE, run_dir / SUMMARY_FILE, run_dir / EVENTS_FILE]
    parts = [p for _, p in list_parts(run_dir / PARTS_DIR)]
    for c in candidates + parts:
        try:
            md = (read_part_schema(c) if c in parts else pq.read_schema(c)).metadata or {}
            return json.loads(md[PROVENANCE_KEY.encode()])
        except Exception:  # noqa: BLE001 - try the next file
            continue
    return None


def timeseries_metadata(run_dir: Path, good: list[Part]) -> dict[Any, Any]:
    """The metadata a merged timeseries carries: the first readable part's that holds
    the provenance or the config (the recorder puts them in its first part only), else
    the folder's (provenance.json, config.yaml)."""
    for p in good:
        md = p.table.schema.metadata or {}
        if PROVENANCE_KEY.encode() in md or CONFIG_KEY.encode() in md:
            return dict(md)
    return metadata_from_folder(run_dir)


def metadata_from_folder(run_dir: Path) -> dict[str, str]:
    prov = load_provenance(run_dir) or {}
    cfg = run_dir / CONFIG_FILE
    config_yaml = cfg.read_text(encoding="utf-8") if cfg.is_file() else ""
    return build_metadata(prov, config_yaml, "timeseries")


def disk_full_info(run_dir: Path) -> dict[str, Any] | None:
    """What the recorder noted when the trial's disk filled up (the rows it lost, the
    disk), or None if it did not (or the note is unreadable)."""
    p = Path(run_dir) / DISK_FULL_FILE
    try:
        with open(p, "rb") as f:
            info = json.loads(f.read(65536))  # a few hundred bytes; never more
    except (OSError, ValueError):
        return {"disk": "the trial's disk"} if p.is_file() else None
    return info if isinstance(info, dict) else {"disk": "the trial's disk"}


def _count(v: Any) -> int | None:
    return v if isinstance(v, int) and not isinstance(v, bool) and v >= 0 else None


def disk_full_gap(info: Mapping[str, Any], view: PartsView | None = None,
                  merged: pa.Table | None = None) -> DataGap | None:
    """The rows a full disk lost at the end of the recording (they never reached a part,
    so the parts cannot show them), from :func:`disk_full_info`.

    The recorder writes the marker before the rows it held back get the room it freed,
    so the marker's ``rows_lost`` may predate rows that fitted after it; its
    ``rows_logged`` does not.  The lost rows are the logged rows past the last part's end
    (with the parts on disk) or past the consolidated ``merged`` timeseries' rows (with
    them gone): exact whatever fitted later."""
    rows, secs, before = _count(info.get("rows_lost")), info.get("lost_s"), info.get("t_before")
    logged = _count(info.get("rows_logged"))
    last = view.good[-1] if view is not None and view.good else None
    if logged is not None and last is not None and last.first_row is not None:
        tail = max(0, logged - (last.first_row + last.rows))
        if tail != rows:  # the marker predates rows that fitted: count from the parts
            assert view is not None
            dt = _typical_dt(view.good)
            rows, before = tail, last.t_bounds()[1]
            secs = tail * dt if math.isfinite(dt) else math.nan
    elif logged is not None and merged is not None and last is None:
        tail = max(0, logged - merged.num_rows)
        if tail != rows:  # the same, counted from the consolidated file
            t = (merged.column("t").to_numpy(zero_copy_only=False).astype(float)
                 if "t" in merged.column_names and merged.num_rows else np.array([]))
            d = np.diff(t)
            d = d[np.isfinite(d) & (d > 0)]
            rows, before = tail, (float(t[-1]) if len(t) else None)
            secs = tail * float(np.median(d)) if len(d) else math.nan
    if rows is None or rows <= 0:
        return None
    return DataGap(
        (), rows, float(before) if isinstance(before, (int, float)) else None, None,
        float(secs) if isinstance(secs, (int, float)) else math.nan,
        cause="rows not written (disk full)")


def summary_flags(path: Path) -> tuple[bool, bool]:
    """(written by recovery, holds the trial's own metrics) of a summary file."""
    try:
        md = pq.read_schema(path).metadata or {}
    except Exception:  # noqa: BLE001
        return False, False
    return md.get(RECOVERED_KEY.encode()) == b"true", md.get(SUMMARIZED_KEY.encode()) == b"true"


# --------------------------------------------------------------------------- the recovered view


def call_summarizer(
    summarize: Summarizer, ts: pd.DataFrame, prov: Mapping[str, Any]
) -> tuple[dict[str, Any], pd.DataFrame | None]:
    """``summarize``'s (fields, events or None), whichever of its two shapes it returns."""
    got = summarize(ts, dict(prov))
    if isinstance(got, tuple):
        fields, events = got
        return dict(fields or {}), events
    return dict(got or {}), None


@dataclass
class FolderView:
    """A folder as recovery makes it, computed in memory (see :func:`recovered_view`)."""

    run_dir: Path
    parts: PartsView
    timeseries: pa.Table
    summary: pa.Table
    summary_is_new: bool  # the fault summary recovery would write (no usable one on disk)
    events: pd.DataFrame | None  # from ``summarize``, to write with a new summary; else None
    gaps: list[DataGap]
    warnings: list[str] = field(default_factory=list)


def _last_t(table: pa.Table) -> float:
    if "t" not in table.column_names or table.num_rows == 0:
        return math.nan
    v = table.column("t")[-1].as_py()
    return float(v) if v is not None else math.nan


def _timeseries_of(run_dir: Path, view: PartsView) -> pa.Table:
    if view.final_is_current:
        return pq.read_table(run_dir / TIMESERIES_FILE)
    good = view.good
    return merge_parts([p.table for p in good], timeseries_metadata(run_dir, good), None)


def _fault_summary(
    run_dir: Path,
    ts: pa.Table,
    prov: dict[str, Any],
    summarize: Summarizer | None,
    wall_time_s: float,
    gaps: Mapping[str, Any],
    gap_description: str,
    warnings: list[str],
    reason: str = RECOVERED_REASON,
) -> tuple[pa.Table, pd.DataFrame | None]:
    summary: dict[str, Any] = {c: prov.get(c) for c in IDENTITY_COLUMNS}
    summary.update(
        status="fault",
        status_reason=reason,
        duration_s=_last_t(ts),
        wall_time_s=wall_time_s,
    )
    extra_meta = {"recovered": "true"}
    events = None
    if summarize is not None:
        try:
            got, events = call_summarizer(summarize, ts.to_pandas(), prov)
            if events is not None:
                events = events_frame(events)
        except Exception as e:  # noqa: BLE001 - recovery must not fail on an analysis bug
            msg = f"summarize() failed: {type(e).__name__}: {e}"
            warnings.append(msg)
            summary["status_reason"] = f"{reason} ({msg})"
            events = None
        else:
            summary.update(got)
            extra_meta["summarized"] = "true"
    summary.update(gaps)
    if gap_description:
        extra_meta["data_gap"] = gap_description
        reason = summary.get("status_reason") or ""
        summary["status_reason"] = (
            f"{reason}; data missing: {gap_description}"
            if reason
            else f"data missing: {gap_description}"
        )
    cfg = run_dir / CONFIG_FILE
    config_yaml = cfg.read_text(encoding="utf-8") if cfg.is_file() else ""
    if not config_yaml:
        config_yaml = (ts.schema.metadata or {}).get(CONFIG_KEY.encode(), b"").decode()
    md = build_metadata(prov, config_yaml, "summary")
    return summary_table(summary, prov, md, extra_meta=extra_meta, extra_schema=GAP_SCHEMA), events


def recovered_view(
    run_dir: str | os.PathLike[str], summarize: Summarizer | None = None
) -> FolderView:
    """What :func:`ramiel_lab.results.recover` would make of the folder, without writing.

    The readable parts merged (or timeseries.parquet if it already holds them); the
    summary on disk, or — if there is none, or only one an earlier recovery wrote
    without ``summarize`` while ``summarize`` is given now — the fault summary with
    the holes (:data:`GAP_COLUMNS`) and, from ``summarize``, the trial's metrics and
    events.  Raises :class:`NotATrialFolderError`.
    """
    d = Path(run_dir)
    if not d.is_dir() or not is_trial_dir(d):
        raise NotATrialFolderError(
            f"{d} is not a trial folder (no {PROVENANCE_FILE}, {SUMMARY_FILE} or timeseries)"
        )
    parts = read_parts_view(d)
    ts = _timeseries_of(d, parts)
    gaps = find_gaps(parts)
    full = disk_full_info(d)
    reason = RECOVERED_REASON
    if full is not None:  # not killed: the disk filled up; the rows it lost at the end
        reason = DISK_FULL_REASON.format(disk=full.get("disk") or "the trial's disk")
        tail = disk_full_gap(full, parts, ts)
        if tail is not None and not any(g.t_after is None and g.t_before is not None
                                        for g in gaps):
            gaps.append(tail)
    warnings: list[str] = []
    summary_path = d / SUMMARY_FILE
    exists = summary_path.is_file()
    recovered, summarized = summary_flags(summary_path) if exists else (False, False)
    if exists and not (summarize is not None and recovered and not summarized):
        return FolderView(d, parts, ts, pq.read_table(summary_path), False, None, gaps, warnings)

    prov = load_provenance(d) or {}
    last = [p.wall_elapsed_s for p in parts.good if math.isfinite(p.wall_elapsed_s)]
    wall = last[-1] if last else math.nan
    fields: dict[str, Any] = gap_fields(gaps)
    description = gap_text(gaps)
    if exists:  # redo an earlier recovery's summary: its parts are gone, keep what it found
        old = pq.read_table(summary_path)
        row = old.to_pylist()[0]
        if math.isnan(wall) and row.get("wall_time_s") is not None:
            wall = float(row["wall_time_s"])
        if all(c in row for c in GAP_COLUMNS):
            fields = {c: row[c] for c in GAP_COLUMNS}
            description = (old.schema.metadata or {}).get(GAP_KEY.encode(), b"").decode()
    table, events = _fault_summary(d, ts, prov, summarize, wall, fields, description, warnings,
                                   reason)
    return FolderView(d, parts, ts, table, True, events, gaps, warnings)


# --------------------------------------------------------------------------- readers


def _check_trial_dir(d: Path) -> None:
    if not d.is_dir() or not is_trial_dir(d):
        raise NotATrialFolderError(
            f"{d} is not a trial folder (no {PROVENANCE_FILE}, {SUMMARY_FILE} or timeseries)"
        )


def read_timeseries(
    run_dir: str | os.PathLike[str], columns: list[str] | None = None
) -> pd.DataFrame:
    """The timeseries as a DataFrame.  For a killed, crashed or still running trial: the
    rows flushed to readable parts, merged in memory (the folder is not changed)."""
    d = Path(run_dir)
    _check_trial_dir(d)
    if not is_incomplete(d):
        return pq.read_table(d / TIMESERIES_FILE, columns=columns).to_pandas()
    table = _timeseries_of(d, read_parts_view(d))
    return table.select(columns).to_pandas() if columns else table.to_pandas()


def read_timeseries_columns(run_dir: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """The rows of :func:`read_timeseries`, as numpy columns by name (in order), without
    pandas: what a single run's summary of a stopped trial reads (issue 15). float64 and
    bool columns come back as native arrays (float nulls as NaN); every other column
    (integers, float32, strings) as an object array of Python values, None for a null."""
    d = Path(run_dir)
    _check_trial_dir(d)
    if not is_incomplete(d):
        table = pq.read_table(d / TIMESERIES_FILE)
    else:
        table = _timeseries_of(d, read_parts_view(d))
    return {name: arrow.to_numpy(table.column(name)) for name in table.column_names}


def _summary_to_make(d: Path, summarize: Summarizer | None) -> bool:
    """Would recovery write a summary: none on disk, or one an earlier recovery wrote
    without ``summarize`` while ``summarize`` is given now?"""
    p = d / SUMMARY_FILE
    if not p.is_file():
        return True
    recovered, summarized = summary_flags(p)
    return summarize is not None and recovered and not summarized


def read_summary(
    run_dir: str | os.PathLike[str], summarize: Summarizer | None = None
) -> pd.DataFrame:
    """The one-row summary DataFrame.  For a killed or crashed trial without one: the
    fault summary recovery would write (:func:`recovered_view`; the trial's metrics
    only if ``summarize`` is given), without writing it.

    Raises :class:`TrialInProgressError` while the trial is still running.
    """
    d = Path(run_dir)
    _check_trial_dir(d)
    if not _summary_to_make(d, summarize):
        return pq.read_table(d / SUMMARY_FILE).to_pandas()
    if not (d / SUMMARY_FILE).is_file() and is_running(d):
        raise TrialInProgressError(f"{d} is still running; it has no summary yet")
    return recovered_view(d, summarize).summary.to_pandas()


def read_events(
    run_dir: str | os.PathLike[str], summarize: Summarizer | None = None
) -> pd.DataFrame:
    """The events DataFrame; empty (EVENT_COLUMNS, typed) if the trial wrote none.

    For a killed or crashed trial without a summary, the events ``summarize`` finds in
    the recovered rows if it is given (what recovery would write), else events.parquet
    if any."""
    d = Path(run_dir)
    _check_trial_dir(d)
    if summarize is not None and _summary_to_make(d, summarize) and not is_running(d):
        view = recovered_view(d, summarize)
        if view.events is not None:
            return view.events
    p = d / EVENTS_FILE
    if not p.is_file():
        return empty_events_frame()
    return pq.read_table(p).to_pandas()


def read_provenance(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """provenance.json (or, failing that, the provenance carried by the Parquet files)."""
    prov = load_provenance(Path(run_dir))
    if prov is None:
        raise FileNotFoundError(f"no provenance found in {run_dir}")
    return prov


def read_file_metadata(path: str | os.PathLike[str]) -> dict[str, str]:
    """The ``ramiel_lab.*`` key-value metadata of one Parquet file (or part file),
    prefix stripped."""
    md = read_part_schema(Path(path)).metadata or {}
    pre = META_PREFIX.encode()
    return {k[len(pre) :].decode(): v.decode() for k, v in md.items() if k.startswith(pre)}
