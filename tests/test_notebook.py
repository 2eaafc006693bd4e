"""The sweep notebook runs end to end in its small mode (LMNAV_NOTEBOOK_SMALL=1: 2 x 2 grids, 2 seeds,
epoch cap 12) with nbclient and the venv's python3 kernel, and shows its four heatmaps."""

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK = ROOT / "notebooks" / "sweep_zeta_mu_ranges.ipynb"


def test_notebook_is_committed_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    for c in nb.cells:
        if c.cell_type == "code":
            assert c.outputs == [] and c.execution_count is None
    assert "LMNAV_NOTEBOOK_SMALL" in nb.cells[1].source  # parameters in the first code cell


def test_notebook_runs_small(tmp_path, monkeypatch):
    monkeypatch.setenv("LMNAV_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("LMNAV_NOTEBOOK_OUT", str(tmp_path / "figs"))
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(ROOT)}})
    client.execute()  # raises CellExecutionError if a cell fails
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.get("data", {})]
    assert len(images) == 4  # mean trials + converged fraction, for each of the two sweeps
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "SMALL mode" in text and "zeta x mu" in text and "P x R" in text
    figs = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert figs == ["heatmap_converged_P_R.png", "heatmap_converged_zeta_mu.png",
                    "heatmap_trials_P_R.png", "heatmap_trials_zeta_mu.png"]
