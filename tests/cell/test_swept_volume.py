"""Tests of planner.cell.swept_volume: UR10 link capsules, swept moves against SEEN voxels, detours."""

from __future__ import annotations

import math

import coal
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.cell import arm_capsules, arm_clearance
from planner.cell import motion_timing as M
from planner.cell import swept_volume as S
from planner.cell.view_kinematics import robot_for
from planner.core.occluder_projection import project_to_views
from planner.core.voxel_grid import seen_voxel_indices

#: Demo views (0-based) whose direct move the wall tests block: the camera travels ≈ 0.5 m.
WALL_START, WALL_GOAL = 0, 20
EE_LINK = "ee_link"


# -- helpers --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def robot(scene):
    return robot_for(scene.mount)


def _bench_sweep():
    """benchmarks/bench_sweep.py (the clutter and the speed figures live with the benchmarks)."""
    from planner.base.checkout import load_benchmark

    return load_benchmark("bench_sweep")


@pytest.fixture(scope="module")
def arm(robot):
    return arm_capsules.swept_arm(robot)


@pytest.fixture(scope="module")
def clutter(scene):
    """(M, 3) ≈ 5000 voxel centres of random "arms" inside the demo dome (the benchmark's)."""
    return _bench_sweep().benchmark_obstacles(scene.target_in_world, 5000)


def wall_voxels(grid, centre, normal, half: float) -> np.ndarray:
    """(M, 3) m: the centres of the grid's voxels holding a square plate (side 2·half m, normal
    ``normal``, centred at ``centre``), i.e. the SEEN voxels of a dense cloud on it."""
    normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    u, v = arm_capsules.perpendicular_basis(normal)
    offsets = np.arange(-half, half + 1e-9, 0.25 * grid.voxel_size)
    uu, vv = np.meshgrid(offsets, offsets, indexing="ij")
    points = np.asarray(centre) + uu.reshape(-1, 1) * u + vv.reshape(-1, 1) * v
    return grid.voxel_centres(seen_voxel_indices(grid, points))


def ee_path(arm, q_from, q_to, count: int = 201) -> np.ndarray:
    """(count, 3) m: the ee_link capsule's centre (a point of the flange) along the movej."""
    delta = M.move_delta(q_from, q_to)
    starts, ends = arm_capsules.capsule_segments(arm, q_from + np.linspace(0.0, 1.0, count)[:, None] * delta)
    c = arm.capsules.links.index(EE_LINK)
    return 0.5 * (starts[:, c] + ends[:, c])


def wall_across(base_frame, arm, start: int, goal: int, half: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A wall across the move start → goal: (voxel centres (M, 3), its centre (3,), unit normal (3,)):
    perpendicular to the flange's chord, at the flange's position halfway through the move."""
    joints = base_frame.kinematics.joints
    path = ee_path(arm, joints[start], joints[goal])
    normal = (path[-1] - path[0]) / np.linalg.norm(path[-1] - path[0])
    centre = path[len(path) // 2]
    return wall_voxels(base_frame.grid, centre, normal, half), centre, normal


def brute_clearances(
    arm, q_from, delta, obstacles: arm_clearance.Obstacles, step_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Reference: per sample of `sample_plan` (N + 1,), the smallest clearance (m) over the capsules
    tested there, by exhaustion over all obstacles; and (N + 1, C) per capsule (inf where untested)."""
    plan = S.sample_plan(arm, delta, step_m)
    starts, ends = arm_capsules.capsule_segments(arm, q_from + plan.fractions[:, None] * delta)
    per_capsule = np.full((len(plan.fractions), arm.capsules.n_capsules), np.inf)
    for c in range(arm.capsules.n_capsules):
        samples = plan.capsule_samples(c)
        distance = arm_clearance.distance_to_capsules(obstacles.centres_in_world, starts[samples, c], ends[samples, c])
        per_capsule[samples, c] = distance.min(axis=0) - arm.capsules.radius[c] - obstacles.radius
    return per_capsule.min(axis=1), per_capsule


def cone_seen_centres(scene, base_frame) -> np.ndarray:
    """(M, 3) m: the demo frame's SEEN voxels inside the dome (the cone labels' SEEN set)."""
    points = np.concatenate([cloud.points_in_world for cloud in scene.clouds])
    centres = base_frame.grid.voxel_centres(seen_voxel_indices(base_frame.grid, points))
    return centres[project_to_views(base_frame.dome, centres, scene.projection) >= 0]


# -- capsules -------------------------------------------------------------------------------
def test_capsules_contain_the_collision_meshes(robot):
    """Conservative: every vertex, and points spread over every triangle, lie in the link's capsules."""
    capsules = arm_capsules.link_capsules()
    rng = np.random.default_rng(0)
    meshes = arm_capsules.link_meshes(robot)
    assert {mesh.link for mesh in meshes} == set(capsules.links)
    hull_volume, capsule_volume = 0.0, 0.0
    for mesh in meshes:
        own = np.flatnonzero(np.array(capsules.links) == mesh.link)
        weights = rng.dirichlet(np.ones(3), size=(len(mesh.triangles), 8))  # (T, 8, 3) barycentric
        on_triangles = np.einsum("tkv,tvj->tkj", weights, mesh.vertices_in_joint[mesh.triangles]).reshape(-1, 3)
        points = np.concatenate([mesh.vertices_in_joint, on_triangles])
        distance = arm_clearance.distance_to_capsules(points, capsules.start_in_joint[own], capsules.end_in_joint[own])
        inside = np.any(distance <= capsules.radius[own], axis=1)
        assert inside.all(), f"{mesh.link}: {np.count_nonzero(~inside)} points outside its capsules"
        assert np.all(capsules.joints[own] == mesh.joint)
        hull_volume += float(convex_hull_volume(mesh.vertices_in_joint))
        capsule_volume += sum(
            arm_capsules._capsule_volume(
                capsules.start_in_joint[c], capsules.end_in_joint[c], float(capsules.radius[c])
            )
            for c in own
        )
    print(f"\ncapsules: {capsules.n_capsules}, volume {capsule_volume / hull_volume:.2f}× the meshes' convex hulls")
    assert capsule_volume < 2.0 * hull_volume  # tight enough to be useful (one capsule per link: ≈ 2×)


def convex_hull_volume(points: np.ndarray) -> float:
    from scipy.spatial import ConvexHull

    return float(ConvexHull(points).volume)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(min_value=3, max_value=60),
    st.floats(min_value=0.01, max_value=2.0),
    st.integers(min_value=0, max_value=2**32 - 1),
)
def test_fit_capsule_holds_any_point_set(count, scale, seed):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(count, 3)) * rng.uniform(0.01, 1.0, size=3) * scale + rng.normal(size=3)
    start, end, radius = arm_capsules.fit_capsule(points)
    distance = arm_clearance.distance_to_capsules(points, start[None], end[None])[:, 0]
    assert np.all(distance <= radius)


def test_joint_transforms_match_pinocchio(robot, arm):
    q = np.random.default_rng(1).uniform(-2.0 * np.pi, 2.0 * np.pi, (20, 6))
    rotations, translations = arm_capsules.joint_transforms(arm, q)
    for k in range(len(q)):
        pin.forwardKinematics(robot.model, robot.data, q[k])
        for j in range(robot.model.njoints):
            transform_joint_to_world = robot.mount.transform_base_to_world @ robot.data.oMi[j].homogeneous
            np.testing.assert_allclose(rotations[k, j], transform_joint_to_world[:3, :3], atol=1e-12)
            np.testing.assert_allclose(translations[k, j], transform_joint_to_world[:3, 3], atol=1e-12)


def test_camera_positions_match_pinocchio(robot):
    """joint_chain's batched FK of the camera frame (the moves' camera paths) equals UR10.camera_pose."""
    from planner.cell.joint_chain import camera_positions_in_world, joint_chain

    q = np.random.default_rng(2).uniform(-2.0 * np.pi, 2.0 * np.pi, (30, 6))
    positions = camera_positions_in_world(joint_chain(robot), q)
    expected = np.array([robot.camera_pose(qk)[:3, 3] for qk in q])
    np.testing.assert_allclose(positions, expected, atol=1e-12)
    np.testing.assert_allclose(camera_positions_in_world(joint_chain(robot), q[0]), expected[:1], atol=1e-12)


# -- sampling -------------------------------------------------------------------------------
@pytest.mark.parametrize("step_m", [0.01, 0.03])
def test_no_link_point_moves_more_than_a_step_between_samples(base_frame, arm, step_m):
    """Checked with the capsules' end points: between consecutive samples of each capsule, and
    along the arc in between (16 sub-steps: the path length, not only the chord)."""
    kinematics = base_frame.kinematics
    views = np.flatnonzero(kinematics.reachable)
    rng = np.random.default_rng(2)
    largest = 0.0
    for _ in range(12):
        a, b = rng.choice(views, 2, replace=False)
        q_from = kinematics.joints[a]
        delta = M.move_delta(q_from, kinematics.joints[b])
        plan = S.sample_plan(arm, delta, step_m)
        fine = np.linspace(0.0, 1.0, 16 * (len(plan.fractions) - 1) + 1)
        starts, ends = arm_capsules.capsule_segments(arm, q_from + fine[:, None] * delta)
        for c in range(arm.capsules.n_capsules):
            indices = 16 * plan.capsule_samples(c)  # the capsule's samples on the fine grid
            for points in (starts[:, c], ends[:, c]):
                steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
                arcs = np.add.reduceat(steps, indices[:-1]) if len(indices) > 1 else np.zeros(0)
                largest = max(largest, float(arcs.max(initial=0.0)))
                assert np.all(arcs <= step_m * (1.0 + 1e-9)), (a, b, arm.capsules.links[c], arcs.max())
    assert largest > 0.3 * step_m  # the bound is not absurdly loose


def test_sample_fractions_cover_the_move(arm):
    delta = np.array([0.5, -0.2, 0.3, 0.0, 0.1, 1.0])
    plan = S.sample_plan(arm, delta, 0.01)
    assert plan.fractions[0] == 0.0 and plan.fractions[-1] == 1.0
    for c in range(arm.capsules.n_capsules):
        indices = plan.capsule_samples(c)
        assert indices[0] == 0 and indices[-1] == len(plan.fractions) - 1
    base = arm.capsules.links.index("base_link")
    assert plan.speeds[base] == 0.0 and len(plan.capsule_samples(base)) == 2  # the fixed base: its ends only
    with pytest.raises(ValueError, match="step_m"):
        S.sample_plan(arm, delta, 0.0)


# -- walls ----------------------------------------------------------------------------------
def test_a_wall_across_the_move_collides_and_moved_away_it_does_not(base_frame, robot, arm):
    kinematics = base_frame.kinematics
    q_from, q_to = kinematics.joints[WALL_START], kinematics.joints[WALL_GOAL]
    half = 0.15
    centres, centre, normal = wall_across(base_frame, arm, WALL_START, WALL_GOAL, half)
    obstacles = arm_clearance.obstacles_from_centres(centres, base_frame.grid.voxel_size)
    # The flange (a point of the ee_link) crosses the wall's plane inside the plate: the links must cross.
    path = ee_path(arm, q_from, q_to)
    side = (path - centre) @ normal
    assert side[0] < -0.1 and side[-1] > 0.1
    crossing = path[np.flatnonzero(np.diff(np.sign(side)))[0]]
    u, v = arm_capsules.perpendicular_basis(normal)
    assert abs((crossing - centre) @ u) < half - 0.05 and abs((crossing - centre) @ v) < half - 0.05
    # Neither end is blocked: the sweep is.
    for q in (q_from, q_to):
        assert not S.sweep_collides(robot, q, q, obstacles).collides
    result = S.sweep_collides(robot, q_from, q_to, obstacles)
    assert result.collides and result.move == 0 and result.link is not None
    assert result.fraction is not None and 0.0 < result.fraction < 1.0
    assert result.min_clearance < S.DEFAULT_MARGIN
    # Its time is where the timed move is at that fraction of the straight joint path.
    trajectory = M.time_path(np.stack([q_from, q_to]))
    delta = M.move_delta(q_from, q_to)
    assert result.time_s is not None
    np.testing.assert_allclose(trajectory.sample(result.time_s), q_from + result.fraction * delta, atol=1e-9)
    # Moved away, down towards the target (still 0.36 m from it, inside the dome): free.
    offset = 0.45 * (base_frame.dome.target_in_world - centre)
    moved = arm_clearance.obstacles_from_centres(centres + offset, base_frame.grid.voxel_size)
    free = S.sweep_collides(robot, q_from, q_to, moved)
    assert not free.collides and free.time_s is None and free.link is None


#: Neighbouring demo views and their verdict against a quarter of the clutter: free 3.5 cm away, a
#: contact mid-move, free 2.2 cm away (just beyond the margin), a shallow contact at the start.
EXACT_MOVES = ((1, 6, False), (6, 15, True), (39, 43, False), (28, 39, True))


@pytest.mark.parametrize(("start", "goal", "collides"), EXACT_MOVES)
def test_the_sweep_is_exact_against_brute_force(base_frame, robot, arm, clutter, start, goal, collides):
    """Same verdict, first contact, link and minimum clearance as exhaustive distances at the same samples."""
    kinematics = base_frame.kinematics
    obstacles = arm_clearance.obstacles_from_centres(clutter[::4])
    q_from = kinematics.joints[start]
    delta = M.move_delta(q_from, kinematics.joints[goal])
    result = S.sweep_collides(robot, q_from, kinematics.joints[goal], obstacles, stop_at_collision=False)
    per_sample, per_capsule = brute_clearances(arm, q_from, delta, obstacles, S.DEFAULT_STEP)
    reference = float(per_sample.min())
    assert result.collides == collides == (reference < S.DEFAULT_MARGIN)
    assert reference < S.CLEARANCE_HORIZON
    assert result.min_clearance == pytest.approx(reference, abs=1e-9)
    if collides:
        first = int(np.flatnonzero(per_sample < S.DEFAULT_MARGIN)[0])
        assert result.fraction == S.sample_plan(arm, delta, S.DEFAULT_STEP).fractions[first]
        assert result.link == arm.capsules.links[int(np.argmin(per_capsule[first]))]
        stopped = S.sweep_collides(robot, q_from, kinematics.joints[goal], obstacles)  # stop_at_collision
        assert (stopped.fraction, stopped.link) == (result.fraction, result.link)
        assert stopped.min_clearance >= result.min_clearance and stopped.n_samples <= result.n_samples


def test_capsules_are_conservative_against_coal_meshes(base_frame, robot, arm):
    """Wherever coal finds a link mesh within the margin of a voxel cube, the capsules collide too."""
    kinematics = base_frame.kinematics
    q_from, q_to = kinematics.joints[WALL_START], kinematics.joints[WALL_GOAL]
    centres, _, _ = wall_across(base_frame, arm, WALL_START, WALL_GOAL, 0.08)
    size = base_frame.grid.voxel_size
    obstacles = arm_clearance.obstacles_from_centres(centres, size)
    request = coal.CollisionRequest()
    request.security_margin = S.DEFAULT_MARGIN
    transform_world_to_base = np.linalg.inv(robot.mount.transform_base_to_world)
    boxes = [
        coal.Transform3s(np.eye(3), transform_world_to_base[:3, :3] @ c + transform_world_to_base[:3, 3])
        for c in centres
    ]
    cube = coal.Box(size, size, size)  # world axes are base_link axes up to signs: the cube is the same
    geometry_data = pin.GeometryData(robot.collision_model)
    links = [i for i, g in enumerate(robot.collision_model.geometryObjects) if g.name != "table"]
    coal_hits, both = 0, 0
    for s in np.linspace(0.0, 1.0, 41):
        q = q_from + s * M.move_delta(q_from, q_to)
        pin.updateGeometryPlacements(robot.model, robot.data, robot.collision_model, geometry_data, q)
        hit = False
        for i in links:
            placement = coal.Transform3s(geometry_data.oMg[i])
            geometry = robot.collision_model.geometryObjects[i].geometry
            for box in boxes:
                result = coal.CollisionResult()
                if coal.collide(geometry, placement, cube, box, request, result):
                    hit = True
                    break
            if hit:
                break
        ours = S.sweep_collides(robot, q, q, obstacles).collides
        coal_hits += hit
        both += hit and ours
        assert ours or not hit, f"coal: mesh within the margin at s = {s}, capsules clear"
    assert coal_hits > 0 and both == coal_hits


def test_a_path_through_the_wall_reports_its_move(base_frame, robot, arm):
    """trajectory_collides: the second move of a three-view path crosses the wall."""
    kinematics = base_frame.kinematics
    centres, _, _ = wall_across(base_frame, arm, WALL_START, WALL_GOAL, 0.15)
    obstacles = arm_clearance.obstacles_from_centres(centres)
    before = next(
        v
        for v in S.detour_order(kinematics, WALL_START, WALL_GOAL)[::-1]
        if not S.sweep_collides(robot, kinematics.joints[v], kinematics.joints[WALL_START], obstacles).collides
    )
    trajectory = M.time_path(kinematics.joints[[before, WALL_START, WALL_GOAL]], dwell_s=0.5)
    result = S.trajectory_collides(robot, trajectory, obstacles)
    assert result.collides and result.move == 1 and result.time_s is not None
    assert trajectory.departures[1] < result.time_s < trajectory.times[2]


# -- detours --------------------------------------------------------------------------------
def test_detour_through_a_third_view_avoids_the_wall(base_frame, robot, arm):
    kinematics = base_frame.kinematics
    centres, _, _ = wall_across(base_frame, arm, WALL_START, WALL_GOAL, 0.10)
    obstacles = arm_clearance.obstacles_from_centres(centres)
    assert S.sweep_collides(robot, kinematics.joints[WALL_START], kinematics.joints[WALL_GOAL], obstacles).collides
    found = S.detour(robot, WALL_START, WALL_GOAL, kinematics, obstacles)
    assert found is not None and found.via is not None
    assert found.views == (WALL_START, found.via, WALL_GOAL)
    # The path returned is free (checked again in full), through the via's configuration.
    check = S.trajectory_collides(robot, found.trajectory, obstacles, stop_at_collision=False)
    assert not check.collides and not found.sweep.collides
    for k, view in enumerate(found.views):
        np.testing.assert_allclose(
            robot.camera_pose(found.trajectory.positions[k]), robot.camera_pose(kinematics.joints[view]), atol=1e-9
        )
    distances = kinematics.joint_distances
    expected = distances[WALL_START, found.via] + distances[found.via, WALL_GOAL] - distances[WALL_START, WALL_GOAL]
    assert found.extra_distance == pytest.approx(expected)
    # It is the first free one in the order of extra joint distance.
    order = list(S.detour_order(kinematics, WALL_START, WALL_GOAL))
    extra = [distances[WALL_START, v] + distances[v, WALL_GOAL] for v in order]
    assert extra == sorted(extra)
    for view in order[: order.index(found.via)]:
        path = M.time_path(kinematics.joints[[WALL_START, view, WALL_GOAL]])
        assert S.trajectory_collides(robot, path, obstacles).collides, view


def test_detour_is_the_direct_move_when_free_and_none_when_boxed_in(base_frame, robot, arm):
    kinematics = base_frame.kinematics
    empty = arm_clearance.obstacles_from_centres(np.zeros((0, 3)))
    direct = S.detour(robot, WALL_START, WALL_GOAL, kinematics, empty)
    assert direct is not None and direct.views == (WALL_START, WALL_GOAL) and direct.via is None
    assert direct.extra_distance == 0.0 and direct.sweep.min_clearance == math.inf
    # Voxels on the flange at the start view: every path collides at once.
    starts, ends = arm_capsules.capsule_segments(arm, kinematics.joints[WALL_START][None])
    c = arm.capsules.links.index(EE_LINK)
    boxed = arm_clearance.obstacles_from_centres(0.5 * (starts[0, c] + ends[0, c])[None])
    assert S.detour(robot, WALL_START, WALL_GOAL, kinematics, boxed) is None
    with pytest.raises(ValueError, match="goal_view"):
        unreachable = int(np.flatnonzero(~kinematics.reachable)[0])
        S.detour(robot, WALL_START, unreachable, kinematics, empty)


def test_a_paths_witness_makes_it_collide_again_only_while_the_obstacles_hold_it(base_frame, robot, arm):
    """A colliding sweep names an obstacle within the margin (its witness); a detour remembering
    the witnesses gives what a fresh one does, frame after frame: the wall still there (the paths
    it blocked blocked again without a sweep), then gone (swept again, free)."""
    kinematics = base_frame.kinematics
    centres, _, _ = wall_across(base_frame, arm, WALL_START, WALL_GOAL, 0.10)
    obstacles = arm_clearance.obstacles_from_centres(centres)
    hit = S.sweep_collides(robot, kinematics.joints[WALL_START], kinematics.joints[WALL_GOAL], obstacles)
    assert hit.collides and hit.witness is not None
    centre, radius = hit.witness
    assert radius == obstacles.radius and (centres == centre).all(axis=1).any()
    # within the margin of the arm somewhere along the move: alone it blocks the move too
    alone = arm_clearance.obstacles_from_centres(centre[None])
    assert S.sweep_collides(robot, kinematics.joints[WALL_START], kinematics.joints[WALL_GOAL], alone).collides
    others = arm_clearance.obstacles_from_centres(centres[(centres != centre).any(axis=1)])
    assert S.holds_witness(S.balls_of(obstacles), [hit.witness])
    assert not S.holds_witness(S.balls_of(others), [hit.witness])
    memo: dict = {}
    empty = arm_clearance.obstacles_from_centres(np.zeros((0, 3)))
    for frame_obstacles in (obstacles, obstacles, empty, obstacles):
        fresh = S.detour(robot, WALL_START, WALL_GOAL, kinematics, frame_obstacles)
        remembered = S.detour(robot, WALL_START, WALL_GOAL, kinematics, frame_obstacles, witnesses=memo)
        assert fresh is not None and remembered is not None and remembered.views == fresh.views
    assert memo  # the blocked paths' witnesses were kept


# -- obstacles ------------------------------------------------------------------------------
def test_obstacles_at_the_target_are_ignored(scene, base_frame, robot):
    target = scene.target_in_world
    grid = base_frame.grid
    # A block of voxels around the target (the target box and a hand holding it) plus the frame's own.
    block = grid.voxel_centres(
        seen_voxel_indices(grid, target + np.random.default_rng(4).uniform(-0.2, 0.2, (20000, 3)))
    )
    seen = np.concatenate([block, cone_seen_centres(scene, base_frame)])
    obstacles = arm_clearance.occupied_obstacles(seen, target, grid.voxel_size)
    kept = np.linalg.norm(seen - target, axis=1) > scene.projection.target_clearance
    np.testing.assert_array_equal(np.sort(obstacles.centres_in_world, axis=0), np.sort(seen[kept], axis=0))
    assert obstacles.radius == pytest.approx(0.5 * math.sqrt(3.0) * grid.voxel_size)
    # Only voxels within the clearance: nothing left, every move free.
    near = seen[~kept]
    assert len(near) > 500
    none = arm_clearance.occupied_obstacles(near, target, grid.voxel_size)
    assert none.n_obstacles == 0 and none.tree is None
    kinematics = base_frame.kinematics
    result = S.sweep_collides(robot, kinematics.joints[WALL_START], kinematics.joints[WALL_GOAL], none)
    assert not result.collides and result.min_clearance == math.inf
    # A wider clearance drops more.
    wider = arm_clearance.occupied_obstacles(seen, target, grid.voxel_size, target_clearance=0.15)
    assert wider.n_obstacles < obstacles.n_obstacles


def test_the_arm_itself_is_no_obstacle(base_frame, robot, arm):
    """Voxels on the arm at its current configuration (seen by the sensors) are dropped, others kept."""
    kinematics = base_frame.kinematics
    q = kinematics.joints[WALL_START]
    starts, ends = arm_capsules.capsule_segments(arm, q[None])
    on_arm = np.concatenate(
        [a + np.linspace(0.0, 1.0, 5)[:, None] * (b - a) for a, b in zip(starts[0], ends[0], strict=True)]
    )
    elsewhere = base_frame.dome.target_in_world + np.array([[0.3, 0.0, 0.2], [-0.3, 0.1, 0.3]])
    seen = np.concatenate([on_arm, elsewhere])
    target = base_frame.dome.target_in_world
    assert arm_clearance.occupied_obstacles(seen, target).n_obstacles == len(seen)
    filtered = arm_clearance.occupied_obstacles(seen, target, robot=robot, q_current=q)
    np.testing.assert_allclose(filtered.centres_in_world, elsewhere)
    assert not S.sweep_collides(robot, q, kinematics.joints[WALL_GOAL], filtered).collides
    assert (
        S.sweep_collides(robot, q, kinematics.joints[WALL_GOAL], arm_clearance.obstacles_from_centres(seen)).fraction
        == 0.0
    )


def test_the_camera_body_is_in_its_capsule_at_any_configuration(robot, arm):
    """The camera body's capsule (on the wrist, through the mount's camera placement) holds the
    box `planner.io.synth.kinect_simulator` renders, wherever the arm is (its corners by pinocchio FK: a capsule is
    convex)."""
    from planner.cell.robot import CAMERA_BODY_MAX_IN_CAMERA, CAMERA_BODY_MIN_IN_CAMERA

    c = arm.capsules.links.index(arm_capsules.CAMERA_BODY_LINK)
    low, high = np.array(CAMERA_BODY_MIN_IN_CAMERA), np.array(CAMERA_BODY_MAX_IN_CAMERA)
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])])
    rng = np.random.default_rng(3)
    for q in rng.uniform(-math.pi, math.pi, (20, 6)):
        pose = robot.camera_pose(q)
        corners_in_world = corners @ pose[:3, :3].T + pose[:3, 3]
        starts, ends = arm_capsules.capsule_segments(arm, q[None])
        distance = arm_clearance.distance_to_capsules(corners_in_world, starts[0, c : c + 1], ends[0, c : c + 1])[:, 0]
        assert np.all(distance <= arm.capsules.radius[c] + 1e-9)
    assert arm.capsules.radius[c] < 0.07  # tight: the box's half-diagonal across its section is 5.4 cm


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 0.1))
def test_near_arm_is_the_distance_to_every_capsule(robot, arm, seed, padding):
    """The self-filter's per-capsule box prefilter drops nothing the plain distances keep."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-math.pi, math.pi, 6)
    starts, ends = arm_capsules.capsule_segments(arm, q[None])
    on_or_near = starts[0, rng.integers(0, arm.capsules.n_capsules, 300)] + rng.normal(0.0, 0.1, (300, 3))
    points = np.concatenate([on_or_near, rng.uniform(-1.5, 1.5, (300, 3))])
    expected = np.any(
        arm_clearance.distance_to_capsules(points, starts[0], ends[0]) <= np.asarray(arm.capsules.radius) + padding,
        axis=1,
    )
    np.testing.assert_array_equal(arm_clearance.near_arm(points, robot, q, padding), expected)
    assert arm_clearance.near_arm(np.zeros((0, 3)), robot, q).shape == (0,)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 0.08), st.floats(0.001, 0.06))
def test_near_motion_holds_every_point_near_the_arm_between_two_frames(robot, arm, seed, padding, step):
    """The crop before a frame's motion is checked keeps every point within ``padding`` of the arm
    anywhere on the joint-space path between the two configurations (up to 0.06 rad a joint)."""
    rng = np.random.default_rng(seed)
    q_before = rng.uniform(-math.pi, math.pi, 6)
    q_now = q_before + rng.uniform(-step, step, 6)
    on_path = q_before + np.linspace(0.0, 1.0, 9)[:, None] * (q_now - q_before)
    starts, ends = arm_capsules.capsule_segments(arm, on_path)  # (9, C, 3)
    picks = rng.integers(0, arm.capsules.n_capsules, 400)
    at = rng.integers(0, len(on_path), 400)
    points = starts[at, picks] + rng.uniform(0, 1, (400, 1)) * (ends[at, picks] - starts[at, picks])
    points += rng.normal(0.0, 0.08, (400, 3))
    near_path = np.zeros(len(points), dtype=bool)
    for s_, e_ in zip(starts, ends, strict=True):
        near_path |= np.any(
            arm_clearance.distance_to_capsules(points, s_, e_) <= np.asarray(arm.capsules.radius) + padding, axis=1
        )
    assert near_path.any()
    kept = arm_clearance.near_motion(points, robot, q_before, q_now, padding)
    assert np.all(kept[near_path])


def test_several_obstacle_sets_are_one_check_at_their_own_sizes(base_frame, robot, arm):
    """A wall in the second of two sets collides as it does alone; balls keep their own radius."""
    wall, _, _ = wall_across(base_frame, arm, WALL_START, WALL_GOAL, 0.15)
    joints = base_frame.kinematics.joints
    path = M.time_path(joints[[WALL_START, WALL_GOAL]])
    empty = arm_clearance.obstacles_from_centres(np.zeros((0, 3)))
    alone = S.trajectory_collides(robot, path, arm_clearance.obstacles_from_centres(wall, 0.02))
    both = S.trajectory_collides(robot, path, (empty, arm_clearance.obstacles_from_centres(wall, 0.02)))
    assert alone.collides and both == alone
    assert S.trajectory_collides(robot, path, ()).collides is False
    # Far from the path, a set of coarse voxels is free where it is free alone.
    far = arm_clearance.obstacles_from_centres(base_frame.dome.target_in_world + np.array([[2.0, 2.0, 2.0]]), 0.02)
    assert not S.trajectory_collides(robot, path, (far, empty)).collides


# -- properties -----------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(
    st.integers(min_value=0, max_value=2**32 - 1),
    st.floats(min_value=0.0, max_value=1.0),
)
def test_a_free_move_stays_free_when_obstacles_are_removed(base_frame, robot, clutter, seed, keep):
    kinematics = base_frame.kinematics
    rng = np.random.default_rng(seed)
    a, b = rng.choice(np.flatnonzero(kinematics.reachable), 2, replace=False)
    offset = rng.uniform(-0.3, 0.3, 3)  # a different clutter each time
    full = arm_clearance.obstacles_from_centres(clutter + offset)
    subset = arm_clearance.obstacles_from_centres((clutter + offset)[rng.random(len(clutter)) < keep])
    q_from, q_to = kinematics.joints[a], kinematics.joints[b]
    with_all = S.sweep_collides(robot, q_from, q_to, full, stop_at_collision=False)
    with_fewer = S.sweep_collides(robot, q_from, q_to, subset, stop_at_collision=False)
    if not with_all.collides:
        assert not with_fewer.collides
    if with_fewer.collides:
        assert with_all.collides
        assert with_all.fraction is not None and with_fewer.fraction is not None
        assert with_all.fraction <= with_fewer.fraction
    assert with_fewer.min_clearance >= with_all.min_clearance


# -- inputs and speed -----------------------------------------------------------------------
def test_bad_inputs_are_rejected(base_frame, robot):
    q = base_frame.kinematics.joints[WALL_START]
    empty = arm_clearance.obstacles_from_centres(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="margin"):
        S.sweep_collides(robot, q, q, empty, margin=-0.01)
    with pytest.raises(ValueError, match="step_m"):
        S.sweep_collides(robot, q, q, empty, step_m=0.0)
    with pytest.raises(ValueError, match="centres_in_world"):
        arm_clearance.obstacles_from_centres([[0.0, np.nan, 0.0]])
    with pytest.raises(ValueError, match="fit_capsule"):
        arm_capsules.fit_capsule(np.zeros((0, 3)))


def test_benchmark(capsys):
    """Prints the speed (no timed assert): one move against ≈ 5k voxels of clutter."""
    numbers = _bench_sweep().benchmark(repeats=3, n_obstacles=5000, n_moves=12)
    with capsys.disabled():
        print("\nswept-volume benchmark: " + ", ".join(f"{k} {v:.2f}" for k, v in numbers.items()))
    assert numbers["obstacles"] > 4000 and numbers["random_moves"] == 12
