"""Pictures of tendon sweeps: length and moment arm of every tendon against a joint angle.

`plot_tendons(model, traj, res, piece)` draws one piece of a `JointTrajectory` (a swept joint,
or a whole file trajectory) and returns the figure; `write_tendon_plots` writes one PNG per
piece (the `wrapjax tendons` command) and closes its figures. In each figure:
the upper axes the tendon lengths, the lower axes the moment arms (-dL/dq, the biomechanical
convention, minus MuJoCo's ten_J) about the swept joint (a file trajectory: about the hinge /
slide joint whose qpos varies most). A fixed tendon (length = sum of coef * qpos over its
joints, no wraps) is one more curve, "(fixed)" in the legend. Carried paths are solid (invalid
samples left out); each carried state change is one vertical tick on the tendon's curve
(matplotlib gid "state_change"); MuJoCo's memoryless path is drawn dashed where it differs from
the carried one (gid "mujoco_memoryless"). Hinges are plotted in degrees. matplotlib is
imported lazily.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["MUJOCO_GID", "STATE_CHANGE_GID", "plot_tendons", "write_tendon_plots"]

STATE_CHANGE_GID = "state_change"
MUJOCO_GID = "mujoco_memoryless"


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _change_samples(side: np.ndarray, turns: np.ndarray) -> np.ndarray:
    """Sample indices (with repeats, one per wrap) where a carried wrap state changes.

    Args:
        side, turns: (T, k) carried state of the k wraps of one tendon.
    """
    ch = (side[1:] != side[:-1]) | (turns[1:] != turns[:-1])  # (T - 1, k)
    rows, _ = np.nonzero(ch)
    return np.sort(rows + 1)


def _moment_dof(model, traj, b: int) -> int:
    """The dof about which piece b's moment arms are drawn."""
    j = int(traj.sweep_joint[b])
    if j < 0:  # a file trajectory: the 1-dof joint that moves most
        cand = [k for k, t in enumerate(model.jnt_type) if t in ("hinge", "slide")]
        if not cand:
            return -1
        Q = traj.Q[b]
        j = max(cand, key=lambda k: float(np.ptp(Q[:, model.jnt_qposadr[k]])))
    return model.jnt_dofadr[j] if model.jnt_type[j] in ("hinge", "slide") else -1


def plot_tendons(
    model, traj, res, piece: int = 0, path: str | Path | None = None, *,
    unit: str | None = "m", title: str | None = None,
):  # fmt: skip
    """Plots one piece of a tendon analysis: lengths (upper axes) and moment arms (lower).

    Every tendon is one colour (legend: 1-based number and name). Solid: the carried path
    (invalid samples left out). `|` ticks (gid "state_change"): one per carried wrap-state
    change, at the first sample in the new state, on the carried curve. Dashed (gid
    "mujoco_memoryless"): MuJoCo's memoryless path where its state differs from the carried
    one (widened by one sample either side). The abscissa is the swept joint (hinges in deg,
    slides in length unit) or the file's time / sample index; the moment arm -dL/dq is about
    the swept dof (a file trajectory: the hinge/slide joint whose qpos varies most), in
    `unit` per rad for a hinge, dimensionless for a slide.

    Args:
        model: the `wrapjax.Model`.
        traj: the `JointTrajectory` (`wrapjax.sweep_trajectory`, `wrapjax.load_qpos_csv`):
            Q (B, T, nq), x (B, T), ...; or qpos (T, nq) / (B, T, nq) (sample index abscissa).
        res: the `TendonAnalysis` of `traj` (`wrapjax.analyse_tendons`, (B, T, ...) fields).
        piece: the piece to draw, 0 <= piece < B.
        path: where to write the PNG (None: only return the figure).
        unit: the model's length unit for the labels (None: no unit).
        title: the figure title (default: "sweep of JOINT" or "trajectory").

    Returns:
        The matplotlib figure (axes 0: length, axes 1: moment arm); close it when done.
    """
    from wrapjax._src.tendon.analysis import as_joint_trajectory

    traj = as_joint_trajectory(model, traj)
    B = np.shape(traj.Q)[0]
    if isinstance(piece, bool) or not isinstance(piece, (int, np.integer)) or not 0 <= piece < B:
        raise ValueError(f"piece: expected an integer in [0, {B}), got {piece!r}")
    if np.shape(res.length)[:2] != np.shape(traj.Q)[:2]:
        raise ValueError(
            f"res: its (B, T) = {np.shape(res.length)[:2]} is not the trajectory's "
            f"{np.shape(traj.Q)[:2]}: pass the analysis of this trajectory"
        )
    b = int(piece)
    plt = _plt()
    j = int(traj.sweep_joint[b])
    x = np.asarray(traj.x[b], dtype=np.float64)
    xlabel = traj.xlabel[b]
    if j >= 0 and model.jnt_type[j] == "hinge":
        x = np.rad2deg(x)
    d = _moment_dof(model, traj, b)
    lu = f" ({unit})" if unit else ""
    fig, (ax_l, ax_m) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    try:
        wraps_of = [[k for k, w in enumerate(model.wrap_segments) if w.tendon == t]
                    for t in range(model.ntendon)]  # fmt: skip
        for t in range(model.ntendon):
            c = f"C{t % 10}"
            valid = np.asarray(res.valid[b, :, t], bool)
            differs = np.asarray(res.differs[b, :, t], bool)
            L = np.asarray(res.length[b, :, t], np.float64)
            M = np.asarray(res.moment_arm[b, :, t, d], np.float64) if d >= 0 else np.zeros_like(L)
            Lm = np.asarray(res.mujoco_length[b, :, t], np.float64)
            Mm = np.asarray(res.mujoco_moment_arm[b, :, t, d], np.float64) if d >= 0 else Lm * 0
            name = model.tendon_names[t] or f"tendon {t + 1}"
            if model.tendon_type[t] == "fixed":  # length = sum coef * qpos: not in `unit`
                name += " (fixed)"
            k = wraps_of[t]
            idx = (
                _change_samples(np.asarray(res.side[b][:, k]), np.asarray(res.turns[b][:, k]))
                if k
                else np.zeros(0, int)
            )
            for ax, y, ym in ((ax_l, L, Lm), (ax_m, M, Mm)):
                ax.plot(x, np.where(valid, y, np.nan), color=c, lw=1.8,
                        label=f"{t + 1}: {name}" if ax is ax_l else None)  # fmt: skip
                if differs.any():
                    # Widen the dashed segments by one sample either side so isolated samples show.
                    show = differs | np.r_[differs[1:], False] | np.r_[False, differs[:-1]]
                    ax.plot(x, np.where(show, ym, np.nan), color=c, lw=1.2, ls="--",
                            gid=MUJOCO_GID)  # fmt: skip
                if len(idx):
                    ax.plot(x[idx], y[idx], ls="none", marker="|", ms=16, mew=2, color=c,
                            gid=STATE_CHANGE_GID)  # fmt: skip
        if j >= 0:
            dof_name = model.jnt_names[j]
        elif d >= 0:
            dof_name = next(
                model.jnt_names[q] for q in range(model.njnt) if model.jnt_dofadr[q] == d
            )
        else:
            dof_name = "?"
        per = ""
        if d >= 0:
            jd = next(q for q in range(model.njnt) if model.jnt_dofadr[q] == d)
            per = f" ({unit})" if model.jnt_type[jd] == "hinge" and unit else ""  # length per rad
            if model.jnt_type[jd] == "slide":
                per = " (dimensionless)"
        ax_l.set_ylabel("tendon length" + lu)
        ax_m.set_ylabel(f"moment arm -dL/dq about {dof_name}" + per)
        ax_m.set_xlabel(xlabel)
        ax_l.set_title(
            (title or (f"sweep of {model.jnt_names[j]}" if j >= 0 else "trajectory"))
            + "\n(solid: carried path; |: state change; dashed: MuJoCo where it differs)",
            fontsize=10,
        )
        for ax in (ax_l, ax_m):
            ax.grid(True, alpha=0.3)
        ax_l.legend(fontsize=8, ncol=2 if model.ntendon > 4 else 1)
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=110)
    except BaseException:  # no figure left open on an error
        plt.close(fig)
        raise
    return fig


def write_tendon_plots(model, traj, res, out_dir: str | Path, *, stem: str = "model",
                       unit: str | None = "m") -> list[Path]:  # fmt: skip
    """Writes one PNG per piece (`plot_tendons`) into the existing folder `out_dir`:
    `<stem>_sweep_<joint>.png` per swept joint, or `<stem>_trajectory.png`; closes every
    figure it made and returns the paths."""
    import re

    plt = _plt()
    out_dir = Path(out_dir)
    paths = []
    for b in range(traj.Q.shape[0]):
        j = int(traj.sweep_joint[b])
        if j >= 0:
            key = re.sub(r"[^0-9A-Za-z_.-]+", "_", model.jnt_names[j] or f"joint{j + 1}")
            p = out_dir / f"{stem}_sweep_{key}.png"
        else:
            p = out_dir / f"{stem}_trajectory.png"
        fig = plot_tendons(model, traj, res, b, p, unit=unit)
        plt.close(fig)
        paths.append(p)
    return paths
