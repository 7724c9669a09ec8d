"""The wire modules' emulator from the outside: a client with raw python-can and cantools
(not the backend) drives it from the DBC alone; a trial's BLF frame log decodes to the
currents of its time series; calibration on the emulator is within 1 mm of the truth."""

from __future__ import annotations

import json
import uuid

import can
import cantools
import numpy as np
import pandas as pd
import pytest
from ramiel_lab_plugins.wire_modules import protocol
from ramiel_lab_plugins.wire_modules.clock import LockstepClock
from ramiel_lab_plugins.wire_modules.config import WireModulesBackendConfig
from ramiel_lab_plugins.wire_modules.emulator import Emulator

from ramiel_lab.robot import robot_params
from ramiel_lab.runner import compose_config, run_trial
from ramiel_lab.schemas import as_dataclass

MODULES = (1, 2, 3)


class RawClient:
    """What a foreign tool would write: the DBC file, cantools and python-can only."""

    def __init__(self, channels: list[str], bus_of_node: dict[int, int]) -> None:
        self.db = cantools.database.load_file(str(protocol.DBC_PATH))
        self.buses = [can.Bus(interface="virtual", channel=ch) for ch in channels]
        self.bus_of_node = bus_of_node
        self.latest: dict[str, dict] = {}
        self.seq = 0

    def send(self, name: str, node: int, **signals) -> None:
        m = self.db.get_message_by_name(name)
        self.buses[self.bus_of_node[node]].send(can.Message(
            arbitration_id=m.frame_id, is_extended_id=False, data=m.encode(signals)))

    def command(self, current_a: float) -> None:
        self.seq = (self.seq + 1) % 16
        for n in MODULES:
            self.send(f"M{n}_COMMAND", n, current_a_sp=current_a, current_b_sp=current_a,
                      enable_a=1, enable_b=1, mode=0, seq=self.seq, current_limit=50.0)

    def drain(self) -> None:
        for bus in self.buses:
            while (msg := bus.recv(0.0)) is not None:
                m = self.db.get_message_by_frame_id(msg.arbitration_id)
                self.latest[m.name] = m.decode(msg.data, decode_choices=False)

    def close(self) -> None:
        for b in self.buses:
            b.shutdown()


@pytest.fixture
def emulator():
    cfg = compose_config(["backend=wire_modules", "backend.interface=virtual"])
    bcfg = as_dataclass(cfg.backend, WireModulesBackendConfig)
    tag = uuid.uuid4().hex[:8]
    channels = [f"{b.channel}-raw-{tag}" for b in bcfg.buses]
    clock = LockstepClock(0.001)
    emu = Emulator(bcfg, robot_params(cfg.robot), control_rate_hz=1000.0,
                   rng=np.random.default_rng(0), plant=cfg.plant, channels=channels,
                   clock=clock)
    bus_of = {n: i for i, b in enumerate(bcfg.buses) for n in b.modules}
    client = RawClient(channels, bus_of)  # on the buses before the first frame
    emu.start()
    yield emu, client, clock
    client.close()
    emu.shutdown()


def _tick(emu, clock, client, n=1, current_a=None):
    for _ in range(n):
        if current_a is not None:
            client.command(current_a)
        clock.advance()
        emu.service()
    client.drain()


def test_raw_client_enables_commands_and_reads_from_the_dbc_alone(emulator):
    emu, client, clock = emulator
    client.drain()
    for n in MODULES:  # booted: heartbeat IDLE, firmware 1.0.0
        hb = client.latest[f"M{n}_HEARTBEAT"]
        assert (hb["state"], hb["error_word"], hb["fw_major"]) == (1, 0, 1)
    assert "BODY_IMU_ACC" in client.latest and "BODY_HEARTBEAT" in client.latest
    # the body sits on its landing legs: the IMU reads ~ +g upwards
    assert client.latest["BODY_IMU_ACC"]["acc_z"] == pytest.approx(9.81, abs=0.5)
    start = {n: client.latest[f"M{n}_FEEDBACK_A"]["position"] for n in MODULES}
    for n in MODULES:
        client.send(f"M{n}_SET_STATE", n, requested_state=2)
    _tick(emu, clock, client, 60, current_a=2.0)
    for n in MODULES:
        assert client.latest[f"M{n}_HEARTBEAT"]["state"] == 2  # CLOSED_LOOP
        for ab in "AB":
            fb = client.latest[f"M{n}_FEEDBACK_{ab}"]
            assert fb["enabled"] == 1 and fb["fault"] == 0
            assert fb["seq_echo"] == client.seq  # the last COMMAND was applied
            assert fb["current"] == pytest.approx(2.0, abs=0.25)  # measured, with noise
        # 2 A winds the slack wire in: the encoder counts up
        assert client.latest[f"M{n}_FEEDBACK_A"]["position"] > start[n] + 100


def test_watchdog_estop_and_clear_errors(emulator):
    emu, client, clock = emulator
    for n in MODULES:
        client.send(f"M{n}_SET_STATE", n, requested_state=2)
    _tick(emu, clock, client, 10, current_a=2.0)
    _tick(emu, clock, client, 19)  # commands stop: 19 ms, still within watchdog_ms=20
    assert client.latest["M1_HEARTBEAT"]["state"] == 2 or \
        client.latest["M1_FEEDBACK_A"]["enabled"] == 1
    _tick(emu, clock, client, 12)
    for n in MODULES:
        hb = client.latest[f"M{n}_HEARTBEAT"]
        assert hb["state"] == 3 and hb["error_word"] & protocol.ErrorBit.WATCHDOG
        fb = client.latest[f"M{n}_FEEDBACK_A"]
        assert fb["enabled"] == 0 and fb["fault"] == 1
        assert abs(fb["current"]) < 0.3  # the drive went limp
    # CLOSED_LOOP is refused while the error is latched; CLEAR_ERRORS -> IDLE
    client.send("M1_SET_STATE", 1, requested_state=2)
    _tick(emu, clock, client, 11)
    assert client.latest["M1_HEARTBEAT"]["state"] == 3
    client.send("M1_CLEAR_ERRORS", 1, clear_mask=0xFF)
    _tick(emu, clock, client, 11)
    assert (client.latest["M1_HEARTBEAT"]["state"],
            client.latest["M1_HEARTBEAT"]["error_word"]) == (1, 0)
    # the broadcast e-stop (id 0) latches every module
    client.send("ESTOP", 1, reason=1)
    _tick(emu, clock, client, 11)
    for n in MODULES:
        hb = client.latest[f"M{n}_HEARTBEAT"]
        assert hb["state"] == 3 and hb["error_word"] & protocol.ErrorBit.ESTOP
        assert client.latest[f"M{n}_FEEDBACK_B"]["estop"] == 1


def test_malformed_command_latches_bad_frame(emulator):
    emu, client, clock = emulator
    client.buses[0].send(can.Message(arbitration_id=protocol.can_id(1, protocol.Cmd.COMMAND),
                                     is_extended_id=False, data=bytes(5)))
    _tick(emu, clock, client, 11)
    hb = client.latest["M1_HEARTBEAT"]
    assert hb["state"] == 3 and hb["error_word"] & protocol.ErrorBit.BAD_FRAME
    assert client.latest["M2_HEARTBEAT"]["state"] == 1  # the others are not affected


# --------------------------------------------------------------------------- a trial's record


@pytest.fixture(scope="module")
def calibration_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("wire_cal")
    cfg = compose_config(["trial=calibration", "backend=wire_modules",
                          "backend.interface=virtual", f"results_dir={root}"])
    return cfg, run_trial(cfg, echo=lambda s: None)


def test_calibration_on_the_emulator_within_1_mm(calibration_run):
    from ramiel_lab_plugins.mujoco import MujocoBackend

    cfg, res = calibration_run
    assert res.status == "completed", res.summary["status_reason"]
    assert res.summary["check_pose_error_m"] < 1e-3
    cal = json.loads((res.run_dir / "calibration.json").read_text())
    robot = robot_params(cfg.robot)
    sim = MujocoBackend(None, robot, control_rate_hz=1000.0, rng=np.random.default_rng(0))
    sim.connect()  # the same instance (robot.instance.seed): the emulator's truth
    try:
        truth = sim.truth_initial_winding_m(np.asarray(cal["jig_pose"]))
    finally:
        sim.shutdown()
    err = np.asarray(cal["winding_at_jig_m"]) - truth
    assert np.max(np.abs(err)) < 1e-3, err


def test_frame_log_decodes_to_the_recorded_currents(calibration_run):
    from can import BLFReader

    from ramiel_lab.results import read_timeseries

    _, res = calibration_run
    meta = json.loads((res.run_dir / "frames.json").read_text())
    assert meta["dbc_sha256"] == protocol.dbc_sha256()
    db = cantools.database.load_file(str(res.run_dir / meta["dbc_copy"]))  # the log's own
    ts = read_timeseries(res.run_dir)
    k_ts = np.round(ts["t"].to_numpy() / 1e-3).astype(int)
    by_tick: dict[int, dict[int, float]] = {}
    n_frames = 0
    for msg in BLFReader(str(res.run_dir / "frames.blf")):
        n_frames += 1
        name = db.get_message_by_frame_id(msg.arbitration_id).name
        if not name.startswith("M") or "FEEDBACK" not in name:
            continue
        assert msg.is_rx
        wire = 2 * (int(name[1]) - 1) + (name.endswith("B"))
        k = round((msg.timestamp - meta["epoch_s"]) / 1e-3)
        # the first feedback of a tick is the one its row read (a jig released after
        # the last row has the emulator publish the moved robot at the same instant)
        by_tick.setdefault(k, {}).setdefault(
            wire, db.decode_message(msg.arbitration_id, msg.data)["current"])
    assert n_frames > 10 * len(ts)
    checked = 0
    for row, k in zip(ts.itertuples(index=False), k_ts, strict=True):
        frames = by_tick.get(int(k))
        assert frames is not None and len(frames) == 6, k
        for w in range(6):
            assert getattr(row, f"current_{w}") == frames[w]
        checked += 1
    assert checked == len(ts) > 1000
    pd.testing.assert_index_equal(ts.columns[:1], pd.Index(["t"]))
