"""User mistakes at the command line: one line on stderr (``ramiel-lab: error: ...``),
exit 2, no traceback, nothing written for a run that cannot start, nothing already
recorded lost. Real subprocesses of the installed console script."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import one_error_line

EXE = shutil.which("ramiel-lab", path=str(Path(sys.executable).parent)) or "ramiel-lab"


def cli(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    return subprocess.run([EXE, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


# --------------------------------------------------------------------------- bad values


@pytest.mark.parametrize("args, needle", [
    (["trial=continuous_hop", "trial.hop_height_m=-0.4"],
     "trial.hop_height_m=-0.4 must be > 0 m"),
    (["trial=continuous_hop", "robot.wire.max_tension_n=-230"],
     "robot.wire.max_tension_n=-230.0 must be > 0 N"),
    (["trial=high_jump", "trial.commanded_height=inf"],
     "trial.commanded_height=inf must be finite and > 0 m"),
    (["trial=continuous_hop", "trial.hops=0"], "trial.hops=0 must be >= 1"),
    (["trial=stand", "trial.slide_target_m=2"], "trial.slide_target_m=2.0 must be in"),
    (["robot.gimbal.roll_range_rad=[0.5,-0.5]"], "robot.gimbal.roll_range_rad"),
    (["control_rate_hz=3000"], "integer multiple of control_rate_hz"),
    (["trial=continuous_hop", "controller.qp.solver=osqp"],
     "controller.qp.solver='osqp' must be one of"),
    (["trial=continuous_hop", "calibration=/no/such/calibration.json"],
     "calibration file not found"),
    (["-m", "trial=continuous_hop", "trial.hop_height_m=0.3,-0.4"],
     "trial.hop_height_m=-0.4 must be > 0 m"),
    (["results_dir="], "results_dir='' must not be empty"),
    (["trial=stand", "viewer=true"], "viewer=true: trial 'stand' does not open a viewer"),
    (["trial=calibration", "--cfg"], "argument --cfg/-c: expected one argument"),
])
def test_bad_value_is_one_line_and_nothing_is_written(tmp_path, args, needle):
    line = one_error_line(cli("run", *args, cwd=tmp_path))
    assert needle in line, line
    assert not list(tmp_path.rglob("*.parquet")) and not list(tmp_path.rglob(".hydra"))
    assert not list(tmp_path.rglob("*.log")) and not list(tmp_path.rglob("multirun.yaml"))


def test_model_export_with_a_massless_leg_is_one_line(tmp_path):
    out = tmp_path / "m.xml"
    line = one_error_line(cli("model", "export", str(out), "robot.leg.mass_kg=0", cwd=tmp_path))
    assert "robot.leg.mass_kg=0.0 must be > 0 kg" in line
    assert not out.exists()


def test_a_path_under_a_regular_file_names_the_file(tmp_path):
    (tmp_path / "notes").write_text("a file, not a folder")
    line = one_error_line(cli("model", "export", str(tmp_path / "notes" / "m.xml"),
                              cwd=tmp_path))
    assert f"{str(tmp_path / 'notes')!r} is a file, not a folder" in line
    line = one_error_line(cli("run", f"results_dir={tmp_path / 'notes' / 'runs'}",
                              cwd=tmp_path))
    assert f"{str(tmp_path / 'notes')!r} is a file, not a folder" in line


# --------------------------------------------------------------------------- folders


def _fake_trial_folder(d: Path) -> dict[str, bytes]:
    """A folder that looks like a recorded trial (what the checks look at)."""
    (d / ".hydra").mkdir(parents=True)
    files = {".hydra/config.yaml": b"seed: 42\n", ".hydra/hydra.yaml": b"hydra: {}\n",
             ".hydra/overrides.yaml": b"- seed=42\n",
             "provenance.json": json.dumps({"trial": "calibration"}).encode(),
             "summary.parquet": b"PAR1"}
    for name, data in files.items():
        (d / name).write_bytes(data)
    return files


def test_hydra_run_dir_of_an_existing_trial_is_refused_untouched(tmp_path):
    d = tmp_path / "runs" / "old-trial"
    files = _fake_trial_folder(d)
    line = one_error_line(cli("run", "trial=calibration", f"hydra.run.dir={d}", cwd=tmp_path))
    assert "refusing to reuse a trial folder" in line and "hydra.run.dir" in line
    for name, data in files.items():
        assert (d / name).read_bytes() == data, name  # its .hydra/ record is not overwritten
    assert sorted(p.name for p in d.iterdir()) == [".hydra", "provenance.json",
                                                   "summary.parquet"]


def test_hydra_sweep_dir_of_an_existing_series_is_refused(tmp_path):
    s = tmp_path / "series"
    s.mkdir()
    (s / "multirun.yaml").write_text("old: series\n")
    line = one_error_line(cli("run", "-m", "trial=calibration", "seed=0,1",
                              f"hydra.sweep.dir={s}", cwd=tmp_path))
    assert "refusing to reuse a series folder" in line
    assert (s / "multirun.yaml").read_text() == "old: series\n"
    assert sorted(p.name for p in s.iterdir()) == ["multirun.yaml"]


def _make_unwritable(d: Path) -> bool:
    """chmod 555 ``d``; as root that does not stop writes, so also try the immutable flag.
    Returns whether ``d`` really refuses a new file."""
    d.chmod(0o555)
    probe = d / ".probe"
    try:
        probe.write_text("")
        probe.unlink()
    except OSError:
        return True
    if shutil.which("chattr"):
        subprocess.run(["chattr", "+i", str(d)], capture_output=True)
        try:
            probe.write_text("")
            probe.unlink()
        except OSError:
            return True
    return False


def _make_writable(d: Path) -> None:
    if shutil.which("chattr"):
        subprocess.run(["chattr", "-i", str(d)], capture_output=True)
    d.chmod(0o755)


@pytest.mark.parametrize("trial", ["calibration", "continuous_hop"])
def test_read_only_calibrations_folder_is_one_line_before_anything_runs(tmp_path, trial):
    cal_dir = tmp_path / "runs" / "calibrations"
    cal_dir.mkdir(parents=True)
    try:
        if not _make_unwritable(cal_dir):
            pytest.skip("cannot make a folder read-only here (root without chattr +i)")
        r = cli("run", f"trial={trial}", cwd=tmp_path)
    finally:
        _make_writable(cal_dir)
    line = one_error_line(r)
    assert "cannot store calibrations in runs/calibrations" in line, line
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["calibrations"]
    assert not any(cal_dir.iterdir())


def test_recover_over_a_glob_skips_folders_that_are_no_trial(tmp_path):
    r = cli("run", "trial=calibration", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    runs = tmp_path / "runs"
    (runs / "empty-folder").mkdir()
    trial = next(p for p in runs.iterdir() if p.name.endswith("calibration-s0"))
    before = (trial / "summary.parquet").read_bytes()
    r = cli("recover", *sorted(str(p) for p in runs.iterdir()), cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    notes = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(notes) == 2 and all("not a trial folder" in n and "skipped" in n
                                   for n in notes), notes
    assert str(trial) in r.stdout
    assert (trial / "summary.parquet").read_bytes() == before
    assert pq.read_table(trial / "summary.parquet").to_pylist()[0]["status"] == "completed"


@pytest.mark.parametrize("args, needle", [
    (["model", "export"], "Missing argument 'PATH'. (see `ramiel-lab model export --help`)"),
    (["recover", "/no/such/folder"], "Directory '/no/such/folder' does not exist"),
    (["bogus"], "No such command 'bogus'"),
])
def test_click_usage_errors_are_one_line(tmp_path, args, needle):
    assert needle in one_error_line(cli(*args, cwd=tmp_path))


def test_multirun_flag_among_the_overrides_works(tmp_path):
    r = cli("run", "trial=calibration", "-m", "seed=0,1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (series,) = list((tmp_path / "runs").glob("series-*"))
    assert len([d for d in series.iterdir() if d.is_dir() and not d.name.startswith(".")]) == 2


def test_continuous_hop_beyond_the_physics_bound_is_refused(tmp_path):
    """Asked for 5 m hops the simulation used to snap a wire (status fault); like
    high_jump, a height the motors cannot make is refused before anything moves."""
    r = cli("run", "trial=continuous_hop", "trial.hop_height_m=5", cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "physics bound" in r.stdout and "Traceback" not in r.stderr
    (d,) = list((tmp_path / "runs").glob("*-continuous_hop-s0"))
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["status"] == "aborted" and s["status_reason"].startswith("refused")
    assert s["hop_count"] == 0 and s["commanded_cog_height_m"] == 5.0


def test_the_bound_refuses_in_the_commands_own_units(tmp_path):
    """The physics bound is a CoG rise (2.07 m, README). The default controller's command
    is the CoG rise; with the leg's pick-up not made up (``controller/hop=paper``) a
    command h asks the slide for √(2gh) only, a CoG rise of (m_B/M)² h: 2.2 m is beyond
    the bound for the first and within it for the second (bound × (10.3/9.8)² = 2.29 m)."""
    from ramiel_lab.runner import compose_config, run_trial

    got = {}
    for hop in ("default", "paper"):
        cfg = compose_config([f"results_dir={tmp_path / hop}", "trial=continuous_hop",
                              "trial.hop_height_m=2.2", f"controller/hop={hop}",
                              "trial.max_duration_s=0.001"])
        got[hop] = run_trial(cfg, echo=lambda *a: None).summary
    assert got["default"]["status"] == "aborted", got["default"]
    assert got["default"]["status_reason"].startswith("refused"), got["default"]
    assert "refused" not in str(got["paper"]["status_reason"]), got["paper"]
