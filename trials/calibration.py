"""``trial=calibration``: the paper's jig routine (Sec. V).

1. The jig fixes roll, pitch and slide at ``jig_pose`` (simulation: constraints; real
   robot: the operator mounts it).
2. Every motor winds its wire with ``winding_tension_n`` (0.5 N). A wire counts as *no
   longer loose* when its winding speed has stayed below ``taut_speed_threshold_mps`` for
   ``dwell_s`` — a loose wire is still being reeled in at that tension, a taut one holds
   the spool still. Its initial length is the mean encoder winding over that dwell.
   A spool whose friction exceeds the winding tension would also sit still: that is why
   the check below exists.
3. Check: with the tension held, the jig moves to ``check_pose``; the pose recovered from
   the calibrated wire lengths (least squares over six wires, three joints) must match it,
   and the six-wire residual must be small. A stale or wrong calibration fails here.
The record goes to ``<results_dir>/calibrations/`` and becomes this robot instance's
``latest``; every later trial uses it (``calibration=latest``) and records its id.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ramiel_lab import calibration as calib
from ramiel_lab import validation as v
from ramiel_lab.backend import Backend, Command, instance_key
from ramiel_lab.config import TrialConfig
from ramiel_lab.errors import stops_deferred
from ramiel_lab.robot import N_WIRES
from ramiel_lab.trial import Trial, TrialOutcome


@dataclass
class CalibrationTrialConfig(TrialConfig):
    name: str = "calibration"
    max_duration_s: float = 20.0
    jig_pose: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.4])  # rad, rad, m
    winding_tension_n: float = 0.5
    taut_speed_threshold_mps: float = 0.002
    dwell_s: float = 0.15
    timeout_s: float = 5.0
    check_pose: list[float] = field(default_factory=lambda: [0.3, -0.25, 0.55])
    check_move_s: float = 2.0
    check_settle_s: float = 0.5
    max_pose_error_rad: float = 0.005
    max_pose_error_m: float = 0.001


class CalibrationTrial(Trial):
    name = "calibration"
    config_schema = CalibrationTrialConfig
    needs_calibration = False
    writes_calibration = True

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        super().check_config(cfg)
        v.pose_in_range(cfg, "trial.jig_pose")
        v.pose_in_range(cfg, "trial.check_pose")
        v.number(cfg, "trial.winding_tension_n", gt=0,
                 le=(float(v.get(cfg, "robot.wire.max_tension_n")), "robot.wire.max_tension_n"))
        for name in ("taut_speed_threshold_mps", "dwell_s", "timeout_s", "check_move_s",
                     "check_settle_s", "max_pose_error_rad", "max_pose_error_m"):
            v.number(cfg, f"trial.{name}", gt=0)

    def run(self) -> TrialOutcome:
        c, ctx = self.cfg, self.ctx
        be, kin = ctx.backend, ctx.kin
        q_jig = np.asarray(c.jig_pose, float)
        q_chk = np.asarray(c.check_pose, float)
        can_move_jig = bool(getattr(be, "jig_movable", type(be).move_jig is not Backend.move_jig))
        # hardware: the operator confirms every step (the backend prompts)
        operator = bool(getattr(be, "operator_prompts", False))
        be.attach_jig(q_jig)
        ctx.echo(f"calibration: jig at roll={q_jig[0]:+.3f} rad pitch={q_jig[1]:+.3f} rad "
                 f"slide={q_jig[2]:.3f} m; winding every wire at {c.winding_tension_n} N")
        wind = Command.tensions(np.full(N_WIRES, c.winding_tension_n))
        dwell_ticks = max(1, round(c.dwell_s / ctx.dt_s))
        still = np.zeros(N_WIRES, int)  # consecutive ticks below the speed threshold
        taut = np.zeros(N_WIRES, bool)
        hist = np.zeros((dwell_ticks, N_WIRES))
        initial = np.full(N_WIRES, np.nan)
        reading = be.read()
        start_winding = reading.winding_m.copy()
        t0 = reading.t_s
        k = 0
        while not taut.all():
            if reading.t_s - t0 > c.timeout_s:
                loose = [i for i in range(N_WIRES) if not taut[i]]
                moved = (reading.winding_m - start_winding)[loose]
                return TrialOutcome("fault", f"wire(s) {loose} did not become taut within "
                                    f"{c.timeout_s} s (wound {np.round(moved, 4).tolist()} m)")
            applied, reading = ctx.tick(wind)
            hist[k % dwell_ticks] = reading.winding_m
            k += 1
            slow = np.abs(reading.winding_speed_mps) < c.taut_speed_threshold_mps
            still = np.where(slow, still + 1, 0)
            newly = (~taut) & (still >= dwell_ticks)
            if newly.any():
                initial[newly] = hist.mean(axis=0)[newly]
                taut |= newly
            ctx.log_tick(reading, applied, phase="wind", tension_cmd_n=wind.values,
                         extra={f"taut_{i}": bool(taut[i]) for i in range(N_WIRES)})
        t_wind = reading.t_s - t0
        if operator:
            for i in range(N_WIRES):
                ctx.echo(f"calibration: wire {i} taut at winding {initial[i]:+.4f} m")
        g_jig = kin.lengths(q_jig)
        truth_fn = getattr(be, "truth_initial_winding_m", None)
        truth_err = (initial - truth_fn(q_jig)) if truth_fn is not None else None
        cal = calib.Calibration(
            calibration_id=ctx.run_dir.name,
            created_utc=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            backend=be.name, robot=ctx.robot.cfg.name,
            instance_key=instance_key(type(be), ctx.robot, be.plant_cfg),
            jig_pose=q_jig.tolist(), winding_at_jig_m=initial.tolist(),
            wire_path_at_jig_m=g_jig.tolist(), residual_m=[0.0] * N_WIRES,
            truth_error_m=None if truth_err is None else truth_err.tolist(),
            criterion={"winding_tension_n": c.winding_tension_n,
                       "taut_speed_threshold_mps": c.taut_speed_threshold_mps,
                       "dwell_s": c.dwell_s, "wind_time_s": t_wind},
            trial_dir=str(ctx.run_dir))
        ctx.calibration = cal  # from here on the log has calibrated wire lengths
        taut_cols = {f"taut_{i}": True for i in range(N_WIRES)}

        if not can_move_jig:  # a real jig holds one pose: record, say so, no check
            be.disable()
            be.release_jig()
            if operator and not be.confirm(f"save calibration {cal.calibration_id}?"):
                return TrialOutcome("fault", "the operator declined: calibration NOT stored",
                                    {"calibration_id": cal.calibration_id})
            with stops_deferred() as came:  # a stored record is a completed calibration
                path = calib.save(cal, ctx.cfg.results_dir)
                (ctx.run_dir / "calibration.json").write_text(cal.to_json())
                ctx.echo(f"calibration {cal.calibration_id}: wound in {t_wind:.2f} s; saved "
                         f"{path} (no check pose: backend {be.name} cannot move its jig)")
            return TrialOutcome("completed", "no check pose on this backend",
                                {"calibration_id": cal.calibration_id}, stopped=bool(came))

        # ---- check at a second pose, tension held ---------------------------------------
        n_move = max(1, round(c.check_move_s / ctx.dt_s))
        for j in range(1, n_move + 1):
            s = 0.5 - 0.5 * math.cos(math.pi * j / n_move)
            be.move_jig(q_jig + s * (q_chk - q_jig))
            applied, reading = ctx.tick(wind)
            ctx.log_tick(reading, applied, phase="check_move", tension_cmd_n=wind.values,
                         extra=taut_cols)
        n_settle = max(1, round(c.check_settle_s / ctx.dt_s))
        lengths = np.zeros(N_WIRES)
        for j in range(n_settle):
            applied, reading = ctx.tick(wind)
            if j >= n_settle // 2:
                lengths += cal.wire_lengths(reading.winding_m)
            ctx.log_tick(reading, applied, phase="check_hold", tension_cmd_n=wind.values,
                         extra=taut_cols)
        lengths /= n_settle - n_settle // 2
        q_fit, residual = kin.solve_pose(lengths, q0=q_jig)
        cal.check_pose = q_chk.tolist()
        cal.check_pose_recovered = q_fit.tolist()
        cal.residual_m = residual.tolist()
        be.disable()
        be.release_jig()

        err = q_fit - q_chk
        err_rad = float(np.max(np.abs(err[:2])))
        err_m = float(abs(err[2]))
        rms = float(np.sqrt(np.mean(residual**2)))
        summary = {"calibration_id": cal.calibration_id, "check_pose_error_rad": err_rad,
                   "check_pose_error_m": err_m, "residual_rms_m": rms,
                   "max_abs_truth_error_m": (float(np.max(np.abs(truth_err)))
                                             if truth_err is not None else None)}
        (ctx.run_dir / "calibration.json").write_text(cal.to_json())
        if err_rad > c.max_pose_error_rad or err_m > c.max_pose_error_m or \
                rms > calib.STALE_RESIDUAL_M:
            return TrialOutcome("fault", f"check pose not recovered: error {err_rad:.4f} rad, "
                                f"{err_m * 1e3:.2f} mm, residual {rms * 1e3:.2f} mm RMS; "
                                "calibration NOT stored", summary)
        if operator and not be.confirm(
                f"check pose error {err_rad:.2e} rad / {err_m * 1e3:.3f} mm: save calibration "
                f"{cal.calibration_id}?"):
            return TrialOutcome("fault", "the operator declined: calibration NOT stored",
                                summary)
        with stops_deferred() as came:  # a stored record is a completed calibration
            path = calib.save(cal, ctx.cfg.results_dir)
            ctx.echo(f"calibration {cal.calibration_id}: wound in {t_wind:.2f} s; check pose "
                     f"error {err_rad:.2e} rad / {err_m * 1e3:.3f} mm; saved {path}")
        return TrialOutcome("completed", "", summary, stopped=bool(came))
