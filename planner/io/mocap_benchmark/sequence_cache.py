"""The per-sequence caches of the recorded people's benchmark: built once, read back exactly.

The live planner's `occupancy` of each frame's depth images (uint16 mm, as a driver gives them;
`planner.io.mocap_benchmark.fast_renderer`) is what is cached: per frame the counts, the cone's
SEEN voxels (grid indices), the watch region's and the space beyond the cone (2 cm lattice
cells) — exactly what `planner.tracking.policies.run_policy` reads — in
``<folder>/generated/<name>.npz`` with the spec's digest (the sequence's definition, the
duration, the recordings' bytes) and the code's id (`code_id`: the build's modules, not the
runs'); a stale or missing file is rebuilt, two worker processes at once, under the datasets'
lock (`planner.io.dataset_paths.dataset_lock`)."""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from planner.base.errors import InputError
from planner.io.dataset_paths import dataset_lock, generated_dir
from planner.io.mocap import DEFAULT_MOCAP_DIR, find_mocap
from planner.io.mocap_benchmark.fast_renderer import renderer
from planner.io.mocap_benchmark.sequences import (
    DURATION_S,
    RATE_HZ,
    STARTS,
    MocapSequence,
    actor_trials,
    check_split,
    place_actors,
    usable_sequences,
)
from planner.io.synth.kinect_simulator import RECORDED_PEOPLE_MODULES, code_digest, generator_id
from planner.io.synth.recorded_people import frame_primitives, person_capsules
from planner.tracking.arm_stepper import Occupancy
from planner.tracking.sequence_tracking import SequenceFrames

Progress = Callable[[str, float], None]
#: the package's modules the caches are built by (`code_id`); the runs' module is not one of them
BUILD_MODULES = ("sequences.py", "fast_renderer.py", "sequence_cache.py")


def code_id() -> str:
    """The code the cache depends on: the simulator's (`generator_id`), the recorded people's
    (`RECORDED_PEOPLE_MODULES`), the mocap loaders, the build modules (`BUILD_MODULES`) and the live planner's
    perception and core (AST digests, docstrings aside)."""

    planner = Path(__file__).resolve().parents[2]
    paths = [
        *(planner / "io" / "synth" / name for name in RECORDED_PEOPLE_MODULES),
        *sorted((planner / "io" / "mocap").glob("*.py")),
        *(Path(__file__).resolve().parent / name for name in BUILD_MODULES),
        *sorted((planner / "perception").glob("*.py")),
        *sorted((planner / "core").glob("*.py")),
    ]
    return f"{generator_id()}+{code_digest(paths)}"


def sequence_digest(sequence: MocapSequence, folder, duration_s: float) -> str:
    """sha256 of the sequence's definition, duration and the bytes of the recordings it reads."""
    digest = hashlib.sha256(json.dumps([sequence.to_json(), float(duration_s)], sort_keys=True).encode())
    paths = set()
    for actor in sequence.actors:
        for trial in actor_trials(actor, folder):
            paths |= set(trial.path.iterdir()) if trial.path.is_dir() else {trial.path}
            static = list(trial.path.parent.glob(f"{trial.participant}_static.csv*")) if actor.kind == "ue_adl" else []
            paths |= set(static)
    if folder.participant_sheet is not None:
        paths.add(folder.participant_sheet)
    for path in sorted(paths):
        digest.update(path.name.encode() + hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


def _ragged(arrays: Sequence[np.ndarray], to_cells) -> tuple[np.ndarray, np.ndarray]:
    cells = [to_cells(np.asarray(a, dtype=np.float64).reshape(-1, 3)) for a in arrays]
    offsets = np.concatenate([[0], np.cumsum([len(c) for c in cells])]).astype(np.int64)
    joined = np.concatenate(cells) if cells else np.zeros((0, 3))
    return joined.astype(np.int16), offsets


def build_sequence(sequence: MocapSequence, mocap_dir, out: Path, duration_s: float, digest: str, code: str) -> dict:
    """Render and read every frame of ``sequence`` (the fast path) and write its cache ``out``
    (npz, atomically). Returns the build's record (frames, seconds, people)."""

    started = time.perf_counter()
    folder = find_mocap(mocap_dir)
    people = place_actors(sequence, folder, duration_s)
    capsules = [person_capsules(p) for p in people]
    fast = renderer()
    grid, watch = fast.planner.cell.grid, fast.planner.cell.watch
    n_frames = min(p.n_frames for p in people)
    counts, cones, watches, beyonds = [], [], [], []
    for k in range(n_frames):
        read = fast.occupancy(fast.depths([frame_primitives(c, k) for c in capsules], k), k / RATE_HZ)
        counts.append(read.counts)
        cones.append(read.cone)
        watches.append(read.watch)
        beyonds.append(read.beyond)

    def grid_cells(centres):
        return np.floor((centres - grid.origin) / grid.voxel_size).astype(np.int64)

    def lattice_cells(centres):
        return np.round((centres - watch.centre) / watch.voxel_size - 0.5).astype(np.int64)

    cone, cone_at = _ragged(cones, grid_cells)
    watched, watch_at = _ragged(watches, lattice_cells)
    beyond, beyond_at = _ragged(beyonds, lattice_cells)
    record = {
        "name": sequence.name,
        "split": sequence.split,
        "digest": digest,
        "code": code,
        "rate_hz": RATE_HZ,
        "n_frames": n_frames,
        "duration_s": n_frames / RATE_HZ,
        "participants": [p.participant for p in people],
        "people": [
            {
                "participant": p.participant,
                "where": p.where,
                "height_m": p.height_m,
                "height_from": p.height_from,
                "lift_m": p.lift_m,
                "shoulder_height_m": float(np.nanmedian(0.5 * (p.joints["R_shoulder"] + p.joints["L_shoulder"])[:, 2])),
                "segment_lengths_m": dict(p.segment_lengths),
                "parts": [list(part) for part in p.trials],
            }
            for p in people
        ],
        "build_s": time.perf_counter() - started,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    temporary = out.with_name(f".{out.name}.{os.getpid()}.tmp.npz")
    np.savez_compressed(
        temporary,
        record=np.array(json.dumps(record)),
        counts=np.array(counts, dtype=np.int32),
        cone=cone,
        cone_at=cone_at,
        watch=watched,
        watch_at=watch_at,
        beyond=beyond,
        beyond_at=beyond_at,
    )
    os.replace(temporary, out)
    return record


def read_record(path: Path) -> dict | None:
    """The build record of a cache file, None if it is missing or unreadable."""
    try:
        with np.load(path) as data:
            return json.loads(str(data["record"]))
    except (OSError, ValueError, KeyError):
        return None


def load_sequence_cache(path: Path):
    """(`planner.tracking.sequence_tracking.SequenceFrames`, `planner.tracking.arm_stepper.Occupancy`,
    the record) of a cache file: the frames made by the cell from the counts, the occupancy's
    centres rebuilt from the cells exactly as the live planner computed them."""

    cell = renderer().planner.cell
    with np.load(path) as data:
        record = json.loads(str(data["record"]))
        counts = data["counts"]
        parts = {name: (data[name].astype(np.int64), data[f"{name}_at"]) for name in ("cone", "watch", "beyond")}

    def split(name, to_centres):
        cells, at = parts[name]
        centres = to_centres(cells) if len(cells) else np.zeros((0, 3))
        return tuple(centres[at[k] : at[k + 1]] for k in range(len(at) - 1))

    watch = cell.watch
    cone = split("cone", cell.grid.voxel_centres)
    watched = split("watch", lambda c: watch.centre + (c + 0.5) * watch.voxel_size)
    beyond = split("beyond", lambda c: watch.centre + (c + 0.5) * watch.voxel_size)
    name = record["name"]
    frames = tuple(cell.frame(counts[k], name=f"{name}-{k:04d}") for k in range(len(counts)))
    sequence_frames = SequenceFrames(
        name, "full", float(record["rate_hz"]), np.arange(len(frames), dtype=np.int64), frames, {}, STARTS
    )
    return sequence_frames, Occupancy(cone, watched, beyond), record


def _build_job(job):
    sequence, mocap_dir, out, duration, digest, code = job
    return build_sequence(sequence, mocap_dir, Path(out), duration, digest, code)


def ensure_built(
    folder: Path, mocap_dir=None, duration_s: float = DURATION_S, progress: Progress | None = None, workers: int = 2
) -> list[tuple[MocapSequence, Path]]:
    """Every usable sequence's cache in ``folder/generated`` built (stale or missing ones, by
    ``workers`` processes, under the lock); (sequence, cache path) in `SEQUENCES` order.
    InputError naming ``mocap_dir`` when it holds no usable trials."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    mocap = find_mocap(mocap_dir)
    sequences = usable_sequences(mocap)
    if not sequences:
        raise InputError(
            f"{mocap_dir if mocap_dir is not None else DEFAULT_MOCAP_DIR}: no usable trials for the mocap benchmark "
            "(expected the shared folder's UE-ADL, KTH or LEGO trials its sequences read)"
        )
    check_split(sequences, mocap)
    code = code_id()
    out_dir = generated_dir(folder)
    paths = [(s, out_dir / f"{s.name}.npz") for s in sequences]
    with dataset_lock(folder, exclusive=True):
        jobs, last = [], {}
        for sequence, path in paths:
            digest = sequence_digest(sequence, mocap, duration_s)
            record = read_record(path)
            if record is None or record.get("digest") != digest or record.get("code") != code:
                jobs.append((sequence, str(mocap.root), str(path), float(duration_s), digest, code))
                last[sequence.name] = (record or {}).get("build_s", len(sequence.actors))
        # the longest first (its last build's time; else its people): no worker idles at the end
        jobs.sort(key=lambda job: -float(last[job[0].name]))
        if jobs:
            if progress:
                progress(f"building {len(jobs)} mocap sequence(s)", 0.0)
            if workers > 1 and len(jobs) > 1:
                with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
                    for i, _ in enumerate(pool.map(_build_job, jobs)):
                        if progress:
                            progress(f"built {i + 1} of {len(jobs)}", (i + 1) / len(jobs))
            else:
                for i, job in enumerate(jobs):
                    _build_job(job)
                    if progress:
                        progress(f"built {i + 1} of {len(jobs)}", (i + 1) / len(jobs))
    return paths
