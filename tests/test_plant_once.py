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
