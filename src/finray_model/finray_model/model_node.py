"""Live FREM model node: one estimate per DAQ sample (thin ROS shell over finray_model.estimator).

Subscribes:
  /finray/daq (finray_interfaces/DaqSample, sensor QoS with a queue of ``input_queue_depth``):
      motor torque (+ the load-cell force for the residual, when the scene has a load cell)
  /finray/tracker/joint_states (sensor_msgs/JointState, sensor QoS): tracked link angles, when the
      scene lists them as an input (or fused mode is forced) and ``use_tracker`` is true
Publishes, per DAQ sample:
  /finray/model/estimate (finray_interfaces/ModelEstimate)
  /finray/model/joint_states (sensor_msgs/JointState): predicted relative link angles joint_1..N
  /finray/model/contact_wrench (geometry_msgs/WrenchStamped): estimated contact force
  /diagnostics (diagnostic_msgs/DiagnosticArray), every ``diagnostics_period`` seconds: input rate,
      dropped inputs (DAQ sequence gaps), converged / valid ratios, solve time and cycle time
      (sample taken -> outputs published) p50 / p99 / max, load-cell and tracker residuals, why the
      last invalid estimate was invalid, and the real-time settings in force

Real-time settings (finray_model.realtime, docs/realtime.md), both off by default:
``cpu_dma_latency:=0`` holds a PM QoS request that keeps idle CPUs out of slow sleep states while
the node runs, ``realtime_priority:=50`` runs its threads under SCHED_FIFO. The 1 kHz latency tail
on the development VM depends on them (benchmarks/results/model_node.md).

The scene (YAML) chooses the model (finray_model.live); what was chosen and why is logged at
start-up.  ``frem_source`` picks where the FREM's parameters come from (finray_model.frem_source):
``scene`` (as written: the paper's parabolic law), ``fitted`` (the scene named by the scene's
``fitted:`` key, fitted from its structure) or ``coupled`` (its ``fitted_coupled:`` key: a
coupled joint stiffness, fidelity quasi_static only, sensorless); the source, its file and the
chain's stiffness are logged and reported in /diagnostics (``frem_source``, ``frem_scene_file``,
``frem_stiffness``).
The three output messages are allocated once and refilled per sample (the same fields
as finray_model.convert's estimate_to_fields / joint_state_fields / wrench_fields, without the
per-sample dicts and message construction), and only to topics with subscribers (counted at 1 Hz
once seen, not per sample): at 1 kHz the callback is the budget.  The default executor is rclpy's
C++ EventsExecutor (about half the CPU of the SingleThreadedExecutor per sample:
benchmarks/results/model_node.md), spun with spin_once.
"""

from __future__ import annotations

import copy
import gc
import sys
import time
from array import array
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from finray_common.diagnostics import HealthReport, Level, diagnostic_array
from finray_common.errors import FinrayError
from finray_common.node_main import run_node
from finray_common.parameters import LiveParameters, declare, one_of
from finray_interfaces.msg import DaqSample, ModelEstimate
from finray_model.convert import joint_names, sample_from_daq, tracked_from_joint_state
from finray_model.estimator import TrackedAngles
from finray_model.estimator.types import FIDELITIES, MODES
from finray_model.frem.loads import FremError
from finray_model.frem_source import (
    FREM_SOURCES,
    QUASI_STATIC_ONLY,
    check_fidelity,
    load_frem_source,
    stiffness_summary,
)
from finray_model.health import EstimatorHealth
from finray_model.live import build_live_model, contact_moment
from finray_model.realtime import RealtimeSettings

#: Logged once the node is subscribed and publishing (the bring-up waits for it).
READY_MESSAGE = "ready: one estimate per /finray/daq sample"
_LEVELS = {"OK": Level.OK, "WARN": Level.WARN, "ERROR": Level.ERROR}


class ParameterValueError(FinrayError, ValueError):
    """A parameter value the node cannot run with (reported without a traceback, exit code 2)."""


class OutputMessages:
    """ModelEstimate, JointState and WrenchStamped allocated once and refilled from an Estimate.

    Field for field what ``convert.estimate_to_fields``, ``joint_state_fields`` and
    ``wrench_fields`` give (tested equal); rclpy serialises on publish, so reuse is safe.
    """

    def __init__(self, n: int) -> None:
        self.estimate = ModelEstimate()
        self.joints = JointState(name=joint_names(n))
        self.wrench = WrenchStamped()
        self._headers = (self.estimate.header, self.joints.header, self.wrench.header)
        self._angles = array("d")

    def fill(self, est) -> None:
        """Copy one estimate (finray_model.estimator.Estimate) into the three messages."""
        self.fill_estimate(est)
        self.fill_secondary(est)

    def fill_estimate(self, est) -> None:
        """The ModelEstimate (and the headers of all three)."""
        sec, nsec = divmod(int(est.stamp_ns), 1_000_000_000)
        for h in self._headers:
            h.stamp.sec, h.stamp.nanosec, h.frame_id = sec, nsec, est.frame_id
        m = self.estimate
        m.input_seq = int(est.input_seq) & 0xFFFFFFFF
        m.scene, m.fidelity, m.source, m.layout = est.scene, est.fidelity, est.source, est.layout
        m.num_elements = int(est.num_elements)
        angles = array("d", est.joint_angles)
        m.joint_angles = angles
        m.motor_torque = float(est.motor_torque)
        f, p, tip = est.contact_force, est.contact_point, est.fingertip
        m.contact_force.x, m.contact_force.y = float(f[0]), float(f[1])
        m.contact_point.x, m.contact_point.y = float(p[0]), float(p[1])
        m.fingertip.x, m.fingertip.y = float(tip[0]), float(tip[1])
        m.contact_force_sigma = float(est.contact_force_sigma)
        m.contact_link = int(est.contact_link)
        m.contact_offset = float(est.contact_offset)
        m.in_contact, m.converged, m.valid = (
            bool(est.in_contact),
            bool(est.converged),
            bool(est.valid),
        )
        m.residual_norm, m.iterations = float(est.residual_norm), int(est.iterations)
        m.solve_time = float(est.solve_time)
        m.load_cell_residual = float(est.load_cell_residual)
        m.tracker_residual_rms = float(est.tracker_residual_rms)
        self._angles = angles

    def fill_secondary(self, est) -> None:
        """The JointState and WrenchStamped, from the ModelEstimate :meth:`fill_estimate` filled."""
        m, angles = self.estimate, self._angles
        if len(self.joints.name) != len(angles):
            self.joints.name = joint_names(len(angles))
        self.joints.position = angles
        w = self.wrench.wrench
        w.force.x, w.force.y = m.contact_force.x, m.contact_force.y
        w.torque.z = contact_moment(est)


class ModelNode(Node):
    """Wires parameters, topics and timers to the estimator; no arithmetic of its own."""

    def __init__(self, **kwargs) -> None:
        super().__init__("finray_model", **kwargs)
        self._live = LiveParameters(self)

        def p(name: str, default: object, description: str, **kw: Any) -> None:
            declare(self, name, default, description, error=ParameterValueError, **kw)

        p(
            "scene",
            "load_cell_test",
            "scene YAML path, or the name of a scene shipped in finray_model/config/scenes",
        )
        p(
            "fidelity",
            "auto",
            "auto (chosen from the scene) | quasi_static | first_order | full_dynamics",
            check=one_of(("auto", *FIDELITIES)),
        )
        p(
            "mode",
            "auto",
            "auto (from the scene's inputs: fuse fresh tracked angles if they are one) | "
            "sensorless | fused",
            check=one_of(MODES),
        )
        p(
            "frem_source",
            "scene",
            "where the FREM's parameters come from: scene (the scene as written, the paper's "
            "parabolic law) | fitted (the scene named by its 'fitted:' key, fitted from the "
            "structure by finray-design fit-frem) | coupled (its 'fitted_coupled:' key: coupled "
            "joint stiffness, fidelity quasi_static only)",
            check=one_of(FREM_SOURCES),
        )
        p("use_tracker", True, "subscribe to the tracker's link angles")
        p(
            "max_tracker_age",
            0.05,
            "tracked angles older than this are not fused [s] (live)",
            float_range=(1e-4, 10.0),
            live=self._live,
            apply=self._set_max_tracker_age,
        )
        p("frame_id", "finray_base", "frame of the published estimates")
        p(
            "diagnostics_period",
            1.0,
            "period of /diagnostics [s] (live)",
            float_range=(0.05, 3600.0),
            live=self._live,
            apply=self._set_diagnostics_period,
        )
        p(
            "input_queue_depth",
            1000,
            "queue of the /finray/daq subscription (sensor-data QoS otherwise) [samples]: at 1 kHz "
            "the default 5 drops samples after any stall longer than 5 ms; 1000 = 1 s of input",
            integer_range=(1, 1_000_000),
        )
        p(
            "cpu_dma_latency",
            -1,
            "hold a PM QoS CPU wake-up latency request of this many us while running "
            "(/dev/cpu_dma_latency; 0 = no idle states: the 1 kHz latency tail, "
            "docs/realtime.md); -1 = leave the machine's power management alone",
            integer_range=(-1, 2_000_000_000),
        )
        p(
            "realtime_priority",
            0,
            "run every thread of the node under SCHED_FIFO at this priority (1..99; needs "
            "CAP_SYS_NICE or an rtprio limit, docs/realtime.md); 0 = the normal scheduler",
            integer_range=(0, 99),
        )
        p(
            "executor",
            "events",
            "events (rclpy's C++ EventsExecutor: the 1 kHz budget) | single_threaded",
            check=one_of(("events", "single_threaded")),
        )
        get = lambda name: self.get_parameter(name).value  # noqa: E731

        try:
            self.realtime = RealtimeSettings.apply(get("cpu_dma_latency"), get("realtime_priority"))
        except ValueError as err:
            raise ParameterValueError(str(err)) from None
        for ok, line in self.realtime.report():
            (self.get_logger().info if ok else self.get_logger().warning)(line)

        frem = load_frem_source(get("scene"), get("frem_source"))
        self.frem_source = frem
        fidelity = get("fidelity")
        if frem.source in QUASI_STATIC_ONLY:  # a coupled K: the quasi-static estimator only
            check_fidelity(frem.source, fidelity if fidelity != "auto" else "quasi_static")
            fidelity = "quasi_static"
        self.get_logger().info(frem.summary())
        live = build_live_model(
            frem.path,
            fidelity=fidelity,
            mode=get("mode"),
            max_tracker_age=get("max_tracker_age"),
            frame_id=get("frame_id"),
        )
        self.estimator = live.estimator
        for line in [*live.report_lines(), *self.estimator.notes]:
            self.get_logger().info(line)
        self.health = EstimatorHealth()
        self._tracked: TrackedAngles | None = None
        self._use_load_cell = live.use_load_cell
        self.messages = OutputMessages(self.estimator.chain.n)

        self.pub_estimate = self.create_publisher(
            ModelEstimate, "/finray/model/estimate", qos_profile_sensor_data
        )
        self.pub_joints = self.create_publisher(
            JointState, "/finray/model/joint_states", qos_profile_sensor_data
        )
        self.pub_wrench = self.create_publisher(
            WrenchStamped, "/finray/model/contact_wrench", qos_profile_sensor_data
        )
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._outputs = (
            (self.pub_estimate, self.messages.estimate),
            (self.pub_joints, self.messages.joints),
            (self.pub_wrench, self.messages.wrench),
        )
        self._readers = [False] * len(
            self._outputs
        )  # topic known to have a subscriber (refreshed at 1 Hz)
        daq_qos = copy.copy(qos_profile_sensor_data)
        daq_qos.depth = get("input_queue_depth")
        self.create_subscription(DaqSample, "/finray/daq", self.on_daq, daq_qos)
        if get("use_tracker") and live.use_tracker:
            self.create_subscription(
                JointState, "/finray/tracker/joint_states", self.on_tracked, qos_profile_sensor_data
            )
        self._diag_timer = self.create_timer(get("diagnostics_period"), self.publish_diagnostics)
        self.get_logger().info(READY_MESSAGE)

    @property
    def _core(self):
        """The estimator that fuses the tracked angles (inside the live model's wrapper)."""
        return getattr(self.estimator, "inner", self.estimator)

    def _set_max_tracker_age(self, seconds: float) -> None:
        self._core.max_tracker_age_ns = int(seconds * 1e9)  # read at every fused sample

    def _set_diagnostics_period(self, seconds: float) -> None:
        self.destroy_timer(self._diag_timer)
        self._diag_timer = self.create_timer(seconds, self.publish_diagnostics)

    def destroy_node(self) -> None:
        self.realtime.release()
        super().destroy_node()

    def on_tracked(self, msg: JointState) -> None:
        self._tracked = tracked_from_joint_state(msg, self.estimator.chain.n)

    def on_daq(self, msg: DaqSample) -> None:
        t0 = time.perf_counter()
        est = self.estimator.update(
            sample_from_daq(msg, tracked=self._tracked, use_load_cell=self._use_load_cell)
        )
        self.messages.fill_estimate(est)
        self.publish_messages(0, 1)  # the estimate first: the other two do not delay it
        self.messages.fill_secondary(est)
        self.publish_messages(1, 3)
        self.health.add(est, time.perf_counter() - t0)

    def publish_messages(self, first: int = 0, stop: int = 3) -> None:
        """Publish the current estimate, predicted link angles and contact wrench (to topics
        that have subscribers: an unread topic costs a serialisation per sample).

        A topic seen with a subscriber is published to without asking again until the 1 Hz
        refresh (:meth:`refresh_readers`; the query costs as much as the solve); one without is
        asked every sample, so a new subscriber gets the very next estimate.
        """
        readers = self._readers
        for k in range(first, stop):
            pub, msg = self._outputs[k]
            if readers[k] or pub.get_subscription_count():
                readers[k] = True
                pub.publish(msg)

    def refresh_readers(self) -> None:
        """Re-read which output topics have subscribers (a subscriber may have left)."""
        self._readers = [pub.get_subscription_count() > 0 for pub, _ in self._outputs]

    def publish_diagnostics(self) -> None:
        self.refresh_readers()
        s = self.health.summary()
        message = (
            (
                f"{s.rate_hz:.0f} Hz, {100 * s.valid_ratio:.1f} % valid, "
                f"solve p99 {1e6 * s.solve_time_p99:.0f} us"
            )
            if s.samples
            else "no DAQ input"
        )
        values: dict[str, str | int | float | bool] = {
            "scene": self.estimator.scene_name,
            "frem_source": self.frem_source.source,
            "frem_scene_file": str(self.frem_source.path),
            "frem_stiffness": stiffness_summary(self.frem_source.scene),
            "fidelity": self.estimator.fidelity,
            "num_elements": self.estimator.chain.n,
            "input_rate_hz": f"{s.rate_hz:.1f}",
            "dropped_inputs_count": s.dropped_inputs,
            "converged_ratio": f"{s.converged_ratio:.4f}",
            "valid_ratio": f"{s.valid_ratio:.4f}",
            "solve_time_p50_s": f"{s.solve_time_p50:.3e}",
            "solve_time_p99_s": f"{s.solve_time_p99:.3e}",
            "solve_time_max_s": f"{s.solve_time_max:.3e}",
            "cycle_time_p50_s": f"{s.cycle_time_p50:.3e}",
            "cycle_time_p99_s": f"{s.cycle_time_p99:.3e}",
            "cycle_time_max_s": f"{s.cycle_time_max:.3e}",
            "load_cell_residual_rms_n": f"{s.load_cell_residual_rms:.4g}",
            "tracker_residual_rms_rad": f"{s.tracker_residual_rms:.4g}",
            "last_invalid_reason": s.last_message,
            "max_tracker_age_s": f"{self._core.max_tracker_age_ns * 1e-9:.6g}",
            "diagnostics_period_s": f"{self._diag_timer.timer_period_ns * 1e-9:.6g}",
            **dict(self.realtime.diagnostics()),
        }
        report = HealthReport(
            "finray_model: estimator",
            _LEVELS[self.health.level(s)],
            message,
            values,
            hardware_id="finray",
        )
        self.pub_diag.publish(diagnostic_array([report], self.get_clock().now().to_msg()))


def _executor_for(node: ModelNode) -> Executor:
    kind = node.get_parameter("executor").value
    if kind not in ("events", "single_threaded"):
        raise ParameterValueError(f"executor must be 'events' or 'single_threaded', got {kind!r}")
    return EventsExecutor() if kind == "events" else SingleThreadedExecutor()


def _build_node() -> ModelNode:
    node = ModelNode()
    gc.collect()
    # the start-up objects (scene, numba, rclpy) leave the collector's generations: shorter pauses
    gc.freeze()
    return node


def main(args: list[str] | None = None) -> int:
    """Run the node until SIGINT/SIGTERM or an external shutdown (exit 0), or a bad scene or
    parameter (exit 2, one line on stderr): the suite's node idiom (finray_common.node_main).

    run_node's signals only set a flag that the spin_once loop checks (every 0.1 s at most): a
    KeyboardInterrupt raised inside a callback that the C++ EventsExecutor is running would abort
    the process, and rclpy 7.1's EventsExecutor.spin() busy-loops.
    """
    return run_node(
        _build_node,
        "model_node",
        args,
        executor_factory=_executor_for,
        errors=(FinrayError, FremError),
    )


if __name__ == "__main__":
    sys.exit(main())
