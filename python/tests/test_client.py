"""Every RPC at least once through :class:`cairn.Client`, against the real
server. Every RPC exists, so none may answer UNIMPLEMENTED."""

from __future__ import annotations

import math

import cairn
import grpc
import numpy as np
import pytest
from cairn import convert, errors, pb
from support import (
    CELL,
    LEDGE_HEIGHT,
    NX,
    NY,
    TARGET,
    ledge_terrain,
    near_polygon,
    stone_mesh_path,
    stone_scale,
)


def closed_mesh_volume_and_com(v: np.ndarray, t: np.ndarray) -> tuple[float, np.ndarray]:
    """Volume and centre of mass of a closed, outward-oriented mesh, from
    the tetrahedra it makes with the origin: the oracle for the server's
    mass properties."""
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))
    volume = vol6.sum() / 6.0
    com = ((a + b + c) * vol6[:, None]).sum(axis=0) / (24.0 * volume)
    return float(volume), com


def cube(side: float) -> tuple[np.ndarray, np.ndarray]:
    """A cube with a corner at the origin, triangles counter-clockwise
    seen from outside."""
    v = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=float) * side
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    t = np.array([tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))])
    return v, t


# --- the client itself ---------------------------------------------------------


def test_client_context_manager_closes_and_accepts_urls(server) -> None:
    with cairn.Client(f"http://{server.address}", timeout=10) as c:
        assert c.address == server.address
        c.list_sites()
    with pytest.raises(RuntimeError, match="closed"):
        c.list_sites()
    c.close()  # idempotent
    with pytest.raises(ValueError, match="https://host:port for TLS"):
        cairn.Client("ftp://example.invalid:443")
    with pytest.raises(ValueError, match="are for TLS"):
        cairn.Client(server.address, ca_file="ca.pem")


def test_a_client_id_goes_with_every_call(server) -> None:
    # The id travels as the x-cairn-client metadata key: an interceptor
    # on the channel sees it on every call.
    seen: list[tuple[str, str | None]] = []

    class Spy(grpc.UnaryUnaryClientInterceptor):
        def intercept_unary_unary(self, continuation, details, request):
            md = dict(details.metadata or ())
            seen.append((details.method, md.get("x-cairn-client")))
            return continuation(details, request)

    channel = grpc.intercept_channel(grpc.insecure_channel(server.address), Spy())
    with cairn.Client(server.address, timeout=10, channel=channel, client_id="robot-7") as c:
        c.list_sites()
        with pytest.raises(cairn.errors.NotFound):
            c.get_site("site-nope")
    channel.close()
    assert seen == [("/cairn.v1.Planner/ListSites", "robot-7"), ("/cairn.v1.Planner/GetSite", "robot-7")], seen


def test_from_env_reads_cairn_server(server, monkeypatch) -> None:
    monkeypatch.setenv("CAIRN_SERVER", server.address)
    with cairn.Client.from_env(timeout=10) as c:
        assert c.address == server.address
        assert isinstance(c.list_sites(), pb.ListSitesResponse)


# --- sites and structures ------------------------------------------------------


def test_site_lifecycle(client, make_site) -> None:
    heights = ledge_terrain()
    site = make_site("lifecycle", heights, parameters={"search.point_stride": 0.02})
    assert site.id and site.name == "lifecycle"
    assert (site.nx, site.ny, site.cell, site.origin_x, site.origin_y) == (NX, NY, CELL, 0.0, 0.0)
    assert site.structure_version == 1
    # The site's defaults are resolved: the override, and defaults around it.
    assert site.parameters.search.point_stride == 0.02
    assert site.parameters.search.HasField("pose_inits")
    assert client.get_site(site.id) == site

    structure = client.get_structure(site.id)
    assert structure.version == 1 and structure.cause == pb.STRUCTURE_CAUSE_INITIAL_SCAN
    np.testing.assert_array_equal(convert.height_map_to_array(structure.height_map), heights)

    other = make_site("lifecycle-2")
    ids = {s.id for s in client.list_sites().sites}
    assert {site.id, other.id} <= ids
    # Paging one at a time visits the same sites.
    paged = [s.id for s in client.iter_sites(page_size=1)]
    assert len(paged) == len(set(paged)) and set(paged) == ids

    client.delete_site(other.id)
    with pytest.raises(errors.NotFound):
        client.get_site(other.id)
    assert other.id not in {s.id for s in client.iter_sites()}


def test_update_structure_versions_and_a_stale_expected_version(client, make_site) -> None:
    site = make_site("versions")
    rescan = ledge_terrain(height=0.03)
    s2 = client.update_structure(site.id, rescan, expected_version=1)
    assert s2.version == 2 and s2.cause == pb.STRUCTURE_CAUSE_RESCAN
    np.testing.assert_array_equal(convert.height_map_to_array(client.get_structure(site.id).height_map), rescan)
    np.testing.assert_array_equal(convert.height_map_to_array(client.get_structure(site.id, 1).height_map), ledge_terrain())

    with pytest.raises(errors.FailedPrecondition) as exc:
        client.update_structure(site.id, s2.height_map, expected_version=1)
    assert exc.value.code.name == "FAILED_PRECONDITION" and exc.value.method == "UpdateStructure"
    assert exc.value.message and str(exc.value) == exc.value.message
    assert client.get_site(site.id).structure_version == 2

    s3 = client.update_structure(site.id, ledge_terrain(), cause=pb.STRUCTURE_CAUSE_INITIAL_SCAN)
    assert s3.version == 3 and s3.cause == pb.STRUCTURE_CAUSE_INITIAL_SCAN


# --- stones --------------------------------------------------------------------


def test_register_stone_from_the_shipped_mesh_file(client, make_site) -> None:
    site = make_site("stones")
    path = stone_mesh_path()
    scale = stone_scale(path)
    stone = client.register_stone(site.id, mesh_file=path, scale=scale, name="stone_003", seed=3)
    assert stone.id and stone.site_id == site.id and stone.source == pb.STONE_SOURCE_MESH
    assert stone.name == "stone_003" and not stone.placed

    v, t = convert.load_obj(path)
    volume, com = closed_mesh_volume_and_com(v * scale, t)
    assert stone.volume == pytest.approx(volume, rel=0.02)
    assert stone.density == pytest.approx(2300.0)
    assert stone.mass == pytest.approx(stone.volume * stone.density, rel=1e-9)
    np.testing.assert_allclose(convert.to_array(stone.center_of_mass), com, atol=1e-4)
    ext = convert.to_array(stone.extents)
    assert ext.max() == pytest.approx(0.036, rel=0.02)
    inertia = np.array(stone.inertia).reshape(3, 3)
    np.testing.assert_allclose(inertia, inertia.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(inertia) > 0)

    # The body-frame mesh has its centre of mass at the origin.
    bv, bt = convert.mesh_to_arrays(stone.mesh)
    bvol, bcom = closed_mesh_volume_and_com(bv, bt)
    assert bvol == pytest.approx(stone.volume, rel=0.02)
    assert np.abs(bcom).max() < 1e-4
    assert len(stone.samples) >= 1

    full = client.get_stone(stone.id)
    assert full.id == stone.id and len(full.mesh.vertices) == len(stone.mesh.vertices)
    summary = client.get_stone(stone.id, summary_only=True)
    assert not summary.HasField("mesh") and not summary.samples and summary.volume == stone.volume


def test_register_stone_from_arrays_matches_a_cube(client, make_site) -> None:
    site = make_site("cube")
    side = 0.02
    stone = client.register_stone(site.id, mesh=cube(side), density=2000.0)
    assert stone.volume == pytest.approx(side**3, rel=1e-9)
    assert stone.mass == pytest.approx(2000.0 * side**3, rel=1e-9)
    np.testing.assert_allclose(convert.to_array(stone.center_of_mass), [side / 2] * 3, atol=1e-12)
    np.testing.assert_allclose(convert.to_array(stone.extents), [side] * 3, rtol=1e-9)
    # A solid cube: I = m (a^2 + a^2) / 12 about each axis through the COM.
    inertia = np.array(stone.inertia).reshape(3, 3)
    np.testing.assert_allclose(inertia, np.eye(3) * stone.mass * 2 * side**2 / 12, rtol=1e-6, atol=1e-15)

    listed = client.list_stones(site.id)
    assert [s.id for s in listed.stones] == [stone.id]
    assert not listed.stones[0].HasField("mesh")
    with_meshes = client.list_stones(site.id, include_meshes=True)
    assert len(with_meshes.stones[0].mesh.triangles) == 36
    assert [s.id for s in client.iter_stones(site.id, page_size=1)] == [stone.id]


def test_register_stone_from_a_partial_scan(client, make_site) -> None:
    site = make_site("scan")
    r = 0.015
    # The seen top of a sphere of radius r lying on the ground z = 0, as an
    # overhead camera sees it: the upper hemisphere, on a golden-angle
    # spiral.
    n = 400
    k = np.arange(n) + 0.5
    z = 1.0 - k / n  # cos(polar angle) in (0, 1)
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    s = np.sqrt(1.0 - z * z)
    pts = np.stack([r * s * np.cos(phi) + 0.2, r * s * np.sin(phi) + 0.2, r * z + r], axis=1)
    scan = convert.stone_scan(pts, (0, 0, 1), 0.0, sensor_origin=(0.2, 0.2, 0.5), noise_sigma=0.0005)
    stone = client.register_stone(site.id, scan=scan, seed=11, mesh_samples=2)
    assert stone.source == pb.STONE_SOURCE_SCAN
    sphere = 4.0 / 3.0 * math.pi * r**3
    # Between the seen cap alone and the cylinder under it.
    assert 0.4 * sphere <= stone.volume <= 1.6 * sphere
    ext = convert.to_array(stone.extents)
    np.testing.assert_allclose(ext[:2], [2 * r] * 2, rtol=0.25)
    # The unseen underside reaches down to the ground, more or less.
    assert r <= ext[2] <= 1.3 * 2 * r
    assert len(stone.samples) >= 1


# --- placements ----------------------------------------------------------------


def test_report_and_list_placements(client, make_site) -> None:
    site = make_site("placements")
    stone = client.register_stone(site.id, mesh=cube(0.02))
    intended = convert.pose2d_to_matrix((0.30, 0.24, math.radians(30)))
    intended[2, 3] = 0.01
    observed = intended.copy()
    observed[:3, :3] = observed[:3, :3] @ convert.rotation_from_quaternion([0, math.sin(0.05), 0, math.cos(0.05)])
    observed[:3, 3] += [0.003, -0.004, 0.0]
    rescan = ledge_terrain()
    rescan[23:26, 29:32] += 0.02  # the stone, seen around (0.30, 0.24)

    report = client.report_placement(
        site.id,
        stone.id,
        outcome=pb.PLACEMENT_OUTCOME_PLACED,
        intended=intended,
        observed=observed,
        structure=rescan,
        expected_structure_version=1,
        request_id="req-1",
    )
    assert report.id and report.sequence == 1 and report.structure_version == 2
    assert report.outcome == pb.PLACEMENT_OUTCOME_PLACED
    np.testing.assert_allclose(convert.pose_to_matrix(report.intended), intended, atol=1e-12)
    np.testing.assert_allclose(convert.pose_to_matrix(report.observed), observed, atol=1e-12)
    assert report.position_deviation == pytest.approx(0.005, rel=1e-9)
    assert report.rotation_deviation == pytest.approx(0.1, rel=1e-6)

    structure = client.get_structure(site.id)
    assert structure.version == 2 and structure.cause == pb.STRUCTURE_CAUSE_PLACEMENT
    assert structure.placement_id == report.id
    np.testing.assert_array_equal(convert.height_map_to_array(structure.height_map), rescan)

    # A retry with the same request id returns the first report.
    again = client.report_placement(
        site.id, stone.id, outcome=pb.PLACEMENT_OUTCOME_PLACED, intended=intended, request_id="req-1"
    )
    assert again.id == report.id and client.get_site(site.id).structure_version == 2

    assert [p.id for p in client.list_placements(site.id).placements] == [report.id]
    assert [p.id for p in client.iter_placements(site.id, page_size=1)] == [report.id]
    assert client.get_stone(stone.id, summary_only=True).placed
    assert client.list_stones(site.id, unplaced_only=True).stones == []


def test_estimate_placement_noise(client, make_site) -> None:
    site = make_site("noise")
    empty = client.estimate_placement_noise(site.id)
    assert (empty.reports, empty.observed) == (0, 0)
    assert not empty.HasField("horizontal_sigma") and not empty.HasField("learned")

    # 60 placements with 5 mm per axis about the intended poses, and 6 that
    # rolled away.
    rng = np.random.default_rng(3)
    for k in range(66):
        stone = client.register_stone(site.id, mesh=cube(0.01), name=f"s{k}")
        intended = convert.pose2d_to_matrix((0.1 + 0.01 * (k % 20), 0.1 + 0.02 * (k // 20), 0.0))
        observed = intended.copy()
        observed[:2, 3] += rng.normal(0.0, 0.005, 2) if k < 60 else [0.1, 0.0]
        outcome = pb.PLACEMENT_OUTCOME_PLACED if k < 60 else pb.PLACEMENT_OUTCOME_FAILED_DEPOSITION
        client.report_placement(site.id, stone.id, outcome=outcome, intended=intended, observed=observed)
    e = client.estimate_placement_noise(site.id)
    assert (e.reports, e.observed) == (66, 66)
    assert e.outliers >= 6
    assert e.horizontal_sigma == pytest.approx(0.005, rel=0.3)
    assert e.yaw_sigma == 0.0
    assert not e.used_by_plans and e.learn_min_reports == 0
    assert e.learned.position_sigma == pytest.approx(
        math.sqrt(e.horizontal_sigma**2 + 0.5 * (e.bias.x**2 + e.bias.y**2) - 0.003**2), rel=1e-9
    )

    with pytest.raises(errors.NotFound, match="site-none"):
        client.estimate_placement_noise("site-none")


# --- what to build ---------------------------------------------------------------


def test_get_mars_gap(client, make_site) -> None:
    site = make_site("mars")
    gap = client.get_mars_gap(site.id)
    assert gap.site_id == site.id and gap.structure_version == 1
    h = ledge_terrain()
    u = convert.height_map_to_array(gap.mars)
    g = convert.height_map_to_array(gap.gap)
    assert u.shape == h.shape == g.shape
    assert np.all(u >= h - 1e-12), "MARS only adds material"
    np.testing.assert_allclose(g, u - h, atol=1e-9)
    inside = np.zeros(h.size, dtype=bool)
    inside[list(gap.corridor.cells)] = True
    assert inside.any()
    assert np.all(g.ravel()[~inside] == 0.0), "the gap is zero outside the corridor"
    assert gap.gap_volume == pytest.approx(g.sum() * CELL * CELL, rel=1e-6)
    # A 4 cm ledge is a real gap for a rover that climbs 2 cm steps.
    assert not gap.empty and gap.gap_volume > 0
    assert g.max() <= LEDGE_HEIGHT + 1e-9
    assert near_polygon(gap.target.x, gap.target.y, TARGET)
    assert gap.slope == pytest.approx(math.tan(math.radians(20)), rel=1e-9)
    assert gap.stone_lower_bound == pytest.approx(gap.gap_volume / (gap.mean_stone_volume * gap.packing_density), rel=1e-9)
    # Overrides reach the computation.
    dense = client.get_mars_gap(site.id, overrides={"mars.packing_density": 0.3})
    assert dense.packing_density == pytest.approx(0.3)
    ratio = gap.packing_density / 0.3
    assert dense.stone_lower_bound == pytest.approx(ratio * gap.stone_lower_bound, rel=1e-6)


def test_check_navigability(client, make_site) -> None:
    blocked = make_site("nav-ledge")
    nav = client.check_navigability(blocked.id)
    assert nav.site_id == blocked.id and not nav.reachable and nav.reason
    assert nav.highest_step > 0.02

    flat = make_site("nav-flat", np.zeros((NY, NX)))
    ok = client.check_navigability(flat.id, from_pose=(0.15, 0.24, 0.0))
    assert ok.reachable and len(ok.path.poses) >= 2
    end = ok.path.poses[-1]
    assert near_polygon(end.x, end.y, TARGET)
    first = ok.path.poses[0]
    assert math.hypot(first.x - 0.15, first.y - 0.24) <= 2 * CELL
    assert ok.path.length >= math.hypot(end.x - first.x, end.y - first.y) - 1e-9


# --- where to put a stone ----------------------------------------------------------


FAST = {"search.point_stride": 0.02, "search.pose_inits": 1, "filter.dyn_samples": 2, "mars.rise_tolerance": 0.012}


def test_plan_deposition_and_get_plan(client, make_site) -> None:
    site = make_site("plan")
    path = stone_mesh_path()
    stone = client.register_stone(site.id, mesh_file=path, scale=stone_scale(path), seed=1)
    plan = client.plan_deposition(site.id, [stone.id], overrides=FAST, seed=5, max_results=5, expected_structure_version=1)
    assert plan.id and plan.site_id == site.id and plan.structure_version == 1 and plan.seed == 5
    assert plan.stone_id == stone.id, plan.attempts
    assert 1 <= len(plan.poses) <= 5
    assert [p.rank for p in plan.poses] == list(range(1, len(plan.poses) + 1))
    for p in plan.poses:
        q = convert.to_array(p.rest_pose.orientation)
        assert abs(np.linalg.norm(q) - 1) < 1e-6
        # The default wrist turns the held stone about the vertical only.
        r = p.release_pose.orientation
        assert math.hypot(r.x, r.y) < 1e-9
        assert p.drive_path.poses[-1] == p.stand_pose
        assert p.drive_length == p.drive_path.length
        # Level 5's estimate from its two samples: (valid + 1) / (samples + 2).
        assert p.samples == 2 and 1 <= p.valid_samples <= 2
        assert p.success_probability == pytest.approx((p.valid_samples + 1) / 4)
        assert math.isfinite(p.score) and p.score >= 0
    assert plan.parameters.search.point_stride == 0.02
    assert plan.parameters.search.pose_inits == 1
    assert plan.parameters.filter.dyn_samples == 2
    assert [a.stone_id for a in plan.attempts] == [stone.id]
    assert client.get_plan(plan.id) == plan
    # From a robot pose off the map: INVALID_ARGUMENT naming the field.
    with pytest.raises(errors.InvalidArgument, match="robot_pose"):
        client.plan_deposition(site.id, [stone.id], overrides=FAST, robot_pose=(5.0, 0.0))

    with pytest.raises(errors.FailedPrecondition):
        client.plan_deposition(site.id, stone.id, overrides=FAST, expected_structure_version=7)


def test_get_plan_of_an_unknown_id_is_not_found(client) -> None:
    with pytest.raises(errors.NotFound) as exc:
        client.get_plan("no-such-plan")
    assert exc.value.method == "GetPlan" and "no-such-plan" in exc.value.message
