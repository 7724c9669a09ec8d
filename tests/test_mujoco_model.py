"""The MuJoCo model and backend: compiles, sits still, exports, ropes, faults."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest

from ramiel_lab.backend import Command
from ramiel_lab.errors import BackendFault, BackendStateError
from ramiel_lab.robot import N_WIRES, robot_params
from ramiel_lab_plugins.mujoco import MujocoBackend
from ramiel_lab_plugins.mujoco.model import ModelIndex, build_model, scene_xml

from conftest import compose_config


def _no_warnings(data: mujoco.MjData) -> bool:
    return int(np.sum(data.warning.number)) == 0


def test_model_compiles(robot, backend_cfg):
    m = build_model(robot, backend_cfg)
    assert (m.nbody, m.ntendon, m.nu, m.neq) == (14, 6, 6, 4)
    assert m.opt.timestep == pytest.approx(1.0 / backend_cfg.physics_rate_hz)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    ix = ModelIndex.of(m, robot)
    assert np.all(m.tendon_limited[ix.tendon])
    assert np.all(m.eq_active0 == 0)  # jig off by default
    # robot never collides with itself, always with the floor
    floor = ix.floor_geom
    for g in ix.robot_geoms:
        assert (m.geom_contype[g] & m.geom_conaffinity[g]) == 0
        assert (m.geom_contype[g] & m.geom_conaffinity[floor]) or \
            (m.geom_contype[floor] & m.geom_conaffinity[g])


def test_seated_one_second_without_warnings(make_backend):
    be = make_backend()
    assert _no_warnings(be.data)
    r0 = be.read()
    t0 = r0.truth
    assert t0.foot_contact and t0.body_contact  # seated: landing legs + foot on the floor
    slack = be.idx.l_ref_m - t0.winding_m - t0.wire_path_m
    np.testing.assert_allclose(slack, be.initial_slack_m, atol=1e-9)
    be.enable()
    for _ in range(1000):
        be.command(Command.zero())
        be.step()
    r = be.read()
    assert r.t_s == pytest.approx(1.0)
    assert _no_warnings(be.data), be.warning_counts()
    assert np.all(r.tension_meas_n == 0.0)  # slack ropes carry exactly nothing
    assert np.abs(be.data.qvel).max() < 1e-3  # settled
    np.testing.assert_allclose(r.truth.body_pos_m, t0.body_pos_m, atol=1e-4)
    assert abs(r.imu_acc_mps2[2] - 9.81) < 0.5 and np.abs(r.imu_gyro_radps).max() < 0.05
    assert r.truth.cog_m[2] > 0.2 and r.faults == ()


def test_scene_xml_round_trip(robot, backend_cfg, tmp_path):
    xml = scene_xml(robot, backend_cfg)
    assert 'angle="radian"' in xml
    path = tmp_path / "scene.xml"
    path.write_text(xml)
    m2 = mujoco.MjModel.from_xml_path(str(path))
    m1 = build_model(robot, backend_cfg)
    for attr in ("nbody", "njnt", "nq", "nv", "ntendon", "nu", "nsensor", "neq", "ngeom"):
        assert getattr(m2, attr) == getattr(m1, attr), attr
    # MjSpec.to_xml writes 6 significant digits: the file is exact to ~1e-6 relative
    np.testing.assert_allclose(m2.body_mass, m1.body_mass, rtol=1e-5)
    np.testing.assert_allclose(m2.body_subtreemass, m1.body_subtreemass, rtol=1e-5)
    np.testing.assert_allclose(m2.jnt_range, m1.jnt_range, rtol=1e-12)  # +-0.79 rad exactly
    np.testing.assert_allclose(m2.tendon_range, m1.tendon_range, rtol=1e-5)
    np.testing.assert_allclose(m2.dof_armature, m1.dof_armature, rtol=1e-5)
    np.testing.assert_allclose(m2.actuator_gear[:, 0], m1.actuator_gear[:, 0], rtol=1e-5)
    assert m2.opt.timestep == m1.opt.timestep and m2.opt.integrator == m1.opt.integrator
    d2 = mujoco.MjData(m2)
    for _ in range(200):
        mujoco.mj_step(m2, d2)
    assert _no_warnings(d2)


def test_rope_zero_when_slack_tension_when_taut(make_backend, robot):
    be = make_backend()
    be.attach_jig(np.array([0.0, 0.0, 0.4]))
    be.enable()
    i = 3
    cur = np.zeros(N_WIRES)
    cur[i] = 1.0  # 4.6 N: winds the slack in slowly
    be.command(Command.currents(cur))
    be.step()
    r = be.read()
    assert r.tension_meas_n[i] == 0.0 and r.winding_speed_mps[i] > 0  # still slack, moving
    for _ in range(300):
        be.step()
    r = be.read()
    assert r.tension_meas_n[i] == pytest.approx(robot.wire_force_per_amp_n, rel=0.02)
    # the spool has stopped (reading = truth + the configured speed noise)
    assert abs(r.winding_speed_mps[i]) < 5 * be.cfg.encoder_speed_noise_mps + 1e-6
    others = np.delete(r.tension_meas_n, i)
    assert np.all(others == 0.0)
    stretch = r.truth.winding_m[i] + r.truth.wire_path_m[i] - be.idx.l_ref_m[i]
    w = robot.cfg.wire  # a taut rope stretches, but only by a rope's amount (Table I: ~1 %)
    rope = w.elongation_at_max_tension * r.truth.wire_path_m[i] * 4.6 / w.max_tension_n
    assert 0.0 < stretch < 2 * rope


def test_same_seed_same_instance(robot, backend_cfg):
    mk = lambda rb: MujocoBackend(backend_cfg, rb, control_rate_hz=1000,
                                  rng=np.random.default_rng(123))
    a, b = mk(robot), mk(robot)
    np.testing.assert_array_equal(a.encoder_offset_m, b.encoder_offset_m)
    np.testing.assert_array_equal(a.initial_slack_m, b.initial_slack_m)
    other = robot_params(compose_config(["robot.instance.seed=7"]).robot)
    c = mk(other)
    assert not np.allclose(a.encoder_offset_m, c.encoder_offset_m)
    lo, hi = robot.cfg.instance.initial_slack_range_m
    assert np.all((a.initial_slack_m >= lo) & (a.initial_slack_m <= hi))


def test_drive_limits_follow_the_torque_speed_formula(robot):
    """I in [max(-Imax, (-V - Ke w)/R), min(Imax, (V - Ke w)/R)], w = motor rad/s."""
    m = robot.cfg.motor
    v = np.linspace(-20, 20, 81)
    w = v * m.reduction / m.pulley_radius_m
    hi = np.minimum(m.current_limit_a, (m.supply_voltage_v - m.back_emf_v_s_per_rad * w)
                    / m.winding_resistance_ohm)
    lo = np.maximum(-m.current_limit_a, (-m.supply_voltage_v - m.back_emf_v_s_per_rad * w)
                    / m.winding_resistance_ohm)
    lo_r, hi_r = robot.current_limits_a(v)
    np.testing.assert_allclose(lo_r, lo, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(hi_r, hi, rtol=1e-12, atol=1e-12)
    assert hi_r[v == 0] == m.current_limit_a and hi_r[-1] < 0  # no winding torque at 20 m/s


def test_encoder_offset_and_quantisation(make_backend, robot):
    be = make_backend()
    r = be.read()
    res = be.encoder_resolution_m
    m = robot.cfg.motor
    assert res == pytest.approx(2 * np.pi * m.pulley_radius_m / m.reduction / m.encoder_counts_per_rev)
    np.testing.assert_allclose(r.winding_m, r.truth.winding_m + be.encoder_offset_m, atol=res)
    np.testing.assert_allclose(np.round(r.winding_m / res), r.winding_m / res, atol=1e-6)


def test_tension_command_and_clip(make_backend, robot):
    be = make_backend()
    be.enable()
    f = np.array([10.0, 0, 0, 0, 0, 500.0])
    a = be.command(Command.tensions(f))
    assert a.current_a[0] == pytest.approx(10.0 / robot.wire_force_per_amp_n)
    assert a.current_a[5] == pytest.approx(robot.cfg.motor.current_limit_a)
    assert list(a.clipped) == [False] * 5 + [True]


def test_wire_snaps_beyond_breaking_tension(make_backend):
    rb = robot_params(compose_config(["robot.wire.breaking_tension_n=100"]).robot)
    be = make_backend(rbt=rb)
    be.attach_jig(np.array([0.0, 0.0, 0.4]))
    be.enable()
    cur = np.zeros(N_WIRES)
    cur[1] = 1.0
    be.command(Command.currents(cur))
    for _ in range(300):
        be.step()
    cur[1] = 50.0  # 230 N > 100 N
    be.command(Command.currents(cur))
    for _ in range(50):
        be.step()
    r = be.read()
    assert r.faults == ("wire 1 snapped",)
    assert r.tension_meas_n[1] == 0.0 and r.winding_speed_mps[1] > 1.0  # limp, spool runs
    be.reset()  # a new trial: wire replaced
    assert be.read().faults == () and be.model.tendon_limited[be.idx.tendon[1]] == 1


def test_lifecycle_and_instability(make_backend):
    be = make_backend()
    with pytest.raises(BackendStateError):
        be.command(Command.zero())
    be.enable()
    be.command(Command.currents(np.full(N_WIRES, 1.0)))
    # what MuJoCo does on a blow-up (NaN/huge qacc): count a warning and reset the data.
    # Simulated through the counter, so the test leaves no MUJOCO_LOG.TXT behind.
    be.data.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)].number = 1
    with pytest.raises(BackendFault, match="unstable"):
        be.step()
    assert np.all(be.data.ctrl == 0.0)
    with pytest.raises(BackendFault, match="non-finite command"):
        be.command(Command.currents(np.full(N_WIRES, np.nan)))


def test_push_moves_body(make_backend):
    be = make_backend()
    be.enable()
    x0 = be.read().truth.body_pos_m.copy()
    be.set_external_wrench([0.0, 0.0, 150.0])  # more than the weight: lifts it
    for _ in range(100):
        be.step()
    be.clear_external_wrench()
    assert be.read().truth.body_pos_m[2] > x0[2] + 0.01


def test_jig_holds_in_the_air_and_release_reseats(make_backend):
    be = make_backend()
    seated = be.read().truth
    q_jig = np.array([0.3, -0.5, 0.7])
    be.attach_jig(q_jig)
    be.enable()
    for _ in range(200):
        be.step()
    t = be.read().truth
    np.testing.assert_allclose(t.q, q_jig, atol=1e-5)
    assert not t.foot_contact and not t.body_contact
    slack = be.idx.l_ref_m - t.winding_m - t.wire_path_m
    np.testing.assert_allclose(slack, be.initial_slack_m, atol=1e-5)  # jig sag ~3 um
    be.release_jig()
    for _ in range(200):
        be.step()
    t = be.read().truth
    np.testing.assert_allclose(t.body_pos_m, seated.body_pos_m, atol=1e-3)
    assert t.foot_contact and t.body_contact and _no_warnings(be.data)


def test_timing(make_backend):
    """Not a benchmark: prints mj_step and control-tick cost for the report."""
    be = make_backend()
    be.enable()
    n = 1000
    t = time.perf_counter()
    for _ in range(n):
        be.read()
        be.command(Command.tensions(np.full(N_WIRES, 0.0)))
        be.step()
    tick = (time.perf_counter() - t) / n
    m, d = be.model, be.data
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    step = (time.perf_counter() - t) / n
    print(f"\nmj_step {step * 1e6:.1f} us; control tick (read+command+{be.n_substeps} substeps) "
          f"{tick * 1e6:.1f} us")
    assert tick < 5e-3
