"""Wire kinematics g(q), J_m(q) against MuJoCo, finite differences, and positive spanning."""

from __future__ import annotations

import dataclasses
import itertools

import mujoco
import numpy as np
import pytest
from ramiel_lab_plugins.mujoco.model import ModelIndex, build_model, pose_wire_kinematics
from scipy.optimize import linprog

from ramiel_lab.kinematics import WireKinematics

G_TOL_M = 1e-12  # measured ~2e-15 m
J_TOL = 1e-12  # MuJoCo ten_J vs analytic, measured ~2e-15
FD_TOL = 1e-7


@pytest.fixture
def kin(robot):
    # function scope (construction is cheap): every test then runs __init__, so mutation
    # testing also tries __init__'s mutants against every test here (docs/testing.md)
    return WireKinematics(robot)


def _off_axis(robot):
    """The same robot with its leg attachments moved off the leg axis (the real ones all sit
    on it, at x = y = 0, where half of each rotation matrix never multiplies anything)."""
    offsets = np.array([[0.03, -0.02, 0.01], [-0.025, 0.015, -0.02], [0.01, 0.035, 0.0],
                        [-0.03, -0.01, 0.02], [0.02, 0.025, -0.01], [0.015, -0.03, 0.015]])
    return dataclasses.replace(robot, leg_anchors_m=robot.leg_anchors_m + offsets)


def _poses(robot, n=300, seed=1):
    rng = np.random.default_rng(seed)
    corners = np.array(list(itertools.product(*zip(robot.q_min, robot.q_max, strict=False))))
    return np.vstack([corners, rng.uniform(robot.q_min, robot.q_max, size=(n, 3))])


@pytest.mark.parametrize("geometry", ["as_built", "off_axis_leg_anchors"])
def test_g_equals_mujoco_tendon_length(robot, backend_cfg, geometry):
    if geometry == "off_axis_leg_anchors":
        robot = _off_axis(robot)
    kin = WireKinematics(robot)
    m = build_model(robot, backend_cfg)
    d = mujoco.MjData(m)
    ix = ModelIndex.of(m, robot)
    rng = np.random.default_rng(2)
    worst_g = worst_j = 0.0
    for q in _poses(robot):
        # anywhere in the world, any attitude, any spool position: lengths are intrinsic
        d.qpos[ix.root_qpos:ix.root_qpos + 3] = rng.normal(size=3)
        quat = rng.normal(size=4)
        d.qpos[ix.root_qpos + 3:ix.root_qpos + 7] = quat / np.linalg.norm(quat)
        d.qpos[ix.spool_qpos] = rng.uniform(-1.0, 1.0, 6)
        mujoco.mj_fwdPosition(m, d)
        s = d.qpos[ix.spool_qpos]
        g, jac = kin.lengths_and_jacobian(q)
        d.qpos[ix.joint_qpos] = q
        mujoco.mj_fwdPosition(m, d)
        g_mj = d.ten_length[ix.tendon] - (ix.d0_m + s)
        g2, j_mj = pose_wire_kinematics(m, d, ix, q)
        worst_g = max(worst_g, np.abs(g_mj - g).max(), np.abs(g2 - g).max())
        worst_j = max(worst_j, np.abs(j_mj - jac).max())
    print(f"\n|g - (ten_length - D0 - s)| max {worst_g:.2e} m; |J_m - ten_J| max {worst_j:.2e}")
    assert worst_g < G_TOL_M and worst_j < J_TOL


def test_jacobian_matches_central_differences(robot, kin):
    h = 1e-6
    worst = 0.0
    for q in _poses(robot, n=200, seed=3):
        jac = kin.jacobian(q)
        fd = np.empty_like(jac)
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            fd[:, k] = (kin.lengths(q + e) - kin.lengths(q - e)) / (2 * h)
        worst = max(worst, np.abs(fd - jac).max())
    print(f"\n|J_m - central FD| max {worst:.2e}")
    assert worst < FD_TOL


def test_solve_pose_inverts_g(robot, kin):
    for q in _poses(robot, n=20, seed=4):
        q_hat, res = kin.solve_pose(kin.lengths(q))
        np.testing.assert_allclose(q_hat, q, atol=1e-9)
        assert np.abs(res).max() < 1e-12  # consistent lengths: reproduced exactly


def test_solve_pose_true_pose_is_a_fixed_point(robot, kin):
    """Started at the pose that produced the lengths, one Gauss-Newton step stays there
    (from the default start, one step is far from enough)."""
    for q in _poses(robot, n=10, seed=8):
        q_hat, res = kin.solve_pose(kin.lengths(q), q0=q, iters=1)
        np.testing.assert_allclose(q_hat, q, rtol=0, atol=1e-12)
        assert np.abs(res).max() < 1e-12


def test_solve_pose_inconsistent_lengths_least_squares(robot, kin):
    """Six measured lengths, three joints: with measurement noise no pose fits exactly. The
    answer is the least-squares pose: residual r = g(q̂) − L ≠ 0 with J_m(q̂)ᵀ r = 0 (first-
    order optimality), ‖r‖ no larger than at nearby poses, and q̂ close to the true pose."""
    rng = np.random.default_rng(9)
    for q in _poses(robot, n=10, seed=10):
        noisy = kin.lengths(q) + rng.normal(scale=1e-3, size=6)
        q_hat, res = kin.solve_pose(noisy)
        assert np.linalg.norm(res) > 1e-5  # not reproducible: 6 equations, 3 unknowns
        assert np.abs(kin.jacobian(q_hat).T @ res).max() < 1e-8  # ‖r‖ ~ 1e-3
        for dq in rng.normal(scale=1e-4, size=(20, 3)):
            assert np.linalg.norm(res) <= np.linalg.norm(kin.lengths(q_hat + dq) - noisy)
        assert np.abs(q_hat - q).max() < 0.05


# ----------------------------------------------------------------------- spanning
# Joint forces tau = -J_m^T f with 0 <= f <= f_max form a zonotope Z(q). Its facet normals
# are +-(c_i x c_j) of pairs of generators c_i = -J_m[i]^T, its support h(n) =
# f_max sum_i max(0, n.c_i). The largest ball about tau = 0 inside Z has radius
# min_facets h(n) (> 0 iff the six wires positively span R^3); the largest joint force
# along a direction d is min over facets with n.d > 0 of h(n) / n.d.


def _facets(c):
    ns = []
    for i, j in itertools.combinations(range(c.shape[1]), 2):
        n = np.cross(c[:, i], c[:, j])
        nn = np.linalg.norm(n)
        if nn > 1e-12:
            ns += [n / nn, -n / nn]
    return np.array(ns)


def _zonotope(jac, f_max):
    c = -jac.T  # (3, 6)
    n = _facets(c)
    h = f_max * np.maximum(0.0, n @ c).sum(axis=1)
    return n, h


def _reach(n, h, d):
    nd = n @ d
    return float(np.min(h[nd > 1e-12] / nd[nd > 1e-12]))


def _reach_lp(jac, d, f_max):
    a_eq = np.hstack([-jac.T, -d[:, None]])
    cost = np.zeros(7)
    cost[-1] = -1.0
    res = linprog(cost, A_eq=a_eq, b_eq=np.zeros(3), bounds=[(0, f_max)] * 6 + [(0, None)],
                  method="highs")
    return res.x[-1]


def _positive_null_margin(jac):
    """max t such that J_m^T f = 0, sum f = 1, f >= t (t > 0: origin strictly inside)."""
    a_eq = np.vstack([np.hstack([jac.T, np.zeros((3, 1))]), np.r_[np.ones(6), 0.0][None]])
    a_ub = np.hstack([-np.eye(6), np.ones((6, 1))])
    res = linprog(np.r_[np.zeros(6), -1.0], A_ub=a_ub, b_ub=np.zeros(6), A_eq=a_eq,
                  b_eq=np.r_[0.0, 0.0, 0.0, 1.0], bounds=[(0, None)] * 7, method="highs")
    assert res.status == 0
    return res.x[-1]


def test_closed_form_reach_equals_lp(robot, kin):
    f_max = float(robot.cfg.wire.max_tension_n)
    rng = np.random.default_rng(5)
    for q in _poses(robot, n=10, seed=6):
        jac = kin.jacobian(q)
        n, h = _zonotope(jac, f_max)
        for _ in range(3):
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            assert _reach(n, h, d) == pytest.approx(_reach_lp(jac, d, f_max), rel=1e-6)


def test_wires_positively_span_joint_forces_everywhere(robot, kin):
    f_max = float(robot.cfg.wire.max_tension_n)  # 230 N
    axes = [np.linspace(-0.79, 0.79, 17), np.linspace(-0.79, 0.79, 17), np.linspace(0.0, 0.8, 17)]
    names = ["+roll N m", "-roll N m", "+pitch N m", "-pitch N m",
             "extend (+slide) N", "retract (-slide) N"]
    worst = {"inradius": (np.inf, None), "null": (np.inf, None)}
    worst.update({k: (np.inf, None) for k in names})
    for q in itertools.product(*axes):
        q = np.array(q)
        jac = kin.jacobian(q)
        assert np.linalg.matrix_rank(jac, tol=1e-9) == 3
        n, h = _zonotope(jac, f_max)
        vals = {"inradius": float(h.min())}
        for k, (axis, sign) in enumerate(itertools.product(range(3), (1.0, -1.0))):
            d = np.zeros(3)
            d[axis] = sign
            vals[names[k]] = _reach(n, h, d)
        for key, v in vals.items():
            if v < worst[key][0]:
                worst[key] = (v, q)
    coarse = [np.linspace(-0.79, 0.79, 7)] * 2 + [np.linspace(0.0, 0.8, 7)]
    for q in itertools.product(*coarse):
        v = _positive_null_margin(kin.jacobian(np.array(q)))
        if v < worst["null"][0]:
            worst["null"] = (v, np.array(q))
    print("\npositive spanning, worst case over the joint range (0 <= f <= 230 N):")
    for key, (v, q) in worst.items():
        label = {"inradius": "ball of joint forces |(tau_r, tau_p, F_s)| reachable",
                 "null": "min_i f_i of a strictly positive null-space f (sum f = 1)"}.get(key, key)
        print(f"  {label:58s} {v:9.3f}  at q = {np.round(q, 3)}")
    assert worst["inradius"][0] > 1.0  # every direction achievable: origin strictly inside
    assert worst["null"][0] > 0.0
    for key in names:
        assert worst[key][0] > 5.0


# --------------------------------------------------------------------------- CoG


def test_cog_body_frame_by_hand():
    """The whole robot's CoG in the body frame from Table I's masses (body 9.8 kg with its
    CoM at com_m, leg 0.5 kg with its CoM on the leg axis at com_z − slide), turned by
    roll about x then pitch about the rolled y — values computed by hand."""
    from ramiel_lab.kinematics import cog_body_frame_m
    from ramiel_lab.robot import robot_params
    from ramiel_lab.runner import compose_config

    rb = robot_params(compose_config(["robot.body.com_m=[0.01,-0.02,0.03]",
                                      "robot.leg.com_z_m=0.3"]).robot)
    m_b, m_l = 9.8, 0.5
    m = m_b + m_l
    body = np.array([0.01, -0.02, 0.03]) * m_b
    # upright, slide 0.5: the leg CoM 0.2 m below the gimbal centre
    np.testing.assert_allclose(cog_body_frame_m(rb, np.array([0.0, 0.0, 0.5])),
                               (body + m_l * np.array([0.0, 0.0, -0.2])) / m, atol=1e-12)
    # roll 0.3 only: the leg axis (0, 0, z) turns to (0, -sin r z, cos r z)
    z = 0.3 - 0.1
    r = 0.3
    np.testing.assert_allclose(
        cog_body_frame_m(rb, np.array([r, 0.0, 0.1])),
        (body + m_l * np.array([0.0, -np.sin(r) * z, np.cos(r) * z])) / m, atol=1e-12)
    # pitch -0.4 only: (sin p z, 0, cos p z)
    p = -0.4
    np.testing.assert_allclose(
        cog_body_frame_m(rb, np.array([0.0, p, 0.1])),
        (body + m_l * np.array([np.sin(p) * z, 0.0, np.cos(p) * z])) / m, atol=1e-12)
    # both: Rx(r) Ry(p) (0, 0, z) = (sin p z, -sin r cos p z, cos r cos p z)
    np.testing.assert_allclose(
        cog_body_frame_m(rb, np.array([r, p, 0.1])),
        (body + m_l * z * np.array([np.sin(p), -np.sin(r) * np.cos(p),
                                    np.cos(r) * np.cos(p)])) / m, atol=1e-12)


def test_reflected_spool_inertia_from_finite_differences(robot):
    """a·Σ_i (∂g_i/∂q_j)² with the Jacobian taken by central differences of g (not the
    analytic J_m), at two poses; a = the rotor inertia reflected to the wire."""
    from ramiel_lab.kinematics import reflected_spool_inertia

    kin = WireKinematics(robot)
    a = robot.spool_armature_kg
    for q in (np.array([0.0, 0.0, 0.3]), np.array([0.4, -0.3, 0.6])):
        h = 1e-6
        jac = np.column_stack([(kin.lengths(q + h * e) - kin.lengths(q - h * e)) / (2 * h)
                               for e in np.eye(3)])
        np.testing.assert_allclose(reflected_spool_inertia(robot, kin, q),
                                   a * np.sum(jac**2, axis=0), rtol=1e-7)
    # the slide drags every spool: at least the three lifting wires' share
    assert reflected_spool_inertia(robot, kin, np.array([0.0, 0.0, 0.3]))[2] > 2 * a
