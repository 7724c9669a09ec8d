"""A trial series (``ramiel-lab run -m``): its folder, ``series.json``, progress, stops and
resume — for every Hydra launcher.

Hydra runs the series: its basic sweeper expands the overrides into jobs and a launcher
plugin runs them (``joblib``: local worker processes, one per core, the default;
``submitit_local`` / ``slurm``: one process or SLURM job per trial). Around that:

* the CLI process (:class:`SeriesRun`) creates ``runs/series-<id>/`` exclusively (or finds
  the series to resume), writes ``series.json`` when the series starts and again when it
  ends, shows one progress line while it runs (a thread that watches the folder: trial
  summaries, live recorder locks, job outcomes — so it is right whatever process runs a
  job), turns Ctrl-C/SIGTERM into a stop of the whole series, and prints the series'
  hop-count table at the end;
* each job (:func:`run_job`, in whatever process the launcher gives it) runs one trial and
  never raises: a trial that raises is recorded by the runner as ``status=fault`` and the
  series goes on; an error before anything was recorded is the job's outcome. A job
  stops (its trial ends ``aborted`` with complete files) as soon as the series' stop
  marker appears — a file in the series folder, so this works for local workers and for
  SLURM jobs on other machines alike.

Files of a series folder, besides the trial folders and Hydra's ``multirun.yaml``::

    series.json              the record (atomic writes): sweep, overrides, jobs, runs,
                             start/end, state, counts by status, each job's trial
    .series.lock             flock held by the CLI process that runs (or resumes) it
    .run.json                the current run: its id, the jobs it skips (resume)
    .jobs/<run id>/<n>.json  the outcome of job n in that run
    .stop                    the series was stopped: running jobs end, others do not start
    .superseded/<run id>/    earlier attempts a resume ran again (stopped or killed trials)
    .submitit/               submitit's own job files (submitit launchers)

Signals. Local launchers start their worker processes in the terminal's process group,
so Ctrl-C reaches every worker too; a worker that is not running a trial must not die of
it (joblib would then abort the series and kill the other workers mid-record). So while
the series runs the CLI ignores and blocks SIGINT — the processes it starts inherit that —
and takes it with ``sigtimedwait`` in a watcher thread (:class:`_Stopper`); a job enables
SIGINT only while its trial runs (:func:`_job_signals`).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import signal
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import (
    ConfigError,
    Interrupted,
    RamielError,
    raise_keyboard_interrupt,
    reset_interrupted,
)

SERIES_FILE = "series.json"
RUN_FILE = ".run.json"
JOBS_DIR = ".jobs"
STOP_FILE = ".stop"
SUPERSEDED_DIR = ".superseded"
LOCK_FILE = ".series.lock"
FORMAT = "ramiel-lab series 1"
#: Hydra's per-job record of the job's overrides (how a trial folder is matched to a job)
OVERRIDES_FILE = Path(".hydra") / "overrides.yaml"

#: set by the CLI for the processes a series starts: "1" if Ctrl-C is to stop a running
#: trial (the CLI's own SIGINT was not ignored), "0" if not
SIGINT_ENV = "RAMIEL_LAB_SERIES_SIGINT"
#: the four trial statuses, then what a job can end as without one
RECORDED = ("completed", "fell", "aborted", "fault")
COUNT_KEYS = (*RECORDED, "incomplete", "error", "not_run")
#: a job's outcome when a resumed series finds its trial done already
SKIPPED = "skipped"
#: exit code of a series in which a job could not run its trial at all (error before
#: anything was recorded); trial statuses (fault, fell) are results and exit 0
JOB_ERROR_EXIT = 1


# --------------------------------------------------------------------------- small helpers


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="microseconds")


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (temp file in the same folder, fsync,
    rename): a reader sees the old or the new file, never half of one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=2, ensure_ascii=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        v = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return v if isinstance(v, dict) else None


def job_key(overrides: Sequence[str]) -> tuple[str, ...]:
    """A job's identity: its overrides, order aside."""
    return tuple(sorted(str(o) for o in overrides))


def expand_jobs(overrides: Sequence[str]) -> list[list[str]]:
    """The jobs Hydra's basic sweeper makes of these (task) overrides, in its order: each
    job's override list, exactly as Hydra records it in ``.hydra/overrides.yaml``."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(list(overrides))
    (batch,) = BasicSweeper.split_arguments(parsed, None)
    return [list(job) for job in batch]


def sweep_of(overrides: Sequence[str]) -> dict[str, list[str]]:
    """The swept keys and their values (what the series varies)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    out: dict[str, list[str]] = {}
    for o in OverridesParser.create().parse_overrides(list(overrides)):
        if o.is_sweep_override():
            out[o.get_key_element()] = [str(v) for v in o.sweep_string_iterator()]
    return out


def create_series_dir(results_dir: Path, trial: str,
                      now: _dt.datetime | None = None) -> Path:
    """A new, empty series folder under ``results_dir``, created exclusively: a name that
    exists already (another series started the same microsecond and drew the same
    suffix) is never reused."""
    from .runner import series_dirname

    results_dir = Path(results_dir)
    results_dir.mkdir(parents=True, exist_ok=True)
    for _ in range(100):
        d = results_dir / series_dirname(trial, now)
        try:
            d.mkdir()
        except FileExistsError:
            continue
        return d
    raise ConfigError(f"cannot create a new series folder in {results_dir}")  # pragma: no cover


# --------------------------------------------------------------------------- trial folders


@dataclass
class TrialFolder:
    """One trial folder of a series, as the series sees it."""

    path: Path
    key: tuple[str, ...] | None  # its job's overrides (None: not a job of Hydra's)
    status: str | None = None  # from the summary; None without one
    status_reason: str = ""
    running: bool = False
    complete: bool = False  # summary and timeseries written, nothing left over

    @property
    def done(self) -> bool:
        """Finished for good: a resumed series does not run its job again. A trial the
        operator stopped (Ctrl-C/SIGTERM) or one without a summary (killed) is not."""
        from .runner import INTERRUPTED_REASON

        return self.complete and self.status is not None and not (
            self.status == "aborted" and self.status_reason == INTERRUPTED_REASON)


def read_trial_folder(d: Path) -> TrialFolder:
    import pyarrow.parquet as pq
    import yaml

    from .results import is_incomplete, is_running
    from .results.contract import SUMMARY_FILE

    key = None
    try:
        ov = yaml.safe_load((d / OVERRIDES_FILE).read_text(encoding="utf-8"))
        if isinstance(ov, list):
            key = job_key(ov)
    except (OSError, yaml.YAMLError):
        pass
    tf = TrialFolder(d, key, running=is_running(d))
    if (d / SUMMARY_FILE).is_file():
        try:
            row = pq.read_table(d / SUMMARY_FILE, columns=["status", "status_reason"]
                                ).to_pylist()[0]
            tf.status, tf.status_reason = row["status"], row["status_reason"] or ""
        except Exception:  # noqa: BLE001 - an unreadable summary: not done, shown as such
            tf.status = None
    tf.complete = tf.status is not None and not tf.running and not is_incomplete(d)
    return tf


def trial_folders(series_dir: Path) -> list[TrialFolder]:
    """The trial folders of a series (its sub-folders but the dot-folders), oldest first
    (a trial folder's name starts with its start time)."""
    out = []
    for d in sorted(Path(series_dir).iterdir()):
        if d.is_dir() and not d.name.startswith("."):
            out.append(read_trial_folder(d))
    return out


def assign(jobs: Sequence[Sequence[str]], folders: Sequence[TrialFolder]
           ) -> list[TrialFolder | None]:
    """Each job's trial folder: a done one if there is one (earliest first), else its
    latest other attempt, else None. Jobs with the same overrides share their folders
    in order."""
    by_key: dict[tuple[str, ...], list[TrialFolder]] = {}
    for f in folders:
        if f.key is not None:
            by_key.setdefault(f.key, []).append(f)
    pools = {k: [f for f in fs if f.done] + [f for f in reversed(fs) if not f.done]
             for k, fs in by_key.items()}
    return [pools[k].pop(0) if (k := job_key(job)) in pools and pools[k] else None
            for job in jobs]


# --------------------------------------------------------------------------- resume


def _series_records(results_dir: Path) -> list[tuple[Path, dict[str, Any]]]:
    out: list[tuple[Path, dict[str, Any]]] = []
    if not Path(results_dir).is_dir():
        return out
    for d in Path(results_dir).iterdir():
        rec = _read_json(d / SERIES_FILE) if d.is_dir() else None
        if rec is not None and rec.get("format") == FORMAT:
            out.append((d, rec))
    return sorted(out, key=lambda x: (str(x[1].get("started", "")), x[0].name))


def _same_jobs(rec: dict[str, Any], jobs: Sequence[Sequence[str]]) -> bool:
    theirs = rec.get("jobs")
    return isinstance(theirs, list) and sorted(job_key(j) for j in theirs) == \
        sorted(job_key(j) for j in jobs)


def find_resume_target(results_dir: Path, arg: str, jobs: Sequence[Sequence[str]]) -> Path:
    """The series folder ``resume=ARG`` names: ``true``/``latest`` the latest series under
    ``results_dir`` with the same jobs (the same overrides); else a series folder (path,
    or a series id under ``results_dir``), whose jobs must be these. Raises ConfigError."""
    results_dir = Path(results_dir)
    shown = " ".join(" ".join(j) for j in jobs[:3]) + (" …" if len(jobs) > 3 else "")
    if arg.lower() in ("true", "latest", "yes", "1"):
        matching = [d for d, rec in _series_records(results_dir) if _same_jobs(rec, jobs)]
        if not matching:
            raise ConfigError(f"resume={arg}: no series under {results_dir} was run with these "
                              f"overrides ({len(jobs)} job(s): {shown}); start it without "
                              "resume, or give resume=SERIES_DIR")
        return matching[-1]
    d = Path(arg)
    if not (d / SERIES_FILE).exists() and (results_dir / arg / SERIES_FILE).exists():
        d = results_dir / arg
    rec = _read_json(d / SERIES_FILE)
    if rec is None or rec.get("format") != FORMAT:
        raise ConfigError(f"resume={arg}: {d} is not a series folder (no readable "
                          f"{SERIES_FILE})")
    if not _same_jobs(rec, jobs):
        theirs = " ".join(rec.get("overrides") or [])
        raise ConfigError(f"resume={arg}: series {d.name} was run with other overrides "
                          f"({theirs or 'none'}); resume it with the same ones")
    return d


# --------------------------------------------------------------------------- the CLI side


@dataclass
class SeriesRun:
    """One run of a series from the CLI process: prepared before Hydra starts, entered
    around Hydra's multirun (stops, progress), finished after it (series.json, table)."""

    series_dir: Path
    overrides: list[str]  # task overrides as given (sweeps unexpanded)
    hydra_overrides: list[str]
    jobs: list[list[str]]
    command: list[str]
    launcher: str
    resume: bool = False
    skip: list[int] = field(default_factory=list)
    superseded: list[str] = field(default_factory=list)
    run_id: str = ""
    echo: Callable[[str], None] = print
    record: dict[str, Any] = field(default_factory=dict)
    stopped: bool = False
    _lock: Any = None
    _stopper: Any = None
    _progress: Any = None
    _preexisting: set[str] = field(default_factory=set)
    _t0: float = 0.0

    @property
    def series_id(self) -> str:
        return self.series_dir.name

    @property
    def stop_file(self) -> Path:
        return self.series_dir / STOP_FILE

    @property
    def jobs_dir(self) -> Path:
        return self.series_dir / JOBS_DIR / self.run_id

    # ..................................................................... prepare

    @classmethod
    def prepare(cls, *, results_dir: Path, trial: str, overrides: list[str],
                hydra_overrides: list[str], command: list[str], launcher: str,
                resume: str | None, sweep_dir: Path | None,
                echo: Callable[[str], None] = print) -> SeriesRun:
        """Create the series folder (or find the one to resume), lock it, write
        series.json and the run file. Raises ConfigError (nothing written then)."""
        from .runner import SERIES_DIR_ENV

        jobs = expand_jobs(overrides)
        if resume is not None:
            series_dir = find_resume_target(Path(results_dir), resume, jobs)
        elif sweep_dir is not None:
            series_dir = Path(sweep_dir)
            series_dir.mkdir(parents=True, exist_ok=True)
        else:
            series_dir = create_series_dir(Path(results_dir), trial)
        series_dir = series_dir.resolve()
        run = cls(series_dir, list(overrides), list(hydra_overrides), jobs, list(command),
                  launcher, resume=resume is not None, echo=echo)
        run._take_lock()
        run.run_id = f"{_dt.datetime.now():%Y%m%d-%H%M%S-%f}-{os.getpid()}"
        folders = trial_folders(series_dir)
        if run.resume:
            assigned = assign(jobs, folders)
            run.skip = [i for i, f in enumerate(assigned) if f is not None and f.done]
            again = [f for f in folders if f.key is not None and not f.done and not f.running]
            run.superseded = run._set_aside(again, run.run_id)
            folders = [f for f in folders if f not in again]
        run._preexisting = {f.path.name for f in folders}
        run._write_start()
        os.environ[SERIES_DIR_ENV] = str(series_dir)
        return run

    def _set_aside(self, folders: Sequence[TrialFolder], run_id: str) -> list[str]:
        """Earlier attempts a resumed series runs again (stopped by the operator, or
        killed without a summary) move to ``.superseded/<run id>/`` in the series folder:
        kept, but no longer trials of the series (``stats`` skips dot-folders), so that
        each job has one trial."""
        moved = []
        dest = self.series_dir / SUPERSEDED_DIR / run_id
        for f in folders:
            dest.mkdir(parents=True, exist_ok=True)
            try:
                f.path.rename(dest / f.path.name)
            except OSError as e:
                self.echo(f"warning: cannot set {f.path} aside ({e.strerror or e}); it stays "
                          "in the series")
                continue
            moved.append(str(Path(SUPERSEDED_DIR) / run_id / f.path.name))
        return moved

    def _take_lock(self) -> None:
        import fcntl

        fh = open(self.series_dir / LOCK_FILE, "a+")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            who = fh.read().strip()
            fh.close()
            raise ConfigError(f"series {self.series_dir} is being run right now"
                              f"{f' ({who})' if who else ''}; wait for it or stop it "
                              "first") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
        fh.flush()
        self._lock = fh

    def _write_start(self) -> None:
        old = _read_json(self.series_dir / SERIES_FILE) if self.resume else None
        this_run = {"run_id": self.run_id, "started": _now(), "ended": None,
                    "state": "running", "resume": self.resume, "command": self.command,
                    "hydra_overrides": self.hydra_overrides, "launcher": self.launcher,
                    "jobs_to_run": len(self.jobs) - len(self.skip),
                    "skipped": len(self.skip), "superseded": self.superseded,
                    "host": socket.gethostname(),
                    "pid": os.getpid()}
        if old is not None:
            rec = old
            rec["runs"] = [*rec.get("runs", []), this_run]
            rec["state"], rec["ended"] = "running", None
        else:
            rec = {"format": FORMAT, "series_id": self.series_id,
                   "path": str(self.series_dir), "command": self.command,
                   "overrides": self.overrides, "hydra_overrides": self.hydra_overrides,
                   "sweep": sweep_of(self.overrides), "jobs": self.jobs,
                   "launcher": self.launcher, "started": this_run["started"], "ended": None,
                   "state": "running", "counts": {k: 0 for k in COUNT_KEYS}
                   | {"not_run": len(self.jobs)}, "trials": [], "runs": [this_run]}
        self.record = rec
        atomic_write_json(self.series_dir / SERIES_FILE, rec)
        self.stop_file.unlink(missing_ok=True)  # a resumed series is no longer stopped
        self.jobs_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(self.series_dir / RUN_FILE, {
            "run_id": self.run_id, "skip": self.skip, "cli_pid": os.getpid(),
            "cli_host": socket.gethostname()})

    # ..................................................................... running

    def __enter__(self) -> SeriesRun:
        self._t0 = time.monotonic()
        self._stopper = _Stopper(self._on_stop, self.stop_file)
        self._stopper.start()
        self._progress = _Progress(self)
        self._progress.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._progress is not None:
            self._progress.close()
        if self._stopper is not None:
            self._stopper.close()
        self.stopped = self.stopped or self.stop_file.exists()

    def _on_stop(self, signum: int) -> None:
        first = not self.stopped
        self.stopped = True
        if first:
            if not self.stop_file.exists():  # (a job that got the Ctrl-C wrote it first)
                with contextlib.suppress(OSError):
                    atomic_write_json(self.stop_file, {"signal": int(signum), "at": _now(),
                                                       "pid": os.getpid(), "by": "cli"})
            self._progress_write(
                f"stopping the series ({signal.Signals(signum).name}): no new trial starts; "
                "the running ones end with status aborted and write their records")
        else:
            self._progress_write("still stopping: waiting for the running trials to write "
                                 f"their records (kill -9 {os.getpid()} leaves without them)")

    def _progress_write(self, msg: str) -> None:
        if self._progress is not None:
            self._progress.write(msg)
        else:
            print(msg, file=sys.stderr, flush=True)

    def outcomes(self) -> dict[int, dict[str, Any]]:
        out = {}
        d = self.jobs_dir
        if d.is_dir():
            for p in d.glob("*.json"):
                o = _read_json(p)
                if o is not None and isinstance(o.get("job"), int):
                    out[o["job"]] = o
        return out

    # ..................................................................... finish

    def finish(self, error: BaseException | None = None) -> int:
        """Write series.json (end, state, counts, each job's trial), release the lock and
        return the exit code (130 stopped, 1 if a job could not run, else 0)."""
        folders = trial_folders(self.series_dir)
        outcomes = self.outcomes()
        trials, counts = [], {k: 0 for k in COUNT_KEYS}
        for i, (job, f) in enumerate(zip(self.jobs, assign(self.jobs, folders), strict=True)):
            o = outcomes.get(i, {})
            entry: dict[str, Any] = {"job": i, "overrides": job}
            if f is not None and f.status is not None and f.complete:
                entry.update(trial_id=f.path.name, status=f.status,
                             status_reason=f.status_reason)
                counts[f.status] = counts.get(f.status, 0) + 1
            elif f is not None:
                entry.update(trial_id=f.path.name, status="incomplete",
                             status_reason=("still running" if f.running else
                                            "no summary: `ramiel-lab recover` it"))
                counts["incomplete"] += 1
            elif o.get("status") == "error":
                entry.update(trial_id=None, status="error", status_reason=o.get("error", ""))
                counts["error"] += 1
            else:
                entry.update(trial_id=None, status="not_run",
                             status_reason=o.get("error") or "")
                counts["not_run"] += 1
            if o.get("status") == SKIPPED:
                entry["skipped_in_last_run"] = True
            trials.append(entry)
        state = ("stopped" if self.stopped else "failed" if error is not None else "finished")
        ended = _now()
        rec = self.record
        rec.update(ended=ended, state=state, counts=counts, trials=trials)
        rec["runs"][-1].update(ended=ended, state=state,
                               ran=sum(1 for o in outcomes.values()
                                       if o.get("status") not in (SKIPPED, "not_run")))
        if error is not None:
            rec["runs"][-1]["error"] = f"{type(error).__name__}: {error}"
        with contextlib.suppress(OSError):
            atomic_write_json(self.series_dir / SERIES_FILE, rec)
            (self.series_dir / RUN_FILE).unlink(missing_ok=True)
        if self._lock is not None:
            self._lock.close()
            self._lock = None
        if self.stopped:
            return 130
        if counts["error"]:
            return JOB_ERROR_EXIT
        return 0

    def report(self) -> str:
        """What the series prints at its end: counts, the hop-count table (the stats
        library's, for this series folder), where it is, and how to resume it."""
        rec = self.record
        counts = rec.get("counts", {})
        run = rec["runs"][-1]
        shown = ", ".join(f"{k} {v}" for k, v in counts.items() if v) or "no trials"
        lines = [f"series {self.series_id}: {len(self.jobs)} trial(s): {shown}"
                 + (f" ({run['skipped']} done earlier, skipped)" if run.get("skipped") else "")
                 + (" — stopped" if self.stopped else "")]
        for t in rec.get("trials", []):
            if t["status"] in ("error",) or (t["status"] == "fault" and t.get("status_reason")):
                lines.append(f"  job {t['job']} ({' '.join(t['overrides'])}): {t['status']}: "
                             f"{t['status_reason']}")
        table = hop_count_table(self.series_dir)
        if table:
            lines += ["", table.rstrip(), ""]
        lines.append(f"series: {self.series_dir} (series.json; `ramiel-lab stats "
                     f"{self.series_dir}` for the statistics)")
        if self.stopped or counts.get("not_run") or counts.get("incomplete"):
            import shlex

            lines.append("resume: " + shlex.join(
                [c for c in self.command if not c.startswith("resume=")]
                + [f"resume={self.series_dir}"]))
        return "\n".join(lines)


def hop_count_table(series_dir: Path) -> str:
    """The hop-count table(s) of ``ramiel-lab stats`` for the trials of one series
    folder (Markdown), or "" if none of its trials has a hop count."""
    from ramiel_lab_analysis.collect import collect
    from ramiel_lab_analysis.statistics import BootstrapSettings
    from ramiel_lab_analysis.tables import build_report, render_markdown

    coll = collect([str(series_dir)])
    if not coll.summarised:
        return ""
    report = build_report(coll, settings=BootstrapSettings(n_resamples=999))
    if not report["groups"]:
        return ""
    return render_markdown(report, tables=("hop_counts",))


class _Stopper:
    """Ctrl-C / SIGTERM while a series runs: the first stops the series (``on_stop``), the
    next ones say that it is stopping. Nothing is raised in the main thread, which is
    inside the launcher: joblib, interrupted, would kill its workers mid-record.

    The terminal sends Ctrl-C to the whole process group, the launcher's local worker
    processes included; a worker that is not running a trial must not die of it (joblib
    would then abort the series and kill the other workers mid-record; submitit's local
    controller would kill its task a second later). So while the series runs SIGINT is
    *ignored and blocked* here: every process started from now on inherits both (a
    disposition of SIG_IGN survives exec) and is immune until a job of ours enables it
    around its trial; here, a blocked signal stays pending even though ignored (Linux) and
    a watcher thread takes it with ``sigtimedwait``. The resource trackers of
    multiprocessing and loky are started first: starting one later would unblock SIGINT
    in this thread. A job that gets a Ctrl-C itself also writes the stop marker, which the
    watcher notices too. SIGTERM gets a handler that does not raise."""

    def __init__(self, on_stop: Callable[[int], None], stop_file: Path):
        self.on_stop = on_stop
        self.stop_file = stop_file
        self.done = threading.Event()
        self.thread: threading.Thread | None = None
        self.active = threading.current_thread() is threading.main_thread()
        self.old_mask: Any = None
        self.old_int: Any = None
        self.old_term: Any = None

    def _handler(self, signum: int, frame: Any) -> None:
        self.on_stop(signum)

    def start(self) -> None:
        if not self.active:
            return
        _start_resource_trackers()
        self.old_int = signal.getsignal(signal.SIGINT)
        os.environ[SIGINT_ENV] = "0" if self.old_int is signal.SIG_IGN else "1"
        self.old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        self.old_term = signal.signal(signal.SIGTERM, self._handler)
        self.thread = threading.Thread(target=self._watch, name="ramiel-series-signals",
                                       daemon=True)
        self.thread.start()

    def _watch(self) -> None:
        marker_seen = False
        while not self.done.is_set():
            got = signal.sigtimedwait({signal.SIGINT}, 0.2)
            if got is not None:
                self.on_stop(got.si_signo)
            elif not marker_seen and self.stop_file.exists():  # a job got the stop
                marker_seen = True
                # the signal the job got (a SIGTERM when the job ran in this process)
                sig = (_read_json(self.stop_file) or {}).get("signal", signal.SIGINT)
                self.on_stop(int(sig) if sig in (signal.SIGINT, signal.SIGTERM)
                             else signal.SIGINT)

    def close(self) -> None:
        if not self.active:
            return
        self.done.set()
        if self.thread is not None:
            self.thread.join()
        while signal.sigtimedwait({signal.SIGINT}, 0) is not None:  # came meanwhile
            self.on_stop(signal.SIGINT)
        signal.signal(signal.SIGTERM, self.old_term)
        signal.signal(signal.SIGINT, self.old_int)
        signal.pthread_sigmask(signal.SIG_SETMASK, self.old_mask)


def _start_resource_trackers() -> None:
    """Start multiprocessing's and loky's resource trackers now (once per process): the
    stdlib one unblocks SIGINT in the thread that starts it (Python 3.11), which would
    undo :class:`_Stopper`'s block if a launcher started it later."""
    with contextlib.suppress(Exception):
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
    with contextlib.suppress(Exception):
        from joblib.externals.loky.backend import resource_tracker as loky_tracker

        loky_tracker.ensure_running()


class _Progress:
    """One line on stderr while the series runs: done / failed / running / remaining and
    an ETA, from the series folder (so it counts the trials of every worker process or
    cluster job). Off unless stdout and stderr are terminals."""

    INTERVAL_S = 0.5

    def __init__(self, run: SeriesRun):
        self.run = run
        self.total = len(run.jobs) - len(run.skip)
        self.enabled = sys.stdout.isatty() and sys.stderr.isatty()
        self.running = 0
        self.done = threading.Event()
        self.thread: threading.Thread | None = None
        self.bar: Any = None
        self.first_start: float | None = None
        self._statuses: dict[str, str] = {}

    def start(self) -> None:
        if not self.enabled:
            return
        self.thread = threading.Thread(target=self._loop, name="ramiel-series-progress",
                                       daemon=True)
        self.thread.start()

    def _make_bar(self) -> None:
        """The line appears once the first trial has started (after the launcher's own
        start-up log lines, which it would otherwise be printed into)."""
        import shutil

        from tqdm import tqdm

        # the width now (a terminal that reports none, e.g. a bare pty, gets 100 columns)
        size = shutil.get_terminal_size((100, 24))
        self.bar = tqdm(total=self.total, file=sys.stderr, ncols=size.columns,
                        nrows=max(size.lines, 2), leave=False,
                        desc=f"series: {self.total} trial(s) to run", bar_format="{desc}")

    def write(self, msg: str) -> None:
        if self.bar is not None:
            self.bar.write(msg, file=sys.stderr)
        else:
            print(msg, file=sys.stderr, flush=True)

    def counts(self) -> dict[str, int]:
        """done (completed / fell / aborted), failed (fault, a killed trial, or no record),
        running, remaining — of the jobs this run has to do. From the trial folders this
        run made (summary status; live recorder lock, or not started recording yet) and
        the outcomes of jobs that left no folder."""
        from .results.contract import PROVENANCE_FILE, SUMMARY_FILE
        from .results.readers import is_running

        done = failed = running = not_run = 0
        with contextlib.suppress(OSError):
            for d in self.run.series_dir.iterdir():
                if d.name.startswith(".") or d.name in self.run._preexisting or \
                        not d.is_dir():
                    continue
                if (d / SUMMARY_FILE).exists():
                    status = self._status(d)
                    if status == "fault":
                        failed += 1
                    elif status is not None:
                        done += 1
                elif is_running(d) or not (d / PROVENANCE_FILE).exists():
                    running += 1  # recording, or starting (Hydra made the folder)
                else:
                    failed += 1  # its process died without a summary
        for o in self.run.outcomes().values():
            if o.get("status") == "error":
                failed += 1
            elif o.get("status") == "not_run":
                not_run += 1
        self.running = running
        remaining = max(0, self.total - done - failed - not_run - running)
        return {"done": done, "failed": failed, "running": running, "remaining": remaining}

    def _status(self, d: Path) -> str | None:
        if d.name not in self._statuses:
            import pyarrow.parquet as pq

            try:
                self._statuses[d.name] = str(pq.read_table(
                    d / "summary.parquet", columns=["status"]).column("status")[0])
            except Exception:  # noqa: BLE001 - being written: next time
                return None
        return self._statuses[d.name]

    def _loop(self) -> None:
        while not self.done.wait(self.INTERVAL_S):
            try:
                self._update()
            except Exception:  # noqa: BLE001 - the progress line must never end a series
                pass

    def _update(self) -> None:
        c = self.counts()
        finished = c["done"] + c["failed"]
        now = time.monotonic()
        if self.first_start is None and (c["running"] or finished):
            self.first_start = now
        if self.first_start is None:
            return
        if self.bar is None:
            self._make_bar()
        eta = "—"
        if finished and self.first_start is not None:
            per = (now - self.first_start) / finished
            left = per * (c["remaining"] + 0.5 * c["running"])
            eta = f"{int(left) // 60}:{int(left) % 60:02d}"
        filled = round(12 * finished / self.total) if self.total else 12
        self.bar.set_description_str(
            f"series {'█' * filled}{'·' * (12 - filled)} {finished}/{self.total}: "
            f"done {c['done']} · failed {c['failed']} · running {c['running']} · "
            f"remaining {c['remaining']} · ETA {eta}", refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        if not self.enabled:
            return
        self.done.set()
        if self.thread is not None:
            self.thread.join()
        if self.bar is not None:
            self.bar.close()


# --------------------------------------------------------------------------- the job side


def job_echo(msg: str) -> None:
    """A job's line for the operator. On a terminal it starts by clearing the line, where
    the CLI's progress line may stand (the worker shares the terminal, not the bar)."""
    out = sys.stdout
    prefix = "\r\x1b[K" if out.isatty() else ""
    out.write(f"{prefix}{msg}\n")
    out.flush()


@contextlib.contextmanager
def _job_signals(stop_file: Path, came: list[int]) -> Iterator[None]:
    """While a job runs: Ctrl-C and SIGTERM stop its trial (KeyboardInterrupt, which the
    runner turns into status aborted with complete files; ``came`` gets the signal), and a
    watcher thread signals the main thread when the series' stop marker appears (a stop
    of the CLI, or one that reached another job). The CLI started this process with
    SIGINT ignored and blocked (see :class:`_Stopper`); it is enabled here unless the CLI
    itself ignored it (a background job), and ignored and blocked again afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old_int = signal.getsignal(signal.SIGINT)
    live = os.environ.get(SIGINT_ENV, "0" if old_int is signal.SIG_IGN else "1") == "1"

    def stop(signum: int, frame: Any) -> None:
        came.append(signum)
        raise_keyboard_interrupt(signum, frame)

    if live:
        signal.signal(signal.SIGINT, stop)
    old_term = signal.signal(signal.SIGTERM, stop)
    done = threading.Event()
    main = threading.main_thread().ident
    assert main is not None

    def watch() -> None:
        while not done.wait(0.2):
            if stop_file.exists():
                signal.pthread_kill(main, signal.SIGINT if live else signal.SIGTERM)
                return

    # the watcher first, while SIGINT is still blocked here: it inherits the block, so a
    # Ctrl-C is delivered to the main thread (interrupting a wait there, e.g. for the
    # calibration lock)
    watcher = threading.Thread(target=watch, name="ramiel-series-stop", daemon=True)
    watcher.start()
    with contextlib.suppress(OSError):  # a Ctrl-C from before this job: the marker decides
        while signal.sigtimedwait({signal.SIGINT}, 0) is not None:
            pass
    old_mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        done.set()
        watcher.join()
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)


def run_job(cfg: Any, run_dir: Path, *, series_dir: Path, job_num: int,
            echo: Callable[[str], None] = job_echo) -> dict[str, Any]:
    """One job of a series: run its trial in ``run_dir`` and return (and write to
    ``.jobs/<run>/<n>.json``) its outcome. Never raises: a trial that raises is recorded
    as ``fault`` by the runner and reported here; a job the series skips (resume) or that
    the stop reached before its trial started returns at once, recording nothing."""
    from .runner import run_trial

    reset_interrupted()
    series_dir = Path(series_dir)
    run_info = _read_json(series_dir / RUN_FILE) or {}
    run_id = str(run_info.get("run_id") or f"pid{os.getpid()}")
    out: dict[str, Any] = {"job": int(job_num), "run_id": run_id, "pid": os.getpid(),
                           "host": socket.gethostname(), "trial_dir": str(run_dir),
                           "started": _now(), "recorded": False}
    stop_file = series_dir / STOP_FILE
    in_cli = run_info.get("cli_pid") == os.getpid() and \
        run_info.get("cli_host") == socket.gethostname()
    if int(job_num) in set(run_info.get("skip") or ()):
        out.update(status=SKIPPED, error="done in an earlier run of the series")
    elif stop_file.exists():
        out.update(status="not_run", error="the series was stopped before this trial started")
    else:
        came: list[int] = []
        try:
            with _job_signals(stop_file, came):
                _run(cfg, run_dir, out, echo, run_trial)
        except KeyboardInterrupt:  # came between the trial and the end of the job
            if out.get("status") is None:
                out.update(status="not_run", error="stopped (Ctrl-C/SIGTERM) before the trial "
                                                   "started")
        # a Ctrl-C stops the whole series, also when it reached this job first (or only:
        # the trial ran in the CLI's own process); a SIGTERM to one job (a cluster's time
        # limit, a scancel) stops only that trial — unless it came from the CLI itself
        # (in the CLI's process a stop the runner held back while it wrote the record
        # reaches only ``interrupted``: it is the CLI's stop all the same)
        stopped_here = bool(came) or bool(out.get("interrupted"))
        if (signal.SIGINT in came or (stopped_here and in_cli)) and not stop_file.exists():
            with contextlib.suppress(OSError):
                atomic_write_json(stop_file, {"signal": int(came[0]), "at": _now(),
                                              "pid": os.getpid(), "by": "job"})
    out["ended"] = _now()
    d = series_dir / JOBS_DIR / run_id
    try:
        d.mkdir(parents=True, exist_ok=True)
        atomic_write_json(d / f"{int(job_num)}.json", out)
    except OSError as e:  # the trial's own record is what matters
        echo(f"warning: cannot write the job outcome in {d}: {e}")
    return out


def _run(cfg: Any, run_dir: Path, out: dict[str, Any], echo: Callable[[str], None],
         run_trial: Callable[..., Any]) -> None:
    from .results.contract import SUMMARY_FILE

    try:
        result = run_trial(cfg, run_dir, echo=echo)
    except (Interrupted, KeyboardInterrupt) as e:
        out.update(status="not_run", interrupted=True,
                   error=str(e) if isinstance(e, Interrupted) else
                   "stopped (Ctrl-C/SIGTERM) before the trial started")
        echo(f"job stopped before its trial started: {out['error']}")
        return
    except RamielError as e:  # e.g. the automatic calibration failed: nothing recorded
        out.update(status="error", error=str(e))
        echo(f"error: {' '.join(_job_overrides())}: {e}")
        return
    except Exception as e:  # noqa: BLE001 - a bug: the runner recorded a fault if it could
        import logging

        from .errors import ECHOED

        tb = traceback.format_exc()  # into the trial's log file, not on the console
        logging.getLogger("ramiel_lab").error("trial raised:\n%s", tb, extra={ECHOED: True})
        recorded = (Path(run_dir) / SUMMARY_FILE).is_file()
        out.update(status="fault" if recorded else "error", recorded=recorded,
                   error=f"internal error: {type(e).__name__}: {e}", traceback=tb)
        where = f"recorded as status=fault in {run_dir}" if recorded else \
            "nothing recorded"
        echo(f"error: trial raised {type(e).__name__}: {e} ({where}; the series goes on)")
        return
    s = result.summary
    out.update(status=s["status"], status_reason=s.get("status_reason") or "",
               trial_id=s.get("trial_id"), recorded=True,
               interrupted=bool(result.interrupted), refused=bool(result.refused))
    from .runner import describe_result

    for line in describe_result(result):  # the same lines as a single trial
        echo(line)


def _job_overrides() -> list[str]:
    try:
        from hydra.core.hydra_config import HydraConfig

        return list(HydraConfig.get().overrides.task)
    except Exception:  # noqa: BLE001
        return []
