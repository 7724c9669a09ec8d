"""Joint EKF and Madgwick attitude filter on synthetic data (no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ramiel_lab.estimation import (
    AttitudeEstimator,
    EstimatorConfig,
    JointEKF,
    measurement_model,
    quat_from_accel,
    quat_from_roll_pitch,
    roll_pitch_rad,
    tilt_rad,
)
from ramiel_lab.robot import EXTEND_WIRES, RETRACT_WIRES

DT = 1e-3
# encoder: 16384 counts/rev at the motor, 2.5 reduction, 10 mm pulley radius
COUNT_M = 2 * math.pi * 0.01 / (16384 * 2.5)  # 1.53e-6 m
LEN_NOISE_M = 2e-5
SPEED_NOISE_MPS = 5e-3


@pytest.fixture(scope="module")
def kin():
    from hydra import compose, initialize_config_module

    from ramiel_lab.config import register_schemas
    from ramiel_lab.kinematics import WireKinematics
    from ramiel_lab.robot import robot_params

    register_schemas()
    with initialize_config_module("ramiel_lab_conf", version_base="1.3"):
        cfg = compose("robot/ramiel")
    return WireKinematics(robot_params(cfg.robot))


# --------------------------------------------------------------------------- data


def excitation(duration_s: float = 4.0):
    """Smooth roll/pitch sweeps to ±0.7 rad and a slide sweep peaking at 2.26 m/s."""
    t = np.arange(0.0, duration_s, DT)
    w = 2 * np.pi * np.array([0.6, 0.45, 1.2])
    amp = np.array([0.7, 0.7, 0.3])
    ph = np.array([0.0, 1.0, 0.5])
    off = np.array([0.0, 0.0, 0.4])
    q = off + amp * np.sin(np.outer(t, w) + ph)
    qd = amp * w * np.cos(np.outer(t, w) + ph)
    return t, q, qd


def measure(kin, q, qd, rng, slack_m=None, slack_rate_mps=None):
    """Encoder-like path lengths (quantised + noise) and speeds (noise) for each tick."""
    n = len(q)
    lens = np.empty((n, 6))
    speeds = np.empty((n, 6))
    zero = rng.uniform(0, COUNT_M, 6)  # encoder zero relative to the count grid
    for i in range(n):
        g, jac = kin.lengths_and_jacobian(q[i])
        lens[i] = g
        speeds[i] = jac @ qd[i]
    if slack_m is not None:  # paid-out wire longer than the straight path
        lens += slack_m
        speeds += slack_rate_mps
    lens = zero + np.round((lens - zero) / COUNT_M) * COUNT_M
    lens += rng.normal(0, LEN_NOISE_M, lens.shape)
    speeds += rng.normal(0, SPEED_NOISE_MPS, speeds.shape)
    return lens, speeds


def landings(t, period_s=0.5, first_s=0.3, dur_s=0.1, slack_peak_m=0.03):
    """Retracting wires slack for ``dur_s`` after each touchdown: (slack, rate, onset ticks)."""
    slack = np.zeros((len(t), 6))
    rate = np.zeros((len(t), 6))
    onset = np.zeros(len(t), bool)
    cols = list(RETRACT_WIRES)
    for t0 in np.arange(first_s, t[-1] - dur_s, period_s):
        tau = t - t0
        m = (tau >= 0) & (tau < dur_s)
        s = slack_peak_m * np.sin(np.pi * tau[m] / dur_s)
        r = slack_peak_m * np.pi / dur_s * np.cos(np.pi * tau[m] / dur_s)
        scale = np.array([1.0, 0.7, 0.85])  # not all wires equally slack
        slack[np.ix_(m, cols)] = s[:, None] * scale
        rate[np.ix_(m, cols)] = r[:, None] * scale
        onset[np.argmax(m)] = True
    return slack, rate, onset


def run_ekf(ekf, lens, speeds, touchdown=None, slack=None):
    est = np.empty((len(lens), 6))
    for i in range(len(lens)):
        q, qd = ekf.step(lens[i], speeds[i],
                         touchdown=bool(touchdown[i]) if touchdown is not None else False,
                         slack=None if slack is None else slack[i])
        est[i, :3], est[i, 3:] = q, qd
    return est


# --------------------------------------------------------------------------- EKF


def test_measurement_model_matches_kinematics_and_finite_differences(kin):
    rng = np.random.default_rng(0)

    def h_ref(x):  # from WireKinematics, independent of the EKF's own kinematics
        g, jac = kin.lengths_and_jacobian(x[:3])
        return np.concatenate([g, jac @ x[3:]])

    for _ in range(20):
        x = np.concatenate([rng.uniform([-0.7, -0.7, 0.05], [0.7, 0.7, 0.75]),
                            rng.uniform(-3, 3, 3)])
        h, H = measurement_model(kin, x)
        _g, jac = kin.lengths_and_jacobian(x[:3])
        np.testing.assert_allclose(h, h_ref(x), atol=1e-14)
        np.testing.assert_allclose(H[:6, :3], jac, atol=1e-14)
        np.testing.assert_allclose(H[6:, 3:], jac, atol=1e-14)
        assert np.all(H[:6, 3:] == 0.0)
        eps = 1e-6
        Hn = np.empty((12, 6))
        for k in range(6):
            dx = np.zeros(6)
            dx[k] = eps
            Hn[:, k] = (h_ref(x + dx) - h_ref(x - dx)) / (2 * eps)
        np.testing.assert_allclose(H, Hn, atol=2e-8)  # incl. the ∂(J_m q̇)/∂q block


def test_ekf_tracks_excitation(kin):
    rng = np.random.default_rng(1)
    t, q, qd = excitation(4.0)
    assert np.abs(qd[:, 2]).max() >= 2.0 and np.abs(q[:, :2]).max() >= 0.69
    lens, speeds = measure(kin, q, qd, rng)
    ekf = JointEKF(kin, EstimatorConfig(), DT, q[0] + [0.02, -0.02, 0.01])
    est = run_ekf(ekf, lens, speeds)
    k = t >= 0.1  # after convergence from the initial error
    rms = np.sqrt(np.mean((est[k, :3] - q[k]) ** 2, axis=0))
    rms_v = np.sqrt(np.mean((est[k, 3:] - qd[k]) ** 2, axis=0))
    print(f"\nEKF RMS roll {rms[0]:.2e} rad, pitch {rms[1]:.2e} rad, slide {rms[2]*1e3:.3f} mm;"
          f" rates {rms_v}")
    assert rms[0] <= 0.01 and rms[1] <= 0.01
    assert rms[2] <= 2e-3
    assert np.all(rms_v <= [0.1, 0.1, 0.05])


def _landing_run(kin, cfg, use_touchdown=True, use_slack_flags=False, seed=2):
    rng = np.random.default_rng(seed)
    t, q, qd = excitation(2.5)
    slack, rate, onset = landings(t)
    lens, speeds = measure(kin, q, qd, rng, slack, rate)
    flags = (slack > 0) if use_slack_flags else None
    ekf = JointEKF(kin, cfg, DT, q[0])
    ekf.reset(q[0], qd[0])
    est = run_ekf(ekf, lens, speeds, touchdown=onset if use_touchdown else None, slack=flags)
    err = np.abs(est[:, :3] - q)
    return err.max(axis=0), est


def test_touchdown_downweighting_reduces_peak_error(kin):
    on, _ = _landing_run(kin, EstimatorConfig())
    off, _ = _landing_run(kin, EstimatorConfig(), use_touchdown=False)
    flags, _ = _landing_run(kin, EstimatorConfig(), use_touchdown=False, use_slack_flags=True)
    print(f"\npeak |error| roll/pitch [rad], slide [mm]: on {on[:2]}, {on[2]*1e3:.3f}; "
          f"off {off[:2]}, {off[2]*1e3:.3f}; slack flags {flags[:2]}, {flags[2]*1e3:.3f}")
    # with down-weighting the landings barely show
    assert np.all(on[:2] <= 0.005) and on[2] <= 1.5e-3
    assert np.all(flags[:2] <= 0.005) and flags[2] <= 1.5e-3
    # without it a few cm of slack on wires 3-5 drag the estimate off
    assert off[2] >= 5e-3 or np.any(off[:2] >= 0.02)
    assert np.max(off / on) >= 10.0


def test_touchdown_window_rising_edge(kin):
    cfg = EstimatorConfig()
    ekf = JointEKF(kin, cfg, DT, [0.0, 0.0, 0.4])
    g, _ = kin.lengths_and_jacobian(np.array([0.0, 0.0, 0.4]))
    down = []
    for i in range(300):  # level signal from tick 10 on: only one window
        ekf.step(g, np.zeros(6), touchdown=i >= 10)
        down.append(ekf.weighted_down.copy())
    down = np.array(down)
    n = round(cfg.touchdown_downweight_s / DT)
    assert not down[:10].any()
    assert np.all(down[10:10 + n][:, list(RETRACT_WIRES)])
    assert not down[10:10 + n][:, list(EXTEND_WIRES)].any()
    assert not down[10 + n:].any()
    ekf.step(g, np.zeros(6), slack=np.array([1, 0, 0, 0, 0, 1], bool))
    assert ekf.weighted_down.tolist() == [True, False, False, False, False, True]
    assert ekf.slack_from_tension(np.array([0.5, 10, 10, 10, 1.0, 50])).tolist() == \
        [True, False, False, False, True, False]
    ekf.reset([0.1, 0.2, 0.3])
    np.testing.assert_array_equal(ekf.x, [0.1, 0.2, 0.3, 0, 0, 0])


def test_fast_path_equals_filterpy(kin):
    rng = np.random.default_rng(3)
    t, q, qd = excitation(1.5)
    slack, rate, onset = landings(t, period_s=0.4, first_s=0.2)
    lens, speeds = measure(kin, q, qd, rng, slack, rate)
    flags = np.zeros_like(slack, bool)
    flags[700:760, 4] = True
    runs = {}
    for impl in ("filterpy", "fast"):
        ekf = JointEKF(kin, EstimatorConfig(implementation=impl), DT, q[0] + 0.01)
        xs, ps = [], []
        for i in range(len(t)):
            ekf.step(lens[i], speeds[i], touchdown=bool(onset[i]), slack=flags[i])
            xs.append(ekf.x)
            ps.append(ekf.P)
        runs[impl] = np.array(xs), np.array(ps)
    xf, pf = runs["filterpy"]
    xq, pq = runs["fast"]
    dx = np.abs(xf - xq).max(axis=0)
    print(f"\nfast vs filterpy: max |Δx| {dx}, max rel |ΔP| "
          f"{(np.abs(pf - pq).max(axis=(1, 2)) / np.abs(pf).max(axis=(1, 2))).max():.1e}")
    assert np.all(dx[:3] <= 1e-10) and np.all(dx[3:] <= 1e-8)
    np.testing.assert_allclose(pq, pf, rtol=0, atol=1e-9 * np.abs(pf).max())


def test_estimator_yaml_composes_against_schema(kin):
    from hydra import compose, initialize_config_module
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    ConfigStore.instance().store(group="estimator", name="base_estimator",
                                 node=EstimatorConfig)
    with initialize_config_module("ramiel_lab_conf", version_base="1.3"):
        cfg = compose("estimator/default")
    est_cfg = cfg.estimator
    # the YAML restates the schema defaults (one source of truth for the numbers)
    assert OmegaConf.to_container(est_cfg) == OmegaConf.to_container(
        OmegaConf.structured(EstimatorConfig))
    ekf = JointEKF(kin, est_cfg, DT, [0.0, 0.0, 0.4])
    g, _ = kin.lengths_and_jacobian(np.array([0.0, 0.0, 0.4]))
    q, _qd = ekf.step(g, np.zeros(6))
    np.testing.assert_allclose(q, [0.0, 0.0, 0.4], atol=1e-9)
    AttitudeEstimator(est_cfg, DT).step(np.array([0, 0, 9.81]), np.zeros(3))


# --------------------------------------------------------------------------- attitude


def _rotating_body(duration_s=10.0, seed=4):
    """ZYX-Euler trajectory (yaw spins) with analytic body rates, noisy IMU samples."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, DT)
    phi = 0.5 * np.sin(2 * np.pi * 0.4 * t)
    phid = 0.5 * 2 * np.pi * 0.4 * np.cos(2 * np.pi * 0.4 * t)
    th = 0.35 * np.sin(2 * np.pi * 0.3 * t + 0.7)
    thd = 0.35 * 2 * np.pi * 0.3 * np.cos(2 * np.pi * 0.3 * t + 0.7)
    psi = 0.8 * t
    psid = np.full_like(t, 0.8)
    omega = np.stack([phid - psid * np.sin(th),
                      thd * np.cos(phi) + psid * np.cos(th) * np.sin(phi),
                      -thd * np.sin(phi) + psid * np.cos(th) * np.cos(phi)], axis=1)
    quats = np.array([quat_from_roll_pitch(a, b, c) for a, b, c in zip(phi, th, psi, strict=False)])
    # small linear acceleration (world), 2-5 Hz: vibration / leg swing. (A slow one is
    # indistinguishable from tilt for any IMU-only filter: 0.5 m/s² ≈ 3°.)
    a_lin = 0.4 * np.stack([np.sin(12 * t), np.cos(19 * t), np.sin(31 * t)], axis=1)
    f_world = a_lin + np.array([0.0, 0.0, 9.81])  # gravity reaction, per sample
    acc = np.empty_like(f_world)
    for i, qq in enumerate(quats):
        acc[i] = _rot(qq).T @ f_world[i]
    gyro = omega + rng.normal(0, 0.01, omega.shape)
    acc = acc + rng.normal(0, 0.1, acc.shape)
    return t, quats, acc, gyro


def _rot(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_madgwick_tilt_error(kin):
    t, quats, acc, gyro = _rotating_body()
    est = AttitudeEstimator(EstimatorConfig(), DT)  # initialised from the first reading
    err = np.empty(len(t))
    for i in range(len(t)):
        qe = est.step(acc[i], gyro[i])
        c = float(_rot(qe)[:, 2] @ _rot(quats[i])[:, 2])
        err[i] = math.degrees(math.acos(max(-1.0, min(1.0, c))))
    rms = float(np.sqrt(np.mean(err[t >= 2.0] ** 2)))
    print(f"\nMadgwick tilt error: RMS {rms:.3f} deg after 2 s, max {err[t >= 2.0].max():.3f} deg,"
          f" first tick {err[0]:.3f} deg")
    assert rms <= 1.0


def test_lean_madgwick_equals_ahrs():
    t, quats, acc, gyro = _rotating_body(3.0, seed=5)
    cfg = EstimatorConfig()
    lean = AttitudeEstimator(cfg, DT, quat0=quats[0])
    ref = AttitudeEstimator(EstimatorConfig(attitude_implementation="ahrs"), DT,
                            quat0=quats[0])
    from ahrs.filters import Madgwick

    m = Madgwick(gain=cfg.madgwick_beta, Dt=DT)
    q_raw = np.array(quats[0], float)
    worst = 0.0
    for i in range(len(t)):
        a = lean.step(acc[i], gyro[i])
        b = ref.step(acc[i], gyro[i])
        q_raw = m.updateIMU(q_raw, gyr=gyro[i], acc=acc[i])
        worst = max(worst, float(np.abs(a - b).max()), float(np.abs(a - q_raw).max()))
    assert worst <= 1e-12


def test_setting_beta_reaches_both_implementations():
    """``est.beta = …`` (trials/stand.py's standing gain) changes the ahrs filter's gain
    too: after the switch lean and ahrs still agree, and both differ from the old gain."""
    t, quats, acc, gyro = _rotating_body(1.0, seed=7)
    cfg = EstimatorConfig()
    ests = {impl: AttitudeEstimator(EstimatorConfig(attitude_implementation=impl), DT,
                                    quat0=quats[0]) for impl in ("lean", "ahrs")}
    keep = AttitudeEstimator(cfg, DT, quat0=quats[0])  # never switched
    beta_new = 10.0 * cfg.madgwick_beta
    worst, moved = 0.0, 0.0
    for i in range(len(t)):
        if i == len(t) // 2:
            for e in ests.values():
                e.beta = beta_new
            assert ests["ahrs"].beta == ests["ahrs"]._ahrs.gain == beta_new
        a, b = (e.step(acc[i], gyro[i]) for e in ests.values())
        c = keep.step(acc[i], gyro[i])
        worst = max(worst, float(np.abs(a - b).max()))
        moved = max(moved, float(np.abs(b - c).max()))
    assert worst <= 1e-12
    assert moved > 1e-6  # the new gain did change the ahrs path's estimate


def test_attitude_helpers():
    for r, p in [(0.0, 0.0), (0.3, -0.2), (-0.7, 0.6), (1.2, -1.0)]:
        q = quat_from_roll_pitch(r, p, 0.9)
        rr, pp = roll_pitch_rad(q)
        assert rr == pytest.approx(r, abs=1e-12) and pp == pytest.approx(p, abs=1e-12)
        assert tilt_rad(q) == pytest.approx(math.acos(math.cos(r) * math.cos(p)), abs=1e-12)
        acc = _rot(q).T @ np.array([0.0, 0.0, 9.81])
        q0 = quat_from_accel(acc)
        assert roll_pitch_rad(q0) == pytest.approx((r, p), abs=1e-12)
    est = AttitudeEstimator(EstimatorConfig(), DT)
    assert est.quat is None
    est.reset([2.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(est.quat, [1.0, 0.0, 0.0, 0.0])
    assert est.tilt_rad() == 0.0


def test_the_update_solve_is_lapacks_and_flags_a_singular_system():
    """The fast EKF's 6×6 solve (numpy's LAPACK dgesv gufunc, no scipy: issue 15) gives
    np.linalg.solve's bits, and a singular system comes back as NaN (the update then
    raises LinAlgError) rather than as numbers."""
    from ramiel_lab.estimation import ekf

    rng = np.random.default_rng(1)
    for _ in range(200):
        m = rng.normal(size=(6, 6))
        p = m @ m.T * rng.uniform(1e-6, 10.0)
        a = np.eye(6) + p @ rng.normal(size=(6, 6))
        np.testing.assert_array_equal(ekf._solve(a, p), np.linalg.solve(a, p))
    with np.errstate(invalid="ignore"):
        out = ekf._solve(np.zeros((6, 6)), np.eye(6))
    assert np.isnan(out).all()
