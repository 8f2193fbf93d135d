"""A live cell for the node's tests (tests/io/ros/test_live_node.py, test_ros2_transport.py,
test_ros1_transport.py, test_live_view.py): a bag of the built dynamic sequence's frames as depth
images, the reference moves of `dnbv track --bag … --policy P --live` on it, the comparison of a
node's decisions and trajectories with them, and the app watching a live cell."""

from __future__ import annotations

import copy
import json
import time
from pathlib import Path

import numpy as np
from sequence_bag import write_sequence_bag

POLICY = "predictive"
START = 11  # 1-based, the paper's first start
FRAMES = tuple(range(0, 61))  # the whole dynamic sequence at 30 Hz
SENSOR_TOPIC = "/{name}/depth/image_raw"


def write_live_bag(built_datasets, folder: Path, storage: str = "sqlite3", frames=FRAMES) -> tuple[Path, list[str]]:
    """(the bag, its sensors' names): the sequence's depth images, CameraInfo, tf, joint states."""
    sequence = built_datasets.load_sequence("dynamic")
    scenes = {k: sequence.frame(k) for k in frames}
    name = "live.bag" if storage == "ros1" else "live"
    path = write_sequence_bag(folder / name, storage, scenes, "depth", frames)
    return path, [s.name for s in scenes[frames[0]].sensors]


def topics_option(sensors: list[str]) -> str:
    return ",".join(f"{name}={SENSOR_TOPIC.format(name=name)}" for name in sensors)


def reference_run(bag: Path, folder: Path, policy: str = POLICY, start: int = START) -> tuple[list[dict], np.ndarray]:
    """(per frame the decision record, the whole run's trajectory samples (S, 13): t, q, qd) of
    `dnbv track --bag BAG --policy P --live --starts S --decisions --trajectory`."""
    from planner.cli import main as cli

    decisions, trajectory = folder / "reference.jsonl", folder / "reference.csv"
    code = cli.main(
        [
            "track",
            "--bag",
            str(bag),
            "--world-frame",
            "world",
            "--policy",
            policy,
            "--live",
            "--starts",
            str(start),
            "--json",
            "--decisions",
            str(decisions),
            "--trajectory",
            str(trajectory),
        ]
    )
    assert code == 0
    records = [json.loads(line) for line in decisions.read_text().splitlines()]
    return records, np.loadtxt(trajectory, delimiter=",", skiprows=2, ndmin=2)


def bag_messages_in_order(path: Path):
    """(topic, decoded message) of a bag, in log order."""
    from planner.io.ros.bag_messages import open_reader

    reader = open_reader(path)
    try:
        for connection, _, raw in reader.messages():
            yield connection.topic, reader.deserialize(raw, connection.msgtype)
    finally:
        reader.close()


def run_node(path: Path, sensors, dry_run=False, keep=lambda topic, message: True, policy=POLICY, start=START):
    """The live node's core (no ROS) fed the bag's messages that ``keep(topic, message)`` passes,
    in log order: (the node, what it published as (topic, kind, message))."""
    from planner.io.ros.live_node import LiveNode, NodeSettings, parse_sensor_topics

    published = []
    settings = NodeSettings("world", parse_sensor_topics(topics_option(sensors)), policy, start - 1, dry_run=dry_run)
    node = LiveNode(settings, lambda topic, kind, message: published.append((topic, kind, message)))
    for topic, message in bag_messages_in_order(path):
        if keep(topic, message):
            node.on_message(topic, message)
    return node, published


def held_messages(decisions: list[dict], rate: float = 30.0):
    """The ``keep`` of `run_node` that leaves out each sensor's image at the frames where a live
    node's ``decisions`` name it dropped: the node's core fed the messages the live node had in
    time (a transport under load delays some past the wait, so the node holds those sensors at
    those frames — as designed — and its later decisions follow from what it held)."""
    dropped = {(name, int(d["frame"])) for d in decisions for name in d["dropped"] + d["stale"]}
    first: dict[str, int] = {}

    def keep(topic: str, message) -> bool:
        name = topic.split("/")[1]
        if topic != SENSOR_TOPIC.format(name=name):
            return True
        stamp = message.header.stamp.sec * 10**9 + message.header.stamp.nanosec
        first.setdefault(name, stamp)
        return (name, round((stamp - first[name]) / 1e9 * rate)) not in dropped

    return keep


def assert_node_as_its_core(decisions: list[dict], trajectories, path: Path, sensors, reference) -> None:
    """A live node's decisions and moves equal its core's (`run_node`) fed the bag's messages the
    node had in time (`held_messages`: a loaded machine's transport may deliver a sensor's image
    past the wait, and the node holds that sensor there, as designed); where it had every one,
    they equal the reference run of `dnbv track --bag … --live` too (`assert_moves_equal`; the
    core's equality with that run on the whole bag is tests/io/ros/test_live_node.py's)."""
    if all(d["fresh"] for d in decisions):
        assert_moves_equal(decisions, trajectories, reference)
        return
    core, published = run_node(path, sensors, keep=held_messages(decisions))
    assert len(decisions) - 1 <= len(core.decisions), (len(decisions), len(core.decisions))
    fields = (*SAME_FIELDS, "fresh")
    for mine, theirs in zip(decisions, core.decisions, strict=False):
        assert {f: mine[f] for f in fields} == {f: theirs[f] for f in fields}, (mine, theirs)
    expected = [trajectory_points(m) for _, kind, m in published if kind == "trajectory"]
    assert len(trajectories) == len([d for d in decisions if d["moved"]]) <= len(expected)
    for (times, positions), (times_core, positions_core) in zip(trajectories, expected, strict=False):
        np.testing.assert_allclose(times, times_core, atol=1e-9)
        np.testing.assert_allclose(positions, positions_core, atol=1e-9)


SAME_FIELDS = ("policy", "start", "frame", "held", "view", "camera_view", "joints", "occluded", "reason")


def assert_moves_equal(decisions: list[dict], trajectories: list[tuple[np.ndarray, np.ndarray]], reference, rate=30.0):
    """The node's decisions and moves equal the reference run's: every frame's decision fields
    `SAME_FIELDS` (the node may leave out the last frame: nothing after it settles it), the
    frames a move left at, and each move's points (time_from_start (P,) s, positions (P, 6) rad)
    on the reference's whole-run trajectory at the move's departure (linear between its 125 Hz
    samples: ≤ 1e-4 rad)."""
    records, samples = reference
    assert len(records) - 1 <= len(decisions) <= len(records), (len(decisions), len(records))
    for mine, theirs in zip(decisions, records, strict=False):
        assert {f: mine[f] for f in SAME_FIELDS} == {f: theirs[f] for f in SAME_FIELDS}, (mine, theirs)
    leaving = [d["frame"] for d in decisions if d["moved"]]
    expected = [r["frame"] for r in records[: len(decisions)] if r["held"] is not None and r["view"] != r["held"]]
    assert leaving == expected and len(trajectories) == len(leaving)
    assert leaving, "the reference run makes no move: the comparison would not test the trajectories"
    for k, (times, positions) in zip(leaving, trajectories, strict=True):
        at = k / rate + times
        for j in range(6):
            np.testing.assert_allclose(positions[:, j], np.interp(at, samples[:, 0], samples[:, 1 + j]), atol=1e-4)


def trajectory_points(message) -> tuple[np.ndarray, np.ndarray]:
    """(time_from_start (P,) s, positions (P, 6) rad) of a JointTrajectory (ROS 2 or rospy)."""
    times, positions = [], []
    for point in message.points:
        d = point.time_from_start
        times.append(d.sec + d.nanosec * 1e-9 if hasattr(d, "nanosec") else d.secs + d.nsecs * 1e-9)
        positions.append(list(point.positions))
    return np.asarray(times), np.asarray(positions, dtype=np.float64)


def _stamped(message, shift_ns: int):
    """A copy of ``message`` with its header stamp ``shift_ns`` later."""
    header = copy.copy(message.header)
    stamp = copy.copy(header.stamp)
    total = stamp.sec * 1_000_000_000 + stamp.nanosec + shift_ns
    stamp.sec, stamp.nanosec = divmod(total, 1_000_000_000)
    header.stamp = stamp
    out = copy.copy(message)
    out.header = header
    return out


def looped(messages, seconds: float, period_ns: int = round(len(FRAMES) / 30.0 * 1e9)):
    """The messages to ``seconds`` of log time: /tf_static once, the others repeated every
    ``period_ns`` with their stamps shifted; yields (topic, log ns from the first, message)."""
    first = messages[0][1]
    for topic, log, message in messages:
        if topic == "/tf_static":
            yield topic, log - first, message
    loop = 0
    while True:
        for topic, log, message in messages:
            if topic == "/tf_static":
                continue
            at = log - first + loop * period_ns
            if at > seconds * 1e9:
                return
            yield topic, at, (_stamped(message, loop * period_ns) if loop else message)
        loop += 1


def live_studio(folder: Path, extra: dict):
    """The app (server-side, one session) with the live cell's catalogue entries ``extra``."""
    from dnbv_viz import sources
    from dnbv_viz.app import Studio
    from dnbv_viz.state import Display

    return Studio(
        dataset_dir=folder,
        port=0,
        catalog=sources.Catalog(folder, extra=extra),
        preload=False,
        per_client=False,
        display=Display(animate=False, max_points=20_000),
    )


def follow_live_cell(
    session, view, seconds: float = 6.0, patience: float = 90.0
) -> tuple[set[int], list[tuple], float]:
    """Play the live cell ``view`` in ``session`` for ``seconds``, and on (up to ``patience`` s in
    all) until a frame shown has the node's decision — on a loaded machine the node decides the
    live edge's frames later than the app shows them: (the frame indices shown; per sample whose
    frame has the node's decision, (that decision, the held view shown, the chosen view shown),
    0-based; the frames drawn per second at the end)."""
    session.playback.set_playing(True)
    seen, held = set(), []
    begin = time.monotonic()
    while time.monotonic() - begin < (patience if not held else seconds):
        state = session.state
        seen.add(state.shown.frame_index)
        decision = view.decision(state.shown.frame_index)
        if decision is not None and state.shown.decision is not None:
            held.append((decision, session.planning.held_view(state), state.shown.decision.next))
        time.sleep(0.05)
    fps = session.state.playback.fps
    session.playback.set_playing(False)
    return seen, held, fps
