"""A small built cache of the recorded people's benchmark for the tests: one LEGO trial of the
shared motion-capture folder copied into a temporary one, its one sequence (lego1-task1, one
seated person) built for `SECONDS` (15 frames), as tests/io/test_mocap_benchmark.py builds it."""

import shutil
from dataclasses import dataclass
from pathlib import Path

from planner.io.mocap import DEFAULT_MOCAP_DIR

SECONDS = 0.5
SEQUENCE = "lego1-task1"
TRIAL = DEFAULT_MOCAP_DIR / "data" / "lego_assembly" / "Task1_Human1_trial1.txt.gz"


@dataclass(frozen=True)
class SmallCache:
    benchmark: Path  # the benchmark's folder: the cache in benchmark/generated/lego1-task1.npz
    mocap: Path  # the recordings it was built from
    path: Path


def build_small_cache(root: Path) -> SmallCache:
    from planner.io import mocap_benchmark

    mocap = root / "mocap"
    (mocap / "lego_assembly").mkdir(parents=True)
    shutil.copy(TRIAL, mocap / "lego_assembly")
    ((_, path),) = mocap_benchmark.ensure_built(root / "benchmark", mocap, SECONDS, workers=1)
    return SmallCache(root / "benchmark", mocap, path)
