"""Gradient-based design of a robot's anchor points with optax (`wrapjax.design`).

Typical use::

    import optax, wrapjax
    from wrapjax import design

    robot = wrapjax.paper_robot()
    target = design.cone_target(45.0)                      # poses to serve, as a path
    objective = design.closure_objective(target)           # smooth loss, robot -> scalar
    box = design.Constraints(P_lo=(-40, -40, -5), P_hi=(40, 40, 5), h_lo=5, h_hi=35)
    new, hist = design.optimize(robot, objective, steps=200, constraints=box)
    design.compare(robot, new, objective, target)          # smooth and exact, before/after

How the wrap state is handled
-----------------------------
Which way each cable is wrapped (and how many turns) is history, and it depends on the
design: moving a base point moves the tangent points. The objectives therefore take a
`Target` (a path of poses plus a *rule* for the state at its first pose: fixed directions
`lam0` and revolution counts `n0`, wrap angle from the geometry of the current design) and
rebuild the whole state sequence from the current design at every evaluation, inside `jit`,
with `wrapjax.rollout`. Nothing has to be recomputed outside `jit` between steps. The state is
gradient-free, so each step follows the gradient of the active smooth branch (see
`wrapjax._src.design.objectives`); the non-smooth truth is measured separately by
`closure_fraction`.

Constraints are enforced by projection after every update (`Constraints.project`): base points
are clipped into a box, heights into an interval (the link `[0, L]` by default when the robot
has a length), the radius into an interval. Fields that are not design variables (`params`)
are held fixed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from wrapjax._src.design.objectives import (
    RolloutObjective,
    Target,
    box_penalty,
    closure_fraction,
    closure_objective,
    cone_target,
    height_penalty,
    pose_margin,
    structure_matrices,
    target_rollout,
    tension_spread_objective,
    weighted_sum,
    winch_travel_objective,
    wrench_closure_mask,
)
from wrapjax._src.robot import _FIELDS, Robot, _unflatten

__all__ = [
    "Constraints",
    "DesignHistory",
    "RolloutObjective",
    "Target",
    "box_penalty",
    "closure_fraction",
    "closure_objective",
    "compare",
    "cone_target",
    "height_penalty",
    "optimize",
    "paper_task",
    "PAPER_TASK_DESCRIPTION",
    "DesignTask",
    "pose_margin",
    "structure_matrices",
    "target_rollout",
    "tension_spread_objective",
    "weighted_sum",
    "winch_travel_objective",
    "wrench_closure_mask",
]

_DESIGNABLE = ("a", "P", "rA", "h")


def _tree_norm(tree: Any) -> jax.Array:
    leaves = jax.tree_util.tree_leaves(tree)
    return jnp.sqrt(sum(jnp.sum(x * x) for x in leaves))


def _with_fields(robot: Robot, **changes: Any) -> Robot:
    """A Robot with some fields replaced, without validation (works under jit)."""
    return _unflatten(None, tuple(changes.get(f, getattr(robot, f)) for f in _FIELDS))


@dataclasses.dataclass(frozen=True)
class Constraints:
    """Allowed region of the design, enforced by projection (clipping) after every step.

    Every bound broadcasts against its field and None means unbounded.

    Attributes:
        P_lo, P_hi: box of the base points: (3,) per axis, or (m, 3) per cable.
        h_lo, h_hi: attachment heights: scalar or (m,). With `h_hi=None` and a robot of finite
            length `L`, `h_hi = L`; with `h_lo=None` and a finite link, `h_lo = 0`.
        a_lo, a_hi: cylinder radius.
    """

    P_lo: Any = None
    P_hi: Any = None
    h_lo: Any = None
    h_hi: Any = None
    a_lo: Any = None
    a_hi: Any = None

    def project(self, robot: Robot) -> Robot:
        """The nearest robot inside the box (jittable; not validated)."""

        def clip(x, lo, hi):
            if lo is not None:
                x = jnp.maximum(x, jnp.asarray(lo, x.dtype))
            if hi is not None:
                x = jnp.minimum(x, jnp.asarray(hi, x.dtype))
            return x

        h_lo, h_hi = self.h_lo, self.h_hi
        if robot.L is not None:
            h_lo = 0.0 if h_lo is None else h_lo
            h_hi = robot.L if h_hi is None else jnp.minimum(h_hi, robot.L)
        return _with_fields(
            robot,
            P=clip(robot.P, self.P_lo, self.P_hi),
            h=clip(robot.h, h_lo, h_hi),
            a=clip(robot.a, self.a_lo, self.a_hi),
        )

    def violation(self, robot: Robot) -> float:
        """Largest amount by which `robot` leaves the region (0 inside), NumPy."""
        proj = self.project(robot)
        return float(
            max(
                np.max(np.abs(np.asarray(getattr(robot, f)) - np.asarray(getattr(proj, f))))
                for f in ("P", "h", "a")
            )
        )


class DesignHistory(NamedTuple):
    """What `optimize` records.

    Attributes:
        objective: (steps + 1,) objective at every iterate: the initial design (after its
            projection onto the constraints) first, the returned design last.
        grad_norm: (steps,) norm of the (masked) gradient at each step.
    """

    objective: np.ndarray
    grad_norm: np.ndarray


def optimize(
    robot: Robot,
    objective: Callable[[Robot], jax.Array],
    *,
    steps: int,
    optimizer: optax.GradientTransformation | None = None,
    constraints: Constraints | None = None,
    params: Sequence[str] = ("P", "h"),
    progress: bool = True,
    callback: Callable[[int, Robot, float], Any] | None = None,
) -> tuple[Robot, DesignHistory]:
    """Minimises `objective(robot)` over the fields `params` with an optax optimiser.

    Each step (jitted, compiled once) evaluates the objective and its gradient, zeroes the
    gradient of the fixed fields, applies the optimiser's update, projects the result onto
    `constraints` and restores the fixed fields exactly.

    Args:
        robot: the initial design (a validated `Robot`).
        objective: jittable, differentiable `robot -> scalar` loss (e.g. `closure_objective`).
        steps: number of updates (>= 0).
        optimizer: an optax optimiser (default `optax.adam(0.05)`; adam's learning rate is
            roughly the step of every coordinate, in the robot's length unit or rad).
            Optimisers with extra arguments (`optax.lbfgs()`) get `value`, `grad` and
            `value_fn=objective`.
        constraints: allowed region (`Constraints`); None = only the link's `[0, L]` for `h`.
        params: the design variables, a subset of ("a", "P", "rA", "h").
        progress: show a tqdm progress bar (on stderr).
        callback: called as `callback(k, robot_k, objective_k)` after each step `k = 1..steps`
            with the projected iterate (e.g. to check or record it).

    Returns:
        `(new_robot, history)`: the final design, validated by `Robot(...)` (so it can be
        saved and loaded), and its `DesignHistory`.

    Raises:
        ValueError: bad `steps` or `params`, a non-finite objective, or a final design that
            does not validate (e.g. a base point moved into the cylinder: tighten the box).
    """
    if not isinstance(steps, int) or steps < 0:
        raise ValueError(f"steps: expected an integer >= 0, got {steps!r}")
    params = tuple(params)
    bad = [p for p in params if p not in _DESIGNABLE]
    if bad or not params:
        raise ValueError(f"params: expected a non-empty subset of {_DESIGNABLE}, got {params}")
    optimizer = optax.adam(0.05) if optimizer is None else optimizer
    constraints = Constraints() if constraints is None else constraints
    fixed = tuple(f for f in _DESIGNABLE if f not in params)

    def restore(new: Robot, old: Robot) -> Robot:
        return _with_fields(new, **{f: getattr(old, f) for f in fixed})

    def mask(g: Robot) -> Robot:
        return _with_fields(g, **{f: jnp.zeros_like(getattr(g, f)) for f in fixed})

    value_and_grad = jax.value_and_grad(objective)
    # optax's line-search optimisers (e.g. optax.lbfgs()) need the value and the function.
    extra_args = isinstance(optimizer, optax.GradientTransformationExtraArgs)

    # Two compiled pieces: the masked value and gradient (also used for the final value) and
    # the update with the projection.
    @jax.jit
    def evaluate(rob: Robot):
        val, g = value_and_grad(rob)
        g = mask(g)
        return val, g, _tree_norm(g)

    @jax.jit
    def update(rob: Robot, opt_state, val, g):
        if extra_args:
            updates, opt_state = optimizer.update(
                g, opt_state, rob, value=val, grad=g, value_fn=objective
            )
        else:
            updates, opt_state = optimizer.update(g, opt_state, rob)
        new = restore(constraints.project(optax.apply_updates(rob, updates)), rob)
        return new, opt_state

    current = restore(constraints.project(robot), robot)
    opt_state = optimizer.init(current)
    values, norms = [], []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=steps, desc="design", leave=False)
    try:
        for k in range(steps):
            val, g, gn = evaluate(current)
            current, opt_state = update(current, opt_state, val, g)
            val = float(val)
            if not np.isfinite(val):
                raise ValueError(f"optimize: the objective is not finite at step {k} ({val})")
            values.append(val)
            norms.append(float(gn))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(objective=f"{val:.5g}")
            if callback is not None:
                callback(k + 1, current, val)
    finally:
        if bar is not None:
            bar.close()
    values.append(float(evaluate(current)[0]))
    final = Robot(
        a=current.a, P=current.P, rA=current.rA, h=current.h, L=current.L, dtype=robot.P.dtype
    )
    return final, DesignHistory(np.asarray(values), np.asarray(norms))


def compare(
    before: Robot,
    after: Robot,
    objective: Callable[[Robot], jax.Array],
    target: Target,
    *,
    objective_values: Sequence[float] | None = None,
) -> dict:
    """Smooth objective and exact wrench-closure fraction of two designs, as plain data.

    Args:
        before, after: the two designs.
        objective: the smooth objective.
        target: the poses of the exact measure (`closure_fraction`).
        objective_values: the objective's (before, after) if already known (e.g.
            `history.objective[[0, -1]]`), which saves compiling it again.

    Returns:
        `{"objective": [before, after], "measure": {"name": "wrench_closure_fraction",
        "before": x, "after": y, "samples": T}}`.
    """
    if objective_values is None:
        f = jax.jit(objective)
        objective_values = (f(before), f(after))
    return {
        "objective": [float(v) for v in objective_values],
        "measure": {
            "name": "wrench_closure_fraction",
            "before": closure_fraction(before, target),
            "after": closure_fraction(after, target),
            "samples": int(target.R.shape[0]),
        },
    }


PAPER_TASK_DESCRIPTION = (
    "paper robot; target: link axis on a 45 deg cone about Z, R = Rz(psi) Ry(45 deg) Rz(-psi), "
    "psi = 0..360 deg (121 samples), from the Table 4 directions (cables 1, 3 wrapped, n = 0); "
    "design variables P in the box |x|, |y| <= 45, 0 <= z <= 10 cm and h in [5, 35] cm; "
    "objective: smooth wrench-closure hinge (margin 0.05), adam(0.2); "
    "measure: exact wrench-closure fraction of the 121 poses"
)


class DesignTask(NamedTuple):
    """A documented design problem: what `wrapjax design --paper` runs.

    Attributes:
        description: one paragraph, for reports.
        robot: the initial design.
        target: the target path and its initial-state rule.
        objective: the smooth loss.
        constraints: the allowed region.
        params: the design variables.
        steps: number of optimiser steps.
        optimizer: the optax optimiser.
    """

    description: str
    robot: Robot
    target: Target
    objective: Callable[[Robot], jax.Array]
    constraints: Constraints
    params: tuple
    steps: int
    optimizer: optax.GradientTransformation


def paper_task(steps: int = 150, dtype: Any = None) -> DesignTask:
    """The default design task on the paper's robot (`wrapjax design --paper`).

    Task: keep the link wrench closure while its axis sweeps a 45 deg cone about the world
    Z-axis (`cone_target(45)`: `R = Rz(psi) Ry(45 deg) Rz(-psi)`, psi = 0..360 deg, 121
    samples), starting from the Table 4 wrap directions (cables 1 and 3 wrapped, n = 0).
    Design variables: the base points `P` (in the box |x|, |y| <= 45, 0 <= z <= 10 cm, a
    frame around the paper's base plane z = 0) and the heights `h` (in [5, 35] cm).
    Objective: `closure_objective` (smooth hinge, margin 0.05). The paper robot serves about
    77% of these poses; the measure reported is the exact fraction.
    """
    from wrapjax._src.paper import PAPER_LAM0, paper_robot

    robot = paper_robot(dtype=dtype)
    target = cone_target(45.0, count=121, lam0=PAPER_LAM0)
    constraints = Constraints(
        P_lo=(-45.0, -45.0, 0.0), P_hi=(45.0, 45.0, 10.0), h_lo=5.0, h_hi=35.0
    )
    return DesignTask(
        description=PAPER_TASK_DESCRIPTION,
        robot=robot,
        target=target,
        objective=closure_objective(target),
        constraints=constraints,
        params=("P", "h"),
        steps=steps,
        optimizer=optax.adam(0.2),
    )
