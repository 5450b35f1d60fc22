"""Test helpers: where the shared meshes live, a real engine subprocess, small meshes, DMAT files."""

import importlib.util
import os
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
SHARED_MESHES = REPO.parent / "shared" / "meshes"
SHARED_CHARACTERS = REPO.parent / "shared" / "characters"
#: FBX files read only with the optional ``fbx`` extra (pyufbx builds from source, a minute).
needs_fbx = pytest.mark.skipif(importlib.util.find_spec("ufbx") is None,
                               reason="reading FBX needs the fbx extra (pip install -e '.[fbx]')")


def free_port():
    return free_ports(1)[0]


def free_ports(count):
    """``count`` distinct free TCP ports: every socket stays bound until all are picked (one
    closed before the next is asked for may come back again: an engine's endpoint and events
    were once given the same port)."""
    sockets = [socket.socket() for _ in range(count)]
    try:
        for s in sockets:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


class EngineProcess:
    """``rigless serve`` in a subprocess; ``client()`` connects to it."""

    def __init__(self, workspace, state=None, extra=(), warm_up=False):
        """``warm_up``: let the engine load its readers and kernels at start (off in the tests,
        whose many engines would each spend a second of CPU on it)."""
        self.workspace, self.state = Path(workspace), state
        self.extra = list(extra) + ([] if warm_up else ["--no-warm-up"])
        self.pick_ports()
        self.proc = None

    def pick_ports(self):
        self.endpoint, self.events = (f"tcp://127.0.0.1:{port}" for port in free_ports(2))

    def command(self):
        cmd = [sys.executable, "-m", "clients.cli", "serve", "--endpoint", self.endpoint,
               "--events", self.events, "--workspace", str(self.workspace)] + self.extra
        return cmd + (["--state", str(self.state)] if self.state else [])

    def start(self, timeout=30.0, attempts=3):
        """Start and wait for the first pong; new ports when another process (a parallel test
        worker) took one between ``free_port`` and the engine's bind."""
        for attempt in range(attempts):
            try:
                return self._start(timeout)
            except RuntimeError as exc:
                if "cannot bind" not in str(exc) or attempt == attempts - 1:
                    raise
                self.pick_ports()

    def _start(self, timeout):
        self.log = open(self.workspace / f"engine-{time.monotonic_ns()}.log", "w")
        env = {**os.environ, "PYTHONFAULTHANDLER": "1"}   # a hung start shows every thread's stack (below)
        self.proc = subprocess.Popen(self.command(), cwd=REPO, stdout=self.log, stderr=subprocess.STDOUT, env=env)
        deadline = time.monotonic() + timeout
        with self.client(timeout=0.5) as c:
            while True:
                try:
                    c.ping()
                    return self
                except RemoteError:
                    if self.proc.poll() is None and time.monotonic() > deadline:
                        self.proc.send_signal(signal.SIGABRT)   # faulthandler writes the stacks to the log
                        self.proc.wait(10)
                    if self.proc.poll() is not None:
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



#: Grid sides of the benchmarks' large meshes, by label (``grid(side)`` has ``side**2`` vertices).
GRID_SIDES = {"43k": 208, "300k": 548, "1M": 1000, "2M": 1414}


def grid(n=8, size=1.0):
    """An ``n`` x ``n`` vertex grid in the z=0 plane: ``(V (n*n,3), F (2(n-1)^2,3))``."""
    x, y = np.meshgrid(np.linspace(0, size, n), np.linspace(0, size, n))
    V = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    F = np.concatenate([np.c_[a, a + 1, a + n], np.c_[a + 1, a + n + 1, a + n]])
    return V, F






def shared_mesh_path(name):
    """Path of ``name`` in the shared meshes; skips the test when the folder is absent."""
    path = SHARED_MESHES / name
    if not path.exists():
        pytest.skip(f"shared mesh {name} not found at {SHARED_MESHES}")
    return path


def shared_character_path(name):
    """Path of ``name`` in the shared characters; skips the test when the file is absent."""
    path = SHARED_CHARACTERS / name
    if not path.is_file():
        pytest.skip(f"shared character {name} not found at {SHARED_CHARACTERS}")
    return path


def load_dmat(path):
    """Read a libigl ASCII or binary DMAT file as a ``(rows, cols)`` float array."""
    import numpy as np

    with open(path, "rb") as f:
        header = f.readline().split()
        cols, rows = int(header[0]), int(header[1])
        if cols == 0 and rows == 0:
            cols, rows = (int(x) for x in f.readline().split())
            data = np.frombuffer(f.read(8 * rows * cols), dtype="<f8")
        else:
            data = np.array(f.read().split(), dtype=float)
    return data.reshape(cols, rows).T


def local_context(workspace, publish=lambda topic, payload: None):
    """An in-process engine context (no sockets): built-in commands, no plugins, in-memory state.

    ``ctx.call(cmd, {...})`` runs a command as the request loop would.
    """
    from engine.core.files import Workspace
    from engine.pluginhost.registry import Registry
    from engine.server.commands import builtin_commands
    from engine.server.context import Context
    from engine.server.jobs import Jobs
    from engine.server.state import State

    commands = builtin_commands()
    return Context(state=State(), jobs=Jobs(publish), workspace=Workspace(workspace), publish=publish,
                   commands=commands, plugins=Registry(commands, shipped=False, entry_points=False))


def documented_commands():
    """Command names of the tables under ``## Commands`` in ``docs/protocol.md``."""
    import re

    text = (REPO / "docs" / "protocol.md").read_text()
    section = text.split("\n## Commands", 1)[1].split("\n## ", 1)[0]
    return set(re.findall(r"^\| `([a-z_.]+)` \|", section, flags=re.M))


def apply(M, P):
    """Points ``P`` ``(k,3)`` moved by the affine ``M`` ``(4,4)``."""
    return P @ M[:3, :3].T + M[:3, 3]
