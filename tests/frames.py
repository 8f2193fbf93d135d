"""Frames for the tests: the demo scene's one voxel map with other occluder patterns (cheap)."""

from dataclasses import replace

import numpy as np


def variant(frame, name, seed):
    """The frame with a random blob of occluded views (and a few stray counts)."""
    rng = np.random.default_rng(seed)
    n = frame.dome.n_views
    blob = frame.geodesic[rng.integers(n)] < rng.uniform(0.2, 0.6)
    counts = np.where(blob, rng.integers(3, 40, n), rng.integers(0, 3, n))
    return replace(frame, scene=replace(frame.scene, name=name), occluders=counts)
