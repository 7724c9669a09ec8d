"""The results-store contract this package reads: file names, columns, metadata keys.

Only names are taken from the core (:mod:`ramiel_lab.results.contract`); the files are read
with pyarrow here, so ``stats`` needs nothing of the store but its contract (and, like the
core's readers, never writes to a folder it reads).
"""

from __future__ import annotations

from ramiel_lab.results.contract import (
    CONFIG_FILE,
    EVENT_COLUMNS,
    EVENTS_FILE,
    LOCK_FILE,
    META_PREFIX,
    PART_RE,
    PARTS_DIR,
    PROVENANCE_FILE,
    STATUSES,
    SUMMARY_COLUMNS,
    SUMMARY_FILE,
    TIMESERIES_FILE,
)

#: Metadata keys (without the prefix) this package reads.
KV_CONFIG = "config"
KV_PROVENANCE = "provenance"
KV_KIND = "kind"
KV_ROBOT_INSTANCE = "robot_instance"
KV_RECOVERED = "recovered"

__all__ = [
    "CONFIG_FILE",
    "EVENTS_FILE",
    "EVENT_COLUMNS",
    "KV_CONFIG",
    "KV_KIND",
    "KV_PROVENANCE",
    "KV_RECOVERED",
    "KV_ROBOT_INSTANCE",
    "LOCK_FILE",
    "META_PREFIX",
    "PARTS_DIR",
    "PART_RE",
    "PROVENANCE_FILE",
    "STATUSES",
    "SUMMARY_COLUMNS",
    "SUMMARY_FILE",
    "TIMESERIES_FILE",
]
