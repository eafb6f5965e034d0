"""The MJCF corpus: every model with tendons that dm_control, myosuite and myo_sim ship.

`corpus_models()` walks the three installed packages (found without importing them: myosuite
needs gymnasium and more, installed here with --no-deps) for MJCF files whose root is
``<mujoco>`` (not include fragments), compiles each with MuJoCo and keeps those with tendons.
myosuite's model files include ``../myo_sim/...`` and other sim-asset packages by paths that
myosuite rewrites at run time (myosuite/utils/asset_path_resolver.py, stdlib only): its
resolver is loaded from its file and applied, as myosuite does, so that they compile (it writes
the patched copies next to the originals, or into a temporary folder). Files MuJoCo cannot
compile (a missing mesh, a test asset that is broken on purpose) are listed by
`corpus_models(failures=True)`. Shared by tests/test_corpus.py and benchmark scripts.

It also holds the MuJoCo side of the comparisons (`random_qpos`, `mujoco_tendons`, used by many
tests as well): numpy and mujoco only, no pytest, no wrapjax, so that benchmarks/ imports it
(with tests/ on sys.path) without importing a test module.
"""

from __future__ import annotations

import functools
import importlib.util
import re
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

PACKAGES = ("dm_control", "myosuite", "myo_sim")


def package_dir(name: str) -> Path | None:
    """The installed package's folder (None if it is not installed), without importing it."""
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0])


def missing_packages() -> list[str]:
    return [p for p in PACKAGES if package_dir(p) is None]


@functools.cache
def _myosuite_resolver():
    path = package_dir("myosuite") / "utils" / "asset_path_resolver.py"
    spec = importlib.util.spec_from_file_location("_myosuite_asset_path_resolver", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.resolve_model_xml_path


@dataclass(frozen=True)
class CorpusModel:
    """One model of the corpus.

    Attributes:
        id: "package/path/in/package.xml".
        source: the shipped file.
        path: the file MuJoCo compiles (myosuite's: the resolver's rewritten copy).
        ntendon: its number of tendons.
        fixed: it has fixed tendons (besides or instead of spatial ones).
        nmocap: its number of mocap bodies.
    """

    id: str
    source: Path
    path: Path
    ntendon: int
    fixed: bool
    nmocap: int

    def compile(self):
        return mujoco.MjModel.from_xml_path(str(self.path))


_ROOT = re.compile(rb"<(mujoco(?:include)?)[\s>/]")


def _is_model_file(f: Path) -> bool:
    """A file whose first ``<mujoco...`` tag is ``<mujoco>`` (a model, not a fragment)."""
    m = _ROOT.search(f.read_bytes()[:20000])
    return m is not None and m.group(1) == b"mujoco"


@functools.cache
def _walk() -> tuple[tuple[CorpusModel, ...], tuple[tuple[str, str], ...]]:
    models, failures = [], []
    for pkg in PACKAGES:
        root = package_dir(pkg)
        if root is None:
            continue
        for f in sorted(root.rglob("*.xml")):
            if f.name.startswith(".") or not _is_model_file(f):
                continue
            mid = f"{pkg}/{f.relative_to(root).as_posix()}"
            path = Path(_myosuite_resolver()(f)) if pkg == "myosuite" else f
            try:
                m = mujoco.MjModel.from_xml_path(str(path))
            except ValueError as e:
                failures.append((mid, " ".join(str(e).split())))
                continue
            if m.ntendon == 0:
                continue
            fixed = bool((m.wrap_type[m.tendon_adr] == mujoco.mjtWrap.mjWRAP_JOINT).any())
            models.append(CorpusModel(mid, f, path, int(m.ntendon), fixed, int(m.nmocap)))
    return tuple(models), tuple(failures)


def corpus_models(failures: bool = False):
    """The corpus' models with tendons (`CorpusModel`s, by package, then path); with
    `failures`, also the (id, MuJoCo's message) of the model files MuJoCo cannot compile."""
    models, failed = _walk()
    return (models, failed) if failures else models


def random_qpos(m: mujoco.MjModel, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, nq) random configurations: limited 1-dof joints inside their range, others in
    [-pi, pi] (hinge) or [-0.5, 0.5] (slide), uniform unit quaternions, free positions in a box."""
    Q = np.zeros((n, m.nq))
    for j in range(m.njnt):
        a, t = m.jnt_qposadr[j], int(m.jnt_type[j])
        if t in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            if m.jnt_limited[j]:
                lo, hi = m.jnt_range[j]
            elif t == int(mujoco.mjtJoint.mjJNT_HINGE):
                lo, hi = -np.pi, np.pi
            else:
                lo, hi = -0.5, 0.5
            Q[:, a] = rng.uniform(lo, hi, n)
        else:
            if t == int(mujoco.mjtJoint.mjJNT_FREE):
                Q[:, a : a + 3] = rng.uniform(-1, 1, (n, 3))
                a += 3
            quat = rng.normal(size=(n, 4))
            Q[:, a : a + 4] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    return Q


def mujoco_tendons(m: mujoco.MjModel, Q: np.ndarray):
    """MuJoCo's ten_length (T, ntendon) and dense ten_J (T, ntendon, nv) at each qpos
    (mj_kinematics + mj_comPos + mj_tendon; mujoco 4's sparse ten_J densified)."""
    d = mujoco.MjData(m)
    L = np.zeros((len(Q), m.ntendon))
    J = np.zeros((len(Q), m.ntendon, m.nv))
    for k, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        L[k] = d.ten_length
        for t in range(m.ntendon):  # ten_J is sparse (CSR, structure in mjModel) in mujoco 4
            adr, nnz = m.ten_J_rowadr[t], m.ten_J_rownnz[t]
            J[k, t, m.ten_J_colind[adr : adr + nnz]] = d.ten_J[adr : adr + nnz]
    return L, J
