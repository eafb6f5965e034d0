"""Enumerate mode: the best wrap branch at each pose, in memory-budgeted chunks.

No history: every combination of wrap branches per cable, lam in {0, +1, -1} and n in
0..n_max (n = 0 when lam = 0), is tried at each pose (`pose_kinematics`); the pose is
admissible if some combination is, and the best combination (largest closure margin) is
reported. This is an upper bound over all histories with at most n_max revolutions.

A pose has (2 n_max + 3)^m branch combinations (sum over the k wrapped cables of
C(m, k) 2^k (n_max + 1)^k), each with its own structure matrix and closure test, so the
working arrays of a chunk grow as poses x combinations. The chunk size is derived from a
memory budget (`DEFAULT_MEMORY_BUDGET_BYTES`, 1 GiB, overridable) and a per-combination
byte count calibrated against XLA's buffer assignment of the compiled chunk
(`enumerate_plan`; tested); sizes that cannot fit are refused before anything is traced.
With a cable diameter the cable-cable interference test runs once per pose, on the reported
(best) combination, and its working bytes (`interference_bytes_per_pose`) are added to each
pose's.
"""

from __future__ import annotations

import functools
import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src import xla_flags
from wrapjax._src.numerics import TWO_PI
from wrapjax._src.robot import Robot
from wrapjax._src.rollout import pose_kinematics
from wrapjax._src.state import cable_geometries
from wrapjax._src.statics.structure import (
    LinkWeight,
    external_torque,
    straight_interference,
)
from wrapjax._src.statics.tension import wrench_feasible
from wrapjax._src.workspace.evaluate import (
    _cables_clear,
    _closure_columns,
    _columns,
    _Config,
    _cross_components,
    _on_link,
    _run_chunks,
    _straight_columns,
    interference_bytes_per_pose,
)
from wrapjax._src.workspace.grids import OrientationGrid, _rot

__all__ = [
    "DEFAULT_MEMORY_BUDGET_BYTES",
    "MAX_COMBINATIONS",
    "EnumeratePlan",
    "branch_options",
    "enumerate_plan",
]

#: Most branch combinations tried at one pose (each is one closure test; 3^7 = 2187 fits,
#: 3^8 = 6561 does not, so enumerate handles at most 7 cables).
MAX_COMBINATIONS = 4096
#: Margins closer than this to the largest at a pose count as ties (the first is reported).
_TIE = 1e-12
#: Default budget for the working arrays of one enumerate chunk, bytes (1 GiB).
DEFAULT_MEMORY_BUDGET_BYTES = 2**30


def branch_options(n_max: int) -> tuple:
    """The per-cable branches ((lam, n), ...): (0, 0), then (+1, k), (-1, k) for k = 0..n_max."""
    return tuple([(0, 0)] + [(s, k) for k in range(n_max + 1) for s in (1, -1)])


def bytes_per_combination(m: int, itemsize: int = 8) -> int:
    """Working bytes of one (pose, branch combination) in the compiled enumerate chunk.

    Calibrated against XLA's buffer assignment (`compiled.memory_analysis()`: temporaries and
    outputs) on CPU: 20.1, 16.9, 16.3 bytes for m = 4 with n_max = 0, 1, 2 (the closed-form
    closure on the broadcast (pose, K, ..., K) grid of combinations) and 2988, 3609, 4281
    bytes for m = 5, 6, 7 (interior-point LP) in float64, half in float32. The estimate,
    itemsize x (3 for m = 4, else 90 m - 50), is 8-47 % above those. With XLA's YNNPACK reduce
    fusions off (`xla_flags.active()`, wrapjax's default) the m = 4 path takes 14.6, 8.9, 8.3
    bytes (n_max = 0, 1, 2; m = 5 unchanged, 2977): the m = 4 estimate is then itemsize x 2.
    """
    if m == 4:
        return int(itemsize) * (2 if xla_flags.active() else 3)
    return int(itemsize) * (90 * m - 50)


class EnumeratePlan(NamedTuple):
    """How an enumerate sweep is cut.

    Attributes:
        combinations: branch combinations per pose, (2 n_max + 3)^m.
        bytes_per_combination: working bytes of one (pose, combination).
        bytes_per_pose: combinations x bytes_per_combination, plus
            interference_bytes_per_pose.
        chunk: poses per compiled chunk (a multiple of the devices).
        budget_bytes: the memory budget the chunk was sized for.
        interference_bytes_per_pose: working bytes of the cable-cable interference test of
            one pose (0 without a cable diameter).
    """

    combinations: int
    bytes_per_combination: int
    bytes_per_pose: int
    chunk: int
    budget_bytes: int
    interference_bytes_per_pose: int = 0


def _largest_n_max(m: int) -> int:
    """The largest n_max with (2 n_max + 3)^m <= MAX_COMBINATIONS (-1 if none)."""
    n = -1
    while (2 * (n + 1) + 3) ** m <= MAX_COMBINATIONS:
        n += 1
    return n


def enumerate_plan(
    m: int,
    n_max: int,
    poses: int,
    *,
    memory_budget_bytes: int | None = None,
    chunk_size: int | None = None,
    itemsize: int = 8,
    devices: int = 1,
    cable_interference: bool = False,
) -> EnumeratePlan:
    """Chunk size of an enumerate sweep from a memory budget.

    Args:
        m: number of cables.
        n_max: largest revolution count tried per cable.
        poses: number of grid poses.
        memory_budget_bytes: working memory allowed for one chunk (all devices together),
            default `DEFAULT_MEMORY_BUDGET_BYTES` (1 GiB).
        chunk_size: optional upper bound on the poses per chunk.
        itemsize: bytes of the float dtype (8 for float64, 4 for float32).
        devices: devices the chunk is sharded over (the chunk is a multiple of it).
        cable_interference: the sweep also tests cable-cable interference (a cable
            diameter is given): `interference_bytes_per_pose(m, itemsize)` more per pose.

    Returns:
        An `EnumeratePlan`; `chunk` = min(chunk_size, poses, budget // bytes_per_pose),
        rounded to the devices.

    Raises:
        ValueError: more than `MAX_COMBINATIONS` combinations per pose (for m >= 8 even with
            n_max = 0: enumerate cannot handle that many cables), or one pose per device
            needs more than the budget; the message says what to change.
    """
    budget = DEFAULT_MEMORY_BUDGET_BYTES if memory_budget_bytes is None else memory_budget_bytes
    if not isinstance(budget, (int, np.integer)) or isinstance(budget, bool) or budget < 1:
        raise ValueError(
            f"memory_budget_bytes: expected an integer number of bytes >= 1, got {budget!r}"
        )
    budget = int(budget)
    K = 2 * n_max + 3
    C = K**m
    if C > MAX_COMBINATIONS:
        best = _largest_n_max(m)
        if best < 0:
            raise ValueError(
                f"mode='enumerate' cannot handle {m} cables: even with n_max = 0 a pose has "
                f"3^{m} = {C} branch combinations, over the limit of {MAX_COMBINATIONS} (at "
                "most 7 cables can be enumerated); use mode='continuation', which follows "
                "one wrap history per pose"
            )
        raise ValueError(
            f"n_max: {K}^{m} = {C} branch combinations per pose exceed {MAX_COMBINATIONS}; "
            f"use n_max <= {best} for {m} cables (or mode='continuation')"
        )
    bpc = bytes_per_combination(m, itemsize)
    ibp = interference_bytes_per_pose(m, itemsize) if cable_interference else 0
    bpp = C * bpc + ibp
    per_budget = (budget // bpp) // devices * devices
    if per_budget < devices:
        raise ValueError(
            f"memory_budget_bytes: one pose's {K}^{m} = {C} branch combinations ({m} cables, "
            f"n_max = {n_max}{', with the cable interference test' if ibp else ''}) need "
            f"about {bpp * devices / 2**20:.2f} MiB of working memory "
            f"({devices} device(s)), over memory_budget_bytes = {budget}; raise "
            "memory_budget_bytes, lower n_max or use mode='continuation'"
        )
    want = max(1, min(poses, chunk_size if chunk_size is not None else poses))
    want = -(-want // devices) * devices
    return EnumeratePlan(C, bpc, bpp, min(want, per_budget), budget, ibp)


def _option_kinematics(robot: Robot, R, options):
    """Kinematics of every cable under every per-cable branch option at one pose R (3, 3).

    Returns:
        (B (K, m, 3) leave points, u (K, m, 3) directions, valid (K, m) (the geometry is
        valid and the leave point is on the link), w (K, m) wrap angles, rad, b (K, m)
        pitches), option k being `options[k]` = (lam, n) for every cable.
    """
    g = cable_geometries(robot, R)
    m = robot.m
    outs = []
    for lam_o, n_o in options:
        lam = jnp.full((m,), lam_o, jnp.int32)
        raw = lam_o * g.phi - g.beta
        w = jnp.where(lam_o == 0, 0.0, jnp.mod(raw, TWO_PI) + TWO_PI * n_o)
        out = pose_kinematics(robot, R, lam, w)
        valid = out.valid & _on_link(robot, R, out.leave_point)
        outs.append((out.leave_point, out.direction, valid, out.wrap_angle, out.pitch))
    return tuple(jnp.stack(x) for x in zip(*outs, strict=True))


def _enumerate_batch(robot: Robot, cfg: _Config, R, options, combos, diam=None):
    """Best branch combination at each pose of a batch R (P, 3, 3): the `_evaluate`
    outputs of the best one (P,), and its (lam (P, m) int8, n (P, m) int16).

    The closure tests of all (pose, combination) pairs run in components on the whole
    (P, C) batch (`_closure_columns`; each combination's columns gathered from the per-
    option kinematics). cables_clear is the interference test of the best combination (its
    own leave points and wrap angles), not a search over combinations."""
    m = robot.m
    K = len(options)
    P = R.shape[0]
    B, u, valid, w, b = jax.vmap(lambda Rp: _option_kinematics(robot, Rp, options))(R)
    X, Y, Z = _cross_components(B, u)  # (P, K, m)
    # Combination c = (k_0, ..., k_{m-1}) (itertools.product order, cable 0 slowest) as a
    # (P, K, ..., K) grid: cable i's option varies along axis 1 + i, so each column is a
    # broadcast of the per-option columns (no gather) and each minor is computed once per
    # combination of the cables it involves.

    def along(a, i):  # (P, K) -> (P, 1, .., K (axis 1 + i), .., 1)
        return a.reshape((P,) + (1,) * i + (K,) + (1,) * (m - 1 - i))

    cols = [(along(X[..., i], i), along(Y[..., i], i), along(Z[..., i], i)) for i in range(m)]
    vc = along(valid[..., 0], 0)
    for i in range(1, m):
        vc = vc & along(valid[..., i], i)
    closure, margin = _closure_columns(cols, cfg.margin_tol, cfg.rank_tol)
    axes = tuple(range(1, m + 1))
    score = jnp.where(vc, margin, -1.0)  # (P, K, ..., K)
    score = jnp.broadcast_to(score, (P,) + (K,) * m).reshape(P, K**m)
    # The best combination: the first (in itertools.product order) whose margin is within
    # _TIE of the largest, so that combinations equal in exact arithmetic (symmetric
    # robots) are not chosen by rounding.
    top = jnp.max(score, axis=1, keepdims=True)
    best = jnp.argmax(score >= top - _TIE, axis=1)  # (P,) flat combination index
    adm = jnp.any(vc, axis=axes)
    mw = jnp.maximum(jnp.take_along_axis(score, best[:, None], axis=1)[:, 0], 0.0)
    clos = jnp.any(vc & closure, axis=axes)
    ar = jnp.arange(m)
    cc, mc = _closure_columns(_columns(*_straight_columns(robot, R)), cfg.margin_tol, cfg.rank_tol)
    free = ~jnp.any(jax.vmap(lambda Rp: straight_interference(robot, Rp))(R), axis=-1)
    kb = combos[best]  # (P, m) option of each cable
    if cfg.bounds is None:
        feas = jnp.zeros(best.shape, bool)
    else:
        pi = jnp.arange(R.shape[0])[:, None]
        Wb = jnp.stack([c[pi, kb, ar[None, :]] for c in (X, Y, Z)], axis=1)  # (P, 3, m)

        def feasible(Wp, Rp):
            w_ext = external_torque(LinkWeight(*cfg.weight), Rp)
            return wrench_feasible(Wp, w_ext, cfg.bounds[0], cfg.bounds[1]).feasible

        feas = jax.vmap(feasible)(Wb, R) & adm
    opt = jnp.asarray(np.array(options, dtype=np.int32))  # (K, 2): (lam, n) of each option
    lam_best = opt[kb, 0].astype(jnp.int8)
    n_best = opt[kb, 1].astype(jnp.int16)
    if not cfg.interference:
        clear = jnp.zeros(best.shape, bool)
    else:
        pi = jnp.arange(R.shape[0])[:, None]
        Bb, wb, bb = (x[pi, kb, ar[None, :]] for x in (B, w, b))

        def one(Rp, Bp, lp, wp, bp):
            return _cables_clear(robot, cfg, Rp, Bp, lp, wp, bp, diam)

        clear = clos & jax.vmap(one)(R, Bb, opt[kb, 0], wb, bb)
    stats = (mw, clos, jnp.where(free, mc, 0.0), cc & free, free, adm, feas, clear)
    return (*stats, lam_best, n_best)


@functools.partial(jax.jit, static_argnames=("kind", "cfg", "options", "N1", "N2"))
def _enum_chunk(robot, axes, idx, diam=None, *, kind, cfg, options, N1, N2):
    """Enumeration on a chunk of flat pose indices (C,); diam (m,) the cable diameters (used
    when `cfg.interference`)."""
    combos = jnp.asarray(
        np.array(list(itertools.product(range(len(options)), repeat=robot.m))), jnp.int32
    )
    i0, i1, i2 = idx // (N1 * N2), (idx // N2) % N1, idx % N2
    R = _rot(kind, axes[0][i0], axes[1][i1], axes[2][i2])
    return _enumerate_batch(robot, cfg, R, options, combos, diam)


def _enumerate(
    robot: Robot,
    grid: OrientationGrid,
    cfg: _Config,
    options: tuple,
    plan: EnumeratePlan,
    mesh,
    progress: bool,
    diam=None,
):
    """Runs the enumerate sweep in `plan.chunk`-pose chunks; outputs of grid shape."""
    dt = robot.P.dtype
    _, N1, N2 = grid.shape
    axes = tuple(jnp.asarray(a, dt) for a in grid.axes)

    def fn(idx):
        return _enum_chunk(
            robot, axes, idx, diam, kind=grid.kind, cfg=cfg, options=options, N1=N1, N2=N2
        )

    idx = np.arange(grid.size, dtype=np.int64)
    res = _run_chunks(fn, (idx,), grid.size, plan.chunk, mesh, progress, "workspace")
    return [r.reshape(grid.shape + r.shape[1:]) for r in res]
