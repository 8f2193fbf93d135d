"""Benchmark of the live planner (planner.perception.live_planner, issue 9): four depth frames → next view, against
its peers on the same four frames at 1 cm, and how it grows.

* **ours**: `LivePlanner.decide` from four 512×424 depth images in memory (float metres, and the
  driver's uint16 millimetres): projective labels of the dome's cone → counts → eq. 15.
* **peers**, each with the ratio to ours: today's ray-cast path (`occluder_counts` with
  count_unseen on the fused clouds: a voxel map of the whole workcell by traversal, one ray per
  endpoint voxel), the fused cloud → counts without it, OctoMap through pyoctomap
  (insertPointCloud of each sensor's back-projected depth image with its origin, 1 cm), and
  Open3D's VoxelBlockGrid TSDF integration of the same four depth images (CPU).
* **agreement** of the projective counts with the fused-cloud path over every scene and frame of
  the built datasets (the per-view occluded/free flags at m0 = 3, and counts within ±1).
* **growth**: voxel size 2 / 1 / 0.5 cm; 1-8 sensors (the extra ones turned about the target's
  axis, the cloud rendered into them); dome subdivision 1-4.

Data: frame 30 of the built dynamic sequence (its depth PNGs), else the demo scene (its clouds
rendered into depth images). Prints medians (never asserts); ``--json`` for one JSON object.
"""

from __future__ import annotations

import functools
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

if not __package__:  # run as a script from a checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.base.checkout import load_benchmark  # noqa: E402
from planner.cell.pinhole_camera import back_project, z_buffer_depth  # noqa: E402
from planner.core.decision import dome_of
from planner.core.voxel_grid import VoxelGrid
from planner.perception.frame_preparation import prepare_frame  # noqa: E402
from planner.perception.live_planner import LivePlanner, SensorFrame, arm_joints_of, sensor_frame_of  # noqa: E402
from planner.perception.raycast_labeller import (
    occluder_counts,
    warm_up,  # noqa: E402
)

median_ms = load_benchmark("timing").median_ms
M0 = 3


def _scene():
    return load_benchmark("scenes").frame_30()


def _depths(scene) -> dict[str, np.ndarray]:
    frame = sensor_frame_of(scene)
    if frame.depths:
        return {name: np.asarray(d, dtype=np.float32) for name, d in frame.depths.items()}
    return {c.sensor: z_buffer_depth(scene.sensor(c.sensor), c.points_in_world) for c in scene.clouds if c.sensor}


def _octomap_ms(scene, depths, repeats: int) -> float:
    import pyoctomap

    clouds = [(s.transform_sensor_to_world[:3, 3].copy(), back_project(s, depths[s.name])) for s in scene.sensors]

    def insert():
        tree = pyoctomap.OcTree(scene.voxel_size)
        for origin, points in clouds:
            tree.insertPointCloud(np.ascontiguousarray(points), np.ascontiguousarray(origin), -1.0)

    return median_ms(insert, 1, warm_up=False)  # seconds per run: one is enough


def _open3d_tsdf_ms(scene, depths, repeats: int) -> float:
    import open3d as o3d

    device = o3d.core.Device("CPU:0")
    inputs = []
    for sensor in scene.sensors:
        depth = o3d.t.geometry.Image(np.round(depths[sensor.name] * 1000).astype(np.uint16))
        intrinsic = o3d.core.Tensor(sensor.intrinsic_matrix(), o3d.core.float64)
        extrinsic = o3d.core.Tensor(np.linalg.inv(sensor.transform_sensor_to_world), o3d.core.float64)
        inputs.append((depth, intrinsic, extrinsic))

    def integrate():
        grid = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight"),
            attr_dtypes=(o3d.core.float32, o3d.core.float32),
            attr_channels=((1), (1)),
            voxel_size=scene.voxel_size,
            block_resolution=16,
            block_count=40_000,
            device=device,
        )
        for depth, intrinsic, extrinsic in inputs:
            blocks = grid.compute_unique_block_coordinates(depth, intrinsic, extrinsic, 1000.0, 4.5)
            grid.integrate(blocks, depth, intrinsic, extrinsic, 1000.0, 4.5)

    return median_ms(integrate, max(1, repeats // 2))


def agreement(limit: int | None = None) -> tuple[float, float, int]:
    """(fraction of (frame, view) pairs with the same occluded/free flag, fraction with counts
    within ±1, pairs) of the projective path against the fused-cloud path on the built datasets."""
    from planner.io import dataset_paths, datasets
    from planner.perception.live_planner import planner_for

    scenes = [datasets.load_dataset_scene(n) for n in dataset_paths.list_scenes()]
    if "dynamic" in dataset_paths.list_sequences():
        sequence = datasets.load_sequence("dynamic")
        scenes += [sequence.frame(k) for k in range(sequence.n_frames)]
    scenes = scenes[:limit] if limit else scenes
    same = within = pairs = 0
    for scene in scenes:
        grid = VoxelGrid.from_bounds(scene.workcell_min, scene.workcell_max, scene.voxel_size)
        reference, _ = occluder_counts(scene, dome_of(scene), grid)
        counts = planner_for(scene).counts(sensor_frame_of(scene))
        same += int(((counts >= M0) == (reference >= M0)).sum())
        within += int((np.abs(counts - reference) <= 1).sum())
        pairs += len(counts)
    return same / max(pairs, 1), within / max(pairs, 1), pairs


def turned(sensor, target, angle: float, name: str):
    """The sensor turned by ``angle`` rad about the vertical axis through the target."""
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pose = sensor.transform_sensor_to_world.copy()
    pose[:3, :3] = rotation @ pose[:3, :3]
    pose[:3, 3] = target + rotation @ (pose[:3, 3] - target)
    return replace(sensor, name=name, transform_sensor_to_world=pose)


def run(repeats: int = 5, with_agreement: bool = True) -> list[tuple[str, float]]:
    warm_up()
    tag, scene = _scene()
    depths = _depths(scene)
    live = LivePlanner(scene)
    frame = SensorFrame(0.0, depths, arm_joints=arm_joints_of(scene.notes, scene.source))
    millimetres = SensorFrame(0.0, {k: np.round(v * 1000).astype(np.uint16) for k, v in depths.items()})
    start = int(np.flatnonzero(live.cell.kinematics.reachable)[0])
    out: list[tuple[str, float]] = []
    ours = median_ms(lambda: live.decide(frame, start), repeats * 4)
    out.append(
        (f"[{tag}] frame → next view: 4 depth images (float m) → cone labels → counts → eq. 15 (goal ≤ 10 ms)", ours)
    )
    out.append(
        (
            f"[{tag}] the same from uint16 mm images (the driver's)",
            median_ms(lambda: live.decide(millimetres, start), repeats * 4),
        )
    )
    out += predictive_rows(live, frame, repeats)
    out += tracker_rows(repeats)
    grid = live.cell.grid
    unseen = replace(scene, projection=replace(scene.projection, count_unseen=True))
    raycast = median_ms(lambda: occluder_counts(unseen, live.cell.dome, grid), repeats)
    out.append(
        (
            f"[{tag}] peer: today's ray-cast path, fused clouds → voxel map → counts ({raycast / ours:.1f}× ours)",
            raycast,
        )
    )
    seen_only = median_ms(lambda: occluder_counts(scene, live.cell.dome, grid), repeats)
    out.append(
        (f"[{tag}] peer: fused clouds → seen voxels → counts, no labelling ({seen_only / ours:.1f}× ours)", seen_only)
    )
    try:
        octomap = _octomap_ms(scene, depths, repeats)
        out.append((f"[{tag}] peer: OctoMap insertPointCloud × 4, 1 cm ({octomap / ours:.1f}× ours)", octomap))
    except ImportError:
        octomap = float("nan")
        out.append(("peer: OctoMap skipped (pyoctomap not installed: pip install '.[test]')", octomap))
    tsdf = _open3d_tsdf_ms(scene, depths, repeats)
    out.append((f"[{tag}] peer: Open3D VoxelBlockGrid TSDF integrate × 4, CPU ({tsdf / ours:.1f}× ours)", tsdf))
    build = median_ms(lambda: LivePlanner(scene), 1, warm_up=False)
    out.append(
        (
            f"[{tag}] the cell's part, once: cone + pixel lookups + IK ({live.cell.cone.n_voxels} voxels, "
            f"{live.cell.cone.volume_m3():.3f} m³)",
            build,
        )
    )

    # Growth.
    for size in (0.02, 0.01, 0.005):
        s = replace(scene, voxel_size=size)
        planner = LivePlanner(s)
        out.append(
            (
                f"growth: voxel {size * 100:g} cm ({planner.cell.cone.n_voxels} cone voxels), frame → view",
                median_ms(lambda planner=planner: planner.decide(frame, start), repeats * 2),
            )
        )
    fused = scene.fused_points()
    for n in (1, 2, 4, 8):
        sensors = list(scene.sensors[: min(n, 4)])
        sensors += [turned(sensors[k % 4], scene.target_in_world, np.pi / 4, f"extra_{k}") for k in range(n - 4)]
        s = replace(scene, sensors=tuple(sensors), clouds=())
        images = {x.name: depths.get(x.name, z_buffer_depth(x, fused)) for x in sensors}
        planner = LivePlanner(s)
        out.append(
            (
                f"growth: {n} sensor(s), frame → view",
                median_ms(
                    lambda planner=planner, images=images: planner.decide(SensorFrame(0.0, images), start), repeats * 2
                ),
            )
        )
    for level in (1, 2, 3, 4):
        s = replace(scene, dome=replace(scene.dome, subdivisions=level))
        planner = LivePlanner(s)
        view = int(np.flatnonzero(planner.cell.kinematics.reachable)[0])
        out.append(
            (
                f"growth: dome subdivision {level} ({planner.cell.dome.n_views} views), frame → view",
                median_ms(lambda planner=planner, view=view: planner.decide(frame, view), repeats * 2),
            )
        )
    if with_agreement:
        same, within, pairs = agreement()
        out.append(
            (
                f"agreement with the fused-cloud path over {pairs} (frame, view) pairs: occluded/free "
                f"identical, % (counts within ±1: {100 * within:.2f} %)",
                100 * same,
            )
        )
    return out


def predictive_rows(live: LivePlanner, frame: SensorFrame, repeats: int) -> list[tuple[str, float]]:
    """What the predictive policy adds to a frame (issue 11): the watch region's voxels read from
    the depth images (`planner.perception.watch_region`), and its predictor kept up to date and asked (the moving
    fronts, `planner.tracking.predict.fronts`; the cluster tracks of `planner.tracking.predict.cluster_tracks` too when
    `PolicySettings.tracks`), per frame over the built dynamic sequence's frames fed in order. The
    cone's SEEN centres, which every policy's sweep checks need, are shown apart; the decision
    itself is `dnbv track --benchmark`'s plan ms."""
    from planner.io import dataset_paths, datasets
    from planner.perception.live_planner import planner_for, sequence_sensor_frame
    from planner.tracking.policies import PolicySettings, prediction_times
    from planner.tracking.predict.cluster_tracks import OcclusionPredictor
    from planner.tracking.predict.fronts import FrontPredictor

    depths = live.depths_of(frame)
    counts_ms = median_ms(lambda: live.counts(frame), repeats * 4)
    seen_ms = median_ms(lambda: live._label_and_count(frame, seen=True, depths=depths), repeats * 4)
    watch_ms = median_ms(lambda: live.cell.watch.voxels(depths), repeats * 4)
    watched_ms = median_ms(lambda: live.watched(depths, frame), repeats * 4)
    beyond_ms = median_ms(lambda: live.obstacles_beyond_cone(depths, frame), repeats * 4)
    filtered = "" if frame.arm_joints is None else ", the arm's own left out"
    out = [
        ("predictive: the watch region's voxels from the four depth images", watch_ms),
        (f"predictive: the same{filtered}", watched_ms),
        ("all policies' sweep checks: the cone's SEEN centres, beyond the counts", max(seen_ms - counts_ms, 0.0)),
        (
            f"all policies' sweep checks: the sweep region's occupied voxels beyond the cone{filtered}, "
            "isolated ones dropped",
            beyond_ms,
        ),
    ]
    if "dynamic" not in dataset_paths.list_sequences():
        return out
    sequence = datasets.load_sequence("dynamic")
    planner = planner_for(sequence.frame(0))
    read = [planner.occupancy(sequence_sensor_frame(sequence, k)) for k in range(sequence.n_frames)]
    settings = PolicySettings()
    horizons = prediction_times(settings.horizon_s, settings.prediction_step_s)
    dome, projection = planner.cell.dome, planner.cell.scene.projection

    def feed() -> None:
        tracks = OcclusionPredictor(dome, projection, settings.m0)
        fronts = FrontPredictor(dome, projection, settings.fronts)
        for k, occupied in enumerate(read):
            if settings.tracks:
                tracks.observe(k / sequence.rate_hz, occupied.cone)
                tracks.predict(horizons)
            fronts.observe(k / sequence.rate_hz, occupied.watch)
            fronts.counts(horizons)

    per_frame = median_ms(feed, repeats) / len(read)
    what = "fronts + tracks" if settings.tracks else "fronts"
    out.append((f"predictive: its predictor ({what}) observe + predict, per frame ({len(read)} frames)", per_frame))
    if settings.hazard is not None:
        from planner.core.decision import occluded_views
        from planner.tracking.predict.hazard import hazard_features, neighbour_matrix

        fronts = FrontPredictor(dome, projection, settings.fronts)
        for k, occupied in enumerate(read[:31]):
            fronts.observe(k / sequence.rate_hz, occupied.watch)
        frame30 = planner.cell.frame(read[30].counts)
        occluded, neighbours = occluded_views(frame30, settings.m0), neighbour_matrix(dome)

        def features(views: np.ndarray) -> None:
            f = hazard_features(
                dome, projection, fronts.fronts, read[30].counts, occluded, read[30].watch, views, neighbours
            )
            settings.hazard.probabilities(f)

        for count in (1, settings.candidates + 1):
            views = np.flatnonzero(planner.cell.kinematics.reachable)[:count]
            out.append(
                (
                    f"predictive: the hazard of {count} view(s) (features + model), frame 30",
                    median_ms(lambda views=views: features(views), repeats * 4),
                )
            )
    return out


def figures(repeats: int = 5) -> dict:
    """The figures `dnbv bench --json` prints."""
    warm_up()
    tag, scene = _scene()
    depths = _depths(scene)
    live = LivePlanner(scene)
    frame = SensorFrame(0.0, depths)
    start = int(np.flatnonzero(live.cell.kinematics.reachable)[0])
    ours = median_ms(lambda: live.decide(frame, start), repeats * 4)
    unseen = replace(scene, projection=replace(scene.projection, count_unseen=True))
    raycast = median_ms(lambda: occluder_counts(unseen, live.cell.dome, live.cell.grid), repeats)
    try:
        octomap = _octomap_ms(scene, depths, repeats)
    except ImportError:
        octomap = None
    same, within, pairs = agreement()
    return {
        "data": tag,
        "frame_ms": ours,
        "raycast_ms": raycast,
        "octomap_ms": octomap,
        "open3d_tsdf_ms": _open3d_tsdf_ms(scene, depths, repeats),
        "agreement_views": same,
        "agreement_counts_within_1": within,
        "agreement_pairs": pairs,
        "prepare_frame_ms": median_ms(functools.partial(prepare_frame, scene), repeats),
    }


def _fresh_tracker(cell, rate_hz: float) -> None:
    """A live tracker built as for a cell never seen: the process's moves forgotten first."""
    from planner.tracking import arm_stepper
    from planner.tracking.live_tracker import LiveTracker

    arm_stepper.TRANSITS.clear()
    LiveTracker(cell, "predictive", 10, rate_hz=rate_hz, record=False)


def tracker_rows(repeats: int) -> list[tuple[str, float]]:
    """The live tracker end to end (`planner.tracking.live_tracker.LiveTracker.step`: read the frame, watch,
    choose, check a move's sweep, advance the arm) over the built dynamic sequence's frames (their
    depth images decoded beforehand), from the paper's start 11: per run the median ms of the
    frames at rest (where the policies differ: predictive watches and predicts) and of the frames
    in transit (the arm's motion checked against each frame, the same for every policy), then the
    median over ``repeats`` runs; predictive's excess over paper at rest is the issue's "adds ≤ 5 ms
    of planning per frame on top of the frame pipeline"."""
    from planner.io import dataset_paths, datasets
    from planner.perception.live_planner import sequence_sensor_frame
    from planner.tracking.live_tracker import LiveTracker

    if "dynamic" not in dataset_paths.list_sequences():
        return []
    sequence = datasets.load_sequence("dynamic")
    cell = sequence.frame(0)
    frames = [sequence_sensor_frame(sequence, k) for k in range(sequence.n_frames)]
    figures: dict[tuple[str, str], list[float]] = {}
    worst: dict[str, list[float]] = {}
    for _ in range(max(repeats, 1)):
        for policy in ("paper", "predictive"):
            tracker = LiveTracker(cell, policy, 10, rate_hz=sequence.rate_hz)
            tracker.step(frames[0])  # the chooser's set-up (the hazard model, the fronts) is the cell's
            times: dict[str, list[float]] = {"rest": [], "transit": []}
            moving = False
            for frame in frames[1:]:
                clock = time.perf_counter()
                step = tracker.step(frame)
                elapsed = (time.perf_counter() - clock) * 1e3
                if moving or step.arm.held < 0:
                    times["transit"].append(elapsed)
                elif step.beyond_ms == 0:  # at rest with no move to check
                    times["rest"].append(elapsed)
                moving = step.arm.held < 0 or step.arm.started is not None
            for part, values in times.items():
                if values:
                    figures.setdefault((policy, part), []).append(float(np.median(values)))
            worst.setdefault(policy, []).append(float(np.percentile(list(times["rest"]) + list(times["transit"]), 95)))
    rest = {p: float(np.median(figures[p, "rest"])) for p in ("paper", "predictive")}
    out = [
        (
            "live tracker: set-up for a new cell (its labeller built, every move timed: what the live "
            "node does on its first frame)",
            median_ms(lambda: _fresh_tracker(cell, sequence.rate_hz), max(repeats // 2, 2)),
        ),
        (
            f"live tracker, paper: a frame at rest, frame → arm state (p95 over all frames "
            f"{np.median(worst['paper']):.2f} ms)",
            rest["paper"],
        ),
        (
            f"live tracker, predictive: a frame at rest (p95 over all frames {np.median(worst['predictive']):.2f} ms; "
            f"{rest['predictive'] / rest['paper']:.2f}× paper's)",
            rest["predictive"],
        ),
        (
            "live tracker: what predictive adds per frame at rest over paper (goal ≤ 5 ms)",
            rest["predictive"] - rest["paper"],
        ),
    ]
    transit = [v for p in ("paper", "predictive") for v in figures.get((p, "transit"), [])]
    if transit:
        out.append(
            (
                "live tracker: a frame in transit, the arm's motion checked against it (either policy)",
                float(np.median(transit)),
            )
        )
    return out


if __name__ == "__main__":
    if "--json" in sys.argv:
        print(json.dumps(figures()))
    else:
        for label, value in run():
            print(f"  {label:<110} {value:10.3f}")
