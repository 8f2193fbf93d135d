"""Benchmark of planner.cell.robot: per-view IK for the dome, cached lookups, growth with the dome size.

Run: ``.venv/bin/python benchmarks/bench_robot.py``. Prints (label, median ms); nothing is
asserted. Geometry: the recommended demo (UR10 top-mounted 1.4 m above the table, target on
the table at (0.25, 0.05, 0) m, dome radius 0.7 m, views with θ ≤ 45°).
"""

from __future__ import annotations

import functools
import pathlib
import sys

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from planner.base.checkout import load_benchmark  # noqa: E402
from planner.cell import robot as R
from planner.cell import (
    robot_mount,
    view_kinematics,  # noqa: E402
)
from planner.core.dome import build_dome  # noqa: E402

TARGET = np.array([0.25, 0.05, 0.0])
RADIUS = 0.7


def dome_positions(subdivisions: int, target=TARGET) -> np.ndarray:
    """(N, 3) view positions of planner/dome.py on the sphere around ``target``."""
    return build_dome(target_in_world=target, radius=RADIUS, subdivisions=subdivisions).positions_in_world


_median_ms = functools.partial(load_benchmark("timing").median_ms, warm_up=False)


def run(repeats: int = 5) -> list[tuple[str, float]]:
    """Median wall times (ms) of the robot module's hot paths."""
    mount = robot_mount.default_mount()
    positions = dome_positions(2)
    results: list[tuple[str, float]] = []

    def cold_with_model():
        view_kinematics.clear_caches()
        view_kinematics.solve_views(positions, TARGET, mount)

    results.append(("UR10 model + meshes build (UR10(mount))", _median_ms(lambda: R.UR10(mount), repeats)))
    results.append(
        ("solve_views 44 views, all caches cleared (incl. model build)", _median_ms(cold_with_model, repeats))
    )

    view_kinematics.robot_for(mount)

    def cold():
        view_kinematics.clear_caches(keep_robots=True)
        view_kinematics.solve_views(positions, TARGET, mount)

    results.append(("solve_views 44 views, cold (solution cache cleared)", _median_ms(cold, repeats)))
    view_kinematics.solve_views(positions, TARGET, mount)
    results.append(
        (
            "solve_views 44 views, cached lookup",
            _median_ms(lambda: view_kinematics.solve_views(positions, TARGET, mount), max(repeats, 50)),
        )
    )

    # One DLS solve per view, warm-started from the nearest other reachable view (as in the sweep).
    views = view_kinematics.solve_views(positions, TARGET, mount)
    robot = view_kinematics.robot_for(mount)
    reachable = np.flatnonzero(views.reachable)
    spacing = np.linalg.norm(positions[reachable][:, None] - positions[reachable][None], axis=2)
    np.fill_diagonal(spacing, np.inf)
    seeds = views.joints[reachable[np.argmin(spacing, axis=1)]]

    def per_view_dls():
        for view, seed in zip(reachable, seeds, strict=True):
            robot.solve_view(positions[view], TARGET, seed)

    results.append(
        ("DLS solve per view, warm start from nearest view", _median_ms(per_view_dls, repeats) / len(reachable))
    )

    def per_view_from_home():
        for view in reachable:
            robot.solve_view(positions[view], TARGET, robot.home_towards(positions[view]))

    results.append(
        ("DLS solve per view, from home turned to the view", _median_ms(per_view_from_home, repeats) / len(reachable))
    )
    results.append(
        (
            "collision check per configuration",
            _median_ms(lambda: [robot.in_collision(R.HOME_CONFIGURATION) for _ in range(100)], repeats) / 100,
        )
    )
    results.append(
        (
            "joint_distance all pairs 44x44",
            _median_ms(lambda: R.joint_distance(views.joints[:, None], views.joints[None]), repeats),
        )
    )

    for level in range(4):
        level_positions = dome_positions(level)

        def cold_level(level_positions=level_positions):
            view_kinematics.clear_caches(keep_robots=True)
            view_kinematics.solve_views(level_positions, TARGET, mount)

        elapsed = _median_ms(cold_level, repeats if len(level_positions) < 100 else max(1, repeats // 2))
        level_views = view_kinematics.solve_views(level_positions, TARGET, mount)
        n, unreachable = len(level_positions), int((~level_views.reachable).sum())
        results.append((f"solve_views level {level}: {n} views ({unreachable} unreachable), cold", elapsed))
        results.append((f"solve_views level {level}: per view", elapsed / n))
    return results


if __name__ == "__main__":
    rows = run()
    width = max(len(label) for label, _ in rows)
    for label, milliseconds in rows:
        print(f"{label:<{width}}  {milliseconds:9.3f} ms")
