"""The arithmetic atan2 / acos of the link geometry, and the rollout's restructured scan.

atan2 and acos are checked against NumPy (float64, C library) on wide-range random inputs and
the special values (signed zeros, axes, the branch cut), with their derivatives against the
closed forms. The scan (lift of phi and flags computed before the loop) is checked against a
plain per-sample loop of `wrap_transition` with the hold-inside and certificate rules written
out, on trajectories that wrap, release, enter the cylinder and step too coarsely.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _cases import rodrigues

import wrapjax as wj
from wrapjax._src.kernels.link_wrap import lift_phi_jump, wrap_transition
from wrapjax._src.numerics import acos, atan2
from wrapjax._src.rollout import DEFAULT_MAX_STEP_RAD, step_bound
from wrapjax._src.state import cable_geometries

# Largest |error| accepted, rad: 2 units in the last place of pi (float64); float32: the
# Cephes atanf polynomial's ~2e-7 relative error plus the rounding of the reductions.
TOL = {np.float64: 2 * np.spacing(np.pi), np.float32: 4e-7}


def _inputs(rng, n, dtype):
    mag = 10.0 ** rng.uniform(-6, 6, (2, n))
    y, x = rng.normal(size=(2, n)) * mag
    special = np.array(
        [
            (0.0, -1.0), (-0.0, -1.0), (0.0, 1.0), (-0.0, 1.0), (1.0, 0.0), (-1.0, 0.0),
            (1.0, -0.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0), (3.0, 3.0),
            (1e-30, -1.0), (-1e-30, -1.0), (1.0, 1e-30), (0.66, 1.0), (0.41421356, 1.0),
            (2.0, 2.0 + 1e-9),
        ]
    )  # fmt: skip
    return (np.concatenate([y, special[:, 0]]).astype(dtype),
            np.concatenate([x, special[:, 1]]).astype(dtype))  # fmt: skip


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_atan2_matches_numpy(dtype):
    rng = np.random.default_rng(0)
    y, x = _inputs(rng, 200_000, dtype)
    got = np.asarray(jax.jit(atan2)(jnp.asarray(y), jnp.asarray(x)))
    assert got.dtype == dtype
    want = np.arctan2(y.astype(np.float64), x.astype(np.float64))
    err = np.abs(got.astype(np.float64) - want)
    assert err.max() <= TOL[dtype], (err.max(), y[err.argmax()], x[err.argmax()])
    # Same branch cut and signs: atan2(+-0, x < 0) = +-pi, the result in [-pi, pi].
    np.testing.assert_array_equal(np.signbit(got), np.signbit(want.astype(dtype)))
    assert np.all(np.abs(got) <= dtype(np.pi))


def test_atan2_special_values_exact():
    y = jnp.array([0.0, -0.0, 1.0, -1.0, 0.0, -0.0, 2.0])
    x = jnp.array([-1.0, -1.0, 0.0, 0.0, 1.0, 1.0, 2.0])
    got = np.asarray(atan2(y, x))
    want = np.arctan2(np.asarray(y), np.asarray(x))
    np.testing.assert_array_equal(got, want)  # pi, -pi, pi/2, -pi/2, 0, -0, pi/4 exactly


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_acos_matches_numpy(dtype):
    rng = np.random.default_rng(1)
    c = np.concatenate([rng.uniform(-1, 1, 100_000), [1.0, -1.0, 0.0, 1 - 1e-7, -1 + 1e-7]])
    c = c.astype(dtype)
    got = np.asarray(jax.jit(acos)(jnp.asarray(c)))
    assert got.dtype == dtype
    err = np.abs(got.astype(np.float64) - np.arccos(c.astype(np.float64)))
    assert err.max() <= 2 * TOL[dtype]
    assert got[-5] == 0.0 and abs(got[-4] - np.pi) <= TOL[dtype]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_lift_phi_is_bitwise_the_remainder_form(dtype):
    """`lift_phi_jump` (two selects) against ``phi_prev + remainder(phi - phi_prev + pi, 2 pi)
    - pi`` computed by NumPy (C fmod) in the same precision: the same bits, on random angles
    and on every pair of the special angles (+-pi, +-0, the neighbours of +-pi, +-pi/2); the
    jump is ``round((lifted - phi) / 2 pi)``."""
    rng = np.random.default_rng(5)
    pi = dtype(np.pi)
    special = np.array([-pi, pi, 0.0, -0.0, np.nextafter(pi, 0), np.nextafter(-pi, 0)], dtype)
    special = np.concatenate([special, special / 2])
    phi = np.concatenate(
        [rng.uniform(-np.pi, np.pi, 200_000).astype(dtype), np.repeat(special, 12)]
    )
    prev = np.concatenate([rng.uniform(-np.pi, np.pi, 200_000).astype(dtype), np.tile(special, 12)])
    lifted, jump = jax.jit(lift_phi_jump)(phi, prev)
    lifted, jump = np.asarray(lifted), np.asarray(jump)
    two_pi = dtype(2 * np.pi)
    expected = prev + np.remainder(phi - prev + pi, two_pi) - pi
    assert lifted.dtype == dtype
    np.testing.assert_array_equal(lifted.view(np.uint8), expected.view(np.uint8))
    np.testing.assert_array_equal(jump, np.round((expected - phi) / two_pi).astype(np.int32))
    assert set(np.unique(jump)) == {-1, 0, 1}


def test_atan2_gradient_is_the_closed_form():
    """d atan2 / dy = x / r^2, d / dx = -y / r^2 (autodiff through the approximation)."""
    rng = np.random.default_rng(2)
    y, x = rng.normal(size=(2, 2000)) * 10.0 ** rng.uniform(-2, 2, (2, 2000))
    gy, gx = jax.vmap(jax.grad(atan2, argnums=(0, 1)))(jnp.asarray(y), jnp.asarray(x))
    r2 = x * x + y * y
    np.testing.assert_allclose(np.asarray(gy), x / r2, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(gx), -y / r2, rtol=1e-12)


@pytest.mark.compile_budget(80)  # eager grad at each axis point
def test_atan2_gradient_on_the_axes():
    """Where y or x is exactly 0 (a base point on the x_i axis, as in the paper's Table 4 pose)
    the derivative is still the closed form, in both modes."""
    y = jnp.array([0.0, 0.0, 2.0, -2.0, -0.0])
    x = jnp.array([39.0, -39.0, 0.0, 0.0, 5.0])
    gy, gx = jax.vmap(jax.grad(atan2, argnums=(0, 1)))(y, x)
    r2 = np.asarray(x * x + y * y)
    np.testing.assert_allclose(np.asarray(gy), np.asarray(x) / r2, rtol=1e-15)
    np.testing.assert_allclose(np.asarray(gx), -np.asarray(y) / r2, rtol=1e-15)
    _, jv = jax.jvp(atan2, (y, x), (jnp.ones(5), jnp.ones(5)))
    np.testing.assert_allclose(np.asarray(jv), np.asarray(x - y) / r2, rtol=1e-15)


def _loop_reference(robot, R, s0, max_step_rad):
    """States per sample by a plain loop: `wrap_transition` from the previous state and phi,
    held (and lost) where the base point is inside, `ok` also lost on an uncertified step."""
    g = jax.tree_util.tree_map(np.asarray, cable_geometries(robot, jnp.asarray(R)))
    b = jax.tree_util.tree_map(np.asarray, step_bound(robot, jnp.asarray(R), cable_geometries(
        robot, jnp.asarray(R))))  # fmt: skip
    lam, n, w, ok = (np.asarray(v) for v in s0)
    rows = []
    for t in range(R.shape[0]):
        phi_prev = g.phi[max(t - 1, 0)]
        tr = wrap_transition(jnp.asarray(lam), jnp.asarray(w), jnp.asarray(g.phi[t]),
                             jnp.asarray(g.beta[t]), max_step_rad,
                             phi_prev=jnp.asarray(phi_prev))  # fmt: skip
        out = g.outside[t]
        cert = np.where(lam != 0, b.exists[t] & (b.wrap_rad[t] < math.pi),
                        b.exists[t] & (b.phi_rad[t] < math.pi))  # fmt: skip
        ok = ok & out & cert & ~np.asarray(tr.ambiguous)
        lam = np.where(out, np.asarray(tr.lam), lam)
        n = np.where(out, np.asarray(tr.n), n)
        w = np.where(out, np.asarray(tr.w), w)
        rows.append((lam.copy(), n.copy(), w.copy(), ok.copy()))
    return [np.stack(c) for c in zip(*rows, strict=True)]


@pytest.mark.parametrize(
    "case",
    [
        pytest.param("paper_spin", marks=pytest.mark.slow),
        pytest.param("into_cylinder", marks=pytest.mark.slow),
        pytest.param("coarse", marks=pytest.mark.slow),
    ],
)
def test_scan_equals_plain_loop(case):
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state(robot)
    if case == "paper_spin":  # wraps, releases, rewraps (Table 5), 3 deg steps
        R = np.asarray(wj.paper_trajectory("z", step_deg=3.0)[1])
    elif case == "into_cylinder":  # the link axis turned onto cable 1's base point and back
        ang = np.concatenate([np.linspace(0, math.pi / 2, 46), np.linspace(math.pi / 2, 0, 46)])
        R = np.stack([rodrigues([0, 1, 0], x) for x in ang])
    else:  # steps of 40 to 80 deg about a tilted axis: uncertified and ambiguous steps
        rng = np.random.default_rng(3)
        R = np.stack([rodrigues([0.3, 0.2, 1.0], x) for x in np.cumsum(rng.uniform(0.7, 1.4, 30))])
    _, out = jax.jit(wj.rollout)(robot, R, s0)
    lam, n, w, ok = _loop_reference(robot, R, s0, DEFAULT_MAX_STEP_RAD)
    np.testing.assert_array_equal(np.asarray(out.lam), lam)
    np.testing.assert_array_equal(np.asarray(out.n), n)
    g = cable_geometries(robot, jnp.asarray(R))
    # The output angle is re-evaluated from the geometry (stand-in values inside the cylinder).
    inside = ~np.asarray(g.outside)
    np.testing.assert_allclose(
        np.where(inside, 0.0, np.asarray(out.wrap_angle)),
        np.where(inside | (lam == 0), 0.0, w),
        atol=1e-12,
    )
    np.testing.assert_array_equal(np.asarray(out.valid), ok & np.asarray(g.outside))
    if case != "paper_spin":  # the cases exercise the flags
        assert not ok.all()
    else:
        assert ok.all() and np.unique(lam[:, 2]).tolist() == [-1, 0, 1]  # +1, free, -1
