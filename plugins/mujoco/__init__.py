"""MuJoCo simulation backend for RAMIEL (entry point ``mujoco``)."""

from .backend import MujocoBackend
from .config import MujocoBackendConfig

__all__ = ["MujocoBackend", "MujocoBackendConfig"]
