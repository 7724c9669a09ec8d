"""The trial folder contract (DESIGN.md §4) and its crash safety.

Files are read back with plain pyarrow / pandas, not with ramiel_lab's readers,
except where the readers themselves are under test.
"""

from __future__ import annotations

import hashlib
import json
import math
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ramiel_lab import provenance as provmod
from ramiel_lab import results
from ramiel_lab.results import (
    EVENT_COLUMNS,
    RECOVERED_REASON,
    SUMMARY_COLUMNS,
    TrialInProgressError,
    TrialRecorder,
    is_incomplete,
    is_running,
    read_events,
    read_summary,
    read_timeseries,
    recover,
)
from ramiel_lab.results.readers import read_part_schema, read_part_table

CONFIG = "trial:\n  name: continuous_hop\n  commanded_height: 1.2\nseed: 7\n"


def _prov(**kw):
    fields = dict(
        trial_id="20240101-000000-continuous_hop-7",
        trial="continuous_hop",
        backend="mujoco",
        seed=7,
        series_id="series-abc",
        calibration_id="cal-001",
    )
    fields.update(kw)
    return provmod.base_provenance(**fields)


def _row(i: int, ncols: int = 6) -> dict:
    row = {
        "t": i * 1e-3,
        "phase": "stance" if i % 100 < 50 else "flight",
        "foot_contact": i % 100 < 50,
    }
    for k in range(ncols):
        row[f"wire_len_{k}"] = 0.5 + 1e-4 * i + k
    return row


def _events():
    return [
        dict(
            hop=1,
            liftoff_t=0.40,
            touchdown_t=0.71,
            takeoff_cog_height_m=0.92,
            apex_cog_height_m=1.31,
            cog_jump_height_m=0.39,
        ),
        dict(
            hop=2,
            liftoff_t=1.10,
            touchdown_t=1.38,
            takeoff_cog_height_m=0.90,
            apex_cog_height_m=1.22,
            cog_jump_height_m=0.32,
        ),
    ]


def _meta(path: Path) -> dict[bytes, bytes]:
    return pq.read_schema(path).metadata


# --------------------------------------------------------------------------- round trip


def test_round_trip_read_with_plain_pyarrow(tmp_path):
    run = tmp_path / "run"
    prov = _prov()
    with TrialRecorder(run, prov, CONFIG, flush_rows=300) as rec:
        for i in range(1000):
            rec.log(_row(i))
        rec.write_events(_events())
        out = rec.finish(
            {
                "status": "completed",
                "status_reason": None,
                "hop_count": 2,
                "commanded_cog_height_m": 1.2,
                "takeoff_cog_height_m": 0.92,
                "apex_cog_height_m": 1.31,
                "cog_jump_height_m": 0.39,
                "max_tension_n": 180.5,
            }
        )
    assert out == run and rec.rows_logged == 1000 and rec.rows_flushed == 1000
    names = sorted(p.name for p in run.iterdir() if not p.name.startswith("."))
    assert names == [
        "config.yaml",
        "events.parquet",
        "provenance.json",
        "summary.parquet",
        "timeseries.parquet",
    ]
    assert (run / "config.yaml").read_text() == CONFIG
    assert json.loads((run / "provenance.json").read_text())["trial_id"] == prov["trial_id"]

    ts = pq.read_table(run / "timeseries.parquet")
    assert ts.num_rows == 1000
    assert ts.schema.field("t").type == pa.float64()
    assert ts.schema.field("phase").type == pa.string()
    assert ts.schema.field("foot_contact").type == pa.bool_()
    assert ts.schema.field("wire_len_0").type == pa.float64()
    assert ts.column_names[:3] == ["t", "phase", "foot_contact"]
    df = ts.to_pandas()
    assert df["t"].tolist() == [i * 1e-3 for i in range(1000)]
    assert df["foot_contact"].dtype == bool and df["phase"].iloc[60] == "flight"

    s = pq.read_table(run / "summary.parquet")
    assert s.num_rows == 1 and s.column_names[: len(SUMMARY_COLUMNS)] == SUMMARY_COLUMNS
    assert s.column_names[-1] == "max_tension_n"
    assert (
        s.schema.field("seed").type == pa.int64() and s.schema.field("hop_count").type == pa.int64()
    )
    row = s.to_pylist()[0]
    assert (
        row["status"] == "completed"
        and row["trial"] == "continuous_hop"
        and row["backend"] == "mujoco"
    )
    assert row["seed"] == 7 and row["hop_count"] == 2 and row["series_id"] == "series-abc"
    assert row["calibration_id"] == "cal-001" and row["status_reason"] is None
    assert row["duration_s"] == pytest.approx(0.999)  # default: last t
    assert row["wall_time_s"] > 0
    sp = pd.read_parquet(run / "summary.parquet")
    assert str(sp["seed"].dtype) == "Int64" and sp["apex_cog_height_m"].dtype == "float64"

    ev = pq.read_table(run / "events.parquet")
    assert ev.column_names == EVENT_COLUMNS and ev.schema.field("hop").type == pa.int64()
    assert ev.column("apex_cog_height_m").to_pylist() == [1.31, 1.22]

    # the package's readers agree and see a complete folder
    assert not is_incomplete(run)
    assert read_timeseries(run).shape == (1000, 9)
    assert read_summary(run)["hop_count"].iloc[0] == 2
    assert read_events(run)["hop"].tolist() == [1, 2]


def test_each_file_carries_provenance_and_config(tmp_path):
    run = tmp_path / "run"
    prov = _prov()
    with TrialRecorder(run, prov, CONFIG, flush_rows=50) as rec:
        for i in range(120):
            rec.log(_row(i))
        rec.flush()
        part = sorted((run / "timeseries.parts").glob("part-*"))[0]
        part_md = read_part_schema(part).metadata
        rec.write_events([])
        rec.finish({"status": "completed"})
    for name, kind in [
        ("summary.parquet", b"summary"),
        ("events.parquet", b"events"),
        ("timeseries.parquet", b"timeseries"),
    ]:
        md = _meta(run / name)
        assert md[b"ramiel_lab.config"].decode() == CONFIG
        assert md[b"ramiel_lab.kind"] == kind
        assert md[b"ramiel_lab.git_commit"].decode() == prov["git_commit"]
        assert md[b"ramiel_lab.version"].decode() == prov["version"]
        assert md[b"ramiel_lab.seed"] == b"7"
        assert md[b"ramiel_lab.calibration_id"] == b"cal-001"
        assert md[b"ramiel_lab.trial_id"].decode() == prov["trial_id"]
        assert md[b"ramiel_lab.backend"] == b"mujoco"
        for key in (
            "start_time",
            "hostname",
            "python_version",
            "mujoco_version",
            "series_id",
            "trial",
        ):
            assert f"ramiel_lab.{key}".encode() in md
        assert json.loads(md[b"ramiel_lab.provenance"]) == json.loads(json.dumps(prov))
        assert b"ramiel_lab.part_index" not in md
    # parts are self-describing too
    assert (
        part_md[b"ramiel_lab.config"].decode() == CONFIG
        and part_md[b"ramiel_lab.part_index"] == b"1"
    )
    assert results.read_file_metadata(run / "summary.parquet")["seed"] == "7"


def test_events_may_be_empty_but_keep_columns_and_dtypes(tmp_path):
    run = tmp_path / "run"
    with TrialRecorder(run, _prov(), CONFIG) as rec:
        rec.log(_row(0))
        rec.write_events(pd.DataFrame(columns=EVENT_COLUMNS))
        rec.finish({"status": "fell", "status_reason": "body touched the floor"})
    ev = pq.read_table(run / "events.parquet")
    assert ev.num_rows == 0 and ev.column_names == EVENT_COLUMNS
    assert (
        ev.schema.field("hop").type == pa.int64()
        and ev.schema.field("liftoff_t").type == pa.float64()
    )
    with pytest.raises(ValueError, match="touchdown_t"):
        with TrialRecorder(tmp_path / "r2", _prov(), CONFIG) as rec:
            rec.write_events([{"hop": 1, "liftoff_t": 0.1}])


def test_summary_validation_and_optional_numeric_columns(tmp_path):
    run = tmp_path / "run"
    with TrialRecorder(run, _prov(trial="calibration", series_id=None), CONFIG) as rec:
        rec.log(_row(0))
        with pytest.raises(ValueError, match="status"):
            rec.finish({"status": "great"})
        with pytest.raises(ValueError, match="seed"):
            rec.finish({"status": "completed", "seed": 99})  # disagrees with provenance
        assert not (run / "summary.parquet").exists()  # nothing written, recorder still usable
        rec.finish({"status": "completed", "hop_count": None})
    row = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert row["hop_count"] is None and row["series_id"] is None
    assert row["apex_cog_height_m"] is None and row["trial"] == "calibration"  # null in Parquet
    assert math.isnan(
        pd.read_parquet(run / "summary.parquet")["apex_cog_height_m"].iloc[0]
    )  # NaN in pandas


def test_column_set_mismatch_raises_naming_the_columns(tmp_path):
    with TrialRecorder(tmp_path / "run", _prov(), CONFIG) as rec:
        rec.log({"t": 0.0, "a": 1.0, "b": 2.0})
        with pytest.raises(ValueError, match=r"missing \['b'\]"):
            rec.log({"t": 0.1, "a": 1.0})
        with pytest.raises(ValueError, match=r"unexpected \['c'\]"):
            rec.log({"t": 0.1, "a": 1.0, "b": 2.0, "c": 3.0})
        with pytest.raises(ValueError, match=r"missing \['b'\]; unexpected \['c'\]"):
            rec.log({"t": 0.1, "a": 1.0, "c": 3.0})
        rec.log({"b": 2.0, "a": 1.0, "t": 0.2})  # key order does not matter
        assert rec.rows_logged == 2
        rec.finish({"status": "completed"})
    assert pq.read_table(tmp_path / "run" / "timeseries.parquet").column_names == ["t", "a", "b"]


@pytest.mark.parametrize("background", [True, False])
def test_bad_value_type_is_reported_with_column_name(tmp_path, background):
    rec = TrialRecorder(tmp_path / "run", _prov(), CONFIG, background=background)
    rec.log({"t": 0.0, "x": 1.0})
    rec.log({"t": 0.001, "x": "oops"})
    with pytest.raises(ValueError, match="'x'"):
        rec.flush()
    rec.close()


def test_refuses_to_overwrite_a_trial(tmp_path):
    run = tmp_path / "run"
    with TrialRecorder(run, _prov(), CONFIG) as rec:
        rec.log(_row(0))
        rec.finish({"status": "completed"})
    with pytest.raises(FileExistsError):
        TrialRecorder(run, _prov(), CONFIG)


# --------------------------------------------------------------------------- crash safety

CHILD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from ramiel_lab.results import TrialRecorder
    from ramiel_lab.provenance import base_provenance

    run, background = Path(sys.argv[1]), sys.argv[2] == "1"
    prov = base_provenance(trial_id="killed-1", trial="continuous_hop", backend="mujoco", seed=3)
    rec = TrialRecorder(run, prov, "seed: 3\\n", flush_interval_s=0.2, background=background)
    print("ready", flush=True)
    last = 0
    i = 0
    while True:
        row = {"t": i * 1e-3, "phase": "flight", "foot_contact": False}
        row.update({f"c{k}": float(i + k) for k in range(40)})
        rec.log(row)
        i += 1
        if rec.rows_flushed != last:
            last = rec.rows_flushed
            print(last, flush=True)
        time.sleep(0.0005)
    """
)


def _run_and_kill(run: Path, background: bool, kill_after_s: float = 1.5) -> int:
    """Start a real recording process, SIGKILL it; return the last row count it reported
    as flushed."""
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(run), "1" if background else "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        bufsize=1,
    )
    lines: list[str] = []
    ready = threading.Event()

    def reader():
        for line in proc.stdout:
            lines.append(line.strip())
            if line.strip() == "ready":
                ready.set()

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    try:
        if not ready.wait(30):
            pytest.fail(
                f"child never got ready: {proc.stderr.read() if proc.poll() is not None else ''}"
            )
        time.sleep(kill_after_s)
        assert is_running(run)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        th.join(5)
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    flushed = [int(x) for x in lines if x.isdigit()]
    assert flushed, f"child reported no flush: {lines!r}"
    return flushed[-1]


@pytest.mark.parametrize("background", [True, False], ids=["background", "inline"])
def test_sigkill_leaves_recoverable_parquet(tmp_path, background):
    run = tmp_path / "run"
    flushed = _run_and_kill(run, background)
    assert flushed >= 300  # several 0.2 s flushes happened before the kill

    assert not is_running(run)  # the kernel dropped the dead process's lock
    assert is_incomplete(run)
    assert not (run / "summary.parquet").exists() and not (run / "timeseries.parquet").exists()
    # each part is already a valid Arrow file on its own
    for part in (run / "timeseries.parts").glob("part-*"):
        read_part_table(part)

    report = recover(run)
    assert report.summary_written and report.status == "fault" and report.rows >= flushed
    ts = pq.read_table(run / "timeseries.parquet")
    assert ts.num_rows >= flushed and ts.num_rows == report.rows
    t = ts.column("t").to_pylist()
    assert t == [i * 1e-3 for i in range(len(t))]  # complete, in order, no gaps or duplicates
    assert _meta(run / "timeseries.parquet")[b"ramiel_lab.trial_id"] == b"killed-1"
    assert not (run / "timeseries.parts").exists()

    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert s["status"] == "fault" and s["status_reason"] == RECOVERED_REASON
    assert s["trial_id"] == "killed-1" and s["seed"] == 3 and s["backend"] == "mujoco"
    assert s["duration_s"] == pytest.approx(t[-1])
    assert s["hop_count"] is None and s["apex_cog_height_m"] is None
    assert s["wall_time_s"] > 0.5  # wall time at the last flush
    assert (s["data_gap_parts"], s["data_gap_rows"], s["data_gap_s"]) == (0, 0, 0.0)  # nothing lost
    assert _meta(run / "summary.parquet")[b"ramiel_lab.recovered"] == b"true"

    assert len(read_timeseries(run)) == ts.num_rows
    assert not is_incomplete(run)


def _listing(d: Path) -> list[tuple]:
    """Everything under ``d``: name, kind, size, mtime (ns) and content hash."""
    out = []
    for p in sorted([d, *d.rglob("*")]):
        st = p.lstat()
        digest = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None
        out.append((str(p.relative_to(d)), p.is_dir(), st.st_size, st.st_mtime_ns, digest))
    return out


def _toy_summarize(df: pd.DataFrame, prov: dict) -> tuple[dict, pd.DataFrame]:
    """A trial's metrics and events from its rows: a "hop" per second of log."""
    n = int(df["t"].iloc[-1]) + 1
    ev = pd.DataFrame(
        {
            "hop": range(1, n + 1),
            "liftoff_t": [float(i) for i in range(n)],
            "touchdown_t": [i + 0.5 for i in range(n)],
            "takeoff_cog_height_m": 0.9,
            "apex_cog_height_m": 1.2,
            "cog_jump_height_m": 0.3,
        }
    )
    return {"hop_count": n, "rows_seen": len(df)}, ev


def test_readers_never_write_a_killed_trial_folder(tmp_path):
    run = tmp_path / "run"
    _run_and_kill(run, background=True, kill_after_s=0.8)
    parts = sorted((run / "timeseries.parts").glob("part-*"))
    n = sum(read_part_table(p).num_rows for p in parts)
    before = _listing(run)
    assert not (run / "summary.parquet").exists() and n > 0

    def unchanged(what: str) -> None:
        assert _listing(run) == before, f"{what} changed the folder"  # no byte, name or mtime

    ts = read_timeseries(run)
    unchanged("read_timeseries")
    assert len(ts) == n and ts["t"].tolist() == [i * 1e-3 for i in range(n)]  # the merged parts
    assert read_timeseries(run, columns=["t", "c3"]).columns.tolist() == ["t", "c3"]
    s = read_summary(run).iloc[0]  # the fault summary recovery would write, as a view
    unchanged("read_summary")
    assert s["status"] == "fault" and s["status_reason"] == RECOVERED_REASON
    assert s["duration_s"] == pytest.approx((n - 1) * 1e-3) and s["trial_id"] == "killed-1"
    assert read_events(run).empty
    unchanged("read_events")
    s2 = read_summary(run, summarize=_toy_summarize).iloc[0]
    assert s2["hop_count"] == int((n - 1) * 1e-3) + 1 and s2["rows_seen"] == n
    assert len(read_events(run, summarize=_toy_summarize)) == s2["hop_count"]
    assert results.recovered_view(run, _toy_summarize).summary_is_new
    assert results.read_provenance(run)["trial_id"] == "killed-1"
    assert results.read_file_metadata(parts[0])["kind"] == "timeseries"
    assert is_incomplete(run) and not is_running(run)
    unchanged("the readers")

    # recover() is what writes, and it writes what the readers showed
    rep = recover(run, summarize=_toy_summarize)
    assert rep.summary_written and rep.events_written and rep.rows == n
    on_disk = pq.read_table(run / "summary.parquet").to_pandas().iloc[0]
    assert on_disk.drop("wall_time_s").equals(s2.drop("wall_time_s"))
    assert pq.read_table(run / "events.parquet").num_rows == s2["hop_count"]


def test_readers_leave_temp_files_and_unreadable_parts_alone(tmp_path):
    run = tmp_path / "run"
    _crashed_folder(run)
    parts = run / "timeseries.parts"
    (parts / "part-000002.arrow").write_bytes(b"garbage")
    (parts / ".part-000004.arrow.999.tmp").write_bytes(b"PAR1half")
    before = _listing(run)
    assert len(read_timeseries(run)) == 200
    assert read_summary(run)["data_gap_parts"].iloc[0] == 1
    read_events(run, summarize=_toy_summarize)
    assert _listing(run) == before


def _crashed_folder(run: Path, n_flushes: int = 3, rows_per: int = 100) -> int:
    """A folder as a crash leaves it: parts on disk, no summary (no subprocess needed)."""
    rec = TrialRecorder(run, _prov(), CONFIG, background=False)
    for f in range(n_flushes):
        for i in range(rows_per):
            rec.log(_row(f * rows_per + i))
        rec.flush()
    rec.close()  # like __exit__ without finish(): parts stay
    return n_flushes * rows_per


def test_half_written_temp_file_is_ignored(tmp_path):
    run = tmp_path / "run"
    n = _crashed_folder(run)
    parts = run / "timeseries.parts"
    good = (parts / "part-000001.arrow").read_bytes()
    tmp = parts / ".part-000004.arrow.12345.tmp"
    tmp.write_bytes(good[: len(good) // 2])  # killed in the middle of writing a part
    (run / ".summary.parquet.12345.tmp").write_bytes(b"PAR1\x00\x00")

    report = recover(run)
    assert report.rows == n and report.parts_merged == 3 and not report.bad_parts
    assert sorted(p.name for p in report.temp_files_removed) == [
        ".part-000004.arrow.12345.tmp",
        ".summary.parquet.12345.tmp",
    ]
    assert not tmp.exists()
    assert pq.read_table(run / "timeseries.parquet").num_rows == n


def test_unreadable_part_is_set_aside_not_fatal(tmp_path):
    run = tmp_path / "run"
    _crashed_folder(run)
    (run / "timeseries.parts" / "part-000002.arrow").write_bytes(b"garbage")
    report = recover(run)
    assert report.rows == 200 and [p.name for p in report.bad_parts] == ["part-000002.arrow"]
    assert (run / "timeseries.corrupt" / "part-000002.arrow").exists()
    assert report.warnings


def _strip_part_keys(run: Path) -> None:
    """Make the parts look like ones written before part_first_row / first_t existed."""
    for p in (run / "timeseries.parts").glob("part-*"):
        t = read_part_table(p)
        md = {
            k: v
            for k, v in t.schema.metadata.items()
            if k not in (b"ramiel_lab.part_first_row", b"ramiel_lab.first_t")
        }
        pq.write_table(t.replace_schema_metadata(md), p)


@pytest.mark.parametrize(
    "bad, rows, gap_s, where, t_first, old_format",
    [
        (2, 100, 0.100, "between t=0.099 s and t=0.200 s", 0.0, False),
        (1, 100, 0.100, "before t=0.100 s", 0.100, False),  # time starts at 0.1 s
        (3, None, math.nan, "after t=0.199 s", 0.0, False),  # nothing after it tells its size
        (2, None, 0.100, "between t=0.099 s and t=0.200 s", 0.0, True),  # parts of an older version
    ],
)
def test_recover_records_the_hole_an_unreadable_part_leaves(
    tmp_path, bad, rows, gap_s, where, t_first, old_format
):
    run = tmp_path / "run"
    _crashed_folder(run)  # 3 parts of 100 rows, t = 0.000, 0.001, ...
    if old_format:
        _strip_part_keys(run)
    (run / "timeseries.parts" / f"part-{bad:06d}.arrow").write_bytes(b"garbage")
    view = read_summary(run).iloc[0]
    rep = recover(run)
    assert rep.rows == 200 and [p.name for p in rep.bad_parts] == [f"part-{bad:06d}.arrow"]
    ts = pq.read_table(run / "timeseries.parquet").column("t").to_pylist()
    assert ts[0] == pytest.approx(t_first)
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert s["data_gap_parts"] == 1 and s["data_gap_rows"] == rows
    if math.isnan(gap_s):
        assert s["data_gap_s"] is None  # unknown: null in Parquet
    else:
        assert s["data_gap_s"] == pytest.approx(gap_s, abs=1e-9)
    assert s["status"] == "fault" and s["status_reason"].startswith(RECOVERED_REASON)
    reason = s["status_reason"]
    assert "data missing" in reason and f"part-{bad:06d}.arrow" in reason and where in reason
    assert (f"{rows} rows" if rows is not None else "rows unknown") in reason
    assert pq.read_schema(run / "summary.parquet").field("data_gap_rows").type == pa.int64()
    # the recover line says it, then and every time after
    assert "DATA MISSING" in str(rep) and where in str(rep)
    again = recover(run)
    assert not again.summary_written and "DATA MISSING" in str(again) and where in str(again)
    # and the readers' view before recovery showed the same summary
    assert view["status_reason"] == reason and view["data_gap_parts"] == 1


def test_a_summary_redone_with_summarize_keeps_the_hole(tmp_path):
    run = tmp_path / "run"
    _crashed_folder(run)
    (run / "timeseries.parts" / "part-000002.arrow").write_bytes(b"garbage")
    first = recover(run)  # without the trial's summarize: no metrics, parts consolidated
    assert first.summary_written and not (run / "events.parquet").exists()
    again = recover(run, summarize=_toy_summarize)  # the parts are gone by now
    assert again.summary_written and again.events_written
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert (s["data_gap_parts"], s["data_gap_rows"]) == (1, 100) and s["hop_count"] == 1
    assert "data missing" in s["status_reason"] and "100 rows" in s["status_reason"]
    assert pq.read_table(run / "events.parquet").num_rows == 1


def test_recover_command_says_data_is_missing(tmp_path):
    run = tmp_path / "run"
    _crashed_folder(run)
    (run / "timeseries.parts" / "part-000002.arrow").write_bytes(b"garbage")
    exe = Path(sys.executable).parent / "ramiel-lab"
    r = subprocess.run([str(exe), "recover", str(run)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    line = r.stdout.splitlines()[0]
    assert line.startswith(f"{run}: recovered 200 timeseries rows")
    assert "DATA MISSING" in line and "100 rows" in line and "0.100 s" in line


def test_recover_is_idempotent(tmp_path):
    run = tmp_path / "run"
    n = _crashed_folder(run)
    first = recover(run)
    assert first.was_incomplete and first.summary_written and first.timeseries_written
    snapshot = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    second = recover(run)
    assert (
        not second.was_incomplete and not second.summary_written and not second.timeseries_written
    )
    assert second.rows == n and second.status == "fault"
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == snapshot
    # and on a cleanly finished folder it changes nothing either
    done = tmp_path / "done"
    with TrialRecorder(done, _prov(), CONFIG) as rec:
        rec.log(_row(0))
        rec.finish({"status": "completed"})
    before = {p.name: p.read_bytes() for p in done.iterdir()}
    rep = recover(done)
    assert rep.status == "completed" and not rep.summary_written
    assert {p.name: p.read_bytes() for p in done.iterdir()} == before


def test_recover_with_summarize_merges_fields(tmp_path):
    run = tmp_path / "run"
    n = _crashed_folder(run)
    seen = {}

    def summarize(df, prov):
        seen["rows"], seen["trial_id"] = len(df), prov["trial_id"]
        return {"hop_count": 4, "apex_cog_height_m": 1.25, "extra_metric": 3.5}

    # a recovery without summarize first ...
    assert recover(run).summary_written and read_summary(run)["hop_count"].isna().all()
    # ... and an explicit recover(summarize=...) then fills the fields in
    rep = recover(run, summarize=summarize)
    assert rep.summary_written and seen == {"rows": n, "trial_id": _prov()["trial_id"]}
    s = pq.read_table(run / "summary.parquet").to_pylist()[0]
    assert s["status"] == "fault" and s["hop_count"] == 4 and s["apex_cog_height_m"] == 1.25
    assert s["extra_metric"] == 3.5 and s["status_reason"] == RECOVERED_REASON
    assert not recover(run, summarize=summarize).summary_written  # idempotent

    run2 = tmp_path / "run2"
    _crashed_folder(run2)
    recover(run2, summarize=lambda df, prov: {"status": "fell", "status_reason": "tipped over"})
    s2 = pq.read_table(run2 / "summary.parquet").to_pylist()[0]
    assert (s2["status"], s2["status_reason"]) == ("fell", "tipped over")


def test_exit_by_exception_flushes_and_leaves_parts(tmp_path):
    run = tmp_path / "run"
    with pytest.raises(RuntimeError, match="boom"):
        with TrialRecorder(run, _prov(), CONFIG, flush_interval_s=1.0, flush_rows=10_000) as rec:
            for i in range(250):
                rec.log(_row(i))
            raise RuntimeError("boom")
    assert not is_running(run) and is_incomplete(run)
    assert (
        sum(read_part_table(p).num_rows for p in (run / "timeseries.parts").glob("part-*"))
        == 250
    )
    assert read_events(run).columns.tolist() == EVENT_COLUMNS  # no events written
    assert read_summary(run)["status"].tolist() == ["fault"]  # the view recovery would write ...
    assert not (run / "summary.parquet").exists() and is_incomplete(
        run
    )  # ... not written by reading
    assert recover(run).summary_written
    assert pq.read_table(run / "summary.parquet").column("status").to_pylist() == ["fault"]


def test_crash_between_summary_and_consolidation_keeps_real_status(tmp_path, monkeypatch):
    run = tmp_path / "run"
    rec = TrialRecorder(run, _prov(), CONFIG)
    for i in range(300):
        rec.log(_row(i))

    def die(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(results.recorder, "consolidate_timeseries", die)
    with pytest.raises(KeyboardInterrupt):
        rec.finish({"status": "completed", "hop_count": 5})
    monkeypatch.undo()
    rec.close()
    assert is_incomplete(run)
    rep = recover(run)
    assert rep.rows == 300 and not rep.summary_written and rep.status == "completed"
    assert pq.read_table(run / "summary.parquet").column("hop_count").to_pylist() == [5]


def test_recover_refuses_a_folder_that_is_not_a_trial(tmp_path):
    with pytest.raises(results.NotATrialFolderError) as ei:
        recover(tmp_path)
    assert isinstance(ei.value, FileNotFoundError) and isinstance(ei.value, results.RamielError)


def test_live_trial_is_not_recovered_but_readable(tmp_path):
    run = tmp_path / "run"
    with TrialRecorder(run, _prov(), CONFIG, background=False) as rec:
        for i in range(100):
            rec.log(_row(i))
        rec.flush()
        rec.log(_row(100))  # buffered, not yet on disk
        assert is_running(run) and is_incomplete(run)
        with pytest.raises(TrialInProgressError):
            recover(run)
        with pytest.raises(TrialInProgressError):
            read_summary(run)
        assert len(read_timeseries(run)) == 100  # live, read-only view of the flushed rows
        assert (run / "timeseries.parts").exists()
        rec.finish({"status": "completed"})
    assert not is_running(run) and pq.read_table(run / "timeseries.parquet").num_rows == 101


def test_background_writer_flushes_without_further_log_calls(tmp_path):
    """The flush does not wait for the next log(): rows of a caller that went quiet (a
    stalled loop, a long computation) reach the disk on the writer's own timer."""
    run = tmp_path / "run"
    parts = run / "timeseries.parts"

    def on_disk() -> int:
        return (
            sum(read_part_table(p).num_rows for p in parts.glob("part-*"))
            if parts.exists()
            else 0
        )

    with TrialRecorder(run, _prov(), CONFIG, flush_interval_s=0.2, flush_rows=10_000) as rec:
        rec.log(_row(0))
        t_end = time.monotonic() + 2.0  # 0.2 s promised; generous for a loaded machine
        while on_disk() < 1 and time.monotonic() < t_end:
            time.sleep(0.01)
        assert on_disk() == 1  # the first row alone, early
        for i in range(1, 50):
            rec.log(_row(i))
        t_end = time.monotonic() + 2.0
        while (on_disk() < 50 or rec.rows_flushed < 50) and time.monotonic() < t_end:
            time.sleep(0.01)
        assert on_disk() == 50 and rec.rows_flushed == 50
        rec.finish({"status": "completed"})


def test_log_writes_the_part_itself_when_the_writer_is_late(tmp_path, monkeypatch):
    """A writer thread held up (here: a 1.5 s fsync) must not hold the rows back: past
    0.6 x flush_interval_s, log() writes the part itself (its fsync left for later)."""
    sync = TrialRecorder._sync_parts

    def slow_sync(self):
        if threading.current_thread().name.startswith("ramiel-lab-writer"):
            time.sleep(1.5)
        sync(self)

    monkeypatch.setattr(TrialRecorder, "_sync_parts", slow_sync)
    run = tmp_path / "run"
    logged_at = []
    with TrialRecorder(run, _prov(), CONFIG, flush_interval_s=0.2, flush_rows=10_000) as rec:
        t_end = time.monotonic() + 1.0
        i = 0
        while time.monotonic() < t_end:
            rec.log(_row(i))
            logged_at.append(time.time())
            i += 1
            time.sleep(0.001)
        parts = sorted((run / "timeseries.parts").glob("part-*"))
        rows, lags = 0, []
        for p in parts:
            lags.append(p.stat().st_mtime - logged_at[rows])  # oldest row of the part
            rows += read_part_table(p).num_rows
        assert len(parts) >= 4 and max(lags) <= 0.2 + 0.05, lags
        assert rows >= sum(t <= time.time() - 0.25 for t in logged_at)
        assert rec.overdue_flushes >= 3  # and it was log() that wrote them
        rec.finish({"status": "completed"})
    assert pq.read_table(run / "timeseries.parquet").num_rows == i


def test_time_based_flush(tmp_path):
    run = tmp_path / "run"
    with TrialRecorder(run, _prov(), CONFIG, flush_interval_s=0.05, background=False) as rec:
        rec.log(_row(0))
        time.sleep(0.06)
        rec.log(_row(1))
        assert rec.rows_flushed == 2
        rec.finish({"status": "completed"})
    with pytest.raises(ValueError):
        TrialRecorder(tmp_path / "r2", _prov(), CONFIG, flush_interval_s=2.0)


# --------------------------------------------------------------------------- provenance


def test_git_commit_inside_and_outside_a_checkout(tmp_path, monkeypatch):
    assert provmod.git_commit(tmp_path) == "unknown"
    sha = provmod.git_commit()
    repo = Path(provmod.__file__).resolve().parents[1]
    if not (repo / ".git").exists():
        assert sha == "unknown"
        return
    assert len(sha) == 40 and all(c in "0123456789abcdef" for c in sha)
    # without a git binary the commit is read from .git directly
    monkeypatch.setenv("PATH", str(tmp_path))
    assert provmod.git_commit() == sha
    assert provmod.git_dirty() is None


def test_base_provenance_fields():
    p = provmod.base_provenance(trial_id="x", seed=1, calibration_id=None, series_id="s")
    for key in provmod.PROVENANCE_KEYS:
        assert key in p
    assert p["seed"] == 1 and p["trial_id"] == "x" and p["version"] == provmod.package_version()
    assert p["python_version"].count(".") == 2 and p["hostname"]
    json.dumps(p)
    assert provmod.base_provenance(git_commit="abc")["git_commit"] == "abc"
