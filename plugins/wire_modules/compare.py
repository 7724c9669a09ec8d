"""The same trial on backend=mujoco and on backend=wire_modules (the emulator), per seed:
hop count and best CoG jump height of each, one JSON line per seed.

    python -m ramiel_lab_plugins.wire_modules.compare PLANT TRIAL SEEDS [OVERRIDES...]
    python -m ramiel_lab_plugins.wire_modules.compare ideal continuous_hop 0,1,2,3
    python -m ramiel_lab_plugins.wire_modules.compare lab continuous_hop 0,1,2,3,4,5,6,7

Results go to ``/tmp/wire-compare/runs-<plant>-<trial>`` (``RESULTS`` env to change).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path


def main(argv: list[str]) -> None:
    from ramiel_lab.runner import compose_config, run_trial

    plant, trial, seeds, extra = argv[0], argv[1], [int(x) for x in argv[2].split(",")], argv[3:]
    root = Path(os.environ.get("RESULTS", "/tmp/wire-compare")) / f"runs-{plant}-{trial}"
    for seed in seeds:
        row = {}
        for be in ("mujoco", "wire_modules"):
            ov = [f"trial={trial}", f"backend={be}", f"plant={plant}", f"seed={seed}",
                  f"results_dir={root}", *extra]
            if be == "wire_modules":
                ov.append("backend.interface=virtual")
            s = run_trial(compose_config(ov), echo=lambda _m: None).summary
            row[be] = {"status": s["status"], "hops": s["hop_count"],
                       "jump": s["cog_jump_height_m"], "wall": s["wall_time_s"]}
        print(json.dumps({"plant": plant, "trial": trial, "seed": seed, **row}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
