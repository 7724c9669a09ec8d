"""Every stop of ``ramiel-lab run`` is exit 130 and leaves either no trial folder or one
whose summary says ``aborted`` — also when Ctrl-C or SIGTERM arrives outside the trial's
loop (start-up imports, config composition, right after the automatic calibration).
And a trial stopped by its time limit logs the zero-current tick it ends with.
Real subprocesses, signals timed on a real start-up (no hooks)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

EXE = str(Path(sys.executable).parent / "ramiel-lab")
# a trial that runs long enough that no stop below comes after its end
LONG_CAL = ["trial=calibration", "trial.check_move_s=60", "trial.max_duration_s=100"]


def _start(tmp_path: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([EXE, "run", *args], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _assert_clean_stop(p: subprocess.Popen, out: str, err: str, runs: Path,
                       stopped_trial: str) -> None:
    assert p.returncode == 130, (p.returncode, out, err)
    assert "Traceback" not in err and "Aborted!" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) <= 1 and all(ln.startswith("ramiel-lab: ") for ln in lines), err
    folders = [d for d in runs.iterdir() if d.name != "calibrations"] if runs.exists() else []
    for d in folders:  # no empty folder, no folder with only Hydra's .hydra/ and a log
        assert (d / "summary.parquet").exists(), (d, sorted(x.name for x in d.iterdir()))
        s = pq.read_table(d / "summary.parquet").to_pylist()[0]
        if d.name.endswith(f"-{stopped_trial}-s0"):
            assert s["status"] == "aborted", s
        else:
            assert s["status"] in ("completed", "aborted"), s


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("delay_s", [0.5, 1.5])
def test_stop_during_start_up(tmp_path, sig, delay_s):
    """Start-up (interpreter, imports, composing and checking the config, Hydra) takes a
    few seconds here: a stop at 0.5 s and 1.5 s lands in it."""
    p = _start(tmp_path, *LONG_CAL)
    time.sleep(delay_s)
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    _assert_clean_stop(p, out, err, tmp_path / "runs", "calibration")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("when", ["stored", "recorded"])
def test_stop_right_after_the_automatic_calibration(tmp_path, sig, when):
    """No calibration yet: the hop trial calibrates first, then builds its backend and
    starts recording. The stop comes the moment the calibration record is stored (the
    calibration trial is still writing its own folder), or 0.35 s after the calibration's
    summary appears: its recorder needs ~0.25 s more to finish, then the hop trial builds
    its MuJoCo backend for ~0.25 s before it records (measured here; wherever the stop
    lands, the assertions hold)."""
    runs = tmp_path / "runs"

    def ready() -> bool:
        if not runs.exists():
            return False
        if when == "stored":
            return bool(list((runs / "calibrations").glob("latest-*.json")))
        return bool(list(runs.glob("*-calibration-s0/summary.parquet")))

    p = _start(tmp_path, "trial=continuous_hop", "trial.hops=30", "trial.max_duration_s=60")
    t_end = time.monotonic() + 120
    while time.monotonic() < t_end and p.poll() is None and not ready():
        time.sleep(0.002)
    if when == "recorded":
        time.sleep(0.35)
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    assert list((runs / "calibrations").glob("latest-*.json")), (out, err)
    _assert_clean_stop(p, out, err, runs, "continuous_hop")
    # the calibration that was made is kept and complete
    (cal,) = [d for d in runs.iterdir() if d.name.endswith("-calibration-s0")]
    assert pq.read_table(cal / "summary.parquet").to_pylist()[0]["status"] == "completed"


def test_time_limit_stop_logs_its_zero_current_tick(tmp_path):
    r = subprocess.run([EXE, "run", "trial=continuous_hop", "trial.max_duration_s=1.5"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    (d,) = list((tmp_path / "runs").glob("*-continuous_hop-s0"))
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["status"] == "aborted" and "max_duration_s=1.5" in s["status_reason"], s
    ts = pq.read_table(d / "timeseries.parquet").to_pandas()
    last = ts.iloc[-1]
    assert last["phase"] == "stopped", ts["phase"].iloc[-5:].tolist()
    assert (last[[f"current_cmd_{i}" for i in range(6)]] == 0).all()
    assert (last[[f"tension_cmd_{i}" for i in range(6)]] == 0).all()
    # the zero command takes the transport delay (one tick) to reach the drives: the
    # stop is the last 1-2 rows, every one of them commanding zero
    stopped = ts[ts["phase"] == "stopped"]
    assert last["t"] > 1.5 and 1 <= len(stopped) <= 2
    assert list(stopped.index) == list(ts.index[-len(stopped):])
    assert (stopped[[f"tension_cmd_{i}" for i in range(6)]] == 0).all().all()
    assert "stop hook failed" not in r.stdout + r.stderr
