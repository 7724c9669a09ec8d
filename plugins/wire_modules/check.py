"""``ramiel-lab check backend=wire_modules ...``: the go/no-go table before any trial.

Rows: each bus (up, worst-case load within budget), each node's heartbeat (state,
firmware version) and fault bits, each encoder counting, the e-stop released, the
calibration valid for this robot instance. Go = every row go. ``run`` does the same
checks when it connects (configure) and refuses to start on a no-go.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ramiel_lab.errors import BackendFault, ConfigError, RamielError

Row = tuple[str, bool, str]


def preflight_rows(cfg: Any, backend_cls: Any) -> list[Row]:
    """The go/no-go rows for the composed config ``cfg`` (``backend_cls``: the
    WireModulesBackend; connects, steps ~20 idle periods with the drives off,
    disconnects)."""
    from ramiel_lab.robot import robot_params
    from ramiel_lab.runner import find_calibration
    from ramiel_lab.schemas import as_dataclass

    from .config import WireModulesBackendConfig
    from .topology import bus_loads, topology

    c = as_dataclass(cfg.backend, WireModulesBackendConfig)
    rate = float(cfg.control_rate_hz)
    topology(c)
    loads = bus_loads(c, rate)
    over = [(b, ld) for b, ld in zip(c.buses, loads, strict=True) if ld > c.bus_load_budget]
    if over:  # nothing is opened for a topology that cannot carry the loop
        return [(f"bus {b.channel}", ld <= c.bus_load_budget,
                 f"load {ld * 100:.0f} % at {rate:g} Hz (budget {c.bus_load_budget * 100:.0f} %)")
                for b, ld in zip(c.buses, loads, strict=True)]
    robot = robot_params(cfg.robot)
    be = backend_cls(cfg.backend, robot, control_rate_hz=rate,
                            rng=np.random.default_rng(int(cfg.seed)), plant=cfg.get("plant"))
    be.raise_on_no_go = False
    rows: list[Row] = []
    try:
        try:
            be.connect()
        except ConfigError as e:  # an adapter or channel that is not there: bus not up
            return [("buses up", False, str(e))]
        rows += be.go_no_go()
        rows = [r for r in rows if not r[0].startswith("encoder ")]
        try:
            rows += be.encoders_counting()
        except BackendFault as e:
            rows.append(("encoders counting", False, str(e)))
        if be.trip_reason:
            rows.append(("no trip while idle", False, be.trip_reason))
    finally:
        be.shutdown()
    try:
        cal = find_calibration(cfg, backend_cls, robot, echo=lambda s: None)
        if cal is None:
            rows.append(("calibration", True, "none yet: the emulator calibrates "
                                              "automatically before the first trial"))
        else:
            rows.append(("calibration", True, f"{cal.calibration_id} fits this robot"))
    except RamielError as e:
        rows.append(("calibration", False, str(e)))
    return rows


def print_table(rows: list[Row], echo: Callable[[str], Any] = print) -> bool:
    w = max(len(r[0]) for r in rows)
    for item, ok, detail in rows:
        echo(f"{item:<{w}}  {'GO   ' if ok else 'NO-GO'}  {detail}")
    go = all(r[1] for r in rows)
    echo(f"{'pre-flight':<{w}}  {'GO' if go else 'NO-GO'}")
    return go
