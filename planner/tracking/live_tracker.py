"""Tracking live: sensor frames in, arm motions out, one frame at a time.

`planner.tracking.policies.simulate` runs a policy over a whole prepared sequence; a cell gets one frame
at a time and must answer before the next. `LiveTracker.step` takes a `planner.perception.live_planner.SensorFrame`
(four depth images, the arm's joint state) and returns the arm's state at that frame
(`TrackerStep`): at rest it has chosen under the policy, and a move that leaves now comes with
its joint trajectory (`planner.cell.motion_timing.Trajectory`, the UR10's limits) for the robot's driver.
The same choosers and the same `planner.tracking.arm_stepper.ArmStepper` as the offline runs, so a tracker
fed a sequence's frames makes the moves `simulate` makes (tested).

Per frame it reads only what the policy needs: the cone's counts and SEEN voxels (every policy:
eq. 15, and the sweep checks), the watch region (predictive only: the fronts and the hazard);
the sweep region beyond the cone (`planner.perception.live_planner.LivePlanner.obstacles_beyond_cone`) is read only
on a frame where a move is checked or the arm is moving (its motion since the last frame checked
against what the sensors see now and saw then: `planner.tracking.arm_stepper.transit_contact`). Memory is
bounded: the per-frame inputs are kept for the last few moves' worth of frames (a policy reads
the current frame and catches up over a transit's frames, `planner.tracking.policies.predictive_chooser`),
not for the whole run.

Time is the frame count at ``rate_hz`` (frame k at k / rate_hz s): the frames are assumed
evenly spaced, as `planner.io.ros.bag_source.BagSource` lays them. The oracle needs the future and is not a
live policy.

The arm's self-filter: a frame without ``arm_joints`` (a bag without ``/joint_states``) is
filtered at the configuration the tracker itself commanded at that frame — right for a cell
whose arm follows the commands; a frame that carries them is filtered where the sensors saw it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TypeVar

import numpy as np

from planner.base.errors import InputError
from planner.cell.motion_timing import Trajectory, time_path
from planner.cell.scene_spec import Scene
from planner.core.decision import occluded_views
from planner.perception.live_planner import FrameOccupancy, LivePlanner, SensorFrame
from planner.tracking.arm_stepper import ArmStep, ArmStepper, Occupancy, WatchingChooser, transits_for
from planner.tracking.policies import PolicySettings, Run, avoids_collisions, causal_chooser, stops_in_transit
from planner.tracking.sequence_tracking import SequenceFrames

LIVE_POLICIES = ("paper", "hysteresis", "predictive")
T = TypeVar("T")


class RecentFrames(Sequence[T]):
    """A growing per-frame list that keeps frame 0 and the last ``keep`` frames, indexed by frame
    number (an older one: IndexError, never a silent wrong frame). Its length counts every frame."""

    def __init__(self, keep: int):
        self.keep = max(int(keep), 1)
        self._first: T | None = None
        self._recent: list[T] = []
        self._count = 0

    def append(self, item: T) -> None:
        if self._count == 0:
            self._first = item
        self._recent.append(item)
        if len(self._recent) > self.keep:
            del self._recent[0]
        self._count += 1

    def __len__(self) -> int:
        return self._count

    def __getitem__(self, k) -> T:  # type: ignore[override]
        if isinstance(k, slice):
            raise TypeError("RecentFrames: index by one frame number")
        k = int(k)
        if k < 0:
            k += self._count
        if k == 0 and self._first is not None:
            return self._first
        oldest = self._count - len(self._recent)
        if not oldest <= k < self._count:
            raise IndexError(f"frame {k}: not kept (frames {oldest}..{self._count - 1} are)")
        return self._recent[k - oldest]


class _BeyondOnDemand(Sequence[np.ndarray]):
    """The sweep region's voxels beyond the cone (`FrameOccupancy.beyond`) of the current frame,
    read from its depth images the first time a sweep check asks (other frames: not kept)."""

    def __init__(self, tracker: LiveTracker):
        self._tracker = tracker

    def __len__(self) -> int:
        return self._tracker.frames_seen

    def __getitem__(self, k) -> np.ndarray:  # type: ignore[override]
        return self._tracker.beyond(int(k))


@dataclass(frozen=True, eq=False)
class Sensed:
    """One frame as read for tracking: its depth images (float m), occupancy (watch empty where
    not read) and the ms the reading took. Shared by trackers of the same cell on the same frame."""

    frame: SensorFrame
    depths: dict[str, np.ndarray]
    occupancy: FrameOccupancy
    ms: float


@dataclass(frozen=True, eq=False)
class TrackerStep:
    """The arm at one frame. arm: its state (`planner.tracking.arm_stepper.ArmStep`: held view, −1 in
    transit; the facet under the camera; the camera's position, world m; joints, rad; the plan's
    ms; the move that left here); occluded: the target occluded in the camera (that facet at m0,
    eq. 7); counts: m_t (N,); sense_ms: ms reading the frame (labelling, counting, the watch
    region), beyond_ms: ms reading the space beyond the cone for a sweep check (0 if none);
    command: the joint trajectory of a move that leaves at this frame (absolute, rad; time 0 =
    this frame) — a decided move's, or the rest of the way after a protective stop — else None;
    halt: a protective stop asked for at this frame (the driver is told to stop: the braking is
    the robot's)."""

    k: int
    stamp: float
    arm: ArmStep
    occluded: bool
    counts: np.ndarray
    sense_ms: float
    beyond_ms: float
    command: Trajectory | None
    halt: bool = False


class LiveTracker:
    """One causal policy (`LIVE_POLICIES`) tracking from ``start`` (0-based, reachable) in the
    cell of ``scene``, one `SensorFrame` at a time (`step`). ``planner``: a `LivePlanner` of the
    cell to share (one is made if None); ``record``: keep every step (``steps``, for `run` and
    `trajectory`; ≈ 1 kB a frame) — off for a cell that runs for hours."""

    def __init__(
        self,
        scene: Scene,
        policy: str = "predictive",
        start: int | None = None,
        settings: PolicySettings | None = None,
        rate_hz: float = 30.0,
        planner: LivePlanner | None = None,
        record: bool = True,
    ):
        if policy not in LIVE_POLICIES:
            why = " (it needs the future)" if policy == "oracle" else ""
            raise InputError(f"policy {policy!r}: expected one of {', '.join(LIVE_POLICIES)} for live tracking{why}")
        if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
            raise InputError(f"rate: expected frames per second > 0, got {rate_hz!r}")
        self.planner = planner if planner is not None else LivePlanner(scene)
        self.policy, self.rate_hz = policy, float(rate_hz)
        self.settings = settings if settings is not None else PolicySettings()
        cell = self.planner.cell
        reachable = np.flatnonzero(cell.kinematics.reachable)
        if not len(reachable):
            raise InputError("live tracking: no reachable view in this cell")
        self.start = int(reachable[0]) if start is None else int(start)
        if not 0 <= self.start < cell.dome.n_views or not cell.kinematics.reachable[self.start]:
            raise InputError(f"start view {self.start + 1}: unreachable or not a view of this dome")
        # every move timed up front (the cell's set-up, not a frame's work): the longest bounds the history
        self.transits = transits_for(self._frames_of([cell.frame(np.zeros(cell.dome.n_views))]), self.settings.limits)
        transit_frames, _ = self.transits.tables()
        keep = 2 * int(transit_frames.max(initial=0)) + 8
        self._frames: RecentFrames = RecentFrames(keep)
        self._cone: RecentFrames[np.ndarray] = RecentFrames(keep)
        self._watch: RecentFrames[np.ndarray] = RecentFrames(keep)
        self.occupancy = Occupancy(self._cone, self._watch if policy == "predictive" else None, _BeyondOnDemand(self))
        self._current: Sensed | None = None  # the frame being stepped: its depth images, for the sweep check
        self._beyond: tuple[int, np.ndarray, float] | None = None  # (frame, voxels, ms) of the current frame
        self._beyond_before: tuple[int, np.ndarray, float] | None = None  # the previous frame's, if read
        self._arm: ArmStepper | None = None
        self._choose = None
        self.record = bool(record)
        self.steps: list[TrackerStep] = []  # light: no images

    @property
    def frames_seen(self) -> int:
        return len(self._frames)

    def _frames_of(self, frames) -> SequenceFrames:
        return SequenceFrames("live", "full", self.rate_hz, np.zeros(0, dtype=np.int64), frames, {})

    def sense(self, frame: SensorFrame) -> Sensed:
        """Read a frame for this tracker's policy (share it with `step(frame, sensed)` of other
        trackers of the same cell and policy). A frame without ``arm_joints`` is self-filtered
        at the configuration commanded now (module docstring)."""
        clock = time.perf_counter()
        if frame.arm_joints is None:
            k = len(self._frames)
            commanded = (
                self._arm.joints_at(k) if self._arm is not None else self.planner.cell.kinematics.joints[self.start]
            )
            frame = replace(frame, arm_joints=np.asarray(commanded, dtype=np.float64))
        depths = self.planner.depths_of(frame)
        occupancy = self.planner.occupancy(frame, depths, watch=self.policy == "predictive", beyond=False)
        return Sensed(frame, depths, occupancy, (time.perf_counter() - clock) * 1e3)

    def beyond(self, k: int) -> np.ndarray:
        """(B, 3) world m: frame k's sweep-region voxels beyond the cone, read on first ask; only
        the current frame's depth images are kept, so only the current frame can be read (and the
        previous one's, if it was, asked again: a moving arm's check compares the two)."""
        for kept in (self._beyond, self._beyond_before):
            if kept is not None and kept[0] == k:
                return kept[1]
        sensed = self._current
        if k != len(self._frames) - 1 or sensed is None:
            raise IndexError(f"frame {k}: the space beyond the cone is read for the current frame only")
        clock = time.perf_counter()
        voxels = self.planner.obstacles_beyond_cone(sensed.depths, sensed.frame)
        self._beyond = (k, voxels, (time.perf_counter() - clock) * 1e3)
        return voxels

    def step(self, frame: SensorFrame, sensed: Sensed | None = None, hold: bool = False) -> TrackerStep:
        """The arm at this frame (`TrackerStep`): sense it (or take ``sensed``), choose at rest,
        check a move's sweep, advance the arm by one frame. ``hold``: start no move at this frame
        (the arm at rest keeps its view; a move under way goes on): a live node's frame without
        fresh data from every sensor (`planner.io.ros.live_node`)."""
        sensed = self.sense(frame) if sensed is None else sensed
        cell = self.planner.cell
        k = len(self._frames)
        planner_frame = cell.frame(sensed.occupancy.counts)
        self._frames.append(planner_frame)
        self._current = sensed
        self._cone.append(sensed.occupancy.cone)
        self._watch.append(sensed.occupancy.watch)
        if self._arm is None:
            frames = self._frames_of(self._frames)
            self._choose = causal_chooser(self.policy, frames, self.settings, self.occupancy)
            avoid = avoids_collisions(self.policy)
            stop = self.settings.stop if stops_in_transit(self.policy) else None
            margin = self.settings.stop_margin
            self._arm = ArmStepper(
                self.transits, planner_frame, self.start, self.rate_hz, self.occupancy, avoid, stop, margin
            )
        assert self._choose is not None
        arm = self._arm.step(k, _holding(self._choose) if hold else self._choose, hold)
        beyond_ms = self._beyond[2] if self._beyond is not None and self._beyond[0] == k else 0.0
        self._current, self._beyond, self._beyond_before = None, None, self._beyond  # its images are not kept
        command = None
        if arm.started is not None:
            i, j, _ = arm.started
            command = time_path(np.stack([cell.kinematics.joints[i], cell.kinematics.joints[j]]), self.settings.limits)
        elif arm.stop == "resume":  # from where the arm stopped to the target it was heading to
            target = cell.kinematics.joints[self._arm.heading]
            command = time_path(np.stack([arm.joints, target]), self.settings.limits)
        occluded = bool(occluded_views(planner_frame, self.settings.m0)[arm.camera_view])
        result = TrackerStep(
            k,
            float(frame.stamp),
            arm,
            occluded,
            sensed.occupancy.counts,
            sensed.ms,
            beyond_ms,
            command,
            arm.stop == "stop",
        )
        if self.record:
            self.steps.append(result)
        return result

    @property
    def heading(self) -> int:
        """The view (0-based) the arm is on, or heading to (in transit, or stopped on the way)."""
        return self.start if self._arm is None else self._arm.heading

    def run(self) -> Run:
        """The frames so far as a `planner.tracking.policies.Run` (its metrics, as `simulate`'s)."""
        if self._arm is None or not self.record:
            raise InputError("live tracker: no recorded frames (none tracked yet, or record=False)")
        steps = self.steps
        return Run(
            self.policy,
            self.start,
            self.rate_hz,
            np.array([s.arm.held for s in steps], dtype=np.int64),
            np.array([s.arm.camera_view for s in steps], dtype=np.int64),
            np.array([s.occluded for s in steps], dtype=bool),
            tuple(self._arm.moves),
            self._arm.path_m,
            self._arm.joint_rad,
            np.array([s.arm.plan_ms for s in steps]),
            self._arm.collisions,
            np.array([s.arm.camera_position_in_world for s in steps]).reshape(-1, 3),
            self._arm.contacts,
            tuple(self._arm.halts),
        )

    def trajectory(self) -> Trajectory:
        """The joint trajectory of the whole run so far (`planner.tracking.policies.Run.trajectory`): the
        motion the steps' commands make."""
        return self.run().trajectory(self.planner.cell.kinematics.joints, self.settings.limits)


def _holding(choose):
    """A chooser that keeps the held view (a watching one still watches the frame)."""

    def keep(k: int, held: int, rested: float) -> int:
        return held

    return WatchingChooser(keep, choose.observe) if isinstance(choose, WatchingChooser) else keep


def frame_timing(frame_ms: Sequence[float], trackers: Sequence[LiveTracker]) -> dict:
    """A live run's cost per frame (ms) with the first frame apart: it is cold (numba's first
    calls, the caches' first fill) and would skew a short run's figures. ``frame_ms``: each
    frame's time from sensor frame to every tracker's arm state; ``trackers``: those that ran
    (their recorded steps). frame_ms_median / frame_ms_p95 / sense_ms_median over frames 1…
    (None with one frame), first_frame_ms and first_sense_ms the first frame's; sweep_checks:
    the steps that read the space beyond the cone (every frame), beyond_ms_median over those of
    frames 1… (0 if none); trackers: how many."""
    frame_ms = [float(ms) for ms in frame_ms]
    if not frame_ms or not trackers:
        raise InputError("live timing: no frame tracked")
    later = frame_ms[1:]
    sense = [s.sense_ms for s in trackers[0].steps]
    checks = [(s.k, s.beyond_ms) for live in trackers for s in live.steps if s.beyond_ms > 0]
    beyond_later = [ms for k, ms in checks if k > 0]
    return {
        "frame_ms_median": float(np.median(later)) if later else None,
        "frame_ms_p95": float(np.percentile(later, 95)) if later else None,
        "sense_ms_median": float(np.median(sense[1:])) if len(sense) > 1 else None,
        "first_frame_ms": frame_ms[0],
        "first_sense_ms": float(sense[0]) if sense else None,
        "sweep_checks": len(checks),
        "beyond_ms_median": float(np.median(beyond_later)) if beyond_later else 0.0,
        "trackers": len(trackers),
    }
