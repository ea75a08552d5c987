"""What the virtual camera draws of the finger at one instant: its outline and its markers.

A plant (:mod:`.plants`) gives the finger's pose in ``finray_base`` (the finger plane, REP 103,
metres): the FREM plant as its chain of links, the structural plant as the deformed walls and
ribs of the finray_design structure.  The camera (:mod:`.virtual_camera`) renders either the same
way, so the tracker sees pixels, never the plant's own angles.  docs/architecture.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .errors import SimError

__all__ = ["POLYLINE_KINDS", "FingerPose"]

FloatArray = npt.NDArray[np.float64]

#: What a polyline of a pose is; the camera draws each kind in its own shade.
POLYLINE_KINDS = ("wall", "rib", "link")


@dataclass(frozen=True)
class FingerPose:
    """The finger in the camera's plane (``finray_base``) [m].

    Polylines are drawn in their order: ``polylines[:hub_layer]`` under the motor hub, the rest
    over it; the markers over everything.

    Attributes:
        polylines: the finger's body, each an (m, 2) open polyline drawn with the matching entry
            of ``widths`` (the FREM chain: one polyline; the structure: walls and ribs).
        widths: drawn width of each polyline [m].
        markers: (M, 2) marker centres, numbered as the tracker's marker layout (base to tip).
        hub: (2,) centre of the motor hub drawn under the base.
        kinds: what each polyline is, one of :data:`POLYLINE_KINDS` ("wall": light, "rib":
            slightly darker, "link": a FREM link, as light as a wall); empty: every polyline is
            a wall.
        hub_layer: how many of the first polylines are drawn before (under) the hub.
        marker_corners: (M, 4, 2) corners of square markers (ArUco tags: TL, TR, BR, BL in the
            tag's frame), or None for a pose that gives only the centres (dot markers).
    """

    polylines: tuple[FloatArray, ...]
    widths: tuple[float, ...]
    markers: FloatArray
    hub: FloatArray
    kinds: tuple[str, ...] = ()
    hub_layer: int = 0
    marker_corners: FloatArray | None = None

    def __post_init__(self) -> None:
        store = object.__setattr__  # frozen: keep the given arrays as float64 arrays
        try:
            store(self, "polylines", tuple(np.asarray(p, dtype=np.float64) for p in self.polylines))
            store(self, "widths", tuple(float(w) for w in self.widths))
            store(self, "markers", np.asarray(self.markers, dtype=np.float64))
            store(self, "hub", np.asarray(self.hub, dtype=np.float64))
        except (TypeError, ValueError) as err:
            raise SimError(
                f"finger pose: polylines, widths, markers and hub must be numbers: {err}"
            ) from None
        store(self, "kinds", tuple(self.kinds))
        if len(self.polylines) != len(self.widths):
            raise SimError(
                f"finger pose: {len(self.polylines)} polylines but {len(self.widths)} widths"
            )
        for line in self.polylines:
            if line.ndim != 2 or line.shape[1] != 2 or line.shape[0] < 2:
                raise SimError(f"finger pose: a polyline must be (m >= 2, 2), got {line.shape}")
            if not np.all(np.isfinite(line)):
                raise SimError("finger pose: non-finite polyline point")
        if self.markers.ndim != 2 or self.markers.shape[1] != 2:
            raise SimError(f"finger pose: markers must be (M, 2), got {self.markers.shape}")
        if (
            not np.all(np.isfinite(self.markers))
            or self.hub.shape != (2,)
            or not np.all(np.isfinite(self.hub))
        ):
            raise SimError("finger pose: markers must be finite and the hub a finite (2,) point")
        if any(not (w > 0.0 and np.isfinite(w)) for w in self.widths):
            raise SimError(f"finger pose: widths must be positive, got {self.widths}")
        if self.kinds and len(self.kinds) != len(self.polylines):
            raise SimError(
                f"finger pose: {len(self.polylines)} polylines but {len(self.kinds)} kinds"
            )
        unknown = sorted(set(self.kinds) - set(POLYLINE_KINDS))
        if unknown:
            raise SimError(f"finger pose: unknown polyline kind(s) {unknown} ({POLYLINE_KINDS})")
        if not 0 <= self.hub_layer <= len(self.polylines):
            raise SimError(
                f"finger pose: hub_layer must be in 0..{len(self.polylines)}, got {self.hub_layer}"
            )
        if self.marker_corners is not None:
            corners = np.asarray(self.marker_corners, dtype=np.float64)
            store(self, "marker_corners", corners)
            if corners.shape != (self.markers.shape[0], 4, 2) or not np.all(np.isfinite(corners)):
                raise SimError(
                    f"finger pose: marker_corners must be finite ({self.markers.shape[0]}, 4, 2), "
                    f"got {corners.shape}"
                )

    @property
    def polyline_kinds(self) -> tuple[str, ...]:
        """The kind of every polyline (``kinds``, or all "wall" when it is empty)."""
        return self.kinds or ("wall",) * len(self.polylines)
