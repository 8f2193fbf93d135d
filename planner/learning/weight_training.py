"""Training the mixture weights w of P_total (paper sec. 6.1, eqs. 13–14; sec. 7.2).

The paper prescribes a score P̃ for every transition j → i between views (eq. 13) and fits the
weights of P_total (eq. 2) to it by least squares over "all pairs of reachable views" of the
training scenes (eq. 14), with w ≥ 0 and Σw = 1. This module does that, fast enough to sweep all 64
α combinations over all 70 cross-validation splits in seconds:

* `scene_arrays` precomputes, once per scene and m0, the four term matrices T_k[i, j] of P_total
  (from `planner.core.objective.score`, the same code the planner runs) and the three parts of P̃ over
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

* **The reading** of eqs. 13–14 is a `Reading` (fit × θ), passed through every function here:
  ``fit`` "none" (eq. 14 as printed), "scale" (s·P_total) or "affine" (s·P_total + b), and
  ``theta`` "current" (θ_t in e^{−θ}, as printed) or "next" (θ_{t+1}). The default is
  **affine/current**, the one reading under which the fit reproduces the paper (on the datasets:
  w = [0.067, 0.160, 0.751, 0.022], the paper's ordering on all 70 CV splits, the same next view
  as the paper's w in 328 of 328 cases); see README "Method notes" for every reading's figures.
* **θ_t, as printed, is exactly invisible to w under the affine fit.** e^{−θ_t} is the same for
  every candidate i of a current view j, and every term of P_total has the same sum over i for
  every j (P_vis, P_dist, P_jt sum to 1, P_nocc to the number of free views), so once the offset
  b has taken the mean, that part of P̃ is orthogonal to every term: w does not depend on α_θ at
  all (only on α_s : α_d), and the θ part only adds to the residual. Under θ_{t+1} the part
  varies with the candidate like P_vis does, and the fit puts most weight on P_vis.
* **d in e^{−d}** is the geodesic distance r·θ_{t+1,t} in metres (eq. 8), as in the paper's
  Table 1 (distances 0.30–0.54 on the 0.7 m dome). In centimetres e^{−d} would be 1 for staying
  and < e^{−7} for any move: a "stay" indicator, not a distance preference.
* **Ω_{t+1}** is 1 when the new view is free (m^i < m0, forced occlusions included), as P_nocc.
* **"All pairs of reachable views"** are the ordered pairs (i, j) of reachable views of a scene,
  i = next, j = current, *including i = j* (staying is a choice the planner makes, and the pair
  that teaches it when to stay): n² pairs for n reachable views, 41² = 1681 per scene. Unreachable
  views are in no pair (P_total is not defined for them). P̃ is NaN outside the reachable block.
* **Scale and offset.** Eq. 14 as printed (fit "none") compares P_total, whose terms are
  normalised (≤ 1, three of them summing to 1 over ~41 views), with P̃ of order α_s + α_d + α_θ;
  the fit then always puts all weight on the one unnormalised term, P_nocc (w = [1, 0, 0, 0] on
  every data set we tried). The planner's argmax is unchanged by a positive factor and by an
  offset on P_total, so fit "scale" fits min over w ∈ Δ and s ≥ 0 of Σ (s·P_total − P̃)², NNLS in
  v = s·w (`solve_nonnegative_qp`), w = v / Σv; fit "affine" adds a free b: for any v the best b
  is the mean residual, and putting it back leaves the NNLS of the centred quadratic (exact).
* **Residual** is eq. 14's sum of squares (with s and b); `rms` = sqrt(residual / pairs) compares
  sets of different sizes.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from planner.base.errors import InputError
from planner.core.decision import Frame, frame_counts
from planner.core.objective import WEIGHT_NAMES, Weights, score

PAPER_ALPHAS = (0.5, 1.0, 2.0)
PAPER_WEIGHTS = Weights.paper()
ALPHA_GRID = (0.5, 1.0, 1.5, 2.0)
ALPHA_NAMES = ("s", "d", "theta")  # [α_s, α_d, α_θ]
ARGMAX_TOLERANCE = 1e-12  # as planner.core.objective.argmax_view

Progress = Callable[[str, float], None]

FITS = ("scale", "affine", "none")  # how P_total is compared with P̃ in eq. 14
THETAS = ("current", "next")  # which view's angle θ is in eq. 13
FIT_TEXT = {"none": "P_total (eq. 14 as printed)", "scale": "s·P_total", "affine": "s·P_total + b"}
THETA_TEXT = {"next": "θ_{t+1}", "current": "θ_t (as printed)"}


@dataclass(frozen=True)
class Reading:
    """How eqs. 13–14 are read: one small value passed through training, the report and the app.

    fit: "scale" fits s·P_total to P̃ (s ≥ 0 free), "affine" fits s·P_total + b (s ≥ 0, b free),
        "none" is eq. 14 as printed (s = 1, b = 0). A positive scale and an offset leave the
        planner's argmax unchanged, so the three differ only in which w they find.
    theta: "next" puts θ_{t+1} (the new view's angle) in eq. 13's e^{−θ}, "current" the current
        view's θ_t, as printed.
    """

    fit: str = "affine"
    theta: str = "current"

    def __post_init__(self):
        if self.fit not in FITS:
            raise InputError(f"fit: expected one of {', '.join(FITS)}, got {self.fit!r}")
        if self.theta not in THETAS:
            raise InputError(f"theta: expected one of {', '.join(THETAS)}, got {self.theta!r}")

    @property
    def name(self) -> str:
        """ "affine/current" and so on; `Reading.parse` reads it back."""
        return f"{self.fit}/{self.theta}"

    @property
    def text(self) -> str:
        """For people: "s·P_total + b, θ_t (as printed)"."""
        return f"{FIT_TEXT[self.fit]}, {THETA_TEXT[self.theta]}"

    @classmethod
    def parse(cls, text: str) -> Reading:
        """ "fit/theta" (or "fit,theta") → Reading; InputError otherwise."""
        parts = [p.strip() for p in str(text).replace(",", "/").split("/")]
        if len(parts) != 2:
            raise InputError(f"reading {text!r}: expected FIT/THETA, e.g. affine/current")
        return cls(*parts)

    @classmethod
    def all(cls, fits: Sequence[str] = FITS) -> tuple[Reading, ...]:
        """Every reading of ``fits`` × `THETAS`, in that order."""
        return tuple(cls(f, t) for f in fits for t in THETAS)

    def to_json(self) -> dict:
        return {"name": self.name, "fit": self.fit, "theta": self.theta}


DEFAULT_READING = Reading()  # affine/current: see the module's method notes for the evidence


# ------------------------------------------------------------------ per-scene arrays


@dataclass(frozen=True)
class SceneArrays:
    """What training and evaluation need from one scene at one m0 (all views 0-based).

    views: (n,) int64, the reachable views (the candidates), ascending; the blocks below are
        indexed by position in ``views``: [i, j] = (next views[i], current views[j]).
    terms: (4, n, n) the terms of P_total in the order of `WEIGHT_NAMES` [nocc, vis, dist, jt],
        exactly as `planner.core.objective.score` computes them for start views[j].
    parts: (3, n, n) the parts of P̃ (eq. 13) [Ω_{t+1}, e^{−d_{t+1,t}}, e^{−θ}], θ = θ_{t+1} (row i)
        or θ_t (column j) as ``theta_reading`` says (`Reading.theta`; `with_theta` switches).
    gram_terms (4, 4) = Σ_ij T_k T_l; cross (4, 3) = Σ_ij T_k S_a; gram_parts (3, 3) = Σ_ij S_a S_b;
    term_sums (4,) = Σ_ij T_k; part_sums (3,) = Σ_ij S_a (the affine fit's offset needs them).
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
    term_sums: np.ndarray
    part_sums: np.ndarray
    theta_reading: str

    def with_theta(self, theta: str) -> SceneArrays:
        """These arrays with eq. 13's θ read as ``theta`` ("next" or "current"); self if it is."""
        if theta == self.theta_reading:
            return self
        Reading(theta=theta)  # checks the name
        parts = score_parts(self.free, self.geodesic, self.theta, self.radius, self.views, theta)
        flat_t, flat_s = self.terms.reshape(4, -1), parts.reshape(3, -1)
        return replace(
            self,
            parts=parts,
            cross=flat_t @ flat_s.T,
            gram_parts=flat_s @ flat_s.T,
            part_sums=flat_s.sum(axis=1),
            theta_reading=theta,
        )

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
        return np.tensordot(weight_array(weights), self.terms, axes=1)

    def score_block(self, alphas) -> np.ndarray:
        """(n, n) P̃[i, j] on the reachable block (eq. 13)."""
        return np.tensordot(np.asarray(alphas, dtype=np.float64), self.parts, axes=1)


def weight_array(weights) -> np.ndarray:
    """(4,) float64 [nocc, vis, dist, jt] from a `Weights` or anything array-like."""
    return weights.as_array() if isinstance(weights, Weights) else np.asarray(weights, dtype=np.float64)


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
    from planner.base.validate import integer

    return integer(m0, "m0", 1)


def scene_arrays(
    frame: Frame, m0: int = 3, occluders: np.ndarray | None = None, theta: str = DEFAULT_READING.theta
) -> SceneArrays:
    """Precompute the per-scene arrays of training and evaluation (see `SceneArrays`); ``theta``
    is eq. 13's reading of θ (`Reading.theta`).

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
    parts = score_parts(free, np.asarray(frame.geodesic), np.asarray(dome.theta), float(dome.radius), views, theta)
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
        term_sums=flat_t.sum(axis=1),
        part_sums=flat_s.sum(axis=1),
        theta_reading=theta,
    )


def score_parts(
    free: np.ndarray, geodesic: np.ndarray, theta: np.ndarray, radius: float, views: np.ndarray, reading: str
) -> np.ndarray:
    """(3, n, n) the parts of eq. 13 on the reachable block [i = next, j = current]: Ω_{t+1} (the
    next view free), e^{−d_{t+1,t}} with d = r θ_{t+1,t} in metres, and e^{−θ}: θ_{t+1} of the
    next view (``reading`` "next") or θ_t of the current one ("current", as printed)."""
    n = len(views)
    angle = np.exp(-theta[views])
    return np.stack(
        [
            np.broadcast_to(free[views, None], (n, n)).astype(np.float64),
            np.exp(-radius * geodesic[np.ix_(views, views)]),
            np.broadcast_to(angle[:, None] if reading == "next" else angle[None, :], (n, n)),
        ]
    )


def as_arrays(
    scenes, m0: int = 3, progress: Progress | None = None, theta: str = DEFAULT_READING.theta
) -> list[SceneArrays]:
    """Frames or SceneArrays → SceneArrays with eq. 13's θ read as ``theta`` (frames are
    precomputed at ``m0``; arrays of the other θ are switched, their terms reused)."""
    scenes = list(scenes)
    out = []
    for k, item in enumerate(scenes):
        if isinstance(item, SceneArrays):
            if item.m0 != m0:
                raise InputError(f"scene {item.name}: arrays were built for m0 = {item.m0}, not {m0}")
            out.append(item.with_theta(theta))
        else:
            out.append(scene_arrays(item, m0, theta=theta))
        if progress:
            progress(f"scene {out[-1].name}", (k + 1) / len(scenes))
    names = [a.name for a in out]
    if len(set(names)) != len(names):
        raise InputError(f"scenes: duplicate scene names {sorted({n for n in names if names.count(n) > 1})}")
    return out


# ------------------------------------------------------------------ eq. 13


def prescribed_score(
    frame: Frame, alphas: tuple[float, float, float] = PAPER_ALPHAS, m0: int = 3, theta: str = DEFAULT_READING.theta
) -> np.ndarray:
    """(N, N) P̃[i, j] of eq. 13 for next view i and current view j (0-based):
    α_s Ω_{t+1} + α_d e^{−d_{t+1,t}} + α_θ e^{−θ}, d in metres, θ in rad: θ_{t+1} of view i
    (``theta`` "next") or θ_t of view j ("current", as printed).

    NaN where i or j is unreachable (no such pair enters the fit)."""
    alphas = check_alphas(alphas)
    arrays = scene_arrays(frame, m0, theta=Reading(theta=theta).theta)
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


def _offset_moments(fit: str, term_sum, target_sum, n_pairs, batch_shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(m (…, 4), t (…,), N (…,)): Σ T_k, Σ P̃ and the pair count of the quadratic, zeros unless
    ``fit`` is "affine" (then all three are required)."""
    if fit != "affine":
        return np.zeros((*batch_shape, 4)), np.zeros(batch_shape), np.zeros(batch_shape)
    if term_sum is None or target_sum is None or n_pairs is None:
        raise InputError("the affine fit needs the sums of the terms and of P̃ and the number of pairs")
    m = np.broadcast_to(np.asarray(term_sum, dtype=np.float64), (*batch_shape, 4))
    t = np.broadcast_to(np.asarray(target_sum, dtype=np.float64), batch_shape)
    n = np.broadcast_to(np.asarray(n_pairs, dtype=np.float64), batch_shape)
    return m, t, n


def solve_weights(
    Q: np.ndarray,
    c: np.ndarray,
    fit: str = "scale",
    term_sum: np.ndarray | None = None,
    target_sum: np.ndarray | None = None,
    n_pairs: np.ndarray | float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The weights of eq. 14 for the quadratic (Q, c), exactly, with the scale s and offset b of
    P_total (`Reading.fit`). Returns (w, s, b); batched: (B, 4, 4), (B, 4) → (B, 4), (B,), (B,).

    "none": eq. 14 as printed, min_{w ∈ Δ} Σ (P_total − P̃)² (s = 1, b = 0).
    "scale": min_{w ∈ Δ, s ≥ 0} Σ (s·P_total − P̃)²; with v = s·w this is NNLS in v
        (`solve_nonnegative_qp`), w = v / Σv, s = Σv (b = 0).
    "affine": min_{w ∈ Δ, s ≥ 0, b} Σ (s·P_total + b − P̃)²: the same QP extended with a free b.
        For any v, b* = (t − mᵀv) / N (m = Σ T_k, t = Σ P̃, N pairs: ``term_sum``, ``target_sum``,
        ``n_pairs``), and putting b* back leaves the NNLS of the centred quadratic
        Q − m mᵀ/N, c − m t/N: exact, as the scale fit.
    If v = 0 (P̃ uncorrelated with every term) w is eq. 14's as printed and s = 0."""
    if fit not in FITS:
        raise InputError(f"fit: expected one of {', '.join(FITS)}, got {fit!r}")
    Q = np.asarray(Q, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    m, t, n = _offset_moments(fit, term_sum, target_sum, n_pairs, c.shape[:-1])
    if fit == "none":
        w = solve_simplex_qp(Q, c)
        return w, np.ones(w.shape[:-1]), np.zeros(w.shape[:-1])
    if fit == "affine":
        inv_n = 1.0 / np.maximum(n, 1.0)
        Qv = Q - np.einsum("...k,...l->...kl", m, m) * inv_n[..., None, None]
        cv = c - m * (t * inv_n)[..., None]
        Qv = 0.5 * (Qv + np.swapaxes(Qv, -1, -2))
    else:
        Qv, cv = Q, c
    v = solve_nonnegative_qp(Qv, cv)
    s = v.sum(axis=-1)
    b = (t - np.einsum("...k,...k->...", m, v)) / np.maximum(n, 1.0) if fit == "affine" else np.zeros(s.shape)
    zero = s <= 0
    w = np.where(zero[..., None], 0.0, v / np.where(zero, 1.0, s)[..., None])
    if np.any(zero):
        w = np.where(zero[..., None], solve_simplex_qp(Q, c), w)
    return w, s, b


def best_scale_offset(
    Q: np.ndarray,
    c: np.ndarray,
    w: np.ndarray,
    fit: str = "scale",
    term_sum: np.ndarray | None = None,
    target_sum: float | None = None,
    n_pairs: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The best (s, b) of `Reading.fit` for fixed weights w (K, 4) or (4,): the residual profiled
    over the scale and offset, as the fit itself treats them. "none": (1, 0); "scale":
    s = max(0, cᵀw / wᵀQw); "affine": the 2 × 2 least squares in (s, b), s clamped at 0."""
    w = np.asarray(w, dtype=np.float64)
    q = np.einsum("...k,kl,...l->...", w, Q, w)
    g = w @ c
    if fit == "none":
        return np.ones(q.shape), np.zeros(q.shape)
    if fit == "scale":
        return np.maximum(g / np.maximum(q, 1e-300), 0.0), np.zeros(q.shape)
    m, t, n = _offset_moments(fit, term_sum, target_sum, n_pairs, ())
    a = w @ m
    det = q * n - a * a
    ok = det > 1e-12 * np.maximum(q * n, 1e-300)
    s = np.where(ok, (g * n - a * t) / np.where(ok, det, 1.0), 0.0)
    s = np.maximum(s, 0.0)
    b = (t - s * a) / max(float(n), 1.0)
    return s, b


def solve_simplex_slsqp(
    Q: np.ndarray,
    c: np.ndarray,
    seed: int | None = 0,
    start: np.ndarray | None = None,
    fit: str = "none",
    tolerance: float = 1e-16,
    max_iterations: int = 1000,
    term_sum: np.ndarray | None = None,
    target_sum: float | None = None,
    n_pairs: float | None = None,
) -> tuple[np.ndarray, float, float]:
    """The paper's way: start from uniform random weights normalised to sum 1 (``seed``), then a
    constrained solver (scipy SLSQP in place of Matlab's fmincon) with w ∈ [0, 1], Σw = 1.

    fit "none": over w alone (s = 1, b = 0); "scale": over (w, s), s ≥ 0; "affine": over
    (w, s, b), b free (``term_sum``, ``target_sum``, ``n_pairs`` as `solve_weights`). The scale
    and offset start at their best for the random w (`best_scale_offset`). The quadratic is
    scaled by its trace so ``tolerance`` is relative. Returns (w, s, b)."""
    from scipy.optimize import minimize

    if fit not in FITS:
        raise InputError(f"fit: expected one of {', '.join(FITS)}, got {fit!r}")
    Q = np.asarray(Q, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    d = len(c)
    m, t, n = (np.asarray(x, dtype=np.float64) for x in _offset_moments(fit, term_sum, target_sum, n_pairs, ()))
    if start is None:
        start = np.random.default_rng(seed).uniform(0.0, 1.0, size=d)
        start = start / start.sum()
    start = np.asarray(start, dtype=np.float64)
    k = 1.0 / max(float(np.trace(Q)), 1e-300)
    Qs, cs, ms, ts, ns = Q * k, c * k, m * k, float(t) * k, float(n) * k
    free_s, free_b = fit != "none", fit == "affine"

    def unpack(x):
        return x[:d], (x[d] if free_s else 1.0), (x[d + 1] if free_b else 0.0)

    def f(x):
        w, s, b = unpack(x)
        return float(s * s * (w @ Qs @ w) + 2.0 * s * b * (ms @ w) + ns * b * b - 2.0 * s * (cs @ w) - 2.0 * b * ts)

    def grad(x):
        w, s, b = unpack(x)
        out = [2.0 * s * s * (Qs @ w) + 2.0 * s * b * ms - 2.0 * s * cs]
        if free_s:
            out.append([2.0 * s * (w @ Qs @ w) + 2.0 * b * (ms @ w) - 2.0 * (cs @ w)])
        if free_b:
            out.append([2.0 * s * (ms @ w) + 2.0 * ns * b - 2.0 * ts])
        return np.concatenate(out)

    s0, b0 = best_scale_offset(Q, c, start, fit, m, float(t), float(n))
    x0 = np.concatenate([start, [float(s0)] if free_s else [], [float(b0)] if free_b else []])
    bounds = [(0.0, 1.0)] * d + ([(0.0, None)] if free_s else []) + ([(None, None)] if free_b else [])
    result = minimize(
        f,
        x0,
        jac=grad,
        method="SLSQP",
        bounds=bounds,
        constraints=[
            {
                "type": "eq",
                "fun": lambda x: float(x[:d].sum() - 1.0),
                "jac": lambda x: np.concatenate([np.ones(d), np.zeros(len(x) - d)]),
            }
        ],
        options={"ftol": tolerance, "maxiter": max_iterations},
    )
    w, s, b = unpack(result.x)
    w = np.clip(w, 0.0, None)
    return w / w.sum(), float(s), float(b)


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


def weight_distance(weights, other: Weights = PAPER_WEIGHTS) -> float:
    """L2 distance between two weight vectors (by default to the paper's w)."""
    return float(np.linalg.norm(weight_array(weights) - other.as_array()))


def paper_ordering(weights) -> bool:
    """Whether w has the paper's ordering: w_dist > w_vis > w_nocc and w_vis > w_jt
    (paper: [0.080, 0.238, 0.585, 0.096])."""
    nocc, vis, dist, jt = weight_array(weights)
    return bool(dist > vis > max(nocc, jt))


@dataclass(frozen=True)
class FitResult:
    """Weights minimising eq. 14 on the training scenes, under ``reading``.

    residual: eq. 14's sum of squares Σ (s·P_total + b − P̃)² at the weights; n_pairs: the
    (next, current) pairs summed; scale s and offset b as the reading fits them (1 and 0 for
    eq. 14 as printed)."""

    weights: Weights
    residual: float
    n_pairs: int
    alphas: tuple[float, float, float] = PAPER_ALPHAS
    method: str = "exact"
    scenes: tuple[str, ...] = ()
    reading: Reading = DEFAULT_READING
    scale: float = 1.0
    offset: float = 0.0

    @property
    def rms(self) -> float:
        return math.sqrt(self.residual / self.n_pairs) if self.n_pairs else float("nan")

    @property
    def distance_to_paper(self) -> float:
        return weight_distance(self.weights)

    def to_json(self) -> dict:
        return {
            "weights": self.weights.as_dict(),
            "residual": self.residual,
            "rms": self.rms,
            "n_pairs": self.n_pairs,
            "alphas": list(self.alphas),
            "method": self.method,
            "reading": self.reading.to_json(),
            "scale": self.scale,
            "offset": self.offset,
            "distance_to_paper": self.distance_to_paper,
            "paper_ordering": paper_ordering(self.weights),
            "scenes": list(self.scenes),
        }


@dataclass(frozen=True)
class Quadratic:
    """Eq. 14 over a set of scenes as a quadratic in u = [s·w, b], with c and β linear and
    quadratic in α: Σ (s·P_total + b − P̃)² = s² wᵀGw + 2sb mᵀw + N b² − 2s wᵀXα − 2b pᵀα + αᵀYα
    (G = gram_terms, X = cross, Y = gram_parts, m = term_sums, p = part_sums, N = n_pairs)."""

    gram_terms: np.ndarray  # (4, 4)
    cross: np.ndarray  # (4, 3)
    gram_parts: np.ndarray  # (3, 3)
    n_pairs: int
    term_sums: np.ndarray  # (4,)
    part_sums: np.ndarray  # (3,)

    @classmethod
    def of(cls, arrays: Iterable[SceneArrays]) -> Quadratic:
        arrays = list(arrays)
        return cls(
            sum((a.gram_terms for a in arrays), np.zeros((4, 4))),
            sum((a.cross for a in arrays), np.zeros((4, 3))),
            sum((a.gram_parts for a in arrays), np.zeros((3, 3))),
            sum(a.n_pairs for a in arrays),
            sum((a.term_sums for a in arrays), np.zeros(4)),
            sum((a.part_sums for a in arrays), np.zeros(3)),
        )

    def moments(self, alphas) -> dict:
        """The keyword arguments of `solve_weights` / `solve_simplex_slsqp` for the offset."""
        return {
            "term_sum": self.term_sums,
            "target_sum": float(self.part_sums @ np.asarray(alphas, dtype=np.float64)),
            "n_pairs": float(self.n_pairs),
        }

    def solve(self, alphas, fit: str = "scale") -> tuple[np.ndarray, float, float]:
        """(w, s, b) of eq. 14 under ``fit``, exactly (`solve_weights`)."""
        w, s, b = solve_weights(self.gram_terms, self.cross @ np.asarray(alphas), fit, **self.moments(alphas))
        return w, float(s), float(b)

    def residual(self, w: np.ndarray, alphas, scale: float = 1.0, offset: float = 0.0) -> float:
        """Σ (s·P_total + b − P̃)² from the Gram matrices (clamped at 0 against round-off)."""
        return float(max(self.residuals(np.asarray(w)[None], alphas, np.array([scale]), np.array([offset]))[0], 0.0))

    def residuals(self, W: np.ndarray, alphas, scales: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """(K,) the residual for K weight vectors (K, 4) with their scales and offsets (K,)."""
        alphas = np.asarray(alphas, dtype=np.float64)
        return (
            scales**2 * np.einsum("kn,nl,kl->k", W, self.gram_terms, W)
            + 2.0 * scales * offsets * (W @ self.term_sums)
            + self.n_pairs * offsets**2
            - 2.0 * scales * (W @ (self.cross @ alphas))
            - 2.0 * offsets * float(self.part_sums @ alphas)
            + alphas @ self.gram_parts @ alphas
        )


def residual(arrays: Iterable[SceneArrays], weights, alphas, scale: float = 1.0, offset: float = 0.0) -> float:
    """Eq. 14 summed directly over the pairs (no Gram shortcut): Σ_s Σ_ij (s·P_total + b − P̃)²."""
    return float(sum(np.sum((scale * a.p_total(weights) + offset - a.score_block(alphas)) ** 2) for a in arrays))


METHODS = ("exact", "slsqp")


def _check_reading(reading) -> Reading:
    if not isinstance(reading, Reading):
        raise InputError(f"reading: expected a planner.learning.weight_training.Reading, got {reading!r}")
    return reading


def fit_weights(
    frames: Sequence,
    alphas=PAPER_ALPHAS,
    m0: int = 3,
    method: str = "exact",
    progress: Progress | None = None,
    seed: int | None = 0,
    reading: Reading = DEFAULT_READING,
) -> FitResult:
    """w* of eq. 14 on ``frames`` (Frames or precomputed `SceneArrays`) under ``reading``.

    method "exact": face enumeration (`solve_weights`); "slsqp": the paper's random start and
    constrained solver (`solve_simplex_slsqp`, ``seed`` for the start). See `Reading` and the
    module's method notes for the readings of eqs. 13–14."""
    alphas = check_alphas(alphas)
    reading = _check_reading(reading)
    if method not in METHODS:
        raise InputError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    arrays = as_arrays(frames, check_m0(m0), progress, reading.theta)
    if not arrays:
        raise InputError("training needs at least one scene")
    quad = Quadratic.of(arrays)
    if method == "exact":
        w, s, b = quad.solve(alphas, reading.fit)
    else:
        w, s, b = solve_simplex_slsqp(
            quad.gram_terms, quad.cross @ np.asarray(alphas), seed=seed, fit=reading.fit, **quad.moments(alphas)
        )
    return FitResult(
        Weights.from_array(w),
        residual(arrays, w, alphas, s, b),
        quad.n_pairs,
        alphas,
        method,
        tuple(a.name for a in arrays),
        reading,
        s,
        b,
    )


@dataclass(frozen=True)
class FitCheck:
    """The exact fit against SLSQP from random starts, and how flat eq. 14 is around the optimum.

    slsqp_gaps: per seed, max |w_slsqp − w_exact|; slsqp_excess: per seed, the relative excess of
    SLSQP's residual over the exact one. flat_range: per weight, (min, max) over the random simplex
    samples whose residual (profiled over s and b) is within ``within`` (relative) of the optimum,
    the optimum included; flat_samples: how many of ``samples`` were."""

    exact: FitResult
    slsqp_gaps: tuple[float, ...]
    slsqp_excess: tuple[float, ...]
    samples: int
    within: float
    flat_samples: int
    flat_range: dict[str, tuple[float, float]]

    def to_json(self) -> dict:
        return {
            "reading": self.exact.reading.to_json(),
            "weights": self.exact.weights.as_dict(),
            "slsqp_seeds": len(self.slsqp_gaps),
            "slsqp_max_weight_gap": max(self.slsqp_gaps),
            "slsqp_max_residual_excess": max(self.slsqp_excess),
            "flatness": {
                "samples": self.samples,
                "within_relative": self.within,
                "samples_within": self.flat_samples,
                "range": {k: list(v) for k, v in self.flat_range.items()},
            },
        }


def check_fit(
    frames: Sequence,
    alphas=PAPER_ALPHAS,
    m0: int = 3,
    reading: Reading = DEFAULT_READING,
    seeds: Iterable[int] = range(5),
    samples: int = 100_000,
    within: float = 1e-3,
    sample_seed: int = 0,
) -> FitCheck:
    """`FitCheck`: the exact fit, SLSQP from each of ``seeds``' random starts, and the range of w
    over ``samples`` uniform simplex samples whose residual is within ``within`` of the best."""
    alphas = check_alphas(alphas)
    reading = _check_reading(reading)
    arrays = as_arrays(frames, check_m0(m0), theta=reading.theta)
    exact = fit_weights(arrays, alphas, m0, reading=reading)
    quad = Quadratic.of(arrays)
    c = quad.cross @ np.asarray(alphas)
    gaps, excess = [], []
    for seed in seeds:
        w, s, b = solve_simplex_slsqp(quad.gram_terms, c, seed=seed, fit=reading.fit, **quad.moments(alphas))
        gaps.append(float(np.abs(w - exact.weights.as_array()).max()))
        excess.append((quad.residual(w, alphas, s, b) - exact.residual) / max(exact.residual, 1e-300))
    W = np.random.default_rng(sample_seed).dirichlet(np.ones(4), size=samples)
    s, b = best_scale_offset(quad.gram_terms, c, W, reading.fit, **quad.moments(alphas))
    values = quad.residuals(W, alphas, s, b)
    near = W[values <= exact.residual * (1.0 + within)]
    near = np.concatenate([near, exact.weights.as_array()[None]])
    flat_range = {name: (float(near[:, k].min()), float(near[:, k].max())) for k, name in enumerate(WEIGHT_NAMES)}
    return FitCheck(exact, tuple(gaps), tuple(excess), samples, within, len(near) - 1, flat_range)


def same_decisions(arrays: Iterable[SceneArrays], weights, other: Weights = PAPER_WEIGHTS) -> tuple[int, int]:
    """(cases where ``weights`` and ``other`` choose the same next view, cases): over every
    (scene, reachable start), 328 on the datasets."""
    same = cases = 0
    a = weight_array(weights)
    for arr in arrays:
        nxt = decide(arr, np.stack([a, other.as_array()]))
        same += int((nxt[0] == nxt[1]).sum())
        cases += arr.n_reachable
    return same, cases


# ------------------------------------------------------------------ the fitted planner's behaviour


def decide(arrays: SceneArrays, weights: np.ndarray) -> np.ndarray:
    """The planner's next view for every reachable start, for one or many weight vectors.

    weights (4,) or (B, 4) → (n,) or (B, n) int64 next views (0-based, full indices) for starts
    ``arrays.views``; the tie-break is `planner.core.objective.argmax_view`'s (stay if the current view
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
        rows = _behaviour_batch(arr, nxt).reshape(A, P, 6)
        behaviour += rows * test_of[None, :, None]
        agreement += _agreement_batch(arr, nxt, labels).reshape(A, P, 2) * test_of[None, :, None]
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
    m0: int = 3,
    labels: Mapping[tuple[str, int], int] | None = None,
    train_size: int | None = None,
    progress: Progress | None = None,
    reading: Reading = DEFAULT_READING,
) -> CrossValidation:
    """Train on every C(n, n/2) split of the scenes and test on the rest (sec. 7.1: 70 splits).

    labels: optional {(scene, start 1-based): next 1-based} for the test agreement."""
    alphas = check_alphas(alphas)
    m0 = check_m0(m0)
    reading = _check_reading(reading)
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
    m0: int = 3,
    labels: Mapping[tuple[str, int], int] | None = None,
    train_size: int | None = None,
    progress: Progress | None = None,
    chunk: int = 8,
    reading: Reading = DEFAULT_READING,
) -> AlphaSweep:
    """Cross-validate every α of ``grid`` (default `alpha_grid()`: 64 combinations) and choose one
    by `SELECTION_RULE`. ``chunk`` α are solved per vectorised batch (progress after each)."""
    m0 = check_m0(m0)
    reading = _check_reading(reading)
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
                    _behaviour_from_row(full_core["behaviour"][a]),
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
        behaviour += _behaviour_batch(arr, nxt)
        agreement += _agreement_batch(arr, nxt, labels)
    return dict(W=W, s=s, b=b, residual=res, behaviour=behaviour, agreement=agreement)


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
    "DEFAULT_READING",
    "FITS",
    "THETAS",
    "FitCheck",
    "Reading",
    "best_scale_offset",
    "check_fit",
    "paper_ordering",
    "same_decisions",
    "score_parts",
    "weight_distance",
]
