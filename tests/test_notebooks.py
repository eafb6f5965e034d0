"""Executes every notebook in notebooks/ top to bottom with nbclient (kernel python3)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb"))


def test_notebooks_are_generated():
    """The committed notebooks are exactly what notebooks/_make_notebooks.py writes."""
    sys.path.insert(0, str(NOTEBOOK_DIR))
    try:
        import _make_notebooks as gen
    finally:
        sys.path.pop(0)
    assert {p.name for p in NOTEBOOKS} >= set(gen.NOTEBOOKS)
    for name, make in gen.NOTEBOOKS.items():
        nb = make()
        for k, cell in enumerate(nb.cells):
            cell["id"] = f"{name[:2]}-{k:02d}"
        on_disk = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
        assert [c.source for c in on_disk.cells] == [c.source for c in nb.cells], (
            f"{name} is out of date: run python notebooks/_make_notebooks.py"
        )


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path):
    """Every cell runs without error, shows each figure once, writes nothing to stderr and
    leaves no files in its working folder (a temporary one here)."""
    if path.name == "05_tendons.ipynb":  # myo-sim's elbow model (the test extra has it)
        pytest.importorskip("myo_sim")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()  # raises CellExecutionError on the first failing cell
    errors = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]
    assert not errors
    for k, c in enumerate(nb.cells):
        if c.cell_type != "code":
            continue
        outs = c.get("outputs", [])
        # Each figure is shown once (no display_data and execute_result of the same figure).
        images = [o for o in outs if "image/png" in o.get("data", {})]
        assert len(images) <= 1, f"{path.name} cell {k} shows {len(images)} images"
        # Nothing on stderr: no warnings (e.g. tqdm's "IProgress not found"), no stray bars.
        stderr = [o.get("text", "") for o in outs if o.get("name") == "stderr"]
        assert not stderr, f"{path.name} cell {k} wrote to stderr: {stderr[0][:200]}"
    # Running a notebook leaves no files in its working folder.
    assert not any(tmp_path.iterdir()), sorted(p.name for p in tmp_path.iterdir())
