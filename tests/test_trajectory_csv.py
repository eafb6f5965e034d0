"""Trajectory CSV files (`wrapjax._src.io.trajectory_csv.load_trajectory`).

Expected rotations are built here in plain NumPy from the definitions (elementary rotations
multiplied out, Rodrigues' formula for axis-angle), not with the package's helpers.
"""

import math

import numpy as np
import pytest

from wrapjax._src.io.trajectory_csv import ACCEPTED_COLUMNS, Trajectory, load_trajectory


def _rx(d):
    c, s = math.cos(math.radians(d)), math.sin(math.radians(d))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(d):
    c, s = math.cos(math.radians(d)), math.sin(math.radians(d))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(d):
    c, s = math.cos(math.radians(d)), math.sin(math.radians(d))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _zyx(yaw, pitch, roll):
    return _rz(yaw) @ _ry(pitch) @ _rx(roll)


def _rodrigues(axis, theta):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * K @ K


ANGLES = [(10.0, 20.0, 30.0), (-40.0, 5.5, 170.0), (200.0, -80.0, -15.0)]


def _write(tmp_path, text, name="t.csv", encoding="utf-8"):
    p = tmp_path / name
    p.write_text(text, encoding=encoding)
    return p


def test_header_names_pick_the_columns(tmp_path):
    """`roll,pitch,yaw` is read by name, not by position."""
    rows = "\n".join(f"{r},{p},{y}" for y, p, r in ANGLES)
    tr = load_trajectory(_write(tmp_path, "roll,pitch,yaw\n" + rows + "\n"))
    assert isinstance(tr, Trajectory)
    assert tr.header_line and tr.kind == "euler_zyx_deg" and tr.time is None
    assert tr.columns == ("roll_deg", "pitch_deg", "yaw_deg")
    for R, (y, p, r) in zip(tr.R, ANGLES, strict=True):
        np.testing.assert_allclose(R, _zyx(y, p, r), atol=1e-14)
    np.testing.assert_array_equal(tr.values, np.array(ANGLES))  # canonical yaw, pitch, roll


def test_header_names_case_insensitive_with_units_and_time(tmp_path):
    text = "Time, ROLL_deg ,Yaw_Deg,pitch_rad\n"
    text += "".join(f"{0.1 * k},{r},{y},{math.radians(p)}\n" for k, (y, p, r) in enumerate(ANGLES))
    tr = load_trajectory(_write(tmp_path, text))
    np.testing.assert_allclose(tr.time, [0.0, 0.1, 0.2], rtol=0, atol=1e-15)
    assert tr.columns == ("time", "roll_deg", "yaw_deg", "pitch_rad")
    for R, (y, p, r) in zip(tr.R, ANGLES, strict=True):
        np.testing.assert_allclose(R, _zyx(y, p, r), atol=1e-13)


def test_headerless_is_yaw_pitch_roll_by_position(tmp_path):
    rows = "\n".join(",".join(map(str, a)) for a in ANGLES)
    tr = load_trajectory(_write(tmp_path, rows + "\n"))
    assert not tr.header_line and len(tr.R) == 3
    for R, a in zip(tr.R, ANGLES, strict=True):
        np.testing.assert_allclose(R, _zyx(*a), atol=1e-14)


def test_bom_before_headerless_file_keeps_the_first_row(tmp_path):
    rows = "\n".join(",".join(map(str, a)) for a in ANGLES)
    tr = load_trajectory(_write(tmp_path, "\ufeff" + rows + "\n"))
    assert not tr.header_line and len(tr.R) == 3
    np.testing.assert_allclose(tr.R[0], _zyx(*ANGLES[0]), atol=1e-14)
    tr2 = load_trajectory(_write(tmp_path, "\ufeffroll,pitch,yaw\n1,2,3\n", "h.csv"))
    assert tr2.header_line and tr2.columns == ("roll_deg", "pitch_deg", "yaw_deg")
    np.testing.assert_allclose(tr2.R[0], _zyx(3, 2, 1), atol=1e-14)


def test_typo_in_first_row_is_an_error_not_a_header(tmp_path):
    p = _write(tmp_path, "0,O.5,0\n1,2,3\n")
    with pytest.raises(ValueError) as e:
        load_trajectory(p)
    msg = str(e.value)
    assert str(p) in msg and "line 1" in msg and "column 2" in msg and "'O.5'" in msg


def test_bad_cell_names_file_line_and_column(tmp_path):
    p = _write(tmp_path, "# a comment\nyaw,pitch,roll\n\n0,0,0\n1,2,abc\n")
    with pytest.raises(ValueError) as e:
        load_trajectory(p)
    msg = str(e.value)
    assert str(p) in msg and "line 5" in msg and "column 3 (roll)" in msg
    p = _write(tmp_path, "yaw,pitch,roll\n0,0,0\n1,2,nan\n", "n.csv")
    with pytest.raises(ValueError, match=r"line 3, column 3 \(roll\): not finite"):
        load_trajectory(p)


def test_comments_and_blank_lines_are_skipped(tmp_path):
    p = _write(tmp_path, "# made by hand\n\nyaw,pitch,roll\n1,2,3  # first\n\n# x\n4,5,6\n")
    tr = load_trajectory(p)
    assert tr.header_line and len(tr.R) == 2
    np.testing.assert_allclose(tr.R[1], _zyx(4, 5, 6), atol=1e-14)
    np.testing.assert_array_equal(tr.line, [4, 7])


def test_wrong_cell_count_names_the_line(tmp_path):
    p = _write(tmp_path, "yaw,pitch,roll\n1,2,3\n4,5\n")
    with pytest.raises(ValueError, match=r"line 3: expected 3 cells \(yaw, pitch, roll\), got 2"):
        load_trajectory(p)
    p = _write(tmp_path, "0,0\n", "two.csv")
    with pytest.raises(ValueError, match=r"line 1: expected 3 angles"):
        load_trajectory(p)


def test_unknown_or_incomplete_header_lists_the_accepted_names(tmp_path):
    p = _write(tmp_path, "yaw,pitch,rol\n1,2,3\n")
    with pytest.raises(ValueError) as e:
        load_trajectory(p)
    msg = str(e.value)
    assert "line 1, column 3: unknown column 'rol'" in msg
    for name in ("yaw", "qw", "r11", "r33", "time"):
        assert name in msg
    assert set(ACCEPTED_COLUMNS) >= {"yaw", "qw", "r11", "time", "t"}
    with pytest.raises(ValueError, match=r"missing column\(s\) \['roll'\]"):
        load_trajectory(_write(tmp_path, "yaw,pitch\n1,2\n", "m.csv"))
    with pytest.raises(ValueError, match="mixes"):
        load_trajectory(_write(tmp_path, "yaw,pitch,roll,qw\n1,2,3,1\n", "x.csv"))
    with pytest.raises(ValueError, match="twice"):
        load_trajectory(_write(tmp_path, "yaw,yaw_deg,pitch,roll\n1,1,2,3\n", "d.csv"))


def test_quaternion_columns_normalised(tmp_path):
    cases = [((1, 2, 3), 0.7), ((0, 0, 1), math.pi - 0.1), ((-1, 0.5, 0), 2.5)]
    lines = ["t,qx,qy,qz,qw"]
    for k, (axis, th) in enumerate(cases):
        u = np.asarray(axis, float) / np.linalg.norm(axis)
        q = 2.5 * np.array([math.cos(th / 2), *(math.sin(th / 2) * u)])  # not unit
        lines.append(f"{k},{q[1]:.17g},{q[2]:.17g},{q[3]:.17g},{q[0]:.17g}")
    tr = load_trajectory(_write(tmp_path, "\n".join(lines) + "\n"))
    assert tr.kind == "quaternion_wxyz"
    np.testing.assert_array_equal(tr.time, [0, 1, 2])
    for R, (axis, th) in zip(tr.R, cases, strict=True):
        np.testing.assert_allclose(R, _rodrigues(axis, th), atol=1e-14)
    p = _write(tmp_path, "qw,qx,qy,qz\n1,0,0,0\n0,0,0,0\n", "z.csv")
    with pytest.raises(ValueError, match=r"z\.csv: line 3: zero quaternion"):
        load_trajectory(p)


def test_matrix_columns_row_major_and_checked(tmp_path):
    Rs = [_rodrigues((1, 2, 3), 0.7), _rodrigues((0, 1, 0), -2.0)]
    head = ",".join(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
    body = "\n".join(",".join(f"{v:.9f}" for v in R.ravel()) for R in Rs)
    tr = load_trajectory(_write(tmp_path, head + "\n" + body + "\n"))
    assert tr.kind == "matrix"
    for R, Rt in zip(tr.R, Rs, strict=True):
        np.testing.assert_allclose(R, Rt, atol=2e-9)  # row-major (transposed would fail)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)  # re-orthonormalised
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    bad = 1.1 * Rs[0]
    p = _write(tmp_path, head + "\n" + body + "\n" + ",".join(map(str, bad.ravel())), "b.csv")
    with pytest.raises(ValueError, match=r"b\.csv: line 4: r11\.\.r33 is not a rotation"):
        load_trajectory(p)
    refl = Rs[0] @ np.diag([1.0, 1.0, -1.0])  # orthonormal, det = -1
    p = _write(tmp_path, head + "\n" + ",".join(map(str, refl.ravel())), "r.csv")
    with pytest.raises(ValueError, match="det"):
        load_trajectory(p)


def test_time_must_increase(tmp_path):
    p = _write(tmp_path, "time,yaw,pitch,roll\n0,0,0,0\n1,0,0,0\n1,0,0,0\n")
    with pytest.raises(ValueError, match=r"line 4, column 1 \(time\): time must increase"):
        load_trajectory(p)


def test_no_samples_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match="no samples"):
        load_trajectory(_write(tmp_path, "yaw,pitch,roll\n# nothing\n"))
    with pytest.raises(FileNotFoundError, match="no such trajectory file"):
        load_trajectory(tmp_path / "nope.csv")


def test_large_file_fast_path_matches_definition(tmp_path):
    """Many rows (the vectorised path): same numbers as the definition, row by row."""
    rng = np.random.default_rng(0)
    A = rng.uniform(-180, 180, size=(3000, 3))
    lines = ["pitch_deg,yaw_deg,roll_deg"] + [f"{p:.17g},{y:.17g},{r:.17g}" for y, p, r in A]
    tr = load_trajectory(_write(tmp_path, "\n".join(lines) + "\n"))
    np.testing.assert_array_equal(tr.values, A)
    for k in (0, 1234, 2999):
        np.testing.assert_allclose(tr.R[k], _zyx(*A[k]), atol=1e-14)
    np.testing.assert_array_equal(tr.line, np.arange(2, 3002))
