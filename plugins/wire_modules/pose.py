"""The T265 seam: where the body's pose and velocity come from (USB, not CAN).

``emulated``: the emulator's T265 model (the MuJoCo sensor model, in-process).
``realsense``: a RealSense T265 through pyrealsense2 (optional: ``pip install
pyrealsense2``; import-guarded with a one-line error). ``none``: no camera (zero
velocity, the start pose; the hopping controller then has no foot placement).

Every sample carries its own timestamp on the host clock (:class:`PoseSample.t_s`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ramiel_lab.errors import BackendFault, ConfigError


@dataclass(frozen=True)
class PoseSample:
    t_s: float  # when the pose was true, host clock
    pos_m: np.ndarray  # (3,) world
    quat: np.ndarray  # (4,) w, x, y, z
    vel_mps: np.ndarray  # (3,) world


class PoseSource(Protocol):
    def sample(self, now_s: float) -> PoseSample: ...

    def close(self) -> None: ...


class EmulatedPoseSource:
    def __init__(self, emulator: Any) -> None:
        self.emulator = emulator

    def sample(self, now_s: float) -> PoseSample:
        t, pos, quat, vel = self.emulator.t265()
        return PoseSample(t, np.array(pos, float), np.array(quat, float), np.array(vel, float))

    def close(self) -> None:
        pass


class LinkPoseSource:
    """The emulated T265 of ``ramiel-lab emulate`` in another process: its sample comes
    with each lock-step period (:mod:`.link`); the start pose until the first."""

    def __init__(self, link: Any) -> None:
        self.link = link
        self._none = PoseSample(0.0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))

    def sample(self, now_s: float) -> PoseSample:
        s = self.link.t265
        if s is None:
            return self._none
        t, pos, quat, vel = s
        return PoseSample(t, pos.copy(), quat.copy(), vel.copy())

    def close(self) -> None:
        pass


class NoPoseSource:
    def __init__(self) -> None:
        self._s = PoseSample(0.0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))

    def sample(self, now_s: float) -> PoseSample:
        return self._s

    def close(self) -> None:
        pass


# T265 frame: x right, y up, z backwards (camera looking forward); world: x forward,
# y left, z up. world = R @ t265 with the rows below.
_R_T265 = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _quat_from_matrix(m: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(m).as_quat()
    return np.array([w, x, y, z])


class RealSensePoseSource:
    """A T265's pose stream. ``pipeline``: an object with ``poll_for_frames()`` (a started
    ``pyrealsense2.pipeline``, or a fake in tests). Device timestamps (ms) are mapped to
    the host clock by the offset at the first sample."""

    def __init__(self, pipeline: Any = None) -> None:
        if pipeline is None:
            try:
                import pyrealsense2 as rs
            except ImportError:
                raise ConfigError("backend.pose_source=realsense needs pyrealsense2 "
                                  "(pip install pyrealsense2), which is not installed") from None
            pipeline = rs.pipeline()
            rcfg = rs.config()
            rcfg.enable_stream(rs.stream.pose)
            try:
                pipeline.start(rcfg)
            except RuntimeError as e:
                raise BackendFault(f"T265: cannot start the pose stream: {e}") from None
        self.pipe = pipeline
        self._offset_s: float | None = None
        self._last: PoseSample | None = None

    def sample(self, now_s: float) -> PoseSample:
        frames = self.pipe.poll_for_frames()
        if frames:
            pose = frames.get_pose_frame()
            if pose:
                d = pose.get_pose_data()
                ts = float(pose.get_timestamp()) / 1e3
                if self._offset_s is None:
                    self._offset_s = now_s - ts
                tr = np.array([d.translation.x, d.translation.y, d.translation.z])
                v = np.array([d.velocity.x, d.velocity.y, d.velocity.z])
                q = d.rotation  # x, y, z, w in the T265 frame
                from scipy.spatial.transform import Rotation

                rot = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
                self._last = PoseSample(ts + self._offset_s, _R_T265 @ tr,
                                        _quat_from_matrix(_R_T265 @ rot @ _R_T265.T),
                                        _R_T265 @ v)
        if self._last is None:
            return PoseSample(float("nan"), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]),
                              np.zeros(3))
        return self._last

    def close(self) -> None:
        stop = getattr(self.pipe, "stop", None)
        if stop is not None:
            try:
                stop()
            except Exception:  # noqa: BLE001 - closing must not fail a shutdown
                pass
