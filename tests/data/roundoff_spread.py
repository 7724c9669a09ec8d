"""How far round-off moves the closed-loop regression cases, and how far a real change does.

Measures what ``tests/test_loop_regression.py``'s tolerances rest on (issue 15): every case
of ``make_loop_summaries.CASES`` (and the extra seeds of ``EXTRA``) is run

* as is,
* with a round-off-sized perturbation of the start state: after every backend ``reset``
  (the calibration's and the trial's) ``PERTURB`` adds ±1e-12 / 1e-11 to the root height
  or the gimbal roll (then ``mj_forward``, so the state is consistent): the size of the
  last-bit differences an arithmetic rewrite makes (2e-13 … 1e-12 in the EKF's estimate),
* with real behaviour changes the test must catch: the stance attitude gain and the
  feed-forward slide force 1 % up, roll and pitch torque swapped.

``.venv/bin/python tests/data/roundoff_spread.py [OUT.json] [--cases a,b] [--variants x,y]``
writes every run's summary values (``run_case``'s dict) per case and variant (run it from
the code *before* a change); ``… OUT.json --fixtures`` then writes the regression fixture
``loop_summaries.json`` (the base runs) and ``loop_roundoff.json`` (the other variants:
tests/test_loop_regression.py checks that loop_tolerance.py accepts every round-off one and
rejects every real change).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))
from make_loop_summaries import CASES, SEED_SET, run_case

#: more seeds for the statistical check (the fixture's seed set), and two under plant=ideal
EXTRA: list[tuple[str, list[str]]] = SEED_SET + [
    (f"hop3_ideal_s{s}", ["trial=continuous_hop", f"seed={s}", "plant=ideal", "trial.hops=3"])
    for s in (0, 1)
]

#: variant -> (qpos field, offset) for the round-off perturbations
PERTURB: dict[str, tuple[str, float]] = {
    "z+1e-12": ("root_z", 1e-12),
    "z-1e-12": ("root_z", -1e-12),
    "z+1e-11": ("root_z", 1e-11),
    "roll+1e-12": ("roll", 1e-12),
}
#: variant -> extra overrides (real changes)
REAL: dict[str, list[str]] = {
    "kp_att+1%": ["controller.hop.kp_att_nm_per_rad=60.6"],
    "ff_force+1%": ["controller.hop.ff_force_n=454.5"],
}


@contextlib.contextmanager
def perturbed_start(field: str, eps: float) -> Iterator[None]:
    """Every MujocoBackend.reset ends with the start state moved by ``eps``."""
    import mujoco
    from ramiel_lab_plugins.mujoco.backend import MujocoBackend

    orig = MujocoBackend.reset

    def reset(self: Any) -> None:
        orig(self)
        d, ix = self.data, self.idx
        i = ix.root_qpos + 2 if field == "root_z" else int(ix.joint_qpos[0])
        d.qpos[i] += eps
        mujoco.mj_forward(self.model, d)
        self._restart_sensors()

    MujocoBackend.reset = reset  # type: ignore[method-assign]
    try:
        yield
    finally:
        MujocoBackend.reset = orig  # type: ignore[method-assign]


@contextlib.contextmanager
def swapped_roll_pitch() -> Iterator[None]:
    """The hop controller's roll and pitch torques swapped (a wiring-type bug)."""
    from ramiel_lab.control import hopping

    orig = hopping.HopController.step

    def step(self: Any, st: Any) -> Any:
        out = orig(self, st)
        tau = out.tau.copy()
        tau[0], tau[1] = out.tau[1], out.tau[0]
        return dataclasses.replace(out, tau=tau)

    hopping.HopController.step = step  # type: ignore[method-assign]
    try:
        yield
    finally:
        hopping.HopController.step = orig  # type: ignore[method-assign]


def run_variant(ov: list[str], variant: str) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        if variant == "base":
            return run_case(ov, Path(tmp))
        if variant in PERTURB:
            with perturbed_start(*PERTURB[variant]):
                return run_case(ov, Path(tmp))
        if variant in REAL:
            return run_case([*ov, *REAL[variant]], Path(tmp))
        if variant == "swap_roll_pitch":
            with swapped_roll_pitch():
                return run_case(ov, Path(tmp))
    raise SystemExit(f"unknown variant {variant!r}")


def write_fixtures(res: dict[str, dict[str, Any]]) -> None:
    """``loop_summaries.json`` (the base runs of CASES and SEED_SET: what the regression
    test compares with) and ``loop_roundoff.json`` (every other variant of those cases:
    what the comparator must accept or reject) from one measured ``res``."""
    here = Path(__file__).parent
    fixture, variants = {}, {}
    for name, ov in CASES + SEED_SET:
        runs = res[name]
        fixture[name] = {"overrides": ov, **runs["base"]}
        variants[name] = {v: r for v, r in runs.items() if v != "base"}
    (here / "loop_summaries.json").write_text(json.dumps(fixture, indent=1, sort_keys=True)
                                              + "\n")
    (here / "loop_roundoff.json").write_text(json.dumps(variants, indent=1, sort_keys=True)
                                             + "\n")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", nargs="?", default="roundoff_spread.json")
    ap.add_argument("--cases", default="")
    ap.add_argument("--variants", default="")
    ap.add_argument("--fixtures", action="store_true",
                    help="only write tests/data/loop_summaries.json and loop_roundoff.json "
                         "from OUT (measured before)")
    a = ap.parse_args()
    if a.fixtures:
        write_fixtures(json.loads(Path(a.out).read_text()))
        return 0
    cases = dict(CASES + EXTRA)
    names = a.cases.split(",") if a.cases else list(cases)
    variants = (a.variants.split(",") if a.variants
                else ["base", *PERTURB, *REAL, "swap_roll_pitch"])
    out_path = Path(a.out)
    res: dict[str, dict[str, Any]] = (json.loads(out_path.read_text())
                                      if out_path.exists() else {})
    for name in names:
        for v in variants:
            t0 = time.time()
            r = run_variant(cases[name], v)
            res.setdefault(name, {})[v] = r
            print(f"{name:16s} {v:16s} {time.time() - t0:5.1f}s {r['status']:9s} "
                  f"hops={r['hop_count']} ticks={r['ticks']} apex={r['apex_cog_height_m']} "
                  f"takeoff={r['takeoff_cog_height_m']}", flush=True)
            out_path.write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
