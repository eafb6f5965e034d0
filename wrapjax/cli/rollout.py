"""`wrapjax rollout ROBOT.toml TRAJ.csv`: a rollout of any robot along any trajectory."""

from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path

import numpy as np


def add_parser(sub) -> None:
    """Registers the `rollout` sub-command."""
    p = sub.add_parser(
        "rollout",
        help="roll a robot file along a CSV trajectory",
        description="Reads a robot (TOML, with the initial lam and n or "
        "wrap_angle per cable) and a trajectory CSV of ZYX Euler angles in "
        "degrees (columns yaw, pitch, roll: R = Rz(yaw) Ry(pitch) Rx(roll); "
        "one sample a row; an optional header row), and writes the kinematics.",
    )
    p.add_argument("robot", help="robot TOML file")
    p.add_argument("trajectory", help="CSV of ZYX Euler angles in degrees")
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
    p.add_argument("--out-dir", default="wrapjax_out", help="folder for the plots")
    p.add_argument("--no-plots", action="store_true", help="do not write plots")
    p.set_defaults(func=run)


def read_euler_csv(path: str | Path) -> np.ndarray:
    """Reads a (T, 3) array of ZYX Euler angles in degrees; raises ValueError naming the row."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such trajectory file")
    rows = []
    with path.open(newline="") as f:
        for k, row in enumerate(csv.reader(f)):
            cells = [c.strip() for c in row if c.strip() != ""]
            if not cells or cells[0].startswith("#"):
                continue
            try:
                vals = [float(c) for c in cells]
            except ValueError:
                if not rows and k == 0:
                    continue  # header row
                raise ValueError(f"{path}: row {k + 1}: not numbers: {row}") from None
            if len(vals) != 3:
                raise ValueError(
                    f"{path}: row {k + 1}: expected 3 angles (yaw, pitch, roll "
                    f"in deg), got {len(vals)}"
                )
            rows.append(vals)
    if not rows:
        raise ValueError(f"{path}: no samples")
    arr = np.asarray(rows)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{path}: non-finite angle")
    return arr


def run(args) -> int:
    """Runs the rollout; returns 0."""
    import jax

    import wrapjax as wj
    from wrapjax._src.io.report import rollout_to_json

    dtype = jax.numpy.float32 if args.float32 else None
    robot = wj.load_robot(args.robot, dtype=dtype)
    spec = wj.load_initial(args.robot)
    angles = read_euler_csv(args.trajectory)
    R = np.asarray(wj.euler_zyx_deg(angles))
    state0 = wj.initial_state(robot, R[0], spec["lam"], spec["n"], wrap_angle=spec["wrap_angle"])
    _, out = wj.rollout(
        robot, jax.numpy.asarray(R, dtype=robot.P.dtype), state0, substeps=args.substeps
    )
    x = np.arange(len(angles))
    if not args.no_plots:
        from wrapjax._src.viz.rollout_plots import plot_configuration, plot_lengths

        outdir = Path(args.out_dir)
        outdir.mkdir(parents=True, exist_ok=True)
        stem = Path(args.trajectory).stem
        plot_lengths(
            x,
            out,
            outdir / f"{stem}_lengths.png",
            xlabel="sample",
            title=f"{Path(args.robot).name} along {stem}",
        )
        last = jax.tree_util.tree_map(lambda v: v[-1], out)
        plot_configuration(
            robot,
            R[-1],
            last,
            outdir / f"{stem}_final.png",
            title=f"last sample ({len(angles) - 1})",
        )
        print(
            f"wrote {outdir / (stem + '_lengths.png')} and {outdir / (stem + '_final.png')}",
            file=sys.stderr,
        )
    if args.format == "json":
        doc = rollout_to_json(x, out, xname="sample")
        doc["euler_zyx_deg"] = angles.tolist()
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
        return 0
    buf = io.StringIO()
    wr = csv.writer(buf)
    m = robot.m
    fields = ("length", "wrap_angle", "lam", "n", "valid")
    wr.writerow(
        ["sample", "yaw_deg", "pitch_deg", "roll_deg"]
        + [f"{f}_{i + 1}" for i in range(m) for f in fields]
    )
    cols = [np.asarray(getattr(out, f)) for f in fields]
    for t in range(len(angles)):
        row = [t, *angles[t].tolist()]
        for i in range(m):
            row += [c[t, i].item() if c.dtype != bool else int(c[t, i]) for c in cols]
        wr.writerow(row)
    sys.stdout.write(buf.getvalue())
    return 0
