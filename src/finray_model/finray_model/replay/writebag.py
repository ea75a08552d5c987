"""Write a copy of a bag with the offline model topics added (``finray-replay --write-bag``).

Every message of the input is copied raw (same topic, type, definition, hash and QoS), except
the input's own ``/finray/model/*`` topics, which the offline estimates replace; then the model
topics are written as the live node would have published them, one of each per DAQ sample:
``/finray/model/estimate`` (ModelEstimate), ``/finray/model/joint_states`` (JointState
joint_1..joint_N) and ``/finray/model/contact_wrench`` (WrenchStamped in ``finray_base``).
Where a fused estimate exists for a sample it is written instead of the sensorless one.
Messages are written in timestamp order; the new ones at their input sample's stamp.
"""
from __future__ import annotations

import heapq
import shutil
from pathlib import Path
from typing import Iterable, Iterator

from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

from finray_model.bagtypes import suite_typestore
from finray_model.convert import estimate_to_fields, joint_state_fields, to_rosbags, wrench_fields
from finray_model.estimator import Estimate
from finray_model.replay.errors import ReplayError
from finray_model.replay.reader import BagReader

__all__ = ["MODEL_TOPICS", "write_model_bag", "looks_like_bag", "remove_bag"]

#: The model node's topics and their types.
MODEL_TOPICS = {
    "/finray/model/estimate": "finray_interfaces/msg/ModelEstimate",
    "/finray/model/joint_states": "sensor_msgs/msg/JointState",
    "/finray/model/contact_wrench": "geometry_msgs/msg/WrenchStamped",
}
_STORAGES = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}


def looks_like_bag(path: Path) -> bool:
    """A rosbag2 directory (metadata.yaml or a single storage file inside) or an empty directory."""
    if not path.is_dir():
        return False
    names = [p.name for p in path.iterdir()]
    return not names or "metadata.yaml" in names or any(n.endswith((".db3", ".mcap")) for n in names)


def remove_bag(path: Path) -> None:
    """Delete an existing bag directory for ``--force``; refuses anything that is not a bag."""
    if not path.exists():
        return
    if not looks_like_bag(path):
        raise ReplayError(f"{path} exists and is not a bag; refusing to delete it even with --force")
    shutil.rmtree(path)


def merge_estimates(primary: list[Estimate], fused: list[Estimate] | None) -> list[Estimate]:
    """One estimate per input sample: the fused one where there is one, else the primary."""
    if not fused:
        return list(primary)
    by_seq = {(e.stamp_ns, e.input_seq): e for e in fused}
    out = [by_seq.pop((e.stamp_ns, e.input_seq), e) for e in primary]
    out.extend(by_seq.values())  # fused samples the primary pass skipped (every > 1)
    out.sort(key=lambda e: e.stamp_ns)
    return out


def _model_messages(store, estimates: Iterable[Estimate]) -> Iterator[tuple[int, str, bytes]]:
    for est in estimates:
        for topic, fields in (("/finray/model/estimate", estimate_to_fields(est)),
                              ("/finray/model/joint_states", joint_state_fields(est)),
                              ("/finray/model/contact_wrench", wrench_fields(est))):
            typ = MODEL_TOPICS[topic]
            yield est.stamp_ns, topic, bytes(store.serialize_cdr(to_rosbags(store, typ, fields), typ))


def write_model_bag(bag: BagReader, out: str | Path, estimates: list[Estimate], *,
                    storage: str | None = None, force: bool = False) -> dict[str, int]:
    """Copy ``bag`` to ``out`` with the model topics from ``estimates`` (module docstring).

    Returns the number of messages written per topic.

    Raises:
        ReplayError: ``out`` exists (without ``force``), is the input bag, or writing failed.
    """
    out = Path(out)
    if out.resolve() == Path(bag.path).resolve():
        raise ReplayError(f"--write-bag {out} is the input bag itself")
    if out.exists():
        if not force:
            raise ReplayError(f"{out} exists; not overwriting it without --force")
        remove_bag(out)
    storage = storage or bag.storage
    if storage not in _STORAGES:
        raise ReplayError(f"unknown storage {storage!r}; choose one of {sorted(_STORAGES)}")
    store = suite_typestore()
    counts: dict[str, int] = {}
    keep = [c for c in bag.connections() if c.topic not in MODEL_TOPICS]
    try:
        with Writer(out, version=9, storage_plugin=_STORAGES[storage]) as writer:
            conns = {}
            for c in keep:
                if (c.topic, c.msgtype) in conns:
                    continue
                has_def = c.msgdef.format != MessageDefinitionFormat.NONE and c.msgdef.data and c.digest
                kwargs = ({"msgdef": c.msgdef.data, "rihs01": c.digest} if has_def
                          else {"typestore": bag.typestore})
                conns[(c.topic, c.msgtype)] = writer.add_connection(
                    c.topic, c.msgtype, offered_qos_profiles=list(getattr(c.ext, "offered_qos_profiles", [])),
                    **kwargs)
            for topic, typ in MODEL_TOPICS.items():
                conns[(topic, typ)] = writer.add_connection(topic, typ, typestore=store)
            old = ((stamp, conn.topic, conn.msgtype, data) for conn, stamp, data in bag.raw_messages(
                [c.topic for c in keep]))
            new = ((stamp, topic, MODEL_TOPICS[topic], data) for stamp, topic, data in _model_messages(store, estimates))
            for stamp, topic, typ, data in heapq.merge(old, new, key=lambda m: m[0]):
                writer.write(conns[(topic, typ)], int(stamp), data)
                counts[topic] = counts.get(topic, 0) + 1
    except WriterError as err:
        raise ReplayError(f"cannot write {out}: {err}") from None
    return counts
