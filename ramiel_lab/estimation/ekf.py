"""Joint-state EKF from the wire encoders (DESIGN.md §2).

State x = [q; q̇] ∈ R⁶, q = (roll [rad], pitch [rad], slide [m]).
Measurement z = [l; l̇] ∈ R¹² (calibrated wire *path* lengths [m] and their rates [m/s]).

    x_{i+1} = F x_i + w,     F = [[I, dt I], [0, I]]         (constant velocity)
    z_i     = h(x_i) + v,    h(x) = [g(q); J_m(q) q̇]

with the analytic measurement Jacobian

    H = [[J_m,            0  ],
         [∂(J_m q̇)/∂q,   J_m ]].

The lower-left block is the Hessian of g contracted with q̇. Writing p_i(q) for the leg
anchor of wire i (gimbal frame), d_i = p_i − b_i, g_i = |d_i|, u_i = d_i / g_i and
w_i = Σ_j ∂p_i/∂q_j q̇_j (the anchor velocity, so ġ_i = u_i·w_i):

    ∂ġ_i/∂q_k = (∂p_i/∂q_k · w_i − J_ik ġ_i) / g_i  +  u_i · ∂w_i/∂q_k

(first term: the change of the wire direction u, second: the change of the anchor
velocity). ∂w/∂q_k needs the second derivatives of p = Rx(roll) Ry(pitch) (a − slide e_z),
which are products of Rx, Rx', Rx'' with Ry, Ry', Ry''.

Two numerically equivalent implementations of one EKF step:

* ``implementation="filterpy"``: filterpy's :class:`ExtendedKalmanFilter` (``predict`` +
  ``update`` with the 12×12 innovation inverse and the Joseph-form covariance update),
  the reference.
* ``implementation="fast"`` (the default): the same filter with the update written in
  information form for the diagonal R, ``P⁺ = (I + P Hᵀ R⁻¹ H)⁻¹ P``,
  ``K = P⁺ Hᵀ R⁻¹`` — one 6×6 solve instead of a 12×12 inverse, and no generic-code
  overhead. ``tests/test_estimation.py`` checks it against the filterpy path step for step
  (same estimates to ~1e-13) over trajectories with touchdowns and slack wires.
  Per step (dev machine, ``benchmarks/bench_estimation.py``): fast ≈ 34 µs median, of which
  ≈ 21 µs is h(x), H(x) (shared by both paths); filterpy ≈ 57-62 µs.

Down-weighting: on the rising edge of ``touchdown`` the retracting wires
(:data:`ramiel_lab.robot.RETRACT_WIRES`) get both their length and speed variances
multiplied by ``downweight_factor`` for ``touchdown_downweight_s``; any wire flagged
``slack`` gets the same while it is flagged.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..robot import N_WIRES, RETRACT_WIRES
from ..schemas import as_dataclass
from .schemas import EstimatorConfig

try:  # LAPACK dgesv through numpy's own gufunc: what np.linalg.solve calls, without its
    # ~5 µs of Python checks; scipy.linalg's dgesv (used before) gives the same bits but
    # importing scipy.linalg costs a run ~20 MB and ~0.15 s (issue 15)
    from numpy.linalg._umath_linalg import solve as _gesv_ufunc

    def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _gesv_ufunc(a, b, signature="dd->d")
except ImportError:  # pragma: no cover - a numpy without the private module
    _solve = np.linalg.solve

__all__ = ["EstimatorConfig", "JointEKF", "measurement_model"]


def _vec(x: Any, n: int, what: str) -> np.ndarray:
    a = np.asarray(list(x) if not isinstance(x, np.ndarray) else x, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise ValueError(f"{what}: expected {n} values, got shape {a.shape}")
    return a


# --------------------------------------------------------------------------- h(x), H(x)


class _MeasurementModel:
    """h(x) and H(x) for the six wires, vectorised over the wires.

    All leg-side vectors are affine in v_aug = [a − slide e_z; 1]: each quantity below is
    a 3×4 matrix M_m with  quantity_i = M_m v_aug,i  for wire i. They are built from the
    products Rx^(i) Ry^(j) (i-th / j-th derivative), which have the closed form

        Rx^(i) Ry^(j) = [[x C', 0, x S'], [S S', C y, -S C'], [-C S', S y, C C']],

    x = δ_i0, y = δ_j0, (C, S) = i-th derivative of (cos roll, sin roll), (C', S') the
    j-th derivative of (cos pitch, sin pitch). Quantities (m): 0 p, 1 ∂p/∂roll,
    2 ∂p/∂pitch, 3 ∂p/∂slide, 4 w = ṗ, 5 ∂w/∂roll, 6 ∂w/∂pitch, 7 ∂w/∂slide.
    """

    def __init__(self, kin: Any) -> None:
        a = np.asarray(kin.a, float)
        self.b = np.asarray(kin.b, float).copy()
        n = a.shape[0]
        self.n = n
        self._a_aug = np.hstack([a, np.ones((n, 1))])  # homogeneous leg anchors
        self._ez_aug = np.array([0.0, 0.0, 1.0, 0.0])
        self.H = np.zeros((2 * n, 6))
        self.h = np.zeros(2 * n)

    @staticmethod
    def affine_maps(x: np.ndarray) -> np.ndarray:
        """The eight 3×4 maps, as a (24, 4) array ordered (xyz component k, quantity m)."""
        r, p, _s, rd, pd, sd = x.tolist()
        cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
        crcp, crsp, srcp, srsp = cr * cp, cr * sp, sr * cp, sr * sp
        # The products Rx^(i) Ry^(j), row-major (for reading the table below):
        #   Rx Ry   = (cp, 0, sp, srsp, cr, -srcp, -crsp, sr, crcp)
        #   Rx' Ry  = (0, 0, 0, crsp, -sr, -crcp, srsp, cr, -srcp)
        #   Rx Ry'  = (-sp, 0, cp, srcp, 0, srsp, -crcp, 0, -crsp)
        #   Rx'' Ry = (0, 0, 0, -srsp, -cr, srcp, crsp, -sr, -crcp)
        #   Rx' Ry' = (0, 0, 0, crcp, 0, crsp, srcp, 0, srsp)
        #   Rx Ry'' = (-cp, 0, -sp, -srsp, 0, srcp, crsp, 0, -crcp)
        # Row k of quantity m (4 entries: 3 on a − slide e_z, 1 constant):
        #   p: (Rx Ry)_k | 0;  ∂p/∂r: (Rx'Ry)_k | 0;  ∂p/∂p: (Rx Ry')_k | 0;
        #   ∂p/∂s: 0 | −(Rx Ry)_k3;  w: (Rx'Ry rd + Rx Ry' pd)_k | −(Rx Ry)_k3 sd;
        #   ∂w/∂r: (Rx''Ry rd + Rx'Ry' pd)_k | −(Rx'Ry)_k3 sd;
        #   ∂w/∂p: (Rx'Ry' rd + Rx Ry'' pd)_k | −(Rx Ry')_k3 sd;
        #   ∂w/∂s: 0 | −(Rx'Ry)_k3 rd − (Rx Ry')_k3 pd.
        # Unrolled (a loop with indexing costs ~3 µs more per call).
        rows = (
            # component x: p, dp/dr, dp/dp, dp/ds, w, dw/dr, dw/dp, dw/ds
            cp, 0.0, sp, 0.0,
            0.0, 0.0, 0.0, 0.0,
            -sp, 0.0, cp, 0.0,
            0.0, 0.0, 0.0, -sp,
            -sp * pd, 0.0, cp * pd, -sp * sd,
            0.0, 0.0, 0.0, 0.0,
            -cp * pd, 0.0, -sp * pd, -cp * sd,
            0.0, 0.0, 0.0, -cp * pd,
            # component y: p, dp/dr, dp/dp, dp/ds, w, dw/dr, dw/dp, dw/ds
            srsp, cr, -srcp, 0.0,
            crsp, -sr, -crcp, 0.0,
            srcp, 0.0, srsp, 0.0,
            0.0, 0.0, 0.0, srcp,
            crsp * rd + srcp * pd, -sr * rd, -crcp * rd + srsp * pd, srcp * sd,
            -srsp * rd + crcp * pd, -cr * rd, srcp * rd + crsp * pd, crcp * sd,
            crcp * rd - srsp * pd, 0.0, crsp * rd + srcp * pd, -srsp * sd,
            0.0, 0.0, 0.0, crcp * rd - srsp * pd,
            # component z: p, dp/dr, dp/dp, dp/ds, w, dw/dr, dw/dp, dw/ds
            -crsp, sr, crcp, 0.0,
            srsp, cr, -srcp, 0.0,
            -crcp, 0.0, -crsp, 0.0,
            0.0, 0.0, 0.0, -crcp,
            srsp * rd - crcp * pd, cr * rd, -srcp * rd - crsp * pd, -crcp * sd,
            crsp * rd + srcp * pd, -sr * rd, -crcp * rd + srsp * pd, srcp * sd,
            srcp * rd + crsp * pd, 0.0, srsp * rd - crcp * pd, crsp * sd,
            0.0, 0.0, 0.0, srcp * rd + crsp * pd,
        )
        return np.array(rows).reshape(24, 4)

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Returns (h (12,), H (12, 6)); both are internal buffers, overwritten next call.

        Every product needed is an entry of one Gram matrix per wire, G = TᵀT over the
        xyz components of the eight quantities (with p − b in place of p): g² = G₀₀,
        g·J_m = G₀,₁..₃, g·ġ = G₀₄, g·(u·∂w/∂q) = G₀,₅..₇, ∂p/∂q·w = G₄,₁..₃ — one batched
        product instead of an einsum and two (issue 15: fewer small numpy calls)."""
        M = self.affine_maps(x)
        v = self._a_aug - float(x[2]) * self._ez_aug  # (n, 4)
        T = (v @ M.T).reshape(self.n, 3, 8)  # (wire, xyz, quantity)
        T[:, :, 0] -= self.b  # d = p − b
        G = T.transpose(0, 2, 1) @ T  # (wire, quantity, quantity)
        n = self.n
        h, H = self.h, self.H
        g = np.sqrt(G[:, 0, 0])
        h[:n] = g
        gu = G[:, 0, 1:] / g[:, None]  # u · [∂p/∂q, w, ∂w/∂q]  (n, 7)
        jac = gu[:, 0:3]
        gd = gu[:, 3:4]
        h[n:] = gd[:, 0]
        H[:n, :3] = jac
        H[n:, 3:] = jac
        H[n:, :3] = (G[:, 4, 1:4] - jac * gd) / g[:, None] + gu[:, 4:7]
        return h, H


def measurement_model(kin: Any, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h(x) (12,) and its analytic Jacobian H(x) (12, 6) for the wire kinematics ``kin``."""
    h, H = _MeasurementModel(kin)(np.asarray(x, float).reshape(6))
    return h.copy(), H.copy()


# --------------------------------------------------------------------------- the EKF


class JointEKF:
    """EKF on x = [q; q̇] from wire path lengths and speeds, one :meth:`step` per tick.

    Args:
        kin: :class:`ramiel_lab.kinematics.WireKinematics` (uses its anchors ``a``, ``b``).
        cfg: :class:`EstimatorConfig` (or a DictConfig / dict with its fields).
        dt_s: the control period.
        q0: initial joint estimate (3,); q̇ starts at 0.
    """

    def __init__(self, kin: Any, cfg: Any, dt_s: float, q0: Any) -> None:
        self.kin = kin
        self.cfg = cfg = as_dataclass(cfg, EstimatorConfig)
        self.dt_s = float(dt_s)
        impl = str(cfg.implementation)
        if impl not in ("fast", "filterpy"):
            raise ValueError(f"estimator.implementation: 'fast' or 'filterpy', got {impl!r}")
        self.implementation = impl
        dt = self.dt_s
        sq = _vec(cfg.process_noise_q_rad_rad_m_per_sqrt_s, 3, "process noise q")
        sqd = _vec(cfg.process_noise_qd_radps_radps_mps_per_sqrt_s, 3, "process noise qd")
        self.Q = np.diag(np.concatenate([sq**2, sqd**2]) * dt)
        self.F = np.eye(6)
        self.F[:3, 3:] = dt * np.eye(3)
        self._FT = self.F.T.copy()
        self._P0 = np.diag(np.concatenate([
            _vec(cfg.initial_std_q_rad_rad_m, 3, "initial std q"),
            _vec(cfg.initial_std_qd_radps_radps_mps, 3, "initial std qd")]) ** 2)
        n = N_WIRES
        self._R_base = np.concatenate([
            np.full(n, float(cfg.wire_length_std_m) ** 2),
            np.full(n, float(cfg.wire_speed_std_mps) ** 2)])
        self.downweight_factor = float(cfg.downweight_factor)
        self.touchdown_downweight_s = float(cfg.touchdown_downweight_s)
        self.slack_tension_threshold_n = float(cfg.slack_tension_threshold_n)
        self._downweight_ticks = round(self.touchdown_downweight_s / dt)
        self._retract = np.zeros(n, bool)
        self._retract[list(RETRACT_WIRES)] = True
        self._model = _MeasurementModel(kin)
        self._z = np.empty(2 * n)
        self._I6 = np.eye(6)
        self._rhs = np.empty((6, 7))  # the update's right-hand side [P | P y]
        if impl == "filterpy":
            from filterpy.kalman import ExtendedKalmanFilter

            self._kf = ExtendedKalmanFilter(dim_x=6, dim_z=2 * n)
            self._kf.F = self.F.copy()
            self._kf.Q = self.Q.copy()
        self.reset(q0)

    # ---- state -------------------------------------------------------------------
    def reset(self, q0: Any, qd0: Any = 0.0) -> None:
        """Restart at q0 (3,), q̇0 (3,) or scalar, with the configured initial covariance."""
        x = np.empty(6)
        x[:3] = _vec(q0, 3, "q0")
        x[3:] = np.broadcast_to(np.asarray(qd0, float), (3,))
        self._x = x
        self._P = self._P0.copy()
        self._ticks_left = 0  # down-weighting of the retracting wires after touchdown
        self._prev_touchdown = False
        self.weighted_down = np.zeros(N_WIRES, bool)  # last step's down-weighted wires
        if self.implementation == "filterpy":
            self._kf.x = x.copy()  # 1-D state: keeps filterpy's x/z shapes consistent
            self._kf.P = self._P0.copy()

    @property
    def x(self) -> np.ndarray:
        """[q; q̇] (6,), a copy."""
        return (self._kf.x if self.implementation == "filterpy" else self._x).copy()

    @property
    def P(self) -> np.ndarray:
        return (self._kf.P if self.implementation == "filterpy" else self._P).copy()

    @property
    def q(self) -> np.ndarray:
        return self.x[:3]

    @property
    def qd(self) -> np.ndarray:
        return self.x[3:]

    def wire_jacobian(self) -> np.ndarray:
        """J_m (6, 3) as the last :meth:`step` evaluated it (at its predicted state, before
        the update), a copy: the block of H the update used, so a caller that needs J_m
        near q̂ (the tension QP) need not recompute it."""
        return self._model.H[:N_WIRES, :3].copy()

    def slack_from_tension(self, tension_n: np.ndarray) -> np.ndarray:
        """Slack flags (6,) bool: measured tension below ``slack_tension_threshold_n``."""
        return np.asarray(tension_n, float) < self.slack_tension_threshold_n

    def measurement_variance(self, *, touchdown: bool = False,
                             slack: np.ndarray | None = None) -> np.ndarray:
        """Diagonal of R (12,) for this tick; advances the touchdown window (used by step)."""
        if touchdown and not self._prev_touchdown:
            self._ticks_left = self._downweight_ticks
        self._prev_touchdown = bool(touchdown)
        down = self._retract if self._ticks_left > 0 else None
        if self._ticks_left > 0:
            self._ticks_left -= 1
        if slack is not None:
            sl = np.asarray(slack, bool).reshape(N_WIRES)
            down = sl if down is None else (down | sl)
        if down is None or not any(down.tolist()):  # (ndarray.any: a Python-level wrapper)
            self.weighted_down = np.zeros(N_WIRES, bool)
            return self._R_base
        self.weighted_down = down.copy()
        r = self._R_base.copy()
        dd = np.concatenate([down, down])
        r[dd] *= self.downweight_factor
        return r

    # ---- one tick ----------------------------------------------------------------
    def step(self, wire_len_m: np.ndarray, wire_speed_mps: np.ndarray, *,
             touchdown: bool = False,
             slack: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Predict + update with one tick of wire path lengths [m] and speeds [m/s].

        ``touchdown``: the controller's touchdown flag; its rising edge starts the
        ``touchdown_downweight_s`` window for the retracting wires (a one-tick pulse and a
        level "in contact" signal behave the same). ``slack``: (6,) bool, wires whose
        measurement is inflated this tick. Returns (q_est (3,), q̇_est (3,)) as new arrays.
        """
        z = self._z
        z[:N_WIRES] = wire_len_m
        z[N_WIRES:] = wire_speed_mps
        rdiag = self.measurement_variance(touchdown=touchdown, slack=slack)
        if self.implementation == "filterpy":
            return self._step_filterpy(z, rdiag)
        return self._step_fast(z, rdiag)

    def _step_fast(self, z: np.ndarray, rdiag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # predict (F = [[I, dt I], [0, I]]: x's q part moves by dt q̇)
        x = self.F @ self._x
        P = self.F @ self._P @ self._FT + self.Q
        # update, information form for diagonal R:  P⁺ = (I + P HᵀR⁻¹H)⁻¹ P, and
        # x⁺ = x + P⁺ HᵀR⁻¹ (z − h) = x + (I + P HᵀR⁻¹H)⁻¹ P y: both from one solve with
        # the right-hand side [P | P y]
        h, H = self._model(x)
        HtRi = H.T / rdiag  # (6, 12)
        A = self._I6 + P @ (HtRi @ H)
        rhs = self._rhs
        rhs[:, :6] = P
        rhs[:, 6] = P @ (HtRi @ (z - h))
        sol = _solve(A, rhs)
        # a singular system comes back as NaN (numpy's gufunc; np.linalg.solve raises)
        if not math.isfinite(sol[0, 0]) and np.isfinite(A).all():
            raise np.linalg.LinAlgError("JointEKF update: singular system (dgesv)")
        P = sol[:, :6]
        P = 0.5 * (P + P.T)
        x = x + sol[:, 6]
        self._x = x
        self._P = P
        return x[:3].copy(), x[3:].copy()

    def _step_filterpy(self, z: np.ndarray, rdiag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        kf = self._kf
        kf.predict()
        model = self._model
        cache = {}

        def hjac(x: np.ndarray) -> np.ndarray:
            h, H = model(x)
            cache["h"] = h
            return H

        def hx(x: np.ndarray) -> np.ndarray:  # filterpy calls it after hjac, same x
            return cache["h"]

        kf.update(z.copy(), HJacobian=hjac, Hx=hx, R=np.diag(rdiag))
        x = kf.x
        return x[:3].copy(), x[3:].copy()


