"""Computed muscle control: joint forces τ → six wire tensions f (DESIGN.md §2, §5 'QP').

Sign convention (paper): τ = −J_mᵀ f, with J_m = ∂g/∂q (6×3) from
:class:`ramiel_lab.kinematics.WireKinematics` and τ = (roll torque [N·m],
pitch torque [N·m], slide force [N]). A wire pulls (f > 0) to shorten itself.

Primary problem (the equality QP, "feasible")::

    minimise   ‖f‖²
    subject to −J_mᵀ f = τ,   f_min ≤ f ≤ f_max

Fallback (when no f in the box produces τ, e.g. while thrust saturates) — the
*nearest achievable τ* in the W-weighted norm, with a tiny tension penalty that
makes the minimiser unique (the ε → 0 limit is "nearest τ, then least ‖f‖")::

    minimise   ‖W (−J_mᵀ f − τ)‖² + ε ‖f‖²
    subject to f_min ≤ f ≤ f_max

W = diag(fallback_weights) is per unit of the residual: the defaults (1000 per N·m
on roll and pitch, 1 per N on the slide) make one N·m of attitude error cost as
much as 1000 N of missing slide force, so the body attitude is kept while thrust
saturates: the quadratic trade leaves an attitude error of about r_s·k/w_att²
(r_s the missing slide force, k ≈ 6 N of wire force per N·m), ≤ 0.05 N·m at 3000 N
requested with the defaults. The solution is then ``feasible=False``, status
``"fallback"``.

The decision is made the same way for every solver (the template method
:meth:`TensionSolver.solve`): the equality QP is accepted only if the solver
reports it solved AND ``max|−J_mᵀ f − τ| ≤ eq_tol`` (after clipping f into the
box); otherwise the fallback runs. The returned tension is always finite and
inside [f_min, f_max], whatever the input.

Solvers, by name (:func:`make_tension_solver`; settings: :class:`TensionQPConfig`, the
``controller.qp`` node):

* ``"daqp"`` — hot path; the dual active-set solver DAQP (exact; ≈ 5 µs per QP
  call, ≈ 10 µs per solve() on the lab machines).
* ``"cvxpy"`` — the reference: two parametrised (DPP) cvxpy problems built once and
  re-solved with Clarabel at tightened tolerances (retried at looser ones when Clarabel
  only reaches "almost solved", keeping the better of the two).
"""

from __future__ import annotations

import abc
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import ConfigError
from ..robot import JOINT_NAMES, N_WIRES
from ..schemas import as_dataclass
from .schemas import TensionQPConfig

__all__ = [
    "CvxpyTensionSolver",
    "DaqpTensionSolver",
    "TensionQPConfig",
    "TensionSolution",
    "TensionSolver",
    "TensionSolverError",
    "make_tension_solver",
    "solver_names",
]

N_JOINTS = len(JOINT_NAMES)


class TensionSolverError(ConfigError, ValueError):
    """Bad tension-QP configuration (unknown solver name, inconsistent bounds, ...)."""


@dataclass(slots=True)
class TensionSolution:
    tension_n: np.ndarray  # (6,) always finite and within [f_min, f_max]
    tau_achieved: np.ndarray  # (3,) = −J_mᵀ tension_n
    feasible: bool  # True iff the equality QP was solved (τ reproduced within eq_tol)
    status: str  # "optimal" | "fallback" | "fallback_clipped" | "invalid_input"


def _to_config(cfg: Any) -> TensionQPConfig:
    """A validated TensionQPConfig from a TensionQPConfig, a DictConfig/dict with the same
    keys, or None (defaults)."""
    out = as_dataclass(cfg, TensionQPConfig)
    if not (np.isfinite(out.f_min_n) and np.isfinite(out.f_max_n)
            and 0.0 <= out.f_min_n < out.f_max_n):
        raise TensionSolverError(
            f"tension QP: need 0 <= f_min_n < f_max_n, got f_min_n={out.f_min_n}, "
            f"f_max_n={out.f_max_n}")
    w = np.asarray(out.fallback_weights, float)
    if w.shape != (N_JOINTS,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise TensionSolverError(
            f"tension QP: fallback_weights must be 3 positive numbers (roll, pitch, slide), "
            f"got {list(out.fallback_weights)}")
    if not (np.isfinite(out.fallback_reg) and out.fallback_reg > 0):
        raise TensionSolverError(f"tension QP: fallback_reg must be > 0, got {out.fallback_reg}")
    if not (np.isfinite(out.eq_tol) and out.eq_tol > 0):
        raise TensionSolverError(f"tension QP: eq_tol must be > 0, got {out.eq_tol}")
    return out


class TensionSolver(abc.ABC):
    """τ (3,) and J_m (6, 3) → :class:`TensionSolution`. Subclasses supply the two QPs."""

    name: ClassVar[str] = ""

    def __init__(self, cfg: Any = None) -> None:
        self.cfg = _to_config(cfg)
        self.f_min = float(self.cfg.f_min_n)
        self.f_max = float(self.cfg.f_max_n)
        self.eq_tol = float(self.cfg.eq_tol)
        self.w2 = np.asarray(self.cfg.fallback_weights, float) ** 2  # diag(W²)
        self.eps = float(self.cfg.fallback_reg)
        self._f_min_vec = np.full(N_WIRES, self.f_min)

    # ---- the two problems, per solver --------------------------------------------
    @abc.abstractmethod
    def _solve_equality(self, jac_m: np.ndarray, tau: np.ndarray) -> np.ndarray | None:
        """min ‖f‖² s.t. −J_mᵀ f = τ, box. Return f, or None if the solver reports failure."""

    @abc.abstractmethod
    def _solve_fallback(self, jac_m: np.ndarray, tau: np.ndarray) -> np.ndarray | None:
        """min ‖W(−J_mᵀ f − τ)‖² + ε‖f‖² over the box. Return f, or None on failure."""

    # ---- shared decision logic -----------------------------------------------------
    def solve(self, jac_m: np.ndarray, tau: np.ndarray) -> TensionSolution:
        jac_m = np.asarray(jac_m, dtype=float)
        tau = np.asarray(tau, dtype=float)
        if jac_m.shape != (N_WIRES, N_JOINTS) or tau.shape != (N_JOINTS,):
            raise ValueError(f"tension QP: expected jac_m (6, 3) and tau (3,), "
                             f"got {jac_m.shape} and {tau.shape}")
        # Hot path. No explicit finiteness test here: NaN/inf in jac_m or tau makes the
        # residual test below False (NaN comparisons are False), which leads to the
        # validated slow path.
        f = self._solve_equality(jac_m, tau)
        if f is not None:
            # NaN stays NaN: rejected below
            np.minimum(np.maximum(f, self.f_min, out=f), self.f_max, out=f)
            jf = jac_m.T @ f
            r = jf + tau  # = τ − τ_achieved
            tol = self.eq_tol
            # = max|r| <= eq_tol on three floats (NaN fails it, as np.abs(r).max() did)
            if all(-tol <= v <= tol for v in r.tolist()):
                return TensionSolution(f, np.negative(jf, out=jf), True, "optimal")

        if not np.isfinite(float(jac_m.sum()) + float(tau.sum())):
            f = self._f_min_vec.copy()
            jac_ok = bool(np.isfinite(jac_m).all())
            tau_ach = -(jac_m.T @ f) if jac_ok else np.zeros(N_JOINTS)
            return TensionSolution(f, tau_ach, False, "invalid_input")

        f = self._solve_fallback(jac_m, tau)
        status = "fallback"
        if f is None or not np.isfinite(f).all():
            f = self._last_resort(jac_m, tau)
            status = "fallback_clipped"
        np.minimum(np.maximum(f, self.f_min, out=f), self.f_max, out=f)
        return TensionSolution(f, -(jac_m.T @ f), False, status)

    def _last_resort(self, jac_m: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Only if a fallback solver fails outright: regularised least squares, which
        solve() clips into the box like any other answer."""
        w2 = self.w2
        h = (jac_m * w2) @ jac_m.T + self.eps * np.eye(N_WIRES)
        f = np.linalg.solve(h, -(jac_m * w2) @ tau)
        # overflowing (finite but absurd) input can make f NaN or ±inf: NaN -> 0 and ±inf ->
        # ±largest float, both of which the clip in solve() turns into f_min or f_max
        return np.nan_to_num(f)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(f_min_n={self.f_min}, f_max_n={self.f_max}, "
            f"weights={list(self.cfg.fallback_weights)}, eps={self.eps})"
        )


class DaqpTensionSolver(TensionSolver):
    """Hot path: DAQP (dual active set, exact up to round-off)."""

    name = "daqp"

    def __init__(self, cfg: Any = None) -> None:
        super().__init__(cfg)
        import daqp

        self._daqp = daqp
        self._h_eq = np.eye(N_WIRES)
        self._c_eq = np.zeros(N_WIRES)
        self._sense_eq = np.array([0] * N_WIRES + [5] * N_JOINTS, dtype=np.int32)
        self._a_eq = np.empty((N_JOINTS, N_WIRES))
        self._bu_eq = np.empty(N_WIRES + N_JOINTS)
        self._bl_eq = np.empty(N_WIRES + N_JOINTS)
        self._bu_eq[:N_WIRES] = self.f_max
        self._bl_eq[:N_WIRES] = self.f_min
        # box-only problem: bounds only, A has zero rows
        self._a_box = np.zeros((0, N_WIRES))
        self._bu_box = np.full(N_WIRES, self.f_max)
        self._bl_box = np.full(N_WIRES, self.f_min)
        self._sense_box = np.zeros(N_WIRES, dtype=np.int32)
        self._eps_eye = self.eps * np.eye(N_WIRES)

    def _solve_equality(self, jac_m, tau):
        a = np.negative(jac_m.T, out=self._a_eq)  # C-contiguous (3, 6) buffer
        self._bu_eq[N_WIRES:] = tau
        self._bl_eq[N_WIRES:] = tau
        x, _, exitflag, _ = self._daqp.solve(
            self._h_eq, self._c_eq, a, self._bu_eq, self._bl_eq, self._sense_eq
        )
        return x if exitflag == 1 else None

    def _solve_fallback(self, jac_m, tau):
        jw2 = jac_m * self.w2  # J W²
        h = jw2 @ jac_m.T + self._eps_eye  # ½ fᵀ H f + cᵀ f, same minimiser
        c = jw2 @ tau
        x, _, exitflag, _ = self._daqp.solve(
            h, c, self._a_box, self._bu_box, self._bl_box, self._sense_box
        )
        return x if exitflag == 1 else None


class CvxpyTensionSolver(TensionSolver):
    """Reference: cvxpy (DPP, built once) + Clarabel with tightened tolerances."""

    name = "cvxpy"
    CLARABEL_SETTINGS: ClassVar[dict[str, Any]] = dict(
        tol_gap_abs=1e-14,
        tol_gap_rel=1e-14,
        tol_feas=1e-14,
        tol_ktratio=1e-10,
        tol_infeas_abs=1e-10,
        tol_infeas_rel=1e-10,
        max_iter=200,
    )
    CLARABEL_RETRY_SETTINGS: ClassVar[dict[str, Any]] = dict(
        tol_gap_abs=1e-11,
        tol_gap_rel=1e-11,
        tol_feas=1e-11,
        tol_ktratio=1e-9,
        tol_infeas_abs=1e-10,
        tol_infeas_rel=1e-10,
        max_iter=200,
    )

    def __init__(self, cfg: Any = None) -> None:
        super().__init__(cfg)
        import cvxpy as cp

        self._cp = cp
        self._jac = cp.Parameter((N_WIRES, N_JOINTS), name="jac_m")
        self._tau = cp.Parameter(N_JOINTS, name="tau")
        f = cp.Variable(N_WIRES, name="tension_n")
        box = [f >= self.f_min, f <= self.f_max]
        self._f_eq = f
        self._prob_eq = cp.Problem(
            cp.Minimize(cp.sum_squares(f)), [-self._jac.T @ f == self._tau, *box]
        )
        # Fallback, expanded (the constant ‖Wτ‖² dropped) and scaled so that Clarabel's
        # relative tolerances stay meaningful for any |τ|: x = f / f_max and, with
        # s = max(f_max²‖WJ_mᵀ‖², f_max‖J_m W² τ‖, 1),
        #   (‖W(−J_mᵀf − τ)‖² + ε‖f‖² − ‖Wτ‖²) / s
        #     = ‖P x‖² + ε' ‖x‖² + 2 cᵀx,   P = f_max WJ_mᵀ/√s, c = f_max J_m W²τ / s,
        #   ε' = ε f_max² / s.  Same minimiser as the definition in the module docstring.
        self._w = np.sqrt(self.w2)
        self._p_fb = cp.Parameter((N_JOINTS, N_WIRES), name="p")
        self._c_fb = cp.Parameter(N_WIRES, name="c")
        self._eps_fb = cp.Parameter(nonneg=True, name="eps")
        x = cp.Variable(N_WIRES, name="tension_fb_scaled")
        self._x_fb = x
        self._prob_fb = cp.Problem(
            cp.Minimize(
                cp.sum_squares(self._p_fb @ x)
                + self._eps_fb * cp.sum_squares(x)
                + 2.0 * (self._c_fb @ x)
            ),
            [x >= self.f_min / self.f_max, x <= 1.0],
        )
        assert self._prob_eq.is_dpp() and self._prob_fb.is_dpp()

    def _run(self, prob, var) -> np.ndarray | None:
        """Solve at the tight tolerances; if Clarabel only reaches "almost solved" there,
        retry at the looser ones and keep the better (lower objective) of the two."""
        cp = self._cp
        best: tuple[float, np.ndarray] | None = None
        for settings in (self.CLARABEL_SETTINGS, self.CLARABEL_RETRY_SETTINGS):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # "solution may be inaccurate"
                    prob.solve(solver=cp.CLARABEL, **settings)
            except cp.error.SolverError:
                continue
            if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or var.value is None:
                continue
            x = np.array(var.value, dtype=float)
            if prob.status == cp.OPTIMAL and best is None:
                return x
            if best is None or float(prob.value) < best[0]:
                best = (float(prob.value), x)
            if prob.status == cp.OPTIMAL:
                break
        return None if best is None else best[1]

    def _solve_equality(self, jac_m, tau):
        if not (np.isfinite(jac_m).all() and np.isfinite(tau).all()):
            return None  # cvxpy rejects non-finite parameters; solve() reports it
        self._jac.value = jac_m
        self._tau.value = tau
        return self._run(self._prob_eq, self._f_eq)

    def _solve_fallback(self, jac_m, tau):
        fm = self.f_max
        wjt = self._w[:, None] * jac_m.T  # W J_mᵀ (3, 6)
        c = (jac_m * self.w2) @ tau  # J_m W² τ
        scale = max(fm * fm * float(np.sum(wjt * wjt)), fm * float(np.linalg.norm(c)), 1.0)
        self._p_fb.value = wjt * (fm / np.sqrt(scale))
        self._c_fb.value = c * (fm / scale)
        self._eps_fb.value = self.eps * fm * fm / scale
        x = self._run(self._prob_fb, self._x_fb)
        return None if x is None else x * fm


_SOLVERS: dict[str, type[TensionSolver]] = {
    DaqpTensionSolver.name: DaqpTensionSolver,
    CvxpyTensionSolver.name: CvxpyTensionSolver,
}


def solver_names() -> list[str]:
    return sorted(_SOLVERS)


def make_tension_solver(cfg: Any = None) -> TensionSolver:
    """Build the solver named by ``cfg.solver`` (TensionQPConfig, DictConfig, dict or None)."""
    cfg = as_dataclass(cfg, TensionQPConfig)
    name = str(cfg.solver)
    try:
        cls = _SOLVERS[name]
    except KeyError:
        raise TensionSolverError(
            f"unknown tension solver {name!r}; valid names: {', '.join(solver_names())}"
        ) from None
    return cls(cfg)
