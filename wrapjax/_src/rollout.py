"""Rollout: the wrap state carried along a trajectory.

A rollout is computed in three stages:

1. the geometry of every cable at every (sub-)sample, in parallel;
2. the discrete wrap-state recurrence (`wrap_transition`) on gradient-free values: evaluated
   in parallel from candidate branches (a cumulative sum of the jumps of phi) that are checked
   against the recurrence, with a sequential loop only from the first sample where the check
   fails (none on well-sampled trajectories), so the states are the recurrence's exactly;
3. the differentiable kinematics and Jacobians at every sample, in parallel, from the
   geometry and the discrete states.

So reverse-mode gradients never run through the recurrence.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.jacobian import jacobian_closed_form_components
from wrapjax._src.kernels.link_geometry import (
    CableGeometry,
    rotate_stacked,
    to_link_components,
)
from wrapjax._src.kernels.link_wrap import (
    cable_kinematics_components,
    lift_phi,
    lift_phi_jump,
    transition_branch,
    transition_core,
)
from wrapjax._src.numerics import TWO_PI, acos, unit_components
from wrapjax._src.robot import Robot
from wrapjax._src.rotations import interpolate_rotations, validate_rotations
from wrapjax._src.state import WrapState, cable_geometries

__all__ = ["RolloutOutput", "StepBound", "rollout", "step", "step_bound", "pose_kinematics"]

DEFAULT_MAX_STEP_RAD = 0.5 * math.pi


class RolloutOutput(NamedTuple):
    """Per-sample kinematics of every cable along a trajectory.

    Shapes are (T, m) or (T, m, 3) for T samples and m cables; lengths in the robot's unit.

    Attributes:
        length: cable length from P_i to A_i.
        wrap_angle: wrap angle >= 0, rad (0 when free).
        lam: int32 wrap direction in {-1, 0, +1}.
        n: int32 completed revolutions.
        leave_point: B_i in the world frame (= A_i when free).
        direction: unit vector u_i of the straight segment at B_i, towards P_i, world frame.
        pitch: helix pitch b_i (rise along the axis per rad of wrap), 0 when free.
        jacobian: d length / d omega, omega the world-frame angular velocity of the link:
            the closed form -(B_i x u_i) (model.md section 4).
        valid: the sample is inside the model: base point outside the cylinder, history not
            lost to coarse sampling, leave point on a finite link.
    """

    length: jax.Array
    wrap_angle: jax.Array
    lam: jax.Array
    n: jax.Array
    leave_point: jax.Array
    direction: jax.Array
    pitch: jax.Array
    jacobian: jax.Array
    valid: jax.Array


class StepBound(NamedTuple):
    """Bounds (T, m) on how far one step can move each cable's angles (see `step_bound`).

    Attributes:
        wrap_rad: bound on |change of lam phi - beta| (any lam), rad.
        phi_rad: bound on |change of phi| (the base point's angle seen from the link), rad.
        exists: the bounds hold (the base point stays outside the cylinder over the step).
    """

    wrap_rad: jax.Array
    phi_rad: jax.Array
    exists: jax.Array


class Certificate(NamedTuple):
    """Where the branch choice of sample t is provably right, (T, m) each.

    Attributes:
        wrapped: for a cable wrapped at t - 1 (the nearest branch of its wrap angle is right).
        free: for a cable free at t - 1 (the nearest lift of phi is right).
    """

    wrapped: jax.Array
    free: jax.Array


def _certify(robot: Robot, R: jax.Array, geom: CableGeometry) -> tuple[Certificate, jax.Array]:
    """Both certificates of the steps 1 to T-1 (each (T-1, m)): a bound below pi on the
    relevant angle's change; and the certificate (m,) of sample 0, a zero step (both hold
    where its bound exists).

    The steps' rotation angles (T-1,) are computed once and stored (they would otherwise be
    recomputed for every cable inside the fused loop), and the samples' shift is taken by
    slices, not by a concatenation inside the loop.
    """
    turn, tilt = jax.lax.optimization_barrier(_step_turn_tilt(R))
    rho = jnp.where(geom.outside, geom.rho, robot.a)
    b = _bounds(robot, turn[:, None], tilt[:, None], rho[:-1], rho[1:])
    cert = Certificate(b.exists & (b.wrap_rad < math.pi), b.exists & (b.phi_rad < math.pi))
    return cert, rho[0] > robot.a


def _step_turn_tilt(R: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(turn, tilt), each (T-1,), rad: the angle of the shortest rotation from R[t-1] to R[t]
    about the link axis (theta |k_z|) and across it (theta |k_perp|), see `step_bound`."""
    # The diagonal of R[t-1]^T R[t] (the dot products of matching columns) by one reduction,
    # whose (T-1, 3) result XLA stores once: written as elementwise sums, its cheap terms were
    # copied into every loop that reads them, each re-reading both rotations.
    diag = jnp.sum(R[:-1] * R[1:], axis=-2)
    rzz = diag[:, 2]
    tr = diag[:, 0] + diag[:, 1] + rzz
    c = jnp.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    theta = acos(c)
    # (R^T R')_zz = cos(theta) + (1 - cos(theta)) k_z^2; tiny steps: take |k_z| = |k_perp| = 1.
    resolved = (1.0 - c) > 1e-9
    kz2 = jnp.clip((rzz - c) / jnp.where(resolved, 1.0 - c, 1.0), 0.0, 1.0)
    # (theta |k_z|, theta |k_perp|) as one (T-1, 2) array written by one loop (two outputs
    # would each recompute or re-read the shared angle and division).
    col = jax.lax.broadcasted_iota(jnp.int32, kz2.shape + (2,), kz2.ndim)
    k2 = jnp.where(col == 0, kz2[..., None], 1.0 - kz2[..., None])
    turn_tilt = theta[..., None] * jnp.where(resolved[..., None], jnp.sqrt(k2), 1.0)
    return turn_tilt[..., 0], turn_tilt[..., 1]


def _bounds(robot: Robot, turn, tilt, rho_prev, rho) -> StepBound:
    """`step_bound` from the steps' turn and tilt (S, 1) and the guarded rho (S, m) at both
    ends of each step."""
    Z = (jnp.linalg.norm(robot.P, axis=-1) + jnp.abs(robot.h))[None, :]
    a = robot.a
    rho_lo = jnp.minimum(rho_prev, rho) - tilt * Z
    exists = rho_lo > a
    r = jnp.where(exists, rho_lo, 2.0 * a)
    phi_rad = turn + tilt * Z / r
    wrap_rad = phi_rad + tilt * Z * a / (r * jnp.sqrt(r * r - a * a))
    return StepBound(wrap_rad, phi_rad, exists)


def step_bound(robot: Robot, R: jax.Array, geom: CableGeometry) -> StepBound:
    """Upper bounds (T, m) on how much each cable's angles can change from sample t-1 to t.

    Between R[t-1] and R[t] the link turns by theta about a link-frame axis k (the shortest
    rotation). With p = (x, y, z) the base point in {O_i} and omega = theta k,
    d phi = omega_z - z (omega_x x + omega_y y) / rho^2 and d rho = z (omega_y x - omega_x y)
    / rho, so over the step |d rho| <= theta |k_perp| Z and
    |d phi| <= theta |k_z| + theta |k_perp| Z / rho_lo, |d beta| <= a theta |k_perp| Z /
    (rho_lo t_lo), with Z = |P| + |h| >= |z|, rho_lo = min(rho[t-1], rho[t]) - theta |k_perp| Z
    and t_lo = sqrt(rho_lo^2 - a^2). The wrap angle lam phi - beta + 2 pi k changes by less
    than the sum. A wrapped cable's nearest branch is the true one when the wrap bound is
    below pi; a free cable's nearest lift of phi is the true one when the phi bound is (its
    entry direction and angle follow from the lifted phi). Where rho_lo <= a there is no bound
    and the step is not certified. Sample 0 (evaluated from the given state at R[0]) has a
    zero step.
    """
    turn, tilt = _step_turn_tilt(R)
    zero = jnp.zeros((1,), R.dtype)
    turn = jnp.concatenate([zero, turn])[:, None]  # rotation about the link axis
    tilt = jnp.concatenate([zero, tilt])[:, None]  # rotation across it
    rho = jnp.where(geom.outside, geom.rho, robot.a)
    return _bounds(robot, turn, tilt, jnp.concatenate([rho[:1], rho[:-1]]), rho)


def _transition_scan(state0: WrapState, phi, beta, outside, cert, max_step_rad):
    """Runs the discrete recurrence over samples; returns (final state, per-sample states).

    The arithmetic is that of `wrap_transition` (`transition_core`); the lift of phi next to
    the previous sample's (free cables) and the flags are computed beforehand, in parallel.
    The recurrence itself is evaluated in parallel from candidate branches and checked
    (`_transition_parallel`); a sequential loop takes over from the first sample where the
    check fails, so the states are those of the plain per-sample recurrence, bit for bit.
    """
    lam, w, n, amb = _transition_parallel(state0, phi, beta, outside, max_step_rad)
    # ok_t = ok_{t-1} & good_t & ~amb_t: a cumulative AND along the samples (sample 0, a zero
    # step, is certified where its bound exists; the steps 1 to T-1 by slices).
    cert, cert0 = cert
    good0 = outside[0] & cert0 & ~amb[0]
    good = outside[1:] & jnp.where(lam[:-1] != 0, cert.wrapped, cert.free) & ~amb[1:]
    T = phi.shape[0]
    first_bad = jnp.where(good0, jnp.minimum(_first_true(~good), T - 1) + 1, 0)
    ok = state0.ok[None] & (jax.lax.broadcasted_iota(jnp.int32, phi.shape, 0) < first_bad[None])
    states = WrapState(lam, n, w.astype(state0.w.dtype), ok)
    return jax.tree_util.tree_map(lambda x: x[-1], states), states


def _prepend(first: jax.Array, rest: jax.Array) -> jax.Array:
    """`concatenate([first[None], rest])` along axis 0, as `rest` written in place into a
    broadcast of `first` (XLA:CPU writes a concatenation in a scalar loop, an update of a
    slice in a vectorised one)."""
    full = jnp.broadcast_to(first[None], (rest.shape[0] + 1,) + rest.shape[1:])
    return jax.lax.dynamic_update_slice_in_dim(full, rest.astype(full.dtype), 1, axis=0)


def _first_true(flags: jax.Array) -> jax.Array:
    """Index along axis 0 of the first True of `flags` (..., the shape of flags[0]); the
    length of axis 0 where there is none. One reduction (no cumulative scan)."""
    T = flags.shape[0]
    iota = jax.lax.broadcasted_iota(jnp.int32, flags.shape, 0)
    return jnp.min(jnp.where(flags, iota, T), axis=0, initial=T)


def _before_first(flags: jax.Array) -> jax.Array:
    """`t < (first t with flags[t])` along axis 0: a cumulative AND of `~flags`."""
    iota = jax.lax.broadcasted_iota(jnp.int32, flags.shape, 0)
    return iota < _first_true(flags)[None]


@jax.custom_batching.custom_vmap
def _batch_min(t: jax.Array) -> jax.Array:
    """`t` itself; under `vmap`, its minimum over the batch (unbatched), so that a loop
    started there runs once for the whole batch with an unbatched index."""
    return t


@_batch_min.def_vmap
def _batch_min_rule(axis_size, in_batched, t):
    del axis_size
    return (jnp.min(t, axis=0) if in_batched[0] else t), False


def _step_states(lam_prev, w_prev, phi, beta, phi_free, outside, max_step_rad):
    """One step of the recurrence (elementwise): (lam int32, w, n int32, ambiguous); where
    the base point is inside the cylinder the state is held."""
    lam_f, w_t, n_f, amb = transition_core(
        lam_prev.astype(phi.dtype), w_prev, phi, beta, phi_free, max_step_rad
    )
    lam = jnp.where(outside, lam_f.astype(jnp.int32), lam_prev)
    w = jnp.where(outside, w_t, w_prev)
    return lam, w, jnp.floor(w / TWO_PI).astype(jnp.int32), amb


def _mode(phi_c: jax.Array, beta: jax.Array) -> jax.Array:
    """The direction (float, in {-1, 0, +1}) that the continuous angle phi_c gives: +1 past
    +beta, -1 past -beta, 0 (free) between."""
    one = jnp.ones_like(phi_c)
    return jnp.where(phi_c > beta, one, jnp.where(phi_c < -beta, -one, 0.0 * one))


class _Candidate(NamedTuple):
    """A step's candidate state from a candidate previous direction (`_candidate`), floats:
    the shifted angle raw = lam_prev phi - beta, the new direction, wrap angle and continued
    angle (`transition_branch`), the flag of a deep entry, and the direction that phi_c itself
    gives (`_mode`)."""

    raw: jax.Array
    lam: jax.Array
    w: jax.Array
    w_cont: jax.Array
    entry_ambiguous: jax.Array
    mode: jax.Array


def _candidate(lam_prev, K, phi, beta, phi_free, max_step_rad) -> _Candidate:
    """The step `transition_branch` from the candidate previous direction `lam_prev` on the
    branch that K gives (lam = +1: phi_c = phi + 2 pi K; lam = -1: phi_c = -(w + beta) =
    phi - 2 pi K), elementwise."""
    raw = lam_prev * phi - beta
    lam_f, w, _, w_cont, entry_amb = transition_branch(
        lam_prev, raw, lam_prev * K, beta, phi_free, max_step_rad
    )
    return _Candidate(raw, lam_f, w, w_cont, entry_amb, _mode(phi + TWO_PI * K, beta))


def _check(c: _Candidate, lam_prev, w_prev, K, outside, max_step_rad):
    """`(ambiguous, passed)` of a candidate step given the previous candidate wrap angle: the
    flags of `transition_core`, and whether the step is the recurrence's (the branch it picks
    from `w_prev` is K's, the new direction is the mode phi_c gives, the base point is
    outside). Elementwise."""
    wrapped_prev = lam_prev != 0
    amb = c.entry_ambiguous | (wrapped_prev & (jnp.abs(c.w_cont - w_prev) > max_step_rad))
    k_true = jnp.round((w_prev - c.raw) / TWO_PI)
    passed = outside & (c.lam == c.mode) & (~wrapped_prev | (k_true == lam_prev * K))
    return amb, passed


def _transition_parallel(state0: WrapState, phi, beta, outside, max_step_rad):
    """The states (lam, w, n, ambiguous), each (T, m), of the recurrence `_step_states`.

    Every sample's phi_c (the base point's angle counted continuously, `wrap_transition`) is
    phi + 2 pi K with an integer K that changes by the jumps of the lifted phi: a cumulative
    sum, in parallel. From K the candidate direction at each sample (phi_c against +-beta) and
    the candidate branch of the next step follow, and the step is evaluated for all samples at
    once (`transition_branch`). The candidates are checked against the recurrence: each
    sample's branch must be the one `transition_core` picks from the candidate state before
    it, its direction the one the step gives, and the base point outside the cylinder. Where
    every sample passes, the candidates are the recurrence's states exactly (by induction over
    the samples); from the first sample that fails on, a sequential loop evaluates
    `_step_states` (under `vmap` the loop runs as long as the longest such tail, zero steps
    when none fails, which is the rule on well-sampled trajectories).

    Sample 0 (a step from the given state at this pose, phi_free = phi) and the steps 1 to
    T-1 are evaluated apart, the latter from slices of the geometry at both ends of each step
    (the previous sample's K is K minus the step's jump), so that no (T, m) array but the
    outputs is assembled from shifted pieces (XLA:CPU writes a concatenation in a scalar loop
    with its producers inside).
    """
    dtype = phi.dtype
    T = phi.shape[0]
    lam0_f = state0.lam.astype(dtype)
    w0 = state0.w.astype(dtype)
    # K at sample 0 from the given state (phi_c = lam0 (w0 + beta) when wrapped, else phi).
    K0 = jnp.where(state0.lam != 0, jnp.round((lam0_f * (w0 + beta[0]) - phi[0]) / TWO_PI), 0.0)
    first = _candidate(lam0_f, K0, phi[0], beta[0], phi[0], max_step_rad)
    # Steps 1 to T-1 (row s is sample s + 1): phi lifted next to the previous sample's, the
    # jump of the lift, K (integers, summed exactly) there and at the previous sample.
    phi_free, jump = lift_phi_jump(phi[1:], phi[:-1])
    K = K0 + jnp.cumsum(jump, axis=0).astype(dtype)
    K_prev = K - jump.astype(dtype)
    lam_prev = _mode(phi[:-1] + TWO_PI * K_prev, beta[:-1])
    steps = _candidate(lam_prev, K, phi[1:], beta[1:], phi_free, max_step_rad)
    # Each step is checked against the candidate wrap angle before it: sample 0's, then the
    # steps' own.
    w = _prepend(first.w, steps.w)
    amb0, passed0 = _check(first, lam0_f, w0, K0, outside[0], max_step_rad)
    amb_steps, passed = _check(steps, lam_prev, w[:-1], K, outside[1:], max_step_rad)
    # The first failing sample of the trajectory (T when none), then of the whole batch under
    # vmap (`_batch_min`: the loop index stays unbatched, each step reads and writes one row
    # of samples as in a scan). From there every step is recomputed in sequence: exact for
    # all trajectories, as a step from an exact state reproduces the candidate that passed.
    first_fail = jnp.where(passed0, _first_true(~passed) + 1, 0)
    t_start = _batch_min(jnp.min(first_fail))
    # Where a step passes its check its direction is the mode that phi_c gives (read from fewer
    # arrays than the step); from the first failing sample on the loop below overwrites them.
    lam = _prepend(first.mode.astype(jnp.int32), steps.mode.astype(jnp.int32))
    # n = floor(w / 2 pi) as in `transition_branch`, from the stored angles (one pass over w
    # rather than the step recomputed).
    n = jnp.floor(w / TWO_PI).astype(jnp.int32)
    amb = _prepend(amb0, amb_steps)

    def cond(c):
        return c[0] < T

    def body(c):
        # The previous state is carried (not read back from the arrays, which would make XLA
        # copy them at every step to order the read before the write).
        t, lp, wp, lam_a, w_a, n_a, amb_a = c
        phi_t, beta_t, outside_t = (
            jax.lax.dynamic_index_in_dim(v, t, 0, False) for v in (phi, beta, outside)
        )
        phi_p = jax.lax.dynamic_index_in_dim(phi, jnp.maximum(t - 1, 0), 0, False)
        # Sample 0: the state is given at this pose (a zero step, phi_free = phi).
        phi_free_t = jnp.where(t == 0, phi_t, lift_phi(phi_t, phi_p))
        new = _step_states(lp, wp, phi_t, beta_t, phi_free_t, outside_t, max_step_rad)
        arrs = [
            jax.lax.dynamic_update_index_in_dim(a, v, t, 0)
            for a, v in zip((lam_a, w_a, n_a, amb_a), new, strict=True)
        ]
        return (t + 1, new[0], new[1], *arrs)

    tp = jnp.maximum(t_start - 1, 0)
    is_first = t_start == 0
    lp = jnp.where(is_first, state0.lam, jax.lax.dynamic_index_in_dim(lam, tp, 0, False))
    wp = jnp.where(is_first, w0, jax.lax.dynamic_index_in_dim(w, tp, 0, False))
    _, _, _, lam, w, n, amb = jax.lax.while_loop(cond, body, (t_start, lp, wp, lam, w, n, amb))
    return lam, w, n, amb


def _kinematics_all(robot: Robot, R: jax.Array, geom, lam, w_state):
    """Differentiable kinematics at every sample (..., m) given the discrete states.

    Written in components over whole (..., m) arrays (one elementwise loop for XLA); the
    3-vectors (leave point, direction, Jacobian row) are formed in the link frame and rotated
    to the world frame straight into their stacked (..., m, 3) outputs (`rotate_stacked`). The
    Jacobian row is -(B x u) = R (-(B_link x u_link)) (a rotation preserves cross products).
    In float64 only the leave point is rotated; u and -(B x u) follow from it in the world
    frame (below).
    """
    length, w, B_i, u_i, b = cable_kinematics_components(geom, robot.a, lam, w_state)
    B_l = to_link_components(B_i, robot.rA, robot.h, point=True)
    if length.dtype != jnp.float64:
        u_l = to_link_components(u_i, robot.rA, robot.h, point=False)
        jac_l = jacobian_closed_form_components(B_l, u_l)
        B, u, jac = (rotate_stacked(v, R) for v in (B_l, u_l, jac_l))
        return length, w, B, u, b, jac
    # float64: u and the Jacobian row from the stacked world leave points, u = (P - B) / |P - B|
    # (the base points are fixed in the world frame), the same vectors to rounding. XLA then
    # keeps about half the temporaries (10 MB instead of 21 MB at 100 x 1000 poses: fewer fresh
    # pages per call); in float32 the link-frame form above is the faster one (measured with
    # benchmarks/run.py, interleaved rounds).
    B = rotate_stacked(B_l, R)
    B_w = [B[..., c] for c in range(3)]
    u_w = unit_components(*(robot.P[:, c] - B_w[c] for c in range(3)))
    jac_w = jacobian_closed_form_components(B_w, u_w)
    # Stacked by `rotate_stacked` with the identity (a broadcast, no concatenation).
    eye = jnp.eye(3, dtype=B.dtype)
    u, jac = (rotate_stacked(v, eye) for v in (u_w, jac_w))
    return length, w, B, u, b, jac


def _check_inputs(robot: Robot, R: Any, state0: WrapState, substeps: int) -> None:
    if not isinstance(robot, Robot):
        raise TypeError(f"robot: expected a wrapjax.Robot, got {type(robot).__name__}")
    validate_rotations(R, name="R")
    m = robot.P.shape[0]
    if not isinstance(state0, WrapState):
        raise TypeError(f"state0: expected a wrapjax.WrapState, got {type(state0).__name__}")
    for name in WrapState._fields:
        shp = np.shape(getattr(state0, name))
        if shp != (m,):
            raise ValueError(f"state0.{name}: expected shape ({m},), got {shp}")
    if not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps: expected an integer >= 1, got {substeps!r}")


def rollout(
    robot: Robot,
    R: jax.Array,
    state0: WrapState,
    *,
    substeps: int = 1,
    max_step_rad: float = DEFAULT_MAX_STEP_RAD,
) -> tuple[WrapState, RolloutOutput]:
    """Carries the wrap state along a trajectory of link rotations.

    Sample `t` is evaluated from the state after sample `t - 1` (for `t = 0`, from
    `state0`, normally `initial_state(robot, R[0], ...)`), so rollouts chain: pass the
    returned state as `state0` of the next piece.

    Between samples the branch of the wrap is chosen by continuity; this is only unambiguous
    when the wrap angle changes by well under pi per sample. With `substeps > 1` the discrete
    recurrence also visits `substeps - 1` rotations between each pair of samples along the
    shortest rotation (outputs are still given at the samples). Any step whose wrap angle
    changes by more than `max_step_rad` is flagged: `valid` becomes False for that cable from
    there on (never silent aliasing), and so is any step for which the branch choice cannot be
    certified: from the step's rotation (angle and axis) and the geometry at both ends bounds
    on the change of the wrap angle and of phi are computed (see `step_bound`); above pi the
    nearest branch (wrapped cables) or the nearest lift of phi (free cables, which decides the
    direction and depth of an entry) might be the wrong one. Works under `jit` and `vmap`.

    Args:
        robot: the robot.
        R: (T, 3, 3) link-to-world rotations.
        state0: the wrap state at `R[0]` (or after the sample before `R[0]`).
        substeps: static number of sub-steps per interval for the branch choice.
        max_step_rad: largest accepted change of a wrap angle per (sub-)step, rad.

    Returns:
        `(state_T, out)`: the state after the last sample and the per-sample
        `RolloutOutput`.
    """
    _check_inputs(robot, R, state0, substeps)
    return _rollout(robot, jnp.asarray(R, dtype=robot.P.dtype), state0, max_step_rad, substeps)


# The public functions check their inputs in Python and run a module-level jitted function:
# compiled once per robot structure, shapes, dtypes and static options and reused by later
# direct calls (inlined under an outer jit); `max_step_rad` is traced (no recompile).
@functools.partial(jax.jit, static_argnums=(4,))
def _rollout(robot: Robot, R: jax.Array, state0: WrapState, max_step_rad, substeps: int):
    # The geometry is computed once and stored: without the barrier XLA fuses it (now cheap
    # arithmetic, see `atan2`) into every consumer of stages 1 to 3 and recomputes it there.
    geom = jax.lax.optimization_barrier(cable_geometries(robot, R))
    robot_ng = jax.lax.stop_gradient(robot)
    if substeps == 1:
        R_fine = jax.lax.stop_gradient(R)
        g_fine = jax.lax.stop_gradient(geom)
    else:
        R_fine = interpolate_rotations(jax.lax.stop_gradient(R), substeps)
        g_fine = cable_geometries(robot_ng, R_fine)
    cert = _certify(robot_ng, R_fine, g_fine)
    state_T, states = _transition_scan(
        jax.lax.stop_gradient(state0),
        g_fine.phi,
        g_fine.beta,
        g_fine.outside,
        cert,
        max_step_rad,
    )
    if substeps > 1:
        states = jax.tree_util.tree_map(lambda x: x[::substeps], states)
    length, w, B, u, b, jac = _kinematics_all(robot, R, geom, states.lam, states.w)
    valid = states.ok & geom.outside
    if robot.L is not None:
        z_link = jnp.einsum("tmk,tk->tm", B, R[:, :, 2])
        on_link = (z_link >= 0) & (z_link <= robot.L)
        on_link = _before_first(~on_link)
        valid = valid & on_link
        state_T = state_T._replace(ok=state_T.ok & on_link[-1])
    out = RolloutOutput(length, w, states.lam, states.n, B, u, b, jac, valid)
    return state_T, out


def step(
    robot: Robot, state: WrapState, R: jax.Array, *, max_step_rad: float = DEFAULT_MAX_STEP_RAD
):
    """One wrap step at a single pose: `rollout` for T = 1.

    Args:
        robot: the robot.
        state: the wrap state at the previous sample.
        R: (3, 3) link-to-world rotation.
        max_step_rad: see `rollout`.

    Returns:
        `(new_state, out)` with `out` a `RolloutOutput` of (m,) / (m, 3) arrays.
    """
    R = jnp.asarray(R)[None]
    _check_inputs(robot, R, state, 1)
    return _step(robot, state, jnp.asarray(R, dtype=robot.P.dtype), max_step_rad)


@jax.jit
def _step(robot: Robot, state: WrapState, R: jax.Array, max_step_rad):
    new_state, out = _rollout(robot, R, state, max_step_rad, 1)
    return new_state, jax.tree_util.tree_map(lambda x: x[0], out)


def pose_kinematics(
    robot: Robot, R: jax.Array, lam: jax.Array, w_state: jax.Array
) -> RolloutOutput:
    """Kinematics at one pose (3, 3) for a given discrete state (lam, w), with no history.

    Useful for sweeps that fix each cable's branch; `valid` only checks the geometry.
    """
    dt = robot.P.dtype
    return _pose_kinematics(
        robot, jnp.asarray(R, dt), jnp.asarray(lam, jnp.int32), jnp.asarray(w_state, dt)
    )


@jax.jit
def _pose_kinematics(robot: Robot, R, lam, w_state) -> RolloutOutput:
    R, lam, w_state = R[None], lam[None], w_state[None]
    geom = cable_geometries(robot, R)
    length, w, B, u, b, jac = _kinematics_all(robot, R, geom, lam, w_state)
    n = jnp.floor(jax.lax.stop_gradient(w) / (2 * math.pi)).astype(jnp.int32)
    # A free cable is only a valid path while its straight segment clears the link.
    straight_ok = (lam != 0) | (jnp.abs(geom.phi) <= geom.beta)
    out = RolloutOutput(length, w, lam, n, B, u, b, jac, geom.outside & straight_ok)
    return jax.tree_util.tree_map(lambda x: x[0], out)
