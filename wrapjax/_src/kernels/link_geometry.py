"""Geometry of one cable at one pose, in the cable frame {O_i} (model.md sections 1-3).

{O_i} is the link frame rotated about its z-axis by `rA` and raised by `h`, so that the
attachment point is `A_i = (a, 0, 0)`. The functions are elementwise over cables and poses,
written in components so that XLA fuses a whole batch into a few loops.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from wrapjax._src.numerics import atan2_fusible

__all__ = [
    "CableGeometry",
    "cable_points",
    "cable_geometry",
    "to_world_components",
    "to_link_components",
    "rotate_stacked",
]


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
    # `atan2_fusible` (one reciprocal, read once): XLA fuses each angle into one loop with its
    # inputs; `atan2`'s quotient, read several times, split the geometry into a dozen loops.
    phi = atan2_fusible(y_s, x_s)
    beta = atan2_fusible(t, jnp.broadcast_to(a, jnp.shape(t)))
    return CableGeometry(x, y, z, rho, t, phi, beta, outside)


def to_link_components(v_i, rA: jax.Array, h: jax.Array, point: bool):
    """Maps points (`point=True`) or directions from {O_i} to the link frame, in components.

    `v_i` is a triple of (..., m) arrays, rA and h (m,). Returns the triple (each (..., m)).
    """
    shape = jnp.shape(v_i[0])
    c, s = _broadcast_cos_sin(rA, shape)
    lift = jnp.broadcast_to(h, shape) if point else 0.0
    return (c * v_i[0] - s * v_i[1], s * v_i[0] + c * v_i[1], v_i[2] + lift)


def to_world_components(v_i, rA: jax.Array, h: jax.Array, R: jax.Array, point: bool):
    """Maps points (`point=True`) or directions from {O_i} to the world frame, in components.

    `v_i` is a triple of (..., m) arrays, R (..., 3, 3), rA and h (m,).

    Returns the triple of world-frame components, each (..., m).
    """
    v_link = to_link_components(v_i, rA, h, point)
    R = R[..., None, :, :]
    return tuple(
        R[..., j, 0] * v_link[0] + R[..., j, 1] * v_link[1] + R[..., j, 2] * v_link[2]
        for j in range(3)
    )


def rotate_stacked(v_link, R: jax.Array) -> jax.Array:
    """R v for a triple `v_link` of link-frame components (..., m): the world-frame vectors
    (..., m, 3), stacked.

    The same arithmetic as `to_world_components` per component, written as one elementwise
    expression over the (..., m, 3) result (each component broadcast along the last axis, R's
    rows along the cables), so that XLA writes the stacked array in one loop with no
    concatenation.
    """
    Rc = [R[..., None, :, j] for j in range(3)]  # (..., 1, 3): column j of R
    v = [c[..., None] for c in v_link]  # (..., m, 1)
    return Rc[0] * v[0] + Rc[1] * v[1] + Rc[2] * v[2]
