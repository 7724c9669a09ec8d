"""The simulator against the paper's Table I (DESIGN.md §1), measured in MuJoCo."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from ramiel_lab_plugins.mujoco.model import ModelIndex, build_model

from ramiel_lab.backend import Command
from ramiel_lab.robot import N_WIRES


@pytest.fixture(scope="module")
def posed(robot, backend_cfg):
    m = build_model(robot, backend_cfg)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)  # qpos0: roll = pitch = slide = 0
    return m, d, ModelIndex.of(m, robot)


def test_masses(posed, robot):
    m, _d, ix = posed
    total = m.body_subtreemass[ix.body]
    leg = m.body_subtreemass[ix.leg]
    print(f"\nmass: total {total:.6f} kg, body {total - leg:.6f} kg, leg {leg:.6f} kg")
    assert total == pytest.approx(10.3, abs=1e-9)
    assert leg == pytest.approx(robot.cfg.leg.mass_kg, abs=1e-12) == 0.5
    assert total - leg == pytest.approx(9.8, abs=1e-9)


def test_inertias(posed, robot):
    """Table I's moments of inertia as MuJoCo's own joint-space mass matrix (mj_fullM) shows
    them at qpos0 (level, roll = pitch = slide = 0, the leg's CoM com_z_m above the gimbal
    centre): the free joint's rotational block is the whole robot's inertia about the body
    origin, body 0.225 plus the leg's 0.074 and its parallel-axis term; the gimbal hinges
    see the leg alone; the slide moves the 0.5 kg leg."""
    m, d, ix = posed
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    print(f"\nmj_fullM: free joint rotational block diag {np.diag(full[3:6, 3:6])}; "
          f"roll {full[ix.joint_dof[0], ix.joint_dof[0]]:.6f}, slide "
          f"{full[ix.joint_dof[2], ix.joint_dof[2]]:.6f}")
    r = ix.root_dof
    lc = float(robot.cfg.leg.com_z_m)  # the leg's CoM, not in Table I (0.30 m)
    leg_zz = float(robot.cfg.leg.inertia_kgm2[2])  # a pipe's own axis: not in Table I
    np.testing.assert_allclose(full[r:r + 3, r:r + 3], 10.3 * np.eye(3), atol=1e-9)
    np.testing.assert_allclose(full[r + 3:r + 6, r + 3:r + 6],
                               np.diag([0.225 + 0.074 + 0.5 * lc**2] * 2 + [0.225 + leg_zz]),
                               atol=1e-9)
    # the 9.8 kg body has its CoM at the gimbal centre (robot.body.com_m = 0): the whole
    # robot's CoM is only the leg's share above it
    np.testing.assert_allclose(d.subtree_com[ix.body] - d.xpos[ix.body],
                               [0.0, 0.0, 0.5 * lc / 10.3], atol=1e-12)
    rings = 1e-5  # two 1 g gimbal rings of 4 cm radius, ~1.6e-6 kg m^2
    for k in (0, 1):
        dof = ix.joint_dof[k]
        assert full[dof, dof] == pytest.approx(0.074 + 0.5 * lc**2, abs=rings)
    assert full[ix.joint_dof[2], ix.joint_dof[2]] == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(m.body_inertia[ix.leg][:2], [0.074, 0.074], rtol=1e-12)


def test_joint_ranges_in_radians_and_stroke(posed):
    m, _d, _ix = posed
    for name in ("roll", "pitch"):
        np.testing.assert_allclose(m.joint(name).range, [-0.79, 0.79], rtol=0, atol=0)
    np.testing.assert_allclose(m.joint("slide").range, [0.0, 0.8], rtol=0, atol=0)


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
    measured, rope, stretch, elongation = [], [], [], []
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
        measured.append(r.tension_est_n[i])  # the wire module's estimate
        rope.append(r.truth.wire_tension_n[i])
        assert r.current_a[i] == pytest.approx(50.0, abs=0.25)  # 0.05 A noise, 5 sigma
        path = r.truth.wire_path_m[i]
        stretch.append(r.truth.winding_m[i] + path - be.idx.l_ref_m[i])
        elongation.append(stretch[-1] / path)
        be.command(Command.zero())
        for _ in range(50):
            be.step()
    stretch, el = np.asarray(stretch), np.asarray(elongation)
    print(f"\n50 A on a held leg: rope tension {np.round(rope, 3)} N, stretch "
          f"{np.round(stretch * 1e3, 3)} mm, elongation {np.round(el * 100, 3)} %")
    # 230 N at 50 A (Table I), less at most the spool's 0.05 N Coulomb friction
    np.testing.assert_allclose(rope, 230.0, atol=1.0)
    np.testing.assert_allclose(measured, 230.0, atol=1.0)
    # The rope stretches a measurable, bounded amount. Table I says ~1 % at 230 N; this
    # model is deliberately stiffer (plugins/mujoco/README.md, "Known deviation"): its
    # solreflimit 3 ms gives ~0.6 mm at 231 N (DESIGN.md §5), measured 0.48 mm (the longer
    # retracting wires) to 0.62 mm, 0.07-0.11 %. Pinned both ways around that: a rigid
    # rope, a softer one (2 ms: 0.37 mm, 5 ms: 1.24 mm) or a faithful 1 % one fail here
    # and must update this band and the README together.
    assert np.all((stretch > 0.42e-3) & (stretch < 0.70e-3)), stretch
    assert np.all((el > 0.0006) & (el < 0.0013)), el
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
    # Table I: 15 m/s at no load, 10.7 m/s at 50 A (measured 14.999 / 10.700 m/s): a 10 %
    # error in the winding resistance moves v_50 by 4 %, in Ke v_free by 10 %
    assert v_free == pytest.approx(15.0, rel=0.003)
    assert v_50 == pytest.approx(10.7, rel=0.005)
    assert i_50 == pytest.approx(50.0, rel=0.005)
    assert be.warning_counts() == {}


def test_motor_constants(robot, posed, make_backend):
    """The drive constants against Table I (70 V, 50 A, 230 N at 50 A, 15 m/s at no load,
    10.7 m/s at 50 A, 2.5:1, 20 mm winding pulley: 10 mm lever), derived as DESIGN.md §1
    does; and the spool inertia as MuJoCo shows it."""
    m = robot.cfg.motor
    assert (m.supply_voltage_v, m.current_limit_a, m.reduction) == (70.0, 50.0, 2.5)
    assert m.pulley_radius_m == 0.010
    kt = 230.0 * 0.010 / 2.5 / 50.0  # N m/A
    ke = 70.0 / (15.0 / 0.010 * 2.5)  # V s/rad
    r_ohm = (70.0 - ke * 10.7 / 0.010 * 2.5) / 50.0
    assert m.torque_constant_nm_per_a == pytest.approx(kt, rel=1e-4)
    assert m.back_emf_v_s_per_rad == pytest.approx(ke, rel=1e-4)
    assert m.winding_resistance_ohm == pytest.approx(r_ohm, rel=1e-3)
    mdl, d, ix = posed
    np.testing.assert_allclose(mdl.actuator_gear[:, 0], 230.0 / 50.0, rtol=1e-4)  # N per A
    # the spool's effective inertia: the rotor inertia reflected through 2.5:1 and the 10 mm
    # lever (0.5 kg, plugins/mujoco/README.md), in MuJoCo's mass matrix ...
    reflected = m.rotor_inertia_kgm2 * (2.5 / 0.010) ** 2
    assert reflected == pytest.approx(0.5)
    full = np.zeros((mdl.nv, mdl.nv))
    mujoco.mj_fullM(mdl, d, full)
    np.testing.assert_allclose(full[ix.spool_dof, ix.spool_dof], reflected, rtol=1e-4)
    # ... and pushed: 10 N on a free spool (wire cut, zero current) for 50 ms
    be = make_backend()
    be.enable()
    be.cut_wire(0, "removed for the inertia test")
    be.command(Command.zero())
    be.data.qfrc_applied[be.idx.spool_dof[0]] = 10.0
    for _ in range(50):
        be.step()
    speed = float(be.data.qvel[be.idx.spool_dof[0]])
    m_eff = (10.0 - m.spool_friction_n) * 0.050 / speed
    print(f"\nspool pushed with 10 N: {speed:.4f} m/s after 50 ms -> {m_eff:.5f} kg")
    assert m_eff == pytest.approx(reflected, rel=1e-3)
