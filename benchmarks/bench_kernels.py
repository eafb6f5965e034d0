"""Micro-benchmark of the wrap kernels alone (issue 9): cylinder and sphere, float32 / float64.

    python benchmarks/bench_kernels.py [--poses N] [--rounds R] [--baseline REV] [--smoke]
                                       [--out DIR]

Each case is what the tendon evaluation runs per wrap group and pose: MuJoCo's memoryless state
then the path for it (`path(p0, p1, r, memoryless_state(p0, p1, r[, sidesite]))`), outputs the
length, both tangent points, the angle, `valid` and the state, as jit(vmap(...)) over N poses
of a group of g wrap segments (per pose (g, 3) points, as the tendon evaluation's vmap over
poses sees them; XLA then runs (N, g) arrays): the myo-sim finger's groups
(5 spheres without sidesite, 3 cylinders with, 3 without). The points are random in the
surface's local frame at 1.05 to 4 radii from the centre (axis), heights in [-2, 2] r, so
that about half the segments wrap; a sidesite is a random direction at 1.5 r.

With ``--baseline REV`` the kernels of git revision REV (cylinder.py and sphere.py as
committed there, with this tree's surface.py and numerics.py) run as a second case, the two
interleaved round by round (baseline, current, baseline, ...); each case's best round is
reported (us per kernel call per pose = best wall / (N g); also the process CPU time, less
sensitive to a loaded machine), compile time apart, with the number of XLA fusions (elementwise
loops) in the compiled module and the load average at start and end. Writes
kernels.json and kernels.md to --out (default benchmarks/results; --smoke: a temporary folder).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
GROUPS = (("sphere", False, 5), ("cylinder", True, 3), ("cylinder", False, 3))


def load_baseline(rev: str) -> dict:
    """{'cylinder': module, 'sphere': module}: the kernels as committed at git revision `rev`."""
    mods = {}
    for name in ("cylinder", "sphere"):
        src = subprocess.run(
            ["git", "show", f"{rev}:wrapjax/_src/kernels/{name}.py"],
            cwd=ROOT,
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        modname = f"_baseline_{name}"
        src = src.replace("wrapjax._src.kernels.cylinder", "_baseline_cylinder")
        mod = types.ModuleType(modname)
        mod.__file__ = f"<{rev}:{name}.py>"
        sys.modules[modname] = mod
        exec(compile(src, mod.__file__, "exec"), mod.__dict__)  # noqa: S102
        mods[name] = mod
    return mods


def current_kernels() -> dict:
    from wrapjax._src.kernels import cylinder, sphere

    return {"cylinder": cylinder, "sphere": sphere}


def inputs(kind: str, has_side: bool, n: int, g: int, dtype, seed: int = 0):
    """(p0, p1, r, sidesite or None) of shape (n, g, 3), (n, g, 3), (n, g), (n, g, 3)."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.5, 2.0, (1, g)) * np.ones((n, 1))

    def point():
        d = rng.normal(size=(n, g, 3))
        if kind == "cylinder":
            d[..., 2] = 0.0
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        p = d * (r * rng.uniform(1.05, 4.0, (n, g)))[..., None]
        if kind == "cylinder":
            p[..., 2] = r * rng.uniform(-2.0, 2.0, (n, g))
        return p

    p0, p1 = point(), point()
    side = None
    if has_side:
        d = rng.normal(size=(n, g, 3))
        side = d / np.linalg.norm(d, axis=-1, keepdims=True) * (1.5 * r)[..., None]
    cast = lambda a: None if a is None else np.asarray(a, dtype)  # noqa: E731
    return cast(p0), cast(p1), cast(r), cast(side)


def make_case(mod, has_side: bool, args):
    """(compiled fn, device args, compile_s, fusions)."""
    import jax

    def f(p0, p1, r, side=None):
        st = mod.memoryless_state(p0, p1, r, side)
        wp = mod.path(p0, p1, r, st)
        return wp.length, wp.tangent0, wp.tangent1, wp.angle, wp.valid, st.side, st.angle

    dev = [jax.device_put(a) for a in args if a is not None]
    t0 = time.perf_counter()
    comp = jax.jit(jax.vmap(f)).lower(*dev).compile()
    compile_s = time.perf_counter() - t0
    hlo = comp.as_text()
    fusions = len(re.findall(r"^\s*(?:ROOT\s+)?\S+ = \S+ fusion\(", hlo, re.M))
    return comp, dev, compile_s, fusions


def run_case(fn, dev) -> tuple[float, float]:
    """(wall s, process CPU s) of one call."""
    import jax

    t0, c0 = time.perf_counter(), time.process_time()
    jax.block_until_ready(fn(*dev))
    return time.perf_counter() - t0, time.process_time() - c0


def agreement(a, b) -> float:
    """max abs difference of the float outputs (lengths, tangents, angles) of two cases."""
    pairs = zip(a[:4], b[:4], strict=True)
    return max(float(np.max(np.abs(np.asarray(x) - np.asarray(y)))) for x, y in pairs)


def tendon_rows(
    models: list[str], baseline: dict, rounds: int, poses: int, dtypes=("float32", "float64")
) -> list[dict]:
    """The end-to-end case of bench_tendons.py (jit(vmap(`tendon_kinematics`)): the memoryless
    state, lengths and ten_J over `poses` random poses) with the baseline kernels and with the
    current ones, in ONE process (the kernels are swapped in `SURFACE_KERNELS` while tracing),
    rounds interleaved; float32 and float64."""
    import jax
    import jax.numpy as jnp

    sys.path.insert(0, str(HERE))
    import bench_tendons as bt

    from wrapjax._src.kernels import surface
    from wrapjax._src.tendon import paths
    from wrapjax._src.tendon.paths import tendon_kinematics
    from wrapjax.cli.tendons import load_model

    # the tables that the tendon evaluation looks the kernels up in (paths.py may hold a copy)
    tables = [surface.SURFACE_KERNELS] + [
        t for t in (getattr(paths, "_KERNELS", None),) if isinstance(t, dict)
    ]
    current = {k: surface.SURFACE_KERNELS[k] for k in baseline}
    rows = []
    for name in models:
        path = bt.myo_path(name)
        import mujoco

        Q = bt.random_poses(mujoco.MjModel.from_xml_path(str(path)), poses)
        for dname in dtypes:
            dt = {"float32": jnp.float32, "float64": jnp.float64}[dname]
            model = load_model(path, float32=dt == jnp.float32)
            q = jnp.asarray(Q, dt)
            cases = {}
            for impl, mods in (("baseline", baseline), ("current", current)):
                for t in tables:
                    t.update(mods)

                def one(model, q):
                    k = tendon_kinematics(model, q)
                    return k.lengths.length, k.jacobian

                t0 = time.perf_counter()
                comp = jax.jit(jax.vmap(one, in_axes=(None, 0))).lower(model, q).compile()
                cases[impl] = (comp, time.perf_counter() - t0)
            for t in tables:
                t.update(current)
            best = {k: [float("inf"), float("inf")] for k in cases}
            for _ in range(rounds):
                for k, (comp, _) in cases.items():
                    w, c = run_case(comp, (model, q))
                    best[k] = [min(best[k][0], w), min(best[k][1], c)]
            outs = {k: comp(model, q) for k, (comp, _) in cases.items()}
            diff = max(
                float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                for a, b in zip(outs["baseline"], outs["current"], strict=True)
            )
            if diff == 0.0:
                print(f"warning: {name} {dname}: baseline and current outputs are identical; "
                      "were the kernels swapped?", file=sys.stderr)  # fmt: skip
            for k in cases:
                row = {
                    "model": name,
                    "dtype": dname,
                    "impl": k,
                    "best_ms": 1e3 * best[k][0],
                    "cpu_ms": 1e3 * best[k][1],
                    "poses_per_s": poses / best[k][0],
                    "compile_s": cases[k][1],
                }
                if k == "baseline":
                    row["speedup_current"] = best[k][0] / best["current"][0]
                    row["cpu_speedup_current"] = best[k][1] / best["current"][1]
                    row["max_abs_diff_vs_current"] = diff
                rows.append(row)
                print(json.dumps(row), flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=100_000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--baseline", default=None, help="git revision of the kernels to compare")
    ap.add_argument("--dtypes", default="float32,float64")
    ap.add_argument(
        "--tendons",
        default="",
        help="also the end-to-end tendon case of bench_tendons.py for these myo-sim models "
        "(e.g. finger,elbow), baseline vs current kernels in one process (needs --baseline)",
    )
    ap.add_argument("--kernels", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--smoke", action="store_true", help="1000 poses, 2 rounds, temporary out")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    if a.smoke:
        a.poses, a.rounds = 1000, 2
    out = Path(a.out) if a.out else (
        Path(tempfile.mkdtemp(prefix="bench_kernels_")) if a.smoke else HERE / "results"
    )  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)

    import jax

    jax.config.update("jax_enable_x64", True)

    impls = {"current": current_kernels()}
    if a.baseline:
        impls = {"baseline": load_baseline(a.baseline), **impls}
    load0 = os.getloadavg()
    rows = []
    for dname in a.dtypes.split(",") if a.kernels else []:
        for kind, has_side, g in GROUPS:
            args = inputs(kind, has_side, a.poses, g, np.dtype(dname))
            cases = {}
            for iname, mods in impls.items():
                cases[iname] = make_case(mods[kind], has_side, args)
            best = {k: float("inf") for k in cases}
            best_cpu = {k: float("inf") for k in cases}
            for _ in range(a.rounds):
                for k, (fn, dev, _, _) in cases.items():
                    w, c = run_case(fn, dev)
                    best[k] = min(best[k], w)
                    best_cpu[k] = min(best_cpu[k], c)
            outs = {k: fn(*dev) for k, (fn, dev, _, _) in cases.items()}
            label = f"{kind}{' + sidesite' if has_side else ''}"
            for k, (_, _, cs, nf) in cases.items():
                row = {
                    "dtype": dname,
                    "kernel": label,
                    "g": g,
                    "impl": k,
                    "best_ms": 1e3 * best[k],
                    "us_per_call_pose": 1e6 * best[k] / (a.poses * g),
                    "cpu_us_per_call_pose": 1e6 * best_cpu[k] / (a.poses * g),
                    "compile_s": cs,
                    "fusions": nf,
                }
                if k != "current" and "current" in outs:
                    row["max_abs_diff_vs_current"] = agreement(outs[k], outs["current"])
                    row["speedup_current"] = best[k] / best["current"]
                    row["cpu_speedup_current"] = best_cpu[k] / best_cpu["current"]
                rows.append(row)
                print(json.dumps(row), flush=True)
    trows = []
    if a.tendons and a.baseline:
        trows = tendon_rows(
            a.tendons.split(","), impls["baseline"], a.rounds, a.poses, a.dtypes.split(",")
        )
    load1 = os.getloadavg()
    meta = {
        "command": "python benchmarks/bench_kernels.py " + " ".join(argv or sys.argv[1:]),
        "cpu": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "jax": jax.__version__,
        "poses": a.poses,
        "rounds": a.rounds,
        "load_start": load0,
        "load_end": load1,
    }
    (out / "kernels.json").write_text(
        json.dumps({"meta": meta, "rows": rows, "tendon_rows": trows}, indent=1)
    )
    lines = [
        "# wrap kernels alone (memoryless state + path), batch poses x group",
        "",
        f"- command: `{meta['command']}`",
        f"- {a.poses} poses, {a.rounds} interleaved rounds, best round; jax {jax.__version__}",
        f"- load average at start / end: {load0} / {load1}",
        "",
        "| dtype | kernel | g | impl | best (ms) | us / call / pose | CPU us / call / pose "
        "| fusions | compile (s) | speedup of current (wall) | (CPU) | max abs diff |",
        "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        sp = f"{r['speedup_current']:.2f}" if "speedup_current" in r else ""
        spc = f"{r['cpu_speedup_current']:.2f}" if "cpu_speedup_current" in r else ""
        df = f"{r['max_abs_diff_vs_current']:.1e}" if "max_abs_diff_vs_current" in r else ""
        lines.append(
            f"| {r['dtype']} | {r['kernel']} | {r['g']} | {r['impl']} | {r['best_ms']:.2f} "
            f"| {r['us_per_call_pose']:.4f} | {r['cpu_us_per_call_pose']:.4f} | {r['fusions']} "
            f"| {r['compile_s']:.2f} | {sp} | {spc} | {df} |"
        )
    if trows:
        lines += [
            "",
            "End to end (bench_tendons.py's wrapjax case, baseline vs current kernels, one "
            "process):",
            "",
            "| model | dtype | impl | best (ms) | CPU (ms) | poses/s | compile (s) "
            "| speedup of current (wall) | (CPU) | max abs diff |",
            "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        for r in trows:
            sp = f"{r['speedup_current']:.2f}" if "speedup_current" in r else ""
            spc = f"{r['cpu_speedup_current']:.2f}" if "cpu_speedup_current" in r else ""
            df = f"{r['max_abs_diff_vs_current']:.1e}" if "max_abs_diff_vs_current" in r else ""
            lines.append(
                f"| {r['model']} | {r['dtype']} | {r['impl']} | {r['best_ms']:.1f} "
                f"| {r['cpu_ms']:.1f} | {r['poses_per_s']:.3g} | {r['compile_s']:.2f} | {sp} "
                f"| {spc} | {df} |"
            )
    (out / "kernels.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'kernels.md'}")
    return 0


if __name__ == "__main__":
    if importlib.util.find_spec("wrapjax") is None:
        sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
