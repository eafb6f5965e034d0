"""JAX's persistent compilation cache, as `wrapjax --compile-cache DIR` / WRAPJAX_COMPILE_CACHE
and `wrapjax.enable_compile_cache` (issue 25). No timing asserts: the cache folder gets entries,
and a second process running the same job finds them all (it adds none) and prints the same."""

import os
import subprocess
import sys
from pathlib import Path

import jax
from jax.experimental.compilation_cache import compilation_cache as cc

import wrapjax as wj
from wrapjax.cli import parse_args

ROOT = Path(__file__).resolve().parent.parent
# A tiny job: the paper robot along trajectory 1 in 90 degree steps (7 samples), no plots.
JOB = ["paper", "--step-deg", "90", "--no-plots"]


def _run(args, env_extra, cwd):
    env = {k: v for k, v in os.environ.items() if k != "WRAPJAX_COMPILE_CACHE"}
    env.update(PYTHONPATH=str(ROOT), **env_extra)
    proc = subprocess.run(
        [sys.executable, "-m", "wrapjax", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
        env=env,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return proc.stdout


def _entries(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()} if folder.is_dir() else set()


def test_cli_compile_cache_fills_and_is_reused(tmp_path):
    cache = tmp_path / "cache"
    first = _run([*JOB, "--compile-cache", str(cache)], {}, tmp_path)  # after the sub-command
    made = _entries(cache)
    assert made, "the first run wrote no cache entries"
    # The second process: the same job, the folder from the environment variable.
    second = _run(JOB, {"WRAPJAX_COMPILE_CACHE": str(cache)}, tmp_path)
    assert second == first
    assert _entries(cache) == made, "the second run compiled programs the first had cached"


def test_compile_cache_option_parses_before_and_after_the_subcommand():
    assert parse_args(["--compile-cache", "d", *JOB]).compile_cache == "d"
    assert parse_args([*JOB, "--compile-cache", "d"]).compile_cache == "d"
    assert parse_args(JOB).compile_cache is None


def test_enable_compile_cache_sets_the_thresholds(tmp_path):
    keys = (
        "jax_compilation_cache_dir",
        "jax_persistent_cache_min_compile_time_secs",
        "jax_persistent_cache_min_entry_size_bytes",
    )
    before = {k: getattr(jax.config, k) for k in keys}
    try:
        path = wj.enable_compile_cache(tmp_path / "c")
        assert path.is_dir() and path == (tmp_path / "c").resolve()
        assert jax.config.jax_compilation_cache_dir == str(path)
        assert jax.config.jax_persistent_cache_min_compile_time_secs == 0
        assert jax.config.jax_persistent_cache_min_entry_size_bytes == -1
    finally:
        for k, v in before.items():
            jax.config.update(k, v)
        cc.reset_cache()
