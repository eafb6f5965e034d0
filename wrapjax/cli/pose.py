"""`wrapjax pose ROBOT.toml LENGTHS.csv`: the link's pose from measured cable lengths.

Reads a robot file (with the wrap state at the first pose) and a CSV of cable lengths, one
sample a row and one column per cable, and tracks the pose with `wrapjax.track` (warm start
from the previous sample, the wrap state carried as in `rollout`). A file written by
`wrapjax rollout` works as it is: its `length_1 .. length_m` columns are used.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def add_parser(sub) -> None:
    """Registers the `pose` sub-command."""
    p = sub.add_parser(
        "pose",
        help="estimate the link's pose from measured cable lengths",
        description="Reads a robot (TOML, with the initial lam and n or wrap_angle per cable) "
        "and a CSV of measured cable lengths (one sample a row; with a header line the columns "
        "length_1 .. length_m are used, as written by `wrapjax rollout`; without one, exactly "
        "one column per cable), and tracks the pose. Output columns: sample, yaw_deg, "
        "pitch_deg, roll_deg (ZYX Euler angles, R = Rz(yaw) Ry(pitch) Rx(roll), unwrapped "
        "along the samples), residual (RMS length error), converged (0/1), iterations, "
        "condition (of the length Jacobian), then per cable i = 1..m: lam_i, n_i, "
        "wrap_angle_i (rad), valid_i (0/1).",
    )
    p.add_argument("robot", help="robot TOML file")
    p.add_argument("lengths", help="lengths CSV (see above)")
    p.add_argument(
        "--format", choices=("csv", "json"), default="csv", help="output format (default csv)"
    )
    p.add_argument(
        "--json", action="store_const", const="json", dest="format", help="same as --format json"
    )
    p.add_argument(
        "--initial-euler-deg",
        default=None,
        metavar="YAW,PITCH,ROLL",
        help="the pose at which the robot file's wrap state holds (default: identity)",
    )
    p.add_argument(
        "--identify",
        action="store_true",
        help="ignore the file's wrap state: identify the state and pose from the first sample",
    )
    p.add_argument(
        "--length-std", type=float, default=None, help="length noise (std), for the tolerance"
    )
    p.add_argument("--quiet", action="store_true", help="no notes on stderr")
    p.add_argument("--out-dir", default="wrapjax_out", help="folder for the plot")
    p.add_argument("--no-plots", action="store_true", help="do not write the plot")
    p.set_defaults(func=run)


def read_lengths(path: str | Path, m: int) -> np.ndarray:
    """(T, m) lengths from a CSV file; errors name the file, line and column."""
    path = Path(path)
    text = path.read_text(encoding="utf-8-sig")
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines()) if ln.strip()]
    if not lines:
        raise ValueError(f"{path}: no samples")
    first = [c.strip() for c in lines[0][1].split(",")]

    def _is_num(tok: str) -> bool:
        try:
            float(tok)
            return True
        except ValueError:
            return False

    header = not all(_is_num(t) for t in first)
    if header:
        names = [t.lower() for t in first]
        want = [f"length_{i + 1}" for i in range(m)]
        if all(w in names for w in want):
            cols = [names.index(w) for w in want]
        elif len(names) == m:
            cols = list(range(m))
        else:
            raise ValueError(
                f"{path}: line {lines[0][0]}: expected columns length_1 .. length_{m} "
                f"(or exactly {m} columns, one per cable), got {', '.join(first)}"
            )
        body = lines[1:]
    else:
        if len(first) != m:
            raise ValueError(
                f"{path}: line {lines[0][0]}: the robot has {m} cables (one column each), "
                f"got {len(first)} columns"
            )
        cols = list(range(m))
        body = lines
    if not body:
        raise ValueError(f"{path}: no samples after the header")
    out = np.empty((len(body), m))
    for r, (lineno, ln) in enumerate(body):
        cells = [c.strip() for c in ln.split(",")]
        for j, c in enumerate(cols):
            if c >= len(cells):
                raise ValueError(f"{path}: line {lineno}: missing column {c + 1}")
            try:
                v = float(cells[c])
            except ValueError:
                raise ValueError(
                    f"{path}: line {lineno}, column {c + 1} (cable {j + 1}): not a number: "
                    f"{cells[c]!r}"
                ) from None
            if not np.isfinite(v) or v <= 0:
                raise ValueError(
                    f"{path}: line {lineno}, column {c + 1} (cable {j + 1}): a length must be "
                    f"finite and > 0, got {cells[c]}"
                )
            out[r, j] = v
    return out


def euler_zyx_deg_from_matrix(R: np.ndarray) -> np.ndarray:
    """(T, 3) ZYX Euler angles (yaw, pitch, roll), degrees, unwrapped along the samples."""
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    pitch = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    return np.rad2deg(np.stack([np.unwrap(yaw), pitch, np.unwrap(roll)], axis=1))


def run(args) -> int:
    """Runs the estimator; returns 0."""
    import jax

    import wrapjax as wj
    from wrapjax._src import pose
    from wrapjax._src.io.report import format_csv_rows, write_json_columns

    dtype = jax.numpy.float32 if args.float32 else None
    robot = wj.load_robot(args.robot, dtype=dtype)
    m = robot.m
    L = read_lengths(args.lengths, m)
    R0 = np.eye(3)
    if args.initial_euler_deg is not None:
        try:
            ang = [float(v) for v in args.initial_euler_deg.split(",")]
        except ValueError:
            ang = []
        if len(ang) != 3:
            raise ValueError(
                f"--initial-euler-deg: expected YAW,PITCH,ROLL in degrees, got "
                f"{args.initial_euler_deg!r}"
            )
        R0 = np.asarray(wj.euler_zyx_deg(np.asarray(ang, dtype=np.float64)))
    if args.identify:
        res = pose.identify_state(robot, L[0], length_std=args.length_std)
        if not res.candidates:
            raise ValueError(f"{args.lengths}: first sample: {res.statement}")
        fits = [c for c in res.candidates if c.fits] or list(res.candidates[:1])

        def start(c):
            R_c = jax.numpy.asarray(c.R, robot.P.dtype)
            st = pose._branch_state(robot, R_c, c.lam.astype(np.int32), c.n.astype(np.int32))
            return R_c, wj.WrapState(*(np.asarray(v) for v in st))

        # Candidates the first sample cannot tell apart: the motion over the next samples
        # does (each is tracked over the first few; the one that keeps fitting is kept).
        k = min(len(L), 20)
        head = jax.numpy.asarray(L[:k], robot.P.dtype)
        track_head = jax.jit(pose.track)
        worst = []
        for c in fits:
            R_c, st_c = start(c)
            worst.append(float(np.max(track_head(robot, head, st_c, R_c)[1].residual)))
        best = fits[int(np.argmin(worst))]
        if not args.quiet:
            print(f"wrapjax pose: first sample: {res.statement}", file=sys.stderr)
            if len(fits) > 1:
                print(
                    f"wrapjax pose: kept lam = {best.lam.tolist()}, n = {best.n.tolist()}: the "
                    f"largest RMS error over samples 0..{k - 1} is {min(worst):.3g} for it and "
                    f"at least {sorted(worst)[1]:.3g} for the other candidates",
                    file=sys.stderr,
                )
        R0, state0 = start(best)
    else:
        state0 = wj.load(args.robot, R0, dtype=dtype).state
    _, out = jax.jit(pose.track)(
        robot, jax.numpy.asarray(L, robot.P.dtype), state0, R0, length_std=args.length_std
    )
    out = jax.tree_util.tree_map(np.asarray, out)
    T = len(L)
    ang = euler_zyx_deg_from_matrix(out.R.astype(np.float64))
    sample = np.arange(T)
    if args.format == "json":
        cables = [
            {
                "cable": i + 1,
                "lam": out.lam[:, i],
                "n": out.n[:, i],
                "wrap_angle": out.wrap_angle[:, i],
                "valid": out.valid[:, i],
            }
            for i in range(m)
        ]
        cond = np.where(np.isfinite(out.condition), out.condition, -1.0)
        doc = {
            "sample": sample,
            "euler_zyx_deg": ang,
            "residual": out.residual,
            "converged": out.converged,
            "iterations": out.iterations,
            "condition": cond,
            "cables": cables,
        }
        if getattr(robot, "units", None) is not None:
            doc["units"] = robot.units
        write_json_columns(sys.stdout, doc)
        sys.stdout.write("\n")
    else:
        names = ["sample", "yaw_deg", "pitch_deg", "roll_deg", "residual", "converged"]
        names += ["iterations", "condition"]
        cols = [sample, ang[:, 0], ang[:, 1], ang[:, 2], out.residual]
        cols += [out.converged.astype(int), out.iterations, out.condition]
        for i in range(m):
            names += [f"lam_{i + 1}", f"n_{i + 1}", f"wrap_angle_{i + 1}", f"valid_{i + 1}"]
            cols += [out.lam[:, i], out.n[:, i], out.wrap_angle[:, i], out.valid[:, i].astype(int)]
        sys.stdout.write(",".join(names) + "\n")
        sys.stdout.write(format_csv_rows(cols))
    sys.stdout.flush()
    if not args.quiet and not out.converged.all():
        bad = np.nonzero(~out.converged)[0]
        print(
            f"wrapjax pose: {bad.size} of {T} samples did not converge (first: sample {bad[0]})",
            file=sys.stderr,
        )
    if not args.no_plots:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        outdir = Path(args.out_dir)
        outdir.mkdir(parents=True, exist_ok=True)
        fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
        for j, name in enumerate(("yaw", "pitch", "roll")):
            ax1.plot(sample, ang[:, j], label=name)
        ax1.set_ylabel("angle (deg)")
        ax1.legend(loc="best")
        ax2.semilogy(sample, np.maximum(out.residual, 1e-300))
        ax2.set_ylabel(f"RMS length error ({getattr(robot, 'units', None) or 'length unit'})")
        ax2.set_xlabel("sample")
        fig.suptitle(f"{Path(args.robot).name}: pose from {Path(args.lengths).name}")
        fig.tight_layout()
        target = outdir / f"{Path(args.lengths).stem}_pose.png"
        fig.savefig(target, dpi=100)
        plt.close(fig)
        if not args.quiet:
            print(f"wrote {target}", file=sys.stderr)
    return 0
