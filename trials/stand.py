"""``trial=stand``: rise from seated onto the one leg, hold the body level at x₀, sit down.

Phases (the ``phase`` column of timeseries.parquet)::

    pretension  every wire at controller.pretension_n; the estimator starts (loop.start)
    rise        slide: minimum-jerk from the seated slide to ``slide_target_m`` in
                ``rise_s``; the body leaves its landing legs; balance LQR on
    hold        ``hold_s`` at the target, body level (LQR + ∫ joint angle)
    sit         minimum-jerk back to the seated slide in ``sit_s`` (balance until the
                estimated landing-leg clearance is below ``seated_clearance_m``, then a
                joint PD while the landing legs take the body)
    release     the slide force ramps to zero in ``release_s``
    limp        zero current (the end of every trial, also of a fall)

The controller runs on estimates only (EKF joint state + Madgwick attitude, DESIGN.md §2)
through the shared closed loop (:class:`ramiel_lab.control.loop.ClosedLoopTrial`); the
simulator's truth is only logged. **Fall detection** for the controller's decisions uses
the estimates: body tilt above ``max_body_tilt_rad``, leg tilt above ``max_leg_tilt_rad``,
or (while standing) the estimated lowest landing-leg point closer to the floor than
``min_landing_clearance_m``. The **final status** additionally uses the simulator truth
when the backend has it (``SensorReading.truth``): a body/landing-leg floor contact or a
true body tilt above ``max_body_tilt_rad`` during ``hold`` also makes the status ``fell``
(reason prefixed "truth:"). On hardware only the estimates decide.

Summary extras (hold phase, from the estimates; ``*_true`` from the truth when present):
``hold_slide_err_max_m``, ``hold_slide_err_rms_m``, ``hold_body_tilt_max_rad``,
``hold_body_tilt_rms_rad``, and the same with ``_true``; ``slide_target_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ramiel_lab import validation as v
from ramiel_lab.backend import SimTruth
from ramiel_lab.control.loop import ClosedLoopTrial
from ramiel_lab.control.stand import StandController, landing_leg_points_body, min_jerk
from ramiel_lab.estimation import quat_from_accel
from ramiel_lab.schemas import TrialConfig
from ramiel_lab.trial import TrialOutcome

from .falls import TruthFalls, true_body_tilt_rad

_NAN = float("nan")


@dataclass
class StandTrialConfig(TrialConfig):
    name: str = "stand"
    max_duration_s: float = 30.0
    slide_target_m: float = 0.30  # x₀: seated the foot touches the floor at slide ≈ 0.16
    rise_s: float = 2.0
    hold_s: float = 3.0
    sit_s: float = 3.0
    release_s: float = 0.5
    # fall limits (estimates; see the module docstring)
    max_body_tilt_rad: float = 0.25
    max_leg_tilt_rad: float = 0.35
    min_landing_clearance_m: float = 0.0  # while standing (hold)
    # seated: foot lifted off the floor, leg aligned with the body; the last half averages
    # the accelerometer for the standing level reference (its error, amplified ~30x by the
    # LQR until ∫q removes it, sets most of the hold tilt: 0.6 s gave 0.023 rad on seeds 0-7)
    align_s: float = 2.4
    align_lift_m: float = 0.01
    liftoff_clearance_m: float = -0.005  # rise: balance on above this landing-leg clearance
    seated_clearance_m: float = 0.01  # sit: below this estimated clearance, landing legs carry


class StandTrial(ClosedLoopTrial):
    name = "stand"
    config_schema = StandTrialConfig
    extra_columns: ClassVar[dict[str, float]] = {
        "slide_ref": _NAN,
        "leg_roll_est": _NAN,
        "leg_pitch_est": _NAN,
        "body_height_est": _NAN,
        "landing_clearance_est": _NAN,
    }

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        super().check_config(cfg)
        t = "trial"
        lo, hi = v.slide_range(cfg)
        seated = float(v.get(cfg, "robot.seated_slide_m"))
        v.number(
            cfg,
            f"{t}.slide_target_m",
            gt=(seated, "robot.seated_slide_m"),
            lt=(hi, "the slide range's end"),
        )
        for k in ("rise_s", "hold_s", "sit_s", "align_s"):
            v.number(cfg, f"{t}.{k}", gt=0)
        v.number(cfg, f"{t}.release_s", ge=0)
        for k in ("max_body_tilt_rad", "max_leg_tilt_rad"):
            v.number(cfg, f"{t}.{k}", gt=0, le=(math.pi / 2, "pi/2"))
        v.number(
            cfg,
            f"{t}.align_lift_m",
            ge=0,
            lt=(seated - lo, "robot.seated_slide_m minus the slide range's start"),
        )
        for k in ("min_landing_clearance_m", "seated_clearance_m", "liftoff_clearance_m"):
            v.number(cfg, f"{t}.{k}")

    def run(self) -> TrialOutcome:
        c, ctx = self.cfg, self.ctx
        x0 = float(c.slide_target_m)  # inside the slide range: check_config
        gains = ctx.cfg.controller.stand
        self.ctrl = ctrl = StandController(ctx.robot, ctx.kin, gains, x0, ctx.dt_s)
        self._ll_pts = landing_leg_points_body(ctx.robot)
        self._hold_est: list[tuple[float, float]] = []
        self._hold_true: list[tuple[float, float]] = []
        self._falls = TruthFalls()
        state = self.start()
        x_seat = float(state.q[2])
        beta_seated = self.est.att.beta
        beta_stand = float(gains.madgwick_beta_standing)
        self._last_clearance = -math.inf  # seated
        dt = ctx.dt_s
        ctx.echo(f"stand: seated at slide {x_seat:.3f} m; rising to {x0:.3f} m in {c.rise_s} s")
        ramp = max(float(gains.slide_ff_ramp_s), dt)

        def tick(
            phase: str,
            x_ref: float,
            xd: float,
            xdd: float,
            *,
            ff: float = 1.0,
            balance: bool = True,
            integrate: bool = False,
        ) -> str:
            """One control tick; returns a fall reason ('' if none)."""
            st = self.state
            # the accelerometer cannot see the lean of a balancing pendulum (see stand.py):
            # from the start of the rise until seated again the attitude is mostly gyro
            # (AttitudeEstimator.beta is a property: it also sets the ahrs filter's gain)
            self.est.att.beta = beta_seated if phase in ("align", "release") else beta_stand
            tau = ctrl(st, x_ref, xd, xdd, ff_scale=ff, balance=balance, integrate=integrate)
            h = ctrl.body_height_m(st)
            clear = self._landing_clearance(st, h)
            self.apply(
                tau,
                phase,
                extra={
                    "slide_ref": x_ref,
                    "leg_roll_est": ctrl.leg_roll,
                    "leg_pitch_est": ctrl.leg_pitch,
                    "body_height_est": h,
                    "landing_clearance_est": clear,
                },
            )
            return self._fall_reason(phase, x_ref, clear)

        # ---- align: foot just off the floor, leg swung in line with the (level) body -----
        why = ""
        x_lift = x_seat - float(c.align_lift_m)
        n = max(1, round(c.align_s / dt))
        acc, n_acc = np.zeros(3), 0
        for i in range(1, n + 1):
            s, _, _ = min_jerk(min(1.0, 3.0 * i / n))  # lift in the first third, then hold
            why = tick("align", x_seat + (x_lift - x_seat) * s, 0.0, 0.0, ff=0.0, balance=False)
            if why:
                break
            if 2 * i > n:  # the last half: the body sits still on its landing legs
                acc += self._last_acc
                n_acc += 1
        # the level reference for standing: the averaged accelerometer, seated and still
        # (from here until seated again the attitude is mostly gyro, see stand.py)
        if not why:
            self.est.att.reset(quat_from_accel(acc / max(n_acc, 1)))
        # ---- rise ---------------------------------------------------------------------
        x_seat_ = x_seat
        x_seat = x_lift
        if not why:
            n = max(1, round(c.rise_s / dt))
            span = x0 - x_seat
            balance = False  # the landing legs carry the body until it is lifted off them
            for i in range(1, n + 1):
                s, ds, dds = min_jerk(i / n)
                ff = min(1.0, i * dt / ramp)
                if not balance and self._last_clearance > c.liftoff_clearance_m:
                    balance = True
                    ctrl.reset_integrators()  # ∫q from lift-off (see stand.py)
                    ctx.log.info("stand: off the landing legs at t=%.3f s", self.state.t_s)
                why = tick(
                    "rise",
                    x_seat + span * s,
                    span * ds / c.rise_s,
                    span * dds / c.rise_s**2,
                    ff=ff,
                    balance=balance,
                    integrate=balance,
                )
                if why:
                    break
        # ---- hold ---------------------------------------------------------------------
        if not why:
            ctrl.int_slide = 0.0  # the slide integrator runs in hold only; ∫q carries on
            for _ in range(max(1, round(c.hold_s / dt))):
                why = tick("hold", x0, 0.0, 0.0, integrate=True)
                if why:
                    break
        # ---- sit ----------------------------------------------------------------------
        x_seat = x_seat_
        if not why:
            n = max(1, round(c.sit_s / dt))
            span = x_seat - x0
            balance = True
            for i in range(1, n + 1):
                s, ds, dds = min_jerk(i / n)
                if balance and self._last_clearance < c.seated_clearance_m:
                    balance = False  # the landing legs take the body
                why = tick(
                    "sit",
                    x0 + span * s,
                    span * ds / c.sit_s,
                    span * dds / c.sit_s**2,
                    balance=balance,
                )
                if why:
                    break
        if not why:
            n = max(1, round(c.release_s / dt))
            for i in range(1, n + 1):
                why = tick("release", x_seat, 0.0, 0.0, ff=1.0 - i / n, balance=False)
                if why:
                    break
        self.limp()

        summary = self._summary(x0)
        if why:
            ctx.echo(f"stand: fell ({why})")
            return TrialOutcome("fell", why, summary)
        if self._falls.reason:
            ctx.echo(f"stand: fell ({self._falls.reason})")
            return TrialOutcome("fell", self._falls.reason, summary)
        ctx.echo(
            f"stand: held {c.hold_s} s at {x0:.3f} m: slide error max "
            f"{summary['hold_slide_err_max_m'] * 1e3:.2f} mm, body tilt max "
            f"{summary['hold_body_tilt_max_rad']:.4f} rad (estimates); seated again"
        )
        return TrialOutcome("completed", "", summary)

    # ---- checks ------------------------------------------------------------------------
    _last_clearance = math.inf

    def _landing_clearance(self, st, h: float) -> float:
        """Estimated height of the lowest landing-leg foot over the floor."""
        r, p = float(st.body_roll_rad), float(st.body_pitch_rad)
        cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
        pts = self._ll_pts
        # z-row of Ry(p) Rx(r): (-sp, cp sr, cp cr)
        z = -sp * pts[:, 0] + cp * sr * pts[:, 1] + cp * cr * pts[:, 2]
        self._last_clearance = h + float(z.min())
        return self._last_clearance

    def _fall_reason(self, phase: str, x_ref: float, clear: float) -> str:
        c, st, ctrl = self.cfg, self.state, self.ctrl
        tilt = math.hypot(st.body_roll_rad, st.body_pitch_rad)
        if tilt > c.max_body_tilt_rad:
            return f"body tilt {tilt:.3f} rad > {c.max_body_tilt_rad} rad (estimate) in {phase}"
        leg = math.hypot(ctrl.leg_roll, ctrl.leg_pitch)
        if leg > c.max_leg_tilt_rad:
            return f"leg tilt {leg:.3f} rad > {c.max_leg_tilt_rad} rad (estimate) in {phase}"
        if phase == "hold":
            if clear < c.min_landing_clearance_m:
                return (
                    f"landing legs at the floor (estimated clearance {clear * 1e3:.1f} mm) "
                    f"in {phase}"
                )
            self._hold_est.append((float(st.q[2]) - x_ref, tilt))
            tr = self._last_truth
            if tr is not None:  # simulation: for the summary and the final status only
                self._hold_true.append((float(tr.q[2]) - x_ref, true_body_tilt_rad(tr)))
                self._falls.check(tr, st.t_s, phase, max_body_tilt_rad=c.max_body_tilt_rad)
        return ""

    _last_truth: SimTruth | None = None  # the last logged tick's (simulation only)

    def _log(self, reading, *args):
        self._last_truth = reading.truth
        self._last_acc = reading.imu_acc_mps2
        super()._log(reading, *args)

    def _summary(self, x0: float) -> dict:
        out = {"slide_target_m": x0}
        for key, rows in (("", self._hold_est), ("_true", self._hold_true)):
            a = np.abs(np.array(rows)) if rows else np.full((1, 2), np.nan)
            out[f"hold_slide_err_max{key}_m"] = float(np.max(a[:, 0]))
            out[f"hold_slide_err_rms{key}_m"] = float(np.sqrt(np.mean(a[:, 0] ** 2)))
            out[f"hold_body_tilt_max{key}_rad"] = float(np.max(a[:, 1]))
            out[f"hold_body_tilt_rms{key}_rad"] = float(np.sqrt(np.mean(a[:, 1] ** 2)))
        return out
