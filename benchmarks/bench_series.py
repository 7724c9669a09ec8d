"""A series as a user runs it (issue 15): ``ramiel-lab run -m trial=continuous_hop
seed='range(N)'`` on 1 worker and on 2 (Hydra's joblib launcher, ``hydra.launcher.n_jobs``),
whole processes measured from outside, in the same run.

Printed (notes): the wall time of each, the speed-up (target: a 16-trial series on 2
workers >= 1.7x faster than on 1), and the series' peak memory: the largest sum of the RSS
of the ``ramiel-lab`` process and all its descendants (joblib's workers), sampled from
``/proc`` every 50 ms, for a series of N trials and of N/4 trials on 2 workers: bounded by
the workers, not the trials, when the two are about equal.

``RAMIEL_BENCH_SERIES_TRIALS`` (default 16) sets N, ``RAMIEL_BENCH_SERIES_HOPS`` (default:
the trial's own 7) the hops of each trial. The robot instance is calibrated first (not
timed). The speed-up needs 2 idle cores: state ``uptime`` beside it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from . import Row

N_TRIALS = int(os.environ.get("RAMIEL_BENCH_SERIES_TRIALS", "16"))
HOPS = os.environ.get("RAMIEL_BENCH_SERIES_HOPS")
EXE = str(Path(sys.executable).parent / "ramiel-lab")
TARGET_SPEEDUP = 1.7
_notes: list[str] = []


def _children() -> dict[int, list[int]]:
    """Parent pid -> child pids, from /proc/<pid>/stat."""
    tree: dict[int, list[int]] = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat") as fh:
                stat = fh.read()
        except OSError:  # gone meanwhile
            continue
        # the command name (field 2) may hold spaces: the ppid follows its closing ')'
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        tree.setdefault(ppid, []).append(int(entry.name))
    return tree


def _rss_kb(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def tree_rss_mb(root: int) -> float:
    """RSS of ``root`` and all its descendants [MB]."""
    tree = _children()
    todo, total_kb = [root], 0
    while todo:
        pid = todo.pop()
        total_kb += _rss_kb(pid)
        todo.extend(tree.get(pid, ()))
    return total_kb / 1024.0


def run_series(n_trials: int, n_jobs: int, cwd: Path) -> tuple[float, float]:
    """Wall seconds and peak tree RSS [MB] of one series of ``n_trials`` continuous hops."""
    args = [EXE, "run", "-m", "trial=continuous_hop", f"seed=range({n_trials})",
            f"hydra.launcher.n_jobs={n_jobs}"]
    if HOPS:
        args.append(f"trial.hops={HOPS}")
    env = {k: v for k, v in os.environ.items() if k != "RAMIEL_LAB_SERIES_DIR"}
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    peak_mb = 0.0
    done = threading.Event()

    def sample() -> None:
        nonlocal peak_mb
        while not done.is_set():
            peak_mb = max(peak_mb, tree_rss_mb(proc.pid))
            done.wait(0.05)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    _out, err = proc.communicate(timeout=3600)
    wall = time.perf_counter() - t0
    done.set()
    sampler.join()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(args[1:])} exited {proc.returncode}: {err[-2000:]}")
    return wall, peak_mb


def run() -> list[Row]:
    _notes.clear()
    with tempfile.TemporaryDirectory(prefix="ramiel-bench-series-") as tmp:
        cwd = Path(tmp)
        subprocess.run([EXE, "run", "trial=calibration"], cwd=cwd, check=True,
                       capture_output=True)
        wall_1, mem_1 = run_series(N_TRIALS, 1, cwd)
        wall_2, mem_2 = run_series(N_TRIALS, 2, cwd)
        small = max(1, N_TRIALS // 4)
        wall_s, mem_s = run_series(small, 2, cwd)
    speedup = wall_1 / wall_2
    _notes.append(f"series of {N_TRIALS} continuous hops: 1 worker {wall_1:.1f} s, 2 workers "
                  f"{wall_2:.1f} s: {speedup:.2f}x (target >= {TARGET_SPEEDUP}x: "
                  f"{'met' if speedup >= TARGET_SPEEDUP else 'NOT met'})")
    _notes.append(f"peak RSS of the process tree: {N_TRIALS} trials on 1 worker {mem_1:.0f} MB, "
                  f"on 2 workers {mem_2:.0f} MB; {small} trials on 2 workers {mem_s:.0f} MB "
                  f"({wall_s:.1f} s)")
    # rows: seconds per trial, as µs like every other row (n = trials)
    return [Row(f"series of {N_TRIALS}, 1 worker: wall per trial", wall_1 / N_TRIALS * 1e6,
                wall_1 / N_TRIALS * 1e6, N_TRIALS),
            Row(f"series of {N_TRIALS}, 2 workers: wall per trial", wall_2 / N_TRIALS * 1e6,
                wall_2 / N_TRIALS * 1e6, N_TRIALS)]


def notes() -> list[str]:
    return list(_notes)
