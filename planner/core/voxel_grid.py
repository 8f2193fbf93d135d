"""The voxel grid of the workcell and its labels (paper sec. 4.2 "Voxel map": the grid X_t =
{v_xyz} of n_x * n_y * n_z fixed-size cubic voxels, each UNSEEN, EMPTY or SEEN).

Frames and units: world frame, metres. Indices are 0-based (ix, iy, iz) with ix in [0, nx); the
paper's v_{1,1,1} is our (0, 0, 0), the min corner. Voxel membership is half-open: voxel (i, j, k)
covers ``origin + [i, i+1) * voxel_size`` per axis (OctoMap's ``coordToKey`` convention), and
``VoxelGrid.from_bounds`` uses ``shape = ceil((max - min) / size - 1e-6)`` (1.6 m / 0.01 m gives 160
voxels, not 161 from floating-point noise). The labelling itself is `planner.perception.raycast_labeller`'s
(the reference) or `planner.perception.projective_labeller`'s (the live path)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numba
import numpy as np

__all__ = [
    "NON_FINITE",
    "OUTSIDE",
    "VoxelGrid",
    "VoxelLabel",
    "as_points",
    "first_of_each_cell",
    "flat_codes",
    "point_code",
    "scatter_kernel",
    "seen_voxel_indices",
    "subdivide_voxels",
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
        try:
            shape = tuple(int(n) for n in self.shape)
            whole = all(int(n) == n for n in self.shape)  # 2.0 is fine, 2.5 is not
        except (TypeError, ValueError):
            shape, whole = (), False
        if len(shape) != 3 or not whole or any(n <= 0 for n in shape):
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
            raise ValueError(
                f"bounds_min and bounds_max must each have 3 components, got {bounds_min!r} and {bounds_max!r}"
            )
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
        return cls(origin=lo, voxel_size=size, shape=(int(shape[0]), int(shape[1]), int(shape[2])))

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
          indices: (N, 3) int64, floor((p - origin) * (1 / voxel_size)); rows where ``inside`` is False
            are set to -1 (so they can never be mistaken for a real voxel).
          inside: (N,) bool, True iff the point is finite and inside the half-open grid box.
        """
        p = as_points(points_in_world)
        codes = flat_codes(self, p)
        inside = codes >= 0
        indices = np.full(p.shape, -1, dtype=np.int64)
        indices[inside] = np.stack(np.unravel_index(codes[inside], self.shape), axis=1)
        return indices, inside

    def voxel_centres(self, indices) -> np.ndarray:
        """Centre of each voxel: (K, 3) int indices -> (K, 3) float64, metres, world frame.

        Indices are not range-checked (centres of voxels outside the grid are well defined).
        """
        idx = np.asarray(indices)
        if idx.ndim != 2 or idx.shape[1] != 3:
            raise ValueError(f"indices must have shape (K, 3), got {idx.shape}")
        return self.origin + (idx.astype(np.float64) + 0.5) * self.voxel_size

    def _shape_array(self) -> np.ndarray:
        return np.asarray(self.shape, dtype=np.int64)


def as_points(points) -> np.ndarray:
    """(N, 3) float64 C-contiguous view/copy of ``points``; ValueError on any other shape."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    return p


# Flat-index codes for points that do not land in a voxel.
OUTSIDE = -1  # finite point outside the grid box: its ray still counts
NON_FINITE = -2  # NaN / inf in any coordinate: dropped entirely


@numba.njit(cache=True, nogil=True, inline="always")
def point_code(x, y, z, gx, gy, gz, inv, nx, ny, nz):
    """Voxel of one point: the one place where point -> voxel is decided.

    Returns the C-order flat voxel index, OUTSIDE (finite, outside the box) or NON_FINITE
    (NaN / inf in any coordinate). Used by every kernel so voxel_indices, seen_voxel_indices and
    label_voxels agree voxel-for-voxel. ``inv`` is 1 / voxel_size: multiply, as OctoMap's
    coordToKey does (a division measured 5x slower here). Branch-free on purpose: inside vs
    outside is unpredictable in real clouds and a branchy version measured 2x slower.
    """
    ux = (x - gx) * inv
    uy = (y - gy) * inv
    uz = (z - gz) * inv
    # NaN fails every comparison, +-inf fails one bound: non-finite points are never inside.
    ok = (ux >= 0.0) & (ux < nx) & (uy >= 0.0) & (uy < ny) & (uz >= 0.0) & (uz < nz)
    finite = ((x - x) == 0.0) & ((y - y) == 0.0) & ((z - z) == 0.0)  # inf - inf and NaN - NaN are NaN
    # floor == trunc for u >= 0; zero the operands first so an out-of-range float never hits the cast.
    ix = int(ux if ok else 0.0)
    iy = int(uy if ok else 0.0)
    iz = int(uz if ok else 0.0)
    flat = (ix * ny + iy) * nz + iz
    return flat if ok else (OUTSIDE if finite else NON_FINITE)


@numba.njit(cache=True, nogil=True)
def flat_codes_kernel(points, grid_origin, voxel_size, shape, codes_out):
    """codes_out[r] = point_code(points[r]). points: (N, 3) float64 world; codes_out: (N,) int64.

    Serial on purpose: ~1.7 ms for 200k points; a prange version saved 0.7 ms on an idle machine
    but cost 4x more whenever another process held one of the two cores.
    """
    nx, ny, nz = shape[0], shape[1], shape[2]
    gx, gy, gz = grid_origin[0], grid_origin[1], grid_origin[2]
    inv = 1.0 / voxel_size
    for r in range(points.shape[0]):
        codes_out[r] = point_code(points[r, 0], points[r, 1], points[r, 2], gx, gy, gz, inv, nx, ny, nz)


@numba.njit(cache=True, nogil=True)
def scatter_kernel(dest, codes, value):
    """dest[codes[r]] = value for codes >= 0. dest has one spare last slot that absorbs the
    negative codes, so the loop has no unpredictable branch."""
    spare = dest.shape[0] - 1
    for r in range(codes.shape[0]):
        f = codes[r]
        dest[f if f >= 0 else spare] = value


def flat_codes(grid: VoxelGrid, points: np.ndarray) -> np.ndarray:
    """(N,) int64 C-order flat voxel index per point, or OUTSIDE / NON_FINITE."""
    codes = np.empty(points.shape[0], dtype=np.int64)
    flat_codes_kernel(points, grid.origin, grid.voxel_size, grid._shape_array(), codes)
    return codes


def seen_voxel_indices(grid: VoxelGrid, points_in_world) -> np.ndarray:
    """Voxels holding at least one point: the *seen* set of Sec. 4.3.

    grid: the VoxelGrid.
    points_in_world: (N, 3) float, metres, world frame; non-finite and outside points are ignored.
    Returns (K, 3) int64 unique voxel indices, sorted in C order (by ix, then iy, then iz).

    Implementation: flat indices scattered into a boolean mask over all voxels, then
    flatnonzero -- measured faster than np.unique (a sort: 5.7 ms vs 1 ms at 200k points on the
    1 cm workcell). np.unique is used when the grid dwarfs the cloud (the mask would dominate).
    """
    p = as_points(points_in_world)
    codes = flat_codes(grid, p)
    n = grid.n_voxels
    if n > 64 * max(codes.size, 1):
        occupied = np.unique(codes[codes >= 0])
    else:
        mask = np.zeros(n + 1, dtype=np.bool_)  # + spare slot for codes < 0
        scatter_kernel(mask, codes, True)
        occupied = np.flatnonzero(mask[:n])
    return np.stack(np.unravel_index(occupied, grid.shape), axis=1).astype(np.int64, copy=False)


def first_of_each_cell(cells: np.ndarray) -> np.ndarray:
    """(U,) int64 ascending: the index of the first row of each distinct cell of ``cells`` (M, 3)
    int64 (lattice indices, any sign; each axis spanning < 2²¹ cells). One int64 key per cell,
    so a 1-D unique rather than a row sort."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    if len(cells) == 0:
        return np.zeros(0, dtype=np.int64)
    low = cells.min(axis=0)
    key = ((cells[:, 0] - low[0]) << 42) | ((cells[:, 1] - low[1]) << 21) | (cells[:, 2] - low[2])
    _, first = np.unique(key, return_index=True)
    return np.sort(first)


def subdivide_voxels(centres, voxel_size: float, parts: int) -> np.ndarray:
    """(M·parts³, 3) float64 m: the centres of the parts³ equal children of each cubic voxel of
    side ``voxel_size`` m centred at ``centres`` (M, 3) m (their union is the voxel). parts ≥ 1."""
    parts = int(parts)
    if parts < 1:
        raise ValueError(f"parts: expected an integer ≥ 1, got {parts}")
    step = float(voxel_size) / parts
    offsets = (np.arange(parts) - 0.5 * (parts - 1)) * step
    grid = np.stack(np.meshgrid(offsets, offsets, offsets, indexing="ij"), axis=-1).reshape(-1, 3)
    points = np.asarray(centres, dtype=np.float64).reshape(-1, 1, 3)
    return (points + grid[None]).reshape(-1, 3)
