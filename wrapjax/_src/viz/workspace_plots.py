"""Workspace slice maps: closure-margin heat maps with the conventional boundary and the
recovered region marked (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_workspace_slices"]


def plot_workspace_slices(result: Any, path: str | Path, *, max_slices: int = 4) -> Path:
    """Writes heat maps of the wrap-aware closure margin over (axis 0, axis 1) slices.

    One panel per value of the third grid axis (at most `max_slices`, evenly picked). Each
    panel shows the margin (colour, 0 = no closure), the conventional workspace's boundary
    (black contour) and the recovered region (hatched: wrapping-allowed, not conventional).

    Args:
        result: a `WorkspaceResult`.
        path: output image file (e.g. "map.png").
        max_slices: the most panels.

    Returns:
        The written path.
    """
    from wrapjax._src.viz.rollout_plots import _plt

    plt = _plt()

    g = result.grid
    ax0, ax1, ax2 = g.axes
    n2 = len(ax2)
    ks = np.unique(np.linspace(0, n2 - 1, min(max_slices, n2)).round().astype(int))
    fig, axs = plt.subplots(
        1, len(ks), figsize=(4.2 * len(ks) + 1.0, 3.8), squeeze=False, layout="constrained"
    )
    im = None
    for ax, k in zip(axs[0], ks, strict=True):
        margin = result.margin[:, :, k].T
        conv = result.conventional[:, :, k].T.astype(float)
        rec = result.recovered[:, :, k].T.astype(float)
        ext = [ax0[0], ax0[-1], ax1[0], ax1[-1]]
        im = ax.imshow(
            margin,
            origin="lower",
            aspect="auto",
            extent=ext,
            vmin=0.0,
            vmax=max(1e-12, float(result.margin.max())),
            cmap="viridis",
        )
        if len(ax0) > 1 and len(ax1) > 1:
            X, Y = np.meshgrid(ax0, ax1)
            if conv.max() > 0 and conv.min() < 1:
                ax.contour(X, Y, conv, levels=[0.5], colors="k", linewidths=1.5)
            if rec.max() > 0:
                ax.contourf(X, Y, rec, levels=[0.5, 1.5], colors="none", hatches=["//"])
        ax.set_xlabel(f"{g.names[0]} (deg)")
        ax.set_ylabel(f"{g.names[1]} (deg)")
        ax.set_title(f"{g.names[2]} = {ax2[k]:g} deg", fontsize=10)
    fig.colorbar(im, ax=list(axs[0]), label="closure margin (wrapping allowed)")
    f = result.fractions
    fig.suptitle(
        f"{result.mode}: conventional {f['conventional']:.3f}, wrapping {f['wrapping']:.3f}, "
        f"recovered {f['recovered']:.3f} (hatched; black: conventional boundary)",
        fontsize=10,
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
