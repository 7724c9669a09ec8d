"""``ramiel-lab stats`` on small hand-made trial folders (no simulator): what it must
never count twice or pool (issue 16 item 5) and the one-line errors of its options
(item 8). Folders are written with the real recorder (or, for hop counts the recorder
would refuse, a summary.parquet written with pyarrow) and read back from disk."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml
from ramiel_lab_analysis.commands import stats_command

from ramiel_lab.results import TrialRecorder
from ramiel_lab.results.contract import SUMMARY_COLUMNS


def make_trial(root: Path, trial_id: str, hop_count: int, *, seed: int = 0,
               plant: dict[str, Any] | None = None, start: str = "") -> Path:
    """A finished continuous_hop trial folder with a summary of ``hop_count`` hops."""
    run = root / trial_id
    prov = {"trial_id": trial_id, "trial": "continuous_hop", "backend": "mujoco",
            "seed": seed, "series_id": root.name, "calibration_id": "cal-1",
            "robot_instance": "mujoco-ramiel-instance0",
            "start_time": start or f"2026-12-18T10:00:{seed:02d}+00:00"}
    config = yaml.safe_dump({"seed": seed, "plant": plant or {"name": "ideal"}})
    with TrialRecorder(run, prov, config, background=False, fsync=False) as rec:
        rec.log({"t": 0.0, "x": 1.0})
        rec.finish({"status": "completed", "hop_count": hop_count, "event_source": "contact",
                    "cog_jump_height_m": 0.3 + 0.01 * hop_count})
    return run


def stats_json(*paths: Path | str, **kw: Any) -> tuple[int, dict[str, Any], str]:
    out, err = io.StringIO(), io.StringIO()
    code = stats_command([str(p) for p in paths], fmt="json", out=out, err=err, **kw)
    return code, (json.loads(out.getvalue()) if out.getvalue() else {}), err.getvalue()


def series(root: Path, counts: list[int], **kw: Any) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    for i, h in enumerate(counts):
        make_trial(root, f"{root.name}-t{i}", h, seed=i, **kw)
    return root


# --------------------------------------------------------------------------- counted once


def test_a_backup_copy_beside_a_series_counts_each_trial_once(tmp_path):
    s = series(tmp_path / "runs" / "series-a", [1, 2, 4, 7])
    _, alone, _ = stats_json(s)
    shutil.copytree(s, tmp_path / "runs" / "series-a.bak")  # what a careful user does
    code, rep, err = stats_json(tmp_path / "runs")
    assert code == 0
    (g,) = rep["groups"]
    assert g["hop_count"]["n"] == 4  # it was 8: the copy doubled n, narrowed the intervals
    assert g["hop_count"]["mean_ci"] == alone["groups"][0]["hop_count"]["mean_ci"]
    assert sorted(t["trial_id"] for t in g["trials"]) == [f"series-a-t{i}" for i in range(4)]
    assert rep["counts"]["duplicates"] == 4
    assert {d["trial_id"] for d in rep["duplicates"]} == {f"series-a-t{i}" for i in range(4)}
    assert all(d["dropped"][0].endswith(".bak/" + d["trial_id"]) for d in rep["duplicates"])
    # and said so: a warning per trial on stderr, a note in the report
    assert err.count("was read 2 times (copies of one trial folder): counted once") == 4
    out = io.StringIO()
    stats_command([str(tmp_path / "runs")], out=out, err=io.StringIO())
    assert "Each trial counted once: 4 more folder(s) held a trial already read" in \
        out.getvalue()


def test_the_same_trial_in_both_sides_of_a_comparison_is_named(tmp_path):
    s = series(tmp_path / "series-a", [1, 2, 3])
    shutil.copytree(s, tmp_path / "copy")
    _, rep, _ = stats_json(compare=(str(s), str(tmp_path / "copy")))
    assert len(rep["overlap"]) == 3
    assert any("3 trial folder(s) are in both A and B" in n for n in rep["comparison_notes"])


# --------------------------------------------------------------------------- plants apart


def test_trials_of_different_plants_are_never_pooled(tmp_path):
    root = tmp_path / "runs"
    series(root / "ideal", [1, 2])
    series(root / "lab", [5, 6], plant={"name": "lab", "anchor_error_m": 0.002})
    series(root / "lab-off", [8, 9], plant={"name": "lab", "anchor_error_m": 0.004})
    series(root / "ideal-noisy", [3, 4], plant={"name": "ideal",
                                                "sensors": {"current_noise_a": 0.2}})
    code, rep, _ = stats_json(root)
    assert code == 0 and len(rep["groups"]) == 4
    by_plant = {g["key"]["plant"]: sorted(t["hop_count"] for t in g["trials"])
                for g in rep["groups"]}
    assert by_plant["ideal"] == [1, 2]
    labs = {k: v for k, v in by_plant.items() if k.startswith("lab-")}
    assert sorted(labs.values()) == [[5, 6], [8, 9]]  # a plant.* override is another plant
    (noisy,) = [k for k in by_plant if k.startswith("ideal-")]
    assert by_plant[noisy] == [3, 4]
    assert rep["separation"]["split_by"]["plant"] == sorted(by_plant)
    assert all("· plant " in g["label"] for g in rep["groups"])


def test_the_plant_label_is_the_calibration_keys(tmp_path):
    """One definition: the label stats groups by is the plant part of the robot
    instance key the calibration is stored under."""
    from ramiel_lab.backend import instance_key
    from ramiel_lab.registry import load_backend
    from ramiel_lab.robot import robot_params
    from ramiel_lab.runner import compose_config

    cfg = compose_config(["trial=continuous_hop", "plant=lab"])
    from omegaconf import OmegaConf

    plant = OmegaConf.to_container(cfg.plant, resolve=True)
    run = make_trial(tmp_path / "s", "t-lab", 3, plant=plant)
    _, rep, _ = stats_json(run)
    key = instance_key(load_backend("mujoco"), robot_params(cfg.robot), cfg.plant)
    assert key == f"mujoco-ramiel-instance0-{rep['groups'][0]['key']['plant']}"


# --------------------------------------------------------------------------- bad hop counts


def _foreign_hop_count(run: Path, value: float) -> None:
    """Rewrite the summary with a float hop_count column (another tool, a hand edit)."""
    t = pq.read_table(run / "summary.parquet")
    i = t.column_names.index("hop_count")
    t = t.set_column(i, pa.field("hop_count", pa.float64()), pa.array([value], pa.float64()))
    pq.write_table(t, run / "summary.parquet")


@pytest.mark.parametrize("value, reason", [
    (-3.0, "hop_count=-3.0 is negative"),
    (2.5, "hop_count=2.5 is not an integer"),
    (float("nan"), "hop_count=nan is not finite"),
    (float("inf"), "hop_count=inf is not finite"),
])
def test_a_hop_count_that_is_no_count_is_named_and_skipped(tmp_path, value, reason):
    s = series(tmp_path / "series-a", [2, 4, 6])
    bad = s / "series-a-t1"
    _foreign_hop_count(bad, value)
    assert SUMMARY_COLUMNS[0] in pq.read_table(bad / "summary.parquet").column_names
    code, rep, err = stats_json(s)
    assert code == 0
    (g,) = rep["groups"]
    assert sorted(t["hop_count"] for t in g["trials"]) == [2, 6]
    assert g["hop_count"]["n"] == 2 and g["hop_count"]["mean"] == 4.0
    assert rep["bad_hop_counts"] == [{"path": str(bad), "trial_id": "series-a-t1",
                                      "reason": reason}]
    assert f"{bad / 'summary.parquet'}: {reason}; the trial is left out of the statistics" \
        in err
    assert not rep["other_trials"]  # not passed off as a trial without hops


# --------------------------------------------------------------------------- one-line errors
# (issue 16 item 8) these were tracebacks, or ignored an option


def test_stats_out_is_used_even_when_no_summary_is_readable(tmp_path):
    killed = tmp_path / "runs" / "t-killed"
    with TrialRecorder(killed, {"trial_id": "t-killed", "trial": "continuous_hop",
                                "backend": "mujoco", "seed": 0}, "seed: 0\n",
                       background=False, fsync=False) as rec:
        rec.log({"t": 0.0})  # left without a summary: killed
    out_file = tmp_path / "report.md"
    out, err = io.StringIO(), io.StringIO()
    code = stats_command([str(tmp_path / "runs")], out_file=out_file, out=out, err=err)
    assert code == 2 and out.getvalue() == ""  # it was printed to stdout, --out ignored
    assert "killed (unrecovered)" in out_file.read_text()
    assert "no trial summary could be read" in err.getvalue()


def test_stats_plots_to_a_folder_that_cannot_be_written_is_one_line(tmp_path):
    from ramiel_lab.errors import ConfigError

    s = series(tmp_path / "series-a", [1, 2])
    (tmp_path / "notes").write_text("a file")
    out = io.StringIO()
    with pytest.raises(ConfigError) as e:  # the CLI prints it as one line, exit 2
        stats_command([str(s)], plots_dir=tmp_path / "notes" / "plots", out=out,
                      err=io.StringIO())
    assert str(e.value) == (f"--plots {tmp_path / 'notes' / 'plots'} cannot be written: "
                            f"{str(tmp_path / 'notes')!r} is a file, not a folder")
    assert out.getvalue() == ""  # refused before the report
    with pytest.raises(ConfigError, match=r"^--out .* cannot be written: .* is a file"):
        stats_command([str(s)], out_file=tmp_path / "notes" / "r.md", out=out,
                      err=io.StringIO())


def test_plot_of_a_trial_with_zero_rows_says_so_and_leaves_no_folder(tmp_path):
    from ramiel_lab_analysis.commands import plot_command

    run = tmp_path / "t-empty"
    with TrialRecorder(run, {"trial_id": "t-empty", "trial": "continuous_hop",
                             "backend": "mujoco", "seed": 0}, "seed: 0\n",
                       background=False, fsync=False) as rec:
        rec.finish({"status": "aborted"})
    assert pq.read_metadata(run / "timeseries.parquet").num_rows == 0
    err = io.StringIO()
    assert plot_command([run], out=io.StringIO(), err=err) == 2
    assert err.getvalue() == (f"ramiel-lab: error: {run}: the time series has no rows (or no "
                              "'t' column): nothing to plot\n")
    assert not (run / "plots").exists()
    assert plot_command([run], out_dir=tmp_path / "out", out=io.StringIO(),
                        err=io.StringIO()) == 2
    assert not (tmp_path / "out").exists()
