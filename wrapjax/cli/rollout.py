"""`wrapjax rollout ROBOT.toml TRAJ.csv`: a rollout of any robot along any trajectory.

The rollout is jitted and run in fixed-size chunks (one compilation, bounded memory, a
progress bar on stderr when it is a terminal); the wrap state is carried from chunk to chunk
so that the numbers are those of one `wrapjax.rollout` over the whole trajectory. CSV output
is streamed chunk by chunk; JSON is written column by column.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

DEFAULT_CHUNK = 65536
_PLOT_POINTS = 100_000  # longer trajectories are plotted at every k-th sample
_JITTED = None


def add_parser(sub) -> None:
    """Registers the `rollout` sub-command."""
    p = sub.add_parser(
        "rollout",
        help="roll a robot file along a CSV trajectory",
        description="Reads a robot (TOML, with the initial lam and n or wrap_angle per "
        "cable) and a trajectory CSV, one sample a row, and writes the kinematics. "
        "Trajectory columns, named in an optional header line (any order, any case): "
        "yaw, pitch, roll (ZYX Euler angles in degrees, R = Rz(yaw) Ry(pitch) Rx(roll); "
        "also yaw_deg or yaw_rad ...), or qw, qx, qy, qz (a quaternion), or r11 .. r33 (a "
        "row-major rotation matrix), and optionally time (or t). Without a header: yaw, "
        "pitch, roll by position. Output columns: sample, [time], the orientation, then per "
        "cable i = 1..m: length_i, wrap_angle_i (rad), lam_i, n_i, valid_i (0/1) and with "
        "--pitch pitch_i, with --leave-point leave_x_i, leave_y_i, leave_z_i (world frame), "
        "with --jacobian jacobian_x_i, jacobian_y_i, jacobian_z_i (d length_i / d omega, "
        "omega the world-frame angular velocity of the link).",
    )
    p.add_argument("robot", help="robot TOML file")
    p.add_argument("trajectory", help="trajectory CSV (see above)")
    p.add_argument(
        "--format",
        choices=("csv", "json"),
        default="csv",
        help="output format on stdout (default csv)",
    )
    p.add_argument(
        "--json", action="store_const", const="json", dest="format", help="same as --format json"
    )
    p.add_argument(
        "--substeps",
        type=int,
        default=1,
        help="sub-steps per interval for the branch choice (default 1)",
    )
    p.add_argument(
        "--jacobian", action="store_true", help="add jacobian_{x,y,z}_i (d length_i / d omega)"
    )
    p.add_argument(
        "--leave-point", action="store_true", help="add leave_{x,y,z}_i (B_i, world frame)"
    )
    p.add_argument("--pitch", action="store_true", help="add pitch_i (helix rise per rad of wrap)")
    p.add_argument(
        "--chunk-size",
        type=int,
        default=DEFAULT_CHUNK,
        help=f"samples per compiled chunk (default {DEFAULT_CHUNK})",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar or notes on stderr")
    p.add_argument("--out-dir", default="wrapjax_out", help="folder for the plots")
    p.add_argument("--no-plots", action="store_true", help="do not write plots")
    p.set_defaults(func=run)


def rollout_chunks(robot, R: np.ndarray, state0, *, substeps: int = 1, chunk: int = DEFAULT_CHUNK):
    """Yields `(start, out)` for consecutive pieces of one rollout along `R`.

    Every call of the jitted `wrapjax.rollout` gets `chunk + 1` rotations (the last piece is
    padded by repeating the last rotation, so there is one compilation). Each piece after the
    first starts one sample early, at the previous piece's last sample, from the state after
    that sample: re-evaluating a sample from its own state leaves the state unchanged, and so
    the step into the piece's first new sample is certified and sub-stepped exactly as in one
    rollout over the whole trajectory.

    Args:
        robot: the robot.
        R: (T, 3, 3) link-to-world rotations (concrete).
        state0: wrap state at `R[0]`.
        substeps: see `wrapjax.rollout`.
        chunk: samples per piece (>= 1).

    Yields:
        `(start, out)`: `out` a `RolloutOutput` of NumPy arrays for samples `start ..
        start + len(out.length) - 1`.
    """
    import jax

    import wrapjax as wj

    if not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"--chunk-size: expected an integer >= 1, got {chunk!r}")
    T = len(R)
    global _JITTED
    if _JITTED is None:  # one jitted function per process: its compilations are reused
        _JITTED = jax.jit(wj.rollout, static_argnames=("substeps",))
    f = _JITTED
    dtype = robot.P.dtype
    if T <= chunk + 1:
        _, out = f(robot, jax.numpy.asarray(R, dtype), state0, substeps=substeps)
        yield 0, jax.tree_util.tree_map(np.asarray, out)
        return

    def done(p):
        start, skip, real, out = p
        return start, jax.tree_util.tree_map(lambda v: np.asarray(v)[skip:real], out)

    state = state0
    pending = None
    start, lo = 0, 0  # first new sample; first sample given to the rollout
    while start < T:
        piece = R[lo : lo + chunk + 1]
        real = len(piece)
        if real < chunk + 1:
            piece = np.concatenate([piece, np.repeat(piece[-1:], chunk + 1 - real, axis=0)])
        # Dispatched asynchronously: the next piece computes while the caller writes this one.
        state, out = f(robot, jax.numpy.asarray(piece, dtype), state, substeps=substeps)
        if pending is not None:
            yield done(pending)
        pending = (start, start - lo, real, out)
        start = lo + real
        lo = start - 1
    yield done(pending)


def _orientation_columns(traj) -> tuple[list[str], np.ndarray, str]:
    """(names, (T, k) values, JSON key) of the orientation as echoed in the output."""
    if traj.kind == "euler_zyx_deg":
        return ["yaw_deg", "pitch_deg", "roll_deg"], traj.values, "euler_zyx_deg"
    if traj.kind == "quaternion_wxyz":
        return ["qw", "qx", "qy", "qz"], traj.values, "quaternion_wxyz"
    names = [f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
    return names, traj.values, "matrix_row_major"


def run(args) -> int:
    """Runs the rollout; returns 0."""
    import jax
    from tqdm.auto import tqdm

    import wrapjax as wj
    from wrapjax._src.io.report import (
        CABLE_FIELDS,
        cable_columns,
        format_csv_rows,
        write_json_columns,
    )
    from wrapjax._src.io.trajectory_csv import load_trajectory
    from wrapjax._src.rotations import validate_rotations

    if not isinstance(args.chunk_size, int) or args.chunk_size < 1:
        raise ValueError(f"--chunk-size: expected an integer >= 1, got {args.chunk_size!r}")
    if args.substeps < 1:
        raise ValueError(f"--substeps: expected an integer >= 1, got {args.substeps}")
    dtype = jax.numpy.float32 if args.float32 else None
    traj = load_trajectory(args.trajectory)
    R = traj.R
    validate_rotations(R, name=f"{traj.path}: rotations")
    # The file's state holds at the first sample; errors name the file, cable and key.
    robot, state0 = wj.load(args.robot, R0=R[0], dtype=dtype)[:2]
    if traj.header_line and not args.quiet:
        print(
            f"wrapjax rollout: {traj.path}: first line read as a header: {', '.join(traj.columns)}",
            file=sys.stderr,
        )
    extras = tuple(
        f for f, on in (("pitch", args.pitch), ("leave_point", args.leave_point),
                        ("jacobian", args.jacobian)) if on
    )  # fmt: skip
    units = getattr(robot, "units", None)
    T, m = len(R), robot.m
    orient_names, orient, orient_key = _orientation_columns(traj)
    x = np.arange(T)
    show = not args.quiet and sys.stderr.isatty()
    plots = not args.no_plots
    stride = max(1, math.ceil(T / _PLOT_POINTS))
    keep_json = args.format == "json"
    fields = (*CABLE_FIELDS, *extras)
    full = {}  # field -> (T, m) or (T, m, 3) arrays (JSON), filled chunk by chunk
    plot_keep = {"length": [], "lam": [], "valid": []}
    last = None
    out_stream = sys.stdout
    bar = tqdm(total=T, unit="sample", desc="rollout", file=sys.stderr, disable=not show)
    try:
        for start, out in rollout_chunks(
            robot, R, state0, substeps=args.substeps, chunk=args.chunk_size
        ):
            k = len(out.length)
            if keep_json:
                for f in fields:
                    v = getattr(out, f)
                    if f not in full:
                        full[f] = np.empty((T, *v.shape[1:]), v.dtype)
                    full[f][start : start + k] = v
            else:
                names, cols = cable_columns(out, extras)
                lead = [x[start : start + k]]
                if traj.time is not None:
                    lead.append(traj.time[start : start + k])
                lead += [orient[start : start + k, j] for j in range(orient.shape[1])]
                if start == 0:
                    head = ["sample"] + (["time"] if traj.time is not None else [])
                    out_stream.write(",".join(head + orient_names + names) + "\n")
                out_stream.write(format_csv_rows(lead + cols))
            if plots:
                first = (-start) % stride
                for f in plot_keep:
                    plot_keep[f].append(np.asarray(getattr(out, f))[first::stride])
            last = out
            bar.update(k)
    finally:
        bar.close()
    if keep_json:
        cables = []
        for i in range(m):
            c = {"cable": i + 1}
            for f in fields:
                c[f] = full[f][:, i]
            cables.append(c)
        doc = {"sample": x}
        if traj.time is not None:
            doc["time"] = traj.time
        doc["cables"] = cables
        doc[orient_key] = orient
        if units is not None:
            doc["units"] = units
        write_json_columns(out_stream, doc)
        out_stream.write("\n")
    out_stream.flush()
    if plots:
        from wrapjax._src.viz.rollout_plots import plot_configuration, plot_lengths

        outdir = Path(args.out_dir)
        outdir.mkdir(parents=True, exist_ok=True)
        stem = Path(args.trajectory).stem
        fields_all = wj.RolloutOutput._fields
        sub = wj.RolloutOutput(
            *(np.concatenate(plot_keep[f]) if f in plot_keep else None for f in fields_all)
        )
        xs = traj.time if traj.time is not None else x
        plot_lengths(
            xs[::stride],
            sub,
            outdir / f"{stem}_lengths.png",
            xlabel="time" if traj.time is not None else "sample",
            title=f"{Path(args.robot).name} along {stem}",
            unit=units or "length unit",
        )
        last_t = jax.tree_util.tree_map(lambda v: v[-1], last)
        plot_configuration(
            robot, R[-1], last_t, outdir / f"{stem}_final.png", title=f"last sample ({T - 1})"
        )
        if not args.quiet:
            print(
                f"wrote {outdir / (stem + '_lengths.png')} and {outdir / (stem + '_final.png')}",
                file=sys.stderr,
            )
    return 0
