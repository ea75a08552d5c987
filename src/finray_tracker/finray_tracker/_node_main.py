"""The shared ``main`` of the tracker package's nodes (the ros2/examples pattern)."""
from __future__ import annotations

import signal
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.node import Node

from .errors import TrackerError


def run_node(factory: Callable[[], Node], name: str, args=None) -> None:
    """Initialise rclpy, build the node with ``factory()`` and spin it until shutdown.

    SIGINT and SIGTERM (Ctrl-C, ``docker stop``) end quietly with status 0: they only set a flag
    that the spin loop checks every 0.1 s. An external shutdown exits with status 1; a
    :class:`TrackerError` (bad parameters or files) is printed as ``"<name>: <message>"`` on
    stderr and exits with 1. The node is destroyed and rclpy shut down in every case.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    node = None
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        if not stop:
            sys.exit(1)
    except ExternalShutdownException:
        sys.exit(1)
    except TrackerError as err:
        print(f"{name}: {err}", file=sys.stderr)
        sys.exit(1)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
