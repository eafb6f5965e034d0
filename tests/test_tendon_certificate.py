"""The tendon rollout's step certificate (wrapjax/_src/tendon/certificate.py, issue 9 (b)).

References are independent of wrapjax's kinematics: MuJoCo's own mj_kinematics (joint anchors
and axes, site and geom frames) and mj_integratePos / mj_differentiatePos (the step's path),
and NumPy written from the geometry (azimuths, plane normals, path lengths on dense samples).
"""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import wrapjax as wj
from tests.mjcf_models import SITES_XML, WRAP_XML
from wrapjax._src.tendon.certificate import (
    TendonStepBound,
    TendonStepCertificate,
    _frames,
    _moving_ancestors,
    _moving_world,
    certified_ok,
    tendon_step_bound,
    tendon_step_certificate,
)

SUB = 100  # dense sub-samples per coarse step (the reference rollouts)

# The model is an argument of every jitted function (not a closure): models of one structure
# share one compilation per trajectory shape.
bound_jit = jax.jit(tendon_step_bound)


@jax.jit
def both_jit(model, Q):
    return tendon_step_bound(model, Q), tendon_step_certificate(model, Q)


# ---------------------------------------------------------------------------------------------
# Helpers: MuJoCo paths of steps and local end points.


def step_path(m, q0, v, n):
    """(n + 1, nq) configurations q0 (+) (k / n) v, k = 0..n (mj_integratePos)."""
    out = np.zeros((n + 1, m.nq))
    for k in range(n + 1):
        q = q0.copy()
        mujoco.mj_integratePos(m, q, v, k / n)
        out[k] = q
    return out


def random_walk(m, rng, T, scale):
    """Coarse trajectory (T, nq) of random tangent steps of size ~scale (ball steps < pi) and
    its dense version (SUB sub-steps per step along the same tangent line)."""
    q = m.qpos0.copy()
    mujoco.mj_integratePos(m, q, rng.normal(size=m.nv), 1.0)
    coarse, fine = [q.copy()], [q.copy()]
    for _ in range(T - 1):
        v = rng.normal(size=m.nv) * scale
        for j in range(m.njnt):
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
                d = m.jnt_dofadr[j]
                nv = np.linalg.norm(v[d : d + 3])
                if nv > 3.0:
                    v[d : d + 3] *= 3.0 / nv
        path = step_path(m, q, v, SUB)
        fine.extend(path[1:])
        q = path[-1]
        coarse.append(q.copy())
    return np.asarray(coarse), np.asarray(fine)


def mujoco_local_points(m, model, Q):
    """(T, nwrap, 3) x 2: each wrap segment's end points in its geom's frame (MuJoCo)."""
    d = mujoco.MjData(m)
    sid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in model.site_names]
    gid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in model.wrap_names]
    ws = model.wrap_segments
    P0 = np.zeros((len(Q), len(ws), 3))
    P1 = np.zeros((len(Q), len(ws), 3))
    for t, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for k, w in enumerate(ws):
            g = gid[w.surface]
            R = d.geom_xmat[g].reshape(3, 3)
            P0[t, k] = R.T @ (d.site_xpos[sid[w.site0]] - d.geom_xpos[g])
            P1[t, k] = R.T @ (d.site_xpos[sid[w.site1]] - d.geom_xpos[g])
    return P0, P1


# ---------------------------------------------------------------------------------------------
# Random models: a branched tree of hinges, a slide and a ball, a cylinder and a sphere.


def random_model_xml(rng):
    """One fixed structure (so that every random model shares one compilation), random numbers:
    world - b1 (hinge, carries the cylinder) - b2 (slide + hinge) - b3 (ball); world - b4
    (hinge); the sphere in the world; sites on every body; four tendons, one with two wraps,
    one whose first site is on the cylinder's own body."""

    def f(v):
        return " ".join(f"{x:.6f}" for x in v)

    def pos(lo=0.05, hi=0.3):
        v = rng.normal(size=3)
        return f(v / np.linalg.norm(v) * rng.uniform(lo, hi))

    def axis():
        v = rng.normal(size=3)
        return f(v / np.linalg.norm(v))

    def eu():
        return f(rng.uniform(-1, 1, 3))

    def site(i):
        return f'<site name="s{i}" pos="{pos(0.15, 0.35)}"/>'

    rc, rs = rng.uniform(0.08, 0.14, size=2)
    return f"""
<mujoco model="random_cert">
  <compiler angle="radian" boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <geom name="sph" type="sphere" size="{rs:.6f}" pos="{pos(0, 0.1)}"/>{site(0)}
    <body name="b1" pos="{pos()}" euler="{eu()}">
      <joint name="h1" type="hinge" axis="{axis()}" pos="{pos(0, 0.1)}"/>
      <geom name="cyl" type="cylinder" size="{rc:.6f} 0.2" pos="{pos(0, 0.05)}" euler="{eu()}"/>
      {site(7)}
      <body name="b2" pos="{pos()}" euler="{eu()}">
        <joint name="sl" type="slide" axis="{axis()}"/>
        <joint name="h2" type="hinge" axis="{axis()}" pos="{pos(0, 0.1)}"/>{site(3)}{site(4)}
        <body name="b3" pos="{pos()}" euler="{eu()}">
          <joint name="ba" type="ball" pos="{pos(0, 0.1)}"/>{site(1)}{site(6)}
        </body>
      </body>
    </body>
    <body name="b4" pos="{pos()}" euler="{eu()}">
      <joint name="h4" type="hinge" axis="{axis()}" pos="{pos(0, 0.1)}"/>{site(2)}{site(5)}
    </body>
  </worldbody>
  <tendon>
    <spatial name="t1"><site site="s0"/><geom geom="cyl"/><site site="s1"/></spatial>
    <spatial name="t2"><site site="s2"/><geom geom="sph"/><site site="s3"/></spatial>
    <spatial name="t3"><site site="s4"/><geom geom="cyl"/><site site="s5"/>
      <geom geom="sph"/><site site="s6"/></spatial>
    <spatial name="t4"><site site="s7"/><geom geom="cyl"/><site site="s2"/></spatial>
  </tendon>
</mujoco>
"""


@functools.cache
def random_model(seed):
    xml = random_model_xml(np.random.default_rng(seed))
    return mujoco.MjModel.from_xml_string(xml), wj.load_mjcf(xml)


T_RANDOM = 11  # samples of every random coarse trajectory (one compilation)


# ---------------------------------------------------------------------------------------------
# Forward kinematics of the joints (the start distances of the Gronwall bound).


@pytest.mark.parametrize("xml", [SITES_XML, WRAP_XML, None], ids=["sites", "wraps", "random"])
def test_joint_anchors_and_axes_match_mujoco(xml):
    """Every joint's world anchor and axis (several joints on one body, balls, a free joint)
    against MuJoCo's xanchor / xaxis (a free joint: its body's origin)."""
    if xml is None:
        m, model = random_model(0)
    else:
        m, model = mujoco.MjModel.from_xml_string(xml), wj.load_mjcf(xml)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    mov = _moving_ancestors(model)
    f = jax.jit(
        lambda q: [jnp.stack(x) for x in _moving_world(model, mov, _frames(model, mov), q)[1:]]
    )
    for _ in range(4):
        q = m.qpos0.copy()
        mujoco.mj_integratePos(m, q, rng.normal(size=m.nv), 1.0)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        anchor, axis = (np.asarray(x) for x in f(jnp.asarray(q)))
        for j in range(m.njnt):
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                np.testing.assert_allclose(anchor[j], d.xpos[m.jnt_bodyid[j]], atol=1e-12)
                continue
            np.testing.assert_allclose(anchor[j], d.xanchor[j], atol=1e-12)
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_BALL:
                np.testing.assert_allclose(axis[j], d.xaxis[j], atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Hand-built cases with known answers.


def hinge_xml(offset=(0.0, 0.0), height=0.1, rho=0.3, radius=0.05):
    """A world cylinder along z at the origin; a body on a hinge about z through (offset, 0)
    carrying the site (rho, 0, height) (world frame at q = 0); a fixed world site."""
    ox, oy = offset
    return f"""
<mujoco>
  <compiler angle="radian" boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <geom name="cyl" type="cylinder" size="{radius} 0.5"/>
    <site name="fixed" pos="-0.5 0.05 0.2"/>
    <body name="arm">
      <joint name="h" type="hinge" axis="0 0 1" pos="{ox} {oy} 0"/>
      <site name="moving" pos="{rho} 0 {height}"/>
    </body>
  </worldbody>
  <tendon>
    <spatial><site site="moving"/><geom geom="cyl"/><site site="fixed"/></spatial>
  </tendon>
</mujoco>
"""


def hinge_ratio_bound(x):
    """The certificate's bound / exact azimuth change for a coaxial hinge step of x rad, from
    the module docstring's formulas written out: D = rho x (e^x - 1) / x, rho_lo = rho - D / 2,
    bound = ln(rho^2 / rho_lo^2)."""
    Dr = np.expm1(x)  # D / rho
    return -2.0 * np.log1p(-Dr / 2.0) / x


@pytest.mark.parametrize("dq", [0.02, 0.1, 0.25, 0.5, -0.5, 0.9])
def test_coaxial_hinge_bound_is_tight(dq):
    """A hinge turning a site about the cylinder's own axis: the site moves by rho |dq|, its
    azimuth and the wrap angle by exactly |dq| (rho and gamma constant). The bounds are above
    the exact values and within a factor 1 + 1.2 |dq| (|dq| <= 0.5); the step is certified up
    to |dq| ~ 0.95 rad."""
    rho = 0.3
    model = wj.load_mjcf(hinge_xml(rho=rho))
    Q = jnp.asarray([[0.3], [0.3 + dq]])
    b, c = both_jit(model, Q)
    x = abs(dq)
    motion = float(b.motion0[1, 0])
    assert rho * x <= motion <= rho * x * (1.0 + x)
    assert float(b.motion1[1, 0]) == 0.0  # the world site does not move relative to the world
    delta, wrap = float(b.delta_rad[1, 0]), float(b.wrap_rad[1, 0])
    assert x <= delta <= wrap
    assert wrap == pytest.approx(delta, abs=1e-12)  # gamma is constant
    np.testing.assert_allclose(delta / x, hinge_ratio_bound(x), rtol=1e-9)
    if x <= 0.5:
        assert delta / x <= 1.0 + 1.2 * x
    assert bool(c.side_pos[1, 0]) == bool(c.straight[1, 0]) == (x < 0.95)
    # Row 0 is the zero step.
    assert float(b.wrap_rad[0, 0]) == 0.0 and bool(b.exists[0, 0])


def test_coaxial_hinge_certificate_limit():
    model = wj.load_mjcf(hinge_xml())
    for dq, ok in ((0.9, True), (0.97, False), (2.0, False)):
        c = both_jit(model, jnp.asarray([[0.0], [dq]]))[1]
        assert bool(c.side_pos[1, 0]) == ok, dq


@pytest.mark.parametrize("offset", [(0.1, 0.0), (0.0, -0.2), (0.15, 0.1)])
def test_offset_hinge_bound_holds_and_is_tight(offset):
    """A hinge parallel to the cylinder's axis, off it: the site moves on a circle of radius
    d = |site - hinge axis| by d |dq| (its arc), its azimuth about the cylinder by an amount
    computed here on dense samples; the motion bound is within d |dq| (1 + |dq|) and the
    azimuth bound above the exact change."""
    rho, h = 0.3, 0.1
    model = wj.load_mjcf(hinge_xml(offset=offset, height=h, rho=rho))
    dist = np.hypot(rho - offset[0], offset[1])
    for dq in (0.05, 0.3, -0.6):
        b = both_jit(model, jnp.asarray([[0.0], [dq]]))[0]
        x = abs(dq)
        assert dist * x <= float(b.motion0[1, 0]) <= dist * x * (1.0 + x)
        s = np.linspace(0.0, dq, 2001)
        px = offset[0] + (rho - offset[0]) * np.cos(s) + offset[1] * np.sin(s)
        py = offset[1] + (rho - offset[0]) * np.sin(s) - offset[1] * np.cos(s)
        theta = np.unwrap(np.arctan2(py, px))
        gamma = np.arccos(0.05 / np.hypot(px, py))
        assert float(b.delta_rad[1, 0]) >= np.abs(theta - theta[0]).max()
        # The wrap angle's net change over the step (the tangent point's azimuth).
        tangent = abs((theta[-1] + gamma[-1]) - (theta[0] + gamma[0]))
        assert float(b.wrap_rad[1, 0]) >= tangent


def test_sphere_normal_turn_of_a_hinge_about_the_centre():
    """p0 fixed, p1 on a hinge about an axis through the sphere's centre along p0: the plane
    normal p0 x p1 turns by exactly |dq|; the bound is within the coaxial factor."""
    xml = """
<mujoco>
  <compiler angle="radian" boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <geom name="sph" type="sphere" size="0.05"/>
    <site name="a" pos="0.4 0 0"/>
    <body name="arm">
      <joint name="h" type="hinge" axis="1 0 0"/>
      <site name="b" pos="0 0.3 0"/>
    </body>
  </worldbody>
  <tendon><spatial><site site="a"/><geom geom="sph"/><site site="b"/></spatial></tendon>
</mujoco>
"""
    model = wj.load_mjcf(xml)
    for dq in (0.05, 0.3, 0.6):
        b, c = both_jit(model, jnp.asarray([[0.2], [0.2 + dq]]))
        assert bool(c.side_pos[1, 0]) and bool(c.side_pos[0, 0])
        # |c| = 0.4 * 0.3 is constant and moves by 0.4 D1, D1 = 0.3 dq (e^dq - 1) / dq: the
        # same ratio as the coaxial hinge.
        assert dq <= float(b.normal_rad[1, 0])
        np.testing.assert_allclose(float(b.normal_rad[1, 0]) / dq, hinge_ratio_bound(dq), 1e-9)
        # The angle between the points (constant, pi / 2) is bounded through |p1|'s motion.
        np.testing.assert_allclose(float(b.delta_rad[1, 0]) / dq, hinge_ratio_bound(dq), 1e-9)
    c = both_jit(model, jnp.asarray([[0.0], [0.9]]))[1]
    assert not bool(c.side_pos[1, 0])  # 0.9 rad: the normal bound 2.6 passes the pi / 2 limit


# ---------------------------------------------------------------------------------------------
# Degenerate geometry, shapes and errors.


def test_point_on_the_axis_or_at_the_centre_has_no_bound_and_no_nan():
    xml = """
<mujoco>
  <compiler angle="radian" boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <geom name="cyl" type="cylinder" size="0.05 0.5"/>
    <geom name="sph" type="sphere" size="0.05" pos="1 0 0"/>
    <site name="axis" pos="0 0 0.3"/>
    <site name="centre" pos="1 0 0"/>
    <site name="far" pos="0.5 0.4 0"/>
    <body name="arm">
      <joint name="h" type="hinge" axis="0 1 0"/>
      <site name="m" pos="0.3 0 0.1"/>
    </body>
  </worldbody>
  <tendon>
    <spatial><site site="axis"/><geom geom="cyl"/><site site="m"/></spatial>
    <spatial><site site="centre"/><geom geom="sph"/><site site="far"/></spatial>
    <spatial><site site="far"/><geom geom="cyl"/><site site="m"/></spatial>
  </tendon>
</mujoco>
"""
    model = wj.load_mjcf(xml)
    Q = jnp.asarray([[0.0], [0.0], [0.1]])
    b, c = both_jit(model, Q)
    for x in b:
        assert not np.any(np.isnan(np.asarray(x)))
    ex = np.asarray(b.exists)
    assert not ex[:, 0].any() and not ex[:, 1].any()  # no bound at any step
    assert ex[:, 2].all()
    assert np.isinf(np.asarray(b.wrap_rad)[:, :2]).all()
    # ... but a site on the axis (inside the cross-section) or at the centre makes the segment
    # straight by MuJoCo's convention whatever the history: every step to such a sample is
    # certain, for every previous side (it used to be flagged, though nothing is chosen there).
    for x in c:
        assert np.asarray(x).all()


def test_shapes_no_wraps_one_sample_and_errors():
    model = wj.load_mjcf(SITES_XML)
    m = mujoco.MjModel.from_xml_string(SITES_XML)
    Q = jnp.asarray(np.stack([m.qpos0] * 3))
    b = tendon_step_bound(model, Q)
    assert isinstance(b, TendonStepBound) and all(x.shape == (3, 0) for x in b)
    assert isinstance(tendon_step_certificate(model, Q), TendonStepCertificate)
    wm = wj.load_mjcf(WRAP_XML)
    mw = mujoco.MjModel.from_xml_string(WRAP_XML)
    b1 = jax.eval_shape(tendon_step_bound, wm, jnp.asarray(mw.qpos0[None]))
    assert all(x.shape == (1, wm.nwrap) for x in b1)
    assert b1.exists.dtype == bool and b1.wrap_rad.dtype == jnp.float64
    with pytest.raises(ValueError, match=rf"Q: expected shape \(T, {wm.nq}\)"):
        tendon_step_bound(wm, np.zeros((3, 5)))
    with pytest.raises(TypeError, match="model: expected a wrapjax.Model"):
        tendon_step_bound("model.xml", np.zeros((3, 5)))


def test_certified_ok_picks_the_previous_side_and_is_cumulative():
    T = jnp.asarray
    cert = TendonStepCertificate(
        straight=T([[True], [True], [False], [True]]),
        side_pos=T([[True], [False], [True], [True]]),
        side_neg=T([[False], [True], [True], [True]]),
    )
    # Sides after each sample: start straight, wrap +1 at 1, -1 at 2, straight at 3.
    ok = certified_ok(cert, T([0]), T([[0], [1], [-1], [0]]))
    # Step 0 from straight: straight[0]; step 1 from 0: straight[1]; step 2 from +1:
    # side_pos[2]; step 3 from -1: side_neg[3].
    assert ok[:, 0].tolist() == [True, True, True, True]
    ok = certified_ok(cert, T([-1]), T([[0], [0], [1], [1]]))
    assert ok[:, 0].tolist() == [False, False, False, False]  # side_neg[0] is False
    ok = certified_ok(cert, T([0]), T([[0], [0], [0], [0]]))
    assert ok[:, 0].tolist() == [True, True, False, False]


# ---------------------------------------------------------------------------------------------
# Random models and steps: rigour (bounds >= dense observations) and the rollout's correctness.


def observed(m, model, fine, T):
    """Dense NumPy observations per coarse step (T, nwrap): path length (chord sums) of both
    end points; for cylinders max change of the azimuth difference Delta and of the tangent
    point azimuths; for spheres max turn of the plane normal, max change of the angle between
    the points, max longer-way arc; min distance of the points to the axis / centre."""
    P0, P1 = mujoco_local_points(m, model, fine)
    r = np.asarray(model.wrap_radius)[[w.surface for w in model.wrap_segments]]
    sph = np.asarray([model.wrap_type[w.surface] == "sphere" for w in model.wrap_segments])
    out = {k: np.zeros((T, model.nwrap)) for k in ("m0", "m1", "delta", "wrap", "normal", "long")}
    out["dmin"] = np.full((T, model.nwrap), np.inf)
    for t in range(1, T):
        a0, a1 = P0[(t - 1) * SUB : t * SUB + 1], P1[(t - 1) * SUB : t * SUB + 1]
        out["m0"][t] = np.linalg.norm(np.diff(a0, axis=0), axis=-1).sum(0)
        out["m1"][t] = np.linalg.norm(np.diff(a1, axis=0), axis=-1).sum(0)
        for k in range(model.nwrap):
            p0, p1 = a0[:, k], a1[:, k]
            if sph[k]:
                n0, n1 = np.linalg.norm(p0, axis=-1), np.linalg.norm(p1, axis=-1)
                c = np.cross(p0, p1)
                n = c / np.linalg.norm(c, axis=-1, keepdims=True)
                out["normal"][t, k] = np.arccos(np.clip(n @ n[0], -1, 1)).max()
                ang = np.arctan2(np.linalg.norm(c, axis=-1), np.sum(p0 * p1, -1))
                out["delta"][t, k] = np.abs(ang - ang[0]).max()
                g = np.arccos(np.minimum(r[k] / n0, 1)) + np.arccos(np.minimum(r[k] / n1, 1))
                out["long"][t, k] = (2 * np.pi - ang - g).max()
                out["dmin"][t, k] = min(n0.min(), n1.min())
            else:
                th0 = np.unwrap(np.arctan2(p0[:, 1], p0[:, 0]))
                th1 = np.unwrap(np.arctan2(p1[:, 1], p1[:, 0]))
                rho0, rho1 = np.hypot(p0[:, 0], p0[:, 1]), np.hypot(p1[:, 0], p1[:, 1])
                dd = (th1 - th0) - (th1[0] - th0[0])
                out["delta"][t, k] = np.abs(dd).max()
                g = np.arccos(np.minimum(r[k] / rho0, 1)) + np.arccos(np.minimum(r[k] / rho1, 1))
                out["wrap"][t, k] = abs(dd[-1] - (g[-1] - g[0]))  # net change of the wrap angle
                out["dmin"][t, k] = min(rho0.min(), rho1.min())
    return out


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_bounds_hold_on_dense_samples_of_random_steps(seed):
    """Property: wherever a bound exists it is >= what dense samples of the step observe
    (MuJoCo's kinematics along mj_integratePos), for steps from 0.02 to 0.8 rad per joint."""
    m, model = random_model(seed)
    rng = np.random.default_rng(100 + seed)
    n_exists, n_steps = 0, 0
    for scale in (0.02, 0.1, 0.3, 0.8):
        coarse, fine = random_walk(m, rng, T_RANDOM, scale)
        b = jax.tree_util.tree_map(np.asarray, bound_jit(model, jnp.asarray(coarse)))
        obs = observed(m, model, fine, len(coarse))
        ex = b.exists[1:]
        n_exists += int(ex.sum())
        # Row 0 is the zero step at Q[0].
        assert np.all(b.motion0[0] == 0) and np.all(b.motion1[0] == 0)
        assert np.all(b.wrap_rad[0][b.exists[0]] == 0) and np.all(b.normal_rad[0][b.exists[0]] == 0)
        n_steps += ex.size
        sph = np.asarray([model.wrap_type[w.surface] == "sphere" for w in model.wrap_segments])
        tol = 1e-12
        assert np.all(obs["m0"][1:] <= b.motion0[1:] + tol)
        assert np.all(obs["m1"][1:] <= b.motion1[1:] + tol)
        assert np.all((obs["delta"][1:] <= b.delta_rad[1:] + tol)[ex])
        assert np.all(((obs["wrap"][1:] <= b.wrap_rad[1:] + tol) | sph[None])[ex])
        assert np.all((obs["normal"][1:] <= b.normal_rad[1:] + tol)[ex])
        assert np.all((obs["long"][1:] <= b.long_arc_max_rad[1:] + tol)[ex & sph[None]])
        r = np.asarray(model.wrap_radius)[[w.surface for w in model.wrap_segments]]
        assert np.all((obs["dmin"][1:] >= r[None] - tol)[ex])
    assert n_exists > 0.3 * n_steps  # most bounds exist: the property is exercised


def _run(model, Q, max_step):
    s = wj.tendon_state(model, Q[0])
    _, out = wj.tendon_rollout(model, Q, s, max_step_rad=max_step)
    return out, certified_ok(tendon_step_certificate(model, Q), s.side, out.side)


run_jit = jax.jit(jax.vmap(_run, in_axes=(None, 0, 0)))
SCALES = (0.03, 0.08, 0.15, 0.25, 0.4, 0.8)


@pytest.fixture(scope="module")
def rollouts():
    """Coarse rollouts (no max-step heuristic: flags come from the certificate and the kernels'
    own geometry checks) and their 100x sub-sampled references, random models and steps of
    0.03 to 0.8 rad (standard deviation) per joint. The coarse trajectories are run with every
    sample after the first repeated SUB times (zero steps, which change no state and no
    certificate), so that coarse and fine rollouts share one shape, one batch and one
    compilation; the coarse samples are then rows 0, SUB, 2 SUB, ..."""
    res = []
    for seed in (0, 1, 2):
        m, model = random_model(seed)
        rng = np.random.default_rng(200 + seed)
        walks = [random_walk(m, rng, T_RANDOM, s) for s in SCALES]
        C = np.stack([w[0] for w in walks])
        C = np.concatenate([C[:, :1], np.repeat(C[:, 1:], SUB, axis=1)], axis=1)
        F = np.stack([w[1] for w in walks])
        max_step = np.asarray([1e9] * len(SCALES) + [0.5 * np.pi] * len(SCALES))
        out, ok = run_jit(model, jnp.asarray(np.concatenate([C, F])), jnp.asarray(max_step))
        out, ok = jax.tree_util.tree_map(np.asarray, (out, ok))
        n = len(SCALES)
        # The repeated samples are no-ops: every row of a block equals the block's first row.
        # (the wrap angle is recomputed at each zero step: equal to rounding).
        for x in (out.side, out.turns, out.angle, out.ok, ok):
            blocks = x[:n, 1:].reshape(n, T_RANDOM - 1, SUB, -1)
            np.testing.assert_allclose(blocks, blocks[:, :, :1] + 0 * blocks, rtol=0, atol=1e-12)
        coarse = jax.tree_util.tree_map(lambda x, n=n: x[:n, ::SUB], out)
        fine = jax.tree_util.tree_map(lambda x, n=n: x[n:], out)
        res.append((model, (coarse, ok[:n, ::SUB], fine, ok[n:])))
    return res


@pytest.mark.slow
def test_certified_coarse_steps_equal_the_subsampled_rollout(rollouts):
    """Wherever the coarse rollout is certified (and the kernels flag nothing), its sides,
    turns, wrap angles and lengths equal those of the rollout sub-sampled 100x (itself
    certified); every coarse sample whose state is wrong is flagged by the certificate."""
    n_cmp, n_wrong, n_wrong_flagged, n_flagged = 0, 0, 0, 0
    for model, (co, c_ok, fi, f_ok) in rollouts:
        ten = np.asarray([w.tendon for w in model.wrap_segments])
        sl = slice(None, None, SUB)
        truth_ok = (fi.ok & f_ok)[:, sl]  # (B, T, nwrap)
        wrong = (co.side != fi.side[:, sl]) | (co.turns != fi.turns[:, sl])
        wrong = wrong | (np.abs(co.angle - fi.angle[:, sl]) > 1e-9)
        trusted = co.ok & c_ok
        cmp = trusted & truth_ok
        assert not np.any(wrong & cmp)
        n_cmp += int(cmp.sum())
        n_wrong += int((wrong & truth_ok).sum())
        n_wrong_flagged += int((wrong & truth_ok & ~c_ok).sum())
        n_flagged += int((truth_ok & ~c_ok).sum())
        # Lengths of tendons whose every wrap is trusted.
        B, T = co.length.shape[:2]
        rows = np.ones((B, T, model.ntendon), bool)
        for k, t in enumerate(ten):
            rows[..., t] &= cmp[..., k]
        rows &= co.valid & fi.valid[:, sl]
        np.testing.assert_allclose(co.length[rows], fi.length[:, sl][rows], rtol=0, atol=1e-12)
    assert n_wrong_flagged == n_wrong  # every wrong coarse state is flagged by the certificate
    assert n_cmp > 200 and n_wrong >= 5, (n_cmp, n_wrong, n_flagged)


@pytest.mark.slow
def test_step_bound_vmap_equals_loop():
    m, model = random_model(1)
    rng = np.random.default_rng(5)
    Qs = np.stack([random_walk(m, rng, T_RANDOM, s)[0] for s in (0.1, 0.4, 1.0)])
    b_v = jax.jit(jax.vmap(tendon_step_bound, in_axes=(None, 0)))(model, jnp.asarray(Qs))
    for i in range(len(Qs)):
        b_i = bound_jit(model, jnp.asarray(Qs[i]))
        for a, bb in zip(b_i, b_v, strict=True):
            np.testing.assert_allclose(np.asarray(bb[i]), np.asarray(a), rtol=1e-13, atol=0)
