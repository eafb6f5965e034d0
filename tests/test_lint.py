"""The code stays ruff-clean (ruff is part of the test extra)."""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff not installed")
def test_ruff_check():
    r = subprocess.run(
        ["ruff", "check", "wrapjax", "tests", "benchmarks", "notebooks/_make_notebooks.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff not installed")
def test_ruff_format():
    r = subprocess.run(
        [
            "ruff",
            "format",
            "--check",
            "wrapjax",
            "tests",
            "benchmarks",
            "notebooks/_make_notebooks.py",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
