"""Enumerate mode: branch counts, memory-budgeted chunks, clean refusals before tracing."""

import itertools

import jax.numpy as jnp
import numpy as np
import pytest

import wrapjax as wj
from wrapjax._src import xla_flags
from wrapjax._src.workspace import enumerate as en
from wrapjax._src.workspace.evaluate import _Config
from wrapjax.cli import main

GRID = dict(azimuth=np.linspace(-180, 180, 7), tilt=np.linspace(0, 60, 3), spin=[-30.0, 0.0])


def _ring_robot(m):
    ang = np.deg2rad(np.arange(m) * 360.0 / m)
    P = np.stack([39 * np.cos(ang), 39 * np.sin(ang), np.zeros(m)], axis=1)
    return wj.Robot(a=1.0, P=P, rA=ang + 0.3, h=np.linspace(14.0, 24.0, m))


def test_combination_count_by_brute_force():
    # Per cable: lam = 0 (n = 0 only) or lam = +/-1 with n in 0..n_max.
    for m, n_max in [(4, 0), (4, 2), (5, 1), (6, 0)]:
        per_cable = [(0, 0)] + [(s, k) for s in (1, -1) for k in range(n_max + 1)]
        brute = sum(1 for _ in itertools.product(per_cable, repeat=m))
        # sum_k C(m, k) 2^k (n_max + 1)^k: k cables wrapped.
        by_k = sum(
            len(list(itertools.combinations(range(m), k))) * (2 * (n_max + 1)) ** k
            for k in range(m + 1)
        )
        plan = en.enumerate_plan(m, n_max, poses=10)
        assert plan.combinations == brute == by_k


def test_chunk_derived_from_the_budget():
    # The case: 4 cables, n_max = 2 (2401 branch sets a pose), ~29k poses.
    budget = 2**30
    plan = en.enumerate_plan(4, 2, poses=29_000, memory_budget_bytes=budget)
    assert plan.bytes_per_pose == plan.combinations * plan.bytes_per_combination
    assert plan.chunk * plan.bytes_per_pose <= budget < (plan.chunk + 1) * plan.bytes_per_pose
    assert 100 < plan.chunk < 29_000
    # Never more than the grid or the requested chunk size; a multiple of the devices.
    assert en.enumerate_plan(4, 0, poses=50).chunk == 50
    assert en.enumerate_plan(4, 0, poses=10**6, chunk_size=1000).chunk == 1000
    p2 = en.enumerate_plan(4, 2, poses=29_000, memory_budget_bytes=budget, devices=2)
    assert p2.chunk % 2 == 0 and p2.chunk * p2.bytes_per_pose <= budget
    # The default budget is the documented one (1 GiB); float32 halves the bytes.
    assert en.DEFAULT_MEMORY_BUDGET_BYTES == 2**30
    p32 = en.enumerate_plan(5, 0, poses=10, itemsize=4)
    assert p32.bytes_per_combination * 2 == en.enumerate_plan(5, 0, poses=10).bytes_per_combination


@pytest.mark.slow
@pytest.mark.parametrize("m, n_max", [(4, 1), (5, 0)])
def test_bytes_estimate_bounds_the_compiled_buffers(m, n_max):
    """XLA's own buffer assignment of one chunk (temporaries and outputs) stays within the
    estimate, and the estimate is not loose (> 60 % of it is used)."""
    robot = _ring_robot(m)
    g = wj.tilt_grid(**GRID)
    cfg = _Config(1e-9, 1e-6, None, (0.0, (0.0, 0.0, 0.0), (0.0, 0.0, -981.0)))
    axes = tuple(jnp.asarray(a) for a in g.axes)
    chunk = 64
    plan = en.enumerate_plan(m, n_max, poses=chunk)
    c = en._enum_chunk.lower(
        robot,
        axes,
        jnp.zeros(chunk, jnp.int64),
        kind="tilt",
        cfg=cfg,
        options=en.branch_options(n_max),
        N1=3,
        N2=2,
    ).compile()
    ma = c.memory_analysis()
    used = ma.temp_size_in_bytes + ma.output_size_in_bytes
    assert used <= chunk * plan.bytes_per_pose
    # With YNNPACK's reduce fusions off (wrapjax's default) the m = 4 path uses 8.3-14.6 bytes a
    # combination against the estimate's 16 (n_max = 2..0): tight to 50 % there.
    tight = 0.5 if (m == 4 and xla_flags.active()) else 0.6
    assert used > tight * chunk * plan.bytes_per_pose


@pytest.mark.slow
def test_small_budget_gives_the_same_map():
    robot = wj.paper_robot()
    g = wj.tilt_grid(**GRID)
    big = wj.workspace(robot, g, mode="enumerate", n_max=1, progress=False)
    plan = en.enumerate_plan(4, 1, poses=g.size)
    budget = 5 * plan.bytes_per_pose + 1  # 5 poses a chunk, the last one padded
    assert en.enumerate_plan(4, 1, poses=g.size, memory_budget_bytes=budget).chunk == 5
    small = wj.workspace(
        robot, g, mode="enumerate", n_max=1, memory_budget_bytes=budget, progress=False
    )
    for f in ("conventional", "wrapping", "recovered", "admissible", "lam", "n"):
        np.testing.assert_array_equal(getattr(small, f), getattr(big, f), err_msg=f)
    np.testing.assert_allclose(small.margin, big.margin, atol=1e-12, rtol=0)


@pytest.fixture
def no_tracing(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("traced before the check")

    monkeypatch.setattr(en, "_enum_chunk", boom)


def test_budget_too_small_refused_before_tracing(no_tracing):
    robot = wj.paper_robot()
    g = wj.tilt_grid(**GRID)
    with pytest.raises(ValueError, match=r"memory_budget_bytes.*n_max") as e:
        wj.workspace(robot, g, mode="enumerate", n_max=2, memory_budget_bytes=10_000)
    assert "2401" in str(e.value)
    with pytest.raises(ValueError, match="memory_budget_bytes"):
        wj.workspace(robot, g, mode="enumerate", memory_budget_bytes=0)
    with pytest.raises(ValueError, match="memory_budget_bytes"):
        wj.workspace(robot, g, mode="enumerate", memory_budget_bytes=1.5e9)


def test_eight_cables_refused_with_continuation_suggested(no_tracing):
    robot = _ring_robot(8)
    g = wj.tilt_grid([0.0], [0.0])
    with pytest.raises(ValueError, match="8 cables") as e:
        wj.workspace(robot, g, mode="enumerate", n_max=0)
    msg = str(e.value)
    assert "continuation" in msg and "6561" in msg and "lower n_max" not in msg


def test_too_many_revolutions_names_the_largest_n_max(no_tracing):
    robot = _ring_robot(5)
    g = wj.tilt_grid([0.0], [0.0])
    with pytest.raises(ValueError, match=r"n_max: .*n_max <= 1 for 5 cables"):
        wj.workspace(robot, g, mode="enumerate", n_max=3)


def test_cli_memory_budget(capsys):
    argv = ["workspace", "--paper", "--mode", "enumerate", "--a0=0", "--a1=0", "--a2=0"]
    assert main(argv + ["--n-max", "2", "--memory-budget-mb", "0.01"]) == 2
    assert "memory_budget_bytes" in capsys.readouterr().err
    assert main(argv + ["--memory-budget-mb", "64", "--json"]) == 0
