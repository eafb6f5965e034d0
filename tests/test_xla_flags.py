"""The XLA:CPU workaround (wrapjax/_src/xla_flags.py) and the float32 results it protects.

jaxlib 0.10's YNNPACK reduce fusion returns wrong float32 values for batch rows from about 780
on in fusions such as ``c + sum(A * x, axis=-1)`` (found on the assembled myolegs model: body
positions wrong by up to 3e-2 m from pose 780 of a 1000-pose batch, float64 exact). These tests
check that wrapjax's flags are in force in this process (and that a user's own setting of an
option wins), that large float32 batches equal float64 / MuJoCo row by row (rows past 780
included), and that a late import warns.
"""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from test_tendon import mujoco_tendons
from test_tendon_gathered import _legs_xml
from test_tree import random_qpos

import wrapjax as wj
from wrapjax._src import xla_flags
from wrapjax._src.tendon import paths
from wrapjax._src.tree.kinematics import body_poses

B = 1000  # the defect showed from row 780 on


def _to_float32(model):
    return jax.tree_util.tree_map(
        lambda a: a.astype(jnp.float32) if getattr(a, "dtype", None) == jnp.float64 else a, model
    )


def test_flag_is_set_before_the_backend_started():
    assert xla_flags._jaxlib_version() >= xla_flags._FIRST_JAXLIB
    assert xla_flags.YNN_FLAG in os.environ.get("XLA_FLAGS", "")
    assert xla_flags.EMITTER_FLAG in os.environ.get("XLA_FLAGS", "")
    assert not xla_flags._state.get("backend_existed", False)
    assert xla_flags.active() and xla_flags.emitter_flag_active()


def test_the_users_own_setting_of_an_option_wins():
    """XLA_FLAGS naming an option already: wrapjax leaves that option alone, adds the other."""
    code = "import os, wrapjax; print(os.environ['XLA_FLAGS'])\n"
    env = dict(os.environ, XLA_FLAGS="--xla_cpu_use_fusion_emitters=true")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    flags = out.stdout.strip().splitlines()[-1].split()
    assert flags == ["--xla_cpu_use_fusion_emitters=true", xla_flags.YNN_FLAG], flags


def test_float32_matrix_times_gathered_vectors_plus_constant_row_by_row():
    """The minimal pattern: c + sum(R * x[idx][..., None, :], -1), (B, 14, 3) float32, against
    NumPy in float64 for every row (the faulty fusion was wrong on rows >= 780)."""
    rng = np.random.default_rng(0)
    idx = rng.integers(0, 29, size=14)
    x = rng.normal(size=(B, 29, 3)).astype(np.float32)
    R = rng.normal(size=(14, 3, 3)).astype(np.float32)
    c = rng.normal(size=(14, 3)).astype(np.float32)
    f = jax.jit(
        jax.vmap(lambda v: jnp.asarray(c) + jnp.sum(jnp.asarray(R) * v[idx][..., None, :], -1))
    )
    got = np.asarray(f(jnp.asarray(x)), np.float64)
    want = c + np.einsum("nij,bnj->bni", R.astype(np.float64), x[:, idx].astype(np.float64))
    err = np.abs(got - want).max(axis=(1, 2))
    assert err.max() < 1e-5 * (1 + np.abs(want).max()), np.nonzero(err > 1e-5)[0][:5]


@pytest.mark.slow
def test_myolegs_float32_batch_equals_mujoco_row_by_row(tmp_path):
    """Body positions and tendon lengths of the assembled myolegs model, float32, vmapped over
    1000 random poses, against MuJoCo (float64) for every row: within float32 round-off."""
    path = _legs_xml(str(tmp_path))
    m = mujoco.MjModel.from_xml_path(path)
    d = mujoco.MjData(m)
    model = _to_float32(wj.load_mjcf(path))
    Q = random_qpos(m, B, np.random.default_rng(7))
    X = np.empty((B, m.nbody, 3))
    for i, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        X[i] = d.xpos
    xpos = jax.jit(jax.vmap(lambda q: body_poses(model, q).xpos))(jnp.asarray(Q, jnp.float32))
    err = np.abs(np.asarray(xpos, np.float64) - X).max(axis=(1, 2))
    assert err.max() < 2e-6, (err.max(), np.nonzero(err > 2e-6)[0][:5])
    L_ref, _ = mujoco_tendons(m, Q)
    k = jax.jit(jax.vmap(lambda q: paths.tendon_kinematics(model, q)))(jnp.asarray(Q, jnp.float32))
    ok = np.asarray(k.lengths.valid)
    rel = np.abs(np.asarray(k.lengths.length, np.float64) - L_ref) / L_ref
    assert ok[780:].mean() > 0.9
    assert rel[ok].max() < 1e-4, rel[ok].max()
    # the batch-last gathered evaluation (tendon_kinematics_batch), float32 as well
    kb = jax.jit(lambda Q: wj.tendon_kinematics_batch(model, Q, chunk=256))(
        jnp.asarray(Q, jnp.float32)
    )
    okb = np.asarray(kb.lengths.valid)
    relb = np.abs(np.asarray(kb.lengths.length, np.float64) - L_ref) / L_ref
    assert okb[780:].mean() > 0.9
    assert relb[okb].max() < 1e-4, relb[okb].max()


@pytest.mark.slow
def test_a_late_import_warns():
    """Started backend first, wrapjax second: the flags cannot act, and wrapjax says so."""
    code = (
        "import warnings, jax; jax.numpy.ones(1).block_until_ready()\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    import wrapjax\n"
        "print(sum(c.category.__name__ == 'XlaWorkaroundWarning' for c in w))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "1"
