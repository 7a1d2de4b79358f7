"""cairn.viz and the plans' candidates: recordings are read back with
Rerun's own reader and their entities checked against the messages they
came from."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections import Counter

import numpy as np
import pytest
from cairn import convert, pb
from support import REPO, ledge_terrain, stone_mesh_path, stone_scale

viz = pytest.importorskip("cairn.viz", reason="the [viz] extra (rerun-sdk) is in requirements-test.txt")
from rerun.experimental import RrdReader  # noqa: E402

FAST = {"search.point_stride": 0.02, "search.pose_inits": 2, "filter.dyn_samples": 2, "mars.rise_tolerance": 0.012}

#: CandidateStage -> the SearchCounts field counting it.
REJECTIONS = {
    pb.CANDIDATE_STAGE_NO_CONTACT: "rejected_no_contact",
    pb.CANDIDATE_STAGE_OFF_MAP: "rejected_off_map",
    pb.CANDIDATE_STAGE_FELL_THROUGH: "rejected_fell_through",
    pb.CANDIDATE_STAGE_LEFT_PATCH: "rejected_left_patch",
    pb.CANDIDATE_STAGE_UNSETTLED: "rejected_unsettled",
    pb.CANDIDATE_STAGE_OUTSIDE_CORRIDOR: "rejected_outside_corridor",
    pb.CANDIDATE_STAGE_ABOVE_MARS: "rejected_above_mars",
    pb.CANDIDATE_STAGE_MOVED_STONE: "rejected_moved_stone",
}
FILTERED = [
    pb.CANDIDATE_STAGE_FILTER_1,
    pb.CANDIDATE_STAGE_FILTER_2,
    pb.CANDIDATE_STAGE_FILTER_3,
    pb.CANDIDATE_STAGE_FILTER_4,
    pb.CANDIDATE_STAGE_FILTER_5,
]


def rows(path, entity: str, column: str) -> list:
    """Every logged value of one component column of one entity."""
    out: list = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/" + entity:
            batch = chunk.to_record_batch()
            if column in batch.schema.names:
                out.extend(v for v in batch.column(column).to_pylist() if v is not None)
    return out


@pytest.fixture(scope="module")
def planned(client, make_site_module):
    site = make_site_module("viz")
    path = stone_mesh_path()
    stone = client.register_stone(site.id, mesh_file=path, scale=stone_scale(path), seed=1)
    plan = client.plan_deposition(site.id, [stone.id], overrides=FAST, seed=5, max_results=4, include_candidates=True)
    assert plan.stone_id == stone.id and plan.poses, plan.attempts
    return site, stone, plan


def test_import_cairn_does_not_import_rerun() -> None:
    code = "import sys, cairn; assert 'rerun' not in sys.modules and 'cairn.viz' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


def test_grid_mesh_has_a_vertex_at_every_cell_centre_and_two_triangles_per_square() -> None:
    hm = convert.height_map_from_array(np.arange(12.0).reshape(3, 4) / 100, cell=0.5, origin=(1.0, 2.0))
    v, t = viz.grid_mesh(hm)
    assert v.shape == (12, 3) and t.shape == (2 * 3 * 2, 3)
    xs, ys = convert.height_map_coords(hm)
    for iy in range(3):
        for ix in range(4):
            np.testing.assert_allclose(v[iy * 4 + ix], [xs[ix], ys[iy], hm.heights[iy * 4 + ix]])
    # Every triangle is a half of one cell square (twice its area is the
    # cross product), counter-clockwise from above, and together they tile
    # the map from the first cell centre to the last.
    for a, b, c in t:
        (x0, y0), (x1, y1), (x2, y2) = v[a, :2], v[b, :2], v[c, :2]
        assert (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0) == pytest.approx(0.5 * 0.5)
    assert len({tuple(sorted(tri)) for tri in t.tolist()}) == len(t)
    keep = np.ones((3, 4), dtype=bool)
    keep[0, 0] = False
    assert len(viz.grid_mesh(hm, keep)[1]) == 2 * (6 - 1)


def test_height_colors_run_from_the_lowest_to_the_highest() -> None:
    c = viz.height_colors(np.array([0.0, 0.5, 1.0]))
    assert c.dtype == np.uint8 and c.shape == (3, 3)
    assert c[0].tolist() == [68, 1, 84] and c[2].tolist() == [253, 231, 37]
    assert viz.height_colors(np.array([2.0, 2.0])).tolist() == [[68, 1, 84]] * 2


def test_candidates_tell_how_far_each_got_and_agree_with_the_counts(client, planned) -> None:
    site, stone, plan = planned
    s = plan.search
    assert len(plan.candidates) == s.candidates > 0
    stages = Counter(c.stage for c in plan.candidates)
    for stage, field in REJECTIONS.items():
        assert stages[stage] == getattr(s, field), field
    kept = (pb.CANDIDATE_STAGE_RANKED, pb.CANDIDATE_STAGE_CUT_OFF_REACH, pb.CANDIDATE_STAGE_SETTLE_DROP)
    valid = sum(stages[k] for k in FILTERED) + sum(stages[k] for k in kept)
    assert valid == s.valid
    f = plan.filter
    assert stages[pb.CANDIDATE_STAGE_CUT_OFF_REACH] == f.cut_off_reach
    assert stages[pb.CANDIDATE_STAGE_SETTLE_DROP] == f.settle_drop == s.valid - f.input
    # A pose dropped at level k passed k - 1 levels: the filter counts.
    assert stages[pb.CANDIDATE_STAGE_FILTER_1] == f.input - f.after_kinematics
    # ... each for one of level 1's reasons.
    reasons = (f.kinematics_no_approach, f.kinematics_unreachable, f.kinematics_drive_over_stone, f.kinematics_out_of_reach, f.kinematics_cut)
    assert sum(reasons) == f.input - f.after_kinematics, reasons
    # The robot's own pose at least, and more on the open test site.
    assert f.kinematics_reachable_poses > 1
    assert stages[pb.CANDIDATE_STAGE_FILTER_2] == f.after_kinematics - f.after_distance
    assert stages[pb.CANDIDATE_STAGE_FILTER_3] == f.after_distance - f.after_functionality
    assert stages[pb.CANDIDATE_STAGE_FILTER_4] == f.after_functionality - f.after_mars
    ranked = {c.rank: c for c in plan.candidates if c.stage == pb.CANDIDATE_STAGE_RANKED}
    assert sorted(ranked) == [p.rank for p in plan.poses]
    for p in plan.poses:
        c = ranked[p.rank]
        np.testing.assert_allclose(convert.to_array(c.rest_position), convert.to_array(p.rest_pose.position), atol=1e-12)
        assert (c.sample_point.x, c.sample_point.y) == (p.sample_point.x, p.sample_point.y)
        assert c.init_index == p.init_index and c.mesh_sample == p.mesh_sample
    for c in plan.candidates:
        assert c.HasField("rest_position") == (c.stage in FILTERED or c.stage in kept)
    assert sum(c.physics_steps for c in plan.candidates) == s.physics_steps
    # Stored with the plan; off by default.
    assert client.get_plan(plan.id).candidates == plan.candidates
    again = client.plan_deposition(site.id, [stone.id], overrides=FAST, seed=5, max_results=4)
    assert not again.candidates and list(again.poses) == list(plan.poses)


def test_a_plan_recording_has_the_site_the_stone_and_every_pose(client, planned, tmp_path) -> None:
    site, stone, plan = planned
    path = tmp_path / "plan.rrd"
    viz.record_plan(client, plan, str(path)).disconnect()
    paths = viz.entity_paths(str(path))
    for e in ["site/terrain", "site/target", "site/start", "site/gap/mars", "site/gap/target", "site/plan/candidates", f"stones/{stone.id}/seed"]:
        assert e in paths, (e, sorted(paths))
    assert {f"stones/{stone.id}/samples/{k}" for k in range(len(stone.samples))} <= paths
    for p in plan.poses:
        for part in ("release", "rest", "stand"):
            assert f"site/plan/pose_{p.rank}/{part}" in paths
    assert f"site/plan/pose_{len(plan.poses) + 1}/rest" not in paths

    # The terrain mesh is the structure's height map.
    hm = client.get_structure(site.id, plan.structure_version).height_map
    vertices = rows(path, "site/terrain", "Mesh3D:vertex_positions")
    assert len(vertices) == 1 and len(vertices[0]) == hm.nx * hm.ny
    np.testing.assert_allclose([v[2] for v in vertices[0]], hm.heights, atol=1e-6)
    # Each pose's transforms are the plan's poses.
    for p in plan.poses:
        for part, pose in (("release", p.release_pose), ("rest", p.rest_pose)):
            (t,) = rows(path, f"site/plan/pose_{p.rank}/{part}", "Transform3D:translation")
            np.testing.assert_allclose(t, [convert.to_array(pose.position)], atol=1e-6)
            (q,) = rows(path, f"site/plan/pose_{p.rank}/{part}", "Transform3D:quaternion")
            np.testing.assert_allclose(q, [convert.to_array(pose.orientation)], atol=1e-6)
    # One point per candidate, classed by its stage.
    (classes,) = rows(path, "site/plan/candidates", "Points3D:class_ids")
    assert classes == [c.stage for c in plan.candidates]


def test_a_site_history_is_replayed_over_the_structure_versions(client, make_site, tmp_path) -> None:
    site = make_site("viz-history")
    path = stone_mesh_path()
    stone = client.register_stone(site.id, mesh_file=path, scale=stone_scale(path), seed=2)
    plan = client.plan_deposition(site.id, [stone.id], overrides=FAST, seed=1, max_results=2)
    intended = plan.poses[0].rest_pose
    rescan = ledge_terrain()
    rescan[23:26, 29:32] += 0.02
    client.report_placement(
        site.id, stone.id, plan_id=plan.id, outcome=pb.PLACEMENT_OUTCOME_PLACED, intended=intended, observed=intended, structure=rescan
    )
    second = client.register_stone(site.id, mesh_file=path, scale=stone_scale(path), seed=3)
    client.report_placement(site.id, second.id, outcome=pb.PLACEMENT_OUTCOME_FAILED_PICKUP, intended=intended)

    out = tmp_path / "history.rrd"
    rec = viz.recording("history", str(out))
    assert viz.log_history(rec, client, site.id) == 2
    rec.disconnect()
    versions = client.get_site(site.id).structure_version
    assert viz.timeline_values(str(out), "site/terrain") == list(range(1, versions + 1))
    paths = viz.entity_paths(str(out))
    assert {"site/placements/1/intended", "site/placements/1/observed", "site/placements/2/intended"} <= paths
    assert "site/placements/2/observed" not in paths
    assert viz.timeline_values(str(out), "site/placements/1/observed") == [2]
    # The plan is logged at the version it was made for.
    assert viz.timeline_values(str(out), "site/plan/pose_1/rest") == [plan.structure_version]


def test_log_plan_refuses_the_wrong_stone_and_a_bad_colouring(planned) -> None:
    site, stone, plan = planned
    rec = viz.recording("bad")
    other = pb.Stone()
    other.CopyFrom(stone)
    other.id = "stone-other"
    with pytest.raises(ValueError, match="plan is for stone"):
        viz.log_plan(rec, plan, other, site)
    with pytest.raises(ValueError, match="color_by"):
        viz.log_plan(rec, plan, stone, site, color_by="height")
    assert math.isclose(viz.rank_color(0.0)[1], 220)


def test_the_cli_writes_a_plan_recording_with_the_same_entities(server, client, make_site, tmp_path) -> None:
    # `cairn plan --rerun` (the Rust side, built with its `rerun` feature as
    # tests/run.sh builds it) writes what cairn.viz writes, readable here.
    binary = REPO / "target" / "debug" / "cairn"
    assert binary.is_file(), f"{binary} is missing: cargo build --workspace --bins --features cairn-client/rerun,cairn-sim/rerun"
    site = make_site("viz-cli", parameters=FAST)
    path = stone_mesh_path()
    stone = client.register_stone(site.id, mesh_file=path, scale=stone_scale(path), seed=1)
    out = tmp_path / "cli.rrd"
    run = subprocess.run(
        [str(binary), "--server", server.address, "--json", "plan", site.id, "--stone", stone.id, "--seed", "5", "--max-results", "3", "--rerun", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr
    plan = client.get_plan(json.loads(run.stdout)["id"])
    assert plan.poses and len(plan.candidates) == plan.search.candidates
    paths = viz.entity_paths(str(out))
    expected = {"site/terrain", "site/target", "site/start", "site/gap/mars", "site/plan/candidates", f"stones/{stone.id}/seed"}
    expected |= {f"site/plan/pose_{p.rank}/{part}" for p in plan.poses for part in ("release", "rest", "stand")}
    assert expected <= paths, sorted(expected - paths)
    for p in plan.poses:
        (t,) = rows(out, f"site/plan/pose_{p.rank}/rest", "Transform3D:translation")
        np.testing.assert_allclose(t, [convert.to_array(p.rest_pose.position)], atol=1e-6)
    (classes,) = rows(out, "site/plan/candidates", "Points3D:class_ids")
    assert classes == [c.stage for c in plan.candidates]
    assert viz.timeline_values(str(out), "site/terrain") == [plan.structure_version]


def test_a_demo_recording_holds_the_build_over_its_structure_versions(tmp_path) -> None:
    # `cairn-sim demo --rerun` (Rust, the `rerun` feature) records a short
    # build: checked against the demo's own outcome.json.
    binary = REPO / "target" / "debug" / "cairn-sim"
    assert binary.is_file(), f"{binary} is missing: cargo build --workspace --bins --features cairn-client/rerun,cairn-sim/rerun"
    out, rrd = tmp_path / "demo", tmp_path / "demo.rrd"
    run = subprocess.run(
        [str(binary), "demo", "--max-steps", "2", "--out", str(out), "--database", str(tmp_path / "demo.db"), "--rerun", str(rrd)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    outcome = json.loads((out / "outcome.json").read_text())
    steps = outcome["steps"]
    assert steps, outcome["stop"]
    paths = viz.entity_paths(str(rrd))
    assert {"site/terrain", "site/target", "site/start", "site/gap/mars", "site/plan/candidates", "site/plan/pose_1/release", "site/plan/pose_1/rest", "site/plan/pose_1/stand"} <= paths
    for k, step in enumerate(steps, start=1):
        assert f"site/placements/{k}/intended" in paths
        assert f"stones/{step['stone_id']}/seed" in paths
    # One terrain per structure version: the initial scan and one rescan
    # per deposition (a failed pickup makes none).
    assert viz.timeline_values(str(rrd), "site/terrain") == list(range(1, outcome["depositions"] + 2))
