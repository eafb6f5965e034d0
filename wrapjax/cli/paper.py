"""`wrapjax paper`: the paper's validation example, end to end."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def add_parser(sub) -> None:
    """Registers the `paper` sub-command."""
    p = sub.add_parser(
        "paper",
        help="run the paper's validation example (trajectory 1 or 2)",
        description="Rolls the paper's 4-cable robot from its Table 4 state along "
        "trajectory 1 (Rz, 0..540 deg) or 2 (Rz Ry(30 deg), 0..270 deg), prints "
        "the states and writes the plots.",
    )
    p.add_argument(
        "--trajectory",
        choices=("z", "tilted"),
        default="z",
        help="z: R = Rz(theta_z), 0..540 deg (default); tilted: Rz(theta_z) Ry(30 deg), 0..270 deg",
    )
    p.add_argument("--step-deg", type=float, default=0.5, help="sample spacing (default 0.5)")
    p.add_argument("--json", action="store_true", help="print the whole trajectory as JSON")
    p.add_argument("--out-dir", default="wrapjax_out", help="folder for the plots")
    p.add_argument("--no-plots", action="store_true", help="do not write plots")
    p.set_defaults(func=run)


def run(args) -> int:
    """Runs the example; returns 0."""
    import jax
    import numpy as np

    import wrapjax as wj
    from wrapjax._src.io.report import format_summary, rollout_to_json, summarize_rollout

    dtype = jax.numpy.float32 if args.float32 else None
    robot = wj.paper_robot(dtype=dtype)
    theta, R = wj.paper_trajectory(args.trajectory, step_deg=args.step_deg, dtype=dtype)
    state0 = wj.paper_initial_state(robot, None if args.trajectory == "z" else np.asarray(R[0]))
    _, out = jax.jit(wj.rollout)(robot, R, state0)
    files = []
    if not args.no_plots:
        from wrapjax._src.viz.rollout_plots import plot_configuration, plot_lengths

        outdir = Path(args.out_dir)
        outdir.mkdir(parents=True, exist_ok=True)
        name = "trajectory1" if args.trajectory == "z" else "trajectory2"
        f1 = outdir / f"paper_{name}_lengths.png"
        plot_lengths(theta, out, f1, title=f"Paper robot, {name}", unit=robot.units)
        f2 = outdir / f"paper_{name}_final.png"
        last = jax.tree_util.tree_map(lambda x: x[-1], out)
        plot_configuration(robot, R[-1], last, f2, title=f"theta_z = {theta[-1]:g} deg")
        files = [str(f1), str(f2)]
    if args.json:
        json.dump(rollout_to_json(theta, out), sys.stdout)
        sys.stdout.write("\n")
        for f in files:
            print(f"wrote {f}", file=sys.stderr)
        return 0
    label = (
        "trajectory 1: R = Rz(theta_z)"
        if args.trajectory == "z"
        else "trajectory 2: R = Rz(theta_z) Ry(30 deg)"
    )
    print(
        f"Paper robot (a = 1 cm, 4 cables), {label}, theta_z = 0..{theta[-1]:g} deg "
        f"in {args.step_deg:g} deg steps ({len(theta)} samples)"
    )
    print(format_summary(summarize_rollout(theta, out)))
    if not bool(np.all(np.asarray(out.valid))):
        print("warning: some samples are flagged invalid (see the valid column)")
    for f in files:
        print(f"wrote {f}")
    return 0
