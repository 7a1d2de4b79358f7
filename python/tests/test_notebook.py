"""The notebooks in python/notebooks/ run top to bottom against the real
server with no cell failing: plan_a_ramp.ipynb (2-D plots and a 3-D
Rerun cell) and replay_a_site.ipynb (a site's history in 3-D)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient
from cairn import pb
from support import REPO, ledge_terrain, stone_mesh_path, stone_scale

NOTEBOOKS = REPO / "python" / "notebooks"
KERNEL = "cairn-test"


def run_notebook(name: str, tmp_path: Path, monkeypatch, env: dict[str, str]) -> list:
    """Execute one notebook in a kernel of this interpreter; returns the
    code cells' outputs."""
    # A kernel spec of our own for this interpreter, so the notebook runs in
    # the environment the tests run in whatever kernels the machine has.
    spec_dir = tmp_path / "jupyter" / "kernels" / KERNEL
    spec_dir.mkdir(parents=True, exist_ok=True)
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
    for k, v in env.items():
        monkeypatch.setenv(k, v)

    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit the notebook without outputs"
    runner = NotebookClient(nb, kernel_name=KERNEL, timeout=600, resources={"metadata": {"path": str(NOTEBOOKS)}})
    runner.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    return outputs


def stream_text(outputs: list) -> str:
    return "".join(o.get("text", "") for o in outputs if o.output_type == "stream")


def test_plan_a_ramp_runs_without_a_failing_cell(server, tmp_path, monkeypatch) -> None:
    import cairn.viz as viz

    rrd = NOTEBOOKS / "plan_a_ramp.rrd"
    rrd.unlink(missing_ok=True)
    try:
        outputs = run_notebook("plan_a_ramp.ipynb", tmp_path, monkeypatch, {"CAIRN_SERVER": server.address})
        text = stream_text(outputs)
        assert f"connected to {server.address}" in text
        assert "gap volume" in text and "rank" in text
        assert any("image/png" in o.get("data", {}) for o in outputs), "the plot cell drew no figure"
        assert "candidates: ranked" in text
        # The 3-D cell showed the viewer inline and saved the recording.
        assert any(o.output_type == "display_data" and "rerun" in json.dumps(o.get("data", {})).lower() for o in outputs)
        paths = viz.entity_paths(str(rrd))
        assert {"site/terrain", "site/gap/mars", "site/plan/pose_1/release", "site/plan/pose_1/rest", "site/plan/candidates"} <= paths
    finally:
        rrd.unlink(missing_ok=True)


def test_replay_a_site_runs_without_a_failing_cell(server, client, make_site, tmp_path, monkeypatch) -> None:
    import cairn.viz as viz

    site = make_site("notebook replay")
    path = stone_mesh_path()
    stone = client.register_stone(site.id, mesh_file=path, scale=stone_scale(path), seed=4)
    fast = {"search.point_stride": 0.02, "search.pose_inits": 1, "filter.dyn_samples": 2, "mars.rise_tolerance": 0.012}
    plan = client.plan_deposition(site.id, [stone.id], overrides=fast, seed=2, max_results=2)
    rescan = ledge_terrain()
    rescan[23:26, 29:32] += 0.02
    pose = plan.poses[0].rest_pose
    client.report_placement(site.id, stone.id, plan_id=plan.id, outcome=pb.PLACEMENT_OUTCOME_PLACED, intended=pose, observed=pose, structure=rescan)

    rrd = NOTEBOOKS / "replay.rrd"
    rrd.unlink(missing_ok=True)
    try:
        outputs = run_notebook("replay_a_site.ipynb", tmp_path, monkeypatch, {"CAIRN_SERVER": server.address, "CAIRN_SITE": site.id})
        text = stream_text(outputs)
        assert f"site {site.id}" in text and "1 placements" in text and "placed" in text
        assert "logged 1 placements over 2 structure versions" in text
        assert viz.timeline_values(str(rrd), "site/terrain") == [1, 2]
        assert {"site/placements/1/intended", "site/placements/1/observed", "site/plan/pose_1/rest"} <= viz.entity_paths(str(rrd))
    finally:
        rrd.unlink(missing_ok=True)
