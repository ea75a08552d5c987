"""Camera calibration: intrinsics from board views, and the image -> finger-plane homography.

``finray-camera-calibrate`` (see README "Calibration"):

1. ``intrinsics``: 10-20 views of a checkerboard or ArUco grid board held at varied angles ->
   ``cv2.calibrateCamera`` -> camera YAML (ROS camera_calibration format).
2. ``plane``: one view of a board lying *in the finger plane* -> board corners, undistorted
   with the intrinsics -> homography from undistorted pixels to the board plane -> placed in
   ``finray_base`` either by the board's known pose (``--board-pose X Y ANGLE``) or, better,
   by a frame of the finger at rest (``--rest-image``): the straight finger's dots are fitted
   rigidly to the layout's rest positions, which puts joint 1 at the origin and the finger on +x.
3. ``board``: write a printable board image.

Board frame: the board's own corner coordinates (OpenCV: x along the first row, y down the
rows) are mirrored in y, ``(x, -y)``, so that the board frame's z faces the camera like
finray_base's (docs/conventions.md).  ``cv2.findChessboardCornersSB`` numbers the corners of a
chessboard with one odd and one even count from the pattern's colours (the corner whose outer
square is white, as :func:`board_image` prints it), so such boards are unambiguous; for square
or even x even boards the order can flip by a half turn -- use those only with ``--rest-image``.
"""

from __future__ import annotations

import argparse
import glob
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from .angles import MarkerLayout, default_config_dir
from .camera import CameraModel, PlaneHomography
from .detect import ArucoMarkerDetector, DotDetector, DotParams, _aruco_dictionary
from .errors import TrackerError

__all__ = [
    "BoardObservation",
    "BoardSpec",
    "IntrinsicsResult",
    "PlaneResult",
    "align_to_rest_pose",
    "board_image",
    "calibrate_intrinsics",
    "estimate_plane_homography",
    "find_board",
    "main",
    "pose_matrix",
]


@dataclass(frozen=True)
class BoardSpec:
    """A calibration board.

    Attributes:
        kind: ``checkerboard`` or ``aruco`` (an OpenCV ArUco GridBoard).
        cols, rows: inner corners (checkerboard) or markers (ArUco) per row / column.
        square: checker square side, or ArUco marker side [m].
        separation: gap between ArUco markers [m].
        dictionary: ArUco dictionary name.
    """

    kind: str
    cols: int
    rows: int
    square: float
    separation: float = 0.0
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if self.kind not in ("checkerboard", "aruco"):
            raise TrackerError(f"board kind must be 'checkerboard' or 'aruco', got {self.kind!r}")
        if self.cols < 2 or self.rows < 2 or not self.square > 0 or self.separation < 0:
            raise TrackerError(f"invalid board {self}: need >= 2 x 2, square > 0, separation >= 0")
        if self.kind == "aruco" and not self.separation > 0:
            raise TrackerError("an ArUco board needs a marker separation > 0")

    @classmethod
    def parse(cls, text: str) -> BoardSpec:
        """``checkerboard:COLSxROWS:SQUARE`` (inner corners, metres) or
        ``aruco:COLSxROWS:MARKER:SEPARATION[:DICT]``."""
        parts = text.split(":")
        try:
            kind = parts[0]
            cols, rows = (int(x) for x in parts[1].lower().split("x"))
            if kind == "checkerboard" and len(parts) == 3:
                return cls(kind, cols, rows, float(parts[2]))
            if kind == "aruco" and len(parts) in (4, 5):
                return cls(
                    kind,
                    cols,
                    rows,
                    float(parts[2]),
                    float(parts[3]),
                    parts[4] if len(parts) == 5 else "DICT_4X4_50",
                )
        except (IndexError, ValueError):
            pass
        raise TrackerError(
            f"cannot parse board {text!r}: use checkerboard:9x6:0.010 or "
            "aruco:5x7:0.010:0.002[:DICT_4X4_50]"
        )

    def grid_board(self) -> cv2.aruco.GridBoard:
        return cv2.aruco.GridBoard(
            (self.cols, self.rows), self.square, self.separation, _aruco_dictionary(self.dictionary)
        )

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the printed pattern in board coordinates (OpenCV, y down) [m]."""
        if self.kind == "checkerboard":
            s = self.square
            return -s, -s, self.cols * s, self.rows * s
        pitch = self.square + self.separation
        return 0.0, 0.0, self.cols * pitch - self.separation, self.rows * pitch - self.separation


@dataclass
class BoardObservation:
    """Board corners found in one image: ``image_points`` (P, 2) raw pixels and
    ``object_points`` (P, 2) board coordinates (OpenCV frame, y down) [m]."""

    image_points: np.ndarray
    object_points: np.ndarray


def find_board(image: np.ndarray, board: BoardSpec) -> BoardObservation | None:
    """Detect the board's corners (sub-pixel); None if the board is not found."""
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    if board.kind == "checkerboard":
        ok, corners = cv2.findChessboardCornersSB(
            gray,
            (board.cols, board.rows),
            flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY,
        )
        if not ok:
            return None
        jj, ii = np.mgrid[0 : board.rows, 0 : board.cols]
        obj = np.stack((ii.ravel(), jj.ravel()), axis=1).astype(float) * board.square
        return BoardObservation(corners.reshape(-1, 2).astype(float), obj)
    grid = board.grid_board()
    found = ArucoMarkerDetector(
        board.dictionary, ids=np.asarray(grid.getIds()).ravel().tolist()
    ).detect(gray)
    if len(found) < 2:
        return None
    assert found.corners is not None  # ArUco detections carry their corners
    marker_corners = [c.reshape(1, 4, 2).astype(np.float32) for c in found.corners]
    ids = found.ids.reshape(-1, 1).astype(np.int32)
    obj_points, img_points = grid.matchImagePoints(marker_corners, ids)
    if obj_points is None or len(obj_points) < 8:
        return None
    return BoardObservation(
        np.asarray(img_points, float).reshape(-1, 2),
        np.asarray(obj_points, float).reshape(-1, 3)[:, :2],
    )


def board_image(
    board: BoardSpec, px_per_m: float, margin: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """A printable image of the board and the 3x3 map from board coordinates [m] (OpenCV frame)
    to its pixel coordinates (pixel centres at integers)."""
    x0, y0, x1, y1 = board.extent
    w = int(np.ceil((x1 - x0 + 2 * margin) * px_per_m))
    h = int(np.ceil((y1 - y0 + 2 * margin) * px_per_m))
    A = np.array(
        [
            [px_per_m, 0, (margin - x0) * px_per_m - 0.5],
            [0, px_per_m, (margin - y0) * px_per_m - 0.5],
            [0, 0, 1],
        ]
    )
    img = np.full((h, w), 255, np.uint8)

    def px(x: float, y: float) -> tuple[int, int]:
        p = A @ [x, y, 1.0]
        return int(round(p[0] + 0.5)), int(round(p[1] + 0.5))  # pixel-edge coordinates

    if board.kind == "checkerboard":
        s = board.square
        for a in range(board.cols + 1):
            for b in range(board.rows + 1):
                if (a + b) % 2 == 1:
                    # outer corner squares white: OpenCV's SB detector then starts at (0, 0)
                    u0, v0 = px((a - 1) * s, (b - 1) * s)
                    u1, v1 = px(a * s, b * s)
                    img[v0:v1, u0:u1] = 0
    else:
        grid = board.grid_board()
        dictionary = grid.getDictionary()
        for mid, corners in zip(
            np.asarray(grid.getIds()).ravel(), grid.getObjPoints(), strict=True
        ):
            c = np.asarray(corners).reshape(-1, 3)
            u0, v0 = px(c[0, 0], c[0, 1])
            u1, v1 = px(c[2, 0], c[2, 1])
            img[v0:v1, u0:u1] = cv2.aruco.generateImageMarker(dictionary, int(mid), u1 - u0)
    return img, A


@dataclass
class IntrinsicsResult:
    """Outcome of :func:`calibrate_intrinsics` (SciPy-style flags)."""

    camera: CameraModel | None
    rms: float
    per_view_rms: np.ndarray
    n_views: int
    success: bool
    message: str


def calibrate_intrinsics(
    images: Sequence[np.ndarray],
    board: BoardSpec,
    *,
    max_rms: float = 1.0,
    rational: bool = False,
    k_coefficients: int = 2,
    min_views: int = 4,
    camera_name: str = "finray_camera",
    max_iter: int = 100,
    eps: float = 1e-9,
) -> IntrinsicsResult:
    """Camera matrix and distortion from several views of a board.

    Args:
        images: views (all the same size).
        board: the board.
        max_rms: reprojection RMS [px] above which the result is reported as failed.
        rational: fit the 8-coefficient rational model instead of plumb_bob (5 coefficients).
        k_coefficients: radial coefficients fitted for plumb_bob, 2 (k3 fixed at 0, the default of
            ROS camera_calibration: k3 is poorly constrained unless the board reaches the image
            corners) or 3.
        min_views: fewer usable views is a failure.
        max_iter, eps: termination of the Levenberg-Marquardt refinement.
    """
    obs = [find_board(im, board) for im in images]
    used = [o for o in obs if o is not None]
    if not images:
        raise TrackerError("no images given")
    h, w = images[0].shape[:2]
    if len(used) < min_views:
        return IntrinsicsResult(
            None,
            float("nan"),
            np.zeros(0),
            len(used),
            False,
            f"board found in {len(used)} of {len(images)} images, need {min_views}",
        )
    objp = [
        np.concatenate((o.object_points, np.zeros((len(o.object_points), 1))), axis=1).astype(
            np.float32
        )
        for o in used
    ]
    imgp = [o.image_points.astype(np.float32).reshape(-1, 1, 2) for o in used]
    if k_coefficients not in (2, 3):
        raise TrackerError(f"k_coefficients must be 2 or 3, got {k_coefficients}")
    flags = (
        cv2.CALIB_RATIONAL_MODEL if rational else (cv2.CALIB_FIX_K3 if k_coefficients == 2 else 0)
    )
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, int(max_iter), float(eps))
    rms, K, D, rvecs, tvecs = cv2.calibrateCamera(
        objp, imgp, (w, h), None, None, flags=flags, criteria=crit
    )
    per_view = []
    for op, ip, rv, tv in zip(objp, imgp, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(op, rv, tv, K, D)
        per_view.append(float(np.sqrt(np.mean(np.sum((proj - ip) ** 2, axis=-1)))))
    D = np.asarray(D, float).ravel()[: 8 if rational else 5]
    cam = CameraModel(w, h, K, D, "rational_polynomial" if rational else "plumb_bob", camera_name)
    ok = bool(rms <= max_rms)
    return IntrinsicsResult(
        cam,
        float(rms),
        np.array(per_view),
        len(used),
        ok,
        f"reprojection RMS {rms:.3f} px over {len(used)} views"
        + ("" if ok else f" exceeds {max_rms} px"),
    )


def pose_matrix(x: float, y: float, angle: float) -> np.ndarray:
    """3x3 planar rigid transform: rotate by ``angle`` [rad] then translate by (x, y) [m]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


_MIRROR = np.diag(
    [1.0, -1.0, 1.0]
)  # OpenCV board frame (y down) -> board frame with z to the camera


@dataclass
class PlaneResult:
    """Outcome of :func:`estimate_plane_homography` / :func:`align_to_rest_pose`.

    Attributes:
        homography: undistorted image -> plane (board frame, or finray_base after alignment).
        rms_m: RMS residual of the board corners (or rest-pose markers) in the plane [m].
        rms_px: the same residual back in the image [px].
        n_points: correspondences used.
        success, message: SciPy-style status.
    """

    homography: PlaneHomography | None
    rms_m: float
    rms_px: float
    n_points: int
    success: bool
    message: str


def estimate_plane_homography(
    image: np.ndarray,
    board: BoardSpec,
    camera: CameraModel,
    *,
    board_pose: tuple[float, float, float] | None = None,
    max_rms_px: float = 0.5,
) -> PlaneResult:
    """Homography from undistorted pixels to the plane the board lies in.

    Without ``board_pose`` the plane frame is the board frame (origin at the board's first
    corner, x along its first row, y mirrored so z faces the camera); with ``board_pose = (x, y,
    angle)`` that frame is placed at (x, y) [m], rotated by ``angle`` [rad] in finray_base.
    """
    obs = find_board(image, board)
    if obs is None:
        return PlaneResult(None, float("nan"), float("nan"), 0, False, "board not found")
    uv = camera.undistort_pixels(obs.image_points)
    T = _MIRROR if board_pose is None else pose_matrix(*board_pose) @ _MIRROR
    xy = obs.object_points @ T[:2, :2].T + T[:2, 2]
    hom = PlaneHomography.from_points(
        uv,
        xy,
        frame_id="finray_base" if board_pose is not None else "board",
        image_frame_id=camera.frame_id,
    )
    back = hom.plane_to_image(xy)
    rms_px = float(np.sqrt(np.mean(np.sum((back - uv) ** 2, axis=1))))
    ok = rms_px <= max_rms_px
    return PlaneResult(
        hom,
        hom.rms_error,
        rms_px,
        len(uv),
        ok,
        f"{len(uv)} corners, residual {rms_px:.3f} px"
        + ("" if ok else f" exceeds {max_rms_px} px"),
    )


def _rigid_fit(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, float]:
    """Proper 2-D rigid transform T (3x3) minimising |T src - dst|; returns (T, RMS)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - cs, dst - cd
    ang = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b))
    T = pose_matrix(0.0, 0.0, ang)
    T[:2, 2] = cd - T[:2, :2] @ cs
    res = src @ T[:2, :2].T + T[:2, 2] - dst
    return T, float(np.sqrt(np.mean(np.sum(res**2, axis=1))))


def align_to_rest_pose(
    board_homography: PlaneHomography,
    rest_image: np.ndarray,
    camera: CameraModel,
    layout: MarkerLayout,
    *,
    dots: DotParams | None = None,
    max_rms: float = 0.001,
) -> PlaneResult:
    """Place the board-plane homography in finray_base from a frame of the straight finger.

    The dots of ``rest_image`` (finger at rest, all theta = 0) are mapped to the board plane,
    ordered along their line and fitted rigidly (rotation + translation: the board already fixed
    the metric scale and handedness) to the layout's rest positions; both directions along the
    line are tried and the better fit is kept (the paper layout is not symmetric: 13 mm first
    link, 29 mm last).
    """
    if layout.kind != "dot":
        raise TrackerError("rest-pose alignment uses the coloured-dot layout")
    det = DotDetector(dots).detect(
        rest_image if rest_image.ndim == 3 else cv2.cvtColor(rest_image, cv2.COLOR_GRAY2BGR)
    )
    M = layout.n_markers
    if len(det) != M:
        return PlaneResult(
            None,
            float("nan"),
            float("nan"),
            len(det),
            False,
            f"found {len(det)} dots in the rest image, the layout has {M}",
        )
    q = board_homography.image_to_plane(camera.undistort_pixels(det.uv))
    centred = q - q.mean(axis=0)
    direction = np.linalg.svd(centred, full_matrices=False)[2][0]
    q = q[np.argsort(centred @ direction)]
    rest = layout.positions(np.zeros(layout.chain.n))
    fits = [_rigid_fit(q, rest), _rigid_fit(q[::-1], rest)]
    (T, rms), (_, other) = sorted(fits, key=lambda f: f[1])
    if other < 3 * rms + 1e-4:
        return PlaneResult(
            None,
            rms,
            float("nan"),
            M,
            False,
            "rest pose is ambiguous: the layout looks the same from both ends",
        )
    hom = PlaneHomography(
        T @ board_homography.H, "finray_base", board_homography.image_frame_id, rms
    )
    px = float(rms / np.median(hom.metres_per_pixel(det.uv)))
    ok = rms <= max_rms
    return PlaneResult(
        hom,
        rms,
        px,
        M,
        ok,
        f"rest-pose fit of {M} dots, residual {rms * 1e3:.3f} mm"
        + ("" if ok else f" exceeds {max_rms * 1e3:.1f} mm"),
    )


# ---------------------------------------------------------------------- CLI
def _read_images(patterns: Sequence[str]) -> list[np.ndarray]:
    paths: list[str] = []
    for p in patterns:
        paths.extend(sorted(glob.glob(p)) or [p])
    images = []
    for p in paths:
        im = cv2.imread(p, cv2.IMREAD_COLOR)
        if im is None:
            raise TrackerError(f"Could not read image {p}")
        images.append(im)
    return images


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="finray-camera-calibrate", description="finray camera and finger-plane calibration"
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("intrinsics", help="camera matrix and distortion from board views")
    a.add_argument("images", nargs="+", help="board images (globs allowed)")
    a.add_argument(
        "--board", required=True, help="checkerboard:9x6:0.010 or aruco:5x7:0.010:0.002[:DICT]"
    )
    a.add_argument(
        "--rational", action="store_true", help="8-coefficient rational distortion model"
    )
    a.add_argument(
        "--k-coefficients",
        type=int,
        choices=(2, 3),
        default=2,
        help="radial coefficients (plumb_bob)",
    )
    a.add_argument(
        "--max-rms", type=float, default=1.0, help="largest acceptable reprojection RMS [px]"
    )
    a.add_argument("--camera-name", default="finray_camera")
    a.add_argument("-o", "--output", required=True, help="camera YAML to write")
    b = sub.add_parser("plane", help="homography from undistorted pixels to the finger plane")
    b.add_argument("image", help="image of the board lying in the finger plane")
    b.add_argument("--board", required=True)
    b.add_argument("--camera", required=True, help="camera YAML (from 'intrinsics')")
    g = b.add_mutually_exclusive_group(required=True)
    g.add_argument(
        "--rest-image", help="frame of the straight finger (all dots visible) to place finray_base"
    )
    g.add_argument(
        "--board-pose",
        nargs=3,
        type=float,
        metavar=("X", "Y", "ANGLE_DEG"),
        help="pose of the board frame in finray_base [m, m, deg]",
    )
    b.add_argument(
        "--layout",
        default=str(default_config_dir() / "markers.yaml"),
        help="marker layout (rest image)",
    )
    b.add_argument("-o", "--output", required=True, help="homography YAML to write")
    c = sub.add_parser("board", help="write a printable board image")
    c.add_argument("--board", required=True)
    c.add_argument("--dpi", type=float, default=300.0)
    c.add_argument("-o", "--output", required=True, help="PNG to write")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        board = BoardSpec.parse(args.board)
        if args.cmd == "intrinsics":
            res = calibrate_intrinsics(
                _read_images(args.images),
                board,
                max_rms=args.max_rms,
                rational=args.rational,
                k_coefficients=args.k_coefficients,
                camera_name=args.camera_name,
            )
            print(f"finray-camera-calibrate: {res.message}")
            if res.camera is None or not res.success:
                return 1
            res.camera.to_yaml(args.output)
            print(f"finray-camera-calibrate: wrote {args.output}")
            return 0
        if args.cmd == "plane":
            camera = CameraModel.from_yaml(args.camera)
            image = _read_images([args.image])[0]
            pose = (
                None
                if args.board_pose is None
                else (args.board_pose[0], args.board_pose[1], np.radians(args.board_pose[2]))
            )
            plane = estimate_plane_homography(image, board, camera, board_pose=pose)
            print(f"finray-camera-calibrate: board: {plane.message}")
            if plane.homography is None or not plane.success:
                return 1
            if args.rest_image:
                plane = align_to_rest_pose(
                    plane.homography,
                    _read_images([args.rest_image])[0],
                    camera,
                    MarkerLayout.from_yaml(args.layout),
                )
                print(f"finray-camera-calibrate: {plane.message}")
                if plane.homography is None or not plane.success:
                    return 1
            assert plane.homography is not None  # checked after each step above
            plane.homography.to_yaml(args.output)
            print(f"finray-camera-calibrate: wrote {args.output}")
            return 0
        img, _ = board_image(board, args.dpi / 0.0254)
        if not cv2.imwrite(args.output, img):
            raise TrackerError(f"Could not write {args.output}")
        print(
            f"finray-camera-calibrate: wrote {args.output} ({img.shape[1]} x {img.shape[0]} px at "
            f"{args.dpi:g} dpi)"
        )
        return 0
    except TrackerError as err:
        print(f"finray-camera-calibrate: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
