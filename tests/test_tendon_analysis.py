"""`wrapjax.sweep_trajectory`, `analyse_tendons`, `tendon_state_changes`, `load_qpos_csv`.

References, independent of the library: the length of a cable over a cylinder written here from
the unrolled geometry (tangent, arc, tangent, and the rise), MuJoCo's C `mj_tendon` for the
memoryless path, and the entry / full-turn angles in closed form.
"""

import json
import math
import os

import mujoco
import numpy as np
import pytest

import wrapjax as wj
from tests.mjcf_models import DZ, HI, LO, R_POST, R_SITE, SPOOL_XML, THETA_IN, THETA_TURN, N
from wrapjax._src.tendon.analysis import summary

# Joints of each kind for the sweeps (no tendon analysis needed).
JOINTS_XML = """
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <site name="w" pos="0 0 1"/>
    <body name="a"><joint name="lim" type="hinge" range="-0.5 1.2" ref="0"/>
      <geom size="0.1"/><site name="sa" pos="0.2 0 0"/>
      <body name="b" pos="0.3 0 0"><joint name="free_h" type="hinge" axis="0 1 0"/>
        <geom size="0.1"/>
        <body name="c"><joint name="sl" type="slide" axis="1 0 0"/><geom size="0.1"/>
          <site name="sc" pos="0 0.1 0"/>
          <body name="d"><joint name="ball" type="ball"/><geom size="0.1"/></body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon><spatial name="t"><site site="w"/><site site="sa"/><site site="sc"/></spatial></tendon>
</mujoco>
"""


@pytest.fixture(scope="module")
def spool():
    model = wj.load_mjcf(SPOOL_XML)
    traj = wj.sweep_trajectory(model, N, ranges={"hinge": (LO, HI)})
    return model, traj, wj.analyse_tendons(model, traj)


def carried_reference(theta):
    """(length, moment arm -dL/dtheta) of the carried path, from the unrolled geometry: side +1
    from THETA_IN on, wrap angle theta - THETA_IN (written here, not from the library)."""
    s0 = np.array([-R_SITE, 0.0, 0.0])
    s1 = np.stack([R_SITE * np.cos(theta), R_SITE * np.sin(theta), np.full_like(theta, DZ)], -1)
    straight = np.linalg.norm(s1 - s0, axis=-1)
    # d|s1 - s0| / dtheta = (s1 - s0) . ds1/dtheta / |s1 - s0|
    ds1 = np.stack([-R_SITE * np.sin(theta), R_SITE * np.cos(theta), 0 * theta], -1)
    d_straight = np.sum((s1 - s0) * ds1, -1) / straight
    w = theta - THETA_IN
    horiz = 2.0 * math.sqrt(R_SITE**2 - R_POST**2) + R_POST * w
    wrapped = np.hypot(horiz, DZ)
    d_wrapped = R_POST * horiz / wrapped
    on = w > 0
    return np.where(on, wrapped, straight), -np.where(on, d_wrapped, d_straight), on


def mujoco_reference(xml, Q):
    """MuJoCo's ten_length (T, ntendon) and -ten_J (T, ntendon, nv) at each qpos."""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    L, M = np.zeros((len(Q), m.ntendon)), np.zeros((len(Q), m.ntendon, m.nv))
    for k, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        L[k] = d.ten_length
        M[k] = -np.asarray(d.ten_J).reshape(m.ntendon, m.nv)
    return L, M


@pytest.mark.slow
def test_carried_path_matches_the_unrolled_geometry_past_a_full_turn(spool):
    model, traj, res = spool
    theta = np.linspace(LO, HI, N)
    np.testing.assert_array_equal(traj.Q[0, :, 0], theta)
    assert res.length.shape == (1, N, 1) and res.moment_arm.shape == (1, N, 1, 1)
    L, M, on = carried_reference(theta)
    np.testing.assert_allclose(res.length[0, :, 0], L, rtol=1e-12, atol=0)
    np.testing.assert_allclose(res.moment_arm[0, :, 0, 0], M, rtol=0, atol=1e-12)
    assert res.valid.all()
    np.testing.assert_array_equal(res.side[0, :, 0], np.where(on, 1, 0))
    w = theta - THETA_IN
    np.testing.assert_array_equal(res.turns[0, :, 0], np.where(on, np.floor(w / (2 * np.pi)), 0))
    np.testing.assert_allclose(res.angle[0, on, 0], w[on], rtol=0, atol=1e-12)
    assert res.angle[0, -1, 0] > 2 * np.pi  # really past a full turn


def test_memoryless_columns_are_mujocos_and_differs_where_lengths_differ(spool):
    model, traj, res = spool
    L_mj, M_mj = mujoco_reference(SPOOL_XML, traj.Q[0])
    np.testing.assert_allclose(res.mujoco_length[0], L_mj, rtol=1e-12, atol=0)
    np.testing.assert_allclose(res.mujoco_moment_arm[0], M_mj, rtol=0, atol=1e-12)
    by_length = np.abs(res.length[0] - L_mj) > 1e-9
    np.testing.assert_array_equal(res.differs[0], by_length)
    assert 20 < by_length.sum() < N - 20  # MuJoCo snaps inside the sweep
    same = (res.side == res.mujoco_side) & (res.turns == res.mujoco_turns)
    np.testing.assert_array_equal(res.differs[..., 0], ~same[..., 0])


def test_state_changes_at_the_closed_form_angles_and_summary(spool):
    model, traj, res = spool
    theta = traj.x[0]
    (changes,) = wj.tendon_state_changes(model, res)
    first_after = lambda a: int(np.argmax(theta > a))  # noqa: E731
    assert [(c.sample, c.side_from, c.turns_from, c.side_to, c.turns_to) for c in changes] == [
        (first_after(THETA_IN), 0, 0, 1, 0),
        (first_after(THETA_TURN), 1, 0, 1, 1),
    ]
    assert {(c.piece, c.segment, c.wrap, c.surface) for c in changes} == {(0, 0, 1, "post")}
    summ = summary(model, traj, res)
    json.dumps(summ)  # JSON-ready
    (t,) = summ["tendons"]
    assert (t["tendon"], t["name"], t["valid_samples"]) == (1, "cable", N)
    assert t["mujoco_differs_samples"] == int(res.differs.sum())
    assert [(c["sample"], c["to"]["turns"], c["sweep_joint"]) for c in t["state_changes"]] == [
        (changes[0].sample, 0, "hinge"),
        (changes[1].sample, 1, "hinge"),
    ]


@pytest.mark.slow
def test_pieces_are_independent_rollouts_and_arrays_are_accepted(spool):
    model, traj, res = spool
    Q2 = np.stack([traj.Q[0], traj.Q[0][::-1]])  # (2, N, 1): forwards and backwards
    both = wj.analyse_tendons(model, Q2)
    back = wj.analyse_tendons(model, traj.Q[0][::-1])  # (T, nq): one piece
    for name in wj.TendonAnalysis._fields:
        np.testing.assert_array_equal(getattr(both, name)[0], getattr(res, name)[0], err_msg=name)
        np.testing.assert_array_equal(getattr(both, name)[1], getattr(back, name)[0], err_msg=name)
    # Backwards from 9 rad the memoryless start is not the carried forward state.
    assert not np.array_equal(both.side[1][::-1], res.side[0])


def test_sweep_trajectory_ranges_and_selection():
    model = wj.load_mjcf(JOINTS_XML)
    traj = wj.sweep_trajectory(model, 5)
    assert traj.Q.shape == (3, 5, model.nq) and traj.x.shape == (3, 5)
    assert [model.jnt_names[j] for j in traj.sweep_joint] == ["lim", "free_h", "sl"]
    assert traj.xlabel == ["lim (deg)", "free_h (deg)", "sl (length unit)"]
    np.testing.assert_allclose(traj.x[0], np.linspace(-0.5, 1.2, 5), rtol=0, atol=1e-15)
    np.testing.assert_allclose(traj.x[1], np.linspace(-np.pi, np.pi, 5), rtol=0, atol=1e-15)
    np.testing.assert_allclose(traj.x[2], np.linspace(-0.1, 0.1, 5), rtol=0, atol=1e-15)
    q0 = np.asarray(model.qpos0)
    for b, j in enumerate(traj.sweep_joint):
        adr = model.jnt_qposadr[j]
        others = np.delete(traj.Q[b], adr, axis=1)
        np.testing.assert_array_equal(others, np.broadcast_to(np.delete(q0, adr), others.shape))
        np.testing.assert_array_equal(traj.Q[b, :, adr], traj.x[b])
    one = wj.sweep_trajectory(model, 3, "sl, lim", ranges={"lim": (2.0, 3.0)})
    assert [model.jnt_names[j] for j in one.sweep_joint] == ["sl", "lim"]
    np.testing.assert_array_equal(one.x[1], [2.0, 2.5, 3.0])  # outside jnt_range: not clipped
    assert wj.sweep_trajectory(model, 3, ["free_h"]).sweep_joint.tolist() == [1]
    for kwargs, msg in [
        ({"samples": 1}, "samples: expected an integer >= 2, got 1"),
        ({"samples": 2.5}, "samples: expected an integer >= 2"),
        ({"joints": "knee"}, "joints: 'knee' is not a hinge or slide joint"),
        ({"joints": "ball"}, "joints: 'ball' is not a hinge or slide joint"),
        ({"ranges": {"knee": (0, 1)}}, "ranges: 'knee' is not one of the swept joints"),
        ({"ranges": {"lim": (1, 1)}}, "ranges['lim']: expected finite lo != hi"),
        ({"ranges": {"lim": (0, np.inf)}}, "ranges['lim']: expected finite lo != hi"),
    ]:
        with pytest.raises(ValueError, match=msg.replace("[", r"\[").replace("(", r"\(")):
            wj.sweep_trajectory(model, **{"samples": 3, **kwargs})


def test_bad_input_to_analyse_is_refused_before_tracing(spool):
    model, traj, _ = spool
    with pytest.raises(TypeError, match="model: expected a wrapjax.Model"):
        wj.analyse_tendons("spool.xml", traj)
    with pytest.raises(ValueError, match=r"traj: expected a JointTrajectory or qpos of shape"):
        wj.analyse_tendons(model, np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"traj.Q: expected shape \(B, T, 1\)"):
        wj.analyse_tendons(model, traj._replace(Q=traj.Q[0]))
    with pytest.raises(ValueError, match="traj.Q: non-finite qpos"):
        wj.analyse_tendons(model, np.array([[0.0], [np.nan]]))
    with pytest.raises(ValueError, match="max_step_rad: expected a number > 0, got 0"):
        wj.analyse_tendons(model, traj, max_step_rad=0)
    bare = wj.load_mjcf(
        "<mujoco><worldbody><body><joint name='j'/><geom size='.1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(ValueError, match="model: the model has no tendon"):
        wj.analyse_tendons(bare, np.zeros((3, 1)))


def test_load_qpos_csv_public_with_range_warning(tmp_path):
    model = wj.load_mjcf(JOINTS_XML)
    p = tmp_path / "q.csv"
    p.write_text("time,lim_deg,sl\n0,10,0.01\n0.5,90,0.02\n1.0,-45,0.03\n")
    with pytest.warns(
        wj.QposRangeWarning, match=r"q\.csv: joint 'lim' outside its range .* line 3"
    ):
        traj = wj.load_qpos_csv(p, model)
    assert isinstance(traj, wj.JointTrajectory) and traj.Q.shape == (1, 3, model.nq)
    np.testing.assert_allclose(traj.Q[0, :, 0], np.deg2rad([10, 90, -45]), rtol=1e-15)
    np.testing.assert_array_equal(traj.Q[0, :, 2], [0.01, 0.02, 0.03])
    np.testing.assert_array_equal(traj.time, [0, 0.5, 1.0])
    assert traj.sweep_joint.tolist() == [-1] and traj.xlabel == ["time"] and traj.path == str(p)
    np.testing.assert_array_equal(traj.Q[0, :, 3:7], np.tile([1.0, 0, 0, 0], (3, 1)))  # qpos0
    with pytest.raises(TypeError, match="model: expected a wrapjax.Model"):
        wj.load_qpos_csv(p, None)


# --------------------------------------------------------------------------- myo-sim survey
# Every MJCF XML in myo-sim 0.2.3 through `load_mjcf` (issue 9 (f)): the 13 stand-alone models
# load (elbow x5, finger x3, myolegs_osl, 4 scenes without tendons); the other 38 files are
# <mujocoinclude> fragments that MuJoCo does not compile alone. Assembled from those fragments,
# myolegs (80 tendons), myolegs26 (26), myotorso (210) and arm + torso (277 tendons, with 14
# sidesites inside their wrap geoms: MuJoCo's inside wrapping, in 14 tendons) load.
MYO_MODELS = os.path.join(os.path.dirname(__import__("myo_sim").__file__), "models")


def test_myo_sim_survey_refusal_reasons(tmp_path):
    fragment = os.path.join(MYO_MODELS, "arm", "assets", "myoarm_r_tendon.xml")
    with pytest.raises(ValueError) as e:
        wj.load_mjcf(fragment)
    assert str(e.value).startswith(f"{fragment}: MuJoCo could not compile it: an include fragment")
    assert "load the MJCF file that includes it" in str(e.value)
    osl = wj.load_mjcf(os.path.join(MYO_MODELS, "legacy", "osl", "myolegs_osl.xml"))
    assert osl.ntendon == 54 and osl.nwrap > 0
    # The right arm on the torso, assembled from the fragments (the arm's root at the world:
    # enough for loading, not for its kinematics).
    inc = lambda *p: f'<include file="{os.path.join(MYO_MODELS, *p)}"/>'  # noqa: E731
    (tmp_path / "arm.xml").write_text(
        '<mujoco model="myoarm_torso">'
        + inc("head", "assets", "myohead_simple_assets.xml")
        + inc("torso", "assets", "myotorso_assets.xml")
        + inc("arm", "assets", "myoarm_r_assets.xml")
        + f'<compiler meshdir="{MYO_MODELS}" texturedir="{MYO_MODELS}"/><worldbody>'
        + inc("torso", "assets", "myotorso_chain.xml")
        + inc("arm", "assets", "myoarm_r_chain.xml")
        + "</worldbody>"
        + inc("torso", "assets", "myotorso_tendon.xml")
        + inc("arm", "assets", "myoarm_r_tendon.xml")
        + "</mujoco>"
    )
    arm = wj.load_mjcf(tmp_path / "arm.xml")
    assert arm.ntendon == 277
    inside = [k for k, f in enumerate(arm.wrap_inside) if f]
    assert len(inside) == 14 and len({arm.wrap_segments[k].tendon for k in inside}) == 14
    w = arm.wrap_segments[inside[0]]
    assert arm.tendon_names[w.tendon] == "DELT2_tendon" and w.tendon == 215
    assert arm.site_names[w.sidesite] == "Deltoid2_ellipsoid_DELT2_2_sidesite_r"
    assert arm.wrap_names[w.surface] == "Deltoid2_ellipsoid_DELT2"
    # The sidesite's distance from the geom's centre, from MuJoCo's own world poses.
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "arm.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "Deltoid2_ellipsoid_DELT2_2_sidesite_r")
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "Deltoid2_ellipsoid_DELT2")
    assert (s, g) == (693, 48)
    dist = np.linalg.norm(d.site_xpos[s] - d.geom_xpos[g])
    assert round(float(dist), 5) == 0.02849 and dist < m.geom_size[g, 0]
