"""Solvers of eq. 14's least squares over the weight simplex: exact enumeration of the KKT faces,
the non-negative variant, the best scale and offset, SLSQP as a cross-check."""

from __future__ import annotations

import numpy as np

from planner.base.errors import InputError

FITS = ("scale", "affine", "none")  # how P_total is compared with P̃ in eq. 14


def face_masks(d: int) -> np.ndarray:
    """(2^d − 1, d) bool: every non-empty support set of the d-simplex (its faces)."""
    return np.array([[bool(mask >> k & 1) for k in range(d)] for mask in range(1, 2**d)])


FACES4 = face_masks(4)  # the 15 faces of the 4-weight simplex, built once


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
    faces = FACES4 if d == 4 else face_masks(d)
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
    faces = FACES4 if d == 4 else face_masks(d)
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


__all__ = [
    "FITS",
    "best_scale_offset",
    "kkt_violation",
    "solve_nonnegative_qp",
    "solve_simplex_qp",
    "solve_simplex_slsqp",
    "solve_weights",
]
