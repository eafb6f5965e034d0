"""MuJoCo C peers of the benchmark: the batched C engine and MJX, on the same poses.

The model is the one of `tests/mujoco_model.py` (a ball-jointed cylinder and one spatial
tendon per cable: site P_i -> cylinder geom with a sidesite -> site A_i at radius
a (1 + 1e-12)), reused when importable, else built here. MuJoCo's tendon wrap has no
memory: it wraps only where the straight segment cuts the cylinder, on the side of the
sidesite, and never more than once round. So it computes the same cable lengths as wrapjax
only on poses where the memoryless path is the wrapjax one; the benchmark compares the cost
of the same work (lengths and length Jacobians at every pose), and reports the agreement.
"""

from __future__ import annotations

import sys
from pathlib import Path

import mujoco
import numpy as np

__all__ = ["build_model", "BatchPeer", "mjx_available", "MjxPeer"]

_TESTS = Path(__file__).resolve().parent.parent / "tests"


def build_model(a: float, P: np.ndarray, rA: np.ndarray, h: np.ndarray) -> mujoco.MjModel:
    """The compiled MjModel (exact site positions), from tests/mujoco_model.py if present.

    Contacts and constraints are disabled (`opt.disableflags`): the model has neither (its
    geom has contype = conaffinity = 0), and the position stage then does only what the
    comparison needs (kinematics, tendons and their Jacobians, the small mass matrix), so that
    MuJoCo is not timed doing work wrapjax does not.
    """
    model = _build_model(a, P, rA, h)
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(
        mujoco.mjtDisableBit.mjDSBL_CONTACT
    )
    return model


def _build_model(a: float, P: np.ndarray, rA: np.ndarray, h: np.ndarray) -> mujoco.MjModel:
    try:
        if str(_TESTS) not in sys.path:
            sys.path.insert(0, str(_TESTS))
        import mujoco_model  # noqa: PLC0415

        return mujoco_model.MujocoCables(a, P, rA, h).model
    except ImportError:
        pass
    P = np.asarray(P, dtype=float)
    m = P.shape[0]
    r_att = a * (1.0 + 1e-12)
    A = np.stack([r_att * np.cos(rA), r_att * np.sin(rA), np.asarray(h, float)], axis=-1)
    S = np.stack([1.5 * a * np.cos(rA), 1.5 * a * np.sin(rA), np.asarray(h, float)], axis=-1)

    def vec(v):
        return " ".join(repr(float(c)) for c in v)

    base = "\n".join(f'<site name="base{i}" pos="{vec(P[i])}"/>' for i in range(m))
    link = "\n".join(
        f'<site name="attach{i}" pos="{vec(A[i])}"/><site name="side{i}" pos="{vec(S[i])}"/>'
        for i in range(m)
    )
    ten = "\n".join(
        f'<spatial name="cable{i}"><site site="base{i}"/>'
        f'<geom geom="cylinder" sidesite="side{i}"/><site site="attach{i}"/></spatial>'
        for i in range(m)
    )
    xml = f"""<mujoco><option gravity="0 0 0"/><worldbody>{base}
<body name="link"><joint name="ball" type="ball"/>
<geom name="cylinder" type="cylinder" size="{a!r} {100 * a!r}" contype="0" conaffinity="0"/>
{link}</body></worldbody><tendon>{ten}</tendon></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    for i in range(m):
        model.site(f"base{i}").pos = P[i]
        model.site(f"attach{i}").pos = A[i]
    return model


class BatchPeer:
    """`mujoco.batch.Batch(model, nsim=N, nthread=k)` at the position stage.

    One call writes the N quaternions, runs `forward(stage=mjSTAGE_POS)` (kinematics and
    tendons, with their Jacobians) and copies `ten_length` (N, m) and the dense ball-joint
    Jacobian (N, m, 3) out.
    """

    def __init__(self, model: mujoco.MjModel, nsim: int, nthread: int):
        import mujoco.batch  # noqa: PLC0415

        self.model = model
        self.batch = mujoco.batch.Batch(model, nsim=nsim, nthread=nthread)
        self.qpos = self.batch.bind("qpos")
        self.ten_length = self.batch.bind("ten_length")
        self.ten_J = self.batch.bind("ten_J")
        m, nv = model.ntendon, model.nv
        # ten_J is sparse (CSR, structure in the model) since MuJoCo 3.6.
        self._rows = np.repeat(np.arange(m), model.ten_J_rownnz)
        self._cols = np.concatenate(
            [
                model.ten_J_colind[
                    model.ten_J_rowadr[t] : model.ten_J_rowadr[t] + model.ten_J_rownnz[t]
                ]
                for t in range(m)
            ]
        )
        self._m, self._nv = m, nv

    def __call__(self, quat: np.ndarray):
        self.qpos[:] = quat
        self.batch.forward(stage=mujoco.mjtStage.mjSTAGE_POS)
        length = self.ten_length.copy()
        jac = np.zeros((quat.shape[0], self._m, self._nv))
        jac[:, self._rows, self._cols] = self.ten_J
        return length, jac


def mjx_available() -> str | None:
    """None when MJX imports, else the reason."""
    try:
        from mujoco import mjx  # noqa: F401, PLC0415
    except Exception as exc:  # noqa: BLE001
        return f"{type(exc).__name__}: {exc}"
    return None


class MjxPeer:
    """jit(vmap(kinematics + com_pos + tendon)) of MJX on (N, 4) quaternions."""

    def __init__(self, model: mujoco.MjModel):
        import warnings  # noqa: PLC0415

        import jax  # noqa: PLC0415
        from mujoco import mjx  # noqa: PLC0415

        mx = mjx.put_model(model)
        dx = mjx.make_data(mx)

        def one(q):
            d = dx.replace(qpos=q)
            d = mjx.kinematics(mx, d)
            d = mjx.com_pos(mx, d)
            d = mjx.tendon(mx, d)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                impl = getattr(d, "_impl", d)
                return d.ten_length, impl.ten_J

        self.fn = jax.jit(jax.vmap(one))
