"""The real robot over CAN (python-can), and an emulator of its wire modules (entry point
``wire_modules``). The protocol: ``ramiel_wire_modules.dbc`` and README.md here."""

from .backend import WireModulesBackend
from .config import WireModulesBackendConfig

__all__ = ["WireModulesBackend", "WireModulesBackendConfig"]
