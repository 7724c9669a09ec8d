"""The per-tick pipeline every closed-loop trial shares, on every backend:

    SensorReading ─ calibration ─▶ wire lengths l, l̇ ─ EKF ─▶ q, q̇
                  └ IMU ─ Madgwick ─▶ body attitude          ┐
                  └ T265-like body velocity ─────────────────┴▶ RobotState
    controller(RobotState) ─▶ τ (roll, pitch torque, slide force)
    τ ─ J_m(q̂) ─ tension QP ─▶ wire tensions f ─▶ Command.tensions(f)

Nothing here reads :attr:`SensorReading.truth`: the pipeline runs the same with it removed
(tests/test_sensing.py, tests/test_truth_free.py). Slack wires are flagged from the wire
modules' rope-force estimate (:attr:`SensorReading.tension_est_n`: motor current less the
spool's inertial and friction force, :mod:`ramiel_lab.sensing`), never from the simulator's
rope force. An
encoder-only slack detector (length beyond g(q̂) by a deadband) was tried and made the
estimate run away (it down-weights the wires that disagree with a wrong estimate); not used.

The CoG the robot measures of itself: the T265's body pose — in its odometry frame, whose
origin is the seated start pose, so the seated gimbal height
(``estimator.t265_origin_height_m``) is added; brought forward to the tick over the
sample's age (``t_s − t265_t_s``) by v·age + ½·a·age², unless older than
MAX_POSE_EXTRAPOLATION_S — and the body-frame CoG at the estimated joints
(:class:`ramiel_lab.kinematics.CogModel`). The gyro bias is estimated while the robot
sits still (:meth:`StateEstimator.set_gyro_bias`) and removed before the attitude filter.
A wire that is wound far shorter than its path at q̂ is snapped (:class:`SnapDetector`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..calibration import Calibration
from ..estimation import AttitudeEstimator, JointEKF
from ..kinematics import CogModel, WireKinematics
from ..robot import RobotParams
from ..sensing import SnapDetector
from .tension import TensionSolution, make_tension_solver

GRAVITY_MPS2 = 9.81
#: the oldest T265 pose that is brought forward to the tick (10 samples at 200 Hz): an
#: older one is stale (a pose source that stopped, or none: ``pose_source=none`` stamps 0)
#: and is used as it is, since v·age + ½·a·age² over seconds is not a pose but a drift
MAX_POSE_EXTRAPOLATION_S = 0.05


@dataclass
class RobotState:
    """What the controller knows at one tick (estimates only)."""

    t_s: float
    q: np.ndarray  # (3,) roll [rad], pitch [rad], slide [m] — EKF
    qd: np.ndarray  # (3,)
    quat: np.ndarray  # (4,) body attitude w, x, y, z (body → world) — Madgwick
    body_roll_rad: float
    body_pitch_rad: float
    body_rate_radps: np.ndarray  # (3,) gyro, body frame
    body_vel_mps: np.ndarray  # (3,) world frame (T265)
    wire_len_m: np.ndarray  # (6,) calibrated path lengths
    wire_speed_mps: np.ndarray  # (6,)
    slack: np.ndarray  # (6,) bool
    cog_m: np.ndarray  # (3,) world CoG from the T265 pose and the joint estimate
    snapped: tuple[str, ...] = ()  # wires the snap detector found, as fault messages
    # J_m = ∂g/∂q (6, 3) the EKF evaluated this tick (at its predicted state, one tick
    # before the update: differs from J_m(q̂) by ∂J_m/∂q·Δq, Δq ≈ the update ≲ 1e-4), so
    # the tension QP need not recompute it; None → the allocator computes J_m(q̂)
    jac_m: np.ndarray | None = None


class StateEstimator:
    """Calibration + EKF + Madgwick: SensorReading → RobotState."""

    def __init__(self, kin: WireKinematics, calibration: Calibration, est_cfg: Any,
                 dt_s: float, q0: np.ndarray, robot: RobotParams) -> None:
        self.kin = kin
        self.robot = robot
        self.cal = calibration
        self.ekf = JointEKF(kin, est_cfg, dt_s, q0)
        self.att = AttitudeEstimator(est_cfg, dt_s)
        # l = g(q_jig) − (w − w_jig) = (g(q_jig) + w_jig) − w: Calibration.wire_lengths with
        # the constant part precomputed once (it converts two lists every call)
        self._len0 = (np.asarray(calibration.wire_path_at_jig_m, float)
                      + np.asarray(calibration.winding_at_jig_m, float))
        self._slack_n = self.ekf.slack_tension_threshold_n
        self.gyro_bias_radps = np.zeros(3)
        self.snap = SnapDetector(dt_s)
        self.t265_latency_s = float(getattr(est_cfg, "t265_latency_s", 0.0))
        self.t265_origin_m = (0.0, 0.0, float(getattr(est_cfg, "t265_origin_height_m", 0.0)))
        self.cog_model = CogModel(robot)

    def set_gyro_bias(self, bias_radps: np.ndarray) -> None:
        """The gyro's offset, measured while the robot sits still (subtracted from now on)."""
        self.gyro_bias_radps = np.asarray(bias_radps, float).reshape(3).copy()

    def step(self, reading: Any, *, touchdown: bool = False) -> RobotState:
        lengths = self._len0 - reading.winding_m
        speeds = -reading.winding_speed_mps
        slack = reading.tension_est_n < self._slack_n  # = ekf.slack_from_tension
        # no slack wire → slack=None: the same R, without the per-tick mask work
        q, qd = self.ekf.step(lengths, speeds, touchdown=touchdown,
                              slack=slack if any(slack.tolist()) else None)
        jac = self.ekf.wire_jacobian()  # J_m of this tick, reused by the tension QP
        gyro = reading.imu_gyro_radps - self.gyro_bias_radps
        quat = self.att.step(reading.imu_acc_mps2, gyro)
        roll, pitch = self.att.roll_pitch_rad()  # of the filter's own floats (= quat)
        snapped = self.snap.check(lengths, self.kin.lengths(q))
        return RobotState(reading.t_s, q, qd, quat, roll, pitch, gyro,
                          reading.body_vel_mps, lengths, speeds, slack,
                          measured_cog_m(self.cog_model, reading, q, self.t265_latency_s,
                                         self.t265_origin_m),
                          snapped, jac)


def measured_cog_m(cog: CogModel, reading: Any, q: np.ndarray,
                   t265_latency_s: float = 0.0,
                   origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """The world CoG from the robot's own sensors: the T265 pose (odometry frame, plus its
    start-up position ``origin_m`` in the world; brought forward to ``reading.t_s`` by its
    velocity and the IMU's acceleration over its age ``t_s − t265_t_s`` +
    ``t265_latency_s``, the pose's age the stamp does not hold; an unstamped pose:
    ``t265_latency_s`` alone; a pose older than MAX_POSE_EXTRAPOLATION_S as it is) and the
    body-frame CoG at the joint estimate ``q``."""
    px, py, pz = np.asarray(reading.body_pos_m, float).tolist()
    w, x, y, z = np.asarray(reading.body_quat, float).tolist()
    age = float(reading.t_s) - float(reading.t265_t_s)
    age = (age if math.isfinite(age) and age > 0 else 0.0) + t265_latency_s
    if 0 < age <= MAX_POSE_EXTRAPOLATION_S:
        # p(t) = p + v·age + ½·a·age², a the body's acceleration now: the IMU's specific
        # force turned to the world, less gravity (at a 6 g push-off the velocity term
        # alone leaves ½·a·age² ≈ 4 mm at 11 ms, and the foot height then jumps at lift-off)
        vx, vy, vz = np.asarray(reading.body_vel_mps, float).tolist()
        fx, fy, fz = np.asarray(reading.imu_acc_mps2, float).tolist()
        ax = (1 - 2 * (y * y + z * z)) * fx + 2 * (x * y - w * z) * fy + 2 * (x * z + w * y) * fz
        ay = 2 * (x * y + w * z) * fx + (1 - 2 * (x * x + z * z)) * fy + 2 * (y * z - w * x) * fz
        az = (2 * (x * z - w * y) * fx + 2 * (y * z + w * x) * fy
              + (1 - 2 * (x * x + y * y)) * fz - GRAVITY_MPS2)
        h = 0.5 * age * age
        px, py, pz = (px + vx * age + ax * h, py + vy * age + ay * h,
                      pz + vz * age + az * h)
    px, py, pz = px + origin_m[0], py + origin_m[1], pz + origin_m[2]
    cx, cy, cz = cog.body_frame_xyz(q)
    # pos + R(quat) · c, written out (it runs every tick; 3-vector numpy costs more)
    return np.array([
        px + ((1 - 2 * (y * y + z * z)) * cx + 2 * (x * y - w * z) * cy
              + 2 * (x * z + w * y) * cz),
        py + (2 * (x * y + w * z) * cx + (1 - 2 * (x * x + z * z)) * cy
              + 2 * (y * z - w * x) * cz),
        pz + (2 * (x * z - w * y) * cx + 2 * (y * z + w * x) * cy
              + (1 - 2 * (x * x + y * y)) * cz)])


class TensionAllocator:
    """τ at the estimated pose → wire tensions, counting the ticks where τ was infeasible."""

    def __init__(self, kin: WireKinematics, qp_cfg: Any) -> None:
        self.kin = kin
        self.solver = make_tension_solver(qp_cfg)
        self.infeasible_ticks = 0

    def __call__(self, q: np.ndarray, tau: np.ndarray,
                 jac_m: np.ndarray | None = None) -> TensionSolution:
        """``jac_m``: J_m already evaluated near q (e.g. :attr:`RobotState.jac_m`);
        None → computed here at q."""
        jac = self.kin.jacobian(q) if jac_m is None else jac_m
        sol = self.solver.solve(jac, tau)
        if not sol.feasible:
            self.infeasible_ticks += 1
        return sol


def initial_pose(kin: WireKinematics, calibration: Calibration, winding_m: np.ndarray,
                 q_guess: np.ndarray) -> tuple[np.ndarray, float]:
    """Pose from six taut wire lengths (least squares) and the RMS misfit [m]. A large
    misfit means the calibration does not fit this power-up of the robot (stale)."""
    q, res = kin.solve_pose(calibration.wire_lengths(winding_m), q0=q_guess)
    return q, float(np.sqrt(np.mean(res**2)))
