"""Start-up of the command line, as a user meets it (issue 15): whole-process times of
``ramiel-lab`` measured from outside, each run a fresh process (imports, config
composition, checks, the trial, its record).

* ``--help``: the top-level help (target ≤ 0.3 s).
* a 0.001 s trial (``trial.max_duration_s=0.001``): ``calibration`` (needs no
  calibration record) and ``continuous_hop`` (its robot instance calibrated by a first,
  untimed run) — start-up and recording alone (target ≤ 1.5 s).
* a whole ``calibration`` trial: the process's time beyond the trial's own wall time
  (``wall_time_s`` of its summary; target ≤ 1.0 s).

Medians of ``N_RUNS`` runs (``RAMIEL_BENCH_STARTUP_RUNS``, default 3); the notes give CPU
time too (user + system of the child), which a loaded machine inflates less than wall
time.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import Row, row

N_RUNS = int(os.environ.get("RAMIEL_BENCH_STARTUP_RUNS", "3"))
EXE = str(Path(sys.executable).parent / "ramiel-lab")
TARGET_HELP_S = 0.3
TARGET_TINY_TRIAL_S = 1.5
TARGET_OVERHEAD_S = 1.0
TINY = "trial.max_duration_s=0.001"
_notes: list[str] = []


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items()
            if k not in ("HYDRA_FULL_ERROR", "RAMIEL_LAB_SERIES_DIR")}


def time_process(args: list[str], cwd: Path) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of one ``ramiel-lab ARGS`` process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run([EXE, *args], cwd=cwd, capture_output=True, text=True, env=_env(),
                       timeout=600)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise RuntimeError(f"ramiel-lab {' '.join(args)} exited {r.returncode}: {r.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _latest_wall_time_s(runs: Path, trial: str) -> float:
    import pyarrow.parquet as pq

    d = sorted(p for p in runs.glob(f"*-{trial}-s*") if (p / "summary.parquet").exists())[-1]
    return float(pq.read_table(d / "summary.parquet").column("wall_time_s")[0].as_py())


def _measure(name: str, args: list[str], cwd: Path, target_s: float,
             overhead_of: str | None = None) -> Row:
    walls, cpus, extra = [], [], []
    for _ in range(N_RUNS):
        w, c = time_process(args, cwd)
        walls.append(w)
        cpus.append(c)
        if overhead_of is not None:  # the process beyond the trial's own wall time
            extra.append(w - _latest_wall_time_s(cwd / "runs", overhead_of))
    shown = np.asarray(extra if overhead_of else walls)
    med = float(np.median(shown))
    _notes.append(f"{name}: median {med:.2f} s (CPU {np.median(cpus):.2f} s) over {N_RUNS} "
                  f"runs, target ≤ {target_s:g} s: {'met' if med <= target_s else 'NOT met'}")
    return row(name, shown * 1e6)


def run() -> list[Row]:
    _notes.clear()
    with tempfile.TemporaryDirectory(prefix="ramiel-bench-startup-") as tmp:
        cwd = Path(tmp)
        rows = [_measure("ramiel-lab --help (whole process)", ["--help"], cwd,
                         TARGET_HELP_S)]
        rows.append(_measure("run trial=calibration, 0.001 s trial (whole process)",
                             ["run", "trial=calibration", TINY], cwd, TARGET_TINY_TRIAL_S))
        time_process(["run", "trial=calibration"], cwd)  # the record continuous_hop uses
        rows.append(_measure("run trial=continuous_hop, 0.001 s trial (whole process)",
                             ["run", "trial=continuous_hop", TINY], cwd,
                             TARGET_TINY_TRIAL_S))
        rows.append(_measure("run trial=calibration: process minus the trial's wall_time_s",
                             ["run", "trial=calibration"], cwd, TARGET_OVERHEAD_S,
                             overhead_of="calibration"))
    return rows


def notes() -> list[str]:
    return list(_notes)
