"""`wrapjax tendons MODEL.xml`: tendon lengths and moment arms of an MJCF model along joints.

The trajectory is either a joint-trajectory CSV (`--trajectory Q.csv`, see `load_qpos_csv`) or,
by default, a sweep of each hinge / slide joint over its range (`jnt_range` where the joint is
limited, else qpos0 +- pi rad / +- 0.1 length unit) with every other joint at qpos0, in
`--samples` samples each. Every sweep is one `wrapjax.tendon_rollout` (the wrap state carried
from the sweep's first sample, where it is MuJoCo's own choice); next to it, at every sample,
MuJoCo's memoryless state (`wrapjax.tendon_state` at that q, which reproduces MuJoCo's choice)
and the length and moment arm on MuJoCo's memoryless path.

Moment arm = -dL/dq (the biomechanical convention), i.e. minus MuJoCo's `ten_J` (dL/dqvel):
for a hinge in length unit per rad (a length), for a slide dimensionless.
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

DEFAULT_SAMPLES = 201
_SLIDE_SWEEP = 0.1  # +- length unit around qpos0 for an unlimited slide joint
_QUAT_TOL = 1e-3  # a quaternion in a trajectory file must be unit to this, then normalised
_MYO = {
    "elbow": ("legacy", "elbow", "myoelbow_2dof6muscles.xml"),
    "finger": ("legacy", "finger", "myofinger_v0.xml"),
}
MOMENT_ARM_NOTE = (
    "moment_arm = -dL/dq (biomechanical convention) = -ten_J; hinge: length unit per rad, "
    "slide: dimensionless"
)
_JITTED: dict = {}


def add_parser(sub) -> None:
    """Registers the `tendons` sub-command."""
    p = sub.add_parser(
        "tendons",
        help="tendon lengths and moment arms of an MJCF model along its joints",
        description="Loads a MuJoCo MJCF model (spatial tendons over sites, cylinders, spheres "
        "and pulleys) and writes, per sample and tendon, the length, the moment arm about "
        "every degree of freedom (" + MOMENT_ARM_NOTE + "), the carried state of each wrap "
        "(side +1/-1 or 0 straight, turns, wrap angle) and valid, next to MuJoCo's memoryless "
        "choice at the same q (mujoco_side, mujoco_length, mujoco_moment_arm). The trajectory "
        "is a CSV (--trajectory) or by default a sweep of each hinge/slide joint over its range "
        "(jnt_range if limited, else qpos0 +- pi rad or +- 0.1 length unit) with the others at "
        "qpos0. A summary (stderr for CSV, 'summary' in JSON) counts per tendon the samples "
        "where MuJoCo's memoryless path differs from the carried one and lists the state "
        "changes. Plots (per swept joint: length and moment arm against the joint angle, state "
        "changes marked, MuJoCo's curve dashed where it differs) go to --out-dir.",
    )
    p.add_argument("model", nargs="?", default=None, help="MJCF model file (.xml)")
    p.add_argument(
        "--myo",
        choices=sorted(_MYO),
        default=None,
        help="use a bundled myo-sim model instead of MODEL.xml (needs the myo-sim package): "
        "elbow = myoelbow_2dof6muscles, finger = myofinger_v0",
    )
    p.add_argument(
        "--trajectory",
        default=None,
        help="joint trajectory CSV, one sample a row: either nq numbers in qpos order (no "
        "header), or a header naming the columns: hinge/slide joint names (rad / length unit; "
        "JOINT_deg in degrees), JOINT_qw,JOINT_qx,JOINT_qy,JOINT_qz (ball), JOINT_x,JOINT_y,"
        "JOINT_z + the quaternion (free), qpos0..qpos<nq-1> (MuJoCo qpos index) and optionally "
        "time; joints not named stay at qpos0",
    )
    p.add_argument(
        "--samples",
        type=int,
        default=DEFAULT_SAMPLES,
        help=f"samples per swept joint (default {DEFAULT_SAMPLES})",
    )
    p.add_argument(
        "--joints",
        default=None,
        help="comma list of the hinge/slide joints to sweep (default: all of them)",
    )
    p.add_argument(
        "--max-step-rad",
        type=float,
        default=0.5 * math.pi,
        help="largest accepted wrap-angle change per sample before a wrap is marked "
        "untrustworthy (rad, default pi/2)",
    )
    p.add_argument(
        "--json", action="store_true", help="JSON on stdout instead of CSV (with the summary)"
    )
    p.add_argument("--units", default="m", help="length unit for the plot labels (default m)")
    p.add_argument("--quiet", action="store_true", help="no summary or notes on stderr")
    p.add_argument("--out-dir", default="wrapjax_out", help="folder for the plots")
    p.add_argument("--no-plots", action="store_true", help="do not write plots")
    p.set_defaults(func=run)


# --------------------------------------------------------------------------- model and names


def myo_model_path(name: str) -> Path:
    """The path of a bundled myo-sim model (`name` in "elbow", "finger")."""
    try:
        import myo_sim
    except ImportError as exc:
        raise ValueError(
            "--myo: the myo-sim package is not installed (pip install myo-sim)"
        ) from exc
    path = Path(myo_sim.__file__).resolve().parent / "models" / Path(*_MYO[name])
    if not path.is_file():
        raise ValueError(f"--myo {name}: {path} not found in the installed myo-sim package")
    return path


def load_model(source, float32: bool = False):
    """`wrapjax.load_mjcf(source)` with its arrays in float32 or float64.

    The model is built and validated in float64 (the unit-quaternion checks hold to 1e-9) and
    then cast, so that `--float32` works whatever the global `jax_enable_x64` setting.
    """
    import jax
    import jax.numpy as jnp

    import wrapjax as wj

    with jax.enable_x64(True):
        try:
            model = wj.load_mjcf(source)
        except ValueError as exc:  # MuJoCo's compiler messages span lines: one line here
            raise ValueError(" ".join(str(exc).split())) from exc
        leaves, treedef = jax.tree_util.tree_flatten(model)
        leaves = [np.asarray(v) for v in leaves]
    dt = jnp.float32 if float32 or not jax.config.jax_enable_x64 else jnp.float64
    return jax.tree_util.tree_unflatten(treedef, [jnp.asarray(v, dt) for v in leaves])


def _key(name: str, fallback: str) -> str:
    """A column-name-safe key: the name with runs of other characters as `_`."""
    k = re.sub(r"[^0-9A-Za-z_.-]+", "_", name).strip("_")
    return k or fallback


def tendon_keys(model) -> list[str]:
    """Column key of each tendon: its name, or `tendon<i>` (1-based) when unnamed."""
    out = []
    for t, n in enumerate(model.tendon_names):
        default = n == f"tendon {t + 1}" or not n
        out.append(f"tendon{t + 1}" if default else _key(n, f"tendon{t + 1}"))
    return out


def _joint_key(model, j: int) -> str | None:
    n = model.jnt_names[j]
    return None if (not n or n == f"joint {j + 1}") else _key(n, f"joint{j + 1}")


_QPOS_SUFFIX = {"free": ("x", "y", "z", "qw", "qx", "qy", "qz"), "ball": ("qw", "qx", "qy", "qz")}
_DOF_SUFFIX = {"free": ("vx", "vy", "vz", "wx", "wy", "wz"), "ball": ("wx", "wy", "wz")}


def qpos_names(model) -> list[str]:
    """(nq,) column names of qpos: hinge/slide the joint's name, ball/free JOINT_qw ...;
    `qpos<i>` for unnamed joints."""
    names = []
    for j, t in enumerate(model.jnt_type):
        k, adr = _joint_key(model, j), model.jnt_qposadr[j]
        suf = _QPOS_SUFFIX.get(t, ("",))
        for i, s in enumerate(suf):
            names.append(f"qpos{adr + i}" if k is None else (f"{k}_{s}" if s else k))
    return names


def dof_names(model) -> list[str]:
    """(nv,) names of the degrees of freedom (joint names; ball/free JOINT_wx ...)."""
    names = []
    for j, t in enumerate(model.jnt_type):
        k, adr = _joint_key(model, j), model.jnt_dofadr[j]
        suf = _DOF_SUFFIX.get(t, ("",))
        for i, s in enumerate(suf):
            names.append(f"dof{adr + i}" if k is None else (f"{k}_{s}" if s else k))
    return names


def wrap_labels(model) -> list[tuple[int, int, str]]:
    """Per wrap segment (model order): (tendon, 1-based wrap number within it, surface name)."""
    count: dict[int, int] = {}
    out = []
    for w in model.wrap_segments:
        count[w.tendon] = count.get(w.tendon, 0) + 1
        out.append((w.tendon, count[w.tendon], model.wrap_names[w.surface]))
    return out


# --------------------------------------------------------------------------- trajectories


class JointTrajectory(NamedTuple):
    """Joint trajectories to evaluate: B pieces of T samples each.

    Attributes:
        Q: (B, T, nq) qpos; each piece is one rollout.
        sweep_joint: (B,) joint index swept in each piece, -1 for a file trajectory.
        x: (B, T) abscissa of each piece: the swept joint's qpos (rad or length), or the
            file's time / sample index.
        xlabel: per piece, the abscissa's name (with unit) in plots.
        time: (T,) the file's time column or None.
        path: the trajectory file or None for sweeps.
    """

    Q: np.ndarray
    sweep_joint: np.ndarray
    x: np.ndarray
    xlabel: list[str]
    time: np.ndarray | None
    path: str | None


def sweep_range(model, j: int) -> tuple[float, float]:
    """(lo, hi) qpos range swept for hinge/slide joint j."""
    q0 = float(np.asarray(model.qpos0)[model.jnt_qposadr[j]])
    if model.jnt_limited[j]:
        lo, hi = (float(v) for v in np.asarray(model.jnt_range)[j])
        return lo, hi
    half = math.pi if model.jnt_type[j] == "hinge" else _SLIDE_SWEEP
    return q0 - half, q0 + half


def sweep_trajectory(model, samples: int, joints: str | None = None) -> JointTrajectory:
    """Each hinge/slide joint (or those in the comma list `joints`) swept over its range."""
    if not isinstance(samples, int) or samples < 2:
        raise ValueError(f"--samples: expected an integer >= 2, got {samples!r}")
    one_dof = [j for j, t in enumerate(model.jnt_type) if t in ("hinge", "slide")]
    if joints is not None:
        by_name = {model.jnt_names[j]: j for j in one_dof}
        chosen = []
        for name in (s.strip() for s in joints.split(",")):
            if name not in by_name:
                raise ValueError(
                    f"--joints: {name!r} is not a hinge or slide joint of the model; expected "
                    f"some of {sorted(by_name)}"
                )
            chosen.append(by_name[name])
        one_dof = chosen
    if not one_dof:
        raise ValueError("the model has no hinge or slide joint to sweep: give --trajectory")
    q0 = np.asarray(model.qpos0, dtype=np.float64)
    Q = np.repeat(q0[None, None], len(one_dof), axis=0).repeat(samples, axis=1)
    x = np.zeros((len(one_dof), samples))
    labels = []
    for b, j in enumerate(one_dof):
        lo, hi = sweep_range(model, j)
        x[b] = np.linspace(lo, hi, samples)
        Q[b, :, model.jnt_qposadr[j]] = x[b]
        unit = "deg" if model.jnt_type[j] == "hinge" else "length unit"
        labels.append(f"{model.jnt_names[j] or f'joint {j + 1}'} ({unit})")
    return JointTrajectory(Q, np.asarray(one_dof), x, labels, None, None)


def _column_map(model):
    """lower-case header name -> (qpos index, factor to qpos units, joint index)."""
    cols: dict[str, tuple[int, float, int]] = {}
    for i in range(model.nq):
        cols[f"qpos{i}"] = (i, 1.0, -1)
        cols[f"qpos_{i}"] = (i, 1.0, -1)
    for j, t in enumerate(model.jnt_type):
        name, adr = model.jnt_names[j], model.jnt_qposadr[j]
        if not name or name == f"joint {j + 1}":
            continue
        if t in ("hinge", "slide"):
            cols[name.lower()] = (adr, 1.0, j)
            if t == "hinge":
                cols[f"{name}_rad".lower()] = (adr, 1.0, j)
                cols[f"{name}_deg".lower()] = (adr, math.pi / 180.0, j)
        else:
            for i, s in enumerate(_QPOS_SUFFIX[t]):
                cols[f"{name}_{s}".lower()] = (adr + i, 1.0, j)
    return cols


def load_qpos_csv(path: str | Path, model) -> JointTrajectory:
    """Reads a joint trajectory (one sample a row) for `model`.

    Format: comma-separated UTF-8 (a BOM is ignored), `#` comments and blank lines skipped.
    The first line is a header when none of its cells is a number. Without a header every row
    holds nq numbers in MuJoCo's qpos order. A header names the columns (any order, case
    ignored): a hinge or slide joint by its name (qpos units: rad or length unit; `JOINT_deg`
    in degrees), a ball joint's `JOINT_qw, JOINT_qx, JOINT_qy, JOINT_qz`, a free joint's
    `JOINT_x, JOINT_y, JOINT_z` and quaternion, `qpos<i>` for qpos index i (0-based), and an
    optional `time` (or `t`); joints not named keep their qpos0. Quaternions are normalised
    (they must be unit to 1e-3). Errors name the file, line (1-based) and column.

    Returns:
        A `JointTrajectory` with one piece (B = 1).
    """
    from wrapjax._src.io.trajectory_csv import _cells, _content_lines, _is_number

    where = str(path)
    raw = Path(path).read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where}: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    lines = list(_content_lines(text))
    if not lines:
        raise ValueError(f"{where}: no samples (the file is empty or only comments)")
    first_no, first = lines[0]
    cells = _cells(first)
    header = not any(_is_number(c) for c in cells)
    q0 = np.asarray(model.qpos0, dtype=np.float64)
    time_col = None
    if header:
        cmap = _column_map(model)
        targets: list[tuple[int, float]] = []
        seen: dict[int, str] = {}
        joints_given: dict[int, set[int]] = {}
        for c, name in enumerate(cells):
            low = name.lower()
            if low in ("time", "t", "time_s"):
                if time_col is not None:
                    raise ValueError(f"{where}: line {first_no}, column {c + 1}: a second time")
                time_col = c
                targets.append((-1, 1.0))
                continue
            if low not in cmap:
                raise ValueError(
                    f"{where}: line {first_no}, column {c + 1} ({name!r}): not a joint of the "
                    f"model; expected hinge/slide joint names {_one_dof_names(model)}, JOINT_qw.. "
                    f"for ball/free joints, qpos0..qpos{model.nq - 1} or time"
                )
            i, f, j = cmap[low]
            if i in seen:
                raise ValueError(
                    f"{where}: line {first_no}, column {c + 1} ({name!r}): qpos {i} already "
                    f"given by column {seen[i]!r}"
                )
            seen[i] = name
            targets.append((i, f))
            jj = j if j >= 0 else _joint_of_qpos(model, i)
            joints_given.setdefault(jj, set()).add(i)
        for j, given in joints_given.items():
            t, adr = model.jnt_type[j], model.jnt_qposadr[j]
            if t in ("ball", "free"):
                quat = set(range(adr + (3 if t == "free" else 0), adr + (7 if t == "free" else 4)))
                if given & quat and not quat <= given:
                    raise ValueError(
                        f"{where}: line {first_no}: {t} joint {model.jnt_names[j]!r}: give all "
                        f"four quaternion columns (qw, qx, qy, qz) or none"
                    )
        data_lines = lines[1:]
        ncol = len(cells)
    else:
        targets = [(i, 1.0) for i in range(model.nq)]
        data_lines = lines
        ncol = model.nq
    if not data_lines:
        raise ValueError(f"{where}: no samples after the header")
    T = len(data_lines)
    vals = np.empty((T, ncol))
    line_of = np.empty(T, dtype=int)
    for r, (no, content) in enumerate(data_lines):
        row = _cells(content)
        if len(row) != ncol:
            what = "the header's" if header else f"nq = {model.nq} (qpos order, no header)"
            raise ValueError(f"{where}: line {no}: {len(row)} columns, expected {ncol} ({what})")
        for c, cell in enumerate(row):
            try:
                v = float(cell)
            except ValueError:
                col = f" ({cells[c]!r})" if header else ""
                raise ValueError(
                    f"{where}: line {no}, column {c + 1}{col}: {cell!r} is not a number"
                ) from None
            if not math.isfinite(v):
                raise ValueError(f"{where}: line {no}, column {c + 1}: non-finite value {cell!r}")
            vals[r, c] = v
        line_of[r] = no
    Q = np.repeat(q0[None], T, axis=0)
    for c, (i, f) in enumerate(targets):
        if i >= 0:
            Q[:, i] = vals[:, c] * f
    time = vals[:, time_col] if time_col is not None else None
    if time is not None and T > 1 and not np.all(np.diff(time) > 0):
        k = int(np.argmax(~(np.diff(time) > 0))) + 1
        raise ValueError(f"{where}: line {line_of[k]}: time is not strictly increasing")
    _normalise_quaternions(model, Q, where, line_of)
    _warn_out_of_range(model, Q, where, line_of)
    x = time if time is not None else np.arange(T, dtype=np.float64)
    return JointTrajectory(
        Q[None], np.array([-1]), x[None], ["time" if time is not None else "sample"], time, where
    )


def _one_dof_names(model) -> list[str]:
    return [
        n for n, t in zip(model.jnt_names, model.jnt_type, strict=True) if t in ("hinge", "slide")
    ]


def _joint_of_qpos(model, i: int) -> int:
    adr = model.jnt_qposadr
    return max(j for j in range(model.njnt) if adr[j] <= i)


def _normalise_quaternions(model, Q, where, line_of) -> None:
    for j, t in enumerate(model.jnt_type):
        if t not in ("ball", "free"):
            continue
        a = model.jnt_qposadr[j] + (3 if t == "free" else 0)
        n = np.linalg.norm(Q[:, a : a + 4], axis=1)
        bad = np.abs(n - 1.0) > _QUAT_TOL
        if bad.any():
            r = int(np.argmax(bad))
            raise ValueError(
                f"{where}: line {line_of[r]}: joint {model.jnt_names[j]!r}: quaternion norm "
                f"{n[r]:.6g}, expected 1 (to {_QUAT_TOL:g})"
            )
        Q[:, a : a + 4] /= n[:, None]


def _warn_out_of_range(model, Q, where, line_of) -> None:
    rng = np.asarray(model.jnt_range, dtype=np.float64)
    for j, t in enumerate(model.jnt_type):
        if t not in ("hinge", "slide") or not model.jnt_limited[j]:
            continue
        v = Q[:, model.jnt_qposadr[j]]
        out = (v < rng[j, 0] - 1e-12) | (v > rng[j, 1] + 1e-12)
        if out.any():
            r = int(np.argmax(out))
            print(
                f"wrapjax tendons: {where}: joint {model.jnt_names[j]!r} outside its range "
                f"[{rng[j, 0]:g}, {rng[j, 1]:g}] on {int(out.sum())} rows (first: line "
                f"{line_of[r]}, {v[r]:g})",
                file=sys.stderr,
            )


# --------------------------------------------------------------------------- computation


class TendonAnalysis(NamedTuple):
    """Carried and memoryless tendon kinematics along B pieces of T samples (NumPy arrays).

    Attributes:
        length: (B, T, ntendon) lengths on the carried path, length unit.
        moment_arm: (B, T, ntendon, nv) -dL/dqvel on the carried path (= -ten_J).
        valid: (B, T, ntendon) the carried path is valid and trustworthy.
        side, turns, angle: (B, T, nwrap) carried wrap state (angle in rad).
        mujoco_side, mujoco_turns: (B, T, nwrap) MuJoCo's memoryless state at each q.
        mujoco_length: (B, T, ntendon) length on MuJoCo's memoryless path.
        mujoco_moment_arm: (B, T, ntendon, nv) moment arm on MuJoCo's memoryless path.
        differs: (B, T, ntendon) some wrap of the tendon has another side or turn count in
            MuJoCo's memoryless state than in the carried one.
    """

    length: np.ndarray
    moment_arm: np.ndarray
    valid: np.ndarray
    side: np.ndarray
    turns: np.ndarray
    angle: np.ndarray
    mujoco_side: np.ndarray
    mujoco_turns: np.ndarray
    mujoco_length: np.ndarray
    mujoco_moment_arm: np.ndarray
    differs: np.ndarray


def _analyse_one(model, Q, max_step_rad):
    import jax

    import wrapjax as wj
    from wrapjax._src.kernels.surface import WrapSegmentState
    from wrapjax._src.tendon.paths import tendon_jacobian, tendon_lengths

    _, out = wj.tendon_rollout(model, Q, wj.tendon_state(model, Q[0]), max_step_rad=max_step_rad)
    mem = jax.vmap(lambda q: wj.tendon_state(model, q))(Q)

    def on_mem(q, s):
        st = WrapSegmentState(*s)
        return tendon_lengths(model, q, st).length, tendon_jacobian(model, q, st)

    Lm, Jm = jax.vmap(on_mem)(Q, tuple(mem))
    return out, mem, Lm, Jm


def analyse(model, traj: JointTrajectory, max_step_rad: float = 0.5 * math.pi) -> TendonAnalysis:
    """Runs the carried rollout and MuJoCo's memoryless choice on every piece of `traj`."""
    import jax

    if not max_step_rad > 0:
        raise ValueError(f"--max-step-rad: expected > 0, got {max_step_rad}")
    fn = _JITTED.get("analyse")
    if fn is None:
        fn = jax.jit(jax.vmap(_analyse_one, in_axes=(None, 0, None)))
        _JITTED["analyse"] = fn
    Q = jax.numpy.asarray(traj.Q, model.body_pos.dtype)
    out, mem, Lm, Jm = jax.tree_util.tree_map(np.asarray, fn(model, Q, max_step_rad))
    nt = model.ntendon
    B, T = traj.Q.shape[:2]
    wdiff = (out.side != mem.side) | (out.turns != mem.turns)  # (B, T, nwrap)
    differs = np.zeros((B, T, nt), bool)
    for k, w in enumerate(model.wrap_segments):
        differs[..., w.tendon] |= wdiff[..., k]
    return TendonAnalysis(
        length=out.length,
        moment_arm=-out.jacobian,
        valid=out.valid,
        side=out.side,
        turns=out.turns,
        angle=out.angle,
        mujoco_side=mem.side,
        mujoco_turns=mem.turns,
        mujoco_length=Lm,
        mujoco_moment_arm=-Jm,
        differs=differs,
    )


def state_label(side: int, turns: int) -> str:
    """The text of a wrap state: 0 (straight), +1 or -1 (side), with the turns when not 0."""
    s = "0" if side == 0 else ("+1" if side > 0 else "-1")
    return s if turns == 0 else f"{s} (+{turns} turns)" if turns > 0 else f"{s} ({turns} turns)"


def state_changes(model, res: TendonAnalysis) -> list[list[dict]]:
    """Per tendon, the carried state changes: dicts with piece, sample (within the piece),
    wrap (1-based within the tendon), surface, from / to ({"side", "turns"})."""
    labels = wrap_labels(model)
    out: list[list[dict]] = [[] for _ in range(model.ntendon)]
    B = res.side.shape[0]
    for k, (t, j, surf) in enumerate(labels):
        for b in range(B):
            s, n = res.side[b, :, k], res.turns[b, :, k]
            idx = np.flatnonzero((s[1:] != s[:-1]) | (n[1:] != n[:-1])) + 1
            for i in idx:
                out[t].append(
                    {
                        "piece": b,
                        "sample": int(i),
                        "wrap": j,
                        "surface": surf,
                        "from": {"side": int(s[i - 1]), "turns": int(n[i - 1])},
                        "to": {"side": int(s[i]), "turns": int(n[i])},
                    }
                )
    for ch in out:
        ch.sort(key=lambda c: (c["piece"], c["sample"], c["wrap"]))
    return out


# --------------------------------------------------------------------------- output


def _columns(model, traj: JointTrajectory, res: TendonAnalysis):
    """(names, (B*T,) numeric columns) of the CSV, pieces one after the other (sweeps: the
    text column `sweep_joint` is inserted after `sample` when written)."""
    B, T = traj.Q.shape[:2]
    flat = lambda a: a.reshape(B * T, *a.shape[2:])  # noqa: E731
    names = ["sample"]
    cols = [np.arange(B * T)]
    if traj.path is not None and traj.time is not None:
        names.append("time")
        cols.append(traj.time)
    Q = flat(traj.Q)
    for i, n in enumerate(qpos_names(model)):
        names.append(n)
        cols.append(Q[:, i])
    dofs = dof_names(model)
    labels = wrap_labels(model)
    for t, key in enumerate(tendon_keys(model)):
        names += [f"length_{key}", f"valid_{key}", f"mujoco_differs_{key}", f"mujoco_length_{key}"]
        cols += [flat(res.length)[:, t], flat(res.valid)[:, t], flat(res.differs)[:, t],
                 flat(res.mujoco_length)[:, t]]  # fmt: skip
        for d, dn in enumerate(dofs):
            names.append(f"moment_arm_{key}_{dn}")
            cols.append(flat(res.moment_arm)[:, t, d])
        for d, dn in enumerate(dofs):
            names.append(f"mujoco_moment_arm_{key}_{dn}")
            cols.append(flat(res.mujoco_moment_arm)[:, t, d])
        for k, (tt, j, _) in enumerate(labels):
            if tt != t:
                continue
            w = f"{key}_w{j}"
            names += [f"side_{w}", f"turns_{w}", f"angle_rad_{w}", f"mujoco_side_{w}"]
            cols += [flat(res.side)[:, k], flat(res.turns)[:, k], flat(res.angle)[:, k],
                     flat(res.mujoco_side)[:, k]]  # fmt: skip
    return names, cols


def summary(model, traj: JointTrajectory, res: TendonAnalysis) -> dict:
    """Per tendon: samples where MuJoCo's memoryless path differs, valid samples, changes."""
    changes = state_changes(model, res)
    T = traj.Q.shape[1]
    pieces = []
    for b in range(traj.Q.shape[0]):
        j = int(traj.sweep_joint[b])
        pieces.append({"piece": b, "sweep_joint": model.jnt_names[j] if j >= 0 else None,
                       "first_sample": b * T, "samples": T})  # fmt: skip
    tendons = []
    for t, key in enumerate(tendon_keys(model)):
        ch = [
            {**c, "sample": c["piece"] * T + c["sample"],
             "sweep_joint": pieces[c["piece"]]["sweep_joint"]}
            for c in changes[t]
        ]  # fmt: skip
        for c in ch:
            del c["piece"]
        tendons.append(
            {
                "tendon": t + 1,
                "name": key,
                "mujoco_differs_samples": int(res.differs[..., t].sum()),
                "valid_samples": int(res.valid[..., t].sum()),
                "state_changes": ch,
            }
        )
    return {"pieces": pieces, "tendons": tendons}


def format_summary(model, summ: dict, total: int) -> str:
    """The summary as text lines (for stderr)."""
    lines = [
        "tendon summary ("
        + MOMENT_ARM_NOTE
        + "); 'mujoco differs': samples where MuJoCo's memoryless path is not the carried one:"
    ]
    for t in summ["tendons"]:
        lines.append(
            f"  tendon {t['tendon']} ({t['name']}): mujoco differs on {t['mujoco_differs_samples']}"
            f" of {total} samples, valid {t['valid_samples']}, {len(t['state_changes'])} state "
            f"changes"
        )
        for c in t["state_changes"]:
            fr, to = c["from"], c["to"]
            where = f" (sweep {c['sweep_joint']})" if c.get("sweep_joint") else ""
            lines.append(
                f"    sample {c['sample']}{where}, wrap {c['wrap']} ({c['surface']}): "
                f"{state_label(fr['side'], fr['turns'])} -> {state_label(to['side'], to['turns'])}"
            )
    return "\n".join(lines) + "\n"


def _json_doc(model, source, traj, res, summ) -> dict:
    B, T = traj.Q.shape[:2]
    flat = lambda a: np.asarray(a).reshape(B * T, *a.shape[2:])  # noqa: E731
    labels = wrap_labels(model)
    doc = {
        "model": str(source),
        "moment_arm_convention": MOMENT_ARM_NOTE,
        "qpos_names": qpos_names(model),
        "dof_names": dof_names(model),
        "trajectory": traj.path if traj.path is not None else "sweep",
        "sample": np.arange(B * T),
        "qpos": flat(traj.Q),
    }
    if traj.time is not None:
        doc["time"] = traj.time
    if traj.path is None:
        doc["sweep_joint"] = [model.jnt_names[int(traj.sweep_joint[b])] for b in range(B)]
    tendons = []
    for t, key in enumerate(tendon_keys(model)):
        wraps = []
        for k, (tt, j, surf) in enumerate(labels):
            if tt == t:
                wraps.append({"wrap": j, "surface": surf, "side": flat(res.side)[:, k],
                              "turns": flat(res.turns)[:, k], "angle_rad": flat(res.angle)[:, k],
                              "mujoco_side": flat(res.mujoco_side)[:, k],
                              "mujoco_turns": flat(res.mujoco_turns)[:, k]})  # fmt: skip
        tendons.append(
            {
                "tendon": t + 1,
                "name": key,
                "length": flat(res.length)[:, t],
                "moment_arm": flat(res.moment_arm)[:, t],
                "valid": flat(res.valid)[:, t].astype(int),
                "mujoco_differs": flat(res.differs)[:, t].astype(int),
                "mujoco_length": flat(res.mujoco_length)[:, t],
                "mujoco_moment_arm": flat(res.mujoco_moment_arm)[:, t],
                "wraps": wraps,
            }
        )
    doc["tendons"] = tendons
    doc["summary"] = summ
    return doc


def run(args) -> int:
    """Runs the sub-command; returns 0."""
    from wrapjax._src.io.report import format_csv_rows, write_json_columns

    if (args.model is None) == (args.myo is None):
        raise ValueError("give either MODEL.xml or --myo elbow|finger (not both)")
    source = myo_model_path(args.myo) if args.myo else Path(args.model)
    if not args.myo and not source.is_file():
        if source.exists():
            raise ValueError(f"{source}: not a file")
        raise ValueError(f"{source}: no such MJCF file")
    model = load_model(source, float32=getattr(args, "float32", False))
    if model.ntendon == 0:
        raise ValueError(f"{source}: the model has no tendon")
    if args.trajectory is not None:
        if args.joints is not None:
            raise ValueError("--joints applies to the default sweep, not to --trajectory")
        traj = load_qpos_csv(args.trajectory, model)
    else:
        traj = sweep_trajectory(model, args.samples, args.joints)
    res = analyse(model, traj, args.max_step_rad)
    summ = summary(model, traj, res)
    B, T = traj.Q.shape[:2]
    out = sys.stdout
    if args.json:
        write_json_columns(out, _json_doc(model, source, traj, res, summ))
        out.write("\n")
    else:
        names, cols = _columns(model, traj, res)
        text = format_csv_rows(cols)
        if traj.path is None:  # the swept joint by name, after the sample index
            names.insert(1, "sweep_joint")
            jn = [_key(model.jnt_names[int(j)], f"joint{int(j) + 1}") for j in traj.sweep_joint]
            rows = text.splitlines()
            text = "".join(
                f"{r.split(',', 1)[0]},{jn[i // T]},{r.split(',', 1)[1]}\n"
                for i, r in enumerate(rows)
            )
        out.write(",".join(names) + "\n")
        out.write(text)
        if not args.quiet:
            print(format_summary(model, summ, B * T), file=sys.stderr, end="")
    out.flush()
    if not args.no_plots:
        from wrapjax._src.viz.tendon_plots import plot_tendons

        outdir = Path(args.out_dir)
        outdir.mkdir(parents=True, exist_ok=True)
        written = plot_tendons(model, traj, res, outdir, stem=source.stem, unit=args.units)
        if not args.quiet:
            print("wrote " + ", ".join(str(p) for p in written), file=sys.stderr)
    return 0
