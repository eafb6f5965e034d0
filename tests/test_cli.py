"""The command line: `wrapjax paper` and `wrapjax rollout`."""

import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

import wrapjax as wj
from wrapjax.cli import main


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
    assert "row 1: expected 3 angles" in capsys.readouterr().err


@pytest.mark.skipif(shutil.which("wrapjax") is None, reason="console script not installed")
def test_console_script_and_module_entry_points():
    for cmd in (["wrapjax"], [sys.executable, "-m", "wrapjax"]):
        r = subprocess.run([*cmd, "--help"], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and "paper" in r.stdout and "rollout" in r.stdout
