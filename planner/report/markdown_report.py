"""A reproducible Markdown report of training, evaluation and tracking, with PNG figures.

`compute_report` runs everything (the α sweep over the cross-validation splits, the fits, the
evaluation against a label file, the tracking through the dynamic sequence) and returns plain
data; `write_report` draws the figures (matplotlib, Agg backend) and writes ``report.md`` and
``results.json`` into a folder. Our numbers stand beside the paper's throughout.

Reproducible: nothing random except SLSQP's start (seeded), no timestamps, the label file named
with its SHA-256 and the code with its git commit, so the same inputs give the same results.json
and figures byte for byte and the same report.md except the measured times.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from planner.base.checked_files import check_output_folder, check_output_place, write_atomic
from planner.core.decision import Frame
from planner.core.objective import PAPER_M0, WEIGHT_NAMES, Weights
from planner.learning.cross_validation import SELECTION_RULE, AlphaSweep, CrossValidation, alpha_sweep
from planner.learning.eq_readings import Comparison, compare_readings
from planner.learning.eq_readings import markdown_lines as readings_markdown
from planner.learning.evaluation import DECIDERS, PAPER, Evaluation, evaluate, table_rows
from planner.learning.weight_training import (
    DEFAULT_READING,
    PAPER_ALPHAS,
    FitResult,
    Reading,
    SceneArrays,
    as_arrays,
    fit_weights,
)
from planner.report import tracking_report
from planner.report.figure_files import pyplot, save_figure
from planner.tracking.sequence_tracking import SequenceFrames, SequenceTracking

if TYPE_CHECKING:
    from planner.learning.labels import LabelFile

PAPER_TRAINING_SECONDS = 150.0
OCCLUDED_COLOUR = "#5b2c83"  # the paper's purple
FREE_COLOUR = "#f4d03f"  # the paper's yellow
UNREACHABLE_COLOUR = "#d9d9d9"
TRACK_COLOURS = ("#1f5fbf", "#1e9e3a", "#d62728")  # blue, green, red as the paper's Fig. 7f
Progress = Callable[[str, float], None]


@dataclass
class ReportData:
    frames: list[Frame]
    arrays: list[SceneArrays]
    m0: int
    label_source: str | None
    label_info: dict
    sweep: AlphaSweep
    cv_paper: CrossValidation
    cv_chosen: CrossValidation
    literal: FitResult  # eq. 14 as printed (scale "none") at the paper's α
    fit_slsqp: FitResult  # the paper's way, at the paper's α
    ours: FitResult  # fitted on all scenes at the paper's α
    evaluations: dict[str, Evaluation]  # "ours", "paper", maybe "chosen"
    tracking: dict[str, dict[str, SequenceTracking]] = field(default_factory=dict)  # mode -> weights name -> result
    timings: dict[str, float] = field(default_factory=dict)
    sequences: dict[str, SequenceFrames] = field(default_factory=dict)
    readings: Comparison | None = None  # the protocol under each reading of eqs. 13-14 (planner.learning.eq_readings)
    policy_runs: dict = field(default_factory=dict)  # {0-based start: {policy: Run}} (planner.report.tracking_report)
    benchmark: list = field(default_factory=list)  # summary rows of `dnbv track --benchmark --json`
    mocap: Any = None  # the recorded people's per-sequence runs (planner.io.mocap_benchmark.SequenceTimelines)
    mocap_note: str = ""  # one line on them where they were not run (not built, not asked for)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def compute_report(
    frames: Sequence[Frame],
    labels: LabelFile | Mapping[tuple[str, int], int] | None = None,
    label_path: Path | None = None,
    m0: int = PAPER_M0,
    sequences: dict[str, SequenceFrames] | None = None,
    known_scenes=None,
    progress: Progress | None = None,
    policy_runs: dict | None = None,
    benchmark: list | None = None,
    mocap=None,
    mocap_note: str = "",
) -> ReportData:
    """Everything the report shows. ``sequences``: {mode: SequenceFrames} already prepared;
    policy_runs: `planner.report.tracking_report.policy_runs` of the full sequence; benchmark: the
    summary of `dnbv track --benchmark --json` (`planner.report.tracking_report.read_benchmark`);
    mocap: `planner.io.mocap_benchmark.sequence_timelines` (the recorded people's built
    sequences run, one start each), or ``mocap_note`` saying in a line why not."""
    import time

    frames = list(frames)
    timings = {}
    t = time.perf_counter()
    arrays = as_arrays(frames, m0)
    timings["scene arrays"] = time.perf_counter() - t
    lookup = labels if labels is None or isinstance(labels, Mapping) else labels.lookup()
    t = time.perf_counter()
    sweep = alpha_sweep(arrays, m0=m0, labels=lookup, progress=progress)
    timings["alpha sweep"] = time.perf_counter() - t
    cv_paper = sweep.row_of(PAPER_ALPHAS).cv
    cv_chosen = sweep.best.cv
    t = time.perf_counter()
    ours = fit_weights(arrays, PAPER_ALPHAS, m0)
    timings["one fit, all scenes"] = time.perf_counter() - t
    literal = fit_weights(arrays, PAPER_ALPHAS, m0, reading=Reading("none", DEFAULT_READING.theta))
    fit_slsqp = fit_weights(arrays, PAPER_ALPHAS, m0, method="slsqp")
    source = str(label_path) if label_path else "labels"
    evaluations = {}
    t = time.perf_counter()
    evaluations["ours"] = evaluate(arrays, lookup, ours.weights, m0, source, known_scenes)
    timings["evaluation"] = time.perf_counter() - t
    evaluations["paper"] = evaluate(arrays, lookup, Weights.paper(), m0, source, known_scenes)
    if sweep.best.alphas != PAPER_ALPHAS:
        evaluations["chosen"] = evaluate(arrays, lookup, sweep.best.cv.full.weights, m0, source, known_scenes)
    t = time.perf_counter()
    readings = compare_readings(
        arrays, lookup, m0, sequences, known_scenes=known_scenes, sweeps={DEFAULT_READING: sweep}, source=source
    )
    timings["readings (protocol under each)"] = time.perf_counter() - t
    tracking: dict[str, dict[str, SequenceTracking]] = {}
    for mode in sequences or {}:  # the readings' runs: the paper's w and ours (the default reading's)
        tracking[mode] = {
            "paper": readings.paper_tracking[mode],
            "ours": readings.result(DEFAULT_READING).tracking[mode],
        }
    if mocap is not None:
        timings["recorded people's timelines"] = mocap.seconds
    info: dict[str, object] = {}
    if label_path is not None and Path(label_path).is_file():
        info = {"path": str(label_path), "sha256": _sha256(Path(label_path))}
        for key in ("labeller", "kind", "rule"):
            if hasattr(labels, key):
                info[key] = getattr(labels, key)
    info["labels"] = len(lookup or {})
    return ReportData(
        frames,
        arrays,
        m0,
        source if lookup else None,
        info,
        sweep,
        cv_paper,
        cv_chosen,
        literal,
        fit_slsqp,
        ours,
        evaluations,
        tracking,
        timings,
        dict(sequences or {}),
        readings,
        dict(policy_runs or {}),
        list(benchmark or []),
        mocap,
        mocap_note,
    )


# ------------------------------------------------------------------ figures


def dome_xy(dome, points_in_world: np.ndarray) -> np.ndarray:
    """(…, 2) top view of points on the dome: azimuthal equidistant (radius = θ in degrees,
    azimuth from the dome frame's +x), so rings of equal view angle are circles."""
    d = (np.asarray(points_in_world) - dome.target_in_world) @ dome.rotation_dome_to_world
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    theta = np.degrees(np.arccos(np.clip(d[..., 2], -1.0, 1.0)))
    phi = np.arctan2(d[..., 1], d[..., 0])
    return np.stack([theta * np.cos(phi), theta * np.sin(phi)], axis=-1)


def draw_dome(
    ax,
    frame: Frame,
    occluded: np.ndarray | None,
    arrows: Sequence[tuple[int, int, str]] = (),
    paths: Sequence[tuple[Sequence[int], str, str]] = (),
    numbers: bool = True,
    title: str = "",
):
    """The paper's Fig. 6 style: views from above, purple occluded, yellow free, grey unreachable
    (numbers only on reachable views); arrows (from, to, colour) and paths (views, colour, label),
    0-based views. ``occluded`` None: a neutral background for paths."""
    from matplotlib.patches import FancyArrowPatch, Polygon

    dome, kin = frame.dome, frame.kinematics
    corners = dome_xy(dome, dome.triangles_in_world)
    centres = dome_xy(dome, dome.positions_in_world)
    for i in range(dome.n_views):
        if not kin.reachable[i]:
            colour, hatch = UNREACHABLE_COLOUR, "///"
        elif occluded is None:
            colour, hatch = "#f2f2f2", None
        else:
            colour, hatch = (OCCLUDED_COLOUR if occluded[i] else FREE_COLOUR), None
        ax.add_patch(Polygon(corners[i], closed=True, facecolor=colour, edgecolor="white", linewidth=0.8, hatch=hatch))
        if numbers and kin.reachable[i]:
            ax.text(
                *centres[i],
                str(i + 1),
                ha="center",
                va="center",
                fontsize=6.5,
                color="white" if occluded is not None and occluded[i] else "black",
            )
    for a, b, colour in arrows:
        ax.add_patch(
            FancyArrowPatch(
                centres[a],
                centres[b],
                arrowstyle="-|>",
                mutation_scale=10,
                color=colour,
                linewidth=1.6,
                shrinkA=4,
                shrinkB=4,
                connectionstyle="arc3,rad=0.15",
            )
        )
    for k, (views, colour, label) in enumerate(paths):
        xy = centres[list(views)] + (k - 1) * 0.8  # small offset so overlapping paths stay visible
        ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, linewidth=1.8, label=label, alpha=0.9)
        ax.plot(xy[0, 0], xy[0, 1], "o", color=colour, markersize=6)
        ax.plot(xy[-1, 0], xy[-1, 1], "s", color=colour, markersize=6)
        for p, q in zip(xy[:-1], xy[1:], strict=True):
            if np.linalg.norm(q - p) > 1e-9:
                ax.add_patch(FancyArrowPatch(p, q, arrowstyle="-|>", mutation_scale=9, color=colour, linewidth=0))
    lim = np.degrees(dome.theta_lim) + 8
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for side in ax.spines.values():
        side.set_visible(False)
    if title:
        ax.set_title(title)


def figure_alpha(data: ReportData, path: Path) -> str:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    rows = data.sweep.rows
    per_split = len(data.cv_paper.splits)
    jumps = np.array([r.cv.behaviour.jumps for r in rows]) / per_split
    move = np.array([r.cv.behaviour.mean_move_cm if r.cv.behaviour.jumps else 0.0 for r in rows])
    rise = np.array([r.cv.behaviour.mean_rise_cm if r.cv.behaviour.jumps else 0.0 for r in rows])
    theta = np.array([r.alphas[2] for r in rows])
    sc = axes[0].scatter(jumps, move, c=theta, cmap="viridis", s=28)
    fig.colorbar(sc, ax=axes[0], label="α_θ")
    best, paper = data.sweep.best, data.sweep.row_of(PAPER_ALPHAS)
    for row, marker, colour, label in (
        (best, "*", "black", f"chosen {list(best.alphas)}"),
        (paper, "o", "red", "paper [0.5, 1, 2]"),
    ):
        b = row.cv.behaviour
        axes[0].scatter(
            [b.jumps / per_split],
            [b.mean_move_cm if b.jumps else 0.0],
            marker=marker,
            s=160,
            facecolors="none" if marker == "o" else colour,
            edgecolors=colour,
            linewidths=1.5,
            label=label,
        )
    axes[0].set_xlabel(f"jumps per split (test scenes, mean of {per_split} splits)")
    axes[0].set_ylabel("mean jump, geodesic cm")
    axes[0].legend(fontsize=7)
    axes[0].set_title("α sweep: the fitted planners' behaviour")
    axes[1].scatter(jumps, rise, c=theta, cmap="viridis", s=28)
    axes[1].set_xlabel("jumps per split")
    axes[1].set_ylabel("mean rise per jump, cm")
    axes[1].set_title("rise in height when the view changes")
    return save_figure(fig, path)


def figure_cv_weights(data: ReportData, path: Path) -> str:
    plt = pyplot()
    sets = [("paper α [0.5, 1, 2]", data.cv_paper)]
    if data.cv_chosen.alphas != data.cv_paper.alphas:
        sets.append((f"chosen α {list(data.cv_chosen.alphas)}", data.cv_chosen))
    fig, axes = plt.subplots(1, len(sets), figsize=(5 * len(sets), 3.8), squeeze=False)
    paper_w = Weights.paper().as_array()
    for ax, (title, cv) in zip(axes[0], sets, strict=True):
        w = cv.weights
        ax.boxplot([w[:, k] for k in range(4)], tick_labels=[f"w_{n}" for n in WEIGHT_NAMES], widths=0.5)
        ax.scatter(np.arange(1, 5), paper_w, marker="D", color="red", zorder=3, label="paper")
        ax.scatter(
            np.arange(1, 5), cv.full.weights.as_array(), marker="x", color="blue", zorder=3, label="ours, all scenes"
        )
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"{title}: {len(cv.splits)} splits")
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def figure_disagreements(data: ReportData, path: Path) -> str:
    plt = pyplot()

    evaluation = data.evaluations["ours"]
    names = [s.scene for s in evaluation.scenes]
    counts = {d: np.zeros(len(names)) for d in DECIDERS}
    for row in evaluation.disagreements:
        counts[row.decided_by][names.index(row.scene)] += 1
    fig, ax = plt.subplots(figsize=(7, 3.2))
    bottom = np.zeros(len(names))
    colours = dict(zip(DECIDERS, ("#7f7f7f", OCCLUDED_COLOUR, "#ff7f0e", "#1f77b4", "#2ca02c", "#bcbd22"), strict=True))
    for d in DECIDERS:
        if counts[d].any():
            ax.bar(names, counts[d], bottom=bottom, label=d, color=colours[d])
            bottom += counts[d]
    ax.set_ylabel("disagreements")
    ax.set_title(
        f"disagreements with the labels by deciding term: {len(evaluation.disagreements)} of "
        f"{evaluation.labelled} (paper {PAPER['disagreements']} of {PAPER['cases']})"
    )
    if bottom.any():
        ax.legend(fontsize=7)
    ax.tick_params(axis="x", rotation=30)
    return save_figure(fig, path)


def figure_scene_dome(data: ReportData, index: int, path: Path) -> str:
    plt = pyplot()
    frame, arr = data.frames[index], data.arrays[index]
    evaluation = data.evaluations["paper"]  # the planner's default weights, as the paper's Fig. 6
    arrows = []
    rows = [d for d in evaluation.disagreements if d.scene == arr.name]
    for d in rows:
        arrows.append((d.start, d.label.view, "#1e9e3a"))
        arrows.append((d.start, d.ours.view, "#d62728"))
    fig, ax = plt.subplots(figsize=(4.6, 4.6))
    draw_dome(
        ax,
        frame,
        ~arr.free,
        arrows=arrows,
        title=f"{arr.name}: {int((~arr.free).sum())} occluded, {arr.n_views - arr.n_reachable} unreachable, "
        f"{len(rows)} disagreement(s)",
    )
    return save_figure(fig, path)


def figure_tracking(data: ReportData, mode: str, weights_name: str, path: Path) -> str:
    plt = pyplot()
    result = data.tracking[mode][weights_name]
    seq_frames = _sequence_frames_of(data, mode)
    keys = sorted(result.keyframes)
    frame_numbers = list(seq_frames.frame_indices)
    panels = [(k, frame_numbers.index(result.keyframes[k])) for k in keys if result.keyframes[k] in frame_numbers]
    n = len(panels) + 1
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 4.0 * rows), squeeze=False)
    flat = axes.reshape(-1)
    for ax, (key, k) in zip(flat, panels, strict=False):
        held = [t.views[k] for t in result.tracks]
        draw_dome(
            ax,
            seq_frames.frames[k],
            result.occluded_views[k],
            numbers=True,
            title=f"({key}) frame {result.keyframes[key]}: camera on " + ", ".join(str(v + 1) for v in held),
        )
    paths = [
        (t.compressed_path(), TRACK_COLOURS[i % 3], f"start {t.start + 1}: {t.jumps} jumps, {t.distance_cm:.0f} cm")
        for i, t in enumerate(result.tracks)
    ]
    last = flat[len(panels)]
    draw_dome(last, seq_frames.frames[-1], None, paths=paths, title=f"camera paths ({mode}, {weights_name} weights)")
    last.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, -0.18))
    for ax in flat[n:]:
        ax.axis("off")
    return save_figure(fig, path)


def _sequence_frames_of(data: ReportData, mode: str) -> SequenceFrames:
    return data.sequences[mode]


# ------------------------------------------------------------------ Markdown


def _w(weights) -> str:
    w = weights.as_array() if isinstance(weights, Weights) else np.asarray(weights)
    return "[" + ", ".join(f"{x:.3f}" for x in w) + "]"


def _a(alphas) -> str:
    return "[" + ", ".join(f"{x:g}" for x in alphas) + "]"


def _num(x, fmt="{:.1f}") -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)


def markdown(data: ReportData, figures: dict, inputs: dict) -> str:
    ev = data.evaluations["ours"]
    ev_paper = data.evaluations["paper"]
    sweep = data.sweep
    paper_row = sweep.row_of(PAPER_ALPHAS)
    per_split = len(data.cv_paper.splits)
    lines = [
        "# DNBV: training, evaluation and tracking report",
        "",
        "Reproduces sec. 6–7 of Maniatis et al., *Dynamic Next Best View* (3DV 2017) on our data. Generated by "
        "`dnbv report`; every number below is recomputed from the inputs listed at the end.",
        "",
    ]

    def disagreement_cell(e: Evaluation) -> str:
        rate = e.agreement_rate  # None exactly when nothing is labelled
        if rate is None:
            return "– (no labels)"
        return f"{len(e.disagreements)} of {e.labelled} ({100 * rate:.1f} % agree)"

    lines += [
        "## Summary: ours beside the paper's",
        "",
        f"| quantity | ours (w fitted at α = [0.5, 1, 2], reading {data.ours.reading.name}) | the paper's w on our "
        "data | paper |",
        "| --- | --- | --- | --- |",
        f"| cases (scene, reachable start) | {ev.cases} | {ev_paper.cases} | 328 |",
        f"| disagreements with the labels | {disagreement_cell(ev)} | {disagreement_cell(ev_paper)} "
        "| 16 of 328 (95.1 %) |",
        f"| mean geodesic move per jump | {_num(ev.behaviour.mean_move_cm)} cm "
        f"| {_num(ev_paper.behaviour.mean_move_cm)} cm | 14.4 cm |",
        f"| jumps (cases where the view changes) | {ev.behaviour.jumps} | {ev_paper.behaviour.jumps} | – |",
        f"| w = [w_nocc, w_vis, w_dist, w_jt] | {_w(data.ours.weights)} | {_w(Weights.paper())} "
        "| [0.080, 0.238, 0.585, 0.096] |",
        f"| α chosen by the sweep | {_a(sweep.best.alphas)} | | [0.5, 1, 2] |",
        f"| training (64 α × {per_split} splits) | {data.timings.get('alpha sweep', float('nan')):.2f} s "
        "| | ≈ 2.5 min (Matlab) |",
        "",
    ]
    lines += [
        f"[0.5, 1, 2] {'is' if sweep.best.key() == paper_row.key() else 'is not'} the choice of our sweep: it ranks "
        f"{sweep.rank_of(PAPER_ALPHAS)} of {len(sweep.rows)} under the rule below.",
        "",
    ]

    if data.readings is not None:
        lines += readings_markdown(data.readings)
    slsqp_gap = np.abs(data.fit_slsqp.weights.as_array() - data.ours.weights.as_array()).max()
    lines += [
        "## Training (sec. 6.1)",
        "",
        f"Reading {data.ours.reading.name}: eq. 13 with {data.ours.reading.text.split(', ')[1]} and d = r·θ_{{t+1,t}} "
        "in metres; eq. 14 over all ordered pairs (next, current) of reachable views, staying included. P_total's "
        "terms are those the planner uses (P_vis, P_dist, P_jt normalised over the reachable views, P_nocc the "
        "0/1 indicator), so P_total ≤ 1 while P̃ is of the order of α_s + α_d + α_θ. Fitting eq. 14 as printed "
        "then puts all weight on the one unnormalised term:",
        "",
        f"* eq. 14 as printed (Σw = 1, no scale), α = [0.5, 1, 2]: w = {_w(data.literal.weights)}, "
        f"rms {data.literal.rms:.3f};",
        f"* fitting {data.ours.reading.text.split(', ')[0]} (s ≥ 0, b free; the planner's argmax is unchanged by "
        f"either): w = {_w(data.ours.weights)}, s = {data.ours.scale:.2f}, b = {data.ours.offset:.2f}, "
        f"rms {data.ours.rms:.3f} — **our weights** in this report;",
        f"* the paper's way (SLSQP from a random uniform start): w = {_w(data.fit_slsqp.weights)} "
        f"(max difference to the exact solution {slsqp_gap:.1e}).",
        "",
    ]
    lines += [
        "### α sweep",
        "",
        f"Selection rule: {SELECTION_RULE}.",
        "",
        f"![α sweep]({figures['alpha']})",
        "",
        f"Behaviour of the planner fitted on each training split, on that split's test scenes, pooled over the "
        f"{per_split} splits (jumps are per split, i.e. divided by {per_split}); w fitted on all scenes.",
        "",
        "| rank | α = [α_s, α_d, α_θ] | jumps / split | mean jump (cm) | mean rise (cm) | left on occluded "
        "| w (all scenes) | test agreement |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    order = sorted(range(len(sweep.rows)), key=lambda k: (sweep.rows[k].key(), k))
    for rank, k in enumerate(order, start=1):
        r = sweep.rows[k]
        b = r.cv.behaviour
        agree = r.cv.to_json()["test_agreement_pooled"]
        mark = " **(chosen)**" if k == sweep.chosen else (" *(paper)*" if r.alphas == PAPER_ALPHAS else "")
        lines.append(
            f"| {rank} | {_a(r.alphas)}{mark} | {b.jumps / per_split:.1f} | {_num(b.mean_move_cm)} | "
            f"{_num(b.mean_rise_cm)} | {b.occluded_ends / per_split:.1f} | {_w(r.cv.full.weights)} | "
            f"{_num(None if agree is None else 100 * agree)} % |"
        )
    lines.append("")
    lines += ["### Cross-validation", "", f"![CV weights]({figures['cv']})", ""]
    cv_sets = [("paper α [0.5, 1, 2]", data.cv_paper)]
    if data.cv_chosen.alphas != data.cv_paper.alphas:
        cv_sets.append((f"chosen α {_a(data.cv_chosen.alphas)}", data.cv_chosen))
    for title, cv in cv_sets:
        j = cv.to_json()
        spread = j["weights_spread"]
        pooled = j["test_agreement_pooled"]
        lines += [
            f"**{title}** over {len(cv.splits)} splits (train on {len(cv.splits[0].train)}, test on "
            f"{len(cv.splits[0].test)}): train rms {j['train_rms_mean']:.4f}, test rms {j['test_rms_mean']:.4f}, "
            f"test agreement {_num(None if pooled is None else 100 * pooled)} %.",
            "",
            "| weight | mean | std | min | max | all scenes | paper |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for k, name in enumerate(WEIGHT_NAMES):
            s = spread[name]
            lines.append(
                f"| w_{name} | {s['mean']:.3f} | {s['std']:.3f} | {s['min']:.3f} | {s['max']:.3f} | "
                f"{cv.full.weights.as_array()[k]:.3f} | {Weights.paper().as_array()[k]:.3f} |"
            )
        lines += [
            "",
            f"<details><summary>per split ({len(cv.splits)})</summary>",
            "",
            "| train | test | w | train rms | test rms | test agreement | test jumps |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for split in cv.splits:
            agree = split.test_agreement
            lines.append(
                f"| {', '.join(split.train)} | {', '.join(split.test)} | {_w(split.weights)} | "
                f"{split.train_rms:.4f} | {split.test_rms:.4f} | "
                f"{_num(None if agree is None else 100 * agree)} % | {split.behaviour.jumps} |"
            )
        lines += ["", "</details>", ""]
    lines += ["## Evaluation against the labels (sec. 7.3)", ""]
    if not ev.labelled:
        lines += ["No labels were given: only the planner's behaviour is reported.", ""]
    else:
        counts = {k: v for k, v in ev.decided_counts().items() if v}
        lines += [
            f"Labels: `{data.label_source}`. With our weights {len(ev.disagreements)} of {ev.labelled} cases "
            f"disagree (paper: 16 of 328); decided by: "
            + (", ".join(f"{k} {v}" for k, v in counts.items()) or "–")
            + '. "Decided by": the term with the largest share w_k·(T_k[ours] − T_k[label]) of the margin '
            "P_total(ours) − P_total(label); *unreachable* when the label's view cannot be reached.",
            "",
            f"![disagreements]({figures['disagreements']})",
            "",
            "Table 1 style (distance: geodesic from the start, m; joints: joint distance from the start, rad, "
            "'-' unreachable; angle: the end's view angle θ, rad):",
            "",
            "| scene | start | end | who | distance | joints | angle | occluded | decided by |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for row in table_rows(ev):
            joints = "-" if row["joints_rad"] is None else f"{row['joints_rad']:.2f}"
            lines.append(
                f"| {row['scene']} | {row['start']} | {row['end']} | {row['who']} | {row['distance_m']:.2f} | "
                f"{joints} | {row['angle_rad']:.2f} | {'yes' if row['occluded'] else 'no'} | "
                f"{row['decided_by'] if row['who'] == 'ours' else ''} |"
            )
        lines += [
            "",
            "Paper's Table 1 for comparison: scn 4 43→21 (0.30, 0.17, 0.44) vs label 22 (0.36, 0.24, 0.35); "
            "scn 7 27→1 (0.54, 1.87, 0.17) vs labels 6 (0.48, -, 0.17) and 7 (0.31, -, 0.36).",
            "",
        ]
        if len(data.evaluations) > 1:
            lines += ["| weights | disagreements | mean jump (cm) | jumps |", "| --- | --- | --- | --- |"]
            for name, e in data.evaluations.items():
                lines.append(
                    f"| {name} {_w(e.weights)} | {disagreement_cell(e)} | {_num(e.behaviour.mean_move_cm)} | "
                    f"{e.behaviour.jumps} |"
                )
            lines.append("")
    lines += [
        "### Dome occlusion maps (as the paper's Fig. 6)",
        "",
        "Top view, view angle as radius; purple occluded, yellow free, hatched grey unreachable; numbers on the "
        "reachable views; green arrow: the label's move, red: the planner's with the paper's weights (its "
        "default), disagreements only.",
        "",
    ]
    for name, fig in figures["domes"]:
        lines.append(f"![{name}]({fig})")
    lines.append("")
    lines += ["## Dynamic tracking (sec. 7.4)", ""]
    if not data.tracking:
        lines += ["No sequence was tracked.", ""]
    for mode, by_weights in data.tracking.items():
        lines += [f"### {mode} mode", ""]
        lines += [
            "| weights | start | views visited | jumps | distance (cm) | joints (rad) | frames on an occluded view "
            "| occlusion hits |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for wname, result in by_weights.items():
            for t in result.tracks:
                visited = " → ".join(str(v + 1) for v in t.compressed_path())
                lines.append(
                    f"| {wname} | {t.start + 1} | {visited} | {t.jumps} | {t.distance_cm:.1f} | "
                    f"{t.joint_distance_rad:.2f} | {int(t.occluded.sum())} of {len(t.views)} | {int(t.hit.sum())} |"
                )
        lines.append("")
        for wname in by_weights:
            lines.append(f"![tracking {mode} {wname}]({figures['tracking'][(mode, wname)]})")
        lines.append("")
    lines += [
        "Paper (Fig. 7f, keyframes, its own view numbering): 11 → 11 → 11 → 2 → 3 → 22, "
        "3 → 19 → 40 → 4 → 3 → 22, 22 → 22 → 23 → 23 → 23 → 23 (from a commented-out list in the paper's "
        "source; the figure itself is not in the text).",
        "",
    ]

    if data.policy_runs or data.benchmark:
        sequence = data.sequences["full"].name if "full" in data.sequences else "the sequence"
        lines += tracking_report.markdown(data.policy_runs, figures, data.benchmark, sequence)
    if data.mocap is not None or data.mocap_note:
        lines += tracking_report.mocap_markdown(data.mocap, data.mocap_note, figures)
    lines += ["## Inputs", ""]
    for key, value in inputs.items():
        lines.append(f"* {key}: {value}")
    lines.append("")
    return "\n".join(lines)


def results_json(data: ReportData) -> dict:

    return {
        "m0": data.m0,
        "scenes": [a.name for a in data.arrays],
        "labels": data.label_info,
        "fit": {"ours": data.ours.to_json(), "literal_eq14": data.literal.to_json(), "slsqp": data.fit_slsqp.to_json()},
        "alpha_sweep": data.sweep.to_json(),
        "cross_validation": {"paper_alphas": data.cv_paper.to_json(), "chosen_alphas": data.cv_chosen.to_json()},
        "evaluation": {name: e.to_json() for name, e in data.evaluations.items()},
        "tracking": {mode: {w: r.to_json() for w, r in by.items()} for mode, by in data.tracking.items()},
        "readings": None if data.readings is None else data.readings.to_json(),
        "policies": tracking_report.results_json(data.policy_runs, data.benchmark),
        "mocap_sequences": tracking_report.mocap_results(data.mocap),
        "paper": {"weights": Weights.paper().as_dict(), "alphas": list(PAPER_ALPHAS), **PAPER},
    }


def write_report(
    directory: Path, data: ReportData, inputs: dict | None = None, progress: Progress | None = None
) -> Path:
    """Draw the figures and write ``report.md`` and ``results.json`` into ``directory`` (each
    file a checked write, planner.base.checked_files; the places checked before anything is written)."""

    directory = check_report_folder(directory)
    figures_dir = directory / "figures"
    figures_dir.mkdir(parents=True, exist_ok=True)
    inputs = dict(inputs or {})
    inputs.setdefault("python", platform.python_version())
    import matplotlib
    import scipy

    inputs.setdefault(
        "numpy / scipy / matplotlib", f"{np.__version__} / {scipy.__version__} / {matplotlib.__version__}"
    )
    steps = 4 + len(data.frames) + sum(len(v) for v in data.tracking.values())
    done = 0

    def step(message):
        nonlocal done
        done += 1
        if progress:
            progress(message, done / steps)

    figures: dict = {}
    figures["alpha"] = "figures/" + figure_alpha(data, figures_dir / "alpha_sweep.png")
    step("α figure")
    figures["cv"] = "figures/" + figure_cv_weights(data, figures_dir / "cv_weights.png")
    step("CV figure")
    figures["disagreements"] = "figures/" + figure_disagreements(data, figures_dir / "disagreements.png")
    step("disagreements figure")
    figures["domes"] = []
    for k, arr in enumerate(data.arrays):
        safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in arr.name)
        figures["domes"].append((arr.name, "figures/" + figure_scene_dome(data, k, figures_dir / f"dome_{safe}.png")))
        step(f"dome {arr.name}")
    figures["tracking"] = {}
    for mode, by in data.tracking.items():
        for wname in by:
            figures["tracking"][(mode, wname)] = "figures/" + figure_tracking(
                data, mode, wname, figures_dir / f"tracking_{mode}_{wname}.png"
            )
            step(f"tracking {mode} {wname}")

    if data.policy_runs:
        rate = data.sequences["full"].rate_hz if "full" in data.sequences else 30.0
        figures["timelines"] = "figures/" + tracking_report.figure_timelines(
            data.policy_runs, rate, figures_dir / "policy_timelines.png"
        )
    if data.benchmark:
        figures["benchmark"] = "figures/" + tracking_report.figure_benchmark(
            data.benchmark, figures_dir / "policy_benchmark.png"
        )
    if data.mocap is not None and data.mocap.runs:
        figures["mocap_timelines"] = "figures/" + tracking_report.figure_sequence_timelines(
            data.mocap, figures_dir / "mocap_timelines.png"
        )
    text = markdown(data, figures, inputs)
    path = directory / "report.md"
    results = json.dumps(results_json(data), indent=1, sort_keys=True, default=_json_default) + "\n"
    write_atomic(directory / "results.json", results.encode("utf-8"))
    write_atomic(path, text.encode("utf-8"))  # last: a report.md always matches its results and figures
    step("markdown")
    return path


def check_report_folder(directory) -> Path:
    """The report folder: InputError (one line) unless it and its report.md, results.json and
    figures/ can be written. The CLI calls it before the work, `write_report` before any write."""

    directory = check_output_folder(directory, "report folder")
    check_output_folder(directory / "figures", "report folder")
    for name in ("report.md", "results.json"):
        check_output_place(directory / name, "report folder")
    return directory


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


__all__ = ["ReportData", "compute_report", "dome_xy", "draw_dome", "markdown", "results_json", "write_report"]


# ------------------------------------------------------------------ inputs for the CLI (datasets, specs, labels)
