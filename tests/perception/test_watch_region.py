"""The watch region (planner.perception.watch_region) against plain back-projection, and the moving fronts
(planner.tracking.predict.fronts) on synthetic surfaces: a slab moving at constant velocity, a still one with
the labelling's jitter, and an occluder seen coming before it enters the dome."""

from __future__ import annotations

from math import radians

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.base.errors import InputError
from planner.cell.pinhole_camera import back_project
from planner.core.dome import build_dome
from planner.core.occluder_projection import ProjectionSettings, count_occluders, projection_origin
from planner.perception.watch_region import WatchRegion
from planner.tracking.arm_stepper import Occupancy
from planner.tracking.predict.fronts import FrontPredictor, FrontSettings, lattice_keys, moving_fronts

TARGET = np.array([0.1, -0.2, 0.03])
DOME = build_dome(TARGET, (0.0, 0.0, 1.0), 0.7, radians(45), 2)
PROJECTION = ProjectionSettings()
TABLE_CENTRE = np.zeros(3)  # the table top z = 0
RATE = 30.0
EDGE = 0.02  # the watch region's lattice


# --- watch region ------------------------------------------------------------------------------


def test_the_watch_region_keeps_what_back_projection_puts_in_it(scene):
    """Every sensor's depth image of the demo scene, rendered from its cloud: the region's points
    are exactly the back-projected pixels (every stride-th) inside the ball, above the floor and
    outside the target's clearance."""
    from planner.perception.live_planner import LivePlanner, sensor_frame_of

    live = LivePlanner(scene)
    depths = live.depths_of(sensor_frame_of(scene))
    region = WatchRegion.build(live.cell.dome, scene.projection, scene.sensors, scene.mount.table_centre, stride=2)
    expected = []
    for sensor in scene.sensors:
        every = np.zeros((sensor.height, sensor.width))
        every[::2, ::2] = depths[sensor.name][::2, ::2]
        points = back_project(sensor, every)
        offset = points - region.centre
        inside = np.einsum("ij,ij->i", offset, offset) <= region.radius**2
        above = points[:, 2] >= 0.015
        clear = np.linalg.norm(points - region.target, axis=1) > region.clearance
        expected.append(points[inside & above & clear])
    expected = np.concatenate(expected)
    got = region.points(depths)
    assert len(got) == len(expected) > 100
    assert np.allclose(np.sort(got, axis=0), np.sort(expected, axis=0), atol=1e-5)
    voxels = region.voxels(depths)
    assert len(np.unique(lattice_keys(voxels - region.centre, EDGE))) == len(voxels)  # each once
    # the voxels are those the points fall into (an edge-long cube about each centre)
    cells = np.unique(np.floor((got - region.centre) / EDGE).astype(np.int64), axis=0)
    assert np.array_equal(cells, np.unique(np.round((voxels - region.centre) / EDGE - 0.5).astype(np.int64), axis=0))


def test_the_watch_region_refuses_bad_input(scene):
    with pytest.raises(InputError, match="margin"):
        WatchRegion.build(DOME, PROJECTION, scene.sensors, TABLE_CENTRE, margin=-0.1)
    with pytest.raises(InputError, match="stride"):
        WatchRegion.build(DOME, PROJECTION, scene.sensors, TABLE_CENTRE, stride=0)
    region = WatchRegion.build(DOME, PROJECTION, scene.sensors, TABLE_CENTRE)
    with pytest.raises(InputError, match="no such sensor"):
        region.points({"kinect_9": np.zeros((424, 512), dtype=np.float32)})


# --- fronts ------------------------------------------------------------------------------------


def slab(centre, size=(6, 10, 10)) -> np.ndarray:
    """(M, 3) centres of a box of ``size`` 2 cm voxels around ``centre`` (m), on the lattice."""
    axes = [(np.arange(n) - (n - 1) / 2) * EDGE for n in size]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return snap(np.asarray(centre, dtype=np.float64) + grid)


def snap(points: np.ndarray) -> np.ndarray:
    """Points (M, 3) moved to the centres of their 2 cm voxels, each once."""
    cells = np.unique(np.floor(points / EDGE).astype(np.int64), axis=0)
    return (cells + 0.5) * EDGE


def test_a_slab_moving_along_its_normal_has_fronts_at_its_speed():
    velocity = np.array([0.5, 0.0, 0.0])  # m/s along the slab's normal (its 12 cm thickness)
    lag = FrontSettings().lag
    dt = lag / RATE  # 0.2 s: a 10 cm shift, less than the thickness
    before = slab((0.0, 0.0, 0.5))
    now = snap(before + velocity * dt)
    fronts = moving_fronts(now, before, dt, FrontSettings())
    assert len(fronts.positions) > 0
    speeds = np.linalg.norm(fronts.velocities, axis=1)
    # the nearest-point flow: never faster than the surface, the leading layer at its speed
    assert speeds.max() == pytest.approx(0.5, abs=EDGE / dt)
    assert np.all(speeds <= 0.5 + EDGE / dt)
    directions = fronts.velocities / speeds[:, None]
    assert np.all(directions @ velocity / 0.5 > 0.9)
    assert np.all(fronts.positions[:, 0] >= before[:, 0].max() - 1e-9)  # only ahead of where it was


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_a_still_surface_with_one_voxel_jitter_has_no_fronts(seed):
    rng = np.random.default_rng(seed)
    surface = slab((0.3, -0.2, 0.4), size=(1, 15, 15))
    jitter = rng.integers(-1, 2, size=surface.shape) * EDGE * (rng.random((len(surface), 1)) < 0.3)
    fronts = moving_fronts(snap(surface + jitter), surface, 0.2, FrontSettings())
    assert len(fronts.positions) == 0
    assert len(moving_fronts(surface, surface, 0.2, FrontSettings()).positions) == 0


def test_an_occluder_is_seen_coming_before_it_enters_the_dome():
    """A hand-sized block outside the dome moving in at 1 m/s: while it occludes nothing, the
    fronts predict views it then occludes (the predicted views are among those it occludes at that
    horizon or their neighbours)."""
    origin = projection_origin(DOME, PROJECTION)
    inward = -np.array([0.3, 0.0, 0.95]) / np.linalg.norm([0.3, 0.0, 0.95])
    start = origin - inward * 1.05  # 0.35 m outside the dome's sphere
    velocity = 1.0 * inward
    block = slab(start, size=(8, 8, 8))
    predictor = FrontPredictor(DOME, PROJECTION, FrontSettings(min_voxels=1))
    lag = predictor.settings.lag
    for k in range(lag + 1):
        predictor.observe(k / RATE, snap(block + velocity * k / RATE))
    now = lag / RATE
    assert count_occluders(DOME, block + velocity * now, PROJECTION).sum() == 0, "outside the dome now"
    tau = predictor.settings.horizon_s
    predicted = predictor.predict(np.array([tau]))[0]
    actual = count_occluders(DOME, block + velocity * (now + tau), PROJECTION) >= 1
    assert actual.any() and predicted.any()
    near = actual.copy()
    for v in np.flatnonzero(actual):
        near[list(DOME.neighbours[v])] = True
    assert not np.any(predicted & ~near), f"far-off views predicted: {np.flatnonzero(predicted & ~near) + 1}"
    assert (predicted & actual).any()


def test_lattice_keys_name_voxels():
    points = np.array([[0.001, 0.0, 0.0], [0.019, 0.0, 0.0], [0.021, 0.0, 0.0], [-0.001, 0.0, 0.0]])
    keys = lattice_keys(points, EDGE)
    assert keys[0] == keys[1] and len(set(keys.tolist())) == 3


def test_front_settings_and_the_occupancy_refuse_bad_values():
    with pytest.raises(ValueError, match="lag"):
        FrontSettings(lag=0)
    with pytest.raises(ValueError, match="min_voxels"):
        FrontSettings(min_voxels=0)
    with pytest.raises(ValueError, match="horizon_s"):
        FrontSettings(horizon_s=float("nan"))
    predictor = FrontPredictor(DOME, PROJECTION)
    predictor.observe(1.0, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="later"):
        predictor.observe(1.0, np.zeros((0, 3)))
    cone = (np.zeros((2, 3)), np.ones((1, 3)))
    occupancy = Occupancy(cone, (np.zeros((0, 3)), np.zeros((0, 3))))
    assert len(occupancy) == 2 and occupancy[1] is cone[1]
    with pytest.raises(ValueError, match="watch frames"):
        Occupancy(cone, (np.zeros((0, 3)),))
    with pytest.raises(ValueError, match="beyond frames"):
        Occupancy(cone, None, (np.zeros((0, 3)),))


# --- the arm's self-filter and the space beyond the cone ---------------------------------------


def test_the_parked_arm_the_sensors_see_is_filtered_out_of_the_watch_region(built_datasets):
    """A built frame notes the parked arm's joints (`planner.io.synth.parked_robot.parked_joints`); the frame's
    watch region loses the voxels on that arm's capsules (its camera body, 0.8 m over the target,
    is in the region) and keeps everything else."""
    from planner.cell.arm_clearance import near_arm
    from planner.cell.view_kinematics import robot_for
    from planner.io.synth.parked_robot import parked_joints
    from planner.perception.live_planner import planner_for, sequence_sensor_frame

    sequence = built_datasets.load_sequence("dynamic")
    cell = sequence.frame(0)
    frame = sequence_sensor_frame(sequence, 30)
    assert frame.arm_joints is not None
    np.testing.assert_allclose(frame.arm_joints, parked_joints(cell.mount, cell.target_in_world, 0.8), atol=1e-9)
    planner = planner_for(cell)
    raw = planner.cell.watch.voxels(planner.depths_of(frame))
    read = planner.occupancy(frame)
    robot = robot_for(cell.mount)
    on_arm = near_arm(raw, robot, frame.arm_joints, 0.03 + 0.5 * np.sqrt(3.0) * EDGE)  # + half a voxel's diagonal
    camera = robot.camera_pose(frame.arm_joints)[:3, 3]
    assert np.count_nonzero(np.linalg.norm(raw - camera, axis=1) < 0.08) >= 10  # the camera body, seen
    assert on_arm.sum() >= 50
    np.testing.assert_array_equal(read.watch, raw[~on_arm])
    assert not near_arm(read.watch, robot, frame.arm_joints, 0.03).any()
    # without the joints (a recording that has none), nothing is filtered
    from dataclasses import replace

    unfiltered = planner.occupancy(replace(frame, arm_joints=None))
    np.testing.assert_array_equal(unfiltered.watch, raw)


def test_the_space_beyond_the_cone_is_every_watch_voxel_not_wholly_in_it(built_datasets):
    """`Cell.beyond_cone` against brute force: a watch voxel is dropped iff each of its 8 children
    of the cone's voxel size has its centre in a cone voxel."""
    from planner.core.voxel_grid import subdivide_voxels
    from planner.perception.live_planner import planner_for

    cell = planner_for(built_datasets.load_sequence("dynamic").frame(0)).cell
    rng = np.random.default_rng(5)
    centre = cell.watch.centre
    lattice = np.floor((centre + rng.uniform(-1.0, 1.0, (4000, 3)) - centre) / EDGE)
    voxels = np.unique(centre + (lattice + 0.5) * EDGE, axis=0)
    cone = {tuple(i) for i in cell.cone.index.tolist()}
    children = subdivide_voxels(voxels, EDGE, 2).reshape(-1, 8, 3)
    indices, inside = cell.grid.voxel_indices(children.reshape(-1, 3))
    in_cone = np.array([ok and tuple(i) in cone for i, ok in zip(indices.tolist(), inside, strict=True)])
    expected = voxels[~in_cone.reshape(-1, 8).all(axis=1)]
    beyond = cell.beyond_cone(voxels)
    np.testing.assert_array_equal(beyond, expected)
    assert 0 < len(beyond) < len(voxels)  # some are inside the dome, some straddle or lie outside it


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 4), st.floats(0.005, 0.1), st.integers(0, 1000))
def test_subdivided_voxels_tile_their_parent(parts, size, seed):
    from planner.core.voxel_grid import subdivide_voxels

    centres = np.random.default_rng(seed).uniform(-1, 1, (5, 3))
    children = subdivide_voxels(centres, size, parts).reshape(5, parts**3, 3)
    np.testing.assert_allclose(children.mean(axis=1), centres, atol=1e-12)
    steps = (children - centres[:, None]) / (size / parts) + 0.5 * (parts - 1)  # integers 0 … parts − 1
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert steps.min() > -1e-9 and steps.max() < parts - 1 + 1e-9
    assert len(np.unique(np.round(children.reshape(-1, 3), 9), axis=0)) == 5 * parts**3
    with pytest.raises(ValueError, match="parts"):
        subdivide_voxels(centres, size, 0)


def test_a_malformed_arm_joints_note_is_named(tmp_path):
    from planner.perception.live_planner import arm_joints_of

    assert arm_joints_of({}, "x") is None
    np.testing.assert_array_equal(arm_joints_of({"arm_joints": [0, 1, 2, 3, 4, 5]}, "x"), np.arange(6.0))
    for bad in ([0, 1, 2], ["a"] * 6, [0, 1, 2, 3, 4, float("nan")]):
        with pytest.raises(InputError, match=r"scene\.json: field 'notes\.arm_joints'"):
            arm_joints_of({"arm_joints": bad}, "scene.json")


def test_the_sweep_region_holds_the_arm_at_every_view(base_frame, scene):
    """The ball the sweeps' obstacles beyond the cone come from holds every capsule of the arm at
    every reachable view with the slack to spare, and is larger than the watch region."""
    from planner.cell.arm_capsules import capsule_segments, swept_arm
    from planner.cell.view_kinematics import robot_for
    from planner.perception.live_planner import SWEEP_SLACK, Cell

    cell = Cell(scene)
    region = cell.sweep_region
    arm = swept_arm(robot_for(scene.mount))
    joints = cell.kinematics.joints[cell.kinematics.reachable]
    starts, ends = capsule_segments(arm, joints)
    for ends_of in (starts, ends):
        furthest = np.linalg.norm(ends_of - region.centre, axis=-1) + np.asarray(arm.capsules.radius)
        assert furthest.max() <= region.radius - SWEEP_SLACK + 1e-9
    assert region.radius > cell.watch.radius
    np.testing.assert_allclose(region.centre, cell.watch.centre)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 60))
def test_isolated_voxels_have_no_occupied_neighbour(seed, count):
    from planner.perception.watch_region import isolated_voxels

    rng = np.random.default_rng(seed)
    cells = np.unique(rng.integers(-4, 5, (count, 3)), axis=0)
    centres = np.array([0.3, -0.1, 0.5]) + (cells + 0.5) * EDGE
    occupied = {tuple(c) for c in cells.tolist()}
    expected = [
        not any(
            (x + dx, y + dy, z + dz) in occupied
            for dx in (-1, 0, 1)
            for dy in (-1, 0, 1)
            for dz in (-1, 0, 1)
            if (dx, dy, dz) != (0, 0, 0)
        )
        for x, y, z in cells.tolist()
    ]
    np.testing.assert_array_equal(isolated_voxels(centres, EDGE), expected)
    assert isolated_voxels(np.zeros((0, 3)), EDGE).shape == (0,)


@settings(max_examples=80, deadline=None)
@given(
    st.integers(0, 10_000),
    st.integers(0, 50),
    st.integers(0, 50),
    st.booleans(),
    st.sampled_from([0.0, 0.5, 0.137]),
)
def test_fresh_voxels_are_those_no_voxel_before_had_nor_touched(seed, n_now, n_before, faces, corner):
    """On a lattice whose corner is anywhere, a half cell off zero too (its centres on
    floor(p / edge)'s cell boundaries: the mocap cell's)."""
    from planner.tracking.predict.fronts import fresh_voxels

    rng = np.random.default_rng(seed)
    offset = rng.integers(-40, 40, 3)  # anywhere on the lattice, negative cells too
    now = np.unique(rng.integers(-5, 6, (n_now, 3)), axis=0) + offset
    before = np.unique(rng.integers(-5, 6, (n_before, 3)), axis=0) + offset
    occupied = {tuple(c) for c in before.tolist()}
    steps = [(0, 0, 0)] + ([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)] if faces else [])
    expected = [not any((x + a, y + b, z + c) in occupied for a, b, c in steps) for x, y, z in now.tolist()]
    centres = lambda cells: (cells + 0.5 + corner) * EDGE  # noqa: E731 - voxel centres of the cells
    got = fresh_voxels(centres(now).reshape(-1, 3), centres(before).reshape(-1, 3), EDGE, faces)
    np.testing.assert_array_equal(got, np.array(expected, dtype=bool).reshape(-1))
