"""Shared fixtures: the composed config and the robot parameters (hydra compose)."""

from __future__ import annotations

import os
import random
import subprocess

import numpy as np
import pytest
from hydra import compose, initialize_config_module

from ramiel_lab.registry import register_all_configs
from ramiel_lab.robot import RobotParams, robot_params


def compose_config(overrides: list[str] | None = None):
    """The full config (trial, backend=mujoco, robot) as ``ramiel-lab run`` composes it."""
    register_all_configs()
    with initialize_config_module("ramiel_lab_conf", version_base="1.3"):
        return compose("config", overrides=list(overrides or []))


@pytest.fixture(autouse=True)
def _no_hydra_left_initialized():
    """Every test leaves Hydra's global state as it found it: the CLI run in-process
    (CliRunner) must clear what it set up, or a later test's composition in the same
    xdist worker fails ("GlobalHydra is already initialized")."""
    from hydra.core.global_hydra import GlobalHydra

    before = GlobalHydra.instance().is_initialized()
    yield
    after = GlobalHydra.instance().is_initialized()
    if after and not before:
        GlobalHydra.instance().clear()
        pytest.fail("the test left Hydra's GlobalHydra initialized")


@pytest.fixture(scope="session")
def cfg():
    return compose_config()


@pytest.fixture(scope="session")
def robot(cfg) -> RobotParams:
    return robot_params(cfg.robot)


@pytest.fixture(scope="session")
def backend_cfg(cfg):
    return cfg.backend


@pytest.fixture
def make_backend(backend_cfg, robot):
    """Factory for connected MuJoCo backends (shut down after the test); ``plant``: a
    ``cfg.plant`` override mapping (None: plant=ideal)."""
    from ramiel_lab_plugins.mujoco import MujocoBackend

    made = []

    def make(bcfg=None, rbt=None, control_rate_hz=1000.0, seed=0, plant=None):
        be = MujocoBackend(bcfg if bcfg is not None else backend_cfg,
                           rbt if rbt is not None else robot,
                           control_rate_hz=control_rate_hz, rng=np.random.default_rng(seed),
                           plant=plant)
        be.connect()
        made.append(be)
        return be

    yield make
    for be in made:
        be.shutdown()


@pytest.fixture
def tiny_tmpfs(tmp_path):
    """A real 3 MB tmpfs, for the full-disk tests (root only; skipped where mounting is
    not allowed)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def one_error_line(r: subprocess.CompletedProcess) -> str:
    """The CLI's user-error contract: exit 2, no traceback, one stderr line
    ``ramiel-lab: error: …`` (returned)."""
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("ramiel-lab: error: "), lines[0]
    return lines[0]


def udp_bus_overrides(backend: str = "wire_modules", *, group: str = "239.74") -> list[str]:
    """Overrides for three wire-module buses on udp_multicast groups and ports of their own
    (random, so tests in parallel do not hear each other)."""
    base = random.randint(20000, 60000)
    grp = random.randint(30, 200)
    buses = ("backend.buses=["
             f"{{channel: '{group}.{grp}.1', modules: [1], body: true, kwargs: {{port: {base}}}}}, "
             f"{{channel: '{group}.{grp}.2', modules: [2], kwargs: {{port: {base + 1}}}}}, "
             f"{{channel: '{group}.{grp}.3', modules: [3], kwargs: {{port: {base + 2}}}}}]")
    return [f"backend={backend}", "backend.interface=udp_multicast", buses]
