"""The trials' shared truth-based fall check (ramiel_lab_trials.falls), on made-up truth."""

from __future__ import annotations

import math

import numpy as np
from ramiel_lab_trials.falls import TruthFalls, true_body_tilt_rad, truth_fall

from ramiel_lab.backend import SimTruth
from ramiel_lab.estimation import quat_from_roll_pitch


def _truth(z: float = 0.5, roll: float = 0.0, contact: bool = False) -> SimTruth:
    z3, z6 = np.zeros(3), np.zeros(6)
    return SimTruth(q=z3, qd=z3, foot_contact=True, cog_m=z3, body_pos_m=np.array([0, 0, z]),
                    body_quat=quat_from_roll_pitch(roll, 0.0), wire_tension_n=z6,
                    wire_path_m=z6, winding_m=z6, body_contact=contact)


def test_each_limit_and_its_default():
    assert truth_fall(_truth()) == ""  # no limits given: nothing counts but a contact
    assert truth_fall(_truth(contact=True)) == "body/landing legs touched the floor"
    assert truth_fall(_truth(z=0.2), min_body_height_m=0.22).startswith("body on the ground")
    assert truth_fall(_truth(z=0.5, contact=True), contact_below_m=0.4) == ""  # leg pipe
    assert truth_fall(_truth(contact=True), contact_below_m=-math.inf) == ""
    assert truth_fall(_truth(roll=0.3), max_body_tilt_rad=0.25) == "body tilt 0.300 rad"
    assert abs(true_body_tilt_rad(_truth(roll=0.3)) - 0.3) < 1e-12


def test_first_fall_is_kept_and_no_truth_is_no_fall():
    falls = TruthFalls()
    assert not falls.check(None, 1.0, "hold", max_body_tilt_rad=0.1)  # hardware
    assert not falls.check(_truth(), 1.0, "hold", max_body_tilt_rad=0.1)
    assert falls.check(_truth(roll=0.2), 1.234, "hold", max_body_tilt_rad=0.1)
    assert falls.reason == "truth: body tilt 0.200 rad at t=1.23 s (mode hold)"
    assert not falls.check(_truth(contact=True), 2.0, "sit")  # the first one stays
    assert falls.reason.startswith("truth: body tilt")
