"""Trial series (``ramiel-lab run -m``) through Hydra's real launchers: joblib (local
workers, the default) and submitit_local. Real subprocesses of the installed console
script, Parquet read back with pyarrow. Tiny series: calibration trials (~1 s each) and
``continuous_hop`` with ``trial.hops=1``; 2 workers (``hydra.launcher.n_jobs=2``).

A trial that raises: a *real* config value that makes the simulated robot fault
mid-trial (``robot.wire.breaking_tension_n=231``: a wire snaps at the first push, a
BackendFault), and, for a bug in a trial (the runner records a fault and re-raises), a
test-only trial plugin registered through the ``ramiel_lab.trials`` entry point of a tiny
distribution put on the workers' ``PYTHONPATH`` — the way a lab adds its own trials.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from ramiel_lab.results import is_running

EXE = str(Path(sys.executable).parent / "ramiel-lab")
TWO = "hydra.launcher.n_jobs=2"


def cli(*args: str, cwd: Path, env: dict | None = None, timeout: float = 300
        ) -> subprocess.CompletedProcess:
    e = {k: v for k, v in os.environ.items() if k not in ("HYDRA_FULL_ERROR",
                                                         "RAMIEL_LAB_SERIES_DIR")}
    e.update(env or {})
    return subprocess.run([EXE, "run", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=e)


def series_dirs(runs: Path) -> list[Path]:
    return sorted(runs.glob("series-*"))


def trial_dirs(series: Path) -> list[Path]:
    return sorted(d for d in series.iterdir() if d.is_dir() and not d.name.startswith("."))


def summary(d: Path) -> dict:
    return pq.read_table(d / "summary.parquet").to_pylist()[0]


def record(series: Path) -> dict:
    return json.loads((series / "series.json").read_text())


def counts(rec: dict) -> dict:
    return {k: v for k, v in rec["counts"].items() if v}


def assert_complete(d: Path, *, rows: bool = True) -> None:
    names = {p.name for p in d.iterdir()}
    assert {"summary.parquet", "timeseries.parquet", "provenance.json"} <= names, names
    assert "timeseries.parts" not in names and ".ramiel_lab.lock" not in names, names
    assert pq.read_table(d / "timeseries.parquet").num_rows > 0 or not rows


# --------------------------------------------------------------------------- joblib


def test_joblib_series_on_two_workers_records_series_json_and_series_id(tmp_path):
    r = cli("-m", TWO, "trial=calibration", "seed=0,1,2,3", cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    (series,) = series_dirs(tmp_path / "runs")
    rec = record(series)
    assert rec["series_id"] == series.name and rec["state"] == "finished"
    assert counts(rec) == {"completed": 4}
    assert rec["overrides"] == ["trial=calibration", "seed=0,1,2,3"]
    assert rec["sweep"] == {"seed": ["0", "1", "2", "3"]}
    assert [j[-1] for j in rec["jobs"]] == ["seed=0", "seed=1", "seed=2", "seed=3"]
    assert rec["launcher"] == "joblib" and rec["hydra_overrides"] == [TWO]
    start, end = (dt.datetime.fromisoformat(rec[k]) for k in ("started", "ended"))
    assert start < end
    dirs = trial_dirs(series)
    assert len(dirs) == 4
    rows = [summary(d) for d in dirs]
    assert {s["series_id"] for s in rows} == {series.name}
    assert sorted(s["seed"] for s in rows) == [0, 1, 2, 3]
    assert {t["trial_id"] for t in rec["trials"]} == {d.name for d in dirs}
    # the jobs ran in two worker processes, not in the CLI
    outcomes = [json.loads(p.read_text()) for p in (series / ".jobs").rglob("*.json")]
    assert len({o["pid"] for o in outcomes}) == 2, outcomes
    # the end of the series says where it is; no progress line off a terminal
    assert f"series: {series}" in r.stdout and "completed 4" in r.stdout
    assert "remaining" not in r.stderr + r.stdout


def test_two_series_started_in_the_same_second_get_different_folders(tmp_path):
    from ramiel_lab.runner import series_dirname
    from ramiel_lab.series import create_series_dir

    now = dt.datetime(2026, 1, 2, 3, 4, 5, 678901)
    assert series_dirname("calibration", now) != series_dirname("calibration", now)
    a = create_series_dir(tmp_path, "calibration", now)
    b = create_series_dir(tmp_path, "calibration", now)
    assert a != b and a.is_dir() and b.is_dir()
    # two real series at once: two folders, two ids, two multirun.yaml
    runs = tmp_path / "runs"
    procs = [subprocess.Popen([EXE, "run", "-m", "hydra.launcher.n_jobs=1", "trial=calibration",
                               "seed=0"], cwd=tmp_path, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, (out, err)
    s1, s2 = series_dirs(runs)
    for s in (s1, s2):
        assert (s / "multirun.yaml").is_file() and record(s)["series_id"] == s.name
        (d,) = trial_dirs(s)
        assert summary(d)["series_id"] == s.name


def test_a_faulting_trial_is_recorded_and_the_series_goes_on(tmp_path):
    """A wire that snaps above 231 N snaps at the first push of a hop: a real fault of
    the simulated robot in the middle of the trial. The other trial hops; the series ends
    normally, counts both and prints the hop-count table. One worker calibrates the robot
    instance; the other waits for it and uses its record (the calibration lock)."""
    r = cli("-m", TWO, "trial=continuous_hop", "trial.hops=1",
            "robot.wire.breaking_tension_n=1000,231", cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    (series,) = series_dirs(tmp_path / "runs")
    rec = record(series)
    assert counts(rec) == {"completed": 1, "fault": 1}, rec["trials"]
    by_job = {t["job"]: t for t in rec["trials"]}
    assert by_job[1]["status"] == "fault" and "snapped" in by_job[1]["status_reason"]
    rows = {summary(d)["status"]: summary(d) for d in trial_dirs(series)}
    assert rows["fault"]["status_reason"] == "wire 3 snapped" or "snapped" in \
        rows["fault"]["status_reason"]
    assert rows["completed"]["hop_count"] == 1
    for d in trial_dirs(series):
        assert_complete(d)
    # the hop-count table of the series, from the stats library
    assert "Number of continuous jumps | 1 | 0 |" in r.stdout.replace("  ", " ") or \
        ("Number of continuous jumps" in r.stdout and "| 1 |" in r.stdout), r.stdout
    # one automatic calibration for the two parallel trials
    cals = [p for p in (tmp_path / "runs" / "calibrations").glob("*.json")
            if not p.name.startswith("latest-")]
    assert len(cals) == 1, cals
    assert {s["calibration_id"] for s in rows.values()} == {cals[0].stem}


CRASH_PLUGIN = '''
"""A test-only trial: logs a few ticks, then (for seed ``crash_seed``) hits a bug."""
from dataclasses import dataclass

import numpy as np

from ramiel_lab.backend import Command
from ramiel_lab.schemas import TrialConfig
from ramiel_lab.trial import Trial, TrialOutcome


@dataclass
class CrashConfig(TrialConfig):
    name: str = "crash"
    max_duration_s: float = 10.0
    crash_seed: int = 1
    refuse_seed: int = 2
    ticks: int = 300


class CrashTrial(Trial):
    """Test trial: a bug mid-trial for one seed, a refused request for another."""
    name = "crash"
    config_schema = CrashConfig
    needs_calibration = False

    def run(self):
        ctx = self.ctx
        if ctx.cfg.seed == self.cfg.refuse_seed:
            return TrialOutcome("aborted", "refused: test refusal", refused=True)
        cmd = Command.tensions(np.zeros(6))
        for i in range(self.cfg.ticks):
            applied, reading = ctx.tick(cmd)
            ctx.log_tick(reading, applied, phase="idle", tension_cmd_n=cmd.values)
            if i == 150 and ctx.cfg.seed == self.cfg.crash_seed:
                raise ZeroDivisionError("test trial: a bug mid-trial")
        return TrialOutcome("completed")
'''


@pytest.fixture
def crash_plugin(tmp_path) -> dict:
    """A distribution with a ``ramiel_lab.trials`` entry point on PYTHONPATH (no install)."""
    site = tmp_path / "site"
    info = site / "ramiel_test_crash-0.1.dist-info"
    info.mkdir(parents=True)
    (site / "ramiel_test_crash.py").write_text(textwrap.dedent(CRASH_PLUGIN))
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ramiel-test-crash\n"
                                   "Version: 0.1\n")
    (info / "entry_points.txt").write_text("[ramiel_lab.trials]\n"
                                           "crash = ramiel_test_crash:CrashTrial\n")
    return {"PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}


def test_a_trial_that_raises_is_a_recorded_fault_and_the_series_goes_on(tmp_path,
                                                                        crash_plugin):
    """Before: the runner's re-raise made Hydra fail the whole series with a traceback
    (exit 1), and a refused trial's exit 2 inside a joblib worker aborted the others."""
    r = cli("-m", TWO, "trial=crash", "seed=0,1,2,3", cwd=tmp_path, env=crash_plugin)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    (series,) = series_dirs(tmp_path / "runs")
    rec = record(series)
    assert counts(rec) == {"completed": 2, "fault": 1, "aborted": 1}, rec["trials"]
    rows = {summary(d)["seed"]: summary(d) for d in trial_dirs(series)}
    assert sorted(rows) == [0, 1, 2, 3]
    assert rows[1]["status"] == "fault"
    assert rows[1]["status_reason"] == "internal error: ZeroDivisionError: test trial: a bug " \
                                       "mid-trial"
    assert rows[2]["status"] == "aborted" and rows[2]["status_reason"].startswith("refused")
    for d in trial_dirs(series):
        assert_complete(d, rows=summary(d)["seed"] != 2)  # a refused trial never moved
    assert pq.read_table(trial_dirs(series)[0] / "timeseries.parquet").num_rows > 100
    (crashed,) = [json.loads(p.read_text()) for p in (series / ".jobs").rglob("*.json")
                  if json.loads(p.read_text())["job"] == 1]
    assert "ZeroDivisionError" in crashed["traceback"]
    assert "job 1 (trial=crash seed=1): fault: internal error" in r.stdout


# --------------------------------------------------------------------------- resume


def test_resume_runs_only_what_is_not_done(tmp_path):
    args = ["-m", TWO, "trial=calibration", "seed=0,1,2"]
    r = cli(*args, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (series,) = series_dirs(tmp_path / "runs")
    kept = {summary(d)["seed"]: d for d in trial_dirs(series)}
    before = {s: (d / "summary.parquet").read_bytes() for s, d in kept.items()}
    import shutil

    shutil.rmtree(kept.pop(1))  # as if job 1 had never run
    r = cli(*args, "resume=true", cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert series_dirs(tmp_path / "runs") == [series]  # no new series
    rec = record(series)
    assert counts(rec) == {"completed": 3} and rec["state"] == "finished"
    assert [(run["resume"], run["skipped"], run["ran"]) for run in rec["runs"]] == \
        [(False, 0, 3), (True, 2, 1)]
    now = {summary(d)["seed"]: d for d in trial_dirs(series)}
    assert sorted(now) == [0, 1, 2]
    for s, d in kept.items():  # the done trials are untouched
        assert now[s] == d and (d / "summary.parquet").read_bytes() == before[s]
    assert summary(now[1])["series_id"] == series.name
    assert "2 done earlier, skipped" in r.stdout
    # resume=SERIES_DIR: nothing left to do (one worker: the jobs in the CLI's own process,
    # no worker processes started only to skip; the launcher is not part of the overrides)
    r = cli("-m", "hydra.launcher.n_jobs=1", *args[2:], f"resume={series}", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert len(trial_dirs(series)) == 3 and record(series)["runs"][-1]["ran"] == 0
    # another sweep is not this series
    r = cli("-m", "trial=calibration", "seed=0,1", "resume=true", cwd=tmp_path)
    assert r.returncode == 2 and "no series under runs was run with these overrides" in \
        r.stderr, r.stderr
    r = cli("-m", "trial=calibration", "seed=5", f"resume={series}", cwd=tmp_path)
    assert r.returncode == 2 and "was run with other overrides" in r.stderr
    r = cli("trial=calibration", "resume=true", cwd=tmp_path)
    assert r.returncode == 2 and "add -m" in r.stderr


# --------------------------------------------------------------------------- stops

LONG = ["trial=calibration", "trial.check_move_s=8", "trial.max_duration_s=100"]


def _start(tmp_path: Path, *args: str) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k != "RAMIEL_LAB_SERIES_DIR"}
    return subprocess.Popen([EXE, "run", *args], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)  # its own process group, as in a shell


def _wait_running(runs: Path, n: int, p: subprocess.Popen, timeout: float = 120) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and p.poll() is None:
        dirs = [d for s in series_dirs(runs) for d in trial_dirs(s)] if runs.exists() else []
        if sum(is_running(d) for d in dirs) >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"{n} trials never ran at once")


def _stop_series(tmp_path: Path, args: list[str], running: int,
                 sig: str) -> tuple[Path, dict, str, str]:
    """Start a series, wait until ``running`` trials run, stop it as a terminal's Ctrl-C
    (SIGINT to the process group) or a scheduler's SIGTERM (to the CLI alone) does, and
    check the common ending: exit 130, no traceback, series.json ``stopped``."""
    p = _start(tmp_path, *args)
    _wait_running(tmp_path / "runs", running, p)
    time.sleep(0.3)
    if sig == "SIGINT":
        os.killpg(p.pid, signal.SIGINT)
    else:
        os.kill(p.pid, signal.SIGTERM)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, (out, err)
    assert "Traceback" not in err + out
    (series,) = series_dirs(tmp_path / "runs")
    rec = record(series)
    assert rec["state"] == "stopped", rec
    return series, rec, out, err


# ctrl-c (stop, then resume: two series of 100 s-limited trials) is slow; sigterm-cli stays
@pytest.mark.parametrize("how", [pytest.param("ctrl-c", marks=pytest.mark.slow), "sigterm-cli"])
def test_a_stop_ends_the_series_with_complete_aborted_records(tmp_path, how):
    """Ctrl-C in a terminal: SIGINT to the whole process group — the CLI and all its
    joblib workers, here one of them idle (3 workers, 2 trials): an idle worker that died
    of it would make joblib abort the series and kill the others mid-record. SIGTERM to
    the CLI alone (2 workers, 3 trials): the series' stop marker stops the workers and
    the queued trial never starts. Either way the running trials end aborted with
    complete files, exit 130 — and the series can be resumed (Ctrl-C case)."""
    if how == "ctrl-c":
        args = ["-m", "hydra.launcher.n_jobs=3", *LONG, "seed=0,1"]
    else:
        args = ["-m", TWO, *LONG, "seed=0,1,2"]
    series, rec, out, _err = _stop_series(tmp_path, args, 2,
                                         "SIGINT" if how == "ctrl-c" else "SIGTERM")
    assert counts(rec) == ({"aborted": 2} if how == "ctrl-c" else {"aborted": 2, "not_run": 1})
    dirs = trial_dirs(series)
    assert len(dirs) == 2
    for d in dirs:
        assert_complete(d)
        s = summary(d)
        assert s["status"] == "aborted" and s["status_reason"].startswith("interrupted")
    assert "resume=" in out
    if how != "ctrl-c":
        return
    r = cli(*args, "resume=true", cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    rec = record(series)
    assert counts(rec) == {"completed": 2} and rec["runs"][-1]["skipped"] == 0
    now = trial_dirs(series)
    assert len(now) == 2 and all(summary(d)["status"] == "completed" for d in now)
    # the stopped attempts are kept aside, out of the series' trials
    aside = sorted((series / ".superseded").glob("*/*"))
    assert sorted(d.name for d in aside) == sorted(d.name for d in dirs)


MODES = {  # launcher overrides -> (seeds, trials running at the stop)
    "n_jobs=1": (["hydra.launcher.n_jobs=1"], "0,1", 1),  # jobs in the CLI's own process
    "n_jobs=2": ([TWO], "0,1,2", 2),
    "submitit_local": (["hydra/launcher=submitit_local"], "0,1", 2),
}


@pytest.mark.slow  # the launcher matrix: 6 series stopped; n_jobs=2 SIGTERM also above
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("mode", list(MODES))
def test_a_stop_ends_the_series_in_every_launcher_mode(tmp_path, mode, sig):
    """Issue 16 item 1: Ctrl-C (SIGINT to the process group, as a terminal sends it) or
    SIGTERM to the CLI alone (a scheduler's, a ``kill``) stops the whole series whatever
    the launcher: no queued trial starts, the running ones end aborted with complete
    records, series.json says stopped, exit 130. With n_jobs=1 joblib runs the jobs in
    the CLI's own process (the SIGTERM used to stop only the running trial)."""
    launcher, seeds, running = MODES[mode]
    series, rec, out, err = _stop_series(tmp_path, ["-m", *launcher, *LONG, f"seed={seeds}"],
                                         running, sig)
    n_jobs = len(seeds.split(","))
    expected = {"aborted": running} | ({"not_run": n_jobs - running} if n_jobs > running
                                       else {})
    assert counts(rec) == expected, (rec, out, err)
    assert f"stopping the series ({sig})" in err, err  # the signal that came, named
    dirs = trial_dirs(series)
    assert len(dirs) == running
    for d in dirs:
        assert_complete(d)
        s = summary(d)
        assert s["status"] == "aborted" and s["status_reason"].startswith("interrupted")


# --------------------------------------------------------------------------- submitit, SLURM


@pytest.mark.slow  # the launcher matrix's second launcher (joblib: the default run's series)
def test_submitit_local_series_end_to_end(tmp_path):
    r = cli("-m", "hydra/launcher=submitit_local", "trial=calibration", "seed=0,1",
            cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    (series,) = series_dirs(tmp_path / "runs")
    rec = record(series)
    assert rec["launcher"] == "submitit_local" and counts(rec) == {"completed": 2}
    dirs = trial_dirs(series)
    assert len(dirs) == 2 and {summary(d)["series_id"] for d in dirs} == {series.name}
    for d in dirs:
        assert_complete(d)
    assert (series / ".submitit").is_dir()  # submitit's own job files, inside the series


def test_slurm_launcher_config(tmp_path):
    r = cli("-m", "hydra/launcher=slurm", "--cfg", "hydra", "-p", "hydra.launcher",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "SlurmLauncher" in r.stdout
    for key in ("partition:", "timeout_min: 20", "cpus_per_task: 1"):
        assert key in r.stdout, key
    assert not (tmp_path / "runs").exists()


# --------------------------------------------------------------------------- progress


def test_progress_line_on_a_terminal(tmp_path):
    """On a terminal (a pty here) the series shows done / failed / running / remaining
    and an ETA on one line; off a terminal it stays quiet (see the joblib test)."""
    import pty
    import select

    master, slave = pty.openpty()
    env = {k: v for k, v in os.environ.items() if k != "RAMIEL_LAB_SERIES_DIR"}
    p = subprocess.Popen([EXE, "run", "-m", TWO, "trial=calibration", "seed=0,1,2"],
                         cwd=tmp_path, stdin=slave, stdout=slave, stderr=slave, env=env,
                         start_new_session=True)
    os.close(slave)
    chunks = []
    while True:
        ready, _, _ = select.select([master], [], [], 120)
        if not ready:
            break
        try:
            data = os.read(master, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    p.wait(timeout=60)
    os.close(master)
    text = b"".join(chunks).decode(errors="replace")
    assert p.returncode == 0, text
    assert "series: 3 trial(s) to run" in text
    lines = [ln for ln in text.replace("\r", "\n").splitlines() if "remaining" in ln]
    assert lines, text
    assert all(k in lines[-1] for k in ("done", "failed", "running", "ETA")), lines[-1]
    assert any("done 3" in ln or "done 2" in ln for ln in lines), lines
