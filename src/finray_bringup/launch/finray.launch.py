"""Lab-PC launch file: the same suite as `finray-bringup`, with the standard ROS 2 launch system.

    ros2 launch finray_bringup finray.launch.py             # simulated rig + virtual camera
    ros2 launch finray_bringup finray.launch.py rig:=serial port:=/dev/ttyACM0 camera:=0
    ros2 launch finray_bringup finray.launch.py record:=bags/run1 storage:=mcap
    ros2 launch finray_bringup finray.launch.py cpu_dma_latency:=0 realtime_priority:=50
    (the last: the model node's real-time settings, docs/realtime.md)

(`ros2 bag record -s mcap /finray/daq ...` works as well as the suite's own recorder.)

Paths: the simulated pty (`<run_dir>/tty`) and the nodes' logs (`<run_dir>/logs`, as ROS_LOG_DIR)
live in a per-run directory: launch argument `run_dir`, by default a new unique
`finray-run-<date>-<time>-<pid>-*` under $XDG_RUNTIME_DIR or the temporary directory
(finray_common.run_dir, the same as `finray-bringup`), so two launches never collide.

Stopping: press Ctrl-C (SIGINT): launch forwards SIGINT to every node, which stops cleanly (the
recorder closes its bag).  `ros2 launch` stopped by SIGTERM or killed leaves its node processes
running (launch's own behaviour); here every node is started with FINRAY_PARENT_PID set to the
launch process, so each one asks Linux for a SIGTERM when the launch process dies
(finray_common.node_main) and stops cleanly too.  `finray-bringup` stops its children itself.
"""

import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, LogInfo, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from finray_bringup.bringup import SUITE_TOPICS, dds_environment
from finray_common.node_main import PARENT_PID_ENV
from finray_common.run_dir import make_run_dir


def _nodes(context):
    get = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    rig, port, scene, camera = get("rig"), get("port"), get("scene"), get("camera")
    record = get("record")
    run_dir = get("run_dir") or str(make_run_dir())
    os.makedirs(os.path.join(run_dir, "logs"), exist_ok=True)
    # every node: logs in the run directory, and it stops when this launch process dies
    env = {"ROS_LOG_DIR": os.path.join(run_dir, "logs"), PARENT_PID_ENV: str(os.getpid())}

    def node(package, executable, **kwargs):
        return Node(
            package=package, executable=executable, output="screen", additional_env=env, **kwargs
        )

    actions = [LogInfo(msg=f"finray: run directory {run_dir}")]
    if rig == "sim":
        port = os.path.join(run_dir, "tty")
        world = ["--link", port, "--scene", scene, "--plant", get("plant"), "--experiment"]
        if camera != "virtual":
            world.append("--no-camera")
        actions.append(node("finray_sim", "sim_world", arguments=world))
    actions.append(node("finray_driver", "driver_node", parameters=[{"port": port}]))
    if camera == "virtual":
        actions.append(node("finray_tracker", "tracker_node", parameters=[{"source": "topic"}]))
    elif camera != "none":
        actions.append(
            node(
                "finray_tracker",
                "tracker_node",
                parameters=[{"source": "device", "device": camera}],
            )
        )
    actions.append(
        node(
            "finray_model",
            "model_node",
            parameters=[
                {
                    "scene": scene,
                    "cpu_dma_latency": int(get("cpu_dma_latency")),
                    "realtime_priority": int(get("realtime_priority")),
                }
            ],
        )
    )
    if record:
        actions.append(
            node(
                "finray_bag",
                "finray-record",
                arguments=[
                    "-o",
                    record,
                    "-s",
                    get("storage"),
                    "--flush-period",
                    get("flush_period"),
                    *SUITE_TOPICS,
                ],
            )
        )
    return actions


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "rig", default_value="sim", description="sim (simulated board) or serial (Arduino)"
            ),
            DeclareLaunchArgument(
                "port", default_value="/dev/ttyACM0", description="serial device (rig:=serial)"
            ),
            DeclareLaunchArgument(
                "scene", default_value="load_cell_test", description="scene YAML path or name"
            ),
            DeclareLaunchArgument(
                "plant",
                default_value="structure",
                description="simulated rig's true finger: structure or frem",
            ),
            DeclareLaunchArgument(
                "camera",
                default_value="virtual",
                description="virtual, none, or a VideoCapture device index/path",
            ),
            DeclareLaunchArgument(
                "record", default_value="", description="bag directory to record to (empty: none)"
            ),
            DeclareLaunchArgument(
                "storage", default_value="sqlite3", description="sqlite3 or mcap"
            ),
            DeclareLaunchArgument(
                "flush_period",
                default_value="1.0",
                description="recorder: what was received longer ago survives a crash [s]",
            ),
            DeclareLaunchArgument(
                "run_dir",
                default_value="",
                description="per-run directory (simulated pty, logs); empty: a new one",
            ),
            DeclareLaunchArgument(
                "cpu_dma_latency",
                default_value="-1",
                description="model node PM QoS CPU latency request [us], -1: none "
                "(docs/realtime.md)",
            ),
            DeclareLaunchArgument(
                "realtime_priority",
                default_value="0",
                description="model node SCHED_FIFO priority 1..99, 0: normal scheduling",
            ),
            *[
                SetEnvironmentVariable(k, v) for k, v in dds_environment().items()
            ],  # camera frames on SHM
            OpaqueFunction(function=_nodes),
        ]
    )
