"""`python benchmarks/run.py --smoke` runs end to end and writes the expected cases."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXPECTED = {
    "wrapjax_f32",
    "wrapjax_f64",
    "loss_f32",
    "grad_f32",
    "mujoco_c_1t",
    "mujoco_c_2t",
    "numpy_f64",
}


@pytest.mark.slow
def test_benchmark_smoke(tmp_path):
    pytest.importorskip("mujoco")
    pytest.importorskip("matplotlib")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "run.py"), "--smoke", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    doc = json.loads((tmp_path / "results.json").read_text())
    names = {r["name"] for r in doc["results"]}
    assert EXPECTED <= names, EXPECTED - names
    for key in ("machine", "ratios", "compile", "checks", "skipped", "total_s"):
        assert key in doc
    assert doc["machine"]["versions"]["jax"]
    for r in doc["results"]:
        assert r["wall_s"]["min"] <= r["wall_s"]["median"] <= r["wall_s"]["max"]
        assert r["cable_poses_per_s"] > 0
        assert r["peak_mem_mb"] is None or r["peak_mem_mb"] >= 0
    jax_rows = [r for r in doc["results"] if r["name"].startswith(("wrapjax", "grad", "loss"))]
    assert all(r["compile_s"] > 0 and r["peak_mem_mb"] > 0 for r in jax_rows)
    # The NumPy peer computes the same model: it agrees with wrapjax on the same poses.
    check = doc["checks"][0]
    assert check["numpy_vs_wrapjax_f64_max_abs_length"] < 1e-9
    assert {c["entry"] for c in doc["compile"]} >= {"step"}
    assert (tmp_path / "results.md").read_text().startswith("# wrapjax benchmarks")
    assert (tmp_path / "throughput.png").stat().st_size > 0


def test_smoke_default_output_is_not_the_committed_folder():
    """A smoke run without --out writes to a temporary folder, never benchmarks/results."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import run as bench_run
    finally:
        sys.path.pop(0)
    committed = (ROOT / "benchmarks" / "results").resolve()
    smoke_dir = bench_run.default_out_dir(smoke=True)
    assert smoke_dir.resolve() != committed
    assert committed not in smoke_dir.resolve().parents
    assert bench_run.default_out_dir(smoke=False).resolve() == committed


@pytest.mark.slow
def test_bench_corpus_smoke(tmp_path):
    """benchmarks/bench_corpus.py on one small model (a fresh process per model) writes its
    table: the model loads and agrees with MuJoCo, with the timings split."""
    pytest.importorskip("mujoco")
    if importlib.util.find_spec("myo_sim") is None:
        pytest.skip("needs myo-sim")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_corpus.py"), "--smoke", "--only",
         "legacy/finger/myofinger_v0.xml", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    (row,) = json.loads((tmp_path / "corpus.json").read_text())["models"]
    assert row["loads"] and row["err_length"] < 1e-9 and row["err_jacobian"] < 1e-9
    assert row["invalid_but_equal_frac"] == 0
    assert row["first_call"]["compile_s"] > 0 and row["stages"]["compile_s"] > 0
    assert (tmp_path / "corpus.md").read_text().startswith("# wrapjax on the MJCF corpus")
