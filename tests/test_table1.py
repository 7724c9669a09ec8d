"""The simulator against the paper's Table I (DESIGN.md §1), measured in MuJoCo."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ramiel_lab.backend import Command
from ramiel_lab.robot import N_WIRES
from ramiel_lab_plugins.mujoco.model import ModelIndex, build_model


@pytest.fixture(scope="module")
def posed(robot, backend_cfg):
    m = build_model(robot, backend_cfg)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)  # qpos0: roll = pitch = slide = 0
    return m, d, ModelIndex.of(m, robot)


def _composite_inertia(m, d, bodies):
    """Mass, CoM and 3x3 inertia (world axes, about the CoM) of a set of bodies."""
    mass = m.body_mass[bodies]
    com = (mass[:, None] * d.xipos[bodies]).sum(0) / mass.sum()
    total = np.zeros((3, 3))
    for b in bodies:
        r = d.ximat[b].reshape(3, 3)
        own = r @ np.diag(m.body_inertia[b]) @ r.T
        dv = d.xipos[b] - com
        total += own + m.body_mass[b] * (dv @ dv * np.eye(3) - np.outer(dv, dv))
    return mass.sum(), com, total


def _subtree(m, root):
    out = [root]
    for b in range(m.nbody):
        p = b
        while p > 0 and b != root:
            p = m.body_parentid[p]
            if p == root:
                out.append(b)
                break
    return sorted(set(out))


def test_masses(posed, robot):
    m, d, ix = posed
    total = m.body_subtreemass[ix.body]
    leg = m.body_subtreemass[ix.leg]
    print(f"\nmass: total {total:.6f} kg, body {total - leg:.6f} kg, leg {leg:.6f} kg")
    assert total == pytest.approx(10.3, abs=1e-9)
    assert leg == pytest.approx(robot.cfg.leg.mass_kg, abs=1e-12) == 0.5
    assert total - leg == pytest.approx(9.8, abs=1e-9)


def test_inertias(posed, robot):
    m, d, ix = posed
    body_parts = [b for b in _subtree(m, ix.body) if b not in _subtree(m, ix.leg)]
    mass, com, inertia = _composite_inertia(m, d, body_parts)
    com_body = d.xpos[ix.body] + np.asarray(robot.cfg.body.com_m)
    print(f"\nbody inertia diag {np.diag(inertia)}, max off-diag "
          f"{np.abs(inertia - np.diag(np.diag(inertia))).max():.2e}; leg {m.body_inertia[ix.leg]}")
    assert mass == pytest.approx(9.8, abs=1e-9)
    np.testing.assert_allclose(com, com_body, atol=1e-12)
    np.testing.assert_allclose(inertia, 0.225 * np.eye(3), atol=1e-9)
    np.testing.assert_allclose(m.body_inertia[ix.leg][:2], [0.074, 0.074], rtol=1e-12)


def test_joint_ranges_in_radians_and_stroke(posed):
    m, d, ix = posed
    for name in ("roll", "pitch"):
        np.testing.assert_allclose(m.joint(name).range, [-0.79, 0.79], rtol=0, atol=0)
    np.testing.assert_allclose(m.joint("slide").range, [0.0, 0.8], rtol=0, atol=0)
    assert m.joint("slide").range[1] - m.joint("slide").range[0] == pytest.approx(0.8)


def test_gimbal_really_reaches_079_rad(make_backend):
    """The degrees trap: push the leg over in the jig-free gimbal and see where it stops."""
    be = make_backend()
    be.attach_jig(np.zeros(3))
    d, ix = be.data, be.idx
    d.eq_active[ix.eq_joint] = 0  # body still welded, gimbal and slide free
    d.qfrc_applied[ix.joint_dof[0]] = 20.0  # N m about roll
    d.qfrc_applied[ix.joint_dof[1]] = -20.0
    be.enable()
    for _ in range(500):
        be.step()
    q = be.read().truth.q
    print(f"\ngimbal stops at roll {q[0]:.4f}, pitch {q[1]:.4f} rad")
    assert q[0] == pytest.approx(0.79, abs=0.01) and q[1] == pytest.approx(-0.79, abs=0.01)


def test_50A_on_held_leg_gives_230N(make_backend, robot):
    be = make_backend()
    be.attach_jig(np.array([0.0, 0.0, 0.4]))
    be.enable()
    cur = np.zeros(N_WIRES)
    measured, elongation = [], []
    for i in range(N_WIRES):
        cur[:] = 0.0
        cur[i] = 1.0  # take up the slack gently (a 50 A jerk on a slack rope snaps it)
        be.command(Command.currents(cur))
        for _ in range(300):
            be.step()
        for a in np.linspace(1.0, 50.0, 50):
            cur[i] = a
            be.command(Command.currents(cur))
            be.step()
        for _ in range(100):
            be.step()
        r = be.read()
        measured.append(r.tension_meas_n[i])
        assert r.current_a[i] == pytest.approx(50.0)
        path = r.truth.wire_path_m[i]
        elongation.append((r.truth.winding_m[i] + path - be.idx.l_ref_m[i]) / path)
        be.command(Command.zero())
        for _ in range(50):
            be.step()
    print(f"\n50 A on a held leg: rope tension {np.round(measured, 3)} N, "
          f"elongation {np.round(np.asarray(elongation) * 100, 2)} %")
    np.testing.assert_allclose(measured, 230.0, rtol=0.03)
    # Table I: ~1 % elongation at 230 N. The model's rope is stiffer (0.06-0.1 %, see
    # plugins/mujoco/README.md); it must stretch, and never more than the real wire.
    el = np.asarray(elongation)
    assert np.all((el > 0.0) & (el < robot.cfg.wire.elongation_at_max_tension * 1.5))
    assert be.faults == ()


def test_free_spool_speed_no_load_and_at_50A(make_backend, robot):
    """Free spool at 70 V: ~15 m/s at no load; loaded so that it draws 50 A, the speed
    where the current limit meets the voltage limit, ~10.7 m/s."""
    be = make_backend()
    be.enable()
    i = 0
    be.cut_wire(i, "removed for the spool test")  # no rope: unlimited spool travel
    cur = np.zeros(N_WIRES)
    cur[i] = 50.0
    be.command(Command.currents(cur))
    for _ in range(150):  # 150 ms
        be.step()
    r = be.read()
    v_free = r.winding_speed_mps[i]
    # load: the force the motor makes at 50 A, minus the spool's Coulomb friction
    load = 50.0 * robot.wire_force_per_amp_n - robot.cfg.motor.spool_friction_n
    be.data.qfrc_applied[be.idx.spool_dof[i]] = -load
    for _ in range(200):
        be.step()
    r = be.read()
    v_50, i_50 = r.winding_speed_mps[i], r.current_a[i]
    print(f"\nfree spool: {v_free:.4f} m/s at no load; {v_50:.4f} m/s drawing {i_50:.3f} A")
    assert v_free == pytest.approx(15.0, rel=0.03)
    assert v_50 == pytest.approx(10.7, rel=0.05)
    assert i_50 == pytest.approx(50.0, rel=0.01)
    assert be.warning_counts() == {}


def test_motor_constants(robot):
    m = robot.cfg.motor
    assert robot.wire_force_per_amp_n == pytest.approx(4.6, rel=1e-3)  # 230 N / 50 A
    assert robot.spool_armature_kg == pytest.approx(m.rotor_inertia_kgm2 * 250.0**2)
    ke_w = m.back_emf_v_s_per_rad * robot.motor_rad_per_wire_m
    assert m.supply_voltage_v / ke_w == pytest.approx(15.0, rel=1e-3)  # no-load wire speed
