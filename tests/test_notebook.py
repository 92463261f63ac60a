"""docs/notebooks/stress-and-flow.ipynb runs from start to end on a real tiny run with contacts."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "docs" / "notebooks" / "stress-and-flow.ipynb"


@pytest.mark.liggghts
def test_stress_and_flow_notebook_runs_and_draws_its_figures(contact_run, monkeypatch, tmp_path):
    nbformat = pytest.importorskip("nbformat")
    from nbclient import NotebookClient

    from liggghts_driver.runfolder import hdf5_path

    monkeypatch.setenv("EMBANKMENT_RUN", str(hdf5_path(contact_run)))
    # the kernel imports this tree's packages, not an installed copy
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel draws inline
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.get("data", {})]
    assert len(images) >= 3  # flow, stress maps, force chains
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "phi_mob on Coulomb's plane" in text
