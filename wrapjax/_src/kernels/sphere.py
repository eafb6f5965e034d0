"""The sphere wrap kernel: one segment p0 -> sphere -> p1 (issue 9).

Frame: the sphere's local frame, centre at the origin; `radius` > 0. Elementwise over any batch
shape, written per component; float32 and float64.

Geometry (MuJoCo's `mju_wrap` for mjWRAP_SPHERE). The path lies in the plane through the centre
and both points, with the 2D frame ``a0 = p0 / |p0|``, normal ``n = p0 x p1 / |p0 x p1|`` and
``a1 = n x a0``; in it ``p0 = (|p0|, 0)``, ``p1 = (p0.p1, |p0 x p1|) / |p0|`` and
``Delta = atan2(|p0 x p1|, p0.p1)`` in [0, pi]. Where ``|p0 x p1| < MJ_MINVAL`` (the points and
the centre on one line) MuJoCo's fallback normal is used. The 2D circle problem is then the
cylinder's (`cylinder.circle_geometry`, `cylinder.circle_choice`): side ``s = +1`` turns
positively about ``n`` (from p0 towards p1: the shorter way, arc ``alpha = Delta - gamma0 -
gamma1``), ``s = -1`` negatively (the longer way, ``alpha = 2 pi - Delta - gamma0 - gamma1``);
``length = t0 + r alpha + t1``; ``turns`` is always 0.

Continuity (`transition`) and the arc beyond pi. A sphere has no topology to hold a cable: any
closed loop on it can be slid off, so there is no winding to remember, and a great-circle arc
longer than pi between the tangent points is not a shortest path (it passes the conjugate point;
a frictionless cable slips off it sideways). So:

* without a sidesite the segment takes the shortest path: wrapped (``s = +1``) exactly when the
  straight segment cuts the sphere. When the two points pass through the line through the
  centre (``Delta`` through pi) the plane of the path is undetermined and flips: the length is
  continuous, the tangent points swing round; `transition` flags such steps ``ambiguous``
  (``pi - Delta < max_step_rad``);
* with a sidesite the side is MuJoCo's (the sidesite stands for the anatomy that holds the path
  on one side), also when that is the longer way; a change of side while wrapped, or a jump of
  the wrap angle by more than ``max_step_rad``, is flagged ``ambiguous``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from wrapjax._src.kernels.cylinder import (
    MJ_MINVAL,
    _eps,
    _split,
    check_sidesite,
    circle_choice,
    circle_geometry,
)
from wrapjax._src.kernels.surface import SegmentTransition, WrapSegmentPath, WrapSegmentState
from wrapjax._src.numerics import TWO_PI, safe_norm_components

__all__ = ["memoryless_state", "transition", "path"]


def _plane(p0, p1):
    """The great-circle frame: (|p0|, a0, a1, x1, y1) with a0, a1 as component triples."""
    x0, y0, z0 = _split(p0)
    x1, y1, z1 = _split(p1)
    n0 = safe_norm_components(x0, y0, z0)
    n0_s = jnp.where(n0 > 0, n0, 1.0)
    a0 = (x0 / n0_s, y0 / n0_s, z0 / n0_s)
    cx = y0 * z1 - z0 * y1
    cy = z0 * x1 - x0 * z1
    cz = x0 * y1 - y0 * x1
    cn = safe_norm_components(cx, cy, cz)
    regular = cn >= MJ_MINVAL
    cn_s = jnp.where(regular, cn, 1.0)
    nx, ny, nz = cx / cn_s, cy / cn_s, cz / cn_s
    # MuJoCo's fallback when p0, p1 and the centre are collinear: second axis = ones with a 0 at
    # the largest component of a0, normal = a0 x that (normalised).
    ax, ay, az = jnp.abs(a0[0]), jnp.abs(a0[1]), jnp.abs(a0[2])
    i1 = (ay > ax) & (ay > az)
    i2 = (az > ax) & (az > ay)
    i0 = ~(i1 | i2)
    bx = jnp.where(i0, 0.0, 1.0)
    by = jnp.where(i1, 0.0, 1.0)
    bz = jnp.where(i2, 0.0, 1.0)
    fx = a0[1] * bz - a0[2] * by
    fy = a0[2] * bx - a0[0] * bz
    fz = a0[0] * by - a0[1] * bx
    fn = safe_norm_components(fx, fy, fz)
    fn_s = jnp.where(fn > 0, fn, 1.0)
    nx = jnp.where(regular, nx, fx / fn_s)
    ny = jnp.where(regular, ny, fy / fn_s)
    nz = jnp.where(regular, nz, fz / fn_s)
    a1 = (ny * a0[2] - nz * a0[1], nz * a0[0] - nx * a0[2], nx * a0[1] - ny * a0[0])
    a1n = safe_norm_components(*a1)
    a1n_s = jnp.where(a1n > 0, a1n, 1.0)
    a1 = (a1[0] / a1n_s, a1[1] / a1n_s, a1[2] / a1n_s)
    # In-plane coordinates of p1: (p0.p1, |p0 x p1|) / |p0| on the regular branch.
    u1 = (x0 * x1 + y0 * y1 + z0 * z1) / n0_s
    v1 = jnp.where(regular, cn / n0_s, x1 * a1[0] + y1 * a1[1] + z1 * a1[2])
    return n0, a0, a1, u1, v1


def _project(s, a0, a1):
    sx, sy, sz = _split(s)
    return (sx * a0[0] + sy * a0[1] + sz * a0[2], sx * a1[0] + sy * a1[1] + sz * a1[2])


def memoryless_state(p0, p1, radius, sidesite=None) -> WrapSegmentState:
    """MuJoCo's own (memoryless) wrap state of the segment p0 -> sphere -> p1.

    Args:
        p0, p1: (..., 3) points in the sphere frame.
        radius: (...,) or scalar sphere radius.
        sidesite: optional (..., 3) sidesite in the sphere frame, projected into the plane of
            the path; inside the sphere it is refused (ValueError for concrete input,
            ``ok = False`` under tracing).

    Returns:
        `WrapSegmentState` (``side`` about the plane normal ``p0 x p1``, ``turns = 0``,
        ``angle`` in [0, 2 pi)), ``ok`` False where a point or the sidesite is inside.
    """
    check_sidesite(sidesite, radius)
    p0 = jax.lax.stop_gradient(jnp.asarray(p0))
    p1 = jax.lax.stop_gradient(jnp.asarray(p1, p0.dtype))
    dtype = p0.dtype
    r = jax.lax.stop_gradient(jnp.asarray(radius, dtype))
    n0, a0, a1, u1, v1 = _plane(p0, p1)
    zero = jnp.zeros_like(n0)
    g = circle_geometry(n0, zero, u1, v1, r)
    n1 = safe_norm_components(*_split(p1))
    fine = (n0 >= MJ_MINVAL) & (n1 >= MJ_MINVAL)
    ok = g.outside
    if sidesite is None:
        side, wraps = circle_choice(n0, zero, u1, v1, r, g)
    else:
        sidesite = jax.lax.stop_gradient(jnp.asarray(sidesite, dtype))
        side, wraps = circle_choice(n0, zero, u1, v1, r, g, _project(sidesite, a0, a1))
        sx, sy, sz = _split(sidesite)
        ok = ok & ((sx * sx + sy * sy + sz * sz) >= r * r)
    wraps = wraps & fine
    raw = side.astype(dtype) * g.delta - g.gamma0 - g.gamma1
    angle = jnp.where(wraps, jnp.mod(raw, TWO_PI), 0.0)
    side = jnp.where(wraps, side, 0).astype(jnp.int32)
    shape = jnp.broadcast_shapes(side.shape, angle.shape, ok.shape)
    return WrapSegmentState(
        jnp.broadcast_to(side, shape),
        jnp.zeros(shape, jnp.int32),
        jnp.broadcast_to(angle, shape),
        jnp.broadcast_to(ok, shape),
    )


def transition(prev: WrapSegmentState, p0, p1, radius, max_step_rad, sidesite=None):
    """Update of the sphere wrap state from the previous sample (see the module docstring).

    The new state is the memoryless one (shortest path, or MuJoCo's side with a sidesite);
    what the previous sample adds is the check of the step.

    Args:
        prev: the previous `WrapSegmentState`.
        p0, p1: (..., 3) points in the sphere frame.
        radius: (...,) or scalar radius.
        max_step_rad: largest change of the wrap angle between samples accepted as unambiguous.
        sidesite: optional (..., 3) sidesite in the sphere frame (as in `memoryless_state`).

    Returns:
        `SegmentTransition` ``(state, ambiguous)``: ambiguous where the wrap angle moved by more
        than ``max_step_rad`` (a coarse entry or release included), the side changed while
        wrapped, a wrapped path's points are within ``max_step_rad`` of the line through the
        centre (the plane of the path is undetermined), or a point is inside (then the
        previous state is kept); ``state.ok = prev.ok & ~ambiguous``.
    """
    new = memoryless_state(p0, p1, radius, sidesite)
    p0 = jax.lax.stop_gradient(jnp.asarray(p0))
    p1 = jax.lax.stop_gradient(jnp.asarray(p1, p0.dtype))
    dtype = p0.dtype
    r = jax.lax.stop_gradient(jnp.asarray(radius, dtype))
    n0, _, _, u1, v1 = _plane(p0, p1)
    g = circle_geometry(n0, jnp.zeros_like(n0), u1, v1, r)
    angle_prev = prev.angle.astype(dtype)
    invalid = ~g.outside
    jump = jnp.abs(new.angle - angle_prev) > max_step_rad
    flip = (prev.side != 0) & (new.side != 0) & (prev.side != new.side)
    antipodal = (new.side != 0) & ((jnp.pi - g.delta) < max_step_rad)
    ambiguous = jump | flip | antipodal | invalid
    side = jnp.where(invalid, prev.side, new.side).astype(jnp.int32)
    angle = jnp.where(invalid, angle_prev, new.angle)
    ok = prev.ok & new.ok & ~ambiguous
    return SegmentTransition(WrapSegmentState(side, jnp.zeros_like(side), angle, ok), ambiguous)


def path(p0, p1, radius, state: WrapSegmentState) -> WrapSegmentPath:
    """Differentiable path of the segment p0 -> sphere -> p1 for a chosen discrete state.

    Args:
        p0, p1: (..., 3) points in the sphere frame.
        radius: (...,) or scalar radius.
        state: the `WrapSegmentState` (``side`` about ``p0 x p1``).

    Returns:
        `WrapSegmentPath`; ``valid`` is False where a point is inside the sphere or a wrapped
        state has a negative angle on this geometry. Finite values and gradients everywhere;
        where p0, p1 and the centre are collinear the plane (and so the tangent points) is
        MuJoCo's fallback and the gradient is one of the one-sided ones.
    """
    p0 = jnp.asarray(p0)
    p1 = jnp.asarray(p1, p0.dtype)
    dtype = p0.dtype
    r = jnp.asarray(radius, dtype)
    x0, y0, z0 = _split(p0)
    x1, y1, z1 = _split(p1)
    n0, a0, a1, u1, v1 = _plane(p0, p1)
    g = circle_geometry(n0, jnp.zeros_like(n0), u1, v1, r)
    wrapped = state.side != 0
    s = state.side.astype(dtype)
    raw = s * g.delta - g.gamma0 - g.gamma1
    k = jax.lax.stop_gradient(jnp.round((state.angle.astype(dtype) - raw) / TWO_PI))
    alpha = jnp.where(wrapped, raw + TWO_PI * k, 0.0)
    len_wrapped = g.t0 + g.t1 + r * alpha
    len_free = safe_norm_components(x1 - x0, y1 - y0, z1 - z0)
    length = jnp.where(wrapped, len_wrapped, len_free)

    # In-plane tangent points (the cylinder's formula with p0 = (|p0|, 0)), then to 3D.
    ok0 = g.rho0sq > 0
    ok1 = g.rho1sq > 0
    c0 = r / jnp.where(ok0, g.rho0sq, 1.0)
    c1 = r / jnp.where(ok1, g.rho1sq, 1.0)
    t0u = c0 * r * n0
    t0v = c0 * s * g.t0 * n0
    t1u = c1 * (r * u1 + s * g.t1 * v1)
    t1v = c1 * (r * v1 - s * g.t1 * u1)
    t0 = [t0u * a0[i] + t0v * a1[i] for i in range(3)]
    t1 = [t1u * a0[i] + t1v * a1[i] for i in range(3)]
    tangent0 = jnp.stack([jnp.where(wrapped, t0[i], q) for i, q in enumerate((x1, y1, z1))], -1)
    tangent1 = jnp.stack([jnp.where(wrapped, t1[i], q) for i, q in enumerate((x0, y0, z0))], -1)
    tol = 64.0 * _eps(dtype)
    valid = g.outside & (~wrapped | (alpha >= -tol))
    return WrapSegmentPath(length, tangent0, tangent1, alpha, valid)
