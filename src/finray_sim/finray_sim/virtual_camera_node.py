"""ROS 2 node publishing rendered camera frames of the finger (simulated rig).

:class:`VirtualCameraNode` publishes ``/finray/camera/image_raw`` (sensor_msgs/Image) and
``/finray/camera/camera_info`` (same stamp) at ``rate`` Hz with ``qos_profile_sensor_data``.
What each frame shows comes from a callable given to the constructor: a finger pose
(``pose_source``, e.g. the structural plant's deformed walls and ribs, ``rig.pose``) or the FREM
chain's joint angles (``angles_source``, e.g. ``lambda: rig.state().theta``); without either,
from :func:`scripted_motion` (the standalone ``main``).  Rendering is done by
:class:`finray_sim.virtual_camera.VirtualCamera`.

See src/finray_sim/README.md.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from finray_common.node_main import run_node
from finray_common.parameters import LiveParameters, declare
from finray_tracker.angles import MarkerLayout, default_config_dir
from finray_tracker.camera import CameraModel, PlaneHomography
from finray_tracker.image_msg import array_to_image_fields, from_bgr8

from .errors import SimError
from .pose import FingerPose
from .virtual_camera import RenderOptions, VirtualCamera

__all__ = ["VirtualCameraNode", "main", "scripted_motion"]


def scripted_motion(
    t: float, n: int = 8, *, amplitude: float = 0.12, frequency: float = 0.5
) -> np.ndarray:
    """Joint angles of a slow grasp-like bending cycle at time ``t`` [s] (rad, shape (n,)).

    The base rotates by up to ``amplitude`` and every joint bends by a share decreasing towards
    the tip, like a finger closing on an object and opening again.
    """
    phase = 0.5 * (1.0 - np.cos(2.0 * np.pi * frequency * t))  # 0..1..0
    share = np.linspace(1.0, 0.35, n)
    theta = amplitude * phase * share
    theta[0] = amplitude * (phase - 0.5)
    return theta


class VirtualCameraNode(Node):
    """Publishes rendered frames + CameraInfo of the finger in the pose of ``pose_source()`` or
    at the angles of ``angles_source()``.

    Args:
        angles_source: callable returning the current joint angles theta_1..theta_N [rad] (or None
            to skip a frame); default: :func:`scripted_motion` of the node's clock time.
        pose_source: callable returning the finger's current :class:`~finray_sim.pose.FingerPose`
            (or None to skip a frame), rendered with ``VirtualCamera.render_pose``; excludes
            ``angles_source``.
        node_name: ROS node name.
        camera: a ready :class:`VirtualCamera` (default: built from the YAML parameters).
        **kwargs: passed to ``rclpy.node.Node``.
    """

    def __init__(
        self,
        angles_source: Callable[[], Sequence[float] | np.ndarray | None] | None = None,
        *,
        pose_source: Callable[[], FingerPose | None] | None = None,
        node_name: str = "finray_virtual_camera",
        camera: VirtualCamera | None = None,
        **kwargs,
    ) -> None:
        if angles_source is not None and pose_source is not None:
            raise SimError("virtual camera: give angles_source or pose_source, not both")
        super().__init__(node_name, **kwargs)
        cfg = default_config_dir()
        live = LiveParameters(self)

        def p(name: str, default: object, description: str, **kw: Any) -> Any:
            return declare(self, name, default, description, error=SimError, **kw)

        def option(name: str, default: float, description: str) -> float:
            return float(
                p(
                    name,
                    default,
                    description + " (live)",
                    float_range=(0.0, 1000.0),
                    live=live,
                    apply=lambda v: self._set_option(name, float(v)),
                )
            )

        self._rate = float(
            p(
                "rate",
                60.0,
                "frame rate [Hz] (live)",
                float_range=(0.1, 1000.0),
                live=live,
                apply=self._set_rate,
            )
        )
        self._encoding = p(
            "encoding", "bgr8", "image encoding: bgr8, rgb8, bgra8, rgba8, mono8 (16-bit forms too)"
        )
        self._frame_id = p("frame_id", "finray_camera", "frame_id of images and CameraInfo")
        layout_yaml = p("layout_yaml", str(cfg / "markers.yaml"), "marker layout YAML")
        cam_yaml = p("camera_yaml", str(cfg / "camera_virtual.yaml"), "camera calibration YAML")
        hom_yaml = p(
            "homography_yaml",
            str(cfg / "homography_virtual.yaml"),
            "image -> plane homography YAML",
        )
        self._options = RenderOptions(
            noise_sigma=option("noise_sigma", 2.0, "sensor noise [grey levels]"),
            blur_sigma=option("blur_sigma", 0.0, "defocus blur [px]"),
            gain_drift=option("gain_drift", 0.0, "slow lighting drift amplitude [fraction]"),
            seed=int(p("seed", 0, "noise seed", integer_range=(0, 2**31 - 1))),
        )
        self._amplitude = float(
            p(
                "amplitude",
                0.12,
                "scripted motion amplitude [rad] (live)",
                float_range=(0.0, 3.2),
                live=live,
                apply=self._set_amplitude,
            )
        )
        self._frequency = float(
            p(
                "frequency",
                0.5,
                "scripted motion frequency [Hz] (live)",
                float_range=(0.0, 100.0),
                live=live,
                apply=self._set_frequency,
            )
        )
        self.camera = camera or VirtualCamera(
            MarkerLayout.from_yaml(layout_yaml),
            CameraModel.from_yaml(cam_yaml),
            PlaneHomography.from_yaml(hom_yaml),
        )
        self._angles = angles_source or self._scripted
        self._pose = pose_source
        self._t0 = self.get_clock().now()
        self._index = 0
        self._info = CameraInfo(**self.camera.camera.camera_info_fields())
        self._pub_image = self.create_publisher(
            Image, "/finray/camera/image_raw", qos_profile_sensor_data
        )
        self._pub_info = self.create_publisher(
            CameraInfo, "/finray/camera/camera_info", qos_profile_sensor_data
        )
        self._timer = self.create_timer(1.0 / self._rate, self._on_timer)

    # ------------------------------------------------------------------ live parameters
    def _set_rate(self, rate: float) -> None:
        self.destroy_timer(self._timer)
        self._rate = float(rate)
        self._timer = self.create_timer(1.0 / self._rate, self._on_timer)

    def _set_option(self, name: str, value: float) -> None:
        changes: dict[str, Any] = {name: value}  # one float field of RenderOptions, by name
        self._options = dataclasses.replace(self._options, **changes)

    def _set_amplitude(self, amplitude: float) -> None:
        self._amplitude = float(amplitude)

    def _set_frequency(self, frequency: float) -> None:
        self._frequency = float(frequency)

    def _scripted(self) -> np.ndarray:
        t = (self.get_clock().now() - self._t0).nanoseconds * 1e-9
        return scripted_motion(
            t, self.camera.layout.chain.n, amplitude=self._amplitude, frequency=self._frequency
        )

    def _render(self) -> np.ndarray | None:
        """This frame's image, or None when the source has nothing to show."""
        if self._pose is not None:
            pose = self._pose()
            if pose is None:
                return None
            return self.camera.render_pose(pose, self._options, frame_index=self._index)
        theta = self._angles()
        if theta is None:
            return None
        return self.camera.render(
            np.asarray(theta, dtype=float), self._options, frame_index=self._index
        )

    def _on_timer(self) -> None:
        if not self.context.ok():
            return  # shutting down (SIGINT / SIGTERM between timer and publish)
        bgr = self._render()
        if bgr is None:
            return
        self._index += 1
        header = Header(stamp=self.get_clock().now().to_msg(), frame_id=self._frame_id)
        img = Image(
            header=header, **array_to_image_fields(from_bgr8(bgr, self._encoding), self._encoding)
        )
        self._info.header = header
        try:
            self._pub_image.publish(img)
            self._pub_info.publish(self._info)
        except Exception:
            if self.context.ok():
                raise


def main(args: list[str] | None = None) -> int:
    """Entry point ``virtual_camera_node``: the suite's node idiom (finray_common.node_main)."""
    return run_node(VirtualCameraNode, "virtual_camera_node", args)


if __name__ == "__main__":
    sys.exit(main())
