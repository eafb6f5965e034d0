"""wrapjax against its peers, side by side on the same poses, in one process.

    python benchmarks/run.py [--smoke] [--out DIR] [--repeats N]

Cases, at each size (B trajectories x T samples of `_poses.random_rotations`, the paper robot
of `wrapjax.paper_robot()` from `wrapjax.paper_initial_state()`):

* wrapjax_f32 / wrapjax_f64: jit(vmap(wrapjax.rollout)) over B: lengths, Jacobians, states;
* mujoco_c_1t / mujoco_c_2t: MuJoCo's C engine, `mujoco.batch.Batch(...).forward(mjSTAGE_POS)`
  with 1 and 2 threads, contacts and constraints disabled (the model has none), reading
  ten_length and ten_J (memoryless wrap: see _mujoco_peer);
* mjx_f64: jit(vmap(mjx kinematics + com_pos + tendon)), where MJX imports;
* numpy_f64: the vectorised NumPy implementation of _numpy_peer;
* loss_f32/f64 and grad_f32/f64: a scalar loss over the rollout and its gradient w.r.t.
  (P, h, rA);
* workspace: rows of benchmarks/bench_workspace.py's run(sizes, smoke), where present;
* pose (issue 10): poses/s of jit(vmap(wrapjax.track)) over B trajectories and of
  jit(vmap(wrapjax.pose_from_lengths)) over all B * T samples, next to the rollout's on the same
  poses (benchmarks/bench_pose.py's cases), float32 and float64, in interleaved rounds;
* compile: the compile time of each jitted entry point.

Timed runs are interleaved (round robin over the cases of a size: wrapjax, peers, wrapjax,
...), so that every case sees the same machine load, and throughput and ratios are taken from
each case's best round (9 rounds by default; half as many at 10^6 poses and more; these
machines are shared and noisy, so the CPU model and the load average are recorded with the
results); each run is timed in wall-clock and in process CPU time. Compile time
(lower + compile) is reported apart from run time. Peak memory is the peak resident set
during a case's runs above the resident set before them (sampled every 2 ms).

Writes DIR/results.json, DIR/results.md and DIR/throughput.png (default DIR:
benchmarks/results; with --smoke a new temporary folder).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import threading
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import _mujoco_peer  # noqa: E402
import _numpy_peer  # noqa: E402
from _cold import cpu_model  # noqa: E402
from _poses import random_rotations, rotations_to_quat  # noqa: E402

import wrapjax  # noqa: E402

FULL_SIZES = [(1, 10_000), (10, 1_000), (100, 1_000), (1_000, 100), (10_000, 100)]
SMOKE_SIZES = [(4, 25)]
TARGET_SIZE = (100, 1_000)
WORKSPACE_SIZES = (10**5,)  # poses of the workspace sweep (bench_workspace.run)
POSE_SIZE, POSE_SMOKE_SIZE = (100, 1_000), (2, 25)  # B x T of the pose rows (issue 10)
POSE_GUESS_RAD = 0.05  # pose_from_lengths: each guess is the true rotation turned by this


# --------------------------------------------------------------------------- measurement


class _RssSampler:
    """Samples this process's resident set every `dt` s; `peak_since(mark)` in bytes."""

    def __init__(self, dt: float = 0.002):
        self._page = os.sysconf("SC_PAGE_SIZE")
        self._peak = 0
        self._stop = False
        self._dt = dt
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    @staticmethod
    def rss_now() -> int:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    def rss(self) -> int:
        return self.rss_now()

    def _loop(self):
        while not self._stop:
            self._peak = max(self._peak, self.rss())
            time.sleep(self._dt)

    def reset(self) -> int:
        now = self.rss()
        self._peak = now
        return now

    def peak(self) -> int:
        return max(self._peak, self.rss())

    def close(self):
        self._stop = True


def _block(x):
    return jax.block_until_ready(x)


def _timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _stats(xs):
    xs = np.asarray(xs, dtype=float)
    return {"median": float(np.median(xs)), "min": float(xs.min()), "max": float(xs.max())}


# --------------------------------------------------------------------------- cases


def _robot_params(robot):
    return robot.P, robot.h, robot.rA


def _with_params(robot, P, h, rA):
    """Robot pytree with P, h, rA replaced (no validation: usable under tracing)."""
    leaves, treedef = jax.tree_util.tree_flatten(robot)
    return jax.tree_util.tree_unflatten(treedef, [leaves[0], P, rA, h, *leaves[4:]])


def _loss_fn(robot, state0):
    def loss(P, h, rA, R):
        rb = _with_params(robot, P, h, rA)
        _, out = jax.vmap(lambda Rb: wrapjax.rollout(rb, Rb, state0))(R)
        n = out.length.size
        return jnp.sum(out.length**2) / n + jnp.sum(out.jacobian**2) / n

    return loss


def _compile(jitted, *args):
    """(compiled, wall s, cpu s) of lower + compile."""
    t0, c0 = time.perf_counter(), time.process_time()
    compiled = jitted.lower(*args).compile()
    return compiled, time.perf_counter() - t0, time.process_time() - c0


def _xla_bytes(compiled):
    """Arguments + outputs + temporaries of a compiled XLA executable, bytes (or None)."""
    try:
        ma = compiled.memory_analysis()
        return int(
            ma.argument_size_in_bytes
            + ma.output_size_in_bytes
            + ma.temp_size_in_bytes
            - ma.alias_size_in_bytes
        )
    except Exception:  # noqa: BLE001
        return None


def _make_cases(B, T, R64, quat, smoke, skip):
    """List of dicts: name, kind, dtype, run (callable, blocks), compile_s, compile_cpu_s."""
    cases = []
    for dt_name, dt in (("f32", jnp.float32), ("f64", jnp.float64)):
        robot = wrapjax.paper_robot(dtype=dt)
        state0 = wrapjax.paper_initial_state(robot)
        R = jnp.asarray(R64, dtype=dt)
        roll = jax.jit(
            jax.vmap(lambda Rb, robot=robot, state0=state0: wrapjax.rollout(robot, Rb, state0))
        )
        c, cw, cc = _compile(roll, R)
        cases.append(
            dict(
                name=f"wrapjax_{dt_name}",
                kind="wrapjax rollout",
                dtype=dt_name,
                run=lambda c=c, R=R: _block(c(R)),
                compile_s=cw,
                compile_cpu_s=cc,
                mem=_xla_bytes(c),
            )
        )
        if smoke and dt_name == "f64":  # CI: the gradient in float32 only
            continue
        loss = _loss_fn(robot, state0)
        P, h, rA = _robot_params(robot)
        c, cw, cc = _compile(jax.jit(loss), P, h, rA, R)
        cases.append(
            dict(
                name=f"loss_{dt_name}",
                kind="wrapjax rollout loss (forward)",
                dtype=dt_name,
                compile_s=cw,
                compile_cpu_s=cc,
                mem=_xla_bytes(c),
                run=lambda c=c, a=(P, h, rA, R): _block(c(*a)),
            )
        )
        c, cw, cc = _compile(jax.jit(jax.grad(loss, argnums=(0, 1, 2))), P, h, rA, R)
        cases.append(
            dict(
                name=f"grad_{dt_name}",
                kind="wrapjax grad of loss w.r.t. P, h, rA",
                dtype=dt_name,
                compile_s=cw,
                compile_cpu_s=cc,
                mem=_xla_bytes(c),
                run=lambda c=c, a=(P, h, rA, R): _block(c(*a)),
            )
        )
    robot = wrapjax.paper_robot()
    a, P, rA, h = (float(robot.a), np.asarray(robot.P), np.asarray(robot.rA), np.asarray(robot.h))
    model = _mujoco_peer.build_model(a, P, rA, h)
    for k in (1, 2):
        rss0 = _RssSampler.rss_now()
        peer = _mujoco_peer.BatchPeer(model, nsim=B * T, nthread=k)
        peer(quat)
        mem = max(0, _RssSampler.rss_now() - rss0)
        cases.append(
            dict(
                name=f"mujoco_c_{k}t",
                kind=f"MuJoCo C batch, {k} thread(s)",
                dtype="f64",
                run=lambda p=peer: p(quat),
                compile_s=None,
                compile_cpu_s=None,
                mem=mem,
                mem_method="RSS growth over Batch construction and a first call",
            )
        )
    if "mjx" not in skip:
        why = _mujoco_peer.mjx_available()
        if why is None:
            try:
                mjxp = _mujoco_peer.MjxPeer(model)
                q = jnp.asarray(quat)
                c, cw, cc = _compile(mjxp.fn, q)
                cases.append(
                    dict(
                        name="mjx_f64",
                        kind="MJX kinematics + tendon",
                        dtype="f64",
                        run=lambda c=c, q=q: _block(c(q)),
                        compile_s=cw,
                        compile_cpu_s=cc,
                        mem=_xla_bytes(c),
                    )
                )
            except Exception as exc:  # noqa: BLE001
                skip["mjx"] = f"MJX does not support the model: {type(exc).__name__}: {exc}"
        else:
            skip["mjx"] = f"MJX unavailable: {why}"
    s0 = wrapjax.paper_initial_state(robot)
    lam0, w0 = np.asarray(s0.lam), np.asarray(s0.w)
    cases.append(
        dict(
            name="numpy_f64",
            kind="NumPy vectorised",
            dtype="f64",
            compile_s=None,
            compile_cpu_s=None,
            run=lambda: _numpy_peer.rollout(a, P, rA, h, R64, lam0, w0),
            mem=_tracemalloc_peak(lambda: _numpy_peer.rollout(a, P, rA, h, R64, lam0, w0)),
            mem_method="tracemalloc peak of one call",
        )
    )
    return cases


def _tracemalloc_peak(fn):
    import tracemalloc  # noqa: PLC0415

    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _agreement(cases_out, B, T):
    """Max |wrapjax - numpy| and the fraction of cable-poses where MuJoCo agrees to 1e-6."""
    res = {}
    wj = cases_out.get("wrapjax_f64")
    if wj is None:
        return res
    length = np.asarray(wj[1].length).reshape(B * T, -1)
    if "numpy_f64" in cases_out:
        res["numpy_vs_wrapjax_f64_max_abs_length"] = float(
            np.max(np.abs(cases_out["numpy_f64"]["length"].reshape(B * T, -1) - length))
        )
    if "wrapjax_f32" in cases_out:
        res["wrapjax_f32_vs_f64_max_abs_length"] = float(
            np.max(
                np.abs(
                    np.asarray(cases_out["wrapjax_f32"][1].length, float).reshape(B * T, -1)
                    - length
                )
            )
        )
    if "mujoco_c_2t" in cases_out:
        res["mujoco_agree_frac_1e-6"] = float(
            np.mean(np.abs(cases_out["mujoco_c_2t"][0] - length) < 1e-6)
        )
    if "mjx_f64" in cases_out:
        res["mjx_vs_mujoco_max_abs_length"] = float(
            np.max(np.abs(np.asarray(cases_out["mjx_f64"][0]) - cases_out["mujoco_c_2t"][0]))
        )
    return res


def bench_size(B, T, repeats, smoke, skip, rss):
    R64 = random_rotations(B, T, seed=B * 7919 + T)
    quat = rotations_to_quat(R64).reshape(B * T, 4)
    cases = _make_cases(B, T, R64, quat, smoke, skip)
    m = 4
    rows = {
        c["name"]: dict(
            name=c["name"],
            kind=c["kind"],
            dtype=c["dtype"],
            B=B,
            T=T,
            poses=B * T,
            cable_poses=B * T * m,
            compile_s=c["compile_s"],
            compile_cpu_s=c["compile_cpu_s"],
            rounds=repeats,
            wall=[],
            cpu=[],
            rss_peak_delta=0,
            peak_mem_mb=None if c.get("mem") is None else c["mem"] / 2**20,
            peak_mem_method=c.get(
                "mem_method", "XLA memory_analysis: arguments + outputs + temporaries"
            ),
        )
        for c in cases
    }
    outs = {}
    for c in cases:  # warm-up (first-call allocations), keep one output for the checks
        outs[c["name"]] = c["run"]()
    check = _agreement(outs, B, T)
    del outs
    for _ in range(repeats):
        for c in cases:
            base = rss.reset()
            _, w, cpu = _timed(c["run"])
            r = rows[c["name"]]
            r["wall"].append(w)
            r["cpu"].append(cpu)
            r["rss_peak_delta"] = max(r["rss_peak_delta"], rss.peak() - base)
    out = []
    for r in rows.values():
        r["wall_s"] = _stats(r.pop("wall"))
        r["cpu_s"] = _stats(r.pop("cpu"))
        # Best of the interleaved rounds: the least disturbed run of each case on a shared,
        # noisy machine (every round runs every case once, in the same order).
        r["cable_poses_per_s"] = r["cable_poses"] / r["wall_s"]["min"]
        r["rss_peak_delta_mb"] = r.pop("rss_peak_delta") / 2**20
        out.append(r)
    return out, check


# --------------------------------------------------------------------------- pose (issue 10)


def bench_pose(smoke: bool, repeats: int):
    """Poses/s of `track` and `pose_from_lengths` next to the rollout's, interleaved rounds.

    On benchmarks/bench_pose.py's cases (the paper robot, trajectory 1 with a small random
    tilt per trajectory, B x T): rollout = jit(vmap(rollout)) over B; track =
    jit(vmap(track)) over B from the rollout's lengths (warm start along each trajectory);
    pose_from_lengths = jit(vmap(pose_from_lengths)) over all B * T samples, each from the true
    wrap state and a guess turned by POSE_GUESS_RAD about x (transitions=False, as in
    bench_pose.run). Compile time (lower + compile) apart; each figure the best of `repeats`
    interleaved rounds (rollout, track, pose_from_lengths, rollout, ...).

    Returns (rows, skipped reason or None).
    """
    try:
        import bench_pose  # noqa: PLC0415
    except ImportError as exc:
        return [], f"benchmarks/bench_pose.py not importable ({exc}); pose rows skipped"
    B, T = POSE_SMOKE_SIZE if smoke else POSE_SIZE
    rows = []
    for name in ("float32",) if smoke else ("float32", "float64"):
        dtype = jnp.dtype(name)
        robot, R, s0 = bench_pose._cases(B, T, dtype)
        roll = jax.jit(jax.vmap(wrapjax.rollout, in_axes=(None, 0, 0)))
        c_roll, tc_roll, _ = _compile(roll, robot, R, s0)
        _, out = c_roll(robot, R, s0)
        targs = (robot, out.length, s0, R[:, 0])
        trk = jax.jit(jax.vmap(wrapjax.track, in_axes=(None, 0, 0, 0)))
        c_trk, tc_trk, _ = _compile(trk, *targs)
        m = robot.m
        st = wrapjax.WrapState(
            out.lam.reshape(-1, m),
            out.n.reshape(-1, m),
            out.wrap_angle.reshape(-1, m),
            out.valid.reshape(-1, m),
        )
        Rf = R.reshape(-1, 3, 3)
        Rg = jnp.einsum("ij,tjk->tik", wrapjax.rot_x(jnp.asarray(POSE_GUESS_RAD, dtype)), Rf)
        pargs = (robot, out.length.reshape(-1, m), st, Rg)
        pfl = jax.jit(
            jax.vmap(
                lambda rob, L, s, g: wrapjax.pose_from_lengths(rob, L, s, g, transitions=False),
                in_axes=(None, 0, 0, 0),
            )
        )
        c_pfl, tc_pfl, _ = _compile(pfl, *pargs)
        runs = {
            "rollout": lambda c=c_roll, a=(robot, R, s0): _block(c(*a)),
            "track": lambda c=c_trk, a=targs: _block(c(*a)),
            "pose_from_lengths": lambda c=c_pfl, a=pargs: _block(c(*a)),
        }
        outs = {k: f() for k, f in runs.items()}  # warm-up
        best = dict.fromkeys(runs, math.inf)
        for _ in range(repeats):
            for k, f in runs.items():
                _, w, _ = _timed(f)
                best[k] = min(best[k], w)
        tout = outs["track"][1]
        est = outs["pose_from_lengths"]
        n = B * T
        rows.append(
            dict(
                dtype=name,
                B=B,
                T=T,
                poses=n,
                rounds=repeats,
                rollout_poses_per_s=n / best["rollout"],
                track_poses_per_s=n / best["track"],
                pose_from_lengths_poses_per_s=n / best["pose_from_lengths"],
                track_vs_rollout=best["rollout"] / best["track"],
                pose_from_lengths_vs_rollout=best["rollout"] / best["pose_from_lengths"],
                rollout_compile_s=tc_roll,
                track_compile_s=tc_trk,
                pose_from_lengths_compile_s=tc_pfl,
                track_converged=float(np.mean(np.asarray(tout.converged))),
                track_max_error_rad=bench_pose._rotation_error_rad(tout.R, R),
                pose_from_lengths_converged=float(np.mean(np.asarray(est.converged))),
                pose_from_lengths_max_error_rad=bench_pose._rotation_error_rad(est.R, Rf),
            )
        )
    return rows, None


# --------------------------------------------------------------------------- compile times


def _entry_points(robot, s0, dt, smoke):
    T = 50 if smoke else 1000
    R = jnp.asarray(random_rotations(1, T)[0], dt)
    eye = jnp.eye(3, dtype=dt)
    entries = {
        f"rollout (T={T})": (jax.jit(lambda R: wrapjax.rollout(robot, R, s0)), (R,)),
        f"rollout substeps=4 (T={T})": (
            jax.jit(lambda R: wrapjax.rollout(robot, R, s0, substeps=4)),
            (R,),
        ),
        f"vmap rollout (100 x {T})": (
            jax.jit(jax.vmap(lambda R: wrapjax.rollout(robot, R, s0))),
            (jnp.broadcast_to(R, (100,) + R.shape),),
        ),
        "step": (jax.jit(lambda R: wrapjax.step(robot, s0, R)), (eye,)),
        "pose_kinematics": (
            jax.jit(lambda R: wrapjax.pose_kinematics(robot, R, s0.lam, s0.w)),
            (eye,),
        ),
        "jacobian_autodiff": (
            jax.jit(lambda R: wrapjax.jacobian_autodiff(robot, R, s0.lam, s0.w)),
            (eye,),
        ),
        f"grad of rollout loss (T={T})": (
            jax.jit(jax.grad(_loss_fn(robot, s0), argnums=(0, 1, 2))),
            (*_robot_params(robot), R[None]),
        ),
    }
    if smoke:  # CI: the cheap ones only
        entries = {k: v for k, v in entries.items() if k.startswith(("rollout (", "step"))}
    return entries


def bench_compile(smoke=False):
    """Compile time (lower + compile, wall and CPU s) of each jitted public entry point."""
    rows = []
    for dt_name, dt in (("f32", jnp.float32), ("f64", jnp.float64))[: 1 if smoke else 2]:
        robot = wrapjax.paper_robot(dtype=dt)
        s0 = wrapjax.paper_initial_state(robot)
        for name, (fn, args) in _entry_points(robot, s0, dt, smoke).items():
            _, w, c = _compile(fn, *args)
            rows.append(dict(entry=name, dtype=dt_name, compile_s=w, compile_cpu_s=c))
    return rows


# --------------------------------------------------------------------------- workspace


def bench_workspace(smoke):
    try:
        import bench_workspace  # noqa: PLC0415
    except ImportError as exc:
        return [], f"benchmarks/bench_workspace.py not importable ({exc}); skipped"
    try:
        return list(bench_workspace.run(WORKSPACE_SIZES, smoke)), None
    except Exception as exc:  # noqa: BLE001
        return [], f"bench_workspace.run failed: {type(exc).__name__}: {exc}"


# --------------------------------------------------------------------------- report


def machine_info():
    cpu = cpu_model()
    vers = {
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jax.lib.__version__ if hasattr(jax.lib, "__version__") else None,
        "numpy": np.__version__,
        "wrapjax": wrapjax.__version__,
    }
    import mujoco  # noqa: PLC0415

    vers["mujoco"] = mujoco.__version__
    try:
        from importlib.metadata import version  # noqa: PLC0415

        vers["mujoco-mjx"] = version("mujoco-mjx")
        vers["jaxlib"] = version("jaxlib")
    except Exception:  # noqa: BLE001
        pass
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "versions": vers,
        # wrapjax's own XLA:CPU options are in here (wrapjax/_src/xla_flags.py).
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def ratios(results):
    """Per size: throughput of wrapjax over the peers, and grad / forward time."""
    by = {}
    for r in results:
        by.setdefault((r["B"], r["T"]), {})[r["name"]] = r
    out = []
    for (B, T), cs in by.items():

        def t(n, cs=cs):
            return cs[n]["wall_s"]["min"] if n in cs else None

        row = {"B": B, "T": T}
        for wj in ("wrapjax_f32", "wrapjax_f64"):
            for peer in ("mujoco_c_1t", "mujoco_c_2t", "mjx_f64", "numpy_f64"):
                if t(wj) and t(peer):
                    row[f"{peer}/{wj}"] = t(peer) / t(wj)
        for d in ("f32", "f64"):
            if t(f"grad_{d}") and t(f"loss_{d}"):
                row[f"grad/loss_{d}"] = t(f"grad_{d}") / t(f"loss_{d}")
            if t(f"grad_{d}") and t(f"wrapjax_{d}"):
                row[f"grad/rollout_{d}"] = t(f"grad_{d}") / t(f"wrapjax_{d}")
        out.append(row)
    return out


def _fmt(x, nd=3):
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{nd}g}"
    return str(x)


def write_markdown(path, doc):
    L = ["# wrapjax benchmarks", ""]
    mi = doc["machine"]
    L.append(
        f"Machine: {mi['cpu']} ({mi['cpu_count']} CPUs), {mi['platform']}, JAX backend "
        f"{mi['jax_backend']}. Versions: "
        + ", ".join(f"{k} {v}" for k, v in mi["versions"].items())
        + f". XLA_FLAGS: `{mi.get('xla_flags', '')}`."
    )
    L.append(
        f"Load average at start / end: {doc['loadavg_start']} / {doc['loadavg_end']}. "
        f"{doc['repeats']} interleaved rounds at each size (every case once per round, in turn: "
        "wrapjax, peers, wrapjax, ...; the rounds column says how many, half as many at 10^6 "
        "poses and more); throughput and ratios from the best (min) round of each case, times "
        "shown as min [median - max] of wall-clock time; compile time apart. "
        f"Command: `{doc['command']}`. Total {doc['total_s']:.0f} s."
    )
    L += [
        "",
        "## Throughput",
        "",
        "| case | dtype | B x T | rounds | run ms (min [median-max]) | cpu ms (median) | "
        "Mcable-poses/s | compile s | peak MB |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in doc["results"]:
        w = r["wall_s"]
        L.append(
            f"| {r['name']} | {r['dtype']} | {r['B']} x {r['T']} | {r['rounds']} | "
            f"{1e3 * w['min']:.2f} [{1e3 * w['median']:.2f}-{1e3 * w['max']:.2f}] | "
            f"{1e3 * r['cpu_s']['median']:.2f} | {r['cable_poses_per_s'] / 1e6:.3g} | "
            f"{_fmt(r['compile_s'])} | {_fmt(r['peak_mem_mb'])} |"
        )
    L += ["", "## Ratios (time of peer / time of wrapjax; grad / forward)", ""]
    keys = sorted({k for row in doc["ratios"] for k in row if k not in ("B", "T")})
    L += ["| B x T | " + " | ".join(keys) + " |", "| --- |" + " --- |" * len(keys)]
    for row in doc["ratios"]:
        L.append(
            f"| {row['B']} x {row['T']} | " + " | ".join(_fmt(row.get(k)) for k in keys) + " |"
        )
    L += ["", "## Checks", "", "| B x T | check | value |", "| --- | --- | --- |"]
    for c in doc["checks"]:
        for k, v in c.items():
            if k not in ("B", "T"):
                L.append(f"| {c['B']} x {c['T']} | {k} | {_fmt(v)} |")
    L += [
        "",
        "## Compile time of the jitted entry points",
        "",
        "| entry point | dtype | wall s | cpu s |",
        "| --- | --- | --- | --- |",
    ]
    for c in doc["compile"]:
        L.append(
            f"| {c['entry']} | {c['dtype']} | {c['compile_s']:.2f} | {c['compile_cpu_s']:.2f} |"
        )
    L += [
        "",
        "## Pose from lengths and tracking (issue 10)",
        "",
        "Poses/s (best of the interleaved rounds rollout, track, pose_from_lengths, ...), "
        "compile s apart; see `bench_pose` in run.py. Target: track / rollout >= 1/3.",
        "",
    ]
    if doc.get("pose"):
        L += [
            "| dtype | B x T | rounds | rollout poses/s | track poses/s | track / rollout | "
            "pose_from_lengths poses/s | pose_from_lengths / rollout | compile s (rollout, "
            "track, pose_from_lengths) | track converged, max error rad | pose_from_lengths "
            "converged, max error rad |",
            "|" + " --- |" * 11,
        ]
        for r in doc["pose"]:
            L.append(
                f"| {r['dtype']} | {r['B']} x {r['T']} | {r['rounds']} | "
                f"{r['rollout_poses_per_s']:.3g} | {r['track_poses_per_s']:.3g} | "
                f"{r['track_vs_rollout']:.3g} | {r['pose_from_lengths_poses_per_s']:.3g} | "
                f"{r['pose_from_lengths_vs_rollout']:.3g} | {r['rollout_compile_s']:.2f}, "
                f"{r['track_compile_s']:.2f}, {r['pose_from_lengths_compile_s']:.2f} | "
                f"{r['track_converged']:.3g}, {r['track_max_error_rad']:.2g} | "
                f"{r['pose_from_lengths_converged']:.3g}, "
                f"{r['pose_from_lengths_max_error_rad']:.2g} |"
            )
    L += ["", "## Workspace sweep", ""]
    if doc["workspace"]:
        keys = sorted({k for r in doc["workspace"] for k in r})
        L += ["| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys)]
        for r in doc["workspace"]:
            L.append("| " + " | ".join(_fmt(r.get(k)) for k in keys) + " |")
    L += [f"Skipped: {v}" for v in doc["skipped"].values()]
    L += [
        "",
        "Notes: MuJoCo's tendon wrap is memoryless (at most one turn, side given by a fixed "
        "sidesite), so its lengths agree with wrapjax only where the memoryless path is the "
        "history one (see the agreement check); the comparison is of the cost of the same "
        "work (lengths and Jacobians at every pose). Peak MB: XLA's memory analysis (arguments, "
        "outputs, temporaries) for the JAX cases, tracemalloc for NumPy, resident-set growth for "
        "MuJoCo (the JSON also has rss_peak_delta_mb, the resident-set growth during the timed "
        "runs, which the allocators' reuse makes a lower bound). wrapjax rows include the "
        "discrete wrap state (lam, n, w, valid), the leave points, directions and pitches as well.",
        "",
    ]
    path.write_text("\n".join(L))


def write_plot(path, results):
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    sizes = sorted({(r["B"], r["T"]) for r in results}, key=lambda s: (s[0] * s[1], s[0]))
    fig, ax = plt.subplots(figsize=(8, 5))
    for name in dict.fromkeys(r["name"] for r in results):
        pts = {(r["B"], r["T"]): r["cable_poses_per_s"] for r in results if r["name"] == name}
        xs = [i for i, s in enumerate(sizes) if s in pts]
        ax.plot(xs, [pts[sizes[i]] for i in xs], marker="o", label=name)
    ax.set_xticks(range(len(sizes)), [f"{B} x {T}" for B, T in sizes])
    ax.set_yscale("log")
    ax.set_xlabel("B trajectories x T samples")
    ax.set_ylabel("cable-poses / s (wall, best of rounds)")
    ax.set_title("wrapjax vs peers, paper robot (4 cables)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def default_out_dir(smoke: bool) -> Path:
    """Where results go without --out: the committed folder, or a fresh temporary one for a
    smoke run (its tiny sizes must never replace the recorded figures)."""
    if smoke:
        import tempfile

        return Path(tempfile.mkdtemp(prefix="wrapjax_bench_smoke_"))
    return HERE / "results"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--smoke", action="store_true", help="tiny sizes, for CI (< 60 s)")
    ap.add_argument(
        "--out",
        default=None,
        help="output folder (default: benchmarks/results; with --smoke a new temporary folder,"
        " so that a smoke run never overwrites the committed results)",
    )
    ap.add_argument("--repeats", type=int, default=None, help="timed runs per case and size")
    ap.add_argument("--sizes", default=None, help="e.g. 100x1000,1000x100 (default: all)")
    ap.add_argument("--skip", default="", help="comma list among mjx,compile,pose,workspace")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    out = default_out_dir(args.smoke) if args.out is None else Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sizes = SMOKE_SIZES if args.smoke else FULL_SIZES
    if args.sizes:
        sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    repeats = args.repeats or (2 if args.smoke else 9)
    skip = {k: f"{k} skipped (--skip)" for k in args.skip.split(",") if k}
    if args.smoke and "mjx" not in skip:
        skip["mjx"] = "mjx skipped in --smoke (its compile alone takes ~10 s)"
    if args.smoke and "pose" not in skip:
        skip["pose"] = "pose rows skipped in --smoke (compiling track and pose_from_lengths: ~20 s)"
    rss = _RssSampler()
    doc = {
        "machine": machine_info(),
        "command": " ".join(["python", "benchmarks/run.py", *(argv or sys.argv[1:])]),
        "smoke": args.smoke,
        "repeats": repeats,
        "loadavg_start": os.getloadavg(),
        "dtype_note": "wrapjax in float32 and float64; MuJoCo, MJX, NumPy in float64",
    }
    results, checks = [], []
    for B, T in sizes:
        t_size = time.perf_counter()
        reps = repeats if B * T < 10**6 else max(2, repeats // 2)
        print(f"[bench] {B} x {T} ...", flush=True)
        rows, check = bench_size(B, T, reps, args.smoke, skip, rss)
        results += rows
        checks.append({"B": B, "T": T, **check})
        print(f"  ({time.perf_counter() - t_size:.1f} s)", flush=True)
        for r in rows:
            print(
                f"  {r['name']:12s} {1e3 * r['wall_s']['median']:9.2f} ms  "
                f"{r['cable_poses_per_s'] / 1e6:8.3f} Mcable-poses/s",
                flush=True,
            )
    doc["results"] = results
    doc["checks"] = checks
    doc["ratios"] = ratios(results)
    t_c = time.perf_counter()
    doc["compile"] = [] if "compile" in skip else bench_compile(args.smoke)
    print(f"[bench] compile times ({time.perf_counter() - t_c:.1f} s)", flush=True)
    t_p = time.perf_counter()
    pose, why = ([], skip["pose"]) if "pose" in skip else bench_pose(args.smoke, repeats)
    if why:
        skip["pose"] = why
    doc["pose"] = pose
    print(f"[bench] pose rows ({time.perf_counter() - t_p:.1f} s)", flush=True)
    for r in pose:
        print(
            f"  {r['dtype']}: rollout {r['rollout_poses_per_s']:.3g}, track "
            f"{r['track_poses_per_s']:.3g} ({r['track_vs_rollout']:.3g} x), pose_from_lengths "
            f"{r['pose_from_lengths_poses_per_s']:.3g} poses/s",
            flush=True,
        )
    ws, why = ([], skip["workspace"]) if "workspace" in skip else bench_workspace(args.smoke)
    if why:
        skip["workspace"] = why
    doc["workspace"] = ws
    doc["skipped"] = skip
    doc["loadavg_end"] = os.getloadavg()
    doc["total_s"] = time.perf_counter() - t_start
    rss.close()
    (out / "results.json").write_text(json.dumps(doc, indent=1, default=_json_default))
    write_markdown(out / "results.md", doc)
    write_plot(out / "throughput.png", results)
    print(
        f"[bench] wrote {out}/results.json, results.md, throughput.png in {doc['total_s']:.1f} s",
        flush=True,
    )
    return 0


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return str(o)


if __name__ == "__main__":
    raise SystemExit(main())
