"""The MuJoCo model and backend: compiles, sits still, exports, ropes, faults."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest
from conftest import compose_config
from ramiel_lab_plugins.mujoco import MujocoBackend
from ramiel_lab_plugins.mujoco.model import ModelIndex, build_model, scene_xml

from ramiel_lab.backend import Command
from ramiel_lab.errors import BackendFault, BackendStateError
from ramiel_lab.robot import N_WIRES, robot_params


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
    assert np.all(r.truth.wire_tension_n == 0.0)  # slack ropes carry exactly nothing
    assert np.abs(be.data.qvel).max() < 1e-3  # settled
    np.testing.assert_allclose(r.truth.body_pos_m, t0.body_pos_m, atol=1e-4)
    # level and still: gravity straight up, no rate (5 sigma of the configured noise)
    acc_tol = 5 * be.sensors_cfg.imu_acc_noise_std_mps2 + 1e-9
    gyro_tol = 5 * be.sensors_cfg.imu_gyro_noise_std_radps + 1e-9
    np.testing.assert_allclose(r.imu_acc_mps2, [0.0, 0.0, 9.81], atol=acc_tol)
    assert np.abs(r.imu_gyro_radps).max() < gyro_tol
    # MuJoCo's CoG = Table I's masses placed by the pose: the 9.8 kg body at the gimbal
    # centre, the 0.5 kg leg (CoM com_z_m up the leg frame, `slide` below the gimbal);
    # 0.05 mm off because the seated landing legs (3 x 50 g of the body) splay
    tr = r.truth
    leg_z = tr.body_pos_m[2] - tr.q[2] + float(be.robot.cfg.leg.com_z_m)
    assert tr.cog_m[2] == pytest.approx((9.8 * tr.body_pos_m[2] + 0.5 * leg_z) / 10.3, abs=2e-4)
    assert r.faults == ()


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


def test_rope_zero_when_slack_tension_when_taut(make_backend):
    be = make_backend()
    be.attach_jig(np.array([0.0, 0.0, 0.4]))
    be.enable()
    i = 3
    cur = np.zeros(N_WIRES)
    cur[i] = 1.0  # 4.6 N: winds the slack in slowly
    be.command(Command.currents(cur))
    be.step()  # the command's transport delay (one tick)
    be.step()
    r = be.read()
    rope = r.truth.wire_tension_n  # the simulator's rope force
    assert rope[i] == 0.0 and r.winding_speed_mps[i] > 0  # still slack, moving
    for _ in range(300):
        be.step()
    r = be.read()
    rope = r.truth.wire_tension_n
    # 1 A makes 230 N / 50 A = 4.6 N (Table I), less at most the 0.05 N spool friction
    assert rope[i] == pytest.approx(230.0 / 50.0, abs=0.06)
    # the spool has stopped (reading = truth + the configured speed noise)
    assert abs(r.winding_speed_mps[i]) < 5 * be.sensors_cfg.encoder_speed_noise_mps + 1e-6
    assert np.all(np.delete(rope, i) == 0.0)
    # a taut rope stretches a measurable, bounded amount: at 4.6 N this model's rope
    # (solreflimit 3 ms) stretches 13 um on wire 3 (20 um on a lifting wire); a rigid
    # rope, or half / double the time constant (3 / 52 um), fails. 230 N: test_table1.py.
    stretch = r.truth.winding_m[i] + r.truth.wire_path_m[i] - be.idx.l_ref_m[i]
    assert 6e-6 < stretch < 3e-5, stretch


def test_same_seed_same_instance(robot, backend_cfg):
    def mk(rb):
        return MujocoBackend(backend_cfg, rb, control_rate_hz=1000,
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
    """The current the drive can push against wire speed, at Table I's corner points: the
    full 50 A up to 10.7 m/s, nothing left at the 15 m/s no-load speed, linear between
    (a DC motor: I = (V - Ke w)/R); the same mirrored for paying out."""
    v = np.array([0.0, 5.0, 10.0, 10.7, 11.775, 12.85, 13.925, 15.0])
    lo, hi = robot.current_limits_a(v)
    want = np.array([50.0, 50.0, 50.0, 50.0, 37.5, 25.0, 12.5, 0.0])
    np.testing.assert_allclose(hi, want, atol=0.05)  # the config's rounded Ke, R: 3 mA
    np.testing.assert_allclose(lo[:4], -50.0, atol=1e-12)  # braking: the full -50 A
    lo_m, hi_m = robot.current_limits_a(-v)  # paying out: mirror image
    np.testing.assert_allclose(lo_m, -want, atol=0.05)
    np.testing.assert_allclose(hi_m, 50.0, atol=1e-12)
    assert robot.current_limits_a(np.array([20.0]))[1][0] < 0  # beyond no-load: no winding


def test_encoder_offset_and_quantisation(make_backend):
    """Encoder counts of 2 pi * 10 mm / 2.5 / 16384 = 1.534 um of wire (Table I's 20 mm
    pulley and 2.5:1; robot.motor.encoder_counts_per_rev = 16384): a slowly winding spool
    reads in steps of exactly one count, and the reading is the true winding plus the
    instance's zero offset, rounded to a count."""
    res = 2 * np.pi * 0.010 / 2.5 / 16384
    be = make_backend()
    be.attach_jig(np.array([0.0, 0.0, 0.4]))
    be.enable()
    cur = np.zeros(N_WIRES)
    cur[3] = 0.012  # 0.055 N against 0.05 N of friction: creeps, < 1 count per tick
    be.command(Command.currents(cur))
    readings, truth = [], []
    for _ in range(200):
        be.step()
        r = be.read()
        readings.append(r.winding_m)
        truth.append(r.truth.winding_m)
    w = np.asarray(readings)
    steps = np.diff(w[:, 3])
    np.testing.assert_allclose(steps / res, np.round(steps / res), atol=1e-6)
    assert set(np.round(steps[:150] / res).astype(int)) == {0, 1}  # count by count
    assert np.count_nonzero(np.round(steps / res)) > 10
    err = w - (np.asarray(truth) + be.encoder_offset_m)
    assert np.abs(err).max() <= res / 2 + 1e-12
    assert np.abs(err).max() > res / 10  # it is quantised, not exact


def test_tension_command_and_clip(make_backend):
    be = make_backend(plant={"command_delay_ticks": 0})  # the drive model, not the bus
    be.enable()
    f = np.array([10.0, 0, 0, 0, 0, 500.0])
    a = be.command(Command.tensions(f))
    assert a.current_a[0] == pytest.approx(10.0 / (230.0 / 50.0))  # Table I: 4.6 N/A
    assert a.current_a[5] == 50.0  # 500 N asked: the 50 A peak current
    assert list(a.clipped) == [False] * 5 + [True]


def test_command_clamp_equals_the_torque_speed_formula(make_backend, robot):
    """The backend clamps on Python floats (issue 15); at random spool speeds and requests
    it applies exactly RobotParams.current_limits_a's numpy clamp, and flags what it cut."""
    be = make_backend(plant={"command_delay_ticks": 0})
    be.enable()
    rng = np.random.default_rng(11)
    dof = be.idx.spool_dof
    for _ in range(40):
        v = rng.uniform(-16.0, 16.0, N_WIRES)  # beyond the 15 m/s no-load speed too
        be.data.qvel[dof] = v
        req = rng.uniform(-80.0, 80.0, N_WIRES)
        a = be.command(Command.currents(req))
        lo, hi = robot.current_limits_a(v)
        want = np.minimum(np.maximum(req, lo), hi)
        np.testing.assert_array_equal(a.current_a, want)
        np.testing.assert_array_equal(a.tension_n, want * be.gear)
        np.testing.assert_array_equal(a.clipped, np.abs(want - req) > 1e-9)
    with pytest.raises(BackendFault, match="non-finite command"):
        be.command(Command.currents(np.array([0.0, 0, 0, np.inf, 0, 0])))


def test_health_check_finds_a_non_finite_state(make_backend):
    be = make_backend()
    be.step()  # healthy
    be.data.qvel[2] = np.nan
    with pytest.raises(BackendFault, match="non-finite state"):
        be._check_health("test")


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
    # only the truth knows: the backend reports no fault (the trial's detector must find
    # it from the encoders, tests/test_sensing.py)
    assert r.faults == () and r.truth.snapped == (1,)
    assert be.plant_events == ("wire 1 snapped",)
    assert r.truth.wire_tension_n[1] == 0.0 and r.winding_speed_mps[1] > 1.0  # limp, spool runs
    # the wire module's estimate falls from the 230 N it read before to a few newtons
    assert r.tension_est_n[1] < 20.0, r.tension_est_n[1]
    be.reset()  # a new trial: wire replaced
    assert be.read().truth.snapped == () and be.plant_events == ()
    assert be.model.tendon_limited[be.idx.tendon[1]] == 1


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
