"""Joint coordinates from measured tendon lengths (general MJCF `Model`s, issue 10 item 5).

The inverse of `tendon_rollout`: given measured lengths `L (ntendon,)` of a model's tendons
(spatial and fixed) and a wrap state, find the configuration `q (nq,)` whose tendon lengths
match, by a damped Gauss-Newton (Levenberg-Marquardt) iteration in the tangent space (nv): the step
`delta (nv,)` solves `(J^T J + mu s I) delta = -J^T r` with `J` the tendon Jacobian
`ten_J = dL/dqvel` (`tendon_jacobian`, jacfwd through `integrate_pos`) and is applied as
`q <- integrate_pos(q, delta)` (quaternions of ball and free joints stay unit).

Joint ranges (hinge and slide joints with `jnt_limited`) are respected by projection: every
iterate is clipped into `jnt_range`, and a degree of freedom at a bound whose gradient pushes
outwards is held there (removed from the step: a projected, active-set Gauss-Newton). The
estimate flags such dofs in `at_limit`; a measured length that needs a configuration outside
the range gives a residual above the tolerance, so `converged = False`. Ball and free joints
are not limited here.

Three layers, as `wrapjax/_src/pose.py` for the link robot:

* `tendon_pose_from_lengths`: one configuration (pure, fixed shapes, `jit`/`vmap`-able; at
  most `iterations` steps of a `lax.while_loop`);
* `tendon_track`: a `lax.scan` over length samples, warm-started from the previous estimate,
  with the wrap state carried exactly as `tendon_rollout` carries it (each sample's state is
  the rollout step from the previous estimate; a step too coarse for the branch choice is
  flagged in `ambiguous`, and `ok` stays False for that wrap from then on);
* `identify_tendon_state`: the start-up problem: every combination of wrap sides (and, for
  cylinders, revolution counts up to `max_turns`) is solved from several starting
  configurations, the admissible candidates ranked by residual.

Gradients of the estimate with respect to the lengths and the model's arrays follow from the
implicit function theorem at the solution (`jax.lax.custom_root` on the stationarity condition
of the least-squares cost, with the wrap state and the active bounds held), not from
differentiating through the iterations.

Only the public tendon/tree functions are used: `tendon_rollout`, `tendon_state`,
`tendon_lengths`, `tendon_jacobian`, `integrate_pos`.
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.kernels.surface import WrapSegmentState
from wrapjax._src.numerics import POSE_DAMPING_INIT, POSE_DAMPING_MAX, POSE_DAMPING_MIN
from wrapjax._src.pose_inputs import (
    Prepared,
    SolverOptions,
    check_lengths,
    check_state,
    check_type,
    identification_statement,
    prepare,
    rank_distinct,
    solver_options,
)
from wrapjax._src.tendon.paths import tendon_jacobian, tendon_lengths
from wrapjax._src.tendon.rollout import (
    DEFAULT_MAX_STEP_RAD,
    TendonState,
    tendon_rollout,
    tendon_state,
)
from wrapjax._src.tree.kinematics import integrate_pos
from wrapjax._src.tree.model import Model

__all__ = [
    "TendonPoseEstimate",
    "TendonTrackOutput",
    "TendonStateCandidate",
    "TendonStateIdentification",
    "TendonPoseInputError",
    "tendon_pose_from_lengths",
    "tendon_track",
    "identify_tendon_state",
]

DEFAULT_ITERATIONS = 30
# Largest step of one iteration, in tangent-space norm (rad for hinges, length unit for slides).
MAX_STEP = 0.5
# Default cap on the number of wrap-state combinations `identify_tendon_state` enumerates.
MAX_COMBINATIONS = 4096
# Most solve passes per sample in transitions mode (the state re-derived after each).
STATE_PASSES = 4


class TendonPoseInputError(ValueError):
    """Bad input to the tendon pose estimator; names the argument (`.key`) and, where one is
    at fault, the tendon (`.tendon`, 0-based; messages say `tendon {tendon + 1}`)."""

    def __init__(self, message: str, *, key: str | None = None, tendon: int | None = None):
        super().__init__(message)
        self.key = key
        self.tendon = tendon


class TendonPoseEstimate(NamedTuple):
    """The configuration that reproduces measured tendon lengths, with its quality.

    Attributes:
        q: (nq,) qpos (differentiable w.r.t. the lengths and the model's arrays).
        residual: () RMS of the length errors `model - measured`, length unit.
        errors: (ntendon,) length errors `model - measured` at `q`, length unit.
        iterations: () int32 iterations used.
        converged: () bool: a stationary point was reached, the residual is within
            `residual_tol` and every tendon's path is valid there.
        condition: () ratio of the largest to the smallest singular value of `ten_J`
            (ntendon, nv) at `q`; inf where it is rank deficient (fewer tendons than dofs, or
            a dof that no tendon crosses: see `observable`).
        observable: (nv,) bool: the dof moves some tendon (its column of `ten_J` is not
            negligible, `> sqrt(eps)` times the largest column). An unobservable dof keeps its
            starting value; its variance is inf.
        at_limit: (nv,) bool: the dof is held at a bound of its joint range.
        covariance: (nv, nv) covariance of the tangent-space error `e`, `q = q_true (+) e`,
            for independent length noise of standard deviation `length_std` (per unit variance
            when None): `s^2 (J^T J)^-1` over the observable dofs; inf on the diagonal of an
            unobservable dof (0 off it).
        side, turns, angle: (nwrap,) the wrap state at `q` (`TendonState` fields).
        ok: (nwrap,) bool, the wrap's history is trustworthy (transitions mode: the step from
            the guess was certified as in `tendon_rollout`).
        valid: (ntendon,) bool, each tendon's path is admitted at `q` (and trustworthy).
    """

    q: jax.Array
    residual: jax.Array
    errors: jax.Array
    iterations: jax.Array
    converged: jax.Array
    condition: jax.Array
    observable: jax.Array
    at_limit: jax.Array
    covariance: jax.Array
    side: jax.Array
    turns: jax.Array
    angle: jax.Array
    ok: jax.Array
    valid: jax.Array

    @property
    def state(self) -> TendonState:
        """The wrap state at `q` as a `TendonState` (to start a `tendon_track` from)."""
        return TendonState(self.side, self.turns, self.angle, self.ok)


class TendonTrackOutput(NamedTuple):
    """Per-sample estimates along T length samples (nq, nv, ntendon, nwrap as the model).

    Attributes:
        q: (T, nq) estimated qpos.
        residual: (T,) RMS length error, length unit.
        converged: (T,) bool (see `TendonPoseEstimate.converged`).
        iterations: (T,) int32.
        condition: (T,) condition number of `ten_J`.
        at_limit: (T, nv) bool, dofs held at a joint-range bound.
        observable: (T, nv) bool, dofs that move some tendon (see `TendonPoseEstimate`).
        side, turns, angle, ok: (T, nwrap) the carried wrap state (as `tendon_rollout`'s).
        valid: (T, ntendon) bool, as `tendon_rollout`'s `valid`.
        ambiguous: (T, nwrap) bool: the step into this sample could not be certified (the
            first sample where `ok` falls).
    """

    q: jax.Array
    residual: jax.Array
    converged: jax.Array
    iterations: jax.Array
    condition: jax.Array
    at_limit: jax.Array
    observable: jax.Array
    side: jax.Array
    turns: jax.Array
    angle: jax.Array
    ok: jax.Array
    valid: jax.Array
    ambiguous: jax.Array


# --------------------------------------------------------------------------------------------
# The length model at one configuration for a state rule


class _Eval(NamedTuple):
    length: jax.Array  # (ntendon,)
    jac: jax.Array  # (ntendon, nv)
    state: WrapSegmentState  # (nwrap,) fields
    valid: jax.Array  # (ntendon,)


def _evaluate(model: Model, q, s: WrapSegmentState) -> _Eval:
    """Lengths, `ten_J` and the wrap state at q with the state `s` held (each wrap on its
    side, on the branch of its angle nearest `s.angle`)."""
    tl = tendon_lengths(model, q, s)
    J = tendon_jacobian(model, q, s)
    angle = jax.lax.stop_gradient(tl.wrap_angle)
    turns = jnp.floor(angle / (2 * math.pi)).astype(jnp.int32)
    turns = jnp.where(s.side == 0, 0, turns)
    st = WrapSegmentState(s.side, turns, angle, s.ok)
    return _Eval(tl.length, J, st, tl.valid & _tendon_ok(model, s.ok))


def _step_state(model: Model, q_ref, q, s_ref: WrapSegmentState, max_step_rad):
    """The wrap state at q after the `tendon_rollout` step from `s_ref` (the state at q_ref)."""
    _, out = tendon_rollout(
        model, jnp.stack([q_ref, q]), TendonState(*s_ref), max_step_rad=max_step_rad
    )
    return WrapSegmentState(out.side[1], out.turns[1], out.angle[1], out.ok[1])


def _tendon_ok(model: Model, wrap_ok):
    """(ntendon,) all wraps of each tendon ok."""
    ok = jnp.ones((model.ntendon,), jnp.int32)
    if model.nwrap:
        ten = jnp.asarray(np.asarray([w.tendon for w in model.wrap_segments], np.int32))
        ok = ok.at[ten].min(wrap_ok.astype(jnp.int32))
    return ok.astype(bool)


class _Limits(NamedTuple):
    qadr: np.ndarray  # (k,) qpos index of each limited hinge/slide
    dadr: np.ndarray  # (k,) dof index
    jnt: np.ndarray  # (k,) joint index


def _limits(model: Model) -> _Limits:
    js = [
        j
        for j in range(model.njnt)
        if model.jnt_limited[j] and model.jnt_type[j] in ("hinge", "slide")
    ]
    return _Limits(
        np.asarray([model.jnt_qposadr[j] for j in js], np.int64),
        np.asarray([model.jnt_dofadr[j] for j in js], np.int64),
        np.asarray(js, np.int64),
    )


def _clip(model: Model, lim: _Limits, q):
    if lim.jnt.size == 0:
        return q
    rng = model.jnt_range[lim.jnt]
    return q.at[lim.qadr].set(jnp.clip(q[lim.qadr], rng[:, 0], rng[:, 1]))


def _pinned(model: Model, lim: _Limits, q, grad, tol):
    """(nv,) dofs at a bound whose cost gradient points outwards (held there)."""
    nv = model.nv
    pin = jnp.zeros((nv,), bool)
    if lim.jnt.size == 0:
        return pin
    rng = model.jnt_range[lim.jnt]
    x = q[lim.qadr]
    g = grad[lim.dadr]
    lo = (x <= rng[:, 0] + tol) & (g > 0)
    hi = (x >= rng[:, 1] - tol) & (g < 0)
    return pin.at[lim.dadr].set(lo | hi)


def _lm_solve(model, L_meas, q0, s_held, iterations, xtol):
    """Projected Levenberg-Marquardt in the tangent space, the wrap state held; returns
    (q, _Eval, iterations, stationary, pinned)."""
    dtype = L_meas.dtype
    nv = model.nv
    lim = _limits(model)
    e0 = _evaluate(model, q0, s_held)
    big = jnp.asarray(jnp.finfo(dtype).max / 4, dtype)
    eye = jnp.eye(nv, dtype=dtype)
    eps = jnp.finfo(dtype).eps
    tiny = jnp.finfo(dtype).tiny
    floor = (8.0 * eps * jnp.maximum(1.0, jnp.max(jnp.abs(L_meas)))) ** 2 * L_meas.shape[0]
    qtol = 16.0 * eps * jnp.maximum(1.0, jnp.max(jnp.abs(model.jnt_range)))

    def cost_of(e):
        r = e.length - L_meas
        c = jnp.sum(r * r)
        return jnp.where(jnp.isfinite(c), c, big)

    def gn_test(q, e, cost):
        r = e.length - L_meas
        grad = e.jac.T @ r
        pin = _pinned(model, lim, q, grad, qtol)
        free = (~pin).astype(dtype)
        J = e.jac * free[None, :]
        H = J.T @ J
        g = free * grad
        scale = jnp.trace(H) / nv + tiny
        gn = jnp.linalg.solve(H + (eps * scale) * eye + jnp.diag(1.0 - free), g)
        rounding = 100.0 * eps * jnp.sum(jnp.abs(r) * jnp.abs(L_meas))
        noise = (cost <= floor) | (0.5 * jnp.dot(g, gn) <= rounding)
        stationary = (jnp.linalg.norm(gn) <= xtol) | noise
        return stationary, H, g, scale, free, pin, gn, noise

    def body(c):
        q, e, cost, mu, done, it = c
        stationary, H, g, scale, free, *_ = gn_test(q, e, cost)
        stationary = stationary | (mu >= POSE_DAMPING_MAX)
        delta = -jnp.linalg.solve(H + (mu * scale) * eye + jnp.diag(1.0 - free), g)
        dn = jnp.linalg.norm(delta)
        delta = delta * jnp.minimum(1.0, MAX_STEP / jnp.maximum(dn, tiny))
        qc = _clip(model, lim, integrate_pos(model, q, delta))
        ec = _evaluate(model, qc, s_held)
        costc = cost_of(ec)
        accept = (costc <= cost) & ~done
        q = jnp.where(accept, qc, q)
        e = jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), ec, e)
        cost = jnp.where(accept, costc, cost)
        mu = jnp.where(done, mu, jnp.where(accept, mu * 0.1, mu * 10.0))
        mu = jnp.clip(mu, POSE_DAMPING_MIN, POSE_DAMPING_MAX)
        it = it + (~done).astype(jnp.int32)
        return q, e, cost, mu, done | stationary, it

    init = (
        q0,
        e0,
        cost_of(e0),
        jnp.asarray(POSE_DAMPING_INIT, dtype),
        jnp.asarray(False),
        jnp.asarray(0, jnp.int32),
    )
    q, e, cost, mu, done, it = jax.lax.while_loop(
        lambda c: (~c[4]) & (c[5] < iterations), body, init
    )
    stationary, _, _, _, _, pin, gn, noise = gn_test(q, e, cost)
    # Where the iteration can finish, the last (undamped) Gauss-Newton step is applied without
    # a new evaluation, as the link robot's solver does: |gn| <= xtol (it leaves an error of
    # order |gn|^2), or at the noise level with |gn| <= sqrt(xtol). Without it the estimate
    # kept the remainder of the last damped step (up to xtol): central differences of the
    # solver at h = 1e-5 were then off by ~xtol / h ~ 1e-5. Pinned dofs do not move (gn = 0
    # there); the lengths are re-evaluated by the caller.
    gn_norm = jnp.linalg.norm(gn)
    finish = (cost < big) & ((gn_norm <= xtol) | (noise & (gn_norm <= jnp.sqrt(xtol))))
    q = jnp.where(finish, _clip(model, lim, integrate_pos(model, q, -gn)), q)
    return q, e, it, done | stationary, pin


def _settle(model, L_meas, q_guess, q_ref, s_ref, max_step_rad, iterations, xtol):
    """The solve with the state carried as `tendon_rollout` carries it (transitions mode).

    A fixed point over the discrete state: solve with the state `s` held, take the rollout
    step `s_ref` (at `q_ref`) -> q*, and repeat from q* with that step's state until it no
    longer changes (side and turns), at most `STATE_PASSES` passes. At the fixed point the
    lengths at q* are those `tendon_rollout` gives along `q_ref -> q*`; a state that does not
    settle (a wrap exactly at its entry or release) leaves `stationary` False.
    """

    def pass_(c):
        q, s, _, it, _, k, _ = c
        q, e, it_k, stat, pin = _lm_solve(model, L_meas, q, s, iterations, xtol)
        s_new = _step_state(model, q_ref, q, s_ref, max_step_rad)
        settled = jnp.all(s_new.side == s.side) & jnp.all(s_new.turns == s.turns)
        # The held solve's state, with the step's angle and certificate (ok).
        e = e._replace(state=s_new, valid=e.valid & _tendon_ok(model, s_new.ok))
        return q, s_new, e, it + it_k, stat & settled, k + 1, pin

    s0 = jax.tree_util.tree_map(jnp.asarray, s_ref)
    # Placeholder of the right shapes (the first pass always runs and replaces it).
    shapes = jax.eval_shape(lambda q: _evaluate(model, q, s0), q_guess)
    e0 = jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
    nv = model.nv
    init = (
        q_guess,
        s0,
        e0,
        jnp.asarray(0, jnp.int32),
        jnp.asarray(False),
        jnp.asarray(0, jnp.int32),
        jnp.zeros((nv,), bool),
    )
    # The first pass always runs; then until the state has settled.
    q, s, e, it, stat, k, pin = jax.lax.while_loop(
        lambda c: (c[5] == 0) | ((~c[4]) & (c[5] < STATE_PASSES)), pass_, init
    )
    return q, e, it, stat, pin


def _implicit_q(model: Model, L_meas, q_star, state: WrapSegmentState, pinned):
    """q_star with the gradient of the least-squares solution (implicit function theorem):
    the root `delta = 0` of `free * grad_delta 1/2 |L(q* (+) delta) - L|^2 + pinned * delta`,
    the wrap state and the active bounds held."""
    q_star = jax.lax.stop_gradient(q_star)
    state = jax.lax.stop_gradient(state)
    free = (~jax.lax.stop_gradient(pinned)).astype(q_star.dtype)

    def cost(delta):
        length = tendon_lengths(model, integrate_pos(model, q_star, free * delta), state).length
        r = length - L_meas
        return 0.5 * jnp.sum(r * r)

    def f(delta):
        return free * jax.grad(cost)(delta) + (1.0 - free) * delta

    def solve(_f, x0):
        return jnp.zeros_like(x0)

    def tangent_solve(g, y):
        A = jax.jacfwd(g)(y)
        reg = jnp.finfo(y.dtype).eps * (jnp.trace(A) + 1.0)
        return jnp.linalg.solve(A + reg * jnp.eye(y.shape[0], dtype=y.dtype), y)

    delta = jax.lax.custom_root(f, jnp.zeros(model.nv, q_star.dtype), solve, tangent_solve)
    return integrate_pos(model, q_star, delta)


def _covariance(J, length_std):
    """(cov (nv, nv), condition, observable (nv,)) of the Jacobian J (ntendon, nv)."""
    dtype = J.dtype
    nt, nv = J.shape
    col = jnp.sqrt(jnp.sum(J * J, axis=0))
    observable = col > math.sqrt(float(jnp.finfo(dtype).eps)) * jnp.maximum(jnp.max(col), 1e-300)
    obs = observable.astype(dtype)
    Jo = J * obs[None, :]
    H = Jo.T @ Jo + jnp.diag(1.0 - obs)
    cov = jnp.linalg.inv(H)
    inf = jnp.asarray(jnp.inf, dtype)
    both = observable[:, None] & observable[None, :]
    cov = jnp.where(both, cov, jnp.where(jnp.eye(nv, dtype=bool), inf, 0.0))
    if length_std is not None:
        cov = cov * jnp.asarray(length_std, dtype) ** 2
    s = jnp.linalg.svd(J, compute_uv=False)
    if nt < nv:
        cond = inf
    else:
        cond = jnp.where(s[-1] > 0, s[0] / jnp.where(s[-1] > 0, s[-1], 1.0), inf)
    return cov, jnp.asarray(cond, dtype), observable


def _estimate(
    model,
    L_meas,
    q_guess,
    q_ref,
    s_ref,
    *,
    transitions,
    max_step_rad,
    iterations,
    residual_tol,
    length_std,
    xtol,
):
    """The traced core of `tendon_pose_from_lengths` (inputs already checked and cast)."""
    model_ng = jax.lax.stop_gradient(model)
    L_ng = jax.lax.stop_gradient(L_meas)
    q_guess = jax.lax.stop_gradient(q_guess)
    if transitions:
        q, e, it, stationary, pin = _settle(
            model_ng, L_ng, q_guess, jax.lax.stop_gradient(q_ref), s_ref, max_step_rad,
            iterations, xtol,
        )  # fmt: skip
    else:
        q, e, it, stationary, pin = _lm_solve(model_ng, L_ng, q_guess, s_ref, iterations, xtol)
    q_d = _implicit_q(model, L_meas, q, e.state, pin)
    length = tendon_lengths(model, q_d, jax.lax.stop_gradient(e.state)).length
    errors = length - L_meas
    residual = jnp.sqrt(jnp.mean(errors * errors))
    cov, cond, observable = _covariance(e.jac, length_std)
    valid = e.valid
    converged = stationary & (jax.lax.stop_gradient(residual) <= residual_tol) & jnp.all(valid)
    st = e.state
    return TendonPoseEstimate(
        q_d,
        residual,
        errors,
        it,
        converged,
        cond,
        observable,
        pin,
        cov,
        st.side,
        st.turns,
        st.angle,
        st.ok,
        valid,
    ), stationary


# --------------------------------------------------------------------------------------------
# Input checks (before tracing): the shared ones of `wrapjax._src.pose_inputs`


def _error(message: str, key: str, index: int | None) -> TendonPoseInputError:
    return TendonPoseInputError(message, key=key, tendon=index)


def _check_model(model) -> None:
    check_type(model, Model, "model", error=_error)
    if model.ntendon == 0:
        raise TendonPoseInputError("model: the model has no tendons", key="model")


def _check_lengths(model: Model, lengths: Any, name: str, ndim: int) -> None:
    check_lengths(
        lengths,
        name,
        ndim,
        count=model.ntendon,
        symbol="ntendon",
        noun="",
        label=model.tendon_label,
        error=_error,
        positive=[k != "fixed" for k in model.tendon_type],
    )


def _check_q(model: Model, q: Any, name: str) -> None:
    shape = np.shape(q)
    if shape != (model.nq,):
        raise TendonPoseInputError(f"{name}: expected shape ({model.nq},), got {shape}", key=name)
    if isinstance(q, jax.core.Tracer):
        return
    arr = np.asarray(q, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        i = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise TendonPoseInputError(f"{name}: non-finite value at qpos index {i}", key=name)
    for j, t in enumerate(model.jnt_type):
        if t in ("ball", "free"):
            a = model.jnt_qposadr[j] + (3 if t == "free" else 0)
            nrm = float(np.linalg.norm(arr[a : a + 4]))
            if abs(nrm - 1.0) > 1e-6:
                raise TendonPoseInputError(
                    f"{name}: the quaternion of joint {model.jnt_names[j]!r} (qpos {a}..{a + 3}) "
                    f"has norm {nrm:.9g}, expected 1",
                    key=name,
                )


def _check_state(model: Model, state, name: str) -> None:
    check_state(
        state,
        (TendonState, WrapSegmentState),
        "wrapjax.TendonState",
        TendonState._fields,
        model.nwrap,
        name,
        error=_error,
        per=" (one entry per wrap)",
    )


def _options(iterations, residual_tol, length_std) -> SolverOptions:
    return solver_options(iterations, residual_tol, length_std, error=_error)


def _prepare(lengths, q, state, model: Model, options: SolverOptions) -> Prepared:
    return prepare(lengths, q, state, model.body_pos.dtype, options, WrapSegmentState)


# --------------------------------------------------------------------------------------------
# Public API


def tendon_pose_from_lengths(
    model: Model,
    lengths: Any,
    state: TendonState,
    q_guess: Any,
    *,
    transitions: bool = True,
    iterations: int = DEFAULT_ITERATIONS,
    residual_tol: Any = None,
    length_std: Any = None,
    max_step_rad: float = DEFAULT_MAX_STEP_RAD,
) -> TendonPoseEstimate:
    """The configuration q whose tendon lengths match `lengths`, from a wrap state and a guess.

    Projected Levenberg-Marquardt in the tangent space (module docstring), at most `iterations`
    steps (fixed shapes: works under `jit` and `vmap`).

    * `transitions=True` (default): `state` is the wrap state at `q_guess` (e.g. the previous
      sample's); the state at each iterate is the `tendon_rollout` step from there, so wraps
      that start, end or change branch between guess and solution are followed, and a step too
      coarse to certify is flagged (`ok` False, `converged` False).
    * `transitions=False`: `state` is held (each wrap keeps its side, on the branch of its angle
      nearest `state.angle`): the state describes the solution itself.

    Args:
        model: the model (`wrapjax.load_mjcf`).
        lengths: (ntendon,) measured tendon lengths, length unit, > 0 (a fixed tendon's:
            any finite value, its unit that of its joints' qpos times its coefficients).
        state: a `TendonState` (nwrap,) (see above).
        q_guess: (nq,) starting qpos (clipped into the joint ranges).
        transitions: see above (static).
        iterations: iteration budget (static, >= 1).
        residual_tol: largest RMS length error counted as converged (default
            `sqrt(eps) max(1, max L)`, plus `3 length_std` when `length_std` is given).
        length_std: standard deviation of the length noise, for the covariance.
        max_step_rad: see `tendon_rollout`.

    Returns:
        A `TendonPoseEstimate`. Unreachable or inconsistent lengths give `converged = False`
        with finite values. `q` is differentiable w.r.t. `lengths` and the model's arrays.

    Raises:
        TendonPoseInputError: (a ValueError) on wrong shapes, non-finite or non-positive
            lengths, a bad guess or state, or bad options, before tracing; names the argument.
    """
    (lengths, state, q_guess), options = _checked(
        model, (lengths, "lengths", 1), (state, "state"), (q_guess, "q_guess"),
        iterations, residual_tol, length_std,
    )  # fmt: skip
    return _pose(
        model,
        lengths,
        state,
        q_guess,
        options.residual_tol,
        options.length_std,
        max_step_rad,
        transitions=transitions,
        iterations=options.iterations,
    )


def _checked(model, lengths, state, q, iterations, residual_tol, length_std):
    """The solvers' inputs checked (each given with its argument name; lengths with their
    number of axes) and as arrays of the model's dtype, and the `SolverOptions`."""
    (L, l_name, ndim), (s, s_name), (q, q_name) = lengths, state, q
    _check_model(model)
    _check_lengths(model, L, l_name, ndim)
    _check_state(model, s, s_name)
    _check_q(model, q, q_name)
    dt = model.body_pos.dtype
    arrays = jnp.asarray(L, dt), TendonState(*(jnp.asarray(f) for f in s)), jnp.asarray(q, dt)
    return arrays, _options(iterations, residual_tol, length_std)


# Module-level jits of the solvers (after the checks): compiled once per model structure,
# shapes, dtypes and static options, reused by later direct calls; inlined under an outer jit.
@functools.partial(jax.jit, static_argnames=("transitions", "iterations"))
def _pose(
    model, lengths, state, q_guess, residual_tol, length_std, max_step_rad, *, transitions,
    iterations,
):  # fmt: skip
    options = SolverOptions(iterations, residual_tol, length_std)
    L, q0, ref, (xtol, rtol) = _prepare(lengths, q_guess, state, model, options)
    q_start = _clip(jax.lax.stop_gradient(model), _limits(model), q0)
    est, _ = _estimate(
        model,
        L,
        q_start,
        q0,
        ref,
        transitions=transitions,
        max_step_rad=max_step_rad,
        iterations=iterations,
        residual_tol=rtol,
        length_std=length_std,
        xtol=xtol,
    )
    return est


def tendon_track(
    model: Model,
    L: Any,
    state0: TendonState,
    q0: Any,
    *,
    iterations: int = DEFAULT_ITERATIONS,
    residual_tol: Any = None,
    length_std: Any = None,
    max_step_rad: float = DEFAULT_MAX_STEP_RAD,
) -> tuple[TendonState, TendonTrackOutput]:
    """Configurations along a sequence of tendon-length samples, carrying the wrap state.

    A `lax.scan` over samples: sample `t` is solved by `tendon_pose_from_lengths(...,
    transitions=True)` from the previous estimate (sample 0: from `q0`, where `state0` holds,
    e.g. `tendon_state(model, q0)`), so the wrap state is carried with exactly
    `tendon_rollout`'s rules: along the estimates, `out.side`, `out.turns` are those of
    `tendon_rollout(model, out.q, state0)`. Works under `jit` and `vmap`; the estimates are
    differentiable (per sample, implicit function theorem; the carried state and the warm
    start carry no gradient).

    Args:
        model: the model.
        L: (T, ntendon) measured lengths, one sample a row, length unit.
        state0: the `TendonState` at `q0`.
        q0: (nq,) qpos at (or just before) the first sample.
        iterations, residual_tol, length_std, max_step_rad: see `tendon_pose_from_lengths`.

    Returns:
        `(state_T, out)`: the state after the last sample and the `TendonTrackOutput`.

    Raises:
        TendonPoseInputError: on bad input (named), before tracing.
    """
    (L, state0, q0), options = _checked(
        model, (L, "L", 2), (state0, "state0"), (q0, "q0"), iterations, residual_tol, length_std
    )
    return _track(
        model,
        L,
        state0,
        q0,
        options.residual_tol,
        options.length_std,
        max_step_rad,
        iterations=options.iterations,
    )


@functools.partial(jax.jit, static_argnames=("iterations",))
def _track(model, L, state0, q0, residual_tol, length_std, max_step_rad, *, iterations):
    options = SolverOptions(iterations, residual_tol, length_std)
    L, q0, s0, (xtol, rtol_all) = _prepare(L, q0, state0, model, options)
    model_ng = jax.lax.stop_gradient(model)
    lim = _limits(model)

    def body(carry, xs):
        s, q_prev = carry
        L_t, rtol_t = xs
        est, _ = _estimate(
            model,
            L_t,
            _clip(model_ng, lim, q_prev),
            q_prev,
            s,
            transitions=True,
            max_step_rad=max_step_rad,
            iterations=iterations,
            residual_tol=rtol_t,
            length_std=length_std,
            xtol=xtol,
        )
        new_s = WrapSegmentState(est.side, est.turns, jax.lax.stop_gradient(est.angle), est.ok)
        ambiguous = s.ok & ~est.ok
        out = (est.q, est.residual, est.converged, est.iterations, est.condition, est.at_limit)
        out += (est.observable,)
        out += (est.side, est.turns, est.angle, est.ok, est.valid, ambiguous)
        return (new_s, jax.lax.stop_gradient(est.q)), out

    (state_T, _), ys = jax.lax.scan(body, (s0, q0), (L, rtol_all))
    return TendonState(*state_T), TendonTrackOutput(*ys)


# --------------------------------------------------------------------------------------------
# Start-up identification


class TendonStateCandidate(NamedTuple):
    """One wrap state and configuration that (more or less) reproduces the lengths.

    Attributes:
        state: the `TendonState` (nwrap,) at `q` (side, turns, angle; ok True), ready to start
            `tendon_track` from `q`.
        q: (nq,) qpos.
        residual: RMS length error, length unit.
        fits: the residual is within the tolerance (the lengths cannot reject this one).
        condition: condition number of `ten_J` at `q`.
    """

    state: TendonState
    q: np.ndarray
    residual: float
    fits: bool
    condition: float


class TendonStateIdentification(NamedTuple):
    """Result of `identify_tendon_state`.

    Attributes:
        candidates: tuple of `TendonStateCandidate`, best (smallest residual) first; distinct
            (side, turns, q) only.
        indistinguishable: how many leading candidates fit the lengths: 1 = identified from
            the lengths alone, more = the lengths cannot tell them apart (a known motion can:
            track each over the next samples), 0 = none fits.
        statement: a plain-language summary.
        combinations: how many wrap-state combinations were solved.
    """

    candidates: tuple
    indistinguishable: int
    statement: str
    combinations: int


def _wrap_options(model: Model, max_turns: int, wraps) -> list[list[tuple[int, int]]]:
    """Per wrap: the (side, turns) values enumerated ([] = MuJoCo's memoryless choice); an
    inside wrap (`Model.wrap_inside`) is either straight (0, 0) or touching (+1, 0)."""
    out = []
    for k, w in enumerate(model.wrap_segments):
        if k not in wraps:
            out.append([])
            continue
        if model.wrap_inside[k]:  # inside wrapping: straight or touching (side +1), no turns
            out.append([(0, 0), (1, 0)])
            continue
        turns = range(max_turns + 1) if model.wrap_type[w.surface] == "cylinder" else range(1)
        out.append([(0, 0)] + [(s, t) for s in (1, -1) for t in turns])
    return out


def _default_starts(model: Model, per_dof: int) -> np.ndarray:
    """(K, nq) starts: a grid of `per_dof` values over each limited hinge/slide's range (its
    interior), qpos0 elsewhere."""
    q0 = np.asarray(model.qpos0, np.float64)
    axes = []
    for j in range(model.njnt):
        if model.jnt_type[j] in ("hinge", "slide") and model.jnt_limited[j]:
            lo, hi = np.asarray(model.jnt_range[j], np.float64)
            vals = lo + (hi - lo) * (np.arange(per_dof) + 0.5) / per_dof
            axes.append((model.jnt_qposadr[j], vals))
    if not axes:
        return q0[None]
    out = []
    for combo in itertools.product(*[v for _, v in axes]):
        q = q0.copy()
        for (adr, _), v in zip(axes, combo, strict=True):
            q[adr] = v
        out.append(q)
    return np.stack(out)


@functools.partial(jax.jit, static_argnames=("iterations", "xtol"))
def _identify_batch(model, L, sides, turns, enum, starts, rtol, length_std, *, iterations, xtol):
    """Every combination (B,) from every start (K,): estimates of (B, K, ...), stationary,
    and whether the state is a fixed point of a zero-length rollout step (admissible)."""
    dtype = L.dtype

    def one(side, turn, q_s):
        mem = tendon_state(model, q_s)
        sd = jnp.where(enum, side, mem.side)
        tn = jnp.where(enum, turn, mem.turns)
        # Angle in the middle of the branch window [2 pi turns, 2 pi (turns + 1)).
        ang = jnp.where(enum, 2 * math.pi * tn + math.pi, mem.angle).astype(dtype)
        ang = jnp.where(sd == 0, 0.0, ang)
        s = WrapSegmentState(sd, tn, ang, jnp.ones(sd.shape, bool))
        est, stat = _estimate(
            model,
            L,
            q_s,
            q_s,
            s,
            transitions=False,
            max_step_rad=DEFAULT_MAX_STEP_RAD,
            iterations=iterations,
            residual_tol=rtol,
            length_std=length_std,
            xtol=xtol,
        )
        # Admissible: a zero step of the carried rule keeps the state (a straight segment that
        # cuts its surface would enter a wrap, a wrap past its tangent points would release).
        st_est = TendonState(est.side, est.turns, est.angle, jnp.ones(sd.shape, bool))
        _, out = tendon_rollout(model, jnp.stack([est.q, est.q]), st_est, max_step_rad=4 * math.pi)
        same = jnp.all(out.side[1] == est.side) & jnp.all(out.turns[1] == est.turns)
        return est, stat, same

    return jax.vmap(jax.vmap(one, in_axes=(None, None, 0)), in_axes=(0, 0, None))(
        sides, turns, starts
    )


def identify_tendon_state(
    model: Model,
    lengths: Any,
    *,
    max_turns: int = 0,
    wraps: Any = None,
    starts: Any = None,
    starts_per_dof: int = 3,
    iterations: int = 40,
    residual_tol: Any = None,
    length_std: Any = None,
    max_combinations: int = MAX_COMBINATIONS,
    max_candidates: int = 20,
    dedupe: float = 1e-6,
) -> TendonStateIdentification:
    """The wrap state and configuration from lengths alone (the model just switched on).

    Every combination of the enumerated wraps' states (side in {0, +1, -1}; cylinders also
    `turns` in 0..`max_turns`; the other wraps take MuJoCo's memoryless choice at each start)
    is solved by `tendon_pose_from_lengths(..., transitions=False)` from every start.
    Candidates whose paths are valid and admissible (a zero step of `tendon_rollout`'s rule
    keeps the state: no straight segment through its surface, no wrap past its tangent points)
    are kept, identical ones (same side, turns, and q within `dedupe`) merged, and the rest
    ranked by residual. Those that fit within the tolerance cannot be told apart by the lengths
    (`indistinguishable`).

    Args:
        model: the model.
        lengths: (ntendon,) measured lengths.
        max_turns: largest revolution count enumerated per cylinder wrap.
        wraps: indices (0-based, model wrap order) of the wraps to enumerate (default all).
        starts: optional (K, nq) starting qpos; default a grid of `starts_per_dof` values over
            each limited hinge/slide joint's range, qpos0 elsewhere.
        iterations: iteration budget per solve.
        residual_tol, length_std: see `tendon_pose_from_lengths`.
        max_combinations: the largest number of combinations accepted (each solved from every
            start); above it a `TendonPoseInputError` names the count and how to reduce it.
        max_candidates: how many ranked candidates to return at most.
        dedupe: tangent-space distance below which two candidates of the same state are one.

    Returns:
        A `TendonStateIdentification`. Runs eagerly (a jitted, vmapped batch of solves).
    """
    _check_model(model)
    _check_lengths(model, lengths, "lengths", 1)
    options = _options(iterations, residual_tol, length_std)
    if not isinstance(max_turns, int) or max_turns < 0:
        raise TendonPoseInputError(
            f"max_turns: expected an integer >= 0, got {max_turns!r}", key="max_turns"
        )
    nw = model.nwrap
    if wraps is None:
        wraps = list(range(nw))
    wraps = [int(k) for k in wraps]
    for k in wraps:
        if not 0 <= k < nw:
            raise TendonPoseInputError(
                f"wraps: index {k} outside [0, {nw}) (the model has {nw} wraps)", key="wraps"
            )
    opts = _wrap_options(model, max_turns, set(wraps))
    count = math.prod(len(o) for o in opts if o)
    if count > max_combinations:
        raise TendonPoseInputError(
            f"identify_tendon_state: {count} wrap-state combinations ({len(wraps)} wraps "
            f"enumerated, max_turns = {max_turns}) exceed max_combinations = {max_combinations}; "
            "enumerate fewer wraps (wraps=[...], the others take MuJoCo's choice) or raise "
            "max_combinations",
            key="max_combinations",
        )
    if starts is None:
        starts = _default_starts(model, int(starts_per_dof))
    starts = np.asarray(starts, np.float64)
    if starts.ndim != 2 or starts.shape[1] != model.nq:
        raise TendonPoseInputError(
            f"starts: expected shape (K, {model.nq}), got {starts.shape}", key="starts"
        )
    for k in range(len(starts)):
        _check_q(model, starts[k], f"starts[{k}]")
    sides = np.zeros((count, nw), np.int32)
    turns = np.zeros((count, nw), np.int32)
    enum_idx = [k for k in range(nw) if opts[k]]
    for b, combo in enumerate(itertools.product(*[opts[k] for k in enum_idx])):
        for k, (s, t) in zip(enum_idx, combo, strict=True):
            sides[b, k], turns[b, k] = s, t
    enum = np.zeros(nw, bool)
    enum[enum_idx] = True
    dtype = model.body_pos.dtype
    L = jnp.asarray(lengths, dtype)
    xtol, rtol = options.tolerances(dtype, L)
    est, stationary, same = _identify_batch(
        jax.lax.stop_gradient(model),
        L,
        jnp.asarray(sides),
        jnp.asarray(turns),
        jnp.asarray(enum),
        jnp.asarray(starts, dtype),
        jnp.asarray(rtol, dtype),
        length_std,
        iterations=iterations,
        xtol=xtol,
    )
    B, K = count, len(starts)
    flat = jax.tree_util.tree_map(lambda x: np.asarray(x).reshape((B * K,) + x.shape[2:]), est)
    stationary = np.asarray(stationary).reshape(B * K)
    same = np.asarray(same).reshape(B * K)
    ok = np.all(flat.valid, axis=1) & np.isfinite(flat.residual) & stationary & same
    rtol_f = float(rtol)

    def same(i: int, j: int) -> bool:
        return (
            np.array_equal(flat.side[i], flat.side[j])
            and np.array_equal(flat.turns[i], flat.turns[j])
            and np.max(np.abs(flat.q[i] - flat.q[j])) < dedupe
        )

    kept: list[TendonStateCandidate] = []
    for idx in rank_distinct(ok, flat.residual, same, max_candidates):
        res = float(flat.residual[idx])
        st = TendonState(
            flat.side[idx].astype(np.int32),
            flat.turns[idx].astype(np.int32),
            flat.angle[idx].astype(np.float64),
            np.ones(nw, bool),
        )
        kept.append(
            TendonStateCandidate(
                st,
                flat.q[idx].astype(np.float64),
                res,
                bool(res <= rtol_f),
                float(flat.condition[idx]),
            )
        )
    nfit = sum(c.fits for c in kept)
    statement = identification_statement(
        nfit,
        kept[0].residual if kept else None,
        rtol_f,
        unknown="configuration",
        what="enumerated wrap state",
        none_valid="no enumerated wrap state gives a valid path",
        advice="track each over the next samples (a known motion) to separate them",
    )
    return TendonStateIdentification(tuple(kept), nfit, statement, count)
