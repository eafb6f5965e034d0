"""Public functions called directly (not under the caller's jax.jit) compile once and reuse it.

Each public function that runs JAX numerics checks its inputs in Python and then runs one
module-level jitted function, cached by the model's structure (a pytree with static aux
data), shapes, dtypes and static options. So a second direct call with the same shapes (new
values) traces and compiles nothing, and repeated calls do not grow the process. Counted with
`jax.monitoring`: every jaxpr trace and every XLA compile (including an eager op's) records a
duration event.
"""

import contextlib
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wrapjax as wj
from tests.mjcf_models import SPOOL_XML

TRACE = "/jax/core/compile/jaxpr_trace_duration"
COMPILE = "/jax/core/compile/backend_compile_duration"


@contextlib.contextmanager
def compile_events():
    """The trace and compile events recorded inside the block (a list of event names)."""
    seen: list[str] = []

    def listener(name, *_, **__):
        if name in (TRACE, COMPILE):
            seen.append(name)

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def _block(x):
    return jax.tree_util.tree_map(
        lambda a: a.block_until_ready() if isinstance(a, jax.Array) else a, x
    )


@pytest.fixture(scope="module")
def spool():
    """The spool (tests/mjcf_models.py): one hinge, one cylinder wrap; two trajectories and
    two length samples of the same shapes, different values."""
    model = wj.load_mjcf(SPOOL_XML)
    dt = model.body_pos.dtype
    Qa = jnp.asarray(np.linspace(-2.5, 0.5, 30)[:, None], dt)
    Qb = jnp.asarray(np.linspace(-2.0, 1.0, 30)[:, None], dt)
    La = wj.tendon_kinematics_batch(model, Qa).lengths.length
    Lb = wj.tendon_kinematics_batch(model, Qb).lengths.length
    return model, (Qa, La), (Qb, Lb)


def _tendon_calls(model, Q, L):
    st0 = wj.tendon_state(model, Q[0])
    st9 = wj.tendon_state(model, Q[9])
    traj = wj.sweep_trajectory(model, 21)
    max_step = float(np.asarray(Q)[0, 0]) + 3.0  # a new value each time: traced, no recompile
    return {
        "tendon_rollout": lambda: wj.tendon_rollout(model, Q, st0),
        "tendon_rollout_max_step": lambda: wj.tendon_rollout(model, Q, st0, max_step_rad=max_step),
        "tendon_kinematics_batch": lambda: wj.tendon_kinematics_batch(model, Q),
        "tendon_kinematics_batch_sparse": lambda: wj.tendon_kinematics_batch(
            model, Q, sparse_jacobian=True, chunk=8
        ),
        "tendon_state": lambda: wj.tendon_state(model, Q[3]),
        "tendon_step_certificate": lambda: wj.tendon_step_certificate(model, Q),
        "tendon_step_bound": lambda: wj.tendon_step_bound(model, Q),
        "body_poses": lambda: wj.body_poses(model, Q[4]),
        "tendon_pose_from_lengths": lambda: wj.tendon_pose_from_lengths(model, L[10], st9, Q[9]),
        "tendon_pose_from_lengths_held": lambda: wj.tendon_pose_from_lengths(
            model, L[10], st9, Q[9], transitions=False
        ),
        "tendon_track": lambda: wj.tendon_track(model, L[:8], st0, Q[0]),
        "identify_tendon_state": lambda: wj.identify_tendon_state(model, L[10], starts=Q[:2]),
        "analyse_tendons": lambda: wj.analyse_tendons(model, traj),
    }  # fmt: skip


def _robot_calls(theta):
    robot = wj.paper_robot()
    R = wj.rot_z(jnp.asarray(theta, robot.P.dtype))
    state0 = wj.paper_initial_state()
    return {
        "rollout": lambda: wj.rollout(robot, R, state0),
        "rollout_substeps": lambda: wj.rollout(robot, R, state0, substeps=2),
        "step": lambda: wj.step(robot, state0, R[1]),
        "pose_kinematics": lambda: wj.pose_kinematics(robot, R[1], state0.lam, state0.w),
    }


SLOW_CALLS = ("tendon_track", "identify_tendon_state", "analyse_tendons")  # full tier
TENDON_CALLS = [
    "tendon_rollout", "tendon_rollout_max_step", "tendon_kinematics_batch",
    "tendon_kinematics_batch_sparse", "tendon_state", "tendon_step_certificate",
    "tendon_step_bound", "body_poses", "tendon_pose_from_lengths",
    pytest.param("tendon_pose_from_lengths_held", marks=pytest.mark.slow),
    *(pytest.param(n, marks=pytest.mark.slow) for n in SLOW_CALLS),
]  # fmt: skip
ROBOT_CALLS = ["rollout", "rollout_substeps", "step", "pose_kinematics"]


@pytest.mark.parametrize("name", TENDON_CALLS)
def test_second_direct_call_compiles_nothing_tendon(spool, name):
    model, (Qa, La), (Qb, Lb) = spool
    first, second = _tendon_calls(model, Qa, La)[name], _tendon_calls(model, Qb, Lb)[name]
    _block(first())
    with compile_events() as seen:
        _block(second())
    assert seen == [], f"{name}: {seen.count(TRACE)} traces, {seen.count(COMPILE)} compiles"


@pytest.mark.compile_budget(80)  # the first call: the program and eager setup (paper robot)
@pytest.mark.parametrize("name", ROBOT_CALLS)
def test_second_direct_call_compiles_nothing_link_robot(name):
    first = _robot_calls(np.linspace(0.0, 3.0, 40))[name]
    second = _robot_calls(np.linspace(0.5, 2.0, 40))[name]
    _block(first())
    with compile_events() as seen:
        _block(second())
    assert seen == [], f"{name}: {seen.count(TRACE)} traces, {seen.count(COMPILE)} compiles"


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def test_memory_is_flat_over_repeated_direct_calls(spool):
    """300 direct rollouts (tendon and link robot) after a warm-up: the resident set grows by
    less than 20 MB (re-traced and re-compiled, every call had kept ~MBs of executables)."""
    model, (Qa, _), _ = spool
    st0 = wj.tendon_state(model, Qa[0])
    robot_roll = _robot_calls(np.linspace(0.0, 3.0, 40))["rollout"]
    for _ in range(20):
        _block(wj.tendon_rollout(model, Qa, st0))
        _block(robot_roll())
    before = _rss_mb()
    for _ in range(300):
        _block(wj.tendon_rollout(model, Qa, st0))
        _block(robot_roll())
    assert _rss_mb() - before < 20.0


@pytest.mark.slow
def test_still_works_under_jit_vmap_and_grad(spool):
    model, (Qa, _), (Qb, _) = spool
    st0 = wj.tendon_state(model, Qa[0])
    direct = wj.tendon_rollout(model, Qa, st0)[1].length

    @jax.jit
    def batched(Qs):
        return jax.vmap(lambda Q: wj.tendon_rollout(model, Q, wj.tendon_state(model, Q[0])))(Qs)

    out = batched(jnp.stack([Qa, Qb]))[1]
    np.testing.assert_allclose(out.length[0], direct, rtol=1e-12, atol=0)

    def loss(m):
        return wj.tendon_rollout(m, Qa, st0)[1].length.sum()

    g = jax.grad(loss)(model)
    assert float(jnp.abs(g.wrap_radius).sum()) > 0
    g_jit = jax.jit(jax.grad(loss))(model)
    np.testing.assert_allclose(g_jit.wrap_radius, g.wrap_radius, rtol=1e-10)
