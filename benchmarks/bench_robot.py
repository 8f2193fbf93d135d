"""Benchmark of planner.robot: per-view IK for the dome, cached lookups, growth with the dome size.

Run: ``.venv/bin/python benchmarks/bench_robot.py``. Prints (label, median ms); nothing is
asserted. Geometry: the recommended demo (UR10 top-mounted 1.4 m above the table, target on
the table at (0.25, 0.05, 0) m, dome radius 0.7 m, views with θ ≤ 45°).
"""

from __future__ import annotations

import math
import pathlib
import statistics
import sys
import time

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from planner import robot as R  # noqa: E402

TARGET = np.array([0.25, 0.05, 0.0])
RADIUS = 0.7


def dome_positions(subdivisions: int, target=TARGET, theta_lim_deg: float = 45.0) -> np.ndarray:
    """(N, 3) face centres of the subdivided icosahedron within θ_lim, on the sphere around target."""
    phi = (1.0 + math.sqrt(5.0)) / 2.0
    vertices = []
    for a in (-1.0, 1.0):
        for b in (-phi, phi):
            vertices += [(0.0, a, b), (a, b, 0.0), (b, 0.0, a)]
    vertices = [np.array(v) / np.linalg.norm(v) for v in vertices]
    edge_cos = max(float(vertices[0] @ v) for v in vertices[1:])
    faces = [
        (i, j, k)
        for i in range(12)
        for j in range(i + 1, 12)
        for k in range(j + 1, 12)
        if all(abs(float(vertices[a] @ vertices[b]) - edge_cos) < 1e-9 for a, b in ((i, j), (j, k), (i, k)))
    ]
    for _ in range(subdivisions):
        midpoints: dict[tuple[int, int], int] = {}

        def midpoint(i: int, j: int) -> int:
            key = (min(i, j), max(i, j))
            if key not in midpoints:
                m = vertices[i] + vertices[j]
                vertices.append(m / np.linalg.norm(m))
                midpoints[key] = len(vertices) - 1
            return midpoints[key]

        faces = [
            child
            for a, b, c in faces
            for ab, bc, ca in [(midpoint(a, b), midpoint(b, c), midpoint(c, a))]
            for child in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))
        ]
    centres = np.array(vertices)[np.array(faces)].sum(axis=1)
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    centres = centres[np.degrees(np.arccos(np.clip(centres[:, 2], -1.0, 1.0))) <= theta_lim_deg + 1e-9]
    return np.asarray(target) + RADIUS * centres


def _median_ms(function, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        samples.append(time.perf_counter() - start)
    return 1e3 * statistics.median(samples)


def run(repeats: int = 5) -> list[tuple[str, float]]:
    """Median wall times (ms) of the robot module's hot paths."""
    mount = R.default_mount()
    positions = dome_positions(2)
    results: list[tuple[str, float]] = []

    def cold_with_model():
        R.clear_caches()
        R.solve_views(positions, TARGET, mount)

    results.append(("UR10 model + meshes build (UR10(mount))", _median_ms(lambda: R.UR10(mount), repeats)))
    results.append(("solve_views 44 views, all caches cleared (incl. model build)", _median_ms(cold_with_model, repeats)))

    R.robot_for(mount)

    def cold():
        R.clear_caches(keep_robots=True)
        R.solve_views(positions, TARGET, mount)

    results.append(("solve_views 44 views, cold (solution cache cleared)", _median_ms(cold, repeats)))
    R.solve_views(positions, TARGET, mount)
    results.append(
        ("solve_views 44 views, cached lookup", _median_ms(lambda: R.solve_views(positions, TARGET, mount), max(repeats, 50)))
    )

    # One DLS solve per view, warm-started from the nearest other reachable view (as in the sweep).
    views = R.solve_views(positions, TARGET, mount)
    robot = R.robot_for(mount)
    reachable = np.flatnonzero(views.reachable)
    spacing = np.linalg.norm(positions[reachable][:, None] - positions[reachable][None], axis=2)
    np.fill_diagonal(spacing, np.inf)
    seeds = views.joints[reachable[np.argmin(spacing, axis=1)]]

    def per_view_dls():
        for view, seed in zip(reachable, seeds):
            robot.solve_view(positions[view], TARGET, seed)

    results.append(("DLS solve per view, warm start from nearest view", _median_ms(per_view_dls, repeats) / len(reachable)))

    def per_view_from_home():
        for view in reachable:
            robot.solve_view(positions[view], TARGET, robot.home_towards(positions[view]))

    results.append(("DLS solve per view, from home turned to the view", _median_ms(per_view_from_home, repeats) / len(reachable)))
    results.append(
        ("collision check per configuration", _median_ms(lambda: [robot.in_collision(R.HOME_CONFIGURATION) for _ in range(100)], repeats) / 100)
    )
    results.append(
        ("joint_distance all pairs 44x44", _median_ms(lambda: R.joint_distance(views.joints[:, None], views.joints[None]), repeats))
    )

    for level in range(4):
        level_positions = dome_positions(level)

        def cold_level():
            R.clear_caches(keep_robots=True)
            R.solve_views(level_positions, TARGET, mount)

        elapsed = _median_ms(cold_level, repeats if len(level_positions) < 100 else max(1, repeats // 2))
        level_views = R.solve_views(level_positions, TARGET, mount)
        n, unreachable = len(level_positions), int((~level_views.reachable).sum())
        results.append((f"solve_views level {level}: {n} views ({unreachable} unreachable), cold", elapsed))
        results.append((f"solve_views level {level}: per view", elapsed / n))
    return results


if __name__ == "__main__":
    rows = run()
    width = max(len(label) for label, _ in rows)
    for label, milliseconds in rows:
        print(f"{label:<{width}}  {milliseconds:9.3f} ms")
