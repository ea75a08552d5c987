"""Live FREM model node: one estimate per DAQ sample (thin ROS shell over finray_model.estimator).

Subscribes:
  /finray/daq (finray_interfaces/DaqSample, sensor QoS): motor torque (+ load cell for residuals)
  /finray/tracker/joint_states (sensor_msgs/JointState, sensor QoS): tracked link angles, optional
Publishes, per DAQ sample:
  /finray/model/estimate (finray_interfaces/ModelEstimate)
  /finray/model/joint_states (sensor_msgs/JointState): predicted relative link angles joint_1..N
  /finray/model/contact_wrench (geometry_msgs/WrenchStamped): estimated contact force
  /diagnostics (diagnostic_msgs/DiagnosticArray), every ``diagnostics_period`` seconds

The scene (YAML) chooses the model; what was chosen and why is logged at start-up.
"""
from __future__ import annotations

import sys

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from finray_interfaces.msg import DaqSample, ModelEstimate
from finray_model.convert import (estimate_to_fields, fill_message, joint_state_fields, sample_from_daq,
                                  tracked_from_joint_state, wrench_fields)
from finray_model.health import EstimatorHealth
from finray_model.live import build_live_model

_LEVELS = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN, "ERROR": DiagnosticStatus.ERROR}


class ModelNode(Node):
    """Wires parameters, topics and timers to the estimator; no arithmetic of its own."""

    def __init__(self) -> None:
        super().__init__("finray_model")
        p = self.declare_parameter
        p("scene", "load_cell_test", ParameterDescriptor(
            description="scene YAML path, or the name of a scene shipped in finray_model/config/scenes"))
        p("fidelity", "auto", ParameterDescriptor(
            description="auto (chosen from the scene) | quasi_static | first_order | full_dynamics"))
        p("mode", "auto", ParameterDescriptor(
            description="auto (fuse tracked angles when fresh) | sensorless | fused"))
        p("use_tracker", True, ParameterDescriptor(description="subscribe to the tracker's link angles"))
        p("max_tracker_age", 0.05, ParameterDescriptor(
            description="tracked angles older than this are not fused [s]"))
        p("frame_id", "finray_base", ParameterDescriptor(description="frame of the published estimates"))
        p("diagnostics_period", 1.0, ParameterDescriptor(description="period of /diagnostics [s]"))
        get = lambda name: self.get_parameter(name).value  # noqa: E731

        live = build_live_model(get("scene"), fidelity=get("fidelity"), mode=get("mode"),
                                max_tracker_age=get("max_tracker_age"), frame_id=get("frame_id"))
        self.estimator = live.estimator
        for line in live.report_lines():
            self.get_logger().info(line)
        self.health = EstimatorHealth()
        self._tracked = None

        self.pub_estimate = self.create_publisher(ModelEstimate, "/finray/model/estimate", qos_profile_sensor_data)
        self.pub_joints = self.create_publisher(JointState, "/finray/model/joint_states", qos_profile_sensor_data)
        self.pub_wrench = self.create_publisher(WrenchStamped, "/finray/model/contact_wrench",
                                                qos_profile_sensor_data)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(DaqSample, "/finray/daq", self.on_daq, qos_profile_sensor_data)
        if get("use_tracker"):
            self.create_subscription(JointState, "/finray/tracker/joint_states", self.on_tracked,
                                     qos_profile_sensor_data)
        self.create_timer(get("diagnostics_period"), self.publish_diagnostics)

    def on_tracked(self, msg: JointState) -> None:
        self._tracked = tracked_from_joint_state(msg, self.estimator.chain.n)

    def on_daq(self, msg: DaqSample) -> None:
        est = self.estimator.update(sample_from_daq(msg, tracked=self._tracked))
        self.pub_estimate.publish(fill_message(ModelEstimate(), estimate_to_fields(est)))
        self.pub_joints.publish(fill_message(JointState(), joint_state_fields(est)))
        self.pub_wrench.publish(fill_message(WrenchStamped(), wrench_fields(est)))
        self.health.add(est)

    def publish_diagnostics(self) -> None:
        s = self.health.summary()
        status = DiagnosticStatus(name="finray_model: estimator", hardware_id="finray",
                                  level=_LEVELS[self.health.level(s)])
        status.message = (f"{s.rate_hz:.0f} Hz, {100 * s.valid_ratio:.1f} % valid, "
                          f"solve p99 {1e6 * s.solve_time_p99:.0f} us") if s.samples else "no DAQ input"
        status.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ("scene", self.estimator.scene_name), ("fidelity", self.estimator.fidelity),
            ("num_elements", self.estimator.chain.n), ("input_rate_hz", f"{s.rate_hz:.1f}"),
            ("dropped_inputs", s.dropped_inputs), ("converged_ratio", f"{s.converged_ratio:.4f}"),
            ("valid_ratio", f"{s.valid_ratio:.4f}"), ("solve_time_p50_s", f"{s.solve_time_p50:.3e}"),
            ("solve_time_p99_s", f"{s.solve_time_p99:.3e}"), ("solve_time_max_s", f"{s.solve_time_max:.3e}"),
            ("load_cell_residual_rms_N", f"{s.load_cell_residual_rms:.4g}"),
            ("tracker_residual_rms_rad", f"{s.tracker_residual_rms:.4g}"),
            ("last_invalid_reason", s.last_message))]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)


def main(args=None) -> int:
    rclpy.init(args=args)
    try:
        node = ModelNode()
    except Exception as err:  # a bad scene: say what is wrong, not a traceback
        print(f"model_node: error: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    except ExternalShutdownException:
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
