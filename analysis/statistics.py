"""Series statistics: location/spread, bootstrap and Wilson intervals, two-sample tests.

Every interval is computed by SciPy, reproducibly:

* bootstrap intervals (mean, median, difference of means): ``scipy.stats.bootstrap``,
  method ``percentile`` by default (defined for tied integer data such as hop counts, where
  BCa's jackknife acceleration is 0/0 for the median), ``n_resamples`` 9999, and a fresh
  ``numpy.random.default_rng(seed)`` (seed 0) for *each* interval, so an interval does not
  depend on what else was computed (the same inputs, seed and SciPy version give the same
  digits);
* the share of trials at or above a threshold: the Wilson score interval,
  ``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``;
* Mann–Whitney U (two-sided, ``scipy.stats.mannwhitneyu``): ``exact`` when a sample has
  ≤ 8 values and there are no ties, a permutation test (``scipy.stats.PermutationMethod``;
  every split enumerated when there are at most ``n_resamples`` of them, else
  ``n_resamples`` random splits from the seed) when a sample is that small and there are
  ties — hop counts are integers and tie a lot, and the normal approximation is poor there
  — and the normal approximation with continuity correction otherwise.

``std`` is the sample standard deviation (``ddof=1``; undefined for one value).
"""

from __future__ import annotations

import inspect
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
import scipy.stats as st

__all__ = [
    "BOOTSTRAP_METHODS",
    "BootstrapSettings",
    "bootstrap_ci",
    "bootstrap_diff_ci",
    "describe",
    "mann_whitney",
    "mwu_method",
    "share_at_least",
    "wilson_ci",
]

Statistic = Literal["mean", "median"]
BOOTSTRAP_METHODS = ("percentile", "basic", "BCa")
_STATS: dict[str, Callable[..., Any]] = {"mean": np.mean, "median": np.median}


@dataclass(frozen=True)
class BootstrapSettings:
    """How every bootstrap interval and permutation test is computed."""

    n_resamples: int = 9999
    seed: int = 0
    method: str = "percentile"  # one of BOOTSTRAP_METHODS
    confidence_level: float = 0.95

    def __post_init__(self) -> None:
        if self.method not in BOOTSTRAP_METHODS:
            raise ValueError(f"bootstrap method {self.method!r}; valid: "
                             f"{', '.join(BOOTSTRAP_METHODS)}")
        if self.n_resamples < 1 or not 0 < self.confidence_level < 1:
            raise ValueError("n_resamples must be >= 1 and confidence_level in (0, 1)")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self) | {"implementation": "scipy.stats.bootstrap"}


_DEFAULT = BootstrapSettings()
# SciPy >= 1.15 names the generator argument ``rng``; older releases ``random_state``.
_RNG_KW = "rng" if "rng" in inspect.signature(st.bootstrap).parameters else "random_state"


def _rng(seed: int) -> dict[str, np.random.Generator]:
    return {_RNG_KW: np.random.default_rng(seed)}


def _values(values: Sequence[float] | np.ndarray) -> np.ndarray:
    x = np.asarray([v for v in values if v is not None], dtype=float)
    return x[np.isfinite(x)]


def _num(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def describe(values: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """n, mean, median, std (sample, ddof=1), min, max of the finite values (None if n=0;
    std None if n<2)."""
    x = _values(values)
    n = len(x)
    if n == 0:
        return {"n": 0, "mean": None, "median": None, "std": None, "min": None, "max": None}
    return {"n": n, "mean": float(np.mean(x)), "median": float(np.median(x)),
            "std": float(np.std(x, ddof=1)) if n > 1 else None,
            "min": float(np.min(x)), "max": float(np.max(x))}


def _interval(run: Callable[[], Any], degenerate: bool) -> dict[str, Any]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # DegenerateDataWarning: reported as a note
        res = run()
    lo, hi = _num(res.confidence_interval.low), _num(res.confidence_interval.high)
    if lo is None or hi is None:
        return {"low": None, "high": None, "note": "undefined for these data"}
    return {"low": lo, "high": hi, "note": "all equal" if degenerate else None}


def bootstrap_ci(values: Sequence[float] | np.ndarray, statistic: Statistic,
                 settings: BootstrapSettings = _DEFAULT) -> dict[str, Any]:
    """``{"low", "high", "note"}``: bootstrap interval of the mean or median.
    None bounds (with a note) for fewer than two values or where the method is undefined."""
    x = _values(values)
    if len(x) < 2:
        return {"low": None, "high": None, "note": "n < 2"}
    fn = _STATS[statistic]
    return _interval(lambda: st.bootstrap(
        (x,), fn, n_resamples=settings.n_resamples, method=settings.method,
        confidence_level=settings.confidence_level, vectorized=True,
        **_rng(settings.seed)), bool(np.all(x == x[0])))


def _mean_diff(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(a, axis=axis) - np.mean(b, axis=axis)


def bootstrap_diff_ci(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
                      settings: BootstrapSettings = _DEFAULT) -> dict[str, Any]:
    """Bootstrap interval of mean(a) − mean(b) (independent samples, each resampled)."""
    x, y = _values(a), _values(b)
    if len(x) < 2 or len(y) < 2:
        return {"low": None, "high": None, "note": "each side needs n ≥ 2"}
    degenerate = bool(np.all(x == x[0]) and np.all(y == y[0]))
    return _interval(lambda: st.bootstrap(
        (x, y), _mean_diff, n_resamples=settings.n_resamples, method=settings.method,
        confidence_level=settings.confidence_level, vectorized=True, paired=False,
        **_rng(settings.seed)), degenerate)


def wilson_ci(k: int, n: int, confidence_level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of k successes in n trials (SciPy's binomtest)."""
    ci = st.binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence_level,
                                                     method="wilson")
    return float(ci.low), float(ci.high)


def share_at_least(values: Sequence[float] | np.ndarray, threshold: float,
                   confidence_level: float = 0.95) -> dict[str, Any]:
    """How many values are ≥ threshold, the share, and its Wilson interval."""
    x = _values(values)
    n = len(x)
    k = int(np.sum(x >= threshold))
    if n == 0:
        return {"threshold": threshold, "at_least": 0, "n": 0, "share": None,
                "wilson_low": None, "wilson_high": None}
    lo, hi = wilson_ci(k, n, confidence_level)
    return {"threshold": threshold, "at_least": k, "n": n, "share": k / n,
            "wilson_low": lo, "wilson_high": hi}


def mwu_method(n1: int, n2: int, ties: bool, n_resamples: int) -> str:
    """Which Mann–Whitney p-value :func:`mann_whitney` computes (see the module doc):
    ``exact``, ``permutation-exact``, ``permutation-random`` or ``asymptotic``."""
    if n1 > 8 and n2 > 8:
        return "asymptotic"
    if not ties:
        return "exact"
    return "permutation-exact" if math.comb(n1 + n2, n1) <= n_resamples \
        else "permutation-random"


def mann_whitney(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
                 settings: BootstrapSettings = _DEFAULT) -> dict[str, Any]:
    """Two-sided Mann–Whitney U: ``{"u", "p", "method"}`` (U of the first sample)."""
    x, y = _values(a), _values(b)
    if len(x) == 0 or len(y) == 0:
        return {"u": None, "p": None, "method": None, "note": "a side has no values"}
    both = np.concatenate([x, y])
    ties = len(np.unique(both)) < len(both)
    method = mwu_method(len(x), len(y), ties, settings.n_resamples)
    arg: Any = method
    if method.startswith("permutation"):
        arg = st.PermutationMethod(n_resamples=settings.n_resamples, **_rng(settings.seed))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = st.mannwhitneyu(x, y, alternative="two-sided", method=arg)
    return {"u": _num(res.statistic), "p": _num(res.pvalue), "method": method,
            "note": None if _num(res.pvalue) is not None else "undefined for these data"}
