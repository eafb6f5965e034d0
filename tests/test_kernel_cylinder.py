"""The cylinder wrap kernel (wrapjax/_src/kernels/cylinder.py) against MuJoCo, a NumPy reference
written from the geometry, finite differences and properties."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference_wrap_numpy as ref

from wrapjax._src.kernels import cylinder as cyl
from wrapjax._src.kernels.surface import SURFACE_KERNELS, WrapSegmentState, initial_state

# These tests call the kernel eagerly (op by op, as a user's NumPy-style code would): each
# op is one small XLA program, so they compile more, and faster, than a jitted test.
pytestmark = pytest.mark.compile_budget(120)

R = 0.7
N_MUJOCO = 2000


def _points(rng, n, lo, hi, zlim=2.0):
    ang = rng.uniform(-np.pi, np.pi, n)
    rad = rng.uniform(lo, hi, n)
    return np.stack([rad * np.cos(ang), rad * np.sin(ang), rng.uniform(-zlim, zlim, n)], -1)


def _state(side, angle):
    side = jnp.asarray(side, jnp.int32)
    angle = jnp.asarray(angle, jnp.float64)
    turns = jnp.floor(angle / (2 * np.pi)).astype(jnp.int32)
    return WrapSegmentState(side, turns, angle, jnp.ones(side.shape, bool))


def test_dispatch_table():
    assert SURFACE_KERNELS["cylinder"] is cyl


@pytest.mark.parametrize("with_sidesite", [False, True])
def test_matches_mujoco(with_sidesite):
    """Wrap decision, side (through the length), length and wrap points equal MuJoCo's."""
    pytest.importorskip("mujoco")
    rng = np.random.default_rng(11 + with_sidesite)
    p0 = _points(rng, N_MUJOCO, 1.001 * R, 3.0)
    p1 = _points(rng, N_MUJOCO, 1.001 * R, 3.0)
    side = _points(rng, N_MUJOCO, 1.1 * R, 3.0) if with_sidesite else None
    length, wraps, pts = ref.mujoco_segments("cylinder", p0, p1, R, side)
    st = cyl.memoryless_state(p0, p1, R, side)
    pa = cyl.path(p0, p1, R, st)
    ours = np.asarray(st.side) != 0
    np.testing.assert_array_equal(ours, wraps)
    assert 0.2 < wraps.mean() < 0.8  # both regimes well represented
    rel = np.abs(np.asarray(pa.length) - length) / length
    assert rel.max() < 1e-9
    np.testing.assert_allclose(np.asarray(pa.tangent0)[wraps], pts[wraps, 0], atol=1e-9 * R)
    np.testing.assert_allclose(np.asarray(pa.tangent1)[wraps], pts[wraps, 1], atol=1e-9 * R)
    assert np.all(np.asarray(st.turns) == 0)
    a = np.asarray(st.angle)
    assert np.all((a >= 0) & (a < 2 * np.pi))
    assert np.all(np.asarray(pa.valid))


def test_memoryless_is_shortest_without_sidesite():
    """Without a sidesite: wraps exactly when the segment cuts the disc, on the shorter side."""
    rng = np.random.default_rng(3)
    p0 = _points(rng, 300, 1.01 * R, 3.0)
    p1 = _points(rng, 300, 1.01 * R, 3.0)
    st = cyl.memoryless_state(p0, p1, R)
    for i in range(300):
        cuts = ref.cylinder_segment_cuts(p0[i], p1[i], R)
        assert (int(st.side[i]) != 0) == cuts
        if cuts:
            lp = ref.cylinder_reference(p0[i], p1[i], R, +1)["length"]
            lm = ref.cylinder_reference(p0[i], p1[i], R, -1)["length"]
            assert int(st.side[i]) == (1 if lp < lm else -1)


def test_path_matches_reference_any_state():
    """Length, angle and tangent points for both sides and 0..2 extra turns."""
    rng = np.random.default_rng(4)
    n = 200
    p0 = _points(rng, n, 1.0001 * R, 3.0)
    p1 = _points(rng, n, 1.0001 * R, 3.0)
    side = rng.choice([-1, 1], n)
    turns = rng.integers(0, 3, n)
    refs = [ref.cylinder_reference(p0[i], p1[i], R, side[i], turns[i], 4000) for i in range(n)]
    pa = cyl.path(p0, p1, R, _state(side, [q["angle"] for q in refs]))
    for i, q in enumerate(refs):
        assert abs(float(pa.length[i]) - q["length"]) < 1e-12 * q["length"]
        assert abs(float(pa.angle[i]) - q["angle"]) < 1e-12
        np.testing.assert_allclose(np.asarray(pa.tangent0[i]), q["T0"], atol=1e-12)
        np.testing.assert_allclose(np.asarray(pa.tangent1[i]), q["T1"], atol=1e-12)
        # the sampled helix (step <= 6 pi / 4000): relative chord error <= step^2 / 24 ~ 1e-6
        poly = ref.polyline_length(q["polyline"])
        assert abs(poly - q["length"]) < 1e-5 * q["length"]
    # length >= the straight distance for every state
    assert np.all(np.asarray(pa.length) >= np.linalg.norm(p1 - p0, axis=1) - 1e-12)


def test_gradient_finite_differences():
    """jax.grad of the length w.r.t. p0, p1 and the radius vs central differences."""
    rng = np.random.default_rng(5)
    n = 60
    p0 = _points(rng, n, 1.2 * R, 3.0)
    p1 = _points(rng, n, 1.2 * R, 3.0)
    side = rng.choice([-1, 1], n)
    turns = rng.integers(0, 2, n)
    angle = [ref.cylinder_reference(p0[i], p1[i], R, side[i], turns[i])["angle"] for i in range(n)]
    st = _state(side, angle)
    rad = np.full(n, R)

    def f(a, b, r):
        return cyl.path(a, b, r, st).length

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
    assert np.all(np.abs(np.asarray(gr)) > 1e-3)  # the radius matters on every wrapped case


@jax.jit
def _carry(p0, p1s, max_step):
    """Carry the state along samples p1s (one p0) with a scan: states, ambiguous, lengths."""

    def step(st, p1):
        tr = cyl.transition(st, p0, p1, R, max_step)
        return tr.state, (tr.state, tr.ambiguous, cyl.path(p0, p1, R, tr.state).length)

    return jax.lax.scan(step, initial_state(dtype=p1s.dtype), p1s)[1]


def test_continuity_past_two_pi_and_back():
    """p1 circles the cylinder 2.5 times and back: free -> wrapped, turns counting, length
    continuous (|dL| <= max |grad L| |dp|), then unwinding to free; no step ambiguous."""
    p0 = np.array([2.0, 0.0, -0.3])
    u = np.linspace(0.0, 2.5, 2001)
    ang = 0.3 + TWO_PI * u
    p1s = np.stack([1.6 * np.cos(ang), 1.6 * np.sin(ang), 0.5 + 0.3 * np.sin(3 * ang)], -1)
    p1s = np.vstack([p1s, p1s[::-1]])
    states, ambiguous, lengths = _carry(jnp.asarray(p0), jnp.asarray(p1s), 0.1)
    sides = np.asarray(states.side)
    turns = np.asarray(states.turns)
    lengths = np.asarray(lengths)
    assert not np.any(np.asarray(ambiguous))
    assert sides[0] == 0 and sides[-1] == 0
    assert set(np.unique(sides)) == {0, 1}
    assert turns.max() == 2
    grad = jax.vmap(jax.grad(lambda b, st: cyl.path(p0, b, R, st).length))(jnp.asarray(p1s), states)
    gmax = np.linalg.norm(np.asarray(grad), axis=1)
    dl = np.abs(np.diff(lengths))
    dp = np.linalg.norm(np.diff(p1s, axis=0), axis=1)
    bound = np.maximum(gmax[1:], gmax[:-1]) * dp * 1.01 + 1e-12
    assert np.all(dl <= bound)
    # one more turn = the same geometry with 2 pi r more of unrolled xy length
    i = int(np.argmax(sides != 0)) + 10  # wrapped, on the way out
    j = i + 800  # the same point one revolution later
    assert sides[i] == 1 and turns[j] == turns[i] + 1
    assert abs(float(states.angle[j]) - float(states.angle[i]) - TWO_PI) < 1e-12
    lxy = np.sqrt(lengths[i] ** 2 - (p1s[i, 2] - p0[2]) ** 2)
    expect = np.hypot(lxy + TWO_PI * R, p1s[j, 2] - p0[2])
    assert abs(lengths[j] - expect) < 1e-12 * expect


TWO_PI = 2.0 * np.pi


def test_coarse_step_is_ambiguous():
    p0 = np.array([2.0, 0.0, 0.0])
    a = np.array([1.6 * np.cos(3.0), 1.6 * np.sin(3.0), 0.0])  # wraps, alpha = 0.67
    # entering straight from free at a large wrap angle
    tr = cyl.transition(initial_state(), p0, a, R, 0.05)
    assert bool(tr.ambiguous) and not bool(tr.state.ok) and int(tr.state.side) == 1
    # a dense step is not ambiguous
    st = cyl.memoryless_state(p0, a, R)
    b = np.array([1.6 * np.cos(3.01), 1.6 * np.sin(3.01), 0.0])
    tr = cyl.transition(st, p0, b, R, 0.05)
    assert not bool(tr.ambiguous) and bool(tr.state.ok)
    # a jump of the wrap angle larger than the step bound
    c = np.array([1.6 * np.cos(2.5), 1.6 * np.sin(2.5), 0.0])  # alpha = 0.17
    tr = cyl.transition(st, p0, c, R, 0.05)
    assert bool(tr.ambiguous) and not bool(tr.state.ok) and int(tr.state.side) == 1
    # a point inside the cross-section: MuJoCo's no-wrap, so the state becomes straight
    # whatever the history, and that is not ambiguous (it used to keep the previous state and
    # flag the step, although MuJoCo's path there is the straight one); the wrapped state is
    # not the model's path there, the straight one is (`degenerate` marks the geometry)
    inner = np.array([0.1, 0.0, 0.0])
    tr = cyl.transition(st, p0, inner, R, 0.05)
    assert not bool(tr.ambiguous) and bool(tr.state.ok) and int(tr.state.side) == 0
    assert float(tr.state.angle) == 0.0 and int(tr.state.turns) == 0
    pw, ps = cyl.path(p0, inner, R, st), cyl.path(p0, inner, R, tr.state)
    assert not bool(pw.valid) and bool(pw.degenerate)
    assert bool(ps.valid) and bool(ps.degenerate)
    assert float(ps.length) == pytest.approx(np.linalg.norm(inner - p0), abs=1e-15)
    # leaving the cross-section into a cut: the wrap is entered at its (finite) angle without
    # the entry flag (the convention's own jump); from outside the same entry is flagged
    tr = cyl.transition(tr.state, p0, a, R, 0.05, prev_p0=p0, prev_p1=inner)
    assert not bool(tr.ambiguous) and int(tr.state.side) == 1
    assert float(tr.state.angle) == pytest.approx(float(st.angle), abs=1e-12)
    b_out = np.array([1.6 * np.cos(2.0), 1.6 * np.sin(2.0), 0.0])  # straight, outside
    tr = cyl.transition(initial_state(), p0, a, R, 0.05, prev_p0=p0, prev_p1=b_out)
    assert bool(tr.ambiguous)


def test_invariance_rotation_about_axis_and_translation_along_it():
    rng = np.random.default_rng(6)
    p0 = _points(rng, 100, 1.01 * R, 3.0)
    p1 = _points(rng, 100, 1.01 * R, 3.0)
    st = cyl.memoryless_state(p0, p1, R)
    st = st._replace(angle=st.angle + TWO_PI * (np.arange(100) % 2) * (st.side != 0))
    pa = cyl.path(p0, p1, R, st)
    c, s = np.cos(1.234), np.sin(1.234)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    shift = np.array([0.0, 0.0, 0.77])
    q0, q1 = p0 @ rot.T + shift, p1 @ rot.T + shift
    st2 = cyl.memoryless_state(q0, q1, R)
    np.testing.assert_array_equal(np.asarray(st2.side), np.asarray(st.side))
    pb = cyl.path(q0, q1, R, st)
    np.testing.assert_allclose(np.asarray(pb.length), np.asarray(pa.length), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(pb.angle), np.asarray(pa.angle), atol=1e-12)
    np.testing.assert_allclose(
        np.asarray(pb.tangent0), np.asarray(pa.tangent0) @ rot.T + shift, atol=1e-12
    )


def test_vmap_equals_loop_and_jit():
    rng = np.random.default_rng(7)
    p0 = _points(rng, 20, 1.01 * R, 3.0)
    p1 = _points(rng, 20, 1.01 * R, 3.0)
    prev = cyl.memoryless_state(p0[::-1], p1[::-1], R)
    tr_v = jax.jit(jax.vmap(lambda s, a, b: cyl.transition(s, a, b, R, 0.5)))(prev, p0, p1)
    pa_v = jax.jit(jax.vmap(lambda a, b, s: cyl.path(a, b, R, s)))(p0, p1, tr_v.state)
    for i in range(20):
        prev_i = jax.tree.map(lambda x, i=i: x[i], prev)
        tr = cyl.transition(prev_i, p0[i], p1[i], R, 0.5)
        assert int(tr.state.side) == int(tr_v.state.side[i])
        assert bool(tr.ambiguous) == bool(tr_v.ambiguous[i])
        pa = cyl.path(p0[i], p1[i], R, tr.state)
        assert abs(float(pa.length) - float(pa_v.length[i])) < 1e-13


def _finite_everything(p0, p1, st, radius=R):
    def f(a, b, r):
        return cyl.path(a, b, r, st).length

    val = cyl.path(p0, p1, radius, st)
    grads = jax.grad(f, argnums=(0, 1, 2))(jnp.asarray(p0), jnp.asarray(p1), radius)
    leaves = jax.tree.leaves(val) + list(grads)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in leaves)
    return val, grads


def test_limits_no_nan():
    # a point exactly on the surface (the limit case: its tangent point is itself)
    p0 = np.array([R, 0.0, 0.2])
    p1 = np.array([-2.0, 0.3, 1.0])
    st = cyl.memoryless_state(p0, p1, R)
    val, _ = _finite_everything(p0, p1, st)
    assert bool(val.valid) and int(st.side) != 0
    q = ref.cylinder_reference(p0, p1, R, int(st.side))
    assert abs(float(val.length) - q["length"]) < 1e-12
    np.testing.assert_allclose(np.asarray(val.tangent0)[:2], p0[:2], atol=1e-12)
    # both points exactly on the surface
    p1s = np.array([-R, 0.0, 1.0])
    for side in (1, -1):
        st = _state(side, np.pi)
        val, _ = _finite_everything(p0, p1s, st)
        assert abs(float(val.length) - np.hypot(np.pi * R, 0.8)) < 1e-12
    # points on one axis-parallel line (straight, and wrapped by one full turn)
    p0 = np.array([1.5, 0.4, -1.0])
    p1 = np.array([1.5, 0.4, 2.0])
    st = cyl.memoryless_state(p0, p1, R)
    val, _ = _finite_everything(p0, p1, st)
    assert int(st.side) == 0 and abs(float(val.length) - 3.0) < 1e-14
    q = ref.cylinder_reference(p0, p1, R, 1, turns=1)
    val, _ = _finite_everything(p0, p1, _state(1, q["angle"]))
    assert abs(float(val.length) - q["length"]) < 1e-12
    # zero arc: the straight segment tangent to the circle
    p0 = np.array([R, 1.0, 0.0])
    p1 = np.array([R, -2.0, 0.5])
    st = _state(-1, 0.0)
    val, _ = _finite_everything(p0, p1, st)
    assert abs(float(val.angle)) < 1e-12
    assert abs(float(val.length) - np.linalg.norm(p1 - p0)) < 1e-12
    # a point on the axis (inside): a wrapped state is invalid there, still finite; MuJoCo's
    # memoryless state is straight and trustworthy (its path is the straight one), degenerate
    val, _ = _finite_everything(np.array([0.0, 0.0, 0.0]), p1, _state(1, 1.0))
    assert not bool(val.valid) and bool(val.degenerate)
    st = cyl.memoryless_state(np.zeros(3), p1, R)
    assert bool(st.ok) and int(st.side) == 0
    pa = cyl.path(np.zeros(3), p1, R, st)
    assert bool(pa.valid) and bool(pa.degenerate)


@pytest.mark.slow
def test_float32():
    rng = np.random.default_rng(8)
    p0 = _points(rng, 50, 1.05 * R, 3.0)
    p1 = _points(rng, 50, 1.05 * R, 3.0)
    st64 = cyl.memoryless_state(p0, p1, R)
    st32 = cyl.memoryless_state(p0.astype(np.float32), p1.astype(np.float32), np.float32(R))
    assert st32.angle.dtype == jnp.float32
    same = np.asarray(st32.side) == np.asarray(st64.side)
    assert same.mean() > 0.95  # side may differ only at the cut boundary
    pa = cyl.path(p0.astype(np.float32), p1.astype(np.float32), np.float32(R), st64)
    assert pa.length.dtype == jnp.float32
    ref64 = cyl.path(p0, p1, R, st64).length
    np.testing.assert_allclose(np.asarray(pa.length), np.asarray(ref64), rtol=2e-6)


def test_sidesite_inside_is_refused():
    with pytest.raises(ValueError, match="sidesite"):
        cyl.memoryless_state(np.array([2.0, 0, 0]), np.array([-2.0, 0, 0]), R, np.zeros(3))
    st = jax.jit(
        lambda s: cyl.memoryless_state(jnp.array([2.0, 0, 0]), jnp.array([-2.0, 0, 0]), R, s)
    )(jnp.zeros(3))
    assert not bool(st.ok)


# --- The lean forms of the hot path (one atan2, sign logic, no division), against NumPy. -------


def _edge_circle_cases(rng, r):
    """(x0, y0, x1, y1) rows: random, Delta = +-pi (signed zero), points on the circle
    (gamma = 0), far points (gamma -> pi/2), coincident directions (Delta = 0)."""
    n = 400
    a0, a1 = rng.uniform(-np.pi, np.pi, (2, n))
    q0, q1 = rng.uniform(1.0, 5.0, (2, n)) * r
    rows = [np.stack([q0 * np.cos(a0), q0 * np.sin(a0), q1 * np.cos(a1), q1 * np.sin(a1)], -1)]
    rows.append([[2 * r, 0.0, -3 * r, 0.0], [2 * r, -0.0, -3 * r, -0.0], [-2 * r, 0.0, 3 * r, 0.0]])
    rows.append([[r, 0.0, 0.0, r], [0.0, -r, r, 0.0], [r, 0.0, -r, 0.0], [r, 0.0, 2 * r, 0.0]])
    rows.append([[1e6 * r, 0.0, 0.0, 1e6 * r], [3 * r, 4 * r, 6 * r, 8 * r], [r, 0.0, r, 0.0]])
    return np.concatenate([np.asarray(x, float).reshape(-1, 4) for x in rows])


@pytest.mark.slow
def test_one_atan2_angle_equals_the_sum_of_three():
    """`_wrap_arg` = s Delta - gamma0 - gamma1 modulo 2 pi (NumPy: three arctan2), at random
    and at the branch edges; its derivative is the sum's (closed forms in NumPy)."""
    rng = np.random.default_rng(91)
    P = _edge_circle_cases(rng, R)
    x0, y0, x1, y1 = P.T
    t0 = np.sqrt(np.maximum(x0**2 + y0**2 - R * R, 0.0))
    t1 = np.sqrt(np.maximum(x1**2 + y1**2 - R * R, 0.0))
    c, d = x0 * x1 + y0 * y1, x0 * y1 - y0 * x1
    for s in (1.0, -1.0):
        want = s * np.arctan2(d, c) - np.arctan2(t0, R) - np.arctan2(t1, R)
        got = np.asarray(cyl._wrap_arg(c, d, s, R, t0, t1))
        assert np.all((got > -np.pi) & (got <= np.pi + 1e-15))
        err = np.abs(np.remainder(got - want + np.pi, 2 * np.pi) - np.pi)
        assert err.max() < 1e-14
        # derivatives w.r.t. (c, d, t0, t1) vs the closed forms of the three-atan2 sum
        J = jax.vmap(jax.jacfwd(lambda v, s=s: cyl._wrap_arg(v[0], v[1], s, R, v[2], v[3])))(
            jnp.asarray(np.stack([c, d, t0, t1], -1))
        )
        rr = c * c + d * d
        want_J = np.stack([-s * d / rr, s * c / rr, -R / (t0**2 + R * R), -R / (t1**2 + R * R)], -1)
        np.testing.assert_allclose(np.asarray(J), want_J, rtol=1e-12, atol=1e-15 / R)


def _numpy_choice(x0, y0, x1, y1, r, side_xy):
    """MuJoCo's memoryless rule as `circle_choice` states it, with arctan2 and the clipped
    nearest point (NumPy, from the rule, not from the kernel)."""
    dx, dy = x1 - x0, y1 - y0
    dd = dx * dx + dy * dy
    a = np.clip(-(dx * x0 + dy * y0) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    cuts = (x0 + a * dx) ** 2 + (y0 + a * dy) ** 2 <= r * r
    outside = (x0**2 + y0**2 >= r * r) & (x1**2 + y1**2 >= r * r)
    fine = outside & (dd >= cyl.MJ_MINVAL)
    delta = np.arctan2(x0 * y1 - y0 * x1, x0 * x1 + y0 * y1)
    if side_xy is None:
        return np.where(delta >= 0, 1, -1), fine & cuts
    sx, sy = side_xy
    turn = np.arctan2(x0 * sy - y0 * sx, x0 * sx + y0 * sy) + np.arctan2(
        sx * y1 - sy * x1, sx * x1 + sy * y1
    )
    return np.where(turn >= 0, 1, -1), fine & (cuts | (turn * delta < 0))


def test_sign_logic_choice_equals_the_atan2_rule():
    """The memoryless side and wrap decision without atan2 (`_choice`: sign logic, division-free
    nearest-point test) equal the rule written with arctan2 (NumPy), with and without a
    sidesite, incl. sidesites on the lines through p0 / p1 and the centre and Delta = +-pi."""
    rng = np.random.default_rng(92)
    P = _edge_circle_cases(rng, R)
    x0, y0, x1, y1 = P.T
    n = len(x0)
    ang = rng.uniform(-np.pi, np.pi, n)
    sx, sy = 1.5 * R * np.cos(ang), 1.5 * R * np.sin(ang)
    # sidesites along p0 (phi1 = 0), opposite p0 (phi1 = pi), along p1 (phi2 = 0)
    sx[:40], sy[:40] = 2 * x0[:40], 2 * y0[:40]
    sx[40:80], sy[40:80] = -x0[40:80], -y0[40:80]
    sx[80:120], sy[80:120] = 3 * x1[80:120], 3 * y1[80:120]
    k = cyl._circle(x0, y0, x1, y1, jnp.asarray(R))
    for side_xy in (None, (sx, sy)):
        want_side, want_wraps = _numpy_choice(x0, y0, x1, y1, R, side_xy)
        side, wraps = cyl._choice(x0, y0, x1, y1, jnp.asarray(R), k, side_xy)
        np.testing.assert_array_equal(np.asarray(wraps), want_wraps)
        np.testing.assert_array_equal(np.asarray(side)[want_wraps], want_side[want_wraps])
        assert 0.1 < want_wraps.mean() < 0.9


@pytest.mark.slow
def test_atan2_fusible_accuracy_signs_and_derivative():
    """`numerics.atan2_fusible` vs NumPy's arctan2: within a few ulp in float64 and float32
    (incl. the octant edges, signed zeros, +-pi), and its JVP is the closed form."""
    from wrapjax._src.numerics import atan2_fusible

    rng = np.random.default_rng(93)
    y = rng.normal(size=20000) * 10.0 ** rng.uniform(-4, 4, 20000)
    x = rng.normal(size=20000) * 10.0 ** rng.uniform(-4, 4, 20000)
    t = np.tan(np.pi / 8)
    edges = [(1.0, 1.0), (-1.0, 1.0), (t, 1.0), (0.66, 1.0), (1.0, 0.0), (1.0, -0.0)]
    edges += [(0.0, -1.0), (-0.0, -1.0), (0.0, 1.0), (-0.0, 1.0), (0.0, 0.0), (-0.0, 0.0)]
    y = np.concatenate([y, [e[0] for e in edges]])
    x = np.concatenate([x, [e[1] for e in edges]])
    for dt, tol in ((np.float64, 4e-16), (np.float32, 3e-7)):
        yd, xd = y.astype(dt), x.astype(dt)
        got = np.asarray(atan2_fusible(jnp.asarray(yd), jnp.asarray(xd)), np.float64)
        want = np.arctan2(yd.astype(np.float64), xd.astype(np.float64))
        assert np.max(np.abs(got - want)) <= tol * 2
        np.testing.assert_array_equal(np.signbit(got), np.signbit(want))
    g = jax.vmap(jax.grad(atan2_fusible, argnums=(0, 1)))(jnp.asarray(y[:-2]), jnp.asarray(x[:-2]))
    r2 = x[:-2] ** 2 + y[:-2] ** 2
    np.testing.assert_allclose(np.asarray(g[0]), x[:-2] / r2, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(g[1]), -y[:-2] / r2, rtol=1e-14)
