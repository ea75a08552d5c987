"""``finray-simrig``: serve the simulated rig on a pty until Ctrl-C / SIGTERM (or a duration).

See src/finray_sim/README.md.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time

from finray_common.run_dir import make_run_dir

from .config import FaultConfig, SimConfig
from .errors import SimError
from .pty_server import SimRig

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="finray-simrig",
        description="Simulated finray DAQ board on a pty "
        "(speaks the firmware protocol; open the printed path with the driver node).",
    )
    p.add_argument(
        "--link",
        default=None,
        help="stable symlink to the pty (default: tty in a new run directory)",
    )
    p.add_argument("--rate", type=int, default=1000, help="sample rate at boot [Hz]")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument(
        "--plant",
        choices=["auto", "frem", "structure"],
        default="auto",
        help="the finger: 'structure' (= 'auto', default: the finray_design structure the "
        "scene names, a cached table) or 'frem' (the FREM chain, the estimator's own model)",
    )
    p.add_argument(
        "--scene",
        default="load_cell_test",
        help="scene (shipped name or YAML path) whose structure block the structural plant uses",
    )
    p.add_argument("--torque-constant", type=float, default=0.35, help="true K_t [N m/A]")
    p.add_argument("--current-bias", type=float, default=0.0, help="INA219 offset [A]")
    p.add_argument("--boot-delay", type=float, default=0.3, help="bootloader time after reset [s]")
    p.add_argument(
        "--experiment", action="store_true", help="run the paper's torque programme, repeating"
    )
    p.add_argument("--fixture", choices=["finger", "calibration"], default="finger")
    p.add_argument(
        "--lever-mass", type=float, default=0.0, help="calibration fixture: mass on the lever [kg]"
    )
    p.add_argument(
        "--lever-arm", type=float, default=0.1, help="calibration fixture: lever arm [m]"
    )
    p.add_argument(
        "--cell-mass", type=float, default=0.0, help="calibration fixture: mass on the cell [kg]"
    )
    p.add_argument(
        "--garbage", type=float, default=0.0, help="fault: garbage probability per frame"
    )
    p.add_argument("--drop", type=float, default=0.0, help="fault: drop probability per frame")
    p.add_argument(
        "--bad-checksum", type=float, default=0.0, help="fault: bad-checksum probability per frame"
    )
    p.add_argument(
        "--reset-rate", type=float, default=0.0, help="fault: spontaneous resets per second"
    )
    p.add_argument("--disconnect-period", type=float, default=0.0, help="fault: unplug every ... s")
    p.add_argument(
        "--disconnect-duration", type=float, default=0.5, help="fault: ... for this long [s]"
    )
    p.add_argument(
        "--duration",
        type=float,
        default=0.0,
        help="stop after this many seconds (0: run until Ctrl-C)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    """``finray-simrig``: serve the simulated rig until Ctrl-C / SIGTERM."""
    args = build_parser().parse_args(argv)
    try:
        faults = FaultConfig(
            args.garbage,
            16,
            args.drop,
            args.bad_checksum,
            args.reset_rate,
            args.disconnect_period,
            args.disconnect_duration,
        )
        cfg = SimConfig(
            rate_hz=args.rate,
            seed=args.seed,
            plant=args.plant,
            scene=args.scene,
            torque_constant=args.torque_constant,
            current_bias=args.current_bias,
            boot_delay=args.boot_delay,
            faults=faults,
        )
        link = args.link or str(make_run_dir("finray-sim") / "tty")
        rig = SimRig(cfg, link=link)
    except SimError as err:
        print(f"finray-simrig: error: {err}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    rig.set_fixture(
        args.fixture, lever_mass=args.lever_mass, lever_arm=args.lever_arm, cell_mass=args.cell_mass
    )
    with rig:
        print(
            f"finray-simrig: serving {rig.port} -> {os.readlink(rig.port)} "
            f"({cfg.rate_hz} Hz, plant {rig.plant.name})",
            flush=True,
        )
        t_end = time.monotonic() + args.duration if args.duration > 0 else math.inf
        try:
            while not stop.is_set() and time.monotonic() < t_end:
                if (
                    args.experiment
                    and not rig.state().experiment_active
                    and not rig.state().booting
                ):
                    rig.start_experiment()
                stop.wait(0.2)
        except KeyboardInterrupt:
            pass
    s = rig.stats
    print(
        f"finray-simrig: sent {s.frames_sent} frames, {s.banners_sent} banners, "
        f"{s.acks_sent} acks; "
        f"commands {s.commands}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
