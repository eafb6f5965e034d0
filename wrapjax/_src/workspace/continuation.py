"""Continuation mode: every grid pose reached from the home pose along a stated path.

From R = I with the wrap state `state0`, the third grid angle goes from 0 to its value, then
the second, then the first (tilt grids: spin, then tilt, then azimuth; ZYX grids: roll, then
pitch, then yaw). Each leg runs through the grid values in order (0 outwards, both signs
separately) with `wrapjax.rollout` and enough sub-steps for an unambiguous branch choice;
poses whose history is lost are inadmissible.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.robot import Robot
from wrapjax._src.rollout import rollout
from wrapjax._src.state import WrapState, cable_geometries, initial_state
from wrapjax._src.workspace.evaluate import _evaluate, _run_chunks
from wrapjax._src.workspace.grids import _rot

__all__ = ["home_state"]


def home_state(robot: Robot) -> WrapState:
    """A default wrap state at R = I: free where the straight cable clears the link, else
    wrapped (lam = sign(phi), n = 0)."""
    with jax.ensure_compile_time_eval():
        g = cable_geometries(robot, jnp.eye(3, dtype=robot.P.dtype))
    phi, beta = np.asarray(g.phi), np.asarray(g.beta)
    lam = np.where(np.abs(phi) <= beta, 0, np.where(phi > 0, 1, -1))
    return initial_state(robot, np.eye(3), lam)


def _axis_paths(v: np.ndarray):
    """Paths from 0 through the grid values of one axis, each sign separately.

    Returns:
        (paths (nb, L) deg, branch (Nv,), position (Nv,)): grid value j is sample
        `position[j]` of path `branch[j]`; paths are padded by repeating their last value.
    """
    groups = [np.nonzero(v >= 0)[0], np.nonzero(v < 0)[0][::-1]]
    groups = [g for g in groups if g.size]
    L = 1 + max(g.size for g in groups)
    paths = np.zeros((len(groups), L))
    branch = np.zeros(v.size, np.int64)
    pos = np.zeros(v.size, np.int64)
    for b, g in enumerate(groups):
        vals = np.concatenate([[0.0], v[g]])
        paths[b, : vals.size] = vals
        paths[b, vals.size :] = vals[-1]
        branch[g] = b
        pos[g] = np.arange(1, g.size + 1)
    return paths, branch, pos


def _substeps(paths: np.ndarray, max_substep_deg: float) -> int:
    step = np.max(np.abs(np.diff(paths, axis=1))) if paths.shape[1] > 1 else 0.0
    return max(1, math.ceil(step / max_substep_deg - 1e-9))


@functools.partial(
    jax.jit, static_argnames=("kind", "cfg", "substeps", "max_step_rad", "stats", "compact")
)
def _line_chunk(
    robot, angles, lam, n, w, ok, diam=None, *, kind, cfg, substeps, max_step_rad, stats, compact
):
    """Rollouts of a chunk of lines and, with `stats`, the statics at every sample.

    Args:
        angles: (Lc, L, 3) grid angles along each line, deg.
        lam, n, w, ok: (Lc, m) wrap state of each line at its first sample.
        diam: (m,) cable diameters (used when `cfg.interference`).
        stats: also evaluate the statics (legs whose samples are only starting states of
            the next leg skip them).
        compact: return only the statics and (lam int8, n int16) (the bulk leg).

    Returns:
        (lam, n, w, valid) of shape (Lc, L, m) (the wrap state after each sample) and, with
        `stats`, the eight `_evaluate` outputs of shape (Lc, L) (the cables_clear test,
        when `cfg` has a diameter, on each sample's own kinematics: the carried wrap
        angles); with `compact` the eight outputs, then lam (int8) and n (int16).
    """
    R = _rot(kind, angles[..., 0], angles[..., 1], angles[..., 2])

    def one(Rl, s):
        return rollout(robot, Rl, s, substeps=substeps, max_step_rad=max_step_rad)[1]

    out = jax.vmap(one)(R, WrapState(lam, n, w, ok))
    state = (out.lam, out.n, out.wrap_angle, out.valid)
    if not stats:
        return state
    ev = jax.vmap(jax.vmap(lambda R_, *o: _evaluate(robot, cfg, R_, *o, diam=diam)))
    st = ev(R, out.leave_point, out.direction, out.valid, out.lam, out.wrap_angle, out.pitch)
    if compact:
        return (*st, out.lam.astype(jnp.int8), out.n.astype(jnp.int16))
    return (*state, *st)


def _pad_paths(paths: np.ndarray, L: int) -> np.ndarray:
    """Pads paths (nb, l) to (nb, L) by repeating the last value."""
    return np.concatenate([paths, np.repeat(paths[:, -1:], L - paths.shape[1], axis=1)], axis=1)


def _continuation(
    robot, grid, cfg, state0, chunk_size, max_substep_deg, max_step_rad, mesh, progress, diam=None
):
    """The continuation sweep; `chunk_size` poses per compiled chunk (the caller caps it by
    the memory budget of the interference test when `cfg.interference`); diam (m,) the
    cable diameters."""
    kind = grid.kind
    dt = np.dtype(robot.P.dtype)
    ax0, ax1, ax2 = grid.axes
    N0, N1, N2 = grid.shape
    p2, b2, q2 = _axis_paths(ax2)
    p1, b1, q1 = _axis_paths(ax1)
    p0, b0, q0 = _axis_paths(ax0)
    # Each leg has its own sub-step count (from its own largest grid step) and its own
    # chunk of lines: a leg of a few lines is not padded to the bulk leg's chunk, and the
    # bulk leg is not sub-stepped for the coarse steps of another axis.
    ndev = 1 if mesh is None else mesh.size

    def run(paths, angles, states, desc):
        total, L = angles.shape[0], angles.shape[1]
        substeps = _substeps(paths, max_substep_deg)
        most = max(1, chunk_size // L)
        nchunks = max(1, -(-total // most))
        chunk = -(-total // nchunks)  # balanced chunks: the last is barely padded
        chunk = -(-chunk // ndev) * ndev
        bulk = desc == "C"

        def fn(*xs):
            return _line_chunk(
                robot,
                *xs,
                diam=diam,
                kind=kind,
                cfg=cfg,
                substeps=substeps,
                max_step_rad=max_step_rad,
                stats=bulk,
                compact=bulk,
            )

        return _run_chunks(
            fn,
            (angles, *states),
            total,
            chunk,
            mesh,
            progress and bulk,
            "workspace",
            unit="line",
        )

    zeros = np.zeros_like
    # Leg A: the third angle from 0 (the others 0); one line per sign branch.
    angA = np.stack([zeros(p2), zeros(p2), p2], axis=-1).astype(dt)
    stA0 = [np.repeat(np.asarray(x)[None], p2.shape[0], axis=0) for x in state0]
    outA = run(p2, angA, stA0, "A")
    stA = [x[b2, q2] for x in outA[:4]]  # (N2, m)
    # Leg B: the second angle from 0 at each third-angle value; lines (k, branch).
    nb1 = p1.shape[0]
    L1 = p1.shape[1]
    pB = np.broadcast_to(p1[None], (N2, nb1, L1))
    a2B = np.broadcast_to(ax2[:, None, None], (N2, nb1, L1))
    angB = np.stack([np.zeros_like(pB), pB, a2B], axis=-1).reshape(N2 * nb1, L1, 3).astype(dt)
    stB0 = [np.repeat(x, nb1, axis=0) for x in stA]
    outB = run(p1, angB, stB0, "B")
    lineB = np.arange(N2)[:, None] * nb1 + b1[None, :]  # (N2, N1)
    stB = [
        x[lineB, q1[None, :]].swapaxes(0, 1).reshape((N1 * N2,) + x.shape[2:]) for x in outB[:4]
    ]  # lines (j, k) -> (N1 * N2, m)
    # Leg C (the bulk): the first angle from 0 on each line (j, k, branch).
    nb0 = p0.shape[0]
    a1C = np.repeat(ax1, N2)
    a2C = np.tile(ax2, N1)
    L0 = p0.shape[1]
    shp = (N1 * N2, nb0, L0)
    angC = (
        np.stack(
            [
                np.broadcast_to(p0[None], shp),
                np.broadcast_to(a1C[:, None, None], shp),
                np.broadcast_to(a2C[:, None, None], shp),
            ],
            axis=-1,
        )
        .reshape(N1 * N2 * nb0, L0, 3)
        .astype(dt)
    )
    stC0 = [np.repeat(x, nb0, axis=0) for x in stB]
    del angB, outB, stB0
    outC = run(p0, angC, stC0, "C")  # the statics and the compact (lam, n), not w or valid
    del angC, stC0
    lineC = np.arange(N1 * N2)[:, None] * nb0 + b0[None, :]  # (N1 * N2, N0)
    res = [x[lineC, q0[None, :]] for x in outC]
    del outC
    # (N1 * N2, N0, ...) -> (N0, N1, N2, ...)
    return [np.moveaxis(r.reshape((N1, N2, N0) + r.shape[2:]), 2, 0) for r in res]
