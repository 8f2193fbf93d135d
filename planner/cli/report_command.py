"""`dnbv report`: the Markdown report with figures."""

from __future__ import annotations

import json
from pathlib import Path

from planner.base.checkout import REPO_DIR
from planner.base.progress import ProgressBar
from planner.cli.options import POLICY_NAMES, add_training_options, labels_argument, training_inputs


def write_report(args, frames, labels, label_path, dataset_dir) -> Path:
    import subprocess

    from planner.io import scene_inputs
    from planner.report import markdown_report as report

    modes = {"both": ("keyframes", "full"), "none": ()}.get(args.tracking, (args.tracking,))
    benchmark = None
    if getattr(args, "benchmark_results", None):
        from planner.report import tracking_report

        benchmark = tracking_report.read_benchmark(args.benchmark_results)  # before the long work
    sequences = {}
    for mode in modes:
        with ProgressBar(f"sequence {mode}") as bar:
            sequences[mode] = scene_inputs.load_sequence_frames(args.sequence, mode, dataset_dir, bar, args.labeller)
    runs = _report_policy_runs(args, sequences.get("full"), dataset_dir)
    mocap, mocap_note = _report_mocap_timelines(args)
    with ProgressBar("training") as bar:
        data = report.compute_report(
            frames,
            labels,
            label_path,
            args.m0,
            sequences,
            scene_inputs.known_scene_names(dataset_dir) | {f.scene.name for f in frames},
            bar,
            runs,
            benchmark,
            mocap,
            mocap_note,
        )
    root = REPO_DIR
    try:
        commit = (
            subprocess.run(
                ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10
            ).stdout.strip()
            or "unknown"
        )
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    inputs = {
        "scenes": ", ".join(f"{f.scene.name} ({f.scene.source})" for f in frames),
        "labels": (
            f"{label_path} (sha256 {data.label_info.get('sha256', '?')[:16]}…, {data.label_info.get('labels')} labels, "
            f"kind {data.label_info.get('kind', '?')})"
        )
        if label_path
        else "none",
        "sequence": f"{args.sequence}: "
        + ("; ".join(f"{m} {len(s.frame_indices)} frames" for m, s in sequences.items()) or "not tracked"),
        "m0": args.m0,
        "code": f"git {commit}",
    }
    with ProgressBar("figures") as bar:
        path = report.write_report(Path(getattr(args, "directory", None) or args.report), data, inputs, bar)
    return path


def _report_policy_runs(args, full, dataset_dir) -> dict:
    """The tracking policies through the full sequence from its starts, for the report (none
    without full-mode tracking or with --policy none)."""
    choice = getattr(args, "policy", None) or "none"
    if full is None or choice == "none":
        return {}
    from planner.io import datasets
    from planner.report import tracking_report
    from planner.tracking import policies

    names = policies.POLICIES if choice == "all" else (choice,)
    with ProgressBar("policies") as bar:
        bar("occluding voxels", 0.0)
        occluders = policies.occluding_voxels(datasets.load_sequence(args.sequence, dataset_dir), full.frame_indices)
        bar("policies", 0.5)
        return tracking_report.policy_runs(
            full, occluders, full.starts or (11, 3, 22), names, policies.PolicySettings(m0=args.m0)
        )


def _report_mocap_timelines(args):
    """(the recorded people's built sequences run from one start each, or None; one line on them):
    run with --mocap-timelines (--mocap-build builds the missing or stale caches first, about 25
    minutes for all); else the line says what is built and how to add them."""
    from planner.base.errors import InputError
    from planner.io import mocap_benchmark
    from planner.tracking import policies

    given = getattr(args, "mocap_benchmark_dir", None)  # `dnbv evaluate --report` has none of these options
    folder = Path(given) if given else mocap_benchmark.DEFAULT_FOLDER
    recordings, build = getattr(args, "mocap", None), getattr(args, "mocap_build", False)
    choice = getattr(args, "policy", None) or "none"
    try:
        if build:
            with ProgressBar("mocap benchmark build") as bar:
                mocap_benchmark.ensure_built(folder, recordings, progress=bar)
        statuses = mocap_benchmark.cache_status(folder, recordings)
    except InputError as error:
        return None, f"The recorded people's sequences: not shown ({error})."
    line = mocap_benchmark.status_line(statuses, folder)
    if not (getattr(args, "mocap_timelines", False) or build):
        return None, f"{line}; their per-sequence timelines: `dnbv report --mocap-timelines` (minutes)."
    if choice == "none":
        return None, f"{line}; no policy run (--policy none)."
    if not any(s.state == "built" for s in statuses):
        return None, f"{line}."
    names = policies.POLICIES if choice == "all" else (choice,)
    settings = policies.PolicySettings(m0=args.m0, history_s=mocap_benchmark.HISTORY_S)
    with ProgressBar("recorded people's sequences") as bar:
        return mocap_benchmark.sequence_timelines(folder, recordings, names, settings, bar), ""


def command_report(args) -> int:
    from planner.report.markdown_report import check_report_folder

    check_report_folder(args.directory)  # before the work, and before anything is written
    frames, dataset_dir = training_inputs(args)
    labels, label_path = labels_argument(args, dataset_dir, required=args.labels is not None)
    path = write_report(args, frames, labels, label_path, dataset_dir)
    if args.json:
        print(
            json.dumps(
                {
                    "report": str(path),
                    "results": str(path.parent / "results.json"),
                    "figures": sorted(str(p) for p in (path.parent / "figures").glob("*.png")),
                }
            )
        )
    else:
        print(path)
    return 0


def add_parser(sub) -> None:
    """Register the command's parser(s) on ``sub`` (the subcommands of `dnbv`)."""
    rep = sub.add_parser(
        "report", help="Markdown report with figures: α sweep, CV weights, disagreements, domes, tracking"
    )
    rep.add_argument("directory", help="output folder (report.md, results.json, figures/)")
    add_training_options(rep, "label file (default: the shipped rule labels, if present)")
    rep.add_argument("--sequence", default="dynamic", help="sequence to track (default 'dynamic')")
    rep.add_argument(
        "--tracking",
        choices=("keyframes", "full", "both", "none"),
        default="both",
        help="tracking modes to include (default both)",
    )
    rep.add_argument(
        "--policy",
        choices=("all", "none", *POLICY_NAMES),
        default="all",
        help="tracking policies through the full sequence, the arm in real time (default all; needs full tracking)",
    )
    rep.add_argument(
        "--benchmark-results",
        metavar="FILE",
        help="plot a `dnbv track --benchmark --json` output too (the benchmark takes minutes: run it apart)",
    )
    rep.add_argument(
        "--mocap-timelines",
        action="store_true",
        help="per-sequence policy timelines of the recorded people's benchmark, from its built caches "
        "(one start each; minutes: the policies run through every 30 s sequence)",
    )
    rep.add_argument(
        "--mocap-build",
        action="store_true",
        help="build the recorded people's missing or stale caches first (about 25 minutes for all), then "
        "--mocap-timelines",
    )
    rep.add_argument(
        "--mocap-benchmark-dir",
        metavar="DIR",
        help="the recorded people's benchmark folder, caches in DIR/generated (default datasets/benchmark-mocap)",
    )
    rep.add_argument("--mocap", metavar="DIR", help="the motion-capture recordings (default ../shared/mocap)")
    rep.set_defaults(run=command_report)
