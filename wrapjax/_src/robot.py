"""The robot description: a cylindrical link on a spherical joint and its cables.

`Robot` is a JAX pytree whose array fields are the parameters a designer differentiates
(`a`, `P`, `rA`, `h`, and the optional link length `L`). Its `name`, `units` and
`cable_diameter` are static metadata (pytree aux data, not leaves): they are carried unchanged
through `jit`, `grad`, `tree_map`, `astype` and unflattening, and never differentiated.
The cable diameter is a physical given used by the cable-cable interference test (a boolean
per pose), not a design variable: keeping it out of the leaves leaves the pytree structure,
gradient pytrees and optimiser states of the design code unchanged. Where a gradient with
respect to the diameter is wanted (the clearances are affine in it), pass it explicitly as
the traced `cable_diameter=` argument of `wrapjax.cable_interference`. Validation runs only in the
user-facing constructor, on concrete values; pytree reconstruction (inside `jit`, `grad`,
optax updates) bypasses it, so gradient pytrees of any value are legal.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Robot",
    "validate_cable_diameter",
    "validate_robot_arrays",
    "validate_robot_metadata",
]

_FIELDS = ("a", "P", "rA", "h", "L")
_META = ("name", "units", "cable_diameter")


def _float_dtype(dtype: Any) -> Any:
    """The float dtype to store parameters in (JAX's default float when `dtype` is None)."""
    if dtype is None:
        return jnp.asarray(0.0).dtype
    return jnp.dtype(dtype)


def _as_float_array(name: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"Robot.{name}: expected numbers, got {value!r}") from exc
    return arr


def validate_robot_arrays(a: Any, P: Any, rA: Any, h: Any, L: Any = None) -> tuple:
    """Checks a robot's parameters and returns them as float64 NumPy arrays.

    Args:
        a: () cylinder radius (length unit, e.g. cm), > 0.
        P: (m, 3) cable base points in the world frame {O}.
        rA: (m,) attachment angles about the link axis, rad.
        h: (m,) attachment heights along the link axis, link frame.
        L: optional () link length; then 0 <= h_i <= L.

    Returns:
        The tuple (a, P, rA, h, L) as NumPy float64 arrays (L may be None).

    Raises:
        ValueError: naming the field and the problem (shape, non-finite value, a <= 0,
            a base point inside or on the cylinder for every pose: |P_i| <= a, heights
            outside the link).
    """
    a_ = _as_float_array("a", a)
    P_ = _as_float_array("P", P)
    rA_ = _as_float_array("rA", rA)
    h_ = _as_float_array("h", h)
    if a_.shape != ():
        raise ValueError(f"Robot.a: expected a scalar radius, got shape {a_.shape}")
    if P_.ndim != 2 or P_.shape[1] != 3 or P_.shape[0] < 1:
        raise ValueError(f"Robot.P: expected shape (m, 3) with m >= 1, got {P_.shape}")
    m = P_.shape[0]
    for name, arr in (("rA", rA_), ("h", h_)):
        if arr.shape != (m,):
            raise ValueError(
                f"Robot.{name}: expected shape ({m},) to match P's {m} cables, got {arr.shape}"
            )
    if not np.isfinite(a_):
        raise ValueError(f"Robot.a: non-finite value {float(a_)}")
    for name, arr in (("P", P_), ("rA", rA_), ("h", h_)):
        if not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0]
            where = f"cable {int(bad[0]) + 1}"
            if arr.ndim == 2:
                where += f", coordinate {'xyz'[int(bad[1])]}"
            raise ValueError(f"Robot.{name}: non-finite value ({where})")
    if a_ <= 0:
        raise ValueError(f"Robot.a: the cylinder radius must be > 0, got {float(a_)}")
    dist = np.linalg.norm(P_, axis=1)
    inside = np.nonzero(dist <= a_)[0]
    if inside.size:
        i = int(inside[0])
        raise ValueError(
            f"Robot.P (cable {i + 1}): base point is inside or on the cylinder for every pose "
            f"(|P| = {dist[i]:.6g} <= a = {float(a_):.6g}); it must satisfy rho > a"
        )
    L_ = None
    if L is not None:
        L_ = _as_float_array("L", L)
        if L_.shape != () or not np.isfinite(L_) or L_ <= 0:
            raise ValueError(f"Robot.L: expected a finite scalar link length > 0, got {L!r}")
        out = np.nonzero((h_ < 0) | (h_ > L_))[0]
        if out.size:
            i = int(out[0])
            raise ValueError(
                f"Robot.h (cable {i + 1}): attachment height {h_[i]:.6g} is outside the link "
                f"[0, {float(L_):g}]"
            )
    return a_, P_, rA_, h_, L_


@dataclasses.dataclass(frozen=True, init=False, eq=False)
class Robot:
    """A single-link cable robot: a cylinder of radius `a` on a spherical joint at the origin.

    The link frame {Oc} has its z-axis along the cylinder axis; at `R = I` the link points
    along world +z. Cable i (numbered from 1 in messages) runs from the base point `P[i]`
    (world frame {O}) to the attachment point `A_i = (a cos rA[i], a sin rA[i], h[i])`
    (link frame). Lengths are in the robot's `units` (the paper uses cm); angles in rad.

    Attributes:
        a: () cylinder radius.
        P: (m, 3) base points, world frame.
        rA: (m,) attachment angles, rad.
        h: (m,) attachment heights, link frame.
        L: optional () link length (the cylinder spans z in [0, L]); None = infinite.
        name: optional str, a label (static metadata, not a pytree leaf).
        units: optional str, the length unit of `a`, `P`, `h`, `L` (e.g. "cm", "m"); used to
            label plots and written to robot files (static metadata, not a pytree leaf).
        cable_diameter: optional float, the diameter of every cable in the robot's length
            unit (> 0), for the cable-cable interference test (`wrapjax.cable_interference`,
            the `cables_clear` region of `wrapjax.workspace`); None = not given (static
            metadata, not a pytree leaf).
    """

    a: jax.Array
    P: jax.Array
    rA: jax.Array
    h: jax.Array
    L: jax.Array | None
    name: str | None
    units: str | None
    cable_diameter: float | None

    def __init__(
        self,
        a: Any,
        P: Any,
        rA: Any,
        h: Any,
        L: Any = None,
        *,
        dtype: Any = None,
        name: str | None = None,
        units: str | None = None,
        cable_diameter: float | None = None,
    ):
        """Validates the parameters and stores them as JAX arrays of `dtype`.

        Args:
            a: () radius, > 0.
            P: (m, 3) base points in the world frame.
            rA: (m,) attachment angles, rad.
            h: (m,) attachment heights.
            L: optional link length.
            dtype: float dtype of the stored arrays (default: JAX's default float, float64
                when `jax_enable_x64` is on).
            name: optional label.
            units: optional length unit (e.g. "cm", "m"), for labels and files only: no
                value is converted.
            cable_diameter: optional diameter of the cables, robot length unit, finite and
                > 0 (stored as a Python float).

        Raises:
            ValueError: on bad input, naming the field (see `validate_robot_arrays`).
        """
        vals = validate_robot_arrays(a, P, rA, h, L)
        meta = (*validate_robot_metadata(name, units), validate_cable_diameter(cable_diameter))
        dt = _float_dtype(dtype)
        for field, val in zip(_FIELDS, vals, strict=True):
            object.__setattr__(self, field, None if val is None else jnp.asarray(val, dtype=dt))
        for field, val in zip(_META, meta, strict=True):
            object.__setattr__(self, field, val)

    @property
    def m(self) -> int:
        """Number of cables."""
        return int(self.P.shape[0])

    @property
    def A_link(self) -> jax.Array:
        """(m, 3) attachment points A_i in the link frame."""
        return jnp.stack([self.a * jnp.cos(self.rA), self.a * jnp.sin(self.rA), self.h], axis=-1)

    def astype(self, dtype: Any) -> Robot:
        """A copy with every parameter cast to `dtype` (e.g. `jnp.float32`)."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=dtype), self)

    def replace(self, **changes: Any) -> Robot:
        """A validated copy with some fields replaced (e.g. `robot.replace(h=new_h)`).

        `name`, `units` and `cable_diameter` are kept unless given in `changes` (give
        `cable_diameter=None` to drop the diameter).
        """
        kw = {f: getattr(self, f) for f in _FIELDS + _META}
        kw.update(changes)
        return Robot(**kw, dtype=self.P.dtype)

    def replace_unchecked(self, **changes: Any) -> Robot:
        """A copy with some array fields replaced, without validation (works under `jit`).

        Keeps `name`, `units` and `cable_diameter` (the pytree structure is unchanged), so
        the result can be
        combined with `self` in `tree_map` (e.g. optax updates).
        """
        bad = set(changes) - set(_FIELDS)
        if bad:
            raise ValueError(f"replace_unchecked: unknown field(s) {sorted(bad)}")
        return _unflatten(_aux(self), tuple(changes.get(f, getattr(self, f)) for f in _FIELDS))

    def __repr__(self) -> str:
        L = None if self.L is None else float(np.asarray(self.L))
        meta = "".join(f", {f}={getattr(self, f)!r}" for f in _META if getattr(self, f) is not None)
        return f"Robot(m={self.m}, a={np.asarray(self.a)!r}, L={L}{meta}, dtype={self.P.dtype})"


def validate_robot_metadata(name: Any, units: Any) -> tuple[str | None, str | None]:
    """Checks `name` and `units` (each None or a non-empty string) and returns them.

    Raises:
        ValueError: naming the field, for a value that is not a string or is empty.
    """
    for field, val in (("name", name), ("units", units)):
        if val is None:
            continue
        if not isinstance(val, str):
            raise ValueError(f"Robot.{field}: expected a string or None, got {val!r}")
        if not val.strip():
            raise ValueError(f"Robot.{field}: expected a non-empty string or None, got {val!r}")
    return name, units


def validate_cable_diameter(value: Any) -> float | None:
    """Checks a cable diameter (None, or a real number that is finite and > 0).

    Returns:
        None or the diameter as a Python float.

    Raises:
        ValueError: naming `Robot.cable_diameter`, for a value that is not a real number (a
            boolean, a string, an array of several values, a traced value) or is not finite
            and > 0.
    """
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or isinstance(value, jax.core.Tracer):
        raise ValueError(f"Robot.cable_diameter: expected a number or None, got {value!r}")
    try:
        arr = np.asarray(value)
    except Exception:  # noqa: BLE001 (any object numpy cannot read)
        arr = None
    if arr is None or arr.shape != () or arr.dtype.kind not in "iuf":
        raise ValueError(
            f"Robot.cable_diameter: expected one number (the diameter of every cable) or "
            f"None, got {value!r}"
        )
    d = float(arr)
    if not (math.isfinite(d) and d > 0):
        raise ValueError(f"Robot.cable_diameter: expected a finite diameter > 0, got {d!r}")
    return d


def _aux(r: Robot) -> tuple:
    return tuple(getattr(r, f, None) for f in _META)


def _flatten_with_keys(r: Robot):
    children = tuple((jax.tree_util.GetAttrKey(f), getattr(r, f)) for f in _FIELDS)
    return children, _aux(r)


def _unflatten(aux: tuple | None, children) -> Robot:
    obj = object.__new__(Robot)
    for field, val in zip(_FIELDS, children, strict=True):
        object.__setattr__(obj, field, val)
    # A shorter aux (callers written before `cable_diameter`: (name, units)) means None for
    # the rest.
    aux = tuple(aux if aux is not None else ()) + (None,) * (len(_META) - len(aux or ()))
    for field, val in zip(_META, aux, strict=True):
        object.__setattr__(obj, field, val)
    return obj


jax.tree_util.register_pytree_with_keys(
    Robot,
    _flatten_with_keys,
    _unflatten,
    flatten_func=lambda r: (tuple(getattr(r, f) for f in _FIELDS), _aux(r)),
)
