"""The live tracker (planner.tracking.live_tracker): sensor frames in one at a time, the arm's state and its
commands out — the same moves as the offline simulation of planner.tracking.policies, on the built
dynamic sequence's depth images."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.base.errors import InputError
from planner.perception.live_planner import planner_for, sequence_sensor_frame
from planner.tracking.arm_stepper import Occupancy
from planner.tracking.live_tracker import LIVE_POLICIES, LiveTracker, RecentFrames, frame_timing
from planner.tracking.policies import PolicySettings, run_policy
from planner.tracking.sequence_tracking import SequenceFrames

STARTS = (10, 2, 21)  # 0-based: the paper's starts 11, 3, 22


@pytest.fixture(scope="module")
def dynamic(built_datasets):
    """The sequence, and its frames and occupancy as the live planner reads its depth images (the
    offline runs' input; `planner.tracking.sequence_tracking.sequence_frames` labels the fused clouds)."""
    sequence = built_datasets.load_sequence("dynamic")
    planner = planner_for(sequence.frame(0))
    read = [planner.occupancy(sequence_sensor_frame(sequence, k)) for k in range(sequence.n_frames)]
    frames = SequenceFrames(
        "dynamic",
        "full",
        sequence.rate_hz,
        np.arange(sequence.n_frames),
        tuple(planner.cell.frame(r.counts) for r in read),
        {},
    )
    return sequence, frames, Occupancy.of_frames(read)


@pytest.fixture(scope="module")
def tracked(dynamic):
    """Each live policy from each start, frame by frame, with the offline run beside it."""
    sequence, frames, occupancy = dynamic
    out = {}
    for policy in LIVE_POLICIES:
        trackers = [LiveTracker(sequence.frame(0), policy, start, rate_hz=sequence.rate_hz) for start in STARTS]
        for k in range(sequence.n_frames):
            frame = sequence_sensor_frame(sequence, k)
            sensed = trackers[0].sense(frame)  # one reading serves the trackers of one cell and policy
            for tracker in trackers:
                tracker.step(frame, sensed)
        for start, tracker in zip(STARTS, trackers, strict=True):
            out[policy, start] = tracker, run_policy(policy, frames, start, PolicySettings(), occupancy)
    return out


def test_the_live_timing_reports_the_cold_first_frame_apart(tracked, dynamic):
    """The figures per frame leave out the first frame (numba's first calls, the caches' first
    fill: it skewed a short run's median and p95), which is reported as first_frame_ms."""
    trackers = [tracker for (policy, _), (tracker, _) in tracked.items() if policy == "predictive"]
    n = trackers[0].frames_seen
    frame_ms = [500.0] + [10.0 + k % 3 for k in range(n - 1)]
    timing = frame_timing(frame_ms, trackers)
    assert timing["first_frame_ms"] == 500.0 and timing["trackers"] == len(STARTS)
    assert timing["frame_ms_median"] == float(np.median(frame_ms[1:])) and timing["frame_ms_p95"] <= 12.0
    sense = [s.sense_ms for s in trackers[0].steps]
    assert timing["sense_ms_median"] == float(np.median(sense[1:])) and timing["first_sense_ms"] == sense[0]
    checks = [s for tracker in trackers for s in tracker.steps if s.beyond_ms > 0]
    assert timing["sweep_checks"] == len(checks) > 0
    assert timing["beyond_ms_median"] == float(np.median([s.beyond_ms for s in checks if s.k > 0]))
    sequence, _, _ = dynamic
    once = LiveTracker(sequence.frame(0), "paper", STARTS[0], rate_hz=sequence.rate_hz)
    once.step(sequence_sensor_frame(sequence, 0))
    alone = frame_timing([80.0], [once])  # one frame: it is the cold one, no figure after it
    assert alone["first_frame_ms"] == 80.0 and alone["frame_ms_median"] is None and alone["frame_ms_p95"] is None
    with pytest.raises(InputError, match="no frame tracked"):
        frame_timing([], [once])


def test_a_live_tracker_makes_the_moves_the_simulation_makes(tracked):
    moved = 0
    for (policy, start), (tracker, offline) in tracked.items():
        live = tracker.run()
        assert live.moves == offline.moves, (policy, start)
        for name in ("held", "camera_view", "occluded", "camera_positions_in_world"):
            assert np.array_equal(getattr(live, name), getattr(offline, name)), (policy, start, name)
        assert live.collisions == offline.collisions and live.contacts == offline.contacts >= 0
        assert live.collisions == 0 or policy == "paper"  # paper's are counted, the others avoid them
        moved += len(live.moves)
    assert moved > 0  # the comparison covers moves, not only staying


def test_a_move_leaves_with_its_joint_trajectory_and_the_steps_follow_it(tracked, dynamic):
    from planner.cell.view_kinematics import robot_for

    sequence, frames, _ = dynamic
    kinematics = frames.frames[0].kinematics
    robot = robot_for(frames.frames[0].scene.mount)
    commands = 0
    for tracker, _ in tracked.values():
        steps = tracker.steps
        whole = tracker.trajectory()
        for step in steps:  # every frame's configuration is the whole run's trajectory at its time
            assert np.allclose(step.arm.joints, whole.sample(step.k / sequence.rate_hz), atol=1e-9)
        for step in steps:
            if step.command is None:
                continue
            commands += 1
            i, j, move = step.arm.started
            command = step.command
            assert np.allclose(command.sample(0.0), kinematics.joints[i])
            assert command.duration == pytest.approx(move.duration)
            camera_at_end = robot.camera_pose(command.sample(command.duration))
            assert np.allclose(camera_at_end[:3, 3], frames.frames[0].dome.positions_in_world[j], atol=1e-6)
            for later in steps[step.k + 1 : step.k + len(move.facets)]:
                assert later.arm.held == -1
                assert np.allclose(later.arm.joints, command.sample((later.k - step.k) / sequence.rate_hz))
    assert commands > 0


def test_the_space_beyond_the_cone_is_read_only_on_a_frame_a_move_or_the_arm_is_checked(tracked):
    checked = blocked = moving = 0
    for tracker, _ in tracked.values():
        for before, step in zip([None, *tracker.steps], tracker.steps, strict=False):
            assert isinstance(step.arm.chosen, int)
            wants_to_move = step.arm.chosen not in (-1, step.arm.held)
            # in transit, or arriving: the arm's motion since the last frame is checked against this one
            was_moving = before is not None and (before.arm.held == -1 or before.arm.started is not None)
            assert (step.beyond_ms > 0) == (wants_to_move or was_moving)
            assert step.sense_ms > 0
            checked += wants_to_move
            blocked += wants_to_move and step.arm.started is None
            moving += was_moving
    assert checked > blocked > 0 and moving > 0  # moves made, one held back by a sweep check, transits checked


def test_the_watch_region_is_read_for_the_predictive_policy_only(dynamic):
    sequence, _, _ = dynamic
    frame = sequence_sensor_frame(sequence, 30)
    watched = {p: len(LiveTracker(sequence.frame(0), p, 10).sense(frame).occupancy.watch) for p in LIVE_POLICIES}
    assert watched["paper"] == watched["hysteresis"] == 0 < watched["predictive"]


def test_a_frame_without_joint_states_is_filtered_where_the_arm_was_commanded(dynamic):
    sequence, frames, _ = dynamic
    frame = sequence_sensor_frame(sequence, 0)
    tracker = LiveTracker(sequence.frame(0), "predictive", 10)
    sensed = tracker.sense(replace(frame, arm_joints=None))
    assert np.array_equal(sensed.frame.arm_joints, frames.frames[0].kinematics.joints[10])
    assert np.array_equal(tracker.sense(frame).frame.arm_joints, frame.arm_joints)  # as the sensors saw it


def test_live_tracking_refuses_bad_input(dynamic):
    sequence, frames, _ = dynamic
    cell = sequence.frame(0)
    with pytest.raises(InputError, match="oracle.*needs the future"):
        LiveTracker(cell, "oracle")
    with pytest.raises(InputError, match="policy 'fast'"):
        LiveTracker(cell, "fast")
    with pytest.raises(InputError, match="rate"):
        LiveTracker(cell, "paper", 10, rate_hz=0.0)
    unreachable = np.flatnonzero(~frames.frames[0].kinematics.reachable)
    if len(unreachable):
        with pytest.raises(InputError, match=f"start view {unreachable[0] + 1}"):
            LiveTracker(cell, "paper", int(unreachable[0]))
    with pytest.raises(InputError, match="start view 100"):
        LiveTracker(cell, "paper", 99)
    with pytest.raises(InputError, match="no recorded frames"):
        LiveTracker(cell, "paper", 10).run()
    unrecorded = LiveTracker(cell, "paper", 10, record=False)
    step = unrecorded.step(sequence_sensor_frame(sequence, 0))
    assert step.k == 0 and unrecorded.steps == []
    with pytest.raises(InputError, match="record=False"):
        unrecorded.trajectory()


@settings(max_examples=60, deadline=None)
@given(keep=st.integers(1, 6), count=st.integers(1, 30))
def test_recent_frames_keep_frame_zero_and_the_last_few(keep, count):
    recent: RecentFrames[int] = RecentFrames(keep)
    for k in range(count):
        recent.append(k * 10)
    assert len(recent) == count and recent[0] == 0 and recent[-1] == (count - 1) * 10
    for k in range(count):
        if k == 0 or k >= count - keep:
            assert recent[k] == k * 10
        else:
            with pytest.raises(IndexError, match=f"frame {k}: not kept"):
                recent[k]
    with pytest.raises(IndexError):
        recent[count]


def _dnbv(*args: str, timeout: int = 600):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "planner.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_dnbv_track_live_prints_the_metrics_and_writes_the_arms_motion(dynamic, tmp_path):
    import json

    sequence, frames, occupancy = dynamic
    out = tmp_path / "arm.csv"
    run = _dnbv("track", "--policy", "predictive", "--live", "--starts", "11", "--json", "--trajectory", str(out))
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    (row,) = result["runs"]
    offline = run_policy("predictive", frames, 10, PolicySettings(), occupancy)
    assert row["moves"] == len(offline.moves) > 0 and row["frames"] == sequence.n_frames
    assert row["occluded_frames"] == int(offline.occluded.sum())
    assert result["timing"]["frame_ms_median"] > 0 and result["timing"]["sweep_checks"] >= row["moves"]
    assert result["timing"]["first_frame_ms"] > 0  # the cold first frame, apart from the median and p95
    samples = np.loadtxt(out, delimiter=",", skiprows=2)
    joints = frames.frames[0].kinematics.joints
    target = offline.moves[-1][2]
    assert np.allclose(samples[0, 1:7], joints[10]) and np.allclose(samples[-1, 1:7], joints[target], atol=1e-9)
    assert np.allclose(samples[:, 1:7], offline.trajectory(joints).sample_many(samples[:, 0]))


def test_dnbv_track_live_refuses_what_it_cannot_do_in_one_line(built_datasets, tmp_path):
    for args, expected in (
        (("--policy", "oracle", "--live"), "--live: --policy expected one of paper, hysteresis, predictive"),
        (("--policy", "all", "--live"), "--live: --policy expected one of"),
        (("--policy", "all", "--trajectory", str(tmp_path / "x.csv")), "--trajectory with --policy all"),
        (("--policy", "paper", "--live", "--labeller", "raycast"), "--labeller projective"),
    ):
        bad = _dnbv("track", "--mode", "full", *args, timeout=120)
        assert bad.returncode == 2 and expected in bad.stderr and "Traceback" not in bad.stderr, (args, bad.stderr)
        assert len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.csv").exists()


def test_a_live_trackers_protective_stop_and_going_on_are_its_commands(dynamic):
    """A live hysteresis tracker with the protective stop (`PolicySettings.stop`), fed its own
    reading of the first frame with the held view occluded, leaves it; 3 frames later a blob of
    SEEN voxels comes round the camera's position 60 % along the move and stays 57 frames. The
    tracker asks for a stop (`TrackerStep.halt`) with no command at once, stays stopped while the
    blob is within the stop's margin of it (every way from there is), and when the blob has gone
    commands the rest of the way: a trajectory from where the arm stopped to the view it was
    heading to, which the following frames follow."""
    from planner.cell.motion_timing import move_delta
    from planner.cell.protective_stop import StopModel
    from planner.cell.view_kinematics import robot_for
    from planner.tracking.live_tracker import Sensed

    sequence, frames, _ = dynamic
    start, rate = STARTS[0], sequence.rate_hz
    tracker = LiveTracker(sequence.frame(0), "hysteresis", start, PolicySettings(stop=StopModel()), rate)
    first = sequence_sensor_frame(sequence, 0)
    reading = tracker.sense(first)
    counts = np.zeros_like(reading.occupancy.counts)
    counts[start] = 1000  # the held view occluded: hysteresis leaves it
    nothing = np.zeros((0, 3))

    def sensed(k: int, cone: np.ndarray) -> tuple:
        frame = replace(first, stamp=k / rate)
        occupancy = replace(reading.occupancy, counts=counts, cone=cone, beyond=nothing, watch=nothing)
        return frame, Sensed(frame, reading.depths, occupancy, 0.0)

    steps = [tracker.step(*sensed(0, nothing))]
    assert steps[0].command is not None
    i, j, _ = steps[0].arm.started
    kinematics = tracker.planner.cell.kinematics
    robot = robot_for(sequence.frame(0).mount)
    q_i, q_j = kinematics.joints[i], kinematics.joints[j]
    offsets = np.stack(np.meshgrid(*[np.arange(-3, 4) * 0.01] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    blob = robot.camera_pose(q_i + 0.6 * move_delta(q_i, q_j))[:3, 3] + offsets
    gone = 60
    for k in range(1, 150):
        steps.append(tracker.step(*sensed(k, blob if 3 <= k < gone else nothing)))
    halted = [s.k for s in steps if s.halt]
    assert halted == [3] and steps[3].command is None  # the blob's first frame: it reads every voxel
    going_on = [s for s in steps[1:] if s.command is not None]
    assert len(going_on) == 1 and going_on[0].k == gone and going_on[0].arm.stop == "resume"
    command, at = going_on[0].command, going_on[0].k
    assert all(np.array_equal(s.arm.joints, steps[at - 1].arm.joints) for s in steps[at - 20 : at + 1])  # stopped
    assert np.allclose(command.sample(0.0), steps[at - 1].arm.joints)  # from where it stopped
    assert np.allclose(command.sample(command.duration), q_j) and tracker.heading == j
    assert steps[-1].arm.held == j
    for later in steps[at + 1 : at + 10]:
        assert np.allclose(later.arm.joints, command.sample((later.k - at) / rate), atol=1e-9)
    assert tracker.run().contacts == 0 and len(tracker.run().halts) == 1
