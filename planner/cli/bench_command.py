"""`dnbv bench`: the speed benchmarks of benchmarks/run.py."""

from __future__ import annotations

from planner.base.checkout import load_benchmark


def command_bench(args) -> int:
    return load_benchmark("run").main(quick=args.quick, as_json=args.json)


def add_parser(sub) -> None:
    """Register the command's parser(s) on ``sub`` (the subcommands of `dnbv`)."""
    bench = sub.add_parser("bench", help="print the speed benchmarks (medians)")
    bench.add_argument("--quick", action="store_true", help="fewer repeats")
    bench.add_argument(
        "--json",
        action="store_true",
        help="the live planner's figures as one JSON object (frame_ms, raycast_ms, "
        "octomap_ms, open3d_tsdf_ms, agreement_views, ...)",
    )
    bench.set_defaults(run=command_bench)
