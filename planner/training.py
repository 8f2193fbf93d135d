"""Training the mixture weights w of P_total (paper sec. 6.1, eqs. 13–14; sec. 7.2).

The paper prescribes a score P̃ for every transition j → i between views (eq. 13) and fits the
weights of P_total (eq. 2) to it by least squares over "all pairs of reachable views" of the
training scenes (eq. 14), with w ≥ 0 and Σw = 1. This module does that, fast enough to sweep all 64
α combinations over all 70 cross-validation splits in seconds:

* `scene_arrays` precomputes, once per scene and m0, the four term matrices T_k[i, j] of P_total
  (from `planner.objective.score`, the same code the planner runs) and the three parts of P̃ over
  the reachable block, plus their Gram matrices. P_total = Σ_k w_k T_k is linear in w and P̃ is
  linear in α, so eq. 14 for any α and any set of scenes reduces to a 4 × 4 quadratic form:
  Q = Σ_s T_sᵀT_s, c = Σ_s T_sᵀS_s α, β = αᵀ(Σ_s S_sᵀS_s)α, residual(w) = wᵀQw − 2cᵀw + β.
* `solve_simplex_qp` minimises that exactly over the probability simplex by enumerating its
  faces (2⁴ − 1 = 15 for four weights): on each face the minimiser of the quadratic on the face's
  affine hull solves a small KKT system; the best feasible one is the global optimum (the problem
  is convex; see the function's docstring). `solve_simplex_slsqp` is the paper's way (a random
  uniform start normalised to 1, a constrained solver: scipy SLSQP for Matlab's fmincon).
* `cross_validate` trains on every C(n, n/2) split (70 for 8 scenes) and reports train and test
  residuals, the weights' spread and the fitted planner's behaviour (and label agreement) on the
  test scenes; `alpha_sweep` does that for the 64 combinations of {0.5, 1, 1.5, 2}³ and picks α by
  the rule in `SELECTION_RULE`.

Method notes (choices where the paper is ambiguous; tested in tests/test_training.py):

* **θ in eq. 13** is θ_{t+1}, the new view's angle. The paper writes e^{−θ_t}, but a term in the
  current view's angle is the same for every candidate i: it could not "encourage a more
  vertical viewpoint", which is what the text says it does.
* **d in e^{−d}** is the geodesic distance r·θ_{t+1,t} in metres (eq. 8), as in the paper's
  Table 1 (distances 0.30–0.54 on the 0.7 m dome). In centimetres e^{−d} would be 1 for staying
  and < e^{−7} for any move: a "stay" indicator, not a distance preference.
* **Ω_{t+1}** is 1 when the new view is free (m^i < m0, forced occlusions included), as P_nocc.
* **"All pairs of reachable views"** are the ordered pairs (i, j) of reachable views of a scene,
  i = next, j = current, *including i = j* (staying is a choice the planner makes, and the pair
  that teaches it when to stay): n² pairs for n reachable views, 41² = 1681 per scene. Unreachable
  views are in no pair (P_total is not defined for them). P̃ is NaN outside the reachable block.
* **Scale.** Eq. 14 as printed (``scale="none"``) compares P_total, whose terms are normalised
  (≤ 1, three of them summing to 1 over ~41 views), with P̃ of order α_s + α_d + α_θ; the fit
  then always puts all weight on the one unnormalised term, P_nocc (w = [1, 0, 0, 0] on every
  data set we tried). The planner's argmax is unchanged by a positive factor on P_total, so the
  default (``scale="fitted"``) fits the shape: min over w ∈ Δ and s ≥ 0 of Σ (s·P_total − P̃)²,
  which is NNLS in v = s·w (`solve_nonnegative_qp`), w = v / Σv.
* **Residual** is eq. 14's sum of squares (with s); `rms` = sqrt(residual / pairs) compares
  sets of different sizes.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from planner.errors import InputError
from planner.objective import WEIGHT_NAMES, Weights, score
from planner.tracking import Frame, forced_counts

PAPER_ALPHAS = (0.5, 1.0, 2.0)
PAPER_WEIGHTS = Weights.paper()
ALPHA_GRID = (0.5, 1.0, 1.5, 2.0)
ALPHA_NAMES = ("s", "d", "theta")  # [α_s, α_d, α_θ]
ARGMAX_TOLERANCE = 1e-12  # as planner.objective.argmax_view

Progress = Callable[[str, float], None]


# ------------------------------------------------------------------ per-scene arrays


@dataclass(frozen=True)
class SceneArrays:
    """What training and evaluation need from one scene at one m0 (all views 0-based).

    views: (n,) int64, the reachable views (the candidates), ascending; the blocks below are
        indexed by position in ``views``: [i, j] = (next views[i], current views[j]).
    terms: (4, n, n) the terms of P_total in the order of `WEIGHT_NAMES` [nocc, vis, dist, jt],
        exactly as `planner.objective.score` computes them for start views[j].
    parts: (3, n, n) the parts of P̃ (eq. 13) [Ω_{t+1}, e^{−d_{t+1,t}}, e^{−θ_{t+1}}].
    gram_terms (4, 4) = Σ_ij T_k T_l; cross (4, 3) = Σ_ij T_k S_a; gram_parts (3, 3) = Σ_ij S_a S_b.
    free: (N,) bool, not occluded (counts < m0 with forced occlusions); occluders: (N,) counts used.
    geodesic: (N, N) rad; joint_distances: (N, N) rad (NaN where unreachable); theta: (N,) rad;
    height: (N,) m, each view's height above the target along the table normal (r cos θ).
    reasons: per view "" or why it is unreachable.
    """

    name: str
    m0: int
    n_views: int
    radius: float
    theta_lim: float
    views: np.ndarray
    terms: np.ndarray
    parts: np.ndarray
    gram_terms: np.ndarray
    cross: np.ndarray
    gram_parts: np.ndarray
    free: np.ndarray
    occluders: np.ndarray
    geodesic: np.ndarray
    joint_distances: np.ndarray
    theta: np.ndarray
    height: np.ndarray
    reasons: tuple[str, ...]
    sigma_jt: float

    @property
    def n_reachable(self) -> int:
        return len(self.views)

    @property
    def n_pairs(self) -> int:
        return len(self.views) ** 2

    @property
    def reachable(self) -> np.ndarray:
        mask = np.zeros(self.n_views, dtype=bool)
        mask[self.views] = True
        return mask

    def p_total(self, weights) -> np.ndarray:
        """(n, n) P_total[i, j] on the reachable block for ``weights`` (Weights or (4,) array)."""
        w = weights.as_array() if isinstance(weights, Weights) else np.asarray(weights, dtype=np.float64)
        return np.tensordot(w, self.terms, axes=1)

    def score_block(self, alphas) -> np.ndarray:
        """(n, n) P̃[i, j] on the reachable block (eq. 13)."""
        return np.tensordot(np.asarray(alphas, dtype=np.float64), self.parts, axes=1)


def check_alphas(alphas) -> tuple[float, float, float]:
    """(α_s, α_d, α_θ) as floats, each finite and > 0; otherwise InputError."""
    try:
        values = tuple(float(a) for a in alphas)
    except (TypeError, ValueError):
        raise InputError(f"alphas: expected three numbers α_s, α_d, α_θ, got {alphas!r}") from None
    if len(values) != 3:
        raise InputError(f"alphas: expected three numbers α_s, α_d, α_θ, got {len(values)}")
    for name, value in zip(ALPHA_NAMES, values, strict=True):
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"alpha α_{name}: expected a number in (0, ∞), got {value!r}")
    return values


def check_m0(m0) -> int:
    from planner.validate import integer

    return integer(m0, "m0", 1)


def frame_counts(frame: Frame, m0: int, occluders: np.ndarray | None = None) -> np.ndarray:
    """(N,) counts the planner uses for ``frame``: the clouds' (or ``occluders``) with the scene's
    forced occlusions raised to m0 (as `planner.tracking.next_view`)."""
    n = frame.dome.n_views
    forced = np.array([i - 1 for i in frame.scene.forced_occlusions], dtype=np.int64)
    if len(forced) and (forced.min() < 0 or forced.max() >= n):
        raise InputError(f"scene {frame.scene.name}: forced occlusion outside 1..{n}")
    base = frame.occluders if occluders is None else np.asarray(occluders)
    return forced_counts(base, forced, m0)


def scene_arrays(frame: Frame, m0: int = 3, occluders: np.ndarray | None = None) -> SceneArrays:
    """Precompute the per-scene arrays of training and evaluation (see `SceneArrays`).

    ``occluders`` (N,) replaces the frame's counts (a frame of a sequence on the same geometry).
    InputError when fewer than two views are reachable (no transition to train or evaluate).
    """
    m0 = check_m0(m0)
    dome, kin = frame.dome, frame.kinematics
    name = frame.scene.name
    views = np.flatnonzero(kin.reachable)
    if len(views) < 2:
        raise InputError(f"scene {name}: {len(views)} reachable view(s); training and evaluation need at least two")
    counts = frame_counts(frame, m0, occluders)
    terms = np.empty((4, len(views), len(views)))
    unit = Weights(0.25, 0.25, 0.25, 0.25)
    for col, j in enumerate(views):
        t = score(
            theta=dome.theta,
            theta_lim=dome.theta_lim,
            occluders=counts,
            m0=m0,
            angle_from_current=frame.geodesic[j],
            joint_distance_from_current=kin.joint_distance_from(j),
            sigma_jt=kin.sigma_jt,
            candidates=kin.reachable,
            weights=unit,
        )
        for k, term in enumerate((t.p_nocc, t.p_vis, t.p_dist, t.p_jt)):  # WEIGHT_NAMES order
            terms[k, :, col] = term[views]
    free = counts < m0
    block = np.ix_(views, views)
    parts = np.stack(
        [
            np.broadcast_to(free[views, None], (len(views), len(views))).astype(np.float64),
            np.exp(-dome.radius * frame.geodesic[block]),  # d_{t+1,t} = r θ_{t+1,t} in metres
            np.broadcast_to(np.exp(-dome.theta[views])[:, None], (len(views), len(views))),  # θ_{t+1}
        ]
    )
    flat_t, flat_s = terms.reshape(4, -1), parts.reshape(3, -1)
    return SceneArrays(
        name=name,
        m0=m0,
        n_views=dome.n_views,
        radius=float(dome.radius),
        theta_lim=float(dome.theta_lim),
        views=views,
        terms=terms,
        parts=parts,
        gram_terms=flat_t @ flat_t.T,
        cross=flat_t @ flat_s.T,
        gram_parts=flat_s @ flat_s.T,
        free=free,
        occluders=counts,
        geodesic=np.asarray(frame.geodesic),
        joint_distances=np.asarray(kin.joint_distances),
        theta=np.asarray(dome.theta),
        height=dome.radius * np.cos(np.asarray(dome.theta)),
        reasons=tuple(kin.reasons),
        sigma_jt=float(kin.sigma_jt),
    )


def as_arrays(scenes, m0: int = 3, progress: Progress | None = None) -> list[SceneArrays]:
    """Frames or SceneArrays → SceneArrays (frames are precomputed at ``m0``)."""
    scenes = list(scenes)
    out = []
    for k, item in enumerate(scenes):
        if isinstance(item, SceneArrays):
            if item.m0 != m0:
                raise InputError(f"scene {item.name}: arrays were built for m0 = {item.m0}, not {m0}")
            out.append(item)
        else:
            out.append(scene_arrays(item, m0))
        if progress:
            progress(f"scene {out[-1].name}", (k + 1) / len(scenes))
    names = [a.name for a in out]
    if len(set(names)) != len(names):
        raise InputError(f"scenes: duplicate scene names {sorted({n for n in names if names.count(n) > 1})}")
    return out


# ------------------------------------------------------------------ eq. 13


def prescribed_score(frame: Frame, alphas: tuple[float, float, float] = PAPER_ALPHAS, m0: int = 3) -> np.ndarray:
    """(N, N) P̃[i, j] of eq. 13 for next view i and current view j (0-based):
    α_s Ω_{t+1} + α_d e^{−d_{t+1,t}} + α_θ e^{−θ_{t+1}}, d in metres, θ in rad.

    NaN where i or j is unreachable (no such pair enters the fit)."""
    alphas = check_alphas(alphas)
    arrays = scene_arrays(frame, m0)
    out = np.full((arrays.n_views, arrays.n_views), np.nan)
    out[np.ix_(arrays.views, arrays.views)] = arrays.score_block(alphas)
    return out


# ------------------------------------------------------------------ eq. 14: the simplex QP


def _faces(d: int) -> np.ndarray:
    """(2^d − 1, d) bool: every non-empty support set of the d-simplex (its faces)."""
    return np.array([[bool(mask >> k & 1) for k in range(d)] for mask in range(1, 2**d)])


_FACES4 = _faces(4)


def _face_systems(Q: np.ndarray, c: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """KKT systems of min wᵀQw − 2cᵀw s.t. Σw = 1, w_k = 0 off the face, for a batch.

    Q (B, d, d), c (B, d) → K (B, F, d+1, d+1), r (B, F, d+1): rows k on the face are
    2(Qw)_k − λ = 2c_k, rows off the face w_k = 0, the last row Σ w = 1."""
    B, d = c.shape
    F = len(faces)
    K = np.zeros((B, F, d + 1, d + 1))
    r = np.zeros((B, F, d + 1))
    on = faces[None, :, :, None]  # (1, F, d, 1)
    K[:, :, :d, :d] = np.where(on, 2.0 * Q[:, None] * faces[None, :, None, :], np.eye(d)[None, None])
    K[:, :, :d, d] = np.where(faces[None], -1.0, 0.0)
    K[:, :, d, :d] = 1.0
    r[:, :, :d] = np.where(faces[None], 2.0 * c[:, None, :], 0.0)
    r[:, :, d] = 1.0
    return K, r


def _solve_systems(K: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Batched K x = r; the singular systems (a face where Q is singular) by least squares."""
    try:
        return np.linalg.solve(K, r[..., None])[..., 0]
    except np.linalg.LinAlgError:
        singular = np.linalg.svd(K, compute_uv=False)
        ok = singular[..., -1] > 1e-13 * singular[..., 0]
        out = np.empty(r.shape)
        out[ok] = np.linalg.solve(K[ok], r[ok][..., None])[..., 0]
        out[~ok] = (np.linalg.pinv(K[~ok]) @ r[~ok][..., None])[..., 0]
        return out


def solve_simplex_qp(Q: np.ndarray, c: np.ndarray, tolerance: float = 1e-10) -> np.ndarray:
    """argmin_w wᵀQw − 2cᵀw over the probability simplex {w ≥ 0, Σw = 1}, exactly.

    Q: (d, d) symmetric positive semi-definite, c: (d,), or batches (B, d, d), (B, d) → (B, d).

    Face enumeration: the optimum lies in the relative interior of some face of the simplex (a
    support set S); there it minimises the quadratic over the affine hull {Σw = 1, w_k = 0 off S}
    and solves that face's KKT system. When Q restricted to the face is singular the minimisers
    form an affine set and its points on the face's boundary lie on smaller faces, down to ones
    where the minimiser is unique (vertices always are), so solving every face's system (least
    squares where singular), keeping the feasible solutions (w ≥ −tolerance) and taking the one of
    least objective is the global minimum of this convex problem. Ties: the first face in
    enumeration order (smaller support first for equal objective within 1e-15 relative).
    """
    Q = np.asarray(Q, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    single = c.ndim == 1
    if single:
        Q, c = Q[None], c[None]
    d = c.shape[1]
    faces = _FACES4 if d == 4 else _faces(d)
    K, r = _face_systems(Q, c, faces)
    sol = _solve_systems(K, r)
    w = np.where(faces[None], sol[..., :d], 0.0)  # (B, F, d), exactly 0 off the face
    scale = np.maximum(1.0, np.abs(w).max(axis=-1, keepdims=True))
    feasible = np.all(w >= -tolerance * scale, axis=-1) & (np.abs(w.sum(axis=-1) - 1.0) < 1e-9)
    objective = np.einsum("bfi,bij,bfj->bf", w, Q, w) - 2.0 * np.einsum("bfi,bi->bf", w, c)
    magnitude = np.abs(np.einsum("bii->b", Q))[:, None] + np.abs(c).sum(axis=-1, keepdims=True) + 1e-300
    # Prefer smaller faces on (numerical) ties: order faces by support size, keep the first best.
    order = np.argsort(faces.sum(axis=1), kind="stable")
    objective_sorted = np.where(feasible, objective, np.inf)[:, order]
    best_value = objective_sorted.min(axis=1, keepdims=True)
    within = objective_sorted <= best_value + 1e-15 * magnitude
    chosen = order[np.argmax(within, axis=1)]
    out = np.clip(w[np.arange(len(w)), chosen], 0.0, None)
    out /= out.sum(axis=1, keepdims=True)
    return out[0] if single else out


def solve_nonnegative_qp(Q: np.ndarray, c: np.ndarray, tolerance: float = 1e-10) -> np.ndarray:
    """argmin_v vᵀQv − 2cᵀv over v ≥ 0 (NNLS in Gram form), exactly, by enumerating the 2^d
    supports (the empty one included) as `solve_simplex_qp` does. (d,) or batches (B, d)."""
    Q = np.asarray(Q, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    single = c.ndim == 1
    if single:
        Q, c = Q[None], c[None]
    B, d = c.shape
    faces = _FACES4 if d == 4 else _faces(d)
    K = np.where(faces[None, :, :, None], Q[:, None] * faces[None, :, None, :], np.eye(d)[None, None])
    r = np.where(faces[None], c[:, None, :], 0.0)
    v = np.where(faces[None], _solve_systems(K, r), 0.0)
    v = np.concatenate([np.zeros((B, 1, d)), v], axis=1)  # the empty support: v = 0
    sizes = np.concatenate([[0], faces.sum(axis=1)])
    scale = np.maximum(1.0, np.abs(v).max(axis=-1, keepdims=True))
    feasible = np.all(v >= -tolerance * scale, axis=-1)
    objective = np.einsum("bfi,bij,bfj->bf", v, Q, v) - 2.0 * np.einsum("bfi,bi->bf", v, c)
    magnitude = np.abs(np.einsum("bii->b", Q))[:, None] + np.abs(c).sum(axis=-1, keepdims=True) + 1e-300
    order = np.argsort(sizes, kind="stable")
    objective_sorted = np.where(feasible, objective, np.inf)[:, order]
    within = objective_sorted <= objective_sorted.min(axis=1, keepdims=True) + 1e-15 * magnitude
    chosen = order[np.argmax(within, axis=1)]
    out = np.clip(v[np.arange(B), chosen], 0.0, None)
    return out[0] if single else out


SCALES = ("fitted", "none")


def solve_weights(Q: np.ndarray, c: np.ndarray, scale: str = "fitted") -> tuple[np.ndarray, np.ndarray]:
    """The weights of eq. 14 for the quadratic (Q, c), exactly, and the scale s of P_total.

    scale "none": eq. 14 as printed, min_{w ∈ Δ} Σ (P_total − P̃)² (s = 1).
    scale "fitted": min_{w ∈ Δ, s ≥ 0} Σ (s·P_total − P̃)²; with v = s·w this is NNLS in v
    (`solve_nonnegative_qp`), w = v / Σv, s = Σv. If v = 0 (P̃ uncorrelated with every term) the
    weights are eq. 14's as printed and s = 0. Batched: (B, 4, 4), (B, 4) → (B, 4), (B,)."""
    if scale not in SCALES:
        raise InputError(f"scale: expected one of {', '.join(SCALES)}, got {scale!r}")
    Q = np.asarray(Q, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    if scale == "none":
        w = solve_simplex_qp(Q, c)
        return w, np.ones(w.shape[:-1])
    v = solve_nonnegative_qp(Q, c)
    s = v.sum(axis=-1)
    zero = s <= 0
    w = np.where(zero[..., None], 0.0, v / np.where(zero, 1.0, s)[..., None])
    if np.any(zero):
        fallback = solve_simplex_qp(Q, c)
        w = np.where(zero[..., None], fallback, w)
    return w, s


def solve_simplex_slsqp(
    Q: np.ndarray,
    c: np.ndarray,
    seed: int | None = 0,
    start: np.ndarray | None = None,
    scale: str = "none",
    tolerance: float = 1e-16,
    max_iterations: int = 1000,
) -> tuple[np.ndarray, float]:
    """The paper's way: start from uniform random weights normalised to sum 1 (``seed``), then a
    constrained solver (scipy SLSQP in place of Matlab's fmincon) with w ∈ [0, 1], Σw = 1.

    scale "none": over w alone (s = 1); "fitted": over (w, s), s ≥ 0, started at the best s for
    the random w. The quadratic is scaled by its trace so ``tolerance`` is relative.
    Returns (w, s)."""
    from scipy.optimize import minimize

    if scale not in SCALES:
        raise InputError(f"scale: expected one of {', '.join(SCALES)}, got {scale!r}")
    Q = np.asarray(Q, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    d = len(c)
    if start is None:
        start = np.random.default_rng(seed).uniform(0.0, 1.0, size=d)
        start = start / start.sum()
    start = np.asarray(start, dtype=np.float64)
    k = 1.0 / max(float(np.trace(Q)), 1e-300)
    Qs, cs = Q * k, c * k
    sum_to_one = {
        "type": "eq",
        "fun": lambda x: float(x[:d].sum() - 1.0),
        "jac": lambda x: np.concatenate([np.ones(d), np.zeros(len(x) - d)]),
    }
    options = {"ftol": tolerance, "maxiter": max_iterations}
    if scale == "none":
        result = minimize(
            lambda w: float(w @ Qs @ w - 2.0 * cs @ w),
            start,
            jac=lambda w: 2.0 * (Qs @ w - cs),
            method="SLSQP",
            bounds=[(0.0, 1.0)] * d,
            constraints=[sum_to_one],
            options=options,
        )
        w, s = result.x, 1.0
    else:
        s0 = max(float(cs @ start) / max(float(start @ Qs @ start), 1e-300), 0.0)

        def f(x):
            w, s = x[:d], x[d]
            return float(s * s * (w @ Qs @ w) - 2.0 * s * (cs @ w))

        def grad(x):
            w, s = x[:d], x[d]
            return np.concatenate([2.0 * s * s * (Qs @ w) - 2.0 * s * cs, [2.0 * s * (w @ Qs @ w) - 2.0 * (cs @ w)]])

        result = minimize(
            f,
            np.concatenate([start, [s0]]),
            jac=grad,
            method="SLSQP",
            bounds=[(0.0, 1.0)] * d + [(0.0, None)],
            constraints=[sum_to_one],
            options=options,
        )
        w, s = result.x[:d], float(result.x[d])
    w = np.clip(w, 0.0, None)
    return w / w.sum(), s


def kkt_violation(Q: np.ndarray, c: np.ndarray, w: np.ndarray, support_tolerance: float = 1e-9) -> float:
    """Largest violation of the KKT conditions of min wᵀQw − 2cᵀw on the simplex at ``w``,
    relative to the gradient's scale: primal feasibility (w ≥ 0, Σw = 1), stationarity on the
    support (∇f_k = λ for w_k > 0) and dual feasibility off it (∇f_k ≥ λ). 0 at the optimum."""
    Q, c, w = (np.asarray(a, dtype=np.float64) for a in (Q, c, w))
    g = 2.0 * (Q @ w - c)
    scale = max(1.0, float(np.abs(g).max()), 2.0 * float(np.abs(Q).max()))
    support = w > support_tolerance
    lam = float(g[support].mean()) if support.any() else float(g.min())
    primal = max(float(-w.min()), abs(float(w.sum()) - 1.0))
    stationarity = float(np.abs(g[support] - lam).max()) if support.any() else 0.0
    dual = float(max(0.0, -(g[~support] - lam).min())) if (~support).any() else 0.0
    return max(primal, (stationarity + dual) / scale)


# ------------------------------------------------------------------ fitting


@dataclass(frozen=True)
class FitResult:
    """Weights minimising eq. 14 on the training scenes.

    residual: eq. 14's sum of squares at the weights; n_pairs: the (next, current) pairs summed."""

    weights: Weights
    residual: float
    n_pairs: int
    alphas: tuple[float, float, float] = PAPER_ALPHAS
    method: str = "exact"
    scenes: tuple[str, ...] = ()
    scale_mode: str = "fitted"
    scale: float = 1.0  # s of Σ (s·P_total − P̃)²; 1 for scale_mode "none"

    @property
    def rms(self) -> float:
        return math.sqrt(self.residual / self.n_pairs) if self.n_pairs else float("nan")

    def to_json(self) -> dict:
        return {
            "weights": self.weights.as_dict(),
            "residual": self.residual,
            "rms": self.rms,
            "n_pairs": self.n_pairs,
            "alphas": list(self.alphas),
            "method": self.method,
            "scale_mode": self.scale_mode,
            "scale": self.scale,
            "scenes": list(self.scenes),
        }


@dataclass(frozen=True)
class Quadratic:
    """Eq. 14 as wᵀQw − 2cᵀw + β summed over a set of scenes, with c and β linear/quadratic in α."""

    gram_terms: np.ndarray  # (4, 4)
    cross: np.ndarray  # (4, 3)
    gram_parts: np.ndarray  # (3, 3)
    n_pairs: int

    @classmethod
    def of(cls, arrays: Iterable[SceneArrays]) -> Quadratic:
        arrays = list(arrays)
        return cls(
            sum((a.gram_terms for a in arrays), np.zeros((4, 4))),
            sum((a.cross for a in arrays), np.zeros((4, 3))),
            sum((a.gram_parts for a in arrays), np.zeros((3, 3))),
            sum(a.n_pairs for a in arrays),
        )

    def residual(self, w: np.ndarray, alphas, scale: float = 1.0) -> float:
        """Σ (s·P_total − P̃)² from the Gram matrices (clamped at 0 against round-off)."""
        alphas = np.asarray(alphas, dtype=np.float64)
        value = (
            scale * scale * (w @ self.gram_terms @ w)
            - 2.0 * scale * (w @ (self.cross @ alphas))
            + alphas @ self.gram_parts @ alphas
        )
        return float(max(value, 0.0))


def residual(arrays: Iterable[SceneArrays], weights, alphas, scale: float = 1.0) -> float:
    """Eq. 14 summed directly over the pairs (no Gram shortcut): Σ_s Σ_ij (s·P_total − P̃)²."""
    return float(sum(np.sum((scale * a.p_total(weights) - a.score_block(alphas)) ** 2) for a in arrays))


METHODS = ("exact", "slsqp")


def fit_weights(
    frames: Sequence,
    alphas=PAPER_ALPHAS,
    m0: int = 3,
    method: str = "exact",
    progress: Progress | None = None,
    seed: int | None = 0,
    scale: str = "fitted",
) -> FitResult:
    """w* of eq. 14 on ``frames`` (Frames or precomputed `SceneArrays`).

    method "exact": face enumeration (`solve_weights`); "slsqp": the paper's random start and
    constrained solver (`solve_simplex_slsqp`, ``seed`` for the start).
    scale "fitted" (default): min over w ∈ Δ and s ≥ 0 of Σ (s·P_total − P̃)²; "none": eq. 14 as
    printed (s = 1). See the module's method notes for why."""
    alphas = check_alphas(alphas)
    if method not in METHODS:
        raise InputError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    if scale not in SCALES:
        raise InputError(f"scale: expected one of {', '.join(SCALES)}, got {scale!r}")
    arrays = as_arrays(frames, check_m0(m0), progress)
    if not arrays:
        raise InputError("training needs at least one scene")
    quad = Quadratic.of(arrays)
    c = quad.cross @ np.asarray(alphas)
    if method == "exact":
        w, s = solve_weights(quad.gram_terms, c, scale)
    else:
        w, s = solve_simplex_slsqp(quad.gram_terms, c, seed=seed, scale=scale)
    s = float(s)
    return FitResult(
        Weights.from_array(w),
        residual(arrays, w, alphas, s),
        quad.n_pairs,
        alphas,
        method,
        tuple(a.name for a in arrays),
        scale,
        s,
    )


# ------------------------------------------------------------------ the fitted planner's behaviour


def decide(arrays: SceneArrays, weights: np.ndarray) -> np.ndarray:
    """The planner's next view for every reachable start, for one or many weight vectors.

    weights (4,) or (B, 4) → (n,) or (B, n) int64 next views (0-based, full indices) for starts
    ``arrays.views``; the tie-break is `planner.objective.argmax_view`'s (stay if the current view
    is within 1e-12 of the best, else the lowest index)."""
    w = np.asarray(weights, dtype=np.float64)
    single = w.ndim == 1
    W = w[None] if single else w
    p = np.einsum("bk,kij->bij", W, arrays.terms)  # (B, n_next, n_current)
    best = p.max(axis=1, keepdims=True)
    ties = p >= best - ARGMAX_TOLERANCE
    n = p.shape[1]
    stay = ties[:, np.arange(n), np.arange(n)]
    first = np.argmax(ties, axis=1)
    chosen = np.where(stay, np.arange(n)[None], first)
    out = arrays.views[chosen]
    return out[0] if single else out


@dataclass(frozen=True)
class Behaviour:
    """What the planner does over a set of (scene, reachable start) cases.

    jumps: cases where next ≠ start. move_cm: geodesic distance r·θ of each jump (cm), summed in
    total_move_cm; rise_cm: the height gained along the table normal by the jumps, summed in
    total_rise_cm. occluded_ends: cases ending on an occluded view although a free reachable view
    existed; unavoidable_occluded: cases where every reachable view was occluded."""

    cases: int
    jumps: int
    total_move_cm: float
    total_rise_cm: float
    occluded_ends: int
    unavoidable_occluded: int

    @property
    def mean_move_cm(self) -> float:
        """Mean geodesic distance of a jump (cm); NaN without jumps."""
        return self.total_move_cm / self.jumps if self.jumps else float("nan")

    @property
    def mean_move_all_cm(self) -> float:
        """Mean geodesic distance over all cases, stays counting 0 (cm)."""
        return self.total_move_cm / self.cases if self.cases else float("nan")

    @property
    def mean_rise_cm(self) -> float:
        return self.total_rise_cm / self.jumps if self.jumps else float("nan")

    def __add__(self, other: Behaviour) -> Behaviour:
        return Behaviour(
            self.cases + other.cases,
            self.jumps + other.jumps,
            self.total_move_cm + other.total_move_cm,
            self.total_rise_cm + other.total_rise_cm,
            self.occluded_ends + other.occluded_ends,
            self.unavoidable_occluded + other.unavoidable_occluded,
        )

    @classmethod
    def empty(cls) -> Behaviour:
        return cls(0, 0, 0.0, 0.0, 0, 0)

    def to_json(self) -> dict:
        def number(x):
            return None if not math.isfinite(x) else float(x)

        return {
            "cases": self.cases,
            "jumps": self.jumps,
            "mean_move_cm": number(self.mean_move_cm),
            "mean_move_all_cm": number(self.mean_move_all_cm),
            "mean_rise_cm": number(self.mean_rise_cm),
            "occluded_ends": self.occluded_ends,
            "unavoidable_occluded": self.unavoidable_occluded,
        }


def behaviour_of(arrays: SceneArrays, next_views: np.ndarray) -> Behaviour:
    """`Behaviour` of the next views (n,) (full 0-based indices) for the starts ``arrays.views``."""
    starts = arrays.views
    moved = next_views != starts
    move = arrays.radius * arrays.geodesic[next_views, starts] * 100.0
    rise = (arrays.height[next_views] - arrays.height[starts]) * 100.0
    any_free = bool(arrays.free[arrays.views].any())
    ends_occluded = ~arrays.free[next_views]
    return Behaviour(
        len(starts),
        int(moved.sum()),
        float(move[moved].sum()),
        float(rise[moved].sum()),
        int(ends_occluded.sum()) if any_free else 0,
        0 if any_free else len(starts),
    )


def _behaviour_batch(arrays: SceneArrays, next_views: np.ndarray) -> np.ndarray:
    """(B, 6) float rows [cases, jumps, total_move_cm, total_rise_cm, occluded_ends, unavoidable]."""
    starts = arrays.views[None]
    moved = next_views != starts
    move = arrays.radius * arrays.geodesic[next_views, starts] * 100.0
    rise = (arrays.height[next_views] - arrays.height[starts]) * 100.0
    any_free = bool(arrays.free[arrays.views].any())
    out = np.zeros((len(next_views), 6))
    out[:, 0] = starts.shape[1]
    out[:, 1] = moved.sum(axis=1)
    out[:, 2] = np.where(moved, move, 0.0).sum(axis=1)
    out[:, 3] = np.where(moved, rise, 0.0).sum(axis=1)
    out[:, 4] = (~arrays.free[next_views]).sum(axis=1) if any_free else 0
    out[:, 5] = 0 if any_free else starts.shape[1]
    return out


def _behaviour_from_row(row: np.ndarray) -> Behaviour:
    return Behaviour(int(row[0]), int(row[1]), float(row[2]), float(row[3]), int(row[4]), int(row[5]))


def _agreement_batch(
    arrays: SceneArrays, next_views: np.ndarray, labels: Mapping[tuple[str, int], int] | None
) -> np.ndarray:
    """(B, 2) [labelled cases, agreements] against ``labels`` {(scene, start 1-based): next 1-based}."""
    out = np.zeros((len(next_views), 2))
    if not labels:
        return out
    wanted = np.array([labels.get((arrays.name, int(s) + 1), 0) - 1 for s in arrays.views])
    labelled = wanted >= 0
    out[:, 0] = labelled.sum()
    out[:, 1] = ((next_views == wanted[None]) & labelled[None]).sum(axis=1)
    return out


# ------------------------------------------------------------------ cross-validation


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


def _cv_core(arrays: list[SceneArrays], alpha_matrix: np.ndarray, labels, splits, scale: str) -> dict:
    """Vectorised CV for many α at once. alpha_matrix (A, 3). Returns arrays indexed [a, split]."""
    A, P = len(alpha_matrix), len(splits)
    S = len(arrays)
    G = np.stack([a.gram_terms for a in arrays])  # (S, 4, 4)
    X = np.stack([a.cross for a in arrays])  # (S, 4, 3)
    Y = np.stack([a.gram_parts for a in arrays])  # (S, 3, 3)
    pairs = np.array([a.n_pairs for a in arrays], dtype=np.float64)
    train_mask = np.zeros((P, S))
    for p, (train, _) in enumerate(splits):
        train_mask[p, list(train)] = 1.0
    Q = np.einsum("ps,skl->pkl", train_mask, G)  # (P, 4, 4)
    XA = np.einsum("skm,am->ask", X, alpha_matrix)  # (A, S, 4)
    YA = np.einsum("am,smn,an->as", alpha_matrix, Y, alpha_matrix)  # (A, S)
    c = np.einsum("ps,ask->apk", train_mask, XA)  # (A, P, 4)
    W, s = solve_weights(np.broadcast_to(Q[None], (A, P, 4, 4)).reshape(A * P, 4, 4), c.reshape(A * P, 4), scale)
    W, scales = W.reshape(A, P, 4), s.reshape(A, P)
    # Per-scene residual for each (a, p): s² wᵀG_s w − 2 s wᵀ XA_s + YA_s.
    per_scene = (
        scales[..., None] ** 2 * np.einsum("apk,skl,apl->aps", W, G, W)
        - 2.0 * scales[..., None] * np.einsum("apk,ask->aps", W, XA)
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
        rows = _behaviour_batch(arr, nxt).reshape(A, P, 6)
        behaviour += rows * test_of[None, :, None]
        agreement += _agreement_batch(arr, nxt, labels).reshape(A, P, 2) * test_of[None, :, None]
    return dict(
        W=W, s=scales, per_scene=per_scene, train_mask=train_mask, pairs=pairs, behaviour=behaviour, agreement=agreement
    )


def cross_validate(
    frames: Sequence,
    alphas=PAPER_ALPHAS,
    m0: int = 3,
    labels: Mapping[tuple[str, int], int] | None = None,
    train_size: int | None = None,
    progress: Progress | None = None,
    scale: str = "fitted",
) -> CrossValidation:
    """Train on every C(n, n/2) split of the scenes and test on the rest (sec. 7.1: 70 splits).

    labels: optional {(scene, start 1-based): next 1-based} for the test agreement."""
    alphas = check_alphas(alphas)
    m0 = check_m0(m0)
    arrays = as_arrays(frames, m0, progress)
    splits = splits_of(len(arrays), train_size)
    core = _cv_core(arrays, np.array([alphas]), labels, splits, scale)
    return _cross_validation(arrays, alphas, splits, core, 0, fit_weights(arrays, alphas, m0, scale=scale))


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
                train_residual=float(core["per_scene"][a, p][mask].sum()),
                test_residual=float(core["per_scene"][a, p][~mask].sum()),
                train_pairs=int(core["pairs"][mask].sum()),
                test_pairs=int(core["pairs"][~mask].sum()),
                behaviour=_behaviour_from_row(core["behaviour"][a, p]),
                labelled=int(core["agreement"][a, p, 0]),
                agreements=int(core["agreement"][a, p, 1]),
            )
        )
    return CrossValidation(tuple(alphas), tuple(names), tuple(results), full)


# ------------------------------------------------------------------ the α search (sec. 6.1, 7.2)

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
    m0: int = 3,
    labels: Mapping[tuple[str, int], int] | None = None,
    train_size: int | None = None,
    progress: Progress | None = None,
    chunk: int = 8,
    scale: str = "fitted",
) -> AlphaSweep:
    """Cross-validate every α of ``grid`` (default `alpha_grid()`: 64 combinations) and choose one
    by `SELECTION_RULE`. ``chunk`` α are solved per vectorised batch (progress after each)."""
    m0 = check_m0(m0)
    grid = [check_alphas(a) for a in (alpha_grid() if grid is None else grid)]
    if not grid:
        raise InputError("alpha sweep: empty grid")
    arrays = as_arrays(frames, m0)
    splits = splits_of(len(arrays), train_size)
    rows: list[AlphaRow] = []
    for start in range(0, len(grid), chunk):
        block = np.array(grid[start : start + chunk])
        core = _cv_core(arrays, block, labels, splits, scale)
        full_core = _full_fit(arrays, block, labels, scale)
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
                scale,
                float(full_core["s"][a]),
            )
            rows.append(
                AlphaRow(
                    alphas,
                    _cross_validation(arrays, alphas, splits, core, a, full),
                    _behaviour_from_row(full_core["behaviour"][a]),
                    int(full_core["agreement"][a, 0]),
                    int(full_core["agreement"][a, 1]),
                )
            )
        if progress:
            progress(f"α sweep {len(rows)}/{len(grid)}", len(rows) / len(grid))
    keys = [r.key() for r in rows]
    chosen = min(range(len(rows)), key=lambda k: (keys[k], k))
    return AlphaSweep(tuple(rows), chosen)


def _full_fit(arrays: list[SceneArrays], alpha_matrix: np.ndarray, labels, scale: str) -> dict:
    quad = Quadratic.of(arrays)
    c = alpha_matrix @ quad.cross.T  # (A, 4)
    W, s = solve_weights(np.broadcast_to(quad.gram_terms, (len(c), 4, 4)), c, scale)
    res = np.array([quad.residual(w, al, sc) for w, al, sc in zip(W, alpha_matrix, s, strict=True)])
    behaviour = np.zeros((len(c), 6))
    agreement = np.zeros((len(c), 2))
    for arr in arrays:
        nxt = decide(arr, W)
        behaviour += _behaviour_batch(arr, nxt)
        agreement += _agreement_batch(arr, nxt, labels)
    return dict(W=W, s=s, residual=res, behaviour=behaviour, agreement=agreement)


__all__ = [
    "ALPHA_GRID",
    "PAPER_ALPHAS",
    "PAPER_WEIGHTS",
    "SELECTION_RULE",
    "AlphaRow",
    "AlphaSweep",
    "Behaviour",
    "CrossValidation",
    "FitResult",
    "Quadratic",
    "SceneArrays",
    "SplitResult",
    "alpha_grid",
    "alpha_sweep",
    "as_arrays",
    "behaviour_of",
    "check_alphas",
    "cross_validate",
    "decide",
    "fit_weights",
    "kkt_violation",
    "prescribed_score",
    "residual",
    "scene_arrays",
    "solve_nonnegative_qp",
    "solve_simplex_qp",
    "solve_simplex_slsqp",
    "solve_weights",
    "splits_of",
    "SCALES",
]
