"""Finger poses for the virtual-camera tests (imported as a plain module; a unique name on purpose).

:func:`structure_like_pose` is a synthetic Fin Ray picture with known geometry (a curved
mid-line, two walls at a tapering distance from it, slanted ribs, 9 markers at the FREM joint
stations of the mid-line); :func:`design_pose` is the centre-line frame of a finray_design
design (undeformed and turned about the motor axis, or deformed by the fast model,
:func:`beam_result`) with its markers where the structural plant puts them (the FREM stations
of the mid-line between the wall centre lines).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import cumulative_trapezoid

from finray_design.beam import BeamResult, solve_beam
from finray_design.fit_frem import chain_stations, midline
from finray_design.geometry import Design
from finray_design.material import Material
from finray_design.scene import LoadCellScene
from finray_sim.pose import FingerPose
from finray_tracker.angles import MarkerLayout
from finray_tracker.geometry import PlanarLinks


def _rotate(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return points @ np.array([[c, s], [-s, c]])


def curved_midline(
    s: np.ndarray, *, start: float = 0.002, turn: float = 0.05, bend: float = 0.35
) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 2) and unit normals (n, 2) of a mid-line of arc length ``s`` [m] from
    (``start``, 0): initial direction ``turn`` [rad], curvature growing linearly to a total
    turn of ``bend`` [rad] over 0.1 m (a finger curling towards its front, +y)."""
    s = np.asarray(s, dtype=float)
    phi = turn + bend * (s / 0.1) ** 2  # heading [rad]
    # the arc: the heading integrated on a fine grid
    fine = np.linspace(0.0, max(float(s.max()), 1e-9), 4001)
    heading = turn + bend * (fine / 0.1) ** 2
    x = start + np.interp(s, fine, cumulative_trapezoid(np.cos(heading), fine, initial=0.0))
    y = np.interp(s, fine, cumulative_trapezoid(np.sin(heading), fine, initial=0.0))
    return np.stack((x, y), axis=1), np.stack((-np.sin(phi), np.cos(phi)), axis=1)


def structure_like_pose(
    *, length: float = 0.1, bend: float = 0.35, turn: float = 0.05, n_ribs: int = 8
) -> FingerPose:
    """Two walls (front at +y, 1 mm; back 2 mm) tapering from 32 mm apart at the base to 16 mm
    at the tip around a curved mid-line, ``n_ribs`` ribs slanted by 15 deg, bottom and tip beams,
    9 markers at the FREM joint stations of the mid-line, the hub at the origin."""
    s = np.linspace(0.0, length, 61)
    mid, normal = curved_midline(s, turn=turn, bend=bend)
    half = (0.016 - 0.008 * s / length)[:, None]
    front, back = mid + half * normal, mid - half * normal
    ribs = []
    for sr in np.linspace(0.0, length, n_ribs + 2)[1:-1]:
        (m,), (nrm,) = curved_midline(np.array([sr]), turn=turn, bend=bend)
        h = 0.016 - 0.008 * sr / length
        tangent = np.array([nrm[1], -nrm[0]])
        lean = np.tan(np.radians(15.0)) * h * tangent  # front end nearer the tip (beta < 0)
        ribs.append(np.stack((m - h * nrm - lean, m + h * nrm + lean)))
    markers, _ = curved_midline(chain_stations() * length, turn=turn, bend=bend)
    polylines = (front, back, np.stack((back[0], front[0])), np.stack((back[-1], front[-1])))
    return FingerPose(
        polylines=(*ribs, *polylines),
        widths=(0.001,) * len(ribs) + (0.001, 0.002, 0.002, 0.002),
        markers=markers,
        hub=np.zeros(2),
        kinds=("rib",) * len(ribs) + ("wall",) * 4,
    )


def design_pose(
    design: Design, base_angle: float = 0.0, result: BeamResult | None = None
) -> FingerPose:
    """The centre-line frame of ``design``, walls (front, back, bottom, tip) and ribs as
    polylines, markers at the FREM stations of the mid-line between the front and back wall
    centre lines: undeformed and turned by ``base_angle`` [rad] about the motor axis, or as
    deformed in the fast-model ``result`` (world frame; ``base_angle`` ignored)."""
    frame = design.frame()
    n = len(frame.nodes)

    def chain(kind: str) -> np.ndarray:
        segs = frame.members(kind)
        return np.asarray([segs[0].start] + [s.end for s in segs])

    if result is None:
        nodes = _rotate(frame.nodes, base_angle)
        front, back = nodes[chain("front")], nodes[chain("back")]
    else:
        if not result.converged or result.metrics is None or result.displacements is None:
            raise ValueError(f"design_pose: the fast-model solve failed: {result.message}")
        assert result.front_wall is not None and result.back_wall is not None
        # the mesh's first nodes are the frame's; world = R(theta) (x + u) (finray_design.beam)
        moved = frame.nodes + result.displacements[:n, :2]
        nodes = _rotate(moved, result.metrics.base_angle)
        front, back = result.front_wall, result.back_wall
    members = [s for kind in ("rib", "bottom", "tip") for s in frame.members(kind)]
    lines = (*(nodes[[s.start, s.end]] for s in members), front, back)
    n_ribs = len(frame.members("rib"))
    return FingerPose(
        polylines=lines,
        widths=(*(s.thickness for s in members), design.front_wall, design.back_wall),
        markers=midline(front, back, chain_stations()),
        hub=np.zeros(2),
        kinds=("rib",) * n_ribs + ("wall",) * (len(lines) - n_ribs),
    )


def beam_result(design: Design, base_angle: float = 0.15) -> BeamResult:
    """The fast model of ``design`` (E = 54.8 MPa, the calibrated modulus) turned by
    ``base_angle`` [rad] against the load cell's button (finray_design LoadCellScene)."""
    return solve_beam(
        design,
        Material(youngs_modulus=54.8e6),
        LoadCellScene(control="angle", base_angle=base_angle),
    )


def layout_for(pose: FingerPose, marker_size: float = 0.003) -> MarkerLayout:
    """A dot layout whose chain runs through the pose's markers (lengths = their chords, joint 1
    at the first marker's distance from the motor axis): what a tracker of that finger uses."""
    chords = np.linalg.norm(np.diff(pose.markers, axis=0), axis=1)
    chain = PlanarLinks(chords, base_offset=float(np.linalg.norm(pose.markers[0] - pose.hub)))
    return MarkerLayout.at_joints(chain, marker_size=marker_size)
