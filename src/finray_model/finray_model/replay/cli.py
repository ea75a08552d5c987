"""``finray-replay``: rerun the FREM model offline on a bag and report against the sensors.

Usage::

    finray-replay BAG [--scene S] [--frem-source scene fitted] [--out DIR]
                  [--fidelity F ... | all] [--write-bag OUT] [--force]

BAG is a rosbag2 directory (sqlite3 or mcap) from ``finray-record`` or ``ros2 bag record``, or a
single .db3/.mcap file.  The report (report.md, summary.json, PNG plots) goes to ``--out``
(default ``<BAG>_replay`` beside the bag).  Nothing is overwritten without ``--force``.
The estimator runs once per FREM source (``--frem-source``; default: the scene as written and,
when the scene names one with ``fitted:``, the FREM fitted from its structure), and the report's
model-form table sets each FREM's prediction against the truth (finray_model.replay.modelform).
Exit status: 0 success, 2 the bag/scene/options cannot be used (the message says why).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from finray_bag.errors import BagError
from finray_model.estimator import FIDELITIES, DynamicsConfig
from finray_model.frem.loads import FremError
from finray_model.frem_source import FREM_SOURCES, available_sources
from finray_model.replay.errors import ReplayError

#: The replay's default tolerances of the dynamic fidelities: an angle error of 1e-6 rad is 5000
#: times below the tracker's 5e-3 rad; on the demo bag they move the estimates by < 1e-5 rad and
#: < 0.01 N against the live node's (1e-5, 1e-9) and cut the full model's steps per noisy DAQ
#: sample from ~17 to ~1.4 (benchmarks/results/replay_fidelities.md).
REPLAY_DYNAMICS_RTOL = 1e-4
REPLAY_DYNAMICS_ATOL = 1e-6

__all__ = ["build_parser", "main", "run"]

DEFAULT_SCENE = "load_cell_test"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="finray-replay",
        description="Rerun the FREM model offline on a finray bag (sqlite3 or mcap) and report the "
        "predicted link angles against the tracker (paper Table VI layout), the contact-force "
        "estimate against the load cell, and solve time against error per model fidelity.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument("bag", type=Path, help="bag directory, or a single .db3 / .mcap file")
    ap.add_argument(
        "--scene",
        default=None,
        help="scene YAML or the name of a shipped scene; default: the scene named in the bag's "
        f"recorded model estimates, else {DEFAULT_SCENE}",
    )
    ap.add_argument(
        "--frem-source",
        nargs="+",
        choices=FREM_SOURCES,
        default=None,
        metavar="SRC",
        help="FREM parameter sources to run the estimator with, once each: 'scene' (the scene "
        "as written: the parabolic law), 'fitted' (the scene's 'fitted:' file, fitted from "
        "its structure) and/or 'coupled' (its 'fitted_coupled:' file: coupled joint stiffness, "
        "quasi_static only); default: every source the scene names",
    )
    ap.add_argument(
        "--truth",
        default="structure",
        help="what the tracker and the load cell measured, for the report's truth row "
        "('structure' on the simulated rig's structural plant, e.g. 'experiment' on the bench)",
    )
    ap.add_argument(
        "--out", type=Path, default=None, help="report directory (default: <BAG>_replay)"
    )
    ap.add_argument(
        "--fidelity",
        nargs="+",
        default=["quasi_static"],
        metavar="F",
        help=f"model fidelities of the sensorless passes: {', '.join(FIDELITIES)} or 'all'",
    )
    ap.add_argument(
        "--no-fused", action="store_true", help="skip the fused (torque + tracked angles) pass"
    )
    ap.add_argument(
        "--every",
        type=int,
        default=1,
        help="process every K-th DAQ sample in the sensorless passes (the dynamic models "
        "integrate across the skipped samples)",
    )
    ap.add_argument(
        "--write-bag",
        type=Path,
        default=None,
        metavar="OUT",
        help="also write a copy of the bag with the offline /finray/model/* topics added",
    )
    ap.add_argument(
        "--storage",
        choices=("sqlite3", "mcap"),
        default=None,
        help="storage of --write-bag (default: that of the input)",
    )
    ap.add_argument(
        "--force", action="store_true", help="overwrite an existing report / output bag"
    )
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    ap.add_argument(
        "--table-window",
        choices=("peak", "all"),
        default="peak",
        help="Table VI values: mean over the frames at the torque peak (hold) or over all frames",
    )
    ap.add_argument(
        "--max-gap",
        type=float,
        default=0.01,
        help="largest gap [s] an interpolation between estimates may bridge",
    )
    ap.add_argument(
        "--torque-sigma", type=float, default=0.005, help="1-sigma of the motor torque [N m]"
    )
    ap.add_argument(
        "--tracker-sigma",
        type=float,
        default=0.005,
        help="1-sigma of a tracked angle when the tracker sends none [rad]",
    )
    ap.add_argument(
        "--max-tracker-age",
        type=float,
        default=0.05,
        help="largest delay [s] between a camera frame and the DAQ sample it is fused into",
    )
    ap.add_argument(
        "--dynamics-rtol",
        type=float,
        default=REPLAY_DYNAMICS_RTOL,
        help="relative tolerance of the dynamic fidelities' integration between samples",
    )
    ap.add_argument(
        "--dynamics-atol",
        type=float,
        default=REPLAY_DYNAMICS_ATOL,
        help="absolute tolerance [rad] of the dynamic fidelities' integration between samples "
        f"(the live node's: {DynamicsConfig().atol:g}; docs/replay.md)",
    )
    ap.add_argument(
        "--msg-dir",
        type=Path,
        default=None,
        help="directory of the finray_interfaces .msg files (default: searched)",
    )
    return ap


def _fidelities(values: Sequence[str]) -> list[str]:
    out: list[str] = []
    for v in values:
        for f in FIDELITIES if v == "all" else [v]:
            if f not in FIDELITIES:
                raise ReplayError(
                    f"unknown fidelity {f!r}; choose from {', '.join(FIDELITIES)} or 'all'"
                )
            if f not in out:
                out.append(f)
    return out


def _default_out(bag: Path) -> Path:
    bag = bag.resolve()
    stem = bag.stem if bag.is_file() else bag.name
    return bag.parent / f"{stem}_replay"


def _check_out(out: Path, force: bool) -> None:
    from finray_model.replay.report import REPORT_FILES

    if out.exists() and not out.is_dir():
        raise ReplayError(f"--out {out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        present = [n for n in REPORT_FILES if (out / n).exists()] or sorted(
            p.name for p in out.iterdir()
        )[:5]
        raise ReplayError(
            f"{out} already holds {', '.join(present)}; not overwriting without --force"
        )


def _scene(name: str | None, recorded: str | None):
    from finray_model.frem.scene import load_scene

    if name is not None:
        return load_scene(name), None
    if recorded:
        try:
            return load_scene(recorded), None
        except FremError as err:
            return load_scene(DEFAULT_SCENE), (
                f"the bag's estimates name scene {recorded!r}, which cannot "
                f"be loaded ({err}); using {DEFAULT_SCENE}"
            )
    return load_scene(DEFAULT_SCENE), None


def run(opts: argparse.Namespace, out=None) -> int:
    """Run the replay for parsed options; returns the exit status (messages to ``out``, default
    stdout)."""
    out = sys.stdout if out is None else out
    from finray_bag.reader import open_bag
    from finray_model.frem_source import load_frem_source
    from finray_model.replay.analysis import replay
    from finray_model.replay.modelform import merge_results
    from finray_model.replay.report import model_form_or_none, write_report
    from finray_model.replay.writebag import merge_estimates, write_model_bag

    t0 = time.perf_counter()
    fidelities = _fidelities(opts.fidelity)
    if opts.every < 1:
        raise ReplayError(f"--every must be >= 1, got {opts.every}")
    out_dir = opts.out or _default_out(opts.bag)
    _check_out(out_dir, opts.force)
    if opts.write_bag is not None and opts.write_bag.exists() and not opts.force:
        raise ReplayError(f"{opts.write_bag} exists; not overwriting it without --force")
    progress = not opts.no_progress
    with open_bag(opts.bag, msg_dir=opts.msg_dir) as bag:
        recorded = None
        if opts.scene is None:
            from finray_model.replay.analysis import TOPICS

            if bag.count(TOPICS["estimate"]):
                for conn, _, data in bag.raw_messages([TOPICS["estimate"]]):
                    recorded = str(bag.deserialize(data, conn.msgtype, conn.topic).scene) or None
                    break
        scene, note = _scene(opts.scene, recorded)
        sources = list(dict.fromkeys(opts.frem_source or available_sources(scene)))
        frems = [load_frem_source(scene, src) for src in sources]  # fail before any work
        skipped = []
        if "quasi_static" not in fidelities:  # a coupled chain runs quasi-static only
            skipped = [f for f in frems if f.scene.chain.coupled]
            frems = [f for f in frems if not f.scene.chain.coupled]
            if not frems:
                raise ReplayError(
                    "the FREM sources asked for ("
                    + ", ".join(f.source for f in skipped)
                    + ") have a coupled joint stiffness: they run --fidelity quasi_static only"
                )
        joints = {f.source: f.scene.chain.n for f in frems}
        if len(set(joints.values())) > 1:
            raise ReplayError(
                f"the FREM sources model chains of different lengths ({joints} joints): the "
                "model-form table compares them link by link"
            )
        results = []
        streams = None
        dynamics = DynamicsConfig(rtol=opts.dynamics_rtol, atol=opts.dynamics_atol)
        for i, frem in enumerate(frems):
            # the first replay() reads the streams itself: its real-time factor counts reading
            # the bag too; the others reuse them
            res = replay(
                bag,
                frem.scene,
                fidelities=fidelities,
                fused=not opts.no_fused,
                every=opts.every,
                keep_estimates=opts.write_bag is not None and i == 0,
                progress=progress,
                max_gap=opts.max_gap,
                table_window=opts.table_window,
                estimator_options={
                    "torque_sigma": opts.torque_sigma,
                    "tracker_sigma": opts.tracker_sigma,
                    "max_tracker_age": opts.max_tracker_age,
                    "dynamics": dynamics,
                },
                streams=streams,
                frem_source=frem.source,
            )
            streams = res.streams
            results.append(res)
        result = merge_results(results)
        result.options["truth"] = opts.truth
        for f in skipped:
            result.warnings.append(
                f"FREM source {f.source} skipped: its coupled joint stiffness runs quasi_static "
                "only"
            )
        if note:
            result.streams.warnings.append(note)
            result.warnings.append(note)
        written = None
        if opts.write_bag is not None:
            primary = result.runs[0].estimates or []
            fused = next((r.estimates for r in result.runs if r.source == "fused"), None)
            written = write_model_bag(
                bag,
                opts.write_bag,
                merge_estimates(primary, fused),
                storage=opts.storage,
                force=opts.force,
            )
    files = write_report(result, out_dir, plots=not opts.no_plots)
    wall = time.perf_counter() - t0
    print(
        f"finray-replay: {result.bag_path}: {result.streams.daq.size} DAQ samples, "
        f"{result.timing['bag_duration_s']:.3g} s of data analysed in "
        f"{result.timing['total_s']:.3g} s ({result.timing['realtime_factor']:.3g}x real time, "
        f"{result.timing['realtime_factor_cpu']:.3g}x in CPU time; {wall:.3g} s with the report)",
        file=out,
    )
    for row in result.speed:
        print(
            f"  {row.key:36s} solve p50 {row.p50_us:8.1f} us  p99 {row.p99_us:8.1f} us  "
            f"angle RMS {row.angle_rms:.3g} rad  force RMSE {row.force_rmse:.3g} N",
            file=out,
        )
    mf = model_form_or_none(result)
    if mf is not None:
        for finding in mf.findings:
            print(f"  model form: {finding}", file=out)
    print(
        "  FREM sources: " + ", ".join(f"{f.label} = {f.path.name}" for f in frems),
        file=out,
    )
    print(f"  report: {files['report.md']}", file=out)
    if written is not None:
        print(
            f"  bag with model topics: {opts.write_bag} ({sum(written.values())} messages)",
            file=out,
        )
    for w in result.warnings:
        print(f"  warning: {w}", file=out)
    return 0


def main(args: Sequence[str] | None = None) -> int:
    """Console script entry point (``args``: the arguments without the program name)."""
    opts = build_parser().parse_args(args)
    try:
        return run(opts)
    except (ReplayError, BagError, FremError) as err:
        print(f"finray-replay: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("finray-replay: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
