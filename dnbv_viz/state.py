"""What one browser session of the app shows, as frozen snapshots, and the one lock around them.

`AppState` is a tree of frozen dataclasses, one per topic (`TOPICS`): the planner inputs the GUI
edits, what is shown (the frame and the planner's decision), playback, labelling, selection,
display options, the weight fit and the status lines. Controllers replace whole sub-states
with `Store.update`; panels and layers subscribe to topics and redraw from a `snapshot()`.

* **One lock.** `Store.lock` (re-entrant) guards every read-modify-write of the state. Nothing
  slow runs under it: slow work takes a snapshot, runs without the lock, and stores its result
  with `Store.update_if_current`.
* **Topics.** An update names what it replaced; a sub-state counts as changed when it is a new
  object (`is not`), so arrays inside need no value comparison. Subscribers run after the
  outermost lock is released, in the updating thread, one at a time per store
  (`Store.render_lock`), each with the topics changed since it last ran.
* **Generations.** `AppState.generation` grows by one whenever another scene (or sequence) is
  shown; a result computed for an older generation is dropped (no identity tricks).

View indices are 0-based everywhere in the state, 1-based in every text a person reads.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from planner.core.decision import Frame
from planner.core.objective import PAPER_M0, Weights
from planner.learning.labels import Case
from planner.learning.weight_training import DEFAULT_READING, PAPER_ALPHAS, Reading

TOPICS = ("inputs", "shown", "playback", "labelling", "selection", "display", "fit", "status")
EMPTY: Mapping = MappingProxyType({})


@dataclass(frozen=True)
class PlanInputs:
    """What the planner is asked (sec. 5, eq. 15): the shown catalogue entry, the start view s_t
    (0-based; in a sequence, the view held at frame 0), the sliders' raw weights (the planner
    gets them divided by their sum), the α of the prescribed score (eq. 13) and m0 (eq. 7)."""

    scene: str | None = None
    start: int | None = None
    weights_raw: tuple[float, float, float, float] = tuple(float(v) for v in Weights.paper().as_array())  # type: ignore[assignment]  # nocc, vis, dist, jt
    alphas: tuple[float, float, float] = PAPER_ALPHAS
    m0: int = PAPER_M0

    def weights(self) -> Weights | None:
        """The weights the planner gets: the sliders divided by their sum (eq. 15's argmax does
        not change when every weight is scaled by the same factor); None if they sum to 0."""
        w = np.asarray(self.weights_raw, dtype=np.float64)
        total = float(w.sum())
        if not np.all(np.isfinite(w)) or np.any(w < 0) or total <= 0:
            return None
        return Weights.from_array(w / total)


@dataclass(frozen=True, eq=False)
class Shown:
    """The frame on screen and the planner's answer for it.

    prepared: `dnbv_viz.sources.Prepared` (a planner Frame plus camera poses), or None while
        loading. sequence: the sequence shown (its frame ``frame_index``), or None for a scene.
    view: the view the camera holds in this frame (the start in a scene; the tracked view in a
        sequence). decision: `planner.core.decision.Decision` from ``view``, or None (``plan_error``).
    display_clouds: the frame's clouds already thinned for drawing (playback), or None: drawn
        from ``prepared``'s scene.
    """

    prepared: Any = None
    sequence: Any = None
    frame_index: int = 0
    display_clouds: Mapping | None = None
    view: int | None = None
    decision: Any = None
    plan_error: str | None = None
    replan_ms: float = float("nan")
    switch_ms: float = float("nan")
    label_ms: float = float("nan")  # playback: reading + labelling + counting this frame from raw data

    @property
    def frame(self) -> Frame | None:
        return None if self.prepared is None else self.prepared.frame


@dataclass(frozen=True, eq=False)
class Playback:
    """The sequence's playback, at rate × ``speed`` on the wall clock (frames due while one is
    planned are skipped; ``skipped`` counts them). path: the views held at frames 0, 1, … when
    tracking from the sequence's start at the current w and m0 (grows while playing); tracks: start (0-based) →
    `planner.tracking.sequence_tracking.Track` from each of the sequence's starts (the paths drawn).
    policy: the tracking policy whose camera path is drawn (`planner.tracking.policies.POLICIES`);
    policy_runs: policy → `planner.tracking.policies.Run` from the input start, the arm in real time
    (the timelines), for ``policy_key`` (start, w, m0); policy_note: why there are none."""

    playing: bool = False
    speed: float = 1.0
    fps: float = float("nan")  # frames drawn per second while playing
    skipped: int = 0  # frames skipped since play began: planning fell behind the clock
    path: tuple[int, ...] = ()
    tracks: Mapping[int, Any] = field(default_factory=lambda: EMPTY)
    paths_note: str = ""
    show_paths: bool = True
    policy: str = "predictive"
    policy_runs: Mapping[str, Any] = field(default_factory=lambda: EMPTY)
    policy_key: tuple = ()
    policy_note: str = ""


@dataclass(frozen=True, eq=False)
class Labelling:
    """The labeller's file and what the supervisor sees.

    blind: while labelling (``hides_choices``), hide everything that reveals the planner's choice
    or the compared file's labels — the red arrow, the planned frustum, the status's next view,
    the chart's P curves and P_total colours, the tracked and policy paths and their timelines,
    the green arrow, the disagreements — so neither biases the supervisor.
    undo: (file, the `planner.learning.labels.Case`, the next1 it replaced or None), newest last.
    files: the label files of the dataset's labels folder (names), refreshed when any session
    creates one (the "compare with" choices).
    agreement: planner vs ``truth`` — (agree here, compared here, agree, compared) or None.
    between: this labeller's file vs ``truth`` (`planner.learning.evaluation.LabelAgreement`) or None.
    """

    labeller: str = ""
    path: Path | None = None
    file: Any = None
    error: str | None = None
    enabled: bool = False
    blind: bool = True
    truth_path: Path | None = None
    truth: Any = None
    truth_error: str | None = None
    undo: tuple[tuple[Path, Case, int | None], ...] = ()
    agreement: tuple[int, int, int, int] | None = None
    agreement_error: str | None = None
    between: Any = None
    show_disagreements: bool = False
    files: tuple[str, ...] = ()

    @property
    def hides_choices(self) -> bool:
        """Blind labelling is on: nothing that reveals the planner's or the compared file's choice is shown."""
        return self.enabled and self.blind


@dataclass(frozen=True, eq=False)
class Selection:
    """The inspected facet (0-based or None), its camera preview, and the voxel layers
    (voxels: kind → (K, 3) centres, world, as computed for ``voxel_mode`` and ``show_occluders``).
    preview: (H, W, 3) uint8 from view ``preview_view`` in frame ``preview_frame`` (the shown
    frame's index; 0 in a scene), or None when that frame has no cloud to render."""

    view: int | None = None
    preview: np.ndarray | None = None
    preview_view: int | None = None
    preview_frame: int | None = None
    voxel_mode: str = "off"
    show_occluders: bool = False
    voxels: Mapping[str, np.ndarray] = field(default_factory=lambda: EMPTY)


@dataclass(frozen=True)
class Display:
    """Drawing options that change no plan."""

    colour_mode: str = "state"
    animate: bool = True
    point_size: float = 0.006
    max_points: int = 200_000
    hidden_sensors: frozenset[str] = frozenset()
    show_labels: bool = True
    show_robot: bool = True
    robot_meshes: str = "light"


@dataclass(frozen=True, eq=False)
class Fit:
    """ "Fit w from α": the result waits as a preview until applied. reading: how eqs. 13-14 are
    read by the fit (`planner.learning.weight_training.Reading`, the default affine/current; the result carries
    the reading it was fitted with)."""

    running: bool = False
    result: Any = None
    text: str = ""
    applied: bool = False
    reading: Reading = DEFAULT_READING


@dataclass(frozen=True)
class Status:
    """Status lines: the catalogue's state, per-scene load errors, progress per folder
    (folder → (message, fraction in [0, 1])), the last export."""

    catalog: str = ""
    scene_errors: Mapping[str, str] = field(default_factory=lambda: EMPTY)
    progress: Mapping[str, tuple[str, float]] = field(default_factory=lambda: EMPTY)
    export: str = ""


@dataclass(frozen=True)
class AppState:
    inputs: PlanInputs = field(default_factory=lambda: PlanInputs())
    shown: Shown = field(default_factory=Shown)
    playback: Playback = field(default_factory=Playback)
    labelling: Labelling = field(default_factory=Labelling)
    selection: Selection = field(default_factory=Selection)
    display: Display = field(default_factory=Display)
    fit: Fit = field(default_factory=Fit)
    status: Status = field(default_factory=Status)
    generation: int = 0


Subscriber = Callable[[AppState, frozenset[str]], None]


class Store:
    """The state of one session: `snapshot`, `update`, `subscribe`.

    A subscriber is called as ``callback(state, changed)`` with the snapshot after the update and
    the topics (of those it subscribed to) that changed since its last call. Callbacks never run
    under `lock`, so a callback may call controllers, which update the store again.
    """

    def __init__(self, initial: AppState | None = None):
        self.lock = threading.RLock()
        self.render_lock = threading.RLock()
        self._state = initial if initial is not None else AppState()
        self._subscribers: list[tuple[frozenset[str], Subscriber]] = []
        self._pending: set[str] = set()
        self._depth = 0
        self._local = threading.local()

    # -- reading -------------------------------------------------------------------------
    def snapshot(self) -> AppState:
        return self._state

    def __enter__(self) -> AppState:
        """``with store as state:`` holds the lock for a read-modify-write; the subscribers of
        everything updated inside run once, when the outermost block exits."""
        self.lock.acquire()
        self._depth += 1
        return self._state

    def __exit__(self, *exc) -> None:
        self._depth -= 1
        release_and_publish = self._depth == 0
        pending = frozenset(self._pending) if release_and_publish else frozenset()
        if release_and_publish:
            self._pending.clear()
        self.lock.release()
        if pending:
            self._publish(pending)

    # -- writing -------------------------------------------------------------------------
    def update(self, new_scene: bool = False, **changes: Any) -> frozenset[str]:
        """Replace the named sub-states (``update(inputs=..., shown=...)``); ``new_scene`` starts a
        new generation. Returns the topics that changed."""
        unknown = set(changes) - set(TOPICS)
        if unknown:
            raise TypeError(f"unknown state topics {sorted(unknown)}; expected some of {TOPICS}")
        with self as state:
            changed = {name for name, value in changes.items() if value is not getattr(state, name)}
            if changed or new_scene:
                values = {name: changes[name] for name in changed}
                if new_scene:
                    values["generation"] = state.generation + 1
                self._state = dataclasses.replace(state, **values)
                self._pending |= changed
            return frozenset(changed)

    def update_if_current(self, generation: int, **changes: Any) -> bool:
        """`update` only if ``generation`` is still the shown one (a slow result for a scene
        switched away from is dropped). Returns whether it was applied."""
        with self as state:
            if state.generation != generation:
                return False
            self.update(**changes)
            return True

    def edit(self, topic: str, **fields: Any) -> frozenset[str]:
        """Replace some fields of one sub-state: ``edit("display", animate=False)``."""
        with self as state:
            return self.update(**{topic: dataclasses.replace(getattr(state, topic), **fields)})

    # -- subscribing ---------------------------------------------------------------------
    def subscribe(self, topics: Iterable[str], callback: Subscriber) -> None:
        wanted = frozenset(topics)
        unknown = wanted - set(TOPICS)
        if unknown:
            raise TypeError(f"unknown state topics {sorted(unknown)}; expected some of {TOPICS}")
        self._subscribers.append((wanted, callback))

    def publish_all(self) -> None:
        """Run every subscriber once with all its topics (a first render)."""
        self._publish(frozenset(TOPICS))

    def _publish(self, changed: frozenset[str]) -> None:
        with self.render_lock:
            for topics, callback in list(self._subscribers):
                hit = topics & changed
                if hit:
                    # the newest state: an earlier callback may have updated the store (and published
                    # it already); handing the later ones the older snapshot would leave them stale
                    callback(self._state, hit)
