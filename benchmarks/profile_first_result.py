"""Where the cold first result of `tendon_kinematics_batch` goes (issue 25, item 4).

    python benchmarks/profile_first_result.py MODEL_ID [--gather-min-pieces K] [--poses N]
        [--top N]

In this (fresh) process: the stages of ``jax.jit(tendon_kinematics_batch)`` on MODEL_ID (a
corpus id, e.g. myosuite/envs/myo/assets/arm/myoarm.xml) timed apart (trace, lower, XLA
compile, run), the size of the lowered program (StableHLO operations) and of the compiled
one (HLO instructions), and a cProfile of the trace: the wrapjax functions with the most
cumulative time. ``--gather-min-pieces K`` sets `wrapjax._src.tendon.paths.GATHER_MIN_PIECES`
for this process only (0: every model on the gathered path; a large K: none), to compare
the two evaluation paths' compile times without changing the library. Prints one JSON line
last.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _cold  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("model")
    p.add_argument("--gather-min-pieces", type=int, default=None)
    p.add_argument("--poses", type=int, default=64)
    p.add_argument("--top", type=int, default=15)
    p.add_argument("--no-profile", action="store_true", help="time the trace without cProfile")
    a = p.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import mujoco
    import numpy as np

    import wrapjax as wj
    from wrapjax._src.tendon import paths

    if a.gather_min_pieces is not None:
        paths.GATHER_MIN_PIECES = a.gather_min_pieces
    cm = _cold.corpus()
    c = {x.id: x for x in cm.corpus_models()}[a.model] if "/" in a.model else None
    path = str(c.path) if c else a.model
    m = mujoco.MjModel.from_xml_path(path)
    model = wj.load_mjcf(m)
    Q = jax.numpy.asarray(cm.random_qpos(m, a.poses, np.random.default_rng(7)))
    f = jax.jit(wj.tendon_kinematics_batch)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    if a.no_profile:
        traced = f.trace(model, Q)
    else:
        prof.enable()
        traced = f.trace(model, Q)
        prof.disable()
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    jax.block_until_ready(compiled(model, Q))
    t4 = time.perf_counter()
    mlir = lowered.as_text()
    hlo = compiled.as_text() or ""
    r = {
        "model": a.model,
        "ntendon": model.ntendon,
        "pieces": len(model.straight_segments) + len(model.wrap_segments),
        "gathered": bool(paths._use_gather(model)),
        "gather_min_pieces": paths.GATHER_MIN_PIECES,
        "trace_s": t1 - t0,
        "profiled_trace": not a.no_profile,
        "lower_s": t2 - t1,
        "compile_s": t3 - t2,
        "run_s": t4 - t3,
        "stablehlo_ops": sum(1 for x in mlir.splitlines() if " = " in x),
        "hlo_instructions": sum(1 for x in hlo.splitlines() if " = " in x),
        "jaxpr_eqns": len(traced.jaxpr.eqns),
        "loadavg": _cold.loadavg(),
        "cpu": _cold.cpu_model(),
    }
    if not a.no_profile:
        s = io.StringIO()
        st = pstats.Stats(prof, stream=s).sort_stats("cumulative")
        st.print_stats(r"wrapjax", a.top)
        print(s.getvalue())
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
