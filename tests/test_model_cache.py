"""The MuJoCo scene is compiled once per process (``compiled_scene``): what the range
check compiled, the backend reuses, and it is the same model bit for bit."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from conftest import compose_config
from ramiel_lab_plugins.mujoco import MujocoBackend
from ramiel_lab_plugins.mujoco import model as model_mod
from ramiel_lab_plugins.mujoco.config import MujocoBackendConfig
from ramiel_lab_plugins.mujoco.model import build_model, compiled_scene, model_hash, scene_xml

from ramiel_lab.robot import robot_params
from ramiel_lab.schemas import as_dataclass


def _mjb(m: mujoco.MjModel) -> bytes:
    """The model as MuJoCo's binary file: every size, option and array."""
    buf = np.empty(mujoco.mj_sizeModel(m), np.uint8)
    mujoco.mj_saveModel(m, None, buf)
    return buf.tobytes()


@pytest.fixture
def count_builds(monkeypatch):
    model_mod._compiled.clear()
    n = [0]
    build = model_mod.build_spec

    def counted(*a, **k):
        n[0] += 1
        return build(*a, **k)

    monkeypatch.setattr(model_mod, "build_spec", counted)
    yield n
    model_mod._compiled.clear()


def test_cached_scene_equals_a_fresh_compile(robot, backend_cfg, count_builds):
    bcfg = as_dataclass(backend_cfg, MujocoBackendConfig)
    m1, h1 = compiled_scene(robot, bcfg)
    m2, h2 = compiled_scene(robot_params(compose_config().robot), bcfg)  # equal values
    assert count_builds[0] == 1
    fresh = build_model(robot, bcfg)
    assert _mjb(m1) == _mjb(fresh) == _mjb(m2)
    assert h1 == h2 == model_hash(scene_xml(robot, bcfg))
    # each call has its own copy: the plant changes its model's parameters
    assert m1 is not m2
    m1.body_mass[:] *= 2.0
    m3, _ = compiled_scene(robot, bcfg)
    assert _mjb(m3) == _mjb(fresh)


def test_other_inputs_compile_another_scene(robot, backend_cfg, count_builds):
    bcfg = as_dataclass(backend_cfg, MujocoBackendConfig)
    m1, h1 = compiled_scene(robot, bcfg)
    m2, h2 = compiled_scene(robot, dataclasses.replace(bcfg, solver_iterations=
                                                       bcfg.solver_iterations + 1))
    heavier = dataclasses.replace(robot, leg_anchors_m=robot.leg_anchors_m + 1e-3)
    m3, h3 = compiled_scene(heavier, bcfg)
    assert count_builds[0] == 3
    assert m2.opt.iterations == m1.opt.iterations + 1
    assert len({h1, h2, h3}) == 3
    assert _mjb(m3) == _mjb(build_model(heavier, bcfg)) != _mjb(m1)


@pytest.mark.parametrize(("overrides", "builds"), [
    (["plant=ideal"], 1), (["plant=lab"], 1),
    # a plant that changes the robot as built: the backend's scene is another one
    (["plant=lab", "plant.body_mass_scale=1.1"], 2)])
def test_range_check_then_backend_compiles_once(overrides, builds, count_builds):
    """``ramiel-lab run``'s path: the range check, then the backend's connect; the
    connected backend's model equals the one a cold process builds."""
    cfg = compose_config(overrides)
    robot = robot_params(cfg.robot)

    def connected():
        be = MujocoBackend(cfg.backend, robot, control_rate_hz=float(cfg.control_rate_hz),
                           rng=np.random.default_rng(0), plant=cfg.plant)
        be.connect()
        return be

    MujocoBackend.check_config(cfg)
    warm = connected()
    assert count_builds[0] == builds
    model_mod._compiled.clear()
    cold = connected()
    try:
        assert _mjb(warm.model) == _mjb(cold.model)
        assert warm.xml_hash == cold.xml_hash
    finally:
        warm.shutdown()
        cold.shutdown()
