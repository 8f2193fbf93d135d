"""`dnbv track`: the paper's tracking, the policies, the live tracker and the benchmark, over a
sequence or a bag; which option goes with which mode (`track_options`)."""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

from planner.base.checkout import DATASETS_DIR
from planner.base.errors import InputError
from planner.base.progress import ProgressBar
from planner.base.validate import cli_integer
from planner.cli.options import (
    POLICY_NAMES,
    add_bag_options,
    add_labeller_option,
    check_output_file,
    int_list,
    note_given_options,
    open_bag_argument,
    parse_weights,
)

# What a `dnbv track` run is (`track_mode`): the paper's tracking, a --policy run, --live or the
# --benchmark, through a built sequence or a --bag recording; the label is what a refusal says.
TRACK_MODES = {
    "tracking": "the paper's tracking of a sequence",
    "tracking --bag": "the paper's tracking of a --bag recording",
    "policy": "--policy through a sequence",
    "policy --bag": "--policy through a --bag recording",
    "live": "--live through a sequence",
    "live --bag": "--live through a --bag recording",
    "benchmark": "--benchmark (random)",
    "benchmark mocap": "--benchmark mocap",
}


_SEQUENCE_RUNS = ("tracking", "policy", "live")


_BAG_RUNS = ("tracking --bag", "policy --bag", "live --bag")


_FROM_STARTS = _SEQUENCE_RUNS + _BAG_RUNS  # one sequence or recording from start views (not the benchmark)


_EVERY_MODE = tuple(TRACK_MODES)


_BENCHMARKS = ("benchmark", "benchmark mocap")  # --benchmark [random], --benchmark mocap


# Option values only some modes take: (dest, value) → (those modes, why the others do not).
TRACK_CHOICES = {
    ("mode", "keyframes"): (("tracking",), "it runs through every frame: --mode full"),
    ("labeller", "raycast"): (
        ("tracking", "policy"),
        "it labels the frames as the live planner does: --labeller projective",
    ),
}


@functools.cache
def track_options() -> dict[str, tuple[str, ...]]:
    """Every `dnbv track` option (its dest) → the modes (keys of `TRACK_MODES`) that use it; one
    given to another mode is refused in one line before any work (`check_track_options`). A new
    option must be entered here (tests/cli/test_track_options.py fails on one that is not); the
    options reading a bag (`add_bag_options`) go with --bag."""
    probe = argparse.ArgumentParser(add_help=False)
    add_bag_options(probe, world_required=False)
    return {
        "sequence": _SEQUENCE_RUNS,
        "dataset_dir": _SEQUENCE_RUNS,
        "mode": _EVERY_MODE,  # keyframes: the paper's tracking of a sequence only (TRACK_CHOICES)
        "starts": _FROM_STARTS,  # the benchmark tracks each seed from its own three starts
        "weights": _EVERY_MODE,
        "m0": _EVERY_MODE,
        "json": _EVERY_MODE,
        "decisions": _FROM_STARTS,  # a policy's or live run's: one record per (policy, start, frame)
        "trajectory": _FROM_STARTS,
        "trajectory_bag": _FROM_STARTS,
        "bag": _BAG_RUNS,
        "benchmark": _BENCHMARKS,
        "seeds": ("benchmark",),  # the random benchmark's
        "benchmark_dir": _BENCHMARKS,
        "mocap": ("benchmark mocap",),
        "duration": ("benchmark mocap",),
        "history": ("policy", "policy --bag", "live", "live --bag", *_BENCHMARKS),  # the policies' settings
        "stop": ("policy", "policy --bag", "live", "live --bag", *_BENCHMARKS),
        "policy": ("policy", "policy --bag", "live", "live --bag", *_BENCHMARKS),
        "live": ("live", "live --bag"),
        "labeller": _EVERY_MODE,  # raycast: a built sequence's frames only (TRACK_CHOICES)
        **{action.dest: _BAG_RUNS for action in probe._actions},
    }


def track_mode(args) -> str:
    """The mode of a `dnbv track` run, a key of `TRACK_MODES`: --benchmark over everything, then
    --live (with its --policy), --policy, the paper's tracking; each through --bag or a sequence."""
    if args.benchmark:
        return "benchmark mocap" if args.benchmark == "mocap" else "benchmark"
    run = "live" if args.live else "policy" if args.policy else "tracking"
    return f"{run} --bag" if args.bag else run


def _mode_flags(mode: str) -> set[str]:
    """The flags that make a mode besides --policy (e.g. {'--live', '--bag'}): what a refused option goes with."""
    run, _, source = mode.partition(" ")
    return ({f"--{run}"} if run in ("live", "benchmark") else set()) | ({source} if source else set())


def check_track_options(args) -> str:
    """The run's mode (`track_mode`), once every given option is one the mode uses and takes with
    the value given (InputError, one line, naming the option and the mode, before any work);
    --mode, when not given, defaults to keyframes for the paper's tracking of a sequence and to
    full (every frame) for the others."""
    mode = track_mode(args)
    label = TRACK_MODES[mode]
    given: dict[str, str] = getattr(args, "given_options", {})
    options = track_options()
    for dest, flag in given.items():
        if mode not in options[dest]:
            goes_with = set.intersection(*(_mode_flags(m) for m in options[dest])) - {flag}
            raise InputError(
                f"{flag}: not used by {label}" + (f"; it goes with {' '.join(sorted(goes_with))}" if goes_with else "")
            )
    for (dest, value), (modes, why) in TRACK_CHOICES.items():
        if dest in given and getattr(args, dest) == value and mode not in modes:
            raise InputError(f"{given[dest]} {value}: not used by {label} ({why})")
    if "mode" not in given and mode != "tracking":
        args.mode = "full"  # (the paper's tracking of a sequence keeps argparse's default, keyframes)
    if mode.startswith("live"):
        from planner.tracking.live_tracker import LIVE_POLICIES

        if args.policy not in LIVE_POLICIES:
            raise InputError(f"--live: --policy expected one of {', '.join(LIVE_POLICIES)}, got {args.policy!r}")
    for dest in ("trajectory", "trajectory_bag"):
        if dest in given and args.policy == "all":
            raise InputError(f"{given[dest]} with --policy all: expected one policy (each writes its own)")
    if "dataset_dir" in given and mode in _SEQUENCE_RUNS:
        from planner.io import datasets

        if datasets.sequence_folder(args.sequence, Path(args.dataset_dir)) is not None:
            raise InputError(
                f"--dataset-dir: not used with --sequence {args.sequence}, a sequence folder (read as it is)"
            )
    return mode


def check_track_outputs(args) -> None:
    """The output paths of `dnbv track` (--decisions, --trajectory: files; --trajectory-bag: a ROS 2
    bag folder, replaced if it is one), before any work and before anything is written."""
    for option, path in (("--decisions", args.decisions), ("--trajectory", args.trajectory)):
        if path:
            check_output_file(path, option)
    if args.trajectory_bag:
        from planner.cell.motion_timing import check_bag_place

        folder = Path(args.trajectory_bag).parent
        if not folder.is_dir():
            raise InputError(f"--trajectory-bag {args.trajectory_bag}: folder {folder} not found")
        try:
            check_bag_place(args.trajectory_bag, overwrite=True)
        except InputError as error:
            raise InputError(f"--trajectory-bag {error}") from None


def command_track(args) -> int:
    from planner.io import scene_inputs
    from planner.tracking import sequence_tracking

    mode = check_track_options(args)  # before anything else: the options the mode does not use
    dataset_dir = Path(args.dataset_dir) if args.dataset_dir else None
    if args.m0 < 1:
        raise InputError(f"--m0: expected an integer ≥ 1, got {args.m0}")
    from planner.core.objective import Weights

    weights = parse_weights(args.weights) if args.weights else Weights.paper()
    given = int_list(args.starts, "--starts") if args.starts else None
    if mode == "benchmark":
        return _track_benchmark(args, weights)
    if mode == "benchmark mocap":
        return _track_mocap_benchmark(args, weights)
    check_track_outputs(args)  # before the work, not after
    if args.live:
        return _track_live(args, weights, given, dataset_dir)
    bag_occluders = None  # a bag's frames' occupied space, read with them (the policies' input)
    sequence = None  # a bag's: its frames' held sensors go into the JSON
    if args.bag:  # a recording through the live planner, every frame
        from planner.io.ros.replay import bag_sequence_frames

        sequence = open_bag_argument(args)
        bag_read: list | None = [] if args.policy else None
        with ProgressBar(f"planning {sequence.name}") as bar:
            frames = bag_sequence_frames(sequence, bar, bag_read)
        if bag_read is not None:
            from planner.tracking.arm_stepper import Occupancy

            bag_occluders = Occupancy.of_frames(bag_read)
    else:
        with ProgressBar(f"{args.mode} frames") as bar:
            frames = scene_inputs.load_sequence_frames(args.sequence, args.mode, dataset_dir, bar, args.labeller)
    starts = given if given is not None else list(frames.starts)
    if not starts:
        raise InputError("--starts: expected at least one view")
    if args.policy:
        return _track_policies(args, frames, starts, weights, dataset_dir, bag_occluders, sequence)
    result = sequence_tracking.track_frames(frames, starts, weights, args.m0)
    if args.decisions:
        sequence_tracking.write_jsonl(args.decisions, sequence_tracking.decision_records(result, frames))
    for option, path in (("--trajectory", args.trajectory), ("--trajectory-bag", args.trajectory_bag)):
        if path:
            _write_trajectories(option, path, result, frames)
    print(json.dumps(_with_held(result.to_json(), sequence)) if args.json else sequence_tracking.format_text(result))
    return 0


def _with_held(out: dict, sequence) -> dict:
    """A JSON answer with a bag's per-frame held sensors (`planner.io.ros.replay.BagSequence.held_sensors`:
    a frame without a fresh message from every sensor holds their last data), unchanged otherwise."""
    held = getattr(sequence, "held_sensors", None)
    if held is not None:
        out["held_sensors_per_frame"] = held()
    return out


def _track_benchmark(args, weights) -> int:
    """dnbv track --benchmark: every policy over the seeded dynamic scenes (built once, cached)."""
    from planner.io import benchmark_scenes as dynamic_benchmark
    from planner.tracking import policies

    seeds = int_list(args.seeds, "--seeds") if args.seeds else list(dynamic_benchmark.SEEDS)
    for seed in seeds:
        if seed not in dynamic_benchmark.SEEDS:
            raise InputError(f"--seeds {seed}: expected seeds in 0..{max(dynamic_benchmark.SEEDS)}")
    folder = Path(args.benchmark_dir) if args.benchmark_dir else DATASETS_DIR / "benchmark"
    names = policies.POLICIES if args.policy in (None, "all") else (args.policy,)
    settings = policy_settings(args, weights)
    with ProgressBar("benchmark") as bar:
        rows = dynamic_benchmark.run_benchmark(folder, seeds, names, settings, bar)
    summary = dynamic_benchmark.summarise(rows)
    if args.json:
        print(json.dumps({"runs": rows, "summary": summary}))
        return 0
    _print_splits(summary)
    return 0


def _print_splits(summary) -> None:
    """The benchmark's summary as text: one table per split (tuning, held-out)."""
    from planner.tracking import policies

    for split in ("tuning", "held-out"):
        part = [r for r in summary if r["split"] == split]
        if part:
            print(f"{split} ({part[0]['runs']} runs per policy)")
            print(policies.format_metrics([{**r, "start": "all"} for r in part]))


def policy_settings(args, weights, default_history_s: float = 0.0):
    """The tracking policies' settings of `dnbv track`'s options: the weights, --m0 and --history
    (predictive's per-view occlusion history, s; ``default_history_s`` where not given), --stop
    (the protective stop in transit; off unless on)."""
    from planner.cell.protective_stop import StopModel
    from planner.tracking import policies

    history = default_history_s if args.history is None else float(args.history)
    if not (math.isfinite(history) and 0 <= history <= 3600):
        raise InputError(f"--history {args.history}: expected seconds in [0, 3600] (0: off)")
    settings = policies.PolicySettings(weights=weights, m0=args.m0, history_s=history)
    return replace(settings, stop=StopModel()) if getattr(args, "stop", None) == "on" else settings


def _track_mocap_benchmark(args, weights) -> int:
    """dnbv track --benchmark mocap: every policy over the recorded people's sequences
    (`planner.io.mocap_benchmark`, built once and cached), tuning and held-out participants apart."""
    from planner.io import benchmark_scenes, mocap_benchmark
    from planner.tracking import policies

    duration = mocap_benchmark.DURATION_S
    if args.duration is not None:
        if not 0 < args.duration <= 600:
            raise InputError(f"--duration {args.duration:g}: expected seconds in (0, 600]")
        duration = float(args.duration)
    folder = Path(args.benchmark_dir) if args.benchmark_dir else DATASETS_DIR / "benchmark-mocap"
    names = policies.POLICIES if args.policy in (None, "all") else (args.policy,)
    settings = policy_settings(args, weights, mocap_benchmark.HISTORY_S)
    with ProgressBar("mocap benchmark") as bar:
        rows, sequences = mocap_benchmark.run_mocap_benchmark(folder, args.mocap, names, settings, bar, duration)
    summary = benchmark_scenes.summarise(rows)
    if args.json:
        out = {"benchmark": "mocap", "n_sequences": len(sequences), "history_s": settings.history_s}
        out["sequences"] = sequences
        print(json.dumps({**out, "runs": rows, "summary": summary}))
        return 0
    print(f"mocap benchmark: {len(sequences)} sequences")
    _print_splits(summary)
    return 0


def _track_live(args, weights, starts, dataset_dir) -> int:
    """dnbv track --live --policy P: the frames fed one at a time to a live tracker per start
    (planner/tracker.py: one frame in memory, the moves' commands as they leave), the metrics and
    the time per frame; --trajectory / --trajectory-bag: each start's joint trajectory."""
    import time

    from planner.io import datasets
    from planner.perception.live_planner import sequence_sensor_frame
    from planner.tracking import live_tracker as tracker
    from planner.tracking import policies, sequence_tracking

    sequence = open_bag_argument(args) if args.bag else datasets.load_sequence(args.sequence, dataset_dir)
    starts = starts if starts is not None else list(getattr(sequence, "starts", ()) or (None,))
    settings = policy_settings(args, weights)
    first = getattr(sequence, "cell", None) or sequence.frame(0)  # a bag: its cell; a built sequence: frame 0
    trackers = []
    for start in starts:
        shared = trackers[0].planner if trackers else None
        start0 = None if start is None else int(start) - 1
        trackers.append(tracker.LiveTracker(first, args.policy, start0, settings, sequence.rate_hz, shared))
    frame_ms = []
    with ProgressBar(f"tracking {sequence.name} live") as bar:
        for k in range(sequence.n_frames):
            frame = sequence_sensor_frame(sequence, k)
            clock = time.perf_counter()
            sensed = trackers[0].sense(frame)  # one reading serves every start
            for live in trackers:
                live.step(frame, sensed)
            frame_ms.append((time.perf_counter() - clock) * 1e3)
            bar(f"frame {k + 1}/{sequence.n_frames}", (k + 1) / sequence.n_frames)
    rows = [live.run().metrics() for live in trackers]
    timing = tracker.frame_timing(frame_ms, trackers)  # the cold first frame apart
    for option, path in (("--trajectory", args.trajectory), ("--trajectory-bag", args.trajectory_bag)):
        if path:
            _write_run_trajectories(option, path, [(live.start, live.trajectory()) for live in trackers])
    if args.decisions:
        joints = trackers[0].planner.cell.kinematics.joints
        sequence_tracking.write_jsonl(
            args.decisions, [r for live in trackers for r in live.run().decision_records(joints)]
        )
    if args.json:
        out = {"sequence": sequence.name, "rate_hz": sequence.rate_hz, "runs": rows, "timing": timing}
        print(json.dumps(_with_held(out, sequence)))
        return 0

    def ms(value) -> str:
        return "n/a" if value is None else f"{value:.2f}"

    print(policies.format_metrics(rows))
    print(
        f"live: frame → arm state {ms(timing['frame_ms_median'])} ms median ({ms(timing['frame_ms_p95'])} p95, "
        f"{len(trackers)} start(s)) after the first (cold) frame's {ms(timing['first_frame_ms'])} ms, of which "
        f"reading the frame {ms(timing['sense_ms_median'])} ms; {timing['sweep_checks']} sweep check(s) read the "
        f"space beyond the cone ({timing['beyond_ms_median']:.2f} ms median); a frame every "
        f"{1e3 / sequence.rate_hz:.1f} ms"
    )
    return 0


def _write_run_trajectories(option: str, path: str, runs) -> None:
    """One UR10 trajectory per (0-based start, `planner.cell.motion_timing.Trajectory`): ``path`` itself for one
    run, else ``<stem>-from<S>``; CSV for --trajectory, a ROS 2 bag for --trajectory-bag."""
    from planner.cell import motion_timing as motion

    target = Path(path)
    for start, trajectory in runs:
        out = target if len(runs) == 1 else target.with_name(f"{target.stem}-from{start + 1}{target.suffix}")
        if option == "--trajectory":
            motion.write_csv(out, trajectory)
        else:
            motion.write_ros2_bag(out, trajectory, overwrite=True)
        print(f"dnbv: {option} {out}: {trajectory.n_waypoints} waypoints, {trajectory.duration:.2f} s", file=sys.stderr)


def _track_policies(args, frames, starts, weights, dataset_dir, occluders=None, bag=None) -> int:
    """dnbv track --policy: the arm moving in real time under each policy (planner/policies.py).
    occluders: the frames' SEEN voxels (the predictor's input and the swept-volume checks'
    obstacles), read with a bag's frames; else labelled here from the sequence's sensor data.
    bag: the `planner.io.ros.replay.BagSequence` the frames are of (its held sensors in the JSON)."""
    from planner.tracking import policies

    names = policies.POLICIES if args.policy == "all" else (args.policy,)
    settings = policy_settings(args, weights)
    if occluders is None:
        from planner.io import datasets

        sequence = datasets.load_sequence(args.sequence, dataset_dir)
        occluders = policies.occluding_voxels(sequence, frames.frame_indices)
    runs = [policies.run_policy(name, frames, int(s) - 1, settings, occluders) for s in starts for name in names]
    rows = [run.metrics() for run in runs]
    joints = frames.frames[0].kinematics.joints
    for option, path in (("--trajectory", args.trajectory), ("--trajectory-bag", args.trajectory_bag)):
        if path:  # one policy (checked before the work)
            trajectories = [(run.start, run.trajectory(joints, settings.limits)) for run in runs]
            _write_run_trajectories(option, path, trajectories)
    if args.decisions:
        from planner.tracking.sequence_tracking import write_jsonl

        write_jsonl(args.decisions, [r for run in runs for r in run.decision_records(joints)])
    print(
        json.dumps(_with_held({"sequence": frames.name, "rate_hz": frames.rate_hz, "runs": rows}, bag))
        if args.json
        else policies.format_metrics(rows)
    )
    return 0


def _write_trajectories(option: str, path: str, result, frames) -> None:
    """One UR10 trajectory per tracked start: ``path`` itself for one start, else ``<stem>-from<S>``."""
    from planner.tracking import sequence_tracking

    runs = [(track.start, sequence_tracking.track_trajectory(track, frames)) for track in result.tracks]
    _write_run_trajectories(option, path, runs)


def add_parser(sub) -> None:
    """Register the command's parser(s) on ``sub`` (the subcommands of `dnbv`)."""
    track = sub.add_parser(
        "track",
        help="the planner through the dynamic sequence from the three starts",
        description="Modes: the paper's tracking (default), --policy, --live --policy, --benchmark; through a "
        "sequence or a --bag recording. An option the mode does not use is refused (docs/training.md: Training and "
        "evaluation).",
    )
    note_given_options(track)  # the modes' option checks (check_track_options) tell given from default
    track.add_argument("--sequence", default="dynamic", help="sequence name or folder (default 'dynamic')")
    track.add_argument("--dataset-dir", help="dataset folder of a sequence name (default: the repository's datasets/)")
    track.add_argument(
        "--mode",
        choices=("keyframes", "full"),
        default="keyframes",
        help="keyframes a-e or every frame (default keyframes for the paper's tracking of a sequence; "
        "--bag, --policy, --live and --benchmark run every frame: full only)",
    )
    track.add_argument("--starts", help="1-based start views, e.g. 11,3,22; default: the sequence's three starts")
    track.add_argument("--weights", help="NOCC,VIS,DIST,JT; default: the paper's")
    track.add_argument("--m0", type=cli_integer, default=3, help="occlusion threshold (voxels), default 3")
    track.add_argument("--json", action="store_true", help="print one JSON object")
    track.add_argument(
        "--decisions",
        metavar="FILE",
        help="write the tracked decisions as JSON Lines (stamp, frame, view, joints, occluded, reason for a move); "
        "with --policy or --live one line per (policy, start, frame), the moving arm's",
    )
    track.add_argument(
        "--trajectory",
        metavar="FILE.csv",
        help="write the UR10 joint trajectory of each track as CSV (timed by the "
        "UR10's joint limits, planner/motion.py); several starts: FILE-from<S>.csv",
    )
    track.add_argument(
        "--trajectory-bag", metavar="DIR", help="the same as a ROS 2 bag of trajectory_msgs/JointTrajectory"
    )
    track.add_argument("--bag", help="track a ROS 1 / ROS 2 recording of the cell (every frame, the live planner)")
    track.add_argument(
        "--benchmark",
        nargs="?",
        const="random",
        choices=("random", "mocap"),
        help="every --policy over a benchmark of dynamic scenes, tuning and held-out reported apart: random "
        "(the default; the seeded random hands, planner/io/benchmark_scenes.py, built on first use into "
        "datasets/benchmark/, about an hour) or mocap (recorded people, planner/io/mocap_benchmark/, built on "
        "first use into datasets/benchmark-mocap/)",
    )
    track.add_argument("--seeds", help="random benchmark seeds, e.g. 0,1,2 (default all 25)")
    track.add_argument(
        "--benchmark-dir",
        help="the benchmark's folder (default datasets/benchmark, or datasets/benchmark-mocap for mocap)",
    )
    track.add_argument(
        "--mocap", metavar="DIR", help="the mocap benchmark's motion-capture folder (default ../shared/mocap)"
    )
    track.add_argument(
        "--history",
        type=float,
        metavar="S",
        help="predictive's per-view occlusion history over the last S seconds (0: off; default 30 for "
        "--benchmark mocap, chosen on its tuning split, 0 elsewhere)",
    )
    track.add_argument(
        "--stop",
        choices=("on", "off"),
        help="hysteresis and predictive stop the arm on the way when a hand comes near its path (on: the "
        "UR10's protective stop, moves leave 7 cm clear) or not (off, the default)",
    )
    track.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="the mocap benchmark's sequences cut to S seconds (default 30; a short run, e.g. for a test)",
    )
    track.add_argument(
        "--policy",
        choices=(*POLICY_NAMES, "all"),
        help="the arm moving in real time under a tracking policy (or all) through every frame: occluded "
        "fraction, moves, path, joints, transit frames, planning ms",
    )
    track.add_argument(
        "--live",
        action="store_true",
        help="feed the frames one at a time to the live tracker of --policy (paper, hysteresis or predictive; "
        "planner/tracker.py): the metrics, the time per frame, and with --trajectory the arm's motion",
    )
    add_bag_options(track, world_required=False)
    add_labeller_option(track)
    track.set_defaults(run=command_track)
