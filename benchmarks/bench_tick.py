"""One control tick of the shared closed loop (ramiel_lab.control.loop.ClosedLoopTrial,
driven by the stand controller), and where its time goes.

* "controller tick": estimate (calibration + EKF + Madgwick) → stand controller τ →
  tension QP → command assembly → the §4 log row — everything but the physics; the
  sensor readings are replayed from a recorded closed-loop run (so the work per tick is
  the real one) and the recorder is an in-memory list. Target: median ≤ 100 µs.
* "closed-loop tick": the same plus the MuJoCo backend (command, 2 physics steps, read).
* components, each timed alone on the same readings.
"""

from __future__ import annotations

import logging
import tempfile
import time
from pathlib import Path

import numpy as np

from . import Row, row

N_TICKS = 3000
TARGET_MEDIAN_US = 100.0
_notes: list[str] = []


class _ListRecorder:
    def __init__(self):
        self.rows = []

    def log(self, r):
        self.rows.append(r)


def _make(tmp: Path):
    from ramiel_lab import calibration as calib
    from ramiel_lab.backend import instance_key
    from ramiel_lab.kinematics import WireKinematics
    from ramiel_lab.registry import load_backend, load_trial
    from ramiel_lab.robot import robot_params
    from ramiel_lab.runner import compose_config
    from ramiel_lab.trial import TrialContext

    cfg = compose_config(["trial=stand", f"results_dir={tmp}"])
    robot = robot_params(cfg.robot)
    kin = WireKinematics(robot)
    be_cls = load_backend("mujoco")
    be = be_cls(cfg.backend, robot, control_rate_hz=cfg.control_rate_hz,
                rng=np.random.default_rng(0))
    be.connect()
    q_jig = np.array([0.0, 0.0, 0.4])
    cal = calib.Calibration(  # the simulator's exact calibration (no jig run needed here)
        calibration_id="bench", created_utc="", backend="mujoco", robot=robot.cfg.name,
        instance_key=instance_key(be_cls, robot), jig_pose=q_jig.tolist(),
        winding_at_jig_m=be.truth_initial_winding_m(q_jig).tolist(),
        wire_path_at_jig_m=kin.lengths(q_jig).tolist(), residual_m=[0.0] * 6)
    rec = _ListRecorder()
    ctx = TrialContext(cfg=cfg, robot=robot, kin=kin, backend=be, recorder=rec,
                       rng=np.random.default_rng(0), run_dir=tmp, calibration=cal,
                       log=logging.getLogger("bench"), echo=lambda s: None)
    trial = load_trial("stand")(cfg.trial, ctx)
    return cfg, be, ctx, trial, rec


def _timed(fn, n):
    clock = time.perf_counter_ns
    out = np.empty(n)
    for i in range(n):
        t0 = clock()
        fn(i)
        out[i] = clock() - t0
    return out / 1e3


def run() -> list[Row]:
    from ramiel_lab.backend import Command
    from ramiel_lab.control.stand import StandController

    tmp = Path(tempfile.mkdtemp(prefix="bench_tick_"))
    cfg, be, ctx, trial, _rec = _make(tmp)
    be.enable()
    ctrl = StandController(ctx.robot, ctx.kin, cfg.controller.stand,
                           float(cfg.trial.slide_target_m), ctx.dt_s)
    trial.start()
    x = float(trial.state.q[2])

    def tau_of(st):
        return ctrl(st, x, 0.0, 0.0, balance=False)

    # ---- closed-loop tick (physics included); record the readings on the way ---------
    readings = []
    orig_tick = ctx.tick

    def rec_tick(cmd):
        out = orig_tick(cmd)
        readings.append(out)
        return out

    ctx.tick = rec_tick
    t_closed = _timed(lambda i: trial.apply(tau_of(trial.state), "bench"), N_TICKS)
    ctx.tick = orig_tick

    # ---- controller tick: replay the readings, no physics ----------------------------
    replay = iter(readings * 2)
    ctx.tick = lambda cmd: next(replay)
    st0 = trial.state
    t_ctrl = _timed(lambda i: trial.apply(tau_of(trial.state), "bench"), N_TICKS)

    # ---- components on the same readings ---------------------------------------------
    est, alloc = trial.est, trial.alloc
    reads = [r for _, r in readings]
    states = [st0]
    t_est = _timed(lambda i: states.append(est.step(reads[i])), N_TICKS)
    sts = states[1:]
    lengths = [est.cal.wire_lengths(r.winding_m) for r in reads]
    speeds = [est.cal.wire_speeds(r.winding_speed_mps) for r in reads]
    t_ekf = _timed(lambda i: est.ekf.step(lengths[i], speeds[i]), N_TICKS)
    t_att = _timed(lambda i: est.att.step(reads[i].imu_acc_mps2, reads[i].imu_gyro_radps),
                   N_TICKS)
    t_cal = _timed(lambda i: (est.cal.wire_lengths(reads[i].winding_m),
                              est.cal.wire_speeds(reads[i].winding_speed_mps)), N_TICKS)
    taus = [tau_of(s) for s in sts]
    t_ctl = _timed(lambda i: tau_of(sts[i]), N_TICKS)
    t_jac = _timed(lambda i: ctx.kin.jacobian(sts[i].q), N_TICKS)
    jacs = [ctx.kin.jacobian(s.q) for s in sts]
    t_qp = _timed(lambda i: alloc.solver.solve(jacs[i], taus[i]), N_TICKS)
    t_alloc = _timed(lambda i: alloc(sts[i].q, taus[i], jac_m=sts[i].jac_m), N_TICKS)
    t_cmd = _timed(lambda i: Command.tensions(np.full(6, 5.0)), N_TICKS)
    sol = alloc(sts[0].q, taus[0])
    applied = readings[0][0]
    f = sol.tension_n
    t_log = _timed(lambda i: trial._log(reads[i], applied, "bench", f, taus[i], sol, sts[i],
                                        {}), N_TICKS)
    be.shutdown()

    rows = [
        row("controller tick (estimate+control+QP+command+log row), no physics", t_ctrl),
        row("closed-loop tick incl. MuJoCo backend (2 physics steps)", t_closed),
        row("  estimator step (calibration+EKF+Madgwick)", t_est),
        row("    EKF step", t_ekf),
        row("    Madgwick step", t_att),
        row("    calibration (lengths, speeds)", t_cal),
        row("  stand controller τ", t_ctl),
        row("  kinematics J_m (numpy; not on the hot path: the EKF's J_m is reused)", t_jac),
        row("  tension QP solve (daqp)", t_qp),
        row("  allocator (QP with the EKF's J_m)", t_alloc),
        row("  Command.tensions", t_cmd),
        row("  log row (dict build + TrialContext.log_tick)", t_log),
    ]
    med = rows[0].median_us
    _notes[:] = [f"controller tick median {med:.1f} us (target <= {TARGET_MEDIAN_US:g} us) -> "
                 f"{'MET' if med <= TARGET_MEDIAN_US else 'NOT MET'}; closed loop "
                 f"{1e3 / rows[1].median_us:.1f}x real time at 1 kHz control"]
    return rows


def notes() -> list[str]:
    return list(_notes)
