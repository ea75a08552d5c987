"""VirtualCameraNode with a pose source: publishes exactly what VirtualCamera.render_pose draws
of each pose, skips frames the source has none for (rclpy, in one process)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from camera_scenes import structure_like_pose

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from finray_sim.errors import SimError  # noqa: E402
from finray_sim.pose import FingerPose  # noqa: E402
from finray_sim.virtual_camera import RenderOptions  # noqa: E402
from finray_sim.virtual_camera_node import VirtualCameraNode  # noqa: E402
from finray_tracker.image_msg import msg_to_array, to_bgr8  # noqa: E402


@pytest.fixture
def ros():
    rclpy.init()
    ex = SingleThreadedExecutor()
    nodes: list[Node] = []
    yield ex, nodes
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()
    rclpy.shutdown()


class ImageSink(Node):
    def __init__(self) -> None:
        super().__init__("virtual_camera_test_sink")
        self.images: list[Image] = []
        self.create_subscription(
            Image, "/finray/camera/image_raw", self.images.append, qos_profile_sensor_data
        )


def spin_until(ex, cond, limit: float = 20.0) -> None:
    end = time.monotonic() + limit
    while not cond() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)


QUIET = [Parameter("rate", value=30.0), Parameter("noise_sigma", value=0.0)]


def test_pose_source_frames_are_render_pose_of_the_pose(ros):
    ex, nodes = ros
    poses = [structure_like_pose(bend=b) for b in (0.1, 0.3)]
    calls = []

    def source() -> FingerPose | None:
        calls.append(len(calls))
        k = len(calls) - 1
        return None if k % 3 == 2 else poses[k % 3]  # every third call: nothing to show

    cam = VirtualCameraNode(pose_source=source, parameter_overrides=QUIET)
    sink = ImageSink()
    for n in (cam, sink):
        ex.add_node(n)
        nodes.append(n)
    spin_until(ex, lambda: len(sink.images) >= 4)
    assert len(sink.images) >= 4
    opt = RenderOptions(noise_sigma=0.0)  # no noise, no drift: a frame depends only on its pose
    want = [cam.camera.render_pose(p, opt) for p in poses]
    seen = set()
    for msg in sink.images:
        got = to_bgr8(msg_to_array(msg), msg.encoding)
        match = [k for k, w in enumerate(want) if np.array_equal(got, w)]
        assert len(match) == 1
        seen.add(match[0])
    assert seen == {0, 1}
    shown = sum(1 for k in calls if k % 3 != 2)
    assert len(sink.images) <= shown < len(calls)  # the None calls published nothing


def test_pose_and_angles_sources_are_exclusive(ros):
    with pytest.raises(SimError, match="not both"):
        VirtualCameraNode(lambda: np.zeros(8), pose_source=structure_like_pose)
