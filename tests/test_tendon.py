"""Spatial tendon lengths, Jacobians and rollouts of MJCF models against MuJoCo (issue 9)."""

import functools
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from corpus_models import mujoco_tendons  # noqa: F401  (moved there; tests import it from here)
from test_tree import random_qpos

import wrapjax as wj
from tests.mjcf_models import MYO, SITES_XML, WRAP_XML
from wrapjax._src.kernels.surface import WrapSegmentState
from wrapjax._src.tendon.paths import tendon_jacobian, tendon_lengths
from wrapjax._src.tree.kinematics import integrate_pos

N_Q = 1000


@jax.jit
def ours_memoryless(model, Q):
    """Lengths, Jacobians, validity and states at each q with MuJoCo's memoryless choice."""

    def one(q):
        st = wj.tendon_state(model, q)
        s = WrapSegmentState(*st)
        tl = tendon_lengths(model, q, s)
        return tl.length, tendon_jacobian(model, q, s), tl.valid, st

    return jax.vmap(one)(Q)


def central_fd_jacobian(model, Q, state, h=1e-6):
    """(T, ntendon, nv) central differences of the lengths along q (+) (+-h e_k)."""
    nv = model.nv

    @jax.jit
    def fd(Q, state):
        def one(q, st):
            def col(e):
                lp = tendon_lengths(model, integrate_pos(model, q, e), st).length
                lm = tendon_lengths(model, integrate_pos(model, q, -e), st).length
                return (lp - lm) / (2 * h)

            return jax.vmap(col, out_axes=-1)(h * jnp.eye(nv))

        return jax.vmap(one)(Q, state)

    return fd(Q, state)


@pytest.fixture(scope="module")
def sites_model():
    m = mujoco.MjModel.from_xml_string(SITES_XML)
    return m, wj.load_mjcf(SITES_XML)


@pytest.fixture(scope="module")
def sites_eval(sites_model):
    m, model = sites_model
    Q = random_qpos(m, N_Q, np.random.default_rng(10))
    return Q, mujoco_tendons(m, Q), ours_memoryless(model, jnp.asarray(Q))


def test_sites_and_pulleys_match_mujoco(sites_model, sites_eval):
    m, model = sites_model
    assert model.nwrap == 0 and model.ntendon == 3
    Q, (L_ref, J_ref), (L, J, valid, _) = sites_eval
    np.testing.assert_allclose(L, L_ref, rtol=1e-9, atol=0)
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-9)
    assert np.all(valid)
    # Not trivially zero: two tendons move, the one within a single body does not.
    assert np.all(np.abs(J_ref[:, :2]).max(axis=(0, 2)) > 0.1)
    np.testing.assert_allclose(L[:, 2], L[0, 2], rtol=1e-14)


def test_pulley_branches_are_divided_by_hand(sites_model, sites_eval):
    """Independent NumPy check of the pulley rule on MuJoCo's site positions."""
    m, model = sites_model
    Q, _, (L, _, _, _) = sites_eval
    Q = Q[:20]
    d = mujoco.MjData(m)

    def s(name):
        return d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)]

    for k, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        dist = lambda a, b: np.linalg.norm(s(a) - s(b))  # noqa: E731
        ref = dist("w1", "sa") + dist("sa", "sc") / 2 + (dist("sa", "sb") + dist("sb", "sg")) / 3
        np.testing.assert_allclose(L[k, 1], ref, rtol=1e-12)


def test_sites_jacobian_matches_central_differences(sites_model, sites_eval):
    m, model = sites_model
    Q, _, (_, J, _, st) = sites_eval
    J_fd = central_fd_jacobian(
        model,
        jnp.asarray(Q[:100]),
        jax.tree_util.tree_map(lambda x: x[:100], WrapSegmentState(*st)),
    )
    J = J[:100]
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-8)


@pytest.mark.slow
def test_tendon_rollout_without_wraps_is_the_pointwise_result(sites_model, sites_eval):
    m, model = sites_model
    Q, _, (L, J, _, _) = sites_eval
    Q = jnp.asarray(Q)
    st0 = wj.tendon_state(model, Q[0])
    st_T, out = jax.jit(wj.tendon_rollout)(model, Q, st0)
    np.testing.assert_allclose(out.length, L, rtol=1e-14)
    np.testing.assert_allclose(out.jacobian, J, rtol=0, atol=1e-14)
    assert out.length.shape == (N_Q, 3) and out.jacobian.shape == (N_Q, 3, m.nv)
    assert out.side.shape == (N_Q, 0) and np.all(out.valid)
    assert st_T.side.shape == (0,)


def test_rollout_input_errors(sites_model):
    m, model = sites_model
    st0 = wj.tendon_state(model, jnp.asarray(m.qpos0))
    with pytest.raises(ValueError, match=r"Q: expected shape \(T, 18\)"):
        wj.tendon_rollout(model, jnp.zeros((4, 3)), st0)
    with pytest.raises(TypeError, match="state0: expected a wrapjax.TendonState"):
        wj.tendon_rollout(model, jnp.zeros((4, 18)), (1, 2))
    with pytest.raises(TypeError, match="model: expected a wrapjax.Model"):
        wj.tendon_state("model.xml", jnp.zeros(18))


def myo_path(rel: str) -> str:
    return os.path.join(MYO, rel)


WRAP_MODELS = {
    "wraps": WRAP_XML,
    "myoelbow_2dof6muscles": myo_path("elbow/myoelbow_2dof6muscles.xml"),
    "myofinger_v0": myo_path("finger/myofinger_v0.xml"),
}


@pytest.fixture(
    scope="module",
    params=[pytest.param(k, marks=() if k == "wraps" else pytest.mark.slow) for k in WRAP_MODELS],
)
def wrap_eval(request):
    src = WRAP_MODELS[request.param]
    if src.lstrip().startswith("<"):
        m = mujoco.MjModel.from_xml_string(src)
    else:
        m = mujoco.MjModel.from_xml_path(src)
    model = wj.load_mjcf(src)
    Q = random_qpos(m, N_Q, np.random.default_rng(20))
    return request.param, m, model, Q, mujoco_tendons(m, Q), ours_memoryless(model, jnp.asarray(Q))


@pytest.mark.slow
def test_wrapped_tendons_match_mujoco(wrap_eval):
    name, m, model, Q, (L_ref, J_ref), (L, J, valid, st) = wrap_eval
    np.testing.assert_allclose(L, L_ref, rtol=1e-9, atol=0)
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-9)
    side = np.asarray(st.side)
    # Every wrap segment is seen both straight and wrapped, or wrapped on both sides, over the
    # random configurations (the comparison covers the transitions of MuJoCo's choice).
    seen = [set(np.unique(side[:, k])) for k in range(model.nwrap)]
    assert sum(len(s) >= 2 for s in seen) >= model.nwrap // 2, seen
    assert np.mean(valid) > 0.5


@pytest.mark.slow
def test_wrapped_jacobian_matches_central_differences(wrap_eval):
    name, m, model, Q, _, (_, J, valid, st) = wrap_eval
    n = 100
    J_fd = central_fd_jacobian(
        model, jnp.asarray(Q[:n]), jax.tree_util.tree_map(lambda x: x[:n], WrapSegmentState(*st))
    )
    np.testing.assert_allclose(J[:n], J_fd, rtol=0, atol=1e-7)


def smooth_trajectory(m: mujoco.MjModel, T: int, rng: np.random.Generator):
    """(T, nq) trajectory q(t) = q0 (+) s(t) v with a smooth s in [0, 1] (so q[t+1] = q[t] (+)
    (s[t+1] - s[t]) v exactly), 1-dof joints kept inside their ranges; returns (Q, ds, v)."""
    q0 = random_qpos(m, 1, rng)[0]
    lo = np.full(m.nv, -1.5)
    hi = np.full(m.nv, 1.5)
    for j in range(m.njnt):
        if m.jnt_limited[j] and m.jnt_type[j] in (2, 3):  # slide, hinge
            a, d = m.jnt_qposadr[j], m.jnt_dofadr[j]
            q0[a] = rng.uniform(*m.jnt_range[j])
            lo[d], hi[d] = m.jnt_range[j][0] - q0[a], m.jnt_range[j][1] - q0[a]
    v = rng.uniform(lo, hi)
    s = 0.5 - 0.5 * np.cos(np.pi * np.linspace(0.0, 1.0, T))
    Q = np.zeros((T, m.nq))
    for t in range(T):
        mujoco.mj_integratePos(m, qt := q0.copy(), v, s[t])
        Q[t] = qt
    return Q, np.diff(s), v


@pytest.fixture(scope="module")
def wrap_model():
    return mujoco.MjModel.from_xml_string(WRAP_XML), wj.load_mjcf(WRAP_XML)


# Dense trajectories (wrap angles move by < 0.01 rad per sample): max_step_rad = 0.05 rad.
MAX_STEP_RAD = 0.05
rollout_jit = jax.jit(functools.partial(wj.tendon_rollout, max_step_rad=MAX_STEP_RAD))
# One trajectory length for every rollout of the wrap model (one compilation).
T_ROLL = 500


@pytest.mark.slow
def test_rollout_dense_trajectory_is_continuous_with_its_jacobian(wrap_model):
    """Along dense smooth trajectories every valid step changes each length by what the
    Jacobian predicts (to second order): no snapping through the wrap transitions."""
    m, model = wrap_model
    rng = np.random.default_rng(30)
    n_change, n_valid = 0, 0
    for _ in range(3):
        Q, ds, v = smooth_trajectory(m, T_ROLL, rng)
        st0 = wj.tendon_state(model, jnp.asarray(Q[0]))
        _, out = rollout_jit(model, jnp.asarray(Q), st0)
        L, J, side = np.asarray(out.length), np.asarray(out.jacobian), np.asarray(out.side)
        valid = np.asarray(out.valid)
        ok = valid[1:] & valid[:-1]  # (T - 1, ntendon) steps between two valid samples
        ten = np.asarray([w.tendon for w in model.wrap_segments])
        changed = side[1:] != side[:-1]
        n_change += int(np.sum(changed & ok[:, ten]))
        n_valid += int(ok.sum())
        dL = np.diff(L, axis=0)
        dv = ds[:, None] * v[None, :]  # (T - 1, nv) tangent step
        pred0 = np.einsum("tiv,tv->ti", J[:-1], dv)
        pred_trap = 0.5 * (pred0 + np.einsum("tiv,tv->ti", J[1:], dv))
        step = np.abs(dv).max()
        assert np.all((np.abs(dL) <= np.abs(pred0) + 50 * step**2)[ok])
        assert np.abs(dL - pred_trap)[ok].max() <= 50 * step**2
    assert n_valid > 0.6 * 3 * (T_ROLL - 1) * model.ntendon
    assert n_change >= 3  # the trajectories go through wrap transitions while valid


@pytest.mark.slow
def test_rollout_agrees_with_mujoco_where_the_side_is_mujocos(wrap_model):
    m, model = wrap_model
    Q, _, _ = smooth_trajectory(m, T_ROLL, np.random.default_rng(31))
    st0 = wj.tendon_state(model, jnp.asarray(Q[0]))
    _, out = rollout_jit(model, jnp.asarray(Q), st0)
    L_ref, J_ref = mujoco_tendons(m, Q)
    _, _, _, st = ours_memoryless(model, jnp.asarray(np.concatenate([Q] * 3)[:N_Q]))
    same = np.asarray(out.side) == np.asarray(st.side)[: len(Q)]
    ten = np.asarray([w.tendon for w in model.wrap_segments])
    rows = np.ones((len(Q), model.ntendon), bool)
    for k, t in enumerate(ten):
        rows[:, t] &= same[:, k]
    assert rows.mean() > 0.5
    np.testing.assert_allclose(np.asarray(out.length)[rows], L_ref[rows], rtol=1e-9)
    np.testing.assert_allclose(np.asarray(out.jacobian)[rows], J_ref[rows], rtol=0, atol=1e-9)


@pytest.mark.slow
def test_rollout_vmap_equals_loop(wrap_model):
    m, model = wrap_model
    rng = np.random.default_rng(32)
    Qs = np.stack([smooth_trajectory(m, T_ROLL, rng)[0] for _ in range(3)])
    st0 = jax.vmap(lambda q: wj.tendon_state(model, q))(jnp.asarray(Qs[:, 0]))
    st_b, out_b = jax.jit(
        jax.vmap(lambda Q, s: wj.tendon_rollout(model, Q, s, max_step_rad=MAX_STEP_RAD))
    )(Qs, st0)
    for i in range(3):
        s_i = jax.tree_util.tree_map(lambda x, i=i: x[i], st0)
        st_i, out_i = rollout_jit(model, jnp.asarray(Qs[i]), s_i)
        for a, b in zip(out_i, out_b, strict=True):
            np.testing.assert_allclose(np.asarray(b[i]), np.asarray(a), rtol=1e-13, atol=1e-15)
        for a, b in zip(st_i, st_b, strict=True):
            np.testing.assert_allclose(np.asarray(b[i]), np.asarray(a), rtol=1e-13)


def _with_leaves(model, **changes):
    leaves, treedef = jax.tree_util.tree_flatten(model)
    names = ["body_pos", "body_quat", "jnt_axis", "jnt_pos", "jnt_range", "qpos0", "site_pos"]
    names += ["site_quat", "wrap_pos", "wrap_quat", "wrap_radius", "pulley_divisor", "path_capstan"]
    names += ["fixed_coef", "spool_angle"]
    leaves = [changes.get(n, x) for n, x in zip(names, leaves, strict=True)]
    return jax.tree_util.tree_unflatten(treedef, leaves)


@pytest.mark.slow
def test_rollout_gradients_wrt_sites_and_radii_match_finite_differences(wrap_model):
    m, model = wrap_model
    # Seed 37: along this trajectory both the cylinder and the sphere are wrapped (so the
    # radius gradients are not trivially 0) and every tendon stays valid.
    Q, _, _ = smooth_trajectory(m, T_ROLL, np.random.default_rng(37))
    Q = jnp.asarray(Q)
    st0 = wj.tendon_state(model, Q[0])
    w = jnp.asarray(np.random.default_rng(34).normal(size=(T_ROLL, model.ntendon)))

    @jax.jit
    def loss(site_pos, radius):
        mod = _with_leaves(model, site_pos=site_pos, wrap_radius=radius)
        _, out = wj.tendon_rollout(mod, Q, st0, max_step_rad=MAX_STEP_RAD)
        return jnp.sum(w * out.length)

    g_site, g_rad = jax.grad(loss, argnums=(0, 1))(model.site_pos, model.wrap_radius)
    h = 1e-6
    rng = np.random.default_rng(35)
    for _ in range(6):
        i, k = int(rng.integers(model.nsite)), int(rng.integers(3))
        e = jnp.zeros_like(model.site_pos).at[i, k].set(h)
        fd = (
            loss(model.site_pos + e, model.wrap_radius)
            - loss(model.site_pos - e, model.wrap_radius)
        ) / (2 * h)
        np.testing.assert_allclose(g_site[i, k], fd, rtol=1e-6, atol=1e-7)
    for i in range(model.wrap_radius.shape[0]):
        e = jnp.zeros_like(model.wrap_radius).at[i].set(h)
        fd = (
            loss(model.site_pos, model.wrap_radius + e)
            - loss(model.site_pos, model.wrap_radius - e)
        ) / (2 * h)
        np.testing.assert_allclose(g_rad[i], fd, rtol=1e-6, atol=1e-7)
        assert abs(float(g_rad[i])) > 1e-3  # the radii matter along this trajectory
