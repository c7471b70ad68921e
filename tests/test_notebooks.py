"""Notebooks are committed cleared, and each one runs (shortened through its parameter cell)."""

import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
PARAMETER = re.compile(r"^DURATION = None\b", re.MULTILINE)
SCRIPTED = re.compile(r"^SCRIPTED = False\b", re.MULTILINE)  # interactive notebooks
SHORT_DURATION_S = 0.3


def test_the_paper_notebook_exists():
    assert NOTEBOOK_DIR / "paper_simulation.ipynb" in NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for k, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        assert cell.outputs == [], f"{path.name} cell {k} has outputs"
        assert cell.execution_count is None, f"{path.name} cell {k} has an execution count"


def shortened(path, duration_s):
    """The notebook with its ``parameters`` cell set to ``DURATION = duration_s`` (and
    ``SCRIPTED = True`` where the notebook has that switch: no person at the sliders)."""
    nb = nbformat.read(path, as_version=4)
    cells = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(cells) == 1, f"{path.name} needs exactly one cell tagged 'parameters'"
    source = cells[0].source
    assert PARAMETER.search(source), f"{path.name}'s parameter cell must set DURATION = None"
    source = SCRIPTED.sub("SCRIPTED = True", source)
    cells[0].source = PARAMETER.sub(f"DURATION = {duration_s!r}", source)
    return nb


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs_shortened(path, tmp_path):
    nb = shortened(path, SHORT_DURATION_S)
    NotebookClient(nb, timeout=900, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    errors = [o for o in outputs if o.output_type == "error"]
    assert not errors
    if path.name == "paper_simulation.ipynb":
        text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
        assert f"{SHORT_DURATION_S:.2f} s simulated" in text
        assert '"steady_task_error_rms_mm"' in text
        assert any("image/png" in o.get("data", {}) for o in outputs)
    if path.name == "hri.ipynb":  # the scripted person ran, and the metrics were printed
        text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
        assert f"{SHORT_DURATION_S:.2f} s simulated" in text
        assert '"nan_detected": false' in text
