"""``make demo``: the suite's main job on the simulated rig, start to finish.

1. Bring-up (simulated board + virtual camera, driver, tracker, FREM model, recorder) running the
   paper's load-cell experiment (torque ramps to 0.4944 N m and holds) for ``--duration`` seconds,
   recorded to ``OUT/bag``.  The simulated finger is the structural plant (``--plant
   structure``: the finray_design model of the real Fin Ray finger, not the FREM) when the
   bring-up offers it.
2. ``finray-replay`` on that bag with every FREM source the scene offers (the scene's parabolic
   law and, when the scene names them, the FREMs fitted from the structure: diagonal k, and the
   coupled joint stiffness K, whose first-order pass is skipped with a note: quasi-static
   only, docs/frem_coupled.md): reruns the model
   offline, compares each with the truth (the simulated load cell through the serial protocol
   and the driver's calibration, the tracker's angles from rendered pixels), writes
   ``OUT/report/report.md`` with plots, and prints the model-form table (paper Table VI
   layout), the force table and speed against error.

``OUT`` (default ``out/demo``) belongs to the demo: each run replaces it.  README.md ("What
`make demo` shows") says what this validates and what only real experiments can.
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
from pathlib import Path

from finray_bringup import bringup

__all__ = ["main"]


def _section(markdown: str, heading: str) -> str:
    """The text of a ``## heading`` section of the report (up to the next ``## ``)."""
    match = re.search(rf"^## {re.escape(heading)}\n(.*?)(?=^## |\Z)", markdown, flags=re.S | re.M)
    return match.group(1).strip() if match else ""


def _bringup_offers(option: str) -> bool:
    """Whether finray-bringup has a command-line option (the structural plant's ``--plant``)."""
    return any(option in a.option_strings for a in bringup.build_parser()._actions)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="finray-demo", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--duration", type=float, default=20.0, help="seconds of simulated experiment to record"
    )
    p.add_argument(
        "--out", type=Path, default=Path("out/demo"), help="demo output directory (replaced)"
    )
    p.add_argument(
        "--scene", default="load_cell_test", help="scene of the simulated finger and the model"
    )
    p.add_argument(
        "--storage", choices=["sqlite3", "mcap"], default="mcap", help="bag storage plugin"
    )
    p.add_argument(
        "--plant",
        default="structure",
        help="the simulated finger: structure (the structural model, the default) or frem "
        "(the estimator's own model: measures plumbing, not the model)",
    )
    p.add_argument(
        "--frem-source",
        nargs="+",
        default=None,
        help="FREM sources the replay runs (default: every source the scene offers)",
    )
    p.add_argument(
        "--fidelity",
        nargs="+",
        default=["quasi_static", "first_order"],
        help="model fidelities the replay compares",
    )
    args = p.parse_args(argv)

    out = args.out.resolve()
    if out.exists():
        shutil.rmtree(out)
    bag, report_dir = out / "bag", out / "report"
    plant = ["--plant", args.plant] if _bringup_offers("--plant") else []
    finger = f"the {args.plant} plant" if plant else "the FREM plant: this bring-up has no --plant"
    print(
        f"== finray demo: {args.duration:g} s of the load-cell experiment on the simulated rig "
        f"({finger}) -> {bag}",
        flush=True,
    )
    rc = bringup.main(
        [
            "--duration",
            str(args.duration),
            "--record",
            str(bag),
            "--storage",
            args.storage,
            "--scene",
            args.scene,
            "--run-dir",
            str(out / "run"),
            *plant,
        ]
    )
    if rc != 0 or not bag.exists():
        print(
            f"finray-demo: bring-up failed (exit {rc}); node logs are in {out / 'run' / 'logs'}",
            file=sys.stderr,
        )
        return rc or 1

    print(f"\n== finray-replay {bag} --scene {args.scene}", flush=True)
    from finray_model.replay import cli as replay_cli
    from finray_model.replay.report import MODEL_FORM_HEADING, SPEED_HEADING

    truth = args.plant if plant else "simulated rig"
    rc = replay_cli.main(
        [
            str(bag),
            "--scene",
            args.scene,
            "--out",
            str(report_dir),
            "--force",
            "--truth",
            truth,
            "--fidelity",
            *args.fidelity,
            *(["--frem-source", *args.frem_source] if args.frem_source else []),
        ]
    )
    report = report_dir / "report.md"
    if rc != 0 or not report.exists():
        print(f"finray-demo: replay failed (exit {rc})", file=sys.stderr)
        return rc or 1
    text = report.read_text()
    for heading in (MODEL_FORM_HEADING, "Contact force vs load cell", SPEED_HEADING):
        body = _section(text, heading)
        if body:
            print(f"\n## {heading}\n\n{body}")
    print(
        f"\n== report: {report}\n   plots:  "
        f"{', '.join(str(p) for p in sorted(report_dir.glob('*.png')))}\n   bag:    {bag}\n   "
        f"logs:   {out / 'run' / 'logs'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
