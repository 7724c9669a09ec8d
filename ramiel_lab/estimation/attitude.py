"""Body attitude from the IMU: Madgwick's gradient-descent IMU filter (DESIGN.md §2).

Conventions (the same as ``ahrs``): quaternion (w, x, y, z), Hamilton product, rotating
body-frame vectors into the world frame (R(q) v_body = v_world), world +z up. Gyro in
rad/s (body frame), accelerometer = specific force in m/s² (body frame; at rest it reads
R(q)ᵀ (0, 0, +g)). One update:

    q̇ = ½ q ⊗ (0, ω) − β ∇f / |∇f|,   f(q) = R(q)ᵀ e_z − a/|a|,   q ← normalise(q + q̇ dt)

Two implementations of that update:

* ``"ahrs"``: :meth:`ahrs.filters.Madgwick.updateIMU`, the reference. Its generic code
  (a :class:`Quaternion` ndarray subclass, input validation, a dozen small numpy calls)
  costs ≈ 35 µs median (p99 ≈ 65 µs) per step on the dev machine
  (see ``benchmarks/bench_estimation.py``),
  far over the ~20 µs this may take of a 1 kHz tick.
* ``"lean"`` (the default): the same arithmetic on Python floats (≈ 2 µs).
  ``tests/test_estimation.py`` checks it equal to ahrs (to ~1e-15) step for step.
  One deliberate difference: ahrs returns q unchanged (skipping the accelerometer
  correction) when the gyro reads exactly (0, 0, 0); the lean update still applies the
  correction (a quantised gyro at rest can read exact zeros for many ticks).

Angles: :func:`tilt_rad` is the angle between body z and world z; :func:`roll_pitch_rad`
gives roll and pitch of the Z-Y-X (yaw-pitch-roll) Euler decomposition R = Rz Ry Rx.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..schemas import as_dataclass
from .schemas import EstimatorConfig

__all__ = [
    "AttitudeEstimator",
    "madgwick_imu_update",
    "quat_from_accel",
    "quat_from_roll_pitch",
    "roll_pitch_rad",
    "tilt_rad",
]


def madgwick_imu_update(
    q: tuple[float, float, float, float],
    gyr: tuple[float, float, float],
    acc: tuple[float, float, float],
    beta: float,
    dt: float,
) -> tuple[float, float, float, float]:
    """One Madgwick IMU step on floats; q (w, x, y, z) unit, returns the new unit q."""
    qw, qx, qy, qz = q
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
    gx, gy, gz = gyr
    # q̇ = ½ q ⊗ (0, ω)
    dw = 0.5 * (-qx * gx - qy * gy - qz * gz)
    dx = 0.5 * (qw * gx + qy * gz - qz * gy)
    dy = 0.5 * (qw * gy - qx * gz + qz * gx)
    dz = 0.5 * (qw * gz + qx * gy - qy * gx)
    ax, ay, az = acc
    an = math.sqrt(ax * ax + ay * ay + az * az)
    if an > 0.0:
        ax, ay, az = ax / an, ay / an, az / an
        f0 = 2.0 * (qx * qz - qw * qy) - ax
        f1 = 2.0 * (qw * qx + qy * qz) - ay
        f2 = 2.0 * (0.5 - qx * qx - qy * qy) - az
        # ∇f = Jᵀ f
        sw = -2.0 * qy * f0 + 2.0 * qx * f1
        sx = 2.0 * qz * f0 + 2.0 * qw * f1 - 4.0 * qx * f2
        sy = -2.0 * qw * f0 + 2.0 * qz * f1 - 4.0 * qy * f2
        sz = 2.0 * qx * f0 + 2.0 * qy * f1
        sn = math.sqrt(sw * sw + sx * sx + sy * sy + sz * sz)
        if sn > 0.0:
            k = beta / sn
            dw -= k * sw
            dx -= k * sx
            dy -= k * sy
            dz -= k * sz
    qw, qx, qy, qz = qw + dw * dt, qx + dx * dt, qy + dy * dt, qz + dz * dt
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return qw / n, qx / n, qy / n, qz / n


# --------------------------------------------------------------------------- angles


def _floats4(quat: Any) -> list[float]:
    """(w, x, y, z) as Python floats (``tolist`` for an array: a generator of float()
    calls costs more, and these run every tick)."""
    if isinstance(quat, np.ndarray):
        return quat.astype(float, copy=False).reshape(4).tolist()
    return [float(c) for c in quat]


def tilt_rad(quat: Any) -> float:
    """Angle between body z and world z [rad], in [0, π]."""
    w, x, y, z = _floats4(quat)
    n2 = w * w + x * x + y * y + z * z
    r13 = 2.0 * (x * z + w * y) / n2  # body z in world: third column of R
    r23 = 2.0 * (y * z - w * x) / n2
    r33 = 1.0 - 2.0 * (x * x + y * y) / n2
    return math.atan2(math.hypot(r13, r23), r33)


def roll_pitch_rad(quat: Any) -> tuple[float, float]:
    """(roll, pitch) [rad] of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    w, x, y, z = _floats4(quat)
    n2 = w * w + x * x + y * y + z * z
    r31 = 2.0 * (x * z - w * y) / n2
    r32 = 2.0 * (y * z + w * x) / n2
    r33 = 1.0 - 2.0 * (x * x + y * y) / n2
    return math.atan2(r32, r33), math.asin(max(-1.0, min(1.0, -r31)))


def quat_from_roll_pitch(roll_rad: float, pitch_rad: float, yaw_rad: float = 0.0) -> np.ndarray:
    """(w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_from_accel(acc: Any) -> np.ndarray:
    """Zero-yaw attitude whose gravity direction matches a (static) accelerometer reading."""
    ax, ay, az = (float(c) for c in acc)
    if ax == 0.0 and ay == 0.0 and az == 0.0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return quat_from_roll_pitch(math.atan2(ay, az), math.atan2(-ax, math.hypot(ay, az)))


# --------------------------------------------------------------------------- estimator


class AttitudeEstimator:
    """Madgwick IMU filter at a fixed rate.

    Args:
        cfg: :class:`ramiel_lab.estimation.EstimatorConfig` (``madgwick_beta``,
            ``attitude_implementation``) or a DictConfig / dict with those fields
            (read through :func:`ramiel_lab.schemas.as_dataclass`).
        dt_s: the IMU/control period.
        quat0: initial attitude (w, x, y, z); None → taken from the first accelerometer
            reading passed to :meth:`step`.
    """

    def __init__(self, cfg: Any, dt_s: float, quat0: Any = None) -> None:
        cfg = as_dataclass(cfg, EstimatorConfig)
        self.dt_s = float(dt_s)
        self._beta = float(cfg.madgwick_beta)
        impl = str(cfg.attitude_implementation)
        if impl not in ("lean", "ahrs"):
            raise ValueError(f"estimator.attitude_implementation: 'lean' or 'ahrs', got {impl!r}")
        self.implementation = impl
        if impl == "ahrs":
            from ahrs.filters import Madgwick

            self._ahrs = Madgwick(gain=self._beta, Dt=self.dt_s)
        self.reset(quat0)

    @property
    def beta(self) -> float:
        """Madgwick gain β; settable at any time (also updates the ``ahrs`` filter's gain)."""
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        self._beta = float(value)
        if self.implementation == "ahrs":
            self._ahrs.gain = self._beta  # ahrs.filters.Madgwick reads .gain in every update

    def reset(self, quat0: Any = None) -> None:
        """Restart at ``quat0`` (w, x, y, z), or (None) from the next accelerometer reading."""
        if quat0 is None:
            self._q = None
        else:
            q = np.asarray(quat0, float).reshape(4)
            self._q = tuple((q / np.linalg.norm(q)).tolist())

    @property
    def quat(self) -> np.ndarray | None:
        """Current estimate (w, x, y, z), None before the first step after reset(None)."""
        return None if self._q is None else np.array(self._q)

    def step(self, acc: Any, gyro: Any) -> np.ndarray:
        """One update with accelerometer [m/s²] and gyro [rad/s] (body frame) → (w,x,y,z)."""
        if self._q is None:
            self._q = tuple(quat_from_accel(acc).tolist())
        if self.implementation == "ahrs":
            q = self._ahrs.updateIMU(
                np.array(self._q), gyr=np.asarray(gyro, float), acc=np.asarray(acc, float)
            )
            self._q = tuple(np.asarray(q, float).tolist())
        else:
            a = acc.tolist() if isinstance(acc, np.ndarray) else acc
            g = gyro.tolist() if isinstance(gyro, np.ndarray) else gyro
            self._q = madgwick_imu_update(self._q, g, a, self.beta, self.dt_s)
        return np.array(self._q)

    def tilt_rad(self, quat: Any = None) -> float:
        return tilt_rad(self._q if quat is None else quat)

    def roll_pitch_rad(self, quat: Any = None) -> tuple[float, float]:
        return roll_pitch_rad(self._q if quat is None else quat)
