"""Agreement of the planner with supervisor labels (paper sec. 7.3, Table 1).

A *case* is a (scene, reachable start view) pair: 41 × 8 = 328 in the paper. For each case the
planner's next view (eq. 15, `planner.learning.weight_training.decide`, identical to `planner.core.decision.next_view`)
is compared with the label's. Every disagreement gets a row like the paper's Table 1 for both
ends (ours and the label's): geodesic distance from the start (m), joint distance from the start
(rad, "-" when the end is unreachable) and the end's view angle θ (rad), plus which term decided it.

**Which term decided it** (our definition; the paper names "unreachable", "joint distance" and
occlusion informally): for start j, our end o and the label's end ℓ,

* ``unreachable`` — ℓ is not a reachable view: the planner can never choose it;
* otherwise the margin P_total(o|j) − P_total(ℓ|j) = Σ_k c_k with c_k = w_k (T_k[o, j] − T_k[ℓ, j])
  splits over the four terms; the row is decided by the term with the largest c_k, the one that
  favours our end over the label's the most: ``occlusion`` (P_nocc), ``view angle`` (P_vis),
  ``geodesic distance`` (P_dist) or ``joint distance`` (P_jt);
* ``tie`` — the margin is within 1e-12 (the argmax's tie-break chose).

Each row also lists the contributions c_k and the *pivotal* terms: those whose contribution alone
exceeds the margin (without them the label's end would have won).

Labels are {(scene, start 1-based): next 1-based} mappings, or a `planner.learning.labels.LabelFile`
(anything with ``lookup()``). Labels for starts that are unreachable here are not cases: they are
counted as ignored. Labels naming unknown scenes or views outside 1..N are input errors.

Labels of sequence frames (`planner.learning.labels.SequenceLabel`: in frame k of a sequence, from the
view held there, the next view) are cases of their own, reported in a separate row per sequence
(`evaluate_sequence_labels`): the planner's next view at frame k from the labelled start,
against the label's. They are not among the paper's 328.

`label_agreement` compares two label files with each other (no planner): percent agreement and
Cohen's κ over the cases both label (`dnbv evaluate --labels A --against B`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.base import validate
from planner.base.errors import InputError
from planner.base.natural_order import natural_key
from planner.core.objective import PAPER_M0, WEIGHT_NAMES, Weights
from planner.learning.weight_training import (
    ARGMAX_TOLERANCE,
    Behaviour,
    SceneArrays,
    as_arrays,
    behaviour_of,
    check_m0,
    decide,
)

TERM_NAMES = {"nocc": "occlusion", "vis": "view angle", "dist": "geodesic distance", "jt": "joint distance"}
DECIDERS = ("unreachable", "occlusion", "joint distance", "geodesic distance", "view angle", "tie")
PAPER = {"cases": 328, "disagreements": 16, "mean_move_cm": 14.4}
#: The built-in demo scene (`planner.io.synth.kinect_simulator.demo_scene`, ``--scenes demo``): the app lets people
#: label it, but its cases are never the dataset's; label agreements over all scenes leave it out.
DEMO_SCENE = "demo"
#: The fewest common cases for which the app states Cohen's κ (our choice). κ's standard error
#: is about √(p_o (1 − p_o) / n) / (1 − p_e) (Cohen 1960): ≈ 0.1 at n = 20 for p_o = 0.8, p_e = 0.1,
#: so κ is known to about ± 0.2; with fewer it says little (one case always gives κ = 1).
KAPPA_MIN_CASES = 20


def label_lookup(labels) -> dict[tuple[str, int], int]:
    """{(scene, start): next} (1-based) from a LabelFile (``.lookup()``) or a mapping."""
    if labels is None:
        return {}
    if hasattr(labels, "lookup"):
        labels = labels.lookup()
    out = {}
    try:
        for key, value in dict(labels).items():
            scene, start = key
            out[(str(scene), validate.integer(start, "labels: start"))] = validate.integer(value, "labels: next")
    except (TypeError, ValueError) as error:
        if isinstance(error, InputError):
            raise
        raise InputError("labels: expected a LabelFile or a mapping {(scene, start): next}") from None
    return out


def check_labels(
    lookup: Mapping[tuple[str, int], int],
    arrays: Sequence[SceneArrays],
    source: str = "labels",
    known_scenes: Iterable[str] | None = None,
) -> list[tuple[str, int]]:
    """Raise InputError (one line naming ``source`` and the entry) for labels of unknown scenes or
    with views outside 1..N. Returns the labelled (scene, start) whose start is unreachable here
    (not cases; the caller reports them as ignored)."""
    by_name = {a.name: a for a in arrays}
    known = set(by_name) | set(known_scenes or ())
    ignored = []
    for (scene, start), nxt in sorted(lookup.items()):
        if scene not in known:
            raise InputError(f"{source}: label for unknown scene {scene!r} (known: {', '.join(sorted(known))})")
        arr = by_name.get(scene)
        if arr is None:
            continue  # a known scene that is not evaluated now
        for what, view in (("start", start), ("next", nxt)):
            if not 1 <= view <= arr.n_views:
                raise InputError(
                    f"{source}: {scene} start {start}: {what} view {view} is not a view (1..{arr.n_views})"
                )
        if not arr.reachable[start - 1]:
            ignored.append((scene, start))
    return ignored


@dataclass(frozen=True)
class End:
    """One end of a transition from the start: a Table-1 row's numbers (0-based view)."""

    view: int
    reachable: bool
    geodesic_m: float
    joint_rad: float  # NaN when unreachable
    angle_rad: float
    occluded: bool

    def to_json(self) -> dict:
        return {
            "view": self.view + 1,
            "reachable": self.reachable,
            "geodesic_distance_m": self.geodesic_m,
            "joint_distance_rad": None if not math.isfinite(self.joint_rad) else self.joint_rad,
            "view_angle_rad": self.angle_rad,
            "occluded": self.occluded,
        }


@dataclass(frozen=True)
class Disagreement:
    scene: str  # the scene's name, or the sequence's when ``frame`` is set
    start: int  # 0-based
    ours: End
    label: End
    contributions: dict  # term name -> w_k (T_k[ours] − T_k[label]); empty when the label is unreachable
    margin: float  # P_total(ours) − P_total(label); NaN when the label is unreachable
    decided_by: str
    pivotal: tuple[str, ...]
    frame: int | None = None  # the sequence's frame (0-based) of a sequence label's case

    def to_json(self) -> dict:
        where = {"scene": self.scene} if self.frame is None else {"sequence": self.scene, "frame": self.frame}
        return {
            **where,
            "start": self.start + 1,
            "ours": self.ours.to_json(),
            "label": self.label.to_json(),
            "decided_by": self.decided_by,
            "pivotal": list(self.pivotal),
            "margin": None if not math.isfinite(self.margin) else self.margin,
            "contributions": {TERM_NAMES[k]: v for k, v in self.contributions.items()},
        }


@dataclass(frozen=True)
class SceneEvaluation:
    scene: str
    cases: int
    labelled: int
    agreements: int
    next_views: np.ndarray  # (n,) 0-based next for each reachable start
    starts: np.ndarray  # (n,) 0-based reachable starts


@dataclass(frozen=True)
class SequenceEvaluation:
    """The planner against one sequence's frame labels: ``labelled`` cases (frame, reachable
    start), ``agreements`` of them; ``disagreements`` (rows with ``frame`` set); ``ignored``:
    (frame, start 1-based) labels whose start is unreachable (not cases)."""

    sequence: str
    labelled: int
    agreements: int
    disagreements: tuple[Disagreement, ...]
    ignored: tuple[tuple[int, int], ...] = ()

    def to_json(self) -> dict:
        return {
            "sequence": self.sequence,
            "labelled": self.labelled,
            "agreements": self.agreements,
            "disagreements": len(self.disagreements),
            "agreement_rate": self.agreements / self.labelled if self.labelled else None,
            "ignored_unreachable_starts": [{"frame": f, "start": s} for f, s in self.ignored],
            "rows": [d.to_json() for d in self.disagreements],
        }


@dataclass(frozen=True)
class Evaluation:
    weights: Weights
    m0: int
    source: str
    scenes: tuple[SceneEvaluation, ...]
    disagreements: tuple[Disagreement, ...]
    behaviour: Behaviour  # over all cases, labelled or not
    ignored: tuple[tuple[str, int], ...] = ()
    unlabelled: tuple[tuple[str, int], ...] = field(default=())
    sequences: tuple[SequenceEvaluation, ...] = ()  # sequence labels, a row each (not among ``cases``)

    @property
    def cases(self) -> int:
        return sum(s.cases for s in self.scenes)

    @property
    def labelled(self) -> int:
        return sum(s.labelled for s in self.scenes)

    @property
    def agreements(self) -> int:
        return sum(s.agreements for s in self.scenes)

    @property
    def agreement_rate(self) -> float | None:
        return self.agreements / self.labelled if self.labelled else None

    def decided_counts(self) -> dict[str, int]:
        counts = {name: 0 for name in DECIDERS}
        for d in self.disagreements:
            counts[d.decided_by] += 1
        return counts

    def to_json(self) -> dict:
        b = self.behaviour
        return {
            "source": self.source,
            "weights": self.weights.as_dict(),
            "m0": self.m0,
            "cases": self.cases,
            "labelled": self.labelled,
            "agreements": self.agreements,
            "disagreements": len(self.disagreements),
            "agreement_rate": self.agreement_rate,
            "mean_move_cm": None if not math.isfinite(b.mean_move_cm) else b.mean_move_cm,
            "mean_move_all_cm": None if not math.isfinite(b.mean_move_all_cm) else b.mean_move_all_cm,
            "behaviour": b.to_json(),
            "decided_by": self.decided_counts(),
            "per_scene": [
                {
                    "scene": s.scene,
                    "cases": s.cases,
                    "labelled": s.labelled,
                    "agreements": s.agreements,
                    "disagreements": s.labelled - s.agreements,
                }
                for s in self.scenes
            ],
            "ignored_unreachable_starts": [{"scene": sc, "start": st} for sc, st in self.ignored],
            "unlabelled_cases": [{"scene": sc, "start": st} for sc, st in self.unlabelled],
            "rows": [d.to_json() for d in self.disagreements],
            "sequences": [q.to_json() for q in self.sequences],
            "paper": dict(PAPER),
        }


def _end(arr: SceneArrays, start: int, view: int) -> End:
    reachable = bool(arr.reachable[view])
    return End(
        int(view),
        reachable,
        float(arr.radius * arr.geodesic[start, view]),
        float(arr.joint_distances[start, view]) if reachable else float("nan"),
        float(arr.theta[view]),
        bool(not arr.free[view]),
    )


def explain(arr: SceneArrays, weights: Weights, start: int, ours: int, label: int) -> Disagreement:
    """The Table-1 row and the deciding term for one disagreement (0-based views)."""
    ours_end, label_end = _end(arr, start, ours), _end(arr, start, label)
    if not label_end.reachable:
        return Disagreement(arr.name, int(start), ours_end, label_end, {}, float("nan"), "unreachable", ())
    pos = {int(v): k for k, v in enumerate(arr.views)}
    j, o, lab = pos[int(start)], pos[int(ours)], pos[int(label)]
    w = weights.as_array()
    contributions = {
        name: float(w[k] * (arr.terms[k, o, j] - arr.terms[k, lab, j])) for k, name in enumerate(WEIGHT_NAMES)
    }
    margin = float(sum(contributions.values()))
    if margin <= ARGMAX_TOLERANCE:
        decided = "tie"
        pivotal: tuple[str, ...] = ()
    else:
        top = max(WEIGHT_NAMES, key=lambda k: (contributions[k], -WEIGHT_NAMES.index(k)))
        decided = TERM_NAMES[top]
        pivotal = tuple(TERM_NAMES[k] for k in WEIGHT_NAMES if contributions[k] > margin)
    return Disagreement(arr.name, int(start), ours_end, label_end, contributions, margin, decided, pivotal)


def evaluate(
    frames: Sequence,
    labels=None,
    weights: Weights = Weights.paper(),
    m0: int = PAPER_M0,
    source: str = "labels",
    known_scenes: Iterable[str] | None = None,
) -> Evaluation:
    """The planner against ``labels`` on every (scene, reachable start) case of ``frames``
    (Frames or `SceneArrays` built at ``m0``). Without labels only the behaviour is reported."""
    m0 = check_m0(m0)
    weights = validate.instance(weights, "weights", Weights, "planner.core.objective.Weights").validated()
    arrays = as_arrays(frames, m0)
    if labels is not None and hasattr(labels, "labels") and not getattr(labels, "n_labels", len(labels.labels)):
        raise InputError(f"{source}: field 'labels': the list is empty; expected at least one label")
    lookup = label_lookup(labels)
    ignored = check_labels(lookup, arrays, source, known_scenes) if lookup else []
    w = weights.as_array()
    scenes, rows, unlabelled = [], [], []
    behaviour = Behaviour.empty()
    for arr in arrays:
        nxt = decide(arr, w)
        behaviour = behaviour + behaviour_of(arr, nxt)
        labelled = agreements = 0
        for start, ours in zip(arr.views, nxt, strict=False):
            wanted = lookup.get((arr.name, int(start) + 1))
            if wanted is None:
                if lookup:
                    unlabelled.append((arr.name, int(start) + 1))
                continue
            labelled += 1
            if wanted - 1 == ours:
                agreements += 1
            else:
                rows.append(explain(arr, weights, int(start), int(ours), wanted - 1))
        scenes.append(SceneEvaluation(arr.name, len(arr.views), labelled, agreements, nxt, arr.views.copy()))
    return Evaluation(weights, m0, source, tuple(scenes), tuple(rows), behaviour, tuple(ignored), tuple(unlabelled))


def evaluate_sequence_labels(
    labels,
    frame_of: Callable[[str, int], object],
    weights: Weights = Weights.paper(),
    m0: int = PAPER_M0,
    source: str = "labels",
) -> tuple[SequenceEvaluation, ...]:
    """The planner against the sequence labels of ``labels`` (a `planner.learning.labels.LabelFile`): for
    each labelled frame, eq. 15's next view from each labelled start, a `SequenceEvaluation` per
    sequence (in the file's order). ``frame_of(sequence, k)``: the planner Frame of frame k (0-based);
    it raises InputError for an unknown sequence or a frame out of range. Labels whose views lie
    outside 1..N are input errors naming ``source``."""
    m0 = check_m0(m0)
    weights = validate.instance(weights, "weights", Weights, "planner.core.objective.Weights").validated()
    w = weights.as_array()
    by_frame: dict[str, dict[int, list]] = {}
    for label in getattr(labels, "sequence_labels", ()):
        by_frame.setdefault(label.sequence, {}).setdefault(int(label.frame), []).append(label)
    out = []
    for sequence, frames in by_frame.items():
        labelled = agreements = 0
        rows, ignored = [], []
        for k in sorted(frames):
            arr = as_arrays([frame_of(sequence, k)], m0)[0]
            ours = dict(zip((int(v) for v in arr.views), (int(n) for n in decide(arr, w)), strict=True))
            for label in sorted(frames[k], key=lambda x: x.start):
                for what, view in (("start", label.start), ("next", label.next)):
                    if not 1 <= view <= arr.n_views:
                        raise InputError(
                            f"{source}: {sequence} frame {k} start {label.start}: {what} view {view} "
                            f"is not a view (1..{arr.n_views})"
                        )
                start = label.start - 1
                if start not in ours:
                    ignored.append((k, label.start))
                    continue
                labelled += 1
                if ours[start] == label.next - 1:
                    agreements += 1
                else:
                    row = explain(arr, weights, start, ours[start], label.next - 1)
                    rows.append(dataclasses.replace(row, scene=sequence, frame=k))
        out.append(SequenceEvaluation(sequence, labelled, agreements, tuple(rows), tuple(ignored)))
    return tuple(out)


def table_rows(evaluation: Evaluation) -> list[dict]:
    """Table 1 of the paper: two rows per disagreement (our end first, then the label's), with
    the scene, start, end, geodesic distance (m), joint distance (rad or None) and angle (rad)."""
    out = []
    for d in evaluation.disagreements:
        for who, end in (("ours", d.ours), ("label", d.label)):
            out.append(
                {
                    "scene": d.scene,
                    "start": d.start + 1,
                    "end": end.view + 1,
                    "who": who,
                    "distance_m": end.geodesic_m,
                    "joints_rad": end.joint_rad if math.isfinite(end.joint_rad) else None,
                    "angle_rad": end.angle_rad,
                    "occluded": end.occluded,
                    "decided_by": d.decided_by,
                }
            )
    return out


def format_text(evaluation: Evaluation, limit: int | None = 40) -> str:
    """Human-readable summary and Table-1 rows."""
    e = evaluation
    b = e.behaviour
    lines = [f"{e.cases} cases in {len(e.scenes)} scene(s); {e.labelled} labelled ({e.source})"]
    if e.labelled and e.agreement_rate is not None:
        lines.append(
            f"disagreements: {len(e.disagreements)} of {e.labelled} (agreement {100 * e.agreement_rate:.1f} %); "
            f"paper: {PAPER['disagreements']} of {PAPER['cases']}"
        )
    move = "n/a" if not b.jumps else f"{b.mean_move_cm:.1f} cm"
    lines.append(
        f"moves: {b.jumps} of {b.cases}; mean geodesic move {move} (paper {PAPER['mean_move_cm']} cm); "
        f"over all cases {b.mean_move_all_cm:.1f} cm"
    )
    if e.ignored:
        lines.append(f"ignored {len(e.ignored)} label(s) whose start is unreachable here")
    for q in e.sequences:
        rate = f" (agreement {100 * q.agreements / q.labelled:.1f} %)" if q.labelled else ""
        lines.append(
            f"sequence {q.sequence}: {q.agreements} of {q.labelled} labelled frame case(s) agree{rate}"
            + (f"; ignored {len(q.ignored)} whose start is unreachable" if q.ignored else "")
        )
        for d in q.disagreements:
            lines.append(
                f"  frame {d.frame} start {d.start + 1}: ours {d.ours.view + 1}, label {d.label.view + 1} "
                f"(decided by {d.decided_by})"
            )
    if e.disagreements:
        counts = {k: v for k, v in e.decided_counts().items() if v}
        lines.append("decided by: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
        lines.append(
            f"{'scene':<10} {'start':>5} {'end':>4} {'who':<5} {'dist m':>6} {'joints':>6} {'angle':>5}  decided by"
        )
        rows = table_rows(e)
        for row in rows[: None if limit is None else 2 * limit]:
            joints = "-" if row["joints_rad"] is None else f"{row['joints_rad']:.2f}"
            lines.append(
                f"{row['scene']:<10} {row['start']:>5} {row['end']:>4} {row['who']:<5} {row['distance_m']:6.2f} "
                f"{joints:>6} {row['angle_rad']:5.2f}  {row['decided_by'] if row['who'] == 'ours' else ''}"
            )
        if limit is not None and len(rows) > 2 * limit:
            lines.append(f"... {len(rows) // 2 - limit} more (use --json)")
    return "\n".join(lines)


# ---------------------------------------------------------------- agreement between two label files


@dataclass(frozen=True)
class LabelAgreement:
    """Agreement of two label files A and B over the (scene, start) cases both label (views 1-based).

    ``percent`` = 100 · n_agree / n_common; ``kappa`` = Cohen's κ (see `label_agreement`);
    ``p_observed``, ``p_expected`` = its p_o and p_e (all NaN when ``n_common`` = 0);
    ``disagreements`` = ((scene, start, next_a, next_b), ...) in natural scene order, then start;
    ``only_a`` / ``only_b`` = cases labelled by one file only (not compared); ``left_out`` =
    labels of either file on scenes not compared (`label_agreement`'s ``scenes``)."""

    n_common: int
    n_agree: int
    percent: float
    kappa: float
    p_observed: float
    p_expected: float
    disagreements: tuple[tuple[str, int, int, int], ...]
    only_a: int
    only_b: int
    labeller_a: str
    kind_a: str
    labeller_b: str
    kind_b: str
    left_out: int = 0

    def to_json(self) -> dict:
        """JSON-safe fields (NaN -> null)."""

        def number(x: float):
            return None if not math.isfinite(x) else x

        return {
            "a": {"labeller": self.labeller_a, "kind": self.kind_a},
            "b": {"labeller": self.labeller_b, "kind": self.kind_b},
            "n_common": self.n_common,
            "n_agree": self.n_agree,
            "n_disagree": len(self.disagreements),
            "percent": number(self.percent),
            "kappa": number(self.kappa),
            "p_observed": number(self.p_observed),
            "p_expected": number(self.p_expected),
            "only_a": self.only_a,
            "only_b": self.only_b,
            "left_out": self.left_out,
            "disagreements": [
                {"scene": sc, "start": st, "next_a": na, "next_b": nb} for sc, st, na, nb in self.disagreements
            ],
        }


def _chance_numerator(next_a: Sequence[int], next_b: Sequence[int]) -> int:
    """Σ_k n_a(k) · n_b(k) over the categories k (next views used by either rater); = n² · p_e."""
    count_a: dict[int, int] = {}
    count_b: dict[int, int] = {}
    for view in next_a:
        count_a[view] = count_a.get(view, 0) + 1
    for view in next_b:
        count_b[view] = count_b.get(view, 0) + 1
    return sum(n * count_b.get(view, 0) for view, n in count_a.items())


def label_agreement(a, b, scenes: Collection[str] | None = None) -> LabelAgreement:
    """Percent agreement and Cohen's κ (Cohen 1960) of label files ``a`` and ``b``
    (`planner.learning.labels.LabelFile`s, or anything with ``lookup()``, ``labeller`` and ``kind``), over
    the cases of ``scenes`` (None: every scene; the labels of the others are counted as left out).

    Only the n cases (scene, start) that both files label are compared; a case's category is its
    next view, and the categories are the next views either file uses on those cases. With
    n_a(k), n_b(k) the number of common cases A resp. B sends to view k:

        p_o = (cases with next_a = next_b) / n                 (observed agreement)
        p_e = Σ_k p_a(k) · p_b(k),  p_a(k) = n_a(k) / n        (agreement expected by chance)
        κ   = (p_o − p_e) / (1 − p_e)

    computed exactly in integers as κ = (n · n_agree − S) / (n² − S) with S = Σ_k n_a(k) n_b(k),
    so κ(a, b) = κ(b, a). Degenerate cases (our definitions): p_e = 1 happens only when both files
    send every common case to the same single view, so then p_o = 1 too and κ = 1.0 (perfect
    agreement); with no common case, percent, p_o, p_e and κ are NaN."""
    left, right = a.lookup(), b.lookup()
    left_out = 0
    if scenes is not None:
        wanted = set(scenes)
        kept_left = {key: v for key, v in left.items() if key[0] in wanted}
        kept_right = {key: v for key, v in right.items() if key[0] in wanted}
        left_out = len(left) - len(kept_left) + len(right) - len(kept_right)
        left, right = kept_left, kept_right
    common = sorted(set(left) & set(right), key=lambda key: (natural_key(key[0]), key[1]))
    n = len(common)
    next_a = [left[key] for key in common]
    next_b = [right[key] for key in common]
    disagreements = tuple(
        (scene, start, left[(scene, start)], right[(scene, start)])
        for scene, start in common
        if left[(scene, start)] != right[(scene, start)]
    )
    n_agree = n - len(disagreements)
    if n == 0:
        percent = kappa = p_o = p_e = float("nan")
    else:
        chance = _chance_numerator(next_a, next_b)
        p_o, p_e = n_agree / n, chance / (n * n)
        percent = 100.0 * n_agree / n
        kappa = 1.0 if chance == n * n else (n * n_agree - chance) / (n * n - chance)
    return LabelAgreement(
        n,
        n_agree,
        percent,
        kappa,
        p_o,
        p_e,
        disagreements,
        len(set(left) - set(right)),
        len(set(right) - set(left)),
        a.labeller,
        a.kind,
        b.labeller,
        b.kind,
        left_out,
    )


def format_label_agreement(result: LabelAgreement, name_a: str = "A", name_b: str = "B") -> str:
    """Text for `dnbv evaluate --labels A --against B`: who A and B are, one summary line (percent
    agreement and κ over the common cases, the cases only one file labels), then every disagreement
    (scene, start, A's next, B's next; views 1-based)."""
    r = result
    lines = [f"A = {name_a} ({r.labeller_a}, {r.kind_a}); B = {name_b} ({r.labeller_b}, {r.kind_b})"]
    only = f"only in A: {r.only_a}, only in B: {r.only_b}"
    if r.left_out:
        only += f"; left out: {r.left_out} label(s) on scenes not compared (the built-in demo's)"
    if r.n_common == 0:
        lines.append(f"no (scene, start) case labelled by both: agreement and κ undefined; {only}")
        return "\n".join(lines)
    lines.append(
        f"agreement: {r.n_agree} of {r.n_common} common cases ({r.percent:.1f} %), Cohen's κ = {r.kappa:.3f} "
        f"(p_o {r.p_observed:.3f}, p_e {r.p_expected:.3f}); {only}"
    )
    if r.disagreements:
        width = max(5, *(len(d[0]) for d in r.disagreements))
        lines.append(f"disagreements: {len(r.disagreements)}")
        lines.append(f"{'scene':<{width}} {'start':>5} {'A next':>6} {'B next':>6}")
        lines.extend(f"{scene:<{width}} {start:>5} {na:>6} {nb:>6}" for scene, start, na, nb in r.disagreements)
    return "\n".join(lines)


__all__ = [
    "DECIDERS",
    "DEMO_SCENE",
    "KAPPA_MIN_CASES",
    "PAPER",
    "TERM_NAMES",
    "Disagreement",
    "End",
    "Evaluation",
    "LabelAgreement",
    "SceneEvaluation",
    "SequenceEvaluation",
    "check_labels",
    "evaluate",
    "evaluate_sequence_labels",
    "explain",
    "format_label_agreement",
    "format_text",
    "label_agreement",
    "label_lookup",
    "table_rows",
]
