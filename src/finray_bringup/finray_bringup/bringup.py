"""``finray-bringup``: start the whole finray suite with one command.

Simulated rig (default) or the real Arduino, the driver, the virtual or a real camera, the tracker,
the FREM model and a recorder, each node in its own process, supervised by
:class:`finray_bringup.supervisor.Supervisor`: Ctrl-C (or ``--duration``) stops the producers
first and the recorder last, so every message already published reaches the bag.

    finray-bringup                                  # simulated rig + virtual camera, until Ctrl-C
    finray-bringup --duration 20 --record out/run   # ... for 20 s, recorded to a bag
    finray-bringup --plant frem                     # the simulated finger is the FREM itself
    finray-bringup --rig avr --camera none --duration 10   # real firmware on simavr (make firmware)
    finray-bringup --rig serial --port /dev/ttyACM0 --camera /dev/video0 --record bags/run1

On the lab PC ``ros2 launch finray_bringup finray.launch.py`` starts the same nodes with the
standard launch system.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from finray_bringup.supervisor import ProcessSpec, Supervisor
from finray_common.run_dir import make_run_dir
from finray_model.frem.errors import FremError
from finray_model.frem_source import FREM_SOURCES, load_frem_source

__all__ = ["SUITE_TOPICS", "SuiteOptions", "main", "suite_specs"]

#: The topics the recorder writes (every topic of the suite; image topics only with
#: --record-images).
SUITE_TOPICS = [
    "/finray/daq",
    "/finray/motor/joint_states",
    "/finray/load_cell/wrench",
    "/finray/motor/command",
    "/finray/tracker/markers",
    "/finray/tracker/joint_states",
    "/finray/model/estimate",
    "/finray/model/joint_states",
    "/finray/model/contact_wrench",
    "/diagnostics",
]
IMAGE_TOPICS = ["/finray/camera/image_raw", "/finray/camera/camera_info"]
#: Seconds between the driver's start and the simulated board's first sample: DDS discovery on a
#: loaded 2-core machine took up to ~1.5 s to match a new publisher with running subscribers.
DISCOVERY_SETTLE = 2.0


@dataclass
class SuiteOptions:
    """What to run (see ``finray-bringup --help`` for each option's meaning)."""

    rig: str = "sim"
    port: str | None = None
    scene: str = "load_cell_test"
    plant: str = "structure"
    camera: str = "virtual"
    experiment: bool = True
    tracker: bool = True
    model: bool = True
    record: Path | None = None
    storage: str = "sqlite3"
    flush_period: float = 1.0
    record_images: bool = False
    run_dir: Path | None = None
    seed: int | None = None
    cpu_dma_latency: int = -1  # the model node's PM QoS request [us]; -1: none (docs/realtime.md)
    realtime_priority: int = 0  # the model node's SCHED_FIFO priority; 0: normal scheduling
    frem_source: str = "scene"  # the model node's FREM parameters: scene | fitted | coupled


def config_file(name: str) -> Path:
    """A file of finray_bringup/config: from the source tree, else the installed share directory."""
    here = Path(__file__).resolve().parent.parent / "config" / name
    if here.is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory("finray_bringup")) / "config" / name
    except (ImportError, LookupError):
        installed = here
    return installed


def dds_environment() -> dict[str, str]:
    """Environment for the children: the suite's Fast DDS profile unless the user set one."""
    if "FASTRTPS_DEFAULT_PROFILES_FILE" in os.environ:
        return {}
    profile = config_file("fastdds.xml")
    return {"FASTRTPS_DEFAULT_PROFILES_FILE": str(profile)} if profile.is_file() else {}


def _py(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


def suite_specs(opts: SuiteOptions, run_dir: Path) -> list[ProcessSpec]:
    """The processes of the suite, in start order (pure: builds command lines only)."""
    logs = run_dir / "logs"
    specs: list[ProcessSpec] = []
    if opts.record is not None:
        topics = SUITE_TOPICS + (IMAGE_TOPICS if opts.record_images else [])
        specs.append(
            ProcessSpec(
                "recorder",
                _py(
                    "finray_bag.recorder",
                    "-o",
                    str(opts.record),
                    "-s",
                    opts.storage,
                    "--flush-period",
                    f"{opts.flush_period:g}",
                    *topics,
                ),
                stop_last=True,
                log=logs / "recorder.log",
                ready=lambda: _log_has(logs / "recorder.log", "recording to"),
            )
        )
    # Start order: consumers first (so they are subscribed when data flows), producers last; the
    # supervisor stops in reverse order, so the board and camera stop first and the model and the
    # tracker still process what is in flight before the recorder closes the bag.
    if opts.model:
        realtime = []
        if opts.cpu_dma_latency != -1:
            realtime += ["-p", f"cpu_dma_latency:={opts.cpu_dma_latency}"]
        if opts.realtime_priority:
            realtime += ["-p", f"realtime_priority:={opts.realtime_priority}"]
        specs.append(
            ProcessSpec(
                "model",
                _py(
                    "finray_model.model_node",
                    "--ros-args",
                    "-p",
                    f"scene:={opts.scene}",
                    "-p",
                    f"frem_source:={opts.frem_source}",
                    *realtime,
                ),
                log=logs / "model.log",
                ready_timeout=120.0,
                ready=lambda: _log_has(logs / "model.log", "ready: one estimate per"),
            )
        )
    if opts.tracker and opts.camera != "none":
        if opts.camera == "virtual":
            source = ["-p", "source:=topic"]
        elif os.path.isfile(opts.camera):
            source = ["-p", "source:=file", "-p", f"video_file:={opts.camera}"]
        else:
            source = ["-p", "source:=device", "-p", f"device:={opts.camera}"]
        specs.append(
            ProcessSpec(
                "tracker",
                _py("finray_tracker.tracker_node", "--ros-args", *source),
                log=logs / "tracker.log",
            )
        )
    # The driver starts before the simulated board's pty exists (it retries the port), so DDS
    # discovery matches its publishers with the model and the recorder before the first sample;
    # on the real board the bootloader's reset after opening the port gives the same time.
    simulated = opts.rig in ("sim", "avr")
    port = str(run_dir / "tty") if simulated else (opts.port or "/dev/ttyACM0")
    specs.append(
        ProcessSpec(
            "driver",
            _py("finray_driver.driver_node", "--ros-args", "-p", f"port:={port}"),
            log=logs / "driver.log",
            ready_timeout=60.0,
            ready=lambda: _log_has(logs / "driver.log", "reading "),
            settle=DISCOVERY_SETTLE if simulated else 0.0,
        )
    )
    if opts.rig == "sim":
        world = ["--link", port, "--scene", opts.scene, "--plant", opts.plant]
        if opts.experiment:
            world.append("--experiment")
        if opts.camera != "virtual":
            world.append("--no-camera")
        if opts.seed is not None:
            world += ["--seed", str(opts.seed)]
        specs.append(
            ProcessSpec(
                "sim_world",
                _py("finray_sim.sim_world", *world),
                log=logs / "sim_world.log",
                ready_timeout=120.0,
                ready=lambda: os.path.exists(port),
            )
        )
    elif opts.rig == "avr":  # the real firmware on simavr; the plant drives its sensors (no camera)
        specs.append(
            ProcessSpec(
                "avr_rig",
                _py("finray_sim.avr", "--pty", port, "--plant", opts.plant),
                log=logs / "avr_rig.log",
                ready_timeout=120.0,
                ready=lambda: os.path.exists(port),
            )
        )
    env = dds_environment()
    for spec in specs:
        spec.env.update(env)
    return specs


def _log_has(path: Path, text: str) -> bool:
    try:
        return text in path.read_text(errors="replace")
    except OSError:
        return False


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="finray-bringup",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Logs of every node go to RUN_DIR/logs/<node>.log.",
    )
    p.add_argument(
        "--rig",
        choices=["sim", "avr", "serial"],
        default="sim",
        help="'sim': the simulated board on a pty (default); 'avr': the real firmware on a "
        "simulated ATmega328P (simavr, `make firmware`), sensors from the plant, no camera; "
        "'serial': the real Arduino on --port",
    )
    p.add_argument(
        "--port",
        default=None,
        help="serial device of the real board (--rig serial; default /dev/ttyACM0)",
    )
    p.add_argument(
        "--scene",
        default="load_cell_test",
        help="scene YAML (path, or name of a shipped scene) for the model and the simulated finger",
    )
    p.add_argument(
        "--frem-source",
        choices=FREM_SOURCES,
        default="scene",
        help="where the model node's FREM parameters come from: 'scene' (as written: the "
        "parabolic law), 'fitted' (the scene's 'fitted:' file, fitted from its structure) or "
        "'coupled' (its 'fitted_coupled:' file: coupled joint stiffness, quasi-static only)",
    )
    p.add_argument(
        "--plant",
        choices=["structure", "frem"],
        default="structure",
        help="simulated rigs: the true finger, 'structure' (default: the finray_design structure "
        "the scene names) or 'frem' (the scene's own FREM chain, the estimator's model)",
    )
    p.add_argument(
        "--camera",
        default="virtual",
        help="'virtual' (rendered from the simulated finger; default), 'none', a video device "
        "(index or /dev/videoN) or a video file",
    )
    p.add_argument(
        "--no-experiment",
        dest="experiment",
        action="store_false",
        help="simulated rig: do not run the scripted torque programme "
        "(ramps and holds to 0.4944 N m)",
    )
    p.add_argument(
        "--no-tracker", dest="tracker", action="store_false", help="do not run the tracker"
    )
    p.add_argument(
        "--no-model", dest="model", action="store_false", help="do not run the FREM model node"
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="stop after this many seconds (default: Ctrl-C)",
    )
    p.add_argument(
        "--record", type=Path, default=None, help="record every suite topic to this bag directory"
    )
    p.add_argument(
        "--storage", choices=["sqlite3", "mcap"], default="sqlite3", help="bag storage plugin"
    )
    p.add_argument(
        "--flush-period",
        type=float,
        default=1.0,
        help="recorder: what was received longer ago than this survives a crash [s]",
    )
    p.add_argument(
        "--record-images", action="store_true", help="also record the camera images (large)"
    )
    p.add_argument("--force", action="store_true", help="replace an existing --record bag")
    p.add_argument(
        "--run-dir",
        type=Path,
        default=None,
        help="where logs and the simulated pty go (default: a new finray-run-* directory "
        "under $XDG_RUNTIME_DIR or the temporary directory)",
    )
    p.add_argument(
        "--seed", type=int, default=None, help="noise seed of the simulated rig and camera"
    )
    p.add_argument(
        "--cpu-dma-latency",
        type=int,
        default=-1,
        metavar="US",
        help="the model node holds a PM QoS CPU latency request of US microseconds while it runs "
        "(0: the 1 kHz latency setting; needs write access to /dev/cpu_dma_latency, "
        "docs/realtime.md); default: none",
    )
    p.add_argument(
        "--realtime-priority",
        type=int,
        default=0,
        metavar="P",
        help="run the model node under SCHED_FIFO priority P "
        "(1..99; needs CAP_SYS_NICE or an rtprio limit); default: normal scheduling",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.duration is not None and args.duration <= 0:
        print("finray-bringup: error: --duration must be > 0", file=sys.stderr)
        return 2
    if not 0.01 <= args.flush_period <= 60.0:
        print("finray-bringup: error: --flush-period must be in [0.01, 60] s", file=sys.stderr)
        return 2
    if args.record is not None and args.record.exists():
        if not args.force:
            print(
                f"finray-bringup: error: {args.record} exists; use --force to replace it",
                file=sys.stderr,
            )
            return 2
        shutil.rmtree(args.record)
    if args.record is not None:
        args.record.parent.mkdir(parents=True, exist_ok=True)
    if args.model:  # a scene without a fitted file: say so now, not in the model node's log
        try:
            load_frem_source(args.scene, args.frem_source)
        except FremError as err:
            print(f"finray-bringup: error: {err}", file=sys.stderr)
            return 2
    run_dir = args.run_dir or make_run_dir()
    run_dir.mkdir(parents=True, exist_ok=True)
    opts = SuiteOptions(
        rig=args.rig,
        port=args.port,
        scene=args.scene,
        plant=args.plant,
        camera=args.camera,
        experiment=args.experiment,
        tracker=args.tracker,
        model=args.model,
        record=args.record,
        storage=args.storage,
        record_images=args.record_images,
        run_dir=run_dir,
        seed=args.seed,
        flush_period=args.flush_period,
        cpu_dma_latency=args.cpu_dma_latency,
        realtime_priority=args.realtime_priority,
        frem_source=args.frem_source,
    )
    specs = suite_specs(opts, run_dir)
    print(
        f"[bringup] {len(specs)} processes: {', '.join(s.name for s in specs)}; "
        f"logs in {run_dir / 'logs'}",
        file=sys.stderr,
        flush=True,
    )
    rc = Supervisor(specs, drain=1.0).run(duration=args.duration)
    if args.record is not None:
        print(f"[bringup] bag: {args.record}", file=sys.stderr, flush=True)
    return rc


if __name__ == "__main__":
    sys.exit(main())
