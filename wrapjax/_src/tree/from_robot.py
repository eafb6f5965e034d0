"""The paper's link robot as a general `Model` (issue 9, item 5).

`robot_model(robot)` builds the `Model` of a `Robot`: one body (the link) on a ball joint at the
origin, whose qpos is the unit quaternion (w, x, y, z) of the link rotation `R` (link to world);
a cylinder wrap surface of radius `a` along the link's z axis; per cable `i` a world site at
`P_i` (named ``base{i}``, 1-based), a link site at the attachment
`A_i = (a cos rA_i, a sin rA_i, h_i)` (``attach{i}``) and a spatial tendon ``cable{i}``:
``base{i}`` -> cylinder -> ``attach{i}``. The general `tendon_rollout` on it reproduces the link
robot's `rollout` (lengths, wrap states, Jacobians; tests/test_robot_model.py).

State conventions (written down once here):

* the link robot's `WrapState` has, per cable, `lam` = +1 when the helix turns about +z_i
  (counter-clockwise seen from the link's +z) going from the attachment `A_i` to the leave point
  `B_i`, -1 the other way, 0 free; `w` the wrap angle (xy arc angle) and `n = floor(w / 2 pi)`;
* the cylinder kernel's `side` is the way the segment turns about the cylinder's local +z going
  from its first point `p0` to its second `p1`. The tendon runs from `P_i` (`p0`) to `A_i`
  (`p1`), i.e. from `B_i` to `A_i` on the surface, the opposite way to the helix parameter of
  the link robot, so ``side = -lam``; ``turns = n`` and ``angle = w`` (both count the same arc).

Jacobians: the link robot's `rollout` gives d length / d omega with omega the WORLD-frame angular
velocity of the link; `tendon_rollout` gives MuJoCo's ten_J, d length / d qvel, where a ball
joint's qvel is the angular velocity in the LOCAL (link) frame, omega = R omega_local. So
``J_world = J_local R^T`` (`world_jacobian`).

The attachment lies on the cylinder (the kernel's limit case), so a rounding error of the frame
transformations (site to world and back into the cylinder's frame) can put it a few ulps inside.
`robot_model` therefore places the attachment site at radius ``a (1 + delta)`` with
``delta = ATTACH_ROUNDING_FACTOR eps (1 + max |h| / a)`` (`attach_radius_rel`; eps of the robot's
float dtype; 9e-14 for the paper robot in float64; the round trip's error measured on random
rotations is below 3 eps (1 + max |h| / a)). The kernel's wrap angle then differs from the link
robot's `w` by the tangent half-angle of that point, ``acos(1 / (1 + delta)) ~ sqrt(2 delta)``
(4.2e-7 rad for the paper robot), a wrapped length by ``O(a delta^1.5)`` and a free length by
``O(a delta)``: far below 1e-12 relative in float64; the discrete states (side, turns) are the
link robot's except within ``sqrt(2 delta)`` of a transition.
"""

from __future__ import annotations

import contextlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.robot import Robot
from wrapjax._src.state import WrapState
from wrapjax._src.tendon.rollout import TendonState
from wrapjax._src.tree.model import _LEAVES, Model, PathElement

__all__ = [
    "ATTACH_ROUNDING_FACTOR",
    "attach_radius_rel",
    "robot_model",
    "robot_qpos",
    "robot_tendon_state",
    "tendon_wrap_state",
    "world_jacobian",
]

# Outward offset of the attachment sites in units of eps (1 + max |h| / a) (see the module doc):
# above the rounding of the site -> world -> cylinder frame round trip (measured: < 3 of these
# units), far below any tolerance on lengths.
ATTACH_ROUNDING_FACTOR = 16.0


def attach_radius_rel(robot: Robot) -> jax.Array:
    """The relative outward offset ``delta`` of `robot_model`'s attachment sites (module doc)."""
    a = jax.lax.stop_gradient(robot.a)
    h = jax.lax.stop_gradient(robot.h)
    eps = float(jnp.finfo(robot.P.dtype).eps)
    return ATTACH_ROUNDING_FACTOR * eps * (1.0 + jnp.max(jnp.abs(h)) / a)


def _check_robot(robot: Any) -> None:
    if not isinstance(robot, Robot):
        raise TypeError(f"robot: expected a wrapjax.Robot, got {type(robot).__name__}")
    if robot.L is not None:
        raise ValueError(
            "Robot.L: a finite link is not represented by the general model (its cylinder is "
            "infinite, as MuJoCo's wrap); build the robot without L (robot.replace(L=None))"
        )


def _is_traced(*xs) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


def robot_model(robot: Robot) -> Model:
    """The link robot as a general `Model` (see the module doc for its layout).

    Differentiable: under `jit`/`grad` (a traced robot) the model is assembled from the robot's
    arrays without validation, so gradients flow from tendon outputs to `P`, `rA`, `h` and `a`.

    Args:
        robot: the robot (an infinite link: `robot.L` must be None).

    Returns:
        A `Model` with 2 bodies (world, "link"), one ball joint "ball" (nq = 4, nv = 3), 2m
        sites (``base1..m`` in the world, ``attach1..m`` on the link), one cylinder "link" and m
        tendons ``cable1..m`` (tendon i = cable i + 1, wrap segment i the same cable).

    Raises:
        TypeError: if `robot` is not a `Robot`.
        ValueError: for a finite link (`Robot.L`).
    """
    _check_robot(robot)
    m = robot.m
    tendons = tuple(
        (PathElement("site", i), PathElement("wrap", 0), PathElement("site", m + i))
        for i in range(m)
    )
    static = dict(
        body_parent=(-1, 0),
        jnt_type=("ball",),
        jnt_body=(1,),
        site_body=(0,) * m + (1,) * m,
        wrap_type=("cylinder",),
        wrap_body=(1,),
        tendons=tendons,
        body_names=("world", "link"),
        jnt_names=("ball",),
        site_names=tuple(f"base{i + 1}" for i in range(m))
        + tuple(f"attach{i + 1}" for i in range(m)),
        wrap_names=("link",),
        tendon_names=tuple(f"cable{i + 1}" for i in range(m)),
    )
    traced = _is_traced(robot)
    with contextlib.nullcontext() if traced else jax.ensure_compile_time_eval():
        a = robot.a
        dt = robot.P.dtype
        r_site = a * (1.0 + attach_radius_rel(robot))
        A = jnp.stack([r_site * jnp.cos(robot.rA), r_site * jnp.sin(robot.rA), robot.h], axis=-1)
        site_pos = jnp.concatenate([robot.P, A], axis=0).astype(dt)
        # The cylinder's centre on the axis (any point of it gives the same wrap): the middle of
        # the attachments' span from the joint, so that a viewer shows the link where it is.
        zc = 0.5 * (jnp.minimum(jnp.min(robot.h), 0.0) + jnp.maximum(jnp.max(robot.h), 0.0))
        wrap_pos = jnp.stack([jnp.zeros((), dt), jnp.zeros((), dt), zc.astype(dt)])[None, :]
        arrays = dict(
            body_pos=jnp.zeros((2, 3), dt),
            body_quat=jnp.tile(jnp.asarray([1.0, 0.0, 0.0, 0.0], dt), (2, 1)),
            jnt_axis=jnp.asarray([[0.0, 0.0, 1.0]], dt),
            jnt_pos=jnp.zeros((1, 3), dt),
            jnt_range=jnp.zeros((1, 2), dt),
            qpos0=jnp.asarray([1.0, 0.0, 0.0, 0.0], dt),
            site_pos=site_pos,
            site_quat=jnp.tile(jnp.asarray([1.0, 0.0, 0.0, 0.0], dt), (2 * m, 1)),
            wrap_pos=wrap_pos,
            wrap_quat=jnp.asarray([[1.0, 0.0, 0.0, 0.0]], dt),
            wrap_radius=jnp.reshape(a, (1,)).astype(dt),
            pulley_divisor=jnp.zeros((0,), dt),
            path_capstan=jnp.zeros((3 * m,), dt),
            fixed_coef=jnp.zeros((0,), dt),
            spool_angle=jnp.zeros((0,), dt),
        )
    if not traced:
        with jax.ensure_compile_time_eval():
            model = Model(
                **static, jnt_limited=(False,), **{k: np.asarray(v) for k, v in arrays.items()}
            )
            # Keep the robot's dtype (the constructor stores JAX's default float).
            return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dt), model)
    # Traced (under jit/grad): the structure of a concrete model of the same layout, the
    # robot's traced arrays as its leaves (the constructor's validation needs concrete values).
    with jax.ensure_compile_time_eval():
        template = _template(static, {k: v.shape for k, v in arrays.items()})
    treedef = jax.tree_util.tree_structure(template)
    return jax.tree_util.tree_unflatten(treedef, [arrays[k] for k in _LEAVES])


def _template(static: dict, shapes: dict) -> Model:
    """A valid concrete `Model` with the given structure (NumPy arrays, values irrelevant)."""
    m = len(static["tendons"])
    P = np.zeros((m, 3))
    P[:, 0] = 10.0
    A = np.zeros((m, 3))
    A[:, 0] = 1.0
    arrays = {k: np.zeros(v) for k, v in shapes.items()}
    arrays.update(
        body_quat=np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)),
        jnt_axis=np.array([[0.0, 0.0, 1.0]]),
        qpos0=np.array([1.0, 0.0, 0.0, 0.0]),
        site_pos=np.concatenate([P, A]),
        site_quat=np.tile([1.0, 0.0, 0.0, 0.0], (2 * m, 1)),
        wrap_quat=np.array([[1.0, 0.0, 0.0, 0.0]]),
        wrap_radius=np.ones(1),
    )
    return Model(**static, jnt_limited=(False,), **arrays)


def robot_qpos(R: Any) -> jax.Array:
    """qpos of `robot_model` (the ball joint's unit quaternion (w, x, y, z)) for rotations R.

    Shepperd's method (the largest of the four candidate divisors), so accurate to rounding for
    every rotation; `quat_to_mat(robot_qpos(R)) = R` to ~1e-16.

    Args:
        R: (..., 3, 3) link-to-world rotations.

    Returns:
        (..., 4) unit quaternions with w >= 0.
    """
    R = jnp.asarray(R)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R: expected shape (..., 3, 3), got {R.shape}")
    r = [[R[..., i, j] for j in range(3)] for i in range(3)]
    tr = r[0][0] + r[1][1] + r[2][2]
    cand = jnp.stack([tr, r[0][0], r[1][1], r[2][2]], axis=-1)
    k = jnp.argmax(cand, axis=-1)

    def safe(x):
        return jnp.sqrt(jnp.maximum(x, 1e-300))

    # Four formulas, each exact where its divisor is the largest.
    s0 = 2.0 * safe(1.0 + tr)
    q0 = jnp.stack(
        [0.25 * s0, (r[2][1] - r[1][2]) / s0, (r[0][2] - r[2][0]) / s0, (r[1][0] - r[0][1]) / s0],
        -1,
    )
    s1 = 2.0 * safe(1.0 + r[0][0] - r[1][1] - r[2][2])
    q1 = jnp.stack(
        [(r[2][1] - r[1][2]) / s1, 0.25 * s1, (r[0][1] + r[1][0]) / s1, (r[0][2] + r[2][0]) / s1],
        -1,
    )
    s2 = 2.0 * safe(1.0 - r[0][0] + r[1][1] - r[2][2])
    q2 = jnp.stack(
        [(r[0][2] - r[2][0]) / s2, (r[0][1] + r[1][0]) / s2, 0.25 * s2, (r[1][2] + r[2][1]) / s2],
        -1,
    )
    s3 = 2.0 * safe(1.0 - r[0][0] - r[1][1] + r[2][2])
    q3 = jnp.stack(
        [(r[1][0] - r[0][1]) / s3, (r[0][2] + r[2][0]) / s3, (r[1][2] + r[2][1]) / s3, 0.25 * s3],
        -1,
    )
    kk = k[..., None]
    q = jnp.where(kk == 0, q0, jnp.where(kk == 1, q1, jnp.where(kk == 2, q2, q3)))
    q = q * jnp.where(q[..., :1] < 0, -1.0, 1.0)
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def robot_tendon_state(state: WrapState) -> TendonState:
    """The link robot's `WrapState` as the `TendonState` of `robot_model` (wrap order = cables).

    ``side = -lam``, ``turns = n``, ``angle = w``, ``ok = ok`` (see the module doc). Elementwise
    over any batch shape.
    """
    if not isinstance(state, WrapState):
        raise TypeError(f"state: expected a wrapjax.WrapState, got {type(state).__name__}")
    return TendonState(
        side=(-jnp.asarray(state.lam)).astype(jnp.int32),
        turns=jnp.asarray(state.n).astype(jnp.int32),
        angle=jnp.asarray(state.w),
        ok=jnp.asarray(state.ok, bool),
    )


def tendon_wrap_state(state: TendonState) -> WrapState:
    """The inverse of `robot_tendon_state`: a `TendonState` of `robot_model` as a `WrapState`."""
    if not isinstance(state, TendonState):
        raise TypeError(f"state: expected a wrapjax.TendonState, got {type(state).__name__}")
    return WrapState(
        lam=(-jnp.asarray(state.side)).astype(jnp.int32),
        n=jnp.asarray(state.turns).astype(jnp.int32),
        w=jnp.asarray(state.angle),
        ok=jnp.asarray(state.ok, bool),
    )


def world_jacobian(jacobian_local: Any, R: Any) -> jax.Array:
    """d length / d omega (world frame) from `robot_model`'s ten_J (local angular velocity).

    Args:
        jacobian_local: (..., m, 3) dL/dqvel of the ball joint.
        R: (..., 3, 3) link-to-world rotations.

    Returns:
        (..., m, 3) ``J_local R^T``, comparable to `RolloutOutput.jacobian`.
    """
    J = jnp.asarray(jacobian_local)
    R = jnp.asarray(R)
    return jnp.sum(J[..., :, None, :] * R[..., None, :, :], axis=-1)
