"""Virtual camera benchmark: render time per 640 x 480 frame of a structure pose vs the FREM
chain, and how exactly the tracker's detector finds the rendered structure's markers.

Poses: the FREM chain (``VirtualCamera.render(theta)``, a grasp-like motion), a synthetic Fin Ray
structure (tests/sim/camera_scenes.py: two walls, 8 ribs, 9 markers on a curved mid-line, bent
0..0.6 rad) and the paper optimum deformed by the fast model on the load cell (finray_design).
OpenCV runs single-threaded.  Prints the tables and writes benchmarks/results/virtual_camera.md.

    python benchmarks/bench_virtual_camera.py [--frames 300]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from _machine import SOURCE_PACKAGES, cpu_name

ROOT = Path(__file__).resolve().parents[1]
for pkg in (*SOURCE_PACKAGES, "finray_design"):
    sys.path.insert(0, str(ROOT / "src" / pkg))
sys.path.insert(0, str(ROOT / "tests" / "sim"))  # the test scenes' poses

from camera_scenes import beam_result, design_pose, layout_for, structure_like_pose  # noqa: E402

from finray_design.fit_frem import relative_angles  # noqa: E402
from finray_design.geometry import load_design  # noqa: E402
from finray_sim.pose import FingerPose  # noqa: E402
from finray_sim.virtual_camera import RenderOptions, VirtualCamera  # noqa: E402
from finray_tracker.detect import DotDetector  # noqa: E402
from finray_tracker.tracker import MarkerTracker, TrackerConfig  # noqa: E402

DESIGN = ROOT / "src/finray_design/config/designs/paper_optimum.yaml"


def time_frames(
    renders: list[Callable[[int], np.ndarray]], n: int
) -> list[tuple[float, float, float]]:
    """Minimum, median and 95th percentile of the time per frame [ms] of every render; the
    renders interleaved frame by frame in a shuffled order, so that other jobs on the machine
    and the caches slow them alike (first round excluded)."""
    for render in renders:
        render(0)
    rng = np.random.default_rng(0)
    times = np.zeros((len(renders), n))
    for k in range(n):
        for i in rng.permutation(len(renders)):
            t0 = time.perf_counter()
            renders[i](k)
            times[i, k] = time.perf_counter() - t0
    ms = 1e3 * times
    return [(float(r.min()), float(np.median(r)), float(np.percentile(r, 95))) for r in ms]


def marker_errors(cam: VirtualCamera, pose: FingerPose) -> tuple[np.ndarray, float]:
    """Detector's centroid error per marker [px] and the tracker's largest link-angle error
    against fit_frem.relative_angles(pose.markers) [rad] of one clean frame."""
    img = cam.render_pose(pose)
    found = DotDetector().detect(img)
    truth = cam.project(pose.markers)
    err = np.min(np.linalg.norm(truth[:, None] - found.uv[None], axis=-1), axis=1)
    tracker = MarkerTracker(layout_for(pose), cam.camera, cam.homography, TrackerConfig.default())
    r = tracker.process(img)
    return err, float(np.max(np.abs(r.angles.theta - relative_angles(pose.markers))))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="frames per speed run")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/virtual_camera.md"))
    args = ap.parse_args()
    cv2.setNumThreads(1)
    cam = VirtualCamera()
    design = load_design(DESIGN)
    t0 = time.perf_counter()
    deformed = design_pose(design, result=beam_result(design, 0.15))
    solve_s = time.perf_counter() - t0
    bends = np.linspace(0.0, 0.6, 24)
    synthetic = [structure_like_pose(bend=float(b)) for b in bends]
    t = np.arange(args.frames) / 60.0
    thetas = 0.12 * np.sin(2 * np.pi * 0.7 * t)[:, None] * np.linspace(1.0, 0.3, 8)
    n = args.frames
    scenes: list[tuple[str, int, Callable[[int, RenderOptions], np.ndarray]]] = [
        (
            "FREM chain, render(theta)",
            sum(len(p) for p in cam.chain_pose(thetas[0]).polylines),
            lambda k, o: cam.render(thetas[k], o, frame_index=k),
        ),
        (
            "synthetic structure (61-point walls, 8 ribs)",
            sum(len(p) for p in synthetic[0].polylines),
            lambda k, o: cam.render_pose(synthetic[k % len(synthetic)], o, frame_index=k),
        ),
        (
            "paper optimum, fast model (121/78-point walls, 9 ribs)",
            sum(len(p) for p in deformed.polylines),
            lambda k, o: cam.render_pose(deformed, o, frame_index=k),
        ),
    ]
    lines = [
        "# finray_sim virtual camera benchmark",
        "",
        f"640 x 480 frames, OpenCV {cv2.__version__}, cv2.setNumThreads(1), {cpu_name()}, "
        f"Python {platform.python_version()}. {n} frames per run, the runs interleaved frame by "
        "frame in a shuffled order (first round excluded); min ~ the cost on a quiet core. Load "
        f"average at start {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (other jobs "
        "inflate the median and p95).",
        "",
        "## Render time per frame",
        "",
        "| pose | polyline points | options | min [ms] | median [ms] | p95 [ms] |",
        "|---|---:|---|---:|---:|---:|",
    ]
    runs = [
        (name, points, label, render, opt)
        for label, opt in (("clean", RenderOptions()), ("noise 2", RenderOptions(noise_sigma=2)))
        for name, points, render in scenes
    ]
    timed = time_frames([lambda k, r=r, o=o: r(k, o) for *_, r, o in runs], n)  # type: ignore[misc]
    for (name, points, label, _, _), (low, med, p95) in zip(runs, timed, strict=True):
        lines.append(f"| {name} | {points} | {label} | {low:.2f} | {med:.2f} | {p95:.2f} |")
    lines += [
        "",
        f"(The fast-model solve of the deformed pose took {solve_s:.1f} s; not part of a frame.)",
        "",
        "## Marker centroids and link angles on rendered structures (clean frames)",
        "",
        "Centroid error: distance from `camera.project(pose.markers)` to the nearest dot the "
        "tracker's DotDetector finds [px]; angle error: the tracker (a layout through the pose's "
        "markers) against `finray_design.fit_frem.relative_angles(pose.markers)` [rad].",
        "",
        "| poses | markers | centroid RMS [px] | centroid max [px] | angle max [rad] |",
        "|---|---:|---:|---:|---:|",
    ]
    sets = {
        f"synthetic, bend 0..0.6 rad ({len(bends)} poses)": synthetic,
        "paper optimum undeformed, base 0..0.3 rad (7 poses)": [
            design_pose(design, float(a)) for a in np.linspace(0.0, 0.3, 7)
        ],
        "paper optimum, fast model, base 0.15 rad on the button": [deformed],
    }
    for name, poses in sets.items():
        results = [marker_errors(cam, p) for p in poses]
        err = np.concatenate([e for e, _ in results])
        worst = max(a for _, a in results)
        lines.append(
            f"| {name} | {err.size} | {np.sqrt(np.mean(err**2)):.4f} | {err.max():.4f} | "
            f"{worst:.5f} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
