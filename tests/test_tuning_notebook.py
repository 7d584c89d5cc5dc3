"""The tuning notebook runs end to end and shows the tuned controller's validation table
and its figure."""

import json
import os
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
ipykernel_spec = pytest.importorskip("ipykernel.kernelspec")

NOTEBOOK = Path(__file__).resolve().parent.parent / "notebooks" / "tuning.ipynb"


@pytest.fixture
def python3_kernel(tmp_path, monkeypatch):
    """A ``python3`` kernel spec that runs this interpreter on this checkout's jaxfc,
    inline PNG figures."""
    spec_dir = tmp_path / "kernels" / "python3"
    ipykernel_spec.write_kernel_spec(spec_dir)
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    paths = [str(NOTEBOOK.parent.parent), os.environ.get("PYTHONPATH", "")]
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in paths if p))
    assert json.loads((spec_dir / "kernel.json").read_text())["argv"][0] == sys.executable
    return "python3"


def test_tuning_notebook_is_committed_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    assert all(c.outputs == [] for c in nb.cells if c.cell_type == "code")


def test_tuning_notebook_runs(python3_kernel):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=300,
        kernel_name=python3_kernel,
        resources={"metadata": {"path": str(NOTEBOOK.parent)}},
    )
    client.execute()
    outputs = [o for c in nb.cells for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    (tuned,) = [c for c in nb.cells if "tuned" in c.metadata.get("tags", [])]
    table = "\n".join(o.data.get("text/markdown", "") for o in tuned.outputs if "data" in o)
    assert "| hand-picked |" in table and "| tuned |" in table
    assert any("image/png" in o.get("data", {}) for o in outputs)
    assert any("omega_rad_s" in o.get("text", "") for o in outputs)
