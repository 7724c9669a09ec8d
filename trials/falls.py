"""Falls as the simulator's truth shows them: one check for every closed-loop trial.

Only simulation backends report truth (:attr:`ramiel_lab.backend.SensorReading.truth`), and
it never feeds the controller: the trials decide what the robot does from the estimates
alone. A trial hands every tick's truth to :meth:`TruthFalls.check`, which records the
first fall; once the trial has ended normally, that record makes its status ``fell`` with
the reason prefixed ``truth:``. On hardware (no truth) nothing is recorded.
"""

from __future__ import annotations

import math

from ramiel_lab.backend import SimTruth
from ramiel_lab.estimation import roll_pitch_rad

__all__ = ["TruthFalls", "true_body_tilt_rad", "truth_fall"]


def true_body_tilt_rad(truth: SimTruth) -> float:
    """Tilt of the true body attitude, hypot(roll, pitch) [rad]."""
    r, p = roll_pitch_rad(truth.body_quat)
    return math.hypot(r, p)


def truth_fall(truth: SimTruth, *, min_body_height_m: float = -math.inf,
               contact_below_m: float = math.inf,
               max_body_tilt_rad: float = math.inf) -> str:
    """Why the truth says the robot is down at this tick, '' if it is not.

    ``min_body_height_m``: the gimbal below this is the body on the ground.
    ``contact_below_m``: a body/landing-leg floor contact counts while the gimbal is below
    this (``-inf``: never; the contact flag also counts the leg pipe, which a hard landing
    presses into the floor far above the seated height).
    ``max_body_tilt_rad``: a true body tilt above this.
    """
    z = float(truth.body_pos_m[2])
    if z < min_body_height_m:
        return f"body on the ground (gimbal {z:.2f} m < {min_body_height_m} m)"
    if truth.body_contact and z < contact_below_m:
        return "body/landing legs touched the floor"
    if max_body_tilt_rad < math.inf:
        tilt = true_body_tilt_rad(truth)
        if tilt > max_body_tilt_rad:
            return f"body tilt {tilt:.3f} rad"
    return ""


class TruthFalls:
    """The first truth-based fall of one trial (``reason``, '' while there is none)."""

    def __init__(self) -> None:
        self.reason = ""

    def check(self, truth: SimTruth | None, t_s: float, phase: str, *,
              min_body_height_m: float = -math.inf, contact_below_m: float = math.inf,
              max_body_tilt_rad: float = math.inf) -> bool:
        """Check one tick with the limits of :func:`truth_fall`. Records and returns True
        on the first fall; a no-op without truth or once a fall is recorded."""
        if truth is None or self.reason:
            return False
        why = truth_fall(truth, min_body_height_m=min_body_height_m,
                         contact_below_m=contact_below_m, max_body_tilt_rad=max_body_tilt_rad)
        if why:
            self.reason = f"truth: {why} at t={t_s:.2f} s (mode {phase})"
        return bool(why)
