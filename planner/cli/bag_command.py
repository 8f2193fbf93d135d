"""`dnbv import-bag`: a ROS 1 / ROS 2 recording as a sequence folder."""

from __future__ import annotations

import sys
from pathlib import Path

from planner.base.errors import InputError
from planner.base.progress import ProgressBar
from planner.cli.options import add_bag_options, open_bag_argument


def command_import_bag(args) -> int:
    from planner.io.ros import bag_importer

    out = Path(args.out)
    if out.exists() and not args.force:
        raise InputError(f"{out}: already exists (use --force to replace it)")
    sequence = open_bag_argument(args, notes=False)  # the import's summary says them
    source = sequence.source
    with ProgressBar("frames") as bar:
        summary = bag_importer.import_bag(source, out, sequence.cell, progress=bar, force=args.force)
    for warning in summary["warnings"]:
        print(f"dnbv: note: {warning}", file=sys.stderr)
    print(
        f"{out}: {summary['written']} frames at {summary['rate_hz']:g} Hz from {source.path.name} "
        f"({', '.join(summary['sensors'])}; {summary['held_frames']} frames held a sensor's last data: "
        f"{summary['dropped']} dropped and {summary['stale']} stale sensor frames; {summary['skipped']} frames "
        "skipped: no point in the workcell)"
    )
    return 0


def add_parser(sub) -> None:
    """Register the command's parser(s) on ``sub`` (the subcommands of `dnbv`)."""
    imp = sub.add_parser(
        "import-bag", help="a ROS 1 / ROS 2 bag of the cell's sensors as a sequence folder (frames at a fixed rate)"
    )
    imp.add_argument("bag", help="ROS 1 .bag file, or ROS 2 bag (folder, .db3 or .mcap file)")
    imp.add_argument("out", help="sequence folder to write (frame_NNNN/scene.json, sequence.json)")
    add_bag_options(imp)
    imp.add_argument("--force", action="store_true", help="replace OUT if it exists")
    imp.set_defaults(run=command_import_bag)
