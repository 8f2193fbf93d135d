"""The live node's core without ROS (planner.io.ros.live_node): a bag's messages fed in log order
as decoded messages make the moves of `dnbv track --bag … --policy P --live` on that bag (the same
synchronisation, decoding and tracker); a silent sensor holds the view and the node resumes; a
malformed message is logged once per topic and skipped; --dry-run publishes no trajectory."""

from __future__ import annotations

import json
import logging
import math

import numpy as np
import pytest
from live_cell import (
    FRAMES,
    POLICY,
    START,
    assert_moves_equal,
    bag_messages_in_order,
    reference_run,
    run_node,
    topics_option,
    trajectory_points,
    write_live_bag,
)

from planner.base.errors import InputError
from planner.io.ros.frame_sync import LiveFrameSync, hold_stale, nearest_messages, plan_frames
from planner.io.ros.live_node import LiveNode, NodeSettings, latency_summary, parse_sensor_topics


@pytest.fixture(scope="module")
def live_bag(built_datasets, tmp_path_factory):
    folder = tmp_path_factory.mktemp("live")
    path, sensors = write_live_bag(built_datasets, folder)
    return path, sensors, reference_run(path, folder)


def test_the_node_fed_a_bag_moves_as_dnbv_track_bag_live(live_bag):
    path, sensors, reference = live_bag
    node, published = run_node(path, sensors)
    moves = [trajectory_points(m) for _, kind, m in published if kind == "trajectory"]
    assert_moves_equal(node.decisions, moves, reference)
    assert all(d["fresh"] for d in node.decisions)
    assert {t for t, k, _ in published if k == "trajectory"} == {"/scaled_joint_trajectory_controller/joint_trajectory"}
    markers = [m for _, kind, m in published if kind == "markers"]
    assert 2 <= len(markers) < len(node.decisions) and len(markers[0].markers[0].points) > 10  # when they change
    changes = 1 + sum(
        (a["held"], a["view"], a["occluded"]) != (b["held"], b["view"], b["occluded"])
        for a, b in zip(node.decisions, node.decisions[1:], strict=False)
    )
    assert len(markers) >= changes  # at least every change of the held / headed-to view
    summary = latency_summary(node.latency_ms)
    assert summary["frames"] == len(node.decisions) and summary["median_ms"] > 0


def test_dry_run_publishes_decisions_and_no_trajectory(live_bag):
    path, sensors, reference = live_bag
    node, published = run_node(path, sensors, dry_run=True)
    assert not [p for p in published if p[1] == "trajectory"]
    assert [d["frame"] for d in node.decisions] == list(range(len(node.decisions)))
    assert all(d["dry_run"] and not d["moved"] for d in node.decisions)


SILENT = range(20, 50)  # frames whose messages of one sensor never come (1 s at 30 Hz)


def silent_node(path, sensors, policy, start):
    silent_topic = f"/{sensors[1]}/depth/image_raw"
    first = None

    def keep(topic, message):
        nonlocal first
        if topic != silent_topic:
            return True
        stamp = message.header.stamp.sec * 10**9 + message.header.stamp.nanosec
        first = stamp if first is None else first
        return round((stamp - first) / 1e9 * 30) not in SILENT

    return run_node(path, sensors, keep=keep, policy=policy, start=start)


@pytest.mark.parametrize("policy, start", [("predictive", 11), ("paper", 3)])
def test_a_silent_sensor_holds_the_view_is_reported_stale_and_the_node_resumes(live_bag, policy, start, tmp_path):
    """predictive from view 11 moves at frame 25 (in the gap): held, no move commanded until data
    return; paper from view 3 moves at frames 0 and 56 (outside it): the node makes both."""
    path, sensors, _ = live_bag
    node, published = silent_node(path, sensors, policy, start)
    records, _ = reference_run(path, tmp_path, policy, start)
    by_frame = {d["frame"]: d for d in node.decisions}
    for k in range(21, 50):  # frame 20's nearest message of the silent sensor: none within 16.7 ms
        decision = by_frame[k]
        assert not decision["fresh"] and sensors[1] in decision["dropped"] + decision["stale"], decision
        assert not decision["moved"]
        if decision["held"] is not None:
            assert decision["reason"].startswith("held: no fresh data from") and decision["view"] == decision["held"]
    assert all(by_frame[k]["fresh"] for k in range(51, len(node.decisions)))
    # every frame made, none skipped, the last too (its sensors steady: no next message can be nearer)
    assert [d["frame"] for d in node.decisions] == list(range(len(FRAMES)))
    moves = [r["frame"] for r in records if r["held"] is not None and r["view"] != r["held"]]
    made = [d["frame"] for d in node.decisions if d["moved"]]
    if policy == "paper":
        assert moves == made == [0, 56]
    else:
        assert moves == [25] and made and all(k >= 50 for k in made)  # deferred to the first fresh frames


def test_a_malformed_message_is_logged_once_per_topic_and_skipped(live_bag, caplog):
    path, sensors, reference = live_bag
    image_topic, tf_topic = f"/{sensors[0]}/depth/image_raw", "/tf"
    spoilt = {"image": 0, "encoding": 0, "tf": 0}

    def spoil(topic, message):
        stamp = message.header.stamp if hasattr(message, "header") else None
        if topic == image_topic and stamp is not None and stamp.nanosec // 10**6 % 2 == 0 and spoilt["image"] < 3:
            spoilt["image"] += 1
            message.width -= 1  # not its CameraInfo's size
        elif topic == f"/{sensors[2]}/depth/image_raw" and spoilt["encoding"] < 2:
            spoilt["encoding"] += 1
            message.encoding = "rgb8"
        return True

    node_logs = []
    with caplog.at_level(logging.WARNING, logger="dnbv.live"):
        node, published = run_node(path, sensors, keep=spoil)
        node.on_message(tf_topic, _nan_tf(node))
        node.on_message(tf_topic, _nan_tf(node))
        node_logs = [r.getMessage() for r in caplog.records]
    assert spoilt["image"] == 3 and spoilt["encoding"] == 2
    for topic in (image_topic, f"/{sensors[2]}/depth/image_raw"):
        assert sum(topic in line for line in node_logs) == 1, node_logs
    assert any("CameraInfo" in line and "says" in line for line in node_logs)
    assert any("'rgb8'" in line for line in node_logs)
    assert len(node.decisions) >= len(FRAMES) - 3  # the skipped messages held, no frame lost


def _nan_tf(node):
    from planner.io.ros.node_messages import default_message

    transform = default_message("geometry_msgs/msg/TransformStamped", child_frame_id="x")
    transform.header.frame_id = "world"
    transform.transform.rotation.w = math.nan
    return default_message("tf2_msgs/msg/TFMessage", transforms=[transform])


def test_live_sync_decides_the_frames_a_bag_lays():
    """The incremental synchroniser serves, frame by frame, what plan_frames + hold_stale serve
    over the whole stream: jittered stamps, a gap of one sensor, a second sensor at 60 Hz."""
    rng = np.random.default_rng(3)
    period = 1e9 / 30
    stamps = [
        np.round(np.arange(90) * period + rng.integers(-8, 8, 90) * 1e6).astype(np.int64) + 10**12,
        np.round(np.arange(180) * period / 2 + rng.integers(-3, 3, 180) * 1e6).astype(np.int64) + 10**12 + 5 * 10**6,
    ]
    stamps[0] = np.sort(np.delete(stamps[0], range(30, 45)))
    stamps[1] = np.sort(stamps[1])

    class Stream:
        def __init__(self, s, name):
            self.stamps_ns, self.name, self.topic = s, name, name

    streams = [Stream(s, n) for s, n in zip(stamps, "ab", strict=True)]
    tolerance = int(period / 2)
    t0, times, choice = plan_frames(streams, 30.0, tolerance, "x")  # type: ignore[arg-type]
    served, fresh = hold_stale(streams, times, choice)  # type: ignore[arg-type]
    sync = LiveFrameSync("ab", 30.0, tolerance, int(0.05e9))
    events = sorted((int(t), s, j) for s, st in enumerate(stamps) for j, t in enumerate(st))
    got = []
    for t, s, j in events:
        assert sync.add(s, t, (s, j))
        got += sync.ready()
    assert len(got) >= len(times) - 2
    for frame in got:
        k = frame.index
        assert frame.time_ns == times[k]
        assert frame.items == tuple((s, int(served[k, s])) for s in range(2)), k
        assert (not frame.report.held) == bool(fresh[k].all())
    assert not sync.add(0, int(stamps[0][3]), None)  # older than the newest: refused
    assert nearest_messages(np.array([10, 20]), np.array([15]), 5)[0] == 0  # a tie: the earlier


def test_a_steady_sensor_stamped_before_the_frame_does_not_hold_it_back():
    """Sensor a is stamped 3 ms before each frame's time (b's stamps): with the steady rule a
    frame is decided on its last message's arrival (a's next one, ≥ 0.75 period later, can be no
    nearer); without it (steady None) a's next message is waited for, a period later. Both serve
    the same messages."""
    period, base = 1e9 / 30, 10**12
    b = [base + round(k * period) for k in range(30)]
    a = [t - 3_000_000 for t in b]
    events = [(s, t, k) for k in range(30) for s, t in ((0, a[k]), (1, b[k]))]

    def decided_after(steady):
        sync = LiveFrameSync("ab", 30.0, int(period / 2), int(0.05e9), steady=steady)
        out = {}
        for n, (s, t, k) in enumerate(events):
            sync.add(s, t, (s, k))
            out.update({f.index: (n, f.items) for f in sync.ready()})
        return out

    steady, waiting = decided_after(0.75), decided_after(None)
    assert all(steady[k][0] == 2 * k + 1 for k in range(1, 30))  # on b's message k: no wait
    assert all(waiting[k][0] == 2 * k + 2 for k in range(29))  # on a's message k + 1
    assert all(steady[k][1] == waiting[k][1] == ((0, k), (1, k)) for k in range(29))
    assert 29 in steady and 29 not in waiting  # the last frame: nothing more ever comes


def test_bad_topics_are_one_line_errors():
    for text, expected in (
        ("", "--topics: required"),
        ("kinect=depth/image", "an absolute topic"),
        ("a=/x/depth,a=/y/depth", "named twice"),
    ):
        with pytest.raises(InputError, match=expected):
            parse_sensor_topics(text)
    sensors = parse_sensor_topics(
        "k1=/kinect2/sd/image_depth_rect,k2=/kinect2_b/sd/points,r=/cam/depth/image:/cam/info"
    )
    assert [(s.kind, s.info_topic) for s in sensors] == [
        ("depth", "/kinect2/sd/camera_info"),
        ("cloud", None),
        ("depth", "/cam/info"),
    ]
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(InputError, match="ended_after_s: expected seconds > 0"):
            NodeSettings("world", sensors, ended_after_s=bad)


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--topics", "k=depth"], "--topics: 'k=depth': expected NAME=/TOPIC"),
        (["--topics", "k=/k/depth/image_raw", "--start", "0"], "--start: expected a 1-based view"),
        (["--topics", "k=/k/depth/image_raw", "--calibration", "/nonexistent.json"], "calibration file not found"),
        (["--topics", "k=/k/depth/image_raw", "--rate", "0"], "--rate: expected frames per second > 0"),
    ],
)
def test_dnbv_live_bad_options_are_one_line_exit_2(argv, expected, capsys):
    from planner.cli import main as cli

    args = ["live", "--ros2", "--world-frame", "world", "--policy", "paper", "--start", "3", *argv]
    code = cli.main(args)
    err = capsys.readouterr().err
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def test_dnbv_live_without_the_transport_package_is_one_line(monkeypatch, capsys):
    """--ros2 without cyclonedds (simulated: its import fails) names the package to install."""
    import builtins

    from planner.cli import main as cli

    real = builtins.__import__

    def no_cyclonedds(name, *args, **kwargs):
        if name.startswith("cyclonedds") or name.endswith("ros2_transport"):
            raise ImportError("No module named 'cyclonedds'", name="cyclonedds")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_cyclonedds)
    monkeypatch.delitem(__import__("sys").modules, "planner.io.ros.ros2_transport", raising=False)
    code = cli.main(
        ["live", "--ros2", "--world-frame", "world", "--policy", "paper", "--start", "3", "--topics", "k=/k/d"]
    )
    err = capsys.readouterr().err
    assert code == 2 and "cyclonedds" in err and "pip install" in err and len(err.strip().splitlines()) == 1, err


def test_the_node_fits_the_arm_before_its_first_frame(live_bag):
    """The self-filter's arm capsules (≈1 s to fit) are fitted when the node starts, not at its
    first frame (which would then be a second late, and the frames after it queued)."""
    from planner.cell import arm_capsules

    path, sensors, _ = live_bag
    arm_capsules.ARMS.clear()
    arm_capsules._fitted_capsules.cache_clear()
    settings = NodeSettings("world", parse_sensor_topics(topics_option(sensors)), POLICY, START - 1)
    node = LiveNode(settings, lambda topic, kind, message: None)
    for topic, message in bag_messages_in_order(path):
        if topic.endswith("/image_raw"):
            continue  # no sensor data: no frame
        node.on_message(topic, message)
    assert node.tracker is not None and not node.decisions
    assert arm_capsules._fitted_capsules.cache_info().currsize == 1 and arm_capsules.ARMS


def test_the_last_frame_is_decided_when_the_stream_ends(live_bag):
    """Without the steady rule the bag's last frame waits for messages that never come (three
    sensors are stamped before its time); once no sensor message has come for ``ended_after_s``
    of wall time, `tick` decides it with what came: every frame of the bag, the last too; a
    shorter stall (the tolerance + wait: a loaded machine's) decides nothing."""
    path, sensors, reference = live_bag
    now = [0.0]
    settings = NodeSettings("world", parse_sensor_topics(topics_option(sensors)), POLICY, START - 1)
    node = LiveNode(settings, lambda topic, kind, message: None, clock=lambda: now[0])
    node.sync.steady = None  # the rule that waits for a later message of each sensor
    for topic, message in bag_messages_in_order(path):
        now[0] += 0.001
        node.on_message(topic, message)
    assert len(node.decisions) == len(FRAMES) - 1  # the last frame open
    node.tick()
    assert len(node.decisions) == len(FRAMES) - 1  # not yet: the stream may go on
    now[0] += settings.tolerance + settings.wait_s + 0.01
    node.tick()
    assert len(node.decisions) == len(FRAMES) - 1  # a stall, not the end
    now[0] += settings.ended_after_s
    node.tick()
    assert [d["frame"] for d in node.decisions] == list(range(len(FRAMES)))
    assert {k: node.decisions[-1][k] for k in ("held", "view", "fresh")} == {
        k: reference[0][-1][k] if k != "fresh" else True for k in ("held", "view", "fresh")
    }
    sync = LiveFrameSync("ab", 30.0, 16_000_000, 50_000_000, steady=None)
    assert sync.flush() == []  # nothing came: nothing to decide


def test_a_protective_stop_is_an_empty_trajectory_on_the_trajectory_topic(live_bag, monkeypatch):
    """A frame whose tracker step asks for a protective stop (`TrackerStep.halt`, here set on frame
    10's real step) makes the node publish a JointTrajectory with the joint names and no points
    there, in order with the moves; with --dry-run it publishes none."""
    from dataclasses import replace

    from planner.cell.motion_timing import JOINT_NAMES
    from planner.tracking.live_tracker import LiveTracker

    step = LiveTracker.step

    def halting(self, frame, sensed=None, hold=False):
        result = step(self, frame, sensed, hold)
        return replace(result, halt=True) if result.k == 10 else result

    monkeypatch.setattr(LiveTracker, "step", halting)
    path, sensors, _ = live_bag
    node, published = run_node(path, sensors)
    trajectories = [m for _, kind, m in published if kind == "trajectory"]
    stops = [m for m in trajectories if len(m.points) == 0]
    assert len(stops) == 1 and list(stops[0].joint_names) == list(JOINT_NAMES)
    at = next(i for i, (_, kind, m) in enumerate(published) if kind == "trajectory" and len(m.points) == 0)
    following = next(json.loads(m.data) for _, kind, m in published[at:] if kind == "decision")
    assert following["frame"] == 10  # published with frame 10's decision
    node, published = run_node(path, sensors, dry_run=True)
    assert not [p for p in published if p[1] == "trajectory"]
