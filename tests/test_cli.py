"""The command line as a user meets it: real subprocesses of the installed console script."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

EXE = shutil.which("ramiel-lab", path=str(Path(sys.executable).parent)) or "ramiel-lab"


def cli(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "HYDRA_FULL_ERROR": ""}
    env.pop("HYDRA_FULL_ERROR")
    return subprocess.run([EXE, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def test_version_and_help(tmp_path):
    r = cli("--version", cwd=tmp_path)
    assert r.returncode == 0 and "ramiel-lab" in r.stdout
    for sub in ([], ["run", "--help"], ["backends", "--help"], ["model", "export", "--help"],
                ["recover", "--help"]):
        r = cli(*sub, "--help", cwd=tmp_path) if sub == [] else cli(*sub, cwd=tmp_path)
        assert r.returncode == 0, (sub, r.stderr)
        assert len(r.stdout.splitlines()) > 3
        if sub == ["run", "--help"]:  # Hydra lists the config groups
            assert "trial" in r.stdout and "backend" in r.stdout, r.stdout


@pytest.mark.parametrize("override, needle", [
    ("trial.no_such_key=1", "trial.no_such_key"),
    ("trial=no_such_trial", "no_such_trial"),
    ("backend=no_such_backend", "valid choices: mujoco"),
    ("seed=not_a_number", "seed"),
    ("robot.leg.mass_kg=heavy", "robot.leg.mass_kg"),
    ("seed=[1", "seed=[1"),
    ("seed=-1", "seed=-1 must be >= 0"),
    ("robot.leg.mass_kg=-1", "robot.leg.mass_kg=-1.0 must be > 0 kg"),
    ("trial.jig_pose=[5,0,0.4]", "outside the joint range"),
])
def test_bad_override_is_one_line_exit_2(tmp_path, override, needle):
    r = cli("run", override, cwd=tmp_path)
    assert r.returncode == 2, r
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    if not lines:  # a request the trial refuses: its reason is on the summary line
        lines = [ln for ln in r.stdout.splitlines() if "refused" in ln][:1]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
    assert "Traceback" not in r.stderr + r.stdout
    if "refused" not in r.stdout:  # config errors leave no trial record behind
        assert not list(tmp_path.rglob("provenance.json"))
        assert not list(tmp_path.rglob("*.parquet"))


def test_series_with_a_bad_option_fails_before_running(tmp_path):
    r = cli("run", "-m", "trial=calibration,bogus", cwd=tmp_path)
    assert r.returncode == 2 and "unknown trial 'bogus'" in r.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_recover_names_a_folder_that_is_no_trial(tmp_path):
    r = cli("recover", str(tmp_path), cwd=tmp_path)
    assert r.returncode == 2 and "not a trial folder" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_unknown_trial_lists_choices(tmp_path):
    r = cli("run", "trial=nope", cwd=tmp_path)
    assert "calibration" in r.stderr


def test_cfg_job_passes_through(tmp_path):
    r = cli("run", "trial=calibration", "--cfg", "job", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "jig_pose" in r.stdout and "instance" in r.stdout


def test_backends_lists_mujoco(tmp_path):
    r = cli("backends", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "mujoco" in r.stdout and "ramiel_lab_plugins.mujoco" in r.stdout
    assert "BROKEN" not in r.stdout


def test_model_export_opens_in_mujoco(tmp_path):
    import mujoco

    out = tmp_path / "scene.xml"
    r = cli("model", "export", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.ntendon == 6 and m.nu == 6
    r = cli("model", "export", str(tmp_path / "heavy.xml"), "robot.leg.mass_kg=0.7", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    m2 = mujoco.MjModel.from_xml_path(str(tmp_path / "heavy.xml"))
    assert abs(sum(m2.body_mass) - sum(m.body_mass) - 0.2) < 1e-9


def test_run_calibration_writes_plain_parquet(tmp_path):
    r = cli("run", "trial=calibration", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "results:" in r.stdout
    runs = [p for p in (tmp_path / "runs").iterdir() if p.name != "calibrations"]
    assert len(runs) == 1
    d = runs[0]
    summary = pq.read_table(d / "summary.parquet").to_pylist()
    assert len(summary) == 1 and summary[0]["status"] == "completed"
    assert summary[0]["trial"] == "calibration" and summary[0]["backend"] == "mujoco"
    ts = pq.read_table(d / "timeseries.parquet")
    assert ts.num_rows > 100
    for col in ("t", "phase", "wire_len_0", "tension_meas_5", "current_3", "cog_z",
                "imu_acc_z", "imu_gyro_x", "q_true_slide", "foot_contact"):
        assert col in ts.column_names, col
    meta = pq.read_schema(d / "timeseries.parquet").metadata
    assert b"ramiel_lab.config" in meta and b"ramiel_lab.git_commit" in meta
    assert len(list((tmp_path / "runs" / "calibrations").glob("latest-*.json"))) == 1


def test_refused_height_exits_2_and_keeps_the_record(tmp_path):
    r = cli("run", "trial=high_jump", "trial.commanded_height=5.8", cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "physics bound" in r.stdout and "Traceback" not in r.stderr
    (d,) = [p for p in (tmp_path / "runs").iterdir() if p.name.endswith("high_jump-s0")]
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["status"] == "aborted" and s["status_reason"].startswith("refused")
    assert s["commanded_cog_height_m"] == 5.8
