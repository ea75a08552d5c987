"""The compiled dynamics against today's paths, in one run (issue 15's figures).

1. Per-sample update at N = 8 (the load-cell scene at 1 kHz, the motor torque a slow sine that
   closes and opens the contact; the Samples built before the timing): ``Estimator.update`` per
   fidelity with its dynamic models
   stepped by the Python TR-BDF2 (``DynamicsConfig(compiled=False)``), by the compiled steppers
   of frem/stepping.py with the Python read-out (``compiled_readout=False``), and by one compiled
   call that steps and reads out (the default), same tolerances; and the bare steppers.
   Targets: first-order <= 20 us, full dynamics <= 50 us.
2. Full dynamics offline, 1 s at N = 8 on the Fig. 14 scenarios: scipy Radau and the Python
   TR-BDF2 (today) beside the compiled TR-BDF2 of frem/jit_dynamics.py (free hinge held, and
   free as the paper writes it), errors against Radau at rtol 1e-9 on the same model (the held
   hinge: the compiled model at rtol 1e-10).  Target >= 100x real time.
3. Statics warm solve (the load-cell scene, N = 8 and uniform chains up to N = 200):
   ``StaticProblem.solve(warm_start=...)`` beside the quasi-static stepper's direct kernel call,
   and, from N = 32 on, the O(N) Newton of frem/chain_statics.py.  Targets N = 8 <= 10 us,
   N = 200 <= 50 us.

Wall times are per call (median, p99) on one thread; CPU is this process's time per call (mean),
what a dedicated core would need.  Writes benchmarks/results/dynamics_compiled.md.

    python benchmarks/bench_dynamics_compiled.py [--quick]
"""

# The timed closures run inside the iteration that defines them (B023 does not apply):
# ruff: noqa: B023, E402  (and the thread limits must be set before numpy is imported)
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import platform
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "finray_model"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _machine import cpu_name

from finray_model.estimator import Estimator, EstimatorConfig, Sample
from finray_model.estimator.config import DynamicsConfig
from finray_model.frem import jit_dynamics as jd
from finray_model.frem import loads as L
from finray_model.frem import stepping as S
from finray_model.frem.chain import Chain, parabolic_law
from finray_model.frem.dynamics import FingerDynamics
from finray_model.frem.integrate import simulate
from finray_model.frem.plots import fig14_scene
from finray_model.frem.scene import load_scene
from finray_model.frem.signals import Step
from finray_model.frem.statics import StaticProblem

PENALTY = 1e5  # the load cell's stiffness (load_cell_test.yaml, experiment.contact_stiffness)


def _stats(wall: list[float], cpu_total: float) -> dict[str, float]:
    w = np.asarray(wall) * 1e6
    return {
        "p50": float(np.median(w)),
        "p99": float(np.percentile(w, 99)),
        "cpu": cpu_total * 1e6 / w.size,
    }


def _timed_loop(fn: Callable[[int], Any], count: int) -> dict[str, float]:
    wall = []
    c0 = time.process_time()
    for i in range(count):
        t0 = time.perf_counter()
        fn(i)
        wall.append(time.perf_counter() - t0)
    return _stats(wall, time.process_time() - c0)


def _f(x: float) -> str:
    return f"{x:.3g}"


# ---------------------------------------------------------------------------------- 1. per sample
def per_sample(quick: bool) -> list[str]:
    scene = load_scene("load_cell_test")
    rate = 1000.0
    count = 600 if quick else 2000
    t = np.arange(count + 1) / rate
    tau = 0.25 + 0.25 * np.sin(2 * np.pi * 0.5 * t - np.pi / 2)  # 0 -> 0.5 N m: the contact closes
    rows = [
        "| fidelity | path | tolerances | samples | wall p50 [µs] | wall p99 [µs] | "
        "CPU mean [µs] | "
        "integrator steps / sample | converged |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    dyn = S.penalty_scene(scene.chain, scene.contacts, penalty_stiffness=PENALTY)
    # the inputs, built beforehand: the timed call is Estimator.update alone (building a frozen
    # Sample costs ~2.7 us more, the node's own work before it calls update)
    samples = [Sample(round(t[i] * 1e9), i, float(tau[i])) for i in range(count + 1)]
    for fidelity in S.FIDELITIES:
        # Estimator.update (sensorless): today's Python stepping (compiled=False) and the new one
        # (label, compiled stepper, compiled read-out)
        variants = [("Estimator.update", True, True)]
        if fidelity != "quasi_static":
            variants = [
                ("before: Estimator.update (Python TR-BDF2)", False, False),
                ("before: Estimator.update (compiled stepper, Python read-out)", True, False),
                ("new: Estimator.update (compiled step + read-out)", True, True),
            ]
        for label, compiled, readout in variants:
            dyn_cfg = DynamicsConfig(
                penalty_stiffness=PENALTY, compiled=compiled, compiled_readout=readout
            )
            est = Estimator.from_scene(
                scene, EstimatorConfig(fidelity=fidelity, uncertainty=False, dynamics=dyn_cfg)
            )
            est.warm_kernels()
            n_run = count if compiled else min(count, 300 if quick else 800)
            ok = [0]

            def run(i: int, est: Estimator = est) -> None:
                e = est.update(samples[i])
                ok[0] += bool(e.converged)

            def run_next(i: int, run: Callable[[int], None] = run) -> None:
                run(i + 3)

            for i in range(3):  # warm-up: the restart and the first steps' specialisations
                run(i)
            st = _timed_loop(run_next, n_run - 3)
            tol = "statics 1e-10" if fidelity == "quasi_static" else "rtol 1e-5, atol 1e-9"
            bold = "**" if readout and fidelity != "quasi_static" else ""
            rows.append(
                f"| {fidelity} | {label} | {tol} | {n_run - 3} | {bold}{_f(st['p50'])}{bold} | "
                f"{_f(st['p99'])} | {_f(st['cpu'])} |  | {100 * ok[0] / n_run:.4g} % |"
            )
        settings: list[tuple[str, dict[str, float]]] = [("", {})]
        if fidelity != "quasi_static":
            settings = [
                ("rtol 1e-5, atol 1e-9", {"rtol": 1e-5, "atol": 1e-9}),
                ("rtol 1e-4, atol 1e-8", {"rtol": 1e-4, "atol": 1e-8}),
            ]
        for label, opts in settings:
            stepper = S.make_stepper(dyn, fidelity, **opts)
            state = [stepper.start(0.0, float(tau[0]))]
            steps = [0]
            good = [0]

            def new(i: int, stepper: S.Stepper = stepper) -> None:
                s = stepper.step(state[0], float(t[i]), float(t[i + 1] - t[i]), float(tau[i + 1]))
                stepper.contact_forces(s)  # the estimate's read-out
                state[0] = s
                steps[0] += s.nsteps
                good[0] += s.success

            def new_next(i: int, new: Callable[[int], None] = new) -> None:
                new(i + 1)

            new(0)  # warm-up of this specialisation
            st = _timed_loop(new_next, count - 2)
            rows.append(
                f"| {fidelity} | new, bare: {type(stepper).__name__}.step + contact force | "
                f"{label or 'statics 1e-10'} | {count - 2} | {_f(st['p50'])} | "
                f"{_f(st['p99'])} | {_f(st['cpu'])} | {steps[0] / (count - 1):.3g} | "
                f"{100 * good[0] / (count - 1):.4g} % |"
            )
            if not isinstance(stepper, (S.FirstOrderStepper, S.FullDynamicsStepper)):
                continue
            # the compiled step + read-out: one sample per call (the live node), and the whole
            # run in one call (the replay's batch pass)
            width = stepper.row_width
            out = np.empty((count, width))
            dts = np.diff(t)
            for mode in ("one sample per call", "the run in one call; wall: mean"):
                stepper.load(stepper.start(0.0, float(tau[0])))
                stepper.run(dts[:1], tau[1:2], out[:1])  # warm-up
                c0 = time.process_time()
                if mode.startswith("the run in one call"):
                    w0 = time.perf_counter()
                    done = stepper.run(dts[1:], tau[2:], out[1:])
                    wall = [(time.perf_counter() - w0) / max(done, 1)]
                else:
                    wall, done = [], 0
                    for i in range(1, count):
                        w0 = time.perf_counter()
                        done += stepper.run(dts[i : i + 1], tau[i + 1 : i + 2], out[i : i + 1])
                        wall.append(time.perf_counter() - w0)
                cpu = time.process_time() - c0
                st = _stats(wall, cpu * len(wall) / max(done, 1))
                p99 = _f(st["p99"]) if len(wall) > 1 else ""
                rows.append(
                    f"| {fidelity} | new, bare: {type(stepper).__name__}.run (step + read-out, "
                    f"{mode}) | {label} | {count - 1} | {_f(st['p50'])} | {p99} | "
                    f"{_f(st['cpu'])} | {out[1:, -2].mean():.3g} | "
                    f"{100 * done / (count - 1):.4g} % |"
                )
    return rows


# ---------------------------------------------------------------------------------- 2. offline
def _regular() -> Chain:
    base = Chain.paper()
    return Chain(base.lengths, parabolic_law(0.897, 9)[:8], parabolic_law(0.090, 9)[:8])


def offline(quick: bool) -> list[str]:
    t_eval = np.linspace(0.0, 1.0, 1001)
    scenarios = [
        (f"fig14-{f:g}N", fig14_scene(f)) for f in ((4.0, 10.0) if quick else (4.0, 6.0, 8.0, 10.0))
    ]
    scenarios.append(("torque-step", FingerDynamics(Chain.paper(), motor=Step(0.1, 0.0, 0.5))))
    scenarios.append(("fig14-10N k8>0", fig14_scene(10.0, chain=_regular())))
    repeats = 3 if quick else 7
    rows = [
        "| scenario | path | hinge | steps | wall median [ms] | wall p99 [ms] | CPU mean [ms] | "
        "real-time factor (wall) | real-time factor (CPU) | angle error [mrad] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, scene in scenarios:
        held = bool(jd.held_joints(scene).any())
        ref_free = simulate(
            scene,
            (0.0, 1.0),
            fidelity="full_dynamics",
            method="Radau",
            rtol=1e-9,
            atol=1e-12,
            t_eval=t_eval,
        )
        ref_held_theta = ref_free.theta
        if held:  # the held hinge's reference: the same compiled model at rtol 1e-10 (tests/model/
            # test_jit_dynamics.py checks it against Radau on the chain with its tip link welded on)
            fs_ref = jd.compile_full(scene, hinge="hold")
            assert fs_ref is not None
            ref_held_theta = jd.integrate_full(
                fs_ref,
                (0.0, 1.0),
                np.zeros(8),
                np.zeros(8),
                t_eval,
                scene.breakpoints(0.0, 1.0),
                rtol=1e-10,
                atol=1e-14,
            ).y[:, :8]

        def err(theta: np.ndarray, ref: np.ndarray) -> float:
            return 1e3 * float(np.abs(theta - ref).max())

        paths: list[tuple[str, str, Callable[[], Any]]] = [
            (
                "today: simulate, Radau rtol 1e-5",
                "free",
                partial(
                    simulate,
                    scene,
                    (0.0, 1.0),
                    fidelity="full_dynamics",
                    method="Radau",
                    rtol=1e-5,
                    atol=1e-8,
                    t_eval=t_eval,
                ),
            ),
            (
                "today: simulate, TR-BDF2 (Python) rtol 1e-4",
                "free",
                partial(
                    simulate,
                    scene,
                    (0.0, 1.0),
                    fidelity="full_dynamics",
                    method="trbdf2",
                    rtol=1e-4,
                    atol=1e-8,
                    t_eval=t_eval,
                    compiled=False,
                ),
            ),
        ]
        for hinge in ("hold", "free") if held else ("hold",):
            fs = jd.compile_full(scene, hinge=hinge)
            assert fs is not None
            bps = scene.breakpoints(0.0, 1.0)

            def compiled_path(fs: Any = fs, bps: Any = bps) -> Any:
                return jd.integrate_full(
                    fs, (0.0, 1.0), np.zeros(8), np.zeros(8), t_eval, bps, rtol=1e-4, atol=1e-8
                )

            paths.append(
                (
                    "new: compiled TR-BDF2 rtol 1e-4",
                    hinge,
                    compiled_path,
                )
            )
        for label, hinge, fn in paths:
            out = fn()  # warm-up
            reps = 1 if "Radau" in label or "Python" in label else repeats
            wall = []
            c0 = time.process_time()
            for _ in range(reps):
                t0 = time.perf_counter()
                out = fn()
                wall.append(time.perf_counter() - t0)
            cpu = (time.process_time() - c0) / reps
            theta = out.theta if hasattr(out, "theta") else out.y[:, :8]
            ref = ref_free.theta if hinge == "free" else ref_held_theta
            med = float(np.median(wall))
            bold = "**" if label.startswith("new") else ""
            rows.append(
                f"| {name} | {label} | {hinge} | {out.nsteps} | {_f(1e3 * med)} | "
                f"{_f(1e3 * float(np.percentile(wall, 99)))} | {_f(1e3 * cpu)} | "
                f"{_f(1.0 / med)}x | "
                f"{bold}{_f(1.0 / cpu)}x{bold} | {_f(err(theta, ref))} |"
            )
    return rows


# ---------------------------------------------------------------------------------- 3. statics
def statics(quick: bool) -> list[str]:
    from finray_model.frem import chain_statics as cs

    rows = [
        "| scene | N | path | solves | wall p50 [µs] | wall p99 [µs] | CPU mean [µs] | "
        "Newton iterations |",
        "|---|---|---|---|---|---|---|---|",
    ]
    count = 500 if quick else 2000
    cases: list[tuple[str, Chain, list[Any], float]] = []
    lc = load_scene("load_cell_test")
    cases.append(("load-cell test", lc.chain, list(lc.contacts), 0.4944))
    for n in (32, 200) if quick else (16, 32, 64, 128, 200):
        chain = Chain.uniform(0.102, n, 0.897 * n / 8, 0.0)
        cases.append(
            (
                "uniform, force at the tip",
                chain,
                [L.FixedForce(n, chain.lengths[-1], (0.0, -2.0))],
                0.3,
            )
        )
    for name, chain, items, tau0 in cases:
        problem = StaticProblem(chain, items)
        taus = tau0 * (1.0 + 0.1 * np.sin(np.arange(count + 1) * 2 * np.pi / 1000.0))
        res = [problem.solve(float(taus[0]))]
        nit = [0]

        def old(i: int) -> None:
            r = problem.solve(float(taus[i]), warm_start=res[0])
            nit[0] += r.nit
            res[0] = r

        st = _timed_loop(lambda i: old(i + 1), count)
        rows.append(
            f"| {name} | {chain.n} | today: StaticProblem.solve(warm_start) | {count} | "
            f"{_f(st['p50'])} | "
            f"{_f(st['p99'])} | {_f(st['cpu'])} | {nit[0] / count:.3g} |"
        )
        dyn = FingerDynamics(
            chain,
            loads=[L.PenaltyContact(c, PENALTY) if isinstance(c, L.Contact) else c for c in items],
        )
        stepper = S.make_stepper(dyn, "quasi_static")
        state = [stepper.start(0.0, float(taus[0]))]
        nit[0] = 0

        def new(i: int) -> None:
            s = stepper.step(state[0], 0.0, 1e-3, float(taus[i]))
            nit[0] += s.nsteps
            state[0] = s

        st = _timed_loop(lambda i: new(i + 1), count)
        rows.append(
            f"| {name} | {chain.n} | new: QuasiStaticStepper.step (dense < N = 16 <= O(N), "
            f"no contact) | {count} | "
            f"**{_f(st['p50'])}** | {_f(st['p99'])} | {_f(st['cpu'])} | {nit[0] / count:.3g} |"
        )
        if chain.n >= 16 and not any(isinstance(c, L.Contact) for c in items):
            solver = cs.ChainStatics(chain, items)
            th = [solver.solve(float(taus[0])).theta]
            nit[0] = 0

            def structured(i: int) -> None:
                r = solver.solve(float(taus[i]), theta0=th[0])
                nit[0] += r.nit
                th[0] = r.theta

            st = _timed_loop(lambda i: structured(i + 1), count)
            rows.append(
                f"| {name} | {chain.n} | new: ChainStatics.solve (O(N) Newton) | {count} | "
                f"**{_f(st['p50'])}** | {_f(st['p99'])} | {_f(st['cpu'])} | {nit[0] / count:.3g} |"
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=("per_sample", "offline", "statics"), action="append")
    ap.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "dynamics_compiled.md"
    )
    opts = ap.parse_args(argv)
    parts = opts.only or ["per_sample", "offline", "statics"]
    jd.warmup()
    sections = []
    load0 = os.getloadavg()
    if "per_sample" in parts:
        sections += [
            "## 1. Per-sample update at N = 8 (load-cell scene, 1 kHz)",
            "",
            "Targets: first-order <= 20 µs, full dynamics <= 50 µs (median).",
            "",
            *per_sample(opts.quick),
            "",
        ]
    if "offline" in parts:
        sections += [
            "## 2. Full dynamics offline, 1 s at N = 8, outputs at 1 kHz",
            "",
            "Target >= 100x real time.  Errors: max over time and joints against Radau at rtol "
            "1e-9 "
            "on the same model (hinge 'hold': the compiled model at rtol 1e-10, itself checked "
            "against Radau on "
            "the chain with its tip link welded on in tests/model/test_jit_dynamics.py).  'today: "
            "simulate, TR-BDF2 (Python)' is ``simulate(..., compiled=False)``.",
            "",
            *offline(opts.quick),
            "",
        ]
    if "statics" in parts:
        sections += [
            "## 3. Statics warm solve (motor torque a slow sine, each solve from the previous)",
            "",
            "Targets: N = 8 <= 10 µs, N = 200 <= 50 µs (median).",
            "",
            *statics(opts.quick),
            "",
        ]
    load1 = os.getloadavg()
    text = "\n".join(
        [
            "# Compiled dynamics benchmark (benchmarks/bench_dynamics_compiled.py)",
            "",
            f"Machine: {cpu_name()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"one thread; load average {load0[0]:.2f} at the start, {load1[0]:.2f} at the end "
            "(other engineers' work on the same 2 cores: wall times include waiting for a core; "
            "the CPU column is this process's own time).",
            "",
            *sections,
        ]
    )
    print(text)
    if not opts.quick:
        opts.out.parent.mkdir(parents=True, exist_ok=True)
        opts.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
