"""Benchmark of training and evaluation (issue 4 targets): one weight fit on 4 scenes ≤ 10 ms, the
full sweep (64 α × 70 splits) ≤ 10 s, evaluation of all 328 cases ≤ 1 s given the scenes' maps.

Run: ``.venv/bin/python benchmarks/bench_training.py``. Prints (label, median ms); nothing is
asserted. Scenes: the 8 dataset scenes when they are built, else 8 occluder patterns on the demo
scene (41 reachable views each, so 328 cases either way). "Given the maps" means prepared frames
(voxel map → counts, IK): the per-scene arrays are built inside the timed evaluation.
"""

from __future__ import annotations

import pathlib
import sys
from dataclasses import replace

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from planner.base.checkout import load_benchmark  # noqa: E402
from planner.core.decision import next_view
from planner.core.objective import Weights  # noqa: E402
from planner.learning import cross_validation  # noqa: E402
from planner.learning import evaluation as E  # noqa: E402
from planner.learning import weight_training as T
from planner.perception.frame_preparation import prepare_frame  # noqa: E402

_median_ms = load_benchmark("timing").median_ms


def scenes() -> tuple[str, list]:
    """('datasets' | 'demo variants', 8 prepared frames)."""
    try:
        import planner.io.datasets as datasets
        from planner.io import dataset_paths

        names = dataset_paths.list_scenes()
        if len(names) >= 8 and all(dataset_paths.status(n) == "built" for n in names[:8]):
            return "datasets", [prepare_frame(datasets.load_dataset_scene(n)) for n in names[:8]]
    except ImportError:
        pass
    from planner.io.synth.kinect_simulator import demo_scene

    base = prepare_frame(demo_scene(stride=4))
    rng = np.random.default_rng(0)
    frames = []
    n = base.dome.n_views
    for k in range(8):
        blob = base.geodesic[rng.integers(n)] < rng.uniform(0.2, 0.6)
        counts = np.where(blob, rng.integers(3, 40, n), rng.integers(0, 3, n))
        frames.append(replace(base, scene=replace(base.scene, name=f"demo{k + 1}"), occluders=counts))
    return "demo variants", frames


def run(repeats: int = 5) -> list[tuple[str, float]]:
    source, frames = scenes()
    arrays = T.as_arrays(frames, 3)
    cases = sum(a.n_reachable for a in arrays)
    labels = {(a.name, int(s) + 1): int(s) + 1 for a in arrays for s in a.views}  # "always stay"
    out: list[tuple[str, float]] = []
    tag = f"[{source}]"
    out.append(
        (
            f"{tag} per-scene arrays (terms, score parts, Gram) from one frame",
            _median_ms(lambda: T.scene_arrays(frames[0], 3), repeats),
        )
    )
    out.append(
        (
            f"{tag} one weight fit, 4 scenes, exact (target ≤ 10 ms)",
            _median_ms(lambda: T.fit_weights(arrays[:4], T.PAPER_ALPHAS), repeats * 20),
        )
    )
    out.append(
        (
            f"{tag} one weight fit, 4 scenes, exact, from frames (arrays built)",
            _median_ms(lambda: T.fit_weights(frames[:4], T.PAPER_ALPHAS), repeats),
        )
    )
    out.append(
        (
            f"{tag} one weight fit, 4 scenes, SLSQP from a random start (the paper's way)",
            _median_ms(lambda: T.fit_weights(arrays[:4], T.PAPER_ALPHAS, method="slsqp"), repeats),
        )
    )
    out.append(
        (
            f"{tag} cross-validation, 1 α × 70 splits (fits + test behaviour)",
            _median_ms(lambda: cross_validation.cross_validate(arrays, T.PAPER_ALPHAS), repeats),
        )
    )
    out.append(
        (
            f"{tag} full sweep 64 α × 70 splits, with label agreement (target ≤ 10000 ms)",
            _median_ms(lambda: cross_validation.alpha_sweep(arrays, labels=labels), max(1, repeats // 2)),
        )
    )
    out.append(
        (
            f"{tag} evaluation of {cases} cases given the arrays",
            _median_ms(lambda: E.evaluate(arrays, labels, Weights.paper()), repeats),
        )
    )
    out.append(
        (
            f"{tag} evaluation of {cases} cases given the maps (target ≤ 1000 ms)",
            _median_ms(lambda: E.evaluate(frames, labels, Weights.paper()), repeats),
        )
    )
    start = int(arrays[0].views[0])
    out.append(
        (
            f"{tag} one tracking step (next_view on a prepared frame)",
            _median_ms(lambda: next_view(frames[0], start, Weights.paper(), 3), repeats * 20),
        )
    )
    return out


if __name__ == "__main__":
    for label, value in run():
        print(f"  {label:<80} {value:10.3f} ms")
