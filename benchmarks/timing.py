"""The one timing rule every benchmark here uses: the median of several runs, in milliseconds."""

from __future__ import annotations

import statistics
import time


def median_ms(function, repeats: int, setup=None, warm_up: bool = True) -> float:
    """Median wall time of ``function()`` over ``repeats`` runs, ms. ``setup()`` runs before each
    run, untimed; ``warm_up`` runs the function once first (JIT, caches, page faults)."""
    if warm_up:
        if setup is not None:
            setup()
        function()
    samples = []
    for _ in range(repeats):
        if setup is not None:
            setup()
        start = time.perf_counter()
        function()
        samples.append(time.perf_counter() - start)
    return 1e3 * statistics.median(samples)
