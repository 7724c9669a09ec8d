"""The config layer: every structured-config schema, and the one place they are registered.

The schemas themselves live in leaf modules that import nothing of the code that uses
them: :mod:`ramiel_lab.schemas` (robot, top level, trial/backend bases, and
:func:`as_dataclass`), :mod:`ramiel_lab.estimation.schemas` (estimator) and
:mod:`ramiel_lab.control.schemas` (controller, tension QP, stand and hop gains). This module
re-exports them under the names plugins use (``ramiel_lab.config.TrialConfig``,
``BackendConfig``) and stores them in Hydra's ConfigStore (:func:`register_schemas`; the
plugins' schemas are stored next to them by :func:`ramiel_lab.registry.register_all_configs`).
The library's own modules import their schema from its leaf, never from here (this module
imports the control and estimation packages).
"""

from __future__ import annotations

from hydra.core.config_store import ConfigStore

from .control.schemas import ControllerConfig, HopGains, StandGains, TensionQPConfig
from .estimation.schemas import EstimatorConfig
from .schemas import (
    STALE_RESIDUAL_M,
    BackendConfig,
    BodyConfig,
    GimbalConfig,
    InstanceConfig,
    LandingLegConfig,
    LegConfig,
    MotorConfig,
    PlantConfig,
    RamielConfig,
    RobotConfig,
    TrialConfig,
    WireConfig,
    WireMaterialConfig,
    as_dataclass,
)

__all__ = [
    "STALE_RESIDUAL_M",
    "BackendConfig",
    "BodyConfig",
    "ControllerConfig",
    "EstimatorConfig",
    "GimbalConfig",
    "HopGains",
    "InstanceConfig",
    "LandingLegConfig",
    "LegConfig",
    "MotorConfig",
    "PlantConfig",
    "RamielConfig",
    "RobotConfig",
    "StandGains",
    "TensionQPConfig",
    "TrialConfig",
    "WireConfig",
    "WireMaterialConfig",
    "as_dataclass",
    "register_schemas",
]


def register_schemas() -> None:
    """Store the core schemas; plugin schemas are stored by the registry."""
    cs = ConfigStore.instance()
    cs.store(name="ramiel_schema", node=RamielConfig)
    cs.store(group="robot", name="base_robot", node=RobotConfig)
    cs.store(group="estimator", name="base_estimator", node=EstimatorConfig)
    cs.store(group="controller", name="base_controller", node=ControllerConfig)
    cs.store(group="plant", name="base_plant", node=PlantConfig)
    cs.store(group="controller/stand", name="base_stand", node=StandGains)
    cs.store(group="controller/hop", name="base_hop", node=HopGains)
