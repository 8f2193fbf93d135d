"""Tracking that looks ahead and moves the arm in real time (the paper's future work, sec. 8).

The paper's dynamic experiment teleports the camera: at frame k it holds the view chosen at frame
k − 1. Here the camera follows the UR10's joint trajectory (`planner.motion`: synchronised
trapezoids at the UR10's joint limits): a move decided at frame k leaves then and arrives
`move_duration` later; until it arrives the camera is *in transit*, its actual pose interpolated
from the joint trajectory, and whether the target is occluded in the camera is judged by the
occlusion of the facet nearest to the camera's actual direction from the target (the issue's
"at least by the occlusion of the nearest facet"). A policy decides only while the arm is at rest.

Policies (`POLICIES`):

* ``paper`` — eq. 15 on every frame at rest (as `planner.sequence_tracking`, but with real motion).
* ``hysteresis`` — eq. 15's choice is taken only when the held view is occluded, or when its
  P_total beats the held view's by more than ``margin``; and not before ``dwell_s`` at rest.
* ``predictive`` (with hysteresis) — two predictors look ahead: the occluders inside the dome
  are tracked as clusters at constant velocity (`planner.foresight.OcclusionPredictor`), and the
  moving fronts of the occupied space around it are extrapolated onto the dome
  (`planner.fronts`, from the watch region of `planner.watch`: it sees a hand before it enters).
  The camera leaves a free view only when it is *threatened*: predicted occluded within
  ``threat_s`` by the tracks, or by ≥ ``threat_voxels`` front voxels, or with a learned hazard
  ≥ ``hazard_threshold`` (`planner.hazard`: where the occupied space is relative to the view's
  line of sight, fitted on the benchmark's tuning seeds). Then (and when the held
  view is occluded) staying and eq. 15's best candidates are scored by the frames the target
  would be visible over the transit and the dwell, in transit on the move's own facets
  (`predictive_chooser`; a hazardous candidate counts occluded from ``hazard_from_s`` on); a
  move is taken when it wins by more than ``gain_frames`` frames (ties: staying, then eq. 15's
  order).
* ``oracle`` — dynamic programming over the whole sequence with the future known
  (`planner.foresight.oracle_path` in this module's model of a moving camera, `Transits.tables`;
  unsafe moves blocked per frame): the lower bound on occluded frames + λ · moves.

Metrics per run (`Run.metrics`): the fraction of frames with the target occluded in the camera,
moves, camera path length (m, the camera's positions along the joint trajectory), joint travel
(rad, Σ of each move's joint distance), frames in transit, and planning ms per frame.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.errors import InputError
from planner.fronts import FrontSettings
from planner.hazard import HazardModel
from planner.motion import UR10_LIMITS, JointLimits, Trajectory, move_delta, move_duration, time_path
from planner.objective import Weights
from planner.sequence_tracking import SequenceFrames, move_reason, occluded_views
from planner.tracking import next_view
from planner.watch import WATCH_VOXEL

POLICIES = ("paper", "hysteresis", "predictive", "oracle")
ORACLE_REPLANS = 50


@functools.lru_cache(maxsize=1)
def shipped_hazard_model() -> HazardModel | None:
    """The hazard model shipped in datasets/models/hazard.json (`benchmarks/fit_hazard.py`), or None
    where there is none (predictive then goes by the fronts alone)."""
    from planner.hazard import SHIPPED_MODEL, load_hazard_model

    return load_hazard_model(SHIPPED_MODEL) if SHIPPED_MODEL.is_file() else None


@dataclass(frozen=True)
class PolicySettings:
    """weights, m0: eq. 15's; dwell_s: s at rest before a hysteresis move; margin: P_total gain a
    hysteresis move needs when the held view is free; horizon_s: the prediction's reach;
    gain_frames: predicted visible frames a predictive move must win by; move_penalty: the
    oracle's λ (occluded frames a move is worth); limits: the UR10's joint limits;
    prediction_step_s: the spacing of the predicted times; candidates: eq. 15's best views a
    predictive choice weighs against staying; fronts: the moving fronts' settings; threat_s: s, how
    soon a predicted occlusion of the held view makes a predictive policy weigh leaving it;
    threat_voxels: front voxels on the held view that make such a threat (2 cm voxels); tracks:
    the cluster tracks too; hazard: the learned hazard (`planner.hazard`; default the shipped
    model, None: none); hazard_threshold: the probability that makes a view threatened;
    hazard_from_s: s, from when a threatened view counts as occluded in the scoring."""

    weights: Weights = field(default_factory=Weights.paper)
    m0: int = 3
    dwell_s: float = 0.5
    margin: float = 0.05
    horizon_s: float = 1.0
    gain_frames: int = 3
    move_penalty: float = 3.0
    limits: JointLimits = UR10_LIMITS
    prediction_step_s: float = 0.1
    candidates: int = 12
    fronts: FrontSettings = field(default_factory=FrontSettings)
    threat_s: float = 0.2
    threat_voxels: int = 8
    tracks: bool = False
    hazard: HazardModel | None = field(default_factory=shipped_hazard_model)
    hazard_threshold: float = 0.6
    hazard_from_s: float = 0.2


@dataclass(frozen=True, eq=False)
class Run:
    """One policy through one sequence from one start (0-based views, frames 0..K−1).

    held: (K,) the view the camera is on at each frame, −1 in transit; camera_view: (K,) the facet
    nearest to the camera's actual direction; occluded: (K,) the target occluded in the camera
    (that facet occluded in the frame); moves: (frame decided, from, to, duration s); plan_ms: (K,)
    ms the policy took at each frame: choosing at rest, watching in transit (NaN if it does not);
    camera_positions_in_world: (K, 3) m, where the camera is at each frame (the view's position at
    rest, FK in transit)."""

    policy: str
    start: int
    rate_hz: float
    held: np.ndarray
    camera_view: np.ndarray
    occluded: np.ndarray
    moves: tuple[tuple[int, int, int, float], ...]
    path_m: float
    joint_rad: float
    plan_ms: np.ndarray
    collisions: int = -1  # moves that met occupied voxels, leaving (paper) or on the way; −1: not checked
    camera_positions_in_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    contacts: int = -1  # frames in transit whose arm motion met that frame's occupied voxels; −1: not checked

    def trajectory(self, joints: np.ndarray, limits: JointLimits = UR10_LIMITS) -> Trajectory:
        """The run's UR10 joint trajectory (`planner.motion.time_path`): from the start through each
        move's target (``joints``: (N, 6) rad per view), each move leaving at the frame it was
        decided — the motion the simulation's camera makes, for a robot's driver."""
        views = [self.start] + [to for _, _, to, _ in self.moves]
        decided = [k / self.rate_hz for k, _, _, _ in self.moves]
        return time_path(np.asarray(joints, dtype=np.float64)[views], limits, not_before=decided)

    def decision_records(self, joints: np.ndarray) -> list[dict]:
        """One record per frame for JSON Lines (`dnbv track --policy/--live --decisions`), as
        `planner.sequence_tracking.decision_records` with the policy and the moving arm: the
        policy, the start, the stamp (s, frame / rate), the frame, the view held at rest (1-based;
        None in transit), the view the arm is on or heading to (the target of a move leaving at
        this frame or under way; a detour's first view), the facet nearest the camera, that
        view's six UR10 joints (``joints``: (N, 6) rad per view), whether the target is occluded
        in the camera, and the reason: stay / held view occluded / better view / in transit."""
        joints = np.asarray(joints, dtype=np.float64)
        leaving = {k: to for k, _, to, _ in self.moves}
        records, heading = [], self.start
        for k in range(len(self.held)):
            held = int(self.held[k])
            if held >= 0:
                heading = leaving.get(k, held)
            records.append(
                {
                    "policy": self.policy,
                    "start": self.start + 1,
                    "stamp": k / self.rate_hz,
                    "frame": k,
                    "held": held + 1 if held >= 0 else None,
                    "view": heading + 1,
                    "camera_view": int(self.camera_view[k]) + 1,
                    "joints": [float(q) for q in joints[heading]],
                    "occluded": bool(self.occluded[k]),
                    "reason": move_reason(held, heading, bool(self.occluded[k])) if held >= 0 else "in transit",
                }
            )
        return records

    def metrics(self) -> dict:
        k = len(self.held)
        decided = self.plan_ms[self.held >= 0]  # the frames at rest, where the policy chose
        return {
            "policy": self.policy,
            "start": self.start + 1,
            "frames": k,
            "occluded_fraction": float(self.occluded.mean()) if k else 0.0,
            "occluded_frames": int(self.occluded.sum()),
            "moves": len(self.moves),
            "path_m": self.path_m,
            "joint_rad": self.joint_rad,
            "transit_frames": int((self.held < 0).sum()),
            "collisions": self.collisions if self.collisions >= 0 else None,
            "transit_contacts": self.contacts if self.contacts >= 0 else None,
            "plan_ms_per_frame": float(np.nanmedian(decided)) if np.isfinite(decided).any() else 0.0,
            # all the policy's work over all the frames (a predictor's watching in transit included)
            "plan_ms_mean": float(np.nansum(self.plan_ms) / k) if k else 0.0,
        }


def nearest_facets(dome, positions_in_world: np.ndarray) -> np.ndarray:
    """(M,) int64: per camera position (M, 3), world, the 0-based view whose direction is nearest
    the camera's direction from the target."""
    directions = np.asarray(positions_in_world, dtype=np.float64).reshape(-1, 3) - dome.target_in_world
    directions /= np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-12)
    return np.argmax(directions @ dome.directions.T, axis=1).astype(np.int64)


def nearest_facet(dome, position_in_world: np.ndarray) -> int:
    """0-based view whose direction is nearest the camera's direction from the target."""
    return int(nearest_facets(dome, position_in_world)[0])


Chooser = Callable[[int, int, float], int]  # (frame, held view, s at rest) → target view


@dataclass(frozen=True)
class WatchingChooser:
    """A chooser that also watches every frame (``observe(k)``, called by `ArmStepper` at each
    frame before any choice): its predictors kept up to date in transit too, so a live frame never
    pays for a whole transit's catching up."""

    choose: Chooser
    observe: Callable[[int], None]

    def __call__(self, k: int, held: int, rested: float) -> int:
        return self.choose(k, held, rested)


@dataclass(frozen=True, eq=False)
class Occupancy(Sequence[np.ndarray]):
    """The occupied space of a sequence's frames, as the policies read it.

    cone: per frame the SEEN voxel centres of the dome's cone (M_k, 3) world m — what the
    occluder tracks follow (`planner.foresight`) and the swept-volume checks avoid; watch: per
    frame the watch region's occupied voxel centres (W_k, 3) world m (`planner.watch`) — what the
    fronts are read from (`planner.fronts`), or None; beyond: per frame the watch voxels not
    wholly in the cone (B_k, 3) world m, ``beyond_voxel_size`` m (`planner.live.FrameOccupancy`) —
    the sweeps' obstacles besides the cone's, or None (the cone alone). Indexing gives a frame's
    cone voxels, so a plain list of them serves where no watch region was read."""

    cone: Sequence[np.ndarray]  # a tuple offline; the live tracker's recent frames (`planner.tracker`)
    watch: Sequence[np.ndarray] | None = None
    beyond: Sequence[np.ndarray] | None = None
    beyond_voxel_size: float = WATCH_VOXEL  # m, the watch region's lattice

    def __post_init__(self) -> None:
        for name in ("watch", "beyond"):
            frames = getattr(self, name)
            if frames is not None and len(frames) != len(self.cone):
                raise ValueError(f"Occupancy: {len(frames)} {name} frames for {len(self.cone)} cone frames")

    @classmethod
    def of_frames(cls, read: Sequence) -> Occupancy:
        """From `planner.live.FrameOccupancy` of each frame, in order."""
        return cls(tuple(r.cone for r in read), tuple(r.watch for r in read), tuple(r.beyond for r in read))

    def __len__(self) -> int:
        return len(self.cone)

    def __getitem__(self, k):  # type: ignore[override]
        return self.cone[k]

    def obstacle_voxels(self, k: int, cone_voxel_size: float) -> list[tuple[np.ndarray, float]]:
        """Frame k's occupied voxels a move must not sweep through, as (centres (M, 3) world m,
        voxel size m) sets: the cone's, and where read the watch region's beyond it."""
        sets = [(self.cone[k], float(cone_voxel_size))]
        if self.beyond is not None and len(self.beyond[k]):
            sets.append((self.beyond[k], self.beyond_voxel_size))
        return sets


@dataclass(frozen=True, eq=False)
class Move:
    """One rest-to-rest move i → j of the arm (`planner.motion`'s synchronised trapezoids).

    duration: s; delta: (6,) rad, the joint motion (short way round); profile: its timing from 0
    to delta; facets: (d,) int64, d = ceil(duration · rate), the view the camera is judged on at
    each frame of the move — the frame of departure on i, then the facet nearest the camera's
    actual direction, interpolated along the joint trajectory; positions_in_world: (d, 3) m, the
    camera's actual position at those frames (FK); path_m: m the camera travels; offsets: (d, 6)
    rad, the joints' motion from i at those frames (the profile sampled)."""

    duration: float
    delta: np.ndarray
    profile: Trajectory
    facets: np.ndarray
    positions_in_world: np.ndarray
    path_m: float
    offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))


class Transits:
    """Every move's timing and the facets its camera passes over, for one cell (robot, views,
    dome) at one frame rate; each move computed once, on first use. The one model of a moving
    camera: `simulate` replays it and the oracle plans with it (`tables`)."""

    def __init__(self, robot, kinematics, dome, limits: JointLimits, rate_hz: float):
        self.robot, self.kinematics, self.dome = robot, kinematics, dome
        self.limits, self.rate_hz = limits, float(rate_hz)
        self._moves: dict[tuple[int, int], Move] = {}

    def move(self, i: int, j: int) -> Move:
        if (i, j) not in self._moves:
            q_from, q_to = self.kinematics.joints[i], self.kinematics.joints[j]
            duration = move_duration(q_from, q_to, self.limits)
            delta = move_delta(q_from, q_to, self.limits)
            profile = time_path(np.stack([np.zeros(6), delta]), self.limits)
            n_frames = int(np.ceil(duration * self.rate_hz - 1e-9)) if duration > 0 else 0
            offsets = profile.sample_many(np.arange(max(n_frames, 1)) / self.rate_hz)
            q = np.asarray(q_from, float) + offsets
            positions = np.array([self.robot.camera_pose(qk)[:3, 3] for qk in q]).reshape(-1, 3)[:n_frames]
            facets = np.concatenate([[i], nearest_facets(self.dome, positions[1:])]).astype(np.int64)[:n_frames]
            path = camera_path_length(self.robot, np.asarray(q_from, float), delta)
            self._moves[i, j] = Move(duration, delta, profile, facets, positions, path, offsets[:n_frames])
        return self._moves[i, j]

    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        """The moves over the reachable views in `planner.foresight.oracle_path`'s terms: (transit
        frames (N, N) int64, transit views (N, N, D) int64, −1 past each move's end).

        A move of d frames here is a frame at rest on i (when it is decided: ``facets[0]``), then
        d − 1 frames in transit: the DP's move of d − 1 transit frames over ``facets[1:]``, which
        the DP dates at its first transit frame, one after the simulation's decision."""
        n = self.dome.n_views
        reachable = np.flatnonzero(self.kinematics.reachable)
        moves = {(i, j): self.move(int(i), int(j)) for i in reachable for j in reachable if i != j}
        depth = max((len(m.facets) - 1 for m in moves.values()), default=1)
        frames = np.zeros((n, n), dtype=np.int64)
        views = np.full((n, n, max(depth, 1)), -1, dtype=np.int64)
        for (i, j), m in moves.items():
            frames[i, j] = len(m.facets) - 1
            views[i, j, : frames[i, j]] = m.facets[1:]
        return frames, views


_TRANSITS: dict[tuple, Transits] = {}


def transits_for(frames: SequenceFrames, limits: JointLimits) -> Transits:
    """The `Transits` of the sequence's cell at its rate (kept for the process: the benchmark's
    sequences share one cell)."""
    from planner.robot import robot_for

    first = frames.frames[0]
    kin, dome = first.kinematics, first.dome
    key = (
        first.scene.mount.key(),
        kin.joints.tobytes(),
        dome.directions.tobytes(),
        np.asarray(dome.target_in_world, float).tobytes(),
        repr(limits),
        float(frames.rate_hz),
    )
    if key not in _TRANSITS:
        if len(_TRANSITS) >= 8:
            _TRANSITS.pop(next(iter(_TRANSITS)))
        _TRANSITS[key] = Transits(robot_for(first.scene.mount), kin, dome, limits, frames.rate_hz)
    return _TRANSITS[key]


@dataclass(frozen=True, eq=False)
class ArmStep:
    """One frame of the arm under a policy (`ArmStepper.step`). held: the view it is at rest on, −1
    in transit; camera_view: the facet nearest the camera's actual direction (the view its
    occlusion is judged on); camera_position_in_world: (3,) m; joints: (6,) rad, the arm's
    configuration at the frame (the joint trajectory sampled in transit); plan_ms: ms the policy
    took at the frame — choosing at rest, watching in transit (`WatchingChooser`; NaN if it does
    not); started: (from, to, the move) when a move left at this frame, else None (to: a
    detour's first view); collided: the move made here sweeps through the frame's voxels
    (``avoid`` off only); chosen: the policy's choice at rest before the sweep check, −1 in transit;
    contact: the arm's motion since the previous frame met this frame's occupied voxels (in transit,
    or arriving: a hand came into the path of a move checked free when it left)."""

    k: int
    held: int
    camera_view: int
    camera_position_in_world: np.ndarray
    joints: np.ndarray
    plan_ms: float
    started: tuple[int, int, Move] | None = None
    collided: bool = False
    chosen: int = -1
    contact: bool = False


class ArmStepper:
    """The arm moving in real time under a policy, one frame at a time: at rest, the chooser picks
    the target; a move leaves at once and takes `move_duration`; each frame the camera is at the
    joint trajectory's pose (`Move.facets`: the departure frame on the held view, then the facet
    nearest the camera). The one model of a moving camera's frames: `simulate` over a whole
    sequence, `planner.tracker.LiveTracker` frame by frame.

    occupied: per frame the occupied voxels (`Occupancy`, or a list of SEEN cone centres (M, 3)),
    indexed by frame, or None (no sweep checks): a chosen move's swept volume is checked against
    the deciding frame's (`planner.sweep`: the links' capsules, 2 cm margin), and in transit each
    frame's motion against that frame's (`transit_contact`: counted in ``contacts``, frames). avoid:
    a colliding move is detoured through the first free intermediate view (the arm goes there
    first), or not made; else it is made. ``collisions``: the moves that met occupied voxels, when
    they left (``avoid`` off) or on the way."""

    def __init__(
        self,
        transits: Transits,
        frame,
        start: int,
        rate_hz: float,
        occupied: Sequence[np.ndarray] | None = None,
        avoid: bool = True,
    ):
        self.transits, self.frame, self.rate_hz = transits, frame, float(rate_hz)
        self.occupied, self.avoid = occupied, avoid
        self.at, self.rest_since = int(start), -np.inf  # at rest since before frame 0: no dwell to wait out
        self.move: tuple[Move, int, int] | None = None  # (the move, frame it left, to)
        self.moves: list[tuple[int, int, int, float]] = []
        self.path_m, self.joint_rad, self.collisions = 0.0, 0.0, 0
        self.contacts = 0  # frames in transit whose arm motion met that frame's occupied voxels
        self._met = False  # the move under way has met occupied voxels (counted once in collisions)

    def step(self, k: int, choose: Chooser) -> ArmStep:
        """Frame k (0, 1, … in order): the arm's motion since the last frame checked against this
        frame's voxels, arrive if the move is over, choose at rest, report the pose."""
        t = k / self.rate_hz
        contact = False
        if self.move is not None and self.occupied is not None and k > self.move[1]:
            contact = transit_contact(
                self.transits.robot, self.joints_at(k - 1), self.joints_at(k), self.occupied, k, self.frame
            )
            self.contacts += contact
            if contact and not self._met:
                self.collisions, self._met = self.collisions + 1, True
        if self.move is not None and k - self.move[1] >= len(self.move[0].facets):
            arrived, left, target = self.move
            self.at, self.rest_since, self.move = target, left / self.rate_hz + arrived.duration, None
        plan_ms, started, collided, chosen = math.nan, None, False, -1
        clock = time.perf_counter()
        if isinstance(choose, WatchingChooser):
            choose.observe(k)  # every frame, at rest or not: no frame pays for a transit's catching up
            plan_ms = (time.perf_counter() - clock) * 1e3
        if self.move is None:
            target = chosen = int(choose(k, self.at, t - self.rest_since))
            plan_ms = (time.perf_counter() - clock) * 1e3
            if target != self.at and self.occupied is not None:
                kin = self.frame.kinematics
                target, collided = _safe_target(
                    self.transits.robot, kin, self.at, target, self.occupied, k, self.frame, self.avoid
                )
                self.collisions += collided
            if target != self.at:
                made = self.transits.move(self.at, target)
                self.moves.append((k, self.at, target, made.duration))
                self.path_m += made.path_m
                self.joint_rad += float(np.linalg.norm(made.delta))
                self.move = (made, k, target)
                started = (self.at, target, made)
                self._met = bool(collided)
        joints = self.joints_at(k)
        if self.move is None or k == self.move[1]:  # at rest, or at the frame the move leaves
            position = self.frame.dome.positions_in_world[self.at]
            return ArmStep(k, self.at, self.at, position, joints, plan_ms, started, bool(collided), chosen, contact)
        under_way, left, _ = self.move
        step = k - left
        position = under_way.positions_in_world[step]
        return ArmStep(k, -1, int(under_way.facets[step]), position, joints, plan_ms, contact=contact)

    def joints_at(self, k: int) -> np.ndarray:
        """(6,) rad: the arm's configuration at frame k (≥ the last stepped frame): the joint
        trajectory of the move under way sampled there (its end once over), else the held view's."""
        q_at = np.asarray(self.frame.kinematics.joints[self.at], dtype=np.float64)
        if self.move is None:
            return q_at
        chosen, left, _ = self.move
        return q_at + chosen.profile.sample(min((k - left) / self.rate_hz, chosen.duration))


def simulate(
    frames: SequenceFrames,
    start: int,
    choose: Chooser,
    settings: PolicySettings,
    policy: str,
    occluders: Sequence[np.ndarray] | None = None,
    avoid: bool = True,
) -> Run:
    """Run the arm through the frames (`ArmStepper`) and judge each frame's occlusion at the
    camera's actual pose: the facet nearest the camera, occluded in that frame (eq. 7 at m0)."""
    first = frames.frames[0]
    arm = ArmStepper(transits_for(frames, settings.limits), first, start, frames.rate_hz, occluders, avoid)
    steps = [arm.step(k, choose) for k in range(len(frames.frames))]
    camera_view = np.array([s.camera_view for s in steps], dtype=np.int64)
    occluded = np.array([occluded_views(f, settings.m0)[v] for f, v in zip(frames.frames, camera_view, strict=True)])
    return Run(
        policy,
        int(start),
        frames.rate_hz,
        np.array([s.held for s in steps], dtype=np.int64),
        camera_view,
        occluded.astype(bool),
        tuple(arm.moves),
        arm.path_m,
        arm.joint_rad,
        np.array([s.plan_ms for s in steps]),
        arm.collisions if occluders is not None else -1,
        np.array([s.camera_position_in_world for s in steps], dtype=np.float64).reshape(-1, 3),
        arm.contacts if occluders is not None else -1,
    )


def _voxel_sets(occupied: Sequence[np.ndarray], k: int, voxel: float) -> list[tuple[np.ndarray, float]]:
    """Frame k's (centres (M, 3) world m, voxel size m) sets: the cone's SEEN voxels (a plain list
    of them: those alone) and the space beyond the cone (`Occupancy.obstacle_voxels`)."""
    return occupied.obstacle_voxels(k, voxel) if isinstance(occupied, Occupancy) else [(occupied[k], voxel)]


def _obstacles(robot, q_arm: np.ndarray, occupied: Sequence[np.ndarray], k: int, frame, sets=None) -> tuple:
    """Frame k's `planner.sweep.Obstacles` sets (`_voxel_sets`, or ``sets``), the arm at ``q_arm``
    (6,) rad self-filtered."""
    from planner.sweep import occupied_obstacles

    sets = _voxel_sets(occupied, k, frame.grid.voxel_size) if sets is None else sets
    return tuple(
        occupied_obstacles(
            centres,
            frame.dome.target_in_world,
            size,
            frame.scene.projection.target_clearance,
            robot,
            q_arm,
        )
        for centres, size in sets
    )


def move_collides(robot, kinematics, at: int, target: int, occupied: Sequence[np.ndarray], k: int, frame) -> bool:
    """Whether the move at → target's swept volume (the links' capsules) meets frame k's occupied
    voxels (`_obstacles`)."""
    from planner.sweep import sweep_collides

    obstacles = _obstacles(robot, kinematics.joints[at], occupied, k, frame)
    return sweep_collides(robot, kinematics.joints[at], kinematics.joints[target], obstacles).collides


def transit_contact(robot, q_before: np.ndarray, q_now: np.ndarray, occupied: Sequence[np.ndarray], k: int, frame):
    """Whether the arm's motion from ``q_before`` (frame k − 1's configuration, rad) to ``q_now``
    (frame k's) meets frame k's occupied voxels that frame k − 1 had too (the voxel or a face
    neighbour: `planner.fronts.fresh_voxels`), self-filtered at q_now: a move checked safe when it
    left can still meet a hand that came into its path since. Checked every frame of a move, a
    single frame's stray returns (a speck, gone the next frame) would stop the arm for nothing;
    a hand is there in both."""
    from planner.fronts import fresh_voxels
    from planner.sweep import DEFAULT_MARGIN, near_motion, sweep_collides

    voxel = frame.grid.voxel_size
    before = {size: centres for centres, size in (_voxel_sets(occupied, k - 1, voxel) if k > 0 else [])}
    lasting = [
        (centres[~fresh_voxels(centres, before.get(size, np.zeros((0, 3))), size)], size)
        for centres, size in _voxel_sets(occupied, k, voxel)
    ]
    # only what the arm could reach in one frame's motion: the obstacles' trees stay small
    reach = DEFAULT_MARGIN + 0.5 * math.sqrt(3.0) * max((size for _, size in lasting), default=voxel)
    together = np.concatenate([c for c, _ in lasting]) if lasting else np.zeros((0, 3))
    within = np.split(
        near_motion(together, robot, q_before, q_now, reach), np.cumsum([len(c) for c, _ in lasting])[:-1]
    )
    nearby = [(c[keep], size) for (c, size), keep in zip(lasting, within, strict=True) if keep.any()]
    if not nearby:
        return False  # nothing lasting within reach: no trees to build, no sweep
    obstacles = _obstacles(robot, q_now, occupied, k, frame, nearby)
    return sweep_collides(robot, q_before, q_now, obstacles).collides


def transit_meets(robot, kinematics, move: Move, i: int, k: int, occupied: Sequence[np.ndarray], frame) -> bool:
    """Whether the move from view i (``move``, leaving at frame k) meets, on some frame up to its
    arrival (over the frames ``occupied`` holds), that frame's occupied voxels (`transit_contact`):
    what `ArmStepper` would count in ``contacts`` for it."""
    q = np.asarray(kinematics.joints[i], dtype=np.float64) + np.vstack([move.offsets, move.delta])  # + the end
    last = min(len(move.facets), len(occupied) - 1 - k)  # the arrival frame, k + d, included
    return any(transit_contact(robot, q[step - 1], q[step], occupied, k + step, frame) for step in range(1, last + 1))


def _safe_target(robot, kinematics, at: int, target: int, occupied: Sequence[np.ndarray], k: int, frame, avoid: bool):
    """(the view to move to, 1 if the chosen move's sweep meets frame k's voxels else 0)."""
    from planner.sweep import detour, sweep_collides

    obstacles = _obstacles(robot, kinematics.joints[at], occupied, k, frame)  # once: the detour sweeps the same
    if not sweep_collides(robot, kinematics.joints[at], kinematics.joints[target], obstacles).collides:
        return target, 0
    if not avoid:
        return target, 1
    way = detour(robot, at, target, kinematics, obstacles, max_vias=8)
    return (at if way is None else way.views[1]), 0


def camera_path_length(robot, q_from: np.ndarray, delta: np.ndarray, samples: int = 24) -> float:
    """m the camera travels along the straight joint-space move (sampled FK)."""
    positions = np.array([robot.camera_pose(q_from + s * delta)[:3, 3] for s in np.linspace(0.0, 1.0, samples)])
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())


# ---------------------------------------------------------------- the policies


def paper_chooser(frames: SequenceFrames, settings: PolicySettings) -> Chooser:
    def choose(k: int, held: int, rested: float) -> int:
        return next_view(frames.frames[k], held, settings.weights, settings.m0).next

    return choose


def hysteresis_chooser(frames: SequenceFrames, settings: PolicySettings) -> Chooser:
    def choose(k: int, held: int, rested: float) -> int:
        decision = next_view(frames.frames[k], held, settings.weights, settings.m0)
        p = decision.terms.p_total
        if decision.occluded[held]:
            return decision.next  # the held view is lost: move now
        if rested < settings.dwell_s or p[decision.next] - p[held] <= settings.margin:
            return held
        return decision.next

    return choose


def predictive_chooser(
    frames: SequenceFrames,
    occluders: Sequence[np.ndarray],
    settings: PolicySettings,
    watch: Sequence[np.ndarray] | None = None,
) -> Chooser:
    """occluders: per frame the occluding voxel centres (M, 3), world (the SEEN cone voxels);
    watch: per frame the watch region's occupied voxel centres (W, 3), world (`planner.watch`),
    or None (the tracks alone).

    At rest, free and not threatened (no prediction of the held view's occlusion within
    ``threat_s``: by the tracks at m0, or by ≥ ``threat_voxels`` front voxels; no hazard ≥
    ``hazard_threshold``, `planner.hazard`, computed for the held view only), the camera stays:
    the predictions further ahead are too often wrong to leave on (a hand slows, turns; README,
    Method notes). Otherwise eq. 15's ``candidates`` best views and staying are scored by the
    frames the target would be visible in the camera over a common window — the longest
    candidate's transit plus the dwell — the camera on the move's own facets in transit
    (`Move.facets`) and on the view after it. Visibility at offset s: now known at s = 0, then the
    prediction at the nearest of the horizons (every ``prediction_step_s`` up to ``horizon_s``;
    the fronts' capped at their own ``horizon_s``), the last held beyond it. The best moves when
    it wins by more than ``gain_frames`` and the dwell is over (at once if the held view is
    occluded); lost with nothing better predicted, eq. 15's choice is taken, as the paper."""
    from planner.foresight import OcclusionPredictor
    from planner.fronts import FrontPredictor
    from planner.hazard import hazard_features, neighbour_matrix

    first = frames.frames[0]
    rate = frames.rate_hz
    predictor = OcclusionPredictor(first.dome, first.scene.projection, settings.m0)
    fronts = FrontPredictor(first.dome, first.scene.projection, settings.fronts) if watch is not None else None
    horizons = prediction_times(settings.horizon_s, settings.prediction_step_s)
    transits = transits_for(frames, settings.limits)
    transits.tables()  # every move timed up front: the cell's set-up, not a frame's work
    dwell = int(np.ceil(settings.dwell_s * rate - 1e-9))
    soon = horizons <= settings.threat_s + 1e-9  # the horizons a threat to the held view counts at
    hazard = settings.hazard if fronts is not None else None
    late = horizons >= settings.hazard_from_s - 1e-9  # the horizons a hazardous view counts occluded at
    neighbours = neighbour_matrix(first.dome)
    observed = {-1}

    def hazardous(k: int, views: list[int], occluded: np.ndarray) -> np.ndarray:
        """(len(views),) bool: the views' hazard at frame k reaches the threshold."""
        assert hazard is not None and fronts is not None and watch is not None
        features = hazard_features(
            first.dome,
            first.scene.projection,
            fronts.fronts,
            frames.frames[k].occluders,
            occluded,
            watch[k],
            np.asarray(views),
            neighbours,
        )
        return hazard.probabilities(features) >= settings.hazard_threshold

    def observe_up_to(k: int) -> None:
        for j in range(max(observed) + 1, k + 1):
            if settings.tracks or fronts is None:
                predictor.observe(j / rate, occluders[j])
            if fronts is not None and watch is not None:
                fronts.observe(j / rate, watch[j])
            observed.add(j)

    def choose(k: int, held: int, rested: float) -> int:
        observe_up_to(k)
        decision = next_view(frames.frames[k], held, settings.weights, settings.m0)
        predicted = predictor.predict(horizons).occluded  # (T, N); all free if not tracking
        threatened = bool(predicted[soon, held].any())
        if fronts is not None:
            front_counts = fronts.counts(horizons)
            threatened |= bool((front_counts[soon, held] >= settings.threat_voxels).any())
            predicted |= front_counts >= settings.fronts.min_voxels
        if hazard is not None and not decision.occluded[held] and not threatened:
            threatened = bool(hazardous(k, [held], decision.occluded)[0])
        if not decision.occluded[held] and not threatened:
            return held  # free and not threatened soon: later predictions are not trusted to leave on
        candidates = [held] + [int(v) for v in decision.ranking()[: settings.candidates] if v != held]
        if hazard is not None:  # a hazardous candidate (or the held view) is lost from hazard_from_s on
            at_risk = np.array(candidates)[hazardous(k, candidates, decision.occluded)]
            predicted[np.ix_(late, at_risk)] = True
        moves = {view: transits.move(held, view).facets for view in candidates[1:]}
        window = max((len(f) for f in moves.values()), default=0) + dwell + 1
        on = np.empty((len(candidates), window), dtype=np.int64)  # the view judged at each offset
        on[0] = held
        for row, view in enumerate(candidates[1:], start=1):
            facets = moves[view]
            on[row, : len(facets)], on[row, len(facets) :] = facets, view
        free = np.vstack([~decision.occluded, ~predicted])  # (1 + T, N)
        sample = np.minimum(np.round(np.arange(window) / rate / settings.prediction_step_s), len(horizons))
        visible = free[sample.astype(np.int64)[None, :], on].sum(axis=1)  # (C,)
        best = int(np.argmax(visible))  # ties: staying, then eq. 15's order
        gain = int(visible[best] - visible[0])
        if decision.occluded[held] and best == 0 and decision.next != held:
            return decision.next  # lost and no better prediction: as the paper
        if gain > settings.gain_frames and (rested >= settings.dwell_s or decision.occluded[held]):
            return candidates[best]
        return held

    return WatchingChooser(choose, observe_up_to)  # observed every frame; a plain call catches up


def prediction_times(horizon_s: float, step_s: float) -> np.ndarray:
    """(T,) s: step, 2·step, … up to the horizon (T = round(horizon / step) ≥ 1)."""
    count = max(int(round(horizon_s / step_s)), 1)
    return step_s * np.arange(1, count + 1, dtype=np.float64)


def oracle_chooser(
    frames: SequenceFrames, start: int, settings: PolicySettings, occluders: Sequence[np.ndarray] | None = None
) -> Chooser:
    """The oracle's moves replayed: at frame k it heads for where the DP path goes.

    With ``occluders`` the DP knows which moves are unsafe when: a planned move whose sweep meets
    its frame's voxels is blocked at that frame and the path planned again, until every planned
    move is safe (each move checked once per frame; at most `ORACLE_REPLANS` plans, after which
    the simulation's avoidance handles what is left). The simulation then makes them unchanged."""
    from planner.foresight import move_count_cost, oracle_path

    first = frames.frames[0]
    kin = first.kinematics
    n_frames, n = len(frames.frames), first.dome.n_views
    occluded = np.array([occluded_views(f, settings.m0) for f in frames.frames])
    transits = transits_for(frames, settings.limits)
    transit_frames, transit_views = transits.tables()
    blocked = np.zeros((n_frames, n, n), dtype=bool)
    checked: dict[tuple[int, int, int], bool] = {}
    for _ in range(ORACLE_REPLANS):
        path = oracle_path(
            occluded,
            kin.reachable,
            int(start),
            move_count_cost(n),
            transit_frames,
            settings.move_penalty,
            transit_views,  # the simulation's own model of the camera in transit
            blocked,
        )
        # the DP dates a move at its first transit frame, one after the simulation decides it
        planned = [(max(first_in_transit - 1, 0), i, j) for first_in_transit, i, j in path.move_list]
        if occluders is None:
            break

        def is_unsafe(move: tuple[int, int, int]) -> bool:
            if move not in checked:
                k, i, j = move
                robot, frame = transits.robot, frames.frames[k]
                checked[move] = move_collides(robot, kin, i, j, occluders, k, frame) or transit_meets(
                    robot, kin, transits.move(i, j), i, k, occluders, frame
                )  # the future known: a hand coming into the path blocks the move too
            return checked[move]

        unsafe = [move for move in planned if is_unsafe(move)]
        if not unsafe:
            break
        for k, i, j in unsafe:  # blocked at every later departure that is unsafe too, at once
            if k == 0:
                blocked[0, i, j] = True  # a move the DP dates at frame 0 is the simulation's at frame 0 too
            while k < n_frames and is_unsafe((k, i, j)):
                blocked[min(k + 1, n_frames - 1), i, j] = True
                k += 1
    moves = {k: j for k, _, j in planned}

    def choose(k: int, held: int, rested: float) -> int:
        return moves.get(k, held)

    return choose


def run_policy(
    policy: str,
    frames: SequenceFrames,
    start: int,
    settings: PolicySettings = PolicySettings(),
    occluders: Sequence[np.ndarray] | None = None,
) -> Run:
    """``policy`` (one of `POLICIES`) from ``start`` (0-based) through the frames."""
    if policy not in POLICIES:
        raise InputError(f"policy {policy!r}: expected one of {', '.join(POLICIES)}")
    if not frames.frames[0].kinematics.reachable[start]:
        raise InputError(f"start view {start + 1}: unreachable")
    if policy == "oracle":
        chooser = oracle_chooser(frames, start, settings, occluders)
    else:
        if policy == "predictive" and occluders is None:
            raise InputError("policy predictive: needs the occluding voxels of every frame")
        chooser = causal_chooser(policy, frames, settings, occluders)
    return simulate(frames, start, chooser, settings, policy, occluders, avoid=avoids_collisions(policy))


def causal_chooser(policy: str, frames: SequenceFrames, settings: PolicySettings, occupied=None) -> Chooser:
    """The chooser of a policy that needs no future (paper, hysteresis, predictive: what a live
    tracker runs, `planner.tracker`); ``occupied``: per frame the occupied voxels (`Occupancy`, or
    the cone's SEEN centres), predictive's input."""
    if policy == "paper":
        return paper_chooser(frames, settings)
    if policy == "hysteresis":
        return hysteresis_chooser(frames, settings)
    assert policy == "predictive" and occupied is not None, policy
    watch = occupied.watch if isinstance(occupied, Occupancy) else None
    return predictive_chooser(frames, occupied, settings, watch)


def avoids_collisions(policy: str) -> bool:
    """Every policy but the paper's detours or waits where a move's sweep meets occupied voxels;
    the paper's makes the move, counted in its collisions."""
    return policy != "paper"


def occluding_voxels(sequence, frame_numbers: Sequence[int] | np.ndarray) -> Occupancy:
    """The frames' occupied space (`Occupancy`: the cone's SEEN voxels and the watch region's),
    from the live planner on each frame's sensor data."""
    from planner.live import planner_for, sequence_sensor_frame

    if not len(frame_numbers):
        return Occupancy((), ())
    planner = planner_for(getattr(sequence, "cell", None) or sequence.frame(int(frame_numbers[0])))
    return Occupancy.of_frames([planner.occupancy(sequence_sensor_frame(sequence, int(k))) for k in frame_numbers])


def format_metrics(rows: Sequence[dict]) -> str:
    head = (
        f"{'policy':<11} {'start':>5} {'occluded':>9} {'moves':>5} {'path m':>7} {'joints rad':>10} "
        f"{'transit':>7} {'plan ms':>7} {'ms/frame':>8} {'collisions':>10}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['policy']:<11} {r['start']:>5} {100 * r['occluded_fraction']:>8.1f}% {r['moves']:>5.3g} "
            f"{r['path_m']:>7.2f} {r['joint_rad']:>10.2f} {r['transit_frames']:>7.4g} "
            f"{r['plan_ms_per_frame']:>7.2f} {r.get('plan_ms_mean', 0.0):>8.2f} "
            f"{'–' if r['collisions'] is None else r['collisions']:>10}"
        )
    return "\n".join(lines)
