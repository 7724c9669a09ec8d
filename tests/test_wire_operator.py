"""``trial=calibration backend=wire_modules``'s operator flow: fit the jig and confirm,
each wire's result, set the check pose, remove the jig, confirm saving (the emulator with
``operator_answers=false`` asks on the terminal as the robot does)."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from ramiel_lab.cli import cli

ARGS = ["run", "trial=calibration", "backend=wire_modules", "backend.interface=virtual",
        "backend.emulator.operator_answers=false"]


@pytest.mark.parametrize("answers", ["y\ny\ny\ny\n", "y\ny\ny\nn\n"],
                         ids=["saved", "declined"])
def test_operator_flow(tmp_path, answers):
    r = CliRunner().invoke(cli, [*ARGS, f"results_dir={tmp_path}"], input=answers)
    out = r.output
    assert "operator: fit the calibration jig (roll=+0.000 rad" in out
    assert all(f"calibration: wire {i} taut at winding" in out for i in range(6))
    assert "operator: set the jig to the calibration check pose" in out
    assert "operator: remove the jig" in out and "save calibration" in out
    saved = [f for f in (tmp_path / "calibrations").glob("*.json")
             if not f.name.startswith("latest")]
    if answers.endswith("y\n"):
        assert r.exit_code == 0, out
        assert len(saved) == 1
        rec = json.loads(saved[0].read_text())
        assert rec["backend"] == "wire_modules"
        assert "status=completed" in out
    else:
        assert "status=fault (the operator declined: calibration NOT stored)" in out
        assert not saved


def test_no_at_the_jig_moves_nothing(tmp_path):
    r = CliRunner().invoke(cli, [*ARGS, f"results_dir={tmp_path}"], input="n\n")
    assert "status=fault (wire_modules: the operator did not confirm: fit the calibration " \
        "jig" in r.output, r.output
    assert not [f for f in (tmp_path / "calibrations").glob("*.json")
                if not f.name.startswith("latest")]
