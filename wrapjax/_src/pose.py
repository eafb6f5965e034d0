"""Pose from measured cable lengths: forward kinematics with the wrap state (link robot).

Given the measured lengths `L (m,)` of a `Robot`'s cables and a wrap state, find the link
rotation `R` whose cable lengths match, by a damped Gauss-Newton (Levenberg-Marquardt)
iteration on SO(3) with the closed-form length Jacobian `J_i = -(B_i x u_i)` (model.md
section 4): `d L = J delta` for the world-frame perturbation `R <- expm(hat(delta)) R`.

Three layers:

* `pose_from_lengths`: one pose (pure, fixed shapes, `jit`/`vmap`-able; at most
  `iterations` steps, a `lax.while_loop` that stops once converged, finished members of a
  batch frozen);
* `track`: a `lax.scan` along a sequence of length samples that warm-starts every sample from
  the previous estimate and carries the wrap state with the rollout's rules (the same
  `wrap_transition`, the same step certificate), so its `(lam, n)` sequence is that of
  `rollout` along the estimated poses;
* `identify_state`: the start-up problem, when neither the pose nor the wrap state is known:
  every branch `lam in {-1, 0, +1}^m`, `n <= n_max` is solved from several starting poses and
  the candidates are ranked by residual; `separating_motion` finds a small known motion whose
  predicted length changes tell the indistinguishable candidates apart, `resolve_state` picks
  the candidate that matches the lengths measured after it.

Gradients of the estimate with respect to the lengths and the robot's parameters follow from
the implicit function theorem at the solution (a `jax.custom_jvp` on the stationarity
condition of the least-squares cost, with the branch held), not by differentiating through
the iterations; the forward pass carries no derivative machinery.

`track`'s cost per sample (what makes it a fraction of a rollout's): a warm start from the
constant-angular-velocity prediction `(R[t-1] R[t-2]^T) R[t-1]`, pure Gauss-Newton steps
(damping only after a rejected step; a fixed damping would slow the weakly observable spin
about the link axis, and in float32 the rounding-level stopping test then ended the
iteration before that direction converged: errors ~10x the round-off bound), no evaluated
step when the start is already within `xtol` (the last, tiny Gauss-Newton step is applied
without a new evaluation), the step certificate from the geometries the solver already has,
and the condition number from the characteristic polynomial of `J^T J` (no
eigendecomposition). A uniform turn needs one evaluation of the kinematics per sample, a
non-uniform one usually two.
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.kernels.link_geometry import CableGeometry
from wrapjax._src.kernels.link_wrap import wrap_transition
from wrapjax._src.numerics import (
    POSE_DAMPING_INIT,
    POSE_DAMPING_MAX,
    POSE_DAMPING_MIN,
    POSE_MAX_STEP_RAD,
)
from wrapjax._src.pose_inputs import (
    SolverOptions,
    check_lengths,
    check_state,
    check_type,
    identification_statement,
    prepare,
    rank_distinct,
    solver_options,
)
from wrapjax._src.robot import _FIELDS as _ROBOT_FIELDS
from wrapjax._src.robot import Robot
from wrapjax._src.robot import _unflatten as _unflatten_robot
from wrapjax._src.rollout import DEFAULT_MAX_STEP_RAD, _kinematics_all, step_bound
from wrapjax._src.rotations import validate_rotations
from wrapjax._src.state import WrapState, cable_geometries

__all__ = [
    "PoseEstimate",
    "TrackOutput",
    "StateCandidate",
    "StateIdentification",
    "SeparatingMotion",
    "PoseInputError",
    "pose_from_lengths",
    "track",
    "identify_state",
    "separating_motion",
    "resolve_state",
    "expm_so3",
    "log_so3",
]

DEFAULT_ITERATIONS = 30


class PoseInputError(ValueError):
    """Bad input to the pose estimator; names the argument (`.key`) and, where one is at
    fault, the cable (`.cable`, 0-based; messages say `cable {cable + 1}`) or sample."""

    def __init__(self, message: str, *, key: str | None = None, cable: int | None = None):
        super().__init__(message)
        self.key = key
        self.cable = cable


class PoseEstimate(NamedTuple):
    """The rotation that reproduces measured cable lengths, with its quality.

    Attributes:
        R: (3, 3) link-to-world rotation (differentiable w.r.t. lengths and robot).
        residual: () RMS of the length errors `model - measured`, length unit.
        errors: (m,) length errors `model - measured` at `R`, length unit.
        iterations: () int32 evaluated steps taken (0: the guess was already within xtol
            of the solution), at most the budget.
        converged: () bool: the iteration reached a stationary point, the residual is within
            `residual_tol` and every cable's path is valid there.
        condition: () ratio of the largest to the smallest singular value of the (m, 3)
            length Jacobian at `R` (large: a direction of rotation barely changes any length,
            e.g. the spin about the link axis while every cable is straight); inf if singular.
        covariance: (3, 3) covariance of the rotation error `e` (rad^2), `R = expm(hat(e))
            R_true`, world frame, for independent length noise of standard deviation
            `length_std` (per unit variance when `length_std` is None): `s^2 (J^T J)^-1`.
        lam: (m,) int32 wrap directions at `R`.
        n: (m,) int32 revolution counts at `R`.
        w: (m,) wrap angles at `R`, rad.
        valid: (m,) bool: each cable's path is inside the model at `R` (base point outside
            the cylinder, a wrapped cable's wrap angle >= 0, a free cable clear of the link,
            and, with `transitions=True`, the branch choice certified as in `rollout`).
    """

    R: jax.Array
    residual: jax.Array
    errors: jax.Array
    iterations: jax.Array
    converged: jax.Array
    condition: jax.Array
    covariance: jax.Array
    lam: jax.Array
    n: jax.Array
    w: jax.Array
    valid: jax.Array


class TrackOutput(NamedTuple):
    """Per-sample pose estimates along a sequence of length samples (T samples, m cables).

    Attributes:
        R: (T, 3, 3) estimated link-to-world rotations.
        residual: (T,) RMS length error, length unit.
        converged: (T,) bool (see `PoseEstimate.converged`).
        iterations: (T,) int32.
        condition: (T,) condition number of the length Jacobian.
        lam: (T, m) int32 wrap directions (carried as in `rollout`).
        n: (T, m) int32 revolution counts.
        wrap_angle: (T, m) wrap angles, rad.
        valid: (T, m) bool: the state is trustworthy (as `rollout`'s `valid`: once a branch
            choice could not be certified it stays False for that cable).
        ambiguous: (T, m) bool: the step into this sample could not be certified (the first
            sample where `valid` falls).
    """

    R: jax.Array
    residual: jax.Array
    converged: jax.Array
    iterations: jax.Array
    condition: jax.Array
    lam: jax.Array
    n: jax.Array
    wrap_angle: jax.Array
    valid: jax.Array
    ambiguous: jax.Array


# --------------------------------------------------------------------------------------------
# SO(3) helpers


def _hat(v: jax.Array) -> jax.Array:
    z = jnp.zeros_like(v[..., 0])
    return jnp.stack(
        [
            jnp.stack([z, -v[..., 2], v[..., 1]], -1),
            jnp.stack([v[..., 2], z, -v[..., 0]], -1),
            jnp.stack([-v[..., 1], v[..., 0], z], -1),
        ],
        -2,
    )


def expm_so3(delta: jax.Array) -> jax.Array:
    """Rotation (..., 3, 3) `expm(hat(delta))` of rotation vectors (..., 3), rad (Rodrigues).

    Finite with finite gradients at `delta = 0` (series below 1e-4 rad).
    """
    th2 = jnp.sum(delta * delta, axis=-1)
    small = th2 < 1e-8
    th2_s = jnp.where(small, 1.0, th2)
    th = jnp.sqrt(th2_s)
    A = jnp.where(small, 1.0 - th2 / 6.0, jnp.sin(th) / th)
    Bc = jnp.where(small, 0.5 - th2 / 24.0, (1.0 - jnp.cos(th)) / th2_s)
    K = _hat(delta)
    eye = jnp.eye(3, dtype=delta.dtype)
    return eye + A[..., None, None] * K + Bc[..., None, None] * (K @ K)


def log_so3(R: jax.Array) -> jax.Array:
    """Rotation vector (..., 3), rad, of rotations (..., 3, 3): `expm_so3(log_so3(R)) = R`.

    Accurate for angles below pi - 1e-3 (the use here: small errors between estimates).
    """
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    c = jnp.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    th = jnp.arccos(c)
    v = jnp.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        -1,
    )
    s = jnp.sin(th)
    small = th < 1e-6
    f = jnp.where(small, 0.5 + th * th / 12.0, th / (2.0 * jnp.where(small, 1.0, s)))
    return f[..., None] * v


def _solve3(A: jax.Array, b: jax.Array) -> jax.Array:
    """x with A x = b for one symmetric 3 x 3 A (adjugate; elementwise, fuses under vmap)."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    c12 = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    det = jnp.where(det != 0, det, jnp.finfo(A.dtype).tiny)
    x0 = c00 * b[0] + c01 * b[1] + c02 * b[2]
    x1 = c01 * b[0] + c11 * b[1] + c12 * b[2]
    x2 = c02 * b[0] + c12 * b[1] + c22 * b[2]
    return jnp.stack([x0, x1, x2]) / det


def _orthonormalize(R: jax.Array) -> jax.Array:
    """One Newton step of the polar projection (removes accumulated rounding)."""
    return 1.5 * R - 0.5 * R @ jnp.swapaxes(R, -1, -2) @ R


# --------------------------------------------------------------------------------------------
# The length model at one pose for a state rule


class _Eval(NamedTuple):
    length: jax.Array  # (m,)
    jac: jax.Array  # (m, 3)
    lam: jax.Array
    w: jax.Array
    geom: CableGeometry  # (m,) fields
    valid: jax.Array  # (m,)
    ambiguous: jax.Array  # (m,) transition flagged (transitions mode)


def _evaluate(robot: Robot, R, ref: WrapState, phi_ref, transitions: bool, max_step_rad) -> _Eval:
    """Lengths and Jacobian at R (3, 3), the state at R given by the rule.

    transitions=False: each cable's `lam` held, branch nearest `ref.w`.
    transitions=True: the state at R is `wrap_transition` from `ref` (the state at a pose
    where phi was `phi_ref`), exactly as a rollout step from that pose to R.
    """
    Rb = R[None]
    g = cable_geometries(robot, Rb)
    g1 = jax.tree_util.tree_map(lambda x: x[0], g)
    if transitions:
        tr = wrap_transition(ref.lam, ref.w, g1.phi, g1.beta, max_step_rad, phi_prev=phi_ref)
        lam, w_state, amb = tr.lam, tr.w, tr.ambiguous
    else:
        lam, w_state = ref.lam, ref.w
        amb = jnp.zeros(lam.shape, bool)
    length, w, _, _, _, jac = _kinematics_all(robot, Rb, g, lam[None], w_state[None])
    length, w, jac = length[0], w[0], jac[0]
    straight_ok = (lam != 0) | (jnp.abs(g1.phi) <= g1.beta)
    valid = g1.outside & straight_ok & ((lam == 0) | (w >= 0))
    return _Eval(length, jac, lam, w, g1, valid, amb)


def _lm_solve(
    robot,
    L_meas,
    R0,
    ref,
    phi_ref,
    transitions,
    max_step_rad,
    iterations,
    xtol,
    mu0=POSE_DAMPING_INIT,
):
    """Levenberg-Marquardt on SO(3), at most `iterations` steps; returns (R, _Eval,
    iterations, stationary).

    `mu0` is the initial damping (relative to trace(J^T J) / 3). `mu0 = 0` (used by `track`,
    whose warm start is close): the steps are pure Gauss-Newton (quadratic convergence also
    along a barely observable direction, which a fixed damping would slow down) until one is
    rejected; a rejection switches the damping on at `POSE_DAMPING_INIT`.
    """
    dtype = L_meas.dtype
    e0 = _evaluate(robot, R0, ref, phi_ref, transitions, max_step_rad)
    big = jnp.asarray(jnp.finfo(dtype).max / 4, dtype)

    def cost_of(e):
        r = e.length - L_meas
        c = jnp.sum(r * r)
        return jnp.where(jnp.all(e.geom.outside) & jnp.isfinite(c), c, big)

    eye = jnp.eye(3, dtype=dtype)
    eps = jnp.finfo(dtype).eps
    tiny = jnp.finfo(dtype).tiny
    floor = (8.0 * eps * jnp.maximum(1.0, jnp.max(jnp.abs(L_meas)))) ** 2 * L_meas.shape[0]

    def gauss_newton(e, cost):
        """The normal equations at e, the undamped step gn (H gn = g, to rounding), whether
        e is at the noise level (the cost at the rounding floor, or the decrease the
        Gauss-Newton step predicts, g^T H^-1 g / 2, below the rounding level of the cost:
        noisy lengths, no further step can be verified) and whether the iteration can
        finish at e: |gn| <= xtol (one more Gauss-Newton step leaves an error of order
        xtol^2), or at the noise level with |gn| <= sqrt(xtol) (the step is that of the
        linear model, as good as any verifiable one); the last step is then applied without
        a new evaluation (see below)."""
        r = e.length - L_meas
        H = e.jac.T @ e.jac
        grad = e.jac.T @ r
        scale = jnp.trace(H) / 3.0 + tiny
        gn = _solve3(H + (eps * scale) * eye, grad)
        rounding = 100.0 * eps * jnp.sum(jnp.abs(r) * jnp.abs(L_meas))
        noise = (cost <= floor) | (0.5 * jnp.dot(grad, gn) <= rounding)
        gn_norm = jnp.linalg.norm(gn)
        finish = (cost < big) & ((gn_norm <= xtol) | (noise & (gn_norm <= math.sqrt(xtol))))
        return (H, grad, scale, gn), finish, noise

    def body(c):
        R, e, cost, mu, done, it, ne = c
        (H, grad, scale, _), noise = ne
        # At the noise level (or with the damping at its cap) the step is still taken (an
        # accepted one improves the estimate), then the iteration stops.
        stationary = noise | (mu >= POSE_DAMPING_MAX)
        delta = -_solve3(H + (jnp.maximum(mu, eps) * scale) * eye, grad)
        dn = jnp.linalg.norm(delta)
        delta = delta * jnp.minimum(1.0, POSE_MAX_STEP_RAD / jnp.maximum(dn, 1e-300))
        Rc = _orthonormalize(expm_so3(delta) @ R)
        ec = _evaluate(robot, Rc, ref, phi_ref, transitions, max_step_rad)
        costc = cost_of(ec)
        accept = (costc <= cost) & ~done
        nec, finishc, noisec = gauss_newton(ec, costc)
        nec = (nec, noisec)
        R = jnp.where(accept, Rc, R)
        e, ne = jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), (ec, nec), (e, ne))
        cost = jnp.where(accept, costc, cost)
        rejected = jnp.where(mu == 0, POSE_DAMPING_INIT, mu * 10.0)
        mu = jnp.where(done, mu, jnp.where(accept, mu * 0.1, rejected))
        mu = jnp.where(mu == 0, mu, jnp.clip(mu, POSE_DAMPING_MIN, POSE_DAMPING_MAX))
        it = it + (~done).astype(jnp.int32)
        done = done | stationary | (accept & finishc)
        return R, e, cost, mu, done, it, ne

    cost0 = cost_of(e0)
    ne0, finish0, noise0 = gauss_newton(e0, cost0)
    ne0 = (ne0, noise0)
    # A warm start where the iteration can finish (an exact prediction) takes no evaluated step.
    init = (R0, e0, cost0, jnp.asarray(mu0, dtype), finish0, jnp.asarray(0, jnp.int32), ne0)

    def cond(c):
        return (~c[4]) & (c[5] < iterations)

    # A while loop: stops once converged (under vmap, once every member has; the finished
    # ones are frozen by the `done` flag). No gradient runs through it (see `_solution`).
    R, e, cost, mu, done, it, ne = jax.lax.while_loop(cond, body, init)
    (_, _, _, gn), finish, noise = gauss_newton(e, cost)  # (recomputed: rejected steps keep e)
    # Where the iteration can finish, the last Gauss-Newton step is applied without a new
    # evaluation: it leaves an error of order |gn|^2, the lengths follow to first order (the
    # same order), the wrap state does not change over so small a step.
    R = jnp.where(finish, _orthonormalize(expm_so3(-gn) @ R), R)
    e = e._replace(length=jnp.where(finish, e.length - e.jac @ gn, e.length))
    return R, e, it, done | finish | noise


def _lengths_near(robot: Robot, R_star, lam, w_state, delta):
    """Lengths (m,) at `expm(hat(delta)) R_star` on the branch (lam, w_state)."""
    Rd = expm_so3(delta) @ R_star
    g = cable_geometries(robot, Rd[None])
    return _kinematics_all(robot, Rd[None], g, lam[None], w_state[None])[0][0]


@jax.custom_jvp
def _solution(robot: Robot, L_meas, R_star, lam, w_state, length_star):
    """`(R_star, length_star)`, the solver's result, with the gradient of the least-squares
    solution (implicit function theorem).

    The forward pass is free (the solver's own result comes back unchanged; no derivative
    machinery runs unless a derivative is asked for). The branch (lam, w_state) is held;
    the unknown is the rotation vector `delta` of `expm(hat(delta)) R_star`, the root of the
    gradient of 1/2 |L(delta) - L_meas|^2: `d delta = -A^-1 (d grad)` with A its Jacobian
    in `delta` (the cost's Hessian, second-order terms included); `dR = hat(d delta) R_star`
    and `d length = J d delta + d length / d robot`.
    """
    return R_star, length_star


@_solution.defjvp
def _solution_jvp(primals, tangents):
    robot, L_meas, R_star, lam, w_state, length_star = primals
    d_robot, d_L = tangents[0], tangents[1]
    R_star = jax.lax.stop_gradient(R_star)
    lam = jax.lax.stop_gradient(lam)
    w_state = jax.lax.stop_gradient(w_state)
    zero = jnp.zeros(3, R_star.dtype)

    def grad_cost(delta, rob, Lm):
        def cost(d):
            r = _lengths_near(rob, R_star, lam, w_state, d) - Lm
            return 0.5 * jnp.sum(r * r)

        return jax.grad(cost)(delta)

    A = jax.jacfwd(grad_cost)(zero, robot, L_meas)
    reg = jnp.finfo(A.dtype).eps * (jnp.trace(A) + 1.0)
    _, b = jax.jvp(lambda rob, Lm: grad_cost(zero, rob, Lm), (robot, L_meas), (d_robot, d_L))
    d_delta = -jnp.linalg.solve(A + reg * jnp.eye(3, dtype=A.dtype), b)
    dR = _hat(d_delta) @ R_star
    _, d_length = jax.jvp(
        lambda d, rob: _lengths_near(rob, R_star, lam, w_state, d),
        (zero, robot),
        (d_delta, d_robot),
    )
    return (R_star, length_star), (dR, d_length)


def _covariance(J, length_std):
    H = J.T @ J
    lam_e, V = jnp.linalg.eigh(H)
    dtype = J.dtype
    top = jnp.maximum(lam_e[-1], jnp.finfo(dtype).tiny)
    guard = top * jnp.finfo(dtype).eps
    lam_s = jnp.maximum(lam_e, guard)
    cov = (V / lam_s[None, :]) @ V.T
    cond = jnp.where(lam_e[0] > guard, jnp.sqrt(top / lam_s[0]), jnp.inf)
    s2 = 1.0 if length_std is None else jnp.asarray(length_std, dtype) ** 2
    return cov * s2, cond


def _condition(J: jax.Array) -> jax.Array:
    """Condition number sqrt(lam_max / lam_min) of `H = J^T J` ((m, 3) J), without an
    eigendecomposition (elementwise: cheap inside `track`'s scan under `vmap`).

    The smallest eigenvalue is the smallest root of the characteristic polynomial
    `x^3 - c1 x^2 + c2 x - c3` (c1 = tr H, c2 = sum of the principal 2 x 2 minors,
    c3 = det H), by Newton's method from 0 (monotone for a polynomial with real roots;
    16 steps: quadratic convergence, or at least halving the error near a double root);
    the two others are the roots of `x^2 - s x + q` with `s = c1 - lam_min`,
    `q = c2 - lam_min s`. Same conventions as `_covariance`: inf when
    `lam_min <= eps lam_max`. Like any method working on H, it resolves conditions up to
    about `1 / sqrt(eps)`.
    """
    H = J.T @ J
    dtype = J.dtype
    c1 = H[0, 0] + H[1, 1] + H[2, 2]
    c2 = (
        H[0, 0] * H[1, 1]
        - H[0, 1] * H[1, 0]
        + H[0, 0] * H[2, 2]
        - H[0, 2] * H[2, 0]
        + H[1, 1] * H[2, 2]
        - H[1, 2] * H[2, 1]
    )
    c3 = (
        H[0, 0] * (H[1, 1] * H[2, 2] - H[1, 2] * H[2, 1])
        - H[0, 1] * (H[1, 0] * H[2, 2] - H[1, 2] * H[2, 0])
        + H[0, 2] * (H[1, 0] * H[2, 1] - H[1, 1] * H[2, 0])
    )
    tiny = jnp.finfo(dtype).tiny

    def newton(x, _):
        p = ((x - c1) * x + c2) * x - c3
        dp = (3.0 * x - 2.0 * c1) * x + c2
        return x - p / jnp.where(dp > tiny, dp, tiny), None

    lo, _ = jax.lax.scan(newton, jnp.zeros((), dtype), None, length=16, unroll=True)
    s_ = c1 - lo
    q = c2 - lo * s_
    top = 0.5 * s_ + jnp.sqrt(jnp.maximum(0.25 * s_ * s_ - q, 0.0))
    top = jnp.maximum(top, tiny)
    guard = top * jnp.finfo(dtype).eps
    return jnp.where(lo > guard, jnp.sqrt(top / jnp.maximum(lo, guard)), jnp.inf)


def _estimate(
    robot,
    L_meas,
    R_guess,
    ref,
    phi_ref,
    *,
    transitions,
    max_step_rad,
    iterations,
    residual_tol,
    length_std,
    xtol,
):
    """The traced core of `pose_from_lengths` (inputs already checked and cast)."""
    robot_ng = jax.lax.stop_gradient(robot)
    L_ng = jax.lax.stop_gradient(L_meas)
    R, e, it, stationary = _lm_solve(
        robot_ng,
        L_ng,
        jax.lax.stop_gradient(R_guess),
        ref,
        phi_ref,
        transitions,
        max_step_rad,
        iterations,
        xtol,
    )
    R_d, length = _solution(robot, L_meas, R, e.lam, e.w, e.length)
    errors = length - L_meas
    residual = jnp.sqrt(jnp.mean(errors * errors))
    cov, cond = _covariance(e.jac, length_std)
    valid = e.valid
    if transitions:
        valid = valid & ref.ok & ~e.ambiguous
    converged = stationary & (jax.lax.stop_gradient(residual) <= residual_tol) & jnp.all(valid)
    n = jnp.floor(e.w / (2 * math.pi)).astype(jnp.int32)
    n = jnp.where(e.lam == 0, 0, n)
    est = PoseEstimate(R_d, residual, errors, it, converged, cond, cov, e.lam, n, e.w, valid)
    return est, stationary


# --------------------------------------------------------------------------------------------
# Input checks (before tracing)


def _error(message: str, key: str, index: int | None) -> PoseInputError:
    return PoseInputError(message, key=key, cable=index)


def _check_robot(robot) -> None:
    check_type(robot, Robot, "robot", error=_error)


def _check_lengths(lengths: Any, m: int, name: str, ndim: int) -> None:
    check_lengths(
        lengths,
        name,
        ndim,
        count=m,
        symbol="m",
        noun=" cables",
        label=lambda i: f"cable {i + 1}",
        error=_error,
    )


def _check_state(state, m: int, name: str) -> None:
    check_state(state, WrapState, "wrapjax.WrapState", WrapState._fields, m, name, error=_error)


def _check_rotation(R: Any, name: str) -> None:
    shape = np.shape(R)
    if shape != (3, 3):
        raise PoseInputError(f"{name}: expected shape (3, 3), got {shape}", key=name)
    try:
        validate_rotations(
            R[None] if isinstance(R, jax.core.Tracer) else np.asarray(R)[None], name=name
        )
    except ValueError as exc:
        raise PoseInputError(str(exc).replace(f"{name}[0]", name), key=name) from exc


def _options(iterations, residual_tol, length_std) -> SolverOptions:
    return solver_options(iterations, residual_tol, length_std, error=_error)


# --------------------------------------------------------------------------------------------
# Public API


def pose_from_lengths(
    robot: Robot,
    lengths: Any,
    state: WrapState,
    R_guess: Any,
    *,
    transitions: bool = True,
    iterations: int = DEFAULT_ITERATIONS,
    residual_tol: Any = None,
    length_std: Any = None,
    max_step_rad: float = DEFAULT_MAX_STEP_RAD,
) -> PoseEstimate:
    """The link rotation whose cable lengths match `lengths`, from a wrap state and a guess.

    A damped Gauss-Newton (Levenberg-Marquardt) iteration on SO(3) with the closed-form
    Jacobian `-(B_i x u_i)` (world-frame angular velocity), each step
    `R <- expm(hat(delta)) R` limited to 0.5 rad; at most `iterations` steps, stopping once
    converged (fixed shapes: works under `jit` and `vmap`; in a batch the finished members
    are frozen until all are done).

    Which wrap state the lengths are modelled with:

    * `transitions=True` (default): `state` is the wrap state at `R_guess` (e.g. the previous
      sample's estimate). The state at each iterate is the one a rollout step from `R_guess`
      would give (`wrap_transition`: entries, releases and revolutions are followed), and the
      step is certified as in `rollout`; the estimate's `lam`, `n` are the state at `R`.
    * `transitions=False`: every cable keeps its `lam`, on the branch of its wrap angle
      nearest `state.w` (the state describes the estimate itself; used by `identify_state`).

    Args:
        robot: the robot.
        lengths: (m,) measured cable lengths, length unit, > 0.
        state: a `WrapState` (see above).
        R_guess: (3, 3) link-to-world starting rotation.
        transitions: see above (static).
        iterations: iteration budget (static, >= 1).
        residual_tol: largest RMS length error counted as converged (default
            `sqrt(eps) max(1, max L)`, plus `3 length_std` when `length_std` is given).
        length_std: standard deviation of the length noise for the covariance (None: per
            unit variance).
        max_step_rad: see `rollout` (the heuristic ambiguity flag of a transition).

    Returns:
        A `PoseEstimate`. Unreachable or inconsistent lengths give `converged = False` and a
        large residual (never NaN). `R` is differentiable w.r.t. `lengths` and the robot's
        parameters (implicit function theorem at the solution, branch held).

    Raises:
        PoseInputError: (a ValueError) on wrong shapes, non-finite or non-positive lengths,
            a non-rotation guess, or bad options; it names the argument (and the cable).
    """
    _check_robot(robot)
    m = robot.m
    _check_lengths(lengths, m, "lengths", 1)
    _check_state(state, m, "state")
    _check_rotation(R_guess, "R_guess")
    options = _options(iterations, residual_tol, length_std)
    L, R0, ref, (xtol, rtol) = prepare(lengths, R_guess, state, robot.P.dtype, options, WrapState)
    phi_ref = cable_geometries(jax.lax.stop_gradient(robot), R0[None]).phi[0]
    est, _ = _estimate(
        robot,
        L,
        R0,
        ref,
        phi_ref,
        transitions=transitions,
        max_step_rad=max_step_rad,
        iterations=iterations,
        residual_tol=rtol,
        length_std=length_std,
        xtol=xtol,
    )
    if transitions:
        cert = _certified(jax.lax.stop_gradient(robot), R0, jax.lax.stop_gradient(est.R), ref)
        est = est._replace(valid=est.valid & cert, converged=est.converged & jnp.all(cert))
    return est


def _certified(robot, R_prev, R_new, ref: WrapState):
    """The rollout's certificate of the step R_prev -> R_new, (m,) bool."""
    Rs = jnp.stack([R_prev, R_new])
    return _certificate(robot, Rs, cable_geometries(robot, Rs), ref)


def _certificate(robot, Rs, g, ref: WrapState):
    """The certificate of the step Rs[0] -> Rs[1] ((2, 3, 3)) from the geometries (2, m)."""
    b = step_bound(robot, Rs, g)
    wrapped = b.exists[1] & (b.wrap_rad[1] < math.pi)
    free = b.exists[1] & (b.phi_rad[1] < math.pi)
    return jnp.where(ref.lam != 0, wrapped, free)


def track(
    robot: Robot,
    L: Any,
    state0: WrapState,
    R0: Any,
    *,
    iterations: int = DEFAULT_ITERATIONS,
    residual_tol: Any = None,
    length_std: Any = None,
    max_step_rad: float = DEFAULT_MAX_STEP_RAD,
) -> tuple[WrapState, TrackOutput]:
    """Pose estimates along a sequence of length samples, carrying the wrap state.

    A `lax.scan` over samples: sample `t` is solved as by `pose_from_lengths(...,
    transitions=True)` with the state after the previous sample, from the prediction
    `(R[t-1] R[t-2]^T) R[t-1]` of the two previous estimates (constant angular velocity; with
    `R[-1] = R[-2] = R0`) by Gauss-Newton steps (Levenberg-Marquardt damping only after a
    rejected step), so the wrap state is carried with exactly the rollout's rules (a
    state change found between samples is applied; a step whose branch choice cannot be
    certified is flagged in `ambiguous` and `valid` stays False for that cable from then on).
    Works under `jit` and `vmap`; the estimates are differentiable (per sample, implicit
    function theorem; the carried state and the warm start carry no gradient).

    Args:
        robot: the robot.
        L: (T, m) measured lengths, one sample a row, length unit.
        state0: the wrap state at `R0`.
        R0: (3, 3) link-to-world rotation at (or just before) the first sample.
        iterations, residual_tol, length_std, max_step_rad: see `pose_from_lengths`.

    Returns:
        `(state_T, out)`: the state after the last sample and the per-sample `TrackOutput`.

    Raises:
        PoseInputError: on bad input (named), before tracing.
    """
    _check_robot(robot)
    m = robot.m
    _check_lengths(L, m, "L", 2)
    _check_state(state0, m, "state0")
    _check_rotation(R0, "R0")
    options = _options(iterations, residual_tol, length_std)
    L, R0, s0, (xtol, rtol_all) = prepare(L, R0, state0, robot.P.dtype, options, WrapState)
    robot_ng = jax.lax.stop_gradient(robot)

    g0 = cable_geometries(robot_ng, R0[None])
    g0 = jax.tree_util.tree_map(lambda x: x[0], g0)

    def body(carry, xs):
        # s: the state at R_prev; g_prev: the geometry there; R_prev2: the estimate before.
        s, R_prev, R_prev2, g_prev = carry
        L_t, rtol_t = xs
        # Warm start: constant angular velocity, (R_prev R_prev2^T) R_prev (exact for a
        # uniform turn; R_prev itself at the first sample, where R_prev2 = R_prev).
        R_pred = _orthonormalize((R_prev @ R_prev2.T) @ R_prev)
        R_star, e, it, stationary = _lm_solve(
            robot_ng,
            L_t,
            R_pred,
            s,
            g_prev.phi,
            True,
            max_step_rad,
            iterations,
            xtol,
            mu0=0.0,
        )
        R_d, length = _solution(robot, L_t, R_star, e.lam, e.w, e.length)
        errors = length - L_t
        residual = jnp.sqrt(jnp.mean(errors * errors))
        cond = _condition(e.jac)
        # The rollout's certificate of the step R_prev -> R_star, from the geometries the
        # solver already has at both ends.
        Rs = jnp.stack([R_prev, R_star])
        gs = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), g_prev, e.geom)
        cert = _certificate(robot_ng, Rs, gs, s)
        new_ok = e.valid & s.ok & ~e.ambiguous & cert
        n = jnp.where(e.lam == 0, 0, jnp.floor(e.w / (2 * math.pi)).astype(jnp.int32))
        new_s = WrapState(e.lam, n, e.w, new_ok)
        ambiguous = s.ok & ~new_ok
        conv = stationary & (jax.lax.stop_gradient(residual) <= rtol_t) & jnp.all(new_ok)
        out = (R_d, residual, conv, it, cond, e.lam, n, e.w, new_ok, ambiguous)
        return (new_s, R_star, R_prev, e.geom), out

    (state_T, *_), ys = jax.lax.scan(body, (s0, R0, R0, g0), (L, rtol_all))
    return state_T, TrackOutput(*ys)


# --------------------------------------------------------------------------------------------
# Start-up identification


class StateCandidate(NamedTuple):
    """One wrap state and pose that (more or less) reproduces the lengths.

    Attributes:
        lam: (m,) int wrap directions.
        n: (m,) int revolution counts.
        R: (3, 3) link-to-world rotation.
        residual: RMS length error, length unit.
        fits: the residual is within the tolerance (the lengths cannot reject this one).
        condition: condition number of the length Jacobian at `R`.
    """

    lam: np.ndarray
    n: np.ndarray
    R: np.ndarray
    residual: float
    fits: bool
    condition: float


class StateIdentification(NamedTuple):
    """Result of `identify_state`.

    Attributes:
        candidates: tuple of `StateCandidate`, best (smallest residual) first; distinct
            (lam, n, R) only.
        indistinguishable: how many leading candidates fit the lengths (`fits`); 1 means the
            state is identified from the lengths alone, more means a known motion is needed
            (see `separating_motion`), 0 means no branch fits.
        statement: a plain-language summary of the above.
    """

    candidates: tuple
    indistinguishable: int
    statement: str


def _default_starts(count_azimuth=6, tilts_deg=(0.0, 35.0, 70.0), spins=4) -> np.ndarray:
    """Starting rotations Rz(az) Ry(tilt) Rz(spin) spread over SO(3), (K, 3, 3) NumPy."""
    out = []
    for tilt in tilts_deg:
        azs = [0.0] if tilt == 0.0 else np.arange(count_azimuth) * 360.0 / count_azimuth
        for az in azs:
            for k in range(spins):
                sp = k * 360.0 / spins
                a, t, s = np.deg2rad([az, tilt, sp])
                Rz1 = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
                Ry = np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])
                Rz2 = np.array([[np.cos(s), -np.sin(s), 0], [np.sin(s), np.cos(s), 0], [0, 0, 1]])
                out.append(Rz1 @ Ry @ Rz2)
    return np.stack(out)


def _branches(m: int, n_max: int) -> tuple[np.ndarray, np.ndarray]:
    lams, ns = [], []
    per = [(0, 0)] + [(s, k) for s in (-1, 1) for k in range(n_max + 1)]
    for combo in itertools.product(per, repeat=m):
        lams.append([c[0] for c in combo])
        ns.append([c[1] for c in combo])
    return np.asarray(lams, np.int32), np.asarray(ns, np.int32)


def _branch_state(robot_ng, R, lam, n):
    """WrapState (lam, n) at R: w = ((lam phi - beta) mod 2 pi) + 2 pi n (0 where free)."""
    g = cable_geometries(robot_ng, R[None])
    raw = lam.astype(R.dtype) * g.phi[0] - g.beta[0]
    w = jnp.where(lam == 0, 0.0, jnp.remainder(raw, 2 * math.pi) + 2 * math.pi * n)
    return WrapState(lam, n, w, jnp.ones(lam.shape, bool))


@functools.partial(jax.jit, static_argnames=("iterations", "xtol"))
def _identify_batch(robot, L, lams, ns, starts, rtol, length_std, *, iterations, xtol):
    """Every branch (B,) from every start (K,): PoseEstimate of (B, K, ...) and stationary."""

    def one(lam, n, R0):
        s = _branch_state(robot, R0, lam, n)
        return _estimate(
            robot,
            L,
            R0,
            s,
            s.w,  # unused (transitions=False)
            transitions=False,
            max_step_rad=DEFAULT_MAX_STEP_RAD,
            iterations=iterations,
            residual_tol=rtol,
            length_std=length_std,
            xtol=xtol,
        )

    return jax.vmap(jax.vmap(one, in_axes=(None, None, 0)), in_axes=(0, 0, None))(lams, ns, starts)


@functools.partial(jax.jit, static_argnames=("substeps",))
def _rollout_two(robot, R0, R1, lam, n, *, substeps):
    from wrapjax._src.rollout import rollout

    s = _branch_state(robot, R0, lam, n)
    return rollout(robot, jnp.stack([R0, R1]), s, substeps=substeps)[1].length[1]


def identify_state(
    robot: Robot,
    lengths: Any,
    *,
    n_max: int = 1,
    starts: Any = None,
    iterations: int = 40,
    residual_tol: Any = None,
    length_std: Any = None,
    max_candidates: int = 20,
    dedupe_rad: float = 1e-6,
) -> StateIdentification:
    """The wrap state and pose from lengths alone (the robot just switched on).

    Every branch `lam in {-1, 0, +1}^m` with `n in {0, .., n_max}` for each wrapped cable is
    solved by `pose_from_lengths(..., transitions=False)` from every starting rotation
    (default: 25 rotations `Rz(azimuth) Ry(tilt) Rz(spin)` spread over SO(3)); candidates whose
    paths are inside the model are kept, identical ones (same lam, n and rotation within
    `dedupe_rad`) merged, and the rest ranked by residual. The lengths alone cannot tell apart
    the candidates that fit (`fits`): e.g. at a pose where a cable's base point is seen straight
    along its attachment direction (phi = 0), wrapping it either way round by the same angle
    gives the same length. `separating_motion` gives a small known motion that separates them.

    Args:
        robot: the robot.
        lengths: (m,) measured lengths.
        n_max: largest revolution count tried per wrapped cable.
        starts: optional (K, 3, 3) starting rotations.
        iterations: iteration budget per solve.
        residual_tol, length_std: see `pose_from_lengths` (a candidate `fits` when its residual
            is within the tolerance).
        max_candidates: how many ranked candidates to return at most.
        dedupe_rad: rotation distance below which two candidates of the same state are one.

    Returns:
        A `StateIdentification`. Runs eagerly (a jitted, vmapped batch of solves inside).
    """
    _check_robot(robot)
    m = robot.m
    _check_lengths(lengths, m, "lengths", 1)
    options = _options(iterations, residual_tol, length_std)
    if not isinstance(n_max, int) or n_max < 0:
        raise PoseInputError(f"n_max: expected an integer >= 0, got {n_max!r}", key="n_max")
    if starts is None:
        starts = _default_starts()
    else:
        starts = np.asarray(starts, dtype=np.float64)
        if starts.ndim != 3 or starts.shape[1:] != (3, 3):
            raise PoseInputError(
                f"starts: expected shape (K, 3, 3), got {starts.shape}", key="starts"
            )
        validate_rotations(starts, name="starts")
    dtype = robot.P.dtype
    lams, ns = _branches(m, n_max)
    B, K = len(lams), len(starts)
    L = jnp.asarray(lengths, dtype)
    xtol, rtol = options.tolerances(dtype, L)
    # Without its name and units (static metadata): one compilation serves every robot of
    # the same size and dtype.
    plain = _unflatten_robot((None, None), tuple(getattr(robot, f) for f in _ROBOT_FIELDS))
    est, stationary = _identify_batch(
        jax.lax.stop_gradient(plain),
        L,
        jnp.asarray(lams),
        jnp.asarray(ns),
        jnp.asarray(starts, dtype),
        jnp.asarray(rtol, dtype),
        length_std,
        iterations=iterations,
        xtol=xtol,
    )
    est = jax.tree_util.tree_map(np.asarray, est)
    stationary = np.asarray(stationary).reshape(B * K)
    rtol_f = float(rtol)
    flat = jax.tree_util.tree_map(lambda x: x.reshape((B * K,) + x.shape[2:]), est)
    ok = np.all(flat.valid, axis=1) & np.isfinite(flat.residual) & stationary

    def same(i: int, j: int) -> bool:
        if not (np.array_equal(flat.lam[i], flat.lam[j]) and np.array_equal(flat.n[i], flat.n[j])):
            return False
        return np.linalg.norm(flat.R[i] - flat.R[j]) / math.sqrt(2.0) < dedupe_rad  # ~ the angle

    kept: list[StateCandidate] = []
    for idx in rank_distinct(ok, flat.residual, same, max_candidates):
        res = float(flat.residual[idx])
        kept.append(
            StateCandidate(
                flat.lam[idx].astype(int),
                flat.n[idx].astype(int),
                flat.R[idx].astype(np.float64),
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
        unknown="pose",
        what=f"branch with n <= {n_max}",
        none_valid="no branch gives a valid path",
        advice="separating_motion(...) gives a small known motion whose length changes "
        "separate them",
    )
    return StateIdentification(tuple(kept), nfit, statement)


class SeparatingMotion(NamedTuple):
    """A small known motion that tells candidates apart, and what each predicts.

    Attributes:
        R_delta: (3, 3) the motion, applied in the link frame: `R_after = R @ R_delta`.
        name: description (e.g. "turn about the link axis by 2 deg").
        predicted: (k, m) lengths each candidate predicts after the motion (carried with
            the rollout's rules from the candidate's state).
        separation: smallest max-over-cables difference of predicted lengths between any two
            candidates, length unit (compare with the length noise).
    """

    R_delta: np.ndarray
    name: str
    predicted: np.ndarray
    separation: float


def _predict_after(robot, cand: StateCandidate, R_delta):
    dt = robot.P.dtype
    R0 = jnp.asarray(cand.R, dt)
    lam = jnp.asarray(cand.lam, jnp.int32)
    n = jnp.asarray(cand.n, jnp.int32)
    return np.asarray(_rollout_two(robot, R0, R0 @ jnp.asarray(R_delta, dt), lam, n, substeps=8))


def separating_motion(robot: Robot, candidates: Any, *, angle_deg: float = 2.0) -> SeparatingMotion:
    """The small motion (turn about the link axis, or a tilt about the link's x or y axis,
    either sign, by `angle_deg`) whose predicted lengths separate the candidates best.

    Args:
        robot: the robot.
        candidates: a `StateIdentification` (its fitting candidates are used) or a sequence
            of `StateCandidate`.
        angle_deg: the size of the motion, degrees.

    Returns:
        A `SeparatingMotion` (the best of the six motions).
    """
    _check_robot(robot)
    if isinstance(candidates, StateIdentification):
        cands = [c for c in candidates.candidates if c.fits] or list(candidates.candidates[:1])
    else:
        cands = list(candidates)
    if not cands:
        raise PoseInputError("candidates: empty", key="candidates")
    a = math.radians(angle_deg)
    motions = []
    for axis, what in ((2, "turn about the link axis"), (0, "tilt about the link x axis"),
                       (1, "tilt about the link y axis")):  # fmt: skip
        for sign in (1.0, -1.0):
            v = np.zeros(3)
            v[axis] = sign * a
            motions.append((f"{what} by {sign * angle_deg:+g} deg", np.asarray(expm_so3(v))))
    best = None
    for name, Rd in motions:
        pred = np.stack([_predict_after(robot, c, Rd) for c in cands])
        if len(cands) > 1:
            diff = np.abs(pred[:, None, :] - pred[None, :, :]).max(axis=-1)
            sep = float(diff[np.triu_indices(len(cands), 1)].min())
        else:
            sep = math.inf
        if best is None or sep > best.separation:
            best = SeparatingMotion(Rd, name, pred, sep)
    return best


def resolve_state(
    robot: Robot, candidates: Any, motion: SeparatingMotion, lengths_after: Any
) -> tuple[int, np.ndarray]:
    """Which candidate the lengths measured after the known motion agree with.

    Args:
        robot: the robot.
        candidates: the same candidates given to `separating_motion`.
        motion: its result.
        lengths_after: (m,) lengths measured after the motion.

    Returns:
        `(index, rms)`: the index of the best candidate in the list used, and every
        candidate's RMS difference between predicted and measured lengths (k,).
    """
    _check_robot(robot)
    _check_lengths(lengths_after, robot.m, "lengths_after", 1)
    rms = np.sqrt(np.mean((motion.predicted - np.asarray(lengths_after)[None]) ** 2, axis=1))
    return int(np.argmin(rms)), rms
