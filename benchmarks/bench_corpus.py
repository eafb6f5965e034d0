"""Every MJCF model with tendons that dm_control, myosuite and myo-sim ship, against MuJoCo
(issue 25).

    python benchmarks/bench_corpus.py [--only NAME] [--poses N] [--timeout S] [--smoke] [--out DIR]

The models: tests/corpus_models.py (`corpus_models()`, myosuite's asset path resolver
included). Per model, in a fresh Python process (cold: nothing compiled or traced before;
one process per model):

* tendons spatial / fixed, wraps by kind (cylinder, sphere, inside: a sidesite inside its
  surface, MuJoCo's inside wrap) from the wrapjax `Model` (from MuJoCo's model where it does
  not load), whether `load_mjcf` loads it (or the first line of its refusal);
* N random poses (`random_qpos`, seed 7, the first the model's qpos0), float64: the worst
  |length| and |ten_J| error of `wrapjax.tendon_kinematics_batch` against MuJoCo's
  mj_kinematics + mj_comPos + mj_tendon (ten_J densified), the fraction of (pose, tendon)
  entries with ``valid`` True, and the fraction of entries with ``valid`` False whose length
  and ten_J row equal MuJoCo's (to 1e-9; should be 0);
* the first direct call `tendon_kinematics_batch(model, Q)` (the module-level jit: trace +
  lower + XLA compile + run), wall time and its split from JAX's monitoring events; then
  `jax.clear_caches()` and the stages API on ``jax.jit(tendon_kinematics_batch)``: trace,
  lower, compile apart; the steady time per call (median of repeated calls).

Writes DIR/corpus.md and DIR/corpus.json (default DIR: benchmarks/results; with --smoke, a few
small models, 2 poses, and a temporary folder unless --out is given).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _cold  # noqa: E402

SMOKE = ("legacy/finger/myofinger_v0.xml", "myoelbow_2dof6muscles.xml", "suite/ball_in_cup.xml")
TOL = 1e-9


def _counts_mujoco(m) -> dict:
    import mujoco

    W = mujoco.mjtWrap
    fixed = int((m.wrap_type[m.tendon_adr] == W.mjWRAP_JOINT).sum()) if m.ntendon else 0
    cyl = sph = 0
    for i in range(m.nwrap):
        if m.wrap_type[i] in (W.mjWRAP_CYLINDER, W.mjWRAP_SPHERE):
            g = int(m.wrap_objid[i])
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
                cyl += 1
            elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
                sph += 1
    return {
        "spatial": int(m.ntendon) - fixed,
        "fixed": fixed,
        "cylinder": cyl,
        "sphere": sph,
        "inside": None,
    }


def _counts_model(model) -> dict:
    kinds = [model.wrap_type[w.surface] for w in model.wrap_segments]
    inside = [bool(x) for x in model.wrap_inside]
    fixed = sum(1 for t in model.tendon_type if str(t) == "fixed")
    return {
        "spatial": model.ntendon - fixed,
        "fixed": fixed,
        "cylinder": sum(k == "cylinder" and not i for k, i in zip(kinds, inside, strict=True)),
        "sphere": sum(k == "sphere" and not i for k, i in zip(kinds, inside, strict=True)),
        "inside": sum(inside),
    }


def child(path: str, poses: int, repeats: int) -> dict:
    """One model, in this (fresh) process."""
    import jax

    jax.config.update("jax_enable_x64", True)
    events = _cold.CompileEvents()
    import mujoco
    import numpy as np

    import wrapjax as wj

    cm = _cold.corpus()
    m = mujoco.MjModel.from_xml_path(path)
    row = {"nq": int(m.nq), "nv": int(m.nv), "ntendon": int(m.ntendon), "poses": poses}
    t0 = time.perf_counter()
    try:
        model = wj.load_mjcf(m)
    except ValueError as e:
        row.update(loads=False, refusal=str(e).strip().splitlines()[0], **_counts_mujoco(m))
        return row
    row.update(loads=True, load_s=time.perf_counter() - t0, **_counts_model(model))
    Q = cm.random_qpos(m, poses, np.random.default_rng(7))
    Q[0] = m.qpos0
    Qj = jax.numpy.asarray(Q)

    # The first direct call (what a user sees): its split from the monitoring events.
    events.reset()
    t0 = time.perf_counter()
    k = jax.block_until_ready(wj.tendon_kinematics_batch(model, Qj))
    row["first_call"] = events.split(time.perf_counter() - t0)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(wj.tendon_kinematics_batch(model, Qj))
        times.append(time.perf_counter() - t0)
    row["steady_s"] = float(np.median(times))

    # Accuracy against MuJoCo.
    L, J = cm.mujoco_tendons(m, Q)
    length, jac = np.asarray(k.lengths.length), np.asarray(k.jacobian)
    valid = np.asarray(k.lengths.valid)
    dl = np.abs(length - L)
    dj = np.abs(jac - J).max(axis=2) if m.nv else np.zeros_like(dl)
    same = (dl <= TOL) & (dj <= TOL)
    row.update(
        err_length=float(dl.max()),
        err_jacobian=float(dj.max()),
        valid_frac=float(valid.mean()),
        invalid_but_equal_frac=float((~valid & same).mean()),
        entries=int(valid.size),
    )

    # Stages apart, from cold again (clear_caches: the traces and executables are dropped).
    jax.clear_caches()
    f = jax.jit(wj.tendon_kinematics_batch)
    t0 = time.perf_counter()
    traced = f.trace(model, Qj)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    jax.block_until_ready(compiled(model, Qj))
    t4 = time.perf_counter()
    row["stages"] = {"trace_s": t1 - t0, "lower_s": t2 - t1, "compile_s": t3 - t2}
    row["stages"]["run_s"] = t4 - t3
    return row


def _fmt(x, spec=".2f"):
    return "-" if x is None else format(x, spec)


def _table(rows: list[dict]) -> str:
    head = (
        "| model | source | tendons sp / fx | wraps cyl / sph / inside | loads | max abs err "
        "length | max abs err ten_J | valid | invalid but = MuJoCo | first call s (trace / "
        "lower / compile) | stages s: trace / lower / compile | steady ms/call |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    out = []
    for r in rows:
        name = r["id"].split("/", 1)[1]
        if "error" in r and "loads" not in r:
            out.append(f"| {name} | {r['source']} | | | {r['error']} | | | | | | | |")
            continue
        wraps = f"{r['cylinder']} / {r['sphere']} / {_fmt(r['inside'], 'd')}"
        tendons = f"{r['spatial']} / {r['fixed']}"
        if not r["loads"]:
            out.append(
                f"| {name} | {r['source']} | {tendons} | {wraps} | no: {r['refusal']} "
                "| | | | | | | |"
            )
            continue
        fc, st = r["first_call"], r.get("stages")
        first = (
            f"{fc['wall_s']:.2f} ({fc['trace_s']:.2f} / {fc['lower_s']:.2f} / "
            f"{fc['compile_s']:.2f})"
        )
        stages = (
            "-"
            if st is None
            else f"{st['trace_s']:.2f} / {st['lower_s']:.2f} / {st['compile_s']:.2f}"
        )
        out.append(
            f"| {name} | {r['source']} | {tendons} | {wraps} | yes | {r['err_length']:.1e} | "
            f"{r['err_jacobian']:.1e} | {r['valid_frac']:.3f} | "
            f"{r['invalid_but_equal_frac']:.3f} | {first} | {stages} | "
            f"{1e3 * r['steady_s']:.2f} |"
        )
    return head + "\n".join(out) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", action="append", help="models whose id contains NAME (repeatable)")
    p.add_argument("--poses", type=int, default=None, help="random poses per model (default 8)")
    p.add_argument("--repeats", type=int, default=5, help="steady calls timed (median)")
    p.add_argument("--timeout", type=float, default=300, help="per-model timeout, s")
    p.add_argument("--smoke", action="store_true", help="3 small models, 2 poses, temp folder")
    p.add_argument("--out", default=None, help="output folder")
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    poses = a.poses or (2 if a.smoke else 8)
    if a.child:
        print(json.dumps(child(a.child, poses, a.repeats)))
        return 0

    info = _cold.machine()
    models = _cold.corpus().corpus_models()
    only = a.only or (list(SMOKE) if a.smoke else None)
    if only:
        models = [c for c in models if any(s in c.id for s in only)]
    out = Path(a.out) if a.out else (Path(tempfile.mkdtemp()) if a.smoke else _cold.RESULTS)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for c in models:
        argv_c = [__file__, "--child", str(c.path), "--poses", str(poses)]
        r = _cold.run_child([*argv_c, "--repeats", str(a.repeats)], a.timeout)
        r.update(id=c.id, source=c.id.split("/", 1)[0])
        rows.append(r)
        print(_table([r]).splitlines()[-1], flush=True)
    info["loadavg_end"] = _cold.loadavg()
    notes = [
        f"{poses} random poses per model (seed 7, the first the qpos0), float64; steady time: "
        f"median of {a.repeats} calls; per-model timeout {a.timeout:g} s",
        "cold: one fresh Python process per model (the compile times include nothing cached). "
        "first call: `tendon_kinematics_batch(model, Q)` directly, its split from JAX's "
        "monitoring events (trace = jaxpr tracing, lower = jaxpr -> MLIR, compile = XLA); "
        "stages: after `jax.clear_caches()`, `jax.jit(tendon_kinematics_batch).trace / .lower "
        "/ .compile` timed apart",
        f"errors: max over poses and tendons of |length - MuJoCo's| and of |ten_J - MuJoCo's| "
        f"(mj_kinematics + mj_comPos + mj_tendon, mujoco 4's sparse ten_J densified); valid: "
        f"fraction of (pose, tendon) entries with valid True; invalid but = MuJoCo: fraction "
        f"of entries with valid False whose length and ten_J row equal MuJoCo's to {TOL:g}",
        "wraps: wrap segments by kernel (inside: a sidesite inside its surface, MuJoCo's "
        "inside wrap; '-' where the model does not load: counts from MuJoCo's model)",
    ]
    md = _cold.header("wrapjax on the MJCF corpus (issue 25)", info, notes) + "\n" + _table(rows)
    (out / "corpus.md").write_text(md)
    (out / "corpus.json").write_text(json.dumps({"machine": info, "models": rows}, indent=1))
    print(f"wrote {out / 'corpus.md'} and corpus.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
