"""How much warning the tracking needs (issue 11): a policy told the truth a given lead ahead.

    python benchmarks/prediction_lead.py [--seeds 0,1,…] [--leads 0,3,6,10,15] [--accel FACTOR]
                                         [--benchmark-dir DIR]
    python benchmarks/prediction_lead.py --benchmark mocap [--leads 0,6,15,30,60] [--mocap-dir DIR]

For each lead L (frames), the *told* policy moves, in the simulation of `planner.tracking.policies`, only
when its held view will truly be occluded within the next L frames, and then to the view — of all
the reachable ones — with the fewest truly occluded frames over the move's transit and a settle
window after it (``--settle`` frames). Its occluded fraction against L is the most any predictor
with that much warning could give a policy that moves only when threatened; L = 0 is the paper's
reaction with a perfect choice of where to go. Tuning seeds only (the held-out are refused), with
`paper`, `predictive` and `oracle` beside it. ``--accel`` scales the UR10's assumed joint
accelerations (`planner.cell.motion_timing.JointLimits.scaled`): how the figures move with a faster arm.
Prints a table (medians are not needed: nothing is timed).

``--benchmark mocap``: the recorded people's benchmark (issue 22), its tuning sequences only (the
held-out participants are never read), from its three starts, predictive with its occlusion
history (`planner.io.mocap_benchmark.HISTORY_S`): how much a predictor that sees further ahead —
a stroke model's end point and time of a reach, say — could give on real motion at most.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner.cell.motion_timing import UR10_LIMITS  # noqa: E402
from planner.core.decision import occluded_views  # noqa: E402
from planner.io.benchmark_scenes import SEEDS, benchmark_sequence, held_out  # noqa: E402
from planner.tracking.arm_stepper import transits_for  # noqa: E402
from planner.tracking.policies import PolicySettings, run_policy, simulate  # noqa: E402


def mocap_tuning(folder: Path, mocap_dir) -> list[tuple]:
    """(frames, occupancy, 0-based starts) of the mocap benchmark's tuning sequences (built once,
    cached; the held-out ones are not loaded)."""
    from planner.io import mocap_benchmark as mb

    return [
        (*mb.load_sequence_cache(path)[:2], [s - 1 for s in mb.STARTS])
        for sequence, path in mb.ensure_built(folder, mocap_dir)
        if sequence.split != "held-out"
    ]


def told_chooser(frames, settings: PolicySettings, lead: int, settle: int):
    """The policy told the truth ``lead`` frames ahead (module docstring)."""
    occluded = np.array([occluded_views(f, settings.m0) for f in frames.frames])
    n_frames = len(occluded)
    transits = transits_for(frames, settings.limits)
    reachable = np.flatnonzero(frames.frames[0].kinematics.reachable)

    def lost_frames(k: int, held: int, view: int) -> int:
        facets = transits.move(held, view).facets if view != held else np.array([held])
        on = np.concatenate([facets, np.full(settle, view)])
        return int(occluded[np.minimum(k + np.arange(len(on)), n_frames - 1), on].sum())

    def choose(k: int, held: int, rested: float) -> int:
        if not occluded[k : k + 1 + lead, held].any():
            return held
        costs = {int(v): lost_frames(k, held, int(v)) for v in reachable}
        return min(costs, key=lambda v: (costs[v], v != held))

    return choose


def print_row(label: str, runs: list[dict]) -> None:
    """One line: the mean occluded share, and the sums over the runs of occluded frames, moves,
    collisions and transit contacts."""
    total = {key: sum(r[key] for r in runs) for key in ("occluded_frames", "moves", "collisions", "transit_contacts")}
    print(
        f"{label:<22} {100 * np.mean([r['occluded_fraction'] for r in runs]):>8.2f}% {total['occluded_frames']:>7} "
        f"{total['moves']:>6} {total['collisions']:>10} {total['transit_contacts']:>8}"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default=None, help="tuning seeds, e.g. 0,1,2 (default all of them)")
    parser.add_argument("--leads", default="0,3,6,10,15", help="leads in frames (30 Hz)")
    parser.add_argument("--settle", type=int, default=30, help="frames after the move counted (default 30)")
    parser.add_argument("--accel", type=float, default=1.0, help="× the assumed joint accelerations (default 1)")
    parser.add_argument("--benchmark-dir", default=None, help="the benchmark's folder (default datasets/…)")
    parser.add_argument("--benchmark", choices=("random", "mocap"), default="random")
    parser.add_argument("--mocap-dir", default=None, help="the motion-capture folder (default ../shared/mocap)")
    args = parser.parse_args(argv)
    if args.benchmark == "mocap" and args.seeds:
        print("prediction_lead: --seeds: only for the random benchmark", file=sys.stderr)
        return 2
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else [s for s in SEEDS if not held_out(s)]
    refused = [s for s in seeds if held_out(s) or s not in SEEDS]
    if refused:
        print(f"prediction_lead: seeds {refused}: held out or unknown (tuning seeds only)", file=sys.stderr)
        return 2
    leads = [int(x) for x in args.leads.split(",")]
    if not (args.accel > 0):
        print(f"prediction_lead: --accel {args.accel}: expected a factor > 0", file=sys.stderr)
        return 2
    settings = PolicySettings(limits=UR10_LIMITS.scaled(accel=args.accel))
    if args.benchmark == "mocap":
        from planner.io.mocap_benchmark import HISTORY_S

        loaded = mocap_tuning(Path(args.benchmark_dir or ROOT / "datasets" / "benchmark-mocap"), args.mocap_dir)
        settings = replace(settings, history_s=HISTORY_S)
        what = f"{len(loaded)} tuning sequences of the recorded people"
    else:
        loaded = [benchmark_sequence(Path(args.benchmark_dir or ROOT / "datasets" / "benchmark"), s) for s in seeds]
        what = f"{len(seeds)} tuning seeds"
    print(f"{what} × 3 starts; settle window {args.settle} frames; accelerations × {args.accel:g}")
    print(f"{'policy':<22} {'occluded':>9} {'frames':>7} {'moves':>6} {'collisions':>10} {'contacts':>8}")
    for policy in ("paper", "predictive", "oracle"):
        chosen = settings if policy == "predictive" else replace(settings, history_s=0.0)
        print_row(policy, [run_policy(policy, f, s, chosen, o).metrics() for f, o, starts in loaded for s in starts])
    for lead in leads:
        runs = [
            simulate(f, s, told_chooser(f, settings, lead, args.settle), settings, "told", o).metrics()
            for f, o, starts in loaded
            for s in starts
        ]
        print_row(f"told {lead} frames ahead", runs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
