"""The results store of one trial folder (DESIGN.md §4), crash-safe.

Layout of a trial folder ``RUN``::

    RUN/
      config.yaml           resolved config (written when the recorder starts)
      provenance.json       git commit, versions, seed, ids, host, start time (at start)
      summary.parquet       one row (SUMMARY_COLUMNS first, extras after)   -- at finish
      events.parquet        a row per hop (EVENT_COLUMNS first)      -- write_events()
      timeseries.parquet    one row per control tick, flat columns          -- at finish
      timeseries.parts/     while running: part-000001.arrow, part-000002.arrow, ... (Arrow IPC)
      timeseries.corrupt/   only if recovery found an unreadable part (set aside)
      .ramiel_lab.lock      flock held by the live recorder (removed by finish/recover)
      .ramiel_lab.recover.lock   left by recover(); serialises concurrent recoveries

Column types: timeseries ``float64`` for numbers, ``bool`` for flags, ``string`` for
``phase`` and other text (fixed by the first logged row); summary ``seed`` and
``hop_count`` ``int64`` (nullable; pandas reads them as ``Int64``), heights/times
``float64``, ids/status ``string``; a missing summary value is a Parquet null (NaN
in pandas).  events ``hop`` ``int64``, the rest ``float64``.  A summary written by
recovery also has ``data_gap_s`` (float64), ``data_gap_rows`` and ``data_gap_parts``
(int64): what could not be recovered (:data:`GAP_COLUMNS`).

Every Parquet file (parts too) carries the provenance and the resolved config in its
key-value metadata, keys prefixed ``ramiel_lab.``: ``ramiel_lab.config`` (YAML text),
``ramiel_lab.provenance`` (the whole dict as JSON), one key per provenance field
(``ramiel_lab.git_commit``, ``ramiel_lab.version``, ``ramiel_lab.seed``,
``ramiel_lab.calibration_id``, ``ramiel_lab.trial_id``, ...; strings verbatim, other
values JSON-encoded, so ``None`` is ``null``), plus ``ramiel_lab.kind``
(summary/events/timeseries) and ``ramiel_lab.format_version``.  Plain pyarrow reads it:
``pq.read_schema(path).metadata[b"ramiel_lab.config"]``.  The contract (names, types,
keys) is :mod:`ramiel_lab.results.contract`.

Crash safety
------------
:meth:`TrialRecorder.log` (or ``log_block``) appends to an in-memory buffer; a writer thread,
waking on its own timer, writes what is buffered as one complete part file (Arrow IPC, encoded in
memory, temp name in the same directory, renamed into place, then fsynced), and
``log()`` writes the part itself if the writer is late, so that every logged row is on
disk within ``flush_interval_s`` (default 0.5 s, at most 1 s) of wall time even on a
saturated machine — see :mod:`ramiel_lab.results.recorder` — and a trial killed even
with SIGKILL leaves all of those rows in valid part files.  :meth:`TrialRecorder.finish`
writes ``summary.parquet`` (atomically), then concatenates the parts into
``timeseries.parquet`` (atomically) and removes the parts folder.

**Readers never write.**  :func:`read_timeseries`, :func:`read_summary` and
:func:`read_events` read a folder left by a killed or crashed trial as it would be
after recovery — the readable parts merged in memory and, if there is no summary, the
fault summary recovery would write (:func:`recovered_view`) — and leave the folder
exactly as it was.  Only :func:`recover` (``ramiel-lab recover RUN``) and the recorder
write: parts are consolidated (half-written temp files are ignored and removed,
unreadable parts are moved to ``timeseries.corrupt/``), a ``summary.parquet`` with
``status="fault"`` is written if there is none — recording any hole the unreadable or
missing parts left (``data_gap_*``, and in ``status_reason``) — and, with the trial's
``summarize``, its metrics and ``events.parquet``.  Recovery is idempotent and refuses
to touch a trial that is still being recorded (:class:`TrialInProgressError`).
"""

from ramiel_lab.errors import RamielError

from .contract import (
    EVENT_COLUMNS,
    FORMAT_VERSION,
    GAP_COLUMNS,
    META_PREFIX,
    RECOVERED_REASON,
    STATUSES,
    SUMMARY_COLUMNS,
    DiskFullError,
    NotATrialFolderError,
    TrialInProgressError,
)
from .readers import (
    DataGap,
    FolderView,
    Summarizer,
    is_incomplete,
    is_running,
    read_events,
    read_file_metadata,
    read_provenance,
    read_summary,
    read_timeseries,
    recovered_view,
)
from .recorder import TrialRecorder
from .recovery import RecoveryReport, recover

__all__ = [
    "EVENT_COLUMNS",
    "FORMAT_VERSION",
    "GAP_COLUMNS",
    "META_PREFIX",
    "RECOVERED_REASON",
    "STATUSES",
    "SUMMARY_COLUMNS",
    "DataGap",
    "DiskFullError",
    "FolderView",
    "NotATrialFolderError",
    "RamielError",
    "RecoveryReport",
    "Summarizer",
    "TrialInProgressError",
    "TrialRecorder",
    "is_incomplete",
    "is_running",
    "read_events",
    "read_file_metadata",
    "read_provenance",
    "read_summary",
    "read_timeseries",
    "recover",
    "recovered_view",
]
