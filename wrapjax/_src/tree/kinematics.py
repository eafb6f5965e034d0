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
import numpy as np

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


def matvec(R: jax.Array, v: jax.Array) -> jax.Array:
    """R v for (..., 3, 3) R and (..., 3) v (elementwise products: no dot_general, which keeps
    nested vmap/jacfwd of tiny 3x3 products cheap and robust)."""
    return jnp.sum(R * v[..., None, :], axis=-1)


def matTvec(R: jax.Array, v: jax.Array) -> jax.Array:
    """R^T v for (..., 3, 3) R and (..., 3) v."""
    return jnp.sum(R * v[..., :, None], axis=-2)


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

    Vectorised: every joint's transform is computed at once (per joint type), composed per body
    in joint order (one step per joint slot), then composed down the tree by pointer jumping
    (log2 of the depth steps). Each joint acts in the frame reached so far: a hinge/ball
    rotates about its anchor `jnt_pos` ((jnt_pos - R jnt_pos, R)), a slide translates along
    its axis; MuJoCo's sequential update in mj_kinematics is the same composition.

    Args:
        model: the model.
        q: (nq,) qpos (hinge rad, slide length, ball/free quaternions (w, x, y, z)).

    Returns:
        `BodyPoses` with (nbody, 3) `xpos` and (nbody, 3, 3) `xmat`.
    """
    q = jnp.asarray(q)
    if q.shape != (model.nq,):
        raise ValueError(f"q: expected shape ({model.nq},), got {q.shape}")
    xpos, xquat = _world_transforms(model, q)
    return BodyPoses(xpos, quat_to_mat(xquat))


def _compose(p1, q1, p2, q2):
    """(p1, q1) o (p2, q2) for rigid transforms with positions (..., 3), quaternions (..., 4)."""
    return p1 + matvec(quat_to_mat(q1), p2), quat_mul(q1, q2)


def _plan(model: Model):
    """Static index plan: joint groups, per-body joint slots, tree levels (numpy)."""
    jt = model.jnt_type
    qadr = np.asarray(model.jnt_qposadr, dtype=np.int64)
    joints_of: dict[int, list[int]] = {}
    for j, b in enumerate(model.jnt_body):
        joints_of.setdefault(b, []).append(j)
    free_body = {b for b, js in joints_of.items() if len(js) == 1 and jt[js[0]] == "free"}
    nslot = max([len(js) for b, js in joints_of.items() if b not in free_body], default=0)
    # slots[k, b] = joint index of body b's k-th joint, or njnt (identity) where none.
    slots = np.full((nslot, model.nbody), model.njnt, dtype=np.int64)
    for b, js in joints_of.items():
        if b not in free_body:
            slots[: len(js), b] = js
    parent = list(model.body_parent)
    for b in free_body:
        parent[b] = 0
    return jt, qadr, sorted(free_body), joints_of, slots, np.asarray(parent)


def _world_transforms(model: Model, q: jax.Array):
    jt, qadr, free_body, joints_of, slots, parent = _plan(model)
    dt = model.body_pos.dtype
    njnt = model.njnt
    # Every joint's transform in the frame reached before it (identity row at index njnt).
    jp = jnp.zeros((njnt + 1, 3), dt)
    jq = jnp.zeros((njnt + 1, 4), dt).at[:, 0].set(1.0)
    for kind in ("hinge", "slide", "ball"):
        idx = np.asarray([j for j in range(njnt) if jt[j] == kind], dtype=np.int64)
        if idx.size == 0:
            continue
        a = qadr[idx]
        if kind == "slide":
            jp = jp.at[idx].set(model.jnt_axis[idx] * (q[a] - model.qpos0[a])[:, None])
            continue
        if kind == "hinge":
            rot = _axis_angle_quat(model.jnt_axis[idx], q[a] - model.qpos0[a])
        else:
            rot = _normalize4(q[a[:, None] + np.arange(4)])
        anchor = model.jnt_pos[idx]
        jp = jp.at[idx].set(anchor - matvec(quat_to_mat(rot), anchor))
        jq = jq.at[idx].set(rot)
    # Local transforms: body offset, then the body's joints in order.
    lp, lq = model.body_pos, model.body_quat
    for k in range(slots.shape[0]):
        lp, lq = _compose(lp, lq, jp[slots[k]], jq[slots[k]])
    if free_body:
        fb = np.asarray(free_body, dtype=np.int64)
        a = qadr[[joints_of[b][0] for b in free_body]]
        lp = lp.at[fb].set(q[a[:, None] + np.arange(3)])
        lq = lq.at[fb].set(_normalize4(q[a[:, None] + 3 + np.arange(4)]))
    # Down the tree by pointer jumping: with A[b] the transform from body b to its ancestor
    # anc[b], A[b] <- A[anc[b]] o A[b] and anc[b] <- anc[anc[b]] until every anc is the world
    # (ceil(log2(depth)) steps over all bodies at once). Row 0, the world, is the identity.
    xpos = lp.at[0].set(0.0)
    xquat = lq.at[0].set(jnp.asarray([1.0, 0.0, 0.0, 0.0], dt))
    anc = parent.copy()
    anc[0] = 0
    while np.any(anc != 0):
        xpos, xquat = _compose(xpos[anc], xquat[anc], xpos, xquat)
        xquat = _normalize4(xquat)
        anc = anc[anc]
    return xpos, xquat


def site_positions(model: Model, poses: BodyPoses) -> jax.Array:
    """(nsite, 3) world positions of the sites."""
    b = jnp.asarray(model.site_body, dtype=jnp.int32)
    if model.nsite == 0:
        return jnp.zeros((0, 3), poses.xpos.dtype)
    return poses.xpos[b] + matvec(poses.xmat[b], model.site_pos)


def surface_frames(model: Model, poses: BodyPoses) -> tuple[jax.Array, jax.Array]:
    """World frames of the wrap surfaces: (nsurf, 3) centres and (nsurf, 3, 3) rotations."""
    n = len(model.wrap_body)
    if n == 0:
        dt = poses.xpos.dtype
        return jnp.zeros((0, 3), dt), jnp.zeros((0, 3, 3), dt)
    b = jnp.asarray(model.wrap_body, dtype=jnp.int32)
    pos = poses.xpos[b] + matvec(poses.xmat[b], model.wrap_pos)
    mat = jnp.sum(
        poses.xmat[b][..., :, :, None] * quat_to_mat(model.wrap_quat)[..., None, :, :], axis=-2
    )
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
    jt = model.jnt_type
    qadr = np.asarray(model.jnt_qposadr, dtype=np.int64)
    dadr = np.asarray(model.jnt_dofadr, dtype=np.int64)

    def sel(*kinds):
        return np.asarray([j for j in range(model.njnt) if jt[j] in kinds], dtype=np.int64)

    out = q
    one = sel("hinge", "slide")
    if one.size:
        out = out.at[qadr[one]].add(v[dadr[one]])
    free = sel("free")
    if free.size:
        out = out.at[qadr[free][:, None] + np.arange(3)].add(v[dadr[free][:, None] + np.arange(3)])
    for idx, qo, do in ((sel("ball"), 0, 0), (free, 3, 3)):
        if idx.size:
            qi = qadr[idx][:, None] + qo + np.arange(4)
            dq = _rotvec_quat(v[dadr[idx][:, None] + do + np.arange(3)])
            out = out.at[qi].set(quat_mul(_normalize4(q[qi]), dq))
    return out
