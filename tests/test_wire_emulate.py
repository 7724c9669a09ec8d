"""``ramiel-lab emulate`` serves the emulated modules to another process: here over
python-can's udp_multicast interface on this machine (no vcan in this kernel), one
multicast group and port per bus, and ``ramiel-lab check`` in a second process reads
their heartbeats and firmware from the DBC's frames."""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time

import pytest

pytest.importorskip("msgpack")  # python-can's udp_multicast needs it


def test_check_in_another_process_sees_the_served_emulator(tmp_path):
    base = random.randint(20000, 60000)
    grp = random.randint(30, 200)
    buses = ("backend.buses=["
             f"{{channel: '239.74.{grp}.1', modules: [1], body: true, kwargs: {{port: {base}}}}}, "
             f"{{channel: '239.74.{grp}.2', modules: [2], kwargs: {{port: {base + 1}}}}}, "
             f"{{channel: '239.74.{grp}.3', modules: [3], kwargs: {{port: {base + 2}}}}}]")
    common = ["backend=wire_modules", "backend.interface=udp_multicast", buses]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    emu = subprocess.Popen([sys.executable, "-m", "ramiel_lab.cli", "emulate", "--duration",
                            "40", *common], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True, env=env)
    try:
        t_end = time.monotonic() + 60
        line = emu.stdout.readline()
        while "emulating" not in line and time.monotonic() < t_end:
            line = emu.stdout.readline()
        assert "emulating modules [1, 2, 3]" in line
        # a loaded CI machine cannot pace a Python emulator at 1 kHz: relax the ages
        r = subprocess.run([sys.executable, "-m", "ramiel_lab.cli", "check", *common,
                            "backend.pose_source=none", "backend.max_feedback_age_ms=500",
                            "backend.heartbeat_missed_periods=50",
                            f"results_dir={tmp_path}"],
                           capture_output=True, text=True, timeout=120, env=env)
    finally:
        emu.terminate()
        emu.wait(timeout=30)
    rows = {ln.split("  ")[0].strip(): ln for ln in r.stdout.splitlines() if ln.strip()}
    for n in (1, 2, 3):
        assert "GO " in rows[f"module {n} heartbeat"] and "firmware 1.0.0" in \
            rows[f"module {n} heartbeat"], r.stdout
        assert "NO-GO" not in rows[f"module {n} faults"]
    assert "NO-GO" not in rows["body node heartbeat"]
    # a hardware-like host: no calibration of this robot yet -> no-go, exit 1
    assert "NO-GO" in rows["calibration"] and r.returncode == 1
