"""``finray-track``: track a recorded video offline -> CSV and a rosbag2 bag.

The paper processed its 60 fps videos afterwards with the Tracker software (section II.C); this
does the same with the live tracker's code, so the offline and live results agree.  The bag
(rosbags, sqlite3 or mcap) has the live node's topics and message types:

- ``/finray/tracker/markers`` (finray_interfaces/msg/TrackedMarkers)
- ``/finray/tracker/joint_states`` (sensor_msgs/msg/JointState, NaN = not measured)
- ``/finray/tracker/debug_image`` (sensor_msgs/msg/Image, with ``--debug-images``)
- ``/diagnostics`` (diagnostic_msgs/msg/DiagnosticArray, 1 Hz of video time)

Stamps are ``--start-time`` plus the frame's time in the video (frame index / fps).

Example::

    finray-track run.avi --camera cam.yaml --homography plane.yaml --csv run.csv --bag run_bag

See src/finray_tracker/README.md.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .angles import MarkerLayout, default_config_dir
from .camera import CameraModel, PlaneHomography
from .errors import TrackerError
from .image_msg import array_to_image_fields
from .messages import TrackerStats, joint_state_fields, tracked_markers_fields
from .tracker import FrameResult, MarkerTracker, TrackerConfig, annotate

__all__ = ["TOPICS", "BagSink", "CsvSink", "OfflineSummary", "csv_header", "main", "track_video"]

#: topic -> message type, as published by tracker_node
TOPICS = {
    "/finray/tracker/markers": "finray_interfaces/msg/TrackedMarkers",
    "/finray/tracker/joint_states": "sensor_msgs/msg/JointState",
    "/finray/tracker/debug_image": "sensor_msgs/msg/Image",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


@dataclass
class OfflineSummary:
    """What :func:`track_video` did."""

    frames: int
    video_fps: float
    detection_rate: float
    angle_rate: float
    elapsed: float
    csv_path: Path | None
    bag_path: Path | None

    @property
    def processing_fps(self) -> float:
        return self.frames / self.elapsed if self.elapsed > 0 else 0.0


def csv_header(layout: MarkerLayout) -> list[str]:
    """CSV columns: frame, time, per marker (u, v, x, y, visible, confidence), per joint
    (theta, confidence, sigma), num_visible."""
    cols = ["frame", "time_s"]
    for mid in layout.ids:
        cols += [
            f"{mid}_u_px",
            f"{mid}_v_px",
            f"{mid}_x_m",
            f"{mid}_y_m",
            f"{mid}_visible",
            f"{mid}_confidence",
        ]
    for i in range(1, layout.chain.n + 1):
        cols += [f"theta_{i}_rad", f"theta_{i}_confidence", f"theta_{i}_sigma_rad"]
    cols.append("num_visible")
    return cols


class CsvSink:
    """Writes one CSV row per frame (NaN for what was not seen / measured)."""

    def __init__(self, path: str | Path, layout: MarkerLayout) -> None:
        self.path = Path(path)
        self._f = self.path.open("w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(csv_header(layout))

    def write(self, result: FrameResult, t: float) -> None:
        row: list[Any] = [result.frame_index, f"{t:.6f}"]
        for k in range(result.num_expected):
            row += [
                f"{result.uv[k, 0]:.4f}",
                f"{result.uv[k, 1]:.4f}",
                f"{result.xy[k, 0]:.7f}",
                f"{result.xy[k, 1]:.7f}",
                int(result.visible[k]),
                f"{result.confidence[k]:.3f}",
            ]
        a = result.angles
        for i in range(a.n):
            row += [f"{a.theta[i]:.7f}", f"{a.confidence[i]:.3f}", f"{a.sigma[i]:.3g}"]
        row.append(result.num_visible)
        self._w.writerow(row)

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> CsvSink:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class BagSink:
    """Writes the tracker topics into a rosbag2 bag with rosbags (context manager)."""

    def __init__(
        self,
        path: str | Path,
        *,
        storage: str = "sqlite3",
        debug_images: bool = False,
        frame_id: str = "finray_base",
        image_frame_id: str = "finray_camera",
    ) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        from finray_bag.errors import BagError
        from finray_bag.typestore import suite_typestore

        plugins = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
        if storage not in plugins:
            raise TrackerError(f"bag storage must be one of {sorted(plugins)}, got {storage!r}")
        self.path = Path(path)
        if self.path.exists():
            raise TrackerError(
                f"bag output {self.path} already exists (rosbag2 writes a new directory)"
            )
        # Jazzy types + finray_interfaces from the .msg files (shared with the recorder and replay)
        try:
            self.ts = suite_typestore()
        except BagError as err:
            raise TrackerError(str(err)) from None
        self.frame_id = frame_id
        self.image_frame_id = image_frame_id
        self.debug_images = debug_images
        self._writer = Writer(self.path, version=9, storage_plugin=plugins[storage])
        self._writer.open()
        self._conn = {
            topic: self._writer.add_connection(topic, typ, typestore=self.ts)
            for topic, typ in TOPICS.items()
            if debug_images or topic != "/finray/tracker/debug_image"
        }
        T = self.ts.types
        self._Time, self._Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]

    def _header(self, stamp_ns: int, frame_id: str) -> Any:
        return self._Header(
            stamp=self._Time(
                sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000)
            ),
            frame_id=frame_id,
        )

    def _write(self, topic: str, msg: Any, stamp_ns: int) -> None:
        self._writer.write(
            self._conn[topic], int(stamp_ns), self.ts.serialize_cdr(msg, TOPICS[topic])
        )

    def write(self, result: FrameResult, stamp_ns: int, image: np.ndarray | None = None) -> None:
        T = self.ts.types
        f = tracked_markers_fields(result, image_frame_id=self.image_frame_id)
        markers = [T["finray_interfaces/msg/TrackedMarker"](**m) for m in f.pop("markers")]
        self._write(
            "/finray/tracker/markers",
            T["finray_interfaces/msg/TrackedMarkers"](
                header=self._header(stamp_ns, self.frame_id), markers=markers, **f
            ),
            stamp_ns,
        )
        j = joint_state_fields(result)
        self._write(
            "/finray/tracker/joint_states",
            T["sensor_msgs/msg/JointState"](
                header=self._header(stamp_ns, self.frame_id),
                name=j["name"],
                position=np.asarray(j["position"], np.float64),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            ),
            stamp_ns,
        )
        if self.debug_images and image is not None:
            im = array_to_image_fields(annotate(image, result), "bgr8")
            im["data"] = np.frombuffer(im["data"], np.uint8)
            self._write(
                "/finray/tracker/debug_image",
                T["sensor_msgs/msg/Image"](
                    header=self._header(stamp_ns, self.image_frame_id), **im
                ),
                stamp_ns,
            )

    def write_diagnostic(self, status: dict[str, Any], stamp_ns: int) -> None:
        T = self.ts.types
        st = dict(status)
        values = [T["diagnostic_msgs/msg/KeyValue"](**kv) for kv in st.pop("values")]
        msg = T["diagnostic_msgs/msg/DiagnosticArray"](
            header=self._header(stamp_ns, ""),
            status=[T["diagnostic_msgs/msg/DiagnosticStatus"](values=values, **st)],
        )
        self._write("/diagnostics", msg, stamp_ns)

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> BagSink:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def track_video(
    video: str | Path,
    tracker: MarkerTracker,
    *,
    csv_path: str | Path | None = None,
    bag_path: str | Path | None = None,
    storage: str = "sqlite3",
    debug_images: bool = False,
    fps: float | None = None,
    start_time: float = 0.0,
    max_frames: int | None = None,
    progress: bool = True,
) -> OfflineSummary:
    """Run the tracker over every frame of a video file.

    Args:
        video: any file OpenCV's VideoCapture (FFmpeg) reads.
        tracker: a configured :class:`MarkerTracker` (its calibration must match the video size).
        csv_path: CSV output (see :func:`csv_header`), or None.
        bag_path: rosbag2 output directory (must not exist), or None.
        storage: ``sqlite3`` or ``mcap``.
        debug_images: also write annotated frames to the bag.
        fps: frame rate of the video (default: the container's, else 60 as in the paper).
        start_time: stamp of the first frame [s since the epoch].
        max_frames: stop after this many frames.
        progress: show a tqdm progress bar.
    """
    from tqdm import tqdm

    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise TrackerError(f"Could not open video {video}")
    try:
        vfps = float(fps) if fps else (cap.get(cv2.CAP_PROP_FPS) or 60.0)
        if not np.isfinite(vfps) or vfps <= 0:
            vfps = 60.0
        total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or None
        if max_frames is not None:
            total = min(total, max_frames) if total else max_frames
        csv_sink = CsvSink(csv_path, tracker.layout) if csv_path else None
        bag = (
            BagSink(
                bag_path,
                storage=storage,
                debug_images=debug_images,
                frame_id=tracker.homography.frame_id,
                image_frame_id=tracker.camera.frame_id,
            )
            if bag_path
            else None
        )
        stats = TrackerStats(window=1e9)
        vis_sum = ang_sum = 0.0
        n = 0
        next_diag = 0.0
        t0 = time.perf_counter()
        try:
            with tqdm(
                total=total, unit="frame", disable=not progress, desc=Path(video).name
            ) as bar:
                while max_frames is None or n < max_frames:
                    ok, frame = cap.read()
                    if not ok:
                        break
                    t_video = n / vfps
                    result = tracker.process(frame, n)
                    stamp_ns = int(round((start_time + t_video) * 1e9))
                    if csv_sink:
                        csv_sink.write(result, start_time + t_video)
                    if bag:
                        bag.write(result, stamp_ns, frame)
                    stats.add(result, t_video)
                    if bag and t_video >= next_diag:
                        bag.write_diagnostic(
                            stats.diagnostic(t_video, expected_fps=None).fields(), stamp_ns
                        )
                        next_diag += 1.0
                    vis_sum += result.num_visible / result.num_expected
                    ang_sum += float(np.mean(result.angles.measured))
                    n += 1
                    bar.update(1)
        finally:
            if csv_sink:
                csv_sink.close()
            if bag:
                bag.close()
    finally:
        cap.release()
    if n == 0:
        raise TrackerError(f"no frames could be read from {video}")
    return OfflineSummary(
        n,
        vfps,
        vis_sum / n,
        ang_sum / n,
        time.perf_counter() - t0,
        Path(csv_path) if csv_path else None,
        Path(bag_path) if bag_path else None,
    )


def build_parser() -> argparse.ArgumentParser:
    cfg = default_config_dir()
    p = argparse.ArgumentParser(
        prog="finray-track",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("video", help="video file (anything OpenCV/FFmpeg reads)")
    p.add_argument(
        "--camera",
        default=str(cfg / "camera_virtual.yaml"),
        help="camera calibration YAML (ROS format)",
    )
    p.add_argument(
        "--homography",
        default=str(cfg / "homography_virtual.yaml"),
        help="image -> plane homography YAML",
    )
    p.add_argument("--layout", default=str(cfg / "markers.yaml"), help="marker layout YAML")
    p.add_argument("--config", default=str(cfg / "tracker.yaml"), help="tracker settings YAML")
    p.add_argument("--csv", help="CSV output file")
    p.add_argument("--bag", help="rosbag2 output directory (must not exist)")
    p.add_argument(
        "--storage", choices=("sqlite3", "mcap"), default="sqlite3", help="bag storage plugin"
    )
    p.add_argument("--debug-images", action="store_true", help="write annotated frames to the bag")
    p.add_argument("--fps", type=float, help="video frame rate (default: from the file)")
    p.add_argument("--start-time", type=float, default=0.0, help="stamp of the first frame [s]")
    p.add_argument("--max-frames", type=int, help="stop after N frames")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.csv and not args.bag:
        print("finray-track: nothing to write; give --csv and/or --bag", file=sys.stderr)
        return 2
    try:
        tracker = MarkerTracker(
            MarkerLayout.from_yaml(args.layout),
            CameraModel.from_yaml(args.camera),
            PlaneHomography.from_yaml(args.homography),
            TrackerConfig.from_yaml(args.config),
        )
        s = track_video(
            args.video,
            tracker,
            csv_path=args.csv,
            bag_path=args.bag,
            storage=args.storage,
            debug_images=args.debug_images,
            fps=args.fps,
            start_time=args.start_time,
            max_frames=args.max_frames,
            progress=not args.no_progress,
        )
    except TrackerError as err:
        print(f"finray-track: {err}", file=sys.stderr)
        return 1
    print(
        f"finray-track: {s.frames} frames ({s.video_fps:g} fps video) in {s.elapsed:.1f} s "
        f"({s.processing_fps:.0f} fps); markers seen {100 * s.detection_rate:.1f}%, "
        f"angles measured {100 * s.angle_rate:.1f}%"
        + (f"; CSV {s.csv_path}" if s.csv_path else "")
        + (f"; bag {s.bag_path}" if s.bag_path else "")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
