"""The T265 seam: pyrealsense2 is optional (a clear one-line error without it), and a
RealSense pose stream is read through a fake pipeline: frame conversion, timestamps."""

from __future__ import annotations

import sys
from types import SimpleNamespace

import numpy as np
import pytest
from ramiel_lab_plugins.wire_modules.pose import RealSensePoseSource

from ramiel_lab.errors import ConfigError


class FakePipeline:
    """pyrealsense2.pipeline's poll_for_frames(): a pose frame per poll, or nothing."""

    def __init__(self, samples):
        self.samples = list(samples)
        self.stopped = False

    def poll_for_frames(self):
        if not self.samples:
            return None
        ts_ms, tr, vel, quat_xyzw = self.samples.pop(0)
        v3 = lambda a: SimpleNamespace(x=a[0], y=a[1], z=a[2])  # noqa: E731
        data = SimpleNamespace(translation=v3(tr), velocity=v3(vel),
                               rotation=SimpleNamespace(x=quat_xyzw[0], y=quat_xyzw[1],
                                                        z=quat_xyzw[2], w=quat_xyzw[3]))
        pose = SimpleNamespace(get_pose_data=lambda: data, get_timestamp=lambda: ts_ms)
        return SimpleNamespace(get_pose_frame=lambda: pose)

    def stop(self):
        self.stopped = True


def test_missing_pyrealsense2_is_one_clear_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # import fails
    with pytest.raises(ConfigError, match="needs pyrealsense2") as e:
        RealSensePoseSource()
    assert "\n" not in str(e.value)


def test_fake_t265_stream_in_world_frame_with_its_own_timestamps():
    # T265: x right, y up, z backwards. Camera 1 m up, moving backwards at 0.5 m/s.
    ident = (0.0, 0.0, 0.0, 1.0)
    pipe = FakePipeline([(5000.0, (0.0, 1.0, 0.0), (0.0, 0.0, 0.5), ident),
                         (5005.0, (0.0, 1.0, 0.0025), (0.0, 0.0, 0.5), ident)])
    src = RealSensePoseSource(pipe)
    s1 = src.sample(now_s=2.0)
    assert s1.t_s == pytest.approx(2.0)  # device time mapped onto the host clock
    np.testing.assert_allclose(s1.pos_m, [0.0, 0.0, 1.0])  # world: z up
    np.testing.assert_allclose(s1.vel_mps, [-0.5, 0.0, 0.0])  # world: x forward
    np.testing.assert_allclose(s1.quat, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    s2 = src.sample(now_s=2.0071)  # arrives late: its timestamp is when it was true
    assert s2.t_s == pytest.approx(2.005)
    assert src.sample(now_s=2.01) is s2  # nothing new: the last sample is held
    # a yaw of 90° about the T265's up axis (y) is a yaw about the world's z
    c = np.sqrt(0.5)
    pipe.samples.append((5010.0, (0, 0, 0), (0, 0, 0), (0.0, c, 0.0, c)))
    q = src.sample(now_s=2.02).quat
    np.testing.assert_allclose(np.abs(q), [c, 0.0, 0.0, c], atol=1e-12)
    src.close()
    assert pipe.stopped
