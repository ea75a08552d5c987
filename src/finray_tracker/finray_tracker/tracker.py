"""The tracking pipeline for one camera frame: detect -> undistort -> plane -> order -> angles.

:class:`MarkerTracker` is what the ROS node, the offline tool and the benchmark all run.  After
the first frame it only searches windows around the markers' predicted image positions (with a
full-frame search when a marker that was visible is lost, and every ``full_frame_every`` frames
while one stays missing), which keeps it well above the camera's 60 fps on one core.

See src/finray_tracker/README.md.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from .angles import LinkAngles, MarkerLayout, default_config_dir, estimate_link_angles
from .camera import CameraModel, PlaneHomography
from .detect import ArucoMarkerDetector, Detections, DotDetector, DotParams, Roi
from .errors import TrackerError
from .ordering import MarkerTrack, OrderingParams, OrderingResult

__all__ = ["FrameResult", "MarkerTracker", "TrackerConfig", "annotate"]


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings (``config/tracker.yaml``).

    Attributes:
        dots: dot detector parameters.
        ordering: ordering / tracking parameters.
        use_roi: search only around predicted markers after the first frame.
        roi_margin_px: extra margin of each search window [px].
        full_frame_every: while a marker stays missing, search the whole frame every this many
        frames. centroid_sigma_px: 1-sigma centroid noise of a confidence-1 detection [px] (angle
        sigmas). min_confidence: detections below this confidence are ignored.
        area_ratio: accepted (low, high) ratio of a dot's pixel area to the area the calibration
            predicts for it; partly occluded or merged dots fall outside and are not used, and the
            confidence falls off towards the ends.
        aruco_refinement: ArUco corner refinement (see ``detect.ARUCO_REFINEMENT``).
    """

    dots: DotParams = field(default_factory=DotParams)
    ordering: OrderingParams = field(default_factory=OrderingParams)
    use_roi: bool = True
    roi_margin_px: float = 6.0
    full_frame_every: int = 15
    centroid_sigma_px: float = 0.05
    min_confidence: float = 0.05
    area_ratio: tuple[float, float] = (0.6, 1.7)
    aruco_refinement: str = "lines"

    def __post_init__(self) -> None:
        lo, hi = self.area_ratio
        if not 0 < lo < hi:
            raise TrackerError(
                f"area_ratio must be (low, high) with 0 < low < high, got {self.area_ratio}"
            )

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any] | None, *, source: str = "tracker config"
    ) -> TrackerConfig:
        data = dict(data or {})
        try:
            dots = DotParams.from_dict(data.pop("dots", {}) or {})
            ordering = OrderingParams.from_dict(data.pop("ordering", {}) or {})
            unknown = set(data) - set(cls.__dataclass_fields__)
            if unknown:
                raise TrackerError(f"unknown key(s) {sorted(unknown)}")
            if "area_ratio" in data:
                data["area_ratio"] = tuple(float(x) for x in data["area_ratio"])
            return cls(dots=dots, ordering=ordering, **data)
        except (TrackerError, TypeError) as err:
            raise TrackerError(f"{source}: {err}") from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> TrackerConfig:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as err:
            raise TrackerError(f"Could not read tracker config {path}: {err}") from None
        return cls.from_dict(data, source=str(path))

    @classmethod
    def default(cls) -> TrackerConfig:
        return cls.from_yaml(default_config_dir() / "tracker.yaml")


@dataclass
class FrameResult:
    """Markers and link angles of one frame (marker arrays ordered base to tip).

    Attributes:
        frame_index: running index of the frame.
        ids: marker labels.
        uv: (M, 2) raw-image centroids [px], NaN when missing.
        xy: (M, 2) plane positions [m] (finray_base), NaN when missing.
        visible: (M,) detected in this frame.
        confidence: (M,) detection confidence, 0 when missing.
        angles: link angles (NaN / confidence 0 where not measured).
        num_detections: candidate detections in the searched area.
        reinitialised: the base-to-tip chain walk ran in this frame.
        full_frame: the whole frame was searched.
        process_time: wall time of :meth:`MarkerTracker.process` [s].
        predicted_uv: (M, 2) where missing markers were expected [px] (NaN if unknown).
    """

    frame_index: int
    ids: list[str]
    uv: np.ndarray
    xy: np.ndarray
    visible: np.ndarray
    confidence: np.ndarray
    angles: LinkAngles
    num_detections: int
    reinitialised: bool
    full_frame: bool
    process_time: float
    predicted_uv: np.ndarray

    @property
    def num_visible(self) -> int:
        return int(self.visible.sum())

    @property
    def num_expected(self) -> int:
        return int(self.visible.size)


class MarkerTracker:
    """Markers and link angles from camera frames.

    Args:
        layout: marker layout (dots or ArUco).
        camera: camera model of the images.
        homography: undistorted image -> finger plane homography.
        config: tracker settings (default ``config/tracker.yaml``).
    """

    def __init__(
        self,
        layout: MarkerLayout,
        camera: CameraModel,
        homography: PlaneHomography,
        config: TrackerConfig | None = None,
    ) -> None:
        self.layout = layout
        self.camera = camera
        self.homography = homography
        self.config = config or TrackerConfig()
        if layout.kind == "dot":
            self.detector: DotDetector | ArucoMarkerDetector = DotDetector(self.config.dots)
        else:
            self.detector = ArucoMarkerDetector(
                layout.aruco_dictionary,
                # an ArUco layout gives every marker an id (MarkerLayout checks it)
                ids=[m.aruco_id for m in layout.markers],  # type: ignore[misc]
                refinement=self.config.aruco_refinement,
            )
        self.track = MarkerTrack(layout, self.config.ordering)
        self._frame = 0
        self._since_full = 0
        self._last_visible = np.zeros(layout.n_markers, dtype=bool)
        px_per_m = 1.0 / float(
            np.median(
                homography.metres_per_pixel(
                    homography.plane_to_image(layout.positions(np.zeros(layout.chain.n)))
                )
            )
        )
        self._px_per_m = px_per_m
        extent = layout.marker_size * (1.0 if layout.kind == "dot" else 1.2)
        self._roi_half = (self.config.ordering.gate + extent) * px_per_m + self.config.roi_margin_px

    @classmethod
    def from_files(
        cls,
        layout: str | Path,
        camera: str | Path,
        homography: str | Path,
        config: str | Path | None = None,
    ) -> MarkerTracker:
        return cls(
            MarkerLayout.from_yaml(layout),
            CameraModel.from_yaml(camera),
            PlaneHomography.from_yaml(homography),
            TrackerConfig.from_yaml(config) if config else TrackerConfig.default(),
        )

    def reset(self) -> None:
        """Forget the track (the next frame is searched in full and ordered from scratch)."""
        self.track.reset()
        self._since_full = 0
        self._last_visible[:] = False

    # ------------------------------------------------------------------ pipeline
    def image_to_plane(self, uv: np.ndarray) -> np.ndarray:
        """Raw image pixels (N, 2) -> plane [m]."""
        return self.homography.image_to_plane(self.camera.undistort_pixels(uv))

    def plane_to_image(self, xy: np.ndarray) -> np.ndarray:
        """Plane [m] (N, 2) -> raw image pixels."""
        return self.camera.distort_pixels(self.homography.plane_to_image(xy))

    def _rois(self) -> list[Roi] | None:
        pred = self.track.predict()
        if pred is None or not self.config.use_roi:
            return None
        ok = np.all(np.isfinite(pred), axis=1)
        if not ok.any():
            return None
        uv = self.plane_to_image(pred[ok])
        # lost markers: the window also covers their re-acquisition gate
        lost = self.track.age[ok] > 0
        extra = (
            np.minimum(self.track.reacquire_gate()[ok], self.config.ordering.gate) * self._px_per_m
        )
        half = self._roi_half + np.where(lost, extra, 0.0)
        return [
            (int(u - h), int(v - h), int(u + h) + 1, int(v + h) + 1)
            for (u, v), h in zip(uv, half, strict=True)
        ]

    def _detect(self, image: np.ndarray, rois: list[Roi] | None) -> Detections:
        det = self.detector.detect(image, rois)
        if len(det) and self.layout.kind == "dot":
            # area the calibration predicts for a dot at each place (perspective changes it)
            mpp = self.homography.metres_per_pixel(self.camera.undistort_pixels(det.uv))
            ratio = det.area / (np.pi * (self.layout.marker_size / 2.0) ** 2 / mpp**2)
            lo, hi = self.config.area_ratio
            centre, half = np.sqrt(lo * hi), 0.5 * np.log(hi / lo)
            det.confidence = det.confidence * np.clip(
                1.0 - np.abs(np.log(ratio / centre)) / half, 0.0, 1.0
            )
            det = det.select((ratio >= lo) & (ratio <= hi))
        if len(det) and self.config.min_confidence > 0:
            det = det.select(det.confidence >= self.config.min_confidence)
        return det

    def process(self, image: np.ndarray, frame_index: int | None = None) -> FrameResult:
        """Track the markers in one BGR frame (uint8, H x W x 3; grey is accepted for ArUco)."""
        t0 = time.perf_counter()
        if (
            image.ndim < 2
            or image.shape[0] != self.camera.height
            or image.shape[1] != self.camera.width
        ):
            raise TrackerError(
                f"frame is {image.shape[1]}x{image.shape[0]} but the camera calibration is for "
                f"{self.camera.width}x{self.camera.height}"
            )
        idx = self._frame if frame_index is None else int(frame_index)
        self._frame = idx + 1
        rois = self._rois()
        full = rois is None
        before = self.track.snapshot()
        det = self._detect(image, rois)
        result, xy = self._order(det)
        vis = result.assignment >= 0
        lost = self._last_visible & ~vis
        if not full and (
            lost.any() or (not vis.all() and self._since_full >= self.config.full_frame_every)
        ):
            # a marker left its window (fast motion) or stays missing: search everywhere, same prior
            after_roi = self.track.snapshot()
            self.track.restore(before)
            det2 = self._detect(image, None)
            result2, xy2 = self._order(det2)
            if (result2.assignment >= 0).sum() >= vis.sum():
                det, result, xy = det2, result2, xy2
            else:
                self.track.restore(after_roi)
            full = True
            vis = result.assignment >= 0
        self._since_full = 0 if full else self._since_full + 1
        self._last_visible = vis.copy()
        return self._result(idx, det, result, xy, full, t0)

    def _order(self, det: Detections) -> tuple[OrderingResult, np.ndarray]:
        xy = self.image_to_plane(det.uv) if len(det) else np.zeros((0, 2))
        ids = det.ids if self.layout.kind == "aruco" else None
        return self.track.update(xy, det.confidence, ids), xy

    def _result(
        self,
        idx: int,
        det: Detections,
        result: OrderingResult,
        xy: np.ndarray,
        full: bool,
        t0: float,
    ) -> FrameResult:
        M = self.layout.n_markers
        asg = result.assignment
        vis = asg >= 0
        uv_m = np.full((M, 2), np.nan)
        xy_m = np.full((M, 2), np.nan)
        conf = np.zeros(M)
        uv_m[vis] = det.uv[asg[vis]]
        xy_m[vis] = xy[asg[vis]]
        conf[vis] = det.confidence[asg[vis]]
        sig_px = self.config.centroid_sigma_px / np.maximum(conf, 0.1)
        if self.layout.kind == "dot":
            pts = xy_m
            pconf = conf
            mpp = np.full(M, 1.0 / self._px_per_m)
            if vis.any():
                mpp[vis] = self.homography.metres_per_pixel(self.camera.undistort_pixels(uv_m[vis]))
            psig = sig_px * mpp
        else:
            pts = np.full((M, 4, 2), np.nan)
            if vis.any():
                corners = det.corners[asg[vis]].reshape(-1, 2)  # type: ignore[index]  # ArUco
                pts[vis] = self.image_to_plane(corners).reshape(-1, 4, 2)
            pts = pts.reshape(-1, 2)
            pconf = np.repeat(conf, 4)
            psig = np.repeat(sig_px * 2.0 / self._px_per_m, 4)  # corners are noisier than centroids
        angles = estimate_link_angles(self.layout, pts, pconf, psig)
        pred = self.track.predict()
        pred_uv = np.full((M, 2), np.nan)
        if pred is not None:
            ok = ~vis & np.all(np.isfinite(pred), axis=1)
            if ok.any():
                pred_uv[ok] = self.plane_to_image(pred[ok])
        return FrameResult(
            idx,
            self.layout.ids,
            uv_m,
            xy_m,
            vis,
            conf,
            angles,
            len(det),
            result.reinitialised,
            full,
            time.perf_counter() - t0,
            pred_uv,
        )


def annotate(image: np.ndarray, result: FrameResult, *, text: bool = True) -> np.ndarray:
    """A copy of the frame with the tracked markers (green), missing ones (red, at their predicted
    place), the chain through the visible markers and the measured angles."""
    out = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    shift = 4
    sc = 1 << shift
    vis = result.visible
    pts = [tuple(int(round(c * sc)) for c in p) for p in result.uv[vis]]
    for a, b in itertools.pairwise(pts):
        cv2.line(out, a, b, (255, 200, 0), 1, cv2.LINE_AA, shift)
    for k in range(result.num_expected):
        if vis[k]:
            c = tuple(int(round(x * sc)) for x in result.uv[k])
            cv2.circle(out, c, 6 * sc, (0, 255, 0), 1, cv2.LINE_AA, shift)
            cv2.putText(
                out,
                str(k),
                (int(result.uv[k, 0]) + 7, int(result.uv[k, 1]) - 7),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.35,
                (0, 255, 0),
                1,
                cv2.LINE_AA,
            )
        elif np.all(np.isfinite(result.predicted_uv[k])):
            u, v = result.predicted_uv[k]
            cv2.drawMarker(
                out, (int(u), int(v)), (0, 0, 255), cv2.MARKER_TILTED_CROSS, 10, 1, cv2.LINE_AA
            )
    if text:
        th = result.angles.theta
        s = " ".join("--" if not np.isfinite(t) else f"{np.degrees(t):+.1f}" for t in th)
        cv2.putText(
            out,
            f"#{result.frame_index} {result.num_visible}/{result.num_expected} theta[deg]: {s}",
            (6, 14),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.38,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
    return out
