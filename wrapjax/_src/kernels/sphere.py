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
``length = t0 + r alpha + t1``; ``turns`` is always 0. `path` and `memoryless_state` use the
cylinder's lean forms (one atan2, reciprocals read once, the sidesite's choice by sign tests;
see cylinder.py) on `_lean`, the same plane and in-plane coordinates as `_plane_full`.

Continuity (`transition`): the taut frictionless cable on a ball. The path is tangent -
great-circle arc - tangent in the plane through the centre, p0 and p1; its discrete state is the
side (which way round in that plane, about ``n``) and the wrap angle. With the oriented normal
``N = s n`` the path always turns positively about ``N``; the continuity rule carries ``N``:

* orientation: the side is kept relative to ``n`` (``n`` is a continuous function of p0, p1 away
  from the line through the centre, so the straight-line interpolation of a step, which
  generically misses that line, keeps it); given the previous sample's points (``prev_p0``,
  ``prev_p1``) the orientation at the new sample is the one nearest the previous oriented normal,
  ``s = s_prev sign(n . n_prev)``. The sidesite only chooses the initial state
  (`memoryless_state`), as on the cylinder; `transition` ignores it;
* side +1 (the shorter way, ``alpha = Delta - gamma0 - gamma1 < pi``): released to straight when
  the wrap angle reaches 0 (the straight segment no longer touches the sphere);
* straight: a wrap is entered when the straight segment starts cutting the sphere,
  ``Delta > gamma0 + gamma1``, on the side it touches (``s = +1``, from ``alpha = Delta -
  gamma0 - gamma1``);
* side -1 (the longer way, ``alpha = 2 pi - Delta - gamma0 - gamma1``, e.g. an initial state
  that MuJoCo's sidesite put there): held while ``alpha <= pi``. It never reaches 0 (``alpha >=
  pi - gamma0 - gamma1 > 0``). **Beyond pi** the great-circle arc passes the point conjugate to
  its start and is no longer locally shortest: a frictionless cable slips sideways off it. So
  when the carried angle would exceed pi, `transition` lets the cable slip: the new state is the
  shortest path (side +1 where the straight segment cuts the sphere, else straight) and the step
  is flagged ``ambiguous`` (the length drops by a finite amount, which no sampling resolves;
  ``ok`` becomes False). A memoryless initial state already beyond pi slips at its first step.
  MuJoCo's "forced" wrap (its sidesite on the far side of a segment that does not touch the
  sphere) is never entered by the carried rule, since such a cable touches nothing; as an
  initial state it is a longer-way wrap like any other.

The tendon rollout (`wrapjax/_src/tendon/rollout.py`) passes the previous sample's points (at
its first sample the same points: a zero step, nothing turns).

Flags (`transition`'s ``ambiguous``), all measured on the step itself: the wrap angle moved by
more than ``max_step_rad`` (a coarse entry, release or jump), a slip beyond pi and, given the
previous points, an ill-defined plane:
the segment is wrapped (before or after) AND p0, the centre and p1 are nearly collinear at
either end relative to the step, ``min(sin Delta_prev, sin Delta) <= k sigma`` (``k =
numerics.SPHERE_PLANE_STEP_FACTOR``) with ``sin Delta = |p0 x p1| / (|p0| |p1|)`` and ``sigma =
|dp0| / |p0| + |dp1| / |p1|`` the step's relative size (the plane can turn by O(1) within the
step only there), AND the normal's change is not resolved: the angle between the successive
normals ``n_prev``, ``n`` exceeds ``numerics.SPHERE_PLANE_TURN_MAX_RAD`` = pi / 4 (the plane
turned towards pi / 2, where the nearest orientation is a coin toss, or beyond, where the
oriented normal may have swung either way). A distant-point wrap with ``Delta`` near pi is not
flagged for being near pi: only a step that can turn its plane is. A point inside the sphere is
not flagged: the segment is then straight (MuJoCo's no-wrap), whatever the history.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from wrapjax._src.kernels.cylinder import (
    MJ_MINVAL,
    _choice,
    _eps,
    _lean_state,
    _memoryless_angle,
    _recip,
    _safe_sqrt,
    _split,
    _wrap_arg,
    check_sidesite,
    circle_geometry,
)
from wrapjax._src.kernels.surface import SegmentTransition, WrapSegmentPath, WrapSegmentState
from wrapjax._src.numerics import (
    SPHERE_PLANE_STEP_FACTOR,
    SPHERE_PLANE_TURN_MAX_RAD,
    TWO_PI,
    safe_norm_components,
)

__all__ = ["memoryless_state", "transition", "path"]


def _plane_full(p0, p1):
    """The great-circle frame (|p0|, a0, a1, x1, y1; a0, a1 component triples), then the unit
    normal n (component triple; MuJoCo's fallback where the points and the centre are
    collinear) and |p0 x p1|."""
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
    return n0, a0, a1, u1, v1, (nx, ny, nz), cn


class _Lean(NamedTuple):
    """The kernels' lean great-circle problem: `_plane_full`'s orthonormal in-plane frame
    (``a0 = p0 / |p0|``, ``a1 = n x a0`` normalised; MuJoCo's fallback normal where p0, p1 and
    the centre are collinear) and p1's in-plane coordinates (u1, v1), then the 2D circle of
    `cylinder.circle_geometry` without its angles: ``rho^2``, ``t = sqrt(rho^2 - r^2)``,
    ``c + i d = |p0| (u1 + i v1)``. Every division is a reciprocal read once (`_recip`), so
    XLA keeps the kernel in a few loops."""

    n0: jax.Array
    a0: tuple
    a1: tuple
    u1: jax.Array
    v1: jax.Array
    rho0sq: jax.Array
    rho1sq: jax.Array
    t0: jax.Array
    t1: jax.Array
    c: jax.Array
    d: jax.Array
    outside: jax.Array


def _lean(p0, p1, r) -> _Lean:
    x0, y0, z0 = _split(p0)
    x1, y1, z1 = _split(p1)
    n0 = safe_norm_components(x0, y0, z0)
    inv0 = _recip(n0)
    a0 = (x0 * inv0, y0 * inv0, z0 * inv0)
    cx = y0 * z1 - z0 * y1
    cy = z0 * x1 - x0 * z1
    cz = x0 * y1 - y0 * x1
    cn = safe_norm_components(cx, cy, cz)
    regular = cn >= MJ_MINVAL
    # MuJoCo's fallback normal (as `_plane_full`): a0 x b, b = ones with a 0 at the largest
    # component of a0; selected per component, so that one norm serves both branches.
    ax, ay, az = jnp.abs(x0), jnp.abs(y0), jnp.abs(z0)
    i1 = (ay > ax) & (ay > az)
    i2 = (az > ax) & (az > ay)
    i0 = ~(i1 | i2)
    bx = jnp.where(i0, 0.0, 1.0)
    by = jnp.where(i1, 0.0, 1.0)
    bz = jnp.where(i2, 0.0, 1.0)
    wx = jnp.where(regular, cx, a0[1] * bz - a0[2] * by)
    wy = jnp.where(regular, cy, a0[2] * bx - a0[0] * bz)
    wz = jnp.where(regular, cz, a0[0] * by - a0[1] * bx)
    inv_w = _recip(safe_norm_components(wx, wy, wz))
    nx, ny, nz = wx * inv_w, wy * inv_w, wz * inv_w
    a1 = (ny * a0[2] - nz * a0[1], nz * a0[0] - nx * a0[2], nx * a0[1] - ny * a0[0])
    inv_a1 = _recip(safe_norm_components(*a1))
    a1 = (a1[0] * inv_a1, a1[1] * inv_a1, a1[2] * inv_a1)
    u1 = (x0 * x1 + y0 * y1 + z0 * z1) * inv0
    v1 = jnp.where(regular, cn * inv0, x1 * a1[0] + y1 * a1[1] + z1 * a1[2])
    rsq = r * r
    rho0sq = n0 * n0
    rho1sq = u1 * u1 + v1 * v1
    outside = (rho0sq >= rsq) & (rho1sq >= rsq) & (r > 0)
    t0 = _safe_sqrt(rho0sq - rsq)
    t1 = _safe_sqrt(rho1sq - rsq)
    return _Lean(n0, a0, a1, u1, v1, rho0sq, rho1sq, t0, t1, n0 * u1, n0 * v1, outside)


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
        ``angle`` in [0, 2 pi)), ``ok`` False where the sidesite is inside (traced input). An
        end point inside the sphere gives MuJoCo's straight segment, ``ok`` True.
    """
    check_sidesite(sidesite, radius)
    p0 = jax.lax.stop_gradient(jnp.asarray(p0))
    p1 = jax.lax.stop_gradient(jnp.asarray(p1, p0.dtype))
    dtype = p0.dtype
    r = jax.lax.stop_gradient(jnp.asarray(radius, dtype))
    # The lean form (one atan2, reciprocals read once): the 2D circle problem of p0 -> (|p0|,
    # 0), p1 -> (u1, v1) in the great-circle plane, the sidesite projected into it, MuJoCo's
    # choice by the cylinder's sign tests (`cylinder._choice`: no atan2 for the turning
    # angles); the sphere also never wraps where a point is within MJ_MINVAL of the centre.
    k = _lean(p0, p1, r)
    ok = jnp.ones(jnp.shape(k.outside), bool)
    side_xy = None
    if sidesite is not None:
        sidesite = jax.lax.stop_gradient(jnp.asarray(sidesite, dtype))
        side_xy = _project(sidesite, k.a0, k.a1)
        sx, sy, sz = _split(sidesite)
        ok = ok & ((sx * sx + sy * sy + sz * sz) >= r * r)
    side, wraps = _choice(k.n0, jnp.zeros_like(k.n0), k.u1, k.v1, r, k, side_xy)
    x1, y1, z1 = _split(p1)
    n1sq = x1 * x1 + y1 * y1 + z1 * z1
    wraps = wraps & (k.n0 >= MJ_MINVAL) & (n1sq >= MJ_MINVAL * MJ_MINVAL)
    return _lean_state(side, wraps, _memoryless_angle(side, wraps, k, r), ok)


def transition(
    prev: WrapSegmentState,
    p0,
    p1,
    radius,
    max_step_rad,
    sidesite=None,
    *,
    prev_p0=None,
    prev_p1=None,
) -> SegmentTransition:
    """Continuity update of the sphere wrap state from the previous sample (module docstring).

    Args:
        prev: the previous `WrapSegmentState` (``side`` about the previous sample's ``n``).
        p0, p1: (..., 3) points in the sphere frame.
        radius: (...,) or scalar radius.
        max_step_rad: largest change of the wrap angle between samples accepted as unambiguous,
            rad.
        sidesite: ignored: it only picks MuJoCo's initial side in `memoryless_state`; accepted
            for the signature shared with the cylinder kernel.
        prev_p0, prev_p1: optional (..., 3) points at the previous sample (sphere frame). Given,
            the orientation is the nearest to the previous oriented normal and the plane check
            runs; None (or equal to p0, p1: a zero step), the side is kept relative to ``n``.

    Returns:
        `SegmentTransition` ``(state, ambiguous)``: ``state.side`` about this sample's ``n``,
        ``turns = 0``, ``angle`` in [0, pi] for a carried wrap; ambiguous where the wrap angle
        moved by more than ``max_step_rad`` (a coarse entry or release included), the cable
        slipped off an arc beyond pi or the plane of the path is ill-defined in the step (see
        the module docstring); ``state.ok = prev.ok & ~ambiguous``. Where a point is inside
        the sphere the state is straight (MuJoCo's no-wrap, whatever the history), not
        ambiguous; a wrap entered in the step after such a sample is not flagged for its
        entry angle.
    """
    del sidesite
    p0 = jax.lax.stop_gradient(jnp.asarray(p0))
    p1 = jax.lax.stop_gradient(jnp.asarray(p1, p0.dtype))
    dtype = p0.dtype
    r = jax.lax.stop_gradient(jnp.asarray(radius, dtype))
    n0, _, _, u1, v1, nrm, cn = _plane_full(p0, p1)
    g = circle_geometry(n0, jnp.zeros_like(n0), u1, v1, r)
    big_g = g.gamma0 + g.gamma1
    delta = jnp.abs(g.delta)  # in [0, pi] (its sign is only round-off on the fallback plane)
    a_short = delta - big_g  # side +1 about n
    a_long = TWO_PI - delta - big_g  # side -1 about n
    angle_prev = prev.angle.astype(dtype)
    wrapped_prev = prev.side != 0

    plane_ambiguous = jnp.zeros(jnp.shape(delta), bool)
    prev_inside = jnp.zeros(jnp.shape(delta), bool)
    side_c = prev.side
    if prev_p0 is not None and prev_p1 is not None:
        q0 = jax.lax.stop_gradient(jnp.asarray(prev_p0, dtype))
        q1 = jax.lax.stop_gradient(jnp.asarray(prev_p1, dtype))
        m0, _, _, _, _, nrm_prev, cn_prev = _plane_full(q0, q1)
        cos_turn = sum(nrm[i] * nrm_prev[i] for i in range(3))
        side_c = jnp.where(cos_turn < 0, -prev.side, prev.side)
        n1 = safe_norm_components(*_split(p1))
        m1 = safe_norm_components(*_split(q1))
        sin_new = cn / jnp.where(n0 * n1 > 0, n0 * n1, 1.0)
        sin_prev = cn_prev / jnp.where(m0 * m1 > 0, m0 * m1, 1.0)
        lo0 = jnp.minimum(n0, m0)
        lo1 = jnp.minimum(n1, m1)
        sigma = safe_norm_components(*_split(p0 - q0)) / jnp.where(lo0 > 0, lo0, 1.0)
        sigma = sigma + safe_norm_components(*_split(p1 - q1)) / jnp.where(lo1 > 0, lo1, 1.0)
        collinear = jnp.minimum(sin_new, sin_prev) <= SPHERE_PLANE_STEP_FACTOR * sigma
        unresolved = cos_turn < math.cos(SPHERE_PLANE_TURN_MAX_RAD)
        plane_ambiguous = collinear & unresolved
        prev_inside = (m0 < r) | (m1 < r) | (r <= 0)

    # Wrapped: continue on the carried side (a_short released at 0; a_long slips beyond pi).
    a_cont = jnp.where(side_c > 0, a_short, a_long)
    stays = wrapped_prev & (a_cont >= 0) & (a_cont <= jnp.pi)
    slips = wrapped_prev & (side_c < 0) & (a_cont > jnp.pi)
    jump_ambiguous = wrapped_prev & ~slips & (jnp.abs(a_cont - angle_prev) > max_step_rad)
    # Straight, just released or slipped: the shortest path (wrapped where the segment cuts).
    enters = a_short > 0
    # A wrap entered as an end point leaves the sphere starts at a finite angle (the
    # convention's own jump, not a coarse step): not flagged.
    entry_ambiguous = (~wrapped_prev) & enters & (a_short > max_step_rad) & ~prev_inside
    side = jnp.where(stays, side_c, jnp.where(enters, 1, 0)).astype(jnp.int32)
    angle = jnp.where(stays, a_cont, jnp.where(enters, a_short, 0.0))
    plane_ambiguous = plane_ambiguous & (wrapped_prev | (side != 0))

    # An end point inside the sphere: MuJoCo's no-wrap, straight whatever the history.
    inside = ~g.outside
    side = jnp.where(inside, 0, side).astype(jnp.int32)
    angle = jnp.where(inside, 0.0, angle)
    ambiguous = (jump_ambiguous | entry_ambiguous | slips | plane_ambiguous) & ~inside
    shape = jnp.broadcast_shapes(side.shape, angle.shape, ambiguous.shape, jnp.shape(prev.ok))
    side = jnp.broadcast_to(side, shape)
    ambiguous = jnp.broadcast_to(ambiguous, shape)
    state = WrapSegmentState(
        side,
        jnp.zeros(shape, jnp.int32),
        jnp.broadcast_to(angle, shape),
        jnp.broadcast_to(prev.ok, shape) & ~ambiguous,
    )
    return SegmentTransition(state, ambiguous)


def path(p0, p1, radius, state: WrapSegmentState) -> WrapSegmentPath:
    """Differentiable path of the segment p0 -> sphere -> p1 for a chosen discrete state.

    Args:
        p0, p1: (..., 3) points in the sphere frame.
        radius: (...,) or scalar radius.
        state: the `WrapSegmentState` (``side`` about ``p0 x p1``).

    Returns:
        `WrapSegmentPath`; ``valid`` is False where a wrapped state has a point inside the
        sphere or a negative angle on this geometry; ``degenerate`` where a point is inside the
        sphere (a straight state there is MuJoCo's path: valid). Finite values and gradients
        everywhere; where p0, p1 and the centre are collinear the plane (and so the tangent
        points) is MuJoCo's fallback and the gradient is one of the one-sided ones.
    """
    p0 = jnp.asarray(p0)
    p1 = jnp.asarray(p1, p0.dtype)
    dtype = p0.dtype
    r = jnp.asarray(radius, dtype)
    x0, y0, z0 = _split(p0)
    x1, y1, z1 = _split(p1)
    g = _lean(p0, p1, r)
    wrapped = state.side != 0
    s = state.side.astype(dtype)
    # alpha = s Delta - gamma0 - gamma1 + 2 pi k: one atan2, lifted to the branch nearest the
    # gradient-free state.angle (as the cylinder's `path`).
    theta = _wrap_arg(g.c, g.d, s, r, g.t0, g.t1)
    k = jax.lax.stop_gradient(jnp.round((state.angle.astype(dtype) - theta) * (1.0 / TWO_PI)))
    alpha = jnp.where(wrapped, theta + TWO_PI * k, 0.0)
    len_wrapped = g.t0 + g.t1 + r * alpha
    len_free = safe_norm_components(x1 - x0, y1 - y0, z1 - z0)
    length = jnp.where(wrapped, len_wrapped, len_free)

    # In-plane tangent points (the cylinder's formula with p0 = (|p0|, 0)), then to 3D.
    c0 = r * _recip(g.rho0sq)
    c1 = r * _recip(g.rho1sq)
    t0u = c0 * r * g.n0
    t0v = c0 * s * g.t0 * g.n0
    t1u = c1 * (r * g.u1 + s * g.t1 * g.v1)
    t1v = c1 * (r * g.v1 - s * g.t1 * g.u1)
    t0 = [t0u * g.a0[i] + t0v * g.a1[i] for i in range(3)]
    t1 = [t1u * g.a0[i] + t1v * g.a1[i] for i in range(3)]
    tangent0 = jnp.stack([jnp.where(wrapped, t0[i], q) for i, q in enumerate((x1, y1, z1))], -1)
    tangent1 = jnp.stack([jnp.where(wrapped, t1[i], q) for i, q in enumerate((x0, y0, z0))], -1)
    tol = 64.0 * _eps(dtype)
    valid = ~wrapped | (g.outside & (alpha >= -tol))
    return WrapSegmentPath(length, tangent0, tangent1, alpha, valid, ~g.outside)
