"""What the app can show, shared by every browser session: the scene catalogue, loaded frames,
label files and the files Export writes.

Everything here calls `planner/` (the same functions the CLI uses) and adds only what a
long-running, multi-client server needs on top: a catalogue of what can be shown, caches of
prepared frames, one lock around the parts of the planner that are not thread-safe (the UR10's
Pinocchio data, the robot and IK caches), and path checks for the files the GUI writes.

A new data source is a planner reader plus one `Entry` in `Catalog` (``kind`` "scene": a loader
returning a `planner.cell.scene_spec.Scene`; "sequence": one returning an object with ``n_frames``,
``rate_hz``, ``keyframes``, ``starts`` and ``frame(k)``, as `planner.io.datasets.Sequence`). A
sequence read from a cache (`planner.io.mocap_benchmark.CachedSequence`: the recorded people's
benchmark) also has ``cached_frame(k)``: its counts are read from there, never from images.
"""

from __future__ import annotations

import collections
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import planner.io.datasets as datasets
import planner.learning.labels as labels
import planner.learning.weight_training as training
from dnbv_viz.render import Clouds, thin_clouds
from planner.base.checked_files import write_atomic  # noqa: F401  (re-exported for the controllers)
from planner.base.errors import InputError
from planner.cell.scene_spec import sequence_frame_name
from planner.cell.view_kinematics import robot_for
from planner.core.decision import Frame
from planner.io import dataset_paths
from planner.io.synth.workcell import look_at
from planner.perception.frame_preparation import prepare_frame
from planner.perception.live_planner import (
    LivePlanner,
    SensorFrame,
    planner_for,
    sequence_sensor_frame,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATASET_DIR = REPO_ROOT / "datasets"
EXPORTS_DIR = REPO_ROOT / "static" / "exports"
DEMO = "demo"

#: The planner is not thread-safe where it touches the UR10 (one pinocchio.Data per robot) and
#: its LRU caches; every call that may reach them goes through this lock. Numpy-only calls
#: (`next_view`, `score`) do not need it.
PLANNER_LOCK = threading.RLock()
#: Dataset loading may build missing data on first use (writes files): one loader at a time.
LOAD_LOCK = threading.Lock()

Progress = Callable[[str, float], None]

EXPORT_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
MOCAP_PREFIX = "mocap-"  # the recorded people's sequences in the scene dropdown: mocap-<sequence>


def describe_error(error: BaseException) -> str:
    """One line for a notification: InputError's own text, else the exception type and text."""
    lines = str(error).strip().splitlines()
    text = lines[0] if lines else ""
    return text if isinstance(error, InputError) else f"{type(error).__name__}: {text}"


# ---------------------------------------------------------------- prepared frames


@dataclass(frozen=True, eq=False)
class Prepared:
    """One planner frame plus what the drawing needs and the planner does not return.

    frame: `planner.core.decision.Frame`.
    camera_poses: (N, 4, 4) world ← camera per view: the UR10's camera pose at the view's IK
        configuration where reachable (planner.cell.robot.UR10.camera_pose), else the look-at pose
        (planner.io.synth.workcell.look_at) of the dome position towards the target.
    """

    frame: Frame
    camera_poses: np.ndarray


def camera_poses(frame: Frame) -> np.ndarray:
    """(N, 4, 4) world ← camera per view (read-only): the UR10's camera pose at the view's IK
    configuration where reachable, else the look-at pose of the dome position towards the target."""
    scene, kin = frame.scene, frame.kinematics
    with PLANNER_LOCK:
        robot = robot_for(scene.mount)
        poses = np.empty((frame.dome.n_views, 4, 4))
        for i, position in enumerate(frame.dome.positions_in_world):
            poses[i] = (
                robot.camera_pose(kin.joints[i]) if kin.reachable[i] else look_at(position, scene.target_in_world)
            )
    poses.setflags(write=False)
    return poses


def prepare(scene) -> Prepared:
    """planner.perception.frame_preparation.prepare_frame(scene) and the per-view camera poses."""
    with PLANNER_LOCK:
        frame = prepare_frame(scene)
    return Prepared(frame, camera_poses(frame))


class LRU:
    """A small thread-safe least-recently-used map."""

    def __init__(self, maxsize: int = 16):
        self.maxsize = maxsize
        self._items: collections.OrderedDict = collections.OrderedDict()
        self._lock = threading.Lock()

    def get(self, key):
        with self._lock:
            value = self._items.get(key)
            if value is not None:
                self._items.move_to_end(key)
            return value

    def put(self, key, value) -> None:
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self.maxsize:
                self._items.popitem(last=False)

    def values(self) -> list:
        with self._lock:
            return list(self._items.values())

    def items(self) -> list[tuple]:
        with self._lock:
            return list(self._items.items())

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


# ---------------------------------------------------------------- the scene catalogue


@dataclass(frozen=True)
class Entry:
    """One item of the scene dropdown. kind: "scene" (one frame) or "sequence"."""

    name: str
    kind: str
    load: Callable[[Progress | None], Any]


class Catalog:
    """What the scene dropdown offers: the dataset's scenes and sequences (`planner.io.datasets`),
    the recorded people's sequences whose caches are built (`planner.io.mocap_benchmark`, named
    ``mocap-<sequence>``) and the built-in demo scene.

    status: one line for the GUI when something is missing ("datasets not built ...").
    extra: more entries, name → loader(progress) returning a Scene, or name → ("sequence", loader)
        returning a sequence; for tests and benchmarks.
    mocap_benchmark: the recorded people's benchmark folder (caches in its generated/; default
        <dataset>/benchmark-mocap); mocap_dir: their recordings (default ../shared/mocap).
    """

    def __init__(
        self,
        dataset_dir: Path | None = None,
        include_demo: bool = True,
        extra: dict[str, Any] | None = None,
        mocap_benchmark: Path | None = None,
        mocap_dir: Path | None = None,
    ):
        self.dataset_dir = Path(dataset_dir) if dataset_dir is not None else None
        self.status = ""
        self.entries: list[Entry] = []
        try:
            names = list(dataset_paths.list_scenes(self.dataset_dir))
            sequences = list(dataset_paths.list_sequences(self.dataset_dir))
        except Exception as error:  # a broken dataset folder must not stop the app
            names, sequences = [], []
            self.status = f"datasets not usable: {describe_error(error)}"
        for name in names:
            self.entries.append(Entry(name, "scene", self._scene_loader(name)))
        for name in sequences:
            self.entries.append(Entry(name, "sequence", self._sequence_loader(name)))
        if not names and not self.status:
            folder = self.dataset_dir if self.dataset_dir is not None else dataset_paths.resolve_dataset_dir()
            self.status = f"datasets not built: no scene spec in {folder}"
        self.entries += self._mocap_entries(mocap_benchmark, mocap_dir)
        for name, loader in (extra or {}).items():
            kind, loader = loader if isinstance(loader, tuple) else ("scene", loader)
            self.entries.append(Entry(name, kind, loader))
        if include_demo:
            self.entries.append(Entry(DEMO, "scene", _load_demo))

    def _mocap_entries(self, folder: Path | None, mocap_dir: Path | None) -> list[Entry]:
        """The recorded people's sequences whose caches are built and current; nothing (and nothing
        said) where none is built; a stale cache or unreadable recordings said in ``status``."""
        default = dataset_paths.resolve_dataset_dir(self.dataset_dir) / "benchmark-mocap"
        root = Path(folder) if folder is not None else default
        if not any(dataset_paths.generated_dir(root).glob("*.npz")):
            return []
        from planner.io import mocap_benchmark

        try:
            statuses = mocap_benchmark.cache_status(root, mocap_dir)
        except Exception as error:  # the recordings moved: the rest of the app stays usable
            self._add_status(f"recorded people's sequences not usable: {describe_error(error)}")
            return []
        stale = [s.sequence.name for s in statuses if s.state == "stale"]
        if stale:
            self._add_status(f"recorded people's caches stale (not listed): {', '.join(stale)}")

        def loader(status):
            def load(progress=None):
                if progress:
                    progress(f"reading {status.path.name} and placing its people", 0.2)
                return mocap_benchmark.CachedSequence(status.sequence, status.path, mocap_dir)

            return load

        return [
            Entry(f"{MOCAP_PREFIX}{s.sequence.name}", "sequence", loader(s)) for s in statuses if s.state == "built"
        ]

    def _add_status(self, line: str) -> None:
        self.status = f"{self.status}; {line}" if self.status else line

    def _scene_loader(self, name: str):
        return lambda progress=None: datasets.load_dataset_scene(name, self.dataset_dir, progress=progress)

    def _sequence_loader(self, name: str):
        return lambda progress=None: datasets.load_sequence(name, self.dataset_dir, progress=progress)

    @property
    def names(self) -> list[str]:
        return [e.name for e in self.entries]

    def entry(self, name: str) -> Entry:
        for e in self.entries:
            if e.name == name:
                return e
        raise InputError(f"unknown scene {name!r} (known: {', '.join(self.names)})")

    def static_names(self) -> list[str]:
        return [e.name for e in self.entries if e.kind == "scene"]

    def case_names(self) -> list[str]:
        """The static scenes whose (scene, reachable start) cases the app counts over "all scenes"
        (labelling progress, the agreements, the fit): the dataset's — 8 × 41 = 328 cases, as
        `dnbv evaluate` counts them — never the built-in demo, unless it is the only scene."""
        names = [name for name in self.static_names() if name != DEMO]
        return names or [name for name in self.static_names() if name == DEMO]

    def load(self, name: str, progress: Progress | None = None):
        """The Scene (kind "scene") or sequence (kind "sequence") of ``name``; one at a time."""
        entry = self.entry(name)
        with LOAD_LOCK:
            return entry.load(progress)


def is_cached(sequence) -> bool:
    """Whether ``sequence`` is read from a cache (`planner.io.mocap_benchmark.CachedSequence`):
    its frames' counts are there (``cached_frame``), it has no images to read them from."""
    return callable(getattr(sequence, "cached_frame", None))


_DEMO_SCENE = None


def _load_demo(progress: Progress | None = None):
    """planner.io.synth.kinect_simulator.demo_scene(), built once per process (ray casting takes ~2 s)."""
    global _DEMO_SCENE
    if _DEMO_SCENE is None:
        from planner.io.synth.kinect_simulator import demo_scene

        if progress:
            progress("capturing the demo scene (4 simulated sensors)", 0.1)
        _DEMO_SCENE = demo_scene()
    return _DEMO_SCENE


class Library:
    """What every session shares: the catalogue, the prepared frames of static scenes, the light
    (cloudless) frames and thinned display clouds of sequences, per-scene load errors, and the
    dataset and exports folders. Thread-safe; loading runs in the caller's thread."""

    def __init__(self, catalog: Catalog, dataset_dir: Path | None = None, exports_dir: Path | None = None):
        self.catalog = catalog
        self.dataset_dir = Path(dataset_dir) if dataset_dir is not None else None
        self.exports_dir = Path(exports_dir) if exports_dir is not None else EXPORTS_DIR
        size = max(16, len(catalog.entries) + 4)
        self.scenes = LRU(size)  # name → Prepared
        self.sequences = LRU(4)  # name → sequence
        self.counts: dict[tuple[str, int], np.ndarray] = {}  # (sequence, k) → m_t, from the live planner
        self._live: dict[str, tuple[LivePlanner, np.ndarray]] = {}  # sequence → (planner, camera poses)
        self._display: dict[tuple[str, int, int], Clouds] = {}  # (sequence, k, points) → thinned clouds
        self._cached_poses: dict[str, np.ndarray] = {}  # a cached sequence (`is_cached`) → its views' camera poses
        self.scene_errors: dict[str, str] = {}
        self._lock = threading.Lock()
        self._label_listeners: list[Callable[[], None]] = []

    def on_label_files_changed(self, listener: Callable[[], None]) -> Callable[[], None]:
        """Call ``listener()`` whenever a session creates a label file; returns the unsubscribe."""
        with self._lock:
            self._label_listeners.append(listener)

        def unsubscribe() -> None:
            with self._lock:
                if listener in self._label_listeners:
                    self._label_listeners.remove(listener)

        return unsubscribe

    def label_files_changed(self) -> None:
        """Tell every session that the labels folder has another file (its "compare with" choices)."""
        with self._lock:
            listeners = list(self._label_listeners)
        for listener in listeners:
            listener()

    def static(self, name: str, progress: Progress | None = None) -> Prepared:
        """The prepared frame of static scene ``name`` (loaded and cached on first use)."""
        prepared = self.scenes.get(name)
        if prepared is not None:
            return prepared
        try:
            if progress:
                progress(f"loading {name}", 0.0)
            scene = self.catalog.load(name, progress)
            if progress:
                progress(f"voxel map, occluders and IK for {name}", 0.9)
            prepared = prepare(scene)
        except Exception as error:
            with self._lock:
                self.scene_errors[name] = describe_error(error)
            raise
        self.scenes.put(name, prepared)
        with self._lock:
            self.scene_errors.pop(name, None)
        return prepared

    def sequence(self, name: str, progress: Progress | None = None):
        sequence = self.sequences.get(name)
        if sequence is None:
            try:
                sequence = self.catalog.load(name, progress)
            except Exception as error:
                with self._lock:
                    self.scene_errors[name] = describe_error(error)
                raise
            self.sequences.put(name, sequence)
        return sequence

    def live(self, name: str, sequence) -> tuple[LivePlanner, np.ndarray]:
        """The live planner of the sequence's cell (built from its frame 0 once) and the camera
        poses of its views."""
        with self._lock:
            found = self._live.get(name)
        if found is None:
            with PLANNER_LOCK:  # a recording knows its cell; a built sequence's frame 0 is it
                planner = planner_for(getattr(sequence, "cell", None) or sequence.frame(0))
            found = (planner, camera_poses(planner.cell.frame(np.zeros(planner.cell.dome.n_views, np.int64))))
            with self._lock:
                found = self._live.setdefault(name, found)
        return found

    def raw_frame(self, sequence, k: int) -> SensorFrame:
        """Frame k as its sensors gave it (`planner.perception.live_planner.sequence_sensor_frame`)."""
        return sequence_sensor_frame(sequence, k)

    def plan_raw(self, name: str, sequence, k: int) -> tuple[Prepared, float]:
        """Frame k planned from its raw sensor data now, nothing cached (playback at sensor
        rate): (its planner frame without clouds, ms spent reading + labelling + counting). A
        sequence read from a cache has no raw data: its cached frame, and NaN ms."""
        if is_cached(sequence):
            return self.light_frame(name, sequence, k), float("nan")
        started = time.perf_counter()
        planner, poses = self.live(name, sequence)
        counts = planner.counts(self.raw_frame(sequence, k))
        with self._lock:
            self.counts[(name, int(k))] = counts
        frame = planner.cell.frame(counts, name=sequence_frame_name(name, k))
        return Prepared(frame, poses), (time.perf_counter() - started) * 1e3

    def light_frame(self, name: str, sequence, k: int) -> Prepared:
        """Frame k of the sequence without its clouds: its counts (kept, 44 numbers a frame, for
        the tracked paths) from the live planner."""
        if is_cached(sequence):  # the counts as the cache keeps them
            frame = sequence.cached_frame(int(k))
            with self._lock:
                poses = self._cached_poses.get(name)
            if poses is None:
                with self._lock:
                    poses = self._cached_poses.setdefault(name, camera_poses(frame))
            return Prepared(frame, poses)
        key = (name, int(k))
        with self._lock:
            counts = self.counts.get(key)
        if counts is None:
            return self.plan_raw(name, sequence, k)[0]
        planner, poses = self.live(name, sequence)
        return Prepared(planner.cell.frame(counts, name=sequence_frame_name(name, k)), poses)

    def display_clouds(self, name: str, sequence, k: int, max_points: int) -> Clouds:
        """Frame k's clouds thinned to ``max_points`` for drawing, made once (playback and
        recordings then read no file)."""
        if getattr(sequence, "live", False):  # a live cell: every frame new, none kept
            return thin_clouds(sequence.frame(int(k)), max_points)
        key = (name, int(k), int(max_points))
        with self._lock:
            clouds = self._display.get(key)
        if clouds is None:
            clouds = thin_clouds(sequence.frame(int(k)), max_points)
            with self._lock:
                clouds = self._display.setdefault(key, clouds)
        return clouds

    def has_light_frame(self, name: str, k: int) -> bool:
        with self._lock:
            return (name, int(k)) in self.counts or name in self._cached_poses

    def forget_sequence_frames(self, name: str) -> None:
        with self._lock:
            for key in [key for key in self.counts if key[0] == name]:
                del self.counts[key]
            for key in [key for key in self._display if key[0] == name]:
                del self._display[key]

    def loaded_static(self) -> dict[str, Prepared]:
        """Static scenes loaded so far: scene name (the frame's) → Prepared."""
        return {p.frame.scene.name: p for p in self.scenes.values()}

    def loaded_cases(self) -> dict[str, Prepared]:
        """`loaded_static` of the scenes counted over all scenes (`Catalog.case_names`)."""
        counted = set(self.catalog.case_names())
        return {p.frame.scene.name: p for name, p in self.scenes.items() if name in counted}

    def case_scene_names(self) -> set[str]:
        """The scene names (as labels name them) of `Catalog.case_names`: the loaded frames' and,
        for those not loaded yet, the catalogue's."""
        return set(self.catalog.case_names()) | set(self.loaded_cases())

    def errors(self) -> dict[str, str]:
        with self._lock:
            return dict(self.scene_errors)


# ---------------------------------------------------------------- label files


def labels_dir(dataset_dir: Path | None) -> Path:
    return (Path(dataset_dir) if dataset_dir is not None else DEFAULT_DATASET_DIR) / "labels"


def person_labels_path(labeller: str, dataset_dir: Path | None) -> Path:
    """The labeller's own file, from planner.learning.labels (which checks the name), checked to lie
    inside the dataset's labels folder. InputError on a bad name."""
    path = Path(labels.person_labels_path(labeller, dataset_dir))
    root = labels_dir(dataset_dir).resolve()
    resolved = path.resolve()
    if resolved.parent != root:
        raise InputError(f"labeller {labeller!r}: label file {path} would lie outside {root}")
    return resolved


def label_files(dataset_dir: Path | None) -> list[Path]:
    """Label files present in the dataset's labels folder (rule.json first, then person-*.json)."""
    folder = labels_dir(dataset_dir)
    if not folder.is_dir():
        return []
    files = sorted(p for p in folder.glob("*.json") if p.is_file())
    return sorted(files, key=lambda p: (p.name != "rule.json", p.name))


def read_labels(path: Path):
    """planner.learning.labels.read_labels(path), or None if the file does not exist. InputError (kept
    as is) for a corrupt file: the caller reports it and never writes over it."""
    if not Path(path).exists():
        return None
    return labels.read_labels(path)


# ---------------------------------------------------------------- training


def fit_weights(
    frames, alphas, m0: int, progress: Progress | None = None, reading: training.Reading = training.DEFAULT_READING
):
    """planner.learning.weight_training.fit_weights(frames, alphas, m0, method="exact", progress, reading)."""
    with PLANNER_LOCK:
        return training.fit_weights(
            list(frames), alphas=tuple(alphas), m0=int(m0), method="exact", progress=progress, reading=reading
        )


def prescribed_column(frame, alphas, m0: int, start0: int, theta: str = training.DEFAULT_READING.theta) -> np.ndarray:
    """P̃[:, start] of planner.learning.weight_training.prescribed_score (eq. 13, θ read as ``theta``); NaN at
    unreachable views."""
    return np.asarray(training.prescribed_score(frame, tuple(alphas), int(m0), theta))[:, start0]


# ---------------------------------------------------------------- exports


def export_path(name: str, suffix: str, exports_dir: Path | None = None) -> Path:
    """<exports>/<name><suffix> for a name of 1-64 characters [A-Za-z0-9_-]; InputError otherwise.
    The result is checked to lie directly inside the exports folder."""
    if not isinstance(name, str) or not EXPORT_NAME.fullmatch(name):
        raise InputError(f"export name {name!r}: expected 1-64 characters from A-Z a-z 0-9 _ -")
    folder = (Path(exports_dir) if exports_dir is not None else EXPORTS_DIR).resolve()
    path = (folder / f"{name}{suffix}").resolve()
    if path.parent != folder:
        raise InputError(f"export name {name!r} would write outside {folder}")
    return path
