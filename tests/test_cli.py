"""The command line: `wrapjax paper` and `wrapjax rollout`."""

import io
import json
import math
import shutil
import subprocess
import sys

import jax
import numpy as np
import pytest

import wrapjax as wj
from wrapjax.cli import main, parse_args


def test_paper_json_reproduces_final_configuration(capsys, tmp_path):
    """The 540 deg state, derived by hand in test_rollout (Table 5), via the CLI's JSON."""
    assert main(["paper", "--json", "--out-dir", str(tmp_path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["theta_z_deg"]) == 1081 and doc["theta_z_deg"][-1] == 540.0
    assert len(doc["cables"]) == 4
    b = math.acos(1 / 39)
    expect = [
        (-1, 2, 5 * math.pi - b),
        (-1, 1, 3 * math.pi - math.pi / 6 - b),
        (-1, 0, math.pi - b),
        (-1, 1, 3 * math.pi - math.pi / 6 - b),
    ]
    for c, (lam, n, w) in zip(doc["cables"], expect, strict=True):
        assert {"lam", "n", "wrap_angle", "length"} <= set(c)
        assert len(c["length"]) == 1081
        assert (c["lam"][-1], c["n"][-1]) == (lam, n)
        assert c["wrap_angle"][-1] == pytest.approx(w, abs=1e-9)
    assert (tmp_path / "paper_trajectory1_lengths.png").stat().st_size > 10_000
    assert (tmp_path / "paper_trajectory1_final.png").stat().st_size > 10_000


def test_paper_text_and_tilted(capsys, tmp_path):
    assert main(["paper", "--trajectory", "tilted", "--out-dir", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "trajectory 2" in text and "541 samples" in text
    # Cable 2 (free at the start) starts to wrap with lam = -1 somewhere along the sweep.
    assert "(0, 0) -> (-1, 0)" in text


def test_rollout_cli_matches_api(capsys, tmp_path):
    toml = tmp_path / "robot.toml"
    robot = wj.paper_robot()
    wj.save_robot(robot, toml, lam=[-1, 0, 1, 0], n=[0, 0, 0, 0])
    csv = tmp_path / "traj.csv"
    yaw = np.arange(0, 181, 1.0)
    rows = ["yaw_deg,pitch_deg,roll_deg"] + [f"{y},5,2" for y in yaw]
    csv.write_text("\n".join(rows) + "\n")
    assert main(["rollout", str(toml), str(csv), "--json", "--no-plots"]) == 0
    doc = json.loads(capsys.readouterr().out)
    R = np.asarray(
        wj.euler_zyx_deg(np.stack([yaw, np.full_like(yaw, 5), np.full_like(yaw, 2)], -1))
    )
    s0 = wj.initial_state(robot, R[0], [-1, 0, 1, 0])
    _, out = wj.rollout(robot, R, s0)
    for i, c in enumerate(doc["cables"]):
        np.testing.assert_allclose(c["length"], np.asarray(out.length[:, i]), rtol=1e-12)
        assert c["lam"] == np.asarray(out.lam[:, i]).tolist()
    assert main(["rollout", str(toml), str(csv), "--out-dir", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("sample,yaw_deg,pitch_deg,roll_deg,length_1,wrap_angle_1")
    assert len(lines) == 1 + len(yaw)
    assert (tmp_path / "traj_lengths.png").exists()


def test_cli_errors_name_the_problem(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot]\na = 1.0\nb = 2\n[[cable]]\nP = [39.0, 0, 0]\nrA = 0.0\nh = 1.0\n")
    csv = tmp_path / "t.csv"
    csv.write_text("0,0,0\n")
    assert main(["rollout", str(bad), str(csv)]) == 2
    assert "unknown key(s) ['b']" in capsys.readouterr().err
    good = tmp_path / "good.toml"
    wj.save_robot(wj.paper_robot(), good, lam=[-1, 0, 1, 0])
    csv.write_text("0,0\n")
    assert main(["rollout", str(good), str(csv), "--no-plots"]) == 2
    assert "line 1: expected 3 angles" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("wrapjax") is None, reason="console script not installed")
def test_console_script_and_module_entry_points():
    for cmd in (["wrapjax"], [sys.executable, "-m", "wrapjax"]):
        r = subprocess.run([*cmd, "--help"], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and "paper" in r.stdout and "rollout" in r.stdout


def _robot_file(tmp_path, lam=(-1, 0, 1, 0)):
    toml = tmp_path / "robot.toml"
    wj.save_robot(wj.paper_robot(), toml, lam=list(lam), n=[0, 0, 0, 0])
    return toml


def _euler_file(tmp_path, angles, name="traj.csv", header="yaw_deg,pitch_deg,roll_deg"):
    p = tmp_path / name
    p.write_text(header + "\n" + "\n".join(",".join(map(repr, map(float, a))) for a in angles))
    return p


def _read_csv(text):
    lines = text.strip().splitlines()
    names = lines[0].split(",")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return {n: data[:, j] for j, n in enumerate(names)}


def test_negative_ranges_follow_their_option():
    """`--a0 -180:180:73` (space, not '=') is the option's value, in every sub-command."""
    a = parse_args(["workspace", "--paper", "--a0", "-180:180:73", "--a1", "-60:60:13"])
    assert (a.a0, a.a1) == ("-180:180:73", "-60:60:13")
    a = parse_args(["workspace", "--paper", "--grid", "zyx", "--a2", "-1,0,1", "--a0=-5:5:3"])
    assert (a.a2, a.a0, a.grid) == ("-1,0,1", "-5:5:3", "zyx")
    assert parse_args(["design", "--paper", "--tilt", "-.5e1"]).tilt == -5.0
    # A flag is not given the next token; after `--` nothing is rewritten.
    a = parse_args(["rollout", "r.toml", "--json", "--", "-1.csv"])
    assert a.trajectory == "-1.csv" and a.format == "json"
    with pytest.raises(SystemExit):
        parse_args(["workspace", "--paper", "--a0"])


@pytest.mark.slow
def test_float32_before_or_after_the_subcommand(capsys, tmp_path):
    for argv in (
        ["--float32", "paper"],
        ["paper", "--float32"],
        ["--float32", "paper", "--float32"],
    ):
        assert parse_args(argv).float32 is True
    assert parse_args(["paper"]).float32 is False
    toml = _robot_file(tmp_path)
    yaw = np.arange(0.0, 91.0, 1.0)
    csv = _euler_file(tmp_path, [(y, 5.0, 2.0) for y in yaw])
    try:
        assert main(["rollout", str(toml), str(csv), "--json", "--no-plots", "--float32"]) == 0
    finally:
        jax.config.update("jax_enable_x64", True)
    doc = json.loads(capsys.readouterr().out)
    R = wj.euler_zyx_deg(np.stack([yaw, np.full_like(yaw, 5), np.full_like(yaw, 2)], -1))
    robot = wj.paper_robot()
    _, out = wj.rollout(robot, R, wj.initial_state(robot, R[0], [-1, 0, 1, 0]))
    got = np.array([c["length"] for c in doc["cables"]]).T
    ref = np.asarray(out.length)
    np.testing.assert_allclose(got, ref, rtol=2e-6)
    assert np.abs(got - ref).max() > 1e-9  # float32 really was used
    assert np.all(got == got.astype(np.float32))


def test_broken_pipe_is_a_quiet_exit_in_process(capsys, tmp_path, monkeypatch):
    """A reader that went away: main returns 0 and prints nothing (no traceback)."""
    toml = _robot_file(tmp_path)
    csv = _euler_file(tmp_path, [(float(k), 0.0, 0.0) for k in range(5)])

    class ClosedPipe(io.StringIO):
        def write(self, s):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    assert main(["rollout", str(toml), str(csv), "--no-plots", "--quiet"]) == 0
    monkeypatch.undo()
    assert capsys.readouterr().err == ""


@pytest.mark.slow
def test_broken_pipe_is_a_quiet_exit(tmp_path):
    """`wrapjax rollout ... | head -1` (the output is written in 20 pieces, > a pipe buffer)."""
    toml = _robot_file(tmp_path)
    csv = _euler_file(tmp_path, [(0.01 * k, 0.0, 0.0) for k in range(20000)])
    cmd = [sys.executable, "-m", "wrapjax", "rollout", str(toml), str(csv), "--no-plots"]
    cmd += ["--chunk-size", "1000"]
    producer = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    head = subprocess.run(["head", "-1"], stdin=producer.stdout, capture_output=True, timeout=300)
    producer.stdout.close()
    err = producer.stderr.read().decode()
    producer.stderr.close()
    assert producer.wait(timeout=300) == 0, err
    assert head.stdout.decode().startswith("sample,yaw_deg")
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_unreadable_paths_are_one_line_errors(capsys, tmp_path, monkeypatch):
    toml = _robot_file(tmp_path)
    csv = _euler_file(tmp_path, [(0.0, 0.0, 0.0)])
    folder = tmp_path / "folder"
    folder.mkdir()
    for argv in (["rollout", str(folder), str(csv)], ["rollout", str(toml), str(folder)]):
        assert main([*argv, "--no-plots"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err
        assert err.startswith("wrapjax rollout: error: ") and str(folder) in err
        assert "directory" in err.lower()
    import pathlib

    real = pathlib.Path.read_bytes

    def deny(self):
        if self == csv:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self)

    monkeypatch.setattr(pathlib.Path, "read_bytes", deny)
    assert main(["rollout", str(toml), str(csv), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert err == f"wrapjax rollout: error: {csv}: Permission denied\n"


@pytest.mark.slow
def test_rollout_cli_extra_columns_match_api(capsys, tmp_path):
    """--jacobian, --leave-point and --pitch: 1-based names, the API's numbers."""
    toml = _robot_file(tmp_path)
    yaw = np.arange(0.0, 361.0, 2.0)
    ang = np.stack([yaw, 10 * np.sin(np.deg2rad(yaw)), np.full_like(yaw, 3.0)], -1)
    csv = _euler_file(tmp_path, ang)
    argv = ["rollout", str(toml), str(csv), "--no-plots", "--jacobian", "--leave-point", "--pitch"]
    argv += ["--chunk-size", "16"]  # (the compilation of the chunk tests)
    assert main(argv) == 0
    cols = _read_csv(capsys.readouterr().out)
    robot = wj.paper_robot()
    R = wj.euler_zyx_deg(ang)
    _, out = wj.rollout(robot, R, wj.initial_state(robot, R[0], [-1, 0, 1, 0]))
    np.testing.assert_array_equal(cols["sample"], np.arange(len(yaw)))
    np.testing.assert_array_equal(cols["pitch_deg"], ang[:, 1])
    assert "length_0" not in cols and "jacobian_z_4" in cols
    for i in range(4):
        c = i + 1
        np.testing.assert_allclose(cols[f"length_{c}"], out.length[:, i], rtol=1e-12)
        np.testing.assert_allclose(cols[f"wrap_angle_{c}"], out.wrap_angle[:, i], atol=1e-12)
        np.testing.assert_array_equal(cols[f"lam_{c}"], out.lam[:, i])
        np.testing.assert_array_equal(cols[f"n_{c}"], out.n[:, i])
        np.testing.assert_array_equal(cols[f"valid_{c}"], out.valid[:, i])
        np.testing.assert_allclose(cols[f"pitch_{c}"], out.pitch[:, i], atol=1e-12)
        for k, ax in enumerate("xyz"):
            np.testing.assert_allclose(
                cols[f"leave_{ax}_{c}"], out.leave_point[:, i, k], atol=1e-12
            )
            np.testing.assert_allclose(
                cols[f"jacobian_{ax}_{c}"], out.jacobian[:, i, k], atol=1e-11
            )
    assert main([*argv, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["units"] == "cm" or "units" not in doc
    for i, c in enumerate(doc["cables"]):
        assert c["cable"] == i + 1
        np.testing.assert_allclose(c["jacobian"], out.jacobian[:, i], atol=1e-11)
        np.testing.assert_allclose(c["leave_point"], out.leave_point[:, i], atol=1e-12)
        np.testing.assert_allclose(c["pitch"], out.pitch[:, i], atol=1e-12)
    np.testing.assert_array_equal(doc["euler_zyx_deg"], ang)


@pytest.mark.parametrize("substeps", [1, pytest.param(3, marks=pytest.mark.slow)])
def test_rollout_chunks_carry_the_state(capsys, tmp_path, substeps):
    """Chunks of 16 samples give the numbers of one rollout over the whole trajectory,
    including the state changes of the 540 deg turn and the loss of validity at a jump."""
    toml = _robot_file(tmp_path)
    yaw = np.concatenate([np.arange(0.0, 541.0, 3.0), [700.0, 705.0]])  # jump 160 deg at 181
    ang = np.stack([yaw, np.zeros_like(yaw), np.zeros_like(yaw)], -1)
    csv = _euler_file(tmp_path, ang)
    argv = ["rollout", str(toml), str(csv), "--no-plots", "--substeps", str(substeps)]
    assert main([*argv, "--chunk-size", "16"]) == 0
    cols = _read_csv(capsys.readouterr().out)
    robot = wj.paper_robot()
    R = wj.euler_zyx_deg(ang)
    _, out = wj.rollout(robot, R, wj.initial_state(robot, R[0], [-1, 0, 1, 0]), substeps=substeps)
    lam = np.stack([cols[f"lam_{i + 1}"] for i in range(4)], -1)
    assert len(np.unique(lam[:, 1])) > 1  # cable 2 changes state along the turn
    for i in range(4):
        c = i + 1
        np.testing.assert_array_equal(cols[f"lam_{c}"], out.lam[:, i])
        np.testing.assert_array_equal(cols[f"n_{c}"], out.n[:, i])
        np.testing.assert_array_equal(cols[f"valid_{c}"], out.valid[:, i])
        np.testing.assert_allclose(cols[f"length_{c}"], out.length[:, i], rtol=1e-12)
    assert np.asarray(out.valid)[150].all()
    if substeps == 1:  # 160 deg in one step: cables 1 and 3 lose their history there
        assert not np.asarray(out.valid)[-1].all()


def test_rollout_quaternion_trajectory_with_time(capsys, tmp_path):
    toml = _robot_file(tmp_path)
    th = np.deg2rad(np.arange(0.0, 181.0, 1.0))
    axis = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    lines = ["Time,QX,QY,QZ,QW"]
    for k, t in enumerate(th):
        q = 3.0 * np.array([np.cos(t / 2), *(np.sin(t / 2) * axis)])
        lines.append(f"{0.01 * k!r},{q[1]:.17g},{q[2]:.17g},{q[3]:.17g},{q[0]:.17g}")
    csv = tmp_path / "q.csv"
    csv.write_text("\n".join(lines) + "\n")
    assert main(["rollout", str(toml), str(csv), "--no-plots", "--chunk-size", "16"]) == 0
    cap = capsys.readouterr()
    assert "first line read as a header: time, qx, qy, qz, qw" in cap.err
    cols = _read_csv(cap.out)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(th)[:, None, None] * K + (1 - np.cos(th))[:, None, None] * (K @ K)
    robot = wj.paper_robot()
    _, out = wj.rollout(robot, R, wj.initial_state(robot, R[0], [-1, 0, 1, 0]))
    np.testing.assert_allclose(cols["time"], 0.01 * np.arange(len(th)), rtol=1e-15)
    np.testing.assert_allclose(cols["qw"], 3 * np.cos(th / 2), rtol=1e-15)
    for i in range(4):
        np.testing.assert_allclose(cols[f"length_{i + 1}"], out.length[:, i], rtol=1e-10)
        np.testing.assert_array_equal(cols[f"lam_{i + 1}"], out.lam[:, i])


def test_progress_bar_only_on_a_terminal(capsys, tmp_path, monkeypatch):
    toml = _robot_file(tmp_path)
    csv = _euler_file(tmp_path, [(float(k), 0.0, 0.0) for k in range(40)])
    argv = ["rollout", str(toml), str(csv), "--no-plots", "--chunk-size", "16"]
    assert main(argv) == 0
    assert "sample/s" not in capsys.readouterr().err  # captured stderr: not a terminal

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    for quiet, shown in ((False, True), (True, False)):
        term = Terminal()
        monkeypatch.setattr(sys, "stderr", term)
        assert main(argv + (["--quiet"] if quiet else [])) == 0
        monkeypatch.undo()
        text = term.getvalue()
        assert ("40/40" in text) == shown, text
        assert ("read as a header" in text) == (not quiet)


def test_vectorised_csv_and_json_writers_match_the_standard_library():
    """format_csv_rows / write_json_columns against csv.writer and json.dumps on lists."""
    import csv as csvmod

    from wrapjax._src.io.report import format_csv_rows, write_json_columns

    rng = np.random.default_rng(3)
    T = 500
    cols = [
        np.arange(T),
        rng.normal(size=T) * 10.0 ** rng.integers(-20, 20, size=T),
        rng.integers(-1, 2, size=T).astype(np.int32),
        rng.integers(0, 10**9, size=T),
        rng.random(T) < 0.5,
        rng.normal(size=T).astype(np.float32),
    ]
    buf = io.StringIO()
    w = csvmod.writer(buf, lineterminator="\n")
    for t in range(T):
        w.writerow([repr(float(c[t])) if c.dtype.kind == "f" else int(c[t]) for c in cols])
    assert format_csv_rows(cols) == buf.getvalue()
    doc = {"sample": cols[0], "cables": [{"cable": 1, "x": cols[1], "ok": cols[4]}], "u": "cm"}
    ref = {
        "sample": cols[0].tolist(),
        "cables": [{"cable": 1, "x": cols[1].tolist(), "ok": cols[4].tolist()}],
        "u": "cm",
    }
    out = io.StringIO()
    write_json_columns(out, doc)
    assert out.getvalue() == json.dumps(ref)
    with pytest.raises(ValueError):
        write_json_columns(io.StringIO(), {"x": np.array([np.nan])})
