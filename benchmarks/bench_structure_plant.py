#!/usr/bin/env python3
"""The structural plant of the simulated rig: table build, look-up cost, accuracy, what it shows.

- build: the shipped scene's table (``load_cell_test``'s structure block: paper_optimum,
  E = 54.8 MPa, the load-cell plate at x = 48 mm) built into a fresh cache directory with the
  fast beam model (finray_sim.structure_cache.load_table), then read back from the cache;
- look-up: ``StructurePlant.solve`` per sample over a torque programme (uniform in 0..0.62 N m,
  so every row is hit), median and p99 of perf_counter_ns per call; ``pose()`` likewise (the
  camera's 60 Hz call, not per sample);
- accuracy: the table interpolated at random base angles off its stops against direct fast-model
  solves of those angles (force, markers, truth link angles, delta(tau));
- figures: the truth link angles at 0.4944 N m (the paper's test) and at the stall torque
  0.6 N m -- the distal joints 6..8 against the proximal ones (the Fin Ray effect) -- and the
  load-cell force against the FREM of the same scene (``load_cell_test``);
- FE: the NGSolve FE truth has no plate contact (fe_ngsolve has circle contacts only), so the
  same table cannot be built with it; one FE load step of the load-cell *button* scene (angle
  control, one table spacing) is timed and multiplied by the table's load steps, stated as an
  extrapolation (``--no-fe`` skips it).

Prints Markdown and writes it to benchmarks/results/structure_plant.md.
Usage: python benchmarks/bench_structure_plant.py [--samples 20000] [--no-fe]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("finray_common", "finray_design", "finray_model", "finray_driver", "finray_sim"):
    sys.path.insert(0, str(ROOT / "src" / _pkg))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
from _machine import cpu_name  # noqa: E402

from finray_design.beam import solve_problem  # noqa: E402
from finray_design.fit_frem import chain_stations, midline, relative_angles  # noqa: E402
from finray_design.load_path import plate_problem  # noqa: E402
from finray_model.frem.scene import load_scene  # noqa: E402
from finray_sim.plants import FremPlant, StructurePlant  # noqa: E402
from finray_sim.structure_cache import load_table  # noqa: E402
from finray_sim.structure_table import StructureSpec, StructureTable  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "structure_plant.md"
FIGURE = RESULTS.with_suffix(".png")
TESTBED_TORQUE = 0.4944
STALL_TORQUE = 0.6


def _percentiles(ns: list[int]) -> tuple[float, float]:
    a = np.asarray(ns, dtype=float) * 1e-3
    return float(np.median(a)), float(np.percentile(a, 99))


def _direct(spec: StructureSpec, delta: float) -> tuple[np.ndarray, np.ndarray, float]:
    problem, _ = plate_problem(spec.design, spec.material, spec.contact, delta)
    result = solve_problem(problem)
    assert result.converged and result.metrics is not None and result.displacements is not None
    mesh = problem.mesh
    c, s = np.cos(delta), np.sin(delta)
    x = mesh.nodes + result.displacements[:, :2]
    world = np.column_stack([c * x[:, 0] - s * x[:, 1], s * x[:, 0] + c * x[:, 1]])
    markers = midline(world[mesh.front_chain], world[mesh.back_chain], chain_stations())
    return np.array(result.metrics.contact_force), markers, -result.base_moment


def accuracy(spec: StructureSpec, table: StructureTable, points: int) -> list[str]:
    rng = np.random.default_rng(2026)
    spacing = table.delta[1] - table.delta[0]
    rows = rng.choice(np.arange(1, table.stops - 1), points, replace=False)
    out = [
        "| delta [rad] | F direct [N] | F error (rel.) | markers max error [um] "
        "| angles max error [mrad] | delta(tau) error [mrad] |",
        "|---|---|---|---|---|---|",
    ]
    for delta in np.sort(table.delta[rows] + rng.uniform(0.2, 0.8, points) * spacing):
        force, markers, torque = _direct(spec, float(delta))
        i, w = table.locate(float(delta))
        f_err = np.linalg.norm(table.row(table.force, i, w) - force) / np.linalg.norm(force)
        m_err = np.max(np.abs(table.row(table.markers, i, w) - markers))
        a_err = np.max(np.abs(table.row(table.angles, i, w) - relative_angles(markers)))
        d_err = abs(table.delta_at(torque) - delta)
        out.append(
            f"| {delta:.4f} | {np.linalg.norm(force):.4f} | {f_err:.1e} | {m_err * 1e6:.2f} "
            f"| {a_err * 1e3:.4f} | {d_err * 1e3:.4f} |"
        )
    return out


def fe_extrapolation(spec: StructureSpec, table: StructureTable, steps: int) -> list[str]:
    from finray_design.fe_ngsolve import SolverControls, solve_fe
    from finray_design.scene import LoadCellScene

    spacing = float(table.delta[1] - table.delta[0])
    scene = LoadCellScene(control="angle", base_angle=spacing, contact_x=spec.contact.x)
    controls = SolverControls(initial_step=1.0, adaptive=False)
    started = time.perf_counter()
    fe = solve_fe(spec.design, spec.material, scene, mesh_size=0.5e-3, controls=controls)
    seconds = time.perf_counter() - started
    per_step = seconds / max(fe.steps, 1)
    estimate = per_step * steps
    return [
        f"- one FE load step (NGSolve P2, mesh 0.5 mm, {fe.n_dofs} dofs, meshing included; "
        f"the load-cell button scene turned by one table spacing, {spacing:g} rad; converged: "
        f"{fe.converged}): {seconds:.1f} s",
        f"- extrapolated FE build of a table of the same load steps ({steps}, the fast model's "
        f"continuation): ~{estimate / 60:.0f} min, *an extrapolation, not a build*: the FE has "
        "no plate contact (circle contacts only), and its steps at large angles need more Newton "
        "iterations than the first",
    ]


def figure(table: StructureTable, plate_y: float) -> None:
    """The deformed structure at a few torques (walls, ribs, markers, the plate's line) and the
    table's curves: load-cell force and shaft angle against the motor torque."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5))
    plant = StructurePlant(table)
    for tau, colour in ((0.0, "0.6"), (0.25, "tab:blue"), (TESTBED_TORQUE, "tab:red")):
        plant.solve(tau)
        pose = plant.pose()
        for k, line in enumerate(pose.polylines):
            ax.plot(*(1e3 * line.T), color=colour, lw=0.8, label=f"{tau:g} N m" if k == 0 else None)
        ax.plot(*(1e3 * pose.markers.T), "o", color=colour, ms=4)
    ax.axhline(1e3 * plate_y, color="k", ls="--", lw=0.8, label="plate (contact point only)")
    ax.plot(0, 0, "k+", ms=10)
    ax.set(xlabel="x [mm]", ylabel="y [mm]", title="structure on the load-cell plate")
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    bx.plot(table.torque, -table.force[:, 1], label="load cell F [N]")
    bx.plot(table.torque, np.degrees(table.delta) / 10, label="shaft angle [10 deg]")
    bx.axvline(TESTBED_TORQUE, color="k", ls=":", lw=0.8)
    bx.set(xlabel="motor torque [N m]", title=f"the table ({table.stops} stops)")
    bx.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)
    plt.close(fig)


def main() -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--samples", type=int, default=20000, help="look-up calls timed")
    p.add_argument("--points", type=int, default=3, help="direct solves for the accuracy")
    p.add_argument("--no-fe", dest="fe", action="store_false", help="skip the FE timing")
    args = p.parse_args()
    load_before = os.getloadavg()[0]
    scene = load_scene("load_cell_test")
    assert scene.structure is not None and scene.source is not None
    spec = StructureSpec.from_mapping(scene.structure, base_dir=scene.source.parent)
    with tempfile.TemporaryDirectory() as cache:
        started = time.perf_counter()
        table = load_table(spec, directory=cache, progress=True)
        build_wall = time.perf_counter() - started
        started = time.perf_counter()
        load_table(spec, directory=cache, progress=False)
        read_wall = time.perf_counter() - started
        cache_bytes = sum(f.stat().st_size for f in Path(cache).rglob("*.npz"))
    problem, _ = plate_problem(spec.design, spec.material, spec.contact, float(table.delta[-1]))
    figure(table, problem.planes[0].point[1])
    steps = solve_problem(problem, stops=tuple(table.delta[1:] / table.delta[-1])).steps

    plant = StructurePlant(table, relaxation_time=0.1)
    rng = np.random.default_rng(1)
    torques = rng.uniform(0.0, table.max_torque, args.samples).tolist()
    for tau in torques[:1000]:  # warm-up
        plant.solve(tau)
    solve_ns, pose_ns = [], []
    clock = time.perf_counter_ns
    for tau in torques:
        t0 = clock()
        plant.solve(tau)
        solve_ns.append(clock() - t0)
    for tau in torques[:2000]:
        plant.solve(tau)
        t0 = clock()
        plant.pose()
        pose_ns.append(clock() - t0)
    solve_med, solve_p99 = _percentiles(solve_ns)
    pose_med, pose_p99 = _percentiles(pose_ns)

    rows = {}
    for tau in (TESTBED_TORQUE, STALL_TORQUE):
        theta, force = plant.solve(tau)
        rows[tau] = (theta, force, plant.shaft_angle)
    frem_scene = scene.solve()
    frem_force = float(np.linalg.norm(frem_scene.contact_forces[0]))
    frem_theta, frem_plant_force = FremPlant(scene.chain).solve(TESTBED_TORQUE)

    lines = [
        "# Structural plant of the simulated rig (issue 12)",
        "",
        f"`benchmarks/bench_structure_plant.py`, {time.strftime('%Y-%m-%d %H:%M')}, "
        f"{cpu_name()}, Python {platform.python_version()}, NumPy {np.__version__}; one thread; "
        f"load average at start {load_before:.2f} (other jobs share the machine).",
        "",
        "Scene `load_cell_test`, its `structure:` block: design `paper_optimum`, "
        f"E = {spec.material.youngs_modulus / 1e6:g} MPa, nu = {spec.material.poisson_ratio}, "
        f"plane {spec.material.plane}; the load cell a frictionless plate, normal (0, -1), on "
        f"the front face's outer point at x = {spec.contact.x * 1e3:g} mm; angle control from "
        f"0 to {table.delta[-1]:g} rad (finray_sim.structure_table.TableSettings defaults).",
        "",
        f"![structure and table]({FIGURE.name})",
        "",
        "## Build (fast beam model) and cache",
        "",
        f"- stops: {table.stops} (delta every {table.delta[1] - table.delta[0]:g} rad), "
        f"{table.nodes.shape[1]} beam nodes each; torque at the last stop "
        f"{table.max_torque:.4f} N m (the rig's stall torque: {STALL_TORQUE} N m)",
        f"- fast-model load steps: {steps} (every stop a step)",
        f"- build time: {table.build_seconds:.1f} s (load_table into an empty cache: "
        f"{build_wall:.1f} s wall, the beam kernels from numba's on-disk cache)",
        f"- read from the cache: {read_wall * 1e3:.0f} ms (file {cache_bytes / 1e6:.2f} MB)",
    ]
    if args.fe:
        lines += fe_extrapolation(spec, table, steps)
    else:
        lines.append("- FE: not timed (--no-fe)")
    lines += [
        "",
        "## Look-up cost per sample (target <= 50 us)",
        "",
        "| call | median [us] | p99 [us] | calls |",
        "|---|---|---|---|",
        f"| StructurePlant.solve (per 1 kHz sample) | {solve_med:.2f} | {solve_p99:.2f} "
        f"| {len(solve_ns)} |",
        f"| StructurePlant.pose (camera, 60 Hz) | {pose_med:.2f} | {pose_p99:.2f} "
        f"| {len(pose_ns)} |",
        "",
        "A call of ~0.1 ms is preempted by the other jobs of a loaded machine (time slices of "
        "a few ms) more often than 1 % of the time, so the pose's p99 is the scheduler's.",
        "",
        "## Interpolation error (table vs direct fast-model solves off the stops)",
        "",
        *accuracy(spec, table, args.points),
        "",
        "## What the table shows",
        "",
        "Truth link angles (fit_frem.relative_angles of the 9 markers on the mid-line; theta_1 "
        "from finray_base x) [deg]; shaft angle = encoder; F = load cell (-Fy).",
        "",
        "| torque [N m] | shaft [deg] | F [N] | "
        + " | ".join(f"theta_{j}" for j in range(1, 9))
        + " |",
        "|---" * 11 + "|",
    ]
    for tau, (theta, force, shaft) in rows.items():
        lines.append(
            f"| {tau:g} (structure) | {np.degrees(shaft):.2f} | {force:.3f} | "
            + " | ".join(f"{np.degrees(t):+.2f}" for t in theta)
            + " |"
        )
    lines.append(
        f"| {TESTBED_TORQUE:g} (FREM, scene chain) | {np.degrees(frem_theta[0]):.2f} | "
        f"{frem_plant_force:.3f} | "
        + " | ".join(f"{np.degrees(t):+.2f}" for t in frem_theta)
        + " |"
    )
    for tau, (theta, _, _) in rows.items():
        distal = np.abs(theta[5:8])
        proximal = np.abs(theta[:5])
        lines.append("")
        lines.append(
            f"- at {tau:g} N m: distal joints 6-8 turn {np.degrees(theta[5]):+.1f}, "
            f"{np.degrees(theta[6]):+.1f}, {np.degrees(theta[7]):+.1f} deg (sum "
            f"{np.degrees(theta[5:8].sum()):+.1f} deg; mean |theta| distal "
            f"{np.degrees(distal.mean()):.1f} deg vs proximal 1-5 "
            f"{np.degrees(proximal.mean()):.1f} deg); the FREM keeps them at 0 (nothing loads "
            "them)"
        )
    f_struct = rows[TESTBED_TORQUE][1]
    lines += [
        "",
        f"- load-cell force at {TESTBED_TORQUE} N m: structure {f_struct:.2f} N; FREM "
        f"(`load_cell_test` solved) {frem_force:.2f} N, the rig's FREM plant "
        f"{frem_plant_force:.2f} N (paper: 5.5952 N measured).  The structure is clamped to "
        "the shaft, so the whole motor torque is the contact's moment (F = tau / x_contact, the "
        "contact node sliding inwards on the frictionless plate as the base turns); the FREM's "
        "joint-1 spring takes part of the torque to the ground.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    RESULTS.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
