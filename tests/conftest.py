"""Shared fixtures, and the fast subset (`make test-fast`: ``pytest -m "not slow"``)."""

import pytest

#: Whole files of integration tests (a real browser, the app's server, bags and recordings, the
#: benchmark's build, the policies' runs through sequences): `make test-fast` leaves them out.
SLOW_FILES = {
    "test_browser.py",
    "test_app.py",
    "test_bag_source.py",
    "test_replay.py",
    "test_live_tracker.py",
    "test_policies.py",
    "test_benchmark_scenes.py",
    "test_tracking_report.py",
    "test_track_options.py",
    "test_depth_units.py",
    "test_docs.py",
    "test_examples.py",
    "test_cli.py",
    "test_bad_input.py",
    "test_datasets.py",
    "test_live_node.py",
    "test_mocap_app.py",
    "test_ros2_transport.py",
    "test_ros1_transport.py",
}
#: Tests that run the command line (a process or a whole command) are integration tests wherever they are.
SLOW_NAME_PARTS = ("cli", "dnbv_", "process")
#: `make test` runs the suite on two processes (pytest-xdist, ``--dist loadgroup``); the files of
#: one group run in one process, one after another: the real ROS stacks (a roscore, DDS
#: participants on loopback — never two at once, so their timing tests see one stack) and the
#: browser (chromium takes both cores while it renders).
XDIST_GROUPS = {
    "ros": {"test_live_node.py", "test_ros2_transport.py", "test_ros1_transport.py", "test_live_view.py"},
    "browser": {"test_browser.py", "test_mocap_app.py"},
}


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: an integration test, left out of `make test-fast`")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in SLOW_FILES or any(part in item.name for part in SLOW_NAME_PARTS):
            item.add_marker(pytest.mark.slow)
        for group, files in XDIST_GROUPS.items():
            if item.path.name in files:
                item.add_marker(pytest.mark.xdist_group(group))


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


@pytest.fixture(scope="session")
def small_mocap_cache(tmp_path_factory):
    """`mocap_cache.build_small_cache`: one recorded people's sequence of 15 frames, built once a
    session (skips without the shared motion-capture folder)."""
    import mocap_cache

    if not mocap_cache.TRIAL.is_file():
        pytest.skip(f"the shared mocap folder is not here ({mocap_cache.TRIAL})")
    return mocap_cache.build_small_cache(tmp_path_factory.mktemp("mocap-cache"))
