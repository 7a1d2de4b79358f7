"""The status-code-to-exception mapping: each code the server can be made
to answer for real, and the whole table directly."""

from __future__ import annotations

import socket

import cairn
import grpc
import numpy as np
import pytest
from cairn import errors
from support import CELL, START, TARGET, ServerProcess, ledge_terrain


def test_invalid_argument_names_the_field(client) -> None:
    heights = ledge_terrain()
    heights.flat[5] = np.nan
    with pytest.raises(errors.InvalidArgument) as exc:
        client.create_site("nan", heights, cell=CELL, start=START, target=TARGET)
    e = exc.value
    assert e.code == grpc.StatusCode.INVALID_ARGUMENT and e.method == "CreateSite"
    assert str(e).startswith("height_map.heights[5]: ") and "NaN" in str(e)
    assert e.field == "height_map.heights[5]"
    assert isinstance(e, cairn.CairnError)


def test_a_start_the_robot_cannot_stand_at_is_invalid(client) -> None:
    # The default rover is 24 cm long: 3 cm from the edge its footprint
    # leaves the map.
    with pytest.raises(errors.InvalidArgument) as exc:
        client.create_site("edge", ledge_terrain(), cell=CELL, start=(0.03, 0.24), target=TARGET)
    assert exc.value.field == "start" and "cannot stand" in str(exc.value) and "leaves the map" in str(exc.value), str(exc.value)


def test_not_found_for_an_unknown_id(client) -> None:
    with pytest.raises(errors.NotFound) as exc:
        client.get_site("no-such-site")
    assert "no-such-site" in exc.value.message and exc.value.code == grpc.StatusCode.NOT_FOUND
    with pytest.raises(errors.NotFound):
        client.get_stone("no-such-stone")


def test_failed_precondition_for_a_stale_version(client, make_site) -> None:
    site = make_site("stale")
    client.update_structure(site.id, ledge_terrain(height=0.03))
    with pytest.raises(errors.FailedPrecondition) as exc:
        client.update_structure(site.id, ledge_terrain(), expected_version=1)
    assert exc.value.code == grpc.StatusCode.FAILED_PRECONDITION and exc.value.message


def test_resource_exhausted_over_the_message_limit(tmp_path) -> None:
    small = ServerProcess(tmp_path / "small.db", "--max-message-bytes", "100000")
    try:
        with cairn.Client(small.address, timeout=30) as c:
            big = np.zeros((200, 200))  # 320 kB of heights
            with pytest.raises(errors.ResourceExhausted) as exc:
                c.create_site("big", big, cell=CELL, start=START, target=TARGET)
            assert exc.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED and exc.value.message
            assert c.list_sites().sites == []
    finally:
        assert small.stop() == 0, "the server did not shut down cleanly on SIGTERM"


def test_deadline_exceeded_against_a_peer_that_never_answers() -> None:
    # A tiny timeout on the real server is not reliable (a ListSites can
    # answer within a millisecond), and no Cairn RPC is reliably slow yet.
    # So the peer is a socket that accepts connections and never speaks
    # HTTP/2: a call that waits for the channel to be ready runs out its
    # deadline for real. The mapping of the server's own DEADLINE_EXCEEDED
    # is tested directly below.
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        port = silent.getsockname()[1]
        with cairn.Client(f"127.0.0.1:{port}", timeout=0.3, wait_for_ready=True) as c:
            with pytest.raises(errors.DeadlineExceeded) as exc:
                c.list_sites()
            assert exc.value.code == grpc.StatusCode.DEADLINE_EXCEEDED and exc.value.method == "ListSites"
            # A call's own timeout overrides the client's default.
            with pytest.raises(errors.DeadlineExceeded):
                c.get_site("x", timeout=0.1)


def test_unavailable_when_no_server_listens() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with cairn.Client(f"127.0.0.1:{port}", timeout=5) as c:
        with pytest.raises(errors.Unavailable):
            c.list_sites()
        with pytest.raises(errors.Unavailable, match="within"):
            c.wait_until_ready(0.2)


class FakeRpcError(grpc.RpcError):
    """What a stub raises: an RpcError that is also a Call."""

    def __init__(self, code: grpc.StatusCode, details: str) -> None:
        super().__init__(details)
        self._code, self._details = code, details

    def code(self) -> grpc.StatusCode:
        return self._code

    def details(self) -> str:
        return self._details


EXPECTED = {
    grpc.StatusCode.INVALID_ARGUMENT: errors.InvalidArgument,
    grpc.StatusCode.NOT_FOUND: errors.NotFound,
    grpc.StatusCode.ALREADY_EXISTS: errors.AlreadyExists,
    grpc.StatusCode.FAILED_PRECONDITION: errors.FailedPrecondition,
    grpc.StatusCode.RESOURCE_EXHAUSTED: errors.ResourceExhausted,
    grpc.StatusCode.DEADLINE_EXCEEDED: errors.DeadlineExceeded,
    grpc.StatusCode.CANCELLED: errors.Cancelled,
    grpc.StatusCode.UNIMPLEMENTED: errors.Unimplemented,
    grpc.StatusCode.UNAVAILABLE: errors.Unavailable,
    grpc.StatusCode.UNAUTHENTICATED: errors.Unauthenticated,
    grpc.StatusCode.INTERNAL: errors.Internal,
}


@pytest.mark.parametrize("code", [c for c in grpc.StatusCode if c != grpc.StatusCode.OK], ids=lambda c: c.name)
def test_every_status_code_maps_and_keeps_the_message(code) -> None:
    e = errors.from_rpc_error(FakeRpcError(code, f"msg for {code.name}"), "GetSite")
    assert type(e) is EXPECTED.get(code, errors.CairnError)
    assert isinstance(e, errors.CairnError)
    assert e.code == code and e.method == "GetSite"
    assert str(e) == e.message == f"msg for {code.name}"
    assert code.name in repr(e) and "GetSite" in repr(e)


def test_invalid_argument_field_is_none_without_a_field_path() -> None:
    assert errors.from_status(grpc.StatusCode.INVALID_ARGUMENT, "robot.arm.max_reach: must exceed").field == "robot.arm.max_reach"
    assert errors.from_status(grpc.StatusCode.INVALID_ARGUMENT, "something went wrong").field is None
    assert errors.from_status(grpc.StatusCode.INVALID_ARGUMENT, "two words: no field").field is None


def test_an_rpc_error_without_a_status_is_unknown() -> None:
    e = errors.from_rpc_error(grpc.RpcError("bare"))
    assert type(e) is errors.CairnError and e.code == grpc.StatusCode.UNKNOWN and str(e) == "bare"
