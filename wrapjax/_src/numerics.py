"""The one home of numerical constants and guarded elementary functions.

Kernels import their epsilons and guards from here, so that a threshold is chosen once.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["TWO_PI", "safe_norm_components"]

TWO_PI = 2.0 * math.pi


def safe_norm_components(*v: jax.Array) -> jax.Array:
    """|v| of the vector whose components are `v`, elementwise, with a finite gradient at
    v = 0 (double-where guard)."""
    sq = v[0] * v[0]
    for c in v[1:]:
        sq = sq + c * c
    nz = sq > 0
    return jnp.where(nz, jnp.sqrt(jnp.where(nz, sq, 1.0)), 0.0)


def unit_components(*v: jax.Array) -> tuple[jax.Array, ...]:
    """v / |v| for the vector whose components are `v`, elementwise, as a tuple of components
    (0 where v = 0), with one square root and one division; finite gradients at v = 0
    (double-where guard)."""
    sq = v[0] * v[0]
    for c in v[1:]:
        sq = sq + c * c
    nz = sq > 0
    inv = jnp.where(nz, 1.0 / jnp.sqrt(jnp.where(nz, sq, 1.0)), 1.0)
    return tuple(c * inv for c in v)


# Trajectory files (wrapjax/_src/io/trajectory_csv.py): a quaternion row with a smaller norm is
# refused as zero; a rotation-matrix row (printed to a few digits) is accepted when
# max |R^T R - I| and |det R - 1| are within this tolerance, then projected onto SO(3).
QUATERNION_MIN_NORM = 1e-12
TRAJECTORY_MATRIX_TOL = 1e-4

# Pose from lengths (wrapjax/_src/pose.py): Levenberg-Marquardt damping (relative to the mean
# eigenvalue of J^T J), its range, the largest rotation per step (rad), and the step norm below
# which the undamped Gauss-Newton step ends the iteration, as a multiple of sqrt(eps).
POSE_DAMPING_INIT = 1e-4
POSE_DAMPING_MIN = 1e-12
POSE_DAMPING_MAX = 1e8
POSE_MAX_STEP_RAD = 0.5
POSE_STEP_TOL_FACTOR = 0.01

# Sphere wrap continuity (wrapjax/_src/kernels/sphere.py): a step is ambiguous where the plane
# of the path is ill-defined in it: the points and the centre nearly collinear at either end,
# min(sin Delta) <= SPHERE_PLANE_STEP_FACTOR x the step's relative size, and the plane normal
# turned by more than SPHERE_PLANE_TURN_MAX_RAD between the samples.
SPHERE_PLANE_STEP_FACTOR = 2.0
SPHERE_PLANE_TURN_MAX_RAD = 0.25 * math.pi

# Cable-cable interference (wrapjax/_src/statics/interference.py): two segments are treated as
# parallel (no interior closest point) where |d1 x d2|^2 <= INTERFERENCE_PARALLEL_SIN2 |d1|^2
# |d2|^2 (sin^2 of their angle); golden-section iterations refining the straight-helix distance
# (the bracket shrinks by 0.618^60 ~ 3e-13).
INTERFERENCE_PARALLEL_SIN2 = 1e-28
INTERFERENCE_GOLDEN_ITERS = 60

# MuJoCo's inside wrapping (wrapjax/_src/kernels/inside.py): the Newton iteration of its
# wrap_inside (MuJoCo 4.0.1: on the incidence angle, from pi/2, at most 20 steps, |F| <= 1e-6);
# in float32 the tolerance is the rounding level of F (a few ulp of pi).
INSIDE_NEWTON_MAXITER = 20
INSIDE_NEWTON_TOL = 1e-6
INSIDE_NEWTON_TOL32 = 4e-6


# Vectorised inverse trigonometry (XLA on CPU calls the scalar C library for atan2/acos).
# atan on [-0.66, 0.66] as x + x^3 P(x^2) / Q(x^2) (Cephes `atan`, relative error ~1e-16), and
# the float32 polynomial on [-tan(pi/8), tan(pi/8)] (Cephes `atanf`, relative error ~2e-7).
_ATAN_P64 = (
    -8.750608600031904122785e-1,
    -1.615753718733365076637e1,
    -7.500855792314704667340e1,
    -1.228866684490136173410e2,
    -6.485021904942025371773e1,
)
_ATAN_Q64 = (
    2.485846490142306297962e1,
    1.650270098316988542046e2,
    4.328810604912902668951e2,
    4.853903996359136964868e2,
    1.945506571482613964425e2,
)
_ATAN_P32 = (8.05374449538e-2, -1.38776856032e-1, 1.99777106478e-1, -3.33329491539e-1)
# pi/2 and pi/4 are not doubles: the remainders of their nearest doubles.
_PIO2_LO = 6.123233995736765886130e-17
_PIO4_LO = 0.5 * _PIO2_LO


@jax.custom_jvp
def atan2(y: jax.Array, x: jax.Array) -> jax.Array:
    """`jnp.arctan2(y, x)` in (-pi, pi] (rad) written in arithmetic, elementwise, any shape.

    XLA on CPU calls the scalar C library for atan2 (some 25 ns an element, the rollout's hot
    spot); this version is a rational (float64) or polynomial (float32) approximation after
    octant reduction, so it vectorises (~1 ns an element). Accuracy: a few units in the last
    place of the result (max |error| ~4e-16 rad in float64, ~2e-7 rad in float32), the same
    signs and branch cut as `arctan2` (atan2(+-0, x < 0) = +-pi); atan2(+-0, +-0) = +-0.

    Derivatives are the closed form d atan2 = (x dy - y dx) / (x^2 + y^2) (a custom JVP: the
    approximation's own derivative would be wrong where x or y is exactly 0, through |.|).

    Args:
        y, x: arrays of one floating dtype (broadcastable).

    Returns:
        The angle of (x, y), rad.
    """
    y, x = jnp.asarray(y), jnp.asarray(x)
    dtype = jnp.result_type(y, x)
    ax, ay = jnp.abs(x), jnp.abs(y)
    swap = ay > ax
    num = jnp.minimum(ax, ay)
    den = jnp.maximum(ax, ay)
    f64 = dtype == jnp.float64
    # Reduce num / den in [0, 1] with atan(t) = pi/4 + atan((t - 1) / (t + 1)) above the cut.
    big = num > (0.66 if f64 else 0.41421356237309503) * den
    u = jnp.where(big, num - den, num) / jnp.where(big, num + den, jnp.where(den > 0, den, 1.0))
    z = u * u
    if f64:
        p = _ATAN_P64[0]
        for c in _ATAN_P64[1:]:
            p = p * z + c
        q = z + _ATAN_Q64[0]
        for c in _ATAN_Q64[1:]:
            q = q * z + c
        r = u + u * (z * p / q)
        r = jnp.where(big, (0.25 * math.pi + _PIO4_LO) + r, r)
        r = jnp.where(swap, (0.5 * math.pi - r) + _PIO2_LO, r)
        r = jnp.where(x < 0, (math.pi - r) + 2.0 * _PIO2_LO, r)
    else:
        p = _ATAN_P32[0]
        for c in _ATAN_P32[1:]:
            p = p * z + c
        r = u + u * (z * p)
        r = jnp.where(big, np.float32(0.25 * math.pi) + r, r)
        r = jnp.where(swap, np.float32(0.5 * math.pi) - r, r)
        r = jnp.where(x < 0, np.float32(math.pi) - r, r)
    return jnp.where(jnp.signbit(y), -r, r).astype(dtype)


@atan2.defjvp
def _atan2_jvp(primals, tangents):
    y, x = primals
    dy, dx = tangents
    r2 = x * x + y * y
    return atan2(y, x), (x * dy - y * dx) / r2


def acos(c: jax.Array) -> jax.Array:
    """`jnp.arccos(c)` for c in [-1, 1] (rad, in [0, pi]) as 2 atan2(sqrt(1 - c), sqrt(1 + c)),
    vectorised like `atan2` (accurate near c = +-1, where 1 -+ c is exact)."""
    return 2.0 * atan2(jnp.sqrt(1.0 - c), jnp.sqrt(1.0 + c))


# fdlibm's minimax polynomials of sin and cos on [-pi/4, pi/4] (k_sin.c, k_cos.c) and its
# two-part pi/2 (e_rem_pio2.c: pio2_1 has 33 bits, so n * pio2_1 is exact for |n| < 2^20).
_SIN_S = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
    2.75573137070700676789e-06,
    -2.50507602534068634195e-08,
    1.58969099521155010221e-10,
)
_COS_C = (
    4.16666666666666019037e-02,
    -1.38888888888741095749e-03,
    2.48015872894767294178e-05,
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)
_PIO2_1 = 1.57079632673412561417e00
_PIO2_1T = 6.07710050650619224932e-11
_INVPIO2 = 6.36619772367581382433e-01


def _poly(z, coefs):
    p = coefs[-1]
    for c in coefs[-2::-1]:
        p = p * z + c
    return p


def sincos64(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(sin x, cos x) of float64 x in arithmetic (fdlibm's kernels after a two-part reduction
    by pi/2), vectorised: XLA:CPU's float64 sin and cos are scalar library calls (~20 ns an
    element on a 2-core AMD EPYC, this ~2 ns). Within ~1 unit in the last place for |x| up to
    ~1e5 (the reduction is exact there to ~1e-21 absolute). For gradient-free values only (no
    custom derivative: its autodiff derivative is that of the polynomials)."""
    x = jnp.asarray(x, jnp.float64)
    n = jnp.round(x * _INVPIO2)
    y = (x - n * _PIO2_1) - n * _PIO2_1T
    z = y * y
    s = y + y * z * _poly(z, _SIN_S)
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z * z * _poly(z, _COS_C))
    q = n.astype(jnp.int32) & 3
    sin = jnp.where(q == 0, s, jnp.where(q == 1, c, jnp.where(q == 2, -s, -c)))
    cos = jnp.where(q == 0, c, jnp.where(q == 1, -s, jnp.where(q == 2, -c, s)))
    return sin, cos


def asin64(x: jax.Array) -> jax.Array:
    """arcsin of float64 x in [-1, 1] as `atan2_fusible`(x, sqrt((1 - x)(1 + x))), vectorised
    (XLA:CPU's float64 asin is a scalar library call); a few units in the last place. For
    gradient-free values only (see `sincos64`)."""
    return atan2_fusible(x, jnp.sqrt(jnp.maximum((1.0 - x) * (1.0 + x), 0.0)))


@jax.custom_jvp
def atan2_fusible(y: jax.Array, x: jax.Array) -> jax.Array:
    """`atan2` (same range, signs, accuracy class and closed-form derivative) written so that
    XLA fuses it into ONE elementwise loop with its neighbours: its one division is a reciprocal
    used once (``u = num * (1 / den)``; XLA does not fuse an expensive op, such as a divide,
    into a consumer that reads it more than once, so `atan2`'s ``u = num / den``, read by the
    polynomial several times, cuts a kernel into several loops that each re-read their inputs).
    The extra rounding of the reciprocal costs about one unit in the last place: max |error|
    ~5e-16 rad in float64, ~3e-7 rad in float32 (tests/test_kernel_cylinder.py).

    Args:
        y, x: arrays of one floating dtype (broadcastable).

    Returns:
        The angle of (x, y), rad, in (-pi, pi].
    """
    y, x = jnp.asarray(y), jnp.asarray(x)
    dtype = jnp.result_type(y, x)
    ax, ay = jnp.abs(x), jnp.abs(y)
    swap = ay > ax
    num = jnp.minimum(ax, ay)
    den = jnp.maximum(ax, ay)
    f64 = dtype == jnp.float64
    big = num > (0.66 if f64 else 0.41421356237309503) * den
    inv = 1.0 / jnp.where(big, num + den, jnp.where(den > 0, den, 1.0))
    u = jnp.where(big, num - den, num) * inv
    z = u * u
    if f64:
        p = _ATAN_P64[0]
        for c in _ATAN_P64[1:]:
            p = p * z + c
        q = z + _ATAN_Q64[0]
        for c in _ATAN_Q64[1:]:
            q = q * z + c
        r = u + u * (z * p * (1.0 / q))
        r = jnp.where(big, (0.25 * math.pi + _PIO4_LO) + r, r)
        r = jnp.where(swap, (0.5 * math.pi - r) + _PIO2_LO, r)
        r = jnp.where(x < 0, (math.pi - r) + 2.0 * _PIO2_LO, r)
    else:
        p = _ATAN_P32[0]
        for c in _ATAN_P32[1:]:
            p = p * z + c
        r = u + u * (z * p)
        r = jnp.where(big, np.float32(0.25 * math.pi) + r, r)
        r = jnp.where(swap, np.float32(0.5 * math.pi) - r, r)
        r = jnp.where(x < 0, np.float32(math.pi) - r, r)
    return jnp.where(jnp.signbit(y), -r, r).astype(dtype)


@atan2_fusible.defjvp
def _atan2_fusible_jvp(primals, tangents):
    y, x = primals
    dy, dx = tangents
    inv_r2 = 1.0 / (x * x + y * y)
    return atan2_fusible(y, x), (x * dy - y * dx) * inv_r2
