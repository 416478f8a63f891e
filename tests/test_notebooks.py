"""The notebooks in ``notebooks/`` run top to bottom, and are stored without outputs.

Each notebook is executed in a fresh Jupyter kernel (``nbclient``) with the environment
variable ``EIC_DRAKE_NOTEBOOK_DURATION`` set, which every notebook reads into its
``DURATION`` constant, so the simulations are short, and an empty GP model cache
(``EIC_DRAKE_CACHE``), so a stale cached model cannot hide a training failure. A cell that raises (including the
notebooks' own ``assert`` checks of the results they show) fails the test.
"""

import json
import re
from pathlib import Path

import pytest

#: End-to-end runs: deselected by `pytest -m "not slow"`, run by CI.
pytestmark = pytest.mark.slow

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
#: Simulated seconds per run inside the notebooks under test.
TEST_DURATION = "6"
#: Seconds a single cell may take before the run counts as hung.
CELL_TIMEOUT = 300


def _ids(paths):
    return [p.stem for p in paths]


def test_the_notebooks_exist():
    names = {p.stem for p in NOTEBOOKS}
    assert {"01_furuta_eic", "02_uncontrolled_motion", "03_gp_learning", "04_ceic_triple_cart",
            "05_bounds"} <= names, names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_is_stored_without_outputs(path):
    nb = json.loads(path.read_text())
    dirty = [i for i, cell in enumerate(nb["cells"]) if cell["cell_type"] == "code"
             and (cell.get("outputs") or cell.get("execution_count") is not None)]
    assert not dirty, (f"{path.name}: code cells {dirty} have outputs or execution counts; clear them "
                       f"(jupyter nbconvert --clear-output --inplace {path.name})")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_opens_with_its_question_and_a_short_duration_knob(path):
    nb = json.loads(path.read_text())
    first = "".join(nb["cells"][0]["source"])
    assert nb["cells"][0]["cell_type"] == "markdown" and "**Question.**" in first, path.name
    code = "".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    assert re.search(r'^DURATION = float\(os\.environ\.get\("EIC_DRAKE_NOTEBOOK_DURATION"', code, re.M), \
        f"{path.name}: needs DURATION read from EIC_DRAKE_NOTEBOOK_DURATION (CI keeps it short)"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_executes(path, monkeypatch, tmp_path):
    import nbclient  # the test extra: pip install '.[test]' (nbclient, nbformat, ipykernel)
    import nbformat

    monkeypatch.setenv("EIC_DRAKE_NOTEBOOK_DURATION", TEST_DURATION)  # the kernel inherits it
    monkeypatch.setenv("EIC_DRAKE_CACHE", str(tmp_path / "cache"))  # GP models trained afresh
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOK_DIR)}})
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"{path.name}: a cell raised:\n{exc}", pytrace=False)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs), f"{path.name} drew no plot"
