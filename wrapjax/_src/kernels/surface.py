"""The interface shared by the wrap-surface kernels (issue 9): one segment p0 -> surface -> p1.

A spatial tendon's site-geom-site piece is one *segment*: from point `p0` to the surface, along a
geodesic of the surface, and off to point `p1`. Each surface module (`cylinder`, `sphere`) exposes,
elementwise over any batch shape, with `p0`, `p1` as (..., 3) arrays in the surface's LOCAL frame
(centre at the origin; cylinder axis = local z) and `radius` (...,) or a scalar, all in one length
unit:

* ``memoryless_state(p0, p1, radius, sidesite=None) -> WrapSegmentState``: MuJoCo's own choice
  (``mju_wrap``/``wrap_circle`` in engine_util_misc.c): wrap when the straight segment cuts the
  surface's circle, or when a sidesite is given and lies on the other side of the segment; the
  side from the sidesite when given, else the shorter way. A sidesite inside the surface (MuJoCo's
  "inside wrapping", kernels/inside.py) is refused: a ValueError for concrete inputs, ``ok =
  False`` under tracing. An end point inside the surface is MuJoCo's "no wrap" (``mju_wrap``
  returns -1): the segment is straight, a trustworthy state (``ok`` True; the path's
  ``degenerate`` flag marks it).
* ``transition(prev, p0, p1, radius, max_step_rad) -> SegmentTransition``: the continuity rule
  from the previous sample (free <-> wrapped both ways, turns counting on the cylinder, the
  nearest branch), with ``ambiguous`` where the step is too coarse. Where an end point is inside
  the surface the new state is straight (MuJoCo's convention; no history can change it), not
  ambiguous.
* ``path(p0, p1, radius, state) -> WrapSegmentPath``: the differentiable kinematics for the chosen
  discrete state.

Fields added to the interface agreed in the brief (for the tree+tendon helper):
* ``SegmentTransition`` (state, ambiguous) is the NamedTuple that `transition` returns; it unpacks
  like the agreed ``(WrapSegmentState, ambiguous)`` pair.
* ``SURFACE_KERNELS`` maps the MJCF geom type ("cylinder", "sphere") to its module.
* ``initial_state(shape, dtype)`` builds a straight, trustworthy state.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = [
    "WrapSegmentState",
    "WrapSegmentPath",
    "SegmentTransition",
    "initial_state",
    "SURFACE_KERNELS",
]


class WrapSegmentState(NamedTuple):
    """Discrete, gradient-free state of one wrap segment, elementwise over any batch shape.

    Attributes:
        side: int32 in {-1, 0, +1}: 0 = the segment is straight (not touching); +1/-1 = wrapped,
            turning positively/negatively about the surface's local +z (cylinder) or about the
            normal of the great-circle plane, ``n = p0 x p1 / |p0 x p1|`` (sphere, see sphere.py).
        turns: int32 completed extra revolutions, ``floor(angle / 2 pi)`` (cylinder; always 0 for
            a sphere).
        angle: wrap angle >= 0, rad (0 when straight), of the xy-projected arc (cylinder) or of
            the great-circle arc (sphere).
        ok: bool, the history is still trustworthy (cumulative: once False, stays False).
    """

    side: jax.Array
    turns: jax.Array
    angle: jax.Array
    ok: jax.Array


class WrapSegmentPath(NamedTuple):
    """Differentiable outputs of one segment p0 -> surface -> p1 (surface frame).

    Attributes:
        length: (...,) total length of the segment (straight parts + arc), length unit.
        tangent0: (..., 3) first tangent point (where the segment from p0 meets the surface);
            p1 when straight, so that the direction p0 -> tangent0 is the straight direction.
        tangent1: (..., 3) second tangent point (where the segment leaves towards p1); p0 when
            straight.
        angle: (...,) differentiable wrap angle, rad (0 when straight).
        valid: (...,) bool, the path is the model's: the state is consistent with the geometry
            (a wrapped state needs both points outside the surface, a point exactly on it being
            the limit case, and a non-negative angle). A straight state is always the model's
            path, also where a point is inside the surface (`degenerate`).
        degenerate: (...,) bool, an end point lies inside the surface (cylinder: its distance
            from the axis is below the radius; sphere: its distance from the centre), or the
            radius is not positive: MuJoCo's ``mju_wrap`` returns -1 there (no wrap) and the
            segment is straight by definition (for an inside wrap, kernels/inside.py, an end
            point inside or on the circle).
    """

    length: jax.Array
    tangent0: jax.Array
    tangent1: jax.Array
    angle: jax.Array
    valid: jax.Array
    degenerate: jax.Array


class SegmentTransition(NamedTuple):
    """Result of one discrete update (`transition`), elementwise.

    Attributes:
        state: the new `WrapSegmentState` (its ``ok`` already and-ed with ``~ambiguous``).
        ambiguous: bool, this step changed the wrap angle by more than ``max_step_rad``, or
            entered a wrap at an angle larger than that, or the geometry is invalid: the branch
            choice is not trustworthy, the sampling is too coarse.
    """

    state: WrapSegmentState
    ambiguous: jax.Array


def initial_state(shape: tuple[int, ...] = (), dtype=None) -> WrapSegmentState:
    """A straight (free), trustworthy state of the given batch shape (angle dtype: `dtype`, default
    JAX's default float)."""
    zi = jnp.zeros(shape, jnp.int32)
    return WrapSegmentState(zi, zi, jnp.zeros(shape, dtype), jnp.ones(shape, bool))


# The dispatch table. The surface modules import this module for the NamedTuples above, so they
# are imported after those are defined.
from wrapjax._src.kernels import cylinder, sphere  # noqa: E402

SURFACE_KERNELS = {"cylinder": cylinder, "sphere": sphere}
