"""The trial recorder piece by piece (no simulator, no subprocess): arguments, the files
it writes at start, column typing, part files and their metadata read back with plain
pyarrow, finish / close / exceptions, atomic writes and consolidation.
Inline flushing (``background=False``) unless the writer thread is what is tested."""

from __future__ import annotations

import json
import math
import os
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ramiel_lab.results import TrialInProgressError, TrialRecorder, recorder, recover
from ramiel_lab.results.readers import read_part_table, read_parts_view

PROV = {"trial_id": "t-1", "trial": "continuous_hop", "backend": "mujoco", "seed": 7,
        "series_id": None, "calibration_id": "cal-1"}
CFG = "seed: 7\n"


def _rec(run: Path, **kw) -> TrialRecorder:
    kw.setdefault("background", False)
    kw.setdefault("fsync", False)
    kw.setdefault("flush_rows", 10_000)
    kw.setdefault("flush_interval_s", 1.0)
    return TrialRecorder(run, PROV, CFG, **kw)


def _parts(run: Path) -> list[Path]:
    return sorted((run / "timeseries.parts").glob("part-*.arrow"))


# ---------------------------------------------------------------------------- arguments


@pytest.mark.parametrize("iv", [0.0, -0.5, 1.0001, float("nan")])
def test_flush_interval_must_be_within_one_second(tmp_path, iv):
    with pytest.raises(ValueError, match=r"flush_interval_s must be in \(0, 1\] s"):
        _rec(tmp_path / "r", flush_interval_s=iv)
    assert not (tmp_path / "r").exists()


def test_argument_edges_are_accepted(tmp_path):
    _rec(tmp_path / "a", flush_interval_s=1.0).close()
    _rec(tmp_path / "b", flush_interval_s=1e-3).close()
    _rec(tmp_path / "c", flush_rows=1).close()
    with pytest.raises(ValueError, match=r"^flush_rows must be >= 1, got 0$"):
        _rec(tmp_path / "d", flush_rows=0)


def test_start_writes_config_and_provenance_and_holds_the_lock(tmp_path):
    run = tmp_path / "deep" / "run"
    prov = dict(PROV, seed=np.int64(7), path=Path("/x"))
    rec = TrialRecorder(run, prov, CFG, background=False)
    assert (run / "config.yaml").read_text() == CFG
    text = (run / "provenance.json").read_text()
    assert json.loads(text) == dict(PROV, path="/x")
    assert text.endswith("}\n") and text.index('"backend"') < text.index('"trial_id"')
    assert (run / ".ramiel_lab.lock").read_text() == f"pid={os.getpid()}\n"
    assert rec.provenance["seed"] == 7 and type(rec.provenance["seed"]) is int
    with pytest.raises(TrialInProgressError, match="already being recorded by another process"):
        # the folder holds no trial files yet other than these two ... a second recorder
        # on the same folder is refused by the lock (files checked first: remove them)
        (run / "provenance.json").unlink()
        TrialRecorder(run, PROV, CFG)
    rec.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep"]


@pytest.mark.parametrize("existing", ["summary.parquet", "timeseries.parquet",
                                      "timeseries.parts", "provenance.json"])
def test_refuses_a_folder_that_holds_a_trial(tmp_path, existing):
    run = tmp_path / "run"
    run.mkdir()
    (run / existing).mkdir() if existing == "timeseries.parts" else (run / existing).write_text("")
    with pytest.raises(FileExistsError, match=rf" already holds a trial \({existing}\); "
                                              "refusing to overwrite"):
        _rec(run)
    assert not (run / ".ramiel_lab.lock").exists()


def test_a_folder_with_only_a_config_can_be_recorded(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("old")
    _rec(run).close()
    assert (run / "config.yaml").read_text() == CFG


# ---------------------------------------------------------------------------- columns


def test_first_row_fixes_columns_and_types(tmp_path):
    run = tmp_path / "run"
    with _rec(run) as rec:
        rec.log({"t": 0, "phase": "stance", "ok": True, "n": None, "f": np.float32(0.5),
                 "i": np.int64(3), "b": np.bool_(False)})
        rec.log({"t": 0.25, "phase": "flight", "ok": False, "n": 1, "f": 1.5, "i": 4,
                 "b": True})
        rec.finish({"status": "completed"})
    ts = pq.read_table(run / "timeseries.parquet")
    assert ts.column_names == ["t", "phase", "ok", "n", "f", "i", "b"]
    types = {f.name: f.type for f in ts.schema}
    assert types == {"t": pa.float64(), "phase": pa.string(), "ok": pa.bool_(),
                     "n": pa.float64(), "f": pa.float64(), "i": pa.float64(), "b": pa.bool_()}
    rows = ts.to_pylist()
    assert math.isnan(rows[0].pop("n"))  # None in a float column is NaN (not a null)
    rows[0]["n"] = None
    assert rows == [
        {"t": 0.0, "phase": "stance", "ok": True, "n": None, "f": 0.5, "i": 3.0, "b": False},
        {"t": 0.25, "phase": "flight", "ok": False, "n": 1.0, "f": 1.5, "i": 4.0, "b": True}]


def test_single_column_rows(tmp_path):
    run = tmp_path / "run"
    with _rec(run) as rec:
        rec.log({"t": 0.0})
        rec.log({"t": 0.5})
        with pytest.raises(ValueError, match=r"unexpected \['x'\]"):
            rec.log({"t": 1.0, "x": 1.0})
        with pytest.raises(ValueError, match=r"missing \['t'\]; unexpected \['u'\]"):
            rec.log({"u": 1.0})
        rec.finish({"status": "completed"})
    assert pq.read_table(run / "timeseries.parquet").column("t").to_pylist() == [0.0, 0.5]
    assert pq.read_table(run / "summary.parquet").column("duration_s").to_pylist() == [0.5]


def test_bad_first_rows(tmp_path):
    with _rec(tmp_path / "a") as rec:
        with pytest.raises(ValueError, match=r"^the first timeseries row has no columns$"):
            rec.log({})
        with pytest.raises(ValueError, match=r"^duplicate column names in the first timeseries "
                                             "row$"):
            rec.log({1: 0.0, "1": 1.0})  # both are column "1"
        with pytest.raises(TypeError, match=r"timeseries column 'q': value \[1, 2\] of type list "
                                            "is not a float, int, bool or str"):
            rec.log({"t": 0.0, "q": [1, 2]})
        assert rec.rows_logged == 0


def test_a_value_that_does_not_fit_its_column_drops_its_batch(tmp_path):
    run = tmp_path / "run"
    rec = _rec(run)
    rec.log({"t": 0.0, "x": 1.0, "s": "a", "ok": True})
    rec.flush()
    rec.log({"t": 0.25, "x": "oops", "s": "b", "ok": True})
    with pytest.raises(ValueError, match=r"timeseries column 'x' \(double\): bad value"):
        rec.flush()
    rec.log({"t": 0.5, "x": 2.0, "s": 3, "ok": True})
    with pytest.raises(ValueError, match=r"column 's' \(string\)"):
        rec.flush()
    rec.log({"t": 0.75, "x": 3.0, "s": "d", "ok": True})
    rec.flush()
    rec.close()
    parts = [read_part_table(p) for p in _parts(run)]
    assert [p.column("t").to_pylist() for p in parts] == [[0.0], [0.75]]
    # the second part says where it starts: rows 1 and 2 are the hole
    assert [p.schema.metadata[b"ramiel_lab.part_first_row"] for p in parts] == [b"0", b"3"]
    assert rec.rows_logged == 4 and rec.rows_flushed == 2


# ---------------------------------------------------------------------------- parts


def test_parts_and_their_metadata(tmp_path):
    run = tmp_path / "run"
    rec = _rec(run, flush_rows=3)
    for k in range(7):
        rec.log({"t": 0.5 + k * 0.25, "x": float(k)})
    # a part at every 3 rows; the 7th row is still buffered
    assert rec.parts_written == 2 and rec.rows_flushed == 6 and rec.rows_logged == 7
    rec.flush()
    assert rec.parts_written == 3 and rec.rows_flushed == 7
    parts = _parts(run)
    assert [p.name for p in parts] == ["part-000001.arrow", "part-000002.arrow",
                                       "part-000003.arrow"]
    tabs = [read_part_table(p) for p in parts]
    assert [t.column("x").to_pylist() for t in tabs] == [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0], [6.0]]
    md = [t.schema.metadata for t in tabs]
    assert [m[b"ramiel_lab.part_index"] for m in md] == [b"1", b"2", b"3"]
    assert [m[b"ramiel_lab.part_first_row"] for m in md] == [b"0", b"3", b"6"]
    assert all(m[b"ramiel_lab.first_t"] == b"0.5" for m in md)
    walls = [float(m[b"ramiel_lab.part_wall_elapsed_s"]) for m in md]
    assert walls == sorted(walls) and 0 <= walls[0] < 60
    assert all(m[b"ramiel_lab.kind"] == b"timeseries" for m in md)
    assert all(m[b"ramiel_lab.format_version"] == b"1" for m in md)
    # the provenance and config in the first part only (~35 kB with a trial's config)
    assert md[0][b"ramiel_lab.trial_id"] == b"t-1" and md[0][b"ramiel_lab.config"] == CFG.encode()
    assert json.loads(md[0][b"ramiel_lab.provenance"]) == PROV
    assert not any(b"ramiel_lab.config" in m or b"ramiel_lab.provenance" in m or
                   b"ramiel_lab.trial_id" in m for m in md[1:])
    rec.flush()  # nothing buffered: no empty part
    assert rec.parts_written == 3 and len(_parts(run)) == 3
    rec.close()
    assert not any(p.name.endswith(".tmp") for p in (run / "timeseries.parts").iterdir())


def test_no_first_t_without_a_time_column(tmp_path):
    run = tmp_path / "run"
    with _rec(run) as rec:
        rec.log({"x": 1.0})
        rec.flush()
        md = read_part_table(_parts(run)[0]).schema.metadata
        assert b"ramiel_lab.first_t" not in md
        rec.finish({"status": "completed"})
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert s["duration_s"] is None  # no t: no default duration


def test_inline_flush_after_half_the_interval(tmp_path, monkeypatch):
    clock = [1000.0]
    monkeypatch.setattr(recorder.time, "monotonic", lambda: clock[0])
    run = tmp_path / "run"
    rec = _rec(run, flush_interval_s=1.0)
    rec.log({"t": 0.0})
    assert rec.parts_written == 0  # not yet: 0.5 s after the start
    clock[0] += 0.49
    rec.log({"t": 0.25})
    assert rec.parts_written == 0
    clock[0] += 0.01
    rec.log({"t": 0.5})
    assert rec.parts_written == 1 and rec.rows_flushed == 3
    rec.close()


def test_flush_rows_one_writes_the_first_row_at_once(tmp_path):
    rec = _rec(tmp_path / "run", flush_rows=1)
    rec.log({"t": 0.0})
    assert rec.rows_flushed == 1 and rec.parts_written == 1
    rec.close()


def test_background_writer_writes_the_first_row_and_reports_errors(tmp_path):
    run = tmp_path / "run"
    rec = TrialRecorder(run, PROV, CFG, flush_interval_s=0.05, fsync=False)
    rec.log({"t": 0.0, "x": 1.0})
    rec.log({"t": 0.25, "x": "bad"})
    # the writer converts the batch and fails; the error reaches the caller later
    with pytest.raises(ValueError, match="'x'"):
        for _ in range(500):
            rec.log({"t": 0.5, "x": 1.0})
            time.sleep(0.01)
    rec.close()
    assert rec.rows_flushed >= 1


# ---------------------------------------------------------------------------- finish


def test_finish_writes_summary_and_timeseries_and_lets_go(tmp_path):
    run = tmp_path / "run"
    rec = _rec(run, flush_rows=2)
    for k in range(5):
        rec.log({"t": k * 0.25, "x": float(k)})
    rec.write_events([dict(hop=1, liftoff_t=0.25, touchdown_t=0.75, takeoff_cog_height_m=0.5,
                           apex_cog_height_m=0.75, cog_jump_height_m=0.25)])
    assert rec.finished is False and rec.overdue_flushes == 0
    assert rec.finish({"status": "completed", "hop_count": 1}) == run
    assert rec.finished
    assert sorted(p.name for p in run.iterdir()) == ["config.yaml", "events.parquet",
                                                      "provenance.json", "summary.parquet",
                                                      "timeseries.parquet"]
    ts = pq.read_table(run / "timeseries.parquet")
    assert ts.column("x").to_pylist() == [0.0, 1.0, 2.0, 3.0, 4.0]
    md = ts.schema.metadata
    assert md[b"ramiel_lab.kind"] == b"timeseries" and b"ramiel_lab.part_index" not in md
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert s["duration_s"] == 1.0 and s["hop_count"] == 1 and s["trial_id"] == "t-1"
    assert 0 < s["wall_time_s"] < 60
    ev = pq.read_table(run / "events.parquet")
    assert ev.column("hop").to_pylist() == [1]
    assert ev.schema.metadata[b"ramiel_lab.kind"] == b"events"
    with pytest.raises(RuntimeError, match=r"^TrialRecorder is closed$"):
        rec.log({"t": 2.0, "x": 0.0})
    with pytest.raises(RuntimeError, match=r"^TrialRecorder is closed$"):
        rec.write_events([])
    with pytest.raises(RuntimeError, match=r"^TrialRecorder is closed$"):
        rec.finish({"status": "completed"})
    rec.close()  # harmless
    # a new recorder may not reuse it
    with pytest.raises(FileExistsError):
        _rec(run)


def test_an_invalid_summary_writes_nothing_and_keeps_the_recorder(tmp_path):
    run = tmp_path / "run"
    rec = _rec(run)
    rec.log({"t": 0.0})
    with pytest.raises(ValueError, match="summary status"):
        rec.finish({"status": "great"})
    assert not (run / "summary.parquet").exists() and not rec.finished
    rec.log({"t": 0.25})
    rec.finish({"status": "fell", "duration_s": 9.0, "wall_time_s": 8.0})
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert (s["status"], s["duration_s"], s["wall_time_s"]) == ("fell", 9.0, 8.0)
    assert pq.read_table(run / "timeseries.parquet").num_rows == 2


def test_close_and_exit_leave_the_parts_for_recovery(tmp_path):
    run = tmp_path / "run"
    with _rec(run) as rec:
        rec.log({"t": 0.0})
        rec.log({"t": 0.25})
    assert rec.rows_flushed == 2 and len(_parts(run)) == 1
    assert not (run / "summary.parquet").exists() and not (run / "timeseries.parquet").exists()
    assert (run / ".ramiel_lab.lock").exists()  # what a killed recorder leaves, too
    run2 = tmp_path / "run2"
    with pytest.raises(KeyError), _rec(run2) as rec2:
        rec2.log({"t": 0.0})
        raise KeyError("boom")
    assert rec2.rows_flushed == 1 and len(_parts(run2)) == 1
    with pytest.raises(RuntimeError, match="closed"):
        rec2.log({"t": 0.0})


def test_a_failing_final_flush_warns_and_keeps_the_original_error(tmp_path):
    run = tmp_path / "run"
    with pytest.warns(UserWarning, match=r"final flush failed while handling KeyError") as w, \
            pytest.raises(KeyError, match="original"), _rec(run) as rec:
        rec.log({"t": 0.0, "x": 1.0})
        rec.log({"t": 0.25, "x": "bad"})
        raise KeyError("original")
    # attributed to the caller's with statement, not to the recorder's own code (under
    # mutmut a trampoline frame sits in between, so the caller's file is not checked)
    assert Path(w[0].filename).name != "recorder.py"
    with pytest.raises(RuntimeError, match="closed"):
        rec.log({"t": 0.0, "x": 1.0})


# ---------------------------------------------------------------------------- helpers


def test_atomic_write_table_leaves_no_temp_file(tmp_path, monkeypatch):
    p = tmp_path / "f.parquet"
    recorder.atomic_write_table(pa.table({"a": [1]}), p)
    assert pq.read_table(p).column("a").to_pylist() == [1]
    recorder.atomic_write_table(pa.table({"a": [2]}), p, fsync=False)
    assert pq.read_table(p).column("a").to_pylist() == [2]

    def boom(a, b):
        raise OSError("disk full")

    monkeypatch.setattr(recorder.os, "replace", boom)
    for write in (lambda: recorder.atomic_write_table(pa.table({"a": [3]}), p),
                  lambda: recorder.write_visible(pa.table({"a": [3]}), p),
                  lambda: recorder.atomic_write_text("x", tmp_path / "t.txt")):
        with pytest.raises(OSError, match="disk full"):
            write()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["f.parquet"]  # old file kept
    assert pq.read_table(p).column("a").to_pylist() == [2]


def test_tmp_name_is_hidden_and_marked(tmp_path):
    n = recorder.tmp_name(tmp_path / "summary.parquet")
    assert n == tmp_path / f".summary.parquet.{os.getpid()}.tmp"


def test_file_lock(tmp_path):
    a, b = recorder.FileLock(tmp_path / "l"), recorder.FileLock(tmp_path / "l")
    assert a.acquire(blocking=False) and not b.acquire(blocking=False)
    a.write_info("one\n")
    a.write_info("two\n")
    assert (tmp_path / "l").read_text() == "two\n"
    a.release()
    a.release()  # twice is harmless
    assert b.acquire(blocking=True)
    b.release()


def test_consolidate_sets_bad_parts_aside(tmp_path):
    run = tmp_path / "run"
    rec = _rec(run, flush_rows=2)
    for k in range(6):
        rec.log({"t": k * 0.25})
    rec.close()
    (run / "timeseries.parts" / "part-000002.arrow").write_bytes(b"junk")
    n_parts, n_rows, bad, wrote = recorder.consolidate_timeseries(run, None, fsync=False)
    assert (n_parts, n_rows, [p.name for p in bad], wrote) == (2, 4, ["part-000002.arrow"],
                                                               True)
    assert (run / "timeseries.corrupt" / "part-000002.arrow").read_bytes() == b"junk"
    assert not (run / "timeseries.parts").exists()
    t = pq.read_table(run / "timeseries.parquet")
    assert t.column("t").to_pylist() == [0.0, 0.25, 1.0, 1.25]
    assert t.schema.metadata[b"ramiel_lab.trial_id"] == b"t-1"
    # again: the final file is current; nothing is rewritten
    assert recorder.consolidate_timeseries(run, None) == (0, 4, [], False)
    assert read_parts_view(run).final_is_current


def test_consolidate_without_parts_writes_an_empty_timeseries(tmp_path):
    run = tmp_path / "run"
    _rec(run).close()  # no row logged
    schema = pa.schema([pa.field("t", pa.float64()), pa.field("x", pa.float64())])
    # metadata from the folder (provenance.json, config.yaml)
    assert recorder.consolidate_timeseries(run, None, schema=schema) == (0, 0, [], True)
    t = pq.read_table(run / "timeseries.parquet")
    assert t.column_names == ["t", "x"] and t.num_rows == 0
    assert t.schema.metadata[b"ramiel_lab.config"] == CFG.encode()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        recorder.fsync_dir(run)


def test_a_closed_recorder_refuses_rows_of_the_old_columns_too(tmp_path):
    rec = _rec(tmp_path / "run")
    rec.log({"t": 0.0, "x": 1.0})
    rec.close()
    for row in ({"t": 0.25, "x": 1.0}, {"t": 0.25}):
        with pytest.raises(RuntimeError, match=r"^TrialRecorder is closed$"):
            rec.log(row)


def test_row_mismatch_message(tmp_path):
    with _rec(tmp_path / "run") as rec:
        rec.log({"t": 0.0, "a": 1.0})
        with pytest.raises(ValueError, match=r"^timeseries row does not match the columns fixed "
                                             r"by the first row: missing \['a'\]$"):
            rec.log({"t": 0.25})
        with pytest.raises(ValueError, match=r"^timeseries row does not match the columns fixed "
                                             r"by the first row: unexpected \['b'\]$"):
            rec.log({"t": 0.25, "a": 1.0, "b": 2.0})


class _Clock:
    def __init__(self, now: float = 0.0):
        self.now = now

    def __call__(self) -> float:
        return self.now


def test_log_writes_the_part_itself_once_the_oldest_row_is_overdue(tmp_path, monkeypatch):
    """The writer thread never runs here (a stand-in that returns at once): past
    0.6 x flush_interval_s since the last part, log() writes the next one itself."""
    clock = _Clock(0.0)
    monkeypatch.setattr(recorder.time, "monotonic", clock)
    monkeypatch.setattr(TrialRecorder, "_writer_loop", lambda self: None)
    rec = TrialRecorder(tmp_path / "run", PROV, CFG, flush_interval_s=0.5, fsync=False)
    rec.log({"t": 0.0})  # the first row; the (absent) writer would write it
    assert rec.parts_written == 0
    clock.now = 0.3  # exactly 0.6 x 0.5 s: not yet overdue
    rec.log({"t": 0.25})
    assert rec.parts_written == 0 and rec.overdue_flushes == 0
    clock.now = 0.3125
    rec.log({"t": 0.5})
    assert rec.parts_written == 1 and rec.rows_flushed == 3 and rec.overdue_flushes == 1
    clock.now = 0.5
    rec.log({"t": 0.75})  # 0.1875 s after that part: not overdue
    assert rec.parts_written == 1
    clock.now = 0.625
    rec.log({"t": 1.0})
    assert rec.parts_written == 2 and rec.rows_flushed == 5 and rec.overdue_flushes == 2
    rec.close()


def test_writer_period_follows_recent_write_times(tmp_path, monkeypatch):
    """Every 0.2-0.4 x flush_interval_s: the overdue mark (0.6 x) less twice the slowest
    recent part write."""
    clock = _Clock(100.0)
    monkeypatch.setattr(recorder.time, "monotonic", clock)
    rec = _rec(tmp_path / "run", flush_interval_s=0.5)
    assert rec._period() == pytest.approx(0.2)  # min(0.4 x, 0.6 x - 0)
    rec.log({"t": 0.0})
    rec.flush()  # the clock stands still: a write of 0 s
    assert list(rec._write_s) == [0.0]
    assert rec._period() == pytest.approx(0.2)
    rec._write_s.append(0.075)
    assert rec._period() == pytest.approx(0.15)  # 0.3 - 2 x 0.075
    rec._write_s.append(0.2)
    assert rec._period() == pytest.approx(0.1)  # at least 0.2 x
    rec.close()


def test_default_flush_rows_is_2000(tmp_path, monkeypatch):
    monkeypatch.setattr(recorder.time, "monotonic", _Clock(0.0))  # no time-based flush
    rec = TrialRecorder(tmp_path / "run", PROV, CFG, background=False, fsync=False)
    for k in range(1999):
        rec.log({"t": float(k)})
    assert rec.parts_written == 0
    rec.log({"t": 1999.0})
    assert rec.parts_written == 1 and rec.rows_flushed == 2000
    rec.close()


def test_first_row_at_half_the_interval_is_written_at_once(tmp_path, monkeypatch):
    clock = _Clock(10.0)
    monkeypatch.setattr(recorder.time, "monotonic", clock)
    rec = _rec(tmp_path / "run", flush_interval_s=0.5)
    clock.now = 10.25  # exactly flush_interval_s / 2 after the start
    rec.log({"t": 0.0})
    assert rec.parts_written == 1
    rec.close()


def test_provenance_json_is_one_field_per_line(tmp_path):
    run = tmp_path / "run"
    _rec(run).close()
    lines = (run / "provenance.json").read_text().splitlines()
    assert lines[0] == "{" and lines[-1] == "}" and len(lines) == len(PROV) + 2


def test_refusal_names_every_trial_file(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.parquet").write_text("")
    (run / "provenance.json").write_text("")
    with pytest.raises(FileExistsError, match=r" already holds a trial \(summary.parquet, "
                                              r"provenance.json\); refusing to overwrite$"):
        _rec(run)


def test_odd_time_columns(tmp_path):
    run = tmp_path / "run"
    with _rec(run) as rec:  # t unknown in the first and the last row
        rec.log({"t": None, "x": 1.0})
        rec.log({"t": 0.5, "x": 1.0})
        rec.log({"t": None, "x": 1.0})
        rec.flush()
        assert b"ramiel_lab.first_t" not in read_part_table(_parts(run)[0]).schema.metadata
        rec.finish({"status": "completed"})
    run2 = tmp_path / "run2"
    with _rec(run2) as rec:  # t as text
        rec.log({"t": "start"})
        rec.log({"t": "end"})
        rec.finish({"status": "completed"})
    assert pq.read_table(run2 / "timeseries.parquet").column("t").to_pylist() == ["start", "end"]


def test_writer_thread_is_named_and_a_daemon(tmp_path):
    rec = TrialRecorder(tmp_path / "run", PROV, CFG, fsync=False)
    rec.log({"t": 0.0})
    (th,) = [t for t in threading.enumerate()
             if t.name == "ramiel-lab-writer:run"]
    assert th.daemon
    rec.close()
    assert not th.is_alive()


def test_writer_keeps_flushing_a_quiet_caller(tmp_path):
    """Rows logged after the writer has found the buffer empty reach the disk on its
    timer, without another log() call."""
    run = tmp_path / "run"
    rec = TrialRecorder(run, PROV, CFG, flush_interval_s=0.1, fsync=False)
    rec.log({"t": 0.0})
    time.sleep(0.3)  # the writer has written row 0 and then found nothing to write
    rec.log({"t": 0.25})  # must not fail on the writer's bookkeeping
    deadline = time.monotonic() + 0.6
    while rec.rows_flushed < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rec.rows_flushed == 2
    rec.close()


def test_finish_after_every_row_was_dropped_keeps_the_columns(tmp_path):
    run = tmp_path / "run"
    rec = _rec(run)
    rec.log({"t": 0.0, "x": 1.0})
    rec.log({"t": 0.25, "x": "bad"})
    with pytest.raises(ValueError):
        rec.flush()
    rec.finish({"status": "fault"})
    t = pq.read_table(run / "timeseries.parquet")
    assert t.num_rows == 0 and t.column_names == ["t", "x"]


def test_consolidate_one_part(tmp_path):
    run = tmp_path / "run"
    rec = _rec(run)
    rec.log({"t": 0.0})
    rec.close()
    assert recorder.consolidate_timeseries(run, None, fsync=False) == (1, 1, [], True)
    assert pq.read_schema(run / "timeseries.parquet").metadata[b"ramiel_lab.trial_id"] == b"t-1"


def test_writer_flushes_on_its_own_timer(tmp_path):
    run = tmp_path / "run"
    rec = TrialRecorder(run, PROV, CFG, flush_interval_s=0.2, fsync=False)
    rec.log({"t": 0.0})  # written at once by the writer
    deadline = time.monotonic() + 2.0
    while rec.rows_flushed < 1 and time.monotonic() < deadline:
        time.sleep(0.001)
    rec.log({"t": 0.25})  # not overdue yet: the writer's job; then the caller goes quiet
    deadline = time.monotonic() + 0.6  # promised 0.2 s; generous for a loaded machine
    while rec.rows_flushed < 2 and time.monotonic() < deadline:
        time.sleep(0.005)
    assert rec.rows_flushed == 2 and rec.overdue_flushes == 0
    rec.close()


# ---------------------------------------------------------------------------- a full disk
# (issue 16 item 2) On a 3 MB tmpfs a trial stopped with a raw ENOSPC traceback, wrote no
# summary and dropped the rows of the part that did not fit. ``SmallDisk`` is the
# fault-injecting file layer (the one place the store writes bytes); the tmpfs test below
# runs the same on a real full filesystem where the machine allows mounting one.


class SmallDisk:
    """``recorder.write_file`` on a disk of ``capacity`` bytes (the files under ``root``):
    a write that does not fit writes what fits, then raises ENOSPC, as a real disk does."""

    def __init__(self, root: Path, capacity: int):
        self.root, self.capacity, self.refused = root, capacity, 0
        self._write = recorder.write_file

    def used(self) -> int:
        return sum(p.stat().st_size for p in self.root.rglob("*") if p.is_file())

    def __call__(self, path: Path, data, *, fsync: bool, append: bool = False) -> None:
        room = self.capacity - self.used()
        if len(data) > room:
            self.refused += 1
            with open(path, "ab" if append else "wb") as f:
                f.write(memoryview(data)[:max(room, 0)])
            raise OSError(28, "No space left on device", str(path))
        self._write(path, data, fsync=fsync, append=append)


def _wide_row(k: int, rng: np.random.Generator) -> dict:
    # random floats do not compress: the bytes on disk grow with the rows
    return {"t": k * 1e-3, "phase": "stance", **{f"c{i}": float(x)
                                                 for i, x in enumerate(rng.random(40))}}


def _fill(rec: TrialRecorder, rng: np.random.Generator, *, after_full: int) -> tuple[int, int]:
    """Log rows (a part every 50) until the disk is full, then ``after_full`` more (the
    trial's stop). Returns (rows logged, rows logged when DiskFullError came)."""
    k, hit = 0, None
    while hit is None or k < hit + after_full:
        try:
            rec.log(_wide_row(k, rng))
            k += 1
            if k % 50 == 0 and hit is None:
                rec.flush()
        except recorder.DiskFullError as e:
            assert hit is None, "said twice"  # once: the caller is stopping
            assert "disk full: no space left on" in str(e) and str(rec.run_dir) in str(e)
            hit = k
        assert k < 100_000, "the disk never filled"
    return k, hit


def _rows_in_parts(run: Path) -> int:
    return sum(read_part_table(p).num_rows for p in _parts(run))


def _rows_on_disk(run: Path) -> int:
    final = run / "timeseries.parquet"
    return pq.read_metadata(final).num_rows if final.exists() else _rows_in_parts(run)


def test_a_full_disk_keeps_the_summary_and_counts_the_rows_it_lost(tmp_path, monkeypatch):
    disk = SmallDisk(tmp_path, capacity=400_000)
    monkeypatch.setattr(recorder, "write_file", disk)
    run = tmp_path / "run"
    rec = _rec(run)
    assert (run / ".ramiel_lab.reserve").stat().st_size == recorder.RESERVE_BYTES
    # 2000 rows after the disk filled: more than the freed reserve holds
    logged, hit = _fill(rec, np.random.default_rng(1), after_full=2000)
    rec.write_events([])  # fits in the freed reserve, after the summary
    with pytest.raises(recorder.DiskFullError) as e:
        rec.finish({"status": "fault", "status_reason": "recording stopped: the disk is full"})
    msg = str(e.value)
    assert "\n" not in msg and f"while recording {run}" in msg
    assert f"no space left on {recorder.disk_of(run)} " in msg
    assert "summary written (status fault, " in msg and "rows not recorded counted in it" in msg
    # the reserve freed after the summary gave the consolidated timeseries room
    assert "recover" not in msg and not (run / "timeseries.parts").exists()
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    on_disk = _rows_on_disk(run)
    assert 0 < on_disk < hit <= logged
    assert s["data_gap_rows"] == logged - on_disk > 2000 and s["data_gap_parts"] == 0
    assert s["data_gap_s"] == pytest.approx((logged - on_disk) * 1e-3, rel=1e-6)
    assert s["status"] == "fault" and "not recorded (no space left on " in s["status_reason"]
    assert s["status_reason"].startswith("recording stopped: the disk is full; ")
    assert s["duration_s"] == pytest.approx((on_disk - 1) * 1e-3)  # the last t on disk
    assert not (run / ".ramiel_lab.reserve").exists() and not (run / ".ramiel_lab.lock").exists()
    info = json.loads((run / ".ramiel_lab.disk_full.json").read_text())
    assert info["rows_logged"] == logged and info["rows_lost"] == logged - on_disk
    assert info["summary_written"] is True
    # recover finds it complete and names how it ended
    report = recover(run)
    assert str(report).startswith("complete, nothing to recover (status fault")
    assert "the recording had stopped on a full disk" in str(report)
    assert f"DATA MISSING: {logged - on_disk} rows" in str(report)


def test_rows_held_back_by_a_full_disk_are_written_when_the_reserve_is_freed(tmp_path,
                                                                             monkeypatch):
    monkeypatch.setattr(recorder, "write_file", SmallDisk(tmp_path, capacity=400_000))
    run = tmp_path / "run"
    rec = _rec(run)
    logged, _ = _fill(rec, np.random.default_rng(2), after_full=30)
    with pytest.raises(recorder.DiskFullError, match=r"summary written \(status completed\)"):
        rec.finish({"status": "completed"})
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert _rows_on_disk(run) == logged  # the part that failed was kept, not dropped
    assert s["data_gap_rows"] == 0 and "every row recorded" in s["status_reason"]
    assert s["status"] == "completed"  # nothing is missing


def test_a_summary_that_does_not_fit_leaves_the_count_for_recover(tmp_path, monkeypatch):
    disk = SmallDisk(tmp_path, capacity=400_000)
    monkeypatch.setattr(recorder, "write_file", disk)
    run = tmp_path / "run"
    rec = _rec(run)
    logged, _ = _fill(rec, np.random.default_rng(3), after_full=2000)
    on_disk = _rows_in_parts(run)
    disk.capacity = disk.used() - recorder.RESERVE_BYTES + 1000  # others took the room
    with pytest.raises(recorder.DiskFullError) as e:
        rec.finish({"status": "fault"})
    assert "the summary could not be written" in str(e.value)
    assert f"free some space, then run `ramiel-lab recover {run}`" in str(e.value)
    assert not (run / "summary.parquet").exists() and not list(run.glob(".*.tmp"))
    assert (run / ".ramiel_lab.disk_full.json").exists()  # the few bytes still fit
    disk.capacity = 10**9
    report = recover(run)
    assert "the recording had stopped on a full disk" in str(report)
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert s["status_reason"].startswith("recovered: the recording stopped because its disk "
                                         f"was full ({recorder.disk_of(run)})")
    assert "killed or crashed" not in s["status_reason"]
    assert f"rows not written (disk full): {logged - on_disk} rows" in s["status_reason"]
    assert s["data_gap_rows"] == logged - on_disk and s["data_gap_parts"] == 0
    assert pq.read_table(run / "timeseries.parquet").num_rows == on_disk


def test_recover_on_a_full_disk_is_one_line_and_changes_nothing(tmp_path, monkeypatch):
    run = tmp_path / "run"
    with _rec(run) as rec:  # killed: parts, no summary
        rec.log({"t": 0.0, "x": 1.0})
    before = sorted(p.name for p in run.iterdir())
    monkeypatch.setattr(recorder, "write_file", SmallDisk(tmp_path, capacity=0))
    with pytest.raises(recorder.DiskFullError, match=r"^no space left on .* to recover "):
        recover(run)
    assert sorted(p.name for p in run.iterdir() if p.name != ".ramiel_lab.recover.lock") == \
        [n for n in before if n != ".ramiel_lab.reserve"]
    assert _rows_in_parts(run) == 1


def test_a_real_full_tmpfs_keeps_or_counts_every_row(tiny_tmpfs):
    run = tiny_tmpfs / "run"
    rec = _rec(run)
    logged, _ = _fill(rec, np.random.default_rng(4), after_full=3000)
    with pytest.raises(recorder.DiskFullError) as e:
        rec.finish({"status": "fault"})
    assert f"no space left on {tiny_tmpfs} (tmpfs) while recording {run}" in str(e.value)
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert _rows_on_disk(run) + s["data_gap_rows"] == logged
    assert s["data_gap_rows"] > 0


def test_a_disk_too_full_to_start_on_is_one_line_and_leaves_no_trial(tmp_path, monkeypatch):
    """The reserve (RESERVE_BYTES) did not fit on a nearly full disk: the recorder raised
    the raw ENOSPC (the runner made it a ConfigError, exit 2) and left config.yaml and
    provenance.json behind, a trial folder with no rows that ``stats`` listed as killed."""
    from ramiel_lab.results.readers import is_trial_dir

    monkeypatch.setattr(recorder, "write_file", SmallDisk(tmp_path, capacity=20_000))
    run = tmp_path / "run"
    with pytest.raises(recorder.DiskFullError, match=r"^disk full: no space left on ") as e:
        _rec(run)
    assert "\n" not in str(e.value) and str(run) in str(e.value)
    assert e.value.exit_code == 1
    assert not is_trial_dir(run) and sorted(p.name for p in run.iterdir()) == []


@pytest.mark.parametrize("background", [False, True])
def test_a_full_disk_is_retried_once_a_period_not_every_tick(tmp_path, monkeypatch,
                                                            background):
    """After the disk filled, the rows held back are >= flush_rows, so every log() (inline)
    or every tick's wake-up of the writer thread tried to write the whole, growing buffer
    again: measured 300 failed part writes in 300 ticks (4.5 ms a tick) inline, 50 with
    the writer thread. The retries are paced by the flush period instead."""
    disk = SmallDisk(tmp_path, capacity=400_000)
    monkeypatch.setattr(recorder, "write_file", disk)
    rec = _rec(tmp_path / "run", background=background, flush_rows=200, flush_interval_s=1.0)
    rng = np.random.default_rng(5)
    k = 0
    with pytest.raises(recorder.DiskFullError):
        while k < 100_000:
            rec.log(_wide_row(k, rng))
            k += 1
            if background:
                time.sleep(0.0002)
    refused, t0 = disk.refused, time.monotonic()
    for j in range(300):
        rec.log(_wide_row(k + 1 + j, rng))
        if background:
            time.sleep(0.0005)
    # the period is >= 0.2 x flush_interval_s (0.2 s here); slack for a loaded machine
    assert disk.refused - refused <= (time.monotonic() - t0) / 0.2 + 2
    with pytest.raises(recorder.DiskFullError):
        rec.finish({"status": "fault"})


def test_held_rows_that_take_the_freed_room_leave_the_count_for_recover(tmp_path,
                                                                       monkeypatch):
    """Seen on the real tmpfs: the rows held back filled the freed reserve, so neither the
    summary nor the marker's bytes fitted after them and the marker was left empty (the
    count of lost rows gone with it). The marker is written before the held rows."""
    disk = SmallDisk(tmp_path, capacity=400_000)
    monkeypatch.setattr(recorder, "write_file", disk)
    run = tmp_path / "run"
    rec = _rec(run)
    logged, _ = _fill(rec, np.random.default_rng(4), after_full=30)
    write = disk.__call__

    def part_takes_the_rest(path: Path, data, *, fsync: bool, append: bool = False) -> None:
        write(path, data, fsync=fsync, append=append)
        if path.parent.name == "timeseries.parts":  # the held rows went in: nothing left
            disk.capacity = disk.used()

    monkeypatch.setattr(recorder, "write_file", part_takes_the_rest)
    with pytest.raises(recorder.DiskFullError, match="the summary could not be written"):
        rec.finish({"status": "completed"})
    assert not (run / "summary.parquet").exists()
    on_disk = _rows_in_parts(run)
    assert on_disk == logged  # the held rows are on disk ...
    info = json.loads((run / ".ramiel_lab.disk_full.json").read_text())  # ... and counted
    assert info["rows_logged"] == logged and info["summary_written"] is False
    assert info["rows_lost"] >= 30  # the marker predates the part that took the room
    disk.capacity = 10**9
    report = recover(run)
    assert "the recording had stopped on a full disk" in str(report)
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert s["data_gap_rows"] == 0  # from rows_logged and the parts, not the stale count
    assert pq.read_table(run / "timeseries.parquet").num_rows == logged


# ---------------------------------------------------------------------------- log_block
# (issue 15) the per-tick row as one float array: the same file as log() of the mapping


_BK = ("a", "b", "c")


def _block_rows(n: int) -> list[tuple[dict, np.ndarray, dict]]:
    return [({"t": 0.001 * k, "phase": "stance" if k % 2 else "flight"},
             np.array([k, -k, math.nan if k == 3 else 0.5 * k]),
             {"contact": bool(k % 3), "x": float(k) if k != 2 else None})
            for k in range(n)]


def test_log_block_writes_what_log_of_the_mapping_writes(tmp_path):
    rows = _block_rows(9)
    runs = {}
    for how in ("log", "block", "mixed"):
        run = runs[how] = tmp_path / how
        with _rec(run, flush_rows=4) as rec:
            for k, (head, block, tail) in enumerate(rows):
                if how == "log" or (how == "mixed" and k % 2):
                    rec.log({**head, **dict(zip(_BK, block.tolist(), strict=True)), **tail})
                else:
                    rec.log_block(head, _BK, block, tail)
            assert rec.parts_written == 2 and rec.rows_logged == 9
            rec.finish({"status": "completed"})
    tables = {h: pq.read_table(r / "timeseries.parquet") for h, r in runs.items()}
    assert tables["log"].column_names == ["t", "phase", "a", "b", "c", "contact", "x"]
    assert tables["block"].schema.equals(tables["log"].schema, check_metadata=True)
    for how in ("block", "mixed"):  # (DataFrame.equals: NaN equals NaN)
        assert tables[how].to_pandas().equals(tables["log"].to_pandas()), how
    block = tables["block"].to_pydict()
    assert block["a"] == [float(k) for k in range(9)] and math.isnan(block["c"][3])
    assert math.isnan(block["x"][2]) and block["phase"][:2] == ["flight", "stance"]


def test_log_block_after_log_rows_and_a_key_twice_keep_mapping_semantics(tmp_path):
    with _rec(tmp_path / "a") as rec:
        rec.log({"t": 0.0, "a": 1.0, "b": 2.0, "c": 3.0})
        rec.log_block({"t": 0.1}, _BK, np.array([4.0, 5.0, 6.0]), {})  # columns from log()
        rec.flush()
        rec.finish({"status": "completed"})
    assert pq.read_table(tmp_path / "a" / "timeseries.parquet").column("c").to_pylist() == \
        [3.0, 6.0]
    # a tail key that is also a block key: the mapping's place, the tail's value
    with _rec(tmp_path / "b") as rec:
        rec.log_block({"t": 0.0}, _BK, np.array([1.0, 2.0, 3.0]), {"b": 9.0})
        rec.finish({"status": "completed"})
    t = pq.read_table(tmp_path / "b" / "timeseries.parquet")
    assert t.column_names == ["t", "a", "b", "c"] and t.column("b").to_pylist() == [9.0]


def test_log_block_rows_that_do_not_match_are_refused(tmp_path):
    with _rec(tmp_path / "r") as rec:
        rec.log_block({"t": 0.0}, _BK, np.zeros(3), {"x": 1.0})
        with pytest.raises(ValueError, match=r"missing \['x'\]; unexpected \['y'\]"):
            rec.log_block({"t": 0.1}, _BK, np.zeros(3), {"y": 1.0})
        with pytest.raises(ValueError, match="3 block keys for 2 values"):
            rec.log_block({"t": 0.1}, _BK, np.zeros(2), {"x": 1.0})
        with pytest.raises(ValueError, match=r"unexpected \['d'\]"):
            rec.log_block({"t": 0.1}, ("a", "b", "c", "d"), np.zeros(4), {"x": 1.0})
        with pytest.raises(ValueError, match=r"missing \['x'\]"):
            rec.log({"t": 0.1, "a": 0.0, "b": 0.0, "c": 0.0})
        rec.log({"t": 0.2, "a": 0.0, "b": 0.0, "c": 7.0, "x": 2.0})  # a mapping row fits
        assert rec.rows_logged == 2
        rec.finish({"status": "completed"})
    t = pq.read_table(tmp_path / "r" / "timeseries.parquet")
    assert t.column("t").to_pylist() == [0.0, 0.2] and t.column("c").to_pylist() == [0.0, 7.0]
    with pytest.raises(RuntimeError, match="closed"):
        rec.log_block({"t": 0.3}, _BK, np.zeros(3), {"x": 1.0})


def test_finish_streams_the_parts_into_row_groups(tmp_path, monkeypatch):
    """(issue 15) the parts go into timeseries.parquet a few at a time (row groups of
    ~ROW_GROUP_ROWS rows), not all read first: the same rows and metadata as merging them."""
    monkeypatch.setattr(recorder, "ROW_GROUP_ROWS", 5)
    read_all = []
    monkeypatch.setattr(recorder, "read_parts_view",
                        lambda d: read_all.append(d) or read_parts_view(d))
    run = tmp_path / "run"
    rec = _rec(run, flush_rows=3)
    for k in range(20):
        rec.log({"t": k * 0.25, "phase": "a" if k % 2 else "b", "ok": k % 3 == 0})
    rec.flush()
    expected = recorder.merge_parts([read_part_table(p) for p in _parts(run)],
                                    rec._metadata, None)
    assert len(_parts(run)) == 7
    rec.finish({"status": "completed"})
    assert not read_all  # streamed: the parts were never all in memory at once
    f = pq.ParquetFile(run / "timeseries.parquet")
    assert f.metadata.num_row_groups == 4  # parts of 3 rows, groups once >= 5 rows
    t = f.read()
    assert t.equals(expected) and t.schema.metadata == expected.schema.metadata
    assert t.schema.metadata[b"ramiel_lab.config"] == CFG.encode()
    assert b"ramiel_lab.part_index" not in t.schema.metadata


def test_parts_of_different_columns_are_merged_in_memory(tmp_path):
    run = tmp_path / "run"
    _rec(run).close()
    parts = run / "timeseries.parts"
    parts.mkdir()
    for i, cols in enumerate(({"t": [0.0, 0.5]}, {"t": [1.0], "x": [2.0]}), start=1):
        pq.write_table(pa.table(cols), parts / f"part-{i:06d}.parquet")  # an old recorder's
    assert recorder.consolidate_timeseries(run, None, fsync=False) == (2, 3, [], True)
    t = pq.read_table(run / "timeseries.parquet")
    assert t.column("t").to_pylist() == [0.0, 0.5, 1.0] and t.column("x").to_pylist() == \
        [None, None, 2.0]


def test_the_disk_full_count_comes_from_the_consolidated_file_when_the_parts_are_gone():
    """Review: with the parts consolidated (and gone) and the marker's final rewrite lost,
    its early ``rows_lost`` over-counted the rows the held part brought to disk."""
    from ramiel_lab.results.readers import PartsView, disk_full_gap

    info = {"rows_logged": 100, "rows_lost": 30, "lost_s": 0.03, "t_before": 0.069}
    t = pa.table({"t": np.arange(100) * 1e-3})
    assert disk_full_gap(info, PartsView(), t) is None  # all 100 on disk: none lost
    gap = disk_full_gap(info, PartsView(), t.slice(0, 90))
    assert gap is not None and gap.rows == 10
    assert gap.t_before == pytest.approx(0.089) and gap.seconds == pytest.approx(0.010)
    assert disk_full_gap(info, PartsView()).rows == 30  # nothing to count from: the marker


def _log_wide(run: Path, n: int) -> TrialRecorder:
    rec = _rec(run)
    rng = np.random.default_rng(0)
    for k in range(n):
        rec.log(_wide_row(k, rng))
        if k % 500 == 499:
            rec.flush()
    return rec


def test_the_consolidation_streamed_in_small_pieces_is_the_same_file(tmp_path, monkeypatch):
    """``finish`` streams timeseries.parquet in ~CHUNK_BYTES pieces (``write_file(append=
    True)``): many small pieces give the very bytes one piece gives."""
    files = {}
    for name, chunk in (("one", 1 << 30), ("many", 4096)):
        monkeypatch.setattr(recorder._ChunkSink, "CHUNK_BYTES", chunk)
        rec = _log_wide(tmp_path / name, 3000)
        rec.finish({"status": "completed"})
        files[name] = (tmp_path / name / "timeseries.parquet").read_bytes()
    assert len(files["many"]) > 20 * 4096  # (so it did take many pieces)
    assert files["many"] == files["one"]
    assert pq.read_metadata(tmp_path / "many" / "timeseries.parquet").num_rows == 3000


def test_a_disk_that_fills_during_the_streamed_consolidation_keeps_every_part(tmp_path,
                                                                           monkeypatch):
    monkeypatch.setattr(recorder._ChunkSink, "CHUNK_BYTES", 4096)
    run = tmp_path / "run"
    rec = _log_wide(run, 3000)
    rec.flush()
    disk = SmallDisk(tmp_path, capacity=0)
    # room for the summary and the freed reserve, not for the whole consolidated file
    disk.capacity = disk.used() + 150_000
    monkeypatch.setattr(recorder, "write_file", disk)
    with pytest.raises(recorder.DiskFullError):
        rec.finish({"status": "completed"})
    assert disk.refused >= 1
    assert not (run / "timeseries.parquet").exists()  # no half file under the final name
    assert _rows_in_parts(run) == 3000  # every part kept
    disk.capacity = 10**9
    recover(run)
    assert pq.read_metadata(run / "timeseries.parquet").num_rows == 3000
