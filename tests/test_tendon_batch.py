"""`tendon_kinematics_batch`: the batch-last, chunked evaluation of many independent poses.

It evaluates the same graph as the single-configuration `tendon_kinematics` with every scalar a
chunk of poses, so the references are: MuJoCo's ten_length / ten_J (mj_tendon) at each pose,
the vmapped single-configuration function (equal to rounding, every field, including the
discrete states exactly), central finite differences of a loss for the gradient, and the
chunking itself (any chunk size and lane count gives the same values).
"""

import warnings

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from test_kernel_inside import mjcf as inside_mjcf
from test_kernel_inside import random_q as inside_random_q
from test_tendon import _with_leaves, mujoco_tendons
from test_tree import TREE_XML, random_qpos

import wrapjax as wj
from tests.mjcf_models import MYO, SITES_XML, WRAP_XML
from wrapjax._src.tendon import paths
from wrapjax._src.tendon.paths import tendon_kinematics

N_Q = 1000
MODELS = {
    "sites": SITES_XML,  # every joint type, pulleys
    "tree": TREE_XML,
    "wraps": WRAP_XML,  # cylinders and spheres, with and without sidesites
    "inside": None,  # MuJoCo's inside wrapping (a sidesite inside the surface)
    "myoelbow": f"{MYO}/elbow/myoelbow_2dof6muscles.xml",
    "myofinger": f"{MYO}/finger/myofinger_v0.xml",
}


def _load(name):
    src = MODELS[name]
    if name == "inside":
        src = inside_mjcf()
        m = mujoco.MjModel.from_xml_string(src)
        return m, wj.load_mjcf(src), inside_random_q(np.random.default_rng(5), N_Q)
    m = mujoco.MjModel.from_xml_path(src) if src.endswith(".xml") else None
    m = m or mujoco.MjModel.from_xml_string(src)
    return m, wj.load_mjcf(src), random_qpos(m, N_Q, np.random.default_rng(70))


def _vmapped(model, Q, state=None):
    if state is None:
        return jax.jit(jax.vmap(lambda q: tendon_kinematics(model, q)))(Q)
    return jax.jit(jax.vmap(lambda q, s: tendon_kinematics(model, q, s)))(Q, state)


@pytest.fixture(
    scope="module",
    params=[pytest.param(k, marks=() if k == "sites" else pytest.mark.slow) for k in MODELS],
)
def evaluated(request):
    m, model, Q = _load(request.param)
    Q = jnp.asarray(Q)
    batch = jax.jit(lambda Q: wj.tendon_kinematics_batch(model, Q, chunk=300))(Q)
    return m, model, Q, batch, _vmapped(model, Q)


def _assert_same(a, b, atol):
    """Every field of two TendonKinematics: floats to atol (relative to the field's scale),
    integers and booleans exactly."""
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape and x.dtype == y.dtype
        if np.issubdtype(x.dtype, np.floating):
            scale = max(1.0, float(np.abs(y).max(initial=0.0)))
            np.testing.assert_allclose(x, y, rtol=0, atol=atol * scale)
        else:
            np.testing.assert_array_equal(x, y)


@pytest.mark.slow
def test_batch_matches_mujoco(evaluated):
    m, model, Q, k, _ = evaluated
    L_mj, J_mj = mujoco_tendons(m, np.asarray(Q))
    np.testing.assert_allclose(np.asarray(k.lengths.length), L_mj, rtol=1e-9, atol=0)
    np.testing.assert_allclose(np.asarray(k.jacobian), J_mj, rtol=0, atol=1e-9)
    assert np.abs(J_mj).max() > 1e-3  # the Jacobian is not trivially zero
    assert np.asarray(k.lengths.valid).mean() >= 0.95


@pytest.mark.slow
def test_batch_equals_vmap(evaluated):
    _, model, Q, k, kv = evaluated
    assert k.jacobian.shape == (N_Q, model.ntendon, model.nv)
    assert k.state.side.shape == (N_Q, model.nwrap)
    _assert_same(k, kv, 1e-13)


@pytest.mark.slow
def test_batch_with_given_states_equals_vmap(evaluated):
    _, model, Q, _, kv = evaluated
    # the other side of every wrapped segment: a state MuJoCo would not choose (the sites
    # model has no wrap segment: (N, 0) states)
    st = kv.state._replace(side=-kv.state.side)
    got = jax.jit(lambda Q, s: wj.tendon_kinematics_batch(model, Q, s, chunk=256, lanes=2))(Q, st)
    ref = _vmapped(model, Q, st)
    np.testing.assert_array_equal(np.asarray(got.state.side), np.asarray(st.side))
    _assert_same(got, ref, 1e-13)


@pytest.mark.slow
@pytest.mark.parametrize("n, chunk, lanes", [(1, 8, 2), (37, 5, 2), (37, 4, 3), (61, 24, 2)])
def test_chunking_gives_the_same_values(n, chunk, lanes):
    """One pose; 37 poses in 4 steps of 2 lanes of 5 (the last chunk starts at 32, overlapping
    the one before); in 4 steps of 3 lanes of 4 (4 = ceil(37 / 12)); 61 poses in 2 steps of 2
    lanes of 24 (8 x 3), the last two chunks both starting at 37 (overlapping the second)."""
    _, model, Q = _load("wraps")
    Q = jnp.asarray(Q[:n])
    got = jax.jit(lambda Q: wj.tendon_kinematics_batch(model, Q, chunk=chunk, lanes=lanes))(Q)
    _assert_same(got, _vmapped(model, Q), 1e-13)


def test_chunk_lengths_are_8_times_odd_within_the_limit():
    """The chunk used for c poses a chunk under the limit `chunk`: 8 x odd (rows of the
    batch-last arrays a power of two apart alias in the caches), rounded up where the limit
    allows and down otherwise; limits below 8 as given."""
    for c, limit, want in [(4000, 4096, 4008), (1000, 1000, 1000), (1021, 1024, 1016),
                           (1024, 1024, 1016), (2048, 2048, 2040), (300, 300, 296),
                           (9, 9, 8), (7, 8, 8), (5, 5, 5), (3, 5, 3)]:  # fmt: skip
        got = paths._chunk_size(c, limit)
        assert got == want, (c, limit, got)
        if limit >= 8:
            assert got % 8 == 0 and (got // 8) % 2 == 1 and got <= limit


@pytest.mark.slow
def test_empty_batch():
    _, model, Q = _load("wraps")
    k = wj.tendon_kinematics_batch(model, jnp.zeros((0, model.nq)))
    assert k.lengths.length.shape == (0, model.ntendon)
    assert k.jacobian.shape == (0, model.ntendon, model.nv)


NO_JOINTS_XML = """<mujoco><worldbody><site name="a" pos="0 0 0"/><site name="b" pos="1 0 0"/>
<body name="fixed" pos="0 1 0"><geom type="cylinder" size="0.1 0.2" name="c"/>
<site name="s" pos="0.5 0 0"/><site name="s2" pos="0.5 0 0.4"/></body></worldbody>
<tendon><spatial name="t"><site site="a"/><site site="b"/><site site="s"/></spatial>
<spatial name="w"><site site="a"/><geom geom="c"/><site site="s2"/></spatial></tendon></mujoco>"""


@pytest.mark.parametrize("gathered", [False, True])
def test_model_without_joints(monkeypatch, gathered):
    """nq = nv = 0 (every body welded to the world): MuJoCo's lengths at every pose, a (N,
    ntendon, 0) Jacobian (the evaluation reads no entry of the empty configurations)."""
    if gathered:
        monkeypatch.setattr(paths, "GATHER_MIN_PIECES", 0)
    m = mujoco.MjModel.from_xml_string(NO_JOINTS_XML)
    model = wj.load_mjcf(NO_JOINTS_XML)
    assert (model.nq, model.nv) == (0, 0) and paths._use_gather(model) == gathered
    Q = jnp.zeros((5, 0))
    k = jax.jit(lambda Q: wj.tendon_kinematics_batch(model, Q, chunk=2))(Q)
    L_mj, _ = mujoco_tendons(m, np.zeros((5, 0)))
    np.testing.assert_allclose(np.asarray(k.lengths.length), L_mj, rtol=1e-9, atol=0)
    assert k.jacobian.shape == (5, 2, 0)
    _assert_same(k, _vmapped(model, Q), 1e-13)


@pytest.mark.slow
def test_gathered_model_batch_equals_vmap(monkeypatch):
    monkeypatch.setattr(paths, "GATHER_MIN_PIECES", 0)
    m, model, Q = _load("wraps")
    assert paths._use_gather(model)
    Q = jnp.asarray(Q[:200])
    got = jax.jit(lambda Q: wj.tendon_kinematics_batch(model, Q, chunk=64))(Q)
    _assert_same(got, _vmapped(model, Q), 1e-13)
    L_mj, _ = mujoco_tendons(m, np.asarray(Q))
    np.testing.assert_allclose(np.asarray(got.lengths.length), L_mj, rtol=1e-9)


@pytest.mark.slow
def test_float32_batch_equals_float32_vmap_and_float64():
    _, model, Q = _load("myofinger")
    Q = Q[:500]
    m32 = jax.tree_util.tree_map(
        lambda x: x.astype(jnp.float32) if jnp.issubdtype(x.dtype, jnp.floating) else x, model
    )
    k32 = jax.jit(lambda Q: wj.tendon_kinematics_batch(m32, Q, chunk=128))(
        jnp.asarray(Q, jnp.float32)
    )
    kv32 = _vmapped(m32, jnp.asarray(Q, jnp.float32))
    assert k32.lengths.length.dtype == jnp.float32
    k64 = _vmapped(model, jnp.asarray(Q))
    same = np.asarray(k64.state.side) == np.asarray(k32.state.side)
    assert same.mean() > 0.99  # a float32 side choice may differ at a tie
    rows = same.all(axis=1)
    L32, L64 = np.asarray(k32.lengths.length), np.asarray(k64.lengths.length)
    np.testing.assert_allclose(L32, np.asarray(kv32.lengths.length), rtol=1e-6)
    np.testing.assert_allclose(L32[rows], L64[rows], rtol=2e-6)
    J32, J64 = np.asarray(k32.jacobian), np.asarray(k64.jacobian)
    np.testing.assert_allclose(J32[rows], J64[rows], rtol=0, atol=2e-6 * np.abs(J64).max())


@pytest.mark.slow
@pytest.mark.parametrize("gathered", [False, True])
def test_gradient_matches_central_differences(monkeypatch, gathered):
    """d/d(site positions, radii, Q) of a weighted sum of lengths and Jacobian entries, on the
    unrolled and on the gathered (large-model) path."""
    if gathered:
        monkeypatch.setattr(paths, "GATHER_MIN_PIECES", 0)
    _, model, Q = _load("wraps")
    assert paths._use_gather(model) == gathered
    n = 13
    Q = jnp.asarray(Q[:n])
    st = _vmapped(model, Q).state  # held fixed, as the finite differences must
    rng = np.random.default_rng(3)
    wL = jnp.asarray(rng.normal(size=(n, model.ntendon)))
    wJ = jnp.asarray(rng.normal(size=(n, model.ntendon, model.nv)))

    def loss(site_pos, radius, Q):
        mdl = _with_leaves(model, site_pos=site_pos, wrap_radius=radius)
        k = wj.tendon_kinematics_batch(mdl, Q, st, chunk=5, lanes=1)  # 3 chunks of 5, overlapping
        return jnp.sum(wL * k.lengths.length) + jnp.sum(wJ * k.jacobian)

    args = (model.site_pos, model.wrap_radius, Q)
    grads = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))(*args)
    f = jax.jit(loss)
    h = 1e-6
    for i, (a, g) in enumerate(zip(args, grads, strict=True)):
        flat = np.asarray(a).reshape(-1)
        for j in rng.choice(flat.size, size=min(6, flat.size), replace=False):
            e = np.zeros_like(flat)
            e[j] = h
            plus = [*args]
            minus = [*args]
            plus[i] = jnp.asarray((flat + e).reshape(a.shape))
            minus[i] = jnp.asarray((flat - e).reshape(a.shape))
            fd = (float(f(*plus)) - float(f(*minus))) / (2 * h)
            assert abs(float(np.asarray(g).reshape(-1)[j]) - fd) <= 1e-6 * max(1.0, abs(fd))


@pytest.mark.parametrize(
    "name, gathered", [("wraps", False), ("wraps", True), ("myofinger", False)]
)
@pytest.mark.slow
def test_sparse_jacobian_holds_every_nonzero_entry(monkeypatch, name, gathered):
    """`sparse_jacobian=True` gives the dense ten_J at `tendon_jacobian_entries`, the dense
    ten_J is zero elsewhere, and so is MuJoCo's (mj_tendon) at 1000 random poses; the entries
    lie within MuJoCo's sparsity structure and most are nonzero at some pose (a structural
    entry can vanish identically, e.g. a dof turning a piece about its own line);
    `JacobianEntries.dense` inverts it; lanes and padding as the dense path."""
    if gathered:
        monkeypatch.setattr(paths, "GATHER_MIN_PIECES", 0)
    m, model, Q = _load(name)
    assert paths._use_gather(model) == gathered
    Q = jnp.asarray(Q)
    ent = wj.tendon_jacobian_entries(model)
    assert ent.shape == (model.ntendon, model.nv) and ent.tendon.shape == ent.dof.shape
    flat = ent.tendon * model.nv + ent.dof
    assert np.all(np.diff(flat) > 0)  # sorted, no repeats
    dense = jax.jit(lambda Q: wj.tendon_kinematics_batch(model, Q, chunk=300))(Q)
    sp = jax.jit(
        lambda Q: wj.tendon_kinematics_batch(model, Q, chunk=300, lanes=2, sparse_jacobian=True)
    )(Q)
    J = np.asarray(dense.jacobian)
    assert sp.jacobian.shape == (N_Q, ent.tendon.size)
    np.testing.assert_array_equal(np.asarray(sp.jacobian), J[:, ent.tendon, ent.dof])
    _assert_same(sp.lengths, dense.lengths, 0.0)
    mask = np.zeros((model.ntendon, model.nv), bool)
    mask[ent.tendon, ent.dof] = True
    assert np.all(J[:, ~mask] == 0)
    _, J_mj = mujoco_tendons(m, np.asarray(Q))
    assert np.abs(J_mj[:, ~mask]).max(initial=0.0) <= 1e-12
    # the entries lie within MuJoCo's own sparsity structure of ten_J, and most are nonzero
    mj = np.zeros_like(mask)
    for t in range(m.ntendon):
        a = m.ten_J_rowadr[t]
        mj[t, m.ten_J_colind[a : a + m.ten_J_rownnz[t]]] = True
    assert np.all(mj[mask])
    assert (np.abs(J_mj[:, mask]) > 1e-9).any(axis=0).mean() > 0.9
    np.testing.assert_array_equal(np.asarray(ent.dense(sp.jacobian)), J)
    with pytest.raises(ValueError, match="values: expected shape"):
        ent.dense(sp.jacobian[:, :-1])


@pytest.mark.slow
def test_bad_input_is_refused_with_named_errors():
    _, model, Q = _load("wraps")
    Q = jnp.asarray(Q[:4])
    with pytest.raises(ValueError, match="Q: expected shape"):
        wj.tendon_kinematics_batch(model, Q[:, :-1])
    with pytest.raises(ValueError, match="Q: expected shape"):
        wj.tendon_kinematics_batch(model, Q[0])
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="chunk"):
            wj.tendon_kinematics_batch(model, Q, chunk=bad)
        with pytest.raises(ValueError, match="lanes"):
            wj.tendon_kinematics_batch(model, Q, lanes=bad)
    for bad in (1, "yes", None):
        with pytest.raises(ValueError, match="sparse_jacobian"):
            wj.tendon_kinematics_batch(model, Q, sparse_jacobian=bad)
    st = _vmapped(model, Q).state
    with pytest.raises(ValueError, match="state.side"):
        wj.tendon_kinematics_batch(model, Q, st._replace(side=st.side[:3]))


@pytest.mark.slow
@pytest.mark.parametrize(
    "gathered, sparse, n, chunk",
    [(False, False, 200, 48), (False, True, 40, 48), (True, False, 40, 48), (True, True, 200, 48)],
)  # chunked (overlapping chunks) or one chunk
def test_out_buffers_are_overwritten_and_reused_when_donated(
    monkeypatch, gathered, sparse, n, chunk
):
    """`out=`: the result equals a fresh evaluation exactly (none of out's values, another
    batch's result, survive), and a donated out is consumed (its buffers reused: jit keeps it
    and XLA accepts every donation); once each: out not donated, and with a given state."""
    if gathered:
        monkeypatch.setattr(paths, "GATHER_MIN_PIECES", 0)
    _, model, Q = _load("wraps")
    assert paths._use_gather(model) == gathered
    Qa, Qb = jnp.asarray(Q[:n]), jnp.asarray(Q[n : 2 * n])

    def f(Q, state=None, out=None):
        return wj.tendon_kinematics_batch(
            model, Q, state, chunk=chunk, sparse_jacobian=sparse, out=out
        )

    fresh = jax.jit(f)
    prev, want = fresh(Qa), fresh(Qb)
    donating = jax.jit(lambda Q, out: f(Q, out=out), donate_argnames="out")
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*donated buffers were not usable.*")
        got = donating(Qb, prev)
    _assert_same(got, want, 0.0)
    assert all(x.is_deleted() for x in jax.tree_util.tree_leaves(prev))
    if gathered and sparse:
        _assert_same(jax.jit(lambda Q, out: f(Q, out=out))(Qa, got), fresh(Qa), 0.0)
        st = want.state
        given = jax.jit(lambda Q, s, out: f(Q, s, out=out), donate_argnames="out")(Qa, st, got)
        _assert_same(given, fresh(Qa, st), 0.0)


@pytest.mark.slow
def test_bad_out_is_refused_with_named_errors():
    _, model, Q = _load("wraps")
    Q = jnp.asarray(Q[:4])
    k = wj.tendon_kinematics_batch(model, Q)
    with pytest.raises(ValueError, match="out: expected a TendonKinematics"):
        wj.tendon_kinematics_batch(model, Q, out=tuple(k))
    with pytest.raises(ValueError, match=r"out.jacobian: expected shape \(4, \d+, \d+\)"):
        wj.tendon_kinematics_batch(model, Q, out=k._replace(jacobian=k.jacobian[:3]))
    with pytest.raises(ValueError, match="out.jacobian: expected shape"):
        wj.tendon_kinematics_batch(model, Q, sparse_jacobian=True, out=k)  # dense, not sparse
    with pytest.raises(ValueError, match="out.lengths.length: expected shape .* float"):
        bad = k.lengths._replace(length=k.lengths.length.astype(jnp.int32))
        wj.tendon_kinematics_batch(model, Q, out=k._replace(lengths=bad))
