"""The notebooks in docs/notebooks run top to bottom (so they cannot rot)."""
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NB = Path(__file__).resolve().parent.parent / "docs" / "notebooks"


@pytest.mark.parametrize("name", ["quickstart", pytest.param("ensemble", marks=pytest.mark.slow),
                                  pytest.param("sensitivity", marks=pytest.mark.slow)])
def test_notebook_executes(name, tmp_path):
    nb = nbformat.read(NB / f"{name}.ipynb", as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors
