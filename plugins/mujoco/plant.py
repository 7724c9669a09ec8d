"""The simulated robot as built, where it differs from the nominal model (``robot``).

One place for every way the plant departs from :class:`ramiel_lab.robot.RobotParams`, so
the MuJoCo backend and a CAN emulator answering for the wire modules share it. It holds
no backend state beyond an ``MjModel``/``MjData`` pair (and the ids of
:class:`~.model.ModelIndex`). Every part has its switch in ``plant.*``
(:class:`ramiel_lab.schemas.PlantConfig`); ``plant=ideal`` switches every loss off.

- :func:`plant_robot` — masses, inertias, anchor positions, rotor inertia, landing-leg
  spring of the robot as built (deviation scales; the anchor errors are drawn from
  ``robot.instance.seed``: the same robot at every power-up).
- Transit-point friction (:func:`transit_friction_force_n`): the capstan equation at the
  bearing where each wire enters its wire module plus a viscous part. The paper (Sec. V-A)
  blames "friction of the wire at the transit points" for jumping 0.3-0.4 m short of the
  command. The motor side sees T·exp(μθ·tanh(v/v_s)) while the leg sees T, so the commanded
  tension (the motor force) is NOT the tension at the leg.
- Rope compliance (:func:`rope_solref`): Table I's ~1 % elongation at 230 N, as an axial
  stiffness EA/L of the rope's current free length L (transit point → leg anchor).
- The power cable hung from 2 m (Sec. V-B, blamed for the falls): :func:`tether_force_n`,
  and its contact with the robot at every landing: :func:`cable_contact_force_n`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from omegaconf import OmegaConf

from ramiel_lab.robot import N_WIRES, RobotParams, robot_params
from ramiel_lab.schemas import PlantConfig, RopeConfig, TetherConfig, TransitFrictionConfig

from .model import ModelIndex

G_MPS2 = 9.81
#: first pendulum mode of a uniform chain hanging from one end: omega = 1.2024 sqrt(g / L)
#: (the first zero of J0, 2.4048, over 2)
_CHAIN_MODE = 1.2024
_MIN_ROPE_PATH_M = 0.05  # stiffness EA/L is capped below this free length
#: solimp d of a compliant rope's limit: small, so MuJoCo's soft constraint acts as a
#: plain spring-damper (see rope_solref); its width is irrelevant (dmin = dmax)
ROPE_IMPEDANCE = 0.01


# --------------------------------------------------------------------------- robot as built


def plant_robot(robot: RobotParams, plant_cfg: PlantConfig) -> RobotParams:
    """The robot as built: ``robot`` (the nominal model) with the plant's deviations.

    Body and leg masses times ``body_mass_scale`` / ``leg_mass_scale``, both moments of
    inertia times ``inertia_scale``, rotor inertia times ``rotor_inertia_scale``, the
    landing legs' torsion springs times ``landing_spring_scale``; every coordinate of every
    anchor (body and leg side) off by a uniform draw in ±``anchor_error_m`` from a stream
    seeded by ``robot.instance.seed`` (a property of the robot, not of the trial). With the
    defaults the nominal ``robot`` itself is returned."""
    p = plant_cfg
    if (p.body_mass_scale == 1.0 and p.leg_mass_scale == 1.0 and p.inertia_scale == 1.0
            and p.anchor_error_m == 0.0 and p.rotor_inertia_scale == 1.0
            and p.landing_spring_scale == 1.0):
        return robot
    c: Any = OmegaConf.to_container(OmegaConf.create(robot.cfg), resolve=True)
    c["body"]["mass_kg"] = float(c["body"]["mass_kg"]) * p.body_mass_scale
    c["leg"]["mass_kg"] = float(c["leg"]["mass_kg"]) * p.leg_mass_scale
    for part in ("body", "leg"):
        c[part]["inertia_kgm2"] = [float(x) * p.inertia_scale for x in c[part]["inertia_kgm2"]]
    c["motor"]["rotor_inertia_kgm2"] = float(c["motor"]["rotor_inertia_kgm2"]) * \
        p.rotor_inertia_scale
    ll = c["landing_legs"]
    ll["spring_stiffness_nm_per_rad"] = float(ll["spring_stiffness_nm_per_rad"]) * \
        p.landing_spring_scale
    if p.anchor_error_m > 0.0:
        # its own stream: the anchors do not move when other instance draws are added
        rng = np.random.default_rng([int(c["instance"]["seed"]), 0xA2C])
        err = rng.uniform(-p.anchor_error_m, p.anchor_error_m, size=(N_WIRES, 2, 3))
        for i, w in enumerate(c["wires"]):
            w["body_anchor_m"] = [float(x) for x in np.asarray(w["body_anchor_m"]) + err[i, 0]]
            w["leg_anchor_m"] = [float(x) for x in np.asarray(w["leg_anchor_m"]) + err[i, 1]]
    return robot_params(OmegaConf.create(c))


# --------------------------------------------------------------------------- transit friction


def friction_coefficient(winding_speed_mps: Any, cfg: TransitFrictionConfig) -> np.ndarray:
    """μ(v) = μ + μ_S·exp(−(v/v_S)²): the Stribeck curve of a lubricated sliding contact,
    ``mu`` when the wire runs fast, ``mu + stribeck_mu`` at rest (``stribeck_mu`` 0: a
    constant μ)."""
    v = np.asarray(winding_speed_mps, float)
    return cfg.mu + cfg.stribeck_mu * np.exp(-(v / cfg.stribeck_speed_mps) ** 2)


def capstan_ratio(winding_speed_mps: Any, cfg: TransitFrictionConfig) -> np.ndarray:
    """T_motor / T_leg = exp(μ(v) θ tanh(v / v_s)): > 1 while winding in (the motor drags
    the wire through the bearing), < 1 while paying out (the leg does), 1 at rest."""
    v = np.asarray(winding_speed_mps, float)
    return np.exp(friction_coefficient(v, cfg) * cfg.wrap_angle_rad
                  * np.tanh(v / cfg.smooth_speed_mps))


def transit_friction_force_n(tension_n: Any, winding_speed_mps: Any,
                             cfg: TransitFrictionConfig) -> np.ndarray:
    """Extra force on each spool (+ = winding in) from friction at its transit point.

    ``tension_n``: rope force on the leg side T (>= 0); ``winding_speed_mps``: the spool's
    speed v (+ = winding in). The capstan (Euler-Eytelwein) equation for a rope wrapped θ
    around a bearing with friction coefficient μ(v) (:func:`friction_coefficient`: falls
    with speed, Stribeck) gives the motor side T·exp(±μθ); the sign of the motion is
    smoothed as tanh(v / v_s). Plus a viscous force c·v and a drag F_c that does not
    depend on the tension (the bearing's own friction, seals, wire guides)::

        F = -T · (exp(μ(v)θ·tanh(v/v_s)) - 1) - c·v - F_c·tanh(v/v_s)

    Zero with ``cfg.enabled`` false."""
    t = np.maximum(np.asarray(tension_n, float), 0.0)
    v = np.asarray(winding_speed_mps, float)
    if not cfg.enabled:
        return np.zeros(np.broadcast(t, v).shape)
    return (-t * (capstan_ratio(v, cfg) - 1.0) - cfg.viscous_ns_per_m * v
            - cfg.coulomb_n * np.tanh(v / cfg.smooth_speed_mps))


def transit_friction_slope_ns_per_m(tension_n: Any, winding_speed_mps: Any,
                                    cfg: TransitFrictionConfig) -> np.ndarray:
    """-dF/dv of :func:`transit_friction_force_n`, floored at 0 (the falling part of a
    Stribeck curve has a negative slope; that part stays explicit), integrated implicitly
    as the spool's dof damping: near v = 0 it is T·μθ/v_s, thousands of N s/m, which
    explicit integration at 2 kHz would not survive."""
    t = np.maximum(np.asarray(tension_n, float), 0.0)
    v = np.asarray(winding_speed_mps, float)
    if not cfg.enabled:
        return np.zeros(np.broadcast(t, v).shape)
    th_w, vs = cfg.wrap_angle_rad, cfg.smooth_speed_mps
    th = np.tanh(v / vs)
    vst = cfg.stribeck_speed_mps
    strib = cfg.stribeck_mu * np.exp(-(v / vst) ** 2)
    mu = cfg.mu + strib
    dmu = -2.0 * v / (vst * vst) * strib
    e = np.exp(mu * th_w * th)
    slope = (t * e * th_w * (mu * (1.0 - th * th) / vs + dmu * th)
             + cfg.coulomb_n * (1.0 - th * th) / vs + cfg.viscous_ns_per_m)
    return np.maximum(slope, 0.0)


# --------------------------------------------------------------------------- rope


def rope_stiffness_n_per_m(path_m: Any, max_tension_n: float, cfg: RopeConfig) -> np.ndarray:
    """Axial stiffness EA/L of a rope of free length L = ``path_m`` that stretches
    ``cfg.elongation_at_max_tension`` (Table I: ~1 %) at ``max_tension_n``."""
    path = np.maximum(np.asarray(path_m, float), _MIN_ROPE_PATH_M)
    return max_tension_n / (cfg.elongation_at_max_tension * path)


def rope_solref(path_m: Any, max_tension_n: float, cfg: RopeConfig, invweight: Any) -> np.ndarray:
    """Per-tendon MuJoCo ``solref`` (direct form: -stiffness, -damping) that makes each
    rope limit a spring of :func:`rope_stiffness_n_per_m` with damping ratio
    ``cfg.damping_ratio``, for a constant impedance ``ROPE_IMPEDANCE`` (solimp d).

    MuJoCo's soft constraint (engine_core_constraint.c: aref = -B v - K d r, R = (1-d)/d Â,
    Â = ``tendon_invweight0``) moves the violation r as
    r'' = (1 - d) a0 - K r - B r', a0 the unconstrained acceleration; at d -> 0 that is a
    physical spring and damper k = K / Â, c = B / Â on the effective mass 1/Â. (At the
    default d = 0.95 the static stiffness is K / ((1 - d) Â) but the mode runs sqrt(20)
    times too slow and barely damped: measured, docs/plant.md.) So K = k (1 - d) Â (exact
    statically) and B = c Â with c = 2ζ sqrt(k / Â)."""
    k = rope_stiffness_n_per_m(path_m, max_tension_n, cfg)
    a = np.asarray(invweight, float)
    c = 2.0 * cfg.damping_ratio * np.sqrt(k / a)
    return np.stack([-k * (1.0 - ROPE_IMPEDANCE) * a, -c * a], axis=-1)


# --------------------------------------------------------------------------- tether


def tether_force_n(attach_m: Any, attach_vel_mps: Any, hang_point_m: Any,
                   cfg: TetherConfig) -> np.ndarray:
    """Force (world, N) of the power cable on the body at its attachment point.

    The cable (length L, weight w per metre) hangs from ``hang_point_m``. Quasi-static,
    inextensible while slack, no bending stiffness:

    - slack (distance r <= L): it hangs in a U between the hanging point and the body;
      in the limit of vertical legs the body carries the length s = (L - h)/2 down to the
      low point (h: height of the hanging point above the body), and a horizontal pull
      towards the hanging point of the order of the weight of half the horizontal span d
      (a deep-sagging chain's horizontal tension): F = w g [(d/2) ê_h - s ê_z];
    - taut (r > L): the slack force at r = L plus a spring and damper along the cable
      towards the hanging point, k (r - L) + c ṙ, pulling only.

    Zero with ``cfg.enabled`` false."""
    if not cfg.enabled:
        return np.zeros(3)
    ax, ay, az = np.asarray(attach_m, float).reshape(3).tolist()
    vx, vy, vz = np.asarray(attach_vel_mps, float).reshape(3).tolist()
    px, py, pz = np.asarray(hang_point_m, float).reshape(3).tolist()
    return np.array(_tether_force_xyz(ax, ay, az, vx, vy, vz, px, py, pz, cfg))


def _tether_force_xyz(ax: float, ay: float, az: float, vx: float, vy: float, vz: float,
                      px: float, py: float, pz: float,
                      cfg: TetherConfig) -> tuple[float, float, float]:
    """:func:`tether_force_n` (enabled) on floats: it runs in every physics step, where
    numpy on 3-vectors costs about a microsecond a call."""
    rx, ry, h = px - ax, py - ay, pz - az
    r = math.sqrt(rx * rx + ry * ry + h * h)
    d = math.sqrt(rx * rx + ry * ry)
    w = cfg.mass_kg_per_m * G_MPS2
    s = min(max(0.5 * (cfg.length_m - h), 0.0), cfg.length_m)
    fx, fy, fz = 0.0, 0.0, -w * s
    if d > 1e-9:
        k = 0.5 * w * d
        fx += k * rx / d
        fy += k * ry / d
    if r > cfg.length_m and r > 1e-9:
        ux, uy, uz = rx / r, ry / r, h / r
        r_dot = -(vx * ux + vy * uy + vz * uz)  # + = moving away
        pull = cfg.stiffness_n_per_m * (r - cfg.length_m) + cfg.damping_ns_per_m * r_dot
        if pull > 0.0:
            fx += pull * ux
            fy += pull * uy
            fz += pull * uz
    return fx, fy, fz


def cable_contact_force_n(t_since_landing_s: float, amplitude_n: float,
                          direction_xy: Any, cfg: TetherConfig) -> np.ndarray:
    """Force (world, N) of the power cable pressing on the robot after a landing.

    The paper (Sec. V-B) blames the falls on "the power cable contacts RAMIEL and generates
    a disturbance force". Model (an assumption: the contact is not measured): while the
    robot flies towards the hanging point the cable's slack grows and its loop drops
    against the robot; at the landing the robot sinks and the loop is pulled taut across
    it. A horizontal half-sine push, ``amplitude_n`` · sin(π t / T) for
    0 <= t < T = ``cfg.contact_duration_s`` after the landing, along ``direction_xy`` (a
    unit vector, away from the hanging point); zero otherwise or with the tether off."""
    t = float(t_since_landing_s)
    if not cfg.enabled or t < 0.0 or t >= cfg.contact_duration_s or amplitude_n == 0.0:
        return np.zeros(3)
    d = np.asarray(direction_xy, float)[:2]
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        return np.zeros(3)
    a = float(amplitude_n) * math.sin(math.pi * t / cfg.contact_duration_s)
    return np.array([a * d[0] / n, a * d[1] / n, 0.0])


def event_push_amplitude_n(impulse_ns: float, cfg: TetherConfig) -> float:
    """Peak force of a half-sine push of impulse ``impulse_ns`` over
    ``cfg.contact_duration_s``: ∫ A sin(πt/T) dt = 2AT/π = J."""
    return math.pi * float(impulse_ns) / (2.0 * cfg.contact_duration_s)


def draw_event_impulse_ns(rng: np.random.Generator, cfg: TetherConfig,
                          kind: str = "landing", std_ns: float | None = None) -> float:
    """One cable contact's impulse: |N(0, ``contact_impulse_std_ns``)|, never above the
    bound a cable of its mass can give (docs/plant.md): ``contact_impulse_max_ns`` at a
    landing (the loop's momentum at the relative speed plus its weight over the contact)
    and at the start of a trial whose cable lies draped over the seated robot
    (``kind="start_draped"``: the start push lifts and drags it at the same speeds),
    ``contact_start_impulse_max_ns`` at any other seated start (the cable hangs clear, at
    rest: its weight only). ``std_ns``: the spread instead of ``contact_impulse_std_ns``
    (the first landing's, ``contact_first_landing_std_ns``); the same normal draw scaled."""
    sd = cfg.contact_impulse_std_ns if std_ns is None else std_ns
    j = abs(float(rng.normal(0.0, sd)))
    bound = cfg.contact_start_impulse_max_ns if kind == "start" else cfg.contact_impulse_max_ns
    return min(j, float(bound))


def draw_start_drag(event_seed: int, cfg: TetherConfig) -> tuple[float, float]:
    """The cable lying against the seated robot (``start_drag_force_std_n`` > 0): the
    constant horizontal force (N) it pulls with while the start stance drags it up,
    min(|N(0, std)|, ``start_drag_force_max_n``), and its direction (rad, uniform); from a
    stream of its own derived from the event seed (the events' draws stay the same)."""
    if cfg.start_drag_force_std_n <= 0.0:
        return 0.0, 0.0
    r = np.random.default_rng([int(event_seed), 2])
    f = min(abs(float(r.normal(0.0, cfg.start_drag_force_std_n))), cfg.start_drag_force_max_n)
    return f, float(r.uniform(0.0, 2.0 * math.pi))


def start_draped(event_seed: int, prob: float) -> bool:
    """Whether a trial's slack cable lies draped over the seated robot (probability
    ``prob``; ``contact_start_draped_prob``): from a stream of its own derived from the
    event stream's seed, so the per-event draws are the same with and without it."""
    return prob > 0.0 and float(np.random.default_rng([int(event_seed), 1]).uniform()) < prob


class LandingDetector:
    """A landing, as the plant's physics sees it (the simulator's foot contact, not the
    robot's estimate): the foot touches the floor after ``min_air_s`` off it, while the
    body comes down faster than ``min_sink_mps`` (so the seated robot's push-off, where
    the foot meets the floor while the body rises, is none)."""

    def __init__(self, min_air_s: float, min_sink_mps: float) -> None:
        self.min_air_s = float(min_air_s)
        self.min_sink_mps = float(min_sink_mps)
        self.last_contact_t = -math.inf
        self.in_contact = True

    def step(self, t_s: float, foot_contact: bool, body_vz_mps: float) -> bool:
        landed = False
        if foot_contact and not self.in_contact:
            landed = (t_s - self.last_contact_t >= self.min_air_s
                      and body_vz_mps < -self.min_sink_mps)
        if foot_contact:
            self.last_contact_t = t_s
        self.in_contact = foot_contact
        return landed


def tether_swing_frequency_hz(cfg: TetherConfig) -> float:
    """First pendulum mode of the cable hanging from its point (a uniform chain)."""
    return _CHAIN_MODE * float(np.sqrt(G_MPS2 / cfg.length_m)) / (2.0 * np.pi)


# --------------------------------------------------------------------------- in a simulation


def as_index(ids: np.ndarray) -> slice | np.ndarray:
    """``ids`` as a slice when they are consecutive (indexing with it is a view and
    several times cheaper than fancy indexing), else the ids themselves."""
    a = np.asarray(ids, int).reshape(-1)
    if a.size and np.array_equal(a, np.arange(a[0], a[0] + a.size)):
        return slice(int(a[0]), int(a[0]) + int(a.size))
    return a


@dataclass
class PlantDraws:
    """Per-trial values of the plant's disturbances, drawn from the trial rng."""

    hang_point_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    swing_amplitude_n: np.ndarray = field(default_factory=lambda: np.zeros(2))  # x, y
    swing_phase_rad: np.ndarray = field(default_factory=lambda: np.zeros(2))
    contact_amplitude_n: float = 0.0  # the cable's push at every landing
    contact_direction: np.ndarray = field(default_factory=lambda: np.zeros(2))  # unit x, y
    #: per-event pushes drawn so far: (time s, kind "start"/"start_draped"/"landing",
    #: impulse N s, angle rad)
    events: list[tuple[float, str, float, float]] = field(default_factory=list)
    start_draped: bool = False  # the cable lies draped over the seated robot (per trial)
    start_drag_n: float = 0.0  # the cable lying against it: its pull in the start stance
    start_drag_angle_rad: float = 0.0

    def describe(self) -> dict[str, Any]:
        return {
            "tether_events": [[round(t, 4), k, round(j, 4), round(a, 4)]
                              for t, k, j, a in self.events],
            "tether_hang_point_m": [float(x) for x in self.hang_point_m],
            "tether_swing_amplitude_n": [float(x) for x in self.swing_amplitude_n],
            "tether_swing_phase_rad": [float(x) for x in self.swing_phase_rad],
            "tether_contact_amplitude_n": float(self.contact_amplitude_n),
            "tether_contact_direction": [float(x) for x in self.contact_direction],
            "tether_start_draped": bool(self.start_draped),
            "tether_start_drag_n": float(self.start_drag_n),
            "tether_start_drag_angle_rad": float(self.start_drag_angle_rad),
        }


class Plant:
    """The plant's losses and disturbances on one ``MjModel``/``MjData``.

    Call :meth:`apply` in every physics step after ``mj_step1`` (or ``mj_forward``) and
    before ``mj_step2``: it reads the rope forces and spool speeds of the last step and
    writes generalized forces into ``qfrc_applied`` as a *delta* over its own previous
    contribution, so whatever else a user put in ``qfrc_applied``/``xfrc_applied``
    (tests' pushes and loads) is left alone. It also writes the tendon ``solref`` (rope
    compliance) and the spool ``dof_damping`` (friction's implicit part) of the model.

    ``rng``: the trial's generator, drawn from only for enabled parts (so
    ``plant=ideal`` draws nothing and its runs are unchanged)."""

    def __init__(self, cfg: PlantConfig, model: mujoco.MjModel, idx: ModelIndex,
                 robot: RobotParams, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.model = model
        self.idx = idx
        self.friction = cfg.transit_friction
        self.rope = cfg.rope
        self.tether = cfg.tether
        self.max_tension_n = float(robot.cfg.wire.max_tension_n)
        self.base_damping = model.dof_damping[idx.spool_dof].copy()
        self.invweight = model.tendon_invweight0[idx.tendon].copy()
        self.solref0 = model.tendon_solref_lim[idx.tendon].copy()
        self.solimp0 = model.tendon_solimp_lim[idx.tendon].copy()
        self.attach_body_m = np.asarray(self.tether.attach_body_m, float)
        self.draws = PlantDraws(hang_point_m=np.asarray(self.tether.anchor_m, float).copy())
        if self.tether.enabled:
            t = self.tether
            off = rng.normal(0.0, t.anchor_offset_std_m, 2)
            self.draws.hang_point_m[:2] += off
            self.draws.swing_amplitude_n = np.abs(rng.normal(0.0, t.swing_force_std_n, 2))
            self.draws.swing_phase_rad = rng.uniform(0.0, 2.0 * np.pi, 2)
            if t.contact_force_std_n > 0.0:  # drawn only when on: other presets unchanged
                self.draws.contact_amplitude_n = float(abs(rng.normal(0.0,
                                                                      t.contact_force_std_n)))
                # away from the hanging point (the loop hangs on its side); if the hanging
                # point is right above, a direction of its own
                if float(np.linalg.norm(off)) > 1e-6:
                    away = -off
                else:
                    a = rng.uniform(0.0, 2.0 * np.pi)
                    away = np.array([math.cos(a), math.sin(a)])
                self.draws.contact_direction = away / float(np.linalg.norm(away))
        # per-event pushes: their own stream (one draw from the trial rng, only when on)
        self._event_on = bool(self.tether.enabled and self.tether.contact_impulse_std_ns > 0.0)
        ev_seed = int(rng.integers(0, 2**63 - 1)) if self._event_on else 0
        self._event_rng = np.random.default_rng(ev_seed) if self._event_on else None
        # the cable draped over the seated robot (per trial; a stream of its own, derived
        # from the event seed, so the events' draws are the same with or without it)
        self.draws.start_draped = bool(self._event_on and start_draped(
            ev_seed, float(self.tether.contact_start_draped_prob)))
        if self._event_on:
            self.draws.start_drag_n, self.draws.start_drag_angle_rad = draw_start_drag(
                ev_seed, self.tether)
        self._event = (-math.inf, 0.0, 0.0, 0.0)  # start t, amplitude N, unit x, y
        self._started = False
        self._drag = 0  # the start drag: 0 before the start push, 1 on, 2 over
        self._event_landings = 0
        self.landing = LandingDetector(self.tether.contact_min_air_s,
                                       self.tether.contact_min_sink_mps)
        self._event_landing = LandingDetector(self.tether.contact_min_air_s,
                                              self.tether.contact_min_sink_mps)
        self.landing_t = -math.inf
        self.landings = 0
        self.swing_omega = 2.0 * np.pi * tether_swing_frequency_hz(self.tether)
        self._qfrc = np.zeros(model.nv)
        self.tether_force_n = np.zeros(3)
        self.motor_side_tension_n = np.zeros(N_WIRES)
        self.active = bool(self.friction.enabled or self.rope.compliance_enabled
                           or self.tether.enabled)
        # per-step constants (apply()): slices where the ids are contiguous (views, not
        # copies), floats where numpy scalars would cost
        self._tadr = as_index(idx.tension_adr)
        self._sdof = as_index(idx.spool_dof)
        self._sq = as_index(idx.spool_qpos)
        self._ten = as_index(idx.tendon)
        self._fric_on = bool(self.friction.enabled)
        fr = self.friction
        self._fric_consts = (float(fr.mu * fr.wrap_angle_rad), float(fr.smooth_speed_mps),
                             float(fr.viscous_ns_per_m), float(fr.coulomb_n))
        # Stribeck part: θ·μ_S and 1/v_S² (μ_S = 0: the constant-μ arithmetic exactly)
        self._strib = (float(fr.stribeck_mu * fr.wrap_angle_rad),
                       1.0 / float(fr.stribeck_speed_mps) ** 2)
        self._base_damping_l = [float(x) for x in self.base_damping]
        self._invweight_l = [float(x) for x in self.invweight]
        self._zero3 = np.zeros(3)
        self._attach_l = tuple(float(x) for x in self.attach_body_m)
        self._hang_l = tuple(float(x) for x in self.draws.hang_point_m)
        self._swing = (tuple(self.draws.swing_amplitude_n.tolist()),
                       tuple(self.draws.swing_phase_rad.tolist()))

    def reset(self, data: mujoco.MjData) -> None:
        """Remove the plant's own forces and model edits (after ``mj_resetData``, which
        zeroes ``qfrc_applied`` itself); the rope stiffness follows the current pose."""
        self._qfrc[:] = 0.0
        self.model.dof_damping[self.idx.spool_dof] = self.base_damping
        self.tether_force_n = np.zeros(3)
        self.motor_side_tension_n = np.zeros(N_WIRES)
        self.landing = LandingDetector(self.tether.contact_min_air_s,
                                       self.tether.contact_min_sink_mps)
        self.landing_t = -math.inf
        self._event = (-math.inf, 0.0, 0.0, 0.0)
        self._started = False
        self._drag = 0
        self._event_landings = 0
        self._event_landing = LandingDetector(self.tether.contact_min_air_s,
                                              self.tether.contact_min_sink_mps)
        if self.rope.compliance_enabled:
            d = ROPE_IMPEDANCE
            self.model.tendon_solimp_lim[self.idx.tendon, :3] = [d, d, 0.001]
            self._update_rope(data)
        else:
            self.model.tendon_solref_lim[self.idx.tendon] = self.solref0
            self.model.tendon_solimp_lim[self.idx.tendon] = self.solimp0

    def clear(self, data: mujoco.MjData) -> None:
        """Take the plant's contribution back out of ``qfrc_applied``."""
        data.qfrc_applied[:] -= self._qfrc
        self._qfrc[:] = 0.0

    def _bind(self, data: mujoco.MjData) -> None:
        """Per-step views of ``data``/``model`` and the constants of :meth:`apply` as
        Python floats: it runs in every physics step (2 kHz), where each numpy call on a
        six-vector and each config attribute costs about a microsecond."""
        m = self.model
        self._data = data
        self._v_qvel = data.qvel
        self._v_qpos = data.qpos
        self._v_sens = data.sensordata
        self._v_tenlen = data.ten_length
        self._v_damp = m.dof_damping
        self._v_solref = m.tendon_solref_lim
        self._v_xpos = data.xpos
        self._v_xmat = data.xmat

    def _update_rope(self, data: mujoco.MjData) -> None:
        ix = self.idx
        path = data.ten_length[ix.tendon] - ix.d0_m - data.qpos[ix.spool_qpos]
        self.model.tendon_solref_lim[ix.tendon] = rope_solref(
            path, self.max_tension_n, self.rope, self.invweight)

    def _rope_solref_rows(self, path_m: list[float]) -> list[list[float]]:
        """:func:`rope_solref` for six free lengths, in floats (the same operations in the
        same order)."""
        kmax = self.max_tension_n
        elong = self.rope.elongation_at_max_tension
        zeta2 = 2.0 * self.rope.damping_ratio
        keep = 1.0 - ROPE_IMPEDANCE
        rows = []
        for p, a in zip(path_m, self._invweight_l, strict=True):
            k = kmax / (elong * (p if p > _MIN_ROPE_PATH_M else _MIN_ROPE_PATH_M))
            c = zeta2 * math.sqrt(k / a)
            rows.append([-k * keep * a, -c * a])
        return rows

    def apply(self, data: mujoco.MjData) -> None:
        """Per physics step, between ``mj_step1`` and ``mj_step2``.

        Written on Python floats with cached views (one call per physics step); the
        arithmetic is that of :func:`rope_solref`, :func:`transit_friction_force_n`,
        :func:`transit_friction_slope_ns_per_m`, :func:`capstan_ratio` and
        :func:`tether_force_n` (tests/test_plant.py checks them against each other)."""
        if not self.active:
            return
        if data is not getattr(self, "_data", None):
            self._bind(data)
        ix = self.idx
        tadr, sdof, sq, ten_ix = self._tadr, self._sdof, self._sq, self._ten
        if self.rope.compliance_enabled:
            tl = self._v_tenlen[ten_ix].tolist()
            s = self._v_qpos[sq].tolist()
            d0 = ix.d0_m
            self._v_solref[ten_ix] = self._rope_solref_rows(
                [(a - d0) - b for a, b in zip(tl, s, strict=True)])
        tension = self._v_sens[tadr].tolist()  # rope force at the leg, last step
        new = np.zeros(self.model.nv)
        if self._fric_on:
            v_l = self._v_qvel[sdof].tolist()
            mt0, vs, cv, fc = self._fric_consts
            ms, inv_vst2 = self._strib
            base = self._base_damping_l
            prev_damp = self._v_damp[sdof].tolist()
            force, damp, motor = [], [], []
            for t_raw, v, b, pd in zip(tension, v_l, base, prev_damp, strict=True):
                t = t_raw if t_raw > 0.0 else 0.0
                th = math.tanh(v / vs)
                if ms > 0.0:  # θ·μ(v), Stribeck, and its derivative
                    sx = ms * math.exp(-v * v * inv_vst2)
                    mt, dmt = mt0 + sx, -2.0 * v * inv_vst2 * sx
                else:
                    mt, dmt = mt0, 0.0
                e = math.exp(mt * th)  # capstan ratio T_motor / T_leg
                f = -t * (e - 1.0) - cv * v - fc * th
                slope = (t * e * (mt * (1.0 - th * th) / vs + dmt * th)
                         + fc * (1.0 - th * th) / vs + cv)
                if slope < 0.0:  # the falling Stribeck branch stays explicit
                    slope = 0.0
                # MuJoCo's passive force of this step used the damping set last step; add
                # it back so the net force is f, and hand the new slope to the implicit
                # integrator
                force.append(f + (pd - b) * v)
                damp.append(b + slope)
                motor.append(t_raw * e)
            new[sdof] = force
            self._v_damp[sdof] = damp
            self.motor_side_tension_n = np.array(motor)
        else:
            self.motor_side_tension_n = np.array(tension)
        if self.tether.enabled:
            self._apply_tether(data, new)
        data.qfrc_applied[:] += new - self._qfrc
        self._qfrc = new

    def _apply_tether(self, data: mujoco.MjData, new: np.ndarray) -> None:
        ix = self.idx
        b = ix.body
        # attachment point = body origin + R · attach (floats: once per physics step)
        x0, x1, x2, x3, x4, x5, x6, x7, x8 = self._v_xmat[b].tolist()
        o0, o1, o2 = self._v_xpos[b].tolist()
        c0, c1, c2 = self._attach_l
        ax = o0 + (x0 * c0 + x1 * c1 + x2 * c2)
        ay = o1 + (x3 * c0 + x4 * c1 + x5 * c2)
        az = o2 + (x6 * c0 + x7 * c1 + x8 * c2)
        r0 = ix.root_dof
        vx, vy, vz = self._v_qvel[r0:r0 + 3].tolist()  # free joint: world, body origin
        px, py, pz = self._hang_l
        fx, fy, fz = _tether_force_xyz(ax, ay, az, vx, vy, vz, px, py, pz, self.tether)
        t_s = float(data.time)
        (a0, a1), (p0, p1) = self._swing
        fx += a0 * math.sin(self.swing_omega * t_s + p0)
        fy += a1 * math.sin(self.swing_omega * t_s + p1)
        ft = np.array([fx, fy, fz])
        if self.draws.contact_amplitude_n > 0.0:
            if self.landing.step(t_s, self._foot_contact(data), vz):
                self.landing_t = t_s
                self.landings += 1
            if 0.0 <= t_s - self.landing_t < self.tether.contact_duration_s:
                ft += cable_contact_force_n(t_s - self.landing_t,
                                            self.draws.contact_amplitude_n,
                                            self.draws.contact_direction, self.tether)
        if self._event_on:
            fx, fy = self._event_push(t_s, self._foot_contact(data), vz)
            ft[0] += fx
            ft[1] += fy
        self.tether_force_n = ft
        mujoco.mj_applyFT(self.model, data, ft, self._zero3, np.array([ax, ay, az]), b, new)

    def _event_push(self, t_s: float, foot_contact: bool, vz: float) -> tuple[float, float]:
        """The cable's push per event (``contact_impulse_std_ns`` > 0): at each landing
        (:class:`LandingDetector`, the physics' contact) and, with ``contact_at_start``, when
        the seated body first rises faster than ``contact_min_sink_mps`` (the start push), a
        new impulse and direction are drawn; the half-sine force it gives now."""
        tc = self.tether
        if self._event_landing.step(t_s, foot_contact, vz):
            self._new_event(t_s, "landing")
        elif (tc.contact_at_start and not self._started and foot_contact
              and vz > tc.contact_min_sink_mps):
            self._new_event(t_s, "start_draped" if self.draws.start_draped else "start")
        if foot_contact and vz > tc.contact_min_sink_mps:
            self._started = True
        # the start drag: from the start push until the foot first leaves the floor
        dx = dy = 0.0
        if self._drag == 0 and self._started and self.draws.start_drag_n > 0.0:
            self._drag = 1
        if self._drag == 1:
            if foot_contact:
                fd, ad = self.draws.start_drag_n, self.draws.start_drag_angle_rad
                dx, dy = fd * math.cos(ad), fd * math.sin(ad)
            else:
                self._drag = 2
        t0, a, ux, uy = self._event
        dt = t_s - t0
        if not 0.0 <= dt < tc.contact_duration_s:
            return dx, dy
        f = a * math.sin(math.pi * dt / tc.contact_duration_s)
        return f * ux + dx, f * uy + dy

    def _new_event(self, t_s: float, kind: str) -> None:
        assert self._event_rng is not None
        std: float | None = None
        if kind == "landing":
            self._event_landings += 1
            if self._event_landings == 1 and self.tether.contact_first_landing_std_ns > 0.0:
                std = self.tether.contact_first_landing_std_ns
        j = draw_event_impulse_ns(self._event_rng, self.tether, kind, std)
        ang = float(self._event_rng.uniform(0.0, 2.0 * math.pi))
        self._event = (t_s, event_push_amplitude_n(j, self.tether), math.cos(ang), math.sin(ang))
        self.draws.events.append((t_s, kind, j, ang))

    def _foot_contact(self, data: mujoco.MjData) -> bool:
        """The foot touches the floor (the physics' contact list)."""
        n = data.ncon
        if n == 0:
            return False
        f, ft = self.idx.floor_geom, self.idx.foot_geom
        for g0, g1 in data.contact.geom[:n].tolist():
            if (g0 == f and g1 == ft) or (g1 == f and g0 == ft):
                return True
        return False

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "plant": self.cfg.name,
            "transit_friction": bool(self.friction.enabled),
            "rope_compliance": bool(self.rope.compliance_enabled),
            "tether": bool(self.tether.enabled),
        }
        if self.tether.enabled:
            out.update(self.draws.describe())
        return out
