#!/usr/bin/env python3
"""Warm N = 8 static solves: the paper's diagonal chain against the coupled joint stiffness.

The 1 kHz path of the model node: ``StaticProblem.solve(tau, warm_start=previous)`` with the motor
torque stepping along a slow ramp (each call starts from the previous equilibrium), for

- ``load_cell_test`` (paper chain, Table V, diagonal K),
- ``load_cell_test_fitted`` (diagonal k fitted from the structure, free hub),
- ``load_cell_test_fitted_coupled`` (coupled K + motor vector, docs/frem_coupled.md),
- the paper chain with its diag(k) given as a dense ``stiffness_matrix`` (the dense kernel
  path on the same numbers: the cost of the coupling alone).

Median and p99 of the wall time per solve over ``--samples`` calls (after a warm-up), cold
solve (from the straight finger) for reference.  One thread.  Writes
benchmarks/results/statics_coupled.md.  Usage: python benchmarks/bench_statics_coupled.py
[--samples 20000]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "finray_model"))

import numpy as np  # noqa: E402
from _machine import cpu_name  # noqa: E402

from finray_model.frem.chain import Chain  # noqa: E402
from finray_model.frem.loads import MotorTorque  # noqa: E402
from finray_model.frem.scene import SCENE_DIR, load_scene  # noqa: E402
from finray_model.frem.statics import StaticProblem  # noqa: E402


def problems() -> list[tuple[str, StaticProblem]]:
    """(label, problem) of the benchmarked scenes."""
    out = []
    for name in ("load_cell_test", "load_cell_test_fitted", "load_cell_test_fitted_coupled"):
        scene = load_scene(SCENE_DIR / f"{name}.yaml")
        label = f"{name} ({'coupled K' if scene.chain.coupled else 'diagonal K'})"
        out.append((label, scene.problem()))
    base = load_scene(SCENE_DIR / "load_cell_test.yaml")
    dense = Chain(
        base.chain.lengths,
        damping=base.chain.damping,
        stiffness_matrix=np.diag(base.chain.stiffness),
    )
    out.append(
        (
            "load_cell_test, diag(k) as a dense stiffness_matrix",
            StaticProblem(dense, [MotorTorque(base.motor_torque), *base.contacts], **base.solver),
        )
    )
    return out


def time_warm(problem: StaticProblem, samples: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Per-call times [s] of warm solves along a torque ramp 0.1 -> 0.5 N m and back, the cold
    times, and the largest residual met."""
    ramp = np.concatenate(
        [np.linspace(0.1, 0.5, samples // 2), np.linspace(0.5, 0.1, samples // 2)]
    )
    res = problem.solve(float(ramp[0]))
    for tau in ramp[:200]:  # warm-up (compiled code, caches)
        res = problem.solve(float(tau), warm_start=res)
    times = np.empty(ramp.size)
    worst = 0.0
    clock = time.perf_counter
    for i, tau in enumerate(ramp):
        t0 = clock()
        res = problem.solve(float(tau), warm_start=res)
        times[i] = clock() - t0
        if not res.success:
            raise SystemExit(f"solve failed at tau = {tau}: {res.message}")
        worst = max(worst, res.residual_norm)
    cold = np.empty(200)
    for i in range(cold.size):
        t0 = clock()
        problem.solve(0.3)
        cold[i] = clock() - t0
    return times, cold, worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "statics_coupled.md"
    )
    args = parser.parse_args(argv)
    rows = []
    for label, problem in problems():
        warm, cold, worst = time_warm(problem, args.samples)
        rows.append(
            f"| {label} | {1e6 * np.median(warm):.1f} / {1e6 * np.percentile(warm, 99):.1f} | "
            f"{1e6 * np.median(cold):.1f} / {1e6 * np.percentile(cold, 99):.1f} | {worst:.1e} |"
        )
        print(rows[-1], flush=True)
    text = "\n".join(
        [
            "# Warm N = 8 static solves: diagonal vs coupled joint stiffness",
            "",
            f"`benchmarks/bench_statics_coupled.py`, {time.strftime('%Y-%m-%d %H:%M')}, "
            f"{cpu_name()}, Python {platform.python_version()}, NumPy {np.__version__}; one "
            f"thread; load average at start {os.getloadavg()[0]:.2f} (the machine is shared: "
            "p99 is sensitive to other jobs).",
            "",
            f"Warm: `StaticProblem.solve(tau, warm_start=previous)` along a torque ramp 0.1 -> "
            f"0.5 -> 0.1 N m in {args.samples} steps (the 1 kHz path); cold: `solve(0.3)` from "
            "the straight finger. Wall time per call in µs, median / p99.",
            "",
            "| scene | warm median / p99 [µs] | cold median / p99 [µs] | largest residual [N m] |",
            "|---|---|---|---|",
            *rows,
            "",
        ]
    )
    args.out.write_text(text)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
