"""The rosbags typestore with the finray_interfaces messages."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from finray_tracker.bagtypes import finray_typestore, interfaces_msg_dir, register_finray_types, time_fields
from finray_tracker.errors import TrackerError

ROOT = Path(__file__).resolve().parents[2]
NAMES = ["DaqSample", "ModelEstimate", "TrackedMarker", "TrackedMarkers"]


def test_registers_all_interfaces():
    ts = finray_typestore()
    for n in NAMES:
        assert f"finray_interfaces/msg/{n}" in ts.types
    assert interfaces_msg_dir() == ROOT / "src" / "finray_interfaces" / "msg"
    assert ts.types["finray_interfaces/msg/DaqSample"].STATUS_WATCHDOG_STOP == 4


def test_tracked_markers_cdr_round_trip():
    ts = finray_typestore()
    T = ts.types
    hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](**time_fields(1_700_000_000_123_456_789)),
                                   frame_id="finray_base")
    markers = [T["finray_interfaces/msg/TrackedMarker"](id=f"dot{k}", index=k, visible=k != 2, confidence=0.5 * k,
                                                         u=1.5 * k, v=float("nan") if k == 2 else 2.0, x=0.01 * k, y=-0.002)
               for k in range(3)]
    msg = T["finray_interfaces/msg/TrackedMarkers"](header=hdr, image_frame_id="finray_camera", frame_index=42,
                                                    num_expected=3, num_visible=2, markers=markers)
    raw = ts.serialize_cdr(msg, "finray_interfaces/msg/TrackedMarkers")
    back = ts.deserialize_cdr(raw, "finray_interfaces/msg/TrackedMarkers")
    assert back.header.stamp.sec == 1_700_000_000 and back.header.stamp.nanosec == 123_456_789
    assert [m.id for m in back.markers] == ["dot0", "dot1", "dot2"]
    assert back.markers[2].visible is False and np.isnan(back.markers[2].v)
    assert back.markers[1].x == pytest.approx(0.01) and back.num_visible == 2


def test_type_hashes_match_the_generated_interfaces():
    """rosidl's type hashes (written by colcon build) equal rosbags' for the same definitions."""
    share = ROOT / "install" / "finray_interfaces" / "share" / "finray_interfaces" / "msg"
    if not share.is_dir():
        pytest.skip("finray_interfaces not built (make build)")
    ts = finray_typestore()
    for n in NAMES:
        desc = json.loads((share / f"{n}.json").read_text())
        want = next(h["hash_string"] for h in desc["type_hashes"] if h["type_name"] == f"finray_interfaces/msg/{n}")
        assert ts.hash_rihs01(f"finray_interfaces/msg/{n}") == want


def test_bad_msg_dir(tmp_path):
    from rosbags.typesys import Stores, get_typestore
    with pytest.raises(TrackerError, match="no .msg files"):
        register_finray_types(get_typestore(Stores.ROS2_JAZZY), tmp_path)
    (tmp_path / "Broken.msg").write_text("float64[ x\n")
    with pytest.raises(TrackerError, match="Broken.msg"):
        register_finray_types(get_typestore(Stores.ROS2_JAZZY), tmp_path)
