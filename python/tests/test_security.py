"""Bearer tokens and TLS from Python, against the real server binary
(docs/SECURITY.md): the token goes with every call, from ``token=`` or
``$CAIRN_TOKEN``; an https:// address with the right CA is served, and
plaintext, an untrusted CA and (with mutual TLS) a missing client
certificate are not."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import cairn
import pytest
from cairn import errors
from support import CELL, START, TARGET, ServerProcess, ledge_terrain, server_binary

TOKEN = "7d0c4be1f2a94c3e7d0c4be1f2a94c3e"


def port(server: ServerProcess) -> str:
    return server.address.rsplit(":", 1)[1]


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A test CA with server and client certificates, made now by the
    workspace's cairn-test-certs binary (built beside cairn-server), and a
    second CA that signed nothing the server has."""
    d = tmp_path_factory.mktemp("pki")
    tool = server_binary().parent / "cairn-test-certs"
    if not tool.is_file():
        pytest.fail(f"{tool} is missing: build it first (cargo build --workspace --bins)")
    subprocess.run([str(tool), str(d)], check=True, capture_output=True)
    subprocess.run([str(tool), str(d), "other-", "Someone else's CA"], check=True, capture_output=True)
    return d


@pytest.fixture(scope="module")
def token_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    d = tmp_path_factory.mktemp("auth")
    tokens = d / "tokens"
    tokens.write_text(f"# the notebook's token\n{TOKEN} notebook\n")
    tokens.chmod(0o600)
    s = ServerProcess(d / "cairn.db", "--auth-tokens", str(tokens))
    yield s
    assert s.stop() == 0


def test_calls_without_the_right_token_are_unauthenticated(token_server, monkeypatch) -> None:
    monkeypatch.delenv("CAIRN_TOKEN", raising=False)
    for token in ("", "0" * 32):
        with cairn.Client(token_server.address, timeout=10, token=token) as c:
            with pytest.raises(errors.Unauthenticated, match="token"):
                c.list_sites()


def test_the_token_is_sent_and_names_what_the_client_writes(token_server, monkeypatch) -> None:
    monkeypatch.delenv("CAIRN_TOKEN", raising=False)
    with cairn.Client(token_server.address, timeout=30, token=TOKEN) as c:
        site = c.create_site("py-auth", ledge_terrain(), cell=CELL, start=START, target=TARGET)
        assert site.created_by == "notebook"
    # From the environment, as the CLI reads it.
    monkeypatch.setenv("CAIRN_TOKEN", TOKEN)
    with cairn.Client(token_server.address, timeout=10) as c:
        assert site.id in [s.id for s in c.iter_sites()]
        assert c.get_site(site.id).created_by == "notebook"


@pytest.fixture(scope="module")
def tls_server(pki: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    d = tmp_path_factory.mktemp("tls")
    s = ServerProcess(d / "cairn.db", "--tls-cert", str(pki / "server.pem"), "--tls-key", str(pki / "server.key"))
    yield s
    assert s.stop() == 0


def test_tls_serves_the_right_ca_and_refuses_plaintext_and_strangers(tls_server, pki: Path) -> None:
    with cairn.Client(f"https://localhost:{port(tls_server)}", ca_file=pki / "ca.pem", timeout=10, token="") as c:
        assert "https://" in repr(c)
        c.list_sites()
    with cairn.Client(tls_server.address, timeout=5, token="") as c:
        with pytest.raises(errors.Unavailable):
            c.list_sites()
    with cairn.Client(f"https://localhost:{port(tls_server)}", ca_file=pki / "other-ca.pem", timeout=5, token="") as c:
        with pytest.raises(errors.Unavailable):
            c.list_sites()


def test_from_env_reads_the_tls_settings(tls_server, pki: Path, monkeypatch) -> None:
    monkeypatch.setenv("CAIRN_SERVER", f"https://localhost:{port(tls_server)}")
    monkeypatch.setenv("CAIRN_TLS_CA", os.fspath(pki / "ca.pem"))
    monkeypatch.delenv("CAIRN_TOKEN", raising=False)
    with cairn.Client.from_env(timeout=10) as c:
        assert c.tls
        c.list_sites()


def test_mutual_tls_needs_a_client_certificate(pki: Path, tmp_path: Path) -> None:
    s = ServerProcess(
        tmp_path / "cairn.db",
        "--tls-cert", str(pki / "server.pem"), "--tls-key", str(pki / "server.key"), "--tls-client-ca", str(pki / "ca.pem"),
    )
    try:
        url = f"https://localhost:{port(s)}"
        with cairn.Client(url, ca_file=pki / "ca.pem", timeout=5, token="") as c:
            with pytest.raises(errors.Unavailable):
                c.list_sites()
        with cairn.Client(url, ca_file=pki / "ca.pem", client_cert=pki / "client.pem", client_key=pki / "client.key", timeout=10, token="") as c:
            c.list_sites()
        with pytest.raises(ValueError, match="client_cert and client_key go together"):
            cairn.Client(url, ca_file=pki / "ca.pem", client_cert=pki / "client.pem")
        with pytest.raises(ValueError, match="ca_file"):
            cairn.Client(url, ca_file=pki / "missing.pem")
    finally:
        assert s.stop() == 0


def test_several_replicas_are_balanced_round_robin(tmp_path: Path) -> None:
    # Two independent servers: where each site was created shows where
    # each call went.
    a, b = ServerProcess(tmp_path / "a.db"), ServerProcess(tmp_path / "b.db")
    try:
        with cairn.Client(f"{a.address},{b.address}", timeout=30, token="") as c:
            c.wait_until_ready(10.0)
            for i in range(8):
                c.create_site(f"rr-{i}", ledge_terrain(), cell=CELL, start=START, target=TARGET)
        counts = []
        for s in (a, b):
            with cairn.Client(s.address, timeout=10, token="") as one:
                counts.append(len(list(one.iter_sites())))
        assert sum(counts) == 8 and min(counts) >= 2, counts
    finally:
        assert a.stop() == 0 and b.stop() == 0
    with pytest.raises(ValueError, match="IP:port"):
        cairn.Client("localhost:1,localhost:2")
