"""The hop-to-hop energy adaptation of the hopping controller (issue 14 item 4).

Under ``plant=lab`` the transit-point friction makes the force at the leg lower than the
commanded one; the paper's energy law alone let the true hop height decay from 0.29 m to
0.06 m over 8 hops. The adaptation (``controller.hop.energy_adapt_gain``) raises the stance's
energy target hop by hop from the controller's own lift-off energy estimate.

- unit: the offset's arithmetic (reference, deadband, bounds);
- simulation (plant=lab, the cable's pushes off, a seed that survives all 8 hops — the
  criterion is the issue's for trials that survive; seeds 40-42 fall in hop 7-8): every hop's
  TRUE CoG jump (events ``cog_jump_height_true_m``) within 20 % of the first with the
  adaptation, and without it a decay below 70 % (so the test sees the feature).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from ramiel_lab.control.hopping import G, HopController
from ramiel_lab.kinematics import WireKinematics
from ramiel_lab.robot import robot_params
from ramiel_lab.runner import compose_config, run_trial

#: a seed neither the fit (0-15, 100-115) nor other tests use, that survives 8 hops on
#: the merged plant (41 did before the T265 change; it now falls in its 8th)
SEED = 43


def _controller(**gains: float) -> HopController:
    cfg = compose_config([*(f"controller.hop.{k}={v}" for k, v in gains.items())])
    robot = robot_params(cfg.robot)
    return HopController(cfg.controller.hop, robot, WireKinematics(robot), 0.001,
                         height_m=0.4, hops=8)


def _liftoff(c: HopController, energy_j: float) -> None:
    """A lift-off at x_lo whose kinetic energy is ``energy_j`` (leg vertical)."""
    xd = float(np.sqrt(2.0 * energy_j / c.m_eff(c.x_lo)))
    c._adapt_energy(c.x_lo, xd, 1.0)


def test_adaptation_arithmetic():
    c = _controller(energy_adapt_gain=1.5, energy_adapt_deadband=0.1, energy_adapt_max_j=30.0)
    vdes = c.desired_slide_speed(1.0)
    e_des = 0.5 * c.m_eff(c.x_lo) * vdes * vdes
    # first lift-off short by 10 J: offset 1.5 x 10 (reference E_des)
    _liftoff(c, e_des - 10.0)
    assert c.energy_offset_j == pytest.approx(15.0, rel=1e-6)
    # later: the reference is the first hop's own energy (e_des - 10); 8 J short -> +12
    _liftoff(c, e_des - 18.0)
    assert c.energy_offset_j == pytest.approx(27.0, rel=1e-6)
    # inside the deadband (0.1 E_des): unchanged
    _liftoff(c, e_des - 10.0 - 0.05 * e_des)
    assert c.energy_offset_j == pytest.approx(27.0, rel=1e-6)
    # a big shortfall is capped at energy_adapt_max_j, an excess never goes below 0
    _liftoff(c, 0.2 * e_des)
    assert c.energy_offset_j == pytest.approx(30.0)
    _liftoff(c, 3.0 * e_des)
    assert c.energy_offset_j == 0.0
    assert len(c.liftoff_energy_j) == 5
    # off: it records, changes nothing
    off = _controller(energy_adapt_gain=0.0)
    _liftoff(off, 0.5 * e_des)
    assert off.energy_offset_j == 0.0 and len(off.liftoff_energy_j) == 1


def _true_jumps(tmp: Path, *overrides: str) -> list[float]:
    cfg = compose_config([f"results_dir={tmp}", "plant=lab",
                          "plant.tether.contact_impulse_std_ns=0", "trial=continuous_hop",
                          "trial.hops=8", f"seed={SEED}", *overrides])
    res = run_trial(cfg, echo=lambda *a: None)
    ev = pq.read_table(res.run_dir / "events.parquet").to_pandas()
    return [float(x) for x in ev["cog_jump_height_true_m"]]


@pytest.mark.slow  # two whole 8-hop trials under plant=lab
def test_lab_hops_keep_their_height(tmp_path: Path):
    """8 hops under plant=lab: every true jump within 20 % of the first; with the
    adaptation off the height decays (the issue, μ 0.24: 0.29 m -> 0.05 m; the fitted
    friction: 0.35 -> 0.20 m)."""
    on = _true_jumps(tmp_path / "on")
    print("\nadaptation on, true jumps:", np.round(on, 3))
    assert len(on) == 8
    ratios = np.array(on) / on[0]
    assert np.all((ratios >= 0.8) & (ratios <= 1.2)), ratios
    off = _true_jumps(tmp_path / "off", "controller.hop.energy_adapt_gain=0")
    print("adaptation off, true jumps:", np.round(off, 3))
    assert min(off) / off[0] < 0.7, off  # the criterion above fails without it


def test_paper_controller_reads_eq3_literally():
    """``controller/hop=paper`` (the controller the plant fit drives ``plant=lab`` with):
    eq. (3)'s masses, E and E_des with m_B alone, and ẋ_des = √(2gh)/cos α (our reading);
    the default picks up the resting leg (× M/m_B, DESIGN.md §5) and counts the spools'
    inertia in E. Nothing else differs."""
    cfgs = {name: compose_config([f"controller/hop={name}"]) for name in ("default", "paper")}
    robot = robot_params(cfgs["default"].robot)
    ctl = {name: HopController(c.controller.hop, robot, WireKinematics(robot), 0.001,
                               height_m=1.0, hops=1) for name, c in cfgs.items()}
    m_b, m_tot = float(robot.cfg.body.mass_kg), robot.total_mass_kg
    v = float(np.sqrt(2.0 * G * 1.0))
    assert ctl["paper"].desired_slide_speed(1.0) == pytest.approx(v, rel=1e-4)
    assert ctl["paper"].desired_slide_speed(0.9) == pytest.approx(v / 0.9, rel=1e-4)
    assert ctl["default"].desired_slide_speed(1.0) == pytest.approx(v * m_tot / m_b, rel=1e-4)
    x = ctl["paper"].x_lo - 0.2
    assert ctl["paper"].m_eff(x) == pytest.approx(m_b)
    assert ctl["default"].m_eff(x) > m_b + 0.1  # the spools' reflected inertia
    a, b = (dict(cfgs[n].controller.hop) for n in ("default", "paper"))
    assert {k for k in a if a[k] != b[k]} == {"use_spool_mass", "leg_pickup_compensation"}
