"""Spatial tendon lengths and Jacobians of a `Model`, assembled as MuJoCo's `mj_tendon` does.

A tendon's path is cut into pieces (see `Model.straight_segments` / `Model.wrap_segments`):
straight site -> site pieces and site -> surface -> site wrap segments. Each piece's length is
divided by the divisor of the pulley branch it belongs to (1 before the first pulley) and summed.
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

from wrapjax._src.kernels.inside import INSIDE_KERNELS
from wrapjax._src.kernels.surface import SURFACE_KERNELS, WrapSegmentPath, WrapSegmentState
from wrapjax._src.numerics import safe_norm_components
from wrapjax._src.tree.kinematics import (
    Frame,
    body_offsets,
    frame_apply,
    frame_compose,
    frame_plan,
    m_tvec,
    mat,
    moving_frames,
    quat_to_mat,
    v_cross,
    v_dot,
    v_sub,
    vec,
)
from wrapjax._src.tree.model import Model

__all__ = [
    "TendonKinematics",
    "TendonLengths",
    "WrapGeometry",
    "memoryless_state_at",
    "memoryless_wrap_state",
    "tendon_jacobian",
    "tendon_kinematics",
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
        valid: (ntendon,) every wrap segment of the tendon admits its path (always True for a
            tendon of sites and pulleys only).
        wrap_length: (nwrap,) length of each wrap segment (straight parts + arc), undivided.
        wrap_angle: (nwrap,) differentiable wrap angle of each wrap segment, rad.
        wrap_valid: (nwrap,) the kernel's `valid` of each wrap segment.
    """

    length: jax.Array
    valid: jax.Array
    wrap_length: jax.Array
    wrap_angle: jax.Array
    wrap_valid: jax.Array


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


def _divisors(model: Model, pulleys) -> jax.Array:
    pul = np.asarray(pulleys, dtype=np.int32).reshape(-1)
    if model.pulley_divisor.shape[0] == 0:
        return jnp.ones(pul.shape, model.body_pos.dtype)
    d = model.pulley_divisor[np.maximum(pul, 0)]
    return jnp.where(jnp.asarray(pul >= 0), d, 1.0)


class _Context:
    """Per-configuration evaluation context: the moving frames at q and, on demand (cached),
    the world position of each site, the world frame of each surface and the surface-local
    coordinates of the sites (constant where a site and its surface share a moving frame)."""

    def __init__(self, model: Model, q: jax.Array):
        self.model = model
        self.plan = frame_plan(model)
        self.mf = moving_frames(model, q)
        off_p, off_R = body_offsets(model)
        sb = np.asarray(model.site_body, dtype=np.int64)
        self.site_frame = tuple(self.plan.frame_of[b] for b in model.site_body)
        self.site_loc = off_p[sb] + jnp.einsum("sij,sj->si", off_R[sb], model.site_pos)
        wb = np.asarray(model.wrap_body, dtype=np.int64)
        self.surf_frame = tuple(self.plan.frame_of[b] for b in model.wrap_body)
        self.surf_loc_p = off_p[wb] + jnp.einsum("sij,sj->si", off_R[wb], model.wrap_pos)
        self.surf_loc_R = jnp.einsum("sij,sjk->sik", off_R[wb], quat_to_mat(model.wrap_quat))
        self._site_w: dict = {}
        self._surf_w: dict = {}
        self._local: dict = {}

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


def _stack3(rows, dt) -> jax.Array:
    """(n, 3) array of a list of component 3-tuples (of broadcast-compatible shapes)."""
    if not rows:
        return jnp.zeros((0, 3), dt)
    return jnp.stack(
        [jnp.stack(jnp.broadcast_arrays(*[jnp.asarray(c, dt) for c in r])) for r in rows]
    )


def _unit(d: tuple) -> tuple:
    """d / |d| (0 where d = 0, finite gradients)."""
    n = safe_norm_components(*d)
    nz = n > 0
    inv = jnp.where(nz, 1.0 / jnp.where(nz, n, 1.0), 0.0)
    return tuple(c * inv for c in d)


def wrap_geometry(model: Model, q: jax.Array) -> WrapGeometry:
    """Local-frame endpoints and sidesites of every wrap segment at configuration q (nq,)."""
    return _wrap_geometry(_Context(model, q))


def _wrap_geometry(ctx: _Context) -> WrapGeometry:
    model = ctx.model
    ws = model.wrap_segments
    dt = model.body_pos.dtype
    if not ws:
        z = jnp.zeros((0, 3), dt)
        return WrapGeometry(z, z, z, jnp.zeros((0,), dt))
    zero = (jnp.zeros((), dt),) * 3
    p0 = _stack3([ctx.site_in_surface(w.site0, w.surface) for w in ws], dt)
    p1 = _stack3([ctx.site_in_surface(w.site1, w.surface) for w in ws], dt)
    side = _stack3(
        [ctx.site_in_surface(w.sidesite, w.surface) if w.sidesite >= 0 else zero for w in ws],
        dt,
    )
    surf = _idx([w.surface for w in ws])
    return WrapGeometry(p0, p1, side, model.wrap_radius[surf])


def _comp_stack(rows, dt) -> jax.Array:
    """(g, 3) array of g component 3-tuples, stacked per component (so that the kernels'
    component split is a slice of this stack, which XLA folds away)."""
    return jnp.stack(
        [jnp.stack(jnp.broadcast_arrays(*[jnp.asarray(r[i], dt) for r in rows])) for i in range(3)],
        axis=-1,
    )


def _wrap_segments_eval(ctx: _Context, state: WrapSegmentState | None, want_path: bool = True):
    """Per wrap segment (wrap order): its state (the given one, or MuJoCo's memoryless choice
    when `state` is None) and its `WrapSegmentPath`, as lists of per-segment fields. The
    kernels run once per static group (surface type, sidesite presence) on the group's stacked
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
        p0 = _comp_stack([ctx.site_in_surface(ws[k].site0, ws[k].surface) for k in mem], dt)
        p1 = _comp_stack([ctx.site_in_surface(ws[k].site1, ws[k].surface) for k in mem], dt)
        radius = jnp.stack([model.wrap_radius[ws[k].surface] for k in mem])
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
                )
            st = mod.memoryless_state(
                jax.lax.stop_gradient(p0),
                jax.lax.stop_gradient(p1),
                jax.lax.stop_gradient(radius),
                None if side is None else jax.lax.stop_gradient(side),
            )
        else:
            st = WrapSegmentState(*[jnp.stack([f[k] for k in mem]) for f in state])
        wp = mod.path(p0, p1, radius, st) if want_path else None
        for j, k in enumerate(mem):
            states[k] = WrapSegmentState(*[f[j] for f in st])
            if want_path:
                paths[k] = WrapSegmentPath(*[f[j] for f in wp])
    return states, paths


def memoryless_state_at(model: Model, q: jax.Array) -> WrapSegmentState:
    """MuJoCo's own discrete choice for every wrap segment at configuration q (nq,), (nwrap,)
    fields, no gradient (as `memoryless_wrap_state(model, wrap_geometry(model, q))`)."""
    if not model.wrap_segments:
        return _empty_state(model.body_pos.dtype)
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


def _empty_state(dtype) -> WrapSegmentState:
    zi = jnp.zeros((0,), jnp.int32)
    return WrapSegmentState(zi, zi, jnp.zeros((0,), dtype), jnp.zeros((0,), bool))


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


def _evaluate(model: Model, q: jax.Array, state: WrapSegmentState | None, jacobian: bool):
    if state is not None:
        state = jax.lax.stop_gradient(WrapSegmentState(*state))
    q = jnp.asarray(q)
    if q.shape != (model.nq,):
        raise ValueError(f"q: expected shape ({model.nq},), got {q.shape}")
    ctx = _Context(model, q)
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
                T0 = frame_apply(G, vec(wpk.tangent0))
                ctx.piece(wrapped, 1.0, x0, f0, T0, fg, _unit(v_sub(T0, x0)))
            if dofs[fg] != dofs[f1]:
                T1 = frame_apply(G, vec(wpk.tangent1))
                ctx.piece(wrapped, 1.0, T1, fg, x1, f1, _unit(v_sub(x1, T1)))
            is_w = st_list[k].side != 0
            out = ten_J[w.tendon]
            for d in set(straight) | set(wrapped):
                c = jnp.where(is_w, wrapped.get(d, 0.0), straight.get(d, 0.0)) / div[k]
                out[d] = out[d] + c if d in out else c
    zero = jnp.zeros((), dt)
    L = (
        jnp.stack([sum(parts[1:], parts[0]) if parts else zero for parts in ten_L])
        if nt
        else (jnp.zeros((0,), dt))
    )
    valid = jnp.ones((nt,), bool)
    if ws:
        wlen = jnp.stack([p.length for p in wp_list])
        wang = jnp.stack([p.angle for p in wp_list])
        wval = jnp.stack([p.valid for p in wp_list])
        per_t: list = [[] for _ in range(nt)]
        for k, w in enumerate(ws):
            per_t[w.tendon].append(wp_list[k].valid)
        valid = jnp.stack(
            [functools.reduce(jnp.logical_and, v) if v else jnp.ones((), bool) for v in per_t]
        )
        tl = TendonLengths(L, valid, wlen, wang, wval)
        mstate = WrapSegmentState(*[jnp.stack(list(f)) for f in zip(*st_list, strict=True)])
    else:
        z = jnp.zeros((0,), dt)
        tl = TendonLengths(L, valid, z, z, jnp.zeros((0,), bool))
        mstate = _empty_state(dt)
    if not jacobian:
        return TendonKinematics(tl, None, mstate)
    if nt and nv:
        J = jnp.stack(
            [
                jnp.stack(
                    [jnp.broadcast_to(jnp.asarray(row.get(d, zero), dt), ()) for d in range(nv)]
                )
                for row in ten_J
            ]
        )
    else:
        J = jnp.zeros((nt, nv), dt)
    return TendonKinematics(tl, J, mstate)
