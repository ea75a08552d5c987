"""Plants of the simulated rig: commanded motor torque -> finger state -> load-cell force.

``FremPlant`` is the FREM quasi-static equilibrium of ``finray_model.frem`` (the finger of
Table III/V against a plane load cell at link 5, Fig. 8): the estimator's own model, for tests
that need it as the truth.  ``StructurePlant`` is the structural finger of finray_design (the
fast beam model's load path against the load-cell plate, tabulated by
:mod:`.structure_table`): an independent truth; its link angles are those the tracker would
measure from the markers on the structure, its encoder reads the shaft angle.  The rig drives
either through a first-order lag of time constant ``relaxation_time`` (the FREM chain's c1/k1,
the viscous joint relaxation of eq. 17, lumped; for the structure the scene's chain's c1/k1).

See src/finray_sim/README.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from finray_model.frem import Chain, MotorTorque, PlaneContact, StaticProblem
from finray_model.frem.errors import FremError
from finray_model.frem.scene import load_scene

from .config import SimConfig
from .errors import SimError
from .pose import FingerPose
from .structure_cache import load_table
from .structure_table import StructureSpec, StructureTable, TableSettings

__all__ = [
    "PLANTS",
    "FremPlant",
    "PhysicalState",
    "Plant",
    "StructurePlant",
    "make_plant",
    "structure_plant_from_scene",
]

#: The plant names ``make_plant`` accepts ("auto": the structure).
PLANTS = ("auto", "frem", "structure")

#: Drawn width of the FREM chain's beam [m] (the virtual camera's default finger width).
FREM_DRAWN_WIDTH = 0.006


@dataclass(frozen=True)
class PhysicalState:
    """What the sensors see at one instant (true values)."""

    motor_torque: float  # [N m]
    current: float  # true motor current [A]
    load_force: float  # force on the load cell [N], >= 0 (compression)
    shaft_angle: float  # what the encoder reads: the motor shaft's angle [rad]


class Plant(Protocol):
    """Finger model: equilibrium state for a motor torque.

    Attributes:
        name: 'frem' or 'structure'.
        n: number of link angles.
        shaft_angle: the motor shaft's angle at the last solve (what the encoder reads) [rad].
        relaxation_time: the rig's first-order lag from motor to finger [s].
        failures: solves that did not converge (the last good state was kept).
    """

    name: str
    n: int
    relaxation_time: float
    failures: int

    @property
    def shaft_angle(self) -> float:
        """The motor shaft's angle at the last solve [rad]."""

    def solve(self, torque: float) -> tuple[np.ndarray, float]:
        """Link angles theta (N,) [rad] and load-cell force [N] for the motor torque [N m]."""

    def pose(self) -> FingerPose:
        """The finger at the last solve, as the camera draws it."""


def _relaxation(chain: Chain) -> float:
    return float(chain.damping[0] / chain.stiffness[0]) if chain.stiffness[0] > 0 else 0.0


class FremPlant:
    """FREM quasi-static equilibrium (finray_model.frem.statics) against a plane load cell.

    The cell's face is the plane through the contact point of the straight finger (plus
    ``gap`` in +y), normal (0, -1): a positive motor torque presses link ``link`` onto it
    (paper section II.C, eq. 26: the cell pushes the finger in -y).  The encoder reads theta_1.
    """

    name = "frem"

    def __init__(
        self, chain: Chain | None = None, *, link: int = 5, offset: float = 0.005, gap: float = 0.0
    ) -> None:
        self.chain = chain if chain is not None else Chain.paper()
        self.n = self.chain.n
        self.relaxation_time = _relaxation(self.chain)
        x0 = self.chain.point_on_link(np.zeros(self.n), link, offset)
        self.problem = StaticProblem(
            self.chain,
            [MotorTorque(0.0), PlaneContact(link, offset, (x0[0], x0[1] + gap), (0.0, -1.0))],
        )
        self._last = self.problem.solve(0.0)
        self.failures = 0

    @property
    def shaft_angle(self) -> float:
        return float(self._last.theta[0])

    def solve(self, torque: float) -> tuple[np.ndarray, float]:
        res = self.problem.solve(float(torque), warm_start=self._last)
        if not res.success:
            res = self.problem.solve(float(torque))
        if res.success:
            self._last = res
        else:
            self.failures += 1
        return self._last.theta.copy(), float(self._last.multipliers[0])

    def pose(self) -> FingerPose:
        """The chain through its joints and tip, a marker on each (config/markers.yaml)."""
        joints = np.asarray(self.chain.joint_positions(self._last.theta), dtype=np.float64)
        return FingerPose((joints,), (FREM_DRAWN_WIDTH,), joints.copy(), joints[0].copy())


class StructurePlant:
    """The structural finger: a look-up in its load-path table (no solve per sample).

    ``solve(torque)``: a torque <= 0 leaves the finger at rest (delta = 0, no force: the real
    rig's hard stop); a torque beyond the table's last stop is clamped there and counted in
    ``clamped``; otherwise delta(tau) and the rest linear in delta (:mod:`.structure_table`).
    The load cell reads the contact force's component along its axis (-y, >= 0).

    Args:
        table: the structure's load path.
        relaxation_time: the rig's lag from motor to finger [s].
    """

    name = "structure"

    def __init__(self, table: StructureTable, *, relaxation_time: float = 0.0) -> None:
        if not (math.isfinite(relaxation_time) and relaxation_time >= 0.0):
            raise SimError(f"relaxation_time must be >= 0, got {relaxation_time!r}")
        self.table = table
        self.n = int(table.angles.shape[1])
        self.relaxation_time = float(relaxation_time)
        self.failures = 0
        self.clamped = 0
        self.shaft_angle = 0.0
        self._row = (0, 0.0)

    def solve(self, torque: float) -> tuple[np.ndarray, float]:
        tau = float(torque)
        table = self.table
        if not math.isfinite(tau):
            self.failures += 1
        elif tau <= 0.0:
            self._row, self.shaft_angle = (0, 0.0), 0.0
        elif tau >= table.max_torque:
            if tau > table.max_torque:
                self.clamped += 1
            self._row, self.shaft_angle = (table.stops - 2, 1.0), float(table.delta[-1])
        else:
            self.shaft_angle = table.delta_at(tau)
            self._row = table.locate(self.shaft_angle)
        i, w = self._row
        theta = table.row(table.angles, i, w)
        force_y = table.force[i, 1] + w * (table.force[i + 1, 1] - table.force[i, 1])
        return theta, max(0.0, -float(force_y))

    def pose(self) -> FingerPose:
        """Walls, ribs, tip and base centre lines with their thicknesses; the markers; the hub."""
        table = self.table
        i, w = self._row
        nodes = table.row(table.nodes, i, w)
        return FingerPose(
            tuple(nodes[line] for line in table.polylines),
            table.widths,
            table.row(table.markers, i, w),
            np.zeros(2),
            kinds=table.kinds,
        )


def structure_plant_from_scene(
    scene: str | Path = "load_cell_test",
    *,
    settings: TableSettings | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = True,
) -> StructurePlant:
    """The structural plant of the finger ``scene``'s ``structure:`` block names; the rig's lag
    is the scene chain's c1/k1.

    Raises:
        SimError: the scene cannot be read, has no (or a bad) ``structure:`` block, or the
            table cannot be built.
    """
    try:
        sc = load_scene(scene)
    except (FremError, OSError) as err:
        raise SimError(f"cannot load scene {str(scene)!r}: {err}") from None
    if sc.structure is None:
        raise SimError(
            f"scene {sc.name!r} names no structure (a 'structure:' block with its design) "
            "for the structural plant; use the FREM plant (--plant frem)"
        )
    where = str(sc.source) if sc.source else sc.name
    base_dir = sc.source.parent if sc.source else None
    spec = StructureSpec.from_mapping(sc.structure, base_dir=base_dir, source=f"{where}: structure")
    table = load_table(spec, settings, directory=cache_dir, progress=progress)
    return StructurePlant(table, relaxation_time=_relaxation(sc.chain))


def make_plant(config: SimConfig) -> Plant:
    """The plant ``config.plant`` names: 'frem' (the FREM equilibrium at the configured
    contact), 'structure' or 'auto' (the structure of ``config.scene``)."""
    if config.plant == "frem":
        return FremPlant(
            link=config.contact_link, offset=config.contact_offset, gap=config.cell_gap
        )
    return structure_plant_from_scene(config.scene, cache_dir=config.cache_dir)
