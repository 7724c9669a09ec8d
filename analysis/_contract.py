"""The results-store contract this package reads: file names, columns, metadata keys.

Only names are taken from the core (``ramiel_lab.results``, becoming the package
``ramiel_lab.results`` with ``contract.py``); everything is read with pyarrow here, never
through the core's readers (they repair folders on read, and ``stats`` must never write to
a folder it reads).
"""

from __future__ import annotations

try:  # the refactored store (ramiel_lab/results/contract.py)
    from ramiel_lab.results.contract import (  # type: ignore[import-not-found,unused-ignore]
        CONFIG_FILE,
        EVENT_COLUMNS,
        EVENTS_FILE,
        LOCK_FILE,
        META_PREFIX,
        PARTS_DIR,
        PROVENANCE_FILE,
        STATUSES,
        SUMMARY_COLUMNS,
        SUMMARY_FILE,
        TIMESERIES_FILE,
    )
except ImportError:  # today's single module
    from ramiel_lab.results import (  # type: ignore[no-redef,unused-ignore]
        CONFIG_FILE,
        EVENT_COLUMNS,
        EVENTS_FILE,
        LOCK_FILE,
        META_PREFIX,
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
    "PROVENANCE_FILE",
    "STATUSES",
    "SUMMARY_COLUMNS",
    "SUMMARY_FILE",
    "TIMESERIES_FILE",
]
