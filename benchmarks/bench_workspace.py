"""Workspace sweep benchmark: poses/s (compile separate) and peak memory per size.

Each size runs in its own subprocess so that the peak resident memory (VmHWM, the only
honest measure for XLA buffers on CPU; `ru_maxrss` would inherit the parent's peak across
fork/exec) belongs to that size alone.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

_CHILD = r"""
import json, resource, sys, time
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import wrapjax as wj
from wrapjax._src.workspace.sweep import tilt_grid, workspace
size, chunk = int(sys.argv[1]), int(sys.argv[2])
def peak_mib():
    # VmHWM is this process's own peak; ru_maxrss would carry the parent's peak over fork/exec.
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
robot = wj.paper_robot(); s0 = wj.paper_initial_state(robot)
n2 = 8; n1 = 25; n0 = max(2, size // (n1 * n2))
g = tilt_grid(np.linspace(-180, 180, n0), np.linspace(0, 60, n1), np.linspace(-90, 90, n2))
small = tilt_grid(np.linspace(-180, 180, 5), np.linspace(0, 60, 3), [0.0])
t = time.perf_counter(); workspace(robot, small, state0=s0, progress=False, chunk_size=chunk)
first = time.perf_counter() - t
t = time.perf_counter(); workspace(robot, small, state0=s0, progress=False, chunk_size=chunk)
warm = time.perf_counter() - t
t = time.perf_counter(); res = workspace(robot, g, state0=s0, progress=False, chunk_size=chunk)
wall = time.perf_counter() - t
print(json.dumps({"poses": g.size, "chunk_size": chunk, "compile_s": first - warm,
                  "sweep_s": wall, "poses_per_s": g.size / wall,
                  "peak_rss_mib": peak_mib(),
                  "device": str(jax.devices()[0].platform), **res.fractions}))
"""


def run(sizes=(10**5, 10**7), smoke: bool = False, chunk_size: int = 65536) -> list[dict]:
    """Times `wrapjax.workspace` (continuation mode, paper robot, tilt grids).

    Args:
        sizes: approximate pose counts (grids of shape (N0, 25, 8)).
        smoke: tiny sizes only (a quick check that the benchmark runs).
        chunk_size: poses per compiled chunk.

    Returns:
        One dict per size: poses, compile_s (first small call minus a warm one; the big
        sweep reuses the compiled chunk), sweep_s, poses_per_s, peak_rss_mib, device and
        the three volume fractions.
    """
    if smoke:
        sizes, chunk_size = (2000,), 4096
    rows = []
    for size in sizes:
        p = subprocess.run(
            [sys.executable, "-c", _CHILD, str(int(size)), str(chunk_size)],
            capture_output=True,
            text=True,
        )
        if p.returncode != 0:
            rows.append({"poses": int(size), "error": p.stderr.strip().splitlines()[-1:]})
            continue
        rows.append(json.loads(p.stdout.strip().splitlines()[-1]))
    return rows


def _fmt(x) -> str:
    return f"{x:.4g}" if isinstance(x, float) and math.isfinite(x) else str(x)


if __name__ == "__main__":
    smoke = "--smoke" in sys.argv
    out = run(smoke=smoke)
    keys = ["poses", "compile_s", "sweep_s", "poses_per_s", "peak_rss_mib", "device"]
    print(" | ".join(keys))
    for r in out:
        print(" | ".join(_fmt(r.get(k, r.get("error"))) for k in keys))
