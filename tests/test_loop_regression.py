"""The closed loop keeps its behaviour through the speed work (issue 15).

``tests/data/loop_summaries.json`` holds the summaries of fixed-seed trials as main's code
(dc8efdf, before this round's arithmetic changes; the five single cases are the values
recorded from 2845857, unchanged since) gave them: five single cases under
``plant=ideal`` and ``plant=lab`` (continuous hop, high jump, stand) and a seed set (four
``plant=lab`` continuous hops of three hops). The same trials must show the same
behaviour within the tolerances of ``tests/data/loop_tolerance.py`` (its docstring says
what each is and why): status, reason and hop count exactly, ticks within ±10, heights
within 0.1 mm, the seed set's outcomes and mean heights. Round-off is allowed to move a
trajectory: any rewrite of the per-tick arithmetic changes last bits, and the closed loop
carries them along (a leaner EKF, equal to 2e-13, once ended a trial one tick later).

Why these tolerances (measured, ``tests/data/roundoff_spread.py``, stored in
``tests/data/loop_roundoff.json``): the start state moved by ±1e-12 / 1e-11 m or rad moved
heights by ≤ 4e-8 m and ticks by ≤ 3; a 1 % change of the feed-forward slide force moved
every case's heights by ≥ 5.4e-4 m, and swapped roll/pitch torques made every hop trial
fall. :func:`test_tolerances_accept_roundoff_and_reject_real_changes` checks the comparator
against those stored runs (no simulation), so a loosened tolerance that would let a real
change through fails here.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
sys.path.insert(0, str(DATA))
from loop_tolerance import HEIGHTS, case_mismatches, seed_set_mismatches  # noqa: E402
from make_loop_summaries import CASES, SEED_SET, run_case  # noqa: E402

EXPECTED: dict = json.loads((DATA / "loop_summaries.json").read_text())
VARIANTS: dict = json.loads((DATA / "loop_roundoff.json").read_text())
ROUNDOFF = ("z+1e-12", "z-1e-12", "z+1e-11", "roll+1e-12")
REAL = ("kp_att+1%", "ff_force+1%", "swap_roll_pitch")


#: the long ones run in CI only (``make test``): a stand trial of its full duration and
#: a second lab hop seed; the default run keeps one case per trial kind and plant
SLOW_CASES = {"stand_ideal_s1", "hop_lab_s4"}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_CASES
                                  else n for n, _ in CASES])
def test_fixed_seed_behaviour_unchanged(name: str, tmp_path: Path) -> None:
    want = EXPECTED[name]
    got = run_case(want["overrides"], tmp_path)
    bad = case_mismatches(want, got)
    assert not bad, f"{name}: " + "; ".join(bad)


@pytest.mark.slow  # four lab trials: CI only (make test)
def test_seed_set_behaviour_unchanged(tmp_path: Path) -> None:
    names = [n for n, _ in SEED_SET]
    got = [run_case(EXPECTED[n]["overrides"], tmp_path / n) for n in names]
    bad = seed_set_mismatches([EXPECTED[n] for n in names], got)
    assert not bad, "seed set: " + "; ".join(bad)


def test_tolerances_accept_roundoff_and_reject_real_changes() -> None:
    """Every stored round-off run passes the comparator; the stored real changes fail it
    (the stand trial has no hop controller: they do not act on it), and in the seed set."""
    caught: dict[str, list[str]] = {v: [] for v in REAL}
    for name, _ in CASES:
        runs = VARIANTS[name]
        for v in ROUNDOFF:
            assert not case_mismatches(EXPECTED[name], runs[v]), (name, v)
        for v in REAL:
            if v in runs and case_mismatches(EXPECTED[name], runs[v]):
                caught[v].append(name)
    hop_cases = [n for n, _ in CASES if n.startswith(("hop", "jump"))]
    # the thrust change and the swapped torques: in every case; the 1 % attitude gain in
    # the continuous hops (in the ideal high jump it moves the apex by 0.3 µm and the
    # last tick's roll by 6e-4 rad: nothing a summary can tell from round-off)
    assert caught["ff_force+1%"] == hop_cases
    assert caught["swap_roll_pitch"] == hop_cases
    assert caught["kp_att+1%"] == [n for n in hop_cases if n.startswith("hop")]
    # the heights alone see the thrust change, in every hop case and every seed: the
    # height tolerance is what stands between a 1 % thrust change and a pass
    for name in hop_cases + [n for n, _ in SEED_SET]:
        bad = case_mismatches(EXPECTED[name], VARIANTS[name]["ff_force+1%"])
        assert any(m.startswith(HEIGHTS) for m in bad), (name, bad)
    names = [n for n, _ in SEED_SET]
    want = [EXPECTED[n] for n in names]
    assert not seed_set_mismatches(want, [VARIANTS[n]["z+1e-12"] for n in names])
    assert seed_set_mismatches(want, [VARIANTS[n]["ff_force+1%"] for n in names])
    # each seed alone, too: the thrust change moves every one beyond the height tolerance
    for n in names:
        assert case_mismatches(EXPECTED[n], VARIANTS[n]["ff_force+1%"]), n
