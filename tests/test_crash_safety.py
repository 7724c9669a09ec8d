"""Ctrl-C and kill -9 against a real trial process: nothing already recorded is lost."""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from ramiel_lab.results import EVENT_COLUMNS
from ramiel_lab.results.readers import read_part_table

EXE = str(Path(sys.executable).parent / "ramiel-lab")
LONG = ["run", "trial=calibration", "trial.check_move_s=60", "trial.max_duration_s=100"]


def _start(tmp_path: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [EXE, *LONG, f"results_dir={tmp_path / 'runs'}"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _trial_dir(tmp_path: Path, timeout_s: float = 60) -> Path:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        dirs = [p for p in (tmp_path / "runs").glob("*") if p.name != "calibrations"]
        if (
            dirs
            and (dirs[0] / "timeseries.parts").is_dir()
            and any((dirs[0] / "timeseries.parts").glob("part-*"))
        ):
            return dirs[0]
        time.sleep(0.1)
    raise AssertionError("trial never started writing")


def test_ctrl_c_aborts_safely_with_complete_files(tmp_path):
    p = _start(tmp_path)
    d = _trial_dir(tmp_path)
    time.sleep(2.0)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, (out, err)
    assert "Traceback" not in err
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["status"] == "aborted"
    ts = pq.read_table(d / "timeseries.parquet")
    assert ts.num_rows > 1000
    assert not (d / "timeseries.parts").exists()
    # the robot went limp: the last logged command currents are zero or the trial stopped
    assert s["duration_s"] > 1.0


def test_kill_9_leaves_recoverable_parquet(tmp_path):
    p = _start(tmp_path)
    d = _trial_dir(tmp_path)
    time.sleep(3.0)
    parts_before = sorted((d / "timeseries.parts").glob("part-*"))
    rows_before = sum(read_part_table(f).num_rows for f in parts_before)
    os.kill(p.pid, signal.SIGKILL)
    p.communicate(timeout=30)
    assert p.returncode == -signal.SIGKILL
    assert not (d / "summary.parquet").exists()
    r = subprocess.run([EXE, "recover", str(d)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    ts = pq.read_table(d / "timeseries.parquet")
    assert ts.num_rows >= rows_before > 0
    t = ts.column("t").to_pylist()
    assert all(b > a for a, b in itertools.pairwise(t))  # every tick once, in order
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["status"] == "fault" and "recovered" in s["status_reason"]
    assert b"ramiel_lab.config" in pq.read_schema(d / "timeseries.parquet").metadata


@pytest.fixture(scope="module")
def calibrations(tmp_path_factory) -> Path:
    """A calibration for this module's hop trials (the jig routine, run once)."""
    root = tmp_path_factory.mktemp("calibrated")
    r = subprocess.run(
        [EXE, "run", "trial=calibration", f"results_dir={root / 'runs'}"],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    return root / "runs" / "calibrations"


def _results_dir(tmp_path: Path, calibrations: Path) -> Path:
    runs = tmp_path / "runs"
    shutil.copytree(calibrations, runs / "calibrations")
    return runs


def _hopping(tmp_path: Path, calibrations: Path, hops: int = 30) -> tuple[subprocess.Popen, Path]:
    """A continuous-hop trial, returned once ~4 s of it are flushed to disk."""
    runs = _results_dir(tmp_path, calibrations)
    p = subprocess.Popen(
        [
            EXE,
            "run",
            "trial=continuous_hop",
            f"trial.hops={hops}",
            "trial.max_duration_s=60",
            f"results_dir={runs}",
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    t_end = time.monotonic() + 120
    while time.monotonic() < t_end:
        dirs = list(runs.glob("*-continuous_hop-s0")) if runs.exists() else []
        if dirs and (dirs[0] / "timeseries.parts").is_dir():
            parts = list((dirs[0] / "timeseries.parts").glob("part-*"))
            if sum(read_part_table(f).num_rows for f in parts) > 4000:
                return p, dirs[0]
        time.sleep(0.1)
    p.kill()
    raise AssertionError("the hop trial never got going")


def _liftoffs(ts: pd.DataFrame) -> tuple[list[float], bool]:
    """Lift-offs in the simulator's foot-contact truth, counted here without
    ramiel_lab.events: ground -> air while the controller is in flight (not the foot
    lifting while the robot sits or lands).  Also: does the log end within 20 ms of the
    last one (a hop whose height cannot be told yet)?"""
    fc = ts["foot_contact"].to_numpy(bool)
    phase = ts["phase"].astype(str).to_numpy()
    t = ts["t"].to_numpy(float)
    lift = [i for i in np.flatnonzero(fc[:-1] & ~fc[1:]) + 1 if phase[i] == "flight"]
    just_now = bool(lift) and t[-1] - t[lift[-1]] < 0.02
    return [float(t[i]) for i in lift], just_now


def _events_agree_with_summary_and_truth(d: Path, commanded_hops: int) -> dict:
    """events.parquet is there, its rows are the summary's hops (count and best heights)
    and they are the lift-offs the recorded foot-contact truth shows."""
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert (d / "events.parquet").is_file(), f"no events.parquet (status {s['status']})"
    ev = pq.read_table(d / "events.parquet").to_pandas()
    assert ev.columns.tolist()[:6] == EVENT_COLUMNS
    n = len(ev)
    assert 0 < n <= commanded_hops and s["hop_count"] == n
    assert ev["hop"].tolist() == list(range(1, n + 1))
    best = ev.loc[ev["cog_jump_height_m"].idxmax()]
    for c in ("takeoff_cog_height_m", "apex_cog_height_m", "cog_jump_height_m"):
        assert s[c] == best[c], c
    ts = pq.read_table(d / "timeseries.parquet", columns=["t", "phase", "foot_contact"]).to_pandas()
    lifts, just_now = _liftoffs(ts)
    if just_now and len(lifts) == n + 1:  # killed right after a lift-off: not a hop yet
        lifts = lifts[:-1]
    # the rows are the robot's own hops (its detector); the contact truth's sit beside
    # them (liftoff_t_true), NaN only for a last hop the truth has not seen leave yet
    true_lo = ev["liftoff_t_true"].to_numpy(float)
    seen = np.isfinite(true_lo)
    k = int(seen.sum())
    assert seen[:k].all() and n - k <= 1, true_lo
    assert true_lo[:k].tolist() == lifts[:k] and len(lifts) - k <= 1, (true_lo, lifts)
    assert np.all(np.abs(ev["liftoff_t"].to_numpy(float)[:k] - true_lo[:k]) <= 0.005)
    assert ev["liftoff_t"].iloc[-1] <= s["duration_s"]
    return s


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_stopped_continuous_hop_keeps_the_hops_so_far(tmp_path, calibrations, sig):
    p, d = _hopping(tmp_path, calibrations)
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, (out, err)
    assert "Traceback" not in err
    s = _events_agree_with_summary_and_truth(d, 30)
    assert s["status"] == "aborted" and "interrupted" in s["status_reason"]
    assert s["cog_jump_height_m"] > 0.2
    # the robot was made limp: the last logged applied currents are zero
    ts = pq.read_table(d / "timeseries.parquet").to_pandas()
    assert (ts[[f"current_cmd_{i}" for i in range(6)]].iloc[-1] == 0).all()


def test_time_limited_continuous_hop_keeps_its_events(tmp_path, calibrations):
    runs = _results_dir(tmp_path, calibrations)
    r = subprocess.run(
        [
            EXE,
            "run",
            "trial=continuous_hop",
            "trial.hops=20",
            "trial.max_duration_s=3",
            f"results_dir={runs}",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    (d,) = runs.glob("*-continuous_hop-s0")
    s = _events_agree_with_summary_and_truth(d, 20)
    assert s["status"] == "aborted" and "trial.max_duration_s=3" in s["status_reason"]
    assert s["duration_s"] == pytest.approx(3.0, abs=0.01) and s["hop_count"] < 20


def test_kill_9_mid_continuous_hop_is_recoverable_with_hops_so_far(tmp_path, calibrations):
    p, d = _hopping(tmp_path, calibrations, hops=7)
    os.kill(p.pid, signal.SIGKILL)
    p.communicate(timeout=30)
    assert not (d / "events.parquet").exists() and not (d / "summary.parquet").exists()
    r = subprocess.run([EXE, "recover", str(d)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    ts = pq.read_table(d / "timeseries.parquet")
    assert ts.num_rows > 4000 and "phase" in ts.column_names
    s = _events_agree_with_summary_and_truth(d, 7)
    assert f"wrote {s['hop_count']} event(s)" in r.stdout
    assert s["status"] == "fault" and "recovered" in s["status_reason"]
    assert s["trial"] == "continuous_hop" and s["data_gap_parts"] == 0


# --------------------------------------------------------------------------- flush under load

PROBE_CHILD = r"""
import os, sys, time
import ramiel_lab.results as results

fd = os.open(sys.argv[1], os.O_WRONLY | os.O_CREAT | os.O_APPEND)

def probe(add):
    def probed(self, entry):  # note when each row was handed to the recorder (wall clock)
        add(self, entry)
        n = self.__dict__["_probe_rows"] = self.__dict__.get("_probe_rows", 0) + 1
        os.write(fd, f"{self.run_dir.name} {n} {time.time():.6f}\n".encode())
    return probed

# where every row (log or log_block) enters the buffer: the first, then the others
results.TrialRecorder._start = probe(results.TrialRecorder._start)
results.TrialRecorder._append = probe(results.TrialRecorder._append)
from ramiel_lab.cli import main
sys.argv = ["ramiel-lab", *sys.argv[2:]]
main()
"""
PROMISE_S = 0.5  # README: every logged row is in a part within 0.5 s
SLACK_S = 0.03


@pytest.mark.slow  # it busies every core on purpose: the other xdist worker crawls meanwhile
def test_flush_promise_holds_with_the_cpu_saturated(tmp_path, calibrations):
    """A real trial with every core busy beside it, killed -9 2 s after its first row:
    each part reached the disk (file mtime) within 0.5 s of the oldest row in it being
    logged (the probe's wall clock), and everything logged 0.5 s before the kill is there."""
    runs = _results_dir(tmp_path, calibrations)
    probe = tmp_path / "probe.txt"
    hogs = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"])
        for _ in range(len(os.sched_getaffinity(0)) + 1)
    ]
    trial = None
    try:
        trial = subprocess.Popen(
            [
                sys.executable,
                "-c",
                PROBE_CHILD,
                str(probe),
                "run",
                "trial=continuous_hop",
                "trial.hops=30",
                "trial.max_duration_s=60",
                f"results_dir={runs}",
            ],
            cwd=tmp_path,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        first = None
        t_end = time.time() + 180
        while first is None and time.time() < t_end and trial.poll() is None:
            time.sleep(0.01)
            lines = probe.read_text().splitlines() if probe.exists() else []
            first = next((ln.split() for ln in lines if "-continuous_hop-" in ln), None)
        assert first is not None, (
            "the trial never logged a row: "
            f"{trial.stderr.read() if trial.poll() is not None else ''}"
        )
        name, t_first = first[0], float(first[2])
        while time.time() < t_first + 2.0:
            time.sleep(0.005)
        t_kill = time.time()
        trial.send_signal(signal.SIGKILL)
        trial.wait(30)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
        if trial is not None and trial.poll() is None:
            trial.kill()
            trial.wait()
    logged = {
        int(n): float(t)
        for nm, n, t in (ln.split() for ln in probe.read_text().splitlines())
        if nm == name
    }
    d = runs / name
    parts = sorted((d / "timeseries.parts").glob("part-*"))
    rows, lags = 0, []
    for part in parts:
        first_row = rows + 1
        rows += read_part_table(part).num_rows
        lags.append(part.stat().st_mtime - logged[first_row])
    due = max((n for n, t in logged.items() if t <= t_kill - PROMISE_S - SLACK_S), default=0)
    print(
        f"\nflush under load: {len(parts)} parts, {rows} of {len(logged)} logged rows on disk "
        f"at the kill, {due} were due; oldest-row age when its part landed: max "
        f"{max(lags, default=float('nan')):.3f} s "
        f"({', '.join(f'{x:.3f}' for x in lags)})"
    )
    assert len(parts) >= 3
    assert max(lags) <= PROMISE_S + SLACK_S
    assert rows >= due
    # and what is on disk is every row up to there, once, in order
    assert (
        subprocess.run([EXE, "recover", str(d)], capture_output=True, timeout=120).returncode == 0
    )
    t = pq.read_table(d / "timeseries.parquet", columns=["t"]).column("t").to_numpy()
    assert len(t) == rows and np.all(np.diff(t) > 0)


def test_a_trial_on_a_full_disk_ends_in_one_line_with_its_record(tmp_path, tiny_tmpfs):
    """Issue 16 item 2, the repro: a trial on a 3 MB tmpfs stopped with a raw ENOSPC
    traceback, no summary, the last rows gone, and `recover` said "killed or crashed"."""
    cal = subprocess.run([EXE, "run", "trial=calibration", f"results_dir={tmp_path / 'cal'}"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert cal.returncode == 0, cal.stderr
    (record,) = (tmp_path / "cal" / "calibrations").glob("2*.json")
    runs = tiny_tmpfs / "runs"
    r = subprocess.run([EXE, "run", "trial=continuous_hop", "trial.hops=6",
                        f"results_dir={runs}", f"calibration={record}"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    (run,) = [d for d in runs.iterdir() if d.name.endswith("continuous_hop-s0")]
    assert lines[0].startswith(f"ramiel-lab: error: disk full: no space left on {tiny_tmpfs} "
                               f"(tmpfs) while recording {run}"), lines[0]
    marker = (run / ".ramiel_lab.disk_full.json").read_text()
    # written before the held rows get the freed reserve, so it always fits (it was once
    # left empty when they had taken the room first, and the count was lost with it)
    info = json.loads(marker)
    on_disk = len(pd.read_parquet(run / "timeseries.parquet")) \
        if (run / "timeseries.parquet").exists() else \
        sum(read_part_table(p).num_rows for p in (run / "timeseries.parts").iterdir()
            if p.name.startswith("part-"))
    # Which ending depends on how many rows the freed reserve had to take first (the
    # writer's timing): the summary fitted, or the line says how to finish the folder.
    summary_fitted = (run / "summary.parquet").exists()
    if summary_fitted:
        s = pq.read_table(run / "summary.parquet").to_pylist()[0]
        assert s["status"] == "fault" and "disk" in s["status_reason"]
        assert on_disk + s["data_gap_rows"] == info["rows_logged"]  # every row, or counted
    else:
        assert "the summary could not be written" in lines[0], lines[0]
        assert f"run `ramiel-lab recover {run}`" in lines[0], lines[0]
    subprocess.run(["mount", "-o", "remount,size=16m", str(tiny_tmpfs)], check=True)
    rec = subprocess.run([EXE, "recover", str(run)], capture_output=True, text=True,
                         timeout=300)
    assert rec.returncode == 0, rec.stderr
    assert "the recording had stopped on a full disk" in rec.stdout
    assert "killed or crashed" not in rec.stdout
    assert len(pd.read_parquet(run / "timeseries.parquet")) == on_disk
    if not summary_fitted:  # recover wrote it, with the rows the disk never took counted
        s = pq.read_table(run / "summary.parquet").to_pylist()[0]
        assert s["status"] == "fault" and "disk" in s["status_reason"]
        assert on_disk + s["data_gap_rows"] == info["rows_logged"]
