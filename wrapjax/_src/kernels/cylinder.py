"""The cylinder wrap kernel: one segment p0 -> infinite cylinder -> p1 (issue 9).

Frame: the cylinder's local frame, axis = local z, centre on the axis at the origin; `radius` > 0.
Everything is elementwise over any batch shape and written per component (no stacked 3-vectors
inside), so a batch fuses into one elementwise loop; float32 and float64.

Geometry (the one MuJoCo uses, `mju_wrap` for mjWRAP_CYLINDER). In the cross-section (xy) a
point at polar angle theta and distance rho >= r from the axis has its two tangent points at
``theta +- gamma``, ``gamma = acos(r / rho)``, at straight (xy) distance ``t = sqrt(rho^2 - r^2)``.
For the side ``s`` (+1: the path turns positively about +z, -1: negatively), with
``Delta = angle(p1_xy) - angle(p0_xy)`` in (-pi, pi]:

* first tangent point ``T0`` at angle ``theta0 + s gamma0``, second ``T1`` at ``theta1 - s gamma1``;
* the xy arc angle is ``alpha = s Delta - gamma0 - gamma1 + 2 pi k`` for an integer ``k``
  (``alpha >= 0``; MuJoCo's memoryless path has ``0 <= alpha < 2 pi``; a carried state may have
  ``turns = floor(alpha / 2 pi) > 0``);
* the path is a straight line, a helix and a straight line that unroll to one straight line:
  ``length = sqrt(L_xy^2 + dz^2)`` with ``L_xy = t0 + r alpha + t1`` and ``dz = z1 - z0``; the
  tangent points' heights split dz in proportion to the xy lengths (``z_T0 = z0 + dz t0 / L_xy``,
  ``z_T1 = z0 + dz (t0 + r alpha) / L_xy``).

The 2D circle pieces (`circle_geometry`, `circle_choice`) are shared with the sphere kernel,
which solves the same circle problem in the plane of the great circle.

The hot path (`memoryless_state`, `path`; issue 9's speed target) uses lean equivalents
(`_circle`, `_choice`, `_wrap_arg`): the arc angle ``s Delta - gamma0 - gamma1`` as ONE atan2
of the complex product ``(c + i s d) (r - i t0) (r - i t1)`` (``c + i d = rho0 rho1
e^{i Delta}``, ``r - i t = rho e^{-i gamma}``), lifted to its branch by the state's angle; the
memoryless side and wrap decision by sign logic (no atan2) and a division-free nearest-point
test; every division a reciprocal read once (`_recip`). XLA on CPU does not fuse a division,
square root or atan2 into a consumer that reads it more than once, and each unfused value is a
separate loop over the batch that re-reads its inputs: written this way a kernel call is some
13 loops instead of 28 to 38 (float32), half the memory traffic. The results equal the
three-angle forms to rounding (tests/test_kernel_cylinder.py).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.kernels.surface import SegmentTransition, WrapSegmentPath, WrapSegmentState
from wrapjax._src.numerics import TWO_PI, atan2, atan2_fusible, safe_norm_components

__all__ = [
    "memoryless_state",
    "transition",
    "path",
    "CircleGeometry",
    "circle_geometry",
    "circle_choice",
    "circle_state",
    "check_sidesite",
]

# MuJoCo's mjMINVAL: below it MuJoCo treats a length or a squared length as zero.
MJ_MINVAL = 1e-15


def _eps(dtype) -> float:
    return float(jnp.finfo(dtype).eps)


def _safe_sqrt(x: jax.Array) -> jax.Array:
    """sqrt(max(x, 0)) with a finite (zero) gradient at x <= 0 (double-where guard)."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def _safe_atan2(y: jax.Array, x: jax.Array) -> jax.Array:
    """atan2(y, x) with finite gradients at (0, 0) (value 0 there); float32 by the vectorised
    `numerics.atan2` (XLA's CPU atan2 is a scalar library call), float64 by `jnp.arctan2`.
    `CircleGeometry` and the continuity rule (`transition`) use it."""
    zero = (x == 0) & (y == 0)
    x_s = jnp.where(zero, 1.0, x)
    if jnp.result_type(y, x) == jnp.float32:
        return jnp.where(zero, 0.0, atan2(y, x_s))
    return jnp.where(zero, 0.0, jnp.arctan2(y, x_s))


def _fused_atan2(y: jax.Array, x: jax.Array) -> jax.Array:
    """`_safe_atan2` by `numerics.atan2_fusible` in both precisions: vectorised and fused into
    the kernel's elementwise loop (the hot path: `memoryless_state`, `path`)."""
    zero = (x == 0) & (y == 0)
    return jnp.where(zero, 0.0, atan2_fusible(y, jnp.where(zero, 1.0, x)))


def _recip(x: jax.Array) -> jax.Array:
    """1 / x, 0 where x = 0 (finite gradients: double-where). The division is read once (by the
    select), so XLA fuses it into the loops that use the reciprocal (it does not fuse a division
    into a consumer that reads it twice)."""
    nz = x != 0
    return jnp.where(nz, 1.0 / jnp.where(nz, x, 1.0), 0.0)


class CircleGeometry(NamedTuple):
    """The 2D circle problem of two points (x0, y0), (x1, y1) and a circle of radius r at 0.

    Attributes (all of the points' batch shape):
        rho0sq, rho1sq: squared distances from the centre.
        t0, t1: straight distances to the tangent points, sqrt(rho^2 - r^2) (0 inside).
        gamma0, gamma1: tangent half-angles acos(r / rho), rad (0 inside).
        delta: angle from p0 to p1 about the centre, rad, in (-pi, pi].
        outside: both points outside the circle or on it (rho >= r), and r > 0.
    """

    rho0sq: jax.Array
    rho1sq: jax.Array
    t0: jax.Array
    t1: jax.Array
    gamma0: jax.Array
    gamma1: jax.Array
    delta: jax.Array
    outside: jax.Array


def circle_geometry(x0, y0, x1, y1, r) -> CircleGeometry:
    """The `CircleGeometry` of two 2D points (components, any one batch shape) and radius r:
    the kernels' lean `_circle` plus its three angles."""
    g = _circle(x0, y0, x1, y1, r)
    r_s = jnp.where(r > 0, r, 1.0)
    gamma0 = _safe_atan2(g.t0, r_s)
    gamma1 = _safe_atan2(g.t1, r_s)
    delta = _safe_atan2(g.d, g.c)
    return CircleGeometry(g.rho0sq, g.rho1sq, g.t0, g.t1, gamma0, gamma1, delta, g.outside)


class _Circle(NamedTuple):
    """The kernels' lean form of the 2D circle problem (no angles): squared distances, tangent
    distances ``t = sqrt(rho^2 - r^2)`` (0 inside) and ``c + i d = rho0 rho1 e^{i Delta}``
    (``c = p0 . p1``, ``d = p0 x p1``), ``outside`` as in `CircleGeometry`."""

    rho0sq: jax.Array
    rho1sq: jax.Array
    t0: jax.Array
    t1: jax.Array
    c: jax.Array
    d: jax.Array
    outside: jax.Array


def _circle(x0, y0, x1, y1, r) -> _Circle:
    rsq = r * r
    rho0sq = x0 * x0 + y0 * y0
    rho1sq = x1 * x1 + y1 * y1
    outside = (rho0sq >= rsq) & (rho1sq >= rsq) & (r > 0)
    t0 = _safe_sqrt(rho0sq - rsq)
    t1 = _safe_sqrt(rho1sq - rsq)
    return _Circle(rho0sq, rho1sq, t0, t1, x0 * x1 + y0 * y1, x0 * y1 - y0 * x1, outside)


def _wrap_arg(c, d, s, r, t0, t1) -> jax.Array:
    """``s Delta - gamma0 - gamma1`` reduced to (-pi, pi], rad, by ONE atan2: the argument of
    ``(c + i s d) (r - i t0) (r - i t1)``, since ``c + i d = rho0 rho1 e^{i Delta}`` and
    ``r - i t = rho e^{-i gamma}`` (``cos gamma = r / rho``, ``sin gamma = t / rho``). Exact
    derivative (`numerics.atan2`'s closed-form JVP); 0 where the product is 0."""
    a = r * r - t0 * t1
    b = -r * (t0 + t1)
    sd = s * d
    return _fused_atan2(sd * a + c * b, c * a - sd * b)


def _arg_nonneg(y, x) -> jax.Array:
    """``_safe_atan2(y, x) >= 0`` without the atan2 (signed zeros as `jnp.arctan2`)."""
    return (y > 0) | ((y == 0) & ((x >= 0) | ~jnp.signbit(y)))


def _arg_pos(y, x) -> jax.Array:
    """``_safe_atan2(y, x) > 0`` without the atan2."""
    return (y > 0) | ((y == 0) & (x < 0) & ~jnp.signbit(y))


def _arg_neg(y, x) -> jax.Array:
    """``_safe_atan2(y, x) < 0`` without the atan2."""
    return (y < 0) | ((y == 0) & (x < 0) & jnp.signbit(y))


def _cuts_from(rho0sq, rho1sq, dd, t, r) -> jax.Array:
    """The straight segment's point nearest the centre, ``p0 + (t / dd) (p1 - p0)`` with ``t =
    -(p1 - p0) . p0`` clipped to [0, dd], ``dd = |p1 - p0|^2``, is within radius r
    (`circle_choice`'s test, written without a division; also the sphere's, in 3D)."""
    rsq = r * r
    interior = rho0sq * dd - t * t <= rsq * dd
    return jnp.where(t <= 0, rho0sq <= rsq, jnp.where(t >= dd, rho1sq <= rsq, interior))


def _cuts(x0, y0, x1, y1, r, k: _Circle):
    """(cuts, dd): `_cuts_from` in the plane, and ``|p1 - p0|^2``."""
    dx = x1 - x0
    dy = y1 - y0
    dd = dx * dx + dy * dy
    return _cuts_from(k.rho0sq, k.rho1sq, dd, -(dx * x0 + dy * y0), r), dd


def _choice(x0, y0, x1, y1, r, k: _Circle, side_xy=None):
    """`circle_choice` on the lean `_Circle`, without atan2 or division: (side, wraps)."""
    cuts, dd = _cuts(x0, y0, x1, y1, r, k)
    fine = k.outside & (dd >= MJ_MINVAL) & (r >= MJ_MINVAL)
    if side_xy is None:
        return jnp.where(_arg_nonneg(k.d, k.c), 1, -1).astype(jnp.int32), fine & cuts
    sx, sy = side_xy
    # The polyline's two turning angles phi1 (p0 -> sidesite), phi2 (sidesite -> p1), each in
    # (-pi, pi]: the sign of phi1 + phi2 is theirs where they agree, else (|sum| < pi) the sign
    # of the argument of the product e^{i phi1} e^{i phi2}.
    c1, d1 = x0 * sx + y0 * sy, x0 * sy - y0 * sx
    c2, d2 = sx * x1 + sy * y1, sx * y1 - sy * x1
    n1, n2 = _arg_nonneg(d1, c1), _arg_nonneg(d2, c2)
    zero1 = (d1 == 0) & (c1 >= 0)
    zero2 = (d2 == 0) & (c2 >= 0)
    im = c1 * d2 + d1 * c2
    mixed = n1 != n2
    turn_nonneg = (n1 & n2) | (mixed & (im >= 0))
    turn_pos = (n1 & n2 & ~(zero1 & zero2)) | (mixed & (im > 0))
    turn_neg = (~n1 & ~n2) | (mixed & (im < 0))
    forced = (turn_pos & _arg_neg(k.d, k.c)) | (turn_neg & _arg_pos(k.d, k.c))
    return jnp.where(turn_nonneg, 1, -1).astype(jnp.int32), fine & (cuts | forced)


def _memoryless_angle(side, wraps, k: _Circle, r):
    """`circle_state`'s angle ``(s Delta - gamma0 - gamma1) mod 2 pi`` (0 where not wrapped)."""
    theta = _wrap_arg(k.c, k.d, side.astype(k.c.dtype), r, k.t0, k.t1)
    return jnp.where(wraps, jnp.where(theta < 0, theta + TWO_PI, theta), 0.0)


def _lean_state(side, wraps, angle, ok) -> WrapSegmentState:
    side = jnp.where(wraps, side, 0).astype(jnp.int32)
    shape = jnp.broadcast_shapes(side.shape, angle.shape, ok.shape)
    return WrapSegmentState(
        jnp.broadcast_to(side, shape),
        jnp.zeros(shape, jnp.int32),
        jnp.broadcast_to(angle, shape),
        jnp.broadcast_to(ok, shape),
    )


def circle_choice(x0, y0, x1, y1, r, g: CircleGeometry, side_xy=None):
    """MuJoCo 4's memoryless choice in the 2D circle problem: (side, wraps).

    Without a sidesite, the segment wraps when the straight segment cuts the circle (its
    point nearest the centre is inside the circle), on the shorter side ``s = sign(delta)``.
    With a sidesite at 2D point ``side_xy = (sx, sy)``, the side is the way round that the
    polyline p0 -> sidesite -> p1 turns about the centre (the sign of the sum of its two turning
    angles, each in (-pi, pi]); the segment wraps when it cuts the circle or when that side is
    not the straight segment's own side ``sign(delta)`` (MuJoCo 4.0.1 measured: the rule
    reproduces its side and its wrap/no-wrap decision on every one of the test cases, see
    tests/test_kernel_cylinder.py). MuJoCo also never wraps when a point is within
    ``MJ_MINVAL`` of the centre or the two points are within ``sqrt(MJ_MINVAL)`` in the plane.

    Returns:
        ``(side, wraps)``: int32 side in {-1, +1} (meaningful where ``wraps``), bool wraps.
    """
    dx = x1 - x0
    dy = y1 - y0
    dd = dx * dx + dy * dy
    dd_s = jnp.where(dd > 0, dd, 1.0)
    a = jnp.clip(-(dx * x0 + dy * y0) / dd_s, 0.0, 1.0)
    cx = x0 + a * dx
    cy = y0 + a * dy
    cuts = (cx * cx + cy * cy) <= r * r
    s_short = jnp.where(g.delta >= 0, 1, -1)
    fine = g.outside & (dd >= MJ_MINVAL) & (r >= MJ_MINVAL)
    if side_xy is None:
        return s_short.astype(jnp.int32), fine & cuts
    sx, sy = side_xy
    turn = _safe_atan2(x0 * sy - y0 * sx, x0 * sx + y0 * sy) + _safe_atan2(
        sx * y1 - sy * x1, sx * x1 + sy * y1
    )
    s_side = jnp.where(turn >= 0, 1, -1)
    forced = (turn * g.delta) < 0
    return s_side.astype(jnp.int32), fine & (cuts | forced)


def check_sidesite(sidesite, radius, name: str = "sidesite") -> None:
    """Refuse a sidesite inside the surface (MuJoCo's "inside wrapping", not supported).

    Raises ValueError for concrete inputs with ``|sidesite| < radius`` (MuJoCo's test: the 3D
    distance from the centre, also for a cylinder); does nothing for traced inputs (the kernels
    then flag ``ok = False``).
    """
    if (
        sidesite is None
        or isinstance(sidesite, jax.core.Tracer)
        or isinstance(radius, jax.core.Tracer)
    ):
        return
    s = np.asarray(sidesite, dtype=float)
    r = np.asarray(radius, dtype=float)
    inside = np.linalg.norm(s, axis=-1) < r
    if np.any(inside):
        raise ValueError(
            f"{name}: {int(np.sum(inside))} sidesite(s) inside the wrap surface (|sidesite| < "
            "radius): MuJoCo's inside wrapping is not supported; move the sidesite outside"
        )


def _split(p):
    p = jnp.asarray(p)
    return p[..., 0], p[..., 1], p[..., 2]


def _sidesite_inside(sidesite, r):
    sx, sy, sz = _split(sidesite)
    return (sx * sx + sy * sy + sz * sz) < r * r


def circle_state(side, wraps, g: CircleGeometry, ok) -> WrapSegmentState:
    """The memoryless `WrapSegmentState` of a circle choice (shared with the sphere kernel):
    the arc ``alpha = (s Delta - gamma0 - gamma1) mod 2 pi`` where it wraps, no extra turns."""
    raw = side.astype(g.delta.dtype) * g.delta - g.gamma0 - g.gamma1
    angle = jnp.where(wraps, jnp.mod(raw, TWO_PI), 0.0)
    side = jnp.where(wraps, side, 0).astype(jnp.int32)
    shape = jnp.broadcast_shapes(side.shape, angle.shape, ok.shape)
    return WrapSegmentState(
        jnp.broadcast_to(side, shape),
        jnp.zeros(shape, jnp.int32),
        jnp.broadcast_to(angle, shape),
        jnp.broadcast_to(ok, shape),
    )


def memoryless_state(p0, p1, radius, sidesite=None) -> WrapSegmentState:
    """MuJoCo's own (memoryless) wrap state of the segment p0 -> cylinder -> p1.

    Args:
        p0, p1: (..., 3) points in the cylinder frame.
        radius: (...,) or scalar cylinder radius.
        sidesite: optional (..., 3) sidesite in the cylinder frame (only its xy direction
            matters); inside the surface it is refused (ValueError for concrete input,
            ``ok = False`` under tracing).

    Returns:
        `WrapSegmentState`: side by `circle_choice`, ``turns = 0``, ``angle`` in [0, 2 pi),
        ``ok`` False where the sidesite is inside (traced input). An end point inside the
        cylinder gives MuJoCo's straight segment (``mju_wrap`` returns -1), ``ok`` True.
    """
    check_sidesite(sidesite, radius)
    p0 = jax.lax.stop_gradient(jnp.asarray(p0))
    p1 = jax.lax.stop_gradient(jnp.asarray(p1))
    x0, y0, _ = _split(p0)
    x1, y1, _ = _split(p1)
    r = jax.lax.stop_gradient(jnp.asarray(radius, x0.dtype))
    k = _circle(x0, y0, x1, y1, r)
    ok = jnp.ones(jnp.shape(k.outside), bool)
    if sidesite is None:
        side, wraps = _choice(x0, y0, x1, y1, r, k)
    else:
        sidesite = jax.lax.stop_gradient(jnp.asarray(sidesite, x0.dtype))
        sx, sy, _ = _split(sidesite)
        side, wraps = _choice(x0, y0, x1, y1, r, k, (sx, sy))
        ok = ok & ~_sidesite_inside(sidesite, r)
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
):
    """Continuity update of the cylinder wrap state from the previous sample.

    Rules (the link kernel's `wrap_transition`, on the cross-section circle):

    * wrapped (``prev.side != 0``): stay on the same side, on the branch ``k`` whose angle
      ``alpha = s Delta - gamma0 - gamma1 + 2 pi k`` is nearest ``prev.angle`` (so the wrap goes
      past 2 pi, ``turns`` counting revolutions); where that angle is negative the tangent
      points have met and passed: the segment is straight again;
    * straight (or just released): it starts to wrap when the straight segment cuts the circle,
      ``|Delta_c| > gamma0 + gamma1``, on the side ``sign(Delta_c)`` it touches, from
      ``alpha = |Delta_c| - gamma0 - gamma1``. ``Delta_c`` is ``Delta`` lifted to the value
      nearest the previous sample's (``prev_p0``, ``prev_p1``): a step that carries ``Delta``
      past pi enters on the side it really crossed, not on the far side that ``Delta`` in
      (-pi, pi] would suggest (docs/model.md section 7, the link kernel's rule). A cable just
      released continues from its wrapped branch, ``Delta_c = s (alpha + gamma0 + gamma1)``.

    The sidesite is not needed: it only picks MuJoCo's side in `memoryless_state` (the initial
    state); the argument is accepted for a signature shared with the sphere kernel and ignored.

    Args:
        prev: the previous `WrapSegmentState`.
        p0, p1: (..., 3) points in the cylinder frame.
        radius: (...,) or scalar radius.
        max_step_rad: largest change of the wrap angle between samples accepted as unambiguous.
        sidesite: ignored (see above).
        prev_p0, prev_p1: the points at the previous sample (None: the state is at this
            sample, so ``Delta`` needs no lift).

    Returns:
        `SegmentTransition` ``(state, ambiguous)``: ambiguous where the wrap angle moved by more
        than ``max_step_rad`` or a wrap was entered at an angle above it; ``state.ok = prev.ok &
        ~ambiguous``. Where a point is inside the cylinder (or ``radius <= 0``) the state is
        straight, MuJoCo's no-wrap whatever the history, and not ambiguous (a wrapped segment
        whose site enters the cross-section jumps to the straight length, as MuJoCo's does);
        a wrap entered in the step after such a sample (given ``prev_p0``, ``prev_p1``) is
        not flagged for its entry angle (the length jumps there in MuJoCo's path too).
    """
    del sidesite
    p0 = jax.lax.stop_gradient(jnp.asarray(p0))
    p1 = jax.lax.stop_gradient(jnp.asarray(p1))
    x0, y0, _ = _split(p0)
    x1, y1, _ = _split(p1)
    dtype = x0.dtype
    r = jax.lax.stop_gradient(jnp.asarray(radius, dtype))
    g = circle_geometry(x0, y0, x1, y1, r)
    big_g = g.gamma0 + g.gamma1
    angle_prev = prev.angle.astype(dtype)

    s_prev = prev.side.astype(dtype)
    raw = s_prev * g.delta - big_g
    k = jnp.round((angle_prev - raw) / TWO_PI)
    a_cont = raw + TWO_PI * k
    wrapped_prev = prev.side != 0
    stays = wrapped_prev & (a_cont >= 0)
    jump_ambiguous = wrapped_prev & (jnp.abs(a_cont - angle_prev) > max_step_rad)

    prev_inside = jnp.zeros(jnp.shape(g.delta), bool)
    if prev_p0 is None or prev_p1 is None:
        delta_free = g.delta
    else:
        q0 = jax.lax.stop_gradient(jnp.asarray(prev_p0, dtype))
        q1 = jax.lax.stop_gradient(jnp.asarray(prev_p1, dtype))
        qx0, qy0, _ = _split(q0)
        qx1, qy1, _ = _split(q1)
        g_prev = circle_geometry(qx0, qy0, qx1, qy1, r)
        delta_prev = g_prev.delta
        step = jnp.remainder(g.delta - delta_prev + np.pi, TWO_PI) - np.pi
        delta_free = delta_prev + step
        prev_inside = ~g_prev.outside
    # A segment released in this step continues from its wrapped branch.
    delta_c = jnp.where(wrapped_prev, s_prev * (a_cont + big_g), delta_free)
    a_free = jnp.abs(delta_c) - big_g
    enters = a_free > 0
    s_free = jnp.where(enters, jnp.where(delta_c >= 0, 1, -1), 0)
    # A wrap entered as an end point leaves the cross-section starts at a finite angle (the
    # convention's own jump, not a coarse step): not flagged.
    entry_ambiguous = (~stays) & enters & (a_free > max_step_rad) & ~prev_inside

    side = jnp.where(stays, prev.side, s_free).astype(jnp.int32)
    angle = jnp.where(stays, a_cont, jnp.where(enters, a_free, 0.0))
    # An end point inside the cross-section: MuJoCo's no-wrap, straight whatever the history.
    inside = ~g.outside
    side = jnp.where(inside, 0, side).astype(jnp.int32)
    angle = jnp.where(inside, 0.0, angle)
    turns = jnp.floor(angle / TWO_PI).astype(jnp.int32)
    ambiguous = (jump_ambiguous | entry_ambiguous) & ~inside
    return SegmentTransition(WrapSegmentState(side, turns, angle, prev.ok & ~ambiguous), ambiguous)


def path(p0, p1, radius, state: WrapSegmentState) -> WrapSegmentPath:
    """Differentiable path of the segment p0 -> cylinder -> p1 for a chosen discrete state.

    The branch ``k`` is recovered from the gradient-free ``state.angle`` (stop_gradient), so the
    returned angle ``alpha = s Delta - gamma0 - gamma1 + 2 pi k`` and the length carry the
    gradient of the smooth branch. Finite values and gradients everywhere (double-where guards);
    a point exactly on the surface is the limit case (its tangent point is the point itself).

    Args:
        p0, p1: (..., 3) points in the cylinder frame.
        radius: (...,) or scalar radius.
        state: the `WrapSegmentState` (from `memoryless_state` or `transition`).

    Returns:
        `WrapSegmentPath`; ``valid`` is False where a wrapped state has a point inside the
        cylinder or a negative angle on this geometry; ``degenerate`` where a point is inside
        the cylinder (a straight state there is MuJoCo's path: valid).
    """
    p0 = jnp.asarray(p0)
    p1 = jnp.asarray(p1, p0.dtype)
    x0, y0, z0 = _split(p0)
    x1, y1, z1 = _split(p1)
    dtype = x0.dtype
    r = jnp.asarray(radius, dtype)
    g = _circle(x0, y0, x1, y1, r)
    wrapped = state.side != 0
    s = state.side.astype(dtype)
    # alpha = s Delta - gamma0 - gamma1 + 2 pi k: the one-atan2 angle theta (the same modulo
    # 2 pi) lifted to the branch nearest the gradient-free state.angle.
    theta = _wrap_arg(g.c, g.d, s, r, g.t0, g.t1)
    k = jax.lax.stop_gradient(jnp.round((state.angle.astype(dtype) - theta) * (1.0 / TWO_PI)))
    alpha = jnp.where(wrapped, theta + TWO_PI * k, 0.0)

    dz = z1 - z0
    l_xy = g.t0 + g.t1 + r * alpha
    len_wrapped = safe_norm_components(l_xy, dz)
    len_free = safe_norm_components(x1 - x0, y1 - y0, dz)
    length = jnp.where(wrapped, len_wrapped, len_free)

    # Tangent points, algebraic in the geometry (MuJoCo's formula): T0 = (r / rho0^2) (r p0 +
    # s t0 perp(p0)), T1 = (r / rho1^2) (r p1 - s t1 perp(p1)), perp(x, y) = (-y, x).
    c0 = r * _recip(g.rho0sq)
    c1 = r * _recip(g.rho1sq)
    t0x = c0 * (r * x0 - s * g.t0 * y0)
    t0y = c0 * (r * y0 + s * g.t0 * x0)
    t1x = c1 * (r * x1 + s * g.t1 * y1)
    t1y = c1 * (r * y1 - s * g.t1 * x1)
    has_l = l_xy > 0
    inv_l = _recip(jnp.where(has_l, l_xy, 1.0))
    f0 = jnp.where(has_l, g.t0 * inv_l, 0.0)
    f1 = jnp.where(has_l, (g.t0 + r * alpha) * inv_l, 1.0)
    t0z = z0 + dz * f0
    t1z = z0 + dz * f1
    tangent0 = jnp.stack(
        [jnp.where(wrapped, t0x, x1), jnp.where(wrapped, t0y, y1), jnp.where(wrapped, t0z, z1)],
        axis=-1,
    )
    tangent1 = jnp.stack(
        [jnp.where(wrapped, t1x, x0), jnp.where(wrapped, t1y, y0), jnp.where(wrapped, t1z, z0)],
        axis=-1,
    )
    tol = 64.0 * _eps(dtype)
    valid = ~wrapped | (g.outside & (alpha >= -tol))
    return WrapSegmentPath(length, tangent0, tangent1, alpha, valid, ~g.outside)
