"""Notebooks are code: each runs headless, top to bottom, with small parameters injected after its
`parameters` cell (the papermill convention), and must finish without an error."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"

SMALL_PARAMETERS = {
    "impedance_tuning.ipynb": {"stiffnesses": [600.0], "damping_ratios": [1.0], "duration": 0.6},
    "trajectory_limits.ipynb": {"num_goals": 5},
}


def execute(path: Path, parameters: dict) -> nbformat.NotebookNode:
    notebook = nbformat.read(path, as_version=4)
    index = next(i for i, c in enumerate(notebook.cells) if "parameters" in c.metadata.get("tags", []))
    injected = "\n".join(f"{name} = {value!r}" for name, value in parameters.items())
    notebook.cells.insert(index + 1, nbformat.v4.new_code_cell("# Injected by the tests\n" + injected))
    # The kernel draws with matplotlib's inline backend, so plots come back as image/png outputs.
    client = NotebookClient(
        notebook, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()
    return notebook


def outputs_text(notebook: nbformat.NotebookNode) -> str:
    return "\n".join(
        output.get("text", "")
        for cell in notebook.cells
        if cell.cell_type == "code"
        for output in cell.outputs
    )


def test_notebooks_are_committed_without_outputs():
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        notebook = nbformat.read(path, as_version=4)
        assert all(not c.get("outputs") for c in notebook.cells if c.cell_type == "code"), path.name
        assert path.name in SMALL_PARAMETERS, f"{path.name} has no small parameters in the tests"


@pytest.mark.parametrize("name", sorted(SMALL_PARAMETERS))
def test_notebook_runs_headless(name):
    notebook = execute(NOTEBOOKS / name, SMALL_PARAMETERS[name])
    text = outputs_text(notebook)
    if name == "impedance_tuning.ipynb":
        assert "overshoot" in text and "largest excursion" in text
    else:
        assert "rejected:" in text and "closest to a planning limit" in text
    images = [
        o
        for c in notebook.cells
        if c.cell_type == "code"
        for o in c.outputs
        if "image/png" in o.get("data", {})
    ]
    assert images, "the notebook drew no plot"
