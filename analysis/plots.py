"""Figures from trial folders (matplotlib, Agg: no display needed; nothing global is set).

One trial — :func:`plot_run` writes into ``RUN/plots/`` (or a folder given):

* ``cog.png``: CoG height and horizontal CoG position over time, stance shaded orange and
  flight blue (the paper's figures; the phases are the controller's, from the ``phase``
  column);
* ``joints.png``: the joint estimates (EKF, ``q_est_*``) beside the simulator's truth
  (``q_true_*``) where the backend has one;
* ``tensions.png``: each wire's commanded and measured tension (``tension_cmd_*``,
  ``tension_meas_*``; the simulator's rope force ``tension_true_*`` too if logged).

A series — :func:`plot_series` (``ramiel-lab stats … --plots DIR``):

* ``hop_count_histogram.png``: trials per hop count, one bar colour per group;
* ``apex_per_hop.png``: apex CoG height and CoG jump height of every hop (events.parquet);
* ``commanded_vs_reached.png``: commanded vs reached CoG jump height per trial.

Every file is read with pyarrow, read-only; a killed trial is plotted from its parts.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from ._contract import SUMMARY_FILE
from .collect import TrialRecord, read_events, read_timeseries
from .tables import GROUP_DIMENSIONS, SOURCE_LABELS

__all__ = [
    "FLIGHT_COLOR",
    "PLOTS_DIR",
    "STANCE_COLOR",
    "plot_run",
    "plot_series",
    "shade_phases",
]

PLOTS_DIR = "plots"
STANCE_COLOR = "tab:orange"
FLIGHT_COLOR = "tab:blue"
_SHADE_ALPHA = {"stance": 0.22, "flight": 0.16}
JOINTS = ("roll", "pitch", "slide")
JOINT_UNITS = {"roll": "rad", "pitch": "rad", "slide": "m"}
N_WIRES = 6
DPI = 110
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "*")


def _col(t: pa.Table, name: str) -> np.ndarray | None:
    if name not in t.column_names:
        return None
    a = t.column(name).to_numpy(zero_copy_only=False)
    return a.astype(float) if a.dtype != object else a


def _runs(values: np.ndarray) -> list[tuple[int, int, Any]]:
    """(start, end exclusive, value) of each run of equal values."""
    if len(values) == 0:
        return []
    change = np.flatnonzero(values[1:] != values[:-1]) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, len(values)]
    return [(int(s), int(e), values[s]) for s, e in zip(starts, ends, strict=True)]


def shade_phases(ax: Axes, t: np.ndarray, phase: np.ndarray | None) -> bool:
    """Shade the ``stance`` (orange) and ``flight`` (blue) runs of ``phase``; True if any."""
    if phase is None or len(t) == 0:
        return False
    shaded = False
    for s, e, v in _runs(np.asarray(phase, dtype=object)):
        if v in ("stance", "flight"):
            t1 = t[e] if e < len(t) else t[-1]
            ax.axvspan(t[s], t1, color=STANCE_COLOR if v == "stance" else FLIGHT_COLOR,
                       alpha=_SHADE_ALPHA[v], lw=0, zorder=0)
            shaded = True
    return shaded


def _phase_legend() -> list[Patch]:
    return [Patch(color=STANCE_COLOR, alpha=0.4, label="stance"),
            Patch(color=FLIGHT_COLOR, alpha=0.35, label="flight"),
            Patch(facecolor="white", edgecolor="lightgray",
                  label="other phases (seated, push, landing)")]


def _groups_legend(fig: Figure, ax: Axes) -> None:
    """The series figures' legend (one entry per group), under the plot: never over data."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=1, fontsize=8,
                   frameon=False)


def _legend_below(fig: Figure, axes: Sequence[Axes]) -> None:
    """One figure legend under the plots: the lines of ``axes`` and the phase colours."""
    handles: list[Artist] = []
    labels: list[str] = []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    patches = _phase_legend()
    fig.legend([*handles, *patches], [*labels, *(str(p.get_label()) for p in patches)],
               loc="outside lower center", ncol=len(handles) + len(patches), fontsize=8,
               frameon=False)


def _summary(run: Path) -> dict[str, Any]:
    try:
        return pq.read_table(run / SUMMARY_FILE).to_pylist()[0]
    except Exception:  # noqa: BLE001 - killed trial (no summary) or unreadable: no title info
        return {}


def _title(run: Path, summary: Mapping[str, Any], source: str) -> str:
    if not summary:
        state = "killed (unrecovered), from the flushed parts" if source == "parts" \
            else "no summary"
        return f"{run.name} — {state}"
    bits = [str(summary.get("trial")), str(summary.get("backend")),
            f"seed {summary.get('seed')}", f"status {summary.get('status')}"]
    if summary.get("hop_count") is not None:
        n = summary["hop_count"]
        bits.append(f"{n} hop" + ("" if n == 1 else "s"))
    return f"{summary.get('trial_id', run.name)}\n" + " · ".join(bits)


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    return path


def plot_run(run: Path, out_dir: Path | None = None) -> tuple[list[Path], list[str]]:
    """Write the trial's PNGs; returns (files written, warnings). ``out_dir`` defaults to
    ``RUN/plots/``. Raises FileNotFoundError/ValueError if there is no readable series."""
    run = Path(run)
    ts, source = read_timeseries(run)
    summary = _summary(run)
    out = Path(out_dir) if out_dir is not None else run / PLOTS_DIR
    warns: list[str] = []
    written: list[Path] = []
    t = _col(ts, "t")
    if t is None or len(t) == 0:  # before the folder is made: no empty plots/ left behind
        raise ValueError(f"{run}: the time series has no rows (or no 't' column): nothing "
                         "to plot")
    out.mkdir(parents=True, exist_ok=True)
    phase = _col(ts, "phase")
    title = _title(run, summary, source)
    if phase is None:
        warns.append(f"{run}: no 'phase' column; plots are not shaded")

    # ---- CoG height and horizontal position ----
    if _col(ts, "cog_z") is not None:
        fig = Figure(figsize=(10, 6.2), layout="constrained")
        ax_z, ax_xy = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
        for ax in (ax_z, ax_xy):
            shade_phases(ax, t, phase)
        ax_z.plot(t, _col(ts, "cog_z"), color="black", lw=1.4, label="cog_z")
        if (zt := _col(ts, "cog_true_z")) is not None:
            ax_z.plot(t, zt, color="dimgray", ls="--", lw=1.0, label="cog_true_z")
        ax_z.set_ylabel("CoG height [m]")
        for name, color in (("cog_x", "tab:purple"), ("cog_y", "tab:green")):
            if (v := _col(ts, name)) is not None:
                ax_xy.plot(t, v, color=color, lw=1.2, label=name)
            true_name = name.replace("cog_", "cog_true_")
            if (v := _col(ts, true_name)) is not None:
                ax_xy.plot(t, v, color=color, ls="--", lw=0.9, label=true_name)
        ax_xy.set_ylabel("horizontal CoG [m]")
        ax_xy.set_xlabel("t [s]")
        for ax in (ax_z, ax_xy):
            ax.grid(alpha=0.3)
            ax.set_xlim(t[0], t[-1])
        _legend_below(fig, [ax_z, ax_xy])
        fig.suptitle(title, fontsize=10)
        written.append(_save(fig, out / "cog.png"))
    else:
        warns.append(f"{run}: no cog_z column; cog.png not written")

    # ---- joints: estimate beside truth (and their difference) ----
    est_or_none = {j: _col(ts, f"q_est_{j}") for j in JOINTS}
    est = {j: v for j, v in est_or_none.items() if v is not None}
    if len(est) == len(JOINTS):
        truth_or_none = {j: _col(ts, f"q_true_{j}") for j in JOINTS}
        truth = {j: v for j, v in truth_or_none.items() if v is not None}
        has_truth = len(truth) == len(JOINTS)
        fig = Figure(figsize=(12 if has_truth else 10, 7.5), layout="constrained")
        grid = fig.subplots(3, 2 if has_truth else 1, sharex=True, squeeze=False,
                            width_ratios=[3, 2] if has_truth else None)
        scale = {"rad": (1e3, "mrad"), "m": (1e3, "mm")}
        for row, j in enumerate(JOINTS):
            ax = grid[row, 0]
            shade_phases(ax, t, phase)
            if has_truth:
                ax.plot(t, truth[j], color="black", lw=1.6, label="simulator truth")
            ax.plot(t, est[j], color="tab:red", lw=1.0, ls="--", label="estimate (EKF)")
            ax.set_ylabel(f"{j} [{JOINT_UNITS[j]}]")
            if has_truth:
                k, unit = scale[JOINT_UNITS[j]]
                ax_e = grid[row, 1]
                shade_phases(ax_e, t, phase)
                ax_e.plot(t, (est[j] - truth[j]) * k, color="tab:red", lw=0.8)
                ax_e.axhline(0, color="black", lw=0.6)
                ax_e.set_ylabel(f"estimate − truth [{unit}]")
                if row == 0:
                    ax_e.set_title("estimation error", fontsize=9)
        if has_truth:
            grid[0, 0].set_title("joint estimate and simulator truth", fontsize=9)
        for ax in grid.flat:
            ax.grid(alpha=0.3)
            ax.set_xlim(t[0], t[-1])
        for ax in grid[-1, :]:
            ax.set_xlabel("t [s]")
        _legend_below(fig, [grid[0, 0]])
        fig.suptitle(title + ("" if has_truth else "\n(no simulator truth on this backend)"),
                     fontsize=10)
        written.append(_save(fig, out / "joints.png"))
    else:
        warns.append(f"{run}: no q_est_* columns; joints.png not written")

    # ---- wire tensions: commanded and measured ----
    if _col(ts, "tension_cmd_0") is not None or _col(ts, "tension_meas_0") is not None:
        fig = Figure(figsize=(12, 7.5), layout="constrained")
        axes = fig.subplots(3, 2, sharex=True, sharey=True)
        for i in range(N_WIRES):
            ax = axes[i % 3, i // 3]
            shade_phases(ax, t, phase)
            for name, kw in ((f"tension_cmd_{i}", {"color": "tab:red", "lw": 1.0,
                                                    "label": "commanded"}),
                             (f"tension_meas_{i}", {"color": "black", "lw": 0.8,
                                                     "label": "measured (motor current)"}),
                             (f"tension_true_{i}", {"color": "tab:green", "lw": 0.8,
                                                     "ls": "--", "label": "rope (truth)"})):
                if (v := _col(ts, name)) is not None:
                    ax.plot(t, v, **kw)
            role = "lifts (extends the leg)" if i < 3 else "retracts the leg"
            ax.set_title(f"wire {i} — {role}", fontsize=9)
            ax.grid(alpha=0.3)
            ax.set_xlim(t[0], t[-1])
        for ax in axes[:, 0]:
            ax.set_ylabel("tension [N]")
        for ax in axes[-1, :]:
            ax.set_xlabel("t [s]")
        _legend_below(fig, [axes[0, 0]])
        fig.suptitle(title, fontsize=10)
        written.append(_save(fig, out / "tensions.png"))
    else:
        warns.append(f"{run}: no tension_* columns; tensions.png not written")
    return written, warns


# --------------------------------------------------------------------------- series


def _short_labels(groups: Sequence[Mapping[str, Any]]) -> tuple[list[str], str]:
    """Per group only what tells the groups apart; the common part as a subtitle."""
    def parts(g: Mapping[str, Any]) -> list[tuple[str, str]]:
        k = g["key"]
        out = [("side", k["side"] or "")]
        prefix = {"robot_instance": "robot ", "plant": "plant "}
        out += [(d, SOURCE_LABELS.get(k[d], k[d]) if d == "event_source" else
                 f"{prefix.get(d, '')}{k.get(d, 'unknown')}")
                for d in GROUP_DIMENSIONS]
        out += [(key, f"{key}={v}") for key, v in (k.get("by") or {}).items()]
        return out

    all_parts = [parts(g) for g in groups]
    if not all_parts:
        return [], ""
    varying = {name for i, (name, _) in enumerate(all_parts[0])
               if len({p[i][1] for p in all_parts}) > 1}
    common = " · ".join(v for name, v in all_parts[0] if name not in varying and v)
    labels = [" · ".join(v for name, v in p if name in varying and v) or "all trials"
              for p in all_parts]
    return labels, common


def _wrap(s: str, width: int = 110) -> str:
    return "\n".join(textwrap.wrap(s, width)) if s else ""


def plot_series(records: Sequence[TrialRecord], report: Mapping[str, Any], out_dir: Path
                ) -> tuple[list[Path], list[str]]:
    """The series figures for a ``stats`` report; returns (files written, warnings)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    groups = report["groups"]
    labels, common = _short_labels(groups)
    subtitle = _wrap(common)
    colors = [f"C{i % 10}" for i in range(len(groups))]
    markers = [_MARKERS[i % len(_MARKERS)] for i in range(len(groups))]
    by_path = {str(r.path): r for r in records}
    warns: list[str] = []
    written: list[Path] = []
    thr = report["settings"]["threshold"]

    # ---- hop-count histogram ----
    fig = Figure(figsize=(9, 5), layout="constrained")
    ax = fig.subplots()
    hops_all = [t["hop_count"] for g in groups for t in g["trials"] if t["hop_count"] is not None]
    top = max([*hops_all, thr, 1])
    xs = np.arange(0, top + 1)
    width = 0.8 / max(1, len(groups))
    for i, g in enumerate(groups):
        h = [t["hop_count"] for t in g["trials"] if t["hop_count"] is not None]
        counts = [h.count(int(x)) for x in xs]
        ax.bar(xs - 0.4 + width * (i + 0.5), counts, width=width, color=colors[i],
               label=f"{labels[i]} (n={len(h)})", edgecolor="white", lw=0.5)
    ax.axvline(thr - 0.5, color="black", ls=":", lw=1.2, label=f"≥ {thr:g} hops to the right")
    ax.set_xticks(xs)
    ax.set_xlabel("number of continuous jumps (times the leg left the ground)")
    ax.set_ylabel("trials")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(axis="y", alpha=0.3)
    _groups_legend(fig, ax)
    fig.suptitle("Hop count per trial" + (f"\n{subtitle}" if subtitle else ""), fontsize=10)
    written.append(_save(fig, out / "hop_count_histogram.png"))

    # ---- apex height per hop (events.parquet) ----
    fig = Figure(figsize=(9, 6.5), layout="constrained")
    ax_a, ax_j = fig.subplots(2, 1, sharex=True)
    any_events = False
    max_hop = 1
    for i, g in enumerate(groups):
        first = True
        for t in g["trials"]:
            rec = by_path.get(t["path"])
            if rec is None:
                continue
            ev, w = read_events(rec)
            if w:
                warns.append(w)
            if ev is None or ev.num_rows == 0:
                continue
            hop = ev.column("hop").to_numpy(zero_copy_only=False).astype(float)
            apex = ev.column("apex_cog_height_m").to_numpy(zero_copy_only=False).astype(float)
            jump = ev.column("cog_jump_height_m").to_numpy(zero_copy_only=False).astype(float)
            kw = {"color": colors[i], "marker": markers[i], "ms": 6, "lw": 1.0, "alpha": 0.8,
                  "mfc": "none", "mew": 1.3}
            ax_a.plot(hop, apex, label=labels[i] if first else None, **kw)
            ax_j.plot(hop, jump, **kw)
            first = False
            any_events = True
            max_hop = max(max_hop, int(np.nanmax(hop)))
    ax_a.set_ylabel("apex CoG height [m]")
    ax_j.set_ylabel("CoG jump height [m]")
    ax_j.set_xlabel("hop")
    ax_j.set_xticks(np.arange(1, max_hop + 1))
    for ax in (ax_a, ax_j):
        ax.grid(alpha=0.3)
    if any_events:
        _groups_legend(fig, ax_a)
    else:
        ax_a.text(0.5, 0.5, "no events.parquet with hops", ha="center", va="center",
                  transform=ax_a.transAxes)
    fig.suptitle("Apex height per hop (one line per trial)"
                 + (f"\n{subtitle}" if subtitle else ""), fontsize=10)
    written.append(_save(fig, out / "apex_per_hop.png"))

    # ---- commanded vs reached ----
    fig = Figure(figsize=(6.5, 7.5), layout="constrained")
    ax = fig.subplots()
    lim = 0.0
    for i, g in enumerate(groups):
        pts = [(t["commanded_cog_height_m"], t["cog_jump_height_m"]) for t in g["trials"]
               if t["commanded_cog_height_m"] is not None and t["cog_jump_height_m"] is not None]
        if not pts:
            continue
        c, r = zip(*pts, strict=True)
        ax.scatter(c, r, marker=markers[i], s=30 + 40 * (len(groups) - i), facecolors="none",
                   edgecolors=colors[i], lw=1.5, label=f"{labels[i]} (n={len(pts)})",
                   zorder=3)
        lim = max(lim, *c, *r)
    lim = max(0.1, lim) * 1.1 if math.isfinite(lim) else 1.0
    ax.plot([0, lim], [0, lim], color="gray", ls="--", lw=1, label="reached = commanded")
    ax.set_xlim(0, lim)
    ax.set_ylim(0, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("commanded CoG jump height [m]")
    ax.set_ylabel("reached CoG jump height [m] (best hop)")
    ax.grid(alpha=0.3)
    _groups_legend(fig, ax)
    fig.suptitle("Commanded vs reached jump height" + (f"\n{_wrap(common, 60)}" if common
                                                        else ""), fontsize=10)
    written.append(_save(fig, out / "commanded_vs_reached.png"))
    return written, warns
