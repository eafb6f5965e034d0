"""Bad input is refused before tracing, with a message naming the field and the problem."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import wrapjax as wj

P4 = np.array([[39.0, 0, 0], [0, 39.0, 0], [-39.0, 0, 0], [0, -39.0, 0]])
GOOD = dict(a=1.0, P=P4, rA=np.zeros(4), h=np.full(4, 10.0))


def _robot(**kw):
    args = dict(GOOD)
    args.update(kw)
    return wj.Robot(**args)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(P=P4[:, :2]), r"Robot\.P: expected shape \(m, 3\)"),
        (dict(rA=np.zeros(3)), r"Robot\.rA: expected shape \(4,\)"),
        (dict(h=np.zeros((4, 1))), r"Robot\.h: expected shape \(4,\)"),
        (dict(a=[1.0, 2.0]), r"Robot\.a: expected a scalar"),
        (dict(a=0.0), r"Robot\.a: the cylinder radius must be > 0"),
        (dict(a=-1.0), r"Robot\.a: the cylinder radius must be > 0"),
        (dict(h=np.array([1.0, np.nan, 1, 1])), r"Robot\.h: non-finite value \(cable 2\)"),
        (dict(P=np.where(np.eye(4, 3) > 0, np.inf, P4)), r"Robot\.P: non-finite"),
        (
            dict(P=np.vstack([P4[:3], [[0.5, 0, 3.0]]]), a=4.0),
            r"Robot\.P \(cable 4\): base point is inside or on the cylinder",
        ),
        (
            dict(P=np.vstack([P4[:3], [[0.0, 1.0, 0.0]]])),
            r"Robot\.P \(cable 4\): base point is inside or on the cylinder",
        ),
        (dict(L=5.0), r"Robot\.h \(cable 1\): attachment height 10 is outside the link"),
        (dict(L=-1.0), r"Robot\.L: expected a finite scalar link length > 0"),
        (dict(P="abc"), r"Robot\.P: expected numbers"),
    ],
)
def test_robot_refuses(kw, match):
    with pytest.raises(ValueError, match=match):
        _robot(**kw)


def test_initial_state_refuses_impossible_free_cable():
    robot = _robot()
    # Cable 1 with rA = 0: phi = 0 is free; cable 2 (rA = 0, P on +y): phi = pi/2 > beta.
    with pytest.raises(ValueError, match=r"cable 2: lam = 0 is impossible at R0.*use lam = 1"):
        wj.initial_state(robot, np.eye(3), [0, 0, 0, 0])


def test_initial_state_refuses_base_point_inside_at_R0():
    robot = _robot()
    # Point the link axis at P_1 = (39, 0, 0): rotate +90 deg about y.
    c, s = math.cos(math.pi / 2), math.sin(math.pi / 2)
    R0 = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    with pytest.raises(ValueError, match=r"cable 1: base point P is inside or on the cylinder"):
        wj.initial_state(robot, R0, [1, 1, 1, 1])


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(lam=[1, 1, 1]), r"lam: expected shape \(4,\)"),
        (dict(lam=[2, 0, 0, 0]), r"cable 1: lam must be -1, 0 or \+1, got 2"),
        (dict(lam=[1, 1, 1, 1], n=[0, -1, 0, 0]), r"cable 2: n must be an integer >= 0"),
        (dict(lam=[1, 1, 1, 1], n=[0, 0.5, 0, 0]), r"cable 2: n must be an integer >= 0"),
        (dict(lam=[0, 1, 1, 1], n=[1, 0, 0, 0]), r"cable 1: n must be 0 for a free cable"),
        (
            dict(lam=[1, 1, 1, 1], wrap_angle=[0.1, 1, 1, 1]),
            r"cable 1: wrap_angle = 0.1 rad does not fit the geometry",
        ),
        (dict(lam=[1, 1, 1, 1], n=[0, 0, 0, 0], wrap_angle=[1, 1, 1, 1]), "not both"),
    ],
)
def test_initial_state_refuses(kw, match):
    with pytest.raises(ValueError, match=match):
        wj.initial_state(_robot(), np.eye(3), **kw)


def test_rollout_refuses_bad_rotations():
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state(robot)
    with pytest.raises(ValueError, match=r"R: expected shape \(T, 3, 3\)"):
        wj.rollout(robot, np.eye(3), s0)
    R = np.stack([np.eye(3), np.eye(3) * 1.1])
    with pytest.raises(ValueError, match=r"R\[1\]: not a proper rotation"):
        wj.rollout(robot, R, s0)
    R = np.stack([np.eye(3), -np.eye(3)])  # orthogonal but a reflection
    with pytest.raises(ValueError, match=r"R\[1\]: not a proper rotation .*det = -1"):
        wj.rollout(robot, R, s0)
    with pytest.raises(ValueError, match=r"R\[0\]: non-finite"):
        wj.rollout(robot, np.full((1, 3, 3), np.nan), s0)
    with pytest.raises(ValueError, match=r"state0\.lam: expected shape \(4,\)"):
        wj.rollout(robot, np.eye(3)[None], s0._replace(lam=jnp.zeros(3, jnp.int32)))
    with pytest.raises(ValueError, match=r"substeps: expected an integer >= 1"):
        wj.rollout(robot, np.eye(3)[None], s0, substeps=0)
    with pytest.raises(TypeError, match=r"robot: expected a wrapjax\.Robot"):
        wj.rollout({"a": 1}, np.eye(3)[None], s0)


TOML_OK = """
[robot]
name = "t"
a = 1.0
[[cable]]
P = [39.0, 0.0, 0.0]
rA = 0.0
h = 14.2
lam = -1
wrap_angle = 4.738
[[cable]]
P = [0.0, 39.0, 0.0]
rA_deg = 60.0
h = 16.2
"""


def test_toml_load_and_round_trip(tmp_path):
    f = tmp_path / "r.toml"
    f.write_text(TOML_OK)
    robot = wj.load_robot(f)
    assert robot.m == 2
    np.testing.assert_allclose(robot.rA, [0.0, math.pi / 3])
    spec = wj.load_initial(f)
    assert spec["lam"].tolist() == [-1, 0] and spec["n"] is None
    np.testing.assert_allclose(spec["wrap_angle"], [4.738, 0.0])
    s = wj.initial_state(robot, np.eye(3), spec["lam"], spec["n"], wrap_angle=spec["wrap_angle"])
    assert s.n.tolist() == [0, 0]
    g = tmp_path / "r2.toml"
    wj.save_robot(robot, g, lam=s.lam, n=s.n)
    robot2 = wj.load_robot(g)
    for f_ in ("a", "P", "rA", "h"):
        np.testing.assert_array_equal(getattr(robot2, f_), getattr(robot, f_))
    assert wj.load_initial(g)["n"].tolist() == [0, 0]


@pytest.mark.parametrize(
    "text, match",
    [
        (TOML_OK.replace("name =", "nmae ="), r"\[robot\]: unknown key\(s\) \['nmae'\]"),
        (TOML_OK.replace("h = 16.2", "hh = 16.2"), r"cable 2: unknown key\(s\) \['hh'\]"),
        (TOML_OK.replace("h = 14.2\n", ""), r"cable 1: missing key 'h'"),
        (TOML_OK.replace("a = 1.0\n", ""), r"\[robot\]: missing key 'a'"),
        (TOML_OK + "\n[extra]\nx = 1\n", r"unknown top-level key\(s\) \['extra'\]"),
        (TOML_OK.replace("rA_deg = 60.0", "rA_deg = 60.0\nrA = 1.0"), "exactly one of 'rA'"),
        (TOML_OK.replace("a = 1.0", "a = -1.0"), r"Robot\.a: the cylinder radius must be > 0"),
        ("[robot\n", "not valid TOML"),
    ],
)
def test_toml_refuses(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=match):
        wj.load_robot(f)


def test_gradients_are_not_validated():
    """A Robot-shaped pytree of gradients may hold any values (e.g. a negative radius)."""
    import jax

    robot = wj.paper_robot()
    neg = jax.tree_util.tree_map(lambda x: -x, robot)
    assert float(neg.a) == -1.0
