"""``cfg.plant`` is converted to a PlantConfig once per process for the same values
(``runner._plant_of``): the instance key and the backend's plant are what a fresh
conversion gives."""

from __future__ import annotations

from conftest import compose_config

from ramiel_lab import runner
from ramiel_lab.backend import instance_key
from ramiel_lab.registry import load_backend
from ramiel_lab.robot import robot_params
from ramiel_lab.schemas import plant_config


def test_plant_converted_once_with_the_same_values(monkeypatch):
    runner._plants.clear()
    calls = []
    real = plant_config

    def counted(node):
        calls.append(node)
        return real(node)

    import ramiel_lab.schemas

    monkeypatch.setattr(ramiel_lab.schemas, "plant_config", counted)
    backend = load_backend("mujoco")
    for overrides in (["plant=lab"], ["plant=ideal"],
                      ["plant=lab", "plant.body_mass_scale=1.1"]):
        cfg = compose_config(overrides)
        robot = robot_params(cfg.robot)
        before = len(calls)
        a, b = runner._plant_of(cfg), runner._plant_of(cfg)
        assert a is b and len(calls) == before + 1
        assert a == real(cfg.plant)
        assert instance_key(backend, robot, a) == instance_key(backend, robot, cfg.plant)
        copy = runner._plant_copy(cfg)
        assert copy == a and copy is not a
    keys = {instance_key(backend, robot_params(compose_config(o).robot),
                         runner._plant_of(compose_config(o)))
            for o in (["plant=lab"], ["plant=ideal"],
                      ["plant=lab", "plant.body_mass_scale=1.1"])}
    assert len(keys) == 3
    assert len(calls) == 3
    runner._plants.clear()


def test_robot_params_built_once_per_values_with_arrays_of_its_own(monkeypatch):
    """``robot_params`` builds the read-only tree once per robot values (issue 15: ~25 ms
    each, 3-4 times a run); every caller still gets arrays it may change, and other values
    give other parameters."""
    from dataclasses import fields

    import numpy as np

    from ramiel_lab import robot as robot_mod

    robot_mod._built.clear()
    builds = []
    real = robot_mod._build
    monkeypatch.setattr(robot_mod, "_build", lambda c: builds.append(c) or real(c))
    node = compose_config([]).robot
    a, b = robot_params(node), robot_params(compose_config([]).robot)
    assert len(builds) == 1
    fresh = real(robot_mod.OmegaConf.create(robot_mod.OmegaConf.to_container(node)))
    for f in fields(a):
        va, vb, vf = getattr(a, f.name), getattr(b, f.name), getattr(fresh, f.name)
        if isinstance(va, np.ndarray):
            assert va is not vb and np.array_equal(va, vb) and np.array_equal(va, vf)
        else:
            assert va == vb == vf
    a.body_anchors_m[0, 0] += 1.0  # a caller's change stays its own
    assert robot_params(node).body_anchors_m[0, 0] == fresh.body_anchors_m[0, 0]
    other = robot_params(compose_config(["robot.motor.current_limit_a=40"]).robot)
    assert len(builds) == 2 and other.i_max_a == 40.0 != a.i_max_a
