"""Differentiable design objectives: smooth measures of a robot over a target trajectory.

Every objective here is a function `robot -> scalar` (a loss: smaller is better) that is
jittable and differentiable with respect to the robot's parameters (`P`, `h`, `rA`, `a`).
They are built from a `Target` (a trajectory of link rotations plus a rule for the wrap state
at its first sample) by factories such as `closure_objective`.

Wrap state and gradients
------------------------
The wrap state (`lam`, `n`, the branch of the wrap angle) is discrete history. At every
evaluation it is recomputed for the current design, inside `jit`, by the rule of
`Target.state0` (fixed directions `lam0` and revolution counts `n0`, wrap angle from the
geometry) and carried along the trajectory by `wrapjax.rollout`. The discrete state carries no
gradient: the gradient of an objective is the gradient of the *active smooth branch*, i.e. of
the objective with every cable's state (direction and revolution count at every sample) frozen
at the one the current design produces. Where a small design change would switch a state at
some sample (a cable starting or ending a wrap one sample earlier, an initial wrap angle
crossing 0 or 2 pi), the objective has a kink or a jump that the gradient does not see.
Free <-> wrapped switches are continuous in length, leave point and direction (they happen at
w = 0, where B = A), so they only make kinks; initial wrap angles near 0 or 2 pi can make jumps.

The wrench-closure margin
-------------------------
The structure matrix at a pose is `W = [B_i x u_i] = -J^T` (3 x m), `tau = W T`. A pose is
wrench closure (WC) when `W` has rank 3 and some `T > 0` has `W T = 0`. The smooth per-pose
margin (`pose_margin`) combines two parts:

* tension part: `T* = (I - W^T (W W^T)^-1 W) 1`, the tension distribution nearest the uniform
  one among the self-stressed ones (the projection of the all-ones vector on the null space of
  `W`), and `q_T = softmin_i T*_i` (soft minimum with temperature `tension_temperature`).
  For m = 4 cables the null space is one-dimensional, so `min_i T*_i > 0` is *exactly* the WC
  condition (given rank 3); for m > 4 it is sufficient, not necessary (conservative).
* conditioning part: `q_s = sigma_min(W) / sigma_rms(W)` (smallest singular value over the
  root-mean-square one, in [0, 1]), which goes to 0 where `W` loses rank.

`q = softmin(q_T, q_s)` (temperature `temperature`), so `q > 0` roughly means "WC, and not
close to losing rank". `W W^T` is regularised by `eps * trace / 3` so values and gradients stay
finite at rank loss. Samples the rollout flags invalid get the constant margin -1.

The non-smooth measure to report is `closure_fraction` (an LP per pose, outside `jit`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.kernels.link_wrap import wrap_transition
from wrapjax._src.numerics import TWO_PI
from wrapjax._src.robot import Robot
from wrapjax._src.rollout import DEFAULT_MAX_STEP_RAD, RolloutOutput, rollout
from wrapjax._src.rotations import rot_y, rot_z, validate_rotations
from wrapjax._src.state import WrapState, cable_geometries

__all__ = [
    "Target",
    "Measure",
    "MIN_CLOSURE_CABLES",
    "RolloutObjective",
    "check_objective",
    "closure_measure",
    "travel_measure",
    "winch_travel",
    "cone_target",
    "target_rollout",
    "structure_matrices",
    "pose_margin",
    "closure_objective",
    "tension_spread_objective",
    "winch_travel_objective",
    "box_penalty",
    "height_penalty",
    "weighted_sum",
    "closure_fraction",
    "wrench_closure_mask",
]

Objective = Callable[[Robot], jax.Array]


def _softmin(x: jax.Array, temperature: float, axis: int = -1) -> jax.Array:
    """Smooth minimum `-tau logsumexp(-x / tau)` (<= min x, within tau log n of it)."""
    return -temperature * jax.scipy.special.logsumexp(-x / temperature, axis=axis)


def _softmax(x: jax.Array, temperature: float, axis: int = -1) -> jax.Array:
    return temperature * jax.scipy.special.logsumexp(x / temperature, axis=axis)


@dataclasses.dataclass(frozen=True, eq=False)
class Target:
    """A target trajectory and the rule that gives the wrap state at its first sample.

    The poses are visited in order (the wrap state is history, so a target *set* of poses is
    always given as a path through them). At every evaluation, for the current design, the
    state at `R[0]` is (`state0`):

    * cables with `lam0 != 0`: direction `lam0`, wrap angle
      `w0 = ((lam0 phi - beta) mod 2 pi) + 2 pi n0` from the geometry at `R[0]` (the same rule
      as `wrapjax.initial_state(robot, R[0], lam0, n0)`);
    * cables with `lam0 = 0`: free if the straight cable clears the link at `R[0]`; otherwise
      they start wrapped the short way round (`lam = sign(phi)`, `w = |phi| - beta`, n = 0),
      as `wrapjax.rollout` would make a free cable do. This is the rule of the workspace's
      home state (`wrapjax.workspace`), applied at `R[0]` to the current design.
    * `lam0=None`: that second rule for every cable, for a robot with any number of cables
      (the target is then not tied to a cable count).

    The state is then carried along `R` by `wrapjax.rollout` with `substeps`.

    Attributes:
        R: (T, 3, 3) link-to-world rotations (NumPy float64).
        lam0: (m,) int directions at `R[0]`, or None (every cable by the free rule).
        n0: (m,) int revolution counts at `R[0]` (None: zeros).
        substeps: sub-steps of the rollout's branch choice.
        max_step_rad: see `wrapjax.rollout`.
        name: a label for reports.
    """

    R: np.ndarray
    lam0: np.ndarray | None
    n0: np.ndarray | None = None
    substeps: int = 1
    max_step_rad: float = DEFAULT_MAX_STEP_RAD
    name: str = "target"

    def __post_init__(self):
        R = np.asarray(self.R, dtype=np.float64)
        validate_rotations(R, name="Target.R")
        if R.ndim != 3 or R.shape[0] < 1:
            raise ValueError(f"Target.R: expected shape (T, 3, 3) with T >= 1, got {R.shape}")
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise ValueError(f"Target.substeps: expected an integer >= 1, got {self.substeps!r}")
        object.__setattr__(self, "R", R)
        if self.lam0 is None:
            if self.n0 is not None and np.any(np.asarray(self.n0) != 0):
                raise ValueError("Target.n0: must be None (or 0) when lam0 is None (free rule)")
            object.__setattr__(self, "n0", None)
            return
        lam0 = np.asarray(self.lam0)
        n0 = np.zeros_like(lam0) if self.n0 is None else np.asarray(self.n0)
        if lam0.ndim != 1 or not np.all(np.isin(lam0, (-1, 0, 1))):
            raise ValueError(f"Target.lam0: expected (m,) values in {{-1, 0, 1}}, got {lam0!r}")
        if n0.shape != lam0.shape or np.any(n0 < 0) or np.any(n0 != np.round(n0)):
            raise ValueError(f"Target.n0: expected ({lam0.size},) integers >= 0, got {n0!r}")
        if np.any((lam0 == 0) & (n0 != 0)):
            raise ValueError("Target.n0: must be 0 where lam0 = 0 (free cable)")
        object.__setattr__(self, "lam0", lam0.astype(np.int32))
        object.__setattr__(self, "n0", n0.astype(np.int32))

    @property
    def m(self) -> int | None:
        """Number of cables (None when `lam0` is None: any number)."""
        return None if self.lam0 is None else int(self.lam0.size)

    @classmethod
    def from_state(cls, R: Any, state: WrapState, **kw: Any) -> Target:
        """A target whose rule keeps the directions and revolution counts of `state`.

        E.g. `Target.from_state(R, wrapjax.paper_initial_state(robot, R[0]))`.
        """
        return cls(R=np.asarray(R), lam0=np.asarray(state.lam), n0=np.asarray(state.n), **kw)

    def rule(self, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
        """`(lam0, n0)` for `robot`, (m,) int each (zeros for the free rule).

        Raises:
            ValueError: when the target was made for another number of cables.
        """
        m = int(robot.P.shape[0])
        if self.lam0 is None:
            return np.zeros(m, np.int32), np.zeros(m, np.int32)
        if m != self.m:
            raise ValueError(f"Target: made for {self.m} cables, the robot has {m}")
        return self.lam0, self.n0

    def state0(self, robot: Robot) -> WrapState:
        """The wrap state at `R[0]` for `robot` by the rule above (jittable, no gradient)."""
        lam0, n0 = self.rule(robot)
        return _rule_state0(robot, self.R[0], lam0, n0)


def _rule_state0(robot: Robot, R0: Any, lam0: Any, n0: Any) -> WrapState:
    """`Target.state0` for arrays (R0 (3, 3), lam0 (m,), n0 (m,)); jittable, no gradient."""
    dt = robot.P.dtype
    rob = jax.lax.stop_gradient(robot)
    g = cable_geometries(rob, jax.lax.stop_gradient(jnp.asarray(R0, dtype=dt)))
    lam0 = jnp.asarray(lam0, dtype=jnp.int32)
    n0 = jnp.asarray(n0, dtype=jnp.int32)
    base = jnp.mod(lam0.astype(dt) * g.phi - g.beta, TWO_PI) + TWO_PI * n0.astype(dt)
    entry = wrap_transition(jnp.zeros_like(lam0), jnp.zeros_like(g.phi), g.phi, g.beta, math.inf)
    free = lam0 == 0
    lam = jnp.where(free, entry.lam, lam0).astype(jnp.int32)
    w = jnp.where(free, entry.w, base).astype(dt)
    n = jnp.floor(w / TWO_PI).astype(jnp.int32)
    return WrapState(lam=lam, n=n, w=w, ok=g.outside)


def cone_target(
    tilt_deg: float = 45.0,
    *,
    robot: Robot | None = None,
    state: WrapState | None = None,
    count: int = 121,
    sweep_deg: float = 360.0,
    lam0: Any = None,
    n0: Any = None,
    spin: bool = False,
    substeps: int = 1,
) -> Target:
    """Poses whose link axis sweeps a cone of half-angle `tilt_deg` about the world Z-axis.

    `R(psi) = Rz(psi) Ry(tilt) Rz(-psi)` (a nutation: the link does not spin about its own
    axis, so wraps do not accumulate), or `Rz(psi) Ry(tilt)` with `spin=True` (like the paper's
    trajectory 2), for `psi` from 0 to `sweep_deg`.

    The wrap state at the first pose `R[0] = Ry(tilt)` (see `Target`):

    * by default (no `state`, no `lam0`): derived from each design as the workspace derives its
      home state: free where the straight cable clears the link, else wrapped the short way
      round, n = 0. Nothing here is specific to one robot or one number of cables; `robot`
      only ties the target to that robot's cable count.
    * `state`: the directions and revolution counts of a `WrapState` at `R[0]` (e.g.
      `wrapjax.initial_state(robot, R[0], lam)`, or what a robot file gives).
    * `lam0`, `n0`: explicit directions and counts (e.g. the paper's Table 4 directions,
      `wrapjax.paper.PAPER_LAM0`, as `paper_task` uses).

    Args:
        tilt_deg: cone half-angle, deg.
        robot: optional; fixes the target's number of cables to `robot.m`.
        state: optional `WrapState` (m,) whose `lam` and `n` give the rule.
        count: number of samples (>= 1).
        sweep_deg: swept angle, deg.
        lam0, n0: explicit rule (instead of `state`).
        spin: see above.
        substeps: rollout sub-steps.

    Raises:
        ValueError: both `state` and `lam0`, or a `state` / `lam0` whose cable count differs
            from `robot`'s.
    """
    if not isinstance(count, int) or isinstance(count, bool) or count < 1:
        raise ValueError(f"count: expected an integer >= 1, got {count!r}")
    if state is not None and (lam0 is not None or n0 is not None):
        raise ValueError("cone_target: give the initial state as state or as lam0/n0, not both")
    if state is not None:
        if not isinstance(state, WrapState):
            raise TypeError(f"state: expected a wrapjax.WrapState, got {type(state).__name__}")
        lam0, n0 = np.asarray(state.lam), np.asarray(state.n)
    elif lam0 is None and n0 is not None:
        raise ValueError("n0: given without lam0")
    if robot is not None:
        if not isinstance(robot, Robot):
            raise TypeError(f"robot: expected a wrapjax.Robot, got {type(robot).__name__}")
        if lam0 is None:
            lam0 = np.zeros(robot.m, np.int32)
        elif np.size(lam0) != robot.m:
            src = "state" if state is not None else "lam0"
            raise ValueError(f"{src}: has {np.size(lam0)} cables, the robot has {robot.m}")
    psi = np.deg2rad(np.linspace(0.0, sweep_deg, count))
    Ry = np.asarray(rot_y(jnp.deg2rad(jnp.asarray(tilt_deg, dtype=jnp.float64))))
    Rz = np.asarray(rot_z(jnp.asarray(psi, dtype=jnp.float64)))
    R = Rz @ Ry if spin else Rz @ Ry @ np.swapaxes(Rz, -1, -2)
    name = f"cone(tilt={tilt_deg:g} deg, sweep={sweep_deg:g} deg{', spin' if spin else ''})"
    if lam0 is not None:
        lam0 = np.asarray(lam0)
        n0 = np.zeros_like(lam0) if n0 is None else n0
    return Target(R=R, lam0=lam0, n0=n0, substeps=substeps, name=name)


def target_rollout(robot: Robot, target: Target) -> RolloutOutput:
    """The rollout of `robot` along `target` from the state of `target.state0`.

    Compiled once per trajectory shape (targets with as many samples share the compiled
    code); inside `jit` / `grad` it is traced like any function.
    """
    lam0, n0 = target.rule(robot)  # checks the number of cables
    return _rollout_arrays_jit(robot, target.R, lam0, n0, target.substeps, target.max_step_rad)


def _rollout_arrays(
    robot: Robot, R: Any, lam0: Any, n0: Any, substeps: int, max_step_rad: float
) -> RolloutOutput:
    R = jnp.asarray(R, dtype=robot.P.dtype)
    state0 = _rule_state0(robot, R[0], lam0, n0)
    _, out = rollout(robot, R, state0, substeps=substeps, max_step_rad=max_step_rad)
    return out


_rollout_arrays_jit = jax.jit(_rollout_arrays, static_argnums=(4, 5))
_target_rollout_jit = target_rollout


def structure_matrices(out: RolloutOutput) -> jax.Array:
    """(T, 3, m) structure matrices `W = [B_i x u_i] = -J^T` of a rollout."""
    return -jnp.swapaxes(out.jacobian, -1, -2)


#: Wrench closure of the 3 torques about the joint needs at least 4 cables (as `workspace`).
MIN_CLOSURE_CABLES = 4


def _check_closure_cables(robot: Robot, what: str) -> None:
    m = int(robot.P.shape[0])
    if m < MIN_CLOSURE_CABLES:
        raise ValueError(
            f"robot.P: {what} needs wrench closure of 3 torques, which needs "
            f"m >= {MIN_CLOSURE_CABLES} cables, got {m}"
        )


class Measure(NamedTuple):
    """An exact (non-smooth, NumPy) measure of a design: what a design is judged by.

    Attributes:
        name: a label for reports (e.g. "wrench_closure_fraction").
        fn: `robot -> float`, evaluated outside `jit`.
        higher_is_better: True for a fraction served, False for a cost.
        samples: the number of target poses it is taken over (for reports), or None.
    """

    name: str
    fn: Callable[[Robot], float]
    higher_is_better: bool = True
    samples: int | None = None

    def __call__(self, robot: Robot) -> float:
        return float(self.fn(robot))


def closure_measure(target: Target, **kw: Any) -> Measure:
    """The exact wrench-closure fraction of `target`'s poses (`closure_fraction`), higher better."""
    return Measure(
        "wrench_closure_fraction",
        lambda robot: closure_fraction(robot, target, **kw),
        True,
        int(target.R.shape[0]),
    )


def winch_travel(robot: Robot, target: Target) -> float:
    """Exact total winch travel along `target`: sum over cables of max - min length (NumPy)."""
    length = np.asarray(_target_rollout_jit(robot, target).length, dtype=np.float64)
    return float(np.sum(length.max(axis=0) - length.min(axis=0)))


def travel_measure(target: Target) -> Measure:
    """The exact winch travel (`winch_travel`), lower better."""
    return Measure(
        "winch_travel", lambda robot: winch_travel(robot, target), False, int(target.R.shape[0])
    )


class RolloutObjective:
    """An objective computed from one rollout along a target: `robot -> scalar`.

    Calling it runs `target_rollout(robot, target)` and then `from_rollout(robot, out)`.
    `weighted_sum` of several of these with the same `target` runs the rollout once.

    Attributes:
        target: the `Target`.
        from_rollout: `(robot, RolloutOutput) -> scalar`.
        name: a label.
        min_cables: the fewest cables the objective is defined for (checked by `check`).
        measure: the exact `Measure` that judges designs for this objective (used by
            `optimize` to pick the best iterate), or None.
    """

    def __init__(
        self,
        target: Target,
        from_rollout: Callable[[Robot, RolloutOutput], jax.Array],
        name: str,
        *,
        min_cables: int = 1,
        measure: Measure | None = None,
    ):
        self.target = target
        self._from_rollout = from_rollout
        self.name = name
        self.min_cables = min_cables
        self.measure = measure

    def check(self, robot: Robot) -> None:
        """Raises ValueError when `robot` does not fit (cable count); static, before tracing."""
        self.target.rule(robot)
        if self.min_cables >= MIN_CLOSURE_CABLES:
            _check_closure_cables(robot, f"the objective {self.name}")

    def from_rollout(self, robot: Robot, out: RolloutOutput) -> jax.Array:
        self.check(robot)
        return self._from_rollout(robot, out)

    def __call__(self, robot: Robot) -> jax.Array:
        self.check(robot)
        return self._from_rollout(robot, target_rollout(robot, self.target))

    def __repr__(self) -> str:
        return f"RolloutObjective({self.name}, target={self.target.name})"


def check_objective(objective: Callable[[Robot], jax.Array], robot: Robot) -> None:
    """Runs the static checks of an objective (a `RolloutObjective`, a `weighted_sum`)."""
    check = getattr(objective, "check", None)
    if callable(check):
        check(robot)


def _null_tension(W: jax.Array, eps: float) -> jax.Array:
    """Projection of the all-ones vector on the null space of W (3, m), regularised."""
    m = W.shape[-1]
    G = W @ W.T
    reg = eps * jnp.trace(G) / 3.0 + jnp.finfo(W.dtype).tiny
    ones = jnp.ones(m, dtype=W.dtype)
    return ones - W.T @ jnp.linalg.solve(G + reg * jnp.eye(3, dtype=W.dtype), W @ ones)


def pose_margin(
    W: jax.Array, *, temperature: float = 0.02, tension_temperature: float = 0.02, eps: float = 1e-9
) -> jax.Array:
    """Smooth wrench-closure margin of one pose (see the module docstring).

    Args:
        W: (3, m) structure matrix.
        temperature: softmin temperature between the tension and conditioning parts.
        tension_temperature: softmin temperature over the cables' tensions.
        eps: relative regularisation of `W W^T`.

    Returns:
        Scalar margin; > 0 means wrench closure (exactly for m = 4, conservatively for m > 4)
        and not close to rank loss. Its scale is that of the tensions `T*` (each <= 1).
    """
    Tn = _null_tension(W, eps)
    q_t = _softmin(Tn, tension_temperature)
    G = W @ W.T
    ev = jnp.linalg.eigvalsh(G)
    tiny = jnp.finfo(W.dtype).tiny
    q_s = jnp.sqrt(jnp.maximum(ev[0], tiny)) / jnp.sqrt(jnp.maximum(jnp.sum(ev) / 3.0, tiny))
    return _softmin(jnp.stack([q_t, q_s]), temperature)


def _margins(out: RolloutOutput, **kw: Any) -> jax.Array:
    W = structure_matrices(out)
    q = jax.vmap(lambda w: pose_margin(w, **kw))(W)
    return jnp.where(jnp.all(out.valid, axis=-1), q, -1.0)


def closure_objective(
    target: Target,
    *,
    reduce: str = "hinge",
    margin: float = 0.05,
    softness: float = 0.01,
    **margin_kw: Any,
) -> Objective:
    """Loss that rewards wrench closure along `target` (a function `robot -> scalar`).

    With `q_t` the per-sample `pose_margin`:

    * `reduce="hinge"` (default): `mean_t softness * softplus((margin - q_t) / softness)`, a
      smooth hinge that is ~0 where `q_t > margin` and grows linearly below it: a smooth
      stand-in for "fraction of samples that are not WC", which keeps improving the reachable
      samples even when some are hopeless.
    * `reduce="softmin"`: `-softmin_t q_t` (temperature `softness`): the worst sample.

    Args:
        target: the target trajectory.
        reduce: "hinge" or "softmin".
        margin: the hinge's safety margin (in units of the tensions `T*`).
        softness: smoothing of the hinge / softmin.
        **margin_kw: passed to `pose_margin`.
    """
    if reduce not in ("hinge", "softmin"):
        raise ValueError(f"reduce: expected 'hinge' or 'softmin', got {reduce!r}")

    def from_rollout(robot: Robot, out: RolloutOutput) -> jax.Array:
        q = _margins(out, **margin_kw)
        if reduce == "softmin":
            return -_softmin(q, softness)
        return jnp.mean(softness * jax.nn.softplus((margin - q) / softness))

    return RolloutObjective(
        target,
        from_rollout,
        f"closure[{reduce}]",
        min_cables=MIN_CLOSURE_CABLES,
        measure=closure_measure(target),
    )


def tension_spread_objective(target: Target, *, eps: float = 1e-9) -> Objective:
    """Mean over valid samples of the spread of the self-stress tensions.

    With `T*` as in `pose_margin` (the projection of the uniform tensions on the null space of
    `W`), `1 . T* = |T*|^2`, so the relative variance of its entries is
    `var(T*) / mean(T*)^2 = m / |T*|^2 - 1`: 0 when uniform tensions are in equilibrium,
    large when the self-stress is far from uniform. Invalid samples are left out.
    """

    def from_rollout(robot: Robot, out: RolloutOutput) -> jax.Array:
        W = structure_matrices(out)
        Tn = jax.vmap(lambda w: _null_tension(w, eps))(W)
        m = Tn.shape[-1]
        spread = m / jnp.maximum(jnp.sum(Tn * Tn, axis=-1), 1e-12) - 1.0
        ok = jnp.all(out.valid, axis=-1)
        return jnp.sum(jnp.where(ok, spread, 0.0)) / jnp.maximum(jnp.sum(ok), 1)

    return RolloutObjective(
        target,
        from_rollout,
        "tension_spread",
        min_cables=MIN_CLOSURE_CABLES,
        measure=closure_measure(target),
    )


def winch_travel_objective(target: Target, *, temperature: float = 0.01) -> Objective:
    """Sum over cables of the smooth range (soft max - soft min) of the length along `target`.

    This is the winch travel each cable needs. The soft extrema use a temperature
    `tau = temperature * mean length` (part of the function, so also differentiated), so the
    objective is in the robot's length unit and within about `2 tau log T` of the exact range.
    """

    def from_rollout(robot: Robot, out: RolloutOutput) -> jax.Array:
        length = out.length
        tau = temperature * jnp.mean(length)
        rng = _softmax(length, tau, axis=0) - _softmin(length, tau, axis=0)
        return jnp.sum(rng)

    return RolloutObjective(target, from_rollout, "winch_travel", measure=travel_measure(target))


def box_penalty(lo: Any = None, hi: Any = None, field: str = "P") -> Objective:
    """Quadratic penalty `sum relu(x - hi)^2 + relu(lo - x)^2` for a field leaving a box.

    C1 and zero inside the box. `lo`, `hi` broadcast against the field (e.g. (3,) per axis for
    `P`); None = unbounded.
    """

    def objective(robot: Robot) -> jax.Array:
        x = getattr(robot, field)
        pen = jnp.zeros((), dtype=x.dtype)
        if hi is not None:
            pen = pen + jnp.sum(jax.nn.relu(x - jnp.asarray(hi, x.dtype)) ** 2)
        if lo is not None:
            pen = pen + jnp.sum(jax.nn.relu(jnp.asarray(lo, x.dtype) - x) ** 2)
        return pen

    return objective


def height_penalty(h_min: float | None = 0.0, h_max: float | None = None) -> Objective:
    """`box_penalty` for the heights; `h_max=None` uses the link length `L` when it is set."""

    def objective(robot: Robot) -> jax.Array:
        hi = h_max if h_max is not None else robot.L
        return box_penalty(h_min, hi, field="h")(robot)

    return objective


class _WeightedSum:
    def __init__(self, terms: tuple):
        self.terms = terms

    def check(self, robot: Robot) -> None:
        for _, f in self.terms:
            check_objective(f, robot)

    def __call__(self, robot: Robot) -> jax.Array:
        outs: dict[int, RolloutOutput] = {}
        total = jnp.zeros((), dtype=robot.P.dtype)
        for w, f in self.terms:
            if isinstance(f, RolloutObjective):
                key = id(f.target)
                if key not in outs:
                    outs[key] = target_rollout(robot, f.target)
                total = total + w * f.from_rollout(robot, outs[key])
            else:
                total = total + w * f(robot)
        return total


def weighted_sum(terms: Sequence[tuple[float, Objective]]) -> Objective:
    """The objective `sum_k weight_k * objective_k(robot)` of `(weight, objective)` pairs.

    Terms that are `RolloutObjective`s of the same `Target` share one rollout. The result has
    no `measure` of its own (`optimize` then judges iterates by the objective itself unless
    it is given one).
    """
    return _WeightedSum(tuple(terms))


# ---------------------------------------------------------------------------------------------
# The honest, non-smooth measure (NumPy, outside jit).


def _wc_null(W: np.ndarray, tension_tol: float) -> bool:
    """WC test for m = 4 (rank 3 assumed): the null vector has entries of one strict sign."""
    t = np.linalg.svd(W)[2][-1]
    t = t * (1.0 if t.sum() >= 0 else -1.0)
    return bool(t.min() / np.abs(t).sum() > tension_tol)


def _wc_lp(W: np.ndarray, tension_tol: float) -> bool:
    """WC test by a linear programme: max s s.t. W T = 0, sum T = 1, T_i >= s (rank 3 assumed)."""
    try:
        from scipy.optimize import linprog
    except ImportError as exc:  # pragma: no cover
        raise ImportError(
            "the wrench-closure test needs scipy for robots with m != 4 cables"
        ) from exc
    m = W.shape[1]
    c = np.zeros(m + 1)
    c[-1] = -1.0
    A_eq = np.zeros((4, m + 1))
    A_eq[:3, :m] = W
    A_eq[3, :m] = 1.0
    A_ub = np.hstack([-np.eye(m), np.ones((m, 1))])
    res = linprog(
        c,
        A_ub=A_ub,
        b_ub=np.zeros(m),
        A_eq=A_eq,
        b_eq=[0.0, 0.0, 0.0, 1.0],
        bounds=[(None, None)] * m + [(None, 1.0)],
        method="highs",
    )
    return bool(res.status == 0 and res.x[-1] > tension_tol)


def _wc_lp_batch(Ws: np.ndarray, tension_tol: float) -> np.ndarray:
    """`_wc_lp` of K structure matrices (K, 3, m) as one separable linear programme.

    The K problems share no variable, so maximising the sum of their objectives maximises
    each one (any optimum of the sum is an optimum of every block). Falls back to one LP per
    matrix if the joint problem is not solved (e.g. a block is infeasible).
    """
    K, _, m = Ws.shape
    if K == 0:
        return np.zeros(0, dtype=bool)
    try:
        from scipy import sparse
        from scipy.optimize import linprog
    except ImportError as exc:  # pragma: no cover
        raise ImportError(
            "the wrench-closure test needs scipy for robots with m != 4 cables"
        ) from exc
    nv = m + 1
    c = np.zeros(K * nv)
    c[m::nv] = -1.0
    blk_eq = [
        sparse.csr_matrix(np.vstack([np.hstack([W, np.zeros((3, 1))]), [1.0] * m + [0.0]]))
        for W in Ws
    ]
    A_eq = sparse.block_diag(blk_eq, format="csr")
    b_eq = np.tile([0.0, 0.0, 0.0, 1.0], K)
    ub = sparse.csr_matrix(np.hstack([-np.eye(m), np.ones((m, 1))]))
    A_ub = sparse.block_diag([ub] * K, format="csr")
    bounds = ([(None, None)] * m + [(None, 1.0)]) * K
    res = linprog(
        c, A_ub=A_ub, b_ub=np.zeros(K * m), A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs"
    )
    if res.status != 0:
        return np.array([_wc_lp(W, tension_tol) for W in Ws])
    return res.x[m::nv] > tension_tol


def _rank3(W: np.ndarray, rank_tol: float) -> bool:
    sv = np.linalg.svd(W, compute_uv=False)
    return not (sv.size < 3 or sv[2] <= rank_tol * max(sv[0], 1e-300))


def _wc_one(W: np.ndarray, rank_tol: float, tension_tol: float) -> bool:
    """Exact wrench-closure test of one structure matrix (3, m)."""
    if not _rank3(W, rank_tol):
        return False
    if W.shape[1] == 4:
        return _wc_null(W, tension_tol)
    return _wc_lp(W, tension_tol)


def wrench_closure_mask(
    robot: Robot, target: Target, *, rank_tol: float = 1e-9, tension_tol: float = 1e-9
) -> np.ndarray:
    """(T,) bool: each sample of `target` is valid and wrench closure (exact, NumPy).

    A sample is WC when every cable is valid there, `W` has rank 3 (smallest singular value
    above `rank_tol` times the largest) and a tension vector with `W T = 0`, `sum T = 1`,
    `min T > tension_tol` exists (for m = 4 from the one-dimensional null space; otherwise by
    a linear programme, `scipy.optimize.linprog`, which must then be installed; all samples
    in one separable programme).

    Raises:
        ValueError: for a robot with fewer than 4 cables (no wrench closure of 3 torques).
    """
    _check_closure_cables(robot, "the wrench-closure measure")
    out = _target_rollout_jit(robot, target)
    W = np.asarray(structure_matrices(out), dtype=np.float64)
    valid = np.asarray(jnp.all(out.valid, axis=-1))
    cand = np.array([bool(v) and _rank3(w, rank_tol) for w, v in zip(W, valid, strict=True)])
    mask = np.zeros(W.shape[0], dtype=bool)
    idx = np.flatnonzero(cand)
    if W.shape[-1] == 4:
        mask[idx] = [_wc_null(W[i], tension_tol) for i in idx]
    else:
        mask[idx] = _wc_lp_batch(W[idx], tension_tol)
    return mask


def closure_fraction(robot: Robot, target: Target, **kw: Any) -> float:
    """Fraction of the samples of `target` that are wrench closure (`wrench_closure_mask`)."""
    return float(np.mean(wrench_closure_mask(robot, target, **kw)))
