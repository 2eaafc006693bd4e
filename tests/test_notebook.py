"""The sweep notebook runs end to end in its small mode (LMNAV_NOTEBOOK_SMALL=1: 2 x 2 grids, 2 seeds,
epoch cap 12) with nbclient and the venv's python3 kernel, and shows its four heatmaps plus the four of
the committed larger sweeps (docs/results/sweep_exp1_*.json), whose reading is not empty."""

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
    # mean trials + converged fraction, for each of the two sweeps run here and the two committed ones
    assert len(images) == 8
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "SMALL mode" in text and "zeta x mu" in text and "P x R" in text
    figs = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert figs == sorted(f"heatmap_{v}_{t}{c}.png" for v in ("converged", "trials") for t in ("P_R", "zeta_mu")
                          for c in ("", "_committed"))
    # the committed results give a real reading at test size: some cell converged, with a best cell
    committed = text[text.index("committed zeta x mu"):]
    assert "no seed converged" not in committed and committed.count("best cell:") == 2
    frac = [float(ln.split("max ")[1].split(";")[0]) for ln in committed.splitlines() if "converged fraction:" in ln]
    assert len(frac) == 2 and min(frac) > 0
