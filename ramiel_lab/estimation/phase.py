"""The robot's own lift-off / touchdown detector: the events of every hop trial.

What the robot can measure of its foot: the hop controller's phase (flight from the
*estimated* slide against x₀, :mod:`ramiel_lab.control.hopping`) and the foot's height,
from the T265 pose and the joint estimate (:func:`foot_height_m`, logged every tick as
``foot_height_est_m``). No simulator truth.

The controller's phase is a control decision, not a contact sensor: it declares flight
6–14 ms before the foot leaves (stance ends at x̂ = x₀ − 0.02 m, the foot leaves once the
slide PD has stopped the leg) and touchdown 6–18 ms after it lands (the ground must push
the held leg in by 1 cm). Heights taken at those instants are biased: the CoG still
rises at 4–6 m/s at the declared lift-off (2–4 cm low take-off). :func:`refine_events`
therefore moves each of the controller's instants to where the measured foot height
crosses the ground: lift-off = the first sample, near the declared one, from which the
foot stays more than ``rise_m`` above its stance height (the median over the stance
before); touchdown = the first sample after the apex at which it is back within
``rise_m``. Where the foot height is unknown (NaN: no T265, no estimate) the controller's
instant stays. docs/events.md has the measured errors against the simulator's contact.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["FOOT_HEIGHT_COLUMN", "FootHeight", "foot_height_m", "refine_events"]

#: the time-series column of :func:`foot_height_m` (hop trials, every backend)
FOOT_HEIGHT_COLUMN = "foot_height_est_m"


class FootHeight:
    """The foot-sphere centre's height in the world from the robot's own estimates: the
    measured CoG height (T265 + joint estimate) plus the foot's offset from the CoG at the
    estimated joints, turned by the T265's attitude (the same as the CoG's)."""

    def __init__(self, robot: Any) -> None:
        from ..kinematics import CogModel

        self.cog = CogModel(robot)
        self._body_l, self._leg, self._com_z = self.cog.terms
        self.foot_z_leg_m = float(robot.cfg.leg.foot_z_m)  # leg frame (negative)

    def __call__(self, cog_z_m: float, q: Any, quat: Any) -> float:
        # :func:`foot_height_m` with :meth:`CogModel.body_frame_xyz` inlined, the same
        # operations on the same floats: the hop trial logs it every tick (issue 15)
        r, p, s = np.asarray(q, float).tolist()[:3]
        w, x, y, z = np.asarray(quat, float).tolist()
        length = s - self.foot_z_leg_m
        cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
        fx, fy, fz = -sp * length, sr * cp * length, -cr * cp * length
        zl = (self._com_z - s) * self._leg
        bx, by, bz = self._body_l
        dx, dy, dz = fx - (bx + sp * zl), fy - (by + -sr * cp * zl), fz - (bz + cr * cp * zl)
        return float(cog_z_m) + (2 * (x * z - w * y) * dx + 2 * (y * z + w * x) * dy
                                 + (1 - 2 * (x * x + y * y)) * dz)


def foot_height_m(cog: Any, foot_z_leg_m: float, cog_z_m: float, q: Any, quat: Any) -> float:
    """``cog_z_m`` + ẑ·R(quat)·(p_foot(q) − c(q)); p_foot = (s − foot_z)·d(roll, pitch),
    d the leg's downward axis in the body frame (as the hop controller writes it)."""
    r, p, s = (float(v) for v in np.asarray(q, float).tolist()[:3])
    w, x, y, z = (float(v) for v in np.asarray(quat, float).tolist())
    length = s - foot_z_leg_m
    cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
    fx, fy, fz = -sp * length, sr * cp * length, -cr * cp * length
    cx, cy, cz = cog.body_frame_xyz((r, p, s))
    dx, dy, dz = fx - cx, fy - cy, fz - cz
    # the z row of R(quat)
    return float(cog_z_m) + (2 * (x * z - w * y) * dx + 2 * (y * z + w * x) * dy
                             + (1 - 2 * (x * x + y * y)) * dz)


def refine_events(ts: Any, events: Any, *, rise_m: float = 0.005, search_s: float = 0.03,
                  ground_window_s: float = 0.05) -> Any:
    """``events`` (the controller's lift-offs and touchdowns, :func:`ramiel_lab.events.
    detect_hops` with ``source="detector"``) with each instant moved to where the foot
    height (column :data:`FOOT_HEIGHT_COLUMN`) crosses ``rise_m`` above the ground.

    * ground: the median foot height over the ``ground_window_s`` before the declared
      lift-off (the stance; the floor under the foot);
    * lift-off: within ± ``search_s`` of the declared one, the first sample from which the
      foot stays above ground + ``rise_m`` up to the declared lift-off + ``search_s``;
    * touchdown: from the flight's highest foot sample on, the first sample at or below
      ground + ``rise_m``, within ``search_s`` of the declared touchdown either way.

    An instant is kept as declared where the signal is missing or does not cross in its
    window. Heights are not touched: take them again at the new instants
    (:func:`ramiel_lab.events.heights_from`).

    ``ts`` and ``events``: DataFrames, or column mappings (a run's, without pandas); the
    result is of ``events``' kind."""
    from ..events import column, n_rows

    if FOOT_HEIGHT_COLUMN not in ts or n_rows(events) == 0:
        return events
    t = column(ts, "t")
    f = column(ts, FOOT_HEIGHT_COLUMN)
    out = dict(events) if isinstance(events, Mapping) else events.copy()
    lifts, tds = [], []
    for lo, td in zip(column(events, "liftoff_t"), column(events, "touchdown_t"),
                      strict=True):
        new_lo, new_td = lo, td
        i = int(np.searchsorted(t, lo))
        g0 = np.flatnonzero((t >= lo - ground_window_s) & (t < lo))
        ground = float(np.nanmedian(f[g0])) if len(g0) and np.isfinite(f[g0]).any() else math.nan
        if math.isfinite(ground):
            up = f > ground + rise_m  # NaN compares False: not up
            a = int(np.searchsorted(t, lo - search_s))
            b = int(np.searchsorted(t, lo + search_s))
            # the first sample of the last "not up" → "up" step before b that stays up
            stay = up[a:b + 1]
            if len(stay) and stay[-1]:
                down = np.flatnonzero(~stay)
                k = a + (int(down[-1]) + 1 if len(down) else 0)
                if k > a:  # it was down at the window's start: a real crossing
                    new_lo = float(t[k])
            if math.isfinite(td):
                j_td = int(np.searchsorted(t, td))
                seg = f[i:j_td + 1]
                top = i + int(np.nanargmax(seg)) if np.isfinite(seg).any() else -1
                if top >= 0 and f[top] > ground + rise_m:  # the foot was in the air
                    c = int(np.searchsorted(t, td - search_s))
                    d = int(np.searchsorted(t, td + search_s))
                    lo_k = max(top, c)
                    near = np.flatnonzero(f[lo_k:d + 1] <= ground + rise_m)
                    if len(near):
                        new_td = float(t[lo_k + int(near[0])])
        lifts.append(new_lo)
        tds.append(new_td)
    out["liftoff_t"] = np.asarray(lifts, float)
    out["touchdown_t"] = np.asarray(tds, float)
    return out
