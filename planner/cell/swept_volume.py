"""Safe motions: the UR10's swept volume along a joint path against a frame's SEEN voxels.

The camera arm moves between dome views along straight joint-space moves (`planner.cell.motion_timing`: movej,
wrapped joints the short way). Its links sweep through the space where people's hands and tools
are, so a move is only safe if, at every configuration along it, no link comes within ``margin``
of an occupied voxel. A candidate view whose move collides is rejected, or reached through an
intermediate view (`detour`).

Link model: capsules fitted once to the URDF's collision meshes
-----------------------------------------------------------------
* **Fit** (`fit_capsule`, `link_capsules`). Each collision mesh of ``planner.cell.robot`` (the STLs of
  example-robot-data, in their joint's frame; the 1 cm ee_link box too) is covered by one capsule,
  or by ``pieces`` capsules for the two long links (upper arm, forearm: 3 each, their joint
  housings are much wider than the tube between them). For a set of points the capsule is: an axis
  direction d and an axis line through a point c ⊥ d; radius r = the largest distance of a point
  from the line; segment ends t_a = min_i (t_i + √(r² − d_i²)), t_b = max_i (t_i − √(r² − d_i²))
  (t_i the point's coordinate along d, d_i its distance from the line), the shortest segment
  that still holds every point within r (t_a > t_b: a sphere at their midpoint). d, c start at the
  points' principal axis through the middle of their extent and are refined by Nelder-Mead on the
  capsule volume
  (π r² ℓ + 4/3 π r³). **Conservative by construction:** whatever d and c the optimiser ends at,
  r and the ends are computed so that every point lies inside (plus 1e-6 m for rounding), so the
  optimiser only changes how tight the capsule is, never whether it contains the points.
* **Pieces.** A long link is cut by planes ⊥ its principal axis into slabs; a slab's points are
  the mesh vertices in it plus the points where mesh edges cross its two planes. Each triangle's
  part inside a slab is a convex polygon whose corners are exactly such points, so it lies in the
  slab's capsule (a capsule is convex); the union of the slab capsules holds the whole surface
  (and the solid: the cross-sections are bounded by the crossing points). The cut positions are
  the best of a 12-step grid along the axis (capsules of the slabs' principal axes), then the
  chosen pieces are refined as above. Fit: ≈0.3-0.6 s once per process (cached).
* **Result**: 12 capsules (one per link, three on the upper arm and the forearm), radii 0.9 cm
  (ee_link) to 11.3 cm (the upper arm's shoulder housing); their volumes add up to 1.2× the
  meshes' convex hulls' (one capsule per link: 1.9×). `tests/cell/test_swept_volume.py` checks that every
  vertex and points spread over every triangle lie inside, and that wherever coal finds a mesh
  within the margin of a voxel cube the capsules collide too.
* **The camera body** (``planner.cell.robot.CAMERA_BODY_*_IN_CAMERA``, the 9 × 6 × 6 cm box the
  simulated sensors see) is one more capsule (``CAMERA_BODY_LINK``), fitted to the box's corners
  in the wrist joint's frame through the mount's camera placement (`swept_arm`, per mount).
* **Not modelled:** cables.

Obstacles (`occupied_obstacles`)
---------------------------------
The frame's SEEN voxel centres (world, e.g. the cone labels of ``planner.perception.projective_labeller`` or
``planner.core.voxel_grid.seen_voxel_indices`` of any cloud). Each is taken as the ball of radius
√3/2 · voxel_size around its centre, which holds the whole voxel cube (conservative).

* **The target is no obstacle**: centres within ``target_clearance`` (default the projection's
  0.10 m) of the target are dropped, as ``planner.core.occluder_projection`` leaves them out of the counts.
* **The arm itself** (optional, ``robot`` and ``q_current``): live frames are not self-filtered
  (``planner.perception.projective_labeller.LIVE_FUSION``), and with the camera at a view its flange, wrist and the
  camera body sit on the dome's surface, where the sensors see them as SEEN voxels just inside
  it. Such a voxel lies on the arm at its current configuration: counted as an obstacle it would
  make every move collide at its start. Centres within ``self_padding`` (default 3 cm, the
  datasets' self-filter padding) of the capsules at ``q_current`` are dropped (`near_arm`).
* **The camera's approach cone is not cleared.** The links hang behind the camera (its −z side,
  away from the target), so at a view no link enters the cone in front of the camera; voxels
  there are occluders, which the planner's objective weighs (the view reads occluded), and where
  a link does pass through them during a move they are real obstacles (a hand in front of the
  camera). Dropping them would hide collisions and avoid no false alarm; only the arm's own
  voxels (above) are false alarms.
* A ``scipy.spatial.KDTree`` over the kept centres (≈1.3 ms for 5k).
* **Several sets.** A check takes one `Obstacles` or a tuple of them (`ObstacleSets`), each with its
  own ball radius: the tracking policies pass the cone's 1 cm SEEN voxels and the watch region's
  2 cm voxels beyond the cone (`planner.perception.live_planner.FrameOccupancy`). A move collides if it meets any;
  the first contact is the earliest over the sets.
* **The self-filter** is `near_arm`: per capsule a padded bounding box, then exact point-segment
  distances for the points in it (the live planner also filters the watch region with it, at the
  configuration the frame was captured at).

Sweeping a move (`sweep_collides`, `trajectory_collides`)
---------------------------------------------------------
* **The path** of a move from q_a to q_b is movej's: q(s) = q_a + s Δ, s ∈ [0, 1], Δ =
  ``motion.move_delta(q_a, q_b)`` (wrapped joints the short way, exactly as ``motion.time_path``
  executes it). Times come from the move's synchronised trapezoid (``motion.time_path``).
* **Sampling bound.** A point x on a link carried by joint i moves at |dx/ds| ≤ Σ_{j≤i} |Δ_j| ·
  |x − o_j| (o_j any point on joint j's axis: ω_j × (x − o_j)). By the triangle inequality along
  the chain, |x − o_j| ≤ Σ_{k=j}^{i−1} ℓ_k + e with ℓ_k = |o_{k+1} − o_k| (constant: the URDF's
  joint offsets) and e = max(|a|, |b|) + r for a capsule a–b, r on joint i (every capsule point is
  within e of o_i). So every point of capsule c moves at most V_c = Σ_j |Δ_j| R_jc per unit of s,
  and n_c = ⌈V_c / step_m⌉ equal steps in s keep each step's arc length, hence its displacement,
  ≤ ``step_m``. The grid has N = max_c n_c steps; capsule c is tested every ⌊N / n_c⌋-th sample
  and at the end (its steps are still ≤ 1/n_c in s): the slow links near the base are tested less
  often than the wrist. Between two samples a point is within step_m / 2 of where it was at one
  of them, so a move passing its samples at clearance ≥ margin has clearance ≥ margin − step_m / 2
  everywhere (1.5 cm with the defaults).
* **Capsules against obstacles.** Per capsule and sample ("instance"): clearance = distance from
  the segment to the nearest obstacle centre − r − voxel ball radius (< 0: overlap); the sample
  collides if clearance < ``margin``. Exact, through the KD-tree, in three vectorised passes over
  all capsules at once:
  1. *coarse*: blocks of 8 consecutive samples of one capsule, each inside a sphere around the
     segment's midpoint at the block's middle sample of radius ℓ/2 + V_c·|Δs| (the sampling
     bound); a block with no obstacle within that radius + r + ball + horizon is done;
  2. *fine*: the segments of the other blocks are covered by centres spaced h ≤ min(r, 4 cm);
     with D the smallest nearest-obstacle distance over an instance's centres, its segment's
     distance lies in [√(D² − h²/4), D] (the foot of the nearest obstacle on the segment lies
     within h/2 of a centre: Pythagoras), a gap of h²/(8 D) (< 2 mm at contact distance);
  3. *exact*: instances whose bounds straddle the margin (up to the first sure contact) and those
     that can hold the minimum clearance are settled from the obstacles within √(D² + h²/4) of
     their centres (``query_ball_point``) and exact point-segment distances.
  Queries are bounded (a KD-tree query's cost grows with its bound): by r + ball + horizon,
  grouped in classes of similar bounds, and only for points within the bound of the obstacles'
  bounding box. `tests/cell/test_swept_volume.py` checks verdict, first contact, link and minimum clearance
  against exhaustive distances.
* **Early stop** (``stop_at_collision``, default): samples are checked in chunks (64, then
  doubling) and the check ends after the first chunk with a contact; moves after a colliding one
  are not checked. A free path is always checked in full.
* **Result** (`SweepResult`): collides, the first colliding sample's time (s, the trajectory's
  clock) and fraction s of its move, the move's index, the link (the capsule with the smallest
  clearance there), the smallest clearance (m; over the samples checked; exact below
  ``CLEARANCE_HORIZON`` = 5 cm, ``inf`` when no obstacle comes that close), the samples checked.

Method choice: capsules + KD-tree, not coal
-------------------------------------------
Measured here (5k voxels of clutter, `benchmark_obstacles`; a neighbour move of 79 samples):
coal's mesh-``OcTree`` distance takes 18-23 ms per link and sample (unusable); its collision test
with a 2 cm security margin (a boolean, no clearance) 7-14 µs per link and sample, 5-9 ms for the
move's 8 meshes; a coal capsule-octree distance 70-110 µs. The vectorised capsules do the whole
move, with exact clearances, in ≈1 ms. Both are conservative w.r.t. the meshes only if the
octree's cells hold the voxels; the capsules (containing the meshes) against balls (containing
the voxels) are by construction, and exact given those shapes. Their cost: false alarms where a
capsule bulges beyond its mesh, 1-3 cm typically and at most 3.5 cm on the moving links (the
fixed base 5 cm), beside a 2 cm margin.

Speed (``python -m planner.cell.swept_volume``, this 2-core machine, single-threaded, 5k voxels of clutter
around the demo dome): a move between neighbouring views (≈ 90 samples) 1.1 ms median, 4 ms max;
between random views (≈ 300 samples) 1.8 ms median, 6-9 ms max (those sweep the wrist through
the clutter); building the obstacles 1.3 ms; the capsule fit once, 0.3-0.6 s. No numba: the
loops are numpy and the KD-tree's C code.

Detours (`detour`)
------------------
If the direct move collides, the paths start → via → goal through each other reachable view are
tried in order of extra joint distance d(s, v) + d(v, g) − d(s, g) (``ViewKinematics``, rad; ties
by view index), the arm stopping at the via view (two movej moves); the first free one is
returned (or None). The leg start → via is checked first, the second only if it is free; every
candidate stops at its first contact. A via view costs ≈ 2-8 ms, so a detour around a wall that
the 20 nearest candidates also hit takes ≈ 0.1 s (``max_vias`` caps it).

Not thread-safe only where ``planner.cell.robot`` is not: this module keeps no per-call state; its
caches (capsules per URDF, arm model per mount) are filled once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.cell.arm_capsules import SweptArm, capsule_segments, swept_arm
from planner.cell.arm_clearance import Obstacles, segment_distances
from planner.cell.motion_timing import UR10_LIMITS, JointLimits, Trajectory, move_delta, time_path
from planner.cell.robot import UR10
from planner.cell.view_kinematics import ViewKinematics

DEFAULT_MARGIN = 0.02  # m, required clearance between a link capsule and an obstacle ball
DEFAULT_STEP = 0.01  # m, the largest displacement of any link point between two samples
CLEARANCE_HORIZON = 0.05  # m, min_clearance is exact below this, inf when nothing comes closer
CENTRE_SPACING = 0.04  # m, largest spacing of the query centres along a capsule's segment
QUERY_BOUND_BASE = 0.05  # m, the query bounds are grouped in classes 0.05 · 1.25^k
CHUNK = 64  # samples of the first chunk when a check stops at the first contact (then doubling)
BLOCK = 8  # samples per block of the coarse pass of a capsule's sweep


# -- capsules -------------------------------------------------------------------------------------


# -- vectorised kinematics ------------------------------------------------------------------------


# -- sampling -------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SamplePlan:
    """The samples of one straight joint move q(s) = q_from + s Δ (module notes, "Sampling bound").

    fractions: (N + 1,) s = k / N, k = 0..N. speeds: (C,) m per unit s, V_c (every point of capsule c
    moves at most V_c · Δs). steps: (C,) int64, capsule c is tested at samples 0, steps_c, 2 steps_c,
    … and N (consecutive ones ≤ step_m apart in motion).
    """

    fractions: np.ndarray
    speeds: np.ndarray
    steps: np.ndarray

    def capsule_samples(self, capsule: int) -> np.ndarray:
        """(K,) int64 indices into ``fractions`` of the samples at which ``capsule`` is tested."""
        n = len(self.fractions) - 1
        indices = np.arange(0, n + 1, int(self.steps[capsule]))
        return indices if indices[-1] == n else np.append(indices, n)


def sample_plan(arm: SweptArm, delta, step_m: float = DEFAULT_STEP) -> SamplePlan:
    """The samples of the move by ``delta`` (6,) rad such that no point of any capsule moves more
    than ``step_m`` (m, > 0) between two of its samples (module notes)."""
    step = float(step_m)
    if not math.isfinite(step) or step <= 0.0:
        raise ValueError(f"step_m: expected a positive length (m), got {step_m!r}")
    speeds = np.abs(np.asarray(delta, dtype=np.float64)) @ arm.reach  # (C,) m per unit s
    counts = np.ceil(speeds / step).astype(np.int64)  # steps each capsule needs
    n = max(1, int(counts.max()))
    steps = np.maximum(n // np.maximum(counts, 1), 1)
    return SamplePlan(np.arange(n + 1) / n, speeds, steps)


# -- obstacles ------------------------------------------------------------------------------------


# -- sweeping -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepResult:
    """The outcome of sweeping a path against obstacles.

    collides: some sample has a capsule closer than the margin to an obstacle ball.
    time_s: the first colliding sample's time (s from the path's start), None if free.
    fraction: its progress s ∈ [0, 1] along its move (the straight joint path), None if free.
    move: the index of that move in the path (0 for a single move), None if free.
    link: URDF link of the capsule with the smallest clearance at that sample, None if free.
    min_clearance: m, the smallest clearance over all samples checked (< 0: overlap); exact below
        ``CLEARANCE_HORIZON``, inf when no obstacle came within it.
    n_samples: configurations checked, summed over the moves checked.
    """

    collides: bool
    time_s: float | None
    fraction: float | None
    move: int | None
    link: str | None
    min_clearance: float
    n_samples: int
    #: an obstacle the path meets (its ball's centre (3,) world m and radius m), None if free: any
    #: set of obstacles holding it makes the same path collide (`detour`'s witnesses); not compared.
    witness: tuple[np.ndarray, float] | None = field(default=None, compare=False)


@dataclass(frozen=True)
class _MoveCheck:
    collides: bool
    fraction: float
    capsule: int
    min_clearance: float
    n_samples: int
    witness: tuple[np.ndarray, float] | None = field(default=None, compare=False)


def _witness(obstacles: Obstacles, start: np.ndarray, end: np.ndarray, radius: float, margin: float):
    """(centre (3,) m, ball radius m) of an obstacle whose ball comes within ``margin`` of the
    capsule start → end (3,) of ``radius`` m, the nearest; None if none does."""
    assert obstacles.tree is not None
    length = float(np.linalg.norm(end - start))
    count = max(int(np.ceil(length / max(radius, 1e-3))), 1) + 1
    centres = start + np.linspace(0.0, 1.0, count)[:, None] * (end - start)
    reach = radius + obstacles.radius + margin + 0.5 * length / (count - 1)  # the foot within half a spacing
    lists = obstacles.tree.query_ball_point(centres, reach)
    indices = np.unique(np.concatenate([np.asarray(items, dtype=np.int64) for items in lists]))
    if len(indices) == 0:
        return None
    points = obstacles.centres_in_world[indices]
    distances = segment_distances(points, np.broadcast_to(start, points.shape), np.broadcast_to(end, points.shape))
    nearest = int(np.argmin(distances))
    if distances[nearest] - radius - obstacles.radius >= margin:
        return None
    return points[nearest].copy(), float(obstacles.radius)


#: witnesses a memo keeps per path (`remember_witness`): the last ones found, a voxel flickering
#: off for a frame leaves the others
MAX_WITNESSES = 8


def holds_witness(balls: Sequence[tuple[np.ndarray, float]], witnesses: list[tuple[np.ndarray, float]]) -> bool:
    """Whether one of the sets of balls (centres (M, 3) world m, radius m: `balls_of` a sweep's
    obstacles) holds one of the witnesses (`SweepResult.witness`): a ball of that radius at exactly
    that centre (voxel centres are computed alike every frame)."""
    for held, ball in balls:
        for centre, radius in witnesses:
            if radius == ball and len(held):
                rows = np.flatnonzero(held[:, 0] == centre[0])  # one coordinate first: a few rows
                if len(rows) and bool((held[rows, 1:] == centre[1:]).all(axis=1).any()):
                    return True
    return False


def balls_of(obstacles: ObstacleSets) -> list[tuple[np.ndarray, float]]:
    """The obstacle sets as (centres (M, 3) world m, ball radius m), as `holds_witness` reads them."""
    return [(o.centres_in_world, o.radius) for o in obstacle_sets(obstacles)]


def remember_witness(memo: dict, key, result: SweepResult) -> None:
    """Keep a colliding sweep's witness for ``key`` in ``memo`` (the last `MAX_WITNESSES`)."""
    if result.witness is not None:
        memo[key] = [*memo.get(key, [])[-(MAX_WITNESSES - 1) :], result.witness]


def _covering(length: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Query centres per capsule (C,) int64 (both ends; one for a sphere) and their spacing h (C,) m,
    h ≤ min(r, CENTRE_SPACING), for segments of ``length`` (C,) m and capsules of ``radius`` (C,) m."""
    spacing = np.minimum(radius, CENTRE_SPACING)
    intervals = np.ceil(length / spacing).astype(np.int64)
    return intervals + 1, np.where(intervals > 0, length / np.maximum(intervals, 1), 0.0)


def _query(obstacles: Obstacles, points: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """(P,) m: distance from each point (P, 3) to its nearest obstacle centre, inf beyond its bound
    (P,) m. Points further than their bound from the obstacles' box are not queried; the others in
    classes of similar bounds (×1.25 apart), one ``cKDTree.query`` per class (its cost grows with
    the bound)."""
    tree = obstacles.tree
    assert tree is not None
    nearest = np.full(len(points), np.inf)
    near_box = np.all(
        (points >= obstacles.lower - bounds[:, None]) & (points <= obstacles.upper + bounds[:, None]), axis=1
    )
    rows = np.flatnonzero(near_box)
    if len(rows) == 0:
        return nearest
    classes = np.ceil(np.log(np.maximum(bounds[rows], 1e-9) / QUERY_BOUND_BASE) / math.log(1.25))
    for value in np.unique(classes):
        members = rows[classes == value]
        found = tree.query(points[members], k=1, distance_upper_bound=float(bounds[members].max()))[0]
        nearest[members] = np.where(found <= bounds[members], found, np.inf)
    return nearest


def _check_move(
    arm: SweptArm,
    q_start: np.ndarray,
    delta: np.ndarray,
    obstacles: Obstacles,
    margin: float,
    step_m: float,
    stop_at_collision: bool,
) -> _MoveCheck:
    """Sweep the move q_start + s·delta (s ∈ [0, 1]) against the obstacles (module notes); with
    ``stop_at_collision`` in chunks of `CHUNK` samples, stopping after the first with a contact."""
    plan = sample_plan(arm, delta, step_m)
    n_total = len(plan.fractions)
    if obstacles.tree is None:
        return _MoveCheck(False, math.nan, -1, math.inf, n_total)
    starts, ends = capsule_segments(arm, q_start + plan.fractions[:, None] * delta)  # (S, C, 3)
    samples = [plan.capsule_samples(c) for c in range(arm.capsules.n_capsules)]
    chunk = CHUNK if stop_at_collision else n_total
    min_clearance = math.inf
    lo = 0
    while lo < n_total:
        hi = min(lo + chunk, n_total)
        chunk *= 2
        capsule = np.concatenate([np.full(int(np.sum((i >= lo) & (i < hi))), c) for c, i in enumerate(samples)])
        sample = np.concatenate([i[(i >= lo) & (i < hi)] for i in samples])
        first, first_capsule, clearance = _check_instances(arm, plan, starts, ends, capsule, sample, obstacles, margin)
        min_clearance = min(min_clearance, clearance)
        if first >= 0:
            radius = float(arm.capsules.radius[first_capsule])
            a, b = starts[first, first_capsule], ends[first, first_capsule]
            witness = _witness(obstacles, a, b, radius, margin)
            return _MoveCheck(True, float(plan.fractions[first]), first_capsule, min_clearance, hi, witness)
        lo = hi
    return _MoveCheck(False, math.nan, -1, min_clearance, n_total)


def _check_instances(
    arm: SweptArm,
    plan: SamplePlan,
    starts: np.ndarray,
    ends: np.ndarray,
    capsule: np.ndarray,
    sample: np.ndarray,
    obstacles: Obstacles,
    margin: float,
) -> tuple[int, int, float]:
    """Test the capsule instances (capsule (I,), sample (I,) int64 into the plan; grouped by capsule,
    samples ascending within a group) of the segments starts → ends (S, C, 3) m against the obstacles.

    Returns (first colliding sample or −1, its capsule or −1, the smallest clearance (m), inf beyond
    the horizon). Module notes: a coarse pass over blocks of `BLOCK` instances of one capsule, the
    covering centres of the hot blocks, then exact distances where the bounds decide something.
    """
    capsules = arm.capsules
    radius_all = np.asarray(capsules.radius)
    length_all = np.linalg.norm(capsules.end_in_joint - capsules.start_in_joint, axis=1)
    centres_all, spacing_all = _covering(length_all, radius_all)
    ball = obstacles.radius
    horizon = max(margin, CLEARANCE_HORIZON)
    reach = radius_all[capsule] + ball + horizon  # (I,) m: beyond this from the segment, beyond the horizon
    a, b = starts[sample, capsule], ends[sample, capsule]  # (I, 3)
    n = len(capsule)
    # Coarse pass: blocks of BLOCK consecutive instances of one capsule, a sphere around the segment's
    # midpoint at the block's middle instance holding all its segments (ℓ/2 + speed · |Δs|).
    group_start = np.flatnonzero(np.r_[True, capsule[1:] != capsule[:-1]])
    position = np.arange(n) - np.repeat(group_start, np.diff(np.r_[group_start, n]))
    new_block = position % BLOCK == 0
    block = np.cumsum(new_block) - 1
    block_first = np.flatnonzero(new_block)
    block_last = np.r_[block_first[1:], n] - 1
    middle = np.minimum(block_first + BLOCK // 2, block_last)
    fractions = plan.fractions[sample]
    spread = np.abs(fractions - fractions[middle[block]]) * plan.speeds[capsule]
    block_radius = 0.5 * length_all[capsule[block_first]] + np.maximum.reduceat(spread, block_first)
    block_bound = block_radius + reach[block_first]
    nearest_block = _query(obstacles, 0.5 * (a[middle] + b[middle]), block_bound)
    hot = np.flatnonzero((nearest_block <= block_bound)[block])
    # Fine pass: the covering centres of the hot instances.
    upper = np.full(n, np.inf)  # D: the smallest nearest-obstacle distance over an instance's centres
    if len(hot):
        counts = centres_all[capsule[hot]]
        owner = np.repeat(hot, counts)
        run_start = np.r_[0, np.cumsum(counts)[:-1]]
        k = np.arange(len(owner)) - np.repeat(run_start, counts)
        along = np.where(np.repeat(counts, counts) > 1, k / np.maximum(np.repeat(counts, counts) - 1, 1), 0.5)
        points = a[owner] + along[:, None] * (b[owner] - a[owner])
        half = 0.5 * spacing_all[capsule[owner]]
        distances = _query(obstacles, points, np.hypot(reach[owner], half))
        upper[hot] = np.minimum.reduceat(distances, run_start)
    half = 0.5 * spacing_all[capsule]
    lower = np.sqrt(np.maximum(upper * upper - half * half, 0.0))  # Pythagoras: the foot is ≤ h/2 from a centre
    clear_upper = upper - radius_all[capsule] - ball
    clear_lower = lower - radius_all[capsule] - ball
    smallest_upper = float(clear_upper.min())
    definite = clear_upper < margin
    first_definite = int(sample[definite].min()) if definite.any() else len(plan.fractions)
    # Exact for: the instances that can hold the minimum, and the undecided ones up to the first definite contact.
    need = np.isfinite(clear_upper) & (
        (clear_lower <= smallest_upper) | ((clear_lower < margin) & (sample <= first_definite))
    )
    exact = clear_upper.copy()
    for i in np.flatnonzero(need):
        c = int(capsule[i])
        along = np.linspace(0.0, 1.0, int(centres_all[c])) if centres_all[c] > 1 else np.array([0.5])
        centres = a[i] + along[:, None] * (b[i] - a[i])
        distance = _exact_distance(obstacles, centres, a[i], b[i], float(upper[i]), float(half[i]))
        exact[i] = distance - radius_all[c] - ball
    colliding = definite | (need & (exact < margin))
    min_clearance = float(exact[need].min()) if need.any() else math.inf
    if min_clearance >= horizon:
        min_clearance = math.inf
    if not colliding.any():
        return -1, -1, min_clearance
    first_sample = int(sample[colliding].min())
    at_first = np.flatnonzero(colliding & (sample == first_sample))
    return first_sample, int(capsule[at_first[np.argmin(exact[at_first])]]), min_clearance


def _exact_distance(
    obstacles: Obstacles, centres: np.ndarray, start: np.ndarray, end: np.ndarray, upper: float, half: float
) -> float:
    """The distance (m) from the segment start → end (3,) each to the nearest obstacle centre, given
    its covering centres (P, 3) (spacing 2·half) and an upper bound ``upper`` (inf: none in reach)."""
    assert obstacles.tree is not None
    if not math.isfinite(upper):
        return math.inf
    lists = obstacles.tree.query_ball_point(centres, math.hypot(upper, half) + 1e-12)
    indices = np.unique(np.concatenate([np.asarray(items, dtype=np.int64) for items in lists]))
    if len(indices) == 0:
        return math.inf
    points = obstacles.centres_in_world[indices]
    distances = segment_distances(points, np.broadcast_to(start, points.shape), np.broadcast_to(end, points.shape))
    return float(distances.min())


def _time_of_progress(progress: float, total: float, accel_time: float) -> float:
    """τ (s) into a move of duration ``total`` (s) with acceleration time ``accel_time`` (s) at which
    motion's trapezoid reaches progress s ∈ [0, 1] (the inverse of ``motion._profile``)."""
    if total <= 0.0:
        return 0.0
    if accel_time <= 0.0:
        return progress * total
    peak = 1.0 / (total - accel_time)  # ṡ at cruise
    accel = peak / accel_time  # s̈
    ramp = 0.5 * peak * accel_time  # progress at the end of the acceleration
    if progress <= ramp:
        return math.sqrt(2.0 * progress / accel)
    if progress >= 1.0 - ramp:
        return total - math.sqrt(2.0 * max(1.0 - progress, 0.0) / accel)
    return progress / peak + 0.5 * accel_time


ObstacleSets = Obstacles | tuple[Obstacles, ...]  # one set, or several of different voxel sizes


def obstacle_sets(obstacles: ObstacleSets) -> tuple[Obstacles, ...]:
    """The obstacle sets a check runs against (one `Obstacles`, or a tuple of them)."""
    return (obstacles,) if isinstance(obstacles, Obstacles) else tuple(obstacles)


def _check_move_sets(
    arm: SweptArm,
    q_start: np.ndarray,
    delta: np.ndarray,
    sets: tuple[Obstacles, ...],
    margin: float,
    step_m: float,
    stop_at_collision: bool,
) -> _MoveCheck:
    """`_check_move` against each non-empty set (each its own ball radius): the earliest contact
    of any, the smallest clearance of all, the most samples any set's check took (all of them if
    every set is empty, as `_check_move` counts a free move)."""
    checks = [
        _check_move(arm, q_start, delta, obstacles, margin, step_m, stop_at_collision)
        for obstacles in sets
        if obstacles.tree is not None  # an empty set: nothing to check
    ]
    if not checks:
        return _MoveCheck(False, math.nan, -1, math.inf, len(sample_plan(arm, delta, step_m).fractions))
    colliding = [c for c in checks if c.collides]
    first = min(colliding, key=lambda c: c.fraction) if colliding else checks[0]
    return _MoveCheck(
        first.collides,
        first.fraction,
        first.capsule,
        min(c.min_clearance for c in checks),
        max(c.n_samples for c in checks),
        first.witness,
    )


def _check_margins(margin: float, step_m: float) -> tuple[float, float]:
    margin, step = float(margin), float(step_m)
    if not math.isfinite(margin) or margin < 0.0:
        raise ValueError(f"margin: expected a length ≥ 0 (m), got {margin!r}")
    if not math.isfinite(step) or step <= 0.0:
        raise ValueError(f"step_m: expected a positive length (m), got {step_m!r}")
    return margin, step


def trajectory_collides(
    robot: UR10,
    trajectory: Trajectory,
    obstacles: ObstacleSets,
    margin: float = DEFAULT_MARGIN,
    step_m: float = DEFAULT_STEP,
    stop_at_collision: bool = True,
) -> SweepResult:
    """Sweep every move of a `Trajectory` (``motion.time_path``) against the obstacles (one
    `Obstacles`, or a tuple of sets of different voxel sizes: a contact with any counts).

    Each move k runs straight in joint space from positions[k] to positions[k + 1] (the
    representations the arm reaches, so no re-wrapping), sampled so that no link point moves more
    than ``step_m`` (m) between samples; a sample collides when a link capsule comes within
    ``margin`` (m) of an obstacle ball. Moves are checked in order; with ``stop_at_collision`` the
    check ends in the chunk of samples holding the first contact (module notes; min_clearance and
    n_samples then cover the samples checked), else every sample of every move is checked. Times
    are the trajectory's (s from its start).
    """
    margin, step = _check_margins(margin, step_m)
    sets = obstacle_sets(obstacles)
    arm = swept_arm(robot)
    positions = trajectory.positions
    n_samples = 0
    min_clearance = math.inf
    first: tuple[int, float, int] | None = None  # (move, fraction, capsule)
    witness = None
    for k in range(trajectory.n_waypoints - 1):
        delta = positions[k + 1] - positions[k]
        check = _check_move_sets(arm, positions[k], delta, sets, margin, step, stop_at_collision)
        n_samples += check.n_samples
        min_clearance = min(min_clearance, check.min_clearance)
        if check.collides and first is None:
            first, witness = (k, check.fraction, check.capsule), check.witness
            if stop_at_collision:
                break
    if first is None:
        return SweepResult(False, None, None, None, None, min_clearance, n_samples)
    move, fraction, capsule = first
    total = float(trajectory.times[move + 1] - trajectory.departures[move])
    moment = float(trajectory.departures[move]) + _time_of_progress(
        fraction, total, float(trajectory.accel_times[move])
    )
    return SweepResult(True, moment, fraction, move, arm.capsules.links[capsule], min_clearance, n_samples, witness)


def sweep_collides(
    robot: UR10,
    q_from,
    q_to,
    obstacles: ObstacleSets,
    margin: float = DEFAULT_MARGIN,
    step_m: float = DEFAULT_STEP,
    limits: JointLimits = UR10_LIMITS,
    stop_at_collision: bool = True,
) -> SweepResult:
    """Sweep the movej from ``q_from`` to ``q_to`` ((6,) rad) against the obstacles.

    The path is q_from + s·Δ with Δ = ``motion.move_delta(q_from, q_to, limits)`` (wrapped joints the
    short way, as the arm executes it); sampled so that no link point moves more than ``step_m`` (m)
    between samples; a sample collides when a link capsule comes within ``margin`` (m) of an
    obstacle ball. Times are from the move's synchronised trapezoid (``motion.time_path``);
    ``stop_at_collision`` as in `trajectory_collides`.
    """
    q_start = np.asarray(q_from, dtype=np.float64).reshape(6)
    delta = move_delta(q_start, q_to, limits)
    path = time_path(np.stack([q_start, q_start + delta]), limits)
    return trajectory_collides(robot, path, obstacles, margin, step_m, stop_at_collision)


@dataclass(frozen=True)
class Detour:
    """A collision-free path between two views.

    views: the 0-based views visited, (start, goal) for the direct move or (start, via, goal).
    trajectory: the timed path (``motion.time_path`` of their configurations).
    extra_distance: rad, joint distance beyond the direct move's (0 for the direct move).
    sweep: the path's `SweepResult` (free).
    """

    views: tuple[int, ...]
    trajectory: Trajectory
    extra_distance: float
    sweep: SweepResult

    @property
    def via(self) -> int | None:
        """The intermediate view, None for the direct move."""
        return self.views[1] if len(self.views) == 3 else None


def detour_order(kinematics: ViewKinematics, start_view: int, goal_view: int) -> np.ndarray:
    """(V,) int64 the reachable views other than start and goal, by extra joint distance
    d(start, v) + d(v, goal) − d(start, goal) (rad, ``kinematics.joint_distances``), ties by index."""
    distances = kinematics.joint_distances
    extra = distances[start_view] + distances[:, goal_view] - distances[start_view, goal_view]
    views = np.flatnonzero(np.asarray(kinematics.reachable, dtype=bool))
    views = views[(views != start_view) & (views != goal_view)]
    return views[np.lexsort((views, extra[views]))]


def detour(
    robot: UR10,
    start_view: int,
    goal_view: int,
    kinematics: ViewKinematics,
    obstacles: ObstacleSets,
    margin: float = DEFAULT_MARGIN,
    step_m: float = DEFAULT_STEP,
    limits: JointLimits = UR10_LIMITS,
    max_vias: int | None = None,
    witnesses: dict | None = None,
) -> Detour | None:
    """A collision-free path from ``start_view`` to ``goal_view`` (0-based, reachable), or None.

    The direct movej if it is free; else the first free path start → via → goal over the other
    reachable views in `detour_order` (at most ``max_vias`` of them; the leg to the via view is
    checked first), the arm stopping at the via view. kinematics: the views' configurations
    (``solve_views``). Each check stops at its first contact (`trajectory_collides`), so the
    returned path's sweep covers all its samples. witnesses: a memo the caller keeps over frames
    (path → the obstacle it met, `SweepResult.witness`): a path whose witness the obstacles still
    hold collides again without a sweep (exactly: the verdict is the same, the frames of a blocked
    arm's retries share most voxels).
    """
    start, goal = int(start_view), int(goal_view)
    reachable = np.asarray(kinematics.reachable, dtype=bool)
    for name, view in (("start_view", start), ("goal_view", goal)):
        if not 0 <= view < kinematics.n_views or not reachable[view]:
            raise ValueError(f"{name}: view {view} is not a reachable view (0-based, of {kinematics.n_views})")
    joints = kinematics.joints
    memo = {} if witnesses is None else witnesses
    balls = balls_of(obstacles)

    def collides(views: tuple[int, ...], path: Trajectory) -> SweepResult | None:
        """None if the path collides (a held witness, or swept), else its free sweep."""
        key = (views, float(margin), float(step_m))
        if key in memo and holds_witness(balls, memo[key]):
            return None
        result = trajectory_collides(robot, path, obstacles, margin, step_m)
        if not result.collides:
            return result
        remember_witness(memo, key, result)
        return None

    direct = time_path(np.stack([joints[start], joints[goal]]), limits)
    result = collides((start, goal), direct)
    if result is not None:
        return Detour((start, goal), direct, 0.0, result)
    distances = kinematics.joint_distances
    order = detour_order(kinematics, start, goal)
    for via in order if max_vias is None else order[: int(max_vias)]:
        path = time_path(np.stack([joints[start], joints[via], joints[goal]]), limits)
        result = collides((start, int(via), goal), path)
        if result is not None:
            extra = float(distances[start, via] + distances[via, goal] - distances[start, goal])
            return Detour((start, int(via), goal), path, extra, result)
    return None


# -- benchmark ------------------------------------------------------------------------------------
