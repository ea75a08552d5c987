#!/usr/bin/env python3
"""Live model node at 1 kHz: input-to-estimate latency and dropped inputs, across processes.

The model node (``python -m finray_model.model_node``, scene load_cell_test by default) runs in a
subprocess; this process publishes ``finray_interfaces/DaqSample`` on /finray/daq at ``--rate``
(1 kHz) for ``--duration`` seconds (after ``--warmup`` seconds not counted), each stamped with
its publish time (``header.stamp`` = wall clock at publish), and receives the node's
``ModelEstimate`` on /finray/model/estimate:

- latency = receive time of the ModelEstimate (wall clock, first line of the callback) minus the
  stamp it carries (the DAQ sample's), p50 / p90 / p99 / p99.9 / max;
- dropped inputs: DAQ samples published without an estimate received (seq gaps in the
  estimates), and the DAQ sequence gaps the node itself saw (its /diagnostics
  ``dropped_inputs``);
- the node's CPU use during the run (/proc), its solve time as reported in the estimates.

A third run replaces the model node by an echo node (DaqSample in, the three outputs carrying its
stamp out, nothing computed): the floor set by Python, rclpy and the DDS transport.

Then the node's callback is profiled in this process (no executor; a reader of the outputs in
another process): the estimator update, the message building (the node's pre-allocated messages
against ``convert.fill_message``'s setattr recursion), the three publishes, the health
bookkeeping and the whole ``on_daq``.

Run with the workspace environment (``make bench`` does): ``source env.sh``; then
``python benchmarks/bench_model_node.py [--scene load_cell_test] [--rate 1000] [--duration 10]``.
Writes benchmarks/results/model_node.md.  The machine is shared: the load average is recorded.
"""
from __future__ import annotations

import argparse
import copy
import math
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = [ROOT / "src" / p for p in ("finray_model", "finray_driver", "finray_tracker", "finray_bringup")]
for _p in SRC:
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import numpy as np  # noqa: E402

NS = 1_000_000_000


def _cpu_seconds(pid: int) -> float:
    """user + system CPU time of a process [s] (/proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else math.nan


ECHO = "echo"  # the --executor value of the transport baseline: an echo node instead of the model node


def echo_node() -> int:
    """The transport/executor floor: DaqSample in, a ModelEstimate carrying its stamp and seq out
    (and an empty JointState and WrenchStamped), nothing computed; rclpy EventsExecutor."""
    import signal as _signal

    import rclpy
    from finray_interfaces.msg import DaqSample, ModelEstimate
    from geometry_msgs.msg import WrenchStamped
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import qos_profile_sensor_data
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    _signal.signal(_signal.SIGINT, lambda *_: stop.append(1))
    node = rclpy.create_node("finray_model")
    pubs = [node.create_publisher(t, name, qos_profile_sensor_data) for t, name in (
        (ModelEstimate, "/finray/model/estimate"), (JointState, "/finray/model/joint_states"),
        (WrenchStamped, "/finray/model/contact_wrench"))]
    out = (ModelEstimate(), JointState(), WrenchStamped())

    def on_daq(m) -> None:
        for o in out:
            o.header.stamp = m.header.stamp
        out[0].input_seq = m.seq
        for p, o in zip(pubs, out):
            p.publish(o)

    daq_qos = copy.copy(qos_profile_sensor_data)
    daq_qos.depth = 100  # as the model node's input_queue_depth
    node.create_subscription(DaqSample, "/finray/daq", on_daq, daq_qos)
    ex = EventsExecutor()
    ex.add_node(node)
    while not stop and rclpy.ok():
        ex.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def listen_node() -> int:
    """Subscribes to the node's three outputs and does nothing (the profile's remote reader)."""
    import signal as _signal

    import rclpy
    from finray_interfaces.msg import ModelEstimate
    from geometry_msgs.msg import WrenchStamped
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import qos_profile_sensor_data
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    _signal.signal(_signal.SIGINT, lambda *_: stop.append(1))
    node = rclpy.create_node("finray_bench_listener")
    for t, name in ((ModelEstimate, "/finray/model/estimate"), (JointState, "/finray/model/joint_states"),
                    (WrenchStamped, "/finray/model/contact_wrench")):
        node.create_subscription(t, name, lambda m: None, qos_profile_sensor_data)
    ex = EventsExecutor()
    ex.add_node(node)
    while not stop and rclpy.ok():
        ex.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def run_end_to_end(scene: str, rate: float, duration: float, warmup: float, executor: str) -> dict:
    """Start the node, drive it at ``rate``, collect latencies; returns the measurements."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from finray_interfaces.msg import DaqSample, ModelEstimate
    from geometry_msgs.msg import WrenchStamped
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(p) for p in SRC] + [env.get("PYTHONPATH", "")])
    log = tempfile.NamedTemporaryFile("w+", prefix="bench_model_node_", suffix=".log", delete=False)
    cmd = ([sys.executable, __file__, "--echo-node"] if executor == ECHO else
           [sys.executable, "-m", "finray_model.model_node", "--ros-args", "-p", f"scene:={scene}",
            "-p", f"executor:={executor}", "-p", "diagnostics_period:=0.25"])
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node("finray_bench_model_node")
    pub = node.create_publisher(DaqSample, "/finray/daq", qos_profile_sensor_data)
    recv: list[tuple[int, int, float, bool]] = []  # seq, latency ns, solve time s, valid
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)

    def on_estimate(m) -> None:
        now = time.time_ns()
        recv.append((m.input_seq, now - (m.header.stamp.sec * NS + m.header.stamp.nanosec), m.solve_time, m.valid))

    diags: list = []
    others = {"joints": 0, "wrench": 0}

    def count(key):
        def cb(_m) -> None:
            others[key] += 1
        return cb

    node.create_subscription(ModelEstimate, "/finray/model/estimate", on_estimate, deep)
    # the other two outputs are subscribed too, so the node publishes all three per sample
    node.create_subscription(JointState, "/finray/model/joint_states", count("joints"), deep)
    node.create_subscription(WrenchStamped, "/finray/model/contact_wrench", count("wrench"), deep)
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    ex = EventsExecutor()  # this process receives with the C++ executor too (spin_once only)
    ex.add_node(node)
    try:
        deadline = time.monotonic() + 60
        while not (pub.get_subscription_count() and node.count_publishers("/finray/model/estimate")
                   and node.count_publishers("/finray/model/joint_states")
                   and node.count_publishers("/finray/model/contact_wrench")):
            if time.monotonic() > deadline or proc.poll() is not None:
                log.seek(0)
                raise RuntimeError(f"model node did not come up:\n{log.read()}")
            ex.spin_once(timeout_sec=0.05)
        msg = DaqSample()
        msg.header.frame_id = "finray_motor"
        msg.load_cell_fresh = False
        period = 1.0 / rate
        n_warm, n_meas = int(round(warmup * rate)), int(round(duration * rate))
        publish_ns = np.zeros(n_warm + n_meas, dtype=np.int64)
        cpu0 = None
        t_next = time.perf_counter()
        for i in range(n_warm + n_meas):
            if i == n_warm:
                cpu0, wall0 = _cpu_seconds(proc.pid), time.perf_counter()
                diag0 = len(diags)
                others["joints"] = others["wrench"] = 0
            now = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, NS)
            msg.seq = i
            msg.motor_torque = 0.4944 * (0.5 + 0.5 * math.sin(2 * math.pi * 0.05 * i / rate))
            pub.publish(msg)
            publish_ns[i] = now
            t_next += period
            while True:  # receive until the next tick (publish late rather than skip a sample)
                left = t_next - time.perf_counter()
                if left <= 0:
                    break
                ex.spin_once(timeout_sec=left)
        cpu = (_cpu_seconds(proc.pid) - cpu0) / (time.perf_counter() - wall0)
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        n_diag = len(diags)
        t_end = time.monotonic() + (0.0 if executor == ECHO else 3.0)
        while len(diags) == n_diag and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    log.seek(0)
    node_log = log.read()
    log.close()
    os.unlink(log.name)
    def dropped(m) -> int:
        return int({kv.key: kv.value for kv in m.status[0].values}["dropped_inputs"])

    values = {kv.key: kv.value for kv in diags[-1].status[0].values} if diags else {}
    # the node's count over the measured phase: last report minus the last report before it began
    node_dropped = dropped(diags[-1]) - (dropped(diags[diag0 - 1]) if diag0 else 0) if diags else "-"
    seqs = np.array([r[0] for r in recv], dtype=np.int64)
    lat = np.array([r[1] for r in recv], dtype=np.int64)
    solve = np.array([r[2] for r in recv])
    meas = seqs >= n_warm
    got = np.unique(seqs[meas])
    intervals = np.diff(publish_ns[n_warm:]) * 1e-9
    return {"published": n_meas, "received": int(meas.sum()), "unique": int(got.size),
            "missing": n_meas - int(got.size), "latency_us": lat[meas] / 1e3, "solve_us": solve[meas] * 1e6,
            "valid": int(sum(r[3] for r, m in zip(recv, meas) if m)),
            "node_dropped": node_dropped, "node_solve_p99": values.get("solve_time_p99_s", "n/a"),
            "joints": others["joints"], "wrench": others["wrench"],
            "node_cpu": cpu, "interval_p50": _pct(intervals, 50) * 1e6, "interval_p99": _pct(intervals, 99) * 1e6,
            "interval_max": float(intervals.max() * 1e6) if intervals.size else math.nan,
            "choice": [ln.split("]: ", 1)[-1] for ln in node_log.splitlines() if "]: " in ln][:10]}


def profile_callback(scene: str, reps: int) -> list[tuple[str, np.ndarray]]:
    """Time the node's callback pieces in this process (no transport, no executor) [us]."""
    import rclpy
    from finray_interfaces.msg import DaqSample, ModelEstimate
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from finray_model.convert import (estimate_to_fields, fill_message, joint_state_fields, sample_from_daq,
                                      wrench_fields)
    from finray_model.model_node import ModelNode

    rclpy.init()
    listener = None
    try:
        node = ModelNode(parameter_overrides=[Parameter("scene", value=scene)])
        # a reader of the three outputs in another process: publishing goes through the transport
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(p) for p in SRC] + [env.get("PYTHONPATH", "")])
        listener = subprocess.Popen([sys.executable, __file__, "--listen-node"], env=env)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not all(
                p.get_subscription_count() for p in (node.pub_estimate, node.pub_joints, node.pub_wrench)):
            time.sleep(0.05)
        msg = DaqSample()
        out: dict[str, list[float]] = {}

        def timed(name, fn):
            t0 = time.perf_counter()
            r = fn()
            out.setdefault(name, []).append((time.perf_counter() - t0) * 1e6)
            return r

        for i in range(reps):
            msg.seq = i
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * 1_000_000, NS)
            msg.motor_torque = 0.4944 * (0.5 + 0.5 * math.sin(2 * math.pi * 0.05 * i / 1000))
            sample = timed("sample_from_daq", lambda: sample_from_daq(msg))
            est = timed("estimator.update (the solve)", lambda: node.estimator.update(sample))
            timed("messages: convert.fill_message x3 (setattr recursion)", lambda: (
                fill_message(ModelEstimate(), estimate_to_fields(est)),
                fill_message(JointState(), joint_state_fields(est)),
                fill_message(WrenchStamped(), wrench_fields(est))))
            timed("messages: node's pre-allocated x3", lambda: node.messages.fill(est))
            timed("publish x3", node.publish_messages)
            timed("health.add", lambda: node.health.add(est))
            timed("on_daq (all of the above, as the node runs it)", lambda: node.on_daq(msg))
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        if listener is not None:
            listener.send_signal(signal.SIGINT)
            try:
                listener.wait(timeout=10)
            except subprocess.TimeoutExpired:
                listener.kill()
    return [(k, np.asarray(v[max(1, reps // 20):])) for k, v in out.items()]


def _reading(runs) -> list[str]:
    """Computed remarks: the model's share of the latency and CPU over the echo floor (medians over the
    runs of each executor)."""
    def med(kind, fn):
        vals = [fn(e) for k, _, e in runs if k == kind and e["latency_us"].size]
        return float(np.median(vals)) if vals else math.nan

    kinds = list(dict.fromkeys(k for k, _, _ in runs))
    if ECHO not in kinds:
        return []
    p50 = lambda e: _pct(e["latency_us"], 50)  # noqa: E731
    p99 = lambda e: _pct(e["latency_us"], 99)  # noqa: E731
    cpu = lambda e: e["node_cpu"]  # noqa: E731
    out = [f"Over the echo floor (median over the runs of each column's kind; echo p50 {med(ECHO, p50):.0f} us, "
           f"p99 {med(ECHO, p99):.0f} us, CPU {100 * med(ECHO, cpu):.0f} % of a core):", ""]
    for kind in kinds:
        if kind != ECHO:
            out.append(f"- `{kind}`: p50 {med(kind, p50) - med(ECHO, p50):+.0f} us, p99 "
                       f"{med(kind, p99) - med(ECHO, p99):+.0f} us, node CPU "
                       f"{100 * (med(kind, cpu) - med(ECHO, cpu)):+.0f} % of a core.")
    return out


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--scene", default="load_cell_test")
    ap.add_argument("--rate", type=float, default=1000.0, help="DAQ rate [Hz]")
    ap.add_argument("--duration", type=float, default=10.0, help="measured seconds")
    ap.add_argument("--warmup", type=float, default=2.0, help="seconds at the rate before measuring")
    ap.add_argument("--reps", type=int, default=5000, help="callback profile repetitions")
    ap.add_argument("--executor", nargs="+", default=["events", "single_threaded", ECHO],
                    help="the model node's executor parameter(s), one end-to-end run each; "
                         f"'{ECHO}': the transport floor (an echo node, nothing computed)")
    ap.add_argument("--echo-node", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--listen-node", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--output", default=str(ROOT / "benchmarks" / "results" / "model_node.md"))
    a = ap.parse_args(argv)
    if a.echo_node:
        return echo_node()
    if a.listen_node:
        return listen_node()
    load = os.getloadavg()[0]
    runs = []
    for kind in a.executor:
        runs.append((kind, os.getloadavg()[0], run_end_to_end(a.scene, a.rate, a.duration, a.warmup, kind)))
    prof = profile_callback(a.scene, a.reps)

    def row(label, fn):
        return f"| {label} | " + " | ".join(fn(e) for _, _, e in runs) + " |"

    def lat(e, q):
        v = e["latency_us"]
        return f"{_pct(v, q):.0f}" if v.size else "-"

    ok = {kind: (_pct(e["latency_us"], 99) <= 1000.0, e["missing"] == 0 and str(e["node_dropped"]) in ("0", "-"))
          for kind, _, e in runs}
    L = ["# Live model node: latency and dropped inputs at 1 kHz", "",
         f"`benchmarks/bench_model_node.py`, {time.strftime('%Y-%m-%d %H:%M')}, "
         f"{_cpu_name()}"
         f" ({os.cpu_count()} cores), Python {platform.python_version()}, NumPy {np.__version__}; "
         f"load average at start {load:.2f} (the machine is shared: p99 and max are sensitive to it).", "",
         f"Command: `python benchmarks/bench_model_node.py {' '.join(sys.argv[1:] if argv is None else argv)}`", "",
         f"Scene `{a.scene}`; DaqSample published at {a.rate:g} Hz for {a.duration:g} s (after {a.warmup:g} s of "
         "warm-up) from this process to the model node in another (best-effort sensor QoS, loopback); latency = "
         "receive time of the ModelEstimate - the DAQ stamp it carries (= publish time). One run per value of "
         "the node's `executor` parameter; this process receives with rclpy's EventsExecutor.", "",
         "Model chosen by the node (its start-up log):", ""]
    L += [f"    {ln}" for ln in next((e["choice"] for k, _, e in runs if k != ECHO), [])]
    L += ["", "| node executor | " + " | ".join(k for k, _, _ in runs) + " |",
          "|---|" + "---|" * len(runs),
          "| load average at the run's start | " + " | ".join(f"{ld:.2f}" for _, ld, _ in runs) + " |",
          row("DAQ samples published / estimates received", lambda e: f"{e['published']} / {e['received']}"),
          row("JointState / WrenchStamped received", lambda e: f"{e['joints']} / {e['wrench']}"),
          row("inputs without an estimate here (seq gaps)", lambda e: str(e["missing"])),
          row("DAQ seq gaps seen by the node (its /diagnostics dropped_inputs)", lambda e: str(e["node_dropped"])),
          row("valid estimates", lambda e: str(e["valid"])),
          row("latency p50 / p90 / p99 [us]", lambda e: f"{lat(e, 50)} / {lat(e, 90)} / {lat(e, 99)}"),
          row("latency p99.9 / max [us]", lambda e: f"{lat(e, 99.9)} / {lat(e, 100)}"),
          row("solve time in the estimates p50 / p99 [us]",
              lambda e: f"{_pct(e['solve_us'], 50):.1f} / {_pct(e['solve_us'], 99):.1f}"),
          row("publish interval p50 / p99 / max here [us]",
              lambda e: f"{e['interval_p50']:.0f} / {e['interval_p99']:.0f} / {e['interval_max']:.0f}"),
          row("model node CPU during the run [% of one core]", lambda e: f"{100 * e['node_cpu']:.0f}"),
          "| **p99 latency <= 1 ms** | " + " | ".join(f"**{'yes' if ok[k][0] else 'no'}**" for k, _, _ in runs) + " |",
          "| **no dropped inputs** | " + " | ".join(f"**{'yes' if ok[k][1] else 'no'}**" for k, _, _ in runs)
          + " |", "",
          "What the node does for the budget (compare the columns and the profile rows): it fills three "
          "pre-allocated messages instead of building them through `convert.fill_message`, publishes only to "
          "subscribed topics, takes the DAQ stream with a 100-sample queue (sensor-data QoS otherwise: the "
          "default depth 5 drops a burst after any stall > 5 ms), freezes the start-up objects out of the garbage "
          "collector, and spins rclpy's C++ EventsExecutor (`executor:=events`, the default) instead of the "
          "SingleThreadedExecutor. The echo column is the floor: Python, rclpy and FastDDS with nothing computed.",
          "", *_reading(runs), "",
          f"Callback profile in one process (no transport, no executor), {a.reps} calls, first 5 % dropped [us]:", "",
          "| piece | median | p99 | max |", "|---|---|---|---|"]
    L += [f"| {name} | {np.median(v):.1f} | {_pct(v, 99):.1f} | {v.max():.1f} |" for name, v in prof]
    text = "\n".join(L) + "\n"
    print(text)
    Path(a.output).parent.mkdir(parents=True, exist_ok=True)
    Path(a.output).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
