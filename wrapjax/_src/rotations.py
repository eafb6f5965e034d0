"""Rotation helpers: elementary rotations, ZYX Euler angles, checks and geodesic sub-steps.

All rotations are link-to-world matrices `R` with `p_world = R @ p_link`.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "rot_x",
    "rot_y",
    "rot_z",
    "euler_zyx_deg",
    "validate_rotations",
    "matrix_to_quat",
    "quat_to_matrix",
    "interpolate_rotations",
]


def _rot(theta_rad: Any, i: int, j: int) -> jax.Array:
    theta = jnp.asarray(theta_rad)
    c, s = jnp.cos(theta), jnp.sin(theta)
    one, zero = jnp.ones_like(c), jnp.zeros_like(c)
    rows = [[one, zero, zero], [zero, one, zero], [zero, zero, one]]
    rows[i][i], rows[i][j], rows[j][i], rows[j][j] = c, -s, s, c
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def rot_x(theta_rad: Any) -> jax.Array:
    """Rotation about x by `theta_rad` (any batch shape (...,) -> (..., 3, 3))."""
    return _rot(theta_rad, 1, 2)


def rot_y(theta_rad: Any) -> jax.Array:
    """Rotation about y by `theta_rad` (any batch shape (...,) -> (..., 3, 3))."""
    return _rot(theta_rad, 2, 0)


def rot_z(theta_rad: Any) -> jax.Array:
    """Rotation about z by `theta_rad` (any batch shape (...,) -> (..., 3, 3))."""
    return _rot(theta_rad, 0, 1)


def euler_zyx_deg(angles_deg: Any) -> jax.Array:
    """`R = Rz(yaw) Ry(pitch) Rx(roll)` from ZYX Euler angles in degrees.

    Args:
        angles_deg: (..., 3) columns (yaw about z, pitch about y, roll about x), degrees.

    Returns:
        (..., 3, 3) link-to-world rotations.
    """
    ang = jnp.deg2rad(jnp.asarray(angles_deg))
    return rot_z(ang[..., 0]) @ rot_y(ang[..., 1]) @ rot_x(ang[..., 2])


def validate_rotations(R: Any, name: str = "R", tol: float | None = None) -> None:
    """Raises ValueError unless `R` is a (T, 3, 3) stack of proper rotations.

    Only shapes are checked when `R` is a tracer; values are checked when concrete.

    Args:
        R: (T, 3, 3) link-to-world rotations.
        name: field name used in the message.
        tol: max |R^T R - I| and |det R - 1| (default 1e-6 for float64, 1e-4 otherwise).
    """
    shape = np.shape(R)
    if len(shape) != 3 or shape[1:] != (3, 3) or shape[0] < 1:
        raise ValueError(f"{name}: expected shape (T, 3, 3) with T >= 1, got {shape}")
    if isinstance(R, jax.core.Tracer):
        return
    Rn = np.asarray(R)
    if tol is None:
        tol = 1e-6 if Rn.dtype == np.float64 else 1e-4
    Rn = Rn.astype(np.float64)
    if not np.all(np.isfinite(Rn)):
        t = int(np.argwhere(~np.isfinite(Rn))[0][0])
        raise ValueError(f"{name}[{t}]: non-finite entries")
    err = np.abs(np.einsum("tji,tjk->tik", Rn, Rn) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(Rn)
    bad = np.nonzero((err > tol) | (np.abs(det - 1.0) > tol))[0]
    if bad.size:
        t = int(bad[0])
        raise ValueError(
            f"{name}[{t}]: not a proper rotation (max |R^T R - I| = {err[t]:.3g}, "
            f"det = {det[t]:.6g}; tolerance {tol:g})"
        )


def matrix_to_quat(R: jax.Array) -> jax.Array:
    """Unit quaternion (w, x, y, z) of a rotation matrix, branch-free (Shepperd's method).

    Args:
        R: (..., 3, 3) rotations.

    Returns:
        (..., 4) unit quaternions.
    """
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cands = jnp.stack(
        [
            jnp.stack(
                [
                    1 + tr,
                    R[..., 2, 1] - R[..., 1, 2],
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 1, 0] - R[..., 0, 1],
                ],
                -1,
            ),
            jnp.stack(
                [
                    R[..., 2, 1] - R[..., 1, 2],
                    1 + m00 - m11 - m22,
                    R[..., 0, 1] + R[..., 1, 0],
                    R[..., 0, 2] + R[..., 2, 0],
                ],
                -1,
            ),
            jnp.stack(
                [
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 0, 1] + R[..., 1, 0],
                    1 - m00 + m11 - m22,
                    R[..., 1, 2] + R[..., 2, 1],
                ],
                -1,
            ),
            jnp.stack(
                [
                    R[..., 1, 0] - R[..., 0, 1],
                    R[..., 0, 2] + R[..., 2, 0],
                    R[..., 1, 2] + R[..., 2, 1],
                    1 - m00 - m11 + m22,
                ],
                -1,
            ),
        ],
        axis=-2,
    )
    diag = jnp.stack([tr, m00, m11, m22], axis=-1)
    best = jnp.argmax(diag, axis=-1)
    q = jnp.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return q * jnp.where(q[..., :1] < 0, -1.0, 1.0)


def quat_to_matrix(q: jax.Array) -> jax.Array:
    """Rotation matrix (..., 3, 3) of a (not necessarily unit) quaternion (w, x, y, z) (..., 4)."""
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def interpolate_rotations(R: jax.Array, substeps: int) -> jax.Array:
    """Inserts `substeps - 1` rotations between consecutive samples, along the shortest rotation.

    Uses normalised linear interpolation of quaternions in the same hemisphere, which stays on
    the geodesic (the shortest rotation) between the two samples.

    Args:
        R: (T, 3, 3) rotations.
        substeps: >= 1 sub-steps per interval (static).

    Returns:
        ((T - 1) * substeps + 1, 3, 3) rotations; entry `t * substeps` is `R[t]`.
    """
    if substeps == 1 or R.shape[0] == 1:
        return R
    q = matrix_to_quat(R)
    q0, q1 = q[:-1], q[1:]
    q1 = q1 * jnp.where(jnp.sum(q0 * q1, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    s = (jnp.arange(substeps, dtype=R.dtype) / substeps)[None, :, None]
    qi = (1 - s) * q0[:, None, :] + s * q1[:, None, :]
    Ri = quat_to_matrix(qi.reshape(-1, 4))
    return jnp.concatenate([Ri, R[-1:]], axis=0)
