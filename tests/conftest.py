"""Shared fixtures."""

import pytest


@pytest.fixture(scope="session")
def built_datasets():
    """planner.io.datasets with the shipped scenes and sequence built (on first use, as `dnbv` does)."""
    from planner.io import dataset_build, datasets

    dataset_build.build_all()
    return datasets


@pytest.fixture(scope="session")
def scene():
    """The built-in demo scene at a quarter of the Kinect resolution (fast; frozen, so shared)."""
    from planner.io.synth.kinect_simulator import demo_scene

    return demo_scene(stride=4)


@pytest.fixture(scope="session")
def base_frame(scene):
    """The demo scene's prepared frame: counts, dome, UR10 configurations."""
    from planner.perception.frame_preparation import prepare_frame

    return prepare_frame(scene)


@pytest.fixture(scope="session")
def dataset_frames(built_datasets):
    """Every dataset scene's prepared frame (counts, dome, UR10 configurations), loaded once."""
    from planner.perception.frame_preparation import prepare_frame

    return [prepare_frame(built_datasets.load_dataset_scene(n)) for n in built_datasets.list_scenes()]
