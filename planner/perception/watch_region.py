"""The watch region: occupied space around the dome, read straight from the depth images, so the
predictor sees an occluder before it enters the dome.

The cone (`planner.perception.projective_labeller`) labels only the voxels inside the dome's hemisphere: a hand is
invisible to it until it is already in the way (docs/results/tracking.md, "What limits predictive").
The watch region is a ball of ``radius`` m about the hemisphere's origin, above the table by
``floor_height`` m (a hand rising from the table is below the hemisphere's base; the table is the
scene's plane, through ``table_centre`` with the dome's normal, not world z = 0), outside the
target's clearance. Each sensor's pixels (every ``stride``-th in both axes) whose ray meets the
ball within the sensor's range are found once (`WatchRegion.build`); per frame their depths are
back-projected (``p = o + d·R·[(u − cx)/fx, (v − cy)/fy, 1]``, d along the optical axis;
`planner.cell.pinhole_camera`) and the
points kept in the region are snapped to a lattice of ``voxel_size`` m: the occupied voxel
centres, without repeats (the voxels a measured point falls into, as `planner.core.voxel_grid`' SEEN).
No free-space reasoning: this is the surface the sensors see, for tracking motion
(`planner.tracking.predict.fronts`), not for counting.

The robot's own links are taken out by the live planner, not here (`planner.perception.live_planner.LivePlanner.
occupancy`: the voxels within 3 cm of the arm's capsules at the configuration the frame was
captured at, `SensorFrame.arm_joints` — a built frame's ``notes.arm_joints``, a bag's
``/joint_states``). Without it a moving arm inside the region reads as a moving occluder, and the
simulated sensors' parked arm (its camera 0.8 m over the target) as an obstacle of every sweep.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from planner.base.errors import InputError
from planner.cell.pinhole_camera import pixel_rays_in_world
from planner.cell.scene_spec import Sensor
from planner.core.dome import Dome
from planner.core.occluder_projection import ProjectionSettings, projection_origin

WATCH_MARGIN = 0.35  # m beyond the dome's sphere: ≈ 0.25 s of a hand at 1.5 m/s
WATCH_VOXEL = 0.02  # m: motion of a few cm per frame needs no finer lattice, and 8× fewer voxels
WATCH_STRIDE = 3  # every 3rd pixel in both axes: a 2 cm voxel at 2 m still spans ≈ 3.7 Kinect pixels
FLOOR_HEIGHT = 0.015  # m above the table plane: its noisy surface (σ ≈ 1.5 mm) stays out


@dataclass(frozen=True, eq=False)
class SensorRays:
    """One sensor's part: pixel: (P,) int64 flat pixels (v·W + u); rays: (P, 3) float32 world
    directions R·[x, y, 1] (unit optical depth); origin_from_centre: (3,) float32 m, the sensor's
    origin relative to the region's centre (points are made there, in float32); depth_min, depth_max: (P,)
    float32 m, the depths at which the pixel's point is in the region (inside the ball, above the
    floor, in the sensor's range): the per-frame test is two comparisons per pixel."""

    pixel: np.ndarray
    rays: np.ndarray
    origin_from_centre: np.ndarray
    depth_min: np.ndarray
    depth_max: np.ndarray


@dataclass(frozen=True, eq=False)
class WatchRegion:
    """centre: (3,) m, the hemisphere's origin; radius: m; target: (3,) m and clearance: m, the
    target's ball, left out; voxel_size: m; sensors: name → `SensorRays` (which hold the floor:
    points lower than ``floor_height`` m above the table plane n·(p − table_centre) = 0 are left
    out, n the dome's normal)."""

    centre: np.ndarray
    radius: float
    target: np.ndarray
    clearance: float
    voxel_size: float
    sensors: Mapping[str, SensorRays]

    @classmethod
    def build(
        cls,
        dome: Dome,
        projection: ProjectionSettings,
        sensors: Sequence[Sensor],
        table_centre: np.ndarray,
        margin: float = WATCH_MARGIN,
        voxel_size: float = WATCH_VOXEL,
        stride: int = WATCH_STRIDE,
        floor_height: float = FLOOR_HEIGHT,
    ) -> WatchRegion:
        if not (np.isfinite(margin) and margin >= 0):
            raise InputError(f"watch region margin: expected ≥ 0 m, got {margin!r}")
        if not (np.isfinite(voxel_size) and voxel_size > 0):
            raise InputError(f"watch region voxel size: expected > 0 m, got {voxel_size!r}")
        if int(stride) != stride or stride < 1:
            raise InputError(f"watch region stride: expected an integer ≥ 1, got {stride!r}")
        centre = projection_origin(dome, projection)
        radius = dome.radius + margin
        table = (
            np.asarray(table_centre, dtype=np.float64).reshape(3),
            np.asarray(dome.normal_in_world, dtype=np.float64),
        )
        rays = {s.name: _sensor_rays(s, centre, radius, table, floor_height, int(stride)) for s in sensors}
        return cls(
            centre,
            float(radius),
            np.asarray(dome.target_in_world, dtype=np.float64),
            float(projection.target_clearance),
            float(voxel_size),
            rays,
        )

    def points(self, depths: Mapping[str, np.ndarray]) -> np.ndarray:
        """(M, 3) world m: the measured points in the region, from each sensor's (H, W) depth image
        (float m along the optical axis, 0 = no return)."""
        points = self.centre + self._points_from_centre(depths)
        to_target = points - self.target
        return points[np.einsum("ij,ij->i", to_target, to_target) > self.clearance**2]

    def voxels(self, depths: Mapping[str, np.ndarray]) -> np.ndarray:
        """(V, 3) world m: the centres of the region's voxels holding a measured point, each once
        (a lattice of ``voxel_size`` m with a corner at ``centre``), those with their centre in the
        target's clearance left out. In the order of their cells' keys (x, then y, then z)."""
        span = int(np.ceil(self.radius / self.voxel_size)) + 1  # cells lie in [−span, span)
        side = 2 * span
        seen = np.zeros(side**3 // 8 + 1, dtype=np.uint8)  # bit k: the cell of key k already taken (a bit,
        # not a byte, a cell: fewer fresh pages to zero, which cost more than the pass itself)
        found = []
        for name, depth in depths.items():
            sensor = self.sensors.get(name)
            if sensor is None:
                raise InputError(f"depth image for {name!r}: no such sensor (known: {', '.join(self.sensors)})")
            keys = np.empty(len(sensor.pixel), dtype=np.int64)
            n = _new_cells(
                np.asarray(depth, dtype=np.float32).reshape(-1),
                sensor.pixel,
                sensor.rays,
                sensor.origin_from_centre,
                sensor.depth_min,
                sensor.depth_max,
                np.float32(1.0 / self.voxel_size),
                span,
                seen,
                keys,
            )
            found.append(keys[:n])
        key = np.sort(np.concatenate(found)) if found else np.zeros(0, dtype=np.int64)
        cells = np.stack([key // (side * side), key // side % side, key % side], axis=1) - span
        centres = self.centre + (cells + 0.5) * self.voxel_size
        to_target = centres - self.target
        return centres[np.einsum("ij,ij->i", to_target, to_target) > self.clearance**2]

    def _points_from_centre(self, depths: Mapping[str, np.ndarray]) -> np.ndarray:
        """(M, 3) float32 m: the region's points relative to ``centre`` (the clearance not applied)."""
        parts = []
        for name, depth in depths.items():
            sensor = self.sensors.get(name)
            if sensor is None:
                raise InputError(f"depth image for {name!r}: no such sensor (known: {', '.join(self.sensors)})")
            d = np.asarray(depth, dtype=np.float32).reshape(-1)[sensor.pixel]
            ok = np.flatnonzero((d >= sensor.depth_min) & (d <= sensor.depth_max))
            parts.append(sensor.origin_from_centre + d[ok, None] * sensor.rays[ok])
        return np.concatenate(parts) if parts else np.zeros((0, 3), dtype=np.float32)


@njit(cache=True, nogil=True)
def _new_cells(depth, pixel, rays, origin, depth_min, depth_max, inverse_voxel, span, seen, keys):  # pragma: no cover
    """One sensor's points in the region snapped to cells, the cells not yet ``seen`` appended to
    ``keys`` (((x + span)·side + y + span)·side + z + span, side = 2·span) and marked (a bit per
    key); how many.

    depth: (H·W,) float32 m; pixel, rays, origin, depth_min, depth_max: the sensor's `SensorRays`;
    inverse_voxel: float32 1/m. A point is origin + d·ray and its cell floor(p·inverse_voxel), in
    float32 as numpy computes them (`points`): one pass and no sort of every point."""
    side = 2 * span
    n = 0
    for r in range(pixel.shape[0]):
        d = depth[pixel[r]]
        if not (d >= depth_min[r] and d <= depth_max[r]):
            continue
        x = np.int64(np.floor((origin[0] + d * rays[r, 0]) * inverse_voxel))
        y = np.int64(np.floor((origin[1] + d * rays[r, 1]) * inverse_voxel))
        z = np.int64(np.floor((origin[2] + d * rays[r, 2]) * inverse_voxel))
        key = ((x + span) * side + y + span) * side + z + span
        byte, bit = key >> 3, np.uint8(1 << (key & 7))
        if not seen[byte] & bit:
            seen[byte] |= bit
            keys[n] = key
            n += 1
    return n


# The 26 neighbours of a voxel, as cell offsets.
_NEIGHBOURS = np.array(
    [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1) if (dx, dy, dz) != (0, 0, 0)]
)


def isolated_voxels(centres, voxel_size: float) -> np.ndarray:
    """(M,) bool: the voxels (centres (M, 3) m of one lattice of edge ``voxel_size``, each once) with
    none of their 26 neighbours occupied — a flying pixel or a stray return more likely than a
    surface, which the sensors see as connected voxels (the datasets' fusion drops such points by
    its neighbour count, `planner.perception.fusion.fuse`). A dense grid over their bounding box, gathered at
    the 26 offsets (no hashing)."""
    points = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    cells = np.round((points - points.min(axis=0)) / float(voxel_size)).astype(np.int64) + 1  # a border of 1
    shape = tuple(int(n) for n in cells.max(axis=0) + 2)
    flat = np.ravel_multi_index(tuple(cells.T), shape)
    grid = np.zeros(int(np.prod(shape)), dtype=bool)
    grid[flat] = True
    strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
    steps = _NEIGHBOURS @ strides  # (26,) flat offsets (the border keeps every neighbour in the grid)
    neighbours = np.zeros(len(points), dtype=bool)
    for step in steps.tolist():  # a flat offset per neighbour: one gather each
        neighbours |= grid[flat + step]
    return ~neighbours


def _sensor_rays(
    sensor: Sensor,
    centre: np.ndarray,
    radius: float,
    table: tuple[np.ndarray, np.ndarray],
    floor: float,
    stride: int,
) -> SensorRays:
    """The pixels of ``sensor`` (every ``stride``-th) whose ray meets the ball (centre, radius)
    above the floor (n·(p − c) ≥ floor, ``table`` = (c, n): a point of the table plane and its unit
    normal) within the sensor's range, and the depth interval of each."""
    v, u = np.mgrid[0 : sensor.height : stride, 0 : sensor.width : stride]
    pixel = (v * sensor.width + u).reshape(-1).astype(np.int64)
    rays = pixel_rays_in_world(sensor, stride)  # unit optical depth: p = origin + d · ray
    origin = np.asarray(sensor.origin_in_world, dtype=np.float64)
    # origin + d·ray is in the ball for d in [near, far] …
    a = np.einsum("ij,ij->i", rays, rays)
    b = rays @ (origin - centre)
    c = float((origin - centre) @ (origin - centre)) - radius**2
    root = np.sqrt(np.maximum(b * b - a * c, 0.0))
    near, far = (-b - root) / a, (-b + root) / a
    meets = b * b - a * c >= 0
    # … above the floor where n·(origin − c) + d·(n·ray) ≥ floor (a half-line in d) …
    table_point, normal = table
    rise, height = rays @ normal, float((origin - table_point) @ normal)
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = (floor - height) / rise
    above_all = np.abs(rise) < 1e-12
    low = np.where(rise > 0, np.maximum(near, crossing), near)
    high = np.where(rise < 0, np.minimum(far, crossing), far)
    low = np.where(above_all, np.where(height >= floor, near, np.inf), low)
    # … and in the sensor's range.
    low, high = np.maximum(low, sensor.min_range), np.minimum(high, sensor.max_range)
    keep = meets & (low <= high)
    # float32 about the centre: a point 4.5 m out carries ≈ 0.5 µm of rounding, far below a 2 cm voxel
    return SensorRays(
        pixel[keep],
        rays[keep].astype(np.float32),
        (origin - centre).astype(np.float32),
        low[keep].astype(np.float32),
        high[keep].astype(np.float32),
    )
