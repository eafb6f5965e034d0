"""Length Jacobians: the closed form -(r_B x u) and autodiff through the closed-form length.

For a taut shortest path the first-order change of length equals that of moving the body
with the leave point B held body-fixed (envelope theorem), so with the world-frame angular
velocity omega of the link, d length / dt = -(B x u) . omega (model.md section 4).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["jacobian_closed_form", "jacobian_closed_form_components", "hat", "jacobian_autodiff"]


def jacobian_closed_form(B_world: jax.Array, u_world: jax.Array) -> jax.Array:
    """Row of d length / d omega (3,): `-(B x u)`, B from the joint centre, u towards P."""
    return -jnp.cross(B_world, u_world)


def jacobian_closed_form_components(B_world, u_world):
    """`jacobian_closed_form` on triples of component arrays (each of any one shape):
    (-(B x u)_x, -(B x u)_y, -(B x u)_z), so that a batch fuses into elementwise loops."""
    (bx, by, bz), (ux, uy, uz) = B_world, u_world
    return (bz * uy - by * uz, bx * uz - bz * ux, by * ux - bx * uy)


def hat(v: jax.Array) -> jax.Array:
    """Skew matrix (3, 3) with hat(v) @ x = v x x."""
    z = jnp.zeros_like(v[0])
    return jnp.array([[z, -v[2], v[1]], [v[2], z, -v[0]], [-v[1], v[0], z]])


def jacobian_autodiff(robot, R: jax.Array, lam: jax.Array, w_state: jax.Array) -> jax.Array:
    """d length / d omega (m, 3) at one pose by forward-mode autodiff of the length.

    The pose is perturbed as `(I + hat(delta)) R`, whose derivative at delta = 0 is that of
    `expm(hat(delta)) R`; the discrete state (lam, w_state) is held fixed.

    Args:
        robot: the robot.
        R: (3, 3) link-to-world rotation.
        lam: (m,) wrap directions.
        w_state: (m,) wrap angles of the state (fix the branch), rad.
    """
    from wrapjax._src.rollout import pose_kinematics

    def lengths(delta):
        Rp = (jnp.eye(3, dtype=R.dtype) + hat(delta)) @ R
        return pose_kinematics(robot, Rp, lam, w_state).length

    return jax.jacfwd(lengths)(jnp.zeros(3, dtype=R.dtype))
