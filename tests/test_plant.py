"""The simulated plant that is not the model (issue 9, plugins/mujoco/plant.py).

Transit-point friction against the capstan formula and in simulation (rope force at the
leg vs the motor force while a spool winds in / pays out against a held leg); the rope's
stretch at maximum tension under ``plant=lab`` (Table I: ~1 %); the power-cable tether
(function and in simulation); the robot as built (masses, anchors, rotor inertia) and the
trials under a perturbed plant with the nominal gains.

Every simulation here is real MuJoCo physics through the MuJoCo backend.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import compose_config
from ramiel_lab_plugins.mujoco import MujocoBackend
from ramiel_lab_plugins.mujoco.plant import (
    LandingDetector,
    cable_contact_force_n,
    capstan_ratio,
    draw_event_impulse_ns,
    event_push_amplitude_n,
    friction_coefficient,
    plant_robot,
    rope_stiffness_n_per_m,
    tether_force_n,
    transit_friction_force_n,
    transit_friction_slope_ns_per_m,
)

from ramiel_lab.backend import Command
from ramiel_lab.robot import N_WIRES, robot_params
from ramiel_lab.runner import run_trial
from ramiel_lab.schemas import PlantConfig, TetherConfig, TransitFrictionConfig, plant_config


def _backend(overrides: list[str], seed: int = 0) -> MujocoBackend:
    cfg = compose_config(overrides)
    be = MujocoBackend(cfg.backend, robot_params(cfg.robot), control_rate_hz=1000.0,
                       rng=np.random.default_rng(seed), plant=cfg.plant)
    be.connect()
    return be


# --------------------------------------------------------------------------- friction


def test_capstan_formula_hand_values():
    """F = -T (exp(mu theta tanh(v/vs)) - 1) - c v, values computed by hand."""
    cfg = TransitFrictionConfig(enabled=True, mu=0.2, wrap_angle_rad=math.pi / 2,
                                viscous_ns_per_m=2.0, smooth_speed_mps=0.01)
    # mu theta = 0.314159; exp(+-0.314159) = 1.369107 / 0.730403; tanh(100) = 1 to 1e-16
    f = transit_friction_force_n([100.0, 100.0, 100.0, 0.0], [1.0, -1.0, 0.0, 1.0], cfg)
    np.testing.assert_allclose(f, [-100 * 0.369107 - 2.0,  # winding in: the motor drags
                                   +100 * 0.269597 + 2.0,  # paying out: the leg drags
                                   0.0,  # at rest (tanh smoothing): no friction
                                   -2.0], atol=1e-4)  # slack rope: viscous only
    # the motor side of a rope wound in at speed carries T exp(mu theta)
    assert capstan_ratio(1.0, cfg) == pytest.approx(1.369107, abs=1e-6)
    assert capstan_ratio(-1.0, cfg) == pytest.approx(0.730403, abs=1e-6)
    # a wider wrap grows the ratio exponentially: theta = pi gives exp(0.628318)
    wide = TransitFrictionConfig(enabled=True, mu=0.2, wrap_angle_rad=math.pi)
    assert capstan_ratio(1.0, wide) == pytest.approx(1.874457, abs=1e-6)
    assert transit_friction_force_n(100.0, 1.0, wide) == pytest.approx(-87.4457, abs=1e-3)
    # a rope pushes no rope: negative "tension" counts as slack
    assert transit_friction_force_n(-50.0, 1.0, cfg) == pytest.approx(-2.0)
    # half way into the smoothing band, tanh(0.5) = 0.462117
    assert capstan_ratio(0.005, cfg) == pytest.approx(math.exp(0.314159 * 0.462117), rel=1e-5)
    # a tension-independent drag F_c tanh(v/vs): also on a slack rope
    drag = TransitFrictionConfig(enabled=True, mu=0.0, coulomb_n=5.0, smooth_speed_mps=0.01)
    np.testing.assert_allclose(transit_friction_force_n([0.0, 0.0, 0.0], [1.0, -1.0, 0.005],
                                                        drag), [-5.0, 5.0, -5.0 * 0.462117],
                               atol=1e-5)
    # switched off: nothing, whatever mu says
    off = TransitFrictionConfig(enabled=False, mu=0.5, viscous_ns_per_m=3.0)
    np.testing.assert_array_equal(transit_friction_force_n([100.0], [1.0], off), [0.0])


def test_friction_slope_is_the_derivative():
    """The implicit part handed to MuJoCo (dof damping) is -dF/dv."""
    cfg = TransitFrictionConfig(enabled=True, mu=0.3, wrap_angle_rad=1.5708,
                                viscous_ns_per_m=1.5, smooth_speed_mps=0.02, coulomb_n=4.0)
    v = np.linspace(-0.1, 0.1, 41)
    h = 1e-7
    num = -(transit_friction_force_n(150.0, v + h, cfg)
            - transit_friction_force_n(150.0, v - h, cfg)) / (2 * h)
    np.testing.assert_allclose(transit_friction_slope_ns_per_m(150.0, v, cfg), num, rtol=1e-6)


def test_stribeck_friction_hand_values():
    """μ(v) = μ + μ_S exp(−(v/v_S)²): μ + μ_S at rest, falling to μ when fast; the capstan
    ratio uses μ(v); with μ_S = 0 nothing changes."""
    cfg = TransitFrictionConfig(enabled=True, mu=0.1, stribeck_mu=0.3, stribeck_speed_mps=0.5,
                                wrap_angle_rad=math.pi / 2, smooth_speed_mps=0.01)
    np.testing.assert_allclose(friction_coefficient([0.0, 0.5, -0.5, 1.0, 5.0], cfg),
                               [0.4, 0.1 + 0.3 * math.exp(-1), 0.1 + 0.3 * math.exp(-1),
                                0.1 + 0.3 * math.exp(-4), 0.1], atol=1e-9)
    # slow (0.1 m/s, tanh = 1): mu 0.1 + 0.3 exp(-0.04) = 0.388237; fast (5 m/s): 0.1
    assert capstan_ratio(0.1, cfg) == pytest.approx(math.exp(0.388237 * math.pi / 2), rel=1e-6)
    assert capstan_ratio(5.0, cfg) == pytest.approx(math.exp(0.1 * math.pi / 2), rel=1e-9)
    assert transit_friction_force_n(100.0, 5.0, cfg) == pytest.approx(
        -100.0 * (math.exp(0.1 * math.pi / 2) - 1.0), rel=1e-9)
    # the relative loss at the leg falls with speed (why the harder jump loses less)
    r = [capstan_ratio(v, cfg) for v in (0.2, 0.5, 1.0, 2.0)]
    assert r == sorted(r, reverse=True)
    flat = TransitFrictionConfig(enabled=True, mu=0.1, stribeck_mu=0.0, wrap_angle_rad=1.5708)
    assert capstan_ratio(0.3, flat) == pytest.approx(math.exp(0.1 * 1.5708), rel=1e-12)


def test_stribeck_slope_is_the_derivative_where_positive():
    """The implicit damping is −dF/dv where that is positive and 0 on the falling branch
    of the Stribeck curve (that part stays explicit)."""
    cfg = TransitFrictionConfig(enabled=True, mu=0.05, stribeck_mu=0.5, stribeck_speed_mps=0.3,
                                wrap_angle_rad=1.5708, smooth_speed_mps=0.01,
                                viscous_ns_per_m=0.5)
    v = np.linspace(-1.0, 1.0, 201)
    h = 1e-7
    num = -(transit_friction_force_n(150.0, v + h, cfg)
            - transit_friction_force_n(150.0, v - h, cfg)) / (2 * h)
    got = transit_friction_slope_ns_per_m(150.0, v, cfg)
    np.testing.assert_allclose(got, np.maximum(num, 0.0), rtol=1e-5, atol=1e-4)
    assert (num < 0).any()  # the falling branch exists at these values


def test_plant_step_matches_the_stribeck_formula():
    """The per-step float arithmetic of Plant.apply against the numpy formula, Stribeck on:
    the spool force it writes is the formula's at the spool speeds and rope forces."""
    be = _backend(["plant=lab", "plant.transit_friction.stribeck_mu=0.4",
                   "plant.transit_friction.stribeck_speed_mps=0.6"])
    try:
        be.enable()
        be.command(Command.tensions(np.full(N_WIRES, 60.0)))
        for _ in range(50):
            be.step()
        d, ix, pl = be.data, be.idx, be.plant
        assert pl is not None
        tension = d.sensordata[ix.tension_adr].copy()
        v = d.qvel[ix.spool_dof].copy()
        pl.clear(d)
        pl.apply(d)
        f = transit_friction_force_n(tension, v, be.plant_cfg.transit_friction)
        slope = transit_friction_slope_ns_per_m(tension, v, be.plant_cfg.transit_friction)
        damp = be.model.dof_damping[ix.spool_dof]
        np.testing.assert_allclose(damp - pl.base_damping, slope, rtol=1e-9, atol=1e-9)
        # qfrc holds f plus the passive-damping correction of the last step's slope
        assert np.all(np.isfinite(d.qfrc_applied[ix.spool_dof]))
        np.testing.assert_allclose(pl.motor_side_tension_n,
                                   tension * capstan_ratio(v, be.plant_cfg.transit_friction),
                                   rtol=1e-9)
        assert np.any(np.abs(f) > 0)
    finally:
        be.shutdown()


def _held_wire_tensions(be: MujocoBackend, slide_speed_mps: float) -> tuple[float, float]:
    """Wire 0 (a lifting wire) commanded 100 N against a leg held by the jig, while the jig
    moves the slide from 0.3 m at ``slide_speed_mps`` (+: the lifting wire shortens, its
    spool winds in). Rope force at the leg (truth) and at the motor side, averaged over
    the steady middle of the move."""
    q = np.array([0.0, 0.0, 0.3 if slide_speed_mps > 0 else 0.5])
    be.attach_jig(q)
    be.enable()
    cmd = np.full(N_WIRES, 5.0)  # take up every wire's slack gently
    be.command(Command.tensions(cmd))
    for _ in range(400):
        be.step()
    for f in np.linspace(5.0, 100.0, 50):
        cmd[0] = f
        be.command(Command.tensions(cmd))
        be.step()
    be.step()  # the last command's transport delay (one tick)
    leg, motor = [], []
    dt = be.model.opt.timestep
    for k in range(2000):  # 1 s: 0.2 m of slide, the jig moved every physics step
        q[2] += slide_speed_mps * dt
        be.move_jig(q)
        be.physics_steps(1)
        if k >= 600:
            tr = be.truth()
            leg.append(tr.wire_tension_n[0])
            motor.append(tr.motor_side_tension_n[0])
    assert be.faults == () and be.warning_counts() == {}
    return float(np.mean(leg)), float(np.mean(motor))


@pytest.mark.parametrize("direction", ["winding_in", "paying_out"])
def test_friction_in_simulation(direction):
    """The commanded tension is the motor side; the leg sees T_motor exp(-+mu theta).
    Measured (mu = 0.2, theta = pi/2, no viscous): winding in 73.0 N at the leg, paying out
    136.9 N, against 100 N commanded; without friction 99.95 N (the spool's 0.05 N)."""
    speed = 0.2 if direction == "winding_in" else -0.2
    mt = 0.2 * math.pi / 2
    fr = ["plant.transit_friction.enabled=true", "plant.transit_friction.mu=0.2",
          f"plant.transit_friction.wrap_angle_rad={math.pi / 2}",
          "plant.transit_friction.viscous_ns_per_m=0.0"]
    be = _backend(fr)
    try:
        leg, motor = _held_wire_tensions(be, speed)
    finally:
        be.shutdown()
    be0 = _backend([])
    try:
        leg0, _ = _held_wire_tensions(be0, speed)
    finally:
        be0.shutdown()
    print(f"\n{direction}: leg {leg:.2f} N, motor side {motor:.2f} N (100 commanded); "
          f"no friction {leg0:.2f} N")
    assert motor == pytest.approx(100.0, abs=1.0)  # the motor side is what was commanded
    expected = 100.0 * math.exp(-mt if speed > 0 else mt)
    assert leg == pytest.approx(expected, rel=0.02)
    assert leg0 == pytest.approx(100.0, abs=0.5)


# --------------------------------------------------------------------------- rope


def test_rope_stiffness_formula():
    cfg = PlantConfig().rope
    assert rope_stiffness_n_per_m(0.5, 230.0, cfg) == pytest.approx(230.0 / 0.005)


def test_rope_stretch_at_max_tension_under_plant_lab():
    """Table I: ~1 % at 230 N. 50 A on each wire against a held leg at three poses of
    different wire lengths (0.20-1.04 m): the stretch over the path is 0.8-1.2 %.
    Measured 1.000 % on every wire at every pose (stretch 2.2-10.4 mm)."""
    # friction off: near rest it holds the rope like stiction (the leg side anywhere
    # within exp(+-mu theta) of the motor force), which is not what Table I measures
    be = _backend(["plant=lab", "plant.tether.enabled=false",
                   "plant.transit_friction.enabled=false"])
    el, stretch = [], []
    try:
        for q in ([0.0, 0.0, 0.0], [0.0, 0.0, 0.8], [0.6, -0.6, 0.7]):
            be.attach_jig(np.array(q))
            be.enable()
            cur = np.zeros(N_WIRES)
            for i in range(N_WIRES):
                cur[:] = 0.0
                cur[i] = 1.0
                be.command(Command.currents(cur))
                for _ in range(300):
                    be.step()
                for a in np.linspace(1.0, 50.0, 50):
                    cur[i] = a
                    be.command(Command.currents(cur))
                    be.step()
                for _ in range(150):
                    be.step()
                tr = be.read().truth
                assert tr.wire_tension_n[i] == pytest.approx(230.0, abs=1.5)
                path = tr.wire_path_m[i]
                stretch.append(tr.winding_m[i] + path - be.idx.l_ref_m[i])
                el.append(stretch[-1] / path)
                be.command(Command.zero())
                for _ in range(50):
                    be.step()
            be.disable()
        assert be.warning_counts() == {} and be.faults == ()
    finally:
        be.shutdown()
    el_a = np.asarray(el)
    print(f"\nelongation at 230 N: {el_a.min() * 100:.3f}-{el_a.max() * 100:.3f} %, stretch "
          f"{min(stretch) * 1e3:.2f}-{max(stretch) * 1e3:.2f} mm")
    assert np.all((el_a > 0.008) & (el_a < 0.012)), el_a


# --------------------------------------------------------------------------- tether


def test_tether_force_hand_values():
    t = TetherConfig(enabled=True, anchor_m=[0.0, 0.0, 2.0], length_m=1.7,
                     stiffness_n_per_m=300.0, damping_ns_per_m=10.0, mass_kg_per_m=0.15)
    w = 0.15 * 9.81
    hang = [0.0, 0.0, 2.0]
    # slack, straight below: the body carries (L - h)/2 = 0.1 m of cable
    np.testing.assert_allclose(tether_force_n([0, 0, 0.5], [0, 0, 0], hang, t),
                               [0.0, 0.0, -0.1 * w], atol=1e-12)
    # slack, 0.3 m to the side: plus half the span's weight, towards the hanging point
    np.testing.assert_allclose(tether_force_n([0.3, 0, 0.5], [0, 0, 0], hang, t),
                               [-0.15 * w, 0.0, -0.1 * w], atol=1e-12)
    # close below the hanging point (a jump's apex): nearly half the cable hangs on it
    np.testing.assert_allclose(tether_force_n([0, 0, 1.9], [0, 0, 0], hang, t),
                               [0.0, 0.0, -0.8 * w], atol=1e-12)
    # straight below and taut (2 cm over): the spring, and no cable hangs on the body
    np.testing.assert_allclose(tether_force_n([0, 0, 0.28], [0, 0, 0], hang, t),
                               [0.0, 0.0, 300.0 * 0.02], atol=1e-9)
    # taut: 1.0 m to the side, r = 1.80278 > 1.7: a spring along the cable
    a = np.array([1.0, 0.0, 0.5])
    r = math.hypot(1.0, 1.5)
    u = (np.array(hang) - a) / r
    slack_part = np.array([-0.5 * w, 0.0, -0.1 * w])
    np.testing.assert_allclose(tether_force_n(a, [0, 0, 0], hang, t),
                               slack_part + 300.0 * (r - 1.7) * u, atol=1e-9)
    # moving away at 0.5 m/s adds the damper; moving in fast enough, it only goes slack
    np.testing.assert_allclose(tether_force_n(a, -0.5 * u, hang, t),
                               slack_part + (300.0 * (r - 1.7) + 5.0) * u, atol=1e-9)
    np.testing.assert_allclose(tether_force_n(a, 10.0 * u, hang, t), slack_part, atol=1e-9)
    np.testing.assert_array_equal(
        tether_force_n(a, [0, 0, 0], hang, TetherConfig(enabled=False)), np.zeros(3))


def test_cable_contact_force_hand_values():
    """The cable's push after a landing: a half-sine A sin(pi t / T) along the (normalised)
    direction, zero before, after and with the tether off."""
    t = TetherConfig(enabled=True, contact_force_std_n=10.0, contact_duration_s=0.1)
    d = [3.0, -4.0]  # normalised to (0.6, -0.8)
    np.testing.assert_allclose(cable_contact_force_n(0.05, 20.0, d, t), [12.0, -16.0, 0.0],
                               atol=1e-12)  # the peak, at T/2
    s = math.sin(math.pi * 0.025 / 0.1)  # 0.707107
    np.testing.assert_allclose(cable_contact_force_n(0.025, 20.0, d, t),
                               [12.0 * s, -16.0 * s, 0.0], atol=1e-12)
    for tt in (-0.01, 0.1, 0.5, math.inf):
        np.testing.assert_array_equal(cable_contact_force_n(tt, 20.0, d, t), np.zeros(3))
    np.testing.assert_array_equal(
        cable_contact_force_n(0.05, 20.0, d, TetherConfig(enabled=False)), np.zeros(3))
    np.testing.assert_array_equal(cable_contact_force_n(0.05, 0.0, d, t), np.zeros(3))


def test_event_impulse_is_bounded_and_integrates():
    """A per-event push: impulse |N(0, std)| capped at the cable's bound (landing) or its
    weight-only bound (start); the half-sine of that peak integrates to the impulse."""
    t = TetherConfig(enabled=True, contact_impulse_std_ns=5.0, contact_impulse_max_ns=1.0,
                     contact_start_impulse_max_ns=0.25, contact_duration_s=0.1)
    rng = np.random.default_rng(0)
    land = [draw_event_impulse_ns(rng, t, "landing") for _ in range(2000)]
    start = [draw_event_impulse_ns(rng, t, "start") for _ in range(2000)]
    assert max(land) == pytest.approx(1.0) and min(land) >= 0.0
    assert max(start) == pytest.approx(0.25)
    small = TetherConfig(enabled=True, contact_impulse_std_ns=0.1, contact_impulse_max_ns=1.0)
    js = np.array([draw_event_impulse_ns(rng, small) for _ in range(4000)])
    assert js.mean() == pytest.approx(0.1 * math.sqrt(2 / math.pi), rel=0.05)  # |N| mean
    a = event_push_amplitude_n(0.8, t)
    tt = np.linspace(0.0, 0.1, 10001)
    assert np.trapezoid(a * np.sin(np.pi * tt / 0.1), tt) == pytest.approx(0.8, rel=1e-6)


def test_event_pushes_drawn_per_landing():
    """The plant draws a new impulse and direction at every landing and once at the start
    push (contact_at_start), each a half-sine over contact_duration_s, none in between."""
    be = _backend(["plant=lab", "plant.tether.contact_impulse_std_ns=0.5",
                   "plant.tether.contact_at_start=true"], seed=3)
    try:
        pl = be.plant
        assert pl is not None
        dur = pl.tether.contact_duration_s
        # seated, then the start push (body rising), a flight, two landings
        f_seat = pl._event_push(0.0, True, 0.0)
        f_start = pl._event_push(0.5, True, 1.0)
        f_mid = pl._event_push(0.5 + dur / 2, True, 1.5)
        f_after = pl._event_push(0.5 + dur + 0.01, True, 1.5)
        pl._event_push(0.8, False, 2.0)  # lift-off
        f_land1 = pl._event_push(1.2, True, -2.0)
        f_land1_mid = pl._event_push(1.2 + dur / 2, True, -1.0)
        pl._event_push(1.5, False, 2.0)
        pl._event_push(1.9, True, -2.0)
        f_land2_mid = pl._event_push(1.9 + dur / 2, True, -1.0)
        ev = pl.draws.events
        assert [e[1] for e in ev] == ["start", "landing", "landing"], ev
        assert f_seat == (0.0, 0.0) and f_after == (0.0, 0.0)
        assert f_start == (0.0, 0.0)  # sin(0) at the event itself
        for (_t0, _k, j, ang), f in zip(ev, (f_mid, f_land1_mid, f_land2_mid), strict=True):
            peak = event_push_amplitude_n(j, pl.tether)
            np.testing.assert_allclose(f, (peak * math.cos(ang), peak * math.sin(ang)),
                                       rtol=1e-9, atol=1e-12)
        assert ev[0][2] <= pl.tether.contact_start_impulse_max_ns
        assert len({e[2] for e in ev}) == 3 and len({e[3] for e in ev}) == 3  # each its own
        assert f_land1 == (0.0, 0.0) or abs(f_land1[0]) < 1e-9
        assert pl.describe()["tether_events"][1][1] == "landing"
    finally:
        be.shutdown()
    # off (std 0): no event stream, no draws
    be = _backend(["plant=lab", "plant.tether.contact_impulse_std_ns=0"])
    try:
        assert be.plant is not None and not be.plant._event_on
    finally:
        be.shutdown()


def _event_sequence(pl, dur: float) -> list[tuple[float, float]]:
    """The start push, a flight and two landings through ``Plant._event_push``: the
    forces at a few instants (seated, mid-start, late in the start stance, in flight,
    mid-landing 1, mid-landing 2)."""
    out = [pl._event_push(0.0, True, 0.0), pl._event_push(0.5, True, 1.0)]
    out.append(pl._event_push(0.5 + dur / 2, True, 1.5))
    out.append(pl._event_push(0.75, True, 1.5))  # start stance, after the push's contact
    out.append(pl._event_push(0.8, False, 2.0))  # lift-off
    pl._event_push(1.2, True, -2.0)
    out.append(pl._event_push(1.2 + dur / 2, True, -1.0))
    pl._event_push(1.5, False, 2.0)
    pl._event_push(1.9, True, -2.0)
    out.append(pl._event_push(1.9 + dur / 2, True, -1.0))
    return out


def test_first_landing_spread_and_start_drag():
    """The two candidate structures of docs/plant.md 'Item 3, again' (both off in
    plant=lab): ``contact_first_landing_std_ns`` scales only the first landing's draw
    (the same normal draw: every other event identical); ``start_drag_force_*`` adds a
    constant horizontal force from the start push until the foot first leaves the
    floor, drawn from a stream of its own (the events' draws identical), none after."""
    base = ["plant=lab", "plant.tether.contact_impulse_std_ns=0.5",
            "plant.tether.contact_at_start=true", "plant.tether.contact_start_draped_prob=0"]
    runs = {}
    for name, extra in (("base", []),
                        ("first", ["plant.tether.contact_first_landing_std_ns=0.05"]),
                        ("drag", ["plant.tether.start_drag_force_std_n=0.3",
                                  "plant.tether.start_drag_force_max_n=0.4"])):
        be = _backend(base + extra, seed=3)
        try:
            pl = be.plant
            assert pl is not None
            f = _event_sequence(pl, pl.tether.contact_duration_s)
            runs[name] = (f, list(pl.draws.events), pl.draws.start_drag_n,
                          pl.draws.start_drag_angle_rad)
        finally:
            be.shutdown()
    (fb, eb, db, _), (ff, ef, df, _), (fd, ed, dd, ad) = runs["base"], runs["first"], runs["drag"]
    assert db == 0.0 and df == 0.0 and 0.0 < dd <= 0.4
    # first landing: its impulse scaled by 0.05/0.5 (the same |z|), the others the same
    assert [e[1] for e in ef] == ["start", "landing", "landing"]
    assert ef[1][2] == pytest.approx(eb[1][2] * 0.1, rel=1e-12)
    assert ef[0] == eb[0] and ef[2] == eb[2] and ef[1][3] == eb[1][3]
    assert ff[:5] == fb[:5] and ff[6] == fb[6] and ff[5] != fb[5]
    # start drag: the same events; a constant extra force in the start stance only
    assert ed == eb
    want = (dd * math.cos(ad), dd * math.sin(ad))
    assert fd[0] == (0.0, 0.0)  # seated, before the start push
    for i in (1, 2, 3):
        np.testing.assert_allclose(np.subtract(fd[i], fb[i]), want, atol=1e-12)
    assert fd[3] != (0.0, 0.0) and fb[3] == (0.0, 0.0)
    assert fd[4] == fb[4] == (0.0, 0.0)  # in the air: the drag is over
    assert fd[5:] == fb[5:]  # and it does not come back at the landings


def test_landing_detector():
    """A landing: the foot touches down after >= min_air_s off the floor with the body
    coming down; the seated push-off (foot meets the floor, body rising) and contact
    chatter are none."""
    det = LandingDetector(min_air_s=0.1, min_sink_mps=0.5)
    assert not det.step(0.0, True, 0.0)  # starts on the ground
    assert not det.step(0.001, False, 0.0)
    assert not det.step(0.5, True, 0.3)  # the foot meets the floor while the body rises
    assert not det.step(0.599, True, 1.5)  # pushing off
    assert not det.step(0.6, False, 2.0)  # lift-off
    assert not det.step(0.65, True, -2.0)  # chatter: only 0.05 s in the air
    assert not det.step(0.651, False, 2.0)
    assert det.step(1.0, True, -2.5)  # a landing
    assert not det.step(1.001, True, -2.4)  # still on the ground: no second one


def test_tether_in_simulation():
    """A taut cable hung 1.5 m to the side drags the seated robot towards it; the force in
    the truth is the formula's at the body; trials draw their own hanging point."""
    on = ["plant.tether.enabled=true", "plant.tether.anchor_m=[1.5,0.0,2.0]",
          "plant.tether.length_m=1.6"]
    x = {}
    for name, ov in (("on", on), ("off", [])):
        be = _backend(ov)
        try:
            x0 = be.truth().body_pos_m.copy()
            be.enable()
            for _ in range(300):
                be.step()
            tr = be.read().truth
            x[name] = tr.body_pos_m[0] - x0[0]
            if name == "on":
                d, ix = be.data, be.idx
                point = d.xpos[ix.body] + d.xmat[ix.body].reshape(3, 3) @ [0.0, 0.0, 0.1]
                f = tether_force_n(point, d.qvel[ix.root_dof:ix.root_dof + 3],
                                   [1.5, 0.0, 2.0], be.plant_cfg.tether)
                # the truth is this step's force; the body moved a little since
                np.testing.assert_allclose(tr.tether_force_n, f, rtol=0.02, atol=0.5)
                assert tr.tether_force_n[0] > 10.0  # 117 N at the start, less as it is dragged
            else:
                assert tr.tether_force_n is None or not np.any(tr.tether_force_n)
        finally:
            be.shutdown()
    print(f"\nbody x after 0.3 s: tether {x['on']:.4f} m, none {x['off']:.4f} m")
    assert x["on"] > 0.02 and abs(x["off"]) < 1e-3
    # per trial (seed) draws of the hanging point and swing; plant=ideal draws nothing
    lab = ["plant=lab"]
    d0 = _backend(lab, seed=0).describe()
    d1 = _backend(lab, seed=1).describe()
    assert d0["tether_hang_point_m"] != d1["tether_hang_point_m"]
    assert d0["tether_swing_amplitude_n"] != d1["tether_swing_amplitude_n"]
    assert d0["tether_hang_point_m"][2] == 2.0 and d0["plant"] == "lab"
    assert "tether_hang_point_m" not in _backend([]).describe()


# --------------------------------------------------------------------------- robot as built


def test_plant_robot_deviations():
    cfg = compose_config([])
    nominal = robot_params(cfg.robot)
    pc = plant_config({"body_mass_scale": 1.05, "leg_mass_scale": 0.9, "inertia_scale": 1.1,
                       "anchor_error_m": 0.002, "rotor_inertia_scale": 1.5,
                       "landing_spring_scale": 0.8})
    built = plant_robot(nominal, pc)
    assert plant_robot(nominal, PlantConfig()) is nominal
    assert built.cfg.body.mass_kg == pytest.approx(9.8 * 1.05)
    assert built.cfg.leg.mass_kg == pytest.approx(0.45)
    assert built.cfg.body.inertia_kgm2[0] == pytest.approx(0.225 * 1.1)
    assert built.spool_armature_kg == pytest.approx(1.5 * nominal.spool_armature_kg)
    assert built.cfg.landing_legs.spring_stiffness_nm_per_rad == pytest.approx(48.0)
    for got, nom in ((built.body_anchors_m, nominal.body_anchors_m),
                     (built.leg_anchors_m, nominal.leg_anchors_m)):
        err = got - nom
        assert np.abs(err).max() <= 0.002 and np.abs(err).max() > 0.001
        assert np.all(err != 0.0)
    # the same robot at every power-up; another instance is another robot
    np.testing.assert_array_equal(plant_robot(nominal, pc).body_anchors_m,
                                  built.body_anchors_m)
    other = robot_params(compose_config(["robot.instance.seed=1"]).robot)
    assert not np.allclose(plant_robot(other, pc).body_anchors_m - other.body_anchors_m,
                           built.body_anchors_m - nominal.body_anchors_m)
    # the backend builds the plant, keeps the nominal model as self.robot
    be = _backend(["plant.body_mass_scale=1.05", "plant.anchor_error_m=0.002",
                   "plant.rotor_inertia_scale=1.5"])
    try:
        m, ix = be.model, be.idx
        assert m.body_subtreemass[ix.body] == pytest.approx(9.8 * 1.05 + 0.5, abs=1e-9)
        assert be.robot.cfg.body.mass_kg == 9.8
        np.testing.assert_allclose(m.dof_armature[ix.spool_dof],
                                   1.5 * nominal.spool_armature_kg)
        np.testing.assert_allclose(m.site_pos[m.site("transit0").id],
                                   be.plant_robot.body_anchors_m[0])
        # calibration truth on the plant's geometry: the nominal one is off by millimetres
        from ramiel_lab.kinematics import WireKinematics
        q = np.array([0.0, 0.0, 0.4])
        mujoco.mj_forward(m, be.data)
        truth = be.truth_initial_winding_m(q)
        nominal_truth = (ix.l_ref_m - WireKinematics(nominal).lengths(q)
                         + be.encoder_offset_m)
        assert 1e-4 < np.abs(truth - nominal_truth).max() < 0.01
    finally:
        be.shutdown()


# --------------------------------------------------------------------------- perturbed plant

PERTURBED = {
    "mass+5%": ["plant.body_mass_scale=1.05"],
    "mass-5%": ["plant.body_mass_scale=0.95"],
    "anchors2mm": ["plant.anchor_error_m=0.002"],
    "rotor1.5": ["plant.rotor_inertia_scale=1.5"],
}
TRIALS = {
    "stand": ["trial=stand"],
    "high_jump": ["trial=high_jump", "trial.commanded_height=1.0"],
    "continuous_hop": ["trial=continuous_hop"],
}


def _summary(run_dir: Path) -> dict:
    return pq.read_table(run_dir / "summary.parquet").to_pylist()[0]


@pytest.mark.slow
@pytest.mark.parametrize("variant", list(PERTURBED))
@pytest.mark.parametrize("trial", list(TRIALS))
def test_perturbed_plant_trials_complete(tmp_path_factory, variant, trial):
    """The nominal gains on a plant that is not the model: mass ±5 %, anchors ±2 mm,
    rotor inertia ×1.5 (each its own robot, so its own calibration folder)."""
    runs = tmp_path_factory.getbasetemp() / f"perturbed_{variant}"
    cfg = compose_config([f"results_dir={runs}", *TRIALS[trial], *PERTURBED[variant]])
    s = _summary(run_trial(cfg, echo=lambda *a: None).run_dir)
    print(f"\n{variant} {trial}: {s['status']} {s['status_reason']} hops {s['hop_count']} "
          f"jump {s['cog_jump_height_m']}")
    assert s["status"] == "completed", s["status_reason"]
    if trial == "high_jump":
        assert s["hop_count"] == 1 and 0.85 < s["cog_jump_height_m"] < 1.1
    if trial == "continuous_hop":
        assert s["hop_count"] == 7
