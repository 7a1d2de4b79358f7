"""Fixtures: one real ``cairn-server`` for the session (see support.py), a
client for it, and a factory of small sites."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import cairn
import numpy as np
import pytest
from cairn import pb
from support import CELL, START, TARGET, ServerProcess, ledge_terrain


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """One server for the whole session, over a temporary database."""
    s = ServerProcess(tmp_path_factory.mktemp("server") / "cairn.db")
    yield s
    assert s.stop() == 0, "cairn-server did not shut down cleanly on SIGTERM"


@pytest.fixture(scope="session")
def client(server: ServerProcess) -> Iterator[cairn.Client]:
    with cairn.Client(server.address, timeout=120.0) as c:
        c.wait_until_ready(10.0)
        yield c


def _site_factory(client: cairn.Client) -> Callable[..., pb.Site]:
    def make(name: str = "py-test", heights: np.ndarray | None = None, **kw: Any) -> pb.Site:
        terrain = ledge_terrain() if heights is None else heights
        return client.create_site(name, terrain, cell=CELL, start=START, target=TARGET, **kw)

    return make


@pytest.fixture
def make_site(client: cairn.Client) -> Callable[..., pb.Site]:
    """Creates a 64 x 48 site (the ledge terrain unless given heights)."""
    return _site_factory(client)


@pytest.fixture(scope="module")
def make_site_module(client: cairn.Client) -> Callable[..., pb.Site]:
    """``make_site`` for module-scoped fixtures."""
    return _site_factory(client)


