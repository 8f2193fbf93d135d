"""Tracking that looks ahead and moves the arm in real time (the paper's future work, sec. 8).

The paper's dynamic experiment teleports the camera: at frame k it holds the view chosen at frame
k − 1. Here the camera follows the UR10's joint trajectory (`planner.cell.motion_timing`: synchronised
trapezoids at the UR10's joint limits): a move decided at frame k leaves then and arrives
`move_duration` later; until it arrives the camera is *in transit*, its actual pose interpolated
from the joint trajectory, and whether the target is occluded in the camera is judged by the
occlusion of the facet nearest to the camera's actual direction from the target (the issue's
"at least by the occlusion of the nearest facet"). A policy decides only while the arm is at rest.

Policies (`POLICIES`):

* ``paper`` — eq. 15 on every frame at rest (as `planner.tracking.sequence_tracking`, but with real motion).
* ``hysteresis`` — eq. 15's choice is taken only when the held view is occluded, or when its
  P_total beats the held view's by more than ``margin``; and not before ``dwell_s`` at rest.
* ``predictive`` (with hysteresis) — two predictors look ahead: the occluders inside the dome
  are tracked as clusters at constant velocity (`planner.tracking.predict.cluster_tracks.OcclusionPredictor`), and the
  moving fronts of the occupied space around it are extrapolated onto the dome
  (`planner.tracking.predict.fronts`, from the watch region of `planner.perception.watch_region`:
  it sees a hand before it enters).
  The camera leaves a free view only when it is *threatened*: predicted occluded within
  ``threat_s`` by the tracks, or by ≥ ``threat_voxels`` front voxels, or with a learned hazard
  ≥ ``hazard_threshold`` (`planner.tracking.predict.hazard`: where the occupied space is relative to the view's
  line of sight, fitted on the benchmark's tuning seeds). Then (and when the held
  view is occluded) staying and eq. 15's best candidates are scored by the frames the target
  would be visible over the transit and the dwell, in transit on the move's own facets
  (`predictive_chooser`; a hazardous candidate counts occluded from ``hazard_from_s`` on); a
  move is taken when it wins by more than ``gain_frames`` frames (ties: staying, then eq. 15's
  order).
* ``oracle`` — dynamic programming over the whole sequence with the future known
  (`planner.tracking.oracle_path.oracle_path` in this module's model of a moving camera, `Transits.tables`;
  unsafe moves blocked per frame): the lower bound on occluded frames + λ · moves.

Metrics per run (`Run.metrics`): the fraction of frames with the target occluded in the camera,
moves, camera path length (m, the camera's positions along the joint trajectory), joint travel
(rad, Σ of each move's joint distance), frames in transit, and planning ms per frame.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.base.errors import InputError
from planner.cell.motion_timing import UR10_LIMITS, JointLimits, Trajectory, time_path
from planner.cell.protective_stop import StopModel
from planner.core.decision import next_view, occluded_views
from planner.core.objective import PAPER_M0, Weights
from planner.perception.live_planner import planner_for, sequence_sensor_frame
from planner.tracking.arm_stepper import (
    STOP_MARGIN,
    ArmStepper,
    Chooser,
    Occupancy,
    WatchingChooser,
    frame_obstacles,
    lasting_voxels,
    move_collides,
    move_meets_fronts,
    transit_meets,
    transits_for,
)
from planner.tracking.oracle_path import move_count_cost, oracle_path, path_problem
from planner.tracking.predict.cluster_tracks import OcclusionPredictor
from planner.tracking.predict.fronts import FrontPredictor, FrontSettings
from planner.tracking.predict.hazard import (
    SHIPPED_MODEL,
    HazardModel,
    hazard_features,
    load_hazard_model,
    neighbour_matrix,
)
from planner.tracking.predict.occlusion_history import OcclusionHistory
from planner.tracking.sequence_tracking import SequenceFrames, move_reason

POLICIES = ("paper", "hysteresis", "predictive", "oracle")
ORACLE_REPLANS = 50


@functools.lru_cache(maxsize=1)
def shipped_hazard_model() -> HazardModel | None:
    """The hazard model shipped in datasets/models/hazard.json (`benchmarks/fit_hazard.py`), or None
    where there is none (predictive then goes by the fronts alone)."""

    return load_hazard_model(SHIPPED_MODEL) if SHIPPED_MODEL.is_file() else None


@dataclass(frozen=True)
class PolicySettings:
    """How the tracking policies decide (each field says what it is where it is declared)."""

    #: eq. 15's weights and occlusion threshold, as the paper's planner uses them.
    weights: Weights = field(default_factory=Weights.paper)
    m0: int = PAPER_M0
    #: s at rest before a hysteresis (or predictive) move.
    dwell_s: float = 0.5
    #: the P_total gain a hysteresis move needs while the held view is free.
    margin: float = 0.05
    #: s, how far ahead the predictions reach.
    horizon_s: float = 1.0
    #: predicted visible frames a predictive move must win by over staying.
    gain_frames: int = 3
    #: the oracle's λ: the occluded frames a move is worth.
    move_penalty: float = 3.0
    #: the UR10's joint limits, which time every move.
    limits: JointLimits = UR10_LIMITS
    #: s between the predicted times.
    prediction_step_s: float = 0.1
    #: eq. 15's best views a predictive choice weighs against staying.
    candidates: int = 12
    #: the moving fronts' settings (`planner.tracking.predict.fronts`).
    fronts: FrontSettings = field(default_factory=FrontSettings)
    #: s, how soon a predicted occlusion of the held view makes a predictive policy weigh leaving it.
    threat_s: float = 0.2
    #: front voxels (2 cm) on the held view that make such a threat.
    threat_voxels: int = 8
    #: the cluster tracks too (`planner.tracking.predict.cluster_tracks`; off: not built).
    tracks: bool = False
    #: the learned hazard (`planner.tracking.predict.hazard`): the shipped model by default, None: none.
    hazard: HazardModel | None = field(default_factory=shipped_hazard_model)
    #: the probability that makes a view threatened.
    hazard_threshold: float = 0.6
    #: s, from when a threatened view counts as occluded in the scoring.
    hazard_from_s: float = 0.2
    #: s, the memory of the per-view occlusion history (`planner.tracking.predict.occlusion_history`); 0: not used.
    history_s: float = 0.0
    #: s beyond the predictions' window a candidate counts visible for its expected share (1 − history).
    history_horizon_s: float = 3.0
    #: the held view's history share (occluded) from which a free, unthreatened predictive camera
    #: weighs leaving it for a view the recent work left alone (as when threatened); 1: never.
    history_leave: float = 1.0
    #: a predictive move is not made when the moving fronts would meet it on its way and staying
    #: would not (`planner.tracking.arm_stepper.move_meets_fronts`): the next best, or staying. Off:
    #: on the recorded people it added occluded frames and plan time without fewer collisions
    #: (docs/results/tracking.md).
    avoid_fronts: bool = False
    #: the arm's protective stop in transit (`planner.tracking.arm_stepper.ArmStepper`; e.g.
    #: `planner.cell.protective_stop.StopModel()`) for the causal policies that avoid collisions
    #: (`stops_in_transit`); None (default): the arm never stops on the way. Off by default: on the
    #: mocap benchmark's held-out people it took predictive to 0 collisions and 0 contacts but from
    #: 92 to 325 occluded frames (paper: 178; docs/results/tracking.md).
    stop: StopModel | None = None
    #: m, the clearance from what the sensors see that a stopping arm keeps: its moves leave with
    #: it, it stops short of it, it goes on with it (`planner.tracking.arm_stepper.STOP_MARGIN`).
    stop_margin: float = STOP_MARGIN


@dataclass(frozen=True, eq=False)
class Run:
    """One policy through one sequence from one start (0-based views, frames 0..K−1).

    held: (K,) the view the camera is on at each frame, −1 in transit; camera_view: (K,) the facet
    nearest to the camera's actual direction; occluded: (K,) the target occluded in the camera
    (that facet occluded in the frame); moves: (frame decided, from, to, duration s); plan_ms: (K,)
    ms the policy took at each frame: choosing at rest, watching in transit (NaN if it does not);
    camera_positions_in_world: (K, 3) m, where the camera is at each frame (the view's position at
    rest, FK in transit); halts: the protective stops on the way (`ArmStepper.halts`: frame asked,
    frame the arm went on or −1, where it stopped (6,) rad, the view it went on to — the move's
    target or back to the view it left — or −1)."""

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
    halts: tuple[tuple[int, int, np.ndarray, int], ...] = ()

    def trajectory(self, joints: np.ndarray, limits: JointLimits = UR10_LIMITS) -> Trajectory:
        """The run's UR10 joint trajectory (`planner.cell.motion_timing.time_path`): from the start through each
        move's target (``joints``: (N, 6) rad per view), each move leaving at the frame it was
        decided — the motion the simulation's camera makes, for a robot's driver. A protective
        stop is a waypoint where the arm stopped, left when it went on (to the target, or back):
        the braking there is the robot's (its controller's stop), so this times it as a
        rest-to-rest move to that point."""
        joints = np.asarray(joints, dtype=np.float64)
        waypoints, leaves = [joints[self.start]], []
        for index, (k, _, to, _) in enumerate(self.moves):
            next_move = self.moves[index + 1][0] if index + 1 < len(self.moves) else len(self.held)
            leave, stopped, end = k / self.rate_hz, False, to
            for asked, went, where, way in self.halts:
                if k < asked < next_move:  # a stop on this move's way
                    waypoints.append(where)
                    leaves.append(leave)
                    stopped = went < 0
                    if stopped:  # still stopped at the run's end
                        break
                    leave, end = went / self.rate_hz, way
            if stopped:
                break
            waypoints.append(joints[end])
            leaves.append(leave)
        return time_path(np.asarray(waypoints), limits, not_before=leaves)

    def decision_records(self, joints: np.ndarray) -> list[dict]:
        """One record per frame for JSON Lines (`dnbv track --policy/--live --decisions`), as
        `planner.tracking.sequence_tracking.decision_records` with the policy and the moving arm: the
        policy, the start, the stamp (s, frame / rate), the frame, the view held at rest (1-based;
        None in transit), the view the arm is on or heading to (the target of a move leaving at
        this frame or under way; a detour's first view), the facet nearest the camera, that
        view's six UR10 joints (``joints``: (N, 6) rad per view), whether the target is occluded
        in the camera, and the reason: stay / held view occluded / better view / in transit."""
        joints = np.asarray(joints, dtype=np.float64)
        leaving = {k: to for k, _, to, _ in self.moves}
        going_on = {went: way for _, went, _, way in self.halts if went >= 0}  # after a stop: on, or back
        records, heading = [], self.start
        for k in range(len(self.held)):
            held = int(self.held[k])
            if held >= 0:
                heading = leaving.get(k, held)
            elif k in going_on:
                heading = going_on[k]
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
            "protective_stops": len(self.halts),
            "plan_ms_per_frame": float(np.nanmedian(decided)) if np.isfinite(decided).any() else 0.0,
            # all the policy's work over all the frames (a predictor's watching in transit included)
            "plan_ms_mean": float(np.nansum(self.plan_ms) / k) if k else 0.0,
        }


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
    stop = settings.stop if stops_in_transit(policy) else None
    transits = transits_for(frames, settings.limits)
    arm = ArmStepper(transits, first, start, frames.rate_hz, occluders, avoid, stop, settings.stop_margin)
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
        tuple(arm.halts),
    )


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
    watch: per frame the watch region's occupied voxel centres (W, 3), world (`planner.perception.watch_region`),
    or None (the tracks alone).

    At rest, free and not threatened (no prediction of the held view's occlusion within
    ``threat_s``: by the tracks at m0, or by ≥ ``threat_voxels`` front voxels; no hazard ≥
    ``hazard_threshold``, `planner.tracking.predict.hazard`, computed for the held view only), the camera stays:
    the predictions further ahead are too often wrong to leave on (a hand slows, turns;
    docs/method-notes.md). Otherwise eq. 15's ``candidates`` best views and staying are scored by the
    frames the target would be visible in the camera over a common window — the longest
    candidate's transit plus the dwell — the camera on the move's own facets in transit
    (`Move.facets`) and on the view after it. Visibility at offset s: now known at s = 0, then the
    prediction at the nearest of the horizons (every ``prediction_step_s`` up to ``horizon_s``;
    the fronts' capped at their own ``horizon_s``), the last held beyond it. The best moves when
    it wins by more than ``gain_frames`` and the dwell is over (at once if the held view is
    occluded); lost with nothing better predicted, eq. 15's choice is taken, as the paper."""

    first = frames.frames[0]
    rate = frames.rate_hz
    fronts = FrontPredictor(first.dome, first.scene.projection, settings.fronts) if watch is not None else None
    # The cluster tracks only when asked for (``settings.tracks``) or without a watch region (no
    # fronts to go by): otherwise they are neither built nor queried.
    predictor = (
        OcclusionPredictor(first.dome, first.scene.projection, settings.m0)
        if settings.tracks or fronts is None
        else None
    )
    horizons = prediction_times(settings.horizon_s, settings.prediction_step_s)
    transits = transits_for(frames, settings.limits)
    transits.tables()  # every move timed up front: the cell's set-up, not a frame's work
    dwell = int(np.ceil(settings.dwell_s * rate - 1e-9))
    soon = horizons <= settings.threat_s + 1e-9  # the horizons a threat to the held view counts at
    hazard = settings.hazard if fronts is not None else None
    late = horizons >= settings.hazard_from_s - 1e-9  # the horizons a hazardous view counts occluded at
    neighbours = neighbour_matrix(first.dome)
    observed = {-1}
    history = OcclusionHistory(first.dome.n_views, settings.history_s, rate) if settings.history_s > 0 else None
    beyond = int(round(settings.history_horizon_s * rate))  # frames the history speaks for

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
            if predictor is not None:
                predictor.observe(j / rate, occluders[j])
            if fronts is not None and watch is not None:
                fronts.observe(j / rate, watch[j])
            if history is not None:
                history.observe(occluded_views(frames.frames[j], settings.m0))
            observed.add(j)

    def choose(k: int, held: int, rested: float) -> int:
        observe_up_to(k)
        decision = next_view(frames.frames[k], held, settings.weights, settings.m0)
        if predictor is not None:
            predicted = predictor.predict(horizons).occluded  # (T, N)
        else:
            predicted = np.zeros((len(horizons), first.dome.n_views), dtype=bool)  # no tracks: all free
        threatened = bool(predicted[soon, held].any())
        if fronts is not None:
            front_counts = fronts.counts(horizons)
            threatened |= bool((front_counts[soon, held] >= settings.threat_voxels).any())
            predicted |= front_counts >= settings.fronts.min_voxels
        if hazard is not None and not decision.occluded[held] and not threatened:
            threatened = bool(hazardous(k, [held], decision.occluded)[0])
        wary = (  # 1 (the default) never: a view free now has a share below 1, so skip the shares
            history is not None
            and settings.history_leave < 1.0
            and rested >= settings.dwell_s
            and history.shares()[held] >= settings.history_leave
        )
        if not decision.occluded[held] and not threatened and not wary:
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
        visible = free[sample.astype(np.int64)[None, :], on].sum(axis=1).astype(np.float64)  # (C,)
        if history is not None:  # beyond the window: the share of the recent frames each view was free
            visible += beyond * (1.0 - history.shares()[np.asarray(candidates)])
        best = int(np.argmax(visible))  # ties: staying, then eq. 15's order
        if decision.occluded[held] and best == 0 and decision.next != held:
            # lost and no better prediction: as the paper, unless a hand is coming into its path
            return held if meets_fronts(held, decision.next) else decision.next
        if rested >= settings.dwell_s or decision.occluded[held]:
            for row in np.argsort(-visible, kind="stable"):  # the best first; ties as argmax
                if row == 0 or visible[row] - visible[0] <= settings.gain_frames:
                    break  # staying is as good
                if not meets_fronts(held, candidates[row]):
                    return candidates[row]
        return held

    def meets_fronts(held: int, view: int) -> bool:
        """The move held → view would meet the fronts on its way (`move_meets_fronts`) where staying
        would not: a move away from a hand heading for the arm is no worse than waiting for it."""
        if not settings.avoid_fronts or fronts is None:
            return False
        move, front = transits.move(held, view), settings.fronts
        args = (rate, front.horizon_s, front.voxel_size)
        if not move_meets_fronts(transits.robot, first.kinematics, move, held, fronts.fronts, *args):
            return False
        return not move_meets_fronts(transits.robot, first.kinematics, move.staying(), held, fronts.fronts, *args)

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

    first = frames.frames[0]
    kin = first.kinematics
    n_frames, n = len(frames.frames), first.dome.n_views
    occluded = np.array([occluded_views(f, settings.m0) for f in frames.frames])
    transits = transits_for(frames, settings.limits)
    transit_frames, transit_views = transits.tables()
    blocked = np.zeros((n_frames, n, n), dtype=bool)
    checked: dict[tuple[int, int, int], bool] = {}
    problem = (occluded, kin.reachable, int(start), move_count_cost(n), transit_frames, settings.move_penalty)
    in_transit = path_problem(*problem, transit_views).transit_cost_table()  # the same for every plan
    lasting_of: dict[int, list] = {}  # frame → its lasting voxels: the moves checked share their frames
    witnesses: dict = {}  # move → the obstacles it met: a move blocked frame after frame is swept again rarely
    obstacles_of: dict[tuple[int, int], tuple] = {}  # (frame, view) → its obstacles, the arm there self-filtered

    def lasting(k: int) -> list:
        if k not in lasting_of:
            assert occluders is not None
            lasting_of[k] = lasting_voxels(occluders, k, first.grid.voxel_size)
        return lasting_of[k]

    for _ in range(ORACLE_REPLANS):
        path = oracle_path(
            *problem,
            transit_views,  # the simulation's own model of the camera in transit
            blocked,
            in_transit,
        )
        # the DP dates a move at its first transit frame, one after the simulation decides it
        planned = [(max(first_in_transit - 1, 0), i, j) for first_in_transit, i, j in path.move_list]
        if occluders is None:
            break

        def is_unsafe(move: tuple[int, int, int]) -> bool:
            if move not in checked:
                k, i, j = move
                robot, frame = transits.robot, frames.frames[k]
                if (k, i) not in obstacles_of:  # every move from view i at frame k sweeps the same
                    obstacles_of[k, i] = frame_obstacles(robot, kin.joints[i], occluders, k, frame)
                from_i = obstacles_of[k, i]
                checked[move] = move_collides(
                    robot, kin, i, j, occluders, k, frame, witnesses, from_i
                ) or transit_meets(
                    robot, kin, transits.move(i, j), i, k, occluders, frame, lasting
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
    tracker runs, `planner.tracking.live_tracker`); ``occupied``: per frame the occupied voxels (`Occupancy`, or
    the cone's SEEN centres), predictive's input."""
    if policy == "paper":
        return paper_chooser(frames, settings)
    if policy == "hysteresis":
        return hysteresis_chooser(frames, settings)
    assert policy == "predictive" and occupied is not None, policy
    watch = occupied.watch if isinstance(occupied, Occupancy) else None
    return predictive_chooser(frames, occupied, settings, watch)


def stops_in_transit(policy: str) -> bool:
    """The causal policies that avoid collisions (hysteresis, predictive) also stop the arm on the
    way when a hand comes near its path (`PolicySettings.stop`). Not the paper's (it moves into
    occupied space and counts it), not the oracle's (it knows which moves a hand will come into,
    and plans with the moves' nominal timing)."""
    return policy in ("hysteresis", "predictive")


def avoids_collisions(policy: str) -> bool:
    """Every policy but the paper's detours or waits where a move's sweep meets occupied voxels;
    the paper's makes the move, counted in its collisions."""
    return policy != "paper"


def occluding_voxels(sequence, frame_numbers: Sequence[int] | np.ndarray) -> Occupancy:
    """The frames' occupied space (`Occupancy`: the cone's SEEN voxels and the watch region's),
    from the live planner on each frame's sensor data."""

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
