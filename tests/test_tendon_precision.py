"""Float32 == float64 for tendon states, lengths and Jacobians (issue 9 (d)).

The float32 model is `load_model(..., float32=True)`; the float64 reference is the SAME model
(its float32-rounded arrays widened to float64) at the SAME (float32-rounded) configurations,
so the difference measures the float32 arithmetic alone, not the rounding of the inputs.

Tolerance, from the condition of the computation. Every length is a sum over the path's
pieces of |x_end - x_start| with x world points computed through a few rotations and offsets:
each coordinate carries an absolute error of a few units of roundoff u = 2^-24 times the size
of the coordinates, X = max |site_xpos|, and the sum of n path elements adds them, so
|L32 - L64| <= c u n X with c of order ten (the depth of the forward kinematics and the
kernels' few operations). The Jacobian is a sum of u_piece . (a x (x - anchor)) terms whose
directions carry the same absolute point errors divided by the piece lengths: the same bound
with a larger constant near-tangent. Measured maxima over 2000 random poses: L 2.5, J 7.8
(in units of u n X; the wrap test model), so c = 32 (L) and 64 (J) leave a margin of 4-8 and
still catch a formula that loses float32 digits (e.g. an atan2 or a 1 - cos with error 1e-5).
"""

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from test_tree import random_qpos

from tests.mjcf_models import MYO, WRAP_XML
from wrapjax._src.tendon.paths import tendon_kinematics
from wrapjax.cli.tendons import load_model

# The full tier: float32 against float64 on 1000 poses of larger models.
pytestmark = pytest.mark.slow

N = 1000
U32 = float(np.finfo(np.float32).eps) / 2
MODELS = {"wraps": WRAP_XML, "myoelbow": os.path.join(MYO, "elbow/myoelbow_2dof6muscles.xml")}


def _mj(src):
    if src.lstrip().startswith("<"):
        return mujoco.MjModel.from_xml_string(src)
    return mujoco.MjModel.from_xml_path(src)


_kin = jax.jit(jax.vmap(lambda mod, q: tendon_kinematics(mod, q), in_axes=(None, 0)))


@pytest.fixture(scope="module", params=list(MODELS))
def both(request):
    src = MODELS[request.param]
    m = _mj(src)
    m32 = load_model(src, float32=True)
    leaves, treedef = jax.tree_util.tree_flatten(m32)
    assert all(x.dtype == jnp.float32 for x in leaves)
    m64 = jax.tree_util.tree_unflatten(
        treedef, [jnp.asarray(np.asarray(x), jnp.float64) for x in leaves]
    )
    Q = random_qpos(m, N, np.random.default_rng(50)).astype(np.float32)
    k32 = _kin(m32, jnp.asarray(Q))
    k64 = _kin(m64, jnp.asarray(Q, jnp.float64))
    d = mujoco.MjData(m)
    X = 0.0
    for q in Q[:100]:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        X = max(X, float(np.abs(d.site_xpos).max()))
    n = np.asarray([len(p) for p in m64.tendons], dtype=float)
    return m64, k32, k64, U32 * n * X


def test_float32_states_are_the_float64_states(both):
    model, k32, k64, _ = both
    assert k32.lengths.length.dtype == jnp.float32 and k32.jacobian.dtype == jnp.float32
    side32, side64 = np.asarray(k32.state.side), np.asarray(k64.state.side)
    # A float32 decision may differ only within roundoff of MuJoCo's wrap test: rare.
    same = np.all(side32 == side64, axis=1)
    assert same.mean() >= 0.99
    assert len(np.unique(side64)) >= 2  # the poses cover wrapped and straight states
    a32, a64 = np.asarray(k32.state.angle, np.float64), np.asarray(k64.state.angle)
    np.testing.assert_allclose(a32[same], a64[same], rtol=0, atol=1e-4)
    np.testing.assert_array_equal(
        np.asarray(k32.lengths.valid)[same], np.asarray(k64.lengths.valid)[same]
    )


def test_float32_lengths_are_the_float64_lengths(both):
    model, k32, k64, scale = both
    same = np.all(np.asarray(k32.state.side) == np.asarray(k64.state.side), axis=1)
    L32 = np.asarray(k32.lengths.length, np.float64)[same]
    L64 = np.asarray(k64.lengths.length)[same]
    err = np.abs(L32 - L64) / scale
    assert err.max() <= 32.0, err.max()
    assert err.max() > 0.01  # float32 really ran (not a float64 computation in disguise)


def test_float32_jacobians_are_the_float64_jacobians(both):
    model, k32, k64, scale = both
    same = np.all(np.asarray(k32.state.side) == np.asarray(k64.state.side), axis=1)
    J32 = np.asarray(k32.jacobian, np.float64)[same]
    J64 = np.asarray(k64.jacobian)[same]
    err = np.abs(J32 - J64).max(axis=-1) / scale
    assert err.max() <= 64.0, err.max()
    assert np.abs(J64).max() > 1e-2
