"""Tendon state and rollout of a `Model` along a joint trajectory.

`tendon_state(model, q)` is the memoryless state at one configuration: MuJoCo's own choice of
every wrap segment (straight or wrapped, which side). `tendon_rollout(model, Q, state0)` carries
the wrap state along a trajectory so that nothing snaps to the other side of a surface and
cylinder wraps can pass 2 pi, in three stages like `wrapjax/_src/rollout.py`:

1. the geometry of every wrap segment at every sample (local endpoints), in parallel;
2. the discrete recurrence (the kernels' `transition`), a `lax.scan` over samples on
   gradient-free values only;
3. lengths, Jacobians and validity at every sample, in parallel, for the chosen states.

So reverse-mode gradients never run through the scan.
"""

from __future__ import annotations

import inspect
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.kernels.surface import WrapSegmentState
from wrapjax._src.tendon.certificate import certified_ok, tendon_step_certificate
from wrapjax._src.tendon.paths import (
    _batch_vmap,
    _dispatch,
    _use_gather,
    memoryless_state_at,
    tendon_kinematics_batch,
    wrap_geometry,
)
from wrapjax._src.tree.model import Model

__all__ = ["TendonOutput", "TendonState", "tendon_rollout", "tendon_state"]

# Largest accepted change of a wrap angle per sample (as the link robot's rollout).
DEFAULT_MAX_STEP_RAD = 0.5 * math.pi


class TendonState(NamedTuple):
    """Discrete state of every wrap segment of a model (wrap order: `Model.wrap_segments`).

    Attributes:
        side: (nwrap,) int32 in {-1, 0, +1}: 0 straight, +1/-1 wrapped (see kernels/surface.py).
        turns: (nwrap,) int32 completed extra revolutions (cylinders; 0 for spheres).
        angle: (nwrap,) wrap angle >= 0, rad.
        ok: (nwrap,) bool, the history is trustworthy (cumulative).
    """

    side: jax.Array
    turns: jax.Array
    angle: jax.Array
    ok: jax.Array


class TendonOutput(NamedTuple):
    """Per-sample tendon kinematics along a trajectory of T samples.

    Attributes:
        length: (T, ntendon) tendon lengths, length unit.
        jacobian: (T, ntendon, nv) dL/dqvel (MuJoCo's ten_J convention, dense).
        valid: (T, ntendon) the length is the model's: every wrap segment of the tendon admits
            its path and its history is trustworthy (no step too coarse for the branch choice).
            A segment with an end site inside its surface (`wrap_degenerate`) is straight, by
            MuJoCo's convention, whatever its history; that is valid, and the steps into it
            (and a straight segment's steps out of it) are certified (docs/model.md 8.1).
        side, turns, angle, ok: (T, nwrap) the wrap state at each sample (`TendonState`).
        wrap_angle: (T, nwrap) differentiable wrap angle of each wrap segment, rad.
        wrap_degenerate: (T, nwrap) an end site of the wrap segment is inside its surface
            (cylinder: inside the cross-section; sphere: inside the sphere), where MuJoCo's
            path is straight by definition (``TendonLengths.wrap_degenerate``). The length is
            discontinuous where a wrapped segment's site enters the surface, or a site leaves
            it while the straight segment cuts the surface (MuJoCo's as well).
    """

    length: jax.Array
    jacobian: jax.Array
    valid: jax.Array
    side: jax.Array
    turns: jax.Array
    angle: jax.Array
    ok: jax.Array
    wrap_angle: jax.Array
    wrap_degenerate: jax.Array


def _check_model(model) -> None:
    if not isinstance(model, Model):
        raise TypeError(f"model: expected a wrapjax.Model, got {type(model).__name__}")


def tendon_state(model: Model, q: jax.Array) -> TendonState:
    """MuJoCo's memoryless choice for every wrap segment at configuration q.

    Args:
        model: the model.
        q: (nq,) qpos.

    Returns:
        `TendonState` with (nwrap,) fields (no gradient).
    """
    _check_model(model)
    q = jnp.asarray(q, model.body_pos.dtype)
    if q.shape != (model.nq,):
        raise ValueError(f"q: expected shape ({model.nq},), got {q.shape}")
    return _tendon_state(model, q)


# The public functions check their inputs in Python and run one module-level jitted function:
# compiled once per model structure, shapes and dtypes (the `Model` is a pytree whose
# structure is static aux data) and reused by later direct calls; under an outer jit, vmap or
# grad they are inlined. (Jitting a fresh closure, or running the scan and loops eagerly, traced
# and compiled them again at every call.)
@jax.jit
def _tendon_state(model: Model, q: jax.Array) -> TendonState:
    return TendonState(*memoryless_state_at(model, q))


def _check_rollout(model: Model, Q, state0) -> None:
    _check_model(model)
    shp = np.shape(Q)
    if len(shp) != 2 or shp[1] != model.nq or shp[0] < 1:
        raise ValueError(f"Q: expected shape (T, {model.nq}) with T >= 1, got {shp}")
    if not isinstance(state0, TendonState):
        raise TypeError(f"state0: expected a wrapjax.TendonState, got {type(state0).__name__}")
    for name in TendonState._fields:
        s = np.shape(getattr(state0, name))
        if s != (model.nwrap,):
            raise ValueError(f"state0.{name}: expected shape ({model.nwrap},), got {s}")


def tendon_rollout(
    model: Model,
    Q: jax.Array,
    state0: TendonState,
    *,
    max_step_rad: float = DEFAULT_MAX_STEP_RAD,
) -> tuple[TendonState, TendonOutput]:
    """Carries every wrap segment's state along a joint trajectory.

    Sample `t` is evaluated from the state after sample `t - 1` (for `t = 0` from `state0`,
    normally `tendon_state(model, Q[0])`), so rollouts chain. Between samples each wrap
    segment's branch is chosen by continuity (the kernels' `transition`); a step too coarse for
    an unambiguous choice (wrap angle change above `max_step_rad`) marks the segment's history
    untrustworthy and its tendon invalid from there on. Works under `jit`, `vmap` and `grad`
    (gradients flow to the model's arrays and to Q through stage 3 only).

    Args:
        model: the model.
        Q: (T, nq) joint trajectory (qpos per sample).
        state0: `TendonState` before `Q[0]`.
        max_step_rad: largest accepted change of a wrap angle per sample, rad.

    Returns:
        `(state_T, out)`: the state after the last sample and the per-sample `TendonOutput`.
    """
    _check_rollout(model, Q, state0)
    return _rollout(model, jnp.asarray(Q, model.body_pos.dtype), state0, max_step_rad)


@jax.jit
def _rollout(model: Model, Q: jax.Array, state0, max_step_rad):
    """`tendon_rollout` after its checks (Q in the model's dtype; `max_step_rad` traced: a new
    value does not recompile)."""
    model_ng = jax.lax.stop_gradient(model)
    geom = jax.vmap(lambda q: wrap_geometry(model_ng, q))(jax.lax.stop_gradient(Q))

    # The previous sample's geometry (sample 0: the state is given at Q[0], a zero step), for
    # kernels whose continuity rule lifts an angle from the previous sample.
    geom_prev = jax.tree_util.tree_map(lambda x: jnp.concatenate([x[:1], x[:-1]]), geom)

    def body(s: WrapSegmentState, xs):
        g, g_prev = xs

        def tr(mod, g_sub, has_side, s_sub, g_prev_sub):
            kw = {}
            if "prev_p0" in inspect.signature(mod.transition).parameters:
                kw = {"prev_p0": g_prev_sub.p0, "prev_p1": g_prev_sub.p1}
            return mod.transition(
                WrapSegmentState(*s_sub),
                g_sub.p0,
                g_sub.p1,
                g_sub.radius,
                max_step_rad,
                g_sub.sidesite if has_side else None,
                **kw,
            )

        if model.nwrap == 0:
            return s, s
        t = _dispatch(model, tr, g, None, tuple(s), g_prev)
        new = WrapSegmentState(*t.state)
        new = new._replace(ok=new.ok & s.ok & ~t.ambiguous)
        return new, new

    side0, turns0, angle0, ok0 = state0
    s0 = WrapSegmentState(
        jnp.asarray(side0, jnp.int32),
        jnp.asarray(turns0, jnp.int32),
        jnp.asarray(angle0, Q.dtype),
        jnp.asarray(ok0, bool),
    )
    s0 = jax.lax.stop_gradient(s0)
    state_T, states = jax.lax.scan(body, s0, (geom, geom_prev))
    # The step certificate (tendon/certificate.py): a step whose branch choice is not provably
    # right marks the segment's history untrustworthy from there on (cumulative, like ok).
    cert = certified_ok(tendon_step_certificate(model_ng, Q), s0.side, states.side)
    states = states._replace(ok=states.ok & cert)
    state_T = state_T._replace(ok=state_T.ok & cert[-1])

    # Lengths and Jacobian in one pass, the batch of samples evaluated together (a large model:
    # vmapped, whose graph compiles in half the time of the batch-last one: myolegs, 41
    # samples, float64, the whole rollout 12 s against 20 s).
    if _use_gather(model):
        k = _batch_vmap(model, Q, states)
    else:
        k = tendon_kinematics_batch(model, Q, states)
    tl, J = k.lengths, k.jacobian
    ok = jnp.ones(tl.length.shape, jnp.int32)
    if model.nwrap:
        ten = jnp.asarray(np.asarray([w.tendon for w in model.wrap_segments], np.int32))
        ok = ok.at[:, ten].min(states.ok.astype(jnp.int32))
    valid = tl.valid & ok.astype(bool)
    out = TendonOutput(
        length=tl.length,
        jacobian=J,
        valid=valid,
        side=states.side,
        turns=states.turns,
        angle=states.angle,
        ok=states.ok,
        wrap_angle=tl.wrap_angle,
        wrap_degenerate=tl.wrap_degenerate,
    )
    return TendonState(*state_T), out
