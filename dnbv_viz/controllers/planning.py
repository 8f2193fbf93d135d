"""Planning: which scene or sequence frame is shown, the start view, w, α, m0, and the plan.

Every decision is `planner.core.decision.next_view` (eq. 15) on the shown frame, the same call the CLI
makes; in a sequence the camera holds the view tracked from the start through the frames before
(`planner.tracking.sequence_tracking.track`), and the start itself stays as the user set it.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from dnbv_viz.controllers.context import Context
from dnbv_viz.sources import Prepared, describe_error
from dnbv_viz.state import PAPER_M0, AppState, PlanInputs, Shown
from planner.base.errors import FrameNotKept, InputError
from planner.core.decision import Decision, next_view
from planner.core.objective import WEIGHT_NAMES, Weights
from planner.learning.weight_training import PAPER_ALPHAS
from planner.tracking.sequence_tracking import track


def plan(prepared: Prepared | None, view: int | None, inputs: PlanInputs) -> tuple[Decision | None, str | None]:
    """The planner's decision from ``view`` (0-based) on ``prepared``'s frame, or (None, why not)."""
    if prepared is None:
        return None, None
    if view is None:
        return None, "no reachable start view"
    weights = inputs.weights()
    if weights is None:
        return None, "the weights sum to 0: nothing to plan with"
    try:
        return next_view(prepared.frame, view, weights, inputs.m0), None
    except (InputError, ValueError) as error:
        return None, describe_error(error)


def reachable_views(prepared: Prepared | None) -> list[int]:
    return [] if prepared is None else [int(v) for v in np.flatnonzero(prepared.frame.kinematics.reachable)]


def opening_start(prepared: Prepared, inputs: PlanInputs, preferred: int | None = None) -> int | None:
    """The start a scene opens on: ``preferred`` if reachable, else the first reachable view from
    which the planner moves (so the first view shows a move), else the first reachable view."""
    reachable = reachable_views(prepared)
    if preferred is not None and preferred in reachable:
        return preferred
    for view in reachable:
        decision, _ = plan(prepared, view, inputs)
        if decision is not None and decision.next != view:
            return view
    return reachable[0] if reachable else None


def keep_sum(weights_raw, index: int, value: float) -> np.ndarray:
    """Weights with weight ``index`` set to ``value`` and the other three scaled so the four sum
    to 1 (if the others are all 0 they share the rest equally)."""
    w = np.array(weights_raw, dtype=np.float64)
    w[index] = float(np.clip(value, 0.0, 1.0))
    others = [k for k in range(4) if k != index]
    rest, total = 1.0 - w[index], w[others].sum()
    w[others] = w[others] * (rest / total) if total > 1e-12 else rest / 3.0
    return w


LIVE_OPEN_ATTEMPTS = 5  # a live cell's newest frame taken again when the view dropped it while preparing


class PlanningController:
    def __init__(self, ctx: Context):
        self.ctx = ctx
        self.store = ctx.store
        self.library = ctx.library

    # ------------------------------------------------------------------ scenes
    def select_scene(self, name: str) -> bool:
        """Show ``name`` (a scene or a sequence). On failure: a notification, the scene shown
        before stays, the other scenes stay usable."""
        started = time.perf_counter()
        try:
            entry = self.library.catalog.entry(name)
            progress = self.ctx.progress("scene")
            if entry.kind == "sequence":
                sequence = self.library.sequence(name, progress)
                k0, prepared = self.opening_frame(name, sequence)
                starts = [s - 1 for s in sequence.starts]
                preferred = next((s for s in starts if s in reachable_views(prepared)), None)
            else:
                sequence, prepared, preferred = None, self.library.static(name, progress), None
        except Exception as error:
            self.ctx.set_progress("scene", "", None)
            self.ctx.refresh_errors()
            self.ctx.notify(f"Scene {name} could not be loaded", describe_error(error), "error")
            return False
        self.ctx.set_progress("scene", "", None)
        self.ctx.refresh_errors()
        with self.store as state:
            inputs = state.inputs
            start = opening_start(prepared, inputs, preferred if sequence is not None else None)
            self.store.update(
                new_scene=True,
                inputs=replace(inputs, scene=name, start=start),
                shown=Shown(prepared=prepared, sequence=sequence, frame_index=k0 if sequence is not None else 0),
                playback=replace(
                    state.playback,
                    playing=False,
                    path=(),
                    tracks={},
                    paths_note="",
                    policy_runs={},
                    policy_key=(),
                    policy_note="",
                ),
                selection=replace(state.selection, view=None, preview=None, preview_view=None, preview_frame=None),
            )
            self.replan()
            self.store.edit("shown", switch_ms=(time.perf_counter() - started) * 1e3)
        return True

    def opening_frame(self, name: str, sequence) -> tuple[int, Prepared]:
        """The frame a sequence opens on and its prepared frame: the first; for a live cell its
        newest decided, taken again when the view dropped it while it was being prepared (a
        loaded machine can take longer than the `KEEP` frames the view holds)."""
        attempts = LIVE_OPEN_ATTEMPTS if is_live(sequence) else 1
        for attempt in range(attempts):
            k0 = live_edge(sequence) if is_live(sequence) else 0
            try:
                prepared = self.library.light_frame(name, sequence, k0)
                scene0 = sequence.frame(k0)
            except FrameNotKept:
                if attempt == attempts - 1:
                    raise
                continue
            return k0, Prepared(replace(prepared.frame, scene=scene0), prepared.camera_poses)
        raise AssertionError("unreachable: the last attempt raises")

    def step_scene(self, step: int) -> None:
        names = self.library.catalog.names
        current = self.store.snapshot().inputs.scene
        i = names.index(current) if current in names else 0
        self.select_scene(names[(i + step) % len(names)])

    def show_frame(self, k: int, prepared: Prepared) -> None:
        """Frame ``k`` of the shown sequence (``prepared``: its frame, light or with clouds)."""
        with self.store:
            self.store.edit("shown", prepared=prepared, frame_index=int(k))
            self.replan()

    # ------------------------------------------------------------------ start view and plan
    def set_start(self, view0: int) -> bool:
        with self.store as state:
            frame = state.shown.frame
            if frame is None:
                return False
            n = frame.dome.n_views
            if not 0 <= view0 < n or not frame.kinematics.reachable[view0]:
                reason = "no such view" if not 0 <= view0 < n else f"unreachable ({frame.kinematics.reasons[view0]})"
                self.ctx.notify("Start view", f"view {view0 + 1} cannot be a start: {reason}", "warning")
                return False
            self.store.update(inputs=replace(state.inputs, start=int(view0)), playback=replace(state.playback, path=()))
            self.replan()
            return True

    def step_start(self, step: int) -> None:
        with self.store as state:
            reachable = reachable_views(state.shown.prepared)
            if reachable:
                start = state.inputs.start
                i = reachable.index(start) if start in reachable else 0
                self.set_start(reachable[(i + step) % len(reachable)])

    def go_to_planned(self) -> None:
        """Execute the planned move: the next view becomes the start."""
        decision = self.store.snapshot().shown.decision
        if decision is not None:
            self.set_start(int(decision.next))

    def replan(self) -> None:
        """The decision for the shown frame from the view the camera holds there."""
        with self.store as state:
            started = time.perf_counter()
            view = self.held_view(state)
            decision, error = plan(state.shown.prepared, view, state.inputs)
            chosen = live_choice(state.shown.sequence, state.shown.frame_index)
            if decision is not None and chosen is not None:  # a live cell: the view the node chose
                decision = replace(decision, next=chosen)
            self.store.update(
                shown=replace(
                    state.shown,
                    view=view,
                    decision=decision,
                    plan_error=error,
                    replan_ms=(time.perf_counter() - started) * 1e3,
                )
            )

    def held_view(self, state: AppState) -> int | None:
        """The view the camera holds in the shown frame: the start in a scene; in a sequence, the
        view reached at frame k by tracking from the start (cached as ``playback.path``)."""
        shown, start = state.shown, state.inputs.start
        if shown.sequence is None or start is None:
            return start
        k = shown.frame_index
        if is_live(shown.sequence):  # a live cell: the view the node holds (its decision), else the start
            decision = shown.sequence.decision(k)
            return start if decision is None else (decision["held"] or decision["view"]) - 1
        path = state.playback.path
        if len(path) <= k:
            path = self.tracked_path(state, k)
            self.store.edit("playback", path=path)
        return path[k]

    def tracked_path(self, state: AppState, k: int) -> tuple[int, ...]:
        """Views held at frames 0..k (at least) from the start, extending ``playback.path``."""
        start = state.inputs.start
        if start is None:
            raise InputError("tracking needs a start view")
        path = state.playback.path or (start,)
        weights, name, sequence = state.inputs.weights(), state.inputs.scene, state.shown.sequence
        if weights is None or name is None:
            return path + (path[-1],) * (k + 1 - len(path))
        done = len(path) - 1
        frames = [self.library.light_frame(name, sequence, j).frame for j in range(done, k)]
        try:
            extension = track(frames, path[-1], weights, state.inputs.m0).path[1:] if frames else []
        except InputError:
            extension = [path[-1]] * len(frames)  # a held view became unreachable: hold it
        return path + tuple(int(v) for v in extension)

    # ------------------------------------------------------------------ weights, α, m0
    def set_weight(self, name: str, value: float, keep_total: bool) -> None:
        """One slider moved; keep_total: rescale the other three so the four sum to 1."""
        with self.store as state:
            i = WEIGHT_NAMES.index(name)
            w = np.array(state.inputs.weights_raw, dtype=np.float64)
            if keep_total:
                w = keep_sum(w, i, value)
            else:
                w[i] = float(np.clip(value, 0.0, 1.0))
            self.set_weights(w)

    def set_weights(self, weights_raw) -> None:
        w = tuple(float(v) for v in np.asarray(weights_raw, dtype=np.float64))
        if len(w) != 4 or not all(np.isfinite(w)) or min(w) < 0:
            raise InputError(f"weights {w}: expected four finite numbers ≥ 0 (nocc, vis, dist, jt)")
        with self.store as state:
            self.store.update(inputs=replace(state.inputs, weights_raw=w), playback=replace(state.playback, path=()))
            self.replan()

    def normalise_weights(self) -> None:
        weights = self.store.snapshot().inputs.weights()
        if weights is not None:
            self.set_weights(weights.as_array())

    def set_m0(self, m0: int) -> None:
        if isinstance(m0, bool) or int(m0) != m0 or not 1 <= int(m0) <= 10_000:
            raise InputError(f"m0 {m0!r}: expected an integer in 1..10000")
        with self.store as state:
            self.store.update(inputs=replace(state.inputs, m0=int(m0)), playback=replace(state.playback, path=()))
            self.replan()

    def set_alphas(self, alphas) -> None:
        values = tuple(float(a) for a in alphas)
        if len(values) != 3 or not all(np.isfinite(values)) or min(values) < 0:
            raise InputError(f"α {values}: expected three finite numbers ≥ 0 (α_s, α_d, α_θ)")
        self.store.edit("inputs", alphas=values)

    def reset_to_paper(self) -> None:
        with self.store as state:
            self.store.update(
                inputs=replace(state.inputs, alphas=PAPER_ALPHAS, m0=PAPER_M0),
                fit=replace(state.fit, result=None, text="", applied=False),
            )
            self.set_weights(Weights.paper().as_array())


def is_live(sequence) -> bool:
    """Whether ``sequence`` is a live cell (`planner.io.ros.live_view.LiveView`): it grows, keeps
    only its last frames, and its held views are the node's."""
    return bool(getattr(sequence, "live", False))


def live_choice(sequence, k: int) -> int | None:
    """The view (0-based) a live cell's node holds or heads to at frame k (its decision's
    ``view``), None for another sequence or a frame it has not decided (yet)."""
    decision = sequence.decision(k) if is_live(sequence) else None
    return None if decision is None else int(decision["view"]) - 1


def live_edge(sequence) -> int:
    """The frame a live cell shows: its newest the node has decided (so the view held and chosen
    are the node's), else its newest."""
    decided = sequence.newest_decided()
    return max(int(sequence.n_frames) - 1, 0) if decided is None else decided
