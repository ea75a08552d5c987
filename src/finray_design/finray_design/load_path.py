"""The testbed's load path on the structure: the base turned against a flat load-cell "plate".

The load cell's face is a frictionless plane fixed in the world, normal (0, -1) (it pushes the
finger in -y), through the undeformed front face's outer point at ``x`` (the middle of FREM link
5 by default).  Only the front-wall node whose outer point is at ``x`` touches it: the FREM's
own idealisation (finray_model.frem PlaneContact, a point of the finger on a plane) applied to
the structure.  The node's outer fibre is taken at a fixed distance from it along the plane
normal (its rest value, half the wall thickness times the normal's y component); the turn of
the face under load changes that by (t/2)(1 - cos phi), under a micrometre here.

The base is turned (angle control) from 0 to ``delta_max`` and the fast beam model
(:func:`.beam.solve_problem`) lands on every load stop; the motor torque is the moment of the
contact force about the motor axis, tau = -M_contact.  Unlike the rounded button of
:class:`.scene.LoadCellScene` (it slides off near 0.4 N m), the plate keeps the contact up to
the rig's stall torque.  docs/design.md ("plate").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from .beam import BeamControls, BeamProblem, BeamResult, RigidPlane, solve_problem
from .beam_mesh import BeamMesh, mesh_frame
from .errors import DesignError
from .geometry import Design
from .mapping import dataclass_from_mapping
from .material import Material

__all__ = ["PlateContact", "PlatePath", "plate_problem", "solve_plate_path"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PlateContact:
    """The load cell's flat face touching the front face's outer point at ``x`` [m]."""

    x: float = 0.048

    def __post_init__(self) -> None:
        if isinstance(self.x, bool) or not isinstance(self.x, (int, float)):
            raise DesignError(f"plate contact: x must be a number, got {self.x!r}")
        if not (math.isfinite(self.x) and self.x > 0.0):
            raise DesignError(f"plate contact: x must be positive and finite, got {self.x!r}")

    @classmethod
    def from_mapping(cls, data: Any, *, source: str = "contact") -> PlateContact:
        """From ``{type: plate, x: ...}`` (``type`` may be left out)."""
        if not isinstance(data, Mapping):
            raise DesignError(f"{source}: expected a mapping {{type: plate, x: ...}}")
        kind = data.get("type", "plate")
        if kind != "plate":
            raise DesignError(f"{source}: contact type must be 'plate', got {kind!r}")
        rest = {k: v for k, v in data.items() if k != "type"}
        return dataclass_from_mapping(cls, rest, source=source, kind="plate contact")

    def check_on(self, design: Design) -> None:
        """Raise DesignError unless the point is on the design's front face."""
        if not design.base_x < self.x < design.base_x + design.height:
            raise DesignError(f"plate contact: x = {self.x} m is not on the finger's front face")


@dataclass(frozen=True)
class PlatePath:
    """A solved load path: the states at the base angles ``deltas``.

    Attributes:
        deltas: (S,) base angles [rad], positive and increasing.
        results: the fast-model state at each (converged, with shapes and metrics).
        mesh: the beam mesh (reference node positions, elements, chains).
        contact_node: the node touching the plate.
        plane: the plate.
        solve_seconds: wall time of the path solve [s].
    """

    deltas: FloatArray
    results: tuple[BeamResult, ...]
    mesh: BeamMesh
    contact_node: int
    plane: RigidPlane
    solve_seconds: float


def plate_problem(
    design: Design,
    material: Material,
    plate: PlateContact,
    base_angle: float,
    controls: BeamControls | None = None,
) -> tuple[BeamProblem, int]:
    """The design meshed with a node at the plate's point, turned to ``base_angle`` [rad].

    Returns:
        (problem, index of the contact node).

    Raises:
        DesignError: the point is not on the front face, or the angle is not positive.
    """
    if not (math.isfinite(base_angle) and base_angle > 0.0):
        raise DesignError(f"plate path: the base angle must be positive, got {base_angle!r}")
    plate.check_on(design)
    ctl = controls or BeamControls()
    mesh = mesh_frame(design, material, ctl.mesh, front_outer_x=(plate.x,))
    chain = mesh.front_chain
    outer = mesh.nodes[chain] + 0.5 * design.front_wall * mesh.front_normals()
    node = int(chain[int(np.argmin(np.abs(outer[:, 0] - plate.x)))])
    point = design.front_surface_point(plate.x)
    plane = RigidPlane(
        (float(point[0]), float(point[1])),
        (0.0, -1.0),
        (node,),
        offset=float(point[1] - mesh.nodes[node][1]),
    )
    problem = BeamProblem(
        mesh,
        planes=(plane,),
        base_angle=float(base_angle),
        load_name="base angle [rad]",
        load_scale=float(base_angle),
    )
    return problem, node


def solve_plate_path(
    design: Design,
    material: Material,
    plate: PlateContact,
    deltas: FloatArray,
    controls: BeamControls | None = None,
    on_state: Callable[[BeamResult], None] | None = None,
) -> PlatePath:
    """The states at the base angles ``deltas`` (positive, increasing) in one continuation.

    Raises:
        DesignError: bad angles, or a load step that does not converge (the message says where).

    ``on_state`` is called with each state as it is reached (progress).
    """
    d = np.asarray(deltas, dtype=np.float64)
    if d.ndim != 1 or d.size < 1 or d[0] <= 0.0 or np.any(np.diff(d) <= 0.0):
        raise DesignError("plate path: base angles must be positive and increasing")
    problem, node = plate_problem(design, material, plate, float(d[-1]), controls)
    result = solve_problem(problem, controls, stops=tuple(d / d[-1]), on_state=on_state)
    if not result.converged or len(result.states) != d.size:
        raise DesignError(f"plate path: the fast model did not converge ({result.message})")
    return PlatePath(d, result.states, problem.mesh, node, problem.planes[0], result.solve_seconds)
