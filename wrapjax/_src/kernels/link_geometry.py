"""Geometry of one cable at one pose, in the cable frame {O_i} (model.md sections 1-3).

{O_i} is the link frame rotated about its z-axis by `rA` and raised by `h`, so that the
attachment point is `A_i = (a, 0, 0)`. The functions are elementwise over cables and poses,
written in components so that XLA fuses a whole batch into a few loops.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "CableGeometry",
    "cable_points",
    "cable_geometry",
    "to_world_components",
    "atan2",
    "acos",
]

# atan on [-0.66, 0.66] as x + x^3 P(x^2) / Q(x^2) (Cephes `atan`, relative error ~1e-16), and
# the float32 polynomial on [-tan(pi/8), tan(pi/8)] (Cephes `atanf`, relative error ~2e-7).
_ATAN_P64 = (
    -8.750608600031904122785e-1,
    -1.615753718733365076637e1,
    -7.500855792314704667340e1,
    -1.228866684490136173410e2,
    -6.485021904942025371773e1,
)
_ATAN_Q64 = (
    2.485846490142306297962e1,
    1.650270098316988542046e2,
    4.328810604912902668951e2,
    4.853903996359136964868e2,
    1.945506571482613964425e2,
)
_ATAN_P32 = (8.05374449538e-2, -1.38776856032e-1, 1.99777106478e-1, -3.33329491539e-1)
# pi/2 and pi/4 are not doubles: the remainders of their nearest doubles.
_PIO2_LO = 6.123233995736765886130e-17
_PIO4_LO = 0.5 * _PIO2_LO


@jax.custom_jvp
def atan2(y: jax.Array, x: jax.Array) -> jax.Array:
    """`jnp.arctan2(y, x)` in (-pi, pi] (rad) written in arithmetic, elementwise, any shape.

    XLA on CPU calls the scalar C library for atan2 (some 25 ns an element, the rollout's hot
    spot); this version is a rational (float64) or polynomial (float32) approximation after
    octant reduction, so it vectorises (~1 ns an element). Accuracy: a few units in the last
    place of the result (max |error| ~4e-16 rad in float64, ~2e-7 rad in float32), the same
    signs and branch cut as `arctan2` (atan2(+-0, x < 0) = +-pi); atan2(+-0, +-0) = +-0.

    Derivatives are the closed form d atan2 = (x dy - y dx) / (x^2 + y^2) (a custom JVP: the
    approximation's own derivative would be wrong where x or y is exactly 0, through |.|).

    Args:
        y, x: arrays of one floating dtype (broadcastable).

    Returns:
        The angle of (x, y), rad.
    """
    y, x = jnp.asarray(y), jnp.asarray(x)
    dtype = jnp.result_type(y, x)
    ax, ay = jnp.abs(x), jnp.abs(y)
    swap = ay > ax
    num = jnp.minimum(ax, ay)
    den = jnp.maximum(ax, ay)
    f64 = dtype == jnp.float64
    # Reduce num / den in [0, 1] with atan(t) = pi/4 + atan((t - 1) / (t + 1)) above the cut.
    big = num > (0.66 if f64 else 0.41421356237309503) * den
    u = jnp.where(big, num - den, num) / jnp.where(big, num + den, jnp.where(den > 0, den, 1.0))
    z = u * u
    if f64:
        p = _ATAN_P64[0]
        for c in _ATAN_P64[1:]:
            p = p * z + c
        q = z + _ATAN_Q64[0]
        for c in _ATAN_Q64[1:]:
            q = q * z + c
        r = u + u * (z * p / q)
        r = jnp.where(big, (0.25 * math.pi + _PIO4_LO) + r, r)
        r = jnp.where(swap, (0.5 * math.pi - r) + _PIO2_LO, r)
        r = jnp.where(x < 0, (math.pi - r) + 2.0 * _PIO2_LO, r)
    else:
        p = _ATAN_P32[0]
        for c in _ATAN_P32[1:]:
            p = p * z + c
        r = u + u * (z * p)
        r = jnp.where(big, np.float32(0.25 * math.pi) + r, r)
        r = jnp.where(swap, np.float32(0.5 * math.pi) - r, r)
        r = jnp.where(x < 0, np.float32(math.pi) - r, r)
    return jnp.where(jnp.signbit(y), -r, r).astype(dtype)


@atan2.defjvp
def _atan2_jvp(primals, tangents):
    y, x = primals
    dy, dx = tangents
    r2 = x * x + y * y
    return atan2(y, x), (x * dy - y * dx) / r2


def acos(c: jax.Array) -> jax.Array:
    """`jnp.arccos(c)` for c in [-1, 1] (rad, in [0, pi]) as 2 atan2(sqrt(1 - c), sqrt(1 + c)),
    vectorised like `atan2` (accurate near c = +-1, where 1 -+ c is exact)."""
    return 2.0 * atan2(jnp.sqrt(1.0 - c), jnp.sqrt(1.0 + c))


class CableGeometry(NamedTuple):
    """The base point seen from the cable frame {O_i}.

    Attributes:
        x, y, z: coordinates of P_i in {O_i}.
        rho: distance of P_i from the link axis (guarded: 2a where invalid).
        t: tangent length sqrt(rho^2 - a^2) in the cross-section (0 where invalid).
        phi: atan2(y, x), rad, in (-pi, pi]: angle of P_i seen from the axis, from A_i.
        beta: acos(a / rho) = atan2(t, a), rad, half-angle of the tangent cone.
        outside: rho > a (the base point is outside the cylinder; else no tangent exists).
    """

    x: jax.Array
    y: jax.Array
    z: jax.Array
    rho: jax.Array
    t: jax.Array
    phi: jax.Array
    beta: jax.Array
    outside: jax.Array


def cable_points(
    P_world: jax.Array, rA: jax.Array, h: jax.Array, R: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Every cable's base point in its frame {O_i}, p_i = Rz(rA)^T (R^T P - h e_z), in components.

    Args:
        P_world: (m, 3) base points; rA, h: (m,).
        R: (..., 3, 3) link-to-world rotations.

    Returns:
        (x, y, z), each (..., m): the base points in the cable frames. Written out in
        components (no small matrix products, no (..., 3) minor axis), so that XLA fuses the
        whole geometry into a few elementwise loops.
    """
    # Each parameter is broadcast once: its reverse-mode cotangent is then one reduction over
    # the poses rather than one per use (fewer, larger loops in the gradient).
    shape = R.shape[:-2] + (P_world.shape[0],)
    P = [jnp.broadcast_to(P_world[:, k], shape) for k in range(3)]
    R = R[..., None, :, :]
    p_link = [R[..., 0, j] * P[0] + R[..., 1, j] * P[1] + R[..., 2, j] * P[2] for j in range(3)]
    c, s = _broadcast_cos_sin(rA, shape)
    return c * p_link[0] + s * p_link[1], -s * p_link[0] + c * p_link[1], p_link[2] - h


def _broadcast_cos_sin(rA: jax.Array, shape: tuple) -> tuple[jax.Array, jax.Array]:
    return jnp.broadcast_to(jnp.cos(rA), shape), jnp.broadcast_to(jnp.sin(rA), shape)


def cable_geometry(p_i: jax.Array, a: jax.Array) -> CableGeometry:
    """Tangent geometry of one cable from its base point `p_i` (3,) in {O_i}.

    `p_i` may also be a triple `(x, y, z)` of arrays of any one shape (elementwise).

    Branch-free, with the double-`where` guard: where the base point is inside or on the
    cylinder the square roots and the angle are evaluated at safe stand-in values, so that
    values and gradients stay finite (the sample is flagged by `outside`).
    """
    x, y, z = p_i[0], p_i[1], p_i[2]
    rho2 = x * x + y * y
    a2 = a * a
    outside = rho2 > a2
    rho2_s = jnp.where(outside, rho2, 4.0 * a2)
    x_s = jnp.where(outside, x, 2.0 * a)
    y_s = jnp.where(outside, y, 0.0)
    rho = jnp.sqrt(rho2_s)
    t = jnp.sqrt(rho2_s - a2)
    phi = atan2(y_s, x_s)
    beta = atan2(t, jnp.broadcast_to(a, jnp.shape(t)))
    return CableGeometry(x, y, z, rho, t, phi, beta, outside)


def to_world_components(v_i, rA: jax.Array, h: jax.Array, R: jax.Array, point: bool):
    """Maps points (`point=True`) or directions from {O_i} to the world frame, in components.

    `v_i` is a triple of (..., m) arrays, R (..., 3, 3), rA and h (m,).

    Returns the triple of world-frame components, each (..., m).
    """
    shape = jnp.shape(v_i[0])
    c, s = _broadcast_cos_sin(rA, shape)
    lift = jnp.broadcast_to(h, shape) if point else 0.0
    v_link = (c * v_i[0] - s * v_i[1], s * v_i[0] + c * v_i[1], v_i[2] + lift)
    R = R[..., None, :, :]
    return tuple(
        R[..., j, 0] * v_link[0] + R[..., j, 1] * v_link[1] + R[..., j, 2] * v_link[2]
        for j in range(3)
    )
