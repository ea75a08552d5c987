"""tracker_node and the virtual camera node end to end (rclpy, in one process)."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, JointState  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from finray_interfaces.msg import TrackedMarkers  # noqa: E402
from finray_sim.errors import SimError  # noqa: E402
from finray_sim.pose import FingerPose  # noqa: E402
from finray_sim.virtual_camera import RenderOptions  # noqa: E402
from finray_sim.virtual_camera_node import VirtualCameraNode, scripted_motion  # noqa: E402
from finray_tracker.angles import MarkerLayout  # noqa: E402
from finray_tracker.image_msg import (  # noqa: E402
    array_to_image_fields,
    from_bgr8,
    msg_to_array,
    to_bgr8,
)
from finray_tracker.tracker_node import TrackerNode  # noqa: E402


@pytest.fixture
def ros():
    rclpy.init()
    ex = SingleThreadedExecutor()
    nodes = []
    yield ex, nodes
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()
    rclpy.shutdown()


class Sink(Node):
    """Collects the tracker's outputs."""

    def __init__(self) -> None:
        super().__init__("tracker_test_sink")
        self.joints: list[JointState] = []
        self.markers: list[TrackedMarkers] = []
        self.diag: list[DiagnosticArray] = []
        self.debug: list[Image] = []
        q = qos_profile_sensor_data
        self.create_subscription(JointState, "/finray/tracker/joint_states", self.joints.append, q)
        self.create_subscription(TrackedMarkers, "/finray/tracker/markers", self.markers.append, q)
        self.create_subscription(Image, "/finray/tracker/debug_image", self.debug.append, q)
        self.create_subscription(DiagnosticArray, "/diagnostics", self.diag.append, 10)


def spin_until(ex, cond, limit: float = 20.0) -> None:
    end = time.monotonic() + limit
    while not cond() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)


def _add(ex, nodes, *new):
    for n in new:
        ex.add_node(n)
        nodes.append(n)


def test_topic_mode_with_padded_rgb_frames(ros, vcam):
    """Frames published as rgb8 with padded rows + CameraInfo -> measured angles and markers."""
    ex, nodes = ros
    tracker = TrackerNode(parameter_overrides=[Parameter("publish_debug_image", value=True)])
    sink = Sink()
    pub = Node("tracker_test_camera")
    img_pub = pub.create_publisher(Image, "/finray/camera/image_raw", qos_profile_sensor_data)
    info_pub = pub.create_publisher(
        CameraInfo, "/finray/camera/camera_info", qos_profile_sensor_data
    )
    _add(ex, nodes, tracker, sink, pub)
    thetas = [scripted_motion(0.1 * k) for k in range(40)]
    sent = {}

    def publish(k: int) -> None:
        stamp = pub.get_clock().now().to_msg()
        hdr = Header(stamp=stamp, frame_id="finray_camera")
        info_pub.publish(CameraInfo(header=hdr, **vcam.camera.camera_info_fields()))
        rgb = from_bgr8(
            vcam.render(thetas[k], RenderOptions(noise_sigma=2.0), frame_index=k), "rgb8"
        )
        img_pub.publish(Image(header=hdr, **array_to_image_fields(rgb, "rgb8", step=640 * 3 + 16)))
        sent[(stamp.sec, stamp.nanosec)] = thetas[k]

    k = 0
    end = time.monotonic() + 30.0
    while len(sink.joints) < 15 and time.monotonic() < end:
        publish(k % len(thetas))
        k += 1
        for _ in range(4):
            ex.spin_once(timeout_sec=0.02)
    assert len(sink.joints) >= 15
    errs = []
    for js in sink.joints:
        key = (js.header.stamp.sec, js.header.stamp.nanosec)
        assert (
            js.name == [f"joint_{i}" for i in range(1, 9)] and js.header.frame_id == "finray_base"
        )
        errs.append(np.asarray(js.position) - sent[key])  # stamps are passed through
    assert np.sqrt(np.mean(np.square(errs))) < 0.005
    m = sink.markers[-1]
    assert (
        m.num_expected == 9
        and m.num_visible == 9
        and [x.index for x in m.markers] == list(range(9))
    )
    assert m.image_frame_id == "finray_camera"
    spin_until(ex, lambda: sink.debug and sink.diag, 5.0)
    assert sink.debug and (sink.debug[-1].width, sink.debug[-1].encoding) == (640, "bgr8")
    keys = {kv.key for kv in sink.diag[-1].status[0].values}
    assert {"frame_rate_hz", "detection_ratio", "measured_angles_ratio"} <= keys


def walled_pose(layout: MarkerLayout, theta: np.ndarray) -> FingerPose:
    """The layout's markers at ``theta`` between two walls 12 mm to either side of the chain,
    with a rib at every inner joint (a structure-like picture the shipped tracker can follow)."""
    joints = layout.chain.joint_positions(theta)
    d = np.gradient(joints, axis=0)
    normal = np.stack((-d[:, 1], d[:, 0]), axis=1) / np.linalg.norm(d, axis=1)[:, None]
    front, back = joints + 0.012 * normal, joints - 0.012 * normal
    ribs = tuple(np.stack((back[k], front[k])) for k in range(1, len(joints) - 1))
    return FingerPose(
        (*ribs, front, back),
        (0.001,) * len(ribs) + (0.001, 0.002),
        layout.positions(theta),
        np.zeros(2),
        kinds=("rib",) * len(ribs) + ("wall", "wall"),
    )


@pytest.mark.parametrize("source", ["angles", "pose"])
def test_virtual_camera_node_feeds_the_tracker(ros, vcam, source):
    """The bring-up pattern: a VirtualCameraNode driven by a callable (joint angles, or a pose as
    the structural plant gives: walls, ribs, markers), tracked by tracker_node."""
    ex, nodes = ros
    theta = np.array([0.1, 0.08, 0.06, 0.05, 0.04, 0.03, 0.02, 0.02])
    overrides = [Parameter("rate", value=30.0), Parameter("encoding", value="bgra8")]
    if source == "angles":
        cam = VirtualCameraNode(lambda: theta, parameter_overrides=overrides)
    else:
        pose = walled_pose(vcam.layout, theta)
        cam = VirtualCameraNode(pose_source=lambda: pose, parameter_overrides=overrides)
    tracker = TrackerNode()
    sink = Sink()
    _add(ex, nodes, cam, tracker, sink)
    spin_until(ex, lambda: len(sink.joints) >= 5)
    assert len(sink.joints) >= 5
    np.testing.assert_allclose(sink.joints[-1].position, theta, atol=0.005)


def test_pose_source_frames_are_render_pose_of_the_pose(ros, vcam):
    """Each published frame is VirtualCamera.render_pose of the pose; a None pose: no frame."""
    ex, nodes = ros
    poses = [walled_pose(vcam.layout, np.full(8, a)) for a in (0.02, 0.06)]
    calls: list[int] = []

    def source() -> FingerPose | None:
        calls.append(len(calls))
        k = calls[-1] % 3
        return None if k == 2 else poses[k]  # every third call: nothing to show

    quiet = [Parameter("rate", value=30.0), Parameter("noise_sigma", value=0.0)]
    cam = VirtualCameraNode(pose_source=source, parameter_overrides=quiet)
    sink = Sink()
    frames: list[Image] = []
    sink.create_subscription(
        Image, "/finray/camera/image_raw", frames.append, qos_profile_sensor_data
    )
    _add(ex, nodes, cam, sink)
    spin_until(ex, lambda: len(frames) >= 4)
    assert len(frames) >= 4
    opt = RenderOptions(noise_sigma=0.0)  # no noise, no drift: a frame depends only on its pose
    want = [cam.camera.render_pose(p, opt) for p in poses]
    seen = set()
    for msg in frames:
        got = to_bgr8(msg_to_array(msg), msg.encoding)
        match = [k for k, w in enumerate(want) if np.array_equal(got, w)]
        assert len(match) == 1
        seen.add(match[0])
    assert seen == {0, 1}
    shown = sum(1 for k in calls if k % 3 != 2)
    assert len(frames) <= shown < len(calls)  # the None calls published nothing


def test_pose_and_angles_sources_are_exclusive(ros):
    with pytest.raises(SimError, match="not both"):
        VirtualCameraNode(lambda: np.zeros(8), pose_source=lambda: None)


def test_file_mode(ros, tmp_path, vcam):
    path = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 60.0, vcam.size)
    theta = scripted_motion(0.7)
    for k in range(10):
        w.write(vcam.render(theta, frame_index=k))
    w.release()
    ex, nodes = ros
    tracker = TrackerNode(
        parameter_overrides=[
            Parameter("source", value="file"),
            Parameter("video_file", value=str(path)),
            Parameter("fps", value=100.0),
            Parameter("loop_video", value=True),
        ]
    )
    sink = Sink()
    _add(ex, nodes, tracker, sink)
    spin_until(ex, lambda: len(sink.joints) >= 12)  # more than the file holds: it loops
    assert len(sink.joints) >= 12
    np.testing.assert_allclose(sink.joints[-1].position, theta, atol=0.005)


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_tracker_node_process_exits_0_on_sigint_and_sigterm(sig, tmp_path, ros_env):
    """Ctrl-C and `docker stop` (SIGTERM) both end the node quietly with status 0."""
    import signal
    import subprocess
    import sys

    log = tmp_path / "node.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "finray_tracker.tracker_node",
                "--ros-args",
                "-p",
                "source:=topic",
            ],
            env=ros_env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        deadline = time.monotonic() + 60
        while (
            "waiting for /finray/camera" not in log.read_text()
            and proc.poll() is None
            and time.monotonic() < deadline
        ):
            time.sleep(0.05)
        assert "waiting for /finray/camera" in log.read_text(), log.read_text()
        proc.send_signal(getattr(signal, sig))
        assert proc.wait(timeout=15) == 0, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in log.read_text()
