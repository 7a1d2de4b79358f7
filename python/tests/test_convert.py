"""Round trips of every numpy helper, against independent oracles (index
conventions written out by hand, Rodrigues' formula, exact cases)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cairn import convert, pb
from support import stone_mesh_path

RNG_SEED = 7


def rng() -> np.random.Generator:
    return np.random.default_rng(RNG_SEED)


def random_quaternions(n: int) -> np.ndarray:
    q = rng().normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit ``axis``: the oracle for the
    quaternion formulas."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


# --- height maps -------------------------------------------------------------


def test_height_map_round_trip_keeps_row_major_order() -> None:
    ny, nx = 5, 7
    a = rng().normal(size=(ny, nx))
    hm = convert.height_map_from_array(a, 0.02, (1.5, -2.0))
    assert (hm.nx, hm.ny, hm.cell, hm.origin_x, hm.origin_y) == (nx, ny, 0.02, 1.5, -2.0)
    for iy in range(ny):
        for ix in range(nx):
            assert hm.heights[iy * nx + ix] == a[iy, ix]
    back = convert.height_map_to_array(hm)
    assert back.shape == (ny, nx) and back.dtype == np.float64
    np.testing.assert_array_equal(back, a)
    # Through the wire format too.
    np.testing.assert_array_equal(convert.height_map_to_array(pb.HeightMap.FromString(hm.SerializeToString())), a)


def test_height_map_coords_and_extent() -> None:
    hm = convert.height_map_from_array(np.zeros((3, 4)), 0.5, (1.0, 2.0))
    xs, ys = convert.height_map_coords(hm)
    np.testing.assert_allclose(xs, [1.0, 1.5, 2.0, 2.5])
    np.testing.assert_allclose(ys, [2.0, 2.5, 3.0])
    assert convert.height_map_extent(hm) == pytest.approx((0.75, 2.75, 1.75, 3.25))


def test_height_map_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match="2-D"):
        convert.height_map_from_array(np.zeros(9), 0.01)
    with pytest.raises(TypeError, match="real numbers"):
        convert.height_map_from_array(np.array([["a", "b"], ["c", "d"]]), 0.01)
    bad = pb.HeightMap(nx=3, ny=3, cell=0.01, heights=[0.0] * 8)
    with pytest.raises(ValueError, match="nx \\* ny"):
        convert.height_map_to_array(bad)


def test_height_map_keeps_nan_for_the_server_to_name() -> None:
    a = np.zeros((2, 3))
    a[1, 2] = np.nan
    hm = convert.height_map_from_array(a, 0.01)
    assert math.isnan(hm.heights[5])


# --- point clouds and meshes ---------------------------------------------------


def test_point_cloud_round_trip() -> None:
    p = rng().uniform(-1, 1, size=(11, 3))
    pc = convert.point_cloud_from_array(p)
    assert list(pc.xyz[3:6]) == p[1].tolist()
    np.testing.assert_array_equal(convert.point_cloud_to_array(pc), p)
    np.testing.assert_array_equal(convert.point_cloud_to_array(pb.PointCloud()), np.zeros((0, 3)))
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        convert.point_cloud_from_array(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="multiple of 3"):
        convert.point_cloud_to_array(pb.PointCloud(xyz=[1.0, 2.0]))


def test_mesh_round_trip() -> None:
    v = rng().uniform(size=(6, 3))
    t = np.array([[0, 1, 2], [3, 4, 5], [0, 2, 4]])
    m = convert.mesh_from_arrays(v, t)
    assert list(m.triangles) == [0, 1, 2, 3, 4, 5, 0, 2, 4]
    v2, t2 = convert.mesh_to_arrays(m)
    np.testing.assert_array_equal(v2, v)
    np.testing.assert_array_equal(t2, t)
    assert t2.dtype == np.int64
    # Integral floats are accepted as indices, others are not.
    assert convert.mesh_from_arrays(v, t.astype(float)) == m
    with pytest.raises(TypeError, match="integer"):
        convert.mesh_from_arrays(v, t + 0.5)
    with pytest.raises(ValueError, match="2\\^32"):
        convert.mesh_from_arrays(v, -t)
    with pytest.raises(ValueError, match=r"\(m, 3\)"):
        convert.mesh_from_arrays(v, t.ravel())


OBJ = b"""# a unit square as one quad, and a triangle with relative indices
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
f 1/1 2/1 3/1 4/1
v 0 0 1
f -1 -5 -4
"""


def test_load_obj_fans_polygons_and_resolves_relative_indices() -> None:
    v, t = convert.load_obj(OBJ)
    assert v.shape == (5, 3)
    np.testing.assert_array_equal(t, [[0, 1, 2], [0, 2, 3], [4, 0, 1]])
    with pytest.raises(ValueError, match="out of range"):
        convert.load_obj(b"v 0 0 0\nf 1 2 3\n")


def test_load_obj_reads_the_shipped_stone_as_a_closed_mesh() -> None:
    v, t = convert.load_obj(stone_mesh_path())
    assert v.shape == (502, 3) and t.shape == (1000, 3)
    # Closed and consistently oriented: every directed edge appears once and
    # its reverse once.
    edges = {(int(a), int(b)) for tri in t for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0]))}
    assert len(edges) == 3 * len(t)
    assert all((b, a) in edges for a, b in edges)


def test_mesh_file_detects_the_format_and_sets_the_scale(tmp_path) -> None:
    path = stone_mesh_path()
    mf = convert.mesh_file(path, scale=0.002)
    assert mf.format == pb.MeshFile.FORMAT_OBJ and mf.data == path.read_bytes()
    assert mf.HasField("scale") and mf.scale == 0.002
    assert not convert.mesh_file(path).HasField("scale")
    ply = tmp_path / "x.PLY"
    ply.write_bytes(b"ply\n")
    assert convert.mesh_file(ply).format == pb.MeshFile.FORMAT_PLY
    with pytest.raises(ValueError, match="unknown mesh format"):
        convert.mesh_file(tmp_path / "x.stl")


def test_stone_scan_fields() -> None:
    pts = rng().uniform(size=(4, 3))
    s = convert.stone_scan(pts, (0, 0, 1), 0.25, sensor_origin=(0, 0, 1), noise_sigma=0.002)
    np.testing.assert_array_equal(convert.point_cloud_to_array(s.points), pts)
    assert (s.ground.normal.z, s.ground.offset) == (1.0, 0.25)
    assert s.HasField("sensor_origin") and s.sensor_origin.z == 1.0
    assert s.noise_sigma == 0.002
    bare = convert.stone_scan(pts)
    assert not bare.HasField("sensor_origin") and not bare.HasField("noise_sigma")


# --- small messages ---------------------------------------------------------


def test_vectors_targets_and_planar_poses() -> None:
    np.testing.assert_array_equal(convert.to_array(convert.vec3([1, 2, 3])), [1, 2, 3])
    np.testing.assert_array_equal(convert.to_array(convert.vec2((4, 5))), [4, 5])
    np.testing.assert_array_equal(convert.to_array(pb.Quaternion(x=1, y=2, z=3, w=4)), [1, 2, 3, 4])
    with pytest.raises(TypeError):
        convert.to_array(pb.Pose())  # type: ignore[arg-type]
    poly = convert.polygon_target([[0, 0], [1, 0], [1, 1]])
    assert poly.WhichOneof("area") == "polygon" and [(v.x, v.y) for v in poly.polygon.vertices] == [(0, 0), (1, 0), (1, 1)]
    cells = convert.cells_target(np.array([[3, 4], [5, 6]]))
    assert cells.WhichOneof("area") == "cells" and list(cells.cells.indices) == [3, 4, 5, 6]
    assert convert.pose2d((1, 2)) == pb.Pose2D(x=1, y=2, yaw=0)
    assert convert.pose2d([1, 2, 0.5]) == pb.Pose2D(x=1, y=2, yaw=0.5)
    with pytest.raises(ValueError):
        convert.pose2d([1, 2, 3, 4])


# --- rotations and poses -------------------------------------------------------


def test_rotation_from_quaternion_matches_rodrigues() -> None:
    for q in random_quaternions(50):
        x, y, z, w = q
        angle = 2 * math.atan2(math.sqrt(x * x + y * y + z * z), w)
        axis = np.array([x, y, z]) / max(math.sqrt(x * x + y * y + z * z), 1e-300)
        np.testing.assert_allclose(convert.rotation_from_quaternion(q), rodrigues(axis, angle), atol=1e-12)
    # Not normalised: the same rotation.
    quarter_turn = rodrigues(np.array([0, 0, 1.0]), math.pi / 2)
    np.testing.assert_allclose(convert.rotation_from_quaternion([0, 0, 2, 2]), quarter_turn, atol=1e-12)
    with pytest.raises(ValueError, match="normalised"):
        convert.rotation_from_quaternion([0, 0, 0, 0])


def test_pose_round_trip_through_matrices() -> None:
    gen = rng()
    for q in random_quaternions(50):
        t = np.eye(4)
        t[:3, :3] = convert.rotation_from_quaternion(q)
        t[:3, 3] = gen.uniform(-2, 2, size=3)
        pose = convert.pose_from_matrix(t)
        qq = convert.to_array(pose.orientation)
        assert qq[3] >= 0 and abs(np.linalg.norm(qq) - 1) < 1e-12
        # The same rotation as q, up to the sign q ~ -q.
        assert min(np.abs(qq - q).max(), np.abs(qq + q).max()) < 1e-12
        np.testing.assert_allclose(convert.pose_to_matrix(pose), t, atol=1e-12)
        # Through the wire format too.
        np.testing.assert_allclose(convert.pose_to_matrix(pb.Pose.FromString(pose.SerializeToString())), t, atol=1e-12)


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, -2, 3)])
def test_half_turns_convert_exactly(axis) -> None:
    # Near 180 degrees the trace is -1; Shepperd's other branches apply.
    a = np.array(axis, dtype=float) / np.linalg.norm(axis)
    r = rodrigues(a, math.pi)
    q = convert.quaternion_from_rotation(r)
    assert abs(q[3]) < 1e-12
    assert min(np.abs(q[:3] - a).max(), np.abs(q[:3] + a).max()) < 1e-12
    np.testing.assert_allclose(convert.rotation_from_quaternion(q), r, atol=1e-12)


def test_matrices_that_are_not_poses_are_refused() -> None:
    t = np.eye(4)
    t[:3, :3] *= 2.0
    with pytest.raises(ValueError, match="not a rotation"):
        convert.pose_from_matrix(t)
    reflect = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="det"):
        convert.pose_from_matrix(reflect)
    bottom = np.eye(4)
    bottom[3, 0] = 1.0
    with pytest.raises(ValueError, match="last row"):
        convert.pose_from_matrix(bottom)
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        convert.pose_from_matrix(np.eye(3))


def test_pose2d_round_trip_and_tilt() -> None:
    for yaw in np.linspace(-math.pi + 1e-9, math.pi, 13):
        p = pb.Pose2D(x=0.3, y=-0.2, yaw=float(yaw))
        t = convert.pose2d_to_matrix(p)
        np.testing.assert_allclose(t[:3, :3], rodrigues(np.array([0, 0, 1.0]), yaw), atol=1e-12)
        back = convert.pose2d_from_matrix(t)
        assert (back.x, back.y) == (0.3, -0.2)
        assert abs(math.remainder(back.yaw - yaw, 2 * math.pi)) < 1e-12
    # Yaw is wrapped into (-pi, pi].
    assert convert.pose2d_from_matrix(convert.pose2d_to_matrix((0, 0, 3 * math.pi / 2))).yaw == pytest.approx(-math.pi / 2)
    tilted = np.eye(4)
    tilted[:3, :3] = rodrigues(np.array([1.0, 0, 0]), 0.1)
    with pytest.raises(ValueError, match="tilts"):
        convert.pose2d_from_matrix(tilted)


# --- parameters ----------------------------------------------------------------


def test_parameters_from_nested_dotted_and_keyword_forms() -> None:
    expected = pb.Parameters(
        search=pb.SearchParameters(point_stride=0.02, pose_inits=1),
        filter=pb.FilterParameters(dyn_samples=2),
    )
    assert convert.parameters({"search": {"point_stride": 0.02, "pose_inits": 1}, "filter": {"dyn_samples": 2}}) == expected
    assert convert.parameters({"search.point_stride": 0.02, "search.pose_inits": 1, "filter.dyn_samples": 2}) == expected
    assert convert.parameters(search__point_stride=0.02, search__pose_inits=1, filter__dyn_samples=2) == expected
    assert convert.parameters(expected) is expected
    # Only what was given is set: the server fills in the rest.
    assert not convert.parameters({"search.point_stride": 0.02}).search.HasField("pose_inits")
    with pytest.raises(ValueError, match="no_such"):
        convert.parameters({"search.no_such": 1})
    with pytest.raises(ValueError):
        convert.parameters({"search": 3})
