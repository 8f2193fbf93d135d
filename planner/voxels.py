"""Per-frame voxel map: every voxel of the workcell is UNSEEN, EMPTY or SEEN.

Paper: Sec. 4.2 "Voxel map" (the grid X_t = {v_xyz} with n_x * n_y * n_z fixed-size cubic
voxels and the discrete labels empty / seen / unseen) and Sec. 4.3 "Instantiation of the
occupancy grid" (start all-unseen, voxels holding a point are seen, voxels on the ray from the
viewpoint to the surface are empty; rebuilt for every new cloud, never fused).

Frames and units: everything here is in the world frame, in metres. Indices are 0-based
(ix, iy, iz) with ix in [0, nx); the paper's v_{1,1,1} is our (0, 0, 0), the min corner.

Method notes (behaviour choices; the tests pin them down):

* Voxel membership is half-open: voxel (i, j, k) covers
  ``origin + [i, i+1) * voxel_size`` per axis, i.e. ``index = floor((p - origin) / voxel_size)``.
  A point exactly on the grid's max face is outside. This is OctoMap's ``coordToKey`` convention
  (``floor(coord / resolution)``), so a grid whose origin is a multiple of the resolution has the
  same voxel boundaries as an OctoMap octree (whose voxel *centres* sit at (k + 0.5) * res).
* ``VoxelGrid.from_bounds`` uses ``shape = ceil((max - min) / size - 1e-6)``, a one-in-a-million
  voxel tolerance, so 1.6 m / 0.01 m gives 160 voxels and not 161 from floating-point noise. The grid
  may therefore extend past ``bounds_max`` by less than one voxel.
* Labelling order (Sec. 4.3, as specified for this project): all UNSEEN; then every voxel crossed
  by the segment sensor-origin -> point is EMPTY, except the voxel holding the point; then every
  voxel holding a point is SEEN, so SEEN overrides EMPTY (another sensor's ray through a surface
  voxel never clears it). This is what OctoMap gives within one ``insertPointCloud`` call
  ("prefer occupied cells over free ones") and, across sensors, when one hit outweighs any misses.
* Rays are *segments* from the sensor origin to the measured point, not infinite rays: nothing
  is marked behind the point. Each segment is first clipped to the grid box (slab test), so a
  sensor 1.5-3 m outside the workcell costs only the voxels inside it.
* Points outside the grid are not SEEN, but their segment still marks EMPTY every grid voxel it
  crosses up to where it leaves the grid (OctoMap without a bounding-box limit does the same: it
  frees the whole ray and only the endpoint voxel is occupied, and that voxel is outside).
  A point behind the sensor relative to the grid marks nothing.
* The sensor origin may be inside the grid; its voxel is then EMPTY (OctoMap frees the origin
  key too), unless a point falls in it.
* Non-finite points (NaN / inf in any coordinate) are dropped. Kinect "no return" pixels are
  (0, 0, 0) in the *sensor* frame and must be removed before transforming to world; if one slips
  through it lands on the sensor origin, a zero-length segment that marks nothing (its voxel
  becomes SEEN only if the sensor sits inside the grid). World (0, 0, 0) is a valid point here.
* Traversal is Amanatides & Woo (1987) 3D DDA. Ties (a segment through an edge or corner of a
  voxel) step one axis at a time in the order x, y, z, so a corner-touch can mark one of the
  touching voxels; OctoMap's ``computeRayKeys`` resolves ties similarly but not identically.
  Boundary crossings are recomputed from the grid lines each step (no accumulated tDelta drift).
* Parallelism: rays are split across threads (numba ``prange``). Concurrent writes all write the
  same byte (EMPTY) and each thread reads before writing, so races are benign.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

__all__ = [
    "VoxelLabel",
    "VoxelGrid",
    "seen_voxel_indices",
    "label_voxels",
    "label_counts",
    "warm_up",
]


class VoxelLabel(enum.IntEnum):
    """Discrete voxel labels of Sec. 4.2; stored as uint8 in label arrays."""

    UNSEEN = 0
    EMPTY = 1
    SEEN = 2


# Slack (in voxels) for ceil() in from_bounds: absorbs float noise such as 1.6 / 0.01 = 160.00000000000003.
_SHAPE_TOL_VOXELS = 1e-6


@dataclass(frozen=True, eq=False)
class VoxelGrid:
    """A regular grid of cubic voxels, axis-aligned with the world frame (Sec. 4.2).

    origin: (3,) float64, metres, world frame -- min corner of voxel (0, 0, 0). Stored read-only.
    voxel_size: float, metres, > 0 -- edge length of every voxel.
    shape: (nx, ny, nz) positive ints -- number of voxels per axis.

    The grid covers the box ``[origin, origin + shape * voxel_size)`` (half-open, see module notes).
    """

    origin: np.ndarray
    voxel_size: float
    shape: tuple[int, int, int]

    def __post_init__(self) -> None:
        origin = np.array(self.origin, dtype=np.float64).reshape(-1)
        if origin.shape != (3,) or not np.all(np.isfinite(origin)):
            raise ValueError(f"VoxelGrid origin must be 3 finite numbers, got {self.origin!r}")
        size = float(self.voxel_size)
        if not math.isfinite(size) or size <= 0.0:
            raise ValueError(f"VoxelGrid voxel_size must be a finite number > 0 (metres), got {self.voxel_size!r}")
        shape = tuple(int(n) for n in self.shape)
        if len(shape) != 3 or any(n <= 0 for n in shape) or any(int(n) != n for n in self.shape):
            raise ValueError(f"VoxelGrid shape must be 3 positive integers (nx, ny, nz), got {self.shape!r}")
        origin.flags.writeable = False  # frozen means frozen: nobody mutates a shared grid's origin
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "voxel_size", size)
        object.__setattr__(self, "shape", shape)

    # ndarray fields break the dataclass-generated __eq__/__hash__, so define them on values.
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, VoxelGrid):
            return NotImplemented
        return (
            self.shape == other.shape
            and self.voxel_size == other.voxel_size
            and bool(np.array_equal(self.origin, other.origin))
        )

    def __hash__(self) -> int:
        return hash((tuple(self.origin.tolist()), self.voxel_size, self.shape))

    def __repr__(self) -> str:
        return f"VoxelGrid(origin={self.origin.tolist()}, voxel_size={self.voxel_size}, shape={self.shape})"

    @classmethod
    def from_bounds(cls, bounds_min, bounds_max, voxel_size) -> VoxelGrid:
        """Grid whose min corner is ``bounds_min`` and which covers ``bounds_max`` (Sec. 4.2).

        bounds_min, bounds_max: (3,) metres, world frame, finite, bounds_max > bounds_min per axis.
        voxel_size: metres, finite, > 0.
        shape = ceil((bounds_max - bounds_min) / voxel_size - 1e-6) per axis (float-noise tolerance).
        Raises ValueError with the offending values on bad input.
        """
        lo = np.asarray(bounds_min, dtype=np.float64).reshape(-1)
        hi = np.asarray(bounds_max, dtype=np.float64).reshape(-1)
        if lo.shape != (3,) or hi.shape != (3,):
            raise ValueError(f"bounds_min and bounds_max must each have 3 components, got {bounds_min!r} and {bounds_max!r}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"bounds must be finite, got bounds_min={lo.tolist()}, bounds_max={hi.tolist()}")
        try:
            size = float(voxel_size)
        except (TypeError, ValueError):
            raise ValueError(f"voxel_size must be a number (metres), got {voxel_size!r}") from None
        if not math.isfinite(size) or size <= 0.0:
            raise ValueError(f"voxel_size must be a finite number > 0 (metres), got {voxel_size!r}")
        if np.any(hi <= lo):
            bad = "xyz"[int(np.argmax(hi <= lo))]
            raise ValueError(
                f"bounds_max must be > bounds_min on every axis (first bad axis: {bad}), "
                f"got bounds_min={lo.tolist()}, bounds_max={hi.tolist()}"
            )
        counts = (hi - lo) / size
        shape = np.ceil(counts - _SHAPE_TOL_VOXELS).astype(np.int64)
        shape = np.maximum(shape, 1)
        return cls(origin=lo, voxel_size=size, shape=tuple(int(n) for n in shape))

    @property
    def n_voxels(self) -> int:
        """nx * ny * nz."""
        nx, ny, nz = self.shape
        return nx * ny * nz

    @property
    def bounds_max(self) -> np.ndarray:
        """(3,) float64, metres, world frame -- max corner of the grid box, origin + shape * voxel_size."""
        return self.origin + np.asarray(self.shape, dtype=np.float64) * self.voxel_size

    def voxel_indices(self, points_in_world) -> tuple[np.ndarray, np.ndarray]:
        """Voxel of each point (the round-scale assignment of Sec. 4.2, as floor).

        points_in_world: (N, 3) float, metres, world frame.
        Returns (indices, inside):
          indices: (N, 3) int64, floor((p - origin) / voxel_size); rows where ``inside`` is False
            are set to -1 (so they can never be mistaken for a real voxel).
          inside: (N,) bool, True iff the point is finite and inside the half-open grid box.
        """
        p = _as_points(points_in_world)
        f = np.floor((p - self.origin) / self.voxel_size)
        # NaN compares False, +-inf fails one bound: non-finite points come out "outside".
        inside = np.all((f >= 0.0) & (f < np.asarray(self.shape, dtype=np.float64)), axis=1)
        indices = np.full(p.shape, -1, dtype=np.int64)
        indices[inside] = f[inside].astype(np.int64)
        return indices, inside

    def voxel_centres(self, indices) -> np.ndarray:
        """Centre of each voxel: (K, 3) int indices -> (K, 3) float64, metres, world frame.

        Indices are not range-checked (centres of voxels outside the grid are well defined).
        """
        idx = np.asarray(indices)
        if idx.ndim != 2 or idx.shape[1] != 3:
            raise ValueError(f"indices must have shape (K, 3), got {idx.shape}")
        return self.origin + (idx.astype(np.float64) + 0.5) * self.voxel_size


def _as_points(points) -> np.ndarray:
    """(N, 3) float64 C-contiguous view/copy of ``points``; ValueError on any other shape."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    return p


def _flat_inside(grid: VoxelGrid, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """C-order flat voxel index of every point: ((N,) int64 with -1 outside, (N,) bool inside).

    Shared by seen_voxel_indices and label_voxels so that both agree voxel-for-voxel.
    """
    nx, ny, nz = grid.shape
    f = np.floor((points - grid.origin) / grid.voxel_size)
    inside = np.all((f >= 0.0) & (f < np.asarray(grid.shape, dtype=np.float64)), axis=1)
    # Outside rows are zeroed before the int cast so NaN / inf never reach astype (warnings, UB).
    f[~inside] = 0.0
    i = f.astype(np.int64)
    flat = (i[:, 0] * ny + i[:, 1]) * nz + i[:, 2]
    flat[~inside] = -1
    return flat, inside


def seen_voxel_indices(grid: VoxelGrid, points_in_world) -> np.ndarray:
    """Voxels holding at least one point: the *seen* set of Sec. 4.3.

    grid: the VoxelGrid.
    points_in_world: (N, 3) float, metres, world frame; non-finite and outside points are ignored.
    Returns (K, 3) int64 unique voxel indices, sorted in C order (by ix, then iy, then iz).

    Implementation: flat indices scattered into a boolean mask over all voxels, then
    flatnonzero -- measured faster than np.unique (a sort) for the workcell sizes used here.
    np.unique is used instead when the grid is much larger than the cloud (mask would dominate).
    """
    p = _as_points(points_in_world)
    flat, inside = _flat_inside(grid, p)
    flat = flat[inside]
    if grid.n_voxels > 64 * max(flat.size, 1):
        occupied = np.unique(flat)
    else:
        mask = np.zeros(grid.n_voxels, dtype=np.bool_)
        mask[flat] = True
        occupied = np.flatnonzero(mask)
    return np.stack(np.unravel_index(occupied, grid.shape), axis=1).astype(np.int64, copy=False)


@numba.njit(cache=True, nogil=True, parallel=True)
def _mark_empty_kernel(labels_flat, grid_origin, voxel_size, shape, sensor, points, end_flat):
    """Amanatides-Woo DDA of every segment sensor -> points[r], clipped to the grid box.

    labels_flat: (nx*ny*nz,) uint8, C order, modified in place (UNSEEN -> EMPTY).
    grid_origin: (3,) float64; voxel_size: float64; shape: (3,) int64.
    sensor: (3,) float64 finite, world frame. points: (M, 3) float64 finite, world frame.
    end_flat: (M,) int64 flat index of each point's voxel, -1 if the point is outside the grid.
    """
    nx, ny, nz = shape[0], shape[1], shape[2]
    strides = np.empty(3, dtype=np.int64)
    strides[0] = ny * nz
    strides[1] = nz
    strides[2] = 1
    box_hi = np.empty(3, dtype=np.float64)
    for a in range(3):
        box_hi[a] = grid_origin[a] + shape[a] * voxel_size
    max_steps = nx + ny + nz + 3  # a segment crosses at most nx+ny+nz voxels; guards float drift
    for r in numba.prange(points.shape[0]):
        d0 = points[r, 0] - sensor[0]
        d1 = points[r, 1] - sensor[1]
        d2 = points[r, 2] - sensor[2]
        # Slab test: clip the segment s(t) = sensor + t d, t in [0, 1], to the grid box.
        t0 = 0.0
        t1 = 1.0
        hit = True
        for a in range(3):
            o = sensor[a]
            d = d0 if a == 0 else (d1 if a == 1 else d2)
            lo = grid_origin[a]
            hi = box_hi[a]
            if d == 0.0:
                if o < lo or o >= hi:
                    hit = False
            else:
                ta = (lo - o) / d
                tb = (hi - o) / d
                if ta > tb:
                    ta, tb = tb, ta
                if ta > t0:
                    t0 = ta
                if tb < t1:
                    t1 = tb
        if not hit or t0 >= t1:
            continue
        # Entry voxel, clamped: the entry point sits on a box face and may round to just outside.
        ix = 0
        iy = 0
        iz = 0
        for a in range(3):
            d = d0 if a == 0 else (d1 if a == 1 else d2)
            c = sensor[a] + t0 * d
            i = int(math.floor((c - grid_origin[a]) / voxel_size))
            if i < 0:
                i = 0
            elif i >= shape[a]:
                i = shape[a] - 1
            if a == 0:
                ix = i
            elif a == 1:
                iy = i
            else:
                iz = i
        sx = 1 if d0 > 0.0 else (-1 if d0 < 0.0 else 0)
        sy = 1 if d1 > 0.0 else (-1 if d1 < 0.0 else 0)
        sz = 1 if d2 > 0.0 else (-1 if d2 < 0.0 else 0)
        # t of the next grid line per axis, from the grid lines themselves (no tDelta accumulation).
        tx = math.inf
        ty = math.inf
        tz = math.inf
        if sx != 0:
            tx = (grid_origin[0] + (ix + (1 if sx > 0 else 0)) * voxel_size - sensor[0]) / d0
        if sy != 0:
            ty = (grid_origin[1] + (iy + (1 if sy > 0 else 0)) * voxel_size - sensor[1]) / d1
        if sz != 0:
            tz = (grid_origin[2] + (iz + (1 if sz > 0 else 0)) * voxel_size - sensor[2]) / d2
        end = end_flat[r]
        flat = ix * strides[0] + iy * strides[1] + iz
        for _ in range(max_steps):
            if flat == end:
                break  # the point's own voxel is not empty (it becomes SEEN)
            if labels_flat[flat] == 0:  # read before write: avoids cache-line ping-pong between threads
                labels_flat[flat] = 1
            if tx <= ty and tx <= tz:
                if tx >= t1:
                    break
                ix += sx
                if ix < 0 or ix >= nx:
                    break
                flat += sx * strides[0]
                tx = (grid_origin[0] + (ix + (1 if sx > 0 else 0)) * voxel_size - sensor[0]) / d0
            elif ty <= tz:
                if ty >= t1:
                    break
                iy += sy
                if iy < 0 or iy >= ny:
                    break
                flat += sy * strides[1]
                ty = (grid_origin[1] + (iy + (1 if sy > 0 else 0)) * voxel_size - sensor[1]) / d1
            else:
                if tz >= t1:
                    break
                iz += sz
                if iz < 0 or iz >= nz:
                    break
                flat += sz
                tz = (grid_origin[2] + (iz + (1 if sz > 0 else 0)) * voxel_size - sensor[2]) / d2


def label_voxels(grid: VoxelGrid, sensor_clouds: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Label every voxel UNSEEN / EMPTY / SEEN from one frame of clouds (Sec. 4.2, 4.3).

    grid: the VoxelGrid.
    sensor_clouds: one (origin_in_world, points_in_world) pair per sensor:
      origin_in_world: (3,) float, metres, world frame, finite -- the sensor's optical centre;
        typically outside the grid.
      points_in_world: (N, 3) float, metres, world frame -- that sensor's measured points;
        non-finite rows are ignored, points outside the grid only contribute EMPTY voxels.
    Returns (nx, ny, nz) uint8 of VoxelLabel values, built from scratch (never fused with a
    previous frame). See the module "Method notes" for the exact rules.
    Raises ValueError if an origin is not 3 finite numbers or a cloud is not (N, 3).
    """
    labels = np.zeros(grid.n_voxels, dtype=np.uint8)
    shape = np.asarray(grid.shape, dtype=np.int64)
    seen_flat = []
    for k, pair in enumerate(sensor_clouds):
        try:
            origin, points = pair
        except (TypeError, ValueError):
            raise ValueError(f"sensor_clouds[{k}] must be an (origin_in_world, points_in_world) pair") from None
        o = np.asarray(origin, dtype=np.float64).reshape(-1)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise ValueError(f"sensor_clouds[{k}] origin must be 3 finite numbers, got {origin!r}")
        p = _as_points(points)
        p = p[np.all(np.isfinite(p), axis=1)]
        if p.shape[0] == 0:
            continue
        flat, inside = _flat_inside(grid, p)
        _mark_empty_kernel(labels, grid.origin, grid.voxel_size, shape, np.ascontiguousarray(o), p, flat)
        seen_flat.append(flat[inside])
    for flat in seen_flat:  # after all sensors: seen overrides empty from any sensor's rays
        labels[flat] = VoxelLabel.SEEN
    return labels.reshape(grid.shape)


def label_counts(labels) -> dict[str, int]:
    """Number of voxels per label: {"unseen": n0, "empty": n1, "seen": n2}.

    labels: array of VoxelLabel values, any shape. ValueError on values outside {0, 1, 2}.
    """
    lab = np.asarray(labels)
    if lab.size and (lab.min() < 0 or lab.max() > 2):
        raise ValueError(f"labels must be VoxelLabel values in {{0, 1, 2}}, got range [{lab.min()}, {lab.max()}]")
    counts = np.bincount(lab.reshape(-1).astype(np.intp), minlength=3)
    return {lbl.name.lower(): int(counts[lbl.value]) for lbl in VoxelLabel}


def warm_up() -> None:
    """Compile (or load from cache) the numba kernels on a tiny input so later timings exclude JIT."""
    grid = VoxelGrid(origin=np.zeros(3), voxel_size=0.1, shape=(4, 4, 4))
    points = np.array([[0.15, 0.25, 0.05], [0.35, 0.05, 0.35], [5.0, 5.0, 5.0]])
    label_voxels(grid, [(np.array([-1.0, -0.5, 1.0]), points)])
    seen_voxel_indices(grid, points)
