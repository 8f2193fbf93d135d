"""The `dnbv` command line. User errors: one line on stderr, exit code 2, no traceback."""

from __future__ import annotations

import argparse
import functools
import importlib.metadata
import json
import math
import sys
from pathlib import Path

import numpy as np

from planner.errors import InputError
from planner.progress import ProgressBar
from planner.validate import cli_integer

EXIT_USER_ERROR = 2
POLICY_NAMES = ("paper", "hysteresis", "predictive", "oracle")  # planner.policies.POLICIES (tested), kept light here


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own usage errors: one line, exit 2
        print(f"dnbv: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR)


def _int_list(text: str, what: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise InputError(f"{what}: expected comma-separated integers, got {text!r}") from None
    if not values:
        raise InputError(f"{what}: expected comma-separated integers, got {text!r}")
    return values


def parse_weights(text: str):
    from planner.objective import Weights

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
        from planner.synth import demo_scene

        return demo_scene()
    from planner.scene import load_scene

    if not Path(name).exists() and "/" not in name:
        from planner import datasets

        if name in datasets.list_scenes() or name in datasets.list_sequences():  # a sequence: its one line
            with ProgressBar(f"building {name}") as bar:
                return datasets.load_dataset_scene(name, progress=bar)

    return load_scene(Path(name), clean=clean or None)


def plan_json(frame, decision) -> dict:
    """The `dnbv plan --json` object (1-based view indices, angles in rad, lengths in m)."""
    from planner.robot import TOOL_FRAME, URDF_NAME

    dome, kin, terms = frame.dome, frame.kinematics, decision.terms

    def number(value):
        return None if value is None or not np.isfinite(value) else float(value)

    views = []
    for i in range(dome.n_views):
        reachable = bool(kin.reachable[i])
        views.append(
            {
                "index": i + 1,
                "position": dome.positions_in_world[i].tolist(),
                "direction": dome.directions[i].tolist(),
                "theta": float(dome.theta[i]),
                "occluders": int(decision.occluders[i]),
                "occluded": bool(decision.occluded[i]),
                "reachable": reachable,
                "unreachable_reason": None if reachable else kin.reasons[i],
                "joints": kin.joints[i].tolist() if reachable else None,
                "geodesic_distance": float(frame.geodesic[decision.start, i] * dome.radius),
                "joint_distance": number(kin.joint_distance_from(decision.start)[i]),
                "p_vis": float(terms.p_vis[i]),
                "p_nocc": float(terms.p_nocc[i]),
                "p_dist": float(terms.p_dist[i]),
                "p_jt": float(terms.p_jt[i]),
                "p_total": float(terms.p_total[i]),
            }
        )
    return {
        "scene": frame.scene.name,
        "start": decision.start + 1,
        "next": decision.next + 1,
        "m0": decision.m0,
        "weights": decision.weights.as_dict(),
        "theta_lim": dome.theta_lim,
        "radius": dome.radius,
        "subdivisions": dome.subdivisions,
        "target": dome.target_in_world.tolist(),
        "sigma_jt": float(kin.sigma_jt),
        "all_occluded": bool(decision.all_occluded),
        "unreachable": [int(i) + 1 for i in np.flatnonzero(~kin.reachable)],
        "robot": {
            "urdf": URDF_NAME,
            "tool_frame": TOOL_FRAME,
            "base_pose": frame.scene.mount.transform_base_to_world.tolist(),
            "camera_mount": frame.scene.mount.transform_camera_to_tool.tolist(),
        },
        "views": views,
    }


def plan_text(frame, decision, top: int = 8) -> str:
    dome, kin, terms = frame.dome, frame.kinematics, decision.terms
    lines = [
        f"scene {frame.scene.name}: {dome.n_views} views, {int(kin.reachable.sum())} reachable, "
        f"{int(decision.occluded.sum())} occluded (m0 = {decision.m0})"
    ]
    if decision.all_occluded:
        lines.append("warning: every reachable view is occluded; answering with the best of the bad")
    stay = decision.next == decision.start
    lines.append(
        f"start {decision.start + 1} -> next {decision.next + 1}"
        + (
            " (stay)"
            if stay
            else f" (move {frame.geodesic[decision.start, decision.next] * dome.radius * 100:.1f} cm on the dome)"
        )
    )
    lines.append(
        f"{'view':>4} {'theta':>6} {'m':>4} {'occ':>3} {'P_vis':>6} {'P_nocc':>6} {'P_dist':>6} {'P_jt':>6} "
        f"{'P_total':>7}"
    )
    for i in decision.ranking()[:top]:
        lines.append(
            f"{i + 1:>4} {math.degrees(dome.theta[i]):>5.1f}° {decision.occluders[i]:>4} "
            f"{'yes' if decision.occluded[i] else 'no':>3} {terms.p_vis[i]:6.3f} {terms.p_nocc[i]:6.3f} "
            f"{terms.p_dist[i]:6.3f} {terms.p_jt[i]:6.3f} {terms.p_total[i]:7.4f}"
        )
    unreachable = np.flatnonzero(~kin.reachable)
    if len(unreachable):
        lines.append("unreachable: " + ", ".join(f"{i + 1} ({kin.reasons[i]})" for i in unreachable))
    return "\n".join(lines)


def command_plan(args) -> int:
    from planner.objective import Weights
    from planner.tracking import next_view, prepare_frame

    weights = parse_weights(args.weights) if args.weights else Weights.paper()
    if args.m0 < 1:
        raise InputError(f"--m0: expected an integer ≥ 1, got {args.m0}")
    occlude = _int_list(args.occlude, "--occlude") if args.occlude else []
    scene = load_scene_argument(args.scene, args.clean)
    frame = prepare_frame(scene, args.labeller)
    n = frame.dome.n_views
    if not 1 <= args.start <= n:
        raise InputError(f"--start {args.start}: expected a view index in 1..{n}")
    for k in occlude:
        if not 1 <= k <= n:
            raise InputError(f"--occlude {k}: no such view (expected 1..{n})")
    decision = next_view(frame, args.start - 1, weights, args.m0, tuple(k - 1 for k in occlude))
    if args.json:
        print(json.dumps(plan_json(frame, decision)))
    else:
        print(plan_text(frame, decision))
    return 0


def command_demo_scene(args) -> int:
    from planner.files import check_output_folder
    from planner.scene import write_scene
    from planner.synth import demo_scene

    check_output_folder(args.directory)  # before the (slow) simulation
    path = write_scene(demo_scene(), Path(args.directory))
    print(path)
    return 0


def command_datasets(args) -> int:
    import time

    from planner import datasets

    directory = Path(args.dir) if args.dir else None
    if not datasets.list_scenes(directory) and not datasets.list_sequences(directory):
        raise InputError(
            f"{datasets.resolve_dataset_dir(directory) / 'specs'}: no scene or sequence specs (*.toml, *.json) found"
        )
    if args.action == "build":
        if args.workers is not None and args.workers < 1:
            raise InputError(f"--workers: expected an integer ≥ 1, got {args.workers}")
        started = time.perf_counter()
        with ProgressBar("datasets") as bar:
            datasets.build_all(directory, progress=bar, force=args.force, workers=args.workers)
        print(
            f"datasets in {datasets.generated_dir(directory)}: {time.perf_counter() - started:.1f} s, "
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
            detail = "" if occluded is None else f"occluded {_ranges(occluded) or 'none'}"
        problems = row.get("intent_problems")
        if isinstance(problems, dict):
            problems = [f"({k}) {p}" for k, ps in problems.items() for p in ps]
        flag = f"  INTENT: {'; '.join(problems)}" if problems else ""
        print(f"{row['name']:<9} {row['kind']:<9} {row['status']:<8} {row['description']}")
        if detail or flag:
            print(f"{'':<9} {detail}{flag}")
    return 0


def _ranges(views) -> str:
    from planner.tracking import _ranges as ranges

    return ranges(views)


def command_label(args) -> int:
    from planner import labels

    directory = Path(args.dir) if args.dir else None
    output = (
        Path(args.output)
        if args.output
        else (labels.RULE_LABELS_PATH if directory is None else directory / "labels" / "rule.json")
    )
    if not args.check:
        from planner.files import check_output_place

        check_output_place(output, "--output")  # before the (slow) labelling, and before any write
    with ProgressBar("rule labels") as bar:
        made = labels.make_rule_labels(directory, progress=bar)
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


def load_benchmark(name: str):
    """Import ``benchmarks/<name>.py`` of this checkout by path (the folder is not installed, and
    another package, dash, ships a top-level module called ``benchmarks``)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    if not path.is_file():
        raise InputError(f"{path}: not found; `dnbv bench` runs from a source checkout")
    spec = importlib.util.spec_from_file_location(f"dnbv_benchmarks_{name}", path)
    if spec is None or spec.loader is None:
        raise InputError(f"{path}: not a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # before exec: dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def command_bench(args) -> int:
    return load_benchmark("run").main(quick=args.quick, as_json=args.json)


def _float_list(text: str, what: str, count: int | None = None) -> list[float]:
    try:
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise InputError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise InputError(f"{what}: expected comma-separated numbers, got {text!r}")
    if count is not None and len(values) != count:
        raise InputError(f"{what}: expected {count} numbers, got {len(values)}")
    return values


def _training_inputs(args, bar_label: str = "scenes"):
    """Frames of --scenes (default: the dataset's), the label file if any, and the known scene names."""
    from planner import report

    dataset_dir = Path(args.dataset_dir) if getattr(args, "dataset_dir", None) else None
    if args.m0 < 1:
        raise InputError(f"--m0: expected an integer ≥ 1, got {args.m0}")
    with ProgressBar(bar_label) as bar:
        scenes = report.load_scenes(args.scenes, dataset_dir, getattr(args, "clean", False))
        frames = report.prepare_frames(scenes, bar, args.labeller)
    return frames, dataset_dir


def _labels_argument(args, dataset_dir, required: bool):
    """(LabelFile or None, path or None): --labels, else the shipped rule labels (if ``required``
    or they exist)."""
    from planner import report

    if args.labels is None and not required:
        try:
            return report.read_label_file(None, dataset_dir)
        except InputError:
            return None, None
    return report.read_label_file(args.labels, dataset_dir)


def _reading(args):
    """The `planner.training.Reading` of eqs. 13-14 that --fit/--theta (train) or --reading name."""
    from planner import training

    if getattr(args, "reading", None) is not None:
        return training.Reading.parse(args.reading)
    return training.Reading(args.fit, args.theta)


def command_train(args) -> int:
    import time

    from planner import training

    alphas = training.check_alphas(_float_list(args.alphas, "--alphas", 3))
    reading = _reading(args)
    frames, dataset_dir = _training_inputs(args)
    labels, label_path = _labels_argument(args, dataset_dir, required=args.labels is not None)
    lookup = labels.lookup() if labels is not None else None
    arrays = training.as_arrays(frames, args.m0, theta=reading.theta)
    start = time.perf_counter()
    fit = training.fit_weights(arrays, alphas, args.m0, args.method, seed=args.seed, reading=reading)
    fit_ms = (time.perf_counter() - start) * 1e3
    check = training.check_fit(arrays, alphas, args.m0, reading)
    same, cases = training.same_decisions(arrays, fit.weights)
    out = {
        "reading": reading.to_json(),
        "weights": fit.weights.as_dict(),
        "distance_to_paper": fit.distance_to_paper,
        "paper_ordering": training.paper_ordering(fit.weights),
        "same_decisions": same,
        "cases": cases,
        "fit": fit.to_json(),
        "fit_ms": fit_ms,
        "check": check.to_json(),
        "paper_weights": training.PAPER_WEIGHTS.as_dict(),
        "labels": str(label_path) if label_path else None,
    }
    cv = sweep = None
    if args.cv:
        cv = training.cross_validate(arrays, alphas, args.m0, lookup, reading=reading)
        out["cross_validation"] = cv.to_json()
    if args.sweep:
        start = time.perf_counter()
        with ProgressBar("α sweep") as bar:
            sweep = training.alpha_sweep(arrays, m0=args.m0, labels=lookup, progress=bar, reading=reading)
        out["alpha_sweep"] = sweep.to_json()
        out["alpha_sweep_seconds"] = time.perf_counter() - start
    if args.json:
        print(json.dumps(out))
        return 0
    w = fit.weights
    print(
        f"trained on {len(arrays)} scene(s) ({fit.n_pairs} pairs), α = {list(alphas)}, {args.method}, "
        f"reading {reading.name}: fit {reading.text}"
    )
    print(
        f"w = [nocc {w.nocc:.3f}, vis {w.vis:.3f}, dist {w.dist:.3f}, jt {w.jt:.3f}]   "
        f"paper [0.080, 0.238, 0.585, 0.096]: distance {fit.distance_to_paper:.3f}, the paper's ordering "
        f"(w_dist > w_vis > w_nocc, w_jt) {'yes' if out['paper_ordering'] else 'no'}, "
        f"the same next view as the paper's w in {same} of {cases} cases"
    )
    print(
        f"residual {fit.residual:.4g} (rms {fit.rms:.4f}), scale s = {fit.scale:.4g}, offset b = {fit.offset:.4g}; "
        f"fit {fit_ms:.2f} ms"
    )
    flat = check.to_json()["flatness"]
    print(
        f"SLSQP from {len(check.slsqp_gaps)} random starts: max |Δw| {max(check.slsqp_gaps):.1e}; "
        f"{flat['samples_within']} of {flat['samples']} random simplex samples within "
        f"{100 * check.within:g} % of the best residual: "
        + ", ".join(f"{k} {lo:.3f}–{hi:.3f}" for k, (lo, hi) in check.flat_range.items())
    )
    if cv is not None:
        j = cv.to_json()
        spread = j["weights_spread"]
        print(
            f"cross-validation, {len(cv.splits)} splits: train rms {j['train_rms_mean']:.4f}, "
            f"test rms {j['test_rms_mean']:.4f}"
            + (
                ""
                if j["test_agreement_pooled"] is None
                else f", test agreement {100 * j['test_agreement_pooled']:.1f} %"
            )
        )
        print("  weights mean ± std: " + ", ".join(f"{k} {v['mean']:.3f} ± {v['std']:.3f}" for k, v in spread.items()))
    if sweep is not None:
        per = len(sweep.best.cv.splits)
        print(
            f"α sweep ({len(sweep.rows)} combinations × {per} splits, {out['alpha_sweep_seconds']:.2f} s): chosen "
            f"{list(sweep.best.alphas)}; [0.5, 1, 2] ranks {sweep.rank_of(training.PAPER_ALPHAS)}"
        )
        order = sorted(range(len(sweep.rows)), key=lambda k: (sweep.rows[k].key(), k))
        print(f"  {'α':<16} {'jumps/split':>11} {'mean jump cm':>12} {'rise cm':>8} {'occluded':>8}  w (all scenes)")
        for k in order[:10]:
            r = sweep.rows[k]
            b = r.cv.behaviour
            move = f"{b.mean_move_cm:.1f}" if b.jumps else "-"
            rise = f"{b.mean_rise_cm:.1f}" if b.jumps else "-"
            print(
                f"  {str(list(r.alphas)):<16} {b.jumps / per:11.1f} {move:>12} {rise:>8} {b.occluded_ends / per:8.1f}  "
                f"{np.round(r.cv.full.weights.as_array(), 3).tolist()}"
            )
    return 0


def _weights_or_fit(args, arrays):
    from planner import training
    from planner.objective import Weights

    if args.weights:
        return parse_weights(args.weights), "given"
    if args.fit:
        alphas = training.check_alphas(_float_list(args.alphas, "--alphas", 3))
        reading = _reading(args)
        fitted = training.fit_weights(arrays, alphas, args.m0, reading=reading).weights
        return fitted, f"fitted at α = {alphas} ({reading.name})"
    return Weights.paper(), "paper"


def command_label_agreement(args) -> int:
    """`dnbv evaluate --labels A --against B`: percent agreement and Cohen's κ of two label files
    (A defaults to the shipped rule labels); no scenes are loaded and no planner runs."""
    from planner import evaluation, report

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
    labels_a, path_a = _labels_argument(args, dataset_dir, required=True)
    labels_b, path_b = report.read_label_file(args.against, dataset_dir)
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
    from planner import datasets
    from planner.tracking import prepare_frame

    loaded: dict = {}

    def frame_of(name: str, k: int):
        if name not in loaded:
            known = datasets.list_sequences(dataset_dir)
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

    from planner import evaluation, report, training

    if args.against is not None:
        return command_label_agreement(args)
    if args.weights and args.fit:
        raise InputError("--weights and --fit: give one of them")
    if args.fit:  # check the options before the (slow) scene loading
        training.check_alphas(_float_list(args.alphas, "--alphas", 3))
        _reading(args)
    if args.report:
        report.check_report_folder(args.report)
    if args.weights:
        parse_weights(args.weights)
    frames, dataset_dir = _training_inputs(args)
    labels, label_path = _labels_argument(args, dataset_dir, required=True)
    arrays = training.as_arrays(frames, args.m0)
    weights, origin = _weights_or_fit(args, arrays)
    known = report.known_scene_names(dataset_dir) | {a.name for a in arrays}
    start = time.perf_counter()
    result = evaluation.evaluate(arrays, labels, weights, args.m0, str(label_path), known)
    if labels.sequence_labels:
        sequences = evaluation.evaluate_sequence_labels(
            labels, _sequence_frame_loader(dataset_dir, str(label_path)), weights, args.m0, str(label_path)
        )
        result = replace(result, sequences=sequences)
    seconds = time.perf_counter() - start
    if args.report:
        _write_report(args, frames, labels, label_path, dataset_dir)
    if args.json:
        out = result.to_json()
        out["weights_origin"] = origin
        out["evaluation_seconds"] = seconds
        print(json.dumps(out))
    else:
        print(f"weights {origin}: {np.round(weights.as_array(), 3).tolist()}")
        print(evaluation.format_text(result))
    return 0


# ---------------------------------------------------------------- dnbv track: its modes and options

# What a `dnbv track` run is (`track_mode`): the paper's tracking, a --policy run, --live or the
# --benchmark, through a built sequence or a --bag recording; the label is what a refusal says.
TRACK_MODES = {
    "tracking": "the paper's tracking of a sequence",
    "tracking --bag": "the paper's tracking of a --bag recording",
    "policy": "--policy through a sequence",
    "policy --bag": "--policy through a --bag recording",
    "live": "--live through a sequence",
    "live --bag": "--live through a --bag recording",
    "benchmark": "--benchmark",
}
_SEQUENCE_RUNS = ("tracking", "policy", "live")
_BAG_RUNS = ("tracking --bag", "policy --bag", "live --bag")
_FROM_STARTS = _SEQUENCE_RUNS + _BAG_RUNS  # one sequence or recording from start views (not the benchmark)
_EVERY_MODE = tuple(TRACK_MODES)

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
    option must be entered here (tests/test_track_options.py fails on one that is not); the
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
        "benchmark": ("benchmark",),
        "seeds": ("benchmark",),
        "benchmark_dir": ("benchmark",),
        "policy": ("policy", "policy --bag", "live", "live --bag", "benchmark"),
        "live": ("live", "live --bag"),
        "labeller": _EVERY_MODE,  # raycast: a built sequence's frames only (TRACK_CHOICES)
        **{action.dest: _BAG_RUNS for action in probe._actions},
    }


def track_mode(args) -> str:
    """The mode of a `dnbv track` run, a key of `TRACK_MODES`: --benchmark over everything, then
    --live (with its --policy), --policy, the paper's tracking; each through --bag or a sequence."""
    if args.benchmark:
        return "benchmark"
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
        from planner.tracker import LIVE_POLICIES

        if args.policy not in LIVE_POLICIES:
            raise InputError(f"--live: --policy expected one of {', '.join(LIVE_POLICIES)}, got {args.policy!r}")
    for dest in ("trajectory", "trajectory_bag"):
        if dest in given and args.policy == "all":
            raise InputError(f"{given[dest]} with --policy all: expected one policy (each writes its own)")
    if "dataset_dir" in given and mode in _SEQUENCE_RUNS:
        from planner import datasets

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
            _check_output_file(path, option)
    if args.trajectory_bag:
        from planner.motion import check_bag_place

        folder = Path(args.trajectory_bag).parent
        if not folder.is_dir():
            raise InputError(f"--trajectory-bag {args.trajectory_bag}: folder {folder} not found")
        try:
            check_bag_place(args.trajectory_bag, overwrite=True)
        except InputError as error:
            raise InputError(f"--trajectory-bag {error}") from None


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


def command_track(args) -> int:
    from planner import report, sequence_tracking

    mode = check_track_options(args)  # before anything else: the options the mode does not use
    dataset_dir = Path(args.dataset_dir) if args.dataset_dir else None
    if args.m0 < 1:
        raise InputError(f"--m0: expected an integer ≥ 1, got {args.m0}")
    from planner.objective import Weights

    weights = parse_weights(args.weights) if args.weights else Weights.paper()
    given = _int_list(args.starts, "--starts") if args.starts else None
    if mode == "benchmark":
        return _track_benchmark(args, weights)
    check_track_outputs(args)  # before the work, not after
    if args.live:
        return _track_live(args, weights, given, dataset_dir)
    bag_occluders = None  # a bag's frames' occupied space, read with them (the policies' input)
    sequence = None  # a bag's: its frames' held sensors go into the JSON
    if args.bag:  # a recording through the live planner, every frame
        from planner.replay import bag_sequence_frames

        sequence = open_bag_argument(args)
        bag_read: list | None = [] if args.policy else None
        with ProgressBar(f"planning {sequence.name}") as bar:
            frames = bag_sequence_frames(sequence, bar, bag_read)
        if bag_read is not None:
            from planner.policies import Occupancy

            bag_occluders = Occupancy.of_frames(bag_read)
    else:
        with ProgressBar(f"{args.mode} frames") as bar:
            frames = report.load_sequence_frames(args.sequence, args.mode, dataset_dir, bar, args.labeller)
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
    """A JSON answer with a bag's per-frame held sensors (`planner.replay.BagSequence.held_sensors`:
    a frame without a fresh message from every sensor holds their last data), unchanged otherwise."""
    held = getattr(sequence, "held_sensors", None)
    if held is not None:
        out["held_sensors_per_frame"] = held()
    return out


def _track_benchmark(args, weights) -> int:
    """dnbv track --benchmark: every policy over the seeded dynamic scenes (built once, cached)."""
    from planner import dynamic_benchmark, policies

    seeds = _int_list(args.seeds, "--seeds") if args.seeds else list(dynamic_benchmark.SEEDS)
    for seed in seeds:
        if seed not in dynamic_benchmark.SEEDS:
            raise InputError(f"--seeds {seed}: expected seeds in 0..{max(dynamic_benchmark.SEEDS)}")
    folder = (
        Path(args.benchmark_dir)
        if args.benchmark_dir
        else Path(__file__).resolve().parents[1] / "datasets" / "benchmark"
    )
    names = policies.POLICIES if args.policy in (None, "all") else (args.policy,)
    settings = policies.PolicySettings(weights=weights, m0=args.m0)
    with ProgressBar("benchmark") as bar:
        rows = dynamic_benchmark.run_benchmark(folder, seeds, names, settings, bar)
    summary = dynamic_benchmark.summarise(rows)
    if args.json:
        print(json.dumps({"runs": rows, "summary": summary}))
        return 0
    for split in ("tuning", "held-out"):
        part = [r for r in summary if r["split"] == split]
        if part:
            print(f"{split} ({part[0]['runs']} runs per policy)")
            print(policies.format_metrics([{**r, "start": "all"} for r in part]))
    return 0


def _track_live(args, weights, starts, dataset_dir) -> int:
    """dnbv track --live --policy P: the frames fed one at a time to a live tracker per start
    (planner/tracker.py: one frame in memory, the moves' commands as they leave), the metrics and
    the time per frame; --trajectory / --trajectory-bag: each start's joint trajectory."""
    import time

    from planner import datasets, policies, sequence_tracking, tracker
    from planner.live import sequence_sensor_frame

    sequence = open_bag_argument(args) if args.bag else datasets.load_sequence(args.sequence, dataset_dir)
    starts = starts if starts is not None else list(getattr(sequence, "starts", ()) or (None,))
    settings = policies.PolicySettings(weights=weights, m0=args.m0)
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
    """One UR10 trajectory per (0-based start, `planner.motion.Trajectory`): ``path`` itself for one
    run, else ``<stem>-from<S>``; CSV for --trajectory, a ROS 2 bag for --trajectory-bag."""
    from planner import motion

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
    bag: the `planner.replay.BagSequence` the frames are of (its held sensors in the JSON)."""
    from planner import policies

    names = policies.POLICIES if args.policy == "all" else (args.policy,)
    settings = policies.PolicySettings(weights=weights, m0=args.m0)
    if occluders is None:
        from planner import datasets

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
        from planner.sequence_tracking import write_jsonl

        write_jsonl(args.decisions, [r for run in runs for r in run.decision_records(joints)])
    print(
        json.dumps(_with_held({"sequence": frames.name, "rate_hz": frames.rate_hz, "runs": rows}, bag))
        if args.json
        else policies.format_metrics(rows)
    )
    return 0


def _write_trajectories(option: str, path: str, result, frames) -> None:
    """One UR10 trajectory per tracked start: ``path`` itself for one start, else ``<stem>-from<S>``."""
    from planner import sequence_tracking

    runs = [(track.start, sequence_tracking.track_trajectory(track, frames)) for track in result.tracks]
    _write_run_trajectories(option, path, runs)


def _check_output_file(path: str, option: str) -> None:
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
    """The bag named by ``args.bag`` as a `planner.replay.BagSequence`, with a progress bar for long
    reads (a bad bag gives its one line, no bar); ``notes``: its warnings printed (stderr)."""
    import time

    from planner.replay import open_bag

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


def command_import_bag(args) -> int:
    from planner import bags

    out = Path(args.out)
    if out.exists() and not args.force:
        raise InputError(f"{out}: already exists (use --force to replace it)")
    sequence = open_bag_argument(args, notes=False)  # the import's summary says them
    source = sequence.source
    with ProgressBar("frames") as bar:
        summary = bags.import_bag(source, out, sequence.cell, progress=bar, force=args.force)
    for warning in summary["warnings"]:
        print(f"dnbv: note: {warning}", file=sys.stderr)
    print(
        f"{out}: {summary['written']} frames at {summary['rate_hz']:g} Hz from {source.path.name} "
        f"({', '.join(summary['sensors'])}; {summary['held_frames']} frames held a sensor's last data: "
        f"{summary['dropped']} dropped and {summary['stale']} stale sensor frames; {summary['skipped']} frames "
        "skipped: no point in the workcell)"
    )
    return 0


def _write_report(args, frames, labels, label_path, dataset_dir) -> Path:
    import subprocess

    from planner import report

    modes = {"both": ("keyframes", "full"), "none": ()}.get(args.tracking, (args.tracking,))
    if modes and report._datasets() is None:
        print("dnbv: note: no tracking in the report: the dynamic sequence needs planner.datasets", file=sys.stderr)
        modes = ()
    benchmark = None
    if getattr(args, "benchmark_results", None):
        from planner import tracking_report

        benchmark = tracking_report.read_benchmark(args.benchmark_results)  # before the long work
    sequences = {}
    for mode in modes:
        with ProgressBar(f"sequence {mode}") as bar:
            sequences[mode] = report.load_sequence_frames(args.sequence, mode, dataset_dir, bar, args.labeller)
    runs = _report_policy_runs(args, sequences.get("full"), dataset_dir)
    with ProgressBar("training") as bar:
        data = report.compute_report(
            frames,
            labels,
            label_path,
            args.m0,
            sequences,
            report.known_scene_names(dataset_dir) | {f.scene.name for f in frames},
            bar,
            runs,
            benchmark,
        )
    root = Path(__file__).resolve().parents[1]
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
    from planner import datasets, policies, tracking_report

    names = policies.POLICIES if choice == "all" else (choice,)
    with ProgressBar("policies") as bar:
        bar("occluding voxels", 0.0)
        occluders = policies.occluding_voxels(datasets.load_sequence(args.sequence, dataset_dir), full.frame_indices)
        bar("policies", 0.5)
        return tracking_report.policy_runs(
            full, occluders, full.starts or (11, 3, 22), names, policies.PolicySettings(m0=args.m0)
        )


def command_report(args) -> int:
    from planner.report import check_report_folder

    check_report_folder(args.directory)  # before the work, and before anything is written
    frames, dataset_dir = _training_inputs(args)
    labels, label_path = _labels_argument(args, dataset_dir, required=args.labels is not None)
    path = _write_report(args, frames, labels, label_path, dataset_dir)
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


def _add_training_options(p, labels_help: str) -> None:
    p.add_argument(
        "--scenes", help="comma-separated dataset scene names, spec files or 'demo'; default: all dataset scenes"
    )
    p.add_argument("--dataset-dir", help="dataset folder (default: the repository's datasets/)")
    p.add_argument("--labels", help=labels_help)
    p.add_argument("--m0", type=cli_integer, default=3, help="occlusion threshold (voxels), default 3")
    p.add_argument("--clean", action="store_true", help="drop NaN/inf/zero points of spec clouds")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_labeller_option(p)


def _add_reading_options(p) -> None:
    from planner.training import DEFAULT_READING, FITS, THETAS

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


def _add_labeller_option(p) -> None:
    from planner.tracking import DEFAULT_LABELLER, LABELLERS

    p.add_argument(
        "--labeller",
        choices=LABELLERS,
        default=DEFAULT_LABELLER,
        help="occluder counts from the depth images projected into the dome's cone (projective, default) "
        "or by ray traversal of the whole voxel map (raycast, the reference)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="dnbv", description="Dynamic Next Best View planner (Maniatis et al., 3DV 2017)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    plan = sub.add_parser("plan", help="next best view for one scene and start view")
    plan.add_argument("scene", help="scene spec (JSON/TOML) or 'demo' for the built-in demo scene")
    plan.add_argument("--start", type=cli_integer, required=True, help="current view, 1-based")
    plan.add_argument("--weights", help="NOCC,VIS,DIST,JT (≥ 0, summing to 1); default: the paper's")
    plan.add_argument("--m0", type=cli_integer, default=3, help="occlusion threshold (voxels), default 3")
    _add_labeller_option(plan)
    plan.add_argument("--occlude", help="views to force occluded, e.g. 1,2,5")
    plan.add_argument("--clean", action="store_true", help="drop NaN/inf/zero points and crop clouds to the workcell")
    plan.add_argument("--json", action="store_true", help="print one JSON object")
    plan.set_defaults(run=command_plan)

    demo = sub.add_parser("demo-scene", help="write the built-in demo scene (spec + PLY clouds) to a folder")
    demo.add_argument("directory")
    demo.set_defaults(run=command_demo_scene)

    train = sub.add_parser("train", help="fit the weights w to the score P̃ (eq. 13-14); --cv, --sweep")
    _add_training_options(train, "label file for the test agreement (optional)")
    train.add_argument("--alphas", default="0.5,1,2", help="α_s,α_d,α_θ of eq. 13, each > 0 (default the paper's)")
    train.add_argument("--method", choices=("exact", "slsqp"), default="exact", help="exact face enumeration or SLSQP")
    _add_reading_options(train)
    train.add_argument("--seed", type=cli_integer, default=0, help="SLSQP's random start")
    train.add_argument("--cv", action="store_true", help="cross-validate over all C(n, n/2) splits")
    train.add_argument("--sweep", action="store_true", help="all 64 α in {0.5,1,1.5,2}³, chosen by the paper's rule")
    train.set_defaults(run=command_train)

    evaluate = sub.add_parser("evaluate", help="the planner vs supervisor labels on every (scene, reachable start)")
    _add_training_options(evaluate, "label file (default: the shipped rule labels)")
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

    track = sub.add_parser(
        "track",
        help="the planner through the dynamic sequence from the three starts",
        description="Modes: the paper's tracking (default), --policy, --live --policy, --benchmark; through a "
        "sequence or a --bag recording. An option the mode does not use is refused (README: Training and "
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
        action="store_true",
        help="every --policy over the seeded benchmark of dynamic scenes "
        "(planner/dynamic_benchmark.py; built on first use into datasets/benchmark/, about 15 min), tuning and "
        "held-out seeds reported apart",
    )
    track.add_argument("--seeds", help="benchmark seeds, e.g. 0,1,2 (default all 25)")
    track.add_argument("--benchmark-dir", help="the benchmark's dataset folder (default datasets/benchmark)")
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
    _add_labeller_option(track)
    track.set_defaults(run=command_track)

    imp = sub.add_parser(
        "import-bag", help="a ROS 1 / ROS 2 bag of the cell's sensors as a sequence folder (frames at a fixed rate)"
    )
    imp.add_argument("bag", help="ROS 1 .bag file, or ROS 2 bag (folder, .db3 or .mcap file)")
    imp.add_argument("out", help="sequence folder to write (frame_NNNN/scene.json, sequence.json)")
    add_bag_options(imp)
    imp.add_argument("--force", action="store_true", help="replace OUT if it exists")
    imp.set_defaults(run=command_import_bag)

    rep = sub.add_parser(
        "report", help="Markdown report with figures: α sweep, CV weights, disagreements, domes, tracking"
    )
    rep.add_argument("directory", help="output folder (report.md, results.json, figures/)")
    _add_training_options(rep, "label file (default: the shipped rule labels, if present)")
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
    rep.set_defaults(run=command_report)

    ds = sub.add_parser("datasets", help="the eight scenes and the dynamic sequence: build, list")
    ds_actions = ds.add_subparsers(dest="action", required=True, parser_class=_Parser)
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
    label_actions = label.add_subparsers(dest="action", required=True, parser_class=_Parser)
    rule = label_actions.add_parser(
        "rule", help="label every reachable start of every scene by the rule (planner.labels)"
    )
    rule.add_argument("--output", help="label file to write (default: <dataset folder>/labels/rule.json)")
    rule.add_argument("--check", action="store_true", help="only compare with the file; exit 1 if they differ")
    rule.add_argument("--dir", help="dataset folder (default: <repo>/datasets)")
    label.set_defaults(run=command_label)

    # Commands of other installed packages (the app's `serve`), so planner/ never imports them.
    for entry in importlib.metadata.entry_points(group="dnbv.commands"):
        entry.load()(sub)

    bench = sub.add_parser("bench", help="print the speed benchmarks (medians)")
    bench.add_argument("--quick", action="store_true", help="fewer repeats")
    bench.add_argument(
        "--json",
        action="store_true",
        help="the live planner's figures as one JSON object (frame_ms, raycast_ms, "
        "octomap_ms, open3d_tsdf_ms, agreement_views, ...)",
    )
    bench.set_defaults(run=command_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    import warnings

    from planner.files import ignore_file_size_signal

    ignore_file_size_signal()  # over a file-size limit a write fails (EFBIG, one line) instead of killing dnbv
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        refuse_empty_values(parser, args)
        with warnings.catch_warnings():
            # numpy's overflow/invalid-value warnings on bad input: the input check's one line says it
            warnings.simplefilter("ignore", RuntimeWarning)
            return args.run(args)
    except InputError as error:
        print(f"dnbv: error: {error}", file=sys.stderr)
        return EXIT_USER_ERROR
    except RecursionError:
        print("dnbv: error: input nested too deeply (a spec or label file?)", file=sys.stderr)
        return EXIT_USER_ERROR


def _option_names(parser: argparse.ArgumentParser) -> dict[str, str]:
    """{dest: how the user wrote it (--opt, or the positional's name)} over every subcommand."""
    names: dict[str, str] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                for dest, name in _option_names(sub).items():
                    names.setdefault(dest, name)
        elif action.dest != "help":
            names.setdefault(action.dest, action.option_strings[-1] if action.option_strings else action.dest)
    return names


def refuse_empty_values(parser: argparse.ArgumentParser, args) -> None:
    """An option or argument given as '' (``--weights=``) is an error, never "the default"."""
    names = None
    for dest, value in vars(args).items():
        if isinstance(value, str) and not value.strip():
            names = names or _option_names(parser)
            raise InputError(f"{names.get(dest, dest)}: expected a value, got {value!r}")


if __name__ == "__main__":
    raise SystemExit(main())
