"""Tables, statistics and plots over recorded trials (``ramiel-lab stats`` / ``plot``).

Read-only: every file is read with pyarrow; nothing is ever written into a trial folder
that is read (``plot`` writes its PNGs into ``RUN/plots/`` only when asked to plot RUN).

    from ramiel_lab_analysis import collect, build_report, render
    coll = collect(["runs/series-*"])
    report = build_report(coll, by=["controller.hop.k_foot_s"], threshold=5)
    print(render(report, "markdown"))

Modules: :mod:`.collect` (find and read trial folders), :mod:`.statistics` (intervals and
tests), :mod:`.tables` (the report, the paper's tables, renderers), :mod:`.plots`
(figures), :mod:`.commands` (what the two CLI commands do).
"""

from .collect import Collection, TrialRecord, collect, read_events, read_timeseries
from .statistics import (
    BootstrapSettings,
    bootstrap_ci,
    bootstrap_diff_ci,
    describe,
    mann_whitney,
    share_at_least,
    wilson_ci,
)
from .tables import FORMATS, StatsInputError, build_report, render, report_tables

__all__ = [
    "FORMATS",
    "BootstrapSettings",
    "Collection",
    "StatsInputError",
    "TrialRecord",
    "bootstrap_ci",
    "bootstrap_diff_ci",
    "build_report",
    "collect",
    "describe",
    "mann_whitney",
    "read_events",
    "read_timeseries",
    "render",
    "report_tables",
    "share_at_least",
    "wilson_ci",
]
