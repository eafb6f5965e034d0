"""What the two pose-from-lengths solvers share: solver options, input checks, the carried state.

`wrapjax._src.pose` (the link robot: a rotation from cable lengths) and
`wrapjax._src.tendon.pose` (MJCF models: joint coordinates from tendon lengths) solve the same
least-squares problem with the same stopping rules and validate the same kinds of input. This
module is the one home of:

* `SolverOptions`: the iteration budget, residual tolerance and length noise, validated before
  tracing (`solver_options`), and the tolerances derived from them (`SolverOptions.tolerances`:
  the step tolerance `xtol` and the residual tolerance per length sample);
* the input checks (`check_type`, `check_lengths`, `check_state`), each raising the caller's
  error class with the argument's name (and the 0-based index of the cable/tendon at fault);
* `gradient_free_state`: the discrete wrap state as a solver carries it (fixed dtypes, no
  gradient).

The error classes stay the callers' (`PoseInputError`, `TendonPoseInputError`): each check takes
an `error(message, key, index)` callable that builds the exception to raise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.numerics import POSE_STEP_TOL_FACTOR

__all__ = [
    "ErrorFactory",
    "SolverOptions",
    "Tolerances",
    "check_lengths",
    "check_state",
    "check_type",
    "Prepared",
    "gradient_free_state",
    "identification_statement",
    "prepare",
    "rank_distinct",
    "solver_options",
]

# error(message, key, index) -> the exception to raise (index: 0-based cable/tendon or None).
ErrorFactory = Callable[[str, str, "int | None"], Exception]


class Tolerances(NamedTuple):
    """Stopping and acceptance tolerances of one solve (or of every sample of a sequence).

    Attributes:
        xtol: largest Gauss-Newton step (tangent-space norm: rad for rotations and hinges,
            length unit for slides) at which the iteration stops, `POSE_STEP_TOL_FACTOR
            sqrt(eps)` of the dtype (a Python float: static).
        residual_tol: (...,) largest RMS length error counted as converged, one per length
            sample (the shape of `L` without its last axis), length unit.
    """

    xtol: float
    residual_tol: jax.Array


class SolverOptions(NamedTuple):
    """The options every pose-from-lengths solver takes (validated by `solver_options`).

    Attributes:
        iterations: iteration budget per solve (static, >= 1).
        residual_tol: largest RMS length error counted as converged, length unit; None: the
            default `sqrt(eps) max(1, max |L|)` per sample, plus `3 length_std` when given.
        length_std: standard deviation of the length noise, length unit (None: per unit
            variance in the covariance).
    """

    iterations: int
    residual_tol: Any
    length_std: Any

    def tolerances(self, dtype, L: Any) -> Tolerances:
        """`Tolerances` for lengths `L (..., count)` in `dtype` (traceable in `L`)."""
        eps = float(jnp.finfo(dtype).eps)
        xtol = POSE_STEP_TOL_FACTOR * math.sqrt(eps)
        if self.residual_tol is None:
            rtol = math.sqrt(eps) * jnp.maximum(1.0, jnp.max(jnp.abs(L), axis=-1))
            if self.length_std is not None:
                rtol = rtol + 3.0 * self.length_std
        else:
            rtol = jnp.broadcast_to(jnp.asarray(self.residual_tol, dtype), np.shape(L)[:-1])
        return Tolerances(xtol, rtol)


def solver_options(
    iterations: Any, residual_tol: Any, length_std: Any, *, error: ErrorFactory
) -> SolverOptions:
    """Validated `SolverOptions` (before tracing; traced tolerances are accepted unchecked).

    Raises:
        the caller's error (`error(message, key, None)`) naming `iterations` (not an integer
        >= 1), `residual_tol` or `length_std` (not a finite value >= 0).
    """
    if not isinstance(iterations, int) or iterations < 1:
        raise error(f"iterations: expected an integer >= 1, got {iterations!r}", "iterations", None)
    for name, v in (("residual_tol", residual_tol), ("length_std", length_std)):
        if v is not None and not isinstance(v, jax.core.Tracer):
            fv = float(v)
            if not math.isfinite(fv) or fv < 0:
                raise error(f"{name}: expected a finite value >= 0, got {v!r}", name, None)
    return SolverOptions(iterations, residual_tol, length_std)


def check_type(obj: Any, cls: type, key: str, *, error: ErrorFactory) -> None:
    """Raises `error` naming `key` unless `obj` is a `cls` (e.g. a `wrapjax.Robot`)."""
    if not isinstance(obj, cls):
        raise error(
            f"{key}: expected a wrapjax.{cls.__name__}, got {type(obj).__name__}", key, None
        )


def check_lengths(
    lengths: Any,
    name: str,
    ndim: int,
    *,
    count: int,
    symbol: str,
    noun: str,
    label: Callable[[int], str],
    error: ErrorFactory,
    positive: Any = None,
) -> None:
    """Measured lengths: shape `(count,)` (ndim 1) or `(T, count)` with T >= 1 (ndim 2), every
    value finite and > 0 (values checked only when concrete; with `positive`, a (count,) bool
    sequence, only the cables/tendons it marks must be > 0: a fixed tendon's length, a sum of
    coefficients times joint values, can be any number).

    Args:
        lengths: the array.
        name: the argument's name (the error's key, the message's start).
        ndim: 1 or 2.
        count: the number of cables/tendons; `symbol` ("m", "ntendon") names it in the
            expected shape, `noun` (" cables" or "") follows the count.
        label: `label(i)` names the 0-based cable/tendon `i` in a message ("cable 3").
        error: the caller's error factory; the index passed is the cable/tendon at fault.
    """
    shape = np.shape(lengths)
    want = f"({symbol},)" if ndim == 1 else f"(T, {symbol})"
    if len(shape) != ndim or shape[-1] != count or (ndim == 2 and shape[0] < 1):
        raise error(
            f"{name}: expected shape {want} with {symbol} = {count}{noun}, got {shape}", name, None
        )
    if isinstance(lengths, jax.core.Tracer):
        return
    arr = np.asarray(lengths, dtype=np.float64)
    pos = np.ones(count, bool) if positive is None else np.asarray(positive, bool)
    for bad, what in ((~np.isfinite(arr), "non-finite"), ((arr <= 0) & pos, "non-positive")):
        if bad.any():
            idx = np.argwhere(bad)[0]
            i = int(idx[-1])
            where = label(i) + (f", sample {int(idx[0])}" if ndim == 2 else "")
            if what == "non-finite":
                message = f"{name}: non-finite length ({where})"
            else:
                message = f"{name}: lengths must be > 0, got {arr[tuple(idx)]:.6g} ({where})"
            raise error(message, name, i)


def check_state(
    state: Any,
    types: type | tuple[type, ...],
    type_name: str,
    fields: tuple[str, ...],
    count: int,
    name: str,
    *,
    error: ErrorFactory,
    per: str = "",
) -> None:
    """A wrap state: an instance of `types` (named `type_name` in the message) whose `fields`
    all have shape `(count,)` (`per` is appended to the expected shape, e.g. " (one entry
    per wrap)")."""
    if not isinstance(state, types):
        raise error(f"{name}: expected a {type_name}, got {type(state).__name__}", name, None)
    for f in fields:
        shp = np.shape(getattr(state, f))
        if shp != (count,):
            raise error(f"{name}.{f}: expected shape ({count},){per}, got {shp}", name, None)


def gradient_free_state(state: Any, dtype, cls: type) -> Any:
    """The discrete wrap state as the solver carries it: a `cls` (a 4-field NamedTuple:
    direction/side int32, revolutions/turns int32, wrap angle in `dtype` (rad), ok bool) with
    fixed dtypes and no gradient."""
    side, turns, angle, ok = state
    return jax.lax.stop_gradient(
        cls(
            jnp.asarray(side, jnp.int32),
            jnp.asarray(turns, jnp.int32),
            jnp.asarray(angle, dtype),
            jnp.asarray(ok, bool),
        )
    )


def rank_distinct(
    ok: np.ndarray,
    residual: np.ndarray,
    same: Callable[[int, int], bool],
    limit: int,
) -> list[int]:
    """Indices of the admissible (`ok`) solutions, smallest `residual` first (stable), without
    duplicates (`same(i, j)`: solution i repeats the kept j), at most `limit` of them."""
    order = np.argsort(np.where(ok, residual, np.inf), kind="stable")
    kept: list[int] = []
    for idx in order:
        if not ok[idx] or len(kept) >= limit:
            break
        if any(same(int(idx), j) for j in kept):
            continue
        kept.append(int(idx))
    return kept


def identification_statement(
    fits: int, best_residual: float | None, residual_tol: float, *, unknown: str, what: str,
    none_valid: str, advice: str
) -> str:  # fmt: skip
    """The plain-language summary of a start-up identification.

    Args:
        fits: how many ranked candidates fit the lengths.
        best_residual: the smallest RMS length error among the candidates (None: none).
        residual_tol: the tolerance a fitting candidate is within, length unit.
        unknown: what is identified with the wrap state ("pose", "configuration").
        what: what was enumerated, for "no ... reproduces the lengths".
        none_valid: the statement when no candidate has a valid path.
        advice: how to separate several fitting candidates.
    """
    if fits == 0:
        if best_residual is None:
            return none_valid
        return f"no {what} reproduces the lengths (best RMS error {best_residual:.3g})"
    if fits == 1:
        return f"the wrap state and the {unknown} are identified from the lengths alone"
    return (
        f"{fits} candidates reproduce the lengths within {residual_tol:.3g} and cannot be told "
        f"apart from them alone; {advice}"
    )


class Prepared(NamedTuple):
    """Checked inputs cast for tracing (see `prepare`).

    Attributes:
        L: (..., count) lengths in the model's dtype, length unit.
        guess: the starting point (rotation (3, 3) or qpos (nq,)) in that dtype.
        state: the gradient-free wrap state (`gradient_free_state`).
        tol: the `Tolerances` for `L`.
    """

    L: jax.Array
    guess: jax.Array
    state: Any
    tol: Tolerances


def prepare(
    lengths: Any, guess: Any, state: Any, dtype, options: SolverOptions, state_cls
) -> Prepared:
    """Already-checked inputs as the solvers take them: arrays of `dtype`, the state as a
    gradient-free `state_cls`, and the tolerances from `options`."""
    L = jnp.asarray(lengths, dtype)
    return Prepared(
        L,
        jnp.asarray(guess, dtype),
        gradient_free_state(state, dtype, state_cls),
        options.tolerances(dtype, L),
    )
