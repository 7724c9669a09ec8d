"""What a wire module can measure, computed the same way on every backend.

The robot has no load cell: a wire module knows its motor current and its encoder. The
rope force is estimated from them as the module itself could (DESIGN.md §4, issue 9):

    F_rope ≈ k_F·I − a·ẅ − F_c·tanh(ẇ/v_s) − b·ẇ

with k_F the wire force per ampere (:attr:`RobotParams.wire_force_per_amp_n`), a the
rotor inertia reflected to the wire (:attr:`RobotParams.spool_armature_kg`), ẇ, ẅ the
winding speed and acceleration (+ = winding in; ẅ from successive encoder speeds) and
F_c, b the nominal spool friction of ``robot.motor`` (``spool_friction_n``,
``spool_damping_ns_per_m``). What it does not know (transit-point friction, a different
rotor inertia of the plant) is its error; tests/test_sensing.py states the bound.

Every backend fills :attr:`ramiel_lab.backend.SensorReading.tension_est_n` with
:class:`RopeForceEstimator`; the slack flags of the estimator and the ``tension_meas_*``
columns read that, never the simulator's rope force (``tension_true_*``).

:class:`SnapDetector` finds a snapped wire from the encoders alone: an intact wire can be
longer than its path at the pose (slack) but never much shorter; a snapped one is wound in
by its motor without load and soon is.
"""

from __future__ import annotations

import math

import numpy as np

from .robot import N_WIRES, RobotParams

#: speed scale of the smoothed Coulomb sign (tanh(v / this)): as the MuJoCo spool's
#: ``frictionloss`` behaves (a soft constraint), no chatter at rest
FRICTION_SMOOTH_SPEED_MPS = 0.01


def rope_force_estimate_n(current_a: np.ndarray, winding_speed_mps: np.ndarray,
                          winding_acc_mps2: np.ndarray, robot: RobotParams) -> np.ndarray:
    """The rope force (6,) [N] a wire module can estimate: motor force minus the spool's
    inertial force and its modelled friction (module docstring)."""
    m = robot.cfg.motor
    return _estimate(np.asarray(current_a, float), np.asarray(winding_speed_mps, float),
                     np.asarray(winding_acc_mps2, float), robot.wire_force_per_amp_n,
                     robot.spool_armature_kg, float(m.spool_friction_n),
                     float(m.spool_damping_ns_per_m))


def _estimate(current_a: np.ndarray, v: np.ndarray, acc: np.ndarray, k_f: float,
              armature_kg: float, coulomb_n: float, damping_ns_per_m: float) -> np.ndarray:
    friction = coulomb_n * np.tanh(v / FRICTION_SMOOTH_SPEED_MPS) + damping_ns_per_m * v
    return k_f * current_a - armature_kg * acc - friction


class RopeForceEstimator:
    """:func:`rope_force_estimate_n` with the winding acceleration from successive encoder
    speeds: a backward difference over ``n_avg`` ticks of ``dt_s``. One tick (default)
    gives the mean rope force of the last tick, as the current held over it (~0.35 N of
    noise from 0.5 mm/s speed noise on a 0.5 kg spool); it cannot follow a rope that
    snaps taut within a tick (the error is then one tick late: up to a few hundred N for
    a tick at a hard landing)."""

    def __init__(self, robot: RobotParams, dt_s: float, n_avg: int = 1) -> None:
        self.dt_s = float(dt_s)
        self.n_avg = max(1, int(n_avg))
        self._speeds: list[np.ndarray] = []
        m = robot.cfg.motor  # read once: a config node costs microseconds per access
        self._consts = (robot.wire_force_per_amp_n, robot.spool_armature_kg,
                        float(m.spool_friction_n), float(m.spool_damping_ns_per_m))

    def reset(self) -> None:
        self._speeds = []

    def __call__(self, current_a: np.ndarray, winding_speed_mps: np.ndarray) -> np.ndarray:
        """:func:`_estimate` on Python floats (it runs every tick on six values: numpy's
        per-call overhead is most of the cost there); the same formula and order of
        operations (``math.tanh`` may differ from ``np.tanh`` in the last bit)."""
        v = np.asarray(winding_speed_mps, float).tolist()
        self._speeds.append(v)
        if len(self._speeds) > self.n_avg + 1:
            del self._speeds[0]
        k = len(self._speeds) - 1
        k_f, arm, coulomb, damping = self._consts
        cur = np.asarray(current_a, float).tolist()
        if k:
            kdt = k * self.dt_s
            acc = [(a - b) / kdt for a, b in zip(v, self._speeds[0], strict=True)]
        else:
            acc = [0.0] * N_WIRES
        vs = FRICTION_SMOOTH_SPEED_MPS
        tanh = math.tanh
        return np.array([k_f * i - arm * a - (coulomb * tanh(w / vs) + damping * w)
                         for i, w, a in zip(cur, v, acc, strict=True)])


class SnapDetector:
    """A wire is snapped when its calibrated length stays ``shortfall_m`` shorter than its
    path at the estimated pose for ``hold_s`` (an intact rope stretches ≲ 1 %, ~6 mm at
    230 N; the estimate's path error stays a few mm). Returns the fault messages."""

    def __init__(self, dt_s: float, shortfall_m: float = 0.05, hold_s: float = 0.01) -> None:
        self.shortfall_m = float(shortfall_m)
        self.n_hold = max(1, round(float(hold_s) / float(dt_s)))
        self._count = np.zeros(N_WIRES, int)
        self._counting = False  # some wire's count is above zero

    def check(self, wire_len_m: np.ndarray, path_est_m: np.ndarray) -> tuple[str, ...]:
        short = np.asarray(path_est_m, float) - np.asarray(wire_len_m, float)
        sf = self.shortfall_m
        # every tick but a snap's: one pass over six floats (NaN compares False, as in
        # numpy), no per-wire numpy work
        if not any(v > sf for v in short.tolist()):
            if self._counting:
                self._count = np.zeros(N_WIRES, int)
                self._counting = False
            return ()
        over = short > sf
        self._count = np.where(over, self._count + 1, 0)
        self._counting = True
        return tuple(f"wire {i} snapped (length signature: {short[i] * 1e3:.0f} mm shorter "
                     f"than its path at the estimated pose)"
                     for i in np.flatnonzero(self._count >= self.n_hold))
