"""Per-module table of a mutmut run: reads `mutmut results --all True` on stdin.

Score = killed / all mutants of the module: survivors, timeouts and mutants that no test
calls ("no tests") all count against it (docs/testing.md).
"""

from __future__ import annotations

import collections
import re
import sys

COLUMNS = ["killed", "survived", "timeout", "no tests"]
# "    ramiel_lab.kinematics.xǁWireKinematicsǁlengths__mutmut_3: killed"
# "    ramiel_lab.control.tension.x__cfg_get__mutmut_1: survived"
LINE = re.compile(r"\s*(?P<module>\S+?)\.x[_ǁ]\S*__mutmut_\d+: (?P<status>.+)$")


def main() -> int:
    counts: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    for line in sys.stdin:
        m = LINE.match(line)
        if m:
            counts[m["module"]][m["status"].strip()] += 1
    head = f"{'module':30s} {'total':>6s} " + " ".join(f"{c:>9s}" for c in COLUMNS)
    print(head + f" {'other':>6s} {'score':>7s}")
    for module, c in sorted(counts.items()):
        total = sum(c.values())
        other = total - sum(c[k] for k in COLUMNS)
        row = f"{module:30s} {total:6d} " + " ".join(f"{c[k]:9d}" for k in COLUMNS)
        print(row + f" {other:6d} {100.0 * c['killed'] / total:6.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
