"""A results_dir that must be quoted in an override (non-ASCII, ``=``, ``,``) works end to
end, including the automatic calibration run that used to rebuild it as an unquoted
override string and die in Hydra's lexer."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq

EXE = shutil.which("ramiel-lab", path=str(Path(sys.executable).parent)) or "ramiel-lab"


def test_quoted_results_dir_survives_the_automatic_calibration(tmp_path):
    root = tmp_path / "x😀 a=b,c"
    r = subprocess.run([EXE, "run", "trial=continuous_hop", "trial.max_duration_s=1.0",
                        f"results_dir='{root}'"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "running the jig routine first" in r.stdout
    assert len(list((root / "calibrations").glob("latest-*.json"))) == 1
    (d,) = list(root.glob("*-continuous_hop-s0"))
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    (c,) = list(root.glob("*-calibration-s0"))
    assert s["calibration_id"] == c.name
    assert pq.read_table(c / "summary.parquet").to_pylist()[0]["status"] == "completed"
