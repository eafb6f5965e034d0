"""Tendon analysis of a `Model` along joint trajectories: carried path next to MuJoCo's.

`sweep_trajectory(model, samples)` sweeps each hinge / slide joint over its range (`jnt_range`
where limited, else qpos0 +- pi rad / +- 0.1 length unit; or a range given per joint) with
every other joint at qpos0. `analyse_tendons(model, traj)` runs, on every piece of a
`JointTrajectory`, one `tendon_rollout` (the wrap state carried from the piece's first sample,
where it is MuJoCo's own choice) and, at every sample, MuJoCo's memoryless state
(`tendon_state` at that q, which reproduces MuJoCo's choice) with the length and moment arm on
that memoryless path. `tendon_state_changes` lists where the carried state changes and
`summary` counts, per tendon, the samples where MuJoCo's memoryless path differs from the
carried one.

Moment arm = -dL/dq (the biomechanical convention), i.e. minus MuJoCo's `ten_J` (dL/dqvel):
for a hinge in length unit per rad (a length), for a slide dimensionless.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from wrapjax._src.tendon.rollout import DEFAULT_MAX_STEP_RAD
from wrapjax._src.tree.model import Model

__all__ = [
    "DEFAULT_SAMPLES",
    "MOMENT_ARM_NOTE",
    "JointTrajectory",
    "TendonAnalysis",
    "TendonStateChange",
    "analyse_tendons",
    "dof_names",
    "qpos_names",
    "tendon_state_changes",
    "state_label",
    "summary",
    "sweep_range",
    "sweep_trajectory",
    "tendon_keys",
    "wrap_labels",
]

DEFAULT_SAMPLES = 201
SLIDE_SWEEP = 0.1  # +- length unit around qpos0 for an unlimited slide joint
MOMENT_ARM_NOTE = (
    "moment_arm = -dL/dq (biomechanical convention) = -ten_J; hinge: length unit per rad, "
    "slide: dimensionless"
)
QPOS_SUFFIX = {"free": ("x", "y", "z", "qw", "qx", "qy", "qz"), "ball": ("qw", "qx", "qy", "qz")}
DOF_SUFFIX = {"free": ("vx", "vy", "vz", "wx", "wy", "wz"), "ball": ("wx", "wy", "wz")}
_JITTED: dict = {}


def _check_model(model) -> None:
    if not isinstance(model, Model):
        raise TypeError(f"model: expected a wrapjax.Model, got {type(model).__name__}")


# --------------------------------------------------------------------------- names


def column_key(name: str, fallback: str) -> str:
    """A column-name-safe key: the name with runs of other characters as `_`."""
    k = re.sub(r"[^0-9A-Za-z_.-]+", "_", name).strip("_")
    return k or fallback


def tendon_keys(model: Model) -> list[str]:
    """Column key of each tendon: its name, or `tendon<i>` (1-based) when unnamed."""
    out = []
    for t, n in enumerate(model.tendon_names):
        default = n == f"tendon {t + 1}" or not n
        out.append(f"tendon{t + 1}" if default else column_key(n, f"tendon{t + 1}"))
    return out


def _joint_key(model: Model, j: int) -> str | None:
    n = model.jnt_names[j]
    return None if (not n or n == f"joint {j + 1}") else column_key(n, f"joint{j + 1}")


def qpos_names(model: Model) -> list[str]:
    """(nq,) column names of qpos: hinge/slide the joint's name, ball/free JOINT_qw ...;
    `qpos<i>` for unnamed joints."""
    names = []
    for j, t in enumerate(model.jnt_type):
        k, adr = _joint_key(model, j), model.jnt_qposadr[j]
        suf = QPOS_SUFFIX.get(t, ("",))
        for i, s in enumerate(suf):
            names.append(f"qpos{adr + i}" if k is None else (f"{k}_{s}" if s else k))
    return names


def dof_names(model: Model) -> list[str]:
    """(nv,) names of the degrees of freedom (joint names; ball/free JOINT_wx ...)."""
    names = []
    for j, t in enumerate(model.jnt_type):
        k, adr = _joint_key(model, j), model.jnt_dofadr[j]
        suf = DOF_SUFFIX.get(t, ("",))
        for i, s in enumerate(suf):
            names.append(f"dof{adr + i}" if k is None else (f"{k}_{s}" if s else k))
    return names


def wrap_labels(model: Model) -> list[tuple[int, int, str]]:
    """Per wrap segment (model order): (tendon index 0-based, 1-based wrap number within the
    tendon, surface name)."""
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
        Q: (B, T, nq) qpos (rad for hinges, length unit for slides); each piece is one
            rollout.
        sweep_joint: (B,) joint index swept in each piece, -1 for a file / given trajectory.
        x: (B, T) abscissa of each piece: the swept joint's qpos (rad or length unit), or the
            file's time / the sample index.
        xlabel: per piece, the abscissa's name with its unit as plotted (hinges in deg).
        time: (T,) the file's time column or None.
        path: the trajectory file or None.
    """

    Q: np.ndarray
    sweep_joint: np.ndarray
    x: np.ndarray
    xlabel: list[str]
    time: np.ndarray | None
    path: str | None


def sweep_range(model: Model, j: int) -> tuple[float, float]:
    """(lo, hi) qpos range swept for hinge/slide joint j: `jnt_range` where the joint is
    limited, else qpos0 +- pi rad (hinge) or +- 0.1 length unit (slide)."""
    q0 = float(np.asarray(model.qpos0)[model.jnt_qposadr[j]])
    if model.jnt_limited[j]:
        lo, hi = (float(v) for v in np.asarray(model.jnt_range)[j])
        return lo, hi
    half = math.pi if model.jnt_type[j] == "hinge" else SLIDE_SWEEP
    return q0 - half, q0 + half


def sweep_trajectory(
    model: Model,
    samples: int = DEFAULT_SAMPLES,
    joints: str | Sequence[str] | None = None,
    *,
    ranges: Mapping[str, tuple[float, float]] | None = None,
) -> JointTrajectory:
    """Each hinge/slide joint (or those named in `joints`) swept over its range.

    Args:
        model: the model.
        samples: samples per swept joint (>= 2), evenly spaced, both ends included.
        joints: the joints to sweep, a sequence of names or one comma-separated string
            (default: every hinge and slide joint, in model order).
        ranges: per joint name, the (lo, hi) qpos range to sweep (rad / length unit) instead
            of `sweep_range` (which may lie outside `jnt_range`: nothing is clipped).

    Returns:
        A `JointTrajectory` with one piece per swept joint (B = number of joints, T =
        `samples`), every other joint at qpos0.
    """
    _check_model(model)
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 2:
        raise ValueError(f"samples: expected an integer >= 2, got {samples!r}")
    samples = int(samples)
    one_dof = [j for j, t in enumerate(model.jnt_type) if t in ("hinge", "slide")]
    by_name = {model.jnt_names[j]: j for j in one_dof}
    if joints is not None:
        names = joints.split(",") if isinstance(joints, str) else list(joints)
        chosen = []
        for name in (str(s).strip() for s in names):
            if name not in by_name:
                raise ValueError(
                    f"joints: {name!r} is not a hinge or slide joint of the model; expected "
                    f"some of {sorted(by_name)}"
                )
            chosen.append(by_name[name])
        one_dof = chosen
    ranges = dict(ranges or {})
    for name, r in ranges.items():
        if name not in by_name or by_name[name] not in one_dof:
            raise ValueError(f"ranges: {name!r} is not one of the swept joints {sorted(by_name)}")
        lo, hi = (float(v) for v in r)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo != hi):
            raise ValueError(f"ranges[{name!r}]: expected finite lo != hi, got {tuple(r)}")
    if not one_dof:
        raise ValueError("the model has no hinge or slide joint to sweep: give a trajectory")
    q0 = np.asarray(model.qpos0, dtype=np.float64)
    Q = np.repeat(q0[None, None], len(one_dof), axis=0).repeat(samples, axis=1)
    x = np.zeros((len(one_dof), samples))
    labels = []
    for b, j in enumerate(one_dof):
        name = model.jnt_names[j]
        lo, hi = ranges.get(name, sweep_range(model, j))
        x[b] = np.linspace(float(lo), float(hi), samples)
        Q[b, :, model.jnt_qposadr[j]] = x[b]
        unit = "deg" if model.jnt_type[j] == "hinge" else "length unit"
        labels.append(f"{name or f'joint {j + 1}'} ({unit})")
    return JointTrajectory(Q, np.asarray(one_dof), x, labels, None, None)


def as_joint_trajectory(model: Model, traj) -> JointTrajectory:
    """A `JointTrajectory` as is, or array-like qpos (T, nq) / (B, T, nq) as one with the
    sample index as abscissa."""
    if isinstance(traj, JointTrajectory):
        Q = np.asarray(traj.Q, dtype=np.float64)
        if Q.ndim != 3 or Q.shape[2] != model.nq or Q.shape[1] < 1:
            raise ValueError(f"traj.Q: expected shape (B, T, {model.nq}), got {Q.shape}")
        return traj
    Q = np.asarray(traj, dtype=np.float64)
    if Q.ndim == 2:
        Q = Q[None]
    if Q.ndim != 3 or Q.shape[2] != model.nq or Q.shape[1] < 1:
        raise ValueError(
            f"traj: expected a JointTrajectory or qpos of shape (T, {model.nq}) or "
            f"(B, T, {model.nq}), got shape {np.shape(traj)}"
        )
    B, T = Q.shape[:2]
    x = np.broadcast_to(np.arange(T, dtype=np.float64), (B, T)).copy()
    return JointTrajectory(Q, np.full(B, -1), x, ["sample"] * B, None, None)


# --------------------------------------------------------------------------- computation


class TendonAnalysis(NamedTuple):
    """Carried and memoryless tendon kinematics along B pieces of T samples (NumPy arrays).

    Attributes:
        length: (B, T, ntendon) lengths on the carried path, length unit.
        moment_arm: (B, T, ntendon, nv) -dL/dqvel on the carried path (= -ten_J): length
            unit per rad about a hinge dof, dimensionless for a slide.
        valid: (B, T, ntendon) the carried path is valid and its history trustworthy.
        side, turns: (B, T, nwrap) carried wrap state (wrap order: `Model.wrap_segments`):
            side 0 straight, +1 / -1 wrapped; turns = completed extra revolutions.
        angle: (B, T, nwrap) carried wrap angle, rad.
        mujoco_side, mujoco_turns: (B, T, nwrap) MuJoCo's memoryless state at each q.
        mujoco_length: (B, T, ntendon) length on MuJoCo's memoryless path (MuJoCo's
            `ten_length`).
        mujoco_moment_arm: (B, T, ntendon, nv) moment arm on MuJoCo's memoryless path
            (-`ten_J`).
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
    import jax.numpy as jnp

    from wrapjax._src.tendon.paths import tendon_kinematics_batch
    from wrapjax._src.tendon.rollout import TendonState, tendon_rollout, tendon_state

    _, out = tendon_rollout(model, Q, tendon_state(model, Q[0]), max_step_rad=max_step_rad)
    # MuJoCo's memoryless choice at every sample and its lengths / ten_J in one pass.
    k = tendon_kinematics_batch(model, jnp.asarray(Q, model.body_pos.dtype))
    return out, TendonState(*k.state), k.lengths.length, k.jacobian


def analyse_tendons(
    model: Model, traj, max_step_rad: float = DEFAULT_MAX_STEP_RAD
) -> TendonAnalysis:
    """The carried rollout and MuJoCo's memoryless choice on every piece of `traj`.

    Each piece is one `tendon_rollout` from `tendon_state(model, Q[b, 0])` (MuJoCo's choice at
    the first sample); the pieces run in one jitted, vmapped call (compiled once per model
    structure and trajectory shape).

    Args:
        model: the model (float32 or float64 arrays; the computation uses their dtype).
        traj: a `JointTrajectory` (from `sweep_trajectory` or `load_qpos_csv`), or qpos of
            shape (T, nq) or (B, T, nq).
        max_step_rad: largest accepted wrap-angle change per sample (rad, > 0) before a
            wrap's history is marked untrustworthy (its tendon invalid from there on).

    Returns:
        The `TendonAnalysis` ((B, T, ...) NumPy arrays).
    """
    import jax

    _check_model(model)
    if model.ntendon == 0:
        raise ValueError("model: the model has no tendon")
    if isinstance(max_step_rad, bool) or not (
        isinstance(max_step_rad, (int, float, np.integer, np.floating)) and max_step_rad > 0
    ):
        raise ValueError(f"max_step_rad: expected a number > 0, got {max_step_rad!r}")
    traj = as_joint_trajectory(model, traj)
    if not np.all(np.isfinite(traj.Q)):
        raise ValueError("traj.Q: non-finite qpos")
    fn = _JITTED.get("analyse")
    if fn is None:
        fn = jax.jit(jax.vmap(_analyse_one, in_axes=(None, 0, None)))
        _JITTED["analyse"] = fn
    Q = jax.numpy.asarray(traj.Q, model.body_pos.dtype)
    out, mem, Lm, Jm = jax.tree_util.tree_map(np.asarray, fn(model, Q, float(max_step_rad)))
    B, T = traj.Q.shape[:2]
    wdiff = (out.side != mem.side) | (out.turns != mem.turns)  # (B, T, nwrap)
    differs = np.zeros((B, T, model.ntendon), bool)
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


# --------------------------------------------------------------------------- state changes


class TendonStateChange(NamedTuple):
    """One change of a carried wrap state between samples `sample - 1` and `sample`.

    Attributes:
        piece: the piece of the trajectory (0-based).
        sample: the first sample (0-based, within the piece) in the new state.
        segment: the wrap segment (0-based index into `Model.wrap_segments`).
        wrap: the wrap's number within its tendon (1-based).
        surface: the wrap surface's name.
        side_from, turns_from: the state at `sample - 1`.
        side_to, turns_to: the state at `sample`.
    """

    piece: int
    sample: int
    segment: int
    wrap: int
    surface: str
    side_from: int
    turns_from: int
    side_to: int
    turns_to: int


def state_label(side: int, turns: int) -> str:
    """The text of a wrap state: 0 (straight), +1 or -1 (side), with the turns when not 0."""
    s = "0" if side == 0 else ("+1" if side > 0 else "-1")
    return s if turns == 0 else f"{s} (+{turns} turns)" if turns > 0 else f"{s} ({turns} turns)"


def tendon_state_changes(model: Model, res: TendonAnalysis) -> list[list[TendonStateChange]]:
    """Per tendon (0-based list index), its carried state changes, sorted by (piece, sample,
    wrap)."""
    labels = wrap_labels(model)
    out: list[list[TendonStateChange]] = [[] for _ in range(model.ntendon)]
    side, turns = np.asarray(res.side), np.asarray(res.turns)
    for k, (t, j, surf) in enumerate(labels):
        for b in range(side.shape[0]):
            s, n = side[b, :, k], turns[b, :, k]
            for i in np.flatnonzero((s[1:] != s[:-1]) | (n[1:] != n[:-1])) + 1:
                out[t].append(
                    TendonStateChange(
                        b, int(i), k, j, surf, int(s[i - 1]), int(n[i - 1]), int(s[i]), int(n[i])
                    )  # fmt: skip
                )
    for ch in out:
        ch.sort(key=lambda c: (c.piece, c.sample, c.wrap))
    return out


def summary(model: Model, traj: JointTrajectory, res: TendonAnalysis) -> dict:
    """A JSON-ready summary: the pieces (swept joint, first sample in the flattened order,
    samples) and per tendon (numbered from 1) the samples where MuJoCo's memoryless path
    differs, the valid samples and the state changes (sample in the flattened B * T order,
    wrap 1-based, surface, from / to {"side", "turns"}, sweep_joint)."""
    traj = as_joint_trajectory(model, traj)
    changes = tendon_state_changes(model, res)
    T = traj.Q.shape[1]
    pieces = []
    for b in range(traj.Q.shape[0]):
        j = int(traj.sweep_joint[b])
        pieces.append({"piece": b, "sweep_joint": model.jnt_names[j] if j >= 0 else None,
                       "first_sample": b * T, "samples": T})  # fmt: skip
    tendons = []
    for t, key in enumerate(tendon_keys(model)):
        ch = [
            {"sample": c.piece * T + c.sample, "wrap": c.wrap, "surface": c.surface,
             "from": {"side": c.side_from, "turns": c.turns_from},
             "to": {"side": c.side_to, "turns": c.turns_to},
             "sweep_joint": pieces[c.piece]["sweep_joint"]}
            for c in changes[t]
        ]  # fmt: skip
        tendons.append(
            {
                "tendon": t + 1,
                "name": key,
                "mujoco_differs_samples": int(np.asarray(res.differs)[..., t].sum()),
                "valid_samples": int(np.asarray(res.valid)[..., t].sum()),
                "state_changes": ch,
            }
        )
    return {"pieces": pieces, "tendons": tendons}
