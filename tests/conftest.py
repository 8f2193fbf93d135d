"""Shared fixtures."""

import pytest


@pytest.fixture(scope="session")
def built_datasets():
    """planner.datasets with the shipped scenes and sequence built (on first use, as `dnbv` does)."""
    from planner import datasets

    datasets.build_all()
    return datasets
