"""Benchmark of the Viser app (dnbv_viz), server-side: what a click or a slider costs before the
browser gets the update, against the targets of the app issue.

* slider → replan → dome recoloured and robot reposed: ≤ 100 ms;
* switching scenes: ≤ 1 s;
* playback of the dynamic sequence, replanning every frame: ≥ 10 frames per second (≤ 100 ms
  per frame).

Run: ``.venv/bin/python benchmarks/bench_app.py`` or ``dnbv bench``. Prints (label, median ms);
nothing is asserted. A server runs on a free local port with no browser connected (the
messages are queued for clients exactly as with one). Uses the dataset's scenes and dynamic
sequence when `planner.io.datasets` has them (building missing data first, as the app does), else
the built-in demo scene, a copy of it read from disk, and a stand-in sequence made from it.
"""

from __future__ import annotations

import contextlib
import functools
import io
import pathlib
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from dnbv_viz import sources  # noqa: E402
from dnbv_viz.app import Studio  # noqa: E402
from dnbv_viz.controllers.planning import reachable_views  # noqa: E402
from planner.base.checkout import load_benchmark  # noqa: E402
from planner.io import (
    dataset_paths,  # noqa: E402
)

_median_ms = functools.partial(load_benchmark("timing").median_ms, warm_up=False)


class _StandInSequence:
    """The demo scene with its arm cloud moved a little per frame (when no dataset is built)."""

    def __init__(self, name: str, scenes: list, starts: tuple, rate_hz: float = 30.0, keyframes: dict | None = None):
        self.name, self.scenes, self.starts, self.rate_hz = name, scenes, starts, rate_hz
        self.keyframes = keyframes or {}

    @property
    def n_frames(self) -> int:
        return len(self.scenes)

    def frame(self, k: int):
        return self.scenes[k]


def _stand_in(scene, n_frames: int = 30) -> _StandInSequence:
    frames = []
    for k in range(n_frames):
        clouds = []
        for cloud in scene.clouds:
            points = cloud.points_in_world.copy()
            points[points[:, 2] > 0.2, 0] += 0.02 * k
            clouds.append(replace(cloud, points_in_world=points))
        frames.append(replace(scene, clouds=tuple(clouds)))
    return _StandInSequence("stand-in", frames, (1, 5, 11), keyframes={"a": 0, "e": n_frames - 1})


def _studio() -> tuple[Studio, str, list[str], str]:
    """The app, a tag for the data used, two static scenes to switch between, the sequence
    (Viser's start-up banner is kept out of the benchmark's output)."""
    with contextlib.redirect_stdout(io.StringIO()):
        return _make_studio()


def _make_studio() -> tuple[Studio, str, list[str], str]:
    names = dataset_paths.list_scenes()
    sequences = dataset_paths.list_sequences()
    if len(names) >= 2 and sequences:
        studio = Studio(port=0, animate=True, preload=False, per_client=False)
        return studio, "[datasets]", names[:2], sequences[0]
    from planner.cell.scene_spec import load_scene, write_scene

    demo = sources._load_demo()
    folder = pathlib.Path(tempfile.mkdtemp(prefix="dnbv-bench-app-"))
    write_scene(demo, folder)
    empty = folder / "no-dataset"
    empty.mkdir()
    extra = {
        "disk-demo": lambda progress=None: load_scene(folder / "scene.json"),
        "stand-in": ("sequence", lambda progress=None: _stand_in(demo)),
    }
    studio = Studio(
        dataset_dir=empty,
        port=0,
        catalog=sources.Catalog(empty, extra=extra),
        animate=True,
        preload=False,
        per_client=False,
    )
    return studio, "[demo]", ["demo", "disk-demo"], "stand-in"


def run(repeats: int = 5) -> list[tuple[str, float]]:
    studio, tag, (first, second), sequence_name = _studio()
    session = studio.session
    out: list[tuple[str, float]] = []
    try:
        studio.launch(wait=True, scene=first)
        panels = session.panels
        reachable = reachable_views(session.state.shown.prepared)
        n = max(repeats * 4, 20)

        # Slider → on_update (synchronous when set server-side) → next_view → redraw.
        values = iter(np.tile([0.05, 0.6, 0.2, 0.9], n * 4))
        slider = panels.weights.sliders["dist"]
        out.append(
            (
                f"{tag} w slider → replan → redraw, dome by state (target ≤ 100 ms)",
                _median_ms(lambda: setattr(slider, "value", float(next(values))), n),
            )
        )
        panels.scene.colour.value = "p_total"
        out.append(
            (
                f"{tag} w slider → replan → all 44 facets recoloured by P_total (target ≤ 100 ms)",
                _median_ms(lambda: setattr(slider, "value", float(next(values))), n),
            )
        )
        panels.scene.colour.value = "state"
        m0_values = iter(np.tile([1, 8, 3, 20], n * 4))
        out.append(
            (
                f"{tag} m0 slider → replan → recolour (target ≤ 100 ms)",
                _median_ms(lambda: setattr(panels.weights.m0, "value", int(next(m0_values))), n),
            )
        )
        starts = iter(np.tile(reachable[:8], n * 4))
        out.append(
            (
                f"{tag} start view → replan → recolour + UR10 reposed (target ≤ 100 ms)",
                _median_ms(lambda: setattr(panels.scene.start, "value", str(int(next(starts)) + 1)), n),
            )
        )
        panels.weights.reset.value = True

        # Scene switching.
        session.planning.select_scene(second)
        session.planning.select_scene(first)
        names = iter([second, first] * n)
        out.append(
            (
                f"{tag} scene switch, both loaded (target ≤ 1000 ms)",
                _median_ms(lambda: setattr(panels.scene.scene, "value", next(names)), n),
            )
        )

        def forget_second():
            studio.library.scenes.clear()
            session.planning.select_scene(first)

        out.append(
            (
                f"{tag} scene switch, first visit: load from disk + voxel map + counts + draw (target ≤ 1000 ms)",
                _median_ms(lambda: session.planning.select_scene(second), max(3, repeats), setup=forget_second),
            )
        )

        # Playback of the sequence: the worker's counts, then every frame replanned and drawn.
        session.planning.select_scene(sequence_name)
        sequence = session.state.shown.sequence
        deadline = time.monotonic() + 300
        while not session.state.playback.tracks and time.monotonic() < deadline:
            time.sleep(0.1)
        session.planning.set_start(int(sequence.starts[0]) - 1)
        frames = max(n, sequence.n_frames)
        per_frame = _median_ms(lambda: session.playback.advance(1, live=True), frames)
        out.append(
            (
                f"{tag} playback, one frame from raw data: depth images read + cone labelled + counts + replan + "
                f"cloud + dome + UR10 (= {1e3 / per_frame:.0f} fps; target ≥ 30 fps)",
                per_frame,
            )
        )
        for k in range(sequence.n_frames):  # the thinned clouds drawn (drawing only), as after the paths job
            session.playback.frame_prepared(session.state, k, fast=True)
        session.playback.set_playing(True)
        time.sleep(3.0)
        fps = session.state.playback.fps
        session.playback.set_playing(False)
        out.append(
            (
                f"{tag} playback thread, measured rate at 1× (30 Hz requested), ms per frame (= {fps:.1f} fps)",
                1e3 / max(fps, 1e-9),
            )
        )
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            studio.stop()
    return out


if __name__ == "__main__":
    for label, value in run():
        print(f"  {label:<100} {value:10.3f} ms")
