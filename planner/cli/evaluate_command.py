"""`dnbv evaluate`: the planner against supervisor labels (Table 1), or two label files (κ)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from planner.base.errors import InputError
from planner.cli.options import (
    add_training_options,
    float_list,
    labels_argument,
    parse_weights,
    reading_argument,
    training_inputs,
    weights_or_fit,
)
from planner.cli.report_command import write_report


def command_label_agreement(args) -> int:
    """`dnbv evaluate --labels A --against B`: percent agreement and Cohen's κ of two label files
    (A defaults to the shipped rule labels); no scenes are loaded and no planner runs."""
    from planner.io import scene_inputs
    from planner.learning import evaluation

    for option, given in (
        ("--scenes", args.scenes),
        ("--weights", args.weights),
        ("--fit", args.fit),
        ("--report", args.report),
        ("--clean", args.clean),
    ):
        if given:
            raise InputError(f"{option}: not used with --against (it compares two label files, no planner)")
    dataset_dir = Path(args.dataset_dir) if args.dataset_dir else None
    labels_a, path_a = labels_argument(args, dataset_dir, required=True)
    labels_b, path_b = scene_inputs.read_label_file(args.against, dataset_dir)
    # the dataset's cases only: labels of the built-in demo (the app lets people label it) are left out
    scenes = {label.scene for file in (labels_a, labels_b) if file is not None for label in file.labels}
    scenes.discard(evaluation.DEMO_SCENE)
    result = evaluation.label_agreement(labels_a, labels_b, scenes)
    if args.json:
        print(json.dumps({"labels": str(path_a), "against": str(path_b), **result.to_json()}))
    else:
        print(evaluation.format_label_agreement(result, str(path_a), str(path_b)))
    return 0


def _sequence_frame_loader(dataset_dir, source: str):
    """(sequence, k) → the planner Frame of the dataset sequence's frame k, as `dnbv track`
    prepares it; an unknown sequence is an InputError naming ``source``."""
    from planner.io import dataset_paths, datasets
    from planner.perception.frame_preparation import prepare_frame

    loaded: dict = {}

    def frame_of(name: str, k: int):
        if name not in loaded:
            known = dataset_paths.list_sequences(dataset_dir)
            if name not in known:
                raise InputError(f"{source}: label for unknown sequence {name!r} (known: {', '.join(known) or 'none'})")
            loaded[name] = datasets.load_sequence(name, dataset_dir)
        sequence = loaded[name]
        if not 0 <= k < sequence.n_frames:
            raise InputError(f"{source}: {name} frame {k}: expected a frame in 0..{sequence.n_frames - 1}")
        return prepare_frame(sequence.frame(k))

    return frame_of


def command_evaluate(args) -> int:
    import time
    from dataclasses import replace

    from planner.io import scene_inputs
    from planner.learning import evaluation
    from planner.learning import weight_training as training
    from planner.report import markdown_report as report

    if args.against is not None:
        return command_label_agreement(args)
    if args.weights and args.fit:
        raise InputError("--weights and --fit: give one of them")
    if args.fit:  # check the options before the (slow) scene loading
        training.check_alphas(float_list(args.alphas, "--alphas", 3))
        reading_argument(args)
    if args.report:
        report.check_report_folder(args.report)
    if args.weights:
        parse_weights(args.weights)
    frames, dataset_dir = training_inputs(args)
    labels, label_path = labels_argument(args, dataset_dir, required=True)
    arrays = training.as_arrays(frames, args.m0)
    weights, origin = weights_or_fit(args, arrays)
    known = scene_inputs.known_scene_names(dataset_dir) | {a.name for a in arrays}
    start = time.perf_counter()
    result = evaluation.evaluate(arrays, labels, weights, args.m0, str(label_path), known)
    if labels is not None and labels.sequence_labels:
        sequences = evaluation.evaluate_sequence_labels(
            labels, _sequence_frame_loader(dataset_dir, str(label_path)), weights, args.m0, str(label_path)
        )
        result = replace(result, sequences=sequences)
    seconds = time.perf_counter() - start
    if args.report:
        write_report(args, frames, labels, label_path, dataset_dir)
    if args.json:
        out = result.to_json()
        out["weights_origin"] = origin
        out["evaluation_seconds"] = seconds
        print(json.dumps(out))
    else:
        print(f"weights {origin}: {np.round(weights.as_array(), 3).tolist()}")
        print(evaluation.format_text(result))
    return 0


def add_parser(sub) -> None:
    """Register the command's parser(s) on ``sub`` (the subcommands of `dnbv`)."""
    evaluate = sub.add_parser("evaluate", help="the planner vs supervisor labels on every (scene, reachable start)")
    add_training_options(evaluate, "label file (default: the shipped rule labels)")
    evaluate.add_argument("--weights", help="NOCC,VIS,DIST,JT; default: the paper's")
    evaluate.add_argument("--fit", action="store_true", help="fit the weights on the scenes at --alphas instead")
    evaluate.add_argument("--alphas", default="0.5,1,2", help="α for --fit")
    evaluate.add_argument(
        "--reading", help="FIT/THETA of eqs. 13-14 for --fit (as train's --fit/--theta); default affine/current"
    )
    evaluate.add_argument("--report", metavar="DIR", help="also write the full report (as `dnbv report DIR`)")
    evaluate.add_argument("--sequence", default="dynamic", help="sequence tracked in the report")
    evaluate.add_argument(
        "--tracking",
        choices=("keyframes", "full", "both", "none"),
        default="keyframes",
        help="tracking modes in the report",
    )
    evaluate.add_argument(
        "--against",
        metavar="B",
        help="compare the --labels file with label file B instead "
        "(percent agreement, Cohen's κ, the disagreements; no planner)",
    )
    evaluate.set_defaults(run=command_evaluate, directory=None)
