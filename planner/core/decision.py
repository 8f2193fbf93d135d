"""The one-frame decision (paper sec. 5-6.2, eq. 15): a `Frame` (the dome, the counts m_t, the
arm's configuration per view) and `next_view`, the cheap part the app calls on every slider
change: score the views for a start view, weights and m0, and take the argmax over the reachable
views. `planner.perception.frame_preparation.prepare_frame` makes the frame (voxel map,
projection onto the dome, the arm's configurations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from planner.base import validate
from planner.base.errors import InputError
from planner.core.dome import Dome, build_dome
from planner.core.objective import PAPER_M0, Terms, Weights, argmax_view, occluded, score
from planner.core.voxel_grid import VoxelGrid

if TYPE_CHECKING:  # a frame holds the cell's scene and arm: types only, the core never calls into the cell
    from planner.cell.scene_spec import Scene
    from planner.cell.view_kinematics import ViewKinematics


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


def forced_views(frame: Frame, occlude=()) -> np.ndarray:
    """(K,) int64 0-based views forced occluded: the scene's ``forced_occlusions`` (1-based) and
    ``occlude`` (0-based extra views). The one rule for forced occlusions: a view outside 1..N is
    an InputError naming it, wherever it comes from (never dropped)."""
    n = frame.dome.n_views
    extra = list(validate.indices(occlude, "occluded", n))
    for view in frame.scene.forced_occlusions:
        if not 1 <= int(view) <= n:
            raise InputError(
                f"scene {frame.scene.name}: field 'occlude': occluded view {view}: expected a view in 1..{n}"
            )
    return np.array([int(v) - 1 for v in frame.scene.forced_occlusions] + extra, dtype=np.int64)


def frame_counts(frame: Frame, m0: int, occluders: np.ndarray | None = None, occlude=()) -> np.ndarray:
    """(N,) int64 counts the planner uses for ``frame`` (eq. 7's m_t): the clouds' (or
    ``occluders``) with the forced views (`forced_views`) raised to m0."""
    base = frame.occluders if occluders is None else np.asarray(occluders)
    return forced_counts(base, forced_views(frame, occlude), int(m0))


def occluded_views(frame: Frame, m0: int = PAPER_M0, occluders: np.ndarray | None = None) -> np.ndarray:
    """(N,) bool: the views occluded in ``frame`` (counts ≥ m0, forced views included): the
    observation `next_view` plans from."""
    return occluded(frame_counts(frame, m0, occluders), int(m0))


def next_view(
    frame: Frame, start: int, weights: Weights = Weights.paper(), m0: int = PAPER_M0, occlude: tuple[int, ...] = ()
) -> Decision:
    """s*_{t+1} = argmax P_total(s_{t+1} | s_t) over the reachable views (eq. 15).

    start: 0-based current view (must be reachable); occlude: extra 0-based views forced
    occluded on top of the scene's own forced occlusions and the clouds.
    """
    validate.instance(frame, "frame", Frame, "a planner.core.decision.Frame (prepare_frame)")
    n = frame.dome.n_views
    start = validate.index(start, "start", n)
    kin = frame.kinematics
    if not kin.reachable.any():
        raise InputError(no_reachable_view(frame))
    if not kin.reachable[start]:
        raise InputError(
            f"start view {start + 1} is unreachable ({kin.reasons[start]}); reachable views: "
            f"{view_ranges(np.flatnonzero(kin.reachable) + 1)}"
        )
    m0 = validate.integer(m0, "m0", 1)
    validate.instance(weights, "weights", Weights, "planner.core.objective.Weights").validated()
    counts = frame_counts(frame, int(m0), occlude=occlude)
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


def view_ranges(indices) -> str:
    """'1-5, 9, 12-14' for sorted integers."""
    out, run = [], []
    for i in list(indices) + [None]:
        if run and (i is None or i != run[-1] + 1):
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else f"{run[0]}")
            run = []
        if i is not None:
            run.append(int(i))
    return ", ".join(out)
