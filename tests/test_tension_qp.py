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
from hypothesis import HealthCheck, given, settings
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


# Function scope on purpose (building a solver takes milliseconds): mutation testing credits
# a fixture's construction to the test that first builds it, so a module-scoped solver would
# leave its __init__'s mutants untried by every later test (docs/testing.md).
@pytest.fixture
def fast() -> TensionSolver:
    return make_tension_solver(TensionQPConfig(solver="daqp", f_min_n=F_MIN, f_max_n=F_MAX))


@pytest.fixture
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


def test_config_from_a_mapping_is_normalised():
    """A dict (or DictConfig) with some keys: those are used (as floats), the rest default."""
    d = TensionQPConfig()
    cfg = {"solver": "cvxpy", "f_min_n": 2, "f_max_n": 100, "eq_tol": 1e-5,
           "fallback_weights": [10, 20, 3], "fallback_reg": 1e-3}
    for given_cfg in (cfg, OmegaConf.create(cfg)):
        s = make_tension_solver(given_cfg)
        assert s.cfg == TensionQPConfig("cvxpy", 2.0, 100.0, 1e-5, [10.0, 20.0, 3.0], 1e-3)
        assert (s.f_min, s.f_max, s.eq_tol, s.eps) == (2.0, 100.0, 1e-5, 1e-3)
        np.testing.assert_array_equal(s.w2, [100.0, 400.0, 9.0])  # W² of the weights
    s = make_tension_solver({"f_max_n": 100.0})
    assert s.cfg == TensionQPConfig(f_max_n=100.0) and s.cfg.solver == d.solver


def test_config_from_a_partial_node():
    """A plain dict or a partial config node: the keys it has are used, missing ones
    default."""
    s = make_tension_solver({"solver": "cvxpy", "f_max_n": 100.0})
    assert s.name == "cvxpy" and s.cfg == TensionQPConfig(solver="cvxpy", f_max_n=100.0)
    partial = OmegaConf.create({"fallback_reg": 1e-3})
    assert make_tension_solver(partial).cfg == TensionQPConfig(fallback_reg=1e-3)


@pytest.mark.parametrize("good", [dict(f_min_n=0.0), dict(f_min_n=99.0, f_max_n=100.0),
                                  dict(eq_tol=1e-12), dict(fallback_reg=1e-12),
                                  dict(fallback_weights=[1e-9, 1e-9, 1e-9])])
def test_edge_configs_accepted(good):
    s = make_tension_solver(TensionQPConfig(**good))
    assert s.cfg == TensionQPConfig(**good)


NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize("bad, names", [
    (dict(f_min_n=10.0, f_max_n=5.0), "f_min_n < f_max_n"),
    (dict(f_min_n=5.0, f_max_n=5.0), "f_min_n < f_max_n"),
    (dict(f_min_n=-1.0), "f_min_n < f_max_n"), (dict(f_min_n=NAN), "f_min_n < f_max_n"),
    (dict(f_max_n=INF), "f_min_n < f_max_n"),
    (dict(fallback_weights=[1.0, 1.0]), "fallback_weights"),
    (dict(fallback_weights=[1.0, 0.0, 1.0]), "fallback_weights"),
    (dict(fallback_weights=[1.0, NAN, 1.0]), "fallback_weights"),
    (dict(fallback_reg=0.0), "fallback_reg"), (dict(fallback_reg=INF), "fallback_reg"),
    (dict(eq_tol=-1.0), "eq_tol"), (dict(eq_tol=0.0), "eq_tol"), (dict(eq_tol=NAN), "eq_tol"),
])
def test_bad_config_rejected(bad, names):
    """Rejected with the configuration error type, naming the offending setting."""
    from ramiel_lab.errors import ConfigError

    with pytest.raises(ConfigError, match=f"tension QP: .*{names}"):
        make_tension_solver(TensionQPConfig(**bad))
    with pytest.raises(ValueError):
        make_tension_solver(TensionQPConfig(**bad))


def test_repr_names_class_and_settings():
    s = make_tension_solver(TensionQPConfig(solver="cvxpy", f_min_n=2.0, f_max_n=100.0,
                                            fallback_weights=[10.0, 20.0, 3.0]))
    assert repr(s) == ("CvxpyTensionSolver(f_min_n=2.0, f_max_n=100.0, "
                       "weights=[10.0, 20.0, 3.0], eps=0.0001)")


@pytest.mark.parametrize("name", ["daqp", "cvxpy"])
def test_shape_errors(name):
    s = make_tension_solver({"solver": name})
    expected = r"expected jac_m \(6, 3\) and tau \(3,\), got "
    with pytest.raises(ValueError, match=expected + r"\(3, 6\) and \(3,\)"):
        s.solve(np.zeros((3, 6)), np.zeros(3))
    with pytest.raises(ValueError, match=expected + r"\(6, 3\) and \(6,\)"):
        s.solve(np.zeros((6, 3)), np.zeros(6))


# --------------------------------------------------------------------------- feasible


@pytest.mark.slow  # the same properties on 300 examples: test_feasible_hypothesis (default run)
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


# the solvers keep no state between solves, so one per test (not per example) is right
@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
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
        assert sol.feasible is False and sol.status == "invalid_input"
        assert np.isfinite(sol.tension_n).all() and np.isfinite(sol.tau_achieved).all()
        assert sol.tension_n.min() >= F_MIN and sol.tension_n.max() <= F_MAX
        if np.isfinite(j).all():  # only τ was bad: τ_achieved is still what f produces
            np.testing.assert_allclose(sol.tau_achieved, -j.T @ sol.tension_n, rtol=1e-12)
            assert np.abs(sol.tau_achieved).max() > 1.0


def test_weights_change_the_tradeoff(kin):
    """Weighting the slide above attitude makes the solver give up attitude instead."""
    jac = kin.jacobian(np.array([0.4, -0.3, 0.5]))
    tau = np.array([3.0, -3.0, 2000.0])
    att = make_tension_solver({"fallback_weights": [1000.0, 1000.0, 1.0]}).solve(jac, tau)
    thr = make_tension_solver({"fallback_weights": [0.01, 0.01, 1.0]}).solve(jac, tau)
    assert np.abs(att.tau_achieved[:2] - tau[:2]).max() < np.abs(thr.tau_achieved[:2]
                                                                  - tau[:2]).max()
    assert thr.tau_achieved[2] >= att.tau_achieved[2] - 1e-9


# --------------------------------------------------------------------------- optimality


def _kkt_violation(cfg: TensionQPConfig, jac, tau, f) -> float:
    """Largest violation of the KKT conditions of the fallback problem as the module docstring
    states it, min ½‖W(−J_mᵀf − τ)‖² + ½ε‖f‖² over the box, with W, ε and the box taken from
    the configuration (not from the solver), relative to the size of the gradient's terms:
    the gradient is zero on free wires, ≥ 0 on wires at f_min, ≤ 0 on wires at f_max."""
    w2 = np.asarray(cfg.fallback_weights, float) ** 2
    f_min, f_max = cfg.f_min_n, cfg.f_max_n
    r = -jac.T @ f - tau
    grad = -(jac * w2) @ r + cfg.fallback_reg * f
    size = np.abs(jac * w2).sum(axis=1) * np.abs(r).max() + cfg.fallback_reg * np.abs(f)
    at_lo = f <= f_min + 1e-6 * f_max
    at_hi = f >= f_max - 1e-6 * f_max
    free = ~(at_lo | at_hi)
    v = np.concatenate([np.abs(grad[free]), np.maximum(0.0, -grad[at_lo]),
                        np.maximum(0.0, grad[at_hi])]) / np.concatenate(
        [size[free], size[at_lo], size[at_hi]])
    return float(v.max())


FALLBACK_CONFIGS = {
    "defaults": {},
    # weak weights and a strong tension penalty: optima with several wires off their bounds,
    # where ε decides the answer
    "soft": dict(f_min_n=20.0, f_max_n=150.0, fallback_weights=[0.05, 0.05, 0.02],
                 fallback_reg=1e-2),
}


@pytest.mark.parametrize("config", list(FALLBACK_CONFIGS))
@pytest.mark.parametrize("name", ["daqp", "cvxpy"])
def test_fallback_satisfies_kkt_conditions(kin, name, config):
    """The fallback tension is a certified optimum of its QP (checked without the other
    solver): KKT residual ≤ 1e-9 relative (observed ≤ 1e-13)."""
    cfg = TensionQPConfig(solver=name, **FALLBACK_CONFIGS[config])
    s = make_tension_solver(cfg)
    rng = np.random.default_rng(12)
    free_wires = 0
    for q, tau in zip(rng.uniform(Q_LO, Q_HI, (60, 3)), _infeasible_taus(rng, 60), strict=True):
        jac = kin.jacobian(q)
        sol = s.solve(jac, tau)
        assert sol.status == "fallback" and sol.feasible is False
        f = sol.tension_n
        assert f.min() >= cfg.f_min_n and f.max() <= cfg.f_max_n
        assert _kkt_violation(cfg, jac, tau, f) <= 1e-9
        np.testing.assert_allclose(sol.tau_achieved, -jac.T @ f, rtol=0, atol=1e-9)
        free_wires += int(np.sum((f > cfg.f_min_n + 1e-3) & (f < cfg.f_max_n - 1e-3)))
    assert free_wires > 20  # the instances do exercise interior optima, not only vertices


@pytest.mark.parametrize("name", ["daqp", "cvxpy"])
def test_non_default_bounds_are_honoured(kin, name):
    """Both solvers use the configured box, not the defaults (5 N, 230 N)."""
    s = make_tension_solver(TensionQPConfig(solver=name, f_min_n=20.0, f_max_n=150.0))
    rng = np.random.default_rng(13)
    for q in rng.uniform(Q_LO, Q_HI, (20, 3)):
        jac = kin.jacobian(q)
        sol = s.solve(jac, np.zeros(3))  # least-norm internal tension: smallest wire at f_min
        assert sol.feasible and sol.tension_n.min() == pytest.approx(20.0, abs=1e-7)
        f0 = rng.uniform(20.0, 150.0, 6)
        sol = s.solve(jac, -jac.T @ f0)
        assert sol.feasible and np.abs(sol.tau_achieved + jac.T @ f0).max() <= 1e-8
        assert sol.tension_n.min() >= 20.0 and sol.tension_n.max() <= 150.0


@pytest.mark.parametrize("name", ["daqp", "cvxpy"])
def test_zero_jacobian_gives_least_tension(name):
    """No wire can act (J_m = 0): τ = 0 is met by any f, so the least-norm one, f_min
    everywhere; any other τ is unreachable and the fallback keeps the least tension too."""
    s = make_tension_solver({"solver": name})
    jac = np.zeros((6, 3))
    sol = s.solve(jac, np.zeros(3))
    assert sol.status == "optimal"
    np.testing.assert_allclose(sol.tension_n, F_MIN, atol=1e-7)
    for tau in (np.array([1.0, -2.0, 100.0]), np.array([0.0, 0.0, 1e4])):
        sol = s.solve(jac, tau)
        assert sol.status == "fallback"
        np.testing.assert_allclose(sol.tension_n, F_MIN, atol=1e-6)
        np.testing.assert_array_equal(sol.tau_achieved, 0.0)


# --------------------------------------------------------------------------- failure handling


class _FailingDaqp:
    """Stands in for the daqp module: returns ``x`` but reports failure (exitflag −1)."""

    def __init__(self, x):
        self.x = np.asarray(x, float)
        self.calls = 0

    def solve(self, *args, **kwargs):
        self.calls += 1
        return self.x.copy(), 0.0, -1, {}


# A wire geometry whose least-norm tensions can sit inside the box (J_m c > 0 is possible
# here, unlike on RAMIEL, where the internal-tension direction is orthogonal to it).
_OPEN_JAC = np.vstack([np.eye(3), np.eye(3)]) + 0.1 * np.arange(18).reshape(6, 3) / 18
_OPEN_F = _OPEN_JAC @ np.array([50.0, 60.0, 70.0])  # inside [5, 230], in range(J_m)


def test_qp_failure_is_not_trusted_and_last_resort_answers():
    """If DAQP reports failure, its x is not used even when it looks right: solve() falls
    through to the clipped regularised least squares ("fallback_clipped"), which is exact up
    to the ε bias where the box does not bind."""
    s = make_tension_solver({"solver": "daqp"})
    tau = -_OPEN_JAC.T @ _OPEN_F
    assert s.solve(_OPEN_JAC, tau).status == "optimal"  # the real solver
    np.testing.assert_allclose(s.solve(_OPEN_JAC, tau).tension_n, _OPEN_F, atol=1e-8)
    s._daqp = _FailingDaqp(_OPEN_F)  # the right answer, flagged as failed
    sol = s.solve(_OPEN_JAC, tau)
    assert s._daqp.calls == 2  # equality QP, then the fallback QP
    assert sol.status == "fallback_clipped" and not sol.feasible
    _check_common(sol, _OPEN_JAC)
    np.testing.assert_allclose(sol.tension_n, _OPEN_F, atol=1e-2)  # ε = 1e-4 bias
    np.testing.assert_allclose(sol.tau_achieved, tau, atol=1e-2)
    # ...and the bias is ridge shrinkage: the ε-regularised answer is the shorter one
    assert np.linalg.norm(_OPEN_F) - 1e-2 < np.linalg.norm(sol.tension_n) < np.linalg.norm(
        _OPEN_F)


def test_last_resort_clips_into_the_box(kin):
    """An unreachable τ with a failing QP solver: the least-squares answer leaves the box and
    is clipped back; it still pushes the right way (slide force of the requested sign)."""
    s = make_tension_solver({"solver": "daqp"})
    s._daqp = _FailingDaqp(np.full(6, 100.0))
    jac = kin.jacobian(np.array([0.1, -0.2, 0.4]))
    for sign in (1.0, -1.0):
        tau = np.array([0.0, 0.0, sign * 5000.0])
        sol = s.solve(jac, tau)
        assert sol.status == "fallback_clipped"
        _check_common(sol, jac)
        assert np.sign(sol.tau_achieved[2]) == sign
        assert np.isin(sol.tension_n, [F_MIN, F_MAX]).sum() >= 3  # clipped, not x = 100


@pytest.mark.parametrize("name", ["daqp", pytest.param("cvxpy", marks=pytest.mark.xfail(
    strict=True, raises=ValueError,
    reason="cvxpy reference: overflow in the fallback scaling gives a non-real parameter"))])
def test_overflowing_input_is_safe(name):
    """Finite but absurd inputs (the products overflow to inf/NaN) still give finite tensions
    in the box, as the module promises for any input."""
    s = make_tension_solver({"solver": name})
    jac = np.random.default_rng(0).normal(size=(6, 3)) * 1e160
    with np.errstate(all="ignore"):
        for tau in (np.zeros(3), np.array([1e300, 0.0, 0.0])):
            sol = s.solve(jac, tau)
            assert not sol.feasible
            assert np.isfinite(sol.tension_n).all()
            assert sol.tension_n.min() >= F_MIN and sol.tension_n.max() <= F_MAX


def test_reference_solver_failure_gives_last_resort(kin, monkeypatch):
    """If Clarabel raises (both tolerance settings), the reference solver reports failure and
    solve() still answers, through the last resort."""
    import cvxpy as cp

    s = make_tension_solver({"solver": "cvxpy"})

    def fail(*args, **kwargs):
        raise cp.error.SolverError("forced failure")

    monkeypatch.setattr(s._prob_eq, "solve", fail)
    monkeypatch.setattr(s._prob_fb, "solve", fail)
    jac = kin.jacobian(np.array([0.2, 0.1, 0.3]))
    for tau in (np.zeros(3), np.array([0.0, 0.0, 3000.0])):
        sol = s.solve(jac, tau)
        assert sol.status == "fallback_clipped" and not sol.feasible
        _check_common(sol, jac)


# --------------------------------------------------------------------------- returned arrays


@pytest.mark.parametrize("name", ["daqp", "cvxpy"])
def test_solutions_are_independent_arrays(kin, name):
    """A returned solution belongs to the caller: later solves do not change it, and writing
    to it does not change later answers (the hot path reuses buffers)."""
    s = make_tension_solver({"solver": name})
    jac = kin.jacobian(np.array([0.1, 0.2, 0.3]))
    cases = [np.zeros(3), -jac.T @ np.full(6, 100.0), np.array([0.0, 0.0, 4000.0]),
             np.array([np.nan, 0.0, 0.0])]
    first = [s.solve(jac, tau) for tau in cases]
    saved = [(a.tension_n.copy(), a.tau_achieved.copy()) for a in first]
    for sol in first:
        sol.tension_n[:] = 1e9
        sol.tau_achieved[:] = 1e9
    again = [s.solve(jac, tau) for tau in cases]
    for (f, t), sol in zip(saved, again, strict=True):  # (Clarabel is not bit-reproducible)
        np.testing.assert_allclose(sol.tension_n, f, rtol=0, atol=1e-9)
        np.testing.assert_allclose(sol.tau_achieved, t, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- reference retries


class _ScriptedProblem:
    """Stands in for a cvxpy problem: each solve() plays the next scripted Clarabel outcome,
    an exception or (status, objective value, variable value)."""

    def __init__(self, *outcomes):
        from types import SimpleNamespace

        self.outcomes = list(outcomes)
        self.settings: list[dict] = []
        self.var = SimpleNamespace(value=None)
        self.status = self.value = None

    def solve(self, solver=None, **settings):
        self.settings.append(settings)
        out = self.outcomes.pop(0)
        if isinstance(out, Exception):
            raise out
        self.status, self.value, self.var.value = out


def _x(v):
    return np.full(6, float(v))


def _retry_cases():
    import cvxpy as cp

    ok, rough, bad = cp.OPTIMAL, cp.OPTIMAL_INACCURATE, cp.INFEASIBLE
    err = cp.error.SolverError
    return [  # (outcomes, expected x or None, solve() calls)
        ([(ok, 1.0, _x(1))], _x(1), 1),  # solved at the tight tolerances: no retry
        ([err("x"), (ok, 2.0, _x(2))], _x(2), 2),
        ([(bad, None, None), (ok, 2.0, _x(2))], _x(2), 2),
        ([(ok, 1.0, None), (ok, 2.0, _x(2))], _x(2), 2),  # "optimal" without a value
        ([(rough, 2.0, _x(1)), (ok, 1.0, _x(2))], _x(2), 2),  # keep the lower objective
        ([(rough, 1.0, _x(1)), (ok, 2.0, _x(2))], _x(1), 2),
        ([(rough, 1.0, _x(1)), (rough, 2.0, _x(2))], _x(1), 2),
        ([(rough, 2.0, _x(1)), (rough, 1.0, _x(2))], _x(2), 2),
        ([(rough, 1.0, _x(1)), err("x")], _x(1), 2),
        ([err("x"), err("x")], None, 2),
        ([(bad, None, None), (bad, None, None)], None, 2),
    ]


@pytest.mark.parametrize("case", range(11))
def test_reference_retry_policy(case):
    """CvxpyTensionSolver._run: tight tolerances first; on failure or "almost solved", the
    looser ones; the lower objective of the usable answers wins; None if neither is usable."""
    outcomes, expected, calls = _retry_cases()[case]
    s = make_tension_solver({"solver": "cvxpy"})
    prob = _ScriptedProblem(*outcomes)
    x = s._run(prob, prob.var)
    if expected is None:
        assert x is None
    else:
        assert isinstance(x, np.ndarray) and x.dtype == float
        np.testing.assert_array_equal(x, expected)
    assert len(prob.settings) == calls
    assert prob.settings[0] == s.CLARABEL_SETTINGS
    if calls == 2:
        assert prob.settings[1] == s.CLARABEL_RETRY_SETTINGS
