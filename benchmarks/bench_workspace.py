"""Workspace sweep benchmark: poses/s of both modes next to the rollout's and the closure's own.

Paper robot, float64, tilt grids of shape (N0, 25, 8) (azimuth -180..180, tilt 0..60, spin
-90..90 deg). For each size, in one run:

* continuation mode and enumerate mode (n_max = 0, 4 cables: 81 branch combinations a
  pose) of `wrapjax.workspace`, each in its own subprocess so that the peak resident memory
  (VmHWM; `ru_maxrss` would carry the parent's peak over fork/exec) is that sweep's alone.
  The compilation is timed apart: a first sweep on a grid with the same compiled chunk
  shapes, then the timed one;
* in the continuation subprocess, on the same poses (the bulk leg's lines, azimuth from 0
  outwards): `wrapjax.rollout` alone (vmapped over the lines, jitted, all outputs) and the
  batched `wrapjax.wrench_closure` of the resulting structure matrices, so the workspace's
  overhead over the kinematics is a visible ratio.

Each figure is the best of `repeats` runs, wall clock and process CPU time (the machine is
shared: the CPU time is the less noisy of the two); the load average is recorded with them.

    python benchmarks/bench_workspace.py            # 10^5 poses, writes results/workspace_1e5.json
    python benchmarks/bench_workspace.py --size 10000000 --mode continuation
    python benchmarks/bench_workspace.py --smoke
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

from _cold import cpu_model  # benchmarks/ (the script's folder) is on sys.path

_CHILD = r"""
import json, resource, sys, time
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
import wrapjax as wj
mode, size, chunk, repeats = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])

def peak_mib():
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

def grid(n0):
    return wj.tilt_grid(np.linspace(-180, 180, n0), np.linspace(0, 60, 25), np.linspace(-90, 90, 8))

def timed(f, repeats):
    best_w = best_c = float("inf")
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        out = f()
        best_w = min(best_w, time.perf_counter() - w)
        best_c = min(best_c, time.process_time() - c)
    return out, best_w, best_c

robot = wj.paper_robot(); s0 = wj.paper_initial_state(robot)
n0 = max(2, size // 200)
g = grid(n0)
kw = dict(progress=False, chunk_size=chunk)
if mode == "continuation":
    kw["state0"] = s0
else:
    kw.update(mode="enumerate", n_max=0)
# Compilation: a first sweep whose compiled chunks have the shapes of the timed one (the
# same grid up to 10^6 poses; above, a grid whose lines are also cut into segments).
warm = g if g.size <= 10**6 else grid(2 * 1100)
t = time.perf_counter(); wj.workspace(robot, warm, **kw); first = time.perf_counter() - t
res, wall, cpu = timed(lambda: wj.workspace(robot, g, **kw), repeats if g.size <= 10**6 else 1)
row = {"mode": mode, "poses": g.size, "chunk_size": chunk, "sweep_s": wall, "sweep_cpu_s": cpu,
       "poses_per_s": g.size / wall, "poses_per_cpu_s": g.size / cpu,
       "compile_s": (first - wall) if warm is g else None, "first_call_s": first,
       "peak_rss_mib": peak_mib(), **{k: float(v) for k, v in res.fractions.items()}}
if mode == "continuation" and g.size <= 10**6:
    # The same poses as the bulk leg: lines of azimuth 0 -> +-180 at every (tilt, spin).
    L = n0 // 2 + 1
    az = np.linspace(0, 180, L)
    tl, sp = np.meshgrid(np.linspace(0, 60, 25), np.linspace(-90, 90, 8), indexing="ij")
    ang = np.stack(np.broadcast_arrays(az[None, :], tl.reshape(-1, 1), sp.reshape(-1, 1)), -1)
    ang = np.concatenate([ang, ang * np.array([-1.0, 1.0, 1.0])])  # both signs: (400, L, 3)
    r = jnp.deg2rad
    R = np.asarray(jax.jit(lambda a: wj.rot_z(r(a[..., 0])) @ wj.rot_y(r(a[..., 1]))
                           @ wj.rot_z(r(a[..., 2])))(ang))
    st = wj.WrapState(*[np.repeat(np.asarray(x)[None], R.shape[0], 0) for x in s0])
    roll = jax.jit(jax.vmap(lambda Rl, s: wj.rollout(robot, Rl, s)[1]))
    out = jax.block_until_ready(roll(R, st))
    _, rw, rc = timed(lambda: jax.block_until_ready(roll(R, st)), repeats)
    W = np.swapaxes(np.cross(np.asarray(out.leave_point), np.asarray(out.direction)), -1, -2)
    W = W.reshape(-1, 3, robot.m)
    clo = jax.jit(jax.vmap(wj.wrench_closure))
    jax.block_until_ready(clo(W))
    _, cw, cc = timed(lambda: jax.block_until_ready(clo(W)), repeats)
    n = W.shape[0]
    row.update(rollout_poses=n, rollout_poses_per_s=n / rw, rollout_poses_per_cpu_s=n / rc,
               closure_poses_per_s=n / cw, closure_poses_per_cpu_s=n / cc)
print(json.dumps(row))
"""


def run(
    sizes=(10**5,),
    smoke: bool = False,
    chunk_size: int = 65536,
    repeats: int = 5,
    modes=("continuation", "enumerate"),
) -> list[dict]:
    """Times both modes (and the rollout and the closure alone) on tilt grids.

    Args:
        sizes: approximate pose counts (grids of shape (N0, 25, 8)).
        smoke: one tiny size, one repeat (a quick check that the benchmark runs).
        chunk_size: poses per compiled chunk.
        repeats: timed runs per figure (best kept); sizes above 10^6 run once.
        modes: the workspace modes to time.

    Returns:
        One dict per (size, mode): mode, poses, sweep_s, sweep_cpu_s, poses_per_s,
        poses_per_cpu_s, compile_s (first call minus a warm one), peak_rss_mib, the
        fractions; continuation rows also rollout_poses_per_s, closure_poses_per_s (same
        poses) and workspace_over_rollout; and cpu, cores, loadavg_before / _after.
    """
    if smoke:
        sizes, repeats = (2000,), 1
    rows = []
    for size in sizes:
        for mode in modes:
            before = os.getloadavg()
            p = subprocess.run(
                [sys.executable, "-c", _CHILD, mode, str(int(size)), str(chunk_size), str(repeats)],
                capture_output=True,
                text=True,
            )
            if p.returncode != 0:
                r = {"mode": mode, "poses": int(size), "error": p.stderr.strip().splitlines()[-3:]}
            else:
                r = json.loads(p.stdout.strip().splitlines()[-1])
            if "rollout_poses_per_s" in r:
                r["workspace_over_rollout"] = r["poses_per_s"] / r["rollout_poses_per_s"]
            r.update(
                cpu=cpu_model(),
                cores=os.cpu_count(),
                loadavg_before=before,
                loadavg_after=os.getloadavg(),
                dtype="float64",
            )
            rows.append(r)
    return rows


def _fmt(x) -> str:
    return f"{x:.4g}" if isinstance(x, float) and math.isfinite(x) else str(x)


if __name__ == "__main__":
    args = sys.argv[1:]
    size = int(args[args.index("--size") + 1]) if "--size" in args else 10**5
    repeats = int(args[args.index("--repeats") + 1]) if "--repeats" in args else 5
    modes = (args[args.index("--mode") + 1],) if "--mode" in args else ("continuation", "enumerate")
    rows = run(sizes=(size,), smoke="--smoke" in args, repeats=repeats, modes=modes)
    keys = [
        "mode",
        "poses",
        "compile_s",
        "sweep_s",
        "poses_per_s",
        "poses_per_cpu_s",
        "rollout_poses_per_s",
        "closure_poses_per_s",
        "peak_rss_mib",
        "loadavg_before",
    ]
    print(f"cpu: {rows[0].get('cpu')} ({rows[0].get('cores')} cores)")
    print(" | ".join(keys))
    for r in rows:
        print(" | ".join(_fmt(r.get(k, r.get("error"))) for k in keys))
    if "--smoke" not in args:
        tag = f"1e{round(math.log10(size))}"
        path = Path(__file__).parent / "results" / f"workspace_{tag}.json"
        cmd = "python benchmarks/bench_workspace.py " + " ".join(args)
        path.write_text(json.dumps({"command": cmd.strip(), "rows": rows}, indent=2) + "\n")
        print(path)
