"""The structural finger's quasi-static response as a dense table (the simulated rig's truth).

The finray_design fast beam model turns the finger's base (angle control) from delta = 0 to
``delta_max`` against the load-cell plate (:mod:`finray_design.load_path`) and records, at every
load stop: delta, the motor torque tau (the moment of the contact force about the motor axis),
the contact force (world), the world position of every beam node and the 9 marker points (the
mid-line between the front and back wall centre lines at the FREM joint stations,
finray_design.fit_frem), with the truth link angles the tracker would measure from them.  A
sample is a look-up: delta(tau) by linear interpolation on the torque column (checked strictly
increasing at build), everything else linear in delta.  The disk cache is
:mod:`.structure_cache`; docs/architecture.md ("structural plant").
"""

from __future__ import annotations

import bisect
import itertools
import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from finray_design.beam import BeamResult
from finray_design.beam_mesh import BeamMesh
from finray_design.designs import named_design
from finray_design.errors import DesignError
from finray_design.fit_frem import chain_stations, midline, relative_angles
from finray_design.geometry import Design
from finray_design.load_path import PlateContact, solve_plate_path
from finray_design.material import Material

from .errors import SimError

__all__ = [
    "StructureSpec",
    "StructureTable",
    "TableSettings",
    "build_table",
    "member_polylines",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_SPEC_KEYS = {"design", "material", "contact"}


@dataclass(frozen=True)
class StructureSpec:
    """The finger a scene's ``structure:`` block names (finray_design objects).

    Attributes:
        design: the geometry; design_name: how the scene named it (a shipped name or a path).
        material: the material (unspecified fields: finray_design.material defaults).
        contact: the load-cell plate.
    """

    design: Design
    design_name: str
    material: Material
    contact: PlateContact

    @classmethod
    def from_mapping(
        cls, data: Any, *, base_dir: Path | None = None, source: str = "structure"
    ) -> StructureSpec:
        """From ``{design: NAME|PATH, material: {...}, contact: {type: plate, x: ...}}``.

        Raises:
            SimError: anything missing, unknown or invalid (the message names it).
        """
        if not isinstance(data, Mapping):
            raise SimError(f"{source}: expected a mapping with design, material, contact")
        unknown = sorted(str(k) for k in set(data) - _SPEC_KEYS)
        if unknown:
            raise SimError(f"{source}: unknown key(s) {unknown} (known: {sorted(_SPEC_KEYS)})")
        name = data.get("design")
        if not isinstance(name, str) or not name:
            raise SimError(f"{source}: design must be a design name or YAML path, got {name!r}")
        try:
            design = named_design(name, base_dir)
        except DesignError as err:
            raise SimError(f"{source}: design: {err}") from None
        try:  # these messages name the source themselves
            material = Material.from_mapping(
                data.get("material") or {}, source=f"{source}: material"
            )
            contact = PlateContact.from_mapping(
                data.get("contact", {"type": "plate"}), source=f"{source}: contact"
            )
            contact.check_on(design)
        except DesignError as err:
            raise SimError(str(err)) from None
        return cls(design, name, material, contact)

    def to_key_mapping(self) -> dict[str, Any]:
        """What decides the table (the design's values, not its name)."""
        return {
            "design": self.design.to_mapping(),
            "material": self.material.to_mapping(),
            "contact": {"type": "plate", "x": self.contact.x},
        }


@dataclass(frozen=True)
class TableSettings:
    """How the table is built.

    Attributes:
        delta_max: largest base angle [rad]; its torque must reach ``min_torque``.
        stops: rows of the table, equally spaced in delta from 0 to ``delta_max``.
        min_torque: the largest torque the rig applies (its motor's stall torque) [N m].
    """

    delta_max: float = 1.3
    stops: int = 131
    min_torque: float = 0.6

    def __post_init__(self) -> None:
        if not (math.isfinite(self.delta_max) and 0.0 < self.delta_max < math.pi / 2):
            raise SimError(f"table settings: delta_max must be in (0, pi/2), got {self.delta_max}")
        if isinstance(self.stops, bool) or not isinstance(self.stops, int) or self.stops < 3:
            raise SimError(f"table settings: stops must be an integer >= 3, got {self.stops!r}")
        if not (math.isfinite(self.min_torque) and self.min_torque > 0.0):
            raise SimError(f"table settings: min_torque must be positive, got {self.min_torque}")

    def deltas(self) -> FloatArray:
        return np.linspace(0.0, self.delta_max, self.stops)

    def to_mapping(self) -> dict[str, Any]:
        return {"delta_max": self.delta_max, "stops": self.stops, "min_torque": self.min_torque}


@dataclass(frozen=True, eq=False)
class StructureTable:
    """The quasi-static path, one row per load stop (world frame ``finray_base``, SI units).

    Attributes:
        delta: (S,) base (shaft) angles from 0, increasing [rad].
        torque: (S,) motor torque, strictly increasing from 0 [N m].
        force: (S, 2) contact force on the finger [N].
        nodes: (S, n, 2) beam node positions [m].
        markers: (S, 9, 2) marker points, base to tip [m].
        angles: (S, 8) truth link angles (fit_frem.relative_angles of the markers) [rad].
        polylines: node indices of the drawn members (front wall, back wall, ribs, tip, base).
        widths: drawn width (member thickness) of each polyline [m].
        kinds: what each polyline is: 'wall' or 'rib'.
        key: the cache key it was built under.
        build_seconds: wall time of its build [s] (0: not known).
    """

    delta: FloatArray
    torque: FloatArray
    force: FloatArray
    nodes: FloatArray
    markers: FloatArray
    angles: FloatArray
    polylines: tuple[IntArray, ...]
    widths: tuple[float, ...]
    kinds: tuple[str, ...]
    key: str = ""
    build_seconds: float = 0.0
    _delta_list: list[float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        s = self.delta.shape[0] if self.delta.ndim == 1 else -1
        shapes = {
            "torque": (self.torque.shape, (s,)),
            "force": (self.force.shape, (s, 2)),
            "markers": (self.markers.shape, (s, 9, 2)),
            "angles": (self.angles.shape, (s, 8)),
        }
        for name, (got, want) in shapes.items():
            if s < 2 or got != want:
                raise SimError(f"structure table: {name} has shape {got}, expected {want}")
        if self.nodes.ndim != 3 or self.nodes.shape[0] != s or self.nodes.shape[2] != 2:
            raise SimError(f"structure table: nodes has shape {self.nodes.shape}")
        for name in ("delta", "torque", "force", "nodes", "markers", "angles"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise SimError(f"structure table: non-finite {name}")
        if self.delta[0] != 0.0 or np.any(np.diff(self.delta) <= 0.0):
            raise SimError("structure table: delta must increase from 0")
        if self.torque[0] != 0.0 or np.any(np.diff(self.torque) <= 0.0):
            raise SimError(
                "structure table: the torque is not strictly increasing along the path "
                "(delta(tau) is not single-valued; lower delta_max)"
            )
        n = self.nodes.shape[1]
        if len({len(self.polylines), len(self.widths), len(self.kinds)}) != 1 or any(
            p.ndim != 1 or p.size < 2 or p.min() < 0 or p.max() >= n for p in self.polylines
        ):
            raise SimError("structure table: bad polylines")
        object.__setattr__(self, "_delta_list", [float(x) for x in self.delta])

    @property
    def stops(self) -> int:
        return int(self.delta.size)

    @property
    def max_torque(self) -> float:
        return float(self.torque[-1])

    def delta_at(self, torque: float) -> float:
        """delta(tau), linear on the torque column; clamped to [0, delta_max] [rad]."""
        return float(np.interp(torque, self.torque, self.delta))

    def locate(self, delta: float) -> tuple[int, float]:
        """(row i, weight w) with delta = (1 - w) delta_i + w delta_{i+1}, w in [0, 1]."""
        d = self._delta_list
        i = min(max(bisect.bisect_right(d, delta) - 1, 0), len(d) - 2)
        w = (delta - d[i]) / (d[i + 1] - d[i])
        return i, min(max(w, 0.0), 1.0)

    def row(self, column: FloatArray, i: int, w: float) -> FloatArray:
        """``column`` (one of the per-stop arrays) linear in delta between rows i and i+1."""
        out: FloatArray = column[i] + w * (column[i + 1] - column[i])
        return out


def member_polylines(
    mesh: BeamMesh,
) -> tuple[tuple[IntArray, ...], tuple[float, ...], tuple[str, ...]]:
    """The members of the beam mesh as node chains, with their thicknesses and kinds.

    In order: the front and back walls (the mesh's chains), the ribs base to tip (the paths of
    the other elements between the walls), the tip wall (the path between the walls' tip
    nodes), the base (the bottom beam, bonded to the hub: the two clamped nodes).  Kinds:
    'wall' or 'rib' (finray_sim.pose).
    """
    front, back = mesh.front_chain.tolist(), mesh.back_chain.tolist()
    walls = set(front) | set(back)
    wall_edges = {frozenset(e) for chain in (front, back) for e in itertools.pairwise(chain)}
    adjacent: dict[int, list[tuple[int, float]]] = {}
    for (a, b), h in zip(mesh.elements.tolist(), mesh.thickness.tolist(), strict=True):
        if frozenset((a, b)) not in wall_edges:
            adjacent.setdefault(a, []).append((b, h))
            adjacent.setdefault(b, []).append((a, h))
    back_set = set(back)
    back_h = max(
        h
        for (a, b), h in zip(mesh.elements.tolist(), mesh.thickness.tolist(), strict=True)
        if frozenset((a, b)) in wall_edges and a in back_set
    )
    paths: list[tuple[list[int], float]] = []
    seen: set[frozenset[int]] = set()
    for start in sorted(walls):
        for nxt, h in adjacent.get(start, []):
            if frozenset((start, nxt)) in seen:
                continue
            path, prev, node = [start], start, nxt
            seen.add(frozenset((start, nxt)))
            while node not in walls:
                path.append(node)
                step = [m for m, _ in adjacent[node] if m != prev]
                if len(step) != 1:
                    raise SimError(f"structure: node {node} is not inside one member")
                prev, node = node, step[0]
                seen.add(frozenset((prev, node)))
            path.append(node)
            paths.append((path, float(h)))
    tip_ends = {front[-1], back[-1]}
    tips = [p for p in paths if {p[0][0], p[0][-1]} == tip_ends]
    ribs = sorted(
        (p for p in paths if p not in tips),
        key=lambda p: float(mesh.nodes[p[0][0] if p[0][0] in set(front) else p[0][-1], 0]),
    )
    members = [(front, float(mesh.front_thickness), "wall"), (back, float(back_h), "wall")]
    members += [(p, h, "rib") for p, h in ribs]
    members += [(p, h, "wall") for p, h in tips]
    members.append((list(mesh.clamped[:2]), float(np.min(mesh.thickness)), "wall"))
    return (
        tuple(np.array(m[0], dtype=np.int64) for m in members),
        tuple(m[1] for m in members),
        tuple(m[2] for m in members),
    )


def _markers(nodes: FloatArray, mesh: BeamMesh) -> FloatArray:
    return midline(nodes[mesh.front_chain], nodes[mesh.back_chain], chain_stations())


def _world_nodes(mesh: BeamMesh, state: BeamResult) -> FloatArray:
    assert state.displacements is not None and state.metrics is not None
    theta = state.metrics.base_angle
    c, s = math.cos(theta), math.sin(theta)
    x = mesh.nodes + state.displacements[:, :2]
    return np.column_stack([c * x[:, 0] - s * x[:, 1], s * x[:, 0] + c * x[:, 1]])


def build_table(
    spec: StructureSpec,
    settings: TableSettings | None = None,
    *,
    key: str = "",
    progress: bool = True,
) -> StructureTable:
    """Solve the path with the fast model and tabulate it (progress and build time on stderr).

    Raises:
        SimError: the solve fails, the torque is not monotone, or it does not reach
            ``settings.min_torque`` at ``delta_max``.
    """
    cfg = settings or TableSettings()
    deltas = cfg.deltas()
    started = time.perf_counter()
    bar = _progress_bar(cfg.stops - 1, progress)
    try:
        path = solve_plate_path(
            spec.design,
            spec.material,
            spec.contact,
            deltas[1:],
            on_state=lambda _: bar.update(1) if bar is not None else None,
        )
    except DesignError as err:
        raise SimError(f"structure table: {err}") from None
    finally:
        if bar is not None:
            bar.close()
    mesh = path.mesh
    nodes = np.stack([mesh.nodes, *(_world_nodes(mesh, r) for r in path.results)])
    force = np.array([(0.0, 0.0), *(r.metrics.contact_force for r in path.results if r.metrics)])
    torque = np.array([0.0, *(-r.base_moment for r in path.results)])
    markers = np.stack([_markers(x, mesh) for x in nodes])
    angles = np.stack([relative_angles(m) for m in markers])
    polylines, widths, kinds = member_polylines(mesh)
    seconds = time.perf_counter() - started
    table = StructureTable(
        deltas, torque, force, nodes, markers, angles, polylines, widths, kinds, key, seconds
    )
    if table.max_torque < cfg.min_torque:
        raise SimError(
            f"structure table: the torque at delta_max = {cfg.delta_max} rad is "
            f"{table.max_torque:.4g} N m, below the rig's {cfg.min_torque} N m (raise delta_max)"
        )
    if progress:
        print(
            f"structure table: {cfg.stops} stops to delta = {cfg.delta_max} rad "
            f"(tau {table.max_torque:.3f} N m) built in {seconds:.1f} s (fast beam model)",
            file=sys.stderr,
            flush=True,
        )
    return table


def _progress_bar(total: int, enabled: bool) -> Any:
    """A tqdm bar on a terminal; in a log (not a terminal) one line instead of the bar."""
    if not enabled:
        return None
    if not sys.stderr.isatty():
        print(
            f"structure table: building {total + 1} stops (fast beam model) ...",
            file=sys.stderr,
            flush=True,
        )
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="structure table", unit="stop", file=sys.stderr, leave=False)
