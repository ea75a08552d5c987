"""The simulated world: the simulated DAQ board on a pty and a virtual camera, in one process.

One plant is the "true finger" of the simulation. The simulated board
(:class:`finray_sim.pty_server.SimRig`) serves its motor current, encoder and load-cell readings
on a pseudo-terminal in the firmware's protocol, so the driver node cannot tell it from the
Arduino; the virtual camera (:class:`finray_sim.virtual_camera_node.VirtualCameraNode`) renders
the same finger at 60 fps, so the tracker sees what the load cell feels. The plant is built from
the scene YAML the model node also reads: ``--plant structure`` (default) is the structural
finger the scene's ``structure:`` block names (finray_design; the camera draws its walls, ribs
and markers from ``SimRig.pose``), ``--plant frem`` the scene's own FREM chain against its plane
contact (the estimator's own model: the camera draws the chain from its joint angles).

The host node ``finray_sim_world`` shows its command-line configuration as read-only parameters
(``scene``, ``plant``, ``link``, ``rate``, ``experiment``, ``seed``): the rig is built before the
node, so none of them can change while it runs.  The camera's parameters are the virtual camera
node's.

Run: ``python -m finray_sim.sim_world --link RUN_DIR/tty --experiment`` (Ctrl-C stops).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter

from finray_common.node_main import run_node
from finray_common.parameters import declare
from finray_model.frem.loads import FremError, PlaneContact
from finray_model.frem.scene import load_scene

from .config import FaultConfig, SimConfig
from .errors import SimError
from .plants import FremPlant, Plant, structure_plant_from_scene
from .pty_server import SimRig
from .virtual_camera_node import VirtualCameraNode

__all__ = ["SimWorldError", "build_rig", "main"]

#: The simulated world's errors are the package's (kept under its old name for callers).
SimWorldError = SimError


def build_rig(
    scene: str = "load_cell_test",
    *,
    link: str | Path,
    rate_hz: int = 1000,
    seed: int | None = None,
    faults: FaultConfig | None = None,
    plant: str = "structure",
    cache_dir: str | Path | None = None,
) -> SimRig:
    """The simulated board and its plant: ``plant='structure'`` the structure ``scene`` names
    (its table cached under ``cache_dir``, default finray_sim.structure_cache), ``'frem'`` the
    scene's chain and its plane contact.

    Returns a (not yet started) :class:`~finray_sim.pty_server.SimRig`.

    Raises:
        SimError: unknown plant, a scene that cannot be read or lacks what the plant needs.
    """
    if plant not in ("frem", "structure"):
        raise SimError(f"plant must be 'frem' or 'structure', got {plant!r}")
    try:
        sc = load_scene(scene)
    except (FremError, OSError) as err:
        raise SimError(f"cannot load scene {scene!r}: {err}") from None
    planes = [c for c in sc.contacts if isinstance(c, PlaneContact)]
    if len(planes) != 1 or tuple(planes[0].normal) != (0.0, -1.0):
        raise SimError(
            f"scene {sc.name!r} must have exactly one load-cell plane with normal "
            f"(0, -1) for the simulated rig; it has {len(planes)} plane contact(s)"
        )
    plane = planes[0]
    x0 = sc.chain.point_on_link(np.zeros(sc.chain.n), plane.link, plane.offset)
    gap = float(plane.point[1] - x0[1])
    config = SimConfig(
        rate_hz=rate_hz,
        seed=seed,
        plant=plant,
        scene=str(scene),
        cache_dir=None if cache_dir is None else str(cache_dir),
        contact_link=plane.link,
        contact_offset=plane.offset,
        cell_gap=gap,
        faults=faults or FaultConfig(),
    )
    finger: Plant = (
        structure_plant_from_scene(scene, cache_dir=cache_dir)
        if plant == "structure"
        else FremPlant(sc.chain, link=plane.link, offset=plane.offset, gap=gap)
    )
    return SimRig(config, link=link, plant=finger)


def _parse(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    p = argparse.ArgumentParser(prog="sim_world", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--link", required=True, help="path of the symlink to the simulated board's pty")
    p.add_argument(
        "--scene",
        default="load_cell_test",
        help="scene YAML (path or shipped name) of the true finger",
    )
    p.add_argument(
        "--plant",
        choices=["structure", "frem"],
        default="structure",
        help="the true finger: 'structure' (default), the finray_design structure the scene "
        "names; 'frem', the scene's own FREM chain (the estimator's model)",
    )
    p.add_argument("--rate", type=int, default=1000, help="DAQ sample rate [Hz]")
    p.add_argument(
        "--experiment",
        action="store_true",
        help="run the paper's torque programme (ramps to 0.4944 N m and holds), repeating",
    )
    p.add_argument("--no-camera", action="store_true", help="do not run the virtual camera")
    p.add_argument("--camera-rate", type=float, default=60.0, help="virtual camera frame rate [Hz]")
    p.add_argument(
        "--camera-noise", type=float, default=2.0, help="virtual camera sensor noise [grey levels]"
    )
    p.add_argument("--seed", type=int, default=None, help="noise seed (rig and camera)")
    return p.parse_known_args(list(argv))


def _host_node(rig: SimRig, args: argparse.Namespace) -> Node:
    host = Node("finray_sim_world")
    shown = {
        "scene": (str(args.scene), "scene of the true finger (--scene)"),
        "plant": (str(args.plant), "the true finger: structure or frem (--plant)"),
        "link": (str(args.link), "symlink to the simulated board's pty (--link)"),
        "rate": (int(args.rate), "DAQ sample rate [Hz] (--rate)"),
        "experiment": (bool(args.experiment), "the paper's torque programme, repeating"),
        "seed": (-1 if args.seed is None else int(args.seed), "noise seed; -1: random (--seed)"),
    }
    for name, (value, description) in shown.items():
        got = declare(host, name, value, description, error=SimError)
        if got != value:
            raise SimError(f"parameter {name} is set from the command line (--{name}), not -p")
    if args.experiment:

        def keep_experiment_running() -> None:
            state = rig.state()
            if not state.experiment_active and not state.booting and state.connected:
                rig.start_experiment()

        host.create_timer(0.1, keep_experiment_running)
    return host


def main(argv: list[str] | None = None) -> int:
    """``sim_world``: serve the rig and run the virtual camera until SIGINT/SIGTERM (exit 0)."""
    args, ros_args = _parse(sys.argv[1:] if argv is None else argv)
    try:
        rig = build_rig(
            args.scene, link=args.link, rate_hz=args.rate, seed=args.seed, plant=args.plant
        )
    except SimError as err:
        print(f"sim_world: {err}", file=sys.stderr)
        return 2

    def camera(host: Node) -> list[Node]:
        if args.no_camera:
            return []
        overrides = [
            Parameter("rate", value=float(args.camera_rate)),
            Parameter("noise_sigma", value=float(args.camera_noise)),
            Parameter("seed", value=int(args.seed or 0)),
        ]
        if rig.plant.name == "structure":  # the deformed walls, ribs and markers
            return [VirtualCameraNode(pose_source=rig.pose, parameter_overrides=overrides)]
        return [VirtualCameraNode(lambda: rig.state().theta, parameter_overrides=overrides)]

    with rig:
        print(
            f"sim_world: simulated board on {rig.port} ({args.rate} Hz, plant {rig.plant.name})",
            flush=True,
        )
        status = run_node(
            lambda: _host_node(rig, args),
            "sim_world",
            ["sim_world", *ros_args],
            extra_nodes=camera,
        )
    stats = rig.stats
    print(f"sim_world: sent {stats.frames_sent} frames, {stats.banners_sent} banners", flush=True)
    return status


if __name__ == "__main__":
    sys.exit(main())
