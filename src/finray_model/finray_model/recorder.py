"""Bag recorder for the finray suite: every suite topic to a rosbag2 bag, written with rosbags.

A ROS node that subscribes to topics *raw* (serialised CDR, never deserialised), with a QoS
matched to the publishers (reliable only if every publisher is reliable, transient-local only if
every publisher is), and writes the messages with ``rosbags.rosbag2.Writer`` in the Jazzy bag
format (version 9) to sqlite3 or mcap storage.  ``ros2 bag info/play`` on Jazzy reads the result.

- Topics: an explicit list, or by default every ``/finray/*`` topic plus ``/diagnostics``,
  discovered again every ``discovery_period`` seconds (topics that appear later are added).
- Bag timestamps are the receive times (as ``ros2 bag record``); the message headers keep the
  sample stamps.
- Writing happens on a writer thread fed by a queue, so a slow disk never stalls the executor.
  :meth:`BagRecorder.close` stops the subscriptions, writes everything still queued and closes
  the bag (metadata.yaml, mcap summary / sqlite3 commit).  ``finray-record`` catches SIGINT and
  SIGTERM itself, takes what DDS has already delivered, then closes: nothing received is lost,
  and the received and written counts are logged per topic.

Console script ``finray-record`` (:func:`main`)::

    finray-record -o run1 -s mcap -d 10            # 10 s, mcap, every /finray/* topic
    finray-record -o run2 /finray/daq /finray/tracker/joint_states
    finray-record --ros-args -p output:=run3 -p storage:=sqlite3 -p duration:=0.0
"""
from __future__ import annotations

import argparse
import importlib
import queue
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

from finray_model.bagtypes import suite_typestore
from finray_model.replay.errors import ReplayError

__all__ = ["BagRecorder", "TopicStats", "DEFAULT_TOPIC_PATTERN", "STORAGES", "main"]

#: Topics recorded when no explicit list is given: the suite's namespace and /diagnostics.
DEFAULT_TOPIC_PATTERN = r"^(/finray/.*|/diagnostics)$"
#: Storage plugins by name.
STORAGES = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
#: rosbag2 metadata version written (Jazzy writes and reads version 9).
BAG_VERSION = 9
_STOP = object()


@dataclass
class TopicStats:
    """Per-topic counters: messages taken from DDS and messages written to the bag."""

    msgtype: str
    received: int = 0
    written: int = 0


def _qos_time(duration) -> QosTime:
    ns = int(duration.nanoseconds)
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def _to_bag_qos(profile: QoSProfile) -> Qos:
    """rclpy QoS profile -> rosbags Qos (the enum values are the rmw ones on both sides)."""
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def _matched_qos(profiles: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """Subscription QoS compatible with every offered profile (as rosbag2's adaptive QoS)."""
    reliable = bool(profiles) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = bool(profiles) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _message_class(msgtype: str):
    """Python class of a ROS type name such as ``sensor_msgs/msg/JointState``."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def default_output(prefix: str = "finray") -> str:
    """``finray_YYYYmmdd_HHMMSS`` in the working directory (as ``ros2 bag record`` names bags)."""
    return f"{prefix}_{datetime.now():%Y%m%d_%H%M%S}"


class BagRecorder(Node):
    """Records topics raw into a rosbag2 bag (sqlite3 or mcap) with rosbags.

    Constructor arguments are the defaults of the node's parameters (``--ros-args -p`` wins).

    Args:
        output: bag directory to create (must not exist); default ``finray_<date>_<time>``.
        storage: ``"sqlite3"`` or ``"mcap"``.
        topics: topics to record; empty = every topic matching ``pattern``.
        pattern: regular expression for discovered topics (used when ``topics`` is empty).
        duration: stop after this many seconds (0 = until :meth:`close` / SIGINT).
        discovery_period: how often the graph is searched for new topics [s].
        depth: subscription history depth (large enough for 1 kHz bursts).
    """

    def __init__(
        self,
        output: str | Path | None = None,
        *,
        storage: str = "sqlite3",
        topics: Sequence[str] = (),
        pattern: str = DEFAULT_TOPIC_PATTERN,
        duration: float = 0.0,
        discovery_period: float = 0.5,
        depth: int = 1000,
        node_name: str = "finray_recorder",
        **node_kwargs,
    ) -> None:
        super().__init__(node_name, **node_kwargs)
        p = self.declare_parameter
        out = p("output", str(output or ""), ParameterDescriptor(
            description="bag directory to create (must not exist); empty: finray_<date>_<time>")).value
        storage = p("storage", storage, ParameterDescriptor(
            description="storage plugin: sqlite3 or mcap")).value
        topics = list(p("topics", list(topics), ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY, dynamic_typing=True,
            description="topics to record; empty: every topic matching 'pattern'")).value or [])
        pattern = p("pattern", pattern, ParameterDescriptor(
            description="regex of topics to record when 'topics' is empty")).value
        self._duration = float(p("duration", float(duration), ParameterDescriptor(
            description="stop after this many seconds; 0: until Ctrl-C")).value)
        period = float(p("discovery_period", float(discovery_period), ParameterDescriptor(
            description="period of the search for new topics [s]")).value)
        self._depth = int(p("depth", int(depth), ParameterDescriptor(
            description="subscription history depth")).value)

        if storage not in STORAGES:
            raise ReplayError(f"unknown storage {storage!r}; choose one of {sorted(STORAGES)}")
        self.path = Path(out or default_output())
        self.storage = storage
        self._topics = [t if t.startswith("/") else "/" + t for t in topics]
        self._pattern = re.compile(pattern)
        self._typestore = suite_typestore()
        try:
            self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=STORAGES[storage])
        except WriterError as err:
            raise ReplayError(f"cannot create bag {self.path}: {err}") from None
        self._connections: dict[str, object] = {}
        self._stats: dict[str, TopicStats] = {}
        self._subs: dict[str, object] = {}
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._closed = False
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._write_loop, name="finray_recorder_writer", daemon=True)
        self._opened = threading.Event()
        self._thread.start()
        self._opened.wait()
        if self._error is not None:  # the writer thread owns the storage (sqlite3 is thread-bound)
            self._closed = True
            raise ReplayError(f"cannot create bag {self.path}: {self._error}")
        self._t0 = time.monotonic()
        self._last_receive = self._t0
        self.discover()
        self._discovery_timer = self.create_timer(period, self.discover)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f"recording to {self.path} ({storage}): "
            + (", ".join(self._topics) if self._topics else f"topics matching {pattern}")
            + (f" for {self._duration:g} s" if self._duration > 0 else " until Ctrl-C")
        )

    # ------------------------------------------------------------------ state
    @property
    def done(self) -> bool:
        """True once the requested duration has elapsed (or the writer failed)."""
        if self._error is not None:
            return True
        return self._duration > 0 and time.monotonic() - self._t0 >= self._duration

    @property
    def topics(self) -> list[str]:
        """Topics subscribed so far."""
        return sorted(self._subs)

    def stats(self) -> dict[str, TopicStats]:
        """Per-topic received / written counters (a copy)."""
        with self._lock:
            return {k: TopicStats(v.msgtype, v.received, v.written) for k, v in self._stats.items()}

    @property
    def idle_time(self) -> float:
        """Seconds since the last message arrived."""
        return time.monotonic() - self._last_receive

    def _publish_diagnostics(self) -> None:
        """/diagnostics at 1 Hz: topics, received / written counts, queue length, writer errors."""
        stats = self.stats()
        received = sum(v.received for v in stats.values())
        written = sum(v.written for v in stats.values())
        st = DiagnosticStatus(name=f"{self.get_name()}: bag recorder", hardware_id=str(self.path))
        if self._error is not None:
            st.level, st.message = DiagnosticStatus.ERROR, f"writing failed: {self._error}"
        elif not stats:
            st.level, st.message = DiagnosticStatus.WARN, "no topic to record yet"
        else:
            st.level, st.message = DiagnosticStatus.OK, f"recording {len(stats)} topics"
        st.values = [KeyValue(key="storage", value=self.storage), KeyValue(key="topics", value=str(len(stats))),
                     KeyValue(key="received", value=str(received)), KeyValue(key="written", value=str(written)),
                     KeyValue(key="queued", value=str(received - written))]
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    # ------------------------------------------------------------------ discovery
    def _wanted(self, name: str) -> bool:
        return name in self._topics if self._topics else bool(self._pattern.match(name))

    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher and is not subscribed yet."""
        if self._closed:
            return
        for name, types in self.get_topic_names_and_types():
            if name in self._subs or not self._wanted(name):
                continue
            if len(types) > 1:
                self.get_logger().warning(f"{name} has several types {types}; recording {types[0]}")
            pubs = self.get_publishers_info_by_topic(name)
            if not pubs:
                continue  # only subscribers so far: wait for a publisher to match its QoS
            self._subscribe(name, types[0], [p.qos_profile for p in pubs], pubs[0].topic_type_hash)

    def _subscribe(self, topic: str, msgtype: str, offered: list[QoSProfile], type_hash) -> None:
        try:
            cls = _message_class(msgtype)
        except (ImportError, AttributeError, ValueError) as err:
            self.get_logger().error(f"cannot record {topic}: type {msgtype} not importable ({err})")
            self._subs[topic] = None
            return
        msgdef = rihs01 = None
        if msgtype not in self._typestore.fielddefs:
            # Unknown to rosbags: keep the bag readable by ros2 bag with the graph's hash.
            msgdef, rihs01 = "", str(getattr(type_hash, "value", "") or "")
            self.get_logger().warning(f"{topic}: {msgtype} has no definition here; bag holds its hash only")
        with self._lock:
            self._stats[topic] = TopicStats(msgtype)
        self._queue.put(("connection", topic, msgtype, [_to_bag_qos(q) for q in offered], msgdef, rihs01))

        def callback(data: bytes, info: dict, topic: str = topic) -> None:
            stamp = info.get("received_timestamp") or time.time_ns()
            self._last_receive = time.monotonic()
            with self._lock:
                self._stats[topic].received += 1
            self._queue.put((topic, int(stamp), data))

        self._subs[topic] = self.create_subscription(
            cls, topic, callback, _matched_qos(offered, self._depth), raw=True)
        self.get_logger().info(f"recording {topic} [{msgtype}]")

    # ------------------------------------------------------------------ writing
    def _write_loop(self) -> None:
        writer = self._writer
        try:
            writer.open()
        except (WriterError, OSError) as err:
            self._error = err
            return
        finally:
            self._opened.set()
        while True:
            item = self._queue.get()
            if item is _STOP:
                try:
                    writer.close()
                except BaseException as err:  # noqa: BLE001 - reported by close()
                    self._error = self._error or err
                return
            if self._error is not None:
                continue  # keep draining so close() never blocks; the error is reported there
            try:
                if item[0] == "connection":
                    _, topic, msgtype, qos, msgdef, rihs01 = item
                    self._connections[topic] = writer.add_connection(
                        topic, msgtype, typestore=self._typestore, msgdef=msgdef, rihs01=rihs01,
                        offered_qos_profiles=qos)
                    continue
                topic, stamp, data = item
                writer.write(self._connections[topic], stamp, data)
                with self._lock:
                    self._stats[topic].written += 1
            except BaseException as err:  # noqa: BLE001 - reported by close()
                self._error = err

    def close(self) -> dict[str, TopicStats]:
        """Stop receiving, write everything queued, close the bag; log and return the counters.

        Idempotent.  Raises :class:`ReplayError` if writing failed (the bag is closed anyway
        with what was written before the failure).
        """
        if self._closed:
            return self.stats()
        self._closed = True
        self.destroy_timer(self._discovery_timer)
        self.destroy_timer(self._diag_timer)
        for sub in self._subs.values():
            if sub is not None:
                self.destroy_subscription(sub)
        self._queue.put(_STOP)
        self._thread.join()
        stats = self.stats()
        log = self.get_logger()
        for topic, s in sorted(stats.items()):
            log.info(f"{topic}: received {s.received}, written {s.written}")
        total_r = sum(s.received for s in stats.values())
        total_w = sum(s.written for s in stats.values())
        log.info(f"bag {self.path} closed: {total_w} of {total_r} received messages written")
        if self._error is not None:
            raise ReplayError(f"writing bag {self.path} failed: {self._error}")
        return stats

    def drain(self, executor, *, quiet: float = 0.1, timeout: float = 2.0) -> None:
        """Take what DDS has already delivered: spin until ``quiet`` s pass without a message."""
        end = time.monotonic() + timeout
        while time.monotonic() < end and self.idle_time < quiet:
            executor.spin_once(timeout_sec=0.01)

    def destroy_node(self) -> None:
        """Close the bag (if still open), then destroy the node."""
        try:
            self.close()
        finally:
            super().destroy_node()


def _parse(argv: Sequence[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="finray-record",
        description="Record finray topics to a rosbag2 bag (sqlite3 or mcap) until Ctrl-C or for a duration.")
    ap.add_argument("topics", nargs="*", help="topics to record (default: every /finray/* topic and /diagnostics)")
    ap.add_argument("-o", "--output", default=None, help="bag directory to create (default: finray_<date>_<time>)")
    ap.add_argument("-s", "--storage", choices=sorted(STORAGES), default="sqlite3", help="storage plugin")
    ap.add_argument("-d", "--duration", type=float, default=0.0, help="seconds to record (0: until Ctrl-C)")
    ap.add_argument("--pattern", default=DEFAULT_TOPIC_PATTERN, help="regex of topics to discover")
    return ap.parse_args(list(argv))


def main(args: list[str] | None = None) -> int:
    """Console script ``finray-record``: record until the duration ends, SIGINT or SIGTERM.

    Args:
        args: the full command line as ``sys.argv`` (program name first), as ``rclpy.init``
            takes it; default ``sys.argv``.
    """
    argv = list(sys.argv if args is None else args)
    opts = _parse(remove_ros_args(argv)[1:])
    # Our own SIGINT/SIGTERM handling: stop spinning, drain, close - the context stays up for that.
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    recorder = None
    rc = 0
    try:
        recorder = BagRecorder(opts.output, storage=opts.storage, topics=opts.topics,
                               pattern=opts.pattern, duration=opts.duration)
        executor = SingleThreadedExecutor()
        executor.add_node(recorder)
        while not stop.is_set() and not recorder.done and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        recorder.drain(executor)
    except KeyboardInterrupt:
        pass
    except ExternalShutdownException:
        rc = 1
    except ReplayError as err:
        print(f"finray-record: {err}", file=sys.stderr)
        rc = 2
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if recorder is not None:
            try:
                recorder.destroy_node()
            except ReplayError as err:
                print(f"finray-record: {err}", file=sys.stderr)
                rc = 2
        rclpy.try_shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
