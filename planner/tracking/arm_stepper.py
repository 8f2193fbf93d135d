"""The arm in real time, one frame at a time: a chosen move leaves at once and takes its timed duration
at the UR10's limits, the camera at the trajectory's pose each frame, the swept volume checked when
a move leaves and on the way; the frames' occupied space it is checked against."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.cell.arm_capsules import capsule_segments, swept_arm
from planner.cell.arm_clearance import distance_to_capsules, near_motion, occupied_obstacles
from planner.cell.joint_chain import camera_positions_in_world, joint_chain
from planner.cell.motion_timing import (
    JointLimits,
    Trajectory,
    move_deltas,
    move_progress,
    rest_to_rest_moves,
    sample_moves,
    segment_timings,
)
from planner.cell.protective_stop import StopModel
from planner.cell.swept_volume import DEFAULT_MARGIN, detour, holds_witness, remember_witness, sweep_collides
from planner.cell.view_kinematics import robot_for
from planner.perception.watch_region import WATCH_VOXEL
from planner.tracking.predict.fronts import Fronts, fresh_voxels
from planner.tracking.sequence_tracking import SequenceFrames

#: m, the clearance from what the sensors see that a stopping arm keeps (`ArmStepper` with a stop):
#: its moves leave with it, it stops short of it, it goes on with it. The sweep's 2 cm plus 5 cm, a
#: hand at 1.5 m/s over a frame at 30 Hz: with 2 cm more (4 cm) hands still met a braking arm on
#: the mocap benchmark (docs/results/tracking.md).
STOP_MARGIN = DEFAULT_MARGIN + 0.05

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
    occluder tracks follow (`planner.tracking.predict.cluster_tracks`) and the swept-volume checks avoid; watch: per
    frame the watch region's occupied voxel centres (W_k, 3) world m (`planner.perception.watch_region`) — what the
    fronts are read from (`planner.tracking.predict.fronts`), or None; beyond: per frame the watch voxels not
    wholly in the cone (B_k, 3) world m, ``beyond_voxel_size`` m (`planner.perception.live_planner.FrameOccupancy`) —
    the sweeps' obstacles besides the cone's, or None (the cone alone). Indexing gives a frame's
    cone voxels, so a plain list of them serves where no watch region was read."""

    cone: Sequence[np.ndarray]  # a tuple offline; the live tracker's recent frames (`planner.tracking.live_tracker`)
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
        """From `planner.perception.live_planner.FrameOccupancy` of each frame, in order."""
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
    """One rest-to-rest move i → j of the arm (`planner.cell.motion_timing`'s synchronised trapezoids).

    duration: s; delta: (6,) rad, the joint motion (short way round); profile: its timing from 0
    to delta (None for a protective stop's braking, `ArmStepper`: not a rest-to-rest move);
    facets: (d,) int64, d = ceil(duration · rate), the view the camera is judged on at
    each frame of the move — the frame of departure on i, then the facet nearest the camera's
    actual direction, interpolated along the joint trajectory; positions_in_world: (d, 3) m, the
    camera's actual position at those frames (FK); path_m: m the camera travels; offsets: (d, 6)
    rad, the joints' motion from i at those frames (the profile sampled)."""

    duration: float
    delta: np.ndarray
    profile: Trajectory | None
    facets: np.ndarray
    positions_in_world: np.ndarray
    path_m: float
    offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))

    def staying(self) -> Move:
        """The arm held where the move leaves from over the move's frames (no motion): what
        waiting instead looks like to a check over them."""
        still = np.zeros_like(self.offsets)
        return Move(self.duration, np.zeros(6), self.profile, self.facets, self.positions_in_world, 0.0, still)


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
            self.prepare([(i, j)])
        return self._moves[i, j]

    def prepare(self, pairs) -> None:
        """Compute the moves i → j of ``pairs`` not computed yet, all at once (one batched FK of
        every sampled configuration: `planner.cell.joint_chain`)."""
        todo = [(int(i), int(j)) for i, j in pairs if (int(i), int(j)) not in self._moves]
        if not todo:
            return
        joints = np.asarray(self.kinematics.joints, dtype=np.float64)
        made = self._timed(joints[[i for i, _ in todo]], joints[[j for _, j in todo]], [i for i, _ in todo])
        self._moves.update(zip(todo, made, strict=True))

    def move_from(self, q_from: np.ndarray, j: int) -> Move:
        """The rest-to-rest move from the configuration ``q_from`` (6,) rad — where a protective
        stop left the arm — to view j (not kept: each stop leaves it elsewhere). Its facets start
        with the one nearest the camera at q_from."""
        q_to = np.asarray(self.kinematics.joints, dtype=np.float64)[[int(j)]]
        return self._timed(np.asarray(q_from, dtype=np.float64).reshape(1, 6), q_to, None)[0]

    def _timed(self, q_from: np.ndarray, q_to: np.ndarray, origins: list[int] | None) -> list[Move]:
        """The moves q_from (P, 6) → q_to (P, 6) rad, timed and sampled at once; origins: the view
        each leaves from (its departure frame's facet), or None (the facet nearest the camera)."""
        deltas = move_deltas(q_from, q_to, self.limits)  # (P, 6), the short way round
        durations, _ = segment_timings(deltas, self.limits)
        profiles = rest_to_rest_moves(deltas, self.limits)
        n_frames = np.where(durations > 0, np.ceil(durations * self.rate_hz - 1e-9), 0).astype(np.int64)
        samples = np.maximum(n_frames, 1)
        offsets = sample_moves(profiles, samples, self.rate_hz)
        owner = np.repeat(np.arange(len(q_from)), samples)
        chain = joint_chain(self.robot)
        positions = camera_positions_in_world(chain, q_from[owner] + offsets)
        facets = nearest_facets(self.dome, positions)
        paths = camera_path_lengths(chain, q_from, deltas)
        starts = np.cumsum(samples) - samples
        made = []
        for p in range(len(q_from)):
            n, block = int(n_frames[p]), slice(int(starts[p]), int(starts[p] + samples[p]))
            first = facets[block][:1] if origins is None else [origins[p]]
            move_facets = np.concatenate([first, facets[block][1:]]).astype(np.int64)[:n]
            made.append(
                Move(
                    float(durations[p]),
                    deltas[p].copy(),
                    profiles[p],
                    move_facets,
                    positions[block][:n],
                    float(paths[p]),
                    offsets[block][:n],
                )
            )
        return made

    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        """The moves over the reachable views in `planner.tracking.oracle_path.oracle_path`'s terms: (transit
        frames (N, N) int64, transit views (N, N, D) int64, −1 past each move's end).

        A move of d frames here is a frame at rest on i (when it is decided: ``facets[0]``), then
        d − 1 frames in transit: the DP's move of d − 1 transit frames over ``facets[1:]``, which
        the DP dates at its first transit frame, one after the simulation's decision."""
        n = self.dome.n_views
        reachable = np.flatnonzero(self.kinematics.reachable)
        self.prepare([(i, j) for i in reachable for j in reachable if i != j])
        moves = {(int(i), int(j)): self.move(int(i), int(j)) for i in reachable for j in reachable if i != j}
        depth = max((len(m.facets) - 1 for m in moves.values()), default=1)
        frames = np.zeros((n, n), dtype=np.int64)
        views = np.full((n, n, max(depth, 1)), -1, dtype=np.int64)
        for (i, j), m in moves.items():
            frames[i, j] = len(m.facets) - 1
            views[i, j, : frames[i, j]] = m.facets[1:]
        return frames, views


def transits_for(frames: SequenceFrames, limits: JointLimits) -> Transits:
    """The `Transits` of the sequence's cell at its rate (kept for the process: the benchmark's
    sequences share one cell)."""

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
    if key not in TRANSITS:
        if len(TRANSITS) >= 8:
            TRANSITS.pop(next(iter(TRANSITS)))
        TRANSITS[key] = Transits(robot_for(first.scene.mount), kin, dome, limits, frames.rate_hz)
    return TRANSITS[key]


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
    or arriving: a hand came into the path of a move checked free when it left); stop: "stop" when
    a protective stop was asked for at this frame (the arm brakes from here), "resume" when the
    stopped arm went on to its target, else "" (`ArmStepper`)."""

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
    stop: str = ""


class ArmStepper:
    """The arm moving in real time under a policy, one frame at a time: at rest, the chooser picks
    the target; a move leaves at once and takes `move_duration`; each frame the camera is at the
    joint trajectory's pose (`Move.facets`: the departure frame on the held view, then the facet
    nearest the camera). The one model of a moving camera's frames: `simulate` over a whole
    sequence, `planner.tracking.live_tracker.LiveTracker` frame by frame.

    occupied: per frame the occupied voxels (`Occupancy`, or a list of SEEN cone centres (M, 3)),
    indexed by frame, or None (no sweep checks): a chosen move's swept volume is checked against
    the deciding frame's (`planner.cell.swept_volume`: the links' capsules, 2 cm margin), and in transit each
    frame's motion against that frame's (`transit_contact`: counted in ``contacts``, frames). avoid:
    a colliding move is detoured through the first free intermediate view (the arm goes there
    first), or not made; else it is made. ``collisions``: the moves that met occupied voxels, when
    they left (``avoid`` off) or on the way.

    stop: the arm's protective stop (`planner.cell.protective_stop.StopModel`), or None (none).
    With it, moves leave only when their sweep clears the frame's voxels by ``stop_margin`` (m,
    `STOP_MARGIN`), and each frame in transit the arm looks one frame ahead: if going on for a
    frame and then braking from there would come within that margin of the frame's voxels (all
    of them, self-filtered), it brakes now (the stop's reaction, then its deceleration along the
    path; `ArmStep.stop` "stop"). Stopped, it goes on to its target, or else back to the view it
    left, as soon as that way clears the frame's voxels by the margin (a rest-to-rest move from
    where it stopped, `Transits.move_from`; "resume"): the move is still one decision, the frames
    meanwhile are in transit. A stopped arm meets nothing in ``contacts`` (no motion: a
    person who comes to a stopped arm is not a moving arm's contact, as in speed and separation
    monitoring). ``halts``: (frame the stop was asked, frame the arm went on or −1, where it
    stopped (6,) rad, the view it went on to or −1) per stop."""

    def __init__(
        self,
        transits: Transits,
        frame,
        start: int,
        rate_hz: float,
        occupied: Sequence[np.ndarray] | None = None,
        avoid: bool = True,
        stop: StopModel | None = None,
        stop_margin: float = STOP_MARGIN,
    ):
        self.transits, self.frame, self.rate_hz = transits, frame, float(rate_hz)
        self.occupied, self.avoid, self.stop, self.stop_margin = occupied, avoid, stop, float(stop_margin)
        self.at, self.rest_since = int(start), -np.inf  # at rest since before frame 0: no dwell to wait out
        self.move: tuple[Move, int, int] | None = None  # (the move, frame it left, to)
        self._origin = np.asarray(frame.kinematics.joints[self.at], dtype=np.float64)  # the move under way's start
        self._leaves_view = True  # the move under way left a view (not a braking, not a resumption)
        self._braking = False  # the move under way is a protective stop's braking
        self._stopped: tuple[np.ndarray, int, np.ndarray, int] | None = None  # (q (6,) rad, to, camera, facet)
        self.halts: list[tuple[int, int, np.ndarray, int]] = []
        self.moves: list[tuple[int, int, int, float]] = []
        self.path_m, self.joint_rad, self.collisions = 0.0, 0.0, 0
        self.contacts = 0  # frames in transit whose arm motion met that frame's occupied voxels
        self._met = False  # the move under way has met occupied voxels (counted once in collisions)
        self._witnesses: dict = {}  # path → the obstacle it last met (`_safe_target`)

    def step(self, k: int, choose: Chooser, hold: bool = False) -> ArmStep:
        """Frame k (0, 1, … in order): the arm's motion since the last frame checked against this
        frame's voxels, arrive if the move is over, choose at rest, stop or go on in transit,
        report the pose. hold: a stopped arm does not go on at this frame (a live frame without
        fresh data from every sensor commands no motion; the caller's chooser keeps the view)."""
        t = k / self.rate_hz
        contact, lasting = False, None
        if self.move is not None and self.occupied is not None and k > self.move[1]:
            lasting = lasting_voxels(self.occupied, k, self.frame.grid.voxel_size)
            contact = transit_contact(
                self.transits.robot, self.joints_at(k - 1), self.joints_at(k), self.occupied, k, self.frame, lasting
            )
            self.contacts += contact
            if contact and not self._met:
                self.collisions, self._met = self.collisions + 1, True
        if self.move is not None and k - self.move[1] >= len(self.move[0].facets):
            arrived, left, target = self.move
            if self._braking:  # at rest on the way: stopped
                self._stop_at(self._origin + arrived.delta, target)
            else:
                self.at, self.rest_since, self.move = target, left / self.rate_hz + arrived.duration, None
        plan_ms, started, collided, chosen, event = math.nan, None, False, -1, ""
        clock = time.perf_counter()
        if isinstance(choose, WatchingChooser):
            choose.observe(k)  # every frame, at rest or not: no frame pays for a transit's catching up
            plan_ms = (time.perf_counter() - clock) * 1e3
        if self._stopped is not None:
            if hold or not self._go_on(k):
                q, _, position, facet = self._stopped
                return ArmStep(k, -1, facet, position, q.copy(), plan_ms, contact=contact)
            event = "resume"
        elif self.move is None:
            target = chosen = int(choose(k, self.at, t - self.rest_since))
            plan_ms = (time.perf_counter() - clock) * 1e3
            if target != self.at and self.occupied is not None:
                kin = self.frame.kinematics
                margin = DEFAULT_MARGIN if self.stop is None else self.stop_margin  # as far as it would stop
                target, collided = _safe_target(
                    self.transits.robot,
                    kin,
                    self.at,
                    target,
                    self.occupied,
                    k,
                    self.frame,
                    self.avoid,
                    self._witnesses,
                    margin,
                )
                self.collisions += collided
            if target != self.at:
                made = self.transits.move(self.at, target)
                self.moves.append((k, self.at, target, made.duration))
                self.path_m += made.path_m
                self.joint_rad += float(np.linalg.norm(made.delta))
                self.move = (made, k, target)
                self._origin = np.asarray(self.frame.kinematics.joints[self.at], dtype=np.float64)
                self._leaves_view, self._braking = True, False
                started = (self.at, target, made)
                self._met = bool(collided)
        elif self.stop is not None and lasting is not None and not self._braking and self._stop_needed(k):
            self._brake(k)
            event = "stop"
        joints = self.joints_at(k)
        if self.move is None or (k == self.move[1] and self._leaves_view):  # at rest, or leaving a view
            position = self.frame.dome.positions_in_world[self.at]
            return ArmStep(
                k, self.at, self.at, position, joints, plan_ms, started, bool(collided), chosen, contact, event
            )
        under_way, left, _ = self.move
        step = k - left
        position = under_way.positions_in_world[step]
        return ArmStep(k, -1, int(under_way.facets[step]), position, joints, plan_ms, contact=contact, stop=event)

    @property
    def heading(self) -> int:
        """The view (0-based) the arm is on, or heading to in transit and when stopped on the way."""
        if self._stopped is not None:
            return self._stopped[1]
        return self.at if self.move is None else self.move[2]

    def joints_at(self, k: int) -> np.ndarray:
        """(6,) rad: the arm's configuration at frame k (≥ the last stepped frame): the move under
        way's (a braking's, a resumption's) sampled there (its end once over), where it stopped,
        else the held view's."""
        if self._stopped is not None:
            return self._stopped[0]
        if self.move is None:
            return np.asarray(self.frame.kinematics.joints[self.at], dtype=np.float64)
        under_way, left, _ = self.move
        step = k - left
        return self._origin + (under_way.offsets[step] if step < len(under_way.offsets) else under_way.delta)

    def _progress(self, steps) -> tuple[np.ndarray, np.ndarray]:
        """(s, ṡ 1/s) of the move under way (rest-to-rest) at its frames ``steps`` after leaving."""
        assert self.move is not None and self.move[0].profile is not None
        return move_progress(self.move[0].profile, np.asarray(steps, dtype=np.float64) / self.rate_hz)

    def _stop_needed(self, k: int) -> bool:
        """Whether going on to frame k + 1 and braking from there would come within ``STOP_MARGIN``
        of frame k's voxels (the arm's path from now to where it would be at rest). All of them,
        fresh ones too: a voxel new in this frame that stays is a contact in the next."""
        assert self.stop is not None and self.move is not None and self.occupied is not None
        under_way, left, _ = self.move
        step = k - left
        s, rate = self._progress([step, step + 1])
        end = min(1.0, float(s[1]) + self.stop.braking_distance(float(rate[1]), under_way.delta))
        if end >= 1.0:
            return False  # the move ends before a stop could: its end was checked free when it left
        q_end = self._origin + end * under_way.delta
        robot = self.transits.robot
        sets = _voxel_sets(self.occupied, k, self.frame.grid.voxel_size)
        return motion_meets(
            robot, self.joints_at(k), q_end, sets, self.occupied, k, self.frame, margin=self.stop_margin
        )

    def _brake(self, k: int) -> None:
        """A protective stop asked for at frame k: the move under way becomes its braking (the
        frames from k until at rest, `StopModel.braking_progress`), along the same path."""
        assert self.stop is not None and self.move is not None
        under_way, left, target = self.move
        s, rate = self._progress([k - left])
        ahead = self.stop.braking_progress(float(s[0]), float(rate[0]), under_way.delta, self.rate_hz)
        progress = np.r_[s[0], ahead[:-1]]  # frames k … k + n − 1; at rest at frame k + n
        offsets = progress[:, None] * under_way.delta
        chain = joint_chain(self.transits.robot)
        positions = camera_positions_in_world(chain, self._origin + offsets)
        facets = nearest_facets(self.transits.dome, positions)
        brake = Move(len(ahead) / self.rate_hz, ahead[-1] * under_way.delta, None, facets, positions, 0.0, offsets)
        self.move, self._leaves_view, self._braking = (brake, k, target), False, True
        self.halts.append((k, -1, self._origin + brake.delta, -1))

    def _stop_at(self, q: np.ndarray, target: int) -> None:
        """At rest on the way to ``target`` at ``q`` (6,) rad, after a protective stop."""
        position = camera_positions_in_world(joint_chain(self.transits.robot), q[None])[0]
        self._stopped = (q, target, position, int(nearest_facets(self.transits.dome, position)[0]))
        self.move, self._braking = None, False

    def _go_on(self, k: int) -> bool:
        """Stopped: go on to the target, or else back to the view it left (a rest-to-rest move from
        here, leaving at frame k), the first whose way is clear of frame k's voxels by the stop
        margin; whether it went."""
        assert self._stopped is not None and self.occupied is not None
        q, target, _, _ = self._stopped
        robot, joints = self.transits.robot, self.frame.kinematics.joints
        obstacles = frame_obstacles(robot, q, self.occupied, k, self.frame)
        ways = (
            v
            for v in (target, self.at)
            if not sweep_collides(robot, q, joints[v], obstacles, self.stop_margin).collides
        )
        way = next(ways, None)
        if way is None:
            return False
        self.move, self._origin = (self.transits.move_from(q, way), k, way), q
        self._leaves_view, self._stopped = False, None
        stopped_at, _, where, _ = self.halts[-1]
        self.halts[-1] = (stopped_at, k, where, way)
        return True


def _voxel_sets(occupied: Sequence[np.ndarray], k: int, voxel: float) -> list[tuple[np.ndarray, float]]:
    """Frame k's (centres (M, 3) world m, voxel size m) sets: the cone's SEEN voxels (a plain list
    of them: those alone) and the space beyond the cone (`Occupancy.obstacle_voxels`)."""
    return occupied.obstacle_voxels(k, voxel) if isinstance(occupied, Occupancy) else [(occupied[k], voxel)]


def frame_obstacles(robot, q_arm: np.ndarray, occupied: Sequence[np.ndarray], k: int, frame, sets=None) -> tuple:
    """Frame k's `planner.cell.arm_clearance.Obstacles` sets (`_voxel_sets`, or ``sets``), the arm at ``q_arm``
    (6,) rad self-filtered."""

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


def frame_balls(occupied: Sequence[np.ndarray], k: int, frame) -> list[tuple[np.ndarray, float]]:
    """Frame k's voxel sets (`_voxel_sets`) as balls (centres, √3/2 · voxel size m), unfiltered: a
    witness found among a move's filtered obstacles passes the same filters (the target's
    clearance, the arm at the same view) whenever its voxel is occupied again, so membership here
    is membership there (`planner.cell.swept_volume.holds_witness`)."""
    return [(centres, 0.5 * math.sqrt(3.0) * size) for centres, size in _voxel_sets(occupied, k, frame.grid.voxel_size)]


def move_collides(
    robot,
    kinematics,
    at: int,
    target: int,
    occupied: Sequence[np.ndarray],
    k: int,
    frame,
    witnesses: dict | None = None,
    obstacles: tuple | None = None,
    margin: float = DEFAULT_MARGIN,
) -> bool:
    """Whether the move at → target's swept volume (the links' capsules) meets frame k's occupied
    voxels (`frame_obstacles`; ``obstacles`` when the caller has them, e.g. for every move from ``at``).
    witnesses: a memo over frames of the obstacles the move met (as `_safe_target`'s): while frame
    k holds one, it collides without a sweep."""

    key = ("movej", at, target, float(margin))
    if witnesses is not None and key in witnesses and holds_witness(frame_balls(occupied, k, frame), witnesses[key]):
        return True
    if obstacles is None:
        obstacles = frame_obstacles(robot, kinematics.joints[at], occupied, k, frame)
    result = sweep_collides(robot, kinematics.joints[at], kinematics.joints[target], obstacles, margin)
    if witnesses is not None:
        remember_witness(witnesses, key, result)
    return result.collides


def transit_contact(
    robot, q_before: np.ndarray, q_now: np.ndarray, occupied: Sequence[np.ndarray], k: int, frame, lasting=None
) -> bool:
    """Whether the arm's motion from ``q_before`` (frame k − 1's configuration, rad) to ``q_now``
    (frame k's) meets frame k's occupied voxels that frame k − 1 had too (`lasting_voxels`, or
    ``lasting`` when the caller has them), self-filtered at q_now: a move checked safe when it left
    can still meet a hand that came into its path since. No motion meets nothing (a stopped arm)."""
    if np.array_equal(q_before, q_now):
        return False
    if lasting is None:
        lasting = lasting_voxels(occupied, k, frame.grid.voxel_size)
    return motion_meets(robot, q_before, q_now, lasting, occupied, k, frame)


def lasting_voxels(occupied: Sequence[np.ndarray], k: int, voxel: float) -> list[tuple[np.ndarray, float]]:
    """Frame k's obstacle sets (`voxel_sets`) less the voxels fresh since frame k − 1 (neither the
    voxel nor a face neighbour occupied then: `planner.tracking.predict.fronts.fresh_voxels`). Checked
    every frame of a move, a single frame's stray returns (a speck, gone the next frame) would stop
    the arm for nothing; a hand is there in both."""
    before = {size: centres for centres, size in (_voxel_sets(occupied, k - 1, voxel) if k > 0 else [])}
    return [
        (centres[~fresh_voxels(centres, before.get(size, np.zeros((0, 3))), size)], size)
        for centres, size in _voxel_sets(occupied, k, voxel)
    ]


def motion_meets(
    robot,
    q_before: np.ndarray,
    q_now: np.ndarray,
    lasting: list[tuple[np.ndarray, float]],
    occupied: Sequence[np.ndarray],
    k: int,
    frame,
    segments=None,
    margin: float = DEFAULT_MARGIN,
) -> bool:
    """Whether the arm's motion from ``q_before`` to ``q_now`` ((6,) rad, one frame apart; or the
    rest of a braking) comes within ``margin`` m of the voxel sets ``lasting`` (frame k's,
    `lasting_voxels`), self-filtered at q_now; segments: the arm's capsules at both
    (`planner.cell.arm_clearance.near_motion`), or None."""
    voxel = frame.grid.voxel_size
    # only what the arm could reach in this motion: the obstacles' trees stay small
    reach = margin + 0.5 * math.sqrt(3.0) * max((size for _, size in lasting), default=voxel)
    together = np.concatenate([c for c, _ in lasting]) if lasting else np.zeros((0, 3))
    within = np.split(
        near_motion(together, robot, q_before, q_now, reach, segments), np.cumsum([len(c) for c, _ in lasting])[:-1]
    )
    nearby = [(c[keep], size) for (c, size), keep in zip(lasting, within, strict=True) if keep.any()]
    if not nearby:
        return False  # nothing lasting within reach: no trees to build, no sweep
    obstacles = frame_obstacles(robot, q_now, occupied, k, frame, nearby)
    return sweep_collides(robot, q_before, q_now, obstacles, margin=margin).collides


def transit_meets(
    robot,
    kinematics,
    move: Move,
    i: int,
    k: int,
    occupied: Sequence[np.ndarray],
    frame,
    lasting: Callable[[int], list[tuple[np.ndarray, float]]] | None = None,
) -> bool:
    """Whether the move from view i (``move``, leaving at frame k) meets, on some frame up to its
    arrival (over the frames ``occupied`` holds), that frame's lasting voxels (`transit_contact`):
    what `ArmStepper` would count in ``contacts`` for it. lasting: frame → `lasting_voxels`, for a
    caller checking many moves over the same frames (e.g. a memo); None computes them here."""
    q = np.asarray(kinematics.joints[i], dtype=np.float64) + np.vstack([move.offsets, move.delta])  # + the end
    last = min(len(move.facets), len(occupied) - 1 - k)  # the arrival frame, k + d, included
    voxel = frame.grid.voxel_size
    sets = lasting if lasting is not None else (lambda j: lasting_voxels(occupied, j, voxel))
    if last < 1:
        return False
    starts, ends = capsule_segments(swept_arm(robot), q[: last + 1])  # every frame's capsules at once
    return any(
        motion_meets(
            robot,
            q[step - 1],
            q[step],
            sets(k + step),
            occupied,
            k + step,
            frame,
            (starts[step - 1 : step + 1], ends[step - 1 : step + 1]),
        )
        for step in range(1, last + 1)
    )


def move_meets_fronts(
    robot,
    kinematics,
    move: Move,
    i: int,
    fronts: Fronts,
    rate_hz: float,
    horizon_s: float,
    voxel_size: float,
) -> bool:
    """Whether the move from view i (``move``) would meet the moving fronts (`planner.tracking.predict.fronts`):
    at each of its frames s (τ = s / rate s after leaving) the front voxels moved on at their
    velocities for min(τ, ``horizon_s``) (a hand's velocity holds for tenths of a second; beyond,
    where they would be then) against the arm's capsules there, within the sweep's margin, the
    voxel's ball (``voxel_size`` m, the fronts' lattice) and half the capsules' motion over a frame.
    What a hand coming into the path of a move checked free when it leaves looks like, seen
    before it comes (`PolicySettings.avoid_fronts`)."""
    if len(fronts.positions) == 0 or len(move.facets) == 0:
        return False
    q = np.asarray(kinematics.joints[i], dtype=np.float64) + np.vstack([move.offsets, move.delta])  # (d + 1, 6)
    arm = swept_arm(robot)
    starts, ends = capsule_segments(arm, q)  # (d + 1, C, 3)
    moved = np.maximum(np.linalg.norm(np.diff(starts, axis=0), axis=2), np.linalg.norm(np.diff(ends, axis=0), axis=2))
    half_step = 0.5 * np.r_[0.0, moved.max(axis=1)]  # (d + 1,) m: a frame's motion, half either side
    reach = np.asarray(arm.capsules.radius)[None, :] + DEFAULT_MARGIN + 0.5 * math.sqrt(3.0) * voxel_size
    for s in range(len(q)):
        at = fronts.positions + min(s / rate_hz, horizon_s) * fronts.velocities
        if (distance_to_capsules(at, starts[s], ends[s]) < reach + half_step[s]).any():
            return True
    return False


def _safe_target(
    robot,
    kinematics,
    at: int,
    target: int,
    occupied: Sequence[np.ndarray],
    k: int,
    frame,
    avoid: bool,
    witnesses: dict | None = None,
    margin: float = DEFAULT_MARGIN,
):
    """(the view to move to, 1 if the chosen move's sweep meets frame k's voxels else 0), the
    sweep within ``margin`` m.
    witnesses: the caller's memo over frames of the obstacle each path met
    (`planner.cell.swept_volume.detour`): a blocked arm retrying every frame sweeps again only
    when that obstacle is gone."""

    memo = {} if witnesses is None else witnesses
    obstacles = frame_obstacles(robot, kinematics.joints[at], occupied, k, frame)  # once: the detour sweeps the same
    if not move_collides(robot, kinematics, at, target, occupied, k, frame, memo, obstacles, margin):
        return target, 0
    if not avoid:
        return target, 1
    way = detour(robot, at, target, kinematics, obstacles, margin, max_vias=8, witnesses=memo)
    return (at if way is None else way.views[1]), 0


def camera_path_lengths(chain, q_from: np.ndarray, deltas: np.ndarray, samples: int = 24) -> np.ndarray:
    """(P,) m the camera travels along each straight joint-space move q_from (P, 6) + s·Δ (P, 6)
    rad, s ∈ [0, 1] (FK at ``samples`` points of each, all at once)."""
    s = np.linspace(0.0, 1.0, samples)
    q = (q_from[:, None, :] + s[None, :, None] * deltas[:, None, :]).reshape(-1, 6)
    positions = camera_positions_in_world(chain, q).reshape(len(q_from), samples, 3)
    return np.linalg.norm(np.diff(positions, axis=1), axis=2).sum(axis=1)


def nearest_facets(dome, positions_in_world: np.ndarray) -> np.ndarray:
    """(M,) int64: per camera position (M, 3), world, the 0-based view whose direction is nearest
    the camera's direction from the target."""
    directions = np.asarray(positions_in_world, dtype=np.float64).reshape(-1, 3) - dome.target_in_world
    directions /= np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-12)
    return np.argmax(directions @ dome.directions.T, axis=1).astype(np.int64)


def nearest_facet(dome, position_in_world: np.ndarray) -> int:
    """0-based view whose direction is nearest the camera's direction from the target."""
    return int(nearest_facets(dome, position_in_world)[0])


TRANSITS: dict[tuple, Transits] = {}
