"""The structural plant (issue 12): its table against direct fast-model solves, its disk cache,
its sensors and pose, and the plant choice in the simulated rig."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from finray_design.beam import solve_problem
from finray_design.fit_frem import relative_angles
from finray_design.load_path import plate_problem
from finray_model.frem import Chain
from finray_model.frem.errors import SceneError
from finray_model.frem.scene import load_scene, scene_from_mapping
from finray_sim import structure_cache
from finray_sim.config import SimConfig
from finray_sim.errors import SimError
from finray_sim.plants import FremPlant, StructurePlant, make_plant, structure_plant_from_scene
from finray_sim.pose import FingerPose
from finray_sim.pty_server import SimRig
from finray_sim.sim_world import build_rig
from finray_sim.structure_cache import load_table, read_table, table_key, write_table
from finray_sim.structure_table import (
    StructureSpec,
    StructureTable,
    TableSettings,
    member_polylines,
)

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "src/finray_model/config/scenes/load_cell_test.yaml"
STRUCTURE = {
    "design": "paper_optimum",
    "material": {"youngs_modulus": 54.8e6},
    "contact": {"type": "plate", "x": 0.048},
}
SPEC = StructureSpec.from_mapping(STRUCTURE)
#: a short, cheap table for the cache tests
SMALL = TableSettings(delta_max=0.2, stops=5, min_torque=0.1)


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    """This module's table cache (the rig's table is built into it once)."""
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def table(cache) -> StructureTable:
    """The rig's table (default settings)."""
    return load_table(SPEC, directory=cache, progress=False)


def _direct(delta: float) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """(contact force, world node positions, motor torque, markers) of one direct solve."""
    problem, _ = plate_problem(SPEC.design, SPEC.material, SPEC.contact, delta)
    result = solve_problem(problem)
    assert result.converged and result.metrics is not None and result.displacements is not None
    mesh = problem.mesh
    c, s = math.cos(delta), math.sin(delta)
    x = mesh.nodes + result.displacements[:, :2]
    world = np.column_stack([c * x[:, 0] - s * x[:, 1], s * x[:, 0] + c * x[:, 1]])
    from finray_design.fit_frem import chain_stations, midline

    markers = midline(world[mesh.front_chain], world[mesh.back_chain], chain_stations())
    return np.array(result.metrics.contact_force), world, -result.base_moment, markers


def test_table_reproduces_direct_solves_between_its_stops(table) -> None:
    """Interpolation error at random points of the path (off the stops), against solves of
    those angles on their own: force <= 1e-3 relative (+ 1 mN), markers and nodes <= 5 um, link
    angles <= 1e-4 rad, delta(tau) <= 1e-4 rad (measured: ~1e-5, ~1 um, ~1e-5 rad)."""
    rng = np.random.default_rng(12)
    spacing = table.delta[1] - table.delta[0]
    rows = rng.choice(np.arange(1, table.stops - 1), 3, replace=False)
    for delta in table.delta[rows] + rng.uniform(0.2, 0.8, 3) * spacing:
        force, nodes, torque, markers = _direct(float(delta))
        i, w = table.locate(delta)
        assert 0.0 < w < 1.0
        assert np.linalg.norm(table.row(table.force, i, w) - force) <= 1e-3 + 1e-3 * np.linalg.norm(
            force
        )
        assert np.max(np.abs(table.row(table.nodes, i, w) - nodes)) <= 5e-6
        assert np.max(np.abs(table.row(table.markers, i, w) - markers)) <= 5e-6
        angles = relative_angles(markers)
        assert np.max(np.abs(table.row(table.angles, i, w) - angles)) <= 1e-4
        assert table.delta_at(torque) == pytest.approx(delta, abs=1e-4)


def test_table_torque_is_monotone_and_the_contact_moment(table) -> None:
    assert table.delta[0] == 0.0 and table.torque[0] == 0.0
    assert np.all(np.diff(table.torque) > 0.0)
    assert table.max_torque >= TableSettings().min_torque  # covers the rig's stall torque
    # tau = moment of the plate's force (0, Fy) about the motor axis at the contact node, which
    # stays on the plate's line
    problem, node = plate_problem(SPEC.design, SPEC.material, SPEC.contact, 0.1)
    plate_y = problem.planes[0].point[1] - problem.planes[0].offset
    for k in range(1, table.stops, 10):
        fy = table.force[k, 1]
        assert table.force[k, 0] == 0.0 and fy < 0.0
        x, y = table.nodes[k, node]
        assert abs(y - plate_y) <= 1.01e-5  # the penetration tolerance
        assert table.torque[k] == pytest.approx(-x * fy, rel=1e-9)
    # the rest row is the finger as built: straight mid-line, no angle
    assert np.allclose(table.angles[0], 0.0, atol=1e-12)


def test_a_table_whose_torque_turns_back_is_refused(table) -> None:
    torque = table.torque.copy()
    torque[-1] = torque[-2]
    with pytest.raises(SimError, match="not strictly increasing"):
        StructureTable(
            table.delta,
            torque,
            table.force,
            table.nodes,
            table.markers,
            table.angles,
            table.polylines,
            table.widths,
            table.kinds,
        )


def test_members_are_walls_ribs_tip_and_base() -> None:
    problem, _ = plate_problem(SPEC.design, SPEC.material, SPEC.contact, 0.1)
    lines, widths, kinds = member_polylines(problem.mesh)
    assert kinds == ("wall", "wall", *["rib"] * len(SPEC.design.rib_x_positions()), "wall", "wall")
    ribs = len(SPEC.design.rib_x_positions())
    assert len(lines) == 2 + ribs + 1 + 1  # front, back, ribs, tip wall, base
    assert widths[:2] == (SPEC.design.front_wall, SPEC.design.back_wall)
    assert all(w == SPEC.design.rib_thickness for w in widths[2 : 2 + ribs])
    assert widths[2 + ribs] == SPEC.design.tip_wall
    # ribs base to tip: their front ends' x increase
    fronts = [float(problem.mesh.nodes[line[0], 0]) for line in lines[2 : 2 + ribs]]
    assert fronts == sorted(fronts)
    # every element of the mesh is in exactly one member (the base is the clamped pair)
    edges = {frozenset(map(int, e)) for e in problem.mesh.elements}
    drawn = [frozenset(map(int, e)) for line in lines[:-1] for e in itertools.pairwise(line)]
    assert len(drawn) == len(set(drawn)) and set(drawn) == edges


# ------------------------------------------------------------------ cache
def test_key_changes_with_design_material_contact_settings_and_code() -> None:
    base = table_key(SPEC, SMALL, "v1")
    other_design = StructureSpec.from_mapping(
        {**STRUCTURE, "design": str(ROOT / "src/finray_design/config/designs/paper_optimum.yaml")}
    )
    assert table_key(other_design, SMALL, "v1") == base  # the same values under another name
    stiffer = StructureSpec.from_mapping({**STRUCTURE, "material": {"youngs_modulus": 60e6}})
    moved = StructureSpec.from_mapping({**STRUCTURE, "contact": {"type": "plate", "x": 0.05}})
    from dataclasses import replace

    thicker = StructureSpec(
        replace(SPEC.design, front_wall=0.0011), "x", SPEC.material, SPEC.contact
    )
    keys = {
        base,
        table_key(stiffer, SMALL, "v1"),
        table_key(moved, SMALL, "v1"),
        table_key(thicker, SMALL, "v1"),
        table_key(SPEC, TableSettings(delta_max=0.2, stops=6, min_torque=0.1), "v1"),
        table_key(SPEC, SMALL, "v2"),
    }
    assert len(keys) == 6


def test_cached_table_is_reused_and_a_code_change_rebuilds(tmp_path, capsys, monkeypatch) -> None:
    first = load_table(SPEC, SMALL, directory=tmp_path)
    assert "built" in capsys.readouterr().err
    again = load_table(SPEC, SMALL, directory=tmp_path)
    assert capsys.readouterr().err == ""  # read, not built
    assert np.array_equal(again.nodes, first.nodes) and again.key == first.key
    monkeypatch.setattr(structure_cache, "table_code_version", lambda: "another-version")
    rebuilt = load_table(SPEC, SMALL, directory=tmp_path)
    assert "built" in capsys.readouterr().err and rebuilt.key != first.key
    assert len(list((tmp_path / "structure").glob("*.npz"))) == 2


@pytest.mark.parametrize("damage", ["garbage", "truncated", "stale", "malformed"])
def test_a_damaged_or_stale_cache_file_is_rebuilt(tmp_path, capsys, damage) -> None:
    good = load_table(SPEC, SMALL, directory=tmp_path)
    path = structure_cache.cache_dir(tmp_path) / f"{good.key}.npz"
    capsys.readouterr()
    if damage == "garbage":
        path.write_bytes(b"not a table")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "stale":  # a valid table of another key under this name
        other = StructureSpec.from_mapping({**STRUCTURE, "material": {"youngs_modulus": 40e6}})
        write_table(path, load_table(other, SMALL, directory=tmp_path / "other"))
    else:  # a table whose torque column was tampered with
        data = dict(np.load(path))
        data["torque"] = data["torque"][::-1].copy()
        np.savez(path.with_suffix(".tmp.npz"), **data)
        path.with_suffix(".tmp.npz").replace(path)
    with pytest.raises(SimError):
        read_table(path, good.key)
    capsys.readouterr()
    table = load_table(SPEC, SMALL, directory=tmp_path)
    err = capsys.readouterr().err
    assert "rebuilding" in err and "built" in err
    assert np.allclose(table.force, good.force, rtol=1e-12, atol=1e-12)
    assert read_table(path, good.key).key == good.key  # the rebuilt file is whole


def test_cache_directory_follows_argument_then_environment(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("FINRAY_CACHE_DIR", str(tmp_path / "env"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert structure_cache.cache_dir(tmp_path / "arg") == tmp_path / "arg" / "structure"
    assert structure_cache.cache_dir() == tmp_path / "env" / "structure"
    monkeypatch.delenv("FINRAY_CACHE_DIR")
    assert structure_cache.cache_dir() == tmp_path / "xdg" / "finray" / "structure"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert structure_cache.cache_dir() == Path.home() / ".cache" / "finray" / "structure"


# ------------------------------------------------------------------ the plant
def test_plant_rest_clamp_sensors_and_pose(table) -> None:
    plant = StructurePlant(table, relaxation_time=0.1)
    for tau in (-0.3, 0.0):
        theta, force = plant.solve(tau)
        assert force == 0.0 and plant.shaft_angle == 0.0
        assert np.array_equal(theta, table.angles[0])
    assert np.array_equal(plant.pose().markers, table.markers[0])
    # between the stops: the shaft angle on the torque column, the cell reads -Fy
    tau = 0.4944
    theta, force = plant.solve(tau)
    assert float(np.interp(plant.shaft_angle, table.delta, table.torque)) == pytest.approx(tau)
    assert force == pytest.approx(
        -float(np.interp(plant.shaft_angle, table.delta, table.force[:, 1])), rel=1e-12
    )
    pose = plant.pose()
    assert isinstance(pose, FingerPose) and np.array_equal(pose.hub, np.zeros(2))
    assert len(pose.polylines) == len(table.polylines) and pose.widths == table.widths
    # the truth angles are what the tracker would measure from the drawn markers
    assert np.allclose(relative_angles(pose.markers), theta, atol=1e-4)
    # the base member turns with the shaft (bonded to the hub)
    base = pose.polylines[-1]
    d = base[1] - base[0]
    rest = table.nodes[0][table.polylines[-1]]
    d0 = rest[1] - rest[0]
    turned = math.atan2(d[1], d[0]) - math.atan2(d0[1], d0[0])
    assert turned == pytest.approx(plant.shaft_angle, abs=1e-6)
    assert plant.clamped == 0
    theta, force = plant.solve(table.max_torque * 1.5)
    assert plant.clamped == 1 and plant.shaft_angle == table.delta[-1]
    assert force == pytest.approx(-table.force[-1, 1]) and np.allclose(theta, table.angles[-1])
    plant.solve(table.max_torque)  # the last stop itself is in the table
    assert plant.clamped == 1
    plant.solve(math.nan)
    assert plant.failures == 1


def test_rig_with_the_structure_reads_the_shaft_and_serves_poses(table, tmp_path) -> None:
    plant = StructurePlant(table, relaxation_time=0.02)
    rig = SimRig(SimConfig(seed=3, boot_delay=0.0), link=tmp_path / "tty", plant=plant)
    assert rig._relax == 0.02  # the plant's lag
    state = rig._physics(1.0, 0.5)  # 1 s at duty 0.5: settled (50 lag times)
    assert state.shaft_angle == pytest.approx(plant.shaft_angle) and state.shaft_angle > 0.1
    assert state.load_force > 1.0
    snapshot = rig.state()
    assert snapshot.plant == "structure" and snapshot.shaft_angle == plant.shaft_angle
    pose = rig.pose()
    assert np.allclose(relative_angles(pose.markers), snapshot.theta, atol=1e-4)


def test_frem_plant_keeps_todays_behaviour() -> None:
    rig = build_rig("load_cell_test", link="/nonexistent/tty", plant="frem")
    plant = rig.plant
    assert isinstance(plant, FremPlant)
    reference = FremPlant(Chain.paper())  # today's rig plant of the shipped scene
    for tau in (0.1, 0.4944):
        theta, force = plant.solve(tau)
        theta_ref, force_ref = reference.solve(tau)
        assert np.array_equal(theta, theta_ref) and force == force_ref
        assert plant.shaft_angle == theta[0]
    assert rig._relax == pytest.approx(0.090 / 0.897)
    pose = plant.pose()
    assert np.allclose(pose.markers, plant.chain.joint_positions(theta))


def test_structure_plant_from_the_shipped_scene(table, cache) -> None:
    plant = structure_plant_from_scene("load_cell_test", cache_dir=cache, progress=False)
    assert np.array_equal(plant.table.force, table.force)  # the scene names the same table
    assert plant.relaxation_time == pytest.approx(0.090 / 0.897)  # the scene chain's c1/k1
    assert plant.table.key == table_key(SPEC, TableSettings())


# ------------------------------------------------------------------ bad input
def test_unknown_plant_is_refused(tmp_path) -> None:
    with pytest.raises(SimError, match="plant must be"):
        SimConfig(plant="rigid")
    with pytest.raises(SimError, match="plant must be"):
        build_rig("load_cell_test", link=tmp_path / "tty", plant="rigid")
    run = subprocess.run(
        [sys.executable, "-m", "finray_sim.cli", "--plant", "rigid"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 2 and "invalid choice" in run.stderr


@pytest.mark.parametrize(
    ("structure", "match"),
    [
        ({**STRUCTURE, "colour": "red"}, "unknown key"),
        ({**STRUCTURE, "design": 3}, "design must be"),
        ({**STRUCTURE, "design": "no_such_design"}, "no shipped design"),
        ({**STRUCTURE, "material": {"youngs_modulus": -1.0}}, "youngs_modulus"),
        ({**STRUCTURE, "contact": {"type": "button"}}, "'plate'"),
        ({**STRUCTURE, "contact": {"type": "plate", "x": 0.5}}, "front face"),
    ],
)
def test_bad_structure_block_is_a_clear_error(tmp_path, structure, match) -> None:
    scene = yaml.safe_load(
        (ROOT / "src/finray_model/config/scenes/load_cell_test.yaml").read_text()
    )
    scene["structure"] = structure
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(scene))
    with pytest.raises(SimError, match=match):
        structure_plant_from_scene(path, cache_dir=tmp_path, progress=False)
    if match != "unknown key":
        return  # the CLI once (a process start is slow)
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "finray_sim.sim_world",
            "--link",
            str(tmp_path / "tty"),
            "--scene",
            str(path),
            "--no-camera",
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert run.returncode == 2
    assert run.stderr.startswith("sim_world: ") and len(run.stderr.strip().splitlines()) == 1


def test_scene_without_structure_names_the_way_out(tmp_path) -> None:
    scene = yaml.safe_load(
        (ROOT / "src/finray_model/config/scenes/load_cell_test.yaml").read_text()
    )
    del scene["structure"]
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(scene))
    with pytest.raises(SimError, match="--plant frem"):
        make_plant(SimConfig(scene=str(path), cache_dir=str(tmp_path)))


def test_scene_keeps_structure_opaque_and_fitted_as_a_file_name(tmp_path) -> None:
    shipped = load_scene("load_cell_test")
    assert shipped.structure is not None and shipped.structure["design"] == "paper_optimum"
    assert shipped.structure["material"] == {"youngs_modulus": 54.8e6}
    data = dict(shipped.spec or {})
    sc = scene_from_mapping({**data, "fitted": "fit.yaml"}, tmp_path, tmp_path / "s.yaml")
    assert sc.fitted == "fit.yaml" and sc.fitted_path() == tmp_path / "fit.yaml"
    for bad, match in (
        ({"structure": [1, 2]}, "structure must be a mapping"),
        ({"fitted": 3}, "fitted must be a file name"),
        ({"fitted": ""}, "fitted must be a file name"),
    ):
        with pytest.raises(SceneError, match=match):
            scene_from_mapping({**data, **bad})
