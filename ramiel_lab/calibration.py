"""Calibration records: the paper's jig routine result, stored once, used by every trial.

A record holds, per wire, the encoder winding length at which the wire stopped being
loose with the joints fixed at the jig pose (the wire's *initial length*), and g(q_jig),
the wire path length there. During trials the path length follows from the encoder:

    l_i = g_i(q_jig) - (winding_i - winding_i_at_jig)       (winding in = path shorter)

Layout under the results root::

    calibrations/<calibration_id>.json        the record
    calibrations/latest-<instance_key>.json   pointer: latest record of that robot instance
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from .errors import CalibrationError
from .robot import N_WIRES
from .schemas import STALE_RESIDUAL_M  # noqa: F401 - re-exported; the config default too

SCHEMA_VERSION = 1


@dataclass
class Calibration:
    calibration_id: str
    created_utc: str
    backend: str
    robot: str
    instance_key: str
    jig_pose: list[float]  # roll [rad], pitch [rad], slide [m]
    winding_at_jig_m: list[float]  # initial length per wire (encoder winding, taut at jig)
    wire_path_at_jig_m: list[float]  # g(q_jig)
    residual_m: list[float]  # g(q_fit) - l at the check pose (see trial), per wire
    check_pose: Optional[list[float]] = None
    check_pose_recovered: Optional[list[float]] = None
    truth_error_m: Optional[list[float]] = None  # simulation: initial length - truth
    criterion: dict[str, Any] = field(default_factory=dict)
    trial_dir: Optional[str] = None
    schema_version: int = SCHEMA_VERSION

    # ---- use ------------------------------------------------------------------------
    def wire_lengths(self, winding_m: np.ndarray) -> np.ndarray:
        return np.asarray(self.wire_path_at_jig_m) - (np.asarray(winding_m)
                                                     - np.asarray(self.winding_at_jig_m))

    @staticmethod
    def wire_speeds(winding_speed_mps: np.ndarray) -> np.ndarray:
        return -np.asarray(winding_speed_mps)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    @staticmethod
    def from_file(path: Path) -> "Calibration":
        path = Path(path)
        if path.is_dir():
            path = path / "calibration.json"
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise CalibrationError(f"calibration file not found: {path}") from None
        except (OSError, ValueError) as e:
            raise CalibrationError(f"malformed calibration file {path}: {e}") from None
        try:
            cal = Calibration(**data)
            for name in ("winding_at_jig_m", "wire_path_at_jig_m"):
                arr = np.asarray(getattr(cal, name), dtype=float)
                if arr.shape != (N_WIRES,) or not np.all(np.isfinite(arr)):
                    raise ValueError(f"{name} must be {N_WIRES} finite numbers")
            if np.asarray(cal.jig_pose, dtype=float).shape != (3,):
                raise ValueError("jig_pose must be 3 numbers")
        except (TypeError, ValueError) as e:
            raise CalibrationError(f"malformed calibration file {path}: {e}") from None
        return cal


def _safe(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", key)


def calibrations_dir(results_dir: Path) -> Path:
    return Path(results_dir) / "calibrations"


def save(cal: Calibration, results_dir: Path) -> Path:
    """Write the record and move this instance's ``latest`` pointer to it (atomically)."""
    d = calibrations_dir(results_dir)
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{_safe(cal.calibration_id)}.json"
    _atomic_write(path, cal.to_json())
    pointer = {"calibration_id": cal.calibration_id, "path": path.name,
               "instance_key": cal.instance_key}
    _atomic_write(d / f"latest-{_safe(cal.instance_key)}.json", json.dumps(pointer, indent=2))
    return path


def find_latest(results_dir: Path, instance_key: str) -> Optional[Calibration]:
    pointer = calibrations_dir(results_dir) / f"latest-{_safe(instance_key)}.json"
    if not pointer.exists():
        return None
    try:
        target = json.loads(pointer.read_text())["path"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CalibrationError(f"malformed calibration pointer {pointer}: {e}") from None
    return Calibration.from_file(pointer.parent / target)


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
