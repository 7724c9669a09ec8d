"""The wire-module protocol: generated codecs equal to cantools, ids, bus-load arithmetic,
the over-budget refusal (plugins/wire_modules/protocol.py, the DBC)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from ramiel_lab_plugins.wire_modules import protocol as p

DB = p.database()
MESSAGES = list(DB.messages)


def _edge_payloads(msg) -> list[bytes]:
    """All-zero, all-ones, and each signal at its raw min / max / -1 / +1 (others 0)."""
    n = msg.length
    out = [bytes(n), bytes([0xFF] * n)]
    for s in msg.signals:
        lo = -(1 << (s.length - 1)) if s.is_signed else 0
        hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        for raw in {lo, hi, 0, 1, -1 if s.is_signed else 1, hi - 1}:
            v = (raw & ((1 << s.length) - 1)) << s.start
            out.append(v.to_bytes(n, "little"))
    return out


@pytest.mark.parametrize("msg", MESSAGES, ids=[m.name for m in MESSAGES])
def test_codec_decodes_as_cantools(msg):
    c = p.codecs()[msg.frame_id]
    rng = np.random.default_rng(msg.frame_id)
    payloads = _edge_payloads(msg) + [bytes(rng.integers(0, 256, msg.length, dtype=np.uint8))
                                      for _ in range(200)]
    for data in payloads:
        ref = msg.decode(data, decode_choices=False, scaling=True)
        got = c.decode_dict(data)
        assert got.keys() == ref.keys()
        for k in ref:
            assert got[k] == ref[k], (msg.name, k, data.hex())


@pytest.mark.parametrize("msg", MESSAGES, ids=[m.name for m in MESSAGES])
def test_codec_encodes_as_cantools(msg):
    """Physical values from raw ones (every edge, random): the same bytes as cantools."""
    c = p.codecs()[msg.frame_id]
    rng = np.random.default_rng(1000 + msg.frame_id)
    payloads = _edge_payloads(msg) + [bytes(rng.integers(0, 256, msg.length, dtype=np.uint8))
                                      for _ in range(200)]
    for data in payloads:
        phys = msg.decode(data, decode_choices=False, scaling=True)
        ref = msg.encode(phys, scaling=True, strict=False)
        assert c.encode_dict(phys) == ref, (msg.name, phys)
        # and the round trip is exact for the bits the signals cover
        assert c.decode_dict(c.encode_dict(phys)) == phys


def test_codec_refuses_what_it_cannot_carry():
    c = p.codec(1, p.Cmd.COMMAND)
    ok = (1.0, -2.0, 1, 1, 0, 3, 50.0)
    assert c.decode(c.encode(ok)) == pytest.approx(ok)
    for bad in (float("nan"), float("inf"), 70.0, -66.0):
        with pytest.raises(p.MalformedFrame):
            c.encode((bad, 0.0, 1, 1, 0, 3, 50.0))
    with pytest.raises(p.MalformedFrame, match="length 7"):
        c.decode(bytes(7))
    with pytest.raises(p.MalformedFrame):
        c.encode((0.0, 0.0, 1, 1, 0, 16, 50.0))  # seq is 4 bits


def test_ids_follow_cansimple_and_estop_wins():
    for m in MESSAGES:
        node, cmd = p.split_id(m.frame_id)
        assert p.can_id(node, cmd) == m.frame_id
        if m.name.startswith("M"):
            assert node == int(m.name[1]) and m.name.endswith(p.Cmd(cmd).name)
    assert DB.get_message_by_name("ESTOP").frame_id == 0 == min(m.frame_id for m in MESSAGES)
    # rates and timeouts come from the DBC
    assert p.cycle_time_s(1, p.Cmd.COMMAND) == 0.001
    assert p.cycle_time_s(2, p.Cmd.HEARTBEAT) == 0.010
    assert p.timeout_s(1, p.Cmd.COMMAND) == 0.020  # the firmware watchdog
    assert p.timeout_s(3, p.Cmd.FEEDBACK_B) == 0.003
    assert len(p.dbc_sha256()) == 64


def test_frame_lengths_and_bus_load():
    assert p.classic_frame_bits(8) == 135  # DESIGN.md §7
    assert p.classic_frame_bits(1) == 65
    assert p.classic_frame_bits(0) == 55
    # CAN FD, 8 bytes at 1/5 Mbit/s: 34 nominal bits + 113 data bits
    assert p.fd_frame_time_s(8, 1e6, 5e6) == pytest.approx(34e-6 + 113 / 5e6)
    assert p.fd_frame_time_s(32, 1e6, 5e6) > p.fd_frame_time_s(16, 1e6, 5e6)
    # the default topology: one classic 1 Mbit/s bus per module, the body on the first
    assert p.bus_load([1], True, 1000, bitrate=1e6) == pytest.approx(0.702)
    assert p.bus_load([2], False, 1000, bitrate=1e6) == pytest.approx(0.4185)
    # all on one classic bus: over budget; on one CAN FD 1/5 Mbit/s bus: fits
    assert p.bus_load([1, 2, 3], True, 1000, bitrate=1e6) == pytest.approx(1.539)
    assert p.bus_load([1, 2, 3], True, 1000, bitrate=1e6, fd=True,
                      data_bitrate=5e6) == pytest.approx(0.645, abs=1e-3)
    # ODrive CANSimple's layout (18 frames/ms for six motors) would be ~244 %
    assert 18 * 1000 * p.classic_frame_bits(8) / 1e6 == pytest.approx(2.43)


def test_run_refuses_a_topology_over_budget_in_one_line():
    r = subprocess.run(
        [sys.executable, "-m", "ramiel_lab.cli", "run", "trial=stand", "backend=wire_modules",
         "backend.interface=virtual",
         "backend.buses=[{channel: c0, modules: [1,2,3], body: true}]"],
        capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "bus c0" in lines[0] and "154 %" in lines[0] and "bus_load_budget=0.8" in lines[0]


def test_topology_errors_name_the_key():
    from ramiel_lab_plugins.wire_modules.config import BusConfig, WireModulesBackendConfig
    from ramiel_lab_plugins.wire_modules.topology import topology

    from ramiel_lab.errors import ConfigError

    with pytest.raises(ConfigError, match=r"module\(s\) \[3\] on no bus"):
        topology(WireModulesBackendConfig(buses=[BusConfig(modules=[1, 2], body=True)]))
    with pytest.raises(ConfigError, match="on two buses"):
        topology(WireModulesBackendConfig(buses=[BusConfig(modules=[1, 2, 3], body=True),
                                                 BusConfig(modules=[3])]))
