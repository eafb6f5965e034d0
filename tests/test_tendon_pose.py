"""Joint coordinates from measured tendon lengths of MJCF models (issue 10 item 5).

Expected values come from the forward model (`tendon_rollout`, a separate module: the
estimator is its inverse), from MuJoCo's own `mj_tendon` at the estimates, from central finite
differences of the solver, from chi-square statistics of noisy solves, and from the geometry
(a joint range that the lengths ask to leave, a joint that no tendon crosses).

The solvers are jitted once per model and batch shape (module level) and shared across the
tests: compilation dominates the run time. Every held-state solve of the file (noise, bad
lengths, gradients, the batch and identification comparisons) goes through one program,
`_solve_batch`, whose forward-mode tangent enters through the lengths and the site positions
only; the identification's own batch is captured from one `identify_tendon_state` call.
"""

from __future__ import annotations

import functools
import math
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import wrapjax as wj
from tests.mjcf_models import MYO
from wrapjax._src.tendon import pose as tp

ELBOW = os.path.join(MYO, "elbow", "myoelbow_2dof6muscles.xml")
FINGER = os.path.join(MYO, "finger", "myofinger_v0.xml")

# A link on a ball joint with a cylinder that three tendons wrap (they enter it as the link
# spins), a hinged tip crossed by two straight tendons, and a hinged body that no tendon
# crosses (unobservable: its dof must be reported, not hidden).
WRAP_POSE_XML = """
<mujoco model="pose_wraps">
  <compiler angle="radian" boundmass="0.001" boundinertia="1e-6"/>
  <worldbody>
    <site name="b1" pos="0.5 0 0.2"/>
    <site name="b2" pos="-0.3 0.45 0.1"/>
    <site name="b3" pos="-0.3 -0.45 0.15"/>
    <site name="b4" pos="0.1 0.5 0.9"/>
    <site name="b5" pos="0.45 -0.3 0.9"/>
    <body name="link">
      <joint name="ball" type="ball"/>
      <geom name="cyl" type="cylinder" size="0.04 0.4" pos="0 0 0.4"/>
      <site name="a1" pos="0.05 0 0.5"/>
      <site name="a2" pos="0 0.05 0.6"/>
      <site name="a3" pos="-0.05 0 0.4"/>
      <site name="a4" pos="0 -0.05 0.7"/>
      <body name="tip" pos="0 0 0.8">
        <joint name="bend" type="hinge" axis="0 1 0" range="-1 1" limited="true"/>
        <site name="t1" pos="0.15 0 0.1"/>
        <site name="t2" pos="-0.1 0.05 0.2"/>
      </body>
    </body>
    <body name="loose" pos="1 1 0">
      <joint name="spin" type="hinge" axis="0 0 1"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="w1"><site site="b1"/><geom geom="cyl"/><site site="a1"/></spatial>
    <spatial name="w2"><site site="b2"/><geom geom="cyl"/><site site="a2"/></spatial>
    <spatial name="w3"><site site="b3"/><geom geom="cyl"/><site site="a3"/></spatial>
    <spatial name="s4"><site site="b4"/><site site="a4"/></spatial>
    <spatial name="s5"><site site="b5"/><site site="t1"/></spatial>
    <spatial name="s6"><site site="b2"/><site site="t2"/></spatial>
  </tendon>
</mujoco>
"""

_track = jax.jit(tp.tendon_track)
_track_batch = jax.jit(jax.vmap(tp.tendon_track, in_axes=(None, 0, 0, 0)))
_rollout = jax.jit(wj.tendon_rollout)
_covariance = jax.jit(tp._covariance)
BATCH = 64
# The gradient test's tolerances, from a step sweep of central differences of the solver
# against its implicit derivative (3 elbow samples, lengths + site-position tangent; max abs
# error, derivatives 0.04 .. 1): consistent lengths: h = 1e-3: 2.8e-6, 1e-4: 2.8e-8, 3e-5:
# 2.5e-9, 1e-5: 4.5e-10, 1e-6: 2.7e-9 (truncation ~h^2, then rounding ~eps/h); noisy lengths
# (residual ~1e-3: the solve stops at its tolerance, not at rounding): h = 3e-3: 2.5e-5, 1e-3:
# 2.6e-6, 3e-4: 2.5e-7, 1e-4: 2.5e-6, 1e-5: 1.5e-7, 1e-6: 2.5e-4 (the solver's remainder,
# ~5e-10 per solve, over 2h), Richardson of h = 3e-3, 1e-3: 1.1e-7. The exact derivative of
# consistent lengths (NumPy): 1.6e-13. Each tolerance is ~10x the measured error.
GRAD_EXACT_ATOL = 1e-11
GRAD_FD_STEP = 1e-5
GRAD_FD_ATOL = 5e-9
GRAD_NOISY_STEP = 3e-3
GRAD_NOISY_ATOL = 1e-6


def _site_leaf(model) -> int:
    """Index of `site_pos` among the model's pytree leaves."""
    return [i for i, x in enumerate(jax.tree_util.tree_leaves(model)) if x is model.site_pos][0]


@functools.partial(jax.jit, static_argnames=("site_leaf",))
def _solve_batch(model, L, side, turns, angle, q_guess, length_std, dL, dsite, *, site_leaf):
    """(BATCH,) held-state solves (transitions=False), one row each, and the forward-mode
    derivative of each row's q along the tangent (dL (BATCH, ntendon) of the lengths, dsite
    (nsite, 3) of the site positions): one compiled program serves every solve of this file
    (compilation dominates the run time; the tangent enters through the lengths and the site
    positions only, not through every array of the model)."""
    leaves, treedef = jax.tree_util.tree_flatten(model)

    def with_sites(site):
        return jax.tree_util.tree_unflatten(
            treedef, leaves[:site_leaf] + [site] + leaves[site_leaf + 1 :]
        )

    def one(L_i, sd, tn, an, q_i, dL_i):
        st = wj.TendonState(sd, tn, an, jnp.ones(sd.shape, bool))

        def f(L_, site_):
            return tp.tendon_pose_from_lengths(
                with_sites(site_), L_, st, q_i, transitions=False, length_std=length_std
            )

        est, dest = jax.jvp(f, (L_i, leaves[site_leaf]), (dL_i, dsite))
        return est, dest.q

    return jax.vmap(one)(L, side, turns, angle, q_guess, dL)


def solve_rows(model, L, states, Q_guess, length_std=1e-6, dL=None, dsite=None):
    """Pads the rows to BATCH (one compilation) and returns the estimates of the real rows and
    the derivatives of q along (dL, dsite) (zero tangents by default)."""
    n = len(L)
    assert n <= BATCH

    def pad(x):
        x = np.asarray(x)
        return np.concatenate([x, np.repeat(x[-1:], BATCH - n, axis=0)])

    if dL is None:
        dL = np.zeros_like(np.asarray(L))
    if dsite is None:
        dsite = np.zeros(model.site_pos.shape)
    est, dq = _solve_batch(
        model,
        jnp.asarray(pad(L)),
        jnp.asarray(pad(states.side)),
        jnp.asarray(pad(states.turns)),
        jnp.asarray(pad(states.angle)),
        jnp.asarray(pad(Q_guess)),
        length_std,
        jnp.asarray(pad(dL)),
        jnp.asarray(dsite, model.site_pos.dtype),
        site_leaf=_site_leaf(model),
    )
    out = jax.tree_util.tree_map(lambda x: np.asarray(x)[:n], est)
    return out, np.asarray(dq)[:n]


def _quat(axis, a):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(a / 2)], np.sin(a / 2) * axis])


def _qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def elbow_trajectory(model, T=120):
    """A smooth closed loop inside both joint ranges (5 %..95 % of each)."""
    rng = np.asarray(model.jnt_range)
    t = np.linspace(0.0, 1.0, T)
    a = rng[0, 0] + (rng[0, 1] - rng[0, 0]) * (0.5 + 0.45 * np.sin(2 * np.pi * t))
    b = rng[1, 0] + (rng[1, 1] - rng[1, 0]) * (0.5 - 0.45 * np.cos(2 * np.pi * t))
    return np.stack([a, b], axis=1)


def wrap_trajectory(T=120):
    """The link spins by 216 deg about its axis (the three wraps start), tilting, tip bending."""
    th = np.linspace(0.0, 1.2 * np.pi, T)
    tilt = 0.2 * np.sin(np.linspace(0.0, 2 * np.pi, T))
    rows = []
    for k in range(T):
        qb = _qmul(_quat([1, 0, 0], tilt[k]), _quat([0, 0, 1], th[k]))
        rows.append(np.concatenate([qb, [0.8 * np.sin(3 * th[k])], [0.3]]))
    return np.stack(rows)


def mujoco_lengths(xml_or_path, Q):
    m = (
        mujoco.MjModel.from_xml_path(xml_or_path)
        if xml_or_path.endswith(".xml")
        else mujoco.MjModel.from_xml_string(xml_or_path)
    )
    d = mujoco.MjData(m)
    out = []
    for q in Q:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        out.append(d.ten_length.copy())
    return np.asarray(out)


@pytest.fixture(scope="module")
def elbow():
    model = wj.load_mjcf(ELBOW)
    Q = elbow_trajectory(model)
    s0 = wj.tendon_state(model, Q[0])
    _, ro = _rollout(model, jnp.asarray(Q), s0)
    ro = jax.tree_util.tree_map(np.asarray, ro)
    _, tr = _track(model, jnp.asarray(ro.length), s0, jnp.asarray(Q[0]))
    return model, Q, s0, ro, jax.tree_util.tree_map(np.asarray, tr)


@pytest.fixture(scope="module")
def wraps():
    model = wj.load_mjcf(WRAP_POSE_XML)
    Q = wrap_trajectory()
    s0 = wj.tendon_state(model, Q[0])
    _, ro = _rollout(model, jnp.asarray(Q), s0)
    ro = jax.tree_util.tree_map(np.asarray, ro)
    # Start from a guess 0.05 rad off in the bend and the spin of the link.
    q0 = Q[0].copy()
    q0[:4] = _qmul(Q[0, :4], _quat([0, 0, 1], 0.05))
    q0[4] += 0.05
    q0[5] = 0.8  # the loose joint (true 0.3): no tendon tells where it is
    _, tr = _track(model, jnp.asarray(ro.length), s0, jnp.asarray(q0))
    return model, Q, s0, ro, jax.tree_util.tree_map(np.asarray, tr)


# -------------------------------------------------------------------------------- round trips


@pytest.mark.slow
def test_track_round_trip_elbow_recovers_q_and_the_wrap_state_sequence(elbow):
    model, Q, s0, ro, tr = elbow
    assert ro.valid.all()
    # The trajectory exercises wraps that start and end (otherwise the test says little).
    changes = np.count_nonzero(np.diff(ro.side, axis=0))
    assert changes >= 4
    assert tr.converged.all() and tr.valid.all() and not tr.ambiguous.any()
    np.testing.assert_allclose(tr.q, Q, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(tr.side, ro.side)
    np.testing.assert_array_equal(tr.turns, ro.turns)
    assert tr.residual.max() < 1e-12
    assert np.all(np.isfinite(tr.condition)) and not tr.at_limit.any()
    # MuJoCo's own lengths at the estimates, where its memoryless path is the carried one.
    L_mj = mujoco_lengths(ELBOW, tr.q)
    mem = np.asarray(jax.vmap(lambda q: wj.tendon_state(model, q).side)(jnp.asarray(tr.q)))
    ten = np.asarray([w.tendon for w in model.wrap_segments])
    agree = np.ones(ro.length.shape, bool)
    for k, t in enumerate(ten):
        agree[:, t] &= mem[:, k] == tr.side[:, k]
    assert agree.mean() > 0.5
    np.testing.assert_allclose(L_mj[agree], ro.length[agree], rtol=0, atol=1e-10)


@pytest.mark.slow
def test_track_round_trip_ball_joint_through_wrap_entries(wraps):
    model, Q, s0, ro, tr = wraps
    assert ro.valid.all()
    entries = np.count_nonzero((ro.side[1:] != 0) & (ro.side[:-1] == 0), axis=0)
    np.testing.assert_array_equal(entries, [1, 1, 1])  # every cylinder wrap starts once
    assert tr.converged.all() and tr.valid.all() and not tr.ambiguous.any()
    sign = np.sign(np.sum(tr.q[:, :4] * Q[:, :4], axis=1))  # q and -q: one rotation
    np.testing.assert_allclose(tr.q[:, :4] * sign[:, None], Q[:, :4], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.q[:, 4], Q[:, 4], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(tr.q[:, :4], axis=1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(tr.side, ro.side)
    np.testing.assert_array_equal(tr.turns, ro.turns)
    # The loose joint is crossed by no tendon: the Jacobian is rank deficient.
    assert np.all(np.isinf(tr.condition))


@pytest.mark.slow
def test_track_state_is_that_of_tendon_rollout_along_the_estimates(wraps):
    model, Q, s0, ro, tr = wraps
    _, ro2 = _rollout(model, jnp.asarray(tr.q), s0)
    np.testing.assert_array_equal(np.asarray(ro2.side), tr.side)
    np.testing.assert_allclose(np.asarray(ro2.length), ro.length, rtol=0, atol=1e-12)


# -------------------------------------------------------------------------- one pose, noise


@pytest.mark.slow
def test_noise_matches_reported_covariance_chi_square(elbow):
    model, Q, s0, ro, tr = elbow
    std = 1e-5
    rng = np.random.default_rng(3)
    stat, poses = [], [10, 40, 70, 100]
    for p in poses:
        st = jax.tree_util.tree_map(lambda x, p=p: np.repeat(x[p][None], BATCH, 0), ro)
        states = wj.TendonState(st.side, st.turns, st.angle, st.ok)
        L = ro.length[p][None] + std * rng.standard_normal((BATCH, model.ntendon))
        est, _ = solve_rows(model, L, states, np.repeat(Q[p][None], BATCH, 0), length_std=std)
        assert est.converged.all()
        e = est.q - Q[p]  # hinges: the tangent error is the qpos error
        cov = est.covariance[0]
        stat.append(np.einsum("bi,ij,bj->b", e, np.linalg.inv(cov), e))
        # The covariance is s^2 (J^T J)^-1 of the rollout's ten_J (plain NumPy) at the true q;
        # the estimate is ~1e-4 rad away, where the moment arms differ by ~1e-3 (relative).
        J = ro.jacobian[p]
        np.testing.assert_allclose(cov, std**2 * np.linalg.inv(J.T @ J), rtol=1e-2)
        assert est.observable.all()
    stat = np.concatenate(stat)
    # Mean of N chi-square(nv = 2) variables: 2 +- sqrt(2 * 2 / N), N = 256: sd 0.125.
    assert abs(stat.mean() - 2.0) < 4 * math.sqrt(4.0 / stat.size)
    assert abs(np.mean(stat > 5.991) - 0.05) < 0.05  # the 95 % quantile of chi-square(2)


@pytest.mark.slow
def test_unreachable_inconsistent_and_out_of_range_lengths(elbow):
    model, Q, s0, ro, tr = elbow
    p = 40
    st1 = jax.tree_util.tree_map(lambda x: np.repeat(x[p][None], 4, 0), ro)
    states = wj.TendonState(st1.side, st1.turns, st1.angle, st1.ok)
    L = np.repeat(ro.length[p][None], 4, 0)
    L[0, 2] += 0.02  # one tendon 2 cm too long: inconsistent
    L[1] *= 3.0  # far beyond any configuration
    # Lengths of a configuration 0.3 rad beyond the elbow's lower bound (memoryless state).
    q_out = np.array([Q[p, 0], model.jnt_range[1, 0] - 0.3])
    s_out = wj.tendon_state(model, q_out)
    L[2] = np.asarray(
        tp.tendon_lengths(model, jnp.asarray(q_out), tp.WrapSegmentState(*s_out)).length
    )
    for f in wj.TendonState._fields:
        getattr(states, f)[2] = np.asarray(getattr(s_out, f))
    est, _ = solve_rows(model, L, states, np.repeat(Q[p][None], 4, 0))
    assert not est.converged[:3].any() and est.converged[3]
    for name in ("q", "residual", "errors", "condition", "covariance"):
        assert np.all(np.isfinite(getattr(est, name)[:3])), name
    assert est.residual[0] > 1e-3 and est.residual[1] > 0.1 and est.residual[2] > 1e-4
    # The range is respected: the elbow is held at its lower bound and flagged.
    lo, hi = np.asarray(model.jnt_range)[:, 0], np.asarray(model.jnt_range)[:, 1]
    assert np.all(est.q >= lo - 1e-12) and np.all(est.q <= hi + 1e-12)
    assert est.at_limit[2, 1] and est.q[2, 1] == pytest.approx(lo[1], abs=1e-12)


@pytest.mark.slow
def test_unobservable_joint_reported_and_left_at_its_guess(wraps):
    model, Q, s0, ro, tr = wraps
    # The loose joint (dof 4) is crossed by no tendon: flagged, left at its guess (0.8).
    np.testing.assert_array_equal(tr.observable, np.tile([True, True, True, True, False], (120, 1)))
    np.testing.assert_array_equal(tr.q[:, 5], 0.8)
    assert np.all(np.isinf(tr.condition))


def test_covariance_of_a_rank_deficient_jacobian_against_numpy():
    rng = np.random.default_rng(8)
    J = rng.standard_normal((5, 4))
    J[:, 2] = 0.0  # a dof that no tendon crosses
    cov, cond, obs = (np.asarray(v) for v in _covariance(jnp.asarray(J), 0.01))
    np.testing.assert_array_equal(obs, [True, True, False, True])
    keep = [0, 1, 3]
    Jk = J[:, keep]
    np.testing.assert_allclose(cov[np.ix_(keep, keep)], 1e-4 * np.linalg.inv(Jk.T @ Jk), rtol=1e-12)
    assert np.isinf(cov[2, 2]) and np.all(cov[2, keep] == 0) and np.all(cov[keep, 2] == 0)
    assert np.isinf(cond)
    s = np.linalg.svd(Jk, compute_uv=False)
    J2 = J.copy()
    J2[:, 2] = rng.standard_normal(5)
    s2 = np.linalg.svd(J2, compute_uv=False)
    assert float(_covariance(jnp.asarray(J2), None)[1]) == pytest.approx(s2[0] / s2[-1])
    assert s.size == 3


# ------------------------------------------------------------------------------- gradients


@pytest.mark.slow
def test_gradients_wrt_lengths_and_model_match_exact_and_central_differences(elbow):
    """d q / d (lengths, site positions) by the implicit function theorem (forward mode).

    1. Consistent lengths, the lengths' direction: at zero residual the derivative is
       `(J^T J)^-1 J^T dL` exactly, with J the rollout's `ten_J` at the true q (plain NumPy).
    2. Consistent lengths, the lengths and the site positions together: central differences
       of the solver at h = 1e-5.
    3. Noisy lengths (RMS residual ~1e-3, where the second-order terms of the cost's Hessian
       count: a Gauss-Newton-only derivative fails here), the same tangent: Richardson
       extrapolation of central differences at h = 3e-3 and 1e-3.
    Tolerances: the step sweep above `GRAD_EXACT_ATOL`.
    """
    model, Q, s0, ro, tr = elbow
    ps = [20, 70, 100]
    st = jax.tree_util.tree_map(lambda x: x[ps], ro)
    states = wj.TendonState(st.side, st.turns, st.angle, st.ok)
    rng = np.random.default_rng(5)
    dL = rng.standard_normal((len(ps), model.ntendon)) * 1e-2
    dsite = rng.standard_normal(model.site_pos.shape) * 1e-2
    _, jl = solve_rows(model, ro.length[ps], states, Q[ps], dL=dL)
    J = ro.jacobian[ps]
    exact = np.stack([np.linalg.solve(j.T @ j, j.T @ d) for j, d in zip(J, dL, strict=True)])
    assert np.abs(exact).min() > 1e-2  # not trivially zero
    np.testing.assert_allclose(jl, exact, rtol=0, atol=GRAD_EXACT_ATOL)
    leaves, treedef = jax.tree_util.tree_flatten(model)
    k = _site_leaf(model)

    def shifted(h):
        moved = leaves[:k] + [model.site_pos + h * dsite] + leaves[k + 1 :]
        return jax.tree_util.tree_unflatten(treedef, moved)

    def central(L, h):
        q_p, q_m = (
            solve_rows(shifted(sg * h), L + sg * h * dL, states, Q[ps], 1e-3)[0].q
            for sg in (1.0, -1.0)
        )
        return (q_p - q_m) / (2 * h)

    noisy = ro.length[ps] + 1e-3 * np.random.default_rng(9).standard_normal(dL.shape)
    for L, what in ((ro.length[ps], "consistent"), (noisy, "noisy")):
        est, jv = solve_rows(model, L, states, Q[ps], length_std=1e-3, dL=dL, dsite=dsite)
        assert est.converged.all() and np.abs(jv).min() > 1e-2
        if what == "consistent":
            fd, atol = central(L, GRAD_FD_STEP), GRAD_FD_ATOL
            # The site positions contribute (a missing model term would be caught).
            assert np.abs(jv - jl).max() > 1e-3
        else:
            assert est.residual.min() > 3e-4
            h = GRAD_NOISY_STEP
            fd, atol = (9.0 * central(L, h / 3) - central(L, h)) / 8.0, GRAD_NOISY_ATOL
        np.testing.assert_allclose(jv, fd, rtol=0, atol=atol, err_msg=what)


# ----------------------------------------------------------------------------- identification


@pytest.fixture(scope="module")
def identified(elbow):
    """`identify_tendon_state` at sample 70 of the elbow trajectory, with the inputs and the
    outputs of its vmapped batch of solves (captured on the way: no second compilation).
    The budget is `tendon_pose_from_lengths`' default, so each solve can be repeated alone."""
    model, Q, s0, ro, tr = elbow
    p = 70  # a sample where some wraps are wrapped and some straight
    captured = {}
    batch = tp._identify_batch

    def spy(*args, **kwargs):
        out = batch(*args, **kwargs)
        captured.update(args=args, kwargs=kwargs, out=out)
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tp, "_identify_batch", spy)
        res = tp.identify_tendon_state(
            model, ro.length[p], starts_per_dof=2, iterations=tp.DEFAULT_ITERATIONS
        )
    return p, res, captured


@pytest.mark.slow
def test_identify_recovers_the_true_wrap_state_elbow(elbow, identified):
    model, Q, s0, ro, tr = elbow
    p, res, _ = identified
    assert 0 < np.count_nonzero(ro.side[p]) < model.nwrap
    assert res.combinations == 3**model.nwrap
    assert res.candidates and res.indistinguishable >= 1
    best = res.candidates[0]
    assert best.fits
    np.testing.assert_array_equal(best.state.side, ro.side[p])
    np.testing.assert_allclose(best.q, Q[p], rtol=0, atol=1e-8)
    # Every other fitting candidate reproduces the lengths too (they are indistinguishable):
    for c in res.candidates[: res.indistinguishable]:
        L_c = tp.tendon_lengths(model, jnp.asarray(c.q), tp.WrapSegmentState(*c.state)).length
        np.testing.assert_allclose(np.asarray(L_c), ro.length[p], rtol=0, atol=1e-7)
    assert all(not c.fits for c in res.candidates[res.indistinguishable :])


def test_identify_refuses_too_many_combinations():
    model = wj.load_mjcf(FINGER)
    with pytest.raises(tp.TendonPoseInputError, match=r"177147 wrap-state combinations") as e:
        tp.identify_tendon_state(model, np.full(model.ntendon, 0.1))
    assert e.value.key == "max_combinations"
    with pytest.raises(tp.TendonPoseInputError, match=r"wraps: index 11"):
        tp.identify_tendon_state(model, np.full(model.ntendon, 0.1), wraps=[0, 11])


# ------------------------------------------------------------------------- vmap == loop


def _assert_same(batched, looped, what, atol=1e-13):
    """Every field equal: integers and flags exactly, floats to round-off (inf where inf)."""
    for f in batched._fields:
        a, b = np.asarray(getattr(batched, f)), np.asarray(getattr(looped, f))
        if a.dtype.kind in "biu":
            np.testing.assert_array_equal(a, b, err_msg=f"{what}: {f}")
        else:
            np.testing.assert_array_equal(np.isinf(a), np.isinf(b), err_msg=f"{what}: {f}")
            fin = np.isfinite(a)
            scale = np.maximum(1.0, np.abs(a[fin])) if f in ("condition",) else 1.0
            np.testing.assert_allclose(
                a[fin] / scale, b[fin] / scale, rtol=0, atol=atol, err_msg=f"{what}: {f}"
            )


@pytest.mark.slow
def test_pose_batch_equals_each_row_solved_alone(elbow):
    """A batch of distinct held-state solves (other poses, states, guesses; converging in
    different numbers of iterations, one unreachable) equals each row solved on its own (the
    same compiled program with the row in every slot): members that finish are frozen, the
    tolerances are per row, nothing is reduced across the batch."""
    model, Q, s0, ro, tr = elbow
    rng = np.random.default_rng(11)
    ps = np.arange(5, 120, 15)
    n = len(ps)
    st = jax.tree_util.tree_map(lambda x: x[ps], ro)
    states = wj.TendonState(st.side, st.turns, st.angle, st.ok)
    L = ro.length[ps] + 1e-4 * rng.standard_normal((n, model.ntendon))
    L[3] *= 3.0  # unreachable
    guess = Q[ps] + 0.05 * rng.standard_normal((n, model.nq))
    dL = 1e-2 * rng.standard_normal((n, model.ntendon))
    dsite = 1e-2 * rng.standard_normal(model.site_pos.shape)
    est, dq = solve_rows(model, L, states, guess, length_std=1e-4, dL=dL, dsite=dsite)
    assert not est.converged[3] and est.converged.sum() == n - 1
    assert len(set(est.iterations.tolist())) > 2  # the members finish at different steps
    for i in range(n):
        one, dq1 = solve_rows(
            model,
            L[i : i + 1],
            jax.tree_util.tree_map(lambda x, i=i: x[i : i + 1], states),
            guess[i : i + 1],
            length_std=1e-4,
            dL=dL[i : i + 1],
            dsite=dsite,
        )
        _assert_same(jax.tree_util.tree_map(lambda x, i=i: x[i : i + 1], est), one, f"row {i}")
        np.testing.assert_allclose(dq[i : i + 1], dq1, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_track_vmapped_over_trajectories_equals_the_loop(elbow):
    """`vmap(tendon_track)` over two trajectories (other start, state and guess) equals
    `tendon_track` run on each in a Python loop: same estimates to round-off, same flags and
    carried states."""
    model, Q, s0, ro, tr = elbow
    Q2 = np.roll(Q, 37, axis=0)
    s2 = wj.tendon_state(model, Q2[0])
    _, ro2 = _rollout(model, jnp.asarray(Q2), s2)
    L = np.stack([ro.length, np.asarray(ro2.length)])
    q0 = np.stack([Q[0], Q2[0] + 0.02])
    S = jax.tree_util.tree_map(lambda a, b: jnp.stack([jnp.asarray(a), jnp.asarray(b)]), s0, s2)
    sT, out = _track_batch(model, jnp.asarray(L), S, jnp.asarray(q0))
    assert np.asarray(out.converged).all()
    for k in range(2):
        sT_k, out_k = _track(
            model, jnp.asarray(L[k]), jax.tree_util.tree_map(lambda x, k=k: x[k], S), q0[k]
        )
        _assert_same(jax.tree_util.tree_map(lambda x, k=k: x[k], out), out_k, f"trajectory {k}")
        _assert_same(jax.tree_util.tree_map(lambda x, k=k: x[k], sT), sT_k, f"state {k}")
    np.testing.assert_array_equal(np.asarray(out.side[0]), tr.side)


@pytest.mark.slow
def test_identify_batch_equals_the_solves_one_by_one(elbow, identified):
    """The vmapped (combination x start) batch inside `identify_tendon_state` equals the same
    held-state solves done separately by `tendon_pose_from_lengths` (each from its start, in
    its enumerated state): the admissible entries and a random sample of the others."""
    model, Q, s0, ro, tr = elbow
    p, res, cap = identified
    L, sides, turns, enum, starts = (np.asarray(a) for a in cap["args"][1:6])
    est, stationary, _ = (jax.tree_util.tree_map(np.asarray, o) for o in cap["out"])
    assert enum.all()  # every wrap enumerated: the state is (side, turns), mid-branch angle
    B, K = sides.shape[0], starts.shape[0]
    flat = jax.tree_util.tree_map(lambda x: x.reshape((B * K,) + x.shape[2:]), est)
    stationary = stationary.reshape(B * K)
    ok = np.flatnonzero(np.all(flat.valid, axis=1) & stationary)
    best = ok[np.argsort(flat.residual[ok], kind="stable")[:32]]  # the fitting ones among them
    rng = np.random.default_rng(2)
    idx = np.concatenate([best, rng.choice(B * K, BATCH - best.size, replace=False)])
    b, k = idx // K, idx % K
    angle = np.where(sides[b] == 0, 0.0, 2 * np.pi * turns[b] + np.pi)
    states = wj.TendonState(sides[b], turns[b], angle, np.ones(sides[b].shape, bool))
    std = 1e-6
    one, _ = solve_rows(model, np.repeat(L[None], len(idx), 0), states, starts[k], std)
    batched = jax.tree_util.tree_map(lambda x: x[idx], flat)
    # The batch ran without length_std: per unit variance, and its own residual tolerance.
    rtol = np.sqrt(np.finfo(float).eps) * max(1.0, np.abs(L).max()) + 3 * std
    conv = stationary[idx] & (batched.residual <= rtol) & np.all(batched.valid, axis=1)
    batched = batched._replace(covariance=batched.covariance * std**2, converged=conv)

    # Solves that fit (zero residual, quadratic convergence) agree to round-off.
    def rows(est, sel):
        return jax.tree_util.tree_map(lambda x: np.asarray(x)[sel], est)

    _assert_same(rows(batched, conv), rows(one, conv), "identify batch, fitting", atol=1e-12)
    # The others stop at a stationary point of a non-zero residual (about 1e-3 here), where the
    # cost is flat to second order: it stops when the predicted decrease is below rounding,
    # which fixes q only to about sqrt(eps) relative (measured: up to 3e-10 between two
    # compilations of the same solve). Their discrete outputs agree exactly, the residual to
    # rounding, q to 1e-8.
    nb, no = rows(batched, ~conv), rows(one, ~conv)
    for f in ("side", "turns", "ok", "valid", "observable", "at_limit", "converged"):
        np.testing.assert_array_equal(getattr(nb, f), getattr(no, f), err_msg=f)
    np.testing.assert_allclose(nb.q, no.q, rtol=0, atol=1e-8)
    np.testing.assert_allclose(nb.residual, no.residual, rtol=1e-9)
    np.testing.assert_allclose(nb.errors, no.errors, rtol=0, atol=1e-9)
    assert conv.sum() >= 1 and (~conv).sum() >= 1


# ------------------------------------------------------------------------------- bad input


@pytest.mark.slow
def test_bad_input_refused_with_named_errors_before_tracing(elbow):
    model, Q, s0, ro, tr = elbow
    L = ro.length[:3]
    q0 = jnp.asarray(Q[0])
    E = tp.TendonPoseInputError
    cases = [
        (lambda: tp.tendon_track(model, L[:, :5], s0, q0), "L", r"ntendon = 6"),
        (lambda: tp.tendon_track(model, L[0], s0, q0), "L", r"\(T, ntendon\)"),
        (lambda: tp.tendon_track(model, np.where(L > 0, L, L)[:0], s0, q0), "L", r"got \(0, 6\)"),
        (
            lambda: tp.tendon_track(model, L * np.array([1, 1, -1, 1, 1, 1]), s0, q0),
            "L",
            r"length <= 0.*tendon 3 \('BIClong_tendon'\)|tendon 3",
        ),
        (
            lambda: tp.tendon_pose_from_lengths(model, np.r_[L[0, :5], np.nan], s0, q0),
            "lengths",
            r"non-finite.*tendon 6",
        ),
        (lambda: tp.tendon_pose_from_lengths(model, L[0], s0, q0[:1]), "q_guess", r"\(2,\)"),
        (
            lambda: tp.tendon_pose_from_lengths(model, L[0], s0._replace(side=s0.side[:2]), q0),
            "state",
            r"state.side",
        ),
        (lambda: tp.tendon_pose_from_lengths(model, L[0], (1, 2), q0), "state", "TendonState"),
        (lambda: tp.tendon_track("elbow", L, s0, q0), "model", "wrapjax.Model"),
        (lambda: tp.tendon_track(model, L, s0, q0, iterations=0), "iterations", ">= 1"),
        (lambda: tp.tendon_track(model, L, s0, q0, length_std=-1.0), "length_std", ">= 0"),
    ]
    for fn, key, pattern in cases:
        with pytest.raises(E, match=pattern) as e:
            fn()
        assert e.value.key == key
    # A quaternion that is not unit (ball joint of the wrap model).
    wm = wj.load_mjcf(WRAP_POSE_XML)
    q = np.array([1.0, 0.1, 0, 0, 0, 0])
    with pytest.raises(E, match=r"quaternion of joint 'ball'"):
        tp.tendon_pose_from_lengths(wm, np.ones(6), wj.tendon_state(wm, np.r_[1, 0, 0, 0, 0, 0]), q)
