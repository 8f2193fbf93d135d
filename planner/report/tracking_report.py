"""The tracking policies in `dnbv report`: per-policy runs through the dynamic sequence
with the arm moving in real time, their timelines, and the benchmark's summary.

Pure pieces `planner.report.markdown_report` assembles: `policy_runs` (every policy from every start, the same
`planner.tracking.policies.run_policy` as `dnbv track --policy`), `figure_timelines` (per start, one strip
per policy: the target occluded in the camera, the arm in transit, each move's departure),
`figure_benchmark` (a `dnbv track --benchmark --json` summary: occluded fraction and moves per
policy, tuning and held-out seeds apart), `read_benchmark` (that file, checked) and `markdown`;
for the recorded people's built sequences (`planner.io.mocap_benchmark.sequence_timelines`),
`figure_sequence_timelines` (a panel per sequence) and `mocap_markdown`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from planner.base.errors import InputError
from planner.report.figure_files import pyplot, save_figure
from planner.tracking.policies import POLICIES, PolicySettings, Run, format_metrics, run_policy
from planner.tracking.sequence_tracking import SequenceFrames

POLICY_COLOURS = {"paper": "#7f7f7f", "hysteresis": "#1f77b4", "predictive": "#2ca02c", "oracle": "#9467bd"}


def policy_runs(
    frames: SequenceFrames,
    occluders: Sequence[np.ndarray],
    starts: Sequence[int],
    policies: Sequence[str] = POLICIES,
    settings: PolicySettings | None = None,
) -> dict[int, dict[str, Run]]:
    """{0-based start: {policy: Run}} — every policy from every reachable 1-based start."""
    settings = settings or PolicySettings()
    reachable = frames.frames[0].kinematics.reachable
    runs: dict[int, dict[str, Run]] = {}
    for start1 in starts:
        if not (1 <= start1 <= len(reachable) and reachable[start1 - 1]):
            continue
        runs[start1 - 1] = {p: run_policy(p, frames, start1 - 1, settings, occluders) for p in policies}
    return runs


def timeline_rows(run: Run) -> np.ndarray:
    """(2, K) uint8 of one run: row 0 the target occluded in the camera, row 1 the arm moving
    (in transit, or leaving: the frame a move is decided)."""
    moving = run.held < 0
    for decided, *_ in run.moves:
        moving[decided] = True
    return np.stack([run.occluded, moving]).astype(np.uint8)


def figure_timelines(runs: dict[int, dict[str, Run]], rate_hz: float, path: Path) -> str:
    """Per start a panel, per policy two strips over time (s): occluded (red) and moving (blue)."""

    panels = [
        (f"from view {start + 1}: occluded in the camera (red), arm moving (blue)", by) for start, by in runs.items()
    ]
    return _figure_strips(panels, rate_hz, path)


def figure_sequence_timelines(timelines, path: Path) -> str:
    """The recorded people's sequences (`planner.io.mocap_benchmark.SequenceTimelines`): per
    sequence a panel, per policy its strips as `figure_timelines` draws them."""

    panels = [
        (f"{name} ({split}), from view {start + 1}: occluded (red), moving (blue)", by)
        for name, (split, start, by) in timelines.runs.items()
    ]
    return _figure_strips(panels, timelines.rate_hz, path)


def _figure_strips(panels: list[tuple[str, dict[str, Run]]], rate_hz: float, path: Path) -> str:
    """One panel per (title, {policy: Run}), per policy two strips over time (s): occluded (red)
    and moving (blue), with its occluded share and moves."""

    plt = pyplot()
    policies = list(panels[0][1]) if panels else []
    fig, axes = plt.subplots(len(panels) or 1, 1, figsize=(9, 0.55 * len(policies) * max(len(panels), 1) + 1.2))
    axes = np.atleast_1d(axes)
    for ax, (title, by) in zip(axes, panels, strict=False):
        for row, policy in enumerate(policies):
            run = by[policy]
            strips = timeline_rows(run)
            t = np.arange(strips.shape[1] + 1) / rate_hz
            y = len(policies) - 1 - row
            for lane, colour in ((0, "#d62728"), (1, "#1f77b4")):
                on = strips[lane].astype(bool)
                edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
                for a, b in zip(edges[::2], edges[1::2], strict=True):
                    ax.broken_barh([(t[a], t[b] - t[a])], (y + 0.5 - 0.42 * lane, 0.38), facecolors=colour)
            ax.text(
                t[-1] * 1.01,
                y + 0.3,
                f"{100 * run.occluded.mean():.0f} % occl., {len(run.moves)} moves",
                fontsize=7,
                va="center",
            )
        ax.set_yticks([len(policies) - 1 - r + 0.3 for r in range(len(policies))], policies, fontsize=8)
        ax.set_ylim(-0.1, len(policies) + 0.1)
        ax.set_xlim(0, (len(next(iter(by.values())).held)) / rate_hz * 1.25)
        ax.set_title(title, fontsize=9)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    return save_figure(fig, path)


def figure_benchmark(summary: Sequence[dict], path: Path) -> str:
    """Occluded fraction and moves per policy, tuning and held-out seeds side by side."""

    plt = pyplot()
    policies = list(dict.fromkeys(r["policy"] for r in summary))
    splits = [s for s in ("tuning", "held-out") if any(r["split"] == s for r in summary)]
    fig, (occ_ax, moves_ax) = plt.subplots(1, 2, figsize=(9, 3.2))
    width = 0.8 / max(len(splits), 1)
    for i, split in enumerate(splits):
        rows = {r["policy"]: r for r in summary if r["split"] == split}
        x = np.arange(len(policies)) + (i - (len(splits) - 1) / 2) * width
        occ = [100 * rows[p]["occluded_fraction"] if p in rows else np.nan for p in policies]
        moves = [rows[p]["moves"] if p in rows else np.nan for p in policies]
        hatch = "//" if split == "held-out" else None
        colours = [POLICY_COLOURS.get(p, "#333333") for p in policies]
        occ_ax.bar(x, occ, width, color=colours, hatch=hatch, edgecolor="black", label=split)
        moves_ax.bar(x, moves, width, color=colours, hatch=hatch, edgecolor="black", label=split)
    for ax, title in ((occ_ax, "frames occluded in the camera (%)"), (moves_ax, "moves per run")):
        ax.set_xticks(np.arange(len(policies)), policies, fontsize=8)
        ax.set_title(title, fontsize=9)
    occ_ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def read_benchmark(path: Path | str) -> list[dict]:
    """The summary rows of a `dnbv track --benchmark [random|mocap] --json` file, each with the
    file's ``benchmark`` ("random" where the file does not say: the random benchmark's output
    has no such key) — InputError naming the file if it is not one."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: benchmark results not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise InputError(f"{path}: not a JSON file of `dnbv track --benchmark --json` ({error})") from None
    summary = data.get("summary") if isinstance(data, dict) else None
    needed = {"split", "policy", "occluded_fraction", "moves"}
    if (
        not isinstance(summary, list)
        or not summary
        or not all(isinstance(r, dict) and needed <= set(r) for r in summary)
    ):
        raise InputError(f"{path}: expected the output of `dnbv track --benchmark --json` (a summary list)")
    kind = data.get("benchmark", "random")
    if kind not in BENCHMARK_HEADINGS:
        raise InputError(f"{path}: benchmark {kind!r}: expected one of {', '.join(BENCHMARK_HEADINGS)}")
    return [{**row, "benchmark": kind} for row in summary]


#: benchmark → (the report's heading, where it comes from)
BENCHMARK_HEADINGS = {
    "random": (
        "The benchmark of dynamic scenes",
        "From `dnbv track --benchmark --json` (`planner.io.benchmark_scenes`: seeded sequences; the "
        "held-out seeds were never tuned on).",
    ),
    "mocap": (
        "The recorded people's benchmark",
        "From `dnbv track --benchmark mocap --json` (`planner.io.mocap_benchmark`: recorded arm motion "
        "placed in the cell; split by participant, the held-out participants never tuned on).",
    ),
}


def markdown(
    runs: dict[int, dict[str, Run]], figures: dict, benchmark: Sequence[dict] | None, sequence: str
) -> list[str]:
    """The report's section on the tracking policies."""
    lines = ["## Tracking with the arm in real time (sec. 8's future work)", ""]
    if not runs:
        lines += ["No sequence was tracked with the policies.", ""]
    else:
        lines += [
            f"Every frame of `{sequence}`, the UR10 moving at its joint limits (`planner.cell.motion_timing`), the "
            "target judged occluded from the camera's actual pose (`planner.tracking.policies`), the swept volume "
            "checked against each frame's seen voxels (`planner.cell.swept_volume`). "
            "As `dnbv track --policy all --mode full`.",
            "",
            "```",
            format_metrics([run.metrics() for by in runs.values() for run in by.values()]),
            "```",
            "",
            f"![policy timelines]({figures['timelines']})",
            "",
        ]
    if benchmark:
        heading, source = BENCHMARK_HEADINGS[benchmark[0].get("benchmark", "random")]
        lines += [f"### {heading}", "", source, "", "```"]
        for split in ("tuning", "held-out"):
            part = [r for r in benchmark if r["split"] == split]
            if part:
                lines += [f"{split} ({part[0].get('runs', '?')} runs per policy)"]
                lines += format_metrics([{**_complete(r), "start": "all"} for r in part]).splitlines()
        lines += ["```", "", f"![benchmark]({figures['benchmark']})", ""]
    return lines


def mocap_markdown(timelines, note: str, figures: dict) -> list[str]:
    """The report's lines on the recorded people's sequences: ``timelines``
    (`planner.io.mocap_benchmark.SequenceTimelines`) as a table and a figure, or ``note`` alone
    (one line: not built, or not asked for)."""
    lines = ["### The recorded people's sequences", ""]
    if timelines is None or not timelines.runs:
        return [*lines, note or (timelines.note if timelines is not None else ""), ""]
    policies = list(next(iter(timelines.runs.values()))[2])
    count = len(timelines.runs)
    lines += [
        f"Each built sequence of `dnbv track --benchmark mocap` (`planner.io.mocap_benchmark`: recorded arm motion "
        "placed in the cell, the counts and occupied space as cached), every policy from one start (the first "
        f"reachable of views 11, 3, 22), predictive with its occlusion history: {count} sequences × "
        f"{len(policies)} policies ran in {timelines.seconds:.0f} s (`dnbv report --mocap-timelines`). "
        f"{timelines.note}.",
        "",
        "| sequence | split | start | " + " | ".join(f"{p}: occluded, moves" for p in policies) + " |",
        "|---|---|---|" + "---|" * len(policies),
    ]
    for name, (split, start, by) in timelines.runs.items():
        cells = [f"{100 * by[p].occluded.mean():.0f} %, {len(by[p].moves)}" for p in policies]
        lines.append(f"| {name} | {split} | {start + 1} | " + " | ".join(cells) + " |")
    lines += ["", f"![recorded people's timelines]({figures['mocap_timelines']})", ""]
    return lines


def mocap_results(timelines) -> list[dict]:
    """Per (sequence, policy) the run's metrics, with ``sequence`` and ``split`` (results.json)."""
    if timelines is None:
        return []
    return [
        {"sequence": name, "split": split, **run.metrics()}
        for name, (split, _, by) in timelines.runs.items()
        for run in by.values()
    ]


def _complete(row: dict) -> dict:
    """A summary row with every column `format_metrics` prints (older files may lack some)."""
    defaults = {"path_m": 0.0, "joint_rad": 0.0, "transit_frames": 0, "plan_ms_per_frame": 0.0, "collisions": None}
    return {**defaults, **row}


def results_json(runs: dict[int, dict[str, Run]], benchmark: Sequence[dict] | None) -> dict:
    return {
        "runs": [run.metrics() for by in runs.values() for run in by.values()],
        "benchmark": list(benchmark or []),
    }
