"""The gathered (array) tendon evaluation of large models (issue 9: compile time).

At or above `GATHER_MIN_PIECES` straight + wrap segments, `tendon_kinematics`,
`memoryless_state_at` and `wrap_geometry` run on arrays gathered with static indices (the
vectorised body poses and dof axes of `poses_and_dofs`). References: MuJoCo's ten_length /
ten_J (mj_tendon), xpos / xmat / xaxis / xanchor (mj_kinematics), forward-mode autodiff of the
lengths through q (+) v, and the unrolled per-site evaluation of the small models (forced onto
the gathered path here). The assembled myolegs model (80 tendons) takes the gathered path by
itself and is compared with MuJoCo.
"""

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from test_tendon import mujoco_tendons
from test_tree import TREE_XML, random_qpos

import wrapjax as wj
from tests.mjcf_models import WRAP_XML
from wrapjax._src.kernels.surface import WrapSegmentState
from wrapjax._src.tendon import paths
from wrapjax._src.tree.kinematics import (
    body_offsets,
    frame_plan,
    integrate_pos,
    poses_and_dofs,
    stacked_moving_frames,
)

# The full tier: large models and oracle sweeps (tests/test_tendon_degenerate.py keeps a small
# gathered-path case against MuJoCo in the default tier).
pytestmark = pytest.mark.slow

MYO = os.path.join(os.path.dirname(__import__("myo_sim").__file__), "models")
MODELS = {"tree": TREE_XML, "wraps": WRAP_XML}
N_Q = 60


def _legs_xml(tmp) -> str:
    """myolegs assembled from myo-sim's fragments (assets, chain, tendons)."""
    inc = lambda *p: f'<include file="{os.path.join(MYO, "leg", "assets", *p)}"/>'  # noqa: E731
    path = os.path.join(tmp, "myolegs.xml")
    with open(path, "w") as f:
        f.write(
            '<mujoco model="myolegs">'
            + inc("myolegs_assets.xml")
            + f'<compiler meshdir="{MYO}" texturedir="{MYO}"/><worldbody>'
            + inc("myolegs_chain.xml")
            + "</worldbody>"
            + inc("myolegs_tendon.xml")
            + "</mujoco>"
        )
    return path


def _kin_and_autodiff(model, Q):
    def one(q):
        k = paths.tendon_kinematics(model, q)

        def lengths(v):
            return paths.tendon_lengths(model, integrate_pos(model, q, v), k.state).length

        J_ad = jax.jacfwd(lengths)(jnp.zeros((model.nv,), q.dtype))
        return k.lengths, k.jacobian, J_ad, k.state

    return jax.jit(jax.vmap(one))(jnp.asarray(Q))


@pytest.fixture(scope="module", params=list(MODELS))
def forced(request):
    src = MODELS[request.param]
    m = mujoco.MjModel.from_xml_string(src)
    model = wj.load_mjcf(src)
    Q = random_qpos(m, N_Q, np.random.default_rng(61))
    unrolled = _kin_and_autodiff(model, Q)
    mp = pytest.MonkeyPatch()
    mp.setattr(paths, "GATHER_MIN_PIECES", 0)
    assert paths._use_gather(model)
    gathered = _kin_and_autodiff(model, Q)
    geom = jax.vmap(lambda q: paths.wrap_geometry(model, q))(jnp.asarray(Q))
    mp.undo()
    assert not paths._use_gather(model)
    geom0 = jax.vmap(lambda q: paths.wrap_geometry(model, q))(jnp.asarray(Q))
    return m, model, Q, mujoco_tendons(m, Q), unrolled, gathered, geom, geom0


def test_gathered_matches_mujoco_and_autodiff(forced):
    m, model, Q, (L_ref, J_ref), _, (tl, J, J_ad, _), _, _ = forced
    np.testing.assert_allclose(tl.length, L_ref, rtol=1e-9, atol=0)
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(J, J_ad, rtol=0, atol=1e-12)
    assert np.abs(J_ref).max() > 0.1


def test_gathered_equals_unrolled(forced):
    _, model, _, _, (tl0, J0, _, st0), (tl, J, _, st), geom, geom0 = forced
    for f in ("side", "turns", "ok"):
        np.testing.assert_array_equal(np.asarray(getattr(st0, f)), np.asarray(getattr(st, f)))
    np.testing.assert_allclose(st0.angle, st.angle, rtol=0, atol=1e-12)
    assert np.any(np.asarray(st.side) != 0) and np.any(np.asarray(st.side) == 0)
    for a, b in zip(tl0, tl, strict=True):
        np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=0, atol=1e-13)
    np.testing.assert_allclose(J, J0, rtol=0, atol=1e-13)
    for a, b in zip(geom0, geom, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", list(MODELS))
def test_poses_and_dofs_match_mujoco(name):
    """Body poses and every joint's world axis / anchor (MuJoCo's xaxis, xanchor) at random q
    on a model with every joint type and several joints on one body."""
    m = mujoco.MjModel.from_xml_string(MODELS[name])
    model = wj.load_mjcf(MODELS[name])
    d = mujoco.MjData(m)
    f = jax.jit(lambda q: poses_and_dofs(model, q))
    for q in random_qpos(m, 20, np.random.default_rng(62)):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        pd = f(jnp.asarray(q))
        np.testing.assert_allclose(pd.xpos, d.xpos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(pd.xmat, d.xmat.reshape(-1, 3, 3), rtol=0, atol=1e-12)
        for j in range(m.njnt):
            a, t = m.jnt_dofadr[j], int(m.jnt_type[j])
            xm = d.xmat[m.jnt_bodyid[j]].reshape(3, 3)
            if t == int(mujoco.mjtJoint.mjJNT_FREE):
                np.testing.assert_allclose(pd.dof_axis[a : a + 3], np.eye(3), atol=1e-15)
                np.testing.assert_allclose(pd.dof_axis[a + 3 : a + 6], xm.T, atol=1e-12)
                np.testing.assert_allclose(
                    pd.dof_anchor[a + 3], d.xpos[m.jnt_bodyid[j]], atol=1e-12
                )
                assert not pd.dof_rot[a : a + 3].any() and pd.dof_rot[a + 3 : a + 6].all()
            elif t == int(mujoco.mjtJoint.mjJNT_BALL):
                np.testing.assert_allclose(pd.dof_anchor[a], d.xanchor[j], atol=1e-12)
                assert pd.dof_rot[a : a + 3].all()
            else:
                np.testing.assert_allclose(pd.dof_axis[a], d.xaxis[j], atol=1e-12)
                if t == int(mujoco.mjtJoint.mjJNT_HINGE):
                    assert pd.dof_rot[a]
                    np.testing.assert_allclose(pd.dof_anchor[a], d.xanchor[j], atol=1e-12)
                else:
                    assert not pd.dof_rot[a]


@pytest.mark.parametrize("name", [*MODELS, "legs"])
def test_stacked_moving_frames_match_mujoco(name, tmp_path):
    """The batch-last stacked frames (level by level, the batch path of large models): every
    body (its frame o its fixed offset) equals MuJoCo's xpos / xmat, and every dof's world
    axis and anchor equal `poses_and_dofs` (checked against MuJoCo above), at 20 random q
    evaluated as one (nq, 20) batch-last array."""
    src = _legs_xml(str(tmp_path)) if name == "legs" else MODELS[name]
    load = mujoco.MjModel.from_xml_path if name == "legs" else mujoco.MjModel.from_xml_string
    m = load(src)
    model = wj.load_mjcf(src)
    Q = random_qpos(m, 20, np.random.default_rng(63))
    sf = jax.jit(lambda q: stacked_moving_frames(model, q))(jnp.asarray(Q).T)
    plan = frame_plan(model)
    off_p, off_R = (np.asarray(x) for x in body_offsets(model))
    P, R = np.asarray(sf.p), np.asarray(sf.R)
    d = mujoco.MjData(m)
    for i, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for b in range(m.nbody):
            f = plan.frame_of[b]
            Rf = R[:, :, f, i]
            np.testing.assert_allclose(P[:, f, i] + Rf @ off_p[b], d.xpos[b], rtol=0, atol=1e-12)
            np.testing.assert_allclose(Rf @ off_R[b], d.xmat[b].reshape(3, 3), rtol=0, atol=1e-12)
        pd = poses_and_dofs(model, jnp.asarray(q))
        np.testing.assert_allclose(sf.dof_axis[:, :, i].T, pd.dof_axis, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sf.dof_anchor[:, :, i].T, pd.dof_anchor, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sf.dof_rot, pd.dof_rot)


def test_myolegs_assembled_matches_mujoco(tmp_path):
    """myolegs (80 tendons, 36 wraps, 28 dofs) takes the gathered path; lengths and ten_J
    equal MuJoCo's at random poses in the joint ranges."""
    path = _legs_xml(str(tmp_path))
    m = mujoco.MjModel.from_xml_path(path)
    model = wj.load_mjcf(path)
    assert model.ntendon == 80 and paths._use_gather(model)
    rng = np.random.default_rng(63)
    Q = np.tile(m.qpos0, (4, 1))
    for j in range(m.njnt):
        if m.jnt_limited[j]:
            Q[1:, m.jnt_qposadr[j]] = rng.uniform(*m.jnt_range[j], 3)
    L_ref, J_ref = mujoco_tendons(m, Q)
    f = jax.jit(jax.vmap(lambda q: paths.tendon_kinematics(model, q)))
    k = f(jnp.asarray(Q))
    np.testing.assert_allclose(k.lengths.length, L_ref, rtol=1e-9, atol=0)
    np.testing.assert_allclose(k.jacobian, J_ref, rtol=0, atol=1e-9)
    assert np.abs(J_ref).max() > 0.01
    st = jax.jit(jax.vmap(lambda q: wj.tendon_state(model, q)))(jnp.asarray(Q))
    np.testing.assert_array_equal(np.asarray(st.side), np.asarray(k.state.side))
    assert np.any(np.asarray(k.state.side) != 0)
    tl = paths.tendon_lengths(model, jnp.asarray(Q[1]), WrapSegmentState(*(x[1] for x in st)))
    np.testing.assert_allclose(tl.length, L_ref[1], rtol=1e-9, atol=0)


def test_myolegs_batch_matches_mujoco(tmp_path):
    """`tendon_kinematics_batch` on myolegs (the batch-last gathered evaluation, 4 chunks of a
    lax.map): MuJoCo's lengths and ten_J at 200 random poses in the joint ranges, the
    memoryless states of the vmapped single-pose path, and the sparse ten_J at its entries
    (MuJoCo's ten_J is zero at every other entry)."""
    path = _legs_xml(str(tmp_path))
    m = mujoco.MjModel.from_xml_path(path)
    model = wj.load_mjcf(path)
    assert paths._use_gather(model)
    rng = np.random.default_rng(64)
    Q = np.tile(m.qpos0, (200, 1))
    for j in range(m.njnt):
        if m.jnt_limited[j]:
            Q[:, m.jnt_qposadr[j]] = rng.uniform(*m.jnt_range[j], 200)
    L_ref, J_ref = mujoco_tendons(m, Q)
    f = jax.jit(lambda Q, sparse: wj.tendon_kinematics_batch(
        model, Q, chunk=64, sparse_jacobian=sparse), static_argnums=1)  # fmt: skip
    k = f(jnp.asarray(Q), False)
    np.testing.assert_allclose(k.lengths.length, L_ref, rtol=1e-9, atol=0)
    np.testing.assert_allclose(k.jacobian, J_ref, rtol=0, atol=1e-9)
    assert np.asarray(k.lengths.valid).mean() >= 0.95
    st = jax.jit(jax.vmap(lambda q: wj.tendon_state(model, q)))(jnp.asarray(Q))
    np.testing.assert_array_equal(np.asarray(st.side), np.asarray(k.state.side))
    ent = wj.tendon_jacobian_entries(model)
    sp = f(jnp.asarray(Q), True)
    assert 0 < ent.tendon.size < model.ntendon * model.nv
    np.testing.assert_allclose(sp.jacobian, J_ref[:, ent.tendon, ent.dof], rtol=0, atol=1e-9)
    mask = np.zeros((model.ntendon, model.nv), bool)
    mask[ent.tendon, ent.dof] = True
    assert np.abs(J_ref[:, ~mask]).max() <= 1e-12


def _mujoco_tendon_sites(m) -> np.ndarray:
    """The sites MuJoCo's spatial tendons read: site wraps and the geom wraps' sidesites."""
    t = np.asarray(m.wrap_type)
    site = np.asarray(m.wrap_objid)[t == int(mujoco.mjtWrap.mjWRAP_SITE)]
    geom = np.isin(t, [int(mujoco.mjtWrap.mjWRAP_SPHERE), int(mujoco.mjtWrap.mjWRAP_CYLINDER)])
    side = np.asarray(m.wrap_prm)[geom].astype(np.int64)
    return np.unique(np.concatenate([site, side[side >= 0]]).astype(np.int64))


@pytest.mark.parametrize("name", ["tree", "wraps", "legs"])
def test_gathered_path_computes_the_sites_tendons_read(name, tmp_path):
    # The gathered path computes the world positions of only the sites that a tendon reads
    # (myolegs: 324 of 381); the set equals MuJoCo's (its tendons' site wraps and sidesites), and
    # a site no tendon reads is refused by `sites` rather than read from a wrong row.
    src = _legs_xml(str(tmp_path)) if name == "legs" else MODELS[name]
    m = (mujoco.MjModel.from_xml_path if name == "legs" else mujoco.MjModel.from_xml_string)(src)
    model = wj.load_mjcf(src)
    used = paths._used_sites(model)
    np.testing.assert_array_equal(used, _mujoco_tendon_sites(m))
    g = paths._Gathered(model, jnp.asarray(m.qpos0))
    assert g.site_w[0].shape == (used.size,)
    unused = np.setdiff1d(np.arange(m.nsite), used)
    if name == "legs":
        assert used.size == 324 and m.nsite == 381
    if unused.size:
        with pytest.raises(ValueError, match="read by no tendon"):
            g.sites(unused[:1])
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(np.stack(g.sites(used), -1), d.site_xpos[used], rtol=0, atol=1e-12)
