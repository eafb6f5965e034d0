"""Every MJCF model with tendons that dm_control, myosuite and myo_sim ship loads with
`load_mjcf` and agrees with MuJoCo (issue "every real model loads"; tests/corpus_models.py
finds them).

Per model: MuJoCo's ten_length and ten_J (mj_kinematics + mj_comPos + mj_tendon) at a few random
poses against one `tendon_kinematics_batch` call (one compile per model), to 1e-9, and `valid`
at every (pose, tendon) entry, since each value is MuJoCo's (benchmarks/bench_corpus.py prints
the same comparison as a table, with compile and run times).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from corpus_models import corpus_models, missing_packages, mujoco_tendons, random_qpos

import wrapjax as wj

pytestmark = pytest.mark.slow

if missing_packages():
    pytest.skip(
        f"the MJCF corpus needs {', '.join(missing_packages())} installed (pip install "
        "dm_control myosuite myo_sim --no-deps)",
        allow_module_level=True,
    )

MODELS = corpus_models()
POSES = 4
TOL = 1e-9


def test_the_corpus_holds_the_known_models():
    ids = {c.id for c in MODELS}
    for known in (
        "dm_control/suite/ball_in_cup.xml",
        "myosuite/envs/myo/assets/arm/myoarm_relocate.xml",
        "myosuite/envs/myo/assets/arm/myoarm_bionic_bimanual.xml",
        "myosuite/envs/myo/assets/leg/myolegs_chasetag.xml",
        "myosuite/envs/myo/assets/leg_soccer/myolegs_soccer.xml",
        "myo_sim/models/legacy/finger/myofinger_v0.xml",
    ):
        assert known in ids
    assert sum(c.nmocap > 0 for c in MODELS) == 4
    assert len(MODELS) >= 30


@pytest.mark.parametrize("case", MODELS, ids=[c.id for c in MODELS])
def test_corpus_model_loads_and_agrees_with_mujoco(case):
    m = case.compile()
    model = wj.load_mjcf(m)
    assert (model.ntendon, model.nq, model.nv) == (m.ntendon, m.nq, m.nv)
    Q = random_qpos(m, POSES, np.random.default_rng(7))
    Q[0] = m.qpos0
    k = jax.jit(wj.tendon_kinematics_batch)(model, jnp.asarray(Q))
    L, J = mujoco_tendons(m, Q)
    np.testing.assert_allclose(np.asarray(k.lengths.length), L, rtol=0, atol=TOL)
    np.testing.assert_allclose(np.asarray(k.jacobian), J, rtol=0, atol=TOL)
    # every value is MuJoCo's (above), so every entry is valid: `valid` means "trust this value"
    assert np.asarray(k.lengths.valid).all()
