"""Running the tracking policies on the recorded people's benchmark (`run_mocap_benchmark`):
every cached sequence (`planner.io.mocap_benchmark.sequence_cache`) from each of `STARTS` under
each policy. Nothing here is part of a cache's id: changing how the policies run never rebuilds
the caches."""

from __future__ import annotations

import time
from pathlib import Path

from planner.io.mocap_benchmark.sequence_cache import Progress, ensure_built, load_sequence_cache
from planner.io.mocap_benchmark.sequences import DURATION_S, STARTS
from planner.tracking.policies import POLICIES, PolicySettings, run_policy

#: s, predictive's per-view occlusion history on this benchmark (`PolicySettings.history_s`;
#: `dnbv track --history`): chosen on the tuning split (any memory of 10–60 s and horizon of
#: 1–6 s gave the same runs there: 152 → 139 occluded frames over 18 runs, 15 → 13 moves), then
#: kept for the held-out one (100 → 92, 13 → 12 moves). The random benchmark keeps it off.
HISTORY_S = 30.0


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
