"""The optax design loop, constraints, measures and default tasks behind `wrapjax.design`.

The overview (typical use, how the wrap state is handled, constraints) is the docstring of
the public module `wrapjax/design.py`.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from wrapjax._src.design.objectives import (
    Measure,
    RolloutObjective,
    Target,
    box_penalty,
    check_objective,
    closure_fraction,
    closure_measure,
    closure_objective,
    cone_target,
    height_penalty,
    pose_margin,
    structure_matrices,
    target_rollout,
    tension_spread_objective,
    weighted_sum,
    winch_travel,
    winch_travel_objective,
    wrench_closure_mask,
)
from wrapjax._src.robot import Robot
from wrapjax._src.state import WrapState

__all__ = [
    "Constraints",
    "DesignHistory",
    "DesignResult",
    "DesignTask",
    "Measure",
    "OBJECTIVES",
    "OptimizeResult",
    "PAPER_TASK_DESCRIPTION",
    "RolloutObjective",
    "Target",
    "box_penalty",
    "closure_fraction",
    "closure_objective",
    "compare",
    "cone_target",
    "default_constraints",
    "default_learning_rate",
    "design_task",
    "height_penalty",
    "objective_by_name",
    "optimize",
    "paper_task",
    "pose_margin",
    "run_task",
    "structure_matrices",
    "target_rollout",
    "tension_spread_objective",
    "weighted_sum",
    "winch_travel_objective",
    "wrench_closure_mask",
]

_DESIGNABLE = ("a", "P", "rA", "h")

#: Default adam learning rate as a fraction of the robot's size (largest |P| coordinate).
LEARNING_RATE_FRACTION = 0.005
#: Default base-point box: the bounding box of P grown by this fraction of the largest |P|.
BOX_GROWTH_FRACTION = 0.15


def _tree_norm(tree: Any) -> jax.Array:
    leaves = jax.tree_util.tree_leaves(tree)
    return jnp.sqrt(sum(jnp.sum(x * x) for x in leaves))


def _with_fields(robot: Robot, **changes: Any) -> Robot:
    """A Robot with some fields replaced, without validation (works under jit)."""
    return robot.replace_unchecked(**changes)


def _robot_size(robot: Robot) -> float:
    """The robot's length scale: the largest |P| coordinate (or the radius if larger)."""
    return max(float(np.abs(np.asarray(robot.P, np.float64)).max()), float(np.asarray(robot.a)))


def default_learning_rate(robot: Robot) -> float:
    """adam's default learning rate for `robot`: 0.5% of its size per step.

    The size is the largest |P| coordinate (length unit of the robot), so the same robot in
    metres or in centimetres takes the same steps relative to its size (adam's step is
    roughly the learning rate in every coordinate).
    """
    return LEARNING_RATE_FRACTION * _robot_size(robot)


def _bound(name: str, value: Any, shapes: str, ok_ndim: tuple[int, ...], last: int | None):
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"Constraints.{name}: expected numbers ({shapes}), got {value!r}"
        ) from None
    if arr.ndim not in ok_ndim or (last is not None and arr.ndim > 0 and arr.shape[-1] != last):
        raise ValueError(f"Constraints.{name}: expected shape {shapes}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"Constraints.{name}: expected finite numbers, got {arr.tolist()}")
    return arr


@dataclasses.dataclass(frozen=True)
class Constraints:
    """Allowed region of the design, enforced by projection (clipping) after every step.

    Every bound broadcasts against its field and None means unbounded. The bounds are checked
    when the object is made (shapes, finite, `lo <= hi`) and against a robot by `check`.

    Attributes:
        P_lo, P_hi: box of the base points: (3,) per axis, or (m, 3) per cable.
        h_lo, h_hi: attachment heights: scalar or (m,). With `h_hi=None` and a robot of finite
            length `L`, `h_hi = L`; with `h_lo=None` and a finite link, `h_lo = 0`.
        a_lo, a_hi: cylinder radius (scalars).
    """

    P_lo: Any = None
    P_hi: Any = None
    h_lo: Any = None
    h_hi: Any = None
    a_lo: Any = None
    a_hi: Any = None

    def __post_init__(self):
        P_lo = _bound("P_lo", self.P_lo, "(3,) or (m, 3)", (1, 2), 3)
        P_hi = _bound("P_hi", self.P_hi, "(3,) or (m, 3)", (1, 2), 3)
        h_lo = _bound("h_lo", self.h_lo, "() or (m,)", (0, 1), None)
        h_hi = _bound("h_hi", self.h_hi, "() or (m,)", (0, 1), None)
        a_lo = _bound("a_lo", self.a_lo, "()", (0,), None)
        a_hi = _bound("a_hi", self.a_hi, "()", (0,), None)
        if P_lo is not None and P_hi is not None:
            try:
                lo, hi = np.broadcast_arrays(P_lo, P_hi)
            except ValueError:
                raise ValueError(
                    f"Constraints.P_lo, P_hi: shapes {P_lo.shape} and {P_hi.shape} differ"
                ) from None
            bad = np.argwhere(lo > hi)
            if bad.size:
                idx = tuple(bad[0])
                axis = "xyz"[idx[-1]]
                who = f" for cable {idx[0] + 1}" if lo.ndim == 2 else ""
                raise ValueError(
                    f"Constraints.P_lo > P_hi on axis {axis}{who}: {lo[idx]:g} > {hi[idx]:g} "
                    "(an empty box)"
                )
        for field, lo, hi in (("h", h_lo, h_hi), ("a", a_lo, a_hi)):
            if lo is not None and hi is not None:
                try:
                    lo_b, hi_b = np.broadcast_arrays(lo, hi)
                except ValueError:
                    raise ValueError(
                        f"Constraints.{field}_lo, {field}_hi: shapes {lo.shape} and {hi.shape} "
                        "differ"
                    ) from None
                bad = np.argwhere(np.atleast_1d(lo_b > hi_b))
                if bad.size:
                    i = int(bad[0][0])
                    who = f" for cable {i + 1}" if lo_b.ndim == 1 else ""
                    raise ValueError(
                        f"Constraints.{field}_lo > {field}_hi{who}: "
                        f"{np.atleast_1d(lo_b)[i]:g} > {np.atleast_1d(hi_b)[i]:g} "
                        "(a reversed range)"
                    )

    def check(self, robot: Robot) -> None:
        """Raises ValueError when the bounds do not fit `robot` (cable count, the link [0, L])."""
        m = robot.m
        for name in ("P_lo", "P_hi"):
            v = getattr(self, name)
            if v is not None and np.ndim(v) == 2 and np.shape(v)[0] != m:
                raise ValueError(
                    f"Constraints.{name}: expected (3,) or ({m}, 3), got {np.shape(v)}"
                )
        for name in ("h_lo", "h_hi"):
            v = getattr(self, name)
            if v is not None and np.ndim(v) == 1 and np.shape(v)[0] != m:
                raise ValueError(f"Constraints.{name}: expected () or ({m},), got {np.shape(v)}")
        if robot.L is not None:
            L = float(np.asarray(robot.L))
            lo = 0.0 if self.h_lo is None else np.max(np.asarray(self.h_lo, np.float64))
            hi = L if self.h_hi is None else min(L, np.min(np.asarray(self.h_hi, np.float64)))
            if lo > L:
                raise ValueError(
                    f"Constraints.h_lo = {lo:g} > L = {L:g}: no height on the link is allowed"
                )
            if hi < 0.0:
                raise ValueError(
                    f"Constraints.h_hi = {hi:g} < 0: no height on the link [0, L] is allowed"
                )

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


def default_constraints(robot: Robot) -> Constraints:
    """The default design region of `robot` (what `wrapjax design ROBOT.toml` uses).

    Base points: their bounding box grown on every side by 15% of the robot's size (the
    largest |P| coordinate). Heights: the link `[0, L]`, or `[min(0, min h), 1.5 max |h|]`
    without a length. The radius is not bounded. The robot is inside this region.
    """
    P = np.asarray(robot.P, dtype=np.float64)
    grow = BOX_GROWTH_FRACTION * _robot_size(robot)
    h = np.asarray(robot.h, dtype=np.float64)
    if robot.L is not None:
        h_lo, h_hi = 0.0, float(np.asarray(robot.L))
    else:
        h_lo, h_hi = min(0.0, float(h.min())), 1.5 * float(np.abs(h).max())
    return Constraints(P_lo=P.min(axis=0) - grow, P_hi=P.max(axis=0) + grow, h_lo=h_lo, h_hi=h_hi)


class DesignHistory(NamedTuple):
    """What `optimize` records.

    Iterate 0 is the initial design projected onto the constraints; iterate k (1..steps) the
    design after k updates. The returned design is the best iterate: by the measure when
    there is one (ties broken by the smaller objective), else by the objective.

    Attributes:
        objective: (steps + 1,) objective at iterates 0..steps.
        grad_norm: (steps,) norm of the (masked) gradient at iterates 0..steps-1.
        measure: (steps + 1,) the measure at each iterate (NaN where not evaluated or when
            there is no measure).
        best_step: the returned iterate.
        start_objective: objective of the robot as given (before any projection).
        start_measure: measure of the robot as given (None without a measure).
        measure_name: the measure's name (None without one).
        higher_is_better: the measure's sense.
        final_worse: the last iterate is worse than the robot as given.
        improved: the returned design is better than the robot as given.
    """

    objective: np.ndarray
    grad_norm: np.ndarray
    measure: np.ndarray
    best_step: int
    start_objective: float
    start_measure: float | None
    measure_name: str | None
    higher_is_better: bool
    final_worse: bool
    improved: bool

    @property
    def best_objective(self) -> float:
        """Objective of the returned design."""
        return float(self.objective[self.best_step])

    @property
    def best_measure(self) -> float | None:
        """Measure of the returned design (None without a measure)."""
        return None if self.measure_name is None else float(self.measure[self.best_step])


class OptimizeResult(NamedTuple):
    """`optimize`'s result: `new_robot, history = optimize(...)`.

    Attributes:
        robot: the best iterate (see `DesignHistory`), a validated `Robot`.
        history: the `DesignHistory`.
    """

    robot: Robot
    history: DesignHistory


def _resolve_measure(measure: Any, objective: Any) -> Measure | None:
    if isinstance(measure, str):
        if measure != "auto":
            raise ValueError(
                f"measure: expected 'auto', a Measure, a callable or None, got {measure!r}"
            )
        return getattr(objective, "measure", None)
    if measure is None or isinstance(measure, Measure):
        return measure
    if callable(measure):
        return Measure("measure", measure, True)
    raise TypeError(f"measure: expected a wrapjax.design.Measure or a callable, got {measure!r}")


def _better(a: tuple, b: tuple, measure: Measure | None) -> bool:
    """Whether (objective, measure) `a` is strictly better than `b`."""
    if measure is not None:
        if a[1] != b[1]:
            return a[1] > b[1] if measure.higher_is_better else a[1] < b[1]
    return a[0] < b[0]


def optimize(
    robot: Robot,
    objective: Callable[[Robot], jax.Array],
    *,
    steps: int,
    optimizer: optax.GradientTransformation | None = None,
    constraints: Constraints | None = None,
    params: Sequence[str] = ("P", "h"),
    measure: Any = "auto",
    measure_every: int = 1,
    progress: bool = True,
    callback: Callable[[int, Robot, float], Any] | None = None,
    warn: bool = True,
) -> OptimizeResult:
    """Minimises `objective(robot)` over the fields `params` with an optax optimiser.

    Each step (jitted, compiled once) evaluates the objective and its gradient, zeroes the
    gradient of the fixed fields, applies the optimiser's update, projects the result onto
    `constraints` and restores the fixed fields exactly. The iterate returned is the *best*
    one, not the last: by `measure` (an exact, non-smooth measure such as the wrench-closure
    fraction, evaluated outside `jit`), ties broken by the smaller objective; without a
    measure, by the objective.

    Args:
        robot: the initial design (a validated `Robot`).
        objective: jittable, differentiable `robot -> scalar` loss (e.g. `closure_objective`).
        steps: number of updates (>= 0).
        optimizer: an optax optimiser (default `optax.adam(default_learning_rate(robot))`:
            0.5% of the robot's size per step, so the default does not depend on the length
            unit). Optimisers with extra arguments (`optax.lbfgs()`) get `value`, `grad` and
            `value_fn=objective`.
        constraints: allowed region (`Constraints`); None = only the link's `[0, L]` for `h`.
        params: the design variables, a subset of ("a", "P", "rA", "h").
        measure: "auto" (default: the objective's own `measure`, e.g. the exact
            wrench-closure fraction of its target for `closure_objective`; none for a plain
            function), a `Measure`, a callable `robot -> float` (higher is better) or None
            (choose by the objective).
        measure_every: evaluate the measure at every `measure_every`-th iterate (and the
            last); only measured iterates are candidates.
        progress: show a tqdm progress bar (on stderr).
        callback: called as `callback(k, robot_k, objective_k)` for each iterate
            `k = 1..steps` (projected), with its objective.
        warn: warn (UserWarning) when the robot as given is outside `constraints`, when the
            last iterate is worse than the start, or when no iterate improves on it.

    Returns:
        `OptimizeResult(robot, history)` (unpacks as `new, hist = optimize(...)`): the best
        iterate, validated by `Robot(...)` (so it can be saved and loaded), and its
        `DesignHistory` (which also says whether the last iterate is worse than the start).

    Raises:
        ValueError: bad `steps`, `params`, `measure_every` or constraints, an objective that
            does not fit the robot (e.g. a closure objective with fewer than 4 cables), all
            before tracing; a non-finite objective; a returned design that does not validate
            (e.g. a base point moved into the cylinder: tighten the box).
    """
    if not isinstance(robot, Robot):
        raise TypeError(f"robot: expected a wrapjax.Robot, got {type(robot).__name__}")
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0:
        raise ValueError(f"steps: expected an integer >= 0, got {steps!r}")
    if not isinstance(measure_every, int) or isinstance(measure_every, bool) or measure_every < 1:
        raise ValueError(f"measure_every: expected an integer >= 1, got {measure_every!r}")
    params = tuple(params)
    bad = [p for p in params if p not in _DESIGNABLE]
    if bad or not params:
        raise ValueError(f"params: expected a non-empty subset of {_DESIGNABLE}, got {params}")
    constraints = Constraints() if constraints is None else constraints
    if not isinstance(constraints, Constraints):
        raise TypeError(f"constraints: expected a Constraints, got {type(constraints).__name__}")
    constraints.check(robot)
    check_objective(objective, robot)
    meas = _resolve_measure(measure, objective)
    if optimizer is None:
        optimizer = optax.adam(default_learning_rate(robot))
    fixed = tuple(f for f in _DESIGNABLE if f not in params)

    def restore(new: Robot, old: Robot) -> Robot:
        return _with_fields(new, **{f: getattr(old, f) for f in fixed})

    def mask(g: Robot) -> Robot:
        return _with_fields(g, **{f: jnp.zeros_like(getattr(g, f)) for f in fixed})

    value_and_grad = jax.value_and_grad(objective)
    # optax's line-search optimisers (e.g. optax.lbfgs()) need the value and the function.
    extra_args = isinstance(optimizer, optax.GradientTransformationExtraArgs)

    # Two compiled pieces: the masked value and gradient (at every iterate) and the update
    # with the projection.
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

    start_objective = float(evaluate(robot)[0])
    start_measure = None if meas is None else meas(robot)
    start = (start_objective, start_measure)
    current = restore(constraints.project(robot), robot)
    outside = constraints.violation(robot)
    if warn and outside > 0.0:
        warnings.warn(
            f"optimize: the initial design is outside the constraints (by {outside:.3g}); the "
            "iterates start from its projection, 'before' is the design as given",
            UserWarning,
            stacklevel=2,
        )
    opt_state = optimizer.init(current)
    values, norms, measured = [], [], []
    best = None  # (step, robot, (objective, measure))
    bar = None
    if progress:
        from wrapjax._src.progress import progress_bar

        bar = progress_bar(total=steps, desc="design", unit="step", leave=False)
    try:
        for k in range(steps + 1):
            val, g, gn = evaluate(current)
            val = float(val)
            if not math.isfinite(val):
                raise ValueError(f"optimize: the objective is not finite at iterate {k} ({val})")
            values.append(val)
            if k > 0 and callback is not None:
                callback(k, current, val)
            mk = math.nan
            if meas is not None and (k % measure_every == 0 or k == steps):
                mk = meas(current)
            measured.append(mk)
            if meas is None or not math.isnan(mk):
                if best is None or _better((val, mk), best[2], meas):
                    best = (k, current, (val, mk))
            if k == steps:
                break
            norms.append(float(gn))
            current, opt_state = update(current, opt_state, jnp.asarray(val), g)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(objective=f"{val:.5g}")
    finally:
        if bar is not None:
            bar.close()
    best_step, best_robot, best_key = best
    final_key = (values[-1], measured[-1])
    final_worse = _better(start, final_key, meas)
    improved = _better(best_key, start, meas)
    if warn:
        what = "objective" if meas is None else meas.name
        idx = 0 if meas is None else 1
        if final_worse:
            warnings.warn(
                f"optimize: the final iterate (step {steps}) is worse than the start ({what} "
                f"{start[idx]:.6g} -> {final_key[idx]:.6g}); returning the best iterate, "
                f"step {best_step} ({what} {best_key[idx]:.6g})",
                UserWarning,
                stacklevel=2,
            )
        if not improved and steps > 0:
            warnings.warn(
                f"optimize: no iterate is better than the start ({what} {start[idx]:.6g}); "
                f"returning iterate {best_step}",
                UserWarning,
                stacklevel=2,
            )
    final = robot.replace(a=best_robot.a, P=best_robot.P, rA=best_robot.rA, h=best_robot.h)
    history = DesignHistory(
        objective=np.asarray(values),
        grad_norm=np.asarray(norms),
        measure=np.asarray(measured, dtype=np.float64),
        best_step=int(best_step),
        start_objective=start_objective,
        start_measure=start_measure,
        measure_name=None if meas is None else meas.name,
        higher_is_better=True if meas is None else bool(meas.higher_is_better),
        final_worse=bool(final_worse),
        improved=bool(improved),
    )
    return OptimizeResult(final, history)


def compare(
    before: Robot,
    after: Robot,
    objective: Callable[[Robot], jax.Array],
    target: Target,
    *,
    objective_values: Sequence[float] | None = None,
    measure: Measure | None = None,
) -> dict:
    """Smooth objective and an exact measure of two designs, as plain data.

    Args:
        before, after: the two designs (`before` as given, e.g. the robot passed to
            `optimize`; `after` its result).
        objective: the smooth objective.
        target: the poses of the default measure (`closure_fraction`).
        objective_values: the objective's (before, after) if already known (e.g.
            `(history.start_objective, history.best_objective)`), which saves compiling it
            again.
        measure: the exact measure (default `closure_measure(target)`).

    Returns:
        `{"objective": [before, after], "measure": {"name": ..., "before": x, "after": y,
        "samples": T, "higher_is_better": bool}}`.
    """
    measure = closure_measure(target) if measure is None else measure
    if objective_values is None:
        f = jax.jit(objective)
        objective_values = (f(before), f(after))
    return {
        "objective": [float(v) for v in objective_values],
        "measure": {
            "name": measure.name,
            "before": measure(before),
            "after": measure(after),
            "samples": int(target.R.shape[0]) if measure.samples is None else measure.samples,
            "higher_is_better": bool(measure.higher_is_better),
        },
    }


#: Objective names of `objective_by_name` (and of `wrapjax design --objective`).
OBJECTIVES = ("closure", "closure-worst", "spread", "travel")

_OBJECTIVE_TEXT = {
    "closure": "smooth wrench-closure hinge (margin 0.05)",
    "closure-worst": "soft minimum of the wrench-closure margin",
    "spread": "tension spread",
    "travel": "smooth winch travel",
}


def objective_by_name(name: str, target: Target) -> RolloutObjective:
    """The objective `name` (one of `OBJECTIVES`) for `target`.

    closure: `closure_objective(target)`; closure-worst: `closure_objective(target,
    reduce="softmin")`; spread: `tension_spread_objective(target)`; travel:
    `winch_travel_objective(target)`. Each carries its exact measure (the wrench-closure
    fraction, or the exact winch travel for travel).
    """
    if name == "closure":
        return closure_objective(target)
    if name == "closure-worst":
        return closure_objective(target, reduce="softmin")
    if name == "spread":
        return tension_spread_objective(target)
    if name == "travel":
        return winch_travel_objective(target)
    raise ValueError(f"objective: expected one of {OBJECTIVES}, got {name!r}")


PAPER_TASK_DESCRIPTION = (
    "paper robot; target: link axis on a 45 deg cone about Z, R = Rz(psi) Ry(45 deg) Rz(-psi), "
    "psi = 0..360 deg (121 samples), from the Table 4 directions (cables 1, 3 wrapped, n = 0); "
    "design variables P in the box |x|, |y| <= 45, 0 <= z <= 10 cm and h in [5, 35] cm; "
    "objective: smooth wrench-closure hinge (margin 0.05), adam(0.2); "
    "measure: exact wrench-closure fraction of the 121 poses"
)


class DesignTask(NamedTuple):
    """A documented design problem: what `wrapjax design` runs (`run_task`).

    Attributes:
        description: one paragraph, for reports.
        robot: the initial design.
        target: the target path and its initial-state rule.
        objective: the smooth loss.
        constraints: the allowed region.
        params: the design variables.
        steps: number of optimiser steps.
        optimizer: the optax optimiser.
        measure: the exact measure that judges the designs (best iterate, before / after).
        objective_name: the objective's name (one of `OBJECTIVES`).
    """

    description: str
    robot: Robot
    target: Target
    objective: Callable[[Robot], jax.Array]
    constraints: Constraints
    params: tuple
    steps: int
    optimizer: optax.GradientTransformation
    measure: Measure | None = None
    objective_name: str = "closure"


def _check_steps(steps: Any) -> int:
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0:
        raise ValueError(f"steps: expected an integer >= 0, got {steps!r}")
    return steps


def _check_lr(learning_rate: Any) -> float:
    lr = float(learning_rate)
    if not (math.isfinite(lr) and lr > 0):
        raise ValueError(f"learning_rate: expected a number > 0, got {learning_rate!r}")
    return lr


def paper_task(
    steps: int = 150,
    dtype: Any = None,
    *,
    objective: str = "closure",
    learning_rate: float = 0.2,
) -> DesignTask:
    """The default design task on the paper's robot (`wrapjax design --paper`).

    Task: keep the link wrench closure while its axis sweeps a 45 deg cone about the world
    Z-axis (`cone_target(45)`: `R = Rz(psi) Ry(45 deg) Rz(-psi)`, psi = 0..360 deg, 121
    samples), starting from the paper's Table 4 wrap directions (cables 1 and 3 wrapped,
    n = 0; kept explicitly: it is the paper's task). Design variables: the base points `P`
    (in the box |x|, |y| <= 45, 0 <= z <= 10 cm, a frame around the paper's base plane
    z = 0) and the heights `h` (in [5, 35] cm). Objective: `closure_objective` (smooth hinge,
    margin 0.05) unless `objective` names another of `OBJECTIVES`; adam(`learning_rate`).
    The paper robot serves about 77% of these poses; the measure reported is the exact
    fraction.
    """
    from wrapjax._src.paper import PAPER_LAM0, paper_robot

    steps = _check_steps(steps)
    lr = _check_lr(learning_rate)
    robot = paper_robot(dtype=dtype)
    target = cone_target(45.0, count=121, lam0=PAPER_LAM0)
    constraints = Constraints(
        P_lo=(-45.0, -45.0, 0.0), P_hi=(45.0, 45.0, 10.0), h_lo=5.0, h_hi=35.0
    )
    obj = objective_by_name(objective, target)
    description = PAPER_TASK_DESCRIPTION
    if objective != "closure" or lr != 0.2:
        description = description.replace(
            "smooth wrench-closure hinge (margin 0.05), adam(0.2)",
            f"{_OBJECTIVE_TEXT[objective]}, adam({lr:g})",
        )
    if objective == "travel":
        description = description.replace(
            "exact wrench-closure fraction of the 121 poses", "exact winch travel"
        )
    return DesignTask(
        description=description,
        robot=robot,
        target=target,
        objective=obj,
        constraints=constraints,
        params=("P", "h"),
        steps=steps,
        optimizer=optax.adam(lr),
        measure=obj.measure,
        objective_name=objective,
    )


def _pair(name: str, value: Any, shape: tuple) -> tuple[np.ndarray, np.ndarray]:
    try:
        lo, hi = value
        lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a pair (lo, hi), got {value!r}") from None
    if lo.shape != shape or hi.shape != shape or not np.all(np.isfinite([lo, hi])):
        raise ValueError(f"{name}: expected finite lo, hi of shape {shape}, got {value!r}")
    if np.any(lo > hi):
        j = int(np.argmax(np.atleast_1d(lo > hi)))
        axis = f" on axis {'xyz'[j]}" if shape == (3,) else ""
        raise ValueError(
            f"{name}: lo > hi{axis} ({np.atleast_1d(lo)[j]:g} > {np.atleast_1d(hi)[j]:g}), "
            "a reversed range"
        )
    return lo, hi


def design_task(
    robot: Robot,
    state: WrapState | None = None,
    *,
    lam0: Any = None,
    n0: Any = None,
    tilt_deg: float = 45.0,
    count: int = 121,
    sweep_deg: float = 360.0,
    spin: bool = False,
    objective: str = "closure",
    params: Sequence[str] = ("P", "h"),
    steps: int = 150,
    learning_rate: float | None = None,
    P_box: Any = None,
    h_range: Any = None,
) -> DesignTask:
    """A design task for any robot (what `wrapjax design ROBOT.toml` runs), with defaults.

    Target: `cone_target(tilt_deg, robot=robot, state=state, lam0=lam0, n0=n0, ...)`: by
    default the wrap state at the first pose is derived from each design by the workspace's
    home-state rule (free where the straight cable clears the link, else wrapped the short
    way). Region: `default_constraints(robot)`, with `P_box = (lo (3,), hi (3,))` and
    `h_range = (lo, hi)` replacing its parts. Optimiser: adam with `learning_rate` (default
    `default_learning_rate(robot)`, 0.5% of the robot's size). Measure: the objective's.

    Raises:
        ValueError: bad or reversed `P_box` / `h_range`, bad `steps` / `learning_rate` /
            `params`, an objective the robot cannot have (fewer than 4 cables for the
            closure objectives), all before anything is compiled.
    """
    if not isinstance(robot, Robot):
        raise TypeError(f"robot: expected a wrapjax.Robot, got {type(robot).__name__}")
    steps = _check_steps(steps)
    params = tuple(params)
    bad = [p for p in params if p not in _DESIGNABLE]
    if bad or not params:
        raise ValueError(f"params: expected a non-empty subset of {_DESIGNABLE}, got {params}")
    target = cone_target(
        tilt_deg,
        robot=robot,
        state=state,
        lam0=lam0,
        n0=n0,
        count=count,
        sweep_deg=sweep_deg,
        spin=spin,
    )
    obj = objective_by_name(objective, target)
    check_objective(obj, robot)
    box = default_constraints(robot)
    P_lo, P_hi = box.P_lo, box.P_hi
    h_lo, h_hi = box.h_lo, box.h_hi
    if P_box is not None:
        P_lo, P_hi = _pair("P_box", P_box, (3,))
    if h_range is not None:
        h_lo, h_hi = (float(x) for x in _pair("h_range", h_range, ()))
    constraints = Constraints(P_lo=P_lo, P_hi=P_hi, h_lo=h_lo, h_hi=h_hi)
    constraints.check(robot)
    lr = default_learning_rate(robot) if learning_rate is None else _check_lr(learning_rate)
    lam_t, n_t = target.rule(robot)
    if target.lam0 is None or not np.any(lam_t):
        rule = "the home state (free where the straight cable clears the link, else wrapped)"
    else:
        rule = f"lam0 = {lam_t.tolist()}, n0 = {n_t.tolist()}"
    meas = obj.measure
    description = (
        f"{target.name} ({count} samples) from {rule}; objective {objective}; design variables "
        f"{', '.join(params)}; P in the box [{', '.join(f'{x:.4g}' for x in np.atleast_1d(P_lo))}]"
        f" .. [{', '.join(f'{x:.4g}' for x in np.atleast_1d(P_hi))}], h in [{h_lo:.4g}, "
        f"{h_hi:.4g}]; adam({lr:.4g}); measure: {meas.name}"
    )
    return DesignTask(
        description=description,
        robot=robot,
        target=target,
        objective=obj,
        constraints=constraints,
        params=params,
        steps=steps,
        optimizer=optax.adam(lr),
        measure=meas,
        objective_name=objective,
    )


class DesignResult(NamedTuple):
    """`run_task`'s result.

    Attributes:
        robot: the returned design (the best iterate).
        history: the `DesignHistory`.
        report: plain data (JSON-ready): task, objective and measure before / after (before
            = the robot as given, after = the returned design), the best step, the final
            iterate and whether it is worse than the start, and the returned design.
    """

    robot: Robot
    history: DesignHistory
    report: dict


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def run_task(task: DesignTask, *, progress: bool = True, warn: bool = True) -> DesignResult:
    """Runs `optimize` on a `DesignTask` and reports it (what `wrapjax design` prints)."""
    measure = task.measure if task.measure is not None else closure_measure(task.target)
    new, hist = optimize(
        task.robot,
        task.objective,
        steps=task.steps,
        optimizer=task.optimizer,
        constraints=task.constraints,
        params=task.params,
        measure=measure,
        progress=progress,
        warn=warn,
    )
    report = {
        "task": task.description,
        "objective_name": task.objective_name,
        "steps": task.steps,
        "objective": [hist.start_objective, hist.best_objective],
        "measure": {
            "name": measure.name,
            "before": _num(hist.start_measure),
            "after": _num(hist.best_measure),
            "samples": int(task.target.R.shape[0]),
            "higher_is_better": bool(measure.higher_is_better),
        },
        "best_step": hist.best_step,
        "final_iterate": {
            "step": task.steps,
            "objective": float(hist.objective[-1]),
            "measure": _num(float(hist.measure[-1])),
        },
        "final_worse_than_start": hist.final_worse,
        "improved": hist.improved,
    }
    if task.objective_name == "travel":
        report["winch_travel"] = {
            "before": winch_travel(task.robot, task.target),
            "after": winch_travel(new, task.target),
        }
        if task.robot.m >= 4:
            report["wrench_closure_fraction"] = {
                "before": closure_fraction(task.robot, task.target),
                "after": closure_fraction(new, task.target),
            }
    report["robot"] = {
        "P": np.asarray(new.P).tolist(),
        "h": np.asarray(new.h).tolist(),
        "rA": np.asarray(new.rA).tolist(),
        "a": float(np.asarray(new.a)),
    }
    return DesignResult(new, hist, report)
