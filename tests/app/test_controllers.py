"""The app's store, worker and controllers without a Viser server: a `Store`, a `Context` over a
`Library` of small scenes (the demo scene at stride 4, a copy with the arm moved and renamed, a
four-frame stand-in sequence, a scene that fails to load) in a temporary dataset folder, and the
controllers driven directly, checked against direct planner calls."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from frames import moved_arm, stand_in_sequence
from hypothesis import given, settings
from hypothesis import strategies as st

import planner.learning.labels as labels_api
from dnbv_viz.controllers import inspect as inspect_module
from dnbv_viz.controllers import playback as playback_module
from dnbv_viz.controllers.context import Context
from dnbv_viz.controllers.fitting import PRESETS_SCHEMA, FittingController, presets_path, read_presets
from dnbv_viz.controllers.inspect import InspectController
from dnbv_viz.controllers.labelling import LabellingController, disagreement_moves, truth_next
from dnbv_viz.controllers.planning import (
    LIVE_OPEN_ATTEMPTS,
    PlanningController,
    keep_sum,
    opening_start,
    reachable_views,
)
from dnbv_viz.controllers.playback import PlaybackController
from dnbv_viz.panels.inspect import chart_data
from dnbv_viz.panels.labelling import notes_markdown
from dnbv_viz.panels.scene import status_html
from dnbv_viz.panels.weights import agreement_text
from dnbv_viz.scene_view import paths_shown
from dnbv_viz.sources import Catalog, Library, Prepared
from dnbv_viz.state import PAPER_M0, TOPICS, AppState, Display, PlanInputs, Store
from dnbv_viz.worker import Worker
from planner.base.errors import FrameNotKept, InputError
from planner.core.decision import next_view
from planner.core.objective import WEIGHT_NAMES, Weights
from planner.learning.evaluation import label_agreement
from planner.learning.weight_training import DEFAULT_READING, PAPER_ALPHAS, Reading, weight_distance
from planner.tracking.sequence_tracking import track

# ---------------------------------------------------------------- scenes, sequence, helpers


def wait_for(predicate, timeout: float = 15.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


def broken_loader(progress=None):
    raise ValueError("this scene cannot be read")


STATIC = ("small", "other")


@pytest.fixture(scope="module")
def shared(scene, tmp_path_factory):
    """One library prepared once for the module (its frames are copied into each test's library)."""
    other = replace(moved_arm(scene, 0.3), name="other")
    sequence = stand_in_sequence(scene)
    extra = {
        "small": lambda progress=None: scene,
        "other": lambda progress=None: other,
        "stand-in": ("sequence", lambda progress=None: sequence),
        "broken": broken_loader,
    }
    catalog = Catalog(tmp_path_factory.mktemp("empty-dataset"), include_demo=False, extra=extra)
    library = Library(catalog, catalog.dataset_dir, tmp_path_factory.mktemp("exports"))
    for name in STATIC:
        library.static(name)
    for k in range(sequence.n_frames):
        library.light_frame("stand-in", sequence, k)
    return SimpleNamespace(extra=extra, library=library, sequence=sequence)


class App:
    """One session: store, context (notifications in ``notes``), planning; the other controllers
    are made by the tests that need them."""

    def __init__(self, shared, root):
        self.dataset = root / "dataset"
        self.dataset.mkdir()
        catalog = Catalog(self.dataset, include_demo=False, extra=shared.extra)
        self.library = Library(catalog, self.dataset, root / "exports")
        for name in STATIC:
            self.library.scenes.put(name, shared.library.static(name))
        self.library.counts.update(shared.library.counts)
        self.sequence = shared.sequence
        self.store = Store()
        self.notes: list[tuple[str, str, str]] = []  # (level, title, body)
        self.ctx = Context(
            self.store, self.library, notify=lambda title, body, level: self.notes.append((level, title, body))
        )
        self.planning = PlanningController(self.ctx)

    @property
    def state(self) -> AppState:
        return self.store.snapshot()

    def light_frames(self) -> list:
        return [self.library.light_frame("stand-in", self.sequence, k).frame for k in range(self.sequence.n_frames)]


@pytest.fixture
def app(shared, tmp_path):
    session = App(shared, tmp_path)
    yield session
    session.ctx.stop()


def decision_for(state: AppState, start: int | None = None):
    """planner.core.decision.next_view on the shown frame with the sliders' weights normalised."""
    w = np.asarray(state.inputs.weights_raw, dtype=float)
    return next_view(
        state.shown.frame,
        state.inputs.start if start is None else start,
        Weights.from_array(w / w.sum()),
        state.inputs.m0,
    )


# ---------------------------------------------------------------- Store


def test_update_returns_exactly_the_changed_topics():
    store = Store()
    state = store.snapshot()
    assert store.update(display=state.display, inputs=state.inputs) == frozenset()  # same objects: nothing changed
    assert store.snapshot() is state
    # identity, not equality: an equal but new object is a change; arrays are never compared
    assert Display() == state.display
    assert store.update(display=Display(), inputs=state.inputs) == {"display"}
    changed = store.update(
        status=replace(state.status, export="x"), fit=replace(state.fit, text="t"), display=store.snapshot().display
    )
    assert changed == {"status", "fit"}
    assert store.snapshot().status.export == "x" and store.snapshot().fit.text == "t"
    assert store.edit("display", animate=False) == {"display"}
    assert store.snapshot().generation == 0
    # a new scene bumps the generation even when no sub-state changes
    assert store.update(new_scene=True) == frozenset()
    assert store.snapshot().generation == 1


def test_unknown_topics_are_a_type_error():
    store = Store()
    with pytest.raises(TypeError, match="unknown state topics"):
        store.update(colours=Display())
    with pytest.raises(TypeError, match="unknown state topics"):
        store.update(generation=5)  # the generation is bumped by new_scene only
    with pytest.raises(TypeError, match="unknown state topics"):
        store.subscribe(("inputs", "nope"), lambda state, changed: None)
    assert store.snapshot().generation == 0


def test_subscribers_get_their_topics_once_after_the_outermost_block_outside_the_lock():
    store = Store()
    calls: dict[str, list] = {"display": [], "inputs+status": [], "fit": []}
    lock_free = []

    def other_thread_can_lock() -> bool:
        result = []

        def take():
            got = store.lock.acquire(timeout=2)
            result.append(got)
            if got:
                store.lock.release()

        thread = threading.Thread(target=take)
        thread.start()
        thread.join(5)
        return result == [True]

    def recorder(key):
        def callback(state, changed):
            calls[key].append((state, changed))
            lock_free.append(not store.lock._is_owned() and other_thread_can_lock())

        return callback

    store.subscribe(("display",), recorder("display"))
    store.subscribe(("inputs", "status"), recorder("inputs+status"))
    store.subscribe(("fit",), recorder("fit"))
    with store:
        store.edit("display", animate=False)
        with store:  # nested: still one publication, when the outermost block exits
            store.edit("status", export="a")
            store.edit("status", export="b")
            store.edit("inputs", m0=7)
        store.edit("display", point_size=0.01)
        assert all(not c for c in calls.values()), "a subscriber ran inside the lock"
    final = store.snapshot()
    assert [changed for _, changed in calls["display"]] == [{"display"}]
    assert [changed for _, changed in calls["inputs+status"]] == [{"inputs", "status"}]
    assert calls["fit"] == []  # not updated: not called
    assert calls["display"][0][0] is final and calls["inputs+status"][0][0] is final
    assert lock_free == [True, True]
    # one update outside any block: published at once, to its topic's subscribers only
    store.edit("fit", text="fitted")
    assert [changed for _, changed in calls["fit"]] == [{"fit"}] and len(calls["display"]) == 1
    # an update that changes nothing publishes nothing
    store.update(fit=store.snapshot().fit)
    assert len(calls["fit"]) == 1
    store.publish_all()
    assert [changed for _, changed in calls["display"]][-1] == {"display"}
    assert [changed for _, changed in calls["inputs+status"]][-1] == {"inputs", "status"}


def test_a_subscriber_that_updates_the_store_leaves_every_subscriber_on_the_newest_state():
    """Callbacks may call controllers (which update the store again): the subscribers after it
    must not be handed the older snapshot last."""
    store = Store()
    seen = []

    def first(state, changed):
        if state.display.animate:
            store.edit("display", animate=False)

    store.subscribe(("display",), first)
    store.subscribe(("display",), lambda state, changed: seen.append(state))
    store.edit("display", point_size=0.01)
    assert store.snapshot().display.animate is False
    assert seen and seen[-1] is store.snapshot(), "the last call of the second subscriber carried a stale state"


def test_update_if_current_drops_a_stale_generation():
    store = Store()
    published = []
    store.subscribe(TOPICS, lambda state, changed: published.append(changed))
    old = store.snapshot().generation
    store.update(new_scene=True, inputs=replace(store.snapshot().inputs, scene="B"))
    published.clear()
    before = store.snapshot()
    assert not store.update_if_current(old, status=replace(before.status, export="for A"))
    assert store.snapshot() is before and published == []
    assert store.update_if_current(before.generation, status=replace(before.status, export="for B"))
    assert store.snapshot().status.export == "for B" and published == [{"status"}]


def test_read_modify_write_under_the_lock_from_many_threads_loses_nothing():
    store = Store()
    store.edit("status", export="0")

    def bump():
        for _ in range(200):
            with store as state:
                store.update(status=replace(state.status, export=str(int(state.status.export) + 1)))

    threads = [threading.Thread(target=bump) for _ in range(6)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(20)
    assert store.snapshot().status.export == str(6 * 200)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(TOPICS), st.booleans()), min_size=1, max_size=8))
def test_changed_topics_are_the_sub_states_replaced_by_new_objects(edits):
    store = Store()
    before = store.snapshot()
    changes = {topic: (replace(getattr(before, topic)) if new else getattr(before, topic)) for topic, new in edits}
    expected = {topic for topic, value in changes.items() if value is not getattr(before, topic)}
    assert store.update(**changes) == expected
    after = store.snapshot()
    for topic in TOPICS:
        assert (getattr(after, topic) is getattr(before, topic)) == (topic not in expected)


# ---------------------------------------------------------------- Worker


def test_worker_coalesces_a_burst_into_the_newest_job():
    worker = Worker("burst")
    gate, running = threading.Event(), threading.Event()
    ran = []

    def first():
        running.set()
        gate.wait(10)
        ran.append("first")

    try:
        worker.submit(first)
        assert running.wait(5)
        for i in range(50):
            worker.submit(lambda i=i: ran.append(i))
        assert not worker.idle()
        gate.set()
        assert worker.wait_idle(10)
        assert ran == ["first", 49]  # the 49 jobs replaced while waiting never ran
    finally:
        worker.stop()


def test_worker_with_settle_time_runs_a_burst_once():
    worker = Worker("settle", settle_s=0.2)
    ran = []
    try:
        for i in range(50):
            worker.submit(lambda i=i: ran.append(i))
        assert worker.wait_idle(10)
        assert ran[-1] == 49 and len(ran) < 5
    finally:
        worker.stop()


def test_worker_with_quiet_time_runs_only_when_the_submits_stop():
    """Frames stepped every 20 ms for 0.5 s with a 0.25 s quiet time: nothing runs while they
    come (a settle time alone would run every 0.25 s), the newest runs once they stop."""
    worker = Worker("quiet", quiet_s=0.25)
    ran = []
    try:
        start = time.monotonic()
        for i in range(25):
            worker.submit(lambda i=i: ran.append((i, time.monotonic() - start)))
            time.sleep(0.02)
        stopped = time.monotonic() - start
        assert worker.wait_idle(10)
        assert [i for i, _ in ran] == [24]
        assert ran[0][1] >= stopped + 0.15  # after the last submit, not during the stepping
    finally:
        worker.stop()


def test_a_failing_job_is_reported_and_the_worker_goes_on():
    errors = []
    worker = Worker("fragile", on_error=lambda title, text: errors.append((title, text)))
    ran = []

    def boom():
        raise ValueError("boom")

    try:
        worker.submit(boom)
        assert worker.wait_idle(5)
        assert errors == [("fragile failed", "ValueError: boom")]
        worker.submit(lambda: ran.append("after"))
        assert worker.wait_idle(5) and ran == ["after"]
        assert worker._thread.is_alive()
    finally:
        worker.stop()


def test_stop_ends_the_thread_after_the_running_job():
    worker = Worker("stopping")
    running, gate = threading.Event(), threading.Event()
    ran = []

    def slow():
        running.set()
        gate.wait(10)
        ran.append("slow")

    worker.submit(slow)
    assert running.wait(5)
    worker.submit(lambda: ran.append("waiting"))
    threading.Timer(0.1, gate.set).start()
    worker.stop(timeout=5)
    assert worker.stopped and not worker._thread.is_alive()
    assert ran == ["slow"]  # the job waiting was dropped
    worker.submit(lambda: ran.append("late"))  # ignored once stopped
    time.sleep(0.05)
    assert ran == ["slow"]


def test_context_reports_worker_errors_and_stops_its_workers(app):
    worker = app.ctx.worker("job")
    worker.submit(lambda: 1 / 0)
    assert worker.wait_idle(5)
    assert app.notes[-1][0] == "error" and app.notes[-1][1] == "job failed" and "ZeroDivisionError" in app.notes[-1][2]
    assert app.ctx.log[-1][0] == "error"
    app.ctx.stop()
    assert worker.stopped and not worker._thread.is_alive()


def test_progress_bars_in_the_status(app):
    report = app.ctx.progress("scene")
    report("loading", 1.7)
    assert app.state.status.progress["scene"] == ("loading", 1.0)  # clipped to [0, 1]
    report("loading", -1)
    assert app.state.status.progress["scene"] == ("loading", 0.0)
    app.ctx.set_progress("scene", "", None)
    assert "scene" not in app.state.status.progress
    status = app.state.status
    app.ctx.set_progress("scene", "", None)  # hiding a hidden bar changes nothing
    assert app.state.status is status


# ---------------------------------------------------------------- planning


def test_select_scene_bumps_the_generation_and_opens_on_a_moving_start(app):
    assert app.planning.select_scene("small")
    state = app.state
    assert state.generation == 1 and state.inputs.scene == "small"
    reachable = reachable_views(state.shown.prepared)
    moving = [v for v in reachable if next_view(state.shown.frame, v, Weights.paper(), PAPER_M0).next != v]
    assert moving and state.inputs.start == moving[0]
    assert state.shown.view == state.inputs.start and state.shown.sequence is None
    expected = decision_for(state)
    assert state.shown.decision.next == expected.next != state.inputs.start
    assert np.allclose(state.shown.decision.terms.p_total, expected.terms.p_total)
    assert np.isfinite(state.shown.switch_ms) and np.isfinite(state.shown.replan_ms)
    assert app.planning.select_scene("other")
    assert app.state.generation == 2 and app.state.shown.frame.scene.name == "other"
    assert app.state.status.progress == {}  # the scene's progress bar is hidden again


def test_opening_start_prefers_a_view_from_which_the_planner_moves(app):
    prepared = app.library.static("small")
    frame = prepared.frame
    reachable = reachable_views(prepared)
    inputs = PlanInputs()
    # every view free: the planner stays everywhere, the scene opens on the first reachable view
    free = Prepared(replace(frame, occluders=np.zeros_like(frame.occluders)), prepared.camera_poses)
    assert all(next_view(free.frame, v).next == v for v in reachable)
    assert opening_start(free, inputs) == reachable[0]
    # one occluded view: from it the planner moves, so the scene opens there (not on view 1)
    counts = np.zeros_like(frame.occluders)
    counts[reachable[5]] = 50
    one = Prepared(replace(frame, occluders=counts), prepared.camera_poses)
    assert opening_start(one, inputs) == reachable[5]
    assert opening_start(one, inputs, preferred=reachable[2]) == reachable[2]  # a reachable preference wins
    unreachable = int(np.flatnonzero(~frame.kinematics.reachable)[0])
    assert opening_start(one, inputs, preferred=unreachable) == reachable[5]
    # through the controller (the catalogue entry's frame is taken from the library's cache)
    app.library.scenes.put("other", one)
    assert app.planning.select_scene("other")
    assert app.state.inputs.start == reachable[5] and app.state.shown.decision.next != reachable[5]


def test_a_scene_that_fails_keeps_the_scene_shown(app):
    assert app.planning.select_scene("small")
    before = app.state
    assert not app.planning.select_scene("broken")
    assert app.state.generation == before.generation and app.state.inputs.scene == "small"
    assert app.state.shown is before.shown
    level, title, body = app.notes[-1]
    assert level == "error" and "broken" in title and "cannot be read" in body
    assert "cannot be read" in app.state.status.scene_errors["broken"]
    assert not app.planning.select_scene("no-such-scene")
    assert app.notes[-1][0] == "error" and "unknown scene" in app.notes[-1][2]
    assert app.planning.select_scene("other")  # the other scenes stay usable


class DroppingLiveCell:
    """The stand-in sequence as a live cell whose view drops the newest frame while the app
    prepares it (as on a loaded machine), ``drops`` times, a newer frame having come each time."""

    live = True

    def __init__(self, sequence, drops: int):
        self.sequence, self.drops, self.edge = sequence, drops, 1
        self.name, self.rate_hz, self.keyframes, self.starts = "stand-in", sequence.rate_hz, (), sequence.starts
        self.asked: list[int] = []

    def __getattr__(self, name):
        return getattr(self.sequence, name)

    @property
    def n_frames(self) -> int:
        return self.edge + 1

    def newest_decided(self) -> int:
        return self.edge

    def decision(self, k: int) -> None:
        return None

    def frame(self, k: int):
        if k != self.edge:  # the library's own reads (the cell from frame 0)
            return self.sequence.frame(k)
        self.asked.append(int(k))
        if self.drops > 0:
            self.drops -= 1
            self.edge = min(self.edge + 1, self.sequence.n_frames - 1)
            raise FrameNotKept(f"live stand-in: frame {k} not kept")
        return self.sequence.frame(k)


def test_a_live_cell_that_drops_its_newest_frame_while_opening_opens_on_a_newer_one(app):
    cell = DroppingLiveCell(app.sequence, drops=2)
    k0, prepared = app.planning.opening_frame("stand-in", cell)
    assert cell.asked == [1, 2, 3] and k0 == 3
    assert prepared.frame.scene.name == app.sequence.frame(3).name
    assert np.array_equal(
        prepared.frame.occluders, app.library.light_frame("stand-in", app.sequence, 3).frame.occluders
    )
    # a view that keeps dropping is the view's one-line error after the attempts
    always = DroppingLiveCell(app.sequence, drops=LIVE_OPEN_ATTEMPTS)
    with pytest.raises(FrameNotKept, match="not kept"):
        app.planning.opening_frame("stand-in", always)
    assert len(always.asked) == LIVE_OPEN_ATTEMPTS


def test_step_scene_wraps_around_the_catalogue(app):
    names = app.library.catalog.names
    assert app.planning.select_scene("other")
    app.planning.step_scene(-1)
    assert app.state.inputs.scene == names[(names.index("other") - 1) % len(names)]


def test_set_start_refuses_unreachable_views_and_keeps_the_start(app):
    assert app.planning.select_scene("small")
    frame = app.state.shown.frame
    reachable = reachable_views(app.state.shown.prepared)
    assert app.planning.set_start(reachable[7])
    assert app.state.inputs.start == reachable[7] and app.state.shown.decision.start == reachable[7]
    assert app.state.shown.decision.next == decision_for(app.state).next
    unreachable = int(np.flatnonzero(~frame.kinematics.reachable)[0])
    before = app.state
    assert not app.planning.set_start(unreachable)
    assert app.state is before
    level, title, body = app.notes[-1]
    assert level == "warning" and title == "Start view" and f"view {unreachable + 1}" in body and "unreachable" in body
    assert not app.planning.set_start(frame.dome.n_views)
    assert "no such view" in app.notes[-1][2] and app.state.inputs.start == reachable[7]
    # previous / next / go to planned
    app.planning.step_start(1)
    assert app.state.inputs.start == reachable[8]
    app.planning.step_start(-1)
    assert app.state.inputs.start == reachable[7]
    planned = app.state.shown.decision.next
    app.planning.go_to_planned()
    assert app.state.inputs.start == planned


def test_set_start_before_any_scene_does_nothing(app):
    assert not app.planning.set_start(0)
    assert app.state.inputs.start is None


@pytest.mark.parametrize("name, value", [("nocc", 0.9), ("vis", 0.05), ("dist", 0.7), ("jt", 0.0), ("nocc", 1.0)])
def test_a_slider_with_keep_total_keeps_the_sum_and_plans_as_the_planner(app, name, value):
    assert app.planning.select_scene("small")
    app.planning.set_weight(name, value, keep_total=True)
    raw = np.asarray(app.state.inputs.weights_raw)
    assert raw[WEIGHT_NAMES.index(name)] == pytest.approx(value)
    assert raw.sum() == pytest.approx(1.0) and (raw >= 0).all()
    expected = next_view(app.state.shown.frame, app.state.inputs.start, Weights.from_array(raw / raw.sum()), PAPER_M0)
    decision = app.state.shown.decision
    assert decision.next == expected.next
    assert np.allclose(decision.terms.p_total, expected.terms.p_total)
    assert np.allclose(decision.weights.as_array(), raw / raw.sum())


def test_free_sliders_plan_with_normalised_weights_and_zero_weights_plan_nothing(app):
    assert app.planning.select_scene("small")
    for name in WEIGHT_NAMES:
        app.planning.set_weight(name, 0.4, keep_total=False)
    assert np.allclose(app.state.inputs.weights_raw, 0.4)
    assert np.allclose(app.state.shown.decision.weights.as_array(), 0.25)
    assert app.state.shown.decision.next == decision_for(app.state).next
    app.planning.normalise_weights()
    assert np.allclose(app.state.inputs.weights_raw, 0.25)
    for name in WEIGHT_NAMES:
        app.planning.set_weight(name, 0.0, keep_total=False)
    assert app.state.inputs.weights() is None
    assert app.state.shown.decision is None and "sum to 0" in app.state.shown.plan_error
    app.planning.normalise_weights()  # nothing to normalise: unchanged
    assert app.state.shown.decision is None
    for bad in ([0.1, 0.2, -0.1, 0.3], [0.1, np.nan, 0.2, 0.3], [0.5, 0.5, 0.5]):
        with pytest.raises(InputError, match="weights"):
            app.planning.set_weights(bad)
    app.planning.set_weight("vis", 0.6, keep_total=True)  # all others 0: they share the rest equally
    assert np.allclose(app.state.inputs.weights_raw, [0.4 / 3, 0.6, 0.4 / 3, 0.4 / 3])
    assert app.state.shown.decision is not None and app.state.shown.plan_error is None


@pytest.mark.parametrize("m0", [True, False, 0, -3, 1.5, 10_001])
def test_bad_m0_is_an_input_error_and_changes_nothing(app, m0):
    assert app.planning.select_scene("small")
    before = app.state
    with pytest.raises(InputError, match="m0"):
        app.planning.set_m0(m0)
    assert app.state is before


def test_m0_replans(app):
    assert app.planning.select_scene("small")
    app.planning.set_m0(1)
    decision = app.state.shown.decision
    assert app.state.inputs.m0 == 1 and decision.m0 == 1
    assert np.array_equal(decision.occluded, decision.occluders >= 1)
    assert decision.next == decision_for(app.state).next
    app.planning.set_m0(60.0)  # an integral float is accepted as the integer
    assert app.state.inputs.m0 == 60 and isinstance(app.state.inputs.m0, int)
    assert app.state.shown.decision.occluded.sum() <= decision.occluded.sum()


def test_alphas_are_validated(app):
    app.planning.set_alphas((1, 2, 3))
    assert app.state.inputs.alphas == (1.0, 2.0, 3.0)
    for bad in ((1, 2), (1, -2, 3), (1, np.inf, 3)):
        with pytest.raises(InputError, match="α"):
            app.planning.set_alphas(bad)
    assert app.state.inputs.alphas == (1.0, 2.0, 3.0)


def test_reset_to_paper(app):
    assert app.planning.select_scene("small")
    app.planning.set_weights([0.1, 0.2, 0.3, 0.9])
    app.planning.set_m0(9)
    app.planning.set_alphas((3, 3, 3))
    app.store.edit("fit", result=object(), text="fitted", applied=True)
    app.planning.reset_to_paper()
    state = app.state
    assert np.allclose(state.inputs.weights_raw, Weights.paper().as_array())
    assert state.inputs.alphas == PAPER_ALPHAS and state.inputs.m0 == PAPER_M0
    assert state.fit.result is None and state.fit.text == "" and not state.fit.applied
    assert state.shown.decision.next == next_view(state.shown.frame, state.inputs.start).next


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4), st.integers(0, 3), st.floats(-0.5, 1.5))
def test_keep_sum_gives_weights_summing_to_one_with_the_moved_weight_as_set(weights_raw, index, value):
    w = keep_sum(weights_raw, index, value)
    assert w.shape == (4,) and np.all(np.isfinite(w)) and np.all(w >= 0)
    assert w.sum() == pytest.approx(1.0, abs=1e-9)
    assert w[index] == min(max(value, 0.0), 1.0)
    others = [k for k in range(4) if k != index]
    raw = np.asarray(weights_raw)
    if raw[others].sum() > 1e-12 and w[index] < 1:  # the other three keep their proportions
        assert np.allclose(w[others] * raw[others].sum(), raw[others] * w[others].sum(), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4))
def test_plan_inputs_normalise_the_sliders(weights_raw):
    weights = PlanInputs(weights_raw=tuple(weights_raw)).weights()
    if sum(weights_raw) <= 0:
        assert weights is None
    else:
        assert weights.as_array().sum() == pytest.approx(1.0)
        assert np.allclose(weights.as_array() * sum(weights_raw), weights_raw, atol=1e-9)


# ---------------------------------------------------------------- stale results


def test_a_slow_preview_for_a_scene_switched_away_from_never_lands(app, monkeypatch):
    started, release = threading.Event(), threading.Event()
    marks = {"demo": 1, "other": 2}  # the scene names of "small" (the demo at stride 4) and "other"

    def slow_preview(prepared, view0):
        name = prepared.frame.scene.name
        if name == "demo":
            started.set()
            release.wait(10)
        return np.full((4, 4, 3), marks[name], dtype=np.uint8)

    monkeypatch.setattr(inspect_module, "preview_image", slow_preview)
    inspect = InspectController(app.ctx, app.planning)
    landed = []
    app.store.subscribe(
        ("selection",),
        lambda state, changed: (
            state.selection.preview is not None
            and landed.append((state.generation, int(state.selection.preview[0, 0, 0])))
        ),
    )
    assert app.planning.select_scene("small")
    generation_a = app.state.generation
    assert started.wait(10), "no preview job for the first scene"
    assert app.planning.select_scene("other")  # while A's preview is still being rendered
    release.set()
    assert wait_for(lambda: app.state.selection.preview is not None)
    assert inspect._preview.wait_idle(10)
    state = app.state
    assert int(state.selection.preview[0, 0, 0]) == marks["other"] and state.selection.preview_view == state.shown.view
    assert landed and all(mark == marks["other"] and generation > generation_a for generation, mark in landed)


def test_a_slow_tracked_paths_result_for_a_sequence_switched_away_from_is_dropped(app, monkeypatch):
    started, release = threading.Event(), threading.Event()
    real_track = playback_module.track

    def slow_track(*args, **kwargs):
        started.set()
        release.wait(10)
        return real_track(*args, **kwargs)

    monkeypatch.setattr(playback_module, "track", slow_track)
    playback = PlaybackController(app.ctx, app.planning)
    assert app.planning.select_scene("stand-in")
    assert started.wait(10), "the paths job did not start"
    assert app.planning.select_scene("small")
    release.set()
    assert playback._paths.wait_idle(10)
    assert app.state.inputs.scene == "small"
    assert dict(app.state.playback.tracks) == {} and app.state.playback.paths_note == ""


def test_inspect_selection_preview_and_voxel_layers(app):
    inspect = InspectController(app.ctx, app.planning)
    assert app.planning.select_scene("small")
    frame = app.state.shown.frame
    inspect.select(12)
    assert app.state.selection.view == 12
    assert wait_for(lambda: app.state.selection.preview_view == 12)
    image = app.state.selection.preview
    assert image.shape == (212, 256, 3) and image.dtype == np.uint8 and (image != 255).any()
    with pytest.raises(InputError, match="no such facet"):
        inspect.select(frame.dome.n_views)
    assert inspect.make_start() and app.state.inputs.start == 12
    with pytest.raises(InputError, match="voxel map"):
        inspect.set_voxel_mode("all", False)
    inspect.set_voxel_mode("seen", True)
    assert wait_for(lambda: {"seen", "occluders"} <= set(app.state.selection.voxels))
    voxels = app.state.selection.voxels
    assert len(voxels["occluders"]) == int(frame.occluders.sum())  # the voxels the planner counted
    assert len(voxels["seen"]) > len(voxels["occluders"])
    inspect.set_voxel_mode("off", False)
    assert wait_for(lambda: not app.state.selection.voxels)
    # another scene clears the selection
    assert app.planning.select_scene("other")
    assert app.state.selection.view is None


# ---------------------------------------------------------------- playback


def test_playback_tracks_from_the_start_and_keeps_it(app):
    playback = PlaybackController(app.ctx, app.planning)
    sequence = app.sequence
    assert app.planning.select_scene("stand-in")
    state = app.state
    start = sequence.starts[0] - 1
    assert state.inputs.start == start and state.shown.frame_index == 0 and state.shown.view == start
    weights, m0 = state.inputs.weights(), state.inputs.m0
    expected = track(app.light_frames(), start, weights, m0).path
    assert state.shown.decision.next == expected[1]
    for k in (1, 2, 3):
        playback.advance(1)
        state = app.state
        assert state.shown.frame_index == k and state.inputs.start == start
        assert state.shown.view == expected[k]  # the planned view of frame k − 1 is held in frame k
        assert state.shown.decision.start == expected[k]
        assert state.shown.decision.next == next_view(state.shown.frame, expected[k], weights, m0).next
    assert list(state.playback.path) == expected[:4]
    playback.advance(1)  # wraps to frame 0: the start again
    assert app.state.shown.frame_index == 0 and app.state.shown.view == start
    playback.advance(-1)
    assert app.state.shown.frame_index == 3 and app.state.shown.view == expected[3]
    # keyframes
    playback.jump_to_keyframe("c")
    assert app.state.shown.frame_index == 2 and app.state.shown.view == expected[2]
    assert app.state.shown.frame.scene.clouds  # not fast: the frame with its full clouds
    with pytest.raises(InputError, match="keyframe 'z'"):
        playback.jump_to_keyframe("z")
    # other weights: the path is tracked again with them
    app.planning.set_weight("nocc", 0.9, keep_total=True)
    state = app.state
    again = track(app.light_frames(), start, state.inputs.weights(), m0).path
    assert state.shown.frame_index == 2 and state.shown.view == again[2] and state.inputs.start == start


def test_track_from_restarts_at_frame_zero(app):
    playback = PlaybackController(app.ctx, app.planning)
    sequence = app.sequence
    assert app.planning.select_scene("stand-in")
    playback.show_frame(2)
    start1 = sequence.starts[1]
    playback.track_from(start1)
    state = app.state
    assert state.shown.frame_index == 0 and state.inputs.start == start1 - 1 and state.shown.view == start1 - 1
    expected = track(app.light_frames(), start1 - 1, state.inputs.weights(), state.inputs.m0).path
    playback.advance(1)
    assert app.state.shown.view == expected[1] and app.state.inputs.start == start1 - 1
    unreachable = int(np.flatnonzero(~state.shown.frame.kinematics.reachable)[0])
    playback.track_from(unreachable + 1)  # refused: start and frame stay
    assert app.state.inputs.start == start1 - 1 and app.state.shown.frame_index == 1


def test_paths_worker_tracks_every_start_as_the_planner(app):
    PlaybackController(app.ctx, app.planning)  # its paths worker runs on every new sequence, w or m0
    sequence = app.sequence
    assert app.planning.select_scene("stand-in")
    assert wait_for(lambda: len(app.state.playback.tracks) == len(sequence.starts)), app.state.playback.paths_note
    state = app.state
    frames = app.light_frames()
    for start1 in sequence.starts:
        expected = track(frames, start1 - 1, state.inputs.weights(), state.inputs.m0)
        assert state.playback.tracks[start1 - 1].path == expected.path
    assert state.playback.paths_note == ""
    # other weights: the paths are tracked again
    old = state.playback.tracks
    app.planning.set_weights([0.9, 0.05, 0.03, 0.02])
    assert wait_for(lambda: app.state.playback.tracks is not old and len(app.state.playback.tracks) == 3)
    state = app.state
    for start1 in sequence.starts:
        assert (
            state.playback.tracks[start1 - 1].path
            == track(frames, start1 - 1, state.inputs.weights(), state.inputs.m0).path
        )
    assert "dynamic" not in state.status.progress


def test_play_and_pause_never_change_the_start(app):
    playback = PlaybackController(app.ctx, app.planning)
    assert app.planning.select_scene("stand-in")
    start = app.state.inputs.start
    with pytest.raises(InputError, match="speed"):
        playback.set_speed(0)
    playback.set_speed(2.0)
    playback.set_playing(True)
    assert app.state.playback.playing
    assert wait_for(lambda: app.state.shown.frame_index >= 2)
    playback.set_playing(False)
    assert playback._player.wait_idle(5)
    state = app.state
    assert not state.playback.playing and np.isfinite(state.playback.fps) and state.inputs.start == start
    expected = track(app.light_frames(), start, state.inputs.weights(), state.inputs.m0).path
    assert state.shown.view == expected[state.shown.frame_index]
    assert state.shown.display_clouds is not None  # playback draws thinned clouds
    # a static scene cannot play, and has no keyframes
    assert app.planning.select_scene("small")
    playback.set_playing(True)
    assert not app.state.playback.playing
    with pytest.raises(InputError, match="keyframe"):
        playback.jump_to_keyframe("a")


def test_playback_keeps_the_clock_and_skips_the_frames_planning_cannot_keep_up_with(app, monkeypatch):
    """At 1× the sequence moves on at its rate on the wall clock: when planning one frame takes
    three periods, the frames due meanwhile are skipped and counted, not played slower (the bug:
    30 Hz asked played at the planner's ≈ 12 frames a second). The frame drawn after a skip still
    holds the view tracked from the start."""
    playback = PlaybackController(app.ctx, app.planning)
    assert app.planning.select_scene("stand-in")
    start, rate, n = app.state.inputs.start, app.sequence.rate_hz, app.sequence.n_frames
    planned = app.library.plan_raw

    def slow_plan_raw(name, sequence, k):
        time.sleep(3.0 / rate)  # planning a frame takes three periods of the sequence
        return planned(name, sequence, k)

    monkeypatch.setattr(app.library, "plan_raw", slow_plan_raw)
    steps: list[tuple[float, int, int]] = []  # (when, step, frame before) of each frame drawn
    advance = playback.advance

    def counted_advance(step=1, fast=False, live=False):
        steps.append((time.perf_counter(), step, app.state.shown.frame_index))
        advance(step, fast, live)
        k = app.state.shown.frame_index
        held.append((k, app.state.shown.view))

    held: list[tuple[int, int]] = []
    monkeypatch.setattr(playback, "advance", counted_advance)
    began = time.perf_counter()
    playback.set_playing(True)
    time.sleep(2.0)
    playback.set_playing(False)
    assert playback._player.wait_idle(5)
    last_call = steps[-1][0]
    moved = sum(step for _, step, _ in steps)
    due = rate * (last_call - began)  # frames the clock had moved on when the last frame was asked
    assert due - 3 <= moved <= due + 1, f"{moved} frames moved on, {due:.1f} due on the clock"
    assert max(step for _, step, _ in steps) >= 2
    assert all((before + step) % n == k for (_, step, before), (k, _) in zip(steps, held, strict=True))
    state = app.state
    assert state.playback.skipped == moved - len(steps) > 0
    assert np.isfinite(state.playback.fps) and state.playback.fps < rate  # drawn per second < asked
    expected = track(app.light_frames(), start, state.inputs.weights(), state.inputs.m0).path
    assert all(view == expected[k] for k, view in held)  # skipped frames are tracked through
    assert state.inputs.start == start


# ---------------------------------------------------------------- labelling


@pytest.fixture
def labelling(app):
    controller = LabellingController(app.ctx, app.planning)
    assert app.planning.select_scene("small")
    return controller


def test_bad_labeller_names_get_no_file(app, labelling):
    for name in ("../x", "a/b", "bad name", "x" * 65):
        app.notes.clear()
        assert not labelling.set_labeller(name)
        lab = app.state.labelling
        assert lab.path is None and lab.labeller == "" and lab.error and "labeller" in lab.error
        assert app.notes[-1][0] == "error" and app.notes[-1][1] == "Labeller name"
        assert not labelling.click(3)
        assert app.notes[-1][0] == "warning"
    assert not labelling.set_labeller("  ")
    assert app.state.labelling.error is None
    assert not any(p.is_file() for p in app.dataset.rglob("*"))


def test_click_saves_advances_and_undo_goes_back(app, labelling):
    assert labelling.set_labeller("tester")
    path = app.dataset / "labels" / "person-tester.json"
    assert app.state.labelling.path == path.resolve() and app.state.labelling.file is None
    reachable = reachable_views(app.state.shown.prepared)
    first = app.state.inputs.start
    i = reachable.index(first)
    assert labelling.click(20)
    saved = labels_api.read_labels(path)  # saved at once, through planner.learning.labels
    assert saved.kind == "person" and saved.labeller == "tester"
    assert saved.lookup() == {("demo", first + 1): 21}
    assert app.state.labelling.file.lookup() == saved.lookup()
    assert app.notes[-1][0] == "success"
    second = reachable[i + 1]
    assert app.state.inputs.start == second  # on to the next unlabelled start
    assert labelling.click(30)
    assert labels_api.read_labels(path).lookup() == {("demo", first + 1): 21, ("demo", second + 1): 31}
    assert app.state.inputs.start == reachable[i + 2]
    # relabel the first start, then undo three times
    app.planning.set_start(first)
    assert labelling.click(5)
    assert labels_api.read_labels(path).lookup()[("demo", first + 1)] == 6
    assert labelling.undo()
    assert labels_api.read_labels(path).lookup()[("demo", first + 1)] == 21 and app.state.inputs.start == first
    assert labelling.undo()
    assert labels_api.read_labels(path).lookup() == {("demo", first + 1): 21} and app.state.inputs.start == second
    assert labelling.undo()
    assert labels_api.read_labels(path).lookup() == {} and app.state.inputs.start == first
    assert app.state.labelling.file.lookup() == {}
    assert not labelling.undo()
    assert app.notes[-1][:2] == ("warning", "Undo")


def test_labelling_the_last_start_moves_on_to_the_next_scene(app, labelling):
    assert labelling.set_labeller("tester")
    reachable = reachable_views(app.state.shown.prepared)
    existing = tuple(labels_api.Label("demo", v + 1, v + 1, "tester", labels_api.utc_now()) for v in reachable[1:])
    labels_api.write_labels(
        app.state.labelling.path, labels_api.LabelFile("tester", "person", None, labels_api.utc_now(), existing)
    )
    assert labelling.set_labeller("tester")  # read again
    app.planning.set_start(reachable[0])
    assert labelling.click(5)
    assert len(labels_api.read_labels(app.state.labelling.path).labels) == len(reachable)
    assert app.state.inputs.scene == "other"  # "broken" is a static scene too, but fails: skipped
    assert app.notes[-1][2] == "demo is done; on to other"


def test_set_truth(app, labelling):
    with pytest.raises(InputError, match="no label file 'nope.json'"):
        labelling.set_truth("nope.json")
    assert labelling.set_labeller("tester")
    assert labelling.click(7)
    labelling.set_truth("person-tester.json")  # the labeller's own file may be compared with
    lab = app.state.labelling
    assert lab.truth_path == lab.path and lab.truth.lookup() == lab.file.lookup()
    assert labelling.truth_options() == ("person-tester.json", "(none)")
    labelling.set_truth("(none)")
    assert app.state.labelling.truth is None and app.state.labelling.truth_path is None


def test_agreements_between_labellers_and_with_the_planner(app, labelling):
    reachable = reachable_views(app.state.shown.prepared)
    r0, r1 = reachable[0], reachable[1]
    other = app.dataset / "labels" / "person-other.json"
    now = labels_api.utc_now()
    labels_api.write_labels(
        other,
        labels_api.LabelFile(
            "other",
            "person",
            None,
            now,
            (labels_api.Label("demo", r0 + 1, 5, "other", now), labels_api.Label("demo", r1 + 1, 6, "other", now)),
        ),
    )
    labelling.set_truth("person-other.json")
    # planner vs the compared file, at the current w and m0
    state = app.state
    planned = [next_view(state.shown.frame, s, state.inputs.weights(), state.inputs.m0).next + 1 for s in (r0, r1)]
    agree = sum(p == n for p, n in zip(planned, (5, 6), strict=True))
    assert wait_for(lambda: app.state.labelling.agreement == (agree, 2, agree, 2)), app.state.labelling.agreement
    assert app.state.labelling.between is None  # no file of this labeller yet
    # this labeller's file: one agreeing case, one not
    assert labelling.set_labeller("tester")
    app.planning.set_start(r0)
    assert labelling.click(4)  # → 5, as "other"
    assert app.state.inputs.start == r1
    assert labelling.click(6)  # → 7, "other" says 6
    assert wait_for(lambda: app.state.labelling.between is not None and app.state.labelling.between.n_common == 2)
    between = app.state.labelling.between
    expected = label_agreement(labels_api.read_labels(app.state.labelling.path), labels_api.read_labels(other))
    assert between.n_agree == expected.n_agree == 1 and between.kappa == expected.kappa
    assert between.disagreements == (("demo", r1 + 1, 7, 6),)
    app.planning.set_start(r1)
    assert disagreement_moves(app.state) == [(r1, 6, 5)]


def test_counts_over_all_scenes_are_the_datasets_cases_not_the_demos(shared, tmp_path):
    """Labelling progress, the planner's agreement and the labellers' agreement "over all scenes"
    count the dataset's cases only (the bug: "all scenes: N of 369", the 328 of the eight scenes
    plus the built-in demo's 41); the demo's own labels still count for the demo shown."""
    from dnbv_viz.panels.labelling import progress_markdown
    from dnbv_viz.sources import DEMO

    small = shared.library.static("small")
    scene_a = Prepared(replace(small.frame, scene=replace(small.frame.scene, name="scene-a")), small.camera_poses)
    extra = {"scene-a": lambda progress=None: scene_a.frame.scene, DEMO: shared.extra["small"]}
    catalog = Catalog(tmp_path / "dataset", include_demo=False, extra=extra)
    assert catalog.case_names() == ["scene-a"]
    assert Catalog(tmp_path / "dataset", include_demo=False, extra={DEMO: extra[DEMO]}).case_names() == [DEMO]
    library = Library(catalog, tmp_path / "dataset", tmp_path / "exports")
    library.scenes.put("scene-a", scene_a)
    library.scenes.put(DEMO, small)
    assert set(library.loaded_cases()) == {"scene-a"} and library.case_scene_names() == {"scene-a"}
    store = Store()
    ctx = Context(store, library)
    try:
        planning = PlanningController(ctx)
        labelling = LabellingController(ctx, planning)
        assert planning.select_scene(DEMO) and store.snapshot().shown.frame.scene.name == "demo"
        r = reachable_views(small)
        n = len(r)
        now = labels_api.utc_now()
        other = tmp_path / "dataset" / "labels" / "person-other.json"
        cases = [("scene-a", r[0] + 1, 5), ("demo", r[0] + 1, 5), ("demo", r[1] + 1, 6)]
        labels_api.write_labels(
            other,
            labels_api.LabelFile(
                "other", "person", None, now, tuple(labels_api.Label(*c, "other", now) for c in cases)
            ),
        )
        labelling.set_truth("person-other.json")
        assert labelling.set_labeller("tester")
        for scene, start1, next1 in cases:
            labels_api.add_label(store.snapshot().labelling.path, scene, start1, next1, "tester")
        labelling.set_labeller("tester")  # read back
        state = store.snapshot()
        text = progress_markdown(state, library)
        assert f"demo: **2 of {n}**" in text and f"dataset scenes: **1 of {n}**" in text, text
        weights, m0 = state.inputs.weights(), state.inputs.m0
        ours = {c: next_view(small.frame, c[1] - 1, weights, m0).next + 1 == c[2] for c in cases}
        expected = (ours[cases[1]] + ours[cases[2]], 2, int(ours[cases[0]]), 1)

        # agreement and between come from one background pass; an earlier pass (before the
        # labeller's file was set) already has this agreement but no between yet
        def settled() -> bool:
            now = store.snapshot().labelling
            return now.agreement == expected and now.between is not None

        assert wait_for(settled), store.snapshot().labelling
        between = store.snapshot().labelling.between
        assert between.n_common == 1 and between.left_out == 4
    finally:
        ctx.stop()


def test_kappa_is_shown_with_n_and_only_from_enough_common_cases(tmp_path):
    """The bug: "Cohen's κ = 1.000" after one common case. The line says n, and κ only from
    planner.learning.evaluation.KAPPA_MIN_CASES (20) common cases on."""
    from dnbv_viz.panels.labelling import between_markdown
    from dnbv_viz.state import Labelling
    from planner.learning.evaluation import KAPPA_MIN_CASES

    now = labels_api.utc_now()

    def files(n: int):
        mine = [labels_api.Label("scene1", s, 1 + s % 3, "me", now) for s in range(1, n + 1)]
        theirs = [labels_api.Label("scene1", s, 1 + (s % 3 if s % 4 else 0), "you", now) for s in range(1, n + 1)]
        return (
            labels_api.LabelFile(who, "person", None, now, tuple(labels))
            for who, labels in (("me", mine), ("you", theirs))
        )

    def line(n: int) -> str:
        mine, theirs = files(n)
        lab = Labelling(
            labeller="me",
            path=tmp_path / "person-me.json",
            file=mine,
            truth_path=tmp_path / "person-you.json",
            truth=theirs,
            between=label_agreement(mine, theirs),
        )
        return between_markdown(AppState(labelling=lab))

    one = line(1)
    assert "1 of 1 cases agree" in one and "n = 1" in one and "κ =" not in one and "20 common cases" in one
    assert "κ =" not in line(KAPPA_MIN_CASES - 1)
    mine, theirs = files(KAPPA_MIN_CASES)
    kappa = label_agreement(mine, theirs).kappa
    assert f"Cohen's κ = {kappa:.3f} (n = {KAPPA_MIN_CASES})" in line(KAPPA_MIN_CASES) and 0 < kappa < 1


def test_a_corrupt_own_label_file_is_reported_and_kept(app, labelling):
    path = app.dataset / "labels" / "person-mallory.json"
    path.parent.mkdir(parents=True)
    path.write_text('{"schema": "dnbv-labels/1", "labels": [')
    content = path.read_bytes()
    assert labelling.set_labeller("mallory")
    assert "kept unchanged" in app.state.labelling.error and app.notes[-1][:2] == ("error", "Corrupt label file")
    start = app.state.inputs.start
    assert not labelling.click(7)
    assert path.read_bytes() == content and app.state.inputs.start == start
    labelling.set_truth("person-mallory.json")
    assert app.state.labelling.truth is None and app.state.labelling.truth_error


# ---------------------------------------------------------------- fitting and presets


@pytest.fixture
def fitting(app):
    assert app.planning.select_scene("small")
    return FittingController(app.ctx, app.planning)


def test_presets_round_trip(app, fitting):
    app.planning.set_weights([0.1, 0.2, 0.3, 0.4])
    app.planning.set_m0(7)
    app.planning.set_alphas((1.0, 2.0, 0.25))
    path = fitting.save_preset(" mine ")
    assert path == presets_path(app.dataset) == app.dataset / "presets" / "weights.json"
    document = json.loads(path.read_text())
    assert document["schema"] == PRESETS_SCHEMA
    assert document["presets"] == {"mine": {"weights": [0.1, 0.2, 0.3, 0.4], "alphas": [1.0, 2.0, 0.25], "m0": 7}}
    fitting.save_preset("second")
    assert fitting.preset_names() == ["mine", "second"]
    app.planning.reset_to_paper()
    assert app.state.inputs.m0 == PAPER_M0
    fitting.load_preset("mine")
    inputs = app.state.inputs
    assert inputs.weights_raw == (0.1, 0.2, 0.3, 0.4) and inputs.alphas == (1.0, 2.0, 0.25) and inputs.m0 == 7
    assert app.state.shown.decision.m0 == 7 and app.state.shown.decision.next == decision_for(app.state).next
    with pytest.raises(InputError, match="no preset 'nope'"):
        fitting.load_preset("nope")


@pytest.mark.parametrize(
    "text",
    [
        "{not json",
        '{"schema": "other/1", "presets": {}}',
        "[1, 2]",
        json.dumps({"schema": PRESETS_SCHEMA, "presets": []}),
        json.dumps({"schema": PRESETS_SCHEMA, "presets": {"a": {"weights": [1, 2]}}}),
    ],
)
def test_a_corrupt_presets_file_is_an_input_error_and_is_kept(app, fitting, text):
    path = fitting.presets_file
    path.parent.mkdir(parents=True)
    path.write_text(text)
    with pytest.raises(InputError) as error:
        fitting.save_preset("mine")
    assert str(path) in str(error.value)
    assert path.read_text() == text  # never overwritten
    with pytest.raises(InputError, match="weights.json"):
        fitting.load_preset("a")
    assert fitting.preset_names() == []
    assert sorted(p.name for p in path.parent.iterdir()) == ["weights.json"]  # no temporary file left


@pytest.mark.parametrize(
    "preset",
    [
        {"weights": [0.1, 0.2, 0.3, 0.4], "alphas": ["x", 1, 2], "m0": 3},
        {"weights": [0.1, 0.2, 0.3, 0.4], "alphas": [0.5, -1, 2], "m0": 3},
        {"weights": [0.1, 0.2, 0.3, 0.4], "alphas": [0.5, 1, 2], "m0": 0},
        {"weights": [0.1, 0.2, 0.3, 0.4], "alphas": [0.5, 1, 2], "m0": True},
        {"weights": [0.1, 0.2, 0.3, float("inf")], "alphas": [0.5, 1, 2], "m0": 3},
        {"weights": [0.1, 0.2, 0.3, True], "alphas": [0.5, 1, 2], "m0": 3},
        {"weights": [0.1, 0.2, 0.3, 10**400], "alphas": [0.5, 1, 2], "m0": 3},
        {"weights": [0.1, 0.2, 0.3, 0.4], "alphas": [0.5, float("nan"), 2], "m0": 3},
    ],
)
def test_a_preset_with_bad_values_is_refused_naming_the_file_and_changes_nothing(app, fitting, preset):
    path = fitting.presets_file
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"schema": PRESETS_SCHEMA, "presets": {"bad": preset}}))
    with pytest.raises(InputError, match="weights.json"):
        read_presets(path)
    before = app.state
    with pytest.raises(InputError, match="weights.json"):
        fitting.load_preset("bad")
    assert app.state.inputs is before.inputs  # nothing applied half-way


@pytest.mark.parametrize("name", ["../x", "a/b", "", "  ", "x" * 65, "bad name", "dot.json", None, 3])
def test_bad_preset_names_are_refused(app, fitting, name):
    with pytest.raises(InputError, match="preset name"):
        fitting.save_preset(name)
    assert not fitting.presets_file.exists()
    assert not any(p.is_file() for p in app.dataset.rglob("*"))


def test_fit_is_a_preview_until_applied(app, fitting):
    fitting.fit()
    assert wait_for(lambda: app.state.fit.result is not None, timeout=30), app.state.fit.text
    state = app.state
    assert not state.fit.running and "residual" in state.fit.text and not state.fit.applied
    assert np.allclose(state.inputs.weights_raw, Weights.paper().as_array())  # a preview: the sliders stay
    from dnbv_viz.sources import fit_weights

    frames = [app.library.static(name).frame for name in STATIC]  # "broken" is skipped with a warning
    expected = fit_weights(frames, state.inputs.alphas, state.inputs.m0)
    assert np.allclose(state.fit.result.weights.as_array(), expected.weights.as_array(), atol=1e-9)
    assert any(level == "warning" and "broken" in title for level, title, _ in app.notes)
    assert fitting.apply_fit()
    assert np.allclose(app.state.inputs.weights_raw, expected.weights.as_array()) and app.state.fit.applied
    fitting.discard_fit()
    assert not fitting.apply_fit() and app.notes[-1][0] == "warning"
    assert "weights" not in app.state.status.progress


def test_fit_uses_the_chosen_reading_and_reports_the_distance_to_the_papers_w(app, fitting):
    assert app.state.fit.reading == DEFAULT_READING == Reading("affine", "current")
    frames = [app.library.static(name).frame for name in STATIC]
    from dnbv_viz.sources import fit_weights

    for reading in (Reading("scale", "next"), DEFAULT_READING):
        fitting.set_reading(reading.name)
        assert app.state.fit.reading == reading
        fitting.fit()
        assert wait_for(lambda: app.state.fit.result is not None, timeout=30), app.state.fit.text
        result = app.state.fit.result
        expected = fit_weights(frames, app.state.inputs.alphas, app.state.inputs.m0, reading=reading)
        assert result.reading == reading
        assert np.allclose(result.weights.as_array(), expected.weights.as_array(), atol=1e-9)
        assert f"reading {reading.name}" in app.state.fit.text
        assert f"distance to the paper's w {weight_distance(result.weights):.3f}" in app.state.fit.text
    with pytest.raises(InputError, match="fit: expected one of"):
        fitting.set_reading("fitted/next")
    assert app.state.fit.reading == DEFAULT_READING


# ---------------------------------------------------------------- labelling sequence frames


def test_a_label_clicked_on_a_sequence_frame_after_playback_is_that_frames_own(app, labelling):
    """Issue 20.1: the stand-in sequence shares the demo's cell, so its live-planned frames carried
    the demo's name and a click saved a label of the demo scene, replacing that case."""
    playback = PlaybackController(app.ctx, app.planning)
    assert labelling.set_labeller("tester")
    labelling.set_enabled(True)
    demo_start = app.state.inputs.start
    assert labelling.click(7)  # a label of the static scene first
    path = app.state.labelling.path
    scene_labels = labels_api.read_labels(path).lookup()
    assert scene_labels == {("demo", demo_start + 1): 8}
    assert app.planning.select_scene("stand-in")
    playback.set_playing(True)
    assert wait_for(lambda: app.state.shown.frame_index >= 2)
    playback.set_playing(False)
    assert playback._player.wait_idle(5)
    state = app.state
    k, held = state.shown.frame_index, state.shown.view
    assert state.shown.frame.scene.name != "demo"  # a frame planned live is named as the sequence's frame
    labelling.set_truth("person-tester.json")
    assert labelling.click(33)
    saved = labels_api.read_labels(path)
    assert saved.lookup() == scene_labels  # the scene's case is untouched
    assert saved.sequence_lookup() == {("stand-in", k, held + 1): 34}
    assert app.notes[-1] == ("success", "Label saved", f"stand-in frame {k}: start {held + 1} → next 34")
    assert app.state.shown.frame_index == k  # a sequence frame is labelled where it is: no advance
    assert truth_next(app.state) == 33  # the compared file's label of this frame
    # undo removes the frame's label only
    assert labelling.undo()
    assert labels_api.read_labels(path).sequence_lookup() == {}
    assert labels_api.read_labels(path).lookup() == scene_labels


def test_a_sequence_frame_shows_no_label_of_a_scene_with_the_same_start(app, labelling):
    """The status's "label (file): next N" and the green arrow on a sequence frame come from that
    frame's labels only, never from a scene case with the same start view."""
    assert app.planning.select_scene("stand-in")
    state = app.state
    k, held = state.shown.frame_index, state.shown.view
    truth = app.dataset / "labels" / "person-other.json"
    now = labels_api.utc_now()
    labels_api.write_labels(
        truth,
        labels_api.LabelFile(
            "other",
            "person",
            None,
            now,
            (labels_api.Label("demo", held + 1, 9, "other", now),),
            (labels_api.SequenceLabel("stand-in", k + 1, held + 1, 12, "other", now),),
        ),
    )
    labelling.refresh_files()
    labelling.set_truth("person-other.json")
    assert truth_next(app.state) is None and "label (" not in status_html(app.state)
    PlaybackController(app.ctx, app.planning).show_frame(k + 1)
    view = app.state.shown.view
    assert truth_next(app.state) == (11 if view == held else None)
    assert app.planning.select_scene("small")
    app.planning.set_start(held)
    assert truth_next(app.state) == 8


def test_compare_with_lists_a_file_another_session_creates(app, shared, tmp_path):
    """Issue 20: "compare with" lists a label file as soon as any tab creates it."""
    first = LabellingController(app.ctx, app.planning)
    other_store = Store()
    other_ctx = Context(other_store, app.library)
    other = LabellingController(other_ctx, PlanningController(other_ctx))
    try:
        assert app.planning.select_scene("small")
        assert "person-writer.json" not in other.truth_options()
        assert first.set_labeller("writer")
        assert first.click(3)
        assert "person-writer.json" in other.truth_options()
        assert other_store.snapshot().labelling.files == ("person-writer.json",)
    finally:
        other_ctx.stop()
        other.stop()
        first.stop()


def test_blind_labelling_hides_every_choice(app, labelling):
    """Issue 20.2: with blind labelling on, nothing shows the planner's choice or the compared
    labels: no P curve (each peaks at a choice), no P_total colours, no tracked or policy paths,
    no agreement; draw disagreements says it is off."""
    PlaybackController(app.ctx, app.planning)
    assert app.planning.select_scene("stand-in")
    assert wait_for(lambda: len(app.state.playback.tracks) == len(app.sequence.starts))
    labelling.set_truth("(none)")
    assert paths_shown(app.state)
    data = chart_data(app.state)
    assert data is not None and np.argmax(data[1]) + 1 == app.state.shown.decision.next + 1
    assert labelling.set_labeller("tester")
    labelling.set_enabled(True)
    labelling.set_show_disagreements(True)
    state = app.state
    assert state.labelling.hides_choices
    blind_data = chart_data(state)
    assert blind_data is not None and all(not np.any(column) for column in blind_data[1:7])
    assert np.array_equal(blind_data[0], data[0])
    assert not paths_shown(state)
    assert labelling.click(3)
    labelling.set_truth("person-tester.json")
    state = app.state
    assert truth_next(state) == 3 and not paths_shown(state)
    assert "hidden" in agreement_text(replace(state, labelling=replace(state.labelling, agreement=(1, 1, 1, 1))))
    assert "off while blind" in notes_markdown(state)
    assert f"next <b>{state.shown.decision.next + 1}</b>" not in status_html(state)
    labelling.set_blind(False)
    assert paths_shown(app.state) and "off while blind" not in notes_markdown(app.state)
