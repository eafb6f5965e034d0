"""Continuation mode: every grid pose reached from the home pose along a stated path.

From R = I with the wrap state `state0`, the third grid angle goes from 0 to its value, then
the second, then the first (tilt grids: spin, then tilt, then azimuth; ZYX grids: roll, then
pitch, then yaw). Each leg runs through the grid values in order (0 outwards, both signs
separately) with `wrapjax.rollout` and enough sub-steps for an unambiguous branch choice
(each leg its own count: the largest step of that leg's grid axis over `max_substep_deg`);
poses whose history is lost are inadmissible. Only the bulk leg (the first angle) is
evaluated (`_evaluate_batch`); the first two legs only give it its starting states.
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
from wrapjax._src.workspace.evaluate import _evaluate_batch, _run_chunks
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


@functools.partial(jax.jit, static_argnames=("kind", "substeps", "max_step_rad"))
def _line_chunk(robot, angles, lam, n, w, ok, *, kind, substeps, max_step_rad):
    """Rollouts of a chunk of lines.

    Args:
        angles: (Lc, L, 3) grid angles along each line, deg.
        lam, n, w, ok: (Lc, m) wrap state of each line at its first sample.

    Returns:
        R (Lc, L, 3, 3) and the `RolloutOutput` fields (lam, n, wrap_angle, valid,
        leave_point, direction, pitch) of shape (Lc, L, m) / (Lc, L, m, 3): the wrap state
        and kinematics after each sample.
    """
    R = _rot(kind, angles[..., 0], angles[..., 1], angles[..., 2])

    def one(Rl, s):
        return rollout(robot, Rl, s, substeps=substeps, max_step_rad=max_step_rad)[1]

    o = jax.vmap(one)(R, WrapState(lam, n, w, ok))
    return R, o.lam, o.n, o.wrap_angle, o.valid, o.leave_point, o.direction, o.pitch


@functools.partial(jax.jit, static_argnames=("cfg",))
def _line_stats(robot, R, lam, n, w, valid, B, u, b, diam=None, *, cfg):
    """The statics of a chunk of rolled-out lines (`_line_chunk` outputs): the eight
    `_evaluate_batch` outputs of shape (Lc, L) (the cables_clear test, when `cfg` has a
    diameter, on each sample's own kinematics: the carried wrap angles), then lam (int8)
    and n (int16) (Lc, L, m).

    A separate compiled function from the rollout: XLA's CPU fusion of the two into one
    program costs more than the two apart (measured).
    """
    st = _evaluate_batch(robot, cfg, R, B, u, valid, lam, w, b, diam=diam)
    return (*st, lam.astype(jnp.int8), n.astype(jnp.int16))


#: Fewest lines a chunk holds before lines are cut into segments along their samples (a
#: chunk of a few long lines would make the sequential scan the whole cost).
_MIN_LINES = 64
#: Samples per segment aimed at when lines are cut (so that as many lines as fit run at once).
_MIN_SEGMENT = 128


def _run_segments(fn, angles, states, chunk_size, ndev, mesh, progress, nkeep):
    """Runs `fn` on groups of lines cut into segments of samples, the wrap state carried.

    Each call sees one sample more than it reports, the last sample of the previous segment
    (for the first segment, sample 0 twice), evaluated from the state after it: a zero step
    that leaves the state as it is (as at the start of every leg), so that the step into
    the segment is sub-stepped and certified as inside one rollout.

    Args:
        fn: the jitted chunk function; returns `nkeep` per-sample outputs, then the wrap
            state (lam, n, w, valid) after each sample.
        angles: (lines, L, 3); states: four (lines, m) arrays (lam, n, w, ok).
        nkeep: outputs kept (0: only the state, legs A and B).

    Returns:
        The `nkeep` kept outputs of shape (lines, L, ...) (for nkeep = 0 the wrap state
        (lam, n, w, valid) of shape (lines, L, m)).
    """
    from wrapjax._src.progress import progress_bar
    from wrapjax._src.workspace.evaluate import _put

    total, L = angles.shape[0], angles.shape[1]
    lines = min(total, max(_MIN_LINES, chunk_size // _MIN_SEGMENT))
    ngroups = -(-total // lines)
    lines = -(-total // ngroups)
    lines = -(-lines // ndev) * ndev
    S = max(1, chunk_size // lines - 1)  # reported samples per call
    outs = None
    with progress_bar(total=total * L, disable=not progress, desc="workspace", unit="pose") as bar:
        for g0 in range(0, total, lines):
            g1 = min(total, g0 + lines)
            pad = lines - (g1 - g0)
            st = [np.asarray(x[g0:g1]) for x in states]
            st = [np.concatenate([x, np.repeat(x[:1], pad, axis=0)]) for x in st]
            ang = np.asarray(angles[g0:g1])
            ang = np.concatenate([ang, np.repeat(ang[:1], pad, axis=0)])
            for s0 in range(0, L, S):
                s1 = min(L, s0 + S)
                idx = np.concatenate([[max(s0 - 1, 0)], np.arange(s0, s1)])
                idx = np.concatenate([idx, np.full(S + 1 - idx.size, s1 - 1)])
                res = fn(*[_put(x, mesh) for x in (ang[:, idx], *st)])
                res = [np.asarray(r) for r in res]
                kept = res[:nkeep] if nkeep else res
                if outs is None:
                    outs = [np.empty((total, L) + r.shape[2:], r.dtype) for r in kept]
                for o, r in zip(outs, kept, strict=True):
                    o[g0:g1, s0:s1] = r[: g1 - g0, 1 : 1 + s1 - s0]
                last = s1 - s0  # position of sample s1 - 1 in this call
                st = [r[:, last] for r in res[nkeep:]]
                bar.update((g1 - g0) * (s1 - s0))
    return outs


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
        bulk = desc == "C"

        def fn(*xs):
            out = _line_chunk(robot, *xs, kind=kind, substeps=substeps, max_step_rad=max_step_rad)
            if not bulk:  # legs A and B: only the wrap state, the next leg's start
                return out[1:5]
            return (*_line_stats(robot, *out, diam=diam, cfg=cfg), *out[1:5])

        if L > chunk_size // min(total, _MIN_LINES):
            # Long lines: all lines (or as many as fit) at once, cut along the samples.
            return _run_segments(
                fn, angles, states, chunk_size, ndev, mesh, progress and bulk, 10 if bulk else 0
            )
        most = max(1, chunk_size // L)
        nchunks = max(1, -(-total // most))
        chunk = -(-total // nchunks)  # balanced chunks: the last is barely padded
        chunk = -(-chunk // ndev) * ndev
        keep = slice(0, 10) if bulk else slice(None)
        return _run_chunks(
            fn,
            (angles, *states),
            total,
            chunk,
            mesh,
            progress and bulk,
            "workspace",
            unit="line",
            keep=keep,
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
