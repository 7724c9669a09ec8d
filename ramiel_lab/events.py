"""Hop events and metrics from a logged time series — one function for every backend.

Lift-off / touchdown come from a boolean "foot on the ground" signal:
- ``source="contact"``: the simulator's foot-contact truth (column ``foot_contact``);
- ``source="detector"``: what the real robot can know — the controller's phase
  (``phase == "flight"``, decided from the estimated slide against x0, as in the paper),
  so ``foot on ground = not flight`` while the robot is off its landing legs.
Short blips (contact chatter at touchdown, phase flicker) are removed by requiring
``min_flight_s`` in the air and ``min_stance_s`` on the ground; a "flight" whose CoG rises
less than ``min_jump_m`` (the foot lifted a millimetre by the wire pretension while the
robot sits) is no hop.

The hop trials take their events from ``source="detector"`` on every backend, with the
instants refined by the measured foot height (:func:`ramiel_lab.estimation.phase.
refine_events`: the controller's phase declares lift-off 6–14 ms early and touchdown
6–18 ms late) and the heights from the robot's own CoG; in simulation the contact
truth's hop sits beside each (:func:`with_truth_events`) and :func:`compare_events`
measures the difference (summary ``liftoff_error_ms``, ``touchdown_error_ms``).
See ``docs/events.md``.

Per hop: ``takeoff_cog_height_m`` (CoG height at lift-off), ``apex_cog_height_m`` (max CoG
height before the next touchdown), ``cog_jump_height_m`` = apex − take-off (the paper's
definition). Hop count = number of lift-offs (the paper: times the leg left the ground).

Every function takes a time series and events either as pandas DataFrames (analysis,
``recover``, the tests) or as column mappings (``{name: numpy array}``: what a single
run passes, so that a run never imports pandas, issue 15), and returns events of the
kind it was given (:func:`detect_hops`: a DataFrame for a DataFrame, else a
``dict`` of numpy columns) with the same values.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal, TypeAlias

import numpy as np

# one definition of the events.parquet contract
from .results.contract import EVENT_COLUMNS, EVENT_TRUTH_COLUMNS

if TYPE_CHECKING:
    import pandas as pd

#: a table: a DataFrame, or equal-length columns by name (numpy arrays), in order
Table: TypeAlias = "pd.DataFrame | Mapping[str, Any]"


def column(tab: Table, name: str, dtype: Any = float) -> np.ndarray:
    """Column ``name`` of ``tab`` as a numpy array of ``dtype`` (a DataFrame's through
    ``Series.to_numpy``, as before)."""
    x = tab[name]
    return x.to_numpy(dtype=dtype) if hasattr(x, "to_numpy") else np.asarray(x, dtype)


def n_rows(tab: Table) -> int:
    """Rows of ``tab`` (a column mapping's: its first column's length)."""
    if isinstance(tab, Mapping):
        return len(next(iter(tab.values()))) if tab else 0
    return len(tab)


def _copy(tab: Table) -> Any:
    """A copy to add columns to: a DataFrame's ``copy()``, a mapping as a new dict."""
    return dict(tab) if isinstance(tab, Mapping) else tab.copy()


def _names(tab: Table) -> list[str]:
    return list(tab.keys()) if isinstance(tab, Mapping) else list(tab.columns)


def _events_like(ts: Table, cols: dict[str, np.ndarray]) -> Any:
    """``cols`` as the events of ``ts``' kind: a DataFrame for a DataFrame."""
    if isinstance(ts, Mapping):
        return cols
    import pandas as pd

    return pd.DataFrame(cols)


def _debounce(on_ground: np.ndarray, t: np.ndarray, min_flight_s: float,
              min_stance_s: float) -> np.ndarray:
    # on lists: element access on numpy arrays costs ~100 ns each, and this walks every tick
    g = np.asarray(on_ground, bool).tolist()
    t = np.asarray(t, float).tolist()
    # fill short flights (False runs), then short stances (True runs)
    for value, min_len in ((False, min_flight_s), (True, min_stance_s)):
        n = len(g)
        i = 0
        while i < n:
            if g[i] == value:
                j = i
                while j < n and g[j] == value:
                    j += 1
                bounded = i > 0 and j < n  # a run touching the ends is kept
                if bounded and t[j - 1] - t[i] < min_len:
                    g[i:j] = [not value] * (j - i)
                i = j
            else:
                i += 1
    return np.array(g, bool)


def phases(ts: Table) -> np.ndarray:
    """The ``phase`` column as an array of str (a DataFrame's through ``astype(str)``)."""
    x = ts["phase"]
    return x.astype(str).to_numpy() if hasattr(x, "to_numpy") else np.asarray(x).astype(str)


def ground_signal(ts: Table, source: Literal["contact", "detector"]) -> np.ndarray:
    if source == "contact":
        if "foot_contact" not in ts:
            raise ValueError("no foot_contact column (only simulated trials log contact truth)")
        return column(ts, "foot_contact", bool)
    if source == "detector":
        if "phase" not in ts:
            raise ValueError("no phase column")
        return ~(phases(ts) == "flight")
    raise ValueError(f"unknown event source {source!r}; valid: contact, detector")


def detect_hops(ts: Table, source: Literal["contact", "detector"] = "contact", *,
                min_flight_s: float = 0.03, min_stance_s: float = 0.02,
                min_jump_m: float = 0.01, cog: str = "cog") -> Any:
    """A row per lift-off (EVENT_COLUMNS). ``touchdown_t`` is NaN if the log ends in the air.
    Heights from the column ``{cog}_z``: ``cog`` (the robot's own sensors, every backend)
    or ``cog_true`` (simulation truth).

    A "flight" whose CoG jump height is known and below ``min_jump_m`` is no hop (the
    foot lifted off the floor by the wire pretension while the robot is seated) and is
    dropped; with an unknown CoG (NaN) every flight counts."""
    if n_rows(ts) == 0:
        return _events_like(ts, {c: np.zeros(0, np.int64 if c == "hop" else np.float64)
                                 for c in EVENT_COLUMNS})
    t = column(ts, "t")
    zc = f"{cog}_z"
    z = column(ts, zc) if zc in ts else np.full(len(t), np.nan)
    g = _debounce(ground_signal(ts, source), t, min_flight_s, min_stance_s)
    lift = np.flatnonzero(g[:-1] & ~g[1:]) + 1  # first airborne sample
    rows: list[tuple[int, float, float, float, float, float]] = []
    for i in lift:
        td = np.flatnonzero(g[i:])
        j = i + int(td[0]) if len(td) else len(g)
        seg = z[i:j]
        apex = float(np.nanmax(seg)) if np.isfinite(seg).any() else float("nan")
        take = float(z[i - 1])
        if np.isfinite(apex) and np.isfinite(take) and apex - take < min_jump_m:
            continue
        rows.append((len(rows) + 1, float(t[i]),
                     float(t[j]) if j < len(t) else float("nan"), take, apex, apex - take))
    cols = list(zip(*rows, strict=True)) if rows else [()] * len(EVENT_COLUMNS)
    return _events_like(ts, {c: np.asarray(x, np.int64 if c == "hop" else np.float64)
                             for c, x in zip(EVENT_COLUMNS, cols, strict=True)})


def true_name(column: str) -> str:
    """The name of a height column's simulation-truth twin: ``apex_cog_height_m`` →
    ``apex_cog_height_true_m`` (the unit stays last)."""
    return column[:-2] + "_true_m" if column.endswith("_m") else column + "_true"


HEIGHT_COLUMNS = ("takeoff_cog_height_m", "apex_cog_height_m", "cog_jump_height_m")


def heights_from(ts: Table, events: Table, cog: str) -> Any:
    """The heights of the same hops (``events``' lift-offs and touchdowns) from another
    CoG column, ``{cog}_z``: take-off = the last sample before lift-off, apex = the
    highest one until touchdown (as :func:`detect_hops` does)."""
    out = _copy(events)
    t = column(ts, "t")
    zc = f"{cog}_z"
    z = column(ts, zc) if zc in ts else np.full(len(t), np.nan)
    take, apex = [], []
    for lo, td in zip(column(events, "liftoff_t"), column(events, "touchdown_t"),
                      strict=True):
        i = int(np.searchsorted(t, lo))
        j = int(np.searchsorted(t, td)) if np.isfinite(td) else len(t)
        seg = z[i:j]
        apex.append(float(np.nanmax(seg)) if np.isfinite(seg).any() else float("nan"))
        take.append(float(z[i - 1]) if i > 0 else float("nan"))
    out["takeoff_cog_height_m"] = np.asarray(take, float)
    out["apex_cog_height_m"] = np.asarray(apex, float)
    out["cog_jump_height_m"] = out["apex_cog_height_m"] - out["takeoff_cog_height_m"]
    return out


def with_true_heights(events: Table, true_events: Table) -> Any:
    """``events`` with ``true_events``' heights of the same hops beside its own
    (``…_true_m``, :func:`true_name`)."""
    out = _copy(events)
    for c in HEIGHT_COLUMNS:
        out[true_name(c)] = column(true_events, c)
    return out


def hop_summary(events: Table) -> dict:
    """Summary columns: hop count and the best hop's heights (highest CoG jump: the
    first such row, as ``idxmax``); with the truth's heights beside them (``…_true_m``)
    if ``events`` has them."""
    out: dict[str, Any] = {"hop_count": n_rows(events), "takeoff_cog_height_m": None,
           "apex_cog_height_m": None, "cog_jump_height_m": None}
    jump = column(events, "cog_jump_height_m")
    ok = ~np.isnan(jump)
    best = int(np.flatnonzero(ok)[np.argmax(jump[ok])]) if ok.any() else -1
    if best >= 0:
        out.update(takeoff_cog_height_m=float(column(events, "takeoff_cog_height_m")[best]),
                   apex_cog_height_m=float(column(events, "apex_cog_height_m")[best]),
                   cog_jump_height_m=float(jump[best]))
    if true_name("cog_jump_height_m") in events:
        for c in HEIGHT_COLUMNS:
            out[true_name(c)] = float(column(events, true_name(c))[best]) if best >= 0 \
                else None
    return out


def match_events(truth: Table, detected: Table, max_lag_s: float = 0.1) -> np.ndarray:
    """For each detected hop the index of its truth hop (nearest lift-off within
    ``max_lag_s``, each truth hop used once, in the truth's order), -1 if none."""
    lt = column(truth, "liftoff_t")
    ld = column(detected, "liftoff_t")
    match = np.full(len(ld), -1, int)
    for i, t in enumerate(lt):
        if len(ld) == 0:
            break
        d = np.abs(ld - t)
        d[match >= 0] = np.inf
        j = int(np.argmin(d))
        if d[j] <= max_lag_s:
            match[j] = i
    return match


def compare_events(truth: Table, detected: Table, max_lag_s: float = 0.1) -> dict:
    """Match detected hops to truth hops (:func:`match_events`).

    Returns ``matched`` (count), ``missed`` (truth hops without a detection), ``spurious``
    (detections without a truth hop), the mean lags detector − truth in ms of the matched
    lift-offs and touchdowns (NaN if none) and the largest absolute ones
    (``liftoff_lag_max_ms``, ``touchdown_lag_max_ms``)."""
    match = match_events(truth, detected, max_lag_s)
    j = np.flatnonzero(match >= 0)
    i = match[j]
    lag_lo = column(detected, "liftoff_t")[j] - column(truth, "liftoff_t")[i]
    lag_td = column(detected, "touchdown_t")[j] - column(truth, "touchdown_t")[i]
    lag_td = lag_td[np.isfinite(lag_td)]

    def _ms(x: np.ndarray, f: Any) -> float:
        return float(f(x) * 1e3) if len(x) else float("nan")

    return {"matched": len(j), "missed": int(n_rows(truth) - len(j)),
            "spurious": int(n_rows(detected) - len(j)),
            "liftoff_lag_ms": _ms(lag_lo, np.mean), "touchdown_lag_ms": _ms(lag_td, np.mean),
            "liftoff_lag_max_ms": _ms(np.abs(lag_lo), np.max),
            "touchdown_lag_max_ms": _ms(np.abs(lag_td), np.max)}


def with_truth_events(events: Table, true_events: Table, max_lag_s: float = 0.1) -> Any:
    """``events`` (the robot's) with the truth's hop beside each: its contact-timed
    lift-off and touchdown and its heights (``EVENT_TRUTH_COLUMNS`` of the results
    contract), matched by :func:`match_events`; NaN where the truth has no such hop."""
    out = _copy(events)
    match = match_events(true_events, events, max_lag_s)
    ok = match >= 0
    idx = np.where(ok, match, 0)
    for c in ("liftoff_t", "touchdown_t", *HEIGHT_COLUMNS):
        src = column(true_events, c)
        vals = src[idx] if len(src) else np.full(n_rows(events), np.nan)
        name = c + "_true" if c.endswith("_t") else true_name(c)
        out[name] = np.where(ok, vals, np.nan)
    assert tuple(_names(out)[len(_names(events)):]) == EVENT_TRUTH_COLUMNS
    return out


def drift_m(ts: Table, cog: str = "cog") -> float:
    """Largest horizontal distance of the CoG (``{cog}_x``, ``{cog}_y``: ``cog`` from the
    robot's sensors, ``cog_true`` the simulation's truth) from where it was at the first
    row. NaN if unknown."""
    cx, cy = f"{cog}_x", f"{cog}_y"
    if cx not in ts or cy not in ts or n_rows(ts) == 0:
        return float("nan")
    x = column(ts, cx)
    y = column(ts, cy)
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return float("nan")
    x, y = x[ok], y[ok]
    return float(np.max(np.hypot(x - x[0], y - y[0])))
