"""The workspace's `cables_clear` region (issue 11 item 2): the map against the per-pose
`wrapjax.cable_interference` on the paper robot and a random robot in both modes, maps
without a diameter unchanged, the small-diameter limit against a NumPy test of helices
crossing on the surface, the memory budget, the `.npz` file, the CLI and the picture.
"""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wrapjax as wj
from wrapjax._src.state import cable_geometries
from wrapjax._src.statics import interference as itf
from wrapjax._src.workspace import continuation as cont_mod
from wrapjax._src.workspace import enumerate as en
from wrapjax._src.workspace.evaluate import _Config, interference_bytes_per_pose
from wrapjax._src.workspace.grids import grid_rotations
from wrapjax.cli import main

D = 0.2  # cm, the paper robot's unit (its radius a = 1 cm)
PAPER_GRID = (np.linspace(-180, 180, 9), np.linspace(0, 60, 4), [-60.0, 0.0, 45.0])
RAND_GRID = (np.linspace(-60, 60, 5), np.linspace(-40, 40, 5), [-30.0, 0.0, 30.0])
_OTHER_MAPS = (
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


def random_robot(seed=3, m=5):
    """Five cables from a ring of base points to random attachments on a random radius."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.8, 1.5)
    ang = np.sort(rng.uniform(0, 2 * np.pi, m))
    rho = rng.uniform(20, 40, m)
    P = np.stack([rho * np.cos(ang), rho * np.sin(ang), rng.uniform(-5, 5, m)], 1)
    return wj.Robot(a=a, P=P, rA=rng.uniform(0, 2 * np.pi, m), h=rng.uniform(10, 20, m))


def _case(name):
    if name.startswith("paper"):
        robot = wj.paper_robot()
        grid = wj.tilt_grid(*PAPER_GRID)
        kw = dict(state0=wj.paper_initial_state(robot))
    else:
        robot = random_robot()
        grid = wj.euler_grid(*RAND_GRID)
        kw = {}
    if name.endswith("enum"):
        kw = dict(mode="enumerate")
    return robot, grid, kw


# The full tier (the maps fixture computes four workspace maps); tests/test_interference.py
# checks the clearance against brute force in the default tier.
pytestmark = pytest.mark.slow

CASES = ("paper_cont", "paper_enum", "random_cont", "random_enum")


# The maps without a diameter are computed for two cases (each is one more compilation); the
# same check against the previous release's saved maps was run on all four when this landed.
PLAIN = ("paper_cont", "random_enum")


@pytest.fixture(scope="module")
def maps():
    """Per case: (robot, grid, kw, map without a diameter (PLAIN cases, else None), map
    with D)."""
    out = {}
    for name in CASES:
        robot, grid, kw = _case(name)
        plain = wj.workspace(robot, grid, progress=False, **kw) if name in PLAIN else None
        with_d = wj.workspace(robot, grid, progress=False, cable_diameter=D, **kw)
        out[name] = (robot, grid, kw, plain, with_d)
    return out


def _reported_state(robot, grid, res):
    """The rotations (N, 3, 3) and the wrap state (N, m) the map reports at each pose: lam
    and n from the map, w = (lam phi - beta) mod 2 pi + 2 pi n (model.md section 3)."""
    m = robot.m
    R = np.asarray(grid_rotations(grid)).reshape(-1, 3, 3)
    lam = res.lam.reshape(-1, m).astype(np.int32)
    n = res.n.reshape(-1, m).astype(np.int32)
    g = cable_geometries(robot, jnp.asarray(R))
    phi, beta = np.asarray(g.phi), np.asarray(g.beta)
    w = np.where(lam != 0, np.mod(lam * phi - beta, 2 * math.pi) + 2 * math.pi * n, 0.0)
    return R, wj.WrapState(
        jnp.asarray(lam), jnp.asarray(n), jnp.asarray(w), jnp.ones(lam.shape, bool)
    )


@pytest.mark.parametrize("name", CASES)
def test_map_equals_the_per_pose_function(maps, name):
    robot, grid, _, _, res = maps[name]
    R, state = _reported_state(robot, grid, res)
    ci = wj.cable_interference(robot, R, state, D)
    want = res.wrapping.reshape(-1) & np.asarray(ci.clear)
    np.testing.assert_array_equal(res.cables_clear.reshape(-1), want)
    # The map is not trivial: cables interfere at some wrapping-allowed poses, not at all.
    wrapping = res.wrapping.reshape(-1)
    assert 0 < np.sum(want) < np.sum(wrapping)
    # No pose is within rounding of the threshold (so the equality is not luck).
    c = np.minimum(np.min(np.asarray(ci.clearance), axis=(1, 2)), np.min(ci.self_clearance, axis=1))
    assert np.min(np.abs(c[wrapping])) > 1e-6
    # The fraction is that of the map, Haar-weighted like the others.
    wts = np.broadcast_to(
        (
            np.abs(np.sin(np.deg2rad(grid.axes[1])))
            if grid.kind == "tilt"
            else np.cos(np.deg2rad(grid.axes[1]))
        )[None, :, None],
        grid.shape,
    )
    assert res.fractions["cables_clear"] == pytest.approx(
        float((wts * res.cables_clear).sum() / wts.sum()), abs=1e-15
    )
    assert res.count_fractions["cables_clear"] == pytest.approx(res.cables_clear.mean(), abs=1e-15)
    assert res.settings["cable_diameter"] == [D] * robot.m


@pytest.mark.parametrize("name", PLAIN)
def test_diameter_leaves_the_other_maps_unchanged(maps, name):
    _, _, _, plain, res = maps[name]
    assert plain.cables_clear is None and "cables_clear" not in plain.fractions
    assert "cable_diameter" not in plain.settings
    for f in _OTHER_MAPS:
        x, y = getattr(plain, f), getattr(res, f)
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y, err_msg=f)
    for k in ("conventional", "wrapping", "recovered"):
        assert plain.fractions[k] == res.fractions[k]
    assert not np.any(res.cables_clear & ~res.wrapping)


def _surface_crossings(robot, R, state) -> np.ndarray:
    """(N,) bool, NumPy: two wrapped cables' helices cross on the link's surface.

    Unrolled (s = a theta, z), helix i is the segment from (a rA_i, h_i) with extent
    (a lam_i w_i, b_i w_i), the surface being the plane modulo (2 pi a, 0); two helices
    cross where the segments intersect for some shift k (orientation tests). The wrap angle
    and pitch are the pose's kinematics (`pose_kinematics`).
    """
    out = jax.jit(jax.vmap(wj.pose_kinematics, in_axes=(None, 0, 0, 0)))(
        robot, jnp.asarray(R), state.lam, state.w
    )
    lam, w, b = np.asarray(out.lam), np.asarray(out.wrap_angle), np.asarray(out.pitch)
    a = float(robot.a)
    rA, h = np.asarray(robot.rA), np.asarray(robot.h)
    period = 2 * math.pi * a

    def orient(p, q, r):
        return np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    def on_seg(p, q, r):
        return min(p[0], r[0]) <= q[0] <= max(p[0], r[0]) and min(p[1], r[1]) <= q[1] <= max(
            p[1], r[1]
        )

    def intersect(p1, q1, p2, q2):
        o1, o2, o3, o4 = (
            orient(p1, q1, p2),
            orient(p1, q1, q2),
            orient(p2, q2, p1),
            orient(p2, q2, q1),
        )
        if o1 != o2 and o3 != o4:
            return True
        return (
            (o1 == 0 and on_seg(p1, p2, q1))
            or (o2 == 0 and on_seg(p1, q2, q1))
            or (o3 == 0 and on_seg(p2, p1, q2))
            or (o4 == 0 and on_seg(p2, q1, q2))
        )

    res = np.zeros(len(R), bool)
    for t in range(len(R)):
        segs = [
            (
                np.array([a * rA[i], h[i]]),
                np.array([a * rA[i] + a * lam[t, i] * w[t, i], h[i] + b[t, i] * w[t, i]]),
            )
            for i in range(robot.m)
            if lam[t, i] != 0
        ]
        kmax = int(np.max(w[t]) / (2 * math.pi)) + 3
        for i in range(len(segs)):
            for j in range(i + 1, len(segs)):
                for k in range(-kmax, kmax + 1):
                    sh = np.array([k * period, 0.0])
                    if intersect(segs[i][0], segs[i][1], segs[j][0] + sh, segs[j][1] + sh):
                        res[t] = True
    return res


@pytest.mark.parametrize("name", CASES)
def test_tiny_diameter_interferes_only_where_helices_cross(maps, name):
    """With d = 1e-9 only touching cables interfere: generically, helices that cross on the
    surface (two segments of the unrolled plane); elsewhere cables_clear == wrapping."""
    robot, grid, kw, _, res = maps[name]
    tiny = wj.workspace(robot, grid, progress=False, cable_diameter=1e-9, **kw)
    R, state = _reported_state(robot, grid, tiny)
    cross = _surface_crossings(robot, R, state)
    wrapping = tiny.wrapping.reshape(-1)
    np.testing.assert_array_equal(tiny.cables_clear.reshape(-1), wrapping & ~cross)
    # The diameter matters: monotone (a thicker cable clears at fewer poses), and D removes
    # more poses than the crossings alone.
    assert not np.any(res.cables_clear & ~tiny.cables_clear)
    assert np.sum(res.cables_clear) < np.sum(tiny.cables_clear)


def test_tiny_diameter_without_crossings_gives_wrapping(maps):
    """The random robot in continuation mode has no crossing helices on its grid: there
    cables_clear == wrapping (and D = 0.2 removes poses, so this can fail)."""
    robot, grid, kw, _, res = maps["random_cont"]
    tiny = wj.workspace(robot, grid, progress=False, cable_diameter=1e-9, **kw)
    np.testing.assert_array_equal(tiny.cables_clear, tiny.wrapping)
    assert not np.array_equal(res.cables_clear, res.wrapping)


def test_robot_diameter_is_the_default_and_per_cable_diameters(maps):
    robot, grid, kw, _, res = maps["paper_cont"]
    from_robot = wj.workspace(robot.replace(cable_diameter=D), grid, progress=False, **kw)
    np.testing.assert_array_equal(from_robot.cables_clear, res.cables_clear)
    # The argument overrides the robot's value.
    over = wj.workspace(
        robot.replace(cable_diameter=5.0), grid, progress=False, cable_diameter=D, **kw
    )
    np.testing.assert_array_equal(over.cables_clear, res.cables_clear)
    # Per-cable diameters: all equal is the scalar; thicker cable 1 clears at fewer poses.
    same = wj.workspace(robot, grid, progress=False, cable_diameter=[D] * 4, **kw)
    np.testing.assert_array_equal(same.cables_clear, res.cables_clear)
    thick = wj.workspace(robot, grid, progress=False, cable_diameter=[1.0, D, D, D], **kw)
    assert thick.settings["cable_diameter"] == [1.0, D, D, D]
    assert not np.any(thick.cables_clear & ~res.cables_clear)


@pytest.fixture
def no_tracing(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("traced before the check")

    monkeypatch.setattr(cont_mod, "_line_chunk", boom)
    monkeypatch.setattr(en, "_enum_chunk", boom)


@pytest.mark.parametrize(
    "value, match",
    [
        (-0.2, r"cable_diameter: expected a finite diameter > 0, got -0\.2"),
        (float("nan"), r"cable_diameter: expected a finite diameter > 0"),
        ([0.2, 0.2, 0.0, 0.2], r"cable_diameter \(cable 3\): expected a finite diameter > 0"),
        ([0.2, 0.2], r"cable_diameter: expected a scalar or shape \(4,\)"),
    ],
)
def test_bad_diameters_refused_before_tracing(no_tracing, value, match):
    robot = wj.paper_robot()
    for mode in ("continuation", "enumerate"):
        with pytest.raises(ValueError, match=match):
            wj.workspace(robot, wj.tilt_grid(*PAPER_GRID), mode=mode, cable_diameter=value)


class _StopError(Exception):
    pass


def test_continuation_chunk_fits_the_budget(monkeypatch):
    """The continuation chunk is cut to budget / interference bytes per pose (chunking
    itself is tested in test_workspace.py); a budget below one pose is refused before
    tracing."""
    robot, grid, kw = _case("paper_cont")
    ibp = interference_bytes_per_pose(4)
    seen = []

    def spy(robot, grid, cfg, state0, chunk_size, *rest):
        seen.append((chunk_size, cfg.interference))
        raise _StopError

    monkeypatch.setattr("wrapjax._src.workspace.sweep._continuation", spy)
    for budget, d, want in (
        (40 * ibp + 1, D, (40, True)),
        (10**12, D, (32768, True)),
        (40 * ibp + 1, None, (32768, False)),  # no diameter: no cut
    ):
        with pytest.raises(_StopError):
            wj.workspace(robot, grid, cable_diameter=d, memory_budget_bytes=budget, **kw)
        assert seen.pop() == want
    with pytest.raises(ValueError, match=r"memory_budget_bytes: the cable interference test"):
        wj.workspace(robot, grid, cable_diameter=D, memory_budget_bytes=ibp - 1, **kw)
    assert not seen  # refused before the sweep


@pytest.mark.parametrize("m", [4, 5])
def test_interference_bytes_bound_the_compiled_buffers(m):
    """XLA's buffer assignment of the batched test stays within the estimate, and the
    estimate is not loose (> 75 % used)."""
    ang = np.linspace(0, 2 * np.pi, m, endpoint=False)
    r = wj.Robot(
        a=1.0,
        P=np.stack([20 * np.cos(ang), 20 * np.sin(ang), np.zeros(m)], 1),
        rA=ang,
        h=[10.0] * m,
    )
    N = 64
    z = jnp.zeros
    c = itf._interference_batch.lower(
        (r.a, r.P, r.rA, r.h),
        z((N, m, 3)),
        z((N, m), jnp.int32),
        z((N, m)),
        z((N, m)),
        z((N, 3, 3)),
        jnp.ones(m),
        samples=itf.DEFAULT_CROSS_SAMPLES,
    ).compile()
    ma = c.memory_analysis()
    used = ma.temp_size_in_bytes + ma.output_size_in_bytes
    est = N * interference_bytes_per_pose(m)
    assert 0.75 * est < used <= est


def test_enumerate_plan_counts_the_interference():
    """The plan adds the test's bytes per pose, and the compiled enumerate chunk with the
    test fits the plan."""
    plain = en.enumerate_plan(4, 0, poses=10**6)
    with_d = en.enumerate_plan(4, 0, poses=10**6, cable_interference=True)
    ibp = interference_bytes_per_pose(4)
    assert with_d.interference_bytes_per_pose == ibp and plain.interference_bytes_per_pose == 0
    assert with_d.bytes_per_pose == plain.bytes_per_pose + ibp
    assert with_d.chunk == en.DEFAULT_MEMORY_BUDGET_BYTES // with_d.bytes_per_pose
    robot = wj.paper_robot()
    cfg = _Config(1e-9, 1e-6, None, (0.0, (0.0, 0.0, 0.0), (0.0, 0.0, -981.0)), True)
    chunk = 64
    axes = tuple(jnp.asarray(a) for a in wj.tilt_grid(*PAPER_GRID).axes)
    c = en._enum_chunk.lower(
        robot,
        axes,
        jnp.zeros(chunk, jnp.int64),
        jnp.full(4, D),
        kind="tilt",
        cfg=cfg,
        options=en.branch_options(0),
        N1=4,
        N2=3,
    ).compile()
    ma = c.memory_analysis()
    assert ma.temp_size_in_bytes + ma.output_size_in_bytes <= chunk * with_d.bytes_per_pose


def test_save_load_carries_cables_clear(maps, tmp_path):
    _, _, _, plain, res = maps["random_enum"]
    back = wj.load_workspace(res.save(tmp_path / "d.npz"))
    np.testing.assert_array_equal(back.cables_clear, res.cables_clear)
    assert back.cables_clear.dtype == bool
    assert back.fractions == res.fractions and back.settings == res.settings
    assert back.summary() == res.summary() and back.cable_diameter == [D] * 5
    with np.load(tmp_path / "d.npz") as z:
        assert int(z["version"]) == 2
    # A map without the region is written as version 1 and reads back without it.
    p = plain.save(tmp_path / "plain.npz")
    with np.load(p) as z:
        assert int(z["version"]) == 1 and "cables_clear" not in z.files
    assert wj.load_workspace(p).cables_clear is None
    # A damaged map is refused naming the file and the key.
    with np.load(tmp_path / "d.npz") as z:
        d = dict(z)
    d["cables_clear"] = d["cables_clear"][:2]
    bad = tmp_path / "bad.npz"
    np.savez(bad, **d)
    with pytest.raises(ValueError, match=r"bad\.npz: 'cables_clear' has shape"):
        wj.load_workspace(bad)


def test_summary_keys(maps):
    _, _, _, plain, res = maps["paper_cont"]
    s = res.summary()
    assert s["cables_clear"] == res.fractions["cables_clear"] and s["cable_diameter"] == [D] * 4
    s = plain.summary()
    assert s["cables_clear"] is None and s["cable_diameter"] is None


_CLI_GRID = ["--a0", "-180:180:9", "--a1", "0:60:4", "--a2", "-60,0,45"]


def test_cli_json(maps, tmp_path, capsys):
    _, _, _, _, res = maps["paper_cont"]
    assert main(["workspace", "--paper", *_CLI_GRID, "--cable-diameter", str(D), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["cable_diameter"] == [D] * 4
    assert d["cables_clear"] == pytest.approx(res.fractions["cables_clear"], abs=1e-15)
    assert d["count_fractions"]["cables_clear"] == pytest.approx(res.cables_clear.mean())
    assert main(["workspace", "--paper", *_CLI_GRID, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["cables_clear"] is None and d["cable_diameter"] is None
    # A robot file's cable_diameter is used, and --cable-diameter overrides it.
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state(robot)
    f = tmp_path / "r.toml"
    wj.save_robot(robot, f, lam=s0.lam, n=s0.n, cable_diameter=5.0)
    assert main(["workspace", str(f), *_CLI_GRID, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["cable_diameter"] == [5.0] * 4 and d["cables_clear"] < res.fractions["cables_clear"]
    assert main(["workspace", str(f), *_CLI_GRID, "--json", "--cable-diameter", str(D)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["cable_diameter"] == [D] * 4
    assert d["cables_clear"] == pytest.approx(res.fractions["cables_clear"], abs=1e-15)
    # Text output names the region and the diameter.
    assert (
        main(["workspace", "--paper", *_CLI_GRID, "--cable-diameter", "0.2", "--no-progress"]) == 0
    )
    assert "cables clear" in capsys.readouterr().out
    assert main(["workspace", "--paper", *_CLI_GRID, "--cable-diameter", "-1"]) != 0
    err = capsys.readouterr().err
    assert "--cable-diameter: expected a finite diameter > 0, got -1.0" in err


def test_picture_has_the_interference_region(maps, tmp_path):
    from wrapjax._src.viz.rollout_plots import _plt
    from wrapjax._src.viz.workspace_plots import (
        INTERFERE_LABEL,
        plot_workspace_slices,
        workspace_figure,
    )

    _, _, _, plain, res = maps["paper_cont"]
    fig = workspace_figure(res)
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert INTERFERE_LABEL in labels
    assert "cables clear" in fig._suptitle.get_text()
    hatched = [
        c for ax in fig.axes for c in ax.collections if getattr(c, "hatches", None) == ["xx"]
    ]
    assert hatched  # the region is drawn (the map has interfering wrapping poses)
    _plt().close(fig)
    fig = workspace_figure(plain)
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert INTERFERE_LABEL not in labels and "recovered" in labels
    _plt().close(fig)
    assert plot_workspace_slices(res, tmp_path / "m.png").stat().st_size > 0
