"""Load stops of the fast model and the testbed's plate scene (issue 12, item 1)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from finray_design import beam
from finray_design.errors import DesignError
from finray_design.geometry import load_design
from finray_design.load_path import PlateContact, plate_problem, solve_plate_path
from finray_design.material import Material

DESIGN = load_design(
    Path(__file__).resolve().parents[2] / "src/finray_design/config/designs/paper_optimum.yaml"
)
MATERIAL = Material(youngs_modulus=54.8e6)


@pytest.fixture(scope="module")
def path() -> object:
    return solve_plate_path(DESIGN, MATERIAL, PlateContact(0.048), np.array([0.05, 0.2, 0.35]))


def test_stops_land_on_their_load_factors_and_match_direct_solves(path) -> None:
    assert [r.load_factor for r in path.results] == pytest.approx([0.05 / 0.35, 0.2 / 0.35, 1.0])
    for delta, state in zip(path.deltas, path.results, strict=True):
        assert state.converged and state.metrics is not None
        assert state.metrics.base_angle == pytest.approx(delta, rel=1e-12)
        # the same angle solved on its own (other load steps): the same equilibrium
        problem, _ = plate_problem(DESIGN, MATERIAL, PlateContact(0.048), float(delta))
        direct = beam.solve_problem(problem)
        assert direct.metrics is not None
        f_path = np.array(state.metrics.contact_force)
        f_direct = np.array(direct.metrics.contact_force)
        assert np.linalg.norm(f_path - f_direct) <= 1e-4 * np.linalg.norm(f_direct)
        assert state.displacements is not None and direct.displacements is not None
        assert np.max(np.abs(state.displacements - direct.displacements)) < 1e-6
        # the curve recorded up to the stop ends there
        assert state.metrics.curve.load[-1] == pytest.approx(delta)


def test_plate_pushes_along_its_normal_through_the_one_node(path) -> None:
    for state in path.results:
        fx, fy = state.metrics.contact_force
        assert fx == 0.0 and fy < 0.0  # a frictionless plane with normal (0, -1)
        # the moment about the motor axis is that of the force at the contact node (world)
        u = state.displacements[path.contact_node]
        x = path.mesh.nodes[path.contact_node] + u[:2]
        c, s = math.cos(state.metrics.base_angle), math.sin(state.metrics.base_angle)
        world_x = c * x[0] - s * x[1]
        assert state.base_moment == pytest.approx(world_x * fy, rel=1e-9)
        # the node sits on the plate within the penetration tolerance
        world_y = s * x[0] + c * x[1]
        assert abs(world_y - (path.plane.point[1] - path.plane.offset)) < 1.01e-5
    forces = [-r.metrics.contact_force[1] for r in path.results]
    assert np.all(np.diff(forces) > 0.0)


def test_default_solve_records_no_states() -> None:
    problem, _ = plate_problem(DESIGN, MATERIAL, PlateContact(), 0.05)
    result = beam.solve_problem(problem)
    assert result.converged and result.states == () and result.load_factor == 1.0


@pytest.mark.parametrize("stops", [(0.5, 0.2), (0.0, 0.5), (0.5, 1.5), (0.3, 0.3)])
def test_bad_stops_are_refused(stops) -> None:
    problem, _ = plate_problem(DESIGN, MATERIAL, PlateContact(), 0.05)
    with pytest.raises(DesignError, match="stops"):
        beam.solve_problem(problem, stops=stops)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"type": "button"}, "type must be 'plate'"),
        ({"x": "far"}, "must be a number"),
        ({"x": -0.01}, "positive"),
        ({"x": 0.04, "y": 0.0}, "unknown plate contact field"),
        ([0.048], "mapping"),
    ],
)
def test_bad_plate_contact_is_refused(data, match) -> None:
    with pytest.raises(DesignError, match=match):
        PlateContact.from_mapping(data)


def test_plate_off_the_finger_is_refused() -> None:
    with pytest.raises(DesignError, match="front face"):
        plate_problem(DESIGN, MATERIAL, PlateContact(0.2), 0.1)
    with pytest.raises(DesignError, match="positive"):
        solve_plate_path(DESIGN, MATERIAL, PlateContact(), np.array([0.0, 0.1]))
