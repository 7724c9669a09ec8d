"""Hop events and metrics from a logged time series — one function for every backend.

Lift-off / touchdown come from a boolean "foot on the ground" signal:
- ``source="contact"``: the simulator's foot-contact truth (column ``foot_contact``);
- ``source="detector"``: what the real robot can know — the controller's phase
  (``phase == "flight"``, decided from the estimated slide against x0, as in the paper),
  so ``foot on ground = not flight`` while the robot is off its landing legs.
Short blips (contact chatter at touchdown, phase flicker) are removed by requiring
``min_flight_s`` in the air and ``min_stance_s`` on the ground.

Per hop: ``takeoff_cog_height_m`` (CoG height at lift-off), ``apex_cog_height_m`` (max CoG
height before the next touchdown), ``cog_jump_height_m`` = apex − take-off (the paper's
definition). Hop count = number of lift-offs (the paper: times the leg left the ground).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pandas as pd

from .results import EVENT_COLUMNS  # one definition of the events.parquet contract


def _debounce(on_ground: np.ndarray, t: np.ndarray, min_flight_s: float,
              min_stance_s: float) -> np.ndarray:
    g = on_ground.copy()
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
                    g[i:j] = not value
                i = j
            else:
                i += 1
    return g


def ground_signal(ts: pd.DataFrame, source: Literal["contact", "detector"]) -> np.ndarray:
    if source == "contact":
        if "foot_contact" not in ts:
            raise ValueError("no foot_contact column (only simulated trials log contact truth)")
        return ts["foot_contact"].to_numpy(dtype=bool)
    if source == "detector":
        if "phase" not in ts:
            raise ValueError("no phase column")
        return ~(ts["phase"].astype(str).to_numpy() == "flight")
    raise ValueError(f"unknown event source {source!r}; valid: contact, detector")


def detect_hops(ts: pd.DataFrame, source: Literal["contact", "detector"] = "contact", *,
                min_flight_s: float = 0.03, min_stance_s: float = 0.02) -> pd.DataFrame:
    """A row per lift-off (EVENT_COLUMNS). ``touchdown_t`` is NaN if the log ends in the air."""
    if len(ts) == 0:
        return pd.DataFrame({c: pd.Series(dtype="int64" if c == "hop" else "float64")
                             for c in EVENT_COLUMNS})
    t = ts["t"].to_numpy(dtype=float)
    z = ts["cog_z"].to_numpy(dtype=float) if "cog_z" in ts else np.full(len(t), np.nan)
    g = _debounce(ground_signal(ts, source), t, min_flight_s, min_stance_s)
    lift = np.flatnonzero(g[:-1] & ~g[1:]) + 1  # first airborne sample
    rows = []
    for k, i in enumerate(lift):
        td = np.flatnonzero(g[i:])
        j = i + int(td[0]) if len(td) else len(g)
        seg = z[i:j]
        apex = float(np.nanmax(seg)) if np.isfinite(seg).any() else float("nan")
        take = float(z[i - 1])
        rows.append({"hop": k + 1, "liftoff_t": float(t[i]),
                     "touchdown_t": float(t[j]) if j < len(t) else float("nan"),
                     "takeoff_cog_height_m": take, "apex_cog_height_m": apex,
                     "cog_jump_height_m": apex - take})
    df = pd.DataFrame(rows, columns=EVENT_COLUMNS)
    return df.astype({"hop": "int64"} | {c: "float64" for c in EVENT_COLUMNS[1:]})


def hop_summary(events: pd.DataFrame) -> dict:
    """Summary columns: hop count and the best hop's heights (highest CoG jump)."""
    out = {"hop_count": int(len(events)), "takeoff_cog_height_m": None,
           "apex_cog_height_m": None, "cog_jump_height_m": None}
    ok = events.dropna(subset=["cog_jump_height_m"])
    if len(ok):
        best = ok.loc[ok["cog_jump_height_m"].idxmax()]
        out.update(takeoff_cog_height_m=float(best["takeoff_cog_height_m"]),
                   apex_cog_height_m=float(best["apex_cog_height_m"]),
                   cog_jump_height_m=float(best["cog_jump_height_m"]))
    return out
