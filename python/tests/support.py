"""Support for the tests: the real ``cairn-server`` binary on a free port
with a temporary database, and a small test site.

The binary is ``$CAIRN_SERVER_BIN`` or ``<repo>/target/debug/cairn-server``
(``cargo build --workspace --bins`` builds it). Set ``CAIRN_TEST_SERVER_LOG``
to see the server's log.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import cairn
import numpy as np
import pytest


REPO = Path(__file__).resolve().parents[2]
LISTENING = "cairn-server listening"


def server_binary() -> Path:
    """The cairn-server executable the tests run."""
    path = Path(os.environ.get("CAIRN_SERVER_BIN", REPO / "target" / "debug" / "cairn-server"))
    if not path.is_file():
        pytest.fail(f"{path} is missing: build it first (cargo build --workspace --bins) or set CAIRN_SERVER_BIN")
    return path


def stone_mesh_path() -> Path:
    """A shipped stone mesh from the repository's data/stones/."""
    return REPO / "data" / "stones" / "stone_003.obj"


class ServerProcess:
    """A running cairn-server; ``address`` is ``127.0.0.1:PORT``."""

    def __init__(self, database: Path, *extra: str, start_timeout: float = 30.0) -> None:
        env = {k: v for k, v in os.environ.items() if not k.startswith("CAIRN_")}
        self.proc = subprocess.Popen(
            [str(server_binary()), "--listen", "127.0.0.1:0", "--database", str(database), "--log-json", *extra],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env=env,
        )
        self.address = ""
        self.log: list[str] = []
        self._ready = threading.Event()
        threading.Thread(target=self._read_log, daemon=True).start()
        if not self._ready.wait(start_timeout) or not self.address:
            self.stop()
            tail = "\n".join(self.log[-20:])
            raise RuntimeError(f"cairn-server did not report its address within {start_timeout} s; log:\n{tail}")

    def _read_log(self) -> None:
        # Keep draining after the address is known, so the pipe never fills.
        assert self.proc.stderr is not None
        show = "CAIRN_TEST_SERVER_LOG" in os.environ
        for raw in self.proc.stderr:
            line = raw.decode("utf-8", errors="replace").rstrip()
            self.log.append(line)
            if show:
                print(f"[server] {line}", file=sys.stderr)
            if not self._ready.is_set():
                try:
                    fields = json.loads(line).get("fields", {})
                except (json.JSONDecodeError, AttributeError):
                    continue
                if fields.get("message") == LISTENING:
                    self.address = str(fields.get("addr", ""))
                    self._ready.set()
        self._ready.set()

    def stop(self, timeout: float = 20.0) -> int:
        """SIGTERM, then SIGKILL if the server has not exited in time;
        returns the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


CELL = 0.01
NX, NY = 64, 48
LEDGE_X = 0.34
LEDGE_HEIGHT = 0.04
# The default rover is 24 x 16 cm: the start and the target area leave room
# for its footprint on the map.
TARGET = [[0.40, 0.18], [0.48, 0.18], [0.48, 0.30], [0.40, 0.30]]
START = (0.125, 0.24, 0.0)


def ledge_terrain(height: float = LEDGE_HEIGHT) -> np.ndarray:
    """Heights of shape ``(NY, NX)`` on 1 cm cells: flat ground, and for
    x >= 0.34 m a platform ``height`` high (the target area is on it), more
    than the default rover's 2 cm step."""
    xs = np.arange(NX) * CELL
    return np.where(xs[None, :] >= LEDGE_X - 1e-9, height, 0.0) * np.ones((NY, 1))


def near_polygon(x: float, y: float, poly: list[list[float]], tol: float = CELL) -> bool:
    """``(x, y)`` lies within ``tol`` of the polygon's bounding box."""
    xs, ys = zip(*poly)
    return min(xs) - tol <= x <= max(xs) + tol and min(ys) - tol <= y <= max(ys) + tol


def stone_scale(path: Path, longest: float = 0.036) -> float:
    """The scale that makes the mesh's longest extent ``longest`` metres."""
    v, _ = cairn.convert.load_obj(path)
    return longest / float(np.max(v.max(axis=0) - v.min(axis=0)))
