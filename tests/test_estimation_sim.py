"""Issue 3 acceptance of the estimators in the simulator, truth logged beside the estimate.

1. Excitation: the body is held in the air on the jig's weld whose target pose is scripted
   (tilting ±0.3 rad and accelerating), the gimbal joints are free, and the leg is driven
   through roll and pitch sweeps to ±0.7 rad and slide sweeps above 2 m/s by wire tensions
   from a PD on the ESTIMATED joint state through the tension QP (the shared pipeline:
   calibration → EKF + Madgwick → τ → QP → tensions). EKF RMS ≤ 0.01 rad roll/pitch and
   ≤ 2 mm slide; Madgwick body-tilt error ≤ 1° RMS.
2. Hop-like landings: the robot is dropped onto its foot; the retracting wires go slack at
   the impact. With the EKF's touchdown down-weighting (0.1 s, DESIGN.md §2) the peak slide
   error is lower than with it switched off.

Sim sensors are ``plant=ideal``'s (conf/plant/ideal.yaml, PlantSensorsConfig): encoder
quantisation (1.53 µm), winding-speed noise 0.5 mm/s, current noise 0.05 A, IMU 0.05 m/s² /
0.003 rad/s at 1 kHz, T265 at 200 Hz (velocity 0.01 m/s, position 1 mm); the IMU and T265
biases are 0. Slack flags come from the wire modules' rope-force estimate; commands reach
the drives one tick late.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from omegaconf import OmegaConf

from ramiel_lab import calibration as calib
from ramiel_lab.backend import Command
from ramiel_lab.control.pipeline import StateEstimator, TensionAllocator, initial_pose
from ramiel_lab.estimation import quat_from_accel, quat_from_roll_pitch, roll_pitch_rad
from ramiel_lab.kinematics import WireKinematics
from ramiel_lab.robot import N_WIRES
from ramiel_lab.runner import compose_config, run_trial

DT = 1e-3
Q_JIG = np.array([0.0, 0.0, 0.4])
# PD on the estimated joint state: roll/pitch [N m/rad, N m s/rad], slide [N/m, N s/m];
# feed-forward inertias: leg about the gimbal + reflected spools ≈ 0.15 kg m², slide ≈ 3 kg
KP = np.array([1000.0, 1000.0, 8000.0])
KD = np.array([45.0, 45.0, 250.0])
INERTIA = np.array([0.15, 0.15, 3.0])


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("est_sim")
    cfg = compose_config(["trial=calibration", f"results_dir={root}"])
    res = run_trial(cfg, echo=lambda s: None)
    assert res.status == "completed", res.summary["status_reason"]
    cal = calib.Calibration.from_file(res.run_dir / "calibration.json")
    from ramiel_lab.robot import robot_params

    robot = robot_params(cfg.robot)
    return cfg, robot, WireKinematics(robot), cal


class Rig:
    """The shared estimate → QP → command chain on a MuJoCo backend, with a joint PD."""

    def __init__(self, cfg, robot, kin, cal, est_cfg=None, seed=0):
        from ramiel_lab_plugins.mujoco import MujocoBackend

        self.be = MujocoBackend(cfg.backend, robot, control_rate_hz=1.0 / DT,
                                rng=np.random.default_rng(seed), plant=cfg.plant)
        self.be.connect()
        self.cfg, self.robot, self.kin, self.cal = cfg, robot, kin, cal
        self.est_cfg = est_cfg if est_cfg is not None else cfg.estimator
        self.alloc = TensionAllocator(kin, cfg.controller.qp)
        self.m_leg = float(robot.cfg.leg.mass_kg)
        self.log: list[tuple] = []

    def tick(self, cmd: Command):
        self.be.command(cmd)
        self.be.step()
        return self.be.read()

    def start(self, body_pos, pretension_n: float = 5.0, pretension_s: float = 0.3):
        """Jig at Q_JIG, pretension (joints fixed), then hold the body with the joints free
        and start the estimators (pose from the six lengths, attitude from the mean acc)."""
        be = self.be
        be.attach_jig(Q_JIG)
        be.enable()
        acc = np.zeros(3)
        n = round(pretension_s / DT)
        for _ in range(n):
            r = self.tick(Command.tensions(np.full(N_WIRES, pretension_n)))
            acc += r.imu_acc_mps2
        be.hold_body(body_pos, place=True)
        q0, _ = initial_pose(self.kin, self.cal, r.winding_m, Q_JIG)
        self.est = StateEstimator(self.kin, self.cal, self.est_cfg, DT, q0, self.robot)
        self.est.att.reset(quat_from_accel(acc / n))
        self.state = self.est.step(r)

    def step(self, q_ref, qd_ref, qdd_ref, *, touchdown=False):
        st = self.state
        # leg weight along the slide (pulls the leg out) held by a feed-forward
        c = math.cos(st.body_roll_rad + st.q[0]) * math.cos(st.body_pitch_rad + st.q[1])
        tau = KP * (q_ref - st.q) + KD * (qd_ref - st.qd) + INERTIA * qdd_ref
        tau[2] -= self.m_leg * 9.81 * c
        sol = self.alloc(st.q, tau)
        r = self.tick(Command.tensions(sol.tension_n))
        self.state = self.est.step(r, touchdown=touchdown)
        tr = r.truth
        rp_t = roll_pitch_rad(tr.body_quat)
        self.log.append((r.t_s, *self.state.q, *tr.q, *tr.qd, self.state.body_roll_rad,
                         self.state.body_pitch_rad, *rp_t, bool(tr.foot_contact),
                         int((tr.wire_tension_n[3:] < 0.5).sum())))
        return r

    def array(self) -> np.ndarray:
        return np.array(self.log, float)

    def close(self):
        self.be.shutdown()


# ---- columns of Rig.log
T, QE, QT, QDT, BE, BT, FOOT, SLACK = 0, slice(1, 4), slice(4, 7), slice(7, 10), slice(10, 12), \
    slice(12, 14), 14, 15


def _smooth(t, t0, t1):
    """0 → 1 between t0 and t1 (smoothstep)."""
    s = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
    return s * s * (3 - 2 * s)


def _reference(t):
    """Roll sweep (0-2.4 s), pitch sweep (2.4-4.8 s), slide sweep (4.8-7.2 s)."""
    q = np.array(Q_JIG, float)
    qd = np.zeros(3)
    qdd = np.zeros(3)
    for k, (t0, amp, f) in enumerate(((0.0, 0.7, 0.8), (2.4, 0.7, 0.8), (4.8, 0.25, 1.35))):
        if t0 <= t < t0 + 2.4:
            w = 2 * math.pi * f
            # full amplitude, smooth ramps in the first and last 0.3 s (envelope rates of
            # change are left out of qd/qdd: the PD absorbs them)
            env = _smooth(t, t0, t0 + 0.3) * (1.0 - _smooth(t, t0 + 2.1, t0 + 2.4))
            q[k] += env * amp * math.sin(w * (t - t0))
            qd[k] = env * amp * w * math.cos(w * (t - t0))
            qdd[k] = -env * amp * w * w * math.sin(w * (t - t0))
    return q, qd, qdd


def _body_pose(t):
    """Tilting ±0.3 rad and accelerating (weld target pose): peak linear accelerations
    ≈ 1.6 / 1.0 / 2.0 m/s² (x / y / z), angular rates up to ≈ 0.9 rad/s."""
    ramp = _smooth(t, 0.0, 0.5)
    roll = ramp * 0.3 * math.sin(2 * math.pi * 0.45 * t)
    pitch = ramp * 0.3 * math.sin(2 * math.pi * 0.33 * t + 1.0)
    pos = (ramp * 0.05 * math.sin(2 * math.pi * 0.9 * t),
           ramp * 0.05 * math.sin(2 * math.pi * 0.7 * t + 0.5),
           1.5 + ramp * 0.03 * math.sin(2 * math.pi * 1.3 * t))
    return pos, quat_from_roll_pitch(roll, pitch)


def test_ekf_and_madgwick_during_excitation(setup):
    cfg, robot, kin, cal = setup
    rig = Rig(cfg, robot, kin, cal)
    try:
        rig.start((0.0, 0.0, 1.5))
        t0 = rig.state.t_s
        for _ in range(round(7.2 / DT)):
            t = rig.state.t_s - t0
            pos, quat = _body_pose(t)
            rig.be.hold_body(pos, quat)
            rig.step(*_reference(t))
        assert not rig.be.faults
    finally:
        rig.close()
    a = rig.array()
    a = a[a[:, T] - t0 > 0.3]
    qe, qt, qdt = a[:, QE], a[:, QT], a[:, QDT]
    # the excitation really happened (truth)
    assert np.abs(qt[:, 0]).max() > 0.68 and np.abs(qt[:, 1]).max() > 0.68
    assert np.abs(qdt[:, 2]).max() > 2.0
    assert np.abs(a[:, BT]).max() > 0.28
    rms = np.sqrt(np.mean((qe - qt) ** 2, axis=0))
    tilt_err = np.hypot(*(a[:, BE] - a[:, BT]).T)
    tilt_rms = float(np.sqrt(np.mean(tilt_err**2)))
    print(f"\nEKF RMS roll {rms[0]:.2e} rad, pitch {rms[1]:.2e} rad, slide {rms[2] * 1e3:.3f} mm;"
          f" Madgwick tilt RMS {math.degrees(tilt_rms):.3f} deg")
    assert rms[0] <= 0.01 and rms[1] <= 0.01, rms
    assert rms[2] <= 0.002, rms
    assert tilt_rms <= math.radians(1.0), math.degrees(tilt_rms)


def _drop(setup, downweight_s: float, slack_threshold_n: float, height_m: float = 0.12):
    """Drop from ``height_m`` (foot above the floor) with the leg held at Q_JIG by the PD;
    touchdown = the estimated slide leaves x₀ by more than 5 mm (DESIGN.md §2's stance rule).
    Returns (peak |slide error| [m], peak roll/pitch error [rad], max slack retract wires)."""
    cfg, robot, kin, cal = setup
    est_cfg = OmegaConf.to_container(cfg.estimator)
    est_cfg["touchdown_downweight_s"] = downweight_s
    est_cfg["slack_tension_threshold_n"] = slack_threshold_n
    rig = Rig(cfg, robot, kin, cal, est_cfg=est_cfg)
    foot = float(robot.cfg.leg.foot_z_m) - float(robot.cfg.leg.foot_radius_m)
    z = Q_JIG[2] - foot + height_m  # gimbal height: foot bottom height_m over the floor
    try:
        rig.start((0.0, 0.0, z))
        for _ in range(round(0.3 / DT)):  # settle, held
            rig.step(Q_JIG, np.zeros(3), np.zeros(3))
        rig.be.release_body()
        i0 = len(rig.log)
        for _ in range(round(0.5 / DT)):
            touchdown = abs(rig.state.q[2] - Q_JIG[2]) > 0.005
            rig.step(Q_JIG, np.zeros(3), np.zeros(3), touchdown=touchdown)
    finally:
        rig.close()
    a = rig.array()[i0:]
    assert a[:, FOOT].any()  # it landed
    err = np.abs(a[:, QE] - a[:, QT])
    return float(err[:, 2].max()), float(err[:, :2].max()), int(a[:, SLACK].max())


def test_touchdown_downweighting_lowers_peak_error(setup):
    # the tension-based slack flag (the EKF's other guard) is off in both runs, so the
    # comparison isolates the touchdown window
    on_slide, on_ang, slack_on = _drop(setup, 0.1, -1.0)
    off_slide, off_ang, slack_off = _drop(setup, 0.0, -1.0)
    print(f"\npeak EKF error at landing: down-weighting on {on_slide * 1e3:.2f} mm / "
          f"{on_ang:.4f} rad, off {off_slide * 1e3:.2f} mm / {off_ang:.4f} rad; "
          f"slack retract wires {slack_on}/{slack_off}")
    assert slack_on >= 1 and slack_off >= 1  # real slack of the lower wires
    assert on_slide < off_slide
    assert on_slide < 0.01
