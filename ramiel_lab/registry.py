"""Plugin discovery: backends and trials come only from entry points.

Groups: ``ramiel_lab.backends`` (name → :class:`ramiel_lab.backend.Backend` subclass) and
``ramiel_lab.trials`` (name → :class:`ramiel_lab.trial.Trial` subclass). A lab adds its
own from its own package by declaring entry points in these groups. Each plugin class
carries a ``config_schema`` dataclass, stored in Hydra's ConfigStore as
``<group>/base_<name>`` (the YAML in ``conf/<group>/<name>.yaml`` inherits it); a plugin
without a YAML file gets its schema stored as ``<group>/<name>`` directly.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from .errors import PluginError

BACKEND_GROUP = "ramiel_lab.backends"
TRIAL_GROUP = "ramiel_lab.trials"
_CONFIG_GROUP = {BACKEND_GROUP: "backend", TRIAL_GROUP: "trial"}


@dataclass(frozen=True)
class PluginInfo:
    name: str
    group: str
    target: str  # module:attr
    distribution: str
    version: str
    location: str


def _eps(group: str) -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=group)}


def available(group: str) -> list[str]:
    return sorted(_eps(group))


def info(group: str) -> list[PluginInfo]:
    out = []
    for name, ep in sorted(_eps(group).items()):
        dist = ep.dist
        location = ""
        if dist is not None:
            try:
                location = str(dist.locate_file(""))
            except Exception:  # noqa: BLE001  # pragma: no cover - exotic distributions
                location = "?"
        out.append(PluginInfo(name, group, ep.value, dist.name if dist else "?",
                              dist.version if dist else "?", location))
    return out


@functools.cache
def load(group: str, name: str) -> Any:
    eps = _eps(group)
    if name not in eps:
        kind = _CONFIG_GROUP.get(group, group)
        raise PluginError(f"unknown {kind} {name!r}; installed: {', '.join(sorted(eps)) or 'none'}")
    try:
        return eps[name].load()
    except Exception as e:  # a broken third-party plugin must not take the CLI down
        raise PluginError(f"{_CONFIG_GROUP.get(group, group)} plugin {name!r} "
                          f"({eps[name].value}) failed to load: {e}") from e


def load_backend(name: str) -> Any:
    return load(BACKEND_GROUP, name)


def load_trial(name: str) -> Any:
    return load(TRIAL_GROUP, name)


def _has_yaml(config_group: str, name: str) -> bool:
    try:
        return resources.files("ramiel_lab_conf").joinpath(config_group, f"{name}.yaml").is_file()
    except ModuleNotFoundError:  # pragma: no cover
        return False


_stored: set[tuple[str, str]] = set()  # (entry-point group, plugin name) in the ConfigStore
_core_stored = False


@functools.cache
def register_all_configs() -> list[str]:
    """Store core and plugin schemas in the ConfigStore. Returns load errors (not fatal:
    a broken plugin only fails when it is chosen)."""
    return register_configs(None)


def register_configs(only: dict[str, str] | None) -> list[str]:
    """Store the core schemas and the schemas of the plugins ``only`` names (config group
    -> plugin name, e.g. ``{"trial": "continuous_hop", "backend": "mujoco"}``), or of
    every installed plugin (``None``). ``ramiel-lab run`` stores only the chosen ones:
    importing the others (their modules and libraries, e.g. python-can for the wire
    modules) is start-up time the run does not need. Returns load errors."""
    global _core_stored
    from hydra.core.config_store import ConfigStore

    if not _core_stored:
        from .config import register_schemas

        register_schemas()
        _core_stored = True
    cs = ConfigStore.instance()
    errors = []
    for group, config_group in _CONFIG_GROUP.items():
        names = available(group) if only is None else \
            [n for n in (only.get(config_group),) if n is not None and n in _eps(group)]
        for name in names:
            if (group, name) in _stored:
                continue
            try:
                cls = load(group, name)
            except PluginError as e:
                errors.append(str(e))
                continue
            _stored.add((group, name))
            schema = getattr(cls, "config_schema", None)
            if schema is None:
                continue
            cs.store(group=config_group, name=f"base_{name}", node=schema)
            if not _has_yaml(config_group, name):
                cs.store(group=config_group, name=name, node=schema)
    return errors
