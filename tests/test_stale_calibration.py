"""A calibration whose six wire lengths fit no pose of this robot is refused before any
controlled motion: always on hardware, and in simulation unless it is only mildly stale
(then one warning, printed once). The refusal keeps the record of the pretension ticks
that measured the misfit."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from ramiel_lab import calibration as calib
from ramiel_lab import runner
from ramiel_lab.errors import CalibrationError
from ramiel_lab.runner import compose_config, run_trial

EXE = shutil.which("ramiel-lab", path=str(Path(sys.executable).parent)) or "ramiel-lab"


@pytest.fixture(scope="module")
def good_record(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("cal")
    res = run_trial(compose_config(["trial=calibration", f"results_dir={root}"]),
                    echo=lambda s: None)
    assert res.status == "completed", res.summary
    return json.loads((res.run_dir / "calibration.json").read_text())


def _write(tmp_path: Path, record: dict, shift_m: float = 0.0, negate: bool = False) -> Path:
    r = dict(record)
    w = list(r["winding_at_jig_m"])
    if negate:  # windings of another power-up entirely: fits no pose by metres
        w = [-x for x in w]
    w[0] += shift_m  # two wires off by shift_m: a mildly stale record
    w[4] -= shift_m
    r["winding_at_jig_m"] = w
    p = tmp_path / "cal.json"
    p.write_text(json.dumps(r))
    return p


def _cli(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXE, "run", *args], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)


def test_a_record_that_fits_no_pose_is_refused_in_simulation(tmp_path, good_record):
    p = _write(tmp_path, good_record, negate=True)
    calib.Calibration.from_file(p)  # well-formed: only the robot can tell it is wrong
    r = _cli(tmp_path, "trial=continuous_hop", f"calibration={p}")
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "fit no pose" in lines[0] and "ramiel-lab run trial=calibration" in lines[0]
    (d,) = list((tmp_path / "runs").glob("*-continuous_hop-s0"))
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["status"] == "aborted" and "fit no pose" in s["status_reason"]
    ts = pq.read_table(d / "timeseries.parquet").to_pandas()
    # nothing but the limp gyro-bias second, the pretension that measured the misfit, then
    # the zero-current stop
    assert set(ts["phase"]) == {"gyro_bias", "pretension", "stopped"}, set(ts["phase"])
    assert (ts[[f"tension_cmd_{i}" for i in range(6)]].to_numpy() <= 5.0 + 1e-9).all()
    assert (ts[[f"current_cmd_{i}" for i in range(6)]].iloc[-1] == 0).all()


def test_a_mildly_stale_record_runs_in_simulation_with_one_warning(tmp_path, good_record):
    p = _write(tmp_path, good_record, shift_m=0.02)  # ~5 mm RMS misfit (threshold 3 mm)
    r = _cli(tmp_path, "trial=continuous_hop", f"calibration={p}", "trial.max_duration_s=2.0")
    assert r.returncode == 0, (r.stdout, r.stderr)
    said = [ln for ln in (r.stdout + r.stderr).splitlines() if "residual" in ln]
    assert len(said) == 1, said  # once, not from both the logger and the echo
    assert "warning:" in said[0] and "ramiel-lab run trial=calibration" in said[0]


def test_a_mildly_stale_record_is_refused_on_hardware(tmp_path, good_record, monkeypatch):
    from ramiel_lab_plugins.mujoco import MujocoBackend

    class HardwareLike(MujocoBackend):  # what the runner sees of a real robot's backend
        name = "wire_modules_like"
        is_simulation = False

    monkeypatch.setattr(runner, "load_backend", lambda name: HardwareLike)
    p = _write(tmp_path, good_record, shift_m=0.02)  # ~5 mm RMS: mild
    cfg = compose_config(["trial=continuous_hop", f"results_dir={tmp_path / 'runs'}",
                          f"calibration={p}"])
    with pytest.raises(CalibrationError, match=r"fit no pose.*trial=calibration "
                                               "backend=wire_modules_like"):
        run_trial(cfg, echo=lambda s: None)
    (d,) = list((tmp_path / "runs").glob("*-continuous_hop-s0"))
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["status"] == "aborted"
    ts = pq.read_table(d / "timeseries.parquet").to_pandas()
    assert set(ts["phase"]) == {"gyro_bias", "pretension", "stopped"}
