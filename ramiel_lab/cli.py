"""``ramiel-lab``: the command line. A thin layer over :mod:`ramiel_lab.runner`."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, NoReturn, Optional

import click

from . import __version__
from .errors import RamielError

USAGE_ERROR = 2


def one_line(msg: str) -> str:
    return "; ".join(part.strip() for part in str(msg).splitlines() if part.strip())


def _fail(msg: str, code: int = USAGE_ERROR) -> NoReturn:
    click.echo(f"ramiel-lab: error: {one_line(msg)}", err=True)
    sys.exit(code)


# --------------------------------------------------------------------------- config errors


def describe_config_error(exc: BaseException) -> str:
    """One line for a Hydra/OmegaConf composition error: the bad key and valid choices."""
    from hydra.errors import MissingConfigException, OverrideParseException
    from omegaconf.errors import (ConfigAttributeError, ConfigKeyError, OmegaConfBaseException,
                                  ValidationError)

    chain = []
    e: Optional[BaseException] = exc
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


def _validate(argv: list[str], *, check_results: bool = True) -> Any:
    """Compose the first job of ``argv`` before Hydra runs, so that a config error is
    one line and exit 2 instead of Hydra's multi-line report."""
    from hydra._internal.utils import get_args_parser
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from .runner import compose_config, validate_config

    args = get_args_parser().parse_args(argv)
    try:
        parsed = OverridesParser.create().parse_overrides(args.overrides)
    except Exception as e:  # noqa: BLE001 - Hydra's parser raises several types
        _fail(describe_config_error(e))
    first, group_sweeps = [], []
    for o in parsed:
        if o.get_key_element().lstrip("+~").startswith("hydra"):
            continue
        if o.is_sweep_override():
            if not args.multirun:
                _fail(f"{o.input_line!r} is a sweep; add -m to run a series")
            values = list(o.sweep_string_iterator())
            first.append(f"{o.get_key_element()}={values[0]}")
            if "." not in o.get_key_element():  # a group choice: every option must exist
                group_sweeps.append((len(first) - 1, o.get_key_element(), values[1:]))
        else:
            first.append(o.input_line)
    try:
        cfg = compose_config(first)
        validate_config(cfg)
        for i, key, values in group_sweeps:
            for v in values:
                validate_config(compose_config([*first[:i], f"{key}={v}", *first[i + 1:]]))
    except RamielError as e:
        _fail(str(e), e.exit_code)
    except Exception as e:  # noqa: BLE001
        _fail(describe_config_error(e))
    if not check_results:
        return cfg
    results = Path(str(cfg.results_dir))
    try:
        results.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        _fail(f"results_dir={str(results)!r} cannot be created: {e.strerror or e}")
    if not os.access(results, os.W_OK):
        _fail(f"results_dir={str(results)!r} is not writable")
    return cfg


# --------------------------------------------------------------------------- commands


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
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
      ramiel-lab run trial=calibration --cfg job      # print the composed config
      ramiel-lab run --help                           # Hydra's help: groups, options
    """
    argv = list(hydra_args)
    if not any(a in ("--shell-completion", "-sc") for a in argv):
        inspect_only = any(a in ("--help", "-h", "--hydra-help", "--cfg", "-c", "--info", "-i")
                           for a in argv)
        _validate([a for a in argv if a not in ("--help", "-h", "--hydra-help")],
                  check_results=not inspect_only)
    from .hydra_app import hydra_main

    sys.argv = ["ramiel-lab run", *argv]
    hydra_main()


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


@cli.group()
def model() -> None:
    """The robot model (MuJoCo)."""


@model.command("export")
@click.argument("path", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("overrides", nargs=-1)
def model_export(path: Path, overrides: tuple[str, ...]) -> None:
    """Write the compiled scene (robot + floor) as MJCF to PATH.

    OVERRIDES are Hydra overrides of the robot, e.g. robot.leg.mass_kg=0.6.
    Open the file with MuJoCo's own tools: python -m mujoco.viewer --mjcf=PATH
    """
    from .registry import load_backend
    from .robot import robot_params

    cfg = _validate(list(overrides), check_results=False)
    backend_cls = load_backend(cfg.backend.name)
    export = getattr(backend_cls, "export_model", None)
    if export is None:
        _fail(f"backend {cfg.backend.name!r} has no model to export")
    xml = export(cfg.backend, robot_params(cfg.robot))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(xml)
    except OSError as e:
        _fail(f"cannot write {path}: {e.strerror or e}")
    click.echo(f"wrote {path} ({len(xml)} bytes)")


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
    from .results import read_provenance
    from .results import recover as _recover
    from .runner import trial_summarizer

    failed = 0
    for d in run_dirs:  # one bad folder must not keep the others from being recovered
        summarize = None
        try:  # the trial's own metrics (hop counts, heights) and events for what was recorded
            summarize = trial_summarizer(load_trial(str(read_provenance(d)["trial"])))
        except Exception:  # noqa: BLE001 - recovery must work even if the plugin is gone
            pass
        try:
            report = _recover(d, summarize=summarize)
        except RamielError as e:
            failed += 1
            click.echo(f"ramiel-lab: error: {d}: {e}", err=True)
            continue
        click.echo(f"{d}: {report}")
    if failed:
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
        _fail(str(e), e.exit_code)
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
    try:
        cli(standalone_mode=True)
    except RamielError as e:
        _fail(str(e), e.exit_code)


if __name__ == "__main__":  # pragma: no cover
    main()
