"""One frame of the planner: scene → occluder counts → next view (paper sec. 4–6.2, eq. 15).

`prepare_frame` does the per-frame work (voxel map, projection onto the dome) and looks up the
robot's per-view configurations (cached per mount); `next_view` is the cheap part that the app
calls on every slider change: score the views for a start view, weights and m0, and take the
argmax over the reachable views.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner import validate
from planner.dome import Dome, build_dome
from planner.errors import InputError
from planner.objective import Terms, Weights, argmax_view, occluded, score
from planner.projection import count_occluders
from planner.robot import ViewKinematics, solve_views
from planner.scene import Scene
from planner.voxels import VoxelGrid, VoxelLabel, label_voxels, seen_voxel_indices


@dataclass(frozen=True)
class Frame:
    """Everything the argmax needs for one frame of one scene.

    occluders: (N,) int64 m_t from the clouds (before forced occlusions).
    labels: the voxel map (nx, ny, nz) uint8 when it was computed (count_unseen), else None.
    """

    scene: Scene
    dome: Dome
    grid: VoxelGrid
    kinematics: ViewKinematics
    occluders: np.ndarray
    geodesic: np.ndarray  # (N, N) rad
    labels: np.ndarray | None = None


def dome_of(scene: Scene) -> Dome:
    return build_dome(
        scene.target_in_world, scene.table_normal, scene.dome.radius, scene.dome.theta_lim, scene.dome.subdivisions
    )


def occluder_counts(scene: Scene, dome: Dome, grid: VoxelGrid) -> tuple[np.ndarray, np.ndarray | None]:
    """m_t (N,) from the scene's clouds: seen voxels (plus unseen ones with count_unseen) inside
    the dome, projected onto its facets (sec. 4.2). Returns the counts and the labels if built."""
    if scene.projection.count_unseen:
        labels = label_voxels(grid, scene.sensor_rays(), discretize=True)
        # Clouds without a sensor have no rays, but their points are still seen.
        seen = seen_voxel_indices(grid, scene.fused_points())
        labels[tuple(seen.T)] = VoxelLabel.SEEN
        # Only the block of voxels around the hemisphere can count: scan that, not the whole grid.
        lo, hi = _dome_block(dome, grid)
        block = labels[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        occupied = np.argwhere(block != VoxelLabel.EMPTY) + lo
        return count_occluders(dome, grid.voxel_centres(occupied), scene.projection), labels
    seen = seen_voxel_indices(grid, scene.fused_points())
    return count_occluders(dome, grid.voxel_centres(seen), scene.projection), None


def _dome_block(dome: Dome, grid: VoxelGrid) -> tuple[np.ndarray, np.ndarray]:
    """Index range [lo, hi) of the voxels that can lie inside the dome's sphere."""
    reach = dome.radius + grid.voxel_size
    lo = np.floor((dome.target_in_world - reach - grid.origin) / grid.voxel_size).astype(np.int64)
    hi = np.ceil((dome.target_in_world + reach - grid.origin) / grid.voxel_size).astype(np.int64) + 1
    shape = np.array(grid.shape)
    return np.clip(lo, 0, shape), np.clip(hi, 0, shape)


LABELLERS = ("projective", "raycast")
DEFAULT_LABELLER = "projective"


def prepare_frame(scene: Scene, labeller: str = DEFAULT_LABELLER) -> Frame:
    """The planner's frame of ``scene``: dome, voxel grid, UR10 configurations and the occluder
    counts m_t (sec. 4.2). labeller "projective" (default): `planner.live` — the cone of voxels
    that can count labelled from the sensors' depth images (the built scene's, else its clouds
    rendered into them), the cell's part built once; "raycast": the reference, a voxel map of the
    whole workcell by ray traversal (`occluder_counts`), whose labels the frame keeps."""
    validate.instance(scene, "scene", Scene, "a planner.scene.Scene (load_scene)")
    validate.choice(labeller, "labeller", LABELLERS)
    if labeller == "projective":
        from planner.live import planner_for, sensor_frame_of

        live = planner_for(scene)
        return live.cell.frame(live.counts(sensor_frame_of(scene)), scene)
    dome = dome_of(scene)
    grid = VoxelGrid.from_bounds(scene.workcell_min, scene.workcell_max, scene.voxel_size)
    occluders, labels = occluder_counts(scene, dome, grid)
    kinematics = solve_views(dome.positions_in_world, scene.target_in_world, scene.mount)
    return Frame(scene, dome, grid, kinematics, occluders, dome.geodesic_angles(), labels)


@dataclass(frozen=True)
class Decision:
    """The planner's answer for one start view. Indices here are 0-based (rows of the arrays)."""

    start: int
    next: int
    terms: Terms
    occluders: np.ndarray  # (N,) counts used, forced occlusions included
    occluded: np.ndarray  # (N,) bool
    m0: int
    weights: Weights

    @property
    def all_occluded(self) -> bool:
        return self.terms.all_occluded

    def ranking(self) -> np.ndarray:
        """0-based candidate views, best first (ties by index)."""
        order = np.lexsort((np.arange(len(self.terms.p_total)), -self.terms.p_total))
        return order[self.terms.candidates[order]]


def forced_counts(occluders: np.ndarray, forced: np.ndarray, m0: int) -> np.ndarray:
    """Counts with the ``forced`` views (0-based) raised to at least m0, so they read occluded."""
    counts = np.array(occluders, dtype=np.int64, copy=True)
    counts[forced] = np.maximum(counts[forced], m0)
    return counts


def next_view(
    frame: Frame, start: int, weights: Weights = Weights.paper(), m0: int = 3, occlude: tuple[int, ...] = ()
) -> Decision:
    """s*_{t+1} = argmax P_total(s_{t+1} | s_t) over the reachable views (eq. 15).

    start: 0-based current view (must be reachable); occlude: extra 0-based views forced
    occluded on top of the scene's own forced occlusions and the clouds.
    """
    validate.instance(frame, "frame", Frame, "a planner.tracking.Frame (prepare_frame)")
    n = frame.dome.n_views
    start = validate.index(start, "start", n)
    kin = frame.kinematics
    if not kin.reachable.any():
        raise InputError(no_reachable_view(frame))
    if not kin.reachable[start]:
        raise InputError(
            f"start view {start + 1} is unreachable ({kin.reasons[start]}); reachable views: "
            f"{_ranges(np.flatnonzero(kin.reachable) + 1)}"
        )
    m0 = validate.integer(m0, "m0", 1)
    validate.instance(weights, "weights", Weights, "planner.objective.Weights").validated()
    forced = [i - 1 for i in frame.scene.forced_occlusions] + list(validate.indices(occlude, "occluded", n))
    for i in forced:
        if not 0 <= i < n:
            raise InputError(f"occluded view {i + 1}: expected an index in 1..{n}")
    counts = forced_counts(frame.occluders, np.array(forced, dtype=np.int64), int(m0))
    terms = score(
        theta=frame.dome.theta,
        theta_lim=frame.dome.theta_lim,
        occluders=counts,
        m0=int(m0),
        angle_from_current=frame.geodesic[start],
        joint_distance_from_current=kin.joint_distance_from(start),
        sigma_jt=kin.sigma_jt,
        candidates=kin.reachable,
        weights=weights,
    )
    chosen = argmax_view(terms.p_total, terms.candidates, start)
    return Decision(start, chosen, terms, counts, occluded(counts, int(m0)), int(m0), weights)


UR10_REACH = 1.3  # m, the arm's nominal reach from the base


def no_reachable_view(frame: Frame) -> str:
    """Why no view of the dome is reachable, naming the scene's fields to check (one line)."""
    scene, dome, kin = frame.scene, frame.dome, frame.kinematics
    reasons = {r: kin.reasons.count(r) for r in sorted(set(kin.reasons))}
    base = scene.mount.transform_base_to_world
    distance = np.linalg.norm(dome.positions_in_world - base[:3, 3], axis=1)
    why = [
        f"the views lie {distance.min():.2f}-{distance.max():.2f} m from the robot base (the UR10 reaches "
        f"about {UR10_REACH} m; fields 'dome.radius' {dome.radius:g}, 'target', 'robot.base_pose')"
    ]
    tilt = math.degrees(math.acos(float(np.clip(abs(dome.normal_in_world @ base[:3, 2]), -1.0, 1.0))))
    if tilt > 30.0:
        why.append(
            f"field 'table_normal' {np.round(dome.normal_in_world, 3).tolist()} is {tilt:.0f}° off the base's axis"
        )
    return (
        f"{scene.source}: no view is reachable by the UR10 ({dome.n_views} of {dome.n_views} views out of reach: "
        + ", ".join(f"{r} {k}" for r, k in reasons.items())
        + "); "
        + "; ".join(why)
    )


def _ranges(indices) -> str:
    """'1-5, 9, 12-14' for sorted integers."""
    out, run = [], []
    for i in list(indices) + [None]:
        if run and (i is None or i != run[-1] + 1):
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else f"{run[0]}")
            run = []
        if i is not None:
            run.append(int(i))
    return ", ".join(out)
