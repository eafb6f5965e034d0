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

This module is argument parsing and I/O: the computation is the library's
(`wrapjax.sweep_trajectory`, `wrapjax.load_qpos_csv`, `wrapjax.analyse_tendons`,
`wrapjax.tendon_state_changes`, `wrapjax.plot_tendons`), re-exported here under the former
names (`analyse`, `state_changes`, ...) for the other sub-commands and the benchmarks.
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np

# The analysis lives in the library; these names stay importable from here.
from wrapjax._src.io.qpos_csv import QposRangeWarning, load_qpos_csv
from wrapjax._src.tendon.analysis import (
    DEFAULT_SAMPLES,
    MOMENT_ARM_NOTE,
    JointTrajectory,
    TendonAnalysis,
    analyse_tendons,
    dof_names,
    qpos_names,
    state_label,
    summary,
    sweep_range,
    sweep_trajectory,
    tendon_keys,
    tendon_state_changes,
    wrap_labels,
)
from wrapjax._src.tendon.analysis import column_key as _key

__all__ = [
    "DEFAULT_SAMPLES",
    "MOMENT_ARM_NOTE",
    "JointTrajectory",
    "TendonAnalysis",
    "add_parser",
    "analyse",
    "dof_names",
    "format_summary",
    "load_model",
    "load_qpos_csv",
    "myo_model_path",
    "qpos_names",
    "run",
    "state_changes",
    "state_label",
    "summary",
    "sweep_range",
    "sweep_trajectory",
    "tendon_keys",
    "wrap_labels",
]

_MYO = {
    "elbow": ("legacy", "elbow", "myoelbow_2dof6muscles.xml"),
    "finger": ("legacy", "finger", "myofinger_v0.xml"),
}
analyse = analyse_tendons  # the former names
state_changes = tendon_state_changes


def add_parser(sub) -> None:
    """Registers the `tendons` sub-command."""
    p = sub.add_parser(
        "tendons",
        help="tendon lengths and moment arms of an MJCF model along its joints",
        description="Loads a MuJoCo MJCF model (spatial tendons over sites, cylinders, spheres "
        "and pulleys; fixed tendons over hinge/slide joints) and writes, per sample and tendon, "
        "the length, the moment arm about every degree of freedom (" + MOMENT_ARM_NOTE + "), "
        "the carried state of each wrap (side +1/-1 or 0 straight, turns, wrap angle) and "
        "valid, next to MuJoCo's memoryless "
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
    if isinstance(args.samples, bool) or not isinstance(args.samples, int) or args.samples < 2:
        raise ValueError(f"--samples: expected an integer >= 2, got {args.samples!r}")
    if not args.max_step_rad > 0:
        raise ValueError(f"--max-step-rad: expected > 0, got {args.max_step_rad:g}")
    model = load_model(source, float32=getattr(args, "float32", False))
    if model.ntendon == 0:
        raise ValueError(f"{source}: the model has no tendon")
    if args.trajectory is not None:
        if args.joints is not None:
            raise ValueError("--joints applies to the default sweep, not to --trajectory")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", QposRangeWarning)
            traj = load_qpos_csv(args.trajectory, model)
        for w in caught:
            if issubclass(w.category, QposRangeWarning) and not args.quiet:
                print(f"wrapjax tendons: warning: {w.message}", file=sys.stderr)
            elif not issubclass(w.category, QposRangeWarning):
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    else:
        try:
            traj = sweep_trajectory(model, args.samples, args.joints)
        except ValueError as exc:  # the library names its argument; here the flag
            msg = str(exc)
            raise ValueError("--" + msg if msg.startswith("joints:") else msg) from exc
    res = analyse_tendons(model, traj, args.max_step_rad)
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
        from wrapjax._src.viz.tendon_plots import write_tendon_plots

        outdir = Path(args.out_dir)
        outdir.mkdir(parents=True, exist_ok=True)
        written = write_tendon_plots(model, traj, res, outdir, stem=source.stem, unit=args.units)
        if not args.quiet:
            print("wrote " + ", ".join(str(p) for p in written), file=sys.stderr)
    return 0
