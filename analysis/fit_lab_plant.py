"""Fit the ``plant=lab`` preset's loss and disturbance parameters to the paper (Sec. V).

Every evaluation is real simulated trials, run in-process through
:func:`ramiel_lab.runner.run_trial` (spawned worker processes, no CLI), with the base
overrides ``BASE_OVERRIDES``: ``plant=lab`` driven by ``controller/hop=paper``, the paper's
energy shaping as we read it (eq. (3) with m_B alone, ẋ_des = √(2gh)): the numbers the fit
compares with are the paper's own experiments, made with its controller (docs/plant.md
§5; an assumption, and one that moves part of the shortfall the paper puts on friction
onto the controller).
``--set controller/hop=default`` fits against the default controller instead (the fits
before 2026-12-25 did). Two stages, each a search over named parameters with bounds
(``STAGE_A``, ``STAGE_B``):

A. **Losses** (transit-point friction: capstan μ at speed, its Stribeck excess at rest and
   the Stribeck speed) by bounded Nelder-Mead (scipy.optimize) on the two high jumps
   (commanded 1 m and 2 m, jump seeds ``--jump-seeds``): the TRUE CoG rise against the
   paper's 0.73 ± 0.07 m and 1.59 ± 0.10 m (both true rises: DESIGN.md §3) and the true 1 m
   take-off against 0.90 m (±0.05 m). The jumps' rise does not depend on the landing
   disturbances, so stage A runs them at the disturbance's starting value.
B. **Disturbances** (the cable's per-event push: its impulse scale σ, each draw capped at
   the 1.0 N s the cable's mass allows; the grid reaches 2 x the cap) by a stated grid on
   ``continuous_hop trial.hops=8 trial.until_failure=true`` over the training seeds 0-15,
   friction at each of stage A's ``--stage-b-top`` best points (3, chosen after a first run
   — docs/plant.md §5; with 1 or 2 the fit picks another point; a friction that fits the
   jumps best need not leave the best hop counts): the loss is the energy distance
   (scipy.stats) between the simulated hop counts and Table II's 16 counts, plus the
   jumps' loss of stage A at that point (the start push's disturbance moves them a little).

Then the best point is evaluated on held-out seeds (``--heldout-seeds``, default
100-115; neither the fit nor the tests use them): 16 continuous hops (counts, the
Cramér-von Mises and Anderson-Darling two-sample tests against Table II, median, >= 5,
distinct counts, 3-6), 16 high jumps of 1 m (rise, take-off, lands-and-sits) and 4 of 2 m.

Every evaluated point, every trial's summary row and the held-out result go to
``OUT/fit_points.csv`` (one row per point), ``OUT/fit_lab_plant.json`` and
``OUT/fit_lab_plant.md``.

    python -m ramiel_lab_analysis.fit_lab_plant --out docs/fit          # the whole fit
    python -m ramiel_lab_analysis.fit_lab_plant --heldout-only --out docs/fit  # the preset
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing as mp
import sys
import tempfile
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# ---- the paper's measurements (DESIGN.md §3) ----
JUMP_TARGETS_M = {1.0: (0.73, 0.07), 2.0: (1.59, 0.10)}  # commanded -> (true rise, tolerance)
JUMP1_TAKEOFF_M = (0.90, 0.05)  # the 1 m jump's take-off CoG (motion capture) and its weight
PAPER_HOPS = (2, 2, 2, 3, 8, 5, 2, 2, 2, 2, 6, 2, 0, 7, 2, 6)  # Table II
TRAIN_SEEDS = tuple(range(16))
#: every trial of the fit: the lab plant driven by the paper's energy shaping as we read it
#: (eq. (3) with m_B alone and xd_des = sqrt(2 g h): conf/controller/hop/paper.yaml), since
#: the numbers it is compared with are the paper's own experiments (docs/plant.md §5;
#: ASSUMED: that its robot ran this form)
BASE_OVERRIDES = ("plant=lab", "controller/hop=paper")
HELDOUT_SEEDS = tuple(range(100, 116))
HOP_WEIGHT = 20.0  # loss units per unit of energy distance (≈ 1 per 0.05 of it)

#: stage A: the losses (name, lower bound, upper bound, start)
STAGE_A: tuple[tuple[str, float, float, float], ...] = (
    ("plant.transit_friction.mu", 0.0, 0.4, 0.20),
    ("plant.transit_friction.stribeck_mu", 0.0, 0.6, 0.10),
    ("plant.transit_friction.stribeck_speed_mps", 0.2, 3.0, 1.0),
)
#: stage B: the disturbance's impulse scale σ, a stated grid (N s). Each drawn impulse is
#: min(|N(0, σ)|, contact_impulse_max_ns = 1.0 N s): the cap is the physical bound
#: (docs/plant.md), σ only its spread; σ above the cap piles more draws at the cap, and
#: σ -> infinity is every contact at the cap. The grid reaches 2 x the cap so that the
#: optimum, if there is one short of "every contact at the bound", is interior.
STAGE_B_KEY = "plant.tether.contact_impulse_std_ns"
STAGE_B_GRID = (0.45, 0.65, 0.9, 1.3, 2.0)
STAGE_B_BOUNDS = (0.0, 2.0)  # σ's search bounds (N s); the impulse itself stays <= the cap
KEEP = ("status", "status_reason", "end_reason", "end_state", "hop_count",
        "hop_count_detector", "takeoff_cog_height_m", "apex_cog_height_m",
        "cog_jump_height_m", "takeoff_cog_height_true_m", "apex_cog_height_true_m",
        "cog_jump_height_true_m", "takeoff_cog_height_t265_m")


@dataclass(frozen=True)
class Job:
    """One simulated trial."""

    point: int
    kind: str  # "jump1", "jump2", "hop"
    seed: int
    overrides: tuple[str, ...]
    results_dir: str


def _run_job(job: Job) -> dict[str, Any]:
    """Worker: run one trial in-process, return its summary row (or the error) and the
    per-hop true jump heights from its events."""
    import pyarrow.parquet as pq

    from ramiel_lab.runner import compose_config, run_trial

    t0 = time.monotonic()
    try:
        cfg = compose_config([f"results_dir={job.results_dir}", *job.overrides])
        res = run_trial(cfg, echo=lambda *a: None)
        row = pq.read_table(res.run_dir / "summary.parquet").to_pylist()[0]
        out: dict[str, Any] = {k: row.get(k) for k in KEEP}
        evp = res.run_dir / "events.parquet"
        if evp.exists():
            ev = pq.read_table(evp).to_pylist()
            out["hop_jumps_true_m"] = [round(float(e.get("cog_jump_height_true_m") or 0), 4)
                                       for e in ev]
    except Exception as e:  # noqa: BLE001 - a failed evaluation is a result, not a crash
        out = {"status": "error", "status_reason": f"{type(e).__name__}: {e}"}
    out.update(point=job.point, kind=job.kind, seed=job.seed,
               wall_time_s=round(time.monotonic() - t0, 2))
    return out


def jobs_for(point: int, params: dict[str, float], base: Sequence[str], root: Path, *,
             jump_seeds: Sequence[int] = (), jump2_seeds: Sequence[int] | None = None,
             hop_seeds: Sequence[int] = ()) -> list[Job]:
    ov = [*base, *(f"{k}={v:.6g}" for k, v in params.items())]
    rd = str(root / f"point{point:03d}")
    jobs: list[Job] = []
    for h, kind, seeds in ((1.0, "jump1", jump_seeds),
                           (2.0, "jump2", jump_seeds if jump2_seeds is None else jump2_seeds)):
        jobs += [Job(point, kind, s, (*ov, "trial=high_jump", f"trial.commanded_height={h}",
                                      f"seed={s}"), rd) for s in seeds]
    jobs += [Job(point, "hop", s, (*ov, "trial=continuous_hop", "trial.hops=8",
                                   "trial.until_failure=true", f"seed={s}"), rd)
             for s in hop_seeds]
    return jobs


def _mean(xs: Sequence[Any]) -> float | None:
    v = [float(x) for x in xs if x is not None and math.isfinite(float(x))]
    return sum(v) / len(v) if v else None


def jump_stats(trials: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean true rise and take-off per commanded height, and how many landed and sat."""
    out: dict[str, Any] = {}
    for kind in ("jump1", "jump2"):
        rows = [t for t in trials if t["kind"] == kind]
        if rows:
            out[kind] = {
                "rise_true_m": _mean([r.get("cog_jump_height_true_m") for r in rows]),
                "rise_sensed_m": _mean([r.get("cog_jump_height_m") for r in rows]),
                "takeoff_true_m": _mean([r.get("takeoff_cog_height_true_m") for r in rows]),
                "takeoff_sensed_m": _mean([r.get("takeoff_cog_height_m") for r in rows]),
                # the paper's 0.57 m: the take-off as the T265 reads it, in its odometry
                # frame (origin at the seated start-up pose), not the estimator's CoG
                "takeoff_t265_m": _mean([r.get("takeoff_cog_height_t265_m") for r in rows]),
                "rises_true_m": [r.get("cog_jump_height_true_m") for r in rows],
                "sat": sum(1 for r in rows if r.get("status") == "completed"
                           and r.get("end_state") == "seated"),
                "n": len(rows)}
    return out


def jump_loss(js: dict[str, Any]) -> float:
    """Squared misfits of the true rises (units of the paper's tolerance) and of the 1 m
    take-off (units of 0.05 m); a missing value costs 100."""
    loss = 0.0
    for kind, h in (("jump1", 1.0), ("jump2", 2.0)):
        if kind not in js:
            continue
        target, tol = JUMP_TARGETS_M[h]
        r = js[kind]["rise_true_m"]
        loss += 100.0 if r is None else ((r - target) / tol) ** 2
    if "jump1" in js:
        t = js["jump1"]["takeoff_true_m"]
        loss += 100.0 if t is None else ((t - JUMP1_TAKEOFF_M[0]) / JUMP1_TAKEOFF_M[1]) ** 2
    return float(loss)


def hop_stats(trials: list[dict[str, Any]]) -> dict[str, Any]:
    """The hop-count distribution against Table II: energy distance, Cramér-von Mises and
    Anderson-Darling two-sample tests (scipy.stats), median, >= 5, distinct counts, 3-6,
    and the per-hop true heights of the surviving trials (apex within 20 % of the first)."""
    import numpy as np
    from scipy import stats

    rows = sorted((t for t in trials if t["kind"] == "hop"), key=lambda t: t["seed"])
    if not rows:
        return {}
    counts = [int(t.get("hop_count") or 0) for t in rows]
    paper = np.array(PAPER_HOPS, float)
    c = np.array(counts, float)
    ed = float(stats.energy_distance(c, paper))
    cvm = stats.cramervonmises_2samp(c, paper, method="asymptotic")
    try:
        with warnings.catch_warnings():  # "p-value capped/floored": reported as such
            warnings.simplefilter("ignore", UserWarning)
            ad = stats.anderson_ksamp([c, paper], midrank=True)
        ad_p = float(ad.pvalue)  # scipy clips it to [0.001, 0.25]
        ad_stat = float(ad.statistic)
    except ValueError:  # identical samples
        ad_p, ad_stat = 1.0, 0.0
    survivors = []
    for t in rows:
        hj = t.get("hop_jumps_true_m") or []
        if t.get("end_reason") == "planned_hops" and len(hj) >= 2 and hj[0] > 0:
            survivors.append({"seed": t["seed"], "jumps_true_m": hj,
                              "worst_ratio": round(min(h / hj[0] for h in hj), 3),
                              "best_ratio": round(max(h / hj[0] for h in hj), 3)})
    end_reasons: dict[str, int] = {}
    for t in rows:
        er = str(t.get("end_reason"))
        end_reasons[er] = end_reasons.get(er, 0) + 1
    return {"seeds": [t["seed"] for t in rows], "counts": counts,
            "median": float(np.median(c)), "ge5": int((c >= 5).sum()),
            "distinct": len(set(counts)), "n_3_to_6": int(((c >= 3) & (c <= 6)).sum()),
            "energy_distance": ed, "cvm_statistic": float(cvm.statistic),
            "cvm_pvalue": float(cvm.pvalue), "ad_statistic": ad_stat, "ad_pvalue": ad_p,
            "end_reasons": end_reasons, "survivors": survivors,
            "reasons": [str(t.get("status_reason") or "")[:160] for t in rows]}


class Runner:
    """Evaluates points, keeps every one (params, trials, stats, loss) in order."""

    def __init__(self, args: argparse.Namespace, root: Path, pool: Any) -> None:
        self.args, self.root, self.pool = args, root, pool
        self.points: list[dict[str, Any]] = []

    def evaluate(self, stage: str, params: dict[str, float], *, jump_seeds: Sequence[int],
                 hop_seeds: Sequence[int] = (),
                 jump2_seeds: Sequence[int] | None = None) -> dict[str, Any]:
        i = len(self.points)
        t0 = time.monotonic()
        jobs = jobs_for(i, params, self.args.set, self.root, jump_seeds=jump_seeds,
                        jump2_seeds=jump2_seeds, hop_seeds=hop_seeds)
        res = (list(self.pool.imap_unordered(_run_job, jobs)) if self.pool
               else [_run_job(j) for j in jobs])
        res.sort(key=lambda r: (r["kind"], r["seed"]))
        js, hs = jump_stats(res), hop_stats(res)
        loss = jump_loss(js) + (HOP_WEIGHT * hs["energy_distance"] if hs else 0.0)
        p = {"point": i, "stage": stage, "params": dict(params), "loss": round(loss, 4),
             "jumps": js, "hops": hs, "trials": res,
             "wall_time_s": round(time.monotonic() - t0, 1)}
        self.points.append(p)
        _echo(f"[{stage}] point {i}: {_fmt(params)} -> loss {loss:.3f}; {_brief(p)}")
        self.save_partial()
        return p

    def save_partial(self) -> None:
        out = self.args.out
        write_points_csv(self.points, out / "fit_points.csv")
        (out / "fit_points.json").write_text(json.dumps(self.points, indent=1, default=str))


def _fmt(params: dict[str, float]) -> str:
    return ", ".join(f"{k.split('.')[-1]}={v:.4g}" for k, v in params.items())


def _brief(p: dict[str, Any]) -> str:
    parts = []
    for kind in ("jump1", "jump2"):
        j = p["jumps"].get(kind)
        if j:
            parts.append(f"{kind} rise {j['rise_true_m'] and round(j['rise_true_m'], 3)} "
                         f"(take-off {j['takeoff_true_m'] and round(j['takeoff_true_m'], 3)}, "
                         f"sat {j['sat']}/{j['n']})")
    h = p["hops"]
    if h:
        parts.append(f"hops {h['counts']} median {h['median']:g}, >=5 {h['ge5']}, "
                     f"energy distance {h['energy_distance']:.3f}, CvM p {h['cvm_pvalue']:.3f}")
    return "; ".join(parts)


def write_points_csv(points: list[dict[str, Any]], path: Path) -> None:
    """One row per evaluated point: its parameters, loss and the measured statistics."""
    keys = sorted({k for p in points for k in p["params"]})
    cols = ["point", "stage", *keys, "loss", "jump1_rise_true_m", "jump1_takeoff_true_m",
            "jump1_sat", "jump2_rise_true_m", "jump2_rise_sensed_m", "hop_counts",
            "hop_median", "hop_ge5", "energy_distance", "cvm_pvalue", "ad_pvalue",
            "wall_time_s"]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for p in points:
            j1, j2, h = p["jumps"].get("jump1", {}), p["jumps"].get("jump2", {}), p["hops"]
            w.writerow([p["point"], p["stage"], *(p["params"].get(k, "") for k in keys),
                        p["loss"], j1.get("rise_true_m"), j1.get("takeoff_true_m"),
                        j1.get("sat"), j2.get("rise_true_m"), j2.get("rise_sensed_m"),
                        " ".join(map(str, h.get("counts", []))), h.get("median"),
                        h.get("ge5"), h.get("energy_distance"), h.get("cvm_pvalue"),
                        h.get("ad_pvalue"), p["wall_time_s"]])


def stage_a(run: Runner, fixed: dict[str, float]) -> list[dict[str, float]]:
    """Bounded Nelder-Mead over STAGE_A on the two jumps; returns the ``--stage-b-top``
    best points' params, best first (stage B tries each: the friction that fits the jumps
    best need not leave the best hop-count distribution)."""
    import numpy as np
    from scipy.optimize import minimize

    names = [n for n, *_ in STAGE_A]
    lo = np.array([b[1] for b in STAGE_A])
    hi = np.array([b[2] for b in STAGE_A])
    x0 = np.array([b[3] for b in STAGE_A])
    cache: dict[tuple[float, ...], float] = {}

    def f(x: Any) -> float:
        x = np.clip(np.asarray(x, float), lo, hi)
        key = tuple(round(float(v), 4) for v in x)
        if key not in cache:
            params = {**fixed, **dict(zip(names, key, strict=True))}
            cache[key] = run.evaluate("A", params, jump_seeds=run.args.jump_seeds)["loss"]
        return cache[key]

    # initial simplex: 25 % of each range from the start
    simplex = [x0] + [x0 + np.eye(len(x0))[i] * 0.25 * (hi - lo)[i] for i in range(len(x0))]
    minimize(f, x0, method="Nelder-Mead", bounds=list(zip(lo, hi, strict=True)),
             options={"maxfev": run.args.stage_a_evals, "initial_simplex": np.array(simplex),
                      "xatol": 0.005, "fatol": 0.05})
    ranked = sorted((p for p in run.points if p["stage"] == "A"), key=lambda p: p["loss"])
    out: list[dict[str, float]] = []
    for p in ranked:  # distinct points only (a clipped simplex can repeat one)
        c = {k: v for k, v in p["params"].items() if k in names}
        if c not in out:
            out.append(c)
    return out[:run.args.stage_b_top]


def stage_b(run: Runner, candidates: Sequence[dict[str, float]]) -> dict[str, float]:
    """The stated grid STAGE_B_GRID of the impulse scale on the training seeds, for each
    of stage A's candidates; returns the params of the lowest total loss."""
    for fixed in candidates:
        for v in run.args.stage_b_grid:
            run.evaluate("B", {**fixed, STAGE_B_KEY: v}, jump_seeds=run.args.jump_seeds,
                         hop_seeds=TRAIN_SEEDS[:run.args.hop_seeds])
    best = min((p for p in run.points if p["stage"] == "B"), key=lambda p: p["loss"])
    return dict(best["params"])


def targets_table(h: dict[str, Any], js: dict[str, Any]) -> list[str]:
    j1, j2 = js.get("jump1", {}), js.get("jump2", {})

    def f3(x: Any) -> str:
        return "-" if x is None else f"{float(x):.3f}"

    rows = ["| target | wanted | held-out |", "|---|---|---|",
            f"| 1 m jump true rise (mean of {j1.get('n')}) | 0.73 ± 0.07 m | "
            f"{f3(j1.get('rise_true_m'))} m |",
            f"| 1 m jump true take-off | ≈ 0.90 m | {f3(j1.get('takeoff_true_m'))} m |",
            f"| 1 m jump lands and sits | ≥ 12 of 16 | {j1.get('sat')} of {j1.get('n')} |",
            f"| 2 m jump true rise (mean of {j2.get('n')}) | 1.59 ± 0.10 m | "
            f"{f3(j2.get('rise_true_m'))} m |",
            f"| 2 m jump sensed rise | true ± 0.03 m | {f3(j2.get('rise_sensed_m'))} m |",
            f"| 2 m jump take-off in the T265's frame | 0.57 ± 0.05 m | "
            f"{f3(j2.get('takeoff_t265_m'))} m (the estimator's CoG: "
            f"{f3(j2.get('takeoff_sensed_m'))} m) |"]
    if h:
        rows += [f"| hop counts | Table II {', '.join(map(str, PAPER_HOPS))} | "
                 f"{', '.join(map(str, h['counts']))} |",
                 f"| median | 2 ± 1 | {h['median']:g} |",
                 f"| ≥ 5 hops | 3-9 of 16 | {h['ge5']} |",
                 f"| distinct counts | ≥ 4 | {h['distinct']} |",
                 f"| trials with 3-6 hops | ≥ 2 | {h['n_3_to_6']} |",
                 f"| Cramér-von Mises 2-sample vs Table II | p ≥ 0.05 | "
                 f"p = {h['cvm_pvalue']:.3f} (T = {h['cvm_statistic']:.3f}) |",
                 f"| Anderson-Darling k-sample (midrank) | p ≥ 0.05 | "
                 f"p = {h['ad_pvalue']:.3f} (scipy clips to 0.001-0.25) |",
                 f"| energy distance to Table II | (the fit's loss) | "
                 f"{h['energy_distance']:.3f} |",
                 f"| end reasons | mostly horizontal speed / joint range | "
                 f"{', '.join(f'{k}: {v}' for k, v in sorted(h['end_reasons'].items()))} |"]
        sv = h["survivors"]
        if sv:
            worst = min(s["worst_ratio"] for s in sv)
            best = max(s["best_ratio"] for s in sv)
            rows.append(f"| surviving trials: every hop's true jump / the first | "
                        f"0.8-1.2 | {worst:.2f}-{best:.2f} ({len(sv)} trials) |")
    return rows


def markdown(result: dict[str, Any]) -> str:
    lines = ["# plant=lab fit", "",
             f"Command: `{result['command']}`; wall time {result['wall_time_s']} s "
             f"({result['n_points']} points, {result['n_trials']} trials); base overrides "
             f"`{' '.join(result['base_overrides'])}`.", "",
             "## Best point", "", "| parameter | value |", "|---|---|"]
    lines += [f"| `{k}` | {v:.4g} |" for k, v in result["best"].items()]
    ho = result.get("heldout")
    if ho:
        lines += ["", f"## Held-out (seeds {ho['hop_seeds'][0]}-{ho['hop_seeds'][-1]})", ""]
        lines += targets_table(ho["hops"], ho["jumps"])
        if ho["hops"]:
            lines += ["", "| seed | hops | end reason |", "|---|---|---|"]
            for s, c, r in zip(ho["hops"]["seeds"], ho["hops"]["counts"], ho["hops"]["reasons"],
                               strict=True):
                lines.append(f"| {s} | {c} | {r[:120]} |")
    lines += ["", "## Every point", "",
              "| point | stage | parameters | loss | measured |", "|---|---|---|---|---|"]
    for p in result["points"]:
        lines.append(f"| {p['point']} | {p['stage']} | {_fmt(p['params'])} | {p['loss']:.3f} | "
                     f"{_brief(p)} |")
    return "\n".join(lines) + "\n"


def _echo(msg: str) -> None:
    print(msg, flush=True)


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad value list {text!r}: expected a,b,c") from None


def _seeds(text: str) -> tuple[int, ...]:
    try:
        if "-" in text:
            a, b = text.split("-", 1)
            return tuple(range(int(a), int(b) + 1))
        return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad seed list {text!r}: expected A-B or a,b,c") from None


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m ramiel_lab_analysis.fit_lab_plant",
        description="Fit plant=lab's friction and cable-disturbance parameters to the "
                    "paper's Sec. V by simulated trials (stage A: bounded Nelder-Mead on "
                    "the jumps; stage B: a grid on the hop-count distribution; then the "
                    "held-out seeds).")
    ap.add_argument("--set", action="append", default=list(BASE_OVERRIDES),
                    metavar="OVERRIDE",
                    help="config overrides for every trial, after the base "
                         f"{' '.join(BASE_OVERRIDES)} (the paper's energy shaping as we "
                         "read it: docs/plant.md §5)")
    ap.add_argument("--jump-seeds", type=_seeds, default=(0, 1),
                    help="training seeds of the high jumps (0,1)")
    ap.add_argument("--hop-seeds", type=int, default=16, help="training hop seeds 0..N-1 (16)")
    ap.add_argument("--stage-a-evals", type=int, default=12,
                    help="Nelder-Mead evaluations of stage A (12)")
    ap.add_argument("--stage-b-top", type=int, default=3,
                    help="stage A's best points that stage B tries "
                         "(3; docs/plant.md §5: how 3 was chosen)")
    ap.add_argument("--stage-b-grid", type=_floats,
                    default=STAGE_B_GRID, help="impulse scales of stage B, N s")
    ap.add_argument("--heldout-seeds", type=_seeds, default=HELDOUT_SEEDS,
                    help="held-out seeds (100-115)")
    ap.add_argument("--heldout-only", action="store_true",
                    help="only evaluate the preset as committed on the held-out seeds")
    ap.add_argument("--workers", type=int, default=2, help="parallel trial processes (2)")
    ap.add_argument("--out", type=Path, default=Path("fit_lab_plant"),
                    help="folder for fit_points.csv/.json, fit_lab_plant.json/.md")
    args = ap.parse_args(argv)
    if args.workers < 1 or args.stage_a_evals < 0 or not 0 < args.hop_seeds <= 16 \
            or args.stage_b_top < 1:
        ap.error("--workers >= 1, --stage-a-evals >= 0, --hop-seeds in 1..16, "
                 "--stage-b-top >= 1")
    lo_b, hi_b = STAGE_B_BOUNDS
    if any(not lo_b <= v <= hi_b for v in args.stage_b_grid):
        ap.error(f"--stage-b-grid values must lie in [{lo_b}, {hi_b}] N s")
    args.out.mkdir(parents=True, exist_ok=True)
    tmp = tempfile.TemporaryDirectory(prefix="fit_lab_plant_")
    t0 = time.monotonic()
    ctx = mp.get_context("spawn")  # fresh interpreters: no forked MuJoCo/hydra state
    pool = ctx.Pool(args.workers) if args.workers > 1 else None
    run = Runner(args, Path(tmp.name), pool)
    try:
        best: dict[str, float] = {}
        if not args.heldout_only:
            start_b = {STAGE_B_KEY: args.stage_b_grid[len(args.stage_b_grid) // 2]}
            best = stage_b(run, stage_a(run, start_b))
        ho = run.evaluate("heldout", best, jump_seeds=args.heldout_seeds,
                          jump2_seeds=args.heldout_seeds[:4], hop_seeds=args.heldout_seeds)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    result = {
        "command": "python -m ramiel_lab_analysis.fit_lab_plant "
                   + " ".join(sys.argv[1:] if argv is None else argv),
        "base_overrides": args.set, "wall_time_s": round(time.monotonic() - t0, 1),
        "stage_a_space": [list(b) for b in STAGE_A],
        "stage_b": {"key": STAGE_B_KEY, "grid": list(args.stage_b_grid), "top": args.stage_b_top,
                    "bounds": list(STAGE_B_BOUNDS)},
        "train_seeds": {"jumps": list(args.jump_seeds),
                        "hops": list(TRAIN_SEEDS[:args.hop_seeds])},
        "paper": {"jump_targets_m": {str(k): v for k, v in JUMP_TARGETS_M.items()},
                  "hop_counts": PAPER_HOPS},
        "best": best, "n_points": len(run.points),
        "n_trials": sum(len(p["trials"]) for p in run.points),
        "heldout": {"hop_seeds": list(args.heldout_seeds), "hops": ho["hops"],
                    "jumps": ho["jumps"], "loss": ho["loss"]},
        "points": run.points,
    }
    (args.out / "fit_lab_plant.json").write_text(json.dumps(result, indent=1, default=str))
    md = markdown(result)
    (args.out / "fit_lab_plant.md").write_text(md)
    print(md)
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
