"""Tests of planner.cell.motion_timing: UR10 limits, synchronised trapezoidal timing, sampling,
CSV and ROS 2 bag export."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys.stores.ros2_humble import trajectory_msgs__msg__JointTrajectory as JointTrajectory

from planner.base.errors import InputError
from planner.cell import motion_timing as M
from planner.cell.robot import WRAPPED_JOINTS, joint_distance
from planner.cell.view_kinematics import robot_for

LIMITS = M.UR10_LIMITS
TWO_PI = 2.0 * np.pi
CHECK_RATE_HZ = 2000.0  # dense uniform grid for the numerical derivative checks
REL_TOL = 1e-6  # relative slack on the limits (rounding); the profiles touch them exactly


# -- helpers --------------------------------------------------------------------------------
def uniform_samples(trajectory: M.Trajectory, rate_hz: float = CHECK_RATE_HZ):
    """(times (M,), q (M, 6), qd (M, 6)) on a uniform grid covering [0, duration] and a bit beyond."""
    dt = 1.0 / rate_hz
    times = np.arange(-2, int(math.ceil(trajectory.duration * rate_hz)) + 3) * dt
    return times, trajectory.sample_many(times), trajectory.velocity_many(times)


def numeric_derivatives(trajectory: M.Trajectory, rate_hz: float = CHECK_RATE_HZ):
    """Finite-difference velocity (M-1, 6) rad/s and acceleration (M-2, 6) rad/s² of the positions."""
    times, q, _ = uniform_samples(trajectory, rate_hz)
    dt = times[1] - times[0]
    return np.diff(q, axis=0) / dt, np.diff(q, n=2, axis=0) / (dt * dt)


def assert_within_limits(trajectory: M.Trajectory, limits: M.JointLimits = LIMITS, rate_hz: float = CHECK_RATE_HZ):
    _, q, qd = uniform_samples(trajectory, rate_hz)
    velocity, acceleration = numeric_derivatives(trajectory, rate_hz)
    speed_cap = limits.speed * (1.0 + REL_TOL) + 1e-9
    accel_cap = limits.acceleration * (1.0 + REL_TOL) + 1e-6
    assert np.all(np.abs(qd) <= speed_cap), np.abs(qd).max(axis=0)
    assert np.all(np.abs(velocity) <= speed_cap), np.abs(velocity).max(axis=0)
    assert np.all(np.abs(acceleration) <= accel_cap), np.abs(acceleration).max(axis=0)
    assert np.all(q >= limits.lower - 1e-9) and np.all(q <= limits.upper + 1e-9)


def single_joint_time(distance: float, speed: float, accel: float) -> float:
    """Minimum rest-to-rest time (s) of one joint on its own (trapezoid or triangle)."""
    if distance == 0.0:
        return 0.0
    if speed * speed / accel >= distance:
        return 2.0 * math.sqrt(distance / accel)
    return distance / speed + speed / accel


def q_of(**joints: float) -> np.ndarray:
    q = np.zeros(6)
    for name, value in joints.items():
        q[M.JOINT_NAMES.index(f"{name}_joint")] = value
    return q


# -- limits ---------------------------------------------------------------------------------
def test_ur10_limit_values():
    assert np.allclose(np.degrees(M.UR10_MAX_JOINT_SPEED), [120, 120, 180, 180, 180, 180])
    assert np.allclose(M.UR10_JOINT_ACCELERATION, 1.4)  # URScript movej default a (rad/s²)
    assert np.allclose(M.UR10_POSITION_LOWER, -TWO_PI) and np.allclose(M.UR10_POSITION_UPPER, TWO_PI)
    assert M.JOINT_NAMES == (
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    )
    with pytest.raises(ValueError):
        LIMITS.speed[0] = 10.0  # read-only


def test_scaled_limits():
    slow = LIMITS.scaled(speed=0.5, accel=2.0)
    assert np.allclose(slow.speed, 0.5 * LIMITS.speed)
    assert np.allclose(slow.acceleration, 2.0 * LIMITS.acceleration)
    assert np.array_equal(slow.lower, LIMITS.lower)
    q_a, q_b = np.zeros(6), q_of(shoulder_pan=3.0)
    assert M.move_duration(q_a, q_b, slow) > M.move_duration(q_a, q_b)
    for bad in ({"speed": 0.0}, {"speed": 1.5}, {"accel": -1.0}, {"accel": float("nan")}):
        with pytest.raises(ValueError):
            LIMITS.scaled(**bad)
    with pytest.raises(ValueError):
        M.JointLimits(-LIMITS.speed, LIMITS.acceleration, LIMITS.lower, LIMITS.upper)


# -- timing ---------------------------------------------------------------------------------
def test_move_respects_limits_and_is_time_optimal():
    q_a = np.array([0.3, -1.2, 1.0, -0.5, 1.5, 0.0])
    q_b = np.array([-1.9, 0.4, -1.2, 2.0, -1.0, 2.5])
    trajectory = M.time_path([q_a, q_b])
    assert trajectory.duration == pytest.approx(M.move_duration(q_a, q_b))
    assert_within_limits(trajectory)
    # Time-optimal for a synchronised move: some joint at its acceleration limit, and (trapezoid) some at its speed.
    _, acceleration = numeric_derivatives(trajectory)
    assert np.any(np.abs(acceleration).max(axis=0) >= LIMITS.acceleration * (1.0 - 1e-3))
    fast = LIMITS.scaled(accel=5.0)  # at 1.4 rad/s² this move is triangular: the speed limit is not reached
    trapezoid = M.time_path([q_a, q_b], fast)
    assert trapezoid.accel_times[0] < 0.5 * trapezoid.duration
    assert_within_limits(trapezoid, fast)
    _, _, qd = uniform_samples(trapezoid)
    _, acceleration = numeric_derivatives(trapezoid)
    assert np.any(np.abs(qd).max(axis=0) >= fast.speed * (1.0 - 1e-9))
    assert np.any(np.abs(acceleration).max(axis=0) >= fast.acceleration * (1.0 - 1e-3))
    # No joint could do its own part faster than the whole move takes.
    delta = M.move_delta(q_a, q_b)
    own = [single_joint_time(abs(d), v, a) for d, v, a in zip(delta, LIMITS.speed, LIMITS.acceleration, strict=True)]
    assert trajectory.duration >= max(own) - 1e-12


def test_all_joints_start_and_arrive_together():
    q_a = np.array([0.3, -1.2, 1.0, -0.5, 1.5, 0.0])
    q_b = np.array([-1.9, 0.4, -1.2, 2.0, -1.0, 2.5])
    trajectory = M.time_path([q_a, q_b])
    times, q, qd = uniform_samples(trajectory)
    inside = (times > 1e-9) & (times < trajectory.duration - 1e-9)
    assert np.all(np.abs(qd[inside]) > 0.0), "every moving joint moves during the whole move"
    assert np.all(qd[~inside] == 0.0), "and rests before and after"
    # One normalised profile for all joints: a straight line in joint space.
    delta = q_b - q_a
    progress = (q - q_a) / delta
    assert np.allclose(progress, progress[:, :1], atol=1e-12)
    assert np.allclose(trajectory.sample(trajectory.duration), q_b, atol=1e-12)
    assert np.allclose(trajectory.sample(-1.0), q_a) and np.allclose(trajectory.sample(1e3), q_b)


def test_zero_length_moves():
    q = np.array([0.1, -1.0, 1.2, -2.0, 0.5, 6.0])
    assert M.move_duration(q, q) == 0.0
    trajectory = M.time_path([q, q, q])
    assert trajectory.duration == 0.0
    times, q_samples, qd = M.sample(trajectory, 125.0)
    assert times.tolist() == [0.0] and np.array_equal(q_samples[0], q) and np.all(qd == 0.0)
    # A whole turn of a wrapped joint is the same pose: no motion.
    assert M.move_duration(q_of(shoulder_pan=-np.pi), q_of(shoulder_pan=np.pi)) == 0.0
    assert M.move_duration(q_of(wrist_3=0.0), q_of(wrist_3=TWO_PI)) == 0.0
    # A single waypoint: a trajectory at rest.
    single = M.time_path([q])
    assert single.duration == 0.0 and np.array_equal(single.sample(5.0), q)
    # A zero-length move inside a path costs nothing but the dwell.
    path = M.time_path([q, q, q_of(shoulder_pan=0.5)], dwell_s=0.25)
    assert path.times[1] == 0.0 and path.departures[1] == 0.25


def test_triangular_and_trapezoidal_moves():
    distance = 0.1  # rad, far below v²/a: the speed limit is never reached
    short = M.time_path([np.zeros(6), q_of(wrist_1=distance)])
    accel = LIMITS.acceleration[3]
    assert short.duration == pytest.approx(2.0 * math.sqrt(distance / accel), rel=1e-12)
    assert short.accel_times[0] == pytest.approx(short.duration / 2.0)
    peak = np.abs(short.velocity_many(np.linspace(0.0, short.duration, 2001))[:, 3]).max()
    assert peak == pytest.approx(math.sqrt(distance * accel), rel=1e-6) and peak < LIMITS.speed[3]
    assert_within_limits(short)

    # At the default 1.4 rad/s² a pan move is triangular up to v²/a = 3.13 rad (> π, the longest short way):
    # pan moves of 3 rad cruise at the speed limit only with a faster acceleration.
    assert M.time_path([np.zeros(6), q_of(shoulder_pan=3.0)]).accel_times[0] == pytest.approx(math.sqrt(3.0 / 1.4))
    distance, limits = 3.0, LIMITS.scaled(accel=3.0)
    long = M.time_path([np.zeros(6), q_of(shoulder_pan=distance)], limits)
    speed, accel = limits.speed[0], limits.acceleration[0]
    assert long.duration == pytest.approx(distance / speed + speed / accel, rel=1e-12)
    assert long.accel_times[0] == pytest.approx(speed / accel, rel=1e-12)
    assert long.velocity(long.duration / 2.0)[0] == pytest.approx(speed, rel=1e-12)
    assert_within_limits(long, limits)


def test_wrapped_joints_take_the_short_way():
    q_a = q_of(shoulder_pan=3.0, elbow=3.0, wrist_2=-3.0)
    q_b = q_of(shoulder_pan=-3.0, elbow=-3.0, wrist_2=3.0)
    delta = M.move_delta(q_a, q_b)
    assert delta[0] == pytest.approx(TWO_PI - 6.0)  # through π, not through 0
    assert delta[2] == pytest.approx(-6.0)  # the elbow is never wrapped
    assert delta[4] == pytest.approx(6.0 - TWO_PI)
    assert np.linalg.norm(delta) == pytest.approx(joint_distance(q_a, q_b))  # as the planner measures moves
    trajectory = M.time_path([q_a, q_b])
    middle = trajectory.sample(trajectory.duration / 2.0)
    assert middle[0] == pytest.approx(np.pi) and middle[4] == pytest.approx(-np.pi)
    end = trajectory.positions[-1]
    assert end[0] == pytest.approx(TWO_PI - 3.0) and end[2] == pytest.approx(-3.0)  # the same pose as q_b
    assert np.allclose(np.mod(end - q_b + np.pi, TWO_PI) - np.pi, 0.0, atol=1e-12)


def test_short_way_beyond_the_position_limit_turns_the_other_way():
    q_a = q_of(shoulder_pan=6.0)  # near +2π
    q_b = q_of(shoulder_pan=0.4)  # the short way (+0.683 rad) would end at 6.683 > 2π
    delta = M.move_delta(q_a, q_b)
    assert delta[0] == pytest.approx(0.4 - 6.0)
    trajectory = M.time_path([q_a, q_b])
    assert trajectory.positions[-1, 0] == pytest.approx(0.4)
    assert_within_limits(trajectory)


def test_path_keeps_turning_the_short_way_until_the_position_limit():
    # The pan in steps of +2.5 rad (given wrapped to (-π, π]): continuous, each step the short way,
    # until +2.5 would pass +2π; that step turns back (2.5 − 2π), then the steps go on.
    waypoints = np.zeros((6, 6))
    waypoints[:, 0] = np.mod(np.arange(6) * 2.5 + np.pi, TWO_PI) - np.pi
    trajectory = M.time_path(waypoints)
    pan = trajectory.positions[:, 0]
    assert np.allclose(np.diff(pan), [2.5, 2.5, 2.5 - TWO_PI, 2.5, 2.5])
    turns = (pan - waypoints[:, 0]) / TWO_PI
    assert np.allclose(turns, np.round(turns))  # the same poses as the waypoints
    assert_within_limits(trajectory)


joint_range = st.floats(-TWO_PI, TWO_PI, allow_nan=False)
elbow_range = st.floats(-np.pi, np.pi, allow_nan=False)
configuration = st.tuples(joint_range, joint_range, elbow_range, joint_range, joint_range, joint_range)


@settings(max_examples=80, deadline=None)
@given(configuration, configuration, st.floats(0.2, 1.0), st.floats(0.5, 3.0))
def test_random_moves_property(q_a, q_b, speed_scale, accel_scale):
    limits = LIMITS.scaled(speed=speed_scale, accel=accel_scale)
    q_a, q_b = np.array(q_a), np.array(q_b)
    delta = M.move_delta(q_a, q_b, limits)
    trajectory = M.time_path([q_a, q_b], limits)
    assert trajectory.duration == M.move_duration(q_a, q_b, limits) >= 0.0
    # Ends at the same pose as q_b (whole turns apart on wrapped joints, exactly on the elbow).
    end = trajectory.sample(trajectory.duration)
    turns = (end - q_b) / TWO_PI
    assert np.allclose(turns, np.round(turns), atol=1e-9) and abs(end[2] - q_b[2]) < 1e-12
    # The short way (as joint_distance), unless it leaves the position range: then the other way round.
    short = np.where(WRAPPED_JOINTS, np.pi - np.mod(np.pi - (q_b - q_a), TWO_PI), q_b - q_a)
    if limits.within(q_a + short):
        assert np.allclose(delta, short, atol=1e-12)
        assert np.linalg.norm(delta) == pytest.approx(joint_distance(q_a, q_b), abs=1e-9)
    else:
        turned = ~np.isclose(delta, short, atol=1e-12)
        assert np.all(WRAPPED_JOINTS[turned]) and np.allclose(np.abs(delta[turned] - short[turned]), TWO_PI)
    assert_within_limits(trajectory, limits, rate_hz=500.0)
    own = [single_joint_time(abs(d), v, a) for d, v, a in zip(delta, limits.speed, limits.acceleration, strict=True)]
    assert trajectory.duration >= max(own) - 1e-9


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(configuration, configuration), min_size=1, max_size=6), st.floats(0.2, 1.0))
def test_batched_moves_equal_one_at_a_time(pairs, speed_scale):
    """move_deltas, segment_timings, rest_to_rest_moves and sample_moves (the oracle's and the
    live tracker's set-up of every move at once) equal move_delta, move_duration, time_path([0, Δ])
    and sample_many move by move, to the bit."""
    limits = LIMITS.scaled(speed=speed_scale)
    q_from, q_to = np.array([a for a, _ in pairs]), np.array([b for _, b in pairs])
    deltas = M.move_deltas(q_from, q_to, limits)
    totals, _ = M.segment_timings(deltas, limits)
    moves = M.rest_to_rest_moves(deltas, limits)
    counts = np.arange(len(pairs)) % 3 + np.ceil(totals * 30.0).astype(np.int64) + 1
    sampled = M.sample_moves(moves, counts, 30.0)
    starts = np.cumsum(counts) - counts
    for p, (a, b) in enumerate(pairs):
        assert np.array_equal(deltas[p], M.move_delta(a, b, limits))
        assert totals[p] == M.move_duration(a, b, limits)
        one = M.time_path(np.stack([np.zeros(6), deltas[p]]), limits)
        for name in ("times", "positions", "departures", "accel_times"):
            assert np.array_equal(getattr(moves[p], name), getattr(one, name)), name
        block = sampled[starts[p] : starts[p] + counts[p]]
        assert np.array_equal(block, one.sample_many(np.arange(counts[p]) / 30.0))


def test_batched_timing_of_a_zero_move_and_bad_input():
    totals, accel = M.segment_timings(np.zeros((2, 6)), LIMITS)
    assert totals.tolist() == [0.0, 0.0] and accel.tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match="q_to"):
        M.move_deltas(np.zeros((2, 6)), np.full((2, 6), 99.0))


# -- paths through the demo scene's views ----------------------------------------------------
def test_path_through_views_reaches_each_view(scene, base_frame):
    kinematics = base_frame.kinematics
    views = np.flatnonzero(kinematics.reachable)[::9][:5]
    assert len(views) == 5
    trajectory = M.time_path(kinematics.joints[views], dwell_s=0.3)
    robot = robot_for(scene.mount)
    positions_in_world = base_frame.dome.positions_in_world
    for k, view in enumerate(views):
        for t in (trajectory.times[k], trajectory.departures[k] if k < len(views) - 1 else trajectory.duration):
            camera_in_world = robot.camera_pose(trajectory.sample(t))[:3, 3]
            assert np.linalg.norm(camera_in_world - positions_in_world[view]) < 1e-3, (k, view, t)
            assert np.all(trajectory.velocity(t) == 0.0)
    assert trajectory.departures[0] == 0.0 and np.allclose(trajectory.departures[1:] - trajectory.times[1:-1], 0.3)
    assert_within_limits(trajectory, rate_hz=500.0)


def test_sample_grid():
    trajectory = M.time_path([np.zeros(6), q_of(shoulder_lift=-0.77, wrist_3=1.3)])
    times, q, qd = M.sample(trajectory, 125.0)
    assert times[0] == 0.0 and times[-1] == trajectory.duration
    assert np.allclose(np.diff(times[:-1]), 1.0 / 125.0)
    assert 0.0 < times[-1] - times[-2] <= 1.0 / 125.0 + 1e-12
    assert np.array_equal(q[-1], trajectory.positions[-1]) and np.all(qd[-1] == 0.0)
    assert np.array_equal(q, trajectory.sample_many(times)) and np.array_equal(qd, trajectory.velocity_many(times))
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(ValueError):
            M.sample(trajectory, bad)


def test_invalid_waypoints():
    with pytest.raises(ValueError, match="waypoints"):
        M.time_path(np.zeros((3, 5)))
    with pytest.raises(ValueError, match=r"waypoints\[1\]"):
        M.time_path([np.zeros(6), q_of(wrist_1=7.0)])
    with pytest.raises(ValueError, match="dwell_s"):
        M.time_path(np.zeros((2, 6)), dwell_s=-1.0)
    with pytest.raises(ValueError, match="q_to"):
        M.move_duration(np.zeros(6), [0.0, 0.0, np.nan, 0.0, 0.0, 0.0])


# -- export ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def trajectory() -> M.Trajectory:
    waypoints = np.array(
        [
            [0.0, -1.5, 1.2, -1.2, -1.57, 0.0],
            [0.4, -1.3, 1.0, -1.3, -1.40, 2.9],
            [0.1, -1.6, 1.4, -1.0, -1.60, -2.9],  # wrist_3 the short way through ±π
        ]
    )
    return M.time_path(waypoints, dwell_s=0.1)


def test_csv_round_trip(tmp_path, trajectory):
    path = tmp_path / "out" / "trajectory.csv"
    M.write_csv(path, trajectory, rate_hz=100.0)
    lines = path.read_text().splitlines()
    assert lines[0].startswith("#") and "rad/s" in lines[0] and "time_s in s" in lines[0]
    assert lines[1].split(",") == ["time_s", *M.JOINT_NAMES, *(f"{n}_velocity" for n in M.JOINT_NAMES)]
    table = np.loadtxt(path, delimiter=",", skiprows=2)
    times, q, qd = M.sample(trajectory, 100.0)
    assert np.array_equal(table, np.column_stack([times, q, qd]))
    assert [p.name for p in path.parent.iterdir()] == ["trajectory.csv"]  # no temporary left behind


def read_bag(path) -> list[tuple[str, str, int, JointTrajectory]]:
    """(topic, message type, record time ns, message) of every message in the bag at ``path``."""
    from rosbags.rosbag2 import Reader

    typestore = M._typestore()
    entries = []
    with Reader(path) as reader:
        for connection, stamp, raw in reader.messages():
            message = typestore.deserialize_cdr(raw, connection.msgtype)
            assert isinstance(message, JointTrajectory)
            entries.append((connection.topic, connection.msgtype, stamp, message))
    return entries


def test_ros2_bag_round_trip(tmp_path, trajectory):
    path = tmp_path / "bags" / "plan"
    M.write_ros2_bag(path, trajectory, rate_hz=50.0, timestamp_ns=1_700_000_000_000_000_000)
    assert sorted(p.name for p in path.iterdir()) == ["metadata.yaml", "plan.db3"]
    assert [p.name for p in path.parent.iterdir()] == ["plan"]  # the staging folder is gone
    [(topic, msgtype, stamp, message)] = read_bag(path)
    assert topic == M.DEFAULT_TOPIC and msgtype == "trajectory_msgs/msg/JointTrajectory"
    assert stamp == 1_700_000_000_000_000_000
    assert message.joint_names == list(M.JOINT_NAMES)
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == (0, 0)
    times, q, qd = M.sample(trajectory, 50.0)
    assert len(message.points) == len(times)
    nanoseconds = [p.time_from_start.sec * 1_000_000_000 + p.time_from_start.nanosec for p in message.points]
    assert nanoseconds == [round(t * 1e9) for t in times]
    assert np.all(np.diff(nanoseconds) > 0)
    assert np.array_equal(np.array([p.positions for p in message.points]), q)
    assert np.array_equal(np.array([p.velocities for p in message.points]), qd)
    assert all(len(p.accelerations) == 0 and len(p.effort) == 0 for p in message.points)


def test_ros2_bag_overwrite(tmp_path, trajectory):
    path = tmp_path / "plan"
    M.write_ros2_bag(path, trajectory, topic="/custom/joint_trajectory")
    with pytest.raises(InputError, match="overwrite=True") as error:
        M.write_ros2_bag(path, trajectory)
    assert str(path) in str(error.value) and "\n" not in str(error.value)
    other = M.time_path([np.zeros(6), q_of(wrist_2=0.3)])
    M.write_ros2_bag(path, other, overwrite=True)
    [(topic, _, _, message)] = read_bag(path)
    assert topic == M.DEFAULT_TOPIC and len(message.points) == len(M.sample(other)[0])
    assert [p.name for p in tmp_path.iterdir()] == ["plan"]


def test_failed_bag_write_keeps_the_old_bag(tmp_path, trajectory, monkeypatch):
    path = tmp_path / "plan"
    M.write_ros2_bag(path, trajectory)
    before = read_bag(path)

    def disk_full(folder):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(M, "_fsync_tree", disk_full)
    with pytest.raises(InputError, match="No space left"):
        M.write_ros2_bag(path, M.time_path(np.zeros((2, 6))), overwrite=True)
    after = read_bag(path)
    assert len(after[0][3].points) == len(before[0][3].points)
    assert [p.name for p in tmp_path.iterdir()] == ["plan"]


def test_bad_output_paths(tmp_path, trajectory):
    def one_line_naming(error, path):
        message = str(error.value)
        assert str(path) in message and "\n" not in message

    folder = tmp_path / "folder"
    folder.mkdir()
    with pytest.raises(InputError, match="is a directory") as error:
        M.write_csv(folder, trajectory)
    one_line_naming(error, folder)
    a_file = tmp_path / "file.txt"
    a_file.write_text("keep me")
    with pytest.raises(InputError, match="not a folder") as error:
        M.write_csv(a_file / "out.csv", trajectory)
    one_line_naming(error, a_file / "out.csv")
    with pytest.raises(InputError, match="not a folder") as error:
        M.write_ros2_bag(a_file / "bag", trajectory)
    one_line_naming(error, a_file / "bag")
    # Existing things that are not bags are never replaced, even with overwrite=True.
    with pytest.raises(InputError, match="not a ROS 2 bag") as error:
        M.write_ros2_bag(a_file, trajectory, overwrite=True)
    one_line_naming(error, a_file)
    (folder / "notes.txt").write_text("keep me too")
    with pytest.raises(InputError, match="metadata.yaml") as error:
        M.write_ros2_bag(folder, trajectory, overwrite=True)
    one_line_naming(error, folder)
    assert a_file.read_text() == "keep me" and (folder / "notes.txt").read_text() == "keep me too"
    with pytest.raises(InputError, match="topic"):
        M.write_ros2_bag(tmp_path / "bag", trajectory, topic="not a topic")


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc (unwritable even for root)")
def test_unwritable_paths(trajectory):
    for write in (M.write_csv, M.write_ros2_bag):
        with pytest.raises(InputError, match="write failed") as error:
            write("/proc/dnbv_motion_test_output", trajectory)
        assert "/proc/dnbv_motion_test_output" in str(error.value)
