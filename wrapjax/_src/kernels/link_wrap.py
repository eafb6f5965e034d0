"""The wrap step of one cable: the discrete state update and the cable's kinematics.

The step is split in two pure, elementwise pieces:

* `wrap_transition` updates the discrete wrap state (`lam`, `n`, wrap angle `w`) from the
  previous state and the new geometry (paper sections 4-5). It is the only sequential part of
  a rollout and carries no gradient.
* `cable_kinematics_components` computes the differentiable kinematics (length, leave point, pitch,
  direction) from the geometry and the chosen state.

With `raw = lam * phi - beta` (phi in (-pi, pi]), every wrapped solution is
`w = raw + 2 pi k` for an integer `k` (model.md section 3: `lam = +1` gives
`(phi - beta) mod 2 pi + 2 pi n`, `lam = -1` gives `(-(phi + beta)) mod 2 pi + 2 pi n`).
Continuity picks the `k` nearest the previous `w`; `n = floor(w / 2 pi)` is the paper's
revolution count, which changes exactly when the leave point crosses the `+x_i` axis.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from wrapjax._src.kernels.link_geometry import CableGeometry
from wrapjax._src.numerics import TWO_PI, unit_components

__all__ = [
    "Transition",
    "wrap_transition",
    "transition_core",
    "transition_branch",
    "lift_phi",
    "lift_phi_jump",
    "cable_kinematics_components",
]


class Transition(NamedTuple):
    """Result of one discrete update (elementwise over cables).

    Attributes:
        lam: int32 new wrap direction in {-1, 0, +1}.
        n: int32 revolution count floor(w / 2 pi) (0 when free).
        w: wrap angle >= 0, rad (0 when free).
        ambiguous: the step from the previous sample changed the leave-point angle by more
            than `max_step_rad` (or entered a wrap further than that): the branch choice is
            not trustworthy, the sampling is too coarse.
    """

    lam: jax.Array
    n: jax.Array
    w: jax.Array
    ambiguous: jax.Array


def wrap_transition(
    lam_prev: jax.Array,
    w_prev: jax.Array,
    phi: jax.Array,
    beta: jax.Array,
    max_step_rad: float,
    phi_prev: jax.Array | None = None,
) -> Transition:
    """Discrete wrap-state update of one cable between two close samples.

    The whole state of a cable is one continuous angle: the base point's angle `phi_c` seen
    from the attachment point, counted without wrapping since the cable was straight. The
    cable is free while `-beta <= phi_c <= beta`, wrapped with `lam = +1`, `w = phi_c - beta`
    past `+beta` and with `lam = -1`, `w = -phi_c - beta` past `-beta` (model.md section 3,
    paper sections 4.2 and 5: entries, releases and revolutions are all crossings of this one
    angle). The update lifts the new sample's `phi` (known modulo 2 pi) to the branch nearest
    the previous state:

    * wrapped (`lam != 0`): `phi_c = lam (w + beta)` on the branch of `w` nearest `w_prev`;
      where that `w < 0` the leave point has passed the attachment point and the cable is
      released (and may enter the other direction in the same step);
    * free: `phi_c = phi_prev + d`, `d` the change of phi from `phi_prev` taken in
      `(-pi, pi]`. Without `phi_prev` (a state given at this very pose) `phi_c = phi`.

    Both lifts are the true ones when the true change of the wrap angle (wrapped) or of phi
    (free) over the step is below pi: the rollout certifies that separately (`StepBound`).
    Any change of the wrap angle above `max_step_rad`, or an entry deeper than it, is flagged
    as `ambiguous` (a heuristic second layer).

    Args:
        lam_prev: previous direction (int).
        w_prev: previous wrap angle, rad.
        phi: angle of the base point in {O_i}, rad, in (-pi, pi].
        beta: tangent half-angle, rad.
        max_step_rad: largest change of the wrap angle between samples accepted as
            unambiguous.
        phi_prev: phi at the previous sample, rad, in (-pi, pi] (None: the state is at this
            pose).

    Returns:
        The new `Transition`.
    """
    if phi_prev is None:
        phi_free = phi
    else:
        phi_free = lift_phi(phi, phi_prev)
    lam_f, w, n_f, ambiguous = transition_core(
        lam_prev.astype(phi.dtype), w_prev, phi, beta, phi_free, max_step_rad
    )
    return Transition(lam_f.astype(jnp.int32), n_f.astype(jnp.int32), w, ambiguous)


def lift_phi(phi: jax.Array, phi_prev: jax.Array) -> jax.Array:
    """phi lifted to the branch nearest `phi_prev`: `phi_prev + d`, d in [-pi, pi), rad."""
    return lift_phi_jump(phi, phi_prev)[0]


def lift_phi_jump(phi: jax.Array, phi_prev: jax.Array) -> tuple[jax.Array, jax.Array]:
    """`lift_phi` and the jump of the lift: `(lifted, jump)`, jump int32 in {-1, 0, +1} with
    ``lifted - phi = 2 pi jump`` up to rounding (so ``jump = round((lifted - phi) / 2 pi)``).

    For phi and phi_prev in [-pi, pi] (angles from `atan2`) the shifted difference
    ``x = phi - phi_prev + pi`` lies in [-pi, 3 pi], where ``remainder(x, 2 pi)`` is ``x + 2 pi``
    below 0, ``x - 2 pi`` (exact: Sterbenz) from 2 pi on and ``x`` between: written so, with two
    selects, the lifted values are bit for bit those of ``phi_prev + remainder(x, 2 pi) - pi``
    (tests/test_rollout_fast.py), for which XLA:CPU calls a scalar `fmod` per element.
    """
    x = phi - phi_prev + math.pi
    below, above = x < 0, x >= TWO_PI
    # x plus a selected constant (0 or +-2 pi): XLA folds (x + c1) + c2 into x + (c1 + c2),
    # which would change the rounding; x + 0 = x exactly.
    shift = jnp.where(below, TWO_PI, jnp.where(above, -TWO_PI, 0.0))
    jump = below.astype(jnp.int32) - above.astype(jnp.int32)
    return phi_prev + (x + shift) - math.pi, jump


def transition_core(lam_f, w_prev, phi, beta, phi_free, max_step_rad: float):
    """`wrap_transition` on floats, elementwise: the body of the rollout's scan.

    Args:
        lam_f: previous direction as a float in {-1, 0, +1}.
        w_prev: previous wrap angle, rad.
        phi, beta: the new geometry, rad.
        phi_free: phi lifted next to the previous sample's phi (`lift_phi`; `phi` for a state
            given at this pose), used by free cables.
        max_step_rad: see `wrap_transition`.

    Returns:
        `(lam_f, w, n_f, ambiguous)`: the new direction and revolution count as floats of the
        dtype of `phi` (exact small integers), the wrap angle and the ambiguity flag.
    """
    raw = lam_f * phi - beta
    k = jnp.round((w_prev - raw) / TWO_PI)
    lam, w, n, w_cont, entry_ambiguous = transition_branch(
        lam_f, raw, k, beta, phi_free, max_step_rad
    )
    jump_ambiguous = (lam_f != 0) & (jnp.abs(w_cont - w_prev) > max_step_rad)
    return lam, w, n, jump_ambiguous | entry_ambiguous


def transition_branch(lam_f, raw, k, beta, phi_free, max_step_rad: float):
    """`transition_core` for a given branch `k` of the wrapped angle, elementwise.

    The part of the update that depends on the previous wrap angle only through the integer
    `k` (the branch of `raw + 2 pi k` nearest it), so that a rollout can evaluate it in
    parallel from candidate branches and check them (`rollout._transition_parallel`).

    Args:
        lam_f: previous direction as a float in {-1, 0, +1}.
        raw: `lam_f * phi - beta`, rad.
        k: the branch, a float holding an integer.
        beta, phi_free: see `transition_core`.
        max_step_rad: see `wrap_transition`.

    Returns:
        `(lam_f, w, n_f, w_cont, entry_ambiguous)`: the new direction, wrap angle and
        revolution count (floats), the continued wrapped angle `raw + 2 pi k` and the flag of
        an entry deeper than `max_step_rad`.
    """
    w_cont = raw + TWO_PI * k
    wrapped_prev = lam_f != 0
    stays = wrapped_prev & (w_cont >= 0)
    # A cable released in this step continues from its wrapped branch: phi_c = lam (w + beta).
    phi_c = jnp.where(wrapped_prev, lam_f * (w_cont + beta), phi_free)
    enter_pos = phi_c > beta
    enter_neg = phi_c < -beta
    one = jnp.ones_like(phi_free)
    lam_free = jnp.where(enter_pos, one, jnp.where(enter_neg, -one, 0.0 * one))
    w_free = jnp.where(enter_pos, phi_c - beta, jnp.where(enter_neg, -phi_c - beta, 0.0))
    entry_ambiguous = (~stays) & (lam_free != 0) & (w_free > max_step_rad)

    lam = jnp.where(stays, lam_f, lam_free)
    w = jnp.where(stays, w_cont, w_free)
    n = jnp.floor(w / TWO_PI)
    return lam, w, n, w_cont, entry_ambiguous


def _safe_sqrt(x: jax.Array) -> jax.Array:
    """sqrt(x) for x >= 0 with a finite gradient at 0 (double-where guard)."""
    nz = x > 0
    return jnp.where(nz, jnp.sqrt(jnp.where(nz, x, 1.0)), 0.0)


def cable_kinematics_components(g: CableGeometry, a: jax.Array, lam: jax.Array, w_state: jax.Array):
    """Length, leave point, pitch and direction of cables given their wrap state.

    Elementwise over arrays of any one shape (one cable at one pose, or a batch), written per
    component (no stacked 3-vectors) so that a batch fuses into one elementwise loop. The
    integer branch `k` is recovered from the (gradient-free) state angle `w_state`, so the
    returned `w = lam * phi - beta + 2 pi k` carries the gradient of the smooth branch.

    Args:
        g: geometry of the cables.
        a: cylinder radius.
        lam: wrap directions in {-1, 0, +1}.
        w_state: wrap angles chosen by `wrap_transition`, rad.

    Returns:
        `(length, w, (Bx, By, Bz), (ux, uy, uz), b)` in {O_i}, every entry of the
        geometry's shape: total length, differentiable wrap angle, leave point (= A_i when
        free), unit direction of the straight segment at B_i towards P_i, helix pitch
        (0 when free).
    """
    dtype = g.phi.dtype
    wrapped = lam != 0
    lam_f = lam.astype(dtype)
    raw = lam_f * g.phi - g.beta
    k = jax.lax.stop_gradient(jnp.round((w_state - raw) / TWO_PI))
    w = jnp.where(wrapped, raw + TWO_PI * k, 0.0)

    # One square root for the length (the wrapped or the free one) and one division for the
    # pitch: b = z / (w + t / a) = a z / (a w + t).
    unrolled = a * w + g.t
    fx = g.x - a
    len2 = jnp.where(wrapped, unrolled * unrolled, fx * fx + g.y * g.y) + g.z * g.z
    length = _safe_sqrt(len2)

    ok_denom = unrolled > 0
    b = jnp.where(wrapped & ok_denom, (a * g.z) / jnp.where(ok_denom, unrolled, 1.0), 0.0)
    # The leave point's angle lam * w is, modulo 2 pi, phi - lam * beta (phi = atan2(y, x),
    # beta = atan2(t, a), rho^2 = a^2 + t^2), so its cosine and sine are algebraic in the
    # geometry: no transcendental, and no large-argument range reduction for many turns.
    # A free cable has lam * w = 0.
    x_s = jnp.where(g.outside, g.x, 2.0 * a)
    y_s = jnp.where(g.outside, g.y, 0.0)
    inv_rho2 = 1.0 / (g.rho * g.rho)
    cos_ang = jnp.where(wrapped, (x_s * a + lam_f * (y_s * g.t)) * inv_rho2, 1.0)
    sin_ang = jnp.where(wrapped, (y_s * a - lam_f * (x_s * g.t)) * inv_rho2, 0.0)
    B_i = (a * cos_ang, a * sin_ang, b * w)
    d = (g.x - B_i[0], g.y - B_i[1], g.z - B_i[2])
    return length, w, B_i, unit_components(*d), b
