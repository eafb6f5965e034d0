"""End sites inside a wrap surface: MuJoCo's straight segment is the model's path (issue: `valid`
means "trust this value").

Where an end site of a wrap segment lies inside the surface (a cylinder's cross-section, a
sphere), MuJoCo's `mju_wrap` returns -1: the segment is straight by definition. Such a value is
MuJoCo's and the model's, so `valid` is True there; the geometry is reported separately
(`wrap_degenerate`). A slide carries two sites through a cylinder's cross-section and through a
sphere: lengths equal MuJoCo's at every pose, `valid` and the history stay True along the
trajectory, and the flags equal the geometry measured from MuJoCo's own site and geom poses.
Cases that are really not to be trusted (a wrapped state given where a site is inside, a step
too coarse to certify) are still flagged.
"""

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from test_tendon import mujoco_tendons

import wrapjax as wj
from tests.mjcf_models import MYO
from wrapjax._src.tendon import paths

R_CYL, R_SPH = 0.05, 0.05
INSIDE_XML = f"""
<mujoco model="inside_site">
  <compiler angle="radian"/>
  <worldbody>
    <geom name="cyl" type="cylinder" size="{R_CYL} 0.3"/>
    <geom name="sph" type="sphere" size="{R_SPH}" pos="0 0.5 0"/>
    <site name="s0" pos="-0.3 0 0.01"/>
    <site name="t0" pos="-0.3 0.5 0.01"/>
    <body name="slider">
      <joint name="x" type="slide" axis="1 0 0" range="-0.2 0.4"/>
      <site name="s1" pos="0 0.02 0.05"/>
      <site name="t1" pos="0 0.52 0.03"/>
      <geom type="sphere" size="0.01" pos="0 0 0.2" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="cyl"><site site="s0"/><geom geom="cyl"/><site site="s1"/></spatial>
    <spatial name="sph"><site site="t0"/><geom geom="sph"/><site site="t1"/></spatial>
  </tendon>
</mujoco>
"""
# The slide out and back: straight, into the cross-section, out of it into a cut (wrapped),
# and back. Samples 0.01 apart, none on a boundary.
X = np.round(np.concatenate([np.arange(-0.2, 0.4, 0.01), np.arange(0.4, -0.2001, -0.01)]), 10)


def mujoco_inside(m, Q):
    """Per pose and tendon: an end site inside its wrap geom (cylinder: distance from the axis
    below the radius; sphere: from the centre), from MuJoCo's site and geom poses."""
    d = mujoco.MjData(m)
    out = np.zeros((len(Q), 2), bool)
    for k, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for t, (g, a, b, planar) in enumerate(
            (("cyl", "s0", "s1", True), ("sph", "t0", "t1", False))
        ):
            gi = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)
            R, c = d.geom_xmat[gi].reshape(3, 3), d.geom_xpos[gi]
            for s in (a, b):
                p = R.T @ (d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s)] - c)
                out[k, t] |= np.linalg.norm(p[:2] if planar else p) < m.geom_size[gi, 0]
    return out


@pytest.fixture(scope="module")
def inside():
    m = mujoco.MjModel.from_xml_string(INSIDE_XML)
    model = wj.load_mjcf(INSIDE_XML)
    Q = X[:, None]
    L_ref, J_ref = mujoco_tendons(m, Q)
    deg = mujoco_inside(m, Q)
    # Both tendons pass through every case: straight outside, inside, wrapped outside.
    assert deg.any(0).all() and (~deg).any(0).all()
    return m, model, Q, L_ref, J_ref, deg


@pytest.mark.parametrize("gathered", [False, True])
def test_site_inside_is_mujocos_straight_path_and_valid(inside, monkeypatch, gathered):
    _, model, Q, L_ref, J_ref, deg = inside
    if gathered:
        monkeypatch.setattr(paths, "GATHER_MIN_PIECES", 0)
    k = jax.jit(lambda Q: wj.tendon_kinematics_batch(model, Q))(jnp.asarray(Q))
    tl = k.lengths
    np.testing.assert_allclose(tl.length, L_ref, rtol=1e-12, atol=0)
    np.testing.assert_allclose(k.jacobian, J_ref, rtol=0, atol=1e-12)
    assert np.asarray(tl.valid).all() and np.asarray(tl.wrap_valid).all()
    np.testing.assert_array_equal(np.asarray(tl.wrap_degenerate), deg)  # one wrap per tendon
    side = np.asarray(k.state.side)
    assert (side[deg] == 0).all() and (side[~deg] != 0).any()  # straight inside; wraps elsewhere
    assert np.asarray(k.state.ok).all()
    st = jax.jit(jax.vmap(lambda q: wj.tendon_state(model, q)))(jnp.asarray(Q))
    assert np.asarray(st.ok).all()


def test_rollout_through_the_surface_is_valid_and_equals_mujoco(inside):
    """Carried along the slide's motion the state equals MuJoCo's memoryless one (no sidesite,
    the shorter way); entering the cross-section from a wrap and leaving it into a cut are the
    convention's jumps, certified (nothing is chosen there), so the history stays trustworthy."""
    _, model, Q, L_ref, J_ref, deg = inside
    Qj = jnp.asarray(Q)
    _, out = jax.jit(lambda Q: wj.tendon_rollout(model, Q, wj.tendon_state(model, Q[0])))(Qj)
    np.testing.assert_allclose(out.length, L_ref, rtol=1e-12, atol=0)
    np.testing.assert_allclose(out.jacobian, J_ref, rtol=0, atol=1e-12)
    assert np.asarray(out.valid).all() and np.asarray(out.ok).all()
    np.testing.assert_array_equal(np.asarray(out.wrap_degenerate), deg)
    # The length jumps where a wrapped segment's site enters the surface (MuJoCo's as well): a
    # continuous length moves by at most the slide's step, 0.01, per sample.
    jump = np.abs(np.diff(L_ref, axis=0)).max(0)
    assert (jump > 0.012).all()
    # Every step is certified for a straight segment (also the steps out of the surface).
    assert np.asarray(wj.tendon_step_certificate(model, Qj).straight).all()


@pytest.mark.slow
def test_really_untrustworthy_cases_are_still_flagged(inside):
    _, model, Q, _, _, deg = inside
    # A wrapped state given where a site is inside: not MuJoCo's path, not the model's.
    i = np.nonzero(deg[:, 0])[0][:3]
    n = i.size
    state = wj.TendonState(
        side=jnp.full((n, model.nwrap), -1, jnp.int32),
        turns=jnp.zeros((n, model.nwrap), jnp.int32),
        angle=jnp.full((n, model.nwrap), 1.0),
        ok=jnp.ones((n, model.nwrap), bool),
    )
    from wrapjax._src.kernels.surface import WrapSegmentState

    k = wj.tendon_kinematics_batch(model, jnp.asarray(Q[i]), WrapSegmentState(*state))
    assert not np.asarray(k.lengths.valid)[:, 0].any()
    assert not np.asarray(k.lengths.wrap_valid)[:, 0].any()
    assert np.asarray(k.lengths.wrap_degenerate)[:, 0].all()
    # One step from straight (x = -0.2) to wrapped (x = 0.4) through the surface: the carried
    # state happens to be MuJoCo's, but the step is too coarse to certify: flagged.
    Qc = jnp.asarray([[-0.2], [0.4]])
    _, out = wj.tendon_rollout(model, Qc, wj.tendon_state(model, Qc[0]))
    assert not np.asarray(out.valid)[1].any() and not np.asarray(out.ok)[1].any()
    assert np.asarray(out.valid)[0].all()


def test_pose_from_lengths_where_sites_are_inside(inside):
    """Joint coordinates from the lengths at a pose with both sites inside their surfaces
    converge and are valid (the solver filters on `valid`)."""
    m, model, _, _, _, _ = inside
    q = np.array([0.005])
    L = mujoco_tendons(m, q[None])[0][0]
    est = wj.tendon_pose_from_lengths(model, L, wj.tendon_state(model, q + 0.02), q + 0.02)
    assert bool(est.converged) and np.asarray(est.valid).all()
    assert abs(float(est.q[0]) - q[0]) < 1e-9


def test_myo_elbow_invalid_only_where_mujoco_differs():
    """myo-sim's elbow at random poses within the joint ranges: every entry whose value equals
    MuJoCo's is valid (no `valid = False` at a value MuJoCo gives)."""
    path = os.path.join(MYO, "elbow", "myoelbow_2dof6muscles.xml")
    m = mujoco.MjModel.from_xml_path(path)
    model = wj.load_mjcf(path)
    rng = np.random.default_rng(70)
    Q = np.tile(m.qpos0, (200, 1))
    for j in range(m.njnt):
        if m.jnt_limited[j]:
            Q[:, m.jnt_qposadr[j]] = rng.uniform(*m.jnt_range[j], 200)
    L_ref, _ = mujoco_tendons(m, Q)
    k = jax.jit(lambda Q: wj.tendon_kinematics_batch(model, Q))(jnp.asarray(Q))
    L = np.asarray(k.lengths.length)
    same = np.abs(L - L_ref) <= 1e-9 * np.abs(L_ref)
    assert same.all()
    assert (~np.asarray(k.lengths.valid) & same).mean() == 0.0
