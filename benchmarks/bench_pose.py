"""Throughput of the pose estimator next to the rollout it inverts (issue 10).

    python benchmarks/bench_pose.py [--smoke]

Cases (the paper robot, B trajectories x T samples of the paper's trajectory 1 with a small
random wobble, lengths from `wrapjax.rollout`), each in float32 and float64, compile time
reported apart (lower + compile), run time the best of a few repeats (wall clock):

* rollout: jit(vmap(wrapjax.rollout)) over B (the reference);
* track: jit(vmap(wrapjax.track)) over B, warm start from the previous sample;
* pose_from_lengths: jit(vmap(wrapjax.pose_from_lengths)) over all B * T samples, each from
  the true state and a guess 0.05 rad away (transitions=True).

Prints one line per case: poses/s, compile s, and track / rollout.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import wrapjax as wj  # noqa: E402


def _cases(B: int, T: int, dtype):
    robot = wj.paper_robot(dtype=dtype)
    s0 = wj.paper_initial_state(robot)
    _, R = wj.paper_trajectory("z", step_deg=540.0 / (T - 1), dtype=jnp.float64)
    rng = np.random.default_rng(0)
    tilt = rng.uniform(-0.05, 0.05, size=(B, 1, 1))
    c, s = np.cos(tilt), np.sin(tilt)
    z, o = np.zeros_like(c), np.ones_like(c)
    Ry = np.concatenate([np.concatenate([c, z, s], 2), np.concatenate([z, o, z], 2),
                         np.concatenate([-s, z, c], 2)], 1)  # fmt: skip
    Rb = jnp.asarray(
        np.asarray(R)[None] @ Ry[:, None], dtype
    )  # (B, T, 3, 3): tilt fixed per trajectory
    s0b = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B, *x.shape)), s0)
    return robot, Rb, s0b


def _time(f, *args, repeats=3):
    t0 = time.perf_counter()
    compiled = jax.jit(f).lower(*args).compile()
    t_compile = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - t0)
    return compiled, t_compile, best


def run(B: int, T: int, repeats: int = 3) -> list[dict]:
    rows = []
    for dtype in (jnp.float32, jnp.float64):
        robot, R, s0 = _cases(B, T, dtype)
        roll = jax.vmap(wj.rollout, in_axes=(None, 0, 0))
        compiled, tc, tr = _time(roll, robot, R, s0, repeats=repeats)
        _, out = compiled(robot, R, s0)
        n = B * T
        name = np.dtype(dtype).name
        rows.append({"case": f"rollout_{name}", "poses_per_s": n / tr, "compile_s": tc})
        trk = jax.vmap(wj.track, in_axes=(None, 0, 0, 0))
        tcomp, tc, tt = _time(trk, robot, out.length, s0, R[:, 0], repeats=repeats)
        _, tout = tcomp(robot, out.length, s0, R[:, 0])
        err = float(jnp.max(jnp.abs(tout.R - R)))
        rows.append(
            {"case": f"track_{name}", "poses_per_s": n / tt, "compile_s": tc,
             "vs_rollout": tr / tt, "max_abs_R_error": err,
             "converged": float(jnp.mean(tout.converged))}
        )  # fmt: skip
        # One pose per sample, from the true state at a guess 0.05 rad away.
        Rf = R.reshape(-1, 3, 3)
        Lf = out.length.reshape(-1, robot.m)
        st = wj.WrapState(
            out.lam.reshape(-1, robot.m),
            out.n.reshape(-1, robot.m),
            out.wrap_angle.reshape(-1, robot.m),
            out.valid.reshape(-1, robot.m),
        )
        Rg = jnp.einsum("ij,tjk->tik", wj.rot_x(jnp.asarray(0.05, dtype)), Rf)
        one = jax.vmap(
            lambda rob, L, s, g: wj.pose_from_lengths(rob, L, s, g, transitions=False),
            in_axes=(None, 0, 0, 0),
        )
        pcomp, tc, tp = _time(one, robot, Lf, st, Rg, repeats=repeats)
        est = pcomp(robot, Lf, st, Rg)
        rows.append(
            {"case": f"pose_from_lengths_{name}", "poses_per_s": n / tp, "compile_s": tc,
             "mean_iterations": float(jnp.mean(est.iterations)),
             "converged": float(jnp.mean(est.converged))}
        )  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="tiny sizes (a quick check)")
    ap.add_argument("--B", type=int, default=100)
    ap.add_argument("--T", type=int, default=1000)
    args = ap.parse_args()
    B, T = (2, 25) if args.smoke else (args.B, args.T)
    print(f"B = {B} trajectories x T = {T} samples, devices: {jax.devices()}")
    for r in run(B, T, repeats=1 if args.smoke else 3):
        extra = ", ".join(f"{k} {v:.3g}" for k, v in r.items() if k not in ("case",))
        print(f"{r['case']:>26}: {extra}")


if __name__ == "__main__":
    main()
