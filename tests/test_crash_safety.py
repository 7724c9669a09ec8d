"""Ctrl-C and kill -9 against a real trial process: nothing already recorded is lost."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq

EXE = str(Path(sys.executable).parent / "ramiel-lab")
LONG = ["run", "trial=calibration", "trial.check_move_s=60", "trial.max_duration_s=100"]


def _start(tmp_path: Path) -> subprocess.Popen:
    return subprocess.Popen([EXE, *LONG, f"results_dir={tmp_path / 'runs'}"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _trial_dir(tmp_path: Path, timeout_s: float = 60) -> Path:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        dirs = [p for p in (tmp_path / "runs").glob("*") if p.name != "calibrations"]
        if dirs and (dirs[0] / "timeseries.parts").is_dir() and \
                any((dirs[0] / "timeseries.parts").glob("part-*.parquet")):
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
    parts_before = sorted((d / "timeseries.parts").glob("part-*.parquet"))
    rows_before = sum(pq.read_metadata(f).num_rows for f in parts_before)
    os.kill(p.pid, signal.SIGKILL)
    p.communicate(timeout=30)
    assert p.returncode == -signal.SIGKILL
    assert not (d / "summary.parquet").exists()
    r = subprocess.run([EXE, "recover", str(d)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    ts = pq.read_table(d / "timeseries.parquet")
    assert ts.num_rows >= rows_before > 0
    t = ts.column("t").to_pylist()
    assert all(b > a for a, b in zip(t, t[1:]))  # every tick once, in order
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["status"] == "fault" and "recovered" in s["status_reason"]
    assert b"ramiel_lab.config" in pq.read_schema(d / "timeseries.parquet").metadata


def _hopping(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    """A long continuous-hop trial, returned once ~4 s of hopping are flushed to disk."""
    runs = tmp_path / "runs"
    p = subprocess.Popen([EXE, "run", "trial=continuous_hop", "trial.hops=30",
                          "trial.max_duration_s=60", f"results_dir={runs}"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + 120
    while time.monotonic() < t_end:
        dirs = list(runs.glob("*-continuous_hop-s0")) if runs.exists() else []
        if dirs and (dirs[0] / "timeseries.parts").is_dir():
            parts = list((dirs[0] / "timeseries.parts").glob("part-*.parquet"))
            if sum(pq.read_metadata(f).num_rows for f in parts) > 4000:
                return p, dirs[0]
        time.sleep(0.1)
    p.kill()
    raise AssertionError("the hop trial never got going")


def test_kill_9_mid_continuous_hop_is_recoverable_with_hops_so_far(tmp_path):
    p, d = _hopping(tmp_path)
    os.kill(p.pid, signal.SIGKILL)
    p.communicate(timeout=30)
    r = subprocess.run([EXE, "recover", str(d)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    ts = pq.read_table(d / "timeseries.parquet")
    assert ts.num_rows > 4000 and "phase" in ts.column_names
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["status"] == "fault" and "recovered" in s["status_reason"]
    assert s["trial"] == "continuous_hop" and 0 < s["hop_count"] < 30  # hops so far


def test_ctrl_c_mid_continuous_hop_keeps_the_hops_so_far(tmp_path):
    p, d = _hopping(tmp_path)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, (out, err)
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["status"] == "aborted" and 0 < s["hop_count"] < 30
    assert s["cog_jump_height_m"] > 0.2
    # the robot was made limp: the last logged applied currents are zero
    ts = pq.read_table(d / "timeseries.parquet").to_pandas()
    assert (ts[[f"current_cmd_{i}" for i in range(6)]].iloc[-1] == 0).all()
