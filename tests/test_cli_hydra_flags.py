"""Hydra's flags and launchers at the command line (issue 16, items 6 and 7): what the
CLI checks before anything exists, and Hydra's own flags (``-cd``, ``-cp``, ``-cn``)
passing through to the pre-check as they do to the run. Real subprocesses of the
installed console script; nothing here runs longer than a 0.001 s trial."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import one_error_line

EXE = str(Path(sys.executable).parent / "ramiel-lab")
TINY = "trial.max_duration_s=0.001"  # a trial that ends at its first tick


def cli(*args: str, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    e = {k: v for k, v in os.environ.items() if k not in ("HYDRA_FULL_ERROR",
                                                         "RAMIEL_LAB_SERIES_DIR")}
    e.update(env or {})
    return subprocess.run([EXE, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300, env=e)


def nothing_written(tmp_path: Path) -> None:
    assert not (tmp_path / "runs").exists(), list((tmp_path / "runs").rglob("*"))
    assert not list(tmp_path.rglob(".hydra")) and not list(tmp_path.rglob("multirun.yaml"))


# --------------------------------------------------------------------------- item 6

NO_SLURM_PATH = f"{Path(sys.executable).parent}:/usr/bin:/bin"


@pytest.mark.parametrize("args, needle", [
    (["hydra/launcher=slurm"], "hydra/launcher=slurm needs SLURM's srun and sbatch on PATH"),
    (["hydra.launcher.n_jobs=0"], "hydra.launcher.n_jobs=0: the number of parallel workers"),
    (["hydra/launcher=foo"], "unknown hydra/launcher 'foo'; valid choices: "),
])
def test_a_launcher_that_cannot_start_is_one_line_and_no_series_folder(tmp_path, args,
                                                                      needle):
    if any(shutil.which(t, path=NO_SLURM_PATH) for t in ("srun", "sbatch")):
        pytest.skip("SLURM is installed here")
    r = cli("run", "-m", "trial=calibration", TINY, "seed=0,1", *args, cwd=tmp_path,
            env={"PATH": NO_SLURM_PATH})
    line = one_error_line(r)
    assert needle in line, line
    if "foo" in needle:
        assert "joblib" in line and "submitit_local" in line, line
    nothing_written(tmp_path)


def test_an_empty_sweep_is_one_line(tmp_path):
    line = one_error_line(cli("run", "-m", "trial=calibration", "seed=range(0)", cwd=tmp_path))
    assert "'seed=range(0)' is an empty sweep" in line, line
    nothing_written(tmp_path)


# --------------------------------------------------------------------------- item 7


def _config_dir(tmp_path: Path) -> Path:
    """A lab's own config folder: a trial option that exists only there."""
    d = tmp_path / "labconf"
    (d / "trial").mkdir(parents=True)
    (d / "trial" / "quick_cal.yaml").write_text(
        "defaults:\n  - base_calibration\n  - _self_\nname: calibration\n"
        "max_duration_s: 0.001\n")
    return d


@pytest.mark.parametrize("flag", ["-cd", "--config-dir"])
def test_config_dir_options_pass_the_pre_check(tmp_path, flag):
    d = _config_dir(tmp_path)
    r = cli("run", flag, str(d), "trial=quick_cal", cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "max_duration_s=0.001 s reached" in r.stdout, r.stdout
    (trial,) = [p for p in (tmp_path / "runs").iterdir() if p.name != "calibrations"]
    assert (trial / "summary.parquet").is_file()
    # a bad value of that option is still refused by the pre-check, naming it
    line = one_error_line(cli("run", flag, str(d), "trial=quick_cal",
                              "trial.winding_tension_n=-1", cwd=tmp_path))
    assert "trial.winding_tension_n" in line, line


def test_config_path_and_name_pass_the_pre_check(tmp_path):
    """``-cp DIR -cn NAME``: a whole config tree of the lab's own (here a copy of the
    package's, under another name, with another default trial)."""
    import ramiel_lab_conf

    src = Path(ramiel_lab_conf.__file__).parent
    d = tmp_path / "tree"
    shutil.copytree(src, d, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
    (d / "lab.yaml").write_text((d / "config.yaml").read_text().replace(
        "\nseed: 0 ", "\nseed: 5 "))
    (d / "trial" / "quick_cal.yaml").write_text(
        (_config_dir(tmp_path) / "trial" / "quick_cal.yaml").read_text())
    r = cli("run", "-cp", str(d), "-cn", "lab", "trial=quick_cal", cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "max_duration_s=0.001 s reached" in r.stdout, r.stdout
    (trial,) = [p for p in (tmp_path / "runs").iterdir() if p.name != "calibrations"]
    assert trial.name.endswith("-calibration-s5"), trial  # lab.yaml's seed


def test_a_missing_config_dir_is_one_line(tmp_path):
    line = one_error_line(cli("run", "-cd", str(tmp_path / "nowhere"), cwd=tmp_path))
    assert "nowhere" in line and "no such folder" in line, line
    nothing_written(tmp_path)


@pytest.mark.parametrize("multirun", [False, True])
def test_series_id_cannot_be_set(tmp_path, multirun):
    args = ["-m", "seed=0,1"] if multirun else []
    line = one_error_line(cli("run", *args, "trial=calibration", TINY, "series_id=s-1",
                              cwd=tmp_path))
    assert "series_id is set by a series" in line, line
    nothing_written(tmp_path)


def test_model_export_honours_the_plant_as_built_and_refuses_the_rest(tmp_path):
    import mujoco

    r = cli("model", "export", str(tmp_path / "a.xml"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = cli("model", "export", str(tmp_path / "b.xml"), "plant.leg_mass_scale=2",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    a, b = (mujoco.MjModel.from_xml_path(str(tmp_path / n)) for n in ("a.xml", "b.xml"))
    leg = mujoco.mj_name2id(a, mujoco.mjtObj.mjOBJ_BODY, "leg")
    assert leg >= 0
    assert b.body_mass[leg] == pytest.approx(2 * a.body_mass[leg])
    # a run-time part of the plant cannot be in the file: refused, nothing written
    line = one_error_line(cli("model", "export", str(tmp_path / "c.xml"),
                              "plant.command_delay_ticks=3", cwd=tmp_path))
    assert "cannot honour plant.command_delay_ticks" in line, line
    assert not (tmp_path / "c.xml").exists()
