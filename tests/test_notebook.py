"""examples/quickstart.ipynb runs from top to bottom (a short run) and shows its output."""

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
pytest.importorskip("matplotlib")

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "quickstart.ipynb"


def test_quickstart_notebook_runs_and_shows_figures_and_meshcat(tmp_path):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    first = nb.cells[1]
    assert first.source.startswith("DURATION = ")
    first.source = first.source.replace("DURATION = 4.0", "DURATION = 0.2", 1)
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    kinds = [set(o.get("data", {})) for o in outputs]
    assert sum("image/png" in k for k in kinds) >= 2  # Fig. 5.7 and the notebook's own
    assert any("image/svg+xml" in k for k in kinds)  # the block diagram
    html = [o["data"]["text/html"] for o in outputs if "text/html" in o.get("data", {})]
    assert any("<iframe srcdoc=" in h and "meshcat" in h.lower() for h in html)
    assert (tmp_path / "out" / "quickstart" / "meshcat.html").stat().st_size > 10_000
