"""The live node's core: a cell's ROS messages in, the arm's moves out, one frame at a time, with
no ROS in it (`LiveNode.on_message` takes decoded messages: rosbags', rospy's or Cyclone DDS's
objects; a transport — `planner.io.ros.ros2_transport`, `planner.io.ros.ros1_transport` —
subscribes and publishes).

Topics in: per sensor a depth ``sensor_msgs/Image`` with its ``CameraInfo`` (or a
``PointCloud2``), ``/tf`` and ``/tf_static``, the arm's ``JointState`` (default
``/joint_states``). Synchronised as a bag's frames are (`planner.io.ros.frame_sync.LiveFrameSync`:
the same `nearest_messages` and `hold_stale`), decoded as a bag's (`SensorDecoder`), tracked by
`planner.tracking.live_tracker.LiveTracker` under the policy every frame.

Start-up. The node waits for every depth sensor's CameraInfo (the first valid one is used) and
for each sensor's frame to be known to tf (or the calibration) up to the world frame; sensor
messages that come before are kept (the last `PENDING` per sensor) and read once it can. The
sensors' poses and the robot base pose are read then and kept (the cell's sensors are fixed,
as a bag's first frame fixes them); later ``/tf`` is not read.

Topics out: the move as ``trajectory_msgs/JointTrajectory`` on the trajectory topic (header
stamp 0: "start now"; the UR drivers' controllers execute it on arrival), and a protective stop
on the way (`planner.tracking.arm_stepper.ArmStepper`) as an empty one there (the controller stops
the arm and holds it), then the rest of the way once it is clear; each frame's decision
as ``std_msgs/String`` holding one JSON object (`decision`); the dome as
``visualization_msgs/MarkerArray``, published when its colours change (the held view, the view
headed to, the occluded views).

Safe by default. A frame without a fresh message from every sensor (dropped: none within the
tolerance; stale: the previous frame's again) commands no move: the arm at rest holds its view
(a move already under way goes on: the robot has it), the decision says which sensors were not
fresh, and the node moves again on the first fresh frame. A sensor that goes silent is waited
for ``wait_s`` past the tolerance (on the other sensors' clock), then its last data are held.
When every sensor is silent no frame can be made: `LiveNode.tick` reports the silent ones (every
``stale_after_s`` s of wall time). A malformed message (an image whose size is not its
CameraInfo's, an unknown encoding, a non-finite pose or joint state, a message without the
fields) is logged once per topic and skipped. ``dry_run``: decisions and markers, no trajectory.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner.base.errors import InputError
from planner.cell.arm_capsules import link_capsules
from planner.cell.motion_timing import DEFAULT_TOPIC
from planner.cell.scene_spec import Scene, Sensor
from planner.core.decision import occluded_views
from planner.io.ros.bag_messages import (
    DEFAULT_BASE_FRAME,
    DEFAULT_JOINTS_TOPIC,
    FRAME_RATE_HZ,
    TF_TOPICS,
    SensorDecoder,
    camera_intrinsics,
    decode_depth_encoding_check,
    frame_name,
    stamp_ns,
    ur10_joints_of,
)
from planner.io.ros.cell_template import recorded_cell
from planner.io.ros.frame_sync import LiveFrameSync, SyncedFrame, interpolate_joints
from planner.io.ros.node_messages import decision_message, dome_markers, halt_message, move_message
from planner.io.ros.tf_tree import Poses, TfTree, add_tf_message
from planner.perception.live_planner import SensorFrame
from planner.tracking.live_tracker import LiveTracker, TrackerStep
from planner.tracking.policies import PolicySettings
from planner.tracking.sequence_tracking import move_reason

log = logging.getLogger("dnbv.live")
LIVE = Path("live")  # what the tf reader's messages name in place of a bag

ROS1_TRAJECTORY_TOPIC = "/scaled_pos_joint_traj_controller/command"  # ur_robot_driver (ROS 1)
ROS2_TRAJECTORY_TOPIC = DEFAULT_TOPIC  # ur_robot_driver (ROS 2): /scaled_joint_trajectory_controller/joint_trajectory
DECISIONS_TOPIC = "/dnbv/decisions"
MARKERS_TOPIC = "/dnbv/dome"
PENDING = 64  # sensor messages kept per sensor before the node can read them
JOINT_KEEP_S = 2.0  # s of joint states kept (the frames are decided within a few periods)
CLOUD_PARTS = ("points", "cloud")  # a topic whose last name part holds one of these is a PointCloud2


@dataclass(frozen=True)
class SensorTopic:
    """One sensor: ``kind`` "depth" (an Image and its ``info_topic`` CameraInfo) or "cloud"."""

    name: str
    topic: str
    kind: str
    info_topic: str | None = None


def parse_sensor_topics(text: str | None) -> tuple[SensorTopic, ...]:
    """``--topics`` of a live cell: NAME=TOPIC,... — a depth image as NAME=IMAGE[:INFO] (INFO
    default ``<IMAGE's namespace>/camera_info``), a PointCloud2 as NAME=TOPIC where the topic's
    last name part contains "points" or "cloud" (the drivers' names: /kinect2/sd/points,
    /camera/depth/color/points). InputError (one line) otherwise."""
    if not text or not text.strip():
        raise InputError("--topics: required for a live cell: NAME=IMAGE[:INFO],... or NAME=POINTS,...")
    out, names = [], set()
    for part in (p.strip() for p in text.split(",") if p.strip()):
        name, sep, spec = part.partition("=")
        name, spec = name.strip(), spec.strip()
        if not sep or not name or not spec.startswith("/") or "/" in name:
            raise InputError(f"--topics: {part!r}: expected NAME=/TOPIC (a name without '/', an absolute topic)")
        if name in names:
            raise InputError(f"--topics: sensor {name!r} named twice")
        names.add(name)
        topic, _, info = spec.partition(":")
        last = topic.rsplit("/", 1)[-1].lower()
        if not info and any(p in last for p in CLOUD_PARTS):
            out.append(SensorTopic(name, topic, "cloud"))
        else:
            out.append(SensorTopic(name, topic, "depth", info or f"{topic.rsplit('/', 1)[0]}/camera_info"))
    return tuple(out)


@dataclass(frozen=True)
class NodeSettings:
    """What the node is told (the command line's `dnbv live` options; module docstring).
    start: 0-based view (None: the first reachable); tolerance_s: default half a period;
    wait_s: how far (s, on the sensors' clock) past the tolerance a late sensor is waited for;
    ended_after_s: s of wall time with no sensor message after which the streams are taken to
    have ended and the frames still open are decided with what came (so the last frame is
    decided too); a shorter stall — a loaded machine, a publisher's hiccup — decides nothing
    early, where a frame decided early would hold the sensors whose messages were still coming;
    calibration: frame → 4×4 world ← frame; template: the cell spec (None: the demo workcell)."""

    world_frame: str
    sensors: tuple[SensorTopic, ...]
    policy: str = "predictive"
    start: int | None = None
    rate_hz: float = FRAME_RATE_HZ
    tolerance_s: float | None = None
    wait_s: float = 0.05
    ended_after_s: float = 0.5
    calibration: Mapping[str, np.ndarray] = field(default_factory=dict)
    base_frame: str | None = DEFAULT_BASE_FRAME
    joints_topic: str | None = DEFAULT_JOINTS_TOPIC
    template: Scene | None = None
    trajectory_topic: str = ROS2_TRAJECTORY_TOPIC
    decisions_topic: str = DECISIONS_TOPIC
    markers_topic: str = MARKERS_TOPIC
    dry_run: bool = False
    policy_settings: PolicySettings | None = None
    stale_after_s: float = 1.0

    def __post_init__(self) -> None:  # before any transport starts: a bad option is one line
        if not self.sensors:
            raise InputError("live: no sensor topic")
        if not (isinstance(self.rate_hz, (int, float)) and math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise InputError(f"--rate: expected frames per second > 0, got {self.rate_hz!r}")
        if not (math.isfinite(self.tolerance) and self.tolerance >= 0):
            raise InputError(f"--tolerance: expected seconds ≥ 0, got {self.tolerance_s!r}")
        if not (math.isfinite(self.wait_s) and self.wait_s >= 0):
            raise InputError(f"--wait: expected seconds ≥ 0, got {self.wait_s!r}")
        if not (math.isfinite(self.ended_after_s) and self.ended_after_s > 0):
            raise InputError(f"live: ended_after_s: expected seconds > 0, got {self.ended_after_s!r}")

    @property
    def tolerance(self) -> float:
        return 0.5 / self.rate_hz if self.tolerance_s is None else float(self.tolerance_s)

    def subscriptions(self) -> dict[str, str]:
        """topic → what it carries: "image", "cloud", "camera_info", "tf", "joint_state"."""
        out = {topic: "tf" for topic in TF_TOPICS}
        for sensor in self.sensors:
            out[sensor.topic] = "image" if sensor.kind == "depth" else "cloud"
            if sensor.info_topic:
                out[sensor.info_topic] = "camera_info"
        if self.joints_topic:
            out[self.joints_topic] = "joint_state"
        return out

    def publications(self) -> dict[str, str]:
        """topic → what the node publishes there: "trajectory" (not with dry_run), "decision", "markers"."""
        out = {self.decisions_topic: "decision", self.markers_topic: "markers"}
        if not self.dry_run:
            out[self.trajectory_topic] = "trajectory"
        return out


Publish = Callable[[str, str, object], None]  # (topic, kind, rosbags message)


class LiveNode:
    """The node's core (module docstring): ``on_message(topic, message)`` for every message the
    transport receives, ``tick()`` now and then; it calls ``publish(topic, kind, message)`` with
    rosbags ROS 2 messages (kind: "trajectory", "decision", "markers"). ``decisions``: each frame's
    decision; ``latency_ms``: per frame, the arrival of the newest message it uses → its outputs
    published (the wait for a frame to be decided counted in)."""

    def __init__(
        self,
        settings: NodeSettings,
        publish: Publish,
        clock: Callable[[], float] = time.perf_counter,
        on_frame: Callable[[SyncedFrame, np.ndarray | None], None] | None = None,
    ):
        """``on_frame``: a watcher's node (`planner.io.ros.live_view`): no tracker, nothing
        decoded; each frame synchronised goes to ``on_frame(synced, arm_joints)`` (its items the
        messages served, undecoded: `decode` them) instead of planning."""
        self.settings, self.publish, self.clock = settings, publish, clock
        self.on_frame = on_frame
        self.world = frame_name(settings.world_frame)
        self.roles = settings.subscriptions()
        self._index = {s.topic: i for i, s in enumerate(settings.sensors)}
        self._info_of = {s.info_topic: i for i, s in enumerate(settings.sensors) if s.info_topic}
        self.tolerance_ns = int(round(settings.tolerance * 1e9))
        self.sync = LiveFrameSync(
            [s.name for s in settings.sensors], settings.rate_hz, self.tolerance_ns, int(round(settings.wait_s * 1e9))
        )
        self.tf = TfTree()
        self.intrinsics: list[dict | None] = [None] * len(settings.sensors)
        self.frame_ids: list[str | None] = [None] * len(settings.sensors)
        self.pending: list[list[tuple[int, object, float]]] = [[] for _ in settings.sensors]
        self.decoders: list[SensorDecoder] | None = None
        self.tracker: LiveTracker | None = None
        self.cell: Scene | None = None
        self.joint_stamps: list[int] = []
        self.joint_positions: list[np.ndarray] = []
        self.warned: set[str] = set()
        self.decisions: list[dict] = []
        self.latency_ms: list[float] = []
        self.refused = 0  # sensor messages not after their sensor's newest (a replay of old data)
        self._last_arrival = [math.nan] * len(settings.sensors)
        self._last_frame_wall = clock()
        self._last_tick_report = -math.inf
        self._heading: int | None = None
        self._shown: tuple | None = None  # the dome last published: held, heading, occluded views
        if on_frame is None:
            # what needs no cell, done before the transport subscribes: the arm's capsules fitted
            # to its meshes (1–2 s, once per process), so the first frames wait only for the cell's
            # own set-up (its labeller, every move timed: `LiveTracker`)
            link_capsules()

    # ------------------------------------------------------------ messages in

    def on_message(self, topic: str, message, received: float | None = None) -> None:
        """One message received on ``topic`` at ``received`` (the clock's s; default now)."""
        received = self.clock() if received is None else received
        role = self.roles.get(topic)
        try:
            if role == "tf":
                if self.decoders is None:  # the cell's poses are read once, at the start
                    add_tf_message(self.tf, message, topic, LIVE)
            elif role == "camera_info":
                i = self._info_of[topic]
                if self.intrinsics[i] is None:
                    self.intrinsics[i] = camera_intrinsics(message, topic)
                if self.frame_ids[i] is None:  # the image's frame (ROS's convention): the pose known before any image
                    self.frame_ids[i] = frame_name(message.header.frame_id)
            elif role == "joint_state":
                self._joint_state(message, topic)
            elif role in ("image", "cloud"):
                self._sensor_message(self._index[topic], message, received)
            else:
                return
        except (InputError, ValueError, TypeError, AttributeError, KeyError, IndexError) as error:
            self.warn(topic, f"topic {topic}: message skipped: {error}")
            return
        if self.decoders is None:
            self._try_start()
        if self.decoders is not None:
            for synced in self.sync.ready():
                self._frame(synced)

    def warn(self, topic: str, text: str) -> None:
        """Log ``text`` once per topic (a malformed stream would flood the log)."""
        if topic not in self.warned:
            self.warned.add(topic)
            log.warning("%s (further problems on this topic are not logged)", " ".join(text.split()))

    def _joint_state(self, message, topic: str) -> None:
        q = ur10_joints_of(message, topic)
        stamp = stamp_ns(message.header)
        if self.joint_stamps and stamp <= self.joint_stamps[-1]:
            return
        self.joint_stamps.append(stamp)
        self.joint_positions.append(q)
        keep = stamp - int(JOINT_KEEP_S * 1e9)
        while len(self.joint_stamps) > 2 and self.joint_stamps[1] < keep:
            del self.joint_stamps[0], self.joint_positions[0]

    def _sensor_message(self, i: int, message, received: float) -> None:
        sensor = self.settings.sensors[i]
        if sensor.kind == "depth":
            decode_depth_encoding_check(message, sensor.topic)
        stamp = stamp_ns(message.header)
        if self.frame_ids[i] is None:
            self.frame_ids[i] = frame_name(message.header.frame_id)
        if self.decoders is None:
            self.pending[i] = (self.pending[i] + [(stamp, message, received)])[-PENDING:]
            return
        self._add(i, stamp, message, received)

    def _add(self, i: int, stamp: int, message, received: float) -> None:
        assert self.decoders is not None
        data = message if self.on_frame is not None else self.decoders[i].decode(message)  # InputError: skipped
        if self.sync.add(i, stamp, (data, received)):
            self._last_arrival[i] = received
        else:
            self.refused += 1
            self.warn(
                f"{self.settings.sensors[i].topic}#order",
                f"topic {self.settings.sensors[i].topic}: a message not after the sensor's newest "
                f"({stamp / 1e9:.3f} s): skipped (a publisher replaying older data?)",
            )

    # ------------------------------------------------------------ start-up

    def waiting_for(self) -> list[str]:
        """What the node still waits for before its first frame (empty once started)."""
        if self.decoders is not None:
            return []
        missing = []
        for i, sensor in enumerate(self.settings.sensors):
            if sensor.kind == "depth" and self.intrinsics[i] is None:
                missing.append(f"{sensor.info_topic} (CameraInfo of {sensor.name})")
            frame = self.frame_ids[i]
            if frame is None:
                missing.append(f"{sensor.topic} (sensor {sensor.name})")
            elif self._pose(frame) is None:
                missing.append(f"tf {self.world} ← {frame} (sensor {sensor.name})")
        return missing

    def _poses(self) -> Poses:
        at = max((p[-1][0] for p in self.pending if p), default=0)
        return Poses(self.tf, self.settings.calibration, self.world, at, LIVE)

    def _pose(self, frame: str) -> np.ndarray | None:
        try:
            return self._poses().pose(frame, f"frame {frame}")[0]
        except InputError:
            return None

    def _try_start(self) -> None:
        if self.waiting_for():
            return
        sensors = []
        for i, spec in enumerate(self.settings.sensors):
            frame = self.frame_ids[i]
            assert frame is not None
            pose = self._pose(frame)
            assert pose is not None
            sensors.append(Sensor(spec.name, pose, **(self.intrinsics[i] or {})))
        base = self._pose(frame_name(self.settings.base_frame)) if self.settings.base_frame else None
        notes = {"made_by": "planner.io.ros.live_node", "world_frame": self.world}
        self.cell = recorded_cell(self.settings.template, tuple(sensors), base, "<live cell>", notes)
        self.decoders = [
            SensorDecoder(spec.kind, spec.topic, spec.info_topic, sensor)
            for spec, sensor in zip(self.settings.sensors, sensors, strict=True)
        ]
        if self.on_frame is None:
            self._start_tracker()
        pending, self.pending = self.pending, [[] for _ in self.settings.sensors]
        for i, messages in enumerate(pending):
            for stamp, message, received in messages:
                try:
                    self._add(i, stamp, message, received)
                except (InputError, ValueError, TypeError, AttributeError) as error:
                    self.warn(self.settings.sensors[i].topic, f"topic {self.settings.sensors[i].topic}: {error}")

    def _start_tracker(self) -> None:
        assert self.cell is not None
        self.tracker = LiveTracker(
            self.cell,
            self.settings.policy,
            self.settings.start,
            self.settings.policy_settings,
            self.settings.rate_hz,
            record=False,
        )
        self.tracker.planner.warm_up()  # a cold first frame (1 s) would leave the node a second behind
        n = len(self.settings.sensors)
        log.info("live: tracking with %d sensor(s) under the %s policy", n, self.settings.policy)

    # ------------------------------------------------------------ frames out

    def decode(self, items: Sequence) -> tuple[dict, dict]:
        """(depths, clouds) by sensor name of a watcher's frame's items (its messages, undecoded)."""
        assert self.decoders is not None
        depths, clouds = {}, {}
        for spec, decoder, (message, _) in zip(self.settings.sensors, self.decoders, items, strict=True):
            (depths if spec.kind == "depth" else clouds)[spec.name] = decoder.decode(message)
        return depths, clouds

    def _frame(self, synced: SyncedFrame) -> None:
        clock = self.clock()
        arm = interpolate_joints(
            np.asarray(self.joint_stamps, dtype=np.int64),
            np.asarray(self.joint_positions, dtype=np.float64).reshape(-1, 6),
            synced.time_ns,
            self.tolerance_ns,
        )
        if self.on_frame is not None:
            self.on_frame(synced, arm)
            self._last_frame_wall = self.clock()
            return
        depths, clouds = {}, {}
        for spec, (data, _) in zip(self.settings.sensors, synced.items, strict=True):
            (depths if spec.kind == "depth" else clouds)[spec.name] = data
        frame = SensorFrame(synced.time_ns / 1e9, depths, clouds, arm_joints=arm)
        tracker = self.tracker
        assert tracker is not None
        fresh = not synced.report.held
        step = tracker.step(frame, hold=not fresh)
        moved = step.command is not None and not self.settings.dry_run
        if step.halt and not self.settings.dry_run:  # a protective stop: the driver stops the arm
            self.publish(self.settings.trajectory_topic, "trajectory", halt_message())
        if moved:
            assert step.command is not None
            self.publish(self.settings.trajectory_topic, "trajectory", move_message(step.command))
        decision = self.decision(step, synced, fresh, (self.clock() - clock) * 1e3, moved)
        self.decisions.append(decision)
        self.publish(self.settings.decisions_topic, "decision", decision_message(decision))
        cell = tracker.planner.cell
        occluded = occluded_views(cell.frame(step.counts), tracker.settings.m0)
        held = int(step.arm.held)
        shown = (held, decision["view"] - 1, occluded.tobytes())
        if shown != self._shown:  # the dome as it changes (RViz keeps the last marker: lifetime 0)
            self._shown = shown
            markers = dome_markers(
                cell.dome.positions_in_world, occluded, held, decision["view"] - 1, self.world, synced.time_ns
            )
            self.publish(self.settings.markers_topic, "markers", markers)
        arrived = max(at for _, at in synced.items)  # the newest message the frame uses
        self.latency_ms.append((self.clock() - arrived) * 1e3)
        self._last_frame_wall = self.clock()

    def decision(self, step: TrackerStep, synced: SyncedFrame, fresh: bool, ms: float, moved: bool) -> dict:
        """One frame's decision (JSON): as `dnbv track --live --decisions` records it — policy,
        start, frame, held (1-based, None in transit), view (the view held or headed to),
        camera_view, joints (that view's, rad), occluded, reason — plus the frame's stamp (s,
        the sensors' clock), fresh, dropped / stale sensors, the messages' offsets (ms), ms (the
        frame's planning), moved (a trajectory published), dry_run."""
        tracker = self.tracker
        assert tracker is not None
        held = int(step.arm.held)
        if step.arm.started is not None:
            self._heading = int(step.arm.started[1])
        elif step.arm.stop == "resume":  # on to the target, or back to the view it left
            self._heading = tracker.heading
        elif held >= 0:
            self._heading = held
        heading = self._heading if self._heading is not None else tracker.start
        if held < 0:
            reason = "in transit"
        elif not fresh:
            reason = "held: no fresh data from " + ", ".join(synced.report.held)
        else:
            reason = move_reason(held, heading, bool(step.occluded))
        report = synced.report.to_json()
        return {
            "policy": tracker.policy,
            "start": tracker.start + 1,
            "frame": synced.index,
            "stamp": synced.time_ns / 1e9,
            "held": held + 1 if held >= 0 else None,
            "view": heading + 1,
            "camera_view": int(step.arm.camera_view) + 1,
            "joints": [float(q) for q in tracker.planner.cell.kinematics.joints[heading]],
            "occluded": bool(step.occluded),
            "reason": reason,
            "fresh": fresh,
            "dropped": report["dropped"],
            "stale": report["stale"],
            "offsets_ms": report["offsets_ms"],
            "ms": round(ms, 3),
            "moved": moved,
            "dry_run": self.settings.dry_run,
        }

    def tick(self) -> None:
        """Now and then (the transport's loop): with no sensor message for ``ended_after_s`` s
        (wall time), decide the frames still open with what came (`LiveFrameSync.flush`: the
        stream has ended, its last frame is not left undecided); with no frame for
        ``stale_after_s`` s, publish a decision that says what the node waits for (start-up) or
        which sensors are silent."""
        now = self.clock()
        ended = self.settings.ended_after_s  # s of wall time with no sensor message
        heard = [t for t in self._last_arrival if not math.isnan(t)]
        if self.decoders is not None and heard and now - max(heard) > ended:
            for synced in self.sync.flush():  # the stream has ended: its last frame decided
                self._frame(synced)
        after = self.settings.stale_after_s
        if now - self._last_frame_wall < after or now - self._last_tick_report < after:
            return
        self._last_tick_report = now
        silent = [
            s.name
            for s, t in zip(self.settings.sensors, self._last_arrival, strict=True)
            if not (now - t < after)  # NaN: never heard
        ]
        waiting = self.waiting_for()
        decision = {
            "frame": None,
            "held": None,
            "reason": ("waiting for " + "; ".join(waiting)) if waiting else "no frame: silent " + ", ".join(silent),
            "silent": silent,
            "fresh": False,
            "moved": False,
            "dry_run": self.settings.dry_run,
        }
        log.warning("live: %s", decision["reason"])
        self.publish(self.settings.decisions_topic, "decision", decision_message(decision))


def latency_summary(latency_ms: Sequence[float]) -> dict:
    """Median and p95 (ms) of message in → outputs out, the first (cold) frame apart."""
    later = list(latency_ms)[1:]
    if not later:
        return {"frames": len(latency_ms), "median_ms": None, "p95_ms": None}
    return {
        "frames": len(latency_ms),
        "median_ms": float(np.median(later)),
        "p95_ms": float(np.percentile(later, 95)),
    }
