"""numpy helpers: arrays to and from the API's geometry messages.

Conventions (those of ``proto/cairn/v1/geometry.proto``): SI units; a height
map's ``heights[iy * nx + ix]`` is row-major, so a C-ordered array of shape
``(ny, nx)`` maps to it directly (row ``iy``, column ``ix``); point clouds
and mesh vertices are arrays of shape ``(n, 3)``; triangles ``(m, 3)``
index the vertices counter-clockwise seen from outside; quaternions are
``(x, y, z, w)``; a pose is a 4x4 homogeneous matrix ``[[R, t], [0, 1]]``
that maps body coordinates to world coordinates.

The helpers check shapes and types. They leave value checks (finite
heights, positive cells, closed meshes, ...) to the server, which answers
with a message that names the field.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path as FsPath
from typing import Any, Union

import numpy as np
from google.protobuf import json_format

from cairn import pb

ArrayLike = Union[np.ndarray, Sequence[Any]]
PathLike = Union[str, "os.PathLike[str]"]

#: How far a rotation matrix may be from orthonormal (max |R^T R - I|) and
#: its determinant from 1 before :func:`pose_from_matrix` refuses it.
ROTATION_TOLERANCE = 1e-6


def _float_array(a: ArrayLike, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"{name}: expected real numbers, got an array of dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


# --- height maps -----------------------------------------------------------


def height_map_from_array(heights: ArrayLike, cell: float, origin: Sequence[float] = (0.0, 0.0)) -> pb.HeightMap:
    """A HeightMap from an array of shape ``(ny, nx)``: ``heights[iy, ix]``
    is the height (m) of the cell whose centre is at
    ``(origin[0] + ix * cell, origin[1] + iy * cell)``."""
    h = _float_array(heights, "heights")
    if h.ndim != 2:
        raise ValueError(f"heights: expected a 2-D array of shape (ny, nx), got shape {h.shape}")
    ny, nx = h.shape
    ox, oy = (float(v) for v in origin)
    return pb.HeightMap(nx=nx, ny=ny, cell=float(cell), origin_x=ox, origin_y=oy, heights=h.ravel(order="C").tolist())


def height_map_to_array(height_map: pb.HeightMap) -> np.ndarray:
    """The heights as a float64 array of shape ``(ny, nx)``."""
    n = height_map.nx * height_map.ny
    if len(height_map.heights) != n:
        raise ValueError(
            f"height map has {len(height_map.heights)} heights, but nx * ny = {height_map.nx} * {height_map.ny} = {n}"
        )
    return np.array(height_map.heights, dtype=np.float64).reshape(height_map.ny, height_map.nx)


def height_map_coords(height_map: pb.HeightMap | pb.Site) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre coordinates ``(xs, ys)`` of shapes ``(nx,)`` and
    ``(ny,)``, in metres (a Site carries the same grid fields)."""
    xs = height_map.origin_x + height_map.cell * np.arange(height_map.nx)
    ys = height_map.origin_y + height_map.cell * np.arange(height_map.ny)
    return xs, ys


def height_map_extent(height_map: pb.HeightMap | pb.Site) -> tuple[float, float, float, float]:
    """``(left, right, bottom, top)`` of the cells' outer edges, for
    ``matplotlib.pyplot.imshow(array, origin="lower", extent=...)``."""
    half = height_map.cell / 2
    return (
        height_map.origin_x - half,
        height_map.origin_x + (height_map.nx - 1) * height_map.cell + half,
        height_map.origin_y - half,
        height_map.origin_y + (height_map.ny - 1) * height_map.cell + half,
    )


# --- point clouds and meshes -----------------------------------------------


def _points(a: ArrayLike, name: str) -> np.ndarray:
    p = _float_array(a, name)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name}: expected an array of shape (n, 3), got shape {p.shape}")
    return p


def point_cloud_from_array(points: ArrayLike) -> pb.PointCloud:
    """A PointCloud from an array of shape ``(n, 3)``, metres."""
    return pb.PointCloud(xyz=_points(points, "points").ravel().tolist())


def point_cloud_to_array(cloud: pb.PointCloud) -> np.ndarray:
    """The points as a float64 array of shape ``(n, 3)``."""
    return _flat_xyz(cloud.xyz, "point cloud xyz")


def _flat_xyz(values: Iterable[float], name: str) -> np.ndarray:
    flat = np.array(values, dtype=np.float64)
    if flat.size % 3:
        raise ValueError(f"{name} has {flat.size} values, not a multiple of 3")
    return flat.reshape(-1, 3)


def mesh_from_arrays(vertices: ArrayLike, triangles: ArrayLike) -> pb.Mesh:
    """A Mesh from vertices ``(n, 3)`` (metres) and triangles ``(m, 3)`` of
    vertex indices, counter-clockwise seen from outside."""
    v = _points(vertices, "vertices")
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3:
        raise ValueError(f"triangles: expected an array of shape (m, 3), got shape {t.shape}")
    if t.size and t.dtype.kind not in "iu":
        if t.dtype.kind != "f" or not np.all(np.equal(np.mod(t, 1), 0)):
            raise TypeError(f"triangles: expected integer vertex indices, got dtype {t.dtype}")
    t = t.astype(np.int64)
    if t.size and (t.min() < 0 or t.max() > 0xFFFFFFFF):
        raise ValueError("triangles: vertex indices must be in [0, 2^32)")
    return pb.Mesh(vertices=v.ravel().tolist(), triangles=t.ravel().tolist())


def mesh_to_arrays(mesh: pb.Mesh) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, triangles)``: float64 ``(n, 3)`` and int64 ``(m, 3)``."""
    v = _flat_xyz(mesh.vertices, "mesh vertices")
    t = np.array(mesh.triangles, dtype=np.int64)
    if t.size % 3:
        raise ValueError(f"mesh triangles has {t.size} indices, not a multiple of 3")
    return v, t.reshape(-1, 3)


def load_obj(source: PathLike | bytes) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a Wavefront OBJ file (a path or the file's
    bytes): ``v`` and ``f`` lines; polygons are fanned into triangles;
    ``f a/b/c`` and negative (relative) indices are understood. Units are
    the file's."""
    data = source if isinstance(source, bytes) else FsPath(source).read_bytes()
    vertices: list[list[float]] = []
    triangles: list[list[int]] = []
    for lineno, raw in enumerate(data.decode("utf-8", errors="replace").splitlines(), start=1):
        parts = raw.split("#", 1)[0].split()
        if not parts:
            continue
        if parts[0] == "v":
            if len(parts) < 4:
                raise ValueError(f"OBJ line {lineno}: a vertex needs 3 coordinates")
            vertices.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            idx = []
            for token in parts[1:]:
                i = int(token.split("/", 1)[0])
                idx.append(i - 1 if i > 0 else len(vertices) + i)
            if len(idx) < 3:
                raise ValueError(f"OBJ line {lineno}: a face needs at least 3 vertices")
            if min(idx) < 0 or max(idx) >= len(vertices):
                raise ValueError(f"OBJ line {lineno}: face index out of range")
            triangles.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    return np.array(vertices, dtype=np.float64).reshape(-1, 3), np.array(triangles, dtype=np.int64).reshape(-1, 3)


def mesh_file(path: PathLike, scale: float | None = None) -> pb.MeshFile:
    """A MeshFile with the bytes of an ``.obj`` or ``.ply`` file; ``scale``
    multiplies every coordinate on the server (for files not in metres)."""
    p = FsPath(path)
    formats = {".obj": pb.MeshFile.FORMAT_OBJ, ".ply": pb.MeshFile.FORMAT_PLY}
    fmt = formats.get(p.suffix.lower())
    if fmt is None:
        raise ValueError(f"{p}: unknown mesh format {p.suffix!r}; expected .obj or .ply")
    msg = pb.MeshFile(format=fmt, data=p.read_bytes())
    if scale is not None:
        msg.scale = float(scale)
    return msg


def stone_scan(
    points: ArrayLike,
    ground_normal: Sequence[float] = (0.0, 0.0, 1.0),
    ground_offset: float = 0.0,
    sensor_origin: Sequence[float] | None = None,
    noise_sigma: float | None = None,
) -> pb.StoneScan:
    """A StoneScan: the seen points ``(n, 3)``, the ground plane
    ``{p : normal . p = offset}`` with the normal pointing up into free
    space, and optionally where the sensor was and its range noise (m)."""
    ground = pb.Plane(normal=vec3(ground_normal), offset=float(ground_offset))
    scan = pb.StoneScan(points=point_cloud_from_array(points), ground=ground)
    if sensor_origin is not None:
        scan.sensor_origin.CopyFrom(vec3(sensor_origin))
    if noise_sigma is not None:
        scan.noise_sigma = float(noise_sigma)
    return scan


# --- small vectors ---------------------------------------------------------


def vec3(v: ArrayLike) -> pb.Vec3:
    """A Vec3 from three numbers."""
    x, y, z = (float(c) for c in _float_array(v, "vec3").reshape(3))
    return pb.Vec3(x=x, y=y, z=z)


def vec2(v: ArrayLike) -> pb.Vec2:
    """A Vec2 from two numbers."""
    x, y = (float(c) for c in _float_array(v, "vec2").reshape(2))
    return pb.Vec2(x=x, y=y)


def to_array(msg: pb.Vec2 | pb.Vec3 | pb.Quaternion) -> np.ndarray:
    """A Vec2, Vec3 or Quaternion (x, y, z, w) as a float64 array."""
    if isinstance(msg, pb.Vec2):
        return np.array([msg.x, msg.y])
    if isinstance(msg, pb.Vec3):
        return np.array([msg.x, msg.y, msg.z])
    if isinstance(msg, pb.Quaternion):
        return np.array([msg.x, msg.y, msg.z, msg.w])
    raise TypeError(f"expected Vec2, Vec3 or Quaternion, got {type(msg).__name__}")


def polygon_target(vertices: ArrayLike) -> pb.TargetArea:
    """A TargetArea polygon from vertices of shape ``(k, 2)``, metres."""
    v = _float_array(vertices, "vertices")
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"vertices: expected an array of shape (k, 2), got shape {v.shape}")
    return pb.TargetArea(polygon=pb.Polygon(vertices=[pb.Vec2(x=float(x), y=float(y)) for x, y in v]))


def cells_target(indices: ArrayLike) -> pb.TargetArea:
    """A TargetArea from cell indices ``iy * nx + ix``."""
    idx = np.asarray(indices, dtype=np.int64).ravel()
    return pb.TargetArea(cells=pb.CellSet(indices=idx.tolist()))


def pose2d(value: pb.Pose2D | ArrayLike) -> pb.Pose2D:
    """A Pose2D from ``(x, y)`` or ``(x, y, yaw)`` (m, m, rad), or the
    message itself."""
    if isinstance(value, pb.Pose2D):
        return value
    a = _float_array(value, "pose2d").ravel()
    if a.size not in (2, 3):
        raise ValueError(f"pose2d: expected (x, y) or (x, y, yaw), got {a.size} numbers")
    return pb.Pose2D(x=float(a[0]), y=float(a[1]), yaw=float(a[2]) if a.size == 3 else 0.0)


# --- rotations and poses ---------------------------------------------------


def rotation_from_quaternion(q: pb.Quaternion | ArrayLike) -> np.ndarray:
    """The 3x3 rotation matrix of a quaternion ``(x, y, z, w)``, normalised
    first. Raises ``ValueError`` for a zero or non-finite quaternion."""
    x, y, z, w = to_array(q) if isinstance(q, pb.Quaternion) else _float_array(q, "quaternion").reshape(4)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"quaternion ({x}, {y}, {z}, {w}) cannot be normalised")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _check_rotation(r: np.ndarray) -> None:
    if not np.all(np.isfinite(r)):
        raise ValueError("rotation has a NaN or infinite entry")
    err = float(np.max(np.abs(r.T @ r - np.eye(3))))
    det = float(np.linalg.det(r))
    if err > ROTATION_TOLERANCE or abs(det - 1.0) > ROTATION_TOLERANCE:
        raise ValueError(f"not a rotation: max |R^T R - I| = {err:.3g}, det R = {det:.6g}")


def quaternion_from_rotation(r: ArrayLike) -> np.ndarray:
    """The unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of a 3x3
    rotation matrix (Shepperd's method: divides by the largest of the four
    candidate denominators, so it is accurate near 180 degrees too)."""
    m = _float_array(r, "rotation")
    if m.shape != (3, 3):
        raise ValueError(f"rotation: expected shape (3, 3), got {m.shape}")
    _check_rotation(m)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    cands = [tr, m[0, 0], m[1, 1], m[2, 2]]
    k = int(np.argmax(cands))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    qa = np.array(q)
    qa /= np.linalg.norm(qa)
    return -qa if qa[3] < 0 else qa


def _homogeneous(matrix: ArrayLike) -> np.ndarray:
    t = _float_array(matrix, "matrix")
    if t.shape != (4, 4):
        raise ValueError(f"matrix: expected shape (4, 4), got {t.shape}")
    if not np.allclose(t[3], [0.0, 0.0, 0.0, 1.0], atol=ROTATION_TOLERANCE, rtol=0.0):
        raise ValueError(f"matrix: the last row must be [0, 0, 0, 1], got {t[3].tolist()}")
    if not np.all(np.isfinite(t[:3, 3])):
        raise ValueError("matrix: the translation has a NaN or infinite entry")
    return t


def pose_from_matrix(matrix: ArrayLike) -> pb.Pose:
    """A Pose from a 4x4 homogeneous matrix ``[[R, t], [0, 1]]`` (body to
    world, metres). Raises ``ValueError`` if ``R`` is not a rotation."""
    t = _homogeneous(matrix)
    x, y, z, w = quaternion_from_rotation(t[:3, :3])
    return pb.Pose(position=vec3(t[:3, 3]), orientation=pb.Quaternion(x=x, y=y, z=z, w=w))


def pose_to_matrix(pose: pb.Pose) -> np.ndarray:
    """The 4x4 homogeneous matrix of a Pose (its quaternion normalised)."""
    t = np.eye(4)
    t[:3, :3] = rotation_from_quaternion(pose.orientation)
    t[:3, 3] = to_array(pose.position)
    return t


def pose2d_to_matrix(pose: pb.Pose2D | ArrayLike) -> np.ndarray:
    """The 4x4 matrix of a planar pose: a rotation by ``yaw`` about +z and
    the translation ``(x, y, 0)``."""
    p = pose2d(pose)
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    t = np.eye(4)
    t[:2, :2] = [[c, -s], [s, c]]
    t[0, 3], t[1, 3] = p.x, p.y
    return t


def pose2d_from_matrix(matrix: ArrayLike) -> pb.Pose2D:
    """A Pose2D from a 4x4 matrix whose rotation is about +z only (its z
    translation is ignored); ``yaw`` in ``(-pi, pi]``. Raises ``ValueError``
    when the rotation tilts the z axis, which a planar pose cannot hold."""
    t = _homogeneous(matrix)
    r = t[:3, :3]
    _check_rotation(r)
    if abs(r[2, 2] - 1.0) > ROTATION_TOLERANCE:
        raise ValueError(f"matrix: the rotation tilts the z axis (R[2, 2] = {r[2, 2]:.6g}); a Pose2D turns about z only")
    return pb.Pose2D(x=float(t[0, 3]), y=float(t[1, 3]), yaw=math.atan2(r[1, 0], r[0, 0]))


# --- parameters ------------------------------------------------------------


def parameters(overrides: pb.Parameters | Mapping[str, Any] | None = None, **dotted: Any) -> pb.Parameters:
    """A Parameters message from a nested mapping
    (``{"search": {"point_stride": 0.02}}``), dotted keys
    (``{"search.point_stride": 0.02}``) or keyword arguments with ``__``
    for the dot (``search__pose_inits=1``). Unknown names raise
    ``ValueError``."""
    if isinstance(overrides, pb.Parameters):
        if dotted:
            raise TypeError("pass either a Parameters message or keyword overrides, not both")
        return overrides
    nested: dict[str, Any] = {}

    def put(key: str, value: Any) -> None:
        if isinstance(value, Mapping):
            for k, v in value.items():
                put(f"{key}.{k}", v)
            return
        *sections, leaf = key.split(".")
        node = nested
        for name in sections:
            child = node.setdefault(name, {})
            if not isinstance(child, dict):
                raise ValueError(f"parameters: {name} is a value, not a section")
            node = child
        node[leaf] = value

    for k, v in (overrides or {}).items():
        put(k, v)
    for k, v in dotted.items():
        put(k.replace("__", "."), v)
    msg = pb.Parameters()
    try:
        json_format.ParseDict(nested, msg)
    except json_format.ParseError as e:
        raise ValueError(f"parameters: {e}") from e
    return msg


__all__ = [
    "ROTATION_TOLERANCE",
    "height_map_from_array",
    "height_map_to_array",
    "height_map_coords",
    "height_map_extent",
    "point_cloud_from_array",
    "point_cloud_to_array",
    "mesh_from_arrays",
    "mesh_to_arrays",
    "load_obj",
    "mesh_file",
    "stone_scan",
    "vec2",
    "vec3",
    "to_array",
    "polygon_target",
    "cells_target",
    "pose2d",
    "rotation_from_quaternion",
    "quaternion_from_rotation",
    "pose_from_matrix",
    "pose_to_matrix",
    "pose2d_to_matrix",
    "pose2d_from_matrix",
    "parameters",
]
