"""The trial plugin interface and the context every trial receives.

A trial is a procedure run against one backend: it reads sensors, commands wires,
steps the backend, and logs one row per control tick through :meth:`TrialContext.log`.
It returns a :class:`TrialOutcome`; the runner writes the summary. Trials are found
through the entry-point group ``ramiel_lab.trials`` (see :mod:`ramiel_lab.registry`).
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from .backend import AppliedCommand, Backend, Command, SensorReading
from .calibration import Calibration
from .errors import BackendFault, warn
from .kinematics import WireKinematics
from .robot import JOINT_NAMES, N_WIRES, RobotParams

_NAN3 = np.full(3, np.nan)
_NAN6 = np.full(N_WIRES, np.nan)


@dataclass
class TrialOutcome:
    status: str  # completed | fell | aborted | fault
    status_reason: str = ""
    summary: dict[str, Any] = field(default_factory=dict)  # extra / metric columns
    events: Any | None = None  # events.parquet rows, if any: a DataFrame or numpy columns
    refused: bool = False  # the request itself was invalid (nothing moved): exit code 2
    # a stop (Ctrl-C/SIGTERM) came while the trial was storing its result and waited for
    # it (errors.stops_deferred): the record keeps this status, the run still ends 130
    stopped: bool = False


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
    calibration: Calibration | None
    log: logging.Logger
    echo: Any = print  # user-facing progress lines
    max_duration_s: float = float("inf")  # trial time limit, enforced in tick()
    #: set by the runner while the trial's stop hook runs: tick() then neither enforces
    #: the time limit nor raises the backend's faults, so the zero-current tick that ends
    #: a stopped trial is applied *and logged* (the runner goes limp right after)
    stopping: bool = False

    @property
    def dt_s(self) -> float:
        return self.backend.control_dt_s

    def tick(self, cmd: Command) -> tuple[AppliedCommand, SensorReading]:
        """Apply ``cmd``, advance one control tick, return (applied, new reading)."""
        applied = self.backend.command(cmd)
        self.backend.step()
        reading = self.backend.read()
        if self.stopping:
            return applied, reading
        if reading.faults:
            raise BackendFault("; ".join(reading.faults))
        if reading.t_s > self.max_duration_s:
            raise TrialTimeout(f"time limit trial.max_duration_s={self.max_duration_s:g} s "
                               "reached")
        return applied, reading

    def warn(self, msg: str) -> None:
        """A warning for the operator: printed once (``warning: ...``) and kept in the
        run's log file (see :func:`ramiel_lab.errors.warn`)."""
        warn(msg, echo=self.echo, logger=self.log)

    def log_tick(self, reading: SensorReading, applied: AppliedCommand | None, *,
                 phase: str, tension_cmd_n: np.ndarray = _NAN6,
                 q_est: np.ndarray = _NAN3, qd_est: np.ndarray = _NAN3,
                 wire_len_m: np.ndarray | None = None,
                 wire_speed_mps: np.ndarray | None = None,
                 cog_m: np.ndarray = _NAN3,
                 extra: Mapping[str, Any] | None = None) -> None:
        """One time-series row with the DESIGN.md §4 columns, then ``extra``.

        ``wire_len_m``/``wire_speed_mps``: the calibrated lengths if the caller has them
        (the estimator does); else computed here from the calibration (NaN without one).
        ``cog_m``: the CoG from the robot's sensors (T265 + joint estimate; NaN unknown).
        In simulation the truth follows: ``q_true``/``qd_true``, ``tension_true``,
        ``cog_true``, contacts.
        Built from one concatenated array and precomputed keys, handed to the recorder
        as that array (:meth:`TrialRecorder.log_block`): it runs every tick."""
        tr = reading.truth
        if wire_len_m is None:
            if self.calibration is not None:
                wire_len_m = self.calibration.wire_lengths(reading.winding_m)
                wire_speed_mps = self.calibration.wire_speeds(reading.winding_speed_mps)
            else:
                wire_len_m = wire_speed_mps = _NAN6
        if wire_speed_mps is None:
            wire_speed_mps = _NAN6
        block = np.concatenate((
            q_est, qd_est, wire_len_m, wire_speed_mps, reading.winding_m, tension_cmd_n,
            reading.tension_est_n, reading.current_a,
            applied.current_a if applied is not None else _NAN6,
            cog_m, reading.imu_acc_mps2, reading.imu_gyro_radps, reading.body_vel_mps,
            reading.body_pos_m,
            *((tr.q, tr.qd, tr.wire_tension_n, tr.cog_m) if tr is not None else ()),
        ))
        head = {"t": reading.t_s, "phase": phase}
        if tr is not None:
            tail: dict[str, Any] = {"foot_contact": bool(tr.foot_contact),
                                    "body_contact": bool(tr.body_contact)}
            if extra:
                tail.update(extra)
            self.recorder.log_block(head, _KEYS_EST_TRUTH, block, tail)
        else:
            self.recorder.log_block(head, _KEYS_EST, block, extra or _NO_EXTRA)


# the robot's own columns (every backend): tension_meas_* is the wire modules' rope-force
# estimate, cog_* the CoG from the T265 pose and the joint estimate, body_pos_* the T265
_KEYS_EST = (tuple(f"{p}_{n}" for p in ("q_est", "qd_est") for n in JOINT_NAMES)
             + tuple(f"{p}_{i}" for p in ("wire_len", "wire_speed", "winding", "tension_cmd",
                                          "tension_meas", "current", "current_cmd")
                     for i in range(N_WIRES))
             + tuple(f"{p}_{a}" for p in ("cog", "imu_acc", "imu_gyro", "body_vel", "body_pos")
                     for a in "xyz"))
# simulation truth beside them
_KEYS_TRUTH = (tuple(f"{p}_{n}" for p in ("q_true", "qd_true") for n in JOINT_NAMES)
               + tuple(f"tension_true_{i}" for i in range(N_WIRES))
               + tuple(f"cog_true_{a}" for a in "xyz"))
_KEYS_EST_TRUTH = _KEYS_EST + _KEYS_TRUTH
_NO_EXTRA: Mapping[str, Any] = {}


class Trial(ABC):
    """Base class of trial plugins.

    Class attributes: ``name`` (the ``trial=`` choice), ``config_schema`` (a dataclass
    subclass of :class:`ramiel_lab.config.TrialConfig`), ``needs_calibration``.
    """

    name: ClassVar[str] = "abstract"
    config_schema: ClassVar[type] = object
    needs_calibration: ClassVar[bool] = True
    #: the trial stores a calibration record under ``<results_dir>/calibrations/``
    writes_calibration: ClassVar[bool] = False
    #: the trial opens the backend's viewer for ``viewer=true``
    supports_viewer: ClassVar[bool] = False

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        """Range checks of this trial's settings (``cfg.trial``, with the whole composed
        config for context): raise :class:`ramiel_lab.errors.ConfigError` naming the key
        and its valid range. Runs before anything is written or moves (``ramiel-lab run``
        before Hydra starts, :func:`ramiel_lab.runner.run_trial` before the backend).
        Subclasses extend it (call ``super().check_config(cfg)``) with the helpers of
        :mod:`ramiel_lab.validation`."""
        from .errors import ConfigError
        from .validation import get, number

        number(cfg, "trial.max_duration_s", gt=0)
        if bool(get(cfg, "viewer", False)) and not cls.supports_viewer:
            raise ConfigError(f"viewer=true: trial {cls.name!r} does not open a viewer "
                              "(only the hopping trials do); drop viewer=true")

    def __init__(self, cfg: Any, ctx: TrialContext) -> None:
        self.cfg = cfg
        self.ctx = ctx

    @abstractmethod
    def run(self) -> TrialOutcome:
        """Run the procedure; raise KeyboardInterrupt/BackendFault through to the runner."""

    def on_stop(self) -> None:  # noqa: B027 - an optional hook, empty by default
        """Called when the trial was stopped from outside (Ctrl-C, fault, time limit, bug),
        before the runner disables the drives: e.g. log one zero-current tick. Default: none."""

    @classmethod
    def summarize(cls, timeseries: Any, provenance: Mapping[str, Any]) -> dict[str, Any]:
        """Summary fields computed from a (possibly partial) time series; used for
        recovery of a killed trial. Default: none."""
        return {}
