"""Shared fixtures: a real engine subprocess on free loopback ports, clients, small meshes."""

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from clients.python.client import Client, RemoteError

REPO = Path(__file__).resolve().parents[1]
MESHES = REPO.parent / "shared" / "meshes"


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class EngineProcess:
    """``rigless serve`` in a subprocess; ``client()`` connects to it."""

    def __init__(self, workspace, state=None, extra=()):
        self.workspace, self.state, self.extra = Path(workspace), state, list(extra)
        self.endpoint = f"tcp://127.0.0.1:{free_port()}"
        self.events = f"tcp://127.0.0.1:{free_port()}"
        self.proc = None

    def command(self):
        cmd = [sys.executable, "-m", "clients.cli", "serve", "--endpoint", self.endpoint,
               "--events", self.events, "--workspace", str(self.workspace)] + self.extra
        return cmd + (["--state", str(self.state)] if self.state else [])

    def start(self, timeout=30.0):
        self.log = open(self.workspace / f"engine-{time.monotonic_ns()}.log", "w")
        self.proc = subprocess.Popen(self.command(), cwd=REPO, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        with self.client(timeout=0.5) as c:
            while True:
                try:
                    c.ping()
                    return self
                except RemoteError:
                    if self.proc.poll() is not None or time.monotonic() > deadline:
                        raise RuntimeError(f"engine did not start: {self.read_log()}")

    def client(self, **kw):
        return Client(self.endpoint, self.events, **{"timeout": 30.0, **kw})

    def read_log(self):
        self.log.flush()
        return Path(self.log.name).read_text()

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self):
        if self.proc is not None and self.proc.poll() is None:
            try:
                with self.client(timeout=5) as c:
                    c.shutdown()
                self.proc.wait(10)
            except (RemoteError, subprocess.TimeoutExpired):
                self.kill()
        self.log.close()


@pytest.fixture(scope="module")
def engine(tmp_path_factory):
    """One engine per test module, with an empty workspace."""
    process = EngineProcess(tmp_path_factory.mktemp("workspace")).start()
    yield process
    process.stop()


@pytest.fixture
def client(engine):
    with engine.client() as c:
        yield c


def grid(n=8, size=1.0):
    """An ``n`` x ``n`` vertex grid in the z=0 plane: ``(V (n*n,3), F (2(n-1)^2,3))``."""
    x, y = np.meshgrid(np.linspace(0, size, n), np.linspace(0, size, n))
    V = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    F = np.concatenate([np.c_[a, a + 1, a + n], np.c_[a + 1, a + n + 1, a + n]])
    return V, F


@pytest.fixture
def grid_mesh(client, request):
    """A grid uploaded as a mesh named after the test, with handles 'left' (x=0) and 'right' (x=1)."""
    name = request.node.name[:40]
    V, F = grid()
    client.upload(name, V, F)
    client.set_handle(name, "left", np.flatnonzero(V[:, 0] < 1e-9))
    client.set_handle(name, "right", np.flatnonzero(V[:, 0] > 1 - 1e-9))
    return name, V, F

