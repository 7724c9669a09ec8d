"""backend=wire_modules on its emulator against backend=mujoco, same seed, plant=ideal:
the two differ only in transport (the frames' quantisation; the one-period command delay
is the plant's on both), so the hop count agrees within ±1 and the jump heights within
5 %. Heights are compared as the robot measures them: a hardware backend has no contact
truth, so its hop events come from the controller's detector; the MuJoCo run's time
series is summarised the same way (its truth columns dropped) for the like-for-like
figure, and its contact-timed figure is checked too."""

from __future__ import annotations

import pytest
from ramiel_lab_trials.hop import ContinuousHopTrial, HighJumpTrial

from ramiel_lab.results import read_provenance, read_timeseries
from ramiel_lab.results.readers import call_summarizer
from ramiel_lab.runner import compose_config, run_trial, trial_summarizer

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("wire_equiv")


def _pair(root, trial, *over):
    out = {}
    for be in ("mujoco", "wire_modules"):
        ov = [f"trial={trial}", f"backend={be}", "plant=ideal", "seed=0",
              f"results_dir={root}", *over]
        if be == "wire_modules":
            ov.append("backend.interface=virtual")
        out[be] = run_trial(compose_config(ov), echo=lambda s: None)
        assert out[be].status == "completed", out[be].summary["status_reason"]
    return out


def _as_hardware(res, trial_cls):
    """The MuJoCo run summarised as a hardware run is: without its truth columns."""
    ts = read_timeseries(res.run_dir)
    hw = ts.drop(columns=[c for c in ts.columns
                          if "true" in c or c in ("foot_contact", "body_contact")])
    fields, _ = call_summarizer(trial_summarizer(trial_cls), hw, read_provenance(res.run_dir))
    return fields


def test_continuous_hop_matches_mujoco(root):
    r = _pair(root, "continuous_hop", "trial.hops=4")
    sim, emu = r["mujoco"].summary, r["wire_modules"].summary
    assert abs(sim["hop_count"] - emu["hop_count"]) <= 1, (sim["hop_count"], emu["hop_count"])
    hw = _as_hardware(r["mujoco"], ContinuousHopTrial)
    assert hw["hop_count"] == sim["hop_count"]
    assert emu["cog_jump_height_m"] == pytest.approx(hw["cog_jump_height_m"], rel=0.05)


def test_high_jump_1m_within_5_percent(root):
    r = _pair(root, "high_jump", "trial.commanded_height=1.0")
    sim, emu = r["mujoco"].summary, r["wire_modules"].summary
    hw = _as_hardware(r["mujoco"], HighJumpTrial)
    assert emu["cog_jump_height_m"] == pytest.approx(hw["cog_jump_height_m"], rel=0.05)
    assert emu["cog_jump_height_m"] == pytest.approx(sim["cog_jump_height_m"], rel=0.05)
