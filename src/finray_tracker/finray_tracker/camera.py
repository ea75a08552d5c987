"""Camera model and the image-to-finger-plane homography.

- :class:`CameraModel`: pinhole intrinsics ``K`` and lens distortion ``D`` as in the ROS
  ``camera_calibration`` YAML (``image_width``, ``camera_matrix``, ``distortion_model``,
  ``distortion_coefficients``, ...) or a ``sensor_msgs/CameraInfo`` (fields ``k``, ``d``, ...).
  Distortion models: ``plumb_bob`` and ``rational_polynomial`` (OpenCV's standard model, 4-14
  coefficients) and ``equidistant`` (OpenCV fisheye, 4 coefficients).
- :class:`PlaneHomography`: a 3x3 homography from *undistorted* pixel coordinates to the finger
  plane, frame ``finray_base`` in metres (docs/conventions.md: origin on joint 1, x along the
  undeflected finger, z towards the camera).  Seen by a camera on the +z side, the map from
  image (u right, v down) to the plane reverses orientation, so its Jacobian determinant is
  negative; :meth:`PlaneHomography.is_right_handed` checks exactly that.

No ROS imports: messages are read by duck typing (any object with the CameraInfo fields).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import yaml

from .errors import TrackerError

__all__ = ["DISTORTION_MODELS", "CameraModel", "PlaneHomography"]

FloatArray = npt.NDArray[np.float64]

#: Distortion models understood, with the coefficient counts OpenCV accepts for each.
DISTORTION_MODELS = {
    "plumb_bob": (0, 4, 5),
    "rational_polynomial": (0, 4, 5, 8, 12, 14),
    "equidistant": (0, 4),
}


def _matrix(name: str, value: Any, shape: tuple[int, int], source: str) -> FloatArray:
    """A matrix from a ROS calibration YAML entry ({rows, cols, data}) or a flat list."""
    data = value.get("data") if isinstance(value, Mapping) else value
    try:
        arr = np.asarray(data, dtype=float).reshape(shape)
    except (TypeError, ValueError):
        raise TrackerError(
            f"{source}: '{name}' must hold {shape[0]}x{shape[1]} numbers, got {data!r}"
        ) from None
    if not np.all(np.isfinite(arr)):
        raise TrackerError(f"{source}: '{name}' must be finite, got {arr.tolist()}")
    return arr


def _as_points(uv: npt.ArrayLike, name: str = "points") -> FloatArray:
    pts = np.asarray(uv, dtype=float)
    if pts.ndim == 1 and pts.size == 2:
        pts = pts.reshape(1, 2)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise TrackerError(f"{name} must have shape (N, 2), got {pts.shape}")
    return pts


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera with lens distortion (ROS ``camera_calibration`` conventions).

    Attributes:
        width, height: image size [px].
        K: 3x3 camera matrix.
        D: distortion coefficients (model ``distortion_model``).
        distortion_model: ``plumb_bob``, ``rational_polynomial`` or ``equidistant``.
        camera_name: name stored in the YAML.
        frame_id: optical frame of the images (``finray_camera``).
    """

    width: int
    height: int
    K: np.ndarray  # any numeric 3x3 (array-like); float64 after __post_init__
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))
    distortion_model: str = "plumb_bob"
    camera_name: str = "finray_camera"
    frame_id: str = "finray_camera"

    def __post_init__(self) -> None:
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise TrackerError(f"image size must be positive, got {self.width}x{self.height}")
        K = np.array(self.K, dtype=float).reshape(3, 3)
        if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
            raise TrackerError(
                f"camera matrix must have fx, fy > 0 and last row 0 0 1, got {K.tolist()}"
            )
        D = np.array(self.D, dtype=float).reshape(-1)
        if self.distortion_model not in DISTORTION_MODELS:
            raise TrackerError(
                f"distortion model '{self.distortion_model}' not supported (use one of "
                f"{sorted(DISTORTION_MODELS)})"
            )
        if D.size not in DISTORTION_MODELS[self.distortion_model]:
            raise TrackerError(
                f"distortion model '{self.distortion_model}' takes "
                f"{DISTORTION_MODELS[self.distortion_model]} coefficients, got {D.size}"
            )
        if not np.all(np.isfinite(D)):
            raise TrackerError(f"distortion coefficients must be finite, got {D.tolist()}")
        K.setflags(write=False)
        D.setflags(write=False)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "D", D)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def ideal(
        cls,
        width: int,
        height: int,
        focal: float,
        *,
        cx: float | None = None,
        cy: float | None = None,
        **kwargs: Any,
    ) -> CameraModel:
        """A distortion-free camera with square pixels and the principal point at the centre."""
        cx = (width - 1) / 2.0 if cx is None else cx
        cy = (height - 1) / 2.0 if cy is None else cy
        K = np.array([[focal, 0.0, cx], [0.0, focal, cy], [0.0, 0.0, 1.0]])
        return cls(width, height, K, np.zeros(5), **kwargs)

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], *, source: str = "camera calibration"
    ) -> CameraModel:
        """From the ROS ``camera_calibration`` YAML structure (already parsed)."""
        if not isinstance(data, Mapping):
            raise TrackerError(f"{source}: expected a mapping, got {type(data).__name__}")
        missing = [k for k in ("image_width", "image_height", "camera_matrix") if k not in data]
        if missing:
            raise TrackerError(f"{source}: missing key(s) {missing}")
        model = str(data.get("distortion_model", "plumb_bob"))
        dist = data.get("distortion_coefficients", {"data": [0.0] * 5})
        d = dist.get("data") if isinstance(dist, Mapping) else dist
        d = [] if d is None else d
        try:
            return cls(
                int(data["image_width"]),
                int(data["image_height"]),
                _matrix("camera_matrix", data["camera_matrix"], (3, 3), source),
                np.asarray(d, dtype=float),
                model,
                str(data.get("camera_name", "finray_camera")),
                str(data.get("frame_id", "finray_camera")),
            )
        except TrackerError as err:
            raise TrackerError(f"{source}: {err}") from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> CameraModel:
        """Read a ROS ``camera_calibration`` YAML file."""
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as err:
            raise TrackerError(f"Could not read camera calibration {path}: {err}") from None
        return cls.from_dict(data, source=str(path))

    @classmethod
    def from_camera_info(cls, info: Any) -> CameraModel:
        """From a ``sensor_msgs/CameraInfo`` (or any object with its fields ``width``, ``height``,
        ``k``, ``d``, ``distortion_model`` and optionally ``header.frame_id``)."""
        model = info.distortion_model or "plumb_bob"
        d = np.asarray(info.d, dtype=float)
        frame = getattr(getattr(info, "header", None), "frame_id", "") or "finray_camera"
        return cls(
            int(info.width),
            int(info.height),
            np.asarray(info.k, dtype=float).reshape(3, 3),
            d,
            model,
            frame_id=frame,
        )

    # ------------------------------------------------------------------ export
    @property
    def projection(self) -> FloatArray:
        """3x4 projection matrix of the raw camera, [K | 0] (monocular, no rectification)."""
        return np.hstack((self.K, np.zeros((3, 1))))

    def to_dict(self) -> dict[str, Any]:
        """The ROS ``camera_calibration`` YAML structure."""

        def mat(a: FloatArray) -> dict[str, Any]:
            a = np.atleast_2d(a)
            return {
                "rows": int(a.shape[0]),
                "cols": int(a.shape[1]),
                "data": [float(x) for x in a.reshape(-1)],
            }

        return {
            "image_width": self.width,
            "image_height": self.height,
            "camera_name": self.camera_name,
            "frame_id": self.frame_id,
            "camera_matrix": mat(self.K),
            "distortion_model": self.distortion_model,
            "distortion_coefficients": mat(self.D.reshape(1, -1)),
            "rectification_matrix": mat(np.eye(3)),
            "projection_matrix": mat(self.projection),
        }

    def to_yaml(self, path: str | Path) -> None:
        """Write the ROS ``camera_calibration`` YAML file."""
        Path(path).write_text(
            yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)
        )

    def camera_info_fields(self) -> dict[str, Any]:
        """Keyword arguments for ``sensor_msgs.msg.CameraInfo`` (without the header)."""
        return {
            "width": self.width,
            "height": self.height,
            "distortion_model": self.distortion_model,
            "d": [float(x) for x in self.D],
            "k": [float(x) for x in self.K.reshape(-1)],
            "r": [float(x) for x in np.eye(3).reshape(-1)],
            "p": [float(x) for x in self.projection.reshape(-1)],
        }

    # ------------------------------------------------------------------ geometry
    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.D != 0.0))

    def undistort_pixels(
        self, uv: npt.ArrayLike, *, max_iter: int = 50, eps: float = 1e-10
    ) -> FloatArray:
        """Raw (distorted) pixel coordinates (N, 2) -> ideal pinhole pixel coordinates (N, 2).

        ``max_iter`` and ``eps`` (normalised-coordinate tolerance) set the iterative inversion of
        the distortion model; OpenCV's default of 5 fixed iterations leaves errors at the corners.
        NaN rows stay NaN.
        """
        pts = _as_points(uv, "uv")
        out = np.full_like(pts, np.nan)
        ok = np.all(np.isfinite(pts), axis=1)
        if not ok.any():
            return out
        if not self.has_distortion:
            out[ok] = pts[ok]
            return out
        src = pts[ok].reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, int(max_iter), float(eps))
        if self.distortion_model == "equidistant":
            dst = cv2.fisheye.undistortPoints(
                src, self.K, self.D, R=np.eye(3), P=self.K, criteria=crit
            )
        else:
            dst = cv2.undistortPoints(src, self.K, self.D, R=np.eye(3), P=self.K, criteria=crit)
        out[ok] = dst.reshape(-1, 2)
        return out

    def distort_pixels(self, uv: npt.ArrayLike) -> FloatArray:
        """Ideal pinhole pixel coordinates (N, 2) -> raw (distorted) pixel coordinates (N, 2)."""
        pts = _as_points(uv, "uv")
        if not self.has_distortion:
            return pts.copy()
        Kinv = np.linalg.inv(self.K)
        norm = pts @ Kinv[:2, :2].T + Kinv[:2, 2]
        obj = np.concatenate((norm, np.ones((norm.shape[0], 1))), axis=1).reshape(-1, 1, 3)
        zero = np.zeros(3)
        if self.distortion_model == "equidistant":
            img, _ = cv2.fisheye.projectPoints(obj, zero, zero, self.K, self.D)
        else:
            img, _ = cv2.projectPoints(obj, zero, zero, self.K, self.D)
        return np.asarray(img, dtype=np.float64).reshape(-1, 2)  # float64 like obj: no copy


@dataclass(frozen=True)
class PlaneHomography:
    """Homography from undistorted image pixels to the finger plane [m].

    Attributes:
        H: 3x3 matrix, ``[x, y, 1]^T ~ H [u, v, 1]^T`` with (u, v) ideal (undistorted) pixels and
            (x, y) in ``frame_id``; normalised so that ``H[2, 2] = 1``.
        frame_id: the plane frame (``finray_base``).
        image_frame_id: the camera frame the pixels belong to.
        rms_error: RMS residual of the calibration points in the plane [m] (NaN if unknown).
    """

    H: np.ndarray  # any numeric 3x3 (array-like); float64 after __post_init__
    frame_id: str = "finray_base"
    image_frame_id: str = "finray_camera"
    rms_error: float = float("nan")
    _Hinv: FloatArray = field(init=False, repr=False, compare=False)  # set in __post_init__

    def __post_init__(self) -> None:
        H = np.array(self.H, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-300:
            raise TrackerError(f"homography must be finite and invertible, got {H.tolist()}")
        if abs(H[2, 2]) > 1e-12:
            H = H / H[2, 2]
        H.setflags(write=False)
        Hinv = np.linalg.inv(H)
        Hinv.setflags(write=False)
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "_Hinv", Hinv)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_points(
        cls,
        image_uv: npt.ArrayLike,
        plane_xy: npt.ArrayLike,
        *,
        ransac_threshold: float | None = None,
        **kwargs: Any,
    ) -> PlaneHomography:
        """Least-squares (or RANSAC, threshold in metres) homography through >= 4
        correspondences."""
        uv = _as_points(image_uv, "image_uv")
        xy = _as_points(plane_xy, "plane_xy")
        if uv.shape != xy.shape or uv.shape[0] < 4:
            raise TrackerError(
                f"need >= 4 matching point pairs, got {uv.shape[0]} and {xy.shape[0]}"
            )
        if ransac_threshold is None:
            H, _ = cv2.findHomography(uv, xy, 0)
        else:
            H, _ = cv2.findHomography(uv, xy, cv2.RANSAC, float(ransac_threshold))
        if H is None:
            raise TrackerError("could not estimate a homography (degenerate point configuration)")
        hom = cls(H, **kwargs)
        rms = float(np.sqrt(np.mean(np.sum((hom.image_to_plane(uv) - xy) ** 2, axis=1))))
        return cls(hom.H, **{**kwargs, "rms_error": rms})

    @classmethod
    def from_view(
        cls, scale: float, origin_uv: tuple[float, float], angle: float = 0.0, **kwargs: Any
    ) -> PlaneHomography:
        """Fronto-parallel view: ``scale`` px/m, plane origin at pixel ``origin_uv``, plane x axis
        at ``angle`` (CCW as seen in the image) and plane y up in the image (z towards the
        camera)."""
        c, s = np.cos(angle), np.sin(angle)
        # plane -> image: u = u0 + k (c x - s y), v = v0 - k (s x + c y)
        A = np.array(
            [
                [scale * c, -scale * s, origin_uv[0]],
                [-scale * s, -scale * c, origin_uv[1]],
                [0, 0, 1.0],
            ]
        )
        return cls(np.linalg.inv(A), **kwargs)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "homography") -> PlaneHomography:
        if not isinstance(data, Mapping) or "homography" not in data:
            raise TrackerError(f"{source}: expected a mapping with key 'homography'")
        units = data.get("units", "m")
        if units != "m":
            raise TrackerError(f"{source}: plane units must be 'm', got {units!r}")
        H = _matrix("homography", data["homography"], (3, 3), source)
        rms = data.get("rms_error", float("nan"))
        return cls(
            H,
            str(data.get("frame_id", "finray_base")),
            str(data.get("image_frame_id", "finray_camera")),
            float("nan") if rms is None else float(rms),
        )

    @classmethod
    def from_yaml(cls, path: str | Path) -> PlaneHomography:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as err:
            raise TrackerError(f"Could not read homography {path}: {err}") from None
        return cls.from_dict(data, source=str(path))

    def to_dict(self) -> dict[str, Any]:
        return {
            "frame_id": self.frame_id,
            "image_frame_id": self.image_frame_id,
            "units": "m",
            "applies_to": "undistorted pixels (camera_matrix of the camera YAML)",
            "homography": {"rows": 3, "cols": 3, "data": [float(x) for x in self.H.reshape(-1)]},
            "rms_error": None if not np.isfinite(self.rms_error) else float(self.rms_error),
        }

    def to_yaml(self, path: str | Path) -> None:
        Path(path).write_text(
            yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)
        )

    # ------------------------------------------------------------------ maps
    @property
    def inverse(self) -> FloatArray:
        """Plane -> image homography."""
        return self._Hinv

    @staticmethod
    def _apply(M: FloatArray, pts: FloatArray) -> FloatArray:
        w: FloatArray = pts @ M[2, :2] + M[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            return (pts @ M[:2, :2].T + M[:2, 2]) / w[:, None]

    def image_to_plane(self, uv: npt.ArrayLike) -> FloatArray:
        """Undistorted pixels (N, 2) -> plane points (N, 2) [m]."""
        return self._apply(self.H, _as_points(uv, "uv"))

    def plane_to_image(self, xy: npt.ArrayLike) -> FloatArray:
        """Plane points (N, 2) [m] -> undistorted pixels (N, 2)."""
        return self._apply(self.inverse, _as_points(xy, "xy"))

    def jacobian(self, uv: npt.ArrayLike) -> FloatArray:
        """d(x, y)/d(u, v) at each pixel, shape (N, 2, 2) [m/px]."""
        pts = _as_points(uv, "uv")
        H: FloatArray = self.H
        w: FloatArray = pts @ H[2, :2] + H[2, 2]
        num = pts @ H[:2, :2].T + H[:2, 2]
        # d(num/w) = (H[:2,:2] w - num h2^T) / w^2
        return (H[None, :2, :2] * w[:, None, None] - num[:, :, None] * H[None, 2, None, :2]) / (
            w**2
        )[:, None, None]

    def metres_per_pixel(self, uv: npt.ArrayLike) -> FloatArray:
        """Local scale sqrt(|det J|) of the map at each pixel [m/px]."""
        det: FloatArray = np.linalg.det(self.jacobian(uv))
        return np.sqrt(np.abs(det))

    def is_right_handed(self, uv: npt.ArrayLike = (0.0, 0.0)) -> bool:
        """True when the plane's z axis points towards the camera (det J < 0 in image
        coordinates)."""
        return bool(np.linalg.det(self.jacobian(uv))[0] < 0)
