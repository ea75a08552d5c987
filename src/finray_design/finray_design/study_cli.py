"""The design-study subcommands of ``finray-design``: ``sweep``, ``calibrate``, ``optimize`` and
``fit-frem``, registered on the main parser by :func:`register`.

Examples::

    finray-design sweep --paper                    # Figs. 10-13 on the fast model, LocalCluster
    finray-design sweep --paper --model fe --scheduler tcp://10.0.0.5:8786
    finray-design sweep --grid --fe-checks 3       # 1568 designs, 3 FE spot checks
    finray-design calibrate --sphere-slices        # E from the final design's 9.884 N
    finray-design optimize --box both              # NSGA-II, Pareto PNGs, FE-verified picks
    finray-design fit-frem                         # FREM scene YAML from the load-cell scene

Results go to ``--out`` (JSON, CSV, PNG, Markdown); solves are cached in ``--cache`` (default
``OUT/cache``), so a re-run or an interrupted sweep resumes.  docs/design_study.md.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from .geometry import Design, load_design
from .material import Material
from .paper import METRICS, PAPER_FINAL, PAPER_WINNERS, comparison_rows, markdown_table
from .plots import plot_sweep
from .runner import Job, ModelSpec, Outcome, run_jobs
from .scene import CircleScene
from .study import PARAMETER_LABELS, StudyError, grid_designs, paper_sweep_points, winner

__all__ = ["register", "run_sweep"]


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """Options every batch command shares: cluster, cache, model resolution, material."""
    parser.add_argument(
        "--model",
        choices=("beam", "fe"),
        default="beam",
        help="fast beam model (default) or the FE truth",
    )
    parser.add_argument(
        "--scheduler", default=None, help="address of a dask scheduler (default: a LocalCluster)"
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="LocalCluster worker processes (default: one per core)",
    )
    parser.add_argument("--out", type=Path, default=Path("design_study"), help="output directory")
    parser.add_argument("--cache", type=Path, default=None, help="result cache (default OUT/cache)")
    parser.add_argument(
        "--design", type=Path, default=None, help="base design YAML (default: the paper's optimum)"
    )
    parser.add_argument("--youngs-modulus", type=float, default=26.0e6, help="E [Pa]")
    parser.add_argument("--poisson-ratio", type=float, default=0.481, help="nu")
    parser.add_argument("--push", type=float, default=0.020, help="object displacement [m]")
    parser.add_argument("--mesh-size", type=float, default=0.5e-3, help="FE mesh size [m]")
    parser.add_argument(
        "--element-size",
        type=float,
        default=None,
        help="beam element size on the front wall [m] (default: the model's)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(sub: Any) -> None:
    """Add the study subcommands to ``finray-design``'s subparsers (each sets ``handler``)."""
    sweep = sub.add_parser("sweep", help="one-at-a-time sweeps (--paper) or the full grid (--grid)")
    which = sweep.add_mutually_exclusive_group(required=True)
    which.add_argument("--paper", action="store_true", help="the paper's one-at-a-time ranges")
    which.add_argument("--grid", action="store_true", help="the full 4x7x7x8 grid")
    add_run_options(sweep)
    sweep.add_argument(
        "--points",
        type=int,
        default=5,
        help="object displacements reported per design (--paper; default 5)",
    )
    sweep.add_argument(
        "--fe-checks", type=int, default=3, help="--grid: designs spot-checked with FE (default 3)"
    )
    sweep.set_defaults(handler=run_sweep)
    cal = sub.add_parser(
        "calibrate",
        help="fit E to the paper's final contact force 9.884 N "
        "and compare every other section III.A figure",
    )
    cal.add_argument("--out", type=Path, default=Path("design_study"), help="output directory")
    cal.add_argument(
        "--design", type=Path, default=None, help="design YAML (default: the paper's optimum)"
    )
    cal.add_argument(
        "--target",
        type=float,
        default=PAPER_FINAL["contact_force"],
        help="contact force to match at the full push [N] (default: 9.884)",
    )
    cal.add_argument("--push", type=float, default=0.020, help="object displacement [m]")
    cal.add_argument("--poisson-ratio", type=float, default=0.481, help="nu")
    cal.add_argument("--mesh-size", type=float, default=0.5e-3, help="FE verification mesh [m]")
    cal.add_argument("--no-fe", action="store_true", help="skip the FE verification")
    cal.add_argument(
        "--sphere-slices",
        action="store_true",
        help="also calibrate with the uncoupled-slice sphere correction",
    )
    cal.set_defaults(handler=run_calibrate)
    opt = sub.add_parser(
        "optimize",
        help="NSGA-II (pymoo) on the fast model in the paper's box "
        "and a wider box; best designs verified with FE",
    )
    add_run_options(opt)
    opt.add_argument("--pop-size", type=int, default=16, help="NSGA-II population")
    opt.add_argument("--generations", type=int, default=6, help="NSGA-II generations")
    opt.add_argument("--seed", type=int, default=1, help="random seed")
    opt.add_argument("--box", choices=("paper", "wide", "both"), default="both")
    opt.add_argument("--no-fe", action="store_true", help="skip the FE verification")
    opt.set_defaults(handler=run_optimize)
    fit = sub.add_parser(
        "fit-frem",
        help="a FREM scene (per-joint k_i) fitted to the structure's "
        "load-cell scene; FREM-vs-structure errors",
    )
    add_run_options(fit)
    fit.add_argument(
        "--base-angle",
        type=float,
        default=0.5,
        help="largest base angle of the load-cell scene [rad]",
    )
    fit.add_argument(
        "--points", type=int, default=6, help="base angles (every other one is held out of the fit)"
    )
    fit.add_argument(
        "--held-out",
        type=Path,
        nargs="*",
        default=None,
        help="held-out design YAMLs (default: three built-in ones)",
    )
    fit.add_argument(
        "--fitted-dir",
        type=Path,
        default=None,
        help="where to write load_cell_test_fitted{,_coupled}.yaml (the plate load-cell scene "
        "with the chain fitted from the structure; default OUT; the shipped files: "
        "src/finray_model/config/scenes)",
    )
    fit.add_argument(
        "--plate-only",
        action="store_true",
        help="only the plate load-cell scene files (skip the button study)",
    )
    fit.set_defaults(handler=run_fit_frem)


def model_spec(args: argparse.Namespace) -> ModelSpec:
    """The model settings the options ask for."""
    if args.model == "fe":
        return ModelSpec("fe", mesh_size=args.mesh_size)
    frame = None if args.element_size is None else 2.0 * args.element_size
    return ModelSpec("beam", element_size=args.element_size, frame_element_size=frame)


def base_setup(args: argparse.Namespace) -> tuple[Design, Material, CircleScene]:
    """Base design, material and circle scene of the options (bad values: DesignError)."""
    design = load_design(args.design) if args.design is not None else Design()
    material = Material(args.youngs_modulus, args.poisson_ratio)
    scene = CircleScene(contact_x=design.base_x + 0.5 * design.height, push=args.push)
    if args.workers is not None and args.workers < 1:
        raise StudyError(f"--workers must be >= 1, got {args.workers}")
    return design, material, scene


def _run(args: argparse.Namespace, jobs: Sequence[Job], desc: str) -> list[Outcome]:
    cache = args.cache if args.cache is not None else args.out / "cache"
    return run_jobs(
        jobs,
        cache,
        scheduler=args.scheduler,
        workers=args.workers,
        progress=not args.no_progress,
        desc=desc,
    )


def _flat_rows(outcomes: Sequence[Outcome]) -> list[dict[str, Any]]:
    rows = []
    for o in outcomes:
        base: dict[str, Any] = {
            "key": o.key[:16],
            "converged": o.converged,
            "message": o.result.get("message", ""),
        }
        if o.job.tag is not None:
            base["parameter"], base["value"] = o.job.tag
        base.update({k: o.job.design.to_mapping()[k] for k in PARAMETER_LABELS})
        points = o.result.get("points") or [None]
        for p in points:
            row = dict(base)
            if p is not None:
                row.update(
                    {
                        "object_displacement": p["load"],
                        **{m: p[m] for m in (*METRICS, "wrap_angle", "contact_length")},
                    }
                )
            rows.append(row)
    return rows


def write_results(outcomes: Sequence[Outcome], out: Path, stem: str) -> None:
    """``STEM.json`` (every job: spec, result) and ``STEM.csv`` (one row per load point)."""
    out.mkdir(parents=True, exist_ok=True)
    data = [{"key": o.key, "tag": o.job.tag, "spec": o.job.spec(), **o.result} for o in outcomes]
    (out / f"{stem}.json").write_text(json.dumps(data, indent=1))
    rows = _flat_rows(outcomes)
    fields: list[str] = []
    for row in rows:
        fields += [k for k in row if k not in fields]
    with (out / f"{stem}.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def _fmt(point: dict[str, Any] | None) -> list[str]:
    if point is None:
        return ["failed"] * len(METRICS)
    return [f"{float(point[m]) * f:.4g}" for m, (_, _, f) in METRICS.items()]


def paper_summary(
    outcomes: Sequence[Outcome], material: Material, model: str, seconds: float
) -> tuple[str, dict[str, int | None]]:
    """The Markdown summary of a ``--paper`` sweep, and each parameter's winning index."""
    lines = [
        f"# One-at-a-time sweeps ({model} model, E = {material.youngs_modulus / 1e6:g} MPa)",
        "",
        "Winner rule: the largest contact force with max von Mises below the yield stress "
        f"({material.yield_stress / 1e6:g} MPa). Tip X = finray_base y (+ towards the "
        "object), tip Y = x; the paper's X/Y are magnitudes. Metrics at the full push.",
        f"Wall time {seconds:.1f} s for {len(outcomes)} designs "
        f"({sum(not o.cached for o in outcomes)} computed, "
        f"{sum(o.cached for o in outcomes)} from the cache).",
        "",
    ]
    header = ["value", *[f"{t} [{u}]" for t, u, _ in METRICS.values()], "wrap [rad]", ""]
    winners: dict[str, int | None] = {}
    for parameter, (label, unit, factor) in PARAMETER_LABELS.items():
        group = [o for o in outcomes if o.job.tag is not None and o.job.tag[0] == parameter]
        if not group:
            continue
        finals = [o.final if o.converged else None for o in group]
        best = winner([o.job.tag[1] for o in group if o.job.tag], finals, material.yield_stress)
        winners[parameter] = best
        paper_value, paper_figs = PAPER_WINNERS[parameter]
        rows = []
        for i, (o, fin) in enumerate(zip(group, finals, strict=True)):
            assert o.job.tag is not None
            mark = []
            if i == best:
                mark.append("**ours**")
            if abs(o.job.tag[1] - paper_value) < 1e-12:
                mark.append("paper's")
            wrap = f"{fin['wrap_angle']:.3f}" if fin is not None else "-"
            rows.append(
                [
                    f"{o.job.tag[1] * factor:g} {unit}",
                    *_fmt(fin),
                    wrap,
                    " ".join(mark) or ("" if fin is not None else o.result["message"]),
                ]
            )
        lines += [f"## {label}", "", markdown_table(header, rows), ""]
        ours_at_paper = next(
            (
                f
                for o, f in zip(group, finals, strict=True)
                if o.job.tag is not None and abs(o.job.tag[1] - paper_value) < 1e-12
            ),
            None,
        )
        if paper_figs:
            lines += [
                f"The paper's winner {paper_value * factor:g} {unit}: its figures beside "
                "ours at that value",
                "",
                markdown_table(
                    ["case", "metric", "paper", "ours", "error %"],
                    comparison_rows(f"{paper_value * factor:g} {unit}", ours_at_paper, paper_figs),
                ),
                "",
            ]
        else:
            lines += [f"The paper's winner {paper_value * factor:g} {unit} (no figures given).", ""]
    final = next(
        (
            o
            for o in outcomes
            if o.job.tag is not None
            and o.job.tag[0] == "rib_thickness"
            and abs(o.job.tag[1] - 0.001) < 1e-12
            and o.job.design == Design()
        ),
        None,
    )
    if final is not None:
        lines += [
            "## The paper's final design (L 30, S 10, beta -15, t 1)",
            "",
            markdown_table(
                ["case", "metric", "paper", "ours", "error %"],
                comparison_rows("final", final.final if final.converged else None, PAPER_FINAL),
            ),
            "",
        ]
    failed = [o for o in outcomes if not o.converged]
    if failed:
        lines += ["## Failed designs", ""]
        lines += [f"- {o.job.tag}: {o.result['message']}" for o in failed]
    return "\n".join(lines) + "\n", winners


def _paper_sweep(args: argparse.Namespace) -> int:
    design, material, scene = base_setup(args)
    if args.points < 1:
        raise StudyError(f"--points must be >= 1, got {args.points}")
    loads = tuple((i + 1) / args.points for i in range(args.points))
    model = model_spec(args)
    points = paper_sweep_points(design)
    jobs = [
        Job(p.design, material, scene, model, loads, tag=(p.parameter, p.value)) for p in points
    ]
    started = time.perf_counter()
    outcomes = _run(args, jobs, "sweep --paper")
    seconds = time.perf_counter() - started
    write_results(outcomes, args.out, "sweep_paper")
    for parameter in PARAMETER_LABELS:
        group = [o for o in outcomes if o.job.tag is not None and o.job.tag[0] == parameter]
        plot_sweep(
            parameter,
            [o.job.tag[1] for o in group if o.job.tag],
            [o.result["points"] if o.converged else None for o in group],
            args.out / f"sweep_{parameter}.png",
            model.name,
        )
    summary, _ = paper_summary(outcomes, material, model.name, seconds)
    (args.out / "sweep_paper.md").write_text(summary)
    failed = sum(not o.converged for o in outcomes)
    print(
        f"wrote {args.out}/sweep_paper.{{json,csv,md}} and 4 PNGs; {len(outcomes)} designs, "
        f"{failed} failed, {seconds:.1f} s",
        file=sys.stderr,
    )
    return 0


def _pick_checks(outcomes: Sequence[Outcome], n: int) -> list[Outcome]:
    done = sorted((o for o in outcomes if o.converged), key=lambda o: o.final["contact_force"])
    if n <= 0 or not done:
        return []
    idx = sorted({round(i * (len(done) - 1) / max(n - 1, 1)) for i in range(n)})
    return [done[i] for i in idx]


def _grid_sweep(args: argparse.Namespace) -> int:
    design, material, scene = base_setup(args)
    model = model_spec(args)
    jobs = [Job(d, material, scene, model) for d in grid_designs(design)]
    started = time.perf_counter()
    outcomes = _run(args, jobs, "sweep --grid")
    seconds = time.perf_counter() - started
    write_results(outcomes, args.out, "sweep_grid")
    computed = [o for o in outcomes if not o.cached and o.converged]
    per_design = (sum(o.result["seconds"] for o in computed) / len(computed)) if computed else 0.0
    lines = [
        f"# Full grid ({len(outcomes)} designs, {model.name} model)",
        "",
        f"Wall time {seconds:.1f} s ({sum(not o.cached for o in outcomes)} computed); mean "
        f"solve time per computed design {per_design:.2f} s (one worker); "
        f"{sum(not o.converged for o in outcomes)} failed.",
        "",
    ]
    checks = _pick_checks(outcomes, args.fe_checks) if model.name == "beam" else []
    if checks:
        fe_model = ModelSpec("fe", mesh_size=args.mesh_size)
        fe_jobs = [replace(o.job, model=fe_model) for o in checks]
        fe_out = _run(args, fe_jobs, "FE spot checks")
        rows = []
        for beam_o, fe_o in zip(checks, fe_out, strict=True):
            d = beam_o.job.design
            name = (
                f"L {d.out_of_plane_width * 1e3:g}, S {d.rib_spacing * 1e3:g}, "
                f"beta {d.rib_angle_deg:g}, t {d.rib_thickness * 1e3:g}"
            )
            if not fe_o.converged:
                rows.append([name, "FE failed: " + fe_o.result["message"], "", "", ""])
                continue
            b, f = beam_o.final, fe_o.final
            df = 100 * (b["contact_force"] - f["contact_force"]) / f["contact_force"]
            dtip = 1e3 * ((b["tip_x"] - f["tip_x"]) ** 2 + (b["tip_y"] - f["tip_y"]) ** 2) ** 0.5
            rows.append(
                [
                    name,
                    f"{f['contact_force']:.4g}",
                    f"{b['contact_force']:.4g}",
                    f"{df:+.2f}",
                    f"{dtip:.3f}",
                ]
            )
        lines += [
            f"## FE spot checks (mesh {args.mesh_size * 1e3:g} mm)",
            "",
            markdown_table(
                [
                    "design [mm, deg]",
                    "FE force [N]",
                    "beam force [N]",
                    "force error %",
                    "tip distance [mm]",
                ],
                rows,
            ),
            "",
        ]
    best = max(
        (o for o in outcomes if o.converged and o.final["max_von_mises"] < material.yield_stress),
        key=lambda o: o.final["contact_force"],
        default=None,
    )
    if best is not None:
        lines += [
            "Largest contact force below yield: "
            + ", ".join(
                f"{k} = {v:g}"
                for k, v in best.job.design.to_mapping().items()
                if k in PARAMETER_LABELS
            )
            + f" -> {best.final['contact_force']:.4g} N, "
            f"{best.final['max_von_mises'] / 1e6:.3g} MPa",
            "",
        ]
    (args.out / "sweep_grid.md").write_text("\n".join(lines))
    print(
        f"wrote {args.out}/sweep_grid.{{json,csv,md}}; {len(outcomes)} designs, {seconds:.1f} s",
        file=sys.stderr,
    )
    return 0


def run_sweep(args: argparse.Namespace) -> int:
    """``finray-design sweep``."""
    return _paper_sweep(args) if args.paper else _grid_sweep(args)


def run_calibrate(args: argparse.Namespace) -> int:
    """``finray-design calibrate``: E from one paper figure, the rest compared."""
    from .calibrate import (
        beam_force_function,
        calibrate_modulus,
        sphere_slices_force,
    )

    design = load_design(args.design) if args.design is not None else Design()
    if not args.target > 0.0:
        raise StudyError(f"--target must be positive, got {args.target}")
    material = Material(26.0e6, args.poisson_ratio)
    scene = CircleScene(contact_x=design.base_x + 0.5 * design.height, push=args.push)
    started = time.perf_counter()
    print("calibrate: brentq on the beam model ...", file=sys.stderr)
    cal = calibrate_modulus(beam_force_function(design, material, scene), args.target)
    fitted = replace(material, youngs_modulus=cal.youngs_modulus)
    from .beam import solve_beam

    beam = solve_beam(design, fitted, scene)
    if not beam.converged or beam.metrics is None:
        raise StudyError(f"calibrate: the re-solve at the fitted E failed ({beam.message})")
    from .runner import metrics_point

    ours = {"beam": metrics_point(beam.metrics, args.push)}
    fe_line = "FE verification skipped (--no-fe)."
    if not args.no_fe:
        print(f"calibrate: FE verification at h = {args.mesh_size * 1e3:g} mm ...", file=sys.stderr)
        from .fe_ngsolve import solve_fe

        fe = solve_fe(design, fitted, scene, mesh_size=args.mesh_size)
        if fe.converged and fe.metrics is not None:
            ours["fe"] = metrics_point(fe.metrics, args.push)
            err = 100 * (fe.metrics.contact_force_magnitude / args.target - 1)
            fe_line = (
                f"FE (NGSolve, h = {args.mesh_size * 1e3:g} mm) at the fitted E: contact "
                f"force {fe.metrics.contact_force_magnitude:.4g} N ({err:+.2f} % of the "
                f"target), solve {fe.solve_seconds:.0f} s."
            )
        else:
            fe_line = f"FE verification did not converge: {fe.message}"
    lines = [
        "# Calibration of E and the paper's section III.A figures",
        "",
        f"Fitted figure: the final design's max contact force {args.target:g} N at the "
        f"{args.push * 1e3:g} mm push (section III.A). Fast model, plane strain, "
        f"nu = {args.poisson_ratio}.",
        "",
        f"- **E = {cal.youngs_modulus / 1e6:.4g} MPa** (brentq on log E in 24-247 MPa, "
        f"{cal.evaluations} beam solves, converged: {cal.converged}); the beam model "
        f"re-solved at it gives {beam.metrics.contact_force_magnitude:.6g} N.",
        f"- {fe_line}",
        "",
    ]
    header = ["case", "metric", "paper", "ours", "error %"]
    for model_name, point in ours.items():
        rows = comparison_rows("final design", point, PAPER_FINAL)
        for parameter, (value, figs) in PAPER_WINNERS.items():
            label, unit, factor = PARAMETER_LABELS[parameter]
            if figs:
                rows += comparison_rows(f"{label} winner {value * factor:g} {unit}", point, figs)
        lines += [
            f"## Every other figure, {model_name} model at the fitted E",
            "",
            markdown_table(header, rows),
            "",
        ]
    lines += [
        "The four sweep winners (L 30 mm, S 10 mm, beta -15 deg, t 1 mm) are all the "
        "paper's final design when each sweep varies one parameter around the optimum, so "
        "ours is one design; the paper's own figures for them differ (3.45-9.884 N), so "
        "its sweeps were not all run around its optimum (their bases are not stated).",
        "",
    ]
    if args.sphere_slices:

        def slices_force(youngs_modulus: float) -> float:
            def force_at(push: float, radius: float) -> float:
                return beam_force_function(
                    design, material, replace(scene, push=push, radius=radius)
                )(youngs_modulus)

            return sphere_slices_force(force_at, args.push, scene.radius, design.out_of_plane_width)

        print("calibrate: sphere-slice correction ...", file=sys.stderr)
        f3d = slices_force(cal.youngs_modulus)
        cal3 = calibrate_modulus(slices_force, args.target)
        lines += [
            "## With the uncoupled-slice sphere correction",
            "",
            f"At the 2D-fitted E the slice-averaged sphere force is {f3d:.4g} N "
            f"({100 * (f3d / args.target - 1):+.1f} %); fitted with the correction, "
            f"**E = {cal3.youngs_modulus / 1e6:.4g} MPa** ({cal3.evaluations} "
            "evaluations). Displacement figures are unchanged by E.",
            "",
        ]
    lines.append(f"Wall time {time.perf_counter() - started:.0f} s.")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "calibrate.md").write_text("\n".join(lines) + "\n")
    (args.out / "calibrate.json").write_text(
        json.dumps(
            {
                "youngs_modulus": cal.youngs_modulus,
                "target": args.target,
                "achieved": cal.achieved,
                "evaluations": cal.evaluations,
                "converged": cal.converged,
                "metrics": ours,
            },
            indent=1,
        )
    )
    print(
        f"E = {cal.youngs_modulus / 1e6:.4g} MPa; wrote {args.out}/calibrate.{{md,json}}",
        file=sys.stderr,
    )
    return 0


def _design_text(d: Design) -> str:
    return (
        f"L {d.out_of_plane_width * 1e3:.1f} mm, S {d.rib_spacing * 1e3:.1f} mm, "
        f"beta {d.rib_angle_deg:+.1f} deg, t {d.rib_thickness * 1e3:.2f} mm"
    )


def run_optimize(args: argparse.Namespace) -> int:
    """``finray-design optimize``: NSGA-II through the runner, FE-verified best designs."""
    from .optimize import OBJECTIVES, PAPER_BOX, WIDE_BOX, compromise_index, nsga2
    from .plots import plot_pareto
    from .runner import open_client

    design, material, scene = base_setup(args)
    model = model_spec(args)
    if model.name != "beam":
        raise StudyError("optimize: runs on the fast model (--model beam); FE verifies")
    if args.pop_size < 4 or args.generations < 1:
        raise StudyError("optimize: need --pop-size >= 4 and --generations >= 1")
    cache = args.cache if args.cache is not None else args.out / "cache"
    boxes = {"paper": PAPER_BOX, "wide": WIDE_BOX}
    chosen = list(boxes) if args.box == "both" else [args.box]
    started = time.perf_counter()
    client = open_client(args.scheduler, args.workers)
    lines = [
        f"# NSGA-II on the fast model (E = {material.youngs_modulus / 1e6:g} MPa)",
        "",
        "Objectives: contact force up, max von Mises down, wrap angle up (tip adaptation: "
        "the angle the contact zone subtends at the object's centre); constraints: "
        f"converged, stress below {material.yield_stress / 1e6:g} MPa. Population "
        f"{args.pop_size}, {args.generations} generations per box, seed {args.seed}.",
        "",
    ]
    try:

        def evaluate(designs: Sequence[Design]) -> list[dict[str, Any] | None]:
            jobs = [Job(d, material, scene, model) for d in designs]
            outs = run_jobs(
                jobs, cache, client=client, progress=not args.no_progress, desc="NSGA-II batch"
            )
            return [o.final if o.converged else None for o in outs]

        reference = run_jobs(
            [Job(design, material, scene, model)], cache, client=client, progress=False
        )[0]
        fe_model = ModelSpec("fe", mesh_size=args.mesh_size)
        for name in chosen:
            box = boxes[name]
            result = nsga2(
                evaluate,
                box,
                base=design,
                pop_size=args.pop_size,
                generations=args.generations,
                stress_limit=material.yield_stress,
                seed=args.seed,
            )
            best_force = 0
            best_mid = compromise_index(result.objectives)
            picks = {"max contact force": best_force, "compromise": best_mid}
            highlight = [result.objectives[i] for i in picks.values()]
            ref_obj = (
                [
                    -reference.final["contact_force"],
                    reference.final["max_von_mises"] * 1e-6,
                    -reference.final["wrap_angle"],
                ]
                if reference.converged
                else []
            )
            plot_pareto(
                [list(o) for o in result.objectives],
                OBJECTIVES,
                [*map(list, highlight), *([ref_obj] if ref_obj else [])],
                args.out / f"pareto_{name}.png",
                title=f"NSGA-II Pareto set, {name} box (stars: picks and the paper's "
                "optimum, last)",
            )
            fe_outs: dict[str, Outcome] = {}
            if not args.no_fe:
                fe_jobs = [
                    Job(result.designs[i], material, scene, fe_model) for i in picks.values()
                ] + [Job(design, material, scene, fe_model)]
                outs = run_jobs(
                    fe_jobs,
                    cache,
                    client=client,
                    progress=not args.no_progress,
                    desc="FE verification",
                )
                fe_outs = dict(zip([*picks, "paper optimum"], outs, strict=True))
            bounds = ", ".join(f"{k} {lo:g}..{hi:g}" for k, (lo, hi) in box.items())
            lines += [
                f"## {name} box ({bounds})",
                "",
                f"{len(result.evaluated)} designs evaluated, {len(result.designs)} on the "
                f"feasible Pareto front. Plot: pareto_{name}.png.",
                "",
            ]
            rows = []
            entries = [(k, result.designs[i], result.metrics[i]) for k, i in picks.items()]
            if reference.converged:
                entries.append(("paper optimum", design, reference.final))
            for label, d, m in entries:
                fe = fe_outs.get(label)
                fe_text = (
                    "-"
                    if fe is None
                    else f"{fe.final['contact_force']:.4g} N / "
                    f"{fe.final['max_von_mises'] / 1e6:.3g} MPa / "
                    f"{fe.final['wrap_angle']:.3f}"
                    if fe.converged
                    else "FE failed: " + fe.result["message"]
                )
                rows.append(
                    [
                        label,
                        _design_text(d),
                        f"{m['contact_force']:.4g}",
                        f"{m['max_von_mises'] / 1e6:.3g}",
                        f"{m['wrap_angle']:.3f}",
                        fe_text,
                    ]
                )
            lines += [
                markdown_table(
                    [
                        "pick",
                        "design",
                        "beam force [N]",
                        "beam stress [MPa]",
                        "beam wrap [rad]",
                        "FE force / stress / wrap",
                    ],
                    rows,
                ),
                "",
            ]
            (args.out / f"pareto_{name}.json").write_text(
                json.dumps(
                    [
                        {"design": d.to_mapping(), "metrics": m}
                        for d, m in zip(result.designs, result.metrics, strict=True)
                    ],
                    indent=1,
                )
            )
    finally:
        cluster = getattr(client, "cluster", None)
        client.close()
        if cluster is not None:
            cluster.close()
    lines.append(f"Wall time {time.perf_counter() - started:.0f} s.")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "optimize.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}/optimize.md and pareto_*.png", file=sys.stderr)
    return 0


HELD_OUT = (
    Design(rib_angle_deg=10.0, rib_spacing=0.014),
    Design(rib_thickness=0.0014),
    Design(rib_angle_deg=-5.0, rib_thickness=0.0008, rib_spacing=0.008),
)


#: Base angles of the plate comparison [rad] (tau 0.10 .. 0.59 N m: the rig's torques up to
#: the stall torque 0.6 N m); the diagonal fit uses every other one (0.2, 0.4, ...).
PLATE_ANGLES = tuple(round(0.1 * i, 3) for i in range(1, 13))
#: Tomato pushes of the held-out check [m].
TOMATO_PUSHES = tuple(round(0.0025 * i, 5) for i in range(1, 9))


def write_fitted_scenes(
    design: Design,
    material: Material,
    out: Path,
    *,
    report: Path | None = None,
    element_size: float | None = None,
    command: str,
    design_name: str,
    plate_angles: Sequence[float] = PLATE_ANGLES,
    tomato_pushes: Sequence[float] = TOMATO_PUSHES,
    max_nfev: int = 300,
) -> tuple[Path, Path]:
    """Write ``load_cell_test_fitted.yaml`` (diagonal k: every fidelity and the estimator take
    it) and ``load_cell_test_fitted_coupled.yaml`` (coupled K: quasi-static only, the more
    accurate) into ``out``; with ``report``, the FREM-vs-structure tables
    (``frem_coupled.md``, ``.json``) and plot (``frem_coupled.png``) there
    (docs/frem_coupled.md)."""
    import numpy as np
    import yaml

    from finray_model.frem.chain import PAPER_LENGTHS, Chain
    from finray_model.frem.scene import SCENE_DIR

    from . import condense as cd
    from .plots import plot_frem_fits

    base = yaml.safe_load((SCENE_DIR / "load_cell_test.yaml").read_text())
    states = cd.plate_states(design, material, plate_angles, element_size=element_size)
    fits = cd.fitted_scenes(
        design, material, base, states[1::2], element_size=element_size, max_nfev=max_nfev
    )
    cond = fits.condensation
    header = (
        f"# Generated by `{command}`\n# (finray_design.condense.fitted_scenes): the "
        f"load_cell_test scene with the chain fitted from the\n# structure -- design "
        f"{design_name}, fast beam model, E = {material.youngs_modulus:g} Pa, nu = "
        f"{material.poisson_ratio:g}, element size {element_size or 'default'}.\n"
        "# Lengths: Table III proportions scaled to the structure's mid-line (the markers).\n"
        "# Joint 1 is a free hinge: the rig's hub turns freely under the motor torque, which the\n"
        "# plate alone balances (docs/frem_coupled.md).  Damping: the paper's (not fitted).\n"
    )
    out.mkdir(parents=True, exist_ok=True)
    diag_path = out / "load_cell_test_fitted.yaml"
    coupled_path = out / "load_cell_test_fitted_coupled.yaml"
    diag_path.write_text(
        header + "# Diagonal k: least squares on the plate states at base angles "
        f"{', '.join(f'{s.base_angle:g}' for s in states[1::2])} rad\n# (coupled K: "
        "load_cell_test_fitted_coupled.yaml).\n" + yaml.safe_dump(fits.diagonal, sort_keys=False)
    )
    coupled_path.write_text(
        header + f"# Coupled K: linear condensation of {cond.angles.shape[1]} load cases "
        f"(unsymmetric part {100 * cond.asymmetry:.0f} %,\n# joint-angle misfit of the "
        f"symmetric K {100 * cond.residual:.1f} %{', projected to SPD' if cond.projected else ''})"
        ", seen from the free hub.\n# Quasi-static solver only (frem.statics).\n"
        + yaml.safe_dump(fits.coupled, sort_keys=False, default_flow_style=None)
    )
    print(f"wrote {diag_path} and {coupled_path}", file=sys.stderr)
    if report is None:
        return diag_path, coupled_path
    lengths = cond.lengths
    kw, b = cd.free_hub(cond.stiffness)
    k_diag = fits.diagonal_stiffness
    plate = cd.plate_errors(
        {
            "FREM paper (Table V)": (PAPER_LENGTHS, Chain.paper().stiffness, None),
            "FREM diagonal fitted": (lengths, np.concatenate([[0.0], k_diag[1:]]), None),
            "FREM coupled fitted": (lengths, kw, b),
        },
        states,
    )
    tomato_scene = CircleScene()
    tomato = cd.tomato_states(design, material, tomato_pushes, element_size=element_size)
    radius = cd.sphere_radius(design, material, tomato_scene)
    tom = cd.tomato_errors(
        {
            "FREM paper (Table V)": (PAPER_LENGTHS, Chain.paper().stiffness),
            "FREM diagonal fitted": (lengths, k_diag),
            "FREM coupled fitted": (lengths, cond.stiffness),
        },
        tomato,
        radius,
    )
    every = np.logical_and.reduce([e.converged for e in tom])
    tom_common = [cd.model_error(e.model, e.theta, e.force, every, tomato) for e in tom]
    report.mkdir(parents=True, exist_ok=True)

    def panel(title: str, label: str, loads: Any, sts: Sequence[Any], errors: Any) -> Any:
        forces = [float(np.linalg.norm(s.force)) for s in sts]
        return (title, label, loads, [s.theta for s in sts], forces, errors)

    png = plot_frem_fits(
        [
            panel(
                "load cell (plate)", "motor torque [N m]", [s.torque for s in states], states, plate
            ),
            panel("tomato (held out)", "push [mm]", [1e3 * s.load for s in tomato], tomato, tom),
        ],
        report / "frem_coupled.png",
    )
    n = len(lengths)
    joints = [f"theta_{j + 1}" for j in range(n)]

    def state_rows(sts: Sequence[Any], label: str) -> list[list[str]]:
        return [
            [f"{s.load:.4g}", f"{s.torque:.3f}", f"{np.linalg.norm(s.force):.2f}"]
            + [f"{1e3 * t:.0f}" for t in s.theta]
            for s in sts
        ]

    def error_rows(errors: Sequence[Any]) -> list[list[str]]:
        return [
            [e.model, f"{int(e.converged.sum())}/{e.converged.size}"]
            + [f"{100 * a:.1f}" for a in e.angle_rms]
            + [f"{100 * e.angle_total:.1f}", f"{100 * e.force_rms:.1f}"]
            for e in errors
        ]

    def error_json(e: Any) -> dict[str, Any]:
        return {
            "model": e.model,
            "angle_rms": e.angle_rms.tolist(),
            "angle_total": e.angle_total,
            "force_rms": e.force_rms,
            "converged": e.converged.tolist(),
        }

    err_header = ["model", "converged", *[f"{j} %" for j in joints], "all %", "force %"]
    lines = [
        "# FREM vs the structure: load-cell plate and tomato (finray-design fit-frem)",
        "",
        f"Design {design_name}, fast beam model, E = {material.youngs_modulus / 1e6:g} MPa. "
        "Angles: the markers' relative link angles (ISSUE12.md), mrad. Errors: RMS over the "
        "states (converged ones) relative to the structure's largest |theta| / force in the "
        "scene.",
        "",
        "## Structure on the plate (world frame; load = base angle [rad])",
        "",
        markdown_table(["delta", "tau [N m]", "F [N]", *joints], state_rows(states, "delta")),
        "",
        "## Structure and the tomato (clamped base; load = push [m])",
        "",
        markdown_table(["push", "tau", "F [N]", *joints], state_rows(tomato, "push")),
        "",
        "## Plate: FREM errors (torque-driven, the structure's tau(delta))",
        "",
        markdown_table(err_header, error_rows(plate)),
        "",
        "## Tomato: FREM errors (held out: no tomato state was used in any fit)",
        "",
        markdown_table(err_header, error_rows(tom)),
        "",
        "Over the tomato states where every FREM converged (the same states for all):",
        "",
        markdown_table(err_header, error_rows(tom_common)),
        "",
        f"Condensation: {cond.angles.shape[1]} load cases of {0.02:g} N normal to the front "
        f"face at the link middles; unsymmetric part of the exact K "
        f"{100 * cond.asymmetry:.1f} %; joint-angle misfit of the symmetric K "
        f"{100 * cond.residual:.1f} %; projected to SPD: {cond.projected}. Eigenvalues of K "
        f"[N m/rad]: {', '.join(f'{w:.3g}' for w in np.linalg.eigvalsh(cond.stiffness))}. "
        f"Motor vector b: {', '.join(f'{v:.3f}' for v in b)}. Diagonal fit k [N m/rad] "
        f"(k_1 from the condensation, unused under the free hub): "
        f"{', '.join(f'{v:.3g}' for v in k_diag)}.",
        "",
        f"![FREM vs structure]({png.name})",
        "",
    ]
    (report / "frem_coupled.md").write_text("\n".join(lines) + "\n")
    (report / "frem_coupled.json").write_text(
        json.dumps(
            {
                "stiffness_clamped": cond.stiffness.tolist(),
                "stiffness_raw": cond.raw.tolist(),
                "asymmetry": cond.asymmetry,
                "residual": cond.residual,
                "projected": cond.projected,
                "motor_vector": b.tolist(),
                "diagonal": k_diag.tolist(),
                "lengths": lengths.tolist(),
                "plate": [error_json(e) for e in plate],
                "tomato": [error_json(e) for e in tom],
                "tomato_common": [error_json(e) for e in tom_common],
            },
            indent=1,
        )
    )
    print(f"wrote {report}/frem_coupled.{{md,json,png}}", file=sys.stderr)
    return diag_path, coupled_path


def run_fit_frem(args: argparse.Namespace) -> int:
    """``finray-design fit-frem``: per-joint FREM stiffnesses from the load-cell scene."""
    import numpy as np
    import yaml

    from .fit_frem import (
        compare,
        fit_stiffness,
        refine_stiffness,
        scene_mapping,
        structure_chain,
    )
    from .scene import LoadCellScene

    design, material, _ = base_setup(args)
    if not args.base_angle > 0.0 or args.points < 3:
        raise StudyError("fit-frem: need --base-angle > 0 and --points >= 3")
    if args.model != "beam":
        raise StudyError("fit-frem: the deformed shapes come from the beam model (--model beam)")
    write_fitted_scenes(
        design,
        material,
        args.fitted_dir if args.fitted_dir is not None else args.out,
        report=args.out,
        element_size=args.element_size,
        command=(
            f"finray-design fit-frem --plate-only --youngs-modulus {material.youngs_modulus:g}"
            + (f" --design {args.design}" if args.design is not None else "")
            + (f" --element-size {args.element_size:g}" if args.element_size is not None else "")
            + " --fitted-dir src/finray_model/config/scenes --out docs/design_study"
        ),
        design_name=Path(args.design).stem if args.design is not None else "paper_optimum",
    )
    if args.plate_only:
        return 0
    held = [load_design(p) for p in args.held_out] if args.held_out is not None else list(HELD_OUT)
    scene = LoadCellScene(control="angle", base_angle=args.base_angle)
    loads = (1e-3, *((i + 1) / args.points for i in range(args.points)))
    designs = [design, *held]
    jobs = [Job(d, material, scene, model_spec(args), loads, shapes=True) for d in designs]
    outcomes = _run(args, jobs, "fit-frem structure")
    header = [
        "design",
        "k_1..k_N [N m/rad] (* not identifiable)",
        "F-delta RMS (fit / held-out)",
        "angle RMS (fit / held-out)",
        "max F [N]",
    ]
    rows, report = [], []
    for i, (d, o) in enumerate(zip(designs, outcomes, strict=True)):
        name = "paper optimum" if i == 0 else f"held-out {i}"
        if not o.converged:
            rows.append([name, "structure failed: " + o.result["message"], "", "", ""])
            continue
        centre = scene.button_centre(d)
        chain = structure_chain(o.result["points"][0], o.result["points"][1:], centre)
        train = chain.points[1::2]
        test = chain.points[0::2]
        fit = fit_stiffness(train)
        fit = replace(fit, stiffness=refine_stiffness(chain, fit, train))
        c_train, c_test = compare(chain, fit.stiffness, train), compare(chain, fit.stiffness, test)
        ks = " ".join(
            f"{k:.3g}{'' if ok else '*'}"
            for k, ok in zip(fit.stiffness, fit.identified, strict=True)
        )
        rows.append(
            [
                f"{name}: {_design_text(d)}",
                ks,
                f"{100 * c_train.force_rms:.1f} % / {100 * c_test.force_rms:.1f} %",
                f"{100 * c_train.angle_rms:.1f} % / {100 * c_test.angle_rms:.1f} %",
                f"{c_train.force_structure.max():.3g}",
            ]
        )
        report.append(
            {
                "design": d.to_mapping(),
                "stiffness": fit.stiffness.tolist(),
                "identified": fit.identified.tolist(),
                "lengths": chain.lengths.tolist(),
                "radius": chain.radius,
                "held_out": {
                    "deltas": c_test.deltas.tolist(),
                    "force_structure": c_test.force_structure.tolist(),
                    "force_frem": c_test.force_frem.tolist(),
                    "angles_structure": c_test.angles_structure.tolist(),
                    "angles_frem": c_test.angles_frem.tolist(),
                },
            }
        )
        if i == 0:
            mapping = scene_mapping(
                "structure_load_cell",
                chain,
                fit.stiffness,
                args.base_angle,
                centre,
                description=(
                    f"FREM fitted by finray-design fit-frem to the fast structural "
                    f"model of the paper's optimum (E {material.youngs_modulus / 1e6:g} "
                    f"MPa), load-cell button seen from the base at base angle "
                    f"{args.base_angle} rad"
                ),
            )
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "frem_structure_load_cell.yaml").write_text(
                "# Base frame of the finger (the motor angle is the load, docs/design_study.md)"
                "\n" + yaml.safe_dump(mapping, sort_keys=False)
            )
            angles_t = np.abs(c_test.angles_structure).max(axis=0)
            distal = ", ".join(
                f"theta_{j + 1} {1e3 * a:.1f} mrad"
                for j, a in enumerate(angles_t)
                if not fit.identified[j]
            )
    lines = [
        "# FREM chain fitted to the structure's load-cell scene",
        "",
        f"Fast model, E = {material.youngs_modulus / 1e6:g} MPa, base angle up to "
        f"{args.base_angle} rad in {args.points} steps; fitted on every other base angle, "
        "the others held out. RMS errors relative to the structure's largest force / "
        "joint angle.",
        "",
        markdown_table(header, rows),
        "",
    ]
    if report:
        lines += [
            f"Distal joints of the paper optimum (no moment from the contact, so a chain "
            f"keeps them straight) bend in the structure by up to: {distal}.",
            "",
        ]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fit_frem.md").write_text("\n".join(lines) + "\n")
    (args.out / "fit_frem.json").write_text(json.dumps(report, indent=1))
    print(
        f"wrote {args.out}/fit_frem.{{md,json}} and frem_structure_load_cell.yaml", file=sys.stderr
    )
    return 0
