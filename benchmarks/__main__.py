"""``python -m benchmarks [NAME ...]``: run every ``bench_*`` module (or the named ones)
and print one Markdown table plus the machine it ran on."""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import platform
import sys
import traceback

import numpy as np

import benchmarks

from . import Row


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine_lines() -> list[str]:
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        usable = os.cpu_count()
    return [
        f"- CPU: {_cpu_model()}",
        f"- cores: {os.cpu_count()} logical ({usable} usable by this process)",
        f"- python: {platform.python_version()} ({platform.python_implementation()}), "
        f"{platform.system()} {platform.release()}",
        f"- numpy: {np.__version__}",
    ]


def discover() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__)
                  if m.name.startswith("bench_"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    ap.add_argument("names", nargs="*", help="bench modules to run (default: all), "
                    "e.g. tension or bench_tension")
    args = ap.parse_args(argv)
    found = discover()
    wanted = [n if n.startswith("bench_") else f"bench_{n}" for n in args.names] or found
    unknown = [n for n in wanted if n not in found]
    if unknown:
        print(f"unknown benchmark(s) {unknown}; available: {found}", file=sys.stderr)
        return 2

    rows: list[tuple[str, Row]] = []
    notes: list[str] = []
    failed = 0
    for name in wanted:
        try:
            mod = importlib.import_module(f"benchmarks.{name}")
            for r in mod.run():
                rows.append((name.removeprefix("bench_"), Row(*r)))
            if hasattr(mod, "notes"):
                notes += [f"- {name.removeprefix('bench_')}: {n}" for n in mod.notes()]
        except Exception:  # one broken benchmark must not hide the others
            failed += 1
            print(f"benchmark {name} failed:\n{traceback.format_exc()}", file=sys.stderr)

    print("| suite | benchmark | median [µs] | p99 [µs] | n |")
    print("|---|---|---:|---:|---:|")
    for suite, r in rows:
        print(f"| {suite} | {r.name} | {r.median_us:.2f} | {r.p99_us:.2f} | {r.n} |")
    if notes:
        print()
        print("\n".join(notes))
    print()
    print("Machine:")
    print("\n".join(machine_lines()))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
