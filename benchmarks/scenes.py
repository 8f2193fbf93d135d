"""The scene the benchmarks measure on: frame 30 of the built dynamic sequence (its depth PNGs and
fused clouds), else the built-in demo scene."""

from __future__ import annotations


def frame_30():
    """(tag, scene) — frame 30 of the dataset's sequence, else the demo scene."""
    from planner.io import dataset_paths, datasets

    if "dynamic" in dataset_paths.list_sequences():
        try:
            sequence = datasets.load_sequence("dynamic")
            return "dynamic frame 30", sequence.frame(min(30, sequence.n_frames - 1))
        except Exception:  # not built: fall back to the demo
            pass
    from planner.io.synth.kinect_simulator import demo_scene

    return "demo scene", demo_scene()
