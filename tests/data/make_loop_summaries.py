"""Record the closed-loop regression fixture (``tests/data/loop_summaries.json``).

Run once from the code *before* a change that must not alter behaviour
(``.venv/bin/python tests/data/make_loop_summaries.py``); tests/test_loop_regression.py
then runs the same cases and compares them within tests/data/loop_tolerance.py's
tolerances (``CASES`` one by one, ``SEED_SET`` as a whole). Each case is one trial with a
fixed seed under ``plant=ideal`` or ``plant=lab``; stored: the summary's deterministic
columns and a few time-series fingerprints (the last tick's estimate and truth, the tick
count).
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

#: plant=lab as the fixture was recorded: the cable's impulse scale pinned at the value the
#: preset had then (the 2026-12-25 refit moved it to 2.0 N s), so that a refit of the
#: preset is not mistaken for, or hidden behind, a change of the loop's arithmetic (the pin
#: was added to loop_summaries.json's overrides by hand; its values are those recorded
#: with the preset at 0.65, and the lab cases pass unchanged with it)
LAB = ["plant=lab", "plant.tether.contact_impulse_std_ns=0.65"]
#: (name, overrides): every case runs with its own results_dir (its own calibration)
CASES: list[tuple[str, list[str]]] = [
    ("hop_ideal_s2", ["trial=continuous_hop", "seed=2", "plant=ideal"]),
    ("hop_lab_s2", ["trial=continuous_hop", "seed=2", *LAB]),
    ("hop_lab_s4", ["trial=continuous_hop", "seed=4", *LAB]),
    ("jump_ideal_s0", ["trial=high_jump", "seed=0", "plant=ideal"]),
    # (stand under plant=lab ends on the tilt limit itself, 0.250 rad > 0.25 for seeds 0
    # and 1: the last bit of any arithmetic decides when; a poor regression case)
    ("stand_ideal_s1", ["trial=stand", "seed=1", "plant=ideal"]),
]
#: the seed set judged as a whole (tests/data/loop_tolerance.py: seed_set_mismatches):
#: plant=lab, where round-off matters most, three hops each (one of them falls)
SEED_SET: list[tuple[str, list[str]]] = [
    (f"hop3_lab_s{s}", ["trial=continuous_hop", f"seed={s}", *LAB, "trial.hops=3"])
    for s in (0, 1, 3, 5)
]
#: summary columns that must not change (wall time, ids and paths do)
NUMERIC = ["hop_count", "commanded_cog_height_m", "takeoff_cog_height_m",
           "apex_cog_height_m", "cog_jump_height_m", "duration_s"]
TEXT = ["status", "status_reason"]
#: time-series columns whose last value is stored
LAST = ["q_est_roll", "q_est_pitch", "q_est_slide", "q_true_roll", "q_true_pitch",
        "q_true_slide", "cog_true_z", "tension_cmd_0", "tension_true_3"]


def _num(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return None if not np.isfinite(v) else v


def run_case(overrides: list[str], root: Path) -> dict[str, Any]:
    from ramiel_lab.runner import compose_config, run_trial

    cfg = compose_config([*overrides, f"results_dir={root}"])
    run_dir = run_trial(cfg, echo=lambda *a: None).run_dir
    s = pd.read_parquet(run_dir / "summary.parquet").iloc[0]
    ts = pd.read_parquet(run_dir / "timeseries.parquet")
    out: dict[str, Any] = {c: _num(s.get(c)) for c in NUMERIC}
    out.update({c: str(s.get(c)) for c in TEXT})
    out["ticks"] = len(ts)
    out.update({f"last_{c}": _num(ts[c].iloc[-1]) for c in LAST if c in ts})
    out["mean_tension_cmd_0"] = _num(ts["tension_cmd_0"].mean())
    return out


def main() -> int:
    res = {}
    for name, ov in CASES + SEED_SET:
        with tempfile.TemporaryDirectory() as tmp:
            res[name] = {"overrides": ov, **run_case(ov, Path(tmp))}
            print(name, res[name], flush=True)
    out = Path(__file__).with_name("loop_summaries.json")
    out.write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
