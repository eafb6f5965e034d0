"""Helpers that steer how XLA compiles a graph (not its values).

`materialized(x, ref)`: the identity on a pytree x, computed into memory before any consumer
reads it. XLA:CPU fuses a producer into every consumer, recomputing it per consumer and per
element; for a concatenation or transpose consumer it emits a scalar, element-by-element loop
with the producer's whole expression inside. `jax.lax.optimization_barrier` does not prevent
this on CPU (the barrier is removed before fusion). A `while` loop whose trip count XLA cannot
know at compile time is a real fusion boundary: its body runs once (twice when `ref` is NaN;
the body is the identity either way), so x is written to a buffer and consumers read it.
The body writes one element of each array in place (its first, flipped only where the loop
counter is negative: never), so the boundary costs no copy: a body that selected every element
read and wrote each array once more (on myo-sim's myolegs, 10^5 poses in float32, these loops
took 55 of 450 ms; with the one-element write `tendon_kinematics_batch` ran 1.06-1.25x faster,
bit for bit the same outputs).

Differentiable: the tangent passes through unchanged (`jax.custom_jvp`; linear, so reverse mode
works too); `vmap` batches the loop as any other.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["materialized", "runtime_scalar"]


def _flip(a: jax.Array) -> jax.Array:
    return ~a if a.dtype == bool else -a


def _touch_first(a: jax.Array, flip: jax.Array) -> jax.Array:
    """a with its first element flipped where `flip` (never at run time): an in-place write
    of one element, so the loop copies nothing (flipping every element read and wrote all
    of a, once per `materialized`)."""
    if a.size == 0:
        return a
    corner = jax.lax.slice(a, (0,) * a.ndim, (1,) * a.ndim)
    corner = jnp.where(flip, _flip(corner), corner)
    return jax.lax.dynamic_update_slice(a, corner, (0,) * a.ndim)


def runtime_scalar(x: jax.Array) -> jax.Array:
    """A scalar read from the array x at run time, for `materialized`'s `ref`: its first
    entry, or a zero when x is empty (then nothing depends on run-time values)."""
    x = jnp.asarray(x)
    return jnp.reshape(x, (-1,))[0] if x.size else jnp.zeros((), x.dtype)


@jax.custom_jvp
def materialized(x, ref: jax.Array):
    """x (any pytree of arrays), materialised; `ref` a runtime scalar (any real value; only
    its NaN-ness is read, so that the trip count is unknown to the compiler)."""
    trips = 1 + (ref != ref).astype(jnp.int32)

    def body(carry):
        i, y = carry
        # Never flips (i >= 0), but the compiler cannot drop the loop as the identity.
        return i + 1, jax.tree_util.tree_map(lambda a: _touch_first(a, i < 0), y)

    return jax.lax.while_loop(lambda c: c[0] < trips, body, (jnp.int32(0), x))[1]


@materialized.defjvp
def _materialized_jvp(primals, tangents):
    x, ref = primals
    return materialized(x, ref), tangents[0]
