"""The lock-step link between the host and ``ramiel-lab emulate`` in another process
(plugins/wire_modules/link.py): the markers' bookkeeping (late and lost frames, ticks out
of step, the T265 sample), and the host backend against ``serve`` in a thread over
python-can's udp_multicast on this machine giving bit for bit the readings of the
in-process emulator."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from conftest import udp_bus_overrides
from ramiel_lab_plugins.wire_modules import link as L
from ramiel_lab_plugins.wire_modules.backend import WireModulesBackend
from ramiel_lab_plugins.wire_modules.emulator import serve

from ramiel_lab.backend import Command
from ramiel_lab.errors import BackendFault
from ramiel_lab.robot import robot_params
from ramiel_lab.runner import compose_config


def _proto(link: L.Link, bus: int, n: int = 1) -> None:
    for _ in range(n):
        assert not link.on_rx(bus, 0x022, False, bytes(8))


def _mark(link: L.Link, bus: int, tick: int, frames: int, from_id: int = L.TOCK_ID) -> None:
    assert link.on_rx(bus, from_id, True, L.encode_mark(tick, frames))


def test_marker_waits_for_every_bus_and_every_announced_frame():
    host = L.Link(2, "host")
    _proto(host, 0, 3)
    _mark(host, 0, 5, 3)
    assert host.ready() is None  # bus 1 has no marker yet
    _mark(host, 1, 5, 2)
    _proto(host, 1, 1)
    assert host.ready() is None  # bus 1: 1 of 2 frames
    assert "bus 1: tick 5, 1 of 2 frames (1 lost)" in host.waiting_for()
    _proto(host, 1, 1)  # the late frame (after its marker) still counts for tick 5
    assert host.ready() == 5
    host.take()
    assert host.rx == [0, 0] and host.ready() is None


def test_own_markers_heard_back_are_ignored_and_ticks_out_of_step_raise():
    emu = L.Link(2, "emulator")
    _mark(emu, 0, 1, 0, from_id=L.TOCK_ID)  # its own TOCK echoed back (udp_multicast)
    assert emu.ready() is None and emu.rx == [0, 0]
    _mark(emu, 0, 1, 0, from_id=L.TICK_ID)
    _mark(emu, 1, 2, 0, from_id=L.TICK_ID)
    with pytest.raises(L.LinkError, match=r"ticks \[1, 2\]"):
        emu.ready()


def test_marker_counts_what_was_sent_since_the_last_one():
    emu = L.Link(1, "emulator")
    for _ in range(7):
        emu.count_tx(0)
    assert L.decode_mark(emu.marker(0, 42)) == L.Marker(42, 7)
    assert L.decode_mark(emu.marker(0, 43)) == L.Marker(43, 0)


def test_t265_sample_round_trips_bit_for_bit():
    host = L.Link(1, "host")
    pos, quat, vel = np.array([0.1, -0.2, 1.3]), np.array([0.9, 0.1, -0.3, 0.2]), \
        np.array([1e-9, 2.5, -3.0])
    parts = L.encode_t265(1.2345678901, pos, quat, vel)
    assert all(len(p) == 8 for p in parts)
    for k, part in enumerate(parts):
        assert host.on_rx(0, L.T265_BASE_ID + k, True, part)
    t, p2, q2, v2 = host.t265
    assert t == 1.2345678901 and (p2 == pos).all() and (q2 == quat).all() and (v2 == vel).all()
    assert host.rx == [0]  # camera frames are the link's, not protocol frames


def _udp_overrides() -> list[str]:
    return [*udp_bus_overrides(group="239.75"), "backend.pacing=lockstep"]


def _drive(be: WireModulesBackend, n_ticks: int) -> list:
    """Enable, then a current ramp that lifts the robot a little; every reading."""
    be.connect()
    be.enable()
    out = [be.read()]
    for k in range(n_ticks):
        be.command(Command.currents(np.full(6, 2.0 + 8.0 * k / n_ticks)))
        be.step()
        out.append(be.read())
    be.shutdown()
    return out


def test_host_against_serve_over_udp_multicast_equals_the_in_process_emulator():
    pytest.importorskip("msgpack")  # python-can's udp_multicast needs it
    n = 300
    cfg_v = compose_config(["backend=wire_modules", "backend.interface=virtual"])
    local = _drive(WireModulesBackend(cfg_v.backend, robot_params(cfg_v.robot),
                                      control_rate_hz=1000.0, rng=np.random.default_rng(0),
                                      plant=cfg_v.plant), n)

    cfg_x = compose_config(_udp_overrides())
    lines: list[str] = []
    stop = threading.Event()
    th = threading.Thread(target=serve, args=(cfg_x,),
                          kwargs={"echo": lines.append, "stop": stop}, daemon=True)
    th.start()
    try:
        # the host's hello is repeated by nothing: wait until the emulator listens
        for _ in range(200):
            if lines:
                break
            threading.Event().wait(0.05)
        remote = _drive(WireModulesBackend(cfg_x.backend, robot_params(cfg_x.robot),
                                           control_rate_hz=1000.0,
                                           rng=np.random.default_rng(0), plant=cfg_x.plant), n)
    finally:
        stop.set()
        th.join(timeout=30)
    assert not th.is_alive()
    assert any("host 1 connected" in ln for ln in lines), lines
    assert len(remote) == len(local) == n + 1
    moved = abs(local[-1].winding_m - local[0].winding_m).max()
    assert moved > 1e-3, moved  # the ramp did move the wires: the comparison has content
    for a, b in zip(local, remote, strict=True):
        assert a.t_s == b.t_s
        for f in ("winding_m", "winding_speed_mps", "current_a", "imu_acc_mps2",
                  "imu_gyro_radps", "body_pos_m", "body_quat", "body_vel_mps"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
        assert a.t265_t_s == b.t265_t_s and a.faults == b.faults == ()
        assert b.truth is None


def test_lockstep_host_without_an_emulator_says_so():
    pytest.importorskip("msgpack")
    cfg = compose_config([*_udp_overrides(), "backend.link_timeout_s=0.3"])
    be = WireModulesBackend(cfg.backend, robot_params(cfg.robot), control_rate_hz=1000.0,
                            rng=np.random.default_rng(0), plant=cfg.plant)
    with pytest.raises(BackendFault, match="no emulator answered on udp_multicast"):
        be.connect()
