"""Fit the mixture weights w of P_total to the prescribed score (paper eqs. 13-14, sec. 6.1) on
the shipped scenes, and compare them with the paper's.

    python examples/fit_weights.py              # the eight dataset scenes (built on first use)
    python examples/fit_weights.py demo         # the built-in demo scene alone (fast)
"""

from __future__ import annotations

import sys

from planner import Weights, fit_weights, load_dataset_scene, prepare_frame
from planner.io.dataset_paths import SCENE_NAMES
from planner.io.synth.kinect_simulator import demo_scene
from planner.learning.weight_training import PAPER_ALPHAS, as_arrays, weight_distance


def main(argv: list[str]) -> int:
    scenes = [demo_scene()] if argv == ["demo"] else [load_dataset_scene(name) for name in SCENE_NAMES]
    arrays = as_arrays([prepare_frame(scene) for scene in scenes], m0=3)  # the per-scene terms, once
    fit = fit_weights(arrays, PAPER_ALPHAS)  # exact: the least squares over the weight simplex
    names = ("nocc", "vis", "dist", "jt")
    print("fitted w:", ", ".join(f"{n} {v:.3f}" for n, v in zip(names, fit.weights.as_array(), strict=True)))
    print("paper  w:", ", ".join(f"{n} {v:.3f}" for n, v in zip(names, Weights.paper().as_array(), strict=True)))
    print(f"distance to the paper's w: {weight_distance(fit.weights):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
