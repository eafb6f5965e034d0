"""A rigorous step certificate for the tendon rollout of a general `Model` (issue 9 (b)).

The tendon rollout (`wrapjax/_src/tendon/rollout.py`) chooses every wrap segment's branch by
continuity from the previous sample. That choice is provably right when the step is fine
enough; this module bounds, for every step and wrap segment, how far the quantities that the
kernel's continuity rule lifts can move, and certifies the step where the bounds are below the
rule's aliasing limits. It is the general-model counterpart of the link robot's `step_bound`
(`wrapjax/_src/rollout.py`, docs/model.md sections 7 and 8).

**The step.** Between samples ``t - 1`` and ``t`` the joints move along the tangent-space
line ``q(s) = integrate_pos(q[t-1], s v)``, ``s`` in [0, 1], ``v = q[t] (-) q[t-1]`` (MuJoCo's
mj_differentiatePos: hinge/slide ``q[t] - q[t-1]``; ball and the free joint's rotation the
shortest rotation, angle in [0, pi]; the free joint's translation the world difference). So
each hinge turns at the constant rate ``w = |v_j|`` about its axis, each ball (and free
rotation) at the constant rate ``w = |v_j|`` about an axis through its anchor (the free body's
origin), and each slide (and free translation) moves at ``sigma = |v_j|``.

**Motion of an end point in the surface frame (Gronwall).** A wrap segment's end point ``p``
(a site) and the surface are on bodies of the tree; in the surface frame ``p`` moves only
through the joints of the bodies on the tree path between the two bodies (below their common
ancestor; the joints above move both rigidly). Seen from the surface, these joints form one
serial chain, and ``p``'s velocity is the sum of each joint's contribution: ``omega_j x (p -
a_j)`` (|.| <= ``w_j d_j``, ``d_j`` the distance from ``p`` to the hinge's axis line or to the
ball's centre) plus each slide's velocity (|.| = ``sigma_j``). Let ``L(s)`` be the length of
``p``'s path over [0, s] in the surface frame. The distance ``d_j`` changes only through the
joints between joint j and ``p`` (the others move ``p`` and joint j's axis together), whose
contributions are part of the same sum, so ``d_j(s) <= d_j(0) + L(s)``, and

    L'(s) <= sum_j w_j (d_j(0) + L(s)) + sum_k sigma_k = W L(s) + C,   L(0) = 0,

with ``W = sum_j w_j``, ``C = sum_j w_j d_j(0) + sum_k sigma_k``. By Gronwall's lemma
``L(1) <= C (e^W - 1) / W`` (``= C`` for ``W = 0``; ``(e^W - 1) / W <= 1 / (1 - W)`` for
``W < 1``, so this is at least as tight as the geometric-series bound). The same holds with
the distances at the end of the step (the reversed step is the same path), and the bound used
is the smaller one, ``D``. ``D`` bounds the path's total length, so every point of the path is
within ``D`` of both ends: ``|p(s) - p(0)| + |p(1) - p(s)| <= D``.

**Cylinder** (axis = local z; the rule lifts the azimuth difference ``Delta`` of the end points
and the wrap angle ``alpha = s Delta - gamma0 - gamma1 + 2 pi k``, ``gamma = acos(r / rho)``).
With ``rho(s)`` an end point's distance to the axis, ``rho(s) >= rho_lo = (rho(0) + rho(1) -
D) / 2`` (from both ends). Where ``rho_lo >= r`` the point stays outside the cylinder and its
azimuth moves by at most ``b = ln(rho(0) rho(1) / rho_lo^2)``: ``|d theta| = |dp_xy| / rho <=
dl / rho`` along the path's arc length ``l``, and ``rho(l) >= max(rho(0) - l, rho(1) - (D -
l))``, whose integral of ``dl / max(...)`` over [0, D] is that logarithm (at most ``D /
rho_lo``); ``gamma`` is a function of ``rho`` alone, so its net change over the step is the
exact ``|gamma(1) - gamma(0)|``. Hence

* ``delta_rad = b0 + b1`` bounds the change of ``Delta``: below pi, the rule's lift of
  ``Delta`` (a straight or just released segment: entry side and depth) is the true one;
* ``wrap_rad = b0 + b1 + |dgamma0| + |dgamma1|`` bounds the change of the wrap angle (each
  tangent point's azimuth moves by at most ``b_i + |dgamma_i|``): below pi the nearest branch
  ``k`` (a wrapped segment) is the true one.

**Sphere** (centre at the origin; the rule carries the orientation of the plane normal ``n =
p0 x p1 / |p0 x p1|`` by ``s = s_prev sign(n . n_prev)``). With ``P_i = |p_i|``: ``P_lo =
(P(0) + P(1) - D) / 2 <= P(s) <= P_hi = (P(0) + P(1) + D) / 2``. ``c = p0 x p1`` moves by at
most ``D_c = D0 P1_hi + P0_hi D1`` (``dc = dp0 x p1 + p0 x dp1``), so ``|c(s)| >= c_lo =
(|c(0)| + |c(1)| - D_c) / 2`` and, where ``c_lo > 0``, ``n`` is continuous over the step and
turns by at most ``normal_rad = ln(|c(0)| |c(1)| / c_lo^2)`` (``|dn| <= |dc| / |c|``, the same
integral as the cylinder's azimuth). Then:

* a straight segment (any wrap entered within the step is on the side +1 about the continuous
  ``n``, as the rule enters it) is certified where ``c_lo > 0`` and the points stay outside;
* a wrapped segment keeps its orientation relative to the continuous ``n``; the rule finds it
  where ``normal_rad < pi / 2`` (then ``n . n_prev > 0``);
* the longer way round (side -1) slips off irreversibly once its arc ``2 pi - Delta - gamma0 -
  gamma1`` exceeds pi, which a step could do and undo between samples: ``long_arc_max_rad``
  bounds that arc over the step (``Delta(s) >= (Delta(0) + Delta(1) - delta_rad) / 2`` with
  ``delta_rad = ln(P0(0) P0(1) / P0_lo^2) + ln(P1(0) P1(1) / P1_lo^2)`` bounding the path
  length of both directions ``p_i / |p_i|`` on the unit sphere, hence the change of the angle
  ``Delta`` between them, and ``gamma_i(s) >= acos(r / P_i_lo)``); side -1 is certified where
  it is <= pi.

Where a bound does not exist (a point may enter the surface within the step, a point on the
cylinder's axis or at the sphere's centre, p0, the centre and p1 collinear) the angle bounds
are +inf and ``exists`` is False: the step is not certified, except as follows.

**Inside** (an end point inside the surface: the cylinder's cross-section, the sphere). The
segment is then straight by MuJoCo's convention whatever the history (``mju_wrap`` returns -1;
the kernels' `transition` resets the state to straight there). So (`tendon_step_certificate`):

* a step to a sample with an end point inside is certified for every previous side;
* a straight segment's step is certified when a point may pass inside during it (the state is
  reset to straight there, and a wrap is entered as the point leaves, at once, on the side the
  segment cuts): on the cylinder where both points stay off the axis (``rho_lo > 0``) and
  ``|Delta(t-1)| + b < pi`` with ``b`` the azimuth bound computed from ``rho_lo > 0``: the lifted
  ``Delta`` then stays in (-pi, pi) over the step, equal to the unlifted one, so the rule's entry
  side and depth at t are the continuous model's, whenever the last exit was; on the sphere
  where the plane normal stays defined (``c_lo > 0``; entries are always the shorter way);
* a wrapped segment whose point may pass inside within the step and is outside at t is not
  certified (the state may have been reset in between).

`TendonStepBound` is unchanged by this (``exists``: both points stay outside).

Sample 0 is a zero step (the state is given at ``Q[0]``). Everything is gradient-free, jit- and
vmap-compatible; the static structure (which joints lie between which point and which surface)
is planned in numpy.

Cost per step: one forward kinematics (body poses, sites, surfaces and every joint's world
anchor and axis, in parallel over samples, outside the rollout's scan), then a few flops per
(end point, joint on its path) pair and per wrap segment.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.tree.kinematics import matTvec, matvec, quat_mul, quat_to_mat
from wrapjax._src.tree.model import Model

__all__ = [
    "TendonStepCertificate",
    "TendonStepBound",
    "certified_ok",
    "tendon_step_bound",
    "tendon_step_certificate",
]

# The rules' aliasing limits (module docstring): a lifted angle (cylinder) moves by less than
# pi; the sphere's plane normal turns by less than pi / 2; the longer-way arc stays <= pi.
CYLINDER_LIMIT_RAD = math.pi
SPHERE_NORMAL_LIMIT_RAD = 0.5 * math.pi
SPHERE_LONG_ARC_LIMIT_RAD = math.pi


class TendonStepBound(NamedTuple):
    """Bounds on one step (sample t-1 -> t) of every wrap segment, (T, nwrap) each.

    Row 0 is the zero step at ``Q[0]``. Angles in rad, lengths in the model's unit; where
    ``exists`` is False the angle bounds are +inf.

    Attributes:
        motion0: bound on the length of the path of the first end point (site before the
            surface) in the surface's frame over the step.
        motion1: the same for the second end point (site after the surface).
        delta_rad: bound on the change of the angle Delta between the end points (cylinder:
            their azimuth difference about the axis; sphere: their angle at the centre).
        wrap_rad: bound on the change of the wrap angle (``delta_rad`` plus the exact changes
            of both tangent offsets ``acos(r / rho)``).
        normal_rad: sphere: bound on the turn of the plane normal ``p0 x p1 / |p0 x p1|``;
            cylinder: 0.
        long_arc_max_rad: sphere: upper bound of the longer-way arc ``2 pi - Delta - gamma0 -
            gamma1`` over the step; cylinder: 0.
        exists: the bounds hold: both end points stay outside the surface (cylinder: at
            distance >= radius from the axis; sphere: from the centre) and, on a sphere, p0,
            the centre and p1 stay non-collinear over the step.
    """

    motion0: jax.Array
    motion1: jax.Array
    delta_rad: jax.Array
    wrap_rad: jax.Array
    normal_rad: jax.Array
    long_arc_max_rad: jax.Array
    exists: jax.Array


class TendonStepCertificate(NamedTuple):
    """Where the continuity rule's choice at sample t is provably right, (T, nwrap) bool each,
    by the segment's side at sample t - 1.

    Attributes:
        straight: for a segment straight at t - 1 (cylinder: ``delta_rad < pi``; sphere: the
            bound exists; or the step through the surface of the module docstring, "Inside").
        side_pos: for a segment wrapped on side +1 (cylinder: ``wrap_rad < pi``; sphere:
            ``normal_rad < pi / 2``).
        side_neg: for side -1 (cylinder: as side +1; sphere: also ``long_arc_max_rad <= pi``).

    All three are True where sample t has an end point inside the surface (straight whatever
    the history) and for MuJoCo's inside wraps (nothing carried).
    """

    straight: jax.Array
    side_pos: jax.Array
    side_neg: jax.Array


class _Plan(NamedTuple):
    """Static structure (numpy): the (end point, joint) pairs and how to sum them."""

    rot_pairs: np.ndarray  # (nrot, 2): end point index (2 w + e), joint index
    rot_ball: np.ndarray  # (nrot,) bool: distance to the centre (ball, free) vs the axis line
    lin_pairs: np.ndarray  # (nlin, 2): end point index, joint index (slide, free)


def _path_joints(model: Model, b0: int, b1: int) -> list[int]:
    """The joints of the bodies on the tree path between bodies b0 and b1 (below their common
    ancestor), in joint order."""
    parent = model.body_parent

    def chain(b):
        out = [b]
        while b > 0:
            b = parent[b]
            out.append(b)
        return out

    c0, c1 = chain(b0), chain(b1)
    common = set(c0) & set(c1)
    bodies = {b for b in c0 + c1 if b not in common}
    return [j for j, b in enumerate(model.jnt_body) if b in bodies]


def _plan(model: Model) -> _Plan:
    rot, ball, lin = [], [], []
    for w, seg in enumerate(model.wrap_segments):
        sb = model.wrap_body[seg.surface]
        for e, site in enumerate((seg.site0, seg.site1)):
            for j in _path_joints(model, model.site_body[site], sb):
                kind = model.jnt_type[j]
                if kind in ("hinge", "ball", "free"):
                    rot.append((2 * w + e, j))
                    ball.append(kind != "hinge")
                if kind in ("slide", "free"):
                    lin.append((2 * w + e, j))
    return _Plan(
        np.asarray(rot, np.int64).reshape(-1, 2),
        np.asarray(ball, bool),
        np.asarray(lin, np.int64).reshape(-1, 2),
    )


def _quat_angle(q0: jax.Array, q1: jax.Array) -> jax.Array:
    """Angle in [0, pi] of the shortest rotation from unit quaternion q0 to q1 (..., 4)."""
    conj = q0 * jnp.asarray([1.0, -1.0, -1.0, -1.0], q0.dtype)
    r = quat_mul(conj, q1)
    vec = jnp.sqrt(jnp.sum(r[..., 1:] ** 2, axis=-1))
    return 2.0 * jnp.arctan2(vec, jnp.abs(r[..., 0]))


def _unit4(q: jax.Array) -> jax.Array:
    sq = jnp.sum(q * q, axis=-1, keepdims=True)
    ok = sq > 0
    unit = jnp.zeros_like(q).at[..., 0].set(1.0)
    return jnp.where(ok, q / jnp.sqrt(jnp.where(ok, sq, 1.0)), unit)


def _joint_rates(model: Model, Q: jax.Array):
    """Per step (T, njnt): rotation rate w (hinge, ball, free rotation; rad) and translation
    rate sigma (slide, free translation; length) of every joint. Row 0: zeros."""
    T = Q.shape[0]
    dt = Q.dtype
    if T < 2 or model.njnt == 0:
        z = jnp.zeros((T, model.njnt), dt)
        return z, z
    q0, q1 = Q[:-1], Q[1:]
    zero = jnp.zeros((T - 1,), dt)
    w, sig = [], []
    for j, kind in enumerate(model.jnt_type):
        a = int(model.jnt_qposadr[j])
        if kind in ("hinge", "slide"):
            d = jnp.abs(q1[:, a] - q0[:, a])
            w.append(d if kind == "hinge" else zero)
            sig.append(d if kind == "slide" else zero)
        elif kind == "ball":
            w.append(_quat_angle(_unit4(q0[:, a : a + 4]), _unit4(q1[:, a : a + 4])))
            sig.append(zero)
        else:  # free: world translation, then the rotation about the body origin
            d = q1[:, a : a + 3] - q0[:, a : a + 3]
            sig.append(jnp.sqrt(jnp.sum(d * d, axis=-1)))
            w.append(_quat_angle(_unit4(q0[:, a + 3 : a + 7]), _unit4(q1[:, a + 3 : a + 7])))
    pad = jnp.zeros((1, model.njnt), dt)
    return (
        jnp.concatenate([pad, jnp.stack(w, axis=1)]),
        jnp.concatenate([pad, jnp.stack(sig, axis=1)]),
    )


def _axis_angle_mat(axis: jax.Array, angle: jax.Array) -> jax.Array:
    half = 0.5 * angle
    q = jnp.concatenate([jnp.cos(half)[..., None], axis * jnp.sin(half)[..., None]], axis=-1)
    return quat_to_mat(q)


def _mm(A: jax.Array, B: jax.Array) -> jax.Array:
    """A B for (3, 3) matrices as elementwise products (no dot_general: cheap under vmap)."""
    return jnp.sum(A[:, :, None] * B[None, :, :], axis=1)


def _moving_ancestors(model: Model) -> list[int]:
    """Per body, its nearest ancestor-or-self with joints (0: the world)."""
    has = set(model.jnt_body)
    mov = [0] * model.nbody
    for b in range(1, model.nbody):
        mov[b] = b if b in has else mov[model.body_parent[b]]
    return mov


def _fixed_chain(model: Model, top: int, b: int):
    """(R, p): the fixed transform from body `top`'s frame to body b's frame before its joints,
    composing the body offsets of the bodies below `top` down to b (none of which, except b,
    has joints)."""
    chain = []
    while b != top:
        chain.append(b)
        b = model.body_parent[b]
    R = jnp.eye(3, dtype=model.body_pos.dtype)
    p = jnp.zeros((3,), model.body_pos.dtype)
    for c in reversed(chain):
        p = p + matvec(R, model.body_pos[c])
        R = R @ quat_to_mat(model.body_quat[c])
    return R, p


class _Frames(NamedTuple):
    """The fixed (configuration-independent) parts of the moving-frame kinematics."""

    pre: dict  # moving body -> (R, p) from its parent's moving frame to its pre-joint frame
    site: tuple  # (nsite, 3, 3), (nsite, 3): site frames in their moving body's frame
    surf: tuple  # (nsurf, 3, 3), (nsurf, 3): surface frames in their moving body's frame


def _wrap_bodies(model: Model, mov: list[int]) -> frozenset:
    """The moving bodies (and the world, 0) whose frames the wrap segments read: those moving
    their sites and surfaces, and the moving bodies above them (above a free joint too: the
    bound reads every joint on the tree path between a site and its surface, `_plan`)."""
    ws = model.wrap_segments
    todo = [mov[model.site_body[s]] for w in ws for s in (w.site0, w.site1)]
    todo += [mov[model.wrap_body[w.surface]] for w in ws]
    out = {0}
    while todo:
        b = todo.pop()
        if b in out:
            continue
        out.add(b)
        todo.append(mov[model.body_parent[b]])
    return frozenset(out)


def _frames(model: Model, mov: list[int], only=None) -> _Frames:
    """`_Frames`; with `only` (moving bodies, `_wrap_bodies`) just the parts the wrap segments
    read: the pre-joint offsets of those bodies and the frames of the wrap segments' sites and
    surfaces (the other sites' and surfaces' rows: the identity, never read)."""
    pre = {}
    for b in sorted(set(model.jnt_body)):
        if model.jnt_type[model.jnt_body.index(b)] == "free" or (
            only is not None and b not in only
        ):
            continue
        pre[b] = _fixed_chain(model, mov[model.body_parent[b]], b)

    def attach(bodies, pos, quat, used):
        Rs, ps = [], []
        for i, b in enumerate(bodies):
            if mov[b] == b or (used is not None and i not in used):
                R, p = jnp.eye(3, dtype=pos.dtype), jnp.zeros((3,), pos.dtype)
            else:
                R, p = _fixed_chain(model, mov[b], b)
            Rs.append(R @ quat_to_mat(quat[i]))
            ps.append(p + matvec(R, pos[i]))
        if not Rs:
            return jnp.zeros((0, 3, 3), pos.dtype), jnp.zeros((0, 3), pos.dtype)
        return jnp.stack(Rs), jnp.stack(ps)

    ws = model.wrap_segments
    sites = surfs = None
    if only is not None:
        sites = {s for w in ws for s in (w.site0, w.site1)}
        surfs = {w.surface for w in ws}
    return _Frames(
        pre,
        attach(model.site_body, model.site_pos, model.site_quat, sites),
        attach(model.wrap_body, model.wrap_pos, model.wrap_quat, surfs),
    )


def _moving_world(model: Model, mov: list[int], fr: _Frames, q: jax.Array, only=None):
    """World frames of the moving bodies and every joint's world anchor and axis at q.

    A body's joints act in order, each in the frame reached before it (mj_kinematics): that
    frame is the parent's moving frame composed with the fixed offsets and the earlier joints.
    A free joint's anchor is its body's origin (its axis is unused).

    Returns:
        ``(frames, anchor, axis)``: dict body -> (R (3, 3), p (3,)) for the world (0) and the
        moving bodies; (njnt,) lists of (3,) anchors and axes. With `only` (moving bodies,
        `_wrap_bodies`) just those bodies' frames and joints (the other joints' entries None).
    """
    dt = model.body_pos.dtype
    frames = {0: (jnp.eye(3, dtype=dt), jnp.zeros((3,), dt))}
    anchor = [None] * model.njnt
    axis = [None] * model.njnt
    joints_of: dict[int, list[int]] = {}
    for j, b in enumerate(model.jnt_body):
        joints_of.setdefault(b, []).append(j)
    for b in sorted(joints_of):
        if only is not None and b not in only:
            continue
        js = joints_of[b]
        if model.jnt_type[js[0]] == "free":
            a = int(model.jnt_qposadr[js[0]])
            frames[b] = (quat_to_mat(_unit4(q[a + 3 : a + 7])), q[a : a + 3])
            anchor[js[0]] = q[a : a + 3]
            axis[js[0]] = jnp.zeros((3,), dt)
            continue
        Rp, pp = frames[mov[model.body_parent[b]]]
        R0, p0 = fr.pre[b]
        R, p = _mm(Rp, R0), pp + matvec(Rp, p0)
        for j in js:
            kind = model.jnt_type[j]
            a = int(model.jnt_qposadr[j])
            anc, ax = model.jnt_pos[j], model.jnt_axis[j]
            anchor[j] = p + matvec(R, anc)
            axis[j] = matvec(R, ax)
            if kind == "slide":
                p = p + axis[j] * (q[a] - model.qpos0[a])
                continue
            if kind == "hinge":
                Rj = _axis_angle_mat(ax, q[a] - model.qpos0[a])
            else:
                Rj = quat_to_mat(_unit4(q[a : a + 4]))
            p = p + matvec(R, anc - matvec(Rj, anc))
            R = _mm(R, Rj)
        frames[b] = (R, p)
    return frames, anchor, axis


def _sample_geometry(model: Model, plan: _Plan, mov, fr: _Frames, q: jax.Array, only=None):
    """At one configuration: local end points (nwrap, 3) x 2 and the (end point, joint)
    distances (nrot,) (`only`: as `_moving_world`)."""
    frames, anchor, axis = _moving_world(model, mov, fr, q, only)
    ws = model.wrap_segments
    s0 = [w.site0 for w in ws]
    s1 = [w.site1 for w in ws]
    used = sorted(set(s0) | set(s1))
    pl = fr.site[1]
    site = {
        k: frames[mov[model.site_body[k]]][1] + matvec(frames[mov[model.site_body[k]]][0], pl[k])
        for k in used
    }
    Rs, ps = fr.surf
    p0, p1 = [], []
    for w in ws:
        b = model.wrap_body[w.surface]
        Rb, pb = frames[mov[b]]
        c = pb + matvec(Rb, ps[w.surface])
        R = _mm(Rb, Rs[w.surface])
        p0.append(matTvec(R, site[w.site0] - c))
        p1.append(matTvec(R, site[w.site1] - c))
    p0, p1 = jnp.stack(p0), jnp.stack(p1)
    if plan.rot_pairs.shape[0] == 0:
        return p0, p1, jnp.zeros((0,), q.dtype)
    ends = [k for w in ws for k in (w.site0, w.site1)]  # end point 2 w + e -> its site
    d = []
    for (pt, jn), ball in zip(plan.rot_pairs.tolist(), plan.rot_ball.tolist(), strict=True):
        x = site[ends[pt]] - anchor[jn]
        if ball:
            d.append(jnp.sqrt(jnp.sum(x * x)))
        else:
            d.append(jnp.sqrt(jnp.sum(_cross(x, axis[jn]) ** 2)))
    return p0, p1, jnp.stack(d)


def _gronwall(W: jax.Array, C: jax.Array) -> jax.Array:
    """C (e^W - 1) / W, = C at W = 0 (W >= 0)."""
    small = W < 1e-6
    Ws = jnp.where(small, 1.0, W)
    f = jnp.where(small, 1.0 + 0.5 * W + W * W / 6.0, jnp.expm1(Ws) / Ws)
    return C * f


def _sum_matrix(pairs: np.ndarray, npt: int, dtype) -> jax.Array:
    """(npair, npt) 0/1 matrix summing pair values into their end points."""
    A = np.zeros((pairs.shape[0], npt))
    A[np.arange(pairs.shape[0]), pairs[:, 0]] = 1.0
    return jnp.asarray(A, dtype)


def _motion(model: Model, plan: _Plan, Q: jax.Array, dist: jax.Array) -> jax.Array:
    """(T, 2 nwrap) bound D on each end point's path length in its surface frame."""
    T = Q.shape[0]
    npt = 2 * model.nwrap
    w, sig = _joint_rates(model, Q)
    dt = Q.dtype
    W = jnp.zeros((T, npt), dt)
    C0 = jnp.zeros((T, npt), dt)
    C1 = jnp.zeros((T, npt), dt)
    if plan.rot_pairs.shape[0]:
        A = _sum_matrix(plan.rot_pairs, npt, dt)
        wr = w[:, plan.rot_pairs[:, 1]]  # (T, nrot)
        d_prev = jnp.concatenate([dist[:1], dist[:-1]])
        W = wr @ A
        C0 = (wr * d_prev) @ A
        C1 = (wr * dist) @ A
    if plan.lin_pairs.shape[0]:
        lin = sig[:, plan.lin_pairs[:, 1]] @ _sum_matrix(plan.lin_pairs, npt, dt)
        C0 = C0 + lin
        C1 = C1 + lin
    return jnp.minimum(_gronwall(W, C0), _gronwall(W, C1))


def _acos_ratio(r, rho):
    """acos(r / rho) for rho >= r > 0 (0 where rho <= r), as atan2(sqrt(rho^2 - r^2), r)."""
    t = jnp.sqrt(jnp.maximum(rho * rho - r * r, 0.0))
    return jnp.arctan2(t, r)


def _norm(x):
    return jnp.sqrt(jnp.sum(x * x, axis=-1))


def _turn(a, b, lo, exists):
    """ln(a b / lo^2): the bound on the integral of |dx| / |x| along a path from |x| = b to
    |x| = a of length <= D with |x| >= lo = (a + b - D) / 2 (module docstring); 0 where not
    `exists` (the caller puts +inf there)."""
    lo_s = jnp.where(exists, lo, 1.0)
    return jnp.where(exists, jnp.log1p((a - lo) / lo_s) + jnp.log1p((b - lo) / lo_s), 0.0)


def _cylinder_bounds(p0, p1, q0, q1, r, D0, D1):
    """Bounds for cylinder wraps: (delta, wrap, exists, straight_through); p at t, q at
    t - 1, (T, n, 3). ``straight_through``: a straight segment's step is certified although
    an end point may pass inside the cross-section (module docstring, "Inside")."""
    rho0, rho1 = _norm(p0[..., :2]), _norm(p1[..., :2])
    pr0, pr1 = _norm(q0[..., :2]), _norm(q1[..., :2])
    lo0 = jnp.minimum(0.5 * (rho0 + pr0 - D0), jnp.minimum(rho0, pr0))
    lo1 = jnp.minimum(0.5 * (rho1 + pr1 - D1), jnp.minimum(rho1, pr1))
    exists = (lo0 >= r) & (lo1 >= r) & (r > 0)
    b = _turn(rho0, pr0, lo0, exists) + _turn(rho1, pr1, lo1, exists)
    dg = jnp.abs(_acos_ratio(r, rho0) - _acos_ratio(r, pr0))
    dg = dg + jnp.abs(_acos_ratio(r, rho1) - _acos_ratio(r, pr1))
    # Off the axis (not necessarily outside): the azimuths' bound, and Delta at t - 1.
    off = (lo0 > 0) & (lo1 > 0) & (r > 0)
    b_off = _turn(rho0, pr0, lo0, off) + _turn(rho1, pr1, lo1, off)
    d_prev = jnp.abs(
        jnp.arctan2(
            q0[..., 0] * q1[..., 1] - q0[..., 1] * q1[..., 0],
            q0[..., 0] * q1[..., 0] + q0[..., 1] * q1[..., 1],
        )
    )
    through = off & (d_prev + b_off < CYLINDER_LIMIT_RAD)
    inf = jnp.inf
    return jnp.where(exists, b, inf), jnp.where(exists, b + dg, inf), exists, through


def _cross(a, b):
    return jnp.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _sphere_bounds(p0, p1, q0, q1, r, D0, D1):
    """Bounds for sphere wraps: (delta, wrap, normal, long_arc_max, exists, straight_through)
    (``straight_through`` as `_cylinder_bounds`': the plane normal stays defined)."""
    P0, P1, M0, M1 = _norm(p0), _norm(p1), _norm(q0), _norm(q1)
    lo0 = jnp.minimum(0.5 * (P0 + M0 - D0), jnp.minimum(P0, M0))
    lo1 = jnp.minimum(0.5 * (P1 + M1 - D1), jnp.minimum(P1, M1))
    hi0 = jnp.maximum(0.5 * (P0 + M0 + D0), jnp.maximum(P0, M0))
    hi1 = jnp.maximum(0.5 * (P1 + M1 + D1), jnp.maximum(P1, M1))
    c_new, c_old = _cross(p0, p1), _cross(q0, q1)
    cn, co = _norm(c_new), _norm(c_old)
    Dc = D0 * hi1 + hi0 * D1
    c_lo = jnp.minimum(0.5 * (cn + co - Dc), jnp.minimum(cn, co))
    exists = (lo0 >= r) & (lo1 >= r) & (r > 0) & (c_lo > 0)
    lo0s = jnp.where(exists, lo0, 1.0)
    lo1s = jnp.where(exists, lo1, 1.0)
    delta = _turn(P0, M0, lo0, exists) + _turn(P1, M1, lo1, exists)
    ang_new = jnp.arctan2(cn, jnp.sum(p0 * p1, axis=-1))
    ang_old = jnp.arctan2(co, jnp.sum(q0 * q1, axis=-1))
    dg = jnp.abs(_acos_ratio(r, P0) - _acos_ratio(r, M0))
    dg = dg + jnp.abs(_acos_ratio(r, P1) - _acos_ratio(r, M1))
    normal = _turn(cn, co, c_lo, exists)
    ang_lo = jnp.maximum(0.5 * (ang_new + ang_old - delta), 0.0)
    long_max = 2.0 * math.pi - ang_lo - _acos_ratio(r, lo0s) - _acos_ratio(r, lo1s)
    inf = jnp.inf
    return (
        jnp.where(exists, delta, inf),
        jnp.where(exists, delta + dg, inf),
        jnp.where(exists, normal, inf),
        jnp.where(exists, long_max, inf),
        exists,
        (c_lo > 0) & (r > 0),
    )


def _check(model, Q) -> None:
    if not isinstance(model, Model):
        raise TypeError(f"model: expected a wrapjax.Model, got {type(model).__name__}")
    shp = np.shape(Q)
    if len(shp) != 2 or shp[1] != model.nq or shp[0] < 1:
        raise ValueError(f"Q: expected shape (T, {model.nq}) with T >= 1, got {shp}")


def tendon_step_bound(model: Model, Q: jax.Array) -> TendonStepBound:
    """Rigorous bounds on how far every step of a joint trajectory moves each wrap segment.

    Step t goes from ``Q[t-1]`` to ``Q[t]`` along ``integrate_pos(Q[t-1], s v)`` (module
    docstring: the Gronwall bound on the end points' motion in the surface frame, and from it
    the bounds on the angles the kernels' continuity rules lift). Gradient-free; works under
    `jit` and `vmap`.

    Args:
        model: the model.
        Q: (T, nq) joint trajectory (qpos per sample).

    Returns:
        `TendonStepBound` of (T, nwrap) arrays (row 0: the zero step at ``Q[0]``).
    """
    _check(model, Q)
    return _step_bound(model, jnp.asarray(Q, model.body_pos.dtype))


@jax.jit
def _step_bound(model: Model, Q: jax.Array) -> TendonStepBound:
    return _bounds(model, Q)[0]


class _Through(NamedTuple):
    """What the certificate adds to the bounds for end points inside the surface, (T, nwrap)."""

    degenerate: jax.Array  # sample t has an end point inside the surface (or radius <= 0)
    straight: jax.Array  # a straight segment's step is certified, inside or not (module doc)


def _bounds(model: Model, Q: jax.Array) -> tuple[TendonStepBound, _Through]:
    model = jax.lax.stop_gradient(model)
    Q = jax.lax.stop_gradient(jnp.asarray(Q, model.body_pos.dtype))
    T, nw = Q.shape[0], model.nwrap
    dt = Q.dtype
    if nw == 0:
        z = jnp.zeros((T, 0), dt)
        zb = jnp.zeros((T, 0), bool)
        return TendonStepBound(z, z, z, z, z, z, zb), _Through(zb, zb)
    plan = _plan(model)
    mov = _moving_ancestors(model)
    only = _wrap_bodies(model, mov)  # the frames that the wrap segments read
    fr = _frames(model, mov, only)
    p0, p1, dist = jax.vmap(lambda q: _sample_geometry(model, plan, mov, fr, q, only))(Q)
    D = _motion(model, plan, Q, dist).reshape(T, nw, 2)
    D0, D1 = D[..., 0], D[..., 1]

    def prev(x):
        return jnp.concatenate([x[:1], x[:-1]])

    q0, q1 = prev(p0), prev(p1)
    r = model.wrap_radius[np.asarray([w.surface for w in model.wrap_segments], np.int64)]
    r = jnp.broadcast_to(r, (T, nw))
    zero = jnp.zeros((T, nw), dt)
    delta, wrap, normal, long_max = zero, zero, zero, zero
    exists = jnp.zeros((T, nw), bool)
    through = jnp.zeros((T, nw), bool)
    degenerate = jnp.zeros((T, nw), bool)
    kinds = [model.wrap_type[w.surface] for w in model.wrap_segments]
    for kind in ("cylinder", "sphere"):
        idx = np.asarray([k for k, t in enumerate(kinds) if t == kind], np.int64)
        if idx.size == 0:
            continue
        args = (p0[:, idx], p1[:, idx], q0[:, idx], q1[:, idx], r[:, idx], D0[:, idx], D1[:, idx])
        if kind == "cylinder":
            d, wr, ex, th = _cylinder_bounds(*args)
            a0, a1 = _norm(p0[:, idx, :2]), _norm(p1[:, idx, :2])
        else:
            d, wr, nr, lm, ex, th = _sphere_bounds(*args)
            normal = normal.at[:, idx].set(nr)
            long_max = long_max.at[:, idx].set(lm)
            a0, a1 = _norm(p0[:, idx]), _norm(p1[:, idx])
        ri = r[:, idx]
        delta = delta.at[:, idx].set(d)
        wrap = wrap.at[:, idx].set(wr)
        exists = exists.at[:, idx].set(ex)
        through = through.at[:, idx].set(th)
        degenerate = degenerate.at[:, idx].set((a0 < ri) | (a1 < ri) | (ri <= 0))
    bound = TendonStepBound(D0, D1, delta, wrap, normal, long_max, exists)
    return bound, _Through(degenerate, through)


def tendon_step_certificate(model: Model, Q: jax.Array) -> TendonStepCertificate:
    """Where each step's continuity choice is provably right (`TendonStepCertificate`, (T, nwrap)),
    from `tendon_step_bound` and the kernels' aliasing limits (module docstring), with the
    steps that end points inside the surface make certain (module docstring, "Inside")."""
    _check(model, Q)
    return _step_certificate(model, jnp.asarray(Q, model.body_pos.dtype))


# Module-level jits (compiled once per model structure and shapes, reused by direct calls).
@jax.jit
def _step_certificate(model: Model, Q: jax.Array) -> TendonStepCertificate:
    b, th = _bounds(model, Q)
    sphere = jnp.asarray(
        np.asarray([model.wrap_type[w.surface] == "sphere" for w in model.wrap_segments], bool)
    ).reshape(-1)
    cyl_straight = b.exists & (b.delta_rad < CYLINDER_LIMIT_RAD)
    cyl_wrapped = b.exists & (b.wrap_rad < CYLINDER_LIMIT_RAD)
    sph_pos = b.exists & (b.normal_rad < SPHERE_NORMAL_LIMIT_RAD)
    sph_neg = sph_pos & (b.long_arc_max_rad <= SPHERE_LONG_ARC_LIMIT_RAD)
    # MuJoCo's inside wraps (kernels/inside.py) carry nothing: every step is right. A sample
    # with an end point inside the surface is straight whatever the history: every step to it
    # is right.
    inside = jnp.asarray(np.asarray(model.wrap_inside, bool)).reshape(-1)
    certain = inside | th.degenerate
    return TendonStepCertificate(
        jnp.where(sphere, b.exists, cyl_straight) | th.straight | certain,
        jnp.where(sphere, sph_pos, cyl_wrapped) | certain,
        jnp.where(sphere, sph_neg, cyl_wrapped) | certain,
    )


def certified_ok(cert: TendonStepCertificate, side0: jax.Array, side: jax.Array) -> jax.Array:
    """(T, nwrap) bool: every step up to and including t is certified for the side the segment
    had before it (cumulative, like the rollout's ``ok``).

    Args:
        cert: the `TendonStepCertificate` of the trajectory.
        side0: (nwrap,) the side before sample 0 (the rollout's ``state0.side``).
        side: (T, nwrap) the side after each sample (the rollout's states).
    """
    prev = jnp.concatenate([jnp.asarray(side0)[None], jnp.asarray(side)[:-1]], axis=0)
    c = jnp.where(prev == 0, cert.straight, jnp.where(prev > 0, cert.side_pos, cert.side_neg))
    return jax.lax.cummin(c.astype(jnp.int32), axis=0).astype(bool)
