"""Which node is on which bus, and whether each bus can carry the loop (the bus-load
budget). Configuration checks shared by the backend, the emulator and ``check``."""

from __future__ import annotations

from ramiel_lab.errors import ConfigError

from . import protocol as p
from .config import WireModulesBackendConfig


def topology(cfg: WireModulesBackendConfig) -> dict[int, int]:
    """node id -> bus index; ConfigError unless every module 1..3 is on exactly one bus
    and the body node on exactly one."""
    where: dict[int, int] = {}
    for i, b in enumerate(cfg.buses):
        for n in b.modules:
            n = int(n)
            if n not in p.MODULE_NODES:
                raise ConfigError(f"backend.buses[{i}].modules: {n} is no wire module "
                                  f"(the DBC has nodes {list(p.MODULE_NODES)})")
            if n in where:
                raise ConfigError(f"backend.buses: module {n} is on two buses "
                                  f"({where[n]} and {i})")
            where[n] = i
    missing = [n for n in p.MODULE_NODES if n not in where]
    if missing:
        raise ConfigError(f"backend.buses: module(s) {missing} on no bus")
    body = [i for i, b in enumerate(cfg.buses) if b.body]
    if len(body) != 1:
        raise ConfigError(f"backend.buses: the body node (IMU) must be on exactly one bus, "
                          f"is on {len(body)}")
    where[p.BODY_NODE] = body[0]
    return where


def bus_loads(cfg: WireModulesBackendConfig, control_rate_hz: float) -> list[float]:
    return [p.bus_load([int(n) for n in b.modules], bool(b.body), control_rate_hz,
                       bitrate=b.bitrate, fd=b.fd, data_bitrate=b.data_bitrate)
            for b in cfg.buses]


def check_bus_budget(cfg: WireModulesBackendConfig, control_rate_hz: float) -> None:
    for b, load in zip(cfg.buses, bus_loads(cfg, control_rate_hz), strict=True):
        if load > cfg.bus_load_budget:
            kind = f"CAN FD {b.bitrate / 1e6:g}/{b.data_bitrate / 1e6:g}" if b.fd else \
                f"classic CAN {b.bitrate / 1e6:g}"
            raise ConfigError(
                f"bus {b.channel} ({kind} Mbit/s, modules {list(b.modules)}"
                f"{' + body' if b.body else ''}) would be loaded {load * 100:.0f} % at "
                f"{control_rate_hz:g} Hz, over backend.bus_load_budget="
                f"{cfg.bus_load_budget:g}")
