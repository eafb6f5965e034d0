"""Workspace slice maps: closure-margin heat maps with the conventional boundary, the
recovered region and, when the map has one, the cable-interference region marked
(matplotlib, Agg backend).

Each grid pose is one cell centred on its grid value (cell edges at the midpoints between
grid values, the end cells extended by half the neighbouring step, a lone value given
+/- `LONE_HALF_WIDTH_DEG`), so cells, contour and hatching share one geometry. Poses that are
not in wrench closure are drawn in their own colour (`NOT_IN_CLOSURE_COLOR`), apart from the
colour scale of the margin.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_workspace_slices", "workspace_figure"]

#: Colour of poses that are not in closure (wrapping allowed); not on the margin scale.
NOT_IN_CLOSURE_COLOR = "#d0d0d0"
#: Half width of the cell of an axis with a single value, deg.
LONE_HALF_WIDTH_DEG = 0.5
#: Colour of the hatching of "wrapping allowed, but the cables interfere".
INTERFERE_COLOR = "#d62728"
#: Legend label of that region.
INTERFERE_LABEL = "wrapping allowed, cables interfere"


def _cell_edges(v: np.ndarray) -> np.ndarray:
    """Cell edges (N + 1,) around grid values v (N,), deg: midpoints, ends half a step out."""
    v = np.asarray(v, np.float64)
    if v.size == 1:
        return np.array([v[0] - LONE_HALF_WIDTH_DEG, v[0] + LONE_HALF_WIDTH_DEG])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def _slice_indices(v: np.ndarray, max_slices: int) -> np.ndarray:
    """Indices of the third-axis values shown: evenly picked, ends included, and the value 0
    (the home spin or roll) whenever the grid has it."""
    n = len(v)
    ks = list(np.unique(np.linspace(0, n - 1, min(max_slices, n)).round().astype(int)))
    zero = np.nonzero(np.abs(np.asarray(v)) < 1e-9)[0]
    if zero.size and zero[0] not in ks:
        k0 = int(zero[0])
        inner = [k for k in ks if 0 < k < n - 1] or ks
        nearest = min(inner, key=lambda k: abs(k - k0))
        ks[ks.index(nearest)] = k0
    return np.array(sorted(ks), dtype=int)


def workspace_figure(result: Any, *, max_slices: int = 4):
    """The slice-map figure of a `WorkspaceResult` (see `plot_workspace_slices`).

    Returns:
        The matplotlib `Figure` (not yet drawn or saved; close it when done).
    """
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from wrapjax._src.viz.rollout_plots import _plt

    plt = _plt()
    g = result.grid
    ax0, ax1, ax2 = (np.asarray(a, np.float64) for a in g.axes)
    ks = _slice_indices(ax2, max_slices)
    width = max(4.2 * len(ks) + 1.0, 6.5)
    fig, axs = plt.subplots(1, len(ks), figsize=(width, 4.4), squeeze=False, layout="constrained")
    cmap = plt.get_cmap("viridis").with_extremes(bad=NOT_IN_CLOSURE_COLOR)
    norm = Normalize(0.0, max(1e-12, float(np.max(result.margin))))
    e0, e1 = _cell_edges(ax0), _cell_edges(ax1)
    mesh = None
    for ax, k in zip(axs[0], ks, strict=True):
        closed = np.asarray(result.wrapping[:, :, k], bool).T  # (N1, N0)
        margin = np.ma.masked_array(np.asarray(result.margin[:, :, k], float).T, mask=~closed)
        conv = np.asarray(result.conventional[:, :, k], float).T
        rec = np.asarray(result.recovered[:, :, k], float).T
        clash = None
        if getattr(result, "cables_clear", None) is not None:
            clash = (closed & ~np.asarray(result.cables_clear[:, :, k], bool).T).astype(float)
        mesh = ax.pcolormesh(e0, e1, margin, cmap=cmap, norm=norm, shading="flat")
        if len(ax0) > 1 and len(ax1) > 1:
            X, Y = np.meshgrid(ax0, ax1)
            if conv.max() > 0 and conv.min() < 1:
                ax.contour(X, Y, conv, levels=[0.5], colors="k", linewidths=1.5)
            if rec.max() > 0:
                ax.contourf(X, Y, rec, levels=[0.5, 1.5], colors="none", hatches=["//"])
            if clash is not None and clash.max() > 0:
                with plt.rc_context({"hatch.color": INTERFERE_COLOR}):
                    ax.contourf(X, Y, clash, levels=[0.5, 1.5], colors="none", hatches=["xx"])
                ax.contour(X, Y, clash, levels=[0.5], colors=INTERFERE_COLOR, linewidths=1.0)
        ax.set_xlim(e0[0], e0[-1])
        ax.set_ylim(e1[0], e1[-1])
        ax.set_xlabel(f"{g.names[0]} (deg)")
        ax.set_ylabel(f"{g.names[1]} (deg)")
        ax.set_title(f"{g.names[2]} = {ax2[k]:g} deg", fontsize=10)
    fig.colorbar(mesh, ax=list(axs[0]), label="closure margin (wrapping allowed)")
    handles = [
        Patch(facecolor=NOT_IN_CLOSURE_COLOR, edgecolor="0.4", label="not in closure"),
        Patch(facecolor="white", edgecolor="0.4", hatch="//", label="recovered"),
        Line2D([], [], color="k", lw=1.5, label="conventional boundary"),
    ]
    f = result.fractions
    extra = ""
    if getattr(result, "cables_clear", None) is not None:
        handles.append(
            Patch(facecolor="white", edgecolor=INTERFERE_COLOR, hatch="xx", label=INTERFERE_LABEL)
        )
        d = result.cable_diameter
        dtxt = f"{d[0]:g}" if d and len(set(d)) == 1 else "per cable"
        extra = f", cables clear {f['cables_clear']:.3f} (cable diameter {dtxt})"
    fig.legend(
        handles=handles, loc="outside lower center", ncols=len(handles), fontsize=9, frameon=False
    )
    fig.suptitle(
        f"{result.mode} mode: SO(3)-volume fractions\n"
        f"conventional {f['conventional']:.3f}, wrapping {f['wrapping']:.3f}, "
        f"recovered {f['recovered']:.3f}{extra}",
        fontsize=10,
    )
    return fig


def plot_workspace_slices(result: Any, path: str | Path, *, max_slices: int = 4) -> Path:
    """Writes heat maps of the wrap-aware closure margin over (axis 0, axis 1) slices.

    One panel per shown value of the third grid axis (at most `max_slices`, evenly picked
    with both ends, and 0 whenever the grid has it). Each panel shows the margin (colour, one
    cell per pose centred on its grid value), the poses not in closure (grey), the
    conventional workspace's boundary (black contour), the recovered region (hatched:
    wrapping-allowed, not conventional) and, for a map with `cables_clear`, the poses where
    wrapping is allowed but the cables interfere (red cross-hatching inside a red contour);
    a legend names the marks.

    Args:
        result: a `WorkspaceResult`.
        path: output image file (e.g. "map.png").
        max_slices: the most panels.

    Returns:
        The written path.
    """
    from wrapjax._src.viz.rollout_plots import _plt

    fig = workspace_figure(result, max_slices=max_slices)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path
