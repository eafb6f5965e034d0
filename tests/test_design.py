"""Design objectives and the optax optimiser (`wrapjax.design`), float64 (see conftest.py)."""

from __future__ import annotations

import contextlib
import io
import json

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import wrapjax as wj
from wrapjax import design
from wrapjax._src.design.objectives import _target_rollout_jit, _wc_lp, _wc_lp_batch, _wc_null
from wrapjax._src.paper import PAPER_LAM0
from wrapjax.cli import main

FIELDS = ("a", "P", "rA", "h")


def _perturbed(robot, seed, scale=1.0):
    rng = np.random.default_rng(seed)
    return wj.Robot(
        a=float(robot.a) * (1 + 0.1 * scale * rng.uniform(-1, 1)),
        P=np.asarray(robot.P) + 3.0 * scale * rng.normal(size=(robot.m, 3)),
        rA=np.asarray(robot.rA) + 0.1 * scale * rng.normal(size=robot.m),
        h=np.asarray(robot.h) + 2.0 * scale * rng.normal(size=robot.m),
    )


def _axpy(robot, t, v):
    return jax.tree_util.tree_map(lambda x, d: x + t * d, robot, v)


def _states(robot, target):
    out = _target_rollout_jit(robot, target)
    return np.asarray(out.lam), np.asarray(out.n)


@pytest.fixture(scope="module")
def cone():
    # The paper's Table 4 directions (cables 1 and 3 wrapped), so wrapped branches are tested.
    return design.cone_target(45.0, count=25, lam0=PAPER_LAM0)


@pytest.mark.slow
def test_gradients_match_central_differences(cone):
    """Reverse-mode gradient of every objective vs central differences, at several designs."""
    rollout_objectives = [
        design.closure_objective(cone),
        design.closure_objective(cone, reduce="softmin"),
        design.tension_spread_objective(cone),
        design.winch_travel_objective(cone),
    ]
    penalties = [
        design.box_penalty(lo=(-38.0, -38.0, -1.0), hi=(38.0, 38.0, 1.0)),
        design.height_penalty(15.0, 22.0),
    ]
    combined = design.weighted_sum(
        [(1.0, rollout_objectives[0]), (0.01, rollout_objectives[3]), (2.0, penalties[0])]
    )

    def values(robot):
        # One rollout for all (compiles once): each objective's own smooth part.
        out = design.target_rollout(robot, cone)
        vals = [f.from_rollout(robot, out) for f in rollout_objectives]
        vals += [f(robot) for f in penalties]
        return jnp.stack([*vals, combined(robot)])

    def weighted(robot, c):
        vals = values(robot)
        return jnp.dot(c, vals), vals

    # The gradient of objective k is that of c . values with c = e_k: one compiled function.
    vgrad = jax.jit(jax.value_and_grad(weighted, has_aux=True))
    k_all = len(rollout_objectives) + len(penalties) + 1
    eye = jnp.eye(k_all)
    base = wj.paper_robot()
    designs = [base, _perturbed(base, 1), _perturbed(base, 2, scale=2.0)]
    rng = np.random.default_rng(0)
    eps = 1e-6
    for robot in designs:
        grads = []
        for k in range(k_all):
            (_, val), g = vgrad(robot, eye[k])
            grads.append(g)
        v = np.asarray(val)
        assert np.all(np.isfinite(v))
        np.testing.assert_allclose(v[-1], v[0] + 0.01 * v[3] + 2.0 * v[4], rtol=1e-12)
        for _ in range(2):
            d = jax.tree_util.tree_map(lambda x: jnp.asarray(rng.normal(size=np.shape(x))), robot)
            rp, rm = _axpy(robot, eps, d), _axpy(robot, -eps, d)
            # Central differences are only meaningful on one smooth branch.
            sp, sm = _states(rp, cone), _states(rm, cone)
            assert all(np.array_equal(x, y) for x, y in zip(sp, sm, strict=True))
            fd = np.asarray(vgrad(rp, eye[0])[0][1]) - np.asarray(vgrad(rm, eye[0])[0][1])
            fd = fd / (2 * eps)
            ad = [sum(float(jnp.sum(getattr(g, f) * getattr(d, f))) for f in FIELDS) for g in grads]
            np.testing.assert_allclose(ad, fd, rtol=2e-5, atol=1e-7)


def test_margin_sign_is_exact_wrench_closure_for_four_cables():
    """For m = 4, pose_margin's tension part > 0 <=> the exact test; null vector == LP."""
    rng = np.random.default_rng(3)
    Ws = rng.normal(size=(60, 3, 4))
    Ws[:20] = np.abs(Ws[:20]) * np.array([1, 1, 1, -1])  # some that are surely not WC
    exact_null = np.array([_wc_null(W, 0.0) for W in Ws])
    exact_lp = np.array([_wc_lp(W, 0.0) for W in Ws])
    np.testing.assert_array_equal(exact_null, exact_lp)
    assert 5 < exact_null.sum() < 55
    tension = jax.jit(
        jax.vmap(lambda W: design.pose_margin(W, temperature=1e-4, tension_temperature=1e-4))
    )
    q = np.asarray(tension(jnp.asarray(Ws)))
    np.testing.assert_array_equal(q > 0, exact_null)
    five = rng.normal(size=(3, 5))
    assert _wc_lp(five, 0.0) in (True, False)


def test_optimizer_reaches_the_symmetric_optimum():
    """Tension spread at one pose of a 180-deg-symmetric robot: optimum = equal heights."""
    th = np.arange(4) * np.pi / 2
    P = 39.0 * np.stack([np.cos(th), np.sin(th), 0 * th], axis=1)
    rA = th + 0.5 * np.array([1, -1, 1, -1])
    robot = wj.Robot(1.0, P, rA, [20.0, 18.0, 23.0, 21.0])
    target = design.Target(R=np.eye(3)[None], lam0=np.zeros(4, int), n0=None)
    objective = design.tension_spread_objective(target)
    new, hist = design.optimize(
        robot, objective, steps=250, params=("h",), optimizer=optax.adam(0.1), progress=False
    )
    assert hist.objective.shape == (251,)
    assert hist.objective[-1] < 1e-9 < hist.objective[0]
    assert np.ptp(np.asarray(new.h)) < 1e-3
    np.testing.assert_array_equal(np.asarray(new.P), P)  # not a design variable
    np.testing.assert_array_equal(np.asarray(new.rA), rA)


def test_constraints_hold_at_every_step():
    task = design.paper_task()
    box = task.constraints
    seen = []

    def check(k, rob, val):
        seen.append(k)
        assert box.violation(rob) == 0.0
        P = np.asarray(rob.P)
        assert np.all(P >= np.array(box.P_lo)) and np.all(P <= np.array(box.P_hi))
        assert np.all((np.asarray(rob.h) >= box.h_lo) & (np.asarray(rob.h) <= box.h_hi))
        np.testing.assert_array_equal(np.asarray(rob.rA), np.asarray(task.robot.rA))
        np.testing.assert_array_equal(np.asarray(rob.a), np.asarray(task.robot.a))

    # A separable quadratic pulled towards points outside the box: the constrained optimum is
    # the clipped point, reached through iterates that all lie in the box.
    P_far = np.array([[60.0, 5.0, -20.0], [0.0, 70.0, 4.0], [-80.0, -3.0, 30.0], [1.0, -50.0, 5.0]])
    h_far = np.array([2.0, 50.0, 20.0, 40.0])

    def pull(rob):
        return jnp.sum((rob.P - P_far) ** 2) + jnp.sum((rob.h - h_far) ** 2)

    new, hist = design.optimize(
        task.robot,
        pull,
        steps=300,
        constraints=box,
        optimizer=optax.adam(1.0),
        progress=False,
        callback=check,
    )
    assert seen == list(range(1, 301))
    assert np.all(np.diff(hist.objective[-50:]) <= 1e-9)
    np.testing.assert_allclose(np.asarray(new.P), np.clip(P_far, box.P_lo, box.P_hi), atol=1e-3)
    np.testing.assert_allclose(np.asarray(new.h), np.clip(h_far, box.h_lo, box.h_hi), atol=1e-3)
    with pytest.raises(ValueError, match="params"):
        design.optimize(task.robot, pull, steps=1, params=("L",))
    with pytest.raises(ValueError, match="steps"):
        design.optimize(task.robot, pull, steps=-1)


def test_link_length_bounds_heights():
    base = wj.paper_robot()
    robot = wj.Robot(base.a, base.P, base.rA, base.h, L=30.0)
    new, _ = design.optimize(
        robot, lambda r: -jnp.sum(r.h), steps=50, optimizer=optax.sgd(1.0), progress=False
    )
    np.testing.assert_allclose(np.asarray(new.h), 30.0)


@pytest.mark.slow
def test_cli_paper_json_improves_and_round_trips(tmp_path):
    out_path = tmp_path / "robot_opt.toml"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["design", "--paper", "--steps", "60", "--json", "--out", str(out_path)])
    assert rc == 0
    res = json.loads(buf.getvalue())
    before, after = res["objective"]
    assert after < before
    meas = res["measure"]
    assert meas["name"] == "wrench_closure_fraction"
    assert meas["after"] > meas["before"]
    loaded = wj.load_robot(out_path)
    np.testing.assert_allclose(np.asarray(loaded.P), np.asarray(res["robot"]["P"]), rtol=0, atol=0)
    np.testing.assert_allclose(np.asarray(loaded.h), np.asarray(res["robot"]["h"]), rtol=0, atol=0)
    init = wj.load_initial(out_path)
    np.testing.assert_array_equal(init["lam"], [-1, 0, 1, 0])
    # The written robot, reloaded, gives the same exact measure.
    task = design.paper_task()
    assert design.closure_fraction(loaded, task.target) == meas["after"]
    # ...and can be optimised again from the file (a user robot, short run).
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(
            ["design", str(out_path), "--steps", "2", "--objective", "travel", "--no-progress"]
        )
    assert rc == 0
    assert "wrench-closure fraction" in buf.getvalue()


def test_batched_wrench_closure_lp_matches_one_lp_per_pose():
    """The separable LP over all poses (m != 4) gives each pose's own answer."""
    from scipy.optimize import linprog

    rng = np.random.default_rng(7)
    for m in (5, 6, 8):
        Ws = rng.normal(size=(40, 3, m))
        Ws[:12] = np.abs(Ws[:12])  # all columns in one orthant: surely not WC
        batch = _wc_lp_batch(Ws, 1e-9)
        one = np.array([_wc_lp(W, 1e-9) for W in Ws])
        # Independent formulation: feasibility of W T = 0, T >= 1.
        feas = np.array(
            [
                linprog(np.zeros(m), A_eq=W, b_eq=np.zeros(3), bounds=[(1, None)] * m).status == 0
                for W in Ws
            ]
        )
        np.testing.assert_array_equal(batch, one)
        np.testing.assert_array_equal(batch, feas)
        assert not batch[:12].any() and 3 < batch.sum() < 40
