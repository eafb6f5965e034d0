"""`wrapjax pose ROBOT.toml LENGTHS.csv`: the link's pose from measured cable lengths.

Reads a robot file (with the wrap state at the first pose) and a CSV of cable lengths, one
sample a row and one column per cable, and tracks the pose with `wrapjax.track` (warm start
from the previous sample, the wrap state carried as in `rollout`). A file written by
`wrapjax rollout` works as it is: its `length_1 .. length_m` columns are used.

`wrapjax pose MODEL.xml LENGTHS.csv` (or `--myo elbow|finger`): the joint coordinates of an
MJCF model from measured tendon lengths (`wrapjax.tendon_track`), one column per tendon named
by the tendon's name or 1-based number (or `length_<tendon>` as `wrapjax tendons` writes).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def add_parser(sub) -> None:
    """Registers the `pose` sub-command."""
    p = sub.add_parser(
        "pose",
        help="estimate the link's pose from measured cable lengths",
        description="Reads a robot (TOML, with the initial lam and n or wrap_angle per cable) "
        "and a CSV of measured cable lengths (one sample a row; with a header line the columns "
        "length_1 .. length_m are used, as written by `wrapjax rollout`; without one, exactly "
        "one column per cable), and tracks the pose. Output columns: sample, yaw_deg, "
        "pitch_deg, roll_deg (ZYX Euler angles, R = Rz(yaw) Ry(pitch) Rx(roll), unwrapped "
        "along the samples), residual (RMS length error), converged (0/1), iterations, "
        "condition (of the length Jacobian), then per cable i = 1..m: lam_i, n_i, "
        "wrap_angle_i (rad), valid_i (0/1).",
    )
    p.add_argument(
        "robot",
        nargs="?",
        default=None,
        help="robot TOML file, or an MJCF model (.xml): then the joint coordinates are "
        "estimated from tendon lengths",
    )
    p.add_argument("lengths", help="lengths CSV (see above)")
    p.add_argument(
        "--format", choices=("csv", "json"), default="csv", help="output format (default csv)"
    )
    p.add_argument(
        "--json", action="store_const", const="json", dest="format", help="same as --format json"
    )
    p.add_argument(
        "--initial-euler-deg",
        default=None,
        metavar="YAW,PITCH,ROLL",
        help="the pose at which the robot file's wrap state holds (default: identity)",
    )
    p.add_argument(
        "--identify",
        action="store_true",
        help="ignore the file's wrap state: identify the state and pose from the first sample",
    )
    p.add_argument(
        "--length-std", type=float, default=None, help="length noise (std), for the tolerance"
    )
    p.add_argument(
        "--myo",
        choices=("elbow", "finger"),
        default=None,
        help="MJCF models: a bundled myo-sim model instead of MODEL.xml (as `wrapjax tendons`)",
    )
    p.add_argument(
        "--initial-qpos",
        default=None,
        metavar="Q1,Q2,...",
        help="MJCF models: the nq qpos values (MuJoCo units: rad, length unit, unit "
        "quaternions) at which the tracking starts, the wrap state there MuJoCo's own "
        "(default: the first sample is solved from qpos0 with MuJoCo's own wrap state at the "
        "solution; --identify: the state is identified from the first sample)",
    )
    p.add_argument("--quiet", action="store_true", help="no notes on stderr")
    p.add_argument("--out-dir", default="wrapjax_out", help="folder for the plot")
    p.add_argument("--no-plots", action="store_true", help="do not write the plot")
    p.set_defaults(func=run)


def _length_rows(path, body, cols, label) -> np.ndarray:
    """The lengths (len(body), len(cols)) of a lengths CSV's data lines `body` ((line number,
    text) pairs), column `cols[j]` for quantity j, each finite and > 0; errors name the file,
    line, column and `label(j)` (the cable or tendon)."""
    if not body:
        raise ValueError(f"{path}: no samples after the header")
    out = np.empty((len(body), len(cols)))
    for r, (lineno, ln) in enumerate(body):
        cells = [c.strip() for c in ln.split(",")]
        for j, c in enumerate(cols):
            if c >= len(cells):
                raise ValueError(f"{path}: line {lineno}: missing column {c + 1}")
            try:
                v = float(cells[c])
            except ValueError:
                raise ValueError(
                    f"{path}: line {lineno}, column {c + 1} ({label(j)}): not a number: "
                    f"{cells[c]!r}"
                ) from None
            if not np.isfinite(v) or v <= 0:
                raise ValueError(
                    f"{path}: line {lineno}, column {c + 1} ({label(j)}): a length must be "
                    f"finite and > 0, got {cells[c]}"
                )
            out[r, j] = v
    return out


def read_lengths(path: str | Path, m: int) -> np.ndarray:
    """(T, m) lengths from a CSV file; errors name the file, line and column."""
    path = Path(path)
    text = path.read_text(encoding="utf-8-sig")
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines()) if ln.strip()]
    if not lines:
        raise ValueError(f"{path}: no samples")
    first = [c.strip() for c in lines[0][1].split(",")]

    def _is_num(tok: str) -> bool:
        try:
            float(tok)
            return True
        except ValueError:
            return False

    header = not all(_is_num(t) for t in first)
    if header:
        names = [t.lower() for t in first]
        want = [f"length_{i + 1}" for i in range(m)]
        if all(w in names for w in want):
            cols = [names.index(w) for w in want]
        elif len(names) == m:
            cols = list(range(m))
        else:
            raise ValueError(
                f"{path}: line {lines[0][0]}: expected columns length_1 .. length_{m} "
                f"(or exactly {m} columns, one per cable), got {', '.join(first)}"
            )
        body = lines[1:]
    else:
        if len(first) != m:
            raise ValueError(
                f"{path}: line {lines[0][0]}: the robot has {m} cables (one column each), "
                f"got {len(first)} columns"
            )
        cols = list(range(m))
        body = lines
    return _length_rows(path, body, cols, lambda j: f"cable {j + 1}")


def euler_zyx_deg_from_matrix(R: np.ndarray) -> np.ndarray:
    """(T, 3) ZYX Euler angles (yaw, pitch, roll), degrees, unwrapped along the samples."""
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    pitch = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    return np.rad2deg(np.stack([np.unwrap(yaw), pitch, np.unwrap(roll)], axis=1))


def run(args) -> int:
    """Runs the estimator; returns 0."""
    if args.myo is not None or (args.robot is not None and args.robot.lower().endswith(".xml")):
        return run_mjcf(args)
    if args.robot is None:
        raise ValueError("give ROBOT.toml, MODEL.xml or --myo elbow|finger")
    if args.initial_qpos is not None:
        raise ValueError("--initial-qpos: only for MJCF models (use --initial-euler-deg)")
    import jax

    import wrapjax as wj
    from wrapjax._src import pose
    from wrapjax._src.io.report import format_csv_rows, write_json_columns

    dtype = jax.numpy.float32 if args.float32 else None
    robot = wj.load_robot(args.robot, dtype=dtype)
    m = robot.m
    L = read_lengths(args.lengths, m)
    R0 = np.eye(3)
    if args.initial_euler_deg is not None:
        try:
            ang = [float(v) for v in args.initial_euler_deg.split(",")]
        except ValueError:
            ang = []
        if len(ang) != 3:
            raise ValueError(
                f"--initial-euler-deg: expected YAW,PITCH,ROLL in degrees, got "
                f"{args.initial_euler_deg!r}"
            )
        R0 = np.asarray(wj.euler_zyx_deg(np.asarray(ang, dtype=np.float64)))
    if args.identify:
        res = pose.identify_state(robot, L[0], length_std=args.length_std)
        if not res.candidates:
            raise ValueError(f"{args.lengths}: first sample: {res.statement}")
        fits = [c for c in res.candidates if c.fits] or list(res.candidates[:1])

        def start(c):
            R_c = jax.numpy.asarray(c.R, robot.P.dtype)
            st = pose._branch_state(robot, R_c, c.lam.astype(np.int32), c.n.astype(np.int32))
            return R_c, wj.WrapState(*(np.asarray(v) for v in st))

        # Candidates the first sample cannot tell apart: the motion over the next samples
        # does (each is tracked over the first few; the one that keeps fitting is kept).
        k = min(len(L), 20)
        head = jax.numpy.asarray(L[:k], robot.P.dtype)
        track_head = jax.jit(pose.track)
        worst = []
        for c in fits:
            R_c, st_c = start(c)
            worst.append(float(np.max(track_head(robot, head, st_c, R_c)[1].residual)))
        best = fits[int(np.argmin(worst))]
        if not args.quiet:
            print(f"wrapjax pose: first sample: {res.statement}", file=sys.stderr)
            if len(fits) > 1:
                print(
                    f"wrapjax pose: kept lam = {best.lam.tolist()}, n = {best.n.tolist()}: the "
                    f"largest RMS error over samples 0..{k - 1} is {min(worst):.3g} for it and "
                    f"at least {sorted(worst)[1]:.3g} for the other candidates",
                    file=sys.stderr,
                )
        R0, state0 = start(best)
    else:
        state0 = wj.load(args.robot, R0, dtype=dtype).state
    _, out = jax.jit(pose.track)(
        robot, jax.numpy.asarray(L, robot.P.dtype), state0, R0, length_std=args.length_std
    )
    out = jax.tree_util.tree_map(np.asarray, out)
    T = len(L)
    ang = euler_zyx_deg_from_matrix(out.R.astype(np.float64))
    sample = np.arange(T)
    if args.format == "json":
        cables = [
            {
                "cable": i + 1,
                "lam": out.lam[:, i],
                "n": out.n[:, i],
                "wrap_angle": out.wrap_angle[:, i],
                "valid": out.valid[:, i],
            }
            for i in range(m)
        ]
        cond = np.where(np.isfinite(out.condition), out.condition, -1.0)
        doc = {
            "sample": sample,
            "euler_zyx_deg": ang,
            "residual": out.residual,
            "converged": out.converged,
            "iterations": out.iterations,
            "condition": cond,
            "cables": cables,
        }
        if getattr(robot, "units", None) is not None:
            doc["units"] = robot.units
        write_json_columns(sys.stdout, doc)
        sys.stdout.write("\n")
    else:
        names = ["sample", "yaw_deg", "pitch_deg", "roll_deg", "residual", "converged"]
        names += ["iterations", "condition"]
        cols = [sample, ang[:, 0], ang[:, 1], ang[:, 2], out.residual]
        cols += [out.converged.astype(int), out.iterations, out.condition]
        for i in range(m):
            names += [f"lam_{i + 1}", f"n_{i + 1}", f"wrap_angle_{i + 1}", f"valid_{i + 1}"]
            cols += [out.lam[:, i], out.n[:, i], out.wrap_angle[:, i], out.valid[:, i].astype(int)]
        sys.stdout.write(",".join(names) + "\n")
        sys.stdout.write(format_csv_rows(cols))
    sys.stdout.flush()
    if not args.quiet and not out.converged.all():
        bad = np.nonzero(~out.converged)[0]
        print(
            f"wrapjax pose: {bad.size} of {T} samples did not converge (first: sample {bad[0]})",
            file=sys.stderr,
        )
    if not args.no_plots:
        _plot(
            args,
            sample,
            [(name, ang[:, j]) for j, name in enumerate(("yaw", "pitch", "roll"))],
            "angle (deg)",
            out.residual,
            f"RMS length error ({getattr(robot, 'units', None) or 'length unit'})",
            f"{Path(args.robot).name}: pose from {Path(args.lengths).name}",
        )
    return 0


def _plot(args, sample, curves, ylabel, residual, residual_label, title, legend_size=None) -> None:
    """The estimates (top: `curves`, (label, values) pairs) and the RMS length error (bottom)
    against the sample index, written to `<out-dir>/<lengths stem>_pose.png`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir = Path(args.out_dir)
    outdir.mkdir(parents=True, exist_ok=True)
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    for name, values in curves:
        ax1.plot(sample, values, label=name)
    ax1.set_ylabel(ylabel)
    ax1.legend(loc="best", fontsize=legend_size)
    ax2.semilogy(sample, np.maximum(residual, 1e-300))
    ax2.set_ylabel(residual_label)
    ax2.set_xlabel("sample")
    fig.suptitle(title)
    fig.tight_layout()
    target = outdir / f"{Path(args.lengths).stem}_pose.png"
    fig.savefig(target, dpi=100)
    plt.close(fig)
    if not args.quiet:
        print(f"wrote {target}", file=sys.stderr)


# --------------------------------------------------------------------------- MJCF models


def read_tendon_lengths(path: str | Path, model) -> np.ndarray:
    """(T, ntendon) lengths from a CSV file for an MJCF model.

    With a header, each tendon's column is named by the tendon's name (case-insensitive, as
    written or as `wrapjax tendons` keys it), its 1-based number, or `length_<name>` /
    `length_<number>` / `length_tendon<number>` (a `wrapjax tendons` file works as it is); other
    columns are ignored. A first line of distinct integers in 1..ntendon (written without a
    decimal point) is a header of tendon numbers. Without a header: exactly ntendon columns in
    tendon order. Errors name the file, line, column and tendon.
    """
    from wrapjax.cli.tendons import tendon_keys

    path = Path(path)
    nt = model.ntendon
    text = path.read_text(encoding="utf-8-sig")
    lines = [
        (k + 1, ln)
        for k, ln in enumerate(text.splitlines())
        if ln.strip() and not ln.lstrip().startswith("#")
    ]
    if not lines:
        raise ValueError(f"{path}: no samples")
    first = [c.strip() for c in lines[0][1].split(",")]

    def _is_num(tok: str) -> bool:
        try:
            float(tok)
            return True
        except ValueError:
            return False

    keys = tendon_keys(model)
    # A first line of distinct integers 1..ntendon (no decimal point) numbers the columns.
    numbered = all(t.isdigit() and 1 <= int(t) <= nt for t in first) and len(set(first)) == len(
        first
    )
    if numbered or not all(_is_num(t) for t in first):
        names = [t.lower() for t in first]
        cols = []
        for t in range(nt):
            aliases = {str(t + 1), keys[t].lower(), model.tendon_names[t].lower()}
            aliases |= {f"length_{a}" for a in list(aliases)} | {f"length_tendon{t + 1}"}
            hit = [i for i, n in enumerate(names) if n in aliases]
            if not hit:
                raise ValueError(
                    f"{path}: line {lines[0][0]}: no column for {model.tendon_label(t)} "
                    f"(name it {keys[t]!r} or {t + 1}); the model's tendons: {', '.join(keys)}"
                )
            if len(hit) > 1:
                raise ValueError(
                    f"{path}: line {lines[0][0]}: {model.tendon_label(t)} has {len(hit)} columns "
                    f"({', '.join(first[i] for i in hit)})"
                )
            cols.append(hit[0])
        body = lines[1:]
    else:
        if len(first) != nt:
            raise ValueError(
                f"{path}: line {lines[0][0]}: the model has {nt} tendons (one column each, or a "
                f"header naming them), got {len(first)} columns"
            )
        cols = list(range(nt))
        body = lines
    return _length_rows(path, body, cols, model.tendon_label)


def joint_columns(model, Q: np.ndarray) -> tuple[list[str], list[np.ndarray]]:
    """Output columns of qpos (T, nq): hinges `<joint>_deg` (degrees), slides `<joint>`
    (length unit), ball/free components as `wrapjax tendons` names them (qpos units)."""
    from wrapjax.cli.tendons import qpos_names

    names, cols = [], []
    qn = qpos_names(model)
    for j, t in enumerate(model.jnt_type):
        a = model.jnt_qposadr[j]
        if t == "hinge":
            names.append(f"{qn[a]}_deg")
            cols.append(np.rad2deg(Q[:, a]))
        else:
            k = {"slide": 1, "ball": 4, "free": 7}[t]
            names += qn[a : a + k]
            cols += [Q[:, a + i] for i in range(k)]
    return names, cols


def run_mjcf(args) -> int:
    """`wrapjax pose MODEL.xml LENGTHS.csv`: joint coordinates from tendon lengths."""
    import jax
    import jax.numpy as jnp

    import wrapjax as wj
    from wrapjax._src.io.report import format_csv_rows, write_json_columns
    from wrapjax._src.tendon import pose as tpose
    from wrapjax.cli.tendons import dof_names, load_model, myo_model_path, tendon_keys, wrap_labels

    if args.robot is not None and args.myo is not None:
        raise ValueError("give either MODEL.xml or --myo elbow|finger (not both)")
    if args.initial_euler_deg is not None:
        raise ValueError("--initial-euler-deg: only for robot files (use --initial-qpos)")
    source = myo_model_path(args.myo) if args.myo else Path(args.robot)
    if not args.myo and not source.is_file():
        raise ValueError(f"{source}: " + ("not a file" if source.exists() else "no such file"))
    model = load_model(source, float32=getattr(args, "float32", False))
    if model.ntendon == 0:
        raise ValueError(f"{source}: the model has no tendon")
    dt = model.body_pos.dtype
    L = read_tendon_lengths(args.lengths, model)
    if args.length_std is not None and not (np.isfinite(args.length_std) and args.length_std >= 0):
        raise ValueError(f"--length-std: expected a finite value >= 0, got {args.length_std}")
    lim = tpose._limits(model)
    if args.initial_qpos is not None:
        try:
            q0 = np.asarray([float(v) for v in args.initial_qpos.split(",")])
        except ValueError:
            q0 = np.zeros(0)
        if q0.shape != (model.nq,):
            raise ValueError(
                f"--initial-qpos: expected {model.nq} comma-separated numbers (qpos), got "
                f"{args.initial_qpos!r}"
            )
    else:
        q0 = np.asarray(tpose._clip(model, lim, model.qpos0), np.float64)
    try:
        tpose._check_q(model, q0, "--initial-qpos")
    except tpose.TendonPoseInputError as exc:
        raise ValueError(str(exc)) from None
    if args.identify:
        res = tpose.identify_tendon_state(model, L[0], length_std=args.length_std)
        if not res.candidates:
            raise ValueError(f"{args.lengths}: first sample: {res.statement}")
        fits = [c for c in res.candidates if c.fits] or list(res.candidates[:1])
        k = min(len(L), 20)
        worst = []
        for c in fits:
            _, o = _jit_track(tpose)(model, jnp.asarray(L[:k], dt), c.state, jnp.asarray(c.q, dt))
            worst.append(float(np.max(np.asarray(o.residual))))
        best = fits[int(np.argmin(worst))]
        if not args.quiet:
            print(f"wrapjax pose: first sample: {res.statement}", file=sys.stderr)
            if len(fits) > 1:
                print(
                    f"wrapjax pose: kept side = {best.state.side.tolist()}: the largest RMS error "
                    f"over samples 0..{k - 1} is {min(worst):.3g} for it and at least "
                    f"{sorted(worst)[1]:.3g} for the other candidates",
                    file=sys.stderr,
                )
        q0, state0 = best.q, best.state
    elif args.initial_qpos is not None:
        state0 = wj.tendon_state(model, jnp.asarray(q0, dt))
    else:
        q0, state0 = _first_sample_memoryless(model, tpose, L[0], q0, args.length_std)
    _, out = _jit_track(tpose)(
        model, jnp.asarray(L, dt), state0, jnp.asarray(q0, dt), length_std=args.length_std
    )
    out = jax.tree_util.tree_map(np.asarray, out)
    T = len(L)
    sample = np.arange(T)
    jnames, jcols = joint_columns(model, out.q.astype(np.float64))
    keys = tendon_keys(model)
    labels = wrap_labels(model)
    dofs = dof_names(model)
    cond = np.where(np.isfinite(out.condition), out.condition, -1.0)
    if args.format == "json":
        doc = {
            "sample": sample,
            "joints": {n: c for n, c in zip(jnames, jcols, strict=True)},
            "qpos": out.q,
            "residual": out.residual,
            "converged": out.converged,
            "iterations": out.iterations,
            "condition": cond,
            "observable": {d: out.observable[:, i] for i, d in enumerate(dofs)},
            "at_limit": {d: out.at_limit[:, i] for i, d in enumerate(dofs)},
            "tendons": [
                {"tendon": t + 1, "name": keys[t], "valid": out.valid[:, t]}
                for t in range(model.ntendon)
            ],
            "wraps": [
                {
                    "tendon": tt + 1,
                    "wrap": j,
                    "surface": surf,
                    "side": out.side[:, k],
                    "turns": out.turns[:, k],
                    "angle_rad": out.angle[:, k],
                    "ambiguous": out.ambiguous[:, k],
                }
                for k, (tt, j, surf) in enumerate(labels)
            ],
        }
        write_json_columns(sys.stdout, doc)
        sys.stdout.write("\n")
    else:
        names = ["sample", *jnames, "residual", "converged", "iterations", "condition"]
        cols = [sample, *jcols, out.residual, out.converged.astype(int), out.iterations, cond]
        for i, d in enumerate(dofs):
            names += [f"at_limit_{d}", f"observable_{d}"]
            cols += [out.at_limit[:, i].astype(int), out.observable[:, i].astype(int)]
        for t, key in enumerate(keys):
            names.append(f"valid_{key}")
            cols.append(out.valid[:, t].astype(int))
            for k, (tt, j, _) in enumerate(labels):
                if tt == t:
                    w = f"{key}_w{j}"
                    names += [f"side_{w}", f"turns_{w}", f"angle_rad_{w}", f"ambiguous_{w}"]
                    cols += [out.side[:, k], out.turns[:, k], out.angle[:, k]]
                    cols.append(out.ambiguous[:, k].astype(int))
        sys.stdout.write(",".join(names) + "\n")
        sys.stdout.write(format_csv_rows(cols))
    sys.stdout.flush()
    if not args.quiet:
        if not out.converged.all():
            bad = np.nonzero(~out.converged)[0]
            print(
                f"wrapjax pose: {bad.size} of {T} samples did not converge (first: sample "
                f"{bad[0]})",
                file=sys.stderr,
            )
        hidden = [dofs[i] for i in np.nonzero(~out.observable.all(axis=0))[0]]
        if hidden:
            print(
                f"wrapjax pose: no tendon moves {', '.join(hidden)} (at some samples): kept at "
                "its starting value, its variance is infinite",
                file=sys.stderr,
            )
    if not args.no_plots:
        _plot(
            args,
            sample,
            list(zip(jnames, jcols, strict=True)),
            "joint (deg; slides: length unit)",
            out.residual,
            "RMS length error",
            f"{Path(source).name}: joints from {Path(args.lengths).name}",
            legend_size="small",
        )
    return 0


_JIT: dict = {}


def _first_sample_memoryless(model, tpose, L0, q0, length_std, passes=4):
    """The first sample's q with MuJoCo's own wrap state there (the default start-up rule):
    solve with the memoryless state of the current estimate held, until it no longer changes."""
    import jax
    import jax.numpy as jnp

    import wrapjax as wj

    if "one" not in _JIT:
        _JIT["one"] = jax.jit(
            tpose.tendon_pose_from_lengths, static_argnames=("transitions", "iterations")
        )
    dt = model.body_pos.dtype
    q = jnp.asarray(q0, dt)
    s = wj.tendon_state(model, q)
    for _ in range(passes):
        est = _JIT["one"](model, jnp.asarray(L0, dt), s, q, transitions=False, iterations=60)
        q = est.q
        s_new = wj.tendon_state(model, q)
        if np.array_equal(np.asarray(s_new.side), np.asarray(s.side)):
            return np.asarray(q), s_new
        s = s_new
    return np.asarray(q), s


def _jit_track(tpose):
    """One jitted `tendon_track` per process (repeated CLI calls in one process reuse it)."""
    if "track" not in _JIT:
        import jax

        _JIT["track"] = jax.jit(tpose.tendon_track)
    return _JIT["track"]
