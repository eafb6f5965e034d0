"""`compiler.materialized`: the identity, computed into memory before its consumers read it.

References: the input itself (bit for bit, every dtype and shape, the loop run once or twice),
the gradient of the identity, vmap == loop, and XLA's compiled program (the loop that makes the
boundary is still there after optimisation, and its body writes one element, not the array).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wrapjax._src.compiler import materialized, runtime_scalar


def _arrays(rng):
    return {
        "f32": jnp.asarray(rng.normal(size=(4, 5)), jnp.float32),
        "f64": jnp.asarray(rng.normal(size=(3, 2, 2)), jnp.float64),
        "bool": jnp.asarray(rng.random(7) < 0.5),
        "int": jnp.asarray(rng.integers(-9, 9, size=(6,)), jnp.int32),
        "scalar": jnp.float64(-2.5),
        "empty": jnp.zeros((0, 3), jnp.float32),
    }


@pytest.mark.parametrize("ref", [1.0, float("nan")], ids=["once", "twice"])
def test_identity_bit_for_bit(ref):
    # ref NaN runs the loop body twice: still the identity.
    x = _arrays(np.random.default_rng(0))
    y = jax.jit(materialized)(x, jnp.float64(ref))
    assert jax.tree_util.tree_structure(y) == jax.tree_util.tree_structure(x)
    for k in x:
        assert y[k].dtype == x[k].dtype and y[k].shape == x[k].shape, k
        np.testing.assert_array_equal(np.asarray(y[k]), np.asarray(x[k]), err_msg=k)


def test_gradient_is_the_identity_and_vmap_equals_loop():
    x = jnp.asarray(np.random.default_rng(1).normal(size=(5, 3)))

    def loss(x):
        return jnp.sum(jnp.sin(materialized(x * x, runtime_scalar(x))))

    np.testing.assert_allclose(jax.grad(loss)(x), 2 * x * jnp.cos(x * x), rtol=1e-14)
    v = jax.vmap(lambda r: materialized(jnp.cos(r), r[0]))(x)
    loop = jnp.stack([materialized(jnp.cos(r), r[0]) for r in x])
    np.testing.assert_array_equal(np.asarray(v), np.asarray(loop))
    np.testing.assert_array_equal(np.asarray(v), np.asarray(jnp.cos(x)))


def test_boundary_survives_optimisation_and_writes_one_element():
    x = jnp.arange(1_000_000, dtype=jnp.float32)
    compiled = jax.jit(lambda x: materialized(x * 2, runtime_scalar(x))).lower(x).compile()
    text = compiled.as_text()
    assert " while(" in text  # XLA could not drop the loop: x * 2 is written before it is read
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    if not cost or "bytes accessed" not in cost:
        pytest.skip("this jaxlib's cost analysis gives no byte count")
    # Reading x and writing x * 2 is 2 x.nbytes; a body that rewrote the whole array (what
    # the loop did before: a select over every element) adds 2 x.nbytes more.
    assert cost["bytes accessed"] < 2.5 * x.nbytes, cost["bytes accessed"] / x.nbytes
