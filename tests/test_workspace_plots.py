"""Workspace pictures: title inside the figure, one pose, default slices, cell edges, colours.

The figures are built from hand-made `WorkspaceResult`s (the values are chosen here, not
computed), and inspected after `fig.canvas.draw()`: text extents in display pixels, the
pcolormesh cell edges in data coordinates and the rendered colour of chosen cells.
"""

import warnings

import matplotlib
import matplotlib.figure
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

import wrapjax as wj

matplotlib.use("Agg")


def _result(grid, margin, wrapping, conventional=None, mode="continuation"):
    shape = grid.shape
    margin = np.asarray(margin, float).reshape(shape)
    wrapping = np.asarray(wrapping, bool).reshape(shape)
    conv = np.zeros(shape, bool) if conventional is None else np.asarray(conventional, bool)
    conv = conv.reshape(shape)
    rec = wrapping & ~conv
    fr = {
        "conventional": float(conv.mean()),
        "wrapping": float(wrapping.mean()),
        "recovered": float(rec.mean()),
    }
    m = 4
    return wj.WorkspaceResult(
        grid=grid,
        mode=mode,
        conventional=conv,
        wrapping=wrapping,
        recovered=rec,
        margin=margin,
        margin_conventional=np.where(conv, margin, 0.0),
        admissible=np.ones(shape, bool),
        interference_free=conv.copy(),
        feasible=None,
        fractions=fr,
        count_fractions=dict(fr),
        lam=np.zeros(shape + (m,), np.int8),
        n=np.zeros(shape + (m,), np.int16),
    )


@pytest.fixture
def figures(monkeypatch, tmp_path):
    """Calls `wj.plot_workspace` and returns the figure it saved (drawn)."""
    saved = []
    orig = matplotlib.figure.Figure.savefig

    def spy(self, *a, **k):
        saved.append(self)
        return orig(self, *a, **k)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)

    def make(result, **kw):
        saved.clear()
        wj.plot_workspace(result, tmp_path / "map.png", **kw)
        assert len(saved) == 1
        fig = saved[0]
        FigureCanvasAgg(fig)  # pyplot.close detached its canvas
        fig.canvas.draw()
        return fig

    return make


def _panels(fig):
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


def _inside(bb, fbb, tol=0.5):
    return (
        bb.x0 >= fbb.x0 - tol
        and bb.x1 <= fbb.x1 + tol
        and bb.y0 >= fbb.y0 - tol
        and bb.y1 <= fbb.y1 + tol
    )


def _texts(fig):
    r = fig.canvas.get_renderer()
    out = []
    if fig._suptitle is not None:
        out.append(fig._suptitle)
    for ax in _panels(fig):
        out += [ax.title, ax.xaxis.label, ax.yaxis.label]
    for lg in fig.legends:
        out += list(lg.get_texts())
    return [(t.get_text(), t.get_window_extent(r)) for t in out if t.get_text()]


@pytest.mark.parametrize("spins", [[0.0], [-60.0, 0.0, 60.0]])
def test_titles_and_legend_inside_the_figure(figures, spins):
    g = wj.tilt_grid(np.linspace(-180, 180, 9), np.linspace(0, 60, 4), spins)
    rng = np.random.default_rng(0)
    res = _result(g, rng.uniform(0, 0.3, g.shape), rng.uniform(size=g.shape) > 0.3)
    fig = figures(res)
    texts = _texts(fig)
    assert any("recovered" in t for t, _ in texts)  # the summary title is there
    assert sum(t.startswith("spin = ") for t, _ in texts) == len(spins)
    for text, bb in texts:
        assert _inside(bb, fig.bbox), (text, bb, fig.bbox)


def test_single_pose_panel_not_empty_and_no_warnings(figures):
    g = wj.tilt_grid([30.0], [20.0], [0.0])
    res = _result(g, [0.2], [True])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig = figures(res)
    (ax,) = _panels(fig)
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 < 30.0 < x1 and y0 < 20.0 < y1
    meshes = [c for c in ax.collections if isinstance(c, matplotlib.collections.QuadMesh)]
    assert len(meshes) == 1 and meshes[0].get_array().size == 1


def test_default_slices_include_spin_zero(figures):
    g = wj.tilt_grid(np.linspace(-180, 180, 5), np.linspace(0, 60, 3), np.linspace(-90, 90, 7))
    res = _result(g, np.full(g.shape, 0.1), np.ones(g.shape, bool))
    fig = figures(res)
    titles = [ax.get_title() for ax in _panels(fig)]
    assert len(titles) == 4
    assert "spin = 0 deg" in titles
    # The ends of the axis are still shown.
    assert "spin = -90 deg" in titles and "spin = 90 deg" in titles


def test_cell_edges_at_grid_midpoints(figures):
    a0 = np.array([-90.0, -30.0, 0.0, 60.0])
    a1 = np.array([0.0, 10.0, 40.0])
    g = wj.tilt_grid(a0, a1, [0.0])
    res = _result(g, np.linspace(0, 0.3, g.size), np.ones(g.shape, bool))
    fig = figures(res)
    (ax,) = _panels(fig)
    (mesh,) = [c for c in ax.collections if isinstance(c, matplotlib.collections.QuadMesh)]
    xy = np.asarray(mesh.get_coordinates())  # (N1 + 1, N0 + 1, 2)
    # Midpoints between grid values, the ends half a step out (worked by hand).
    np.testing.assert_allclose(xy[0, :, 0], [-120.0, -60.0, -15.0, 30.0, 90.0])
    np.testing.assert_allclose(xy[:, 0, 1], [-5.0, 5.0, 25.0, 55.0])
    # Each cell is centred on its grid value: the colour of cell (i0, i1) is margin[i0, i1].
    np.testing.assert_allclose(np.asarray(mesh.get_array()).reshape(3, 4), res.margin[:, :, 0].T)


def _pixel(fig, ax, x, y):
    px, py = ax.transData.transform((x, y))
    img = np.asarray(fig.canvas.buffer_rgba())
    h = img.shape[0]
    return img[int(round(h - py)), int(round(px)), :3] / 255.0


def test_not_in_closure_has_its_own_colour(figures):
    a0 = np.linspace(-180, 180, 7)
    a1 = np.linspace(0, 60, 5)
    g = wj.tilt_grid(a0, a1, [0.0])
    wrapping = np.ones(g.shape, bool)
    margin = np.full(g.shape, 0.25)
    wrapping[1, 1, 0] = False  # not in closure
    margin[1, 1, 0] = 0.0
    margin[4, 3, 0] = 1e-6  # in closure, margin about 0
    conv = np.ones(g.shape, bool)  # no hatching anywhere
    res = _result(g, margin, wrapping, conventional=conv)
    fig = figures(res)
    (ax,) = _panels(fig)
    c_out = _pixel(fig, ax, a0[1], a1[1])
    c_small = _pixel(fig, ax, a0[4], a1[3])
    c_mid = _pixel(fig, ax, a0[2], a1[2])
    assert np.abs(c_out - c_small).max() > 0.2, (c_out, c_small)
    assert np.abs(c_mid - c_small).max() > 0.05  # the colour scale still shows margins
    # A legend names the special colour.
    leg = [
        t.get_text()
        for lg in (ax.get_legend(), fig.legends[0] if fig.legends else None)
        if lg is not None
        for t in lg.get_texts()
    ]
    assert any("not in closure" in t for t in leg), leg
