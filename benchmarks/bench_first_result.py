"""Time to first result, cold (issue 25's compile targets).

    python benchmarks/bench_first_result.py [--only NAME] [--poses N] [--steps T]
        [--timeout S] [--skip-models] [--smoke] [--out DIR]

Each measurement runs in a fresh Python process (nothing compiled or traced before):

* batch: `tendon_kinematics_batch(model, Q)` on N random poses (float64), the first call;
* rollout: `tendon_state(model, Q[0])` then `tendon_rollout(model, Q, state0)` along a
  T-sample joint path (a straight line between two random poses), the first calls;

on every myo-sim and myosuite model of the corpus (tests/corpus_models.py), each split into
tracing (jaxpr), lowering (jaxpr -> MLIR), XLA compile (JAX's monitoring events) and the rest
(running, dispatch, Python); the time to import wrapjax and to load the model are apart. The
targets: within 5 s on every myo model, within 1 s on a model with at most 10 tendons.

* paper: `wrapjax paper` end to end (the CLI in a subprocess, plots into a temporary folder;
  and with --no-plots), target within 5 s;
* compile cache: `wrapjax paper` and a first rollout (myo-sim's elbow, myosuite's myoarm) with
  `--compile-cache DIR` / `wrapjax.enable_compile_cache(DIR)`, DIR empty (cold) then filled by
  the first process (warm, a second process).

Writes DIR/first_result.md and DIR/first_result.json (default DIR: benchmarks/results; with
--smoke: the elbow only, a temporary folder unless --out is given).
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

ELBOW = "myo_sim/models/legacy/elbow/myoelbow_2dof6muscles.xml"
MYOARM = "myosuite/envs/myo/assets/arm/myoarm.xml"
SMALL = 10  # tendons: the 1 s target
TARGET_SMALL, TARGET = 1.0, 5.0


def child(job: str, path: str, poses: int, steps: int, cache: str | None) -> dict:
    """One first result, in this (fresh) process."""
    t_start = time.perf_counter()
    import jax

    jax.config.update("jax_enable_x64", True)
    import mujoco
    import numpy as np

    import wrapjax as wj

    if cache:
        wj.enable_compile_cache(cache)
    events = _cold.CompileEvents()
    cm = _cold.corpus()
    row = {"import_s": time.perf_counter() - t_start}
    t0 = time.perf_counter()
    m = mujoco.MjModel.from_xml_path(path)
    model = wj.load_mjcf(m)
    row["load_s"] = time.perf_counter() - t0
    rng = np.random.default_rng(7)
    if job == "batch":
        Q = jax.numpy.asarray(cm.random_qpos(m, poses, rng))
        events.reset()
        t0 = time.perf_counter()
        jax.block_until_ready(wj.tendon_kinematics_batch(model, Q))
        row["first"] = events.split(time.perf_counter() - t0)
    else:
        a, b = cm.random_qpos(m, 2, rng)
        s = np.linspace(0.0, 1.0, steps)[:, None]
        Q = jax.numpy.asarray((1 - s) * a + s * b)  # quaternions: not unit in between; a path
        events.reset()
        t0 = time.perf_counter()
        st0 = jax.block_until_ready(wj.tendon_state(model, Q[0]))
        row["state"] = events.split(time.perf_counter() - t0)
        events.reset()
        t0 = time.perf_counter()
        jax.block_until_ready(wj.tendon_rollout(model, Q, st0))
        row["rollout"] = events.split(time.perf_counter() - t0)
        first = {k: row["state"][k] + row["rollout"][k] for k in row["state"]}
        row["first"] = first
    row["ntendon"] = int(model.ntendon)
    return row


def _cli(args: list[str], env: dict | None, timeout: float) -> dict:
    t0 = time.perf_counter()
    r = _cold.run_child(["-c", _CLI_PROBE, *args], timeout, env)
    r.setdefault("process_s", time.perf_counter() - t0)
    return r


# `wrapjax ...` in a subprocess, reporting its own compile events and its wall time from the
# interpreter's start (the last stdout line, JSON).
_CLI_PROBE = """
import json, sys, time, io, contextlib
t0 = time.perf_counter()
import jax
sys.path.insert(0, "benchmarks")
import _cold
ev = _cold.CompileEvents()
from wrapjax.cli import main
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    code = main(sys.argv[1:])
r = ev.split(time.perf_counter() - t0)
r["exit"] = code
print(json.dumps(r))
"""


def _row_md(r: dict) -> str:
    if "error" in r:
        return f"| {r['model']} | {r['ntendon_c']} | {r['job']} | {r['error']} | | | | | | | |"
    f = r["first"]
    ok = "met" if f["wall_s"] <= r["target_s"] else "MISSED"
    return (
        f"| {r['model']} | {r['ntendon_c']} | {r['job']} | **{f['wall_s']:.2f}** | "
        f"{f['trace_s']:.2f} | {f['lower_s']:.2f} | {f['compile_s']:.2f} | "
        f"{f['run_and_rest_s']:.2f} | {f['xla_compiles']} | {r['load_s']:.2f} | "
        f"{r['process_s']:.2f} | {r['target_s']:g} s: {ok} |"
    )


HEAD = (
    "| model | tendons | job | first result s | trace | lower | XLA compile | run + rest | "
    "XLA programs | load_mjcf s | process s | target |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", action="append", help="models whose id contains NAME (repeatable)")
    p.add_argument("--poses", type=int, default=64, help="batch poses (default 64)")
    p.add_argument("--steps", type=int, default=100, help="rollout samples T (default 100)")
    p.add_argument("--timeout", type=float, default=300, help="per-process timeout, s")
    p.add_argument("--skip-models", action="store_true", help="only paper and the cache")
    p.add_argument("--smoke", action="store_true", help="the elbow only, temp folder")
    p.add_argument("--out", default=None)
    p.add_argument("--child", nargs=2, metavar=("JOB", "PATH"), help=argparse.SUPPRESS)
    p.add_argument("--cache", default=None, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        print(json.dumps(child(*a.child, a.poses, a.steps, a.cache)))
        return 0

    info = _cold.machine()
    corpus = [c for c in _cold.corpus().corpus_models() if c.id.startswith("myo")]
    only = a.only or ([ELBOW] if a.smoke else None)
    if only:
        corpus = [c for c in corpus if any(s in c.id for s in only)]
    by_id = {c.id: c for c in _cold.corpus().corpus_models()}
    out = Path(a.out) if a.out else (Path(tempfile.mkdtemp()) if a.smoke else _cold.RESULTS)
    out.mkdir(parents=True, exist_ok=True)
    opts = ["--poses", str(a.poses), "--steps", str(a.steps)]

    def measure(c, job, cache=None):
        argv_c = [__file__, "--child", job, str(c.path), *opts]
        r = _cold.run_child(argv_c + (["--cache", cache] if cache else []), a.timeout)
        r.update(model=c.id.split("/", 1)[1], id=c.id, job=job, ntendon_c=c.ntendon)
        r["target_s"] = TARGET_SMALL if c.ntendon <= SMALL else TARGET
        return r

    rows = []
    if not a.skip_models:
        for c in corpus:
            for job in ("batch", "rollout"):
                rows.append(measure(c, job))
                print(_row_md(rows[-1]), flush=True)

    # wrapjax paper, end to end; then the persistent compile cache, cold and warm.
    tmp = Path(tempfile.mkdtemp())
    paper = {}
    for name, args in (
        ("paper", ["paper", "--out-dir", str(tmp / "plots")]),
        ("paper --no-plots", ["paper", "--no-plots"]),
    ):
        paper[name] = _cli(args, None, a.timeout)
        print(name, paper[name], flush=True)
    cache = {}
    cdir = tmp / "cache_paper"
    for run in ("cold", "warm"):
        args = ["--compile-cache", str(cdir), "paper", "--out-dir", str(tmp / "plots")]
        cache[f"paper {run}"] = _cli(args, None, a.timeout)
        print(f"paper {run}", cache[f"paper {run}"], flush=True)
    for mid in (ELBOW, MYOARM) if not a.smoke else (ELBOW,):
        if mid not in by_id:
            continue
        cdir = str(tmp / f"cache_{Path(mid).stem}")
        for run in ("cold", "warm"):
            r = measure(by_id[mid], "rollout", cache=cdir)
            cache[f"{Path(mid).stem} rollout {run}"] = r
            print(f"{mid} rollout {run}", r.get("first", r.get("error")), flush=True)
    info["loadavg_end"] = _cold.loadavg()

    lines = [HEAD + "\n".join(_row_md(r) for r in rows)] if rows else []
    lines.append(
        "\n## `wrapjax paper`, end to end (CLI subprocess; target 5 s)\n\n"
        "| command | process s (interpreter start to exit) | trace | lower | XLA compile | "
        "XLA programs |\n|---|---|---|---|---|---|\n"
        + "\n".join(
            f"| `wrapjax {k}` | **{v['process_s']:.2f}** | {v.get('trace_s', 0):.2f} | "
            f"{v.get('lower_s', 0):.2f} | {v.get('compile_s', 0):.2f} | "
            f"{v.get('xla_compiles', '-')} |"
            if "error" not in v
            else f"| `wrapjax {k}` | {v['error']} | | | | |"
            for k, v in paper.items()
        )
    )
    cache_rows = []
    for k, v in cache.items():
        if "error" in v:
            cache_rows.append(f"| {k} | {v['error']} | | | | |")
            continue
        f = v.get("first", v)
        cache_rows.append(
            f"| {k} | **{f['wall_s']:.2f}** | {v['process_s']:.2f} | {f['compile_s']:.2f} | "
            f"{f['xla_compiles']} | {f['cache_hits']} |"
        )
    lines.append(
        "\n## Persistent compilation cache (`--compile-cache DIR` / "
        "`wrapjax.enable_compile_cache`): cold (empty DIR) vs warm (second process)\n\n"
        "| case | first result s (paper: whole process) | process s | XLA compile (warm: "
        "cache load) s | XLA compiles | cache hits |\n|---|---|---|---|---|---|\n"
        + "\n".join(cache_rows)
    )
    notes = [
        f"batch: {a.poses} random poses, float64; rollout: T = {a.steps} samples (tendon_state "
        "+ tendon_rollout, first calls); one fresh Python process per measurement",
        "first result = trace + lower + XLA compile + run of the first call(s) (JAX's "
        "monitoring events; run + rest = the remainder: running, dispatch, Python); load_mjcf "
        "and imports are apart (process s: the whole subprocess, interpreter start to exit)",
        f"targets: {TARGET_SMALL:g} s for a model with at most {SMALL} tendons, {TARGET:g} s "
        "for the others; paper: 5 s",
    ]
    md = _cold.header("Time to first result, cold (issue 25)", info, notes)
    (out / "first_result.md").write_text(md + "\n" + "\n".join(lines) + "\n")
    doc = {"machine": info, "models": rows, "paper": paper, "compile_cache": cache}
    (out / "first_result.json").write_text(json.dumps(doc, indent=1))
    print(f"wrote {out / 'first_result.md'} and first_result.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
