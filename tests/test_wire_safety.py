"""Safety trips of backend=wire_modules against its emulator (real python-can virtual
buses, the real backend): each fault trips to the safe state within 2 control periods of
its detection — e-stop on every bus, zero current in every COMMAND after it — the trial
ends status=fault with the reason, and its data stays readable."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import cantools
import numpy as np
import pytest
from can import BLFReader
from ramiel_lab_plugins.wire_modules import WireModulesBackend
from ramiel_lab_plugins.wire_modules import protocol as p

from ramiel_lab.backend import Command
from ramiel_lab.errors import BackendFault
from ramiel_lab.results import read_summary, read_timeseries
from ramiel_lab.robot import robot_params
from ramiel_lab.runner import compose_config, run_trial

INJECT_AT_S = 0.3
BASE = ["backend=wire_modules", "backend.interface=virtual"]


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A results root with a calibration of the emulated robot (made without faults)."""
    root = tmp_path_factory.mktemp("wire_safety")
    res = run_trial(compose_config(["trial=calibration", *BASE, f"results_dir={root}"]),
                    echo=lambda s: None)
    assert res.status == "completed"
    return root


def _frames(run_dir):
    db = cantools.database.load_file(str(run_dir / "frames.dbc"))
    epoch = json.loads((run_dir / "frames.json").read_text())["epoch_s"]
    out = []
    for msg in BLFReader(str(run_dir / "frames.blf")):
        k = round((msg.timestamp - epoch) / 1e-3)
        if msg.is_error_frame:
            out.append((k, "ERROR", msg.is_rx, {}))
            continue
        try:
            m = db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:  # the garbage: an id the DBC does not define
            m = None
        if m is None or len(msg.data) != m.length:
            out.append((k, "?", msg.is_rx, {}))
            continue
        out.append((k, m.name, msg.is_rx, m.decode(msg.data, decode_choices=False)))
    return out


def _check_safe_stop(res, reason_part, detect_ticks):
    """The common acceptance: fault with the reason, the e-stop within 2 periods of
    detection (= injection + the detector's own latency), zero current after it."""
    s = res.summary
    assert s["status"] == "fault", s["status_reason"]
    assert reason_part in s["status_reason"] and reason_part in s["safety_trip"]
    summary = read_summary(res.run_dir).iloc[0]
    assert summary["status"] == "fault" and reason_part in summary["status_reason"]
    ts = read_timeseries(res.run_dir)  # the data up to the trip, readable
    k_inject = round(INJECT_AT_S / 1e-3)
    assert len(ts) >= k_inject - 5
    frames = _frames(res.run_dir)
    estop = [k for k, name, rx, _ in frames if name == "ESTOP" and not rx]
    assert estop, "no e-stop sent"
    assert estop[0] <= k_inject + detect_ticks + 2, (estop[0], k_inject)
    assert estop[0] >= k_inject  # not before the fault
    after = [v for k, name, rx, v in frames if name.endswith("_COMMAND") and not rx
             and k >= estop[0]]
    assert after, "no COMMAND after the trip"
    for v in after:
        assert v["current_a_sp"] == 0 and v["current_b_sp"] == 0
        assert v["enable_a"] == 0 and v["enable_b"] == 0
    # the last logged row is the zero-current tick that ends the trial
    last = ts.iloc[-1]
    assert all(last[f"current_cmd_{w}"] == 0 for w in range(6))
    assert ts["t"].max() <= estop[0] * 1e-3 + 0.0105
    return frames, ts


# (inject, the detector's latency in periods after the injection, reason text)
TRIPS = [
    ("drop", 4, "ms old (last frame"),  # > max_feedback_age_ms=3
    ("delay", 4, "echoing the COMMAND of 4.0 ms ago"),  # 5 ms late: its seq is old
    ("freeze", 4, "echoing the COMMAND of 4.0 ms ago"),  # the same bytes again
    ("garbage", 1, "unknown id"),
    ("bad_dlc", 1, "length 5, expected 8"),
    ("wrong_node", 1, "where no such sender is"),
    ("bus_off", 1, "error frame"),
    ("stop_heartbeat", 41, "heartbeat of module 1 missed"),  # 3 periods of 10 ms (+ phase)
    ("drive_fault", 1, "DRIVE_FAULT"),
]


@pytest.mark.parametrize(("inject", "detect", "reason"), TRIPS, ids=[t[0] for t in TRIPS])
def test_bus_fault_trips_to_the_safe_state(results, inject, detect, reason):
    cfg = compose_config(["trial=stand", *BASE, f"results_dir={results}",
                          f"backend.emulator.inject={inject}",
                          f"backend.emulator.inject_at_s={INJECT_AT_S}",
                          "backend.emulator.inject_module=1"])
    res = run_trial(cfg, echo=lambda s: None)
    frames, _ = _check_safe_stop(res, reason, detect)
    if inject != "bus_off":  # the modules latched the e-stop: FAULT, limp
        fb = [v for k, name, rx, v in frames if name == "M2_FEEDBACK_A" and rx]
        assert fb[-1]["estop"] == 1 and fb[-1]["fault"] == 1 and fb[-1]["enabled"] == 0


def test_over_tension_trips(results):
    cfg = compose_config(["trial=stand", *BASE, f"results_dir={results}",
                          "backend.max_tension_est_n=40"])
    res = run_trial(cfg, echo=lambda s: None)
    assert res.status == "fault" and "over-tension" in res.summary["status_reason"]
    ts = read_timeseries(res.run_dir)
    cols = [f"tension_meas_{w}" for w in range(6)]
    assert (ts[cols].to_numpy() > 40).any()
    assert all(ts.iloc[-1][f"current_cmd_{w}"] == 0 for w in range(6))


def test_joint_estimate_out_of_range_trips(results):
    # a margin of -0.25 m leaves the slide only [0.25, 0.55]: seated at ~0.16 it trips
    cfg = compose_config(["trial=stand", *BASE, f"results_dir={results}",
                          "backend.joint_margin=-0.25"])
    res = run_trial(cfg, echo=lambda s: None)
    assert res.status == "fault" and "joint estimate slide" in res.summary["status_reason"]
    assert len(read_timeseries(res.run_dir)) >= 1


# --------------------------------------------------------------------------- backend level


def _backend(**over):
    cfg = compose_config([*BASE, *(f"backend.{k}={v}" for k, v in over.items())])
    return WireModulesBackend(cfg.backend, robot_params(cfg.robot), control_rate_hz=1000.0,
                              rng=np.random.default_rng(0), plant=cfg.plant)


@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e4])
def test_bad_command_is_refused_before_encoding(bad):
    be = _backend()
    with be:
        be.enable()
        for _ in range(3):
            be.command(Command.tensions(np.full(6, 5.0)))
            be.step()
        vals = np.full(6, 5.0)
        vals[2] = bad
        with pytest.raises(BackendFault, match="refused before encoding"):
            be.command(Command.tensions(vals))
        assert "refused before encoding" in be.trip_reason
        # from here every command is the safe one, and the plant goes limp
        applied = be.command(Command.tensions(np.full(6, 50.0)))
        assert not applied.current_a.any()
        for _ in range(3):
            be.step()
        assert np.all(np.abs(be.emulator.inner.truth().wire_tension_n) < 1.0) or \
            np.all(np.abs(be.read().current_a) < 0.3)
        assert be.read().faults


class SlowCPUClock:
    """A real-time clock (realtime=True) on which every tick's work takes ``work_s``."""

    realtime = True

    def __init__(self, work_s):
        self.t = 0.0
        self.work_s = work_s

    def now(self):
        return self.t

    def advance(self):
        pass

    def sleep_until(self, t_s):
        self.t = max(self.t, t_s)
        woke = self.t
        self.t += self.work_s  # the next tick's computation
        return woke


def test_consecutive_overruns_trip():
    cfg = compose_config(BASE)
    clock = SlowCPUClock(work_s=0.0005)
    be = WireModulesBackend(cfg.backend, robot_params(cfg.robot), control_rate_hz=1000.0,
                            rng=np.random.default_rng(0), plant=cfg.plant, clock=clock)
    with be:
        be.enable()
        for _ in range(20):  # 0.5 ms of work per 1 ms tick: on time
            be.command(Command.tensions(np.full(6, 2.0)))
            be.step()
        assert be.deadline_misses == 0 and not be.trip_reason
        clock.work_s = 0.0015  # now every tick overruns
        n = 0
        while not be.read().faults:
            be.command(Command.tensions(np.full(6, 2.0)))
            be.step()
            n += 1
            assert n < 20
        assert "5 consecutive loop overruns" in be.trip_reason
        assert n <= 5 + 1
        assert be.summary_fields()["deadline_misses"] >= 5


def test_ctrl_c_stops_safely_with_aborted(results, tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    before = set(results.iterdir())
    runs = []
    proc = subprocess.Popen(
        [sys.executable, "-m", "ramiel_lab.cli", "run", "trial=stand", *BASE,
         f"results_dir={results}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end:
            runs = [d for d in results.iterdir() if "-stand-" in d.name and
                    (d / "provenance.json").exists() and d not in before]
            if runs:
                break
            time.sleep(0.2)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, out
    run_dir = sorted(runs)[-1]
    s = read_summary(run_dir).iloc[0]
    assert s["status"] == "aborted"
    frames = _frames(run_dir)
    cmds = [v for k, name, rx, v in frames if name == "M1_COMMAND" and not rx]
    assert cmds[-1]["current_a_sp"] == 0 and cmds[-1]["enable_a"] == 0
    idle = [v for k, name, rx, v in frames if name == "M1_SET_STATE" and not rx]
    assert idle[-1]["requested_state"] == p.State.IDLE



def test_hold_tension_instead_of_limp(results):
    """backend.hold_tension_n > 0: the safe state holds that tension on every wire (no
    e-stop: the drives stay in CLOSED_LOOP), the trial still ends status=fault."""
    cfg = compose_config(["trial=stand", *BASE, f"results_dir={results}",
                          "backend.hold_tension_n=5", "backend.emulator.inject=drive_fault",
                          f"backend.emulator.inject_at_s={INJECT_AT_S}"])
    res = run_trial(cfg, echo=lambda s: None)
    assert res.status == "fault" and "DRIVE_FAULT" in res.summary["status_reason"]
    frames = _frames(res.run_dir)
    assert not [k for k, name, rx, _ in frames if name == "ESTOP"]
    k_trip = min(k for k, name, rx, v in frames if name == "M1_FEEDBACK_A" and rx and v["fault"])
    hold = [v for k, name, rx, v in frames if name == "M2_COMMAND" and not rx and k > k_trip]
    assert hold
    k_f = robot_params(cfg.robot).wire_force_per_amp_n
    for v in hold[:-2]:  # (the last ones: the runner's disable after the trial, zero)
        assert v["current_a_sp"] == pytest.approx(5 / k_f, abs=0.002) and v["enable_a"] == 1
