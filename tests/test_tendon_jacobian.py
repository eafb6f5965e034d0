"""Closed-form tendon Jacobian (envelope theorem) and the moving-frame kinematics (issue 9).

References, independent of the closed form: MuJoCo's ten_J (mj_tendon), forward-mode autodiff
of the lengths through q (+) v (mj_integratePos), central finite differences, and MuJoCo's
xpos / xmat for the collapsed frames. The tree model has every joint type (free, ball, slide,
hinge with anchors and references, several joints on one body) and a cylinder and a sphere.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from test_tendon import mujoco_tendons
from test_tree import TREE_XML, random_qpos

import wrapjax as wj
from tests.mjcf_models import SITES_XML, WRAP_XML
from wrapjax._src.kernels.surface import WrapSegmentState
from wrapjax._src.tendon.paths import tendon_jacobian, tendon_kinematics, tendon_lengths
from wrapjax._src.tree.kinematics import body_offsets, frame_plan, integrate_pos, moving_frames

N_Q = 1000
# (the sites-only model is compared with MuJoCo in test_tendon.py)
MODELS = {"tree": TREE_XML, "wraps": WRAP_XML}


@jax.jit
def _closed_and_autodiff(model, Q):
    def one(q):
        k = tendon_kinematics(model, q)
        st = k.state

        def lengths(v):
            return tendon_lengths(model, integrate_pos(model, q, v), st).length

        J_ad = jax.jacfwd(lengths)(jnp.zeros((model.nv,), q.dtype))
        return k.lengths.length, k.jacobian, J_ad, k.state

    return jax.vmap(one)(Q)


@pytest.fixture(scope="module", params=list(MODELS))
def evaluated(request):
    src = MODELS[request.param]
    m = mujoco.MjModel.from_xml_string(src)
    model = wj.load_mjcf(src)
    Q = random_qpos(m, N_Q, np.random.default_rng(60))
    return m, model, Q, mujoco_tendons(m, Q), _closed_and_autodiff(model, jnp.asarray(Q))


@pytest.mark.slow
def test_closed_form_jacobian_matches_mujoco_ten_J(evaluated):
    m, model, Q, (L_ref, J_ref), (L, J, _, st) = evaluated
    np.testing.assert_allclose(L, L_ref, rtol=1e-9, atol=0)
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-9)
    assert np.abs(J_ref).max() > 0.1


@pytest.mark.slow
def test_closed_form_jacobian_matches_autodiff(evaluated):
    m, model, Q, _, (_, J, J_ad, _) = evaluated
    np.testing.assert_allclose(J, J_ad, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_closed_form_jacobian_matches_central_differences(evaluated):
    m, model, Q, _, (_, J, _, st) = evaluated
    n, h = 50, 1e-6
    states = jax.tree_util.tree_map(lambda x: x[:n], WrapSegmentState(*st))

    @jax.jit
    def fd(Q, states):
        def one(q, s):
            def col(e):
                lp = tendon_lengths(model, integrate_pos(model, q, e), s).length
                lm = tendon_lengths(model, integrate_pos(model, q, -e), s).length
                return (lp - lm) / (2 * h)

            return jax.vmap(col, out_axes=-1)(h * jnp.eye(model.nv))

        return jax.vmap(one)(Q, states)

    np.testing.assert_allclose(J[:n], fd(jnp.asarray(Q[:n]), states), rtol=0, atol=1e-7)


@pytest.mark.slow
def test_kinematics_in_one_pass_equals_the_separate_functions(evaluated):
    m, model, Q, _, (L, J, _, st) = evaluated
    for q in Q[:5]:
        q = jnp.asarray(q)
        s = wj.tendon_state(model, q)
        # tendon_state is one jitted program (fused differently): angles equal to rounding
        for a, b in zip(s, WrapSegmentState(*tendon_kinematics(model, q).state), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-14, atol=1e-15)
        s = WrapSegmentState(*s)
        k = tendon_kinematics(model, q, s)
        np.testing.assert_allclose(k.lengths.length, tendon_lengths(model, q, s).length, rtol=1e-15)
        np.testing.assert_allclose(k.jacobian, tendon_jacobian(model, q, s), rtol=0, atol=1e-15)


@pytest.mark.slow
def test_closed_form_jacobian_vmap_equals_loop(evaluated):
    m, model, Q, _, (_, J, _, _) = evaluated
    one = jax.jit(lambda q: tendon_kinematics(model, q).jacobian)
    for i in range(0, N_Q, 250):
        Ji = one(jnp.asarray(Q[i]))
        np.testing.assert_allclose(J[i], Ji, rtol=0, atol=1e-14)


@pytest.mark.slow
def test_moving_frames_reproduce_mujoco_body_poses(evaluated):
    """Every body = its moving frame o its fixed offset (the static collapse) == MuJoCo."""
    m, model, Q, _, _ = evaluated
    plan = frame_plan(model)
    off_p, off_R = (np.asarray(x) for x in body_offsets(model))
    d = mujoco.MjData(m)
    f = jax.jit(lambda q: moving_frames(model, q).frames[1:])
    for q in Q[:20]:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        frames = [None] + list(f(jnp.asarray(q)))
        for b in range(1, model.nbody):
            F = frames[plan.frame_of[b]]
            if F is None:
                p, R = np.zeros(3), np.eye(3)
            else:
                p, R = np.asarray(F.p), np.asarray(F.R)
            np.testing.assert_allclose(p + R @ off_p[b], d.xpos[b], rtol=0, atol=1e-12)
            np.testing.assert_allclose(R @ off_R[b], d.xmat[b].reshape(3, 3), rtol=0, atol=1e-12)


def test_frame_plan_collapses_jointless_chains():
    import os

    from tests.mjcf_models import MYO

    model = wj.load_mjcf(os.path.join(MYO, "elbow/myoelbow_2dof6muscles.xml"))
    plan = frame_plan(model)
    assert model.nbody == 29 and len(plan.frames) == 2  # two hinges: two moving frames
    assert plan.dofs[1] == {0} and plan.dofs[2] == {0, 1}


@pytest.mark.compile_budget(120)  # eager calls (one small program per op): a fresh model
def test_jacobian_of_a_tendon_within_one_body_is_exactly_zero():
    model = wj.load_mjcf(SITES_XML)
    J = tendon_jacobian(model, model.qpos0, WrapSegmentState(*wj.tendon_state(model, model.qpos0)))
    assert np.all(np.asarray(J)[2] == 0.0)  # "same_body": no dof moves one piece end only
