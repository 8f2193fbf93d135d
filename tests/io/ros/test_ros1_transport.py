"""`dnbv live --ros1` against Debian's ROS 1 (planner.io.ros.ros1_transport): a roscore on a free
loopback port, `rosbag play` of a ROS 1 bag of the dynamic sequence, the node, and a rospy
subscriber of its trajectories (tests/ros1_listener.py): the moves equal
`dnbv track --bag … --policy P --live`'s on the same bag. Skipped without the Debian packages
(.ci/run installs them: scripts/ros1-deps.sh)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from live_cell import (
    POLICY,
    START,
    assert_node_as_its_core,
    follow_live_cell,
    live_studio,
    reference_run,
    topics_option,
    write_live_bag,
)

ROS1 = Path("/usr/lib/python3/dist-packages/rospy")
pytestmark = pytest.mark.skipif(
    not (ROS1.is_dir() and shutil.which("roscore") and shutil.which("rosbag")),
    reason="Debian's ROS 1 packages are not installed (bash scripts/ros1-deps.sh)",
)
TESTS = Path(__file__).resolve().parents[2]
ROOT = TESTS.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ros1_bag(built_datasets, tmp_path_factory):
    folder = tmp_path_factory.mktemp("ros1")
    path, sensors = write_live_bag(built_datasets, folder, "ros1")
    return path, sensors, reference_run(path, folder)


@pytest.fixture
def master(tmp_path):
    port = free_port()
    env = {
        **os.environ,
        "ROS_MASTER_URI": f"http://127.0.0.1:{port}",
        "ROS_IP": "127.0.0.1",
        "ROS_HOME": str(tmp_path / "ros"),
        "PYTHONPATH": f"{ROOT}{os.pathsep}{TESTS}",
    }
    core = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                break
        time.sleep(0.2)
    time.sleep(1.0)
    yield env
    core.send_signal(signal.SIGINT)
    try:
        core.wait(timeout=20)
    except subprocess.TimeoutExpired:
        core.kill()


def wait_until_subscribed(node: subprocess.Popen, timeout: float = 180.0) -> None:
    """Read the node's stderr until it says it has subscribed; fail, with what it said, if it
    ends or does not within ``timeout`` s (the reading thread stops at that line)."""
    assert node.stderr is not None
    said: list[str] = []
    ready = threading.Event()

    def read() -> None:
        for line in node.stderr:
            said.append(line)
            if "live: subscribed to" in line:
                ready.set()
                return

    threading.Thread(target=read, daemon=True).start()
    assert ready.wait(timeout), "the node never subscribed: " + "".join(said)


def heard_records(heard: Path) -> list[dict]:
    """The listener's records so far (its last line may be half written)."""
    records = []
    for line in heard.read_text().splitlines() if heard.exists() else []:
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return records


def wait_heard(heard: Path, enough, what: str, timeout: float = 180.0) -> list[dict]:
    """Poll the listener's records until ``enough(records)``; fail, saying ``what``, after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        records = heard_records(heard)
        if enough(records):
            return records
        assert time.monotonic() < deadline, f"{what}: not within {timeout:.0f} s; heard {len(records)} record(s)"
        time.sleep(0.2)


def frame_decisions(records: list[dict]) -> list[dict]:
    return [r["decision"] for r in records if "decision" in r and r["decision"].get("frame") is not None]


def start_the_cell(path: Path, sensors: list[str], env: dict, heard: Path) -> None:
    """Give the node what it starts from — /tf_static, /tf and each sensor's CameraInfo, played
    from the bag on their own — and wait until it says it tracks with no sensor data yet (its
    "no frame: silent" decision), as tests/ros2_publisher.py waits: the node builds its tracker
    (seconds on a loaded machine) before the images come, so none waits in its queue or is
    decided late. The node reads only the first CameraInfo and the first tf, so the full play
    after this one gives it the same cell."""
    infos = [f"/{name}/depth/camera_info" for name in sensors]
    subprocess.run(
        ["rosbag", "play", "-q", str(path), "--topics", "/tf_static", "/tf", *infos],
        env=env,
        check=True,
        capture_output=True,
        timeout=120,
    )

    def ready(records: list[dict]) -> bool:
        return any(str(r.get("decision", {}).get("reason", "")).startswith("no frame") for r in records)

    wait_heard(heard, ready, "the node never said it tracks")


def listen(env: dict, heard: Path) -> subprocess.Popen:
    """tests/ros1_listener.py writing what the node publishes to ``heard``, once it listens."""
    listener = subprocess.Popen(
        [sys.executable, str(TESTS / "ros1_listener.py"), str(heard)], env=env, stdout=subprocess.PIPE, text=True
    )
    assert listener.stdout is not None and listener.stdout.readline().strip() == "listening"
    return listener


def test_the_ros1_node_moves_as_dnbv_track_bag_live(ros1_bag, master, tmp_path):
    path, sensors, reference = ros1_bag
    env = master
    heard = tmp_path / "heard.jsonl"
    listener = listen(env, heard)
    node = subprocess.Popen(
        [sys.executable, "-m", "planner.cli", "live", "--ros1", "--world-frame", "world"]
        + ["--topics", topics_option(sensors), "--policy", POLICY, "--start", str(START)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    records, _ = reference
    try:
        wait_until_subscribed(node)  # every subscriber registered, however loaded the machine
        start_the_cell(path, sensors, env, heard)
        play = subprocess.run(
            ["rosbag", "play", "-q", "-d", "2", "-r", "0.25", str(path)],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert play.returncode == 0, play.stderr
        # every frame decided (the node may leave out the last: nothing after it settles it), then a
        # second more for the trajectories in flight
        wait_heard(heard, lambda r: len(frame_decisions(r)) >= len(records) - 1, "the node never decided every frame")
        time.sleep(1.0)
        node.send_signal(signal.SIGINT)
        out, err = node.communicate(timeout=60)
    finally:
        for process in (node, listener):
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        listener.wait(timeout=20)
        if node.poll() is None:
            node.kill()
    assert node.returncode == 0 and "Traceback" not in err and "dnbv: live: stopped" in err, err
    heard_now = heard_records(heard)
    decisions = frame_decisions(heard_now)
    moves = [
        (np.array([p["t"] for p in r["trajectory"]]), np.array([p["q"] for p in r["trajectory"]]))
        for r in heard_now
        if "trajectory" in r
    ]
    assert_node_as_its_core(decisions, moves, path, sensors, reference)
    assert json.loads(out.strip().splitlines()[-1])["frames"] == len(decisions)


def test_the_app_watches_a_live_ros1_cell(ros1_bag, master, tmp_path, monkeypatch):
    """`dnbv serve --live ros1` (dnbv_viz/live.py with ros1_transport.watch): the node in its
    own process, the app's watcher a rospy node in this one; `rosbag play` at 0.25× (8 s). The
    app follows the cell's frames and shows the view the node holds at each."""
    from dnbv_viz.cli import register  # noqa: F401  (the serve options the test's argv uses)
    from dnbv_viz.live import LIVE_NAME, start_live
    from planner.cli.main import build_parser

    path, sensors, _ = ros1_bag
    for name in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOME"):
        monkeypatch.setenv(name, master[name])  # rospy in this process reads them at init
    options = ["--world-frame", "world", "--topics", topics_option(sensors), "--policy", POLICY, "--start", str(START)]
    node = subprocess.Popen(
        [sys.executable, "-m", "planner.cli", "live", "--ros1", *options, "--dry-run"],
        env=master,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    args = build_parser().parse_args(["serve", "--live", "ros1", "--no-node", *options, "--dry-run"])
    extra, first, stop = start_live(args)
    studio = live_studio(tmp_path, extra)
    play = None
    listener = listen(master, tmp_path / "heard.jsonl")
    try:
        wait_until_subscribed(node)
        time.sleep(1.0)  # the watcher's subscribers registered too
        start_the_cell(path, sensors, master, tmp_path / "heard.jsonl")
        play = subprocess.Popen(["rosbag", "play", "-q", "-r", "0.25", str(path)], env=master, stderr=subprocess.PIPE)
        session = studio.session
        assert first == LIVE_NAME and session.planning.select_scene(LIVE_NAME)  # waits for the cell's first frame
        view = session.state.shown.sequence
        assert view is not None and view.live and view.cell is not None
        seen, held, fps = follow_live_cell(session, view)
        print(f"live ros1: {len(seen)} frames shown of {view.n_frames}, {fps:.1f} frames drawn per second")
        assert len(seen) >= 10 and max(seen) > min(seen)  # it follows the cell
        assert session.state.shown.display_clouds is not None
        decisions = view.decisions()
        assert decisions and all(d["policy"] == POLICY and d["dry_run"] for d in decisions)
        assert held and all(v == (d["held"] or d["view"]) - 1 for d, v, _ in held)  # the node's held view shown
        assert view.joints is not None and view.joints.shape == (6,)
    finally:
        studio.stop()
        stop()
        if play is not None:
            play.wait(60)
        node.send_signal(signal.SIGINT)
        node.communicate(timeout=60)
        listener.send_signal(signal.SIGINT)
        listener.wait(timeout=20)
    assert node.returncode == 0


def test_a_protective_stop_is_an_empty_rospy_joint_trajectory():
    """The node's stop (`node_messages.halt_message`) as ROS 1 sends it: a trajectory_msgs/JointTrajectory
    with the six joint names and no points, which serialises."""
    import io

    from planner.io.ros import ros1_transport  # it appends Debian's ROS 1 packages to sys.path
    from planner.io.ros.node_messages import halt_message

    message = ros1_transport.to_rospy(halt_message(), ros1_transport.ROLE_CLASSES["trajectory"])
    wire = io.BytesIO()
    message.serialize(wire)
    assert len(message.points) == 0 and len(message.joint_names) == 6 and len(wire.getvalue()) > 0
