"""The simulated rig and world of the finray suite (docs/architecture.md; README.md beside).

The rig (no rclpy): :mod:`.config` (SimConfig, FaultConfig), :mod:`.plants` (the finger against
the load cell: the finray_design structure, tabulated by :mod:`.structure_table` and cached by
:mod:`.structure_cache`, or the FREM), :mod:`.pose` (what the camera draws), :mod:`.board`
(the firmware, emitting finray_driver.protocol frames), :mod:`.pty_server` (SimRig: the board on
a pseudo-terminal), :mod:`.cli` (``finray-simrig``).
The world (ROS nodes, imported on use): :mod:`.sim_world`, :mod:`.virtual_camera_node`, with
the renderer :mod:`.virtual_camera`. ``avr/`` is reserved for the simavr firmware-in-the-loop
harness.
"""

from .board import ExperimentProfile, SimBoard, SimStats
from .config import FaultConfig, G, SimConfig
from .errors import SimError
from .plants import FremPlant, PhysicalState, Plant, StructurePlant, make_plant
from .pty_server import RigState, SimRig

__all__ = [
    "ExperimentProfile",
    "FaultConfig",
    "FremPlant",
    "G",
    "PhysicalState",
    "Plant",
    "RigState",
    "SimBoard",
    "SimConfig",
    "SimError",
    "SimRig",
    "SimStats",
    "StructurePlant",
    "make_plant",
]
