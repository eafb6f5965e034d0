"""Orientation workspaces: conventional, wrapping-allowed and recovered regions.

For every pose of an orientation grid, `workspace` decides

* conventional: no straight cable A_i P_i cuts the link (`straight_interference`) AND the
  straight-cable structure matrix is in wrench closure;
* wrapping-allowed: the wrap-aware cable paths are admissible (inside the model: rollout /
  pose `valid` flags) AND their structure matrix is in wrench closure;
* recovered: wrapping-allowed and not conventional (the paper's headline region);
* cables_clear (with a cable diameter: `Robot.cable_diameter` or `cable_diameter=`):
  wrapping-allowed and no two cables interfere and no helix overlaps itself
  (`wrapjax.cable_interference`), for the wrap state the map reports at that pose.

The wrap state is history (model.md sections 3 and 5), so a map must say which state it
assumes. Two modes:

* ``"continuation"`` (`continuation.py`): every grid pose is reached from the home pose (all
  grid angles 0, R = I) with the wrap state `state0` by a stated path in angle space: first
  the third grid angle goes from 0 to its value, then the second, then the first (for ZYX
  grids: roll, then pitch, then yaw; for tilt grids: spin, then tilt, then azimuth, as in the
  paper's trajectory 2). Each leg runs through the grid values in order (0 outwards, both
  signs separately) with `wrapjax.rollout` and enough sub-steps for an unambiguous branch
  choice; poses whose history is lost are inadmissible.
* ``"enumerate"`` (`enumerate.py`): no history: every combination of wrap branches per
  cable, lam in {0, +1, -1} and n in 0..n_max, is tried at each pose (`pose_kinematics`); the
  pose is admissible if some combination is, and the best combination (largest closure
  margin) is reported. This is an upper bound over all histories with at most n_max
  revolutions. Chunks are sized from a memory budget (1 GiB by default).

Poses are evaluated in fixed-size chunks (static shapes, the last chunk padded) by
compiled functions that are built once per sweep shape (continuation: one rollout per leg,
each leg with its own sub-step count, and the statics of the bulk leg; lines longer than a
chunk are cut into segments with the wrap state carried), so 10^7 poses run in bounded
memory; with several JAX devices each chunk is sharded across them (`jax.sharding`). The
modules: `grids.py` (grids), `evaluate.py` (per-pose statics, the chunk runner),
`continuation.py`, `enumerate.py`, `result.py` (`WorkspaceResult`, save / load) and this
one (`workspace`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.robot import Robot
from wrapjax._src.rollout import DEFAULT_MAX_STEP_RAD
from wrapjax._src.state import WrapState
from wrapjax._src.statics.interference import _diameter
from wrapjax._src.statics.structure import LinkWeight, external_torque
from wrapjax._src.statics.tension import check_tension_bounds
from wrapjax._src.workspace import enumerate as _enum
from wrapjax._src.workspace.continuation import _continuation, home_state
from wrapjax._src.workspace.enumerate import (
    DEFAULT_MEMORY_BUDGET_BYTES,
    MAX_COMBINATIONS,
    branch_options,
    enumerate_plan,
)
from wrapjax._src.workspace.evaluate import _Config, _mesh, interference_bytes_per_pose
from wrapjax._src.workspace.grids import (
    OrientationGrid,
    _check_grid,
    _haar_weights,
    euler_grid,
    grid_rotations,
    tilt_grid,
)
from wrapjax._src.workspace.result import WorkspaceResult, load_workspace

__all__ = [
    "DEFAULT_MEMORY_BUDGET_BYTES",
    "MAX_COMBINATIONS",
    "OrientationGrid",
    "WorkspaceResult",
    "euler_grid",
    "tilt_grid",
    "grid_rotations",
    "home_state",
    "load_workspace",
    "workspace",
]


def workspace(
    robot: Robot,
    grid: OrientationGrid,
    *,
    mode: str = "continuation",
    state0: WrapState | None = None,
    n_max: int = 0,
    chunk_size: int = 32768,
    max_substep_deg: float = 1.0,
    max_step_rad: float = DEFAULT_MAX_STEP_RAD,
    tension_bounds: tuple | None = None,
    weight: LinkWeight | None = None,
    margin_tol: float = 1e-9,
    rank_tol: float = 1e-6,
    shard: bool | None = None,
    progress: bool = True,
    memory_budget_bytes: int | None = None,
    cable_diameter=None,
) -> WorkspaceResult:
    """Conventional, wrapping-allowed and recovered workspace over an orientation grid.

    Args:
        robot: the robot (m >= 4 cables).
        grid: `euler_grid(...)` or `tilt_grid(...)`.
        mode: "continuation" (history from `state0` at the home pose R = I along the stated
            paths, module docstring) or "enumerate" (best branch per pose, lam in
            {0, +1, -1}, n in 0..n_max).
        state0: wrap state at the home pose (continuation; default `home_state(robot)`).
        n_max: largest revolution count tried per cable (enumerate); (2 n_max + 3)^m
            combinations per pose, at most 4096 (so enumerate handles at most 7 cables).
        chunk_size: poses per compiled chunk (static; bounds the memory). In enumerate mode
            an upper bound: the chunk is also cut to fit `memory_budget_bytes`.
        max_substep_deg: largest angle step of the continuation rollouts, deg (sub-steps are
            inserted between grid values as needed).
        max_step_rad: passed to `rollout` (larger wrap-angle jumps mark history as lost).
        tension_bounds: optional (t_min, t_max), scalars or (m,); then `feasible` is computed
            with the link weight as external torque.
        weight: optional `LinkWeight` (default: none).
        margin_tol, rank_tol: closure tolerances (`wrench_closure`).
        shard: shard chunks across all JAX devices (default: when there are several).
        progress: show a tqdm progress bar.
        memory_budget_bytes: enumerate mode: working memory allowed for one chunk, bytes
            (default `DEFAULT_MEMORY_BUDGET_BYTES`, 1 GiB); the chunk holds at most
            budget / (combinations x bytes per combination) poses (`enumerate_plan`). With a
            cable diameter, in both modes, the interference test's working memory
            (`interference_bytes_per_pose`, about 75 kB a pose for 4 cables in float64) is
            counted too: in continuation mode a chunk holds at most budget / that many poses.
        cable_diameter: () or (m,) diameters of the cables, robot length unit, finite and
            > 0 (default: `robot.cable_diameter`). When given (here or on the robot) the
            result's `cables_clear` map and `fractions["cables_clear"]` are computed: the
            wrapping-allowed poses whose cables do not interfere (see
            `wrapjax.cable_interference`), tested on the wrap state reported at the pose (the
            carried state in continuation mode, the best branch in enumerate mode); without
            one `cables_clear` is None and nothing else changes.

    Returns:
        A `WorkspaceResult` of (N0, N1, N2) maps.

    Raises:
        ValueError / TypeError: for a bad grid, bounds, mode, state or sizes, naming the
            field; in enumerate mode for more than 4096 branch combinations a pose (m >= 8
            cables: use continuation) or a pose that alone exceeds the memory budget. All
            checks run before any tracing.
    """
    if not isinstance(robot, Robot):
        raise TypeError(f"robot: expected a wrapjax.Robot, got {type(robot).__name__}")
    _check_grid(grid)
    m = robot.m
    if m < 4:
        raise ValueError(f"robot.P: wrench closure of 3 torques needs m >= 4 cables, got {m}")
    if mode not in ("continuation", "enumerate"):
        raise ValueError(f"mode: expected 'continuation' or 'enumerate', got {mode!r}")
    if not isinstance(chunk_size, int) or isinstance(chunk_size, bool) or chunk_size < 1:
        raise ValueError(f"chunk_size: expected an integer >= 1, got {chunk_size!r}")
    if not (isinstance(max_substep_deg, (int, float)) and max_substep_deg > 0):
        raise ValueError(f"max_substep_deg: expected a number > 0, got {max_substep_deg!r}")
    if not isinstance(n_max, int) or isinstance(n_max, bool) or n_max < 0:
        raise ValueError(f"n_max: expected an integer >= 0, got {n_max!r}")
    if memory_budget_bytes is not None and (
        not isinstance(memory_budget_bytes, (int, np.integer))
        or isinstance(memory_budget_bytes, bool)
        or memory_budget_bytes < 1
    ):
        raise ValueError(
            f"memory_budget_bytes: expected an integer number of bytes >= 1, "
            f"got {memory_budget_bytes!r}"
        )
    bounds = None
    if tension_bounds is not None:
        if not isinstance(tension_bounds, (tuple, list)) or len(tension_bounds) != 2:
            raise ValueError("tension_bounds: expected a pair (t_min, t_max)")
        lo, hi = check_tension_bounds(tension_bounds[0], tension_bounds[1], m)
        bounds = (tuple(lo.tolist()), tuple(hi.tolist()))
    weight = LinkWeight() if weight is None else weight
    external_torque(weight, jnp.eye(3))  # validates the weight's fields
    wt = (
        float(np.asarray(weight.mass)),
        tuple(np.asarray(weight.com, float).tolist()),
        tuple(np.asarray(weight.gravity, float).tolist()),
    )
    diam = None
    if cable_diameter is not None or robot.cable_diameter is not None:
        src = robot.cable_diameter if cable_diameter is None else cable_diameter
        if isinstance(src, jax.core.Tracer):
            raise TypeError("cable_diameter: expected concrete numbers, got a traced value")
        _diameter(robot, src, m, robot.P.dtype)  # checks shape and values, naming the cable
        d = np.broadcast_to(np.asarray(src, np.float64), (m,))
        diam = tuple(float(x) for x in d)
    cfg = _Config(float(margin_tol), float(rank_tol), bounds, wt, diam is not None)
    # The diameters are a traced argument of the compiled chunks (a new diameter does not
    # recompile); the robot goes in without its static cable_diameter for the same reason.
    diam_arr = None if diam is None else jnp.asarray(diam, robot.P.dtype)
    if robot.cable_diameter is not None:
        robot = robot.replace(cable_diameter=None)
    mesh = _mesh(shard)
    ndev = 1 if mesh is None else mesh.size
    dt = robot.P.dtype
    settings = _settings(robot, mode, cfg, dt)
    budget = DEFAULT_MEMORY_BUDGET_BYTES if memory_budget_bytes is None else memory_budget_bytes

    if mode == "enumerate":
        # Sized (and refused where it cannot fit) before anything is traced.
        plan = enumerate_plan(
            m,
            n_max,
            grid.size,
            memory_budget_bytes=memory_budget_bytes,
            chunk_size=chunk_size,
            itemsize=np.dtype(dt).itemsize,
            devices=ndev,
            cable_interference=diam is not None,
        )
        res = _enum._enumerate(
            robot, grid, cfg, branch_options(n_max), plan, mesh, progress, diam_arr
        )
        settings["n_max"] = n_max
        settings["memory_budget_bytes"] = plan.budget_bytes
    else:
        if state0 is None:
            state0 = home_state(robot)
        if not isinstance(state0, WrapState):
            raise TypeError(f"state0: expected a wrapjax.WrapState, got {type(state0).__name__}")
        for name in WrapState._fields:
            if np.shape(getattr(state0, name)) != (m,):
                raise ValueError(
                    f"state0.{name}: expected shape ({m},), got {np.shape(getattr(state0, name))}"
                )
        chunk = chunk_size
        if diam is not None:
            ibp = interference_bytes_per_pose(m, np.dtype(dt).itemsize)
            if int(budget) < ibp * ndev:
                raise ValueError(
                    f"memory_budget_bytes: the cable interference test of one pose ({m} "
                    f"cables) needs about {ibp * ndev / 2**20:.2f} MiB of working memory "
                    f"({ndev} device(s)), over memory_budget_bytes = {budget}"
                )
            chunk = min(chunk_size, int(budget) // ibp)
            settings["memory_budget_bytes"] = int(budget)
        res = _continuation(
            robot,
            grid,
            cfg,
            state0,
            chunk,
            max_substep_deg,
            max_step_rad,
            mesh,
            progress,
            diam_arr,
        )
        settings["state0"] = {f: np.asarray(getattr(state0, f)).tolist() for f in WrapState._fields}
        settings["max_substep_deg"] = float(max_substep_deg)
        settings["max_step_rad"] = float(max_step_rad)
    mw, cw, mc, ccl, free, adm, feas, clear, lam_map, n_map = res
    conventional = ccl.astype(bool)
    wrapping = cw.astype(bool)
    recovered = wrapping & ~conventional
    regions = [("conventional", conventional), ("wrapping", wrapping), ("recovered", recovered)]
    cables_clear = None
    if diam is not None:
        cables_clear = clear.astype(bool) & wrapping
        regions.append(("cables_clear", cables_clear))
        settings["cable_diameter"] = list(diam)
    wts = _haar_weights(grid)
    tot = wts.sum()

    def frac(mask, w):
        return float((w * mask).sum() / w.sum())

    counts = np.ones(grid.shape)
    wv = wts if tot > 0 else counts
    fractions = {k: frac(v, wv) for k, v in regions}
    cf = {k: frac(v, counts) for k, v in regions}
    return WorkspaceResult(
        grid,
        mode,
        conventional,
        wrapping,
        recovered,
        mw,
        mc,
        adm.astype(bool),
        free.astype(bool),
        None if bounds is None else feas.astype(bool),
        fractions,
        cf,
        lam_map,
        n_map,
        settings,
        cables_clear,
    )


def _settings(robot: Robot, mode: str, cfg: _Config, dt) -> dict:
    """JSON-friendly record of how a map is made (completed per mode by `workspace`)."""
    robot_d = {
        "a": float(np.asarray(robot.a)),
        "P": np.asarray(robot.P, np.float64).tolist(),
        "rA": np.asarray(robot.rA, np.float64).tolist(),
        "h": np.asarray(robot.h, np.float64).tolist(),
        "L": None if robot.L is None else float(np.asarray(robot.L)),
    }
    return {
        "mode": mode,
        "robot": robot_d,
        "margin_tol": cfg.margin_tol,
        "rank_tol": cfg.rank_tol,
        "tension_bounds": None if cfg.bounds is None else [list(b) for b in cfg.bounds],
        "weight": {
            "mass": cfg.weight[0],
            "com": list(cfg.weight[1]),
            "gravity": list(cfg.weight[2]),
        },
        "dtype": str(np.dtype(dt)),
    }
