"""Distances between the arm's capsules and occupied voxels: obstacle sets, the arm's self-filter, and
what lies near one frame's motion."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import KDTree

from planner.cell.arm_capsules import SweptArm, capsule_segments, swept_arm
from planner.cell.robot import UR10
from planner.core.occluder_projection import DEFAULT_TARGET_CLEARANCE

DEFAULT_SELF_PADDING = 0.03  # m, around the arm's capsules at its current configuration (self-filter)


@dataclass(frozen=True, eq=False)
class Obstacles:
    """Occupied voxels as balls: centres_in_world (M, 3) m, each the ball of ``radius`` m (holding
    its voxel); tree: their KDTree (None when M = 0); lower, upper: (3,) m their bounding box."""

    centres_in_world: np.ndarray
    radius: float
    tree: KDTree | None
    lower: np.ndarray
    upper: np.ndarray

    @property
    def n_obstacles(self) -> int:
        return len(self.centres_in_world)


def obstacles_from_centres(centres_in_world, voxel_size: float = 0.01) -> Obstacles:
    """`Obstacles` of voxel centres (M, 3) m as they are: balls of radius √3/2 · voxel_size (m)."""
    centres = np.array(centres_in_world, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(centres)):
        raise ValueError("centres_in_world: expected finite (M, 3) voxel centres (m)")
    size = float(voxel_size)
    if not math.isfinite(size) or size <= 0.0:
        raise ValueError(f"voxel_size: expected a positive length (m), got {voxel_size!r}")
    centres.setflags(write=False)
    if len(centres) == 0:
        return Obstacles(centres, 0.5 * math.sqrt(3.0) * size, None, np.full(3, np.inf), np.full(3, -np.inf))
    tree = KDTree(centres, balanced_tree=False)
    return Obstacles(centres, 0.5 * math.sqrt(3.0) * size, tree, centres.min(axis=0), centres.max(axis=0))


def segment_distances(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """(P,) m distance from each point (P, 3) to its segment starts → ends (P, 3) each."""
    axis = ends - starts
    length_sq = np.einsum("ij,ij->i", axis, axis)
    offset = points - starts
    t = np.clip(np.einsum("ij,ij->i", offset, axis) / np.maximum(length_sq, 1e-300), 0.0, 1.0)
    foot = starts + t[:, None] * axis
    return np.linalg.norm(points - foot, axis=1)


def distance_to_capsules(points_in_world, starts, ends) -> np.ndarray:
    """(P, C) m: distance from each point (P, 3) to each segment starts → ends (C, 3) (≈ 1e-8 m on
    it: d² carries rounding of ≈ 1e-16 m²).

    With u the segment's unit axis, L its length and q = p − a: the foot is at s = clip(q·u, 0, L)
    along it and d² = |q|² − s (2 q·u − s); |q|² and q·u come from (P, 3) @ (3, C) products, so no
    (P, C, 3) array is made (≈ 10× the broadcast form)."""
    points = np.asarray(points_in_world, dtype=np.float64).reshape(-1, 3)
    starts = np.asarray(starts, dtype=np.float64).reshape(-1, 3)
    ends = np.asarray(ends, dtype=np.float64).reshape(-1, 3)
    axis = ends - starts
    length = np.linalg.norm(axis, axis=1)
    unit = axis / np.maximum(length, 1e-300)[:, None]
    along = points @ unit.T - np.einsum("cj,cj->c", starts, unit)  # q·u (P, C)
    square = (
        np.einsum("pj,pj->p", points, points)[:, None]
        - 2.0 * (points @ starts.T)
        + np.einsum("cj,cj->c", starts, starts)[None, :]
    )  # |q|²
    foot = np.clip(along, 0.0, length)
    return np.sqrt(np.maximum(square - foot * (2.0 * along - foot), 0.0))


@functools.lru_cache(maxsize=32)
def _padded_capsules(arm: SweptArm, q_bytes: bytes, padding: float) -> tuple[np.ndarray, ...]:
    """The capsules at q (its float64 bytes): starts, ends (C, 3) m, their padded bounding boxes
    low, high (C, 3) m, and radius + padding (C,) m. Cached: a recording's arm often stands still."""
    starts, ends = capsule_segments(arm, np.frombuffer(q_bytes, dtype=np.float64).reshape(1, 6))
    reach = np.asarray(arm.capsules.radius) + float(padding)
    low = np.minimum(starts[0], ends[0]) - reach[:, None]
    high = np.maximum(starts[0], ends[0]) + reach[:, None]
    return starts[0], ends[0], low, high, reach


def near_arm(centres_in_world, robot: UR10, q, padding: float = DEFAULT_SELF_PADDING) -> np.ndarray:
    """(M,) bool: the points (M, 3) m, world, within ``padding`` m of the arm's capsules (the
    camera body's included) at configuration q (6,) rad — the arm itself, as the sensors see it."""
    starts, ends, low, high, reach = _padded_capsules(
        swept_arm(robot), np.asarray(q, dtype=np.float64).reshape(6).tobytes(), padding
    )
    return _near_capsules(centres_in_world, starts, ends, low, high, reach)


def _near_capsules(centres_in_world, starts, ends, low, high, reach) -> np.ndarray:
    """(M,) bool: the points within ``reach`` (C,) m of the segments starts → ends (C, 3) m, whose
    padded boxes are low, high (C, 3) m."""
    centres = np.asarray(centres_in_world, dtype=np.float64).reshape(-1, 3)
    near = np.zeros(len(centres), dtype=bool)
    if len(centres) == 0:
        return near
    # the whole arm's box first (most of a cell is far from the arm), then each capsule's
    candidates = np.flatnonzero(np.all((centres >= low.min(axis=0)) & (centres <= high.max(axis=0)), axis=1))
    if not len(candidates):
        return near
    inside = centres[candidates]
    in_box = np.ones((len(inside), len(reach)), dtype=bool)  # (M, C), an axis at a time: 10× a (M, C, 3) test
    for axis in range(3):
        coordinate = inside[:, axis, None]
        in_box &= (coordinate >= low[:, axis]) & (coordinate <= high[:, axis])
    point, capsule = np.nonzero(in_box)
    distance = segment_distances(inside[point], starts[capsule], ends[capsule])
    near[candidates[point[distance <= reach[capsule]]]] = True
    return near


def near_motion(centres_in_world, robot: UR10, q_before, q_now, padding: float, segments=None) -> np.ndarray:
    """(M,) bool: a superset of the points (M, 3) m, world, within ``padding`` m of the arm swept
    from q_before to q_now ((6,) rad, one frame apart): those within padding + twice the largest
    capsule-end displacement + 1 cm of the arm at either end (a rigid link's points move no more
    than its ends; the joint-space path between two close configurations bows out little). A crop
    before a short sweep's obstacles are built: the result of the sweep is the same. segments: the
    capsules at both configurations (`capsule_segments` of [q_before, q_now]: starts, ends (2, C, 3)
    m) when the caller has them (a move's frames computed at once), else computed here."""
    arm = swept_arm(robot)
    if segments is None:
        q = np.stack([np.asarray(q_before, float).reshape(6), np.asarray(q_now, float).reshape(6)])
        segments = capsule_segments(arm, q)  # (2, C, 3) each: the capsules at both configurations
    starts, ends = segments
    moved = max(
        float(np.linalg.norm(ends[1] - ends[0], axis=1).max()),
        float(np.linalg.norm(starts[1] - starts[0], axis=1).max()),
    )
    reach = np.tile(np.asarray(arm.capsules.radius) + padding + 2.0 * moved + 0.01, 2)
    starts, ends = starts.reshape(-1, 3), ends.reshape(-1, 3)
    low = np.minimum(starts, ends) - reach[:, None]
    high = np.maximum(starts, ends) + reach[:, None]
    return _near_capsules(centres_in_world, starts, ends, low, high, reach)


def occupied_obstacles(
    seen_in_world,
    target_in_world,
    voxel_size: float = 0.01,
    target_clearance: float = DEFAULT_TARGET_CLEARANCE,
    robot: UR10 | None = None,
    q_current=None,
    self_padding: float = DEFAULT_SELF_PADDING,
) -> Obstacles:
    """The obstacles of a frame: its SEEN voxel centres (M, 3) m, world, minus the target's.

    Drops the centres within ``target_clearance`` (m) of ``target_in_world`` (3,) m (the camera
    looks at the target: no obstacle), and, given ``robot`` and ``q_current`` (6,) rad, those within
    ``self_padding`` (m) of the arm's capsules at q_current (the arm itself, seen by the sensors;
    module notes). Each kept centre is the ball of radius √3/2 · voxel_size around it.
    """
    centres = np.asarray(seen_in_world, dtype=np.float64).reshape(-1, 3)
    target = np.asarray(target_in_world, dtype=np.float64).reshape(3)
    offset = centres - target
    keep = np.einsum("ij,ij->i", offset, offset) > float(target_clearance) ** 2
    if robot is not None and q_current is not None and keep.any():
        keep[np.flatnonzero(keep)[near_arm(centres[keep], robot, q_current, self_padding)]] = False
    return obstacles_from_centres(centres[keep], voxel_size)
