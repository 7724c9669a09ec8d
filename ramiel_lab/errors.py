"""One exception tree for the whole lab (modelled on python-can's ``CanError``).

``RamielError``
├── ``ConfigError``        bad user input: config key, value, override, file  → exit 2
│   └── ``CalibrationError``  missing, malformed or mismatched calibration
├── ``PluginError``        a backend/trial plugin cannot be found or loaded    → exit 2
├── ``Interrupted``        Ctrl-C outside a trial loop                          → exit 130
└── ``BackendError``       anything the robot (or simulator) side reports
    ├── ``BackendStateError``  lifecycle misuse (command before enable, ...)
    └── ``BackendFault``       hardware/simulation fault: the robot was made limp
"""

from __future__ import annotations


class RamielError(Exception):
    """Base class of every error ramiel-lab raises on purpose."""

    exit_code: int = 1


class ConfigError(RamielError):
    """The user's configuration, override or input file is wrong."""

    exit_code = 2


class CalibrationError(ConfigError):
    """A calibration record is missing, malformed or does not fit the robot."""


class Interrupted(RamielError):
    """The operator stopped the run (Ctrl-C / SIGTERM) outside a trial's own loop."""

    exit_code = 130


class PluginError(RamielError):
    """A plugin could not be found or loaded."""

    exit_code = 2


class BackendError(RamielError):
    """Raised by backends."""


class BackendStateError(BackendError):
    """A backend method was called in the wrong lifecycle state."""


class BackendFault(BackendError):
    """The robot or simulator reported a fault; the drives have been disabled."""
