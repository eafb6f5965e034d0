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

`figures(...)` (used by `--interleaved` and by benchmarks/run.py) times track and rollout in
interleaved rounds (track, rollout, track, ...; best of each), so that a machine shared with
other work loads both alike; it returns the figures as a dict, with the load average. Its
`wobble=True` variant tilts the link by a time-varying angle, so that the angular velocity
is not uniform (the constant-velocity warm start is then not exact).
"""

from __future__ import annotations

import argparse
import os
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import wrapjax as wj  # noqa: E402


def _cases(B: int, T: int, dtype, wobble: bool = False):
    robot = wj.paper_robot(dtype=dtype)
    s0 = wj.paper_initial_state(robot)
    _, R = wj.paper_trajectory("z", step_deg=540.0 / (T - 1), dtype=jnp.float64)
    rng = np.random.default_rng(0)
    tilt = rng.uniform(-0.05, 0.05, size=(B, 1))  # rad, fixed per trajectory
    if wobble:  # tilt(t) = A (sin(2 pi f t / T + p) - sin p): 1 to 3 periods, |A| <= 0.05
        f = rng.uniform(1.0, 3.0, size=(B, 1))
        ph = rng.uniform(0.0, 2 * np.pi, size=(B, 1))
        tt = np.arange(T)[None, :] / T
        tilt = tilt * (np.sin(2 * np.pi * f * tt + ph) - np.sin(ph))  # (B, T), 0 at t = 0
    c, s = np.cos(tilt), np.sin(tilt)
    z, o = np.zeros_like(c), np.ones_like(c)
    Ry = np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1),
                   np.stack([-s, z, c], -1)], -2)  # fmt: skip
    Rb = jnp.asarray(np.asarray(R)[None] @ Ry, dtype)  # (B, T, 3, 3)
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


def _rotation_error_rad(R_est, R_true) -> float:
    """Largest rotation angle of R_est R_true^T (rad), evaluated in float64 NumPy."""
    D = np.einsum("...ij,...kj->...ik", np.asarray(R_est, np.float64), np.asarray(R_true))
    v = np.stack([D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0],
                  D[..., 1, 0] - D[..., 0, 1]], -1)  # fmt: skip
    s = 0.5 * np.linalg.norm(v, axis=-1)
    c = 0.5 * (np.trace(D, axis1=-2, axis2=-1) - 1.0)
    return float(np.max(np.arctan2(s, c)))


def figures(
    B: int = 100,
    T: int = 1000,
    rounds: int = 5,
    dtypes=("float32", "float64"),
    wobble: bool = False,
    extra_track=None,
) -> dict:
    """Track and rollout throughput in interleaved rounds (track, rollout, track, ...).

    Args:
        B, T: B trajectories (vmapped) of T samples each (the paper robot, trajectory 1).
        rounds: rounds of the interleaving; each figure is the best of its rounds.
        dtypes: the float dtypes to time.
        wobble: a time-varying tilt (non-uniform angular velocity), see `_cases`.
        extra_track: optional {name: track-like function} timed in the same rounds (e.g. an
            earlier version of `track`, for a before/after comparison).

    Returns:
        {dtype: {"rollout_poses_per_s", "track_poses_per_s", "track_vs_rollout",
        "rollout_compile_s", "track_compile_s", "track_max_error_rad" (largest rotation
        angle between the tracked and the true rotations), "track_converged" (fraction),
        "track_mean_iterations", plus "<name>_poses_per_s", "<name>_vs_rollout" for every
        extra}, "load_average": (1, 5, 15 min) before and after, "B", "T", "rounds"}.
    """
    res: dict = {"B": B, "T": T, "rounds": rounds, "wobble": wobble}
    load0 = os.getloadavg()
    for name in dtypes:
        dtype = jnp.dtype(name)
        robot, R, s0 = _cases(B, T, dtype, wobble)
        roll = jax.vmap(wj.rollout, in_axes=(None, 0, 0))
        t0 = time.perf_counter()
        c_roll = jax.jit(roll).lower(robot, R, s0).compile()
        tc_roll = time.perf_counter() - t0
        _, out = c_roll(robot, R, s0)
        args = (robot, out.length, s0, R[:, 0])
        tracks = {"track": wj.track, **(extra_track or {})}
        compiled, tc = {}, {}
        for k, f in tracks.items():
            t0 = time.perf_counter()
            compiled[k] = jax.jit(jax.vmap(f, in_axes=(None, 0, 0, 0))).lower(*args).compile()
            tc[k] = time.perf_counter() - t0
            jax.block_until_ready(compiled[k](*args))  # warm
        best = dict.fromkeys(["rollout", *tracks], np.inf)
        for _ in range(rounds):
            for k in tracks:
                t0 = time.perf_counter()
                jax.block_until_ready(compiled[k](*args))
                best[k] = min(best[k], time.perf_counter() - t0)
                t0 = time.perf_counter()
                jax.block_until_ready(c_roll(robot, R, s0))
                best["rollout"] = min(best["rollout"], time.perf_counter() - t0)
        _, tout = compiled["track"](*args)
        n = B * T
        row = {
            "rollout_poses_per_s": n / best["rollout"],
            "track_poses_per_s": n / best["track"],
            "track_vs_rollout": best["rollout"] / best["track"],
            "rollout_compile_s": tc_roll,
            "track_compile_s": tc["track"],
            "track_max_error_rad": _rotation_error_rad(tout.R, R),
            "track_converged": float(np.mean(tout.converged)),
            "track_mean_iterations": float(np.mean(tout.iterations)),
        }
        for k in tracks:
            if k != "track":
                row[f"{k}_poses_per_s"] = n / best[k]
                row[f"{k}_vs_rollout"] = best["rollout"] / best[k]
        res[name] = row
    res["load_average"] = (load0, os.getloadavg())
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="tiny sizes (a quick check)")
    ap.add_argument("--B", type=int, default=100)
    ap.add_argument("--T", type=int, default=1000)
    ap.add_argument("--interleaved", action="store_true", help="figures(): track vs rollout")
    ap.add_argument("--wobble", action="store_true", help="with --interleaved: time-varying tilt")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    B, T = (2, 25) if args.smoke else (args.B, args.T)
    print(f"B = {B} trajectories x T = {T} samples, devices: {jax.devices()}")
    if args.interleaved:
        res = figures(B, T, rounds=args.rounds, wobble=args.wobble)
        for k, v in res.items():
            if isinstance(v, dict):
                print(f"{k:>8}: " + ", ".join(f"{a} {b:.4g}" for a, b in v.items()))
            else:
                print(f"{k:>8}: {v}")
        return
    for r in run(B, T, repeats=1 if args.smoke else 3):
        extra = ", ".join(f"{k} {v:.3g}" for k, v in r.items() if k not in ("case",))
        print(f"{r['case']:>26}: {extra}")


if __name__ == "__main__":
    main()
