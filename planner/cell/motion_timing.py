"""UR10 joint trajectories between dome views: limits, movej-like timing, CSV and ROS 2 bag export.

One module for both consumers: the ROS-bag trajectory export and real-time tracking. The camera
follows the arm, so a plan of views becomes a UR10 joint trajectory: the
views' configurations (``ViewKinematics.joints``, (N, 6) rad, URDF joint order) are the
waypoints, and this module times the moves between them.

Joint order and names (URDF, ``JOINT_NAMES``): shoulder_pan, shoulder_lift, elbow, wrist_1,
wrist_2, wrist_3, i.e. UR's base, shoulder, elbow, wrist 1, wrist 2, wrist 3.

Limits (``UR10_LIMITS``; all joints in rad, rad/s, rad/s²)
---------------------------------------------------------
* **Speed.** Universal Robots' published maximum joint speeds for the UR10 (CB3): base and
  shoulder 120 °/s (2.094 rad/s), elbow and the three wrists 180 °/s (3.142 rad/s). Source: UR10
  User Manual, UR10/CB3, technical specifications, as transcribed with that citation in UR's own
  ``Universal_Robots_ROS2_Description`` (config/ur10/joint_limits.yaml: "UR10 User Manual,
  Universal Robots, UR10/CB3, Version 3.13"). The URDF of example-robot-data carries older,
  different values (2.16, 2.16, 3.15, 3.2, 3.2, 3.2 rad/s); they are not used.
* **Acceleration: assumed.** UR publishes no joint acceleration limit (the same UR file: "acceleration
  limits are not publicly available"). We use 1.4 rad/s² (80.2 °/s²) for every joint: the default
  leading-axis joint acceleration ``a`` of URScript's ``movej(q, a=1.4, v=1.05, t=0, r=0)`` (URScript
  manual), i.e. what a UR controller does when a program does not say otherwise. It is a default,
  not a hardware maximum; ``JointLimits.scaled(accel=...)`` changes it. With it a joint reaches its
  speed limit only on moves longer than v²/a: 3.13 rad (base, shoulder), 7.05 rad (elbow, wrists),
  so moves between dome views are triangular (acceleration-bound; the speeds do not bind).
* **Position.** ±2π (±360°) for every joint (UR10 technical specifications; the same UR file).
  Note: the elbow of the URDF and of ``planner.cell.robot`` is limited to ±π (the upper arm is in the
  way beyond); the elbow is never wrapped here (below), so a move whose ends are within ±π stays
  within ±π.

Timing (``move_duration``, ``time_path``)
----------------------------------------
* **Rest-to-rest, synchronised, straight in joint space (as movej).** A move from q_a to q_b is
  q(t) = q_a + s(t) Δq with one normalised profile s: 0 → 1 shared by every joint, so all joints
  start and stop together and the path is the straight segment in joint space. s is the
  time-optimal trapezoid under ṡ ≤ ṡ_max = min_j v_j / |Δq_j| and s̈ ≤ s̈_max = min_j a_j / |Δq_j|
  (joints that do not move impose nothing): accelerate at s̈_max to ṡ_max, cruise, decelerate;
  triangular (no cruise, peak ṡ = √s̈_max) when ṡ_max² ≥ s̈_max, i.e. the move is too short to
  reach the speed limit. Duration T = 1/ṡ_max + ṡ_max/s̈_max (trapezoid) or 2/√s̈_max (triangle).
  The slowest joint sets it: joint j moves at |Δq_j| ṡ ≤ v_j and accelerates at |Δq_j| s̈ ≤ a_j,
  with equality for the binding joint(s) (the "leading axis" of movej). T is the shortest duration
  of a synchronised straight-line move; a joint on its own could be faster.
* **Short way round.** Per joint Δq_j = q_b,j − q_a,j, wrapped to (-π, π] for the joints of
  ``planner.cell.robot.WRAPPED_JOINTS`` (every joint but the elbow), exactly as
  ``planner.cell.robot.joint_distance`` measures a move: such a joint reaches either representation of an
  angle, so the arm turns the short way and ends on the representation q_a + Δq, which may differ
  from the given q_b by a multiple of 2π (same pose). Exception: when the short way would leave
  the ±2π position range, the joint turns the other way round (Δq_j ∓ 2π, the only motion within
  the limits); then the move is longer than joint_distance says. The elbow moves by the plain
  difference (it cannot pass through ±π).
* **Paths** (``time_path``): consecutive rest-to-rest moves, the arm stopping at every waypoint and
  resting ``dwell_s`` at every intermediate one (not at the first or last). Each waypoint's
  positions are the representation actually reached (above), so ``Trajectory.positions`` is
  continuous; its FK equals that of the given waypoint.
* **Sampling** (``sample``): t = 0, 1/rate, 2/rate, … plus the end time if it is not on the grid,
  so the last sample is the final configuration at rest. Default 125 Hz, the CB3 controller's
  real-time interface rate.

Export
------
* ``write_csv``: one comment line with units, one header line (``time_s``, the six joint names
  = positions in rad, the six ``<joint>_velocity`` = rad/s), one row per sample; numbers written
  with Python's shortest round-trip repr, so reading back gives the same float64 values.
* ``write_ros2_bag``: a rosbag2 folder (sqlite3 storage, rosbag2 format version 8, the oldest
  that ``rosbags`` 0.11.9 writes; message types from its ROS 2 Humble typestore) with one
  ``trajectory_msgs/msg/JointTrajectory`` on ``topic`` (default the UR ROS 2 driver's
  ``/scaled_joint_trajectory_controller/joint_trajectory``): header stamp 0 ("start now" for
  ros2_control's joint_trajectory_controller), the six joint names, one point per sample with
  positions, velocities and time_from_start (ns resolution; the first point, t = 0, is the start
  configuration: the arm must already be there). Not checked against a ROS installation here.
* **Atomic.** The CSV goes through ``planner.base.checked_files.write_atomic`` (temporary file in the same
  folder, fsync, rename). The bag is written in full into a hidden temporary folder next to the
  target, fsynced, then renamed into place; replacing an existing bag (``overwrite=True``) moves
  the old one aside first and deletes it only after the new one is in place (so there is a
  moment with no bag at the path, never a partial one). Only a folder holding a
  ``metadata.yaml`` is ever replaced. Bad output paths raise ``planner.base.errors.InputError``
  with one line naming the path.
"""

from __future__ import annotations

import functools
import math
import os
import re
import shutil
import sqlite3
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.base.checked_files import write_atomic, write_failed
from planner.base.errors import InputError
from planner.cell.robot import WRAPPED_JOINTS, wrap_to_pi

#: URDF joint names, in the order of every (…, 6) joint array.
JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)

#: (6,) rad/s, UR10 (CB3) maximum joint speeds: base, shoulder 120 °/s; elbow, wrists 180 °/s.
UR10_MAX_JOINT_SPEED = np.radians([120.0, 120.0, 180.0, 180.0, 180.0, 180.0])
UR10_MAX_JOINT_SPEED.setflags(write=False)
#: (6,) rad/s², assumed: URScript movej's default joint acceleration a = 1.4 rad/s² (no official maximum).
UR10_JOINT_ACCELERATION = np.full(6, 1.4)
UR10_JOINT_ACCELERATION.setflags(write=False)
#: (6,) rad, UR10 joint position range ±360° for every joint.
UR10_POSITION_LOWER = np.full(6, -2.0 * np.pi)
UR10_POSITION_LOWER.setflags(write=False)
UR10_POSITION_UPPER = np.full(6, 2.0 * np.pi)
UR10_POSITION_UPPER.setflags(write=False)

#: Default sampling rate (Hz): the CB3 real-time interface rate.
TRAJECTORY_RATE_HZ = 125.0
DEFAULT_TOPIC = "/scaled_joint_trajectory_controller/joint_trajectory"
TRAJECTORY_MSGTYPE = "trajectory_msgs/msg/JointTrajectory"
BAG_VERSION = 8  # rosbag2 metadata version (rosbags 0.11.9 writes 8 or 9)

_POSITION_SLACK = 1e-9  # rad, rounding allowance on the position limits
_ROS_NAME = re.compile(r"^/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


def _joint_vector(value, name: str, positive: bool = False) -> np.ndarray:
    """A read-only finite (6,) float64 copy of ``value`` (positive entries if ``positive``)."""
    try:
        vector = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected 6 numbers, got {value!r}") from None
    if vector.shape != (6,) or not np.all(np.isfinite(vector)) or (positive and np.any(vector <= 0.0)):
        kind = "6 positive finite numbers" if positive else "6 finite numbers"
        raise ValueError(f"{name}: expected {kind}, got {value!r}")
    vector.setflags(write=False)
    return vector


def _positive_factor(value, name: str) -> float:
    try:
        factor = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a positive number, got {value!r}") from None
    if not math.isfinite(factor) or factor <= 0.0:
        raise ValueError(f"{name}: expected a positive number, got {value!r}")
    return factor


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Per-joint kinematic limits, URDF joint order.

    speed: (6,) rad/s, maximum |q̇|.
    acceleration: (6,) rad/s², maximum |q̈|.
    lower, upper: (6,) rad, position range.
    Arrays are stored as read-only copies.
    """

    speed: np.ndarray
    acceleration: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed", _joint_vector(self.speed, "speed", positive=True))
        object.__setattr__(self, "acceleration", _joint_vector(self.acceleration, "acceleration", positive=True))
        object.__setattr__(self, "lower", _joint_vector(self.lower, "lower"))
        object.__setattr__(self, "upper", _joint_vector(self.upper, "upper"))
        if np.any(self.upper - self.lower < 2.0 * np.pi):
            # A wrapped joint needs both representations of some angles to take the short way.
            raise ValueError("lower, upper: expected ranges at least 2π wide (rad)")

    def scaled(self, speed: float = 1.0, accel: float = 1.0) -> JointLimits:
        """These limits with the speeds × ``speed`` and the accelerations × ``accel``.

        speed: in (0, 1], a fraction of the maximum speeds (above 1 would exceed UR's maximum).
        accel: > 0 (the default acceleration is UR's default, not a maximum, so > 1 is allowed).
        """
        speed = _positive_factor(speed, "speed")
        accel = _positive_factor(accel, "accel")
        if speed > 1.0:
            raise ValueError(f"speed: expected a factor in (0, 1] of the maximum joint speeds, got {speed}")
        return JointLimits(self.speed * speed, self.acceleration * accel, self.lower, self.upper)

    def within(self, q) -> bool:
        """True if q (6,) rad lies within [lower, upper] (1e-9 rad slack for rounding)."""
        q = np.asarray(q, dtype=np.float64)
        return bool(np.all(q >= self.lower - _POSITION_SLACK) and np.all(q <= self.upper + _POSITION_SLACK))


#: The UR10 (CB3): published speeds and position range, assumed acceleration (module docstring).
UR10_LIMITS = JointLimits(UR10_MAX_JOINT_SPEED, UR10_JOINT_ACCELERATION, UR10_POSITION_LOWER, UR10_POSITION_UPPER)


def _configuration(q, name: str, limits: JointLimits) -> np.ndarray:
    """A finite (6,) float64 copy of q (rad), checked against the position limits."""
    vector = np.array(_joint_vector(q, name))
    if not limits.within(vector):
        raise ValueError(f"{name}: outside the joint position limits: {vector.tolist()} rad")
    return vector


def move_delta(q_from, q_to, limits: JointLimits = UR10_LIMITS) -> np.ndarray:
    """(6,) rad: the joint motion from ``q_from`` to ``q_to`` (both (6,) rad, within the limits).

    Wrapped joints (``WRAPPED_JOINTS``) take the short way, Δ in (-π, π], unless that leaves the
    position range, then the other way round (Δ ∓ 2π); the elbow moves by the plain difference.
    The arm ends at q_from + Δ, the representation of q_to it reaches (same pose).
    """
    q_a = _configuration(q_from, "q_from", limits)
    q_b = _configuration(q_to, "q_to", limits)
    return _move_delta(q_a, q_b, limits)


def move_deltas(q_from: np.ndarray, q_to: np.ndarray, limits: JointLimits = UR10_LIMITS) -> np.ndarray:
    """(P, 6) rad: `move_delta` of each row of q_from, q_to (P, 6) rad, at once."""
    q_a = np.asarray(q_from, dtype=np.float64).reshape(-1, 6)
    q_b = np.asarray(q_to, dtype=np.float64).reshape(-1, 6)
    for name, q in (("q_from", q_a), ("q_to", q_b)):
        if q.shape != q_a.shape or not np.all(np.isfinite(q)) or not limits.within(q):
            raise ValueError(f"{name}: expected finite (P, 6) joint positions within the limits (rad)")
    return _move_delta(q_a, q_b, limits)


def _move_delta(q_a: np.ndarray, q_b: np.ndarray, limits: JointLimits) -> np.ndarray:
    delta = q_b - q_a
    delta = np.where(WRAPPED_JOINTS, wrap_to_pi(delta), delta)
    end = q_a + delta
    outside = (end > limits.upper + _POSITION_SLACK) | (end < limits.lower - _POSITION_SLACK)
    # Only a wrapped joint can end outside (the elbow ends at q_b): turn it the other way round.
    delta = np.where(outside, delta - np.sign(delta) * 2.0 * np.pi, delta)
    return delta


def segment_timings(deltas: np.ndarray, limits: JointLimits) -> tuple[np.ndarray, np.ndarray]:
    """(durations T (P,), acceleration times t_a (P,)) in s of the synchronised trapezoids for
    moves Δ (P, 6) rad: per move ṡ_max = min_j v_j / |Δ_j| and s̈_max = min_j a_j / |Δ_j| over its
    moving joints; a triangle (t_a = T / 2 = 1 / √s̈_max) when ṡ_max² ≥ s̈_max, else
    T = 1 / ṡ_max + t_a with t_a = ṡ_max / s̈_max; (0, 0) for a move of zero length."""
    distance = np.abs(np.asarray(deltas, dtype=np.float64).reshape(-1, 6))
    moving = distance > 0.0
    with np.errstate(divide="ignore"):
        rate_max = np.where(moving, limits.speed / distance, np.inf).min(axis=1)  # 1/s, max ṡ
        accel_max = np.where(moving, limits.acceleration / distance, np.inf).min(axis=1)  # 1/s², max s̈
    still = ~moving.any(axis=1)
    triangle = rate_max * rate_max >= accel_max  # the speed limit is never reached
    safe_accel = np.where(still, 1.0, accel_max)
    safe_rate = np.where(still, 1.0, rate_max)
    accel_time = np.where(triangle, 1.0 / np.sqrt(safe_accel), safe_rate / safe_accel)
    total = np.where(triangle, 2.0 * accel_time, 1.0 / safe_rate + accel_time)
    return np.where(still, 0.0, total), np.where(still, 0.0, accel_time)


def _segment_timing(delta: np.ndarray, limits: JointLimits) -> tuple[float, float]:
    """(duration T, acceleration time t_a) in s of the synchronised trapezoid for a move Δ (6,) rad
    (`segment_timings` of one move). t_a = T / 2 for a triangle; (0, 0) for a move of zero length."""
    total, accel_time = segment_timings(delta, limits)
    return float(total[0]), float(accel_time[0])


def rest_to_rest_moves(deltas: np.ndarray, limits: JointLimits = UR10_LIMITS) -> list[Trajectory]:
    """The single moves from 0 by Δ (P, 6) rad, at once: each equal to ``time_path([0, Δ_p])``
    (the representation reached ``_move_delta(0, Δ_p)``, its trapezoid by `segment_timings`),
    without time_path's per-call checks — Δ are differences of configurations within the limits."""
    deltas = np.asarray(deltas, dtype=np.float64).reshape(-1, 6)
    reached = _move_delta(np.zeros_like(deltas), deltas, limits)
    totals, accel_times = segment_timings(reached, limits)
    zero = np.zeros(6)
    return [
        Trajectory(np.array([0.0, total]), np.stack([zero, end]), np.zeros(1), np.array([accel]))
        for end, total, accel in zip(reached, totals, accel_times, strict=True)
    ]


def sample_moves(moves: Sequence[Trajectory], counts: np.ndarray, rate_hz: float) -> np.ndarray:
    """(Σ counts, 6) rad: rest-to-rest single moves from 0 (`rest_to_rest_moves`) sampled at
    0, 1/rate, … (counts[p] samples of move p), stacked in order — each block equal to
    ``moves[p].sample_many(np.arange(counts[p]) / rate_hz)``."""
    counts = np.asarray(counts, dtype=np.int64)
    owner = np.repeat(np.arange(len(moves)), counts)
    starts = np.cumsum(counts) - counts
    ts = (np.arange(int(counts.sum())) - starts[owner]) / float(rate_hz)
    totals = np.array([m.times[1] for m in moves])[owner]
    accel_times = np.array([m.accel_times[0] for m in moves])[owner]
    ends = np.array([m.positions[1] for m in moves]).reshape(-1, 6)[owner]
    progress, _ = _profile(np.clip(ts, 0.0, totals), totals, accel_times)
    return progress[:, None] * ends


def move_progress(move: Trajectory, ts) -> tuple[np.ndarray, np.ndarray]:
    """A single rest-to-rest move's normalised progress along its joint path at times ts (M,) s:
    (s (M,) ∈ [0, 1], ṡ (M,) 1/s), q(t) = positions[0] + s·(positions[1] − positions[0])."""
    if move.n_waypoints != 2:
        raise ValueError(f"move_progress: expected a single move (2 waypoints), got {move.n_waypoints}")
    ts = np.asarray(ts, dtype=np.float64).reshape(-1)
    total = np.full(len(ts), move.times[1] - move.departures[0])
    tau = np.clip(ts - move.departures[0], 0.0, total)
    return _profile(tau, total, np.full(len(ts), move.accel_times[0]))


def move_duration(q_from, q_to, limits: JointLimits = UR10_LIMITS) -> float:
    """Duration (s) of the synchronised rest-to-rest move from ``q_from`` to ``q_to`` ((6,) rad).

    Wrapped joints take the short way (`move_delta`); 0.0 when the configurations coincide.
    """
    q_a = _configuration(q_from, "q_from", limits)
    q_b = _configuration(q_to, "q_to", limits)
    return _segment_timing(_move_delta(q_a, q_b, limits), limits)[0]


def _read_only(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=np.float64)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A timed joint path through K waypoints, rest-to-rest synchronised trapezoids between them.

    times: (K,) s, arrival at each waypoint; times[0] = 0, the start. ``duration`` = times[-1].
    positions: (K, 6) rad, the configuration at each waypoint (the representations reached: see
        "Short way round"); consecutive rows differ by the move, not by whole turns.
    departures: (K - 1,) s, when the move from waypoint k to k + 1 starts (times[k] plus the dwell).
    accel_times: (K - 1,) s, each move's acceleration (= deceleration) time t_a; the move k takes
        T_k = times[k + 1] − departures[k], t_a = T_k / 2 for a triangle, 0 for a zero-length move.
    Before 0 the arm is at positions[0], after ``duration`` at positions[-1], at rest.
    Build with `time_path`; arrays are read-only copies.
    """

    times: np.ndarray
    positions: np.ndarray
    departures: np.ndarray
    accel_times: np.ndarray

    def __post_init__(self) -> None:
        for name in ("times", "positions", "departures", "accel_times"):
            object.__setattr__(self, name, _read_only(getattr(self, name)))
        k = len(self.times)
        if (
            k < 1
            or self.times.shape != (k,)
            or self.positions.shape != (k, 6)
            or self.departures.shape != (k - 1,)
            or self.accel_times.shape != (k - 1,)
        ):
            raise ValueError(
                "Trajectory: expected times (K,), positions (K, 6), departures and accel_times (K - 1,); got "
                f"{self.times.shape}, {self.positions.shape}, {self.departures.shape}, {self.accel_times.shape}"
            )
        durations = self.times[1:] - self.departures
        if (
            not all(np.all(np.isfinite(a)) for a in (self.times, self.positions, self.departures, self.accel_times))
            or self.times[0] != 0.0
            or np.any(self.departures < self.times[:-1])
            or np.any(durations < 0.0)
            or np.any(self.accel_times < 0.0)
            or np.any(self.accel_times > 0.5 * durations * (1.0 + 1e-12))
        ):
            raise ValueError("Trajectory: times must start at 0 and each move fit 0 ≤ 2 t_a ≤ T between its stops")

    @property
    def n_waypoints(self) -> int:
        return len(self.times)

    @property
    def duration(self) -> float:
        """Total time (s), start to rest at the last waypoint."""
        return float(self.times[-1])

    def sample(self, t: float) -> np.ndarray:
        """(6,) rad: the joint positions at time t (s)."""
        return self.sample_many(np.array([float(t)]))[0]

    def sample_many(self, ts) -> np.ndarray:
        """(M, 6) rad: the joint positions at times ts (M,) s."""
        return self._evaluate(ts)[0]

    def velocity(self, t: float) -> np.ndarray:
        """(6,) rad/s: the joint velocities at time t (s)."""
        return self.velocity_many(np.array([float(t)]))[0]

    def velocity_many(self, ts) -> np.ndarray:
        """(M, 6) rad/s: the joint velocities at times ts (M,) s."""
        return self._evaluate(ts)[1]

    def _evaluate(self, ts) -> tuple[np.ndarray, np.ndarray]:
        """Positions (M, 6) rad and velocities (M, 6) rad/s at ts (M,) s."""
        ts = np.asarray(ts, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(ts)):
            raise ValueError("Trajectory: expected finite sample times (s)")
        if self.n_waypoints == 1:
            return np.repeat(self.positions, len(ts), axis=0), np.zeros((len(ts), 6))
        # The move under way at t: the last one departed by t (the first before it starts).
        segment = np.clip(np.searchsorted(self.departures, ts, side="right") - 1, 0, self.n_waypoints - 2)
        total = (self.times[1:] - self.departures)[segment]  # T (M,)
        accel_time = self.accel_times[segment]
        tau = np.clip(ts - self.departures[segment], 0.0, total)
        progress, rate = _profile(tau, total, accel_time)
        start = self.positions[segment]
        delta = self.positions[segment + 1] - start
        return start + progress[:, None] * delta, rate[:, None] * delta


def _profile(tau: np.ndarray, total: np.ndarray, accel_time: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised trapezoid s(τ) ∈ [0, 1] and ṡ(τ) (1/s) at τ ∈ [0, T] (all (M,), s).

    Peak rate r = 1 / (T − t_a) (the area under ṡ is 1), s̈ = r / t_a. T = 0 (no motion): s = 1, ṡ = 0.
    """
    moving = total > 0.0
    safe_total = np.where(moving, total, 1.0)
    safe_accel = np.where(moving, accel_time, 0.5)
    peak = 1.0 / (safe_total - safe_accel)
    accel = peak / safe_accel
    remaining = safe_total - tau
    rising = tau < safe_accel
    falling = remaining < safe_accel
    progress = np.where(
        rising,
        0.5 * accel * tau * tau,
        np.where(falling, 1.0 - 0.5 * accel * remaining * remaining, peak * (tau - 0.5 * safe_accel)),
    )
    rate = np.where(rising, accel * tau, np.where(falling, accel * remaining, peak))
    return np.where(moving, progress, 1.0), np.where(moving, rate, 0.0)


def time_path(waypoints, limits: JointLimits = UR10_LIMITS, dwell_s: float = 0.0, not_before=None) -> Trajectory:
    """Time a path of waypoints (K, 6) rad (K ≥ 1, within the limits) as rest-to-rest moves.

    Each move is the synchronised trapezoid of `move_duration` (short way round for the wrapped
    joints); the arm rests ``dwell_s`` (s, ≥ 0) at every intermediate waypoint. not_before: (K−1,)
    s, the earliest departure of each move (when it was decided, in tracking): the arm leaves
    waypoint k at max(arrival + dwell, not_before[k]). Returns the `Trajectory`; its positions are
    the representations reached (FK equal to the waypoints').
    """
    try:
        path = np.array(waypoints, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("waypoints: expected a (K, 6) array of joint positions (rad)") from None
    if path.ndim != 2 or path.shape[1] != 6 or len(path) < 1 or not np.all(np.isfinite(path)):
        raise ValueError(f"waypoints: expected a finite (K, 6) array (rad), K ≥ 1; got shape {path.shape}")
    for index, q in enumerate(path):
        if not limits.within(q):
            raise ValueError(f"waypoints[{index}]: outside the joint position limits: {q.tolist()} rad")
    dwell = float(dwell_s)
    if not math.isfinite(dwell) or dwell < 0.0:
        raise ValueError(f"dwell_s: expected a finite number ≥ 0 (s), got {dwell_s!r}")
    n = len(path)
    earliest = np.zeros(max(n - 1, 0)) if not_before is None else np.asarray(not_before, dtype=np.float64)
    if earliest.shape != (max(n - 1, 0),) or not np.all(np.isfinite(earliest)):
        raise ValueError(f"not_before: expected {max(n - 1, 0)} finite departure times (s), got {earliest.shape}")
    positions = np.empty_like(path)
    positions[0] = path[0]
    times = np.zeros(n)
    departures = np.zeros(n - 1)
    accel_times = np.zeros(n - 1)
    for k in range(n - 1):
        departures[k] = max(times[k] + (dwell if k > 0 else 0.0), float(earliest[k]))
        delta = _move_delta(positions[k], path[k + 1], limits)
        positions[k + 1] = positions[k] + delta
        total, accel_times[k] = _segment_timing(delta, limits)
        times[k + 1] = departures[k] + total
    return Trajectory(times=times, positions=positions, departures=departures, accel_times=accel_times)


def sample(trajectory: Trajectory, rate_hz: float = TRAJECTORY_RATE_HZ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample a trajectory at ``rate_hz`` (Hz, > 0): (times (M,) s, q (M, 6) rad, qd (M, 6) rad/s).

    times = 0, 1/rate, 2/rate, … ≤ duration, plus the duration itself when it is more than 1 µs
    past the last grid time (so the last sample is the final configuration, at rest).
    """
    rate = float(rate_hz)
    if not math.isfinite(rate) or rate <= 0.0:
        raise ValueError(f"rate_hz: expected a positive number (Hz), got {rate_hz!r}")
    duration = trajectory.duration
    count = int(math.floor(duration * rate + 1e-9)) + 1
    times = np.arange(count) / rate
    if duration - times[-1] > 1e-6:
        times = np.append(times, duration)
    q, qd = trajectory._evaluate(times)
    return times, q, qd


# -- export -------------------------------------------------------------------------------------


def _csv_text(times: np.ndarray, q: np.ndarray, qd: np.ndarray) -> str:
    header = ["time_s", *JOINT_NAMES, *(f"{name}_velocity" for name in JOINT_NAMES)]
    lines = [
        "# UR10 joint trajectory: time_s in s; <joint> positions in rad; <joint>_velocity in rad/s",
        ",".join(header),
    ]
    rows = (np.column_stack([times, q, qd]) + 0.0).tolist()  # + 0.0: no "-0.0" in the file
    lines.extend(",".join(map(repr, row)) for row in rows)
    return "\n".join(lines) + "\n"


def _check_parent(path: Path, what: str) -> None:
    """InputError naming ``path`` when its nearest existing ancestor is not a folder."""
    for ancestor in path.parents:
        if ancestor.exists():
            if not ancestor.is_dir():
                raise InputError(f"{path}: cannot write the {what} ({ancestor} is not a folder)")
            return


def write_csv(path: Path | str, trajectory: Trajectory, rate_hz: float = TRAJECTORY_RATE_HZ) -> None:
    """Write the samples of `sample` (trajectory, rate_hz) to a CSV file, atomically.

    Line 1: a ``#`` comment with the units; line 2: the header ``time_s``, the six joint names
    (positions, rad), the six ``<joint>_velocity`` (rad/s); then one row per sample. Read back with
    ``numpy.loadtxt(path, delimiter=",", skiprows=2)``. Raises InputError naming the path when
    it is a directory or cannot be written.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a directory; expected a CSV file path")
    _check_parent(path, "CSV file")
    times, q, qd = sample(trajectory, rate_hz)
    write_atomic(path, _csv_text(times, q, qd).encode("utf-8"))  # WriteError: "<path>: write failed: ..."


@functools.lru_cache(maxsize=1)
def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _duration_msg(seconds: float):
    from rosbags.typesys.stores.ros2_humble import builtin_interfaces__msg__Duration as Duration

    sec, nanosec = divmod(int(round(seconds * 1e9)), 1_000_000_000)
    return Duration(sec=sec, nanosec=nanosec)


def trajectory_message(trajectory: Trajectory, rate_hz: float = TRAJECTORY_RATE_HZ):
    """The ``trajectory_msgs/msg/JointTrajectory`` (rosbags ROS 2 Humble class) of the samples.

    Header stamp 0 ("start now"), frame_id empty, ``JOINT_NAMES``, one point per sample of
    `sample`: positions (6,) rad, velocities (6,) rad/s, no accelerations or efforts,
    time_from_start rounded to the ns.
    """
    from rosbags.typesys.stores.ros2_humble import builtin_interfaces__msg__Time as Time
    from rosbags.typesys.stores.ros2_humble import std_msgs__msg__Header as Header
    from rosbags.typesys.stores.ros2_humble import trajectory_msgs__msg__JointTrajectory as JointTrajectory
    from rosbags.typesys.stores.ros2_humble import trajectory_msgs__msg__JointTrajectoryPoint as Point

    times, q, qd = sample(trajectory, rate_hz)
    empty = np.zeros(0, dtype=np.float64)
    points = [
        Point(
            positions=np.array(q_k),
            velocities=np.array(qd_k),
            accelerations=empty,
            effort=empty,
            time_from_start=_duration_msg(float(t)),
        )
        for t, q_k, qd_k in zip(times, q, qd, strict=True)
    ]
    header = Header(stamp=Time(sec=0, nanosec=0), frame_id="")
    return JointTrajectory(header=header, joint_names=list(JOINT_NAMES), points=points)


def stop_message():
    """The ``trajectory_msgs/msg/JointTrajectory`` that stops the arm: ``JOINT_NAMES`` and no points
    (a joint_trajectory_controller told an empty trajectory on its topic drops what it was doing
    and holds where it is). Header stamp 0."""
    from rosbags.typesys.stores.ros2_humble import builtin_interfaces__msg__Time as Time
    from rosbags.typesys.stores.ros2_humble import std_msgs__msg__Header as Header
    from rosbags.typesys.stores.ros2_humble import trajectory_msgs__msg__JointTrajectory as JointTrajectory

    header = Header(stamp=Time(sec=0, nanosec=0), frame_id="")
    return JointTrajectory(header=header, joint_names=list(JOINT_NAMES), points=[])


def check_bag_place(path: Path | str, overwrite: bool = False) -> Path:
    """`write_ros2_bag`'s checks of ``path``, for before any work: InputError naming it unless
    nothing is there (or, with ``overwrite``, a ROS 2 bag folder) and its nearest existing
    ancestor is a folder."""
    path = Path(path)
    _check_bag_target(path, overwrite)
    _check_parent(path, "ROS 2 bag")
    return path


def _check_bag_target(path: Path, overwrite: bool) -> None:
    if not path.exists() and not path.is_symlink():
        return
    if not overwrite:
        raise InputError(f"{path}: already exists; pass overwrite=True to replace the bag")
    if path.is_symlink() or not path.is_dir():
        raise InputError(f"{path}: exists and is not a ROS 2 bag folder; not replacing it")
    if not (path / "metadata.yaml").is_file():
        raise InputError(f"{path}: is a folder without metadata.yaml (not a ROS 2 bag); not replacing it")


def _fsync_tree(folder: Path) -> None:
    """fsync every file of ``folder`` and the folder itself (so the rename publishes complete data)."""
    for item in folder.iterdir():
        if item.is_file():
            fd = os.open(item, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
    _fsync_dir(folder)


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _publish_folder(new: Path, target: Path, staging: Path) -> None:
    """Rename the complete folder ``new`` to ``target``; an existing target is moved into
    ``staging`` first (deleted with it) and restored if the rename fails."""
    old = None
    if target.exists():
        old = staging / "previous"
        os.rename(target, old)
    try:
        os.rename(new, target)
    except BaseException:
        if old is not None:
            os.rename(old, target)
        raise
    _fsync_dir(target.parent)


def write_ros2_bag(
    path: Path | str,
    trajectory: Trajectory,
    topic: str = DEFAULT_TOPIC,
    rate_hz: float = TRAJECTORY_RATE_HZ,
    overwrite: bool = False,
    timestamp_ns: int | None = None,
) -> None:
    """Write a ROS 2 bag folder at ``path`` holding one JointTrajectory message, atomically.

    topic: ROS topic name (default the UR driver's scaled joint trajectory controller).
    rate_hz: sampling rate of the points (Hz), see `sample` and `trajectory_message`.
    overwrite: replace an existing bag folder (one holding metadata.yaml; nothing else is replaced).
    timestamp_ns: the message's record time in the bag (ns since the epoch); default now.
    Raises InputError naming the path when it exists (without overwrite), is not a bag folder, or
    cannot be written; no partial bag is ever left at ``path``.
    """
    from rosbags.rosbag2 import Writer

    path = Path(path)
    if not _ROS_NAME.match(topic):
        raise InputError(f"topic {topic!r}: expected a ROS name such as {DEFAULT_TOPIC}")
    check_bag_place(path, overwrite)
    typestore = _typestore()
    data = typestore.serialize_cdr(trajectory_message(trajectory, rate_hz), TRAJECTORY_MSGTYPE)
    stamp = time.time_ns() if timestamp_ns is None else int(timestamp_ns)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    except OSError as error:
        raise write_failed(path, error) from None
    try:
        bag = staging / path.name  # the storage file is named after the folder: <name>/<name>.db3
        with Writer(bag, version=BAG_VERSION) as writer:
            connection = writer.add_connection(topic, TRAJECTORY_MSGTYPE, typestore=typestore)
            writer.write(connection, stamp, data)
        _fsync_tree(bag)
        _publish_folder(bag, path, staging)
    except (OSError, sqlite3.Error) as error:
        raise write_failed(path, error) from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
