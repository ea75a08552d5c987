#!/usr/bin/env python3
"""``finray-replay --fidelity all``: real-time factor of the replay with all three fidelities.

The analysis ``finray-replay BAG --fidelity all`` runs (reading, a sensorless pass per fidelity
over every DAQ sample, the fused pass, the comparisons), timed on

- the ``make demo`` bag (``--bag out/demo/bag``, a recorded bring-up of the simulated rig: the
  measured motor torque carries the current sensor's noise), and
- the replay benchmark's synthetic 1 kHz load-cell bag (``--duration`` s, torque noise 2 mN m),

for three settings of the dynamic models: "before" (``DynamicsConfig(compiled_readout=False)``:
``Estimator.update`` per sample with the compiled step and the Python read-out, the path before
this change), "new" (the batch pass: runs of samples in one compiled call, the defaults' tolerances
rtol 1e-5, atol 1e-9 rad) and "new, looser" (rtol 1e-4, atol 1e-6 rad; the largest angle and force
deviation from the defaults' estimates is printed beside it).  Target >= 10x real time.

Real-time factor = data span / analysis time (median of ``--repeats``), wall and CPU (this
process's time: what one dedicated core needs; the machine is shared, see the load average).
Writes benchmarks/results/replay_fidelities.md.

    python benchmarks/bench_replay_fidelities.py [--bag out/demo/bag] [--duration 20]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

# one thread: set before NumPy, numba or BLAS are imported
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "finray_model"))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
from _machine import cpu_name  # noqa: E402

from finray_bag.reader import open_bag  # noqa: E402
from finray_model.estimator import FIDELITIES  # noqa: E402
from finray_model.estimator.config import DynamicsConfig  # noqa: E402
from finray_model.frem.scene import load_scene  # noqa: E402
from finray_model.replay.analysis import ReplayResult, replay  # noqa: E402
from finray_model.replay.synthetic import write_synthetic_bag  # noqa: E402

SETTINGS: dict[str, dict[str, Any]] = {
    "before: update per sample, Python read-out": {
        "dynamics": DynamicsConfig(compiled_readout=False)
    },
    "new: batch pass, compiled step + read-out": {},
    "new, looser: rtol 1e-4, atol 1e-6 rad": {"dynamics": DynamicsConfig(rtol=1e-4, atol=1e-6)},
}


FINDINGS = (
    "Why the full-dynamics pass is slow at the defaults: the recorded (and the synthetic) motor "
    "torque carries the current sensor's noise (a few mN m from sample to sample), and each "
    "sample's torque kink excites the full model's contact mode (the links' inertia on the "
    "1e5 N/m load-cell spring: linearised in contact at 0.4 N m, an oscillation of period "
    "3.2 ms and damping ratio 0.53, beside overdamped modes up to 5e5 1/s).  Resolving its "
    "micro-radian response to atol 1e-9 rad (rates 1e-6 rad/s) takes 17-22 integrator "
    "steps per sample at about 20 us a step; with the input smooth (the per-sample benchmark's "
    "sine) it is one step.  At rtol 1e-4, atol 1e-6 rad the same pass takes 1.4-1.9 steps and "
    "the estimates move by micro-radians and milli-newtons (last two columns), far below the "
    "tracker's 5e-3 rad and the load cell's scatter.  'before' and 'new' give the same "
    "estimates (the same compiled step); the compiled read-out and the batch pass remove the "
    "per-sample Python read-out, which is what the first-order pass shows."
)


def _f(x: float) -> str:
    return f"{x:.3g}"


def _time_bag(bag_path: Path, scene: Any, repeats: int, label: str) -> list[str]:
    rows = []
    reference: ReplayResult | None = None
    with open_bag(bag_path) as bag:
        for name, options in SETTINGS.items():
            kw: dict[str, Any] = {
                "fidelities": list(FIDELITIES),
                "progress": False,
                "estimator_options": options,
            }
            replay(bag, scene, **kw)  # warm-up: numba's cache, rosbags' generated code
            walls: list[float] = []
            cpus: list[float] = []
            runs: dict[str, list[float]] = {f: [] for f in FIDELITIES}
            res = None
            for _ in range(repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                res = replay(bag, scene, **kw)
                walls.append(time.perf_counter() - t0)
                cpus.append(time.process_time() - c0)
                for f in FIDELITIES:
                    runs[f].append(res.run(f, "sensorless").wall_time)
            assert res is not None
            if reference is None:
                reference = res
            span = res.streams.daq.duration
            wall, cpu = statistics.median(walls), statistics.median(cpus)
            full = res.run("full_dynamics", "sensorless")
            steps = float(np.mean(full.iterations))
            ref = reference.run("full_dynamics", "sensorless")
            dtheta = float(np.nanmax(np.abs(full.theta - ref.theta)))
            dforce = float(np.nanmax(np.abs(full.force_magnitude - ref.force_magnitude)))
            per_pass = " | ".join(f"{_f(span / statistics.median(runs[f]))}x" for f in FIDELITIES)
            rows.append(
                f"| {label} | {_f(span)} | {res.streams.daq.size} | {name} | {per_pass} | "
                f"{_f(steps)} | {_f(wall)} | **{_f(span / wall)}x** | {_f(cpu)} | "
                f"**{_f(span / cpu)}x** | {dtheta:.2g} | {dforce:.2g} |"
            )
            print(rows[-1], flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--bag", type=Path, action="append", default=[], help="a recorded bag")
    ap.add_argument("--duration", type=float, default=20.0, help="synthetic bag length [s]")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "replay_fidelities.md"
    )
    opts = ap.parse_args(argv)
    scene = load_scene("load_cell_test")
    load0 = os.getloadavg()
    rows = [
        "| bag | data [s] | DAQ samples | dynamic models | quasi-static pass | first-order pass "
        "| full-dynamics pass | full dynamics: steps / sample | analysis wall [s] | "
        "real-time factor (wall) | analysis CPU [s] | real-time factor (CPU) | "
        "full dynamics: largest angle deviation from the defaults [rad] | largest force "
        "deviation [N] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for bag in opts.bag:
        rows += _time_bag(bag, scene, opts.repeats, f"recorded: {bag}")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "synthetic"
        write_synthetic_bag(
            path,
            scene,
            storage="mcap",
            duration=opts.duration,
            angle_noise=0.002,
            load_noise=0.02,
            torque_noise=0.002,
            seed=1,
        )
        rows += _time_bag(path, scene, opts.repeats, "synthetic, mcap")
    load1 = os.getloadavg()
    text = "\n".join(
        [
            "# Replay with all three fidelities (benchmarks/bench_replay_fidelities.py)",
            "",
            f"Machine: {cpu_name()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"one thread; load average {load0[0]:.2f} at the start, {load1[0]:.2f} at the end "
            "(other work on the same 2 cores: wall times include waiting for a core; the CPU "
            "columns are this process's own time).",
            "",
            "What `finray-replay BAG --fidelity all` runs: reading, a sensorless pass per fidelity "
            "over every DAQ sample, the fused pass over every camera frame, the comparisons "
            "(report and plots not included).  Per-pass columns: data span / pass wall time.  "
            "Target >= 10x real time.",
            "",
            *rows,
            "",
            FINDINGS,
            "",
        ]
    )
    print(text)
    opts.out.parent.mkdir(parents=True, exist_ok=True)
    opts.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
