"""Fit the ``plant=lab`` preset's loss and disturbance parameters to the paper (Sec. V).

Every evaluation is real simulated trials through :func:`ramiel_lab.runner.run_trial`:

- ``high_jump`` commanded 1 m -> CoG jump 0.73 m +- 0.07 (take-off CoG ~0.90 m), measured
  by the paper with motion capture: compared with the simulator's TRUTH columns
  (``cog_jump_height_true_m``, ``takeoff_cog_height_true_m``);
- ``high_jump`` commanded 2 m -> 1.59 m +- 0.10 (take-off CoG 0.57 m), measured by the paper
  with the robot's own T265 ("because RAMIEL exceed the view of the motion capture
  system"): compared with the SENSED columns (``cog_jump_height_m``,
  ``takeoff_cog_height_m``: T265 pose + joint estimate, with the plant's T265 latency and
  no latency compensation, ``estimator.t265_latency_s=0``). A lagging T265 reads the
  take-off low (the CoG rises at ~5 m/s then) but the apex right (zero vertical speed), so
  it reads the jump high: the paper's 0.57 m take-off against 0.90 m for the 1 m jump;
- ``continuous_hop trial.hops=8 trial.until_failure=true`` over N seeds (16): median
  2-3 hops, 3-8 of 16 with >= 5 hops (the paper: 2,2,2,3,8,5,2,2,2,2,6,2,0,7,2,6).

A grid over any ``plant.*`` keys (``--grid KEY=v1,v2,...``, repeatable; the product is
searched), optionally refined by Nelder-Mead (scipy) from the best grid point. Each point
gets its own results folder (a plant that differs is another robot: its own calibration).
The result -- every point, each target vs achieved, the best -- goes to
``OUT/fit_lab_plant.json`` and ``OUT/fit_lab_plant.md`` and is printed.

    python -m ramiel_lab_analysis.fit_lab_plant --help
    python -m ramiel_lab_analysis.fit_lab_plant --targets jumps \\
        --grid plant.transit_friction.mu=0.1,0.15,0.2 --workers 2 --out fit/
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import multiprocessing as mp
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

# ---- the paper's measurements (DESIGN.md §3, issue 9) ----
JUMP_TARGETS_M = {1.0: (0.73, 0.07), 2.0: (1.59, 0.10)}  # commanded -> (CoG jump, tolerance)
JUMP_TAKEOFF_M = {1.0: 0.90, 2.0: 0.57}  # the paper's take-off CoG heights
TAKEOFF_TOL_M = 0.05  # weight of the take-off heights in the loss (not a paper number)
#: which columns each jump is compared with: "true" (motion capture ~ simulator truth) or
#: "sensed" (the robot's T265); --measure overrides
JUMP_MEASURE = {1.0: "true", 2.0: "sensed"}
#: the summary columns each trial's result keeps
KEEP = ("status", "status_reason", "end_reason", "end_state", "hop_count",
        "hop_count_detector", "hop_count_contact", "takeoff_cog_height_m",
        "apex_cog_height_m", "cog_jump_height_m", "takeoff_cog_height_true_m",
        "apex_cog_height_true_m", "cog_jump_height_true_m", "drift_m", "drift_true_m",
        "duration_s")


def _col(name: str, measure: str) -> str:
    """``cog_jump_height_m`` or its truth twin ``cog_jump_height_true_m``."""
    return name[:-2] + "_true_m" if measure == "true" else name
HOP_MEDIAN_RANGE = (2.0, 3.0)
HOP_GE5_RANGE = (3, 8)  # of 16 trials with >= 5 hops
PAPER_HOPS = (2, 2, 2, 3, 8, 5, 2, 2, 2, 2, 6, 2, 0, 7, 2, 6)


@dataclass(frozen=True)
class Job:
    """One simulated trial."""

    point: int
    kind: str  # "jump1", "jump2", "hop"
    seed: int
    overrides: tuple[str, ...]
    results_dir: str


@dataclass
class Evaluation:
    params: dict[str, Any]
    trials: list[dict[str, Any]] = field(default_factory=list)
    achieved: dict[str, Any] = field(default_factory=dict)
    loss: float = math.inf


def _run_job(job: Job) -> dict[str, Any]:
    """Worker: run one trial, return its summary row (or the error)."""
    import pyarrow.parquet as pq

    from ramiel_lab.runner import compose_config, run_trial

    t0 = time.monotonic()
    try:
        cfg = compose_config([f"results_dir={job.results_dir}", *job.overrides])
        res = run_trial(cfg, echo=lambda *a: None)
        row = pq.read_table(res.run_dir / "summary.parquet").to_pylist()[0]
        out = {k: row.get(k) for k in KEEP}
    except Exception as e:  # noqa: BLE001 - a failed evaluation is a result, not a crash
        out = {"status": "error", "status_reason": f"{type(e).__name__}: {e}"}
    out.update(point=job.point, kind=job.kind, seed=job.seed,
               wall_time_s=round(time.monotonic() - t0, 2))
    return out


def _jobs(point: int, params: dict[str, Any], base: Sequence[str], targets: str,
          hop_seeds: int, root: Path, jump_seed: int = 0) -> list[Job]:
    ov = [*base, *(f"{k}={v}" for k, v in params.items())]
    rd = str(root / f"point{point:03d}")
    jobs: list[Job] = []
    if targets in ("jumps", "all"):
        for h, kind in ((1.0, "jump1"), (2.0, "jump2")):
            jobs.append(Job(point, kind, jump_seed, (*ov, "trial=high_jump",
                                                     f"trial.commanded_height={h}",
                                                     f"seed={jump_seed}"), rd))
    if targets in ("hops", "all"):
        for s in range(hop_seeds):
            jobs.append(Job(point, "hop", s, (*ov, "trial=continuous_hop", "trial.hops=8",
                                              "trial.until_failure=true", f"seed={s}"), rd))
    return jobs


def score(trials: list[dict[str, Any]], hop_seeds: int,
          measure: dict[float, str] | None = None) -> tuple[dict[str, Any], float]:
    """Each target's achieved value and the loss: the sum of squared misfits in units of
    the tolerance (jump heights; take-off heights with TAKEOFF_TOL_M), and of the
    distance outside the paper's ranges (hops). ``measure``: which columns each jump is
    compared with (JUMP_MEASURE)."""
    import numpy as np

    measure = measure or JUMP_MEASURE
    ach: dict[str, Any] = {}
    loss = 0.0
    for kind, h in (("jump1", 1.0), ("jump2", 2.0)):
        rows = [t for t in trials if t["kind"] == kind]
        if not rows:
            continue
        r = rows[0]
        m = measure[h]
        jump = r.get(_col("cog_jump_height_m", m))
        take = r.get(_col("takeoff_cog_height_m", m))
        ach[kind] = {"measure": m, "cog_jump_height_m": jump, "takeoff_cog_height_m": take,
                     "sensed": {k: r.get(k) for k in ("takeoff_cog_height_m",
                                                      "apex_cog_height_m",
                                                      "cog_jump_height_m")},
                     "true": {k: r.get(_col(k, "true")) for k in ("takeoff_cog_height_m",
                                                                  "apex_cog_height_m",
                                                                  "cog_jump_height_m")},
                     "status": r.get("status"), "status_reason": r.get("status_reason"),
                     "end_reason": r.get("end_reason")}
        target, tol = JUMP_TARGETS_M[h]
        miss = (float(jump) - target) / tol if jump is not None else 10.0
        loss += miss * miss
        if take is not None:
            loss += ((float(take) - JUMP_TAKEOFF_M[h]) / TAKEOFF_TOL_M) ** 2
    hops = [t for t in trials if t["kind"] == "hop"]
    if hops:
        counts = np.array([int(t.get("hop_count") or 0) for t in hops])
        med = float(np.median(counts))
        ge5 = int((counts >= 5).sum())
        # the paper's ranges are for 16 trials: scale the >= 5 count to that
        ge5_16 = ge5 * 16.0 / max(len(hops), 1)
        lo, hi = HOP_MEDIAN_RANGE
        loss += max(lo - med, 0.0, med - hi) ** 2
        lo5, hi5 = HOP_GE5_RANGE
        loss += (max(lo5 - ge5_16, 0.0, ge5_16 - hi5) / 2.0) ** 2
        reasons: dict[str, int] = {}
        end_reasons: dict[str, int] = {}
        for t in hops:
            key = str(t.get("status_reason") or t.get("status")).split(" at t=")[0][:60]
            reasons[key] = reasons.get(key, 0) + 1
            er = str(t.get("end_reason"))
            end_reasons[er] = end_reasons.get(er, 0) + 1
        ach["hops"] = {"counts": counts.tolist(), "median": med, "ge5": ge5,
                       "all_equal": bool(len(set(counts.tolist())) == 1),
                       "statuses": [t.get("status") for t in hops],
                       "end_reasons": end_reasons, "reasons": reasons,
                       "per_seed": [{"seed": t["seed"], "hop_count": t.get("hop_count"),
                                     "hop_count_detector": t.get("hop_count_detector"),
                                     "status": t.get("status"),
                                     "end_reason": t.get("end_reason"),
                                     "end_state": t.get("end_state"),
                                     "status_reason": t.get("status_reason")}
                                    for t in hops]}
        if len(set(counts.tolist())) == 1 and len(hops) > 1:
            loss += 1.0  # the paper's trials differ
    return ach, float(loss)


def _evaluate(points: list[dict[str, Any]], args: argparse.Namespace, root: Path,
              first: int, pool: Any) -> list[Evaluation]:
    jobs = [j for i, p in enumerate(points)
            for j in _jobs(first + i, p, args.set, args.targets, args.hop_seeds, root,
                           args.jump_seed)]
    results = list(pool.imap_unordered(_run_job, jobs)) if pool else [_run_job(j) for j in jobs]
    evals = []
    for i, p in enumerate(points):
        ev = Evaluation(params=p, trials=sorted((r for r in results if r["point"] == first + i),
                                                key=lambda r: (r["kind"], r["seed"])))
        ev.achieved, ev.loss = score(ev.trials, args.hop_seeds, args.measure_map)
        evals.append(ev)
        _echo(f"point {first + i}: {p} -> loss {ev.loss:.3f} {_brief(ev.achieved)}")
    return evals


def _echo(msg: str) -> None:
    print(msg, flush=True)


def _brief(ach: dict[str, Any]) -> str:
    parts = []
    for kind in ("jump1", "jump2"):
        if kind in ach:
            a = ach[kind]
            j, to = a["cog_jump_height_m"], a["takeoff_cog_height_m"]
            parts.append(f"{kind} {a['measure']} {j if j is None else round(j, 3)} "
                         f"(take-off {to if to is None else round(to, 3)}, {a['status']})")
    if "hops" in ach:
        h = ach["hops"]
        parts.append(f"hops median {h['median']}, >=5: {h['ge5']}/{len(h['counts'])} "
                     f"{h['counts']} {h['end_reasons']}")
    return "; ".join(parts)


def _value(text: str) -> Any:
    """A grid value: a number where it parses as one, else the text (true/false, ...)."""
    try:
        return float(text)
    except ValueError:
        return text


def parse_grid(specs: Sequence[str]) -> dict[str, list[Any]]:
    grid: dict[str, list[Any]] = {}
    for s in specs:
        key, _, vals = s.partition("=")
        if not key or not vals:
            raise SystemExit(f"--grid {s!r}: expected KEY=v1,v2,...")
        grid[key.strip()] = [_value(v.strip()) for v in vals.split(",") if v.strip()]
    return grid


def markdown(result: dict[str, Any]) -> str:
    lines = ["# plant=lab fit", "",
             f"Base overrides: `{' '.join(result['base_overrides']) or '(none)'}`; "
             f"targets: {result['targets']}; jump seed: {result.get('jump_seed', 0)}; "
             f"hop seeds: {result['hop_seeds']}; wall time {result['wall_time_s']} s.", ""]
    best = result.get("best")
    if best:
        lines += ["## Best point", "", "| parameter | value |", "|---|---|"]
        lines += [f"| `{k}` | {v} |" for k, v in best["params"].items()]
        lines += ["", "Jumps: the 1 m one against the truth (the paper's motion capture), the "
                  "2 m one against the robot's T265 (sensed), as the paper measured them; "
                  "both columns shown.", "",
                  "| target | paper | achieved (compared) | sensed (T265) | truth |",
                  "|---|---|---|---|---|"]
        a = best["achieved"]

        def f3(x: Any) -> str:
            return "-" if x is None else f"{float(x):.3f}"

        for kind, h in (("jump1", 1.0), ("jump2", 2.0)):
            if kind in a:
                t, tol = JUMP_TARGETS_M[h]
                ak = a[kind]
                lines.append(f"| high_jump {h:g} m: CoG jump | {t} ± {tol} m | "
                             f"{f3(ak['cog_jump_height_m'])} m ({ak['measure']}; "
                             f"{ak['status']}, {ak.get('end_reason')}) | "
                             f"{f3(ak['sensed']['cog_jump_height_m'])} | "
                             f"{f3(ak['true']['cog_jump_height_m'])} |")
                lines.append(f"| high_jump {h:g} m: take-off CoG | {JUMP_TAKEOFF_M[h]} m | "
                             f"{f3(ak['takeoff_cog_height_m'])} m | "
                             f"{f3(ak['sensed']['takeoff_cog_height_m'])} | "
                             f"{f3(ak['true']['takeoff_cog_height_m'])} |")
                lines.append(f"| high_jump {h:g} m: apex CoG | "
                             f"{ {1.0: 1.63, 2.0: 2.16}[h]} m | - | "
                             f"{f3(ak['sensed']['apex_cog_height_m'])} | "
                             f"{f3(ak['true']['apex_cog_height_m'])} |")
        if "hops" in a:
            hp = a["hops"]
            lines.append(f"| continuous_hop: median hops | 2-3 | {hp['median']:g} | | |")
            lines.append(f"| continuous_hop: trials with >= 5 hops | 3-8 of 16 | "
                         f"{hp['ge5']} of {len(hp['counts'])} | | |")
            lines.append(f"| hop counts | {', '.join(map(str, PAPER_HOPS))} | "
                         f"{', '.join(map(str, hp['counts']))} | | |")
            lines.append(f"| end reasons | mostly horizontal speed → joint range | "
                         f"{', '.join(f'{k}: {v}' for k, v in sorted(hp['end_reasons'].items()))}"
                         " | | |")
            lines += ["", "| seed | hops | detector | status | end_reason | end_state | reason |",
                      "|---|---|---|---|---|---|---|"]
            for r in hp["per_seed"]:
                lines.append(f"| {r['seed']} | {r['hop_count']} | {r['hop_count_detector']} | "
                             f"{r['status']} | {r['end_reason']} | {r['end_state']} | "
                             f"{str(r['status_reason'] or '')[:120]} |")
        lines.append("")
    lines += ["## Every point", "", "| point | parameters | loss | achieved |", "|---|---|---|---|"]
    for i, ev in enumerate(result["evaluations"]):
        ps = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in ev["params"].items())
        lines.append(f"| {i} | {ps} | {ev['loss']:.3f} | {_brief(ev['achieved'])} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m ramiel_lab_analysis.fit_lab_plant",
        description="Fit plant=lab's loss/disturbance parameters to the paper's Sec. V by "
                    "simulated trials (grid, optionally refined by Nelder-Mead).")
    ap.add_argument("--grid", action="append", default=[], metavar="KEY=v1,v2,...",
                    help="a plant.* key and its grid values (repeatable; the product is "
                         "searched), e.g. plant.transit_friction.mu=0.1,0.2")
    ap.add_argument("--set", action="append", default=["plant=lab"], metavar="OVERRIDE",
                    help="extra config overrides for every trial (default: plant=lab)")
    ap.add_argument("--targets", choices=("jumps", "hops", "all"), default="all",
                    help="which of the paper's targets to fit (default all)")
    ap.add_argument("--measure", choices=("paper", "sensed", "true"), default="paper",
                    help="columns the jumps are compared with: paper = the 1 m jump against "
                         "the truth (motion capture), the 2 m one against the T265 (sensed), "
                         "as the paper measured them (default); sensed/true = both alike")
    ap.add_argument("--jump-seed", type=int, default=0,
                    help="seed of the two high_jump trials (0); the heights do not depend "
                         "on it beyond sensor noise, the landing does (the cable's push)")
    ap.add_argument("--hop-seeds", type=int, default=16, help="continuous_hop seeds (16)")
    ap.add_argument("--workers", type=int, default=2, help="parallel trial processes (2)")
    ap.add_argument("--refine", type=int, default=0, metavar="N",
                    help="then N Nelder-Mead evaluations from the best grid point (0: off)")
    ap.add_argument("--out", type=Path, default=Path("fit_lab_plant"),
                    help="folder for fit_lab_plant.json/.md (default ./fit_lab_plant)")
    ap.add_argument("--runs", type=Path, default=None,
                    help="results root for the trials (default: a temporary folder)")
    args = ap.parse_args(argv)
    args.measure_map = (dict(JUMP_MEASURE) if args.measure == "paper"
                        else dict.fromkeys(JUMP_MEASURE, args.measure))
    grid = parse_grid(args.grid)
    keys = list(grid)
    points = [dict(zip(keys, vals, strict=True)) for vals in itertools.product(*grid.values())]
    if not points:
        points = [{}]
    if args.refine > 0 and not all(isinstance(v, float) for p in points for v in p.values()):
        raise SystemExit("--refine needs numeric grid values")
    args.out.mkdir(parents=True, exist_ok=True)
    tmp = None
    if args.runs is None:
        tmp = tempfile.TemporaryDirectory(prefix="fit_lab_plant_")
        root = Path(tmp.name)
    else:
        root = args.runs
    t0 = time.monotonic()
    ctx = mp.get_context("spawn")  # fresh interpreters: no forked MuJoCo/hydra state
    pool = ctx.Pool(args.workers) if args.workers > 1 else None
    try:
        evals = _evaluate(points, args, root, 0, pool)
        if args.refine > 0 and keys:
            evals += _refine(evals, keys, args, root, pool)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    best = min(evals, key=lambda e: e.loss)
    result = {
        "targets": args.targets, "jump_seed": args.jump_seed,
        "measure": {str(k): v for k, v in args.measure_map.items()},
        "hop_seeds": args.hop_seeds, "base_overrides": args.set,
        "grid": grid, "wall_time_s": round(time.monotonic() - t0, 1),
        "paper": {"jump_targets_m": {str(k): v for k, v in JUMP_TARGETS_M.items()},
                  "hop_counts": PAPER_HOPS},
        "evaluations": [asdict(e) for e in evals], "best": asdict(best),
    }
    (args.out / "fit_lab_plant.json").write_text(json.dumps(result, indent=1, default=str))
    md = markdown(result)
    (args.out / "fit_lab_plant.md").write_text(md)
    print(md)
    if tmp is not None:
        tmp.cleanup()
    return 0


def _refine(evals: list[Evaluation], keys: list[str], args: argparse.Namespace, root: Path,
            pool: Any) -> list[Evaluation]:
    """Nelder-Mead from the best grid point (one evaluation = one point's trials)."""
    from scipy.optimize import minimize

    best = min(evals, key=lambda e: e.loss)
    x0 = [best.params[k] for k in keys]
    extra: list[Evaluation] = []

    def f(x: Any) -> float:
        p = {k: max(float(v), 0.0) for k, v in zip(keys, x, strict=True)}
        ev = _evaluate([p], args, root, len(evals) + len(extra), pool)[0]
        extra.append(ev)
        return ev.loss

    minimize(f, x0, method="Nelder-Mead", options={"maxfev": args.refine, "xatol": 1e-3})
    return extra


if __name__ == "__main__":
    sys.exit(main())
