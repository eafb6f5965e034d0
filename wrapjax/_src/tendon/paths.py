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

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.kernels.surface import SURFACE_KERNELS, WrapSegmentState
from wrapjax._src.numerics import safe_norm_components
from wrapjax._src.tree.kinematics import (
    body_poses,
    integrate_pos,
    matTvec,
    site_positions,
    surface_frames,
)
from wrapjax._src.tree.model import Model

__all__ = [
    "TendonLengths",
    "WrapGeometry",
    "memoryless_wrap_state",
    "tendon_jacobian",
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


def _groups(model: Model) -> list[tuple[str, bool, np.ndarray]]:
    """Static groups of wrap segments that share a surface type and sidesite presence."""
    out = []
    for kind in SURFACE_KERNELS:
        for has_side in (False, True):
            idx = [
                k
                for k, w in enumerate(model.wrap_segments)
                if model.wrap_type[w.surface] == kind and (w.sidesite >= 0) == has_side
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


def _world(model: Model, q: jax.Array):
    poses = body_poses(model, q)
    return site_positions(model, poses), surface_frames(model, poses)


def wrap_geometry(model: Model, q: jax.Array) -> WrapGeometry:
    """Local-frame endpoints and sidesites of every wrap segment at configuration q (nq,)."""
    sites, (gpos, gmat) = _world(model, q)
    return _wrap_geometry(model, sites, gpos, gmat)


def _wrap_geometry(model: Model, sites, gpos, gmat) -> WrapGeometry:
    ws = model.wrap_segments
    dt = model.body_pos.dtype
    if not ws:
        z = jnp.zeros((0, 3), dt)
        return WrapGeometry(z, z, z, jnp.zeros((0,), dt))
    surf = _idx([w.surface for w in ws])
    c, R = gpos[surf], gmat[surf]

    def local(x):
        return matTvec(R, x - c)

    p0 = local(sites[_idx([w.site0 for w in ws])])
    p1 = local(sites[_idx([w.site1 for w in ws])])
    side_idx = np.asarray([max(w.sidesite, 0) for w in ws], dtype=np.int32)
    has = jnp.asarray(np.asarray([w.sidesite >= 0 for w in ws]))[:, None]
    if model.nsite:
        side = jnp.where(has, local(sites[jnp.asarray(side_idx)]), 0.0)
    else:
        side = jnp.zeros_like(p0)
    return WrapGeometry(p0, p1, side, model.wrap_radius[surf])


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

        parts.append(fn(SURFACE_KERNELS[kind], take(geom), has_side, *[take(e) for e in extra]))
        order.append(idx)
    inv = jnp.asarray(np.argsort(np.concatenate(order)))
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=0)[inv], *parts)


def tendon_lengths(model: Model, q: jax.Array, state: WrapSegmentState) -> TendonLengths:
    """Tendon lengths at configuration q (nq,) for the discrete wrap states `state` ((nwrap,)
    fields, held fixed: no gradient flows through them)."""
    state = jax.lax.stop_gradient(state)
    sites, (gpos, gmat) = _world(model, q)
    dt = model.body_pos.dtype
    nt = model.ntendon
    L = jnp.zeros((nt,), dt)
    ss = model.straight_segments
    if ss:
        d = sites[_idx([s.site1 for s in ss])] - sites[_idx([s.site0 for s in ss])]
        seg = safe_norm_components(d[:, 0], d[:, 1], d[:, 2])
        L = L.at[_idx([s.tendon for s in ss])].add(seg / _divisors(model, [s.pulley for s in ss]))
    ws = model.wrap_segments
    valid = jnp.ones((nt,), bool)
    if not ws:
        z = jnp.zeros((0,), dt)
        return TendonLengths(L, valid, z, z, jnp.zeros((0,), bool))
    geom = _wrap_geometry(model, sites, gpos, gmat)
    wp = _dispatch(
        model,
        lambda mod, g, _has_side, st: mod.path(g.p0, g.p1, g.radius, WrapSegmentState(*st)),
        geom,
        None,
        tuple(state),
    )
    ten = _idx([w.tendon for w in ws])
    L = L.at[ten].add(wp.length / _divisors(model, [w.pulley for w in ws]))
    valid = jnp.ones((nt,), jnp.int32).at[ten].min(wp.valid.astype(jnp.int32)).astype(bool)
    return TendonLengths(L, valid, wp.length, wp.angle, wp.valid)


def tendon_jacobian(model: Model, q: jax.Array, state: WrapSegmentState) -> jax.Array:
    """dL/dqvel (ntendon, nv) at q (nq,) for fixed wrap states (MuJoCo's ten_J, dense)."""
    state = jax.lax.stop_gradient(state)

    def lengths(v):
        return tendon_lengths(model, integrate_pos(model, q, v), state).length

    return jax.jacfwd(lengths)(jnp.zeros((model.nv,), model.body_pos.dtype))
