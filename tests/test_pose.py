"""Pose from measured cable lengths (issue 10): round trips through `rollout`, noise against the
reported covariance, unreachable lengths, the start-up state, gradients, bad input, CLI.

Expected values come from the forward model (`rollout` / `pose_kinematics`, a separate module:
the estimator is its inverse), from central finite differences, from chi-square statistics,
or from the geometry worked out by hand (the Table 4 mirror states).
"""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import wrapjax as wj
from wrapjax._src import pose

TWO_PI = 2 * math.pi
# Jitted once per shape (eager rollouts run op by op and cost seconds each).
_rollout = jax.jit(wj.rollout, static_argnames=("substeps",))
_pose = jax.jit(pose.pose_from_lengths, static_argnames=("transitions",))
_kin = jax.jit(wj.pose_kinematics)
# Batched (vmapped) rollout and track, jitted once: the round trip fixture and the float32
# test share their compilations.
_rollout_b = jax.jit(jax.vmap(wj.rollout))
_track_b = jax.jit(jax.vmap(pose.track))


def _rotvec_np(R):
    """Rotation vector of R (..., 3, 3) in NumPy (angles well below pi)."""
    R = np.asarray(R)
    c = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    th = np.arccos(c)
    v = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    f = np.where(th < 1e-6, 0.5, th / (2 * np.sin(np.maximum(th, 1e-300))))
    return f[..., None] * v


def _expm_np(v):
    th = np.linalg.norm(v)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K


def _rz(a):
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def _ry(a):
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _plain(robot):
    """The same robot without name/units (so that robots stack into one pytree)."""
    return wj.Robot(a=robot.a, P=robot.P, rA=robot.rA, h=robot.h)


def _random_case(seed, T):
    """A 4-cable robot and a trajectory whose spin about the link axis winds cables many turns."""
    rng = np.random.default_rng(seed)
    m = 4
    az = rng.uniform(0, TWO_PI, m)
    el = rng.uniform(-0.3, 0.3, m)
    r = rng.uniform(20, 40, m)
    P = np.stack([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)], -1) * r[:, None]
    a = rng.uniform(0.8, 1.5)
    robot = wj.Robot(a=a, P=P, rA=rng.uniform(0, TWO_PI, m), h=rng.uniform(5, 25, m))
    s = np.linspace(0, 1, T)
    turns = rng.choice([-1, 1]) * rng.uniform(2.5, 3.5)
    psi = 0.8 * np.sin(2 * np.pi * s * rng.uniform(0.5, 1.5))
    tilt = np.deg2rad(25) * np.sin(np.pi * s) ** 2
    spin = TWO_PI * turns * s
    R = np.stack([_rz(p) @ _ry(t) @ _rz(q) for p, t, q in zip(psi, tilt, spin, strict=True)])
    lam = np.where(rng.random(m) < 0.5, 1, -1)
    s0 = wj.initial_state(robot, R[0], lam, n=rng.integers(0, 2, m))
    return robot, R, s0


def _stack(trees):
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *trees)


@pytest.fixture(scope="module")
def round_trip():
    """Both paper trajectories and three random multi-turn cases, tracked in one vmapped call."""
    T = 1081
    paper = _plain(wj.paper_robot())
    _, Rz = wj.paper_trajectory("z", step_deg=0.5)  # 0..540 deg: 1081 samples
    _, Rt = wj.paper_trajectory("tilted", step_deg=0.25)  # 0..270 deg: 1081 samples
    cases = [
        (paper, np.asarray(Rz), wj.paper_initial_state(paper)),
        (paper, np.asarray(Rt), wj.paper_initial_state(paper, R0=Rt[0])),
    ]
    cases += [_random_case(seed, T) for seed in (3, 7, 12)]
    robots = _stack([c[0] for c in cases])
    R = jnp.asarray(np.stack([c[1] for c in cases]))
    s0 = _stack([c[2] for c in cases])
    _, ro = _rollout_b(robots, R, s0)
    _, tr = _track_b(robots, ro.length, s0, R[:, 0])
    return R, ro, tr, robots, s0


def test_track_round_trip_recovers_rotations_and_wrap_states(round_trip):
    R, ro, tr, *_ = round_trip
    assert np.asarray(ro.valid).all()  # the cases stay inside the model
    err = np.linalg.norm(_rotvec_np(np.einsum("btji,btjk->btik", R, tr.R)), axis=-1)
    assert err.max() < 1e-10, err.max(axis=1)
    np.testing.assert_array_equal(tr.lam, ro.lam)
    np.testing.assert_array_equal(tr.n, ro.n)
    np.testing.assert_allclose(tr.wrap_angle, ro.wrap_angle, atol=1e-9)
    assert np.asarray(tr.converged).all() and np.asarray(tr.valid).all()
    assert not np.asarray(tr.ambiguous).any()
    assert float(np.max(tr.residual)) < 1e-10
    # The cases exercise what they claim: multi-turn wraps, entries and releases, both ways.
    n = np.asarray(ro.n)
    assert n[2:].max() >= 2
    lam = np.asarray(ro.lam)
    changes = np.abs(np.diff(lam, axis=1)).sum()
    assert changes >= 10
    assert (lam == 1).any() and (lam == -1).any() and (lam == 0).any()
    # Paper trajectory 1 by hand (model.md section 6): cables 1 and 3 start wrapped, 2 and 4 free.
    np.testing.assert_array_equal(tr.lam[0, 0], [-1, 0, 1, 0])


def test_track_condition_matches_numpy_and_warm_start_is_exact_on_a_uniform_turn(round_trip):
    """The condition number track reports (computed without an eigendecomposition) against
    NumPy's SVD of the forward model's Jacobian; on paper trajectory 1 (a uniform turn about
    z) the constant-velocity warm start is exact, so hardly any sample needs a step."""
    R, ro, tr, *_ = round_trip
    J = np.asarray(ro.jacobian)  # (5, T, 4, 3), at the true poses (= the estimates to 1e-10)
    cond = np.linalg.cond(J)
    assert cond.min() > 5 and cond.max() > 50  # a range of conditions is covered
    np.testing.assert_allclose(tr.condition, cond, rtol=1e-7)
    it = np.asarray(tr.iterations)
    assert (it[0, 2:] == 0).mean() > 0.95, np.bincount(it[0])
    assert it.max() <= 4, np.bincount(it.ravel())


def _rotation_angle_np(A, B):
    """Angle (rad) of A B^T for (..., 3, 3) rotations, in float64 (atan2: accurate when small)."""
    D = np.einsum("...ij,...kj->...ik", np.asarray(A, np.float64), np.asarray(B, np.float64))
    v = np.stack(
        [D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0], D[..., 1, 0] - D[..., 0, 1]], -1
    )
    return np.arctan2(0.5 * np.linalg.norm(v, axis=-1), 0.5 * (np.trace(D, axis1=-2, axis2=-1) - 1))


@pytest.mark.slow
def test_track_float32_within_the_rounding_error_amplified_by_the_condition(round_trip):
    """float32 against float64 on the same float32 lengths (the round trip cases). A length
    error dL moves the least-squares rotation by up to |dL| / s_min, s_min = s_max / condition
    the Jacobian's smallest singular value, so float32 round-off (eps relative, in the
    lengths and in the model evaluated by the solver) allows an error of order
    eps max(L) condition / s_max. The error is mostly spin about the link axis, the weakly
    observable direction. A solver that stops before the weak direction converges (a fixed
    damping in it: the 2.6e-4 rad seen before) exceeds the bound by an order of magnitude."""
    R, ro, tr64, robots, s0 = round_trip
    L32 = np.asarray(ro.length, np.float32)
    # float64 on the float32-rounded lengths: the reference (the data's own error apart).
    _, ref = _track_b(robots, jnp.asarray(L32, jnp.float64), s0, R[:, 0])
    f32 = jnp.float32
    robots32 = jax.tree_util.tree_map(lambda x: jnp.asarray(x, f32), robots)
    s0_32 = s0._replace(w=jnp.asarray(s0.w, f32))
    _, t32 = jax.jit(jax.vmap(pose.track))(
        robots32, jnp.asarray(L32), s0_32, jnp.asarray(R[:, 0], f32)
    )
    assert np.asarray(t32.converged).all() and np.asarray(t32.valid).all()
    np.testing.assert_array_equal(t32.lam, ref.lam)
    np.testing.assert_array_equal(t32.n, ref.n)
    err = _rotation_angle_np(t32.R, ref.R)
    s_max = np.linalg.norm(np.asarray(ro.jacobian), ord=2, axis=(-2, -1))
    bound = np.finfo(np.float32).eps * L32.max(-1) * np.asarray(ref.condition) / s_max
    ratio = err / bound
    assert ratio.max() < 8.0, (ratio.max(), np.unravel_index(ratio.argmax(), ratio.shape))
    assert err.max() > 1e-7  # float32 was really used
    np.testing.assert_allclose(t32.condition, ref.condition, rtol=1e-2)


@pytest.fixture(scope="module")
def noisy():
    """2000 noisy length samples of the paper robot along trajectory 1 (200 poses x 10 draws)
    and four impossible ones, solved by one vmapped `pose_from_lengths`."""
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state()
    _, R = wj.paper_trajectory("z", step_deg=2.7)
    _, ro = _rollout(robot, R, s0)
    sigma = 1e-3  # cm
    rng = np.random.default_rng(0)
    reps = 10
    L_true = np.repeat(np.asarray(ro.length), reps, axis=0)
    L = L_true + sigma * rng.normal(size=L_true.shape)
    idx = np.repeat(np.arange(len(R)), reps)
    L_true_0 = np.asarray(ro.length[0])
    bad = np.stack(
        [
            0.5 * L_true_0,  # far too short for any pose
            3.0 * L_true_0,  # far too long
            L_true_0 + np.array([0.0, 10.0, 0.0, 0.0]),  # one cable inconsistent
            np.full(4, 1e-3),  # absurdly short
        ]
    )
    L_all = np.concatenate([L, bad])
    idx_all = np.concatenate([idx, np.zeros(len(bad), int)])
    states = jax.tree_util.tree_map(
        lambda x: x[idx_all], wj.WrapState(ro.lam, ro.n, ro.wrap_angle, ro.valid)
    )
    R_all = jnp.asarray(np.asarray(R)[idx_all])

    def one(Lm, st, Rg):
        return pose.pose_from_lengths(robot, Lm, st, Rg, transitions=False, length_std=sigma)

    est = jax.jit(jax.vmap(one))(jnp.asarray(L_all), states, R_all)
    est = jax.tree_util.tree_map(np.asarray, est)
    n = len(L)
    good = jax.tree_util.tree_map(lambda x: x[:n], est)
    badest = jax.tree_util.tree_map(lambda x: x[n:], est)
    return robot, sigma, np.asarray(R)[idx], good, badest


@pytest.mark.slow
def test_noise_matches_reported_covariance(noisy):
    robot, sigma, R_true, est, _ = noisy
    assert est.converged.all()
    e = _rotvec_np(np.einsum("tij,tkj->tik", est.R, R_true))  # R_est R_true^T, world frame
    chi2 = np.einsum("ti,tij,tj->t", e, np.linalg.inv(est.covariance), e)
    # chi2 ~ chi-square(3): mean 3 (std of the mean sqrt(6/2000) = 0.055); 5% above 7.815.
    assert abs(chi2.mean() - 3.0) < 0.25, chi2.mean()
    frac = np.mean(chi2 > stats.chi2.ppf(0.95, 3))
    assert 0.035 < frac < 0.065, frac
    # Residual statistics: m - 3 = 1 degree of freedom, sum(errors^2) / sigma^2 ~ chi-square(1).
    r2 = (est.errors**2).sum(axis=1) / sigma**2
    assert abs(r2.mean() - 1.0) < 0.12, r2.mean()
    # Independent covariance at one estimate: central differences of the forward model.
    t = 5
    Rt = est.R[t]

    def lengths(d):
        return np.asarray(_kin(robot, _expm_np(d) @ Rt, est.lam[t], est.w[t]).length)

    h = 1e-6
    J = np.stack([(lengths(h * ek) - lengths(-h * ek)) / (2 * h) for ek in np.eye(3)], axis=1)
    np.testing.assert_allclose(est.covariance[t], sigma**2 * np.linalg.inv(J.T @ J), rtol=1e-6)
    np.testing.assert_allclose(est.condition[t], np.linalg.cond(J), rtol=1e-6)


@pytest.mark.slow
def test_unreachable_lengths_not_converged_and_finite(noisy):
    *_, bad = noisy
    assert not bad.converged.any()
    assert (bad.residual > 1.0).all(), bad.residual  # cm: far above the 1e-3 cm noise
    for f in bad._fields:
        v = getattr(bad, f)
        if v.dtype.kind == "f" and f != "condition":
            assert np.isfinite(v).all(), f
    assert not np.isnan(bad.condition).any()


def test_spin_about_the_link_axis_is_barely_observable_while_cables_are_straight():
    """Base points straight out along each attachment direction (phi = 0, z = 0 in {O_i}):
    straight cables are radial, so turning the link about its axis changes no length to first
    order (the Jacobian's spin column vanishes, condition ~ infinite). Wrapped by 2 pi - beta
    the same cables leave tangentially and the spin is observable."""
    rA = np.array([0.0, 1.7, 3.3, 4.6])
    h = np.array([5.0, 10.0, 15.0, 20.0])
    P = np.stack([30 * np.cos(rA), 30 * np.sin(rA), h], -1)
    robot = wj.Robot(a=1.0, P=P, rA=rA, h=h)
    cond = {}
    for name, lam in (("straight", [0, 0, 0, 0]), ("wrapped", [1, -1, 1, -1])):
        st = wj.initial_state(robot, np.eye(3), lam)
        kin = _kin(robot, np.eye(3), st.lam, st.w)
        est = _pose(robot, kin.length, st, np.eye(3), transitions=False)
        assert bool(est.converged)
        assert np.isfinite(est.covariance).all() and np.isfinite(est.R).all()
        cond[name] = float(est.condition)
        J = np.asarray(kin.jacobian)
        if name == "wrapped":
            np.testing.assert_allclose(cond[name], np.linalg.cond(J), rtol=1e-8)
        else:
            assert np.abs(J[:, 2]).max() < 1e-12  # no length changes with the spin
    assert cond["straight"] > 1e7 and cond["wrapped"] < 100, cond


@pytest.mark.slow
def test_identify_state_table4_lists_the_mirror_states_and_a_link_turn_separates_them():
    """At Table 4 (R = I) cables 1 and 3 see their base points straight along A_i (phi = 0),
    so wrapping them by 2 pi - beta either way round gives the same lengths (model.md section 3:
    (phi - beta) mod 2 pi = (-(phi + beta)) mod 2 pi at phi = 0): four states fit exactly.
    A turn about the link axis moves every phi by the same angle, lengthening the cables wrapped
    one way and shortening the others, and so separates them."""
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state()
    L0 = _kin(robot, np.eye(3), s0.lam, s0.w).length
    res = pose.identify_state(robot, L0)
    assert res.indistinguishable == 4, res.statement
    fit = res.candidates[:4]
    got = sorted(tuple(c.lam) for c in fit)
    assert got == sorted((l1, 0, l3, 0) for l1 in (-1, 1) for l3 in (-1, 1))
    for c in fit:
        np.testing.assert_array_equal(c.n, [0, 0, 0, 0])
        assert np.linalg.norm(_rotvec_np(c.R)) < 1e-8
    assert all(not c.fits for c in res.candidates[4:])
    assert res.candidates[4].residual > 1e-3
    motion = pose.separating_motion(robot, res)
    assert "link axis" in motion.name
    assert motion.separation > 0.01  # cm
    _, after = _rollout(robot, np.stack([np.eye(3), motion.R_delta]), s0, substeps=20)
    k, rms = pose.resolve_state(robot, fit, motion, after.length[1])
    np.testing.assert_array_equal(fit[k].lam, [-1, 0, 1, 0])
    assert rms[k] < 1e-9 and np.sort(rms)[1] > 0.01


@pytest.mark.slow
def test_identify_state_generic_pose_is_unique():
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state()
    R = np.stack([np.eye(3), _rz(0.35) @ _ry(0.2)])
    _, out = _rollout(robot, R, s0, substeps=20)
    res = pose.identify_state(robot, out.length[1])
    assert res.indistinguishable == 1, res.statement
    best = res.candidates[0]
    np.testing.assert_array_equal(best.lam, out.lam[1])
    np.testing.assert_array_equal(best.n, out.n[1])
    assert np.linalg.norm(_rotvec_np(best.R @ R[1].T)) < 1e-9


@pytest.mark.slow
def test_gradients_match_central_differences():
    """d R / d lengths and d R / d (P, rA, h, a) through the implicit function theorem, at a
    noisy (non-zero residual) sample, against central differences of re-solved poses."""
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state()
    R0 = _rz(0.3) @ _ry(0.15)
    _, out = _rollout(robot, np.stack([np.eye(3), R0]), s0, substeps=20)
    st = wj.WrapState(out.lam[1], out.n[1], out.wrap_angle[1], out.valid[1])
    L = np.asarray(out.length[1]) + np.array([0.02, -0.01, 0.015, -0.02])
    c = np.array([0.3, -0.7, 0.5])

    def f(Lm, rob):
        est = pose.pose_from_lengths(rob, Lm, st, R0, transitions=False)
        return jnp.dot(jnp.asarray(c), pose.log_so3(est.R @ jnp.asarray(R0).T))

    gL, gR = jax.jit(jax.grad(f, argnums=(0, 1)))(jnp.asarray(L), robot)
    # All finite-difference points in one vmapped call.
    h = 1e-5
    pts_L, pts_rob, labels = [], [], []
    for name in ("L", "P", "rA", "h", "a"):
        base = L if name == "L" else np.asarray(getattr(robot, name))
        for idx in np.ndindex(base.shape):
            for sign in (1, -1):
                v = base.copy()
                v[idx] += sign * h
                Lm = v if name == "L" else L
                kw = {k: np.asarray(getattr(robot, k)) for k in ("a", "P", "rA", "h")}
                if name != "L":
                    kw[name] = v
                pts_L.append(Lm)
                pts_rob.append(wj.Robot(**kw, name="paper", units="cm"))
            labels.append((name, idx))
    vals = jax.jit(jax.vmap(f))(jnp.asarray(np.stack(pts_L)), _stack(pts_rob))
    fd = (np.asarray(vals[0::2]) - np.asarray(vals[1::2])) / (2 * h)
    ad = []
    for name, idx in labels:
        g = gL if name == "L" else getattr(gR, name)
        ad.append(float(np.asarray(g)[idx]))
    np.testing.assert_allclose(ad, fd, rtol=1e-5, atol=1e-7)
    assert np.abs(fd).max() > 1e-3  # not trivially zero


@pytest.mark.slow
def test_track_gradients_match_central_differences():
    """d (estimates) / d (lengths, a) through track's scan (implicit function theorem per
    sample, no gradient through the warm start), at noisy lengths, against central
    differences of re-tracked sequences."""
    robot = _plain(wj.paper_robot())
    s0 = wj.paper_initial_state(robot)
    R = np.stack([_rz(0.02 * k) @ _ry(0.01 * k * k) for k in range(4)])
    _, out = _rollout(robot, R, s0)
    rng = np.random.default_rng(5)
    L = np.asarray(out.length) + 0.01 * rng.normal(size=(4, 4))
    c = jnp.asarray(rng.normal(size=(4, 3)))

    def f(Lm, rob):
        est = pose.track(rob, Lm, s0, R[0])[1]
        return jnp.sum(c * pose.log_so3(est.R @ jnp.swapaxes(jnp.asarray(R), 1, 2))) + jnp.sum(
            est.residual
        )

    gL, g_rob = jax.jit(jax.grad(f, argnums=(0, 1)))(jnp.asarray(L), robot)
    h = 1e-6
    a = float(robot.a)
    pts_L, pts_rob = [], []
    for idx in np.ndindex(L.shape):
        for sign in (1, -1):
            v = L.copy()
            v[idx] += sign * h
            pts_L.append(v)
            pts_rob.append(robot)
    for sign in (1, -1):
        pts_L.append(L)
        pts_rob.append(wj.Robot(a=a + sign * h, P=robot.P, rA=robot.rA, h=robot.h))
    vals = np.asarray(jax.jit(jax.vmap(f))(jnp.asarray(np.stack(pts_L)), _stack(pts_rob)))
    fd = (vals[0::2] - vals[1::2]) / (2 * h)
    ad = np.concatenate([np.asarray(gL).ravel(), [float(g_rob.a)]])
    np.testing.assert_allclose(ad, fd, rtol=1e-5, atol=1e-7)
    assert np.abs(fd).max() > 1e-2


def _bad(fn, key, text):
    with pytest.raises(pose.PoseInputError) as exc:
        fn()
    assert exc.value.key == key
    assert text in str(exc.value)
    return exc.value


def test_bad_input_refused_with_named_errors():
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state()
    L = np.asarray(_kin(robot, np.eye(3), s0.lam, s0.w).length)
    I3 = np.eye(3)
    pfl = pose.pose_from_lengths
    _bad(lambda: pfl(robot, L[:3], s0, I3), "lengths", "expected shape (m,) with m = 4")
    e = _bad(lambda: pfl(robot, L * [1, 1, -1, 1], s0, I3), "lengths", "cable 3")
    assert e.cable == 2 and "> 0" in str(e)
    _bad(
        lambda: pfl(robot, L * [1, np.nan, 1, 1], s0, I3), "lengths", "non-finite length (cable 2)"
    )
    _bad(lambda: pfl(robot, L, s0, 2 * I3), "R_guess", "not a proper rotation")
    _bad(lambda: pfl(robot, L, s0, I3[:2]), "R_guess", "expected shape (3, 3)")
    short = s0._replace(lam=s0.lam[:3])
    _bad(lambda: pfl(robot, L, short, I3), "state", "state.lam: expected shape (4,)")
    _bad(lambda: pfl(robot, L, s0, I3, iterations=0), "iterations", ">= 1")
    _bad(lambda: pfl(robot, L, s0, I3, length_std=-1.0), "length_std", ">= 0")
    _bad(lambda: pfl("robot", L, s0, I3), "robot", "wrapjax.Robot")
    Ls = np.stack([L, L])
    _bad(lambda: pose.track(robot, L, s0, I3), "L", "expected shape (T, m)")
    e = _bad(lambda: pose.track(robot, Ls * [[1, 1, 1, 1], [1, 1, 1, 0]], s0, I3), "L", "sample 1")
    assert "cable 4" in str(e)
    _bad(lambda: pose.track(robot, Ls, s0, I3[None]), "R0", "expected shape (3, 3)")
    _bad(lambda: pose.identify_state(robot, L, n_max=-1), "n_max", ">= 0")
    _bad(lambda: pose.identify_state(robot, L, starts=I3), "starts", "(K, 3, 3)")


@pytest.mark.slow
def test_cli_pose_reads_a_rollout_file(tmp_path, capsys):
    """`wrapjax rollout` writes lengths; `wrapjax pose` recovers the yaw sequence and states."""
    from pathlib import Path

    from wrapjax.cli import main

    ex = Path(__file__).resolve().parents[1] / "examples"
    rob = ex / "paper_robot.toml"
    yaw = np.arange(0.0, 100.0, 1.0)
    traj = tmp_path / "turn.csv"
    traj.write_text("yaw,pitch,roll\n" + "".join(f"{y},5,0\n" for y in yaw))
    assert main(["rollout", str(rob), str(traj), "--no-plots", "--quiet"]) == 0
    csv = tmp_path / "lengths.csv"
    csv.write_text(capsys.readouterr().out)
    out_dir = tmp_path / "out"
    code = main(["pose", str(rob), str(csv), "--json", "--out-dir", str(out_dir), "--quiet"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    ang = np.asarray(doc["euler_zyx_deg"])
    np.testing.assert_allclose(ang[:, 0], yaw, atol=1e-8)
    np.testing.assert_allclose(ang[:, 1], 5.0, atol=1e-8)
    np.testing.assert_allclose(ang[:, 2], 0.0, atol=1e-8)
    assert all(doc["converged"]) and max(doc["residual"]) < 1e-9
    ref = np.loadtxt(csv, delimiter=",", skiprows=1)
    head = csv.read_text().splitlines()[0].split(",")
    for i, cab in enumerate(doc["cables"]):
        np.testing.assert_array_equal(cab["lam"], ref[:, head.index(f"lam_{i + 1}")])
        np.testing.assert_array_equal(cab["n"], ref[:, head.index(f"n_{i + 1}")])
    assert (out_dir / "lengths_pose.png").stat().st_size > 0
    # --identify: the first sample cannot tell the four Table 4 mirror states apart (see
    # above); the motion over the next samples does, and the true one is kept.
    assert main(["pose", str(rob), str(csv), "--json", "--identify", "--no-plots"]) == 0
    cap = capsys.readouterr()
    doc2 = json.loads(cap.out)
    assert "4 candidates" in cap.err and "kept lam = [-1, 0, 1, 0]" in cap.err
    assert all(doc2["converged"])
    for a, b in zip(doc["cables"], doc2["cables"], strict=True):
        assert a["lam"] == b["lam"] and a["n"] == b["n"]
    # A file with the wrong number of cables is refused naming the file.
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2,3\n4,5,6\n")
    assert main(["pose", str(rob), str(bad), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and "4 cables" in err
