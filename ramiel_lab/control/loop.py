"""The closed loop every controlled trial shares (stand, high jump, continuous hop).

:class:`ClosedLoopTrial` owns the per-tick pipeline (:mod:`ramiel_lab.control.pipeline`):
estimate → controller τ → tension QP → command → tick → log. Subclasses write the
phase logic in :meth:`run` by calling :meth:`start` once and :meth:`apply` every tick.
No simulator truth enters the loop; it is only logged beside the estimate.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from ..backend import Command
from ..calibration import MILD_STALE_FACTOR
from ..errors import BackendFault, BackendStateError, CalibrationError
from ..estimation import quat_from_accel, roll_pitch_rad
from ..robot import JOINT_NAMES, N_WIRES
from ..trial import Trial
from .pipeline import RobotState, StateEstimator, TensionAllocator, initial_pose
from .tension import TensionSolution

_NAN = float("nan")
#: more winding than this while the pretension takes up the slack means a broken wire
#: (robot.instance slack is 5-40 mm; a limp spool at 5 N winds on)
_MAX_TAKE_UP_M = 0.15
#: limp() waits at most this many ticks for the drives to apply the zero command
_LIMP_MAX_TICKS = 10


class ClosedLoopTrial(Trial):
    needs_calibration = True
    #: extra time-series columns a subclass logs every tick, with their idle values
    extra_columns: ClassVar[Mapping[str, Any]] = {}

    state: RobotState
    _ticking = False  # start() has commanded the wires

    # ---- start ---------------------------------------------------------------------
    def start(self) -> RobotState:
        """Seated: pretension every wire, find the pose from the six lengths (warn if the
        calibration does not fit), start the estimator. Returns the first state."""
        ctx = self.ctx
        if ctx.calibration is None:  # needs_calibration: the runner resolved one
            raise BackendStateError(f"trial {self.name!r} needs a calibration to start")
        cal = ctx.calibration
        ccfg = ctx.cfg.controller
        self.alloc = TensionAllocator(ctx.kin, ccfg.qp)
        f = np.full(N_WIRES, float(ccfg.pretension_n))
        n = max(1, round(float(ccfg.pretension_s) / ctx.dt_s))
        reading = ctx.backend.read()
        self._ticking = True
        # seated, limp, still: the gyro's mean rate is its bias
        n_bias = round(float(ccfg.gyro_bias_s) / ctx.dt_s)
        gyro_sum = np.zeros(3)
        for _ in range(n_bias):
            applied, reading = ctx.tick(Command.zero())
            gyro_sum += reading.imu_gyro_radps
            self._log(reading, applied, "gyro_bias", np.zeros(N_WIRES), None, None, None, {})
        gyro_bias = gyro_sum / n_bias if n_bias else np.zeros(3)
        # the robot sits: the mean specific force is gravity
        acc_sum = np.zeros(3)
        w0 = reading.winding_m.copy()
        for _ in range(n):
            applied, reading = ctx.tick(Command.tensions(f))
            acc_sum += reading.imu_acc_mps2
            self._log(reading, applied, "pretension", f, None, None, None, {})
            # taking up the slack winds a few cm at most; a wire that winds on is broken
            # (the encoders' signature: there is no estimate yet to compare it with)
            gone = np.flatnonzero(reading.winding_m - w0 > _MAX_TAKE_UP_M)
            if gone.size:
                raise BackendFault("; ".join(
                    f"wire {i} snapped (length signature: wound "
                    f"{reading.winding_m[i] - w0[i]:.2f} m in during the pretension, more "
                    f"than any slack)" for i in gone))
        q_guess = np.array([0.0, 0.0, float(ctx.robot.cfg.seated_slide_m)])
        q0, rms = initial_pose(ctx.kin, cal, reading.winding_m, q_guess)
        self.initial_residual_m = rms
        self._check_fit(rms, float(ccfg.stale_residual_m))
        self.est = StateEstimator(ctx.kin, cal, ctx.cfg.estimator, ctx.dt_s, q0, ctx.robot)
        self.est.set_gyro_bias(gyro_bias)
        # start the attitude filter from the averaged accelerometer, not one noisy sample
        self.est.att.reset(quat_from_accel(acc_sum / n))
        self.state = self.est.step(reading)
        return self.state

    def _check_fit(self, rms: float, stale_m: float) -> None:
        """The calibration must fit this power-up of the robot: with every wire taut the
        six calibrated lengths must fit one pose. A misfit above ``stale_m`` refuses to
        go on on hardware; in simulation only a mild one (up to
        :data:`ramiel_lab.calibration.MILD_STALE_FACTOR` × ``stale_m``) runs, with a
        warning — beyond that the estimate, and so every command, would be wrong."""
        if not rms > stale_m:
            return
        ctx = self.ctx
        be = ctx.backend
        cal_id = ctx.calibration.calibration_id if ctx.calibration is not None else "?"
        what = (f"calibration {cal_id} does not fit this robot: the six wire "
                f"lengths fit no pose (residual {rms * 1e3:.1f} mm RMS > "
                f"controller.stale_residual_m={stale_m * 1e3:.1f} mm)")
        how = (f"mount the jig and run `ramiel-lab run trial=calibration backend={be.name}`"
               f", then run this trial again (calibration=latest)")
        if not type(be).is_simulation or rms > MILD_STALE_FACTOR * stale_m:
            raise CalibrationError(f"{what}; refused before any controlled motion "
                                   f"(only the {ctx.cfg.controller.pretension_n} N "
                                   f"pretension was applied); to recalibrate, {how}")
        ctx.warn(f"{what}; simulation: running anyway (mildly stale, below "
                 f"{MILD_STALE_FACTOR:g} x the threshold); to recalibrate, {how}")

    # ---- every tick ------------------------------------------------------------------
    def apply(self, tau: np.ndarray, phase: str, *, touchdown: bool = False,
              tension_extra_n: np.ndarray | None = None,
              extra: Mapping[str, Any] | None = None) -> RobotState:
        """τ at the estimated pose → tensions (+ optional per-wire extra tension, clipped
        to the QP bounds) → one tick → new estimate. Returns the new state."""
        sol = self.alloc(self.state.q, np.asarray(tau, float), self.state.jac_m)
        f = sol.tension_n
        if tension_extra_n is not None:
            s = self.alloc.solver
            extra_n = np.asarray(tension_extra_n, float)
            # non-finite → 0: commands stay finite (np.nan_to_num's and np.clip's Python
            # wrappers cost several µs a tick; these are the same operations)
            extra_n = np.where(np.isfinite(extra_n), extra_n, 0.0)
            f = np.minimum(np.maximum(f + extra_n, s.f_min), s.f_max)
            jac = self.state.jac_m if self.state.jac_m is not None \
                else self.ctx.kin.jacobian(self.state.q)
            # log what was sent
            sol = TensionSolution(f, -(jac.T @ f), sol.feasible, sol.status)
        applied, reading = self.ctx.tick(Command.tensions(f))
        self.state = self.est.step(reading, touchdown=touchdown)
        self._log(reading, applied, phase, f, tau, sol, self.state, extra or {})
        if self.state.snapped:  # found from the encoders: the runner goes limp
            raise BackendFault("; ".join(self.state.snapped))
        return self.state

    def on_stop(self) -> None:
        if self._ticking:  # it commanded the wires: record the zero-current tick that ends it
            self.limp("stopped")

    def limp(self, phase: str = "limp") -> None:
        """Zero current on every wire (what any failure ends with): ticks of zero command
        until the drives apply it — the command's transport delay, a tick or two — each
        logged, so the record ends with the zero-current tick."""
        est = getattr(self, "est", None)
        for _ in range(_LIMP_MAX_TICKS):
            applied, reading = self.ctx.tick(Command.zero())
            state = None
            if est is not None:  # the sensors still read: the estimate goes on
                state = self.state = est.step(reading)
            self._log(reading, applied, phase, np.zeros(N_WIRES), None, None, state, {})
            if not np.any(applied.current_a):
                break

    # ---- logging ---------------------------------------------------------------------
    def _log(self, reading, applied, phase, f, tau, sol, state, extra) -> None:
        """One time-series row: :meth:`TrialContext.log_tick`'s DESIGN.md §4 columns (with
        the estimator's calibrated lengths), then the loop's own columns."""
        # one dict display, no concatenate/zip: this runs every tick (issue 15)
        t0, t1, t2 = _NAN3L if tau is None else np.asarray(tau, float).tolist()
        a0, a1, a2 = _NAN3L if sol is None else np.asarray(sol.tau_achieved, float).tolist()
        alloc = getattr(self, "alloc", None)
        k = _KEYS_TAU
        row: dict[str, Any] = {
            k[0]: t0, k[1]: t1, k[2]: t2, k[3]: a0, k[4]: a1, k[5]: a2,
            "qp_feasible": True if sol is None else bool(sol.feasible),
            "qp_infeasible_count": float(alloc.infeasible_ticks if alloc is not None else 0),
            "body_roll_est": _NAN if state is None else float(state.body_roll_rad),
            "body_pitch_est": _NAN if state is None else float(state.body_pitch_rad)}
        tr = reading.truth
        if tr is not None:
            row["body_roll_true"], row["body_pitch_true"] = roll_pitch_rad(tr.body_quat)
        if self.extra_columns:
            row.update(self.extra_columns)
        if extra:
            row.update(extra)
        if state is not None:
            self.ctx.log_tick(
                reading,
                applied,
                phase=phase,
                tension_cmd_n=f,
                q_est=state.q,
                qd_est=state.qd,
                wire_len_m=state.wire_len_m,
                wire_speed_mps=state.wire_speed_mps,
                cog_m=state.cog_m,
                extra=row,
            )
        else:
            self.ctx.log_tick(reading, applied, phase=phase, tension_cmd_n=f, extra=row)


_NAN3L = (_NAN, _NAN, _NAN)
_KEYS_TAU = tuple(f"tau_cmd_{n}" for n in JOINT_NAMES) + tuple(f"tau_ach_{n}" for n in JOINT_NAMES)
