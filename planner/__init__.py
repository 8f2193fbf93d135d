"""DNBV planner: the pure algorithm of Maniatis et al., "Dynamic Next Best View" (3DV 2017). It never
imports viser or dnbv_viz.

Rooms by pipeline stage, each importing only those before it: `base` (errors, checks, files),
`core` (dome, objective, projection, the one-frame decision), `cell` (scene spec, UR10, motion,
swept volumes), `perception` (labelling, fusion, the live planner), `tracking` (through time:
policies, predictors, the live tracker), `learning` (weights, labels, evaluation), `io`
(datasets, simulator, ROS bags), `report`, `cli`.

The names below are the public API, importable from ``planner`` itself (loaded on first use, so
``import planner`` stays cheap)::

    from planner import load_scene, prepare_frame, next_view, Weights
    frame = prepare_frame(load_scene("scene.json"))
    print(next_view(frame, start=10, weights=Weights.paper()).next + 1)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_PUBLIC = {
    # errors
    "InputError": "planner.base.errors",
    # the one-frame decision (secs. 4-6)
    "Dome": "planner.core.dome",
    "build_dome": "planner.core.dome",
    "Weights": "planner.core.objective",
    "PAPER_M0": "planner.core.objective",
    "score": "planner.core.objective",
    "Frame": "planner.core.decision",
    "Decision": "planner.core.decision",
    "next_view": "planner.core.decision",
    "occluded_views": "planner.core.decision",
    # the cell
    "Scene": "planner.cell.scene_spec",
    "load_scene": "planner.cell.scene_spec",
    "scene_from_spec": "planner.cell.scene_spec",
    "RobotMount": "planner.cell.robot_mount",
    "solve_views": "planner.cell.view_kinematics",
    "Trajectory": "planner.cell.motion_timing",
    # perception
    "prepare_frame": "planner.perception.frame_preparation",
    "SensorFrame": "planner.perception.live_planner",
    "LivePlanner": "planner.perception.live_planner",
    "planner_for": "planner.perception.live_planner",
    # tracking
    "track": "planner.tracking.sequence_tracking",
    "run_policy": "planner.tracking.policies",
    "PolicySettings": "planner.tracking.policies",
    "LiveTracker": "planner.tracking.live_tracker",
    # learning
    "fit_weights": "planner.learning.weight_training",
    "cross_validate": "planner.learning.cross_validation",
    "evaluate": "planner.learning.evaluation",
    "read_labels": "planner.learning.labels",
    # io
    "load_dataset_scene": "planner.io.datasets",
    "load_sequence": "planner.io.datasets",
    "BagSource": "planner.io.ros.bag_source",
    "open_bag": "planner.io.ros.replay",
}

__all__ = [
    "BagSource",
    "Decision",
    "Dome",
    "Frame",
    "InputError",
    "LivePlanner",
    "LiveTracker",
    "PAPER_M0",
    "PolicySettings",
    "RobotMount",
    "Scene",
    "SensorFrame",
    "Trajectory",
    "Weights",
    "build_dome",
    "cross_validate",
    "evaluate",
    "fit_weights",
    "load_dataset_scene",
    "load_scene",
    "load_sequence",
    "next_view",
    "occluded_views",
    "open_bag",
    "planner_for",
    "prepare_frame",
    "read_labels",
    "run_policy",
    "scene_from_spec",
    "score",
    "solve_views",
    "track",
]


def __getattr__(name: str) -> Any:
    """Load a public name's module on first use (PEP 562)."""
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # for type checkers and editors: the same names, eagerly
    from planner.base.errors import InputError
    from planner.cell.motion_timing import Trajectory
    from planner.cell.robot_mount import RobotMount
    from planner.cell.scene_spec import Scene, load_scene, scene_from_spec
    from planner.cell.view_kinematics import solve_views
    from planner.core.decision import Decision, Frame, next_view, occluded_views
    from planner.core.dome import Dome, build_dome
    from planner.core.objective import PAPER_M0, Weights, score
    from planner.io.datasets import load_dataset_scene, load_sequence
    from planner.io.ros.bag_source import BagSource
    from planner.io.ros.replay import open_bag
    from planner.learning.cross_validation import cross_validate
    from planner.learning.evaluation import evaluate
    from planner.learning.labels import read_labels
    from planner.learning.weight_training import fit_weights
    from planner.perception.frame_preparation import prepare_frame
    from planner.perception.live_planner import LivePlanner, SensorFrame, planner_for
    from planner.tracking.live_tracker import LiveTracker
    from planner.tracking.policies import PolicySettings, run_policy
    from planner.tracking.sequence_tracking import track
