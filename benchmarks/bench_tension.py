"""Tension QP (computed muscle control): hot-path DAQP against the cvxpy + Clarabel
reference, same random instances, same run. Targets: fast median ≤ 20 µs and ≥ 50× faster
than the reference."""

from __future__ import annotations

import numpy as np

from . import Row, row, time_calls

N_INSTANCES = 2000
SEED = 12345
TARGET_MEDIAN_US = 20.0
TARGET_RATIO = 50.0

_notes: list[str] = []


def _kinematics():
    from hydra import compose, initialize_config_module

    from ramiel_lab.config import register_schemas
    from ramiel_lab.kinematics import WireKinematics
    from ramiel_lab.robot import robot_params

    register_schemas()
    with initialize_config_module("ramiel_lab_conf", version_base="1.3"):
        try:
            robot = compose("config", overrides=[]).robot
        except Exception:  # other config groups not ready: compose the robot alone
            robot = compose("robot/ramiel").robot
    return WireKinematics(robot_params(robot))


def _instances(kin, rng, n, feasible: bool):
    from ramiel_lab.control import TensionQPConfig

    cfg = TensionQPConfig()
    q = rng.uniform([-0.79, -0.79, 0.0], [0.79, 0.79, 0.8], size=(n, 3))
    out = []
    for qi in q:
        jac = kin.jacobian(qi)
        if feasible:
            tau = -jac.T @ rng.uniform(cfg.f_min_n, cfg.f_max_n, 6)
        else:  # thrust saturates, small attitude request
            tau = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(800, 3000)])
        out.append((jac, tau))
    return out


def run() -> list[Row]:
    from ramiel_lab.control import TensionQPConfig, make_tension_solver

    kin = _kinematics()
    rng = np.random.default_rng(SEED)
    fast = make_tension_solver(TensionQPConfig(solver="daqp"))
    ref = make_tension_solver(TensionQPConfig(solver="cvxpy"))
    feas = _instances(kin, rng, N_INSTANCES, feasible=True)
    infeas = _instances(kin, rng, N_INSTANCES // 4, feasible=False)

    t_fast = time_calls(fast.solve, feas)
    t_ref = time_calls(ref.solve, feas, warmup=10)
    t_fast_fb = time_calls(fast.solve, infeas)
    t_ref_fb = time_calls(ref.solve, infeas, warmup=5)

    rows = [
        row("daqp (hot path), feasible τ", t_fast),
        row("cvxpy+Clarabel (reference), feasible τ", t_ref),
        row("daqp, fallback (thrust saturated)", t_fast_fb),
        row("cvxpy+Clarabel, fallback (thrust saturated)", t_ref_fb),
    ]
    ratio = rows[1].median_us / rows[0].median_us
    ratio_fb = rows[3].median_us / rows[2].median_us
    ok = rows[0].median_us <= TARGET_MEDIAN_US and ratio >= TARGET_RATIO
    _notes[:] = [
        f"reference/fast median ratio, feasible: {ratio:.0f}x; fallback: {ratio_fb:.0f}x "
        f"(target: fast median <= {TARGET_MEDIAN_US:g} us and >= {TARGET_RATIO:g}x) -> "
        f"{'MET' if ok else 'NOT MET'}",
    ]
    return rows


def notes() -> list[str]:
    return list(_notes)
