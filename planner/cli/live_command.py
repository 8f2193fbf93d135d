"""`dnbv live --ros1 | --ros2`: the live node in a real cell (planner.io.ros.live_node; docs/live-cell.md)."""

from __future__ import annotations

import json
import logging
import sys

from planner.base.errors import InputError
from planner.base.validate import cli_integer
from planner.cli.options import add_bag_options, parse_weights

LIVE_POLICY_NAMES = ("paper", "hysteresis", "predictive")  # planner.tracking.live_tracker.LIVE_POLICIES


def node_settings(args):
    """The `planner.io.ros.live_node.NodeSettings` of the command line (InputError: one line)."""
    from planner.cell.protective_stop import StopModel
    from planner.core.objective import Weights
    from planner.io.ros import live_node
    from planner.io.ros.cell_template import load_cell_template
    from planner.io.ros.tf_tree import read_calibration
    from planner.tracking.policies import PolicySettings

    if args.m0 < 1:
        raise InputError(f"--m0: expected an integer ≥ 1, got {args.m0}")
    if args.start < 1:
        raise InputError(f"--start: expected a 1-based view ≥ 1, got {args.start}")
    weights = parse_weights(args.weights) if args.weights else Weights.paper()
    ros1 = bool(args.ros1)
    default_topic = live_node.ROS1_TRAJECTORY_TOPIC if ros1 else live_node.ROS2_TRAJECTORY_TOPIC
    return live_node.NodeSettings(
        world_frame=args.world_frame,
        sensors=live_node.parse_sensor_topics(args.topics),
        policy=args.policy,
        start=args.start - 1,
        rate_hz=args.rate,
        tolerance_s=args.tolerance,
        wait_s=args.wait,
        calibration=read_calibration(args.calibration) if args.calibration else {},
        base_frame=args.base_frame or "base_link",
        joints_topic=args.joints_topic or "/joint_states",
        template=load_cell_template(args.cell) if args.cell else None,
        trajectory_topic=args.trajectory_topic or default_topic,
        decisions_topic=args.decisions_topic,
        markers_topic=args.markers_topic,
        dry_run=args.dry_run,
        policy_settings=PolicySettings(weights=weights, m0=args.m0, stop=StopModel() if args.stop == "on" else None),
    )


def transport_module(ros1: bool):
    """The transport module, imported only now (its packages are optional)."""
    try:
        if ros1:
            from planner.io.ros import ros1_transport as transport
        else:
            from planner.io.ros import ros2_transport as transport
    except ImportError as error:
        need = (
            "Debian's ROS 1 packages (apt-get install ros-core python3-rospy python3-sensor-msgs "
            "python3-trajectory-msgs python3-tf2-msgs python3-visualization-msgs python3-std-msgs)"
            if ros1
            else "the cyclonedds package (pip install 'dnbv-studio[ros]')"
        )
        raise InputError(f"--{'ros1' if ros1 else 'ros2'}: cannot import {error.name or error}: needs {need}") from None
    return transport


def command_live(args) -> int:
    settings = node_settings(args)  # the options first: a bad one is one line before any import
    transport = transport_module(bool(args.ros1))
    logging.basicConfig(level=logging.INFO, format="dnbv: %(message)s", stream=sys.stderr)
    print(
        f"dnbv: live on ROS {'1' if args.ros1 else '2'}: {len(settings.sensors)} sensor(s), policy {settings.policy}, "
        f"{'dry run (no trajectory)' if settings.dry_run else 'moves on ' + settings.trajectory_topic}; Ctrl-C stops",
        file=sys.stderr,
    )
    node = transport.run(settings)
    from planner.io.ros.live_node import latency_summary

    summary = {
        "frames": len(node.decisions),
        "moves": sum(1 for d in node.decisions if d.get("moved")),
        "held_frames": sum(1 for d in node.decisions if d.get("frame") is not None and not d.get("fresh")),
        "latency": latency_summary(node.latency_ms),
        "waiting_for": node.waiting_for(),
    }
    print(json.dumps(summary))
    print("dnbv: live: stopped", file=sys.stderr)
    return 0


def add_parser(sub) -> None:
    live = sub.add_parser(
        "live",
        help="the live node in a real cell: ROS sensors in, the UR10's moves out, every frame",
        description="Subscribes per sensor to a depth Image + CameraInfo (or a PointCloud2), /tf, /tf_static and "
        "/joint_states; plans every frame with the live tracker; publishes the moves (JointTrajectory), each "
        "frame's decision (std_msgs/String JSON) and the dome (MarkerArray). docs/live-cell.md.",
    )
    which = live.add_mutually_exclusive_group(required=True)
    which.add_argument("--ros1", action="store_true", help="ROS 1 (rospy; ROS_MASTER_URI)")
    which.add_argument("--ros2", action="store_true", help="ROS 2 over Cyclone DDS (ROS_DOMAIN_ID, CYCLONEDDS_URI)")
    add_bag_options(live, world_required=True)
    live.add_argument("--policy", choices=LIVE_POLICY_NAMES, required=True, help="the live tracking policy")
    live.add_argument("--start", type=cli_integer, required=True, help="1-based view the arm is at when it starts")
    live.add_argument("--weights", help="NOCC,VIS,DIST,JT; default: the paper's")
    live.add_argument("--m0", type=cli_integer, default=3, help="occlusion threshold (voxels), default 3")
    live.add_argument(
        "--trajectory-topic",
        help="JointTrajectory topic (default: the UR driver's, /scaled_pos_joint_traj_controller/command on ROS 1, "
        "/scaled_joint_trajectory_controller/joint_trajectory on ROS 2)",
    )
    live.add_argument("--decisions-topic", default="/dnbv/decisions", help="std_msgs/String JSON per frame")
    live.add_argument("--markers-topic", default="/dnbv/dome", help="visualization_msgs/MarkerArray of the dome")
    live.add_argument(
        "--wait", type=float, default=0.05, help="s past the tolerance a late sensor is waited for (default 0.05)"
    )
    live.add_argument("--dry-run", action="store_true", help="publish decisions and markers, no trajectory")
    live.add_argument(
        "--stop",
        choices=("on", "off"),
        default="off",
        help="hysteresis and predictive stop the arm on the way when a hand comes near its path (on: an empty "
        "trajectory stops it, the UR10 brakes; moves leave 7 cm clear) or not (off, the default)",
    )
    live.set_defaults(run=command_live)
