"""Per-pose statics of a workspace map and the chunked, optionally sharded, runner.

`_evaluate` turns one pose's wrap-aware cable paths into the map's per-pose outputs (closure
margins with wrapped and straight cables, interference with the link, admissibility,
feasibility, and, with a cable diameter, whether the cables clear each other: `_cables_clear`);
`_run_chunks` applies a jitted function to fixed-size chunks of poses (static shapes, the last
chunk padded), so that a sweep of any size compiles once and runs in bounded memory.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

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
    itemsize x m^2 x (100 + 8 K), is 5-12 % above those.
    """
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
