"""The Hydra application behind ``ramiel-lab run`` (single runs and ``-m`` series)."""

from __future__ import annotations

import sys
from pathlib import Path

import click
import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, open_dict

from .cli import _fail
from .errors import RamielError
from .registry import register_all_configs
from .runner import register_resolvers, run_trial

register_all_configs()
register_resolvers()


def print_result(result) -> None:
    s = result.summary
    parts = [f"status={s['status']}"]
    if s.get("status_reason"):
        parts.append(f"({s['status_reason']})")
    if s.get("hop_count") is not None:
        parts.append(f"hops={s['hop_count']}")
    if s.get("cog_jump_height_m") is not None:
        parts.append(f"best CoG jump={s['cog_jump_height_m']:.3f} m")
    parts.append(f"trial time {s['duration_s']:.2f} s, wall {s['wall_time_s']:.1f} s")
    click.echo(f"{s['trial']} on {s['backend']}: " + " ".join(parts))
    click.echo(f"results: {result.run_dir}")


@hydra.main(config_path="pkg://ramiel_lab_conf", config_name="config", version_base="1.3")
def hydra_main(cfg: DictConfig) -> None:
    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    if hc.mode == RunMode.MULTIRUN and cfg.series_id is None:
        with open_dict(cfg):
            cfg.series_id = Path(hc.sweep.dir).name
    try:
        result = run_trial(cfg, run_dir, echo=click.echo)
    except RamielError as e:
        _fail(str(e), e.exit_code)
    print_result(result)
    if result.interrupted:  # Ctrl-C also ends a series
        sys.exit(130)
    if result.refused:
        sys.exit(2)
