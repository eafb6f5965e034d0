"""`wrapjax design ROBOT.toml`: gradient-based design of the anchor points (`wrapjax.design`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

# The objective names of wrapjax.design.OBJECTIVES (kept here so --help needs no JAX).
_OBJECTIVES = ("closure", "closure-worst", "spread", "travel")


def add_parser(sub) -> None:
    """Registers the `design` sub-command."""
    p = sub.add_parser(
        "design",
        help="optimise base points and attachment heights with optax",
        description="Optimises a robot's base points P and attachment heights h for a target "
        "path of poses (a cone swept by the link axis) and reports the smooth objective and the "
        "exact measure (wrench-closure fraction of the target; winch travel for --objective "
        "travel) before (the robot as given) and after (the best iterate by that measure, not "
        "the last one). --paper runs the documented default task on the paper robot (see "
        "wrapjax.design.paper_task); otherwise wrapjax.design.design_task.",
    )
    p.add_argument(
        "robot",
        nargs="?",
        help="robot TOML file (its lam / n or wrap_angle give the "
        "initial wrap directions and turns at the first pose; all lam = 0, the default, "
        "means free where the straight cable clears the link, else wrapped the short way)",
    )
    p.add_argument(
        "--paper", action="store_true", help="the default task on the paper robot (no ROBOT needed)"
    )
    p.add_argument(
        "--objective",
        choices=_OBJECTIVES,
        default=None,
        help="closure: smooth hinge on the wrench-closure margin (default); "
        "closure-worst: soft minimum of the margin; spread: tension spread; "
        "travel: winch travel (length range)",
    )
    p.add_argument("--steps", type=int, default=None, help="optimiser steps (default 150)")
    p.add_argument(
        "--lr",
        type=float,
        default=None,
        help="adam learning rate, length unit per step (default 0.2 with --paper, "
        "else 0.5%% of the largest |P|, wrapjax.design.default_learning_rate)",
    )
    p.add_argument("--tilt", type=float, default=45.0, help="cone half-angle, deg (default 45)")
    p.add_argument("--count", type=int, default=121, help="samples of the target (default 121)")
    p.add_argument("--sweep", type=float, default=360.0, help="swept angle, deg (default 360)")
    p.add_argument(
        "--spin",
        action="store_true",
        help="R = Rz(psi) Ry(tilt) (the link spins) instead of Rz(psi) Ry(tilt) Rz(-psi)",
    )
    p.add_argument(
        "--params",
        default="P,h",
        help="comma-separated design variables among a, P, rA, h (default P,h)",
    )
    p.add_argument(
        "--p-box",
        type=float,
        nargs=6,
        metavar=("XLO", "YLO", "ZLO", "XHI", "YHI", "ZHI"),
        default=None,
        help="box of the base points (default: their bounding box grown by 15%% of "
        "the largest |P| per side)",
    )
    p.add_argument(
        "--h-range",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        default=None,
        help="range of the heights (default [0, L], or [0, 1.5 max h] without L)",
    )
    p.add_argument("--out", default=None, help="write the optimised robot here (TOML)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    """Parses the arguments into a `wrapjax.design` task, runs it and prints it; returns 0."""
    import warnings

    import jax.numpy as jnp
    import numpy as np

    from wrapjax import design
    from wrapjax._src.io.robot_toml import load_initial, load_robot, save_robot

    dtype = jnp.float32 if args.float32 else None
    if args.paper == (args.robot is not None):
        raise ValueError("give a ROBOT.toml file or --paper (not both)")
    if args.h_range is not None and args.h_range[0] > args.h_range[1]:
        raise ValueError(
            f"--h-range: LO = {args.h_range[0]:g} > HI = {args.h_range[1]:g} (a reversed range)"
        )
    if args.p_box is not None:
        for j, axis in enumerate("XYZ"):
            if args.p_box[j] > args.p_box[3 + j]:
                raise ValueError(
                    f"--p-box: {axis}LO = {args.p_box[j]:g} > {axis}HI = {args.p_box[3 + j]:g} "
                    "(an empty box)"
                )
    objective = args.objective or "closure"
    steps = 150 if args.steps is None else args.steps
    if steps < 0:
        raise ValueError(f"--steps: expected >= 0, got {steps}")
    if args.paper:
        kw = {} if args.lr is None else {"learning_rate": args.lr}
        task = design.paper_task(steps, dtype=dtype, objective=objective, **kw)
    else:
        robot = load_robot(args.robot, dtype=dtype)
        init = load_initial(args.robot)
        lam0 = np.asarray(init["lam"])
        if init["wrap_angle"] is not None:
            n0 = np.floor(np.asarray(init["wrap_angle"]) / (2 * np.pi)).astype(int)
        else:
            n0 = np.asarray(init["n"])
        task = design.design_task(
            robot,
            lam0=lam0,
            n0=n0,
            tilt_deg=args.tilt,
            count=args.count,
            sweep_deg=args.sweep,
            spin=args.spin,
            objective=objective,
            params=[s.strip() for s in args.params.split(",") if s.strip()],
            steps=steps,
            learning_rate=args.lr,
            P_box=None if args.p_box is None else (args.p_box[:3], args.p_box[3:]),
            h_range=args.h_range,
        )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = design.run_task(task, progress=not (args.no_progress or args.json))
    notes = [str(w.message).removeprefix("optimize: ") for w in caught]
    for w in caught:  # passed on to the caller's filters (e.g. shown on stderr)
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    result = dict(res.report)
    new = res.robot
    if args.out:
        # The initial-state rule travels with the robot: directions and turns at the first pose.
        lam_out, n_out = task.target.rule(new)
        save_robot(new, args.out, lam=lam_out, n=n_out)
        result["out"] = str(Path(args.out))
    if notes:
        result["notes"] = notes
    if args.json:
        json.dump(result, sys.stdout)
        sys.stdout.write("\n")
        return 0
    meas = result["measure"]
    print(f"Task: {task.description}")
    print(
        f"objective ({objective}): before {result['objective'][0]:.6g}, "
        f"after {result['objective'][1]:.6g} (best of {steps} steps: step {result['best_step']})"
    )
    label = (
        f"wrench-closure fraction of the {meas['samples']} target poses"
        if meas["name"] == "wrench_closure_fraction"
        else f"{meas['name'].replace('_', ' ')} over the {meas['samples']} target poses"
    )
    fmt = ".3f" if meas["name"] == "wrench_closure_fraction" else ".4g"
    print(f"{label}: before {meas['before']:{fmt}}, after {meas['after']:{fmt}}")
    if "wrench_closure_fraction" in result:
        wc = result["wrench_closure_fraction"]
        print(
            f"wrench-closure fraction of the {meas['samples']} target poses: "
            f"before {wc['before']:.3f}, after {wc['after']:.3f}"
        )
    fin = result["final_iterate"]
    if result["final_worse_than_start"]:
        fm = "" if fin["measure"] is None else f", {meas['name']} {fin['measure']:.4g}"
        print(
            f"note: the final iterate (step {fin['step']}{fm}) is worse than the start; "
            f"the design below is the best iterate (step {result['best_step']})"
        )
    if result["improved"]:
        print(f"optimised design (best iterate, step {result['best_step']}):")
    else:
        print("no iterate improved on the start; the design below is the start:")
    P, h = np.asarray(new.P), np.asarray(new.h)
    for i in range(new.m):
        print(f"  cable {i + 1}: P = ({P[i, 0]:.4g}, {P[i, 1]:.4g}, {P[i, 2]:.4g}), h = {h[i]:.4g}")
    if args.out:
        print(f"wrote {args.out}")
    return 0
