"""A rosbags typestore that knows the finray_interfaces messages (shared helper).

rosbags ships the standard ROS 2 Jazzy types; the custom ``finray_interfaces/msg/*`` types are
registered here from their ``.msg`` definitions (the source tree's
``src/finray_interfaces/msg``, or the installed share directory), so bags written or read by
finray tools carry the same definitions as the live system.  Used by the offline tracker and
by the replay tools::

    from finray_tracker.bagtypes import finray_typestore
    ts = finray_typestore()
    Msg = ts.types["finray_interfaces/msg/TrackedMarkers"]
"""
from __future__ import annotations

from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .errors import TrackerError

__all__ = ["interfaces_msg_dir", "register_finray_types", "finray_typestore", "time_fields", "FINRAY_PACKAGE"]

FINRAY_PACKAGE = "finray_interfaces"


def interfaces_msg_dir() -> Path:
    """Directory holding the finray_interfaces ``.msg`` files (source tree first, then install)."""
    src = Path(__file__).resolve().parents[2] / FINRAY_PACKAGE / "msg"
    if src.is_dir():
        return src
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory(FINRAY_PACKAGE)) / "msg"
        if share.is_dir():
            return share
    except Exception:  # noqa: BLE001 - no ament index
        pass
    raise TrackerError(f"cannot find the {FINRAY_PACKAGE} .msg files (looked in {src} and the ament index)")


def register_finray_types(typestore: Typestore, msg_dir: str | Path | None = None) -> list[str]:
    """Register every ``<msg_dir>/*.msg`` as ``finray_interfaces/msg/<Name>``; returns the names."""
    msg_dir = Path(msg_dir) if msg_dir is not None else interfaces_msg_dir()
    files = sorted(msg_dir.glob("*.msg"))
    if not files:
        raise TrackerError(f"no .msg files in {msg_dir}")
    types = {}
    for f in files:
        name = f"{FINRAY_PACKAGE}/msg/{f.stem}"
        try:
            types.update(get_types_from_msg(f.read_text(), name))
        except Exception as err:  # noqa: BLE001 - rosbags raises its own parser errors
            raise TrackerError(f"Could not parse message definition {f}: {err}") from None
    typestore.register(types)
    return sorted(types)


def finray_typestore(msg_dir: str | Path | None = None, store: Stores = Stores.ROS2_JAZZY) -> Typestore:
    """A fresh typestore: the ROS 2 Jazzy types plus finray_interfaces."""
    ts = get_typestore(store)
    register_finray_types(ts, msg_dir)
    return ts


def time_fields(stamp_ns: int) -> dict[str, int]:
    """``builtin_interfaces/Time`` fields of a stamp in nanoseconds."""
    stamp_ns = int(stamp_ns)
    return {"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000}
