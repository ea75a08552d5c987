"""What the benchmarks say about the machine they ran on (shared by benchmarks/bench_*.py)."""

from __future__ import annotations

import platform
from pathlib import Path


def cpu_name() -> str:
    """The CPU model from /proc/cpuinfo (``platform.processor()`` is often empty on Linux)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


#: Source trees of the ament_python packages, in the Makefile's ACTIVATE order.
SOURCE_PACKAGES = (
    "finray_common",
    "finray_bag",
    "finray_design",
    "finray_model",
    "finray_driver",
    "finray_tracker",
    "finray_sim",
    "finray_bringup",
)
