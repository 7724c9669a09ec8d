"""The paper's tables and the series statistics for a set of trials, in four formats.

:func:`build_report` turns what :func:`ramiel_lab_analysis.collect.collect` read into one
JSON-able dict (every number any format prints is in it, unrounded);
:func:`report_tables` lays that dict out as tables, and :func:`render` writes them as
Markdown, LaTeX (booktabs, the paper's style), CSV (long format, one header) or JSON.

Grouping — what is never pooled: trials of different trial types, backends, robot
instances (provenance ``robot_instance``) or hop-count sources (summary ``event_source``:
the simulator's contact truth vs the controller's detector) are always in different
groups, plus one group per value of each ``--by`` config key (and per side of a
comparison). Each group gets its own tables and statistics; the report says which of
these dimensions actually split the trials read.
"""

from __future__ import annotations

import csv
import difflib
import io
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ramiel_lab.errors import ConfigError

from .collect import Collection, TrialRecord
from .statistics import (
    BootstrapSettings,
    bootstrap_ci,
    bootstrap_diff_ci,
    describe,
    mann_whitney,
    share_at_least,
)

__all__ = [
    "FORMATS",
    "GROUP_DIMENSIONS",
    "REPORT_FORMAT",
    "SOURCE_LABELS",
    "StatsInputError",
    "Table",
    "build_report",
    "check_by_keys",
    "group_label",
    "render",
    "report_tables",
]

REPORT_FORMAT = "ramiel-lab stats 1"
#: Dimensions that are never pooled (besides --by keys and the comparison side).
GROUP_DIMENSIONS = ("trial", "backend", "robot_instance", "plant", "event_source")
SOURCE_LABELS = {"contact": "hop count from contact truth (simulator)",
                 "detector": "hop count from the controller's detector",
                 "unknown": "hop-count source not recorded"}
DIMENSION_NAMES = {"trial": "trial type", "backend": "backend",
                   "robot_instance": "robot instance", "plant": "plant",
                   "event_source": "hop-count source"}
FORMATS = ("markdown", "latex", "csv", "json")
RECOVER_HINT = "ramiel-lab recover"


class StatsInputError(ConfigError):
    """A bad ``stats`` request (unknown --by key, nothing readable): one line, exit 2."""


# --------------------------------------------------------------------------- grouping


def _jsonable(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def check_by_keys(records: Sequence[TrialRecord], by: Sequence[str]) -> None:
    """Raise :class:`StatsInputError` for a --by key no trial's resolved config has."""
    for key in by:
        if not any(r.config_value(key)[0] for r in records):
            known = sorted({k for r in records for k in r.flat_config})
            close = [k for k in known if k.startswith(key)][:5] or \
                difflib.get_close_matches(key, known, n=3, cutoff=0.6)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise StatsInputError(f"unknown --by key {key!r}: not in the resolved config of "
                                  f"any trial read{hint}")


def _group_key(rec: TrialRecord, by: Sequence[str], side: str | None) -> tuple[Any, ...]:
    vals = []
    for key in by:
        found, v = rec.config_value(key)
        vals.append((key, _jsonable(v) if found else None, found))
    return (side, rec.trial, rec.backend, rec.robot_instance, rec.plant, rec.event_source,
            tuple((k, json.dumps(v, sort_keys=True), f) for k, v, f in vals))


def _fmt_value(v: Any) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_fmt_value(x) for x in v) + "]"
    if isinstance(v, str):
        return v
    return json.dumps(v)


def group_label(key: Mapping[str, Any]) -> str:
    """``A · continuous_hop · mujoco · robot mujoco-ramiel-instance0 · hop count from …``"""
    bits = [f"{key['side']}" if key.get("side") else None, key["trial"], key["backend"],
            f"robot {key['robot_instance']}", f"plant {key.get('plant', 'unknown')}",
            SOURCE_LABELS.get(key["event_source"], f"hop count from {key['event_source']}")]
    found = key.get("by_found") or {}
    for k, v in (key.get("by") or {}).items():
        bits.append(f"{k}={_fmt_value(v)}" if found.get(k, True) else f"{k} not set")
    return " · ".join(b for b in bits if b)


# --------------------------------------------------------------------------- the report


def _num(v: Any) -> float | None:
    if v is None or isinstance(v, bool):
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _trial_row(i: int, rec: TrialRecord) -> dict[str, Any]:
    s = rec.summary
    cmd, jump = _num(s.get("commanded_cog_height_m")), _num(s.get("cog_jump_height_m"))
    hc = _num(s.get("hop_count"))
    return {"index": i, "trial_id": rec.trial_id, "path": str(rec.path), "seed": rec.seed,
            "series_id": s.get("series_id"), "status": s.get("status"),
            "status_reason": s.get("status_reason") or "", "recovered": rec.recovered,
            "hop_count": int(hc) if hc is not None else None,
            "commanded_cog_height_m": cmd,
            "takeoff_cog_height_m": _num(s.get("takeoff_cog_height_m")),
            "apex_cog_height_m": _num(s.get("apex_cog_height_m")),
            "cog_jump_height_m": jump,
            "shortfall_m": cmd - jump if cmd is not None and jump is not None else None}


def _series_stats(values: Sequence[float | None], settings: BootstrapSettings
                  ) -> dict[str, Any]:
    d = describe([v for v in values if v is not None])
    xs = [v for v in values if v is not None]
    d["mean_ci"] = bootstrap_ci(xs, "mean", settings)
    d["median_ci"] = bootstrap_ci(xs, "median", settings)
    return d


@dataclass
class _Group:
    key: dict[str, Any]
    records: list[TrialRecord] = field(default_factory=list)


def _groups(sides: Mapping[str | None, Collection], by: Sequence[str]) -> list[_Group]:
    groups: dict[tuple[Any, ...], _Group] = {}
    for side, coll in sides.items():
        for rec in coll.summarised:
            if not rec.has_hops:
                continue
            k = _group_key(rec, by, side)
            if k not in groups:
                by_vals = {key: json.loads(v) for key, v, _f in k[-1]}
                groups[k] = _Group(key={
                    "side": side, "trial": rec.trial, "backend": rec.backend,
                    "robot_instance": rec.robot_instance, "plant": rec.plant,
                    "event_source": rec.event_source, "by": by_vals,
                    "by_found": {key: f for key, _v, f in k[-1]}})
            groups[k].records.append(rec)
    # order: side, then first appearance (records are sorted by start time)
    return list(groups.values())


def _group_dict(g: _Group, threshold: float, settings: BootstrapSettings) -> dict[str, Any]:
    trials = [_trial_row(i + 1, r) for i, r in enumerate(g.records)]
    hops = [t["hop_count"] for t in trials]
    jumps = [t["cog_jump_height_m"] for t in trials]
    key = {k: v for k, v in g.key.items() if k != "by_found"}
    return {"label": group_label(g.key), "key": key, "trials": trials,
            "hop_count": _series_stats(hops, settings),
            "threshold": share_at_least([h for h in hops if h is not None], threshold,
                                        settings.confidence_level),
            "cog_jump_height_m": _series_stats(jumps, settings)}


def _separation(groups: Sequence[Mapping[str, Any]], by: Sequence[str]) -> dict[str, Any]:
    dims: dict[str, list[Any]] = {}
    for dim in GROUP_DIMENSIONS:
        vals = sorted({g["key"][dim] for g in groups})
        if len(vals) > 1:
            dims[dim] = vals
    for key in by:
        vals = sorted({json.dumps(g["key"]["by"].get(key)) for g in groups})
        if len(vals) > 1:
            dims[key] = [json.loads(v) for v in vals]
    never = ", ".join(DIMENSION_NAMES[d] for d in GROUP_DIMENSIONS)
    split = "; ".join(f"{DIMENSION_NAMES.get(d, d)}: {', '.join(_fmt_value(v) for v in vals)}"
                      for d, vals in dims.items() if d in GROUP_DIMENSIONS)
    if not groups:
        note = "No trial with a hop count was read."
    elif split:
        note = (f"Kept apart, never pooled: {split}. Each group has its own tables and "
                "statistics.")
    else:
        note = (f"Never pooled across {never}: all hop trials read share them"
                + (", the groups differ only in --by keys or comparison side."
                   if len(groups) > 1 else "."))
    return {"never_pooled": list(GROUP_DIMENSIONS), "split_by": dims, "note": note}


def _not_summarised(sides: Mapping[str | None, Collection]) -> list[dict[str, Any]]:
    out = []
    for side, coll in sides.items():
        for r in coll.not_summarised:
            state = "killed (unrecovered)" if r.state == "killed" else "running"
            hint = (f"{RECOVER_HINT} {r.path}" if r.state == "killed"
                    else "still being recorded; read it when it has finished")
            out.append({"side": side, "path": str(r.path), "trial_id": r.trial_id,
                        "trial": r.trial, "backend": r.backend, "seed": r.seed,
                        "status": state, "parts": r.parts, "rows_flushed": r.rows_flushed,
                        "hint": hint})
    return out


def _other_trials(sides: Mapping[str | None, Collection]) -> list[dict[str, Any]]:
    return [{"side": side, "path": str(r.path), "trial_id": r.trial_id, "trial": r.trial,
             "status": r.summary.get("status")}
            for side, coll in sides.items() for r in coll.summarised
            if not r.has_hops and r.hop_count_problem is None]


def _comparison(a: Mapping[str, Any], b: Mapping[str, Any], settings: BootstrapSettings,
                differs: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {"a": a["label"], "b": b["label"], "differs_in": differs,
                           "quantities": {}}
    for q in ("hop_count", "cog_jump_height_m"):
        xa = [t[q] for t in a["trials"] if t[q] is not None]
        xb = [t[q] for t in b["trials"] if t[q] is not None]
        da, db = describe(xa), describe(xb)
        diff = (da["mean"] - db["mean"]) if da["n"] and db["n"] else None
        out["quantities"][q] = {
            "a": {k: da[k] for k in ("n", "mean", "median")},
            "b": {k: db[k] for k in ("n", "mean", "median")},
            "mean_difference": diff, "mean_difference_ci": bootstrap_diff_ci(xa, xb, settings),
            "mann_whitney": mann_whitney(xa, xb, settings)}
    return out


def _pair_groups(groups: Sequence[Mapping[str, Any]]
                 ) -> tuple[list[tuple[Mapping[str, Any], Mapping[str, Any], list[str]]],
                            list[str]]:
    """Pair side-A with side-B groups of the same key; a lone group on each side is
    compared whatever differs (and the output says what). Returns (pairs, notes)."""
    def rest(g: Mapping[str, Any]) -> str:
        k = {x: y for x, y in g["key"].items() if x != "side"}
        return json.dumps(k, sort_keys=True)

    ga = [g for g in groups if g["key"]["side"] == "A"]
    gb = [g for g in groups if g["key"]["side"] == "B"]
    notes: list[str] = []
    if len(ga) == 1 and len(gb) == 1:
        ka, kb = ga[0]["key"], gb[0]["key"]
        differs = [d for d in GROUP_DIMENSIONS if ka[d] != kb[d]]
        differs += [k for k in ka["by"] if ka["by"].get(k) != kb["by"].get(k)]
        if differs:
            notes.append("A and B differ in " + ", ".join(DIMENSION_NAMES.get(d, d)
                                                          for d in differs)
                         + ": the comparison is across that difference (each side is one "
                           "group); make sure that is the question.")
        return [(ga[0], gb[0], differs)], notes
    bmap = {rest(g): g for g in gb}
    pairs: list[tuple[Mapping[str, Any], Mapping[str, Any], list[str]]] = [
        (g, bmap[rest(g)], []) for g in ga if rest(g) in bmap]
    paired = {rest(g) for g, _, _ in pairs}
    for g in ga + gb:
        if rest(g) not in paired:
            notes.append(f"no counterpart on the other side, not compared: {g['label']}")
    return pairs, notes


def build_report(coll: Collection, *, by: Sequence[str] = (), threshold: float = 5,
                 settings: BootstrapSettings | None = None,
                 compare_with: Collection | None = None) -> dict[str, Any]:
    """The whole ``stats`` result as a JSON-able dict (see the module doc).

    With ``compare_with``, ``coll`` is side A and ``compare_with`` side B: groups carry
    ``key.side`` and ``comparisons`` holds the two-sample results. Raises
    :class:`StatsInputError` for an unknown ``by`` key.
    """
    settings = settings or BootstrapSettings()
    sides: dict[str | None, Collection] = (
        {"A": coll, "B": compare_with} if compare_with is not None else {None: coll})
    all_records = [r for c in sides.values() for r in c.records]
    check_by_keys(all_records, by)
    groups = [_group_dict(g, threshold, settings) for g in _groups(sides, by)]
    report: dict[str, Any] = {
        "format": REPORT_FORMAT,
        "inputs": ({"patterns": coll.patterns} if compare_with is None else
                   {"A": coll.patterns, "B": compare_with.patterns}),
        "unmatched": [p for c in sides.values() for p in c.unmatched],
        "settings": {
            "threshold": threshold, "by": list(by),
            "bootstrap": settings.as_dict() | {
                "data": "one value per trial, trials in table order (start time)"},
            "std": "sample standard deviation (ddof=1)",
            "share_interval": "Wilson score, scipy.stats.binomtest(k, n)"
                              ".proportion_ci(method='wilson')",
            "cog_jump_height": "one value per trial: the summary's best hop",
        },
        "counts": {
            "trial_folders": len(all_records),
            "summarised": sum(len(c.summarised) for c in sides.values()),
            "with_hop_count": sum(len(g["trials"]) for g in groups),
            "not_summarised": sum(len(c.not_summarised) for c in sides.values()),
            "skipped_files": sum(len(c.skipped) for c in sides.values()),
            "duplicates": sum(len(d["dropped"]) for c in sides.values() for d in c.duplicates),
            "bad_hop_counts": sum(len(c.bad_hop_counts) for c in sides.values()),
            "groups": len(groups),
        },
        "duplicates": [d for c in sides.values() for d in c.duplicates],
        "bad_hop_counts": [b for c in sides.values() for b in c.bad_hop_counts],
        "groups": groups,
        "separation": _separation(groups, by),
        "other_trials": _other_trials(sides),
        "not_summarised": _not_summarised(sides),
        "skipped": [s for c in sides.values() for s in c.skipped],
    }
    if compare_with is not None:
        # the same trial on both sides (the same folder, or a copy: same trial_id)
        ids_a = {r.trial_id for r in coll.records}
        both = [str(r.path) for r in compare_with.records if r.trial_id in ids_a]
        pairs, notes = _pair_groups(groups)
        if both:
            notes.append(f"{len(both)} trial folder(s) are in both A and B: the samples "
                         "are not independent")
        report["comparisons"] = [_comparison(a, b, settings, d) for a, b, d in pairs]
        report["comparison_notes"] = notes
        report["overlap"] = both
    return report


# --------------------------------------------------------------------------- tables


@dataclass
class Table:
    """One table: a machine ``name`` (CSV ``section``), a title, the group it belongs to,
    column headers, raw row values, and a formatter per column for Markdown/LaTeX."""

    name: str
    title: str
    group: str
    columns: list[str]
    rows: list[list[Any]]
    fmt: list[Callable[[Any], str]]
    notes: list[str] = field(default_factory=list)
    wide: bool = False  # the paper's wide layout (Trial | 1 … N)
    row_fmt: list[list[Callable[[Any], str]]] | None = None  # per-row override of fmt
    text_columns: int = 1  # the first N columns are text (left-aligned); the rest numbers

    def formatted(self) -> list[list[str]]:
        """The rows as strings (Markdown/LaTeX)."""
        fmts = self.row_fmt or [self.fmt] * len(self.rows)
        return [[f(v) for f, v in zip(fr, r, strict=True)]
                for fr, r in zip(fmts, self.rows, strict=True)]


DASH = "—"


def _r(v: float, nd: int) -> str:
    s = f"{v:.{nd}f}"
    return s[1:] if s.startswith("-") and float(s) == 0 else s  # no "-0.000"


def _f(nd: int, unit: str = "") -> Callable[[Any], str]:
    def fmt(v: Any) -> str:
        return DASH if v is None else f"{_r(v, nd)}{unit}"
    return fmt


def _int(v: Any) -> str:
    return DASH if v is None else str(int(v))


def _txt(v: Any) -> str:
    return DASH if v is None or v == "" else str(v)


def _percent(v: Any) -> str:
    return DASH if v is None else f"{v * 100:.1f} %"


def _p(v: Any) -> str:
    if v is None:
        return DASH
    return f"{v:.3g}" if v >= 1e-4 else f"{v:.1e}"


def _ci(nd: int, scale: float = 1.0, unit: str = "") -> Callable[[Any], str]:
    def fmt(ci: Any) -> str:
        if not ci or ci.get("low") is None:
            return f"n/a ({ci.get('note')})" if ci and ci.get("note") else DASH
        s = f"[{_r(ci['low'] * scale, nd)}, {_r(ci['high'] * scale, nd)}]{unit}"
        return s + (f" ({ci['note']})" if ci.get("note") else "")
    return fmt


def _stats_rows(g: Mapping[str, Any]) -> list[list[Any]]:
    rows = []
    for q, name in (("hop_count", "hop count"), ("cog_jump_height_m", "CoG jump height [m]")):
        s = g[q]
        rows.append([name, s["n"], s["mean"], s["median"], s["std"], s["min"], s["max"],
                     s["mean_ci"], s["median_ci"]])
    return rows


#: hop counts to 2 decimals (min/max are whole), heights to the millimetre
_STATS_FMT = [[_txt, _int, _f(2), _f(2), _f(2), _int, _int, _ci(2), _ci(2)],
              [_txt, _int, _f(3), _f(3), _f(3), _f(3), _f(3), _ci(3), _ci(3)]]


def report_tables(report: Mapping[str, Any]) -> list[Table]:
    """The report as tables, in output order."""
    bs = report["settings"]["bootstrap"]
    pct = f"{bs['confidence_level'] * 100:g} %"
    thr = report["settings"]["threshold"]
    tables: list[Table] = []
    for g in report["groups"]:
        label = g["label"]
        trials = g["trials"]
        tables.append(Table(
            "hop_counts", "Continuous jumps (the number of times the leg left the ground)",
            label, ["Trial", *[str(t["index"]) for t in trials]],
            [["Number of continuous jumps", *[t["hop_count"] for t in trials]]],
            [_txt, *([_int] * len(trials))], wide=True))
        tables.append(Table(
            "apex_heights", "CoG heights of the best hop (shortfall = commanded − jump)",
            label, ["Trial", "commanded [m]", "take-off CoG [m]", "apex CoG [m]",
                    "CoG jump height [m]", "shortfall [m]"],
            [[t["index"], t["commanded_cog_height_m"], t["takeoff_cog_height_m"],
              t["apex_cog_height_m"], t["cog_jump_height_m"], t["shortfall_m"]]
             for t in trials],
            [_int, _f(2), _f(3), _f(3), _f(3), _f(3)]))
        tables.append(Table(
            "trials", "Trials", label, ["Trial", "trial_id", "seed", "status", "reason"],
            [[t["index"], t["trial_id"], t["seed"],
              t["status"] + (" (recovered)" if t["recovered"] else ""), t["status_reason"]]
             for t in trials],
            [_int, _txt, _int, _txt, _txt], text_columns=5))
        tables.append(Table(
            "statistics", f"Series statistics (std: sample; {pct} bootstrap intervals)",
            label, ["quantity", "n", "mean", "median", "std", "min", "max",
                    f"mean {pct} CI", f"median {pct} CI"],
            _stats_rows(g), _STATS_FMT[0], row_fmt=_STATS_FMT))
        th = g["threshold"]
        tables.append(Table(
            "threshold", f"Trials with ≥ {thr:g} hops", label,
            ["threshold", "trials ≥ threshold", "n", "share", f"Wilson {pct} CI"],
            [[th["threshold"], th["at_least"], th["n"], th["share"],
              {"low": th["wilson_low"], "high": th["wilson_high"], "note": None}
              if th["wilson_low"] is not None else None]],
            [lambda v: f"≥ {v:g}", _int, _int, _percent, _ci(1, 100.0, " %")]))
    for i, c in enumerate(report.get("comparisons", []), 1):
        rows = []
        for q, name in (("hop_count", "hop count"), ("cog_jump_height_m",
                                                     "CoG jump height [m]")):
            d = c["quantities"][q]
            mw = d["mann_whitney"]
            rows.append([name, d["a"]["n"], d["a"]["mean"], d["a"]["median"], d["b"]["n"],
                         d["b"]["mean"], d["b"]["median"], d["mean_difference"],
                         d["mean_difference_ci"], mw["u"], mw["p"], mw["method"]])
        hop_fmt = [_txt, _int, _f(2), _f(2), _int, _f(2), _f(2), _f(2), _ci(2), _f(1), _p,
                   _txt]
        m_fmt = [_txt, _int, _f(3), _f(3), _int, _f(3), _f(3), _f(3), _ci(3), _f(1), _p,
                 _txt]
        la, lb = c["a"].split(" · ", 1)[1], c["b"].split(" · ", 1)[1]  # without the side
        tables.append(Table(
            "compare", f"A vs B (mean difference A − B, {pct} bootstrap CI; "
                       "Mann–Whitney U of A, two-sided)",
            f"Comparison {i}: A vs B · {la}" if la == lb else
            f"Comparison {i}: A ({la}) vs B ({lb})",
            ["quantity", "A n", "A mean", "A median", "B n", "B mean", "B median",
             "mean A − B", f"{pct} CI", "U", "p", "p method"],
            rows, hop_fmt, row_fmt=[hop_fmt, m_fmt]))
    if report["not_summarised"]:
        tables.append(Table(
            "not_summarised", "Trial folders without a summary (no metrics)", "",
            ["folder", "trial", "backend", "seed", "status", "rows flushed", "to recover"],
            [[n["path"], n["trial"], n["backend"], n["seed"], n["status"], n["rows_flushed"],
              n["hint"]] for n in report["not_summarised"]],
            [_txt, _txt, _txt, _int, _txt, _int, _txt], text_columns=7))
    return tables


def _notes(report: Mapping[str, Any]) -> list[str]:
    c = report["counts"]
    bs = report["settings"]["bootstrap"]
    bits = [f"{c['with_hop_count']} with a hop count in {c['groups']} group(s)"]
    if report["other_trials"]:
        bits.append(f"{len(report['other_trials'])} without one (not hop trials)")
    if c.get("bad_hop_counts"):
        bits.append(f"{c['bad_hop_counts']} whose hop count is no count (negative, "
                    "non-integer or non-finite; named in the warnings, left out)")
    if c["not_summarised"]:
        bits.append(f"{c['not_summarised']} without a summary (killed or running)")
    notes = [f"Read {c['trial_folders']} trial folder(s): {', '.join(bits)}."
             + (f" Skipped {c['skipped_files']} unreadable or foreign file(s)/path(s) "
                "(named in the warnings)." if c["skipped_files"] else "")]
    if c.get("duplicates"):
        ids = sorted({d["trial_id"] for d in report["duplicates"]})
        notes.append(f"Each trial counted once: {c['duplicates']} more folder(s) held a trial "
                     f"already read (same trial_id, e.g. a backup copy: "
                     f"{', '.join(ids[:3])}{' …' if len(ids) > 3 else ''}); ignored.")
    if "A" in report["inputs"]:
        notes.append(f"Compared: A = {', '.join(report['inputs']['A'])}; "
                     f"B = {', '.join(report['inputs']['B'])}.")
    notes.append(report["separation"]["note"])
    notes.append(f"Intervals: bootstrap ({bs['implementation']}, method {bs['method']}, "
                 f"{bs['n_resamples']} resamples, seed {bs['seed']}, confidence "
                 f"{bs['confidence_level']:g}); share: {report['settings']['share_interval']}; "
                 f"std: {report['settings']['std']}; CoG jump height: "
                 f"{report['settings']['cog_jump_height']}.")
    small = [g["hop_count"]["n"] for g in report["groups"] if g["hop_count"]["n"] < 10]
    if small:
        mw = (", and a Mann–Whitney p-value cannot get small (3 vs 3: never below 0.1)"
              if report.get("comparisons") else "")
        notes.append(f"Few trials (a group has only {min(small)}): bootstrap intervals are "
                     f"too narrow below about 10 trials{mw}; the Wilson interval stays "
                     "valid.")
    if report["not_summarised"]:
        notes.append("Killed trials have no summary and no metrics; `ramiel-lab recover "
                     "FOLDER` merges what they flushed and writes one (stats never writes to "
                     "the folders it reads).")
    if report["other_trials"]:
        kinds = sorted({o["trial"] for o in report["other_trials"]})
        notes.append(f"Left out of the tables (no hop count): "
                     f"{len(report['other_trials'])} trial(s) of {', '.join(kinds)}.")
    notes.extend(report.get("comparison_notes", []))
    if report.get("unmatched"):
        notes.append("Matched nothing: " + ", ".join(report["unmatched"]))
    return notes


# --------------------------------------------------------------------------- renderers


def _chunks(t: Table, width: int = 20) -> list[Table]:
    """Split the paper's wide table into blocks of ``width`` trials."""
    n = len(t.columns) - 1
    if not t.wide or n <= width:
        return [t]
    out = []
    for s in range(0, n, width):
        sl = slice(1 + s, 1 + min(n, s + width))
        out.append(Table(t.name, t.title, t.group, [t.columns[0], *t.columns[sl]],
                         [[r[0], *r[sl]] for r in t.rows], [t.fmt[0], *t.fmt[sl]],
                         t.notes, t.wide, text_columns=t.text_columns))
    return out


def _clip(s: str, limit: int | None) -> str:
    return s[: limit - 1] + "…" if limit and len(s) > limit else s


def _md_cell(s: str, limit: int | None = None) -> str:
    return _clip(s.replace("\n", " "), limit).replace("|", "\\|")


def render_markdown(report: Mapping[str, Any], *, tables: Sequence[str] | None = None) -> str:
    """The report as Markdown. ``tables``: only the tables of these names (e.g.
    ``("hop_counts",)``, what a series prints when it ends), without the title and notes."""
    out = [] if tables is not None else ["# ramiel-lab stats", ""]
    if tables is None:
        out += [f"- {n}" for n in _notes(report)]
    current_group = None
    for big in report_tables(report):
        if tables is not None and big.name not in tables:
            continue
        for t in _chunks(big):
            if t.group != current_group:
                current_group = t.group
                if t.group:
                    out += ["", f"## {t.group}"]
                else:
                    out += [""]
            out += ["", f"**{t.title}**", ""]
            cells = [[_md_cell(c, 80 if t.name == "trials" else None) for c in r]
                     for r in t.formatted()]
            head = [_md_cell(c) for c in t.columns]
            widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h)
                      for i, h in enumerate(head)]
            num = [i >= t.text_columns for i in range(len(head))]
            out.append("| " + " | ".join(h.rjust(w) if n else h.ljust(w)
                                         for h, w, n in zip(head, widths, num, strict=True)) + " |")
            out.append("|" + "|".join(("-" * (w + 1) + ":") if n else ("-" * (w + 2))
                                      for w, n in zip(widths, num, strict=True)) + "|")
            for r in cells:
                out.append("| " + " | ".join(
                    c.rjust(w) if n else c.ljust(w)
                    for c, w, n in zip(r, widths, num, strict=True)) + " |")
    if not report["groups"]:
        out += ["", "No trial with a hop count."]
    if tables is not None:
        while out and not out[0]:
            out.pop(0)
    return "\n".join(out) + "\n"


_TEX = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
        "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
        "^": r"\textasciicircum{}", "≥": r"$\geq$", "−": r"$-$", "—": "---", "·": r"$\cdot$",
        "…": r"\ldots{}", "–": "--"}


def tex_escape(s: str) -> str:
    return "".join(_TEX.get(ch, ch) for ch in s)


def render_latex(report: Mapping[str, Any]) -> str:
    """booktabs tables in the paper's style (\\toprule/\\midrule/\\bottomrule); notes as
    comments. Needs ``\\usepackage{booktabs}``."""
    out = ["% ramiel-lab stats — needs \\usepackage{booktabs}"]
    out += [f"% {n}" for n in _notes(report)]
    for big in report_tables(report):
        for t in _chunks(big, 16):
            env = "table*" if t.wide and len(t.columns) > 9 else "table"
            caption = f"{t.title}. {t.group}" if t.group else t.title
            ncol = len(t.columns)
            spec = "l" * t.text_columns + ("c" if t.wide else "r") * (ncol - t.text_columns)
            head = " & ".join(tex_escape(c) for c in t.columns)
            out += ["", f"\\begin{{{env}}}[t]", "  \\begin{center}",
                    f"  \\caption{{{tex_escape(caption)}}}",
                    f"    \\begin{{tabular}}{{{spec}}} \\toprule",
                    f"      {head} \\\\ \\midrule"]
            body = [" & ".join(tex_escape(_clip(c, 60) if t.name == "trials" else c)
                               for c in r) for r in t.formatted()]
            for i, line in enumerate(body):
                end = " \\\\ \\bottomrule" if i == len(body) - 1 else " \\\\"
                out.append(f"      {line}{end}")
            if not body:
                out[-1] = out[-1].replace("\\midrule", "\\bottomrule")
            out += ["    \\end{tabular}", "  \\end{center}", f"\\end{{{env}}}"]
    return "\n".join(out) + "\n"


def _csv_value(v: Any) -> Any:
    if isinstance(v, dict):  # an interval
        if v.get("low") is None:
            return ""
        return f"{v['low']!r};{v['high']!r}"
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return v


def render_csv(report: Mapping[str, Any]) -> str:
    """Long format, one header: ``section,group,row,column,value`` (unrounded numbers;
    an interval is ``low;high``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["section", "group", "row", "column", "value"])
    for t in report_tables(report):
        for r in t.rows:
            row_label = r[0]
            for col, v in zip(t.columns[1:], r[1:], strict=True):
                w.writerow([t.name, t.group, row_label, col, _csv_value(v)])
    return buf.getvalue()


def render_json(report: Mapping[str, Any]) -> str:
    return json.dumps(report, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def render(report: Mapping[str, Any], fmt: str = "markdown") -> str:
    """The report in one of :data:`FORMATS`."""
    renderers: dict[str, Callable[[Mapping[str, Any]], str]] = {
        "markdown": render_markdown, "latex": render_latex, "csv": render_csv,
        "json": render_json}
    if fmt not in renderers:
        raise StatsInputError(f"unknown format {fmt!r}; valid: {', '.join(FORMATS)}")
    return renderers[fmt](report)

