"""Tune the tracking policies' settings on the benchmark's tuning seeds only (issue 11).

    python benchmarks/tune_tracking.py [--seeds 0,1,…] [--benchmark-dir DIR]

Loads each tuning sequence once (frames, occluding voxels), then runs `hysteresis` and
`predictive` over a small grid of their settings, from every start, and prints per setting the
mean occluded fraction, moves, path, transit frames and collisions beside `paper`'s and
`oracle`'s. The pick: the fewest occluded frames among the settings with no more moves than
`paper` (ties: fewer moves); if none has (said so), the least of the oracle's own cost, occluded
frames + ``move_penalty`` (3) × moves per run. The held-out seeds
(`planner.io.benchmark_scenes.HELD_OUT`) are refused: their figures come from
`dnbv track --benchmark` with the defaults, never from here. The defaults of
`planner.tracking.policies.PolicySettings` are among this script's best (docs/method-notes.md).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner.io.benchmark_scenes import SEEDS, benchmark_sequence, held_out, summarise  # noqa: E402
from planner.tracking.policies import PolicySettings, run_policy  # noqa: E402

HYSTERESIS_GRID = {"dwell_s": (0.5, 1.0), "margin": (0.05, 0.2)}
# hazard_threshold 1.01: the hazard never fires (the fronts alone: `PolicySettings.hazard` None acts so)
PREDICTIVE_GRID = {"hazard_threshold": (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 1.01), "threat_voxels": (8, 16)}


def load(folder: Path, seeds) -> list[tuple]:
    """Per seed (frames, occluders, 0-based starts), each built once (cached on disk like the datasets)."""
    return [benchmark_sequence(folder, seed) for seed in seeds]


def score(loaded, policy: str, settings: PolicySettings) -> dict:
    rows = [
        {"held_out": False, **run_policy(policy, frames, start, settings, occluders).metrics()}
        for frames, occluders, starts in loaded
        for start in starts
    ]
    (summary,) = summarise(rows)  # the benchmark's own means (one split, one policy)
    return {
        "occluded": summary["occluded_fraction"],
        "moves": summary["moves"],
        "path_m": summary["path_m"],
        "transit": summary["transit_frames"],
        "collisions": summary["collisions"],
        "plan_ms": summary["plan_ms_per_frame"],
    }


def oracle_cost(s: dict, frames_per_run: float, settings: PolicySettings) -> float:
    """Occluded frames + λ · moves per run (λ = ``move_penalty``: what the oracle minimises)."""
    return s["occluded"] * frames_per_run + settings.move_penalty * s["moves"]


def grid(values: dict) -> list[dict]:
    return [dict(zip(values, combo, strict=True)) for combo in itertools.product(*values.values())]


def line(name: str, s: dict) -> str:
    return (
        f"  {name:<44} {100 * s['occluded']:6.2f}%  {s['moves']:5.2f}  {s['path_m']:6.2f}  "
        f"{s['transit']:6.1f}  {s['collisions']:3d}  {s['plan_ms']:6.2f}"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", help="tuning seeds (default: all but the held-out)")
    parser.add_argument("--benchmark-dir", default=str(ROOT / "datasets" / "benchmark"))
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else [s for s in SEEDS if not held_out(s)]
    if any(held_out(s) for s in seeds):
        parser.error("held-out seeds are never tuned on")
    started = time.perf_counter()
    loaded = load(Path(args.benchmark_dir), seeds)
    print(f"{len(seeds)} tuning seeds loaded in {time.perf_counter() - started:.0f} s")
    print(f"  {'policy / setting':<44} {'occl.':>7}  {'moves':>5}  {'path':>6}  {'trans.':>6}  col  {'ms':>6}")
    base = PolicySettings()
    frames_per_run = sum(len(frames.frames) for frames, _, _ in loaded) / max(len(loaded), 1)
    reference = {p: score(loaded, p, base) for p in ("paper", "oracle")}
    for p, s in reference.items():
        print(line(p, s))
    picks = {}
    for policy, values in (("hysteresis", HYSTERESIS_GRID), ("predictive", PREDICTIVE_GRID)):
        results = []
        for setting in grid(values):
            s = score(loaded, policy, replace(base, **setting))
            results.append((setting, s))
            print(line(f"{policy} {setting}", s), flush=True)
        allowed = [r for r in results if r[1]["moves"] <= reference["paper"]["moves"] + 1e-9]
        if allowed:
            picks[policy] = min(allowed, key=lambda r: (r[1]["occluded"], r[1]["moves"]))
        else:  # the oracle's own cost: occluded frames + move_penalty per move
            print(f"  ({policy}: no setting has no more moves than paper; the pick has the least oracle cost)")
            picks[policy] = min(results, key=lambda r: (oracle_cost(r[1], frames_per_run, base), r[1]["moves"]))
    print("picks (fewest occluded frames with no more moves than paper, on the tuning seeds):")
    for policy, (setting, s) in picks.items():
        print(line(f"{policy} {setting}", s))
    print(f"done in {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
