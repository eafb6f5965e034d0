"""Pictures of rollouts: cable lengths along a trajectory and a 3D view of one configuration.

matplotlib is imported lazily and its backend is left to the user (the `wrapjax` command
sets `MPLBACKEND=Agg`; a notebook keeps its inline backend; with no display matplotlib falls
back to Agg by itself).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_lengths", "plot_configuration", "helix_points"]


def _plt():
    """matplotlib.pyplot, imported on first use."""
    import matplotlib.pyplot as plt

    return plt


def plot_lengths(
    x: Any,
    out,
    path: str | Path | None = None,
    *,
    xlabel: str = "theta_z (deg)",
    title: str = "Cable lengths",
    unit: str = "cm",
):
    """Plots every cable's length against `x` (like the paper's Fig. 12).

    Segments where a cable is free are drawn dashed, wrapped ones solid, invalid samples
    are left out.

    Args:
        x: (T,) abscissa (e.g. theta_z in degrees).
        out: a `RolloutOutput` of one trajectory ((T, m) fields).
        path: where to write the PNG (None: only return the figure).
        xlabel, title, unit: labels.

    Returns:
        The matplotlib figure.
    """
    plt = _plt()
    x = np.asarray(x)
    length = np.asarray(out.length, dtype=np.float64)
    lam = np.asarray(out.lam)
    valid = np.asarray(out.valid)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for i in range(length.shape[1]):
        color = f"C{i}"
        li = np.where(valid[:, i], length[:, i], np.nan)
        wrapped = np.where(lam[:, i] != 0, li, np.nan)
        free = np.where(lam[:, i] == 0, li, np.nan)
        ax.plot(x, wrapped, color=color, lw=2, label=f"cable {i + 1}")
        ax.plot(x, free, color=color, lw=2, ls="--")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(f"cable length ({unit})")
    ax.set_title(title + " (solid: wrapped, dashed: free)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


def helix_points(robot, R: Any, lam: int, w: float, b: float, i: int, count: int = 200):
    """(count, 3) world points of cable i's helix from A_i (r = 0) to B_i (r = w)."""
    a = float(np.asarray(robot.a))
    rA = float(np.asarray(robot.rA)[i])
    h = float(np.asarray(robot.h)[i])
    r = np.linspace(0.0, w, count)
    pts_i = np.stack([a * np.cos(lam * r), a * np.sin(lam * r), b * r], axis=-1)
    c, s = np.cos(rA), np.sin(rA)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pts_link = pts_i @ Rz.T + np.array([0.0, 0.0, h])
    return pts_link @ np.asarray(R, dtype=np.float64).T


def plot_configuration(
    robot,
    R: Any,
    out_t,
    path: str | Path | None = None,
    *,
    title: str = "Configuration",
    length: float | None = None,
):
    """3D picture of the cylinder, the helices and the straight segments at one pose.

    Args:
        robot: the robot.
        R: (3, 3) link-to-world rotation.
        out_t: one sample of a `RolloutOutput` ((m,) / (m, 3) fields).
        path: PNG to write (None: only return the figure).
        title: figure title.
        length: drawn cylinder length (default: robot.L or 1.2 x the highest attachment).

    Returns:
        The matplotlib figure.
    """
    plt = _plt()
    R = np.asarray(R, dtype=np.float64)
    a = float(np.asarray(robot.a))
    P = np.asarray(robot.P, dtype=np.float64)
    h = np.asarray(robot.h, dtype=np.float64)
    if length is None:
        length = float(np.asarray(robot.L)) if robot.L is not None else 1.2 * float(h.max())
    lam = np.asarray(out_t.lam)
    w = np.asarray(out_t.wrap_angle, dtype=np.float64)
    b = np.asarray(out_t.pitch, dtype=np.float64)
    B = np.asarray(out_t.leave_point, dtype=np.float64)
    A = np.asarray(robot.A_link, dtype=np.float64) @ R.T
    th, zz = np.meshgrid(np.linspace(0, 2 * np.pi, 40), np.linspace(0, length, 12))
    cyl = np.stack([a * np.cos(th), a * np.sin(th), zz], axis=-1) @ R.T
    helices = [
        helix_points(
            robot, R, int(lam[i]), float(w[i]), float(b[i]), i, count=max(50, int(60 * w[i]))
        )
        if lam[i] != 0
        else None
        for i in range(robot.m)
    ]
    fig = plt.figure(figsize=(13, 6.5))
    lim = float(np.abs(P).max())
    axis_pt = R[:, 2] * length / 2
    views = [
        ("whole robot", (-lim, lim), (-lim, lim), (-lim / 2, 1.5 * lim)),
        (
            "close-up of the link",
            *[(c - 3 * a, c + 3 * a) for c in axis_pt[:2]],
            (axis_pt[2] - length / 2, axis_pt[2] + length / 2),
        ),
    ]
    for k, (name, xl, yl, zl) in enumerate(views):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.plot_surface(
            cyl[..., 0], cyl[..., 1], cyl[..., 2], color="0.7", alpha=0.35, lw=0, axlim_clip=True
        )
        for i in range(robot.m):
            color = f"C{i}"
            if helices[i] is not None:
                hp = helices[i]
                ax.plot(hp[:, 0], hp[:, 1], hp[:, 2], color=color, lw=2, axlim_clip=True)
            seg = np.linspace(B[i], P[i], 400)  # dense, so clipping keeps the visible part
            ax.plot(
                seg[:, 0],
                seg[:, 1],
                seg[:, 2],
                color=color,
                lw=1.5,
                label=f"cable {i + 1}: lam={int(lam[i])}, w={w[i]:.3f} rad",
                axlim_clip=True,
            )
            ax.scatter(*B[i], color=color, marker="x")
            if k == 0:
                ax.scatter(*P[i], color=color, marker="s")
            ax.scatter(*A[i], color=color, marker="o")
        ax.set_xlim(*xl)
        ax.set_ylim(*yl)
        ax.set_zlim(*zl)
        if k == 1:
            ax.set_box_aspect((1, 1, max(1.0, (zl[1] - zl[0]) / (6 * a)) ** 0.5))
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("z")
        ax.set_title(name)
        if k == 0:
            ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
