"""Per-step cost of the estimators (1 kHz control tick, ~100 µs budget).

``run()`` returns rows ``(name, median_us, p99_us, n)``; ``python -m benchmarks.bench_estimation``
prints them. Each sample times one call on a realistic, changing input (the excitation of
``tests/test_estimation.py``), so branch/cache effects of a steady input do not flatter it.
"""

from __future__ import annotations

import math
import time

import numpy as np

N_DEFAULT = 3000


def _kin():
    from hydra import compose, initialize_config_module

    from ramiel_lab.config import register_schemas
    from ramiel_lab.kinematics import WireKinematics
    from ramiel_lab.robot import robot_params

    register_schemas()
    with initialize_config_module("ramiel_lab_conf", version_base="1.3"):
        cfg = compose("robot/ramiel")
    return WireKinematics(robot_params(cfg.robot))


def _stats(name: str, samples_s: list[float]) -> tuple[str, float, float, int]:
    us = np.asarray(samples_s) * 1e6
    return (name, float(np.median(us)), float(np.percentile(us, 99)), len(us))


def _time_calls(fn, args_list, warmup: int = 200) -> list[float]:
    for a in args_list[:warmup]:
        fn(*a)
    out = []
    clock = time.perf_counter
    for a in args_list:
        t0 = clock()
        fn(*a)
        out.append(clock() - t0)
    return out


def run(n: int = N_DEFAULT) -> list[tuple[str, float, float, int]]:
    from ramiel_lab.estimation import AttitudeEstimator, EstimatorConfig, JointEKF

    dt = 1e-3
    kin = _kin()
    rng = np.random.default_rng(0)
    t = np.arange(n) * dt
    w = 2 * np.pi * np.array([0.6, 0.45, 1.2])
    amp, off = np.array([0.7, 0.7, 0.3]), np.array([0.0, 0.0, 0.4])
    q = off + amp * np.sin(np.outer(t, w))
    qd = amp * w * np.cos(np.outer(t, w))
    meas = []
    for i in range(n):
        g, jac = kin.lengths_and_jacobian(q[i])
        meas.append((g + rng.normal(0, 2e-5, 6), jac @ qd[i] + rng.normal(0, 5e-3, 6)))
    rows = []
    for impl in ("fast", "filterpy"):
        ekf = JointEKF(kin, EstimatorConfig(implementation=impl), dt, q[0])
        rows.append(_stats(f"ekf step ({impl})", _time_calls(ekf.step, meas)))
    ekf = JointEKF(kin, EstimatorConfig(), dt, q[0])
    rows.append(_stats("ekf measurement model h, H", _time_calls(ekf._model, [
        (np.concatenate([q[i], qd[i]]),) for i in range(n)])))

    imu = []
    for i in range(n):
        th = 0.3 * math.sin(2.0 * t[i])
        acc = np.array([-9.81 * math.sin(th), 0.0, 9.81 * math.cos(th)]) + rng.normal(0, 0.1, 3)
        imu.append((acc, np.array([0.0, 0.6 * math.cos(2.0 * t[i]), 0.1]) + rng.normal(0, 0.01, 3)))
    for impl in ("lean", "ahrs"):
        att = AttitudeEstimator(EstimatorConfig(attitude_implementation=impl), dt,
                                quat0=[1.0, 0.0, 0.0, 0.0])
        rows.append(_stats(f"madgwick step ({impl})", _time_calls(att.step, imu)))
    _LAST[:] = rows
    return rows


_LAST: list[tuple[str, float, float, int]] = []


def notes() -> list[str]:
    """Speed-ups of the default paths over the library references, from the last run()."""
    med = {r[0]: r[1] for r in _LAST}
    out = []
    if "ekf step (fast)" in med and "ekf step (filterpy)" in med:
        out.append(f"EKF: fast path {med['ekf step (filterpy)'] / med['ekf step (fast)']:.1f}x "
                   "faster than filterpy (tested equal to ~1e-13)")
    if "madgwick step (lean)" in med and "madgwick step (ahrs)" in med:
        out.append(
            f"Madgwick: lean {med['madgwick step (ahrs)'] / med['madgwick step (lean)']:.0f}x "
            "faster than ahrs.updateIMU (tested equal to 1e-12)"
        )
    return out


if __name__ == "__main__":
    print(f"{'name':34s} {'median_us':>10s} {'p99_us':>10s} {'n':>6s}")
    for name, med, p99, cnt in run():
        print(f"{name:34s} {med:10.2f} {p99:10.2f} {cnt:6d}")
    for line in notes():
        print(line)
