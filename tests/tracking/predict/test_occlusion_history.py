"""The per-view occlusion history (planner.tracking.predict.occlusion_history): its recurrence,
its start, its forgetting; and the predictive policy leaving for a view the recent work left
alone rather than for one it keeps occluding."""

import math

import numpy as np
import pytest
from frames import frames_with, reachable
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.tracking.policies import PolicySettings, run_policy
from planner.tracking.predict.occlusion_history import OcclusionHistory


def test_the_share_is_the_recurrence_with_its_start_corrected():
    history = OcclusionHistory(3, memory_s=1.0, rate_hz=10.0)
    assert history.shares().tolist() == [0.0, 0.0, 0.0]
    a = 1.0 - math.exp(-0.1)
    rows = [[True, False, True], [True, False, False], [False, False, True]]
    total, weight = np.zeros(3), 0.0
    for row in rows:
        history.observe(np.array(row))
        total = (1 - a) * total + a * np.array(row, float)
        weight = (1 - a) * weight + a
    assert history.shares() == pytest.approx(total / weight)
    history.observe(np.ones(3, bool))
    assert history.frames == 4
    # one frame alone is its own mean: not pulled towards 0 by the empty start
    alone = OcclusionHistory(2, 60.0, 30.0)
    alone.observe(np.array([True, False]))
    assert alone.shares().tolist() == [1.0, 0.0]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=200), st.floats(0.1, 30.0))
def test_shares_stay_in_the_unit_interval_and_a_constant_is_itself(frames, memory_s):
    history = OcclusionHistory(2, memory_s, 30.0)
    for occluded in frames:
        history.observe(np.array([occluded, True]))
        shares = history.shares()
        assert 0.0 <= shares[0] <= 1.0 + 1e-12
        assert shares[1] == pytest.approx(1.0)


def test_the_past_is_forgotten_over_the_memory():
    history = OcclusionHistory(1, memory_s=2.0, rate_hz=30.0)
    for _ in range(600):  # 20 s occluded …
        history.observe(np.array([True]))
    for _ in range(60):  # … then 2 s free: e^(−1) of the old weight left
        history.observe(np.array([False]))
    assert history.shares()[0] == pytest.approx(math.exp(-1.0), rel=1e-3)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="memory_s"):
        OcclusionHistory(3, 0.0, 30.0)
    with pytest.raises(ValueError, match="rate_hz"):
        OcclusionHistory(3, 1.0, float("nan"))
    with pytest.raises(ValueError, match=r"expected \(3,\)"):
        OcclusionHistory(3, 1.0, 30.0).observe(np.zeros(4, bool))


def test_predictive_leaves_for_the_view_the_recent_work_left_alone(base_frame):
    """The work occludes, one after another for 1 s in every 2 s, the views predictive itself
    goes to when it loses the one it holds (found by running it: the start, then each view it
    fled to). Without the history it keeps fleeing among them; with it, after a cycle it goes
    to a view the work never touched and stays there."""
    held = reachable(base_frame)[0]
    nothing = lambda n: [np.zeros((0, 3))] * n  # noqa: E731 - no voxels to track: the counts alone decide

    def rows_for(busy: list[int]) -> list[list[int]]:
        return [row for _ in range(6) for v in busy for row in [[v]] * 30 + [[]] * 30]

    def run(busy: list[int], history_s: float = 0.0):
        rows = rows_for(busy)
        settings = PolicySettings(hazard=None, tracks=True, history_s=history_s)
        return run_policy("predictive", frames_with(base_frame, rows), held, settings, nothing(len(rows)))

    busy = [held]
    for _ in range(6):  # the views it flees to, until it flees to no new one
        fled = [to for _, _, to, _ in run(busy).moves if to not in busy]
        if not fled:
            break
        busy.append(fled[0])
    assert len(busy) >= 3
    without, remembering = run(busy), run(busy, history_s=20.0)
    assert remembering.occluded.sum() < 0.5 * without.occluded.sum()
    assert len(remembering.moves) < len(without.moves)
    assert remembering.held[-1] not in busy  # it settled on an untouched view


@pytest.mark.parametrize(("leave", "goes"), [(0.0, True), (0.4, True), (0.6, False), (1.0, False)])
def test_a_free_view_the_recent_work_occluded_is_left_from_its_leave_share(base_frame, leave, goes):
    """The held view was occluded for the first 30 of 60 frames (its share 0.5), no other view
    ever: free and unthreatened now, predictive weighs leaving it only from ``history_leave`` ≤
    its share, and then leaves (the recent work left the others alone)."""
    from planner.tracking.policies import predictive_chooser

    held = reachable(base_frame)[0]
    frames = frames_with(base_frame, [[held]] * 30 + [[]] * 31)
    settings = PolicySettings(hazard=None, tracks=True, history_s=20.0, history_horizon_s=30.0, history_leave=leave)
    choose = predictive_chooser(frames, [np.zeros((0, 3))] * 61, settings)
    chosen = choose(60, held, 10.0)
    assert (chosen != held) == goes
    if goes:
        assert frames.frames[60].kinematics.reachable[chosen]
