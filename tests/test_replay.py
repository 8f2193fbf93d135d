"""A recording replayed through the live planner: `dnbv track --bag`, `dnbv serve --bag` and the app
playing a bag (planner/replay.py). The bag holds frames 0-8 of the built dynamic sequence at 30 Hz
(PointCloud2 per sensor, /tf_static), written with the bag tests' writer."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from test_bags import write_sequence_bag

from planner.live import planner_for
from planner.objective import Weights
from planner.replay import BagSequence, bag_sequence_frames, open_bag
from planner.sequence_tracking import track
from planner.tracking import prepare_frame

FRAMES = tuple(range(9))


@pytest.fixture(scope="module")
def recording(built_datasets, tmp_path_factory, monkeypatch_module):
    import test_bags

    sequence = built_datasets.load_sequence("dynamic")
    scenes = {k: sequence.frame(k) for k in FRAMES}
    monkeypatch_module.setattr(test_bags, "FRAMES", FRAMES)  # the writer lays these frames
    path = write_sequence_bag(tmp_path_factory.mktemp("replay") / "cell", "sqlite3", scenes, "cloud")
    reference = [prepare_frame(scenes[k]) for k in FRAMES]
    return path, reference


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as patch:
        yield patch


def test_a_bag_is_a_sequence_of_the_recorded_cell(recording):
    path, reference = recording
    sequence = open_bag(path, "world")
    assert isinstance(sequence, BagSequence) and sequence.n_frames == len(FRAMES) and sequence.rate_hz == 30.0
    frames = bag_sequence_frames(sequence)
    for ours, theirs in zip(frames.frames, reference, strict=True):
        assert np.array_equal(ours.occluders, theirs.occluders)
    shown = sequence.frame(3)  # the cell with frame 3's clouds, for drawing
    assert {c.sensor for c in shown.clouds} == {s.name for s in sequence.cell.sensors}


def test_the_policies_run_on_a_bag_with_the_occluders_read_with_its_frames(recording, built_datasets):
    from planner.policies import Occupancy, PolicySettings, occluding_voxels, run_policy

    path, _ = recording
    read: list = []
    frames = bag_sequence_frames(open_bag(path, "world"), occupied=read)
    occupied = Occupancy.of_frames(read)
    expected = occluding_voxels(built_datasets.load_sequence("dynamic"), np.array(FRAMES))
    assert len(occupied) == len(FRAMES) and occupied.watch is not None and occupied.beyond is not None
    assert all(np.allclose(np.sort(a, axis=0), np.sort(b, axis=0)) for a, b in zip(occupied, expected, strict=True))
    # the watch region of the bag's own frames (its clouds rendered into depth images), read with them
    bag = open_bag(path, "world")
    planner = planner_for(bag.cell)
    own = [planner.occupancy(bag.sensor_frame(k)) for k in range(bag.n_frames)]
    assert all(len(w) > 0 for w in occupied.watch)
    assert all(np.array_equal(a, b.watch) for a, b in zip(occupied.watch, own, strict=True))
    assert all(np.array_equal(a, b.beyond) for a, b in zip(occupied.beyond, own, strict=True))
    # the bag's /joint_states: the parked arm the built frames note, filtered out of its watch region
    from planner.robot import robot_for
    from planner.sweep import near_arm

    parked = np.asarray(built_datasets.load_sequence("dynamic").frame(0).notes["arm_joints"])
    np.testing.assert_allclose(bag.sensor_frame(4).arm_joints, parked, atol=1e-12)
    assert not any(near_arm(w, robot_for(bag.cell.mount), parked).any() for w in occupied.watch)
    run = run_policy("predictive", frames, 10, PolicySettings(), occupied)
    assert len(run.held) == len(FRAMES) and run.collisions == 0
    cli = subprocess.run(
        [sys.executable, "-m", "planner.cli", "track", "--bag", str(path), "--world-frame", "world"]
        + ["--policy", "predictive", "--starts", "11", "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert cli.returncode == 0, cli.stderr
    assert json.loads(cli.stdout)["runs"][0]["policy"] == "predictive"


def test_dnbv_track_bag_tracks_as_the_dataset_path(recording, tmp_path):
    path, reference = recording
    out = tmp_path / "decisions.jsonl"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "planner.cli",
            "track",
            "--bag",
            str(path),
            "--world-frame",
            "world",
            "--starts",
            "11",
            "--json",
            "--decisions",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    expected = track(reference, 10, Weights.paper(), 3)
    assert result["tracks"][0]["path"] == [v + 1 for v in expected.path]
    assert len(out.read_text().splitlines()) == len(FRAMES)
    bad = subprocess.run(
        [sys.executable, "-m", "planner.cli", "track", "--bag", str(path)], capture_output=True, text=True, timeout=120
    )
    assert bad.returncode == 2 and "--world-frame is required" in bad.stderr and "Traceback" not in bad.stderr


def test_the_app_plays_a_bag_through_the_live_planner(recording, tmp_path):
    from dnbv_viz import sources
    from dnbv_viz.app import Studio
    from dnbv_viz.state import Display

    path, reference = recording
    sequence = open_bag(path, "world")
    catalog = sources.Catalog(tmp_path, extra={sequence.name: ("sequence", lambda progress=None: sequence)})
    studio = Studio(
        dataset_dir=tmp_path,
        port=0,
        catalog=catalog,
        preload=False,
        per_client=False,
        display=Display(animate=False, max_points=20_000),
    )
    try:
        session = studio.session
        assert session.planning.select_scene(sequence.name)
        session.planning.set_start(10)
        expected = track(reference, 10, Weights.paper(), 3).path
        for k in range(1, len(FRAMES)):
            session.playback.advance(1, live=True)  # as the playback thread: from the bag's raw frame
            assert session.state.shown.frame_index == k
            assert session.state.shown.view == expected[k]
            assert np.array_equal(session.state.shown.frame.occluders, reference[k].occluders)
        session.panels.dynamic.frame.value = 4  # seeking by frame
        assert session.state.shown.frame_index == 4 and session.state.shown.view == expected[4]
        # the policies' timelines are computed for the bag too, in the background, from its frames
        deadline = time.monotonic() + 300
        while not session.state.playback.policy_runs and time.monotonic() < deadline:
            time.sleep(0.2)
        runs = session.state.playback.policy_runs
        assert set(runs) == {"paper", "hysteresis", "predictive", "oracle"}, session.state.playback.policy_note
        assert all(len(run.held) == len(FRAMES) for run in runs.values())
    finally:
        studio.stop()


def test_dnbv_serve_bag_starts_on_the_recording(recording):
    path, _ = recording
    process = subprocess.Popen(
        [sys.executable, "-m", "planner.cli", "serve", "--bag", str(path), "--world-frame", "world", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url, deadline = None, time.monotonic() + 120
        while url is None and time.monotonic() < deadline:
            line = process.stdout.readline()
            match = re.search(r"(http://\S+)", line)
            url = match.group(1) if match and "DNBV Studio" in line else None
        assert url is not None, "dnbv serve --bag printed no URL"
    finally:
        process.terminate()
        process.communicate(timeout=30)


def test_a_joint_states_topic_the_bag_lacks_is_one_line(recording):
    path, _ = recording
    cli = subprocess.run(
        [sys.executable, "-m", "planner.cli", "track", "--bag", str(path), "--world-frame", "world"]
        + ["--joints-topic", "/arm/joint_states"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert cli.returncode == 2
    assert "joint states topic /arm/joint_states is not in the bag" in cli.stderr
    assert "Traceback" not in cli.stderr and len(cli.stderr.strip().splitlines()) == 1, cli.stderr


def test_dnbv_track_bag_live_tracks_as_the_whole_recording_read_first(recording):
    path, _ = recording
    common = ["track", "--bag", str(path), "--world-frame", "world", "--starts", "11,3,22", "--json"]
    rows = {}
    for how in ("offline", "live"):
        for policy in ("predictive",):  # the others: tests/test_tracker.py, on the built sequence
            cli = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "planner.cli",
                    *common,
                    "--policy",
                    policy,
                    *(["--live"] if how == "live" else []),
                ],
                capture_output=True,
                text=True,
                timeout=600,
            )
            assert cli.returncode == 0, cli.stderr
            for row in json.loads(cli.stdout)["runs"]:
                row.pop("plan_ms_per_frame"), row.pop("plan_ms_mean")
                rows.setdefault(how, []).append(row)
    assert rows["live"] == rows["offline"]
