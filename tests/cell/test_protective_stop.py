"""The UR10's protective stop along the path: the path's deceleration from the joints' ramps, the
braking distance, the per-frame braking, and the safety system's speed bound it keeps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.cell.motion_timing import UR10_MAX_JOINT_SPEED
from planner.cell.protective_stop import UR10_STOP_RAMP_S, UR10_STOP_REACTION_S, StopModel


def test_the_path_brakes_at_the_slowest_joints_ramp():
    delta = np.array([0.5, -1.0, 0.0, 0.2, 0.0, 0.0])  # rad
    # base 2.094 / 0.5 / 0.5 = 8.38, shoulder 2.094 / 0.5 / 1.0 = 4.19, wrist 1 3.142 / 0.5 / 0.2 = 31.4
    assert StopModel().path_deceleration(delta) == pytest.approx(math.radians(120) / 0.5 / 1.0)
    assert StopModel().path_deceleration(np.zeros(6)) == math.inf


def test_braking_distance_and_frames_by_hand():
    stop = StopModel()
    delta = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    decel = math.radians(120) / 0.5  # 4.189 1/s² along the path (Δq = 1 rad)
    rate = 1.0  # 1/s: the shoulder at 1 rad/s
    expected = rate * 0.024 + rate**2 / (2 * decel)
    assert stop.braking_distance(rate, delta) == pytest.approx(expected)
    s = stop.braking_progress(0.3, rate, delta, 30.0)
    stop_time = 0.024 + rate / decel  # 0.263 s: 8 frames at 30 Hz
    assert len(s) == math.ceil(stop_time * 30.0)
    t1 = 1 / 30
    assert s[0] == pytest.approx(0.3 + rate * t1 - 0.5 * decel * (t1 - 0.024) ** 2)
    assert s[-1] == pytest.approx(0.3 + expected)
    assert np.all(np.diff(s) > 0)
    assert stop.braking_progress(0.95, rate, delta, 30.0)[-1] == 1.0  # capped at the move's end
    assert len(stop.braking_progress(0.3, 0.0, delta, 30.0)) == 0  # at rest: nothing to brake


@settings(max_examples=60, deadline=None)
@given(
    delta=st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6).filter(lambda d: max(map(abs, d)) > 1e-3),
    share=st.floats(0.01, 1.0),
    progress=st.floats(0.0, 0.9),
)
def test_every_joint_keeps_under_the_safety_systems_ramp_while_braking(delta, share, progress):
    """From any speed within the joints' limits, each joint's speed over each frame of the
    braking stays under its ramp from maximum speed to 0 in 0.5 s (after the 24 ms reaction),
    and the arm is at rest within the reaction plus the ramp."""
    stop, delta = StopModel(), np.array(delta)
    rate = share * float(np.min(UR10_MAX_JOINT_SPEED[np.abs(delta) > 1e-12] / np.abs(delta[np.abs(delta) > 1e-12])))
    s = np.r_[progress, stop.braking_progress(progress, rate, delta, 30.0)]
    if s[-1] >= 1.0:
        return  # capped: the move ends while braking
    assert len(s) - 1 <= math.ceil((UR10_STOP_REACTION_S + UR10_STOP_RAMP_S) * 30.0)
    frame_start = np.arange(len(s) - 1) / 30.0
    speeds = np.abs(np.diff(s))[:, None] * 30.0 * np.abs(delta)[None, :]  # (n, 6) rad/s, a frame's mean
    bound = UR10_MAX_JOINT_SPEED[None, :] * np.clip(1.0 - (frame_start[:, None] - UR10_STOP_REACTION_S) / 0.5, 0, 1)
    assert np.all(speeds <= bound + 1e-9)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("reaction_s", -0.1, "reaction_s: expected a non-negative time"),
        ("ramp_s", 0.0, "ramp_s: expected a positive time"),
        ("ramp_s", math.nan, "ramp_s: expected a positive time"),
        ("speed", np.ones(5), "speed: expected 6 positive joint speeds"),
    ],
)
def test_bad_stop_models_are_one_line_errors(field, value, message):
    with pytest.raises(ValueError, match=message):
        StopModel(**{field: value})
