"""The generated stubs: made from this repository's proto/ and complete."""

from __future__ import annotations

import importlib.util

from cairn import pb
from support import REPO


def load_build_stubs():
    spec = importlib.util.spec_from_file_location("build_stubs", REPO / "python" / "build_stubs.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_stubs_match_the_proto_files() -> None:
    # The stubs in use record the digest of the protos they came from; a
    # proto change without a rebuild fails here.
    build_stubs = load_build_stubs()
    assert pb.PROTO_SHA256 == build_stubs.proto_digest(REPO / "proto")


def test_stubs_export_every_message() -> None:
    # cairn.pb re-exports every message and enum the protos define.
    from cairn.v1 import (
        geometry_pb2,
        mars_pb2,
        params_pb2,
        placement_pb2,
        plan_pb2,
        robot_pb2,
        site_pb2,
        stone_pb2,
    )

    for mod in (geometry_pb2, mars_pb2, params_pb2, placement_pb2, plan_pb2, robot_pb2, site_pb2, stone_pb2):
        names = list(mod.DESCRIPTOR.message_types_by_name) + list(mod.DESCRIPTOR.enum_types_by_name)
        for name in names:
            assert getattr(pb, name) is getattr(mod, name), f"cairn.pb lacks {name}"
