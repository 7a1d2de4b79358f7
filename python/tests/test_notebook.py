"""python/notebooks/plan_a_ramp.ipynb runs top to bottom against the real
server with no cell failing."""

from __future__ import annotations

import json
import sys

import nbformat
from nbclient import NotebookClient
from support import REPO

NOTEBOOK = REPO / "python" / "notebooks" / "plan_a_ramp.ipynb"
KERNEL = "cairn-test"


def test_the_notebook_runs_without_a_failing_cell(server, tmp_path, monkeypatch) -> None:
    # A kernel spec of our own for this interpreter, so the notebook runs in
    # the environment the tests run in whatever kernels the machine has.
    spec_dir = tmp_path / "jupyter" / "kernels" / KERNEL
    spec_dir.mkdir(parents=True)
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "Cairn tests",
        "language": "python",
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path / "runtime"))
    monkeypatch.setenv("IPYTHONDIR", str(tmp_path / "ipython"))
    monkeypatch.setenv("MPLCONFIGDIR", str(tmp_path / "mpl"))
    monkeypatch.setenv("CAIRN_SERVER", server.address)

    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit the notebook without outputs"
    runner = NotebookClient(
        nb,
        kernel_name=KERNEL,
        timeout=600,
        resources={"metadata": {"path": str(NOTEBOOK.parent)}},
    )
    runner.execute()

    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert f"connected to {server.address}" in text
    assert "gap volume" in text and "rank" in text
    assert any("image/png" in o.get("data", {}) for o in outputs), "the plot cell drew no figure"
