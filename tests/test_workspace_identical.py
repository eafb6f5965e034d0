"""The workspace maps are those of the reference code, and agree with the per-pose functions.

The stored maps (tests/data/workspace_reference_*.npz) were written by
tests/make_workspace_reference.py on commit 00c5e14, before the workspace was made fast;
the present code must give the same booleans, the same (lam, n) and margins within 1e-12.
"""

import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import wrapjax as wj

sys.path.insert(0, str(Path(__file__).parent))
import make_workspace_reference as ref  # noqa: E402

CASES = {name: (robot, grid, s0) for name, robot, grid, s0 in ref.cases()}
# The default tier keeps the paper robot's full continuation map and plain enumerate map.
DEFAULT = {("paper", "continuation", "full"), ("paper", "enumerate", "plain")}
PARAMS = [
    (name, mode, v) if (name, mode, v) in DEFAULT else
    pytest.param(name, mode, v, marks=pytest.mark.slow)
    for name in CASES
    for mode in ("continuation", "enumerate")
    for v in ("plain", "full")
]  # fmt: skip


def _branch_margin(robot, grid, idx, lam, n):
    """Closure margin (independent per-pose functions) of the branch (lam, n) (m,) at the
    grid pose idx: w from lam phi - beta taken in [0, 2 pi) plus n turns."""
    from wrapjax._src.state import cable_geometries

    a = [grid.axes[k][idx[k]] for k in range(3)]
    R = np.asarray(wj.rot_z(np.deg2rad(a[0])) @ wj.rot_y(np.deg2rad(a[1])))
    R = R @ np.asarray(wj.rot_z(np.deg2rad(a[2])))
    if grid.kind == "zyx":
        R = np.asarray(wj.euler_zyx_deg(np.array(a)))
    g = cable_geometries(robot, R)
    raw = lam * np.asarray(g.phi) - np.asarray(g.beta)
    w = np.where(lam == 0, 0.0, np.mod(raw, 2 * np.pi) + 2 * np.pi * n)
    out = wj.pose_kinematics(robot, R, lam.astype(np.int32), w)
    return float(wj.wrench_closure(wj.structure_matrix(out)).margin)


@pytest.mark.parametrize("name,mode,variant", PARAMS)
def test_same_maps_as_reference(name, mode, variant):
    robot, grid, s0 = CASES[name]
    kw = dict(ref.variants(robot.m))[variant]
    got = ref.compute(robot, grid, s0, mode, kw)
    with np.load(ref.DATA / f"workspace_reference_{name}_{mode}_{variant}.npz") as z:
        want = {k: z[k] for k in z.files}
    assert set(got) == set(want)
    # Enumerate mode: where two branch combinations have the same margin (to 1e-12; the
    # paper robot is symmetric) the reference chose one by rounding, the present code the
    # first in order; there the branch and its own tests (feasible, cables_clear) may
    # differ, and both choices must be ties by an independent evaluation.
    same = np.all(got["lam"] == want["lam"], axis=-1) & np.all(got["n"] == want["n"], axis=-1)
    if mode == "continuation":
        assert same.all()
    for idx in np.argwhere(~same):
        i = tuple(idx)
        m_ref = _branch_margin(robot, grid, i, want["lam"][i], want["n"][i])
        m_new = _branch_margin(robot, grid, i, got["lam"][i], got["n"][i])
        np.testing.assert_allclose(m_ref, m_new, rtol=0, atol=1e-12, err_msg=str(i))
        np.testing.assert_allclose(got["margin"][i], m_new, rtol=0, atol=1e-12)
    assert (~same).mean() < 0.2
    for k, w in want.items():
        g = got[k]
        assert g.shape == w.shape and g.dtype == w.dtype, k
        if w.dtype.kind == "f":
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-12, err_msg=k)
        elif k in ("lam", "n", "feasible", "cables_clear"):
            np.testing.assert_array_equal(g[same], w[same], err_msg=k)
        else:
            np.testing.assert_array_equal(g, w, err_msg=k)


@pytest.mark.slow
def test_continuation_map_equals_per_pose_rollout():
    # Each pose's history, stated in the sweep docstring (spin from 0, then tilt, then
    # azimuth, each through the grid values 0 outwards with 1 deg sub-steps), rolled out
    # pose by pose with wrapjax.rollout, then wrench_closure / wrench_feasible at the end.
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state(robot)
    az, tl, sp = np.array([-90.0, 0.0, 60.0]), np.array([0.0, 30.0, 55.0]), np.array([-40.0, 0.0])
    grid = wj.tilt_grid(az, tl, sp)
    bounds = (0.5, 60.0)
    wt = wj.LinkWeight(mass=0.3, com=(0.0, 0.0, 12.0), gravity=(0.0, 0.0, -981.0))
    res = wj.workspace(robot, grid, state0=s0, progress=False, tension_bounds=bounds, weight=wt)

    def path_to(target, axis_vals):
        side = axis_vals[axis_vals >= 0] if target >= 0 else axis_vals[axis_vals < 0][::-1]
        return np.concatenate([[0.0], side[: int(np.nonzero(side == target)[0][0]) + 1]])

    def rot(a0, a1, a2):
        r = np.deg2rad
        return np.asarray(wj.rot_z(r(a0)) @ wj.rot_y(r(a1)) @ wj.rot_z(r(a2)))

    def fine(path):
        # 1 deg sub-steps between consecutive path values (as max_substep_deg = 1).
        out = [path[0]]
        for a, b in zip(path[:-1], path[1:], strict=True):
            k = max(1, int(np.ceil(abs(b - a) - 1e-9)))
            out.extend(a + (b - a) * np.arange(1, k + 1) / k)
        return np.array(out)

    roll = jax.jit(lambda R, s: wj.rollout(robot, R, s))
    closure = jax.jit(wj.wrench_closure)
    feas_fn = jax.jit(lambda W, w: wj.wrench_feasible(W, w, np.full(4, 0.5), np.full(4, 60.0)))
    for i, a0 in enumerate(az):
        for j, a1 in enumerate(tl):
            for k, a2 in enumerate(sp):
                legs = [
                    [(0.0, 0.0, v) for v in fine(path_to(a2, sp))],
                    [(0.0, v, a2) for v in fine(path_to(a1, tl))],
                    [(v, a1, a2) for v in fine(path_to(a0, az))],
                ]
                Rs = np.stack([rot(*p) for lg in legs for p in lg])
                t = Rs.shape[0] - 1  # padded to one length (one compilation): zero steps
                Rs = np.concatenate([Rs, np.repeat(Rs[-1:], 400 - Rs.shape[0], axis=0)])
                _, out = roll(Rs, s0)
                out = jax.tree_util.tree_map(lambda x, t=t: np.asarray(x[: t + 1]), out)
                ok = bool(np.all(np.asarray(out.valid[-1])))  # the carried history holds
                W = np.cross(np.asarray(out.leave_point[-1]), np.asarray(out.direction[-1])).T
                c = closure(W)
                wext = wj.external_torque(wt, Rs[-1])
                f = feas_fn(W, wext)
                assert res.admissible[i, j, k] == ok, (i, j, k)
                assert res.wrapping[i, j, k] == (bool(c.closure) and ok), (i, j, k)
                want = float(c.margin) if ok else 0.0
                np.testing.assert_allclose(res.margin[i, j, k], want, rtol=0, atol=1e-12)
                assert res.feasible[i, j, k] == (bool(f.feasible) and ok), (i, j, k)
                np.testing.assert_array_equal(res.lam[i, j, k], np.asarray(out.lam[-1]))
                np.testing.assert_array_equal(res.n[i, j, k], np.asarray(out.n[-1]))


@pytest.mark.slow
def test_lines_cut_into_segments_give_the_same_map(monkeypatch):
    # Long lines are cut along their samples with the wrap state carried between the
    # pieces (the 10^7-pose sweeps); forced here on a small grid with tiny chunks.
    from wrapjax._src.workspace import continuation as cont

    robot = wj.paper_robot()
    s0 = wj.paper_initial_state(robot)
    g = wj.tilt_grid(np.linspace(-180, 180, 61), np.linspace(0, 60, 3), [-30.0, 0.0])
    kw = dict(state0=s0, progress=False, tension_bounds=(0.5, 60.0), cable_diameter=0.4)
    whole = wj.workspace(robot, g, **kw)
    monkeypatch.setattr(cont, "_MIN_LINES", 4)
    monkeypatch.setattr(cont, "_MIN_SEGMENT", 8)
    calls = []
    orig = cont._run_segments
    monkeypatch.setattr(cont, "_run_segments", lambda *a: calls.append(1) or orig(*a))
    cut = wj.workspace(robot, g, chunk_size=40, **kw)
    assert calls  # the segmented path ran
    for f in ("wrapping", "conventional", "admissible", "feasible", "cables_clear", "lam", "n"):
        np.testing.assert_array_equal(getattr(cut, f), getattr(whole, f), err_msg=f)
    np.testing.assert_allclose(cut.margin, whole.margin, rtol=0, atol=1e-12)


@pytest.mark.parametrize("m", [4, pytest.param(5, marks=pytest.mark.slow)])
def test_batched_statics_equal_the_per_pose_functions(m):
    # The component-wise closure on whole batches (`_evaluate_batch`) against the per-pose
    # `_evaluate` (wrench_closure, straight_structure_matrix, ...) on random and degenerate
    # (rank-deficient: all columns in one plane) structure matrices.
    from wrapjax._src.workspace.evaluate import _Config, _evaluate, _evaluate_batch

    rng = np.random.default_rng(m)
    ang = np.sort(rng.uniform(0, 2 * np.pi, m))
    P = np.stack([30 * np.cos(ang), 30 * np.sin(ang), rng.uniform(-5, 5, m)], 1)
    robot = wj.Robot(a=1.0, P=P, rA=rng.uniform(0, 2 * np.pi, m), h=rng.uniform(10, 20, m))
    N = 300
    q = rng.normal(size=(N, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
    B = rng.normal(size=(N, m, 3))
    u = rng.normal(size=(N, m, 3))
    B[:50, :, 2] = 0.0  # B x u along z only: rank 1
    u[:50, :, 2] = 0.0
    valid = rng.uniform(size=(N, m)) > 0.05
    cfg = _Config(1e-9, 1e-6, None, (0.0, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81)))
    per_pose = jax.jit(jax.vmap(lambda *a: _evaluate(robot, cfg, *a)))(R, B, u, valid)
    batch = jax.jit(lambda *a: _evaluate_batch(robot, cfg, *a))(R, B, u, valid)
    for k, (a, b) in enumerate(zip(per_pose, batch, strict=True)):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype.kind == "f":
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-12, err_msg=str(k))
        else:
            np.testing.assert_array_equal(b, a, err_msg=str(k))
    assert np.asarray(per_pose[1]).any() and not np.asarray(per_pose[1])[:50].any()
