"""Statics of one pose: the structure matrix, the link's weight, and interference.

The cable i pulls the link at its leave point `B_i` along the unit vector `u_i` (towards the
base point `P_i`), so with tensions `T` (m,) the torque about the spherical joint is
`tau = W T` with the structure (wrench) matrix `W = [B_i x u_i]` (3, m) (model.md section
4). It is minus the transpose of the length Jacobian: `W = -J^T`.

Everything here is written for one pose and is pure: batch with `vmap`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.robot import Robot

__all__ = [
    "LinkWeight",
    "structure_matrix",
    "straight_structure_matrix",
    "external_torque",
    "straight_interference",
]


class LinkWeight(NamedTuple):
    """The link's own weight, a pytree (a NamedTuple is frozen).

    Units: `mass * gravity` is a force in the unit of the tensions (e.g. kg * m/s^2 = N) and
    the centre of mass is in the robot's length unit (e.g. cm), so the torque is in
    force x length (e.g. N cm), the unit of `W T`.

    Attributes:
        mass: () link mass (default 0: no external torque).
        com: (3,) centre of mass in the link frame {Oc}.
        gravity: (3,) gravity acceleration in the world frame {O}.
    """

    mass: Any = 0.0
    com: Any = (0.0, 0.0, 0.0)
    gravity: Any = (0.0, 0.0, -9.81)


def _check_weight(weight: LinkWeight) -> None:
    if not isinstance(weight, LinkWeight):
        raise TypeError(f"weight: expected a wrapjax.LinkWeight, got {type(weight).__name__}")
    for name, shape in (("mass", ()), ("com", (3,)), ("gravity", (3,))):
        val = getattr(weight, name)
        if isinstance(val, jax.core.Tracer):
            continue
        arr = np.asarray(val, dtype=np.float64)
        if arr.shape != shape:
            raise ValueError(f"weight.{name}: expected shape {shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"weight.{name}: non-finite value")
    mass = weight.mass
    if not isinstance(mass, jax.core.Tracer) and float(np.asarray(mass)) < 0:
        raise ValueError(f"weight.mass: must be >= 0, got {float(np.asarray(mass))}")


def external_torque(weight: LinkWeight, R: jax.Array) -> jax.Array:
    """Torque (3,) of the link's weight about the joint, world frame, at rotation `R` (3, 3).

    `tau_ext = (R com) x (mass gravity)`. Equilibrium with cable tensions reads
    `W T + tau_ext = 0`.
    """
    _check_weight(weight)
    dt = jnp.asarray(R).dtype
    com = jnp.asarray(weight.com, dtype=dt)
    g = jnp.asarray(weight.gravity, dtype=dt)
    return jnp.cross(R @ com, jnp.asarray(weight.mass, dtype=dt) * g)


def structure_matrix(out: Any) -> jax.Array:
    """Structure matrix `W = [B_i x u_i]` (3, m) of one pose.

    Args:
        out: a `RolloutOutput` slice of one pose (leave_point and direction of shape (m, 3)),
            e.g. `jax.tree_util.tree_map(lambda x: x[t], out)` or `pose_kinematics(...)`.

    Returns:
        (3, m) matrix mapping tensions (m,) to the torque about the joint (3,), world frame.
        Equal to `-out.jacobian.T`.
    """
    B = jnp.asarray(out.leave_point)
    u = jnp.asarray(out.direction)
    if B.ndim != 2 or B.shape[-1] != 3:
        raise ValueError(
            f"out.leave_point: expected one pose of shape (m, 3), got {B.shape}; "
            "slice the rollout output or vmap"
        )
    return jnp.cross(B, u).T


def straight_structure_matrix(robot: Robot, R: jax.Array) -> jax.Array:
    """Structure matrix (3, m) of the conventional model: straight cables from A_i to P_i.

    Args:
        robot: the robot.
        R: (3, 3) link-to-world rotation.
    """
    A = jnp.asarray(R, robot.P.dtype) @ robot.A_link.T  # (3, m)
    d = robot.P.T - A
    u = d / jnp.linalg.norm(d, axis=0, keepdims=True)
    return jnp.cross(A.T, u.T).T


def straight_interference(robot: Robot, R: jax.Array) -> jax.Array:
    """Per cable (m,) bool: the straight segment A_i P_i cuts the link (conventional model).

    The link is the cylinder of radius `a` about the link z-axis, infinite, or spanning
    z in [0, L] (link frame) when `robot.L` is set. The segment starts on the surface at A_i,
    so it enters the interior iff it starts inwards (in {O_i}: x < a); it is then inside the
    cylinder's cross-section for the segment parameters s in (0, min(s_exit, 1)) and cuts a
    finite link iff its height over that interval meets (0, L). A base point inside or on the
    cylinder (rho <= a) counts as interference.

    Args:
        robot: the robot.
        R: (3, 3) link-to-world rotation.
    """
    R = jnp.asarray(R, robot.P.dtype)
    p_link = robot.P @ R  # rows: R^T P_i
    A = robot.A_link
    d = p_link - A
    a = robot.a
    rho2 = p_link[:, 0] ** 2 + p_link[:, 1] ** 2
    radial = A[:, 0] * d[:, 0] + A[:, 1] * d[:, 1]  # a * (x_i - a) in {O_i}
    inward = radial < 0
    cuts = inward | (rho2 <= a * a)
    if robot.L is None:
        return cuts
    dxy2 = d[:, 0] ** 2 + d[:, 1] ** 2
    s_exit = jnp.where(dxy2 > 0, -2.0 * radial / jnp.where(dxy2 > 0, dxy2, 1.0), 1.0)
    s1 = jnp.clip(s_exit, 0.0, 1.0)
    z0 = A[:, 2]
    z1 = z0 + s1 * d[:, 2]
    lo, hi = jnp.minimum(z0, z1), jnp.maximum(z0, z1)
    L = robot.L
    meets = jnp.where(hi > lo, jnp.maximum(lo, 0.0) < jnp.minimum(hi, L), (z0 > 0) & (z0 < L))
    return (inward & meets) | (rho2 <= a * a)
