"""The recorder's share of a tick (issue 15): one simulated tick's row through
:meth:`ramiel_lab.trial.TrialContext.log_tick` into a real :class:`TrialRecorder`, and
the part writes that follow, measured apart from the loop.

Rows: CPU per ``log_tick`` call (the row as the hop trial logs it: the DESIGN.md §4
columns, the simulation truth and 21 extra columns: 103 columns, the real trial has 104),
CPU per part
write (``_flush_once`` of 150 rows, the ~0.15 s of rows a part holds at real time), the
final consolidation of a 9 s trial's parts (60 parts) into timeseries.parquet.

Standalone too (``python benchmarks/bench_recorder.py``), so that the same file measures
another checkout's code (e.g. main's, with main's interpreter) in the same minutes.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

try:
    from . import Row
except ImportError:  # run as a script
    from collections import namedtuple

    Row = namedtuple("Row", "name median_us p99_us n")  # type: ignore[assignment,misc]

ROWS_PER_PART = 150
PARTS = 60
_notes: list[str] = []


def _reading(k: int) -> tuple[Any, Any]:
    import numpy as np

    from ramiel_lab.backend import AppliedCommand, SensorReading, SimTruth

    r = np.random.default_rng(k)
    v3, v6 = (lambda: r.standard_normal(3)), (lambda: r.standard_normal(6))
    truth = SimTruth(q=v3(), qd=v3(), foot_contact=bool(k % 2), cog_m=v3(), body_pos_m=v3(),
                     body_quat=np.array([1.0, 0, 0, 0]), wire_tension_n=v6(),
                     wire_path_m=v6(), winding_m=v6())
    reading = SensorReading(t_s=0.001 * k, winding_m=v6(), winding_speed_mps=v6(),
                            current_a=v6(), tension_est_n=v6(), imu_acc_mps2=v3(),
                            imu_gyro_radps=v3(), body_vel_mps=v3(), body_pos_m=v3(),
                            body_quat=np.array([1.0, 0, 0, 0]), truth=truth)
    applied = AppliedCommand(current_a=v6(), tension_n=v6(), clipped=np.zeros(6, bool))
    return reading, applied


def _extra(k: int) -> dict[str, Any]:
    # the loop's and the hop trial's own columns (ramiel_lab/control/loop.py, trials/hop.py)
    row: dict[str, Any] = {f"tau_{w}_{n}": 0.1 * k for w in ("cmd", "ach")
                           for n in ("roll", "pitch", "slide")}
    row.update(qp_feasible=True, qp_infeasible_count=0.0, body_roll_est=0.01,
               body_pitch_est=0.02, body_roll_true=0.01, body_pitch_true=0.02,
               commanded_cog_height_m=0.1, hop_index=1.0, body_z_true=0.5)
    row.update({f"tension_extra_{i}": 0.0 for i in range(6)})
    return row


def measure(root: Path) -> dict[str, list[float]]:
    import logging

    import numpy as np

    from ramiel_lab.results import TrialRecorder
    from ramiel_lab.trial import TrialContext

    prov = {"trial_id": "bench", "trial": "continuous_hop", "backend": "mujoco", "seed": 0}
    config_yaml = "x: " + "y" * 30_000 + "\n"  # a trial's resolved config is ~30 kB
    inputs = [_reading(k) for k in range(ROWS_PER_PART)]
    extras = [_extra(k) for k in range(ROWS_PER_PART)]
    rec = TrialRecorder(root / "run", prov, config_yaml, background=False, fsync=False,
                        flush_rows=10**9, flush_interval_s=1.0)
    rec._next_flush = float("inf")  # part writes only where this benchmark asks
    ctx = TrialContext(cfg=None, robot=None, kin=None, backend=None, recorder=rec,  # type: ignore[arg-type]
                       rng=np.random.default_rng(0), run_dir=root, calibration=None,
                       log=logging.getLogger("bench"))
    nan3 = np.full(3, np.nan)
    row_us, part_us = [], []
    for _ in range(PARTS):
        c0 = time.thread_time()
        for (reading, applied), extra in zip(inputs, extras, strict=True):
            ctx.log_tick(reading, applied, phase="stance", tension_cmd_n=applied.tension_n,
                         q_est=nan3, qd_est=nan3, wire_len_m=applied.tension_n,
                         wire_speed_mps=applied.tension_n, cog_m=nan3, extra=extra)
        row_us.append(1e6 * (time.thread_time() - c0) / ROWS_PER_PART)
        c0 = time.thread_time()
        rec._flush_once(sync=False)
        part_us.append(1e6 * (time.thread_time() - c0))
    c0 = time.thread_time()
    rec.finish({"status": "completed"})
    finish_us = [1e6 * (time.thread_time() - c0)]
    return {"row": row_us, "part": part_us, "finish": finish_us,
            "columns": [float(len(rec._columns or ()))]}


def _p99(xs: list[float]) -> float:
    return sorted(xs)[min(len(xs) - 1, int(0.99 * len(xs)))]


def run() -> list[Row]:
    import os

    _notes.clear()
    _notes.append("load average (1, 5, 15 min): " + ", ".join(f"{x:.2f}"
                                                            for x in os.getloadavg()))
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
        m = measure(Path(tmp))
    rows = [Row(f"log_tick of one hop-trial row ({m['columns'][0]:.0f} columns), CPU per call",
                statistics.median(m["row"]), _p99(m["row"]), PARTS * ROWS_PER_PART),
            Row(f"part write of {ROWS_PER_PART} rows (_flush_once), CPU",
                statistics.median(m["part"]), _p99(m["part"]), PARTS),
            Row(f"finish: {PARTS} parts into timeseries.parquet, CPU", m["finish"][0],
                m["finish"][0], 1)]
    per_s = 1e3 * statistics.median(m["row"]) + 7 * statistics.median(m["part"])
    _notes.append(f"at real time (1000 rows/s, a part every ~0.15 s): {per_s / 1e3:.1f} ms "
                  "of CPU a second for logging")
    return rows


def notes() -> list[str]:
    return list(_notes)


if __name__ == "__main__":
    for r in run():
        print(f"{r.name}: median {r.median_us:.1f} µs, p99 {r.p99_us:.1f} µs (n={r.n})")
    print("\n".join(notes()))
