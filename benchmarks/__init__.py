"""Micro-benchmarks, run with ``python -m benchmarks`` (``make bench``).

Each ``bench_*.py`` module in this package defines ``run() -> list[Row]`` (or tuples
``(name, median_us, p99_us, n)``) and may define ``notes() -> list[str]`` for derived
figures measured in the same run (ratios, targets). The runner discovers them.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np


class Row(NamedTuple):
    name: str
    median_us: float
    p99_us: float
    n: int


def time_calls(fn: Callable[..., object], args: Sequence[tuple], warmup: int = 50) -> np.ndarray:
    """Wall time of ``fn(*a)`` for each ``a`` in ``args`` [µs], after ``warmup`` calls."""
    for a in list(args)[:warmup]:
        fn(*a)
    out = np.empty(len(args))
    clock = time.perf_counter_ns
    for i, a in enumerate(args):
        t0 = clock()
        fn(*a)
        out[i] = clock() - t0
    return out / 1e3


def row(name: str, samples_us: np.ndarray) -> Row:
    return Row(name, float(np.median(samples_us)), float(np.percentile(samples_us, 99)),
               len(samples_us))
