"""What ``ramiel-lab stats`` and ``ramiel-lab plot`` do; the click commands in
:mod:`ramiel_lab.cli` only parse options and call these.

Both return the exit code: 0 with what could be read, 2 when nothing could (or the request
was bad). Warnings are one line each on ``err`` (stderr); the report goes to ``out``
(stdout) or ``--out FILE``. Neither writes into a trial folder it reads, except that
``plot`` puts its PNGs in ``RUN/plots/`` when no ``--out`` is given.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

from ramiel_lab.errors import describe_os_error, writable_dir_problem

from .collect import Collection, collect
from .statistics import BootstrapSettings
from .tables import StatsInputError, build_report, render

__all__ = ["ERROR", "WARN", "plot_command", "stats_command"]

WARN = "ramiel-lab: warning: "
ERROR = "ramiel-lab: error: "
USAGE_ERROR = 2


def _err_printer(err: TextIO | None) -> Callable[[str], None]:
    stream = err if err is not None else sys.stderr

    def echo(line: str) -> None:
        print(line, file=stream, flush=True)

    return echo


def _inside(path: Path, folders: Sequence[Path]) -> Path | None:
    p = path.resolve()
    for f in folders:
        fr = f.resolve()
        if p == fr or fr in p.parents:
            return f
    return None


def stats_command(paths: Sequence[str], *, by: Sequence[str] = (), threshold: int = 5,
                  compare: tuple[str, str] | None = None, fmt: str = "markdown",
                  out_file: Path | None = None, plots_dir: Path | None = None,
                  settings: BootstrapSettings | None = None,
                  out: TextIO | None = None, err: TextIO | None = None) -> int:
    """``ramiel-lab stats``: read, tabulate, print (or write ``out_file``), plot."""
    echo_err = _err_printer(err)
    stdout = out if out is not None else sys.stdout
    settings = settings or BootstrapSettings()
    if compare and paths:
        raise StatsInputError("give trial/series paths or --compare A B, not both")
    if not compare and not paths:
        raise StatsInputError("no PATH given (trial folders, series folders or globs)")
    sides: list[tuple[str, Collection]]
    if compare:
        sides = [("A", collect([compare[0]])), ("B", collect([compare[1]]))]
    else:
        sides = [("", collect(list(paths)))]
    for _, c in sides:
        for w in c.warnings:
            echo_err(WARN + w)
    read_dirs = [r.path for _, c in sides for r in c.records]
    for target, what in ((out_file, "--out"), (plots_dir, "--plots")):
        if target is not None and (inside := _inside(target, read_dirs)) is not None:
            raise StatsInputError(f"{what} {target} is inside the trial folder {inside}: "
                                  "stats never writes to the folders it reads")
    # before any statistic is computed: a folder that cannot be written is one line
    if plots_dir is not None and (problem := writable_dir_problem(plots_dir)):
        raise StatsInputError(f"--plots {plots_dir} cannot be written: {problem}")
    if out_file is not None:
        if out_file.is_dir():
            raise StatsInputError(f"--out {out_file} is a folder, not a file")
        if problem := writable_dir_problem(out_file.parent):
            raise StatsInputError(f"--out {out_file} cannot be written: {problem}")
    empty = [(name, c) for name, c in sides if not c.summarised]
    if empty:
        if any(c.records for _, c in sides):  # show the killed folders, then fail
            report = build_report(sides[0][1], by=by, threshold=threshold, settings=settings,
                                  compare_with=sides[1][1] if compare else None)
            _write_report(render(report, fmt), out_file, stdout, echo_err)
        problems = []
        for name, c in empty:
            where = f"--compare {name} ({', '.join(c.patterns)})" if name else \
                ", ".join(c.patterns)
            killed = len(c.not_summarised)
            extra = (f" ({killed} trial folder(s) without a summary: `ramiel-lab recover "
                     "FOLDER` first)" if killed else "")
            problems.append(f"no trial summary could be read from {where}{extra}")
        echo_err(ERROR + "; ".join(problems))
        return USAGE_ERROR

    report = build_report(sides[0][1], by=by, threshold=threshold, settings=settings,
                          compare_with=sides[1][1] if compare else None)
    _write_report(render(report, fmt), out_file, stdout, echo_err)
    if plots_dir is not None:
        from .plots import plot_series

        records = [r for _, c in sides for r in c.summarised]
        try:
            written, warns = plot_series(records, report, plots_dir)
        except OSError as e:  # e.g. the disk filled up meanwhile
            raise StatsInputError(f"cannot write --plots {plots_dir}: "
                                  f"{describe_os_error(plots_dir, e)}") from None
        for w in warns:
            echo_err(WARN + w)
        for p in written:
            echo_err(f"wrote {p}")
    return 0


def _write_report(text: str, out_file: Path | None, stdout: TextIO,
                  echo_err: Callable[[str], None]) -> None:
    """The report to ``out_file`` (``--out``) or to stdout."""
    if out_file is None:
        stdout.write(text)
        stdout.flush()
        return
    try:
        out_file.parent.mkdir(parents=True, exist_ok=True)
        out_file.write_text(text, encoding="utf-8")
    except OSError as e:
        raise StatsInputError(f"cannot write --out {out_file}: "
                              f"{describe_os_error(out_file, e)}") from None
    echo_err(f"wrote {out_file}")


def plot_command(runs: Sequence[Path], *, out_dir: Path | None = None,
                 out: TextIO | None = None, err: TextIO | None = None) -> int:
    """``ramiel-lab plot RUN…``: PNGs of each trial in ``RUN/plots/`` (or ``out_dir``,
    one sub-folder per run when several are given)."""
    from .plots import plot_run

    echo_err = _err_printer(err)
    stdout = out if out is not None else sys.stdout
    ok = 0
    for run in runs:
        target = (out_dir if len(runs) == 1 else out_dir / run.name) if out_dir else None
        try:
            written, warns = plot_run(run, target)
        except (FileNotFoundError, ValueError) as e:
            msg = str(e)  # most messages name the run already
            echo_err(f"{ERROR}{msg if msg.startswith(str(run)) else f'{run}: {msg}'}")
            continue
        except OSError as e:  # the plots folder cannot be written
            where = target if target is not None else run / "plots"
            echo_err(f"{ERROR}{run}: cannot write the plots to {where}: "
                     f"{describe_os_error(where, e)}")
            continue
        for w in warns:
            echo_err(WARN + w)
        for p in written:
            print(f"wrote {p}", file=stdout)
        ok += 1
    return 0 if ok else USAGE_ERROR
