"""`wrapjax design ROBOT.toml`: gradient-based design of the anchor points (`wrapjax.design`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

_OBJECTIVES = ("closure", "closure-worst", "spread", "travel")


def add_parser(sub) -> None:
    """Registers the `design` sub-command."""
    p = sub.add_parser(
        "design",
        help="optimise base points and attachment heights with optax",
        description="Optimises a robot's base points P and attachment heights h for a target "
        "path of poses (a cone swept by the link axis) and reports the smooth objective and the "
        "exact wrench-closure fraction of the target before and after. --paper runs the "
        "documented default task on the paper robot (see wrapjax.design.paper_task).",
    )
    p.add_argument(
        "robot",
        nargs="?",
        help="robot TOML file (its lam / n or wrap_angle give the "
        "initial wrap directions and turns at the first pose)",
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
        "else 0.5%% of the largest |P|)",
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


def _objective(name: str, target):
    from wrapjax import design

    if name == "closure":
        return design.closure_objective(target)
    if name == "closure-worst":
        return design.closure_objective(target, reduce="softmin")
    if name == "spread":
        return design.tension_spread_objective(target)
    return design.winch_travel_objective(target)


def _travel(robot, target) -> float:
    import numpy as np

    from wrapjax._src.design.objectives import _target_rollout_jit

    out = _target_rollout_jit(robot, target)
    length = np.asarray(out.length, dtype=np.float64)
    return float(np.sum(length.max(axis=0) - length.min(axis=0)))


def run(args) -> int:
    """Runs the design; returns 0."""
    import jax.numpy as jnp
    import numpy as np
    import optax

    from wrapjax import design
    from wrapjax._src.io.robot_toml import load_initial, load_robot, save_robot

    dtype = jnp.float32 if args.float32 else None
    if args.paper == (args.robot is not None):
        raise ValueError("give a ROBOT.toml file or --paper (not both)")
    if args.paper:
        task = design.paper_task(dtype=dtype)
        robot, target, constraints = task.robot, task.target, task.constraints
        name = args.objective or "closure"
        objective = task.objective if name == "closure" else _objective(name, target)
        params = task.params
        steps = task.steps if args.steps is None else args.steps
        optimizer = task.optimizer if args.lr is None else optax.adam(args.lr)
        description = task.description
        lam0 = np.asarray(target.lam0)
        n0 = np.asarray(target.n0)
    else:
        robot = load_robot(args.robot, dtype=dtype)
        init = load_initial(args.robot)
        lam0 = np.asarray(init["lam"])
        if init["wrap_angle"] is not None:
            n0 = np.floor(np.asarray(init["wrap_angle"]) / (2 * np.pi)).astype(int)
        else:
            n0 = np.asarray(init["n"])
        target = design.cone_target(
            args.tilt, count=args.count, sweep_deg=args.sweep, lam0=lam0, n0=n0, spin=args.spin
        )
        name = args.objective or "closure"
        objective = _objective(name, target)
        params = tuple(s.strip() for s in args.params.split(",") if s.strip())
        P = np.asarray(robot.P, dtype=np.float64)
        scale = float(np.abs(P).max())
        if args.p_box is not None:
            lo, hi = np.array(args.p_box[:3]), np.array(args.p_box[3:])
        else:
            lo, hi = P.min(axis=0) - 0.15 * scale, P.max(axis=0) + 0.15 * scale
        if args.h_range is not None:
            h_lo, h_hi = args.h_range
        elif robot.L is not None:
            h_lo, h_hi = 0.0, float(np.asarray(robot.L))
        else:
            h_lo, h_hi = 0.0, 1.5 * float(np.asarray(robot.h).max())
        constraints = design.Constraints(P_lo=lo, P_hi=hi, h_lo=h_lo, h_hi=h_hi)
        steps = 150 if args.steps is None else args.steps
        optimizer = optax.adam(0.005 * scale if args.lr is None else args.lr)
        description = (
            f"{target.name} from lam0 = {lam0.tolist()}, n0 = {n0.tolist()}; "
            f"objective {name}; design variables {', '.join(params)}"
        )
    if steps < 0:
        raise ValueError(f"--steps: expected >= 0, got {steps}")

    new, hist = design.optimize(
        robot,
        objective,
        steps=steps,
        optimizer=optimizer,
        constraints=constraints,
        params=params,
        progress=not (args.no_progress or args.json),
    )
    result = design.compare(
        robot, new, objective, target, objective_values=(hist.objective[0], hist.objective[-1])
    )
    result = {"task": description, "objective_name": name, "steps": steps, **result}
    if name == "travel":
        result["winch_travel"] = {"before": _travel(robot, target), "after": _travel(new, target)}
    result["robot"] = {
        "P": np.asarray(new.P).tolist(),
        "h": np.asarray(new.h).tolist(),
        "rA": np.asarray(new.rA).tolist(),
        "a": float(np.asarray(new.a)),
    }
    if args.out:
        # The initial-state rule travels with the robot: directions and turns at the first pose.
        save_robot(new, args.out, lam=lam0, n=n0, name="design", units=None)
        result["out"] = str(Path(args.out))
    if args.json:
        json.dump(result, sys.stdout)
        sys.stdout.write("\n")
        return 0
    meas = result["measure"]
    print(f"Task: {description}")
    print(
        f"objective ({name}): before {result['objective'][0]:.6g}, "
        f"after {result['objective'][1]:.6g} ({steps} steps)"
    )
    print(
        f"wrench-closure fraction of the {meas['samples']} target poses: "
        f"before {meas['before']:.3f}, after {meas['after']:.3f}"
    )
    if "winch_travel" in result:
        wt = result["winch_travel"]
        print(f"total winch travel: before {wt['before']:.4g}, after {wt['after']:.4g}")
    print("optimised design:")
    P, h = np.asarray(new.P), np.asarray(new.h)
    for i in range(new.m):
        print(f"  cable {i + 1}: P = ({P[i, 0]:.3f}, {P[i, 1]:.3f}, {P[i, 2]:.3f}), h = {h[i]:.3f}")
    if args.out:
        print(f"wrote {args.out}")
    return 0
