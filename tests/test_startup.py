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
