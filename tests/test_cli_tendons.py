"""`wrapjax tendons`: lengths and moment arms of MJCF models along joint sweeps (issue 9, item 6).

References are independent of the CLI: `wrapjax.tendon_rollout` called here, MuJoCo's C
`mj_tendon` at every sample (its memoryless path), and the memoryless-vs-carried comparison
recomputed here from the rollout's states and from the lengths.
"""

import csv
import io
import json
import os

import jax
import jax.numpy as jnp
import matplotlib
import mujoco
import numpy as np
import pytest

import wrapjax as wj
from wrapjax.cli import main

matplotlib.use("Agg")

# A cable from a fixed site round a fixed post (a cylinder about z, no sidesite) to a site on
# an arm turning about the post's axis. Sweeping the arm from -2.5 to 0.8 rad the cable first
# runs straight, then touches the post and wraps (side +1); past 0 rad the shorter way round is
# the other side, so MuJoCo's memoryless path flips to -1 (and later runs straight) while the
# carried path stays on +1, wrapping further.
FLIP_XML = """
<mujoco model="flip">
  <compiler angle="radian"/>
  <worldbody>
    <geom name="post" type="cylinder" size="0.05 0.2"/>
    <site name="s0" pos="-0.3 0 0"/>
    <body name="arm">
      <joint name="hinge" type="hinge" axis="0 0 1" range="-2.5 0.8"/>
      <site name="s1" pos="0.3 0 0.02"/>
      <geom type="sphere" size="0.01" pos="0.3 0 0"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="cable"><site site="s0"/><geom geom="post"/><site site="s1"/></spatial>
  </tendon>
</mujoco>
"""
N_FLIP = 66  # no sample at 0 rad, where both sides are equally long
MYO_ELBOW = os.path.join(
    os.path.dirname(__import__("myo_sim").__file__),
    "models",
    "legacy",
    "elbow",
    "myoelbow_2dof6muscles.xml",
)
N_MYO = 41


@pytest.fixture(scope="module")
def flip_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("flip") / "flip.xml"
    p.write_text(FLIP_XML)
    return p


def run_cli(capsys, argv):
    code = main(["tendons", *argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def mujoco_lengths(m: mujoco.MjModel, Q: np.ndarray) -> np.ndarray:
    """MuJoCo's ten_length (T, ntendon) at each qpos (its memoryless path)."""
    d = mujoco.MjData(m)
    L = np.zeros((len(Q), m.ntendon))
    for k, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        L[k] = d.ten_length
    return L


def sweep_Q(m: mujoco.MjModel, j: int, n: int) -> np.ndarray:
    """(n, nq) qpos sweeping joint j over its range, the others at qpos0 (written here)."""
    Q = np.tile(m.qpos0, (n, 1))
    Q[:, m.jnt_qposadr[j]] = np.linspace(*m.jnt_range[j], n)
    return Q


@jax.jit
def _api_reference(model, Q):
    _, out = wj.tendon_rollout(model, Q, wj.tendon_state(model, Q[0]))
    return out, jax.vmap(lambda q: wj.tendon_state(model, q))(Q)


def api_reference(model, Q):
    """tendon_rollout from the memoryless state at Q[0], and the memoryless state at each q
    (jitted: one compilation per model and trajectory length)."""
    out, mem = _api_reference(model, jnp.asarray(Q))
    return jax.tree_util.tree_map(np.asarray, out), jax.tree_util.tree_map(np.asarray, mem)


def changes_of(side, turns):
    """[(sample, wrap index)] where the carried state changes, written here from the arrays."""
    out = []
    for t in range(1, len(side)):
        for k in range(side.shape[1]):
            if side[t, k] != side[t - 1, k] or turns[t, k] != turns[t - 1, k]:
                out.append((t, k))
    return out


@pytest.mark.slow
def test_flip_model_json_matches_api_mujoco_and_counts(capsys, flip_file, tmp_path):
    code, out, err = run_cli(
        capsys, [str(flip_file), "--json", "--samples", str(N_FLIP), "--out-dir", str(tmp_path)]
    )
    assert code == 0, err
    doc = json.loads(out)
    m = mujoco.MjModel.from_xml_path(str(flip_file))
    Q = sweep_Q(m, 0, N_FLIP)
    np.testing.assert_allclose(np.asarray(doc["qpos"]), Q, rtol=0, atol=1e-15)
    assert doc["sweep_joint"] == ["hinge"] and doc["dof_names"] == ["hinge"]
    assert "-ten_J" in doc["moment_arm_convention"]
    (ten,) = doc["tendons"]
    assert (ten["tendon"], ten["name"]) == (1, "cable")
    ref, mem = api_reference(wj.load_mjcf(str(flip_file)), Q)
    np.testing.assert_allclose(ten["length"], ref.length[:, 0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(ten["moment_arm"], -ref.jacobian[:, 0], rtol=0, atol=1e-12)
    assert ten["valid"] == ref.valid[:, 0].astype(int).tolist()
    (w,) = ten["wraps"]
    assert w["side"] == ref.side[:, 0].tolist() and w["mujoco_side"] == mem.side[:, 0].tolist()
    # MuJoCo: the CLI's memoryless length is MuJoCo's everywhere; the carried one where the
    # states agree, and the carried path is longer (wrapped further) where they differ.
    L_mj = mujoco_lengths(m, Q)[:, 0]
    np.testing.assert_allclose(ten["mujoco_length"], L_mj, rtol=1e-12, atol=0)
    differs = np.asarray(ten["mujoco_differs"], bool)
    L = np.asarray(ten["length"])
    np.testing.assert_allclose(L[~differs], L_mj[~differs], rtol=1e-12, atol=0)
    assert np.all(L[differs] > L_mj[differs] + 1e-4)
    # The count, independently: states compared here, and lengths against MuJoCo's.
    count = int(np.sum((ref.side[:, 0] != mem.side[:, 0]) | (ref.turns[:, 0] != mem.turns[:, 0])))
    count_by_length = int(np.sum(np.abs(L - L_mj) > 1e-9))
    assert ten["mujoco_differs"].count(1) == count == count_by_length
    assert 5 < count < N_FLIP - 5  # the flip really happens inside the sweep
    summ = doc["summary"]["tendons"][0]
    assert summ["mujoco_differs_samples"] == count
    # The state changes: the carried straight -> +1 entry, and nothing else.
    got = [
        (c["sample"], c["wrap"], c["from"]["side"], c["to"]["side"]) for c in summ["state_changes"]
    ]
    want = [(t, k + 1, int(ref.side[t - 1, k]), int(ref.side[t, k]))
            for t, k in changes_of(ref.side, ref.turns)]  # fmt: skip
    assert got == want and [(g[2], g[3]) for g in got] == [(0, 1)]
    assert set(np.unique(mem.side[:, 0])) == {-1, 0, 1}  # MuJoCo's own choice flips sides
    # Moment arm against the length's own derivative along the sweep (central differences).
    x = Q[:, 0]
    fd = -(L[2:] - L[:-2]) / (x[2:] - x[:-2])
    ma = np.asarray(ten["moment_arm"])[1:-1, 0]
    smooth = np.array(
        [
            not any(abs(t - c) <= 1 for c, _ in changes_of(ref.side, ref.turns))
            for t in range(1, N_FLIP - 1)
        ]
    )
    np.testing.assert_allclose(fd[smooth], ma[smooth], rtol=0, atol=2e-3)
    assert (tmp_path / "flip_sweep_hinge.png").stat().st_size > 0


@pytest.mark.slow
def test_flip_model_csv_equals_json_and_summary_on_stderr(capsys, flip_file, tmp_path):
    code, out, err = run_cli(capsys, [str(flip_file), "--samples", str(N_FLIP), "--no-plots"])
    assert code == 0, err
    rows = list(csv.DictReader(io.StringIO(out)))
    assert len(rows) == N_FLIP
    head = list(rows[0])
    assert head[:3] == ["sample", "sweep_joint", "hinge"]
    cols = {"length_cable", "moment_arm_cable_hinge", "valid_cable", "mujoco_differs_cable"}
    cols |= {f"{c}_cable_w1" for c in ("side", "turns", "angle_rad", "mujoco_side")}
    assert set(cols) <= set(head), set(cols) - set(head)
    code, out_j, _ = run_cli(
        capsys, [str(flip_file), "--json", "--samples", str(N_FLIP), "--no-plots"]
    )
    ten = json.loads(out_j)["tendons"][0]
    assert [float(r["length_cable"]) for r in rows] == ten["length"]  # exact text round trip
    assert [int(r["side_cable_w1"]) for r in rows] == ten["wraps"][0]["side"]
    assert {r["sweep_joint"] for r in rows} == {"hinge"}
    n = ten["mujoco_differs"].count(1)
    assert f"tendon 1 (cable): mujoco differs on {n} of {N_FLIP} samples" in err
    assert "-ten_J" in err and "0 -> +1" in err


def test_trajectory_file_named_degrees_qpos_and_headerless_agree(capsys, flip_file, tmp_path):
    m = mujoco.MjModel.from_xml_path(str(flip_file))
    x = np.linspace(-2.0, 0.7, N_FLIP)  # N_FLIP samples: the compilations are reused
    (tmp_path / "a.csv").write_text(
        "hinge_deg\n" + "\n".join(repr(float(v)) for v in np.rad2deg(x))
    )
    (tmp_path / "b.csv").write_text(
        "# qpos\nqpos0\n" + "\n".join(repr(float(v)) for v in x) + "\n\n"
    )
    (tmp_path / "c.csv").write_text("\ufeff" + "\n".join(repr(float(v)) for v in x))
    docs = []
    for name in "abc":
        code, out, err = run_cli(
            capsys,
            [
                str(flip_file),
                "--trajectory",
                str(tmp_path / f"{name}.csv"),
                "--json",
                "--out-dir",
                str(tmp_path / name),
            ],  # fmt: skip
        )
        assert code == 0, err
        docs.append(json.loads(out))
        assert (tmp_path / name / "flip_trajectory.png").is_file()
    ref, _ = api_reference(wj.load_mjcf(str(flip_file)), x[:, None])
    for d in docs:
        np.testing.assert_allclose(d["tendons"][0]["length"], ref.length[:, 0], rtol=1e-12)
    np.testing.assert_allclose(docs[0]["qpos"], docs[1]["qpos"], rtol=1e-15)
    assert docs[1]["tendons"] == docs[2]["tendons"]
    L_mj = mujoco_lengths(m, x[:, None])[:, 0]
    np.testing.assert_allclose(docs[1]["tendons"][0]["mujoco_length"], L_mj, rtol=1e-12)


@pytest.mark.slow
def test_myo_elbow_matches_api_and_mujoco(capsys, tmp_path):
    code, out, err = run_cli(
        capsys, ["--myo", "elbow", "--json", "--samples", str(N_MYO), "--out-dir", str(tmp_path)]
    )
    assert code == 0, err
    doc = json.loads(out)
    m = mujoco.MjModel.from_xml_path(MYO_ELBOW)
    model = wj.load_mjcf(MYO_ELBOW)
    assert doc["sweep_joint"] == list(model.jnt_names)
    L_cli = np.array([t["length"] for t in doc["tendons"]]).T  # (2 N, ntendon)
    M_cli = np.array([t["moment_arm"] for t in doc["tendons"]]).transpose(1, 0, 2)
    diff_cli = np.array([t["mujoco_differs"] for t in doc["tendons"]]).T.astype(bool)
    for j in range(m.njnt):
        Q = sweep_Q(m, j, N_MYO)
        sl = slice(j * N_MYO, (j + 1) * N_MYO)
        np.testing.assert_allclose(np.asarray(doc["qpos"])[sl], Q, rtol=0, atol=1e-15)
        ref, mem = api_reference(model, Q)
        np.testing.assert_allclose(L_cli[sl], ref.length, rtol=1e-12, atol=0)
        np.testing.assert_allclose(M_cli[sl], -ref.jacobian, rtol=0, atol=1e-12)
        L_mj = mujoco_lengths(m, Q)
        wd = (ref.side != mem.side) | (ref.turns != mem.turns)
        dt = np.zeros_like(diff_cli[sl])
        for k, w in enumerate(model.wrap_segments):
            dt[:, w.tendon] |= wd[:, k]
        assert np.array_equal(diff_cli[sl], dt)
        agree = ~dt
        np.testing.assert_allclose(L_cli[sl][agree], L_mj[agree], rtol=1e-9, atol=0)
        mj_cli = np.array([t["mujoco_length"] for t in doc["tendons"]]).T[sl]
        np.testing.assert_allclose(mj_cli, L_mj, rtol=1e-9, atol=0)
        assert (tmp_path / f"myoelbow_2dof6muscles_sweep_{model.jnt_names[j]}.png").is_file()
    counts = [t["mujoco_differs_samples"] for t in doc["summary"]["tendons"]]
    assert counts == diff_cli.sum(axis=0).tolist()
    assert [t["name"] for t in doc["tendons"]] == list(model.tendon_names)


@pytest.mark.parametrize(
    "content, message",
    [
        ("elbow\n1.0\n", r"bad\.csv: line 1, column 1 \('elbow'\): not a joint of the model"),
        ("hinge,hinge_deg\n1,2\n", r"bad\.csv: line 1, column 2 \('hinge_deg'\): qpos 0 already"),
        ("hinge\n0.1\n0.2,0.3\n", r"bad\.csv: line 3: 2 columns, expected 1"),
        ("0.1\n0.2,0.3\n", r"bad\.csv: line 2: 2 columns, expected 1 \(nq = 1"),
        ("hinge\n0.1\nabc\n", r"bad\.csv: line 3, column 1 \('hinge'\): 'abc' is not a number"),
        ("# nothing\n\n", r"bad\.csv: no samples"),
        ("hinge\n", r"bad\.csv: no samples after the header"),
        ("time,hinge\n0,0.1\n0,0.2\n", r"bad\.csv: line 3: time is not strictly increasing"),
        ("hinge\nnan\n", r"bad\.csv: line 2, column 1: non-finite"),
    ],
)
def test_bad_trajectory_files_are_one_line_errors(capsys, flip_file, tmp_path, content, message):
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    code, out, err = run_cli(capsys, [str(flip_file), "--trajectory", str(bad), "--no-plots"])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("wrapjax tendons: error: "), err
    import re

    assert re.search(message, err), err


def test_bad_models_and_options_are_one_line_errors(capsys, flip_file, tmp_path):
    (tmp_path / "broken.xml").write_text("<mujoco><worldbody><body><joint type='nope'/>")
    (tmp_path / "none.xml").write_text(
        "<mujoco><worldbody><body><joint name='j'/><geom size='.1'/></body></worldbody></mujoco>"
    )
    cases = [
        ([str(tmp_path / "missing.xml")], "missing.xml: no such MJCF file"),
        ([str(tmp_path)], "not a file"),
        ([str(tmp_path / "broken.xml")], "broken.xml: MuJoCo could not compile it"),
        ([str(tmp_path / "none.xml")], "none.xml: the model has no tendon"),
        ([], "give either MODEL.xml or --myo"),
        ([str(flip_file), "--myo", "elbow"], "give either MODEL.xml or --myo"),
        ([str(flip_file), "--samples", "1"], "--samples: expected an integer >= 2, got 1"),
        ([str(flip_file), "--joints", "knee"], "--joints: 'knee' is not a hinge or slide joint"),
        ([str(flip_file), "--max-step-rad", "-1"], "--max-step-rad: expected > 0, got -1"),
        ([str(flip_file), "--trajectory", str(tmp_path / "no.csv")], "no.csv: No such file"),
    ]
    for argv, msg in cases:
        code, out, err = run_cli(capsys, [*argv, "--no-plots"])
        assert code == 2 and out == "", argv
        assert err.count("\n") == 1 and err.startswith("wrapjax tendons: error: "), (argv, err)
        assert msg in err, (argv, err)


def test_trajectory_outside_the_joint_range_is_a_warning_line(capsys, flip_file, tmp_path):
    p = tmp_path / "wide.csv"
    x = np.r_[-2.6, np.linspace(-2.0, 0.7, N_FLIP - 2), 0.9]  # range -2.5 .. 0.8
    p.write_text("hinge\n" + "\n".join(repr(float(v)) for v in x))  # N_FLIP: no recompile
    code, out, err = run_cli(capsys, [str(flip_file), "--trajectory", str(p), "--no-plots"])
    assert code == 0 and len(out.splitlines()) == N_FLIP + 1
    warn = [ln for ln in err.splitlines() if ln.startswith("wrapjax tendons: warning: ")]
    assert warn == [
        f"wrapjax tendons: warning: {p}: joint 'hinge' outside its range [-2.5, 0.8] on 2 rows "
        "(first: line 2, -2.6)"
    ]
    code, out, err = run_cli(
        capsys, [str(flip_file), "--trajectory", str(p), "--no-plots", "--quiet"]
    )
    assert code == 0 and err == ""


@pytest.mark.slow
def test_float32(capsys, flip_file):
    try:
        code, out, err = run_cli(
            capsys, ["--float32", str(flip_file), "--json", "--samples", str(N_FLIP), "--no-plots"]
        )
    finally:
        jax.config.update("jax_enable_x64", True)
    assert code == 0, err
    got = np.asarray(json.loads(out)["tendons"][0]["length"])
    m = mujoco.MjModel.from_xml_path(str(flip_file))
    ref, _ = api_reference(wj.load_mjcf(str(flip_file)), sweep_Q(m, 0, N_FLIP))
    np.testing.assert_allclose(got, ref.length[:, 0], rtol=2e-6)
    assert np.abs(got - ref.length[:, 0]).max() > 1e-10  # float32 really was used
    assert np.all(got == got.astype(np.float32))
