"""MJCF test models shared by the tendon, MJCF and save_mjcf tests (built here, not fetched)."""

import math
import os

MYO = os.path.join(os.path.dirname(__import__("myo_sim").__file__), "models", "legacy")

# Sites through bodies of every joint type, and pulleys (two divisors, three branches).
SITES_XML = """
<mujoco model="sites">
  <compiler angle="radian" boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <site name="w0" pos="0.3 -0.2 0.1"/>
    <site name="w1" pos="-0.4 0.1 0.5"/>
    <body name="a" pos="0.1 0.2 0.3" euler="0.3 -0.2 0.5">
      <joint name="h1" type="hinge" axis="0.3 0.5 0.8" pos="0.05 -0.02 0.1" ref="0.4"/>
      <site name="sa" pos="0.2 0.1 -0.1"/>
      <body name="b" pos="0.3 0 0.1" quat="0.9 0.1 0.3 -0.2">
        <joint name="s1" type="slide" axis="1 0.2 -0.4" ref="0.05" range="-0.1 0.2"/>
        <joint name="h2" type="hinge" axis="0 1 0" pos="-0.1 0.03 0.02" range="-1 1.5"/>
        <site name="sb" pos="0.1 0.2 0.3"/>
        <body name="c" pos="0 0.2 0" euler="0 0.7 0">
          <joint name="b1" type="ball" pos="0.02 0.03 -0.04"/>
          <site name="sc" pos="0.05 -0.1 0.2"/>
          <site name="sc2" pos="-0.15 0.1 0.05"/>
        </body>
      </body>
    </body>
    <body name="f" pos="1 2 3">
      <freejoint name="free"/>
      <site name="sf" pos="0.1 0.1 -0.3"/>
      <body name="g" pos="0.2 0 0" euler="0.2 0.1 0">
        <joint name="b2" type="ball" pos="0 0.1 0"/>
        <site name="sg" pos="0 0.3 0"/>
      </body>
    </body>
  </worldbody>
  <tendon>
    <spatial name="chain">
      <site site="w0"/><site site="sa"/><site site="sb"/><site site="sc"/>
      <site site="sf"/><site site="sg"/>
    </spatial>
    <spatial name="pulleys">
      <site site="w1"/><site site="sa"/>
      <pulley divisor="2"/>
      <site site="sa"/><site site="sc"/>
      <pulley divisor="3"/>
      <site site="sa"/><site site="sb"/><site site="sg"/>
    </spatial>
    <spatial name="same_body">
      <site site="sc"/><site site="sc2"/>
    </spatial>
  </tendon>
</mujoco>
"""

# Cylinders and spheres, with and without sidesites, on moving bodies of every joint type,
# a pulley after a wrap, and two wraps in one tendon.
WRAP_XML = """
<mujoco model="wraps">
  <compiler angle="radian" boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <site name="w0" pos="0.4 -0.3 0.1"/>
    <site name="w1" pos="-0.3 0.35 -0.2"/>
    <body name="a" pos="0 0 0" euler="0.2 0 0.1">
      <joint name="h1" type="hinge" axis="0 0.3 1" range="-2 2"/>
      <geom name="cyl" type="cylinder" size="0.08 0.5" pos="0.02 0 0" euler="0.3 0.1 0"/>
      <site name="cyl_side" pos="0.2 0.15 0"/>
      <site name="sa" pos="0.05 0.3 0.2"/>
      <body name="b" pos="0.3 0.1 0">
        <joint name="b1" type="ball" pos="-0.05 0 0"/>
        <geom name="sph" type="sphere" size="0.07"/>
        <site name="sph_side" pos="0 -0.2 0.05"/>
        <site name="sb" pos="0.25 0.05 -0.1"/>
      </body>
    </body>
    <body name="f" pos="-0.1 -0.5 0.3">
      <freejoint name="free"/>
      <site name="sf" pos="0.1 0.05 0"/>
      <body name="g" pos="0 0.2 0">
        <joint name="s1" type="slide" axis="0 1 0" range="-0.05 0.1"/>
        <site name="sg" pos="0.05 0 0.1"/>
      </body>
    </body>
  </worldbody>
  <tendon>
    <spatial name="cyl_side">
      <site site="w0"/><geom geom="cyl" sidesite="cyl_side"/><site site="sa"/>
    </spatial>
    <spatial name="cyl_free">
      <site site="w1"/><geom geom="cyl"/><site site="sb"/>
    </spatial>
    <spatial name="sph_side">
      <site site="w0"/><geom geom="sph" sidesite="sph_side"/><site site="sf"/>
    </spatial>
    <spatial name="two_wraps_pulley">
      <site site="w1"/><geom geom="cyl"/><site site="sa"/>
      <geom geom="sph"/><site site="sg"/>
      <pulley divisor="2"/>
      <site site="sa"/><geom geom="cyl" sidesite="cyl_side"/><site site="w0"/>
    </spatial>
  </tendon>
</mujoco>
"""

# The spool (tests/test_tendon_analysis.py, test_tendon_plots.py): a cable from a fixed site
# at radius R round a fixed post (radius r, axis z) to a site at
# radius R on an arm turning about the post's axis, dz above. Carried from -2.5 rad, the
# cable touches the post at -2 asin(r / R), wraps on side +1 and passes a full turn at
# pi + 2 acos(r / R); MuJoCo's memoryless path takes the shorter side instead.
R_SITE, R_POST, DZ = 0.3, 0.05, 0.02
SPOOL_XML = f"""
<mujoco model="spool">
  <compiler angle="radian"/>
  <worldbody>
    <geom name="post" type="cylinder" size="{R_POST} 0.2"/>
    <site name="s0" pos="-{R_SITE} 0 0"/>
    <body name="arm">
      <joint name="hinge" type="hinge" axis="0 0 1"/>
      <site name="s1" pos="{R_SITE} 0 {DZ}"/>
      <geom type="sphere" size="0.01" pos="0.3 0 0"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="cable"><site site="s0"/><geom geom="post"/><site site="s1"/></spatial>
  </tendon>
</mujoco>
"""
LO, HI, N = -2.5, 9.0, 161
THETA_IN = -2.0 * math.asin(R_POST / R_SITE)
THETA_TURN = math.pi + 2.0 * math.acos(R_POST / R_SITE)


def model_kwargs(model, *extra: str) -> dict:
    """`wj.Model(**model_kwargs(model, ...))` rebuilds `model` from its bodies, joints, sites,
    wrap surfaces, pulleys, tendons and names, plus the `extra` fields (e.g. "fixed_coef",
    "spool_angle"); the fields left out take the constructor's defaults. For refusal tests
    that change one field."""
    names = ["body_parent", "body_pos", "body_quat", "jnt_type", "jnt_body", "jnt_axis"]
    names += ["jnt_pos", "jnt_range", "jnt_limited", "qpos0", "site_body", "site_pos"]
    names += ["site_quat", "wrap_type", "wrap_body", "wrap_pos", "wrap_quat", "wrap_radius"]
    names += ["pulley_divisor", "tendons", *extra, "body_names", "jnt_names"]
    names += ["site_names", "wrap_names", "tendon_names"]
    return {n: getattr(model, n) for n in names}
