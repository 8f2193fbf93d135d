"""The shipped datasets: eight workcell scenes and the dynamic sequence (paper sec. 7.1, 7.4).

Layout of a dataset folder (default ``<repo>/datasets``):

    specs/scene1.toml … scene8.toml   simulator specs (``dnbv-synth/1``, planner/synth.py), committed
    specs/dynamic.toml                the dynamic sequence (``dnbv-synth-sequence/1``), committed
    labels/rule.json                  the rule supervisor's labels (planner/labels.py), committed
    generated/<scene>/                built data (git-ignored): scene.json (``dnbv-scene/1``, the same
                                      spec real captures use) + cloud_<sensor>.ply (float32, world
                                      frame, tied to its sensor) + depth_<sensor>.png (uint16 mm,
                                      0 = no return) + build.json (provenance, observed occlusion)
    generated/dynamic/                sequence.json (``dnbv-sequence/1``) + frame_0000/ … (each a
                                      scene folder as above) + build.json

Generated data is rebuilt when missing or stale: its build.json records the spec's sha256 and the
simulator's code id (`planner.synth.generator_id`). Builds hold an exclusive ``fcntl.flock`` on
``generated/.lock`` (readers a shared one), write into a temporary folder and swap it in with
renames, so a failed or interrupted build leaves the earlier data intact and two processes never
build the same thing at once. Many frames are built by two worker processes.

A sequence folder of your own captures: ``frame_0000/``, ``frame_0001/``, … (each holding a
``scene.json`` or ``scene.toml``), or ``frame_0000.json`` … files, numbered without gaps;
optionally a ``sequence.json`` naming the frames, the rate, keyframes and start views
(`load_sequence_dir`).

Start views of the dynamic experiment (sec. 7.4): the paper starts from its views 11 (free at
keyframe a), 3 (occluded at a) and 22 (free at a). Its numbering is its own spiral, so the
mapping keeps the role: for each paper start p with role r, our view p if it is reachable and has
role r at keyframe a, else the reachable view with role r nearest to our view p (geodesic angle;
ties: the higher view, then the lower index), never the same view twice (`map_paper_starts`).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import re
import shutil
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from planner.errors import InputError
from planner.files import (
    WriteError,
    ply_bytes,
    quiet_open3d,
    remove_stale,
    write_atomic,
    write_failed,
    write_json,
    write_with,
)
from planner.scene import DomeSettings, Scene, check_sizes, load_scene, read_spec_file, scene_to_spec
from planner.validate import parse_json

REPO_DIR = Path(__file__).resolve().parents[1]
DEFAULT_DATASET_DIR: Path = REPO_DIR / "datasets"
SCENE_NAMES: tuple[str, ...] = tuple(f"scene{i}" for i in range(1, 9))
SEQUENCE_NAMES: tuple[str, ...] = ("dynamic",)
SEQUENCE_SCHEMA = "dnbv-sequence/1"
BUILD_SCHEMA = "dnbv-build/1"
M0 = 3  # the paper's occlusion threshold (sec. 7.1)
SPEC_SUFFIXES = (".toml", ".json")
FRAME_CACHE_SIZE = 16

Progress = Callable[[str, float], None]


# ---------------------------------------------------------------- paths and status


def resolve_dataset_dir(dataset_dir=None) -> Path:
    """``dataset_dir`` as a Path, or DEFAULT_DATASET_DIR."""
    return DEFAULT_DATASET_DIR if dataset_dir is None else Path(dataset_dir)


_dataset_dir = resolve_dataset_dir


def generated_dir(dataset_dir=None) -> Path:
    return _dataset_dir(dataset_dir) / "generated"


def _spec_files(dataset_dir=None) -> dict[str, Path]:
    specs = _dataset_dir(dataset_dir) / "specs"
    found: dict[str, Path] = {}
    if specs.is_dir():
        for path in sorted(specs.iterdir()):
            if path.suffix.lower() in SPEC_SUFFIXES and path.is_file() and path.stem not in found:
                found[path.stem] = path
    return found


def _natural_key(name: str):
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def _spec_schema(path: Path) -> str | None:
    try:
        spec = read_spec_file(path)
    except InputError:
        return None
    return spec.get("schema") if isinstance(spec, dict) else None


def list_scenes(dataset_dir: Path | None = None) -> list[str]:
    """Names of the scene specs in ``<dataset_dir>/specs`` (natural order: scene2 before scene10).
    A spec that does not parse is listed too (loading it reports the error)."""
    from planner.synth import SEQUENCE_SPEC_SCHEMA

    names = [name for name, path in _spec_files(dataset_dir).items() if _spec_schema(path) != SEQUENCE_SPEC_SCHEMA]
    return sorted(names, key=_natural_key)


def list_sequences(dataset_dir: Path | None = None) -> list[str]:
    from planner.synth import SEQUENCE_SPEC_SCHEMA

    names = [name for name, path in _spec_files(dataset_dir).items() if _spec_schema(path) == SEQUENCE_SPEC_SCHEMA]
    return sorted(names, key=_natural_key)


def spec_path(name: str, dataset_dir=None) -> Path:
    """The spec file of a scene or sequence name; InputError listing the known names."""
    files = _spec_files(dataset_dir)
    if not isinstance(name, str) or name not in files:
        known = ", ".join(sorted(files, key=_natural_key)) or "none"
        raise InputError(f"unknown dataset '{name}' (known in {_dataset_dir(dataset_dir) / 'specs'}: {known})")
    return files[name]


def read_manifest(directory: Path) -> dict | None:
    path = Path(directory) / "build.json"
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return None
    return manifest if isinstance(manifest, dict) and manifest.get("schema") == BUILD_SCHEMA else None


def status(name: str, dataset_dir=None) -> str:
    """'built', 'stale' (spec or simulator changed since) or 'missing'."""
    from planner.synth import generator_id, spec_digest

    path = spec_path(name, dataset_dir)
    directory = generated_dir(dataset_dir) / name
    manifest = read_manifest(directory)
    main_file = "sequence.json" if manifest and manifest.get("kind") == "sequence" else "scene.json"
    if manifest is None or not (directory / main_file).is_file():
        return "missing"
    if manifest.get("spec_sha256") != spec_digest(path) or manifest.get("generator") != generator_id():
        return "stale"
    return "built"


@contextlib.contextmanager
def _locked(dataset_dir, exclusive: bool):
    directory = generated_dir(dataset_dir)
    directory.mkdir(parents=True, exist_ok=True)
    with open(directory / ".lock", "a+") as handle:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


# ---------------------------------------------------------------- occlusion helpers


def occluded_views(frame, m0: int = M0) -> np.ndarray:
    """(N,) bool: views occluded in a prepared frame (clouds' counts ≥ m0, plus the scene's
    forced occlusions) — the observation, as `planner.tracking.next_view` builds it."""
    from planner.objective import occluded
    from planner.tracking import forced_counts

    forced = np.array([i - 1 for i in frame.scene.forced_occlusions if 1 <= i <= frame.dome.n_views], dtype=np.int64)
    return occluded(forced_counts(frame.occluders, forced, m0), m0)


def mirror_views(dome) -> np.ndarray:
    """(N,) int64: the view mirrored in the dome frame's x–z plane through the target (y → −y;
    world y → −y for the shipped scenes). Raises ValueError if the dome lacks that symmetry."""
    local = dome.directions @ dome.rotation_dome_to_world  # world → dome frame (rows)
    mirrored = local * np.array([1.0, -1.0, 1.0])
    similarity = mirrored @ local.T
    mirror = np.argmax(similarity, axis=1)
    if np.any(similarity[np.arange(len(mirror)), mirror] < 1.0 - 1e-9):
        raise ValueError("the dome is not symmetric under y -> -y")
    return mirror


def occluded_components(dome, occluded: np.ndarray) -> list[list[int]]:
    """Connected groups (views sharing an edge) of the occluded views, 1-based, sorted."""
    seen, groups = set(), []
    for start in np.flatnonzero(occluded):
        if start in seen:
            continue
        stack, group = [int(start)], []
        seen.add(int(start))
        while stack:
            view = stack.pop()
            group.append(view + 1)
            for other in dome.neighbours[view]:
                if occluded[other] and other not in seen:
                    seen.add(other)
                    stack.append(other)
        groups.append(sorted(group))
    return groups


def check_intent(frame, intent: dict, m0: int = M0) -> list[str]:
    """Problems (empty when all is well) of a prepared frame against a spec's ``intent``."""
    occ = occluded_views(frame, m0)
    problems = []
    n = frame.dome.n_views
    for view in intent.get("occluded", []):
        if not 1 <= view <= n or not occ[view - 1]:
            problems.append(f"view {view} should be occluded")
    for view in intent.get("free", []):
        if not 1 <= view <= n or occ[view - 1]:
            problems.append(f"view {view} should be free")
    count = int(occ.sum())
    if "min_occluded" in intent and count < intent["min_occluded"]:
        problems.append(f"{count} views occluded, expected at least {intent['min_occluded']}")
    if "max_occluded" in intent and count > intent["max_occluded"]:
        problems.append(f"{count} views occluded, expected at most {intent['max_occluded']}")
    if intent.get("symmetric"):
        mirror = mirror_views(frame.dome)
        broken = [int(i) + 1 for i in np.flatnonzero(occ != occ[mirror])]
        if broken:
            problems.append(f"occlusion not mirror-symmetric at views {broken}")
    if "components" in intent:
        groups = occluded_components(frame.dome, occ)
        if len(groups) != intent["components"]:
            problems.append(f"{len(groups)} occluded groups {groups}, expected {intent['components']}")
    return problems


def map_paper_starts(frame, paper_starts, roles, m0: int = M0) -> tuple[int, ...]:
    """Our 1-based start views for the paper's (module docstring: same index if it has the same
    role at this frame, else the nearest reachable view with that role)."""
    occ = occluded_views(frame, m0)
    reachable = frame.kinematics.reachable
    theta = frame.dome.theta
    chosen: list[int] = []
    for paper, role in zip(paper_starts, roles, strict=True):
        want = role == "occluded"
        candidates = [i for i in np.flatnonzero(reachable & (occ == want)) if i + 1 not in chosen]
        if not candidates:
            raise InputError(f"start view {paper}: no reachable view is {role} at the first keyframe")
        home = min(max(paper - 1, 0), frame.dome.n_views - 1)
        if home in candidates:
            chosen.append(home + 1)
            continue
        best = min(candidates, key=lambda i: (round(float(frame.geodesic[home, i]), 9), float(theta[i]), i))
        chosen.append(int(best) + 1)
    return tuple(chosen)


# ---------------------------------------------------------------- writing one capture


def write_capture(capture, directory: Path) -> dict:
    """Write a `planner.synth.SynthCapture` as a scene folder: scene.json (``dnbv-scene/1``),
    cloud_<sensor>.ply (float32, world frame) and depth_<sensor>.png (uint16 mm). The folder must
    be new (a build writes into a temporary folder). Returns {file: bytes}."""
    import open3d as o3d

    try:
        directory.mkdir(parents=True, exist_ok=False)
    except OSError as error:
        raise write_failed(directory, error) from None
    scene = capture.scene
    files, sizes, depth_files = [], {}, {}
    for cloud in scene.clouds:
        name = f"cloud_{cloud.sensor}.ply"
        write_atomic(directory / name, ply_bytes(cloud.points_in_world, "<f4"))
        files.append(name)
    for frame in capture.depth:
        name = f"depth_{frame.sensor.name}.png"
        image = o3d.geometry.Image(frame.depth_mm())
        with quiet_open3d():  # PNG compression level 1: 4.5x faster than the default for 10 % more bytes
            write_with(directory / name, lambda tmp, image=image: o3d.io.write_image(tmp, image, quality=1))
        depth_files[frame.sensor.name] = name
    notes = dict(scene.notes)
    notes["depth_images"] = depth_files
    notes["depth_scale"] = 1000.0
    spec = scene_to_spec(scene, files)
    spec["notes"] = notes
    write_json(directory / "scene.json", spec)
    for path in directory.iterdir():
        sizes[path.name] = path.stat().st_size
    return sizes


def load_depth_images(scene_dir) -> dict[str, np.ndarray]:
    """{sensor: (H, W) float64 depth in m, 0 = no return} of a generated scene folder (read and
    checked as the live planner reads them: `planner.live.read_spec_depth_pngs`)."""
    from planner.live import read_spec_depth_pngs

    depths, _ = read_spec_depth_pngs(Path(scene_dir) / "scene.json")
    return {sensor: depth.astype(np.float64) for sensor, depth in depths.items()}


# ---------------------------------------------------------------- building


def _build_frame(spec_file: str, frame: int | None, directory: str) -> dict:
    """Simulate one scene (frame None) or one sequence frame into ``directory``; return its summary."""
    from planner.synth import SequenceSpec, SynthSpec, read_synth_spec, simulate
    from planner.tracking import prepare_frame

    started = time.perf_counter()
    parsed = read_synth_spec(spec_file)
    if isinstance(parsed, SequenceSpec) and frame is not None:
        spec = parsed.frame_spec(frame)
    elif isinstance(parsed, SynthSpec) and frame is None:
        spec = parsed
    else:
        raise ValueError(f"{spec_file}: frame {frame} given for a {type(parsed).__name__}")
    capture = simulate(spec)
    sizes = write_capture(capture, Path(directory))
    prepared = prepare_frame(capture.scene)
    occ = occluded_views(prepared)
    stats = {k: v for k, v in capture.stats.items() if k != "geometry_names"}
    return {
        "name": spec.name,
        "frame": spec.frame,
        "seconds": round(time.perf_counter() - started, 3),
        "stats": stats,
        "points": [len(c.points_in_world) for c in capture.scene.clouds],
        "bytes": int(sum(sizes.values())),
        "counts": [int(c) for c in prepared.occluders],
        "occluded": [int(i) + 1 for i in np.flatnonzero(occ)],
        "unreachable": [int(i) + 1 for i in np.flatnonzero(~prepared.kinematics.reachable)],
        "intent_problems": check_intent(prepared, spec.intent) if spec.intent else [],
    }


def _swap_in(temporary: Path, final: Path) -> None:
    """Replace ``final`` by ``temporary`` with renames (the old folder is removed afterwards)."""
    trash = final.with_name(f".old-{final.name}-{os.getpid()}")
    if final.exists():
        final.rename(trash)
    temporary.rename(final)
    shutil.rmtree(trash, ignore_errors=True)


def _temporary(dataset_dir, name: str) -> Path:
    path = generated_dir(dataset_dir) / f".tmp-{name}-{os.getpid()}-{threading.get_ident()}"
    shutil.rmtree(path, ignore_errors=True)
    return path


_LEFTOVERS = (re.compile(r"\.tmp-.+-(?P<pid>\d+)-\d+"), re.compile(r"\.old-.+-(?P<pid>\d+)"))


def remove_stale_folders(dataset_dir=None) -> list[Path]:
    """Remove the ``generated/.tmp-<name>-<pid>-<tid>/`` and ``.old-<name>-<pid>/`` folders of
    builds whose process is gone (killed mid-build); called by every build under its lock."""
    return [path for pattern in _LEFTOVERS for path in remove_stale(generated_dir(dataset_dir), pattern)]


def _report(progress: Progress | None, message: str, fraction: float) -> None:
    if progress is not None:
        progress(message, min(max(float(fraction), 0.0), 1.0))


def _run_tasks(
    tasks: list[tuple[str, int | None, str]],
    progress: Progress | None,
    label: Callable[[dict], str],
    workers: int | None,
    offset: float = 0.0,
    share: float = 1.0,
) -> list[dict]:
    """Run _build_frame tasks: in-process for one worker, else in ``workers`` (default
    min(2, cores)) worker processes. Workers are plain ``python -c`` subprocesses fed JSON lines
    (multiprocessing's spawn would re-run an unguarded ``__main__`` script, which then blocks on
    the build lock). The first failure stops the rest and is raised (InputError stays InputError)."""
    results: list[dict | None] = [None] * len(tasks)
    workers = min(len(tasks), workers if workers else min(2, os.cpu_count() or 1))
    if workers <= 1:
        for i, task in enumerate(tasks):
            result = _build_frame(*task)
            results[i] = result
            _report(progress, label(result), offset + share * (i + 1) / len(tasks))
        return results  # type: ignore[return-value]
    import queue
    import subprocess
    import sys

    todo: queue.Queue = queue.Queue()
    for i, task in enumerate(tasks):
        todo.put((i, task))
    failures: list[BaseException] = []
    done = [0]
    lock = threading.Lock()
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_WAIT_POLICY="PASSIVE")  # one core per worker
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_DIR)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    processes = [
        subprocess.Popen(
            [sys.executable, "-c", "from planner.datasets import _worker_main; _worker_main()"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            text=True,
        )
        for _ in range(workers)
    ]

    def serve(process) -> None:
        while not failures:
            try:
                i, task = todo.get_nowait()
            except queue.Empty:
                return
            try:
                process.stdin.write(json.dumps(list(task)) + "\n")
                process.stdin.flush()
                line = process.stdout.readline()
                if not line:
                    raise RuntimeError(f"dataset worker {process.pid} died (exit {process.wait()})")
                reply = json.loads(line)
            except BaseException as error:  # noqa: BLE001 - handed to the main thread
                failures.append(error)
                return
            if "error" in reply:
                failures.append(
                    (WriteError if reply.get("type") == "WriteError" else InputError)(reply["error"])
                    if reply.get("type") in ("InputError", "WriteError")
                    else RuntimeError(reply["error"])
                )
                return
            results[i] = reply["result"]
            with lock:
                done[0] += 1
                _report(progress, label(reply["result"]), offset + share * done[0] / len(tasks))

    threads = [threading.Thread(target=serve, args=(p,), daemon=True) for p in processes]
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            while thread.is_alive():
                thread.join(0.2)
    except BaseException:
        failures.append(KeyboardInterrupt())
        raise
    finally:
        for process in processes:
            with contextlib.suppress(Exception):
                if process.stdin is not None:
                    process.stdin.close()
        for process in processes:
            try:
                process.wait(timeout=2 if not failures else 0.1)
            except Exception:  # noqa: BLE001
                process.kill()
                process.wait()
    if failures:
        raise failures[0]
    return results  # type: ignore[return-value]


def _worker_main() -> None:  # pragma: no cover - runs in the worker processes
    """A build worker: one JSON task per stdin line, one JSON reply per line on the original
    stdout (C libraries' own prints are sent to stderr)."""
    import sys

    from planner.files import ignore_file_size_signal

    ignore_file_size_signal()  # Popen restores SIGXFSZ's default in its children: a limit would kill us
    replies = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    for line in sys.stdin:
        try:
            reply = {"result": _build_frame(*json.loads(line))}
        except InputError as error:
            reply = {
                "error": str(error),
                "type": type(error).__name__ if isinstance(error, WriteError) else "InputError",
            }
        except Exception as error:  # noqa: BLE001 - reported to the parent
            reply = {"error": f"{type(error).__name__}: {error}", "type": type(error).__name__}
        replies.write(json.dumps(reply) + "\n")
        replies.flush()


def _manifest(kind: str, name: str, path: Path, seconds: float, extra: dict) -> dict:
    from planner.synth import generator_id, spec_digest

    manifest = {
        "schema": BUILD_SCHEMA,
        "kind": kind,
        "name": name,
        "spec": path.name,
        "spec_sha256": spec_digest(path),
        "generator": generator_id(),
        "built": _now(),
        "seconds": round(seconds, 2),
    }
    manifest.update(extra)
    return manifest


def build_scene(name: str, dataset_dir=None, progress: Progress | None = None, force: bool = False) -> bool:
    """Build one scene if missing or stale (or ``force``); True if it was built."""
    return _build_many([name], dataset_dir, progress, force, workers=1)


def build_sequence(
    name: str = "dynamic",
    dataset_dir=None,
    progress: Progress | None = None,
    force: bool = False,
    workers: int | None = None,
) -> bool:
    return _build_many([name], dataset_dir, progress, force, workers)


def build_all(
    dataset_dir: Path | None = None, progress: Progress | None = None, force: bool = False, workers: int | None = None
) -> None:
    """Build every scene and sequence of the dataset folder that is missing or stale (all with
    ``force``), in two worker processes. Reports progress(message, fraction)."""
    _build_many(list_scenes(dataset_dir) + list_sequences(dataset_dir), dataset_dir, progress, force, workers)


def _build_many(names: list[str], dataset_dir, progress: Progress | None, force: bool, workers: int | None) -> bool:
    from planner.synth import SequenceSpec, read_synth_spec

    with _locked(dataset_dir, exclusive=True):
        todo = [n for n in names if force or status(n, dataset_dir) != "built"]
        if not todo:
            _report(progress, "datasets up to date", 1.0)
            return False
        started = time.perf_counter()
        specs = {n: read_synth_spec(spec_path(n, dataset_dir)) for n in todo}  # all specs valid before any work
        for spec in specs.values():  # and sane sizes (the generated scene.json's checks), before any work
            common = spec.base if isinstance(spec, SequenceSpec) else spec
            check_sizes(spec.source, common.workcell_min, common.workcell_max, common.voxel_size, DomeSettings())
        remove_stale_folders(dataset_dir)
        root = generated_dir(dataset_dir)
        temporaries: dict[str, Path] = {}
        tasks, owners = [], []
        try:
            for n in todo:
                temporaries[n] = _temporary(dataset_dir, n)
                spec = specs[n]
                if isinstance(spec, SequenceSpec):
                    temporaries[n].mkdir(parents=True)
                    for k in range(spec.n_frames):
                        tasks.append((str(spec_path(n, dataset_dir)), k, str(temporaries[n] / f"frame_{k:04d}")))
                        owners.append(n)
                else:
                    tasks.append((str(spec_path(n, dataset_dir)), None, str(temporaries[n])))
                    owners.append(n)
            total = len(tasks)
            _report(progress, f"building {', '.join(todo)} ({total} captures)", 0.0)

            def label(result: dict) -> str:
                return f"built {result['name']} ({sum(result['points'])} points, {result['seconds']:.1f} s)"

            results = _run_tasks(tasks, progress, label, workers)
            for n in todo:
                mine = [r for r, owner in zip(results, owners, strict=True) if owner == n]
                seconds = time.perf_counter() - started
                spec = specs[n]
                if isinstance(spec, SequenceSpec):
                    _finish_sequence(spec, mine, temporaries[n], seconds)
                else:
                    result = mine[0]
                    manifest = _manifest(
                        "scene",
                        n,
                        spec_path(n, dataset_dir),
                        result["seconds"],
                        {
                            "scene_kind": spec.kind,
                            "description": spec.description,
                            "seed": spec.seed,
                            "m0": M0,
                            "occluded": result["occluded"],
                            "counts": result["counts"],
                            "forced": list(spec.occlude),
                            "unreachable": result["unreachable"],
                            "intent": spec.intent,
                            "intent_problems": result["intent_problems"],
                            "points": result["points"],
                            "bytes": result["bytes"],
                            "fusion": result["stats"],
                        },
                    )
                    write_json(temporaries[n] / "build.json", manifest)
            for n in todo:
                _swap_in(temporaries[n], root / n)
        except InputError as error:  # name the file the build was making, not its temporary copy
            message = str(error)
            for n, path in temporaries.items():
                message = message.replace(str(path), str(root / n))
            raise type(error)(message) from None
        except OSError as error:  # making or renaming the folders (a full disk, a read-only folder)
            raise write_failed(error.filename or root, error) from None
        finally:
            for path in temporaries.values():
                shutil.rmtree(path, ignore_errors=True)
        _report(progress, f"built {len(todo)} dataset(s) in {time.perf_counter() - started:.1f} s", 1.0)
        return True


def _finish_sequence(spec, results: list[dict], directory: Path, seconds: float) -> None:
    from planner.tracking import prepare_frame

    keyframes = spec.keyframe_indices
    first = spec.keyframes[0]["key"]
    frame_a = prepare_frame(load_scene(directory / f"frame_{keyframes[first]:04d}" / "scene.json"))
    starts = map_paper_starts(frame_a, spec.paper_starts, spec.start_roles)
    sequence = {
        "schema": SEQUENCE_SCHEMA,
        "name": spec.name,
        "description": spec.description,
        "rate_hz": spec.rate_hz,
        "frames": [f"frame_{k:04d}/scene.json" for k in range(spec.n_frames)],
        "keyframes": keyframes,
        "keyframe_descriptions": {k["key"]: k["description"] for k in spec.keyframes},
        "starts": list(starts),
        "paper_starts": list(spec.paper_starts),
        "start_roles": list(spec.start_roles),
        "start_rule": (
            "our view p if it is reachable and has the paper start's role at the first keyframe, else "
            "the nearest reachable view with that role (geodesic; ties: higher view, then lower index)"
        ),
        "occluded": [r["occluded"] for r in results],
    }
    write_json(directory / "sequence.json", sequence)
    manifest = _manifest(
        "sequence",
        spec.name,
        Path(spec.source),
        seconds,
        {
            "description": spec.description,
            "seed": spec.base.seed,
            "m0": M0,
            "n_frames": spec.n_frames,
            "rate_hz": spec.rate_hz,
            "keyframes": keyframes,
            "starts": list(starts),
            "intent_problems": {key: results[index]["intent_problems"] for key, index in keyframes.items()},
            "bytes": int(sum(r["bytes"] for r in results)),
            "frame_seconds": [r["seconds"] for r in results],
        },
    )
    write_json(directory / "build.json", manifest)


# ---------------------------------------------------------------- loading


def load_dataset_scene(name: str, dataset_dir: Path | None = None, progress: Progress | None = None) -> Scene:
    """Scene ``name`` (e.g. "scene4") through the ``dnbv-scene/1`` loader, building it first if
    its generated data is missing or stale. InputError on an unknown name or bad data."""
    from planner.synth import SEQUENCE_SPEC_SCHEMA

    path = spec_path(name, dataset_dir)
    if _spec_schema(path) == SEQUENCE_SPEC_SCHEMA:
        raise InputError(f"{name} is a sequence: use dnbv track --sequence {name} (load_sequence in Python)")
    if status(name, dataset_dir) != "built":
        build_scene(name, dataset_dir, progress)
    with _locked(dataset_dir, exclusive=False):
        return load_scene(generated_dir(dataset_dir) / name / "scene.json")


class _FrameCache:
    def __init__(self, size: int):
        self.size, self.items, self.lock = size, OrderedDict(), threading.Lock()

    def get(self, key, load):
        with self.lock:
            if key in self.items:
                self.items.move_to_end(key)
                return self.items[key]
        value = load()
        with self.lock:
            self.items[key] = value
            while len(self.items) > self.size:
                self.items.popitem(last=False)
        return value


@dataclass(frozen=True)
class Sequence:
    """A sequence of scenes at ``rate_hz``; frames load on demand (LRU of 16).

    keyframes: {"a": 0-based frame index, ...}; starts: our 1-based start views for the paper's
    ``paper_starts`` (module docstring); frame_paths: the frames' spec files."""

    name: str
    n_frames: int
    rate_hz: float = 30.0
    keyframes: dict = field(default_factory=dict)
    starts: tuple[int, ...] = ()
    frame_paths: tuple[Path, ...] = ()
    paper_starts: tuple[int, ...] = ()
    directory: Path | None = None
    notes: dict = field(default_factory=dict, compare=False)
    _cache: _FrameCache = field(default_factory=lambda: _FrameCache(FRAME_CACHE_SIZE), compare=False, repr=False)

    def frame(self, k: int) -> Scene:
        """Frame k (0-based) as a Scene (cached)."""
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < self.n_frames:
            raise InputError(f"sequence {self.name}: frame {k!r}: expected an index in 0..{self.n_frames - 1}")
        return self._cache.get(int(k), lambda: load_scene(self.frame_paths[int(k)]))

    def keyframe(self, key: str) -> Scene:
        if key not in self.keyframes:
            raise InputError(f"sequence {self.name}: no keyframe '{key}' (keyframes: {', '.join(self.keyframes)})")
        return self.frame(self.keyframes[key])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.n_frames - 1) / self.rate_hz


def load_sequence(name: str = "dynamic", dataset_dir: Path | None = None, progress: Progress | None = None) -> Sequence:
    """The dynamic sequence (built on first use), or a sequence folder path (`load_sequence_dir`)."""
    folder = sequence_folder(name, dataset_dir)
    if folder is not None:
        return load_sequence_dir(folder)
    from planner.synth import SEQUENCE_SPEC_SCHEMA

    path = spec_path(name, dataset_dir)
    if _spec_schema(path) != SEQUENCE_SPEC_SCHEMA:
        raise InputError(f"{name} is a scene: use dnbv plan {name} (load_dataset_scene in Python)")
    if status(name, dataset_dir) != "built":
        build_sequence(name, dataset_dir, progress)
    with _locked(dataset_dir, exclusive=False):
        return load_sequence_dir(generated_dir(dataset_dir) / name)


def sequence_folder(name: str, dataset_dir: Path | None = None) -> Path | None:
    """The folder ``name`` is read from as it is (`load_sequence_dir`: a folder, or a path, that
    names no spec of ``dataset_dir``), or None for a dataset sequence of ``dataset_dir``."""
    candidate = Path(name)
    if name not in _spec_files(dataset_dir) and (candidate.is_dir() or os.sep in name):
        return candidate
    return None


_FRAME_PATTERN = re.compile(r"^frame_(\d+)(\.json|\.toml)?$")


def load_sequence_dir(directory) -> Sequence:
    """A folder of frames: with ``sequence.json`` (``dnbv-sequence/1``) or ``frame_NNNN``
    sub-folders / spec files numbered without gaps. InputError naming the file or the gap."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"{directory}: sequence folder not found")
    index_file = directory / "sequence.json"
    if index_file.is_file():
        return _read_sequence_index(index_file)
    numbered: dict[int, Path] = {}
    for entry in directory.iterdir():
        match = _FRAME_PATTERN.match(entry.name)
        if not match:
            continue
        if entry.is_dir():
            spec = next((entry / f"scene{s}" for s in SPEC_SUFFIXES if (entry / f"scene{s}").is_file()), None)
            if spec is None:
                raise InputError(f"{entry}: frame folder without scene.json or scene.toml")
        elif match.group(2):
            spec = entry
        else:
            continue
        number = int(match.group(1))
        if number in numbered:
            raise InputError(f"{entry}: frame {number} appears twice ({numbered[number].name})")
        numbered[number] = spec
    if not numbered:
        raise InputError(f"{directory}: no sequence.json and no frame_NNNN folders or files")
    order = sorted(numbered)
    missing = sorted(set(range(order[0], order[-1] + 1)) - set(order))
    if missing:
        raise InputError(
            f"{directory}: frame folder has a gap: frame {missing[0]} is missing "
            f"(frames {order[0]}..{order[-1]} expected, {len(missing)} missing)"
        )
    return Sequence(
        name=directory.name,
        n_frames=len(order),
        rate_hz=30.0,
        frame_paths=tuple(numbered[k] for k in order),
        directory=directory,
    )


def _read_sequence_index(path: Path) -> Sequence:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"{path}: not a valid sequence file ({error})") from None
    index = parse_json(text, str(path), "a valid sequence file")
    if not isinstance(index, dict) or index.get("schema") != SEQUENCE_SCHEMA:
        raise InputError(f"{path}: field 'schema': expected '{SEQUENCE_SCHEMA}'")
    known = {
        "schema",
        "name",
        "description",
        "rate_hz",
        "frames",
        "keyframes",
        "keyframe_descriptions",
        "starts",
        "paper_starts",
        "start_roles",
        "start_rule",
        "occluded",
        "notes",
    }
    unknown = sorted(set(index) - known)
    if unknown:
        raise InputError(f"{path}: unknown field '{unknown[0]}'")
    frames = index.get("frames")
    if not isinstance(frames, list) or not frames or not all(isinstance(f, str) for f in frames):
        raise InputError(f"{path}: field 'frames': expected a non-empty list of frame spec paths")
    paths = []
    for i, name in enumerate(frames):
        frame_path = path.parent / name
        if not frame_path.is_file():
            raise InputError(f"{path}: frames[{i}]: {frame_path} not found")
        paths.append(frame_path)
    rate = index.get("rate_hz", 30.0)
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
        raise InputError(f"{path}: field 'rate_hz': expected a number > 0, got {rate!r}")
    keyframes = index.get("keyframes", {})
    if not isinstance(keyframes, dict) or not all(
        isinstance(v, int) and not isinstance(v, bool) and 0 <= v < len(paths) for v in keyframes.values()
    ):
        raise InputError(f"{path}: field 'keyframes': expected {{key: frame index in 0..{len(paths) - 1}}}")
    starts = index.get("starts", [])
    if not isinstance(starts, list) or not all(
        isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in starts
    ):
        raise InputError(f"{path}: field 'starts': expected a list of 1-based view indices")
    notes = {
        k: index[k]
        for k in ("description", "keyframe_descriptions", "start_roles", "start_rule", "occluded", "notes")
        if k in index
    }
    return Sequence(
        name=str(index.get("name", path.parent.name)),
        n_frames=len(paths),
        rate_hz=float(rate),
        keyframes=dict(keyframes),
        starts=tuple(starts),
        frame_paths=tuple(paths),
        paper_starts=tuple(index.get("paper_starts", [])),
        directory=path.parent,
        notes=notes,
    )


def dataset_summary(dataset_dir=None) -> list[dict]:
    """One dict per scene and sequence: name, kind, status, description, and from the last build
    the occluded views (m0 = 3) or the sequence's frames, keyframes and starts."""
    rows = []
    for name in list_scenes(dataset_dir) + list_sequences(dataset_dir):
        try:
            state = status(name, dataset_dir)
            spec = read_spec_file(spec_path(name, dataset_dir))
        except InputError as error:
            rows.append({"name": name, "status": "invalid", "error": str(error)})
            continue
        manifest = read_manifest(generated_dir(dataset_dir) / name) or {}
        row = {
            "name": name,
            "status": state,
            "kind": spec.get("kind", "sequence"),
            "description": spec.get("description", ""),
        }
        for key in (
            "occluded",
            "forced",
            "unreachable",
            "intent_problems",
            "n_frames",
            "keyframes",
            "starts",
            "bytes",
            "seconds",
            "built",
        ):
            if key in manifest:
                row[key] = manifest[key]
        rows.append(row)
    return rows


def generated_size(dataset_dir=None) -> int:
    """Bytes of all generated data."""
    root = generated_dir(dataset_dir)
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) if root.is_dir() else 0
