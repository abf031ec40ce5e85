"""Notebooks are code: each runs headless, top to bottom, with small parameters injected after its
`parameters` cell (the papermill convention), and must finish without an error; a cell appended by
the test reports the notebook's results as JSON, which the test checks."""

import json
from pathlib import Path
from typing import Any

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"

SMALL_PARAMETERS = {
    "impedance_tuning.ipynb": {"stiffnesses": [600.0], "damping_ratios": [1.0], "duration": 0.6},
    "trajectory_limits.ipynb": {"num_goals": 5},
}
# What each notebook computed, as a JSON-serialisable expression over its variables.
REPORTS = {
    "impedance_tuning.ipynb": (
        "{'rows': rows, 'excursion_mm': (1000 * excursion).tolist(), 'tau_max': panda.TAU_MAX.tolist()}"
    ),
    "trajectory_limits.ipynb": (
        "{'ratios': [w.ratio for w in worst], 'violated': [w.violated for w in worst], "
        "'durations': durations, 'last_goal_error': float(np.abs("
        "trajectories[-1].sample_many(np.array([trajectories[-1].duration]))[0][-1] - q_goal).max())}"
    ),
}


def execute(path: Path, parameters: dict, report: str) -> tuple[nbformat.NotebookNode, Any]:
    """Run the notebook with `parameters`; returns it and the value of `report` in its kernel."""
    notebook = nbformat.read(path, as_version=4)
    index = next(i for i, c in enumerate(notebook.cells) if "parameters" in c.metadata.get("tags", []))
    injected = "\n".join(f"{name} = {value!r}" for name, value in parameters.items())
    notebook.cells.insert(index + 1, nbformat.v4.new_code_cell("# Injected by the tests\n" + injected))
    notebook.cells.append(nbformat.v4.new_code_cell(f"import json\nprint(json.dumps({report}))"))
    # The kernel draws with matplotlib's inline backend, so plots come back as image/png outputs.
    client = NotebookClient(
        notebook, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()
    return notebook, json.loads(notebook.cells[-1].outputs[0]["text"])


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
    notebook, results = execute(NOTEBOOKS / name, SMALL_PARAMETERS[name], REPORTS[name])
    text = outputs_text(notebook)
    if name == "impedance_tuning.ipynb":
        assert "overshoot" in text and "largest excursion" in text
        [(stiffness, zeta, overshoot, _, tau)] = results["rows"]  # one response per (K, zeta)
        assert (stiffness, zeta) == (600.0, 1.0)
        assert overshoot <= 0.05  # critically damped (measured: 0)
        assert 0 < tau <= max(results["tau_max"])
        excursion = results["excursion_mm"]
        assert max(excursion) > 5.0 and excursion[-1] < 0.25 * max(excursion)  # kicked, then brought back
    else:
        assert "rejected:" in text and "closest to a planning limit" in text
        assert len(results["ratios"]) == 5 and not any(results["violated"])
        assert 0.9 < max(results["ratios"]) <= 1 + 1e-9  # time-optimal: each motion reaches a limit
        assert min(results["durations"]) > 0 and results["last_goal_error"] < 1e-6
    images = [
        o
        for c in notebook.cells
        if c.cell_type == "code"
        for o in c.outputs
        if "image/png" in o.get("data", {})
    ]
    assert images, "the notebook drew no plot"
