"""Making a killed or crashed trial's folder whole: :func:`recover` (``ramiel-lab recover``).

Everything is decided in memory first (:func:`ramiel_lab.results.readers.recovered_view`,
what the readers show), then written in the order that keeps a second crash harmless:
events, summary, timeseries, then the parts are set aside / removed.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ramiel_lab.errors import RamielError

from .contract import (
    CONFIG_KEY,
    CORRUPT_DIR,
    EVENTS_FILE,
    GAP_KEY,
    LOCK_FILE,
    PARTS_DIR,
    PROVENANCE_FILE,
    RECOVER_LOCK_FILE,
    RESERVE_FILE,
    SUMMARY_FILE,
    TIMESERIES_FILE,
    DiskFullError,
    NotATrialFolderError,
    TrialInProgressError,
)
from .readers import (
    DataGap,
    Summarizer,
    disk_full_info,
    gap_text,
    is_incomplete,
    is_running,
    is_trial_dir,
    load_provenance,
    recovered_view,
    summary_flags,
    temp_files,
)
from .recorder import FileLock, atomic_write_table, consolidate_timeseries, disk_of, is_disk_full
from .tables import build_metadata, events_table


@dataclass
class RecoveryReport:
    """What :func:`recover` found and did."""

    run_dir: Path
    was_incomplete: bool
    parts_merged: int = 0
    rows: int = 0
    timeseries_written: bool = False
    summary_written: bool = False
    events_written: bool = False
    events: int | None = None  # rows of the events written
    status: str | None = None
    bad_parts: list[Path] = field(default_factory=list)
    temp_files_removed: list[Path] = field(default_factory=list)
    gaps: list[DataGap] = field(default_factory=list)
    #: the holes as the summary records them (also for a folder recovered earlier)
    data_missing: str = ""
    #: the disk, if the recording ended because its disk filled up (not killed or crashed)
    disk_full: str = ""
    warnings: list[str] = field(default_factory=list)

    def __str__(self) -> str:  # one line (plus warnings); callers prefix the folder
        missing = f"; DATA MISSING: {self.data_missing}" if self.data_missing else ""
        if self.disk_full:
            missing = f"; the recording had stopped on a full disk ({self.disk_full})" + missing
        if not self.was_incomplete and not self.summary_written:
            return f"complete, nothing to recover (status {self.status}, {self.rows} rows){missing}"
        bits = [f"recovered {self.rows} timeseries rows from {self.parts_merged} part(s)"]
        if self.summary_written:
            bits.append(f"wrote summary (status {self.status})")
        if self.events_written:
            bits.append(f"wrote {self.events} event(s)")
        if self.temp_files_removed:
            bits.append(f"removed {len(self.temp_files_removed)} half-written temp file(s)")
        if self.bad_parts:
            bits.append(f"moved {len(self.bad_parts)} unreadable part(s) to {CORRUPT_DIR}/")
        return "; ".join(bits) + missing + "".join(f"\n  warning: {w}" for w in self.warnings)


def _recorded_gap(summary_path: Path) -> str:
    try:
        md = pq.read_schema(summary_path).metadata or {}
    except Exception:  # noqa: BLE001
        return ""
    return md.get(GAP_KEY.encode(), b"").decode()


def _disk(d: Path) -> str:
    info = disk_full_info(d)
    return "" if info is None else str(info.get("disk") or "the trial's disk")


def _status(summary_path: Path) -> str | None:
    with contextlib.suppress(Exception):
        return pq.read_table(summary_path, columns=["status"]).column(0)[0].as_py()
    return None


class UnreadableTrialError(RamielError):
    """A file recovery needs is unreadable and nothing is left to rebuild it from."""

    exit_code = 2


def _rows_of_final(d: Path) -> int:
    try:
        return pq.ParquetFile(d / TIMESERIES_FILE).metadata.num_rows
    except (OSError, pa.ArrowException) as e:
        raise UnreadableTrialError(
            f"{TIMESERIES_FILE} is unreadable (truncated or corrupt: {type(e).__name__}: "
            f"{' '.join(str(e).split())}) and no {PARTS_DIR}/ is left to rebuild it from; "
            f"its rows cannot be recovered (the summary and events are kept)") from None


def recover(run_dir: str | os.PathLike[str], summarize: Summarizer | None = None) -> RecoveryReport:
    """:func:`recover_folder`, with a full disk or an unreadable file raised as one
    :class:`~ramiel_lab.errors.RamielError` (a folder is never left worse than found)."""
    d = Path(run_dir)
    try:
        return recover_folder(d, summarize)
    except OSError as e:
        if not is_disk_full(e):
            raise
        raise DiskFullError(
            f"no space left on {disk_of(d)} to recover {d}: free some space and run "
            "`ramiel-lab recover` again (nothing was changed that it needs)") from None
    except pa.ArrowException as e:
        raise UnreadableTrialError(
            f"a Parquet file of the folder is unreadable ({type(e).__name__}: "
            f"{' '.join(str(e).split())})") from None


def recover_folder(run_dir: str | os.PathLike[str],
                   summarize: Summarizer | None = None) -> RecoveryReport:
    """Repair a folder left by a killed/crashed trial; harmless on a complete one.

    - half-written temp files (``.*.tmp``) are removed, never read;
    - ``timeseries.parts/part-*`` (Arrow IPC, or older Parquet) are concatenated into
      ``timeseries.parquet``
      (atomic) and the parts folder removed; unreadable parts go to ``timeseries.corrupt/``;
    - without ``summary.parquet``, one is written with ``status="fault"``,
      ``status_reason=RECOVERED_REASON``, ``duration_s`` = the last ``t``,
      ``wall_time_s`` = wall time at the last flush, identity columns from the
      provenance, the holes (``data_gap_s``, ``data_gap_rows``, ``data_gap_parts``;
      described in ``status_reason`` when there are any) and every other column
      null/NaN.  If ``summarize(timeseries_df, provenance)`` is given, its fields are
      merged in (status stays ``fault`` unless it supplies one) and, if it returns
      ``(fields, events)``, the events are written to ``events.parquet``.  A summary
      written by an earlier recovery *without* ``summarize`` is redone when
      ``summarize`` is given.

    Raises :class:`TrialInProgressError` if a live recorder holds the folder,
    :class:`NotATrialFolderError` (a ``FileNotFoundError``) if it is not a trial folder.
    """
    d = Path(run_dir)
    if not d.is_dir() or not is_trial_dir(d):
        raise NotATrialFolderError(
            f"{d} is not a trial folder (no {PROVENANCE_FILE}, {SUMMARY_FILE} or timeseries)"
        )
    if is_running(d):
        raise TrialInProgressError(
            f"{d} is still being recorded (a live process holds {LOCK_FILE})"
        )
    summary_path = d / SUMMARY_FILE
    if not is_incomplete(d) and not (
        summarize is not None and summary_flags(summary_path) == (True, False)
    ):
        # complete: touch nothing (works on a read-only copy, too)
        return RecoveryReport(
            run_dir=d,
            was_incomplete=False,
            rows=_rows_of_final(d),
            status=_status(summary_path),
            data_missing=_recorded_gap(summary_path),
            disk_full=_disk(d),
        )
    rlock = FileLock(d / RECOVER_LOCK_FILE)
    rlock.acquire(blocking=True)
    try:
        if is_running(d):  # pragma: no cover - raced with a recorder start
            raise TrialInProgressError(f"{d} is still being recorded")
        report = RecoveryReport(run_dir=d, was_incomplete=is_incomplete(d), disk_full=_disk(d))
        for p in temp_files(d):
            with contextlib.suppress(OSError):
                p.unlink()
                report.temp_files_removed.append(p)
        with contextlib.suppress(OSError):  # the dead recorder's reserve: room to recover in
            (d / RESERVE_FILE).unlink()

        view = recovered_view(d, summarize)  # everything decided in memory, then written
        report.warnings += view.warnings
        report.gaps = view.gaps
        if view.summary_is_new:
            if view.events is not None:
                prov = load_provenance(d) or {}
                config_yaml = (
                    (view.summary.schema.metadata or {}).get(CONFIG_KEY.encode(), b"").decode()
                )
                table = events_table(view.events, build_metadata(prov, config_yaml, "events"))
                atomic_write_table(table, d / EVENTS_FILE)
                report.events_written, report.events = True, table.num_rows
            atomic_write_table(view.summary, summary_path)
            report.summary_written = True
        if (d / PARTS_DIR).exists() or not (d / TIMESERIES_FILE).exists():
            n_parts, _, bad, wrote = consolidate_timeseries(
                d, None, view=view.parts, merged=view.timeseries
            )
            report.parts_merged, report.bad_parts, report.timeseries_written = n_parts, bad, wrote
            if bad:
                report.warnings.append(
                    f"{len(bad)} unreadable part file(s) moved to {CORRUPT_DIR}/"
                )
        report.rows = view.timeseries.num_rows
        report.status = _status(summary_path)
        # a new summary records the holes; a trial's own summary is kept, so say them here
        recorded = _recorded_gap(summary_path)
        report.data_missing = recorded if view.summary_is_new else (gap_text(view.gaps) or recorded)
        with contextlib.suppress(OSError):  # stale marker of the dead recorder
            (d / LOCK_FILE).unlink()
        return report
    finally:
        rlock.release()
