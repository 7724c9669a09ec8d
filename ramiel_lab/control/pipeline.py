"""The per-tick pipeline every closed-loop trial shares, on every backend:

    SensorReading ─ calibration ─▶ wire lengths l, l̇ ─ EKF ─▶ q, q̇
                  └ IMU ─ Madgwick ─▶ body attitude          ┐
                  └ T265-like body velocity ─────────────────┴▶ RobotState
    controller(RobotState) ─▶ τ (roll, pitch torque, slide force)
    τ ─ J_m(q̂) ─ tension QP ─▶ wire tensions f ─▶ Command.tensions(f)

Nothing here reads :attr:`SensorReading.truth`. Slack wires are flagged from
``SensorReading.tension_meas_n``: in simulation that is an ideal load cell (the rope force,
DESIGN.md §4) — simulator truth in disguise, a known deviation from the sensing rule that
issue 9 removes; a hardware backend must report a rope-force estimate there (motor current
minus the spool's inertial force), not the commanded current, or slack goes unseen. An
encoder-only detector (length beyond g(q̂) by a deadband) was tried and made the estimate
run away (it down-weights the wires that disagree with a wrong estimate); not used.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..calibration import Calibration
from ..estimation import AttitudeEstimator, JointEKF
from ..kinematics import WireKinematics
from .tension import TensionSolution, make_tension_solver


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
    # J_m = ∂g/∂q (6, 3) the EKF evaluated this tick (at its predicted state, one tick
    # before the update: differs from J_m(q̂) by ∂J_m/∂q·Δq, Δq ≈ the update ≲ 1e-4), so
    # the tension QP need not recompute it; None → the allocator computes J_m(q̂)
    jac_m: np.ndarray | None = None


class StateEstimator:
    """Calibration + EKF + Madgwick: SensorReading → RobotState."""

    def __init__(self, kin: WireKinematics, calibration: Calibration, est_cfg: Any,
                 dt_s: float, q0: np.ndarray) -> None:
        self.kin = kin
        self.cal = calibration
        self.ekf = JointEKF(kin, est_cfg, dt_s, q0)
        self.att = AttitudeEstimator(est_cfg, dt_s)
        # l = g(q_jig) − (w − w_jig) = (g(q_jig) + w_jig) − w: Calibration.wire_lengths with
        # the constant part precomputed once (it converts two lists every call)
        self._len0 = (np.asarray(calibration.wire_path_at_jig_m, float)
                      + np.asarray(calibration.winding_at_jig_m, float))
        self._slack_n = self.ekf.slack_tension_threshold_n

    def step(self, reading: Any, *, touchdown: bool = False) -> RobotState:
        lengths = self._len0 - reading.winding_m
        speeds = -reading.winding_speed_mps
        slack = reading.tension_meas_n < self._slack_n  # = ekf.slack_from_tension
        # no slack wire → slack=None: the same R, without the per-tick mask work
        q, qd = self.ekf.step(lengths, speeds, touchdown=touchdown,
                              slack=slack if slack.any() else None)
        jac = self.ekf.wire_jacobian()  # J_m of this tick, reused by the tension QP
        quat = self.att.step(reading.imu_acc_mps2, reading.imu_gyro_radps)
        roll, pitch = self.att.roll_pitch_rad(quat)
        return RobotState(reading.t_s, q, qd, quat, roll, pitch, reading.imu_gyro_radps,
                          reading.body_vel_mps, lengths, speeds, slack, jac)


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
