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

__all__ = ["FingerPose"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FingerPose:
    """The finger in the camera's plane (``finray_base``) [m].

    Attributes:
        polylines: the finger's body, each an (m, 2) open polyline drawn with the matching entry
            of ``widths`` (the FREM chain: one polyline; the structure: walls and ribs).
        widths: drawn width of each polyline [m].
        markers: (M, 2) marker centres, numbered as the tracker's marker layout (base to tip).
        hub: (2,) centre of the motor hub drawn under the base.
    """

    polylines: tuple[FloatArray, ...]
    widths: tuple[float, ...]
    markers: FloatArray
    hub: FloatArray

    def __post_init__(self) -> None:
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
        if not np.all(np.isfinite(self.markers)) or self.hub.shape != (2,):
            raise SimError("finger pose: markers must be finite and the hub a (2,) point")
        if any(not (w > 0.0 and np.isfinite(w)) for w in self.widths):
            raise SimError(f"finger pose: widths must be positive, got {self.widths}")
