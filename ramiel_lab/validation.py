"""Range checks of a composed config: the one place that says which values are physical.

The schemas (:mod:`ramiel_lab.config`) fix the keys and their types; this module fixes
their ranges: masses, inertias, lengths and rates positive, ranges ordered, the
controller's tension bounds inside the wire's, a trial's heights finite and positive,
and so on. :func:`validate_config` is called by ``ramiel-lab run`` before Hydra starts
(nothing is written) and again by :func:`ramiel_lab.runner.run_trial` before anything
moves, so library callers get the same checks. Every failure is a
:class:`~ramiel_lab.errors.ConfigError` with one line that names the key, the value and
the valid range, e.g. ``trial.commanded_height=inf must be finite and > 0 m``.

Trial and backend plugins add their own checks through a ``check_config(cfg)``
classmethod (see :meth:`ramiel_lab.trial.Trial.check_config`), written with the helpers
here (:func:`number`, :func:`numbers`, :func:`interval`, :func:`choice`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from .errors import ConfigError

__all__ = ["MAX_CONTROL_RATE_HZ", "MAX_SEED", "MIN_CONTROL_RATE_HZ",
           "Bound", "choice", "get", "interval", "joint_range", "number", "numbers",
           "pose_in_range", "seed_number", "slide_range", "text", "unit_of", "validate_config",
           "validate_controller", "validate_estimator", "validate_robot"]

#: a bound: a number, or (number, what it is), e.g. (230.0, "robot.wire.max_tension_n")
Bound = float | tuple[float, str]

_MISSING = object()

# longest suffix first: "_nm_per_a" before "_a"
_UNITS = sorted({
    "_kgm2": "kg m²", "_kg": "kg", "_m": "m", "_s": "s", "_n": "N", "_rad": "rad", "_hz": "Hz",
    "_a": "A", "_v": "V", "_ohm": "ohm", "_mps": "m/s", "_mps2": "m/s²", "_radps": "rad/s",
    "_deg": "deg", "_nm": "N m", "_nm_per_a": "N m/A", "_v_s_per_rad": "V s/rad",
    "_n_per_m": "N/m", "_ns_per_m": "N s/m", "_nm_per_rad": "N m/rad",
    "_nms_per_rad": "N m s/rad", "_per_s": "1/s",
}.items(), key=lambda kv: -len(kv[0]))


def unit_of(key: str) -> str:
    """The unit a key's name spells out (``robot.leg.mass_kg`` → ``kg``), or ''."""
    leaf = key.rsplit(".", 1)[-1]
    for suffix, unit in _UNITS:
        if leaf.endswith(suffix):
            return unit
    return ""


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    if isinstance(v, str):
        return repr(v)
    try:
        return repr(list(v)) if not isinstance(v, (int, bool)) else repr(v)
    except TypeError:
        return repr(v)


def _bound(b: Bound | None) -> tuple[float | None, str]:
    if b is None:
        return None, ""
    if isinstance(b, tuple):
        return float(b[0]), f"{b[0]:g} ({b[1]})"
    return float(b), f"{b:g}"


def _value(b: Bound) -> float:
    """The number of a bound (a bare number or ``(number, what it is)``)."""
    return float(b[0]) if isinstance(b, tuple) else float(b)


def _range_text(gt: Bound | None, ge: Bound | None, lt: Bound | None,
                le: Bound | None, unit: str, integer: bool) -> str:
    lo_v, lo_t = _bound(gt if gt is not None else ge)
    hi_v, hi_t = _bound(lt if lt is not None else le)
    u = f" {unit}" if unit else ""
    kind = "an integer " if integer else ""
    if lo_v is not None and hi_v is not None:
        left = "(" if gt is not None else "["
        right = ")" if lt is not None else "]"
        return f"{kind}in {left}{lo_t}, {hi_t}{right}{u}"
    if lo_v is not None:
        return f"{kind}{'>' if gt is not None else '>='} {lo_t}{u}"
    if hi_v is not None:
        return f"{kind}{'<' if lt is not None else '<='} {hi_t}{u}"
    return f"{kind}a finite number{u and ' (' + unit + ')'}"


def get(cfg: Any, key: str, default: Any = _MISSING) -> Any:
    """``cfg.<key>`` for a dotted key on a DictConfig, a dataclass or a dict."""
    node = cfg
    for part in key.split("."):
        # asked of the type: ``hasattr(dict_config, "__dataclass_fields__")`` looks the name
        # up as a config key, and OmegaConf formats an error for the miss (~0.1 ms each,
        # ~1,300 of them in one range check)
        kind = type(node)
        if isinstance(node, dict) or (hasattr(kind, "keys") and hasattr(kind, "get")
                                      and not hasattr(kind, "__dataclass_fields__")):
            if part not in node:
                if default is _MISSING:
                    raise ConfigError(f"missing config key {key!r}")
                return default
            node = node[part]
        else:
            if not hasattr(node, part):
                if default is _MISSING:
                    raise ConfigError(f"missing config key {key!r}")
                return default
            node = getattr(node, part)
    return node


def _as_float(key: str, v: Any, rng: str) -> float:
    if isinstance(v, bool) or v is None:
        raise ConfigError(f"{key}={_fmt(v)} must be a number: {rng}")
    try:
        return float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}={_fmt(v)} must be a number: {rng}") from None


def _check(key: str, shown: str, x: float, *, gt: Bound | None, ge: Bound | None,
           lt: Bound | None, le: Bound | None, unit: str, integer: bool,
           finite: bool, rng: str) -> None:
    if finite and not math.isfinite(x):
        raise ConfigError(f"{key}={shown} must be finite and {rng}")
    if math.isnan(x):
        raise ConfigError(f"{key}={shown} must be {rng}")
    if integer and x != int(x):
        raise ConfigError(f"{key}={shown} must be an integer {rng}")
    bad = ((gt is not None and not x > _value(gt))
           or (ge is not None and not x >= _value(ge))
           or (lt is not None and not x < _value(lt))
           or (le is not None and not x <= _value(le)))
    if bad:
        raise ConfigError(f"{key}={shown} must be {rng}")


def number(cfg: Any, key: str, *, gt: Bound | None = None, ge: Bound | None = None,
           lt: Bound | None = None, le: Bound | None = None, unit: str | None = None,
           integer: bool = False, finite: bool = True, optional: bool = False) -> float:
    """``cfg.<key>`` as a float, checked: finite (unless ``finite=False``), integer if
    asked, and within the bounds. ``optional``: an absent key is not checked (returns
    NaN)."""
    v = get(cfg, key, None if optional else _MISSING)
    if v is None and optional:
        return math.nan
    unit = unit_of(key) if unit is None else unit
    rng = _range_text(gt, ge, lt, le, unit, False)
    x = _as_float(key, v, rng)
    _check(key, _fmt(v), x, gt=gt, ge=ge, lt=lt, le=le, unit=unit, integer=integer,
           finite=finite, rng=rng)
    return x


def numbers(cfg: Any, key: str, n: int | None = None, *, gt: Bound | None = None,
            ge: Bound | None = None, lt: Bound | None = None,
            le: Bound | None = None, unit: str | None = None,
            what: str = "") -> list[float]:
    """``cfg.<key>``, a list of ``n`` finite numbers each within the bounds."""
    v = get(cfg, key)
    unit = unit_of(key) if unit is None else unit
    rng = _range_text(gt, ge, lt, le, unit, False)
    try:
        vals = list(v)
    except TypeError:
        vals = None
    if vals is None or (n is not None and len(vals) != n):
        raise ConfigError(f"{key}={_fmt(v)} must be a list of {n} numbers"
                          f"{' (' + what + ')' if what else ''}")
    out = []
    for i, item in enumerate(vals):
        x = _as_float(f"{key}[{i}]", item, rng)
        _check(key, _fmt(vals), x, gt=gt, ge=ge, lt=lt, le=le, unit=unit, integer=False,
               finite=True, rng=f"{rng} element-wise" if n != 1 else rng)
        out.append(x)
    return out


def interval(cfg: Any, key: str, *, within: tuple[Bound, Bound] | None = None,
             contains: tuple[float, str] | None = None, allow_empty: bool = False,
             unit: str | None = None) -> tuple[float, float]:
    """``cfg.<key>``, a range ``[lo, hi]``: two finite numbers, ``lo < hi`` (``lo <= hi``
    with ``allow_empty``), inside ``within`` and containing ``contains`` if given."""
    unit = unit_of(key) if unit is None else unit
    lo, hi = numbers(cfg, key, 2, unit=unit, what="[low, high]")
    shown = _fmt([lo, hi])
    u = f" {unit}" if unit else ""
    if not (lo <= hi if allow_empty else lo < hi):
        raise ConfigError(f"{key}={shown} must be ordered [low, high] with low "
                          f"{'<=' if allow_empty else '<'} high")
    if within is not None:
        (_, at), (_, bt) = _bound(within[0]), _bound(within[1])
        if lo < _value(within[0]) or hi > _value(within[1]):
            raise ConfigError(f"{key}={shown} must lie within [{at}, {bt}]{u}")
    if contains is not None:
        x, what = contains
        if not lo <= x <= hi:
            raise ConfigError(f"{key}={shown} must contain {x:g}{u} ({what})")
    return lo, hi


#: ``control_rate_hz`` range: below 100 Hz a 0.1 s stance phase is a handful of ticks and
#: the jig routine cannot recover its check pose (at 1 Hz it failed "check pose not
#: recovered", blaming the calibration); above 10 kHz no wire-module bus keeps up
MIN_CONTROL_RATE_HZ = 100.0
MAX_CONTROL_RATE_HZ = 10_000.0
#: seeds are stored as int64 (summary ``seed``, DESIGN.md §4): a larger one would run the
#: whole trial and then fail to be recorded
MAX_SEED = 2**63 - 1


def seed_number(cfg: Any, key: str) -> int:
    """``cfg.<key>``, an integer seed in [0, 2**63 - 1], checked exactly (a float would
    round 2**63 down into range)."""
    v = get(cfg, key)
    rng = f"an integer in [0, {MAX_SEED}] (2**63 - 1)"
    if isinstance(v, bool) or v is None:
        raise ConfigError(f"{key}={_fmt(v)} must be {rng}")
    if isinstance(v, int):
        x = v
    else:
        f = _as_float(key, v, rng)
        if not math.isfinite(f) or f != int(f):
            raise ConfigError(f"{key}={_fmt(v)} must be {rng}")
        x = int(f)
    if x < 0:
        raise ConfigError(f"{key}={_fmt(v)} must be >= 0 (an integer up to 2**63 - 1)")
    if x > MAX_SEED:
        raise ConfigError(f"{key}={_fmt(v)} must be <= {MAX_SEED} (2**63 - 1: seeds are "
                          "stored as int64)")
    return x


def choice(cfg: Any, key: str, choices: Iterable[str]) -> str:
    """``cfg.<key>``, one of ``choices``."""
    v = get(cfg, key)
    choices = list(choices)
    if str(v) not in choices:
        raise ConfigError(f"{key}={_fmt(v)} must be one of {', '.join(choices)}")
    return str(v)


def text(cfg: Any, key: str) -> str:
    """``cfg.<key>``, a non-empty string."""
    v = get(cfg, key)
    if v is None or not str(v).strip():
        raise ConfigError(f"{key}={_fmt(v)} must not be empty")
    return str(v)


# --------------------------------------------------------------------------- the robot

_HALF_PI = (math.pi / 2, "pi/2")
_NEG_HALF_PI = (-math.pi / 2, "-pi/2")


def validate_robot(cfg: Any) -> None:
    """Every physical parameter of ``cfg.robot`` (DESIGN.md §1, Table I)."""
    p = "robot"
    number(cfg, f"{p}.body.mass_kg", gt=0)
    numbers(cfg, f"{p}.body.inertia_kgm2", 3, gt=0, what="diagonal")
    numbers(cfg, f"{p}.body.com_m", 3)
    numbers(cfg, f"{p}.body.half_size_m", 3, gt=0)
    numbers(cfg, f"{p}.body.box_center_m", 3)
    numbers(cfg, f"{p}.body.imu_pos_m", 3)

    seated = (0.0, "the seated pose")
    interval(cfg, f"{p}.gimbal.roll_range_rad", within=(_NEG_HALF_PI, _HALF_PI), contains=seated)
    interval(cfg, f"{p}.gimbal.pitch_range_rad", within=(_NEG_HALF_PI, _HALF_PI),
             contains=seated)
    s_lo, s_hi = interval(cfg, f"{p}.gimbal.slide_range_m", within=(0.0, (math.inf, "")))
    for k in ("hinge_damping_nms_per_rad", "slide_damping_ns_per_m", "slide_friction_n"):
        number(cfg, f"{p}.gimbal.{k}", ge=0)
    number(cfg, f"{p}.gimbal.ring_mass_kg", gt=0)
    number(cfg, f"{p}.gimbal.ring_radius_m", gt=0)

    number(cfg, f"{p}.leg.mass_kg", gt=0)
    numbers(cfg, f"{p}.leg.inertia_kgm2", 3, gt=0, what="diagonal")
    top = number(cfg, f"{p}.leg.top_z_m")
    foot = number(cfg, f"{p}.leg.foot_z_m", lt=(top, f"{p}.leg.top_z_m"))
    number(cfg, f"{p}.leg.com_z_m", gt=(foot, f"{p}.leg.foot_z_m"), lt=(top, f"{p}.leg.top_z_m"))
    number(cfg, f"{p}.leg.pipe_half_width_m", gt=0)
    number(cfg, f"{p}.leg.foot_radius_m", gt=0)
    number(cfg, f"{p}.leg.foot_friction", ge=0)
    numbers(cfg, f"{p}.leg.foot_solref", 2, gt=0, unit="", what="time constant [s], damping ratio")

    ll = f"{p}.landing_legs"
    count = int(number(cfg, f"{ll}.count", ge=1, integer=True))
    az = get(cfg, f"{ll}.azimuth_deg")
    if len(list(az)) != count:
        raise ConfigError(f"{ll}.azimuth_deg has {len(list(az))} values but {ll}.count={count}")
    numbers(cfg, f"{ll}.azimuth_deg", count)
    number(cfg, f"{ll}.hinge_radius_m", gt=0)
    number(cfg, f"{ll}.hinge_z_m")
    number(cfg, f"{ll}.length_m", gt=0)
    number(cfg, f"{ll}.rest_angle_rad", ge=0, lt=_HALF_PI)
    number(cfg, f"{ll}.spring_stiffness_nm_per_rad", gt=0)
    number(cfg, f"{ll}.spring_damping_nms_per_rad", ge=0)
    interval(cfg, f"{ll}.range_rad")
    number(cfg, f"{ll}.mass_kg", gt=0)
    number(cfg, f"{ll}.foot_radius_m", gt=0)

    wires = list(get(cfg, f"{p}.wires"))
    if len(wires) != 6:
        raise ConfigError(f"{p}.wires must list 6 wires (0-2 extend the leg, 3-5 retract it), "
                          f"got {len(wires)}")
    for i in range(len(wires)):
        for k in ("body_anchor_m", "leg_anchor_m"):
            _numbers_item(wires[i], k, f"{p}.wires[{i}].{k}")

    w = f"{p}.wire"
    number(cfg, f"{w}.diameter_m", gt=0)
    f_max = number(cfg, f"{w}.max_tension_n", gt=0)
    number(cfg, f"{w}.breaking_tension_n", gt=(f_max, f"{w}.max_tension_n"))
    number(cfg, f"{w}.elongation_at_max_tension", ge=0, lt=1, unit="")
    number(cfg, f"{w}.solreflimit_timeconst_s", gt=0)
    number(cfg, f"{w}.solreflimit_dampratio", gt=0)
    number(cfg, f"{w}.spool_virtual_length_m", gt=0)

    m = f"{p}.motor"
    for k in ("supply_voltage_v", "current_limit_a", "torque_constant_nm_per_a",
              "back_emf_v_s_per_rad", "winding_resistance_ohm", "reduction",
              "pulley_radius_m"):
        number(cfg, f"{m}.{k}", gt=0)
    for k in ("rotor_inertia_kgm2", "spool_friction_n", "spool_damping_ns_per_m"):
        number(cfg, f"{m}.{k}", ge=0)
    number(cfg, f"{m}.encoder_counts_per_rev", ge=1, integer=True)

    seed_number(cfg, f"{p}.instance.seed")
    interval(cfg, f"{p}.instance.encoder_offset_range_m", allow_empty=True)
    interval(cfg, f"{p}.instance.initial_slack_range_m", within=(0.0, (math.inf, "")),
             allow_empty=True)
    number(cfg, f"{p}.seated_height_m", gt=0)
    number(cfg, f"{p}.seated_slide_m", ge=(s_lo, "the slide range"), le=(s_hi, "the slide range"))


def _numbers_item(node: Any, key: str, shown_key: str) -> None:
    v = get(node, key)
    try:
        vals = [float(x) for x in v]
    except (TypeError, ValueError):
        raise ConfigError(f"{shown_key}={_fmt(v)} must be a list of 3 numbers") from None
    if len(vals) != 3 or not all(math.isfinite(x) for x in vals):
        raise ConfigError(f"{shown_key}={_fmt(v)} must be 3 finite numbers (x, y, z) m")


def slide_range(cfg: Any) -> tuple[float, float]:
    lo, hi = get(cfg, "robot.gimbal.slide_range_m")
    return float(lo), float(hi)


def joint_range(cfg: Any) -> tuple[list[float], list[float]]:
    """(q_min, q_max) of (roll, pitch, slide) from ``cfg.robot.gimbal``."""
    g = "robot.gimbal"
    r, pt, s = (list(get(cfg, f"{g}.{k}")) for k in
                ("roll_range_rad", "pitch_range_rad", "slide_range_m"))
    return [float(r[0]), float(pt[0]), float(s[0])], [float(r[1]), float(pt[1]), float(s[1])]


def pose_in_range(cfg: Any, key: str) -> list[float]:
    """``cfg.<key>``: a joint pose (roll rad, pitch rad, slide m) inside the joint range."""
    q = numbers(cfg, key, 3, unit="", what="roll rad, pitch rad, slide m")
    lo, hi = joint_range(cfg)
    if any(x < a or x > b for x, a, b in zip(q, lo, hi, strict=True)):
        raise ConfigError(f"{key}={_fmt(q)} is outside the joint range {lo}..{hi} "
                          "(robot.gimbal)")
    return q


# --------------------------------------------------------------------------- controller

_HOP_POSITIVE = ("phase_threshold_m", "touchdown_threshold_m", "ff_force_n", "f_slide_max_n",
                 "push_force_n", "land_kd_ns_per_m", "land_descent_mps",
                 "seated_slide_tol_m", "seated_speed_mps")
_HOP_NONNEG = ("min_flight_s", "min_stance_s", "liftoff_min_speed_mps", "kp_att_nm_per_rad",
               "kd_att_nms_per_rad", "k_energy", "stance_min_force_n", "kp_slide_n_per_m",
               "kd_slide_ns_per_m", "kp_leg_nm_per_rad", "kd_leg_nms_per_rad", "k_foot_s",
               "k_vel_s", "k_pos_per_s", "v_des_max_mps", "align_time_s", "push_time_s",
               "land_min_force_n", "land_leg_hold_m", "seated_hold_s", "sit_time_s",
               "endstop_guard_m", "endstop_k_n_per_m", "k_wire_ns_per_m", "k_slack_per_s",
               "slack_close_max_mps", "slack_deadband_m", "wire_extra_max_n",
               "energy_adapt_gain", "energy_adapt_deadband", "energy_adapt_max_j")
_STAND_POSITIVE = ("slide_kp_n_per_m", "slide_kd_ns_per_m", "lqr_r_per_nm2",
                   "max_attitude_torque_nm")
_STAND_NONNEG = ("slide_ki_n_per_m_s", "slide_ff_ramp_s", "lqr_q_leg_per_rad2",
                 "lqr_q_body_per_rad2", "lqr_q_leg_rate", "lqr_q_body_rate",
                 "lqr_q_joint_integral", "joint_kp_nm_per_rad", "joint_kd_nms_per_rad",
                 "madgwick_beta_standing", "rate_filter_tc_s")


def validate_controller(cfg: Any) -> None:
    """``cfg.controller``: the tension QP inside the wire's limits, gains with their
    physical signs. Needs a valid ``cfg.robot``."""
    from .control.tension import solver_names

    c = "controller"
    choice(cfg, f"{c}.qp.solver", solver_names())
    f_wire = float(get(cfg, "robot.wire.max_tension_n"))
    f_min = number(cfg, f"{c}.qp.f_min_n", ge=0, lt=(f_wire, "robot.wire.max_tension_n"))
    # robot.wire.max_tension_n is the one wire limit; the QP may only stay below it
    f_max = number(cfg, f"{c}.qp.f_max_n", gt=(f_min, f"{c}.qp.f_min_n"),
                   le=(f_wire, "robot.wire.max_tension_n"))
    number(cfg, f"{c}.qp.eq_tol", gt=0, unit="")
    numbers(cfg, f"{c}.qp.fallback_weights", 3, gt=0, unit="", what="roll, pitch, slide")
    number(cfg, f"{c}.qp.fallback_reg", gt=0, unit="")
    number(cfg, f"{c}.pretension_n", ge=(f_min, f"{c}.qp.f_min_n"),
           le=(f_max, f"{c}.qp.f_max_n"))
    number(cfg, f"{c}.pretension_s", gt=0)
    number(cfg, f"{c}.gyro_bias_s", ge=0)
    number(cfg, f"{c}.stale_residual_m", gt=0)

    s_lo, s_hi = slide_range(cfg)
    h = f"{c}.hop"
    if get(cfg, h, None) is not None:
        x0 = number(cfg, f"{h}.x0_m", gt=(s_lo, "robot.gimbal.slide_range_m"),
                    lt=(s_hi, "robot.gimbal.slide_range_m"))
        for k in _HOP_POSITIVE:
            number(cfg, f"{h}.{k}", gt=0, optional=True)
        for k in _HOP_NONNEG:
            number(cfg, f"{h}.{k}", ge=0, optional=True)
        number(cfg, f"{h}.phase_threshold_m", gt=0, lt=(x0 - s_lo, "x0_m - the slide's low end"),
               optional=True)
        number(cfg, f"{h}.max_foot_angle_rad", ge=0, lt=_HALF_PI, optional=True)
        number(cfg, f"{h}.align_slide_force_n", optional=True)
    st = f"{c}.stand"
    if get(cfg, st, None) is not None:
        for k in _STAND_POSITIVE:
            number(cfg, f"{st}.{k}", gt=0, optional=True)
        for k in _STAND_NONNEG:
            number(cfg, f"{st}.{k}", ge=0, unit="", optional=True)


def validate_estimator(cfg: Any) -> None:
    """``cfg.estimator``: noise levels positive, implementations known."""
    e = "estimator"
    choice(cfg, f"{e}.implementation", ("fast", "filterpy"))
    choice(cfg, f"{e}.attitude_implementation", ("lean", "ahrs"))
    numbers(cfg, f"{e}.process_noise_q_rad_rad_m_per_sqrt_s", 3, ge=0, unit="")
    numbers(cfg, f"{e}.process_noise_qd_radps_radps_mps_per_sqrt_s", 3, ge=0, unit="")
    number(cfg, f"{e}.wire_length_std_m", gt=0)
    number(cfg, f"{e}.wire_speed_std_mps", gt=0)
    number(cfg, f"{e}.touchdown_downweight_s", ge=0)
    number(cfg, f"{e}.downweight_factor", ge=1, unit="")
    number(cfg, f"{e}.slack_tension_threshold_n", ge=0)
    numbers(cfg, f"{e}.initial_std_q_rad_rad_m", 3, gt=0, unit="")
    numbers(cfg, f"{e}.initial_std_qd_radps_radps_mps", 3, gt=0, unit="")
    number(cfg, f"{e}.madgwick_beta", ge=0, unit="1/s")
    number(cfg, f"{e}.t265_latency_s", ge=0, lt=1)
    number(cfg, f"{e}.t265_origin_height_m", ge=0, lt=2)


def validate_plant(cfg: Any) -> None:
    """``cfg.plant`` (absent = the defaults): scales positive, noise levels and losses
    non-negative, rates positive."""
    if get(cfg, "plant", None) is None:
        return
    p = "plant"
    for k in ("body_mass_scale", "leg_mass_scale", "inertia_scale", "rotor_inertia_scale",
              "landing_spring_scale"):
        number(cfg, f"{p}.{k}", gt=0, unit="")
    number(cfg, f"{p}.anchor_error_m", ge=0, lt=0.02)
    number(cfg, f"{p}.command_delay_ticks", ge=0, le=100, integer=True, unit="")
    s = f"{p}.sensors"
    for k in ("encoder_noise_m", "encoder_speed_noise_mps", "current_noise_a",
              "imu_acc_noise_std_mps2", "imu_gyro_noise_std_radps", "imu_acc_bias_std_mps2",
              "imu_gyro_bias_std_radps", "t265_latency_s", "t265_pos_noise_std_m",
              "t265_vel_noise_std_mps", "t265_vel_bias_std_mps",
              "t265_pos_drift_mps_per_sqrt_s", "t265_att_noise_std_rad"):
        number(cfg, f"{s}.{k}", ge=0)
    # the simulated sensors are read on control ticks, so a rate above the fastest
    # control loop buys nothing (and 1e12 Hz made the T265 model queue samples without end)
    number(cfg, f"{s}.imu_rate_hz", gt=0, le=MAX_CONTROL_RATE_HZ, unit="Hz")
    number(cfg, f"{s}.t265_rate_hz", gt=0, le=MAX_CONTROL_RATE_HZ, unit="Hz")
    f = f"{p}.transit_friction"
    number(cfg, f"{f}.mu", ge=0, lt=2, unit="")
    number(cfg, f"{f}.wrap_angle_rad", ge=0, le=2 * math.pi)
    number(cfg, f"{f}.viscous_ns_per_m", ge=0, unit="N s/m")
    number(cfg, f"{f}.coulomb_n", ge=0, lt=100, unit="N")
    number(cfg, f"{f}.smooth_speed_mps", gt=0)
    number(cfg, f"{f}.stribeck_mu", ge=0, lt=2, unit="")
    number(cfg, f"{f}.stribeck_speed_mps", gt=0, unit="m/s")
    number(cfg, f"{p}.rope.elongation_at_max_tension", gt=0, lt=0.1, unit="")
    number(cfg, f"{p}.rope.damping_ratio", ge=0, unit="")
    t = f"{p}.tether"
    numbers(cfg, f"{t}.anchor_m", 3)
    number(cfg, f"{t}.length_m", gt=0)
    number(cfg, f"{t}.stiffness_n_per_m", ge=0, unit="N/m")
    number(cfg, f"{t}.damping_ns_per_m", ge=0, unit="N s/m")
    number(cfg, f"{t}.mass_kg_per_m", ge=0, unit="kg/m")
    numbers(cfg, f"{t}.attach_body_m", 3)
    number(cfg, f"{t}.anchor_offset_std_m", ge=0, lt=2)
    number(cfg, f"{t}.swing_force_std_n", ge=0, lt=100, unit="N")
    number(cfg, f"{t}.contact_force_std_n", ge=0, lt=500, unit="N")
    number(cfg, f"{t}.contact_duration_s", gt=0, le=1.0)
    number(cfg, f"{t}.contact_min_air_s", ge=0)
    number(cfg, f"{t}.contact_min_sink_mps", ge=0)
    number(cfg, f"{t}.contact_impulse_std_ns", ge=0, lt=50, unit="N s")
    number(cfg, f"{t}.contact_impulse_max_ns", ge=0, lt=50, unit="N s")
    number(cfg, f"{t}.contact_start_impulse_max_ns", ge=0, lt=50, unit="N s")
    number(cfg, f"{t}.contact_start_draped_prob", ge=0, le=1)
    number(cfg, f"{t}.contact_first_landing_std_ns", ge=0, lt=50, unit="N s")
    number(cfg, f"{t}.start_drag_force_std_n", ge=0, lt=50, unit="N")
    number(cfg, f"{t}.start_drag_force_max_n", ge=0, lt=50, unit="N")


# --------------------------------------------------------------------------- all of it


def validate_config(cfg: Any, *, trial_cls: type | None = None,
                    backend_cls: type | None = None) -> None:
    """Check every range of a composed config; raise :class:`ConfigError` (one line, the
    key and its valid range) at the first bad value. The trial and backend plugins are
    looked up from ``cfg`` unless given, and their ``check_config`` runs too."""
    from .registry import load_backend, load_trial

    number(cfg, "control_rate_hz", ge=MIN_CONTROL_RATE_HZ, le=MAX_CONTROL_RATE_HZ, unit="Hz")
    seed_number(cfg, "seed")
    text(cfg, "results_dir")
    text(cfg, "calibration")
    validate_robot(cfg)
    validate_controller(cfg)
    validate_estimator(cfg)
    validate_plant(cfg)
    trial_cls = trial_cls or load_trial(str(get(cfg, "trial.name")))
    backend_cls = backend_cls or load_backend(str(get(cfg, "backend.name")))
    for cls in (trial_cls, backend_cls):
        check = getattr(cls, "check_config", None)
        if check is not None:
            check(cfg)
