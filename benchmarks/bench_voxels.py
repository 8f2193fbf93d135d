"""Benchmark of planner.voxels (paper Sec. 4.2-4.3): seen-voxel extraction and full labelling.

Scene: a 1.6 x 1.2 x 1.0 m workcell at 1 cm (160 x 120 x 100 voxels), a table plane at z = 0 with
a few boxes on and above it, seen by 4 Kinect-like sensors on the workcell's top corners
(about 2.6 m from the table centre). Clouds are made by casting rays from each sensor through a
70 x 60 degree frustum and keeping the nearest hit (numpy ray/plane and ray/box slab tests).
Rays that hit the floor outside the workcell are kept: real clouds have them too.

Usage: .venv/bin/python benchmarks/bench_voxels.py   (prints median milliseconds; never asserts)
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without install

from planner.voxels import VoxelGrid, label_voxels, seen_voxel_indices, warm_up  # noqa: E402

# Workcell: x in [-0.8, 0.8], y in [-0.6, 0.6], z in [-0.05, 0.95] so the table (z = 0) is inside.
WORKCELL_MIN = np.array([-0.8, -0.6, -0.05])
WORKCELL_MAX = np.array([0.8, 0.6, 0.95])
SENSOR_ORIGINS = np.array(
    [[1.5, 1.2, 1.8], [-1.5, 1.2, 1.8], [-1.5, -1.2, 1.8], [1.5, -1.2, 1.8]]
)  # metres, world frame
LOOK_AT = np.array([0.0, 0.0, 0.2])
# Axis-aligned boxes (min corner, max corner), metres, world frame: target, tool, "hand".
BOXES = [
    (np.array([-0.10, -0.10, 0.00]), np.array([0.10, 0.10, 0.25])),
    (np.array([0.30, -0.40, 0.00]), np.array([0.50, -0.20, 0.15])),
    (np.array([-0.35, 0.15, 0.40]), np.array([-0.20, 0.30, 0.55])),
]
MAX_RANGE = 4.5  # metres, Kinect V2


def _frustum_directions(origin: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) unit ray directions, world frame, uniform in a 70 x 60 deg frustum aimed at LOOK_AT."""
    forward = LOOK_AT - origin
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    u = np.tan(np.radians(35.0)) * rng.uniform(-1.0, 1.0, n)
    v = np.tan(np.radians(30.0)) * rng.uniform(-1.0, 1.0, n)
    d = forward[None, :] + u[:, None] * right[None, :] + v[:, None] * up[None, :]
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _nearest_hit(origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """(n,) distance along each unit ray to the floor plane z = 0 or a box, inf if none."""
    t_best = np.full(dirs.shape[0], np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = -origin[2] / dirs[:, 2]
    t_best = np.where((t_plane > 0.0) & np.isfinite(t_plane), t_plane, t_best)
    for lo, hi in BOXES:
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[None, :] - origin[None, :]) / dirs
            tb = (hi[None, :] - origin[None, :]) / dirs
        t_near = np.nanmax(np.minimum(ta, tb), axis=1)
        t_far = np.nanmin(np.maximum(ta, tb), axis=1)
        hit = (t_near <= t_far) & (t_near > 0.0)
        t_best = np.where(hit & (t_near < t_best), t_near, t_best)
    return t_best


def make_scene(n_points: int, seed: int = 0) -> tuple[VoxelGrid, list[tuple[np.ndarray, np.ndarray]]]:
    """Grid (1 cm) and 4 sensor clouds with n_points // 4 points each, metres, world frame."""
    rng = np.random.default_rng(seed)
    grid = VoxelGrid.from_bounds(WORKCELL_MIN, WORKCELL_MAX, 0.01)
    per_sensor = n_points // len(SENSOR_ORIGINS)
    clouds = []
    for origin in SENSOR_ORIGINS:
        chunks, have = [], 0
        while have < per_sensor:
            dirs = _frustum_directions(origin, 2 * per_sensor, rng)
            t = _nearest_hit(origin, dirs)
            keep = t <= MAX_RANGE
            pts = origin[None, :] + t[keep, None] * dirs[keep]
            chunks.append(pts)
            have += pts.shape[0]
        clouds.append((origin.copy(), np.concatenate(chunks)[:per_sensor]))
    return grid, clouds


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def run(repeats: int = 7) -> list[tuple[str, float]]:
    """[(label, median milliseconds over `repeats`)] for seen_voxel_indices and label_voxels."""
    warm_up()  # JIT (or cache load) is not part of the timings
    results: list[tuple[str, float]] = []
    grid, clouds = make_scene(200_000)
    all_points = np.concatenate([p for _, p in clouds])
    label_voxels(grid, clouds)  # first call on real sizes: thread pool start-up
    results.append(("seen_voxel_indices 200k pts @1cm", _median_ms(lambda: seen_voxel_indices(grid, all_points), repeats)))
    results.append(("label_voxels 200k pts (4x50k) @1cm", _median_ms(lambda: label_voxels(grid, clouds), repeats)))
    for n in (50_000, 100_000, 200_000, 400_000, 800_000):
        g, c = make_scene(n, seed=n)
        results.append((f"label_voxels scaling {n // 1000}k pts", _median_ms(lambda: label_voxels(g, c), repeats)))
    return results


if __name__ == "__main__":
    import numba

    print(f"numba threads: {numba.get_num_threads()}  (median of 7 runs, ms)")
    for label, ms in run():
        print(f"{label:40s} {ms:8.2f}")
