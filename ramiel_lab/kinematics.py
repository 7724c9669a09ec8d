"""Wire kinematics: path lengths g(q) and the muscle Jacobian J_m(q) = dg/dq.

q = (roll, pitch, slide). The gimbal rolls about body x, then pitches about the rolled y;
the slide moves the leg frame ``slide`` metres along -z of the gimbal. A wire's path is
the straight segment from its transit point on the body (``b``, body frame) to its
attachment on the leg (``a``, leg frame):

    p(q) = Rx(roll) Ry(pitch) (a - slide e_z),     g(q) = |b - p(q)|
    dg/dq_j = (p - b)/g . dp/dq_j

The same anchor arrays build the MuJoCo tendons, so the two agree by construction
(tests check it against ``ten_length`` and finite differences).
"""

from __future__ import annotations

import math

import numpy as np

from .robot import RobotParams


class WireKinematics:
    def __init__(self, robot: RobotParams) -> None:
        self.b = robot.body_anchors_m.copy()  # (6, 3)
        self.a = robot.leg_anchors_m.copy()  # (6, 3)
        self.q_min = robot.q_min
        self.q_max = robot.q_max

    def _leg_points(self, q: np.ndarray):
        r, p, s = float(q[0]), float(q[1]), float(q[2])
        cr, sr, cp, sp = np.cos(r), np.sin(r), np.cos(p), np.sin(p)
        rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
        drx = np.array([[0.0, 0.0, 0.0], [0.0, -sr, -cr], [0.0, cr, -sr]])
        dry = np.array([[-sp, 0.0, cp], [0.0, 0.0, 0.0], [-cp, 0.0, -sp]])
        v = self.a.copy()
        v[:, 2] -= s
        rot = rx @ ry
        pts = v @ rot.T
        return pts, v, rx, ry, drx, dry, rot

    def lengths(self, q: np.ndarray) -> np.ndarray:
        """g(q): the six wire path lengths [m]. (Runs every control tick, for the snap
        detector: Rx(roll) Ry(pitch) written out, the derivative matrices skipped.)"""
        r, p, s = float(q[0]), float(q[1]), float(q[2])
        cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
        # from a flat tuple: the same values, converted faster than nested lists
        rot_t = np.array((cp, sr * sp, -cr * sp, 0.0, cr, sr, sp, -sr * cp, cr * cp)).reshape(3, 3)
        v = self.a.copy()
        v[:, 2] -= s
        d = v @ rot_t - self.b
        return np.sqrt(np.add.reduce(d * d, axis=1))

    def lengths_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """g(q) (6,) and J_m(q) = dg/dq (6, 3), analytic."""
        pts, v, rx, ry, drx, dry, rot = self._leg_points(q)
        d = pts - self.b
        g = np.linalg.norm(d, axis=1)
        u = d / g[:, None]
        dp_dr = v @ (drx @ ry).T
        dp_dp = v @ (rx @ dry).T
        dp_ds = -rot[:, 2]
        jac = np.empty((len(g), 3))
        jac[:, 0] = np.einsum("ij,ij->i", u, dp_dr)
        jac[:, 1] = np.einsum("ij,ij->i", u, dp_dp)
        jac[:, 2] = u @ dp_ds
        return g, jac

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        return self.lengths_and_jacobian(q)[1]

    def solve_pose(self, lengths_m: np.ndarray, q0: np.ndarray | None = None,
                   iters: int = 30, tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
        """Least-squares q with g(q) ≈ lengths (Gauss-Newton). Returns (q, residual_m)."""
        q = np.array(q0 if q0 is not None else 0.5 * (self.q_min + self.q_max), float)
        for _ in range(iters):
            g, jac = self.lengths_and_jacobian(q)
            r = g - lengths_m
            dq, *_ = np.linalg.lstsq(jac, -r, rcond=None)
            q = q + dq
            if float(dq @ dq) < tol:
                break
        return q, self.lengths(q) - lengths_m


def reflected_spool_inertia(robot: RobotParams, kin: WireKinematics,
                            q: np.ndarray) -> np.ndarray:
    """The spool rotors' inertia as the joints feel it at pose ``q``: the diagonal of
    a·J_mᵀJ_m (3,) — roll, pitch [kg m²], slide [kg] — with a the rotor inertia reflected
    to the wire (:attr:`RobotParams.spool_armature_kg`). A wire's tension is the motor's
    force minus a·(spool acceleration), and each spool turns at J_m q̇, so moving a joint
    drags every spool along (the hop's effective mass, the stand's pendulum model)."""
    jac = kin.jacobian(np.asarray(q, float))
    return robot.spool_armature_kg * np.sum(jac**2, axis=0)


def cog_body_frame_m(robot: RobotParams, q: np.ndarray) -> np.ndarray:
    """The whole robot's centre of gravity (3,) in the body frame (origin = gimbal centre)
    at joint pose ``q``, from the nominal masses: the body's CoM and the leg's, moved by
    the gimbal and the slide as :class:`WireKinematics` moves the leg anchors. With the
    body's pose (the T265) it is the CoG the robot measures of itself."""
    return CogModel(robot).body_frame_m(q)


class CogModel:
    """:func:`cog_body_frame_m` with the masses read once (it runs every control tick;
    reading them from the config node each time cost ~0.5 ms)."""

    def __init__(self, robot: RobotParams) -> None:
        c = robot.cfg
        m_b, m_l = float(c.body.mass_kg), float(c.leg.mass_kg)
        self._body = m_b * np.array([float(x) for x in c.body.com_m]) / (m_b + m_l)
        self._body_l = tuple(self._body.tolist())
        self._leg = m_l / (m_b + m_l)
        self._com_z = float(c.leg.com_z_m)

    @property
    def terms(self) -> tuple[tuple[float, float, float], float, float]:
        """(the body's CoM share (3,), the leg's mass share, the leg CoM's z in the leg
        frame): c(q) = body + leg·Rx(r)Ry(p)(0, 0, com_z − s), for callers that inline it."""
        return self._body_l, self._leg, self._com_z

    def body_frame_m(self, q: np.ndarray) -> np.ndarray:
        return np.array(self.body_frame_xyz(q))

    def body_frame_xyz(self, q: np.ndarray) -> tuple[float, float, float]:
        """:meth:`body_frame_m` as three floats (for callers that go on in floats)."""
        r, p, s = np.asarray(q, float).tolist()[:3]
        cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
        # Rx(r) Ry(p) (0, 0, z): the leg CoM sits on the leg axis
        z = (self._com_z - s) * self._leg
        bx, by, bz = self._body_l
        return bx + sp * z, by + -sr * cp * z, bz + cr * cp * z
