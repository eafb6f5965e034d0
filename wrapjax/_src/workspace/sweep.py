"""Orientation workspaces: conventional, wrapping-allowed and recovered regions.

For every pose of an orientation grid, `workspace` decides

* conventional: no straight cable A_i P_i cuts the link (`straight_interference`) AND the
  straight-cable structure matrix is in wrench closure;
* wrapping-allowed: the wrap-aware cable paths are admissible (inside the model: rollout /
  pose `valid` flags) AND their structure matrix is in wrench closure;
* recovered: wrapping-allowed and not conventional (the paper's headline region).

The wrap state is history (model.md sections 3 and 5), so a map must say which state it
assumes. Two modes:

* ``"continuation"``: every grid pose is reached from the home pose (all grid angles 0,
  R = I) with the wrap state `state0` by a stated path in angle space: first the third
  grid angle goes from 0 to its value, then the second, then the first (for ZYX grids: roll,
  then pitch, then yaw; for tilt grids: spin, then tilt, then azimuth, as in the paper's
  trajectory 2). Each leg runs through the grid values in order (0 outwards, both signs
  separately) with `wrapjax.rollout` and enough sub-steps for an unambiguous branch choice;
  poses whose history is lost are inadmissible.
* ``"enumerate"``: no history: every combination of wrap branches per cable, lam in
  {0, +1, -1} and n in 0..n_max, is tried at each pose (`pose_kinematics`); the pose is
  admissible if some combination is, and the best combination (largest closure margin) is
  reported. This is an upper bound over all histories with at most n_max revolutions.

Poses are evaluated in fixed-size chunks (static shapes, the last chunk padded) by one
compiled function, so 10^7 poses run in bounded memory; with several JAX devices each chunk
is sharded across them (`jax.sharding`).
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from wrapjax._src.numerics import TWO_PI
from wrapjax._src.robot import Robot
from wrapjax._src.rollout import DEFAULT_MAX_STEP_RAD, pose_kinematics, rollout
from wrapjax._src.rotations import euler_zyx_deg, rot_y, rot_z
from wrapjax._src.state import WrapState, cable_geometries, initial_state
from wrapjax._src.statics.structure import (
    LinkWeight,
    external_torque,
    straight_interference,
    straight_structure_matrix,
)
from wrapjax._src.statics.tension import check_tension_bounds, wrench_closure, wrench_feasible

__all__ = [
    "OrientationGrid",
    "WorkspaceResult",
    "euler_grid",
    "tilt_grid",
    "grid_rotations",
    "home_state",
    "workspace",
]

_KINDS = {"zyx": ("yaw", "pitch", "roll"), "tilt": ("azimuth", "tilt", "spin")}
MAX_COMBINATIONS = 4096


class OrientationGrid(NamedTuple):
    """A product grid of three angles in degrees (frozen).

    Attributes:
        kind: "zyx" (R = Rz(yaw) Ry(pitch) Rx(roll); axes yaw, pitch, roll) or "tilt"
            (R = Rz(azimuth) Ry(tilt) Rz(spin): the link axis tilted by `tilt` from world Z
            towards azimuth `azimuth`, spun by `spin` about itself; axes azimuth, tilt,
            spin).
        axes: three 1-D float64 arrays of strictly increasing angles, deg.
    """

    kind: str
    axes: tuple

    @property
    def names(self) -> tuple[str, str, str]:
        """The axis names."""
        return _KINDS[self.kind]

    @property
    def shape(self) -> tuple[int, int, int]:
        """(N0, N1, N2) grid shape."""
        return tuple(len(a) for a in self.axes)

    @property
    def size(self) -> int:
        """Number of poses."""
        return int(np.prod(self.shape))

    def to_dict(self) -> dict:
        """JSON-friendly description (kind, and each axis as first/last/count)."""
        d: dict[str, Any] = {"kind": self.kind}
        for name, ax in zip(self.names, self.axes, strict=True):
            d[name] = {"first_deg": float(ax[0]), "last_deg": float(ax[-1]), "count": len(ax)}
        return d


def _axis(name: str, values: Any, lo: float, hi: float) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.asarray(values, dtype=np.float64))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"grid.{name}: expected angles in degrees, got {values!r}") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"grid.{name}: expected a non-empty 1-D list of angles, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"grid.{name}: angles must be finite")
    if arr.size > 1 and np.any(np.diff(arr) <= 0):
        raise ValueError(f"grid.{name}: angles must be strictly increasing")
    if arr[0] < lo or arr[-1] > hi:
        raise ValueError(
            f"grid.{name}: angles must lie in [{lo:g}, {hi:g}] deg, got [{arr[0]:g}, {arr[-1]:g}]"
        )
    return arr


def euler_grid(yaw: Any, pitch: Any, roll: Any = 0.0) -> OrientationGrid:
    """ZYX Euler grid, R = Rz(yaw) Ry(pitch) Rx(roll), angles in deg (each scalar or 1-D).

    Raises:
        ValueError: naming the axis (`grid.yaw` ...) for empty, non-finite, unsorted or
            out-of-range values (|yaw|, |roll| <= 720, |pitch| <= 90).
    """
    return OrientationGrid(
        "zyx",
        (
            _axis("yaw", yaw, -720, 720),
            _axis("pitch", pitch, -90, 90),
            _axis("roll", roll, -720, 720),
        ),
    )


def tilt_grid(azimuth: Any, tilt: Any, spin: Any = 0.0) -> OrientationGrid:
    """Tilt/azimuth/spin grid of the link axis, R = Rz(azimuth) Ry(tilt) Rz(spin), deg.

    Raises:
        ValueError: naming the axis (`grid.tilt` ...) for empty, non-finite, unsorted or
            out-of-range values (0 <= tilt <= 180, |azimuth|, |spin| <= 720).
    """
    return OrientationGrid(
        "tilt",
        (
            _axis("azimuth", azimuth, -720, 720),
            _axis("tilt", tilt, 0, 180),
            _axis("spin", spin, -720, 720),
        ),
    )


def _rot(kind: str, a0, a1, a2) -> jax.Array:
    """Rotations (..., 3, 3) from the three grid angles (deg, broadcasting)."""
    a0, a1, a2 = jnp.broadcast_arrays(jnp.asarray(a0), jnp.asarray(a1), jnp.asarray(a2))
    if kind == "zyx":
        return euler_zyx_deg(jnp.stack([a0, a1, a2], axis=-1))
    r = jnp.deg2rad
    return rot_z(r(a0)) @ rot_y(r(a1)) @ rot_z(r(a2))


def grid_rotations(grid: OrientationGrid, dtype: Any = None) -> jax.Array:
    """All rotations of a (small) grid, (N0, N1, N2, 3, 3)."""
    _check_grid(grid)
    dt = jnp.asarray(0.0).dtype if dtype is None else dtype
    a0, a1, a2 = (jnp.asarray(a, dt) for a in grid.axes)
    return _rot(grid.kind, a0[:, None, None], a1[None, :, None], a2[None, None, :])


def _haar_weights(grid: OrientationGrid) -> np.ndarray:
    """Per-pose SO(3) volume density of the grid parametrisation, (N0, N1, N2)."""
    a1 = np.deg2rad(grid.axes[1])
    w1 = np.abs(np.cos(a1)) if grid.kind == "zyx" else np.abs(np.sin(a1))
    return np.broadcast_to(w1[None, :, None], grid.shape)


def _check_grid(grid: Any) -> None:
    if not isinstance(grid, OrientationGrid):
        raise TypeError(
            f"grid: expected a wrapjax.OrientationGrid (euler_grid / tilt_grid), "
            f"got {type(grid).__name__}"
        )
    if grid.kind not in _KINDS:
        raise ValueError(f"grid.kind: expected 'zyx' or 'tilt', got {grid.kind!r}")
    if len(grid.axes) != 3:
        raise ValueError(f"grid.axes: expected three axes, got {len(grid.axes)}")
    lims = {"pitch": (-90, 90), "tilt": (0, 180)}
    for name, ax in zip(grid.names, grid.axes, strict=True):
        _axis(name, ax, *lims.get(name, (-720, 720)))


def home_state(robot: Robot) -> WrapState:
    """A default wrap state at R = I: free where the straight cable clears the link, else
    wrapped (lam = sign(phi), n = 0)."""
    with jax.ensure_compile_time_eval():
        g = cable_geometries(robot, jnp.eye(3, dtype=robot.P.dtype))
    phi, beta = np.asarray(g.phi), np.asarray(g.beta)
    lam = np.where(np.abs(phi) <= beta, 0, np.where(phi > 0, 1, -1))
    return initial_state(robot, np.eye(3), lam)


class WorkspaceResult(NamedTuple):
    """A workspace map over an orientation grid (arrays of the grid's shape (N0, N1, N2)).

    Attributes:
        grid: the `OrientationGrid`.
        mode: "continuation" or "enumerate" (module docstring: which wrap state is assumed).
        conventional: bool, interference-free AND wrench closure with straight cables.
        wrapping: bool, admissible wrap-aware paths AND wrench closure.
        recovered: bool, wrapping AND NOT conventional.
        margin: closure margin of the wrap-aware model in [0, 1] (0 where inadmissible).
        margin_conventional: closure margin with straight cables (0 where interfering).
        admissible: bool, the wrap-aware paths are valid (all cables).
        interference_free: bool, no straight cable cuts the link.
        feasible: bool wrench-feasible (wrap-aware, admissible) under the tension bounds and
            the link weight, or None when no bounds were given.
        fractions: SO(3)-volume fractions {"conventional", "wrapping", "recovered"} (grid
            points weighted by the Haar density: cos(pitch) or sin(tilt); plain counts when
            all weights vanish).
        count_fractions: the same as fractions of grid points.
        lam: int8 (N0, N1, N2, m) wrap direction of each cable at each pose: the carried
            state (continuation) or the best branch (enumerate).
        n: int16 (N0, N1, N2, m) revolution count, likewise.
    """

    grid: OrientationGrid
    mode: str
    conventional: np.ndarray
    wrapping: np.ndarray
    recovered: np.ndarray
    margin: np.ndarray
    margin_conventional: np.ndarray
    admissible: np.ndarray
    interference_free: np.ndarray
    feasible: np.ndarray | None
    fractions: dict
    count_fractions: dict
    lam: np.ndarray
    n: np.ndarray

    @property
    def poses(self) -> int:
        """Number of grid poses."""
        return self.grid.size

    def summary(self) -> dict:
        """JSON-friendly summary: poses, the three volume fractions, count fractions, grid."""
        d: dict[str, Any] = {"poses": self.poses, **self.fractions}
        d["count_fractions"] = dict(self.count_fractions)
        if self.feasible is not None:
            d["feasible"] = float(np.mean(self.feasible))
        d["mode"] = self.mode
        d["grid"] = self.grid.to_dict()
        return d


class _Config(NamedTuple):
    margin_tol: float
    rank_tol: float
    bounds: tuple | None  # (t_min (m,), t_max (m,)) as tuples
    weight: tuple  # (mass, com (3,), gravity (3,)) as floats


def _evaluate(robot: Robot, cfg: _Config, R, B, u, valid):
    """Per-pose statics: (margin_w, closure_w, margin_c, closure_c, free, admissible, feas)."""
    W = jnp.cross(B, u).T
    cw = wrench_closure(W, margin_tol=cfg.margin_tol, rank_tol=cfg.rank_tol)
    Wc = straight_structure_matrix(robot, R)
    cc = wrench_closure(Wc, margin_tol=cfg.margin_tol, rank_tol=cfg.rank_tol)
    free = ~jnp.any(straight_interference(robot, R))
    adm = jnp.all(valid)
    if cfg.bounds is None:
        feas = jnp.zeros((), bool)
    else:
        w_ext = external_torque(LinkWeight(*cfg.weight), R)
        feas = wrench_feasible(W, w_ext, cfg.bounds[0], cfg.bounds[1]).feasible & adm
    mw = jnp.where(adm, cw.margin, 0.0)
    mc = jnp.where(free, cc.margin, 0.0)
    return mw, cw.closure & adm, mc, cc.closure & free, free, adm, feas


def _on_link(robot: Robot, R, B):
    if robot.L is None:
        return jnp.ones(B.shape[0], bool)
    z = B @ R[:, 2]
    return (z >= 0) & (z <= robot.L)


def _enumerate_pose(robot: Robot, cfg: _Config, R, options, combos):
    """Best branch combination at one pose: outputs of `_evaluate` for the best one."""
    g = cable_geometries(robot, R)
    m = robot.m
    cols, valids = [], []
    for lam_o, n_o in options:
        lam = jnp.full((m,), lam_o, jnp.int32)
        raw = lam_o * g.phi - g.beta
        w = jnp.where(lam_o == 0, 0.0, jnp.mod(raw, TWO_PI) + TWO_PI * n_o)
        out = pose_kinematics(robot, R, lam, w)
        cols.append(jnp.cross(out.leave_point, out.direction))  # (m, 3)
        valids.append(out.valid & _on_link(robot, R, out.leave_point))
    cols = jnp.stack(cols, axis=1)  # (m, K, 3)
    valids = jnp.stack(valids, axis=1)  # (m, K)
    ar = jnp.arange(m)
    Wc = cols[ar[None, :], combos]  # (C, m, 3)
    vc = jnp.all(valids[ar[None, :], combos], axis=1)  # (C,)
    res = jax.vmap(lambda W: wrench_closure(W.T, margin_tol=cfg.margin_tol, rank_tol=cfg.rank_tol))(
        Wc
    )
    score = jnp.where(vc, res.margin, -1.0)
    best = jnp.argmax(score)
    Wb = Wc[best].T
    adm = jnp.any(vc)
    mw = jnp.maximum(score[best], 0.0)
    clos = jnp.any(vc & res.closure)
    Wstraight = straight_structure_matrix(robot, R)
    cc = wrench_closure(Wstraight, margin_tol=cfg.margin_tol, rank_tol=cfg.rank_tol)
    free = ~jnp.any(straight_interference(robot, R))
    if cfg.bounds is None:
        feas = jnp.zeros((), bool)
    else:
        w_ext = external_torque(LinkWeight(*cfg.weight), R)
        feas = wrench_feasible(Wb, w_ext, cfg.bounds[0], cfg.bounds[1]).feasible & adm
    opt = jnp.asarray(np.array(options, dtype=np.int32))  # (K, 2): (lam, n) of each option
    lam_best = opt[combos[best], 0].astype(jnp.int8)
    n_best = opt[combos[best], 1].astype(jnp.int16)
    stats = (mw, clos, jnp.where(free, cc.margin, 0.0), cc.closure & free, free, adm, feas)
    return (*stats, lam_best, n_best)


@functools.partial(jax.jit, static_argnames=("kind", "cfg", "options", "N1", "N2"))
def _enum_chunk(robot, axes, idx, *, kind, cfg, options, N1, N2):
    """Enumeration on a chunk of flat pose indices (C,)."""
    combos = jnp.asarray(
        np.array(list(itertools.product(range(len(options)), repeat=robot.m))), jnp.int32
    )
    i0, i1, i2 = idx // (N1 * N2), (idx // N2) % N1, idx % N2
    R = _rot(kind, axes[0][i0], axes[1][i1], axes[2][i2])
    return jax.vmap(lambda Rp: _enumerate_pose(robot, cfg, Rp, options, combos))(R)


def _axis_paths(v: np.ndarray):
    """Paths from 0 through the grid values of one axis, each sign separately.

    Returns:
        (paths (nb, L) deg, branch (Nv,), position (Nv,)): grid value j is sample
        `position[j]` of path `branch[j]`; paths are padded by repeating their last value.
    """
    groups = [np.nonzero(v >= 0)[0], np.nonzero(v < 0)[0][::-1]]
    groups = [g for g in groups if g.size]
    L = 1 + max(g.size for g in groups)
    paths = np.zeros((len(groups), L))
    branch = np.zeros(v.size, np.int64)
    pos = np.zeros(v.size, np.int64)
    for b, g in enumerate(groups):
        vals = np.concatenate([[0.0], v[g]])
        paths[b, : vals.size] = vals
        paths[b, vals.size :] = vals[-1]
        branch[g] = b
        pos[g] = np.arange(1, g.size + 1)
    return paths, branch, pos


def _substeps(paths: np.ndarray, max_substep_deg: float) -> int:
    step = np.max(np.abs(np.diff(paths, axis=1))) if paths.shape[1] > 1 else 0.0
    return max(1, math.ceil(step / max_substep_deg - 1e-9))


def _mesh(shard: bool | None):
    devs = jax.devices()
    if shard is None:
        shard = len(devs) > 1
    if not shard or len(devs) == 1:
        return None
    return Mesh(np.array(devs), ("poses",))


def _put(x, mesh):
    if mesh is None:
        return x
    return jax.device_put(x, NamedSharding(mesh, PartitionSpec("poses")))


def _run_chunks(
    fn,
    inputs: tuple,
    total: int,
    chunk: int,
    mesh,
    progress: bool,
    desc: str,
    unit: str = "pose",
    keep: slice = slice(None),
):
    """Applies the jitted `fn` to fixed-size chunks of the leading axis; pads the last.

    Only the outputs selected by `keep` are gathered, into arrays allocated once (so the
    host memory is that of the kept results, not of every chunk twice).
    """
    from tqdm.auto import tqdm

    outs: list[np.ndarray] | None = None
    nchunks = max(1, -(-total // chunk))
    with tqdm(total=total, disable=not progress, desc=desc, unit=unit) as bar:
        for c in range(nchunks):
            lo, hi = c * chunk, min(total, (c + 1) * chunk)
            sl = [np.asarray(x[lo:hi]) for x in inputs]
            if hi - lo < chunk:
                sl = [np.concatenate([x, np.repeat(x[:1], chunk - (hi - lo), axis=0)]) for x in sl]
            res = fn(*[_put(x, mesh) for x in sl])[keep]
            if outs is None:
                outs = [np.empty((total,) + r.shape[1:], dtype=r.dtype) for r in res]
            for o, r in zip(outs, res, strict=True):
                o[lo:hi] = np.asarray(r)[: hi - lo]
            bar.update(hi - lo)
    return outs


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
            combinations per pose, at most 4096.
        chunk_size: poses per compiled chunk (static; bounds the memory).
        max_substep_deg: largest angle step of the continuation rollouts, deg (sub-steps are
            inserted between grid values as needed).
        max_step_rad: passed to `rollout` (larger wrap-angle jumps mark history as lost).
        tension_bounds: optional (t_min, t_max), scalars or (m,); then `feasible` is computed
            with the link weight as external torque.
        weight: optional `LinkWeight` (default: none).
        margin_tol, rank_tol: closure tolerances (`wrench_closure`).
        shard: shard chunks across all JAX devices (default: when there are several).
        progress: show a tqdm progress bar.

    Returns:
        A `WorkspaceResult` of (N0, N1, N2) maps.

    Raises:
        ValueError / TypeError: for a bad grid, bounds, mode, state or sizes, naming the
            field; all checks run before any tracing.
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
    cfg = _Config(float(margin_tol), float(rank_tol), bounds, wt)
    mesh = _mesh(shard)
    ndev = 1 if mesh is None else mesh.size
    dt = robot.P.dtype
    N0, N1, N2 = grid.shape

    if mode == "enumerate":
        options = [(0, 0)] + [(s, k) for k in range(n_max + 1) for s in (1, -1)]
        K = len(options)
        if K**m > MAX_COMBINATIONS:
            raise ValueError(
                f"n_max: {K}^{m} = {K**m} branch combinations per pose exceed "
                f"{MAX_COMBINATIONS}; lower n_max"
            )
        axes = tuple(jnp.asarray(a, dt) for a in grid.axes)

        def fn(idx):
            return _enum_chunk(
                robot, axes, idx, kind=grid.kind, cfg=cfg, options=tuple(options), N1=N1, N2=N2
            )

        chunk = max(ndev, -(-min(chunk_size, grid.size) // ndev) * ndev)
        idx = np.arange(grid.size, dtype=np.int64)
        res = _run_chunks(fn, (idx,), grid.size, chunk, mesh, progress, "workspace")
        res = [r.reshape(grid.shape + r.shape[1:]) for r in res]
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
        res = _continuation(
            robot, grid, cfg, state0, chunk_size, max_substep_deg, max_step_rad, mesh, progress
        )
    mw, cw, mc, ccl, free, adm, feas, lam_map, n_map = res
    conventional = ccl.astype(bool)
    wrapping = cw.astype(bool)
    recovered = wrapping & ~conventional
    wts = _haar_weights(grid)
    tot = wts.sum()

    def frac(mask, w):
        return float((w * mask).sum() / w.sum())

    counts = np.ones(grid.shape)
    wv = wts if tot > 0 else counts
    fractions = {
        k: frac(v, wv)
        for k, v in (
            ("conventional", conventional),
            ("wrapping", wrapping),
            ("recovered", recovered),
        )
    }
    cf = {
        k: frac(v, counts)
        for k, v in (
            ("conventional", conventional),
            ("wrapping", wrapping),
            ("recovered", recovered),
        )
    }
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
    )


@functools.partial(jax.jit, static_argnames=("kind", "cfg", "substeps", "max_step_rad"))
def _line_chunk(robot, angles, lam, n, w, ok, *, kind, cfg, substeps, max_step_rad):
    """Rollouts of a chunk of lines and the statics at every sample.

    Args:
        angles: (Lc, L, 3) grid angles along each line, deg.
        lam, n, w, ok: (Lc, m) wrap state of each line at its first sample.

    Returns:
        (lam, n, w, valid) of shape (Lc, L, m) (the wrap state after each sample) and the
        seven `_evaluate` outputs of shape (Lc, L).
    """
    R = _rot(kind, angles[..., 0], angles[..., 1], angles[..., 2])

    def one(Rl, s):
        return rollout(robot, Rl, s, substeps=substeps, max_step_rad=max_step_rad)[1]

    out = jax.vmap(one)(R, WrapState(lam, n, w, ok))
    ev = jax.vmap(jax.vmap(lambda R_, B_, u_, v_: _evaluate(robot, cfg, R_, B_, u_, v_)))
    stats = ev(R, out.leave_point, out.direction, out.valid)
    return (out.lam, out.n, out.wrap_angle, out.valid, *stats)


def _pad_paths(paths: np.ndarray, L: int) -> np.ndarray:
    """Pads paths (nb, l) to (nb, L) by repeating the last value."""
    return np.concatenate([paths, np.repeat(paths[:, -1:], L - paths.shape[1], axis=1)], axis=1)


def _continuation(
    robot, grid, cfg, state0, chunk_size, max_substep_deg, max_step_rad, mesh, progress
):
    kind = grid.kind
    dt = np.dtype(robot.P.dtype)
    ax0, ax1, ax2 = grid.axes
    N0, N1, N2 = grid.shape
    p2, b2, q2 = _axis_paths(ax2)
    p1, b1, q1 = _axis_paths(ax1)
    p0, b0, q0 = _axis_paths(ax0)
    # One compiled function for every leg: common path length and sub-step count.
    substeps = max(_substeps(p, max_substep_deg) for p in (p0, p1, p2))
    L = max(p.shape[1] for p in (p0, p1, p2))
    p0, p1, p2 = (_pad_paths(p, L) for p in (p0, p1, p2))
    ndev = 1 if mesh is None else mesh.size
    # One chunk shape for all legs (so one compilation): lines per chunk.
    nc = N1 * N2 * p0.shape[0]
    chunk = min(max(1, chunk_size // L), nc)
    chunk = -(-chunk // ndev) * ndev

    def run(angles, states, desc, keep=slice(None)):
        total = angles.shape[0]

        def fn(*xs):
            out = _line_chunk(
                robot, *xs, kind=kind, cfg=cfg, substeps=substeps, max_step_rad=max_step_rad
            )
            if desc != "C":
                return out
            # The bulk leg keeps the wrap state compactly: lam in int8, n in int16.
            return (*out[4:], out[0].astype(np.int8), out[1].astype(np.int16))

        return _run_chunks(
            fn,
            (angles, *states),
            total,
            chunk,
            mesh,
            progress and desc == "C",
            "workspace",
            unit="line",
            keep=keep,
        )

    zeros = np.zeros_like
    # Leg A: the third angle from 0 (the others 0); one line per sign branch.
    angA = np.stack([zeros(p2), zeros(p2), p2], axis=-1).astype(dt)
    stA0 = [np.repeat(np.asarray(x)[None], p2.shape[0], axis=0) for x in state0]
    outA = run(angA, stA0, "A")
    stA = [x[b2, q2] for x in outA[:4]]  # (N2, m)
    # Leg B: the second angle from 0 at each third-angle value; lines (k, branch).
    nb1 = p1.shape[0]
    pB = np.broadcast_to(p1[None], (N2, nb1, L))
    a2B = np.broadcast_to(ax2[:, None, None], (N2, nb1, L))
    angB = np.stack([np.zeros_like(pB), pB, a2B], axis=-1).reshape(N2 * nb1, L, 3).astype(dt)
    stB0 = [np.repeat(x, nb1, axis=0) for x in stA]
    outB = run(angB, stB0, "B")
    lineB = np.arange(N2)[:, None] * nb1 + b1[None, :]  # (N2, N1)
    stB = [
        x[lineB, q1[None, :]].swapaxes(0, 1).reshape((N1 * N2,) + x.shape[2:]) for x in outB[:4]
    ]  # lines (j, k) -> (N1 * N2, m)
    # Leg C (the bulk): the first angle from 0 on each line (j, k, branch).
    nb0 = p0.shape[0]
    a1C = np.repeat(ax1, N2)
    a2C = np.tile(ax2, N1)
    shp = (N1 * N2, nb0, L)
    angC = (
        np.stack(
            [
                np.broadcast_to(p0[None], shp),
                np.broadcast_to(a1C[:, None, None], shp),
                np.broadcast_to(a2C[:, None, None], shp),
            ],
            axis=-1,
        )
        .reshape(N1 * N2 * nb0, L, 3)
        .astype(dt)
    )
    stC0 = [np.repeat(x, nb0, axis=0) for x in stB]
    del angB, outB, stB0
    outC = run(angC, stC0, "C")  # the statics and the compact (lam, n), not w or valid
    del angC, stC0
    lineC = np.arange(N1 * N2)[:, None] * nb0 + b0[None, :]  # (N1 * N2, N0)
    res = [x[lineC, q0[None, :]] for x in outC]
    del outC
    # (N1 * N2, N0, ...) -> (N0, N1, N2, ...)
    return [np.moveaxis(r.reshape((N1, N2, N0) + r.shape[2:]), 2, 0) for r in res]
