"""Moving fronts: per-voxel motion of the occupied space between frames, extrapolated onto the
dome (the predictor that sees occluders coming).

`planner.tracking.predict.cluster_tracks.OcclusionPredictor` tracks rigid clusters inside the dome, which fails twice
in a cell with people: a hand is invisible to it until it is inside the dome, and around the dome
a person's arm and body are one cluster whose centroid barely moves while the hand does. Here no
object is tracked. What moves is read off the occupied voxels themselves (the watch region,
`planner.perception.watch_region`: the ball 0.35 m beyond the dome, 2 cm voxels):

* **Fronts.** At frame t, a voxel occupied now but not ``lag`` frames ago is *new*; it was
  reached by a surface that moved. Its displacement is taken from the nearest voxel occupied
  ``lag`` frames ago (the nearest-point flow of the leading edge: the front's motion along its
  normal), its velocity that displacement over the lag. A front is a new voxel whose displacement
  is at least ``min_shift_voxels`` voxels (slower: the labelling's jitter at a still surface,
  where a voxel flickers by one) and at most ``max_speed`` · lag (farther: no matching surface,
  a surface that came into view rather than moved). The leading edge of a hand is exactly the
  part that will occlude; the sides of a still body make no fronts.
* **Prediction.** Each front voxel moves at its velocity for τ ∈ horizons (at most
  ``horizon_s``: later horizons get that one's prediction), is projected onto the dome
  (`planner.core.occluder_projection.project_to_views`: inside the hemisphere, outside the target's clearance)
  and counted per view; a view is predicted occluded at τ when at least ``min_voxels`` front
  voxels land on it (the policy adds the current frame's occlusion, eq. 7 at m0). A 2 cm voxel
  holds ≈ 8 of the cone's 1 cm voxels, so one of them is already about m0 = 3; the default 8 was
  chosen on the benchmark's tuning seeds, where fewer made false alarms (docs/method-notes.md).
* **Velocity.** The nearest old voxel is never farther than the one the surface came from, so a
  front's speed is a lower bound: exact for the leading layer of a surface thicker than its
  shift over the lag, low for the layers behind it and for thin or small objects.

Failure modes: the nearest-point flow sees only motion along the front's normal (a forearm moving
along its own axis looks slow: the aperture problem); a hand slowing to grasp overshoots, by
½ a τ²; a surface uncovered by a moving hand reads as a front when the nearest old voxel is the
hand's (its velocity points from the hand to it); and the region ends 0.35 m beyond the dome, so a
fast hand (1.5 m/s) is seen ≈ 0.25 s before it enters.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial import KDTree

from planner.core.dome import Dome
from planner.core.occluder_projection import ProjectionSettings, count_occluders_per_time


@dataclass(frozen=True)
class FrontSettings:
    """How moving fronts are found and extrapolated (each field says what it is)."""

    #: frames between the compared occupancies (≥ 1).
    lag: int = 6
    #: voxel edges a front must have moved over the lag.
    min_shift_voxels: float = 2.5
    #: m/s, the farthest match.
    max_speed: float = 2.0
    #: front voxels on a view that predict it occluded.
    min_voxels: int = 8
    #: m, the watch region's lattice.
    voxel_size: float = 0.02
    #: s, the fronts are moved no farther ahead than this (a hand's constant velocity holds for a few
    #: tenths of a second: later horizons get the prediction at this one).
    horizon_s: float = 0.2

    def __post_init__(self) -> None:
        if int(self.lag) != self.lag or self.lag < 1:
            raise ValueError(f"FrontSettings.lag: expected an integer ≥ 1, got {self.lag!r}")
        if int(self.min_voxels) != self.min_voxels or self.min_voxels < 1:
            raise ValueError(f"FrontSettings.min_voxels: expected an integer ≥ 1, got {self.min_voxels!r}")
        for name in ("min_shift_voxels", "max_speed", "voxel_size", "horizon_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"FrontSettings.{name}: expected a finite number > 0, got {value!r}")


@dataclass(frozen=True, eq=False)
class Fronts:
    """positions: (F, 3) world m, the front voxels; velocities: (F, 3) m/s."""

    positions: np.ndarray
    velocities: np.ndarray


def lattice_keys(centres: np.ndarray, voxel_size: float) -> np.ndarray:
    """(M,) int64: one key per voxel centre (M, 3) m of a lattice of edge ``voxel_size`` (equal
    keys ⇔ the same voxel, for |coordinates| < 2^20 voxels)."""
    cells = np.floor(np.asarray(centres, dtype=np.float64).reshape(-1, 3) / voxel_size).astype(np.int64) + (1 << 20)
    return (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]


# The six face neighbours (±x, ±y, ±z: one voxel edge away).
_FACE_OFFSETS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64)


def fresh_voxels(now: np.ndarray, before: np.ndarray, voxel_size: float, faces: bool = True) -> np.ndarray:
    """(M,) bool: the voxels of ``now`` (M, 3) m not occupied in ``before`` (B, 3) m (one lattice of
    edge ``voxel_size``, its cells counted from half a cell below a voxel of ``before``) — and with
    ``faces`` none of their six face neighbours occupied in it either. A dense grid over both sets'
    bounding box (a border of one cell), gathered at the voxel and its six offsets: no hashing, no
    sorting."""
    now = np.asarray(now, dtype=np.float64).reshape(-1, 3)
    before = np.asarray(before, dtype=np.float64).reshape(-1, 3)
    if len(now) == 0 or len(before) == 0:
        return np.ones(len(now), dtype=bool)
    # Cells counted from a voxel of the lattice, not from 0: floor(p / voxel_size) splits a lattice
    # whose centres lie on cell boundaries (a centre at 0.45 m on 2 cm: 22.5 cells) unevenly.
    origin = before[0] - 0.5 * voxel_size
    cells_now = np.floor((now - origin) / voxel_size).astype(np.int64)
    cells_before = np.floor((before - origin) / voxel_size).astype(np.int64)
    # per column: a reduction over axis 0 of an (M, 3) array is several times slower
    low = [min(int(cells_now[:, i].min()), int(cells_before[:, i].min())) - 1 for i in range(3)]
    high = [max(int(cells_now[:, i].max()), int(cells_before[:, i].max())) + 1 for i in range(3)]
    strides = ((high[1] - low[1] + 1) * (high[2] - low[2] + 1), high[2] - low[2] + 1, 1)

    def flat(cells: np.ndarray) -> np.ndarray:
        return (cells[:, 0] - low[0]) * strides[0] + (cells[:, 1] - low[1]) * strides[1] + (cells[:, 2] - low[2])

    grid = np.zeros((high[0] - low[0] + 1) * strides[0], dtype=bool)
    grid[flat(cells_before)] = True
    at = flat(cells_now)
    fresh = ~grid[at]
    if faces:
        for step in (_FACE_OFFSETS @ np.array(strides, dtype=np.int64)).tolist():  # the border keeps them in
            fresh &= ~grid[at + step]
    return fresh


def moving_fronts(now: np.ndarray, before: np.ndarray, dt: float, settings: FrontSettings) -> Fronts:
    """The fronts (module docstring) between the occupied voxel centres ``before`` (B, 3) m and
    ``now`` (M, 3) m, ``dt`` s apart."""
    now = np.asarray(now, dtype=np.float64).reshape(-1, 3)
    before = np.asarray(before, dtype=np.float64).reshape(-1, 3)
    empty = Fronts(np.zeros((0, 3)), np.zeros((0, 3)))
    if len(now) == 0 or len(before) == 0 or not dt > 0:
        return empty
    # A voxel with a face neighbour occupied before (one edge, < min_shift) is a still surface's
    # jitter, not a front: dropped here exactly by the lattice, without the tree (half the new
    # voxels are these; looking farther costs more lookups than the tree saves).
    new = now[fresh_voxels(now, before, settings.voxel_size, faces=settings.min_shift_voxels > 1.0)]
    if len(new) == 0:
        return empty
    tree = KDTree(before, leafsize=32, balanced_tree=False, compact_nodes=False)  # built once, queried once
    distance, nearest = tree.query(new, distance_upper_bound=settings.max_speed * dt)
    distance, nearest = np.asarray(distance), np.asarray(nearest)
    front = np.isfinite(distance) & (distance >= settings.min_shift_voxels * settings.voxel_size)
    positions = new[front]
    return Fronts(positions, (positions - before[nearest[front]]) / dt)


def predict_front_counts(
    dome: Dome, fronts: Fronts, horizons: np.ndarray, projection: ProjectionSettings
) -> np.ndarray:
    """(T, N) int64: front voxels per view after each horizon τ (T,) s at their velocities."""
    horizons = np.asarray(horizons, dtype=np.float64).reshape(-1)
    n_times, n_views = len(horizons), dome.n_views
    if len(fronts.positions) == 0:
        return np.zeros((n_times, n_views), dtype=np.int64)
    moved = fronts.positions[None, :, :] + horizons[:, None, None] * fronts.velocities[None, :, :]
    time_index = np.repeat(np.arange(n_times), len(fronts.positions))
    return count_occluders_per_time(dome, moved.reshape(-1, 3), time_index, n_times, projection)


class FrontPredictor:
    """Keeps the last ``lag`` frames of the watch region's voxels and predicts from the fronts.

    ``observe(stamp, voxels)`` once per frame (stamps in s, increasing; voxels (M, 3) world m),
    then ``predict(horizons)`` → (T, N) bool, the views the fronts land on (≥ ``min_voxels``)."""

    def __init__(self, dome: Dome, projection: ProjectionSettings | None = None, settings: FrontSettings | None = None):
        self.dome = dome
        self.projection = projection if projection is not None else ProjectionSettings()
        self.settings = settings if settings is not None else FrontSettings()
        self._frames: deque[tuple[float, np.ndarray]] = deque(maxlen=self.settings.lag + 1)
        self.fronts = Fronts(np.zeros((0, 3)), np.zeros((0, 3)))

    def observe(self, stamp: float, voxels: np.ndarray) -> Fronts:
        stamp = float(stamp)
        if self._frames and stamp <= self._frames[-1][0]:
            raise ValueError(f"stamp {stamp!r} s: expected later than the last frame's {self._frames[-1][0]!r} s")
        voxels = np.asarray(voxels, dtype=np.float64).reshape(-1, 3)
        self._frames.append((stamp, voxels))
        if len(self._frames) == self._frames.maxlen:
            (then, before), (now, current) = self._frames[0], self._frames[-1]
            self.fronts = moving_fronts(current, before, now - then, self.settings)
        return self.fronts

    def counts(self, horizons: np.ndarray) -> np.ndarray:
        """(T, N) int64 front voxels per view at each horizon (T,) s (capped at ``horizon_s``)."""
        capped = np.minimum(np.asarray(horizons, dtype=np.float64).reshape(-1), self.settings.horizon_s)
        times, which = np.unique(capped, return_inverse=True)  # the capped ones moved once
        return predict_front_counts(self.dome, self.fronts, times, self.projection)[which.reshape(-1)]

    def predict(self, horizons: np.ndarray) -> np.ndarray:
        return self.counts(horizons) >= self.settings.min_voxels
