"""Cross-validation of the fitted weights over all C(n, n/2) scene splits (the paper's 70 splits of
8 scenes) and the α sweep of sec. 6.1 / 7.2."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from planner.base.errors import InputError
from planner.core.objective import PAPER_M0, WEIGHT_NAMES, Weights
from planner.learning.weight_solvers import solve_weights
from planner.learning.weight_training import (
    ALPHA_GRID,
    DEFAULT_READING,
    PAPER_ALPHAS,
    Behaviour,
    FitResult,
    Progress,
    Quadratic,
    Reading,
    SceneArrays,
    agreement_batch,
    as_arrays,
    behaviour_batch,
    behaviour_from_row,
    check_alphas,
    check_m0,
    check_reading,
    decide,
    fit_weights,
)


def splits_of(n_scenes: int, train_size: int | None = None) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    """All C(n, k) (train, test) splits of scene indices, k = n // 2 by default (70 for 8 scenes)."""
    if n_scenes < 2:
        raise InputError(f"cross-validation needs at least two scenes, got {n_scenes}")
    k = n_scenes // 2 if train_size is None else int(train_size)
    if not 1 <= k < n_scenes:
        raise InputError(f"cross-validation train size: expected 1..{n_scenes - 1} scenes, got {k}")
    everything = set(range(n_scenes))
    return [(train, tuple(sorted(everything - set(train)))) for train in itertools.combinations(range(n_scenes), k)]


@dataclass(frozen=True)
class SplitResult:
    train: tuple[str, ...]
    test: tuple[str, ...]
    weights: Weights
    train_residual: float
    test_residual: float
    train_pairs: int
    test_pairs: int
    behaviour: Behaviour  # of the fitted planner on the test scenes
    labelled: int  # labelled test cases
    agreements: int
    scale: float = 1.0
    offset: float = 0.0

    @property
    def train_rms(self) -> float:
        return math.sqrt(self.train_residual / self.train_pairs)

    @property
    def test_rms(self) -> float:
        return math.sqrt(self.test_residual / self.test_pairs)

    @property
    def test_agreement(self) -> float | None:
        return self.agreements / self.labelled if self.labelled else None

    def to_json(self) -> dict:
        return {
            "train": list(self.train),
            "test": list(self.test),
            "weights": self.weights.as_dict(),
            "scale": self.scale,
            "offset": self.offset,
            "train_residual": self.train_residual,
            "test_residual": self.test_residual,
            "train_rms": self.train_rms,
            "test_rms": self.test_rms,
            "train_pairs": self.train_pairs,
            "test_pairs": self.test_pairs,
            "test_behaviour": self.behaviour.to_json(),
            "test_labelled": self.labelled,
            "test_agreements": self.agreements,
            "test_agreement": self.test_agreement,
        }


@dataclass(frozen=True)
class CrossValidation:
    alphas: tuple[float, float, float]
    scenes: tuple[str, ...]
    splits: tuple[SplitResult, ...]
    full: FitResult  # fitted on every scene (eq. 14 "on both training and testing sets")

    @property
    def weights(self) -> np.ndarray:
        """(n_splits, 4) the fitted weights per split."""
        return np.array([s.weights.as_array() for s in self.splits])

    def spread(self) -> dict:
        w = self.weights
        return {
            name: {
                "mean": float(w[:, k].mean()),
                "std": float(w[:, k].std()),
                "min": float(w[:, k].min()),
                "max": float(w[:, k].max()),
            }
            for k, name in enumerate(WEIGHT_NAMES)
        }

    @property
    def behaviour(self) -> Behaviour:
        """Pooled over the test sides of every split."""
        total = Behaviour.empty()
        for s in self.splits:
            total = total + s.behaviour
        return total

    def to_json(self) -> dict:
        labelled = sum(s.labelled for s in self.splits)
        agreements = sum(s.agreements for s in self.splits)
        return {
            "alphas": list(self.alphas),
            "scenes": list(self.scenes),
            "n_splits": len(self.splits),
            "weights_spread": self.spread(),
            "full_fit": self.full.to_json(),
            "train_rms_mean": float(np.mean([s.train_rms for s in self.splits])),
            "test_rms_mean": float(np.mean([s.test_rms for s in self.splits])),
            "test_behaviour_pooled": self.behaviour.to_json(),
            "test_agreement_pooled": agreements / labelled if labelled else None,
            "splits": [s.to_json() for s in self.splits],
        }


def _cv_core(arrays: list[SceneArrays], alpha_matrix: np.ndarray, labels, splits, fit: str) -> dict:
    """Vectorised CV for many α at once. alpha_matrix (A, 3). Returns arrays indexed [a, split]."""
    A, P = len(alpha_matrix), len(splits)
    S = len(arrays)
    G = np.stack([a.gram_terms for a in arrays])  # (S, 4, 4)
    X = np.stack([a.cross for a in arrays])  # (S, 4, 3)
    Y = np.stack([a.gram_parts for a in arrays])  # (S, 3, 3)
    M = np.stack([a.term_sums for a in arrays])  # (S, 4)
    PA = np.stack([a.part_sums for a in arrays]) @ alpha_matrix.T  # (S, A): Σ P̃ per scene
    pairs = np.array([a.n_pairs for a in arrays], dtype=np.float64)
    train_mask = np.zeros((P, S))
    for p, (train, _) in enumerate(splits):
        train_mask[p, list(train)] = 1.0
    Q = np.einsum("ps,skl->pkl", train_mask, G)  # (P, 4, 4)
    XA = np.einsum("skm,am->ask", X, alpha_matrix)  # (A, S, 4)
    YA = np.einsum("am,smn,an->as", alpha_matrix, Y, alpha_matrix)  # (A, S)
    c = np.einsum("ps,ask->apk", train_mask, XA)  # (A, P, 4)
    W, s, b = solve_weights(
        np.broadcast_to(Q[None], (A, P, 4, 4)).reshape(A * P, 4, 4),
        c.reshape(A * P, 4),
        fit,
        term_sum=np.broadcast_to((train_mask @ M)[None], (A, P, 4)).reshape(A * P, 4),
        target_sum=(train_mask @ PA).T.reshape(A * P),
        n_pairs=np.broadcast_to((train_mask @ pairs)[None], (A, P)).reshape(A * P),
    )
    W, scales, offsets = W.reshape(A, P, 4), s.reshape(A, P), b.reshape(A, P)
    # Per-scene residual for each (a, p): s² wᵀG_s w + 2 s b wᵀm_s + N_s b² − 2 s wᵀ XA_s − 2 b Σ_s P̃ + YA_s.
    sc, of = scales[..., None], offsets[..., None]
    per_scene = (
        sc**2 * np.einsum("apk,skl,apl->aps", W, G, W)
        + 2.0 * sc * of * np.einsum("apk,sk->aps", W, M)
        + of**2 * pairs[None, None]
        - 2.0 * sc * np.einsum("apk,ask->aps", W, XA)
        - 2.0 * of * PA.T[:, None, :]
        + YA[:, None, :]
    )
    per_scene = np.maximum(per_scene, 0.0)
    behaviour = np.zeros((A, P, 6))
    agreement = np.zeros((A, P, 2))
    flat_w = W.reshape(A * P, 4)
    for index, arr in enumerate(arrays):
        test_of = 1.0 - train_mask[:, index]  # (P,)
        if not test_of.any():
            continue
        nxt = decide(arr, flat_w)  # (A*P, n)
        rows = behaviour_batch(arr, nxt).reshape(A, P, 6)
        behaviour += rows * test_of[None, :, None]
        agreement += agreement_batch(arr, nxt, labels).reshape(A, P, 2) * test_of[None, :, None]
    return dict(
        W=W,
        s=scales,
        b=offsets,
        per_scene=per_scene,
        train_mask=train_mask,
        pairs=pairs,
        behaviour=behaviour,
        agreement=agreement,
    )


def cross_validate(
    frames: Sequence,
    alphas=PAPER_ALPHAS,
    m0: int = PAPER_M0,
    labels: Mapping[tuple[str, int], int] | None = None,
    train_size: int | None = None,
    progress: Progress | None = None,
    reading: Reading = DEFAULT_READING,
) -> CrossValidation:
    """Train on every C(n, n/2) split of the scenes and test on the rest (sec. 7.1: 70 splits).

    labels: optional {(scene, start 1-based): next 1-based} for the test agreement."""
    alphas = check_alphas(alphas)
    m0 = check_m0(m0)
    reading = check_reading(reading)
    arrays = as_arrays(frames, m0, progress, reading.theta)
    splits = splits_of(len(arrays), train_size)
    core = _cv_core(arrays, np.array([alphas]), labels, splits, reading.fit)
    return _cross_validation(arrays, alphas, splits, core, 0, fit_weights(arrays, alphas, m0, reading=reading))


def _cross_validation(arrays, alphas, splits, core, a: int, full: FitResult) -> CrossValidation:
    names = [x.name for x in arrays]
    results = []
    for p, (train, test) in enumerate(splits):
        mask = core["train_mask"][p].astype(bool)
        results.append(
            SplitResult(
                train=tuple(names[i] for i in train),
                test=tuple(names[i] for i in test),
                weights=Weights.from_array(core["W"][a, p]),
                scale=float(core["s"][a, p]),
                offset=float(core["b"][a, p]),
                train_residual=float(core["per_scene"][a, p][mask].sum()),
                test_residual=float(core["per_scene"][a, p][~mask].sum()),
                train_pairs=int(core["pairs"][mask].sum()),
                test_pairs=int(core["pairs"][~mask].sum()),
                behaviour=behaviour_from_row(core["behaviour"][a, p]),
                labelled=int(core["agreement"][a, p, 0]),
                agreements=int(core["agreement"][a, p, 1]),
            )
        )
    return CrossValidation(tuple(alphas), tuple(names), tuple(results), full)


SELECTION_RULE = (
    "lexicographic over the fitted planners' behaviour pooled over the test scenes of every "
    "cross-validation split: (1) fewest cases left on an occluded view while a free one was "
    "reachable, (2) fewest jumps, (3) shortest mean jump (geodesic cm), (4) largest mean rise in "
    "height per jump; remaining ties: the first α in grid order"
)


@dataclass(frozen=True)
class AlphaRow:
    alphas: tuple[float, float, float]
    cv: CrossValidation
    behaviour_full: Behaviour  # the planner fitted on all scenes, on all cases
    labelled_full: int
    agreements_full: int

    def key(self) -> tuple:
        b = self.cv.behaviour
        move = b.mean_move_cm if b.jumps else 0.0
        rise = b.mean_rise_cm if b.jumps else 0.0
        return (b.occluded_ends, b.jumps, round(move, 9), -round(rise, 9))

    def to_json(self, with_splits: bool = False) -> dict:
        cv = self.cv.to_json()
        if not with_splits:
            cv.pop("splits")
        return {
            "alphas": list(self.alphas),
            "cv": cv,
            "full_behaviour": self.behaviour_full.to_json(),
            "full_labelled": self.labelled_full,
            "full_agreements": self.agreements_full,
            "full_agreement": self.agreements_full / self.labelled_full if self.labelled_full else None,
        }


@dataclass(frozen=True)
class AlphaSweep:
    rows: tuple[AlphaRow, ...]
    chosen: int
    rule: str = SELECTION_RULE
    reading: Reading = DEFAULT_READING

    @property
    def best(self) -> AlphaRow:
        return self.rows[self.chosen]

    def rank_of(self, alphas) -> int:
        """1-based rank of ``alphas`` under the selection rule (ties share the better rank)."""
        target = tuple(float(a) for a in alphas)
        keys = [r.key() for r in self.rows]
        row = next((r for r in self.rows if r.alphas == target), None)
        if row is None:
            raise InputError(f"alphas {list(target)} are not in the sweep's grid")
        return 1 + sum(k < row.key() for k in keys)

    def row_of(self, alphas) -> AlphaRow:
        target = tuple(float(a) for a in alphas)
        for r in self.rows:
            if r.alphas == target:
                return r
        raise InputError(f"alphas {list(target)} are not in the sweep's grid")

    def to_json(self) -> dict:
        out = {
            "rule": self.rule,
            "reading": self.reading.to_json(),
            "chosen": list(self.best.alphas),
            "n_combinations": len(self.rows),
            "rows": [r.to_json() for r in self.rows],
        }
        if PAPER_ALPHAS in [r.alphas for r in self.rows]:
            out["paper_alphas_rank"] = self.rank_of(PAPER_ALPHAS)
            out["paper_alphas_chosen"] = (
                self.best.alphas == PAPER_ALPHAS or self.row_of(PAPER_ALPHAS).key() == self.best.key()
            )
        return out


def alpha_grid(values: Sequence[float] = ALPHA_GRID) -> list[tuple[float, float, float]]:
    """All len(values)³ combinations with repetition (64 for {0.5, 1, 1.5, 2}), [α_s, α_d, α_θ]."""
    return [(float(s), float(d), float(t)) for s, d, t in itertools.product(values, repeat=3)]


def alpha_sweep(
    frames: Sequence,
    grid: Sequence[tuple[float, float, float]] | None = None,
    m0: int = PAPER_M0,
    labels: Mapping[tuple[str, int], int] | None = None,
    train_size: int | None = None,
    progress: Progress | None = None,
    chunk: int = 8,
    reading: Reading = DEFAULT_READING,
) -> AlphaSweep:
    """Cross-validate every α of ``grid`` (default `alpha_grid()`: 64 combinations) and choose one
    by `SELECTION_RULE`. ``chunk`` α are solved per vectorised batch (progress after each)."""
    m0 = check_m0(m0)
    reading = check_reading(reading)
    grid = [check_alphas(a) for a in (alpha_grid() if grid is None else grid)]
    if not grid:
        raise InputError("alpha sweep: empty grid")
    arrays = as_arrays(frames, m0, theta=reading.theta)
    splits = splits_of(len(arrays), train_size)
    rows: list[AlphaRow] = []
    for start in range(0, len(grid), chunk):
        block = np.array(grid[start : start + chunk])
        core = _cv_core(arrays, block, labels, splits, reading.fit)
        full_core = _full_fit(arrays, block, labels, reading.fit)
        for a in range(len(block)):
            alphas = check_alphas(block[a])  # the grid's, checked above: the same floats
            w_full = full_core["W"][a]
            full = FitResult(
                Weights.from_array(w_full),
                float(full_core["residual"][a]),
                int(sum(x.n_pairs for x in arrays)),
                alphas,
                "exact",
                tuple(x.name for x in arrays),
                reading,
                float(full_core["s"][a]),
                float(full_core["b"][a]),
            )
            rows.append(
                AlphaRow(
                    alphas,
                    _cross_validation(arrays, alphas, splits, core, a, full),
                    behaviour_from_row(full_core["behaviour"][a]),
                    int(full_core["agreement"][a, 0]),
                    int(full_core["agreement"][a, 1]),
                )
            )
        if progress:
            progress(f"α sweep {len(rows)}/{len(grid)}", len(rows) / len(grid))
    keys = [r.key() for r in rows]
    chosen = min(range(len(rows)), key=lambda k: (keys[k], k))
    return AlphaSweep(tuple(rows), chosen, reading=reading)


def _full_fit(arrays: list[SceneArrays], alpha_matrix: np.ndarray, labels, fit: str) -> dict:
    quad = Quadratic.of(arrays)
    c = alpha_matrix @ quad.cross.T  # (A, 4)
    W, s, b = solve_weights(
        np.broadcast_to(quad.gram_terms, (len(c), 4, 4)),
        c,
        fit,
        term_sum=quad.term_sums,
        target_sum=alpha_matrix @ quad.part_sums,
        n_pairs=float(quad.n_pairs),
    )
    res = np.array([quad.residual(w, al, sc, of) for w, al, sc, of in zip(W, alpha_matrix, s, b, strict=True)])
    behaviour = np.zeros((len(c), 6))
    agreement = np.zeros((len(c), 2))
    for arr in arrays:
        nxt = decide(arr, W)
        behaviour += behaviour_batch(arr, nxt)
        agreement += agreement_batch(arr, nxt, labels)
    return dict(W=W, s=s, b=b, residual=res, behaviour=behaviour, agreement=agreement)


__all__ = [
    "AlphaRow",
    "AlphaSweep",
    "CrossValidation",
    "SELECTION_RULE",
    "SplitResult",
    "alpha_grid",
    "alpha_sweep",
    "cross_validate",
    "splits_of",
]
