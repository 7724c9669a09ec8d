"""``trial=high_jump`` and ``trial=continuous_hop``: the paper's two experiments (Sec. V).

Both run the hopping controller (:mod:`ramiel_lab.control.hopping`, gains in
``conf/controller/hop/``) in the shared closed loop (:class:`ClosedLoopTrial`: EKF +
Madgwick estimate → τ → tension QP → command → tick → log), from seated on the landing
legs back to seated.

* ``high_jump``: one jump of ``trial.commanded_height`` (CoG jump height, m), land, sit.
  A height beyond the physics bound (:func:`ramiel_lab.control.hopping.physics_bound`,
  computed from the robot parameters: the motors' torque–speed limit, the wire force
  limit over the stroke, the spools' inertia) is refused before anything moves
  (``trial.beyond_bound=refuse``, status ``aborted``) or saturated to the bound
  (``beyond_bound=saturate``), with the reason in ``status_reason``.
* ``continuous_hop``: ``trial.hops`` hops (lift-offs) in place at ``trial.hop_height_m``,
  then land and sit. ``trial.until_failure=true``: the controller's early-warning detector
  (estimates only) may end the hopping sooner, when it sees a failing hop coming — then it
  lands and sits too (status ``fell``: the series failed), limp only if a hard limit is
  crossed. docs/hopping.md 'Until failure'.

Summary columns ``end_reason`` (:data:`END_REASONS`: what ended the trial, the first cause)
and ``end_state`` (:data:`END_STATES`: seated, not seated, limp) let a series table count
how trials ended; the trial sets them whenever it ends itself (not on a fault or Ctrl-C).

Status: ``completed`` (seated again); ``fell`` (estimated body tilt beyond
``trial.tilt_limit_rad`` or a joint at its range — these make the robot go limp — or not
seated at the end); ``aborted`` (refused, time limit, Ctrl-C); ``fault`` (the backend
reported one, e.g. an unstable simulation, or the loop's detector found a snapped wire
from the encoders, :class:`ramiel_lab.sensing.SnapDetector`). Only the estimates decide
what the robot does. Where the backend has simulator truth, the body on the ground (gimbal below
``trial.fall_height_m``) or touching the ground while hopping is only recorded (first
time and reason) and, after the trial has ended normally, makes the status ``fell`` with
the reason prefixed ``truth:``.

Events and metrics come from the logged time series through :mod:`ramiel_lab.events`
(``summarize_events``, also used for a trial stopped from outside and to recover a killed
one, so every ending keeps the events of the hops done): in simulation from the
foot-contact truth, and always from the controller's phase detector (``hop_count_detector``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ramiel_lab import events as ev
from ramiel_lab import validation as v
from ramiel_lab.backend import SimTruth
from ramiel_lab.control.hopping import LOG_COLUMNS, HopController, physics_bound
from ramiel_lab.control.loop import ClosedLoopTrial
from ramiel_lab.errors import ConfigError
from ramiel_lab.estimation import tilt_rad
from ramiel_lab.estimation.phase import FOOT_HEIGHT_COLUMN, FootHeight, refine_events
from ramiel_lab.schemas import TrialConfig, as_dataclass
from ramiel_lab.trial import TrialOutcome, TrialTimeout

from .falls import TruthFalls


@dataclass
class HopTrialConfig(TrialConfig):
    max_duration_s: float = 30.0
    tilt_limit_rad: float = 0.6  # |body tilt| (estimate) beyond this = fell
    joint_margin_rad: float = 0.02  # gimbal within this of its range = joint range exceeded
    fall_height_m: float = 0.22  # sim truth (final status only): gimbal below this = body down
    seated_tilt_rad: float = 0.2  # seated at the end: level within this …
    seated_height_tol_m: float = 0.06  # … and (sim truth) gimbal height near the seated one
    # landed with the leg splayed (the foot out to the side holds the slide above the
    # controller's seated slide, so it never reaches ``sit``): seated once the body is
    # level, still and back at its start-up height (T265) for this long — the trial ends
    splayed_seated_s: float = 0.5
    # a push on the body while hopping (simulation backends with set_external_wrench)
    push_force_n: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    push_at_hop: int = 2  # starts at this lift-off …
    push_duration_s: float = 0.1  # … and lasts this long


@dataclass
class HighJumpConfig(HopTrialConfig):
    name: str = "high_jump"
    commanded_height: float = 1.0  # CoG jump height [m]
    beyond_bound: str = "refuse"  # refuse | saturate a height beyond the physics bound
    bound_margin: float = 1.0  # allowed: commanded ≤ margin × bound


@dataclass
class ContinuousHopConfig(HopTrialConfig):
    name: str = "continuous_hop"
    hops: int = 7
    hop_height_m: float = 0.4  # CoG jump height of each hop [m]
    # hop until the controller's early-warning detector sees a failing hop coming (then
    # land and sit) or the planned count; false: today's behaviour (docs/hopping.md)
    until_failure: bool = False


#: ``end_reason`` (summary column): why the trial ended (docs/hopping.md, 'How it ended')
END_REASONS = ("planned_hops", "horizontal_speed", "joint_range", "tilt", "body_on_ground",
               "not_seated", "time_limit", "refused")
#: ``end_state``: how the robot was left
END_STATES = ("seated", "not_seated", "limp")


_NAN = float("nan")
_NAN3 = (_NAN, _NAN, _NAN)
_MEM_COG = ("cog_x", "cog_y", "cog_z", "cog_true_x", "cog_true_y", "cog_true_z")
_MEM_KEYS = ("t", "phase", "foot_contact", *_MEM_COG, FOOT_HEIGHT_COLUMN)
_STATIC_COLUMNS = {**LOG_COLUMNS, "commanded_cog_height_m": float("nan"),
                   FOOT_HEIGHT_COLUMN: float("nan")}


def _command_per_cog_rise(ctx: Any) -> float:
    """A commanded height per metre of the CoG rise it asks for: 1 when the controller
    makes up the leg's pick-up (the command is the CoG's rise); (M/m_B)² when it does not
    (``controller.hop.leg_pickup_compensation=false``, ``controller/hop=paper``: the command
    sets the slide's take-off speed √(2gh), and the CoG then rises (m_B/M)² h), so that the
    physics bound (a CoG rise) refuses what the drives cannot make in either reading."""
    if ctx.cfg.controller.hop.leg_pickup_compensation:
        return 1.0
    return (ctx.robot.total_mass_kg / float(ctx.robot.cfg.body.mass_kg)) ** 2


def _bound_as_command(ctx: Any, b: Any) -> str:
    """The bound in the command's units, for a refusal's message, when they differ."""
    k = _command_per_cog_rise(ctx)
    if k == 1.0:
        return ""
    return (f"; {b.bound_m:.2f} m of CoG rise = a command of {k * b.bound_m:.2f} m without "
            "the leg's pick-up (controller.hop.leg_pickup_compensation=false)")


class _HopTrial(ClosedLoopTrial):
    extra_columns = _STATIC_COLUMNS
    _last_truth: SimTruth | None = None  # the last logged tick's (simulation only)
    _t265_z = float("nan")  # the last logged tick's T265 height (odometry frame)
    _splayed = ""  # the splayed-leg seated ending's reason ('' otherwise)
    _mem_rows: list[tuple[Any, ...]] | None = None  # _log's in-memory copy (_MEM_KEYS)
    _foot_height: FootHeight | None = None

    supports_viewer = True
    #: :meth:`summarize_events` takes numpy columns (the runner's partial summary reads
    #: them so, without pandas); DataFrames too (recover, analysis)
    summarizes_columns = True

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        super().check_config(cfg)
        t = "trial"
        v.number(cfg, f"{t}.tilt_limit_rad", gt=0, le=(math.pi / 2, "pi/2"))
        q_lo, q_hi = v.joint_range(cfg)
        half = min(q_hi[0] - q_lo[0], q_hi[1] - q_lo[1]) / 2
        v.number(cfg, f"{t}.joint_margin_rad", ge=0, lt=(half, "half the roll/pitch range"))
        v.number(cfg, f"{t}.fall_height_m", ge=0)
        v.number(cfg, f"{t}.seated_tilt_rad", gt=0, le=(math.pi / 2, "pi/2"))
        v.number(cfg, f"{t}.seated_height_tol_m", gt=0)
        v.number(cfg, f"{t}.splayed_seated_s", gt=0)
        v.numbers(cfg, f"{t}.push_force_n", 3, what="x, y, z")
        v.number(cfg, f"{t}.push_at_hop", ge=0, integer=True)
        v.number(cfg, f"{t}.push_duration_s", ge=0)

    def _maybe_viewer(self) -> None:
        """``viewer=true``: open the backend's viewer (MuJoCo's passive viewer); a clear
        one-line ConfigError where there is no display or the backend has no viewer."""
        if not bool(self.ctx.cfg.get("viewer", False)):
            return
        opener = getattr(self.ctx.backend, "open_viewer", None)
        if opener is None:
            raise ConfigError(f"viewer=true: backend {self.ctx.backend.name!r} has no viewer")
        opener()

    # ---- the loop ------------------------------------------------------------------
    def _run_hops(self, height_m: float, hops: int, commanded_m: float, *,
                  until_failure: bool = False) -> TrialOutcome:
        ctx = self.ctx
        c = as_dataclass(self.cfg, self.config_schema)  # read every tick: DictConfig costs µs
        robot = ctx.robot
        self.extra_columns = {**_STATIC_COLUMNS, "commanded_cog_height_m": float(commanded_m)}
        state = self.start()
        ctrl = HopController(ctx.cfg.controller.hop, robot, ctx.kin, ctx.dt_s,
                             height_m=height_m, hops=hops, until_failure=until_failure)
        self.ctrl = ctrl
        be = ctx.backend
        can_push = hasattr(be, "set_external_wrench") and any(float(f) for f in c.push_force_n)
        push_t0 = None
        t0 = state.t_s
        q_lo = robot.q_min[:2] + float(c.joint_margin_rad)
        q_hi = robot.q_max[:2] - float(c.joint_margin_rad)
        (q_lo0, q_lo1), (q_hi0, q_hi1) = q_lo.tolist(), q_hi.tolist()  # floats: every tick
        seated_z = float(robot.cfg.seated_height_m)
        falls = TruthFalls()  # first truth-based fall (simulation), for the final status
        seated_x = float(robot.cfg.seated_slide_m) + float(ctrl.g.seated_slide_tol_m)
        still_mps = float(ctrl.g.seated_speed_mps)
        splayed_since: float | None = None
        self._splayed = ""
        while not ctrl.done:
            cmd = ctrl.step(state)
            try:
                state = self.apply(cmd.tau, cmd.phase, touchdown=cmd.touchdown,
                                   tension_extra_n=cmd.tension_extra_n, extra=cmd.log)
            except TrialTimeout as e:  # TrialContext.tick's limit (it counts the pretension)
                self.ctx.stopping = True  # the zero-current stop tick is applied and logged
                self.limp("stopped")
                return self._finish("aborted", str(e), "time_limit", "limp")
            t = state.t_s
            # ---- disturbance (simulation only) ----
            if can_push:
                if push_t0 is None and ctrl.hops >= int(c.push_at_hop):
                    push_t0 = t
                    be.set_external_wrench(force_n=list(c.push_force_n))
                elif push_t0 is not None and push_t0 >= 0 and t - push_t0 > c.push_duration_s:
                    be.clear_external_wrench()
                    push_t0 = -1.0
            # ---- fell? (estimates decide; sim truth is only recorded) ----
            tilt = tilt_rad(state.quat)
            reason = None
            if tilt > c.tilt_limit_rad:
                reason = f"body tilt {tilt:.2f} rad > trial.tilt_limit_rad={c.tilt_limit_rad}"
                kind = "tilt"
            elif ((r_est := float(state.q[0])) < q_lo0 or r_est > q_hi0
                  or (p_est := float(state.q[1])) < q_lo1 or p_est > q_hi1):
                reason = (f"joint range exceeded: roll {state.q[0]:+.2f}, pitch "
                          f"{state.q[1]:+.2f} rad (range ±{robot.q_max[0]:.2f})")
                kind = "joint_range"
            # simulator truth: recorded (first time, reason) for the final status only; it
            # never changes the commands. A floor contact counts while hopping, near the
            # seated height (higher up the contact flag is the leg pipe of a hard landing)
            hopping = cmd.phase in ("stance", "flight") and ctrl.hops > 0
            contact_below = seated_z + c.seated_height_tol_m if hopping else -math.inf
            if falls.check(self._last_truth, t, cmd.phase, min_body_height_m=c.fall_height_m,
                           contact_below_m=contact_below):
                ctx.log.info("hop: %s", falls.reason)
            if reason:  # a hard limit: limp at once (after an early warning too)
                self.limp("fell")
                reason = f"{reason} at t={t:.2f} s (mode {cmd.phase})"
                if ctrl.end_cause is not None:
                    return self._finish("fell", f"{self._stopped(ctrl)}; then {reason}, limp",
                                        ctrl.end_cause, "limp")
                return self._finish("fell", reason, kind, "limp")
            # ---- landed with the leg splayed? (estimates and the T265 only) ----
            # The controller waits for its seated slide; a foot planted out to the side
            # holds the slide above it while the body already sits level on its landing
            # legs (the T265 back at its start-up height), and its landing push would
            # creep the leg to its joint range. Seated: end the trial here.
            if (cmd.phase == "land" and float(state.q[2]) > seated_x
                    and abs(float(state.qd[2])) < still_mps and tilt < c.seated_tilt_rad
                    and abs(self._t265_z) < c.seated_height_tol_m):
                splayed_since = t if splayed_since is None else splayed_since
                if t - splayed_since >= c.splayed_seated_s - 1e-9:
                    self._splayed = (
                        f"seated with the leg splayed at t={t:.2f} s: slide {state.q[2]:.3f} m "
                        f"> the seated {seated_x:.3f} m, roll {state.q[0]:+.2f}, pitch "
                        f"{state.q[1]:+.2f} rad, body level and at its start-up height "
                        f"for trial.splayed_seated_s={c.splayed_seated_s} s")
                    ctx.log.info("hop: %s", self._splayed)
                    break
            else:
                splayed_since = None
            if t - t0 > c.max_duration_s:
                self.limp("timeout")
                return self._finish("aborted", f"time limit trial.max_duration_s="
                                    f"{c.max_duration_s} s reached (mode {ctrl.mode})",
                                    "time_limit", "limp")
        # ---- seated at the end? ----
        tilt = tilt_rad(state.quat)
        tr = self._last_truth
        self.limp("done")
        not_seated = ""
        if tilt > c.seated_tilt_rad:
            not_seated = f"not seated at the end: body tilt {tilt:.2f} rad"
        elif tr is not None and abs(tr.body_pos_m[2] - seated_z) > c.seated_height_tol_m:
            not_seated = (f"truth: not seated at the end: gimbal at "
                          f"{tr.body_pos_m[2]:.3f} m (seated {seated_z:.3f} m)")
        end_state = "not_seated" if not_seated else "seated"
        if ctrl.end_cause is not None:  # until_failure: the detector ended the hopping
            how = not_seated or falls.reason or "landed and sat"
            if self._splayed and not not_seated:
                how = f"{how} ({self._splayed})"
            if not not_seated and falls.reason:
                how = f"landed and sat, but {falls.reason}"
            return self._finish("fell", f"{self._stopped(ctrl)}; {how}", ctrl.end_cause,
                                end_state)
        if not_seated.startswith("not seated"):  # (the estimate's verdict comes first)
            return self._finish("fell", not_seated, "not_seated", end_state)
        if falls.reason:
            return self._finish("fell", falls.reason, "body_on_ground", end_state)
        if not_seated:
            return self._finish("fell", not_seated, "not_seated", end_state)
        return self._finish("completed", self._splayed, "planned_hops", end_state)

    @staticmethod
    def _stopped(ctrl: HopController) -> str:
        return (f"hopping stopped after {ctrl.hops} lift-off(s): {ctrl.end_detail} at "
                f"t={ctrl.end_t:.2f} s (until_failure)")

    def _log(self, reading, applied, phase, f, tau, sol, state, extra) -> None:
        tr = self._last_truth = reading.truth
        self._t265_z = float(reading.body_pos_m[2])  # odometry frame: 0 = the start-up height
        # the CoG the robot measures (T265 + joint estimate; NaN before the estimator
        # runs), and the truth's beside it; the foot's height as the robot measures it
        # (the event detector's signal)
        foot = _NAN
        if state is not None:
            cog = np.asarray(state.cog_m, float).tolist()
            fh = self._foot_height
            if fh is None:
                fh = self._foot_height = FootHeight(self.ctx.robot)
            foot = fh(cog[2], state.q, reading.body_quat)
        else:
            cog = _NAN3
        # what summarize() needs, kept in memory (the recorder streams to disk): one tuple
        # a tick (_MEM_KEYS), turned into columns once at the end (issue 15: this runs
        # every tick; ten list appends and a fresh dict of lists each time cost more)
        rows = self._mem_rows
        if rows is None:
            rows = self._mem_rows = []
        if tr is not None:
            rows.append((float(reading.t_s), phase, bool(tr.foot_contact), *cog,
                         *np.asarray(tr.cog_m, float).tolist(), foot))
            extra = {**extra, FOOT_HEIGHT_COLUMN: foot,
                     "body_z_true": float(tr.body_pos_m[2])}  # the true gimbal-centre height
        else:
            rows.append((float(reading.t_s), phase, None, *cog, *_NAN3, foot))
            extra = {**extra, FOOT_HEIGHT_COLUMN: foot}
        super()._log(reading, applied, phase, f, tau, sol, state, extra)

    def _finish(self, status: str, reason: str, end_reason: str,
                end_state: str) -> TrialOutcome:
        ts = self._timeseries()
        summary, events = summarize_hops(ts)
        summary.update(self._extra_summary())
        summary.update(end_reason=end_reason, end_state=end_state)
        # the take-off as the T265 itself reads it (its odometry frame starts at the seated
        # gimbal: the paper's "offset" of the T265's CoG heights, Sec. V-A)
        off = float(self.ctx.cfg.estimator.get("t265_origin_height_m", 0.0))
        take = summary.get("takeoff_cog_height_m")
        summary.update(t265_origin_height_m=off,
                       takeoff_cog_height_t265_m=None if take is None else take - off)
        prefix = getattr(self, "_reason_prefix", "")
        if prefix:
            reason = f"{prefix}; {reason}" if reason else prefix
        return TrialOutcome(status, reason, summary, events)

    def _extra_summary(self) -> dict[str, Any]:
        return {}

    def _timeseries(self) -> dict[str, np.ndarray]:
        """The in-memory copy as columns (numpy arrays; what ``pd.DataFrame`` of the same
        lists holds: a run imports no pandas, issue 15)."""
        rows = self._mem_rows
        mem: dict[str, Any] = dict(zip(_MEM_KEYS, map(list, zip(*rows, strict=True)),
                                       strict=True)) if rows else {}
        if mem and all(x is None for x in mem["foot_contact"]):
            del mem["foot_contact"]  # hardware: no truth
            for k in _MEM_COG[3:]:
                del mem[k]
        ts = {k: np.asarray(x, dtype=object if k == "phase" or any(v is None for v in x)
                            else None) for k, x in mem.items()}
        n = len(rows) if rows else 0
        ts["commanded_cog_height_m"] = np.full(
            n, self.extra_columns.get("commanded_cog_height_m", float("nan")), float)
        return ts

    @classmethod
    def summarize(cls, timeseries: Any, provenance: Mapping[str, Any]) -> dict[str, Any]:
        return summarize_hops(timeseries)[0]

    @classmethod
    def summarize_events(cls, timeseries: Any,
                         provenance: Mapping[str, Any]) -> tuple[dict[str, Any], Any]:
        """:meth:`summarize` and the events its metrics come from (one detection), for the
        endings the trial does not summarise itself: Ctrl-C/SIGTERM, time limit, fault,
        crash (the runner) and kill -9 (``ramiel-lab recover``)."""
        return summarize_hops(timeseries)


#: controller phases in which a foot leaving the ground is a hop (the controller pushed
#: off); in ``land``/``sit`` (after the last touchdown, the body sinking onto or sitting on
#: its landing legs) it is not: a robot tipping over on its landing legs lifts its foot
HOPPING_PHASES = ("push", "stance", "flight")


def hopping_liftoffs(ts: ev.Table, events: Any) -> Any:
    """``events`` without the foot lift-offs that happen while the controller is not
    hopping (phase at the lift-off sample not in :data:`HOPPING_PHASES`), renumbered.

    Without it a trial with ``trial.hops=8`` reported ``hop_count`` 9: after the last
    landing (``land``) a robot that tips over on its landing legs lifts the foot for
    > ``min_flight_s`` and its true CoG rises > ``min_jump_m`` (2 cm measured) as it
    rolls over a landing leg, which the contact-truth event detection counted as a hop."""
    if "phase" not in ts or ev.n_rows(events) == 0:
        return events
    t = ev.column(ts, "t")
    phase = ev.phases(ts)
    idx = np.clip(np.searchsorted(t, ev.column(events, "liftoff_t")), 0, len(t) - 1)
    keep = np.isin(phase[idx], HOPPING_PHASES)
    if keep.all():
        return events
    if isinstance(events, Mapping):  # a run's columns
        out = {c: np.asarray(x)[keep] for c, x in events.items()}
    else:
        out = events[keep].reset_index(drop=True)
    out["hop"] = np.arange(1, int(keep.sum()) + 1, dtype="int64")
    return out


def summarize_hops(ts: ev.Table) -> tuple[dict[str, Any], Any]:
    """Summary fields and the events table from a (possibly partial) time series.

    Every backend the same (what the robot measures): the hops are the controller's phase
    detector's (its flights; a flight whose sensed CoG rises < 1 cm is none), their
    instants moved to where the measured foot height leaves / regains the ground
    (:func:`ramiel_lab.estimation.phase.refine_events`), their heights from the robot's
    own CoG (``cog_*``: T265 pose + joint estimate). In simulation the truth's hops sit
    beside them, timed by the simulator's foot contact and measured with the true CoG
    (``liftoff_t_true``, ``touchdown_t_true``, ``…_true_m``; summary ``hop_count_true``,
    ``drift_true_m``), and the summary reports the difference: ``liftoff_error_ms`` and
    ``touchdown_error_ms`` (mean of the robot's instant − the contact's; ``…_max_ms`` the
    largest absolute one).

    ``ts``: a DataFrame (events as a DataFrame) or a column mapping (a run's in-memory
    copy, :meth:`_HopTrial._timeseries`: events as numpy columns, no pandas)."""
    has_truth = "foot_contact" in ts and _any_known(ts["foot_contact"])
    det = ev.detect_hops(ts, "detector")
    events = ev.heights_from(ts, refine_events(ts, det), "cog")
    if has_truth:
        cog_t = "cog_true" if "cog_true_z" in ts else "cog"
        true_ev = hopping_liftoffs(ts, ev.detect_hops(ts, "contact", cog=cog_t))
        events = ev.with_truth_events(events, true_ev)
    out = ev.hop_summary(events)
    out["event_source"] = "detector"
    out["hop_count_detector"] = ev.n_rows(det)
    if has_truth:
        out["hop_count_true"] = out["hop_count_contact"] = ev.n_rows(true_ev)
        err = ev.compare_events(true_ev, events)
        out["liftoff_error_ms"] = err["liftoff_lag_ms"]
        out["touchdown_error_ms"] = err["touchdown_lag_ms"]
        out["liftoff_error_max_ms"] = err["liftoff_lag_max_ms"]
        out["touchdown_error_max_ms"] = err["touchdown_lag_max_ms"]
        raw = ev.compare_events(true_ev, det)  # the controller's own phase, unrefined
        out["detector_liftoff_lag_ms"] = raw["liftoff_lag_ms"]
        out["detector_touchdown_lag_ms"] = raw["touchdown_lag_ms"]
    cmd = ev.column(ts, "commanded_cog_height_m") if "commanded_cog_height_m" in ts \
        else np.zeros(0)
    cmd = cmd[~np.isnan(cmd)]
    out["commanded_cog_height_m"] = float(cmd[-1]) if len(cmd) else None
    out["drift_m"] = ev.drift_m(ts)
    if has_truth and "cog_true_x" in ts:
        out["drift_true_m"] = ev.drift_m(ts, cog="cog_true")
    return out, events


def _any_known(x: Any) -> bool:
    """A column has a value that is not missing (None/NaN/NA), as ``notna().any()``."""
    if hasattr(x, "notna"):
        return bool(x.notna().any())
    a = np.asarray(x)
    if a.dtype != object:
        return bool((~np.isnan(a)).any()) if a.dtype.kind == "f" else len(a) > 0
    return any(v is not None and v == v for v in a.tolist())


class HighJumpTrial(_HopTrial):
    name = "high_jump"
    config_schema = HighJumpConfig

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        super().check_config(cfg)
        v.number(cfg, "trial.commanded_height", gt=0, unit="m")
        v.choice(cfg, "trial.beyond_bound", ("refuse", "saturate"))
        v.number(cfg, "trial.bound_margin", gt=0, unit="")

    def run(self) -> TrialOutcome:
        c, ctx = self.cfg, self.ctx
        self._maybe_viewer()
        gains = ctx.cfg.controller.hop
        h = float(c.commanded_height)
        x_lo = float(gains.x0_m) - float(gains.phase_threshold_m)
        b = physics_bound(ctx.robot, ctx.kin, x_start_m=float(ctx.robot.cfg.seated_slide_m),
                          x_lo_m=x_lo, f_min_n=float(ctx.cfg.controller.qp.f_min_n))
        self.bound = b
        # h itself: checked by check_config; the bound is a CoG rise, the command one
        # only with the leg's pick-up made up (_command_per_cog_rise)
        limit = float(c.bound_margin) * b.bound_m * _command_per_cog_rise(ctx)
        target = h
        if h > limit:
            msg = (f"commanded CoG jump height {h:.2f} m is beyond what the motors can make: "
                   f"physics bound {b.bound_m:.2f} m ({b.how}){_bound_as_command(ctx, b)}")
            if c.beyond_bound == "saturate":
                target = limit
                self._reason_prefix = f"saturated to {limit:.2f} m: {msg}"
                ctx.echo(f"high_jump: {self._reason_prefix}")
            else:
                ctx.echo(f"high_jump: refused: {msg}")
                return TrialOutcome("aborted", f"refused: {msg}; use a height ≤ {limit:.2f} m "
                                    "or trial.beyond_bound=saturate",
                                    self._extra_summary() | {"commanded_cog_height_m": h,
                                                             "hop_count": 0,
                                                             "end_reason": "refused"},
                                    refused=True)
        ctx.echo(f"high_jump: commanded CoG jump {h:.2f} m (physics bound {b.bound_m:.2f} m)")
        return self._run_hops(target, 1, h)

    def _extra_summary(self) -> dict[str, Any]:
        b = getattr(self, "bound", None)
        if b is None:
            return {}
        return {"physics_bound_m": b.bound_m, "motor_speed_bound_m": b.motor_speed_bound_m,
                "stroke_force_bound_m": b.stroke_force_bound_m}


class ContinuousHopTrial(_HopTrial):
    name = "continuous_hop"
    config_schema = ContinuousHopConfig

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        super().check_config(cfg)
        v.number(cfg, "trial.hops", ge=1, integer=True)
        v.number(cfg, "trial.hop_height_m", gt=0)

    def run(self) -> TrialOutcome:
        c, ctx = self.cfg, self.ctx
        self._maybe_viewer()
        gains = ctx.cfg.controller.hop
        h = float(c.hop_height_m)
        b = physics_bound(ctx.robot, ctx.kin, x_start_m=float(ctx.robot.cfg.seated_slide_m),
                          x_lo_m=float(gains.x0_m) - float(gains.phase_threshold_m),
                          f_min_n=float(ctx.cfg.controller.qp.f_min_n))
        limit = b.bound_m * _command_per_cog_rise(ctx)
        if h > limit:  # as high_jump refuses it: the drives would saturate (and, in
            # simulation, the wires snapped at 5 m asked for)
            msg = (f"hop height {h:.2f} m is beyond what the motors can make: physics bound "
                   f"{b.bound_m:.2f} m ({b.how}){_bound_as_command(ctx, b)}")
            ctx.echo(f"continuous_hop: refused: {msg}")
            return TrialOutcome("aborted", f"refused: {msg}; use trial.hop_height_m ≤ "
                                f"{limit:.2f}", {"commanded_cog_height_m": h,
                                                     "hop_count": 0, "end_reason": "refused"},
                                refused=True)
        until = bool(c.until_failure)
        self.ctx.echo(f"continuous_hop: {c.hops} hops of {c.hop_height_m:.2f} m"
                      + (", until failure" if until else ""))
        return self._run_hops(float(c.hop_height_m), int(c.hops), float(c.hop_height_m),
                              until_failure=until)
