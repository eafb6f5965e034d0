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
    return _body_poses(model, q)


@jax.jit
def _body_poses(model: Model, q: jax.Array) -> BodyPoses:
    # Module-level: compiled once per model structure and shape, reused by direct calls.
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


# --------------------------------------------------------------------------------------------
# Moving frames (the fast path of the tendon kinematics, issue 9).
#
# Bodies without joints are rigidly attached to their nearest ancestor with joints (their
# *moving ancestor*, or the world): the static plan collapses every such chain, so that a
# configuration needs the world pose of the moving bodies only (the elbow model: 29 bodies, 2
# moving frames). Every site and wrap surface is expressed once in its moving frame (from the
# model's arrays, outside any batch), and the per-pose work is written per component (3-vectors
# as tuples of arrays, 3x3 matrices as tuples of rows), so that a vmapped batch is a few
# elementwise loops, without gathers or 3x3 dot products. Rotations are matrices (MuJoCo uses
# quaternions; the two agree to rounding).


class FramePlan(NamedTuple):
    """Static plan of the moving frames of a model (numpy / Python only).

    Attributes:
        moving: per body, its moving ancestor (itself when it has joints; 0 = the world).
        frames: the moving bodies, in body order (frame k + 1 is body frames[k]; 0 the world).
        frame_of: per body, the index of its moving frame (0 = world).
        parent_frame: per moving body, the frame its pose is composed on (0 for a free body).
        joints: per moving body, its joint indices in order.
        dofs: per frame (0 = world), the dof indices that move it (its own and its ancestors').
    """

    moving: tuple[int, ...]
    frames: tuple[int, ...]
    frame_of: tuple[int, ...]
    parent_frame: tuple[int, ...]
    joints: tuple[tuple[int, ...], ...]
    dofs: tuple[frozenset, ...]


_PLANS: dict = {}


def frame_plan(model: Model) -> FramePlan:
    """The `FramePlan` of the model's static structure (cached per structure)."""
    key = (model.body_parent, model.jnt_type, model.jnt_body)
    plan = _PLANS.get(key)
    if plan is not None:
        return plan
    joints_of: dict[int, list[int]] = {}
    for j, b in enumerate(model.jnt_body):
        joints_of.setdefault(b, []).append(j)
    moving = [0] * model.nbody
    for b in range(1, model.nbody):
        moving[b] = b if b in joints_of else moving[model.body_parent[b]]
    frames = tuple(sorted(joints_of))
    index = {0: 0, **{b: k + 1 for k, b in enumerate(frames)}}
    frame_of = tuple(index[moving[b]] for b in range(model.nbody))
    dadr = model.jnt_dofadr
    nv_of = {"free": 6, "ball": 3, "slide": 1, "hinge": 1}
    parent_frame, dofs = [], [frozenset()]
    for b in frames:
        js = joints_of[b]
        free = model.jnt_type[js[0]] == "free"
        pf = 0 if free else frame_of[model.body_parent[b]]
        own = {dadr[j] + i for j in js for i in range(nv_of[model.jnt_type[j]])}
        parent_frame.append(pf)
        dofs.append(frozenset(own | (set() if free else set(dofs[pf]))))
    plan = FramePlan(
        tuple(moving),
        frames,
        frame_of,
        tuple(parent_frame),
        tuple(tuple(joints_of[b]) for b in frames),
        tuple(dofs),
    )
    _PLANS[key] = plan
    return plan


def frame_closure(model: Model, frames) -> frozenset:
    """The frame indices `frames` (of `frame_plan(model)`) and every frame above them (their
    parent frames up to the world, 0)."""
    plan = frame_plan(model)
    out, todo = {0}, [int(f) for f in frames]
    while todo:
        f = todo.pop()
        if f not in out:
            out.add(f)
            todo.append(plan.parent_frame[f - 1])
    return frozenset(out)


def vec(a) -> tuple:
    """(..., 3) array -> tuple of its 3 components."""
    return (a[..., 0], a[..., 1], a[..., 2])


def mat(R) -> tuple:
    """(..., 3, 3) array -> tuple of its rows (tuples of components)."""
    return tuple((R[..., i, 0], R[..., i, 1], R[..., i, 2]) for i in range(3))


def v_add(a, b) -> tuple:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def v_sub(a, b) -> tuple:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def v_dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def v_cross(a, b) -> tuple:
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def m_vec(R, v) -> tuple:
    """R v (component tuples)."""
    return tuple(R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2] for i in range(3))


def m_tvec(R, v) -> tuple:
    """R^T v (component tuples)."""
    return tuple(R[0][i] * v[0] + R[1][i] * v[1] + R[2][i] * v[2] for i in range(3))


def m_mul(A, B) -> tuple:
    """A B (component tuples)."""
    return tuple(
        tuple(A[i][0] * B[0][j] + A[i][1] * B[1][j] + A[i][2] * B[2][j] for j in range(3))
        for i in range(3)
    )


class Frame(NamedTuple):
    """A rigid frame (position, rotation) as component tuples; `None` stands for the world."""

    p: tuple
    R: tuple


def frame_apply(F: Frame | None, x) -> tuple:
    """World coordinates of the point x (frame coordinates) of frame F."""
    return x if F is None else v_add(F.p, m_vec(F.R, x))


def frame_compose(F: Frame | None, G: Frame) -> Frame:
    """F o G (G expressed in F)."""
    return G if F is None else Frame(v_add(F.p, m_vec(F.R, G.p)), m_mul(F.R, G.R))


def body_offsets(model: Model) -> tuple[jax.Array, jax.Array]:
    """Every body's pose in its moving frame: (nbody, 3) positions, (nbody, 3, 3) rotations.

    Identity for a moving body (and the world); for a body without joints, the composition of
    the fixed offsets (body_pos, body_quat) from its moving ancestor down to it. Differentiable
    in the model's arrays; independent of the configuration.
    """
    plan = frame_plan(model)
    dt = model.body_pos.dtype
    Rb = quat_to_mat(model.body_quat)
    pos = [jnp.zeros(3, dt)] * model.nbody
    rot = [jnp.eye(3, dtype=dt)] * model.nbody
    for b in range(1, model.nbody):
        if plan.moving[b] == b:
            continue
        pb = model.body_parent[b]
        if plan.moving[pb] == pb:  # attached directly to the moving (or world) frame
            pos[b], rot[b] = model.body_pos[b], Rb[b]
        else:
            pos[b] = pos[pb] + rot[pb] @ model.body_pos[b]
            rot[b] = rot[pb] @ Rb[b]
    return jnp.stack(pos), jnp.stack(rot)


class MovingFrames(NamedTuple):
    """World poses of the moving frames and the world axes of the dofs at one configuration
    (component tuples, each component of the configuration's batch shape).

    Attributes:
        frames: per frame (0 = world, `None`), its world `Frame`.
        dof_kind: per dof, "rot" (rotation about `dof_axis` through `dof_anchor`) or "lin"
            (translation along `dof_axis`).
        dof_axis: per dof, its world unit axis (3-tuple).
        dof_anchor: per dof, a world point on its rotation axis (`None` for "lin").
    """

    frames: tuple
    dof_kind: tuple
    dof_axis: tuple
    dof_anchor: tuple


def _quat_mat_c(w, x, y, z):
    """mju_quat2Mat of a unit quaternion given by components (tuple of rows)."""
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    return (
        (ww + xx - yy - zz, 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), ww - xx + yy - zz, 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), ww - xx - yy + zz),
    )


def _normalize4_c(w, x, y, z):
    """Components of q / |q| for q = (w, x, y, z) given by components (identity for |q| = 0,
    MuJoCo's mju_normalize4), finite gradients."""
    sq = w * w + x * x + y * y + z * z
    ok = sq > 0
    n = jnp.sqrt(jnp.where(ok, sq, 1.0))
    return (
        jnp.where(ok, w / n, 1.0),
        jnp.where(ok, x / n, 0.0),
        jnp.where(ok, y / n, 0.0),
        jnp.where(ok, z / n, 0.0),
    )


def moving_frames(model: Model, q: jax.Array, store=None, only=None) -> MovingFrames:
    """World poses of the moving frames (`frame_plan`) and the dofs' world axes at q (nq,)
    (batch: vmap, or q (nq, *batch) with the batch axes last: every output component then has
    the batch shape; the tendon paths' batch-last evaluation uses this). MuJoCo's joint
    conventions as in `body_poses`; the dof axes are those of MuJoCo's qvel (ball: the body
    frame after the ball's rotation; free: world linear, then the body frame's angular axes
    about the body origin).

    `store`, if given, is applied to each hinge's (sin, cos) of its angle and to each moving
    frame as they are computed (the identity on values: `compiler.materialized` in the
    batch-last evaluation, so that every frame below reads them instead of recomputing them;
    with the frames stored too, myolegs' batch-last tendon graph compiles in 7 s, not 20 s).

    `only`, if given, is a set of frame indices closed under `FramePlan.parent_frame` (see
    `frame_closure`): only those frames and their joints' dofs are computed (the others, and
    their dofs' entries, are None; the computed ones are the same values)."""
    plan = frame_plan(model)
    off_p, off_R = body_offsets(model)
    dt = model.body_pos.dtype
    qadr, dadr = model.jnt_qposadr, model.jnt_dofadr
    Rb = quat_to_mat(model.body_quat)
    frames: list = [None]
    kinds: list = [None] * model.nv
    axes: list = [None] * model.nv
    anchors: list = [None] * model.nv
    one, zero = jnp.ones((), dt), jnp.zeros((), dt)
    for k, b in enumerate(plan.frames):
        js = plan.joints[k]
        if only is not None and k + 1 not in only:
            frames.append(None)
            continue
        if model.jnt_type[js[0]] == "free":
            a, d = qadr[js[0]], dadr[js[0]]
            p = (q[a], q[a + 1], q[a + 2])
            R = _quat_mat_c(*_normalize4_c(*(q[a + 3 + i] for i in range(4))))
            F = Frame(p, R)
            e = ((one, zero, zero), (zero, one, zero), (zero, zero, one))
            for i in range(3):
                kinds[d + i], axes[d + i] = "lin", e[i]
                kinds[d + 3 + i], axes[d + 3 + i] = "rot", tuple(R[r][i] for r in range(3))
                anchors[d + 3 + i] = p
            frames.append(F)
            continue
        pb = model.body_parent[b]
        # pre = (the parent's offset in its moving frame) o (body_pos, body_quat)
        pre = Frame(
            vec(off_p[pb] + off_R[pb] @ model.body_pos[b]),
            mat(off_R[pb] @ Rb[b]),
        )
        F = frame_compose(frames[plan.parent_frame[k]], pre)
        for j in js:
            t, a, d = model.jnt_type[j], qadr[j], dadr[j]
            if t == "slide":
                ax = vec(model.jnt_axis[j])
                dq = q[a] - model.qpos0[a]
                F = Frame(v_add(F.p, m_vec(F.R, tuple(c * dq for c in ax))), F.R)
                kinds[d], axes[d] = "lin", m_vec(F.R, ax)
                continue
            c = vec(model.jnt_pos[j])
            if t == "hinge":
                th = q[a] - model.qpos0[a]
                s, co = jnp.sin(th), jnp.cos(th)
                if store is not None:
                    s, co = store((s, co))
                ax = model.jnt_axis[j]
                K = jnp.stack(
                    [
                        jnp.stack([zero, -ax[2], ax[1]]),
                        jnp.stack([ax[2], zero, -ax[0]]),
                        jnp.stack([-ax[1], ax[0], zero]),
                    ]
                )
                K2 = K @ K
                Rj = tuple(
                    tuple(
                        (1.0 if r == cc else 0.0) + s * K[r, cc] + (1 - co) * K2[r, cc]
                        for cc in range(3)
                    )
                    for r in range(3)
                )
            else:  # ball
                Rj = _quat_mat_c(*_normalize4_c(*(q[a + i] for i in range(4))))
            # F o (c - Rj c, Rj): rotation about the anchor c
            F = Frame(v_add(F.p, m_vec(F.R, v_sub(c, m_vec(Rj, c)))), m_mul(F.R, Rj))
            anchor = frame_apply(F, c)
            if t == "hinge":
                kinds[d], axes[d], anchors[d] = "rot", m_vec(F.R, vec(model.jnt_axis[j])), anchor
            else:
                for i in range(3):
                    kinds[d + i], anchors[d + i] = "rot", anchor
                    axes[d + i] = tuple(F.R[r][i] for r in range(3))
        if store is not None:
            F = store(F)
        frames.append(F)
    return MovingFrames(tuple(frames), tuple(kinds), tuple(axes), tuple(anchors))


# --------------------------------------------------------------------------------------------
# Vectorised poses and dof axes (the gathered tendon evaluation of large models, issue 9): a
# graph whose size does not grow with the number of bodies or joints.


class PosesAndDofs(NamedTuple):
    """World poses of every body and the dofs' world axes at one configuration (arrays).

    Attributes:
        xpos: (nbody, 3) body origins, world frame.
        xmat: (nbody, 3, 3) body-to-world rotations.
        dof_axis: (nv, 3) world unit axis of each dof (MuJoCo's qvel convention, as
            `MovingFrames`).
        dof_anchor: (nv, 3) a world point on each rotation dof's axis (zeros for translations).
        dof_rot: (nv,) numpy bool, the dof is a rotation.
    """

    xpos: jax.Array
    xmat: jax.Array
    dof_axis: jax.Array
    dof_anchor: jax.Array
    dof_rot: np.ndarray


def poses_and_dofs(model: Model, q: jax.Array) -> PosesAndDofs:
    """`body_poses` plus the world axis and anchor of every dof at q (nq,), vectorised (the
    same conventions as `moving_frames`: a hinge's axis and anchor in the frame reached after
    its own rotation; a ball's three axes the columns of that frame; a free joint's world
    linear axes, then its body frame's columns about the body origin)."""
    q = jnp.asarray(q)
    xpos, xquat, partial = _world_transforms_partial(model, q)
    xmat = quat_to_mat(xquat)
    dt = model.body_pos.dtype
    nv, njnt = model.nv, model.njnt
    jt = model.jnt_type
    dadr = np.asarray(model.jnt_dofadr, dtype=np.int64)
    jb = np.asarray(model.jnt_body, dtype=np.int64)
    _, _, free_body, joints_of, slots, parent = _plan(model)
    # Candidate rows (axis, anchor) per dof, gathered into dof order by one static permutation
    # (no scatter: a vmapped scatter is slow on CPU).
    rows_a, rows_c, where, rot = [], [], np.zeros(nv, np.int64), np.zeros(nv, bool)
    n = 0
    nf = np.asarray([j for j in range(njnt) if jt[j] != "free"], dtype=np.int64)
    if nf.size:
        # The frame at each non-free joint: parent's world pose o (offset, joints up to it).
        slot = np.asarray([joints_of[jb[j]].index(j) for j in nf], dtype=np.int64)
        pp, pq = partial
        par = parent[jb[nf]]
        fp, fq = _compose(xpos[par], xquat[par], pp[slot, jb[nf]], pq[slot, jb[nf]])
        fR = quat_to_mat(_normalize4(fq))
        anc = fp + matvec(fR, model.jnt_pos[nf])
        ax = matvec(fR, model.jnt_axis[nf])
        cols = jnp.swapaxes(fR, -1, -2).reshape(-1, 3)  # row 3 i + k: column k of frame i
        rows_a += [ax, cols]
        rows_c += [anc, jnp.repeat(anc, 3, axis=0)]
        for i, j in enumerate(nf):
            d = dadr[j]
            if jt[j] == "ball":
                where[d : d + 3] = n + nf.size + 3 * i + np.arange(3)
                rot[d : d + 3] = True
            else:
                where[d] = n + i
                rot[d] = jt[j] == "hinge"
        n += 4 * nf.size
    if free_body:
        fb = np.asarray(free_body, dtype=np.int64)
        rows_a += [jnp.eye(3, dtype=dt), jnp.swapaxes(xmat[fb], -1, -2).reshape(-1, 3)]
        rows_c += [jnp.zeros((3, 3), dt), jnp.repeat(xpos[fb], 3, axis=0)]
        for i, b in enumerate(free_body):
            d = dadr[joints_of[b][0]]
            where[d : d + 3] = n + np.arange(3)
            where[d + 3 : d + 6] = n + 3 + 3 * i + np.arange(3)
            rot[d + 3 : d + 6] = True
    if nv:
        axis = jnp.concatenate(rows_a)[where]
        anchor = jnp.where(jnp.asarray(rot)[:, None], jnp.concatenate(rows_c)[where], 0.0)
    else:
        axis = anchor = jnp.zeros((0, 3), dt)
    return PosesAndDofs(xpos, xmat, axis, anchor, rot)


def _world_transforms_partial(model: Model, q: jax.Array):
    """`_world_transforms` plus, per joint slot k, every body's local transform up to and
    including its k-th joint: ((nslot, nbody, 3), (nslot, nbody, 4))."""
    jt, qadr, free_body, joints_of, slots, parent = _plan(model)
    dt = model.body_pos.dtype
    njnt = model.njnt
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
    lp, lq = model.body_pos, model.body_quat
    pps, pqs = [], []
    for k in range(slots.shape[0]):
        lp, lq = _compose(lp, lq, jp[slots[k]], jq[slots[k]])
        pps.append(lp)
        pqs.append(lq)
    partial = (
        (jnp.stack(pps), jnp.stack(pqs))
        if pps
        else (jnp.zeros((0, model.nbody, 3), dt), jnp.zeros((0, model.nbody, 4), dt))
    )
    if free_body:
        fb = np.asarray(free_body, dtype=np.int64)
        a = qadr[[joints_of[b][0] for b in free_body]]
        lp = lp.at[fb].set(q[a[:, None] + np.arange(3)])
        lq = lq.at[fb].set(_normalize4(q[a[:, None] + 3 + np.arange(4)]))
    xpos = lp.at[0].set(0.0)
    xquat = lq.at[0].set(jnp.asarray([1.0, 0.0, 0.0, 0.0], dt))
    anc = parent.copy()
    anc[0] = 0
    while np.any(anc != 0):
        xpos, xquat = _compose(xpos[anc], xquat[anc], xpos, xquat)
        xquat = _normalize4(xquat)
        anc = anc[anc]
    return xpos, xquat, partial


# --------------------------------------------------------------------------------------------
# Stacked moving frames (the batch-last gathered tendon evaluation of large models, issue 9):
# `moving_frames`' values as a few arrays, computed level by level down the tree of moving
# frames, every frame of a level (and every joint slot of their bodies) at once. The unrolled
# `moving_frames` is one small loop per component, joint and frame (myolegs: ~370 loops per
# chunk of poses, plus ~200 to stack them); this is a few dozen loops over (k, *batch) rows.


class StackedFrames(NamedTuple):
    """World poses of the moving frames (`frame_plan`) and the dofs' world axes at q
    (nq, *batch), batch axes last, components first (the values of `moving_frames`).

    Attributes:
        p: (3, nframe, *batch) frame origins, world frame (frame 0: the world, zeros).
        R: (3, 3, nframe, *batch) frame-to-world rotations (frame 0: the identity).
        dof_axis: (3, nv, *batch) world unit axis of each dof.
        dof_anchor: (3, nv, *batch) a world point on each rotation dof's axis (zeros for
            translations).
        dof_rot: (nv,) numpy bool, the dof is a rotation.
    """

    p: jax.Array
    R: jax.Array
    dof_axis: jax.Array
    dof_anchor: jax.Array
    dof_rot: np.ndarray


def _cols(x: jax.Array, nb: int) -> jax.Array:
    """A (..., k) array shaped (..., k, 1, ...) to broadcast against (..., k, *batch)."""
    return jnp.reshape(x, x.shape + (1,) * nb)


def _s_rot(R, x):
    """R x for stacks R (3, 3, k, ...), x (3, k, ...) (elementwise products over broadcast
    rows: no reductions, no dot_general)."""
    return R[:, 0] * x[0][None] + R[:, 1] * x[1][None] + R[:, 2] * x[2][None]


def _s_apply(p, R, x):
    """p + R x for stacks p (3, k, ...), R (3, 3, k, ...), x (3, k, ...)."""
    return p + R[:, 0] * x[0][None] + R[:, 1] * x[1][None] + R[:, 2] * x[2][None]


def _s_compose(p, R, p2, R2):
    """(p, R) o (p2, R2) for stacks p (3, k, ...), R (3, 3, k, ...)."""
    Rn = R[:, 0][:, None] * R2[0][None] + R[:, 1][:, None] * R2[1][None]
    return _s_apply(p, R, p2), Rn + R[:, 2][:, None] * R2[2][None]


def _s_quat_mat(qc: jax.Array) -> jax.Array:
    """(3, 3, k, ...) rotations of the (4, k, ...) quaternion components, normalised as
    MuJoCo's mju_normalize4 (identity for a zero quaternion)."""
    w, x, y, z = _normalize4_c(qc[0], qc[1], qc[2], qc[3])
    return jnp.stack([jnp.stack(r) for r in _quat_mat_c(w, x, y, z)])


def stacked_moving_frames(model: Model, q: jax.Array, store=None, only=None) -> StackedFrames:
    """`moving_frames` at q (nq, *batch) (batch axes last) as a `StackedFrames`, computed on
    arrays, level by level down the tree of moving frames (a frame's level is one more than
    its parent frame's): the level's frames from their parents and fixed offsets, then one
    joint slot at a time, every frame of the level composed with its k-th joint (or the
    identity). Hinges and slides share one form: R = I + sin(t) K + (1 - cos(t)) K^2 (K the
    cross-product matrix of the axis), p = c - R c + axis * d (anchor c; t the hinge angle,
    d the slide offset, the other one 0), so that a slot's joint transforms are arithmetic on
    the joints' (sin, 1 - cos, offset) rows with per-row constants, whatever the joint types.
    A dof's axis and anchor are read from its frame after its own joint, as in
    `moving_frames`.

    `store`, if given, is applied to the joint rows and to every frame stack as computed
    (`compiler.materialized` in the batch-last evaluation: XLA:CPU would otherwise recompute a
    frame in every loop that reads it, the whole chain above it included).

    `only`, if given, is a set of frame indices closed under `FramePlan.parent_frame`
    (`frame_closure`): only those frames and their joints' dofs are computed (the same values);
    the other frames' rows and their dofs' rows are placeholders (the world frame, and the
    first dof row computed or zeros), to be left unread."""
    store = store if store is not None else (lambda x: x)
    plan = frame_plan(model)
    q = jnp.asarray(q)
    batch = q.shape[1:]
    nb = len(batch)
    dt = model.body_pos.dtype
    jt = model.jnt_type
    qadr = np.asarray(model.jnt_qposadr, np.int64)
    dadr = np.asarray(model.jnt_dofadr, np.int64)
    off_p, off_R = body_offsets(model)
    Rb = quat_to_mat(model.body_quat)
    eye = jnp.eye(3, dtype=dt)
    nfr = len(plan.frames) + 1
    nj = model.njnt

    def col(x):  # (..., k) -> (..., k, 1, ...)
        return _cols(x, nb)

    # Per joint (joint order): sin t, 1 - cos t, d (zeros for other types) -> (3, njnt, *batch).
    hinge = np.asarray([t == "hinge" for t in jt], bool)
    slide = np.asarray([t == "slide" for t in jt], bool)
    qa = q[qadr] - col(model.qpos0[qadr])
    th = jnp.where(col(jnp.asarray(hinge)), qa, 0.0)
    rows = store(
        jnp.stack([jnp.sin(th), 1.0 - jnp.cos(th), jnp.where(col(jnp.asarray(slide)), qa, 0.0)])
    )
    ax = model.jnt_axis
    zero = jnp.zeros(nj, dt)
    K = jnp.stack(
        [
            jnp.stack([zero, -ax[:, 2], ax[:, 1]]),
            jnp.stack([ax[:, 2], zero, -ax[:, 0]]),
            jnp.stack([-ax[:, 1], ax[:, 0], zero]),
        ]
    )  # (3, 3, njnt)
    hs = jnp.asarray(hinge | slide, dt)
    K = K * hs  # ball / free rows: zero (their rotation is set apart)
    K2 = jnp.einsum("imk,mjk->ijk", K, K)
    c = model.jnt_pos.T  # (3, njnt)
    Kc = jnp.einsum("ijk,jk->ik", K, c)
    K2c = jnp.einsum("ijk,jk->ik", K2, c)
    slide_ax = ax.T * jnp.asarray(slide, dt)
    balls = np.flatnonzero(np.asarray([t == "ball" for t in jt], bool))
    if balls.size:
        a = qadr[balls]
        RB = store(_s_quat_mat(q[a[None, :] + np.arange(4)[:, None]]))  # (3, 3, nball, ...)
        ball_row = np.zeros(nj, np.int64)
        ball_row[balls] = np.arange(balls.size)

    def joint_transform(js):
        """(p (3, k, ...), R (3, 3, k, ...)) of the joints js (k,) (-1: the identity)."""
        on = js >= 0
        j = np.where(on, js, 0)
        m = jnp.asarray(on, dt)
        r = rows[:, j]
        s_, v_, d_ = r[0][None], r[1][None], r[2][None]
        Rj = col(eye)[:, :, None] + s_[None] * col(K[:, :, j] * m) + v_[None] * col(K2[:, :, j] * m)
        pj = -s_ * col(Kc[:, j] * m) - v_ * col(K2c[:, j] * m) + d_ * col(slide_ax[:, j] * m)
        isb = np.asarray([jt[i] == "ball" for i in j], bool) & on
        if isb.any():
            mb = col(jnp.asarray(isb, dt))
            RBj = RB[:, :, ball_row[j]]
            Rj = Rj + mb[None, None] * (RBj - col(eye)[:, :, None])
            cj = col(c[:, j])
            pj = pj + mb[None] * (cj - _s_rot(RBj, cj))
        return pj, Rj

    level = [0] * nfr
    for k in range(1, nfr):
        level[k] = level[plan.parent_frame[k - 1]] + 1
    lv_p = {0: jnp.zeros((3, 1, *batch), dt)}
    lv_R = {0: jnp.broadcast_to(col(eye)[:, :, None], (3, 3, 1, *batch))}
    lv_pos = {0: 0}
    dof_a, dof_c, dof_where = [], [], np.zeros(model.nv, np.int64)
    dof_rot = np.zeros(model.nv, bool)
    nrow = 0
    for lv in range(1, max(level, default=0) + 1):
        members = [k for k in range(1, nfr) if level[k] == lv and (only is None or k in only)]
        if not members:  # `only` is closed under parents: no frame below this level either
            break
        fixed = [k for k in members if jt[plan.joints[k - 1][0]] != "free"]
        free = [k for k in members if jt[plan.joints[k - 1][0]] == "free"]
        parts_p, parts_R = [], []
        if fixed:
            bodies = np.asarray([plan.frames[k - 1] for k in fixed], np.int64)
            pb = np.asarray(model.body_parent, np.int64)[bodies]
            pre_p = off_p[pb] + jnp.einsum("kij,kj->ki", off_R[pb], model.body_pos[bodies])
            pre_R = jnp.einsum("kij,kjl->kil", off_R[pb], Rb[bodies])
            pre_p, pre_R = col(pre_p.T), col(jnp.transpose(pre_R, (1, 2, 0)))
            if lv == 1:
                F = (pre_p, pre_R)
            else:
                par = np.asarray([lv_pos[plan.parent_frame[k - 1]] for k in fixed], np.int64)
                F = _s_compose(lv_p[lv - 1][:, par], lv_R[lv - 1][:, :, par], pre_p, pre_R)
            for i in range(max(len(plan.joints[k - 1]) for k in fixed)):
                js = np.asarray([plan.joints[k - 1][i] if i < len(plan.joints[k - 1]) else -1
                                 for k in fixed], np.int64)  # fmt: skip
                F = store(_s_compose(*F, *joint_transform(js)))
                # Every member's joint at this slot: its axis and anchor in the frame reached.
                j = np.where(js >= 0, js, 0)
                anchor = _s_apply(F[0], F[1], col(c[:, j]))
                axis = _s_rot(F[1], col(ax.T[:, j]))
                for m, jj in enumerate(js):
                    if jj < 0:
                        continue
                    d = dadr[jj]
                    if jt[jj] == "ball":  # the frame's columns, about the anchor
                        for t in range(3):
                            dof_a.append(F[1][:, t, m])
                            dof_c.append(anchor[:, m])
                            dof_where[d + t] = nrow
                            dof_rot[d + t] = True
                            nrow += 1
                    else:
                        dof_a.append(axis[:, m])
                        dof_c.append(anchor[:, m])
                        dof_where[d] = nrow
                        dof_rot[d] = jt[jj] == "hinge"
                        nrow += 1
            parts_p.append(F[0])
            parts_R.append(F[1])
        if free:
            j_ = np.asarray([plan.joints[k - 1][0] for k in free], np.int64)
            a = qadr[j_]
            p = q[a[None, :] + np.arange(3)[:, None]]
            R = _s_quat_mat(q[a[None, :] + 3 + np.arange(4)[:, None]])
            p, R = store((p, R))
            for m, jj in enumerate(j_):
                d = dadr[jj]
                for t in range(3):
                    dof_a.append(jnp.broadcast_to(col(eye[:, t]), (3, *batch)))
                    dof_c.append(jnp.zeros((3, *batch), dt))
                    dof_where[d + t] = nrow
                    nrow += 1
                for t in range(3):
                    dof_a.append(R[:, t, m])
                    dof_c.append(p[:, m])
                    dof_where[d + 3 + t] = nrow
                    dof_rot[d + 3 + t] = True
                    nrow += 1
            parts_p.append(p)
            parts_R.append(R)
        lv_p[lv] = jnp.concatenate(parts_p, axis=1) if len(parts_p) > 1 else parts_p[0]
        lv_R[lv] = jnp.concatenate(parts_R, axis=2) if len(parts_R) > 1 else parts_R[0]
        for t, k in enumerate(fixed + free):
            lv_pos[k] = t
    # Frame order: the levels' stacks concatenated, one static gather.
    start, off = {}, 0
    for lv in sorted(lv_p):
        start[lv] = off
        off += lv_p[lv].shape[1]
    at_level = np.asarray(
        [start[level[k]] + lv_pos[k] if k in lv_pos else 0 for k in range(nfr)], np.int64
    )
    full = lambda x: jnp.broadcast_to(x, (*x.shape[: x.ndim - nb], *batch))  # noqa: E731
    P = jnp.concatenate([full(lv_p[lv]) for lv in sorted(lv_p)], axis=1)[:, at_level]
    R = jnp.concatenate([full(lv_R[lv]) for lv in sorted(lv_R)], axis=2)[:, :, at_level]
    if model.nv and dof_a:
        axis = jnp.stack(dof_a, axis=1)[:, dof_where]
        anchor = jnp.stack(dof_c, axis=1)[:, dof_where]
        anchor = jnp.where(col(jnp.asarray(dof_rot))[None], anchor, 0.0)
    else:  # no dofs, or none computed (`only`)
        axis = anchor = jnp.zeros((3, model.nv, *batch), dt)
    return StackedFrames(P, R, axis, anchor, dof_rot)
