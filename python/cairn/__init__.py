"""Cairn's Python client: generated gRPC stubs of the ``cairn.v1`` API,
numpy helpers, and a typed :class:`Client`.

- :mod:`cairn.pb`: every message and enum (``pb.HeightMap``, ...).
- :mod:`cairn.convert`: numpy arrays to and from height maps, point clouds,
  meshes; poses to and from 4x4 matrices; parameter overrides from dicts.
- :mod:`cairn.errors`: one exception class per gRPC status code.
- :class:`cairn.Client`: one method per RPC, with deadlines.

The stubs (``cairn.v1``) are generated from the repository's ``proto/`` when
the package is built, so they match the server they were built with.
"""

from cairn import convert, errors, pb
from cairn.client import DEFAULT_ADDRESS, DEFAULT_MAX_MESSAGE_BYTES, Client
from cairn.convert import (
    height_map_from_array,
    height_map_to_array,
    mesh_from_arrays,
    mesh_to_arrays,
    parameters,
    point_cloud_from_array,
    point_cloud_to_array,
    pose_from_matrix,
    pose_to_matrix,
)
from cairn.errors import CairnError

__version__ = "0.1.0"

__all__ = [
    "Client",
    "CairnError",
    "DEFAULT_ADDRESS",
    "DEFAULT_MAX_MESSAGE_BYTES",
    "convert",
    "errors",
    "pb",
    "height_map_from_array",
    "height_map_to_array",
    "mesh_from_arrays",
    "mesh_to_arrays",
    "parameters",
    "point_cloud_from_array",
    "point_cloud_to_array",
    "pose_from_matrix",
    "pose_to_matrix",
    "__version__",
]
