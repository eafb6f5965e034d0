"""Pictures of rollouts: unit labels, and the 3D configuration's limits and aspect.

Issue 8, items 5 (plots labelled with the robot's unit) and 12 (3D limits from all drawn
points, equal aspect, a close-up that follows the link's axis).
"""

import math

import jax
import matplotlib
import numpy as np
import pytest

import wrapjax as wj

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _rot_y(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _tall_robot(units="m"):
    """A link much taller than the base radius (the old limits cut it at 1.5 x max |P|)."""
    ang = np.array([0.0, 0.5, 1.0, 1.5]) * math.pi
    P = 39.0 * np.stack([np.cos(ang), np.sin(ang), np.zeros(4)], axis=-1)
    return wj.Robot(a=1.0, P=P, rA=ang, h=[20.0, 40.0, 60.0, 80.0], L=100.0, units=units)


_rollout = jax.jit(wj.rollout)


def _tilt_rollout(robot, tilt_deg):
    """A rollout from R = I (all cables free) to R = Ry(tilt), 41 samples (one compilation)."""
    R = np.stack([_rot_y(t) for t in np.deg2rad(np.linspace(0.0, tilt_deg, 41))])
    s0 = wj.initial_state(robot, R[0], np.zeros(robot.m, dtype=int))
    return R, _rollout(robot, R, s0)[1]


def _tilted(robot, tilt_deg):
    """The last rotation and output sample of `_tilt_rollout`."""
    R, out = _tilt_rollout(robot, tilt_deg)
    return R[-1], jax.tree_util.tree_map(lambda v: np.asarray(v[-1]), out)


def _paper_final():
    robot = wj.paper_robot()
    theta, R = wj.paper_trajectory("z", step_deg=1.0)
    _, out = _rollout(robot, R, wj.paper_initial_state(robot))
    return robot, np.asarray(R[-1]), jax.tree_util.tree_map(lambda v: np.asarray(v[-1]), out)


def _limits(ax):
    return np.array([ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()])  # (3, 2)


def _inside(points, lim, tol=1e-9):
    points = np.atleast_2d(points)
    return bool(np.all((points >= lim[:, 0] - tol) & (points <= lim[:, 1] + tol)))


def _drawn_points(ax):
    """(N, 3) every point of every line and marker drawn in a 3D axes."""
    pts = [np.stack(line.get_data_3d(), axis=-1) for line in ax.lines]
    for coll in ax.collections:
        if hasattr(coll, "_offsets3d"):  # scatter markers
            pts.append(np.stack([np.ravel(c) for c in coll._offsets3d], axis=-1))
    return np.concatenate(pts)


def _helix(robot, R, i, lam, w, b):
    """Cable i's helix in world coordinates, from the maths (not from the plotting code)."""
    a, rA, h = float(robot.a), float(robot.rA[i]), float(robot.h[i])
    r = np.linspace(0.0, w, 50)
    ang = rA + lam * r
    return np.stack([a * np.cos(ang), a * np.sin(ang), h + b * r], axis=-1) @ R.T


def _expected_points(robot, R, out_t, length):
    """Base points, attachments, leave points, helices and the link's both rims, world frame."""
    a = float(robot.a)
    rA, h = np.asarray(robot.rA), np.asarray(robot.h)
    A = np.stack([a * np.cos(rA), a * np.sin(rA), h], axis=-1) @ R.T
    th = np.linspace(0, 2 * math.pi, 73)
    rim = np.stack([a * np.cos(th), a * np.sin(th), np.zeros_like(th)], axis=-1)
    rims = np.concatenate([rim, rim + [0.0, 0.0, length]]) @ R.T
    hel = [
        _helix(robot, R, i, int(out_t.lam[i]), float(out_t.wrap_angle[i]), float(out_t.pitch[i]))
        for i in range(robot.m)
        if out_t.lam[i] != 0
    ]
    return dict(P=np.asarray(robot.P), A=A, B=out_t.leave_point, rims=rims, hel=hel)


def _axes(fig):
    titles = [ax.get_title() for ax in fig.axes]
    return fig.axes[titles.index("whole robot")], fig.axes[titles.index("close-up of the link")]


# --- item 5: labels in the robot's unit ------------------------------------------------------


def test_plot_lengths_labels_with_the_unit():
    robot = _tall_robot()
    _, out = _tilt_rollout(robot, 35)
    x = np.linspace(0.0, 35.0, 41)
    fig = wj.plot_lengths(x, out, unit=robot.units)
    assert fig.axes[0].get_ylabel() == "cable length (m)"
    fig = wj.plot_lengths(x, out)  # no unit known: no unit written
    assert fig.axes[0].get_ylabel() == "cable length"
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["cable 1", "cable 2", "cable 3", "cable 4"]


def test_plot_configuration_labels_with_the_unit():
    robot = _tall_robot(units="m")
    R, out_t = _tilted(robot, 35)
    fig = wj.plot_configuration(robot, R, out_t)
    for ax in _axes(fig):
        assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == ("x (m)", "y (m)", "z (m)")
    fig = wj.plot_configuration(robot.replace(units=None), R, out_t)
    assert _axes(fig)[0].get_xlabel() == "x"
    legend = [t.get_text() for t in _axes(fig)[0].get_legend().get_texts()]
    assert legend[0].startswith("cable 1:") and len(legend) == 4


# --- item 12: limits from every point, equal aspect, a close-up along the axis --------------------


@pytest.mark.parametrize("tilt_deg", [0, 35])
def test_whole_view_contains_every_point_with_equal_aspect(tilt_deg):
    robot = _tall_robot()
    R, out_t = _tilted(robot, tilt_deg)
    fig = wj.plot_configuration(robot, R, out_t)
    whole, _ = _axes(fig)
    lim = _limits(whole)
    exp = _expected_points(robot, R, out_t, length=100.0)
    for key in ("P", "A", "B", "rims"):
        assert _inside(exp[key], lim), key
    # The link's top (R e_z L) is far above the base points: the old limits cut it.
    assert _inside(R[:, 2] * 100.0, lim)
    assert _inside(_drawn_points(whole), lim)
    spans = lim[:, 1] - lim[:, 0]
    np.testing.assert_allclose(spans, spans[0], rtol=1e-12)
    box = np.asarray(whole.get_box_aspect(), dtype=float)
    np.testing.assert_allclose(box / box[0], 1.0, rtol=1e-12)
    # Not absurdly loose: the largest extent of the points fills most of the box.
    pts = np.concatenate([exp["P"], exp["rims"]])
    assert (pts.max(axis=0) - pts.min(axis=0)).max() > 0.8 * spans[0]


def test_whole_view_of_the_paper_robot_contains_helices():
    robot, R, out_t = _paper_final()
    fig = wj.plot_configuration(robot, R, out_t)
    whole, close = _axes(fig)
    lim = _limits(whole)
    length = 1.2 * 24.2  # the drawn length of an infinite link: 1.2 x the highest attachment
    exp = _expected_points(robot, R, out_t, length=length)
    assert len(exp["hel"]) == 4  # all four cables wrap at 540 deg
    for pts in [exp["P"], exp["A"], exp["B"], exp["rims"], *exp["hel"]]:
        assert _inside(pts, lim)
    assert _inside(_drawn_points(whole), lim)
    spans = lim[:, 1] - lim[:, 0]
    np.testing.assert_allclose(spans, spans[0], rtol=1e-12)
    box = np.asarray(whole.get_box_aspect(), dtype=float)
    np.testing.assert_allclose(box / box[0], 1.0, rtol=1e-12)  # matplotlib's default is 4:4:3
    # The close-up holds the attachments, leave points and helices.
    cl = _limits(close)
    for pts in [exp["A"], exp["B"], *exp["hel"]]:
        assert _inside(pts, cl)


@pytest.mark.parametrize("tilt_deg", [0, 35, 60])
def test_close_up_follows_the_link_axis(tilt_deg):
    robot = _tall_robot()
    R, out_t = _tilted(robot, tilt_deg)
    fig = wj.plot_configuration(robot, R, out_t)
    _, close = _axes(fig)
    lim = _limits(close)
    centre = lim.mean(axis=1)
    axis = R[:, 2]
    # The centre of the close-up lies on the link's axis (the line through the joint along R e_z).
    off_axis = centre - (centre @ axis) * axis
    assert np.linalg.norm(off_axis) < 1e-9 * np.abs(lim).max()
    # It holds every attachment and leave point, and the link between them, rim included.
    exp = _expected_points(robot, R, out_t, length=100.0)
    assert _inside(exp["A"], lim) and _inside(exp["B"], lim)
    s = np.concatenate([exp["A"], exp["B"]]) @ axis
    th = np.linspace(0, 2 * math.pi, 73)
    rim = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=-1) @ R.T  # a = 1
    for z in (s.min(), s.max()):
        assert _inside(rim + z * axis, lim)
    # A close-up: much smaller than the whole view.
    whole_span = np.ptp(_limits(_axes(fig)[0]), axis=1).max()
    assert np.ptp(lim, axis=1).max() < 0.9 * whole_span
    # Equal scale on the three axes: the box's sides are proportional to the limits' spans.
    spans = lim[:, 1] - lim[:, 0]
    box = np.asarray(close.get_box_aspect(), dtype=float)
    np.testing.assert_allclose(box / box.max(), spans / spans.max(), rtol=1e-9)
