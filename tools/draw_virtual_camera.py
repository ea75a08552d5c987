"""Draw docs/img/virtual_camera_structure.png: what the tracker sees of the simulated rig's
finger, the structure, and of the FREM chain.

    python tools/draw_virtual_camera.py [OUT.png]   # default docs/img/virtual_camera_structure.png

Left: the structural plant (finray_sim.plants.StructurePlant, scene ``load_cell_test``: the paper
optimum pressed on the load-cell plate) at the testbed torque, rendered by
``VirtualCamera.render_pose`` (walls light, ribs darker, the 9 markers at the FREM stations of
the mid-line).  Right: the FREM chain at the plant's truth link angles (``VirtualCamera.render``,
the FREM plant's picture).  Clean frames (the simulated rig adds 2 grey levels of sensor noise).
The plant's table comes from the user's cache (built there the first time).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("finray_common", "finray_design", "finray_model", "finray_tracker", "finray_sim"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

from finray_sim.plants import structure_plant_from_scene  # noqa: E402
from finray_sim.virtual_camera import VirtualCamera  # noqa: E402

TORQUE = 0.4944  # the testbed's torque [N m]


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else ROOT / "docs/img/virtual_camera_structure.png"
    plant = structure_plant_from_scene("load_cell_test")
    theta, force = plant.solve(TORQUE)
    pose = plant.pose()
    if not pose.kinds:  # the ribs' kind, should the plant not give it
        pose = dataclasses.replace(pose, kinds=plant.table.kinds)
    cam = VirtualCamera()
    frames = {
        f"structure (load_cell_test, {TORQUE} N m: delta {plant.shaft_angle:.2f} rad, "
        f"{force:.1f} N on the plate)": cam.render_pose(pose),
        "FREM chain at the structure's link angles": cam.render(theta),
    }
    fig, axes = plt.subplots(1, 2, figsize=(12.8, 5.0))
    for ax, (title, bgr) in zip(axes, frames.items(), strict=True):
        ax.imshow(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        ax.set_title(title, fontsize=10)
        ax.set_axis_off()
    fig.suptitle("Virtual camera, 640 x 480 frames as the tracker sees them", fontsize=11)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
