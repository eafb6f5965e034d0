"""`wrapjax workspace ROBOT.toml | --paper`: workspace maps and their volume fractions."""

from __future__ import annotations

import json

import numpy as np

_DEFAULTS = {
    "tilt": ("-180:180:37", "0:60:13", "-90:90:7"),
    "zyx": ("-180:180:37", "-60:60:13", "-60:60:7"),
}


def _range(text: str, name: str) -> np.ndarray:
    """Parses 'START:STOP:NUM' (inclusive linspace) or a single value or 'a,b,c'."""
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ValueError
            start, stop, num = float(parts[0]), float(parts[1]), int(parts[2])
            if num < 1:
                raise ValueError
            return np.linspace(start, stop, num)
        return np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise ValueError(
            f"--{name}: expected START:STOP:NUM (NUM >= 1), a value or a comma list, got {text!r}"
        ) from None


def add_parser(sub) -> None:
    """Registers the `workspace` sub-command."""
    p = sub.add_parser(
        "workspace",
        help="conventional / wrapping-allowed / recovered orientation workspace",
        description="Sweeps an orientation grid and reports the conventional workspace "
        "(no straight cable cuts the link, wrench closure), the wrapping-allowed one "
        "(admissible wrap-aware paths, wrench closure) and the recovered region. Grid "
        "axes are START:STOP:NUM in degrees. --grid tilt: R = Rz(azimuth) Ry(tilt) Rz(spin) "
        "(--a0 azimuth, --a1 tilt, --a2 spin); --grid zyx: R = Rz(yaw) Ry(pitch) Rx(roll).",
    )
    p.add_argument("robot", nargs="?", help="robot TOML file (initial state from the file)")
    p.add_argument("--paper", action="store_true", help="use the paper's robot and Table 4 state")
    p.add_argument("--grid", choices=("tilt", "zyx"), default="tilt", help="grid kind")
    p.add_argument("--a0", help="first axis (azimuth or yaw)")
    p.add_argument("--a1", help="second axis (tilt or pitch)")
    p.add_argument("--a2", help="third axis (spin or roll)")
    p.add_argument(
        "--mode",
        choices=("continuation", "enumerate"),
        default="continuation",
        help="wrap state: history from the home pose, or best branch per pose",
    )
    p.add_argument("--n-max", type=int, default=0, help="revolutions tried (enumerate)")
    p.add_argument("--chunk-size", type=int, default=32768, help="poses per compiled chunk")
    p.add_argument(
        "--max-substep-deg", type=float, default=1.0, help="largest continuation step, deg"
    )
    p.add_argument("--t-min", type=float, help="tension lower bound (with --t-max)")
    p.add_argument("--t-max", type=float, help="tension upper bound (enables 'feasible')")
    p.add_argument(
        "--memory-budget-mb",
        type=float,
        help="enumerate: working memory of one chunk, MiB (default 1024); chunks are cut to fit",
    )
    p.add_argument(
        "--cable-diameter",
        type=float,
        metavar="D",
        help="cable diameter (robot length unit, > 0; overrides the file's cable_diameter): "
        "also map 'cables_clear', the wrapping-allowed poses whose cables do not interfere",
    )
    p.add_argument("--out", help="write slice maps to this image (e.g. map.png)")
    p.add_argument(
        "--save", metavar="FILE", help="save the map (grid, arrays, settings) to FILE (.npz)"
    )
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    """Runs the sub-command; returns the exit code."""
    from wrapjax._src import paper as _paper
    from wrapjax._src.io.robot_toml import load
    from wrapjax._src.workspace.sweep import euler_grid, tilt_grid, workspace

    if args.paper == (args.robot is not None):
        raise ValueError("give a robot TOML file or --paper (exactly one)")
    if args.paper:
        robot = _paper.paper_robot()
        state0 = _paper.paper_initial_state(robot)
        name = "paper"
    else:
        robot, state0 = load(args.robot)[:2]  # the file's state at the home pose R = I
        name = args.robot
    d = _DEFAULTS[args.grid]
    axes = [
        _range(v if v is not None else dflt, f"a{i}")
        for i, (v, dflt) in enumerate(zip((args.a0, args.a1, args.a2), d, strict=True))
    ]
    grid = (tilt_grid if args.grid == "tilt" else euler_grid)(*axes)
    bounds = None
    if (args.t_min is None) != (args.t_max is None):
        raise ValueError("--t-min and --t-max go together")
    if args.t_max is not None:
        bounds = (args.t_min, args.t_max)
    budget = None
    if args.memory_budget_mb is not None:
        if not args.memory_budget_mb > 0:
            raise ValueError(
                f"--memory-budget-mb: expected a size > 0, got {args.memory_budget_mb}"
            )
        budget = max(1, int(args.memory_budget_mb * 2**20))
    diameter = args.cable_diameter
    if diameter is not None and not (np.isfinite(diameter) and diameter > 0):
        raise ValueError(f"--cable-diameter: expected a finite diameter > 0, got {diameter}")
    res = workspace(
        robot,
        grid,
        mode=args.mode,
        state0=state0,
        n_max=args.n_max,
        chunk_size=args.chunk_size,
        max_substep_deg=args.max_substep_deg,
        tension_bounds=bounds,
        progress=not (args.no_progress or args.json),
        memory_budget_bytes=budget,
        cable_diameter=diameter,
    )
    res = res._replace(settings={**res.settings, "robot_name": name})
    summary = {"robot": name, **res.summary()}
    if args.save:
        summary["saved"] = str(res.save(args.save))
    if args.out:
        from wrapjax._src.viz.workspace_plots import plot_workspace_slices

        summary["out"] = str(plot_workspace_slices(res, args.out))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        f = res.fractions
        print(
            f"{res.poses} poses ({args.mode}); SO(3)-volume fractions: conventional "
            f"{f['conventional']:.4f}, wrapping-allowed {f['wrapping']:.4f}, recovered "
            f"{f['recovered']:.4f}"
            + (
                ""
                if res.cables_clear is None
                else f", cables clear {f['cables_clear']:.4f} (cable diameter "
                f"{res.cable_diameter[0]:g})"
            )
        )
        if args.out:
            print(f"wrote {summary['out']}")
        if args.save:
            print(f"saved {summary['saved']}")
    return 0
