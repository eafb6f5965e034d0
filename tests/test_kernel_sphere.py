"""The sphere wrap kernel (wrapjax/_src/kernels/sphere.py) against MuJoCo, a NumPy reference
written from the geometry, finite differences and properties."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference_wrap_numpy as ref

from wrapjax._src.kernels import sphere as sph
from wrapjax._src.kernels.surface import SURFACE_KERNELS, WrapSegmentState, initial_state

R = 0.7
N_MUJOCO = 2000
TWO_PI = 2.0 * np.pi


def _points(rng, n, lo, hi):
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * rng.uniform(lo, hi, n)[:, None]


def _state(side, angle):
    side = jnp.asarray(side, jnp.int32)
    return WrapSegmentState(
        side, jnp.zeros_like(side), jnp.asarray(angle, jnp.float64), jnp.ones(side.shape, bool)
    )


def test_dispatch_table():
    assert SURFACE_KERNELS["sphere"] is sph


@pytest.mark.parametrize("with_sidesite", [False, True])
def test_matches_mujoco(with_sidesite):
    """Wrap decision, side (through the length), length and wrap points equal MuJoCo's."""
    pytest.importorskip("mujoco")
    rng = np.random.default_rng(21 + with_sidesite)
    p0 = _points(rng, N_MUJOCO, 1.001 * R, 3.0)
    p1 = _points(rng, N_MUJOCO, 1.001 * R, 3.0)
    side = _points(rng, N_MUJOCO, 1.1 * R, 3.0) if with_sidesite else None
    length, wraps, pts = ref.mujoco_segments("sphere", p0, p1, R, side)
    st = sph.memoryless_state(p0, p1, R, side)
    pa = sph.path(p0, p1, R, st)
    np.testing.assert_array_equal(np.asarray(st.side) != 0, wraps)
    assert 0.15 < wraps.mean() < 0.85
    if with_sidesite:
        assert np.any(np.asarray(st.side) == -1)  # the longer way is exercised
    rel = np.abs(np.asarray(pa.length) - length) / length
    assert rel.max() < 1e-9
    np.testing.assert_allclose(np.asarray(pa.tangent0)[wraps], pts[wraps, 0], atol=1e-9 * R)
    np.testing.assert_allclose(np.asarray(pa.tangent1)[wraps], pts[wraps, 1], atol=1e-9 * R)
    assert np.all(np.asarray(st.turns) == 0)
    assert np.all(np.asarray(pa.valid))


def test_memoryless_is_shortest_without_sidesite():
    rng = np.random.default_rng(3)
    p0 = _points(rng, 300, 1.01 * R, 3.0)
    p1 = _points(rng, 300, 1.01 * R, 3.0)
    st = sph.memoryless_state(p0, p1, R)
    for i in range(300):
        cuts = ref.sphere_segment_cuts(p0[i], p1[i], R)
        assert int(st.side[i]) == (1 if cuts else 0)
        if cuts:
            lp = ref.sphere_reference(p0[i], p1[i], R, +1)["length"]
            lm = ref.sphere_reference(p0[i], p1[i], R, -1)["length"]
            assert lp <= lm


def test_path_matches_reference_both_sides():
    rng = np.random.default_rng(4)
    n = 200
    p0 = _points(rng, n, 1.0001 * R, 3.0)
    p1 = _points(rng, n, 1.0001 * R, 3.0)
    side = rng.choice([-1, 1], n)
    refs = [ref.sphere_reference(p0[i], p1[i], R, side[i], 3000) for i in range(n)]
    pa = sph.path(p0, p1, R, _state(side, [q["angle"] for q in refs]))
    for i, q in enumerate(refs):
        assert abs(float(pa.length[i]) - q["length"]) < 1e-12 * q["length"]
        assert abs(float(pa.angle[i]) - q["angle"]) < 1e-11
        np.testing.assert_allclose(np.asarray(pa.tangent0[i]), q["T0"], atol=1e-11)
        np.testing.assert_allclose(np.asarray(pa.tangent1[i]), q["T1"], atol=1e-11)
        # the sampled great-circle arc (step <= 2 pi / 3000): relative chord error ~ 1e-7
        poly = ref.polyline_length(q["polyline"])
        assert abs(poly - q["length"]) < 1e-6 * q["length"]
    assert np.all(np.asarray(pa.length) >= np.linalg.norm(p1 - p0, axis=1) - 1e-12)


def test_gradient_finite_differences():
    rng = np.random.default_rng(5)
    n = 60
    p0 = _points(rng, n, 1.2 * R, 3.0)
    p1 = _points(rng, n, 1.2 * R, 3.0)
    side = rng.choice([-1, 1], n)
    st = _state(side, [ref.sphere_reference(p0[i], p1[i], R, side[i])["angle"] for i in range(n)])
    rad = np.full(n, R)

    def f(a, b, r):
        return sph.path(a, b, r, st).length

    g0, g1, gr = jax.grad(lambda a, b, r: jnp.sum(f(a, b, r)), argnums=(0, 1, 2))(p0, p1, rad)
    h = 1e-6
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        fd0 = (f(p0 + e, p1, rad) - f(p0 - e, p1, rad)) / (2 * h)
        fd1 = (f(p0, p1 + e, rad) - f(p0, p1 - e, rad)) / (2 * h)
        np.testing.assert_allclose(np.asarray(g0[:, j]), np.asarray(fd0), atol=1e-7)
        np.testing.assert_allclose(np.asarray(g1[:, j]), np.asarray(fd1), atol=1e-7)
    fdr = (f(p0, p1, rad + h) - f(p0, p1, rad - h)) / (2 * h)
    np.testing.assert_allclose(np.asarray(gr), np.asarray(fdr), atol=1e-7)


@jax.jit
def _carry(p0, p1s, max_step):
    def step(st, p1):
        tr = sph.transition(st, p0, p1, R, max_step)
        return tr.state, (tr.state, tr.ambiguous, sph.path(p0, p1, R, tr.state).length)

    return jax.lax.scan(step, initial_state(dtype=p1s.dtype), p1s)[1]


def test_continuity_over_the_back():
    """p1 goes round the sphere on a circle that passes near the point opposite p0: free ->
    wrapped (shortest way) -> free, length continuous (|dL| <= max |grad L| |dp|), flagged
    only where the plane of the path is nearly undetermined (points nearly opposite)."""
    p0 = np.array([1.5, 0.0, 0.0])
    ang = np.linspace(0.2, TWO_PI - 0.2, 3001)
    tilt = 0.02
    p1s = 1.6 * np.stack(
        [np.cos(ang), np.sin(ang) * np.cos(tilt), np.sin(ang) * np.sin(tilt)], axis=-1
    )
    max_step = 0.05
    states, ambiguous, lengths = _carry(jnp.asarray(p0), jnp.asarray(p1s), max_step)
    sides = np.asarray(states.side)
    ambiguous = np.asarray(ambiguous)
    lengths = np.asarray(lengths)
    assert sides[0] == 0 and sides[-1] == 0 and set(np.unique(sides)) == {0, 1}
    delta = np.arccos(np.clip(p1s @ p0 / (1.6 * 1.5), -1, 1))
    np.testing.assert_array_equal(ambiguous, (np.pi - delta < max_step) & (sides != 0))
    assert ambiguous.sum() > 0
    grad = jax.vmap(jax.grad(lambda b, st: sph.path(p0, b, R, st).length))(jnp.asarray(p1s), states)
    gmax = np.linalg.norm(np.asarray(grad), axis=1)
    dl = np.abs(np.diff(lengths))
    dp = np.linalg.norm(np.diff(p1s, axis=0), axis=1)
    assert np.all(dl <= np.maximum(gmax[1:], gmax[:-1]) * dp * 1.01 + 1e-12)
    assert np.all(np.asarray(states.turns) == 0)


def test_coarse_step_and_side_flip_are_ambiguous():
    p0 = np.array([1.5, 0.0, 0.0])
    a = 1.6 * np.array([np.cos(2.8), np.sin(2.8), 0.0])
    tr = sph.transition(initial_state(), p0, a, R, 0.05)  # entering at alpha ~ 0.5
    assert bool(tr.ambiguous) and not bool(tr.state.ok) and int(tr.state.side) == 1
    st = sph.memoryless_state(p0, a, R)
    b = 1.6 * np.array([np.cos(2.81), np.sin(2.81), 0.0])
    tr = sph.transition(st, p0, b, R, 0.05)
    assert not bool(tr.ambiguous) and bool(tr.state.ok)
    # a sidesite that picks the longer way: a side change while wrapped is flagged
    side = np.array([0.0, -2.0, 0.0])
    st_long = sph.memoryless_state(p0, a, R, side)
    assert int(st_long.side) == -1
    tr = sph.transition(st_long, p0, b, R, 0.05)
    assert bool(tr.ambiguous) and int(tr.state.side) == 1
    tr = sph.transition(st_long, p0, b, R, 0.05, sidesite=side)
    assert not bool(tr.ambiguous) and int(tr.state.side) == -1
    # a point inside keeps the previous state and is flagged
    tr = sph.transition(st, p0, np.array([0.1, 0.0, 0.0]), R, 0.05)
    assert bool(tr.ambiguous) and int(tr.state.side) == int(st.side)


def test_invariance_under_rotation():
    rng = np.random.default_rng(6)
    p0 = _points(rng, 100, 1.01 * R, 3.0)
    p1 = _points(rng, 100, 1.01 * R, 3.0)
    side = _points(rng, 100, 1.1 * R, 3.0)
    st = sph.memoryless_state(p0, p1, R, side)
    pa = sph.path(p0, p1, R, st)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.linalg.det(q))
    st2 = sph.memoryless_state(p0 @ q.T, p1 @ q.T, R, side @ q.T)
    np.testing.assert_array_equal(np.asarray(st2.side), np.asarray(st.side))
    pb = sph.path(p0 @ q.T, p1 @ q.T, R, st2)
    np.testing.assert_allclose(np.asarray(pb.length), np.asarray(pa.length), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(pb.tangent0), np.asarray(pa.tangent0) @ q.T, atol=1e-12)
    np.testing.assert_allclose(np.asarray(pb.tangent1), np.asarray(pa.tangent1) @ q.T, atol=1e-12)


def test_vmap_equals_loop_and_jit():
    rng = np.random.default_rng(7)
    p0 = _points(rng, 20, 1.01 * R, 3.0)
    p1 = _points(rng, 20, 1.01 * R, 3.0)
    prev = sph.memoryless_state(p0[::-1], p1[::-1], R)
    tr_v = jax.jit(jax.vmap(lambda s, a, b: sph.transition(s, a, b, R, 0.5)))(prev, p0, p1)
    pa_v = jax.jit(jax.vmap(lambda a, b, s: sph.path(a, b, R, s)))(p0, p1, tr_v.state)
    for i in range(20):
        prev_i = jax.tree.map(lambda x, i=i: x[i], prev)
        tr = sph.transition(prev_i, p0[i], p1[i], R, 0.5)
        assert int(tr.state.side) == int(tr_v.state.side[i])
        assert bool(tr.ambiguous) == bool(tr_v.ambiguous[i])
        assert (
            abs(float(sph.path(p0[i], p1[i], R, tr.state).length) - float(pa_v.length[i])) < 1e-13
        )


def _finite_everything(p0, p1, st):
    def f(a, b, r):
        return sph.path(a, b, r, st).length

    val = sph.path(p0, p1, R, st)
    grads = jax.grad(f, argnums=(0, 1, 2))(jnp.asarray(p0), jnp.asarray(p1), R)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(val) + list(grads))
    return val


def test_limits_no_nan():
    # a point exactly on the surface
    p0 = np.array([0.0, R, 0.0])
    p1 = np.array([0.3, -2.0, 0.5])
    st = sph.memoryless_state(p0, p1, R)
    val = _finite_everything(p0, p1, st)
    assert bool(val.valid) and int(st.side) == 1
    q = ref.sphere_reference(p0, p1, R, 1)
    assert abs(float(val.length) - q["length"]) < 1e-12
    np.testing.assert_allclose(np.asarray(val.tangent0), p0, atol=1e-12)
    # collinear with the centre, same side: straight
    p0 = np.array([1.0, 0.5, 0.2])
    st = sph.memoryless_state(p0, 2.0 * p0, R)
    val = _finite_everything(p0, 2.0 * p0, st)
    assert int(st.side) == 0 and abs(float(val.length) - np.linalg.norm(p0)) < 1e-14
    # collinear through the centre: wrapped over MuJoCo's fallback plane
    p1 = -1.5 * p0
    st = sph.memoryless_state(p0, p1, R)
    val = _finite_everything(p0, p1, st)
    n0, n1 = np.linalg.norm(p0), np.linalg.norm(p1)
    expect = (
        np.sqrt(n0**2 - R**2)
        + np.sqrt(n1**2 - R**2)
        + R * (np.pi - np.arccos(R / n0) - np.arccos(R / n1))
    )
    assert int(st.side) == 1 and abs(float(val.length) - expect) < 1e-12
    np.testing.assert_allclose(np.linalg.norm(np.asarray(val.tangent0)), R, rtol=1e-12)
    # zero arc: the straight segment tangent to the sphere
    p0 = np.array([R, 1.0, 0.0])
    p1 = np.array([R, -2.0, 0.0])
    val = _finite_everything(p0, p1, _state(1, 0.0))
    assert abs(float(val.angle)) < 1e-12
    assert abs(float(val.length) - 3.0) < 1e-12
    # a point at the centre: invalid, finite
    val = _finite_everything(np.zeros(3), p1, _state(1, 1.0))
    assert not bool(val.valid)
    assert not bool(sph.memoryless_state(np.zeros(3), p1, R).ok)


def test_float32():
    rng = np.random.default_rng(8)
    p0 = _points(rng, 50, 1.05 * R, 3.0)
    p1 = _points(rng, 50, 1.05 * R, 3.0)
    st64 = sph.memoryless_state(p0, p1, R)
    pa = sph.path(p0.astype(np.float32), p1.astype(np.float32), np.float32(R), st64)
    assert pa.length.dtype == jnp.float32
    ref64 = sph.path(p0, p1, R, st64).length
    np.testing.assert_allclose(np.asarray(pa.length), np.asarray(ref64), rtol=2e-6)


def test_sidesite_inside_is_refused():
    with pytest.raises(ValueError, match="sidesite"):
        sph.memoryless_state(np.array([2.0, 0, 0]), np.array([-2.0, 0, 0]), R, np.zeros(3))
