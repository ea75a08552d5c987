"""A virtual camera that renders the finger (for tests, benchmarks and the simulated rig).

The scene lies in the finger plane (``finray_base``): a textured background, the finger's body
-- a :class:`~finray_sim.pose.FingerPose`: the FREM chain's links (:meth:`VirtualCamera.chain_pose`
of joint angles, on the marker layout's finray_tracker.geometry) or the structure's walls (light)
and ribs (slightly darker) -- the motor hub, and on top the markers of a
:class:`~finray_tracker.angles.MarkerLayout` (coloured dots or ArUco tags) where the pose puts
them.  Plane points go to the image through the plane homography and the camera's lens
distortion (:mod:`finray_tracker.camera`), so the tracker sees what a real calibrated camera
would; long segments are split before projecting so the distortion bends them.

Ground truth has to be better than the tracker's 0.1 px: dots are composited with their pixel
coverage from the signed distance to their projected edge (centroid within 0.01 px), ArUco tags
are warped into a 4x supersampled patch and area-averaged.

Image degradations (:class:`RenderOptions`): Gaussian sensor noise, Gaussian defocus blur, a
lighting gain with slow drift and a spatial gradient, occluders drawn in front of the finger,
hidden markers and stray blobs of the marker colour.

See src/finray_sim/README.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from finray_tracker.angles import MarkerLayout, default_config_dir
from finray_tracker.camera import CameraModel, PlaneHomography

from .errors import SimError
from .pose import FingerPose

__all__ = ["Occluder", "RenderOptions", "VirtualCamera", "default_virtual_calibration"]


@dataclass(frozen=True)
class Occluder:
    """A disc in front of the finger (plane coordinates [m]), drawn in ``colour`` (BGR)."""

    centre: tuple[float, float]
    radius: float
    colour: tuple[int, int, int] = (70, 70, 75)


@dataclass(frozen=True)
class RenderOptions:
    """Degradations applied by :meth:`VirtualCamera.render_pose` (and ``render``).

    Attributes:
        noise_sigma: Gaussian sensor noise, grey levels (0..255 scale).
        blur_sigma: Gaussian defocus blur [px] (0: sharp).
        gain: lighting gain (1 = nominal).
        gain_drift: amplitude of a slow sinusoidal gain drift (fraction of ``gain``).
        drift_period: period of that drift [frames].
        gradient: left-to-right lighting gradient (fractional gain change across the image).
        occluders: discs drawn over the finger.
        hide_markers: marker indices not drawn (occluded by something the colour of the finger).
        stray_blobs: plane positions [m] of extra marker-coloured dots off the finger.
        stray_radius: radius of those dots [m] (default: the markers' radius).
        seed: noise seed (combined with the frame index).
    """

    noise_sigma: float = 0.0
    blur_sigma: float = 0.0
    gain: float = 1.0
    gain_drift: float = 0.0
    drift_period: float = 240.0
    gradient: float = 0.0
    occluders: tuple[Occluder, ...] = ()
    hide_markers: tuple[int, ...] = ()
    stray_blobs: tuple[tuple[float, float], ...] = ()
    stray_radius: float | None = None
    seed: int = 0


#: BGR shades of the finger's polylines by kind (finray_sim.pose.POLYLINE_KINDS): light walls and
#: links, slightly darker ribs.
BODY_COLOURS: dict[str, tuple[float, float, float]] = {
    "wall": (205.0, 210.0, 212.0),
    "link": (205.0, 210.0, 212.0),
    "rib": (168.0, 175.0, 180.0),
}
HUB_COLOUR = (50.0, 50.0, 55.0)
HUB_RADIUS = 0.008  # [m]
#: sub-pixel bits of the OpenCV drawing calls (coordinates in 1/16 px)
_SHIFT = 4


def default_virtual_calibration() -> tuple[CameraModel, PlaneHomography]:
    """The shipped virtual-camera calibration: ``config/camera_virtual.yaml`` and
    ``config/homography_virtual.yaml`` (640 x 480, slightly tilted view, mild barrel distortion)."""
    cfg = default_config_dir()
    return CameraModel.from_yaml(cfg / "camera_virtual.yaml"), PlaneHomography.from_yaml(
        cfg / "homography_virtual.yaml"
    )


def _hue_bgr(hue: float, sat: int = 230, val: int = 210) -> tuple[float, float, float]:
    hsv = np.array([[[round(hue) % 180, sat, val]]], dtype=np.uint8)
    px = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR).reshape(3)
    return tuple(float(x) for x in px)  # type: ignore[return-value]


class VirtualCamera:
    """Renders the finger as a calibrated camera would see it: :meth:`render_pose` draws a
    :class:`~finray_sim.pose.FingerPose`, :meth:`render` the FREM chain at joint angles.

    Args:
        layout: marker layout (defines the chain geometry and the markers).
        camera: camera model (size, K, D); default :func:`default_virtual_calibration`.
        homography: image -> plane homography; default :func:`default_virtual_calibration`.
        marker_hue: OpenCV hue (0..180) of dot markers (default green, 60).
        finger_width: drawn width of the FREM chain's beam (:meth:`chain_pose`) [m].
        background_seed: seed of the background texture.
        max_segment: longer polyline segments are split into equal parts no longer than this
            before projecting, so the lens distortion bends them [m] (the FREM chain is drawn
            with every link in 5 parts, at most 5.8 mm for the paper finger's 29 mm tip link).
    """

    def __init__(
        self,
        layout: MarkerLayout | None = None,
        camera: CameraModel | None = None,
        homography: PlaneHomography | None = None,
        *,
        marker_hue: float = 60.0,
        finger_width: float = 0.006,
        background_seed: int = 1,
        max_segment: float = 0.006,
    ) -> None:
        if not (np.isfinite(max_segment) and max_segment > 0):
            raise SimError(f"max_segment must be > 0, got {max_segment}")
        self.layout = layout or MarkerLayout.default()
        if camera is None or homography is None:
            cam0, hom0 = default_virtual_calibration()
            camera = camera or cam0
            homography = homography or hom0
        self.camera = camera
        self.homography = homography
        self.marker_colour = _hue_bgr(marker_hue)
        self.finger_width = float(finger_width)
        self.max_segment = float(max_segment)
        self._background = self._make_background(background_seed)
        if self.layout.kind == "aruco":
            from finray_tracker.detect import _aruco_dictionary

            self._aruco_dict = _aruco_dictionary(self.layout.aruco_dictionary)
            self._tag_textures: dict[int, np.ndarray] = {}

    # ------------------------------------------------------------------ geometry
    @property
    def size(self) -> tuple[int, int]:
        return self.camera.width, self.camera.height

    def project(self, xy: Any) -> np.ndarray:
        """Plane points (N, 2) [m] -> raw image pixels (N, 2)."""
        return self.camera.distort_pixels(self.homography.plane_to_image(xy))

    def marker_pixels(self, theta: Any) -> np.ndarray:
        """Raw image positions (M, 2) of the marker centres' projections for joint angles theta."""
        return self.project(self.layout.positions(theta))

    def _raw_to_plane_affine(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local affine map raw pixel -> plane about ``uv``: (plane point at uv, 2x2 Jacobian)."""
        e = 0.5
        probe = uv + np.array([[0, 0], [e, 0], [0, e]])
        plane = self.homography.image_to_plane(self.camera.undistort_pixels(probe))
        J = np.stack(((plane[1] - plane[0]) / e, (plane[2] - plane[0]) / e), axis=1)
        return plane[0], J

    # ------------------------------------------------------------------ rendering
    def _make_background(self, seed: int) -> np.ndarray:
        w, h = self.size
        rng = np.random.default_rng(seed)
        small = rng.normal(0.0, 1.0, (h // 16 + 2, w // 16 + 2)).astype(np.float32)
        tex = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
        base = np.array([95.0, 100.0, 104.0], np.float32)  # bluish grey table (BGR)
        img = base[None, None, :] + 10.0 * tex[..., None]
        yy = np.linspace(-1, 1, h, dtype=np.float32)[:, None, None]
        img = img + 8.0 * yy
        background: np.ndarray = img.astype(np.float32)
        return background

    def render(
        self, theta: Any, options: RenderOptions | None = None, *, frame_index: int = 0
    ) -> np.ndarray:
        """Render the FREM chain at joint angles ``theta`` (N,) as a uint8 BGR image (H, W, 3):
        ``render_pose(chain_pose(theta), options, frame_index=frame_index)``."""
        return self.render_pose(self.chain_pose(theta), options, frame_index=frame_index)

    def chain_pose(self, theta: Any) -> FingerPose:
        """The pose of the layout's chain at joint angles ``theta`` (N,): one polyline through
        the joints (every link in 5 parts) of width ``finger_width``, the hub on joint 1 with
        link 1 drawn again over it, the layout's markers (and tag corners)."""
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (self.layout.chain.n,):
            raise SimError(f"theta must have shape ({self.layout.chain.n},), got {theta.shape}")
        joints = self.layout.chain.joint_positions(theta)
        t = np.linspace(0.0, 1.0, 6)[:-1, None]
        links = joints[:-1, None, :] + t[None] * np.diff(joints, axis=0)[:, None, :]
        line = np.concatenate((links.reshape(-1, 2), joints[-1:]))
        corners = (
            self.layout.point_positions(theta).reshape(-1, 4, 2)
            if self.layout.kind == "aruco"
            else None
        )
        return FingerPose(
            polylines=(line, line[:6]),
            widths=(self.finger_width, self.finger_width),
            markers=self.layout.positions(theta),
            hub=joints[0].copy(),
            kinds=("link", "link"),
            hub_layer=1,
            marker_corners=corners,
        )

    def render_pose(
        self, pose: FingerPose, options: RenderOptions | None = None, *, frame_index: int = 0
    ) -> np.ndarray:
        """Render the finger in ``pose`` as a uint8 BGR image (H, W, 3).

        The body's polylines (and the hub between them, ``pose.hub_layer``), then the markers
        over them, then stray blobs, occluders and the image degradations of ``options``.

        Raises:
            SimError: the pose has another number of markers than the layout, or the layout is
                ArUco and the pose gives no tag corners (a structure's pose has only centres).
        """
        opt = options or RenderOptions()
        if pose.markers.shape[0] != self.layout.n_markers:
            raise SimError(
                f"the pose has {pose.markers.shape[0]} markers, the marker layout "
                f"{self.layout.n_markers}"
            )
        if self.layout.kind == "aruco" and pose.marker_corners is None:
            raise SimError(
                "an ArUco layout needs the tags' corners (their orientation); this pose gives "
                "only marker centres: use a dot layout"
            )
        img = self._background.copy()
        self._draw_body(img, pose)
        if pose.marker_corners is None or self.layout.kind == "dot":
            r = self.layout.marker_size / 2.0
            for k, c in enumerate(pose.markers):
                if k not in opt.hide_markers:
                    self._draw_disc(img, c, r, self.marker_colour)
        else:
            self._draw_tags(img, pose.marker_corners, opt.hide_markers)
        sr = opt.stray_radius if opt.stray_radius is not None else self.layout.marker_size / 2.0
        for c in opt.stray_blobs:
            self._draw_disc(img, np.asarray(c, float), sr, self.marker_colour)
        for occ in opt.occluders:
            self._draw_disc(
                img, np.asarray(occ.centre, float), occ.radius, tuple(float(x) for x in occ.colour)
            )
        if opt.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), opt.blur_sigma)
        gain = opt.gain * (
            1.0 + opt.gain_drift * np.sin(2 * np.pi * frame_index / max(opt.drift_period, 1e-9))
        )
        if opt.gradient or gain != 1.0:
            w = self.size[0]
            ramp = (1.0 + opt.gradient * np.linspace(-0.5, 0.5, w, dtype=np.float32))[None, :, None]
            img *= gain * ramp
        if opt.noise_sigma > 0:
            # OpenCV's generator is ~3x faster than NumPy's here; seeded per frame (this resets
            # OpenCV's global RNG of the calling thread) so a frame is reproducible
            cv2.setRNGSeed(int((opt.seed * 1_000_003 + frame_index) % 2_147_483_647))
            noise = np.empty((img.shape[0], img.shape[1] * img.shape[2]), np.float32)
            # cv2's stub wants arrays for mean and sigma; OpenCV takes scalars
            cv2.randn(noise, 0.0, float(opt.noise_sigma))  # type: ignore[call-overload]
            img += noise.reshape(img.shape)
        np.maximum(img, 0.0, out=img)
        return cv2.convertScaleAbs(img)  # rounds and saturates to uint8

    def _densify(self, line: np.ndarray) -> np.ndarray:
        """``line`` with every segment longer than ``max_segment`` split into equal parts (the
        other points kept exactly)."""
        d = np.diff(line, axis=0)
        parts = np.maximum(1, np.ceil(np.hypot(d[:, 0], d[:, 1]) / self.max_segment)).astype(int)
        if np.all(parts == 1):
            return line
        seg = np.repeat(np.arange(d.shape[0]), parts)
        step = np.arange(seg.size) - np.repeat(np.cumsum(parts) - parts, parts)
        pts = line[seg] + (step / parts[seg])[:, None] * d[seg]
        return np.concatenate((pts, line[-1:]))

    def _draw_body(self, img: np.ndarray, pose: FingerPose) -> None:
        """The pose's polylines (anti-aliased, widths at the hub's image scale) and the hub."""
        lines = [self._densify(p) for p in pose.polylines]
        # one projection for the whole body
        uv = self.project(np.concatenate(lines)) if lines else np.zeros((0, 2))
        ends = np.cumsum([len(p) for p in lines])[:-1]
        hub_image = self.homography.plane_to_image(pose.hub.reshape(1, 2))
        scale = float(np.mean(1.0 / self.homography.metres_per_pixel(hub_image)))
        fixed = np.round(uv * (1 << _SHIFT)).astype(np.int32)
        polys = [p.reshape(-1, 1, 2) for p in np.split(fixed, ends)]

        def draw(k: int) -> None:
            width = max(1, round(pose.widths[k] * scale))
            colour = BODY_COLOURS[pose.polyline_kinds[k]]
            cv2.polylines(img, [polys[k]], False, colour, width, cv2.LINE_AA, _SHIFT)

        for k in range(pose.hub_layer):
            draw(k)
        hub = self.project(pose.hub.reshape(1, 2))[0]
        cv2.circle(
            img,
            tuple(int(v) for v in np.round(hub * (1 << _SHIFT))),
            round(HUB_RADIUS * scale * (1 << _SHIFT)),
            HUB_COLOUR,
            -1,
            cv2.LINE_AA,
            _SHIFT,
        )
        for k in range(pose.hub_layer, len(pose.polylines)):
            draw(k)

    def _draw_disc(
        self, img: np.ndarray, centre: np.ndarray, radius: float, colour: Sequence[float]
    ) -> None:
        """Composite a plane disc with its pixel coverage.

        Coverage = clip(0.5 - d, 0, 1) with d the signed distance [px] from the pixel centre to
        the projected edge (the map is linearised about the disc's centre, with distortion); the
        centroid of this coverage is within 0.01 px of the true one (0.006 px RMS).
        """
        uv_c = self.project(centre.reshape(1, 2))[0]
        p0, J = self._raw_to_plane_affine(uv_c)
        sv = np.linalg.svd(J, compute_uv=False)
        half = radius / max(sv[-1], 1e-12) + 2.0
        h, w = img.shape[:2]
        x0, x1 = int(np.floor(uv_c[0] - half)), int(np.ceil(uv_c[0] + half)) + 1
        y0, y1 = int(np.floor(uv_c[1] - half)), int(np.ceil(uv_c[1] + half)) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 <= x0 or y1 <= y0:
            return
        du = np.arange(x0, x1, dtype=float) - uv_c[0]
        dv = np.arange(y0, y1, dtype=float) - uv_c[1]
        # plane offset from the disc centre of every pixel centre: p = (p0 - centre) + J d
        q = p0 - centre
        px = q[0] + J[0, 0] * du[None, :] + J[0, 1] * dv[:, None]
        py = q[1] + J[1, 0] * du[None, :] + J[1, 1] * dv[:, None]
        rho = np.sqrt(px * px + py * py)
        inv = 1.0 / np.maximum(rho, 1e-15)
        gx = (px * J[0, 0] + py * J[1, 0]) * inv  # d rho / du
        gy = (px * J[0, 1] + py * J[1, 1]) * inv  # d rho / dv
        g = np.sqrt(gx * gx + gy * gy)
        alpha = np.clip(0.5 - (rho - radius) / np.maximum(g, 1e-15), 0.0, 1.0).astype(np.float32)[
            ..., None
        ]
        patch = img[y0:y1, x0:x1]
        patch *= 1.0 - alpha
        patch += alpha * np.asarray(colour, np.float32)

    def _tag_texture(self, aruco_id: int) -> np.ndarray:
        tex = self._tag_textures.get(aruco_id)
        if tex is None:
            cells = self._aruco_dict.markerSize + 2
            px = 16 * cells
            tag = cv2.aruco.generateImageMarker(self._aruco_dict, int(aruco_id), px)
            tex = cv2.copyMakeBorder(
                tag, 16, 16, 16, 16, cv2.BORDER_CONSTANT, value=255
            )  # one-cell quiet zone
            self._tag_textures[aruco_id] = tex
        return tex

    def _draw_tags(self, img: np.ndarray, corners_plane: np.ndarray, hide: Sequence[int]) -> None:
        """The layout's ArUco tags with plane corners (M, 4, 2) (TL, TR, BR, BL)."""
        h, w = img.shape[:2]
        S = 4
        for k, (spec, cp) in enumerate(zip(self.layout.markers, corners_plane, strict=False)):
            if k in hide:
                continue
            tex = self._tag_texture(int(spec.aruco_id))  # type: ignore[arg-type]  # ArUco layout
            cells = self._aruco_dict.markerSize + 2
            n_tex = tex.shape[0]
            # texture coordinates of the black square's corners TL, TR, BR, BL (pixel edges)
            a, b = 16.0, 16.0 + 16.0 * cells
            src = np.array([[a, a], [b, a], [b, b], [a, b]], np.float64) - 0.5
            dst_raw = self.project(cp)
            # quiet zone extends one cell beyond the square: bounding box with margin
            margin = np.ptp(dst_raw, axis=0).max() / cells + 3
            x0, y0 = np.floor(dst_raw.min(axis=0) - margin).astype(int)
            x1, y1 = np.ceil(dst_raw.max(axis=0) + margin).astype(int) + 1
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
            if x1 <= x0 or y1 <= y0:
                continue
            dst = (dst_raw - np.array([x0, y0])) * S + (S - 1) / 2.0
            M = cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32))
            size = ((x1 - x0) * S, (y1 - y0) * S)
            warped = cv2.warpPerspective(
                tex.astype(np.float32),
                M,
                size,
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
            mask = cv2.warpPerspective(
                np.ones((n_tex, n_tex), np.float32),
                M,
                size,
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
            warped = cv2.resize(warped, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
            alpha = cv2.resize(mask, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)[..., None]
            patch = img[y0:y1, x0:x1]
            patch *= 1.0 - alpha
            patch += warped[..., None] * np.float32(0.92)  # premultiplied: texture is 0 outside

    def with_options(self, **kwargs: Any) -> RenderOptions:
        """A :class:`RenderOptions` with the given fields (convenience for callers)."""
        return replace(RenderOptions(), **kwargs)
