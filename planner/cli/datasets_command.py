"""`dnbv datasets build|list` and `dnbv label rule`."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from planner.base.errors import InputError
from planner.base.progress import ProgressBar
from planner.base.validate import cli_integer
from planner.cli.options import CommandParser
from planner.core.decision import view_ranges


def command_datasets(args) -> int:
    import time

    from planner.io import dataset_build, dataset_paths, datasets

    directory = Path(args.dir) if args.dir else None
    if not dataset_paths.list_scenes(directory) and not dataset_paths.list_sequences(directory):
        raise InputError(
            f"{dataset_paths.resolve_dataset_dir(directory) / 'specs'}: "
            "no scene or sequence specs (*.toml, *.json) found"
        )
    if args.action == "build":
        if args.workers is not None and args.workers < 1:
            raise InputError(f"--workers: expected an integer ≥ 1, got {args.workers}")
        started = time.perf_counter()
        with ProgressBar("datasets") as bar:
            dataset_build.build_all(directory, progress=bar, force=args.force, workers=args.workers)
        print(
            f"datasets in {dataset_paths.generated_dir(directory)}: {time.perf_counter() - started:.1f} s, "
            f"{datasets.generated_size(directory) / 1e6:.1f} MB generated"
        )
        return 0
    rows = datasets.dataset_summary(directory)
    if args.json:
        print(json.dumps(rows))
        return 0
    for row in rows:
        if row["status"] == "invalid":
            print(f"{row['name']:<9} invalid  {row['error']}")
            continue
        if row["kind"] == "sequence":
            detail = (
                f"{row.get('n_frames', '?')} frames, keyframes {row.get('keyframes', '?')}, starts "
                f"{row.get('starts', '?')}"
                if "n_frames" in row
                else ""
            )
        else:
            occluded = row.get("occluded")
            detail = "" if occluded is None else f"occluded {view_ranges(occluded) or 'none'}"
        problems = row.get("intent_problems")
        if isinstance(problems, dict):
            problems = [f"({k}) {p}" for k, ps in problems.items() for p in ps]
        flag = f"  INTENT: {'; '.join(problems)}" if problems else ""
        print(f"{row['name']:<9} {row['kind']:<9} {row['status']:<8} {row['description']}")
        if detail or flag:
            print(f"{'':<9} {detail}{flag}")
    return 0


def command_label(args) -> int:
    from planner.io.rule_labelling import make_rule_labels
    from planner.learning import labels

    directory = Path(args.dir) if args.dir else None
    output = (
        Path(args.output)
        if args.output
        else (labels.RULE_LABELS_PATH if directory is None else directory / "labels" / "rule.json")
    )
    if not args.check:
        from planner.base.checked_files import check_output_place

        check_output_place(output, "--output")  # before the (slow) labelling, and before any write
    with ProgressBar("rule labels") as bar:
        made = make_rule_labels(directory, progress=bar)
    stats = labels.label_statistics(made)
    summary = f"{stats['labels']} labels over {stats['scenes']} scenes: {stats['stays']} stay, {stats['moves']} move"
    if args.check:
        differences = labels.same_labels(labels.read_labels(output), made)
        if differences:
            print(
                f"{output}: {len(differences)} labels differ from the rule on the current data, e.g. "
                f"{'; '.join(differences[:5])}",
                file=sys.stderr,
            )
            return 1
        print(f"{output}: up to date ({summary})")
        return 0
    labels.write_labels(output, made)
    print(f"{output}: {summary}")
    return 0


def add_parser(sub) -> None:
    """Register the command's parser(s) on ``sub`` (the subcommands of `dnbv`)."""
    ds = sub.add_parser("datasets", help="the eight scenes and the dynamic sequence: build, list")
    ds_actions = ds.add_subparsers(dest="action", required=True, parser_class=CommandParser)
    ds_build = ds_actions.add_parser(
        "build", help="simulate the missing or stale scenes and sequences (all with --force)"
    )
    ds_build.add_argument("--force", action="store_true", help="rebuild everything")
    ds_build.add_argument("--workers", type=cli_integer, help="worker processes (default: min(2, cores))")
    ds_list = ds_actions.add_parser("list", help="scenes and sequences, their status and occluded views (m0 = 3)")
    ds_list.add_argument("--json", action="store_true", help="print one JSON list")
    for p in (ds_build, ds_list):
        p.add_argument("--dir", help="dataset folder (default: <repo>/datasets)")
    ds.set_defaults(run=command_datasets)

    label = sub.add_parser("label", help="supervisor labels: 'rule' makes the shipped rule labels")
    label_actions = label.add_subparsers(dest="action", required=True, parser_class=CommandParser)
    rule = label_actions.add_parser(
        "rule", help="label every reachable start of every scene by the rule (planner.learning.labels)"
    )
    rule.add_argument("--output", help="label file to write (default: <dataset folder>/labels/rule.json)")
    rule.add_argument("--check", action="store_true", help="only compare with the file; exit 1 if they differ")
    rule.add_argument("--dir", help="dataset folder (default: <repo>/datasets)")
    label.set_defaults(run=command_label)
