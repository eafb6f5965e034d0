"""MuJoCo 4.2's spools (mjWRAP_SPOOL: a cylinder geom with ``turns`` on a hinge, followed by
a site, the fairlead): lengths and ten_J against MuJoCo's ten_length / ten_J over sweeps of
the drum's hinge through several turns and through payout (both senses), with axial offsets
(helices), anchors on, inside and outside the drum, a fairlead on a moving body and one inside
the infinite cylinder (the wrap skipped), a pulley after the spool; central differences of
ten_J and of the gradients in the model's leaves; continuity through payout; the batch paths
(unrolled, sparse, gathered), the rollout, the state, pose from lengths, save_mjcf; the
refusals (spool followed by idlers, malformed spools).
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from test_tendon import mujoco_tendons

import wrapjax as wj
from tests.mjcf_models import model_kwargs
from wrapjax._src.tendon import paths
from wrapjax._src.tree.model import PathElement

SPOOL_XML = """
<mujoco model="spools">
  <compiler angle="radian"/>
  <worldbody>
    <site name="fair1" pos="0.3 0 0.1"/>
    <site name="fair2" pos="0.25 0.05 -0.12"/>
    <body name="drum" pos="0 0 0">
      <joint name="drum" axis="0 1 0"/>
      <geom name="drum" type="cylinder" size=".04 .05" zaxis="0 1 0"/>
      <site name="anc1" pos="0 0 .04"/>
      <site name="anc2" pos="0.01 0.01 .02"/>
      <site name="anc3" pos="0 -0.01 -0.06"/>
    </body>
    <body name="arm" pos="0.5 0 0">
      <joint name="arm" axis="0 0 1" pos="-0.1 0 0"/>
      <joint name="lift" type="slide" axis="0 1 0"/>
      <geom type="sphere" size=".01"/>
      <site name="fair3" pos="0 0.04 0.1"/>
      <site name="hook3" pos="0.1 0 0.2"/>
    </body>
    <body name="drum2" pos="0 0.3 0">
      <joint name="drum2" axis="0 0 -1" ref="0.4"/>
      <geom name="drum2" type="cylinder" size=".03 .02" zaxis="0 0 1"/>
      <site name="anc4" pos="0.03 0 0"/>
    </body>
    <site name="fair4" pos="0.01 0.31 0.2"/>
    <site name="pul4" pos="0.2 0.3 0.2"/>
    <site name="hook4" pos="0.2 0.4 0.2"/>
  </worldbody>
  <tendon>
    <spatial name="cable">
      <site site="anc1"/><geom geom="drum" turns="2"/><site site="fair1"/>
    </spatial>
    <spatial name="helix">
      <site site="anc2"/><geom geom="drum" turns="-1.5"/><site site="fair2"/>
    </spatial>
    <spatial name="moving">
      <site site="anc3"/><geom geom="drum" turns="0.4"/><site site="fair3"/><site site="hook3"/>
    </spatial>
    <spatial name="inside">
      <site site="anc4"/><geom geom="drum2" turns="1"/><site site="fair4"/>
      <pulley divisor="2"/><site site="pul4"/><site site="hook4"/>
    </spatial>
  </tendon>
</mujoco>
"""

N = 240  # poses of the sweep


def _sweep(m: mujoco.MjModel) -> np.ndarray:
    """(N, nq): the drum through -4..+3 turns around qpos0 (payout of every tendon, both
    senses), the other joints random."""
    rng = np.random.default_rng(5)
    Q = np.tile(m.qpos0, (N, 1))
    Q[:, 0] = np.linspace(-25.0, 19.0, N)  # drum
    Q[:, 1] = rng.uniform(-0.6, 0.6, N)  # arm
    Q[:, 2] = rng.uniform(-0.1, 0.1, N)  # lift
    Q[:, 3] = 0.4 + rng.uniform(-9.0, 9.0, N)  # drum2
    return Q


@pytest.fixture(scope="module")
def spools():
    m = mujoco.MjModel.from_xml_string(SPOOL_XML)
    model = wj.load_mjcf(m)
    Q = _sweep(m)
    L_mj, J_mj = mujoco_tendons(m, Q)
    out = wj.tendon_kinematics_batch(model, jnp.asarray(Q))
    return m, model, Q, L_mj, J_mj, out


def test_loads_as_spools_with_mujocos_winding_angles(spools):
    m, model, *_ = spools
    assert [e.kind for e in model.tendons[0]] == ["site", "spool", "site"]
    assert len(model.spool_segments) == 4 and model.nwrap == 0
    prm = [m.wrap_prm[k] for k in range(m.nwrap) if m.wrap_type[k] == mujoco.mjtWrap.mjWRAP_SPOOL]
    np.testing.assert_array_equal(np.asarray(model.spool_angle), prm)
    assert "spools: 4" in repr(model)


def test_lengths_and_ten_J_match_mujoco_through_turns_and_payout(spools):
    m, model, Q, L_mj, J_mj, out = spools
    # The sweep passes payout in both senses (the anchor's winding angle changes sign).
    phi = np.asarray(model.spool_angle)[:3, None] + Q[None, :, 0]
    assert (phi.min(axis=1) < -6.5).all() and (phi.max(axis=1) > 6.5).all()
    np.testing.assert_allclose(np.asarray(out.lengths.length), L_mj, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(out.jacobian), J_mj, rtol=0, atol=1e-9)
    assert np.asarray(out.lengths.valid).all()
    # While wound, the moment arm on the drum is the radius, of the winding's sign (tendon 1:
    # fixed fairlead, no axial offset); wound both ways in the sweep.
    wound = np.abs(phi[0]) > np.arccos(0.04 / np.hypot(0.3, 0.1)) + 1e-6
    arm = np.asarray(out.jacobian)[wound, 0, 0]
    np.testing.assert_allclose(arm, 0.04 * np.sign(phi[0][wound]), rtol=0, atol=1e-12)
    assert (arm > 0).any() and (arm < 0).any()


@pytest.mark.slow
def test_sparse_and_gathered_paths_agree(spools, monkeypatch):
    m, model, Q, L_mj, J_mj, out = spools
    sp = wj.tendon_kinematics_batch(model, jnp.asarray(Q), sparse_jacobian=True)
    ent = wj.tendon_jacobian_entries(model)
    np.testing.assert_allclose(np.asarray(ent.dense(sp.jacobian)), np.asarray(out.jacobian),
                               rtol=0, atol=1e-15)  # fmt: skip
    assert not np.abs(J_mj)[:, ent.dense(np.ones(ent.tendon.size)) == 0].any()
    monkeypatch.setattr(paths, "GATHER_MIN_PIECES", 0)
    assert paths._use_gather(model)
    g = wj.tendon_kinematics_batch(model, jnp.asarray(Q))
    np.testing.assert_allclose(np.asarray(g.lengths.length), L_mj, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(g.jacobian), J_mj, rtol=0, atol=1e-9)


def test_ten_J_is_the_derivative_of_the_length_and_continuous_through_payout(spools):
    m, model, Q, L_mj, J_mj, out = spools
    # Poses around tendon 1's payout (phi = +-acos(r / d), the anchor the tangent point) and
    # through it: central differences of our lengths in every dof.
    b = np.arccos(0.04 / np.hypot(0.3, 0.1))
    q_pay = -float(model.spool_angle[0]) + np.array([b, -b])
    drum = np.concatenate([q + np.linspace(-0.02, 0.02, 9) for q in q_pay])
    Qc = np.tile(Q[:1], (drum.size, 1))
    Qc[:, 0] = drum
    h = 1e-6
    Qh = np.concatenate([Qc] + [Qc + s * h * np.eye(4)[k] for k in range(4) for s in (1, -1)])
    Qh = np.concatenate([Qh, Q[: N - len(Qh)]])  # the fixture's shape: nothing to compile
    k = wj.tendon_kinematics_batch(model, jnp.asarray(Qh))
    L = np.asarray(k.lengths.length)[: 9 * drum.size].reshape(9, -1, 4)
    J = np.asarray(k.jacobian)[: drum.size]
    fd = np.stack([(L[1 + 2 * i] - L[2 + 2 * i]) / (2 * h) for i in range(4)], axis=-1)
    np.testing.assert_allclose(J, fd, rtol=0, atol=2e-8)
    # Continuous length and moment arm: neighbouring poses differ by O(step).
    for part in (slice(0, 9), slice(9, 18)):  # through each payout point
        assert np.abs(np.diff(L[0, part, 0])).max() < 0.05 * 0.005
        assert np.abs(np.diff(J[part, 0, 0])).max() < 1e-5
    L_mj, J_mj = mujoco_tendons(m, Qc)
    np.testing.assert_allclose(L[0], L_mj, rtol=0, atol=1e-9)
    np.testing.assert_allclose(J, J_mj, rtol=0, atol=1e-9)


@pytest.mark.slow
def test_gradients_in_the_models_leaves_match_central_differences(spools):
    m, model, Q, *_ = spools
    Qs = jnp.asarray(Q[::40])

    def total(radius, site_pos):
        mdl = _with(model, wrap_radius=radius, site_pos=site_pos)
        return jnp.sum(wj.tendon_kinematics_batch(mdl, Qs).lengths.length)

    # anc1 moved just inside the drum: on its surface (ra = r) the length has a kink in the
    # radius and the anchor's radial position (inside: a radial piece r - ra; outside: a
    # tangent, whose length less its arc grows as (ra - r)^(3/2)); autodiff there gives the
    # one-sided derivative of the outside.
    r0 = model.wrap_radius
    s0 = model.site_pos.at[model.site_names.index("anc1"), 2].set(0.039)
    gr, gs = jax.jit(jax.grad(total, argnums=(0, 1)))(r0, s0)
    # Central differences in the radii and in the anchors' and fairleads' coordinates, all
    # perturbations in one vmapped call.
    h = 1e-6
    r0n, s0n = np.asarray(r0), np.asarray(s0)
    picks = [("r", i, 0) for i in range(r0n.size)]
    picks += [("s", model.site_names.index(n), c) for n in ("anc1", "anc3", "fair2", "fair3")
              for c in range(3)]  # fmt: skip
    R, S = [], []
    for kind, i, c in picks:
        for sgn in (1, -1):
            r, s_ = r0n.copy(), s0n.copy()
            if kind == "r":
                r[i] += sgn * h
            else:
                s_[i, c] += sgn * h
            R.append(r)
            S.append(s_)
    tot = np.asarray(jax.jit(jax.vmap(total))(jnp.asarray(R), jnp.asarray(S)))
    fd = (tot[0::2] - tot[1::2]) / (2 * h)
    got = [float(gr[i]) if kind == "r" else float(gs[i, c]) for kind, i, c in picks]
    np.testing.assert_allclose(got, fd, rtol=1e-6, atol=1e-8)
    assert np.isfinite(np.asarray(gs)).all()


def _with(model, **changes):
    leaves, treedef = jax.tree_util.tree_flatten(model)
    names = wj.Model.__dataclass_fields__  # noqa: F841 (the leaves' order is _LEAVES)
    from wrapjax._src.tree.model import _LEAVES

    leaves = [changes.get(n, x) for n, x in zip(_LEAVES, leaves, strict=True)]
    return jax.tree_util.tree_unflatten(treedef, leaves)


def test_rollout_and_state_accept_spools(spools):
    m, model, Q, L_mj, J_mj, out = spools
    st0 = wj.tendon_state(model, jnp.asarray(Q[0]))
    assert st0.side.shape == (0,)
    _, ro = wj.tendon_rollout(model, jnp.asarray(Q[:60]), st0)
    np.testing.assert_allclose(np.asarray(ro.length), L_mj[:60], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(ro.jacobian), J_mj[:60], rtol=0, atol=1e-9)
    assert np.asarray(ro.valid).all()


@pytest.mark.slow
def test_pose_from_lengths_reproduces_the_lengths(spools):
    m, model, Q, L_mj, *_ = spools
    k = 100
    st = wj.tendon_state(model, jnp.asarray(Q[k]))
    guess = Q[k] + np.array([0.05, -0.05, 0.01, 0.05])
    est = wj.tendon_pose_from_lengths(model, jnp.asarray(L_mj[k]), st, jnp.asarray(guess))
    assert bool(est.converged)
    np.testing.assert_allclose(np.asarray(est.errors), 0.0, rtol=0, atol=1e-9)
    # The drums' angles are observed (arm and lift share one tendon: not both).
    np.testing.assert_allclose(np.asarray(est.q)[[0, 3]], Q[k, [0, 3]], rtol=0, atol=1e-8)


def test_save_mjcf_writes_turns_that_compile_to_the_same_spools(spools, tmp_path):
    m, model, Q, L_mj, J_mj, _ = spools
    p = wj.save_mjcf(model, tmp_path / "spools.xml")
    assert 'turns="' in p.read_text()
    m2 = mujoco.MjModel.from_xml_path(str(p))
    back = wj.load_mjcf(m2)
    np.testing.assert_allclose(np.asarray(back.spool_angle), np.asarray(model.spool_angle),
                               rtol=0, atol=1e-12)  # fmt: skip
    L2, J2 = mujoco_tendons(m2, Q[::10])
    np.testing.assert_allclose(L2, L_mj[::10], rtol=0, atol=1e-9)
    np.testing.assert_allclose(J2, J_mj[::10], rtol=0, atol=1e-9)


IDLER_XML = """
<mujoco>
  <worldbody>
    <body name="drum">
      <joint name="drum" axis="0 0 1"/>
      <geom name="drum" type="cylinder" size=".04 .03"/>
      <site name="anchor" pos=".04 0 0"/>
    </body>
    <geom name="idler" type="cylinder" size=".02 .03" pos=".2 0 0"/>
    <site name="side" pos=".2 .05 0"/>
    <site name="hook" pos=".4 0 0"/>
  </worldbody>
  <tendon>
    <spatial name="cable">
      <site site="anchor"/><geom geom="drum" turns="3"/><geom geom="idler" sidesite="side"/>
      <site site="hook"/>
    </spatial>
  </tendon>
</mujoco>
"""


def test_spool_with_idlers_is_refused_by_name():
    with pytest.raises(ValueError) as e:
        wj.load_mjcf(IDLER_XML)
    msg = str(e.value)
    assert "tendon 1 ('cable'), path element 2: spool with idlers: geom 2 ('drum')" in msg
    assert "geom 1 ('idler')" in msg and "fairlead site directly after the spool" in msg


def test_malformed_spools_are_refused_by_name(spools):
    _, model, *_ = spools
    kw = model_kwargs(model, "spool_angle")
    wj.Model(**kw)  # as loaded: accepted
    site = {n: i for i, n in enumerate(model.site_names)}

    def with_path(t, path):
        tendons = list(kw["tendons"])
        tendons[t] = tuple(PathElement(*e) for e in path)
        return {**kw, "tendons": tuple(tendons)}

    cases = [
        (with_path(0, [("site", site["anc1"]), ("spool", 0), ("site", site["fair1"])]) | {
            "spool_angle": np.zeros(3)}, r"spool_angle: expected 4 angles"),
        (with_path(0, [("site", site["fair1"]), ("spool", 0), ("site", site["anc1"])]),
         r"tendon 1 \('cable'\), element 2: spool 'drum': the anchor 'fair1' must be on the "
         r"drum's body 'drum'"),
        (with_path(0, [("site", site["anc1"]), ("spool", 0), ("site", site["anc2"])]),
         r"the fairlead 'anc2' is on body 'drum', which the drum's hinge moves"),
        (with_path(0, [("site", site["anc1"]), ("spool", 0)]),
         r"a spool must sit between two sites"),
        ({**kw, "jnt_axis": np.concatenate([[[0.6, 0.8, 0.0]], np.asarray(model.jnt_axis)[1:]])},
         r"the hinge 'drum' is not parallel to the cylinder's axis"),
        ({**kw, "spool_angle": np.array([np.nan, 0, 0, 0])}, r"spool_angle\[0\].*non-finite"),
    ]  # fmt: skip
    for kwargs, match in cases:
        with pytest.raises(ValueError, match=match):
            wj.Model(**kwargs)
