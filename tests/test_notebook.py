"""The chapter-2 comparison notebook runs end to end (on a short horizon) and tabulates
every autopilot of configs/controllers/chapter2.toml."""

import json
import sys
import tomllib
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
ipykernel_spec = pytest.importorskip("ipykernel.kernelspec")

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK = ROOT / "notebooks" / "chapter2_comparison.ipynb"
PARAMETER_LINE = "T_FINAL = 100.0  # s; the test suite runs this notebook on a short horizon"
SHORT_HORIZON = "T_FINAL = 12.0"
GENERIC = ROOT / "notebooks" / "generic_mrac.ipynb"
GENERIC_PARAMETER_LINE = "T_FINAL = 40.0  # s; the test suite runs this notebook on a short horizon"


@pytest.fixture
def python3_kernel(tmp_path, monkeypatch):
    """A ``python3`` kernel spec that runs this interpreter (the one with jaxfc installed).

    An installed ``python3`` spec may be missing, or may start whatever ``python`` is first
    on PATH; a spec written into a directory at the front of JUPYTER_PATH takes precedence
    over both.
    """
    from jupyter_client.kernelspec import KernelSpecManager

    spec_dir = tmp_path / "kernels" / "python3"
    ipykernel_spec.write_kernel_spec(spec_dir)
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path))
    # Figures as inline PNG outputs, whatever backend the calling environment selects.
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    specs = KernelSpecManager().find_kernel_specs()
    assert Path(specs["python3"]).resolve() == spec_dir.resolve()
    argv = json.loads((spec_dir / "kernel.json").read_text())["argv"]
    assert argv[0] == sys.executable
    return "python3"


def _short_notebook(path=NOTEBOOK, line=PARAMETER_LINE, short=SHORT_HORIZON):
    nb = nbformat.read(path, as_version=4)
    params = [c for c in nb.cells if c.cell_type == "code" and line in c.source]
    assert len(params) == 1, f"the parameter line {line!r} must appear in one code cell"
    params[0].source = params[0].source.replace(line, short)
    return nb


def _output_text(cell) -> str:
    parts = []
    for out in cell.get("outputs", []):
        if out.output_type == "stream":
            parts.append(out.text)
        elif out.output_type in ("display_data", "execute_result"):
            parts += [out.data.get("text/markdown", ""), out.data.get("text/plain", "")]
    return "\n".join(parts)


@pytest.mark.parametrize("path", [NOTEBOOK, GENERIC], ids=lambda p: p.name)
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None


def test_chapter2_notebook_runs(python3_kernel):
    nb = _short_notebook()
    client = nbclient.NotebookClient(
        nb,
        timeout=600,
        kernel_name=python3_kernel,
        resources={"metadata": {"path": str(NOTEBOOK.parent)}},
    )
    client.execute()  # raises CellExecutionError (with the traceback) if a cell fails

    for cell in nb.cells:
        for out in cell.get("outputs", []):
            assert out.output_type != "error", "".join(out.get("traceback", []))

    metrics = [c for c in nb.cells if "metrics" in c.metadata.get("tags", [])]
    assert len(metrics) == 1, "exactly one code cell must be tagged 'metrics'"
    table = _output_text(metrics[0])
    controllers = tomllib.loads((ROOT / "configs" / "controllers" / "chapter2.toml").read_text())
    labels = [section["label"] for section in controllers.values()]
    assert labels
    missing = [label for label in labels if f"| {label} |" not in table]
    assert not missing, f"metrics table lacks {missing}:\n{table}"
    assert "12 s of flight" in table

    figures = [
        out
        for cell in nb.cells
        for out in cell.get("outputs", [])
        if "image/png" in out.get("data", {})
    ]
    assert len(figures) >= 2, "expected the plant and the time-history figures inline"


def _execute(nb, kernel, path):
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name=kernel, resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            assert out.output_type != "error", "".join(out.get("traceback", []))


def test_generic_mrac_notebook_runs_and_its_lyapunov_checks_hold(python3_kernel):
    """A user-defined plant (4 states, 2 inputs, unknown Lambda, matched nonlinearity, bounded
    disturbance) under StateFeedbackMRAC: V is non-increasing without the disturbance
    (3.25-3.27), and projection keeps every gain column inside its bound (Lemma 3.2)."""
    nb = _short_notebook(GENERIC, GENERIC_PARAMETER_LINE, "T_FINAL = 8.0")
    _execute(nb, python3_kernel, GENERIC)
    checks = [c for c in nb.cells if "checks" in c.metadata.get("tags", [])]
    assert len(checks) == 1, "exactly one code cell must be tagged 'checks'"
    text = _output_text(checks[0])
    assert "V non-increasing = True" in text, text
    for law in ("projection (3.38)", "dead zone + projection (3.43)"):
        line = next(ln for ln in text.splitlines() if ln.startswith(law))
        assert "within theta_max = True" in line, line
    figures = [
        out
        for cell in nb.cells
        for out in cell.get("outputs", [])
        if "image/png" in out.get("data", {})
    ]
    assert len(figures) >= 2, "expected the time-history and the Lyapunov figures inline"
