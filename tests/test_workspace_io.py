"""WorkspaceResult.save / wrapjax.load_workspace round trips, and `wrapjax workspace --save`."""

import json

import numpy as np
import pytest

import wrapjax as wj
from wrapjax.cli import main

GRID = dict(azimuth=np.linspace(-180, 180, 5), tilt=np.linspace(0, 60, 3), spin=[-30.0, 0.0])
_ARRAYS = (
    "conventional",
    "wrapping",
    "recovered",
    "margin",
    "margin_conventional",
    "admissible",
    "interference_free",
    "lam",
    "n",
)


@pytest.fixture(scope="module")
def results():
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state(robot)
    g = wj.tilt_grid(**GRID)
    cont = wj.workspace(robot, g, state0=s0, progress=False)
    enum = wj.workspace(
        robot,
        wj.euler_grid([-90.0, 0.0, 45.0], [0.0, 30.0], [0.0]),
        mode="enumerate",
        n_max=1,
        tension_bounds=(0.5, 30.0),
        weight=wj.LinkWeight(mass=0.2, com=[0.0, 0.0, 10.0]),
        progress=False,
    )
    return robot, s0, cont, enum


def _same(a, b):
    assert a.grid.kind == b.grid.kind
    for x, y in zip(a.grid.axes, b.grid.axes, strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.mode == b.mode
    for f in _ARRAYS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape, f
        np.testing.assert_array_equal(x, y, err_msg=f)
    if a.feasible is None:
        assert b.feasible is None
    else:
        np.testing.assert_array_equal(a.feasible, b.feasible)
        assert b.feasible.dtype == bool
    assert a.fractions == b.fractions and a.count_fractions == b.count_fractions
    assert a.settings == b.settings
    assert a.summary() == b.summary()


@pytest.mark.slow
def test_round_trip_both_modes(results, tmp_path):
    robot, s0, cont, enum = results
    for res, name in ((cont, "c.npz"), (enum, "e.npz")):
        path = res.save(tmp_path / name)
        assert path.exists()
        back = wj.load_workspace(path)
        _same(res, back)
        # A plain npz that NumPy reads without pickles.
        with np.load(path, allow_pickle=False) as z:
            assert z["margin"].shape == res.grid.shape
    # The settings say how the map was made.
    assert cont.settings["mode"] == "continuation"
    np.testing.assert_array_equal(cont.settings["state0"]["lam"], np.asarray(s0.lam))
    np.testing.assert_allclose(cont.settings["robot"]["P"], np.asarray(robot.P))
    assert enum.settings["n_max"] == 1
    assert enum.settings["tension_bounds"] == [[0.5] * 4, [30.0] * 4]
    assert enum.settings["weight"]["mass"] == 0.2
    assert json.dumps(enum.settings)  # JSON-friendly


def test_save_adds_the_suffix_and_load_refuses_bad_files(results, tmp_path):
    cont = results[2]
    p = cont.save(tmp_path / "map")
    assert p.name == "map.npz"
    with pytest.raises(FileNotFoundError, match="nothere.npz"):
        wj.load_workspace(tmp_path / "nothere.npz")
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ValueError, match="other.npz.*not a wrapjax workspace"):
        wj.load_workspace(other)
    # A file with a key missing names the key.
    with np.load(p, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files if k != "margin"}
    broken = tmp_path / "broken.npz"
    np.savez(broken, **d)
    with pytest.raises(ValueError, match="broken.npz.*margin"):
        wj.load_workspace(broken)
    # A file whose arrays do not fit the grid is refused.
    with np.load(p, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    d["wrapping"] = d["wrapping"][:1]
    bad = tmp_path / "bad.npz"
    np.savez(bad, **d)
    with pytest.raises(ValueError, match="bad.npz.*wrapping.*shape"):
        wj.load_workspace(bad)


@pytest.mark.slow
def test_cli_save(tmp_path, capsys):
    out = tmp_path / "ws.npz"
    rc = main(
        ["workspace", "--paper", "--a0=-180:180:5", "--a1=0:60:3", "--a2=0", "--json"]
        + ["--save", str(out)]
    )
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["saved"] == str(out)
    back = wj.load_workspace(out)
    assert back.poses == d["poses"] == 15
    for k in ("conventional", "wrapping", "recovered"):
        assert back.fractions[k] == d[k]
    assert back.settings["robot_name"] == "paper"
