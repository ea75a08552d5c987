"""SIGKILL of the recorder: the bag keeps everything received up to flush_period before the kill.

Two set-ups, both storages, kill moments from a seeded generator:

- ``finray-record`` fed by a reliable 1 kHz DaqSample publisher in this process (no DDS loss):
  the recovered sequence numbers are exactly 0..k-1 and include every sample published more
  than ``flush_period`` + margin before the kill;
- a real bring-up on the simulated rig (``finray_bringup.bringup --record``) whose recorder
  process is killed: the recovered bag holds /finray/daq up to flush_period + margin before the
  kill (bag receive times against the kill's wall-clock time), every message deserialises, and
  the replay runs on it.

The bring-up's crashed bag is also replayed directly (finray-replay recovers it on the fly).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros]

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from finray_bag import recorder as recorder_module  # noqa: E402
from finray_bag.reader import open_bag  # noqa: E402
from finray_bag.recovery import recover_bag  # noqa: E402

RECORDER = recorder_module.__name__
FLUSH_PERIOD = 1.0  # s, the recorder's default
MARGIN = 0.5  # s: the recorder's polling and queue, and scheduling on a loaded 2-core machine


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_sigkill_of_finray_record_keeps_all_but_the_last_flush_period(tmp_path, ros_env, storage):
    from finray_interfaces.msg import DaqSample

    rng = random.Random(1400 + len(storage))
    for trial in range(2):
        # a fresh participant per trial: the killed recorder of the previous one still counts as
        # matched for a while (until its DDS lease expires) for a publisher that knew it
        ctx = Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node("finray_test_crash_pub", context=ctx)
        pub = node.create_publisher(
            DaqSample, "/finray/daq", QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        )
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        try:
            out = tmp_path / f"bag{trial}"
            proc = subprocess.Popen(
                [sys.executable, "-m", RECORDER, "-o", str(out), "-s", storage, "/finray/daq"],
                env=ros_env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            try:
                end = time.monotonic() + 30
                while time.monotonic() < end and pub.get_subscription_count() == 0:
                    ex.spin_once(timeout_sec=0.05)
                assert pub.get_subscription_count() > 0, "recorder never subscribed"
                time.sleep(0.5)  # let the reliable match settle
                published: list[float] = []
                t0 = time.monotonic()
                kill_after = rng.uniform(2.0, 4.0)
                i = 0
                while time.monotonic() - t0 < kill_after:
                    m = DaqSample()
                    m.seq = i
                    m.header.stamp.sec, m.header.stamp.nanosec = 1, i
                    pub.publish(m)
                    published.append(time.monotonic())
                    i += 1
                    delay = t0 + i / 1000.0 - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                killed_at = time.monotonic()
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=10)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
            report = recover_bag(out, tmp_path / f"rec{trial}")
            with open_bag(tmp_path / f"rec{trial}") as bag:
                seqs = [m.msg.seq for m in bag.messages(["/finray/daq"])]
            assert seqs == list(range(len(seqs))), (
                f"trial {trial}: recovered samples are not the first ones published: "
                f"{len(seqs)} from {seqs[:1]} to {seqs[-1:]} of {len(published)}",
                report.lines(),
            )
            must = sum(1 for t in published if t <= killed_at - FLUSH_PERIOD - MARGIN)
            assert len(seqs) >= must, (trial, len(seqs), must, report.lines())
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)


def _recorder_pid(bag: Path, timeout: float) -> int | None:
    """The pid of the recorder process writing ``bag`` (started by the bring-up's supervisor)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                argv = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"-m" in argv and RECORDER.encode() in argv and str(bag).encode() in argv:
                return int(entry.name)
        time.sleep(0.2)
    return None


@pytest.mark.slow
@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_sigkill_of_the_recorder_in_a_bring_up(tmp_path, ros_env, storage):
    rng = random.Random(77 + len(storage))
    bag = tmp_path / "bag"
    env = ros_env
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "finray_bringup.bringup",
            "--duration",
            "12",
            "--record",
            str(bag),
            "--storage",
            storage,
            "--run-dir",
            str(tmp_path / "run"),
            "--seed",
            "3",
            "--plant",
            "frem",  # any finger: the FREM needs no structure table
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        pid = _recorder_pid(bag, timeout=120)
        assert pid is not None, "the bring-up never started its recorder"
        daq = bag / f"{bag.name}.{'mcap' if storage == 'mcap' else 'db3'}"
        end = time.monotonic() + 150
        # wait until the driver streams (the bag grows past its schema), then a random moment more
        while time.monotonic() < end and (not daq.exists() or daq.stat().st_size < 200_000):
            time.sleep(0.1)
        time.sleep(rng.uniform(0.5, 3.0))
        killed_at = time.time_ns()
        os.kill(pid, signal.SIGKILL)
        run.wait(timeout=180)
    finally:
        if run.poll() is None:
            run.send_signal(signal.SIGINT)
            run.wait(timeout=60)
    report = recover_bag(bag, tmp_path / "rec")
    with open_bag(tmp_path / "rec") as rec:
        stamps = [m.timestamp for m in rec.messages(["/finray/daq"])]  # every message deserialises
        for _ in rec.messages():
            pass
    assert stamps, report.lines()
    assert max(stamps) >= killed_at - int((FLUSH_PERIOD + MARGIN) * 1e9), (
        f"last recovered DAQ sample {(killed_at - max(stamps)) * 1e-9:.2f} s before the kill",
        report.lines(),
    )
    for source, out in ((tmp_path / "rec", "report"), (bag, "report_direct")):
        # the recovered bag, and the crashed bag itself (recovered on the fly, with a warning)
        replay = subprocess.run(
            [
                sys.executable,
                "-m",
                "finray_model.replay.cli",
                str(source),
                "--scene",
                "load_cell_test",
                "--out",
                str(tmp_path / out),
                "--no-progress",
                "--no-plots",
            ],
            check=False,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert replay.returncode == 0, replay.stdout + replay.stderr
        summary = json.loads((tmp_path / out / "summary.json").read_text())
        assert summary["bag"]["topics"]["/finray/daq"]["count"] == len(stamps)
