"""The closed loop gives the same results before and after the speed work (issue 15).

``tests/data/loop_summaries.json`` holds the summaries of five fixed-seed trials under
``plant=ideal`` and ``plant=lab`` (continuous hop, high jump, stand) as main's code gave
them before the loop was optimised (recorded with ``tests/data/make_loop_summaries.py``
from commit 2845857: main with issue 16's hardening merged, which calibrates a
``plant=lab`` trial on the lab plant itself and so changes the lab cases, and without the
speed work; the first recording, from 76ec88b, differed from it only in those lab cases).
The same trials must give the same status, status reason, hop count and tick count;
every height, duration and last-tick estimate or truth within ``ABS_TOL`` (1e-4 m,
1e-4 rad, 1e-4 s) and every tension within ``TENSION_ABS_TOL_N`` (0.01 N). The rewrites
keep the arithmetic but not always its last bit (Python's ``math.tanh`` for numpy's, a dot
product summed in another order), and a closed loop carries such differences along:
measured after the plant/backend rewrite, ``plant=ideal`` reproduced the fixture bit for
bit and ``plant=lab`` to ~1e-6 m and ~1e-5 N (re-measured on the final code: the
same). The tolerances are far below anything a summary reports (heights in mm).
(``trial=stand`` under ``plant=lab`` was dropped from the fixture: seeds 0 and 1 end
exactly on the tilt limit, 0.250 rad > 0.25, so the last bit decides the tick the trial
ends on.)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
sys.path.insert(0, str(DATA))
from make_loop_summaries import run_case  # noqa: E402

ABS_TOL = 1e-4  # m, rad, s
TENSION_ABS_TOL_N = 1e-2
EXPECTED: dict = json.loads((DATA / "loop_summaries.json").read_text())


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_fixed_seed_summary_unchanged(name: str, tmp_path: Path) -> None:
    want = EXPECTED[name]
    got = run_case(want["overrides"], tmp_path)
    for key, exp in want.items():
        if key == "overrides":
            continue
        val = got[key]
        if isinstance(exp, str) or exp is None or key in ("hop_count", "ticks"):
            assert val == exp, f"{name}: {key} = {val!r}, before {exp!r}"
        else:
            tol = TENSION_ABS_TOL_N if "tension" in key else ABS_TOL
            assert val == pytest.approx(exp, abs=tol), f"{name}: {key}"
