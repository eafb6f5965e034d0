"""Wrench closure, wrench feasibility and tension distribution at one pose.

All tests are pure, branch-free functions of one structure matrix `W` (3, m), m >= 4, that
`jit` and `vmap`; infeasible problems are flagged, never returned as NaN.

The optimisation problems are solved by a small dense primal-dual interior point method
(Mehrotra predictor-corrector) with a fixed number of iterations (`qp_ipm`). Each problem
is posed so that it is always feasible and bounded (infeasibility of the original question
is read off the optimum), so the method converges on every input.

Closure margin (documented measure). With `null(W)` the null space of `W`,

    margin(W) = max { min_i T_i : W T = 0, max_i T_i <= 1 }
              = max over nonzero T in null(W) of (min_i T_i) / (max_i T_i), clipped at 0,

a number in [0, 1]: 0 when no strictly positive internal tension exists, 1 when equal
tensions are internal (W 1 = 0). It is the best ratio of the smallest to the largest tension
of an internal (self-balanced) tension distribution, so it measures how far the cables are
from going slack. `W` must also have full row rank 3 (checked by its singular values); where
it does not, the margin is reported as 0. For m = 4 and rank 3 the null space is a line
spanned by the cofactor vector and the margin is computed in closed form.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "ClosureResult",
    "FeasibleResult",
    "qp_ipm",
    "wrench_closure",
    "closure_margin",
    "rank_measure",
    "wrench_feasible",
    "tension_distribution",
    "check_tension_bounds",
]

DEFAULT_IPM_ITERS = 30


def _eps(dtype) -> float:
    return 1e-12 if jnp.dtype(dtype) == jnp.float64 else 1e-6


def _max_step(v: jax.Array, dv: jax.Array) -> jax.Array:
    """Largest alpha in [0, 1] with v + alpha dv >= 0 (v > 0)."""
    neg = dv < 0
    ratio = jnp.where(neg, -v / jnp.where(neg, dv, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio, initial=jnp.inf))


def qp_ipm(Pm, q, A, b, G, h, iters: int = DEFAULT_IPM_ITERS):
    """Dense primal-dual interior point method for a small convex QP, fixed iterations.

    Solves `min 1/2 x^T Pm x + q^T x  s.t.  A x = b,  G x <= h` with Mehrotra's
    predictor-corrector from the infeasible start x = 0, s = z = 1. The Newton system is
    regularised (quasi-definite) so that redundant equality rows (a rank-deficient `A`) and
    a zero `Pm` (an LP) are fine. Branch-free: `jit`/`vmap` it; fixed cost.

    Args:
        Pm: (n, n) positive semi-definite matrix.
        q: (n,) linear cost.
        A: (p, n) equality matrix (p may be 0).
        b: (p,) equality right-hand side.
        G: (k, n) inequality matrix, k >= 1.
        h: (k,) inequality right-hand side.
        iters: static number of iterations.

    Returns:
        `(x, y, z, residual)`: primal (n,), equality multipliers (p,), inequality multipliers
        (k,) and the final max-norm of the primal and dual residuals and of the
        complementarity gap (a scalar; small when converged).
    """
    dt = q.dtype
    n, p, k = q.shape[0], A.shape[0], G.shape[0]
    reg = _eps(dt)
    conv_tol = 1e-13 if dt == jnp.float64 else 1e-6
    tiny = jnp.asarray(1e-200 if dt == jnp.float64 else 1e-30, dt)

    def residuals(x, s, z, y):
        rd = Pm @ x + q + A.T @ y + G.T @ z
        re = A @ x - b
        ri = G @ x + s - h
        return rd, re, ri

    def body(_, carry):
        x, s, z, y = carry
        rd, re, ri = residuals(x, s, z, y)
        mu = jnp.dot(s, z) / k
        d = z / s
        H = Pm + G.T @ (d[:, None] * G) + reg * jnp.eye(n, dtype=dt)
        K = jnp.block([[H, A.T], [A, -reg * jnp.eye(p, dtype=dt)]])

        def newton(rc):
            rhs = jnp.concatenate([-rd + G.T @ ((rc - z * ri) / s), -re])
            sol = jnp.linalg.solve(K, rhs)
            dx, dy = sol[:n], sol[n:]
            ds = -ri - G @ dx
            dz = (-rc - z * ds) / s
            return dx, ds, dz, dy

        dx, ds, dz, dy = newton(s * z)
        a_aff = jnp.minimum(_max_step(s, ds), _max_step(z, dz))
        mu_aff = jnp.dot(s + a_aff * ds, z + a_aff * dz) / k
        sigma = jnp.clip((mu_aff / jnp.maximum(mu, tiny)) ** 3, 0.0, 1.0)
        dx, ds, dz, dy = newton(s * z + ds * dz - sigma * mu)
        alpha = 0.99 * jnp.minimum(_max_step(s, ds), _max_step(z, dz))
        # Freeze once converged (the scaling z / s degenerates past that point) or when the
        # Newton step is not finite: fixed iterations, no branches.
        res = jnp.max(jnp.abs(jnp.concatenate([rd, re, ri, s * z])))
        finite = jnp.all(jnp.isfinite(jnp.concatenate([dx, ds, dz, dy])))
        alpha = jnp.where(finite & (res > conv_tol), alpha, 0.0)
        dx, ds, dz, dy = (jnp.where(finite, v, 0.0) for v in (dx, ds, dz, dy))
        x = x + alpha * dx
        s = jnp.maximum(s + alpha * ds, tiny)
        z = jnp.maximum(z + alpha * dz, tiny)
        y = y + alpha * dy
        return x, s, z, y

    x0 = jnp.zeros(n, dt)
    init = (x0, jnp.ones(k, dt), jnp.ones(k, dt), jnp.zeros(p, dt))
    x, s, z, y = jax.lax.fori_loop(0, iters, body, init)
    rd, re, ri = residuals(x, s, z, y)
    res = jnp.max(jnp.abs(jnp.concatenate([rd, re, ri, (s * z)])))
    bad = ~jnp.all(jnp.isfinite(x))
    x = jnp.where(bad, 0.0, x)
    res = jnp.where(bad, jnp.inf, res)
    return x, y, z, res


class ClosureResult(NamedTuple):
    """Wrench closure of one pose.

    Attributes:
        closure: bool, W has full row rank and a strictly positive T with W T = 0 exists
            (rank_ok and margin > margin_tol).
        margin: closure margin in [0, 1] (module docstring); 0 where rank-deficient.
        tension: (m,) the maximising internal tension distribution, max_i T_i = 1
            (0 where the margin is 0).
        rank_ok: bool, `rank_measure > rank_tol`.
        rank_measure: scale-free full-rank measure sqrt(det(W W^T)) / |W|_F^3 =
            s1 s2 s3 / (s1^2 + s2^2 + s3^2)^(3/2) for the singular values s_k of W, in
            [0, 3^(-3/2)] (0 iff rank < 3).
    """

    closure: jax.Array
    margin: jax.Array
    tension: jax.Array
    rank_ok: jax.Array
    rank_measure: jax.Array


def _check_W(W) -> None:
    shape = np.shape(W)
    if len(shape) != 2 or shape[0] != 3 or shape[1] < 4:
        raise ValueError(
            f"W: expected one structure matrix of shape (3, m) with m >= 4 cables, got {shape}"
            " (vmap over batches)"
        )


def _det3(a, b, c):
    """det [a b c] of three 3-vectors (columns or rows)."""
    return jnp.dot(a, jnp.cross(b, c))


def _positive_ratio(v: jax.Array):
    """Best min/max ratio over the line spanned by v: (margin, T with max T = 1)."""
    sgn = jnp.where(jnp.sum(v) >= 0, 1.0, -1.0)
    v = sgn * v
    vmax = jnp.max(v)
    ok = vmax > 0
    T = jnp.where(ok, v / jnp.where(ok, vmax, 1.0), 0.0)
    margin = jnp.maximum(jnp.min(T), 0.0)
    return margin, jnp.where(margin > 0, T, 0.0)


def _margin_m4(W: jax.Array):
    """Closed-form margin for m = 4: the null vector is the cofactor vector of W (3, 4)."""
    c = [W[:, j] for j in range(4)]
    v = jnp.stack(
        [
            _det3(c[1], c[2], c[3]),
            -_det3(c[0], c[2], c[3]),
            _det3(c[0], c[1], c[3]),
            -_det3(c[0], c[1], c[2]),
        ]
    )
    return _positive_ratio(v)


def _orthonormal_rows(W: jax.Array) -> jax.Array:
    """Gram-Schmidt (twice) on the 3 rows of W; rows that vanish are left ~0."""
    tiny = 1e-150 if W.dtype == jnp.float64 else 1e-20
    rows = []
    for k in range(3):
        r = W[k]
        for _ in range(2):
            for q in rows:
                r = r - jnp.dot(q, r) * q
        nr = jnp.linalg.norm(r)
        rows.append(jnp.where(nr > tiny, r / jnp.where(nr > tiny, nr, 1.0), 0.0))
    return jnp.stack(rows)


def _margin_lp(W: jax.Array, iters: int):
    """Margin LP over x = (T, s): max s s.t. W T = 0, s <= T_i <= 1, s >= -1."""
    Q = _orthonormal_rows(W)
    m = W.shape[1]
    dt = W.dtype
    n = m + 1
    eye = jnp.eye(m, dtype=dt)
    ones = jnp.ones((m, 1), dt)
    zeros = jnp.zeros((m, 1), dt)
    G = jnp.concatenate(
        [
            jnp.concatenate([-eye, ones], axis=1),  # s - T_i <= 0
            jnp.concatenate([eye, zeros], axis=1),  # T_i <= 1
            jnp.concatenate([jnp.zeros((1, m), dt), -jnp.ones((1, 1), dt)], axis=1),  # -s <= 1
        ],
        axis=0,
    )
    h = jnp.concatenate([jnp.zeros(m, dt), jnp.ones(m, dt), jnp.ones(1, dt)])
    A = jnp.concatenate([Q, jnp.zeros((3, 1), dt)], axis=1)
    q = jnp.zeros(n, dt).at[m].set(-1.0)
    x, _, _, _ = qp_ipm(jnp.zeros((n, n), dt), q, A, jnp.zeros(3, dt), G, h, iters)
    T = x[:m]
    # Project onto null(W) exactly and renormalise, so the reported T is internal.
    T = T - Q.T @ (Q @ T)
    tmax = jnp.max(T)
    ok = tmax > 0
    T = jnp.where(ok, T / jnp.where(ok, tmax, 1.0), 0.0)
    margin = jnp.maximum(jnp.min(T), 0.0)
    return margin, jnp.where(margin > 0, T, 0.0)


def rank_measure(W: jax.Array) -> jax.Array:
    """Scale-free full-rank measure of W (3, m): sqrt(det(W W^T)) / |W|_F^3, in [0, 0.193]."""
    M = W @ W.T
    det = jnp.maximum(_det3(M[0], M[1], M[2]), 0.0)
    fro2 = jnp.sum(W * W)
    ok = fro2 > 0
    return jnp.where(ok, jnp.sqrt(det) / jnp.where(ok, fro2, 1.0) ** 1.5, 0.0)


def wrench_closure(
    W: jax.Array,
    *,
    margin_tol: float = 1e-9,
    rank_tol: float = 1e-6,
    iters: int = DEFAULT_IPM_ITERS,
) -> ClosureResult:
    """Wrench-closure test of one pose, with its margin (module docstring).

    Args:
        W: (3, m) structure matrix, m >= 4 (torque per unit tension, e.g. cm).
        margin_tol: closure requires margin > margin_tol.
        rank_tol: full rank requires `rank_measure(W) > rank_tol`.
        iters: interior point iterations (m > 4 only; m = 4 is closed form).

    Returns:
        A `ClosureResult`.
    """
    _check_W(W)
    W = jnp.asarray(W)
    m = W.shape[1]
    rm = rank_measure(W)
    rank_ok = rm > rank_tol
    scale = jnp.sqrt(jnp.sum(W * W))
    Wn = W / jnp.where(scale > 0, scale, 1.0)
    if m == 4:
        margin, T = _margin_m4(Wn)
    else:
        margin, T = _margin_lp(Wn, iters)
    margin = jnp.where(rank_ok, margin, 0.0)
    T = jnp.where(rank_ok, T, 0.0)
    return ClosureResult(rank_ok & (margin > margin_tol), margin, T, rank_ok, rm)


def closure_margin(W: jax.Array, **kwargs) -> jax.Array:
    """The closure margin of `wrench_closure` alone: () in [0, 1]."""
    return wrench_closure(W, **kwargs).margin


def check_tension_bounds(t_min, t_max, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Validates tension bounds (before tracing) and broadcasts them to (m,).

    Raises:
        ValueError: naming `t_min` / `t_max` when not finite, of the wrong shape, negative
            (cables only pull) or when t_min > t_max.
    """
    out = []
    for name, val in (("t_min", t_min), ("t_max", t_max)):
        if isinstance(val, jax.core.Tracer):
            raise ValueError(f"{name}: tension bounds must be concrete (not traced) values")
        try:
            arr = np.asarray(val, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}: expected numbers, got {val!r}") from exc
        if arr.shape not in ((), (m,)):
            raise ValueError(f"{name}: expected a scalar or shape ({m},), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: must be finite, got {arr.tolist()}")
        if np.any(arr < 0):
            raise ValueError(f"{name}: cables only pull; bounds must be >= 0, got {arr.tolist()}")
        out.append(np.broadcast_to(arr, (m,)).copy())
    lo, hi = out
    if np.any(lo > hi):
        i = int(np.nonzero(lo > hi)[0][0])
        raise ValueError(f"cable {i + 1}: t_min = {lo[i]:g} > t_max = {hi[i]:g}: empty tension box")
    if np.all(hi == 0):
        raise ValueError("t_max: all upper bounds are 0; no cable can pull")
    return lo, hi


class FeasibleResult(NamedTuple):
    """Wrench feasibility and the min-norm tension distribution of one pose.

    Attributes:
        feasible: bool, some T in [t_min, t_max] satisfies W T + w_ext = 0 (to `tol`).
        tension: (m,) min-norm tensions within the bounds balancing w_ext where feasible;
            where infeasible, the bounded tensions whose torque is nearest to -w_ext
            (max-norm), never NaN.
        residual: max_j |(W T + w_ext)_j| of the returned tensions (torque unit).
        violation: the smallest achievable max-norm residual over the box (phase 1 optimum;
            0 where feasible up to round-off).
    """

    feasible: jax.Array
    tension: jax.Array
    residual: jax.Array
    violation: jax.Array


def _feasible_impl(W, w_ext, t_min, t_max, tol, iters, want_qp: bool) -> FeasibleResult:
    W = jnp.asarray(W)
    dt = W.dtype
    m = W.shape[1]
    lo = jnp.broadcast_to(jnp.asarray(t_min, dt), (m,))
    hi = jnp.broadcast_to(jnp.asarray(t_max, dt), (m,))
    f = -jnp.asarray(w_ext, dt)
    ts = jnp.max(hi)  # tension scale
    c = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(W)) * ts, jnp.max(jnp.abs(f))), _eps(dt))
    Ws = W * (ts / c)
    fs = f / c
    los, his = lo / ts, hi / ts
    eye = jnp.eye(m, dtype=dt)
    # Phase 1: min t s.t. |Ws x - fs| <= t (componentwise), los <= x <= his, t >= 0.
    n1 = m + 1
    one3 = jnp.ones((3, 1), dt)
    G1 = jnp.concatenate(
        [
            jnp.concatenate([Ws, -one3], axis=1),
            jnp.concatenate([-Ws, -one3], axis=1),
            jnp.concatenate([eye, jnp.zeros((m, 1), dt)], axis=1),
            jnp.concatenate([-eye, jnp.zeros((m, 1), dt)], axis=1),
            jnp.concatenate([jnp.zeros((1, m), dt), -jnp.ones((1, 1), dt)], axis=1),
        ],
        axis=0,
    )
    h1 = jnp.concatenate([fs, -fs, his, -los, jnp.zeros(1, dt)])
    q1 = jnp.zeros(n1, dt).at[m].set(1.0)
    x1, _, _, _ = qp_ipm(
        jnp.zeros((n1, n1), dt), q1, jnp.zeros((0, n1), dt), jnp.zeros(0, dt), G1, h1, iters
    )
    T1 = jnp.clip(x1[:m], los, his)
    viol = jnp.max(jnp.abs(Ws @ T1 - fs))
    feasible = viol <= tol
    if want_qp:
        # Phase 2: min 1/2 |x|^2 s.t. Ws x = f', box; f' = fs where feasible, else the
        # nearest achievable torque (so the problem is always feasible).
        f2 = jnp.where(feasible, fs, Ws @ T1)
        G2 = jnp.concatenate([eye, -eye], axis=0)
        h2 = jnp.concatenate([his, -los])
        x2, _, _, _ = qp_ipm(eye, jnp.zeros(m, dt), Ws, f2, G2, h2, iters)
        T2 = jnp.clip(x2, los, his)
        ok2 = jnp.max(jnp.abs(Ws @ T2 - f2)) <= tol
        T = jnp.where(feasible & ok2, T2, T1)
    else:
        T = T1
    T = T * ts
    residual = jnp.max(jnp.abs(W @ T - f))
    return FeasibleResult(feasible, T, residual, viol * c)


def wrench_feasible(
    W: jax.Array,
    w_ext: jax.Array,
    t_min,
    t_max,
    *,
    tol: float = 1e-7,
    iters: int = DEFAULT_IPM_ITERS,
) -> FeasibleResult:
    """Wrench-feasibility test of one pose: T in [t_min, t_max] with W T + w_ext = 0.

    Solves the always-feasible LP `min t s.t. |W T + w_ext| <= t, t_min <= T <= t_max`
    (scaled by the tension scale max(t_max) and the torque scale
    c = max(|W|_max max(t_max), |w_ext|_max)); feasible iff the optimum t <= tol (relative
    to c). Returns the phase-1 tensions (use `tension_distribution` for min-norm ones).

    Args:
        W: (3, m) structure matrix, m >= 4.
        w_ext: (3,) external torque about the joint (e.g. `external_torque`).
        t_min, t_max: scalar or (m,) tension bounds, 0 <= t_min <= t_max (concrete).
        tol: relative feasibility tolerance.
        iters: interior point iterations.

    Returns:
        A `FeasibleResult`.
    """
    _check_W(W)
    m = np.shape(W)[1]
    lo, hi = check_tension_bounds(t_min, t_max, m)
    return _feasible_impl(W, w_ext, lo, hi, tol, iters, want_qp=False)


def tension_distribution(
    W: jax.Array,
    w_ext: jax.Array,
    t_min,
    t_max,
    *,
    tol: float = 1e-7,
    iters: int = DEFAULT_IPM_ITERS,
) -> FeasibleResult:
    """Min-norm tension distribution of one pose: argmin |T|^2, W T + w_ext = 0, bounds.

    Phase 1 as in `wrench_feasible`, then the QP `min |T|^2 s.t. W T = -w_ext, box` by the
    interior point method. Where infeasible, `feasible` is False and `tension` holds the
    bounded tensions nearest to balance (never NaN).

    Args:
        W: (3, m) structure matrix, m >= 4.
        w_ext: (3,) external torque.
        t_min, t_max: scalar or (m,) bounds (concrete), 0 <= t_min <= t_max.
        tol: relative tolerance of the balance.
        iters: interior point iterations per phase.

    Returns:
        A `FeasibleResult` (tensions in the unit of the bounds).
    """
    _check_W(W)
    m = np.shape(W)[1]
    lo, hi = check_tension_bounds(t_min, t_max, m)
    return _feasible_impl(W, w_ext, lo, hi, tol, iters, want_qp=True)
