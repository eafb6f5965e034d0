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

# These tests call the kernel eagerly (op by op, as a user's NumPy-style code would): each
# op is one small XLA program, so they compile more, and faster, than a jitted test.
pytestmark = pytest.mark.compile_budget(120)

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


def _rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _length(a, b, s):
    return sph.path(a, b, R, s).length


# One trajectory length for the single-segment carries (one compilation).
T_CARRY = 1000


@jax.jit
def _carry(p0s, p1s, state0, max_step):
    """The rollout's recurrence for one segment: sample t from the state after sample t - 1 with
    the previous points (sample 0: from `state0` at the first points, a zero step). Returns the
    states, ambiguous flags, lengths and length gradients w.r.t. p0 and p1 at every sample."""
    prev0 = jnp.concatenate([p0s[:1], p0s[:-1]])
    prev1 = jnp.concatenate([p1s[:1], p1s[:-1]])

    def step(st, x):
        a, b, qa, qb = x
        tr = sph.transition(st, a, b, R, max_step, prev_p0=qa, prev_p1=qb)
        return tr.state, (tr.state, tr.ambiguous)

    _, (states, amb) = jax.lax.scan(step, state0, (p0s, p1s, prev0, prev1))
    lengths = jax.vmap(_length)(p0s, p1s, states)
    g0, g1 = jax.vmap(jax.grad(_length, argnums=(0, 1)))(p0s, p1s, states)
    return states, amb, lengths, g0, g1


_carry_batch = jax.jit(jax.vmap(_carry, in_axes=(0, 0, 0, None)))


def _step_checks(p0s, p1s, lengths, g0, g1):
    """Per step (..., T - 1): whether |dL| <= |grad_0 L| |dp0| + |grad_1 L| |dp1| + round-off
    (the larger gradient of the two samples), the trapezoid-rule error of dL, and the step."""
    dp0 = np.diff(p0s, axis=-2)
    dp1 = np.diff(p1s, axis=-2)
    n0 = np.linalg.norm(g0, axis=-1)
    n1 = np.linalg.norm(g1, axis=-1)
    s0 = np.linalg.norm(dp0, axis=-1)
    s1 = np.linalg.norm(dp1, axis=-1)
    bound = np.maximum(n0[..., 1:], n0[..., :-1]) * s0 + np.maximum(n1[..., 1:], n1[..., :-1]) * s1
    dl = np.diff(lengths, axis=-1)
    lip = np.abs(dl) <= bound * (1.0 + 1e-9) + 1e-12
    trap = 0.5 * np.sum((g0[..., 1:, :] + g0[..., :-1, :]) * dp0, axis=-1)
    trap = trap + 0.5 * np.sum((g1[..., 1:, :] + g1[..., :-1, :]) * dp1, axis=-1)
    return lip, np.abs(dl - trap), s0 + s1


@pytest.mark.slow
def test_sidesite_crossing_while_wrapped_does_not_snap():
    """The tendon helper's report: wrapped the longer way at 2.3 - 2.6 rad (MuJoCo's sidesite
    side), the sidesite's projection into the plane of the path passes the centre and MuJoCo's
    choice drops to straight in one dense step (a length jump of 1.6). The carried state keeps
    the longer way: the length moves by at most |grad L| |dp| per step, equals MuJoCo's where
    MuJoCo's side is the carried one, and nothing is flagged."""
    pytest.importorskip("mujoco")
    T = T_CARRY
    th = np.linspace(1.8, 2.0, T)
    phi = np.linspace(0.3, np.pi - 0.3, T)
    q = _rotation(np.random.default_rng(40))
    p0 = np.stack([1.2 + 0.05 * np.sin(3 * th), 0.02 * np.cos(5 * th), 0.0 * th], -1) @ q.T
    p1 = 1.3 * np.stack([np.cos(th), np.sin(th), 0.0 * th], -1) @ q.T
    side = 1.5 * np.stack([0.0 * phi, -np.cos(phi), np.sin(phi)], -1) @ q.T
    L_mj, wraps_mj, _ = ref.mujoco_segments("sphere", p0, p1, R, side)
    mem = sph.memoryless_state(p0, p1, R, side)
    st0 = jax.tree.map(lambda x: x[0], mem)
    assert int(st0.side) == -1 and 2.3 < float(st0.angle) < 2.6
    states, amb, lengths, g0, g1 = _carry(jnp.asarray(p0), jnp.asarray(p1), st0, 0.05)
    lengths = np.asarray(lengths)
    assert not np.any(np.asarray(amb)) and np.all(np.asarray(states.ok))
    assert np.all(np.asarray(states.side) == -1) and np.all(np.asarray(states.angle) < np.pi)
    lip, trap, step = _step_checks(p0, p1, lengths, np.asarray(g0), np.asarray(g1))
    assert np.all(lip)
    assert np.all(trap <= 2.0 * step**2)
    # MuJoCo's choice jumps exactly once (to straight); the carried one never does.
    dl_mj = np.abs(np.diff(L_mj))
    jumps_mj = dl_mj > 10.0 * step
    assert jumps_mj.sum() == 1 and dl_mj.max() > 1.5
    i = int(np.argmax(jumps_mj))
    assert wraps_mj[i] and not wraps_mj[i + 1]
    same = np.asarray(mem.side) == np.asarray(states.side)
    assert same.sum() == i + 1  # MuJoCo's side is the carried one up to the jump
    np.testing.assert_allclose(lengths[same], L_mj[same], rtol=1e-12, atol=0)


def _smooth_points(rng, n, T, lo, hi):
    """(n, T, 3) smooth closed curves outside the ball |p| = lo: the direction goes once or
    twice round a random great circle with a wobble out of its plane, the distance oscillates
    in [lo, hi]."""
    t = np.linspace(0.0, TWO_PI, T)[None, :, None]
    e = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n)])[:, None]
    w = rng.integers(1, 3, size=(n, 1, 1))
    ph = rng.uniform(0, TWO_PI, (n, 3, 1, 1))
    u = np.cos(w * t + ph[:, 0]) * e[..., 0] + np.sin(w * t + ph[:, 0]) * e[..., 1]
    u = u + 0.4 * np.sin(3 * t + ph[:, 1]) * e[..., 2]
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    rho = lo + (hi - lo) * (0.5 + 0.5 * np.sin(t + ph[:, 2]))
    return u * rho


def _mujoco_lengths(p0, p1, side, chunk=2000):
    """MuJoCo's lengths of the segments p0[i] -> sphere -> p1[i] (sidesite side[i]), from models
    of `chunk` tendons (MuJoCo's compile time grows faster than linearly with their number)."""
    parts = [
        ref.mujoco_segments("sphere", p0[i : i + chunk], p1[i : i + chunk], R, side[i : i + chunk])
        for i in range(0, len(p0), chunk)
    ]
    return np.concatenate([q[0] for q in parts])


@pytest.mark.slow
def test_dense_random_motions_carry_without_snapping():
    """32 smooth random motions of p0 and p1 (1000 samples each), a random sidesite picking the
    initial state: the carried length never jumps, equals MuJoCo's where MuJoCo's side is the
    carried one, and MuJoCo's choice snaps at steps where the carried one does not. The only
    flags are slips of a longer-way wrap past pi."""
    pytest.importorskip("mujoco")
    rng = np.random.default_rng(41)
    n, T = 32, 1000
    p0 = _smooth_points(rng, n, T, 1.05 * R, 3.0)
    p1 = _smooth_points(rng, n, T, 1.05 * R, 3.0)
    side = np.repeat(_points(rng, n, 1.1 * R, 3.0)[:, None], T, axis=1)
    mem = sph.memoryless_state(p0, p1, R, side)
    st0 = jax.tree.map(lambda x: x[:, 0], mem)
    states, amb, lengths, g0, g1 = _carry_batch(jnp.asarray(p0), jnp.asarray(p1), st0, 0.1)
    sides, angles = np.asarray(states.side), np.asarray(states.angle)
    amb, lengths, g0, g1 = (np.asarray(x) for x in (amb, lengths, g0, g1))
    # the length of a taut path moves by the unit tangents: |grad_0 L| = |grad_1 L| = 1
    np.testing.assert_allclose(np.linalg.norm(g0, axis=-1), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(g1, axis=-1), 1.0, atol=1e-9)
    # every flag is a slip (a longer-way wrap whose arc reaches pi goes the shortest way) or a
    # step whose ends are within 2 sigma of collinear (the plane can turn by O(1) in it)
    prev_side, prev_angle = sides[:, :-1], angles[:, :-1]
    flagged = amb[:, 1:]
    beyond = (np.asarray(st0.side) == -1) & (np.asarray(st0.angle) > np.pi)
    np.testing.assert_array_equal(amb[:, 0], beyond)  # MuJoCo's initial arcs beyond pi slip
    slip = (prev_side == -1) & (prev_angle > np.pi - 0.1) & (sides[:, 1:] != -1)
    sin = np.linalg.norm(np.cross(p0, p1), axis=-1)
    sin /= np.linalg.norm(p0, axis=-1) * np.linalg.norm(p1, axis=-1)
    rel = np.linalg.norm(np.diff(p0, axis=1), axis=-1) / np.linalg.norm(p0[:, 1:], axis=-1)
    rel += np.linalg.norm(np.diff(p1, axis=1), axis=-1) / np.linalg.norm(p1[:, 1:], axis=-1)
    plane = np.minimum(sin[:, 1:], sin[:, :-1]) <= 2.2 * rel
    assert np.all((slip | plane)[flagged])
    assert np.sum(flagged & slip) >= 3 and np.sum(flagged & ~slip) <= 3
    lip, trap, step = _step_checks(p0, p1, lengths, g0, g1)
    assert np.all(lip[~flagged])
    assert np.all(trap[~flagged] <= 2.0 * step[~flagged] ** 2)  # measured max 0.12
    # entries, releases and both sides are exercised
    change = sides[:, 1:] != sides[:, :-1]
    assert np.sum(change & (prev_side == 0)) >= 10 and np.sum(change & (prev_side == 1)) >= 10
    assert np.sum(sides == -1) > 100
    # where MuJoCo's side is the carried one: the lengths are MuJoCo's (and the angles its own)
    L_mj = _mujoco_lengths(p0.reshape(-1, 3), p1.reshape(-1, 3), side.reshape(-1, 3))
    L_mj = L_mj.reshape(n, T)
    same = np.asarray(mem.side) == sides
    assert same.mean() > 0.5
    np.testing.assert_allclose(lengths[same], L_mj[same], rtol=1e-12, atol=0)
    np.testing.assert_allclose(angles[same], np.asarray(mem.angle)[same], rtol=0, atol=1e-12)
    # MuJoCo's choice snaps (|dL| beyond |dp0| + |dp1|) where the carried one is continuous
    snap_mj = np.abs(np.diff(L_mj, axis=-1)) > step * (1.0 + 1e-9) + 1e-12
    n_snap = int(np.sum(snap_mj & lip & ~flagged))
    assert n_snap >= 10, n_snap
    assert np.sum(snap_mj & ~lip) == 0


@pytest.mark.compile_budget(120)  # eager calls (one small program per op): the kernel
def test_default_max_step_does_not_flag_a_distant_wrap():
    """Points 10 radii away on nearly opposite sides (Delta = 3.0 rad): the wrap (alpha = 3.0 -
    2 acos(0.1) = 0.0588 rad) is not ambiguous at its first sample with the default pi / 2 (the
    former rule flagged every wrap with pi - Delta < max_step_rad), nor along a dense motion
    that passes within 0.02 rad of the antipode."""
    p0 = 10 * R * np.array([1.0, 0.0, 0.0])
    p1 = 10 * R * np.array([np.cos(3.0), np.sin(3.0), 0.0])
    st = sph.memoryless_state(p0, p1, R)
    assert int(st.side) == 1
    assert abs(float(st.angle) - (3.0 - 2 * np.arccos(0.1))) < 1e-13
    for kw in ({}, {"prev_p0": p0, "prev_p1": p1}):
        tr = sph.transition(st, p0, p1, R, 0.5 * np.pi, **kw)
        assert not bool(tr.ambiguous) and bool(tr.state.ok) and int(tr.state.side) == 1
        assert abs(float(tr.state.angle) - float(st.angle)) < 1e-15
    # p1 sweeps past the antipode of p0 at 0.02 rad, 1000 samples
    y = np.linspace(-0.15, 0.15, T_CARRY)
    p1s = 10 * R * np.stack([-np.ones_like(y), y, 0.02 + 0.0 * y], -1)
    p1s /= np.linalg.norm(p1s, axis=-1, keepdims=True) / (10 * R)
    p0s = np.repeat(p0[None], len(y), 0)
    st0 = sph.memoryless_state(p0s[0], p1s[0], R)
    states, amb, lengths, g0, g1 = _carry(jnp.asarray(p0s), jnp.asarray(p1s), st0, 0.5 * np.pi)
    assert not np.any(np.asarray(amb))
    assert np.all(np.asarray(states.side) == 1)
    lip, _, _ = _step_checks(p0s, p1s, np.asarray(lengths), np.asarray(g0), np.asarray(g1))
    assert np.all(lip)
    # the carried path is the shortest one here (MuJoCo's own, no sidesite)
    mem = sph.memoryless_state(p0s, p1s, R)
    np.testing.assert_array_equal(np.asarray(mem.side), np.asarray(states.side))


def test_entry_release_and_slip_beyond_pi():
    """Hand-derived on the plane z = 0 (p0 = (1.2, 0, 0), p1 = 1.3 (cos th, sin th, 0), so the
    tangent half-angles sum to G = acos(0.7 / 1.2) + acos(0.7 / 1.3)): the straight segment
    starts cutting at th = G (entry, side +1 from alpha = th - G), is released where th < G;
    the longer way (side -1, alpha = 2 pi - th - G) is held down to th = pi - G, where its arc
    reaches pi, then slips: straight (th < G), flagged."""
    big_g = np.arccos(0.7 / 1.2) + np.arccos(0.7 / 1.3)
    p0 = np.array([1.2, 0.0, 0.0])

    def pts(th):
        th = np.asarray(th)
        return (
            np.repeat(p0[None], th.size, 0),
            1.3 * np.stack([np.cos(th), np.sin(th), 0.0 * th], -1),
        )

    th = np.linspace(big_g - 0.1, big_g + 0.1, T_CARRY)
    a, b = pts(th)
    states, amb, _, _, _ = _carry(jnp.asarray(a), jnp.asarray(b), initial_state(), 0.05)
    sides, angles = np.asarray(states.side), np.asarray(states.angle)
    np.testing.assert_array_equal(sides, np.where(th > big_g, 1, 0))
    np.testing.assert_allclose(angles, np.maximum(th - big_g, 0.0), atol=1e-13)
    assert not np.any(np.asarray(amb))
    a, b = pts(th[::-1])
    states, amb, _, _, _ = _carry(jnp.asarray(a), jnp.asarray(b), states_last(states), 0.05)
    np.testing.assert_array_equal(np.asarray(states.side), np.where(th[::-1] > big_g, 1, 0))
    assert not np.any(np.asarray(amb))
    # the longer way from th = 1.5 down to th = 1.0: held to pi - G = 1.1894, then slips
    th = np.linspace(1.5, 1.0, T_CARRY)
    a, b = pts(th)
    st0 = _state(-1, TWO_PI - 1.5 - big_g)
    states, amb, _, _, _ = _carry(jnp.asarray(a), jnp.asarray(b), st0, 0.05)
    sides, angles, amb = np.asarray(states.side), np.asarray(states.angle), np.asarray(amb)
    held = TWO_PI - th - big_g <= np.pi
    np.testing.assert_array_equal(sides, np.where(held, -1, 0))
    np.testing.assert_allclose(angles[held], TWO_PI - th[held] - big_g, atol=1e-13)
    k = int(np.argmin(held))
    np.testing.assert_array_equal(np.nonzero(amb)[0], [k])
    np.testing.assert_array_equal(np.asarray(states.ok), np.arange(len(th)) < k)
    # a longer-way state already beyond pi (MuJoCo's sidesite can choose one) slips at once
    a, b = pts(np.array([1.0]))
    tr = sph.transition(_state(-1, TWO_PI - 1.0 - big_g), a[0], b[0], R, 0.05)
    assert bool(tr.ambiguous) and int(tr.state.side) == 0


def states_last(states):
    return jax.tree.map(lambda x: x[-1], states)


def test_plane_flag_is_measured_on_the_step():
    """p1 passes the antipode of p0 sideways at 0.01 rad: in dense steps (1e-4 rad) the plane
    of the path turns by ~0.01 rad per step, the side is kept about n and nothing is flagged,
    while the oriented normal swings by ~pi over the pass; one coarse step across the same
    pass (0.1 rad) turns the normal by ~2.9 rad with both ends within 2 sigma of collinear:
    ambiguous, the orientation the nearest (the side flips about n). Without the previous points
    the step is taken as the straight-line interpolation (side kept about n), not flagged."""
    p0 = np.array([1.5, 0.0, 0.0])

    def p1_at(y):
        v = np.stack([-np.ones_like(y), y, 0.01 + 0.0 * y], -1)
        return 1.6 * v / np.linalg.norm(v, axis=-1, keepdims=True)

    y = np.linspace(-0.05, 0.05, T_CARRY)
    p1s = p1_at(y)
    p0s = np.repeat(p0[None], len(y), 0)
    st0 = sph.memoryless_state(p0, p1s[0], R)
    states, amb, lengths, g0, g1 = _carry(jnp.asarray(p0s), jnp.asarray(p1s), st0, 0.05)
    assert not np.any(np.asarray(amb)) and np.all(np.asarray(states.side) == 1)
    nrm = np.cross(p0s, p1s)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    assert nrm[0] @ nrm[-1] < -0.9  # the plane turned by more than 2.6 rad in all
    assert np.all(np.sum(nrm[1:] * nrm[:-1], -1) > np.cos(0.02))  # ... by < 0.02 rad a step
    lip, _, _ = _step_checks(p0s, p1s, np.asarray(lengths), np.asarray(g0), np.asarray(g1))
    assert np.all(lip)
    a, b = p1_at(np.array([-0.05, 0.05]))
    tr = sph.transition(st0, p0, b, R, 0.5 * np.pi, prev_p0=p0, prev_p1=a)
    assert bool(tr.ambiguous) and not bool(tr.state.ok) and int(tr.state.side) == -1
    q = ref.sphere_reference(p0, b, R, -1)
    assert abs(float(tr.state.angle) - q["angle"]) < 1e-12
    tr = sph.transition(st0, p0, b, R, 0.5 * np.pi)
    assert not bool(tr.ambiguous) and int(tr.state.side) == 1


@pytest.mark.compile_budget(80)  # the kernel run eagerly, op by op, against NumPy
def test_transition_matches_numpy_reference():
    """Random steps (dense, medium, coarse; some from nearly collinear configurations; some
    into the sphere) from MuJoCo's memoryless states (with sidesites: both sides, arcs beyond
    pi), with and without the previous points: side, angle and flag equal the NumPy rule's."""
    rng = np.random.default_rng(42)
    n = 1200
    q0 = _points(rng, n, 1.01 * R, 3.0)
    q1 = _points(rng, n, 1.01 * R, 3.0)
    near = rng.random(n) < 0.25  # nearly opposite directions
    q1[near] = -q0[near] * rng.uniform(0.5, 2.0, (near.sum(), 1)) + 0.02 * rng.normal(
        size=(near.sum(), 3)
    )
    q1 *= np.maximum(1.01 * R / np.linalg.norm(q1, axis=1), 1.0)[:, None]
    side = _points(rng, n, 1.1 * R, 3.0)
    scale = rng.choice([1e-3, 3e-2, 0.3], n)[:, None]
    p0 = q0 + scale * np.linalg.norm(q0, axis=1, keepdims=True) * rng.normal(size=(n, 3))
    p1 = q1 + scale * np.linalg.norm(q1, axis=1, keepdims=True) * rng.normal(size=(n, 3))
    p1[:20] *= 0.9 * R / np.linalg.norm(p1[:20], axis=1, keepdims=True)  # inside
    prev = sph.memoryless_state(q0, q1, R, side)
    max_step = 0.2
    seen = set()
    for kw in ({}, {"prev_p0": q0, "prev_p1": q1}):
        tr = sph.transition(prev, p0, p1, R, max_step, **kw)
        assert np.all(np.asarray(tr.state.turns) == 0)
        new_side, new_angle, new_ok, new_amb = (
            np.asarray(x) for x in (tr.state.side, tr.state.angle, tr.state.ok, tr.ambiguous)
        )
        prev_side, prev_angle, prev_ok = (np.asarray(x) for x in (prev.side, prev.angle, prev.ok))
        for i in range(n):
            extra = {"prev_p0": q0[i], "prev_p1": q1[i]} if kw else {}
            s, ang, amb, why = ref.sphere_transition_reference(
                int(prev_side[i]), float(prev_angle[i]), p0[i], p1[i], R, max_step, **extra
            )
            seen |= why
            assert new_side[i] == s, (i, why)
            assert abs(new_angle[i] - ang) < 1e-12
            assert new_amb[i] == amb, (i, why)
            assert new_ok[i] == (prev_ok[i] and not amb)
    assert seen == {"jump", "entry", "slip", "plane", "inside"}


def test_point_inside_is_straight_and_not_ambiguous():
    """A point inside the sphere: MuJoCo's no-wrap, so the state becomes straight whatever the
    history, trustworthy (the path's `degenerate` marks it; before, the previous state was kept
    and the step flagged although MuJoCo's path there is the straight one). Leaving the sphere
    into a cut enters the wrap at its finite angle without the entry flag."""
    p0 = np.array([2.0, 0.0, 0.0])
    a = np.array([1.6 * np.cos(3.0), 1.6 * np.sin(3.0), 0.0])  # the segment cuts the sphere
    st = sph.memoryless_state(p0, a, R)
    assert int(st.side) == 1 and float(st.angle) > 0.5
    inner = np.array([0.1, 0.2, 0.0])
    tr = sph.transition(st, p0, inner, R, 0.05, prev_p0=p0, prev_p1=a)
    assert not bool(tr.ambiguous) and bool(tr.state.ok) and int(tr.state.side) == 0
    pw, ps = sph.path(p0, inner, R, st), sph.path(p0, inner, R, tr.state)
    assert not bool(pw.valid) and bool(pw.degenerate) and bool(ps.valid) and bool(ps.degenerate)
    assert float(ps.length) == pytest.approx(np.linalg.norm(inner - p0), abs=1e-15)
    m = sph.memoryless_state(p0, inner, R)
    assert bool(m.ok) and int(m.side) == 0
    tr = sph.transition(tr.state, p0, a, R, 0.05, prev_p0=p0, prev_p1=inner)
    assert not bool(tr.ambiguous) and int(tr.state.side) == 1
    assert float(tr.state.angle) == pytest.approx(float(st.angle), abs=1e-12)
    assert not bool(sph.path(p0, a, R, tr.state).degenerate)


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


def test_transition_invariant_under_rotations():
    rng = np.random.default_rng(43)
    n = 300
    q0 = _points(rng, n, 1.01 * R, 3.0)
    q1 = _points(rng, n, 1.01 * R, 3.0)
    p0 = q0 + 0.05 * rng.normal(size=(n, 3))
    p1 = q1 + 0.05 * rng.normal(size=(n, 3))
    prev = sph.memoryless_state(q0, q1, R, _points(rng, n, 1.1 * R, 3.0))
    tr = sph.transition(prev, p0, p1, R, 0.2, prev_p0=q0, prev_p1=q1)
    m = _rotation(rng)
    tr2 = sph.transition(prev, p0 @ m.T, p1 @ m.T, R, 0.2, prev_p0=q0 @ m.T, prev_p1=q1 @ m.T)
    np.testing.assert_array_equal(np.asarray(tr2.state.side), np.asarray(tr.state.side))
    np.testing.assert_array_equal(np.asarray(tr2.ambiguous), np.asarray(tr.ambiguous))
    np.testing.assert_allclose(np.asarray(tr2.state.angle), np.asarray(tr.state.angle), atol=1e-12)
    assert len(set(np.asarray(tr.state.side).tolist())) == 3 and np.any(np.asarray(tr.ambiguous))


def test_vmap_equals_loop_and_jit():
    rng = np.random.default_rng(7)
    p0 = _points(rng, 20, 1.01 * R, 3.0)
    p1 = _points(rng, 20, 1.01 * R, 3.0)
    q0, q1 = p0[::-1], p1[::-1]
    prev = sph.memoryless_state(q0, q1, R, _points(rng, 20, 1.1 * R, 3.0))

    def tr_fn(s, a, b, qa, qb):
        return sph.transition(s, a, b, R, 0.5, prev_p0=qa, prev_p1=qb)

    tr_v = jax.jit(jax.vmap(tr_fn))(prev, p0, p1, q0, q1)
    pa_v = jax.jit(jax.vmap(lambda a, b, s: sph.path(a, b, R, s)))(p0, p1, tr_v.state)
    one = jax.jit(
        lambda s, a, b, qa, qb: (
            tr_fn(s, a, b, qa, qb),
            sph.path(a, b, R, tr_fn(s, a, b, qa, qb).state),
        )
    )
    for i in range(20):
        prev_i = jax.tree.map(lambda x, i=i: x[i], prev)
        tr, pa = one(prev_i, p0[i], p1[i], q0[i], q1[i])
        for a, b in zip(tr.state, tr_v.state, strict=True):
            np.testing.assert_allclose(np.asarray(b[i]), np.asarray(a), rtol=1e-13, atol=1e-15)
        assert bool(tr.ambiguous) == bool(tr_v.ambiguous[i])
        assert abs(float(pa.length) - float(pa_v.length[i])) < 1e-13
    assert len(set(np.asarray(tr_v.state.side).tolist())) >= 2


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
    # a point at the centre: a wrapped state is invalid there, finite; MuJoCo's memoryless
    # state is straight (its path), trustworthy, and the geometry degenerate
    val = _finite_everything(np.zeros(3), p1, _state(1, 1.0))
    assert not bool(val.valid) and bool(val.degenerate)
    st0 = sph.memoryless_state(np.zeros(3), p1, R)
    assert bool(st0.ok) and int(st0.side) == 0


def test_transition_limits_no_nan():
    """Points on the sphere, collinear with the centre (MuJoCo's fallback plane) before or
    after, at the centre, a zero step, previous points at the centre: finite states, the
    path's values and gradients finite, flags where the geometry is undefined."""
    p0 = np.array([0.0, R, 0.0])
    p1 = np.array([0.3, -2.0, 0.5])
    p1b = np.array([0.3, -2.0, -0.5])
    wrapped = sph.memoryless_state(p0, p1, R)
    cases = [
        # (prev state, p0, p1, prev_p0, prev_p1, expected ambiguous)
        (wrapped, p0, p1, p0, p1, False),  # on the surface, zero step
        (wrapped, p0, 1.01 * p1, p0, p1, False),
        # into and out of collinear with the centre: the normal is MuJoCo's fallback (1, 0, -1)
        # / sqrt 2, close to that of (p0, p1) (resolved) but not to that of (p0, p1b)
        (wrapped, p0, -2.0 * p0, p0, p1, False),
        (wrapped, p0, -2.0 * p0, p0, p1b, True),
        (_state(1, 1.0), p0, p1b, p0, -2.0 * p0, True),
        (_state(1, 1.0), p0, -2.0 * p0, p0, -2.0 * p0, False),  # collinear, zero step
        (_state(0, 0.0), p0, 3.0 * p0, p0, 2.0 * p0, False),  # collinear, same side: straight
        # at the centre (inside): straight by MuJoCo's convention, nothing ambiguous
        (wrapped, np.zeros(3), p1, p0, p1, False),
        (wrapped, p0, p1, np.zeros(3), np.zeros(3), True),  # previous plane undefined
    ]
    for prev, a, b, qa, qb, expect in cases:
        for kw in ({"prev_p0": qa, "prev_p1": qb}, {}):
            tr = sph.transition(prev, a, b, R, 0.5 * np.pi, **kw)
            assert all(np.all(np.isfinite(np.asarray(x))) for x in tr.state[:3])
            if kw:
                assert bool(tr.ambiguous) == expect, (a, b, qa, qb)
            _finite_everything(a, b, tr.state)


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
