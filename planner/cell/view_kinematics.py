"""One IK configuration per dome view (paper sec. 5.4): the views solved in a sweep from the highest,
each seeded by its solved neighbours, with why a view is unreachable; the caches of arms and
solutions."""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np

from planner.cell.robot import SEED_SPACING, UR10, as_point, joint_distance, sigma_jt
from planner.cell.robot_mount import RobotMount, default_mount


@dataclass(frozen=True, eq=False)
class ViewKinematics:
    """One arm configuration per dome view, and what the paper needs from them (sec. 5.4).

    joints: (N, 6) float64 rad, NaN rows where unreachable.
    reachable: (N,) bool.
    reasons: per view "" if reachable, else "ik" (did not converge), "joint_limits" or "collision".
    position_error: (N,) m, of the best attempt (also for unreachable views).
    axis_error: (N,) rad, of the best attempt.
    joint_distances: (N, N) rad, wrap-aware (`joint_distance`), NaN where either view is unreachable.
    sigma_jt: rad, σ_jt of eq. 12 (`sigma_jt`), Σ = σ_jt² I.
    """

    joints: np.ndarray
    reachable: np.ndarray
    reasons: tuple[str, ...]
    position_error: np.ndarray
    axis_error: np.ndarray
    joint_distances: np.ndarray
    sigma_jt: float

    @property
    def n_views(self) -> int:
        return len(self.reachable)

    def joint_distance_from(self, index0: int | np.integer) -> np.ndarray:
        """(N,) rad: joint distance from view ``index0`` (0-based) to every view (NaN if unreachable)."""
        return self.joint_distances[int(index0)].copy()


class _LRU:
    """A small explicit least-recently-used cache."""

    def __init__(self, maxsize: int):
        self.maxsize = maxsize
        self._items: collections.OrderedDict = collections.OrderedDict()

    def get(self, key):
        value = self._items.get(key)
        if value is not None:
            self._items.move_to_end(key)
        return value

    def put(self, key, value) -> None:
        self._items[key] = value
        self._items.move_to_end(key)
        while len(self._items) > self.maxsize:
            self._items.popitem(last=False)

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)


_ROBOTS = _LRU(maxsize=4)  # UR10 per mount.key(): building it loads meshes (~40 ms)


_VIEW_KINEMATICS = _LRU(maxsize=32)  # ViewKinematics per (mount, positions, target, order)


def clear_caches(keep_robots: bool = False) -> None:
    """Forget cached view solutions and, unless ``keep_robots``, the built robots (benchmarks, tests)."""
    if not keep_robots:
        _ROBOTS.clear()
    _VIEW_KINEMATICS.clear()


def robot_for(mount: RobotMount) -> UR10:
    """The UR10 of ``mount``, built once per mount key."""
    robot = _ROBOTS.get(mount.key())
    if robot is None:
        robot = UR10(mount)
        _ROBOTS.put(mount.key(), robot)
    return robot


def _wrist_flipped(q: np.ndarray) -> np.ndarray:
    """The other wrist branch as a seed: (q4 + π, -q5, q6 + π) (exact for a spherical wrist)."""
    flipped = q.copy()
    flipped[3] += np.pi if flipped[3] < 0.0 else -np.pi  # stay inside ±2π
    flipped[4] = -flipped[4]
    flipped[5] += np.pi if flipped[5] < 0.0 else -np.pi
    return flipped


_REASON_RANK = {"ik": 0, "joint_limits": 1, "collision": 2}  # report the failure that got furthest


def _seeds(robot: UR10, joints: np.ndarray, neighbours: list[int], position_in_world: np.ndarray):
    """Seeds in the order tried (lazily: most views succeed from the first).

    The nearest reachable view (warm start, same branch), its wrist flip (views only reachable
    with the wrist on the other side of its q5 = 0 singularity), the home turned towards the
    view, then the next two nearest reachable views. A seed within ``SEED_SPACING`` of one already
    tried is skipped: from there the DLS would only fall into the same local minimum again.
    """

    def candidates():
        if neighbours:
            yield joints[neighbours[0]]
            yield _wrist_flipped(joints[neighbours[0]])
        yield robot.home_towards(position_in_world)
        for neighbour in neighbours[1:]:
            yield joints[neighbour]

    tried: list[np.ndarray] = []
    for seed in candidates():
        if all(joint_distance(seed, other) >= SEED_SPACING for other in tried):
            tried.append(seed)
            yield seed


def _attempt(robot: UR10, position_in_base, axis_in_base, seed):
    """One IK attempt: (q or None, reason, position error, axis error)."""
    q, converged, position_error, axis_error = robot._solve(position_in_base, axis_in_base, seed.copy())
    if not converged:
        return None, "ik", position_error, axis_error
    q = robot.limit_representative(q, seed)
    if q is None:
        return None, "joint_limits", position_error, axis_error
    if robot.in_collision(q):
        return None, "collision", position_error, axis_error
    return q, "", position_error, axis_error


def solve_views(
    positions_in_world: np.ndarray,
    target_in_world: np.ndarray,
    mount: RobotMount | None = None,
    order: np.ndarray | None = None,
) -> ViewKinematics:
    """One IK configuration per view, reachability, joint distances and σ_jt (sec. 5.4).

    positions_in_world: (N, 3) m, camera positions (dome view centres), world frame.
    target_in_world: (3,) m, the point every view looks at.
    mount: the arm's mount (default `default_mount`).
    order: optional (N,) permutation, the sweep order; default: nearest-neighbour sweep from the
        highest view (see "Method notes").
    Reachable = DLS converged (1e-6 m, 1e-6 rad) and within joint limits and collision-free.
    Cached per (mount.key(), positions bytes, target bytes, order bytes); arrays are read-only.
    """
    mount = default_mount() if mount is None else mount
    positions = np.ascontiguousarray(positions_in_world, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3 or not np.all(np.isfinite(positions)):
        raise ValueError(f"positions_in_world: expected a finite (N, 3) array (m), got shape {positions.shape}")
    target = as_point(target_in_world, "target_in_world")
    n_views = len(positions)
    if order is not None:
        order = np.asarray(order, dtype=np.int64).reshape(-1)
        if not np.array_equal(np.sort(order), np.arange(n_views)):
            raise ValueError(f"order: expected a permutation of 0..{n_views - 1}")
    key = (
        mount.key(),
        positions.shape,
        positions.tobytes(),
        target.tobytes(),
        None if order is None else order.tobytes(),
    )
    cached = _VIEW_KINEMATICS.get(key)
    if cached is not None:
        return cached
    result = _solve_views(robot_for(mount), positions, target, order)
    _VIEW_KINEMATICS.put(key, result)
    return result


#: Elevations (cosines) equal to 12 decimals tie (then the lower index goes first), so the rounding
#: of another rigid frame cannot reorder views that are level in this one.
ELEVATION_DECIMALS = 12


def highest_first(positions: np.ndarray, target: np.ndarray, table_normal: np.ndarray) -> np.ndarray:
    """(N,) int64: the views (positions (N, 3) m) by decreasing elevation above ``target`` (3,)
    along the unit ``table_normal`` (3,): the cosine of the angle between (view − target) and the
    normal, rounded to `ELEVATION_DECIMALS`; ties by index. The table plane's normal, not world +z,
    so a scene in any rigid frame starts its sweep at the same view."""
    offsets = np.asarray(positions, dtype=np.float64) - np.asarray(target, dtype=np.float64)
    elevation = (offsets @ np.asarray(table_normal, dtype=np.float64)) / np.maximum(
        np.linalg.norm(offsets, axis=1), 1e-12
    )
    return np.lexsort((np.arange(len(offsets)), -np.round(elevation, ELEVATION_DECIMALS)))


def _solve_views(robot: UR10, positions: np.ndarray, target: np.ndarray, order: np.ndarray | None) -> ViewKinematics:
    n_views = len(positions)
    joints = np.full((n_views, 6), np.nan)
    reachable = np.zeros(n_views, dtype=bool)
    reasons = [""] * n_views
    position_error = np.full(n_views, np.nan)
    axis_error = np.full(n_views, np.nan)
    by_height = highest_first(positions, target, robot.mount.table_normal)

    # Prim's sweep: nearest[j] = distance from view j to the closest reachable solved view.
    nearest = np.full(n_views, np.inf)
    visited = np.zeros(n_views, dtype=bool)
    solved: list[int] = []
    for step in range(n_views):
        if order is not None:
            view = int(order[step])
        elif np.isfinite(nearest[~visited]).any():
            candidates = np.flatnonzero(~visited)
            view = int(candidates[np.argmin(nearest[candidates])])
        else:  # nothing reachable yet: the highest unvisited view, from home
            view = int(by_height[~visited[by_height]][0])
        visited[view] = True
        position_in_base, axis_in_base = robot._look_at_in_base(positions[view], target)
        neighbours: list[int] = []
        if solved:
            distances = np.linalg.norm(positions[solved] - positions[view], axis=1)
            neighbours = [solved[i] for i in np.argsort(distances, kind="stable")[:3]]
        best = None
        for seed in _seeds(robot, joints, neighbours, positions[view]):
            q, reason, p_err, a_err = _attempt(robot, position_in_base, axis_in_base, seed)
            if q is not None:
                best = (q, reason, p_err, a_err)
                break
            if (
                best is None
                or _REASON_RANK[reason] > _REASON_RANK[best[1]]
                or (reason == best[1] and p_err + a_err < best[2] + best[3])
            ):
                best = (q, reason, p_err, a_err)
        assert best is not None  # _seeds always yields at least the home seed
        q, reasons[view], position_error[view], axis_error[view] = best
        if q is not None:
            joints[view] = q
            reachable[view] = True
            solved.append(view)
            distance = np.linalg.norm(positions - positions[view], axis=1)
            np.minimum(nearest, distance, out=nearest)

    joint_distances = np.asarray(joint_distance(joints[:, None, :], joints[None, :, :]))  # (N, N): an array
    for array in (joints, reachable, position_error, axis_error, joint_distances):
        array.setflags(write=False)
    return ViewKinematics(
        joints=joints,
        reachable=reachable,
        reasons=tuple(reasons),
        position_error=position_error,
        axis_error=axis_error,
        joint_distances=joint_distances,
        sigma_jt=sigma_jt(joint_distances, reachable),
    )
