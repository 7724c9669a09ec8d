"""``ramiel-lab``: the command line. A thin layer over :mod:`ramiel_lab.runner`."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click

from . import __version__
from .errors import (
    INTERRUPTED,
    USAGE_ERROR,
    ConfigError,
    Interrupted,
    RamielError,
    describe_os_error,
    exit_interrupted,
    fail,
    install_sigterm_handler,
    was_interrupted,
)

# --------------------------------------------------------------------------- config errors


def describe_config_error(exc: BaseException) -> str:
    """One line for a Hydra/OmegaConf composition error: the bad key and valid choices."""
    from hydra.errors import MissingConfigException, OverrideParseException
    from omegaconf.errors import (
        ConfigAttributeError,
        ConfigKeyError,
        OmegaConfBaseException,
        ValidationError,
    )

    chain = []
    e: BaseException | None = exc
    while e is not None and e not in chain:
        chain.append(e)
        e = e.__cause__ or e.__context__
    for e in chain:
        if isinstance(e, MissingConfigException) and e.missing_cfg_file:
            group, _, name = str(e.missing_cfg_file).rpartition("/")
            opts = ", ".join(o for o in (e.options or []) if not o.startswith("base_"))
            if group:
                return f"unknown {group} {name!r}; valid choices: {opts or 'none'}"
            return f"config {name!r} not found"
    for e in chain:
        if isinstance(e, (ConfigKeyError, ConfigAttributeError)) and getattr(e, "full_key", None):
            valid = _valid_keys(e)
            hint = f" (valid keys: {', '.join(valid)})" if valid else ""
            return f"unknown config key {e.full_key!r}{hint}"
    for e in chain:
        if isinstance(e, ValidationError) and getattr(e, "full_key", None):
            first = str(e.msg if hasattr(e, "msg") else e).splitlines()[0]
            return f"bad value for {e.full_key!r}: {first}"
    for e in chain:
        if isinstance(e, OverrideParseException):
            return f"cannot parse override {e.override!r}: {str(e.message).splitlines()[0]}"
    for e in chain:
        if isinstance(e, OmegaConfBaseException) and getattr(e, "full_key", None):
            return f"{e.full_key}: {str(e).splitlines()[0]}"
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return "; ".join(lines[:2]) if lines else type(exc).__name__


def _valid_keys(e: Any) -> list[str]:
    import dataclasses

    t = getattr(e, "object_type", None)
    if t is not None and dataclasses.is_dataclass(t):
        return [f.name for f in dataclasses.fields(t)]
    return []


@dataclass
class _RunArgs:
    """``ramiel-lab run``'s arguments, parsed as Hydra parses them."""

    args: Any  # Hydra's argparse namespace (overrides, multirun, cfg, ...)
    first: list[str]  # the task overrides of the first job (each sweep at its first value)
    sweeps: list[tuple[int, str, list[str]]]  # (index in first, key, the other values)
    hydra_keys: list[str]  # keys of the hydra.* / hydra/... overrides
    task: list[str]  # the task overrides as given (sweeps unexpanded)
    hydra: list[str]  # the hydra overrides as given
    task_keys: list[str]  # keys of the task overrides


def _parse_run_args(argv: list[str]) -> _RunArgs:
    """Parse like Hydra; a bad flag or override is one line and exit 2."""
    from hydra._internal.utils import get_args_parser
    from hydra.core.override_parser.overrides_parser import OverridesParser

    arg_parser = get_args_parser()
    # one line, not argparse's usage text
    arg_parser.error = lambda msg: fail(  # type: ignore[method-assign,assignment]
        f"{msg} ({'flags go before the overrides; ' if 'unrecognized' in msg else ''}"
        "see `ramiel-lab run --help`)")
    args = arg_parser.parse_args(argv)
    try:
        parsed = OverridesParser.create().parse_overrides(args.overrides)
    except Exception as e:  # noqa: BLE001 - Hydra's parser raises several types
        fail(describe_config_error(e))
    out = _RunArgs(args, [], [], [], [], [], [])
    for o in parsed:
        key = o.get_key_element()
        if key.lstrip("+~").startswith("hydra"):
            out.hydra_keys.append(key.lstrip("+~"))
            out.hydra.append(str(o.input_line))
            continue
        out.task.append(str(o.input_line))
        out.task_keys.append(key.lstrip("+~"))
        if o.is_sweep_override():
            if not args.multirun:
                fail(f"{o.input_line!r} is a sweep; add -m to run a series")
            values = list(o.sweep_string_iterator())
            if not values:
                fail(f"{o.input_line!r} is an empty sweep: it makes no trial")
            out.first.append(f"{key}={values[0]}")
            out.sweeps.append((len(out.first) - 1, key, values[1:]))
        else:
            out.first.append(str(o.input_line))
    return out


_PLUGIN_GROUPS = ("trial", "backend")


def _chosen_plugins(run_args: _RunArgs) -> dict[str, str] | None:
    """The trial and backend a single run composes (the primary config's defaults, then
    ``trial=``/``backend=`` overrides), so that only their plugins are imported; None
    (every plugin) for a series, another primary config (``-cp/-cn/-cd``) or any other
    form of override of those groups."""
    a = run_args.args
    if a.multirun or a.config_name or a.config_path is not None or a.config_dir is not None:
        return None
    try:
        from importlib import resources

        import yaml

        text = resources.files("ramiel_lab_conf").joinpath("config.yaml").read_text()
        defaults = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
        chosen = {k: v for d in defaults["defaults"] if isinstance(d, dict)
                  for k, v in d.items() if k in _PLUGIN_GROUPS and isinstance(v, str)}
    except Exception:  # noqa: BLE001 - no shortcut: every plugin
        return None
    for o in run_args.first:
        key, _, value = o.partition("=")
        head = key.lstrip("+~").replace("@", ".").replace("/", ".").split(".")[0]
        if key in _PLUGIN_GROUPS and value.replace("_", "").replace("-", "").isalnum():
            chosen[key] = value
        elif head in _PLUGIN_GROUPS and not (key == head or key.startswith(head + ".")):
            return None
        elif key in _PLUGIN_GROUPS:
            return None
    return chosen if set(chosen) == set(_PLUGIN_GROUPS) else None


@dataclass
class _Composed:
    """What the CLI's pre-check composed, for the run to reuse (one composition)."""

    session: Any  # ramiel_lab.hydra_app.HydraSession (close it before Hydra's own main)
    full: Any  # the first job's config with its hydra node
    cfg: Any  # the same without it: what the trial gets
    run_args: _RunArgs


#: keys the CLI sets itself: ``series_id`` is the series folder's name (``run -m``)
_NOT_SETTABLE = {"series_id": "series_id is set by a series (run -m) to its folder's name; "
                               "it cannot be given (a single run has none)"}


def _validate(argv: list[str], *, check_results: bool = True,
              check_ranges: bool = True) -> _Composed:
    """Compose every job of ``argv`` before Hydra runs and check it, so that a config
    error is one line and exit 2 instead of Hydra's multi-line report, and so that
    nothing (not even Hydra's ``.hydra/`` folder or a series folder) is written for a run
    that cannot start. Composes with Hydra set up as the run will be (the same search
    path: ``-cp``, ``-cn``, ``-cd``); the run reuses this composition.

    ``check_results``: also the run's environment (:func:`ramiel_lab.runner.preflight`:
    results folder, calibration record or room for one), the launcher of a series, and
    that Hydra's output folder is not an existing trial or series folder.
    ``check_ranges=False`` (``--cfg``, ``--help``, ``--info``: nothing runs) only
    composes, so a bad value can be inspected."""
    import copy

    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import DictConfig, OmegaConf

    from .hydra_app import HydraSession
    from .runner import preflight, validate_config

    run_args = _parse_run_args(argv)
    args, first, sweeps = run_args.args, run_args.first, run_args.sweeps
    multirun = bool(args.multirun)
    parser = OverridesParser.create()
    session: Any = None
    try:
        session = HydraSession(args, _chosen_plugins(run_args))
        full = session.compose(first + run_args.hydra, multirun=multirun)
        cfg = _task_config(full)
        out = _Composed(session, full, cfg, run_args)
        if not check_ranges:
            return out
        for key in run_args.task_keys:
            if key in _NOT_SETTABLE:
                raise ConfigError(_NOT_SETTABLE[key])
        if multirun:
            check_launcher(full.hydra)
        if check_results:
            preflight(cfg, echo=lambda _msg: None)  # its warnings come again in the run
        else:
            validate_config(cfg)
        for i, key, values in sweeps:  # every value of every swept key, one at a time
            node = OmegaConf.select(cfg, key.lstrip("+~"), default=None)
            group = key[:1] in "+~" or "/" in key or isinstance(node, DictConfig)
            for v in values:
                if group:  # a group choice (or an addition): compose that job
                    job = _task_config(session.compose(
                        [*first[:i], f"{key}={v}", *first[i + 1:], *run_args.hydra],
                        multirun=multirun))
                else:  # a value: set it on a copy of the first job
                    job = copy.deepcopy(cfg)
                    OmegaConf.update(job, key, parser.parse_override(f"{key}={v}").value(),
                                     merge=False)
                validate_config(job)
        if check_results and run_args.hydra_keys:
            _check_output_dir(full.hydra, multirun=multirun)
    except RamielError as e:
        _close(session)
        fail(str(e), e.exit_code)
    except Exception as e:  # noqa: BLE001
        _close(session)
        fail(describe_config_error(e))
    return out


def _close(session: Any) -> None:
    """Clear the Hydra state a refused run set up (a caller in this process may compose
    again: tests, notebooks)."""
    if session is not None:
        session.close()


def _task_config(full: Any) -> Any:
    """The config without its ``hydra`` node, as Hydra hands it to the job."""
    import copy

    from omegaconf import open_dict, read_write

    cfg = copy.deepcopy(full)
    with read_write(cfg), open_dict(cfg):
        del cfg["hydra"]
    return cfg


def check_launcher(hydra_cfg: Any) -> None:
    """What the chosen launcher needs, checked before the series folder is made (the
    launcher plugins only find out when they start the first job): joblib a worker count
    other than 0, SLURM its ``srun`` and ``sbatch`` on PATH. Raises ConfigError."""
    import shutil

    target = str(hydra_cfg.launcher.get("_target_", ""))
    choice = str(hydra_cfg.runtime.choices.get("hydra/launcher", "") or "")
    if target.endswith("JoblibLauncher"):
        n_jobs = hydra_cfg.launcher.get("n_jobs")
        if n_jobs is not None and int(n_jobs) == 0:
            raise ConfigError("hydra.launcher.n_jobs=0: the number of parallel workers must "
                              "be at least 1 (or -1: one per core)")
    elif target.endswith("SlurmLauncher"):
        missing = [t for t in ("srun", "sbatch") if shutil.which(t) is None]
        if missing:
            raise ConfigError(f"hydra/launcher={choice or 'slurm'} needs SLURM's "
                              f"{' and '.join(missing)} on PATH (not found): run the series "
                              "on the cluster's login node, or choose "
                              "hydra/launcher=joblib or submitit_local")


def _pop_resume(argv: list[str]) -> tuple[str | None, list[str]]:
    """``resume=VALUE`` (a series option, not a config key) out of the arguments.
    ``resume=false`` is no resume."""
    resume = None
    rest = []
    for a in argv:
        if a.startswith("resume="):
            v = a.split("=", 1)[1].strip().strip("'\"")
            if not v:
                fail("resume= needs a value: true (the latest series with these overrides) "
                     "or a series folder")
            resume = None if v.lower() in ("false", "no", "0") else v
        else:
            rest.append(a)
    return resume, rest


def _prepare_series(composed: _Composed, argv: list[str], resume: str | None) -> Any:
    """Create (or find, to resume) the series folder and write its series.json, before
    Hydra starts: the folder and its id are the CLI's, unique even for two series started
    in the same second. One line and exit 2 for a bad resume."""
    from .series import SeriesRun

    cfg, ra = composed.cfg, composed.run_args
    sweep_dir = None
    if "hydra.sweep.dir" in ra.hydra_keys:
        if resume is not None:
            fail("give resume=SERIES_DIR or hydra.sweep.dir, not both")
        try:
            sweep_dir = Path(str(composed.full.hydra.sweep.dir))
        except Exception as e:  # noqa: BLE001
            fail(f"hydra.sweep.dir cannot be resolved before the series starts: "
                 f"{describe_config_error(e)}")
    launcher = "joblib"
    for h in ra.hydra:
        if h.startswith("hydra/launcher="):
            launcher = h.split("=", 1)[1]
    try:
        return SeriesRun.prepare(
            results_dir=Path(cfg.results_dir), trial=str(cfg.trial.name), overrides=ra.task,
            hydra_overrides=ra.hydra, command=["ramiel-lab", "run", *argv] +
            ([f"resume={resume}"] if resume is not None else []),
            launcher=launcher, resume=resume, sweep_dir=sweep_dir, echo=click.echo)
    except RamielError as e:
        fail(str(e), e.exit_code)
    except OSError as e:
        fail(f"cannot create the series folder under {cfg.results_dir}: {e.strerror or e}")


def _check_output_dir(hydra_cfg: Any, *, multirun: bool) -> None:
    """Refuse an overridden ``hydra.run.dir`` that is an existing trial folder (Hydra would
    overwrite its ``.hydra/`` record before the trial could refuse), or an overridden
    ``hydra.sweep.dir`` that already holds a series. ``hydra_cfg``: the composed ``hydra``
    node."""
    from .runner import TRIAL_RECORD_FILES

    try:
        out = Path(str(hydra_cfg.sweep.dir if multirun else hydra_cfg.run.dir))
    except Exception:  # noqa: BLE001 - resolved by Hydra at run time (e.g. ${hydra.job...})
        return
    key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{key}={str(out)!r} is a file, not a folder")
    if not out.is_dir():
        return
    held = [n for n in (*TRIAL_RECORD_FILES, ".hydra", "multirun.yaml", "series.json")
            if (out / n).exists()]
    if held:
        what = "series" if multirun else "trial"
        raise ConfigError(f"{key}={str(out)!r} already holds a {what} ({', '.join(held)}); "
                          f"refusing to reuse a {what} folder (its records would be "
                          f"overwritten): choose a new folder or leave {key} at its default")


# --------------------------------------------------------------------------- commands


class _Group(click.Group):
    """Ctrl-C / SIGTERM anywhere in a command (start-up imports, config composition, a
    trial's start) ends it with one line and exit 130, not click's "Aborted!" and 1.
    A trial's own loop handles its stop itself (status ``aborted``, data kept)."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            exit_interrupted()
        except Interrupted as e:
            exit_interrupted(e)
        except Exception as e:
            if was_interrupted(e):  # a stop that library code wrapped (e.g. mid-import)
                exit_interrupted()
            raise


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="ramiel-lab")
def cli() -> None:
    """Run, record and compare RAMIEL experiments (simulation or the real robot).

    \b
    Quick start:
      ramiel-lab run trial=calibration          # the 0.5 N jig routine (MuJoCo)
      ramiel-lab run --help                     # config groups and every option
      ramiel-lab backends                       # installed backend plugins
    Results go to runs/<trial-id>/ (summary/events/timeseries Parquet).
    """


@cli.command(context_settings={"ignore_unknown_options": True, "allow_extra_args": True,
                               "help_option_names": []})
@click.argument("hydra_args", nargs=-1, type=click.UNPROCESSED)
def run(hydra_args: tuple[str, ...]) -> None:
    """Run one trial, or a series with -m. Arguments are Hydra overrides and flags.

    \b
    Examples:
      ramiel-lab run trial=calibration
      ramiel-lab run trial=calibration robot.instance.seed=3 results_dir=/data/runs
      ramiel-lab run -m trial=calibration robot.instance.seed='range(4)'
      ramiel-lab run -m trial=continuous_hop seed='range(16)' hydra.launcher.n_jobs=2
      ramiel-lab run -m trial=continuous_hop seed='range(16)' resume=true  # after Ctrl-C
      ramiel-lab run -m hydra/launcher=slurm trial=continuous_hop seed='range(64)'
      ramiel-lab run trial=calibration --cfg job      # print the composed config
      ramiel-lab run --help                           # Hydra's help: groups, options
    """
    argv = list(hydra_args)
    # -m takes no value: accept it anywhere (Hydra's parser wants it before the overrides)
    flags = [a for a in argv if a in ("-m", "--multirun")]
    argv = flags[:1] + [a for a in argv if a not in ("-m", "--multirun")]
    resume, argv = _pop_resume(argv)
    inspect_only = any(a in ("--help", "-h", "--hydra-help", "--cfg", "-c", "--info", "-i")
                       for a in argv)
    if inspect_only and flags:  # Hydra refuses -m beside --cfg/--info; the config is the same
        argv = argv[1:]
    if resume is not None and not flags:
        fail(f"resume={resume} resumes a series: add -m (ramiel-lab run -m ... resume=...)")
    series = None
    composed = None
    if not any(a in ("--shell-completion", "-sc") for a in argv):
        composed = _validate([a for a in argv if a not in ("--help", "-h", "--hydra-help")],
                             check_results=not inspect_only, check_ranges=not inspect_only)
        if flags and not inspect_only:
            series = _prepare_series(composed, argv, resume)
        if inspect_only:  # Hydra's own main shows it (it sets Hydra up itself)
            composed.session.close()
            composed = None
    from .hydra_app import hold_stops_until_the_job_starts, hydra_main, release_held_stops

    sys.argv = ["ramiel-lab run", *argv]
    # Hydra re-raises instead of printing its own report and exiting 1: a stop that
    # arrives while Hydra composes or sets up is then still exit 130, a config error one
    # line (most are caught above, before Hydra starts), and a bug a plain traceback
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        if composed is None:  # --cfg, --help, --info, shell completion: nothing runs
            hold_stops_until_the_job_starts()
            hydra_main()
            if release_held_stops():  # e.g. --cfg job: no job ran to act on the stop
                exit_interrupted()
        elif series is None:  # one trial, with the config the pre-check composed
            hold_stops_until_the_job_starts()
            composed.session.run(composed.full)
        else:
            # the folder goes to Hydra through the environment (any characters)
            overrides = [a for a in composed.run_args.args.overrides
                         if not a.lstrip("+").startswith("hydra.sweep.dir=")]
            with series:
                composed.session.multirun(overrides)
    except Exception as e:
        from hydra.errors import HydraException
        from omegaconf.errors import OmegaConfBaseException

        if series is not None:
            series.finish(error=e)
        if was_interrupted(e):
            exit_interrupted()
        if isinstance(e, RamielError):
            fail(str(e), e.exit_code)
        if isinstance(e, (HydraException, OmegaConfBaseException)):
            fail(describe_config_error(e))
        raise
    except BaseException as e:  # a stop outside the series' own handling (Hydra start-up)
        if series is not None:
            series.stopped = series.stopped or isinstance(e, KeyboardInterrupt)
            series.finish(error=None if series.stopped else e)
        raise
    finally:
        if composed is not None:  # Hydra's global state, for a caller in this process
            composed.session.close()
    if series is not None:
        code = series.finish()
        click.echo(series.report())
        if code == INTERRUPTED:
            exit_interrupted("series stopped (Ctrl-C/SIGTERM): the running trials were "
                             f"recorded as aborted; resume with resume={series.series_dir}")
        sys.exit(code)


@cli.command()
def backends() -> None:
    """List installed backend plugins (entry points ``ramiel_lab.backends``)."""
    from .registry import BACKEND_GROUP, TRIAL_GROUP, info, load

    for title, group in (("backends", BACKEND_GROUP), ("trials", TRIAL_GROUP)):
        click.echo(f"{title} ({group}):")
        for p in info(group):
            try:
                cls = load(group, p.name)
                doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
                state = ""
            except RamielError as e:
                doc, state = "", f"  [BROKEN: {e}]"
            click.echo(f"  {p.name:<14} {p.distribution} {p.version}  {p.target}{state}")
            if doc:
                click.echo(f"  {'':<14} {doc}")
            click.echo(f"  {'':<14} from {p.location}")


def _backend_hook(overrides: tuple[str, ...], attr: str, what: str) -> tuple[Any, Any]:
    """The composed config and the chosen backend's optional class hook ``attr`` (one line,
    exit 2, if that backend has none)."""
    from .registry import load_backend

    composed = _validate(list(overrides), check_results=False, check_ranges=False)
    composed.session.close()  # nothing more to compose: leave no Hydra state behind
    cfg = composed.cfg
    hook = getattr(load_backend(cfg.backend.name), attr, None)
    if hook is None:
        fail(f"backend {cfg.backend.name!r} has no {what}")
    return cfg, hook


@cli.command(context_settings={"ignore_unknown_options": True})
@click.argument("overrides", nargs=-1, type=click.UNPROCESSED)
def check(overrides: tuple[str, ...]) -> None:
    """Pre-flight go/no-go table of a hardware backend; exit 0 go, 1 no-go.

    \b
    Example:
      ramiel-lab check backend=wire_modules backend.interface=pcan
      ramiel-lab check backend=wire_modules backend.interface=virtual   # the emulator
    """
    cfg, preflight = _backend_hook(overrides, "preflight_check", "pre-flight check")
    try:
        go = preflight(cfg, echo=click.echo)
    except RamielError as e:
        fail(str(e), e.exit_code)
    sys.exit(0 if go else 1)


@cli.command(context_settings={"ignore_unknown_options": True})
@click.option("--duration", "duration_s", type=float, default=None,
              help="Stop after this many seconds (default: until Ctrl-C).")
@click.argument("overrides", nargs=-1, type=click.UNPROCESSED)
def emulate(duration_s: float | None, overrides: tuple[str, ...]) -> None:
    """Serve a hardware backend's emulator to another process over a python-can interface.

    \b
    A whole trial from another terminal (udp_multicast on this machine, lock-step
    on the host's ticks; calibrate once with backend.interface=virtual first):
      ramiel-lab emulate backend=wire_modules_udp
      ramiel-lab check backend=wire_modules_udp      # the go/no-go table against it
      ramiel-lab run trial=continuous_hop backend=wire_modules_udp
    backend.pacing=realtime on both: the emulator on the wall clock (check only).
    """
    cfg, serve = _backend_hook(overrides, "emulate", "emulator")
    try:
        serve(cfg, echo=click.echo, duration_s=duration_s)
    except RamielError as e:
        fail(str(e), e.exit_code)


@cli.group()
def model() -> None:
    """The robot model (MuJoCo)."""


@model.command("export")
@click.argument("path", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("overrides", nargs=-1)
def model_export(path: Path, overrides: tuple[str, ...]) -> None:
    """Write the compiled scene (robot + floor) as MJCF to PATH.

    OVERRIDES are Hydra overrides of the robot, e.g. robot.leg.mass_kg=0.6, and of the
    robot as the plant builds it (plant=lab, plant.body_mass_scale=1.1; a plant key that
    acts only while the simulation runs is refused).
    Open the file with MuJoCo's own tools: python -m mujoco.viewer --mjcf=PATH
    """
    from .registry import load_backend
    from .robot import robot_params

    problem = _path_problem(path)  # before the (slow) model build
    if problem:
        fail(f"cannot write {path}: {problem}")
    composed = _validate(list(overrides), check_results=False)
    composed.session.close()  # nothing more to compose: leave no Hydra state behind
    cfg = composed.cfg
    backend_cls = load_backend(cfg.backend.name)
    export = getattr(backend_cls, "export_model", None)
    if export is None:
        fail(f"backend {cfg.backend.name!r} has no model to export")
    # the plant's keys the exported file holds; any other plant.* override is refused
    # (the file could not honour it), not silently dropped
    held = tuple(getattr(backend_cls, "exported_plant_keys", ()))
    for key in composed.run_args.task_keys:
        if key == "plant" or key.startswith("plant."):
            sub = key.partition(".")[2].split(".")[0]
            if sub and sub not in held:
                fail(f"model export cannot honour {key}: the exported model holds the robot "
                     f"as built (plant.{', plant.'.join(held[1:]) or ' none'}); "
                     f"{key} acts while the simulation runs, not in the MJCF"
                     if held else f"model export of backend {cfg.backend.name!r} cannot "
                     f"honour {key}: its exported model holds no plant")
    try:
        if held:
            xml = export(cfg.backend, robot_params(cfg.robot), plant=cfg.get("plant"))
        else:
            xml = export(cfg.backend, robot_params(cfg.robot))
    except RamielError as e:
        fail(str(e), e.exit_code)
    except ValueError as e:  # the simulator rejects the model built from this robot config
        fail(f"backend {cfg.backend.name!r} cannot build the model from this config: {e}")
    plant_name = str(cfg.get("plant", {}).get("name", "ideal"))
    if held and plant_name != "ideal":
        click.echo(f"note: plant={plant_name}: the file holds the robot as built (masses, "
                   "inertias, anchors, rotor inertia, landing springs); its friction, rope, "
                   "tether and sensor models act at run time and are not in it", err=True)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(xml)
    except OSError as e:
        fail(f"cannot write {path}: {describe_os_error(path, e)}")
    click.echo(f"wrote {path} ({len(xml)} bytes)")


def _path_problem(path: Path) -> str | None:
    """Why no file can be written at ``path``: it is a folder, or a component of its
    folder is a file. None otherwise (creates nothing)."""
    if path.is_dir():
        return f"{str(path)!r} is a folder"
    for part in reversed(path.parents):
        if part.exists() and not part.is_dir():
            return f"{str(part)!r} is a file, not a folder"
    return None


@cli.command()
@click.argument("run_dirs", nargs=-1, required=True,
                type=click.Path(exists=True, file_okay=False, path_type=Path))
def recover(run_dirs: tuple[Path, ...]) -> None:
    """Make a killed trial's folder whole: merge flushed data into valid Parquet.

    Writes the summary (status fault, with any data that could not be recovered) and
    the events of the hops done. Reading a folder with the library never changes it;
    only this command writes.
    """
    from .registry import load_trial
    from .results import NotATrialFolderError, read_provenance
    from .results import recover as _recover
    from .runner import trial_summarizer

    failed = skipped = 0
    for d in run_dirs:  # one bad folder must not keep the others from being recovered
        summarize = None
        try:  # the trial's own metrics (hop counts, heights) and events for what was recorded
            summarize = trial_summarizer(load_trial(str(read_provenance(d)["trial"])))
        except Exception:  # noqa: BLE001 - recovery must work even if the plugin is gone
            pass
        try:
            report = _recover(d, summarize=summarize)
        except NotATrialFolderError as e:  # (branch defects) a glob also matches these
            skipped += 1
            click.echo(f"ramiel-lab: {'error' if len(run_dirs) == 1 else 'note'}: {d}: "
                       f"{e}{'' if len(run_dirs) == 1 else '; skipped'}", err=True)
            continue
        except RamielError as e:
            failed += 1
            click.echo(f"ramiel-lab: error: {d}: {e}", err=True)
            continue
        click.echo(f"{d}: {report}")
    if failed or skipped == len(run_dirs):
        sys.exit(USAGE_ERROR)


@cli.command()
@click.argument("paths", nargs=-1)
@click.option("--by", multiple=True, metavar="KEY",
              help="Group by a resolved-config key, e.g. controller.hop.k_foot_s (repeatable).")
@click.option("--threshold", type=click.IntRange(min=0), default=5, show_default=True,
              help="Report the share of trials with at least this many hops.")
@click.option("--compare", nargs=2, metavar="A B", default=None,
              help="Compare two series (paths or quoted globs) side by side.")
@click.option("--format", "fmt", type=click.Choice(["markdown", "latex", "csv", "json"]),
              default="markdown", show_default=True)
@click.option("--out", "out_file", type=click.Path(dir_okay=False, path_type=Path),
              help="Write the report to FILE instead of stdout.")
@click.option("--plots", "plots_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Also write the series plots (PNG) to DIR.")
@click.option("--resamples", type=click.IntRange(min=100), default=9999, show_default=True,
              help="Bootstrap resamples.")
@click.option("--seed", type=int, default=0, show_default=True, help="Bootstrap RNG seed.")
@click.option("--bootstrap-method", type=click.Choice(["percentile", "basic", "BCa"]),
              default="percentile", show_default=True)
def stats(paths: tuple[str, ...], by: tuple[str, ...], threshold: int,
          compare: tuple[str, str] | None, fmt: str, out_file: Path | None,
          plots_dir: Path | None, resamples: int, seed: int, bootstrap_method: str) -> None:
    """The paper's tables and series statistics for trial folders, series folders or globs.

    \b
    Examples:
      ramiel-lab stats runs/series-*                   # Markdown to the terminal
      ramiel-lab stats runs --by controller.hop.k_foot_s --format latex --out t.tex
      ramiel-lab stats --compare 'runs/series-A' 'runs/series-B'
    Never writes to the folders it reads. See docs/stats.md.
    """
    from ramiel_lab_analysis.commands import stats_command
    from ramiel_lab_analysis.statistics import BootstrapSettings

    settings = BootstrapSettings(n_resamples=resamples, seed=seed, method=bootstrap_method)
    try:
        code = stats_command(list(paths), by=by, threshold=threshold, compare=compare,
                             fmt=fmt, out_file=out_file, plots_dir=plots_dir, settings=settings)
    except RamielError as e:  # a bad request: one line, exit 2
        fail(str(e), e.exit_code)
    sys.exit(code)


@cli.command()
@click.argument("runs", nargs=-1, required=True,
                type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Write the PNGs here instead of RUN/plots/.")
def plot(runs: tuple[Path, ...], out_dir: Path | None) -> None:
    """PNGs of a trial: CoG with stance/flight shading, joints, wire tensions.

    Written to RUN/plots/ (or --out DIR); a killed trial is plotted from its parts.
    """
    from ramiel_lab_analysis.commands import plot_command

    sys.exit(plot_command(list(runs), out_dir=out_dir))


def main() -> None:
    """The ``ramiel-lab`` console script."""
    install_sigterm_handler()  # first: a kill during start-up is a clean stop too
    # MuJoCo's offscreen renderer (GLFW, ~0.1 s to import) is not used by any command (the
    # viewer is MuJoCo's own window, unaffected); the user's own setting wins
    os.environ.setdefault("MUJOCO_GL", "disable")
    try:
        rv = cli.main(standalone_mode=False)
    except click.exceptions.Abort:  # Ctrl-C outside a command (while parsing arguments)
        exit_interrupted()
    except KeyboardInterrupt:
        exit_interrupted()
    except click.UsageError as e:  # one line, with where to read more
        where = e.ctx.command_path if e.ctx is not None else "ramiel-lab"
        fail(f"{e.format_message()} (see `{where} --help`)", e.exit_code)
    except click.ClickException as e:
        e.show()
        sys.exit(e.exit_code)
    except RamielError as e:
        fail(str(e), e.exit_code)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
