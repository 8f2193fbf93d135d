"""The oracle (planner.tracking.oracle_path) against its definition by exhaustion (every path
of a tiny instance) and against the naive baselines: never moving, and moving reactively."""

import itertools
from math import radians

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.core.dome import build_dome
from planner.tracking.oracle_path import (
    ViewPath,
    evaluate_path,
    move_count_cost,
    oracle_path,
    path_problem,
    transit_frames_of,
    walk_path,
)

DOME = build_dome(np.array([0.1, -0.2, 0.03]), (0.0, 0.0, 1.0), 0.7, radians(45), 2)


def brute_force_path(
    occluded, reachable, start, move_cost, transit_frames=None, move_penalty=1.0, transit_views=None, blocked=None
) -> ViewPath:
    """The oracle's definition: every assignment of a view or −1 (transit) to each frame, (N+1)^K
    of them; the valid one of least cost, then fewest moves. Tiny K and N only."""
    problem = path_problem(occluded, reachable, start, move_cost, transit_frames, move_penalty, transit_views, blocked)
    n_frames, n = problem.occluded.shape
    assert (n + 1) ** n_frames <= 2_000_000, "too many paths to enumerate"
    best: ViewPath | None = None
    for views in itertools.product(range(-1, n), repeat=n_frames):
        path = walk_path(np.array(views, dtype=np.int64), problem)
        if path is not None and (
            best is None or path.cost < best.cost - 1e-9 or (path.cost <= best.cost + 1e-9 and path.moves < best.moves)
        ):
            best = path
    assert best is not None  # staying on the start is always valid
    return best


def stay_path(occluded, start) -> np.ndarray:
    """(K,) int64: the camera never moves."""
    return np.full(len(np.asarray(occluded)), int(start), dtype=np.int64)


def greedy_path(occluded, reachable, start, move_cost, transit_frames=None) -> np.ndarray:
    """(K,) int64 (−1 in transit): the reactive baseline. Whenever the held view is occluded at
    frame k, move to the free reachable view of least move cost at frame k (ties: lowest view),
    if any and if the move arrives by the last frame; otherwise stay."""
    occ = np.asarray(occluded, dtype=bool)
    n_frames, n = occ.shape
    cost = np.asarray(move_cost, dtype=np.float64)
    transit = np.zeros((n, n), dtype=np.int64) if transit_frames is None else np.asarray(transit_frames)
    holdable = np.asarray(reachable, dtype=bool).copy()
    holdable[start] = True
    views = np.full(n_frames, -1, dtype=np.int64)
    held, k = int(start), 0
    while k < n_frames:
        if occ[k, held]:
            free = holdable & ~occ[k] & np.isfinite(cost[held]) & (k + transit[held] < n_frames)
            free[held] = False
            if free.any():
                target = int(np.argmin(np.where(free, cost[held], np.inf)))
                arrive = k + int(transit[held, target])
                views[k:arrive] = -1
                views[arrive] = held = target
                k = arrive + 1
                continue
        views[k] = held
        k += 1
    return views


@st.composite
def instances(draw, max_frames=5, max_views=5, max_transit=2):
    k = draw(st.integers(1, max_frames))
    n = draw(st.integers(1, max_views))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    occluded = rng.random((k, n)) < draw(st.sampled_from([0.2, 0.5, 0.8]))
    reachable = rng.random(n) < 0.8
    start = int(rng.integers(n))
    cost = np.round(rng.uniform(0.0, 3.0, (n, n)), 2) if draw(st.booleans()) else move_count_cost(n)
    transit = rng.integers(0, max_transit + 1, (n, n)) if draw(st.booleans()) else None
    lam = draw(st.sampled_from([0.0, 0.25, 0.5, 1.0, 2.5]))
    return occluded, reachable, start, cost, transit, lam


@settings(max_examples=150, deadline=None)
@given(instances())
def test_oracle_equals_brute_force(instance):
    occluded, reachable, start, cost, transit, lam = instance
    oracle = oracle_path(occluded, reachable, start, cost, transit, lam)
    brute = brute_force_path(occluded, reachable, start, cost, transit, lam)
    assert oracle.cost == pytest.approx(brute.cost, abs=1e-9)
    assert oracle.moves <= brute.moves or oracle.cost < brute.cost - 1e-9
    again = evaluate_path(oracle.views, occluded, reachable, start, cost, transit, lam)
    assert again.cost == pytest.approx(oracle.cost) and again.occluded_frames == oracle.occluded_frames
    assert oracle.cost == pytest.approx(oracle.occluded_frames + lam * sum(cost[i, j] for _, i, j in oracle.move_list))


@settings(max_examples=150, deadline=None)
@given(instances(), st.integers(0, 2**32 - 1))
def test_oracle_equals_brute_force_when_transit_frames_are_judged_by_view(instance, seed):
    occluded, reachable, start, cost, transit, lam = instance
    n = occluded.shape[1]
    rng = np.random.default_rng(seed)
    views = rng.integers(-1, n, (n, n, 3))  # −1: counted occluded
    blocked = rng.random((len(occluded), n, n)) < 0.3  # unsafe moves, per start frame
    oracle = oracle_path(occluded, reachable, start, cost, transit, lam, views, blocked)
    brute = brute_force_path(occluded, reachable, start, cost, transit, lam, views, blocked)
    assert oracle.cost == pytest.approx(brute.cost, abs=1e-9)
    again = evaluate_path(oracle.views, occluded, reachable, start, cost, transit, lam, views, blocked)
    assert again.cost == pytest.approx(oracle.cost) and again.occluded_frames == oracle.occluded_frames
    # never worse than counting every transit frame occluded; never better than with no move blocked
    assert oracle.cost <= oracle_path(occluded, reachable, start, cost, transit, lam, None, blocked).cost + 1e-9
    assert oracle.cost >= oracle_path(occluded, reachable, start, cost, transit, lam, views).cost - 1e-9
    # the transit table computed once (without ``blocked``: it does not depend on it) gives the same path
    table = path_problem(occluded, reachable, start, cost, transit, lam, views).transit_cost_table()
    reused = oracle_path(occluded, reachable, start, cost, transit, lam, views, blocked, table)
    assert reused.views.tolist() == oracle.views.tolist() and reused.cost == oracle.cost
    with pytest.raises(ValueError, match="transit_cost"):
        oracle_path(occluded, reachable, start, cost, transit, lam, views, blocked, table[:-1])


@settings(max_examples=150, deadline=None)
@given(instances(), st.integers(0, 2**32 - 1))
def test_the_transit_table_is_every_moves_occluded_transit_frames(instance, seed):
    # the table (runs of a view summed by differences of per-view counts) against the frames counted one by one
    occluded, reachable, start, cost, transit, lam = instance
    n, n_frames = occluded.shape[1], len(occluded)
    rng = np.random.default_rng(seed)
    longest = 0 if transit is None else int(np.max(transit, initial=0))
    views = rng.integers(-1, n, (n, n, longest + 1))
    repeat = rng.random(views[..., 1:].shape) < 0.5  # runs of one view, as a real move's
    views[..., 1:][repeat] = views[..., :-1][repeat]
    problem = path_problem(occluded, reachable, start, cost, transit, lam, views)
    table = problem.transit_cost_table()
    assert table.shape == (n_frames, n, n)
    for k, i, j in np.ndindex(table.shape):  # a frame past the end, or on view N (−1), counts occluded
        on = problem.transit_views[i, j, : problem.transit[i, j]]
        frames = k + np.arange(len(on))
        expected = sum(f >= n_frames or v == n or bool(occluded[f, v]) for f, v in zip(frames, on, strict=True))
        assert table[k, i, j] == expected


def test_a_transit_frame_over_a_free_view_is_not_occluded():
    # View 0 is occluded on frames 0-2; the move 0 → 1 takes 2 frames and passes over view 2 (free).
    occluded = np.array([[1, 1, 0], [1, 1, 0], [1, 0, 0], [0, 0, 0]], dtype=bool)
    cost, transit = move_count_cost(3), np.array([[0, 2, 2], [2, 0, 2], [2, 2, 0]])
    over = np.full((3, 3, 2), -1)
    over[0, 1] = [0, 2]  # the frame of departure on view 0, then nearest view 2
    path = oracle_path(occluded, np.array([True, True, False]), 0, cost, transit, 0.0, over)
    assert path.views.tolist() == [-1, -1, 1, 1] and path.occluded_frames == 1  # only the departure frame
    counted = oracle_path(occluded, np.array([True, True, False]), 0, cost, transit, 0.0)
    assert counted.occluded_frames == 2  # the old model: both transit frames counted occluded
    with pytest.raises(ValueError, match="transit_views"):
        oracle_path(occluded, np.ones(3, bool), 0, cost, transit, 0.0, np.zeros((3, 3, 1), int))


@settings(max_examples=100, deadline=None)
@given(instances(max_frames=40, max_views=12, max_transit=3))
def test_oracle_never_has_more_occluded_frames_than_stay_or_greedy(instance):
    occluded, reachable, start, cost, transit, _ = instance
    oracle = oracle_path(occluded, reachable, start, cost, transit, 0.0)
    for baseline in (stay_path(occluded, start), greedy_path(occluded, reachable, start, cost, transit)):
        other = evaluate_path(baseline, occluded, reachable, start, cost, transit, 0.0)
        assert oracle.occluded_frames <= other.occluded_frames


def test_oracle_looks_ahead_where_greedy_does_not():
    # View 0 (start) is occluded from frame 0; view 1 is nearest and free now, occluded later; view 2 always free.
    occluded = np.array([[1, 0, 0], [1, 1, 0], [1, 1, 0], [1, 1, 0]], dtype=bool)
    cost = np.array([[0, 1, 2], [1, 0, 1], [2, 1, 0]], dtype=float)
    reachable = np.ones(3, dtype=bool)
    greedy = evaluate_path(greedy_path(occluded, reachable, 0, cost), occluded, reachable, 0, cost, None, 1.0)
    assert greedy.views.tolist() == [1, 2, 2, 2] and greedy.moves == 2
    oracle = oracle_path(occluded, reachable, 0, cost, None, 1.0)
    assert oracle.views.tolist() == [2, 2, 2, 2] and oracle.cost == 2.0 and oracle.occluded_frames == 0
    # With 2 transit frames for the long move 0 → 2 and λ = 0: via view 1, no frame in transit.
    transit = np.where(cost > 1, 2, 0)
    slow = oracle_path(occluded, reachable, 0, cost, transit, 0.0)
    assert slow.occluded_frames == 0 and slow.views.tolist() == [1, 2, 2, 2] and slow.transit_frames == 0
    # With every move 2 frames long: in transit on frames 0–1, on view 2 from frame 2.
    slower = oracle_path(occluded, reachable, 0, cost, 2 * (1 - np.eye(3, dtype=int)), 0.0)
    assert slower.views.tolist() == [-1, -1, 2, 2] and slower.occluded_frames == 2 and slower.transit_frames == 2
    # An unreachable view is never held.
    assert 2 not in oracle_path(occluded, np.array([True, True, False]), 0, cost, None, 0.0).views.tolist()


def test_staying_wins_ties_and_invalid_paths_are_rejected():
    occluded = np.array([[1, 0], [1, 0], [0, 0]], dtype=bool)
    cost, transit = move_count_cost(2), np.array([[0, 2], [2, 0]])
    path = oracle_path(occluded, np.ones(2, bool), 0, cost, transit, 0.0)  # move: 2 transit frames = staying
    assert path.views.tolist() == [0, 0, 0] and path.moves == 0 and path.occluded_frames == 2
    with pytest.raises(ValueError):
        evaluate_path(np.array([-1, 1, 1]), occluded, np.ones(2, bool), 0, cost, transit, 0.0)  # transit too short
    with pytest.raises(ValueError):
        evaluate_path(np.array([0, -1, -1]), occluded, np.ones(2, bool), 0, cost, transit, 0.0)  # never arrives
    assert transit_frames_of(np.array([[0.0, 0.5], [0.02, 0.0]]), 30.0).tolist() == [[0, 15], [1, 0]]


def test_oracle_is_fast_on_a_long_sequence():
    rng = np.random.default_rng(0)
    occluded = rng.random((3000, DOME.n_views)) < 0.3
    angles = DOME.geodesic_angles()
    path = oracle_path(occluded, np.ones(DOME.n_views, bool), 0, angles, transit_frames_of(angles, 10.0), 0.5)
    assert len(path.views) == 3000 and path.occluded_frames < 0.3 * 3000
