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


def _length_label(what: str, unit: str | None) -> str:
    """`what` with the length unit in parentheses, or bare when the unit is unknown."""
    return f"{what} ({unit})" if unit else what


def plot_lengths(
    x: Any,
    out,
    path: str | Path | None = None,
    *,
    xlabel: str = "theta_z (deg)",
    title: str = "Cable lengths",
    unit: str | None = None,
):
    """Plots every cable's length against `x` (like the paper's Fig. 12).

    Segments where a cable is free are drawn dashed, wrapped ones solid, invalid samples
    are left out. Cables are labelled from 1.

    Args:
        x: (T,) abscissa (e.g. theta_z in degrees).
        out: a `RolloutOutput` of one trajectory ((T, m) fields).
        path: where to write the PNG (None: only return the figure).
        xlabel, title: labels.
        unit: the length unit, normally `robot.units` ("cable length (m)"); None writes
            "cable length" with no unit.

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
    ax.set_ylabel(_length_label("cable length", unit))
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


#: Margin around the drawn points, as a fraction of the half-span of the limits.
_MARGIN = 0.06
#: The close-up's sides are at least this fraction of its longest side (equal scale kept).
_CLOSE_UP_MIN_RATIO = 1.0 / 3.0


def whole_view_limits(points: np.ndarray) -> np.ndarray:
    """(3, 2) cube limits holding every point (N, 3), with a margin: equal spans on x, y, z."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * float((hi - lo).max()) * (1.0 + _MARGIN)
    half = half if half > 0 else 1.0
    return np.stack([centre - half, centre + half], axis=-1)


def close_up_limits(
    axis: np.ndarray, a: float, s_lo: float, s_hi: float
) -> tuple[np.ndarray, np.ndarray]:
    """Limits of a close-up of the link between heights `s_lo` and `s_hi` along its axis.

    The box is centred on the axis point at height (s_lo + s_hi) / 2 and holds the cylinder
    of radius `a` between the two heights: along world coordinate k that segment spans
    `|axis_k| (s_hi - s_lo) / 2 + a sqrt(1 - axis_k^2)` either side of the centre.

    Args:
        axis: (3,) unit vector of the link's axis in the world frame (`R[:, 2]`).
        a: cylinder radius.
        s_lo, s_hi: heights along the axis, s_lo <= s_hi.

    Returns:
        `(limits (3, 2), box_aspect (3,))`, the box's sides proportional to the spans (equal
        scale on the three axes).
    """
    centre = axis * 0.5 * (s_lo + s_hi)
    half = np.abs(axis) * 0.5 * (s_hi - s_lo) + a * np.sqrt(np.clip(1.0 - axis**2, 0.0, 1.0))
    half = half * (1.0 + _MARGIN)
    half = np.maximum(half, _CLOSE_UP_MIN_RATIO * half.max())
    return np.stack([centre - half, centre + half], axis=-1), 2.0 * half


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

    Two views, both at equal scale on x, y and z: the whole robot (cube limits holding every
    drawn point: base points, attachments, leave points, helices and the drawn cylinder) and
    a close-up of the link, centred on its axis and following it (the part of the cylinder
    between the lowest and highest attachment, leave or helix point, with a margin of 2 a).
    Lengths are labelled with `robot.units`.

    Args:
        robot: the robot.
        R: (3, 3) link-to-world rotation.
        out_t: one sample of a `RolloutOutput` ((m,) / (m, 3) fields).
        path: PNG to write (None: only return the figure).
        title: figure title.
        length: drawn cylinder length (default: robot.L, or for an infinite link the larger
            of 1.2 x the highest attachment and the highest leave point).

    Returns:
        The matplotlib figure.
    """
    plt = _plt()
    R = np.asarray(R, dtype=np.float64)
    axis = R[:, 2]
    a = float(np.asarray(robot.a))
    P = np.asarray(robot.P, dtype=np.float64)
    h = np.asarray(robot.h, dtype=np.float64)
    lam = np.asarray(out_t.lam)
    w = np.asarray(out_t.wrap_angle, dtype=np.float64)
    b = np.asarray(out_t.pitch, dtype=np.float64)
    B = np.asarray(out_t.leave_point, dtype=np.float64)
    A = np.asarray(robot.A_link, dtype=np.float64) @ R.T
    helices = [
        helix_points(
            robot, R, int(lam[i]), float(w[i]), float(b[i]), i, count=max(50, int(60 * w[i]))
        )
        if lam[i] != 0
        else None
        for i in range(robot.m)
    ]
    near = np.concatenate([A, B, *[hp for hp in helices if hp is not None]])
    s_near = near @ axis  # heights along the link's axis
    z0 = min(0.0, float(s_near.min()))
    if length is None:
        if robot.L is not None:
            length = float(np.asarray(robot.L))
        else:
            length = max(1.2 * float(h.max()), float(s_near.max()))
    th, zz = np.meshgrid(np.linspace(0, 2 * np.pi, 40), np.linspace(z0, length, 12))
    cyl = np.stack([a * np.cos(th), a * np.sin(th), zz], axis=-1) @ R.T
    whole = whole_view_limits(np.concatenate([P, near, cyl.reshape(-1, 3), np.zeros((1, 3))]))
    s_lo = max(z0, float(s_near.min()) - 2 * a)
    s_hi = min(length, float(s_near.max()) + 2 * a)
    close, close_box = close_up_limits(axis, a, min(s_lo, s_hi), max(s_lo, s_hi))
    views = [("whole robot", whole, (1.0, 1.0, 1.0)), ("close-up of the link", close, close_box)]
    unit = getattr(robot, "units", None)
    fig = plt.figure(figsize=(13, 6.5))
    for k, (name, lim, box) in enumerate(views):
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
        ax.set_xlim(*lim[0])
        ax.set_ylim(*lim[1])
        ax.set_zlim(*lim[2])
        ax.set_box_aspect(tuple(float(v) for v in box))
        ax.set_xlabel(_length_label("x", unit))
        ax.set_ylabel(_length_label("y", unit))
        ax.set_zlabel(_length_label("z", unit))
        ax.set_title(name)
        if k == 0:
            ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
