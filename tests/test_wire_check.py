"""``ramiel-lab check backend=wire_modules``: the go/no-go table against a healthy and
broken emulators (no heartbeat from one module, a module in fault, a bus over budget),
and ``run`` refusing to start on a no-go."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from ramiel_lab.cli import cli

EMU = ["backend=wire_modules", "backend.interface=virtual"]


def _check(tmp_path, *over):
    r = CliRunner().invoke(cli, ["check", *EMU, f"results_dir={tmp_path}", *over])
    rows = {ln.split("  ")[0].strip(): ln for ln in r.output.splitlines() if ln.strip()}
    return r.exit_code, rows, r.output


def test_healthy_emulator_is_go(tmp_path):
    code, rows, out = _check(tmp_path)
    assert code == 0, out
    assert "GO" in rows["pre-flight"] and "NO-GO" not in out
    for item in ("bus can0", "bus can1", "bus can2", "module 1 heartbeat", "module 3 faults",
                 "body node heartbeat", "encoder 5 counting", "e-stop", "calibration"):
        assert item in rows, item
    assert "load 70 %" in rows["bus can0"] and "firmware 1.0.0" in rows["module 2 heartbeat"]


@pytest.mark.parametrize(("inject", "row", "detail"), [
    ("stop_heartbeat", "module 2 heartbeat", "none received"),
    ("drive_fault", "module 2 faults", "DRIVE_FAULT"),
])
def test_broken_emulator_is_no_go(tmp_path, inject, row, detail):
    code, rows, out = _check(tmp_path, f"backend.emulator.inject={inject}",
                             "backend.emulator.inject_at_s=0", "backend.emulator.inject_module=2")
    assert code == 1, out
    assert "NO-GO" in rows[row] and detail in rows[row]
    assert "NO-GO" in rows["pre-flight"]
    assert "NO-GO" not in rows["module 1 heartbeat"]  # the others are fine


def test_bus_over_budget_is_no_go(tmp_path):
    code, rows, out = _check(tmp_path, "backend.buses=[{channel: c0, modules: [1,2,3], "
                                       "body: true}]")
    assert code == 1, out
    assert "NO-GO" in rows["bus c0"] and "154 %" in rows["bus c0"]


def test_run_refuses_to_start_on_a_no_go(tmp_path):
    r = CliRunner().invoke(cli, ["run", "trial=stand", *EMU, f"results_dir={tmp_path}",
                                 "backend.emulator.inject=drive_fault",
                                 "backend.emulator.inject_at_s=0"])
    assert r.exit_code == 1
    assert "configure failed (no-go): module 1 faults" in r.output
    assert not list(tmp_path.glob("*-stand-*"))  # nothing recorded, nothing moved


def test_no_can_adapter_is_no_go(tmp_path):
    """The robot's default (socketcan can0..2) on a machine without them: bus not up."""
    r = CliRunner().invoke(cli, ["check", "backend=wire_modules", "backend.interface=slcan",
                                 "backend.buses=[{channel: /dev/nonexistent-ramiel, "
                                 "modules: [1,2,3], body: true, fd: true}]",
                                 f"results_dir={tmp_path}"])
    assert r.exit_code == 1, r.output
    assert "buses up" in r.output and "NO-GO" in r.output and "Traceback" not in r.output
