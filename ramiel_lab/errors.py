"""One exception tree for the whole lab (modelled on python-can's ``CanError``).

``RamielError``
├── ``ConfigError``        bad user input: config key, value, override, file  → exit 2
│   └── ``CalibrationError``  missing, malformed or mismatched calibration
├── ``PluginError``        a backend/trial plugin cannot be found or loaded    → exit 2
├── ``Interrupted``        Ctrl-C outside a trial loop                          → exit 130
└── ``BackendError``       anything the robot (or simulator) side reports
    ├── ``BackendStateError``  lifecycle misuse (command before enable, ...)
    └── ``BackendFault``       hardware/simulation fault: the robot was made limp
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Iterator
from typing import Any, NoReturn


class RamielError(Exception):
    """Base class of every error ramiel-lab raises on purpose."""

    exit_code: int = 1


class ConfigError(RamielError):
    """The user's configuration, override or input file is wrong."""

    exit_code = 2


class CalibrationError(ConfigError):
    """A calibration record is missing, malformed or does not fit the robot."""


class Interrupted(RamielError):
    """The operator stopped the run (Ctrl-C / SIGTERM) outside a trial's own loop."""

    exit_code = 130


class PluginError(RamielError):
    """A plugin could not be found or loaded."""

    exit_code = 2


class BackendError(RamielError):
    """Raised by backends."""


class BackendStateError(BackendError):
    """A backend method was called in the wrong lifecycle state."""


class BackendFault(BackendError):
    """The robot or simulator reported a fault; the drives have been disabled."""


# --------------------------------------------------------------------------- user-facing exits
# Shared by the CLI (``ramiel_lab.cli``) and the Hydra app (``ramiel_lab.hydra_app``): the
# one place that decides how a user mistake or a stop looks on the terminal.

USAGE_ERROR = 2  #: exit code of a usage / configuration error
INTERRUPTED = 130  #: exit code of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT)


def one_line(msg: object) -> str:
    """``msg`` as one line: its non-blank lines joined with "; "."""
    return "; ".join(part.strip() for part in str(msg).splitlines() if part.strip())


def fail(msg: object, code: int = USAGE_ERROR) -> NoReturn:
    """Print ``ramiel-lab: error: <msg>`` (one line) on stderr and exit with ``code``.
    After a Ctrl-C/SIGTERM the stop wins: library code may have turned the
    KeyboardInterrupt into the error being reported (see :func:`was_interrupted`)."""
    import sys

    if _interrupted:
        exit_interrupted()

    sys.stdout.flush()
    sys.stderr.write(f"ramiel-lab: error: {one_line(msg)}\n")
    sys.stderr.flush()
    raise SystemExit(code)


def exit_interrupted(msg: object = "interrupted (Ctrl-C/SIGTERM)") -> NoReturn:
    """Print ``ramiel-lab: <msg>`` (one line) on stderr and exit 130."""
    import sys

    sys.stdout.flush()
    sys.stderr.write(f"ramiel-lab: {one_line(msg)}\n")
    sys.stderr.flush()
    raise SystemExit(INTERRUPTED)


_interrupted = False  # set by the handler below: a stop was asked for in this process


#: inside :func:`interrupts_deferred`: depth, and the signal that came meanwhile
_deferring = 0
_pending_signal: int | None = None


def raise_keyboard_interrupt(signum: int, frame: object) -> None:
    """Signal handler: note the stop (:func:`was_interrupted`), raise KeyboardInterrupt
    (at the end of an :func:`interrupts_deferred` block if one is running)."""
    global _interrupted, _pending_signal
    _interrupted = True
    if _deferring:
        _pending_signal = signum
        return
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """A Ctrl-C/SIGTERM that arrives inside the block is raised when it ends, not in the
    middle: for a write that a KeyboardInterrupt would leave half done (a BLF container's
    header without its data makes the whole frame log unreadable). Only for our own
    handler (:func:`install_sigterm_handler`); Python's default one raises at once."""
    global _deferring, _pending_signal
    _deferring += 1
    try:
        yield
    finally:
        _deferring -= 1
    if not _deferring and _pending_signal is not None:
        signum, _pending_signal = _pending_signal, None
        raise KeyboardInterrupt(f"signal {signum}")


def note_interrupted() -> None:
    """Record that the operator stopped this process (a stop handled elsewhere, e.g.
    one that waited until a record was complete): :func:`was_interrupted` is then True."""
    global _interrupted
    _interrupted = True


def reset_interrupted() -> None:
    """Forget an earlier stop: a worker process that runs several trials of a series
    starts each one as a fresh process would (the series decides whether it runs)."""
    global _interrupted
    _interrupted = False


def install_sigterm_handler() -> bool:
    """Make SIGTERM raise :class:`KeyboardInterrupt` (a ``kill`` stops a run the same safe
    way as Ctrl-C), and note every such stop (and Ctrl-C's) for :func:`was_interrupted`.
    A SIGINT the parent ignores (a background job) stays ignored. Only from the main
    thread; returns whether the handlers were installed."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return False
    signal.signal(signal.SIGTERM, raise_keyboard_interrupt)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, raise_keyboard_interrupt)
    return True


def was_interrupted(exc: BaseException | None = None) -> bool:
    """Whether a Ctrl-C/SIGTERM stopped this process, or ``exc`` stems from one. Library
    code sometimes turns the KeyboardInterrupt into another exception (Python wraps one
    raised while a class is created in a RuntimeError; Hydra reports any exception of a
    job), so a stop must be recognised by its cause, not only by its type."""
    seen: list[BaseException] = []
    e = exc
    while e is not None and not any(e is x for x in seen):
        if isinstance(e, (KeyboardInterrupt, Interrupted)):
            return True
        seen.append(e)
        e = e.__cause__ or e.__context__
    return _interrupted


def describe_os_error(path: os.PathLike[str] | str, exc: OSError) -> str:
    """Why ``path`` cannot be created or written, in words. Names the path component that
    is a regular file, where the OS only says "File exists" or "Not a directory"."""
    from pathlib import Path

    p = Path(path)
    for part in [*reversed(p.parents), p]:
        if part.exists() and not part.is_dir() and (part != p or isinstance(
                exc, (FileExistsError, NotADirectoryError))):
            return f"{str(part)!r} is a file, not a folder"
    reason = exc.strerror or str(exc)
    name = getattr(exc, "filename", None)
    return f"{reason}: {name}" if name and str(name) != str(p) else reason


def writable_dir_problem(d: os.PathLike[str] | str) -> str | None:
    """Why no file could be written in folder ``d`` (which need not exist yet), in words;
    None if one can. Writes (and removes) a probe file in ``d``, or in its nearest
    existing ancestor if ``d`` does not exist yet: creates no folder. A probe, not
    ``os.access``: permission bits do not stop root, an immutable or read-only-mounted
    folder does."""
    from pathlib import Path

    d = Path(d)
    here = d
    while not here.exists() and here != here.parent:
        here = here.parent
    for part in [*reversed(d.parents), d]:  # a file where a folder must be
        if part.exists() and not part.is_dir():
            return f"{str(part)!r} is a file, not a folder"
    probe = here / f".ramiel-write-probe-{os.getpid()}"
    try:
        with open(probe, "w"):
            pass
        probe.unlink()
    except OSError as e:
        where = "in it" if here == d else f"in {str(here)!r}"
        return f"no new file can be created {where} ({e.strerror or e})"
    return None


# --------------------------------------------------------------------------- warnings

#: set on a log record whose text was also printed for the operator (see :func:`warn`)
ECHOED = "ramiel_echoed"


def warn(msg: str, *, echo: Callable[[str], Any] = print,
         logger: logging.Logger | None = None) -> None:
    """Tell the operator once (``warning: <msg>`` through ``echo``) and keep it in the
    log (the run's log file). The log record is marked :data:`ECHOED`, so a console log
    handler with :class:`SkipEchoed` does not print it a second time."""
    (logger or logging.getLogger("ramiel_lab")).warning(msg, extra={ECHOED: True})
    echo(f"warning: {msg}")


class SkipEchoed(logging.Filter):
    """For console handlers: drop records that :func:`warn` already printed."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not getattr(record, ECHOED, False)


@contextlib.contextmanager
def stops_deferred() -> Iterator[list[int]]:
    """Ctrl-C / SIGTERM wait until the block is done: going limp, the stop tick and
    writing the record are never cut short by a stop. Yields the signals that came
    (the caller acts on them after the block). Main thread only; elsewhere a no-op."""
    import signal

    came: list[int] = []

    def note(signum: int, frame: Any) -> None:
        came.append(signum)

    old = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(sig) is not signal.SIG_IGN:
                old[sig] = signal.signal(sig, note)
    except ValueError:  # not the main thread
        pass
    try:
        yield came
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
