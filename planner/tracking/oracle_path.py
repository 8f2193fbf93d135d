"""The oracle: the best camera path a planner could take if it knew the future — a lower bound
for any tracking policy (the paper's future work, sec. 8).

`oracle_path` is dynamic programming over a whole sequence whose per-frame occlusion is known,
minimising occluded frames + λ · move cost, optionally with the camera in transit while it
moves; `evaluate_path` is the cost of any path under the same model (the tests check the
oracle against every path by exhaustion, and against the naive baselines).

Model: frame k's occlusion ``occluded[k]`` is known for all k. The camera holds ``start``
before frame 0 and decides on every frame (as `planner.tracking.sequence_tracking`: a move decided at
frame k with 0 transit frames has the camera on the new view for frame k). A move i → j with
``transit_frames[i, j] = d > 0`` decided at frame k keeps the camera in transit on frames
k .. k+d−1 and on j from frame k+d. A transit frame k+s counts as occluded, or — given
``transit_views`` (N, N, D), the view the camera is nearest at the move's s-th transit frame, −1
for "counted occluded" — as occluded when that view is (`planner.tracking.policies`' model of a moving
camera: the facet nearest the camera's actual pose). Cost = occluded frames (held view
occluded, or the transit frame judged so) + λ · Σ move_cost over the moves. Moves that would not finish by the
last frame are not considered (they never beat staying, as move costs are ≥ 0). Only reachable
views can be moved to; the start may be held even if unreachable (the camera is there). For
λ = 0 the oracle's occluded frames are the fewest any policy with the same transit model can
have; for λ > 0 its cost is the lowest any policy can reach with that move penalty. Run on a
predicted (T, N) occlusion instead of the true one it is a receding-horizon (MPC) planner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class ViewPath:
    """A camera path over K frames.

    views: (K,) int64 0-based view held at each frame, −1 while in transit; cost: occluded frames
    + λ · Σ move costs; occluded_frames: frames on an occluded view or in transit; moves: number
    of view changes; transit_frames: frames in transit; move_list: (decided at frame, from, to)
    per move, 0-based."""

    views: np.ndarray
    cost: float
    occluded_frames: int
    moves: int
    transit_frames: int
    move_list: tuple[tuple[int, int, int], ...]


@dataclass(frozen=True)
class PathProblem:
    """The oracle's model of one sequence (module docstring), checked (`path_problem`): what
    `walk_path` costs a path under and `oracle_path` minimises."""

    occluded: np.ndarray  # (K, N) bool
    holdable: np.ndarray  # (N,) bool: reachable, or the start
    start: int
    move_cost: np.ndarray  # (N, N) float, λ-weighted, inf = forbidden, 0 on the diagonal
    transit: np.ndarray  # (N, N) int64, 0 on the diagonal
    move_penalty: float
    transit_views: np.ndarray  # (N, N, D) int64: the view judged at a move's s-th frame; N = counted occluded
    blocked: np.ndarray | None = None  # (K, N, N) bool: the move i → j may not start (first transit frame) at k

    def transit_occluded(self, leave: int, i: int, j: int) -> int:
        """Occluded frames of the move i → j leaving at frame ``leave`` (its transit frames)."""
        d = int(self.transit[i, j])
        views = self.transit_views[i, j, :d]
        frames = leave + np.arange(d)
        judged = views < self.occluded.shape[1]
        return int((~judged).sum() + self.occluded[frames[judged], views[judged]].sum())

    def transit_cost_table(self) -> np.ndarray:
        """(K, N, N) float: occluded transit frames of the move i → j leaving at frame k (moves that
        would not arrive by the last frame get whatever their in-range frames give; the DP never
        takes them)."""
        n_frames, n = self.occluded.shape
        depth = self.transit_views.shape[2]
        if np.all(self.transit_views == n):  # every transit frame counted occluded
            return np.broadcast_to(self.transit.astype(np.float64), (n_frames, n, n))
        # Per view, the occluded frames before each row (past the end and column N: occluded): a
        # move's transit is a few runs of frames over one view each, a run costing one difference.
        padded = np.ones((n + 1, n_frames + depth), dtype=np.int32)  # per view, its frames contiguous
        padded[:n, :n_frames] = self.occluded.T
        before = np.zeros((n + 1, n_frames + depth + 1), dtype=np.int32)
        np.cumsum(padded, axis=1, out=before[:, 1:])
        window = np.lib.stride_tricks.sliding_window_view(before, n_frames, axis=1)  # [v, s] = before[v, s:s + K]
        views = self.transit_views
        within = np.arange(depth)[None, None, :] < self.transit[:, :, None]  # (N, N, D)
        first = within & np.concatenate([np.ones((n, n, 1), bool), views[:, :, 1:] != views[:, :, :-1]], axis=2)
        i, j, run_start = np.nonzero(first)  # the runs, in (i, j, s) order
        table = np.zeros((n * n, n_frames))  # [i·N + j, k]
        if len(i):
            pair = i * n + j
            last = np.r_[pair[1:] != pair[:-1], True]
            run_end = np.where(last, self.transit[i, j], np.r_[run_start[1:], 0])
            run_view = views[i, j, run_start]
            pair_first = np.flatnonzero(np.r_[True, last[:-1]])
            bounds = np.r_[pair_first, len(i)]
            for group in np.array_split(np.arange(len(pair_first)), max(1, len(i) * n_frames // 2_000_000)):
                a, b = bounds[group[0]], bounds[group[-1] + 1]
                runs = window[run_view[a:b], run_end[a:b]] - window[run_view[a:b], run_start[a:b]]  # (S', K)
                table[pair[pair_first[group]]] = np.add.reduceat(runs, pair_first[group] - a, axis=0)
        return table.T.reshape(n_frames, n, n)


def path_problem(
    occluded, reachable, start, move_cost, transit_frames, move_penalty, transit_views=None, blocked=None
) -> PathProblem:
    """`PathProblem` of the arguments of `oracle_path` (its docstring), checked: ValueError naming
    the argument on a wrong shape, a start out of range, a negative cost or transit, a bad λ."""
    occ = np.asarray(occluded, dtype=bool)
    if occ.ndim != 2:
        raise ValueError(f"occluded: expected (K, N) bool, got shape {occ.shape}")
    n = occ.shape[1]
    reach = np.asarray(reachable, dtype=bool).reshape(-1)
    cost = np.asarray(move_cost, dtype=np.float64)
    transit = np.zeros((n, n), dtype=np.int64) if transit_frames is None else np.asarray(transit_frames)
    if reach.shape != (n,) or cost.shape != (n, n) or transit.shape != (n, n):
        raise ValueError(f"reachable (N,), move_cost and transit_frames (N, N) with N = {n} expected")
    if int(start) != start or not 0 <= start < n:
        raise ValueError(f"start: expected a 0-based view in 0..{n - 1}, got {start!r}")
    if np.any(np.isnan(cost)) or np.any(cost < 0):
        raise ValueError("move_cost: expected ≥ 0 (inf forbids a move)")
    if not np.issubdtype(transit.dtype, np.integer) or np.any(transit < 0):
        raise ValueError("transit_frames: expected integers ≥ 0")
    if not (np.isfinite(move_penalty) and move_penalty >= 0):
        raise ValueError(f"move_penalty: expected a finite λ ≥ 0, got {move_penalty!r}")
    weighted = np.where(np.isfinite(cost), move_penalty * np.where(np.isfinite(cost), cost, 0.0), np.inf)
    np.fill_diagonal(weighted, 0.0)
    transit = transit.astype(np.int64).copy()
    np.fill_diagonal(transit, 0)
    holdable = reach.copy()
    holdable[int(start)] = True
    depth = max(int(transit.max(initial=0)), 1)
    if transit_views is None:
        views = np.full((n, n, depth), n, dtype=np.int64)
    else:
        given = np.asarray(transit_views)
        if given.ndim != 3 or given.shape[:2] != (n, n) or given.shape[2] < int(transit.max(initial=0)):
            raise ValueError(
                f"transit_views: expected (N, N, D) with N = {n}, D ≥ the longest transit, got {given.shape}"
            )
        if not np.issubdtype(given.dtype, np.integer) or np.any(given < -1) or np.any(given >= n):
            raise ValueError("transit_views: expected 0-based views, or −1 for counted occluded")
        views = np.where(given < 0, n, given).astype(np.int64)
    if blocked is not None:
        blocked = np.asarray(blocked, dtype=bool)
        if blocked.shape != (occ.shape[0], n, n):
            raise ValueError(f"blocked: expected (K, N, N) bool with K, N = {occ.shape}, got {blocked.shape}")
        blocked = blocked & ~np.eye(n, dtype=bool)[None]  # staying is never a move
    return PathProblem(occ, holdable, int(start), weighted, transit, float(move_penalty), views, blocked)


def move_count_cost(n_views: int) -> np.ndarray:
    """(N, N) float: 1 for every move, 0 on the diagonal — λ then counts moves."""
    return 1.0 - np.eye(n_views)


def transit_frames_of(durations: np.ndarray, rate: float) -> np.ndarray:
    """(N, N) int64 frames a move occupies: ceil(duration[i, j] s · rate Hz) (0 for no motion)."""
    frames = np.ceil(np.asarray(durations, dtype=np.float64) * rate - 1e-9)
    return np.maximum(frames, 0).astype(np.int64)


def walk_path(views: np.ndarray, problem: PathProblem) -> ViewPath | None:
    """The path's cost under the oracle's model, or None if it is not a valid path."""
    occ, n_frames = problem.occluded, len(problem.occluded)
    views = np.asarray(views, dtype=np.int64).reshape(-1)
    if len(views) != n_frames or np.any(views < -1) or np.any(views >= occ.shape[1]):
        return None
    held, k = problem.start, 0
    cost, occluded_frames, transit_total, moves = 0.0, 0, 0, []
    while k < n_frames:
        end = k
        while end < n_frames and views[end] == -1:
            end += 1
        if end == n_frames:
            return None  # a transit that never arrives
        target = int(views[end])
        if target == held:
            if end > k:
                return None  # in transit without moving
            occluded_frames += int(occ[k, held])
            cost += float(occ[k, held])
            k += 1
            continue
        step = problem.move_cost[held, target]
        if not problem.holdable[target] or not np.isfinite(step) or problem.transit[held, target] != end - k:
            return None
        if problem.blocked is not None and problem.blocked[min(k, n_frames - 1), held, target]:
            return None
        moves.append((k, held, target))
        transit_total += end - k
        in_transit = problem.transit_occluded(k, held, target)
        occluded_frames += in_transit + int(occ[end, target])
        cost += in_transit + step + float(occ[end, target])
        held, k = target, end + 1
    return ViewPath(views.copy(), cost, occluded_frames, len(moves), transit_total, tuple(moves))


def evaluate_path(
    views: np.ndarray,
    occluded: np.ndarray,
    reachable: np.ndarray,
    start: int,
    move_cost: np.ndarray,
    transit_frames: np.ndarray | None = None,
    move_penalty: float = 1.0,
    transit_views: np.ndarray | None = None,
    blocked: np.ndarray | None = None,
) -> ViewPath:
    """The cost of a path views (K,) (0-based, −1 in transit) under the oracle's model (module
    docstring); ValueError if it is not a valid path (a transit of the wrong length, a move to an
    unreachable view or a forbidden move)."""
    path = walk_path(
        views, path_problem(occluded, reachable, start, move_cost, transit_frames, move_penalty, transit_views, blocked)
    )
    if path is None:
        raise ValueError("not a valid path for these moves and transit frames")
    return path


def oracle_path(
    occluded: np.ndarray,
    reachable: np.ndarray,
    start: int,
    move_cost: np.ndarray,
    transit_frames: np.ndarray | None = None,
    move_penalty: float = 1.0,
    transit_views: np.ndarray | None = None,
    blocked: np.ndarray | None = None,
    transit_cost: np.ndarray | None = None,
) -> ViewPath:
    """The optimal path with the future known: min occluded frames + λ · Σ move_cost.

    occluded: (K, N) bool per frame and view; reachable: (N,) bool; start: 0-based view held
    before frame 0; move_cost: (N, N) ≥ 0 per move (e.g. `move_count_cost`, joint distance in
    rad; inf forbids); transit_frames: (N, N) int frames in transit per move (None: all 0);
    move_penalty: λ ≥ 0; transit_views: (N, N, D) int, the view judged at each transit frame of
    each move, −1 counted occluded (None: every transit frame occluded); blocked: (K, N, N) bool,
    moves that may not start at frame k (a swept volume meeting that frame's occupied voxels);
    transit_cost: (K, N, N) the problem's `PathProblem.transit_cost_table` when already computed
    (it does not depend on ``blocked``: a caller planning again with more moves blocked reuses it).
    Ties: fewest moves, then staying, then the lowest view.

    Dynamic programming over C[r, j], the best cost of frames 0..r−1 ending on view j (row 0: the
    start, cost 0): C[r, j] = occ[r−1, j] + min_i C[r−1−d_ij, i] + o_ij(r−1−d_ij) + λ c_ij, with
    o_ij(k) the occluded transit frames of the move leaving at frame k (d_ij without
    transit_views), the diagonal (d = o = c = 0) being "stay". O(K · N² · D) time for the transit
    table, then one (N, N) gather per frame; O(K · N²) memory."""
    problem = path_problem(occluded, reachable, start, move_cost, transit_frames, move_penalty, transit_views, blocked)
    occ, n_frames, n = problem.occluded, problem.occluded.shape[0], problem.occluded.shape[1]
    best = np.full((n_frames + 1, n), np.inf)
    moves = np.zeros((n_frames + 1, n), dtype=np.int64)
    came_from = np.zeros((n_frames + 1, n), dtype=np.int64)
    best[0, problem.start] = 0.0
    in_transit = problem.transit_cost_table() if transit_cost is None else transit_cost  # [k, i, j]: leaving at k
    if in_transit.shape != (n_frames, n, n):
        raise ValueError(f"transit_cost: expected ({n_frames}, {n}, {n}), got {in_transit.shape}")
    allowed = np.isfinite(problem.move_cost) & problem.holdable[None, :]
    blocked = problem.blocked if problem.blocked is not None else np.zeros((1, 1, 1), dtype=bool)
    _fill_path_table(
        best,
        moves,
        came_from,
        np.ascontiguousarray(occ),
        np.ascontiguousarray(problem.transit),
        np.ascontiguousarray(in_transit, dtype=np.float64),
        np.ascontiguousarray(problem.move_cost),
        np.ascontiguousarray(allowed),
        np.ascontiguousarray(blocked),
        problem.blocked is not None,
    )
    big = np.iinfo(np.int64).max // 4
    final = best[n_frames]
    near = final <= final.min() + 1e-9 * (1.0 + abs(final.min()))
    j = int(np.argmin(np.where(near, moves[n_frames], big)))
    views = np.full(n_frames, -1, dtype=np.int64)
    r = n_frames
    while r > 0:
        i = int(came_from[r, j])
        views[r - 1] = j
        r = r - 1 - int(problem.transit[i, j])  # a stay has no transit: one row back
        j = i
    path = walk_path(views, problem)
    assert path is not None and abs(path.cost - final.min()) <= 1e-6 * (1.0 + abs(path.cost))
    return path


@njit(cache=True)
def _fill_path_table(best, moves, came_from, occ, transit, in_transit, move_cost, allowed, blocked, use_blocked):
    """`oracle_path`'s recursion, rows 1..K of best, moves, came_from (K + 1, N) in place: per frame
    and view j, the lowest cost over the views i it is reached from (a move leaving at row
    r − 1 − d_ij, or staying), ties to the fewest moves, then staying, then the lowest i. A loop
    over (N, N) per frame: the numpy version's dozen gathers per frame cost 10× more."""
    n_frames, n = occ.shape
    big = np.iinfo(np.int64).max // 4
    total = np.empty(n)
    n_moves = np.empty(n, dtype=np.int64)
    for r in range(1, n_frames + 1):
        for j in range(n):
            lowest = np.inf
            for i in range(n):
                row = r - 1 - transit[i, j]
                total[i] = np.inf
                if not allowed[i, j] or row < 0:
                    continue
                if use_blocked and blocked[row, i, j]:
                    continue
                total[i] = best[row, i] + (in_transit[row, i, j] + move_cost[i, j])
                n_moves[i] = moves[row, i] + (1 if i != j else 0)
                if total[i] < lowest:
                    lowest = total[i]
            if not np.isfinite(lowest):
                best[r, j] = np.inf
                moves[r, j] = 0
                came_from[r, j] = 0  # as argmax of no candidate
                continue
            tolerance = lowest + 1e-9 * (1.0 + abs(lowest))
            fewest = big
            for i in range(n):
                if np.isfinite(total[i]) and total[i] <= tolerance and n_moves[i] < fewest:
                    fewest = n_moves[i]
            choice = -1
            if np.isfinite(total[j]) and total[j] <= tolerance and n_moves[j] == fewest:
                choice = j  # staying wins a tie
            else:
                for i in range(n):
                    if np.isfinite(total[i]) and total[i] <= tolerance and n_moves[i] == fewest:
                        choice = i
                        break
            best[r, j] = lowest + occ[r - 1, j]
            moves[r, j] = n_moves[choice]
            came_from[r, j] = choice
