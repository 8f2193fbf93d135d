"""`dnbv live --ros2` against a real DDS stack on loopback (planner.io.ros.ros2_transport): Cyclone
DDS on the lo interface, no multicast, a domain id of the test's own. A second participant
(tests/ros2_publisher.py, another process) publishes the bag's messages at their stamps; the node
(`python -m planner.cli live --ros2`, a third process) plans; this process reads its outputs.
The moves equal `dnbv track --bag … --policy P --live`'s; a sensor silent for 1 s, a malformed
message and a publisher restarted mid-run; and every type sent or received serialises byte for
byte as rosbags' CDR serialiser writes it (an independent check of ROS 2 wire compatibility)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds", reason="the ROS 2 transport needs the cyclonedds package (pip install '.[ros]')")

from live_cell import (  # noqa: E402
    POLICY,
    START,
    assert_node_as_its_core,
    reference_run,
    topics_option,
    trajectory_points,
    write_live_bag,
)

TESTS = Path(__file__).resolve().parents[2]
ROOT = TESTS.parent


@pytest.fixture(scope="module")
def live_bag(built_datasets, tmp_path_factory):
    folder = tmp_path_factory.mktemp("ros2")
    path, sensors = write_live_bag(built_datasets, folder)
    return path, sensors, reference_run(path, folder)


@pytest.fixture
def domain(monkeypatch):
    """A domain id of this test's own (other DDS users on the machine never hear it)."""
    value = str(100 + os.getpid() % 100)
    monkeypatch.setenv("ROS_DOMAIN_ID", value)
    monkeypatch.delenv("CYCLONEDDS_URI", raising=False)
    return value


class Outputs:
    """This process's participant reading the node's trajectories and decisions (reliable)."""

    def __init__(self):
        from cyclonedds.core import Policy, Qos
        from cyclonedds.sub import DataReader
        from cyclonedds.util import duration

        from planner.io.ros.ros2_transport import Ros2Participant

        self.dds = Ros2Participant()
        qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(1000))
        self.readers = {}
        for topic, msgtype in (
            ("/scaled_joint_trajectory_controller/joint_trajectory", "trajectory_msgs/msg/JointTrajectory"),
            ("/dnbv/decisions", "std_msgs/msg/String"),
        ):
            self.readers[topic] = DataReader(self.dds.participant, self.dds._topic(topic, msgtype), qos=qos)
        self.trajectories, self.decisions = [], []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self):
        from cyclonedds.internal import InvalidSample

        while not self.stop.is_set():
            for topic, reader in self.readers.items():
                for sample in reader.take(N=256):
                    if isinstance(sample, InvalidSample):  # the node's writer gone
                        continue
                    if topic == "/dnbv/decisions":
                        self.decisions.append(json.loads(sample.data))
                    else:
                        self.trajectories.append(trajectory_points(sample))
            time.sleep(0.01)

    def close(self):
        self.stop.set()
        self.thread.join()
        self.dds.close()


def run_cell(bag, sensors, publishers, extra=()):
    """The node, this process's reader and the publishers (each a list of extra arguments, run
    one after the other: a restart): (summary, frame decisions, trajectories, node stderr)."""
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{TESTS}"}
    node = subprocess.Popen(
        [sys.executable, "-m", "planner.cli", "live", "--ros2", "--world-frame", "world"]
        + ["--topics", topics_option(sensors), "--policy", POLICY, "--start", str(START), *extra],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    outputs = Outputs()
    try:
        for arguments in publishers:
            done = subprocess.run(
                [sys.executable, str(TESTS / "ros2_publisher.py"), str(bag), *arguments],
                env=env,
                capture_output=True,
                text=True,
                timeout=300,
            )
            assert done.returncode == 0, done.stderr
        time.sleep(2.0)
        node.send_signal(signal.SIGINT)  # Ctrl-C
        out, err = node.communicate(timeout=60)
    finally:
        if node.poll() is None:
            node.kill()
        outputs.close()
    assert node.returncode == 0, err
    assert "Traceback" not in err and "dnbv: live: stopped" in err, err
    frames = [d for d in outputs.decisions if d.get("frame") is not None]
    return json.loads(out.strip().splitlines()[-1]), frames, outputs.trajectories, err


def test_the_ros2_node_moves_as_dnbv_track_bag_live(live_bag, domain):
    path, sensors, reference = live_bag
    summary, decisions, trajectories, _ = run_cell(path, sensors, [["--speed", "0.5"]])
    assert_node_as_its_core(decisions, trajectories, path, sensors, reference)
    assert summary["frames"] == len(decisions) and summary["latency"]["median_ms"] > 0


def test_a_publisher_restarted_mid_run_and_a_malformed_message(live_bag, domain):
    path, sensors, reference = live_bag
    image = f"/{sensors[0]}/depth/image_raw"
    summary, decisions, trajectories, err = run_cell(
        path,
        sensors,
        [["--part", "first", "--speed", "0.5", "--malformed", image], ["--part", "second", "--speed", "0.5"]],
    )
    assert err.count(f"topic {image}: message skipped") == 1, err
    assert len(decisions) >= 55 and [d["frame"] for d in decisions] == list(range(len(decisions)))
    malformed = decisions[2]  # the image topic's third message: frame 2's, skipped
    assert not malformed["fresh"] and sensors[0] in malformed["dropped"] + malformed["stale"], malformed  # held
    assert not any(d["moved"] for d in decisions if not d["fresh"])
    # the node's core fed the messages the node had in time: the same decisions and moves (the
    # dropped frames are the malformed image's and any a loaded machine's transport delayed)
    assert_node_as_its_core(decisions, trajectories, path, sensors, reference)


def test_a_sensor_silent_for_one_second_holds_then_resumes(live_bag, domain):
    """Its messages from 0.5 s to 1.5 s not sent: those frames hold it and make no move, the frames
    after have it again, and the node decides as its core fed the same messages (a loaded
    machine's transport may hold a sensor at a frame outside the gap too: the core is fed that)."""
    path, sensors, reference = live_bag
    silent = f"/{sensors[1]}/depth/image_raw"
    summary, decisions, trajectories, _ = run_cell(path, sensors, [["--speed", "0.5", "--silent", f"{silent}:0.5:1.5"]])
    by_frame = {d["frame"]: d for d in decisions}
    for k in range(16, 45):  # within the gap (its ends: frames 15 and 45)
        assert sensors[1] in by_frame[k]["dropped"] + by_frame[k]["stale"] and not by_frame[k]["moved"], by_frame[k]
    after = [d for d in decisions if d["frame"] > 47]
    assert after and sum(sensors[1] not in d["dropped"] + d["stale"] for d in after) >= len(after) // 2
    assert not any(d["moved"] for d in decisions if not d["fresh"])
    assert summary["held_frames"] == sum(not d["fresh"] for d in decisions)
    assert_node_as_its_core(decisions, trajectories, path, sensors, reference)


def test_every_message_type_serialises_as_rosbags_cdr(live_bag):
    """The IDL structs of every type the node reads or writes, filled from the bag's messages and
    the node's own outputs, serialise to rosbags' CDR bytes exactly; and read back equal."""

    from planner.cell.motion_timing import time_path
    from planner.io.ros import node_messages, ros2_types
    from planner.io.ros.bag_messages import open_reader

    store = node_messages.typestore()
    path, sensors, _ = live_bag
    reader = open_reader(path)
    samples = {}
    for connection, _, raw in reader.messages():
        samples.setdefault(connection.msgtype, (raw, reader.deserialize(raw, connection.msgtype)))
    reader.close()
    command = time_path(np.array([[0.0, -1.5, 1.2, -1.0, -1.57, 0.0], [0.3, -1.2, 1.0, -0.9, -1.5, 0.2]]))
    mine = [
        node_messages.move_message(command),
        node_messages.halt_message(),  # a protective stop: no points
        node_messages.decision_message({"frame": 3, "reason": "better view"}),
        node_messages.dome_markers(np.random.default_rng(0).random((20, 3)), np.arange(20) % 3 == 0, 2, 5, "world", 7),
    ]
    assert {"sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "tf2_msgs/msg/TFMessage"} <= set(samples)
    assert "sensor_msgs/msg/JointState" in samples
    cloud = node_messages.default_message("sensor_msgs/msg/PointCloud2", height=1, width=2, point_step=12)
    cloud.data = np.arange(24, dtype=np.uint8)
    for message in [m for _, m in samples.values()] + mine + [cloud]:
        msgtype = message.__msgtype__
        wire = bytes(ros2_types.to_idl(message).serialize())
        assert wire == bytes(store.serialize_cdr(message, msgtype)), msgtype
        back = ros2_types.idl_type(msgtype).deserialize(wire)
        assert bytes(back.serialize()) == wire, msgtype
    for raw, message in samples.values():  # the bag's own bytes (rosbags wrote them) too
        assert bytes(ros2_types.to_idl(message).serialize()) == bytes(raw)


def test_a_message_written_raw_reads_back_as_its_cdr(domain):
    """`Ros2Participant.write` sends rosbags' CDR bytes raw: a reader of the IdlStruct type gets
    the message, and its bytes are rosbags' (a trajectory and the dome's markers)."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.sub import DataReader
    from cyclonedds.util import duration

    from planner.cell.motion_timing import time_path
    from planner.io.ros import node_messages, ros2_transport

    store = node_messages.typestore()
    command = time_path(np.array([[0.0, -1.5, 1.2, -1.0, -1.57, 0.0], [0.3, -1.2, 1.0, -0.9, -1.5, 0.2]]))
    markers = node_messages.dome_markers(np.random.default_rng(0).random((7, 3)), np.arange(7) % 2 == 0, 1, 3, "w", 5)
    dds = ros2_transport.Ros2Participant()
    try:
        qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10))
        for topic, message in (("/t", node_messages.move_message(command)), ("/m", markers)):
            msgtype = message.__msgtype__
            dds.writer(topic, msgtype)
            reader = DataReader(dds.participant, dds._topic(topic, msgtype), qos=qos)
            deadline = time.monotonic() + 10
            while dds.writers[topic].get_publication_matched_status().current_count == 0:
                assert time.monotonic() < deadline, "no match"
                time.sleep(0.01)
            dds.write(topic, message)
            got = []
            while not got and time.monotonic() < deadline:
                got = reader.take(N=4)
                time.sleep(0.01)
            assert len(got) == 1
            assert bytes(got[0].serialize()) == bytes(store.serialize_cdr(message, msgtype)), msgtype
    finally:
        dds.close()
