"""`wrapjax.plot_tendons` and the CLI's `write_tendon_plots`: what the figures show.

The markers are checked against the closed-form angles where the spool model's carried state
changes (entry at -2 asin(r / R), a full turn at pi + 2 acos(r / R)), the curves against the
analysis arrays, the labels against the units; every test leaves no figure open.
"""

import matplotlib
import numpy as np
import pytest

import wrapjax as wj
from tests.mjcf_models import HI, LO, SPOOL_XML, THETA_IN, THETA_TURN, N
from wrapjax._src.viz.tendon_plots import MUJOCO_GID, STATE_CHANGE_GID, write_tendon_plots

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

SLIDE_XML = """
<mujoco>
  <worldbody>
    <site name="w" pos="0 0 1"/>
    <body name="c"><joint name="rail" type="slide" axis="1 0 0"/><geom size="0.1"/>
      <site name="sc" pos="0 0.1 0"/></body>
  </worldbody>
  <tendon><spatial name="rope"><site site="w"/><site site="sc"/></spatial></tendon>
</mujoco>
"""


@pytest.fixture(scope="module")
def spool():
    model = wj.load_mjcf(SPOOL_XML)
    traj = wj.sweep_trajectory(model, N, ranges={"hinge": (LO, HI)})
    return model, traj, wj.analyse_tendons(model, traj)


@pytest.fixture(autouse=True)
def no_figure_left_open():
    before = set(plt.get_fignums())
    yield
    assert set(plt.get_fignums()) == before, "a figure was left open"


def lines(ax, gid):
    return [ln for ln in ax.get_lines() if ln.get_gid() == gid]


def test_markers_at_the_carried_state_changes_and_labels_with_units(spool):
    model, traj, res = spool
    theta = np.linspace(LO, HI, N)
    changes = [int(np.argmax(theta > THETA_IN)), int(np.argmax(theta > THETA_TURN))]
    fig = wj.plot_tendons(model, traj, res, unit="m")
    try:
        ax_l, ax_m = fig.axes[:2]
        assert ax_l.get_ylabel() == "tendon length (m)"
        assert ax_m.get_ylabel() == "moment arm -dL/dq about hinge (m)"
        assert ax_m.get_xlabel() == "hinge (deg)"
        assert [t.get_text() for t in ax_l.get_legend().get_texts()] == ["1: cable"]
        for ax, y in ((ax_l, res.length[0, :, 0]), (ax_m, res.moment_arm[0, :, 0, 0])):
            (solid,) = [ln for ln in ax.get_lines() if ln.get_gid() is None]
            np.testing.assert_allclose(solid.get_xdata(), np.rad2deg(theta), rtol=1e-15)
            np.testing.assert_array_equal(solid.get_ydata(), y)  # every sample valid
            (ticks,) = lines(ax, STATE_CHANGE_GID)
            np.testing.assert_allclose(ticks.get_xdata(), np.rad2deg(theta[changes]), rtol=1e-15)
            np.testing.assert_array_equal(ticks.get_ydata(), y[changes])
            assert ticks.get_marker() == "|" and ticks.get_linestyle() == "None"
            (dashed,) = lines(ax, MUJOCO_GID)
            assert dashed.get_linestyle() == "--"
            shown = np.isfinite(np.asarray(dashed.get_ydata(), float))
            differs = res.differs[0, :, 0]
            assert differs.sum() > 20 and shown[differs].all()
            # Widened by one sample either side of the samples where MuJoCo differs, no more.
            wide = differs | np.r_[differs[1:], False] | np.r_[False, differs[:-1]]
            np.testing.assert_array_equal(shown, wide)
    finally:
        plt.close(fig)


def test_a_trajectory_without_sweep_is_plotted_against_the_sample(spool):
    model, traj, res = spool
    Q = traj.Q[0][::-1]  # (T, nq): from 9 rad back to -2.5 rad
    back = wj.analyse_tendons(model, Q)
    fig = wj.plot_tendons(model, Q, back, unit=None, title="backwards")
    try:
        ax_l, ax_m = fig.axes[:2]
        assert ax_m.get_xlabel() == "sample" and ax_l.get_ylabel() == "tendon length"
        assert ax_m.get_ylabel() == "moment arm -dL/dq about hinge"
        assert ax_l.get_title().startswith("backwards")
        s, n = back.side[0, :, 0], back.turns[0, :, 0]
        want = [t for t in range(1, N) if s[t] != s[t - 1] or n[t] != n[t - 1]]
        assert want  # the backwards sweep changes state too
        got = np.concatenate([ln.get_xdata() for ln in lines(ax_l, STATE_CHANGE_GID)])
        np.testing.assert_array_equal(got, want)
    finally:
        plt.close(fig)


def test_slide_moment_arm_is_dimensionless():
    model = wj.load_mjcf(SLIDE_XML)
    traj = wj.sweep_trajectory(model, 5)
    res = wj.analyse_tendons(model, traj)
    fig = wj.plot_tendons(model, traj, res, unit="cm")
    try:
        ax_l, ax_m = fig.axes[:2]
        assert ax_l.get_ylabel() == "tendon length (cm)"
        assert ax_m.get_ylabel() == "moment arm -dL/dq about rail (dimensionless)"
        assert ax_m.get_xlabel() == "rail (length unit)"
        assert not lines(ax_l, STATE_CHANGE_GID) and not lines(ax_l, MUJOCO_GID)  # no wraps
    finally:
        plt.close(fig)


def test_write_tendon_plots_writes_pngs_and_closes_its_figures(spool, tmp_path):
    model, traj, res = spool
    paths = write_tendon_plots(model, traj, res, tmp_path, stem="spool", unit="m")
    assert paths == [tmp_path / "spool_sweep_hinge.png"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    path = tmp_path / "one.png"
    plt.close(wj.plot_tendons(model, traj, res, 0, path))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_piece_or_mismatched_analysis_is_refused(spool):
    model, traj, res = spool
    with pytest.raises(ValueError, match=r"piece: expected an integer in \[0, 1\), got 1"):
        wj.plot_tendons(model, traj, res, 1)
    short = wj.TendonAnalysis(*(a[:, :10] for a in res))
    with pytest.raises(ValueError, match=r"res: its \(B, T\) = \(1, 10\) is not the trajectory"):
        wj.plot_tendons(model, traj, short)


def test_a_failed_save_leaves_no_figure_open(spool, tmp_path):
    model, traj, res = spool
    with pytest.raises(OSError):  # the autouse fixture checks no figure stayed open
        wj.plot_tendons(model, traj, res, 0, tmp_path / "no_such_folder" / "x.png")
