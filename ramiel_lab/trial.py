"""The trial plugin interface and the context every trial receives.

A trial is a procedure run against one backend: it reads sensors, commands wires,
steps the backend, and logs one row per control tick through :meth:`TrialContext.log`.
It returns a :class:`TrialOutcome`; the runner writes the summary. Trials are found
through the entry-point group ``ramiel_lab.trials`` (see :mod:`ramiel_lab.registry`).
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Mapping, Optional

import numpy as np

from .backend import AppliedCommand, Backend, Command, SensorReading
from .calibration import Calibration
from .errors import BackendFault
from .kinematics import WireKinematics
from .robot import JOINT_NAMES, N_WIRES, RobotParams

_NAN3 = np.full(3, np.nan)
_NAN6 = np.full(N_WIRES, np.nan)


@dataclass
class TrialOutcome:
    status: str  # completed | fell | aborted | fault
    status_reason: str = ""
    summary: dict[str, Any] = field(default_factory=dict)  # extra / metric columns
    events: Optional[Any] = None  # pandas DataFrame of events.parquet rows, if any
    refused: bool = False  # the request itself was invalid (nothing moved): exit code 2


class TrialTimeout(Exception):
    """The trial ran past ``trial.max_duration_s`` (raised by :meth:`TrialContext.tick`)."""


@dataclass
class TrialContext:
    cfg: Any  # the whole composed config
    robot: RobotParams
    kin: WireKinematics
    backend: Backend
    recorder: Any  # ramiel_lab.results.TrialRecorder
    rng: np.random.Generator
    run_dir: Path
    calibration: Optional[Calibration]
    log: logging.Logger
    echo: Any = print  # user-facing progress lines
    max_duration_s: float = float("inf")  # trial time limit, enforced in tick()

    @property
    def dt_s(self) -> float:
        return self.backend.control_dt_s

    def tick(self, cmd: Command) -> tuple[AppliedCommand, SensorReading]:
        """Apply ``cmd``, advance one control tick, return (applied, new reading)."""
        applied = self.backend.command(cmd)
        self.backend.step()
        reading = self.backend.read()
        if reading.faults:
            raise BackendFault("; ".join(reading.faults))
        if reading.t_s > self.max_duration_s:
            raise TrialTimeout(f"time limit trial.max_duration_s={self.max_duration_s:g} s "
                               "reached")
        return applied, reading

    def log_tick(self, reading: SensorReading, applied: Optional[AppliedCommand], *,
                 phase: str, tension_cmd_n: np.ndarray = _NAN6,
                 q_est: np.ndarray = _NAN3, qd_est: np.ndarray = _NAN3,
                 extra: Optional[Mapping[str, Any]] = None) -> None:
        """One time-series row with the DESIGN.md §4 columns."""
        row: dict[str, Any] = {"t": reading.t_s, "phase": phase}
        for j, n in enumerate(JOINT_NAMES):
            row[f"q_est_{n}"] = float(q_est[j])
        for j, n in enumerate(JOINT_NAMES):
            row[f"qd_est_{n}"] = float(qd_est[j])
        tr = reading.truth
        if tr is not None:
            for j, n in enumerate(JOINT_NAMES):
                row[f"q_true_{n}"] = float(tr.q[j])
            for j, n in enumerate(JOINT_NAMES):
                row[f"qd_true_{n}"] = float(tr.qd[j])
            row["foot_contact"] = bool(tr.foot_contact)
            row["body_contact"] = bool(tr.body_contact)
        if self.calibration is not None:
            lengths = self.calibration.wire_lengths(reading.winding_m)
            speeds = self.calibration.wire_speeds(reading.winding_speed_mps)
        else:
            lengths, speeds = _NAN6, _NAN6
        cur = applied.current_a if applied is not None else _NAN6
        for i in range(N_WIRES):
            row[f"wire_len_{i}"] = float(lengths[i])
        for i in range(N_WIRES):
            row[f"wire_speed_{i}"] = float(speeds[i])
        for i in range(N_WIRES):
            row[f"winding_{i}"] = float(reading.winding_m[i])
        for i in range(N_WIRES):
            row[f"tension_cmd_{i}"] = float(tension_cmd_n[i])
        for i in range(N_WIRES):
            row[f"tension_meas_{i}"] = float(reading.tension_meas_n[i])
        for i in range(N_WIRES):
            row[f"current_{i}"] = float(reading.current_a[i])
        for i in range(N_WIRES):
            row[f"current_cmd_{i}"] = float(cur[i])
        cog = tr.cog_m if tr is not None else _NAN3
        for k, ax in enumerate("xyz"):
            row[f"cog_{ax}"] = float(cog[k])
        for k, ax in enumerate("xyz"):
            row[f"imu_acc_{ax}"] = float(reading.imu_acc_mps2[k])
        for k, ax in enumerate("xyz"):
            row[f"imu_gyro_{ax}"] = float(reading.imu_gyro_radps[k])
        for k, ax in enumerate("xyz"):
            row[f"body_vel_{ax}"] = float(reading.body_vel_mps[k])
        if extra:
            row.update(extra)
        self.recorder.log(row)


class Trial(ABC):
    """Base class of trial plugins.

    Class attributes: ``name`` (the ``trial=`` choice), ``config_schema`` (a dataclass
    subclass of :class:`ramiel_lab.config.TrialConfig`), ``needs_calibration``.
    """

    name: ClassVar[str] = "abstract"
    config_schema: ClassVar[type] = object
    needs_calibration: ClassVar[bool] = True

    def __init__(self, cfg: Any, ctx: TrialContext) -> None:
        self.cfg = cfg
        self.ctx = ctx

    @abstractmethod
    def run(self) -> TrialOutcome:
        """Run the procedure; raise KeyboardInterrupt/BackendFault through to the runner."""

    def on_stop(self) -> None:
        """Called when the trial was stopped from outside (Ctrl-C, fault, time limit, bug),
        before the runner disables the drives: e.g. log one zero-current tick. Default: none."""

    @classmethod
    def summarize(cls, timeseries: Any, provenance: Mapping[str, Any]) -> dict[str, Any]:
        """Summary fields computed from a (possibly partial) time series; used for
        recovery of a killed trial. Default: none."""
        return {}
