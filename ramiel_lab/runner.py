"""Run one trial: composed config → backend plugin → trial plugin → result folder.

This is the library entry point; the CLI (and Hydra's multirun) is a thin layer on it.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf, open_dict

from . import calibration as calib
from .backend import Backend, instance_key
from .errors import (
    BackendFault,
    CalibrationError,
    ConfigError,
    Interrupted,
    describe_os_error,
    note_interrupted,
    raise_keyboard_interrupt,
    stops_deferred,
    warn,
    was_interrupted,
    writable_dir_problem,
)
from .kinematics import WireKinematics
from .registry import load_backend, load_trial
from .robot import robot_params
from .trial import Trial, TrialContext, TrialOutcome, TrialTimeout
from .validation import validate_config

log = logging.getLogger("ramiel_lab")
# a library: say nothing unless the application configures logging (``ramiel-lab run``
# does, through Hydra); what the operator must see goes through ``echo``
log.addHandler(logging.NullHandler())

#: ``status_reason`` of a trial the operator stopped (status ``aborted``); a resumed
#: series runs such a trial again
INTERRUPTED_REASON = "interrupted by the operator (Ctrl-C/SIGTERM)"

#: what a trial folder holds once its recorder has started (Hydra's ``.hydra/`` and log
#: file are not a record)
TRIAL_RECORD_FILES = ("provenance.json", "summary.parquet", "timeseries.parquet",
                      "timeseries.parts", "events.parquet")


@dataclass
class TrialResult:
    run_dir: Path
    summary: dict[str, Any]
    interrupted: bool = False  # Ctrl-C / SIGTERM (status aborted)
    refused: bool = False  # the trial refused its request before moving (usage error)

    @property
    def status(self) -> str:
        return self.summary["status"]


def describe_result(result: TrialResult) -> list[str]:
    """The lines ``ramiel-lab run`` prints for a finished trial: status, hops, best jump,
    times; then where its folder is."""
    s = result.summary
    parts = [f"status={s['status']}"]
    if s.get("status_reason"):
        parts.append(f"({s['status_reason']})")
    if s.get("hop_count") is not None:
        parts.append(f"hops={s['hop_count']}")
    if s.get("cog_jump_height_m") is not None:
        parts.append(f"best CoG jump={s['cog_jump_height_m']:.3f} m")
    parts.append(f"trial time {s['duration_s']:.2f} s, wall {s['wall_time_s']:.1f} s")
    return [f"{s['trial']} on {s['backend']}: " + " ".join(parts), f"results: {result.run_dir}"]


def trial_dirname(trial: str, seed: Any, now: _dt.datetime | None = None) -> str:
    """Folder name (= trial id) of one trial: sortable time, trial, seed."""
    now = now or _dt.datetime.now()
    return f"{now:%Y%m%d-%H%M%S-%f}-{trial}-s{seed}"


def series_dirname(trial: str, now: _dt.datetime | None = None) -> str:
    """Folder name (= series id) of a new series: sortable time to the microsecond, the
    trial, and a random suffix, so that two series started at the same instant (two
    terminals, two cluster jobs) still get two folders. The CLI also creates the folder
    exclusively (:func:`ramiel_lab.series.create_series_dir`)."""
    import secrets

    now = now or _dt.datetime.now()
    return f"series-{now:%Y%m%d-%H%M%S-%f}-{trial}-{secrets.token_hex(3)}"


#: environment variable through which ``ramiel-lab run -m`` hands the series folder it
#: created (or resumes) to Hydra (``hydra.sweep.dir``), whatever characters it holds
SERIES_DIR_ENV = "RAMIEL_LAB_SERIES_DIR"


def series_dir(results_dir: str, trial: str) -> str:
    """``hydra.sweep.dir``: the folder ``ramiel-lab run -m`` prepared (see
    :data:`SERIES_DIR_ENV`), else a new name under ``results_dir``."""
    import os

    return os.environ.get(SERIES_DIR_ENV) or f"{results_dir}/{series_dirname(trial)}"


def register_resolvers() -> None:
    if not OmegaConf.has_resolver("ramiel_trial_dirname"):
        OmegaConf.register_new_resolver("ramiel_trial_dirname", trial_dirname, use_cache=True)
        OmegaConf.register_new_resolver("ramiel_series_dirname", series_dirname, use_cache=True)
        OmegaConf.register_new_resolver("ramiel_series_dir", series_dir, use_cache=True)


def compose_config(overrides: Sequence[str] = (), *,
                   return_hydra_config: bool = False) -> DictConfig:
    """Compose the config as ``ramiel-lab run`` would (for tests and scripts)."""
    from hydra import compose, initialize_config_module

    from .registry import register_all_configs

    register_all_configs()
    register_resolvers()
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():  # inside `ramiel-lab run` (hydra.main)
        return compose("config", overrides=list(overrides),
                       return_hydra_config=return_hydra_config)
    with initialize_config_module("ramiel_lab_conf", version_base="1.3"):
        return compose("config", overrides=list(overrides),
                       return_hydra_config=return_hydra_config)


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM stops a trial the same safe way as Ctrl-C, for library callers that left
    it at its default (which would kill the process mid-record). A handler the caller
    installed stays: the CLI's raises already, and a series job's also notes the signal,
    which decides whether the whole series stops (replacing it made a SIGTERM to a
    series that runs its jobs in the CLI's process stop only the running trial)."""
    old = None
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        try:
            old = signal.signal(signal.SIGTERM, raise_keyboard_interrupt)
        except ValueError:  # not in the main thread
            pass
    if old is None:
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


#: ``cfg.plant`` as a PlantConfig, by the JSON of its values: OmegaConf's merge with the
#: structured schema costs ~17 ms, and a run needs it four times (the instance key of the
#: pre-check's and the run's calibration look-up and of the provenance, the backend)
_plants: dict[str, Any] = {}


def _plant_of(cfg: DictConfig) -> Any:
    """``cfg.plant`` converted once per process (None without one). Read only: the
    backend gets :func:`_plant_copy`."""
    from .schemas import plant_config

    node = cfg.get("plant")
    if node is None:
        return None
    key = json.dumps(OmegaConf.to_container(node, resolve=True), sort_keys=True,
                     default=repr)
    if key not in _plants:
        _plants[key] = plant_config(node)
    return _plants[key]


def _plant_copy(cfg: DictConfig) -> Any:
    import copy

    return copy.deepcopy(_plant_of(cfg))


def find_calibration(cfg: DictConfig, backend_cls: type[Backend], robot: Any, *,
                     echo: Callable[[str], None] = print) -> calib.Calibration | None:
    """The calibration record ``cfg.calibration`` names, checked against the robot; None
    if ``latest`` is asked for and this simulated instance has none yet (the caller
    calibrates first). Runs nothing. Raises :class:`CalibrationError` for a missing,
    malformed or mismatched record, and on hardware when there is none."""
    results_dir = Path(cfg.results_dir)
    key = instance_key(backend_cls, robot, _plant_of(cfg))
    kin = WireKinematics(robot)
    if cfg.calibration != "latest":
        cal = calib.Calibration.from_file(Path(cfg.calibration))
        cal.check_robot(kin, where=f"calibration={cfg.calibration}")
        if cal.instance_key != key:
            warn(f"calibration {cal.calibration_id} was made for {cal.instance_key}, "
                 f"not {key}; expect large wire-length residuals", echo=echo, logger=log)
        return cal
    latest = calib.find_latest(results_dir, key)
    if latest is not None:
        latest.check_robot(kin, where=f"the latest for {key}")
        return latest
    if not _auto_calibrates(backend_cls, cfg.backend):
        raise CalibrationError(
            f"no calibration for {key} under {results_dir}/calibrations: mount the jig and run "
            f"`ramiel-lab run trial=calibration backend={backend_cls.name}` first")
    return None


def _auto_calibrates(backend_cls: Any, backend_cfg: Any) -> bool:
    """Whether ``run`` may calibrate this backend's robot itself (a simulation, or an
    emulator of the hardware: :meth:`Backend.auto_calibrates`)."""
    auto = getattr(backend_cls, "auto_calibrates", None)
    return bool(auto(backend_cfg)) if auto is not None else bool(backend_cls.is_simulation)


def resolve_calibration(cfg: DictConfig, backend_cls: type[Backend], robot: Any, *,
                        echo: Callable[[str], None]) -> calib.Calibration:
    """:func:`find_calibration`; in simulation, without one, run the jig routine first."""
    cal = find_calibration(cfg, backend_cls, robot, echo=echo)
    if cal is not None:
        return cal
    key = instance_key(backend_cls, robot, _plant_of(cfg))
    results_dir = Path(cfg.results_dir)
    # parallel trials of a series: one calibrates, the others wait and use its record
    with calib.instance_lock(results_dir, key, on_wait=lambda: echo(
            f"robot instance {key} is being calibrated by another trial: waiting for it")):
        cal = find_calibration(cfg, backend_cls, robot, echo=echo)
        if cal is not None:
            echo(f"using calibration {cal.calibration_id} of robot instance {key}, made "
                 "meanwhile by another trial")
            return cal
        return _calibrate(cfg, key, echo=echo)


def _calibrate(cfg: DictConfig, key: str, *, echo: Callable[[str], None]) -> calib.Calibration:
    """Run the jig routine for robot instance ``key`` (no record yet) and return it."""
    echo(f"no calibration for robot instance {key}: running the jig routine first")
    result = run_trial(cfg_with_trial(cfg, "calibration"), None, echo=echo)
    if result.interrupted and result.status == "completed":  # stopped while it finished
        raise Interrupted(f"interrupted (Ctrl-C/SIGTERM) right after the automatic "
                          f"calibration (stored, see {result.run_dir}); the trial did not "
                          "start")
    if result.interrupted:
        raise Interrupted(f"interrupted during the automatic calibration; data kept in "
                          f"{result.run_dir}")
    if result.status != "completed":
        raise CalibrationError(f"automatic calibration failed ({result.summary['status_reason']}); "
                               f"see {result.run_dir}")
    cal = calib.find_latest(Path(cfg.results_dir), key)
    assert cal is not None
    return cal


#: top-level keys of a trial's config that belong to that run, not to the robot it runs
#: on: :func:`cfg_with_trial` does not carry them into another trial
RUN_ONLY_KEYS = ("trial", "series_id", "viewer", "calibration")


def cfg_with_trial(cfg: DictConfig, trial: str) -> DictConfig:
    """``cfg`` with another trial: every group and key of the trial's own composed config
    (robot, plant, backend, controller, estimator, control rate, seed, results root, and
    any group added later) but :data:`RUN_ONLY_KEYS`, which take the new trial's
    defaults. The automatic calibration runs through it, so it calibrates the very plant
    being simulated.

    Only the trial *choice* goes through an override; every value is set on the config
    object, so a value that would need quoting in an override (``results_dir`` with
    ``=``, ``,``, quotes or non-ASCII) is carried over unchanged."""
    sub = compose_config([f"trial={trial}"])
    with open_dict(sub):
        for key in cfg:
            if key not in RUN_ONLY_KEYS:
                sub[key] = cfg[key]
    return sub


def holds_trial(run_dir: Path) -> list[str]:
    """The trial-record files already in ``run_dir`` (empty: not a trial folder)."""
    run_dir = Path(run_dir)
    return [n for n in TRIAL_RECORD_FILES if (run_dir / n).exists()]


def check_writable_dir(d: Path, what: str) -> None:
    """Raise ConfigError unless folder ``d`` can be created and written."""
    problem = writable_dir_problem(d)
    if problem:
        raise ConfigError(f"{what}={str(d)!r} cannot be written: {problem}")


def preflight(cfg: DictConfig, *, run_dir: Path | None = None,
              echo: Callable[[str], None] = print) -> calib.Calibration | None:
    """Everything that can be checked before anything is written or moves: the config's
    ranges, the results folder, the calibration (record checked against the robot, or
    room to store the automatic one), and that ``run_dir`` is no trial folder yet.
    Returns the calibration the trial will use if it exists already."""
    trial_cls = load_trial(cfg.trial.name)
    backend_cls = load_backend(cfg.backend.name)
    _validate_once(cfg, trial_cls, backend_cls)
    if run_dir is not None:
        run_dir = Path(run_dir)
        if run_dir.exists() and not run_dir.is_dir():
            raise ConfigError(f"trial folder {str(run_dir)!r} is a file")
        held = holds_trial(run_dir)
        if held:
            raise ConfigError(f"{run_dir} already holds a trial ({', '.join(held)}); refusing "
                              "to reuse a trial folder: choose a new one")
    results_dir = Path(cfg.results_dir)
    check_writable_dir(results_dir, "results_dir")
    cal = None
    if trial_cls.needs_calibration:
        cal = find_calibration(cfg, backend_cls, robot_params(cfg.robot), echo=echo)
    if trial_cls.writes_calibration or (trial_cls.needs_calibration and cal is None):
        calib.check_writable(results_dir)
    return cal


#: the configs (as JSON of their values) :func:`validate_config` passed in this process:
#: ``ramiel-lab run`` checks the config before Hydra starts and the trial gets the same
#: one; checking it again costs ~0.15 s (the backend compiles its model to check it)
_validated: set[str] = set()


def _validate_once(cfg: DictConfig, trial_cls: Any, backend_cls: Any) -> None:
    # the same values are the same check: ~2 ms (OmegaConf.to_yaml, pure-Python YAML: ~30)
    key = json.dumps(OmegaConf.to_container(cfg), default=repr)
    if key not in _validated:
        validate_config(cfg, trial_cls=trial_cls, backend_cls=backend_cls)
        _validated.add(key)


def _sigterm_wrapped(fn: Callable[..., Any]) -> Callable[..., Any]:
    import functools

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with _sigterm_as_interrupt():
            return fn(*args, **kwargs)
    return wrapper


@_sigterm_wrapped
def run_trial(cfg: DictConfig, run_dir: Path | None = None, *,
              echo: Callable[[str], None] = print) -> TrialResult:
    """Run the trial ``cfg`` describes and record it in ``run_dir`` (default: a new folder
    under ``cfg.results_dir``). Ctrl-C/SIGTERM stop it safely with status ``aborted``.

    Before anything is written or moves, :func:`preflight` checks the whole config, the
    folders and the calibration (ConfigError, one line). The trial folder is created when
    the recorder starts, after the backend is up: a stop before that raises
    :class:`Interrupted` and leaves no folder for this trial."""
    from .provenance import base_provenance
    from .results import DiskFullError, TrialRecorder

    trial_cls = load_trial(cfg.trial.name)
    backend_cls = load_backend(cfg.backend.name)
    backend = None
    try:
        cal = preflight(cfg, run_dir=run_dir, echo=echo)
        robot = robot_params(cfg.robot)
        kin = WireKinematics(robot)
        if trial_cls.needs_calibration and cal is None:
            cal = resolve_calibration(cfg, backend_cls, robot, echo=echo)

        if run_dir is None:
            run_dir = Path(cfg.results_dir) / trial_dirname(cfg.trial.name, cfg.seed)
        run_dir = Path(run_dir)
        trial_id = run_dir.name
        resolved_yaml = OmegaConf.to_yaml(cfg, resolve=True)
        prov = base_provenance(
            trial_id=trial_id, trial=cfg.trial.name, backend=cfg.backend.name,
            seed=int(cfg.seed), series_id=cfg.series_id,
            calibration_id=cal.calibration_id if cal else None,
            robot_instance=instance_key(backend_cls, robot, _plant_of(cfg)))
        base = {"trial_id": trial_id, "trial": cfg.trial.name, "backend": cfg.backend.name,
                "seed": int(cfg.seed), "series_id": cfg.series_id,
                "calibration_id": cal.calibration_id if cal else None}
        rng = np.random.default_rng(int(cfg.seed))
        try:  # a backend that cannot be built from this config is a config error
            backend = backend_cls(cfg.backend, robot, control_rate_hz=cfg.control_rate_hz,
                                  rng=rng, plant=_plant_copy(cfg))
            backend.connect()
        except (ValueError, TypeError) as e:
            raise ConfigError(f"backend {cfg.backend.name!r} cannot be built from this "
                              f"config: {e}") from e
        prov["backend_info"] = backend.describe()
        try:  # the recorder creates the trial folder; a stop meanwhile waits for it
            with stops_deferred() as stop_at_start:
                rec_cm = TrialRecorder(run_dir, prov, resolved_yaml)
        except OSError as e:
            raise ConfigError(f"cannot record the trial in {run_dir}: "
                              f"{describe_os_error(run_dir, e)}") from None
    except KeyboardInterrupt:
        if backend is not None:
            _shutdown(backend)
        raise Interrupted("interrupted (Ctrl-C/SIGTERM) before the trial started; nothing "
                          "was recorded for it") from None
    except BaseException as e:
        if backend is not None:
            _shutdown(backend)
        if isinstance(e, Exception) and not isinstance(e, Interrupted) and \
                was_interrupted(e):  # a stop that library code wrapped (e.g. mid-import)
            raise Interrupted("interrupted (Ctrl-C/SIGTERM) before the trial started; "
                              "nothing was recorded for it") from None
        raise

    t_wall0 = time.monotonic()
    outcome: TrialOutcome
    interrupted = False
    partial = False  # the trial did not return its own outcome: summarise what was logged
    crash: BaseException | None = None
    trial = None
    late: list[int] = []  # stops that came while the trial was finishing
    with ExitStack() as stops, backend as be:  # (stops: closed last, see finally)
        with rec_cm as rec:
            duration_s = float("nan")
            try:  # from here every stop leaves a complete record
                if stop_at_start:  # came while the folder was being made: record that
                    raise KeyboardInterrupt(f"signal {stop_at_start[0]}")
                ctx = TrialContext(cfg=cfg, robot=robot, kin=kin, backend=be, recorder=rec,
                                   rng=rng, run_dir=run_dir, calibration=cal, log=log,
                                   echo=echo, max_duration_s=float(cfg.trial.max_duration_s))
                trial = trial_cls(cfg.trial, ctx)
                attach = getattr(be, "attach_trial", None)  # (Backend's hook; not on fakes)
                if attach is not None:
                    attach(run_dir, cal)
                be.enable()
                outcome = trial.run()
            except KeyboardInterrupt:
                interrupted = partial = True
                outcome = TrialOutcome("aborted", INTERRUPTED_REASON)
            except TrialTimeout as e:
                partial = True
                outcome = TrialOutcome("aborted", str(e))
            except BackendFault as e:
                partial = True
                outcome = TrialOutcome("fault", str(e))
            except DiskFullError as e:  # stop: nothing more can be recorded; the
                # recorder keeps the rows that did not fit and counts them at finish
                crash, partial = e, True
                outcome = TrialOutcome("fault", "recording stopped: the disk is full")
            except ConfigError as e:  # the user's setting, found mid-trial: stop, say it
                crash, partial = e, True
                outcome = TrialOutcome("aborted", f"configuration: {e}")
            except Exception as e:  # noqa: BLE001 - a bug: go limp, keep the data, record it, re-raise
                crash, partial = e, True
                outcome = TrialOutcome("fault", f"internal error: {type(e).__name__}: {e}")
            finally:  # from here a stop waits: limp, stop tick and record come first
                try:
                    late = stops.enter_context(stops_deferred())
                except KeyboardInterrupt:  # a stop in the instant between the trial's end
                    # and the deferral: it waits like one that came a moment later (it used
                    # to escape here and leave the folder without its summary)
                    late = stops.enter_context(stops_deferred())
                    late.append(int(signal.SIGINT))
                if partial and be.enabled and trial is not None:
                    ctx.stopping = True  # the stop tick is applied and logged, not re-raised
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
            summary.update(_backend_summary(be))
            if events is not None:
                rec.write_events(events)
            rec.finish(summary)
    if late:  # the record is complete (as the trial ended); the stop still ends the run
        note_interrupted()
    if crash is not None:
        raise crash
    if interrupted:
        echo(f"aborted: {outcome.status_reason}; data kept in {run_dir}")
    elif late or outcome.stopped:
        interrupted = True
        echo(f"stopped (Ctrl-C/SIGTERM) while the trial was finishing: its record was "
             f"completed first (status {outcome.status}); data in {run_dir}")
    return TrialResult(run_dir, summary, interrupted, outcome.refused)


def _shutdown(be: Any) -> None:
    """Release a backend whose trial never started; never raises."""
    try:
        be.shutdown()
    except BaseException as e:  # noqa: BLE001 - already on an error path
        log.error("shutting the backend down failed: %s", e)


def _backend_summary(be: Any) -> dict[str, Any]:
    """The backend's own summary columns (loop timing, ...); never raises."""
    fields = getattr(be, "summary_fields", None)
    if fields is None:
        return {}
    try:
        return dict(fields())
    except Exception as e:  # noqa: BLE001 - a bonus column must not lose the record
        log.warning("backend summary fields failed: %s", e)
        return {}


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
    return both if callable(both) else trial_cls.summarize  # type: ignore[attr-defined]


def _summarize_partial(trial_cls: type, rec: Any, run_dir: Path,
                       prov: dict[str, Any]) -> tuple[dict[str, Any], Any]:
    """The trial's metrics and events (or None) from what was logged (a stopped trial
    keeps its hops so far); both from one detection, so they agree."""
    from .results import DiskFullError, read_timeseries
    from .results.readers import call_summarizer, read_timeseries_columns

    summarize = trial_summarizer(trial_cls)
    if getattr(summarize, "__func__", None) is getattr(Trial.summarize, "__func__", None):
        return {}, None  # the base's: no fields (nothing to read; no pandas, issue 15)
    try:
        with contextlib.suppress(DiskFullError):  # the rows on disk are summarised
            rec.flush()
        # our own live folder: the flushed rows, read-only; as numpy columns for a trial
        # that summarises those (the hop trials: a run imports no pandas, issue 15)
        ts: Any
        if getattr(trial_cls, "summarizes_columns", False):
            ts = read_timeseries_columns(run_dir)
            if not ts or not len(next(iter(ts.values()))):
                return {}, None
        else:
            ts = read_timeseries(run_dir)
            if not len(ts):
                return {}, None
        out, events = call_summarizer(summarize, ts, prov)
    except Exception as e:  # noqa: BLE001 - metrics are a bonus; the record is not
        log.warning("could not summarise the partial time series: %s", e)
        return {}, None
    out.pop("status", None)
    out.pop("status_reason", None)
    return out, events
