"""MuJoCo's inside wrapping (a sidesite inside the wrap surface): one segment p0 -> surface -> p1.

When a spatial tendon's sidesite lies inside its wrap geom, ``|s| < radius`` with ``s`` the
sidesite in the geom frame (the 3D distance from the centre, for the cylinder too: measured
against MuJoCo 4.0.1, a sidesite inside the cross-section but off the circle in z is not
"inside"), MuJoCo (``mju_wrap`` -> ``wrap_inside`` in engine_util_misc.c) does not wrap the
tendon round the surface: it keeps the tendon **off the inside of the circle**, touching it at a
single point ``P``. In the 2D problem (the cylinder's cross-section; for the sphere the plane
through the centre, p0 and p1, with MuJoCo's frame ``a0 = p0 / |p0|``, ``n = p0 x p1 / |...|``,
``a1 = n x a0``):

* contact iff both end points are strictly outside the circle (``|d0|, |d1| > r``) and the
  straight segment does not cut it (its point nearest the centre, when interior, is farther than
  ``r``); otherwise the tendon is straight (MuJoCo returns -1). Coincident end points count as
  not cutting;
* ``P`` is the point of the circle where the path d0 -> P -> d1 reflects (equal angles with the
  normal): the point where the smallest ellipse with foci d0, d1 touches the circle, i.e. the
  minimiser of ``|d0 - P| + |P - d1|`` over the circle. With ``A = r / |d0|``, ``B = r / |d1|``,
  ``G`` the angle between d0 and d1 and ``phi`` the angle of incidence measured so that the
  central angles are ``phi - asin(A sin phi)`` (from d0) and ``phi - asin(B sin phi)`` (from
  d1), ``phi`` solves ``F(phi) = asin(A sin phi) + asin(B sin phi) - 2 phi + G = 0``. MuJoCo
  4.0.1 runs Newton on ``phi`` from ``pi / 2`` (at most 20 steps, ``|F| <= 1e-6``); where it
  does not converge (or ``F(pi / 2) > 0``, or the steps misbehave) it falls back to ``P = r
  (d0 + d1) / |d0 + d1|``, which is also its exact answer for d0, d1 on one ray (``cos G > 1 -
  1e-15``);
* the tangent points coincide (``tangent0 = tangent1 = P``), the arc is empty (wrap angle 0);
  on the cylinder ``P_z = z0 + (z1 - z0) L0 / (L0 + L1)`` with ``L0``, ``L1`` the xy distances
  from the end points to ``P`` (the unrolled straight line: the 3D path is taut), and the
  length is ``|p0 - P| + |P - p1|``.

This module reproduces those rules, per component, elementwise over any batch, float32 and
float64: the branch decisions and the Newton iterate on gradient-free values (the same 20 masked
steps and stopping rule as MuJoCo, so float64 values agree with MuJoCo's to rounding), and the
derivatives of ``phi`` by the implicit-function theorem at the iterate (``dphi = -dF / F_phi``,
``F_phi <= -2 + 2 max(A, B) < 0``), so that lengths, points and their gradients are finite
everywhere (double-where guards at the limits: end points on the circle, at the centre, on one
ray). In float32 the Newton tolerance is raised to ``numerics.INSIDE_NEWTON_TOL32``, the
rounding level of ``F``.

Carried state: none beyond contact / no contact. The contact point is unique (the smallest
touching ellipse touches a disc in one point) and moves continuously; the length is continuous
across the contact <-> straight switch (the reflected path tends to the straight segment when the
segment becomes tangent to the circle or an end point reaches it), and the switch is a function
of the geometry at the sample alone. Nothing can snap and no history can change the answer, so
`transition` is the memoryless choice at the new sample (never ``ambiguous``) and the step
certificate has nothing to bound. ``side`` is +1 for contact (the inside wrap has no turning
direction), ``turns`` and ``angle`` are 0. ``valid`` (of `path`) is False where MuJoCo's fallback
point is used instead of a converged reflection point, or where the given state disagrees with
the geometry.

The kernels are exposed as `INSIDE_KERNELS` ("cylinder_inside", "sphere_inside"), objects with
the interface of the surface modules (kernels/surface.py): ``memoryless_state``, ``transition``,
``path``.
"""

from __future__ import annotations

import math
import types
from typing import NamedTuple

import jax
import jax.numpy as jnp

from wrapjax._src.kernels.cylinder import MJ_MINVAL, _split
from wrapjax._src.kernels.surface import SegmentTransition, WrapSegmentPath, WrapSegmentState
from wrapjax._src.numerics import (
    INSIDE_NEWTON_MAXITER,
    INSIDE_NEWTON_TOL,
    INSIDE_NEWTON_TOL32,
    asin64,
    safe_norm_components,
    sincos64,
)

__all__ = [
    "INSIDE_KERNELS",
    "InsideContact",
    "inside_contact_2d",
    "cylinder_memoryless_state",
    "cylinder_path",
    "cylinder_transition",
    "sphere_memoryless_state",
    "sphere_path",
    "sphere_transition",
]


class InsideContact(NamedTuple):
    """The 2D inside-wrap solution, elementwise.

    Attributes:
        contact: bool, MuJoCo touches the circle (its ``wrap_inside`` returns 0), gradient-free.
        px, py: the contact point P on the circle (2D frame, length unit), differentiable; the
            fallback point where `exact` is False; unspecified (finite) where not `contact`.
        exact: bool, P is the reflection point (converged Newton, or the end points on one ray),
            not MuJoCo's numerical fallback.
    """

    contact: jax.Array
    px: jax.Array
    py: jax.Array
    exact: jax.Array


def _tol(dtype) -> float:
    return INSIDE_NEWTON_TOL if jnp.finfo(dtype).bits >= 64 else INSIDE_NEWTON_TOL32


def _residual(phi, A, B, G):
    """F(phi) = asin(A sin phi) + asin(B sin phi) - 2 phi + G."""
    z = jnp.sin(phi)
    return jnp.arcsin(A * z) + jnp.arcsin(B * z) - 2.0 * phi + G


def _residual_dphi(phi, A, B):
    """dF/dphi with MuJoCo's guard of the square roots (max(MINVAL, .))."""
    z = jnp.sin(phi)
    sa = jnp.maximum(MJ_MINVAL, jnp.sqrt(jnp.maximum(1.0 - z * z * A * A, 0.0)))
    sb = jnp.maximum(MJ_MINVAL, jnp.sqrt(jnp.maximum(1.0 - z * z * B * B, 0.0)))
    return jnp.cos(phi) * (A / sa + B / sb) - 2.0


def _fast_residual(A, B, G):
    """(F(phi), dF/dphi)(phi) as `_residual`, `_residual_dphi`, with one sin and cos of phi:
    float64 in arithmetic (`numerics.sincos64`, `numerics.asin64`: XLA:CPU's float64 sin, cos
    and asin are scalar library calls, the Newton loop's cost), float32 by jnp's. For the
    gradient-free Newton iterate only."""
    if A.dtype != jnp.float64:
        return lambda phi: _residual(phi, A, B, G), lambda phi: _residual_dphi(phi, A, B)

    def f(phi):
        z, _ = sincos64(phi)
        return asin64(A * z) + asin64(B * z) - 2.0 * phi + G

    def df(phi):
        z, c = sincos64(phi)
        sa = jnp.maximum(MJ_MINVAL, jnp.sqrt(jnp.maximum(1.0 - z * z * A * A, 0.0)))
        sb = jnp.maximum(MJ_MINVAL, jnp.sqrt(jnp.maximum(1.0 - z * z * B * B, 0.0)))
        return c * (A / sa + B / sb) - 2.0

    return f, df


def _newton(A, B, G, tol):
    """MuJoCo's Newton iteration on phi (gradient-free values): (phi, converged).

    At most `INSIDE_NEWTON_MAXITER` masked steps, stopping as soon as no element is still
    iterating (every one converged or failed: a further step changes nothing, so the result is
    that of all the steps, bit for bit). Over a batch the loop runs the most steps any element
    needs (a few: 5 on myoarm's 15 inside segments over 2 x 10^4 poses). A/B on myoarm, float64
    sparse `tendon_kinematics_batch`, 2 x 10^4 poses, 2-core AMD EPYC: 60.4 -> 38.1 us of CPU
    time a pose (all 20 steps always run -> this)."""
    dtype = A.dtype
    residual, residual_dphi = _fast_residual(A, B, G)
    phi = jnp.full(A.shape, 0.5 * math.pi, dtype)
    f = residual(phi)
    fail = f > 0  # the initial point is on the other side
    done = jnp.zeros(A.shape, bool)

    def cond(carry):
        i, _, _, done, fail = carry
        return (i < INSIDE_NEWTON_MAXITER) & jnp.any(~done & ~fail)

    def body(carry):
        i, *rest = carry
        return (i + 1, *step(rest))

    def step(carry):
        phi, f, done, fail = carry
        active = ~done & ~fail
        conv = jnp.abs(f) <= tol
        done = done | (active & conv)
        move = active & ~conv
        df = residual_dphi(phi)
        bad = df > -MJ_MINVAL
        phi1 = phi - f / jnp.where(bad, -1.0, df)
        bad = bad | (phi1 > phi)
        fail = fail | (move & bad)
        upd = move & ~bad
        phi = jnp.where(upd, phi1, phi)
        f_new = residual(phi)
        f = jnp.where(upd, f_new, f)
        fail = fail | (upd & (f_new > tol))
        return phi, f, done, fail

    _, phi, f, done, fail = jax.lax.while_loop(cond, body, (0, phi, f, done, fail))
    return phi, done & ~fail


def inside_contact_2d(ex0, ey0, ex1, ey1, radius, tol: float | None = None) -> InsideContact:
    """MuJoCo's 2D inside wrap (``wrap_inside``) of end points d0 = (ex0, ey0), d1 = (ex1, ey1)
    about the circle of `radius` centred at the origin (see the module doc), elementwise with
    broadcasting; differentiable in all inputs.

    The value of P is MuJoCo's Newton iterate (stopped at ``|F| <= tol``, default MuJoCo's
    ``numerics.INSIDE_NEWTON_TOL``, ``INSIDE_NEWTON_TOL32`` in float32); its derivative is that
    of the exact reflection point (implicit-function theorem at the iterate), which differs
    from a finite difference of the stopped iterate by the order of the iterate's own error
    (``|dphi| ~ |F| / |F_phi|``, ``|F_phi|`` in (0, 2]). Lengths are stationary in P, so
    their values and derivatives are second-order insensitive to it. A smaller `tol` (e.g.
    1e-13 in float64) gives the reflection point to rounding."""
    ex0, ey0, ex1, ey1, r = jnp.broadcast_arrays(
        *[jnp.asarray(v) for v in jnp.broadcast_arrays(ex0, ey0, ex1, ey1)],
        jnp.asarray(radius, jnp.result_type(ex0)),
    )
    dtype = ex0.dtype
    sg = jax.lax.stop_gradient
    # Branch decisions on gradient-free values, as MuJoCo computes them.
    v0x, v0y, v1x, v1y, rv = (sg(v) for v in (ex0, ey0, ex1, ey1, r))
    len0 = jnp.sqrt(v0x * v0x + v0y * v0y)
    len1 = jnp.sqrt(v1x * v1x + v1y * v1y)
    dx, dy = v1x - v0x, v1y - v0y
    dd = dx * dx + dy * dy
    no = (len0 <= rv) | (len1 <= rv) | (rv < MJ_MINVAL) | (len0 < MJ_MINVAL) | (len1 < MJ_MINVAL)
    a = -(dx * v0x + dy * v0y) / jnp.where(dd > MJ_MINVAL, dd, 1.0)
    cx, cy = v0x + a * dx, v0y + a * dy
    cuts = (dd > MJ_MINVAL) & (a > 0) & (a < 1) & (jnp.sqrt(cx * cx + cy * cy) <= rv)
    no = no | cuts
    l0s, l1s = jnp.where(no, 1.0, len0), jnp.where(no, 1.0, len1)
    cos_g = (l0s * l0s + l1s * l1s - jnp.where(no, 0.0, dd)) / (2.0 * l0s * l1s)
    no = no | (cos_g < -1.0 + MJ_MINVAL)
    ray = ~no & (cos_g > 1.0 - MJ_MINVAL)
    use = ~no & ~ray  # the Newton branch
    A_v = jnp.where(use, rv / l0s, 0.5)
    B_v = jnp.where(use, rv / l1s, 0.5)
    G_v = jnp.where(use, jnp.arccos(jnp.clip(cos_g, -1.0, 1.0)), 1.0)
    phi_v, conv = _newton(A_v, B_v, G_v, _tol(dtype) if tol is None else tol)
    conv = use & conv

    # Differentiable quantities on inputs sanitised where the Newton branch is not used (so that
    # the unused branch has finite gradients: the double-where guard).
    s0x, s0y = jnp.where(use, ex0, 2.0), jnp.where(use, ey0, 1.0)
    s1x, s1y = jnp.where(use, ex1, 2.0), jnp.where(use, ey1, -1.0)
    rs = jnp.where(use, r, 1.0)
    n0 = safe_norm_components(s0x, s0y)
    n1 = safe_norm_components(s1x, s1y)
    A = rs / n0
    B = rs / n1
    cross = s0x * s1y - s0y * s1x
    dot = s0x * s1x + s0y * s1y
    g_smooth = jnp.arctan2(jnp.abs(cross), dot)
    G = sg(G_v) + (g_smooth - sg(g_smooth))  # MuJoCo's value, the smooth angle's gradient
    f = _residual(phi_v, A, B, G)
    phi = phi_v - (f - sg(f)) / sg(_residual_dphi(phi_v, A_v, B_v))
    zs = jnp.sin(phi)
    pos = sg(cross) > 0  # MuJoCo: rotate from d0 where cross(d0, d1) > 0, else from d1
    ang = phi - jnp.arcsin(jnp.where(pos, A, B) * zs)
    ux = jnp.where(pos, s0x, s1x) / jnp.where(pos, n0, n1)
    uy = jnp.where(pos, s0y, s1y) / jnp.where(pos, n0, n1)
    ca, sa = jnp.cos(ang), jnp.sin(ang)
    nx, ny = rs * (ca * ux - sa * uy), rs * (sa * ux + ca * uy)

    # MuJoCo's default point (the fallback, and the exact answer on one ray).
    mx, my = 0.5 * (ex0 + ex1), 0.5 * (ey0 + ey1)
    mn = safe_norm_components(mx, my)
    mpos = mn > 0
    minv = jnp.where(mpos, 1.0 / jnp.where(mpos, mn, 1.0), 0.0)
    fx, fy = r * mx * minv, r * my * minv
    px = jnp.where(conv, nx, fx)
    py = jnp.where(conv, ny, fy)
    return InsideContact(~no, px.astype(dtype), py.astype(dtype), conv | ray)


# ----- 3D: the cylinder (cross-section) and the sphere (plane through the centre) ----------------


def _cylinder_solve(p0, p1, radius):
    x0, y0, z0 = _split(jnp.asarray(p0))
    x1, y1, z1 = _split(jnp.asarray(p1, x0.dtype))
    r = jnp.asarray(radius, x0.dtype)
    c = inside_contact_2d(x0, y0, x1, y1, r)
    L0 = safe_norm_components(x0 - c.px, y0 - c.py)
    L1 = safe_norm_components(x1 - c.px, y1 - c.py)
    tot = L0 + L1
    pz = z0 + (z1 - z0) * L0 / jnp.where(tot > 0, tot, 1.0)
    P = (c.px, c.py, pz)
    return c, (x0, y0, z0), (x1, y1, z1), P


def _sphere_frame(p0, p1):
    """MuJoCo's 2D frame of the sphere wrap: (a0, a1) as component 3-tuples."""
    x0, y0, z0 = _split(jnp.asarray(p0))
    x1, y1, z1 = _split(jnp.asarray(p1, x0.dtype))
    sg = jax.lax.stop_gradient
    n0 = safe_norm_components(x0, y0, z0)
    inv0 = jnp.where(n0 > 0, 1.0 / jnp.where(n0 > 0, n0, 1.0), 0.0)
    a0 = (x0 * inv0, y0 * inv0, z0 * inv0)
    nx, ny, nz = y0 * z1 - z0 * y1, z0 * x1 - x0 * z1, x0 * y1 - y0 * x1
    nrm = safe_norm_components(nx, ny, nz)
    # Parallel p0, p1: MuJoCo's fallback second axis (0 at the largest |a0| component, else 1).
    b = tuple(sg(v) for v in a0)
    ab = tuple(jnp.abs(v) for v in b)
    i1 = (ab[1] > ab[0]) & (ab[1] > ab[2])
    i2 = (ab[2] > ab[0]) & (ab[2] > ab[1])
    e = (
        jnp.where(i1 | i2, 1.0, 0.0),
        jnp.where(i1, 0.0, 1.0),
        jnp.where(i2, 0.0, 1.0),
    )
    par = sg(nrm) < MJ_MINVAL
    fx = a0[1] * e[2] - a0[2] * e[1]
    fy = a0[2] * e[0] - a0[0] * e[2]
    fz = a0[0] * e[1] - a0[1] * e[0]
    nx, ny, nz = jnp.where(par, fx, nx), jnp.where(par, fy, ny), jnp.where(par, fz, nz)
    nn = safe_norm_components(nx, ny, nz)
    inv = jnp.where(nn > 0, 1.0 / jnp.where(nn > 0, nn, 1.0), 0.0)
    nx, ny, nz = nx * inv, ny * inv, nz * inv
    a1x = ny * a0[2] - nz * a0[1]
    a1y = nz * a0[0] - nx * a0[2]
    a1z = nx * a0[1] - ny * a0[0]
    m1 = safe_norm_components(a1x, a1y, a1z)
    inv1 = jnp.where(m1 > 0, 1.0 / jnp.where(m1 > 0, m1, 1.0), 0.0)
    return a0, (a1x * inv1, a1y * inv1, a1z * inv1), (x0, y0, z0), (x1, y1, z1)


def _dot3(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _sphere_solve(p0, p1, radius):
    a0, a1, q0, q1 = _sphere_frame(p0, p1)
    r = jnp.asarray(radius, q0[0].dtype)
    c = inside_contact_2d(_dot3(q0, a0), _dot3(q0, a1), _dot3(q1, a0), _dot3(q1, a1), r)
    P = tuple(a0[i] * c.px + a1[i] * c.py for i in range(3))
    return c, q0, q1, P


def _too_close(q0, q1):
    """MuJoCo's first test in mju_wrap: an end point (3D) at the centre: no wrap."""
    sg = jax.lax.stop_gradient
    n0 = jnp.sqrt(sum(sg(v) * sg(v) for v in q0))
    n1 = jnp.sqrt(sum(sg(v) * sg(v) for v in q1))
    return (n0 < MJ_MINVAL) | (n1 < MJ_MINVAL)


def _sidesite_ok(sidesite, radius, dtype):
    if sidesite is None:
        return jnp.ones((), bool)
    sx, sy, sz = _split(jax.lax.stop_gradient(jnp.asarray(sidesite, dtype)))
    r = jax.lax.stop_gradient(jnp.asarray(radius, dtype))
    return jnp.sqrt(sx * sx + sy * sy + sz * sz) < r


def _state(contact, ok) -> WrapSegmentState:
    shape = jnp.broadcast_shapes(contact.shape, ok.shape)
    contact = jnp.broadcast_to(contact, shape)
    z = jnp.zeros(shape, jnp.int32)
    return WrapSegmentState(
        jnp.where(contact, 1, 0).astype(jnp.int32), z, jnp.zeros(shape), jnp.broadcast_to(ok, shape)
    )


def _memoryless(solve, p0, p1, radius, sidesite):
    sg = jax.lax.stop_gradient
    p0 = sg(jnp.asarray(p0))
    p1 = sg(jnp.asarray(p1, p0.dtype))
    r = sg(jnp.asarray(radius, p0.dtype))
    c, q0, q1, _ = solve(p0, p1, r)
    contact = c.contact & ~_too_close(q0, q1)
    st = _state(contact, _sidesite_ok(sidesite, r, p0.dtype))
    return st._replace(angle=st.angle.astype(p0.dtype))


def _path(solve, p0, p1, radius, state: WrapSegmentState, planar: bool) -> WrapSegmentPath:
    p0 = jnp.asarray(p0)
    p1 = jnp.asarray(p1, p0.dtype)
    c, q0, q1, P = solve(p0, p1, radius)
    # An end point inside or on the circle (cylinder: in the cross-section; sphere: in 3D):
    # MuJoCo's `wrap_inside` returns -1, the segment is straight by definition.
    sg = jax.lax.stop_gradient
    r = sg(jnp.asarray(radius, p0.dtype))
    n = 2 if planar else 3
    d0 = sum(sg(q0[i]) * sg(q0[i]) for i in range(n))
    d1 = sum(sg(q1[i]) * sg(q1[i]) for i in range(n))
    degenerate = (d0 <= r * r) | (d1 <= r * r) | (r < MJ_MINVAL)
    contact = c.contact & ~_too_close(q0, q1)
    wrapped = jnp.asarray(state.side) != 0
    l_w = safe_norm_components(*(q0[i] - P[i] for i in range(3))) + safe_norm_components(
        *(P[i] - q1[i] for i in range(3))
    )
    l_s = safe_norm_components(*(q1[i] - q0[i] for i in range(3)))
    length = jnp.where(wrapped, l_w, l_s)
    t0 = jnp.stack([jnp.where(wrapped, P[i], q1[i]) for i in range(3)], axis=-1)
    t1 = jnp.stack([jnp.where(wrapped, P[i], q0[i]) for i in range(3)], axis=-1)
    valid = (wrapped == contact) & (~wrapped | c.exact)
    degenerate = jnp.broadcast_to(degenerate, length.shape)
    return WrapSegmentPath(length, t0, t1, jnp.zeros_like(length), valid, degenerate)


def _transition(memoryless, prev, p0, p1, radius, max_step_rad, sidesite=None):
    del max_step_rad
    st = memoryless(p0, p1, radius, sidesite)
    st = st._replace(ok=st.ok & jnp.asarray(prev.ok))
    return SegmentTransition(st, jnp.zeros(st.side.shape, bool))


def cylinder_memoryless_state(p0, p1, radius, sidesite=None) -> WrapSegmentState:
    """MuJoCo's inside-wrap state of p0 -> cylinder -> p1 (cylinder frame, (..., 3) points).

    Returns:
        `WrapSegmentState`: ``side`` +1 where the tendon touches the inside of the circle, 0
        where it is straight; ``turns``, ``angle`` 0; ``ok`` False where a given sidesite is not
        inside the cylinder (``|sidesite| >= radius``: the segment is not an inside wrap).
    """
    return _memoryless(_cylinder_solve, p0, p1, radius, sidesite)


def cylinder_transition(prev, p0, p1, radius, max_step_rad, sidesite=None) -> SegmentTransition:
    """The memoryless state at the new sample (module doc: nothing is carried); never
    ambiguous; ``ok`` and-ed with ``prev.ok``. `max_step_rad` is accepted and unused."""
    return _transition(cylinder_memoryless_state, prev, p0, p1, radius, max_step_rad, sidesite)


def cylinder_path(p0, p1, radius, state: WrapSegmentState) -> WrapSegmentPath:
    """Differentiable inside-wrap path of p0 -> cylinder -> p1 for the state (contact where
    ``state.side != 0``): ``tangent0 = tangent1 = P``, angle 0, ``length = |p0 - P| + |P -
    p1|``; straight: as the surface kernels. ``valid`` False where the state disagrees with
    the geometry or MuJoCo's fallback point is used; ``degenerate`` where an end point is
    inside or on the circle (MuJoCo's -1: straight by definition, valid)."""
    return _path(_cylinder_solve, p0, p1, radius, state, True)


def sphere_memoryless_state(p0, p1, radius, sidesite=None) -> WrapSegmentState:
    """As `cylinder_memoryless_state`, for the sphere (sphere frame, centre at the origin)."""
    return _memoryless(_sphere_solve, p0, p1, radius, sidesite)


def sphere_transition(prev, p0, p1, radius, max_step_rad, sidesite=None) -> SegmentTransition:
    """As `cylinder_transition`, for the sphere."""
    return _transition(sphere_memoryless_state, prev, p0, p1, radius, max_step_rad, sidesite)


def sphere_path(p0, p1, radius, state: WrapSegmentState) -> WrapSegmentPath:
    """As `cylinder_path`, for the sphere (P in the plane through the centre, p0 and p1)."""
    return _path(_sphere_solve, p0, p1, radius, state, False)


INSIDE_KERNELS = {
    "cylinder_inside": types.SimpleNamespace(
        memoryless_state=cylinder_memoryless_state,
        transition=cylinder_transition,
        path=cylinder_path,
    ),
    "sphere_inside": types.SimpleNamespace(
        memoryless_state=sphere_memoryless_state,
        transition=sphere_transition,
        path=sphere_path,
    ),
}
"""The inside-wrap kernels by group kind (the surface type + "_inside"), each with the
interface of a surface module (kernels/surface.py)."""
