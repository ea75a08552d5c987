"""End to end over a pty: the driver node (a subprocess) against the simulated rig at 1 kHz.

One rig, one node and one probe node are shared by the tests of this module, in order:
10 s of streaming with no lost frame, unplug/replug recovery, stop on shutdown.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from source_trees import SOURCE_PACKAGES

from finray_bringup.supervisor import stop_process

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]


class Probe:
    """A subscriber node spun in a thread, recording what the driver publishes."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        from finray_interfaces.msg import DaqSample

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("finray_driver_probe", context=self.context)
        qos = QoSProfile(
            depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST
        )
        self.lock = threading.Lock()
        self.daq: list[tuple] = []
        self.joint: list[tuple] = []
        self.wrench = 0
        self.diag: list = []
        n = self.node
        n.create_subscription(DaqSample, "/finray/daq", self._on_daq, qos)
        n.create_subscription(JointState, "/finray/motor/joint_states", self._on_joint, qos)
        n.create_subscription(WrenchStamped, "/finray/load_cell/wrench", self._on_wrench, qos)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.cmd = n.create_publisher(Float64, "/finray/motor/command", 10)
        self.Float64 = Float64
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - the context was shut down under us
                return

    def _on_daq(self, m):
        stamp = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        with self.lock:
            self.daq.append(
                (
                    m.seq,
                    stamp,
                    time.time_ns(),
                    m.motor_torque,
                    m.load_cell_force,
                    m.status,
                    m.header.frame_id,
                    m.encoder_angle,
                )
            )

    def _on_joint(self, m):
        stamp = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        with self.lock:
            self.joint.append((stamp, list(m.name), list(m.position), list(m.effort)))

    def _on_wrench(self, m):
        with self.lock:
            self.wrench += 1

    def _on_diag(self, m):
        with self.lock:
            self.diag.append(
                (
                    time.monotonic(),
                    m.status[0].level[0],
                    m.status[0].message,
                    {kv.key: kv.value for kv in m.status[0].values},
                )
            )

    def command(self, duty: float) -> None:
        self.cmd.publish(self.Float64(data=duty))

    def wait_for(
        self, pred, timeout: float, what: str, poll: float = 0.02, publish: float | None = None
    ):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if pred():
                    return
            if publish is not None:
                self.command(publish)
            time.sleep(poll)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2.0)


@pytest.fixture(scope="module")
def rig_node(tmp_path_factory):
    from finray_sim import SimConfig, SimRig

    tmp = tmp_path_factory.mktemp("e2e")
    rig = SimRig(SimConfig(seed=21, boot_delay=0.3), link=tmp / "tty").start()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT / "src" / p) for p in SOURCE_PACKAGES] + [env.get("PYTHONPATH", "")]
    )
    env["PYTHONUNBUFFERED"] = "1"
    log = open(tmp / "node.log", "w+")  # noqa: SIM115 - open for the node's lifetime, closed below
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "finray_driver.driver_node",
            "--ros-args",
            "-p",
            f"port:={rig.port}",
            "-p",
            "diagnostics_period:=0.5",
            "-p",
            "command_timeout:=1.0",
        ],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    probe = Probe()
    state = {"rig": rig, "proc": proc, "probe": probe, "log": log}
    yield state
    stop_process(proc)
    probe.close()
    rig.stop()
    log.close()


def node_log(state) -> str:
    state["log"].flush()
    state["log"].seek(0)
    return state["log"].read()


def test_streams_1khz_for_10_s_without_losing_a_frame(rig_node):
    rig, probe = rig_node["rig"], rig_node["probe"]
    probe.wait_for(lambda: len(probe.daq) > 100, 30.0, "the first samples")
    with probe.lock:
        probe.daq.clear()
        probe.joint.clear()
        probe.wrench = 0
    # 10 000 samples (10 s of device time at 1 kHz), the motor at duty 0.5 from sample 2000 on:
    # counted in sequence numbers, not in wall-clock time (a loaded machine only takes longer)
    probe.wait_for(lambda: len(probe.daq) > 0, 10.0, "samples after clearing")
    with probe.lock:
        first = probe.daq[0][0]
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        with probe.lock:
            done = probe.daq[-1][0] - first
        if done >= 10_000:
            break
        if done >= 2_000:
            probe.command(0.5)
        time.sleep(0.05)
    truth = rig.state()
    with probe.lock:
        daq, joint, wrench = list(probe.daq), list(probe.joint), probe.wrench
    seqs = np.array([d[0] for d in daq])
    span = seqs[-1] - seqs[0] + 1
    assert np.all(np.diff(seqs) > 0)  # in order, no duplicates
    assert span >= 10_000  # 10 s of device time at 1 kHz
    assert len(seqs) >= 0.99 * span, f"probe got {len(seqs)} of {span} (best-effort DDS)"
    # the node's own account: nothing dropped or bad since it connected
    probe.wait_for(
        lambda: probe.diag and probe.diag[-1][0] > time.monotonic() - 0.4, 5.0, "fresh diagnostics"
    )
    _, level, message, kv = probe.diag[-1]
    assert kv["connection"] == "streaming" and kv["banner_seen"] == "true"
    for key in (
        "dropped_frames_count",
        "bad_lines_count",
        "garbage_bytes_count",
        "board_resets_count",
        "sequence_gaps_count",
    ):
        assert kv[key] == "0", (key, kv[key])
    assert level == 0, message
    assert kv["configured_rate_hz"] == "1000"  # the rate itself: counts and device time below
    # every frame since the reset banner was published (wait for a report that covers the last one
    # the probe saw: under load a diagnostics message can trail the data it describes)
    probe.wait_for(
        lambda: int(probe.diag[-1][3]["published_count"]) >= seqs[-1] + 1,
        10.0,
        "diagnostics covering the last sample",
    )
    # content: physics through the protocol and calibration
    late = [d for d in daq if d[0] > seqs[-1] - 500]
    assert np.mean([d[3] for d in late]) == pytest.approx(0.3, abs=0.01)  # 0.5 x 0.6 N m stall
    assert np.mean([d[4] for d in late]) == pytest.approx(truth.load_force, abs=0.02)
    assert truth.load_force > 1.0
    assert np.mean([d[7] for d in late]) == pytest.approx(truth.shaft_angle, abs=2e-3)
    assert all(d[6] == "finray_motor" and d[5] == 0 for d in late)
    stamps = np.array([d[1] for d in daq])
    assert np.all(np.diff(stamps) > 0)
    assert np.all(stamps <= np.array([d[2] for d in daq]))  # never after it reached the subscriber
    assert len(joint) >= 0.99 * span and joint[-1][1] == ["motor"]
    by_stamp = {d[1]: d for d in late}
    matched = [j for j in joint if j[0] in by_stamp]
    assert matched and all(
        j[3][0] == by_stamp[j[0]][3] and j[2][0] == by_stamp[j[0]][7] for j in matched
    )
    # HX711 conversions at 80 Hz of device time (not per sample, not 10 Hz); best-effort delivery
    # may lose a few
    conversions = 80 * span / 1000
    assert 0.95 * conversions * len(seqs) / span <= wrench <= 1.05 * conversions + 2, wrench


def test_recovers_after_unplug_and_replug(rig_node):
    rig, probe = rig_node["rig"], rig_node["probe"]
    probe.wait_for(lambda: len(probe.daq) > 0, 10.0, "streaming")
    rig.unplug()
    probe.wait_for(
        lambda: probe.diag and probe.diag[-1][3]["connection"] == "disconnected",
        5.0,
        "diagnostics to report the disconnection",
    )
    assert probe.diag[-1][1] == 2
    time.sleep(0.5)
    with probe.lock:
        probe.daq.clear()
    t_replug = time.time_ns()
    rig.plug()
    probe.wait_for(lambda: len(probe.daq) > 200, 10.0, "samples after replugging")
    with probe.lock:
        first = probe.daq[0]
    recovery = (first[2] - t_replug) * 1e-9
    print(
        f"\nreplug -> first published sample: {recovery * 1e3:.0f} ms (board boot delay "
        f"{rig.config.boot_delay * 1e3:.0f} ms)"
    )
    assert first[0] < 50  # a fresh session after the reset
    probe.wait_for(
        lambda: probe.diag and probe.diag[-1][3]["connection"] == "streaming",
        5.0,
        "streaming again",
    )
    kv = probe.diag[-1][3]
    assert int(kv["disconnects_count"]) == 1 and int(kv["connects_count"]) == 2
    assert kv["dropped_frames_count"] == "0" and kv["bad_lines_count"] == "0"


def test_stops_the_motor_on_shutdown(rig_node):
    rig, probe, proc = rig_node["rig"], rig_node["probe"], rig_node["proc"]
    probe.wait_for(lambda: rig.state().duty == 0.4, 5.0, "the motor command to arrive", publish=0.4)
    n_before = len(rig.command_log())
    proc.send_signal(signal.SIGINT)
    assert proc.wait(15) == 0
    log = rig.command_log()[n_before:]
    kinds = [c.kind for _, c in log]
    assert "X" in kinds, kinds
    assert rig.state().duty == 0.0
    assert rig.stats.watchdog_stops == 0  # stopped by the command, not the watchdog
    out = node_log(rig_node)
    assert "motor stop acknowledged" in out and "dropped 0" in out


def test_bad_calibration_file_stops_the_node_with_a_clear_error(tmp_path):
    bad = tmp_path / "cal.yaml"
    bad.write_text("schema: finray_driver/calibration\nversion: 1\nmotor: {torque_konstant: 0.3}\n")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT / "src" / "finray_driver"), env.get("PYTHONPATH", "")]
    )
    for path, needle in (
        (bad, "unknown key motor.torque_konstant"),
        (tmp_path / "missing.yaml", "does not exist"),
    ):
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "finray_driver.driver_node",
                "--ros-args",
                "-p",
                f"calibration_file:={path}",
                "-p",
                f"port:={tmp_path / 'no-tty'}",
            ],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert res.returncode == 2
        assert needle in res.stdout + res.stderr and str(path) in res.stdout + res.stderr


def test_stops_the_motor_on_sigterm(tmp_path):
    """`docker stop` and systemd send SIGTERM, not SIGINT: the node still stops the motor and exits
    0."""
    from finray_sim import SimConfig, SimRig

    rig = SimRig(SimConfig(seed=5, boot_delay=0.2), link=tmp_path / "tty").start()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT / "src" / "finray_driver"), env.get("PYTHONPATH", "")]
    )
    log = tmp_path / "node.log"
    try:
        with log.open("w") as out:
            proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "finray_driver.driver_node",
                    "--ros-args",
                    "-p",
                    f"port:={rig.port}",
                ],
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        try:
            deadline = time.monotonic() + 60
            while (
                "reading " not in log.read_text()
                and proc.poll() is None
                and time.monotonic() < deadline
            ):
                time.sleep(0.05)
            sent = rig.stats.frames_sent
            while (
                rig.stats.frames_sent < sent + 500
                and proc.poll() is None
                and time.monotonic() < deadline
            ):
                time.sleep(0.05)  # streaming to the node for half a second
            assert rig.stats.frames_sent >= sent + 500, log.read_text()
            n_before = len(rig.command_log())
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(15) == 0, log.read_text()
        finally:
            stop_process(proc)
        assert "X" in [c.kind for _, c in rig.command_log()[n_before:]]
        assert "motor stop acknowledged" in log.read_text()
    finally:
        rig.stop()
