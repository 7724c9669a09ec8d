"""Calibration records: the paper's jig routine result, stored once, used by every trial.

A record holds, per wire, the encoder winding length at which the wire stopped being
loose with the joints fixed at the jig pose (the wire's *initial length*), and g(q_jig),
the wire path length there. During trials the path length follows from the encoder:

    l_i = g_i(q_jig) - (winding_i - winding_i_at_jig)       (winding in = path shorter)

Layout under the results root::

    calibrations/<calibration_id>.json        the record
    calibrations/latest-<instance_key>.json   pointer: latest record of that robot instance
    calibrations/.latest-<instance_key>.lock  held while a trial calibrates that instance
                                              automatically (:func:`instance_lock`)
"""

from __future__ import annotations

import contextlib
import json
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CalibrationError, describe_os_error, writable_dir_problem
from .robot import N_WIRES
from .schemas import STALE_RESIDUAL_M  # noqa: F401 - re-exported; the config default too

SCHEMA_VERSION = 1
#: in simulation a trial still runs (with a warning) on a calibration whose misfit is at
#: most this many times the stale threshold (9 mm at the default 3 mm): the EKF turns such
#: a misfit into pose offsets of a few mm / mrad, which is worth studying; beyond it, and
#: on hardware beyond the threshold itself, the trial refuses (see control/loop.py)
MILD_STALE_FACTOR = 3.0
#: g(jig_pose) recomputed from the robot's wire geometry must match the record's
#: ``wire_path_at_jig_m`` within this, or the record was made for another geometry
GEOMETRY_TOL_M = 1e-4
#: a record is ~1.5 kB of JSON; reading stops past this many bytes, so that a wrong path
#: (``/dev/zero``, a dataset, a FIFO) is refused instead of read until memory runs out
MAX_RECORD_BYTES = 1_000_000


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
    check_pose: list[float] | None = None
    check_pose_recovered: list[float] | None = None
    truth_error_m: list[float] | None = None  # simulation: initial length - truth
    criterion: dict[str, Any] = field(default_factory=dict)
    trial_dir: str | None = None
    schema_version: int = SCHEMA_VERSION

    # ---- use ------------------------------------------------------------------------
    def wire_lengths(self, winding_m: np.ndarray) -> np.ndarray:
        return np.asarray(self.wire_path_at_jig_m) - (np.asarray(winding_m)
                                                     - np.asarray(self.winding_at_jig_m))

    @staticmethod
    def wire_speeds(winding_speed_mps: np.ndarray) -> np.ndarray:
        return -np.asarray(winding_speed_mps)

    def validate(self) -> None:
        """Check the record on its own (types, sizes, signs, finiteness); raises
        ValueError naming the field. :meth:`check_robot` checks it against a robot."""
        if not isinstance(self.calibration_id, str) or not self.calibration_id.strip():
            raise ValueError(f"calibration_id={self.calibration_id!r} must be a non-empty "
                             "string")
        if self.schema_version != SCHEMA_VERSION:
            raise ValueError(f"schema_version={self.schema_version!r} is not "
                             f"{SCHEMA_VERSION} (made by another version of ramiel-lab)")
        for name in ("instance_key", "backend", "robot"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"{name}={getattr(self, name)!r} must be a string")
        for name, n, required in (("jig_pose", 3, True), ("winding_at_jig_m", N_WIRES, True),
                                  ("wire_path_at_jig_m", N_WIRES, True),
                                  ("residual_m", N_WIRES, True), ("check_pose", 3, False),
                                  ("check_pose_recovered", 3, False),
                                  ("truth_error_m", N_WIRES, False)):
            v = getattr(self, name)
            if v is None and not required:
                continue
            try:
                arr = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                arr = None
            if arr is None or arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name}={v!r} must be {n} finite numbers")
        path = np.asarray(self.wire_path_at_jig_m, float)
        if np.any(path <= 0):
            raise ValueError(f"wire_path_at_jig_m={self.wire_path_at_jig_m} must be > 0 m "
                             "(wire path lengths)")

    def check_robot(self, kin: Any, *, where: str = "") -> None:
        """Check the record against the robot it is used on: the jig pose inside the joint
        range and the wire paths at the jig pose equal to g(jig_pose) of this robot's
        geometry. Raises :class:`CalibrationError` that says how to recalibrate."""
        src = f" ({where})" if where else ""
        redo = "run `ramiel-lab run trial=calibration` to make a new one"
        q = np.asarray(self.jig_pose, float)
        if np.any(q < kin.q_min) or np.any(q > kin.q_max):
            raise CalibrationError(
                f"calibration {self.calibration_id}{src}: jig_pose={q.tolist()} is outside "
                f"the joint range {kin.q_min.tolist()}..{kin.q_max.tolist()}; {redo}")
        err = np.abs(kin.lengths(q) - np.asarray(self.wire_path_at_jig_m, float))
        if float(err.max()) > GEOMETRY_TOL_M:
            raise CalibrationError(
                f"calibration {self.calibration_id}{src} does not match this robot's wire "
                f"geometry: wire_path_at_jig_m differs from g(jig_pose) by up to "
                f"{err.max() * 1e3:.2f} mm (robot.wires changed, or the record was edited); "
                f"{redo}")

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    @staticmethod
    def from_file(path: Path) -> Calibration:
        path = Path(path)
        if path.is_dir():
            path = path / "calibration.json"
        try:
            data = json.loads(_read_record(path))
        except FileNotFoundError:
            raise CalibrationError(f"calibration file not found: {path}") from None
        except CalibrationError:
            raise
        except (OSError, ValueError) as e:
            raise CalibrationError(f"malformed calibration file {path}: {e}") from None
        if not isinstance(data, dict):
            raise CalibrationError(f"malformed calibration file {path}: not a JSON object")
        try:
            cal = Calibration(**data)
        except TypeError as e:
            raise CalibrationError(f"malformed calibration file {path}: {e}") from None
        try:
            cal.validate()
        except ValueError as e:
            raise CalibrationError(f"malformed calibration file {path}: {e}") from None
        return cal


def _read_record(path: Path) -> str:
    """The text of a calibration record: a regular file of at most
    :data:`MAX_RECORD_BYTES` (a device, FIFO or socket is refused before it is opened:
    opening a FIFO would block, reading ``/dev/zero`` never ends)."""
    import stat

    mode = os.stat(path).st_mode  # FileNotFoundError: reported by the caller
    if not stat.S_ISREG(mode):
        raise CalibrationError(f"calibration file {path} is not a regular file (a device, "
                               "FIFO or socket): give the path of a calibration .json record")
    with open(path, "rb") as f:
        data = f.read(MAX_RECORD_BYTES + 1)  # never more, whatever the file claims
    if len(data) > MAX_RECORD_BYTES:
        raise CalibrationError(f"calibration file {path} is larger than "
                               f"{MAX_RECORD_BYTES} bytes: not a calibration record "
                               "(~1.5 kB of JSON)")
    return data.decode("utf-8")


def _safe(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", key)


def calibrations_dir(results_dir: Path) -> Path:
    return Path(results_dir) / "calibrations"


def save(cal: Calibration, results_dir: Path) -> Path:
    """Write the record and move this instance's ``latest`` pointer to it (atomically).
    Raises :class:`CalibrationError` (one line) if the folder cannot be written."""
    d = calibrations_dir(results_dir)
    try:
        d.mkdir(parents=True, exist_ok=True)
        path = d / f"{_safe(cal.calibration_id)}.json"
        _atomic_write(path, cal.to_json())
        pointer = {"calibration_id": cal.calibration_id, "path": path.name,
                   "instance_key": cal.instance_key}
        _atomic_write(d / f"latest-{_safe(cal.instance_key)}.json",
                      json.dumps(pointer, indent=2))
    except OSError as e:
        raise CalibrationError(f"cannot store the calibration in {d}: "
                               f"{describe_os_error(d, e)}") from None
    return path


def check_writable(results_dir: Path) -> None:
    """Raise :class:`CalibrationError` unless a record can be stored under
    ``results_dir`` (creates ``calibrations/`` and writes a probe file in it)."""
    d = calibrations_dir(results_dir)
    problem = writable_dir_problem(d)
    if problem:
        raise CalibrationError(f"cannot store calibrations in {d}: {problem}; make it "
                               "writable or choose another results_dir")


def find_latest(results_dir: Path, instance_key: str) -> Calibration | None:
    pointer = calibrations_dir(results_dir) / f"latest-{_safe(instance_key)}.json"
    if not pointer.exists():
        return None
    try:
        target = json.loads(_read_record(pointer))["path"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CalibrationError(f"malformed calibration pointer {pointer}: {e}") from None
    return Calibration.from_file(pointer.parent / target)


@contextlib.contextmanager
def instance_lock(results_dir: Path, instance_key: str, *,
                  on_wait: Callable[[], Any] | None = None) -> Iterator[None]:
    """Hold the exclusive lock of one robot instance's automatic calibration: parallel
    trials of a series that find no calibration take it in turn, so the first one
    calibrates and the others, after waiting, find its record (they look again inside
    the lock). ``on_wait`` is called once if another process holds it. A POSIX ``flock``
    on ``calibrations/.latest-<instance>.lock``: the kernel releases it when the holder
    dies (even kill -9), so a stale lock file never blocks. A stop (Ctrl-C/SIGTERM)
    while waiting raises out of the wait as usual."""
    import fcntl

    d = calibrations_dir(results_dir)
    try:
        d.mkdir(parents=True, exist_ok=True)
        fh = open(d / f".latest-{_safe(instance_key)}.lock", "a")
    except OSError as e:
        raise CalibrationError(f"cannot store calibrations in {d}: "
                               f"{describe_os_error(d, e)}") from None
    with fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if on_wait is not None:
                on_wait()
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
