"""The UR10's protective stop along its path: how far a movej goes once a stop is asked for.

A movej is straight in joint space, q(s) = q_a + s·Δq with s: 0 → 1 (`planner.cell.motion_timing`),
so a stop along the path (IEC 60204-1 stop category 2: braked by the drives, the path kept) is a
fall of ṡ to 0. How fast it falls is bounded by the arm's safety system, which we take as the
worst case it allows:

* **Reaction.** Braking starts at most 24 ms after the stop is asked for (UR10/CB3 user manual,
  "Safety": "the safety system monitors that the braking initiates within 24 ms").
* **Deceleration.** Each joint's speed is monitored to stay below the ramp from its maximum
  normal-mode speed to 0 in 500 ms (the same section), i.e. a joint decelerates at least at
  v_max,j / 0.5 s: 4.19 rad/s² for base and shoulder, 6.28 rad/s² for the elbow and wrists, three
  to four times movej's default 1.4 rad/s² (so a stop ends sooner than the move's own
  deceleration would). Along the path every joint brakes together: s̈ = −min_j (v_max,j / 0.5 s) / |Δq_j|
  over the joints that move, the slowest-braking joint's bound.

So from (s₀, ṡ₀) the arm goes on at ṡ₀ for the reaction time, then decelerates at that s̈ to rest:
Δs = ṡ₀·t_r + ṡ₀² / (2 s̈) (``braking_distance``), sampled per frame by ``braking_progress``. The
stopping times this gives (≈ 0.1–0.3 s from a dome move's peak speed) are of the order of the
category-0 stopping times UR publishes for a CB3 arm at full speed and reach (UR5/CB3 manual,
appendix A: 0.16–0.53 s; the UR10's are not in the material here). What triggers a stop and
what happens after it is the arm stepper's (`planner.tracking.arm_stepper`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planner.cell.motion_timing import UR10_MAX_JOINT_SPEED

UR10_STOP_REACTION_S = 0.024  # s, the most the UR10 (CB3) safety system allows before braking starts
UR10_STOP_RAMP_S = 0.5  # s, the monitored ramp from a joint's maximum speed to 0


@dataclass(frozen=True)
class StopModel:
    """The arm's protective stop (module docstring). speed: (6,) rad/s, the joints' maximum speeds
    the ramp starts from; reaction_s: s before braking starts; ramp_s: s of the ramp from maximum
    speed to 0 (each joint decelerates at speed / ramp_s, rad/s²)."""

    speed: np.ndarray = field(default_factory=lambda: UR10_MAX_JOINT_SPEED.copy())
    reaction_s: float = UR10_STOP_REACTION_S
    ramp_s: float = UR10_STOP_RAMP_S

    def __post_init__(self) -> None:
        speed = np.array(self.speed, dtype=np.float64).reshape(-1)
        if speed.shape != (6,) or not np.all(np.isfinite(speed)) or np.any(speed <= 0):
            raise ValueError(f"StopModel.speed: expected 6 positive joint speeds (rad/s), got {self.speed!r}")
        if not math.isfinite(self.reaction_s) or self.reaction_s < 0:
            raise ValueError(f"StopModel.reaction_s: expected a non-negative time (s), got {self.reaction_s!r}")
        if not math.isfinite(self.ramp_s) or self.ramp_s <= 0:
            raise ValueError(f"StopModel.ramp_s: expected a positive time (s), got {self.ramp_s!r}")
        speed.setflags(write=False)
        object.__setattr__(self, "speed", speed)

    def path_deceleration(self, delta: np.ndarray) -> float:
        """s̈ (1/s², > 0) the path brakes at for the movej of joint motion ``delta`` (6,) rad: the
        slowest joint's bound, min_j (speed_j / ramp_s) / |Δq_j|; inf when nothing moves."""
        moving = np.abs(np.asarray(delta, dtype=np.float64).reshape(6)) > 1e-12
        if not moving.any():
            return math.inf
        return float(np.min(self.speed[moving] / self.ramp_s / np.abs(np.asarray(delta)[moving])))

    def braking_distance(self, rate: float, delta: np.ndarray) -> float:
        """Δs the path goes on from ṡ = ``rate`` (1/s, ≥ 0) until at rest: ṡ·t_r + ṡ² / (2 s̈)."""
        decel = self.path_deceleration(delta)
        return float(rate) * self.reaction_s + (0.0 if math.isinf(decel) else float(rate) ** 2 / (2.0 * decel))

    def braking_progress(self, progress: float, rate: float, delta: np.ndarray, rate_hz: float) -> np.ndarray:
        """(n,) s at the n frames after a stop asked for at s = ``progress`` with ṡ = ``rate`` (1/s):
        at 1/rate_hz, 2/rate_hz, … s; the last is the frame the arm is at rest by, at s =
        progress + `braking_distance` (capped at 1, the move's end). Empty when already at rest."""
        rate = max(float(rate), 0.0)
        if rate == 0.0:
            return np.zeros(0)
        decel = self.path_deceleration(delta)
        stop_time = self.reaction_s + (0.0 if math.isinf(decel) else rate / decel)
        n = max(int(math.ceil(stop_time * rate_hz - 1e-9)), 1)
        t = np.minimum(np.arange(1, n + 1) / float(rate_hz), stop_time)
        braking = np.maximum(t - self.reaction_s, 0.0)
        s = progress + rate * t - (0.0 if math.isinf(decel) else 0.5 * decel) * braking * braking
        return np.minimum(s, 1.0)
