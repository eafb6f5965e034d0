"""Workspace maps: regions, chunking, sharding, CLI and input checks."""

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

import wrapjax as wj
from wrapjax._src.workspace.sweep import euler_grid, tilt_grid, workspace
from wrapjax.cli import main

GRID = dict(azimuth=np.linspace(-180, 180, 9), tilt=np.linspace(0, 60, 3), spin=[-60.0, 0.0])


@pytest.fixture(scope="module")
def paper():
    robot = wj.paper_robot()
    return robot, wj.paper_initial_state(robot)


@pytest.fixture(scope="module")
def cont(paper):
    robot, s0 = paper
    return workspace(robot, tilt_grid(**GRID), state0=s0, progress=False)


@pytest.fixture(scope="module")
def enum(paper):
    return workspace(paper[0], tilt_grid(**GRID), mode="enumerate", progress=False)


@pytest.mark.slow
def test_regions_consistent(cont, enum):
    for res in (cont, enum):
        assert res.conventional.shape == (9, 3, 2)
        np.testing.assert_array_equal(res.recovered, res.wrapping & ~res.conventional)
        assert not np.any(res.conventional & ~res.interference_free)
        assert not np.any(res.wrapping & ~res.admissible)
        assert np.all((res.margin >= 0) & (res.margin <= 1)) and np.isfinite(res.margin).all()
        assert set(res.fractions) == {"conventional", "wrapping", "recovered"}
    # The conventional analysis does not depend on the wrap state.
    np.testing.assert_array_equal(cont.conventional, enum.conventional)
    assert cont.fractions["recovered"] > 0  # the paper's point: wrapping recovers poses


@pytest.mark.slow
def test_conventional_subset_of_wrapping_paper(enum):
    # Over all wrap branches, the straight (free) cables are one admissible option.
    assert np.all(enum.wrapping[enum.conventional])
    assert enum.fractions["wrapping"] >= enum.fractions["conventional"]


@pytest.mark.slow
def test_chunked_equals_unchunked(paper, cont):
    robot, s0 = paper
    small = workspace(robot, tilt_grid(**GRID), state0=s0, progress=False, chunk_size=20)
    for f in ("conventional", "wrapping", "recovered", "admissible"):
        np.testing.assert_array_equal(getattr(small, f), getattr(cont, f))
    np.testing.assert_allclose(small.margin, cont.margin, atol=1e-12)


def test_home_pose_matches_rollout(paper, cont):
    # Grid pose (azimuth 0, tilt 0, spin 0) is the home pose: margin from the Table 4 state.
    robot, s0 = paper
    W = jax.jit(lambda: wj.structure_matrix(wj.pose_kinematics(robot, np.eye(3), s0.lam, s0.w)))()
    i0 = int(np.argmin(np.abs(GRID["azimuth"])))
    ref = jax.jit(wj.wrench_closure)(W).margin
    np.testing.assert_allclose(cont.margin[i0, 0, 1], ref, atol=1e-12)


def test_bad_inputs_refused(paper):
    robot, s0 = paper
    with pytest.raises(ValueError, match="grid.tilt"):
        tilt_grid([0.0], [-5.0, 10.0])
    with pytest.raises(ValueError, match="grid.pitch"):
        euler_grid([0.0], [0.0, 100.0])
    with pytest.raises(ValueError, match="grid.yaw"):
        euler_grid([10.0, 0.0], [0.0])
    with pytest.raises(ValueError, match="grid.roll"):
        euler_grid([0.0], [0.0], [np.nan])
    with pytest.raises(ValueError, match="grid.azimuth"):
        tilt_grid([], [0.0])
    g = tilt_grid([0.0], [0.0])
    with pytest.raises(ValueError, match="t_min"):
        workspace(robot, g, tension_bounds=(-1.0, 5.0), progress=False)
    with pytest.raises(ValueError, match="t_max"):
        workspace(robot, g, tension_bounds=(1.0, [1.0, 2.0]), progress=False)
    with pytest.raises(ValueError, match="chunk_size"):
        workspace(robot, g, chunk_size=0, progress=False)
    with pytest.raises(ValueError, match="mode"):
        workspace(robot, g, mode="magic", progress=False)
    with pytest.raises(ValueError, match="n_max"):
        workspace(robot, g, mode="enumerate", n_max=5, progress=False)
    with pytest.raises(TypeError, match="grid"):
        workspace(robot, [0, 1, 2], progress=False)


def test_cli_paper_json(tmp_path, capsys):
    out = tmp_path / "map.png"
    rc = main(
        [
            "workspace",
            "--paper",
            "--a0=-180:180:9",
            "--a1=0:60:3",
            "--a2=-60,0",
            "--json",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["poses"] == 54 and d["grid"]["kind"] == "tilt"
    assert 0 <= d["conventional"] <= 1 and 0 <= d["wrapping"] <= 1 and d["recovered"] >= 0
    assert out.exists() and out.stat().st_size > 1000
    assert main(["workspace", "--paper", "--a1", "0:60:0"]) == 2


_SHARD_SCRIPT = """
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
assert len(jax.devices()) == 2, jax.devices()
import wrapjax as wj
from wrapjax._src.workspace.sweep import tilt_grid, workspace
r = wj.paper_robot(); s0 = wj.paper_initial_state(r)
g = tilt_grid(np.linspace(-180, 180, 9), np.linspace(0, 60, 3), [-60.0, 0.0])
for mode in ("continuation",):
    a = workspace(r, g, mode=mode, state0=s0, shard=True, progress=False, chunk_size=60)
    b = workspace(r, g, mode=mode, state0=s0, shard=False, progress=False, chunk_size=60)
    for f in ("conventional", "wrapping", "recovered", "admissible"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), (mode, f)
    assert np.allclose(a.margin, b.margin, atol=1e-12, rtol=0), mode
print("OK")
"""


@pytest.mark.slow
def test_sharded_equals_unsharded():
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu"
    )
    p = subprocess.run(
        [sys.executable, "-c", _SHARD_SCRIPT], env=env, capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr[-3000:]
    assert "OK" in p.stdout


def test_continuation_state_along_the_spin_axis_derived_by_hand(paper):
    """azimuth = tilt = 0 is R = Rz(spin): trajectory 1 both ways from Table 4.

    In {O_i} the base points turn by -spin; beta = acos(1/39) = 88.53 deg,
    phi_i(0) = (0, 30, 0, 30) deg. At spin = +90: cable 1 (lam -1) has w = 2 pi - beta + 90 deg
    > 2 pi, so n = 1; cable 3 (lam +1) w = 2 pi - beta - 90 deg, n = 0; cables 2, 4 free
    (phi = -60 deg, inside +/- beta). At spin = -90: cable 1 w = 2 pi - beta - 90 deg, n = 0;
    cable 3 w = 2 pi - beta + 90 deg, n = 1; cables 2, 4 at phi = 120 deg > beta wrap with
    lam = +1 (w = 31.5 deg, n = 0).
    """
    robot, s0 = paper
    res = workspace(robot, tilt_grid([0.0], [0.0], [-90.0, 0.0, 90.0]), state0=s0, progress=False)
    assert res.lam.shape == (1, 1, 3, 4) and res.n.shape == (1, 1, 3, 4)
    assert res.lam[0, 0].tolist() == [[-1, 1, 1, 1], [-1, 0, 1, 0], [-1, 0, 1, 0]]
    assert res.n[0, 0].tolist() == [[0, 0, 1, 0], [0, 0, 0, 0], [1, 0, 0, 0]]


def test_enumerate_reports_the_branch_it_scored(paper, enum):
    """Re-evaluating the reported best (lam, n) at a pose gives the reported margin."""
    robot, _ = paper
    g = tilt_grid(**GRID)
    checked = 0
    for idx in [(0, 0, 0), (4, 1, 1), (6, 2, 0), (8, 2, 1)]:
        if not enum.admissible[idx]:
            continue
        az, tilt, spin = (np.deg2rad(g.axes[k][idx[k]]) for k in range(3))
        Rp = np.asarray(wj.rot_z(az) @ wj.rot_y(tilt) @ wj.rot_z(spin))
        lam = enum.lam[idx].astype(int)
        n = enum.n[idx].astype(int)
        s = wj.initial_state(robot, Rp, lam, n)
        out = wj.pose_kinematics(robot, Rp, s.lam, s.w)
        margin = float(wj.wrench_closure(wj.structure_matrix(out)).margin)
        assert margin == pytest.approx(float(enum.margin[idx]), abs=1e-9)
        checked += 1
    assert checked >= 2
