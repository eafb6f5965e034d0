"""Tendon lengths and Jacobians of a `Model`, assembled as MuJoCo's `mj_tendon` does.

A tendon's path is cut into pieces (see `Model.straight_segments` / `Model.wrap_segments`):
straight site -> site pieces and site -> surface -> site wrap segments. Each piece's length is
divided by the divisor of the pulley branch it belongs to (1 before the first pulley) and summed.
A fixed tendon (a path of hinge / slide joints) adds ``coef * qpos`` per joint element to its
length and ``coef`` to its ten_J at the joint's dof (`_fixed_indices`; raw qpos, as MuJoCo).
A spool (`Model.spool_segments`, MuJoCo's mjWRAP_SPOOL) adds the closed-form length of its
anchor -> drum -> fairlead piece (`_spool_path`; no state: the turns follow from the hinge
angle) and, to ten_J, the piece from the point where the tendon leaves the drum (a point of
the drum's body) to the fairlead.
Wrap segments are evaluated by the surface kernels (`wrapjax/_src/kernels/surface.py`) in the
surface's local frame, for a given discrete state per wrap segment (`WrapSegmentState`, shapes
(nwrap,)); `memoryless_wrap_state` gives MuJoCo's own choice at one configuration.

The Jacobian is dL/dqvel (ntendon, nv), with MuJoCo's qvel (ball: local angular velocity; free:
world linear, local angular): `jax.jacfwd` of the lengths at q (+) v (mj_integratePos) at v = 0,
with the discrete wrap state held fixed.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.compiler import materialized, runtime_scalar
from wrapjax._src.kernels.inside import INSIDE_KERNELS
from wrapjax._src.kernels.surface import SURFACE_KERNELS, WrapSegmentPath, WrapSegmentState
from wrapjax._src.numerics import safe_norm_components
from wrapjax._src.tree.kinematics import (
    Frame,
    body_offsets,
    frame_apply,
    frame_closure,
    frame_compose,
    frame_plan,
    m_tvec,
    m_vec,
    mat,
    matvec,
    moving_frames,
    poses_and_dofs,
    quat_to_mat,
    stacked_moving_frames,
    v_add,
    v_cross,
    v_dot,
    v_sub,
    vec,
)
from wrapjax._src.tree.model import Model

__all__ = [
    "JacobianEntries",
    "TendonKinematics",
    "TendonLengths",
    "WrapGeometry",
    "memoryless_state_at",
    "memoryless_wrap_state",
    "tendon_jacobian",
    "tendon_jacobian_entries",
    "tendon_kinematics",
    "tendon_kinematics_batch",
    "tendon_lengths",
    "wrap_geometry",
]


class WrapGeometry(NamedTuple):
    """The endpoints of every wrap segment in its surface's local frame (one configuration).

    Attributes:
        p0: (nwrap, 3) the site before the surface.
        p1: (nwrap, 3) the site after the surface.
        sidesite: (nwrap, 3) the sidesite (zeros where the wrap has none).
        radius: (nwrap,) the surface radius.
    """

    p0: jax.Array
    p1: jax.Array
    sidesite: jax.Array
    radius: jax.Array


class TendonLengths(NamedTuple):
    """Tendon lengths at one configuration for given wrap states.

    Attributes:
        length: (ntendon,) tendon lengths, length unit.
        valid: (ntendon,) the length is the model's: every wrap segment of the tendon admits
            its path for its state (always True for a tendon of sites and pulleys only, and
            for a fixed tendon). A segment with an end site inside its surface
            (`wrap_degenerate`) is straight by MuJoCo's convention, and that straight path is
            valid.
        wrap_length: (nwrap,) length of each wrap segment (straight parts + arc), undivided.
        wrap_angle: (nwrap,) differentiable wrap angle of each wrap segment, rad.
        wrap_valid: (nwrap,) the kernel's `valid` of each wrap segment.
        wrap_degenerate: (nwrap,) an end site of the wrap segment lies inside its surface
            (cylinder: closer to the axis than the radius, i.e. inside the cross-section;
            sphere: inside the sphere; an inside wrap: inside or on the circle), where
            MuJoCo's ``mju_wrap`` returns -1 and the segment is straight by definition.
    """

    length: jax.Array
    valid: jax.Array
    wrap_length: jax.Array
    wrap_angle: jax.Array
    wrap_valid: jax.Array
    wrap_degenerate: jax.Array


def _idx(values) -> jax.Array:
    return jnp.asarray(np.asarray(values, dtype=np.int32).reshape(-1))


# The kernel of each group kind: the surface type, or the surface type + "_inside" for MuJoCo's
# inside wraps (`Model.wrap_inside`, kernels/inside.py).
_KERNELS = {**SURFACE_KERNELS, **INSIDE_KERNELS}


def _kind(model: Model, k: int, w) -> str:
    return model.wrap_type[w.surface] + ("_inside" if model.wrap_inside[k] else "")


def _groups(model: Model) -> list[tuple[str, bool, np.ndarray]]:
    """Static groups of wrap segments that share a kernel kind and sidesite presence."""
    out = []
    for kind in _KERNELS:
        for has_side in (False, True):
            idx = [
                k
                for k, w in enumerate(model.wrap_segments)
                if _kind(model, k, w) == kind and (w.sidesite >= 0) == has_side
            ]
            if idx:
                out.append((kind, has_side, np.asarray(idx, dtype=np.int32)))
    return out


def _fixed_indices(model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Static (nfixed,) index arrays of the fixed tendons' joint elements (`fixed_elements`,
    the order of `Model.fixed_coef`): tendon, qpos address and dof address of the joint."""
    fe = model.fixed_elements
    qadr, dadr = model.jnt_qposadr, model.jnt_dofadr
    return (
        np.asarray([f.tendon for f in fe], np.int64),
        np.asarray([qadr[f.joint] for f in fe], np.int64),
        np.asarray([dadr[f.joint] for f in fe], np.int64),
    )


def _divisors(model: Model, pulleys) -> jax.Array:
    pul = np.asarray(pulleys, dtype=np.int32).reshape(-1)
    if model.pulley_divisor.shape[0] == 0:
        return jnp.ones(pul.shape, model.body_pos.dtype)
    d = model.pulley_divisor[np.maximum(pul, 0)]
    return jnp.where(jnp.asarray(pul >= 0), d, 1.0)


class _Context:
    """Per-configuration evaluation context: on demand (cached), the moving frames at q, the
    world position of each site, the world frame of each surface and the surface-local
    coordinates of the sites (constant where a site and its surface share a moving frame).

    Nothing is traced until read: a model of fixed tendons only (length = sum coef * qpos)
    reads no frame, and the frames computed are only those carrying a site or surface that a
    tendon reads, and the frames above them (`_tendon_frames`; dog, 62 bodies: the unused
    frames took 70 % of the trace, and XLA dropped them as dead code)."""

    def __init__(self, model: Model, q: jax.Array, batch: tuple[int, ...] = ()):
        self.model = model
        self.q = q
        self.batch = batch
        self.plan = frame_plan(model)
        self.site_frame = tuple(self.plan.frame_of[b] for b in model.site_body)
        self.surf_frame = tuple(self.plan.frame_of[b] for b in model.wrap_body)
        self._site_w: dict = {}
        self._surf_w: dict = {}
        self._local: dict = {}

    @functools.cached_property
    def mf(self):
        model, q = self.model, self.q
        only = _tendon_frames(model)
        if self.batch:
            # Batch-last evaluation: XLA:CPU copies cheap arithmetic into every loop that
            # reads it, so each of the many loops reading a frame component re-evaluated the
            # chain of frames above it, sines and cosines of the joint angles included. The
            # joints' sines and cosines are stored once as they are computed, and the finished
            # frames and dof axes once at the end (`materialized`).
            ref = self.ref
            mf = moving_frames(model, q, store=lambda x: materialized(x, ref), only=only)
            frames, axis, anchor = materialized((mf.frames, mf.dof_axis, mf.dof_anchor), ref)
            return mf._replace(frames=frames, dof_axis=axis, dof_anchor=anchor)
        return moving_frames(model, q, only=only)

    @functools.cached_property
    def ref(self) -> jax.Array:
        """A runtime scalar of q (`compiler.runtime_scalar`) for `materialized`."""
        return runtime_scalar(self.q)

    @functools.cached_property
    def _offsets(self):
        return body_offsets(self.model)

    @functools.cached_property
    def site_loc(self) -> jax.Array:
        off_p, off_R = self._offsets
        sb = np.asarray(self.model.site_body, dtype=np.int64)
        return off_p[sb] + jnp.einsum("sij,sj->si", off_R[sb], self.model.site_pos)

    @functools.cached_property
    def _surf_loc(self) -> tuple[jax.Array, jax.Array]:
        model = self.model
        off_p, off_R = self._offsets
        wb = np.asarray(model.wrap_body, dtype=np.int64)
        p = off_p[wb] + jnp.einsum("sij,sj->si", off_R[wb], model.wrap_pos)
        R = jnp.einsum("sij,sjk->sik", off_R[wb], quat_to_mat(model.wrap_quat))
        return p, R

    @property
    def surf_loc_p(self) -> jax.Array:
        return self._surf_loc[0]

    @property
    def surf_loc_R(self) -> jax.Array:
        return self._surf_loc[1]

    def site_world(self, s: int) -> tuple:
        if s not in self._site_w:
            F = self.mf.frames[self.site_frame[s]]
            self._site_w[s] = frame_apply(F, vec(self.site_loc[s]))
        return self._site_w[s]

    def surface_world(self, g: int) -> Frame:
        if g not in self._surf_w:
            local = Frame(vec(self.surf_loc_p[g]), mat(self.surf_loc_R[g]))
            self._surf_w[g] = frame_compose(self.mf.frames[self.surf_frame[g]], local)
        return self._surf_w[g]

    def site_in_surface(self, s: int, g: int) -> tuple:
        key = (s, g)
        if key not in self._local:
            if self.site_frame[s] == self.surf_frame[g]:  # rigidly attached: a constant
                x, c, R = vec(self.site_loc[s]), vec(self.surf_loc_p[g]), mat(self.surf_loc_R[g])
            else:
                x, (c, R) = self.site_world(s), self.surface_world(g)
            self._local[key] = m_tvec(R, v_sub(x, c))
        return self._local[key]

    def point_jacobian_dot(self, u: tuple, x: tuple, d: int):
        """u . (column d of the Jacobian of the point x of a frame moved by dof d)."""
        a = self.mf.dof_axis[d]
        if self.mf.dof_kind[d] == "lin":
            return v_dot(u, a)
        return v_dot(u, v_cross(a, v_sub(x, self.mf.dof_anchor[d])))

    def piece(self, out: dict, w, xs: tuple, fs: int, xe: tuple, fe: int, u: tuple) -> None:
        """Adds w * u . (J(xe) - J(xs)) per dof to `out` (xs on frame fs, xe on frame fe; a dof
        that moves both frames moves the piece rigidly along u: no contribution)."""
        ds, de = self.plan.dofs[fs], self.plan.dofs[fe]
        for d in sorted(de - ds):
            c = w * self.point_jacobian_dot(u, xe, d)
            out[d] = out[d] + c if d in out else c
        for d in sorted(ds - de):
            c = -w * self.point_jacobian_dot(u, xs, d)
            out[d] = out[d] + c if d in out else c


def _tendon_frames(model: Model) -> frozenset:
    """The moving frames (`frame_plan` indices) that the tendons read: those of the sites a
    tendon reads (`_used_sites`) and of the surfaces of its wrap and spool segments, and every
    frame above them."""
    plan = frame_plan(model)
    fs = [plan.frame_of[model.site_body[s]] for s in _used_sites(model)]
    surfs = [w.surface for w in model.wrap_segments] + [s.surface for s in model.spool_segments]
    fs += [plan.frame_of[model.wrap_body[g]] for g in surfs]
    return frame_closure(model, fs)


def _spool_path(A: tuple, P: tuple, r, sign, ref):
    """A spool's length and the point where the tendon leaves the drum, elementwise.

    Args:
        A, P: the anchor and the fairlead in the cylinder's frame (component 3-tuples).
        r: the radius; sign: +1 where the hinge axis is the cylinder's z axis, -1 where it is
            opposite; ref: ``spool_angle + (q_hinge - qpos0_hinge)``, the winding angle that
            the hinge alone would give.

    Returns:
        (length, leaving point (component 3-tuple, cylinder frame): the tangent point while
        wound, the anchor otherwise).

    MuJoCo 4.2's spool (matched to its ten_length / ten_J, tests/test_spool.py): angles are
    measured about the hinge axis. The winding angle ``phi`` is the one congruent mod 2 pi to
    the angle from the fairlead to the anchor that lies within half a turn of `ref`. In the
    plane across the axis, the fairlead at distance d > r leaves the drum along its tangent
    (``tf = sqrt(d^2 - r^2)``, taking ``acos(r / d)`` of the angle); an anchor outside the drum
    (distance ra >= r) reaches it along a tangent too (``ta = sqrt(ra^2 - r^2)``, ``acos(r /
    ra)``), one inside it radially (``r - ra``). While ``psi = |phi| - acos(r/d) - acos(r/ra)``
    (the angle on the drum) is positive the tendon is wound, of length ``sqrt((r - ra or ta +
    r psi + tf)^2 + dz^2)`` (the path developed onto the plane: the axial offset dz from the
    anchor to the fairlead spread over it, a helix); otherwise (paid out, and where the
    fairlead is inside the infinite cylinder, d <= r) it runs straight from the anchor.
    """
    two_pi = 2.0 * jnp.pi
    ax, ay, az = A
    px, py, pz = P
    rel = sign * (jnp.arctan2(ay, ax) - jnp.arctan2(py, px))
    x = rel - ref
    phi = ref + (x - two_pi * jax.lax.stop_gradient(jnp.round(x / two_pi)))
    rr = r * r
    d2 = px * px + py * py
    ra2 = ax * ax + ay * ay
    out = d2 > rr  # the fairlead outside the infinite cylinder
    uf = jnp.where(out, d2 - rr, 0.0)
    tf = jnp.sqrt(jnp.where(out, uf, 1.0))
    bf = jnp.arctan2(tf, r)  # acos(r / d)
    a_out = ra2 >= rr
    ua = jnp.where(a_out, ra2 - rr, 0.0)
    ba = jnp.where(a_out, jnp.arctan2(jnp.sqrt(ua), r), 0.0)
    # The tangents' lengths less the arcs they take (smooth where an end nears the surface).
    ga = jnp.where(a_out, _tangent_less_arc(ua, r), r - jnp.sqrt(ra2))
    psi = jnp.abs(phi) - bf - ba
    wound = out & (psi > 0)
    dev = ga + _tangent_less_arc(uf, r) + r * jnp.abs(phi)  # developed length while wound
    dz = pz - az
    L_w = safe_norm_components(jnp.where(wound, dev, 1.0), dz)
    L_s = safe_norm_components(px - ax, py - ay, dz)
    phi_t = jnp.arctan2(py, px) + sign * jnp.sign(phi) * bf
    frac = jnp.where(wound, (dev - tf) / jnp.where(wound, dev, 1.0), 0.0)
    T = tuple(
        jnp.where(wound, t, a)
        for t, a in zip((r * jnp.cos(phi_t), r * jnp.sin(phi_t), az + dz * frac), A, strict=True)
    )
    return jnp.where(wound, L_w, L_s), T


@jax.custom_jvp
def _tangent_less_arc(u, r):
    """``sqrt(u) - r atan(sqrt(u) / r)`` (u = rho^2 - r^2 >= 0 for a point at distance rho from
    the axis: its tangent's length less the arc it takes), with the derivatives written out:
    finite where u = 0 (a point on the surface), where those of the two terms are not."""
    t = jnp.sqrt(u)
    return t - r * jnp.arctan2(t, r)


@_tangent_less_arc.defjvp
def _tangent_less_arc_jvp(primals, tangents):
    u, r = primals
    du, dr = tangents
    t = jnp.sqrt(u)
    s = u + r * r
    y = t - r * jnp.arctan2(t, r)
    return y, du * t / (2.0 * s) + dr * (r * t / s - jnp.arctan2(t, r))


def _spool_params(model: Model, q: jax.Array, batch: tuple[int, ...] = ()):
    """Per spool (`spool_segments` order): the radius, the sign of the hinge axis along the
    cylinder's z axis and `_spool_path`'s ref, as (nspool, 1, ...) / (nspool, *batch) arrays
    (broadcast against (nspool, *batch))."""
    sp = model.spool_segments
    g = np.asarray([s.surface for s in sp], np.int64)
    j = np.asarray([s.joint for s in sp], np.int64)
    qa = np.asarray([model.jnt_qposadr[k] for k in j], np.int64)
    z = quat_to_mat(model.wrap_quat[g])[:, :, 2]
    sign = jax.lax.stop_gradient(jnp.sign(jnp.sum(model.jnt_axis[j] * z, axis=-1)))
    ref = _col(model.spool_angle - model.qpos0[qa], batch) + q[qa]
    return _col(model.wrap_radius[g], batch), _col(sign, batch), ref


def _unit(d: tuple) -> tuple:
    """d / |d| (0 where d = 0, finite gradients)."""
    n = safe_norm_components(*d)
    nz = n > 0
    inv = jnp.where(nz, 1.0 / jnp.where(nz, n, 1.0), 0.0)
    return tuple(c * inv for c in d)


def wrap_geometry(model: Model, q: jax.Array) -> WrapGeometry:
    """Local-frame endpoints and sidesites of every wrap segment at configuration q (nq,)."""
    if _use_gather(model) and model.wrap_segments:
        return _wrap_geometry_gathered(_Gathered(model, q))
    return _wrap_geometry(_Context(model, q))


def _wrap_geometry(ctx: _Context) -> WrapGeometry:
    model = ctx.model
    ws = model.wrap_segments
    dt = model.body_pos.dtype
    if not ws:
        z = jnp.zeros((0, 3), dt)
        return WrapGeometry(z, z, z, jnp.zeros((0,), dt))
    zero = (jnp.zeros((), dt),) * 3
    p0 = _comp_stack([ctx.site_in_surface(w.site0, w.surface) for w in ws], dt)
    p1 = _comp_stack([ctx.site_in_surface(w.site1, w.surface) for w in ws], dt)
    side = _comp_stack(
        [ctx.site_in_surface(w.sidesite, w.surface) if w.sidesite >= 0 else zero for w in ws],
        dt,
    )
    surf = _idx([w.surface for w in ws])
    return WrapGeometry(p0, p1, side, model.wrap_radius[surf])


def _rows(xs, batch: tuple[int, ...] = (), dtype=None) -> jax.Array:
    """jnp.stack(xs) of arrays of shape `batch` (None: a row of zeros). With a batch (the
    batch-last evaluation) the rows are written one by one into a zero buffer (`_blocks`,
    in-place dynamic_update_slice): XLA:CPU then emits one contiguous, vectorised loop per row
    instead of fusing every row's producer into one element-by-element concatenation loop."""
    if dtype is None:
        dtype = next(jnp.asarray(x).dtype for x in xs if x is not None)
    if not batch:
        return jnp.stack([jnp.zeros((), dtype) if x is None else jnp.asarray(x, dtype) for x in xs])
    parts = [(i, jnp.broadcast_to(jnp.asarray(x, dtype), batch)[None])
             for i, x in enumerate(xs) if x is not None]  # fmt: skip
    return _blocks(parts, (len(xs), *batch), dtype)


def _comp_stack(rows, dt, batch: tuple[int, ...] = ()) -> jax.Array:
    """(g, *batch, 3) array of g component 3-tuples (components of shape `batch` or
    broadcastable to it), stacked per component (so that the kernels' component split is a
    slice of this stack, which XLA folds away)."""
    return jnp.stack(
        [
            jnp.stack([jnp.broadcast_to(jnp.asarray(r[i], dt), batch) for r in rows])
            for i in range(3)
        ],
        axis=-1,
    )


def _wrap_segments_eval(ctx: _Context, state: WrapSegmentState | None, want_path: bool = True):
    """Per wrap segment (wrap order): its state (the given one, or MuJoCo's memoryless choice
    when `state` is None) and its `WrapSegmentPath`, as lists of per-segment fields (the
    path's tangent points as component 3-tuples, not (..., 3) arrays). The kernels run once
    per static group (surface type, sidesite presence) on the group's stacked
    local points; the inputs and outputs are gathered and scattered by static slices only."""
    model = ctx.model
    ws = model.wrap_segments
    dt = model.body_pos.dtype
    zero = (jnp.zeros((), dt),) * 3
    states: list = [None] * len(ws)
    paths: list = [None] * len(ws)
    for kind, has_side, idx in _groups(model):
        mod = _KERNELS[kind]
        mem = [int(k) for k in idx]
        b = ctx.batch
        p0 = _comp_stack([ctx.site_in_surface(ws[k].site0, ws[k].surface) for k in mem], dt, b)
        p1 = _comp_stack([ctx.site_in_surface(ws[k].site1, ws[k].surface) for k in mem], dt, b)
        radius = jnp.stack([model.wrap_radius[ws[k].surface] for k in mem])
        radius = radius.reshape(radius.shape + (1,) * len(b))
        if state is None:
            side = None
            if has_side:
                side = _comp_stack(
                    [
                        ctx.site_in_surface(ws[k].sidesite, ws[k].surface)
                        if ws[k].sidesite >= 0
                        else zero
                        for k in mem
                    ],
                    dt,
                    b,
                )
            st = mod.memoryless_state(
                jax.lax.stop_gradient(p0),
                jax.lax.stop_gradient(p1),
                jax.lax.stop_gradient(radius),
                None if side is None else jax.lax.stop_gradient(side),
            )
            if b:
                # Stored once: the side choice is cheap arithmetic that XLA would copy into
                # every loop reading the states (the path kernels, the Jacobian rows).
                st = materialized(WrapSegmentState(*st), ctx.ref)
        else:
            st = WrapSegmentState(*[_rows([f[k] for k in mem], b) for f in state])
        wp = mod.path(p0, p1, radius, st) if want_path else None
        for j, k in enumerate(mem):
            states[k] = WrapSegmentState(*[f[j] for f in st])
            if want_path:
                # Tangent points as component tuples, each one static slice of the kernel's
                # (g, ..., 3) output (XLA then folds the kernel's stack away).
                paths[k] = WrapSegmentPath(
                    wp.length[j],
                    tuple(wp.tangent0[j, ..., i] for i in range(3)),
                    tuple(wp.tangent1[j, ..., i] for i in range(3)),
                    wp.angle[j],
                    wp.valid[j],
                    wp.degenerate[j],
                )
    return states, paths


def memoryless_state_at(model: Model, q: jax.Array) -> WrapSegmentState:
    """MuJoCo's own discrete choice for every wrap segment at configuration q (nq,), (nwrap,)
    fields, no gradient (as `memoryless_wrap_state(model, wrap_geometry(model, q))`)."""
    if not model.wrap_segments:
        return _empty_state(model.body_pos.dtype)
    if _use_gather(model):
        st, _ = _wrap_arrays(_Gathered(model, q), None, want_path=False)
        return jax.lax.stop_gradient(st)
    states, _ = _wrap_segments_eval(_Context(model, q), None, want_path=False)
    st = WrapSegmentState(*[jnp.stack(list(f)) for f in zip(*states, strict=True)])
    return jax.lax.stop_gradient(st)


def memoryless_wrap_state(model: Model, geom: WrapGeometry) -> WrapSegmentState:
    """MuJoCo's own discrete choice for every wrap segment, (nwrap,) fields, no gradient."""
    geom = jax.lax.stop_gradient(geom)
    return _dispatch(
        model,
        lambda mod, g, has_side: mod.memoryless_state(
            g.p0, g.p1, g.radius, g.sidesite if has_side else None
        ),
        geom,
        _empty_state(geom.p0.dtype),
    )


def _empty_state(dtype, batch: tuple[int, ...] = ()) -> WrapSegmentState:
    zi = jnp.zeros((0, *batch), jnp.int32)
    return WrapSegmentState(zi, zi, jnp.zeros((0, *batch), dtype), jnp.zeros((0, *batch), bool))


def _dispatch(model: Model, fn, geom: WrapGeometry, empty, *extra):
    """Calls `fn(kernel_module, geom_sub, has_side, *extra_sub)` per static group of wrap
    segments along the last wrap axis and scatters the results back to wrap order."""
    groups = _groups(model)
    if not groups:
        return empty
    parts, order = [], []
    for kind, has_side, idx in groups:
        j = jnp.asarray(idx)

        def take(x, j=j):
            return jax.tree_util.tree_map(lambda a: a[j], x)

        parts.append(fn(_KERNELS[kind], take(geom), has_side, *[take(e) for e in extra]))
        order.append(idx)
    inv = jnp.asarray(np.argsort(np.concatenate(order)))
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=0)[inv], *parts)


class TendonKinematics(NamedTuple):
    """Tendon lengths and their Jacobian at one configuration for given wrap states.

    Attributes:
        lengths: the `TendonLengths`.
        jacobian: (ntendon, nv) dL/dqvel (MuJoCo's ten_J convention, dense).
        state: (nwrap,) fields, the wrap states used (the given ones, or MuJoCo's memoryless
            choice at q when none was given; no gradient).
    """

    lengths: TendonLengths
    jacobian: jax.Array
    state: WrapSegmentState


def tendon_lengths(model: Model, q: jax.Array, state: WrapSegmentState) -> TendonLengths:
    """Tendon lengths at configuration q (nq,) for the discrete wrap states `state` ((nwrap,)
    fields, held fixed: no gradient flows through them)."""
    return _evaluate(model, q, state, jacobian=False).lengths


def tendon_jacobian(model: Model, q: jax.Array, state: WrapSegmentState) -> jax.Array:
    """dL/dqvel (ntendon, nv) at q (nq,) for fixed wrap states (MuJoCo's ten_J, dense).

    Closed form (envelope theorem): the length of a taut path is stationary in its tangent
    points, so its derivative is that of the path with every point held fixed in the body that
    carries it: the sum over the path's straight pieces of ``u . (J(end) - J(start))`` (``u``
    the piece's unit direction; ``J`` the point Jacobian of a site, or of a tangent point as a
    point of the surface's body; the arc on the surface moves rigidly), divided by the pulley
    divisor of the piece's branch. Point Jacobians from the dofs' world axes (MuJoCo's mj_jac):
    a rotation dof ``a x (x - anchor)``, a translation ``a``.
    """
    return _evaluate(model, q, state, jacobian=True).jacobian


def tendon_kinematics(
    model: Model, q: jax.Array, state: WrapSegmentState | None = None
) -> TendonKinematics:
    """`tendon_lengths` and `tendon_jacobian` at q (nq,) in one pass (shared kinematics), for
    the wrap states `state` ((nwrap,) fields, held fixed), or for MuJoCo's memoryless choice at
    q when `state` is None (as `tendon_state`; the choice is returned in `.state`)."""
    return _evaluate(model, q, state, jacobian=True)


# `tendon_kinematics_batch`: at most this many poses are evaluated together (batch axis last;
# a chunk's intermediates then stay in cache), in `BATCH_LANES` independent chunks per step of
# a lax.map (XLA:CPU runs independent work on separate cores; one lane leaves the second core
# half idle). 10^5 poses, 2-core Xeon, float32: finger 1.06e6 poses/s (vmap) -> 1.28e6 (one
# lane of 8192) -> 1.51e6 (two lanes), elbow 1.69e6 (one lane) -> 2.08e6 (two). A second lane
# doubles the compile time, so it is used only when N > chunk.
BATCH_CHUNK = 8192
BATCH_LANES = 2
# The gathered (large-model) path's defaults: myolegs, float32 sparse, 10^5 poses, one lane,
# 2-core AMD EPYC: chunks of 1512 (-> 1496) 342 ms, 1000 360 ms, 2008 1.13x and 2520 1.34x the
# time of 1512, 4096 (-> 4008) 464 ms; two lanes doubled the compile without a gain.
GATHER_CHUNK = 1512
GATHER_LANES = 1


def tendon_kinematics_batch(
    model: Model,
    Q: jax.Array,
    state: WrapSegmentState | None = None,
    *,
    chunk: int | None = None,
    lanes: int | None = None,
    sparse_jacobian: bool = False,
    out: TendonKinematics | None = None,
) -> TendonKinematics:
    """`tendon_kinematics` at every configuration of a batch, equal to
    ``jax.vmap(lambda q, s: tendon_kinematics(model, q, s))(Q, state)`` (to rounding), faster.

    Args:
        model: the `Model` (not batched).
        Q: (N, nq) configurations (independent poses: no history is carried; for trajectories
            with wrap memory use `tendon_rollout`).
        state: (N, nwrap) fields, the wrap states to hold fixed, or None for MuJoCo's
            memoryless choice at each pose.
        chunk: at most this many poses are evaluated together (a static int >= 1; memory and
            cache use grow with it). None: `BATCH_CHUNK`, or `GATHER_CHUNK` for a model on
            the gathered (large-model) path.
        lanes: independent chunks per step (a static int >= 1; XLA runs them concurrently;
            each adds one copy of the graph to the compile), used when N > chunk. None:
            `BATCH_LANES`, or `GATHER_LANES` on the gathered path.
        sparse_jacobian: return only ten_J's entries that can be nonzero, (N, nnz) in the
            order of `tendon_jacobian_entries(model)` (as MuJoCo's sparse ten_J; much less
            memory for a model with many tendons: myolegs 356 of 80 x 28 entries).
        out: a result of the same shapes and dtypes (an earlier call's, with the same model,
            N, ``state`` given or not, and ``sparse_jacobian``) whose memory the outputs
            reuse: donate it (``jax.jit(f, donate_argnames="out")``) and XLA writes this
            call's values into its buffers, with no fresh allocation (myolegs, 10^5 poses:
            174 MB of fresh pages, ~15 % of the call) and no zero fill; its values are never
            read. Without donation XLA copies it first (slower than None). None: fresh
            outputs.

    Returns:
        `TendonKinematics` with a leading batch axis on every field: lengths (N, ntendon),
        jacobian (N, ntendon, nv) (or (N, nnz) with `sparse_jacobian`), state (N, nwrap).

    How: the single-configuration graph is evaluated once per chunk with every scalar an
    array of the chunk's poses (batch axis last, so that XLA's loops run over contiguous
    poses), the outputs written row by row and materialised before the final transposes
    (`compiler.materialized`). Models on the gathered (large-model) path are evaluated batch-
    last as well, on arrays of (entries, poses), with ten_J's possibly nonzero entries carried
    per chunk and spread into the dense (N, ntendon, nv) once at the end. Differentiable (jvp,
    grad) in the model's arrays and in Q.
    """
    Q = jnp.asarray(Q)
    if Q.ndim != 2 or Q.shape[1] != model.nq:
        raise ValueError(f"Q: expected shape (N, {model.nq}), got {Q.shape}")
    for name, v in (("chunk", chunk), ("lanes", lanes)):
        if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 1):
            raise ValueError(f"{name}: expected an int >= 1 or None, got {v!r}")
    n = Q.shape[0]
    if state is not None:
        state = WrapSegmentState(*[jnp.asarray(f) for f in state])
        for name, f in zip(WrapSegmentState._fields, state, strict=True):
            if f.shape != (n, model.nwrap):
                raise ValueError(
                    f"state.{name}: expected shape ({n}, {model.nwrap}), got {f.shape}"
                )
    if not isinstance(sparse_jacobian, bool):
        raise ValueError(f"sparse_jacobian: expected a bool, got {sparse_jacobian!r}")
    if out is not None:
        _check_out(out, _batch_jit.eval_shape(model, Q, state, chunk, lanes, sparse_jacobian))
    return _batch_jit(model, Q, state, chunk, lanes, sparse_jacobian, out)


def _check_out(out, expected: TendonKinematics) -> None:
    """Refuse an `out` that is not a `TendonKinematics` of the `expected` shapes and dtypes
    (ValueError naming the field)."""
    if not isinstance(out, TendonKinematics):
        raise ValueError(f"out: expected a TendonKinematics or None, got {type(out).__name__}")
    got = jax.tree_util.tree_leaves_with_path(out)
    want = jax.tree_util.tree_leaves_with_path(expected)
    if [k for k, _ in got] != [k for k, _ in want]:
        raise ValueError(
            "out: expected the fields of this call's result (same state and sparse_jacobian)"
        )
    for (key, x), (_, y) in zip(got, want, strict=True):
        name = "out." + jax.tree_util.keystr(key, simple=True, separator=".")
        shape, dtype = getattr(x, "shape", None), getattr(x, "dtype", None)
        if shape != y.shape or dtype != y.dtype:
            raise ValueError(f"{name}: expected shape {y.shape} {y.dtype}, got {shape} {dtype}")


class JacobianEntries(NamedTuple):
    """The entries of ten_J that can be nonzero (static, numpy): the layout of
    `tendon_kinematics_batch(..., sparse_jacobian=True)`'s jacobian (N, nnz).

    Attributes:
        tendon: (nnz,) int, each entry's tendon (row of ten_J), sorted with `dof`.
        dof: (nnz,) int, each entry's dof (column of ten_J).
        shape: (ntendon, nv), the dense ten_J's shape.
    """

    tendon: np.ndarray
    dof: np.ndarray
    shape: tuple[int, int]

    def dense(self, values: jax.Array) -> jax.Array:
        """(..., ntendon, nv) ten_J from the (..., nnz) entry values (zeros elsewhere)."""
        values = jnp.asarray(values)
        if values.ndim < 1 or values.shape[-1] != self.tendon.size:
            raise ValueError(
                f"values: expected shape (..., {self.tendon.size}), got {values.shape}"
            )
        nt, nv = self.shape
        col = np.full(nt * nv, self.tendon.size, np.int64)
        col[self.tendon * nv + self.dof] = np.arange(self.tendon.size)
        zero = jnp.zeros((*values.shape[:-1], 1), values.dtype)
        return jnp.concatenate([values, zero], axis=-1)[..., col].reshape(
            *values.shape[:-1], nt, nv
        )


def tendon_jacobian_entries(model: Model) -> JacobianEntries:
    """The `JacobianEntries` of the model: the (tendon, dof) pairs where ten_J can be nonzero
    (a dof that moves a straight piece's ends differently; a dof moving both ends of every
    piece of a tendon moves it rigidly and is left out; a fixed tendon's joints' dofs), sorted
    row-major."""
    _, present, _ = _jacobian_entries(model)
    nv = max(model.nv, 1)
    return JacobianEntries(present // nv, present % nv, (model.ntendon, model.nv))


def _batch(model: Model, Q: jax.Array, state, chunk, lanes, sparse: bool, out=None):
    if _use_gather(model):
        return _batch_gathered(
            model, Q, state, chunk or GATHER_CHUNK, lanes or GATHER_LANES, sparse, out
        )
    if not sparse:
        return _chunked(
            lambda q, s: _batch_chunk(model, q, s),
            Q, state, chunk or BATCH_CHUNK, lanes or BATCH_LANES, out,
        )  # fmt: skip
    _, present, _ = _jacobian_entries(model)

    def fn(q, s):
        k = _batch_chunk(model, q, s)
        return k._replace(jacobian=k.jacobian.reshape(q.shape[0], -1)[:, present])

    return _chunked(fn, Q, state, chunk or BATCH_CHUNK, lanes or BATCH_LANES, out)


# Module-level: compiled once per model structure, shapes, dtypes and static options, and
# reused by later direct calls (inlined under an outer jit, which may donate `out`).
_batch_jit = jax.jit(_batch, static_argnums=(3, 4, 5))


def _chunk_size(c: int, chunk: int) -> int:
    """The chunk length used for at least c poses a chunk (c <= chunk): c rounded up to 8 times
    an odd number, or down to the largest such number <= chunk where that is larger (chunk
    itself when below 8). The batch-last arrays are (entries, c) rows, and
    rows 8 * odd poses apart keep XLA:CPU's vector loops free of remainders (10^5 myolegs poses
    in chunks of 1500: 1.13x the time of chunks of 1000) and spread over the cache sets: rows
    a power of two apart alias (chunks of 1024 or 2048: 1.7x the time of 1000)."""
    if chunk < 8:
        return min(c, chunk)
    a = -(-c // 8)
    a += 1 - a % 2
    if 8 * a > chunk:
        a = chunk // 8
        a -= 1 - a % 2
    return 8 * a


def _output_buffers(shapes, Q: jax.Array):
    """(N, ...) buffers for the outputs `shapes` (leading axis the chunk's poses; N = len(Q))
    of `_chunked`, whose loop overwrites every row: zeros broadcast from the column
    ``Q[:, :1] * 0`` rather than from a constant. XLA:CPU fills a constant broadcast on one
    thread before the loop (myolegs' 142 MB of ten_J entries: ~50 ms of first-touch page
    faults on one core) but splits a loop fusion over Q's rows between its threads (A/B: the
    whole batch 1.09x faster). Q's values never reach the outputs (NaN rows are overwritten
    like the others)."""
    n = Q.shape[0]
    if Q.shape[1] == 0:  # no column to broadcast (a model without joints)
        return jax.tree_util.tree_map(lambda y: jnp.zeros((n, *y.shape[1:]), y.dtype), shapes)
    column = Q[:, :1] * 0

    def buffer(y):
        z = column.astype(y.dtype).reshape((n,) + (1,) * (len(y.shape) - 1))
        return jnp.broadcast_to(z, (n, *y.shape[1:]))

    return jax.tree_util.tree_map(buffer, shapes)


def _into(y: jax.Array, buffer: jax.Array | None) -> jax.Array:
    """y written over all of `buffer` (same shape; None: y itself): the computation then
    reads the buffer, so that jit keeps a donated one (it drops unused arguments) and XLA
    writes y into its memory."""
    if buffer is None:
        return y
    return jax.lax.dynamic_update_slice(buffer, y.astype(buffer.dtype), (0,) * y.ndim)


def _chunked(fn, Q: jax.Array, state, chunk: int, lanes: int, out=None):
    """fn(Qc, state_c) (outputs with a leading pose axis) over chunks of at most `chunk` poses
    of Q, `lanes` chunks per step of a loop, each chunk's outputs written in place into the
    (N, ...) outputs. The last chunk starts at N - c (c the chunk length), overlapping the one
    before it (those poses are evaluated twice and written with the same values): no padded
    copy of Q, and no copy of the outputs to drop a padding (on myolegs' 142 MB ten_J entries
    that copy cost 1.25x the time of 10^5 poses). `out`: arrays of the outputs' shapes (None
    leaves: fresh ones) the loop writes into instead of fresh buffers (`_output_buffers`)."""
    n = Q.shape[0]
    if n <= chunk:
        y = fn(Q, state)
        return y if out is None else jax.tree_util.tree_map(_into, y, out)
    lanes = min(lanes, -(-n // chunk))
    steps = -(-n // (lanes * chunk))
    c = _chunk_size(-(-n // (lanes * steps)), chunk)
    steps = -(-n // (lanes * c))

    def part(x, start):
        return jax.lax.dynamic_slice_in_dim(x, start, c, axis=0)

    def chunk_at(start):
        st = None if state is None else WrapSegmentState(*[part(f, start) for f in state])
        return fn(part(Q, start), st)

    init = _output_buffers(jax.eval_shape(chunk_at, 0), Q)
    if out is not None:
        init = jax.tree_util.tree_map(lambda b, o: b if o is None else o, init, out)

    def step(i, out):
        for lane in range(lanes):
            start = jnp.minimum((i * lanes + lane) * c, n - c)
            y = chunk_at(start)
            out = jax.tree_util.tree_map(
                lambda o, v, start=start: jax.lax.dynamic_update_slice_in_dim(o, v, start, 0),
                out,
                y,
            )
        return out

    return jax.lax.fori_loop(0, steps, step, init)


def _batch_vmap(model: Model, Q: jax.Array, state) -> TendonKinematics:
    return jax.vmap(lambda q, s: _evaluate(model, q, s, True))(Q, state)  # state: None too


def _batch_chunk(model: Model, Q: jax.Array, state) -> TendonKinematics:
    if Q.shape[0] == 0:
        return _batch_vmap(model, Q, state)
    st = None if state is None else WrapSegmentState(*[f.T for f in state])
    k = _evaluate(model, Q.T, st, True, batch=(Q.shape[0],))
    k = materialized(k, runtime_scalar(Q))
    return jax.tree_util.tree_map(lambda y: jnp.moveaxis(y, -1, 0), k)


def _evaluate(
    model: Model,
    q: jax.Array,
    state: WrapSegmentState | None,
    jacobian: bool,
    batch: tuple[int, ...] = (),
):
    """The tendon kinematics at q (nq,), or with `batch` at q (nq, *batch) with the batch axes
    LAST (state fields (nwrap, *batch); outputs (..., *batch)): the same graph, each scalar of
    the single-configuration evaluation then a `batch`-shaped array."""
    if state is not None:
        state = jax.lax.stop_gradient(WrapSegmentState(*state))
    q = jnp.asarray(q)
    if q.shape != (model.nq, *batch):
        raise ValueError(f"q: expected shape {(model.nq, *batch)}, got {q.shape}")
    if _use_gather(model):
        return _evaluate_gathered(model, q, state, jacobian, batch)
    ctx = _Context(model, q, batch)
    dt = model.body_pos.dtype
    nt, nv = model.ntendon, model.nv
    ten_L: list = [[] for _ in range(nt)]
    ten_J: list = [{} for _ in range(nt)]
    ss = model.straight_segments
    if ss:
        div = _divisors(model, [s.pulley for s in ss])
        for k, sg in enumerate(ss):
            x0, x1 = ctx.site_world(sg.site0), ctx.site_world(sg.site1)
            d = v_sub(x1, x0)
            ten_L[sg.tendon].append(safe_norm_components(*d) / div[k])
            if jacobian:
                f0, f1 = ctx.site_frame[sg.site0], ctx.site_frame[sg.site1]
                if ctx.plan.dofs[f0] != ctx.plan.dofs[f1]:
                    ctx.piece(ten_J[sg.tendon], 1.0 / div[k], x0, f0, x1, f1, _unit(d))
    ws = model.wrap_segments
    if ws:
        st_list, wp_list = _wrap_segments_eval(ctx, state)
        div = _divisors(model, [w.pulley for w in ws])
        for k, w in enumerate(ws):
            wpk = wp_list[k]
            ten_L[w.tendon].append(wpk.length / div[k])
            if not jacobian:
                continue
            f0, f1, fg = ctx.site_frame[w.site0], ctx.site_frame[w.site1], ctx.surf_frame[w.surface]
            dofs = ctx.plan.dofs
            if dofs[f0] == dofs[f1] == dofs[fg]:
                continue
            x0, x1 = ctx.site_world(w.site0), ctx.site_world(w.site1)
            straight: dict = {}
            if dofs[f0] != dofs[f1]:
                ctx.piece(straight, 1.0, x0, f0, x1, f1, _unit(v_sub(x1, x0)))
            wrapped: dict = {}
            G = ctx.surface_world(w.surface)
            if dofs[f0] != dofs[fg]:
                T0 = frame_apply(G, wpk.tangent0)
                ctx.piece(wrapped, 1.0, x0, f0, T0, fg, _unit(v_sub(T0, x0)))
            if dofs[fg] != dofs[f1]:
                T1 = frame_apply(G, wpk.tangent1)
                ctx.piece(wrapped, 1.0, T1, fg, x1, f1, _unit(v_sub(x1, T1)))
            is_w = st_list[k].side != 0
            out = ten_J[w.tendon]
            for d in set(straight) | set(wrapped):
                c = jnp.where(is_w, wrapped.get(d, 0.0), straight.get(d, 0.0)) / div[k]
                out[d] = out[d] + c if d in out else c
    sp = model.spool_segments
    if sp:  # spools: a closed-form length; ten_J from the leaving point to the fairlead
        div = _divisors(model, [s.pulley for s in sp])
        rad, sign, ref = _spool_params(model, q, batch)
        for k, s in enumerate(sp):
            A = ctx.site_in_surface(s.site0, s.surface)
            P = ctx.site_in_surface(s.site1, s.surface)
            L, T = _spool_path(A, P, rad[k], sign[k], ref[k])
            ten_L[s.tendon].append(L / div[k])
            fg, f1 = ctx.surf_frame[s.surface], ctx.site_frame[s.site1]
            if jacobian and ctx.plan.dofs[fg] != ctx.plan.dofs[f1]:
                Tw = frame_apply(ctx.surface_world(s.surface), T)
                x1 = ctx.site_world(s.site1)
                ctx.piece(ten_J[s.tendon], 1.0 / div[k], Tw, fg, x1, f1, _unit(v_sub(x1, Tw)))
    if model.fixed_elements:  # fixed tendons: coef * qpos per joint, ten_J = coef at its dof
        ft, fq, fd = _fixed_indices(model)
        for k in range(ft.size):
            c = model.fixed_coef[k]
            ten_L[ft[k]].append(c * q[fq[k]])
            if jacobian:
                out, d = ten_J[ft[k]], int(fd[k])
                out[d] = out[d] + c if d in out else c
    L = (
        _rows([sum(parts[1:], parts[0]) if parts else None for parts in ten_L], batch, dt)
        if nt
        else (jnp.zeros((0, *batch), dt))
    )
    valid = jnp.ones((nt, *batch), bool)
    if ws:
        wlen = _rows([p.length for p in wp_list], batch)
        wang = _rows([p.angle for p in wp_list], batch)
        wval = _rows([p.valid for p in wp_list], batch)
        wdeg = _rows([p.degenerate for p in wp_list], batch)
        per_t: list = [[] for _ in range(nt)]
        for k, w in enumerate(ws):
            per_t[w.tendon].append(wp_list[k].valid)
        valid = _rows(
            [functools.reduce(jnp.logical_and, v) if v else True for v in per_t], batch, bool
        )
        tl = TendonLengths(L, valid, wlen, wang, wval, wdeg)
        mstate = WrapSegmentState(*[_rows(list(f), batch) for f in zip(*st_list, strict=True)])
    else:
        z = jnp.zeros((0, *batch), dt)
        zb = jnp.zeros((0, *batch), bool)
        tl = TendonLengths(L, valid, z, z, zb, zb)
        mstate = _empty_state(dt, batch)
    if not jacobian:
        return TendonKinematics(tl, None, mstate)
    if nt and nv:
        J = _rows([row.get(d) for row in ten_J for d in range(nv)], batch, dt)
        J = J.reshape(nt, nv, *batch)
    else:
        J = jnp.zeros((nt, nv, *batch), dt)
    return TendonKinematics(tl, J, mstate)


# --------------------------------------------------------------------------------------------
# The gathered evaluation (large models). The per-site / per-dof Python loops above unroll
# into the traced graph (a few scalar operations per site component and per dof of every
# piece), which is the fastest layout for a small model under vmap but makes a large model's
# graph (myolegs: 80 tendons) slow to compile. At or above `GATHER_MIN_PIECES` straight +
# wrap segments the same quantities are computed on arrays: the moving frames stacked,
# sites / surfaces / tangent points gathered with static index arrays, the Jacobian from the
# (piece, dof) pairs that move, lengths and Jacobian summed per entry by static gathers
# (`_gather_sums`). Same formulas,
# same kernels (one call per static group), the same results to rounding.

GATHER_MIN_PIECES = 40


def _use_gather(model: Model) -> bool:
    pieces = len(model.straight_segments) + len(model.wrap_segments) + len(model.spool_segments)
    return pieces >= GATHER_MIN_PIECES


def _col(x, batch: tuple[int, ...]) -> jax.Array:
    """A per-entry (k,) array shaped (k, 1, ...) to broadcast against (k, *batch)."""
    x = jnp.asarray(x)
    return jnp.reshape(x, x.shape + (1,) * len(batch))


def _take(v, idx: np.ndarray):
    """The static rows idx of every component array of v (a component tuple, or nested)."""
    return jax.tree_util.tree_map(lambda c: c[idx], v)


def _frame_points(Fp, FR, frame_of: np.ndarray, loc: jax.Array, batch, point: bool = True):
    """World components ((k, *batch) each) of k points (point=False: directions) with local
    coordinates loc (k, 3) in their frames frame_of (k,) (static), from the frames' stacked
    components Fp, FR ((nframe, *batch) each). Where the entries come in long runs on one
    frame (MuJoCo orders sites by body: myolegs' 324 sites in 11 runs), per run the frame's
    rows broadcast against the run's coordinates, written into the run's rows (`_blocks`: no
    gathers; row gathers of the frames took 1.4x the time of the whole batch); in short runs
    (myolegs' 30 surfaces in 14 runs), one row gather of the frames per component (a loop per
    run and component: 1.1x the time)."""
    k = frame_of.size
    starts = np.flatnonzero(np.diff(frame_of, prepend=-1)) if k else np.zeros(0, np.int64)

    def comp(i, f, rows):  # component i of the points `rows` of loc on the frame rows f
        x = sum(FR[i][j][f] * _col(loc[rows, j], batch) for j in range(3))
        return x + Fp[i][f] if point else x

    if k < _MIN_RUN * starts.size:
        f = np.asarray(frame_of, np.int64)
        return tuple(comp(i, f, slice(None)) for i in range(3))
    ends = np.append(starts[1:], k).astype(np.int64)
    return tuple(
        _blocks(
            [
                (int(a), comp(i, int(frame_of[a]), slice(a, b)))
                for a, b in zip(starts, ends, strict=True)
            ],
            (k, *batch),
            loc.dtype,
        )
        for i in range(3)
    )


# `_frame_points` writes blocks per run of entries on one frame when the runs are at least
# this long on average, and gathers the frames' rows otherwise.
_MIN_RUN = 8


def _blocks(parts, shape: tuple[int, ...], dtype) -> jax.Array:
    """An array of `shape` from its row blocks [(first row, (rows, *shape[1:]) block)] that
    cover it, each written into a zero buffer (dynamic_update_slice; XLA:CPU turns the writes
    into pads and adds). Measured on myolegs' sites: as fast as gathering the frames' rows and
    storing the result (A/B 0.97-1.0x), without the stored copy."""
    buf = jnp.zeros(shape, dtype)
    for a, x in parts:
        x = jnp.broadcast_to(jnp.asarray(x, dtype), (x.shape[0], *shape[1:]))
        buf = jax.lax.dynamic_update_slice_in_dim(buf, x, a, 0)
    return buf


class _Gathered:
    """Array form of `_Context`, component by component: vectors are 3-tuples and rotations
    3 x 3 tuples (rows) of arrays of shape (k, *batch) (k the entries, batch the trailing
    batch axes of the batch-last evaluation, () for one configuration): the world positions
    `site_w` of the sites a tendon reads (`used`, model indices; `sites` reads them by model
    index), the world frames of every surface `surf_c`, `surf_R`
    (nsurf), the dofs' world axes `dof_axis` and anchors `dof_anchor` (nv; zero anchors for
    translations); `dof_rot` (nv,) numpy bool.

    One configuration: the body poses vectorised (`poses_and_dofs`: a graph that does not grow
    with the number of bodies). Batch-last: the moving frames computed level by level on
    stacked arrays (`stacked_moving_frames`: rows of contiguous poses, so that every gather
    below copies such rows), joint sines and every frame stack stored once (`materialized`:
    XLA:CPU would otherwise recompute them in every loop that reads them), the sites per run of
    one frame and the surfaces by row gathers (`_frame_points`).
    """

    def __init__(self, model: Model, q: jax.Array, batch: tuple[int, ...] = ()):
        self.model, self.batch = model, batch
        self.plan = plan = frame_plan(model)
        self.ref = ref = runtime_scalar(q)
        # Only the sites that a tendon reads (myolegs: 324 of 381), rows `site_row`.
        self.used = used = _used_sites(model)
        self.site_row = np.full(model.nsite, -1, np.int64)
        self.site_row[used] = np.arange(used.size)
        sb = np.asarray(model.site_body, dtype=np.int64)[used]
        wb = np.asarray(model.wrap_body, dtype=np.int64)
        self.site_frame = np.asarray([plan.frame_of[b] for b in sb], np.int64)
        self.surf_frame = np.asarray([plan.frame_of[b] for b in wb], np.int64)
        if not batch:
            pd = poses_and_dofs(model, q)
            xpos, xmat, axis, anchor = materialized(
                (pd.xpos, pd.xmat, pd.dof_axis, pd.dof_anchor), ref
            )
            self.site_w = vec(xpos[sb] + matvec(xmat[sb], model.site_pos[used]))
            self.surf_c = vec(xpos[wb] + matvec(xmat[wb], model.wrap_pos))
            self.surf_R = mat(_mm(xmat[wb], quat_to_mat(model.wrap_quat)))
            self.dof_axis, self.dof_anchor, self.dof_rot = vec(axis), vec(anchor), pd.dof_rot
            return
        # Only the frames that the tendons read (`_tendon_frames`; myoarm_bionic_bimanual: 26
        # of 53); the others' rows are placeholders, never read.
        only = _tendon_frames(model)
        sf = stacked_moving_frames(model, q, store=lambda x: materialized(x, ref), only=only)
        P, R, axis, anchor = materialized((sf.p, sf.R, sf.dof_axis, sf.dof_anchor), ref)
        Fp = tuple(P[i] for i in range(3))
        FR = tuple(tuple(R[i, j] for j in range(3)) for i in range(3))
        off_p, off_R = body_offsets(model)
        site_loc = off_p[sb] + jnp.einsum("sij,sj->si", off_R[sb], model.site_pos[used])
        surf_p = off_p[wb] + jnp.einsum("sij,sj->si", off_R[wb], model.wrap_pos)
        surf_R = jnp.einsum("sij,sjk->sik", off_R[wb], quat_to_mat(model.wrap_quat))
        # Sites per run of one moving frame (MuJoCo orders sites by body, so each frame's sites
        # are mostly one run: plain broadcast arithmetic, no gathers), surfaces (short runs) by
        # row gathers of the frames (`_frame_points`).
        self.site_w = _frame_points(Fp, FR, self.site_frame, site_loc, batch)
        self.surf_c = _frame_points(Fp, FR, self.surf_frame, surf_p, batch)
        cols = [_frame_points(Fp, FR, self.surf_frame, surf_R[:, :, k], batch, False)
                for k in range(3)]  # fmt: skip
        self.surf_R = tuple(tuple(cols[k][i] for k in range(3)) for i in range(3))
        self.dof_axis = tuple(axis[i] for i in range(3))
        self.dof_anchor = tuple(anchor[i] for i in range(3))
        self.dof_rot = sf.dof_rot

    def sites(self, s: np.ndarray) -> tuple:
        """World components ((k, *batch) each) of the sites s (k,) (static model indices, each
        one a tendon reads)."""
        rows = self.site_row[s]
        if (rows < 0).any():  # static: a bug here, not bad input
            raise ValueError(f"sites {np.asarray(s)[rows < 0]} are read by no tendon")
        return _take(self.site_w, rows)

    def sites_in_surfaces(self, s: np.ndarray, g: np.ndarray) -> tuple:
        """Components ((k, *batch) each) of the local coordinates of the sites s (k,) in the
        surfaces g (k,)."""
        return m_tvec(_take(self.surf_R, g), v_sub(self.sites(s), _take(self.surf_c, g)))


def _used_sites(model: Model) -> np.ndarray:
    """The sites (sorted model indices) that a tendon reads: the ends of straight and wrap
    segments and the sidesites."""
    ids = [i for sg in model.straight_segments for i in (sg.site0, sg.site1)]
    ids += [i for w in model.wrap_segments for i in (w.site0, w.site1, w.sidesite) if i >= 0]
    ids += [i for sp in model.spool_segments for i in (sp.site0, sp.site1)]
    return np.unique(np.asarray(ids, np.int64))


def _wrap_indices(model: Model) -> tuple[np.ndarray, ...]:
    """Static (nwrap,) index arrays of the wrap segments, wrap order: first site, second site,
    sidesite (-1: none) and surface."""
    ws = model.wrap_segments
    return tuple(
        np.asarray([getattr(w, f) for w in ws], np.int64)
        for f in ("site0", "site1", "sidesite", "surface")
    )


def _mm(A: jax.Array, B: jax.Array) -> jax.Array:
    """A B for (..., 3, 3) stacks (elementwise products, as `matvec`)."""
    return jnp.sum(A[..., :, :, None] * B[..., None, :, :], axis=-2)


def _wrap_arrays(g: _Gathered, state: WrapSegmentState | None, want_path: bool = True):
    """`_wrap_segments_eval` on arrays: the state ((nwrap, *batch) fields, wrap order: the
    given one or MuJoCo's memoryless choice) and the `WrapSegmentPath` ((nwrap, *batch)
    fields, tangent points as component tuples; or None), one kernel call per static group
    (`_groups`, `_KERNELS`)."""
    model, b = g.model, g.batch
    s0, s1, sd, sg = _wrap_indices(model)
    st_parts, wp_parts, order = [], [], []
    for kind, has_side, idx in _groups(model):
        mod = _KERNELS[kind]
        i = np.asarray(idx, np.int64)
        p0 = jnp.stack(g.sites_in_surfaces(s0[i], sg[i]), axis=-1)
        p1 = jnp.stack(g.sites_in_surfaces(s1[i], sg[i]), axis=-1)
        radius = _col(model.wrap_radius[sg[i]], b)
        if state is None:
            side = jnp.stack(g.sites_in_surfaces(sd[i], sg[i]), axis=-1) if has_side else None
            sgr = jax.lax.stop_gradient
            st = mod.memoryless_state(
                sgr(p0), sgr(p1), sgr(radius), None if side is None else sgr(side)
            )
            st = materialized(WrapSegmentState(*st), g.ref)
        else:
            st = WrapSegmentState(*[f[i] for f in state])
        st_parts.append(WrapSegmentState(*st))
        if want_path:
            wp = mod.path(p0, p1, radius, st)
            wp_parts.append(wp._replace(tangent0=vec(wp.tangent0), tangent1=vec(wp.tangent1)))
        order.append(i)
    inv = np.argsort(np.concatenate(order))

    def merge(parts):
        return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=0)[inv], *parts)

    if state is not None:
        st_all = WrapSegmentState(*state)
    else:
        st_all = merge(st_parts)
    return st_all, (merge(wp_parts) if want_path else None)


def _gather_sums(x: jax.Array, ids: np.ndarray, n: int) -> jax.Array:
    """(n, *batch) sums of the entries of x (k, *batch) per static id (k,) in [0, n) (0 where
    none), in the order of x, by static gathers: the ids that occur sum their entries through
    an (m, K) index table (K the most entries of one id, padded with a zero entry), then each
    of the n outputs reads its sum or a zero. No scatter, no product with a mostly-zero
    matrix, and XLA fuses x's arithmetic into the gathers unless x is stored first
    (`materialized`)."""
    if not ids.size:
        return jnp.zeros((n, *x.shape[1:]), x.dtype)
    present = np.unique(ids)
    row = np.full(n, present.size, np.int64)
    row[present] = np.arange(present.size)
    counts = np.bincount(row[ids], minlength=present.size)
    table = np.full((present.size, int(counts.max())), ids.size, np.int64)
    fill = np.zeros(present.size, np.int64)
    for k, i in enumerate(row[ids]):
        table[i, fill[i]] = k
        fill[i] += 1
    zero = jnp.zeros((1, *x.shape[1:]), x.dtype)
    sums = jnp.sum(jnp.concatenate([x, zero])[table], axis=1)
    return jnp.concatenate([sums, zero])[row]


def _piece_plan(model: Model):
    """Static plan of the Jacobian's pieces (numpy): per piece its start and end point (index
    into [sites; tangent points 0; tangent points 1; spools' leaving points]), tendon, divisor
    index (into [straight divisors; wrap divisors; spool divisors]), activity (0 always, 1
    when its wrap segment is straight, 2 when wrapped) and wrap segment, and the masks
    (npiece, nv) of the dofs that move only its end (+1) or only its start (-1)."""
    ns, nsite, nw = len(model.straight_segments), model.nsite, len(model.wrap_segments)
    plan = frame_plan(model)
    dofs = plan.dofs
    site_frame = [plan.frame_of[b] for b in model.site_body]
    surf_frame = [plan.frame_of[b] for b in model.wrap_body]
    rows = []  # (start, fs, end, fe, tendon, div, act, wrap)
    for k, s in enumerate(model.straight_segments):
        rows.append((s.site0, site_frame[s.site0], s.site1, site_frame[s.site1], s.tendon,
                     k, 0, 0))  # fmt: skip
    for k, w in enumerate(model.wrap_segments):
        f0, f1 = site_frame[w.site0], site_frame[w.site1]
        fg = surf_frame[w.surface]
        rows.append((w.site0, f0, w.site1, f1, w.tendon, ns + k, 1, k))
        rows.append((w.site0, f0, nsite + k, fg, w.tendon, ns + k, 2, k))
        rows.append((nsite + nw + k, fg, w.site1, f1, w.tendon, ns + k, 2, k))
    for k, sp in enumerate(model.spool_segments):  # always on: leaving point -> fairlead
        fg, f1 = surf_frame[sp.surface], site_frame[sp.site1]
        rows.append((nsite + 2 * nw + k, fg, sp.site1, f1, sp.tendon, ns + nw + k, 0, 0))
    rows = [r for r in rows if dofs[r[1]] != dofs[r[3]]]
    nv = model.nv
    sign = np.zeros((len(rows), nv))
    for p, r in enumerate(rows):
        for d in dofs[r[3]] - dofs[r[1]]:
            sign[p, d] = 1.0
        for d in dofs[r[1]] - dofs[r[3]]:
            sign[p, d] = -1.0
    cols = [np.asarray([r[c] for r in rows], np.int64) for c in (0, 2, 4, 5, 6, 7)]
    return (*cols, sign)


def _jacobian_entries(model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Static layout of ten_J's entries on the gathered path: per (piece, dof) pair (the
    nonzeros of `_piece_plan`'s masks, row-major), then per joint element of the fixed tendons
    (`_fixed_indices`), its flat entry t * nv + d, the flat entries that can be nonzero
    (sorted, (m,)), and per flat entry of (ntendon * nv) its index in those (m for an entry
    that is always zero)."""
    nt, nv = model.ntendon, model.nv
    *_, ten, _, _, _, sign = _piece_plan(model)
    pair_p, pair_d = np.nonzero(sign)
    ft, _, fd = _fixed_indices(model)
    ids = np.concatenate([ten[pair_p] * nv + pair_d, ft * nv + fd]).astype(np.int64)
    present = np.unique(ids)
    col = np.full(nt * nv, present.size, np.int64)
    col[present] = np.arange(present.size)
    return ids, present, col


def _batch_gathered(
    model: Model, Q: jax.Array, state, chunk: int, lanes: int, sparse: bool, out=None
):
    """`tendon_kinematics_batch` on the gathered path: chunks evaluated batch-last (their
    Jacobian as the (m, c) entries that can be nonzero, `_jacobian_entries`), transposed to
    poses-first per chunk, and ten_J spread out once at the end (a gather along the last axis,
    written once: stacking dense per-chunk Jacobians cost a zeroed buffer and a copy of it)."""
    n = Q.shape[0]
    _, present, _ = _jacobian_entries(model)
    if n == 0:
        k = _batch_vmap(model, Q, state)
        return k._replace(jacobian=k.jacobian.reshape(0, -1)[:, present]) if sparse else k

    def fn(Qc, st):
        st = None if st is None else WrapSegmentState(*[f.T for f in st])
        k = _evaluate_gathered(model, Qc.T, st, True, batch=(Qc.shape[0],), entries=True)
        k = materialized(k, runtime_scalar(Qc))
        return jax.tree_util.tree_map(lambda y: jnp.moveaxis(y, -1, 0), k)

    out_J = None
    if out is not None and not sparse:  # the loop writes the entries; ten_J is spread after it
        out, out_J = out._replace(jacobian=None), out.jacobian
    k = _chunked(fn, Q, state, chunk, lanes, out)
    if sparse:
        return k
    return k._replace(jacobian=_into(tendon_jacobian_entries(model).dense(k.jacobian), out_J))


def _evaluate_gathered(
    model: Model,
    q: jax.Array,
    state,
    jacobian: bool,
    batch: tuple[int, ...] = (),
    entries: bool = False,
) -> TendonKinematics:
    """The gathered evaluation at q (nq, *batch) (batch axes last, as `_evaluate`); with
    `entries` the jacobian field holds only the (m, *batch) entries that can be nonzero
    (`_jacobian_entries`) instead of (ntendon, nv, *batch)."""
    g = _Gathered(model, q, batch)
    dt = model.body_pos.dtype
    nt, nv = model.ntendon, model.nv
    ss, ws = model.straight_segments, model.wrap_segments
    parts_L, parts_t = [], []
    if ss:
        a = np.asarray([s.site0 for s in ss], np.int64)
        b = np.asarray([s.site1 for s in ss], np.int64)
        d = v_sub(g.sites(b), g.sites(a))
        div = _col(_divisors(model, [s.pulley for s in ss]), batch)
        parts_L.append(safe_norm_components(*d) / div)
        parts_t.append(np.asarray([s.tendon for s in ss], np.int64))
    sp = model.spool_segments
    if sp:
        sa = np.asarray([x.site0 for x in sp], np.int64)
        sf = np.asarray([x.site1 for x in sp], np.int64)
        sgs = np.asarray([x.surface for x in sp], np.int64)
        rad, sign, ref = _spool_params(model, q, batch)
        L_sp, T_sp = _spool_path(
            g.sites_in_surfaces(sa, sgs), g.sites_in_surfaces(sf, sgs), rad, sign, ref
        )
        parts_L.append(L_sp / _col(_divisors(model, [x.pulley for x in sp]), batch))
        parts_t.append(np.asarray([x.tendon for x in sp], np.int64))
    if model.fixed_elements:
        ft, fq, _ = _fixed_indices(model)
        parts_L.append(_col(model.fixed_coef, batch) * q[fq])
        parts_t.append(ft)
    valid = jnp.ones((nt, *batch), bool)
    if ws:
        st, wp = _wrap_arrays(g, state)
        divw = _col(_divisors(model, [w.pulley for w in ws]), batch)
        parts_L.append(wp.length / divw)
        tw = np.asarray([w.tendon for w in ws], np.int64)
        parts_t.append(tw)
        valid = _gather_sums((~wp.valid).astype(dt), tw, nt) == 0
        tl_w = (wp.length, wp.angle, wp.valid, wp.degenerate)
    else:
        st, z = _empty_state(dt, batch), jnp.zeros((0, *batch), dt)
        zb = jnp.zeros((0, *batch), bool)
        tl_w = (z, z, zb, zb)
    if parts_L:
        Lp = jnp.concatenate(parts_L)
        L = _gather_sums(materialized(Lp, g.ref) if batch else Lp, np.concatenate(parts_t), nt)
    else:
        L = jnp.zeros((nt, *batch), dt)
    tl = TendonLengths(L.astype(dt), valid, *tl_w)
    if not jacobian:
        return TendonKinematics(tl, None, st)
    start, end, ten, divi, act, wk, sign = _piece_plan(model)
    ids, present, col = _jacobian_entries(model)
    if not (nt and nv and present.size):
        shape = (present.size,) if entries else (nt, nv)
        return TendonKinematics(tl, jnp.zeros((*shape, *batch), dt), st)
    # The fixed tendons' entries (their coefficients) follow the pieces' (`_jacobian_entries`).
    nf = len(model.fixed_elements)
    val_f = jnp.broadcast_to(_col(model.fixed_coef.astype(dt), batch), (nf, *batch))

    def finish(val):
        # Summed per entry that can be nonzero (myolegs: 356 of 80 x 28), then spread into
        # ten_J (or, with `entries`, handed over as they are).
        sums = _gather_sums(val, np.searchsorted(present, ids), present.size)
        if entries:
            return TendonKinematics(tl, sums, st)
        zero = jnp.zeros((1, *batch), dt)
        J = jnp.concatenate([sums, zero])[col].reshape(nt, nv, *batch)
        return TendonKinematics(tl, J.astype(dt), st)

    if not start.size:  # only fixed tendons move with the dofs
        return finish(val_f)
    nsite = model.nsite
    extra = []  # world points after the sites: tangent points 0, 1, spools' leaving points
    if ws:
        sg = np.asarray([w.surface for w in ws], np.int64)
        c, R = _take(g.surf_c, sg), _take(g.surf_R, sg)
        extra += [v_add(c, m_vec(R, wp.tangent0)), v_add(c, m_vec(R, wp.tangent1))]
    if sp:
        c, R = _take(g.surf_c, sgs), _take(g.surf_R, sgs)
        extra.append(v_add(c, m_vec(R, T_sp)))
    if extra:
        tangents = tuple(jnp.concatenate(xs) for xs in zip(*extra, strict=True))

    def points(idx):  # rows idx of [sites; tangent points 0; tangent points 1; spools']
        on_site = idx < nsite
        x = g.sites(np.where(on_site, idx, g.used[0]))
        if not extra or on_site.all():
            return x
        t = _take(tangents, np.maximum(idx - nsite, 0))
        m = _col(on_site, batch)
        return tuple(jnp.where(m, a, b) for a, b in zip(x, t, strict=True))

    xs, xe = points(start), points(end)
    u = _unit(v_sub(xe, xs))
    xs, xe, u = materialized((xs, xe, u), g.ref)
    # Only the (piece, dof) pairs that `sign` marks contribute (myolegs: 544 of 142 x 28): each
    # pair's u . J_d(x) is computed once, on the pair's end point x (its end when the dof moves
    # only the end, its start when only the start): rotation dof d: u . (a_d x (x - c_d)) =
    # (x - c_d) . (u x a_d); translation: u . a_d.
    pair_p, pair_d = np.nonzero(sign)  # sorted by piece, then dof
    pair_s = sign[pair_p, pair_d]
    A, C = _take(g.dof_axis, pair_d), _take(g.dof_anchor, pair_d)
    up = _take(u, pair_p)
    m = _col(pair_s > 0, batch)
    x = tuple(jnp.where(m, e[pair_p], s_[pair_p]) for e, s_ in zip(xe, xs, strict=True))
    ang = v_dot(v_sub(x, C), v_cross(up, A))
    lin = v_dot(up, A)
    divs = jnp.concatenate(
        [
            _divisors(model, [s.pulley for s in ss]),
            _divisors(model, [w.pulley for w in ws]),
            _divisors(model, [x.pulley for x in sp]),
        ]
    )
    w = 1.0 / divs[divi]
    if ws:
        is_w = st.side[np.maximum(wk, 0)] != 0
        on = jnp.where(_col(act == 0, batch), True, jnp.where(_col(act == 2, batch), is_w, ~is_w))
    else:
        on = jnp.ones((start.size, *batch), bool)
    val = jnp.where(_col(np.asarray(g.dof_rot)[pair_d], batch), ang, lin)
    val = jnp.where(on[pair_p], val * _col(jnp.asarray(pair_s, dt) * w[pair_p], batch), 0.0)
    # Stored before the sums: fused into the gathers, each pair's arithmetic was evaluated
    # once per entry of ten_J that reads it (myolegs: 36 % of the time in one loop).
    val = materialized(val, g.ref)
    return finish(jnp.concatenate([val, val_f]) if nf else val)


def _wrap_geometry_gathered(g: _Gathered) -> WrapGeometry:
    model = g.model
    s0, s1, sd, sg = _wrap_indices(model)
    side = jnp.stack(g.sites_in_surfaces(np.where(sd >= 0, sd, s0), sg), axis=-1)
    side = jnp.where(jnp.asarray(sd >= 0)[:, None], side, 0.0)
    return WrapGeometry(
        jnp.stack(g.sites_in_surfaces(s0, sg), axis=-1),
        jnp.stack(g.sites_in_surfaces(s1, sg), axis=-1),
        side,
        model.wrap_radius[sg],
    )
