"""Benchmark of planner.core.voxel_grid (paper Sec. 4.2-4.3): seen-voxel extraction and full labelling.

Scene: a 1.6 x 1.2 x 1.0 m workcell at 1 cm (160 x 120 x 100 voxels), a table top at z = 0 with
a few boxes on and above it and the floor at z = -0.75, seen by 4 Kinect-like sensors on the
workcell's top corners (about 2.6 m from the table centre). Clouds are made by casting rays from
each sensor through a 70 x 60 degree frustum, pixel by pixel in raster order like a depth image,
and keeping the nearest hit (numpy ray/plane and ray/box slab tests). Hits on the floor, outside
the workcell, are kept: real clouds have them too, and their rays still cross the grid.

Usage: .venv/bin/python benchmarks/bench_voxels.py   (prints median milliseconds; never asserts)
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import numba
import numpy as np

if not __package__:  # run as a script from a checkout: make `planner` importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.base.checkout import load_benchmark  # noqa: E402
from planner.core.voxel_grid import VoxelGrid, seen_voxel_indices
from planner.perception.raycast_labeller import label_voxels, warm_up  # noqa: E402

# Workcell: x in [-0.8, 0.8], y in [-0.6, 0.6], z in [-0.05, 0.95] so the table (z = 0) is inside.
WORKCELL_MIN = np.array([-0.8, -0.6, -0.05])
WORKCELL_MAX = np.array([0.8, 0.6, 0.95])
SENSOR_ORIGINS = np.array(
    [[1.5, 1.2, 1.8], [-1.5, 1.2, 1.8], [-1.5, -1.2, 1.8], [1.5, -1.2, 1.8]]
)  # metres, world frame
LOOK_AT = np.array([0.0, 0.0, 0.2])
FLOOR_Z = -0.75
# Axis-aligned boxes (min corner, max corner), metres, world frame: table top, target, tool, "hand".
BOXES = [
    (np.array([-0.8, -0.6, -0.03]), np.array([0.8, 0.6, 0.0])),
    (np.array([-0.10, -0.10, 0.00]), np.array([0.10, 0.10, 0.25])),
    (np.array([0.30, -0.40, 0.00]), np.array([0.50, -0.20, 0.15])),
    (np.array([-0.35, 0.15, 0.40]), np.array([-0.20, 0.30, 0.55])),
]
MAX_RANGE = 4.5  # metres, Kinect V2


def _frustum_directions(origin: np.ndarray, n: int) -> np.ndarray:
    """(~n, 3) unit ray directions, world frame: a raster of pixels over a 70 x 60 deg frustum
    aimed at LOOK_AT, row-major like a depth image (the order matters for cache behaviour)."""
    forward = LOOK_AT - origin
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    cols = max(2, int(np.sqrt(n * 70.0 / 60.0)))
    rows = max(2, n // cols)
    v, u = np.meshgrid(np.linspace(1.0, -1.0, rows), np.linspace(-1.0, 1.0, cols), indexing="ij")
    u = np.tan(np.radians(35.0)) * u.ravel()
    v = np.tan(np.radians(30.0)) * v.ravel()
    d = forward[None, :] + u[:, None] * right[None, :] + v[:, None] * up[None, :]
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _nearest_hit(origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """(n,) distance along each unit ray to the floor or the nearest box, inf if none."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = (FLOOR_Z - origin[2]) / dirs[:, 2]
    t_best = np.where((t_floor > 0.0) & np.isfinite(t_floor), t_floor, np.inf)
    for lo, hi in BOXES:
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[None, :] - origin[None, :]) / dirs
            tb = (hi[None, :] - origin[None, :]) / dirs
        t_near = np.nanmax(np.minimum(ta, tb), axis=1)
        t_far = np.nanmin(np.maximum(ta, tb), axis=1)
        hit = (t_near <= t_far) & (t_near > 0.0)
        t_best = np.where(hit & (t_near < t_best), t_near, t_best)
    return t_best


def make_scene(n_points: int) -> tuple[VoxelGrid, list[tuple[np.ndarray, np.ndarray]]]:
    """Grid (1 cm) and 4 sensor clouds with n_points // 4 points each, metres, world frame."""
    grid = VoxelGrid.from_bounds(WORKCELL_MIN, WORKCELL_MAX, 0.01)
    per_sensor = n_points // len(SENSOR_ORIGINS)
    clouds = []
    for origin in SENSOR_ORIGINS:
        n_rays = per_sensor
        while True:
            dirs = _frustum_directions(origin, n_rays)
            t = _nearest_hit(origin, dirs)
            keep = t <= MAX_RANGE
            if keep.sum() >= per_sensor:
                break
            n_rays = int(n_rays * 1.2 * per_sensor / max(keep.sum(), 1))
        pts = origin[None, :] + t[keep, None] * dirs[keep]
        # Evenly spaced subset keeps the raster order and exactly per_sensor points.
        pick = np.linspace(0, len(pts) - 1, per_sensor).round().astype(np.int64)
        clouds.append((origin.copy(), pts[pick]))
    return grid, clouds


_median_ms = functools.partial(load_benchmark("timing").median_ms, warm_up=False)


def run(repeats: int = 7) -> list[tuple[str, float]]:
    """[(label, median milliseconds over `repeats`)] for seen_voxel_indices and label_voxels."""
    warm_up()  # JIT (or cache load) is not part of the timings
    results: list[tuple[str, float]] = []
    grid, clouds = make_scene(200_000)
    all_points = np.concatenate([p for _, p in clouds])
    label_voxels(grid, clouds)  # first call on real sizes: thread pool start-up
    seen_ms = _median_ms(lambda: seen_voxel_indices(grid, all_points), repeats)
    results.append(("seen_voxel_indices 200k pts @1cm", seen_ms))
    results.append(("label_voxels 200k pts (4x50k) @1cm", _median_ms(lambda: label_voxels(grid, clouds), repeats)))
    threads = numba.get_num_threads()
    if threads > 1:  # what the prange buys on this machine
        numba.set_num_threads(1)
        try:
            results.append(("label_voxels 200k pts, 1 thread", _median_ms(lambda: label_voxels(grid, clouds), repeats)))
        finally:
            numba.set_num_threads(threads)
    for n in (50_000, 100_000, 200_000, 400_000, 800_000):
        g, c = make_scene(n)
        results.append(
            (f"label_voxels scaling {n // 1000}k pts", _median_ms(functools.partial(label_voxels, g, c), repeats))
        )
    return results


if __name__ == "__main__":
    import os

    # The machine is shared: a busy neighbour inflates the 2-thread figures, so show the load.
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"numba threads: {numba.get_num_threads()}, load average before: {load}  (median of 7 runs, ms)")
    for label, ms in run():
        print(f"{label:40s} {ms:8.2f}")
