"""Hopping controller and the two hop trials in simulation (issue 4), disturbances off.

Acceptance: high_jump commanded 0.5/1.0/1.5/2.0 m reaches each within ±10 % and sits back
down; a height beyond the physics bound is refused (or saturated) with a clear message;
continuous_hop completes 7 hops and sits in 16 of 16 seeds, drifting < 0.5 m, and the
phase detector agrees with the foot-contact truth on the hop count in every run.

The tests pin the figures measured and quoted in README.md (±2 %, tighter than the
acceptance, so that a regression shows), and recompute hops, heights and detector lags
from the raw time series with plain pandas (:func:`_flights`), independently of
:mod:`ramiel_lab.events`, which wrote ``events.parquet`` and the summary.

Runtime: one trial is 3–8 s of simulated time, ≈ 2–6 s of wall time. Seed 0 of the
16-seed series runs through the real CLI (the front door) and is not marked slow; seeds
1–15 exercise the same path and are marked ``slow`` (CI runs them: ``make test``).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from omegaconf import OmegaConf

from ramiel_lab import events as ev
from ramiel_lab.control.hopping import HopGains, as_gains, physics_bound
from ramiel_lab.kinematics import WireKinematics
from ramiel_lab.robot import EXTEND_WIRES, RETRACT_WIRES, robot_params
from ramiel_lab.runner import compose_config, run_trial

EXE = str(Path(sys.executable).parent / "ramiel-lab")
SEEDS = 16
G = 9.81

# README.md "Measured in simulation": commanded CoG jump height -> reached (m)
README_HIGH_JUMP = {0.5: 0.482, 1.0: 0.992, 1.5: 1.478, 2.0: 1.991}
README_BOUND_M = 2.07  # "2.07 m for this model"
README_MOTOR_SPEED_BOUND_M = 10.6  # "the torque-speed limit alone would allow 10.6 m"
# continuous_hop (0.4 m commanded), measured over seeds 0-15 on 2026-12-18 (the merged
# code: the T265 in its odometry frame, the robot's events, the energy adaptation): every
# hop's true (contact-timed) jump 0.382-0.394 m, the first (from seated) 0.394 m in every
# seed; the true jump of the hop the robot measured best 0.3867-0.3938 m, its measured
# one 0.3878-0.3932 m; take-off CoG 0.873-0.878 m, drift 0.134-0.246 m (README: 0.13-0.25 m).
CONT_BEST_M = 0.390  # the truth's; the robot's is checked against it within its tolerance
CONT_HOP_BAND_M = (0.37, 0.40)
CONT_TAKEOFF_BAND_M = (0.855, 0.895)
CONT_DRIFT_MAX_M = 0.30
# detector (controller phase) minus truth, per hop; ramiel_lab/events.py documents
# lift-off ~8 ms early, touchdown ~9-10 ms late. Measured: high jumps -5..-7 / +6..+9 ms,
# continuous hops -7..-8 / +9..+10 ms over 16 seeds.
DETECTOR_LIFTOFF_LAG_MS = (-12.0, -3.0)
DETECTOR_TOUCHDOWN_LAG_MS = (4.0, 14.0)


def _sensed_height_tol_m(jump_true_m: np.ndarray) -> np.ndarray:
    """How far a hop's measured height may be from the truth's (contact-timed): the
    robot's lift-off is up to EVENT_TIMING_TOL_S off the contact's while the CoG rises at
    sqrt(2 g h) (5 ms: ~14 mm at a 0.4 m hop); plus 5 mm for the T265's noise, its
    extrapolation over the sample's age and the joint estimate."""
    return 0.005 + np.sqrt(2 * G * np.asarray(jump_true_m, float)) * EVENT_TIMING_TOL_S


#: the robot's events (the controller's flights refined by the measured foot height,
#: ramiel_lab.estimation.phase) against the simulator's contact, per hop; measured
#: 0-4 ms (docs/events.md)
EVENT_TIMING_TOL_S = 0.005


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    """One results root for the module: each robot instance is calibrated once."""
    return tmp_path_factory.mktemp("hop_runs")


def _run(runs: Path, *overrides: str) -> Path:
    cfg = compose_config([f"results_dir={runs}", *overrides])
    return run_trial(cfg, echo=lambda *a: None).run_dir


def _summary(run_dir: Path) -> dict:
    return pq.read_table(run_dir / "summary.parquet").to_pylist()[0]


def _assert_seated(ts: pd.DataFrame) -> None:
    """Back on the landing legs as at the start (truth): measured at the end slide
    0.163-0.166 m vs 0.161 m at the start, CoG within 1 mm, body tilt < 0.002 rad."""
    assert "sit" in set(ts["phase"]), "never reached the sit phase"
    first, last = ts.iloc[0], ts.iloc[-1]
    assert first["body_contact"] and last["body_contact"] and last["foot_contact"]
    assert abs(last["q_true_slide"] - first["q_true_slide"]) < 0.01
    z = _cog_true_z(ts)
    assert abs(z.iloc[-1] - z.iloc[0]) < 0.005
    assert np.hypot(last["body_roll_true"], last["body_pitch_true"]) < 0.02


def _cog_true_z(ts: pd.DataFrame) -> pd.Series:
    """The simulator's CoG height (``cog_z`` is the robot's own measurement)."""
    return ts["cog_true_z"]


def _flights(ts: pd.DataFrame, on_ground: pd.Series, min_flight_s: float = 0.03) -> pd.DataFrame:
    """Flights recomputed with pandas alone: maximal runs of rows with ``on_ground`` False
    lasting ≥ ``min_flight_s`` (shorter runs are contact chatter), not touching either end of
    the log. Per flight: the last row on the ground before it (``i_ground``), its first and
    last airborne rows, the first row on the ground after it, and the CoG (truth) there."""
    t = ts["t"].to_numpy(float)
    z = _cog_true_z(ts).to_numpy(float)
    g = on_ground.to_numpy(bool)
    run_id = np.concatenate(([0], np.cumsum(g[1:] != g[:-1])))
    runs = pd.DataFrame({"run": run_id, "i": np.arange(len(t)), "g": g}).groupby("run").agg(
        first=("i", "min"), last=("i", "max"), ground=("g", "first"))
    rows = []
    for r in runs.itertuples():
        too_short = t[r.last] - t[r.first] < min_flight_s
        if r.ground or r.first == 0 or r.last == len(t) - 1 or too_short:
            continue
        rows.append(
            {
                "t_ground": t[r.first - 1],
                "t_air": t[r.first],
                "t_air_last": t[r.last],
                "t_land": t[r.last + 1],
                "z_ground": z[r.first - 1],
                "z_air": z[r.first],
                "apex": float(np.max(z[r.first : r.last + 1])),
            }
        )
    return pd.DataFrame(
        rows, columns=["t_ground", "t_air", "t_air_last", "t_land", "z_ground", "z_air", "apex"]
    )


def _truth_flights(ts: pd.DataFrame) -> pd.DataFrame:
    """Flights of the robot from the contact truth: neither the foot nor any other robot
    geom touches the floor (a foot lifted by the wire pretension while the robot sits on its
    landing legs is no flight)."""
    return _flights(ts, ts["foot_contact"] | ts["body_contact"])


def _check_events_against_truth(ts: pd.DataFrame, events: pd.DataFrame, s: dict) -> pd.DataFrame:
    """events.parquet and the summary's heights against the flights recomputed from the
    truth columns. The instant the foot leaves (lands) lies between the last row on the
    ground and the first in the air (the last in the air and the first on the ground).
    The ``…_true_m`` heights are the truth's; the plain ones are measured by the robot
    (T265 + joint estimate) and agree with them within :func:`_sensed_height_tol_m`."""
    fl = _truth_flights(ts)
    assert len(events) == len(fl) == s["hop_count"] == s["hop_count_true"], (events, fl)
    eps = 1e-9
    lo, td = events["liftoff_t_true"].to_numpy(), events["touchdown_t_true"].to_numpy()
    assert ((fl["t_ground"] - eps <= lo) & (lo <= fl["t_air"] + eps)).all(), (lo, fl)
    assert ((fl["t_air_last"] - eps <= td) & (td <= fl["t_land"] + eps)).all(), (td, fl)
    # the robot's own instants: its detector, within a few ms of the contact's
    err_lo = events["liftoff_t"].to_numpy() - lo
    err_td = events["touchdown_t"].to_numpy() - td
    assert np.all(np.abs(err_lo) <= EVENT_TIMING_TOL_S + eps), err_lo
    assert np.all(np.abs(err_td) <= EVENT_TIMING_TOL_S + eps), err_td
    assert s["liftoff_error_ms"] == pytest.approx(err_lo.mean() * 1e3, abs=1e-6)
    assert s["touchdown_error_ms"] == pytest.approx(err_td.mean() * 1e3, abs=1e-6)
    assert s["liftoff_error_max_ms"] == pytest.approx(np.abs(err_lo).max() * 1e3, abs=1e-6)
    take = events["takeoff_cog_height_true_m"].to_numpy()
    z_lo = np.minimum(fl["z_ground"], fl["z_air"])
    z_hi = np.maximum(fl["z_ground"], fl["z_air"])
    assert ((z_lo - eps <= take) & (take <= z_hi + eps)).all(), (take, fl)
    np.testing.assert_allclose(events["apex_cog_height_true_m"], fl["apex"], rtol=0, atol=eps)
    jump = fl["apex"] - fl["z_ground"]
    np.testing.assert_allclose(
        events["cog_jump_height_true_m"], jump, atol=float((z_hi - z_lo).max()) + eps
    )
    # the robot's own measurement of the same hops: close to the truth, not a copy of it
    tol = _sensed_height_tol_m(events["cog_jump_height_true_m"].to_numpy())
    for c in ("takeoff_cog_height_m", "apex_cog_height_m", "cog_jump_height_m"):
        err = (events[c] - events[ev.true_name(c)]).abs().to_numpy()
        assert np.all(err < tol) and err.max() > 0, (c, err.tolist(), tol.tolist())
    best = int(np.argmax(events["cog_jump_height_m"].to_numpy()))
    for c in ("cog_jump_height_m", "apex_cog_height_m", "takeoff_cog_height_m"):
        assert s[c] == pytest.approx(events[c].iloc[best])
        assert s[ev.true_name(c)] == pytest.approx(events[ev.true_name(c)].iloc[best])
    assert s["apex_cog_height_true_m"] == pytest.approx(fl["apex"].iloc[best])
    return fl


def _check_detector(ts: pd.DataFrame, truth: pd.DataFrame, s: dict) -> None:
    """The controller's phase detector (phase == flight) against the truth flights: same
    hops, each lift-off a few ms early and each touchdown a few ms late (the documented
    lags), and the summary's lag columns are the means of these."""
    det = _flights(ts, ts["phase"].astype(str) != "flight")
    assert len(det) == len(truth) == s["hop_count_detector"]
    lag_lo = (det["t_air"] - truth["t_air"]).to_numpy() * 1e3
    lag_td = (det["t_land"] - truth["t_land"]).to_numpy() * 1e3
    lo_min, lo_max = DETECTOR_LIFTOFF_LAG_MS
    td_min, td_max = DETECTOR_TOUCHDOWN_LAG_MS
    assert np.all((lo_min <= lag_lo) & (lag_lo <= lo_max)), lag_lo
    assert np.all((td_min <= lag_td) & (lag_td <= td_max)), lag_td
    assert s["detector_liftoff_lag_ms"] == pytest.approx(lag_lo.mean(), abs=1e-6)
    assert s["detector_touchdown_lag_ms"] == pytest.approx(lag_td.mean(), abs=1e-6)


def _drift(ts: pd.DataFrame) -> float:
    x, y = ts["cog_true_x"], ts["cog_true_y"]
    return float(np.hypot(x - x.iloc[0], y - y.iloc[0]).max())


# ------------------------------------------------------------------ units (fast)


def test_gains_schema_matches_yaml():
    cfg = compose_config(["trial=continuous_hop"])
    g = as_gains(cfg.controller.hop)
    assert isinstance(g, HopGains)
    assert set(cfg.controller.hop.keys()) == set(HopGains.__dataclass_fields__)
    # the dataclass defaults are the YAML's values (one set of default gains)
    yaml_values = OmegaConf.to_container(cfg.controller.hop)
    assert dataclasses.asdict(HopGains()) == yaml_values
    # physical numbers come from the robot config, not the gains
    assert "seated_slide_m" not in yaml_values and "slide_max_m" not in yaml_values
    robot = robot_params(cfg.robot)
    assert 0.6 < g.x0_m - g.phase_threshold_m < robot.q_max[2] - 0.05  # stop room left


def _stroke_bound_by_energy(
    robot, x_start: float, x_lo: float, armature_kg: float, f_min_n: float = 5.0, n: int = 400
) -> float:
    """The stroke-and-force bound recomputed independently of ``physics_bound``: with every
    lifting wire at its 230 N limit (Table I; valid while the wire speed stays below the
    10.7 m/s at which the drive can still push 50 A), m_eff(x) ẍ = F(x) gives exactly
    ½ ẋ(x_lo)² = ∫ F(x)/m_eff(x) dx, integrated on a grid of MuJoCo's own tendon Jacobian
    (the compiled model, not ramiel_lab.kinematics). At lift-off the body (9.8 kg) picks up
    the resting leg (0.5 kg): the CoG leaves at (9.8/10.3)·ẋ, h = v²/2g."""
    import mujoco
    from ramiel_lab_plugins.mujoco.model import ModelIndex, build_model, pose_wire_kinematics

    model = build_model(robot)
    data = mujoco.MjData(model)
    idx = ModelIndex.of(model, robot)
    xs = np.linspace(x_start, x_lo, n)
    integrand = []
    for x in xs:
        _, jac = pose_wire_kinematics(model, data, idx, np.array([0.0, 0.0, x]))
        js = jac[:, 2]  # d(wire path)/d(slide): lifting wires shorten, retracting lengthen
        assert np.all(js[list(EXTEND_WIRES)] < 0) and np.all(js[list(RETRACT_WIRES)] > 0)
        force = (
            230.0 * np.abs(js[list(EXTEND_WIRES)]).sum()
            - 9.8 * G
            - f_min_n * js[list(RETRACT_WIRES)].sum()
        )
        integrand.append(force / (9.8 + armature_kg * float(js @ js)))
    v_slide = np.sqrt(2.0 * np.trapezoid(integrand, xs))
    return (9.8 / 10.3 * v_slide) ** 2 / (2 * G)


def test_physics_bound_from_robot_parameters():
    cfg = compose_config([])
    robot = robot_params(cfg.robot)
    seated = float(cfg.robot.seated_slide_m)
    b = physics_bound(robot, WireKinematics(robot), x_start_m=seated, x_lo_m=0.70)
    # the figures README.md quotes
    assert b.bound_m == b.stroke_force_bound_m == pytest.approx(README_BOUND_M, abs=0.01)
    assert b.motor_speed_bound_m == pytest.approx(README_MOTOR_SPEED_BOUND_M, abs=0.05)
    # stroke and force bind, not the torque-speed limit: the wires never reach the 10.7 m/s
    # of Table I (peak 5.1 m/s), so they pull 230 N all the way
    assert b.peak_wire_speed_mps < 10.7
    arm = float(cfg.robot.motor.rotor_inertia_kgm2) * (2.5 / 0.010) ** 2  # 2.5:1, 20 mm pulley
    assert b.stroke_force_bound_m == pytest.approx(
        _stroke_bound_by_energy(robot, seated, 0.70, arm), rel=0.003
    )  # measured 0.02 %
    # a heavier rotor (1.6e-5 kg m^2 = 1.0 kg at the wire; DESIGN.md §5: 1.85 m at the
    # prototype) lowers it by what the energy balance says
    heavy = robot_params(compose_config(["robot.motor.rotor_inertia_kgm2=1.6e-5"]).robot)
    hb = physics_bound(heavy, WireKinematics(heavy), x_start_m=seated, x_lo_m=0.70)
    assert hb.peak_wire_speed_mps < 10.7
    assert hb.bound_m == pytest.approx(
        _stroke_bound_by_energy(heavy, seated, 0.70, 1.0), rel=0.003
    )  # 1.73 m
    assert hb.bound_m < b.bound_m - 0.1


def test_seated_slide_is_where_the_model_settles(make_backend, robot):
    """robot.seated_slide_m (the start of the thrust stroke in the physics bound, the
    estimator's first guess) is the slide the simulated robot really settles at on its
    landing legs, whatever slide the backend drops it with."""
    seated = float(robot.cfg.seated_slide_m)
    for start in (None, 0.12, 0.20):
        rb = (
            robot
            if start is None
            else robot_params(compose_config([f"robot.seated_slide_m={start}"]).robot)
        )
        tr = make_backend(rbt=rb).read().truth
        assert tr.foot_contact and tr.body_contact
        assert tr.q[2] == pytest.approx(seated, abs=1e-3), (start, tr.q)


def test_events_helpers():
    """ramiel_lab.events on a synthetic series whose answers are known by construction: one
    hop of 2.45 m/s from 0.8 m (apex 0.8 + 2.45²/2g), the detector's flight starting 8 ms
    before the foot leaves and ending 10 ms after it lands."""
    t = np.round(np.arange(0, 2.0, 1e-3), 9)
    z = np.full_like(t, 0.8)
    contact = np.ones_like(t, bool)
    contact[100:300] = False  # a pretension blip: the foot lifts, the CoG does not rise
    fl = (t >= 1.0) & (t < 1.5)
    contact[fl] = False
    z[fl] = 0.8 + 2.45 * (t[fl] - 1.0) - 4.905 * (t[fl] - 1.0) ** 2
    det_flight = (t >= 0.992) & (t < 1.510)
    phase = np.where(det_flight, "flight", "stance")
    phase[(t >= 1.2) & (t < 1.205)] = "stance"  # a flicker the debounce removes
    ts = pd.DataFrame(
        {
            "t": t,
            "cog_z": z,
            "cog_x": 0.3 * t,
            "cog_y": 0.0,
            "foot_contact": contact,
            "phase": phase,
        }
    )
    truth = ev.detect_hops(ts, "contact")
    det = ev.detect_hops(ts, "detector")
    assert len(truth) == 1 == len(det)  # the blip is no hop
    assert truth["liftoff_t"].iloc[0] == pytest.approx(1.0)
    assert truth["touchdown_t"].iloc[0] == pytest.approx(1.5)
    assert truth["takeoff_cog_height_m"].iloc[0] == pytest.approx(0.8)
    assert truth["apex_cog_height_m"].iloc[0] == pytest.approx(0.8 + 2.45**2 / (2 * 9.81), abs=1e-5)
    cmp = ev.compare_events(truth, det)
    assert cmp["matched"] == 1 and cmp["missed"] == 0 and cmp["spurious"] == 0
    assert cmp["liftoff_lag_ms"] == pytest.approx(-8.0, abs=1e-6)
    assert cmp["touchdown_lag_ms"] == pytest.approx(10.0, abs=1e-6)
    assert ev.drift_m(ts) == pytest.approx(0.3 * t[-1])


# ------------------------------------------------------------------ trials


def _read(d: Path) -> tuple[dict, pd.DataFrame, pd.DataFrame]:
    return (
        _summary(d),
        pd.read_parquet(d / "timeseries.parquet"),
        pd.read_parquet(d / "events.parquet"),
    )


@pytest.mark.parametrize("height", [0.5, 1.0, 1.5, 2.0])
def test_high_jump_reaches_commanded_height_and_sits(runs, height):
    d = _run(runs, "trial=high_jump", f"trial.commanded_height={height}")
    s, ts, events = _read(d)
    assert s["status"] == "completed", s["status_reason"]
    assert s["commanded_cog_height_m"] == height
    # the README's measured figure, ±2 % (the acceptance is ±10 % of the command)
    assert s["cog_jump_height_m"] == pytest.approx(README_HIGH_JUMP[height], rel=0.02)
    assert s["hop_count"] == 1 == s["hop_count_detector"]
    assert list(events.columns[:6]) == ev.EVENT_COLUMNS
    fl = _check_events_against_truth(ts, events, s)
    _check_detector(ts, fl, s)
    _assert_seated(ts)


def test_high_jump_beyond_physics_is_refused(runs):
    d = _run(runs, "trial=high_jump", "trial.commanded_height=5.8")
    s = _summary(d)
    assert s["status"] == "aborted"
    assert s["status_reason"].startswith("refused: commanded CoG jump height 5.80 m")
    assert f"physics bound {README_BOUND_M:.2f} m" in s["status_reason"]
    assert "torque-speed" in s["status_reason"]
    assert s["duration_s"] < 0.01  # nothing moved
    assert s["hop_count"] == 0


def test_high_jump_beyond_physics_saturates_when_asked(runs):
    d = _run(runs, "trial=high_jump", "trial.commanded_height=4.0", "trial.beyond_bound=saturate")
    s, ts, events = _read(d)
    assert s["status"] == "completed", s["status_reason"]
    assert s["status_reason"].startswith(f"saturated to {README_BOUND_M:.2f} m")
    # measured 2.028 m: the bound is an upper bound of what the simulated robot reaches
    assert s["cog_jump_height_m"] == pytest.approx(2.028, rel=0.02)
    assert s["cog_jump_height_m"] <= s["physics_bound_m"]
    _check_events_against_truth(ts, events, s)


def _check_continuous(d: Path) -> tuple[dict, pd.DataFrame]:
    s, ts, events = _read(d)
    assert s["status"] == "completed", s["status_reason"]
    assert s["event_source"] == "detector"
    assert s["hop_count"] == 7, s
    fl = _check_events_against_truth(ts, events, s)
    _check_detector(ts, fl, s)
    jump = fl["apex"] - fl["z_ground"]
    # the figure is the truth's (contact-timed) best hop; the robot's best is the largest
    # of 7 noisy measurements (each checked against its truth above), so it reads high by
    # up to that tolerance (seed 2: 0.393 m), not within 2 % of the figure
    assert s["cog_jump_height_true_m"] == pytest.approx(CONT_BEST_M, rel=0.02)
    assert abs(s["cog_jump_height_m"] - CONT_BEST_M) < _sensed_height_tol_m(CONT_BEST_M)
    lo, hi = CONT_HOP_BAND_M
    assert jump.between(lo, hi).all(), jump.tolist()
    lo, hi = CONT_TAKEOFF_BAND_M
    assert fl["z_ground"].between(lo, hi).all(), fl["z_ground"].tolist()
    # drift: the largest horizontal distance of the CoG from where it started
    assert s["drift_true_m"] == pytest.approx(_drift(ts), abs=1e-9)
    assert s["drift_true_m"] < CONT_DRIFT_MAX_M
    # measured from the first row the T265 + estimate give a CoG (the pretension's
    # rows have none); within a few cm of the truth
    assert s["drift_m"] == pytest.approx(s["drift_true_m"], abs=0.03)
    _assert_seated(ts)
    return s, ts


def test_continuous_hop_front_door_seed0(runs):
    """`ramiel-lab run trial=continuous_hop` prints hops, best CoG jump, status, folder."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    p = subprocess.run(
        [
            EXE,
            "run",
            "trial=continuous_hop",
            f"results_dir={runs}",
            "seed=0",
            "robot.instance.seed=0",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=runs,
        env=env,
    )
    assert p.returncode == 0, p.stderr
    out = p.stdout
    assert "status=completed" in out and "hops=7" in out
    folder = Path(out.strip().splitlines()[-1].removeprefix("results: ").strip())
    assert folder.is_dir()
    s, ts = _check_continuous(folder)
    assert f"best CoG jump={s['cog_jump_height_m']:.3f} m" in out
    # recovery path: summarize() from the time series alone gives the same metrics
    from ramiel_lab_trials.hop import ContinuousHopTrial

    got = ContinuousHopTrial.summarize(ts, {})
    assert got["hop_count"] == s["hop_count"]
    assert got["cog_jump_height_m"] == pytest.approx(s["cog_jump_height_m"])
    # a trial killed in the stance after its third hop: three hops, the best of those
    fl = _truth_flights(ts)
    cut = (fl["t_land"].iloc[2] + fl["t_ground"].iloc[3]) / 2
    half = ContinuousHopTrial.summarize(ts[ts["t"] < cut], {})
    assert half["hop_count"] == 3
    events = pd.read_parquet(folder / "events.parquet")
    assert half["cog_jump_height_m"] == pytest.approx(events["cog_jump_height_m"].iloc[:3].max())
    assert half["cog_jump_height_true_m"] == pytest.approx(
        (fl["apex"] - fl["z_ground"]).iloc[:3].max(), abs=0.005
    ) or half["cog_jump_height_true_m"] in set(events["cog_jump_height_true_m"].iloc[:3])


@pytest.mark.parametrize("seed", [pytest.param(s, marks=pytest.mark.slow) for s in range(1, SEEDS)])
def test_continuous_hop_16_seeds(runs, seed):
    d = _run(runs, "trial=continuous_hop", f"seed={seed}", f"robot.instance.seed={seed % 4}")
    _check_continuous(d)


def test_viewer_without_display_is_one_clear_line(runs):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    p = subprocess.run(
        [EXE, "run", "trial=continuous_hop", "viewer=true", f"results_dir={runs}"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=runs,
        env=env,
    )
    assert p.returncode == 2
    err = p.stderr.strip().splitlines()
    assert err[-1].startswith("ramiel-lab: error: viewer=true needs a display")
    assert "Traceback" not in p.stderr
