"""The trial-folder contract (DESIGN.md §4): file names, columns, types, metadata keys.

A leaf module: it imports nothing of ``ramiel_lab`` but :mod:`ramiel_lab.errors`, so
:mod:`ramiel_lab.events` and trial plugins can take the column names from here without
pulling in the recorder.

Format version ``"1"``.  Additions that older readers ignore keep the version:
the part-only keys ``part_first_row`` / ``first_t`` and the recovery columns
(:data:`GAP_COLUMNS`) of a recovered summary were added without a bump; a folder
written before them reads the same (a hole is then still found, its row count is
unknown).  The part files (the transient ``timeseries.parts/`` of a running or killed
trial) are Arrow IPC files since issue 15 (``part-*.arrow``; before: ``part-*.parquet``,
still read): a finished folder is the same Parquet files as before, only a killed
trial's leftover parts need a reader of this version.  Only the first part carries the
whole provenance and config metadata; the later ones carry the part-only keys.
"""

from __future__ import annotations

import re

import pyarrow as pa

from ramiel_lab.errors import RamielError

# --------------------------------------------------------------------------- files

SUMMARY_FILE = "summary.parquet"
EVENTS_FILE = "events.parquet"
TIMESERIES_FILE = "timeseries.parquet"
PARTS_DIR = "timeseries.parts"
CORRUPT_DIR = "timeseries.corrupt"
CONFIG_FILE = "config.yaml"
PROVENANCE_FILE = "provenance.json"
LOCK_FILE = ".ramiel_lab.lock"  # held by the live recorder
RECOVER_LOCK_FILE = ".ramiel_lab.recover.lock"  # serialises concurrent recoveries
#: space the live recorder holds back on the trial's disk (a file of RESERVE_BYTES, freed
#: when the disk fills) so that a full disk still leaves room for the summary
RESERVE_FILE = ".ramiel_lab.reserve"
RESERVE_BYTES = 256 * 1024
#: left by a recorder whose disk filled up (JSON: rows lost, the disk, whether the summary
#: was written): ``recover`` names the disk-full ending and counts the rows it lost
DISK_FULL_FILE = ".ramiel_lab.disk_full.json"

#: a part file: Arrow IPC (``.arrow``, what the recorder writes: ~20x cheaper to encode than
#: Parquet, see docs/benchmarks.md) or Parquet (``.parquet``, what recorders before it
#: wrote; still read, so such a folder is recovered the same)
PART_RE = re.compile(r"^part-(\d{6,})\.(arrow|parquet)$")
PART_SUFFIX = ".arrow"
TMP_SUFFIX = ".tmp"  # half-written files: ``.<name>.<pid>.tmp``, never read


def part_name(index: int) -> str:
    return f"part-{index:06d}{PART_SUFFIX}"


# --------------------------------------------------------------------------- columns

IDENTITY_COLUMNS = ("trial_id", "trial", "backend", "seed", "series_id", "calibration_id")
SUMMARY_COLUMNS = [
    *IDENTITY_COLUMNS,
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
#: the hop trials' (high_jump, continuous_hop) further summary columns, every backend:
#: measured by the robot (docs/events.md)
HOP_SUMMARY_COLUMNS = ("event_source", "hop_count_detector", "drift_m", "end_reason",
                       "end_state", "t265_origin_height_m", "takeoff_cog_height_t265_m")
#: summary columns from the simulator's truth (simulation only; they judge, the robot
#: never measures them): the contact-timed hops' true heights and count, the robot's
#: event timing against the contact (docs/events.md), the true drift
SUMMARY_TRUTH_COLUMNS = ("takeoff_cog_height_true_m", "apex_cog_height_true_m",
                         "cog_jump_height_true_m", "hop_count_true", "hop_count_contact",
                         "liftoff_error_ms", "touchdown_error_ms", "liftoff_error_max_ms",
                         "touchdown_error_max_ms", "detector_liftoff_lag_ms",
                         "detector_touchdown_lag_ms", "drift_true_m")
#: events.parquet columns after EVENT_COLUMNS in simulation: the truth's matching hop
#: (contact-timed instants, true CoG heights; NaN where the truth has no such hop)
EVENT_TRUTH_COLUMNS = ("liftoff_t_true", "touchdown_t_true", "takeoff_cog_height_true_m",
                       "apex_cog_height_true_m", "cog_jump_height_true_m")

#: extra columns of every recovered summary: the data recovery could not bring back
#: (0 when nothing is missing).  ``data_gap_s``: trial time the missing rows covered
#: (NaN if not knowable, e.g. the last part is unreadable); ``data_gap_rows``: rows
#: lost (null if not knowable: parts written before format additions, or the last
#: part); ``data_gap_parts``: part files unreadable or missing.
GAP_COLUMNS = ("data_gap_s", "data_gap_rows", "data_gap_parts")

STR_SUMMARY = (
    "trial_id",
    "trial",
    "backend",
    "series_id",
    "calibration_id",
    "status",
    "status_reason",
)
INT_SUMMARY = ("seed", "hop_count")
FLOAT_SUMMARY = tuple(c for c in SUMMARY_COLUMNS if c not in STR_SUMMARY and c not in INT_SUMMARY)
REQUIRED_IDENTITY = ("trial_id", "trial", "backend")

SUMMARY_SCHEMA = pa.schema(
    [
        pa.field(
            c, pa.string() if c in STR_SUMMARY else pa.int64() if c in INT_SUMMARY else pa.float64()
        )
        for c in SUMMARY_COLUMNS
    ]
)
GAP_SCHEMA = pa.schema(
    [
        pa.field("data_gap_s", pa.float64()),
        pa.field("data_gap_rows", pa.int64()),
        pa.field("data_gap_parts", pa.int64()),
    ]
)
EVENT_SCHEMA = pa.schema(
    [pa.field("hop", pa.int64())] + [pa.field(c, pa.float64()) for c in EVENT_COLUMNS[1:]]
)

RECOVERED_REASON = (
    "recovered: trial process ended without finishing (killed or crashed); "
    "data up to the last flush"
)
#: ``status_reason`` of a summary recovery writes for a recording its full disk ended
DISK_FULL_REASON = (
    "recovered: the recording stopped because its disk was full ({disk}); "
    "data up to the last part written"
)

# --------------------------------------------------------------------------- metadata

META_PREFIX = "ramiel_lab."
FORMAT_VERSION = "1"
KIND_KEY = META_PREFIX + "kind"  # summary | events | timeseries
CONFIG_KEY = META_PREFIX + "config"  # resolved config, YAML text
PROVENANCE_KEY = META_PREFIX + "provenance"  # the whole provenance dict, JSON
FORMAT_KEY = META_PREFIX + "format_version"
RECOVERED_KEY = META_PREFIX + "recovered"  # "true" on a summary written by recovery
SUMMARIZED_KEY = META_PREFIX + "summarized"  # "true": the trial's own metrics are in it
GAP_KEY = META_PREFIX + "data_gap"  # on a recovered summary: the holes, described
# per-part keys (dropped when the parts are merged into timeseries.parquet)
PART_INDEX_KEY = META_PREFIX + "part_index"
PART_WALL_KEY = META_PREFIX + "part_wall_elapsed_s"  # wall time since start at the flush
PART_FIRST_ROW_KEY = META_PREFIX + "part_first_row"  # index of the part's first row in the trial
FIRST_T_KEY = META_PREFIX + "first_t"  # ``t`` of the trial's first row (finds a leading hole)
PART_ONLY_KEYS = (PART_INDEX_KEY, PART_WALL_KEY, PART_FIRST_ROW_KEY, FIRST_T_KEY)


# --------------------------------------------------------------------------- errors


class TrialInProgressError(RamielError):
    """The trial folder is still being written by a live recorder."""


class DiskFullError(RamielError):
    """The trial's disk filled up while it was recorded (exit 1: nothing the user typed
    was wrong). The message names the disk, the folder and what was kept."""


class NotATrialFolderError(RamielError, FileNotFoundError):
    """The folder holds no trial (no provenance.json, summary or timeseries)."""

    exit_code = 2  # the user named the wrong folder
