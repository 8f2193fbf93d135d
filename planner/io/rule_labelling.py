"""The shipped rule labels over the dataset's scenes (`dnbv label rule`): the rule supervisor of
`planner.learning.labels` applied to every built scene."""

from __future__ import annotations

from planner.io.dataset_paths import list_scenes
from planner.io.datasets import load_dataset_scene
from planner.learning.labels import LabelFile, rule_labels_for_frames
from planner.perception.frame_preparation import prepare_frame


def make_rule_labels(dataset_dir=None, scenes=None, progress=None) -> LabelFile:
    """Rule labels for the dataset's scenes (default: all of `planner.io.dataset_paths.list_scenes`),
    building missing scenes first."""

    names = list(scenes) if scenes is not None else list_scenes(dataset_dir)
    frames = {}
    for i, name in enumerate(names):
        frames[name] = prepare_frame(load_dataset_scene(name, dataset_dir))
        if progress is not None:
            progress(f"labelled {name}", (i + 1) / len(names))
    return rule_labels_for_frames(frames)
