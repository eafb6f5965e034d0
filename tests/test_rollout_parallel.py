"""The rollout's parallel wrap-state recurrence (candidate branches, checked, with a sequential
tail from the first failing sample) against a plain NumPy loop written from the rules of
`wrap_transition` (model.md section 3), sample by sample.

Cases: a vmapped batch that mixes trajectories on which every candidate passes with ones that
enter the cylinder, step too coarsely or fail mid-way and recover (so that under `vmap` the
sequential tail runs for some trajectories and not for others); the float32 rollout against
the float32 per-sample `wrap_transition` loop; and the gradient of the lengths through the
vmapped rollout against central differences.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _cases import rodrigues

import wrapjax as wj
from wrapjax._src.kernels.link_wrap import wrap_transition
from wrapjax._src.rollout import DEFAULT_MAX_STEP_RAD, step_bound
from wrapjax._src.state import cable_geometries

TWO_PI = 2.0 * math.pi


def _np_geometry(robot, R):
    """x, y, z, phi, beta, outside (T, m) in float64 NumPy, with the documented stand-ins
    inside the cylinder (phi from (2a, 0), beta from t = sqrt(3) a)."""
    a = float(robot.a)
    P, rA, h = (np.asarray(v, np.float64) for v in (robot.P, robot.rA, robot.h))
    p_link = np.einsum("tji,mj->tmi", R, P)  # R^T P
    c, s = np.cos(rA), np.sin(rA)
    x = c * p_link[..., 0] + s * p_link[..., 1]
    y = -s * p_link[..., 0] + c * p_link[..., 1]
    rho2 = x * x + y * y
    outside = rho2 > a * a
    xs, ys = np.where(outside, x, 2 * a), np.where(outside, y, 0.0)
    rho2s = np.where(outside, rho2, 4 * a * a)
    return np.arctan2(ys, xs), np.arctan2(np.sqrt(rho2s - a * a), a), outside


def _np_loop(robot, R, s0, max_step_rad=DEFAULT_MAX_STEP_RAD):
    """(lam, n, w, ok), each (T, m): the discrete recurrence, one sample and one cable at a
    time. Wrapped: the branch of lam phi - beta + 2 pi k nearest the previous angle, released
    below 0 (continuing with phi_c = lam (w + beta)); free: phi lifted next to the previous
    sample's phi; entry past +-beta. Held where the base point is inside the cylinder; ok lost
    on an uncertified step (`step_bound`), an ambiguous one, or inside."""
    phi, beta, outside = _np_geometry(robot, R)
    b = step_bound(robot, jnp.asarray(R, robot.P.dtype), cable_geometries(robot, jnp.asarray(R)))
    exists, wrap_rad, phi_rad = (np.asarray(v) for v in (b.exists, b.wrap_rad, b.phi_rad))
    T, m = phi.shape
    lam = np.asarray(s0.lam).astype(int).copy()
    w = np.asarray(s0.w, np.float64).copy()
    n = np.asarray(s0.n).astype(int).copy()
    ok = np.asarray(s0.ok).copy()
    rows = []
    for t in range(T):
        for i in range(m):
            ph, be = phi[t, i], beta[t, i]
            amb = False
            stays = False
            if lam[i] != 0:
                raw = lam[i] * ph - be
                w_c = raw + TWO_PI * np.round((w[i] - raw) / TWO_PI)
                amb = abs(w_c - w[i]) > max_step_rad
                stays = w_c >= 0
                phi_c = lam[i] * (w_c + be)
                cert = exists[t, i] and wrap_rad[t, i] < math.pi
            else:
                pp = phi[max(t - 1, 0), i]
                phi_c = pp + np.mod(ph - pp + math.pi, TWO_PI) - math.pi if t > 0 else ph
                cert = exists[t, i] and phi_rad[t, i] < math.pi
            if stays:
                lam_new, w_new = lam[i], w_c
            elif phi_c > be:
                lam_new, w_new = 1, phi_c - be
            elif phi_c < -be:
                lam_new, w_new = -1, -phi_c - be
            else:
                lam_new, w_new = 0, 0.0
            amb = amb or (not stays and lam_new != 0 and w_new > max_step_rad)
            ok[i] = ok[i] and outside[t, i] and cert and not amb
            if outside[t, i]:
                lam[i], w[i], n[i] = lam_new, w_new, int(np.floor(w_new / TWO_PI))
        rows.append((lam.copy(), n.copy(), w.copy(), ok.copy()))
    return [np.stack(c) for c in zip(*rows, strict=True)], outside


def _trajectories(T=92):
    """Six (T, 3, 3) trajectories: into the cylinder and back, coarse steps, the paper's spin,
    two smooth random ones, and a smooth spin with two coarse steps in its middle."""
    ang = np.concatenate([np.linspace(0, math.pi / 2, T // 2), np.linspace(math.pi / 2, 0, T // 2)])
    into = np.stack([rodrigues([0, 1, 0], x) for x in ang])
    rng = np.random.default_rng(3)
    coarse = np.stack([rodrigues([0.3, 0.2, 1.0], x) for x in np.cumsum(rng.uniform(0.7, 1.4, T))])
    spin = np.asarray(wj.paper_trajectory("z", step_deg=3.0)[1])[:T]
    smooth = []
    for seed in (1, 2):
        r = np.random.default_rng(seed)
        incr = np.cumsum(r.uniform(-0.03, 0.06, T))
        tilt = 0.3 * np.sin(np.linspace(0, 3, T)) ** 2
        smooth.append(np.stack([rodrigues([0, 0, 1], z) @ rodrigues([1, 0, 0], x)
                                for z, x in zip(incr, tilt, strict=True)]))  # fmt: skip
    # Smooth, then two steps of 2.5 rad (the branch choice fails there), then smooth again.
    z = np.concatenate([np.linspace(0, 1.5, 40), 1.5 + np.array([2.5, 5.0]),
                        6.5 + np.linspace(0.03, 1.5, T - 42)])  # fmt: skip
    jumpy = np.stack([rodrigues([0.1, 0.0, 1.0], v) for v in z])
    return np.stack([into, coarse, spin, smooth[0], smooth[1], jumpy])


def _check(out, ref, outside, w_atol):
    lam, n, w, ok = ref
    np.testing.assert_array_equal(np.asarray(out.lam), lam)
    np.testing.assert_array_equal(np.asarray(out.n), n)
    np.testing.assert_array_equal(np.asarray(out.valid), ok & outside)
    # The output angle is re-evaluated from the geometry (stand-in values inside).
    np.testing.assert_allclose(
        np.where(outside, np.asarray(out.wrap_angle, np.float64), 0.0),
        np.where(outside & (lam != 0), w, 0.0),
        atol=w_atol,
    )


@pytest.mark.compile_budget(120)  # eager calls (one small program per op): the mixed batch
def test_vmapped_mixed_batch_equals_numpy_loop():
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state(robot)
    R = _trajectories()
    sT, out = jax.jit(jax.vmap(lambda Rb: wj.rollout(robot, Rb, s0)))(jnp.asarray(R))
    valid_all = []
    for b in range(R.shape[0]):
        ref, outside = _np_loop(robot, R[b], s0)
        _check(jax.tree_util.tree_map(lambda x, b=b: x[b], out), ref, outside, 1e-12)
        lam, n, w, ok = ref
        np.testing.assert_array_equal(np.asarray(sT.lam[b]), lam[-1])
        np.testing.assert_array_equal(np.asarray(sT.n[b]), n[-1])
        np.testing.assert_array_equal(np.asarray(sT.ok[b]), ok[-1])
        np.testing.assert_allclose(np.asarray(sT.w[b]), w[-1], atol=1e-12)
        valid_all.append(bool(np.asarray(out.valid[b]).all()))
    # The batch mixes trajectories valid throughout with ones that lose their history.
    assert valid_all == [False, False, True, True, True, False]
    # The jumpy trajectory wraps and revolves after its failing steps (the sequential tail).
    assert np.ptp(np.asarray(out.n[5, 45:])) > 0 or np.ptp(np.asarray(out.lam[5, 45:])) > 0


@pytest.mark.slow
@pytest.mark.parametrize("substeps", [1, 3])
def test_float32_equals_per_sample_transition_loop(substeps):
    """float32: the states equal those of `wrap_transition` applied sample by sample in
    float32 (the recurrence's own arithmetic), bit for bit."""
    robot = wj.paper_robot(dtype=jnp.float32)
    s0 = wj.paper_initial_state(robot)
    R = jnp.asarray(_trajectories(60)[[2, 3, 5]], jnp.float32)
    _, out = jax.jit(jax.vmap(lambda Rb: wj.rollout(robot, Rb, s0, substeps=substeps)))(R)
    for b in range(R.shape[0]):
        Rf = wj.interpolate_rotations(R[b], substeps) if substeps > 1 else R[b]
        g = cable_geometries(robot, Rf)
        lam, w = s0.lam, s0.w
        for t in range(Rf.shape[0]):
            tr = wrap_transition(lam, w, g.phi[t], g.beta[t], DEFAULT_MAX_STEP_RAD,
                                 phi_prev=g.phi[max(t - 1, 0)])  # fmt: skip
            lam = jnp.where(g.outside[t], tr.lam, lam)
            w = jnp.where(g.outside[t], tr.w, w)
            if t % substeps == 0:
                s = t // substeps
                np.testing.assert_array_equal(np.asarray(out.lam[b, s]), np.asarray(lam))
                n = np.floor(np.asarray(w) / np.float32(TWO_PI)).astype(np.int32)
                np.testing.assert_array_equal(np.asarray(out.n[b, s]), n)


@pytest.mark.slow
def test_gradient_through_vmapped_rollout_matches_central_differences():
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state(robot)
    R = jnp.asarray(_trajectories(60)[[2, 3, 4]])
    leaves, treedef = jax.tree_util.tree_flatten(robot)

    def loss(P):
        rb = jax.tree_util.tree_unflatten(treedef, [leaves[0], P, *leaves[2:]])
        _, out = jax.vmap(lambda Rb: wj.rollout(rb, Rb, s0))(R)
        return jnp.sum(out.length**2) + jnp.sum(out.jacobian**2)

    P = jnp.asarray(robot.P)
    g = np.asarray(jax.jit(jax.grad(loss))(P))
    f = jax.jit(loss)
    eps = 1e-4  # loss ~1e6: rounding error of the difference ~1e-16 * 1e6 / eps
    for i, k in [(0, 0), (1, 2), (2, 1), (3, 0)]:
        d = jnp.zeros_like(P).at[i, k].set(eps)
        fd = (float(f(P + d)) - float(f(P - d))) / (2 * eps)
        np.testing.assert_allclose(g[i, k], fd, rtol=1e-6)


@pytest.mark.slow
def test_wrapped_cables_entering_the_cylinder_are_held():
    """Spin (wrapping cables 1 and 3), then tilt the link axis onto their base points and back:
    the first sample that fails the check is one inside the cylinder, where the state is held
    (the candidate is not); the sequential tail must start at that sample itself."""
    robot = wj.paper_robot()
    s0 = wj.paper_initial_state(robot)
    x = np.linspace(0, math.pi / 2, 25)
    R = []
    for spin in (2.0, -2.0, 3.0):
        tilt = [rodrigues([0, 1, 0], v) @ rodrigues([0, 0, 1], spin) for v in x]
        R.append(np.stack([rodrigues([0, 0, 1], t) for t in np.linspace(0, spin, 30)]
                          + tilt + tilt[::-1]))  # fmt: skip
    R = np.stack(R)
    _, out = jax.jit(jax.vmap(lambda Rb: wj.rollout(robot, Rb, s0)))(jnp.asarray(R))
    for b in range(R.shape[0]):
        ref, outside = _np_loop(robot, R[b], s0)
        t_in = int(np.argmax(~outside.all(axis=1)))
        assert t_in > 0 and np.all(ref[0][t_in - 1][~outside[t_in]] != 0)  # wrapped, then inside
        _check(jax.tree_util.tree_map(lambda v, b=b: v[b], out), ref, outside, 1e-12)
