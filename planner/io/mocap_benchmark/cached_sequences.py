"""The built sequences of the recorded people's benchmark as the app and the report show them.

`cache_status` says which of the benchmark's caches (`planner.io.mocap_benchmark.sequence_cache`)
are built and current, without building any; `CachedSequence` is one built sequence read back:
its frames' counts and occupancy as cached, its people as their capsules at every frame
(`planner.io.synth.recorded_people.person_capsules`, placed again from the recordings exactly as
the build placed them: the cache's digest is checked), and the policies run through it as
`dnbv track --benchmark mocap` runs them (`run_policies`, predictive with `HISTORY_S`).
`sequence_timelines` runs every built sequence from one start each, for `dnbv report`.

Reading only: nothing here is part of the caches' id (`sequence_cache.BUILD_MODULES`), so
editing this module never rebuilds a cache.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from planner.base.checkout import DATASETS_DIR
from planner.base.errors import InputError
from planner.cell.scene_spec import Scene, sequence_frame_name
from planner.core.decision import Frame
from planner.io.dataset_paths import generated_dir
from planner.io.mocap import find_mocap
from planner.io.mocap_benchmark.benchmark_runs import HISTORY_S
from planner.io.mocap_benchmark.sequence_cache import code_id, load_sequence_cache, read_record, sequence_digest
from planner.io.mocap_benchmark.sequences import STARTS, MocapSequence, place_actors, usable_sequences
from planner.io.synth.recorded_people import person_capsules
from planner.tracking.policies import POLICIES, PolicySettings, Run, run_policy

#: the benchmark's folder by default (`dnbv track --benchmark mocap`): caches in its generated/
DEFAULT_FOLDER = DATASETS_DIR / "benchmark-mocap"
Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class CacheStatus:
    """One sequence's cache: ``state`` "built" (readable, of this code and these recordings),
    "stale" (of other code or recordings: `dnbv track --benchmark mocap` rebuilds it) or
    "missing"; ``record`` its build record where readable."""

    sequence: MocapSequence
    path: Path
    state: str
    record: dict | None = None


def cache_status(folder: Path | str | None = None, mocap_dir=None) -> list[CacheStatus]:
    """Every usable sequence's cache in ``folder``/generated (default `DEFAULT_FOLDER`), in
    `SEQUENCES` order, checked as `ensure_built` checks it (the code's id, the digest of the
    sequence and its recordings) and never built. InputError where the recordings'
    folder ``mocap_dir`` (default ../shared/mocap) is not there."""

    folder = Path(folder) if folder is not None else DEFAULT_FOLDER
    mocap = find_mocap(mocap_dir)
    out_dir = generated_dir(folder)
    code = None
    statuses = []
    for sequence in usable_sequences(mocap):
        path = out_dir / f"{sequence.name}.npz"
        record = read_record(path) if path.is_file() else None
        if record is None:
            statuses.append(CacheStatus(sequence, path, "missing"))
            continue
        code = code if code is not None else code_id()
        current = record.get("code") == code and record.get("digest") == sequence_digest(
            sequence, mocap, float(record.get("duration_s", 0.0))
        )
        statuses.append(CacheStatus(sequence, path, "built" if current else "stale", record))
    return statuses


def status_line(statuses: Sequence[CacheStatus], folder: Path | str | None = None) -> str:
    """One line on what is built: "12 of 12 built in …", or which are stale or missing and how to
    build them."""
    folder = Path(folder) if folder is not None else DEFAULT_FOLDER
    built = [s for s in statuses if s.state == "built"]
    stale = [s.sequence.name for s in statuses if s.state == "stale"]
    missing = [s.sequence.name for s in statuses if s.state == "missing"]
    line = f"{len(built)} of {len(statuses)} recorded people's sequences built in {folder}/generated"
    if stale:
        line += f"; stale: {', '.join(stale)}"
    if missing:
        line += f"; not built: {', '.join(missing) if len(missing) < len(statuses) else 'all'}"
    if stale or missing:
        line += " (`dnbv track --benchmark mocap` builds them, about 25 minutes for all)"
    return line


class CachedSequence:
    """A built sequence of the benchmark read back (`load_sequence_cache`) with its people.

    The app's sequence (`dnbv_viz.sources`): ``name``, ``n_frames``, ``rate_hz``, ``keyframes``
    (none), ``starts`` (`STARTS` where reachable, 1-based), ``cell`` (the cell's Scene) and
    ``frame(k)`` (the cell's Scene, no clouds: the cache keeps none); and what a cache adds:
    ``cached_frame(k)`` (the planner's frame from the cached counts), ``occupancy`` (the cached
    `planner.tracking.arm_stepper.Occupancy`), ``people(k)`` (the capsules at frame k),
    ``policy_settings`` and ``run_policies``. InputError where the recordings no longer give
    the people the cache was built with (its digest)."""

    def __init__(self, sequence: MocapSequence, path: Path | str, mocap_dir=None):
        path = Path(path)
        frames, occupancy, record = load_sequence_cache(path)
        mocap = find_mocap(mocap_dir)
        duration = float(record["duration_s"])
        if record.get("digest") != sequence_digest(sequence, mocap, duration):
            raise InputError(
                f"{path}: built from other recordings or another definition of {sequence.name} "
                "(`dnbv track --benchmark mocap` rebuilds it)"
            )
        people = place_actors(sequence, mocap, duration)
        self.capsules = [person_capsules(p) for p in people]
        self.name = sequence.name
        self.sequence = sequence
        self.path = path
        self.record = record
        self.split = sequence.split
        self.participants = tuple(record["participants"])
        self.frames = frames
        self.occupancy = occupancy
        self.n_frames = len(frames.frames)
        if any(len(c[0]) < self.n_frames for c in self.capsules):
            raise InputError(f"{path}: its people have fewer frames than its {self.n_frames} counts")
        self.rate_hz = float(frames.rate_hz)
        self.keyframes: dict = {}
        reachable = frames.frames[0].kinematics.reachable
        self.starts = tuple(s for s in STARTS if s <= len(reachable) and reachable[s - 1]) or (
            int(np.flatnonzero(reachable)[0]) + 1,
        )
        self.cell: Scene = frames.frames[0].scene
        where = ", ".join(f"{p['participant']} at {p['where']}" for p in record.get("people", []))
        self.description = (
            f"recorded people ({self.split} split): {where}; the counts as cached ({path.name}), "
            "the people as their capsules"
        )

    def frame(self, k: int) -> Scene:
        """Frame k's Scene: the cell without clouds (the cache holds the counts, not the images)."""
        return replace(self.cell, name=sequence_frame_name(self.name, self._index(k)), clouds=())

    def cached_frame(self, k: int) -> Frame:
        """Frame k as the planner decides on it: the cell's frame of the cached counts."""
        return self.frames.frames[self._index(k)]

    def people(self, k: int) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]], ...]:
        """Per person at frame k: (starts (C, 3), ends (C, 3), radii (C,), names (C,)), world m —
        the capsules the frame was rendered with (the head a sphere: start = end)."""
        k = self._index(k)
        return tuple((s[k], e[k], r, names) for s, e, r, names in self.capsules)

    def policy_settings(self, **changes) -> PolicySettings:
        """The policies' settings on this benchmark (`dnbv track --benchmark mocap`): predictive's
        occlusion history `HISTORY_S`, with ``changes`` (weights, m0, …)."""
        return PolicySettings(**{"history_s": HISTORY_S, **changes})

    def run_policies(
        self, start0: int, policies: Sequence[str] = POLICIES, settings: PolicySettings | None = None
    ) -> dict[str, Run]:
        """{policy: Run} from the 0-based ``start0`` through every frame, with the cached occupancy."""
        settings = settings or self.policy_settings()
        return {p: run_policy(p, self.frames, int(start0), settings, self.occupancy) for p in policies}

    def _index(self, k: int) -> int:
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < self.n_frames:
            raise InputError(f"sequence {self.name}: frame {k!r}: expected an index in 0..{self.n_frames - 1}")
        return int(k)


@dataclass(frozen=True)
class SequenceTimelines:
    """`sequence_timelines`' answer: per built sequence (name) its split, the start (0-based) and
    {policy: Run}; ``note``: one line on what is built (`status_line`); ``seconds``: the runs' time."""

    runs: dict[str, tuple[str, int, dict[str, Run]]]
    note: str
    seconds: float
    rate_hz: float = 30.0


def sequence_timelines(
    folder: Path | str | None = None,
    mocap_dir=None,
    policies: Sequence[str] = POLICIES,
    settings: PolicySettings | None = None,
    progress: Progress | None = None,
) -> SequenceTimelines:
    """Every built (current) sequence of ``folder`` run by each policy from one start, the first
    reachable of `STARTS` (view 11): the report's per-sequence timelines. Builds nothing; what
    is stale or missing is named in ``note``."""

    statuses = cache_status(folder, mocap_dir)
    built = [s for s in statuses if s.state == "built"]
    started = time.perf_counter()
    runs: dict[str, tuple[str, int, dict[str, Run]]] = {}
    rate = 30.0
    for i, status in enumerate(built):
        if progress:
            progress(f"{status.sequence.name} ({i + 1} of {len(built)})", i / max(len(built), 1))
        sequence = CachedSequence(status.sequence, status.path, mocap_dir)
        start0 = sequence.starts[0] - 1
        chosen = settings or sequence.policy_settings()
        runs[sequence.name] = (sequence.split, start0, sequence.run_policies(start0, policies, chosen))
        rate = sequence.rate_hz
    return SequenceTimelines(runs, status_line(statuses, folder), time.perf_counter() - started, rate)
