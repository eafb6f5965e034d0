"""load_mjcf on hand-built models with known answers (issue "every real model loads"): mocap
bodies, sidesites on another body than their wrap geom (MuJoCo's arm26 layout), a tendon that
starts with a pulley, capstan coefficients as data, a spool followed by a site, and the
refusals by name (a spool followed by idlers, wrapping chains, other wrap geoms, a sidesite on
another body inside its surface at qpos0).

Each model is compared with MuJoCo (mj_kinematics + mj_comPos + mj_tendon) at random poses in
one `tendon_kinematics_batch` call (one compile per model)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from test_tendon import mujoco_tendons
from test_tree import random_qpos

import wrapjax as wj
from wrapjax._src.tendon import paths

TOL = 1e-9
N = 24

MOCAP_XML = """
<mujoco model="mocap">
  <compiler angle="radian" boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <site name="w0" pos="0.4 -0.3 0.1"/>
    <body name="arm" pos="0 0 0.1">
      <joint name="h" type="hinge" axis="0 0.3 1" range="-2 2"/>
      <geom type="capsule" size="0.02" fromto="0 0 0 0.5 0 0"/>
      <site name="tip" pos="0.5 0.05 0"/>
      <body name="hand" pos="0.5 0 0">
        <joint name="b" type="ball"/>
        <geom type="sphere" size="0.03"/>
        <site name="hs" pos="0.1 0.02 0.03"/>
      </body>
    </body>
    <body name="target" mocap="true" pos="0.3 0.6 0.2" quat="0.9 0.1 0.3 -0.2">
      <geom name="tcyl" type="cylinder" size="0.05 0.2" contype="0" conaffinity="0"/>
      <site name="tside" pos="0.15 0.1 0"/>
      <site name="ts" pos="0.1 0 0.05"/>
      <body name="tchild" pos="0 0 0.1" euler="0.2 0 0.4">
        <site name="tc" pos="0.08 0.07 0"/>
      </body>
    </body>
  </worldbody>
  <tendon>
    <spatial name="to_target"><site site="ts"/><site site="hs"/></spatial>
    <spatial name="around_target">
      <site site="tip"/><geom geom="tcyl" sidesite="tside"/><site site="tc"/>
    </spatial>
    <spatial name="plain"><site site="w0"/><site site="hs"/></spatial>
  </tendon>
</mujoco>
"""

# MuJoCo's arm26 layout: each cylinder on the body that its joint turns (coaxial with the
# hinge), its sidesites on the body before it (the world, the upper arm), so that the sidesite
# never enters the cylinder; a sphere on a ball joint with its sidesite on the forearm.
CROSS_XML = """
<mujoco model="arm26like">
  <compiler angle="radian" boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <site name="origin" pos="-0.05 0.1 0.01"/>
    <site name="origin2" pos="-0.06 -0.09 -0.02"/>
    <site name="sh_front" pos="0.02 0.2 0"/>
    <site name="sh_back" pos="-0.03 -0.2 0"/>
    <body name="upper">
      <joint name="shoulder" type="hinge" axis="0 0 1" range="-1.5 1.5"/>
      <geom name="sh_cyl" type="cylinder" size="0.05 0.1"/>
      <site name="up1" pos="0.2 0.06 0"/>
      <site name="up2" pos="0.2 -0.06 0"/>
      <site name="el_front" pos="0.5 0.15 0"/>
      <site name="el_back" pos="0.52 -0.15 0.01"/>
      <body name="fore" pos="0.5 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1" range="-2.5 2.5"/>
        <geom name="el_cyl" type="cylinder" size="0.04 0.1"/>
        <site name="f1" pos="0.3 0.03 0.01"/>
        <site name="f2" pos="0.25 -0.03 -0.01"/>
        <site name="wr_side" pos="0.45 0.1 0.05"/>
        <body name="hand" pos="0.4 0 0">
          <joint name="wrist" type="ball"/>
          <geom name="wr_sph" type="sphere" size="0.03"/>
          <site name="h1" pos="0.1 -0.02 0.03"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <spatial name="flexor">
      <site site="origin"/><geom geom="sh_cyl" sidesite="sh_front"/><site site="up1"/>
      <geom geom="el_cyl" sidesite="el_front"/><site site="f1"/>
    </spatial>
    <spatial name="extensor">
      <site site="origin2"/><geom geom="sh_cyl" sidesite="sh_back"/><site site="up2"/>
      <geom geom="el_cyl" sidesite="el_back"/><site site="f2"/>
    </spatial>
    <spatial name="wrist">
      <site site="f1"/><geom geom="wr_sph" sidesite="wr_side"/><site site="h1"/>
    </spatial>
  </tendon>
</mujoco>
"""

PULLEY_XML = """
<mujoco model="lead_pulley">
  <compiler angle="radian" boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <site name="w0" pos="0.5 0 0.05"/>
    <site name="w1" pos="-0.5 0.2 0"/>
    <body name="b" euler="0.1 0.2 0">
      <joint name="j" type="hinge" axis="0 0 1"/>
      <geom name="cyl" type="cylinder" size="0.08 0.3"/>
      <site name="side" pos="0 0.3 0"/>
      <body name="c" pos="0.2 0.1 0">
        <joint name="s" type="slide" axis="1 0 0" range="-0.1 0.1"/>
        <joint name="k" type="ball"/>
        <site name="sb" pos="-0.5 0.1 0.02"/>
      </body>
    </body>
  </worldbody>
  <tendon>
    <spatial name="lead">
      <pulley divisor="2"/><site site="w0"/><geom geom="cyl" sidesite="side"/><site site="sb"/>
      <pulley divisor="3"/><site site="w1"/><site site="sb"/>
    </spatial>
    <spatial name="lead_sites"><pulley divisor="2.5"/><site site="w1"/><site site="sb"/></spatial>
  </tendon>
</mujoco>
"""


def _compare(xml: str, seed: int):
    """Our lengths, ten_J and states against MuJoCo's at N random poses (one batch call)."""
    m = mujoco.MjModel.from_xml_string(xml)
    model = wj.load_mjcf(m)
    Q = random_qpos(m, N, np.random.default_rng(seed))
    k = jax.jit(wj.tendon_kinematics_batch)(model, jnp.asarray(Q))
    L, J = mujoco_tendons(m, Q)
    np.testing.assert_allclose(np.asarray(k.lengths.length), L, rtol=0, atol=TOL)
    np.testing.assert_allclose(np.asarray(k.jacobian), J, rtol=0, atol=TOL)
    return m, model, Q, k


def test_mocap_body_is_a_fixed_body_at_its_default_mocap_pose():
    m, model, Q, _ = _compare(MOCAP_XML, 1)
    target = model.body_names.index("target")
    assert model.body_mocap == tuple(i == target for i in range(model.nbody))
    d = mujoco.MjData(m)
    for q in Q[:4]:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        poses = wj.body_poses(model, jnp.asarray(q))
        np.testing.assert_allclose(np.asarray(poses.xpos), d.xpos, rtol=0, atol=TOL)
    # Moving the mocap body is changing its body_pos / body_quat (leaves), as mocap_pos /
    # mocap_quat in MuJoCo.
    pos, quat = np.array([-0.2, 0.5, 0.3]), np.array([0.8, -0.2, 0.1, 0.3])
    quat /= np.linalg.norm(quat)
    bp = np.asarray(model.body_pos).copy()
    bq = np.asarray(model.body_quat).copy()
    bp[target], bq[target] = pos, quat
    moved = wj.Model(**{**_fields(model), "body_pos": bp, "body_quat": bq})
    d.mocap_pos[0], d.mocap_quat[0] = pos, quat
    d.qpos[:] = Q[0]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_tendon(m, d)
    got = wj.tendon_kinematics_batch(moved, jnp.asarray(Q[:1]))
    np.testing.assert_allclose(np.asarray(got.lengths.length[0]), d.ten_length, atol=TOL)
    assert not np.allclose(d.ten_length, mujoco_tendons(m, Q[:1])[0][0])  # it did move


def _fields(model: wj.Model) -> dict:
    """The constructor arguments that rebuild `model`."""
    keys = (
        "body_parent body_pos body_quat body_mocap jnt_type jnt_body jnt_axis jnt_pos jnt_range "
        "jnt_limited qpos0 site_body site_pos site_quat wrap_type wrap_body wrap_pos wrap_quat "
        "wrap_radius pulley_divisor tendons path_capstan body_names jnt_names site_names "
        "wrap_names tendon_names"
    ).split()
    return {k: getattr(model, k) for k in keys}


def _mujoco_sides(m: mujoco.MjModel, model: wj.Model, Q: np.ndarray):
    """Per pose and wrap segment: whether MuJoCo wraps it, and for cylinders the direction
    (+1 / -1) in which the tendon goes round the axis (0 for spheres), from d.wrap_xpos."""
    d = mujoco.MjData(m)
    geom_of = {model.wrap_names[g]: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
               for g, n in enumerate(model.wrap_names)}  # fmt: skip
    wrapped = np.zeros((len(Q), model.nwrap), bool)
    turn = np.zeros((len(Q), model.nwrap), int)
    for i, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        for k, w in enumerate(model.wrap_segments):
            g = geom_of[model.wrap_names[w.surface]]
            a, n = d.ten_wrapadr[w.tendon], d.ten_wrapnum[w.tendon]
            obj = list(d.wrap_obj.reshape(-1)[a : a + n])  # flat: one entry per path point
            if g not in obj:
                continue
            wrapped[i, k] = True
            j = a + obj.index(g)
            R, c = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
            p0, t0 = (R.T @ (d.wrap_xpos.reshape(-1, 3)[x] - c) for x in (j - 1, j))
            if model.wrap_type[w.surface] == "cylinder":
                turn[i, k] = int(np.sign(p0[0] * t0[1] - p0[1] * t0[0]))
    return wrapped, turn


@pytest.mark.parametrize("gathered", [False, True])
def test_sidesites_on_other_bodies_follow_mujoco(monkeypatch, gathered):
    if gathered:  # the large-model path, on this small model
        monkeypatch.setattr(paths, "GATHER_MIN_PIECES", 0)
    m, model, Q, k = _compare(CROSS_XML, 2)
    assert paths._use_gather(model) == gathered
    assert model.wrap_inside == (False,) * 5
    sides = [model.site_names[w.sidesite] for w in model.wrap_segments]
    assert [model.site_body[w.sidesite] != model.wrap_body[w.surface]
            for w in model.wrap_segments] == [True] * 5  # fmt: skip
    assert sides == ["sh_front", "el_front", "sh_back", "el_back", "wr_side"]
    wrapped, turn = _mujoco_sides(m, model, Q)
    side = np.asarray(k.state.side)
    np.testing.assert_array_equal(side != 0, wrapped)
    assert np.asarray(k.state.ok).all()
    # the side chosen: one fixed relation between our side and MuJoCo's direction round the
    # axis, over both directions (the flexor and the extensor pass on opposite sides)
    cyl = np.asarray([model.wrap_type[w.surface] == "cylinder" for w in model.wrap_segments])
    on = wrapped & cyl[None, :]
    rel = side[on] * turn[on]
    assert set(turn[on].tolist()) == {-1, 1} and len(set(rel.tolist())) == 1
    assert wrapped[:, ~cyl].any() and wrapped[:, cyl].any()
    # the single-configuration state (wrap_geometry, as the rollout reads it) is the same
    for i in range(3):
        st = wj.tendon_state(model, jnp.asarray(Q[i]))
        np.testing.assert_array_equal(np.asarray(st.side), side[i])


def test_sidesite_on_another_body_inside_at_qpos0_is_refused_by_name():
    xml = CROSS_XML.replace('name="el_front" pos="0.5 0.15 0"', 'name="el_front" pos="0.5 0.01 0"')
    with pytest.raises(ValueError) as e:
        wj.load_mjcf(xml)
    msg = str(e.value)
    assert msg.startswith("XML string: tendon 1 ('flexor'), path element 4: sidesite inside")
    assert "('el_front') (body 'upper')" in msg and "('el_cyl') (body 'fore')" in msg
    assert "move the sidesite onto the geom's body" in msg


@pytest.mark.parametrize("gathered", [False, True])
def test_a_tendon_may_start_with_a_pulley(monkeypatch, gathered):
    if gathered:
        monkeypatch.setattr(paths, "GATHER_MIN_PIECES", 0)
    m, model, Q, k = _compare(PULLEY_XML, 3)
    assert paths._use_gather(model) == gathered
    assert [e.kind for e in model.tendons[0]][:2] == ["pulley", "site"]
    assert [w.pulley for w in model.wrap_segments] == [0]
    assert [s.pulley for s in model.straight_segments] == [1, 2]
    # the path ends with a site
    with pytest.raises(ValueError, match="a pulley cannot end a tendon"):
        wj.Model(**{**_fields(model), "tendons": [model.tendons[1][::-1]],
                    "tendon_names": None, "path_capstan": None})  # fmt: skip


SPOOL_XML = """
<mujoco model="winch">
  <worldbody>
    <site name="fairlead" pos="0.3 0 0.5"/>
    <body name="drum">
      <joint name="drum" axis="0 1 0"/>
      <geom name="drum" type="cylinder" size=".04 .03" zaxis="0 1 0" mass="1"/>
      <site name="anchor" pos="0 0 .04"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="cable" stiffness="10">
      <site site="anchor"/><geom geom="drum" turns="5"/><site site="fairlead"/>
    </spatial>
  </tendon>
</mujoco>
"""


def test_a_spool_followed_by_a_site_loads(tmp_path):
    p = tmp_path / "winch.xml"
    p.write_text(SPOOL_XML)
    model = wj.load_mjcf(p)  # tests/test_spool.py: its kinematics against MuJoCo's
    assert [e.kind for e in model.tendons[0]] == ["site", "spool", "site"]
    m = mujoco.MjModel.from_xml_path(str(p))
    assert float(model.spool_angle[0]) == float(m.wrap_prm[1])


def test_a_spool_followed_by_idlers_is_refused_by_name(tmp_path):
    p = tmp_path / "winch_idler.xml"
    p.write_text(
        SPOOL_XML.replace(
            '<site name="fairlead" pos="0.3 0 0.5"/>',
            '<site name="fairlead" pos="0.3 0 0.5"/><geom name="idler" type="cylinder" '
            'size=".02 .03" zaxis="0 1 0" pos=".2 0 .2"/><site name="side" pos=".2 0 .25"/>',
        ).replace(
            '<site site="fairlead"/>',
            '<geom geom="idler" sidesite="side"/><site site="fairlead"/>',
        )
    )
    with pytest.raises(ValueError) as e:
        wj.load_mjcf(p)
    msg = str(e.value)
    assert msg.startswith(
        f"{p}: tendon 1 ('cable'), path element 2: spool with idlers: geom 2 ('drum')"
    )
    assert "geom 1 ('idler')" in msg and "fairlead site directly after the spool" in msg


def test_wrapping_chains_are_refused_by_name():
    xml = CROSS_XML.replace('<site site="up1"/>\n', "")
    with pytest.raises(ValueError) as e:
        wj.load_mjcf(xml)
    msg = str(e.value)
    assert msg.startswith("XML string: tendon 1 ('flexor'), path element 2: wrapping chain:")
    assert "'sh_cyl'" in msg and "'el_cyl'" in msg and "put a site between" in msg


def test_other_wrap_geoms_are_refused_by_name():
    # MuJoCo's compiler refuses them in XML; a compiled model edited afterwards reaches ours.
    m = mujoco.MjModel.from_xml_string(PULLEY_XML)
    m.geom_type[0] = mujoco.mjtGeom.mjGEOM_BOX
    with pytest.raises(ValueError) as e:
        wj.load_mjcf(m)
    msg = str(e.value)
    assert msg.startswith("MjModel: tendon 1 ('lead'), path element 3: box wrap geom: geom 1")
    assert "use a sphere or cylinder geom" in msg


CAPSTAN_XML = """
<mujoco model="capstan">
  <compiler boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <site name="w0" pos="0.5 0 0"/><site name="w1" pos="-0.5 0.2 0"/>
    <body name="b">
      <joint name="j" type="hinge" axis="0 0 1"/>
      <geom name="cyl" type="cylinder" size="0.1 0.3"/>
      <site name="side" pos="0 0.3 0"/><site name="s1" pos="-0.4 0.1 0"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="c" stiffness="10">
      <site site="w0"/><geom geom="cyl" sidesite="side" capstan="0.3"/>
      <site site="s1" capstan="0.2"/><site site="w1"/>
    </spatial>
    <spatial name="none"><site site="w0"/><site site="s1"/></spatial>
  </tendon>
</mujoco>
"""


def test_capstan_coefficients_and_mocap_flags_are_kept_and_saved(tmp_path):
    model = wj.load_mjcf(CAPSTAN_XML)
    np.testing.assert_array_equal(model.path_capstan, [0, 0.3, 0.2, 0, 0, 0])
    back = mujoco.MjModel.from_xml_path(str(wj.save_mjcf(model, tmp_path / "c.xml")))
    np.testing.assert_array_equal(back.wrap_capstan, [0, 0.3, 0.2, 0, 0, 0])
    mocap = wj.load_mjcf(MOCAP_XML)
    back = mujoco.MjModel.from_xml_path(str(wj.save_mjcf(mocap, tmp_path / "m.xml")))
    assert tuple(bool(i >= 0) for i in back.body_mocapid) == mocap.body_mocap
    np.testing.assert_allclose(back.body_pos, mocap.body_pos, atol=1e-12)


def test_model_refuses_bad_mocap_and_capstan_by_name():
    model = wj.load_mjcf(CAPSTAN_XML)
    f = _fields(model)
    with pytest.raises(ValueError, match=r"body_mocap\[1\] \(body 'b'\): .* cannot have joints"):
        wj.Model(**{**f, "body_mocap": (False, True)})
    cap = np.zeros(6)
    cap[0] = 0.1
    with pytest.raises(ValueError, match=r"path_capstan\[0\] \(tendon 1 \('c'\), element 1\)"):
        wj.Model(**{**f, "path_capstan": cap})
    cap = np.zeros(6)
    cap[1] = -0.1
    with pytest.raises(ValueError, match=r"path_capstan\[1\] .* expected >= 0"):
        wj.Model(**{**f, "path_capstan": cap})
