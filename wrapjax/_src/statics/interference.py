"""Interference between the cables of a link robot (issue 11 item 2).

Each cable's centre line is its model path: a helix on the link's surface from the attachment
point A_i to the leave point B_i, then the straight segment B_i -> P_i (a free cable: the
point A_i and the segment A_i -> P_i). Two cables of diameters d_i, d_j interfere where their
centre lines come closer than (d_i + d_j) / 2 (one diameter for equal cables). Three kinds of
contact are measured, each as a minimum distance:

(a) straight - straight: the 3D distance between the two straight segments, in closed form
    (the interior critical point from cross products, which stays accurate for nearly
    parallel segments, and the four endpoint-to-segment distances; parallel segments are
    exact, their minimum is at an endpoint).
(b) helix - helix, **measured along the surface** (the geodesic distance on the cylinder).
    Unrolled into the plane (s = a theta, z) of the link's cylindrical coordinates, a helix
    is a straight segment and the surface is the plane modulo the period 2 pi a along s.
    The distance between the two segments over all periodic images is the distance from the
    lattice of points q + k (2 pi a, 0) to the parallelogram M = {alpha e_1 - beta e_2}
    (q the difference of the start points, e_1, e_2 the segments); that distance is a convex
    function of the lattice point's position along the line, so its minimum over the
    integers k is at one of the two neighbours of the continuous minimiser, which is closed
    form. Two segment-segment distances per pair, exact for any number of turns.
    The geodesic distance g is >= the 3D chord c between the same points, and c >= g (1 -
    g^2 / (24 a^2)); at g = one diameter d that is a relative difference of d^2 / (24 a^2).
    Self-overlap of one helix: the geodesic distance between the helix and itself one period
    further, dist((2 pi a, 0), [-e, e]); for w > 2 pi that is the distance between successive
    turns measured perpendicular to them, 2 pi a |b| / sqrt(a^2 + b^2) (the axial pitch per
    turn 2 pi |b| times the cosine of the helix angle); below one turn it is the distance
    from the leave point to the start of the helix one period away.
(c) straight segment of cable j - helix of cable i, in 3D: the helix is sampled at
    `cross_samples` (default 64) equally spaced wrap angles in [0, w_i], the best sample's
    two neighbouring intervals are refined by golden-section search (60 iterations), and the
    smaller value is kept. The reported distance is that of actual points, so it is never
    below the true minimum, and it exceeds it by at most sqrt(a^2 + b_i^2) w_i / (2 (K - 1))
    (the helix's speed times half the sample spacing: the distance is 1-Lipschitz); that
    bound is returned as `cross_tol`. Where the true minimum lies in the refined bracket the
    error is that of the search (about 3e-13 of the bracket).

The pair's distance is the smallest of (a), (b) and (c) (both orders in (c)); near the
surface (c) measures 3D chords where (b) measures geodesics, so the pair's clearance is the
more conservative of the two there.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.numerics import (
    INTERFERENCE_GOLDEN_ITERS,
    INTERFERENCE_PARALLEL_SIN2,
    TWO_PI,
    safe_norm_components,
)
from wrapjax._src.robot import Robot
from wrapjax._src.rollout import RolloutOutput, pose_kinematics
from wrapjax._src.state import WrapState

__all__ = [
    "CableInterference",
    "cable_interference",
    "interference_from_kinematics",
    "cables_clear_mask",
    "DEFAULT_CROSS_SAMPLES",
]

DEFAULT_CROSS_SAMPLES = 64
_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0  # 1 / golden ratio


class CableInterference(NamedTuple):
    """Interference of every pair of cables at one pose (or a batch: leading axes (...)).

    Distances are between the cables' centre lines, in the robot's length unit; a clearance is
    the distance minus the pair's threshold (d_i + d_j) / 2 (one diameter for equal cables),
    negative where they overlap. Matrices are symmetric; the diagonal of every clearance
    matrix is +inf and that of `pairs` False (a cable with itself is `self_*`).

    Attributes:
        pairs: (..., m, m) bool, cables i and j interfere: `clearance < 0`.
        clearance: (..., m, m) smallest of the three clearances below.
        self_overlap: (..., m) bool, a wrapped cable's helix overlaps itself:
            `self_clearance < 0`.
        self_clearance: (..., m) geodesic distance between the helix and itself one turn
            further, minus d_i; +inf for a free cable.
        clearance_straight: (..., m, m) (a) straight segment - straight segment, 3D.
        clearance_surface: (..., m, m) (b) helix - helix, distance along the surface.
        clearance_cross: (..., m, m) (c) straight segment of one - helix of the other (either
            way round), 3D, from a refined sampling of the helix.
        cross_tol: (..., m, m) bound on the sampling error of (c): the true clearance_cross
            (and so the true clearance) lies in [value - cross_tol, value].
        clear: (...,) bool, no pair interferes and no helix overlaps itself.
    """

    pairs: jax.Array
    clearance: jax.Array
    self_overlap: jax.Array
    self_clearance: jax.Array
    clearance_straight: jax.Array
    clearance_surface: jax.Array
    clearance_cross: jax.Array
    cross_tol: jax.Array
    clear: jax.Array


# ---------------------------------------------------------------------------------------------
# Closed-form distances between points and segments (any leading shape, last axis 3).


def _norm(v: jax.Array) -> jax.Array:
    return safe_norm_components(v[..., 0], v[..., 1], v[..., 2])


def _dot(u: jax.Array, v: jax.Array) -> jax.Array:
    return jnp.sum(u * v, axis=-1)


def _point_segment_distance(p: jax.Array, a: jax.Array, d: jax.Array) -> jax.Array:
    """Distance from points p to segments a + [0, 1] d (a zero d: the point a)."""
    dd = _dot(d, d)
    ok = dd > 0
    t = jnp.where(ok, _dot(p - a, d) / jnp.where(ok, dd, 1.0), 0.0)
    t = jnp.clip(t, 0.0, 1.0)
    return _norm(p - a - t[..., None] * d)


def _segment_distance(p0: jax.Array, d1: jax.Array, q0: jax.Array, d2: jax.Array) -> jax.Array:
    """Distance between segments p0 + [0, 1] d1 and q0 + [0, 1] d2, robust when parallel.

    The minimum of |p0 + s d1 - q0 - t d2| over the unit square is either at the interior
    critical point (the closest points of the two lines, from cross products: no
    cancellation at small angles) or on an edge of the square (an endpoint of one segment
    against the other segment). Parallel (and degenerate) segments have no interior point;
    their minimum is on an edge, so the four endpoint distances give it exactly.
    """
    ends = jnp.minimum(
        jnp.minimum(_point_segment_distance(p0, q0, d2), _point_segment_distance(p0 + d1, q0, d2)),
        jnp.minimum(_point_segment_distance(q0, p0, d1), _point_segment_distance(q0 + d2, p0, d1)),
    )
    n = jnp.cross(d1, d2)
    nn = _dot(n, n)
    ok = nn > INTERFERENCE_PARALLEL_SIN2 * _dot(d1, d1) * _dot(d2, d2)
    nn_s = jnp.where(ok, nn, 1.0)
    r = q0 - p0
    s = _dot(jnp.cross(r, d2), n) / nn_s
    t = _dot(jnp.cross(r, d1), n) / nn_s
    inside = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    s = jnp.where(inside, s, 0.0)
    t = jnp.where(inside, t, 0.0)
    interior = _norm(p0 + s[..., None] * d1 - q0 - t[..., None] * d2)
    return jnp.where(inside, jnp.minimum(interior, ends), ends)


def _plane(s: jax.Array, z: jax.Array) -> jax.Array:
    """(s, z) unrolled-plane coordinates as 3-vectors (s, z, 0)."""
    return jnp.stack([s, z, jnp.zeros_like(s)], axis=-1)


def _surface_distance(p1, e1, p2, e2, period):
    """Geodesic distance between helices given as unrolled segments on a periodic strip.

    Args:
        p1, p2: (..., 2) start points (s, z) of the two segments.
        e1, e2: (..., 2) their extents (end minus start).
        period: () the period 2 pi a of s.

    Returns:
        (...,) min over integers k of the plane distance between p1 + [0,1] e1 and
        p2 + k (period, 0) + [0,1] e2.
    """
    p1, e1, p2, e2 = jnp.broadcast_arrays(p1, e1, p2, e2)
    q = p2 - p1
    E1z, E2z = e1[..., 1], -e2[..., 1]
    zlo = jnp.minimum(0.0, E1z) + jnp.minimum(0.0, E2z)
    zhi = jnp.maximum(0.0, E1z) + jnp.maximum(0.0, E2z)
    zt = jnp.clip(q[..., 1], zlo, zhi)
    rng = zhi - zlo
    lam = jnp.where(rng > 0, (zt - zlo) / jnp.where(rng > 0, rng, 1.0), 0.5)
    alpha = jnp.where(E1z >= 0, lam, 1.0 - lam)
    beta = jnp.where(E2z >= 0, lam, 1.0 - lam)
    # A point of M = {alpha e1 - beta e2} at the height nearest q_z: the continuous minimiser.
    s_star = alpha * e1[..., 0] - beta * e2[..., 0]
    k0 = jnp.floor((s_star - q[..., 0]) / period)
    a1 = _plane(p1[..., 0], p1[..., 1])
    d1 = _plane(e1[..., 0], e1[..., 1])
    d2 = _plane(e2[..., 0], e2[..., 1])
    out = []
    for k in (k0, k0 + 1.0):
        a2 = _plane(p2[..., 0] + k * period, p2[..., 1])
        out.append(_segment_distance(a1, d1, a2, d2))
    return jnp.minimum(out[0], out[1])


def _self_distance(e, period):
    """Geodesic distance between a helix (unrolled extent e (..., 2)) and itself one turn on."""
    zero = jnp.zeros_like(e[..., 0])
    p = _plane(period + zero, zero)
    return _point_segment_distance(
        p, -_plane(e[..., 0], e[..., 1]), 2.0 * _plane(e[..., 0], e[..., 1])
    )


# ---------------------------------------------------------------------------------------------
# One pose.


def _helix_world(r, a, rA, h, lam, b, R):
    """Points (..., 3) of helices at wrap angles r (...): link (a cos, a sin, h + b r), to world."""
    ang = rA + lam * r
    v = jnp.stack([a * jnp.cos(ang), a * jnp.sin(ang), h + b * r], axis=-1)
    return jnp.einsum("jk,...k->...j", R, v)


def _cross_distance(a, rA, h, lam, w, b, R, B, P, samples: int):
    """(c) at one pose: D[i, j] = 3D distance from cable j's straight segment to cable i's helix.

    Returns (D, tol), both (m, m); tol is the sampling bound of D (see the module docstring).
    """
    m = rA.shape[0]
    K = samples
    frac = jnp.linspace(0.0, 1.0, K, dtype=w.dtype)
    seg0 = B[None, :, :]  # (1, m_j, 3)
    segd = (P - B)[None, :, :]
    hp = (rA[:, None], h[:, None], lam[:, None], b[:, None])  # helix i along axis 0

    def f(r):  # r (m_i, m_j) -> distances (m_i, m_j)
        pts = _helix_world(r, a, *hp[:2], hp[2], hp[3], R)
        return _point_segment_distance(pts, seg0, segd)

    # The search only needs values: it runs on gradient-free copies (so reverse mode does not
    # go through the loop); the gradient is that of the final evaluation at the point found.
    ng = jax.lax.stop_gradient
    hp_ng = tuple(ng(x) for x in hp)
    a_ng, R_ng, seg0_ng, segd_ng = ng(a), ng(R), ng(seg0), ng(segd)

    def f_ng(r):
        pts = _helix_world(r, a_ng, *hp_ng[:2], hp_ng[2], hp_ng[3], R_ng)
        return _point_segment_distance(pts, seg0_ng, segd_ng)

    r_s = w[:, None, None] * frac  # (m_i, 1, K)
    pts = _helix_world(
        r_s, a, rA[:, None, None], h[:, None, None], lam[:, None, None], b[:, None, None], R
    )  # (m_i, 1, K, 3)
    d_s = _point_segment_distance(pts, B[None, :, None, :], (P - B)[None, :, None, :])
    kbest = jnp.argmin(d_s, axis=-1)  # (m_i, m_j)
    d_best = jnp.min(d_s, axis=-1)
    step = w[:, None] / (K - 1)
    kf = kbest.astype(w.dtype)
    lo = jnp.clip((kf - 1.0) * step, 0.0, w[:, None]) + jnp.zeros((m, m), w.dtype)
    hi = jnp.clip((kf + 1.0) * step, 0.0, w[:, None]) + jnp.zeros((m, m), w.dtype)
    lo, hi = ng(lo), ng(hi)

    # Golden-section search, one new evaluation per iteration: (lo, hi) brackets, c < d the
    # interior points with their values.
    c0 = hi - _INV_PHI * (hi - lo)
    d0 = lo + _INV_PHI * (hi - lo)

    def body(_, st):
        lo, hi, c, d, fc, fd = st
        left = fc < fd  # the minimum is in [lo, d]: d <- c, new c; else in [c, hi]
        lo2 = jnp.where(left, lo, c)
        hi2 = jnp.where(left, d, hi)
        new = jnp.where(left, hi2 - _INV_PHI * (hi2 - lo2), lo2 + _INV_PHI * (hi2 - lo2))
        fnew = f_ng(new)
        c2 = jnp.where(left, new, d)
        d2 = jnp.where(left, c, new)
        fc2 = jnp.where(left, fnew, fd)
        fd2 = jnp.where(left, fc, fnew)
        return lo2, hi2, c2, d2, fc2, fd2

    st = jax.lax.fori_loop(0, INTERFERENCE_GOLDEN_ITERS, body, (lo, hi, c0, d0, f_ng(c0), f_ng(d0)))
    lo, hi = st[0], st[1]
    r_ref = jax.lax.stop_gradient(0.5 * (lo + hi))
    D = jnp.minimum(d_best, f(r_ref))
    tol = jnp.sqrt(a * a + b * b)[:, None] * step / 2.0 + jnp.zeros((m, m), w.dtype)
    return D, tol


def _interference_pose(robot_arrays, B, lam, w, b, R, diam, samples: int) -> CableInterference:
    a, P, rA, h = robot_arrays
    m = rA.shape[0]
    dtype = B.dtype
    lam_f = lam.astype(dtype)
    eye = jnp.eye(m, dtype=bool)
    inf = jnp.asarray(jnp.inf, dtype)
    thr = 0.5 * (diam[:, None] + diam[None, :])

    # (a) straight - straight.
    segd = P - B
    Da = _segment_distance(B[:, None, :], segd[:, None, :], B[None, :, :], segd[None, :, :])
    Da = jnp.minimum(Da, Da.T)

    # (b) helix - helix on the surface (unrolled: start (a rA, h), extent (a lam w, b w)).
    period = TWO_PI * a
    p = jnp.stack([a * rA, h], axis=-1)
    e = jnp.stack([a * lam_f * w, b * w], axis=-1)
    Db = _surface_distance(p[:, None, :], e[:, None, :], p[None, :, :], e[None, :, :], period)
    Db = jnp.minimum(Db, Db.T)
    Dself = _self_distance(e, period)

    # (c) straight segment of one - helix of the other, both ways round.
    Dc_ij, tol_ij = _cross_distance(a, rA, h, lam_f, w, b, R, B, P, samples)
    Dc = jnp.minimum(Dc_ij, Dc_ij.T)
    tol = Dc - jnp.minimum(Dc_ij - tol_ij, Dc_ij.T - tol_ij.T)

    def clear_of(D):
        return jnp.where(eye, inf, D - thr)

    ca, cb, cc = clear_of(Da), clear_of(Db), clear_of(Dc)
    clearance = jnp.minimum(jnp.minimum(ca, cb), cc)
    pairs = clearance < 0
    self_clearance = jnp.where(lam != 0, Dself - diam, inf)
    self_overlap = self_clearance < 0
    clear = ~(jnp.any(pairs) | jnp.any(self_overlap))
    tol = jnp.where(eye, 0.0, tol)
    return CableInterference(pairs, clearance, self_overlap, self_clearance, ca, cb, cc, tol, clear)


@functools.partial(jax.jit, static_argnames=("samples",))
def _interference_batch(arrays, B, lam, w, b, R, diam, samples: int) -> CableInterference:
    """`_interference_pose` over a leading axis of poses (jitted; inlined under an outer jit)."""

    def one(B_, lam_, w_, b_, R_):
        return _interference_pose(arrays, B_, lam_, w_, b_, R_, diam, samples)

    return jax.vmap(one)(B, lam, w, b, R)


# ---------------------------------------------------------------------------------------------
# Public functions.


@jax.jit
def _kinematics_batch(robot: Robot, R, lam, w) -> RolloutOutput:
    return jax.vmap(lambda R_, l_, w_: pose_kinematics(robot, R_, l_, w_))(R, lam, w)


def _diameter(robot: Robot, cable_diameter: Any, m: int, dtype) -> jax.Array:
    """The cable diameters as an (m,) array; checked when concrete."""
    if cable_diameter is None:
        cable_diameter = getattr(robot, "cable_diameter", None)
        if cable_diameter is None:
            raise ValueError(
                "cable_diameter: not given and the robot has no cable_diameter; pass "
                "cable_diameter=... (the cable's diameter in the robot's length unit, > 0)"
            )
    if isinstance(cable_diameter, jax.core.Tracer):
        d = jnp.asarray(cable_diameter, dtype)
    else:
        arr = np.asarray(cable_diameter, dtype=np.float64)
        if arr.shape not in ((), (m,)):
            raise ValueError(
                f"cable_diameter: expected a scalar or shape ({m},) (one per cable), got "
                f"shape {arr.shape}"
            )
        bad = ~np.isfinite(arr) | (arr <= 0)
        if np.any(bad):
            where = "" if arr.ndim == 0 else f" (cable {int(np.argmax(bad)) + 1})"
            raise ValueError(
                f"cable_diameter{where}: expected a finite diameter > 0, got "
                f"{arr if arr.ndim == 0 else arr[np.argmax(bad)]}"
            )
        d = jnp.asarray(arr, dtype)
    if d.ndim == 0:
        d = jnp.full((m,), d)
    return d


def _check_samples(cross_samples: Any) -> int:
    if not isinstance(cross_samples, int) or isinstance(cross_samples, bool) or cross_samples < 3:
        raise ValueError(f"cross_samples: expected an integer >= 3, got {cross_samples!r}")
    return cross_samples


def interference_from_kinematics(
    out: RolloutOutput,
    robot: Robot,
    R: Any,
    cable_diameter: Any = None,
    *,
    cross_samples: int = DEFAULT_CROSS_SAMPLES,
) -> CableInterference:
    """Cable-cable interference from kinematics already computed (rollout, pose_kinematics).

    Uses `out.leave_point` (B, world), `out.lam`, `out.wrap_angle` (w) and `out.pitch` (b):
    cable i's helix is (a cos(rA_i + lam_i r), a sin(rA_i + lam_i r), h_i + b_i r), r in
    [0, w_i], in the link frame, and its straight segment runs from B_i to P_i. Pure and
    branch-free: works under `jit`, `vmap` and `grad` (finite everywhere, including free
    cables, w = 0 and parallel segments). Invalid samples (`out.valid` False) are computed
    like any other; mask them with `out.valid`.

    Args:
        out: a `RolloutOutput` with fields of shape (..., m) / (..., m, 3).
        robot: the robot (its `a`, `P`, `rA`, `h`).
        R: (..., 3, 3) link-to-world rotations of the same leading shape.
        cable_diameter: () or (m,) cable diameters, robot length unit, > 0 (None: the
            robot's `cable_diameter`; a ValueError if neither is set).
        cross_samples: static number K >= 3 of helix samples for (c).

    Returns:
        A `CableInterference` with leading axes (...).
    """
    if not isinstance(robot, Robot):
        raise TypeError(f"robot: expected a wrapjax.Robot, got {type(robot).__name__}")
    if not isinstance(out, RolloutOutput):
        raise TypeError(f"out: expected a wrapjax.RolloutOutput, got {type(out).__name__}")
    samples = _check_samples(cross_samples)
    m = robot.P.shape[0]
    lead = jnp.shape(out.lam)[:-1]
    if jnp.shape(out.lam)[-1:] != (m,) or jnp.shape(out.leave_point) != lead + (m, 3):
        raise ValueError(
            f"out: expected lam (..., {m}) and leave_point (..., {m}, 3) for the robot's {m} "
            f"cables, got {jnp.shape(out.lam)} and {jnp.shape(out.leave_point)}"
        )
    if jnp.shape(R) != lead + (3, 3):
        raise ValueError(f"R: expected shape {lead + (3, 3)} to match out, got {jnp.shape(R)}")
    dtype = robot.P.dtype
    diam = _diameter(robot, cable_diameter, m, dtype)
    R = jnp.asarray(R, dtype)
    arrays = (robot.a, robot.P, robot.rA, robot.h)
    B = jnp.asarray(out.leave_point, dtype)
    lam = jnp.asarray(out.lam)
    w = jnp.asarray(out.wrap_angle, dtype)
    b = jnp.asarray(out.pitch, dtype)

    n = int(np.prod(lead)) if lead else 1
    flat = [x.reshape((n,) + x.shape[len(lead) :]) for x in (B, lam, w, b, R)]
    res = _interference_batch(arrays, *flat, diam, samples)
    return jax.tree_util.tree_map(lambda x: x.reshape(lead + x.shape[1:]), res)


def cable_interference(
    robot: Robot,
    R: Any,
    state: WrapState,
    cable_diameter: Any = None,
    *,
    cross_samples: int = DEFAULT_CROSS_SAMPLES,
) -> CableInterference:
    """Cable-cable interference at one pose or a batch of poses, for a given wrap state.

    The kinematics are those of `pose_kinematics(robot, R, state.lam, state.w)` (no history:
    the wrap angle is the branch nearest `state.w`). See `interference_from_kinematics` and
    the module docstring for what is measured and how.

    Args:
        robot: the robot.
        R: (3, 3) or (..., 3, 3) link-to-world rotations.
        state: a `WrapState` with fields (m,) (the same at every pose) or (..., m).
        cable_diameter: () or (m,) diameters, robot length unit, > 0 (None: the robot's
            `cable_diameter`; a ValueError if neither is set).
        cross_samples: static number of helix samples for (c).

    Returns:
        A `CableInterference` with leading axes (...) (none for one pose).
    """
    if not isinstance(robot, Robot):
        raise TypeError(f"robot: expected a wrapjax.Robot, got {type(robot).__name__}")
    if not isinstance(state, WrapState):
        raise TypeError(f"state: expected a wrapjax.WrapState, got {type(state).__name__}")
    m = robot.P.shape[0]
    _diameter(robot, cable_diameter, m, robot.P.dtype)  # fail before any tracing
    R = jnp.asarray(R, robot.P.dtype)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise ValueError(f"R: expected shape (..., 3, 3), got {R.shape}")
    lead = R.shape[:-2]
    lam = jnp.asarray(state.lam)
    w = jnp.asarray(state.w, robot.P.dtype)
    for name, x in (("lam", lam), ("w", w)):
        if x.shape[-1:] != (m,) or x.shape[:-1] not in ((), lead):
            raise ValueError(f"state.{name}: expected shape ({m},) or {lead + (m,)}, got {x.shape}")
    lam = jnp.broadcast_to(lam, lead + (m,))
    w = jnp.broadcast_to(w, lead + (m,))
    n = int(np.prod(lead)) if lead else 1
    out = _kinematics_batch(robot, R.reshape(n, 3, 3), lam.reshape(n, m), w.reshape(n, m))
    out = jax.tree_util.tree_map(lambda x: x.reshape(lead + x.shape[1:]), out)
    return interference_from_kinematics(out, robot, R, cable_diameter, cross_samples=cross_samples)


def cables_clear_mask(
    robot: Robot,
    R: Any,
    lam: Any,
    w: Any,
    cable_diameter: Any = None,
    *,
    cross_samples: int = DEFAULT_CROSS_SAMPLES,
) -> jax.Array:
    """(N,) bool: at which poses no two cables interfere and no helix overlaps itself.

    For workspace sweeps that already hold each pose's wrap branch: R (N, 3, 3), lam (N, m)
    int, w (N, m) wrap angles, rad. Equivalent to
    `cable_interference(robot, R, WrapState(lam, n, w, ok), cable_diameter).clear`.
    Combine with the sweep's own validity (`valid`) and closure tests: the mask says nothing
    about whether the paths themselves are admissible.
    """
    R = jnp.asarray(R, robot.P.dtype)
    lam = jnp.asarray(lam, jnp.int32)
    w = jnp.asarray(w, robot.P.dtype)
    if R.ndim != 3 or lam.shape != R.shape[:1] + (robot.P.shape[0],) or lam.shape != w.shape:
        raise ValueError(
            f"cables_clear_mask: expected R (N, 3, 3), lam and w (N, {robot.P.shape[0]}), got "
            f"{R.shape}, {lam.shape}, {w.shape}"
        )
    zeros = jnp.zeros_like(lam)
    state = WrapState(lam, zeros, w, jnp.ones(lam.shape, bool))
    return cable_interference(robot, R, state, cable_diameter, cross_samples=cross_samples).clear
