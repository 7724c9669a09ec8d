"""Run one trial: composed config → backend plugin → trial plugin → result folder.

This is the library entry point; the CLI (and Hydra's multirun) is a thin layer on it.
"""

from __future__ import annotations

import datetime as _dt
import logging
import signal
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import numpy as np
from omegaconf import DictConfig, OmegaConf

from . import calibration as calib
from .backend import instance_key
from .errors import BackendFault, CalibrationError, ConfigError, Interrupted
from .kinematics import WireKinematics
from .registry import load_backend, load_trial
from .robot import robot_params
from .trial import TrialContext, TrialOutcome, TrialTimeout

log = logging.getLogger("ramiel_lab")


@dataclass
class TrialResult:
    run_dir: Path
    summary: dict[str, Any]
    interrupted: bool = False  # Ctrl-C / SIGTERM (status aborted)
    refused: bool = False  # the trial refused its request before moving (usage error)

    @property
    def status(self) -> str:
        return self.summary["status"]


def trial_dirname(trial: str, seed: Any, now: Optional[_dt.datetime] = None) -> str:
    """Folder name (= trial id) of one trial: sortable time, trial, seed."""
    now = now or _dt.datetime.now()
    return f"{now:%Y%m%d-%H%M%S-%f}-{trial}-s{seed}"


def series_dirname(trial: str, now: Optional[_dt.datetime] = None) -> str:
    now = now or _dt.datetime.now()
    return f"series-{now:%Y%m%d-%H%M%S}-{trial}"


def register_resolvers() -> None:
    if not OmegaConf.has_resolver("ramiel_trial_dirname"):
        OmegaConf.register_new_resolver("ramiel_trial_dirname", trial_dirname, use_cache=True)
        OmegaConf.register_new_resolver("ramiel_series_dirname", series_dirname, use_cache=True)


def compose_config(overrides: list[str] = ()) -> DictConfig:
    """Compose the config as ``ramiel-lab run`` would (for tests and scripts)."""
    from hydra import compose, initialize_config_module

    from .registry import register_all_configs

    register_all_configs()
    register_resolvers()
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():  # inside `ramiel-lab run` (hydra.main)
        return compose("config", overrides=list(overrides))
    with initialize_config_module("ramiel_lab_conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM stops a trial the same safe way as Ctrl-C."""
    def handler(signum, frame):  # noqa: ARG001
        raise KeyboardInterrupt(f"signal {signum}")

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not in the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def resolve_calibration(cfg: DictConfig, backend_cls: type, robot, *,
                        echo: Callable[[str], None]) -> calib.Calibration:
    results_dir = Path(cfg.results_dir)
    key = instance_key(backend_cls, robot)
    if cfg.calibration != "latest":
        cal = calib.Calibration.from_file(Path(cfg.calibration))
        if cal.instance_key != key:
            log.warning("calibration %s was made for %s, this robot is %s",
                        cal.calibration_id, cal.instance_key, key)
            echo(f"warning: calibration {cal.calibration_id} was made for {cal.instance_key}, "
                 f"not {key}; expect large wire-length residuals")
        return cal
    cal = calib.find_latest(results_dir, key)
    if cal is not None:
        return cal
    if not backend_cls.is_simulation:
        raise CalibrationError(
            f"no calibration for {key} under {results_dir}/calibrations: mount the jig and run "
            f"`ramiel-lab run trial=calibration backend={backend_cls.name}` first")
    echo(f"no calibration for robot instance {key}: running the jig routine first")
    result = run_trial(cfg_with_trial(cfg, "calibration"), None, echo=echo)
    if result.interrupted:
        raise Interrupted(f"interrupted during the automatic calibration; data kept in "
                          f"{result.run_dir}")
    if result.status != "completed":
        raise CalibrationError(f"automatic calibration failed ({result.summary['status_reason']}); "
                               f"see {result.run_dir}")
    cal = calib.find_latest(results_dir, key)
    assert cal is not None
    return cal


def cfg_with_trial(cfg: DictConfig, trial: str) -> DictConfig:
    """The same config (robot, backend, results root) with another trial's defaults."""
    overrides = [f"trial={trial}", f"robot.instance.seed={cfg.robot.instance.seed}",
                 f"results_dir={cfg.results_dir}", f"seed={cfg.seed}"]
    sub = compose_config(overrides)
    sub.robot = cfg.robot
    sub.backend = cfg.backend
    sub.control_rate_hz = cfg.control_rate_hz
    return sub


def validate_config(cfg: DictConfig) -> None:
    """Checks the schemas cannot express (ranges); raises ConfigError naming the key."""
    if not float(cfg.control_rate_hz) > 0:
        raise ConfigError(f"control_rate_hz={cfg.control_rate_hz} must be > 0")
    if int(cfg.seed) < 0:
        raise ConfigError(f"seed={cfg.seed} must be >= 0")
    if not float(cfg.trial.max_duration_s) > 0:
        raise ConfigError(f"trial.max_duration_s={cfg.trial.max_duration_s} must be > 0")


def run_trial(cfg: DictConfig, run_dir: Optional[Path] = None, *,
              echo: Callable[[str], None] = print) -> TrialResult:
    """Run the trial ``cfg`` describes and record it in ``run_dir`` (default: a new folder
    under ``cfg.results_dir``). Ctrl-C/SIGTERM stop it safely with status ``aborted``."""
    from .provenance import base_provenance
    from .results import TrialRecorder

    validate_config(cfg)
    trial_cls = load_trial(cfg.trial.name)
    backend_cls = load_backend(cfg.backend.name)
    robot = robot_params(cfg.robot)
    kin = WireKinematics(robot)
    cal = resolve_calibration(cfg, backend_cls, robot, echo=echo) \
        if trial_cls.needs_calibration else None

    if run_dir is None:
        run_dir = Path(cfg.results_dir) / trial_dirname(cfg.trial.name, cfg.seed)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    trial_id = run_dir.name
    resolved_yaml = OmegaConf.to_yaml(cfg, resolve=True)
    prov = base_provenance(
        trial_id=trial_id, trial=cfg.trial.name, backend=cfg.backend.name, seed=int(cfg.seed),
        series_id=cfg.series_id, calibration_id=cal.calibration_id if cal else None,
        robot_instance=instance_key(backend_cls, robot))
    base = {"trial_id": trial_id, "trial": cfg.trial.name, "backend": cfg.backend.name,
            "seed": int(cfg.seed), "series_id": cfg.series_id,
            "calibration_id": cal.calibration_id if cal else None}

    t_wall0 = time.monotonic()
    rng = np.random.default_rng(int(cfg.seed))
    outcome: TrialOutcome
    interrupted = False
    partial = False  # the trial did not return its own outcome: summarise what was logged
    crash: Optional[BaseException] = None
    try:  # a backend that cannot be built from this config is a config error, not a trial
        backend = backend_cls(cfg.backend, robot, control_rate_hz=cfg.control_rate_hz, rng=rng)
        backend.connect()
    except (ValueError, TypeError) as e:
        raise ConfigError(f"backend {cfg.backend.name!r} cannot be built from this config: "
                          f"{e}") from e
    with backend as be, _sigterm_as_interrupt():
        prov["backend_info"] = be.describe()
        with TrialRecorder(run_dir, prov, resolved_yaml) as rec:
            duration_s = float("nan")
            ctx = TrialContext(cfg=cfg, robot=robot, kin=kin, backend=be, recorder=rec,
                               rng=rng, run_dir=run_dir, calibration=cal, log=log,
                               echo=echo, max_duration_s=float(cfg.trial.max_duration_s))
            trial = trial_cls(cfg.trial, ctx)
            try:
                be.enable()
                outcome = trial.run()
            except KeyboardInterrupt:
                interrupted = partial = True
                outcome = TrialOutcome("aborted", "interrupted by the operator (Ctrl-C/SIGTERM)")
            except TrialTimeout as e:
                partial = True
                outcome = TrialOutcome("aborted", str(e))
            except BackendFault as e:
                partial = True
                outcome = TrialOutcome("fault", str(e))
            except ConfigError as e:  # the user's setting, found mid-trial: stop, say it
                crash, partial = e, True
                outcome = TrialOutcome("aborted", f"configuration: {e}")
            except Exception as e:  # a bug: go limp, keep the data, record it, re-raise
                crash, partial = e, True
                outcome = TrialOutcome("fault", f"internal error: {type(e).__name__}: {e}")
            finally:
                if partial and be.enabled:
                    try:
                        trial.on_stop()
                    except BaseException as e:  # noqa: BLE001 - never delay going limp
                        log.warning("trial stop hook failed: %s", e)
                limp_error = _limp(be)  # limp first, then bookkeeping
                try:
                    duration_s = float(be.read().t_s)
                except Exception:  # noqa: BLE001 - a dead bus must not lose the record
                    duration_s = float("nan")
            if limp_error:
                outcome.status_reason += f"; disabling the drives failed: {limp_error}"
                if outcome.status == "completed":
                    outcome.status = "fault"
            summary = {**base, "status": outcome.status,
                       "status_reason": outcome.status_reason,
                       "hop_count": None, "commanded_cog_height_m": None,
                       "takeoff_cog_height_m": None, "apex_cog_height_m": None,
                       "cog_jump_height_m": None, "duration_s": duration_s,
                       "wall_time_s": time.monotonic() - t_wall0}
            events = outcome.events
            if partial:  # the metrics and events of what was done (e.g. the hops so far)
                fields, partial_events = _summarize_partial(trial_cls, rec, run_dir, prov)
                summary.update(fields)
                if events is None:
                    events = partial_events
            summary.update(outcome.summary)
            if events is not None:
                rec.write_events(events)
            rec.finish(summary)
    if crash is not None:
        raise crash
    if interrupted:
        echo(f"aborted: {outcome.status_reason}; data kept in {run_dir}")
    return TrialResult(run_dir, summary, interrupted, outcome.refused)


def _limp(be: Any) -> str:
    """Disable the drives; never raises (the record must still be written). Returns the
    error text if disabling failed."""
    try:
        be.disable()
    except Exception as e:  # noqa: BLE001
        log.error("disabling the drives failed: %s", e)
        return f"{type(e).__name__}: {e}"
    return ""


def trial_summarizer(trial_cls: type) -> Callable[..., Any]:
    """The trial's metrics from a (partial) time series: its ``summarize_events`` (fields
    and events) where it has one, else its ``summarize`` (fields only)."""
    both = getattr(trial_cls, "summarize_events", None)
    return both if callable(both) else trial_cls.summarize


def _summarize_partial(trial_cls: type, rec: Any, run_dir: Path,
                       prov: dict[str, Any]) -> tuple[dict[str, Any], Any]:
    """The trial's metrics and events (or None) from what was logged (a stopped trial
    keeps its hops so far); both from one detection, so they agree."""
    from .results import read_timeseries
    from .results.readers import call_summarizer

    try:
        rec.flush()
        ts = read_timeseries(run_dir)  # our own live folder: the flushed rows, read-only
        if not len(ts):
            return {}, None
        out, events = call_summarizer(trial_summarizer(trial_cls), ts, prov)
    except Exception as e:  # noqa: BLE001 - metrics are a bonus; the record is not
        log.warning("could not summarise the partial time series: %s", e)
        return {}, None
    out.pop("status", None)
    out.pop("status_reason", None)
    return out, events
