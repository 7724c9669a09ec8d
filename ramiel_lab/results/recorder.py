"""Writing a trial folder: the recorder (buffer, part files, writer thread), atomic
writes, the liveness lock and the consolidation of parts into timeseries.parquet.

The flush promise: every logged row is in a complete part file within
``flush_interval_s`` of wall time (default 0.5 s), with the machine's cores busy too.
How it is kept (default ``background=True``):

* a writer thread wakes on its own timer, not only when :meth:`TrialRecorder.log` is
  called, every 0.2-0.4 x ``flush_interval_s`` (shorter when recent part writes were
  slow), and takes everything buffered (a slow write never builds a queue behind it);
  the first part is written as soon as the first row is logged;
* a part is encoded in memory, written under a temp name and renamed into place
  without waiting for the disk; the writer fsyncs it (and the folder) afterwards, so
  a kill -9 cannot lose a part that appeared and a slow fsync never delays the next;
* if the writer is still late — starved of CPU or of the GIL on a saturated machine,
  or in a slow fsync — :meth:`TrialRecorder.log` writes the part itself once the oldest
  row not on disk is 0.6 x ``flush_interval_s`` old (a few ms in the caller's loop,
  only then; :attr:`TrialRecorder.overdue_flushes` counts them).

Measured (``tests/test_crash_safety.py::test_flush_promise_holds_with_the_cpu_saturated``:
``trial=continuous_hop`` with three busy-loop processes on two cores, kill -9 2 s
after the first row; 7 runs): the oldest row of each part was at most 0.29-0.35 s old
when the part appeared (unloaded: 0.23-0.28 s).  The log()-driven flush this replaced, which
flushed every 0.5 s counted from the previous flush and then encoded, fsynced and
renamed in a thread competing for the CPU and the GIL, measured 0.50-1.04 s under the
same load (0.54-0.61 s unloaded): the promise by construction, plus the write.
(A power cut within a part's fsync can leave it empty: recovery then sets it aside and
records the hole, see :mod:`ramiel_lab.results.recovery`.)
"""

from __future__ import annotations

import collections
import contextlib
import errno
import json
import math
import operator
import os
import shutil
import threading
import time
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .arrow import bool_array, string_array
from .contract import (
    CONFIG_FILE,
    CONFIG_KEY,
    CORRUPT_DIR,
    DISK_FULL_FILE,
    EVENTS_FILE,
    FIRST_T_KEY,
    FORMAT_KEY,
    GAP_KEY,
    GAP_SCHEMA,
    KIND_KEY,
    LOCK_FILE,
    PART_FIRST_ROW_KEY,
    PART_INDEX_KEY,
    PART_WALL_KEY,
    PARTS_DIR,
    PROVENANCE_FILE,
    PROVENANCE_KEY,
    RESERVE_BYTES,
    RESERVE_FILE,
    SUMMARY_FILE,
    TIMESERIES_FILE,
    TMP_SUFFIX,
    DiskFullError,
    TrialInProgressError,
    part_name,
)
from .readers import (
    PartsView,
    list_parts,
    metadata_from_folder,
    read_part_schema,
    read_part_table,
    read_parts_view,
    timeseries_metadata,
)
from .tables import (
    build_metadata,
    events_table,
    jsonable,
    merge_parts,
    summary_table,
    with_kind,
)

if TYPE_CHECKING:
    import pandas as pd

try:  # POSIX advisory locks; released by the kernel when the process dies (even SIGKILL)
    import fcntl
except ImportError:  # pragma: no cover - Windows: no liveness detection
    fcntl = None  # type: ignore[assignment]


# --------------------------------------------------------------------------- the file layer

#: what a full disk (or a full quota) raises
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})


def is_disk_full(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS


def write_file(path: Path, data: bytes | pa.Buffer, *, fsync: bool,
               append: bool = False) -> None:
    """Create ``path`` holding ``data`` (``append``: add ``data`` to its end; fsynced if
    asked): every byte the results store writes goes through here (the tests put a small
    disk here, see tests/test_recorder_unit.py ``SmallDisk``)."""
    with open(path, "ab" if append else "wb") as f:
        f.write(data)
        if fsync:
            f.flush()
            os.fsync(f.fileno())


def disk_of(path: Path) -> str:
    """The filesystem ``path`` is on, in words: its mount point, type and device
    (``/mnt/data (ext4 on /dev/sdb1)``), from /proc/mounts where there is one."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        dev = os.stat(p).st_dev
        while p != p.parent and os.stat(p.parent).st_dev == dev:
            p = p.parent
    except OSError:  # pragma: no cover - a folder vanished meanwhile
        return str(p)
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/mounts", encoding="utf-8") as f:
            for line in f:
                device, mount, fstype = line.split()[:3]
                if mount.replace("\\040", " ") == str(p):
                    return f"{p} ({fstype})" if device in (fstype, "none") else \
                        f"{p} ({fstype} on {device})"
    return str(p)


# --------------------------------------------------------------------------- atomic writes


def fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}{TMP_SUFFIX}")


def _encode(table: pa.Table) -> pa.Buffer:
    # encoded in C++ without the GIL, then written at once: a Python file object as the
    # sink would take the GIL back for every chunk Parquet writes
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue()


def atomic_write_table(table: pa.Table, path: Path, *, fsync: bool = True) -> None:
    """Write ``table`` to a temp name in the same folder, fsync, rename it over ``path``
    (a crash or power cut leaves the old file or the complete new one)."""
    atomic_write_bytes(_encode(table), path, fsync=fsync)


def atomic_write_bytes(data: bytes | pa.Buffer, path: Path, *, fsync: bool = True) -> None:
    """``data`` to a temp name in ``path``'s folder, (fsync,) renamed over ``path``."""
    tmp = tmp_name(path)
    try:
        write_file(tmp, data, fsync=fsync)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    if fsync:
        fsync_dir(path.parent)


def _encode_part(table: pa.Table) -> pa.Buffer:
    """A part file's bytes: Arrow IPC, its columns' memory as it is (a part of ~100-150
    columns: ~0.1-0.2 ms against ~2.4-4.7 ms as Parquet, measured; docs/benchmarks.md)."""
    sink = pa.BufferOutputStream()
    with pa.ipc.new_file(sink, table.schema) as w:
        w.write_table(table)
    return sink.getvalue()


def write_visible(table: pa.Table, path: Path,
                  encode: Callable[[pa.Table], pa.Buffer] = _encode) -> None:
    """Write ``table`` (as Parquet, or as ``encode`` makes it) to a temp name and rename
    it to ``path`` without waiting for the disk: complete for every process the moment
    it appears (what a kill -9 needs); the caller fsyncs it afterwards (what a power cut
    needs)."""
    data = encode(table)
    tmp = tmp_name(path)
    try:
        write_file(tmp, data, fsync=False)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def atomic_write_text(text: str, path: Path) -> None:
    atomic_write_bytes(text.encode("utf-8"), path, fsync=True)


class FileLock:
    """Non-blocking (or blocking) exclusive flock on a file; no-op without fcntl."""

    def __init__(self, path: Path):
        self.path = path
        self._fh: Any = None

    def acquire(self, *, blocking: bool) -> bool:
        if fcntl is None:  # pragma: no cover
            return True
        fh = open(self.path, "a+b")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            fh.close()
            return False
        except BaseException:
            fh.close()
            raise
        self._fh = fh
        return True

    def write_info(self, text: str) -> None:
        if self._fh is not None:
            with contextlib.suppress(OSError):
                self._fh.seek(0)
                self._fh.truncate()
                self._fh.write(text.encode())
                self._fh.flush()

    def release(self) -> None:
        if self._fh is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._fh.fileno(), fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None


# --------------------------------------------------------------------------- consolidation


#: rows of a row group of timeseries.parquet when the parts are streamed into it: a few
#: parts' worth held at a time (one trial measured: +13 MB of peak memory against +22 MB
#: for all parts as one table, and a file of the same size)
ROW_GROUP_ROWS = 2048


def consolidate_timeseries(
    run_dir: Path,
    metadata: Mapping[Any, Any] | None,
    *,
    schema: pa.Schema | None = None,
    fsync: bool = True,
    view: PartsView | None = None,
    merged: pa.Table | None = None,
) -> tuple[int, int, list[Path], bool]:
    """Parts -> timeseries.parquet (atomic), unreadable parts -> timeseries.corrupt/,
    then remove the parts folder.  ``view``/``merged``: the parts already read (and
    merged) by the caller.  Without them, and with no timeseries.parquet yet (a recorder
    finishing), the parts are streamed into the file a few at a time rather than all
    read first.

    Returns (parts merged, rows in timeseries.parquet, unreadable parts, wrote it)."""
    final = run_dir / TIMESERIES_FILE
    if view is None and merged is None and not final.exists():
        streamed = _stream_parts(run_dir, metadata, fsync=fsync)
        if streamed is not None:
            _set_aside(run_dir, streamed[2])
            return streamed[0], streamed[1], streamed[2], True
    if view is None:
        view = read_parts_view(run_dir)
    n_merged, wrote = 0, False
    n_rows: int | None = None
    if not view.final_is_current:
        if merged is None:
            good = view.good
            if metadata is None:
                metadata = timeseries_metadata(run_dir, good)
            merged = merge_parts([p.table for p in good], metadata, schema)
        atomic_write_table(merged, final, fsync=fsync)
        n_merged, n_rows, wrote = len(view.good), merged.num_rows, True
    _set_aside(run_dir, view.bad)
    if n_rows is None:
        n_rows = pq.ParquetFile(final).metadata.num_rows
    return n_merged, n_rows, list(view.bad), wrote


def _set_aside(run_dir: Path, bad: list[Path]) -> None:
    """Unreadable parts to timeseries.corrupt/, then the parts folder goes."""
    if bad:
        corrupt = run_dir / CORRUPT_DIR
        corrupt.mkdir(exist_ok=True)
        for p in bad:
            os.replace(p, corrupt / p.name)
    parts_dir = run_dir / PARTS_DIR
    if parts_dir.exists():
        shutil.rmtree(parts_dir)


def _stream_parts(run_dir: Path, metadata: Mapping[Any, Any] | None, *,
                  fsync: bool) -> tuple[int, int, list[Path]] | None:
    """The parts, in order, into timeseries.parquet through one Parquet writer (row groups
    of ~ROW_GROUP_ROWS rows), holding a few parts at a time; the same table
    :func:`merge_parts` makes.  None (nothing written) when there are no parts or their
    schemas differ: then the caller merges them in memory."""
    schemas: list[tuple[Path, pa.Schema | None]] = []
    for _, p in list_parts(run_dir / PARTS_DIR):
        try:
            schemas.append((p, read_part_schema(p)))
        except Exception:  # noqa: BLE001 - anything unreadable is "corrupt"
            schemas.append((p, None))
    readable = [sc for _, sc in schemas if sc is not None]
    if not readable:
        return None
    first = readable[0].remove_metadata()
    if any(not sc.remove_metadata().equals(first) for sc in readable[1:]):
        return None
    if metadata is None:
        metadata = next((dict(sc.metadata) for sc in readable if sc.metadata and (
            PROVENANCE_KEY.encode() in sc.metadata or CONFIG_KEY.encode() in sc.metadata)),
            None) or metadata_from_folder(run_dir)
    md = with_kind(metadata, "timeseries")
    final = run_dir / TIMESERIES_FILE
    sink = _ChunkSink(tmp_name(final))  # to the temp file as it is encoded, then renamed
    try:
        _write_streamed(sink, first.with_metadata(md), schemas, md)
        sink.finish(fsync=fsync)
        os.replace(sink.path, final)
    except BaseException:
        with contextlib.suppress(OSError):
            sink.path.unlink()
        raise
    if fsync:
        fsync_dir(run_dir)
    return sink.n_good, sink.n_rows, sink.bad


class _ChunkSink:
    """A file object for the Parquet writer: the encoded bytes go to ``path`` through
    :func:`write_file` (``append``) in pieces of ~CHUNK_BYTES, so that the file is never
    whole in memory (issue 15: holding all of it, ~6.5 MB for an 8.9 s hop trial, was
    most of ``finish``'s +16 MB at the run's peak). An error writing (a full disk) is
    kept and raised by :meth:`finish`, not thrown through the writer."""

    CHUNK_BYTES = 1 << 20

    def __init__(self, path: Path) -> None:
        self.path = path
        self._buf: list[bytes] = []
        self._n = self._pos = 0
        self._started = False
        self.error: OSError | None = None
        self.closed = False
        self.n_good = self.n_rows = 0
        self.bad: list[Path] = []

    def write(self, data: Any) -> int:
        b = bytes(data)
        self._buf.append(b)
        self._n += len(b)
        self._pos += len(b)
        if self._n >= self.CHUNK_BYTES:
            self._drain(fsync=False)
        return len(b)

    def _drain(self, *, fsync: bool) -> None:
        if self.error is not None:
            self._buf, self._n = [], 0
            return
        data = b"".join(self._buf)
        self._buf, self._n = [], 0
        try:
            write_file(self.path, data, fsync=fsync, append=self._started)
        except OSError as e:
            self.error = e
        self._started = True

    def finish(self, *, fsync: bool) -> None:
        self._drain(fsync=fsync)
        if self.error is not None:
            raise self.error

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def readable(self) -> bool:
        return False


def _write_streamed(sink: _ChunkSink, schema: pa.Schema,
                    schemas: list[tuple[Path, pa.Schema | None]], md: dict[bytes, bytes]) -> None:
    bad = sink.bad
    n_good = n_rows = 0
    with pq.ParquetWriter(sink, schema) as writer:
        held: list[pa.Table] = []
        n_held = 0
        for p, sc in schemas:
            if sc is None:
                bad.append(p)
                continue
            try:
                table = read_part_table(p)
            except Exception:  # noqa: BLE001 - a body unreadable behind a good footer
                bad.append(p)
                continue
            held.append(table.replace_schema_metadata(md))
            n_held += table.num_rows
            n_good += 1
            if n_held >= ROW_GROUP_ROWS:
                writer.write_table(pa.concat_tables(held), row_group_size=1 << 30)
                n_rows += n_held
                held, n_held = [], 0
        if held:
            writer.write_table(pa.concat_tables(held), row_group_size=1 << 30)
            n_rows += n_held
    sink.n_good, sink.n_rows = n_good, n_rows


# --------------------------------------------------------------------------- recorder

_KIND_FLOAT, _KIND_BOOL, _KIND_STR = "f", "b", "s"
#: a closed recorder's block keys: no caller's tuple is this one
_CLOSED_KEYS: tuple[str, ...] = ("<closed recorder>",)


def _float_array(a: np.ndarray) -> pa.Array:
    """A contiguous float64 vector as an Arrow array on the same memory (NaN stays NaN,
    no nulls: what ``pa.array`` makes of it, without its ~5 µs of per-call checks)."""
    return pa.Array.from_buffers(pa.float64(), len(a), [None, pa.py_buffer(a)])


def _tuple_getter(keys: tuple[str, ...]) -> Callable[[Any], tuple]:
    """``itemgetter(*keys)``, a tuple whatever the number of keys."""
    if not keys:
        return lambda r: ()
    if len(keys) == 1:
        k0 = keys[0]
        return lambda r: (r[k0],)
    return operator.itemgetter(*keys)


def _kind_of(name: str, v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return _KIND_BOOL
    if v is None or isinstance(v, (int, float, np.integer, np.floating)):
        return _KIND_FLOAT
    if isinstance(v, str):
        return _KIND_STR
    raise TypeError(
        f"timeseries column {name!r}: value {v!r} of type {type(v).__name__} is not a float, "
        "int, bool or str"
    )


class TrialRecorder:
    """Writes one trial folder while the trial runs (see :mod:`ramiel_lab.results`).

    ``log(row)`` is the 1 kHz hot path: one ``itemgetter`` call, one deque append and
    one clock read; :meth:`log_block` is cheaper still for rows made mostly of float
    channels (``TrialContext.log_tick``'s): they stay one array until the part is
    written.  Parts are Arrow IPC files (``part-*.arrow``: ~0.1 ms to encode ~100
    columns against ~2.5-5 ms as Parquet, measured), streamed into the final Parquet
    file by :meth:`finish`.
    The column set and each column's type are fixed by the first row: bool -> ``bool``,
    str -> ``string``, any other number (int/float/numpy, or None) -> ``float64``.
    Values are converted when a part is written; a value that does not fit its
    column's type raises ``ValueError`` naming the column (from the next
    ``log``/``flush``/``finish`` when written in the background) and those rows are
    dropped (the next part's ``part_first_row`` shows the hole).

    Flushing (``background=True``, default): see the module docstring — a writer
    thread on its own timer (and whenever ``flush_rows`` rows are buffered), with
    ``log()`` stepping in when the writer is late; every logged row is then in a part
    file within ``flush_interval_s`` even if the caller stops logging.  With
    ``background=False`` the part is written inside ``log()`` once half of
    ``flush_interval_s`` has passed since the last one (or at ``flush_rows``).  An
    explicit :meth:`flush` is always synchronous: when it returns, every row logged
    so far is on disk and fsynced (``rows_flushed == rows_logged``).

    Use as a context manager; leaving it without :meth:`finish` (exception, Ctrl-C)
    flushes what is buffered and leaves the parts for :func:`recover`.
    """

    def __init__(
        self,
        run_dir: Path,
        provenance: dict[str, Any],
        config_yaml: str,
        *,
        flush_interval_s: float = 0.5,
        flush_rows: int = 2000,
        background: bool = True,
        fsync: bool = True,
    ):
        if not (0 < flush_interval_s <= 1.0):
            raise ValueError(f"flush_interval_s must be in (0, 1] s, got {flush_interval_s!r}")
        if int(flush_rows) < 1:
            raise ValueError(f"flush_rows must be >= 1, got {flush_rows!r}")
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        existing = [
            n
            for n in (SUMMARY_FILE, TIMESERIES_FILE, PARTS_DIR, PROVENANCE_FILE)
            if (self.run_dir / n).exists()
        ]
        if existing:
            raise FileExistsError(
                f"{self.run_dir} already holds a trial ({', '.join(existing)}); "
                "refusing to overwrite"
            )
        self._lock = FileLock(self.run_dir / LOCK_FILE)
        if not self._lock.acquire(blocking=False):
            raise TrialInProgressError(
                f"{self.run_dir} is already being recorded by another process"
            )
        self._lock.write_info(f"pid={os.getpid()}\n")

        self.provenance: dict[str, Any] = jsonable(dict(provenance))
        self.config_yaml = str(config_yaml)
        self._flush_interval = float(flush_interval_s)
        self._flush_rows = int(flush_rows)
        self._fsync = fsync
        self._metadata = build_metadata(self.provenance, self.config_yaml, "timeseries")
        self._part_metadata = {k: self._metadata[k] for k in (KIND_KEY, FORMAT_KEY)}
        self._reserve = self.run_dir / RESERVE_FILE
        try:
            atomic_write_text(self.config_yaml, self.run_dir / CONFIG_FILE)
            atomic_write_text(
                json.dumps(self.provenance, indent=2, sort_keys=True) + "\n",
                self.run_dir / PROVENANCE_FILE,
            )
            # held back until the disk fills: then it is room for the summary
            write_file(self._reserve, bytes(RESERVE_BYTES), fsync=fsync)
        except BaseException as e:
            full = is_disk_full(e)
            # on a full disk nothing is recorded: take back what was written, so that no
            # trial folder without rows is left (stats would list it as killed)
            for p in ((self._reserve, self.run_dir / CONFIG_FILE,
                       self.run_dir / PROVENANCE_FILE) if full else (self._reserve,)):
                with contextlib.suppress(OSError):
                    p.unlink()
            self._lock.release()
            if full:
                with contextlib.suppress(OSError):
                    (self.run_dir / LOCK_FILE).unlink()
                raise DiskFullError(
                    f"disk full: no space left on {disk_of(self.run_dir)} to start recording "
                    f"{self.run_dir} (it holds {RESERVE_BYTES // 1024} kB back for the "
                    "summary); nothing was recorded") from e
            raise

        self._parts_dir = self.run_dir / PARTS_DIR
        self._columns: tuple[str, ...] | None = None
        self._kinds: tuple[str, ...] = ()
        self._schema: pa.Schema | None = None
        self._getter: Callable[[Any], tuple] | None = None
        self._t_index: int | None = None
        self._t_of: Callable[[Any], Any] | None = None  # an entry's ``t``
        self._first_t: float | None = None
        self._ncols = 0
        # log_block's columns: head, block (one float array an entry), tail
        self._block_keys: tuple[str, ...] | None = None
        self._n_head = self._n_block = self._n_tail = 0
        self._head_get: Callable[[Any], tuple] = _tuple_getter(())
        self._tail_get: Callable[[Any], tuple] = _tuple_getter(())
        self._bk_get: Callable[[Any], tuple] = _tuple_getter(())
        # appended by the caller's thread, popped by whoever writes (deque ops are atomic):
        # a tuple of the row's values (log), or (head values, block array, tail values)
        self._buf: collections.deque[Any] = collections.deque()
        self._n_logged = 0
        self._n_taken = 0  # rows detached from the buffer (= first row of the next part)
        self._n_flushed = 0  # rows durably on disk (updated by the writer)
        self._parts = 0  # part files written
        self._last_t: float | None = None
        self._t0_wall = time.monotonic()
        self._next_flush = self._t0_wall + self._flush_interval / 2
        self._write_s: collections.deque[float] = collections.deque(maxlen=4)  # recent part writes
        # rows logged before _taken_at are in part files; past _overdue_s, log() writes
        self._taken_at = self._t0_wall
        self._overdue_s = 0.6 * self._flush_interval
        self._overdue = 0
        self._unsynced: collections.deque[Path] = collections.deque()  # parts to fsync
        self._io = threading.Lock()  # one part write at a time, parts numbered in row order
        self._closed = False
        self._finished = False
        self._background = bool(background)
        self._wake = threading.Event()
        self._stopping = False
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        # the first "no space left" (raised once, as DiskFullError); the rows that did
        # not fit stay buffered: written if space comes back, else counted as lost
        self._disk_full: OSError | None = None
        self._pending_events: pa.Table | None = None  # events that did not fit

    # -- hot path -------------------------------------------------------------------

    def log(self, row: Mapping[str, float | int | bool | str]) -> None:
        """Append one control tick.  Cheap; see the class doc for when it is written."""
        getter = self._getter
        if getter is None:
            if self._block_keys is not None and not self._closed:  # columns fixed by log_block
                self._append(self._entry_of(row))
                return
            self._first_row(row)
            return
        try:
            vals = getter(row)
        except KeyError:
            self._raise_mismatch(row)
        if len(row) != self._ncols:
            self._raise_mismatch(row)
        self._append(vals)

    def log_block(self, head: Mapping[str, Any], block_keys: tuple[str, ...],
                  block: np.ndarray, tail: Mapping[str, Any]) -> None:
        """Append the row ``{**head, **dict(zip(block_keys, block)), **tail}`` (the same
        columns, in that order, as :meth:`log` of it), without building it: ``block``
        (one float per key of ``block_keys``, e.g. many sensor channels concatenated)
        stays one array until its part is written.  The recorder keeps ``block``: do not
        change it afterwards.  Pass the same ``block_keys`` tuple every time (it is
        compared by identity first).  Rows logged with :meth:`log` and this method may
        mix: the first row fixes the columns either way."""
        if block_keys is not self._block_keys:
            fresh = self._getter is None and not self._closed
            if fresh and self._block_keys is None and \
                    len({*head, *block_keys, *tail}) == len(head) + len(block_keys) + len(tail):
                self._first_block(head, block_keys, block, tail)
                return
            if not (fresh and self._block_keys is not None and block_keys == self._block_keys):
                # columns fixed by log() (or other block keys), a key twice (the mapping
                # keeps its first place, its last value) or closed: the row as a mapping
                row: dict[str, Any] = dict(head)
                row.update(zip(block_keys, np.asarray(block).tolist(), strict=True))
                row.update(tail)
                self.log(row)
                return
        try:
            h = self._head_get(head)
            t = self._tail_get(tail)
        except KeyError:
            self._raise_block_mismatch(head, block_keys, tail)
        if len(head) != self._n_head or len(tail) != self._n_tail or len(block) != self._n_block:
            self._raise_block_mismatch(head, block_keys, tail, len(block))
        self._append((h, block, t))

    def _append(self, entry: Any) -> None:
        buf = self._buf
        buf.append(entry)
        self._n_logged += 1
        if self._error is not None:
            self._raise_writer_error()
        # on a full disk the rows held back are >= flush_rows: the count would retry the
        # write every tick; the flush period (and the overdue mark) paces the retries
        due = len(buf) >= self._flush_rows and self._disk_full is None
        if self._background:
            if due:
                self._wake.set()
            elif time.monotonic() - self._taken_at > self._overdue_s:
                self._flush_overdue()
        elif due or time.monotonic() >= self._next_flush:
            self._flush_once()  # (not flush(): a full disk is said once, not every row)
            self._raise_writer_error()

    def _fix_columns(self, cols: tuple[str, ...], kinds: tuple[str, ...]) -> None:
        if len(set(cols)) != len(cols):
            raise ValueError("duplicate column names in the first timeseries row")
        self._kinds = kinds
        self._columns = cols
        self._ncols = len(cols)
        types = {_KIND_FLOAT: pa.float64(), _KIND_BOOL: pa.bool_(), _KIND_STR: pa.string()}
        self._schema = pa.schema(
            [pa.field(c, types[k]) for c, k in zip(cols, self._kinds, strict=False)]
        )
        self._t_index = i = cols.index("t") if "t" in cols else None
        self._t_of = None if i is None else operator.itemgetter(i)

    def _first_row(self, row: Mapping[str, Any]) -> None:
        """Fix the columns and their types from the first row, log it, start the writer."""
        if self._closed:
            raise RuntimeError("TrialRecorder is closed")
        if not row:
            raise ValueError("the first timeseries row has no columns")
        cols = tuple(str(k) for k in row)
        self._fix_columns(cols, tuple(_kind_of(c, row[c]) for c in cols))
        if len(cols) == 1:
            k0 = cols[0]
            self._getter = lambda r: (r[k0],)
        else:
            self._getter = operator.itemgetter(*cols)
        if self._t_index is not None:
            with contextlib.suppress(TypeError, ValueError):
                self._first_t = float(row["t"])
        self._start(self._getter(row))

    def _first_block(self, head: Mapping[str, Any], block_keys: tuple[str, ...],
                     block: np.ndarray, tail: Mapping[str, Any]) -> None:
        """:meth:`_first_row` for :meth:`log_block`: the columns are head, block, tail."""
        hk, bk, tk = (tuple(str(k) for k in head), tuple(str(k) for k in block_keys),
                      tuple(str(k) for k in tail))
        if not (hk or bk or tk):
            raise ValueError("the first timeseries row has no columns")
        if len(block) != len(bk):
            raise ValueError(f"log_block: {len(bk)} block keys for {len(block)} values")
        self._fix_columns(hk + bk + tk, tuple(_kind_of(c, head[c]) for c in hk)
                          + (_KIND_FLOAT,) * len(bk) + tuple(_kind_of(c, tail[c]) for c in tk))
        self._block_keys = block_keys
        self._n_head, self._n_block, self._n_tail = len(hk), len(bk), len(tk)
        self._head_get = _tuple_getter(hk)
        self._tail_get = _tuple_getter(tk)
        self._bk_get = _tuple_getter(bk)
        if self._t_index is not None:
            i = self._t_index
            n_h, n_b = len(hk), len(bk)
            part, j = (0, i) if i < n_h else (1, i - n_h) if i < n_h + n_b else \
                (2, i - n_h - n_b)
            self._t_of = lambda e: e[part][j]
            with contextlib.suppress(TypeError, ValueError):
                self._first_t = float(self._t_of((self._head_get(head), block,
                                                  self._tail_get(tail))))
        self._start((self._head_get(head), block, self._tail_get(tail)))

    def _start(self, entry: Any) -> None:
        # Pay the one-off costs (the part encoder's set-up, thread start) before the loop
        # is up to speed rather than in the middle of it.
        with contextlib.suppress(Exception):
            _encode_part(self._batch_table([entry]))
        self._buf.append(entry)
        self._n_logged += 1
        if self._background:
            self._start_writer()  # it writes this first row at once
        elif self._flush_rows <= 1 or time.monotonic() >= self._next_flush:
            self.flush()

    def _entry_of(self, row: Mapping[str, Any]) -> tuple:
        """A mapping row as a :meth:`log_block` entry (columns fixed by log_block)."""
        n = self._n_head + self._n_block + self._n_tail
        try:
            h, b, t = self._head_get(row), self._bk_get(row), self._tail_get(row)
        except KeyError:
            self._raise_mismatch(row)
        if len(row) != n:
            self._raise_mismatch(row)
        try:
            block = np.array(b, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"timeseries row: a float column has a bad value ({e})") from e
        return h, block, t

    def _raise_block_mismatch(self, head: Mapping[str, Any], block_keys: tuple[str, ...],
                              tail: Mapping[str, Any], n_block: int | None = None) -> None:
        if n_block is not None and n_block != len(block_keys):
            raise ValueError(f"log_block: {len(block_keys)} block keys for {n_block} values")
        self._raise_mismatch(dict.fromkeys([*head, *block_keys, *tail]))

    def _raise_mismatch(self, row: Mapping[str, Any]) -> None:
        # only reached with the columns fixed and the recorder open: closing clears the
        # getter, so log() on a closed recorder goes to _first_row, which says so
        cols = set(self._columns or ())
        keys = set(row.keys())
        missing = sorted(cols - keys)
        extra = sorted(map(str, keys - cols))
        parts = []
        if missing:
            parts.append(f"missing {missing}")
        if extra:
            parts.append(f"unexpected {extra}")
        raise ValueError(
            "timeseries row does not match the columns fixed by the first row: "
            + "; ".join(parts or ["?"])
        )

    # -- writing parts ----------------------------------------------------------------

    def _batch_table(self, rows: list[Any]) -> pa.Table:
        assert self._schema is not None and self._columns is not None
        if self._block_keys is None:
            return self._arrays_table(self._columns, self._kinds, zip(*rows, strict=False))
        heads, blocks, tails = zip(*rows, strict=True)
        nh, nb = self._n_head, self._n_block
        try:  # one (n_block, rows) array: each column a contiguous row of it, no copy
            cols = np.ascontiguousarray(np.array(blocks, dtype=np.float64).T)
        except (TypeError, ValueError) as e:
            raise ValueError(f"timeseries block columns: bad values ({e})") from e
        if cols.shape != (nb, len(rows)):
            raise ValueError(f"timeseries block columns: {cols.shape[0]} values a row, "
                             f"{nb} columns")
        return self._arrays_table(
            self._columns, self._kinds,
            [*zip(*heads, strict=False), *cols, *zip(*tails, strict=False)],
            n_head=nh, n_block=nb)

    def _arrays_table(self, names: tuple[str, ...], kinds: tuple[str, ...], columns: Any,
                      n_head: int = 0, n_block: int = 0) -> pa.Table:
        assert self._schema is not None
        arrays = []
        for i, (name, kind, col) in enumerate(zip(names, kinds, columns, strict=False)):
            try:
                if n_head <= i < n_head + n_block:
                    arrays.append(_float_array(col))  # a row of the block: no copy
                elif kind == _KIND_FLOAT:
                    arrays.append(_float_array(np.array(col, dtype=np.float64)))
                elif kind == _KIND_BOOL:  # (from buffers: pa.array imports pandas)
                    col = tuple(col)
                    got = bool_array(col)
                    arrays.append(got if got is not None else pa.array(col, type=pa.bool_()))
                else:
                    col = tuple(col)
                    got = string_array(col)
                    arrays.append(got if got is not None else pa.array(col, type=pa.string()))
            except (TypeError, ValueError, pa.ArrowException) as e:
                raise ValueError(
                    f"timeseries column {name!r} ({self._schema.field(name).type}): bad value ({e})"
                ) from e
        return pa.Table.from_arrays(arrays, schema=self._schema)

    def _period(self) -> float:
        """Wall time between the writer's part writes: the overdue mark less twice the
        recent write time, within [0.2, 0.4] x the promise."""
        iv = self._flush_interval
        recent = max(self._write_s, default=0.0)
        return min(0.4 * iv, max(0.2 * iv, self._overdue_s - 2 * recent))

    def _flush_once(self, *, sync: bool = True) -> None:
        """Detach everything buffered and make it the next part file (under ``_io``);
        then, if ``sync``, fsync the parts written so far (outside ``_io``)."""
        with self._io:
            now = time.monotonic()
            self._next_flush = now + self._period()
            buf = self._buf
            n = len(buf)
            if n == 0:
                self._taken_at = now  # every row logged before now is on disk
            else:
                rows = [buf.popleft() for _ in range(n)]
                first_row = self._n_taken
                self._n_taken += n
                table = self._batch_table(rows)  # a bad batch raises here and is dropped
                index = self._parts + 1
                # the provenance and config (~35 kB with a trial's config) in the first
                # part only: the readers take them from it, or from the folder's files
                md = dict(self._metadata) if index == 1 else dict(self._part_metadata)
                md[PART_INDEX_KEY] = str(index)
                md[PART_WALL_KEY] = repr(now - self._t0_wall)
                md[PART_FIRST_ROW_KEY] = str(first_row)
                if self._first_t is not None and math.isfinite(self._first_t):
                    md[FIRST_T_KEY] = repr(self._first_t)
                path = self._parts_dir / part_name(index)
                try:
                    self._parts_dir.mkdir(exist_ok=True)
                    write_visible(table.replace_schema_metadata(md), path, encode=_encode_part)
                except OSError as e:
                    if not is_disk_full(e):
                        raise  # the batch is dropped (the next part's first row shows it)
                    # the rows go back to the head of the buffer, in order (only writers
                    # pop, and they hold _io): on disk later, or counted as lost
                    self._n_taken -= n
                    buf.extendleft(reversed(rows))
                    self._taken_at = now  # log() retries after the overdue mark, not every tick
                    first = self._disk_full is None
                    self._disk_full = self._disk_full or e
                    if first:  # said once; the caller is stopping the trial
                        raise DiskFullError(self._disk_full_text()) from e
                    return
                self._parts = index
                if self._t_of is not None:
                    with contextlib.suppress(TypeError, ValueError):
                        self._last_t = float(self._t_of(rows[-1]))
                self._n_flushed += n
                self._taken_at = now
                if self._fsync:
                    self._unsynced.append(path)
                self._write_s.append(time.monotonic() - now)
        if sync:
            self._sync_parts()

    def _sync_parts(self) -> None:
        """fsync the part files written but not yet synced, then their folder."""
        synced = False
        while True:
            try:
                path = self._unsynced.popleft()
            except IndexError:
                break
            with contextlib.suppress(OSError):  # gone: consolidated already
                fd = os.open(path, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
                synced = True
        if synced:
            fsync_dir(self._parts_dir)

    def _flush_overdue(self) -> None:
        """The writer thread is late (starved of CPU or of the GIL, or in a slow fsync):
        write the part here, leaving its fsync to the writer, so the promise holds."""
        self._overdue += 1
        self._raise_writer_error()
        self._flush_once(sync=False)  # the writer fsyncs it when it next wakes

    def _raise_writer_error(self) -> None:
        err, self._error = self._error, None
        if err is not None:
            raise err

    def _start_writer(self) -> None:
        self._stopping = False
        self._thread = threading.Thread(
            target=self._writer_loop, name=f"ramiel-lab-writer:{self.run_dir.name}", daemon=True
        )
        self._next_flush = self._taken_at = time.monotonic()  # the first part at once
        self._wake.set()
        self._thread.start()

    def _writer_loop(self) -> None:
        wake = self._wake
        while True:
            wake.wait(max(0.0, self._next_flush - time.monotonic()))
            wake.clear()
            if self._stopping:
                return  # the caller's own flush() writes what is left
            try:
                self._flush_once()
            except BaseException as e:  # noqa: BLE001 - surfaced on the caller's thread
                if self._error is None:
                    self._error = e

    def _stop_writer(self) -> None:
        if self._thread is not None:
            self._stopping = True
            self._wake.set()
            self._thread.join()
            self._thread = None

    def flush(self) -> None:
        """Write everything logged so far to disk (synchronous, atomic part files).

        Raises a conversion error of an earlier background batch, if any, and
        :class:`DiskFullError` while rows do not fit on the disk (they stay buffered).
        """
        self._raise_writer_error()
        self._flush_once()  # waits for a part the writer is writing, then writes the rest
        self._raise_writer_error()
        if self._disk_full is not None and self._buf:
            raise DiskFullError(self._disk_full_text())

    # -- a full disk ----------------------------------------------------------------

    def _disk_full_text(self) -> str:
        return (f"disk full: no space left on {disk_of(self.run_dir)} while recording "
                f"{self.run_dir}")

    def _free_reserve(self) -> None:
        with contextlib.suppress(OSError):
            self._reserve.unlink()

    def _lost_rows(self) -> tuple[int, float, float | None]:
        """(rows still buffered: lost if not written now, the trial time they cover
        (NaN if unknown), ``t`` of the last row on disk)."""
        rows = list(self._buf)
        seconds = math.nan
        t_of = self._t_of
        if rows and t_of is not None:
            with contextlib.suppress(TypeError, ValueError):
                t = [float(t_of(r)) for r in rows]
                dt = (t[-1] - t[0]) / (len(t) - 1) if len(t) > 1 else 0.0
                seconds = t[-1] - t[0] + dt
        return len(rows), seconds, self._last_t

    # -- other files ----------------------------------------------------------------

    def write_events(self, events: pd.DataFrame | Mapping[str, Any] | list[dict]) -> None:
        """(Re)write ``events.parquet`` (atomic).  Must hold EVENT_COLUMNS; may be empty.

        Can be called again as hops happen (it rewrites the whole small file), so
        the events up to the last call survive a crash.
        """
        self._check_open()
        table = events_table(events, build_metadata(self.provenance, self.config_yaml, "events"))
        try:
            atomic_write_table(table, self.run_dir / EVENTS_FILE, fsync=self._fsync)
        except OSError as e:
            if not is_disk_full(e):
                raise
            # the summary comes first: finish() writes them after it, if they fit
            self._disk_full = self._disk_full or e
            self._pending_events = table
            return
        self._pending_events = None

    def finish(self, summary: Mapping[str, Any]) -> Path:
        """Write summary.parquet and the consolidated timeseries.parquet; return run_dir.

        ``summary`` must have ``status`` (one of STATUSES).  The identity columns
        (trial_id, trial, backend, seed, series_id, calibration_id) default to the
        provenance's values (and must agree with them; trial_id, trial and backend
        must be known); ``status_reason`` and the other missing SUMMARY_COLUMNS
        become null/NaN, except ``duration_s`` (defaults to the last logged ``t``)
        and ``wall_time_s`` (defaults to the wall time since the recorder started).
        Extra keys become extra columns after SUMMARY_COLUMNS.  A summary that does
        not validate raises ``ValueError`` with nothing written and the recorder
        still open.
        """
        self._check_open()
        wall = time.monotonic() - self._t0_wall
        md = build_metadata(self.provenance, self.config_yaml, "summary")
        with contextlib.suppress(DiskFullError):  # handled below, rows counted
            self.flush()  # after this, _last_t is the last logged t
        defaults = {"duration_s": self._last_t, "wall_time_s": wall}
        table = summary_table(summary, self.provenance, md, defaults=defaults)  # validates
        self._stop_writer()  # from here only this thread writes parts
        if self._disk_full is not None:
            self._free_reserve()  # room for the rows held back and the summary
            # the marker first, while the freed room is certain to hold its few bytes: it
            # keeps rows_logged, so recover can count the rows lost whatever fits after it
            self._write_disk_full_marker(summary_ok=False)
            with contextlib.suppress(DiskFullError):
                self.flush()
        # from here the buffer holds exactly the rows not on disk
        if self._disk_full is not None:
            table = self._disk_full_summary(summary, md, defaults)
        # order matters for crash safety: the summary (the real status) first, then the
        # timeseries; a crash in between is repaired by recover() without losing either.
        summary_ok = self._write_unless_full(
            lambda: atomic_write_table(table, self.run_dir / SUMMARY_FILE, fsync=self._fsync))
        if self._pending_events is not None:
            events = self._pending_events
            if self._write_unless_full(lambda: atomic_write_table(
                    events, self.run_dir / EVENTS_FILE, fsync=self._fsync)):
                self._pending_events = None
        self._free_reserve()  # the summary is written: give its room to the timeseries
        merged = self._write_unless_full(lambda: consolidate_timeseries(
            self.run_dir, self._metadata, schema=self._schema, fsync=self._fsync))
        self._finished = summary_ok and merged
        with contextlib.suppress(OSError):  # a finished folder needs no liveness marker
            (self.run_dir / LOCK_FILE).unlink()
        if self._disk_full is not None:
            self._write_disk_full_marker(summary_ok)  # the final word, if it fits
        self._release()
        if self._disk_full is not None:
            status = table.column("status")[0].as_py()
            raise DiskFullError(self._disk_full_report(summary_ok, merged, status)) \
                from self._disk_full
        return self.run_dir

    def _write_unless_full(self, write: Callable[[], Any]) -> bool:
        """Run ``write``; False (and the disk noted full) if the disk is full."""
        try:
            write()
        except OSError as e:
            if not is_disk_full(e):
                raise
            self._disk_full = self._disk_full or e
            return False
        return True

    def _disk_full_summary(self, summary: Mapping[str, Any], md: dict[str, str],
                           defaults: Mapping[str, Any]) -> pa.Table:
        """The summary with the rows the full disk lost (GAP_COLUMNS, as a recovered
        summary counts them) and the disk named in ``status_reason``."""
        lost, seconds, t_before = self._lost_rows()
        disk = disk_of(self.run_dir)
        if lost:
            where = f" after t={t_before:.3f} s" if t_before is not None else ""
            span = f", {seconds:.3f} s" if math.isfinite(seconds) else ""
            text = f"{lost} rows{span}{where} not recorded (no space left on {disk})"
        else:
            text = f"no space left on {disk}; every row recorded"
        out = dict(summary)
        reason = out.get("status_reason") or ""
        out["status_reason"] = f"{reason}; {text}" if reason else text
        if lost and out.get("status") == "completed":  # rows missing: not a clean record
            out["status"] = "fault"
        out.update(data_gap_s=seconds if lost else 0.0, data_gap_rows=lost, data_gap_parts=0)
        if lost:  # what recover and stats show as DATA MISSING
            md = {**md, GAP_KEY: text}
        return summary_table(out, self.provenance, md, defaults=defaults,
                             extra_schema=GAP_SCHEMA)

    def _write_disk_full_marker(self, summary_ok: bool) -> None:
        """Tell ``recover`` how the recording ended (a few bytes; best effort)."""
        lost, seconds, t_before = self._lost_rows()
        info = {"disk": disk_of(self.run_dir), "error": str(self._disk_full),
                "rows_logged": self._n_logged, "rows_lost": lost,
                "lost_s": seconds if math.isfinite(seconds) else None,
                "t_before": t_before, "summary_written": summary_ok}
        path = self.run_dir / DISK_FULL_FILE
        try:
            atomic_write_text(json.dumps(info) + "\n", path)
        except OSError:  # an earlier marker stays (atomic); else an empty one still says
            if not path.exists():  # how the recording ended (it needs no data block)
                with contextlib.suppress(OSError):
                    write_file(path, b"", fsync=False)

    def _disk_full_report(self, summary_ok: bool, merged: bool, status: str) -> str:
        lost = len(self._buf)
        bits = [self._disk_full_text()]
        if summary_ok:
            bits.append(f"summary written (status {status}" +
                        (f", {lost} rows not recorded counted in it)" if lost else ")"))
        else:
            bits.append("the summary could not be written" +
                        (f" ({lost} rows not recorded)" if lost else ""))
        if self._pending_events is not None:
            bits.append("events not written")
        if not (summary_ok and merged):
            bits.append(f"free some space, then run `ramiel-lab recover {self.run_dir}` to "
                        "complete the folder")
        return "; ".join(bits)

    # -- lifecycle ------------------------------------------------------------------

    @property
    def rows_logged(self) -> int:
        """Rows passed to :meth:`log` so far."""
        return self._n_logged

    @property
    def rows_flushed(self) -> int:
        """Rows in complete part files so far (what survives a SIGKILL now)."""
        return self._n_flushed

    @property
    def parts_written(self) -> int:
        """Part files written so far."""
        return self._parts

    @property
    def overdue_flushes(self) -> int:
        """Parts :meth:`log` wrote itself because the writer thread was late."""
        return self._overdue

    @property
    def finished(self) -> bool:
        return self._finished

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("TrialRecorder is closed")

    def _release(self) -> None:
        self._closed = True
        self._getter = None  # log() after close goes to _first_row, which raises
        if self._block_keys is not None:  # log_block() after close goes to log()
            self._block_keys = _CLOSED_KEYS
        try:
            self._stop_writer()
        finally:
            self._free_reserve()
            self._lock.release()

    def close(self) -> None:
        """Flush what is buffered and release the folder; without finish() the parts stay
        for recover()."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._release()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._closed:
            return
        if exc_type is None:
            self.close()
            return
        try:
            self.flush()
        except Exception as e:  # noqa: BLE001 - do not hide the original exception
            warnings.warn(
                f"TrialRecorder: final flush failed while handling {exc_type.__name__}: {e}",
                stacklevel=2,
            )
        finally:
            self._release()
