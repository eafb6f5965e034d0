"""Forward kinematics of a `Model` from qpos, with MuJoCo's conventions (mj_kinematics).

Body `i`'s frame is its parent's composed with the fixed offset (body_pos, body_quat), then with
the body's joints in order: a slide moves along its world axis by q - qpos0; a hinge rotates by
q - qpos0 about its axis through its anchor `jnt_pos` (child frame); a ball rotates by its
(normalised) quaternion about the anchor; a free joint sets the world position and orientation
from qpos directly. Sites and wrap surfaces are fixed frames in their bodies.

`integrate_pos` is MuJoCo's mj_integratePos (q (+) v for a tangent v of size nv); derivatives of
any function f(q (+) v) at v = 0 are w.r.t. MuJoCo's qvel.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from wrapjax._src.tree.model import Model

__all__ = [
    "BodyPoses",
    "body_poses",
    "integrate_pos",
    "quat_mul",
    "quat_to_mat",
    "site_positions",
    "surface_frames",
]


class BodyPoses(NamedTuple):
    """World poses of every body (row 0: the world).

    Attributes:
        xpos: (..., nbody, 3) body origins, world frame.
        xmat: (..., nbody, 3, 3) body-to-world rotations.
    """

    xpos: jax.Array
    xmat: jax.Array


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product a * b of quaternions (w, x, y, z), (..., 4)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_to_mat(q: jax.Array) -> jax.Array:
    """Rotation matrix (..., 3, 3) of a unit quaternion (w, x, y, z) (..., 4) (mju_quat2Mat)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    return jnp.stack(
        [
            jnp.stack([ww + xx - yy - zz, 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), ww - xx + yy - zz, 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), ww - xx - yy + zz], -1),
        ],
        axis=-2,
    )


def _normalize4(q: jax.Array) -> jax.Array:
    """q / |q| with the identity for |q| = 0 (MuJoCo's mju_normalize4), finite gradients."""
    sq = jnp.sum(q * q, axis=-1, keepdims=True)
    ok = sq > 0
    unit = jnp.zeros_like(q).at[..., 0].set(1.0)
    return jnp.where(ok, q / jnp.sqrt(jnp.where(ok, sq, 1.0)), unit)


def _axis_angle_quat(axis: jax.Array, angle_rad: jax.Array) -> jax.Array:
    half = 0.5 * angle_rad
    return jnp.concatenate([jnp.cos(half)[..., None], axis * jnp.sin(half)[..., None]], axis=-1)


def _rotvec_quat(v: jax.Array) -> jax.Array:
    """Quaternion of the rotation vector v (..., 3) (angle |v| about v / |v|), smooth at 0."""
    h = 0.5 * v
    th2 = jnp.sum(h * h, axis=-1)
    small = th2 < 1e-8
    th = jnp.sqrt(jnp.where(small, 1.0, th2))
    sinc = jnp.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, jnp.sin(th) / th)
    cos = jnp.where(small, 1.0 - th2 / 2.0 + th2 * th2 / 24.0, jnp.cos(th))
    return jnp.concatenate([cos[..., None], h * sinc[..., None]], axis=-1)


def body_poses(model: Model, q: jax.Array) -> BodyPoses:
    """World pose of every body at configuration `q` (mj_kinematics).

    Args:
        model: the model.
        q: (nq,) qpos (hinge rad, slide length, ball/free quaternions (w, x, y, z)).

    Returns:
        `BodyPoses` with (nbody, 3) `xpos` and (nbody, 3, 3) `xmat`.
    """
    q = jnp.asarray(q)
    if q.shape != (model.nq,):
        raise ValueError(f"q: expected shape ({model.nq},), got {q.shape}")
    xquat, xpos = _body_quats(model, q)
    return BodyPoses(jnp.stack(xpos), quat_to_mat(jnp.stack(xquat)))


def _body_quats(model: Model, q: jax.Array):
    dtype = model.body_pos.dtype
    xpos = [jnp.zeros(3, dtype)]
    xquat = [jnp.array([1.0, 0.0, 0.0, 0.0], dtype)]
    xmat = [jnp.eye(3, dtype=dtype)]
    qadr = model.jnt_qposadr
    joints_of: dict[int, list[int]] = {}
    for j, b in enumerate(model.jnt_body):
        joints_of.setdefault(b, []).append(j)
    for i in range(1, model.nbody):
        jnts = joints_of.get(i, [])
        if len(jnts) == 1 and model.jnt_type[jnts[0]] == "free":
            a = qadr[jnts[0]]
            pos = q[a : a + 3]
            quat = _normalize4(q[a + 3 : a + 7])
        else:
            pid = model.body_parent[i]
            if pid:
                pos = xmat[pid] @ model.body_pos[i] + xpos[pid]
                quat = quat_mul(xquat[pid], model.body_quat[i])
            else:
                pos = model.body_pos[i]
                quat = model.body_quat[i]
            for j in jnts:
                jt, a = model.jnt_type[j], qadr[j]
                R = quat_to_mat(quat)
                anchor = R @ model.jnt_pos[j] + pos
                if jt == "slide":
                    pos = pos + (R @ model.jnt_axis[j]) * (q[a] - model.qpos0[a])
                else:
                    if jt == "ball":
                        qloc = _normalize4(q[a : a + 4])
                    else:
                        qloc = _axis_angle_quat(model.jnt_axis[j], q[a] - model.qpos0[a])
                    quat = quat_mul(quat, qloc)
                    pos = anchor - quat_to_mat(quat) @ model.jnt_pos[j]
        quat = _normalize4(quat)
        xpos.append(pos)
        xquat.append(quat)
        xmat.append(quat_to_mat(quat))
    return xquat, xpos


def site_positions(model: Model, poses: BodyPoses) -> jax.Array:
    """(nsite, 3) world positions of the sites."""
    b = jnp.asarray(model.site_body, dtype=jnp.int32)
    if model.nsite == 0:
        return jnp.zeros((0, 3), poses.xpos.dtype)
    return poses.xpos[b] + jnp.einsum("sij,sj->si", poses.xmat[b], model.site_pos)


def surface_frames(model: Model, poses: BodyPoses) -> tuple[jax.Array, jax.Array]:
    """World frames of the wrap surfaces: (nsurf, 3) centres and (nsurf, 3, 3) rotations."""
    n = len(model.wrap_body)
    if n == 0:
        dt = poses.xpos.dtype
        return jnp.zeros((0, 3), dt), jnp.zeros((0, 3, 3), dt)
    b = jnp.asarray(model.wrap_body, dtype=jnp.int32)
    pos = poses.xpos[b] + jnp.einsum("sij,sj->si", poses.xmat[b], model.wrap_pos)
    mat = jnp.einsum("sij,sjk->sik", poses.xmat[b], quat_to_mat(model.wrap_quat))
    return pos, mat


def integrate_pos(model: Model, q: jax.Array, v: jax.Array) -> jax.Array:
    """q (+) v as MuJoCo's mj_integratePos with unit time step.

    Hinge/slide: q + v. Ball: quat * exp(v) (v the angular displacement in the child frame).
    Free: position + v[:3] (world), quat * exp(v[3:]) (local). Smooth at v = 0.

    Args:
        model: the model.
        q: (nq,) qpos.
        v: (nv,) tangent displacement.

    Returns:
        (nq,) qpos.
    """
    parts = []
    for j, jt in enumerate(model.jnt_type):
        a, d = model.jnt_qposadr[j], model.jnt_dofadr[j]
        if jt in ("hinge", "slide"):
            parts.append(q[a : a + 1] + v[d : d + 1])
        elif jt == "ball":
            parts.append(quat_mul(_normalize4(q[a : a + 4]), _rotvec_quat(v[d : d + 3])))
        else:
            parts.append(q[a : a + 3] + v[d : d + 3])
            parts.append(quat_mul(_normalize4(q[a + 3 : a + 7]), _rotvec_quat(v[d + 3 : d + 6])))
    if not parts:
        return q
    return jnp.concatenate(parts)
