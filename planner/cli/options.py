"""Options and argument readers the commands share (weights, scenes, label files, bags, readings)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from planner.base.errors import InputError
from planner.base.progress import ProgressBar
from planner.base.validate import cli_integer

EXIT_USER_ERROR = 2
POLICY_NAMES = (
    "paper",
    "hysteresis",
    "predictive",
    "oracle",
)  # planner.tracking.policies.POLICIES (tested), kept light here


class CommandParser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own usage errors: one line, exit 2
        print(f"dnbv: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR)


def int_list(text: str, what: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise InputError(f"{what}: expected comma-separated integers, got {text!r}") from None
    if not values:
        raise InputError(f"{what}: expected comma-separated integers, got {text!r}")
    return values


def parse_weights(text: str):
    from planner.core.objective import Weights

    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        raise InputError(f"--weights: expected NOCC,VIS,DIST,JT as four numbers, got {text!r}") from None
    if len(values) != 4:
        raise InputError(f"--weights: expected 4 numbers NOCC,VIS,DIST,JT, got {len(values)}")
    try:
        return Weights.from_array(values).validated()
    except ValueError as error:
        raise InputError(f"--weights: {error}") from None


def load_scene_argument(name: str, clean: bool = False):
    """'demo' → the built-in demo scene; a dataset scene name (scene1 … scene8, built on first
    use with a progress bar); otherwise a spec file path."""
    if name == "demo":
        from planner.io.synth.kinect_simulator import demo_scene

        return demo_scene()
    from planner.cell.scene_spec import load_scene

    if not Path(name).exists() and "/" not in name:
        from planner.io import dataset_paths, datasets

        if name in dataset_paths.list_scenes() or name in dataset_paths.list_sequences():  # a sequence: its one line
            with ProgressBar(f"building {name}") as bar:
                return datasets.load_dataset_scene(name, progress=bar)

    return load_scene(Path(name), clean=clean or None)


def float_list(text: str, what: str, count: int | None = None) -> list[float]:
    try:
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise InputError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise InputError(f"{what}: expected comma-separated numbers, got {text!r}")
    if count is not None and len(values) != count:
        raise InputError(f"{what}: expected {count} numbers, got {len(values)}")
    return values


def training_inputs(args, bar_label: str = "scenes"):
    """Frames of --scenes (default: the dataset's), the label file if any, and the known scene names."""
    from planner.io import scene_inputs

    dataset_dir = Path(args.dataset_dir) if getattr(args, "dataset_dir", None) else None
    if args.m0 < 1:
        raise InputError(f"--m0: expected an integer ≥ 1, got {args.m0}")
    with ProgressBar(bar_label) as bar:
        scenes = scene_inputs.load_scenes(args.scenes, dataset_dir, getattr(args, "clean", False))
        frames = scene_inputs.prepare_frames(scenes, bar, args.labeller)
    return frames, dataset_dir


def labels_argument(args, dataset_dir, required: bool):
    """(LabelFile or None, path or None): --labels, else the shipped rule labels (if ``required``
    or they exist)."""
    from planner.io import scene_inputs

    if args.labels is None and not required:
        try:
            return scene_inputs.read_label_file(None, dataset_dir)
        except InputError:
            return None, None
    return scene_inputs.read_label_file(args.labels, dataset_dir)


def reading_argument(args):
    """The `planner.learning.weight_training.Reading` of eqs. 13-14 that --fit/--theta (train) or --reading name."""
    from planner.learning import weight_training as training

    if getattr(args, "reading", None) is not None:
        return training.Reading.parse(args.reading)
    return training.Reading(args.fit, args.theta)


def weights_or_fit(args, arrays):
    from planner.core.objective import Weights
    from planner.learning import weight_training as training

    if args.weights:
        return parse_weights(args.weights), "given"
    if args.fit:
        alphas = training.check_alphas(float_list(args.alphas, "--alphas", 3))
        reading = reading_argument(args)
        fitted = training.fit_weights(arrays, alphas, args.m0, reading=reading).weights
        return fitted, f"fitted at α = {alphas} ({reading.name})"
    return Weights.paper(), "paper"


def check_output_file(path: str, option: str) -> None:
    """An output file's path must not be a folder and its folder must exist (InputError: one line)."""
    target = Path(path)
    if target.is_dir():
        raise InputError(f"{option} {path}: is a folder; expected a file path")
    if not target.parent.is_dir():
        raise InputError(f"{option} {path}: folder {target.parent} not found")


def add_bag_options(p, world_required: bool = True) -> None:
    """The options that say how to read a bag (import-bag, track --bag, serve --bag)."""
    p.add_argument("--world-frame", required=world_required, help="the tf frame that is the planner's world")
    p.add_argument(
        "--topics",
        help="sensors as NAME=TOPIC,... or TOPIC,... (named by frame id); a depth image may name its "
        "CameraInfo as NAME=IMAGE:INFO; default: every PointCloud2 and depth Image topic",
    )
    p.add_argument("--rate", type=float, default=30.0, help="frames per second (default 30)")
    p.add_argument("--tolerance", type=float, help="s a message may be from its frame (default half a period)")
    p.add_argument("--calibration", help="JSON of frame id → 4x4 world←frame, instead of or on top of tf")
    p.add_argument("--base-frame", help="the robot base's tf frame (default base_link, if the bag has it)")
    p.add_argument("--cell", metavar="SPEC", help="cell spec (dnbv-scene/1, clouds optional); default: the demo's")
    p.add_argument(
        "--joints-topic",
        help="the arm's sensor_msgs/JointState topic, for the self-filter (default /joint_states, if the bag has it)",
    )


def open_bag_argument(args, notes: bool = True):
    """The bag named by ``args.bag`` as a `planner.io.ros.replay.BagSequence`, with a progress bar for long
    reads (a bad bag gives its one line, no bar); ``notes``: its warnings printed (stderr)."""
    import time

    from planner.io.ros.replay import open_bag

    if not getattr(args, "world_frame", None):
        raise InputError("--bag: --world-frame is required (the tf frame that is the planner's world)")
    with ProgressBar(f"reading {Path(args.bag).name}") as bar:
        started = time.perf_counter()

        def reading(message: str, fraction: float) -> None:
            if time.perf_counter() - started > 1.0:
                bar(message, fraction)

        sequence = open_bag(
            args.bag,
            args.world_frame,
            args.topics,
            args.rate,
            args.tolerance,
            args.calibration,
            args.base_frame,
            args.cell,
            progress=reading,
            joints_topic=getattr(args, "joints_topic", None),
        )
    if notes:
        for warning in sequence.source.warnings:
            print(f"dnbv: note: {warning}", file=sys.stderr)
    return sequence


def add_training_options(p, labels_help: str) -> None:
    p.add_argument(
        "--scenes", help="comma-separated dataset scene names, spec files or 'demo'; default: all dataset scenes"
    )
    p.add_argument("--dataset-dir", help="dataset folder (default: the repository's datasets/)")
    p.add_argument("--labels", help=labels_help)
    p.add_argument("--m0", type=cli_integer, default=3, help="occlusion threshold (voxels), default 3")
    p.add_argument("--clean", action="store_true", help="drop NaN/inf/zero points of spec clouds")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_labeller_option(p)


def add_reading_options(p) -> None:
    from planner.learning.weight_solvers import FITS
    from planner.learning.weight_training import DEFAULT_READING, THETAS

    p.add_argument(
        "--fit",
        choices=FITS,
        default=DEFAULT_READING.fit,
        help=f"eq. 14 compares P̃ with s·P_total + b (affine), s·P_total (scale) or P_total as printed (none); "
        f"default {DEFAULT_READING.fit}",
    )
    p.add_argument(
        "--theta",
        choices=THETAS,
        default=DEFAULT_READING.theta,
        help=f"eq. 13's e^-θ: the current view's θ_t as printed (current) or the new view's θ_t+1 (next); "
        f"default {DEFAULT_READING.theta}",
    )


def add_labeller_option(p) -> None:
    from planner.perception.frame_preparation import DEFAULT_LABELLER, LABELLERS

    p.add_argument(
        "--labeller",
        choices=LABELLERS,
        default=DEFAULT_LABELLER,
        help="occluder counts from the depth images projected into the dome's cone (projective, default) "
        "or by ray traversal of the whole voxel map (raycast, the reference)",
    )


def _note_given(action: argparse.Action, namespace) -> None:
    vars(namespace).setdefault("given_options", {})[action.dest] = action.option_strings[-1]


class _NotedStore(argparse._StoreAction):
    """argparse's ``store``, noting the option as given (`note_given_options`)."""

    def __call__(self, parser, namespace, values, option_string=None):
        _note_given(self, namespace)
        super().__call__(parser, namespace, values, option_string)


class _NotedStoreTrue(argparse._StoreTrueAction):
    """argparse's ``store_true``, noting the option as given (`note_given_options`)."""

    def __call__(self, parser, namespace, values, option_string=None):
        _note_given(self, namespace)
        super().__call__(parser, namespace, values, option_string)


def note_given_options(parser: argparse.ArgumentParser) -> None:
    """The options added to ``parser`` from now on note, when given, their dest → option string in
    ``args.given_options`` (argv order): an option given with its default value (``--rate 30``)
    is told from one left out."""
    parser.register("action", None, _NotedStore)
    parser.register("action", "store", _NotedStore)
    parser.register("action", "store_true", _NotedStoreTrue)
