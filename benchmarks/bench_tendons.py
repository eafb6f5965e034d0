"""Tendon lengths plus moment arms of myo-sim models over random poses (issue 9, item 6).

    python benchmarks/bench_tendons.py [--smoke] [--poses N] [--rounds R] [--models elbow,finger]
                                       [--cases wrapjax_f64,...] [--mjx-python PYTHON] [--out DIR]

Every case computes, at each of N random poses (1-dof joints uniform in their ranges), every
tendon's length and its Jacobian dL/dqvel (the moment arms are its negative), on MuJoCo's
memoryless path (independent poses: no history):

* wrapjax_f32 / wrapjax_f64: jit(`tendon_kinematics_batch`: the memoryless state, the lengths
  and the closed-form Jacobian in one pass, evaluated chunk by chunk with the batch axis last)
  over the N poses, the model's arrays in float32 / float64;
* wrapjax_f32_sparse / wrapjax_f64_sparse: the same with `sparse_jacobian=True`: ten_J as its
  entries that can be nonzero, (N, nnz) (`tendon_jacobian_entries`), as MuJoCo's own sparse
  ten_J;
* wrapjax_f32_sparse_reused: the same, each call writing into the previous call's outputs
  (`out=`, donated: no fresh memory, as a loop over batches would run);
* wrapjax_f32_vmap: jit(vmap(`tendon_kinematics`)), the single-configuration function vmapped
  (what a user writes without the batch function), float32;
* mujoco_batch_1t / mujoco_batch_2t: MuJoCo's C engine, `mujoco.batch.Batch(model, nsim=N,
  nthread=k).forward(stage=mjSTAGE_POS)` (contacts and constraints disabled so
  that the position stage does no collision work), reading ten_length and the sparse ten_J
  (copied out: MjData is overwritten by the next call); mujoco_batch_2t_into: the same, copied
  into arrays allocated once (the counterpart of wrapjax_f32_sparse_reused);
* mujoco_loop_1t / mujoco_loop_2t: `mj_kinematics + mj_comPos + mj_tendon` per pose from Python
  in a pool of k threads (one MjData each), the least work MuJoCo needs for these outputs;
* mjx: jit(vmap(mjx kinematics + com_pos + tendon)) (float32, MJX's default), in a worker
  process of `--mjx-python` (an interpreter with `mujoco-mjx` installed; default: this one if
  `from mujoco import mjx` works), driven round by round over a pipe.

Models: elbow, finger (myo-sim legacy files), legs (myolegs, 80 tendons, nv = 28, assembled
from myo-sim's fragments), arm (myosuite's myoarm.xml, 67 tendons, nv = 38, its asset paths
resolved as myosuite does: tests/corpus_models.py). `--cases` keeps only the named cases
(comma list of the case names above; the ratios need their cases: `wrapjax_f64_sparse,
wrapjax_f64,wrapjax_f32,mujoco_batch_2t` gives the float64 ratios and the float32 check; the
MuJoCo loop with one thread is always run, as the reference of the agreement). The per-entry
ratio `wrapjax_f64_dense_vs_sparse_per_entry` is the dense case's time per entry written
(N * ntendon * nv) over the sparse case's (N * nnz): at most 1 when the dense layout is no
slower per entry.

Rounds are interleaved (wrapjax_f32, MuJoCo, wrapjax_f64, MJX, wrapjax_f32, ...) and each
case's best round is reported; compile time (lower + compile) apart. Peak memory is the peak
resident set during a case's runs above the resident set before them. The CPU model, the load
average and the agreement of each case with MuJoCo are recorded. Writes
benchmarks/results/tendons.json and tendons.md (with --smoke: a new temporary folder).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
MODELS = {
    "elbow": ("legacy", "elbow", "myoelbow_2dof6muscles.xml"),
    "finger": ("legacy", "finger", "myofinger_v0.xml"),
}
TARGETS = {"vs_mujoco_2t": 3.0, "vs_mjx": 10.0}
# myolegs (80 tendons, 28 dofs) is assembled from myo-sim's include fragments (no stand-alone
# file).
ASSEMBLED = {"legs": ("myolegs_assets.xml", "myolegs_chain.xml", "myolegs_tendon.xml")}
# myoarm (67 tendons, 38 dofs): myosuite's file, whose `../myo_sim/...` includes myosuite
# rewrites at run time (its resolver, applied as tests/corpus_models.py does).
MYOSUITE = {"arm": ("envs", "myo", "assets", "arm", "myoarm.xml")}


def myo_path(name: str, tmp: Path | None = None) -> Path:
    import myo_sim

    root = Path(myo_sim.__file__).resolve().parent / "models"
    if name in MYOSUITE:
        sys.path.insert(0, str(HERE.parent / "tests"))
        from corpus_models import _myosuite_resolver, package_dir

        return Path(_myosuite_resolver()(package_dir("myosuite") / Path(*MYOSUITE[name])))
    if name not in ASSEMBLED:
        return root / Path(*MODELS[name])
    assets, chain, tendon = (root / "leg" / "assets" / f for f in ASSEMBLED[name])
    out = Path(tmp or tempfile.mkdtemp(prefix="wrapjax_bench_")) / f"myo{name}.xml"
    out.write_text(
        f'<mujoco model="myo{name}"><include file="{assets}"/>'
        f'<compiler meshdir="{root}" texturedir="{root}"/><worldbody><include file="{chain}"/>'
        f'</worldbody><include file="{tendon}"/></mujoco>'
    )
    return out


def random_poses(m, n: int, seed: int = 0) -> np.ndarray:
    """(n, nq) qpos: 1-dof joints uniform in their range (qpos0 +- pi when unlimited), ball
    and free joints random unit quaternions (free positions at qpos0)."""
    rng = np.random.default_rng(seed)
    Q = np.tile(np.asarray(m.qpos0, dtype=np.float64), (n, 1))
    for j in range(m.njnt):
        a, t = m.jnt_qposadr[j], m.jnt_type[j]
        if t in (2, 3):  # slide, hinge
            lo, hi = m.jnt_range[j] if m.jnt_limited[j] else (Q[0, a] - np.pi, Q[0, a] + np.pi)
            Q[:, a] = rng.uniform(lo, hi, n)
        else:
            k = a + (3 if t == 0 else 0)
            q = rng.normal(size=(n, 4))
            Q[:, k : k + 4] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return Q


def _dense_ten_J(m, ten_J: np.ndarray) -> np.ndarray:
    """(N, ntendon, nv) from MuJoCo's sparse (N, nnz) ten_J rows (CSR structure in the model)."""
    rows = np.repeat(np.arange(m.ntendon), m.ten_J_rownnz)
    cols = np.concatenate(
        [m.ten_J_colind[m.ten_J_rowadr[t] : m.ten_J_rowadr[t] + m.ten_J_rownnz[t]]
         for t in range(m.ntendon)]
    )  # fmt: skip
    out = np.zeros((ten_J.shape[0], m.ntendon, m.nv))
    out[:, rows, cols] = ten_J[:, : len(rows)]
    return out


# --------------------------------------------------------------------------- MJX worker


def mjx_worker(model_path: str, q_path: str, out_path: str) -> None:
    """Runs in the `--mjx-python` interpreter: compiles, then one run per 'run' line on stdin
    (answering the wall time), 'done' saves the outputs and the peak memory."""
    import resource
    import warnings

    import jax
    import mujoco
    from mujoco import mjx

    m = mujoco.MjModel.from_xml_path(model_path)
    Q = np.load(q_path).astype(np.float32)
    mx = mjx.put_model(m)
    dx = mjx.make_data(mx)

    def one(q):
        d = dx.replace(qpos=q)
        d = mjx.kinematics(mx, d)
        d = mjx.com_pos(mx, d)
        d = mjx.tendon(mx, d)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            return d.ten_length, getattr(d, "_impl", d).ten_J

    q = jax.numpy.asarray(Q)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    fn = jax.jit(jax.vmap(one)).lower(q).compile()
    compile_s = time.perf_counter() - t0
    print(json.dumps({"compile_s": compile_s, "mujoco": mujoco.__version__}), flush=True)
    out = None
    for line in sys.stdin:
        if line.strip() == "run":
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(q))
            print(json.dumps({"wall_s": time.perf_counter() - t0}), flush=True)
        else:
            break
    if out is None:
        out = fn(q)
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    np.savez(out_path, length=np.asarray(out[0]), jac=np.asarray(out[1]))
    print(json.dumps({"peak_rss_mb": peak_kb / 1024, "rss_before_compile_mb": rss0 / 1024}))


class MjxClient:
    """The MJX worker process: `__call__` runs one round and returns its wall time."""

    def __init__(self, python: str, model_path: Path, Q: np.ndarray, tmp: Path):
        self.q_path, self.out_path = tmp / "mjx_q.npy", tmp / "mjx_out.npz"
        np.save(self.q_path, Q)
        self.proc = subprocess.Popen(
            [python, str(Path(__file__).resolve()), "--mjx-worker", str(model_path),
             str(self.q_path), str(self.out_path)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        self.info = self._read()

    def _read(self) -> dict:
        while True:  # skips the lines that MJX's imports print ("Failed to import warp")
            line = self.proc.stdout.readline()
            if not line:
                err = self.proc.stderr.read()
                raise RuntimeError("MJX worker failed: " + " ".join(err.strip().splitlines()[-3:]))
            if line.startswith("{"):
                return json.loads(line)

    def __call__(self) -> float:
        self.proc.stdin.write("run\n")
        self.proc.stdin.flush()
        return self._read()["wall_s"]

    def finish(self) -> tuple[dict, np.ndarray, np.ndarray]:
        self.proc.stdin.write("done\n")
        self.proc.stdin.flush()
        mem = self._read()
        self.proc.wait(timeout=120)
        z = np.load(self.out_path)
        return mem, z["length"], z["jac"]


def mjx_python(arg: str | None) -> tuple[str | None, str | None]:
    """(interpreter, None) for the MJX worker, or (None, why not)."""
    if arg:
        return arg, None
    try:
        from mujoco import mjx  # noqa: F401
    except Exception as exc:  # noqa: BLE001
        return None, (
            f"MJX not importable here ({type(exc).__name__}: {exc}): install mujoco-mjx "
            f"of this mujoco's version here, or give --mjx-python with an interpreter where "
            f"`from mujoco import mjx` works (a venv with `pip install mujoco-mjx`: 4.2.0 "
            f"with mujoco 4.2.0; 3.17.0 with mujoco 4.0.1)"
        )
    return sys.executable, None


# --------------------------------------------------------------------------- cases


def wrapjax_case(
    model_path: Path, Q: np.ndarray, dtype, vmap: bool = False, sparse=False, reuse=False
):
    """(compiled fn, args, compile_s): lengths and dL/dqvel at every pose, memoryless state
    (`tendon_kinematics_batch`, or with `vmap` jit(vmap(`tendon_kinematics`))). With `reuse`,
    fn() writes each call's outputs into the previous call's (donated `out=`: no fresh
    memory), args ()."""
    import jax
    import jax.numpy as jnp

    import wrapjax as wj
    from wrapjax._src.tendon.paths import tendon_kinematics
    from wrapjax.cli.tendons import load_model

    model = load_model(model_path, float32=dtype == jnp.float32)

    def batch(model, Q):
        # MuJoCo's memoryless state, the lengths and the closed-form ten_J in one pass.
        k = wj.tendon_kinematics_batch(model, Q, sparse_jacobian=sparse)
        return k.lengths.length, k.jacobian

    def one(model, q):
        k = tendon_kinematics(model, q)
        return k.lengths.length, k.jacobian

    q = jnp.asarray(Q, dtype)
    if reuse:

        def into(model, Q, out):
            return wj.tendon_kinematics_batch(model, Q, sparse_jacobian=sparse, out=out)

        fresh = jax.jit(lambda model, Q: into(model, Q, None))(model, q)
        t0 = time.perf_counter()
        compiled = jax.jit(into, donate_argnames="out").lower(model, q, fresh).compile()
        tc = time.perf_counter() - t0
        held = {"out": fresh}

        def fn():
            held["out"] = k = compiled(model, q, held["out"])
            return k.lengths.length, k.jacobian

        return fn, (), tc
    f = jax.jit(jax.vmap(one, in_axes=(None, 0)) if vmap else batch)
    t0 = time.perf_counter()
    compiled = f.lower(model, q).compile()
    return compiled, (model, q), time.perf_counter() - t0


def state_compile_s(model_path: Path) -> float:
    """Seconds to lower and compile jit(tendon_state)(model, q) (float64, one configuration)."""
    import jax

    import wrapjax as wj
    from wrapjax.cli.tendons import load_model

    model = load_model(model_path, float32=False)
    t0 = time.perf_counter()
    jax.jit(wj.tendon_state).lower(model, model.qpos0).compile()
    return time.perf_counter() - t0


class LoopPeer:
    """mj_kinematics + mj_comPos + mj_tendon per pose, in `nthread` Python threads."""

    def __init__(self, m, Q: np.ndarray, nthread: int):
        import mujoco

        self.m, self.Q, self.k = m, Q, nthread
        self.datas = [mujoco.MjData(m) for _ in range(nthread)]
        self.L = np.zeros((len(Q), m.ntendon))
        nnz = int(m.ten_J_rownnz.sum())
        self.J = np.zeros((len(Q), nnz))
        self.chunks = np.array_split(np.arange(len(Q)), nthread)
        from concurrent.futures import ThreadPoolExecutor

        self.pool = ThreadPoolExecutor(nthread) if nthread > 1 else None

    def _work(self, i):
        import mujoco

        m, d, Q, L, J = self.m, self.datas[i], self.Q, self.L, self.J
        nnz = J.shape[1]
        for k in self.chunks[i]:
            d.qpos[:] = Q[k]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_tendon(m, d)
            L[k] = d.ten_length
            J[k] = d.ten_J[:nnz]

    def __call__(self):
        if self.pool is None:
            self._work(0)
        else:
            list(self.pool.map(self._work, range(self.k)))
        return self.L, self.J


class BatchPeer:
    """mujoco.batch.Batch(...).forward(mjSTAGE_POS), contacts and constraints disabled."""

    def __init__(self, path: Path, Q: np.ndarray, nthread: int, into: bool = False):
        import mujoco
        import mujoco.batch

        mm = mujoco.MjModel.from_xml_path(str(path))
        D = mujoco.mjtDisableBit
        mm.opt.disableflags |= int(D.mjDSBL_CONTACT) | int(D.mjDSBL_CONSTRAINT)
        # Not persistent: one MjData per thread (10^5 persistent MjData of a myo model do not fit).
        self.batch = mujoco.batch.Batch(mm, nsim=len(Q), nthread=nthread)
        self.qpos = self.batch.bind("qpos")
        self.ten_length = self.batch.bind("ten_length")
        self.ten_J = self.batch.bind("ten_J")
        self.Q = Q
        # `into`: the outputs copied into arrays allocated once, else into fresh ones.
        self.out = (np.empty_like(self.ten_length), np.empty_like(self.ten_J)) if into else None

    def __call__(self):
        import mujoco

        self.qpos[:] = self.Q
        self.batch.forward(stage=mujoco.mjtStage.mjSTAGE_POS)
        if self.out is None:
            return self.ten_length.copy(), self.ten_J.copy()
        np.copyto(self.out[0], self.ten_length)
        np.copyto(self.out[1], self.ten_J)
        return self.out


def bench_model(name: str, n: int, rounds: int, mjx_py, mjx_why, rss, tmp: Path, only=None) -> dict:
    import jax
    import jax.numpy as jnp
    import mujoco

    path = myo_path(name, tmp)
    m = mujoco.MjModel.from_xml_path(str(path))
    Q = random_poses(m, n)
    cases: dict[str, object] = {}
    compile_s: dict[str, float] = {}
    state_s = state_compile_s(path)

    def wanted(k):
        return only is None or k in only or k == "mujoco_loop_1t"

    for dt, key, vmap, sparse, reuse in (
            (jnp.float32, "wrapjax_f32", False, False, False),
            (jnp.float64, "wrapjax_f64", False, False, False),
            (jnp.float32, "wrapjax_f32_sparse", False, True, False),
            (jnp.float64, "wrapjax_f64_sparse", False, True, False),
            (jnp.float32, "wrapjax_f32_sparse_reused", False, True, True),
            (jnp.float32, "wrapjax_f32_vmap", True, False, False)):  # fmt: skip
        if not wanted(key):
            continue
        fn, args, tc = wrapjax_case(path, Q, dt, vmap, sparse, reuse)
        cases[key] = lambda fn=fn, args=args: jax.block_until_ready(fn(*args))
        compile_s[key] = tc
    peers = {
        "mujoco_batch_1t": BatchPeer(path, Q, 1),
        "mujoco_batch_2t": BatchPeer(path, Q, 2),
        "mujoco_batch_2t_into": BatchPeer(path, Q, 2, into=True),
        "mujoco_loop_1t": LoopPeer(m, Q, 1),
        "mujoco_loop_2t": LoopPeer(m, Q, 2),
    }
    peers = {k: v for k, v in peers.items() if wanted(k)}
    mjx_client, skipped = None, {}
    if not wanted("mjx"):
        skipped["mjx"] = "not in --cases"
    elif mjx_py is not None:
        try:
            mjx_client = MjxClient(mjx_py, path, Q, tmp)
            compile_s["mjx"] = mjx_client.info["compile_s"]
        except Exception as exc:  # noqa: BLE001
            skipped["mjx"] = f"{type(exc).__name__}: {exc}"
    else:
        skipped["mjx"] = mjx_why
    order = ["wrapjax_f32", "mujoco_batch_2t", "wrapjax_f64_sparse", "wrapjax_f64", "mjx",
             "wrapjax_f32_sparse",
             "wrapjax_f32_sparse_reused", "mujoco_batch_2t_into", "wrapjax_f32_vmap",
             "mujoco_loop_2t", "mujoco_batch_1t", "mujoco_loop_1t"]  # fmt: skip
    order = list(
        dict.fromkeys(k for k in order if k in cases or k in peers or mjx_client and k == "mjx")
    )
    times: dict[str, list[float]] = {k: [] for k in order}
    peak: dict[str, int] = {k: 0 for k in order}
    outs = {}
    for _ in range(rounds):
        for k in order:
            if k == "mjx":
                if mjx_client is not None:
                    times[k].append(mjx_client())
                continue
            fn = cases.get(k) or peers[k]
            base = rss.reset()
            t0 = time.perf_counter()
            outs[k] = fn()
            times[k].append(time.perf_counter() - t0)
            peak[k] = max(peak[k], rss.peak() - base)
    if mjx_client is not None:
        mem, L_mjx, J_mjx = mjx_client.finish()
    # Agreement with MuJoCo (the loop peer's outputs, made dense).
    L_mj, J_mj = outs["mujoco_loop_1t"]
    J_mj = _dense_ten_J(m, J_mj)
    agree = {}
    import wrapjax as wj
    from wrapjax.cli.tendons import load_model

    entries = wj.tendon_jacobian_entries(load_model(path))
    for k in cases:
        L, J = (np.asarray(v, np.float64) for v in outs[k])
        if "_sparse" in k:
            J = np.asarray(entries.dense(J))
        agree[k] = {"max_abs_length": float(np.abs(L - L_mj).max()),
                    "max_abs_jacobian": float(np.abs(J - J_mj).max())}  # fmt: skip
    if "mujoco_batch_2t" in outs:
        Lb, Jb = outs["mujoco_batch_2t"]
        Jb = _dense_ten_J(m, Jb)
        agree["mujoco_batch_2t"] = {"max_abs_length": float(np.abs(Lb - L_mj).max()),
                                    "max_abs_jacobian": float(np.abs(Jb - J_mj).max())}  # fmt: skip
    if mjx_client is not None:
        agree["mjx"] = {"max_abs_length": float(np.abs(L_mjx - L_mj).max()),
                        "max_abs_jacobian": float(np.abs(J_mjx - J_mj).max())}  # fmt: skip
    rows = []
    for k in order:
        if not times[k]:
            continue
        best = min(times[k])
        mem_mb = (
            peak[k] / 2**20 if k != "mjx" else mem["peak_rss_mb"] - mem["rss_before_compile_mb"]
        )
        rows.append({"name": k, "best_s": best, "median_s": float(np.median(times[k])),
                     "rounds_s": times[k], "poses_per_s": n / best,
                     "tendon_poses_per_s": n * m.ntendon / best,
                     "compile_s": compile_s.get(k), "peak_mem_mb": mem_mb})  # fmt: skip
    nnz = int(m.ten_J_rownnz.sum())
    for r in rows:  # ns per ten_J entry written (dense: ntendon * nv a pose, sparse: nnz)
        per = nnz if "_sparse" in r["name"] or r["name"].startswith("mujoco") else m.ntendon * m.nv
        r["ns_per_entry"] = 1e9 * r["best_s"] / (n * max(per, 1))
    by = {r["name"]: r for r in rows}
    ratios = {}

    def ratio(key, a, b):
        bs = [k for k in (b if isinstance(b, tuple) else (b,)) if k in by]
        if a in by and bs:
            ratios[key] = by[a]["poses_per_s"] / max(by[k]["poses_per_s"] for k in bs)

    best2 = ("mujoco_batch_2t", "mujoco_loop_2t")
    ratio("wrapjax_f64_sparse_vs_mujoco_batch_2t", "wrapjax_f64_sparse", "mujoco_batch_2t")
    ratio("wrapjax_f64_vs_mujoco_batch_2t", "wrapjax_f64", "mujoco_batch_2t")
    if "wrapjax_f64" in by and "wrapjax_f64_sparse" in by:
        ratios["wrapjax_f64_dense_vs_sparse_per_entry"] = (
            by["wrapjax_f64"]["ns_per_entry"] / by["wrapjax_f64_sparse"]["ns_per_entry"]
        )
    ratio("wrapjax_f32_vs_mujoco_batch_2t", "wrapjax_f32", "mujoco_batch_2t")
    ratio("wrapjax_f32_vs_mujoco_loop_2t", "wrapjax_f32", "mujoco_loop_2t")
    ratio("wrapjax_f32_vs_best_mujoco_2t", "wrapjax_f32", best2)
    ratio("wrapjax_f64_vs_best_mujoco_2t", "wrapjax_f64", best2)
    ratio("wrapjax_f32_sparse_vs_best_mujoco_2t", "wrapjax_f32_sparse", best2)
    ratio("wrapjax_f32_sparse_reused_vs_mujoco_batch_2t_into", "wrapjax_f32_sparse_reused",
          "mujoco_batch_2t_into")  # fmt: skip
    ratio("wrapjax_f32_vmap_vs_mujoco_batch_2t", "wrapjax_f32_vmap", "mujoco_batch_2t")
    ratio("wrapjax_f32_vs_mjx", "wrapjax_f32", "mjx")
    ratio("wrapjax_f64_vs_mjx", "wrapjax_f64", "mjx")
    ratio("wrapjax_f32_sparse_vs_mjx", "wrapjax_f32_sparse", "mjx")
    return {"model": name, "path": str(path), "poses": n, "ntendon": m.ntendon, "nv": m.nv,
            "nq": m.nq, "nbody": m.nbody, "nnz": nnz, "compile_tendon_state_s": state_s,
            "rows": rows,
            "ratios": ratios, "agreement": agree,
            "skipped": skipped, "mjx_mujoco": (mjx_client.info.get("mujoco")
                                               if mjx_client is not None else None)}  # fmt: skip


def write_markdown(path: Path, doc: dict) -> None:
    mi = doc["machine"]
    lines = [
        "# wrapjax tendon benchmark (lengths + moment arms over random poses)",
        "",
        f"- command: `{doc['command']}`",
        f"- CPU: {mi['cpu']} ({mi['cpu_count']} cores), {mi['platform']}",
        f"- versions: {', '.join(f'{k} {v}' for k, v in mi['versions'].items())}",
        f"- XLA_FLAGS: `{mi.get('xla_flags', '')}` (wrapjax's options included)",
        f"- load average at start / end: {doc['loadavg_start']} / {doc['loadavg_end']}",
        f"- rounds: {doc['rounds']} interleaved, best round reported; compile time apart",
        "",
    ]
    for r in doc["models"]:
        lines += [
            f"## {r['model']} ({r['ntendon']} tendons, nv = {r['nv']}, {r['nbody']} bodies, "
            f"nnz = {r.get('nnz')}), {r['poses']} poses",
            "",
            "| case | best (ms) | median (ms) | poses/s | us/pose | ns/entry | compile (s) "
            "| peak memory (MB) |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        for x in r["rows"]:
            c = "" if x["compile_s"] is None else f"{x['compile_s']:.2f}"
            lines.append(
                f"| {x['name']} | {1e3 * x['best_s']:.1f} | {1e3 * x['median_s']:.1f} | "
                f"{x['poses_per_s']:.3g} | {1e6 / x['poses_per_s']:.2f} | "
                f"{x['ns_per_entry']:.2f} | {c} | {x['peak_mem_mb']:.0f} |"
            )
        lines += ["", f"jit(tendon_state) compile (float64, one configuration): "
                  f"{r['compile_tendon_state_s']:.2f} s"]  # fmt: skip
        lines += ["", "| ratio | value |", "| --- | ---: |"]
        lines += [f"| {k} | {v:.2f} |" for k, v in r["ratios"].items()]
        lines += ["", "Agreement with MuJoCo's mj_tendon (max abs):", ""]
        lines += [f"- {k}: length {v['max_abs_length']:.2e}, ten_J {v['max_abs_jacobian']:.2e}"
                  for k, v in r["agreement"].items()]  # fmt: skip
        if r["skipped"]:
            lines += [""] + [f"- skipped {k}: {v}" for k, v in r["skipped"].items()]
        lines.append("")
    lines.append("Float64 target (issue 25): wrapjax_f64_sparse >= 2x mujoco_batch_2t on legs and "
                 "arm, wrapjax_f64_dense_vs_sparse_per_entry <= 1.")  # fmt: skip
    lines.append(f"Targets: wrapjax f32 >= {TARGETS['vs_mujoco_2t']}x MuJoCo C with 2 threads, "
                 f">= {TARGETS['vs_mjx']}x MJX.")  # fmt: skip
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--smoke", action="store_true", help="1000 poses, 2 rounds, elbow only")
    ap.add_argument("--poses", type=int, default=None, help="random poses (default 100000)")
    ap.add_argument("--rounds", type=int, default=None, help="interleaved rounds (default 7)")
    ap.add_argument(
        "--models",
        default=None,
        help="comma list of elbow, finger, legs, arm (default elbow,finger)",
    )
    ap.add_argument("--cases", default=None, help="comma list of the cases to run (default all)")
    ap.add_argument("--mjx-python", default=None, help="interpreter with mujoco-mjx installed")
    ap.add_argument("--out", default=None, help="output folder (default benchmarks/results)")
    ap.add_argument("--mjx-worker", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.mjx_worker:
        mjx_worker(*args.mjx_worker)
        return 0
    import jax

    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, str(HERE))
    from run import _RssSampler, machine_info

    n = args.poses or (1000 if args.smoke else 100_000)
    rounds = args.rounds or (2 if args.smoke else 7)
    models = (args.models or ("elbow" if args.smoke else "elbow,finger")).split(",")
    if args.out is not None:
        out = Path(args.out)
    elif args.smoke:
        out = Path(tempfile.mkdtemp(prefix="wrapjax_bench_tendons_"))
    else:
        out = HERE / "results"
    out.mkdir(parents=True, exist_ok=True)
    mjx_py, mjx_why = mjx_python(args.mjx_python)
    rss = _RssSampler()
    doc = {
        "machine": machine_info(),
        "command": " ".join(["python", "benchmarks/bench_tendons.py", *(argv or sys.argv[1:])]),
        "smoke": args.smoke,
        "rounds": rounds,
        "loadavg_start": os.getloadavg(),
        "targets": TARGETS,
        "models": [],
    }
    with tempfile.TemporaryDirectory() as tmp:
        for name in models:
            t0 = time.perf_counter()
            only = None if args.cases is None else set(args.cases.split(","))
            r = bench_model(name, n, rounds, mjx_py, mjx_why, rss, Path(tmp), only)
            doc["models"].append(r)
            print(f"[bench_tendons] {name}: {n} poses ({time.perf_counter() - t0:.1f} s), "
                  f"jit(tendon_state) compile {r['compile_tendon_state_s']:.2f} s")  # fmt: skip
            for x in r["rows"]:
                c = x["compile_s"] or 0.0
                print(f"  {x['name']:18s} {1e3 * x['best_s']:9.2f} ms  {x['poses_per_s']:11.4g} "
                      f"poses/s  {1e6 / x['poses_per_s']:7.2f} us/pose  "
                      f"{x['ns_per_entry']:6.2f} ns/entry  compile {c:.2f} s  "
                      f"{x['peak_mem_mb']:.0f} MB")  # fmt: skip
            for k, v in r["ratios"].items():
                print(f"  {k}: {v:.2f}")
            for k, v in r["agreement"].items():
                print(f"  agreement {k}: length {v['max_abs_length']:.2e}, "
                      f"ten_J {v['max_abs_jacobian']:.2e}")  # fmt: skip
    doc["loadavg_end"] = os.getloadavg()
    rss.close()
    (out / "tendons.json").write_text(json.dumps(doc, indent=1, default=str))
    write_markdown(out / "tendons.md", doc)
    print(f"[bench_tendons] wrote {out / 'tendons.json'} and {out / 'tendons.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
