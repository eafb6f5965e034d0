"""Tree model and forward kinematics against MuJoCo's mj_kinematics (issue 9)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from corpus_models import random_qpos  # noqa: F401  (moved there; tests import it from here)

import wrapjax as wj
from wrapjax._src.tree.kinematics import integrate_pos, site_positions, surface_frames
from wrapjax._src.tree.model import Model, PathElement

# Every joint type, several joints on one body, joint anchors, body and site rotations, a
# hinge and a slide with a reference (qpos0 != 0), a free body and a nested ball.
TREE_XML = """
<mujoco model="tree">
  <compiler angle="radian"/>
  <worldbody>
    <site name="w0" pos="0.3 -0.2 0.1"/>
    <body name="a" pos="0.1 0.2 0.3" euler="0.3 -0.2 0.5">
      <joint name="h1" type="hinge" axis="0.3 0.5 0.8" pos="0.05 -0.02 0.1" ref="0.4"/>
      <site name="sa" pos="0.2 0.1 -0.1" euler="0.1 0.2 0.3"/>
      <geom name="cyl" type="cylinder" size="0.05 0.2" pos="0.1 0 0" euler="0.4 0 0.2"/>
      <body name="b" pos="0.3 0 0.1" quat="0.9 0.1 0.3 -0.2">
        <joint name="s1" type="slide" axis="1 0.2 -0.4" ref="0.05" pos="0.1 0 0"/>
        <joint name="h2" type="hinge" axis="0 1 0" pos="-0.1 0.03 0.02"/>
        <joint name="h3" type="hinge" axis="1 0 0"/>
        <site name="sb" pos="0.1 0.2 0.3"/>
        <geom name="sph" type="sphere" size="0.04" pos="0 0.05 0"/>
        <body name="c" pos="0 0.2 0" euler="0 0.7 0">
          <joint name="b1" type="ball" pos="0.02 0.03 -0.04"/>
          <joint name="s2" type="slide" axis="0 0 1"/>
          <site name="sc" pos="0.05 -0.1 0.2" quat="0.5 0.5 0.5 0.5"/>
          <geom type="capsule" size="0.01 0.05"/>
        </body>
      </body>
    </body>
    <body name="f" pos="1 2 3">
      <freejoint name="free"/>
      <site name="sf" pos="0.1 0.1 -0.3"/>
      <geom type="box" size="0.1 0.1 0.1"/>
      <body name="g" pos="0.2 0 0" euler="0.2 0.1 0">
        <joint name="b2" type="ball"/>
        <site name="sg" pos="0 0.3 0"/>
        <geom type="sphere" size="0.01"/>
      </body>
    </body>
  </worldbody>
  <tendon>
    <spatial name="t1">
      <site site="w0"/>
      <geom geom="cyl"/>
      <site site="sb"/>
      <geom geom="sph"/>
      <site site="sc"/>
    </spatial>
  </tendon>
</mujoco>
"""

N_Q = 300


def mujoco_kinematics(m: mujoco.MjModel, Q: np.ndarray):
    d = mujoco.MjData(m)
    out = {"xpos": [], "xmat": [], "site_xpos": [], "geom_xpos": [], "geom_xmat": []}
    for q in Q:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out["xpos"].append(d.xpos.copy())
        out["xmat"].append(d.xmat.reshape(-1, 3, 3).copy())
        out["site_xpos"].append(d.site_xpos.copy())
        out["geom_xpos"].append(d.geom_xpos.copy())
        out["geom_xmat"].append(d.geom_xmat.reshape(-1, 3, 3).copy())
    return {k: np.array(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def tree():
    m = mujoco.MjModel.from_xml_string(TREE_XML)
    return m, wj.load_mjcf(TREE_XML)


def test_tree_has_every_joint_type(tree):
    m, model = tree
    assert set(model.jnt_type) == {"free", "ball", "slide", "hinge"}
    assert (model.nq, model.nv) == (m.nq, m.nv)
    assert model.jnt_qposadr == tuple(m.jnt_qposadr)
    assert model.jnt_dofadr == tuple(m.jnt_dofadr)
    assert np.any(np.asarray(model.qpos0)[[0, 1]] != 0)  # references used


def test_body_poses_match_mj_kinematics(tree):
    m, model = tree
    Q = random_qpos(m, N_Q, np.random.default_rng(0))
    ref = mujoco_kinematics(m, Q)

    @jax.jit
    def fk(model, Q):
        def one(q):
            p = wj.body_poses(model, q)
            return p, site_positions(model, p), surface_frames(model, p)

        return jax.vmap(one)(Q)

    poses, sites, (gpos, gmat) = fk(model, jnp.asarray(Q))
    np.testing.assert_allclose(poses.xpos, ref["xpos"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(poses.xmat, ref["xmat"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(sites, ref["site_xpos"], rtol=0, atol=1e-12)
    gid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in model.wrap_names]
    np.testing.assert_allclose(gpos, ref["geom_xpos"][:, gid], rtol=0, atol=1e-12)
    np.testing.assert_allclose(gmat, ref["geom_xmat"][:, gid], rtol=0, atol=1e-12)


def test_integrate_pos_matches_mujoco(tree):
    m, model = tree
    rng = np.random.default_rng(1)
    Q = random_qpos(m, 50, rng)
    V = rng.normal(size=(50, m.nv)) * 0.7
    got = jax.jit(jax.vmap(lambda q, v: integrate_pos(model, q, v)))(Q, V)
    for q, v, g in zip(Q, V, np.asarray(got), strict=True):
        ref = q.copy()
        mujoco.mj_integratePos(m, ref, v, 1.0)
        np.testing.assert_allclose(g, ref, rtol=0, atol=1e-13)


def test_integrate_pos_zero_tangent_is_identity_with_finite_gradient(tree):
    m, model = tree
    q = jnp.asarray(random_qpos(m, 1, np.random.default_rng(2))[0])
    step = jax.jit(lambda v: integrate_pos(model, q, v))
    np.testing.assert_allclose(step(jnp.zeros(m.nv)), q, atol=1e-15)
    J = jax.jit(jax.jacfwd(step))(jnp.zeros(m.nv))
    assert np.all(np.isfinite(J))


def test_model_is_a_pytree_with_static_structure(tree):
    _, model = tree
    leaves, treedef = jax.tree_util.tree_flatten(model)
    assert all(isinstance(x, jax.Array) for x in leaves)
    back = jax.tree_util.tree_unflatten(treedef, leaves)
    assert back.jnt_type == model.jnt_type and back.tendons == model.tendons
    # Differentiable leaves: d site position / d site_pos is the body rotation.
    q = jnp.asarray(np.asarray(model.qpos0))

    def f(model):
        return site_positions(model, wj.body_poses(model, q))[3, 0]

    g = jax.jit(jax.grad(f))(model)
    R = jax.jit(wj.body_poses)(model, q).xmat[model.site_body[3]]
    np.testing.assert_allclose(g.site_pos[3], R[0], atol=1e-14)


def _tiny(**kw):
    base = dict(
        body_parent=[-1, 0],
        body_pos=np.zeros((2, 3)),
        body_quat=np.tile([1.0, 0, 0, 0], (2, 1)),
        jnt_type=["hinge"],
        jnt_body=[1],
        jnt_axis=[[0, 0, 1.0]],
        site_body=[0, 1],
        site_pos=[[1.0, 0, 0], [0, 1.0, 0]],
        tendons=[[PathElement("site", 0), PathElement("site", 1)]],
    )
    base.update(kw)
    return Model(**base)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(body_parent=[-1, 1]), r"body_parent\[1\]"),
        (dict(body_quat=[[1.0, 0, 0, 0], [2.0, 0, 0, 0]]), r"body_quat\[1\].*unit"),
        (dict(jnt_type=["screw"]), r"jnt_type\[0\] = 'screw'"),
        (dict(jnt_axis=[[0, 0, 2.0]]), "jnt_axis.*unit"),
        (dict(site_pos=[[1.0, 0, 0]]), r"site_pos: expected shape \(2, 3\)"),
        (dict(site_body=[0, 5]), r"site_body\[1\] = 5"),
        (dict(tendons=[[PathElement("site", 0)]]), "tendon 1: .*at least two"),
        (dict(tendons=[[PathElement("site", 0), PathElement("site", 7)]]), "tendon 1, element 2"),
        (
            dict(tendons=[[PathElement("site", 0), PathElement("pulley", 0)]]),
            "tendon 1, element 2",
        ),
        (dict(jnt_range=[[1.0, -1.0]], jnt_limited=[True]), "lower > upper"),
        (dict(body_pos=[[0, 0, 0], [np.nan, 0, 0]]), "body_pos: non-finite"),
    ],
)
def test_model_validation_names_the_field(kw, match):
    with pytest.raises((ValueError, TypeError), match=match):
        _tiny(**kw)


def test_body_poses_rejects_wrong_q_shape(tree):
    _, model = tree
    with pytest.raises(ValueError, match=r"q: expected shape \(20,\)"):
        wj.body_poses(model, jnp.zeros(3))
