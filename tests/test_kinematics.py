"""Single-pose kinematics of the named configurations and the Jacobian checks."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _cases import CASES, rodrigues

import wrapjax as wj

pose_kinematics = jax.jit(wj.pose_kinematics)
jacobian_autodiff = jax.jit(wj.jacobian_autodiff)


@pytest.mark.parametrize("name", list(CASES))
def test_initial_state_matches_hand_derived_angle(name):
    robot, lam, n, w_expected = CASES[name]
    s = wj.initial_state(robot, np.eye(3), [lam], [n])
    assert int(s.lam[0]) == lam
    assert int(s.n[0]) == n
    np.testing.assert_allclose(float(s.w[0]), w_expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", list(CASES))
def test_length_formula_and_tangency(name):
    """Length equals the unrolled straight line; the segment at B is tangent to the surface."""
    robot, lam, n, w = CASES[name]
    s = wj.initial_state(robot, np.eye(3), [lam], [n])
    _, out = wj.step(robot, s, np.eye(3))
    P = np.asarray(robot.P[0])
    A = np.asarray(robot.A_link[0])
    B = np.asarray(out.leave_point[0])
    u = np.asarray(out.direction[0])
    a = 1.0
    if lam == 0:
        np.testing.assert_allclose(float(out.length[0]), np.linalg.norm(P - A), rtol=1e-14)
        np.testing.assert_allclose(B, A, atol=1e-14)
        return
    # In {O_i}: rho, z of the base point.
    rA, h = float(robot.rA[0]), float(robot.h[0])
    c, s_ = math.cos(rA), math.sin(rA)
    x, y, z = c * P[0] + s_ * P[1], -s_ * P[0] + c * P[1], P[2] - h
    t = math.sqrt(x * x + y * y - a * a)
    np.testing.assert_allclose(float(out.length[0]), math.hypot(a * w + t, z), rtol=1e-13)
    # B on the surface, segment B->P tangent to the surface (perpendicular to the radius),
    # and the straight part plus the helix arc length add up to the length.
    radial = np.array([B[0], B[1]])  # link axis is world z at the identity pose
    np.testing.assert_allclose(np.linalg.norm(radial), a, rtol=1e-13)
    assert abs(np.dot(radial, u[:2])) < 1e-12
    b = float(out.pitch[0])
    helix = w * math.sqrt(a * a + b * b)
    np.testing.assert_allclose(helix + np.linalg.norm(P - B), float(out.length[0]), rtol=1e-13)
    # The cable leaves along the helix tangent (C1 continuity, paper eq. 12).
    tangent = np.array([-lam * a * math.sin(lam * w), lam * a * math.cos(lam * w), b])
    tangent = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]]) @ tangent
    np.testing.assert_allclose(u, tangent / np.linalg.norm(tangent), atol=1e-12)


def _random_rotation(rng):
    return rodrigues(rng.normal(size=3), rng.uniform(0, math.pi))


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jacobian_closed_form_vs_autodiff_vs_central_differences(name, seed):
    """-(B x u) == autodiff == central differences (rel. error < 1e-6), branch held fixed."""
    robot, lam, n, _ = CASES[name]
    rng = np.random.default_rng(seed)
    # A small random pose change keeps the state the named one (away from transitions).
    R = rodrigues(rng.normal(size=3), 1e-3)
    s = wj.initial_state(robot, R, [lam], [n])
    out = pose_kinematics(robot, R, s.lam, s.w)
    J_closed = np.asarray(out.jacobian)
    J_ad = np.asarray(jacobian_autodiff(robot, jnp.asarray(R), s.lam, s.w))
    eps = 1e-6
    J_fd = np.zeros((1, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        lp = pose_kinematics(robot, rodrigues(e, eps) @ R, s.lam, s.w).length
        lm = pose_kinematics(robot, rodrigues(-e, eps) @ R, s.lam, s.w).length
        J_fd[:, k] = (np.asarray(lp) - np.asarray(lm)) / (2 * eps)
    scale = np.linalg.norm(J_closed)
    assert np.linalg.norm(J_ad - J_closed) <= 1e-12 * scale
    assert np.linalg.norm(J_fd - J_closed) <= 1e-6 * scale


def test_jacobian_on_random_poses_all_states():
    """Paper robot at random poses, each cable on every admissible branch."""
    robot = wj.paper_robot()
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(20):
        R = _random_rotation(rng)
        s_free = None
        for lam in (-1, 0, 1):
            lam_v = np.full(4, lam)
            try:
                s_free = wj.initial_state(robot, R, lam_v, np.ones(4, int) * (lam != 0))
            except ValueError:
                continue
            out = pose_kinematics(robot, R, s_free.lam, s_free.w)
            J_ad = jacobian_autodiff(robot, jnp.asarray(R), s_free.lam, s_free.w)
            rel = np.linalg.norm(J_ad - out.jacobian) / np.linalg.norm(out.jacobian)
            worst = max(worst, float(rel))
    assert worst < 1e-12


def test_gradient_of_rollout_loss_matches_central_differences():
    """d/d(P, h, rA) of a loss over a whole rollout (wraps and transitions) vs central FD."""
    robot = wj.paper_robot()
    theta, R = wj.paper_trajectory("z", step_deg=1.25)
    state0 = wj.paper_initial_state(robot)

    leaves, treedef = jax.tree_util.tree_flatten(robot)

    @jax.jit
    def loss(params):
        # Robot leaves are (a, P, rA, h); rebuild the pytree with the perturbed ones.
        r = jax.tree_util.tree_unflatten(treedef, [leaves[0], *params])
        _, out = wj.rollout(r, R, state0)
        return jnp.mean(out.length**2) + jnp.mean(out.jacobian[..., 2] ** 2)

    params = (robot.P, robot.rA, robot.h)
    grads = jax.grad(loss)(params)
    eps = 1e-6
    rng = np.random.default_rng(0)
    for k, (p, g) in enumerate(zip(params, grads, strict=True)):
        for _ in range(3):
            d = rng.normal(size=p.shape)
            plus = list(params)
            minus = list(params)
            plus[k] = p + eps * d
            minus[k] = p - eps * d
            fd = (loss(tuple(plus)) - loss(tuple(minus))) / (2 * eps)
            ad = float(jnp.sum(g * d))
            assert abs(fd - ad) <= 1e-6 * max(1.0, abs(ad)), (k, fd, ad)


@pytest.mark.slow
def test_grad_of_robot_pytree_is_robot_shaped():
    robot = wj.paper_robot()
    _, R = wj.paper_trajectory("z", step_deg=10.0)
    s0 = wj.paper_initial_state(robot)

    def loss(r):
        return jnp.sum(wj.rollout(r, R, s0)[1].length)

    g = jax.jit(jax.grad(loss))(robot)
    assert isinstance(g, wj.Robot)
    assert g.P.shape == (4, 3) and g.h.shape == (4,) and g.rA.shape == (4,)
    # d length / d P_i = u_i (envelope theorem), summed over the samples.
    _, out = wj.rollout(robot, R, s0)
    np.testing.assert_allclose(g.P, np.asarray(out.direction).sum(0), atol=1e-10)
