"""The paper's link robot as a general Model (issue 9, item 5): `robot_model` + `tendon_rollout`
against the link robot's own `rollout`, along both paper trajectories and random robots."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wrapjax as wj
from wrapjax._src.kernels.surface import WrapSegmentState
from wrapjax._src.tendon.paths import tendon_lengths
from wrapjax._src.tree.from_robot import (
    attach_radius_rel,
    robot_model,
    robot_qpos,
    robot_tendon_state,
    tendon_wrap_state,
    world_jacobian,
)
from wrapjax._src.tree.kinematics import quat_to_mat

LENGTH_RTOL = 1e-12
JAC_RTOL = 1e-12  # relative to the largest Jacobian entry of the trajectory

link_rollout = jax.jit(wj.rollout)


@jax.jit
def general_rollout(robot, R, state0):
    """The general path: robot -> Model, R -> qpos, WrapState -> TendonState, tendon_rollout."""
    model = robot_model(robot)
    state_T, out = wj.tendon_rollout(model, robot_qpos(R), robot_tendon_state(state0))
    return state_T, out, world_jacobian(out.jacobian, R)


def rot(axis, angle):
    c, s = np.cos(angle), np.sin(angle)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R = np.zeros(np.shape(angle) + (3, 3))
    R[..., i, i], R[..., i, j], R[..., j, i], R[..., j, j] = c, -s, s, c
    R[..., 3 - i - j, 3 - i - j] = 1.0
    return R


def expm_so3(v):
    """exp([v]_x) by Rodrigues (numpy, independent of wrapjax)."""
    th = np.linalg.norm(v)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    if th == 0:
        return np.eye(3)
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K


# One trajectory length for every comparison (trajectory 1 at 0.5 deg, trajectory 2 at
# 0.25 deg, the random ones), so that each rollout compiles once.
T = 1081


def compare(robot, R, state0):
    """Runs both rollouts; asserts equal lengths, states and Jacobians; returns the outputs."""
    robot = wj.Robot(robot.a, robot.P, robot.rA, robot.h)  # no name/units: one compilation
    sT_link, out = link_rollout(robot, R, state0)
    sT_gen, gen, J_world = general_rollout(robot, R, state0)
    np.testing.assert_allclose(gen.length, out.length, rtol=LENGTH_RTOL, atol=0)
    # The states, identical at every sample: side = -lam, turns = n.
    np.testing.assert_array_equal(gen.side, -np.asarray(out.lam))
    np.testing.assert_array_equal(gen.turns, out.n)
    # The kernel's angle is w less the tangent half-angle of the attachment site, which sits
    # delta outside the surface (module doc of from_robot.py): at most sqrt(2 delta) (+ rounding).
    half = float(np.sqrt(2.0 * attach_radius_rel(robot)))
    dw = np.asarray(gen.angle) - np.asarray(out.wrap_angle)
    wrapped = np.asarray(out.lam) != 0
    assert np.all(np.abs(dw[wrapped] + half) <= 0.05 * half + 1e-12)
    assert np.all(dw[~wrapped] == 0)
    scale = float(np.max(np.abs(out.jacobian)))
    np.testing.assert_allclose(J_world, out.jacobian, rtol=0, atol=JAC_RTOL * scale)
    # Both paths flag the same samples (none on these trajectories), and end in the same state.
    np.testing.assert_array_equal(gen.valid, out.valid)
    back = tendon_wrap_state(sT_gen)
    for f in ("lam", "n", "ok"):
        np.testing.assert_array_equal(getattr(back, f), getattr(sT_link, f))
    return out, gen


@pytest.fixture(scope="module", params=["z", "tilted"])
def paper_run(request):
    name = request.param
    robot = wj.paper_robot()
    theta, R = wj.paper_trajectory(name, step_deg=0.5 if name == "z" else 0.25)
    assert len(R) == T
    state0 = wj.paper_initial_state(robot, None if name == "z" else R[0])
    return name, robot, R, state0, compare(robot, R, state0)


@pytest.mark.slow
def test_paper_trajectories_general_equals_link_rollout(paper_run):
    name, robot, R, state0, (out, gen) = paper_run
    assert np.all(out.valid)
    # The trajectories exercise the state: direction changes and revolutions.
    lam = np.asarray(out.lam)
    assert np.any(lam[1:] != lam[:-1])
    if name == "z":
        np.testing.assert_array_equal(gen.turns[-1], [2, 1, 0, 1])  # README, test_rollout.py


@jax.jit
def initial_tendon_state(robot, R0):
    return wj.tendon_state(robot_model(robot), robot_qpos(R0))


def random_robot(rng, m):
    az = rng.uniform(-np.pi, np.pi, m)
    rad = rng.uniform(15.0, 40.0, m)
    P = np.stack([rad * np.cos(az), rad * np.sin(az), rng.uniform(-10.0, 10.0, m)], -1)
    return wj.Robot(
        a=rng.uniform(0.5, 2.0), P=P, rA=rng.uniform(-np.pi, np.pi, m), h=rng.uniform(2, 30, m)
    )


def random_trajectory(rng, T):
    """Smooth random rotations: a spin of up to +-2.5 turns with a wobbling tilt."""
    s = np.linspace(0.0, 1.0, T)
    yaw = rng.uniform(-5 * np.pi, 5 * np.pi) * s + 0.3 * np.sin(2 * np.pi * rng.uniform(1, 3) * s)
    pitch = rng.uniform(0.0, 0.8) * np.sin(2 * np.pi * rng.uniform(0.5, 2) * s + rng.uniform(0, 6))
    roll = rng.uniform(0.0, 0.5) * np.sin(2 * np.pi * rng.uniform(0.5, 2) * s)
    return rot("z", yaw) @ rot("y", pitch) @ rot("x", roll)


@pytest.mark.slow
def test_random_robots_and_trajectories():
    rng = np.random.default_rng(9)
    changes = turns = 0
    for _ in range(4):
        robot = random_robot(rng, 4)
        R = random_trajectory(rng, T)
        # MuJoCo's memoryless choice at the start (side -> lam), some wraps one turn deeper.
        st = initial_tendon_state(robot, R[0])
        lam = -np.asarray(st.side)
        n = np.where(lam != 0, rng.integers(0, 2, lam.shape), 0)
        state0 = wj.initial_state(robot, R[0], lam, n)
        out, gen = compare(robot, R, state0)
        lam_t = np.asarray(out.lam)
        changes += int(np.sum(lam_t[1:] != lam_t[:-1]))
        turns += int(np.sum(np.asarray(out.n)[1:] != np.asarray(out.n)[:-1]))
    assert changes >= 8 and turns >= 6, (changes, turns)


def test_memoryless_side_is_minus_lam_of_the_short_way():
    """Independent of both rollouts: at poses where the straight cable cuts the link, MuJoCo's
    memoryless choice (the short way) is lam = sign(phi) (phi, beta from numpy geometry)."""
    rng = np.random.default_rng(3)
    robot = random_robot(rng, 6)
    model = robot_model(robot)
    a, P, rA, h = (np.asarray(x) for x in (robot.a, robot.P, robot.rA, robot.h))
    Q = rng.normal(size=(60, 4))
    Q /= np.linalg.norm(Q, axis=1, keepdims=True)
    sides = np.asarray(jax.jit(jax.vmap(lambda q: wj.tendon_state(model, q).side))(Q))
    seen = set()
    for q, side in zip(Q, sides, strict=True):
        R = np.asarray(quat_to_mat(jnp.asarray(q)))
        p = P @ R  # rows R^T P_i (link frame)
        x = np.cos(rA) * p[:, 0] + np.sin(rA) * p[:, 1]
        y = -np.sin(rA) * p[:, 0] + np.cos(rA) * p[:, 1]
        phi, beta = np.arctan2(y, x), np.arccos(a / np.hypot(x, y))
        clear = np.abs(np.abs(phi) - beta) > 1e-6
        expect = np.where(np.abs(phi) > beta, np.sign(phi), 0).astype(int)
        np.testing.assert_array_equal(side[clear], -expect[clear])
        seen |= set(expect[clear].tolist())
    assert seen == {-1, 0, 1}


@pytest.mark.slow
def test_world_jacobian_is_local_jacobian_times_R_transpose(paper_run):
    """d length / d omega_world by central differences of the general model's lengths along
    R -> exp([h e_k]_x) R (world-frame rotations), against J_local R^T."""
    name, robot, R, state0, (out, gen) = paper_run
    model = robot_model(robot)
    idx = np.arange(0, T, 60)
    eps = 1e-6
    steps = [expm_so3(s * eps * e) for e in np.eye(3) for s in (1.0, -1.0)]
    Rp = np.stack([[S @ R[t] for S in steps] for t in idx])  # (n, 6, 3, 3)
    st = tuple(np.asarray(getattr(gen, f))[idx] for f in ("side", "turns", "angle", "ok"))

    @jax.jit
    def lengths(Rp, st):
        def one(Rs, s):
            s = WrapSegmentState(*s)
            return jax.vmap(lambda R1: tendon_lengths(model, robot_qpos(R1), s).length)(Rs)

        return jax.vmap(one)(Rp, st)

    L = np.asarray(lengths(Rp, st))  # (n, 6, m)
    fd = np.stack([(L[:, 2 * k] - L[:, 2 * k + 1]) / (2 * eps) for k in range(3)], -1)
    J_world = np.asarray(world_jacobian(gen.jacobian, R))[idx]
    np.testing.assert_allclose(J_world, fd, rtol=0, atol=1e-7)
    np.testing.assert_allclose(J_world, np.asarray(out.jacobian)[idx], rtol=0, atol=1e-11)
    if name == "tilted":  # the local Jacobian itself is not the world one (the frames differ)
        assert np.max(np.abs(np.asarray(gen.jacobian)[idx] - fd)) > 1e-2


@pytest.mark.slow
def test_gradients_through_robot_model_equal_the_link_rollout():
    robot = wj.paper_robot()
    theta, R = wj.paper_trajectory("tilted", step_deg=5.0)
    state0 = wj.paper_initial_state(robot, R[0])

    def loss_link(r):
        return jnp.sum(wj.rollout(r, R, state0)[1].length ** 2)

    def loss_general(r):
        model = robot_model(r)
        out = wj.tendon_rollout(model, robot_qpos(R), robot_tendon_state(state0))[1]
        return jnp.sum(out.length**2)

    g_link = jax.jit(jax.grad(loss_link))(robot)
    g_gen = jax.jit(jax.grad(loss_general))(robot)
    for f in ("a", "P", "rA", "h"):
        ref = np.asarray(getattr(g_link, f))
        np.testing.assert_allclose(getattr(g_gen, f), ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))


def test_robot_qpos_round_trip():
    rng = np.random.default_rng(5)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = np.asarray(quat_to_mat(jnp.asarray(q)))
    # Also half turns (w = 0) and the identity, where the other Shepperd branches are taken.
    R = np.concatenate([R, rot("x", np.pi)[None], rot("y", np.pi)[None], np.eye(3)[None]])
    qq = np.asarray(jax.jit(robot_qpos)(R))
    back = np.asarray(jax.jit(quat_to_mat)(jnp.asarray(qq)))
    np.testing.assert_allclose(back, R, rtol=0, atol=2e-15)
    np.testing.assert_allclose(np.linalg.norm(qq, axis=1), 1.0, rtol=0, atol=1e-15)
    assert np.all(qq[:, 0] >= 0)


@pytest.mark.compile_budget(80)  # eager construction and checks of the layout
def test_model_layout():
    robot = wj.paper_robot()
    model = robot_model(robot)
    assert (model.nbody, model.nq, model.nv, model.nsite, model.ntendon, model.nwrap) == (
        2,
        4,
        3,
        8,
        4,
        4,
    )
    assert model.jnt_type == ("ball",) and model.wrap_type == ("cylinder",)
    assert model.tendon_names == ("cable1", "cable2", "cable3", "cable4")
    np.testing.assert_array_equal(model.site_pos[:4], robot.P)
    A = np.asarray(model.site_pos[4:])
    delta = float(attach_radius_rel(robot))
    assert 1e-14 < delta < 1e-12
    np.testing.assert_allclose(np.hypot(A[:, 0], A[:, 1]), 1.0 + delta, rtol=1e-15)
    np.testing.assert_allclose(np.arctan2(A[:, 1], A[:, 0]) % (2 * np.pi), robot.rA, atol=1e-15)
    np.testing.assert_array_equal(A[:, 2], robot.h)
    assert robot_model(robot.astype(jnp.float32)).site_pos.dtype == jnp.float32


def test_state_conversion_round_trip():
    s = wj.WrapState(
        lam=jnp.array([-1, 0, 1, 1]),
        n=jnp.array([2, 0, 0, 1]),
        w=jnp.array([13.0, 0.0, 1.5, 7.0]),
        ok=jnp.array([True, True, False, True]),
    )
    t = robot_tendon_state(s)
    np.testing.assert_array_equal(t.side, [1, 0, -1, -1])
    np.testing.assert_array_equal(t.turns, s.n)
    back = tendon_wrap_state(t)
    for f in s._fields:
        np.testing.assert_array_equal(getattr(back, f), getattr(s, f))


def test_bad_inputs():
    with pytest.raises(TypeError, match="robot: expected a wrapjax.Robot"):
        robot_model("paper")
    with pytest.raises(ValueError, match="Robot.L: a finite link"):
        robot_model(wj.paper_robot().replace(L=40.0))
    with pytest.raises(TypeError, match="state: expected a wrapjax.WrapState"):
        robot_tendon_state((1, 0, 0.0, True))
    with pytest.raises(TypeError, match="state: expected a wrapjax.TendonState"):
        tendon_wrap_state(wj.paper_initial_state())
    with pytest.raises(ValueError, match=r"R: expected shape \(\.\.\., 3, 3\)"):
        robot_qpos(np.eye(4))
