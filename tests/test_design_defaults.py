"""Design defaults and design results (issue 8, items 2 and 3), float64 (see conftest.py).

The robots are the issue's own rig: metres, a = 0.02, base points 0.15 m from the axis,
attachments at 0.22-0.25 m on a link of L = 0.30, with 3, 4, 6 and 8 cables.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from scipy.optimize import linprog

import wrapjax as wj
from wrapjax import design
from wrapjax._src.workspace.sweep import home_state
from wrapjax.cli import main


def rig(m: int, offset: float = 0.6) -> wj.Robot:
    """The issue's rig: m base points on a 0.15 m circle, attachments alternately turned."""
    th = np.arange(m) * 2 * np.pi / m
    P = np.stack([0.15 * np.cos(th), 0.15 * np.sin(th), 0 * th], axis=1)
    rA = th + offset * (-1.0) ** np.arange(m)
    return wj.Robot(0.02, P, rA, np.linspace(0.22, 0.25, m), L=0.30)


def _rot_y(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _home_rule_numpy(robot, R):
    """Free where the straight cable clears the link at R, else wrapped the short way (n = 0).

    Written from the geometry: the base point in the frame {O_i} (link frame turned by rA_i
    and raised by h_i) has polar angle phi and radius rho; the tangent half-angle is
    beta = acos(a / rho); the straight cable is valid for |phi| <= beta; otherwise the cable
    is wrapped with lam = sign(phi) and w = lam phi - beta.
    """
    P, rA, h, a = (np.asarray(x, dtype=np.float64) for x in (robot.P, robot.rA, robot.h, robot.a))
    lam, w = [], []
    for i in range(P.shape[0]):
        p = R.T @ P[i] - np.array([0.0, 0.0, h[i]])
        c, s = np.cos(rA[i]), np.sin(rA[i])
        x, y = c * p[0] + s * p[1], -s * p[0] + c * p[1]
        phi, beta = np.arctan2(y, x), np.arccos(a / np.hypot(x, y))
        if abs(phi) <= beta:
            lam.append(0)
            w.append(0.0)
        else:
            lam.append(int(np.sign(phi)))
            w.append(abs(phi) - beta)
    return np.array(lam), np.array(w)


def _wc_feasible(W: np.ndarray) -> bool:
    """Wrench closure: rank 3 and some T >= 1 with W T = 0 (an LP feasibility problem)."""
    if np.linalg.svd(W, compute_uv=False)[2] <= 1e-9 * np.linalg.norm(W, 2):
        return False
    m = W.shape[1]
    res = linprog(np.zeros(m), A_eq=W, b_eq=np.zeros(3), bounds=[(1.0, None)] * m, method="highs")
    return res.status == 0


def _independent_fraction(robot, R, lam):
    """Closure fraction along R from the explicit state lam at R[0] (rollout + own LP)."""
    state0 = wj.initial_state(robot, R[0], lam)
    _, out = jax.jit(wj.rollout)(robot, jnp.asarray(R), state0)
    W = -np.swapaxes(np.asarray(out.jacobian), -1, -2)
    ok = np.all(np.asarray(out.valid), axis=-1)
    return float(np.mean([bool(v) and _wc_feasible(w) for w, v in zip(W, ok, strict=True)]))


def _run_cli(argv):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(argv)
    assert rc == 0
    return buf.getvalue()


def _cli_error(argv, capsys, match):
    """The CLI refuses `argv` with exit status 2 and an error message matching `match`."""
    capsys.readouterr()
    with contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    assert rc == 2
    err = capsys.readouterr().err
    assert re.search(match, err), err


# --------------------------------------------------------------------------------------------
# Item 2: the target's initial state is derived for the robot, for any number of cables.


@pytest.mark.slow
@pytest.mark.parametrize("m", [4, 6, 8])
def test_cone_target_default_state_is_the_home_rule_for_any_cable_count(m):
    robot = rig(m)
    target = design.cone_target(30.0, robot=robot, count=25)
    assert target.R.shape == (25, 3, 3)
    np.testing.assert_allclose(target.R[0], _rot_y(np.deg2rad(30.0)), atol=1e-15)
    s0 = target.state0(robot)
    lam_np, w_np = _home_rule_numpy(robot, target.R[0])
    np.testing.assert_array_equal(np.asarray(s0.lam), lam_np)
    np.testing.assert_allclose(np.asarray(s0.w), w_np, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(s0.n), 0)
    # The rig is all-free there (so the old (-1, 0, 1, 0) default was an artefact).
    np.testing.assert_array_equal(lam_np, 0)
    if m == 6:  # (one cable count: each compiles its own rollout)
        # "Before" is that of the robot's own (all-free) state, measured independently.
        frac = design.closure_fraction(robot, target)
        assert frac == _independent_fraction(robot, target.R, lam_np)
        assert frac > 0.5


@pytest.mark.compile_budget(120)  # eager calls (one small program per op): the default rule
def test_cone_target_home_rule_where_a_cable_cuts_the_link():
    """A robot whose straight cables cut the link at R[0]: they start wrapped the short way."""
    robot = rig(4, offset=2.0)
    target = design.cone_target(20.0)  # no robot: the same rule, for any m
    s0 = target.state0(robot)
    lam_np, w_np = _home_rule_numpy(robot, target.R[0])
    assert np.count_nonzero(lam_np) >= 2  # the case this test is about
    np.testing.assert_array_equal(np.asarray(s0.lam), lam_np)
    np.testing.assert_allclose(np.asarray(s0.w), w_np, atol=1e-12)
    # workspace's home state at R = I follows the same rule.
    home = home_state(robot)
    lam_I, w_I = _home_rule_numpy(robot, np.eye(3))
    np.testing.assert_array_equal(np.asarray(home.lam), lam_I)
    np.testing.assert_allclose(np.asarray(home.w), w_I, atol=1e-12)
    # ...and so does the target started at R = I.
    flat = design.cone_target(0.0, count=3)
    np.testing.assert_array_equal(np.asarray(flat.state0(robot).lam), lam_I)


@pytest.mark.slow
@pytest.mark.compile_budget(120)  # eager calls (one small program per op): the default rule
def test_cone_target_from_a_given_state_and_explicit_directions():
    robot = rig(6)
    R0 = _rot_y(np.deg2rad(30.0))
    lam = np.array([1, 0, 0, -1, 0, 0])
    state = wj.initial_state(robot, R0, lam)
    target = design.cone_target(30.0, state=state, count=5)
    np.testing.assert_array_equal(target.lam0, lam)
    np.testing.assert_allclose(np.asarray(target.state0(robot).w), np.asarray(state.w), atol=1e-12)
    with pytest.raises(ValueError, match="state"):
        design.cone_target(30.0, state=state, lam0=lam)
    with pytest.raises(ValueError, match="6 cables"):
        design.cone_target(30.0, state=state).state0(rig(8))
    with pytest.raises(ValueError, match="robot"):
        design.cone_target(30.0, robot=rig(8), state=state)
    # The paper task keeps the paper's Table 4 directions explicitly.
    np.testing.assert_array_equal(design.paper_task().target.lam0, [-1, 0, 1, 0])


@pytest.mark.slow
def test_three_cables_refuse_the_closure_objectives():
    robot = rig(3)
    target = design.cone_target(20.0, robot=robot, count=5)
    for objective in (
        design.closure_objective(target),
        design.closure_objective(target, reduce="softmin"),
        design.tension_spread_objective(target),
    ):
        with pytest.raises(ValueError, match="m >= 4 cables, got 3"):
            objective(robot)
        with pytest.raises(ValueError, match="m >= 4 cables, got 3"):
            design.optimize(robot, objective, steps=1, progress=False)
    with pytest.raises(ValueError, match="m >= 4 cables, got 3"):
        design.closure_fraction(robot, target)
    # The winch travel has no such limit.
    travel = design.winch_travel_objective(target)
    assert np.isfinite(float(travel(robot)))


# --------------------------------------------------------------------------------------------
# Item 3: what the design returns.


def test_optimize_returns_the_best_iterate_by_the_measure():
    """A divergent step (sgd on a quadratic with lr > 1): every step is worse than the start."""
    r4 = rig(4)
    robot = wj.Robot(r4.a, r4.P, r4.rA, r4.h)  # no link length: nothing clips the heights
    h_star = np.array([0.23, 0.23, 0.23, 0.23])
    objective = lambda r: jnp.sum((r.h - h_star) ** 2)  # noqa: E731
    seen = {}
    with pytest.warns(UserWarning, match="worse than the start"):
        new, hist = design.optimize(
            robot,
            objective,
            steps=6,
            params=("h",),
            optimizer=optax.sgd(1.5),
            progress=False,
            callback=lambda k, r, v: seen.setdefault(k, np.asarray(r.h)),
        )
    assert hist.objective.shape == (7,)
    assert np.all(np.diff(hist.objective) > 0)  # really diverging
    assert hist.best_step == 0 and hist.final_worse and not hist.improved
    np.testing.assert_array_equal(np.asarray(new.h), np.asarray(robot.h))

    # With a measure, the choice is by the measure: here one that peaks at iterate 3.
    def measure(r):
        return -abs(float(np.asarray(r.h)[0]) - seen[3][0])

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        new, hist = design.optimize(
            robot,
            objective,
            steps=6,
            params=("h",),
            optimizer=optax.sgd(1.5),
            progress=False,
            measure=design.Measure("peak", measure, higher_is_better=True),
        )
    assert hist.best_step == 3 and hist.improved
    np.testing.assert_array_equal(np.asarray(new.h), seen[3])
    assert hist.measure[3] == 0.0 == max(hist.measure)
    assert hist.start_measure == measure(robot)


@pytest.mark.slow
def test_large_learning_rate_keeps_the_best_design(tmp_path):
    """The issue's case: with a large learning rate the last iterate loses all wrench closure."""
    path, out = tmp_path / "rig4.toml", tmp_path / "rig4_opt.toml"
    robot = rig(4)
    wj.save_robot(robot, path)
    argv = ["design", str(path), "--steps", "8", "--lr", "0.2", "--count", "25"]
    with pytest.warns(UserWarning, match="worse than the start"):
        res = json.loads(_run_cli([*argv, "--json", "--out", str(out)]))
    meas = res["measure"]
    assert meas["before"] == 1.0  # the rig serves the whole cone as given
    assert res["final_iterate"]["measure"] < 0.5  # the collapse happened...
    assert res["final_worse_than_start"] is True
    assert meas["after"] == 1.0  # ...but it is not what is returned, printed or written
    loaded = wj.load_robot(out)
    target = design.cone_target(45.0, robot=loaded, count=25)
    assert design.closure_fraction(loaded, target) == meas["after"]
    np.testing.assert_array_equal(np.asarray(loaded.h), res["robot"]["h"])
    with pytest.warns(UserWarning, match="worse than the start"):
        text = _run_cli([*argv, "--no-progress"])
    assert "worse than the start" in text
    assert "optimised design" not in text  # nothing improved on the start


@pytest.mark.slow
def test_default_learning_rate_scales_with_the_robot():
    """The closure objective is invariant under a change of length unit, so are the iterates.

    adam's step is invariant under a scaling of the gradient (up to its eps), so with a
    learning rate proportional to the robot's size the iterates in metres are 0.01 times
    those in centimetres; with a fixed learning rate they would differ by a factor of 100.
    """
    metres = rig(4)
    s = 0.01
    cm = wj.Robot(metres.a / s, np.asarray(metres.P) / s, metres.rA, np.asarray(metres.h) / s, L=30)
    lr_m = design.default_learning_rate(metres)
    assert lr_m == pytest.approx(s * design.default_learning_rate(cm), rel=1e-12)
    runs = []
    for rob in (cm, metres):
        target = design.cone_target(45.0, robot=rob, count=25)
        new, hist = design.optimize(
            rob, design.closure_objective(target), steps=4, progress=False, measure=None
        )
        runs.append((rob, new, hist))
    (r_cm, n_cm, h_cm), (r_m, n_m, h_m) = runs
    np.testing.assert_allclose(h_m.objective, h_cm.objective, rtol=2e-4)
    moved = np.abs(np.asarray(n_m.P) - np.asarray(r_m.P)).max()
    assert moved > 2 * lr_m  # four steps of about lr_m each
    # Same iterates up to 1% of one step (adam's eps = 1e-8 is in gradient units).
    tol = 0.01 * lr_m
    np.testing.assert_allclose(np.asarray(n_m.P), s * np.asarray(n_cm.P), rtol=0, atol=tol)
    np.testing.assert_allclose(np.asarray(n_m.h), s * np.asarray(n_cm.h), rtol=0, atol=tol)


def test_bounds_are_validated(capsys):
    with pytest.raises(ValueError, match=r"P_lo.*P_hi.*axis z"):
        design.Constraints(P_lo=(0.0, 0.0, 1.0), P_hi=(1.0, 1.0, 0.0))
    with pytest.raises(ValueError, match=r"h_lo.*h_hi"):
        design.Constraints(h_lo=0.3, h_hi=0.1)
    with pytest.raises(ValueError, match=r"a_lo.*a_hi"):
        design.Constraints(a_lo=2.0, a_hi=1.0)
    with pytest.raises(ValueError, match="P_lo"):
        design.Constraints(P_lo=(0.0, 0.0), P_hi=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="h_lo"):
        design.Constraints(h_lo=float("nan"))
    robot = rig(4)
    # A height range above the link (L = 0.30) is empty.
    with pytest.raises(ValueError, match=r"h_lo.*L"):
        design.optimize(
            robot, lambda r: jnp.sum(r.h), steps=1, constraints=design.Constraints(h_lo=0.4)
        )
    argv = ["design", "--paper", "--json", "--steps", "1"]
    _cli_error([*argv, "--h-range", "30", "5"], capsys, r"--h-range: LO = 30 > HI = 5")
    _cli_error([*argv, "--p-box", "1", "0", "0", "0", "1", "1"], capsys, r"--p-box: XLO = 1 > XHI")
    with pytest.raises(ValueError, match=r"h_range: lo > hi"):
        design.design_task(robot, h_range=(0.3, 0.1))
    with pytest.raises(ValueError, match=r"P_box: lo > hi on axis y"):
        design.design_task(robot, P_box=((0, 1, 0), (1, 0, 1)))


def test_library_defaults_of_a_user_robot():
    robot = rig(4)
    P = np.asarray(robot.P)
    box = design.default_constraints(robot)
    grow = 0.15 * 0.15  # 15% of the largest |P| coordinate (0.15 m)
    np.testing.assert_allclose(box.P_lo, P.min(axis=0) - grow)
    np.testing.assert_allclose(box.P_hi, P.max(axis=0) + grow)
    assert (box.h_lo, box.h_hi) == (0.0, 0.30)
    free = wj.Robot(robot.a, robot.P, robot.rA, robot.h)
    np.testing.assert_allclose(design.default_constraints(free).h_hi, 1.5 * 0.25)
    assert design.default_learning_rate(robot) == pytest.approx(0.005 * 0.15)


@pytest.mark.slow
def test_before_is_the_robot_as_given(tmp_path):
    """A start outside the box: 'before' is measured on it, not on its projection."""
    robot = rig(4)
    target = design.cone_target(45.0, robot=robot, count=25)
    objective = design.closure_objective(target)
    box = design.Constraints(h_lo=0.0, h_hi=0.2)  # below every attachment (0.22 - 0.25)
    with pytest.warns(UserWarning, match="outside the constraints"):
        new, hist = design.optimize(robot, objective, steps=2, constraints=box, progress=False)
    given = float(jax.jit(objective)(robot))
    projected = float(jax.jit(objective)(box.project(robot)))
    assert abs(given - projected) > 1e-6  # the case this test is about
    assert hist.start_objective == pytest.approx(given, rel=1e-12)
    assert hist.objective[0] == pytest.approx(projected, rel=1e-12)
    assert hist.start_measure == design.closure_fraction(robot, target)
    # The CLI's 'before' is that of the robot in the file.
    path = tmp_path / "rig4.toml"
    wj.save_robot(robot, path)
    with pytest.warns(UserWarning, match="outside the constraints"):
        res = json.loads(
            _run_cli(
                [
                    "design",
                    str(path),
                    "--json",
                    "--steps",
                    "2",
                    "--h-range",
                    "0",
                    "0.2",
                    "--count",
                    "25",
                ]
            )
        )
    assert res["objective"][0] == pytest.approx(given, rel=1e-12)
    assert res["measure"]["before"] == hist.start_measure


def test_three_cables_in_the_cli(tmp_path, capsys):
    path = tmp_path / "rig3.toml"
    wj.save_robot(rig(3), path)
    _cli_error(["design", str(path), "--json", "--steps", "1"], capsys, "m >= 4 cables, got 3")
    with pytest.raises(ValueError, match="m >= 4 cables, got 3"):
        design.design_task(rig(3), objective="spread")
    res = json.loads(
        _run_cli(["design", str(path), "--json", "--steps", "2", "--objective", "travel"])
    )
    assert res["measure"]["name"] == "winch_travel"
    assert res["measure"]["after"] <= res["measure"]["before"]
