"""Every notebook executes under papermill in smoke mode and leaves no outputs committed."""

import json
from pathlib import Path

import pytest

from engage.report.index import build_index
from engage.report.runner import execute_notebook

NOTEBOOKS = sorted((Path(__file__).resolve().parents[2] / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes_in_smoke_mode(notebook, reports_tmp):
    seconds = execute_notebook(notebook, smoke=True)
    assert seconds < 120
    assert (reports_tmp / "notebooks" / notebook.name).exists()
    assert (reports_tmp / "html" / f"{notebook.stem}.html").exists()
    figures = list((reports_tmp / "figures").glob("*.png"))
    assert figures, "every notebook saves at least one figure"
    index = build_index(smoke=True).read_text()
    assert "## Paper vs engage" in index and "## Deviations from the paper" in index


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_notebook_is_clean_and_parameterised(notebook):
    nb = json.loads(notebook.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert all(not c.get("outputs") and c.get("execution_count") is None for c in code)
    tagged = [c for c in code if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(tagged) == 1
    source = "".join(tagged[0]["source"])
    assert "smoke: bool = False" in source
    assert "def " not in "".join("".join(c["source"]) for c in code)  # notebooks define nothing
