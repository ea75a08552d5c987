"""The simulated world: the simulated DAQ board on a pty and a virtual camera, in one process.

One FREM plant is the "true finger" of the simulation. The simulated board
(:class:`finray_driver.simrig.SimRig`) serves its motor current, encoder and load-cell readings on a
pseudo-terminal in the firmware's protocol, so the driver node cannot tell it from the Arduino; the
virtual camera (:class:`finray_tracker.virtual_camera_node.VirtualCameraNode`) renders the same
finger at 60 fps from the plant's current joint angles, so the tracker sees what the load cell
feels. The plant is built from the scene YAML the model node also reads (the true finger is the
scene's chain, the load cell the scene's plane contact).

Run: ``python -m finray_bringup.sim_world --link /tmp/finray/tty --experiment`` (Ctrl-C stops).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

__all__ = ["build_rig", "main"]


class SimWorldError(RuntimeError):
    """Bad simulated-world settings (scene without a load-cell plane, bad rate, ...)."""


def build_rig(scene: str = "load_cell_test", *, link: str | Path, rate_hz: int = 1000, seed: int | None = None,
              faults=None):
    """The simulated board, its plant built from ``scene``'s chain and its plane contact.

    Returns a (not yet started) :class:`finray_driver.simrig.SimRig`.
    """
    from finray_driver.errors import DriverError
    from finray_driver.simrig import FaultConfig, FremPlant, SimConfig, SimRig
    from finray_model.frem.loads import FremError, PlaneContact
    from finray_model.frem.scene import load_scene

    try:
        sc = load_scene(scene)
    except (FremError, OSError) as err:
        raise SimWorldError(f"cannot load scene {scene!r}: {err}") from None
    planes = [c for c in sc.contacts if isinstance(c, PlaneContact)]
    if len(planes) != 1 or tuple(planes[0].normal) != (0.0, -1.0):
        raise SimWorldError(f"scene {sc.name!r} must have exactly one load-cell plane with normal (0, -1) "
                            f"for the simulated rig; it has {len(planes)} plane contact(s)")
    plane = planes[0]
    x0 = sc.chain.point_on_link(np.zeros(sc.chain.n), plane.link, plane.offset)
    gap = float(plane.point[1] - x0[1])
    try:
        config = SimConfig(rate_hz=rate_hz, seed=seed, contact_link=plane.link, contact_offset=plane.offset,
                           cell_gap=gap, faults=faults or FaultConfig())
        plant = FremPlant(sc.chain, link=plane.link, offset=plane.offset, gap=gap)
        return SimRig(config, link=link, plant=plant)
    except DriverError as err:
        raise SimWorldError(str(err)) from None


def _parse(argv):
    p = argparse.ArgumentParser(prog="sim_world", description=__doc__.split("\n\n")[0])
    p.add_argument("--link", required=True, help="path of the symlink to the simulated board's pty")
    p.add_argument("--scene", default="load_cell_test", help="scene YAML (path or shipped name) of the true finger")
    p.add_argument("--rate", type=int, default=1000, help="DAQ sample rate [Hz]")
    p.add_argument("--experiment", action="store_true",
                   help="run the paper's torque programme (ramps to 0.4944 N m and holds), repeating")
    p.add_argument("--no-camera", action="store_true", help="do not run the virtual camera")
    p.add_argument("--camera-rate", type=float, default=60.0, help="virtual camera frame rate [Hz]")
    p.add_argument("--camera-noise", type=float, default=2.0, help="virtual camera sensor noise [grey levels]")
    p.add_argument("--seed", type=int, default=None, help="noise seed (rig and camera)")
    return p.parse_known_args(argv)


def main(argv: list[str] | None = None) -> int:
    args, ros_args = _parse(sys.argv[1:] if argv is None else argv)
    try:
        rig = build_rig(args.scene, link=args.link, rate_hz=args.rate, seed=args.seed)
    except SimWorldError as err:
        print(f"sim_world: error: {err}", file=sys.stderr)
        return 2

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node

    rclpy.init(args=["sim_world", *ros_args])
    nodes: list[Node] = []
    try:
        with rig:
            print(f"sim_world: simulated board on {rig.port} ({args.rate} Hz, plant {rig.plant.name})", flush=True)
            host = Node("finray_sim_world")
            nodes.append(host)
            if args.experiment:
                def keep_experiment_running() -> None:
                    state = rig.state()
                    if not state.experiment_active and not state.booting and state.connected:
                        rig.start_experiment()
                host.create_timer(0.1, keep_experiment_running)
            if not args.no_camera:
                from rclpy.parameter import Parameter

                from finray_tracker.virtual_camera_node import VirtualCameraNode
                overrides = [Parameter("rate", value=float(args.camera_rate)),
                             Parameter("noise_sigma", value=float(args.camera_noise)),
                             Parameter("seed", value=int(args.seed or 0))]
                nodes.append(VirtualCameraNode(lambda: rig.state().theta, parameter_overrides=overrides))
            executor = SingleThreadedExecutor()
            for node in nodes:
                executor.add_node(node)
            try:
                executor.spin()
            except (KeyboardInterrupt, ExternalShutdownException):  # SIGINT / SIGTERM: a normal end
                pass
        stats = rig.stats
        print(f"sim_world: sent {stats.frames_sent} frames, {stats.banners_sent} banners", flush=True)
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
