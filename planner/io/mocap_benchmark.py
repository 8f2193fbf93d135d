"""The tracking benchmark on recorded people (`dnbv track --benchmark mocap`): sequences of real
arm motion (`planner.io.mocap`) placed in the datasets' workcell (`planner.io.synth.recorded_people`),
rendered through the Kinect V2 model, read by the live planner, and cached per sequence.

**The cell**: the datasets' workcell with its target where the seated people work
(`planner.io.synth.recorded_people.MOCAP_TARGET`, 0.25 m in front of the south station; the
east station 0.35 m from it; the north one across the table), the sensors aimed at it.
**Sequences** (`SEQUENCES`, 30 s each at 30 Hz): UE-ADL table work chained from real trials at
one or two stations (south; south and east), a KTH handover across the table's corner nearest
the target with a seated person across the table, and the LEGO assembly trials, continuous.
**Split by participant** (`TUNING`, `HELD_OUT`): tuning ADL001, ADL003, KTH pairs 1 and 2,
LEGO Human1; held out ADL004, ADL005, KTH pair 4, LEGO Human2.
A sequence holds people of one split only (`check_split`); nothing is fitted here, and what is
tuned on this benchmark must read the tuning split only.

**The fast path** (`build_sequence`). Each frame is ray cast with the datasets' Kinect V2 model,
sensors and parked UR10 (`FastRenderer`): the fixed workcell and the UR10 are one Open3D scene
built once, the people exact capsules ray cast in closed form (`planner.io.synth.capsule_caster`)
beside it. The live planner reads a fixed set of pixels of each sensor — the cone voxels'
pixels, the pixels whose ray crosses the dome, the watch region's and the sweep region's
(`read_pixels`) — and only those, dilated by one pixel for the Kinect model's 3 × 3
neighbourhood, are cast (`ray_cast_depth` with ``pixels``: every random stream is drawn for the
whole image, so a read pixel's depth equals the whole image's to the bit; the sweep region's
every 3rd pixel makes that nearly the whole image here). The live planner's `occupancy` of the
frame's depth images (uint16 mm, as a driver gives them) is what is cached: per frame the
counts, the cone's SEEN voxels (grid indices), the watch region's and the space beyond the cone
(2 cm lattice cells) — exactly what `planner.tracking.policies.run_policy` reads — in
``<folder>/generated/<name>.npz`` with the spec's digest (the sequence's definition, the
duration, the recordings' bytes) and the code's id (`code_id`); a stale or missing file is
rebuilt, two worker processes at once, under the datasets' lock
(`planner.io.dataset_paths.dataset_lock`).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from planner.base.errors import InputError
from planner.io.dataset_paths import dataset_lock, generated_dir
from planner.io.mocap import (
    DEFAULT_MOCAP_DIR,
    find_mocap,
    load_kth_handover,
    load_mocap_trial,
    read_ue_adl_participants,
)
from planner.io.synth import recorded_people as rp
from planner.io.synth.capsule_caster import CapsuleScene
from planner.io.synth.kinect_model import pixel_subset, ray_cast_depth
from planner.io.synth.kinect_simulator import (
    RECORDED_PEOPLE_MODULES,
    code_digest,
    generator_id,
    spec_scene,
    workcell_primitives,
)
from planner.io.synth.parked_robot import parked_joints, robot_meshes
from planner.io.synth.primitives import make_raycaster, primitive_bounds, primitive_mesh
from planner.io.synth.recorded_people import frame_primitives, person_capsules, person_frame
from planner.io.synth.synth_spec import SEQUENCE_SPEC_SCHEMA, parse_sequence_spec
from planner.perception.live_planner import LivePlanner, SensorFrame
from planner.tracking.arm_stepper import Occupancy
from planner.tracking.policies import POLICIES, PolicySettings, run_policy
from planner.tracking.sequence_tracking import SequenceFrames

RATE_HZ = 30.0
DURATION_S = 30.0
STARTS = (11, 3, 22)  # 1-based, the paper's, as the random benchmark
LEGO_RATE_HZ = 30.0  # the LEGO data state no rate: the D415's usual one (docs/mocap.md)
HANDOVER_LEAD_S = 3.0  # the handover's first frame held this long before it starts
SEED = 7000
#: s, predictive's per-view occlusion history on this benchmark (`PolicySettings.history_s`;
#: `dnbv track --history`): chosen on the tuning split (any memory of 10–60 s and horizon of
#: 1–6 s gave the same runs there: 152 → 139 occluded frames over 18 runs, 15 → 13 moves), then
#: kept for the held-out one (100 → 92, 13 → 12 moves). The random benchmark keeps it off.
HISTORY_S = 30.0
TUNING = ("ADL001", "ADL003", "KTH-P1-giver", "KTH-P1-taker", "KTH-P2-giver", "KTH-P2-taker", "LEGO-Human1")
HELD_OUT = ("ADL004", "ADL005", "KTH-P4-giver", "KTH-P4-taker", "LEGO-Human2")
Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class Actor:
    """One recorded part of a sequence: ``kind`` "ue_adl" (``who`` a participant, chained at
    ``station``), "lego" (``who`` the participant, ``trial`` the trial, at ``station``) or
    "handover" (``trial`` the handover's folder; across the corner ``station``, "near" the
    target or "far")."""

    kind: str
    who: str = ""
    trial: str = ""
    station: str = ""


@dataclass(frozen=True)
class MocapSequence:
    """A benchmark sequence: ``name``, ``split`` ("tuning" / "held-out"), its ``actors``."""

    name: str
    split: str
    actors: tuple[Actor, ...]

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "split": self.split,
            "actors": [a.__dict__ for a in self.actors],
        }


def _adl(who, station):
    return Actor("ue_adl", who=who, station=station)


def _lego(who, trial, station):
    return Actor("lego", who=who, trial=trial, station=station)


def _handover(trial, corner="near"):
    return Actor("handover", trial=trial, station=corner)


SEQUENCES: tuple[MocapSequence, ...] = (
    MocapSequence("adl001-south", "tuning", (_adl("ADL001", "south"),)),
    MocapSequence("adl001-adl003", "tuning", (_adl("ADL001", "south"), _adl("ADL003", "east"))),
    MocapSequence("kth-p1-adl003", "tuning", (_handover("P1_S1_handover_2"), _adl("ADL003", "north"))),
    MocapSequence(
        "kth-p2-lego1", "tuning", (_handover("P2_S1_handover_27"), _lego("LEGO-Human1", "Task3-trial1", "north"))
    ),
    MocapSequence("lego1-task1", "tuning", (_lego("LEGO-Human1", "Task1-trial1", "south"),)),
    MocapSequence("lego1-task3", "tuning", (_lego("LEGO-Human1", "Task3-trial1", "east"),)),
    MocapSequence("adl004-south", "held-out", (_adl("ADL004", "south"),)),
    MocapSequence("adl005-east", "held-out", (_adl("ADL005", "east"),)),
    MocapSequence("adl004-adl005", "held-out", (_adl("ADL004", "south"), _adl("ADL005", "east"))),
    MocapSequence("kth-p4-adl004", "held-out", (_handover("P4_S3_handover_10"), _adl("ADL004", "north"))),
    MocapSequence("lego2-task1", "held-out", (_lego("LEGO-Human2", "Task1-trial1", "south"),)),
    MocapSequence("lego2-task5", "held-out", (_lego("LEGO-Human2", "Task5-trial1", "east"),)),
)


# ---------------------------------------------------------------- people of a sequence


def actor_trials(actor: Actor, folder) -> list:
    """The `planner.io.mocap.MocapTrial`s an actor reads from ``folder`` (a `MocapFolder`); []
    where the folder lacks them."""
    if actor.kind == "ue_adl":
        return list(folder.select("ue_adl", actor.who))
    if actor.kind == "lego":
        return [t for t in folder.select("lego_assembly", actor.who) if t.trial == actor.trial]
    return [t for t in folder.select("kth_handovers") if t.trial == actor.trial]


def participants_of(sequence: MocapSequence, folder) -> tuple[str, ...]:
    """The participant ids a sequence shows, each once."""
    return tuple(dict.fromkeys(t.participant for a in sequence.actors for t in actor_trials(a, folder)))


def check_split(sequences: Sequence[MocapSequence], folder) -> None:
    """InputError when a tuning sequence shows a held-out participant or the reverse, or a
    participant of neither list (the split must be decided, never leak)."""
    for sequence in sequences:
        for who in participants_of(sequence, folder):
            mine, other = (TUNING, HELD_OUT) if sequence.split == "tuning" else (HELD_OUT, TUNING)
            if who in other or who not in mine:
                raise InputError(f"mocap benchmark sequence {sequence.name} ({sequence.split}): participant {who}")


def usable_sequences(folder) -> list[MocapSequence]:
    """The sequences whose every actor's trials ``folder`` holds."""
    return [s for s in SEQUENCES if all(actor_trials(a, folder) for a in s.actors)]


def place_actors(sequence: MocapSequence, folder, duration_s: float) -> list:
    """The sequence's `planner.io.synth.recorded_people.PlacedPerson`s over ``duration_s`` at
    `RATE_HZ` (module docstrings: chaining, placement)."""

    people = []
    for actor in sequence.actors:
        trials = actor_trials(actor, folder)
        if actor.kind == "handover":
            handover = load_kth_handover(trials[0].path).resampled(RATE_HZ)
            pair = []
            for tracks in (handover.giver, handover.taker):
                chain = rp.chain_trials([_in_person_frame(tracks)], duration_s, lead_s=HANDOVER_LEAD_S)
                pair.append(
                    rp.unplaced_person(
                        tracks.participant, tracks.source, chain.joints, rp.height_of(tracks), tracks.sides, chain.parts
                    )
                )
            corner = actor.station or "near"
            people += rp.place_handover(pair[0], pair[1], rp.CORNERS[corner], corner)
            continue
        tracks = [load_mocap_trial(t, LEGO_RATE_HZ).resampled(RATE_HZ) for t in trials]
        sheet = read_ue_adl_participants(folder.participant_sheet) if folder.participant_sheet else {}
        height = rp.height_of(tracks[0], sheet[actor.who].height_m if actor.who in sheet else None)
        chain = rp.chain_trials([_in_person_frame(t) for t in tracks], duration_s)
        person = rp.unplaced_person(actor.who, tracks[0].source, chain.joints, height, tracks[0].sides, chain.parts)
        people.append(rp.place_at_station(person, rp.STATIONS[actor.station]))
    return people


def _in_person_frame(tracks):

    return replace(tracks, joints=person_frame(tracks))


# ---------------------------------------------------------------- the cell and the fast path


def base_spec(name: str = "mocap"):
    """The datasets' workcell as a `planner.io.synth.synth_spec.SynthSpec` (four corner Kinect
    V2 aimed at the target, the default noise, the parked UR10), no obstacles, its target the
    people's workpiece (`planner.io.synth.recorded_people.MOCAP_TARGET`)."""

    keyframe = {"description": "the workcell", "obstacles": []}
    spec = {
        "schema": SEQUENCE_SPEC_SCHEMA,
        "name": name,
        "description": "recorded people",
        "seed": SEED,
        "target": list(rp.MOCAP_TARGET),
        "keyframes": [{"key": "a", **keyframe}, {"key": "b", **keyframe}],
    }
    return parse_sequence_spec(spec, f"<mocap benchmark {name}>").base


def read_pixels(planner) -> dict[str, np.ndarray]:
    """Sensor name → (H, W) bool: the pixels the live planner reads (module docstring)."""
    cell = planner.cell
    out = {}
    for sensor in cell.scene.sensors:
        mask = np.zeros(sensor.height * sensor.width, dtype=bool)
        lookup = cell.cone.sensors.get(sensor.name)
        if lookup is not None:
            mask[lookup.voxel_pixel] = True
            mask[lookup.ray_pixel] = True
        for region in (cell.watch, cell.sweep_region):
            if sensor.name in region.sensors:
                mask[region.sensors[sensor.name].pixel] = True
        out[sensor.name] = mask.reshape(sensor.height, sensor.width)
    return out


class FastRenderer:
    """The fixed part of rendering a frame, built once: the cell's scene and live planner, the
    fixed workcell + parked UR10 ray-casting scene, the pixels read, the UR10's joints."""

    def __init__(self):

        self.spec = base_spec()
        spec = self.spec
        meshes = [primitive_mesh(p) for _, p in workcell_primitives(spec.target)]
        meshes += robot_meshes(spec.mount, spec.target, spec.robot.park_height)
        self.fixed = make_raycaster(meshes)
        self.arm_joints = np.asarray(parked_joints(spec.mount, spec.target, spec.robot.park_height), dtype=np.float64)
        self.scene = spec_scene(spec)
        self.planner = LivePlanner(self.scene)
        self.pixels = read_pixels(self.planner)
        self.subsets = {name: pixel_subset(mask) for name, mask in self.pixels.items()}

    def depths(self, people, frame: int, pixels: bool = True, meshes: bool = False) -> dict[str, np.ndarray]:
        """Sensor name → (H, W) uint16 mm of frame ``frame`` with ``people`` (a list of primitive
        lists, one per person), only the read pixels (``pixels``) or the whole image. The people
        are exact capsules (`planner.io.synth.capsule_caster`), or with ``meshes`` the datasets'
        meshes of them (`planner.io.synth.primitives.primitive_mesh`; that scene asked only for
        the rays within a person's bounding box)."""

        bounds = None
        if meshes:
            moving = make_raycaster([primitive_mesh(p) for parts in people for p in parts])
            boxes = []
            for parts in people:
                ends = np.array([primitive_bounds(p) for p in parts])  # (P, 2, 3)
                boxes.append((ends[:, 0].min(axis=0), ends[:, 1].max(axis=0)))
            bounds = [None, boxes]
        else:
            moving = CapsuleScene.of_primitives([p for parts in people for p in parts])
        out = {}
        for k, sensor in enumerate(self.spec.sensors):
            rng = np.random.default_rng([self.spec.seed, int(frame), k])
            subset = self.subsets[sensor.name] if pixels else None
            casters = [self.fixed, moving]
            out[sensor.name] = ray_cast_depth(casters, sensor, self.spec.noise, rng, subset, bounds).depth_mm()
        return out

    def occupancy(self, depths: dict[str, np.ndarray], stamp: float):

        return self.planner.occupancy(SensorFrame(stamp, depths, arm_joints=self.arm_joints))


def code_id() -> str:
    """The code the cache depends on: the simulator's (`generator_id`), the recorded people's
    (`RECORDED_PEOPLE_MODULES`), the mocap loaders, this module and the live planner's
    perception and core (AST digests, docstrings aside)."""

    planner = Path(__file__).resolve().parents[1]
    paths = [
        *(planner / "io" / "synth" / name for name in RECORDED_PEOPLE_MODULES),
        *sorted((planner / "io" / "mocap").glob("*.py")),
        Path(__file__).resolve(),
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


_RENDERER: list[FastRenderer] = []


def renderer() -> FastRenderer:
    """The process's `FastRenderer` (built on first use)."""
    if not _RENDERER:
        _RENDERER.append(FastRenderer())
    return _RENDERER[0]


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
        jobs = []
        for sequence, path in paths:
            digest = sequence_digest(sequence, mocap, duration_s)
            record = read_record(path)
            if record is None or record.get("digest") != digest or record.get("code") != code:
                jobs.append((sequence, str(mocap.root), str(path), float(duration_s), digest, code))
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


def run_mocap_benchmark(
    folder: Path,
    mocap_dir=None,
    policies=None,
    settings=None,
    progress: Progress | None = None,
    duration_s: float = DURATION_S,
) -> tuple[list[dict], list[dict]]:
    """Build (once, cached) and track every sequence from `STARTS` under each policy: (rows, one
    per (sequence, start, policy): `planner.tracking.policies.Run.metrics` with ``sequence``,
    ``split``, ``held_out``, ``participants``, ``duration_s`` and ``run_s``; the sequences'
    records)."""

    paths = ensure_built(Path(folder), mocap_dir, duration_s, progress)
    rows, records = [], []
    for i, (sequence, path) in enumerate(paths):
        if progress:
            progress(f"sequence {sequence.name} ({i + 1} of {len(paths)})", i / len(paths))
        frames, occupancy, record = load_sequence_cache(path)
        records.append({k: record[k] for k in ("name", "split", "participants", "duration_s", "n_frames", "people")})
        for start in STARTS:
            for policy in policies or POLICIES:
                clock = time.perf_counter()
                row = run_policy(policy, frames, start - 1, settings or PolicySettings(), occupancy).metrics()
                rows.append(
                    {
                        "sequence": sequence.name,
                        "split": sequence.split,
                        "held_out": sequence.split == "held-out",
                        "participants": record["participants"],
                        "duration_s": record["duration_s"],
                        **row,
                        "run_s": time.perf_counter() - clock,
                    }
                )
    return rows, records
