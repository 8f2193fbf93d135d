"""`dnbv live --ros1`: the live node (`planner.io.ros.live_node`) on ROS 1 through rospy.

Debian's ROS 1 packages (``ros-core``, ``python3-rospy``, ``python3-sensor-msgs``,
``python3-trajectory-msgs``, ``python3-tf2-msgs``, ``python3-visualization-msgs``,
``python3-std-msgs``) install rospy and the message modules for Debian's own Python into
`ROS1_PACKAGES`; they are pure Python. This module adds that folder at the *end* of
``sys.path`` (the project's own packages — numpy, PyYAML — keep precedence; rospy's other needs,
rospkg, rosgraph, genpy, come from that folder) and imports rospy from it, so the node runs in the
project's Python (any 3.x rospy supports: checked with the project's CPython 3.11 and Debian
bookworm's rospy 1.15). ROS_MASTER_URI and ROS_IP / ROS_HOSTNAME are rospy's own.

rospy calls each subscriber on a thread of its own; the callbacks only queue the messages, and
the loop feeds them to the node in stamp order (the node is single-threaded), calls ``tick``
every 0.1 s, and ends on Ctrl-C with rospy shut down. The node's outgoing messages (rosbags ROS 2
objects) are copied field by field into rospy's classes (`to_rospy`: ``sec``/``nanosec`` →
``secs``/``nsecs``, ROS 2-only fields left out).
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from planner.io.ros.live_node import LiveNode, NodeSettings

ROS1_PACKAGES = "/usr/lib/python3/dist-packages"
if ROS1_PACKAGES not in sys.path:
    sys.path.append(ROS1_PACKAGES)

import rospy  # noqa: E402  # pyright: ignore[reportMissingImports]
from sensor_msgs import msg as sensor_msgs  # noqa: E402  # pyright: ignore[reportMissingImports]
from std_msgs import msg as std_msgs  # noqa: E402  # pyright: ignore[reportMissingImports]
from tf2_msgs import msg as tf2_msgs  # noqa: E402  # pyright: ignore[reportMissingImports]
from trajectory_msgs import msg as trajectory_msgs  # noqa: E402  # pyright: ignore[reportMissingImports]
from visualization_msgs import msg as visualization_msgs  # noqa: E402  # pyright: ignore[reportMissingImports]

ROLE_CLASSES = {
    "image": sensor_msgs.Image,
    "cloud": sensor_msgs.PointCloud2,
    "camera_info": sensor_msgs.CameraInfo,
    "tf": tf2_msgs.TFMessage,
    "joint_state": sensor_msgs.JointState,
    "trajectory": trajectory_msgs.JointTrajectory,
    "decision": std_msgs.String,
    "markers": visualization_msgs.MarkerArray,
}
TICK_S = 0.1
QUEUE = 64  # per subscriber


def to_rospy(message, cls):
    """A rosbags (ROS 2) message copied into the rospy class ``cls`` field by field."""
    out = cls()
    for name, kind in zip(cls.__slots__, cls._slot_types, strict=True):
        if not hasattr(message, name):
            continue  # a ROS 1 field ROS 2 lacks (Header.seq): rospy's default
        setattr(out, name, _value(getattr(message, name), kind, getattr(out, name)))
    return out


def _value(value, kind: str, default):
    if kind in ("time", "duration"):
        maker = rospy.Time if kind == "time" else rospy.Duration
        return maker(int(value.sec), int(value.nanosec))
    if kind == "uint8[]" or kind.startswith("uint8["):
        return np.asarray(value, dtype=np.uint8).tobytes()
    if kind.endswith("]"):
        element = kind[: kind.index("[")]
        if "/" in element or element == "Header":
            cls = _class_of(element)
            return [to_rospy(v, cls) for v in value]
        return list(np.asarray(value).tolist()) if isinstance(value, np.ndarray) else list(value)
    if hasattr(default, "__slots__") and hasattr(default, "_slot_types"):
        return to_rospy(value, type(default))
    return value


def _class_of(name: str):
    import importlib

    package, _, kind = name.rpartition("/")
    package = package or "std_msgs"
    return getattr(importlib.import_module(f"{package}.msg"), kind)


def _stamp(message) -> int:
    header = getattr(message, "header", None)
    if header is None:
        transforms = getattr(message, "transforms", None)
        header = transforms[0].header if transforms else None
    return 0 if header is None else int(header.stamp.secs) * 1_000_000_000 + int(header.stamp.nsecs)


def run(settings: NodeSettings, stop: threading.Event | None = None) -> LiveNode:
    """Run the node until Ctrl-C or ``stop``; the node (its decisions, latencies) back."""
    rospy.init_node("dnbv_live", disable_signals=True)
    publishers = {
        topic: rospy.Publisher(topic, ROLE_CLASSES[kind], queue_size=10)
        for topic, kind in settings.publications().items()
    }
    kinds = settings.publications()

    def publish(topic: str, kind: str, message) -> None:
        publishers[topic].publish(to_rospy(message, ROLE_CLASSES[kinds[topic]]))

    node = LiveNode(settings, publish)
    subscribers, inbox = _subscribe(settings.subscriptions())
    # what a caller may wait for (printed: rospy takes the logging over into its own files)
    print(f"dnbv: live: subscribed to {len(subscribers)} topic(s)", file=sys.stderr, flush=True)
    _spin(subscribers, inbox, node.on_message, node.tick, stop)
    return node


def watch(view, stop: threading.Event, on_start: Callable[[], None] | None = None) -> None:
    """Feed a `planner.io.ros.live_view.LiveView` what it watches (its ``topics()``: the node's
    inputs and decisions) until ``stop`` is set: `dnbv serve --live ros1`. A node of its own
    (``dnbv_watch``, anonymous) in the app's process, beside the cell's ``dnbv_live``."""
    rospy.init_node("dnbv_watch", anonymous=True, disable_signals=True)
    subscribers, inbox = _subscribe(view.topics())
    if on_start is not None:
        on_start()
    _spin(subscribers, inbox, view.on_message, lambda: None, stop)


def _subscribe(topics: dict[str, str]) -> tuple[list, queue.Queue]:
    """(rospy subscribers of ``topics`` (topic → role), the queue their callbacks fill with
    (topic, message))."""
    inbox: queue.Queue = queue.Queue()
    subscribers = [
        rospy.Subscriber(
            topic,
            ROLE_CLASSES[role],
            lambda message, topic=topic: inbox.put((topic, message)),
            queue_size=QUEUE,
            buff_size=2**26,
            tcp_nodelay=True,
        )
        for topic, role in topics.items()
    ]
    return subscribers, inbox


def _spin(subscribers: list, inbox: queue.Queue, on_message, tick, stop: threading.Event | None) -> None:
    """Feed what the subscribers queue, in stamp order, to ``on_message`` and ``tick`` every
    `TICK_S` until Ctrl-C, rospy's shutdown or ``stop``; then unregister and shut rospy down."""
    try:
        while not rospy.is_shutdown() and (stop is None or not stop.is_set()):
            batch = []
            try:
                batch.append(inbox.get(timeout=TICK_S))
                while True:
                    batch.append(inbox.get_nowait())
            except queue.Empty:
                pass
            received = time.perf_counter()
            batch.sort(key=lambda item: _stamp(item[1]))
            for topic, message in batch:
                on_message(topic, message, received)
            tick()
    except KeyboardInterrupt:
        pass
    finally:
        for subscriber in subscribers:
            subscriber.unregister()
        rospy.signal_shutdown("dnbv: stopped")
