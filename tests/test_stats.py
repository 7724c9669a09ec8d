"""``ramiel-lab stats`` and ``ramiel-lab plot`` on real trial folders.

The acceptance tests run two small real series (continuous_hop with 1, 2 and 2, 3 hops)
and recompute every number ``stats --format json`` reports from the Parquet files with
DuckDB and SciPy called directly — never through ``ramiel_lab_analysis``. The other
tests use copies of those folders (a killed trial made from a real one, a corrupt file,
a foreign file) or small synthetic summaries (pooling: other backend / robot instance /
hop-count source).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import duckdb
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import scipy.stats as st
from click.testing import CliRunner

from ramiel_lab.cli import cli

EXE = str(Path(sys.executable).parent / "ramiel-lab")
N_RESAMPLES = 9999
SEED = 0

pytestmark = pytest.mark.slow


# --------------------------------------------------------------------------- fixtures


def _run(args: list[str], cwd: Path) -> None:
    r = subprocess.run([EXE, *args], cwd=cwd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Two real series under one results root: A = 1 and 2 hops of 0.4 m, B = 2 and 4 hops
    of 0.3 m, seed 1 (the first run also calibrates, which leaves a calibration trial
    folder in the root: not a hop trial).

    ``RAMIEL_LAB_STATS_TEST_RUNS=DIR`` reuses (or first makes) them in DIR — for checking
    by hand that each test fails when the code is broken, without re-running the trials."""
    keep = os.environ.get("RAMIEL_LAB_STATS_TEST_RUNS")
    base = Path(keep) if keep else tmp_path_factory.mktemp("stats")
    root = base / "runs"
    if not (keep and len(list(root.glob("series-*"))) == 2):
        shutil.rmtree(root, ignore_errors=True)
        base.mkdir(parents=True, exist_ok=True)
        # one worker (series run in parallel by default): the trials' start times, and so
        # the tables' trial order checked below, are the sweep's order
        _run(["run", "-m", "hydra.launcher.n_jobs=1", "trial=continuous_hop", "trial.hops=1,2",
              f"results_dir={root}"], base)
        _run(["run", "-m", "hydra.launcher.n_jobs=1", "trial=continuous_hop", "trial.hops=2,4",
              "trial.hop_height_m=0.3", "seed=1", f"results_dir={root}"], base)
    series = sorted(root.glob("series-*"))
    assert len(series) == 2
    return {"base": base, "root": root, "A": series[0], "B": series[1]}


def stats(*args: str) -> Any:
    """``ramiel-lab stats ARGS`` in-process (the click command itself)."""
    return CliRunner().invoke(cli, ["stats", *map(str, args)], catch_exceptions=False)


def stats_json(*args: str) -> dict[str, Any]:
    r = stats(*args, "--format", "json")
    assert r.exit_code == 0, r.stderr
    return json.loads(r.stdout)


def tree_digest(root: Path) -> dict[str, str]:
    """Every file (and folder) under root with a hash of its bytes: proof nothing changed."""
    out = {}
    for p in sorted(root.rglob("*")):
        out[str(p.relative_to(root))] = (hashlib.sha256(p.read_bytes()).hexdigest()
                                         if p.is_file() else "dir")
    return out


def trial_dirs(series: Path) -> list[Path]:
    return sorted(p for p in series.iterdir() if (p / "summary.parquet").is_file())


# --------------------------------------------------------------------------- DuckDB side


def duck_trials(glob: str) -> list[dict[str, Any]]:
    """Every hop trial's summary with its robot instance and start time (kv metadata),
    ordered as a lab would number them: per group, by start time."""
    q = f"""
        with s as (select * from read_parquet('{glob}', union_by_name=true, filename=true)),
             kv as (select file_name, decode(key) as k, decode(value) as v
                    from parquet_kv_metadata('{glob}'))
        select s.trial_id, s.trial, s.backend, s.event_source, s.seed, s.status,
               s.hop_count, s.commanded_cog_height_m, s.takeoff_cog_height_m,
               s.apex_cog_height_m, s.cog_jump_height_m,
               s.commanded_cog_height_m - s.cog_jump_height_m as shortfall_m,
               ri.v as robot_instance, t0.v as start_time
        from s
        join kv ri on ri.file_name = s.filename and ri.k = 'ramiel_lab.robot_instance'
        join kv t0 on t0.file_name = s.filename and t0.k = 'ramiel_lab.start_time'
        where s.hop_count is not null
        order by s.trial, s.backend, robot_instance, s.event_source, start_time, s.trial_id
    """
    rel = duckdb.sql(q)
    return [dict(zip(rel.columns, row, strict=True)) for row in rel.fetchall()]


def duck_groups(glob: str, threshold: int = 5) -> list[dict[str, Any]]:
    q = f"""
        with s as (select * from read_parquet('{glob}', union_by_name=true, filename=true)),
             kv as (select file_name, decode(value) as v from parquet_kv_metadata('{glob}')
                    where decode(key) = 'ramiel_lab.robot_instance')
        select s.trial, s.backend, kv.v as robot_instance, s.event_source,
               count(s.hop_count) as n, avg(s.hop_count) as mean, median(s.hop_count) as median,
               stddev_samp(s.hop_count) as std, min(s.hop_count) as min, max(s.hop_count) as max,
               count_if(s.hop_count >= {threshold}) as at_least,
               count(s.cog_jump_height_m) as j_n, avg(s.cog_jump_height_m) as j_mean,
               median(s.cog_jump_height_m) as j_median, stddev_samp(s.cog_jump_height_m) as j_std,
               min(s.cog_jump_height_m) as j_min, max(s.cog_jump_height_m) as j_max
        from s join kv on kv.file_name = s.filename
        where s.hop_count is not null
        group by all order by all
    """
    rel = duckdb.sql(q)
    return [dict(zip(rel.columns, row, strict=True)) for row in rel.fetchall()]


def wilson(k: int, n: int, conf: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval from its formula."""
    z = st.norm.ppf(1 - (1 - conf) / 2)
    centre = (k + z * z / 2) / (n + z * z)
    half = z * math.sqrt(k * (n - k) / n + z * z / 4) / (n + z * z)
    return max(0.0, centre - half), min(1.0, centre + half)


def scipy_boot(x: list[float], stat) -> tuple[float, float] | None:
    if len(x) < 2:
        return None
    r = st.bootstrap((np.asarray(x, float),), stat, n_resamples=N_RESAMPLES,
                     method="percentile", rng=np.random.default_rng(SEED))
    return float(r.confidence_interval.low), float(r.confidence_interval.high)


def assert_ci(got: dict[str, Any], want: tuple[float, float] | None) -> None:
    if want is None:
        assert got["low"] is None and got["high"] is None
    else:
        assert got["low"] == pytest.approx(want[0], rel=1e-12, abs=1e-15)
        assert got["high"] == pytest.approx(want[1], rel=1e-12, abs=1e-15)


def key_of(row: dict[str, Any]) -> tuple[str, str, str, str]:
    return (row["trial"], row["backend"], row["robot_instance"], row["event_source"])


def check_against_duckdb(rep: dict[str, Any], glob: str, threshold: int = 5) -> None:
    trials = duck_trials(glob)
    groups = duck_groups(glob, threshold)
    by_key = {key_of(g["key"]): g for g in rep["groups"]}
    assert set(by_key) == {key_of(g) for g in groups}
    assert rep["counts"]["groups"] == len(groups)
    assert rep["counts"]["with_hop_count"] == len(trials)
    for dg in groups:
        g = by_key[key_of(dg)]
        rows = [t for t in trials if key_of(t) == key_of(dg)]
        # the tables, trial by trial, in start-time order
        assert [t["index"] for t in g["trials"]] == list(range(1, len(rows) + 1))
        for got, want in zip(g["trials"], rows, strict=True):
            for c in ("trial_id", "seed", "status", "hop_count"):
                assert got[c] == want[c], c
            for c in ("commanded_cog_height_m", "takeoff_cog_height_m", "apex_cog_height_m",
                      "cog_jump_height_m", "shortfall_m"):
                assert got[c] == pytest.approx(want[c], rel=1e-12), c
        # series statistics
        h = g["hop_count"]
        assert h["n"] == dg["n"]
        for c in ("mean", "median", "std", "min", "max"):
            if dg[c] is None:
                assert h[c] is None, c
            else:
                assert h[c] == pytest.approx(dg[c], rel=1e-12, abs=1e-12), c
        x = [float(t["hop_count"]) for t in rows]
        assert_ci(h["mean_ci"], scipy_boot(x, np.mean))
        assert_ci(h["median_ci"], scipy_boot(x, np.median))
        j = g["cog_jump_height_m"]
        assert j["n"] == dg["j_n"]
        for c in ("mean", "median", "std", "min", "max"):
            want = dg[f"j_{c}"]
            if want is None:
                assert j[c] is None, c
            else:
                assert j[c] == pytest.approx(want, rel=1e-12, abs=1e-12), c
        xj = [t["cog_jump_height_m"] for t in rows if t["cog_jump_height_m"] is not None]
        assert_ci(j["mean_ci"], scipy_boot(xj, np.mean))
        assert_ci(j["median_ci"], scipy_boot(xj, np.median))
        # share ≥ threshold with its Wilson interval
        th = g["threshold"]
        assert (th["threshold"], th["at_least"], th["n"]) == (threshold, dg["at_least"], dg["n"])
        assert th["share"] == pytest.approx(dg["at_least"] / dg["n"], rel=1e-12)
        lo, hi = wilson(dg["at_least"], dg["n"])
        assert th["wilson_low"] == pytest.approx(lo, rel=1e-9, abs=1e-12)
        assert th["wilson_high"] == pytest.approx(hi, rel=1e-9, abs=1e-12)


# --------------------------------------------------------------------------- acceptance


def test_every_number_matches_duckdb(runs):
    root = runs["root"]
    before = tree_digest(root)
    rep = stats_json(root)
    glob = f"{root}/**/summary.parquet"
    check_against_duckdb(rep, glob)
    n_summaries = duckdb.sql(f"select count(*) from read_parquet('{glob}', "
                             "union_by_name=true)").fetchall()[0][0]
    assert rep["counts"]["trial_folders"] == rep["counts"]["summarised"] == n_summaries
    # the calibration trial is read, but has no hop count: left out of the tables
    assert [o["trial"] for o in rep["other_trials"]] == ["calibration"]
    assert rep["settings"]["bootstrap"]["n_resamples"] == N_RESAMPLES
    assert rep["settings"]["bootstrap"]["method"] == "percentile"
    # the hop counts are the real ones: 1, 2 (A) then 2, 4 (B), in start-time order
    (g,) = rep["groups"]
    assert [t["hop_count"] for t in g["trials"]] == [1, 2, 2, 4]
    assert g["hop_count"]["median"] == 2 and g["hop_count"]["mean"] == 2.25
    assert all(t["status"] == "completed" for t in g["trials"])
    assert tree_digest(root) == before, "stats wrote into the folders it read"


def test_threshold_option_is_recomputed(runs):
    rep = stats_json(runs["root"], "--threshold", "2")
    check_against_duckdb(rep, f"{runs['root']}/**/summary.parquet", threshold=2)
    assert rep["groups"][0]["threshold"]["at_least"] == 3


def test_markdown_prints_the_json_numbers(runs):
    rep = stats_json(runs["root"])
    md = stats(runs["root"]).stdout
    g = rep["groups"][0]
    # the paper's layout: Trial | 1 … N / Number of continuous jumps
    hops = [t["hop_count"] for t in g["trials"]]
    header = re.search(r"^\| Trial +\|(.*)\|$", md, re.M)
    assert header and [c.strip() for c in header.group(1).split("|")] == \
        [str(i) for i in range(1, len(hops) + 1)]
    row = re.search(r"^\| Number of continuous jumps \|(.*)\|$", md, re.M)
    assert row and [int(c) for c in row.group(1).split("|")] == hops
    stats_row = re.search(r"^\| hop count +\|(.*)\|$", md, re.M)
    cells = [c.strip() for c in stats_row.group(1).split("|")]
    h = g["hop_count"]
    assert cells[:6] == [str(h["n"]), f"{h['mean']:.2f}", f"{h['median']:.2f}",
                         f"{h['std']:.2f}", str(int(h["min"])), str(int(h["max"]))]
    assert cells[6] == f"[{h['mean_ci']['low']:.2f}, {h['mean_ci']['high']:.2f}]"
    for t in g["trials"]:  # apex table: commanded, take-off, apex, jump, shortfall
        line = re.search(rf"^\| {t['index']} +\| +{t['commanded_cog_height_m']:.2f} \|(.*)\|$",
                         md, re.M)
        assert line, t
        assert [c.strip() for c in line.group(1).split("|")] == [
            f"{t[c]:.3f}" for c in ("takeoff_cog_height_m", "apex_cog_height_m",
                                    "cog_jump_height_m", "shortfall_m")]
    th = g["threshold"]
    assert f"{th['wilson_low'] * 100:.1f}, {th['wilson_high'] * 100:.1f}] %" in md


def test_markdown_tables_are_well_formed(runs):
    md = stats(runs["root"], "--by", "trial.hops").stdout
    blocks = re.findall(r"((?:^\|.*\|\n)+)", md, re.M)
    assert len(blocks) >= 10
    for b in blocks:
        lines = b.strip("\n").split("\n")
        n = [len(re.findall(r"(?<!\\)\|", ln)) for ln in lines]
        assert len(set(n)) == 1, b  # every row has the header's number of cells
        assert re.fullmatch(r"\|(-+:?\|)+", lines[1]), b


def test_latex_booktabs_well_formed(runs):
    r = stats(runs["root"], "--format", "latex")
    assert r.exit_code == 0
    tex = r.stdout
    assert tex.count("\\begin{tabular}") == tex.count("\\end{tabular}") >= 5
    for m in re.finditer(r"\\begin\{tabular\}\{([lcr]+)\} \\toprule\n(.*?)\\end\{tabular\}",
                         tex, re.S):
        ncol = len(m.group(1))
        body = m.group(2)
        assert body.count("\\midrule") == 1 and body.rstrip().endswith("\\bottomrule")
        rows = [ln for ln in body.splitlines() if ln.strip()]
        for ln in rows:
            assert ln.count("&") - ln.count("\\&") == ncol - 1, ln
            assert ln.rstrip().endswith(("\\\\", "\\midrule", "\\bottomrule")), ln
    # nothing a LaTeX compiler chokes on: every _, %, # and & in text is escaped
    text = re.sub(r"\\[a-zA-Z]+|\\[_%#&{}$]|\$\\geq\$|\$\\cdot\$", "", tex)
    text = "\n".join(ln for ln in text.splitlines() if not ln.startswith("%"))
    assert not re.search(r"[_%#]", text)
    assert "Number of continuous jumps & 1 & 2 & 2 & 4" in tex
    assert tex.count("\\begin{table") == tex.count("\\end{table")
    if shutil.which("pdflatex"):  # pragma: no cover - only where TeX is installed
        doc = runs["base"] / "t.tex"
        doc.write_text("\\documentclass{article}\\usepackage{booktabs}\\begin{document}\n"
                       + tex + "\\end{document}\n")
        p = subprocess.run(["pdflatex", "-interaction=nonstopmode", doc.name],
                           cwd=doc.parent, capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stdout[-2000:]


def test_csv_is_one_long_table_with_the_json_numbers(runs, tmp_path):
    out = tmp_path / "t.csv"
    r = stats(runs["root"], "--format", "csv", "--out", out)
    assert r.exit_code == 0 and r.stdout == ""
    assert f"wrote {out}" in r.stderr
    rows = list(csv.reader(io.StringIO(out.read_text())))
    assert rows[0] == ["section", "group", "row", "column", "value"]
    assert all(len(x) == 5 for x in rows)
    rep = stats_json(runs["root"])
    hops = [float(x[4]) for x in rows[1:] if x[0] == "hop_counts"]
    assert hops == [t["hop_count"] for t in rep["groups"][0]["trials"]]
    mean = [float(x[4]) for x in rows if x[0] == "statistics" and x[2] == "hop count"
            and x[3] == "mean"]
    assert mean == [rep["groups"][0]["hop_count"]["mean"]]


def test_by_config_key_groups_and_is_recomputed(runs):
    rep = stats_json(runs["root"], "--by", "trial.hops")
    by = {g["key"]["by"]["trial.hops"]: [t["hop_count"] for t in g["trials"]]
          for g in rep["groups"]}
    assert by == {1: [1], 2: [2, 2], 4: [4]}
    g2 = next(g for g in rep["groups"] if g["key"]["by"]["trial.hops"] == 2)
    assert g2["hop_count"]["mean"] == 2 and g2["hop_count"]["std"] == 0
    assert g2["hop_count"]["mean_ci"]["note"] == "all equal"
    g1 = next(g for g in rep["groups"] if g["key"]["by"]["trial.hops"] == 1)
    assert g1["hop_count"]["std"] is None and g1["hop_count"]["mean_ci"]["note"] == "n < 2"


def test_unknown_by_key_is_one_line_exit_2(runs):
    r = subprocess.run([EXE, "stats", str(runs["root"]), "--by", "controller.hop.k"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "controller.hop.k" in lines[0], r.stderr
    assert lines[0].startswith("ramiel-lab: error: unknown --by key 'controller.hop.k'")
    assert "controller.hop.k_foot_s" in lines[0]  # a close match is suggested
    assert r.stdout == ""


def test_compare_two_series(runs):
    a, b = runs["A"], runs["B"]
    rep = stats_json("--compare", a, f"{b}/*")
    assert {g["key"]["side"] for g in rep["groups"]} == {"A", "B"}
    (c,) = rep["comparisons"]
    for q in ("hop_count", "cog_jump_height_m"):
        xa = [r[0] for r in duckdb.sql(
            f"select {q} from read_parquet('{a}/*/summary.parquet', filename=true) "
            f"join (select file_name, decode(value) as t0 from parquet_kv_metadata("
            f"'{a}/*/summary.parquet') where decode(key) = 'ramiel_lab.start_time') "
            "on file_name = filename order by t0").fetchall()]
        xb = [r[0] for r in duckdb.sql(
            f"select {q} from read_parquet('{b}/*/summary.parquet', filename=true) "
            f"join (select file_name, decode(value) as t0 from parquet_kv_metadata("
            f"'{b}/*/summary.parquet') where decode(key) = 'ramiel_lab.start_time') "
            "on file_name = filename order by t0").fetchall()]
        d = c["quantities"][q]
        assert (d["a"]["n"], d["b"]["n"]) == (len(xa), len(xb)) == (2, 2)
        assert d["a"]["mean"] == pytest.approx(np.mean(xa), rel=1e-12)
        assert d["b"]["median"] == pytest.approx(np.median(xb), rel=1e-12)
        assert d["mean_difference"] == pytest.approx(np.mean(xa) - np.mean(xb), rel=1e-12)
        boot = st.bootstrap((np.asarray(xa, float), np.asarray(xb, float)),
                            lambda x, y, axis: np.mean(x, axis=axis) - np.mean(y, axis=axis),
                            n_resamples=N_RESAMPLES, method="percentile",
                            rng=np.random.default_rng(SEED))
        assert d["mean_difference_ci"]["low"] == pytest.approx(boot.confidence_interval.low)
        assert d["mean_difference_ci"]["high"] == pytest.approx(boot.confidence_interval.high)
        both = xa + xb
        ties = len(set(both)) < len(both)
        want_method = "exact" if not ties else "permutation-exact"  # n = 2 + 2: 6 splits
        assert d["mann_whitney"]["method"] == want_method
        method = "exact" if not ties else st.PermutationMethod(
            n_resamples=N_RESAMPLES, rng=np.random.default_rng(SEED))
        mw = st.mannwhitneyu(xa, xb, alternative="two-sided", method=method)
        assert d["mann_whitney"]["u"] == pytest.approx(mw.statistic)
        assert d["mann_whitney"]["p"] == pytest.approx(mw.pvalue, rel=1e-12)
    # hop counts A = 1, 2 and B = 2, 4: tied, so the permutation p-value
    assert c["quantities"]["hop_count"]["mean_difference"] == -1.5
    assert c["quantities"]["hop_count"]["mann_whitney"]["method"] == "permutation-exact"
    md = stats("--compare", a, f"{b}/*").stdout
    assert "mean A − B" in md and "| hop count " in md and "permutation-exact" in md
    r = stats(a, "--compare", a, b)
    assert r.exit_code == 2 and "not both" in r.stderr


def test_series_folder_trial_folder_and_glob_inputs(runs):
    a = runs["A"]
    one = trial_dirs(a)[0]
    rep = stats_json(one, f"{runs['B']}/*", str(a / "*" / "summary.parquet"), "/no/such/*")
    assert rep["counts"]["with_hop_count"] == 4  # the A trial given twice counts once
    assert rep["unmatched"] == ["/no/such/*"]
    r = stats(one, "/no/such/*")
    assert "ramiel-lab: warning: /no/such/*: matched nothing" in r.stderr


# --------------------------------------------------------------------------- damaged input


@pytest.fixture
def damaged(runs, tmp_path) -> dict[str, Path]:
    """A copy of series A plus: a killed trial made from a real one (time series split
    into parts, no summary), a corrupt summary, a foreign Parquet summary."""
    root = tmp_path / "runs"
    shutil.copytree(runs["A"], root / "A")
    src = trial_dirs(runs["B"])[0]
    killed = root / "killed-continuous_hop-s9"
    killed.mkdir()
    for name in ("config.yaml", "provenance.json"):
        shutil.copy(src / name, killed / name)
    ts = pq.read_table(src / "timeseries.parquet")
    (killed / "timeseries.parts").mkdir()
    half = ts.num_rows // 2
    for i, part in enumerate((ts.slice(0, half), ts.slice(half)), 1):
        # the recorder's parts are Arrow IPC files (issue 15); older ones were Parquet
        with pa.ipc.new_file(str(killed / "timeseries.parts" / f"part-{i:06d}.arrow"),
                             part.schema) as w:
            w.write_table(part)
    (killed / ".ramiel_lab.lock").write_text("pid=1\n")  # the dead recorder's stale lock
    corrupt = root / "corrupt-trial"
    shutil.copytree(src, corrupt)
    data = (corrupt / "summary.parquet").read_bytes()  # half-written: no footer
    (corrupt / "summary.parquet").write_bytes(data[: len(data) // 2])
    foreign = root / "foreign-trial"
    foreign.mkdir()
    pq.write_table(pa.table({"x": [1, 2], "y": ["a", "b"]}), foreign / "summary.parquet")
    return {"root": root, "killed": killed, "corrupt": corrupt, "foreign": foreign,
            "rows": ts.num_rows}


def test_corrupt_and_foreign_files_are_warned_and_skipped(damaged):
    before = tree_digest(damaged["root"])
    r = stats(damaged["root"], "--format", "json")
    assert r.exit_code == 0
    warns = [ln for ln in r.stderr.splitlines() if ln.startswith("ramiel-lab: warning:")]
    corrupt = [w for w in warns if str(damaged["corrupt"] / "summary.parquet") in w]
    foreign = [w for w in warns if str(damaged["foreign"] / "summary.parquet") in w]
    assert len(corrupt) == 1 and "unreadable Parquet, skipped" in corrupt[0]
    assert len(foreign) == 1 and "foreign Parquet, skipped" in foreign[0]
    rep = json.loads(r.stdout)
    assert rep["counts"]["with_hop_count"] == 2  # series A only
    assert rep["counts"]["skipped_files"] == 2
    check_against_duckdb(rep, f"{damaged['root']}/A/*/summary.parquet")
    assert tree_digest(damaged["root"]) == before


def test_killed_trial_is_shown_not_recovered(damaged):
    before = tree_digest(damaged["root"])
    r = stats(damaged["root"])
    assert r.exit_code == 0
    md = r.stdout
    line = next(ln for ln in md.splitlines() if str(damaged["killed"]) in ln
                and "killed (unrecovered)" in ln)
    assert f"ramiel-lab recover {damaged['killed']}" in line
    assert f"| {damaged['rows']} " in line  # rows flushed, read from the parts' metadata
    rep = stats_json(damaged["root"])
    (k,) = rep["not_summarised"]
    assert k["status"] == "killed (unrecovered)" and k["trial"] == "continuous_hop"
    assert all(t["trial_id"] != k["trial_id"] for g in rep["groups"] for t in g["trials"])
    assert tree_digest(damaged["root"]) == before  # no summary written, parts untouched
    assert not (damaged["killed"] / "summary.parquet").exists()


def test_live_trial_is_running_not_killed(damaged):
    import fcntl

    with open(damaged["killed"] / ".ramiel_lab.lock", "rb") as fh:  # a live recorder's lock
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        rep = stats_json(damaged["root"])
    (k,) = rep["not_summarised"]
    assert k["status"] == "running" and "still being recorded" in k["hint"]


def test_nothing_readable_exits_2(damaged, tmp_path):
    for args in ([tmp_path / "nothing-here"], [damaged["corrupt"], damaged["foreign"]],
                 [damaged["killed"]]):
        r = stats(*args)
        assert r.exit_code == 2, args
        err = [ln for ln in r.stderr.splitlines() if ln.startswith("ramiel-lab: error:")]
        assert len(err) == 1 and "no trial summary could be read" in err[0]
    r = stats(damaged["killed"])
    assert "killed (unrecovered)" in r.stdout and "ramiel-lab recover" in r.stderr


def test_stats_refuses_to_write_into_a_trial_folder(runs):
    one = trial_dirs(runs["A"])[0]
    before = tree_digest(one)
    r = stats(one, "--out", one / "t.md")
    assert r.exit_code == 2 and "never writes to the folders it reads" in r.stderr
    r = stats(one, "--plots", one / "plots")
    assert r.exit_code == 2
    assert tree_digest(one) == before


# --------------------------------------------------------------------------- pooling


def _variant(src: Path, dst: Path, *, trial_id: str, backend: str | None = None,
             robot_instance: str | None = None, event_source: str | None = None) -> None:
    """A synthetic trial folder: src's summary with other identity values (columns and
    the kv metadata that carries them)."""
    dst.mkdir(parents=True)
    t = pq.read_table(src / "summary.parquet")
    md = dict(t.schema.metadata)
    prov = json.loads(md[b"ramiel_lab.provenance"])
    cols = {"trial_id": trial_id, "backend": backend, "event_source": event_source}
    for c, v in cols.items():
        if v is not None:
            t = t.set_column(t.column_names.index(c), c, pa.array([v], pa.string()))
            if c in prov:
                prov[c] = v
            md[f"ramiel_lab.{c}".encode()] = v.encode()
    if robot_instance is not None:
        prov["robot_instance"] = robot_instance
        md[b"ramiel_lab.robot_instance"] = robot_instance.encode()
    md[b"ramiel_lab.provenance"] = json.dumps(prov).encode()
    pq.write_table(t.replace_schema_metadata(md), dst / "summary.parquet")


def test_never_pools_backends_robot_instances_or_hop_sources(runs, tmp_path):
    src = trial_dirs(runs["A"])[1]  # 2 hops
    root = tmp_path / "pool"
    shutil.copytree(src, root / "sim")
    _variant(src, root / "robot", trial_id="t-robot", backend="wire_modules",
             robot_instance="wire_modules-ramiel", event_source="detector")
    _variant(src, root / "instance3", trial_id="t-inst3",
             robot_instance="mujoco-ramiel-instance3")
    # the simulated trials count hops with the robot's detector too (issue 14): the other
    # source is a folder written before, counted from the contact truth
    assert pq.read_table(src / "summary.parquet").column("event_source")[0].as_py() == "detector"
    _variant(src, root / "contact", trial_id="t-contact", event_source="contact")
    rep = stats_json(root)
    check_against_duckdb(rep, f"{root}/*/summary.parquet")
    assert len(rep["groups"]) == 4 and all(len(g["trials"]) == 1 for g in rep["groups"])
    split = rep["separation"]["split_by"]
    assert split["backend"] == ["mujoco", "wire_modules"]
    assert split["robot_instance"] == ["mujoco-ramiel-instance0", "mujoco-ramiel-instance3",
                                       "wire_modules-ramiel"]
    assert split["event_source"] == ["contact", "detector"]
    md = stats(root).stdout
    assert "Kept apart, never pooled" in md
    assert "hop count from the controller's detector" in md
    assert "hop count from contact truth (simulator)" in md
    assert md.count("\n## ") == 4


# --------------------------------------------------------------------------- the paper


PAPER_HOPS = [2, 2, 2, 3, 8, 5, 2, 2, 2, 2, 6, 2, 0, 7, 2, 6]  # Table II


@pytest.fixture
def paper_series(runs, tmp_path) -> Path:
    """The paper's 16 hop counts as summaries (synthetic: a real summary with its hop
    count and CoG heights replaced, start times in trial order)."""
    src = trial_dirs(runs["A"])[0]
    t0 = pq.read_table(src / "summary.parquet")
    root = tmp_path / "paper"
    rng = np.random.default_rng(7)
    for i, h in enumerate(PAPER_HOPS):
        t = t0
        jump = float(rng.uniform(0.25, 0.45))
        for c, v, typ in (("trial_id", f"paper-{i + 1:02d}", pa.string()),
                          ("hop_count", h, pa.int64()), ("cog_jump_height_m", jump, pa.float64()),
                          ("seed", i, pa.int64())):
            t = t.set_column(t.column_names.index(c), c, pa.array([v], typ))
        md = dict(t.schema.metadata)
        md[b"ramiel_lab.start_time"] = f"2022-01-13T10:{i:02d}:00+00:00".encode()
        d = root / f"paper-{i + 1:02d}"
        d.mkdir(parents=True)
        pq.write_table(t.replace_schema_metadata(md), d / "summary.parquet")
    return root


def test_paper_table_ii(paper_series):
    rep = stats_json(paper_series)
    check_against_duckdb(rep, f"{paper_series}/*/summary.parquet")
    (g,) = rep["groups"]
    assert [t["hop_count"] for t in g["trials"]] == PAPER_HOPS
    th = g["threshold"]
    assert (th["at_least"], th["n"]) == (5, 16)  # "5 of 16 trials >= 5 hops"
    assert (g["hop_count"]["min"], g["hop_count"]["max"]) == (0, 8)
    tex = stats(paper_series, "--format", "latex").stdout
    assert "Trial & 1 & 2 & 3 & 4 & 5 & 6 & 7 & 8 & 9 & 10 & 11 & 12 & 13 & 14 & 15 & 16" in tex
    assert "Number of continuous jumps & " + " & ".join(map(str, PAPER_HOPS)) in tex
    assert "\\begin{table*}" in tex  # the paper's wide table


def test_bootstrap_seed_and_resamples_options(paper_series):
    glob = f"{paper_series}/*/summary.parquet"
    x = [r[0] for r in duckdb.sql(f"select cog_jump_height_m from read_parquet('{glob}') "
                                  "order by trial_id").fetchall()]
    for seed, n in ((0, N_RESAMPLES), (1, N_RESAMPLES), (3, 2000)):
        rep = stats_json(paper_series, "--seed", seed, "--resamples", n)
        want = st.bootstrap((np.asarray(x),), np.mean, n_resamples=n, method="percentile",
                            rng=np.random.default_rng(seed)).confidence_interval
        got = rep["groups"][0]["cog_jump_height_m"]["mean_ci"]
        assert (got["low"], got["high"]) == pytest.approx((want.low, want.high), rel=1e-12)
        assert rep["settings"]["bootstrap"]["seed"] == seed
        assert rep["settings"]["bootstrap"]["n_resamples"] == n
    r0 = stats_json(paper_series)["groups"][0]["cog_jump_height_m"]["mean_ci"]
    r1 = stats_json(paper_series, "--seed", "1")["groups"][0]["cog_jump_height_m"]["mean_ci"]
    assert r0 != r1  # the seed matters, and is reported
    assert stats_json(paper_series)["groups"][0]["cog_jump_height_m"]["mean_ci"] == r0


# --------------------------------------------------------------------------- plots


def _png_pixels(path: Path) -> np.ndarray:
    from matplotlib.image import imread

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return imread(path)[..., :3]


def _has_color(img: np.ndarray, rgb: tuple[float, float, float], tol: float = 0.02) -> bool:
    return bool(np.any(np.all(np.abs(img - np.asarray(rgb)) < tol, axis=-1)))


def _shade(color: str, alpha: float) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    c = np.asarray(to_rgb(color))
    return tuple(alpha * c + (1 - alpha) * np.ones(3))


def test_stance_orange_flight_blue():
    from matplotlib.colors import to_rgb
    from matplotlib.figure import Figure
    from ramiel_lab_analysis.plots import shade_phases

    ax = Figure().subplots()
    t = np.arange(7.0)
    phase = np.array(["sit", "stance", "stance", "flight", "flight", "stance", "land"])
    assert shade_phases(ax, t, phase)
    spans = sorted((p.get_x(), p.get_x() + p.get_width(), p.get_facecolor()[:3])
                   for p in ax.patches)
    assert [(a, b) for a, b, _ in spans] == [(1, 3), (3, 5), (5, 6)]
    assert np.allclose([c for _, _, c in spans],
                       [to_rgb("tab:orange"), to_rgb("tab:blue"), to_rgb("tab:orange")])


def test_plot_run_writes_pngs_next_to_the_run(runs, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(trial_dirs(runs["B"])[1], run)  # 4 hops
    r = CliRunner().invoke(cli, ["plot", str(run)], catch_exceptions=False)
    assert r.exit_code == 0, r.stderr
    names = {"cog.png", "joints.png", "tensions.png"}
    assert {p.name for p in (run / "plots").iterdir()} == names
    for n in names:
        assert f"wrote {run / 'plots' / n}" in r.stdout
        img = _png_pixels(run / "plots" / n)
        assert img.shape[0] > 400 and img.shape[1] > 800 and img.std() > 0.05
    cog = _png_pixels(run / "plots" / "cog.png")  # stance orange and flight blue shading
    assert _has_color(cog, _shade("tab:orange", 0.22))
    assert _has_color(cog, _shade("tab:blue", 0.16))


def test_plot_killed_trial_from_its_parts(damaged, tmp_path):
    before = tree_digest(damaged["killed"])
    r = CliRunner().invoke(cli, ["plot", str(damaged["killed"]), "--out", str(tmp_path / "p")],
                           catch_exceptions=False)
    assert r.exit_code == 0, r.stderr
    assert (tmp_path / "p" / "cog.png").stat().st_size > 10_000
    assert tree_digest(damaged["killed"]) == before


def test_stats_plots(runs, tmp_path):
    out = tmp_path / "figs"
    root = tmp_path / "runs"
    shutil.copytree(runs["root"], root)
    bad_events = trial_dirs(next(root.glob("series-*")))[0] / "events.parquet"
    bad_events.write_bytes(b"PAR1 not really")
    r = stats(root, "--by", "trial.hops", "--plots", out)
    assert r.exit_code == 0, r.stderr
    assert f"ramiel-lab: warning: {bad_events}: unreadable Parquet, skipped" in r.stderr
    names = ["hop_count_histogram.png", "apex_per_hop.png", "commanded_vs_reached.png"]
    for n in names:
        assert f"wrote {out / n}" in r.stderr
        img = _png_pixels(out / n)
        assert img.std() > 0.05
    # one bar/marker colour per group (three trial.hops values): C0, C1, C2 all drawn
    hist = _png_pixels(out / "hop_count_histogram.png")
    from matplotlib.colors import to_rgb

    for c in ("C0", "C1", "C2"):
        assert _has_color(hist, to_rgb(c)), c
