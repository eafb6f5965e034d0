"""Per-pose statics of a workspace map and the chunked, optionally sharded, runner.

`_evaluate` states one pose's outputs from its wrap-aware cable paths (closure margins with
wrapped and straight cables, interference with the link, admissibility, feasibility, and,
with a cable diameter, whether the cables clear each other: `_cables_clear`);
`_evaluate_batch` computes the same on whole batches, the two closure tests in components
(`_closure_columns`: one fused elementwise loop rather than a batch of tiny 3 x 3 products;
tested equal to `_evaluate`); `_run_chunks` applies a jitted function to fixed-size chunks
of poses (static shapes, the last chunk padded), so that a sweep of any size compiles once
and runs in bounded memory.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from wrapjax._src import xla_flags
from wrapjax._src.robot import Robot
from wrapjax._src.statics.interference import DEFAULT_CROSS_SAMPLES, _interference_pose
from wrapjax._src.statics.structure import (
    LinkWeight,
    external_torque,
    straight_interference,
    straight_structure_matrix,
)
from wrapjax._src.statics.tension import wrench_closure, wrench_feasible


class _Config(NamedTuple):
    margin_tol: float
    rank_tol: float
    bounds: tuple | None  # (t_min (m,), t_max (m,)) as tuples
    weight: tuple  # (mass, com (3,), gravity (3,)) as floats
    # Test cable-cable interference (the diameters are a traced argument, so a new diameter
    # does not recompile).
    interference: bool = False


def interference_bytes_per_pose(m: int, itemsize: int = 8, samples: int = DEFAULT_CROSS_SAMPLES):
    """Working bytes of the cable-cable interference test at one pose (`_cables_clear`).

    Calibrated against XLA's buffer assignment (`compiled.memory_analysis()`: temporaries and
    outputs) of the batched test on CPU: per pose, itemsize x m^2 x (147, 203, 571, 1067) for
    K = 8, 16, 64, 128 helix samples at m = 4 (the (m, m, K, 3) sample distances dominate;
    a little less per pair for larger m; float32 half of float64). The estimate,
    itemsize x m^2 x (100 + 8 K), is 5-12 % above those. With XLA's YNNPACK reduce fusions off
    (`xla_flags.active()`, wrapjax's default) the buffers are smaller: itemsize x m^2 x (66, 75,
    159, 271) at m = 4 and (65, 69, 141, 237) at m = 6 for the same K; the estimate is then
    itemsize x m^2 x (56 + 1.75 K), 3-16 % above.
    """
    if xla_flags.active():
        return int(itemsize) * m * m * int(56 + 1.75 * int(samples))
    return int(itemsize) * m * m * (100 + 8 * int(samples))


def _cables_clear(robot: Robot, cfg: _Config, R, B, lam, w, b, diam):
    """() bool: no two cables of the pose interfere and no helix overlaps itself, for the
    cable diameters diam (m,) (False when `cfg.interference` is off). B (m, 3) leave points
    (world), lam (m,), w (m,) wrap angles, rad, b (m,) pitches: the pose's own kinematics."""
    if not cfg.interference:
        return jnp.zeros((), bool)
    dt = B.dtype
    res = _interference_pose(
        (robot.a, robot.P, robot.rA, robot.h),
        B,
        lam,
        w,
        b,
        R,
        jnp.asarray(diam, dt),
        DEFAULT_CROSS_SAMPLES,
    )
    return res.clear


def _evaluate(robot: Robot, cfg: _Config, R, B, u, valid, lam=None, w=None, b=None, diam=None):
    """Per-pose statics: (margin_w, closure_w, margin_c, closure_c, free, admissible, feas,
    cables_clear); cables_clear = closure_w AND `_cables_clear` (needs lam, w, b and the
    diameters diam (m,) when `cfg.interference` is on; False otherwise)."""
    W = jnp.cross(B, u).T
    cw = wrench_closure(W, margin_tol=cfg.margin_tol, rank_tol=cfg.rank_tol)
    Wc = straight_structure_matrix(robot, R)
    cc = wrench_closure(Wc, margin_tol=cfg.margin_tol, rank_tol=cfg.rank_tol)
    free = ~jnp.any(straight_interference(robot, R))
    adm = jnp.all(valid)
    if cfg.bounds is None:
        feas = jnp.zeros((), bool)
    else:
        w_ext = external_torque(LinkWeight(*cfg.weight), R)
        feas = wrench_feasible(W, w_ext, cfg.bounds[0], cfg.bounds[1]).feasible & adm
    mw = jnp.where(adm, cw.margin, 0.0)
    mc = jnp.where(free, cc.margin, 0.0)
    wrapping = cw.closure & adm
    clear = wrapping & _cables_clear(robot, cfg, R, B, lam, w, b, diam)
    return mw, wrapping, mc, cc.closure & free, free, adm, feas, clear


def _closure_columns(cols, margin_tol: float, rank_tol: float):
    """`wrench_closure` of a batch of structure matrices given by their columns.

    Args:
        cols: m triples (x_i, y_i, z_i), the components of column i (torque per unit
            tension) as arrays that broadcast together to the batch shape (...): a
            combination of per-cable options can be given as arrays varying along
            different axes, so nothing is gathered and each 3 x 3 minor is computed on
            its own (smaller) broadcast shape.

    The same quantities as `wrench_closure`: the rank measure sqrt(det(W W^T)) / |W|_F^3
    (> rank_tol, tested as det(W W^T) > rank_tol^2 |W|_F^6), then for m = 4 the cofactor
    null vector and its best min/max ratio (> margin_tol). The ratio is scale-free, so the
    minors are taken of W itself rather than of W / |W|_F (equal up to rounding). Written
    in components on whole arrays so that XLA fuses it into elementwise loops instead of a
    batch of tiny 3 x 3 products. Other m: the
    vmapped `wrench_closure` (interior-point LP).

    Returns:
        (closure (...,) bool, margin (...,) in [0, 1]).
    """
    m = len(cols)
    if m != 4:
        comps = jnp.broadcast_arrays(*[c for col in cols for c in col])
        batch = comps[0].shape
        W = jnp.stack(
            [jnp.stack(comps[3 * i : 3 * i + 3], axis=-1) for i in range(m)], axis=-1
        )  # (..., 3, m)
        res = jax.vmap(lambda Wp: wrench_closure(Wp, margin_tol=margin_tol, rank_tol=rank_tol))(
            W.reshape((-1, 3, m))
        )
        return res.closure.reshape(batch), res.margin.reshape(batch)
    x, y, z = ([c[k] for c in cols] for k in range(3))

    def s4(f):
        return f(0) + f(1) + f(2) + f(3)

    mxx, mxy, mxz = s4(lambda i: x[i] * x[i]), s4(lambda i: x[i] * y[i]), s4(lambda i: x[i] * z[i])
    myy, myz, mzz = s4(lambda i: y[i] * y[i]), s4(lambda i: y[i] * z[i]), s4(lambda i: z[i] * z[i])
    fro2 = mxx + myy + mzz
    det = (
        mxx * (myy * mzz - myz * myz)
        + mxy * (myz * mxz - mxy * mzz)
        + mxz * (mxy * myz - myy * mxz)
    )
    # rank measure sqrt(det) / fro2^1.5 > rank_tol, without the roots and the division
    # (det >= 0 and fro2 > 0; a zero matrix has measure 0).
    rank_ok = (fro2 > 0) & (det > (rank_tol * rank_tol) * (fro2 * fro2 * fro2))
    if rank_tol < 0:
        rank_ok = fro2 >= 0

    def d3(i, j, k):  # det [c_i c_j c_k] = c_i . (c_j x c_k)
        return (
            x[i] * (y[j] * z[k] - z[j] * y[k])
            + y[i] * (z[j] * x[k] - x[j] * z[k])
            + z[i] * (x[j] * y[k] - y[j] * x[k])
        )

    v = [d3(1, 2, 3), -d3(0, 2, 3), d3(0, 1, 3), -d3(0, 1, 2)]
    sgn = jnp.where(v[0] + v[1] + v[2] + v[3] >= 0, 1.0, -1.0)
    v = [sgn * vi for vi in v]
    vmax = jnp.maximum(jnp.maximum(v[0], v[1]), jnp.maximum(v[2], v[3]))
    vmin = jnp.minimum(jnp.minimum(v[0], v[1]), jnp.minimum(v[2], v[3]))
    ok = vmax > 0
    margin = jnp.where(ok, jnp.maximum(vmin / jnp.where(ok, vmax, 1.0), 0.0), 0.0)
    margin = jnp.where(rank_ok, margin, 0.0)
    return rank_ok & (margin > margin_tol), margin


def _columns(X, Y, Z):
    """The m column triples of components X, Y, Z (..., m) (for `_closure_columns`)."""
    return [(X[..., i], Y[..., i], Z[..., i]) for i in range(X.shape[-1])]


def _cross_components(a, b):
    """Components (x, y, z) of a x b for a, b (..., 3)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


def _straight_columns(robot: Robot, R):
    """Straight-cable structure matrix columns (`straight_structure_matrix`) of a batch of
    rotations R (..., 3, 3), as components (..., m) each."""
    A = jnp.einsum("...ij,mj->...mi", R, robot.A_link)  # (..., m, 3) world attachments
    d = robot.P - A
    u = d / jnp.sqrt(jnp.sum(d * d, axis=-1, keepdims=True))
    return _cross_components(A, u)


def _evaluate_batch(
    robot: Robot, cfg: _Config, R, B, u, valid, lam=None, w=None, b=None, diam=None
):
    """`_evaluate` over any leading batch shape (...): R (..., 3, 3), B, u (..., m, 3),
    valid, lam, w, b (..., m); the same eight outputs of shape (...).

    The two closure tests run in components on the whole batch (`_closure_columns`); the
    interference, feasibility and cable-clearance tests are the per-pose functions, vmapped.
    """
    batch = R.shape[:-2]
    m = B.shape[-2]
    cw, mw = _closure_columns(_columns(*_cross_components(B, u)), cfg.margin_tol, cfg.rank_tol)
    cc, mc = _closure_columns(_columns(*_straight_columns(robot, R)), cfg.margin_tol, cfg.rank_tol)
    Rf = R.reshape((-1, 3, 3))
    free = ~jnp.any(jax.vmap(lambda Rp: straight_interference(robot, Rp))(Rf), axis=-1)
    free = free.reshape(batch)
    adm = jnp.all(valid, axis=-1)
    if cfg.bounds is None:
        feas = jnp.zeros(batch, bool)
    else:
        W = jnp.swapaxes(jnp.cross(B, u), -1, -2).reshape((-1, 3, m))

        def feasible(Wp, Rp):
            w_ext = external_torque(LinkWeight(*cfg.weight), Rp)
            return wrench_feasible(Wp, w_ext, cfg.bounds[0], cfg.bounds[1]).feasible

        feas = jax.vmap(feasible)(W, Rf).reshape(batch) & adm
    mw = jnp.where(adm, mw, 0.0)
    mc = jnp.where(free, mc, 0.0)
    wrapping = cw & adm
    if cfg.interference:
        flat = [x.reshape((-1,) + x.shape[len(batch) :]) for x in (B, lam, w, b)]
        cl = jax.vmap(
            lambda Rp, Bp, lp, wp, bp: _cables_clear(robot, cfg, Rp, Bp, lp, wp, bp, diam)
        )(Rf, *flat)
        clear = wrapping & cl.reshape(batch)
    else:
        clear = jnp.zeros(batch, bool)
    return mw, wrapping, mc, cc & free, free, adm, feas, clear


def _on_link(robot: Robot, R, B):
    if robot.L is None:
        return jnp.ones(B.shape[0], bool)
    z = B @ R[:, 2]
    return (z >= 0) & (z <= robot.L)


def _mesh(shard: bool | None):
    devs = jax.devices()
    if shard is None:
        shard = len(devs) > 1
    if not shard or len(devs) == 1:
        return None
    return Mesh(np.array(devs), ("poses",))


def _put(x, mesh):
    if mesh is None:
        return x
    return jax.device_put(x, NamedSharding(mesh, PartitionSpec("poses")))


def _run_chunks(
    fn,
    inputs: tuple,
    total: int,
    chunk: int,
    mesh,
    progress: bool,
    desc: str,
    unit: str = "pose",
    keep: slice = slice(None),
):
    """Applies the jitted `fn` to fixed-size chunks of the leading axis; pads the last.

    Only the outputs selected by `keep` are gathered, into arrays allocated once (so the
    host memory is that of the kept results, not of every chunk twice).
    """
    from wrapjax._src.progress import progress_bar

    outs: list[np.ndarray] | None = None
    nchunks = max(1, -(-total // chunk))
    with progress_bar(total=total, disable=not progress, desc=desc, unit=unit) as bar:
        for c in range(nchunks):
            lo, hi = c * chunk, min(total, (c + 1) * chunk)
            sl = [np.asarray(x[lo:hi]) for x in inputs]
            if hi - lo < chunk:
                sl = [np.concatenate([x, np.repeat(x[:1], chunk - (hi - lo), axis=0)]) for x in sl]
            res = fn(*[_put(x, mesh) for x in sl])[keep]
            if outs is None:
                outs = [np.empty((total,) + r.shape[1:], dtype=r.dtype) for r in res]
            for o, r in zip(outs, res, strict=True):
                o[lo:hi] = np.asarray(r)[: hi - lo]
            bar.update(hi - lo)
    return outs
