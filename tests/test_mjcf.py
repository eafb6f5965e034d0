"""load_mjcf: conversion of compiled MuJoCo models, and clear refusals (issue 9)."""

import os

import mujoco
import numpy as np
import pytest

import wrapjax as wj

MYO = os.path.join(os.path.dirname(__import__("myo_sim").__file__), "models", "legacy")

BASE = """
<mujoco>
  <compiler boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <site name="w0" pos="0.5 0 0"/>
    <body name="b" {body_attr}>
      <joint name="j" type="hinge" axis="0 0 1"/>
      <geom name="cyl" type="cylinder" size="0.1 0.3"/>
      <geom name="box" type="box" size="0.1 0.1 0.1" pos="0 0 1"/>
      <site name="out" pos="0.3 0 0"/>
      <site name="in" pos="0.05 0 0"/>
      <site name="s1" pos="-0.4 0.1 0"/>
    </body>
    <body name="other"><site name="far" pos="1 1 1"/></body>
  </worldbody>
  <tendon>{tendon}</tendon>
</mujoco>
"""


def xml(tendon: str, body_attr: str = "") -> str:
    return BASE.format(tendon=tendon, body_attr=body_attr)


def test_converts_sizes_and_paths():
    src = xml(
        '<spatial name="t"><site site="w0"/><geom geom="cyl" sidesite="out"/><site site="s1"/>'
        '<pulley divisor="2.5"/><site site="w0"/><site site="far"/></spatial>'
    )
    m = mujoco.MjModel.from_xml_string(src)
    for source in (src, m):
        model = wj.load_mjcf(source)
        assert (model.nbody, model.njnt, model.nq, model.nv, model.nsite) == (
            m.nbody,
            m.njnt,
            m.nq,
            m.nv,
            m.nsite,
        )
        assert model.tendon_names == ("t",) and model.wrap_names == ("cyl",)
        assert model.wrap_type == ("cylinder",)
        np.testing.assert_allclose(model.wrap_radius, [0.1])
        np.testing.assert_allclose(model.pulley_divisor, [2.5])
        kinds = [e.kind for e in model.tendons[0]]
        assert kinds == ["site", "wrap", "site", "pulley", "site", "site"]
        assert model.tendons[0][1].sidesite == model.site_names.index("out")
        assert [w.pulley for w in model.straight_segments] == [0]
        assert len(model.wrap_segments) == 1


def test_inside_sidesite_loads_as_an_inside_wrap():
    # MuJoCo's test: the sidesite's 3D distance from the geom's centre below the radius
    src = xml(
        '<spatial name="ins"><site site="w0"/><geom geom="cyl" sidesite="in"/><site site="s1"/>'
        '</spatial><spatial><site site="w0"/><geom geom="cyl" sidesite="out"/><site site="s1"/>'
        "</spatial>"
    )
    model = wj.load_mjcf(src)
    assert model.wrap_inside == (True, False)
    assert model.tendons[0][1].sidesite == model.site_names.index("in")


def test_loads_from_a_file(tmp_path):
    p = tmp_path / "m.xml"
    p.write_text(xml('<spatial><site site="w0"/><site site="s1"/></spatial>'))
    assert wj.load_mjcf(p).ntendon == 1
    assert wj.load_mjcf(str(p)).ntendon == 1


def test_sidesites_on_other_bodies_and_mocap_bodies_load():
    """Once refused; now loaded (tests/test_loader_cases.py compares them with MuJoCo)."""
    src = xml('<spatial><site site="w0"/><geom geom="cyl" sidesite="far"/><site site="s1"/>'
              "</spatial>")  # fmt: skip
    model = wj.load_mjcf(src)
    assert model.tendons[0][1].sidesite == model.site_names.index("far")
    assert model.wrap_inside == (False,)
    src = xml('<spatial><site site="w0"/><site site="s1"/></spatial>', 'mocap="true"')
    src = src.replace('<joint name="j" type="hinge" axis="0 0 1"/>', "")  # mocap: no joints
    assert wj.load_mjcf(src).body_mocap == (False, True, False)


def test_other_geom_types_in_tendons_are_refused_by_mujoco_or_us():
    src = xml('<spatial><site site="w0"/><geom geom="box"/><site site="s1"/></spatial>')
    with pytest.raises(ValueError, match="box|geom"):
        wj.load_mjcf(src)


def test_bad_sources():
    with pytest.raises(FileNotFoundError, match="no_such.xml: no such MJCF file"):
        wj.load_mjcf("no_such.xml")
    with pytest.raises(ValueError, match="MJCF XML string: MuJoCo could not compile it"):
        wj.load_mjcf("<mujoco><worldbody><body><joint type='nope'/></body></worldbody></mujoco>")
    with pytest.raises(TypeError, match="expected a file path, an XML string or a mujoco"):
        wj.load_mjcf(3.0)


@pytest.mark.parametrize(
    "rel",
    [
        "elbow/myoelbow_1dof6muscles.xml",
        "elbow/myoelbow_2dof6muscles.xml",
        "finger/myofinger_v0.xml",
        "finger/motorfinger_v0.xml",
    ],
)
def test_myo_sim_legacy_models_load(rel):
    m = mujoco.MjModel.from_xml_path(os.path.join(MYO, rel))
    model = wj.load_mjcf(os.path.join(MYO, rel))
    assert model.ntendon == m.ntendon > 0 and model.nwrap > 0
    assert (model.nq, model.nv) == (m.nq, m.nv)


def test_load_mjcf_in_float32():
    """With float64 off (JAX's default), quaternions stored in float32 are accepted."""
    import subprocess
    import sys

    code = (
        "import os, myo_sim, wrapjax as wj\n"
        "p = os.path.join(os.path.dirname(myo_sim.__file__),"
        " 'models/legacy/elbow/myoelbow_2dof6muscles.xml')\n"
        "m = wj.load_mjcf(p)\n"
        "print(m.body_pos.dtype, m.ntendon)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["float32", "6"]


def test_model_repr_is_a_short_summary():
    """`print(model)` gives a few lines of counts, never the arrays (myo-sim's elbow: 29 bodies,
    2 hinges, 6 tendons, 4 cylinder and 2 sphere wraps); an inside wrap and pulleys are
    counted, and the summary works on a traced model."""
    import jax

    from tests.mjcf_models import SITES_XML
    from tests.test_kernel_inside import mjcf as inside_mjcf

    model = wj.load_mjcf(os.path.join(MYO, "elbow", "myoelbow_2dof6muscles.xml"))
    text = repr(model)
    assert str(model) == text and len(text.splitlines()) <= 6 and len(text) < 400
    for part in ("bodies: 29", "joints: 2 (hinge 2), nq 2, nv 2", "spatial 6, fixed 0",
                 "wraps: 6 (cylinder 4, sphere 2; inside 0)", "pulleys: 0"):  # fmt: skip
        assert part in text, (part, text)
    assert str(model.body_pos.dtype) in text.splitlines()[0]
    text = repr(wj.load_mjcf(inside_mjcf()))
    assert "joints: 7 (ball 1, slide 6), nq 10, nv 9" in text
    assert "(cylinder 1, sphere 1; inside 2)" in text
    assert "pulleys: 2" in repr(wj.load_mjcf(SITES_XML))
    seen = []
    jax.jit(lambda m: seen.append(repr(m)) or m.qpos0)(model)
    assert seen == [repr(model)]
