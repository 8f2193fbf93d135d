"""The paper's whole protocol under each reading of eqs. 13–14, side by side with the paper.

A `planner.learning.weight_training.Reading` says how eq. 14 compares P_total with P̃ (as printed, with a scale
s, or with s and an offset b) and which θ eq. 13 puts in e^{−θ} (θ_t as printed, or θ_{t+1}).
`compare_readings` runs, for each reading, everything sec. 6–7 of the paper does:

* the fit at α = [0.5, 1, 2] on all scenes, with the SLSQP check from random starts and the
  flatness of eq. 14 around the optimum (`planner.learning.weight_training.check_fit`);
* the 70 cross-validation splits and the 64-α sweep with the paper's selection criteria
  (`planner.learning.cross_validation.alpha_sweep`; the splits at the paper's α are its row);
* the evaluation of the fitted w against the labels (`planner.learning.evaluation.evaluate`) and whether
  it chooses the same next view as the paper's w in each case;
* the dynamic tracking from the sequence's starts (`planner.tracking.sequence_tracking.track_frames`).

Everything is computed once from the scenes' `SceneArrays` (the terms are the same for every
reading; only eq. 13's parts switch with θ), and readings whose fitted w coincide share their
evaluation and tracking. `label_moves` reports what sets the mean move in our scenes. The JSON
carries no timings (the report's results.json stays byte-for-byte reproducible).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.core.objective import PAPER_M0, Weights
from planner.learning.cross_validation import AlphaSweep, alpha_sweep
from planner.learning.evaluation import Evaluation, evaluate
from planner.learning.weight_training import (
    PAPER_ALPHAS,
    PAPER_WEIGHTS,
    FitCheck,
    FitResult,
    Reading,
    SceneArrays,
    as_arrays,
    check_fit,
    paper_ordering,
    same_decisions,
    weight_distance,
)
from planner.tracking.sequence_tracking import SequenceFrames, SequenceTracking, track_frames

Progress = Callable[[str, float], None]
COMPARED = Reading.all(("affine", "scale", "none"))  # the default (affine/current) first


@dataclass(frozen=True)
class ReadingResult:
    """The protocol under one reading (see the module docstring).

    fit / check: at the paper's α on all scenes; sweep: 64 α × the CV splits; evaluation: the
    fitted w (paper's α) on every case, against the labels if any; same: (cases choosing the
    paper's w's next view, cases); tracking: mode → the fitted w through the sequence."""

    reading: Reading
    fit: FitResult
    check: FitCheck
    sweep: AlphaSweep
    evaluation: Evaluation
    same: tuple[int, int]
    tracking: Mapping[str, SequenceTracking] = field(default_factory=dict)
    seconds: float = float("nan")

    @property
    def weights(self) -> Weights:
        return self.fit.weights

    @property
    def distance(self) -> float:
        return weight_distance(self.fit.weights)

    @property
    def ordering(self) -> bool:
        return paper_ordering(self.fit.weights)

    @property
    def cv_ordering(self) -> int:
        """Splits (at the paper's α) whose fitted w has the paper's ordering."""
        return sum(paper_ordering(s.weights) for s in self.sweep.row_of(PAPER_ALPHAS).cv.splits)

    @property
    def n_splits(self) -> int:
        return len(self.sweep.row_of(PAPER_ALPHAS).cv.splits)

    @property
    def paper_rank(self) -> int:
        return self.sweep.rank_of(PAPER_ALPHAS)

    @property
    def tied_best(self) -> int:
        """How many α share the sweep's best key (the chosen one is the first in grid order)."""
        best = self.sweep.best.key()
        return sum(r.key() == best for r in self.sweep.rows)

    @property
    def reproduces(self) -> bool:
        """The paper's ordering on all scenes and on every split, and the paper's w's choice in
        every case: what the default reading is chosen by (docs/method-notes.md)."""
        return self.ordering and self.cv_ordering == self.n_splits and self.same[0] == self.same[1]

    def to_json(self) -> dict:
        b = self.evaluation.behaviour
        return {
            "reading": self.reading.to_json(),
            "weights": self.weights.as_dict(),
            "scale": self.fit.scale,
            "offset": self.fit.offset,
            "rms": self.fit.rms,
            "distance_to_paper": self.distance,
            "paper_ordering": self.ordering,
            "cv_splits_with_paper_ordering": self.cv_ordering,
            "cv_splits": self.n_splits,
            "check": self.check.to_json(),
            "alpha_chosen": list(self.sweep.best.alphas),
            "alpha_tied_best": self.tied_best,
            "paper_alphas_rank": self.paper_rank,
            "labelled": self.evaluation.labelled,
            "agreements": self.evaluation.agreements,
            "agreement_rate": self.evaluation.agreement_rate,
            "jumps": b.jumps,
            "mean_move_cm": None if not math.isfinite(b.mean_move_cm) else b.mean_move_cm,
            "same_decisions": self.same[0],
            "cases": self.same[1],
            "reproduces_paper": self.reproduces,
            "tracking": {mode: tracking_summary(t) for mode, t in self.tracking.items()},
        }


def tracking_summary(result: SequenceTracking) -> dict:
    """Per start: the views visited, jumps, distance and frames on an occluded view."""
    return {
        "paths": {str(t.start + 1): [int(v) + 1 for v in t.compressed_path()] for t in result.tracks},
        "jumps": int(sum(t.jumps for t in result.tracks)),
        "distance_cm": float(sum(t.distance_cm for t in result.tracks)),
        "frames_occluded": int(sum(int(t.occluded.sum()) for t in result.tracks)),
        "frames": int(sum(len(t.views) for t in result.tracks)),
    }


@dataclass(frozen=True)
class Comparison:
    """Every reading's `ReadingResult`, the paper's w on our data, and `label_moves`."""

    results: tuple[ReadingResult, ...]
    paper_evaluation: Evaluation
    paper_tracking: Mapping[str, SequenceTracking]
    moves: dict
    seconds: float

    def result(self, reading: Reading) -> ReadingResult:
        for r in self.results:
            if r.reading == reading:
                return r
        raise KeyError(reading.name)

    @property
    def reproducing(self) -> tuple[Reading, ...]:
        return tuple(r.reading for r in self.results if r.reproduces)

    def to_json(self) -> dict:
        b = self.paper_evaluation.behaviour
        return {
            "readings": [r.to_json() for r in self.results],
            "reproducing": [r.name for r in self.reproducing],
            "paper_weights_on_our_data": {
                "weights": PAPER_WEIGHTS.as_dict(),
                "agreements": self.paper_evaluation.agreements,
                "labelled": self.paper_evaluation.labelled,
                "jumps": b.jumps,
                "mean_move_cm": None if not math.isfinite(b.mean_move_cm) else b.mean_move_cm,
                "tracking": {mode: tracking_summary(t) for mode, t in self.paper_tracking.items()},
            },
            "moves": self.moves,
        }


def compare_readings(
    frames: Sequence,
    labels: Mapping[tuple[str, int], int] | None = None,
    m0: int = PAPER_M0,
    sequences: Mapping[str, SequenceFrames] | None = None,
    readings: Sequence[Reading] = COMPARED,
    known_scenes=None,
    sweeps: Mapping[Reading, AlphaSweep] | None = None,
    source: str = "labels",
    progress: Progress | None = None,
) -> Comparison:
    """Run the protocol under each of ``readings`` (see the module docstring). ``sweeps``: α
    sweeps already computed (reading → sweep, the same scenes and labels) to reuse."""
    start = time.perf_counter()
    arrays = as_arrays(frames, m0)
    evaluations: dict[tuple, Evaluation] = {}
    trackings: dict[tuple, dict[str, SequenceTracking]] = {}

    def evaluated(weights: Weights) -> Evaluation:
        key = tuple(weights.as_array())
        if key not in evaluations:
            evaluations[key] = evaluate(arrays, labels, weights, m0, source, known_scenes)
        return evaluations[key]

    def tracked(weights: Weights) -> dict[str, SequenceTracking]:
        key = tuple(weights.as_array())
        if key not in trackings:
            trackings[key] = {
                mode: track_frames(seq, getattr(seq, "starts", None) or (11, 3, 22), weights, m0)
                for mode, seq in (sequences or {}).items()
            }
        return trackings[key]

    results = []
    for k, reading in enumerate(readings):
        t = time.perf_counter()
        switched = as_arrays(arrays, m0, theta=reading.theta)
        sweep = (sweeps or {}).get(reading) or alpha_sweep(switched, m0=m0, labels=labels, reading=reading)
        fit = sweep.row_of(PAPER_ALPHAS).cv.full
        results.append(
            ReadingResult(
                reading,
                fit,
                check_fit(switched, PAPER_ALPHAS, m0, reading),
                sweep,
                evaluated(fit.weights),
                same_decisions(switched, fit.weights),
                tracked(fit.weights),
                time.perf_counter() - t,
            )
        )
        if progress:
            progress(f"reading {reading.name}", (k + 1) / len(readings))
    return Comparison(
        tuple(results),
        evaluated(PAPER_WEIGHTS),
        tracked(PAPER_WEIGHTS),
        label_moves(arrays, labels),
        time.perf_counter() - start,
    )


def label_moves(arrays: Sequence[SceneArrays], labels: Mapping[tuple[str, int], int] | None) -> dict:
    """What sets the mean move in our scenes (geodesic cm on the dome, over the cases that move).

    labels_mean_move_cm: the labels' own moves (label ≠ start); nearest_free_cm: from every
    occluded start (with a free reachable view), the distance to its nearest free reachable view,
    the least any planner that leaves occluded views must move; neighbour_cm: the mean distance
    between adjacent views (one facet step); occluded_starts: how many starts those are, and
    one_step_starts: how many of them have a free view one facet step away."""
    moves, nearest, neighbours = [], [], []
    for arr in arrays:
        cm = arr.radius * arr.geodesic * 100.0
        views = arr.views
        free = views[arr.free[views]]
        block = cm[np.ix_(views, views)] + np.diag(np.full(len(views), np.inf))
        step = block.min(axis=1)
        neighbours.extend(step.tolist())
        for start in views:
            if labels:
                wanted = labels.get((arr.name, int(start) + 1))
                if wanted is not None and wanted - 1 != start:
                    moves.append(cm[start, wanted - 1])
            if not arr.free[start] and len(free):
                nearest.append(cm[start, free].min())

    def mean(values) -> float | None:
        return float(np.mean(values)) if values else None

    one_step = max(neighbours, default=0.0) * (1.0 + 1e-9)
    return {
        "labels_moves": len(moves),
        "labels_mean_move_cm": mean(moves),
        "occluded_starts": len(nearest),
        "one_step_starts": int(sum(d <= one_step for d in nearest)),
        "nearest_free_mean_cm": mean(nearest),
        "neighbour_mean_cm": mean(neighbours),
        "neighbour_range_cm": [float(min(neighbours)), float(max(neighbours))] if neighbours else None,
    }


# ------------------------------------------------------------------ Markdown


def _w(weights: Weights) -> str:
    return "[" + ", ".join(f"{x:.3f}" for x in weights.as_array()) + "]"


def _tracks(result: Mapping[str, SequenceTracking]) -> str:
    if not result:
        return "–"
    parts = []
    for mode, t in result.items():
        s = tracking_summary(t)
        parts.append(f"{mode}: {s['jumps']} jumps, {s['frames_occluded']} of {s['frames']} frames occluded")
    return "; ".join(parts)


def markdown_lines(comparison: Comparison) -> list[str]:
    """The report's section: each reading beside the paper."""
    paper_ev = comparison.paper_evaluation

    def agree(e: Evaluation) -> str:
        return f"{e.agreements} of {e.labelled}" if e.labelled else "– (no labels)"

    def move(e: Evaluation) -> str:
        b = e.behaviour
        return f"{b.mean_move_cm:.1f} cm" if b.jumps else "–"

    lines = [
        "## The readings of eqs. 13–14 side by side",
        "",
        "Each reading runs the whole protocol: the fit at α = [0.5, 1, 2] on all scenes, the "
        f"{comparison.results[0].n_splits} CV splits, the 64-α sweep with the paper's criteria, the evaluation "
        "against the labels and the dynamic tracking. *fit*: how eq. 14 compares P_total with P̃ (affine: "
        "s·P_total + b; scale: s·P_total; none: as printed); *θ*: e^{−θ_t} as printed (current) or e^{−θ_{t+1}} "
        "(next). Ordering: w_dist > w_vis > w_nocc, w_jt as the paper's w (on all scenes; on the CV splits). "
        "Same decisions: cases where the fitted w and the paper's w choose the same next view.",
        "",
        "| reading | w = [nocc, vis, dist, jt] | distance to paper | ordering (all / splits) | α chosen "
        "(tied best) | rank of [0.5, 1, 2] | agreement with labels | jumps / mean jump | same decisions "
        "| tracking |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in comparison.results:
        e = r.evaluation
        lines.append(
            f"| {r.reading.name}{' **(default)**' if r.reading == Reading() else ''} | {_w(r.weights)} "
            f"| {r.distance:.3f} | {'yes' if r.ordering else 'no'} / {r.cv_ordering} of {r.n_splits} "
            f"| {list(r.sweep.best.alphas)} ({r.tied_best}) | {r.paper_rank} of {len(r.sweep.rows)} | {agree(e)} "
            f"| {e.behaviour.jumps} / {move(e)} | {r.same[0]} of {r.same[1]} | {_tracks(r.tracking)} |"
        )
    lines += [
        f"| the paper's w on our data | {_w(PAPER_WEIGHTS)} | 0 | yes | – | – | {agree(paper_ev)} "
        f"| {paper_ev.behaviour.jumps} / {move(paper_ev)} | – | {_tracks(comparison.paper_tracking)} |",
        "| paper | [0.080, 0.238, 0.585, 0.096] | 0 | yes | [0.5, 1, 2] | 1 | 312 of 328 | – / 14.4 cm | – | – |",
        "",
        "Flatness of eq. 14 around each optimum (the range of each w over the random simplex samples whose "
        "residual, profiled over s and b, is within 0.1 % of the best) and the SLSQP check (the paper's "
        "fmincon) from random starts:",
        "",
        "| reading | samples within 0.1 % | w_nocc | w_vis | w_dist | w_jt | SLSQP max abs(Δw) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in comparison.results:
        c = r.check
        lines.append(
            f"| {r.reading.name} | {c.flat_samples} of {c.samples} | "
            + " | ".join(f"{lo:.3f}–{hi:.3f}" for lo, hi in c.flat_range.values())
            + f" | {max(c.slsqp_gaps):.1e} |"
        )
    reproducing = comparison.reproducing
    lines += [
        "",
        (
            f"Reproducing the paper (its ordering on all scenes and on every split, and the paper's w's choice in "
            f"every case): {', '.join(r.name for r in reproducing)}."
            if reproducing
            else "No reading reproduces the paper's ordering and behaviour."
        ),
        "",
    ]
    m = comparison.moves
    if m.get("labels_mean_move_cm") is not None or m.get("nearest_free_mean_cm") is not None:

        def cm(x):
            return "–" if x is None else f"{x:.1f} cm"

        lines += [
            "**What sets the mean move** (geodesic, over the cases that move; paper 14.4 cm): the labels' own "
            f"moves {cm(m['labels_mean_move_cm'])} over {m['labels_moves']} moves; from the {m['occluded_starts']} "
            f"occluded starts the nearest free reachable view is {cm(m['nearest_free_mean_cm'])} away on average "
            f"(the least a planner that leaves occluded views can move), one facet step "
            f"({cm(m['neighbour_mean_cm'])}) for {m['one_step_starts']} of them.",
            "",
        ]
    lines += [f"Computed in {comparison.seconds:.1f} s.", ""]
    return lines


__all__ = [
    "COMPARED",
    "Comparison",
    "ReadingResult",
    "compare_readings",
    "label_moves",
    "markdown_lines",
    "tracking_summary",
]
