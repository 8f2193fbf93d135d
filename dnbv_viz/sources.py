"""Thin adapters between the app and `planner/`: scenes, sequences, label files, training.

Everything here calls `planner/` (the same functions the CLI uses) and only adds what a
long-running, multi-client server needs on top: a catalogue of what can be shown, a frame
cache, one lock around the parts of the planner that are not thread-safe (the UR10's
Pinocchio data, the robot and IK caches), and path checks for the files the GUI writes.

The dataset, label and training modules (`planner.datasets`, `planner.labels`,
`planner.training`) are imported inside functions: until they exist the app offers the
built-in demo scene and says "datasets not built" / "labels module not available".
"""

from __future__ import annotations

import collections
import re
import threading
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from planner.errors import InputError

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATASET_DIR = REPO_ROOT / "datasets"
EXPORTS_DIR = REPO_ROOT / "static" / "exports"
DEMO = "demo"
DYNAMIC = "dynamic"

#: The planner is not thread-safe where it touches the UR10 (one pinocchio.Data per robot) and
#: its LRU caches; every call that may reach them goes through this lock. Numpy-only calls
#: (`next_view`, `score`) do not need it.
PLANNER_LOCK = threading.RLock()
#: Dataset loading may build missing data on first use (writes files): one loader at a time.
LOAD_LOCK = threading.Lock()

Progress = Callable[[str, float], None]

EXPORT_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


def datasets_module():
    """planner.datasets, or None while it does not exist yet."""
    try:
        import planner.datasets as datasets
    except ImportError:
        return None
    return datasets


def labels_module():
    try:
        import planner.labels as labels
    except ImportError:
        return None
    return labels


def sequence_tracking_module():
    """planner.sequence_tracking (the planner run through a sequence), or None."""
    try:
        import planner.sequence_tracking as sequence_tracking
    except ImportError:
        return None
    return sequence_tracking


def training_module():
    try:
        import planner.training as training
    except ImportError:
        return None
    return training


# ---------------------------------------------------------------- prepared frames


@dataclass(frozen=True)
class Prepared:
    """One planner frame plus what the drawing needs and the planner does not return.

    frame: `planner.tracking.Frame`.
    camera_poses: (N, 4, 4) world ← camera per view: the UR10's camera pose at the view's IK
        configuration where reachable (planner.robot.UR10.camera_pose), else the look-at pose
        (planner.synth.look_at) of the dome position towards the target.
    """

    frame: object
    camera_poses: np.ndarray


def prepare(scene) -> Prepared:
    """planner.tracking.prepare_frame(scene) and the per-view camera poses."""
    from planner.robot import robot_for
    from planner.synth import look_at
    from planner.tracking import prepare_frame

    with PLANNER_LOCK:
        frame = prepare_frame(scene)
        robot = robot_for(scene.mount)
        kin = frame.kinematics
        poses = np.empty((frame.dome.n_views, 4, 4))
        for i, position in enumerate(frame.dome.positions_in_world):
            if kin.reachable[i]:
                poses[i] = robot.camera_pose(kin.joints[i])
            else:
                poses[i] = look_at(position, scene.target_in_world)
    poses.setflags(write=False)
    return Prepared(frame, poses)


def without_clouds(prepared: Prepared) -> Prepared:
    """The same frame without its point clouds (occluder counts kept): for long sequences,
    where only the counts are needed to replan and the clouds would fill the memory."""
    frame = prepared.frame
    light = replace(frame, scene=replace(frame.scene, clouds=()), labels=None)
    return Prepared(light, prepared.camera_poses)


class FrameCache:
    """A small thread-safe LRU of Prepared frames, keyed by (catalogue name, frame index)."""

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

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


# ---------------------------------------------------------------- the scene catalogue


@dataclass
class Entry:
    """One item of the scene dropdown. kind: "scene" (one frame) or "sequence"."""

    name: str
    kind: str
    load: Callable[[Progress | None], object]


class Catalog:
    """What the scene dropdown offers: the dataset's scenes and its dynamic sequence (through
    `planner.datasets` once it exists) and the built-in demo scene.

    status: one line for the GUI when something is missing ("datasets not built ...").
    extra: more entries, name → loader(progress) returning a Scene, or name → ("sequence", loader)
        returning a Sequence (n_frames, rate_hz, keyframes, starts, frame(k)); for tests and benchmarks.
    """

    def __init__(self, dataset_dir: Path | None = None, include_demo: bool = True,
                 extra: dict[str, Callable[[Progress | None], object]] | None = None):
        self.dataset_dir = Path(dataset_dir) if dataset_dir is not None else None
        self.status = ""
        self.entries: list[Entry] = []
        datasets = datasets_module()
        if datasets is None:
            self.status = "datasets not built (planner.datasets is not available yet): showing the built-in demo scene"
        else:
            try:
                names = list(datasets.list_scenes(self.dataset_dir))
                sequences = list(datasets.list_sequences(self.dataset_dir)) if hasattr(datasets, "list_sequences") else (
                    [DYNAMIC] if names else [])
            except Exception as error:  # a broken dataset folder must not stop the app
                names, sequences = [], []
                self.status = f"datasets not usable: {_one_line(error)}"
            for name in names:
                self.entries.append(Entry(name, "scene", self._dataset_loader(name)))
            for name in sequences:
                self.entries.append(Entry(name, "sequence", self._sequence_loader(name)))
            if not names and not self.status:
                folder = self.dataset_dir if self.dataset_dir is not None else getattr(datasets, "DEFAULT_DATASET_DIR", "")
                self.status = f"datasets not built: no scene spec in {folder}"
        for name, loader in (extra or {}).items():
            kind, loader = loader if isinstance(loader, tuple) else ("scene", loader)
            self.entries.append(Entry(name, kind, loader))
        if include_demo:
            self.entries.append(Entry(DEMO, "scene", _load_demo))

    def _dataset_loader(self, name: str):
        def load(progress: Progress | None = None):
            datasets = datasets_module()
            return datasets.load_dataset_scene(name, self.dataset_dir, progress=progress)

        return load

    def _sequence_loader(self, name: str):
        def load(progress: Progress | None = None):
            datasets = datasets_module()
            return datasets.load_sequence(name, self.dataset_dir, progress=progress)

        return load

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

    def load(self, name: str, progress: Progress | None = None):
        """The Scene (kind "scene") or Sequence (kind "sequence") of ``name``; one at a time."""
        entry = self.entry(name)
        with LOAD_LOCK:
            return entry.load(progress)


_DEMO_SCENE = None


def _load_demo(progress: Progress | None = None):
    """planner.synth.demo_scene(), built once per process (ray casting takes ~2 s)."""
    global _DEMO_SCENE
    if _DEMO_SCENE is None:
        from planner.synth import demo_scene

        if progress:
            progress("capturing the demo scene (4 simulated sensors)", 0.1)
        _DEMO_SCENE = demo_scene()
    return _DEMO_SCENE


def _one_line(error: BaseException) -> str:
    """One line for a notification: InputError's own text, else the exception type and text."""
    lines = str(error).strip().splitlines()
    text = lines[0] if lines else ""
    return text if isinstance(error, InputError) else f"{type(error).__name__}: {text}"


describe_error = _one_line


# ---------------------------------------------------------------- label files


def labels_dir(dataset_dir: Path | None) -> Path:
    return (Path(dataset_dir) if dataset_dir is not None else DEFAULT_DATASET_DIR) / "labels"


def person_labels_path(labeller: str, dataset_dir: Path | None) -> Path:
    """The labeller's own file, from planner.labels (which sanitises the name), checked to lie
    inside the dataset's labels folder. InputError on a bad name or a missing module."""
    labels = labels_module()
    if labels is None:
        raise InputError("labelling needs planner.labels, which is not available yet")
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
    """planner.labels.read_labels(path), or None if the file does not exist. InputError (kept
    as is) for a corrupt file: the caller reports it and never writes over it."""
    labels = labels_module()
    if labels is None:
        raise InputError("reading labels needs planner.labels, which is not available yet")
    if not Path(path).exists():
        return None
    return labels.read_labels(path)


def add_label(path: Path, scene: str, start1: int, next1: int, labeller: str):
    """planner.labels.add_label (locked read-modify-write, atomic replace)."""
    labels = labels_module()
    if labels is None:
        raise InputError("labelling needs planner.labels, which is not available yet")
    return labels.add_label(path, scene, int(start1), int(next1), labeller)


def remove_label(path: Path, scene: str, start1: int):
    labels = labels_module()
    if labels is None:
        raise InputError("labelling needs planner.labels, which is not available yet")
    return labels.remove_label(path, scene, int(start1))


# ---------------------------------------------------------------- training


def fit_weights(frames, alphas, m0: int, progress=None):
    """planner.training.fit_weights(frames, alphas, m0, method="exact", progress)."""
    training = training_module()
    if training is None:
        raise InputError("fitting needs planner.training, which is not available yet")
    with PLANNER_LOCK:
        return training.fit_weights(list(frames), alphas=tuple(alphas), m0=int(m0), method="exact", progress=progress)


def prescribed_column(frame, alphas, m0: int, start0: int) -> np.ndarray | None:
    """P̃[:, start] of planner.training.prescribed_score (eq. 13), or None without the module."""
    training = training_module()
    if training is None:
        return None
    return np.asarray(training.prescribed_score(frame, tuple(alphas), int(m0)))[:, start0]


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


def write_atomic(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same folder, then os.replace: never a torn file."""
    import os
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
