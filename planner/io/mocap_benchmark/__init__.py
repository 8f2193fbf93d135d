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

The package by job: `sequences` (the sequences, the split, placing their people),
`fast_renderer` (the cell and the fast path of rendering a frame), `sequence_cache` (building,
checking and reading the per-sequence caches; `code_id` covers these three modules only) and
`benchmark_runs` (running the policies on them) and `cached_sequences` (the built sequences read back
with their people, for the app and the report); editing those two never rebuilds a cache.
"""

from planner.io.mocap_benchmark.benchmark_runs import HISTORY_S, run_mocap_benchmark
from planner.io.mocap_benchmark.cached_sequences import (
    DEFAULT_FOLDER,
    CachedSequence,
    CacheStatus,
    SequenceTimelines,
    cache_status,
    sequence_timelines,
    status_line,
)
from planner.io.mocap_benchmark.fast_renderer import FastRenderer, base_spec, read_pixels, renderer
from planner.io.mocap_benchmark.sequence_cache import (
    code_id,
    ensure_built,
    load_sequence_cache,
    read_record,
    sequence_digest,
)
from planner.io.mocap_benchmark.sequences import (
    DURATION_S,
    HELD_OUT,
    RATE_HZ,
    SEQUENCES,
    STARTS,
    TUNING,
    Actor,
    MocapSequence,
    check_split,
    participants_of,
    place_actors,
    usable_sequences,
)

__all__ = [
    "DEFAULT_FOLDER",
    "DURATION_S",
    "HELD_OUT",
    "HISTORY_S",
    "RATE_HZ",
    "SEQUENCES",
    "STARTS",
    "TUNING",
    "SequenceTimelines",
    "Actor",
    "CacheStatus",
    "CachedSequence",
    "FastRenderer",
    "MocapSequence",
    "base_spec",
    "cache_status",
    "check_split",
    "code_id",
    "ensure_built",
    "load_sequence_cache",
    "participants_of",
    "place_actors",
    "read_pixels",
    "read_record",
    "renderer",
    "run_mocap_benchmark",
    "sequence_digest",
    "sequence_timelines",
    "status_line",
    "usable_sequences",
]
