"""The Hydra application behind ``ramiel-lab run`` (single runs and ``-m`` series)."""

from __future__ import annotations

import logging
import shutil
import signal
import sys
from pathlib import Path
from typing import Any

import click
import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, open_dict

from .errors import (
    INTERRUPTED,
    Interrupted,
    RamielError,
    SkipEchoed,
    exit_interrupted,
    fail,
    note_interrupted,
    was_interrupted,
)
from .registry import register_all_configs, register_configs
from .runner import TRIAL_RECORD_FILES, describe_result, register_resolvers, run_trial

# the schemas go into Hydra's ConfigStore when a session (or Hydra's own main) is set up:
# all of them, or for a single run only the chosen plugins' (HydraSession's ``choices``)
register_resolvers()

#: what Hydra writes into a job's folder before the job runs
HYDRA_FILES = (".hydra/config.yaml", ".hydra/hydra.yaml", ".hydra/overrides.yaml")


def print_result(result) -> None:
    for line in describe_result(result):
        click.echo(line)


def quiet_echoed_console_logs() -> None:
    """Warnings the runner prints for the operator are also logged (for the run's log
    file); keep Hydra's console handler from printing them a second time."""
    for h in logging.getLogger().handlers:
        if isinstance(h, logging.StreamHandler) and not isinstance(h, logging.FileHandler) \
                and not any(isinstance(f, SkipEchoed) for f in h.filters):
            h.addFilter(SkipEchoed())


def remove_unrecorded_job_dir(run_dir: Path, *, multirun: bool) -> None:
    """A job that stopped before its trial's recorder started leaves only what Hydra put
    there (``.hydra/``, the job's log file): remove that, and the folder if it is then
    empty (and a series folder left with only ``multirun.yaml``). A folder that holds a
    trial record is never touched."""
    if not run_dir.is_dir() or any((run_dir / n).exists() for n in TRIAL_RECORD_FILES):
        return
    root = logging.getLogger()
    for h in list(root.handlers):  # Hydra's file handler writes the job's log in run_dir
        if isinstance(h, logging.FileHandler) and Path(h.baseFilename).parent == run_dir:
            h.close()
            root.removeHandler(h)
            Path(h.baseFilename).unlink(missing_ok=True)
    for name in HYDRA_FILES:
        (run_dir / name).unlink(missing_ok=True)
    for d in (run_dir / ".hydra", run_dir):
        try:
            d.rmdir()  # only if empty: anything else in there stays
        except OSError:
            return
    if multirun:
        series = run_dir.parent
        if sorted(p.name for p in series.iterdir()) == ["multirun.yaml"]:
            shutil.rmtree(series, ignore_errors=True)


_held_stops: list[int] = []
_saved_handlers: dict[int, Any] = {}


def hold_stops_until_the_job_starts() -> None:
    """Ctrl-C / SIGTERM while Hydra sets a job up (it creates the job's folder and writes
    ``.hydra/`` before calling :func:`hydra_main`) would leave that litter behind: hold
    them until the job function runs, which then cleans up and exits 130. Main thread."""
    def hold(signum: int, frame: Any) -> None:
        _held_stops.append(signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            _saved_handlers[sig] = signal.signal(sig, hold)


def release_held_stops() -> bool:
    """Restore the stop handlers; whether a stop came while they were held."""
    for sig, handler in _saved_handlers.items():
        signal.signal(sig, handler)
    _saved_handlers.clear()
    return bool(_held_stops)


def _series_job(cfg: DictConfig, run_dir: Path, series_dir: Path, job_num: int) -> dict:
    """One job of a series (any launcher, any process): never raises, never exits — one
    trial's error or stop must not end the others' (joblib would abort them all); its
    outcome goes to the series folder, where the CLI counts it (ramiel_lab.series)."""
    from .series import run_job

    if cfg.series_id is None:
        with open_dict(cfg):
            cfg.series_id = series_dir.name
    out = run_job(cfg, run_dir, series_dir=series_dir, job_num=job_num)
    if not out.get("recorded"):
        remove_unrecorded_job_dir(run_dir, multirun=True)
    return out


def run_hydra_job(cfg: DictConfig) -> dict | None:
    """The task function: one trial (single run), or one job of a series."""
    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    multirun = hc.mode == RunMode.MULTIRUN
    held = release_held_stops() if not multirun else False
    # a stop held while Hydra set the job up, or one that library code swallowed during
    # start-up (noted by the handler): either way nothing runs (a series handles its own)
    if not multirun and (held or was_interrupted()):
        remove_unrecorded_job_dir(run_dir, multirun=multirun)
        note_interrupted()
        exit_interrupted("interrupted (Ctrl-C/SIGTERM) before the trial started; nothing "
                         "was recorded for it")
    quiet_echoed_console_logs()
    if multirun:
        return _series_job(cfg, run_dir, Path(hc.sweep.dir), int(hc.job.num))
    try:
        result = run_trial(cfg, run_dir, echo=click.echo)
    except (Interrupted, KeyboardInterrupt) as e:
        remove_unrecorded_job_dir(run_dir, multirun=multirun)
        exit_interrupted(e if isinstance(e, Interrupted) else
                         "interrupted (Ctrl-C/SIGTERM) before the trial started; nothing "
                         "was recorded for it")
    except RamielError as e:
        remove_unrecorded_job_dir(run_dir, multirun=multirun)
        fail(e, e.exit_code)
    except BaseException:  # a bug: keep any record, drop Hydra's litter, show the traceback
        remove_unrecorded_job_dir(run_dir, multirun=multirun)
        raise
    print_result(result)
    if result.interrupted:  # Ctrl-C also ends a series
        sys.exit(INTERRUPTED)
    if result.refused:
        sys.exit(2)
    return None


#: where ``ramiel-lab run`` finds its configs (``-cp`` replaces it, ``-cd`` adds a folder)
CONFIG_PATH = "pkg://ramiel_lab_conf"
CONFIG_NAME = "config"

#: Hydra's own entry point, for what only shows (``--cfg``, ``--help``, ``--info``, shell
#: completion); runs and series go through :class:`HydraSession` (composed once)
_hydra_main = hydra.main(config_path=CONFIG_PATH, config_name=CONFIG_NAME,
                         version_base="1.3")(run_hydra_job)


def hydra_main() -> Any:
    register_all_configs()  # its help lists every plugin's options
    return _hydra_main()


class HydraSession:
    """Hydra set up exactly as ``@hydra.main`` sets it up for ``ramiel-lab run``'s flags
    (``-cp/--config-path``, ``-cn/--config-name``, ``-cd/--config-dir``), so that the CLI's
    pre-check composes what the run will run, and the run reuses that composition instead
    of composing again (Hydra's own ``main`` composes twice: once for the mode, once for
    the run; each composition costs ~0.3 s). Mirrors ``hydra._internal.utils._run_hydra``
    and ``Hydra.run`` of hydra-core 1.3 (pinned <1.4 in pyproject.toml).

    ``choices``: the trial and backend the run uses (config group -> name) if the caller
    knows them: only those plugins' schemas are stored (the others are not imported);
    a composition that fails with them stores every plugin's and composes again, so
    that the result, or the error, is what it would be with all of them."""

    def __init__(self, args: Any, choices: dict[str, str] | None = None) -> None:
        import os

        from hydra._internal.hydra import Hydra
        from hydra._internal.utils import (
            create_automatic_config_search_path,
            detect_calling_file_or_module_from_task_function,
            detect_task_name,
            validate_config_path,
        )
        from hydra.core.config_search_path import SearchPathQuery
        from hydra.core.global_hydra import GlobalHydra
        from hydra.errors import SearchPathException

        self.partial = choices is not None
        register_configs(choices)
        self.config_name: str = args.config_name or CONFIG_NAME
        config_path = args.config_path if args.config_path is not None else CONFIG_PATH
        calling_file, calling_module = \
            detect_calling_file_or_module_from_task_function(run_hydra_job)
        validate_config_path(config_path)
        search_path = create_automatic_config_search_path(calling_file, calling_module,
                                                          config_path)
        if args.config_dir is not None:
            config_dir = os.path.abspath(args.config_dir)
            if not os.path.isdir(config_dir):
                raise SearchPathException(
                    f"--config-dir {args.config_dir!r}: no such folder ({config_dir})")
            search_path.prepend(provider="command-line", path=f"file://{config_dir}",
                                anchor=SearchPathQuery(provider="schema"))
        GlobalHydra.instance().clear()  # (a library caller's initialize_config_module)
        self.hydra = Hydra.create_main_hydra2(task_name=detect_task_name(
            calling_file, calling_module), config_search_path=search_path)

    def compose(self, overrides: list[str], *, multirun: bool) -> DictConfig:
        """The whole config (with its ``hydra`` node) for these overrides."""
        def compose() -> DictConfig:
            return self.hydra.compose_config(
                config_name=self.config_name, overrides=_with_mode(overrides, multirun),
                run_mode=RunMode.MULTIRUN if multirun else RunMode.RUN,
                with_log_configuration=False)

        try:
            return compose()
        except Exception as e:
            # a stop that library code wrapped (e.g. a KeyboardInterrupt raised while a
            # plugin's schema class is created becomes a RuntimeError) is not a reason to
            # compose again: that would swallow it and run the trial
            if not self.partial or was_interrupted(e):
                raise
        self.store_all()
        return compose()

    def store_all(self) -> None:
        """Every plugin's schemas in the ConfigStore (e.g. before a series' jobs compose)."""
        self.partial = False
        register_all_configs()

    def run(self, cfg: DictConfig) -> None:
        """Run one trial with the config :meth:`compose` made (``multirun=False``)."""
        from hydra._internal.callbacks import Callbacks
        from hydra.core.utils import configure_log, run_job
        from hydra.types import HydraContext

        configure_log(cfg.hydra.hydra_logging, cfg.hydra.verbose)
        callbacks = Callbacks(cfg)
        callbacks.on_run_start(config=cfg, config_name=self.config_name)
        ret = run_job(hydra_context=HydraContext(config_loader=self.hydra.config_loader,
                                                 callbacks=callbacks),
                      task_function=run_hydra_job, config=cfg, job_dir_key="hydra.run.dir",
                      job_subdir_key=None, configure_logging=True)
        callbacks.on_run_end(config=cfg, config_name=self.config_name, job_return=ret)
        _ = ret.return_value  # re-raises the job's exception

    def multirun(self, overrides: list[str]) -> None:
        """Run the series these overrides sweep (Hydra's sweeper and launcher)."""
        self.store_all()
        self.hydra.multirun(config_name=self.config_name, task_function=run_hydra_job,
                            overrides=_with_mode(overrides, True))

    def close(self) -> None:
        from hydra.core.global_hydra import GlobalHydra

        GlobalHydra.instance().clear()


def _with_mode(overrides: list[str], multirun: bool) -> list[str]:
    """``hydra.mode``, as Hydra's main adds it (the job tells a series by it)."""
    if any(o.lstrip("+~").startswith("hydra.mode=") for o in overrides):
        return list(overrides)
    return [*overrides, f"hydra.mode={'MULTIRUN' if multirun else 'RUN'}"]
