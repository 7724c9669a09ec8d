"""The hopping controller (paper Sec. IV; DESIGN.md §2): one implementation, every backend.

It reads only :class:`ramiel_lab.control.pipeline.RobotState` (EKF joint estimate,
Madgwick attitude, gyro, T265-like body velocity, calibrated wire lengths/speeds) and
returns the joint forces τ = (roll torque, pitch torque, slide force), the phase name
that goes into the log, the touchdown flag for the EKF and a per-wire extra tension.
It never sees simulator truth (contacts, true state).

Phases (the ``phase`` column of the time series):

``align``   seated start: the gimbal PD turns the leg vertical (world) with the foot
            almost unloaded, so that the push goes straight up (``align_time_s``).
``push``    seated start: a constant slide force ``push_force_n`` for ``push_time_s``.
``stance``  foot on the ground. Roll/pitch: PD that keeps the *body* level
            (τ = kp·θ_body + kd·ω_body on the gimbal). Slide: feed-forward F_F plus the
            energy-shaping feedback F_B = k_E (E_des − E(x, ẋ)) ẋ (below).
``flight``  foot in the air. Slide: PD holding x₀. Roll/pitch: PD of the gimbal to the
            angles that put the foot at p₀ = k·v_H (+ a small position loop, below)
            relative to the gimbal centre, v_H the T265 horizontal body velocity.
``land``    after the last hop: a large D gain along the slide, F = −D (ẋ + v_sink)
            (≥ ``land_min_force_n``, body level), decelerates the body and lets it sink
            at v_sink back onto its landing legs.
``sit``     seated again (slide near the seated position, at rest): held for
            ``sit_time_s``, then the trial ends (limp).

Phase detection is the paper's: from the *estimated* slide x̂ against x₀ and a threshold.
Flight when x̂ > x₀ − ``phase_threshold_m`` (the leg extended to within the threshold of
x₀, or beyond: right after take-off the leg overshoots x₀ while it is stopped); stance
again when x̂ < x₀ − ``touchdown_threshold_m`` (the held leg is pushed in by the ground;
a smaller threshold than the lift-off one: the flight PD brakes the body until touchdown
is declared, which would waste hop energy). Two guards stop flicker: a stance counts as
lift-off only while the leg extends at ẋ > ``liftoff_min_speed_mps`` and not within
``min_stance_s`` of its start, and after a lift-off a touchdown is not accepted for
``min_flight_s``. The first tick after each flight (stance or land) is passed to the EKF as
``touchdown=True`` (it weights the retracting wires down, DESIGN.md §2).

Energy shaping (paper eq. (3), written for x = slide extension). Along the slide, with
the foot on the ground, the body obeys m_eff ẍ = F − m_B g, m_eff = m_B + the spool
inertia the slide drags (robot armature × Σ J_is², from the kinematics at the slide
estimate). With the constant F_F alone the energy

    E(x, ẋ) = ½ m_eff ẋ² − (F_F − m_B g)(x − x_lo)

is conserved; x_lo = x₀ − threshold is where stance ends, so E is the kinetic energy the
body will have at lift-off. F_B = k_E (E_des − E) ẋ makes dE/dt = k_E (E_des − E) ẋ² —
E converges to E_des = ½ m_eff ẋ_des² whenever the slide moves (the paper's form; its x is
the compression, hence its signs). ẋ_des comes from the target CoG hop height h:
the foot (leg mass m_L) still rests on the ground when the slide reaches x_lo and is
picked up afterwards by internal forces, so the CoG leaves with m_B ẋ cos α / M
(DESIGN.md §5 'Thrust'):

    ẋ_des = √(2 g h) · (M / m_B) / cos α,   α = leg tilt from the vertical (estimate).

(``leg_pickup_compensation=false``: without the M / m_B, ẋ_des = √(2 g h) / cos α — our
reading of the paper's "from the target hopping height" (eq. (3) gives E_des only); the CoG
then rises at most (m_B / M)² h. ``controller/hop=paper``.)

Hop-to-hop energy adaptation (``energy_adapt_gain``, :meth:`HopController._adapt_energy`):
the stance target is E_des + δ; at each lift-off δ grows by gain × the shortfall of the
estimated lift-off energy against a reference (E_des after the first lift-off, the first
hop's own lift-off energy after later ones), outside a deadband. It makes up, hop by hop,
the losses the energy law does not know (under ``plant=lab``: wire friction makes the force
at the leg lower than commanded), so the hop height holds; the first stance is unchanged.

Take-off and the end stop: once flight is declared the slide PD (kd_slide) stops the leg
relative to the body; with the leg's and spools' inertia that takes ≈ 0.1 m at the
retraction force limit, so x₀ + overshoot must stay below the stroke end (the robot's
``robot.gimbal.slide_range_m`` upper limit, 0.8 m); an extra ``endstop_guard_m`` term brakes
harder when x̂ gets close to it. The seated slide (``land``/``sit``) is the robot's
``seated_slide_m`` (conf/robot), not a gain.

Wire-level speed tracking (DESIGN.md §5 'a spool can coast and snap a wire'): a wire
whose calibrated length exceeds its path g(x̂) by more than ``slack_deadband_m`` is slack
(the retracting wires while the leg compresses at touchdown: at f_min their spools
accelerate at only f_min/armature). Its motor gets the extra tension
``k_wire_ns_per_m · (w_des − w)`` (≥ 0, ≤ ``wire_extra_max_n``), w the winding speed,
w_des = −J_i q̇ (keep up with the path) + min(k_slack·slack, slack_close_max): the spool
follows its wire and closes the slack slowly, so the rope never snaps taut against a
spool that runs the wrong way or far too fast (788 N peaks at a 1 m landing without it).

Until failure (``until_failure=True``, ``trial.until_failure``): :meth:`HopController.failing_hop`
watches the estimates in stance and flight — the T265 horizontal speed in flight (what the
next stance must absorb) and in the start push's stance (before the first lift-off: the
speed it will leave with) above ``warn_speed_mps``, a gimbal joint within
``warn_joint_margin_rad`` of its range, the body tilt above ``warn_tilt_rad``, each held for
``warn_persist_s``. The first one (``end_cause``) ends the hopping: in flight the gimbal
target is clipped to the warning range and the touchdown becomes ``land``; in stance the
robot lands at once. Once nearly seated after such a landing, the slide is held at the
seated slide with at most ``land_min_force_n`` (a trailing leg pushed along the floor would
creep to its joint range). Without the flag none of this runs.

Position loop (DESIGN.md §5: without one the robot drifts 0.4–1.9 m): the controller
integrates the T265 velocity to a position estimate p̂ (what a T265 reports anyway), asks
for v_des = −k_pos (p̂ − p_start) (|v_des| ≤ v_des_max) and places the foot at
p₀ = k v_H + k_v (v_H − v_des) (Raibert's form).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..robot import RobotParams
from ..schemas import as_dataclass
from .schemas import HopGains

G = 9.81

__all__ = ["HopCommand", "HopController", "HopGains", "PhysicsBound", "physics_bound"]


def _clip(x: float, lo: float, hi: float) -> float:
    """``float(np.clip(x, lo, hi))`` for a scalar (np.clip on a scalar costs microseconds,
    and this runs several times a tick)."""
    return lo if x < lo else hi if x > hi else x


@dataclass
class HopCommand:
    tau: np.ndarray
    phase: str
    touchdown: bool
    tension_extra_n: np.ndarray | None
    log: dict


@dataclass
class PhysicsBound:
    """How high the motors could throw the CoG (see :func:`physics_bound`)."""

    motor_speed_bound_m: float  # the paper's way: take-off at the 50 A wire speed
    stroke_force_bound_m: float  # full drive (torque-speed curve) over the stroke, spool inertia
    takeoff_slide_speed_mps: float  # at x_lo, full drive from seated
    peak_wire_speed_mps: float
    bound_m: float  # min of the two
    how: str


def _slide_columns(kin: Any, slide_m: np.ndarray) -> np.ndarray:
    """J_is (n, 6): every wire's length rate per slide (< 0 for the lifting wires 0..2,
    > 0 for the retracting wires 3..5) at the slide values ``slide_m``, zero roll/pitch."""
    return np.array([kin.jacobian(np.array([0.0, 0.0, float(s)]))[:, 2] for s in slide_m])


def _spool_mass_on_slide(robot: RobotParams, kin: Any, slide_m: np.ndarray,
                         columns: np.ndarray | None = None) -> np.ndarray:
    """The spools' reflected inertia the slide drags [kg] at the slide values ``slide_m``,
    zero roll/pitch (for m_eff = m_B + this): the slide entry of
    :func:`~ramiel_lab.kinematics.reflected_spool_inertia`, a·Σ J_is², from the slide
    columns (``columns``: :func:`_slide_columns` of the same values, if already made)."""
    js = _slide_columns(kin, slide_m) if columns is None else columns
    return robot.spool_armature_kg * np.sum(js**2, axis=1)


def _interp_row(xs: list[float], cols: list[list[float]], x: float) -> list[float]:
    """Every column of a table at ``x``, linearly interpolated on the increasing grid
    ``xs`` and clamped at its ends (``np.interp``'s formula, for one scalar)."""
    if x <= xs[0]:
        return [c[0] for c in cols]
    if x >= xs[-1]:
        return [c[-1] for c in cols]
    j = bisect.bisect_right(xs, x) - 1
    dx = x - xs[j]
    h = xs[j + 1] - xs[j]
    return [(c[j + 1] - c[j]) / h * dx + c[j] for c in cols]


def physics_bound(robot: RobotParams, kin: Any, *, x_start_m: float, x_lo_m: float,
                  f_min_n: float = 5.0, dt_s: float = 1e-4) -> PhysicsBound:
    """The highest CoG jump the motors can make, from robot parameters only.

    1. *Motor speed* (the paper's 5.8 m): at 50 A a wire runs at most
       v_w = (V − R·I_max)/(Ke·N/r) (10.7 m/s). The paper takes v_w as the vertical
       take-off speed; with this geometry a lifting wire shortens |J_s| m per m of slide
       and the leg mass stays on the ground, so the CoG leaves at
       v = (m_B/M)·v_w/|J_s(x_lo)| — h = v²/2g.
    2. *Stroke and force*: integrate the slide from the seated slide ``x_start_m`` to
       lift-off ``x_lo_m`` with every lifting wire at its full drive force
       min(f_max, gear·(V − Ke ω)/R) at its own wire speed (torque–speed limit), the
       retracting wires at f_min, gravity, and the spools' reflected inertia
       (m_eff = m_B + armature·Σ J_is²): (m_eff ẍ = Σ f_i |J_is| − m_B g). Then
       h = ((m_B/M)·ẋ(x_lo))²/2g.
    The bound is the smaller of the two. Attitude torques, wire friction and the
    controller's margin all lower what is really reachable.
    """
    cfg = robot.cfg
    m_b = float(cfg.body.mass_kg)
    m_tot = robot.total_mass_kg
    gear = robot.wire_force_per_amp_n
    f_max = float(cfg.wire.max_tension_n)
    arm = robot.spool_armature_kg
    v_supply = float(cfg.motor.supply_voltage_v)
    r_ohm = float(cfg.motor.winding_resistance_ohm)
    ke = float(cfg.motor.back_emf_v_s_per_rad)
    rad_per_m = robot.motor_rad_per_wire_m
    i_max = float(cfg.motor.current_limit_a)
    v_wire_50a = (v_supply - r_ohm * i_max) / (ke * rad_per_m)
    grid = np.linspace(min(x_start_m, x_lo_m) - 0.01, x_lo_m + 0.01, 80)
    js = _slide_columns(kin, grid)
    m_spool = _spool_mass_on_slide(robot, kin, grid, js)
    jl, jr = js[:, :3], js[:, 3:]  # lifting, retracting wires
    j_lo = float(np.interp(x_lo_m, grid, np.abs(jl[:, 0])))
    v_motor = (m_b / m_tot) * v_wire_50a / max(j_lo, 1e-6)
    h_motor = v_motor**2 / (2 * G)
    # integrate the stroke with the torque-speed curve, in plain floats with one table
    # look-up a step (np.interp on scalars made this ~60 ms of every hop trial's start)
    cols = [jl[:, i].tolist() for i in range(3)] + [jr[:, i].tolist()
                                                    for i in range(jr.shape[1])]
    cols.append(m_spool.tolist())
    xs = grid.tolist()
    n_ret = jr.shape[1]
    k_emf = ke * rad_per_m
    x, v, peak_w = float(x_start_m), 0.0, 0.0
    for _ in range(int(5.0 / dt_s)):
        if x >= x_lo_m:
            break
        at = _interp_row(xs, cols, x)
        push = 0.0
        for ji in at[:3]:
            jabs = abs(ji)
            w = jabs * v  # the wire's speed (winding in)
            peak_w = max(peak_w, w)
            f = min(max(gear * min(i_max, (v_supply - k_emf * w) / r_ohm), 0.0), f_max)
            push += f * jabs
        # the retracting wires at f_min oppose the extension (J_is > 0: they lengthen)
        force = push - m_b * G - f_min_n * sum(at[3:3 + n_ret])
        a = force / (m_b + at[-1])  # m_eff
        v = max(0.0, v + a * dt_s)
        x += v * dt_s
    v_cog = (m_b / m_tot) * v
    h_stroke = v_cog**2 / (2 * G)
    bound = min(h_motor, h_stroke)
    how = (f"wire force {f_max:.0f} N over the {x_start_m:.2f}-{x_lo_m:.2f} m stroke with "
           f"{arm:.2f} kg spool inertia: {h_stroke:.2f} m; torque-speed limit "
           f"({v_wire_50a:.1f} m/s at {i_max:.0f} A): {h_motor:.2f} m")
    return PhysicsBound(h_motor, h_stroke, v, peak_w, bound, how)


def as_gains(cfg: Any) -> HopGains:
    """A plain :class:`HopGains` (the controller reads ~40 gains per tick)."""
    return as_dataclass(cfg, HopGains)


def _quat_to_rot_flat(q: Any) -> tuple[float, ...]:
    """The rotation matrix of quaternion (w, x, y, z), row-major, as nine floats."""
    w, x, y, z = np.asarray(q, float).tolist()
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


def _quat_to_rot(q: np.ndarray) -> np.ndarray:
    return np.array(_quat_to_rot_flat(q)).reshape(3, 3)


#: time-series columns the hop controller adds (idle values for the other phases)
LOG_COLUMNS = {"energy_j": float("nan"), "energy_des_j": float("nan"),
               "slide_speed_des_mps": float("nan"), "foot_target_x_m": float("nan"),
               "foot_target_y_m": float("nan"), "hop_index": 0.0, "pos_est_x_m": 0.0,
               "pos_est_y_m": 0.0}


class HopController:
    """The phase machine and the control laws. One instance per trial.

    ``hops``: number of lift-offs before the landing (``None`` = hop until told).
    ``height_m``: the target CoG jump height of each hop (the first from seated too).
    ``until_failure``: run the early-warning detector (:meth:`failing_hop`): a failing hop
    seen coming ends the hopping with land-and-sit (``end_cause`` says why). Off, the
    controller behaves exactly as without it.
    """

    #: early-warning categories (``end_cause``), see :meth:`failing_hop`
    WARNINGS = ("horizontal_speed", "joint_range", "tilt")

    def __init__(self, gains: Any, robot: RobotParams, kin: Any, dt_s: float, *,
                 height_m: float, hops: int | None, until_failure: bool = False) -> None:
        self.g = gains = as_gains(gains)
        self.robot = robot
        self.kin = kin
        self.dt = float(dt_s)
        self.height_m = float(height_m)
        self.hops_target = hops
        cfg = robot.cfg
        self.m_b = float(cfg.body.mass_kg)
        self.m_tot = robot.total_mass_kg
        self.foot_z = float(cfg.leg.foot_z_m)  # leg frame (negative)
        self.x_lo = float(gains.x0_m) - float(gains.phase_threshold_m)
        self.seated_slide = float(cfg.seated_slide_m)  # robot config: settled seated slide
        self.slide_max = float(robot.q_max[2])  # end of the stroke
        grid = np.linspace(float(robot.q_min[2]), float(robot.q_max[2]), 41)
        self._grid, self._m_spool = grid, _spool_mass_on_slide(robot, kin, grid)
        self.mode = "align"
        self.t_start: float | None = None
        self.hops = 0  # lift-offs so far
        self.finishing = False
        self.done = False
        self.p_est = np.zeros(2)
        self._seated_t = 0.0
        self.until_failure = bool(until_failure)
        self.end_cause: str | None = None  # a WARNINGS category once one has fired
        self.end_detail = ""  # … what was seen, for the status reason
        self.end_t: float | None = None
        self._warn_since: dict[str, float] = {}
        self._q_soft = robot.q_max[:2] - float(gains.warn_joint_margin_rad)  # (> 0)
        self._q_soft_lo = robot.q_min[:2] + float(gains.warn_joint_margin_rad)
        self.energy_offset_j = 0.0  # δ of the hop-to-hop energy adaptation
        self.liftoff_energy_j: list[float] = []  # estimated E at each lift-off
        self._m_eff_lo = self.m_eff(self.x_lo)  # m_eff at stance's end (every stance tick)
        self._sin_foot_max = math.sin(self.g.max_foot_angle_rad)

    # ---- helpers ---------------------------------------------------------------------
    def m_eff(self, x: float) -> float:
        if not self.g.use_spool_mass:
            return self.m_b
        return self.m_b + float(np.interp(x, self._grid, self._m_spool))

    def desired_slide_speed(self, cos_alpha: float) -> float:
        v_cog = math.sqrt(2.0 * G * max(self.height_m, 0.0))
        pickup = self.m_tot / self.m_b if self.g.leg_pickup_compensation else 1.0
        return v_cog * pickup / max(cos_alpha, 0.5)

    def energy(self, x: float, xd: float) -> float:
        return 0.5 * self.m_eff(x) * xd * xd - (self.g.ff_force_n - self.m_b * G) * (x - self.x_lo)

    def stop(self) -> None:
        """Land after the current hop (at the next touchdown; now if on the ground)."""
        self.finishing = True

    def failing_hop(self, t: float, q: np.ndarray, rot: np.ndarray,
                    vel: np.ndarray) -> tuple[str, str] | None:
        """The early-warning detector (``until_failure``), estimates only: a
        (category, detail) once a warning has held for ``warn_persist_s``, else None.

        * ``horizontal_speed`` (flight: the speed the next stance must absorb; and the
          start push's stance, ``hops == 0``: a seated push that goes sideways is not
          completed, the paper's 0) — |v_H| (T265) > ``warn_speed_mps``;
        * ``joint_range`` — a gimbal estimate within ``warn_joint_margin_rad`` of its range;
        * ``tilt`` — estimated body tilt > ``warn_tilt_rad``.
        """
        g = self.g
        v_h = float(np.hypot(vel[0], vel[1]))
        tilt = math.atan2(math.hypot(rot[0, 2], rot[1, 2]), rot[2, 2])
        seen = {
            # in flight (the speed the next stance must absorb) and in the start push's
            # stance (hops == 0: the seated push, whose lift-off speed is this speed)
            "horizontal_speed": ((self.mode == "flight"
                                  or (self.mode == "stance" and self.hops == 0))
                                 and v_h > g.warn_speed_mps,
                                 f"horizontal speed {v_h:.2f} m/s > "
                                 f"controller.hop.warn_speed_mps={g.warn_speed_mps}"),
            "joint_range": (bool(np.any(q[:2] > self._q_soft) or np.any(q[:2] < self._q_soft_lo)),
                            f"gimbal near its range: roll {q[0]:+.2f}, pitch {q[1]:+.2f} rad "
                            f"(range ±{self.robot.q_max[0]:.2f}, "
                            f"controller.hop.warn_joint_margin_rad={g.warn_joint_margin_rad})"),
            "tilt": (tilt > g.warn_tilt_rad,
                     f"body tilt {tilt:.2f} rad > controller.hop.warn_tilt_rad={g.warn_tilt_rad}"),
        }
        for cat in self.WARNINGS:
            on, detail = seen[cat]
            if not on:
                self._warn_since.pop(cat, None)
                continue
            t0 = self._warn_since.setdefault(cat, t)
            if t - t0 >= g.warn_persist_s - 1e-9:
                return cat, detail
        return None

    @staticmethod
    def _leg_world_z(rot: tuple[float, ...], r: float, p: float) -> float:
        """The z component of :meth:`_leg_world` from the flat rotation, on floats."""
        cp = math.cos(p)
        return rot[6] * -math.sin(p) + rot[7] * (math.sin(r) * cp) + rot[8] * (-math.cos(r) * cp)

    @staticmethod
    def _leg_world(rot: np.ndarray, q: np.ndarray) -> np.ndarray:
        r, p = float(q[0]), float(q[1])
        d_b = np.array([-math.sin(p), math.sin(r) * math.cos(p), -math.cos(r) * math.cos(p)])
        return rot @ d_b

    # ---- one tick ----------------------------------------------------------------------
    def step(self, st: Any) -> HopCommand:
        # the laws on Python floats: a dozen 2- and 3-element numpy calls a tick cost more
        # than their arithmetic (issue 15); the same formulas
        g = self.g
        t = float(st.t_s)
        if self.t_start is None:
            self.t_start = t
            self._t_mode0 = t
        q, qd = st.q, st.qd
        q0, q1, x = np.asarray(q, float).tolist()
        qd0, qd1, xd = np.asarray(qd, float).tolist()
        rot = _quat_to_rot_flat(st.quat)
        vx, vy, _vz = np.asarray(st.body_vel_mps, float).tolist()
        pe = self.p_est
        pe_x, pe_y = pe.tolist()
        pe_x, pe_y = pe_x + vx * self.dt, pe_y + vy * self.dt
        pe[0], pe[1] = pe_x, pe_y
        cos_a = max(-self._leg_world_z(rot, q0, q1), 1e-3)
        t_in = t - self._t_mode0
        touchdown = False
        log: dict[str, Any] = {}

        # ---- until failure: a failing hop seen coming ends the hopping ----------------
        if self.until_failure and self.end_cause is None and self.mode in ("stance", "flight"):
            why = self.failing_hop(t, np.asarray(q, float), np.array(rot).reshape(3, 3),
                                   np.asarray(st.body_vel_mps, float))
            if why is not None:
                self.end_cause, self.end_detail = why
                self.end_t = t
                self.finishing = True  # flight: land at the touchdown (below)
                if self.mode == "stance":  # no further push-off: land from this stance
                    self._set_mode("land", t)

        # ---- phase transitions (estimated slide against x0) ------------------------
        if self.mode == "align":
            if t_in >= g.align_time_s:
                self._set_mode("push", t)
        elif self.mode == "push":
            if t_in >= g.push_time_s:
                self._set_mode("stance", t)
        elif self.mode == "stance":
            if (x > self.x_lo and xd > g.liftoff_min_speed_mps and t_in >= g.min_stance_s):
                self.hops += 1
                self._adapt_energy(x, xd, cos_a)
                self._set_mode("flight", t)
            elif self.finishing and self.hops == 0:
                self._set_mode("land", t)
        elif self.mode == "flight":
            if x < g.x0_m - g.touchdown_threshold_m and t_in >= g.min_flight_s:
                touchdown = True
                if self.finishing or (self.hops_target is not None
                                      and self.hops >= self.hops_target):
                    self._set_mode("land", t)
                else:
                    self._set_mode("stance", t)
        elif self.mode == "land":
            if x < self.seated_slide + g.seated_slide_tol_m and abs(xd) < g.seated_speed_mps:
                self._seated_t += self.dt
                if self._seated_t >= g.seated_hold_s:
                    self._set_mode("sit", t)
            else:
                self._seated_t = 0.0
        elif self.mode == "sit":
            if t_in >= g.sit_time_s:
                self.done = True
        t_in = t - self._t_mode0
        mode = self.mode

        # ---- control laws ---------------------------------------------------------------
        roll_b, pitch_b = float(st.body_roll_rad), float(st.body_pitch_rad)
        w0, w1, _w2 = np.asarray(st.body_rate_radps, float).tolist()
        lvl0 = g.kp_att_nm_per_rad * roll_b + g.kd_att_nms_per_rad * w0
        lvl1 = g.kp_att_nm_per_rad * pitch_b + g.kd_att_nms_per_rad * w1
        t0 = t1 = t2 = 0.0
        if mode == "align":
            # seated, body on the landing legs: gimbal PD to a vertical leg (world)
            r_des, p_des = self._gimbal_for_leg_f(rot, 0.0, 0.0)
            t0 = g.kp_leg_nm_per_rad * (r_des - q0) - g.kd_leg_nms_per_rad * qd0
            t1 = g.kp_leg_nm_per_rad * (p_des - q1) - g.kd_leg_nms_per_rad * qd1
            t2 = g.align_slide_force_n
        elif mode == "push":
            t0, t1 = lvl0, lvl1
            t2 = g.push_force_n
        elif mode == "stance":
            t0, t1 = lvl0, lvl1
            vdes = self.desired_slide_speed(cos_a)
            e_des = 0.5 * self._m_eff_lo * vdes * vdes
            e = self.energy(x, xd)
            f_b = g.k_energy * (e_des + self.energy_offset_j - e) * xd
            t2 = max(g.ff_force_n + f_b, g.stance_min_force_n)
            log.update(energy_j=e, energy_des_j=e_des, slide_speed_des_mps=vdes)
        elif mode == "flight":
            # foot placement p0 = k v_H + k_v (v_H - v_des), v_des from the position loop
            vd_x, vd_y = -g.k_pos_per_s * pe_x, -g.k_pos_per_s * pe_y
            n = math.hypot(vd_x, vd_y)
            if n > g.v_des_max_mps:
                sc = g.v_des_max_mps / n
                vd_x, vd_y = vd_x * sc, vd_y * sc
            p0x = g.k_foot_s * vx + g.k_vel_s * (vx - vd_x)
            p0y = g.k_foot_s * vy + g.k_vel_s * (vy - vd_y)
            length = x - self.foot_z
            r_des, p_des = self._gimbal_for_leg_f(rot, p0x / length, p0y / length)
            if self.end_cause is not None:  # landing next: keep the gimbal off its range
                lo, hi = self._q_soft_lo, self._q_soft
                r_des = _clip(r_des, float(lo[0]), float(hi[0]))
                p_des = _clip(p_des, float(lo[1]), float(hi[1]))
            t0 = g.kp_leg_nm_per_rad * (r_des - q0) - g.kd_leg_nms_per_rad * qd0
            t1 = g.kp_leg_nm_per_rad * (p_des - q1) - g.kd_leg_nms_per_rad * qd1
            t2 = g.kp_slide_n_per_m * (g.x0_m - x) - g.kd_slide_ns_per_m * xd
            log.update(foot_target_x_m=p0x, foot_target_y_m=p0y)
        elif mode in ("land", "sit"):
            if x > self.seated_slide + g.land_leg_hold_m:
                t0, t1 = (lvl0, lvl1) if g.land_level else (0.0, 0.0)
            else:  # nearly seated: the landing legs carry the body; let the gimbal go
                t0, t1 = -g.kd_leg_nms_per_rad * qd0, -g.kd_leg_nms_per_rad * qd1
            t2 = max(g.land_min_force_n, -g.land_kd_ns_per_m * (xd + g.land_descent_mps))
            if self.end_cause is not None and x <= self.seated_slide + g.land_leg_hold_m:
                # the body sits on its landing legs: hold the seated slide gently (a
                # pressing foot would drive a trailing leg out along the floor)
                t2 = _clip(g.kp_slide_n_per_m * (self.seated_slide - x)
                           - g.kd_slide_ns_per_m * xd,
                           -g.land_min_force_n, g.land_min_force_n)
        # end-stop guard (any phase): brake hard near the end of the stroke
        room = self.slide_max - x
        if room < g.endstop_guard_m and xd > 0:
            t2 = min(t2, -g.endstop_k_n_per_m * (g.endstop_guard_m - room)
                     - g.kd_slide_ns_per_m * xd)
        t2 = _clip(float(t2), -g.f_slide_max_n, g.f_slide_max_n)
        tau = np.array((float(t0), float(t1), t2))

        # ---- wire-level speed tracking (slack wires) ---------------------------------
        extra = None
        # only while a wire reads slack (measured tension below the EKF's threshold)
        if g.k_wire_ns_per_m > 0 and any(np.asarray(st.slack).tolist()):
            jac = getattr(st, "jac_m", None)
            if jac is None:
                path, jac = self.kin.lengths_and_jacobian(q)
            else:  # the EKF's J_m of this tick (pipeline.RobotState.jac_m)
                path = self.kin.lengths(q)
            slack = np.asarray(st.wire_len_m) - path  # > 0: more wire out than the path
            # winding speed that keeps up with the path, plus a slow close of the slack
            w_des = -(jac @ qd) + np.clip(g.k_slack_per_s * (slack - g.slack_deadband_m),
                                          0.0, g.slack_close_max_mps)
            w = -np.asarray(st.wire_speed_mps)  # winding speed (+ = winding in)
            extra = np.where(slack > g.slack_deadband_m,
                             np.clip(g.k_wire_ns_per_m * (w_des - w), 0.0,
                                     g.wire_extra_max_n), 0.0)
        log.update(hop_index=float(self.hops), pos_est_x_m=pe_x, pos_est_y_m=pe_y)
        return HopCommand(tau, mode, touchdown, extra, log)

    def _adapt_energy(self, x: float, xd: float, cos_a: float) -> None:
        """Hop-to-hop energy adaptation (``energy_adapt_gain`` > 0), estimates only.

        The lift-off energy E_lo = E(x̂, ẋ̂) at the lift-off tick (≈ the kinetic energy)
        against a reference: after the first lift-off E_des (the first stance's shortfall
        measures the losses the energy law does not know: wire friction at the transit
        points makes the force at the leg lower than commanded), after later ones the
        first hop's own E_lo (≤ E_des): the gait holds the height the start reached
        instead of climbing past it. A shortfall beyond ``energy_adapt_deadband`` · E_des
        raises the next stances' target by gain × shortfall (an integral over hops), an
        excess lowers it (never below E_des). The first stance itself is the paper's
        energy shaping unchanged (so are single jumps)."""
        g = self.g
        e_lo = self.energy(x, xd)
        self.liftoff_energy_j.append(e_lo)
        if g.energy_adapt_gain <= 0.0:
            return
        vdes = self.desired_slide_speed(cos_a)
        e_des = 0.5 * self.m_eff(self.x_lo) * vdes * vdes
        ref = e_des if len(self.liftoff_energy_j) == 1 else min(e_des,
                                                                 self.liftoff_energy_j[0])
        err = ref - e_lo
        if abs(err) > g.energy_adapt_deadband * e_des:
            self.energy_offset_j = _clip(self.energy_offset_j + g.energy_adapt_gain * err,
                                         0.0, g.energy_adapt_max_j)

    def _gimbal_for_leg(self, rot: np.ndarray, s_xy: np.ndarray) -> np.ndarray:
        """Gimbal (roll, pitch) that points the leg (down) at horizontal direction
        sine ``s_xy`` in the world, given the body attitude ``rot``."""
        lim = math.sin(self.g.max_foot_angle_rad)
        sx = _clip(float(s_xy[0]), -lim, lim)
        sy = _clip(float(s_xy[1]), -lim, lim)
        d_w = np.array([sx, sy, -math.sqrt(max(1.0 - sx * sx - sy * sy, 0.0))])
        d_b = rot.T @ d_w
        p_des = math.asin(_clip(-float(d_b[0]), -1.0, 1.0))
        r_des = math.atan2(float(d_b[1]), float(-d_b[2]))
        return np.array([r_des, p_des])

    def _gimbal_for_leg_f(self, rot: tuple[float, ...], s_x: float,
                          s_y: float) -> tuple[float, float]:
        """:meth:`_gimbal_for_leg` on floats (rot row-major flat): (roll, pitch)."""
        lim = self._sin_foot_max
        sx = _clip(s_x, -lim, lim)
        sy = _clip(s_y, -lim, lim)
        sz = -math.sqrt(max(1.0 - sx * sx - sy * sy, 0.0))
        d0 = rot[0] * sx + rot[3] * sy + rot[6] * sz  # rotᵀ d_w
        d1 = rot[1] * sx + rot[4] * sy + rot[7] * sz
        d2 = rot[2] * sx + rot[5] * sy + rot[8] * sz
        p_des = math.asin(_clip(-d0, -1.0, 1.0))
        r_des = math.atan2(d1, -d2)
        return r_des, p_des

    def _set_mode(self, mode: str, t: float) -> None:
        self.mode = mode
        self._t_mode0 = t
        self._seated_t = 0.0
