"""``python -m finray_sim.avr``: the real firmware on a simulated ATmega328P behind a pty.

    python -m finray_sim.avr --pty /tmp/finray-sim/tty     # the finger plant drives the sensors
    python -m finray_sim.avr --pty /tmp/x/tty --no-world --duration 10

Runs until Ctrl-C / SIGTERM (or ``--duration`` seconds); one line on stderr and exit 2 for bad
input, exit 1 if the harness cannot start or dies.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from types import FrameType

from .errors import AvrHarnessError
from .harness import AvrHarness

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="finray-avr-rig", description="The DAQ firmware on simavr, UART on a pty."
    )
    p.add_argument("--pty", required=True, help="path of the symlink to create for the pty")
    p.add_argument(
        "--no-world", dest="world", action="store_false", help="no plant: sensors stay as set"
    )
    p.add_argument(
        "--plant",
        choices=["auto", "frem", "structure"],
        default="auto",
        help="finger plant ('auto': the structure)",
    )
    p.add_argument("--boot-ms", type=int, default=300, help="bootloader time after each reset [ms]")
    p.add_argument(
        "--duration", type=float, default=0.0, help="stop after this many seconds (0: Ctrl-C)"
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.boot_ms < 0 or args.duration < 0:
        print("finray-avr-rig: error: --boot-ms and --duration must be >= 0", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        harness = AvrHarness(args.pty, boot_ms=args.boot_ms)
    except AvrHarnessError as err:
        print(f"finray-avr-rig: error: {err}", file=sys.stderr)
        return 1
    world = None
    with harness:
        if args.world:
            from finray_sim.config import SimConfig
            from finray_sim.plants import make_plant

            config = SimConfig(plant=args.plant)
            from .world import AvrWorld

            world = AvrWorld(harness, config, make_plant(config)).start()
        print(f"finray-avr-rig: serving {args.pty} (firmware {harness.build.elf})", flush=True)
        t_end = time.monotonic() + args.duration if args.duration > 0 else float("inf")
        while not stop.is_set() and time.monotonic() < t_end and harness.running:
            stop.wait(0.2)
        if world is not None:
            world.stop()
        alive = harness.running
        status = harness.stop()
    if not alive:
        print(f"finray-avr-rig: error: the harness exited ({status})", file=sys.stderr)
        return 1
    print(f"finray-avr-rig: stopped (harness exit {status})", flush=True)
    return 0 if status == 0 else 1
