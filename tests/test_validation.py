"""Absurd inputs never reach the drives: every physical parameter, trial setting and
calibration record is range-checked before anything is written or moves (library side;
the CLI side is in test_cli_errors.py). Also: no module uses another's private names."""

from __future__ import annotations

import ast
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from ramiel_lab import calibration as calib
from ramiel_lab.errors import CalibrationError, ConfigError
from ramiel_lab.kinematics import WireKinematics
from ramiel_lab.robot import robot_params
from ramiel_lab.runner import cfg_with_trial, compose_config, run_trial, validate_config

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"ramiel_lab": ROOT / "ramiel_lab", "ramiel_lab_plugins": ROOT / "plugins",
            "ramiel_lab_trials": ROOT / "trials", "ramiel_lab_analysis": ROOT / "analysis"}


# --------------------------------------------------------------------------- module hygiene


def _project_modules() -> dict[str, Path]:
    mods = {}
    for pkg, folder in PACKAGES.items():
        for f in folder.rglob("*.py"):
            rel = f.relative_to(folder).with_suffix("")
            parts = [pkg, *rel.parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = f
    return mods


def _resolve(mod: str, is_pkg: bool, level: int, target: str | None) -> str:
    if level == 0:
        return target or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[:len(base) - (level - 1)]
    return ".".join([*base, target] if target else base)


def test_no_module_uses_another_modules_private_names():
    mods = _project_modules()
    bad = []
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(), str(path))
        is_pkg = path.name == "__init__.py"
        module_aliases: dict[str, str] = {}  # local name -> project module
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                src = _resolve(mod, is_pkg, node.level, node.module)
                if src.split(".")[0] not in PACKAGES or src == mod:
                    continue
                for a in node.names:
                    sub = f"{src}.{a.name}"
                    if sub in mods:
                        module_aliases[a.asname or a.name] = sub
                    elif a.name.startswith("_") and not a.name.startswith("__"):
                        bad.append(f"{mod}: from {src} import {a.name}")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in mods and a.name != mod:
                        module_aliases[a.asname or a.name.split(".")[0]] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in module_aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                bad.append(f"{mod}: {module_aliases[node.value.id]}.{node.attr}")
    assert not bad, bad


def test_hydra_app_does_not_import_the_cli():
    """The CLI starts the Hydra app; the app must not reach back into the CLI (it used to
    import the CLI's private ``_fail``): the shared exit helpers live in errors.py."""
    tree = ast.parse((PACKAGES["ramiel_lab"] / "hydra_app.py").read_text())
    imported = {(n.level, n.module) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {(0, a.name) for n in ast.walk(tree) if isinstance(n, ast.Import)
                 for a in n.names}
    assert (1, "cli") not in imported and (0, "ramiel_lab.cli") not in imported, imported
    from ramiel_lab import errors

    for name in ("one_line", "fail", "USAGE_ERROR"):
        assert hasattr(errors, name)


# --------------------------------------------------------------------------- config ranges


@pytest.mark.parametrize("override, needle", [
    ("trial.hop_height_m=-0.4", "trial.hop_height_m=-0.4 must be > 0 m"),
    ("trial.hops=0", "trial.hops=0 must be >= 1"),
    ("trial.max_duration_s=inf", "trial.max_duration_s=inf must be finite and > 0 s"),
    ("robot.wire.max_tension_n=-230", "robot.wire.max_tension_n=-230.0 must be > 0 N"),
    ("robot.leg.mass_kg=0", "robot.leg.mass_kg=0.0 must be > 0 kg"),
    ("robot.body.inertia_kgm2=[0.2,-0.2,0.2]", "robot.body.inertia_kgm2"),
    ("robot.gimbal.slide_range_m=[0.8,0.0]",
     "robot.gimbal.slide_range_m=[0.8, 0.0] must be ordered"),
    ("robot.motor.winding_resistance_ohm=0", "robot.motor.winding_resistance_ohm=0.0 must be > 0"),
    ("robot.wire.breaking_tension_n=100", "must be > 230 (robot.wire.max_tension_n) N"),
    ("robot.seated_slide_m=0.9", "robot.seated_slide_m=0.9"),
    ("controller.qp.f_max_n=300", "230 (robot.wire.max_tension_n)"),
    ("controller.qp.f_min_n=-1", "controller.qp.f_min_n=-1.0"),
    ("controller.hop.x0_m=0.9", "controller.hop.x0_m=0.9"),
    ("controller.stand.slide_kp_n_per_m=-1", "controller.stand.slide_kp_n_per_m=-1.0"),
    ("estimator.wire_length_std_m=0", "estimator.wire_length_std_m=0.0 must be > 0 m"),
    ("estimator.implementation=quick", "estimator.implementation='quick' must be one of fast"),
    ("backend.physics_rate_hz=1500", "integer multiple of control_rate_hz"),
    ("plant.sensors.imu_gyro_noise_std_radps=-0.1", "plant.sensors.imu_gyro_noise_std_radps=-0.1"),
])
def test_bad_physical_value_names_key_and_range(override, needle):
    cfg = compose_config(["trial=continuous_hop", override])
    with pytest.raises(ConfigError) as e:
        validate_config(cfg)
    assert needle in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("trial, override, needle", [
    ("high_jump", "trial.commanded_height=inf",
     "trial.commanded_height=inf must be finite and > 0 m"),
    ("high_jump", "trial.commanded_height=-1", "trial.commanded_height=-1.0 must be > 0 m"),
    ("high_jump", "trial.beyond_bound=clip", "must be one of refuse, saturate"),
    ("stand", "trial.slide_target_m=2", "trial.slide_target_m=2.0 must be in"),
    ("stand", "trial.max_body_tilt_rad=-1", "trial.max_body_tilt_rad=-1.0"),
    ("calibration", "trial.jig_pose=[5,0,0.4]", "outside the joint range"),
    ("calibration", "trial.winding_tension_n=500", "robot.wire.max_tension_n"),
    ("calibration", "trial.dwell_s=0", "trial.dwell_s=0.0 must be > 0 s"),
])
def test_bad_trial_setting_names_key_and_range(trial, override, needle):
    with pytest.raises(ConfigError, match=None) as e:
        validate_config(compose_config([f"trial={trial}", override]))
    assert needle in str(e.value)


def test_default_configs_are_valid():
    for trial in ("calibration", "stand", "high_jump", "continuous_hop"):
        validate_config(compose_config([f"trial={trial}"]))


def test_run_trial_refuses_before_writing_anything(tmp_path):
    cfg = compose_config(["trial=continuous_hop", "trial.hop_height_m=-0.4",
                          f"results_dir={tmp_path}"])
    with pytest.raises(ConfigError, match=r"trial\.hop_height_m"):
        run_trial(cfg, echo=lambda s: None)
    assert not any(tmp_path.iterdir())


def test_the_wire_limit_is_one_number_the_qp_uses():
    """robot.wire.max_tension_n bounds the tension QP (it used to be ignored: the QP had
    its own 230 N); controller.qp.f_max_n may only lower it."""
    from ramiel_lab.control.pipeline import TensionAllocator

    cfg = compose_config(["trial=continuous_hop", "robot.wire.max_tension_n=150"])
    validate_config(cfg)
    alloc = TensionAllocator(WireKinematics(robot_params(cfg.robot)), cfg.controller.qp)
    assert alloc.solver.f_max == 150.0
    jac = WireKinematics(robot_params(cfg.robot)).jacobian(np.array([0.0, 0.0, 0.4]))
    sol = alloc(np.array([0.0, 0.0, 0.4]), np.array([0.0, 0.0, 5000.0]), jac)
    assert sol.tension_n.max() <= 150.0 + 1e-9
    with pytest.raises(ConfigError, match=r"robot\.wire\.max_tension_n"):
        validate_config(compose_config(["robot.wire.max_tension_n=150",
                                        "controller.qp.f_max_n=200"]))
    validate_config(compose_config(["controller.qp.f_max_n=200"]))  # lowering it is fine


@pytest.mark.parametrize("results_dir", ["a=b,c", "x😀 y", "q'uote\"s"])
def test_calibration_config_keeps_a_results_dir_that_needs_quoting(tmp_path, results_dir):
    d = str(tmp_path / results_dir)
    quoted = d.replace("\\", "\\\\").replace("'", "\\'")
    cfg = compose_config(["trial=continuous_hop", f"results_dir='{quoted}'", "seed=3",
                          "robot.instance.seed=5", "robot.leg.mass_kg=0.6"])
    assert cfg.results_dir == d
    sub = cfg_with_trial(cfg, "calibration")
    assert sub.trial.name == "calibration" and sub.results_dir == d
    assert sub.seed == 3 and sub.robot.instance.seed == 5 and sub.robot.leg.mass_kg == 0.6
    validate_config(sub)


# --------------------------------------------------------------------------- calibration


def _record(tmp_path: Path, **change) -> Path:
    """A calibration record consistent with the default robot, with fields changed."""
    cfg = compose_config([])
    kin = WireKinematics(robot_params(cfg.robot))
    jig = [0.0, 0.0, 0.4]
    data = {"calibration_id": "c1", "created_utc": "2026-01-01T00:00:00+00:00",
            "backend": "mujoco", "robot": "ramiel", "instance_key": "mujoco-ramiel-instance0",
            "jig_pose": jig, "winding_at_jig_m": [0.1] * 6,
            "wire_path_at_jig_m": kin.lengths(np.array(jig)).tolist(), "residual_m": [0.0] * 6}
    data.update(change)
    p = tmp_path / "cal.json"
    p.write_text(json.dumps(data))
    return p


def test_a_sound_record_loads_and_fits_the_robot(tmp_path):
    cal = calib.Calibration.from_file(_record(tmp_path))
    cal.check_robot(WireKinematics(robot_params(compose_config([]).robot)))


@pytest.mark.parametrize("change, needle", [
    (lambda r: {"wire_path_at_jig_m": [-x for x in r["wire_path_at_jig_m"]]},
     "wire_path_at_jig_m"),
    (lambda r: {"winding_at_jig_m": [0.1] * 5 + [math.inf]}, "winding_at_jig_m"),
    (lambda r: {"jig_pose": [0.0, 0.0]}, "jig_pose"),
    (lambda r: {"residual_m": "none"}, "residual_m"),
    (lambda r: {"calibration_id": ""}, "calibration_id"),
    (lambda r: {"schema_version": 7}, "schema_version"),
])
def test_a_malformed_record_is_refused_at_load(tmp_path, change, needle):
    good = json.loads(_record(tmp_path).read_text())
    p = _record(tmp_path, **change(good))
    with pytest.raises(CalibrationError, match=needle):
        calib.Calibration.from_file(p)


def test_a_record_for_another_geometry_or_pose_range_is_refused(tmp_path):
    kin = WireKinematics(robot_params(compose_config([]).robot))
    good = json.loads(_record(tmp_path).read_text())
    shifted = [x + 0.01 for x in good["wire_path_at_jig_m"]]
    cal = calib.Calibration.from_file(_record(tmp_path, wire_path_at_jig_m=shifted))
    with pytest.raises(CalibrationError, match=r"wire geometry.*trial=calibration"):
        cal.check_robot(kin)
    cal = calib.Calibration.from_file(_record(tmp_path, jig_pose=[0.0, 0.0, 5.0]))
    with pytest.raises(CalibrationError, match="outside the joint range"):
        cal.check_robot(kin)


def test_run_trial_refuses_a_bad_record_before_writing(tmp_path):
    good = json.loads(_record(tmp_path).read_text())
    p = _record(tmp_path, wire_path_at_jig_m=[-x for x in good["wire_path_at_jig_m"]])
    runs = tmp_path / "runs"
    cfg = compose_config(["trial=continuous_hop", f"results_dir={runs}", f"calibration={p}"])
    with pytest.raises(CalibrationError, match="wire_path_at_jig_m"):
        run_trial(cfg, echo=lambda s: None)
    assert not runs.exists() or not any(runs.iterdir())


# --------------------------------------------------------------------------- unbounded inputs
# (issue 16 item 3) values that passed validation and then ran away or failed late


@pytest.mark.parametrize("override, needle", [
    # 2**63 passed (a float rounds it to 2**63 - 1), ran the trial, then the int64
    # summary column overflowed
    ("seed=9223372036854775808", "seed=9223372036854775808 must be <= 9223372036854775807 "
     "(2**63 - 1: seeds are stored as int64)"),
    ("seed=-1", "seed=-1 must be >= 0"),
    ("robot.instance.seed=9223372036854775808", "robot.instance.seed=9223372036854775808"),
    # 1 Hz ran the jig routine and was blamed on the calibration ("check pose not
    # recovered"); the rate is named instead
    ("control_rate_hz=1", "control_rate_hz=1.0 must be in [100, 10000] Hz"),
    ("control_rate_hz=1e9", "control_rate_hz=1000000000.0 must be in [100, 10000] Hz"),
    # a huge sensor rate made the simulated T265 queue samples without end (a hang)
    ("plant.sensors.t265_rate_hz=1e12", "plant.sensors.t265_rate_hz=1000000000000.0 must be "
     "in (0, 10000] Hz"),
    ("plant.sensors.imu_rate_hz=20000", "plant.sensors.imu_rate_hz=20000.0 must be in "
     "(0, 10000] Hz"),
])
def test_unbounded_values_are_refused_naming_the_key(override, needle):
    with pytest.raises(ConfigError) as e:
        validate_config(compose_config(["trial=continuous_hop", override]))
    assert needle in str(e.value), str(e.value)


def test_the_largest_int64_seed_is_accepted():
    validate_config(compose_config(["trial=continuous_hop", "seed=9223372036854775807"]))
    validate_config(compose_config(["trial=continuous_hop", "control_rate_hz=500"]))


@pytest.mark.parametrize("special", ["/dev/zero", "fifo", "dir-of-fifo"])
def test_a_calibration_path_that_is_not_a_regular_file_is_refused(tmp_path, special):
    """``calibration=/dev/zero`` read until the OOM killer ended it (~20 GB); a FIFO would
    block forever in open()."""
    import os

    if special == "/dev/zero":
        path = Path("/dev/zero")
    else:
        fifo = tmp_path / ("calibration.json" if special == "dir-of-fifo" else "cal.json")
        os.mkfifo(fifo)
        path = tmp_path if special == "dir-of-fifo" else fifo
    with pytest.raises(CalibrationError, match="is not a regular file"):
        calib.Calibration.from_file(path)


def test_a_huge_calibration_file_is_refused_without_reading_it_all(tmp_path):
    p = tmp_path / "big.json"
    with open(p, "wb") as f:  # sparse: 4 GB claimed, nothing on disk
        f.truncate(4 * 2**30)
    with pytest.raises(CalibrationError, match=r"larger than 1000000 bytes"):
        calib.Calibration.from_file(p)


def test_the_calibration_config_is_the_trials_own_but_the_trial():
    """Issue 16 item 4: the automatic calibration copied robot, backend, rate, seed and
    results root, not ``plant``, so a ``plant=lab`` trial was calibrated on the ideal
    plant. Every group and key comes from the trial's own config now, except the ones
    that belong to the run (the trial choice, series id, viewer, calibration path)."""
    from omegaconf import OmegaConf

    from ramiel_lab.runner import RUN_ONLY_KEYS

    cfg = compose_config(["trial=continuous_hop", "plant=lab", "plant.anchor_error_m=0.015",
                          "plant.sensors.current_noise_a=0.2", "estimator.madgwick_beta=0.05",
                          "controller.pretension_n=12", "backend.settle_time_s=0.3",
                          "control_rate_hz=500", "seed=4", "viewer=true",
                          "calibration=/somewhere/cal.json"])
    sub = cfg_with_trial(cfg, "calibration")
    assert sub.trial.name == "calibration" and cfg.trial.name == "continuous_hop"
    assert sub.plant.name == "lab" and sub.plant.anchor_error_m == 0.015
    assert sub.plant.sensors.current_noise_a == 0.2
    for key in cfg:
        if key not in RUN_ONLY_KEYS:
            assert OmegaConf.to_container(sub[key]) == OmegaConf.to_container(cfg[key]) \
                if OmegaConf.is_config(cfg[key]) else sub[key] == cfg[key], key
    assert (sub.viewer, sub.calibration) == (False, "latest")
    sub.plant.anchor_error_m = 0.0  # a copy: the trial's own config is untouched
    assert cfg.plant.anchor_error_m == 0.015
    validate_config(sub)


def test_the_simulated_instance_key_names_the_plant():
    from ramiel_lab.backend import instance_key
    from ramiel_lab.registry import load_backend

    sim = load_backend("mujoco")

    def key(*ov: str) -> str:
        cfg = compose_config(["trial=continuous_hop", *ov])
        return instance_key(sim, robot_params(cfg.robot), cfg.plant)

    assert key() == "mujoco-ramiel-instance0"  # the default plant: records made so far fit
    assert key("plant=ideal") == key()
    lab, off = key("plant=lab"), key("plant.anchor_error_m=0.015")
    assert re.fullmatch(r"mujoco-ramiel-instance0-lab-[0-9a-f]{8}", lab)
    assert re.fullmatch(r"mujoco-ramiel-instance0-ideal-[0-9a-f]{8}", off)
    keys = {key(), lab, off, key("plant=lab", "plant.anchor_error_m=0.015"),
            key("plant.sensors.t265_rate_hz=100"), key("robot.instance.seed=3", "plant=lab")}
    assert len(keys) == 6  # two plants never share a calibration
    assert key("plant=lab") == lab  # and the same plant always finds its own

    class Robot(sim):  # type: ignore[misc,valid-type]
        is_simulation = False  # the real robot is the plant: the key ignores cfg.plant

    cfg = compose_config(["plant=lab"])
    assert instance_key(Robot, robot_params(cfg.robot), cfg.plant) == "mujoco-ramiel"


def test_get_reads_every_kind_of_node_without_omegaconf_errors(monkeypatch):
    """``validation.get`` walks DictConfigs, dataclasses and dicts; on a DictConfig it
    must not probe attribute names (each miss makes OmegaConf format an error: the range
    check did ~1,300 of them, a third of its time)."""
    import dataclasses

    import omegaconf._utils
    from omegaconf import OmegaConf

    from ramiel_lab import validation as v

    @dataclasses.dataclass
    class Leaf:
        keys: float = 2.0  # a field named like a mapping's method: still an attribute

    cfg = OmegaConf.create({"a": {"b": 1.5, "d": {"e": [1, 2]}}})
    mixed = {"x": OmegaConf.create({"leaf": Leaf()}), "y": {"z": 3}}
    formatted = []
    real = omegaconf._utils.format_and_raise

    def spy(*a, **k):
        formatted.append(a)
        return real(*a, **k)

    monkeypatch.setattr(omegaconf._utils, "format_and_raise", spy)
    monkeypatch.setattr(omegaconf.base, "format_and_raise", spy)
    assert v.get(cfg, "a.b") == 1.5
    assert list(v.get(cfg, "a.d.e")) == [1, 2]
    assert v.get(cfg, "a.missing", None) is None
    assert v.get(mixed, "y.z") == 3
    assert v.get(Leaf(), "keys") == 2.0
    with pytest.raises(ConfigError, match=re.escape("missing config key 'a.b.c'")):
        v.get(cfg, "a.b.c")
    with pytest.raises(ConfigError, match=re.escape("missing config key 'a.nope'")):
        v.get(cfg, "a.nope")
    assert formatted == []
    validate_config(compose_config(["trial=continuous_hop"]))
    # what is left is numpy probing ListConfigs for its array protocols (robot_params,
    # the scene's build): 42 here; it was ~1,300 with get() probing attribute names
    assert len(formatted) < 100
