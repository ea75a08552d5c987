"""Draw docs/img/virtual_camera_structure.png: what the tracker sees of the structure and of the
FREM chain.

    python tools/draw_virtual_camera.py [OUT.png]   # default docs/img/virtual_camera_structure.png

Left: the paper optimum (finray_design) deformed by the fast model, its base turned 0.15 rad
against the load cell's button, rendered by ``VirtualCamera.render_pose`` (walls light, ribs
darker, the 9 markers at the FREM stations of the mid-line).  Right: the FREM chain at the
relative angles of those markers (``VirtualCamera.render``, the FREM plant's picture).  Clean
frames (the simulated rig adds 2 grey levels of sensor noise).  The poses are the tests' (tests/sim/
camera_scenes.py).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("finray_common", "finray_design", "finray_tracker", "finray_sim"):
    sys.path.insert(0, str(ROOT / "src" / pkg))
sys.path.insert(0, str(ROOT / "tests" / "sim"))

from camera_scenes import beam_result, design_pose  # noqa: E402

from finray_design.fit_frem import relative_angles  # noqa: E402
from finray_design.geometry import load_design  # noqa: E402
from finray_sim.virtual_camera import VirtualCamera  # noqa: E402

BASE_ANGLE = 0.15  # [rad]


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else ROOT / "docs/img/virtual_camera_structure.png"
    design = load_design(ROOT / "src/finray_design/config/designs/paper_optimum.yaml")
    pose = design_pose(design, result=beam_result(design, BASE_ANGLE))
    cam = VirtualCamera()
    frames = {
        f"structure (paper optimum, fast model, base {BASE_ANGLE} rad on the load cell)": (
            cam.render_pose(pose)
        ),
        "FREM chain at the structure markers' link angles": cam.render(
            relative_angles(pose.markers)
        ),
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
