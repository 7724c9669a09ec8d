"""``ramiel-lab emulate`` serves the emulated modules to another process: here over
python-can's udp_multicast interface on this machine (no vcan in this kernel; loopback,
127.0.0.1), one multicast group and port per bus. ``ramiel-lab check`` in a second
process reads their heartbeats and firmware from the DBC's frames (the emulator on the
wall clock), and ``ramiel-lab run trial=continuous_hop`` in a second process runs a whole
trial against it in lock-step (``backend.pacing=lockstep`` on both)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest
from conftest import udp_bus_overrides

pytest.importorskip("msgpack")  # python-can's udp_multicast needs it


ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}
CLI = [sys.executable, "-m", "ramiel_lab.cli"]


def _start_emulate(args: list[str]) -> subprocess.Popen:
    emu = subprocess.Popen([*CLI, "emulate", *args], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, env=ENV)
    t_end = time.monotonic() + 60
    line = emu.stdout.readline()
    while "emulating" not in line and time.monotonic() < t_end and line:
        line = emu.stdout.readline()
    assert "emulating modules [1, 2, 3]" in line, line
    return emu


def test_check_in_another_process_sees_the_served_emulator(tmp_path):
    common = udp_bus_overrides()
    env = ENV
    emu = _start_emulate(["--duration", "40", *common])
    try:
        # a loaded CI machine cannot pace a Python emulator at 1 kHz: relax the ages
        r = subprocess.run([sys.executable, "-m", "ramiel_lab.cli", "check", *common,
                            "backend.pose_source=none", "backend.max_feedback_age_ms=500",
                            "backend.heartbeat_missed_periods=50",
                            f"results_dir={tmp_path}"],
                           capture_output=True, text=True, timeout=120, env=env)
    finally:
        emu.terminate()  # SIGTERM: the same clean stop as Ctrl-C
        out, _ = emu.communicate(timeout=30)
    assert emu.returncode == 0 and "emulator stopped" in out, out
    rows = {ln.split("  ")[0].strip(): ln for ln in r.stdout.splitlines() if ln.strip()}
    for n in (1, 2, 3):
        assert "GO " in rows[f"module {n} heartbeat"] and "firmware 1.0.0" in \
            rows[f"module {n} heartbeat"], r.stdout
        assert "NO-GO" not in rows[f"module {n} faults"]
    assert "NO-GO" not in rows["body node heartbeat"]
    # a hardware-like host: no calibration of this robot yet -> no-go, exit 1
    assert "NO-GO" in rows["calibration"] and r.returncode == 1


@pytest.mark.slow
def test_continuous_hop_in_another_process_against_emulate_in_lockstep(tmp_path):
    """A new user's two terminals: ``ramiel-lab emulate`` and ``ramiel-lab run`` with the
    same backend overrides and ``backend.pacing=lockstep``. The trial completes with its
    hops; the emulator says it served one host and stops cleanly on Ctrl-C (SIGINT)."""
    # conf/backend/wire_modules_udp.yaml: udp_multicast, pacing=lockstep, the emulated T265
    common = udp_bus_overrides("wire_modules_udp")
    res = f"results_dir={tmp_path}"
    # the robot's calibration first (the jig is the emulator's hands: in-process only);
    # it is keyed to the robot (wire_modules-ramiel), not to the interface
    cal = subprocess.run([*CLI, "run", "trial=calibration", "backend=wire_modules",
                          "backend.interface=virtual", res], capture_output=True, text=True,
                         timeout=300, env=ENV)
    assert cal.returncode == 0, cal.stdout + cal.stderr
    # udp_multicast on loopback loses frames under load (measured 0.5-0.6 %: the plugin
    # README); lock-step never runs on a lost frame: the trial stops with a fault naming
    # it. Such a stop is the design, not this test's subject: then a fresh emulator and
    # one more attempt (three in all); any other ending fails at once
    for attempt in range(3):
        emu = _start_emulate(common)
        try:
            run = subprocess.run([*CLI, "run", "trial=continuous_hop", "trial.hops=2",
                                  *common, res], capture_output=True, text=True,
                                 timeout=600, env=ENV)
        finally:
            emu.send_signal(signal.SIGINT)
            out, _ = emu.communicate(timeout=60)
        if (run.returncode == 0 and "status=completed" in run.stdout) or attempt == 2:
            break
        assert "status=fault (wire_modules: the emulator did not finish tick" in run.stdout, \
            run.stdout + run.stderr  # a frame lost on the bus, found and named
        for d in tmp_path.iterdir():  # that attempt's folder: the next one is the trial
            if d.name.endswith("continuous_hop-s0"):
                shutil.rmtree(d)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "status=completed hops=2" in run.stdout, run.stdout
    trial_dirs = [d for d in tmp_path.iterdir() if d.name.endswith("continuous_hop-s0")]
    assert len(trial_dirs) == 1
    s = pd.read_parquet(trial_dirs[0] / "summary.parquet").iloc[0]
    assert s["status"] == "completed" and s["hop_count"] == 2
    assert 0.3 < s["cog_jump_height_m"] < 0.55, s["cog_jump_height_m"]  # 0.4 m commanded
    assert pd.isna(s["safety_trip"]) and s["deadline_misses"] == 0
    assert (trial_dirs[0] / "frames.blf").stat().st_size > 0
    assert emu.returncode == 0, out
    assert "host 1 connected" in out and "emulator stopped" in out, out
    assert "1 host session(s)" in out, out
