"""Schema of the ``controller`` config group: one controller for every backend.

``conf/controller/default.yaml`` holds the pipeline settings (tension QP, pretension,
stale-calibration threshold) and pulls the phase controllers' gains from two nested
groups: ``controller/stand`` (:mod:`ramiel_lab.control.stand`) and ``controller/hop``
(:mod:`ramiel_lab.control.hopping`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING

from ..calibration import STALE_RESIDUAL_M
from .tension import TensionQPConfig


@dataclass
class ControllerConfig:
    qp: TensionQPConfig = field(default_factory=TensionQPConfig)
    pretension_n: float = 5.0  # every wire, seated, before the estimator starts
    pretension_s: float = 0.4
    stale_residual_m: float = STALE_RESIDUAL_M  # RMS misfit of six lengths to one pose
    stand: Any = MISSING  # controller/stand/*.yaml
    hop: Any = MISSING  # controller/hop/*.yaml


def register(cs: Any) -> None:
    cs.store(group="controller", name="base_controller", node=ControllerConfig)
    from .hopping import HopGains
    from .stand import StandGains

    cs.store(group="controller/stand", name="base_stand", node=StandGains)
    cs.store(group="controller/hop", name="base_hop", node=HopGains)
