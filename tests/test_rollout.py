"""Rollout behaviour: the paper's trajectory by hand, scan/vmap/loop, sampling, properties."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _cases import rodrigues
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import wrapjax as wj

rollout = jax.jit(wj.rollout, static_argnames=("substeps", "max_step_rad"))
TWO_PI = 2 * math.pi
BETA39 = math.acos(1 / 39)  # tangent half-angle of the paper's base points (rho = 39, a = 1)


def _paper_z(step_deg=0.5):
    robot = wj.paper_robot()
    theta, R = wj.paper_trajectory("z", step_deg=step_deg)
    return robot, theta, R, wj.paper_initial_state(robot)


def test_paper_trajectory_1_final_state_derived_by_hand():
    """Table 5 derived from geometry (about Z the base points turn rigidly by -theta in {O_i}).

    phi_i(theta) = phi_i(0) - theta with phi(0) = (0, pi/6, 0, pi/6) for cables 1..4.
    Cable 1 (lam=-1): w = 2 pi - beta + theta -> 2 pi - beta + 3 pi at 540 deg, n = 2.
    Cable 3 (lam=+1): w = 2 pi - beta - theta, free at theta = 2 pi - beta; free while
    |phi| <= beta, rewraps with lam=-1 at theta = 2 pi + beta; w(540) = 3 pi - 2 pi - beta.
    Cables 2, 4: free until phi = -beta (theta = pi/6 + beta), then lam=-1 with
    w = theta - pi/6 - beta -> 3 pi - pi/6 - beta at 540 deg, n = 1.
    """
    robot, theta, R, s0 = _paper_z()
    sT, out = rollout(robot, R, s0)
    b = BETA39
    w_expect = [
        5 * math.pi - b,
        3 * math.pi - math.pi / 6 - b,
        math.pi - b,
        3 * math.pi - math.pi / 6 - b,
    ]
    np.testing.assert_allclose(np.asarray(sT.w), w_expect, atol=1e-9)
    assert np.asarray(sT.lam).tolist() == [-1, -1, -1, -1]
    assert np.asarray(sT.n).tolist() == [2, 1, 0, 1]
    assert bool(np.all(out.valid))
    # Lengths from the unrolled helix: sqrt((a w + t)^2 + z^2), z = -h, t = sqrt(39^2 - 1).
    t = math.sqrt(39**2 - 1)
    h = np.array([14.2, 16.2, 20.2, 24.2])
    np.testing.assert_allclose(
        np.asarray(out.length[-1]), np.hypot(np.array(w_expect) + t, h), rtol=1e-12
    )
    # State changes (first sample in the new state), in degrees.
    lam = np.asarray(out.lam)
    deg = math.degrees
    c3 = np.nonzero(np.diff(lam[:, 2]))[0] + 1
    assert theta[c3[0]] == pytest.approx(deg(TWO_PI - b), abs=0.5)  # 271.48 deg
    assert theta[c3[1]] == pytest.approx(deg(TWO_PI + b), abs=0.5)  # 448.52 deg
    for i in (1, 3):
        c = np.nonzero(np.diff(lam[:, i]))[0] + 1
        assert len(c) == 1 and theta[c[0]] == pytest.approx(30 + deg(b), abs=0.5)  # 118.5


def test_scan_equals_step_loop():
    robot, _, R, s0 = _paper_z(step_deg=3.0)
    _, out = rollout(robot, R, s0)
    step = jax.jit(wj.step)
    s = s0
    for t in range(R.shape[0]):
        s, o = step(robot, s, R[t])
        np.testing.assert_array_equal(o.lam, out.lam[t])
        np.testing.assert_array_equal(o.n, out.n[t])
        np.testing.assert_allclose(o.length, out.length[t], rtol=1e-14)
        np.testing.assert_allclose(o.jacobian, out.jacobian[t], rtol=1e-13, atol=1e-13)


def _random_trajectories(rng, B, T, scale=0.02):
    """B random smooth trajectories: random-walk angular velocity, T samples each."""
    Rs = np.zeros((B, T, 3, 3))
    for b in range(B):
        R = rodrigues(rng.normal(size=3), rng.uniform(0, 0.5))
        omega = rng.normal(size=3) * scale
        for t in range(T):
            Rs[b, t] = R
            omega = 0.95 * omega + rng.normal(size=3) * scale * 0.3
            R = rodrigues(omega, np.linalg.norm(omega)) @ R
    return Rs


@pytest.mark.slow
def test_vmap_equals_loop_and_chaining():
    robot = wj.paper_robot()
    rng = np.random.default_rng(3)
    Rs = _random_trajectories(rng, B=4, T=120)
    states = [wj.initial_state(robot, Rs[b, 0], [-1, 0, 1, 0]) for b in range(4)]
    s0 = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *states)
    sT_v, out_v = jax.jit(jax.vmap(wj.rollout, in_axes=(None, 0, 0)))(robot, Rs, s0)
    for b in range(4):
        sT, out = rollout(robot, Rs[b], states[b])
        for f in ("lam", "n", "valid"):  # discrete: identical
            np.testing.assert_array_equal(
                np.asarray(getattr(out_v, f)[b]), np.asarray(getattr(out, f)), err_msg=f
            )
        for f in ("length", "wrap_angle", "leave_point", "jacobian", "direction", "pitch"):
            # vmap may reorder float operations: equal to a few ulp.
            np.testing.assert_allclose(
                np.asarray(getattr(out_v, f)[b]),
                np.asarray(getattr(out, f)),
                rtol=1e-13,
                atol=1e-13,
                err_msg=f,
            )
        # Chaining two halves gives the same as one rollout.
        s_mid, o1 = rollout(robot, Rs[b, :60], states[b])
        _, o2 = rollout(robot, Rs[b, 60:], s_mid)
        np.testing.assert_array_equal(np.concatenate([o1.lam, o2.lam]), out.lam)
        np.testing.assert_allclose(np.concatenate([o1.length, o2.length]), out.length, rtol=1e-14)


def test_coarse_with_substeps_equals_fine():
    """10 deg samples with 20 sub-steps give the states of the 0.5 deg trajectory."""
    robot, theta, R, s0 = _paper_z(step_deg=0.5)
    _, fine = rollout(robot, R, s0)
    _, Rc = wj.paper_trajectory("z", step_deg=10.0)
    _, coarse = rollout(robot, Rc, s0, substeps=20)
    idx = np.arange(0, R.shape[0], 20)
    np.testing.assert_array_equal(coarse.lam, fine.lam[idx])
    np.testing.assert_array_equal(coarse.n, fine.n[idx])
    np.testing.assert_allclose(coarse.length, fine.length[idx], rtol=1e-13)
    assert bool(np.all(coarse.valid))


@pytest.mark.slow
def test_too_coarse_sampling_is_flagged_not_aliased():
    """120 deg steps about Z alias the branch: the samples must be flagged invalid."""
    robot, _, _, s0 = _paper_z()
    _, Rc = wj.paper_trajectory("z", step_deg=120.0)
    _, out = rollout(robot, Rc, s0)
    valid = np.asarray(out.valid)
    assert valid[0].all()
    # Cables 1 and 3 change their wrap angle by 120 deg > pi/2 in the first step. Cables 2
    # and 4 are free until 118.5 deg, so at 120 deg they have just started to wrap
    # (w = 1.5 deg, unambiguous); their next step changes w by 120 deg and is flagged.
    assert valid[1].tolist() == [False, True, False, True]
    assert not valid[2:].any()
    # ... and sub-stepping recovers the right answer.
    _, fixed = rollout(robot, Rc, s0, substeps=60)
    assert bool(np.all(fixed.valid))
    np.testing.assert_array_equal(np.asarray(fixed.n[-1]), [2, 1, 0, 1])


@pytest.mark.slow
def test_base_point_entering_cylinder_is_flagged_and_finite():
    """Tilt the link onto cable 1's base point: rho < a there; outputs stay finite."""
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state(robot)
    # Rotating about world y by +90 deg points the link axis at (39, 0, 0) = P_1.
    ang = np.linspace(0, math.pi / 2, 181)
    R = np.stack([rodrigues([0, 1, 0], x) for x in ang])
    _, out = rollout(robot, R, s0, substeps=4)
    assert not bool(out.valid[-1, 0])
    for f in ("length", "wrap_angle", "leave_point", "jacobian", "direction", "pitch"):
        assert np.all(np.isfinite(np.asarray(getattr(out, f)))), f
    g = jax.jit(jax.grad(lambda r: jnp.sum(wj.rollout(r, R, s0, substeps=4)[1].length)))(robot)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g))


def test_finite_link_flags_slide_off():
    """Cable 1's base point below the joint: its helix descends past the link's end z = 0.

    The leave point's height is h + (z_P - h) w / (w + t / a) (between A's and P's heights);
    with h = 2, z_P = -10, t ~ 39 it crosses 0 when w > 7.8 rad.
    """
    base = wj.paper_robot()
    P = np.asarray(base.P).copy()
    P[0, 2] = -10.0
    robot = wj.Robot(a=base.a, P=P, rA=base.rA, h=jnp.array([2.0, 16.2, 20.2, 24.2]), L=30.0)
    s0 = wj.initial_state(robot, np.eye(3), [-1, 0, 1, 0])
    _, R = wj.paper_trajectory("z")
    _, out = rollout(robot, R, s0)
    z_link = np.asarray(out.leave_point[..., 2])
    off = z_link[:, 0] < 0
    assert off.any()
    t_off = int(np.argmax(off))
    assert bool(out.valid[t_off - 1, 0]) and not np.asarray(out.valid[t_off:, 0]).any()


@pytest.mark.slow
@settings(max_examples=25, deadline=None, derandomize=True)  # reproducible in CI
@given(seed=st.integers(0, 10_000))
def test_properties_on_random_robots(seed):
    """length >= |P - A|; continuity along a fine trajectory; scene-rotation invariance."""
    rng = np.random.default_rng(seed)
    m = int(rng.integers(4, 7))
    a = float(rng.uniform(0.5, 2.0))
    dirs = rng.normal(size=(m, 3))
    P = dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * rng.uniform(20, 50, size=(m, 1))
    robot = wj.Robot(a=a, P=P, rA=rng.uniform(0, TWO_PI, m), h=rng.uniform(5, 30, m))
    Rs = _random_trajectories(rng, B=1, T=200, scale=0.01)[0]
    try:
        s0 = wj.initial_state(robot, Rs[0], np.where(rng.random(m) < 0.5, 1, -1))
    except ValueError:  # a base point inside the cylinder at the first pose: no path exists
        assume(False)
    _, out = rollout(robot, Rs, s0)
    valid = np.asarray(out.valid)
    length = np.asarray(out.length)
    A = np.einsum("tij,mj->tmi", Rs, np.asarray(robot.A_link))
    straight = np.linalg.norm(P[None] - A, axis=-1)
    assert np.all(length[valid] >= straight[valid] - 1e-12)
    # Continuity: |dL| <= |J| |d theta| (to first order), through every transition.
    dtheta = np.array(
        [
            np.arccos(np.clip((np.trace(Rs[t].T @ Rs[t + 1]) - 1) / 2, -1, 1))
            for t in range(len(Rs) - 1)
        ]
    )
    jn = np.linalg.norm(np.asarray(out.jacobian), axis=-1)
    bound = np.maximum(jn[:-1], jn[1:]) * dtheta[:, None] * 1.05 + 1e-9
    both = valid[:-1] & valid[1:]
    assert np.all(np.abs(np.diff(length, axis=0))[both] <= bound[both])
    # Rotating the whole scene (base points and link) by Q changes nothing but the frame.
    Q = rodrigues(rng.normal(size=3), rng.uniform(0, math.pi))
    robot_q = wj.Robot(a=a, P=P @ Q.T, rA=robot.rA, h=robot.h)
    _, out_q = rollout(robot_q, np.einsum("ij,tjk->tik", Q, Rs), s0)
    np.testing.assert_array_equal(out_q.lam, out.lam)
    np.testing.assert_allclose(out_q.length, out.length, rtol=1e-12)
    np.testing.assert_allclose(
        out_q.leave_point, np.einsum("ij,tmj->tmi", Q, out.leave_point), atol=1e-10
    )
    np.testing.assert_allclose(out_q.jacobian, np.einsum("ij,tmj->tmi", Q, out.jacobian), atol=1e-9)


@pytest.mark.slow
def test_float32_agrees_with_float64():
    robot64, theta, R, s0 = _paper_z(step_deg=1.0)
    _, out64 = rollout(robot64, R, s0)
    robot32 = robot64.astype(jnp.float32)
    s32 = s0._replace(w=s0.w.astype(jnp.float32))
    _, out32 = rollout(robot32, jnp.asarray(R, jnp.float32), s32)
    assert out32.length.dtype == jnp.float32
    np.testing.assert_array_equal(out32.lam, out64.lam)
    np.testing.assert_array_equal(out32.n, out64.n)
    np.testing.assert_allclose(out32.length, out64.length, rtol=2e-6)
    np.testing.assert_allclose(out32.jacobian, out64.jacobian, rtol=1e-4, atol=1e-4)


@pytest.mark.slow
def test_wrap_change_bound_holds_on_dense_paths():
    """The certificate's bound exceeds the true variation of lam phi - beta along each step."""
    from wrapjax._src.rollout import step_bound
    from wrapjax._src.state import cable_geometries

    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(30):
        m = 5
        dirs = rng.normal(size=(m, 3))
        P = dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * rng.uniform(3, 40, size=(m, 1))
        robot = wj.Robot(a=1.0, P=P, rA=rng.uniform(0, TWO_PI, m), h=rng.uniform(0, 30, m))
        R0 = rodrigues(rng.normal(size=3), rng.uniform(0, math.pi))
        if _ % 3 == 0:  # a turn about the link axis: phi changes by exactly theta (tight)
            R1 = R0 @ rodrigues([0, 0, 1], rng.uniform(0.01, 1.5))
        else:
            R1 = rodrigues(rng.normal(size=3), rng.uniform(0.01, 1.5)) @ R0
        R = jnp.asarray(np.stack([R0, R1]))
        sb = step_bound(robot, R, cable_geometries(robot, R))
        bound, has = sb.wrap_rad, sb.exists
        dense = wj.interpolate_rotations(R, 4000)
        g = cable_geometries(robot, dense)
        outside = np.asarray(g.outside).all(axis=0)
        dphi = np.angle(np.exp(1j * np.diff(np.asarray(g.phi), axis=0)))
        variation = np.abs(dphi).sum(0) + np.abs(np.diff(np.asarray(g.beta), axis=0)).sum(0)
        ok = np.asarray(has[1]) & outside
        assert np.all(variation[ok] <= np.asarray(bound[1])[ok] * (1 + 1e-9) + 1e-12)
        checked += int(ok.sum())
        # Where the base point enters the cylinder during the step, no bound may be claimed.
        assert not np.any(np.asarray(has[1]) & ~outside)
    assert checked > 50
