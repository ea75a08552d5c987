"""Marker detection in one camera frame: coloured dots and ArUco fiducials.

Dots (:class:`DotDetector`): an HSV threshold (hue band, minimum saturation and value, so a
global change of brightness does not move the band) gives a mask; a 3x3 opening removes pixel
noise; the external contours of the mask are the candidates, kept when their area and
circularity 4 pi A / P^2 fit a dot.  The sub-pixel centroid is then computed from a soft
weight that is *linear* in the dot's coverage of each pixel -- the opponent-colour component of
the pixel along the marker hue, minus a fraction of its peak -- so anti-aliased edges, defocus
blur and a uniform lighting gain leave the centroid in place, unlike a binary-mask centroid.

ArUco (:class:`ArucoMarkerDetector`): ``cv2.aruco.ArucoDetector`` (OpenCV >= 4.7) finds and
decodes the tags; their corners are refined by fitting lines to the black square's edges
(:func:`refine_square_corners`); the centre is the intersection of the tag's diagonals (exact
under perspective).

Both return :class:`Detections` in raw (distorted) pixel coordinates.  Work can be restricted to
regions of interest (the tracker passes windows around the predicted marker positions).

See src/finray_tracker/README.md.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from .errors import TrackerError

__all__ = [
    "ARUCO_REFINEMENT",
    "ArucoMarkerDetector",
    "Detections",
    "DotDetector",
    "DotParams",
    "Roi",
    "aruco_available",
    "merge_rois",
    "refine_square_corners",
]

#: A region of interest: (x0, y0, x1, y1), half-open pixel bounds.
Roi = tuple[int, int, int, int]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int_]


@dataclass
class Detections:
    """Markers found in one frame (unordered).

    Attributes:
        uv: (K, 2) centroids, raw image pixels (column, row), pixel centres at integers.
        confidence: (K,) in [0, 1].
        area: (K,) blob area [px^2] (pixels of the filled contour; dots) or tag area (ArUco).
        ids: (K,) ArUco ids, -1 for dots.
        corners: (K, 4, 2) ArUco corners (TL, TR, BR, BL of the tag) or None for dots.
    """

    uv: FloatArray
    confidence: FloatArray
    area: FloatArray
    ids: IntArray
    corners: FloatArray | None = None

    @classmethod
    def empty(cls, with_corners: bool = False) -> Detections:
        return cls(
            np.zeros((0, 2)),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0, dtype=int),
            np.zeros((0, 4, 2)) if with_corners else None,
        )

    def __len__(self) -> int:
        return int(self.uv.shape[0])

    def select(self, keep: npt.NDArray[np.bool_]) -> Detections:
        return Detections(
            self.uv[keep],
            self.confidence[keep],
            self.area[keep],
            self.ids[keep],
            None if self.corners is None else self.corners[keep],
        )

    @staticmethod
    def concatenate(parts: Sequence[Detections]) -> Detections:
        if not parts:
            return Detections.empty()
        corners = None if parts[0].corners is None else np.concatenate([p.corners for p in parts])
        return Detections(
            np.concatenate([p.uv for p in parts]),
            np.concatenate([p.confidence for p in parts]),
            np.concatenate([p.area for p in parts]),
            np.concatenate([p.ids for p in parts]),
            corners,
        )


def merge_rois(rois: Sequence[Roi], shape: tuple[int, int]) -> list[Roi]:
    """Clip ROIs to the image and merge overlapping ones (so no blob is cut between two)."""
    h, w = shape[:2]
    boxes = []
    for rx0, ry0, rx1, ry1 in rois:
        x0, y0, x1, y1 = max(0, int(rx0)), max(0, int(ry0)), min(w, int(rx1)), min(h, int(ry1))
        if x1 > x0 and y1 > y0:
            boxes.append([x0, y0, x1, y1])
    merged = True
    while merged and len(boxes) > 1:
        merged = False
        out: list[list[int]] = []
        for b in boxes:
            for o in out:
                if b[0] < o[2] and o[0] < b[2] and b[1] < o[3] and o[1] < b[3]:
                    o[0], o[1], o[2], o[3] = (
                        min(o[0], b[0]),
                        min(o[1], b[1]),
                        max(o[2], b[2]),
                        max(o[3], b[3]),
                    )
                    merged = True
                    break
            else:
                out.append(b)
        boxes = out
    return [(b[0], b[1], b[2], b[3]) for b in boxes]


@dataclass(frozen=True)
class DotParams:
    """Dot detector settings (OpenCV HSV scale: hue 0..180, saturation and value 0..255).

    Attributes:
        hue: (low, high) hue band; low > high wraps through 0 (for red).
        sat_min, val_min: minimum saturation and value of dot pixels.
        area_min, area_max: accepted blob area [px^2].
        circularity_min: accepted 4 pi A / P^2 (1 for a disc; pixelated small discs give ~0.85).
        open_kernel: size of the morphological opening that removes pixel noise (0: none).
        roundness_min: accepted minor/major axis ratio of the blob's weighted second moments (a dot
            partly hidden or touching another blob is elongated, and its centroid biased).
        weight_floor: fraction of the blob's peak colour score subtracted before the weighted
        centroid. pad: pixels added around each blob for the weighted centroid (covers blurred
        edges).
    """

    hue: tuple[float, float] = (40.0, 85.0)
    sat_min: int = 80
    val_min: int = 40
    area_min: float = 15.0
    area_max: float = 3000.0
    circularity_min: float = 0.55
    roundness_min: float = 0.92
    open_kernel: int = 3
    weight_floor: float = 0.25
    pad: int = 3

    def __post_init__(self) -> None:
        lo, hi = self.hue
        if not (0 <= lo <= 180 and 0 <= hi <= 180):
            raise TrackerError(f"hue band must lie in [0, 180], got {self.hue}")
        if not (0 <= self.sat_min <= 255 and 0 <= self.val_min <= 255):
            raise TrackerError("sat_min and val_min must lie in [0, 255]")
        if not (0 < self.area_min < self.area_max):
            raise TrackerError(
                f"need 0 < area_min < area_max, got {self.area_min}, {self.area_max}"
            )
        if (
            not (0 <= self.circularity_min <= 1)
            or not (0 <= self.roundness_min < 0.96)
            or not (0 <= self.weight_floor < 1)
        ):
            raise TrackerError(
                "circularity_min must be in [0, 1], roundness_min in [0, 0.96), weight_floor in "
                "[0, 1)"
            )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DotParams:
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise TrackerError(
                f"unknown dot detector parameter(s) {sorted(unknown)} (known: {sorted(known)})"
            )
        kw = dict(data)
        if "hue" in kw:
            kw["hue"] = tuple(float(x) for x in kw["hue"])
        return cls(**kw)

    @property
    def hue_centre(self) -> float:
        lo, hi = self.hue
        return (lo + hi) / 2.0 if lo <= hi else ((lo + hi + 180.0) / 2.0) % 180.0


class DotDetector:
    """Coloured-dot detector (HSV threshold + contours + coverage-weighted sub-pixel centroid)."""

    def __init__(self, params: DotParams | None = None) -> None:
        self.params = params or DotParams()
        p = self.params
        hsv = np.array([[[int(round(p.hue_centre)) % 180, 255, 255]]], dtype=np.uint8)
        bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR).reshape(3).astype(np.float32)
        d = bgr - bgr.mean()
        self._chroma = (d / np.linalg.norm(d)).astype(np.float32)
        lo, hi = int(np.floor(p.hue[0])), int(np.ceil(p.hue[1]))

        def band(a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
            return (
                np.array([a, p.sat_min, p.val_min], np.uint8),
                np.array([b, 255, 255], np.uint8),
            )

        self._bands = [band(lo, hi)] if lo <= hi else [band(0, hi), band(lo, 180)]
        k = p.open_kernel
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) if k > 1 else None
        self._dilate = (
            cv2.getStructuringElement(cv2.MORPH_RECT, (2 * p.pad + 1, 2 * p.pad + 1))
            if p.pad > 0
            else None
        )
        self._kernel3 = np.ones((3, 3), np.uint8)

    def mask(self, bgr: np.ndarray) -> np.ndarray:
        """Binary mask (uint8 0/255) of dot-coloured pixels after the opening."""
        hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
        m = cv2.inRange(hsv, self._bands[0][0], self._bands[0][1])
        for lo, hi in self._bands[1:]:
            m = cv2.bitwise_or(m, cv2.inRange(hsv, lo, hi))
        if self._kernel is not None:
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, self._kernel)
        return m

    def detect(self, image: np.ndarray, rois: Sequence[Roi] | None = None) -> Detections:
        """Find dots in a BGR image (uint8, HxWx3), in the whole frame or only inside ``rois``."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise TrackerError(
                f"dot detection needs a uint8 BGR image, got {image.dtype} {image.shape}"
            )
        h, w = image.shape[:2]
        if rois is None:
            return self._detect_window(image, 0, 0, (True, True, True, True))
        parts = []
        for x0, y0, x1, y1 in merge_rois(rois, (h, w)):
            sub = image[y0:y1, x0:x1]
            parts.append(self._detect_window(sub, x0, y0, (x0 == 0, y0 == 0, x1 == w, y1 == h)))
        return Detections.concatenate(parts)

    def _detect_window(
        self, img: np.ndarray, ox: int, oy: int, at_edge: tuple[bool, bool, bool, bool]
    ) -> Detections:
        p = self.params
        m = self.mask(img)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        hh, ww = m.shape
        uv, conf, area = [], [], []
        for c in contours:
            a = cv2.contourArea(c)
            if not (p.area_min <= a <= p.area_max):
                continue
            x, y, bw, bh = cv2.boundingRect(c)
            # a blob cut by the window border (not the image border) would give a biased centroid
            if (
                (x == 0 and not at_edge[0])
                or (y == 0 and not at_edge[1])
                or (x + bw >= ww and not at_edge[2])
                or (y + bh >= hh and not at_edge[3])
            ):
                continue
            per = cv2.arcLength(c, True)
            circ = 4.0 * np.pi * a / (per * per) if per > 0 else 0.0
            if circ < p.circularity_min:
                continue
            c_uv = self._weighted_centroid(img, m, c, x, y, bw, bh)
            if c_uv is None:
                continue
            if c_uv[3] < p.roundness_min:
                # cut by an occluder or merged with another blob: its centroid would be biased
                continue
            uv.append((c_uv[0] + ox, c_uv[1] + oy))
            # confidence: circularity relative to a well-sampled disc (~0.85 after pixelation) and
            # roundness relative to a clean one (>= 0.96 with noise and blur)
            c_circ = (circ - p.circularity_min) / max(0.85 - p.circularity_min, 1e-6)
            c_round = (c_uv[3] - p.roundness_min) / max(0.96 - p.roundness_min, 1e-6)
            conf.append(float(np.clip(min(c_circ, c_round), 0.0, 1.0)))
            area.append(c_uv[2])
        if not uv:
            return Detections.empty()
        n = len(uv)
        return Detections(
            np.asarray(uv, dtype=float),
            np.asarray(conf),
            np.asarray(area),
            np.full(n, -1, dtype=int),
        )

    def _weighted_centroid(
        self,
        img: np.ndarray,
        mask: np.ndarray,
        contour: np.ndarray,
        x: int,
        y: int,
        bw: int,
        bh: int,
    ) -> tuple[float, float, float, float] | None:
        """(u, v, area, roundness) of the blob ``contour`` (bounding box x, y, bw, bh), None if it
        has no positive colour score."""
        pad = self.params.pad
        hh, ww = img.shape[:2]
        x0, y0 = max(0, x - pad), max(0, y - pad)
        x1, y1 = min(ww, x + bw + pad), min(hh, y + bh + pad)
        win = img[y0:y1, x0:x1]
        support: np.ndarray = np.zeros(win.shape[:2], np.uint8)
        cv2.drawContours(support, [contour], 0, 255, -1, offset=(-x0, -y0))
        area = float(cv2.countNonZero(support))
        others = cv2.bitwise_and(mask[y0:y1, x0:x1], cv2.bitwise_not(support))  # neighbouring blobs
        if self._dilate is not None:
            support = cv2.dilate(support, self._dilate)
            # the fringe may not reach into a neighbouring blob (two dots close together)
            support = cv2.bitwise_and(support, cv2.bitwise_not(cv2.dilate(others, self._kernel3)))
        score = cv2.transform(win, self._chroma.reshape(1, 3)).reshape(win.shape[:2])
        inside = support > 0
        vals = score[inside]
        if vals.size == 0:
            return None
        k = max(1, vals.size // 20)
        peak = float(np.partition(vals, vals.size - k)[vals.size - k])  # 95th percentile
        if peak <= 0:
            return None
        wgt = np.where(inside, score - self.params.weight_floor * peak, 0.0)
        np.maximum(wgt, 0.0, out=wgt)
        tot = float(wgt.sum())
        if tot <= 0:
            return None
        cols = np.arange(x0, x1, dtype=float) - x0
        rows = np.arange(y0, y1, dtype=float) - y0
        cu = float(wgt.sum(axis=0) @ cols) / tot
        cv = float(wgt.sum(axis=1) @ rows) / tot
        # roundness: minor/major axis ratio of the weighted second moments (1 for a disc; a dot
        # cut by an occluder or merged with a neighbour is elongated)
        dc, dr = cols - cu, rows - cv
        m20 = float(wgt.sum(axis=0) @ (dc * dc)) / tot
        m02 = float(wgt.sum(axis=1) @ (dr * dr)) / tot
        m11 = float(dr @ wgt @ dc) / tot
        tr, det = m20 + m02, m20 * m02 - m11 * m11
        disc = np.sqrt(max(tr * tr / 4.0 - det, 0.0))
        lmax, lmin = tr / 2.0 + disc, tr / 2.0 - disc
        roundness = float(np.sqrt(max(lmin, 0.0) / lmax)) if lmax > 0 else 0.0
        return cu + x0, cv + y0, area, roundness


def aruco_available() -> bool:
    """True when this OpenCV has ``cv2.aruco.ArucoDetector`` (OpenCV >= 4.7)."""
    return hasattr(cv2, "aruco") and hasattr(cv2.aruco, "ArucoDetector")


def _aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    if not aruco_available():
        raise TrackerError(
            f"ArUco markers need OpenCV >= 4.7 (cv2.aruco.ArucoDetector); this is OpenCV "
            f"{cv2.__version__}. Install it with 'pip install opencv-python-headless' or use dot "
            f"markers."
        )
    code = getattr(cv2.aruco, name, None)
    if not isinstance(code, int) or not name.startswith("DICT_"):
        raise TrackerError(f"unknown ArUco dictionary {name!r} (e.g. DICT_4X4_50)")
    return cv2.aruco.getPredefinedDictionary(code)


#: Corner refinement methods of :class:`ArucoMarkerDetector`, and the offset [px] that brings
#: their corners to OpenCV's pixel-centre convention.  ``lines`` (the default,
#: :func:`refine_square_corners`) fits a straight line to each edge of the tag's black square and
#: intersects them.  The AprilTag refinement reports corners with pixel centres at +0.5
#: (AprilRobotics/apriltag issue #121; measured here on rendered tags) and is by far the slowest.
#: ``subpix`` (cornerSubPix) slides along the edges of a tag's L-shaped corners and rotates small
#: tags by a few hundredths of a radian; ``contour`` has a similar bias.
ARUCO_REFINEMENT = {"lines": 0.0, "apriltag": 0.5, "subpix": 0.0, "contour": 0.0, "none": 0.0}


def refine_square_corners(
    gray: np.ndarray,
    corners: npt.ArrayLike,
    *,
    half: float = 2.5,
    step: float = 0.5,
    samples: int = 12,
    margin: float = 0.18,
    max_shift: float = 1.5,
) -> FloatArray:
    """Sub-pixel corners of dark squares on a light surround (ArUco tags' black borders).

    Each edge is sampled at ``samples`` points away from the corners (``margin`` of its length at
    each end); along the outward normal the intensity profile (+-``half`` px, ``step`` px apart,
    bilinear) has its steepest dark-to-light rise located by a parabola through the gradient
    peak; a total-least-squares line through those points per edge, and adjacent lines
    intersected, give the corners.  Corners that would move by more than ``max_shift`` px keep
    their input value.

    Args:
        gray: grey image (H, W).
        corners: (K, 4, 2) corners in OpenCV's clockwise order (TL, TR, BR, BL of the tag).
    """
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    if c.shape[0] == 0:
        return c
    d = np.roll(c, -1, axis=1) - c  # edge i: corner i -> i+1
    tdir = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)
    normal = np.stack((tdir[..., 1], -tdir[..., 0]), axis=-1)  # outward for clockwise corners
    ts = np.linspace(margin, 1.0 - margin, samples)
    base = c[:, :, None, :] + ts[None, None, :, None] * d[:, :, None, :]  # (K, 4, S, 2)
    offs = np.arange(-half, half + 1e-9, step)
    pts = (
        base[..., None, :] + offs[None, None, None, :, None] * normal[:, :, None, None, :]
    )  # (K, 4, S, P, 2)
    prof = cv2.remap(
        np.asarray(gray, np.float32),
        pts[..., 0].astype(np.float32).reshape(1, -1),
        pts[..., 1].astype(np.float32).reshape(1, -1),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).reshape(pts.shape[:-1])
    grad = np.diff(prof, axis=-1)  # signed: dark inside -> light outside
    mid = 0.5 * (offs[1:] + offs[:-1])
    j = np.clip(np.argmax(grad, axis=-1), 1, grad.shape[-1] - 2)
    gm, g0, gp = (np.take_along_axis(grad, (j + o)[..., None], -1)[..., 0] for o in (-1, 0, 1))
    den = gm - 2.0 * g0 + gp
    safe = np.abs(den) > 1e-9
    frac = np.where(safe, 0.5 * (gm - gp) / np.where(safe, den, 1.0), 0.0)
    edge = base + (mid[j] + np.clip(frac, -0.5, 0.5) * step)[..., None] * normal[:, :, None, :]
    cen = edge.mean(axis=2)
    X = edge - cen[:, :, None, :]
    _, vecs = np.linalg.eigh(np.einsum("kesi,kesj->keij", X, X))
    dirs = vecs[..., :, 1]  # principal direction of each edge
    p1, d1 = np.roll(cen, 1, axis=1), np.roll(dirs, 1, axis=1)  # corner i = edge (i-1) x edge i
    rhs = cen - p1
    det = -d1[..., 0] * dirs[..., 1] + d1[..., 1] * dirs[..., 0]
    ok = np.abs(det) > 1e-9
    t = (-rhs[..., 0] * dirs[..., 1] + rhs[..., 1] * dirs[..., 0]) / np.where(ok, det, 1.0)
    out = p1 + t[..., None] * d1
    ok &= np.linalg.norm(out - c, axis=-1) <= max_shift
    return np.where(ok[..., None], out, c)


class ArucoMarkerDetector:
    """ArUco detector (OpenCV >= 4.7); the centre is the crossing of the tag's diagonals.

    Args:
        dictionary: OpenCV predefined dictionary name.
        ids: accepted ids (others are dropped); None accepts all.
        refinement: corner refinement, a key of :data:`ARUCO_REFINEMENT` (default ``lines``: the
            most accurate on small tags, and fast).
    """

    def __init__(
        self,
        dictionary: str = "DICT_4X4_50",
        *,
        ids: Sequence[int] | None = None,
        refinement: str = "lines",
    ) -> None:
        if refinement not in ARUCO_REFINEMENT:
            raise TrackerError(
                f"unknown ArUco corner refinement {refinement!r} (use one of "
                f"{sorted(ARUCO_REFINEMENT)})"
            )
        self.dictionary_name = dictionary
        self.dictionary = _aruco_dictionary(dictionary)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = {
            "lines": cv2.aruco.CORNER_REFINE_NONE,
            "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
            "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
            "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
            "none": cv2.aruco.CORNER_REFINE_NONE,
        }[refinement]
        self._offset = ARUCO_REFINEMENT[refinement]
        self._lines = refinement == "lines"
        self._detector = cv2.aruco.ArucoDetector(self.dictionary, params)
        self.ids = None if ids is None else {int(i) for i in ids}

    def detect(self, image: np.ndarray, rois: Sequence[Roi] | None = None) -> Detections:
        """Find tags in a BGR or grey image; with ``rois``, in their union bounding box."""
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        ox = oy = 0
        if rois:
            boxes = merge_rois(rois, gray.shape)
            if boxes:
                b = np.array(boxes)
                ox, oy, x1, y1 = (
                    int(b[:, 0].min()),
                    int(b[:, 1].min()),
                    int(b[:, 2].max()),
                    int(b[:, 3].max()),
                )
                gray = gray[oy:y1, ox:x1]
        corners, found_ids, conf, _ = self._detector.detectMarkersWithConfidence(gray)
        if found_ids is None or len(found_ids) == 0:
            return Detections.empty(with_corners=True)
        cs = np.asarray(corners, dtype=float).reshape(-1, 4, 2)
        if self._lines:
            cs = refine_square_corners(gray, cs)
        cs = cs + np.array([ox, oy], dtype=float) - self._offset
        ids = np.asarray(found_ids, dtype=int).reshape(-1)
        conf = (
            np.clip(np.asarray(conf, dtype=float).reshape(-1), 0.0, 1.0)
            if conf is not None
            else np.ones(len(ids))
        )
        keep = np.ones(len(ids), bool) if self.ids is None else np.isin(ids, list(self.ids))
        # duplicate ids (a tag seen twice is impossible): drop all copies rather than guess
        uniq, counts = np.unique(ids, return_counts=True)
        keep &= ~np.isin(ids, uniq[counts > 1])
        cs, ids, conf = cs[keep], ids[keep], conf[keep]
        centre = np.array([_diagonal_crossing(c) for c in cs]).reshape(-1, 2)
        d1 = cs[:, 2] - cs[:, 0]
        d2 = cs[:, 3] - cs[:, 1]
        area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
        return Detections(centre, conf, area, ids, cs)


def _diagonal_crossing(c: FloatArray) -> FloatArray:
    """Intersection of the diagonals TL-BR and TR-BL of a quadrilateral (the projected centre)."""
    p, r = c[0], c[2] - c[0]
    q, s = c[1], c[3] - c[1]
    den = r[0] * s[1] - r[1] * s[0]
    if abs(den) < 1e-12:
        centre: FloatArray = c.mean(axis=0)
        return centre
    t = ((q - p)[0] * s[1] - (q - p)[1] * s[0]) / den
    crossing: FloatArray = p + t * r
    return crossing
