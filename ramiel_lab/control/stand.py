"""Standing on the one leg: rise from the landing legs, balance at x₀, sit back down.

Balance (the part the paper does not need, because it hops straight from seated): on a
small rubber foot the robot is an inverted pendulum whose only actuators are the two
gimbal torques between body and leg. Per plane (pitch: XZ, roll: YZ; decoupled as in the
paper's controller) it is a *reaction-wheel pendulum*: the leg pivots on its foot with the
body mass on top (the body's CoM is at the gimbal centre), and the gimbal torque τ turns
the body one way and the leg the other. Linearised about "leg vertical, body level":

    φ = leg world angle (body attitude ∘ joint angle),  θ = body world angle,  q = φ − θ
    [J_φ + m_s   −m_s ] [φ̈]   [G φ + τ]      J_φ = m_B L² + m_L c² + I_L  (about the foot)
    [ −m_s    I_B + m_s] [θ̈] = [  −τ   ]      G   = (m_B L + m_L c) g

with L the foot-to-gimbal distance at the stand slide, c the foot-to-leg-CoM distance,
and m_s = a Σ_i J_m,iq² the spool rotors' (armature a) inertia reflected to the joint
(rope tension = motor force − a·spool acceleration). An LQR on x = [φ, θ, φ̇, θ̇, ∫q]
gives τ = −K x. The integral of the *joint* angle matters: at rest the physics forces
φ = 0 (CoM over the foot) and τ = 0, so body level ⇔ q = 0, and integrating the EKF's q
makes the steady body tilt independent of any Madgwick tilt bias (which, without it,
would be amplified by K_φ/K_θ ≫ 1). Everything the controller reads is an estimate
(:class:`ramiel_lab.control.pipeline.RobotState`).

Attitude while balancing: the IMU sits at the top of the pendulum, and for a point mass on
a leg the specific force there points along the leg (f_x ≈ g·q + L τ/J): the
accelerometer cannot see the lean, only the joint angle. Madgwick's accelerometer step
then drags the attitude towards "leg vertical" and, through the LQR, makes the body sway
(measured: unstable at the estimator's β = 0.04, 0.07 rad at 0.01). So the stand trial
takes its level reference from the averaged accelerometer while seated and still, and
runs Madgwick at ``madgwick_beta_standing`` (mostly gyro) from the rise until seated again.
What is left is amplified by K_φ/K_θ (≈ 28) until ∫q removes it: gyro random walk and any
accelerometer bias (a 0.02 m/s² bias → 2 mrad level error → several 0.01 rad of body tilt),
which is why the sim's IMU biases default to 0. The level reference's error (accelerometer
noise averaged over the last half of the align phase) dominated: with 0.6 s of align,
β_standing = 0.002 and ∫q from the hold only, seeds 0-7 reached 0.012-0.024 rad. Now
(2.4 s align, β_standing = 0, ∫q from lift-off; 3 s hold, seeds 0-15): true body tilt
max 0.007-0.014 rad; slide error < 0.1 mm; with the truth in the loop instead of the
estimates the same controller holds 0.001 rad.

Honest sensing (issue 9): with β_standing = 0 the attitude is the integrated gyro, so a
gyro bias b tilts the body by ≈ 28·b·t. The loop measures the bias while the robot sits
limp (``controller.gyro_bias_s``, 1 s: the mean of 1000 samples of 0.003 rad/s noise is
off by ~1e-4 rad/s) and removes it; with a 0.2 s average (2e-4 rad/s) seed 0's hold tilt
was 0.043 rad, with 1 s 0.015-0.019 rad (seeds 0-3, plant=ideal), with no gyro noise at
all 0.009 rad.

Slide: PD on a minimum-jerk reference with the body weight and m_B ẍ_ref fed forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..kinematics import reflected_spool_inertia
from ..schemas import as_dataclass
from .schemas import StandGains

G = 9.81


# ----------------------------------------------------------------------------- model


@dataclass(frozen=True)
class PlanarPendulum:
    """The linearised reaction-wheel pendulum of one plane at one slide."""

    j_leg: float  # leg + body mass about the foot centre [kg m²]
    i_body: float  # body about its CoM [kg m²]
    m_spool: float  # reflected spool inertia on this gimbal joint [kg m²]
    gravity: float  # G [N m / rad]

    def state_space(self) -> tuple[np.ndarray, np.ndarray]:
        """A (5×5), B (5×1) for x = [φ, θ, φ̇, θ̇, ∫(φ − θ)], u = τ."""
        m = np.array([[self.j_leg + self.m_spool, -self.m_spool],
                      [-self.m_spool, self.i_body + self.m_spool]])
        mi = np.linalg.inv(m)
        a = np.zeros((5, 5))
        a[0, 2] = a[1, 3] = 1.0
        a[2:4, 0] = mi @ np.array([self.gravity, 0.0])
        a[4, 0], a[4, 1] = 1.0, -1.0
        b = np.zeros((5, 1))
        b[2:4, 0] = mi @ np.array([1.0, -1.0])
        return a, b


def planar_models(robot: Any, kin: Any, slide_m: float) -> tuple[PlanarPendulum, PlanarPendulum]:
    """(roll plane, pitch plane) models at slide ``slide_m``, from the robot parameters."""
    c = robot.cfg
    m_b, m_l = float(c.body.mass_kg), float(c.leg.mass_kg)
    foot_z = float(c.leg.foot_z_m)
    length = slide_m - foot_z  # foot centre → gimbal
    c_leg = float(c.leg.com_z_m) - foot_z  # foot centre → leg CoM
    i_leg = float(c.leg.inertia_kgm2[0])
    j_leg = m_b * length**2 + m_l * c_leg**2 + i_leg
    grav = (m_b * length + m_l * c_leg) * G
    m_sp = reflected_spool_inertia(robot, kin, np.array([0.0, 0.0, slide_m]))
    ib = [float(x) for x in c.body.inertia_kgm2]
    return (PlanarPendulum(j_leg, ib[0], float(m_sp[0]), grav),
            PlanarPendulum(j_leg, ib[1], float(m_sp[1]), grav))


def lqr_gain(model: PlanarPendulum, gains: Any) -> np.ndarray:
    """Continuous-time LQR gain K (5,) with τ = −K x."""
    from scipy.linalg import solve_continuous_are

    g = as_dataclass(gains, StandGains)
    a, b = model.state_space()
    q = np.diag([float(g.lqr_q_leg_per_rad2), float(g.lqr_q_body_per_rad2),
                 float(g.lqr_q_leg_rate), float(g.lqr_q_body_rate),
                 float(g.lqr_q_joint_integral)])
    r = np.array([[float(g.lqr_r_per_nm2)]])
    p = solve_continuous_are(a, b, q, r)
    return (np.linalg.solve(r, b.T @ p)).reshape(5)


# ----------------------------------------------------------------------------- angles


def leg_world_tilt(body_roll: float, body_pitch: float, q_roll: float,
                   q_pitch: float) -> tuple[float, float]:
    """(roll-like, pitch-like) tilt of the leg axis in the yaw-aligned world frame:
    leg axis = Ry(pitch_B) Rx(roll_B) · Rx(q_roll) Ry(q_pitch) · e_z (body attitude ∘ joint
    angle; body roll/pitch of the Z-Y-X decomposition)."""
    r = body_roll + q_roll  # the two roll rotations are about the same axis
    cr, sr = math.cos(r), math.sin(r)
    cq, sq = math.cos(q_pitch), math.sin(q_pitch)
    # Rx(r) Ry(qp) e_z = (sq, -sr cq, cr cq)
    vx, vy, vz = sq, -sr * cq, cr * cq
    cp, sp = math.cos(body_pitch), math.sin(body_pitch)
    wx, wz = cp * vx + sp * vz, -sp * vx + cp * vz  # Ry(pitch_B)
    return math.atan2(-vy, wz), math.atan2(wx, wz)


def landing_leg_points_body(robot: Any) -> np.ndarray:
    """Lowest points of the landing-leg feet (n, 3) in the body frame, at rest angle."""
    ll = robot.cfg.landing_legs
    pts = []
    for az_deg in list(ll.azimuth_deg)[: int(ll.count)]:
        az = math.radians(float(az_deg))
        th = float(ll.rest_angle_rad)
        radial = np.array([math.cos(az), math.sin(az), 0.0])
        hinge = float(ll.hinge_radius_m) * radial + np.array([0.0, 0.0, float(ll.hinge_z_m)])
        down = np.array([0, 0, 1.0])
        end = hinge + float(ll.length_m) * (math.sin(th) * radial - math.cos(th) * down)
        pts.append(end - np.array([0.0, 0.0, float(ll.foot_radius_m)]))
    return np.array(pts)


# ----------------------------------------------------------------------------- controller


def min_jerk(s: float) -> tuple[float, float, float]:
    """Position, d/ds, d²/ds² of the minimum-jerk blend on s ∈ [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return (
        s**3 * (10.0 - 15.0 * s + 6.0 * s * s),
        30.0 * s * s * (1.0 - s) ** 2,
        60.0 * s * (1.0 - s) * (1.0 - 2.0 * s),
    )


class StandController:
    """τ (roll torque, pitch torque, slide force) from the estimated :class:`RobotState`.

    ``balance=True``: the LQR (the robot stands on its foot); ``False``: joint PD that
    keeps the leg aligned with the body (seated: the landing legs carry it).
    ``integrate=True`` runs the ∫q (and slide) integrators; ``False`` freezes them.
    """

    def __init__(self, robot: Any, kin: Any, gains: Any, x0_m: float, dt_s: float) -> None:
        self.gains = gains = as_dataclass(gains, StandGains)
        self.robot, self.dt_s = robot, float(dt_s)
        self.m_body = float(robot.cfg.body.mass_kg)
        self.foot_z = float(robot.cfg.leg.foot_z_m)
        self.foot_r = float(robot.cfg.leg.foot_radius_m)
        self.kp_s, self.kd_s = float(gains.slide_kp_n_per_m), float(gains.slide_kd_ns_per_m)
        self.ki_s = float(gains.slide_ki_n_per_m_s)
        self.kp_j = float(gains.joint_kp_nm_per_rad)
        self.kd_j = float(gains.joint_kd_nms_per_rad)
        self.tau_max = float(gains.max_attitude_torque_nm)
        roll_m, pitch_m = planar_models(robot, kin, x0_m)
        self.models = (roll_m, pitch_m)
        self.k_roll, self.k_pitch = lqr_gain(roll_m, gains), lqr_gain(pitch_m, gains)
        self.reset_integrators()
        self.leg_roll = self.leg_pitch = 0.0
        tc = float(gains.rate_filter_tc_s)
        self._alpha = 1.0 if tc <= 0.0 else float(dt_s) / (tc + float(dt_s))
        self._rates: tuple[float, ...] | None = None  # filtered (gyro x, gyro y, q̇ roll, q̇ pitch)

    def reset_integrators(self) -> None:
        self.int_q = [0.0, 0.0]
        self.int_slide = 0.0

    def body_height_m(self, state: Any) -> float:
        """Gimbal height over the floor, assuming the foot is on it (estimate)."""
        c = math.cos(self.leg_roll) * math.cos(self.leg_pitch)
        return (float(state.q[2]) - self.foot_z) * c + self.foot_r

    def __call__(
        self,
        state: Any,
        x_ref: float,
        xd_ref: float,
        xdd_ref: float,
        *,
        ff_scale: float = 1.0,
        balance: bool = True,
        integrate: bool = False,
    ) -> np.ndarray:
        q, qd = state.q, state.qd
        br, bp = float(state.body_roll_rad), float(state.body_pitch_rad)
        w = state.body_rate_radps
        lr, lp = leg_world_tilt(br, bp, float(q[0]), float(q[1]))
        self.leg_roll, self.leg_pitch = lr, lp
        dt = self.dt_s
        raw = (float(w[0]), float(w[1]), float(qd[0]), float(qd[1]))
        if self._rates is None:
            self._rates = raw
        else:
            a = self._alpha
            self._rates = tuple(f + a * (r - f) for f, r in zip(self._rates, raw, strict=False))
        rates = self._rates
        tau = np.empty(3)
        if balance:
            for k, (phi, th, gain) in enumerate(((lr, br, self.k_roll), (lp, bp, self.k_pitch))):
                th_d = rates[k]
                phi_d = th_d + rates[2 + k]
                if integrate:
                    self.int_q[k] += float(q[k]) * dt
                tau[k] = -(
                    gain[0] * phi
                    + gain[1] * th
                    + gain[2] * phi_d
                    + gain[3] * th_d
                    + gain[4] * self.int_q[k]
                )
        else:
            for k in range(2):
                tau[k] = -self.kp_j * float(q[k]) - self.kd_j * float(qd[k])
        np.clip(tau[:2], -self.tau_max, self.tau_max, out=tau[:2])
        e, ed = x_ref - float(q[2]), xd_ref - float(qd[2])
        if integrate:
            self.int_slide += e * dt
        cos_leg = math.cos(lr) * math.cos(lp)
        tau[2] = (
            ff_scale * self.m_body * (G * cos_leg + xdd_ref)
            + self.kp_s * e
            + self.kd_s * ed
            + self.ki_s * self.int_slide
        )
        return tau
