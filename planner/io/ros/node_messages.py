"""The live node's outgoing messages, built as ``rosbags``' ROS 2 Humble message objects (the
transports convert them field by field to their own classes: `planner.io.ros.ros2_types`,
`planner.io.ros.ros1_transport`): the move as ``trajectory_msgs/msg/JointTrajectory``, each
frame's decision as ``std_msgs/msg/String`` (one JSON object), the dome as
``visualization_msgs/msg/MarkerArray``."""

from __future__ import annotations

import functools
import json
from typing import Any

import numpy as np

from planner.cell.motion_timing import Trajectory, stop_message, trajectory_message

STRING = "std_msgs/msg/String"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
SPHERE_LIST = 7  # visualization_msgs/Marker
MARKER_ADD = 0
VIEW_COLOURS = {  # RGBA 0-1: a free view, an occluded one, the held view, the view the arm heads to
    "free": (0.6, 0.6, 0.6, 0.6),
    "occluded": (0.9, 0.2, 0.1, 0.8),
    "held": (0.1, 0.8, 0.2, 1.0),
    "heading": (0.2, 0.4, 1.0, 1.0),
}


@functools.lru_cache(maxsize=1)
def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def default_message(msgtype: str, **fields):
    """A message of ``msgtype`` (rosbags ROS 2 Humble) with ``fields`` set and every other field
    zero / empty, recursively (rosbags' classes take every field)."""
    store = typestore()
    definitions: Any = store.fielddefs[msgtype][1]  # [(name, (node type, detail))]
    values = {}
    for name, (node, detail) in definitions:
        if name in fields:
            values[name] = fields[name]
        elif node == 1:  # a base type
            kind = detail[0]
            values[name] = "" if kind == "string" else False if kind == "bool" else 0
        elif node == 2:  # a message
            values[name] = default_message(detail)
        elif node == 3:  # an array of fixed length
            (sub, sub_detail), length = detail
            values[name] = (
                np.zeros(length, dtype=_NUMPY[sub_detail[0]])
                if sub == 1 and sub_detail[0] in _NUMPY
                else [default_message(sub_detail) if sub == 2 else "" for _ in range(length)]
            )
        else:  # a sequence
            (sub, sub_detail), _ = detail
            values[name] = np.zeros(0, dtype=_NUMPY[sub_detail[0]]) if sub == 1 and sub_detail[0] in _NUMPY else []
    return store.types[msgtype](**values)


_NUMPY = {
    "uint8": np.uint8,
    "int8": np.int8,
    "uint16": np.uint16,
    "int16": np.int16,
    "uint32": np.uint32,
    "int32": np.int32,
    "uint64": np.uint64,
    "int64": np.int64,
    "float32": np.float32,
    "float64": np.float64,
}


def move_message(command: Trajectory):
    """The JointTrajectory of a move (`planner.cell.motion_timing.trajectory_message`: header
    stamp 0, "start now"; the URDF joint names; points at 125 Hz from the arm's configuration)."""
    return trajectory_message(command)


def halt_message():
    """The JointTrajectory of a protective stop (`planner.cell.motion_timing.stop_message`: no points,
    the controller holds the arm where it is; its braking is the robot's)."""
    return stop_message()


def decision_message(decision: dict):
    """std_msgs/String holding the decision as one JSON object (`planner.io.ros.live_node`)."""
    return default_message(STRING, data=json.dumps(decision, separators=(",", ":")))


def dome_markers(positions: np.ndarray, occluded: np.ndarray, held: int, heading: int, world_frame: str, stamp_ns: int):
    """The dome as one SPHERE_LIST marker (namespace "dnbv_dome", id 0) of its N view positions
    ((N, 3) world m, ``world_frame``), coloured free / occluded / held / heading (`VIEW_COLOURS`;
    held −1 in transit), 3 cm spheres, in a MarkerArray."""
    store = typestore()
    T = store.types
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=world_frame
    )
    Point, Colour = T["geometry_msgs/msg/Point"], T["std_msgs/msg/ColorRGBA"]
    colours = []
    for view in range(len(positions)):
        key = "heading" if view == heading else "held" if view == held else "occluded" if occluded[view] else "free"
        colours.append(Colour(*VIEW_COLOURS[key]))
    points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in np.asarray(positions, dtype=np.float64)]
    pose: Any = default_message("geometry_msgs/msg/Pose")
    pose.orientation.w = 1.0
    marker = default_message(
        "visualization_msgs/msg/Marker",
        header=header,
        ns="dnbv_dome",
        id=0,
        type=SPHERE_LIST,
        action=MARKER_ADD,
        pose=pose,
        scale=T["geometry_msgs/msg/Vector3"](x=0.03, y=0.03, z=0.03),
        color=Colour(1.0, 1.0, 1.0, 1.0),
        points=points,
        colors=colours,
    )
    return T[MARKER_ARRAY](markers=[marker])
