"""Agreement of the planner with supervisor labels (paper sec. 7.3, Table 1).

A *case* is a (scene, reachable start view) pair: 41 × 8 = 328 in the paper. For each case the
planner's next view (eq. 15, `planner.training.decide`, identical to `planner.tracking.next_view`)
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

Labels are {(scene, start 1-based): next 1-based} mappings, or a `planner.labels.LabelFile`
(anything with ``lookup()``). Labels for starts that are unreachable here are not cases: they are
counted as ignored. Labels naming unknown scenes or views outside 1..N are input errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

from planner.errors import InputError
from planner.objective import WEIGHT_NAMES, Weights
from planner.training import ARGMAX_TOLERANCE, Behaviour, SceneArrays, as_arrays, behaviour_of, check_m0, decide

TERM_NAMES = {"nocc": "occlusion", "vis": "view angle", "dist": "geodesic distance", "jt": "joint distance"}
DECIDERS = ("unreachable", "occlusion", "joint distance", "geodesic distance", "view angle", "tie")
PAPER = {"cases": 328, "disagreements": 16, "mean_move_cm": 14.4}


def label_lookup(labels) -> dict[tuple[str, int], int]:
    """{(scene, start): next} (1-based) from a LabelFile (``.lookup()``) or a mapping."""
    if labels is None:
        return {}
    if hasattr(labels, "lookup"):
        labels = labels.lookup()
    out = {}
    for key, value in dict(labels).items():
        scene, start = key
        out[(str(scene), int(start))] = int(value)
    return out


def check_labels(lookup: Mapping[tuple[str, int], int], arrays: Sequence[SceneArrays], source: str = "labels",
                 known_scenes: Iterable[str] | None = None) -> list[tuple[str, int]]:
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
                raise InputError(f"{source}: {scene} start {start}: {what} view {view} is not a view (1..{arr.n_views})")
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
        return {"view": self.view + 1, "reachable": self.reachable, "geodesic_distance_m": self.geodesic_m,
                "joint_distance_rad": None if not math.isfinite(self.joint_rad) else self.joint_rad,
                "view_angle_rad": self.angle_rad, "occluded": self.occluded}


@dataclass(frozen=True)
class Disagreement:
    scene: str
    start: int  # 0-based
    ours: End
    label: End
    contributions: dict  # term name -> w_k (T_k[ours] − T_k[label]); empty when the label is unreachable
    margin: float  # P_total(ours) − P_total(label); NaN when the label is unreachable
    decided_by: str
    pivotal: tuple[str, ...]

    def to_json(self) -> dict:
        return {"scene": self.scene, "start": self.start + 1, "ours": self.ours.to_json(),
                "label": self.label.to_json(), "decided_by": self.decided_by, "pivotal": list(self.pivotal),
                "margin": None if not math.isfinite(self.margin) else self.margin,
                "contributions": {TERM_NAMES[k]: v for k, v in self.contributions.items()}}


@dataclass(frozen=True)
class SceneEvaluation:
    scene: str
    cases: int
    labelled: int
    agreements: int
    next_views: np.ndarray  # (n,) 0-based next for each reachable start
    starts: np.ndarray  # (n,) 0-based reachable starts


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
            "source": self.source, "weights": self.weights.as_dict(), "m0": self.m0,
            "cases": self.cases, "labelled": self.labelled, "agreements": self.agreements,
            "disagreements": len(self.disagreements), "agreement_rate": self.agreement_rate,
            "mean_move_cm": None if not math.isfinite(b.mean_move_cm) else b.mean_move_cm,
            "mean_move_all_cm": None if not math.isfinite(b.mean_move_all_cm) else b.mean_move_all_cm,
            "behaviour": b.to_json(), "decided_by": self.decided_counts(),
            "per_scene": [{"scene": s.scene, "cases": s.cases, "labelled": s.labelled, "agreements": s.agreements,
                           "disagreements": s.labelled - s.agreements} for s in self.scenes],
            "ignored_unreachable_starts": [{"scene": sc, "start": st} for sc, st in self.ignored],
            "unlabelled_cases": [{"scene": sc, "start": st} for sc, st in self.unlabelled],
            "rows": [d.to_json() for d in self.disagreements],
            "paper": dict(PAPER),
        }


def _end(arr: SceneArrays, start: int, view: int) -> End:
    reachable = bool(arr.reachable[view])
    return End(int(view), reachable, float(arr.radius * arr.geodesic[start, view]),
               float(arr.joint_distances[start, view]) if reachable else float("nan"),
               float(arr.theta[view]), bool(not arr.free[view]))


def explain(arr: SceneArrays, weights: Weights, start: int, ours: int, label: int) -> Disagreement:
    """The Table-1 row and the deciding term for one disagreement (0-based views)."""
    ours_end, label_end = _end(arr, start, ours), _end(arr, start, label)
    if not label_end.reachable:
        return Disagreement(arr.name, int(start), ours_end, label_end, {}, float("nan"), "unreachable", ())
    pos = {int(v): k for k, v in enumerate(arr.views)}
    j, o, l = pos[int(start)], pos[int(ours)], pos[int(label)]
    w = weights.as_array()
    contributions = {name: float(w[k] * (arr.terms[k, o, j] - arr.terms[k, l, j])) for k, name in enumerate(WEIGHT_NAMES)}
    margin = float(sum(contributions.values()))
    if margin <= ARGMAX_TOLERANCE:
        decided = "tie"
        pivotal: tuple[str, ...] = ()
    else:
        top = max(WEIGHT_NAMES, key=lambda k: (contributions[k], -WEIGHT_NAMES.index(k)))
        decided = TERM_NAMES[top]
        pivotal = tuple(TERM_NAMES[k] for k in WEIGHT_NAMES if contributions[k] > margin)
    return Disagreement(arr.name, int(start), ours_end, label_end, contributions, margin, decided, pivotal)


def evaluate(frames: Sequence, labels=None, weights: Weights = Weights.paper(), m0: int = 3,
             source: str = "labels", known_scenes: Iterable[str] | None = None) -> Evaluation:
    """The planner against ``labels`` on every (scene, reachable start) case of ``frames``
    (Frames or `SceneArrays` built at ``m0``). Without labels only the behaviour is reported."""
    m0 = check_m0(m0)
    try:
        weights = weights.validated()
    except ValueError as error:
        raise InputError(f"weights: {error}") from None
    arrays = as_arrays(frames, m0)
    lookup = label_lookup(labels)
    ignored = check_labels(lookup, arrays, source, known_scenes) if lookup else []
    w = weights.as_array()
    scenes, rows, unlabelled = [], [], []
    behaviour = Behaviour.empty()
    for arr in arrays:
        nxt = decide(arr, w)
        behaviour = behaviour + behaviour_of(arr, nxt)
        labelled = agreements = 0
        for start, ours in zip(arr.views, nxt):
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


def table_rows(evaluation: Evaluation) -> list[dict]:
    """Table 1 of the paper: two rows per disagreement (our end first, then the label's), with
    the scene, start, end, geodesic distance (m), joint distance (rad or None) and angle (rad)."""
    out = []
    for d in evaluation.disagreements:
        for who, end in (("ours", d.ours), ("label", d.label)):
            out.append({"scene": d.scene, "start": d.start + 1, "end": end.view + 1, "who": who,
                        "distance_m": end.geodesic_m,
                        "joints_rad": end.joint_rad if math.isfinite(end.joint_rad) else None,
                        "angle_rad": end.angle_rad, "occluded": end.occluded, "decided_by": d.decided_by})
    return out


def format_text(evaluation: Evaluation, limit: int | None = 40) -> str:
    """Human-readable summary and Table-1 rows."""
    e = evaluation
    b = e.behaviour
    lines = [f"{e.cases} cases in {len(e.scenes)} scene(s); {e.labelled} labelled ({e.source})"]
    if e.labelled:
        lines.append(f"disagreements: {len(e.disagreements)} of {e.labelled} (agreement {100 * e.agreement_rate:.1f} %); "
                     f"paper: {PAPER['disagreements']} of {PAPER['cases']}")
    move = "n/a" if not b.jumps else f"{b.mean_move_cm:.1f} cm"
    lines.append(f"moves: {b.jumps} of {b.cases}; mean geodesic move {move} (paper {PAPER['mean_move_cm']} cm); "
                 f"over all cases {b.mean_move_all_cm:.1f} cm")
    if e.ignored:
        lines.append(f"ignored {len(e.ignored)} label(s) whose start is unreachable here")
    if e.disagreements:
        counts = {k: v for k, v in e.decided_counts().items() if v}
        lines.append("decided by: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
        lines.append(f"{'scene':<10} {'start':>5} {'end':>4} {'who':<5} {'dist m':>6} {'joints':>6} {'angle':>5}  decided by")
        rows = table_rows(e)
        for row in rows[: None if limit is None else 2 * limit]:
            joints = "-" if row["joints_rad"] is None else f"{row['joints_rad']:.2f}"
            lines.append(f"{row['scene']:<10} {row['start']:>5} {row['end']:>4} {row['who']:<5} {row['distance_m']:6.2f} "
                         f"{joints:>6} {row['angle_rad']:5.2f}  {row['decided_by'] if row['who'] == 'ours' else ''}")
        if limit is not None and len(rows) > 2 * limit:
            lines.append(f"... {len(rows) // 2 - limit} more (use --json)")
    return "\n".join(lines)


__all__ = ["DECIDERS", "PAPER", "TERM_NAMES", "Disagreement", "End", "Evaluation", "SceneEvaluation", "check_labels",
           "evaluate", "explain", "format_text", "label_lookup", "table_rows"]
