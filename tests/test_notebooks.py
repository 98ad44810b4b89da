"""The notebooks run from top to bottom (in CI; 03, the longest, with `-m slow`), on this checkout's a3_jax."""

import os
import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = pathlib.Path(__file__).parent.parent
SLOW = {"03_horizon_over_time.ipynb"}  # seven A³ rollouts on five simulators: about 2 min on 2 cores
NOTEBOOKS = [p if p.name not in SLOW else pytest.param(p, marks=pytest.mark.slow)
             for p in sorted((ROOT / "notebooks").glob("*.ipynb"))]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes(path, monkeypatch):
    # The kernel is a new process: without this it imports whichever a3_jax is installed.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    notebook = nbformat.read(path, as_version=4)
    NotebookClient(notebook, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    errors = [o for cell in notebook.cells for o in cell.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
