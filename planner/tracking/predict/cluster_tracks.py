"""Foresight for tracking (the paper's future work, sec. 8): predict the occlusion of
the dome's views over the next second, and the best path a planner could take if it knew the
future (the oracle, a lower bound for any policy).

Two pure pieces the tracking policies build on:

* **Predictor** (`OcclusionPredictor`, over the functions `cluster_voxels`, `update_tracks`,
  `predict_counts`): from the occluding voxel centres of consecutive frames at known stamps it
  tracks the occluders and extrapolates them to horizon times τ, giving the predicted counts
  m^i_{t+τ} per view and the views occluded at m0 (eq. 7).
* **Oracle** (`oracle_path`): dynamic programming over a whole sequence whose per-frame
  occlusion is known, minimising occluded frames + λ · move cost, optionally with the camera in
  transit (counted occluded) while it moves. `brute_force_path` is its definition by exhaustion,
  `stay_path` and `greedy_path` the naive baselines, `evaluate_path` the cost of any path.

Predictor model (choices, assumptions, failure modes):

* **Input.** Per frame, the occluding voxel centres (M, 3) in world metres — the SEEN voxels in
  the dome's cone, or a padded region around it so occluders are tracked before they enter.
  Static scenery (table, fixtures) must be left out: it would be one big stationary cluster.
  Voxels within the target clearance (`ProjectionSettings.target_clearance`) are dropped on the
  way in, so a hand touching the target is not merged with it, and predicted voxels that move
  into the clearance never count (`project_to_views`, the same rule as the live counts).
* **Clusters.** Each frame's voxels are split into connected components: two voxels are linked
  when their centres are within ``link_voxels`` voxel edges (default 2, so 26-neighbours and a
  one-voxel gap along an axis). A cluster is one rigid occluder.
* **Association.** Each track's centroid is extrapolated to the new stamp; a cluster may continue
  a track when its centroid is within ``max_speed · Δt + gate_slack_voxels · voxel_size`` of it
  (default 2 m/s, a fast hand). Tracks and clusters are paired by minimum total centroid
  distance (Hungarian assignment) inside the gate. An unpaired cluster starts a new track
  (entering occluder, velocity 0); an unpaired track coasts — still predicted with its last
  voxels and velocity — for ``coast`` s (default 0.1 s, three frames at 30 Hz: an occluder hidden
  behind another for a moment is not lost), then is dropped (leaving occluder).
* **Motion.** Constant velocity, translation only: each track's velocity is the least-squares
  slope of its centroid over its last ``history`` observations (default 5, i.e. smoothed over
  ~0.13 s at 30 Hz), its norm clipped at ``max_speed``. With one observation the velocity is
  the previous estimate (0 for a new track). Speeds below ``still_speed`` (default 0.03 m/s) are
  taken as 0: a partial, noisy view jitters the centroid of a resting occluder by millimetres per
  frame, which the fit would extrapolate into centimetres of drift over a second. When a
  cluster's voxel count changes by more than a factor ``resize_reset`` (default 2) between
  observations its centroid history restarts (a merge, a split or a large change of the visible
  part moves the centroid without the occluder moving), keeping the velocity it had.
* **Shape.** A track's shape is the union of its last ``shape_frames`` observations (default 3,
  0.1 s at 30 Hz), each moved to the last stamp at the track's velocity and snapped to the last
  observation's voxel lattice: voxels a noisy labelling misses in one frame are filled in from
  the others, and parts seen a moment ago still count. With ``shape_frames = 1`` it is the last
  observation.
* **Prediction.** Each track's shape is shifted by v · (t − t_obs) for each horizon time
  t = t_last + τ (t_obs: the track's last observation, earlier than t_last while it coasts),
  projected onto the dome (`project_to_views`) and counted per view: (T, N) counts; occluded
  where count ≥ m0. At τ = 0, with ``shape_frames = 1`` and no coasting track, the counts are the
  current counts (`count_occluders` of the input, minus the clearance).
* **Accuracy.** Which facets are occluded (count ≥ m0 = 3 at 1 cm voxels) hinges on the few
  voxels at the shadow's edge: shifting an exact occluder by 3 mm already changes one of its
  4–10 occluded facets in about one case in eight. So a position error at the horizon (velocity
  error × τ) shows as facets flipping at the shadow's edge rather than as a shadow in the wrong
  place; a policy should treat the predicted facets' neighbours as at risk.

Failure modes: accelerating or turning occluders (a hand slowing to grasp) overshoot, by
½ a τ² (a = 2 m/s² gives 0.25 m at 0.5 s — the horizon is only trustworthy over a few tenths of a
second for hands); rotation is not modelled (an arm swinging about the shoulder sweeps more
facets than its centroid's line predicts); only the seen surface is tracked, so the part of an
occluder that becomes visible as it moves is missing from the prediction, and a partly seen
occluder (entering the region, or half hidden) has a centroid that moves slower or faster than the
occluder; two occluders that touch become one cluster (one track continues with a jump the
resize reset absorbs, the other coasts and is dropped) and a cluster that splits starts a new
track at rest; an occluder that enters from outside the input region is first predicted at rest.

Oracle model: frame k's occlusion ``occluded[k]`` is known for all k. The camera holds ``start``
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

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import KDTree

from planner.core.dome import Dome
from planner.core.objective import PAPER_M0
from planner.core.occluder_projection import ProjectionSettings, count_occluders_per_time, project_to_views
from planner.core.voxel_grid import first_of_each_cell

# ---------------------------------------------------------------------------------------------
# Predictor
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PredictorSettings:
    """Tracking parameters (module docstring, "Predictor model").

    voxel_size: m, the grid's voxel edge; link_voxels: voxel edges, the clustering link radius;
    max_speed: m/s, the association gate and the velocity clip; gate_slack_voxels: voxel edges
    added to the gate (centroid jitter); history: observations in the velocity fit (≥ 2);
    shape_frames: observations in a track's shape (1..history);
    coast: s a track is kept unobserved; still_speed: m/s, slower fits are taken as rest;
    resize_reset: voxel-count ratio that restarts a track's centroid history (> 1); min_voxels:
    smaller clusters are ignored (noise)."""

    voxel_size: float = 0.01
    link_voxels: float = 2.0
    max_speed: float = 2.0
    gate_slack_voxels: float = 3.0
    history: int = 5
    shape_frames: int = 3
    coast: float = 0.1
    still_speed: float = 0.03
    resize_reset: float = 2.0
    min_voxels: int = 1

    def __post_init__(self) -> None:
        positive = {"voxel_size": self.voxel_size, "link_voxels": self.link_voxels, "max_speed": self.max_speed}
        for name, value in positive.items():
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"PredictorSettings.{name}: expected a finite number > 0, got {value!r}")
        if not (np.isfinite(self.gate_slack_voxels) and self.gate_slack_voxels >= 0):
            raise ValueError(f"PredictorSettings.gate_slack_voxels: expected ≥ 0, got {self.gate_slack_voxels!r}")
        if not (np.isfinite(self.coast) and self.coast >= 0):
            raise ValueError(f"PredictorSettings.coast: expected ≥ 0 s, got {self.coast!r}")
        if not (np.isfinite(self.still_speed) and 0 <= self.still_speed < self.max_speed):
            raise ValueError(f"PredictorSettings.still_speed: expected in [0, max_speed) m/s, got {self.still_speed!r}")
        if int(self.history) != self.history or self.history < 2:
            raise ValueError(f"PredictorSettings.history: expected an integer ≥ 2, got {self.history!r}")
        if int(self.shape_frames) != self.shape_frames or not 1 <= self.shape_frames <= self.history:
            raise ValueError(
                f"PredictorSettings.shape_frames: expected an integer in 1..history, got {self.shape_frames!r}"
            )
        if not self.resize_reset > 1:
            raise ValueError(f"PredictorSettings.resize_reset: expected > 1, got {self.resize_reset!r}")
        if int(self.min_voxels) != self.min_voxels or self.min_voxels < 1:
            raise ValueError(f"PredictorSettings.min_voxels: expected an integer ≥ 1, got {self.min_voxels!r}")

    @property
    def link_radius(self) -> float:
        """m: voxel centres closer than this are in one cluster."""
        return self.link_voxels * self.voxel_size * (1.0 + 1e-6)  # grid spacing exactly on the radius links

    def gate(self, dt: float) -> float:
        """m: how far a cluster's centroid may be from a track's predicted centroid after dt s."""
        return self.max_speed * dt + self.gate_slack_voxels * self.voxel_size


@dataclass(frozen=True)
class OccluderTrack:
    """One tracked occluder.

    track_id: int, unique in its predictor; stamps: (H,) s, its last H ≤ history observations
    (since the last resize reset), increasing; centroids: (H, 3) world m, the cluster centroid at
    each; recent: the voxel centres (V_k, 3) world m of its last ≤ shape_frames observations
    (those of the last stamps, oldest first); velocity: (3,) m/s; shape: (S, 3) world m, the
    recent observations moved to the last stamp at the velocity, on the last one's voxel lattice
    (the occluder as predicted)."""

    track_id: int
    stamps: np.ndarray
    centroids: np.ndarray
    recent: tuple[np.ndarray, ...]
    velocity: np.ndarray
    shape: np.ndarray

    @property
    def voxels(self) -> np.ndarray:
        """(V, 3) world m, the voxel centres of the last observation."""
        return self.recent[-1]

    @property
    def last_stamp(self) -> float:
        return float(self.stamps[-1])

    @property
    def centroid(self) -> np.ndarray:
        """(3,) world m, the last observed centroid."""
        return self.centroids[-1]

    def centroid_at(self, stamp: float) -> np.ndarray:
        """(3,) world m: the centroid extrapolated to ``stamp`` (s) at constant velocity."""
        return self.centroid + self.velocity * (stamp - self.last_stamp)

    @property
    def speed(self) -> float:
        return float(np.linalg.norm(self.velocity))


def registered_shape(
    stamps: np.ndarray, recent: tuple[np.ndarray, ...], velocity: np.ndarray, voxel_size: float
) -> np.ndarray:
    """(S, 3) world m: the union of the observations ``recent`` (voxel centres (V_k, 3) m at the
    last len(recent) of stamps (H,) s) moved to the last stamp at ``velocity`` (3,) m/s and
    snapped to the last observation's voxel lattice (edge ``voxel_size`` m), without repeats."""
    last = recent[-1]
    if len(recent) == 1 or len(last) == 0:
        return last
    times = np.asarray(stamps, dtype=np.float64)[-len(recent) :]
    moved = np.concatenate([v + (times[-1] - t) * velocity for v, t in zip(recent, times, strict=True)])
    origin = last[0]
    cells = np.round((moved - origin) / voxel_size).astype(np.int64)
    return origin + cells[first_of_each_cell(cells)] * voxel_size


def new_track(track_id: int, stamp: float, voxels: np.ndarray, velocity: np.ndarray | None = None) -> OccluderTrack:
    """A track seen once: at ``stamp`` s, voxel centres (V, 3) m, ``velocity`` (3,) m/s (default 0)."""
    v = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=np.float64)
    return OccluderTrack(track_id, np.array([stamp]), voxels.mean(axis=0)[None, :], (voxels,), v, voxels)


def cluster_voxels(centres: np.ndarray, link_radius: float) -> np.ndarray:
    """(M,) int64 cluster label 0..C−1 of each voxel centre (M, 3) m: connected components of the
    graph linking centres within ``link_radius`` m (labels in order of first voxel)."""
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    if len(centres) == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = KDTree(centres).query_pairs(link_radius, output_type="ndarray")
    n = len(centres)
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    # Relabel in order of first occurrence (connected_components already does, but do not rely on it).
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    return rank[inverse.reshape(-1)]


def fit_velocity(stamps: np.ndarray, centroids: np.ndarray, max_speed: float, still_speed: float = 0.0) -> np.ndarray:
    """(3,) m/s: least-squares slope of centroids (H, 3) m over stamps (H,) s (H ≥ 2), its norm
    clipped at ``max_speed`` m/s, and 0 below ``still_speed`` m/s."""
    t = np.asarray(stamps, dtype=np.float64)
    c = np.asarray(centroids, dtype=np.float64)
    dt = t - t.mean()
    velocity = (dt @ (c - c.mean(axis=0))) / float(dt @ dt)
    speed = float(np.linalg.norm(velocity))
    if speed < still_speed:
        return np.zeros(3)
    return velocity * (max_speed / speed) if speed > max_speed else velocity


def associate(predicted: np.ndarray, centroids: np.ndarray, gates: np.ndarray) -> list[tuple[int, int]]:
    """Pairs (track, cluster): minimum total distance between predicted track centroids (T, 3) m
    and cluster centroids (C, 3) m, each pair within its track's gate (T,) m."""
    if len(predicted) == 0 or len(centroids) == 0:
        return []
    distance = np.linalg.norm(predicted[:, None, :] - centroids[None, :, :], axis=2)
    feasible = distance <= gates[:, None]
    if not feasible.any():
        return []
    cost = np.where(feasible, distance, 1e6 + distance.max())  # an infeasible pair is never cheaper
    rows, cols = linear_sum_assignment(cost)
    return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if feasible[r, c]]


def _continue_track(track: OccluderTrack, stamp: float, voxels: np.ndarray, settings: PredictorSettings):
    ratio = len(voxels) / max(len(track.voxels), 1)
    if ratio > settings.resize_reset or ratio < 1.0 / settings.resize_reset:
        return new_track(track.track_id, stamp, voxels, track.velocity)
    stamps = np.append(track.stamps, stamp)[-settings.history :]
    centroids = np.vstack([track.centroids, voxels.mean(axis=0)])[-settings.history :]
    recent = (*track.recent, voxels)[-settings.shape_frames :]
    velocity = fit_velocity(stamps, centroids, settings.max_speed, settings.still_speed)
    shape = registered_shape(stamps, recent, velocity, settings.voxel_size)
    return OccluderTrack(track.track_id, stamps, centroids, recent, velocity, shape)


def update_tracks(
    tracks: tuple[OccluderTrack, ...],
    stamp: float,
    centres: np.ndarray,
    settings: PredictorSettings,
    next_id: int,
) -> tuple[tuple[OccluderTrack, ...], int]:
    """One frame of tracking: cluster the occluding voxel centres (M, 3) m observed at ``stamp``
    s, continue the tracks they belong to, start new ones, coast or drop the unobserved.

    Returns the tracks (continued and coasting ones in their input order, then new ones) and the
    next unused track id. ``stamp`` must be later than every track's last stamp."""
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    if tracks and stamp <= max(t.last_stamp for t in tracks):
        raise ValueError(f"stamp {stamp!r} s: expected later than the last observation")
    labels = cluster_voxels(centres, settings.link_radius)
    sizes = np.bincount(labels) if len(labels) else np.zeros(0, dtype=np.int64)
    kept = np.flatnonzero(sizes >= settings.min_voxels)
    order = np.argsort(labels, kind="stable")
    groups = np.split(centres[order], np.cumsum(sizes)[:-1]) if len(labels) else []
    clusters = [groups[c] for c in kept]
    centroids = np.array([c.mean(axis=0) for c in clusters]).reshape(-1, 3)
    predicted = np.array([t.centroid_at(stamp) for t in tracks]).reshape(-1, 3)
    gates = np.array([settings.gate(stamp - t.last_stamp) for t in tracks])
    pairs = dict(associate(predicted, centroids, gates))
    out: list[OccluderTrack] = []
    for i, track in enumerate(tracks):
        if i in pairs:
            out.append(_continue_track(track, stamp, clusters[pairs[i]], settings))
        elif stamp - track.last_stamp <= settings.coast + 1e-9:
            out.append(track)
    claimed = set(pairs.values())
    for c, voxels in enumerate(clusters):
        if c not in claimed:
            out.append(new_track(next_id, stamp, voxels))
            next_id += 1
    return tuple(out), next_id


def predict_counts(
    dome: Dome,
    tracks: tuple[OccluderTrack, ...],
    stamp: float,
    horizons: np.ndarray,
    settings: ProjectionSettings,
) -> np.ndarray:
    """(T, N) int64 predicted occluder counts per view at times stamp + horizons (T,) s: each
    track's shape moved at its velocity, projected onto the dome (module docstring)."""
    horizons = np.asarray(horizons, dtype=np.float64).reshape(-1)
    n_times, n_views = len(horizons), dome.n_views
    counts = np.zeros(n_times * n_views, dtype=np.int64)
    moved, times, still = [], [], []
    for track in tracks:
        if len(track.shape) == 0:
            continue
        if not np.any(track.velocity):  # at rest: the same at every horizon, projected once
            still.append(track.shape)
            continue
        offsets = np.outer(stamp - track.last_stamp + horizons, track.velocity)  # (T, 3) m
        moved.append((track.shape[None, :, :] + offsets[:, None, :]).reshape(-1, 3))
        times.append(np.repeat(np.arange(n_times), len(track.shape)))
    counts = counts.reshape(n_times, n_views)
    if moved:
        counts += count_occluders_per_time(dome, np.concatenate(moved), np.concatenate(times), n_times, settings)
    if still:
        views = project_to_views(dome, np.concatenate(still), settings)
        counts += np.bincount(views[views >= 0], minlength=n_views)[None, :]
    return counts


def default_horizons(horizon: float = 1.0, rate: float = 30.0) -> np.ndarray:
    """(T,) s: 1/rate, 2/rate, … up to ``horizon`` s (rate in Hz; T = floor(horizon · rate))."""
    return np.arange(1, int(np.floor(horizon * rate + 1e-9)) + 1, dtype=np.float64) / rate


@dataclass(frozen=True)
class Prediction:
    """horizons: (T,) s after the last observation; counts: (T, N) int64 predicted m^i per view;
    occluded: (T, N) bool, counts ≥ m0."""

    horizons: np.ndarray
    counts: np.ndarray
    occluded: np.ndarray

    def time_to_occlusion(self) -> np.ndarray:
        """(N,) s: the first horizon at which each view is predicted occluded, inf if never."""
        first = np.argmax(self.occluded, axis=0)
        return np.where(self.occluded.any(axis=0), self.horizons[first], np.inf)


class OcclusionPredictor:
    """Tracks the occluders of one dome frame by frame and predicts each view's occlusion.

    ``observe(stamp, centres)`` once per frame (stamps in s, increasing; centres (M, 3) world m,
    the occluding voxels), then ``predict(horizons)`` for the next τ ∈ horizons (T,) s. Model and
    failure modes: module docstring."""

    def __init__(
        self,
        dome: Dome,
        projection: ProjectionSettings | None = None,
        m0: int = PAPER_M0,
        settings: PredictorSettings | None = None,
    ):
        if isinstance(m0, bool) or int(m0) != m0 or m0 < 1:
            raise ValueError(f"m0: expected an integer ≥ 1, got {m0!r}")
        self.dome = dome
        self.projection = projection if projection is not None else ProjectionSettings()
        self.m0 = int(m0)
        self.settings = settings if settings is not None else PredictorSettings()
        self.tracks: tuple[OccluderTrack, ...] = ()
        self.stamp: float | None = None
        self._next_id = 0

    def reset(self) -> None:
        """Forget every track (a new sequence, or a jump in time)."""
        self.tracks, self.stamp, self._next_id = (), None, 0

    def clear_of_target(self, centres: np.ndarray) -> np.ndarray:
        """(M', 3): the centres (M, 3) m outside the target clearance (those are the target)."""
        centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
        to_target = centres - self.dome.target_in_world
        return centres[np.einsum("ij,ij->i", to_target, to_target) > self.projection.target_clearance**2]

    def observe(self, stamp: float, centres: np.ndarray) -> tuple[OccluderTrack, ...]:
        """Take one frame's occluding voxel centres (M, 3) world m at ``stamp`` s; returns the tracks."""
        stamp = float(stamp)
        if not np.isfinite(stamp):
            raise ValueError(f"stamp: expected a finite number of seconds, got {stamp!r}")
        if self.stamp is not None and stamp <= self.stamp:
            raise ValueError(f"stamp {stamp!r} s: expected later than the last frame's {self.stamp!r} s")
        self.tracks, self._next_id = update_tracks(
            self.tracks, stamp, self.clear_of_target(centres), self.settings, self._next_id
        )
        self.stamp = stamp
        return self.tracks

    def predict(self, horizons: np.ndarray | None = None) -> Prediction:
        """Predicted counts and occlusion at the last stamp + horizons (T,) s (default: every
        1/30 s up to 1 s). Before any observation everything is predicted free."""
        taus = default_horizons() if horizons is None else np.asarray(horizons, dtype=np.float64).reshape(-1)
        if np.any(~np.isfinite(taus)) or np.any(taus < 0):
            raise ValueError("horizons: expected finite times ≥ 0 s")
        if self.stamp is None:
            counts = np.zeros((len(taus), self.dome.n_views), dtype=np.int64)
        else:
            counts = predict_counts(self.dome, self.tracks, self.stamp, taus, self.projection)
        return Prediction(taus, counts, counts >= self.m0)


# ---------------------------------------------------------------------------------------------
# Oracle
# ---------------------------------------------------------------------------------------------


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
class _Problem:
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
        padded = np.ones((n_frames + depth, n + 1), dtype=bool)  # past the end, and column N: occluded
        padded[:n_frames, :n] = self.occluded
        table = np.zeros((n_frames, n, n))
        rows = np.arange(n_frames)[:, None, None]
        for s in range(depth):
            in_move = s < self.transit  # (N, N)
            if not in_move.any():
                break
            table += in_move * padded[rows + s, self.transit_views[None, :, :, s]]
        return table


def _problem(
    occluded, reachable, start, move_cost, transit_frames, move_penalty, transit_views=None, blocked=None
) -> _Problem:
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
    return _Problem(occ, holdable, int(start), weighted, transit, float(move_penalty), views, blocked)


def move_count_cost(n_views: int) -> np.ndarray:
    """(N, N) float: 1 for every move, 0 on the diagonal — λ then counts moves."""
    return 1.0 - np.eye(n_views)


def transit_frames_of(durations: np.ndarray, rate: float) -> np.ndarray:
    """(N, N) int64 frames a move occupies: ceil(duration[i, j] s · rate Hz) (0 for no motion)."""
    frames = np.ceil(np.asarray(durations, dtype=np.float64) * rate - 1e-9)
    return np.maximum(frames, 0).astype(np.int64)


def _walk(views: np.ndarray, problem: _Problem) -> ViewPath | None:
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
    path = _walk(
        views, _problem(occluded, reachable, start, move_cost, transit_frames, move_penalty, transit_views, blocked)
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
) -> ViewPath:
    """The optimal path with the future known: min occluded frames + λ · Σ move_cost.

    occluded: (K, N) bool per frame and view; reachable: (N,) bool; start: 0-based view held
    before frame 0; move_cost: (N, N) ≥ 0 per move (e.g. `move_count_cost`, joint distance in
    rad; inf forbids); transit_frames: (N, N) int frames in transit per move (None: all 0);
    move_penalty: λ ≥ 0; transit_views: (N, N, D) int, the view judged at each transit frame of
    each move, −1 counted occluded (None: every transit frame occluded); blocked: (K, N, N) bool,
    moves that may not start at frame k (a swept volume meeting that frame's occupied voxels).
    Ties: fewest moves, then staying, then the lowest view.

    Dynamic programming over C[r, j], the best cost of frames 0..r−1 ending on view j (row 0: the
    start, cost 0): C[r, j] = occ[r−1, j] + min_i C[r−1−d_ij, i] + o_ij(r−1−d_ij) + λ c_ij, with
    o_ij(k) the occluded transit frames of the move leaving at frame k (d_ij without
    transit_views), the diagonal (d = o = c = 0) being "stay". O(K · N² · D) time for the transit
    table, then one (N, N) gather per frame; O(K · N²) memory."""
    problem = _problem(occluded, reachable, start, move_cost, transit_frames, move_penalty, transit_views, blocked)
    occ, n_frames, n = problem.occluded, problem.occluded.shape[0], problem.occluded.shape[1]
    best = np.full((n_frames + 1, n), np.inf)
    moves = np.zeros((n_frames + 1, n), dtype=np.int64)
    came_from = np.zeros((n_frames + 1, n), dtype=np.int64)
    best[0, problem.start] = 0.0
    source = np.broadcast_to(np.arange(n)[:, None], (n, n))  # [i, j] = i
    target = source.T  # [i, j] = j
    in_transit = problem.transit_cost_table()  # [k, i, j]: occluded transit frames leaving at k
    allowed = np.isfinite(problem.move_cost) & problem.holdable[None, :]
    big = np.iinfo(np.int64).max // 4
    for r in range(1, n_frames + 1):
        rows = r - 1 - problem.transit  # [i, j]: the row the move leaves from
        valid = allowed & (rows >= 0)
        safe_rows = np.where(valid, rows, 0)
        if problem.blocked is not None:  # a move starts at its row (the first transit frame, or arrival)
            valid &= ~problem.blocked[safe_rows, source, target]
        step = in_transit[safe_rows, source, target] + problem.move_cost
        total = np.where(valid, best[safe_rows, source] + step, np.inf)
        n_moves = moves[safe_rows, source] + (source != source.T)
        lowest = total.min(axis=0)  # (N,)
        near = np.isfinite(total) & (total <= lowest + 1e-9 * (1.0 + np.abs(lowest)))
        fewest = np.where(near, n_moves, big).min(axis=0)
        candidates = near & (n_moves == fewest)
        stay = candidates[np.arange(n), np.arange(n)]
        choice = np.where(stay, np.arange(n), np.argmax(candidates, axis=0))
        best[r] = np.where(np.isfinite(lowest), lowest + occ[r - 1], np.inf)
        moves[r] = np.where(np.isfinite(lowest), n_moves[choice, np.arange(n)], 0)
        came_from[r] = choice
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
    path = _walk(views, problem)
    assert path is not None and abs(path.cost - final.min()) <= 1e-6 * (1.0 + abs(path.cost))
    return path


def brute_force_path(
    occluded: np.ndarray,
    reachable: np.ndarray,
    start: int,
    move_cost: np.ndarray,
    transit_frames: np.ndarray | None = None,
    move_penalty: float = 1.0,
    transit_views: np.ndarray | None = None,
    blocked: np.ndarray | None = None,
) -> ViewPath:
    """Reference for `oracle_path`: every assignment of a view or −1 (transit) to each frame,
    (N+1)^K of them, the valid one of least cost (then fewest moves). Tiny K and N only."""
    problem = _problem(occluded, reachable, start, move_cost, transit_frames, move_penalty, transit_views, blocked)
    n_frames, n = problem.occluded.shape
    if (n + 1) ** n_frames > 2_000_000:
        raise ValueError(f"brute force over {(n + 1) ** n_frames} paths: too many")
    best: ViewPath | None = None
    for views in itertools.product(range(-1, n), repeat=n_frames):
        path = _walk(np.array(views, dtype=np.int64), problem)
        if path is not None and (
            best is None or path.cost < best.cost - 1e-9 or (path.cost <= best.cost + 1e-9 and path.moves < best.moves)
        ):
            best = path
    assert best is not None  # staying on the start is always valid
    return best


def stay_path(occluded: np.ndarray, start: int) -> np.ndarray:
    """(K,) int64: the camera never moves."""
    return np.full(len(np.asarray(occluded)), int(start), dtype=np.int64)


def greedy_path(
    occluded: np.ndarray,
    reachable: np.ndarray,
    start: int,
    move_cost: np.ndarray,
    transit_frames: np.ndarray | None = None,
) -> np.ndarray:
    """(K,) int64 (−1 in transit): the reactive baseline. Whenever the held view is occluded at
    frame k, move to the free reachable view of least move cost at frame k (ties: lowest view),
    if any and if the move arrives by the last frame; otherwise stay."""
    problem = _problem(occluded, reachable, start, move_cost, transit_frames, 0.0)
    occ, n_frames = problem.occluded, len(problem.occluded)
    raw_cost = np.asarray(move_cost, dtype=np.float64)
    views = np.full(n_frames, -1, dtype=np.int64)
    held, k = problem.start, 0
    while k < n_frames:
        if occ[k, held]:
            free = problem.holdable & ~occ[k] & np.isfinite(raw_cost[held]) & (k + problem.transit[held] < n_frames)
            free[held] = False
            if free.any():
                target = int(np.argmin(np.where(free, raw_cost[held], np.inf)))
                arrive = k + int(problem.transit[held, target])
                views[k:arrive] = -1
                views[arrive] = held = target
                k = arrive + 1
                continue
        views[k] = held
        k += 1
    return views
