"""The robot's own sensors, as the simulation reports them (``plant.sensors``).

Only what RAMIEL measures (DESIGN.md §1, §4): the six motor encoders (wound length,
quantised to the counts at the motor shaft, and speed), the six motor currents, the body
IMU (specific force and rate in the body frame) and the RealSense T265 (body pose and
velocity). Each has the imperfections :class:`ramiel_lab.schemas.PlantSensorsConfig`
sets, drawn from the trial rng:

- IMU: sampled at ``imu_rate_hz`` and held between samples; white noise; a constant bias
  per trial (drawn at connect).
- T265: a sample every 1/``t265_rate_hz`` (200 Hz), delivered ``t265_latency_s`` later
  and stamped with the time it was taken (``T265Sample.t_s``, as the device stamps its
  pose frames); position with white noise, a per-trial velocity bias and a random-walk
  drift (the odometry's scale/drift error; the drift's velocity is the velocity bias),
  attitude with white noise. Pose and velocity are in the T265's own **odometry frame**:
  origin where the camera was when tracking started (:meth:`SensorModel.restart`: the
  seated start pose of a trial), heading the start-up heading, z up (gravity). A seated
  start therefore reads ~0 m height: the seated gimbal height (0.336 m in this model) is
  the offset between the T265's heights and the world's, which the estimator adds back
  from what the robot knows of itself (``estimator.t265_origin_height_m``).

  Published figures (librealsense, the T265's SDK): the pose stream runs at a fixed
  200 Hz (realsenseai/librealsense#4592, Intel: "the Pose output data rate is fixed");
  pose latency "generally stable, at around 6 ms" (#6840, measured by a user) and "not on
  the order of 100 ms" (#5439, Intel, who recommend extrapolating the pose with its
  velocity, as the estimator does with the sample's stamp). The odometry origin is the
  device's pose at the start of tracking (librealsense's pose frame: translation relative
  to the start-up pose, y up against gravity).
- currents: the drive's applied current plus white noise. Encoders: quantised plus noise.

The exact values stay in :class:`ramiel_lab.backend.SimTruth`.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import mujoco
import numpy as np

from ramiel_lab.robot import N_WIRES
from ramiel_lab.schemas import PlantSensorsConfig


@dataclass(frozen=True)
class T265Sample:
    t_s: float
    pos_m: np.ndarray
    quat: np.ndarray
    vel_mps: np.ndarray


def _small_rotation(quat: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """``quat`` turned by the small rotation vector ``rotvec`` (body frame)."""
    dq = np.empty(4)
    angle = float(np.linalg.norm(rotvec))
    if angle == 0.0:
        return quat.copy()
    mujoco.mju_axisAngle2Quat(dq, rotvec / angle, angle)
    out = np.empty(4)
    mujoco.mju_mulQuat(out, quat, dq)
    return out


class SensorModel:
    """IMU, T265, encoders and currents of one simulated robot, sampled once per tick."""

    def __init__(self, cfg: PlantSensorsConfig, *, control_dt_s: float,
                 encoder_resolution_m: float, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.dt_s = float(control_dt_s)
        self.encoder_resolution_m = float(encoder_resolution_m)
        self.rng = rng
        self.acc_bias = np.zeros(3)
        self.gyro_bias = np.zeros(3)
        self.vel_bias = np.zeros(3)
        self._imu_period_s = 1.0 / float(cfg.imu_rate_hz)
        self._t265_period_s = 1.0 / float(cfg.t265_rate_hz)
        self._imu: tuple[np.ndarray, np.ndarray] | None = None
        self._imu_next_t = 0.0
        self._t265_next_t = 0.0
        self._t265_queue: collections.deque[T265Sample] = collections.deque()
        self._t265: T265Sample | None = None
        self._drift_m = np.zeros(3)
        # the odometry frame (restart): world = origin + R_yaw0 · odometry
        self._origin_m = np.zeros(3)
        self._yaw0_rot = np.eye(3)  # R_yaw0ᵀ: world → odometry
        self._yaw0_conj = np.array([1.0, 0.0, 0.0, 0.0])  # q_yaw0⁻¹

    def draw_biases(self) -> None:
        """The per-trial constant biases (at connect)."""
        c, rng = self.cfg, self.rng
        self.acc_bias = rng.normal(0.0, c.imu_acc_bias_std_mps2, 3)
        self.gyro_bias = rng.normal(0.0, c.imu_gyro_bias_std_radps, 3)
        self.vel_bias = rng.normal(0.0, c.t265_vel_bias_std_mps, 3)
        self.vel_bias[2] = 0.0  # gravity makes the odometry's vertical axis observable

    def restart(self, t_s: float, pos_m: np.ndarray, quat: np.ndarray,
                vel_mps: np.ndarray) -> None:
        """The sensors (re)start at a still state (reset, jig, reseat): the T265 starts
        tracking here — its odometry origin is this pose (position, heading), its history
        this state, its drift zero; the IMU takes a fresh sample. (The simulation moves the
        robot by hand only at these points; a real T265 starts once, at power-up, with
        the robot seated.)"""
        self._imu = None
        self._imu_next_t = t_s
        self._drift_m = np.zeros(3)
        w, x, y, z = (float(v) for v in quat)
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        c, s = float(np.cos(yaw)), float(np.sin(yaw))
        self._origin_m = np.array(pos_m, float)
        self._yaw0_rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        self._yaw0_conj = np.array([np.cos(yaw / 2), 0.0, 0.0, -np.sin(yaw / 2)])
        s0 = T265Sample(t_s, np.zeros(3), self._to_odom_quat(np.asarray(quat, float)),
                        self._yaw0_rot @ np.asarray(vel_mps, float))
        self._t265_queue = collections.deque([s0])
        self._t265 = s0
        self._t265_next_t = t_s + self._t265_period_s

    def _to_odom_quat(self, quat: np.ndarray) -> np.ndarray:
        out = np.empty(4)
        mujoco.mju_mulQuat(out, self._yaw0_conj, quat)
        return out

    # ---- per tick -----------------------------------------------------------------
    def encoders(self, winding_m: np.ndarray, winding_speed_mps: np.ndarray,
                 offset_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c, rng = self.cfg, self.rng
        enc = np.asarray(winding_m, float) + offset_m
        if c.encoder_quantise:
            res = self.encoder_resolution_m
            enc = np.rint(enc / res) * res  # = np.round(., 0), without its wrapper
        if c.encoder_noise_m > 0:
            enc = enc + rng.normal(0.0, c.encoder_noise_m, N_WIRES)
        speed = np.asarray(winding_speed_mps, float).copy()
        if c.encoder_speed_noise_mps > 0:
            speed = speed + rng.normal(0.0, c.encoder_speed_noise_mps, N_WIRES)
        return enc, speed

    def currents(self, applied_a: np.ndarray) -> np.ndarray:
        if self.cfg.current_noise_a > 0:  # (a new array either way: no copy first)
            return np.asarray(applied_a, float) \
                + self.rng.normal(0.0, self.cfg.current_noise_a, N_WIRES)
        return np.array(applied_a, float)

    def imu(self, t_s: float, acc_true: np.ndarray,
            gyro_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The latest IMU sample at ``t_s`` (a new one when its period has passed)."""
        if self._imu is None or t_s >= self._imu_next_t - 1e-9:
            c, rng = self.cfg, self.rng
            acc = np.asarray(acc_true, float) + self.acc_bias \
                + rng.normal(0.0, c.imu_acc_noise_std_mps2, 3)
            gyro = np.asarray(gyro_true, float) + self.gyro_bias \
                + rng.normal(0.0, c.imu_gyro_noise_std_radps, 3)
            self._imu = (acc, gyro)
            self._imu_next_t = max(self._imu_next_t + self._imu_period_s, t_s + 1e-9)
        return self._imu

    def t265_due(self, t_s: float) -> bool:
        """Whether :meth:`t265` at ``t_s`` takes a new sample (needs the true state then)."""
        return t_s >= self._t265_next_t - 1e-9

    def t265(self, t_s: float, pos_m: np.ndarray | None, quat: np.ndarray | None,
             vel_mps: np.ndarray | None) -> T265Sample:
        """The T265 sample delivered by ``t_s``: one is taken every period (of the true
        world state ``pos_m``, ``quat``, ``vel_mps`` then, reported in the odometry frame)
        and arrives ``t265_latency_s`` later. The true state may be None when no sample
        is due (:meth:`t265_due`): the caller need not compute it."""
        c, rng = self.cfg, self.rng
        while t_s >= self._t265_next_t - 1e-9:
            # the drift walks between samples; its mean rate is the velocity bias
            step = self._t265_period_s
            self._drift_m = (self._drift_m + self.vel_bias * step
                             + rng.normal(0.0, c.t265_pos_drift_mps_per_sqrt_s * np.sqrt(step), 3))
            if pos_m is None or quat is None or vel_mps is None:
                raise ValueError("SensorModel.t265: a sample is due, the true state is needed")
            r0 = self._yaw0_rot
            self._t265_queue.append(T265Sample(
                t_s,
                r0 @ (np.asarray(pos_m, float) - self._origin_m) + self._drift_m
                + rng.normal(0.0, c.t265_pos_noise_std_m, 3),
                _small_rotation(self._to_odom_quat(np.asarray(quat, float)),
                                rng.normal(0.0, c.t265_att_noise_std_rad, 3)),
                r0 @ np.asarray(vel_mps, float) + self.vel_bias
                + rng.normal(0.0, c.t265_vel_noise_std_mps, 3)))
            self._t265_next_t += self._t265_period_s
        lat = float(c.t265_latency_s)
        q = self._t265_queue
        while q and q[0].t_s + lat <= t_s + 1e-9:
            self._t265 = q.popleft()
        assert self._t265 is not None
        return self._t265
