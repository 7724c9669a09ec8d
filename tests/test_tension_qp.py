"""Computed muscle control (ramiel_lab.control.tension): the fast solver against the reference.

Agreement tolerances (max abs over the six wires):
* feasible instances: 1e-6 N (observed ≈ 2e-10 N), equality residual ≤ 1e-8;
* fallback (infeasible τ): 1e-3 N on tensions and 1e-3 on τ_achieved (observed ≤ 5e-5 N —
  the fallback objective is flat along the null space of J_mᵀ, where only ε acts, so the
  interior-point reference is the less accurate one), and the fast solver's fallback
  objective is never worse than the reference's by more than 1e-9 (relative).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf

from ramiel_lab.control import (
    TensionQPConfig,
    TensionSolution,
    TensionSolver,
    make_tension_solver,
    solver_names,
)

F_MIN, F_MAX = 5.0, 230.0
Q_LO = np.array([-0.79, -0.79, 0.0])
Q_HI = np.array([0.79, 0.79, 0.8])


def _robot_cfg():
    from hydra import compose, initialize_config_module

    from ramiel_lab.config import register_schemas

    register_schemas()
    with initialize_config_module("ramiel_lab_conf", version_base="1.3"):
        try:
            return compose("config", overrides=[]).robot
        except Exception:  # other config groups still being written: the robot alone
            return compose("robot/ramiel").robot


@pytest.fixture(scope="module")
def kin():
    from ramiel_lab.kinematics import WireKinematics
    from ramiel_lab.robot import robot_params

    return WireKinematics(robot_params(_robot_cfg()))


@pytest.fixture(scope="module")
def fast() -> TensionSolver:
    return make_tension_solver(TensionQPConfig(solver="daqp", f_min_n=F_MIN, f_max_n=F_MAX))


@pytest.fixture(scope="module")
def ref() -> TensionSolver:
    return make_tension_solver(TensionQPConfig(solver="cvxpy", f_min_n=F_MIN, f_max_n=F_MAX))


def _check_common(sol: TensionSolution, jac: np.ndarray) -> None:
    f = sol.tension_n
    assert f.shape == (6,) and sol.tau_achieved.shape == (3,)
    assert np.isfinite(f).all() and np.isfinite(sol.tau_achieved).all()
    assert f.min() >= F_MIN and f.max() <= F_MAX  # exactly, not within a tolerance
    np.testing.assert_allclose(sol.tau_achieved, -jac.T @ f, rtol=0, atol=1e-9)


def _fallback_objective(solver: TensionSolver, jac, tau, f) -> float:
    r = -jac.T @ f - tau
    return float(r @ (solver.w2 * r) + solver.eps * f @ f)


# --------------------------------------------------------------------------- factory/config


def test_factory_names_and_unknown_name():
    assert solver_names() == ["cvxpy", "daqp"]
    assert make_tension_solver(TensionQPConfig(solver="daqp")).name == "daqp"
    assert make_tension_solver({"solver": "cvxpy"}).name == "cvxpy"
    assert make_tension_solver(None).name == "daqp"  # the default
    with pytest.raises(ValueError, match=r"unknown tension solver 'osqp'.*cvxpy, daqp"):
        make_tension_solver(TensionQPConfig(solver="osqp"))


def test_factory_accepts_structured_dictconfig():
    cfg = OmegaConf.structured(TensionQPConfig(solver="daqp", f_min_n=2.0, f_max_n=100.0))
    s = make_tension_solver(cfg)
    assert (s.f_min, s.f_max) == (2.0, 100.0)
    assert list(s.cfg.fallback_weights) == list(TensionQPConfig().fallback_weights)


@pytest.mark.parametrize("bad", [
    dict(f_min_n=10.0, f_max_n=5.0), dict(f_min_n=-1.0), dict(fallback_weights=[1.0, 1.0]),
    dict(fallback_weights=[1.0, 0.0, 1.0]), dict(fallback_reg=0.0), dict(eq_tol=-1.0),
])
def test_bad_config_rejected(bad):
    with pytest.raises(ValueError):
        make_tension_solver(TensionQPConfig(**bad))


@pytest.mark.parametrize("name", ["daqp", "cvxpy"])
def test_shape_errors(name):
    s = make_tension_solver({"solver": name})
    with pytest.raises(ValueError):
        s.solve(np.zeros((3, 6)), np.zeros(3))
    with pytest.raises(ValueError):
        s.solve(np.zeros((6, 3)), np.zeros(6))


# --------------------------------------------------------------------------- feasible


def test_feasible_10000_random_instances_agree(kin, fast, ref):
    """10 000 seeded instances over the whole range; τ = −J_mᵀ f₀, f₀ in the box."""
    rng = np.random.default_rng(20240603)
    n = 10_000
    qs = rng.uniform(Q_LO, Q_HI, size=(n, 3))
    f0s = rng.uniform(F_MIN, F_MAX, size=(n, 6))
    max_diff = max_res = 0.0
    for q, f0 in zip(qs, f0s, strict=False):
        jac = kin.jacobian(q)
        tau = -jac.T @ f0
        a, b = fast.solve(jac, tau), ref.solve(jac, tau)
        assert a.feasible and b.feasible, (q, f0, a.status, b.status)
        assert a.status == b.status == "optimal"
        for sol in (a, b):
            _check_common(sol, jac)
            max_res = max(max_res, float(np.abs(sol.tau_achieved - tau).max()))
        assert float(a.tension_n @ a.tension_n) <= float(f0 @ f0) + 1e-6  # f₀ is feasible
        max_diff = max(max_diff, float(np.abs(a.tension_n - b.tension_n).max()))
    assert max_diff <= 1e-6, max_diff
    assert max_res <= 1e-8, max_res


@settings(max_examples=300, deadline=None)
@given(
    q=st.tuples(st.floats(-0.79, 0.79), st.floats(-0.79, 0.79), st.floats(0.0, 0.8)),
    f0=st.lists(st.floats(F_MIN, F_MAX), min_size=6, max_size=6),
)
def test_feasible_hypothesis(kin, fast, ref, q, f0):
    jac = kin.jacobian(np.array(q))
    f0 = np.array(f0)
    tau = -jac.T @ f0
    a, b = fast.solve(jac, tau), ref.solve(jac, tau)
    assert a.feasible and b.feasible
    for sol in (a, b):
        _check_common(sol, jac)
        assert np.abs(sol.tau_achieved - tau).max() <= 1e-8
    assert np.abs(a.tension_n - b.tension_n).max() <= 1e-6


def test_zero_tau_is_min_norm_internal_tension(kin, fast, ref):
    """τ = 0: pure internal tension. All wires at f_min would only be the answer if
    J_mᵀ·1 = 0, which this geometry never has (lifting and retracting wires sit at
    different angles), so the property is: feasible, Jᵀf = 0, and the least-norm such f
    has its smallest wire exactly at f_min (else scaling f down would lower ‖f‖)."""
    rng = np.random.default_rng(7)
    for q in np.vstack([np.zeros(3), [0.0, 0.0, 0.4], rng.uniform(Q_LO, Q_HI, (300, 3))]):
        jac = kin.jacobian(q)
        a, b = fast.solve(jac, np.zeros(3)), ref.solve(jac, np.zeros(3))
        assert a.feasible and b.feasible
        for sol in (a, b):
            _check_common(sol, jac)
            assert np.abs(sol.tau_achieved).max() <= 1e-8
            assert sol.tension_n.min() == pytest.approx(F_MIN, abs=1e-7)
        assert np.abs(a.tension_n - b.tension_n).max() <= 1e-6


def test_zero_tau_with_symmetric_jacobian_gives_f_min():
    """If the internal-tension direction is all-ones, zero τ gives every wire f_min."""
    jac = np.array([[1.0, 0, 1], [-1, 0, 1], [0, 1, 1], [0, -1, -1], [1, 0, -1], [-1, 0, -1]])
    for name in ("daqp", "cvxpy"):
        sol = make_tension_solver({"solver": name}).solve(jac, np.zeros(3))
        assert sol.feasible
        np.testing.assert_allclose(sol.tension_n, F_MIN, atol=1e-7)


# --------------------------------------------------------------------------- infeasible


def _infeasible_taus(rng, n):
    """Half: random directions far beyond capacity (1e3–1e5); half: thrust saturation
    with a small attitude request (what happens at take-off)."""
    out = []
    for i in range(n):
        if i % 2:
            d = rng.normal(size=3)
            out.append(d / np.linalg.norm(d) * 10 ** rng.uniform(3, 5))
        else:
            out.append(np.array([rng.uniform(-3, 3), rng.uniform(-3, 3),
                                 rng.choice([-1.0, 1.0]) * rng.uniform(800, 3000)]))
    return out


def test_infeasible_fallback_agrees(kin, fast, ref):
    rng = np.random.default_rng(11)
    n = 1000
    qs = rng.uniform(Q_LO, Q_HI, size=(n, 3))
    max_df = max_dtau = 0.0
    for i, (q, tau) in enumerate(zip(qs, _infeasible_taus(rng, n), strict=False)):
        jac = kin.jacobian(q)
        a, b = fast.solve(jac, tau), ref.solve(jac, tau)
        assert not a.feasible and not b.feasible
        assert a.status == b.status == "fallback"
        for sol in (a, b):
            _check_common(sol, jac)
        max_df = max(max_df, float(np.abs(a.tension_n - b.tension_n).max()))
        max_dtau = max(max_dtau, float(np.abs(a.tau_achieved - b.tau_achieved).max()))
        oa = _fallback_objective(fast, jac, tau, a.tension_n)
        ob = _fallback_objective(fast, jac, tau, b.tension_n)
        assert oa <= ob + 1e-9 * max(1.0, abs(ob)), (oa, ob)
        if i % 2 == 0:  # thrust saturates, attitude kept (weights 1000/N·m vs 1/N)
            assert np.abs(a.tau_achieved[:2] - tau[:2]).max() <= 0.1
            assert abs(a.tau_achieved[2]) < abs(tau[2])
            assert np.sign(a.tau_achieved[2]) == np.sign(tau[2])
    assert max_df <= 1e-3, max_df
    assert max_dtau <= 1e-3, max_dtau


def test_fallback_is_nearest_achievable(kin, fast):
    """No tension in the box reaches τ better in the W-norm (random probes)."""
    rng = np.random.default_rng(3)
    for q, tau in zip(rng.uniform(Q_LO, Q_HI, (50, 3)), _infeasible_taus(rng, 50), strict=False):
        jac = kin.jacobian(q)
        sol = fast.solve(jac, tau)
        best = _fallback_objective(fast, jac, tau, sol.tension_n)
        probes = np.clip(sol.tension_n + rng.normal(scale=5.0, size=(200, 6)), F_MIN, F_MAX)
        for p in probes:
            assert _fallback_objective(fast, jac, tau, p) >= best - 1e-9 * abs(best)


@pytest.mark.parametrize("name", ["daqp", "cvxpy"])
def test_non_finite_input_is_safe(kin, name):
    s = make_tension_solver({"solver": name})
    jac = kin.jacobian(np.array([0.1, 0.2, 0.3]))
    for j, t in [(jac, np.array([np.nan, 0, 0])), (jac, np.array([0, 0, np.inf])),
                 (np.full((6, 3), np.nan), np.zeros(3))]:
        sol = s.solve(j, t)
        assert not sol.feasible and sol.status == "invalid_input"
        assert np.isfinite(sol.tension_n).all() and np.isfinite(sol.tau_achieved).all()
        assert sol.tension_n.min() >= F_MIN and sol.tension_n.max() <= F_MAX


def test_weights_change_the_tradeoff(kin):
    """Weighting the slide above attitude makes the solver give up attitude instead."""
    jac = kin.jacobian(np.array([0.4, -0.3, 0.5]))
    tau = np.array([3.0, -3.0, 2000.0])
    att = make_tension_solver({"fallback_weights": [1000.0, 1000.0, 1.0]}).solve(jac, tau)
    thr = make_tension_solver({"fallback_weights": [0.01, 0.01, 1.0]}).solve(jac, tau)
    assert np.abs(att.tau_achieved[:2] - tau[:2]).max() < np.abs(thr.tau_achieved[:2]
                                                                  - tau[:2]).max()
    assert thr.tau_achieved[2] >= att.tau_achieved[2] - 1e-9
