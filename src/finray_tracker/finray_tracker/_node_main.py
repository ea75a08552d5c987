"""The shared ``main`` of the tracker package's nodes (the ros2/examples pattern)."""
from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from .errors import TrackerError


def run_node(factory: Callable[[], Node], name: str, args=None) -> None:
    """Initialise rclpy, build the node with ``factory()`` and spin it until shutdown.

    SIGINT and SIGTERM (Ctrl-C, ``docker stop``) end quietly with status 0: rclpy's handlers end
    the spin with KeyboardInterrupt or ExternalShutdownException (the ros2/examples idiom). A
    :class:`TrackerError` (bad parameters or files) is printed as ``"<name>: <message>"`` on
    stderr and exits with 1. The node is destroyed and rclpy shut down in every case.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except TrackerError as err:
        print(f"{name}: {err}", file=sys.stderr)
        sys.exit(1)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
