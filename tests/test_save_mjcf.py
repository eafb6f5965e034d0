"""save_mjcf: a `Model` written as MJCF that MuJoCo compiles to the same tendons (issue 9, item 4).

Round trips MJCF -> load_mjcf -> save_mjcf -> MuJoCo against the original MuJoCo model (small test
models and the myo-sim elbow and finger), the paper robot (robot_model) in MuJoCo against the
link robot's rollout in MuJoCo's domain, and named refusals."""

import os

import jax
import mujoco
import mujoco_model
import numpy as np
import pytest
from test_tree import random_qpos

import wrapjax as wj
from tests.mjcf_models import MYO, SITES_XML, WRAP_XML
from wrapjax._src.io.mjcf_write import mjcf_xml, save_mjcf
from wrapjax._src.kernels.surface import WrapSegmentState
from wrapjax._src.tendon.paths import tendon_lengths
from wrapjax._src.tree.from_robot import robot_model, robot_qpos
from wrapjax._src.tree.model import Model, PathElement

TWO_PI = 2.0 * np.pi
N_Q = 300
LENGTH_RTOL = 1e-12
JAC_RTOL = 1e-12  # relative to the largest |ten_J| entry of the model over the samples


MODELS = {
    "sites": SITES_XML,
    "wraps": WRAP_XML,
    "myoelbow_2dof6muscles": os.path.join(MYO, "elbow", "myoelbow_2dof6muscles.xml"),
    "myofinger_v0": os.path.join(MYO, "finger", "myofinger_v0.xml"),
}


def compile_source(src: str) -> mujoco.MjModel:
    if src.lstrip().startswith("<"):
        return mujoco.MjModel.from_xml_string(src)
    return mujoco.MjModel.from_xml_path(src)


def mujoco_tendons(m: mujoco.MjModel, Q: np.ndarray, before=None):
    """ten_length (T, ntendon), dense ten_J (T, ntendon, nv) and the number of path points of
    every tendon (T, ntendon) (it says whether and where MuJoCo wrapped) at each qpos;
    `before(k, m)` may edit the model before sample k."""
    d = mujoco.MjData(m)
    L = np.zeros((len(Q), m.ntendon))
    J = np.zeros((len(Q), m.ntendon, m.nv))
    npts = np.zeros((len(Q), m.ntendon), dtype=int)
    for k, q in enumerate(Q):
        if before is not None:
            before(k, m)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        L[k] = d.ten_length
        npts[k] = d.ten_wrapnum
        for t in range(m.ntendon):  # ten_J is sparse (CSR, structure in mjModel) in mujoco 4
            adr, nnz = m.ten_J_rowadr[t], m.ten_J_rownnz[t]
            J[k, t, m.ten_J_colind[adr : adr + nnz]] = d.ten_J[adr : adr + nnz]
    return L, J, npts


@pytest.fixture(scope="module", params=list(MODELS))
def round_trip(request, tmp_path_factory):
    src = MODELS[request.param]
    m0 = compile_source(src)
    model = wj.load_mjcf(src)
    path = tmp_path_factory.mktemp("mjcf") / f"{request.param}.xml"
    assert save_mjcf(model, path) == path
    m1 = mujoco.MjModel.from_xml_path(str(path))
    return request.param, m0, model, m1


def test_saved_model_gives_mujoco_the_same_tendons(round_trip):
    name, m0, model, m1 = round_trip
    assert (m1.nq, m1.nv, m1.ntendon, m1.njnt) == (m0.nq, m0.nv, m0.ntendon, m0.njnt)
    Q = random_qpos(m0, N_Q, np.random.default_rng(4))
    L0, J0, n0 = mujoco_tendons(m0, Q)
    L1, J1, n1 = mujoco_tendons(m1, Q)
    # MuJoCo wraps the same way in both at every sample (so every sample is compared), and the
    # samples cover both wrapped and straight paths of the wrapping tendons.
    np.testing.assert_array_equal(n1, n0)
    if model.nwrap:
        assert len(np.unique(n0)) >= 3
    np.testing.assert_allclose(L1, L0, rtol=LENGTH_RTOL, atol=0)
    np.testing.assert_allclose(J1, J0, rtol=0, atol=JAC_RTOL * np.max(np.abs(J0)))


def test_saved_model_loads_back_to_the_same_model(round_trip):
    name, m0, model, m1 = round_trip
    back = wj.load_mjcf(m1)
    assert back.body_parent == model.body_parent and back.jnt_type == model.jnt_type
    assert back.tendons == model.tendons and back.wrap_type == model.wrap_type
    assert back.tendon_names == model.tendon_names
    for k in ("body_pos", "body_quat", "jnt_axis", "jnt_pos", "site_pos", "site_quat"):
        np.testing.assert_allclose(getattr(back, k), getattr(model, k), rtol=0, atol=1e-15)
    for k in ("wrap_pos", "wrap_quat", "wrap_radius", "pulley_divisor"):
        np.testing.assert_allclose(getattr(back, k), getattr(model, k), rtol=0, atol=1e-15)
    lim = np.asarray(model.jnt_limited)
    np.testing.assert_array_equal(back.jnt_limited, lim)
    np.testing.assert_array_equal(np.asarray(back.jnt_range)[lim], np.asarray(model.jnt_range)[lim])
    hs = [j for j, t in enumerate(model.jnt_type) if t in ("hinge", "slide")]
    adr = np.asarray(model.jnt_qposadr)[hs]
    np.testing.assert_array_equal(np.asarray(back.qpos0)[adr], np.asarray(model.qpos0)[adr])


# ------------------------------------------------------------------------------------------
# The paper robot in MuJoCo.

MARGIN = 0.05  # rad, away from MuJoCo's wrap/no-wrap switch and from w = 0 (test_mujoco.py)


def cross_section(robot, R):
    """phi and beta (T, m) of every cable (model.md s. 3), in numpy."""
    a, P, rA, h = (np.asarray(x) for x in (robot.a, robot.P, robot.rA, robot.h))
    p = np.einsum("nj,tjk->tnk", P, R)  # R^T P_i
    x = np.cos(rA) * p[..., 0] + np.sin(rA) * p[..., 1]
    y = -np.sin(rA) * p[..., 0] + np.cos(rA) * p[..., 1]
    return np.arctan2(y, x), np.arccos(a / np.hypot(x, y))


def with_sidesites(model: Model, m: int) -> Model:
    """robot_model's Model with a sidesite per cable on the link (``side1..m``)."""
    f = {k: getattr(model, k) for k in ("body_parent", "body_pos", "body_quat", "jnt_type")}
    f.update({k: getattr(model, k) for k in ("jnt_body", "jnt_axis", "jnt_pos", "qpos0")})
    f.update({k: getattr(model, k) for k in ("wrap_type", "wrap_body", "wrap_pos", "wrap_quat")})
    side = np.zeros((m, 3))
    side[:, 0] = 2.0  # placeholders, moved per sample
    return Model(
        **f,
        wrap_radius=model.wrap_radius,
        site_body=model.site_body + (1,) * m,
        site_pos=np.concatenate([np.asarray(model.site_pos), side]),
        site_names=model.site_names + tuple(f"side{i + 1}" for i in range(m)),
        tendons=tuple(
            (p[0], PathElement("wrap", 0, 2 * m + i), p[2]) for i, p in enumerate(model.tendons)
        ),
        tendon_names=model.tendon_names,
    )


@pytest.mark.parametrize("sidesites", [False, True])
@pytest.mark.parametrize("name", ["z", "tilted"])
def test_paper_robot_in_mujoco_equals_the_link_rollout(name, sidesites, tmp_path):
    """In MuJoCo's domain: free cables whose straight segment clears the link, wraps of less
    than one turn, 0 < w < 2 pi - 2 beta; without sidesites MuJoCo wraps the short way only,
    w < pi - beta (test_mujoco.py states the domain)."""
    robot = wj.paper_robot()
    theta, R = wj.paper_trajectory(name)
    state0 = wj.paper_initial_state(robot, None if name == "z" else R[0])
    _, out = jax.jit(wj.rollout)(robot, R, state0)
    lam, n, w = (np.asarray(x) for x in (out.lam, out.n, out.wrap_angle))
    phi, beta = cross_section(robot, np.asarray(R))
    model = robot_model(robot)
    if sidesites:
        model = with_sidesites(model, robot.m)
    path = save_mjcf(model, tmp_path / "paper.xml")
    mj = mujoco.MjModel.from_xml_path(str(path))
    sid = [mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, f"side{i + 1}") for i in range(4)]
    a, rA, h = float(robot.a), np.asarray(robot.rA), np.asarray(robot.h)

    def place_sidesites(k, m):
        if sidesites:  # at the bisector of the wrap side (tests/mujoco_model.py)
            for i in range(4):
                ang = lam[k, i] * (w[k, i] + beta[k, i]) / 2
                m.site_pos[sid[i]] = mujoco_model.sidesite_wrapped(a, rA[i], h[i], ang)

    Q = np.asarray(robot_qpos(R))
    L, J, npts = mujoco_tendons(mj, Q, place_sidesites)
    top = 2 * np.pi - 2 * beta if sidesites else np.pi - beta
    wrapped_in = (lam != 0) & (n == 0) & (w > MARGIN) & (w < top - MARGIN)
    free_in = (lam == 0) & (np.abs(phi) < beta - MARGIN)
    inside = wrapped_in | free_in
    assert np.mean(inside) > 0.25 and np.any(wrapped_in) and np.any(free_in)
    np.testing.assert_array_equal(npts[inside], np.where(wrapped_in, 4, 2)[inside])
    np.testing.assert_allclose(L[inside], np.asarray(out.length)[inside], rtol=LENGTH_RTOL, atol=0)
    # ten_J is w.r.t. the ball joint's local angular velocity: J_world = J_local R^T.
    J_world = np.einsum("tij,tkj->tik", J, np.asarray(R))
    scale = np.max(np.abs(out.jacobian))
    np.testing.assert_allclose(
        J_world[inside], np.asarray(out.jacobian)[inside], rtol=0, atol=1e-11 * scale
    )
    if sidesites:  # the long way round is covered too
        assert np.any(wrapped_in & (w > np.pi - beta))


# ------------------------------------------------------------------------------------------
# Refusals and names.


def small_model(**kw) -> Model:
    """A world site and a hinged body with a cylinder, a sidesite and a site; one tendon."""
    f = dict(
        body_parent=(-1, 0),
        body_pos=[[0, 0, 0], [0.1, 0, 0]],
        body_quat=[[1, 0, 0, 0]] * 2,
        jnt_type=("hinge",),
        jnt_body=(1,),
        site_body=(0, 1, 1),
        site_pos=[[1.0, 0.2, 0.0], [0.0, 0.5, 0.1], [-0.5, 0.0, 0.0]],
        wrap_type=("cylinder",),
        wrap_body=(1,),
        wrap_radius=[0.1],
        tendons=((PathElement("site", 0), PathElement("wrap", 0, 2), PathElement("site", 1)),),
    )
    f.update(kw)
    return Model(**f)


def test_bad_paths_and_inputs(tmp_path):
    model = small_model()
    with pytest.raises(IsADirectoryError, match="is a folder"):
        save_mjcf(model, tmp_path)
    with pytest.raises(FileNotFoundError, match="its folder .*nope.* does not exist"):
        save_mjcf(model, tmp_path / "nope" / "m.xml")
    with pytest.raises(TypeError, match="path: expected a file path"):
        save_mjcf(model, 3)
    with pytest.raises(TypeError, match="model: expected a wrapjax.Model"):
        save_mjcf(SITES_XML, tmp_path / "m.xml")
    with pytest.raises(TypeError, match="model.body_pos: save_mjcf needs concrete arrays"):
        jax.jit(lambda mm: (mjcf_xml(mm), mm.body_pos)[1])(model)
    assert not (tmp_path / "m.xml").exists()


@pytest.mark.parametrize(
    "kw, match",
    [
        (
            dict(
                body_parent=(-1, 0, 0, 1),
                body_pos=np.zeros((4, 3)),
                body_quat=[[1, 0, 0, 0]] * 4,
                body_names=("world", "a", "b", "c"),
            ),
            r"body 3 \('b'\): the model's bodies are not in MuJoCo's order .*body 4 \('c'\)",
        ),
        (
            dict(
                body_parent=(-1, 0, 1),
                body_pos=np.zeros((3, 3)),
                body_quat=[[1, 0, 0, 0]] * 3,
                jnt_type=("hinge", "free"),
                jnt_body=(1, 2),
                jnt_names=("h", "fr"),
            ),
            r"joint 2 \('fr'\): a free joint on body .* not a child of the world",
        ),
        (
            dict(jnt_type=("ball",), jnt_limited=(True,), jnt_range=[[0.1, 1.0]]),
            r"joint 1 .*limited ball joint's range must start at 0",
        ),
    ],
)
def test_features_mujoco_cannot_express_are_refused_by_name(kw, match, tmp_path):
    model = small_model(**kw)
    with pytest.raises(ValueError, match=match):
        save_mjcf(model, tmp_path / "m.xml")
    assert not (tmp_path / "m.xml").exists()


def test_empty_duplicate_and_odd_names_are_written_uniquely(tmp_path):
    model = small_model(
        site_names=("", 'a"<&b', 'a"<&b'),
        body_names=("world", "body"),
        tendon_names=("",),
        wrap_names=("site1",),
    )
    m = mujoco.MjModel.from_xml_path(str(save_mjcf(model, tmp_path / "m.xml")))
    assert m.nsite == 3 and m.ntendon == 1
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(3)}
    assert len(names) == 3
    # The tendon runs from the world site round the link's cylinder to the link site as
    # written: straight at q = 0 (the numpy distance), wrapped at q = 1, 2 (wrapjax's lengths).
    Q = np.array([[0.0], [1.0], [2.0]])
    L, _, npts = mujoco_tendons(m, Q)
    np.testing.assert_array_equal(npts[:, 0], [2, 4, 4])
    A = np.array([0.1, 0.5, 0.1])
    np.testing.assert_allclose(L[0, 0], np.linalg.norm(A - [1.0, 0.2, 0.0]), rtol=1e-15)

    @jax.jit
    def ours(q):
        return tendon_lengths(model, q, WrapSegmentState(*wj.tendon_state(model, q))).length

    np.testing.assert_allclose(L, jax.vmap(ours)(Q), rtol=1e-12)
