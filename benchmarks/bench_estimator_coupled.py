#!/usr/bin/env python3
"""Per-sample cost of the sensorless quasi-static estimator: diagonal vs coupled joint stiffness.

``Estimator.update`` (mode sensorless, fidelity quasi_static) along a torque ramp 0.1 -> 0.5 ->
0.1 N m, each sample warm-started from the previous one (the live model node's 1 kHz path), for

- ``load_cell_test`` (paper chain, diagonal k: the compiled single-sample kernel),
- ``load_cell_test_fitted`` (diagonal k fitted from the structure: the compiled kernel),
- ``load_cell_test_fitted_coupled`` (coupled K, motor vector b: StaticProblem.solve per sample,
  docs/frem_coupled.md "The estimator"),

with the force uncertainty on (the live node's default) and off (the replay's speed table).
Median and p99 of the wall time per update over ``--samples`` calls after a warm-up; one thread.
Writes benchmarks/results/estimator_coupled.md.  Usage: python
benchmarks/bench_estimator_coupled.py [--samples 20000]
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

from finray_model.estimator import Estimator, EstimatorConfig, Sample  # noqa: E402
from finray_model.frem.scene import SCENE_DIR, load_scene  # noqa: E402

SCENES = ("load_cell_test", "load_cell_test_fitted", "load_cell_test_fitted_coupled")


def time_updates(scene_name: str, uncertainty: bool, samples: int) -> tuple[np.ndarray, int]:
    """Per-update wall times [s] along the ramp, and how many estimates converged."""
    scene = load_scene(SCENE_DIR / f"{scene_name}.yaml")
    est = Estimator.from_scene(scene, EstimatorConfig(mode="sensorless", uncertainty=uncertainty))
    ramp = np.concatenate(
        [np.linspace(0.1, 0.5, samples // 2), np.linspace(0.5, 0.1, samples // 2)]
    )
    for i, tau in enumerate(ramp[:200].tolist()):  # warm-up (compiled code, caches)
        est.update(Sample(i, i, tau))
    times = np.empty(ramp.size)
    ok = 0
    for i, tau in enumerate(ramp.tolist()):
        e = est.update(Sample(1_000_000 * i, i, tau))
        times[i] = e.solve_time
        ok += int(e.converged)
    return times, ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "estimator_coupled.md"
    )
    args = parser.parse_args(argv)
    load = os.getloadavg()[0]
    rows = []
    for name in SCENES:
        coupled = load_scene(SCENE_DIR / f"{name}.yaml").chain.coupled
        for uncertainty in (True, False):
            times, ok = time_updates(name, uncertainty, args.samples)
            rows.append(
                f"| {name} ({'coupled K' if coupled else 'diagonal k'}) | "
                f"{'on' if uncertainty else 'off'} | {1e6 * np.median(times):.1f} | "
                f"{1e6 * np.percentile(times, 99):.1f} | {ok}/{times.size} |"
            )
            print(rows[-1], flush=True)
    text = "\n".join(
        [
            "# Sensorless quasi-static estimator per sample: diagonal vs coupled joint stiffness",
            "",
            f"`benchmarks/bench_estimator_coupled.py`, {time.strftime('%Y-%m-%d %H:%M')}, "
            f"{cpu_name()}, Python {platform.python_version()}, NumPy {np.__version__}; one "
            f"thread; load average at start {load:.2f} (the machine is shared: p99 is sensitive "
            "to other jobs).",
            "",
            f"`Estimator.update` (`Estimate.solve_time`), mode sensorless, along a torque ramp "
            f"0.1 -> 0.5 -> 0.1 N m in {args.samples} samples, each warm-started from the one "
            "before.  Diagonal k: the compiled single-sample kernel; coupled K: "
            "`StaticProblem.solve` per sample (docs/frem_coupled.md).  Uncertainty = the "
            "contact-force sigma (bordered tangent), on in the live node, off in the replay's "
            "speed table.",
            "",
            "| scene | uncertainty | p50 [µs] | p99 [µs] | converged |",
            "|---|---|---|---|---|",
            *rows,
            "",
        ]
    )
    args.out.write_text(text)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
