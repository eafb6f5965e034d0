"""Robot files and the robot's metadata: units and name, TOML types, cable numbering, loader.

Issue 8, items 5 (units and name kept), 6 (TOML value types), 8 (one 1-based numbering of
cables, wrap-state errors naming the file and the key) and 11 (one-call loader).
"""

import math
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wrapjax as wj

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "paper_robot.toml"

# A rig modelled in metres, with its link along world +z at R = I.
RIG_M = """
[robot]
name = "bench rig"
units = "m"
a = 0.02

[[cable]]
P = [0.5, 0.0, 0.0]
rA = 0.0
h = 0.30
lam = -1
n = 0

[[cable]]
P = [0.0, 0.5, 0.0]
rA_deg = 60.0
h = 0.32

[[cable]]
P = [-0.5, 0.0, 0.0]
rA_deg = 180.0
h = 0.34
lam = 1
n = 0

[[cable]]
P = [0.0, -0.5, 0.0]
rA_deg = 240.0
h = 0.36
"""


def _write(tmp_path, text, name="rig.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


def _robot(**kw):
    P = [[39.0, 0, 0], [0, 39.0, 0], [-39.0, 0, 0], [0, -39.0, 0]]
    return wj.Robot(a=1.0, P=P, rA=[0.0, 1.0, 2.0, 3.0], h=[10.0, 11.0, 12.0, 13.0], **kw)


# --- item 5: name and units are static metadata, kept everywhere ------------------------------


def test_metadata_defaults_to_none():
    r = _robot()
    assert r.name is None and r.units is None


def test_metadata_is_aux_data_not_leaves():
    r = _robot(name="rig", units="m")
    leaves, treedef = jax.tree_util.tree_flatten(r)
    assert len(leaves) == 4  # a, P, rA, h (L is None): no string leaves
    assert all(isinstance(x, jax.Array) for x in leaves)
    back = jax.tree_util.tree_unflatten(treedef, leaves)
    assert (back.name, back.units) == ("rig", "m")
    # Different metadata is a different tree structure (static, like a jit static argument).
    assert treedef != jax.tree_util.tree_structure(_robot(units="cm"))


def test_metadata_survives_jit_grad_tree_map_replace_astype():
    r = _robot(name="rig", units="m")
    same = jax.jit(lambda x: x)(r)
    assert (same.name, same.units) == ("rig", "m")
    g = jax.grad(lambda x: jnp.sum(x.P**2) + x.a)(r)
    assert (g.name, g.units) == ("rig", "m")
    np.testing.assert_allclose(g.P, 2 * np.asarray(r.P))  # d/dP sum P^2 = 2 P
    neg = jax.tree_util.tree_map(lambda x: -x, r)
    assert (neg.name, neg.units) == ("rig", "m")
    assert (r.replace(h=[1.0, 2.0, 3.0, 4.0]).units, r.astype(jnp.float32).units) == ("m", "m")
    assert r.replace(units="cm").units == "cm" and r.replace(units="cm").name == "rig"

    @jax.jit
    def unit_dependent(x):
        # Static metadata can steer Python control flow inside jit.
        return x.a * (100.0 if x.units == "m" else 1.0)

    assert float(unit_dependent(r)) == pytest.approx(100.0)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(units=3), r"Robot\.units: expected a string or None, got 3"),
        (dict(name=["x"]), r"Robot\.name: expected a string or None"),
        (dict(units=""), r"Robot\.units: expected a non-empty string"),
    ],
)
def test_metadata_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        _robot(**kw)


def test_paper_robot_is_in_cm():
    r = wj.paper_robot()
    assert r.units == "cm" and r.name is not None


def test_load_robot_reads_name_and_units(tmp_path):
    r = wj.load_robot(_write(tmp_path, RIG_M))
    assert (r.name, r.units) == ("bench rig", "m")
    ex = wj.load_robot(EXAMPLE)
    assert ex.units == "cm" and ex.name.startswith("paper")


def test_save_robot_keeps_name_and_units(tmp_path):
    r = wj.load_robot(_write(tmp_path, RIG_M))
    out = tmp_path / "saved.toml"
    wj.save_robot(r, out)  # no name / units given: the robot's own are written
    back = wj.load_robot(out)
    assert (back.name, back.units) == ("bench rig", "m")
    for f in ("a", "P", "rA", "h"):
        np.testing.assert_array_equal(getattr(back, f), getattr(r, f))
    # Explicit arguments override the robot's.
    wj.save_robot(r, out, name="other", units="mm")
    back = wj.load_robot(out)
    assert (back.name, back.units) == ("other", "mm")
    # A robot without metadata writes none.
    wj.save_robot(_robot(), out)
    text = out.read_text()
    assert "units" not in text and "name" not in text


# --- item 6: TOML value types ------------------------------------------------------------------


@pytest.mark.parametrize(
    "old, new, match",
    [
        ("rA_deg = 60.0", 'rA_deg = "105"', r"cable 2: key 'rA_deg': expected a number.*string"),
        (
            "P = [0.0, 0.5, 0.0]",
            "P = [0.0, 0.5, true]",
            r"cable 2: key 'P': expected 3 numbers.*element 3 is a boolean",
        ),
        ("P = [0.0, 0.5, 0.0]", "P = [0.0, 0.5]", r"cable 2: key 'P': expected 3 numbers"),
        ("P = [0.0, 0.5, 0.0]", 'P = "0 0.5 0"', r"cable 2: key 'P': expected 3 numbers"),
        ("h = 0.32", "h = true", r"cable 2: key 'h': expected a number.*boolean"),
        ("h = 0.32", "h = nan", r"cable 2: key 'h': expected a finite number, got nan"),
        ("rA_deg = 60.0", "rA_deg = inf", r"cable 2: key 'rA_deg': expected a finite number"),
        ("n = 0\n", "wrap_angle = true\n", r"cable 1: key 'wrap_angle'.*boolean"),
        ("lam = -1", "lam = true", r"cable 1: key 'lam': expected an integer -1, 0 or 1.*bool"),
        ("lam = -1", "lam = -1.0", r"cable 1: key 'lam': expected an integer -1, 0 or 1"),
        ("lam = -1", "lam = 2", r"cable 1: key 'lam': expected an integer -1, 0 or 1, got 2"),
        (
            "n = 0\n\n[[cable]]\nP = [0.0, 0.5",
            "n = 1.5\n\n[[cable]]\nP = [0.0, 0.5",
            r"cable 1: key 'n': expected an integer >= 0",
        ),
        (
            "n = 0\n\n[[cable]]\nP = [0.0, 0.5",
            "n = -1\n\n[[cable]]\nP = [0.0, 0.5",
            r"cable 1: key 'n': expected an integer >= 0",
        ),
        ("a = 0.02", 'a = "0.02"', r"\[robot\]: key 'a': expected a number.*string"),
        ("a = 0.02", "a = false", r"\[robot\]: key 'a': expected a number.*boolean"),
        ("a = 0.02", "a = 0.02\nL = true", r"\[robot\]: key 'L': expected a number.*boolean"),
        ('units = "m"', "units = 1", r"\[robot\]: key 'units': expected a string, got 1"),
        ('name = "bench rig"', "name = true", r"\[robot\]: key 'name': expected a string"),
    ],
)
def test_toml_types_refused(tmp_path, old, new, match):
    assert old in RIG_M
    f = _write(tmp_path, RIG_M.replace(old, new, 1))
    with pytest.raises(ValueError, match=match) as info:
        wj.load_robot(f)
    assert str(f) in str(info.value)  # the file is named


def test_toml_warns_on_degrees_in_the_radian_key(tmp_path):
    f = _write(tmp_path, RIG_M.replace("rA_deg = 60.0", "rA = 45"))
    with pytest.warns(UserWarning, match=r"rig\.toml: cable 2: rA = 45 rad .*2 pi.*rA_deg"):
        r = wj.load_robot(f)
    assert float(r.rA[1]) == 45.0  # still accepted: a warning, not an error
    f = _write(tmp_path, RIG_M.replace("rA_deg = 60.0", "rA = -6.5"))
    with pytest.warns(UserWarning, match=r"cable 2: rA = -6.5 rad"):
        wj.load_robot(f)


def test_toml_no_warning_within_two_pi(tmp_path):
    f = _write(tmp_path, RIG_M.replace("rA_deg = 60.0", f"rA = {2 * math.pi}"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        wj.load_robot(f)
        wj.load_robot(EXAMPLE)


def test_toml_integers_are_numbers(tmp_path):
    """`a = 1` and `P = [39, 0, 0]` (TOML integers) are lengths like floats."""
    text = RIG_M.replace("a = 0.02", "a = 1").replace("[0.5, 0.0, 0.0]", "[39, 0, 0]")
    text = text.replace("[0.0, 0.5, 0.0]", "[0, 39, 0]").replace("[-0.5, 0.0, 0.0]", "[-39, 0, 0]")
    r = wj.load_robot(_write(tmp_path, text.replace("[0.0, -0.5, 0.0]", "[0, -39, 0]")))
    assert float(r.a) == 1.0
    np.testing.assert_array_equal(r.P[0], [39.0, 0.0, 0.0])


# --- item 8: cables numbered from 1 everywhere, wrap-state errors name file and key ---------------


@pytest.mark.parametrize(
    "old, new, match",
    [
        ("h = 0.32", "hh = 0.32", r"cable 2: unknown key\(s\) \['hh'\]"),
        ("h = 0.32\n", "", r"cable 2: missing key 'h'"),
        ("rA_deg = 60.0", "rA_deg = 60.0\nrA = 1.0", r"cable 2: give exactly one of 'rA'"),
        (
            "n = 0\n\n[[cable]]\nP = [0.0, 0.5",
            "n = 0\nwrap_angle = 1.0\n\n[[cable]]\nP = [0.0, 0.5",
            r"cable 1: give 'n' or 'wrap_angle', not both",
        ),
        ("[0.0, -0.5, 0.0]", "[0.0, -0.01, 0.0]", r"Robot\.P \(cable 4\): base point is inside"),
        ("h = 0.36", "h = nan", r"cable 4: key 'h'"),
    ],
)
def test_file_messages_number_cables_from_one(tmp_path, old, new, match):
    assert old in RIG_M
    f = _write(tmp_path, RIG_M.replace(old, new, 1))
    with pytest.raises(ValueError, match=match) as info:
        wj.load_robot(f)
    assert "cable[" not in str(info.value)


def test_robot_messages_number_cables_from_one():
    P = [[39.0, 0, 0], [0, 39.0, 0], [-39.0, 0, 0], [0, 0.5, 0]]
    with pytest.raises(ValueError, match=r"Robot\.P \(cable 4\): base point is inside"):
        wj.Robot(a=1.0, P=P, rA=np.zeros(4), h=np.ones(4))
    with pytest.raises(ValueError, match=r"Robot\.h: non-finite value \(cable 2\)"):
        wj.Robot(a=1.0, P=np.eye(3) * 5, rA=np.zeros(3), h=[1.0, np.nan, 1.0])
    with pytest.raises(ValueError, match=r"Robot\.h \(cable 1\): attachment height 10"):
        wj.Robot(a=1.0, P=np.eye(3) * 5, rA=np.zeros(3), h=[10.0, 1.0, 1.0], L=5.0)


def test_initial_state_messages_number_cables_from_one():
    P = [[39.0, 0.0, 0.0], [0.0, 39.0, 0.0], [-39.0, 0.0, 0.0]]
    robot = wj.Robot(a=1.0, P=P, rA=np.zeros(3), h=np.full(3, 10.0))
    # Cable 2 (P on +y, A on +x): phi = pi/2 > beta, a straight cable would cut the link.
    with pytest.raises(ValueError, match=r"cable 2: lam = 0 is impossible at R0.*use lam = 1"):
        wj.initial_state(robot, np.eye(3), [0, 0, 0])
    with pytest.raises(ValueError, match=r"cable 1: n must be 0 for a free cable"):
        wj.initial_state(robot, np.eye(3), [0, 1, 1], n=[1, 0, 0])
    with pytest.raises(ValueError, match=r"cable 2: wrap_angle = 0.1 rad does not fit"):
        wj.initial_state(robot, np.eye(3), [0, 1, 1], wrap_angle=[0, 0.1, 1.0])
    with pytest.raises(ValueError, match=r"cable 1: wrap_angle must be 0 for a free cable"):
        wj.initial_state(robot, np.eye(3), [0, 1, 1], wrap_angle=[1.0, 0.1, 1.0])


def test_wrap_state_errors_name_file_and_key(tmp_path):
    # Cable 1 with A on +x and P moved to +y cannot be free at R = I: phi = 90 deg is more than
    # beta = acos(0.02 / 0.5) = 87.7 deg, so a straight cable would cut the link.
    text = RIG_M.replace("P = [0.5, 0.0, 0.0]", "P = [0.0, 0.5, 0.0]", 1)
    text = text.replace("lam = -1\nn = 0", "lam = 0\nn = 0", 1)
    f = _write(tmp_path, text)
    with pytest.raises(ValueError) as info:
        wj.load(f)
    msg = str(info.value)
    assert str(f) in msg and "cable 1" in msg and "'lam'" in msg and "lam = 1" in msg
    # A wrap angle that does not fit the geometry: the key to change is 'wrap_angle'.
    text = RIG_M.replace("lam = -1\nn = 0", "lam = -1\nwrap_angle = 0.1", 1)
    text = text.replace("lam = 1\nn = 0", "lam = 1\nwrap_angle = 4.0", 1)
    f = _write(tmp_path, text)
    with pytest.raises(ValueError) as info:
        wj.load(f)
    msg = str(info.value)
    assert str(f) in msg and "cable 1" in msg and "'wrap_angle'" in msg
    # Mixed n / wrap_angle: the file and cable are named.
    text = RIG_M.replace("lam = 1\nn = 0", "lam = 1\nwrap_angle = 4.0", 1)
    f = _write(tmp_path, text)
    with pytest.raises(ValueError, match=r"rig\.toml: cable 1: wrapped cable needs 'wrap_angle'"):
        wj.load_initial(f)


# --- item 11: one-call loader ---------------------------------------------------------------


def test_load_returns_robot_and_state():
    loaded = wj.load(EXAMPLE)
    assert isinstance(loaded, wj.LoadedRobot) and isinstance(loaded, tuple)
    assert loaded._fields[:2] == ("robot", "state")
    robot, state = loaded.robot, loaded.state
    assert robot.units == "cm" and robot.m == 4
    np.testing.assert_array_equal(loaded.R0, np.eye(3))
    assert state.lam.tolist() == [-1, 0, 1, 0] and state.n.tolist() == [0, 0, 0, 0]
    # Table 4: cables 1 and 3 wrap 2 pi - acos(a / rho) = 4.7380 rad (a = 1, rho = 39).
    w13 = 2 * math.pi - math.acos(1 / 39)
    np.testing.assert_allclose(np.asarray(state.w), [w13, 0.0, w13, 0.0], atol=1e-12)
    assert bool(np.all(state.ok))


def test_load_at_another_pose(tmp_path):
    f = _write(tmp_path, RIG_M)
    t = np.deg2rad(20.0)
    R0 = np.array([[math.cos(t), -math.sin(t), 0], [math.sin(t), math.cos(t), 0], [0, 0, 1]])
    loaded = wj.load(f, R0=R0)
    np.testing.assert_array_equal(loaded.R0, R0)
    # Cable 1: A = R0 (a, 0, h) at angle 20 deg, P on +x, lam = -1 (about -z), n = 0.
    # In the cable's frame P is at phi = -20 deg; the wrap from A clockwise to the tangent point
    # is (lam phi - beta) mod 2 pi with beta = acos(a / rho), written here from the geometry.
    beta = math.acos(0.02 / 0.5)
    expect = (-1 * (-t) - beta) % (2 * math.pi)
    assert float(loaded.state.w[0]) == pytest.approx(expect, abs=1e-12)
    with pytest.raises(ValueError, match=r"R0"):
        wj.load(f, R0=np.eye(3) * 2)


@pytest.mark.slow
def test_link_points_along_world_z_at_identity():
    """At R = I the link axis is world +z: a free cable leaves at A = (a cos rA, a sin rA, h)."""
    loaded = wj.load(EXAMPLE)
    _, out = wj.rollout(loaded.robot, np.eye(3)[None], loaded.state)
    np.testing.assert_allclose(
        out.leave_point[0, 1], [math.cos(math.pi / 3), math.sin(math.pi / 3), 16.2], atol=1e-12
    )


@pytest.mark.slow
def test_readme_batched_rollouts():
    """The README's batching snippet: a stacked WrapState, one trajectory per batch entry."""
    # --- README snippet (kept verbatim in the report) ---
    robot, state0 = wj.load(EXAMPLE)[:2]  # state0 at R = I (link along world +z)
    theta = np.deg2rad(np.linspace(0.0, 90.0, 91))
    tilts = np.deg2rad([0.0, 10.0, 20.0])
    R = np.stack([np.asarray(wj.rot_y(t) @ wj.rot_z(theta)) for t in tilts])  # (B, T, 3, 3)
    states = [wj.initial_state(robot, Rb[0], state0.lam, state0.n) for Rb in R]
    batch0 = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *states)  # WrapState of (B, m)
    state_T, out = jax.jit(jax.vmap(wj.rollout, in_axes=(None, 0, 0)))(robot, R, batch0)
    # out.length: (B, T, m)
    # --- end of snippet ---
    assert isinstance(batch0, wj.WrapState) and batch0.lam.shape == (3, 4)
    assert out.length.shape == (3, 91, 4)
    single = jax.jit(wj.rollout)
    for b in range(3):
        _, ob = single(robot, R[b], states[b])
        np.testing.assert_allclose(out.length[b], ob.length, rtol=1e-13)
        np.testing.assert_array_equal(out.lam[b], ob.lam)


def test_replace_unchecked_keeps_metadata_and_structure():
    r = _robot(name="rig", units="m")
    q = jax.jit(lambda x: x.replace_unchecked(h=x.h * 2))(r)
    assert (q.name, q.units) == ("rig", "m")
    np.testing.assert_array_equal(q.h, 2 * np.asarray(r.h))
    assert jax.tree_util.tree_structure(q) == jax.tree_util.tree_structure(r)
    with pytest.raises(ValueError, match="unknown field"):
        r.replace_unchecked(units="cm")


def test_example_file_is_the_paper_robot():
    loaded = wj.load(EXAMPLE)
    paper = wj.paper_robot()
    for f in ("a", "P", "rA", "h"):
        np.testing.assert_array_equal(getattr(loaded.robot, f), getattr(paper, f))
    s = wj.paper_initial_state(paper)
    for f in ("lam", "n", "w"):
        np.testing.assert_array_equal(getattr(loaded.state, f), getattr(s, f))


# --- issue 11 item 2: the cable diameter (static metadata, in [robot]) -------------------------


def test_cable_diameter_is_static_metadata_kept_everywhere():
    r = _robot(name="rig", units="m", cable_diameter=0.004)
    assert r.cable_diameter == 0.004 and isinstance(r.cable_diameter, float)
    assert _robot().cable_diameter is None
    leaves, treedef = jax.tree_util.tree_flatten(r)
    assert len(leaves) == 4  # not a leaf
    back = jax.tree_util.tree_unflatten(treedef, leaves)
    assert back.cable_diameter == 0.004
    assert treedef != jax.tree_util.tree_structure(_robot(name="rig", units="m"))
    assert jax.jit(lambda x: x)(r).cable_diameter == 0.004
    g = jax.grad(lambda x: jnp.sum(x.P**2))(r)
    assert g.cable_diameter == 0.004
    assert jax.tree_util.tree_map(lambda x: -x, r).cable_diameter == 0.004
    assert r.astype(jnp.float32).cable_diameter == 0.004
    assert r.replace(h=[1.0, 2.0, 3.0, 4.0]).cable_diameter == 0.004
    assert r.replace(cable_diameter=0.01).cable_diameter == 0.01
    assert r.replace(cable_diameter=None).cable_diameter is None
    assert jax.jit(lambda x: x.replace_unchecked(h=x.h * 2))(r).cable_diameter == 0.004
    assert "cable_diameter=0.004" in repr(r)
    # An aux of the older two fields (name, units) still unflattens, without a diameter.
    from wrapjax._src.robot import _unflatten

    old = _unflatten(("rig", "m"), tuple(getattr(r, f) for f in ("a", "P", "rA", "h", "L")))
    assert (old.name, old.units, old.cable_diameter) == ("rig", "m", None)

    @jax.jit
    def uses_it(x):  # static: usable as a Python number under jit
        return x.a * x.cable_diameter

    assert float(uses_it(r)) == pytest.approx(1.0 * 0.004)


@pytest.mark.parametrize(
    "value, match",
    [
        (0.0, r"Robot\.cable_diameter: expected a finite diameter > 0, got 0\.0"),
        (-0.2, r"Robot\.cable_diameter: expected a finite diameter > 0, got -0\.2"),
        (float("nan"), r"Robot\.cable_diameter: expected a finite diameter > 0, got nan"),
        (float("inf"), r"Robot\.cable_diameter: expected a finite diameter > 0, got inf"),
        (True, r"Robot\.cable_diameter: expected a number or None, got True"),
        ("0.2", r"Robot\.cable_diameter: expected one number"),
        ([0.2, 0.3], r"Robot\.cable_diameter: expected one number"),
    ],
)
def test_cable_diameter_refused(value, match):
    with pytest.raises(ValueError, match=match):
        _robot(cable_diameter=value)
    with pytest.raises(ValueError, match=match):
        _robot().replace(cable_diameter=value)


def test_cable_diameter_accepts_numpy_and_integer_values():
    assert _robot(cable_diameter=np.float32(0.25)).cable_diameter == 0.25
    assert _robot(cable_diameter=np.array(2)).cable_diameter == 2.0
    assert _robot(cable_diameter=1).cable_diameter == 1.0


def test_toml_cable_diameter_round_trip(tmp_path):
    f = _write(tmp_path, RIG_M.replace("a = 0.02", "a = 0.02\ncable_diameter = 0.003"))
    r = wj.load_robot(f)
    assert r.cable_diameter == 0.003
    assert wj.load(f).robot.cable_diameter == 0.003
    out = tmp_path / "saved.toml"
    wj.save_robot(r, out)  # kept on save
    assert wj.load_robot(out).cable_diameter == 0.003
    wj.save_robot(r, out, cable_diameter=0.005)  # overridden on save
    assert wj.load_robot(out).cable_diameter == 0.005
    # An integer is a number; the file without the key gives None and saves without it.
    f2 = _write(tmp_path, RIG_M.replace("a = 0.02", "a = 0.02\ncable_diameter = 1"), "i.toml")
    assert wj.load_robot(f2).cable_diameter == 1.0
    wj.save_robot(wj.load_robot(_write(tmp_path, RIG_M, "none.toml")), out)
    assert "cable_diameter" not in out.read_text()
    assert wj.load_robot(out).cable_diameter is None
    with pytest.raises(ValueError, match=r"Robot\.cable_diameter: expected a finite diameter"):
        wj.save_robot(r, out, cable_diameter=-1.0)


@pytest.mark.parametrize(
    "value, match",
    [
        ('"0.2"', r"key 'cable_diameter': expected a number, got the string '0\.2'"),
        ("true", r"key 'cable_diameter': expected a number, got the boolean true"),
        ("nan", r"key 'cable_diameter': expected a finite number, got nan"),
        ("inf", r"key 'cable_diameter': expected a finite number, got inf"),
        ("0.0", r"key 'cable_diameter': expected a diameter > 0, got 0\.0"),
        ("-0.1", r"key 'cable_diameter': expected a diameter > 0, got -0\.1"),
        ("[0.1, 0.2]", r"key 'cable_diameter': expected a number, got an array"),
    ],
)
def test_toml_cable_diameter_refused_naming_file_and_key(tmp_path, value, match):
    f = _write(tmp_path, RIG_M.replace("a = 0.02", f"a = 0.02\ncable_diameter = {value}"))
    with pytest.raises(ValueError, match=r"\[robot\]: " + match) as info:
        wj.load_robot(f)
    assert str(f) in str(info.value)
    # In [[cable]] it is an unknown key (one diameter for every cable, in [robot]).
    f = _write(tmp_path, RIG_M.replace("h = 0.32", "h = 0.32\ncable_diameter = 0.1"), "c.toml")
    with pytest.raises(ValueError, match=r"cable 2: unknown key\(s\) \['cable_diameter'\]"):
        wj.load_robot(f)
