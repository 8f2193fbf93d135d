"""Tracking with the arm moving in real time (planner.tracking.policies), on made-up occlusion over the
demo scene's frame: transit and arrival timed by the UR10's limits, the camera judged at its actual
pose, hysteresis, the oracle against the other policies in its own model."""

from __future__ import annotations

import numpy as np
import pytest
from frames import frames_with, reachable

from planner.base.errors import InputError
from planner.cell.motion_timing import move_duration
from planner.tracking.arm_stepper import nearest_facet
from planner.tracking.policies import POLICIES, PolicySettings, run_policy, simulate

RATE = 30.0


def test_a_move_takes_its_duration_in_transit_and_arrives(base_frame):
    a, b = reachable(base_frame)[0], reachable(base_frame)[20]
    frames = frames_with(base_frame, [[]] * 120)
    run = simulate(frames, a, lambda k, held, rested: b if k == 10 else held, PolicySettings(), "scripted")
    duration = move_duration(base_frame.kinematics.joints[a], base_frame.kinematics.joints[b])
    arrive = 10 + duration * RATE
    assert run.moves == ((10, a, b, pytest.approx(duration)),)
    assert run.held[10] == a and np.all(run.held[11 : int(np.ceil(arrive))] == -1)
    assert run.held[int(np.ceil(arrive)) + 1] == b and np.all(run.held[int(np.ceil(arrive)) + 1 :] == b)
    # in transit the camera is judged at its actual pose: it sweeps from a's facet towards b's
    assert run.camera_view[11] in (a,) + tuple(np.argsort(base_frame.geodesic[a])[:7])
    assert run.camera_view[int(np.ceil(arrive)) - 1] in (b,) + tuple(np.argsort(base_frame.geodesic[b])[:7])
    assert run.path_m > 0 and run.joint_rad > 0
    # where the camera is: on the views at rest, a continuous FK path in between
    positions = run.camera_positions_in_world
    assert positions.shape == (120, 3)
    assert np.allclose(positions[:11], base_frame.dome.positions_in_world[a])
    assert np.allclose(positions[-1], base_frame.dome.positions_in_world[b], atol=2e-3)  # IK's tolerance
    assert np.linalg.norm(np.diff(positions, axis=0), axis=1).max() < 0.1  # < 3 m/s at 30 Hz


def test_the_camera_is_occluded_when_the_facet_it_is_on_is(base_frame):
    a = reachable(base_frame)[3]
    frames = frames_with(base_frame, [[]] * 10 + [[a]] * 10)
    run = simulate(frames, a, lambda k, held, rested: held, PolicySettings(), "stay")
    assert not run.occluded[:10].any() and run.occluded[10:].all()
    assert nearest_facet(base_frame.dome, base_frame.dome.positions_in_world[a]) == a


def test_paper_moves_off_an_occluded_view_and_hysteresis_ignores_small_gains(base_frame):
    views = reachable(base_frame)
    a = views[5]
    # the held view is occluded from frame 5 to 60: every policy leaves it
    frames = frames_with(base_frame, [[]] * 5 + [[a]] * 55 + [[]] * 30)
    for policy in ("paper", "hysteresis"):
        run = run_policy(policy, frames, a)
        assert run.moves and run.moves[0][0] == 5 and run.moves[0][1] == a
    # no occlusion at all: the paper's weights stay (eq. 15 keeps a free view), hysteresis too
    calm = frames_with(base_frame, [[]] * 40)
    assert not run_policy("hysteresis", calm, a).moves


def test_hysteresis_never_moves_more_than_paper_on_flickering_occlusion(base_frame):
    views = reachable(base_frame)
    rng = np.random.default_rng(4)
    rows = [list(rng.choice(views, size=8, replace=False)) if k % 3 else [] for k in range(150)]
    frames = frames_with(base_frame, rows)
    for start in views[:6]:
        paper = run_policy("paper", frames, start)
        hysteresis = run_policy("hysteresis", frames, start)
        assert len(hysteresis.moves) <= len(paper.moves)


def test_the_oracle_is_a_lower_bound_in_the_simulation(base_frame):
    """The DP plans with the simulation's own model of the moving camera (transit frames judged on
    the nearest facet): replayed, it has the occluded frames it planned, and no policy has a lower
    occluded frames + λ · moves."""
    from planner.core.decision import occluded_views
    from planner.tracking.arm_stepper import transits_for
    from planner.tracking.oracle_path import evaluate_path, move_count_cost

    views = reachable(base_frame)
    rng = np.random.default_rng(7)
    centre = views[10]
    near = [int(v) for v in np.argsort(base_frame.geodesic[centre])[:6]]
    rows = [near if 20 <= k < 80 else list(rng.choice(views, size=3, replace=False)) for k in range(120)]
    frames = frames_with(base_frame, rows)
    settings = PolicySettings(move_penalty=3.0)

    def cost(run):
        return int(run.occluded.sum()) + settings.move_penalty * len(run.moves)

    oracle = run_policy("oracle", frames, centre, settings)
    assert oracle.moves  # the occlusion of frames 20–80 is worth moving for
    for policy in ("paper", "hysteresis"):
        assert cost(oracle) <= cost(run_policy(policy, frames, centre, settings)) + 1e-9
    # the replay is the plan: the DP's cost of the simulated path is the simulated cost
    transit_frames, transit_views = transits_for(frames, settings.limits).tables()
    occluded = np.array([occluded_views(f, settings.m0) for f in frames.frames])
    planned = evaluate_path(  # the simulation's held views are the DP's form: departure frame on the view, then −1
        oracle.held,
        occluded,
        base_frame.kinematics.reachable,
        centre,
        move_count_cost(base_frame.dome.n_views),
        transit_frames,
        settings.move_penalty,
        transit_views,
    )
    assert planned.occluded_frames == int(oracle.occluded.sum()) and planned.moves == len(oracle.moves)


def test_policies_refuse_bad_input(base_frame):
    frames = frames_with(base_frame, [[]] * 5)
    with pytest.raises(InputError, match="policy 'teleport'"):
        run_policy("teleport", frames, reachable(base_frame)[0])
    unreachable = int(np.flatnonzero(~base_frame.kinematics.reachable)[0])
    with pytest.raises(InputError, match="unreachable"):
        run_policy("paper", frames, unreachable)
    with pytest.raises(InputError, match="occluding voxels"):
        run_policy("predictive", frames, reachable(base_frame)[0])
    assert POLICIES == ("paper", "hysteresis", "predictive", "oracle")
    from planner.cli.options import POLICY_NAMES

    assert POLICY_NAMES == POLICIES


def test_dnbv_track_policy_prints_the_metrics(built_datasets):
    import json
    import subprocess
    import sys

    run = subprocess.run(
        [sys.executable, "-m", "planner.cli", "track", "--mode", "full", "--policy", "all", "--starts", "11", "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr
    rows = json.loads(run.stdout)["runs"]
    assert [r["policy"] for r in rows] == list(POLICIES)
    for r in rows:
        assert set(r) >= {"occluded_fraction", "moves", "path_m", "joint_rad", "transit_frames", "plan_ms_per_frame"}
        assert r["frames"] == 61 and 0.0 <= r["occluded_fraction"] <= 1.0


def test_moves_through_an_occupied_voxel_are_counted_for_paper_and_avoided_by_the_others(base_frame):
    """A blob of SEEN voxels where the camera passes half-way from a to b, while a is occluded:
    paper makes the move and counts the collision; hysteresis detours or waits: 0 collisions."""
    from planner.cell.view_kinematics import robot_for

    views = reachable(base_frame)
    a = views[0]
    frames_free = frames_with(base_frame, [[]] * 5 + [[a]] * 40)
    paper_free = run_policy("paper", frames_free, a)
    assert paper_free.moves, "the paper policy must leave the occluded view"
    b = paper_free.moves[0][2]
    robot = robot_for(base_frame.scene.mount)
    q_a, q_b = base_frame.kinematics.joints[a], base_frame.kinematics.joints[b]
    from planner.cell.motion_timing import move_delta

    middle = robot.camera_pose(q_a + 0.5 * move_delta(q_a, q_b))[:3, 3]
    offsets = np.stack(np.meshgrid(*[np.arange(-3, 4) * 0.01] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    blob = middle + offsets
    occluders = [blob] * len(frames_free.frames)
    paper = run_policy("paper", frames_free, a, occluders=occluders)
    assert paper.collisions >= 1
    careful = run_policy("hysteresis", frames_free, a, occluders=occluders)
    assert careful.collisions == 0
    assert not careful.moves or careful.moves[0][2] != b or careful.moves[0][1] != a


def test_predictive_leaves_before_an_occluder_arrives_when_it_watches_around_the_dome(base_frame):
    """A hand-sized block comes in along the held view's line of sight from 0.35 m outside the
    dome at 1 m/s: inside the dome (the cone) nothing is seen until it occludes, but the watch
    region sees it coming. Paper and the tracks alone leave when the view is lost; predictive
    with the watch region leaves before (a block heading for the target shadows a growing patch
    around the view, which the slow start of the move does not clear: no fewer frames lost here)."""
    from planner.core.occluder_projection import count_occluders, projection_origin
    from planner.tracking.arm_stepper import Occupancy

    dome, projection = base_frame.dome, base_frame.scene.projection
    a = max(reachable(base_frame), key=lambda v: dome.directions[v] @ dome.normal_in_world)  # near the pole
    inward = -dome.directions[a]
    origin = projection_origin(dome, projection)
    axes = (np.arange(8) - 3.5) * 0.02
    block = origin - inward * 1.05 + np.stack(np.meshgrid(axes, axes, axes, indexing="ij"), -1).reshape(-1, 3)
    at = [block + inward * 1.0 * k / RATE for k in range(60)]
    occluded_rows = [np.flatnonzero(count_occluders(dome, b, projection) >= 3).tolist() for b in at]
    lost = next(k for k, row in enumerate(occluded_rows) if a in row)
    assert lost > 8, "the block must be outside the dome for the predictors' first frames"
    frames = frames_with(base_frame, occluded_rows)
    cone = tuple(np.zeros((0, 3)) for _ in at)  # the cone's voxels: ignored here, the counts say it
    watched = Occupancy(cone, tuple(np.floor(b / 0.02) * 0.02 + 0.01 for b in at))
    paper = run_policy("paper", frames, a)
    tracks_only = run_policy("predictive", frames, a, occluders=list(cone))
    predictive = run_policy("predictive", frames, a, occluders=watched)
    assert paper.moves[0][0] == lost and tracks_only.moves[0][0] >= lost
    assert predictive.moves and predictive.moves[0][0] < lost
    assert predictive.occluded.sum() <= paper.occluded.sum()


def test_moves_through_occupied_space_beyond_the_cone_are_counted_and_avoided(base_frame):
    """A block of 2 cm watch voxels on the link that moves furthest outside the dome's sphere,
    half-way through a move, where the cone sees nothing: with the space beyond the cone read
    (`Occupancy.beyond`), paper counts the collision and hysteresis avoids it; with the cone alone
    nobody sees it."""
    from planner.cell.arm_capsules import capsule_segments, swept_arm
    from planner.cell.motion_timing import move_delta
    from planner.cell.view_kinematics import robot_for
    from planner.tracking.arm_stepper import Occupancy

    views = reachable(base_frame)
    a = views[0]
    b = max(views, key=lambda v: base_frame.kinematics.joint_distances[a, v])  # a long move: the links swing
    frames = frames_with(base_frame, [[]] * 5 + [[v for v in views if v != b]] * 40)  # b alone is free
    assert run_policy("paper", frames, a).moves[0][1:3] == (a, b)
    robot = robot_for(base_frame.scene.mount)
    q_a, q_b = base_frame.kinematics.joints[a], base_frame.kinematics.joints[b]
    starts, ends = capsule_segments(swept_arm(robot), np.stack([q_a, q_a + 0.5 * move_delta(q_a, q_b)]))
    centres = 0.5 * (starts + ends)  # (2, C, 3): at rest on a, half-way
    outside = np.linalg.norm(centres[1] - base_frame.dome.target_in_world, axis=1) > base_frame.dome.radius + 0.1
    moved = np.where(outside, np.linalg.norm(centres[1] - centres[0], axis=1), 0.0)
    assert moved.max() > 0.2  # clear of the self-filter around the arm at rest
    offsets = np.stack(np.meshgrid(*[np.arange(-2, 3) * 0.02] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    block = centres[1, int(np.argmax(moved))] + offsets
    empty = np.zeros((0, 3))
    n = len(frames.frames)
    seen = Occupancy((empty,) * n, (block,) * n, (block,) * n)
    blind = Occupancy((empty,) * n, (block,) * n, None)
    assert run_policy("paper", frames, a, occluders=blind).collisions == 0
    assert run_policy("paper", frames, a, occluders=seen).collisions >= 1
    careful = run_policy("hysteresis", frames, a, occluders=seen)
    assert careful.collisions == 0
    assert not careful.moves or careful.moves[0][2] != b or careful.moves[0][1] != a


def test_a_hand_that_comes_into_a_moving_arms_path_is_a_collision_unless_it_is_gone_the_next_frame(base_frame):
    """The path a → b is free when the move leaves; a blob of SEEN voxels then appears half-way
    along it and stays: the arm meets it in transit (contacts, one collision for the move), which
    the oracle, knowing the future, avoids. The same blob for one frame only (a speck) is no
    contact: a transit contact needs the voxels in the frame before too."""
    from planner.cell.motion_timing import move_delta
    from planner.cell.view_kinematics import robot_for
    from planner.tracking.arm_stepper import transits_for

    views = reachable(base_frame)
    a = views[0]
    frames = frames_with(base_frame, [[]] * 5 + [[a]] * 55)
    free = run_policy("hysteresis", frames, a, occluders=[np.zeros((0, 3))] * len(frames.frames))
    (left, _, b, _), *_ = free.moves
    assert free.collisions == 0 and free.contacts == 0
    robot = robot_for(base_frame.scene.mount)
    q_a, q_b = base_frame.kinematics.joints[a], base_frame.kinematics.joints[b]
    middle = robot.camera_pose(q_a + 0.5 * move_delta(q_a, q_b))[:3, 3]
    offsets = np.stack(np.meshgrid(*[np.arange(-3, 4) * 0.01] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    blob, nothing = middle + offsets, np.zeros((0, 3))
    d = len(transits_for(frames, PolicySettings().limits).move(a, b).facets)
    stays = [nothing if k < left + 3 else blob for k in range(len(frames.frames))]
    unstopped = PolicySettings(stop=None)  # the arm never stops on the way: it meets the blob
    hit = run_policy("hysteresis", frames, a, unstopped, occluders=stays)
    assert hit.moves[0][:3] == (left, a, b)  # free when it left
    assert hit.contacts >= 1 and hit.collisions == 1 and hit.halts == ()
    oracle = run_policy("oracle", frames, a, occluders=stays)
    assert oracle.contacts == 0 and oracle.collisions == 0
    passing = [np.zeros((0, 3))] * len(frames.frames)
    for k in range(left + 1, left + d):  # a speck on one frame, wherever the arm is: never twice running
        speck = list(passing)
        speck[k] = blob
        assert run_policy("hysteresis", frames, a, unstopped, occluders=speck).contacts == 0


def test_the_arm_stops_short_of_a_hand_in_its_path_and_goes_back_or_on_once_a_way_is_clear(base_frame):
    """The longest move from view a leaves at frame 5 with its path free; 3 frames later a blob of
    SEEN voxels comes round the camera's position 60 % along the path and stays 90 frames. With
    the protective stop (`PolicySettings.stop`) the arm brakes short of it (no contact, no
    collision; every blob voxel beyond the self-filter's padding of it) and, the way back being
    clear, goes back to a. With a second blob round a's camera position from the frame after the
    stop, it stays stopped until both have gone, then goes on to b; the run's trajectory passes
    through where it stopped, leaving it then. With no stop (the default) the arm meets the blob."""
    from planner.cell.arm_capsules import capsule_segments, swept_arm
    from planner.cell.arm_clearance import DEFAULT_SELF_PADDING, distance_to_capsules
    from planner.cell.motion_timing import move_delta
    from planner.cell.protective_stop import StopModel
    from planner.cell.view_kinematics import robot_for
    from planner.tracking.arm_stepper import ArmStepper, transits_for

    views = reachable(base_frame)
    a, left = views[0], 5
    frames = frames_with(base_frame, [[]] * 180)
    transits = transits_for(frames, PolicySettings().limits)
    b = max((v for v in views if v != a), key=lambda v: transits.move(a, v).duration)
    robot = robot_for(base_frame.scene.mount)
    q_a, q_b = base_frame.kinematics.joints[a], base_frame.kinematics.joints[b]
    offsets = np.stack(np.meshgrid(*[np.arange(-3, 4) * 0.01] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    blob = robot.camera_pose(q_a + 0.6 * move_delta(q_a, q_b))[:3, 3] + offsets
    gone = left + 90  # long after the arm has stopped
    stays = [blob if left + 3 <= k < gone else np.zeros((0, 3)) for k in range(len(frames.frames))]
    stopping = PolicySettings(stop=StopModel())

    def chooser(k, held, rested):
        return b if k == left else held

    def stepped(occupied, hold_from=None):
        arm = ArmStepper(transits, base_frame, a, frames.rate_hz, occupied, True, stopping.stop)
        holding = hold_from if hold_from is not None else len(frames.frames)
        return arm, [arm.step(k, chooser, hold=k >= holding) for k in range(len(frames.frames))]

    arm, steps = stepped(stays)
    assert arm.contacts == 0 and arm.collisions == 0 and len(arm.halts) == 1
    asked, went, where, way = arm.halts[0]
    assert left + 3 < asked < went < gone and steps[asked].stop == "stop" and steps[went].stop == "resume"
    assert way == a and steps[-1].held == a  # back where it came from
    held, _ = stepped(stays, hold_from=asked)  # no fresh frames since the stop: it never goes on
    assert held.halts[0][1] == -1 and held.heading == b
    went_back = simulate(frames, a, chooser, stopping, "hysteresis", stays, avoid=True)
    back = went_back.trajectory(base_frame.kinematics.joints)
    assert np.allclose(back.positions[[0, 2]], [q_a, q_a]) and np.allclose(back.positions[1], where)
    records = went_back.decision_records(base_frame.kinematics.joints)
    assert {r["view"] for r in records[left:went]} == {b + 1} and {r["view"] for r in records[went:]} == {a + 1}
    radius = np.asarray(swept_arm(robot).capsules.radius)
    for step in steps[left + 3 : gone]:  # the blob there: never taken for the arm itself
        starts, ends = capsule_segments(swept_arm(robot), step.joints[None])
        assert (distance_to_capsules(blob, starts[0], ends[0]) - radius).min() > DEFAULT_SELF_PADDING
    behind = base_frame.dome.positions_in_world[a] + offsets  # the way back blocked too
    boxed = [np.concatenate([c, behind]) if asked < k < gone else c for k, c in enumerate(stays)]
    arm, steps = stepped(boxed)
    assert arm.contacts == 0 and len(arm.halts) == 1 and arm.halts[0][0] == asked
    _, went, where, way = arm.halts[0]
    assert went == gone and way == b and np.array_equal(steps[asked].joints, stepped(stays)[1][asked].joints)
    stopped = [s.k for s in steps if np.array_equal(s.joints, where)]
    assert stopped == list(range(stopped[0], went + 1)) and all(steps[k].held == -1 for k in stopped)
    arrived = next(s.k for s in steps[went:] if s.held == b)
    assert arrived - went == len(transits.move_from(where, b).facets)
    run = simulate(frames, a, chooser, stopping, "hysteresis", boxed, avoid=True)
    assert run.contacts == 0 and len(run.halts) == 1 and run.metrics()["protective_stops"] == 1
    trajectory = run.trajectory(base_frame.kinematics.joints)
    assert len(trajectory.positions) == 3 and np.allclose(trajectory.positions[1], where)
    assert trajectory.departures[1] == pytest.approx(went / frames.rate_hz)
    unstopped = simulate(frames, a, chooser, PolicySettings(), "hysteresis", stays, avoid=True)
    assert unstopped.contacts >= 1 and unstopped.halts == ()


def test_a_move_meets_the_fronts_heading_into_its_path_and_not_those_heading_away(base_frame):
    """A blob of front voxels 30 cm in from the camera's position half-way along the move a → b
    (towards the target: the arm is all outside the dome, so at least 30 cm from it throughout):
    moving towards it at the speed that brings it there by then, the move meets it; a tenth as
    fast, moving away, or not moved on (no horizon), it does not; nor with no fronts."""
    from planner.cell.view_kinematics import robot_for
    from planner.tracking.arm_stepper import move_meets_fronts, transits_for
    from planner.tracking.predict.fronts import Fronts

    views = reachable(base_frame)
    a, b = views[0], views[-1]
    frames = frames_with(base_frame, [[]] * 3)
    transits = transits_for(frames, PolicySettings().limits)
    move, robot, kin = transits.move(a, b), robot_for(base_frame.scene.mount), base_frame.kinematics
    half = len(move.facets) // 2
    camera = move.positions_in_world[half]
    outward = camera - base_frame.dome.target_in_world
    outward /= np.linalg.norm(outward)
    blob = camera - 0.3 * outward + np.stack(np.meshgrid(*[np.arange(-1, 2) * 0.02] * 3), axis=-1).reshape(-1, 3)

    def meets(velocity, horizon_s=0.2):
        fronts = Fronts(blob, np.broadcast_to(velocity, blob.shape).copy())
        return move_meets_fronts(robot, kin, move, a, fronts, frames.rate_hz, horizon_s, 0.02)

    time_there = half / frames.rate_hz
    towards = outward * 0.3 / time_there
    assert meets(towards, horizon_s=10.0)
    assert not meets(towards * 0.1, horizon_s=10.0)  # a fifth of the way by the move's end
    assert not meets(-towards, horizon_s=10.0)
    assert not meets(towards, horizon_s=0.0)  # not moved on: where they are now is clear
    nothing = Fronts(np.zeros((0, 3)), np.zeros((0, 3)))
    assert not move_meets_fronts(robot, kin, move, a, nothing, frames.rate_hz, 0.2, 0.02)
