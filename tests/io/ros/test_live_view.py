"""`dnbv serve --live ros2` (dnbv_viz/live.py, planner.io.ros.live_view): a real ROS 2 cell on
loopback — a second process publishes the dynamic sequence's bag at its stamps (looped to 8 s),
`dnbv live --ros2` plans in a third — and the app, in this process, watches the cell over its own
DDS participant and plays it at its live edge: the app's state gets the cell's frames (clouds,
counts) and the node's decisions (the view held). Server-side; prints the frames drawn per second."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds", reason="the ROS 2 transport needs the cyclonedds package (pip install '.[ros]')")

from live_cell import POLICY, START, follow_live_cell, live_studio, topics_option, write_live_bag  # noqa: E402

TESTS = Path(__file__).resolve().parents[2]
ROOT = TESTS.parent


@pytest.fixture
def domain(monkeypatch):
    value = str(60 + os.getpid() % 40)
    monkeypatch.setenv("ROS_DOMAIN_ID", value)
    monkeypatch.delenv("CYCLONEDDS_URI", raising=False)
    return value


def test_the_app_watches_a_live_ros2_cell(built_datasets, tmp_path, domain):
    from dnbv_viz.cli import register  # noqa: F401  (the serve options the test's argv uses)
    from dnbv_viz.live import LIVE_NAME, start_live
    from planner.cli.main import build_parser

    bag, sensors = write_live_bag(built_datasets, tmp_path)
    args = build_parser().parse_args(
        ["serve", "--live", "ros2", "--world-frame", "world", "--topics", topics_option(sensors)]
        + ["--policy", POLICY, "--start", str(START), "--dry-run"]
    )
    extra, first, stop = start_live(args)  # the node's process and the watcher
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{TESTS}"}
    publisher = subprocess.Popen(
        [sys.executable, str(TESTS / "ros2_publisher.py"), str(bag), "--seconds", "8"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    studio = live_studio(tmp_path, extra)
    try:
        session = studio.session
        assert first == LIVE_NAME and session.planning.select_scene(LIVE_NAME)  # waits for the cell's first frame
        view = session.state.shown.sequence
        assert view is not None and view.live and view.cell is not None
        seen, held, fps = follow_live_cell(session, view)
        print(f"live: {len(seen)} frames shown of {view.n_frames}, {fps:.1f} frames drawn per second")
        assert len(seen) >= 10 and max(seen) > min(seen)  # it follows the cell
        assert session.state.shown.display_clouds is not None and session.state.shown.frame is not None
        assert session.state.shown.frame.occluders.shape == (session.state.shown.frame.dome.n_views,)
        decisions = view.decisions()
        assert decisions and all(d["policy"] == POLICY and d["dry_run"] for d in decisions)
        assert held and all(v == (d["held"] or d["view"]) - 1 for d, v, _ in held)  # the node's held view shown
        assert all(chosen == d["view"] - 1 for d, _, chosen in held)  # and the view it chose
        assert view.joints is not None and view.joints.shape == (6,)
    finally:
        studio.stop()
        publisher.wait(60)
        stop()
    assert publisher.returncode == 0, publisher.stderr


def test_serve_live_bad_options_are_one_line(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for extra, expected in (
        (["--live", "ros1", "--topics", "a=/a/depth"], "--world-frame is required"),
        (["--live", "ros2", "--topics", "a=/a/depth"], "--world-frame is required"),
        (["--live", "ros2", "--world-frame", "w"], "--topics: required"),
    ):
        done = subprocess.run(
            [sys.executable, "-m", "planner.cli", "serve", "--port", "0", *extra],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 2 and expected in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_a_decision_is_matched_to_the_frame_within_half_a_period():
    """The node's decision for a frame is found by its stamp within half a frame period of the
    watcher's frame time (the nearest first), not beyond: the two syncs can date a frame a few ms
    apart when a message reaches one of them late."""
    import json
    from types import SimpleNamespace

    from planner.io.ros.live_node import NodeSettings, parse_sensor_topics
    from planner.io.ros.live_view import LiveView

    settings = NodeSettings("world", parse_sensor_topics("k1=/k1/depth/image_raw"), POLICY, START - 1, rate_hz=30.0)
    view = LiveView(settings)
    for index, ms in enumerate((1000, 1033, 1067)):
        view._on_frame(SimpleNamespace(index=index, time_ns=ms * 1_000_000, items=()), None)
    for frame, stamp_ms in ((0, 1000 + 9), (1, 1033 - 14), (2, 1067 + 20)):  # the last beyond half (16.7 ms)
        message = SimpleNamespace(data=json.dumps({"frame": frame, "stamp": stamp_ms / 1e3}))
        view.on_message(settings.decisions_topic, message)
    assert view.decision(0)["frame"] == 0 and view.decision(1)["frame"] == 1
    assert view.decision(2) is None
