"""The lock-step link between the host and ``ramiel-lab emulate`` in another process
(plugins/wire_modules/link.py): the markers' bookkeeping (late and lost frames, ticks out
of step, the T265 sample), and the host backend against ``serve`` in a thread over
python-can's udp_multicast on this machine giving bit for bit the readings of the
in-process emulator."""

from __future__ import annotations

import contextlib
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


def _cam(link: L.Link, bus: int = 0) -> None:
    for k, part in enumerate(L.encode_t265(0.5, np.zeros(3), np.array([1.0, 0, 0, 0]),
                                           np.zeros(3))):
        assert link.on_rx(bus, L.T265_BASE_ID + k, True, part)


def test_marker_waits_for_every_bus_and_every_announced_frame():
    host = L.Link(2, "host")
    _proto(host, 0, 3)
    _cam(host, 0)  # the period's camera sample, counted with bus 0's frames
    _mark(host, 0, 5, 14)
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
    assert host.t265 is None  # decoded when its period closes, not before
    _mark(host, 0, 3, 11)  # the camera pieces are counted in the TOCK
    assert host.ready() == 3
    host.take()
    t, p2, q2, v2 = host.t265
    assert t == 1.2345678901 and (p2 == pos).all() and (q2 == quat).all() and (v2 == vel).all()
    assert host.t265_tick == 3 and host.rx == [0]


@pytest.mark.parametrize("lost", [5, 10])  # a middle piece, the last piece
def test_a_lost_t265_piece_is_a_lost_frame_never_stale_or_mixed_data(lost: int):
    host = L.Link(1, "host")
    a = L.encode_t265(1.0, np.ones(3), np.array([1.0, 0, 0, 0]), np.ones(3))
    b = L.encode_t265(2.0, np.full(3, 2.0), np.array([0.0, 1, 0, 0]), np.full(3, 2.0))
    for k, part in enumerate(a):
        host.on_rx(0, L.T265_BASE_ID + k, True, part)
    _proto(host, 0, 2)
    _mark(host, 0, 1, 13)
    assert host.ready() == 1
    host.take()
    for k, part in enumerate(b):  # tick 2: one piece lost
        if k != lost:
            host.on_rx(0, L.T265_BASE_ID + k, True, part)
    _proto(host, 0, 2)
    _mark(host, 0, 2, 13)
    assert host.ready() is None  # the host waits for the lost piece, it does not decode
    assert "bus 0: tick 2, 12 of 13 frames (1 lost)" in host.waiting_for()
    _proto(host, 0, 1)  # a stray extra frame makes the count, but not the sample
    assert host.ready() == 2
    with pytest.raises(L.LinkError, match=rf"tick 2: the T265 sample lacks piece\(s\) \[{lost}\]"):
        host.take()
    assert host.t265 is not None and host.t265[0] == 1.0 and host.t265_tick == 1


def test_hello_carries_the_seed_and_plant_hash_counted_in_tick_0():
    emu = L.Link(1, "emulator")
    assert emu.on_rx(0, L.HELLO_ID, True, L.encode_seed(12345))
    assert emu.on_rx(0, L.PLANT_ID, True, L.plant_hash(None))
    assert emu.ready() is None
    _mark(emu, 0, 0, 2, from_id=L.TICK_ID)
    assert emu.ready() == 0
    emu.take()
    assert emu.hello_seed == 12345 and emu.hello_plant == L.plant_hash(None)
    assert L.plant_hash(compose_config(["plant=lab"]).plant) != L.plant_hash(None)
    assert L.plant_hash(compose_config([]).plant) == L.plant_hash(None)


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


class _Served:
    """``serve`` in a thread for the duration of a ``with``: its echo lines."""

    def __init__(self, cfg) -> None:
        self.cfg, self.lines, self.stop = cfg, [], threading.Event()
        self.th = threading.Thread(target=serve, args=(cfg,),
                                   kwargs={"echo": self.lines.append, "stop": self.stop},
                                   daemon=True)

    def __enter__(self) -> _Served:
        self.th.start()
        for _ in range(200):  # the host's hello is repeated by nothing: wait for it
            if self.lines:
                break
            threading.Event().wait(0.05)
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.th.join(timeout=30)
        assert not self.th.is_alive()


def _host(cfg, seed: int) -> WireModulesBackend:
    return WireModulesBackend(cfg.backend, robot_params(cfg.robot), control_rate_hz=1000.0,
                              rng=np.random.default_rng(seed), plant=cfg.plant)


def test_each_host_session_gets_the_hosts_seed_not_the_emulators():
    pytest.importorskip("msgpack")
    n = 40
    ov = _udp_overrides()
    cfg_x = compose_config([*ov, "seed=7"])  # the emulator's own seed: not used
    with _Served(cfg_x) as s:
        one = _drive(_host(cfg_x, 1), n)
        two = _drive(_host(cfg_x, 2), n)
    assert any("host 1 connected: robot powered on (seed 1)" in ln for ln in s.lines), s.lines
    assert any("host 2 connected: robot powered on (seed 2)" in ln for ln in s.lines), s.lines
    # different seeds, different noise at the same tick
    assert not np.array_equal(one[-1].imu_acc_mps2, two[-1].imu_acc_mps2)
    # and each is the in-process run of its seed, bit for bit
    cfg_v = compose_config(["backend=wire_modules", "backend.interface=virtual"])
    local = _drive(WireModulesBackend(cfg_v.backend, robot_params(cfg_v.robot),
                                      control_rate_hz=1000.0, rng=np.random.default_rng(2),
                                      plant=cfg_v.plant), n)
    for a, b in zip(local, two, strict=True):
        np.testing.assert_array_equal(a.imu_acc_mps2, b.imu_acc_mps2)
        np.testing.assert_array_equal(a.winding_m, b.winding_m)


def test_an_emulator_with_another_plant_refuses_the_host_naming_both():
    pytest.importorskip("msgpack")
    ov = _udp_overrides()
    with _Served(compose_config([*ov, "plant=lab"])) as s:
        be = _host(compose_config([*ov, "backend.link_timeout_s=5"]), 0)
        with pytest.raises(BackendFault, match=r"the emulator refused this host: its plant "
                           r"is lab-[0-9a-f]{8}, this trial's is ideal-[0-9a-f]{8}"):
            be.connect()
    assert any("refused a host" in ln for ln in s.lines), s.lines


@pytest.mark.parametrize("lost", [5, 10])  # a middle piece of the camera sample, the last
def test_a_camera_frame_lost_on_the_bus_stops_the_host(monkeypatch, lost: int):
    pytest.importorskip("msgpack")
    from ramiel_lab_plugins.wire_modules.bus import CanBuses

    sent = {"n": 0}
    real = CanBuses.send_link

    def lossy(self, bus_index: int, arbitration_id: int, data: bytes) -> None:
        if arbitration_id == L.T265_BASE_ID + lost:
            sent["n"] += 1
            if sent["n"] == 20:  # the 20th sample's piece never arrives
                return
        real(self, bus_index, arbitration_id, data)

    monkeypatch.setattr(CanBuses, "send_link", lossy)
    ov = _udp_overrides()
    cfg = compose_config([*ov, "backend.link_timeout_s=0.5"])
    be = _host(cfg, 0)
    with _Served(cfg):
        try:
            with pytest.raises(BackendFault, match=r"did not finish tick 19 within 0.5 s: "
                               r"bus 0: tick 19, \d+ of \d+ frames \(1 lost\)"):
                _drive(be, 40)
        finally:
            with contextlib.suppress(BackendFault):
                be.shutdown()


def test_an_emulator_that_loses_lock_step_says_so_and_serves_the_next_host(monkeypatch):
    """Two hosts at once (a parallel series) make the buses' markers disagree: `emulate`
    died with a LinkError traceback. It now drops the session in one line and serves the
    next host's hello."""
    pytest.importorskip("msgpack")
    ready, raised = L.Link.ready, []

    def once_out_of_step(self):
        if self.role == "emulator" and not raised:
            raised.append(True)
            raise L.LinkError("the buses' markers disagree: ticks [3, 4]")
        return ready(self)

    monkeypatch.setattr(L.Link, "ready", once_out_of_step)
    cfg = compose_config(_udp_overrides())
    with _Served(cfg) as s:
        out = _drive(_host(cfg, 0), 20)
    assert raised and len(out) == 21
    lost = [ln for ln in s.lines if ln.startswith("lock-step lost")]
    assert len(lost) == 1 and "ticks [3, 4]" in lost[0] and "n_jobs=1" in lost[0], s.lines
    assert any("host 1 connected" in ln for ln in s.lines), s.lines
