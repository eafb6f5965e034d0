"""MuJoCo's fixed tendons (`<fixed><joint joint=... coef=.../></fixed>`).

A fixed tendon's length is ``sum_j coef_j * qpos_j`` over its hinge / slide joints (raw qpos:
MuJoCo's mj_tendon does not subtract qpos0) and its ten_J the coefficients at the joints'
dofs. References: MuJoCo's ten_length / ten_J (mj_tendon), the formula written here, central
differences. Two small models: one with fixed tendons only, one mixing fixed and spatial
tendons (a wrap, hinge and slide joints, a ball joint ahead of them to shift the qpos and dof
addresses, joints with a nonzero ref so that qpos0 != 0).
"""

import json

import jax
import jax.numpy as jnp
import matplotlib
import mujoco
import numpy as np
import pytest
from test_tendon import central_fd_jacobian, mujoco_tendons
from test_tree import random_qpos

import wrapjax as wj
from tests.mjcf_models import model_kwargs
from wrapjax._src.kernels.surface import WrapSegmentState
from wrapjax._src.tendon import paths
from wrapjax._src.tendon.pose import _check_lengths
from wrapjax._src.tree.model import PathElement
from wrapjax.cli import main

matplotlib.use("Agg")

FIXED_XML = """
<mujoco model="fixed">
  <compiler angle="radian"/>
  <worldbody>
    <body name="b1">
      <joint name="q1" type="hinge" axis="0 0 1" ref="0.3"/>
      <geom size="0.05"/>
      <body name="b2" pos="0.2 0 0">
        <joint name="ball" type="ball"/>
        <geom size="0.05"/>
        <body name="b3" pos="0.2 0 0">
          <joint name="q2" type="slide" axis="1 0 0" ref="-0.1"/>
          <joint name="q3" type="hinge" axis="0 1 0"/>
          <geom size="0.05"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="a"><joint joint="q1" coef="2"/><joint joint="q3" coef="-0.5"/></fixed>
    <fixed name="b"><joint joint="q2" coef="0.25"/></fixed>
  </tendon>
</mujoco>
"""

# Tendons: fixed f1, spatial sp1 (round the cylinder), fixed f2, spatial sp2 (ball body ->
# child -> b2) and three straight tendons from the world to the ball body (so that all 7 dofs
# are observable from the 7 lengths).
MIXED_XML = """
<mujoco model="mixed">
  <compiler angle="radian"/>
  <worldbody>
    <site name="s0" pos="0 0.01 0.3"/>
    <site name="w1" pos="1.5 0.3 0.4"/>
    <site name="w2" pos="0.6 0.5 -0.3"/>
    <site name="w3" pos="1.2 -0.6 0.2"/>
    <body name="ballbody" pos="1 0 0">
      <joint name="jb" type="ball"/>
      <geom size="0.05"/>
      <site name="s3" pos="0.2 0 0"/>
      <site name="a2" pos="0 0.2 0"/>
      <site name="a3" pos="0 0 0.2"/>
      <body name="b4" pos="0.3 0 0">
        <joint name="j4" type="hinge" axis="0 0 1" ref="0.4"/>
        <geom size="0.05"/>
        <site name="s4" pos="0.1 0.1 0"/>
      </body>
    </body>
    <body name="b1">
      <joint name="j1" type="hinge" axis="0 1 0" ref="0.2"/>
      <geom name="cyl" type="cylinder" size="0.15 0.1" euler="1.5707963267948966 0 0"/>
      <body name="b2" pos="0 0 -0.3">
        <joint name="j2" type="slide" axis="0 0 1" ref="0.05" range="-0.1 0.1"/>
        <geom size="0.05"/>
        <site name="s1" pos="0.05 0 0"/>
        <body name="b3" pos="0 0 -0.1">
          <joint name="j3" type="hinge" axis="1 0 0"/>
          <geom size="0.05"/>
          <site name="s2" pos="0.05 0.02 -0.1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="f1"><joint joint="j1" coef="2"/><joint joint="j3" coef="-0.5"/></fixed>
    <spatial name="sp1"><site site="s0"/><geom geom="cyl"/><site site="s2"/></spatial>
    <fixed name="f2"><joint joint="j4" coef="1.5"/><joint joint="j2" coef="0.7"/></fixed>
    <spatial name="sp2"><site site="s3"/><site site="s4"/><site site="s1"/></spatial>
    <spatial name="t1"><site site="w1"/><site site="s3"/></spatial>
    <spatial name="t2"><site site="w2"/><site site="a2"/></spatial>
    <spatial name="t3"><site site="w3"/><site site="a3"/></spatial>
  </tendon>
</mujoco>
"""
N = 12


def _qadr(m, name):
    return int(m.jnt_qposadr[m.joint(name).id])


def _dadr(m, name):
    return int(m.jnt_dofadr[m.joint(name).id])


@pytest.fixture(scope="module")
def fixed_only():
    m = mujoco.MjModel.from_xml_string(FIXED_XML)
    return m, wj.load_mjcf(FIXED_XML)


@pytest.fixture(scope="module")
def mixed():
    m = mujoco.MjModel.from_xml_string(MIXED_XML)
    return m, wj.load_mjcf(MIXED_XML)


def test_loads_fixed_tendons_in_mujoco_order_with_coefficient_leaves(fixed_only, mixed):
    _, model = fixed_only
    assert model.tendon_type == ("fixed", "fixed") and model.nwrap == 0
    assert model.tendons == (
        (PathElement("joint", 0), PathElement("joint", 3)),
        (PathElement("joint", 2),),
    )
    np.testing.assert_array_equal(model.fixed_coef, [2.0, -0.5, 0.25])
    m, model = mixed
    assert model.tendon_type == ("fixed", "spatial", "fixed") + ("spatial",) * 4
    assert model.tendon_names[:3] == ("f1", "sp1", "f2") and model.nwrap == 1
    assert [(f.tendon, model.jnt_names[f.joint]) for f in model.fixed_elements] == [
        (0, "j1"), (0, "j3"), (2, "j4"), (2, "j2")
    ]  # fmt: skip
    # The coefficients are one pytree leaf; the structure is static.
    leaves = jax.tree_util.tree_leaves(model)
    assert any(x is model.fixed_coef for x in leaves)
    # A model without fixed tendons: the leaf is there, empty (as `spool_angle` without spools).
    sp = wj.load_mjcf(MIXED_XML.split("<tendon>")[0] + "</mujoco>")
    assert sp.fixed_coef.shape == (0,) and sp.spool_angle.shape == (0,)
    assert len(jax.tree_util.tree_leaves(sp)) == 15


def test_fixed_only_lengths_and_jacobian_equal_mujoco_and_the_formula(fixed_only):
    m, model = fixed_only
    Q = random_qpos(m, N, np.random.default_rng(3))
    L_mj, J_mj = mujoco_tendons(m, Q)
    k = wj.tendon_kinematics_batch(model, jnp.asarray(Q))
    np.testing.assert_allclose(k.lengths.length, L_mj, rtol=0, atol=1e-12)
    np.testing.assert_allclose(k.jacobian, J_mj, rtol=0, atol=1e-12)
    assert np.all(k.lengths.valid) and k.state.side.shape == (N, 0)
    # Known answer: raw qpos (qpos0 of q1 is 0.3, of q2 -0.1: not subtracted).
    q1, q2, q3 = (Q[:, _qadr(m, n)] for n in ("q1", "q2", "q3"))
    np.testing.assert_allclose(k.lengths.length[:, 0], 2 * q1 - 0.5 * q3, rtol=0, atol=1e-14)
    np.testing.assert_allclose(k.lengths.length[:, 1], 0.25 * q2, rtol=0, atol=1e-14)
    J = np.zeros((2, m.nv))
    J[0, _dadr(m, "q1")], J[0, _dadr(m, "q3")], J[1, _dadr(m, "q2")] = 2.0, -0.5, 0.25
    np.testing.assert_array_equal(k.jacobian, np.broadcast_to(J, k.jacobian.shape))
    E = wj.tendon_jacobian_entries(model)
    assert list(zip(E.tendon, E.dof, strict=True)) == [
        (0, _dadr(m, "q1")), (0, _dadr(m, "q3")), (1, _dadr(m, "q2"))
    ]  # fmt: skip


def _primitives(jaxpr) -> set[str]:
    """Names of the primitives of a jaxpr and of every jaxpr nested in its equations."""
    out = set()
    for eqn in jaxpr.eqns:
        out.add(eqn.primitive.name)
        for v in eqn.params.values():
            for sub in v if isinstance(v, (tuple, list)) else (v,):
                sub = getattr(sub, "jaxpr", sub)
                if hasattr(sub, "eqns"):
                    out |= _primitives(sub)
    return out


def test_fixed_only_traces_no_frames(fixed_only):
    """A fixed tendon reads no body frame: the traced graphs (one pose, the batch, the state
    and the rollout) hold no trigonometry of the joint angles (the frames are built lazily)."""
    m, model = fixed_only
    Q = jnp.asarray(random_qpos(m, 4, np.random.default_rng(0)))
    graphs = {
        "one": lambda: jax.make_jaxpr(lambda q: paths.tendon_kinematics(model, q))(Q[0]),
        "batch": lambda: jax.make_jaxpr(lambda Q: wj.tendon_kinematics_batch(model, Q))(Q),
        "state": lambda: jax.make_jaxpr(lambda q: wj.tendon_state(model, q))(Q[0]),
        "rollout": lambda: jax.make_jaxpr(
            lambda Q: wj.tendon_rollout(model, Q, wj.tendon_state(model, Q[0]))
        )(Q),
    }
    for name, make in graphs.items():
        prims = _primitives(make().jaxpr)
        assert not prims & {"sin", "cos", "atan2", "sqrt"}, (name, prims)


# A spatial tendon on one branch (b1 -> b2), a fixed tendon on the joints of another (c1 -> c2,
# a free body below it): the tendons read the frames of b1 and b2 only.
BRANCHES_XML = """
<mujoco model="branches">
  <worldbody>
    <body name="b1">
      <joint name="h1" type="hinge" axis="0 0 1" ref="0.2"/>
      <geom size="0.05"/>
      <site name="s0" pos="0 0.1 0"/>
      <body name="b2" pos="0.3 0 0">
        <joint name="ball" type="ball"/>
        <joint name="sl" type="slide" axis="1 0 0"/>
        <geom size="0.05"/>
        <site name="s1" pos="0.1 0 0.1"/>
      </body>
    </body>
    <body name="c1" pos="0 1 0">
      <joint name="h2" type="hinge" axis="0 1 0"/>
      <geom size="0.05"/>
      <body name="c2" pos="0.2 0 0">
        <joint name="h3" type="hinge" axis="1 0 0"/>
        <geom size="0.05"/>
      </body>
    </body>
    <body name="f" pos="0 -1 0">
      <freejoint/>
      <geom size="0.05"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="sp"><site site="s0"/><site site="s1"/></spatial>
    <fixed name="fx"><joint joint="h2" coef="1.5"/><joint joint="h3" coef="-0.5"/></fixed>
  </tendon>
</mujoco>
"""


def test_frame_subsets_equal_the_full_frames():
    """`moving_frames` / `stacked_moving_frames` on the frames the tendons read
    (`_tendon_frames`: here b1's and b2's, not c1's, c2's and the free body's) equal the full
    evaluation on those frames and their dofs, bit for bit, and so do the tendon kinematics."""
    from wrapjax._src.tree.kinematics import frame_plan, moving_frames, stacked_moving_frames

    m = mujoco.MjModel.from_xml_string(BRANCHES_XML)
    model = wj.load_mjcf(BRANCHES_XML)
    plan = frame_plan(model)
    only = paths._tendon_frames(model)
    assert only == {0, plan.frame_of[1], plan.frame_of[2]}
    Q = jnp.asarray(random_qpos(m, 3, np.random.default_rng(1)))
    dofs = sorted(set().union(*(plan.dofs[f] for f in only)))
    rows = np.asarray(sorted(only))
    fr = sorted(only - {0})

    def pick(mf):
        return (
            [mf.frames[f] for f in fr],
            [mf.dof_axis[d] for d in dofs],
            [mf.dof_anchor[d] for d in dofs],
        )

    def stack(x):
        return x.p[:, rows], x.R[:, :, rows], x.dof_axis[:, dofs], x.dof_anchor[:, dofs]

    @jax.jit
    def frames(Q):
        full, part = moving_frames(model, Q.T), moving_frames(model, Q.T, only=only)
        assert [f for f, F in enumerate(part.frames) if F is not None] == fr
        sf, sp = stacked_moving_frames(model, Q.T), stacked_moving_frames(model, Q.T, only=only)
        return (pick(full), pick(part)), (stack(sf), stack(sp))

    (a, b), (c, d) = frames(Q)
    for x, y in ((a, b), (c, d)):
        for u, v in zip(jax.tree.leaves(x), jax.tree.leaves(y), strict=True):
            np.testing.assert_array_equal(u, v)
    L_mj, J_mj = mujoco_tendons(m, np.asarray(Q))
    k = wj.tendon_kinematics_batch(model, Q)
    np.testing.assert_allclose(k.lengths.length, L_mj, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(k.jacobian, J_mj, rtol=1e-9, atol=1e-10)


@pytest.mark.slow
def test_mixed_lengths_and_jacobian_equal_mujoco_on_every_path(mixed):
    """The unrolled batch (dense and sparse), and the gathered evaluation (forced; one pose
    and the chunked batch, dense and sparse)."""
    m, model = mixed
    Q = random_qpos(m, N, np.random.default_rng(5))
    L_mj, J_mj = mujoco_tendons(m, Q)
    E = wj.tendon_jacobian_entries(model)
    assert set(zip(E.tendon, E.dof, strict=True)) >= {
        (0, _dadr(m, "j1")), (0, _dadr(m, "j3")), (2, _dadr(m, "j4")), (2, _dadr(m, "j2"))
    }  # fmt: skip
    # Every nonzero of MuJoCo's ten_J is one of the entries.
    dense_mask = np.zeros(E.shape, bool)
    dense_mask[E.tendon, E.dof] = True
    assert not np.any(np.abs(J_mj[:, ~dense_mask]) > 0)
    Qj = jnp.asarray(Q)
    results = {
        "unrolled": wj.tendon_kinematics_batch(model, Qj),
        "unrolled sparse": wj.tendon_kinematics_batch(model, Qj, sparse_jacobian=True),
    }
    mp = pytest.MonkeyPatch()
    mp.setattr(paths, "GATHER_MIN_PIECES", 0)
    try:
        assert paths._use_gather(model)
        results["gathered"] = jax.vmap(lambda q: paths.tendon_kinematics(model, q))(Qj)
        results["gathered batch"] = wj.tendon_kinematics_batch(model, Qj, chunk=8)
        results["gathered sparse"] = wj.tendon_kinematics_batch(
            model, Qj, sparse_jacobian=True, chunk=8
        )
    finally:
        mp.undo()
    assert np.any(results["unrolled"].state.side != 0)  # some poses wrap the cylinder
    for name, k in results.items():
        J = E.dense(k.jacobian) if "sparse" in name else k.jacobian
        np.testing.assert_allclose(k.lengths.length, L_mj, rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(J, J_mj, rtol=0, atol=1e-12, err_msg=name)
        assert np.all(k.lengths.valid), name
    q = {n: Q[:, _qadr(m, n)] for n in ("j1", "j2", "j3", "j4")}
    np.testing.assert_allclose(L_mj[:, 0], 2 * q["j1"] - 0.5 * q["j3"], atol=1e-14)
    np.testing.assert_allclose(L_mj[:, 2], 1.5 * q["j4"] + 0.7 * q["j2"], atol=1e-14)


@pytest.mark.slow
def test_jacobian_matches_finite_differences_and_coefficients_are_differentiable(mixed):
    m, model = mixed
    Q = jnp.asarray(random_qpos(m, 4, np.random.default_rng(7)))
    k = wj.tendon_kinematics_batch(model, Q)
    fd = central_fd_jacobian(model, Q, k.state)
    np.testing.assert_allclose(k.jacobian, fd, rtol=0, atol=1e-7)

    def f(model, q):
        st = wj.tendon_state(model, q)
        return paths.tendon_lengths(model, q, WrapSegmentState(*st)).length[0]

    g = jax.grad(f)(model, Q[0])
    want = np.zeros(4)
    want[0], want[1] = Q[0, _qadr(m, "j1")], Q[0, _qadr(m, "j3")]
    np.testing.assert_allclose(g.fixed_coef, want, atol=1e-15)


@pytest.mark.slow
def test_rollout_and_pose_from_lengths_on_the_mixed_model(mixed):
    m, model = mixed
    T = 5
    rng = np.random.default_rng(8)  # cond(ten_J) < 30 along Q; sp1 starts to wrap
    q0 = random_qpos(m, 1, rng)[0]
    q0[_qadr(m, "j2")] = 0.0
    s = np.linspace(0.0, 1.0, T)[:, None]
    dq = np.zeros(m.nq)
    for n, v in (("j1", 0.3), ("j2", 0.05), ("j3", -0.4), ("j4", 0.5)):
        dq[_qadr(m, n)] = v
    Q = q0 + s * dq
    _, out = wj.tendon_rollout(model, jnp.asarray(Q), wj.tendon_state(model, Q[0]))
    L_mj, J_mj = mujoco_tendons(m, Q)
    np.testing.assert_allclose(out.length, L_mj, atol=1e-12)
    np.testing.assert_allclose(out.jacobian, J_mj, atol=1e-12)
    assert np.all(out.valid) and out.side.shape == (T, 1)
    assert out.side[0, 0] == 0 and out.side[-1, 0] != 0  # sp1 starts to wrap on the way

    # Pose from lengths: a guess away from the truth, the lengths of the truth.
    q_true = Q[-1]
    assert L_mj[-1, 0] < 0  # a fixed tendon's length may be negative
    guess = q_true.copy()
    for n in ("j1", "j2", "j3", "j4"):
        guess[_qadr(m, n)] += 0.03
    # The state held (transitions=False: one compile less; `tendon_track` below carries it).
    st = wj.tendon_state(model, jnp.asarray(q_true))
    est = wj.tendon_pose_from_lengths(
        model, jnp.asarray(L_mj[-1]), st, jnp.asarray(guess), transitions=False
    )
    assert bool(est.converged) and np.all(est.observable)
    qa = np.asarray(est.q)
    for n in ("j1", "j2", "j3", "j4"):
        assert abs(qa[_qadr(m, n)] - q_true[_qadr(m, n)]) < 1e-8, n
    b = _qadr(m, "jb")  # the ball's quaternion, up to sign
    assert abs(abs(np.dot(qa[b : b + 4], q_true[b : b + 4])) - 1) < 1e-12

    # Tracking along the rollout's lengths from its first pose.
    _, tr = wj.tendon_track(model, jnp.asarray(L_mj[1:]), wj.tendon_state(model, Q[0]), Q[0])
    assert np.all(tr.converged) and np.all(tr.valid)
    np.testing.assert_allclose(np.asarray(tr.q), Q[1:], rtol=0, atol=1e-8)


def test_negative_fixed_lengths_are_accepted_and_spatial_ones_refused(mixed):
    _, model = mixed
    L = np.full(model.ntendon, 0.5)
    L[0] = -1.0  # a fixed tendon: any finite value
    st = wj.tendon_state(model, model.qpos0)
    _check_lengths(model, L, "lengths", 1)
    L[1] = -1.0  # a spatial tendon
    with pytest.raises(wj.TendonPoseInputError, match=r"lengths must be > 0.*'sp1'"):
        wj.tendon_pose_from_lengths(model, L, st, model.qpos0)


def test_save_mjcf_round_trip(mixed, tmp_path):
    m, model = mixed
    p = wj.save_mjcf(model, tmp_path / "mixed.xml")
    text = p.read_text()
    assert '<fixed name="f1">' in text and '<joint joint="j3" coef="-0.5"/>' in text
    back = wj.load_mjcf(p)
    assert back.tendons == model.tendons and back.tendon_names == model.tendon_names
    assert back.tendon_type == model.tendon_type
    for a, b in zip(jax.tree_util.tree_leaves(model), jax.tree_util.tree_leaves(back),
                    strict=True):  # fmt: skip
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-15)
    # MuJoCo compiles the written file to the same tendons (no JAX here).
    m2 = mujoco.MjModel.from_xml_path(str(p))
    Q = random_qpos(m, N, np.random.default_rng(13))
    for x, y in zip(mujoco_tendons(m, Q), mujoco_tendons(m2, Q), strict=True):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
    assert wj.mjcf_xml(back) == text


def test_bad_fixed_tendons_are_refused_by_name(fixed_only):
    _, model = fixed_only
    kw = model_kwargs(model, "fixed_coef")
    wj.Model(**kw)  # as loaded: valid
    J = PathElement
    cases = [
        ({"tendons": ((J("joint", 1), J("joint", 3)), (J("joint", 2),))},
         r"tendon 1 \('a'\), element 1: joint 'ball' is a ball joint; .* hinge or slide"),
        ({"fixed_coef": [2.0, np.nan, 0.25]},
         r"tendon 1 \('a'\), element 2 \(joint 'q3'\): non-finite coefficient nan"),
        ({"fixed_coef": [2.0, 1.0, np.inf]},
         r"tendon 2 \('b'\), element 1 \(joint 'q2'\): non-finite coefficient inf"),
        ({"fixed_coef": [2.0, 1.0]}, r"fixed_coef: expected 3 coefficients"),
        ({"tendons": ((J("joint", 0), J("joint", 7)), (J("joint", 2),))},
         r"tendon 1 \('a'\), element 2: joint index 7 outside \[0, 4\)"),
        ({"tendons": ((J("joint", 0), J("site", 0)), (J("joint", 2),))},
         r"tendon 1 \('a'\), element 2: kind 'site' in a fixed tendon"),
        ({"tendons": ((J("joint", 0), J("joint", 3)), ())},
         r"tendon 2 \('b'\): a spatial tendon needs at least two path elements"),
    ]  # fmt: skip
    for change, match in cases:
        with pytest.raises(ValueError, match=match):
            wj.Model(**{**kw, **change})
    # In MJCF: MuJoCo's compiler refuses a ball joint (named), and a non-finite coef.
    with pytest.raises(ValueError, match=r"MuJoCo could not compile it.*'ball'.*slide or hinge"):
        wj.load_mjcf(FIXED_XML.replace('joint="q3" coef="-0.5"', 'joint="ball" coef="1"'))
    bad = FIXED_XML.replace('coef="0.25"', 'coef="nan"')
    try:
        m = mujoco.MjModel.from_xml_string(bad)
    except ValueError:
        m = None
    if m is not None:  # MuJoCo took it: ours names the tendon and the element
        with pytest.raises(ValueError, match=r"tendon 2 \('b'\), element 1 .*non-finite"):
            wj.load_mjcf(m)


@pytest.mark.slow
def test_analysis_plots_and_cli_with_fixed_tendons(fixed_only, tmp_path, capsys):
    m, model = fixed_only
    traj = wj.sweep_trajectory(model, samples=4, joints="q1,q2")
    res = wj.analyse_tendons(model, traj)
    q1 = traj.Q[..., _qadr(m, "q1")]
    q3 = traj.Q[..., _qadr(m, "q3")]
    np.testing.assert_allclose(res.length[..., 0], 2 * q1 - 0.5 * q3, atol=1e-14)
    np.testing.assert_allclose(res.mujoco_length, res.length, atol=1e-14)
    assert np.all(res.valid) and not np.any(res.differs)
    np.testing.assert_allclose(res.moment_arm[..., 0, _dadr(m, "q1")], -2.0)
    fig = wj.plot_tendons(model, traj, res, 0)
    try:
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert labels == ["1: a (fixed)", "2: b (fixed)"]
    finally:
        matplotlib.pyplot.close(fig)
    p = tmp_path / "fixed.xml"
    p.write_text(FIXED_XML)
    code = main(["tendons", str(p), "--samples", "4", "--joints", "q1,q2", "--no-plots",
                 "--json"])  # fmt: skip
    doc = json.loads(capsys.readouterr().out)
    assert code == 0 and [t["name"] for t in doc["tendons"]] == ["a", "b"]
    np.testing.assert_allclose(doc["tendons"][0]["length"], res.length[..., 0].reshape(-1))
    assert doc["tendons"][1]["wraps"] == []
