"""The benchmark suite stays runnable with one command (numbers are not judged here)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_benchmark_runner_prints_a_table():
    r = subprocess.run([sys.executable, "-m", "benchmarks", "estimation"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rows = [ln for ln in r.stdout.splitlines() if ln.startswith("| estimation |")]
    assert any("ekf step (fast)" in ln for ln in rows)
    assert "Machine:" in r.stdout


def test_unknown_benchmark_is_a_usage_error():
    r = subprocess.run([sys.executable, "-m", "benchmarks", "no_such_suite"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no_such_suite" in r.stderr
