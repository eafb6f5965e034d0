"""`wrapjax pose MODEL.xml LENGTHS.csv` / `--myo elbow`: joint coordinates of an MJCF model from
measured tendon lengths (issue 10 item 5).

The lengths are written here from `wrapjax.tendon_rollout` along a known trajectory (the
reference: the CLI must give back its joint angles, in degrees, and its wrap states).
"""

from __future__ import annotations

import csv
import io
import json
import os

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np
import pytest

import wrapjax as wj
from tests.mjcf_models import MYO
from wrapjax.cli import main

matplotlib.use("Agg")

ELBOW = os.path.join(MYO, "elbow", "myoelbow_2dof6muscles.xml")
T = 60


@pytest.fixture(scope="module")
def elbow_lengths(tmp_path_factory):
    model = wj.load_mjcf(ELBOW)
    rng = np.asarray(model.jnt_range)
    t = np.linspace(0.0, 1.0, T)
    Q = np.stack(
        [
            rng[0, 0] + (rng[0, 1] - rng[0, 0]) * (0.5 + 0.4 * np.sin(2 * np.pi * t)),
            rng[1, 0] + (rng[1, 1] - rng[1, 0]) * (0.5 - 0.4 * np.cos(2 * np.pi * t)),
        ],
        axis=1,
    )
    _, ro = jax.jit(wj.tendon_rollout)(model, jnp.asarray(Q), wj.tendon_state(model, Q[0]))
    ro = jax.tree_util.tree_map(np.asarray, ro)
    d = tmp_path_factory.mktemp("pose_mjcf")
    named = d / "elbow_named.csv"
    # Header by tendon names, in another order than the model's, plus an ignored column.
    order = [3, 0, 5, 1, 4, 2]
    head = ["time"] + [model.tendon_names[i] for i in order]
    rows = [",".join(head)]
    for k in range(T):
        rows.append(",".join([repr(0.01 * k)] + [repr(float(ro.length[k, i])) for i in order]))
    named.write_text("\n".join(rows) + "\n")
    numbered = d / "elbow_numbered.csv"
    rows = [",".join(str(i + 1) for i in range(6))]
    rows += [",".join(repr(float(v)) for v in ro.length[k]) for k in range(T)]
    numbered.write_text("\n".join(rows) + "\n")
    return model, Q, ro, named, numbered, d


@pytest.mark.slow
def test_cli_pose_myo_elbow_csv_gives_back_the_joint_angles(elbow_lengths, capsys):
    model, Q, ro, named, numbered, d = elbow_lengths
    rc = main(["pose", "--myo", "elbow", str(named), "--out-dir", str(d), "--quiet"])
    assert rc == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert len(rows) == T
    col = lambda name: np.array([float(r[name]) for r in rows])  # noqa: E731
    np.testing.assert_allclose(col("r_shoulder_elev_deg"), np.rad2deg(Q[:, 0]), atol=1e-7)
    np.testing.assert_allclose(col("r_elbow_flex_deg"), np.rad2deg(Q[:, 1]), atol=1e-7)
    assert np.all(col("converged") == 1) and np.all(col("residual") < 1e-10)
    # The wrap states, per tendon and wrap, as the rollout carried them.
    k = 0
    for t, key in enumerate(model.tendon_names):
        assert np.all(col(f"valid_{key}") == 1)
        j = 0
        for w in model.wrap_segments:
            if w.tendon != t:
                continue
            j += 1
            np.testing.assert_array_equal(col(f"side_{key}_w{j}"), ro.side[:, k])
            k += 1
    assert k == model.nwrap and np.count_nonzero(np.diff(ro.side, axis=0)) > 0
    assert (d / "elbow_named_pose.png").is_file()


@pytest.mark.slow
def test_cli_pose_mjcf_json_numbered_header(elbow_lengths, capsys):
    model, Q, ro, named, numbered, d = elbow_lengths
    rc = main(["pose", ELBOW, str(numbered), "--json", "--no-plots", "--quiet"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(doc["joints"]["r_elbow_flex_deg"], np.rad2deg(Q[:, 1]), atol=1e-7)
    np.testing.assert_allclose(np.asarray(doc["qpos"]), Q, atol=1e-9)
    assert all(doc["converged"]) and all(doc["observable"]["r_elbow_flex"])
    np.testing.assert_array_equal([w["side"] for w in doc["wraps"]], ro.side.T)


@pytest.mark.slow
def test_cli_pose_mjcf_bad_files_named(elbow_lengths, capsys, tmp_path):
    model, Q, ro, named, numbered, d = elbow_lengths
    missing = tmp_path / "missing.csv"
    missing.write_text("1,2,3,4,5\n0.2,0.2,0.2,0.2,0.2\n")
    assert main(["pose", "--myo", "elbow", str(missing), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "no column for tendon 6 ('BRA_tendon')" in err and "missing.csv: line 1" in err
    neg = tmp_path / "neg.csv"
    neg.write_text("1,2,3,4,5,6\n0.2,0.2,-0.2,0.2,0.2,0.2\n")
    assert main(["pose", "--myo", "elbow", str(neg), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "neg.csv: line 2, column 3 (tendon 3 ('TRImed_tendon'))" in err and "> 0" in err
    assert main(["pose", "--myo", "elbow", str(numbered), "--initial-qpos", "0.1"]) == 2
    assert "--initial-qpos: expected 2 comma-separated numbers" in capsys.readouterr().err
