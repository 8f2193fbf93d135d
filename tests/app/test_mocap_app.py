"""The recorded people's sequences in the app, from a small cache built in a temporary folder
(tests/mocap_cache.py: one seated person, 15 frames): the Scene folder lists it, the Dynamic
folder plays it — the dome coloured from the cached counts, the person drawn as the capsules the
frames were rendered with, every policy's timeline as `dnbv track --benchmark mocap` runs it — on
a real Viser server (driven server-side, as tests/app/test_app.py), and in a real browser
(Playwright + Debian chromium, as tests/app/test_browser.py; skipped without them)."""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from mocap_cache import SEQUENCE

from dnbv_viz import layers, render, sources
from dnbv_viz.app import Studio
from dnbv_viz.state import Display
from planner.core.decision import next_view
from planner.io import mocap_benchmark as mb
from planner.tracking.policies import POLICIES

NAME = f"{sources.MOCAP_PREFIX}{SEQUENCE}"
CHROMIUM = Path("/usr/bin/chromium")


def wait_for(predicate, timeout=60.0, what="condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("mocap-dataset")  # no dataset scene: the mocap sequence and the demo


@pytest.fixture(scope="module")
def studio(small_mocap_cache, dataset):
    catalog = sources.Catalog(dataset, mocap_benchmark=small_mocap_cache.benchmark, mocap_dir=small_mocap_cache.mocap)
    app = Studio(
        dataset_dir=dataset, port=0, catalog=catalog, animate=False, preload=False, per_client=False, verbose=False
    )
    app.launch(wait=True, scene=NAME)
    yield app.session
    app.stop()


def test_the_scene_folder_lists_the_built_sequences_only(small_mocap_cache, dataset, tmp_path):
    catalog = sources.Catalog(dataset, mocap_benchmark=small_mocap_cache.benchmark, mocap_dir=small_mocap_cache.mocap)
    assert catalog.names == [NAME, "demo"] and catalog.entry(NAME).kind == "sequence"
    # nothing built: nothing listed and nothing said; the default folder is <dataset>/benchmark-mocap
    assert sources.Catalog(dataset, mocap_dir=small_mocap_cache.mocap).names == ["demo"]
    shutil.copytree(small_mocap_cache.benchmark, tmp_path / "benchmark-mocap")
    assert NAME in sources.Catalog(tmp_path, mocap_dir=small_mocap_cache.mocap).names
    # built, but the recordings are gone: not listed, said in the status line
    broken = sources.Catalog(dataset, mocap_benchmark=small_mocap_cache.benchmark, mocap_dir=tmp_path / "gone")
    assert broken.names == ["demo"] and "recorded people's sequences not usable" in broken.status


def test_the_dynamic_folder_plays_the_cached_counts_with_the_people_as_capsules(studio, small_mocap_cache):
    assert studio.planning.select_scene(NAME)
    state = studio.state
    sequence = state.shown.sequence
    assert isinstance(sequence, mb.CachedSequence) and state.inputs.start == mb.STARTS[0] - 1
    assert "LEGO-Human1 at south" in studio.panels.dynamic.status.content
    assert not studio.panels.dynamic.keyframes.visible  # a recorded sequence has no keyframes
    frames, _, _ = mb.load_sequence_cache(small_mocap_cache.path)
    for k in (0, 6, 14):
        studio.playback.show_frame(k)
        shown = studio.state.shown
        assert shown.frame_index == k and math.isnan(shown.label_ms)  # read from the cache, no image decoded
        np.testing.assert_array_equal(shown.decision.occluders, frames.frames[k].occluders)
        expected = next_view(frames.frames[k], shown.view, studio.state.inputs.weights(), studio.state.inputs.m0)
        assert shown.decision.next == expected.next
        # the dome's facets in the decision's colours (Fig. 6), the person as the frame's capsules
        colours = layers.facet_colours(shown.decision, shown.frame.kinematics, studio.state.display.colour_mode)
        assert studio.view.dome.colours == [tuple(c) for c in colours.tolist()]
        ((starts, ends, radii, _),) = sequence.people(k)
        (node,) = studio.view.people.nodes
        assert node.name == "/people/1" and tuple(node.color) == layers.PERSON
        np.testing.assert_array_equal(node.vertices, render.capsule_mesh(starts, ends, radii)[0])
        assert not studio.view.clouds.nodes  # the cache keeps no clouds: none drawn, none left over


def test_the_timelines_are_the_benchmarks_runs(studio):
    assert studio.planning.select_scene(NAME)
    wait_for(lambda: len(studio.state.playback.policy_runs) == len(POLICIES), what="the policies' runs")
    state = studio.state
    sequence, start = state.shown.sequence, state.inputs.start
    settings = sequence.policy_settings(weights=state.inputs.weights(), m0=state.inputs.m0)
    assert settings.history_s == mb.HISTORY_S
    expected = sequence.run_policies(start, POLICIES, settings)
    for policy, run in state.playback.policy_runs.items():
        np.testing.assert_array_equal(run.held, expected[policy].held)
        np.testing.assert_array_equal(run.occluded, expected[policy].occluded)
    timeline = studio.panels.dynamic.timeline.content
    assert all(f"{p}</b>:" in timeline or f"{p}:" in timeline for p in POLICIES) and "% occluded" in timeline
    wait_for(lambda: set(studio.state.playback.tracks) == {s - 1 for s in sequence.starts}, what="the tracked paths")


def test_playing_moves_the_people_and_another_scene_removes_them(studio):
    assert studio.planning.select_scene(NAME)
    first = studio.view.people.nodes[0].vertices.copy()
    studio.playback.set_playing(True)
    wait_for(lambda: studio.state.shown.frame_index >= 5, timeout=30, what="playback")
    studio.playback.set_playing(False)
    assert not np.array_equal(studio.view.people.nodes[0].vertices, first)
    assert studio.planning.select_scene("demo")
    assert studio.view.people.nodes == [] and studio.state.shown.sequence is None


def test_the_persons_colour_is_none_of_the_domes():
    from test_app import DOME_COLOURS, cielab

    distance = np.linalg.norm(cielab(layers.PERSON)[None] - cielab(DOME_COLOURS), axis=1)
    assert distance.min() >= 25


# ---------------------------------------------------------------- in a real browser


@pytest.fixture(scope="module")
def browser_studio(small_mocap_cache, dataset):
    catalog = sources.Catalog(dataset, mocap_benchmark=small_mocap_cache.benchmark, mocap_dir=small_mocap_cache.mocap)
    app = Studio(dataset_dir=dataset, port=0, catalog=catalog, preload=False, display=Display(animate=False))
    app.launch(wait=False, scene=NAME)
    yield app
    app.stop()


def test_a_browser_shows_the_person_and_the_timelines(browser_studio):
    if not CHROMIUM.exists():
        pytest.skip(f"browser test skipped: Debian chromium not found at {CHROMIUM} (scripts/browser-deps.sh)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="browser test skipped: no playwright package")
    import imageio.v3 as iio
    from test_browser import FLAGS, open_folder

    profile = tempfile.mkdtemp(prefix="dnbv-chromium-")
    try:
        with sync_api.sync_playwright() as playwright:
            context = playwright.chromium.launch_persistent_context(
                profile,
                executable_path=str(CHROMIUM),
                headless=True,
                args=FLAGS,
                viewport={"width": 960, "height": 700},
            )
            try:
                page = context.new_page()
                page.goto(browser_studio.url)
                wait_for(lambda: browser_studio.sessions, what="the page's session")
                (session,) = browser_studio.sessions.values()
                wait_for(lambda: session.state.shown.decision is not None, what="the mocap sequence in the session")
                assert isinstance(session.state.shown.sequence, mb.CachedSequence)
                page.wait_for_selector("canvas", timeout=30_000)
                open_folder(page, "Dynamic", "tracked paths (Fig. 7f)")
                page.wait_for_function(
                    "() => document.body.innerText.includes('predictive: ')", timeout=60_000
                )  # the timelines
                text = page.inner_text("body")
                assert f"{SEQUENCE} · frame 0 of 14" in text and "LEGO-Human1 at south" in text
                page.wait_for_timeout(2000)
                image = iio.imread(page.locator("canvas").first.screenshot(timeout=60_000))[..., :3].astype(int)
                r, g, b = image[..., 0], image[..., 1], image[..., 2]
                person = (r > 90) & (g > 0.4 * r) & (g < 0.75 * r) & (b > 0.35 * r) & (b < 0.72 * r)
                assert person.sum() > 150, f"only {person.sum()} pixels of the person's colour on the canvas"
            finally:
                context.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
