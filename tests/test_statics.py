"""Statics: structure matrix, wrench closure, feasibility and tension distribution."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog, minimize

import wrapjax as wj
from wrapjax._src.statics.structure import (
    LinkWeight,
    external_torque,
    straight_interference,
    structure_matrix,
)
from wrapjax._src.statics.tension import tension_distribution, wrench_closure, wrench_feasible

_closure = jax.jit(wrench_closure)


def _ref_margin(W):
    m = W.shape[1]
    c = np.zeros(m + 1)
    c[-1] = -1
    r = linprog(
        c,
        A_ub=np.hstack([-np.eye(m), np.ones((m, 1))]),
        b_ub=np.zeros(m),
        A_eq=np.hstack([W, np.zeros((3, 1))]),
        b_eq=np.zeros(3),
        bounds=[(None, 1)] * m + [(-1, None)],
    )
    return max(-r.fun, 0.0)


def test_structure_matrix_is_minus_jacobian_transpose():
    robot = wj.paper_robot()
    _, R = wj.paper_trajectory("tilted", step_deg=5.0)
    _, out = jax.jit(wj.rollout)(robot, R, wj.paper_initial_state(robot, R[0]))
    for t in (0, 10, 40):
        sl = jax.tree_util.tree_map(lambda x, t=t: x[t], out)
        W = structure_matrix(sl)
        assert W.shape == (3, 4)
        np.testing.assert_allclose(W, -sl.jacobian.T, atol=1e-12)


def test_symmetric_four_cables_closure_inside():
    # Unit torque directions +-x, and +-(y+z), +-(y-z) combined: a positive null vector.
    W = np.array([[1.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0], [1.0, 1.0, -1.0, -1.0]])
    res = _closure(jnp.asarray(W))
    assert bool(res.closure) and bool(res.rank_ok)
    np.testing.assert_allclose(res.margin, 1.0, atol=1e-12)  # equal tensions are internal
    np.testing.assert_allclose(W @ np.asarray(res.tension), 0.0, atol=1e-12)


def test_all_cables_one_side_outside():
    W = np.array([[1.0, 2.0, 0.5, 1.0], [0.2, -0.1, 0.3, 0.0], [0.1, 0.0, -0.2, 0.3]])
    res = _closure(jnp.asarray(W))  # x-torques all positive: no internal tension
    assert not bool(res.closure) and float(res.margin) == 0.0


def test_rank_deficient_not_closure():
    W = np.array([[1.0, -1.0, 1.0, -1.0], [1.0, 1.0, -1.0, -1.0], [0.0, 0.0, 0.0, 0.0]])
    res = _closure(jnp.asarray(W))
    assert not bool(res.rank_ok) and not bool(res.closure) and float(res.margin) == 0.0


@pytest.mark.parametrize("m", [4, 6])
def test_closure_margin_vs_scipy(m):
    rng = np.random.default_rng(m)
    Ws = rng.normal(size=(60, 3, m))
    res = jax.jit(jax.vmap(wrench_closure))(jnp.asarray(Ws))
    ref = np.array([_ref_margin(W) for W in Ws])
    np.testing.assert_allclose(res.margin, ref, atol=1e-8)
    assert 0 < np.mean(ref > 0) < 1  # both inside and outside cases
    np.testing.assert_array_equal(np.asarray(res.closure), ref > 1e-8)


@pytest.mark.slow
def test_feasible_and_min_norm_vs_scipy():
    rng = np.random.default_rng(3)
    m, N, lo, hi = 6, 40, 0.1, 2.0
    Ws = rng.normal(size=(N, 3, m))
    wext = rng.normal(size=(N, 3)) * rng.uniform(0, 3, size=(N, 1))
    f = jax.jit(jax.vmap(lambda W, w: tension_distribution(W, w, lo, hi)))
    res = f(jnp.asarray(Ws), jnp.asarray(wext))
    feas1 = jax.jit(jax.vmap(lambda W, w: wrench_feasible(W, w, lo, hi).feasible))(Ws, wext)
    assert not np.isnan(np.asarray(res.tension)).any()
    n_ok = 0
    for i in range(N):
        lp = linprog(np.zeros(m), A_eq=Ws[i], b_eq=-wext[i], bounds=[(lo, hi)] * m)
        assert (lp.status == 0) == bool(res.feasible[i]) == bool(feas1[i]), i
        T = np.asarray(res.tension[i])
        assert np.all(T >= lo - 1e-9) and np.all(T <= hi + 1e-9)
        if lp.status == 0:
            n_ok += 1
            q = minimize(
                lambda x: x @ x,
                lp.x,
                jac=lambda x: 2 * x,
                method="SLSQP",
                constraints=[
                    {
                        "type": "eq",
                        "fun": lambda x, i=i: Ws[i] @ x + wext[i],
                        "jac": lambda x, i=i: Ws[i],
                    }
                ],
                bounds=[(lo, hi)] * m,
                options={"ftol": 1e-15, "maxiter": 500},
            )
            np.testing.assert_allclose(T, q.x, atol=1e-6)
            assert float(res.residual[i]) < 1e-9
    assert 0 < n_ok < N


def test_bounds_refused_before_tracing():
    W = jnp.ones((3, 4))
    with pytest.raises(ValueError, match="t_min"):
        wrench_feasible(W, jnp.zeros(3), -1.0, 2.0)
    with pytest.raises(ValueError, match=r"cable 1: t_min.*t_max"):
        tension_distribution(W, jnp.zeros(3), 3.0, 2.0)
    with pytest.raises(ValueError, match="t_max"):
        wrench_feasible(W, jnp.zeros(3), 0.0, [1.0, 2.0])
    with pytest.raises(ValueError, match="W: expected"):
        wrench_closure(jnp.ones((3, 3)))


def test_link_weight_torque():
    w = LinkWeight(mass=2.0, com=(0.0, 0.0, 10.0), gravity=(0.0, 0.0, -9.81))
    np.testing.assert_allclose(external_torque(w, jnp.eye(3)), 0.0, atol=1e-12)
    tau = external_torque(w, wj.rot_y(jnp.pi / 2))  # com along +x: torque about +y
    np.testing.assert_allclose(tau, [0.0, 2.0 * 9.81 * 10.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(external_torque(LinkWeight(), wj.rot_x(0.3)), 0.0)
    with pytest.raises(ValueError, match="weight.mass"):
        external_torque(LinkWeight(mass=-1.0), jnp.eye(3))
    with pytest.raises(ValueError, match="weight.com"):
        external_torque(LinkWeight(com=(1.0, 2.0)), jnp.eye(3))


def test_straight_interference():
    robot = wj.paper_robot()
    cut = np.asarray(straight_interference(robot, jnp.eye(3)))
    assert not cut.any()  # at R = I every straight cable clears the link
    cut = np.asarray(straight_interference(robot, wj.rot_z(jnp.pi)))
    assert cut[0] and cut[2]  # half a turn: cables 1 and 3 would pass through the link
    short = robot.replace(L=24.2)
    far = wj.Robot(a=1.0, P=[[39, 0, 100.0]] * 4, rA=[np.pi, 0, 1, 2], h=[24.2, 1, 2, 3], L=24.2)
    assert bool(straight_interference(short, wj.rot_z(jnp.pi))[0])
    # Cable 0 of `far` starts inwards at the top end and rises: it leaves over the end cap.
    assert not bool(straight_interference(far, jnp.eye(3))[0])
