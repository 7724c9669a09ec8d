"""Start-up work of ``ramiel-lab run`` (issue 15): the config is composed once and
checked once per process, however many layers (the CLI's pre-check, Hydra, the runner)
look at it. Counted, not timed (the machines are shared; ``benchmarks/bench_startup.py``
times the whole process). A real ``ramiel-lab run`` in a subprocess, with Hydra's config
loader and the range checks wrapped in counters."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

COUNTING_MAIN = textwrap.dedent("""
    import atexit, sys
    from hydra._internal.config_loader_impl import ConfigLoaderImpl
    import ramiel_lab.validation as validation

    n = {"compose": 0, "validate": 0}
    load, check = ConfigLoaderImpl.load_configuration, validation.validate_config

    def counted_load(self, *a, **k):
        n["compose"] += 1
        return load(self, *a, **k)

    def counted_check(*a, **k):
        n["validate"] += 1
        return check(*a, **k)

    ConfigLoaderImpl.load_configuration = counted_load
    validation.validate_config = counted_check  # before the runner imports it
    atexit.register(lambda: print(f"COUNTS compose={n['compose']} "
                                  f"validate={n['validate']}", file=sys.stderr))
    sys.argv = ["ramiel-lab", *sys.argv[1:]]
    from ramiel_lab.cli import main
    main()
""")


def counts(*args: str, cwd: Path) -> tuple[subprocess.CompletedProcess, dict[str, int]]:
    env = {k: v for k, v in os.environ.items() if k not in ("HYDRA_FULL_ERROR",
                                                           "RAMIEL_LAB_SERIES_DIR")}
    r = subprocess.run([sys.executable, "-c", COUNTING_MAIN, *args], cwd=cwd,
                       capture_output=True, text=True, timeout=300, env=env)
    m = re.search(r"COUNTS compose=(\d+) validate=(\d+)", r.stderr)
    assert m, (r.stdout, r.stderr)
    return r, {"compose": int(m.group(1)), "validate": int(m.group(2))}


@pytest.mark.parametrize("extra", [[], ["hydra.run.dir=runs/mine"]])
def test_a_run_composes_and_checks_its_config_once(tmp_path, extra):
    """It was composed four times (pre-check, Hydra's mode probe, Hydra's run; ~0.3 s
    each) and range-checked three times (~0.15 s each: the backend compiles its model)."""
    r, n = counts("run", "trial=calibration", "trial.max_duration_s=0.001", *extra,
                  cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "max_duration_s=0.001 s reached" in r.stdout
    assert n == {"compose": 1, "validate": 1}, n


IMPORTS_MAIN = textwrap.dedent("""
    import atexit, sys
    WATCH = ("cvxpy", "matplotlib", "glfw", "can", "ramiel_lab_plugins.wire_modules",
             "ramiel_lab_trials.stand", "ramiel_lab_trials.hop", "ramiel_lab_trials.calibration",
             "scipy", "filterpy", "pandas")
    atexit.register(lambda: print("IMPORTED " + ",".join(m for m in WATCH if m in sys.modules),
                                  file=sys.stderr))
    sys.argv = ["ramiel-lab", *sys.argv[1:]]
    from ramiel_lab.cli import main
    main()
""")


def imported(*args: str, cwd: Path) -> tuple[subprocess.CompletedProcess, set[str]]:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "HYDRA_FULL_ERROR")}
    r = subprocess.run([sys.executable, "-c", IMPORTS_MAIN, *args], cwd=cwd,
                       capture_output=True, text=True, timeout=300, env=env)
    m = re.search(r"IMPORTED (\S*)", r.stderr)
    assert m, (r.stdout, r.stderr)
    return r, set(filter(None, m.group(1).split(",")))


def test_a_run_imports_only_what_it_uses(tmp_path):
    """(issue 15) A single run imports the chosen trial and backend plugins only (not the
    wire-modules backend and its python-can, not the other trials), no cvxpy (the QP's
    test reference), no matplotlib (plots) and no GLFW (MuJoCo's offscreen renderer)."""
    r, mods = imported("run", "trial=calibration", "trial.max_duration_s=0.001", cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert mods == {"ramiel_lab_trials.calibration"}, mods
    # a series (or any override of the groups the shortcut does not read) stores them all
    r, mods = imported("run", "trial=calibration", "--cfg", "job", cwd=tmp_path)
    assert r.returncode == 0 and "jig_pose" in r.stdout, r.stderr
    assert {"ramiel_lab_plugins.wire_modules", "ramiel_lab_trials.stand"} <= mods, mods


@pytest.mark.parametrize("argv, chosen", [
    ([], {"trial": "calibration", "backend": "mujoco"}),
    (["trial=continuous_hop", "seed=3", "trial.max_duration_s=1"],
     {"trial": "continuous_hop", "backend": "mujoco"}),
    (["backend=wire_modules", "trial=stand"], {"trial": "stand", "backend": "wire_modules"}),
    (["-m", "trial=calibration"], None),
    (["+trial=stand"], None),
    (["trial@x=stand"], None),
    (["-cn", "other"], None),
    (["trial='a b'"], None),
])
def test_the_chosen_plugins_are_read_from_the_overrides(argv, chosen):
    from ramiel_lab.cli import _chosen_plugins, _parse_run_args

    assert _chosen_plugins(_parse_run_args(argv)) == chosen


def test_a_composition_the_chosen_plugins_cannot_make_stores_them_all(monkeypatch):
    """A composition that fails with only the chosen plugins stored (e.g. a config that
    pulls in another plugin's schema) stores every plugin and composes again, so the
    result, or the error, is what it is with all of them."""
    from types import SimpleNamespace

    from ramiel_lab import hydra_app

    stored: list[object] = []
    some, every = hydra_app.register_configs, hydra_app.register_all_configs
    monkeypatch.setattr(hydra_app, "register_configs",
                        lambda only: (stored.append(only), some(only)))
    monkeypatch.setattr(hydra_app, "register_all_configs",
                        lambda: (stored.append("all"), every()))
    args = SimpleNamespace(config_name=None, config_path=None, config_dir=None)
    session = hydra_app.HydraSession(args, {"trial": "stand", "backend": "mujoco"})
    real, tries = session.hydra.compose_config, []

    def compose(**kw):
        tries.append(len(stored))
        if len(tries) == 1:
            raise RuntimeError("no base_other_plugin in the ConfigStore")
        return real(**kw)

    monkeypatch.setattr(session.hydra, "compose_config", compose)
    try:
        cfg = session.compose(["trial=stand"], multirun=False)
        assert cfg.trial.name == "stand" and not session.partial
        assert stored == [{"trial": "stand", "backend": "mujoco"}, "all"] and tries == [1, 2]
        # with every plugin stored, an error is the error
        monkeypatch.setattr(session.hydra, "compose_config",
                            lambda **kw: (_ for _ in ()).throw(RuntimeError("bad")))
        with pytest.raises(RuntimeError, match="bad"):
            session.compose(["trial=stand"], multirun=False)
    finally:
        session.close()


def test_a_hop_run_imports_no_scipy(tmp_path):
    """(issue 15) A single hop trial (the EKF, the tension QP, the hop controller, the
    events) runs without scipy: importing ``scipy.linalg`` for the EKF's 6×6 solve cost a
    run ~20 MB of its peak memory and ~0.15 s; numpy's own LAPACK ``dgesv`` gives the
    same bits. (filterpy, which imports scipy, is the EKF's test reference only.)"""
    r, mods = imported("run", "trial=calibration", cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert mods == {"ramiel_lab_trials.calibration"}, mods
    r, mods = imported("run", "trial=continuous_hop", "trial.max_duration_s=0.05", cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "max_duration_s=0.05 s reached" in r.stdout, r.stdout
    assert mods == {"ramiel_lab_trials.hop"}, mods


def test_a_run_imports_no_pandas(tmp_path):
    """(issue 15) A single run, to its end (the hop trial's events and summary, the
    summary and events Parquet files, the timeseries consolidated), never imports pandas:
    it cost a run +43-47 MB of its peak memory and 0.26-0.46 s. pandas stays what the
    readers, ``stats``, ``plot`` and ``recover`` use. (The other tests here watch it too:
    a calibration and a stopped hop trial, which summarise from the file.)"""
    r, mods = imported("run", "trial=calibration", cwd=tmp_path)  # the robot's calibration
    assert r.returncode == 0 and mods == {"ramiel_lab_trials.calibration"}, (r.stderr, mods)
    r, mods = imported("run", "trial=continuous_hop", "trial.hops=1", "seed=2", cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "status=completed hops=1" in r.stdout, r.stdout
    assert mods == {"ramiel_lab_trials.hop"}, mods
    # what it wrote reads back through the readers (with pandas, in this process)
    from ramiel_lab import results

    run_dir = next(p for p in (tmp_path / "runs").iterdir() if "continuous_hop" in p.name)
    summary, events = results.read_summary(run_dir), results.read_events(run_dir)
    assert str(summary["hop_count"].dtype) == "Int64" and summary["hop_count"].iloc[0] == 1
    assert str(events["hop"].dtype) == "Int64" and len(events) == 1
