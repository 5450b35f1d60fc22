"""Workspace confinement, loopback-only binds, CURVE for non-loopback engines."""

import os
import socket
import subprocess
import time

import pytest

from clients.python.client import Client, RemoteError
from tests.helpers import REPO, EngineProcess, free_port, grid, shared_mesh_path
from engine.core.files import Workspace
from engine.errors import SecurityError
from engine.server.security import generate_keys, is_loopback


def test_workspace_refuses_dotdot_absolute_and_symlink_escapes(tmp_path):
    root = tmp_path / "ws"
    (root / "sub").mkdir(parents=True)
    (tmp_path / "secret.obj").write_text("")
    os.symlink(tmp_path / "secret.obj", root / "link.obj")
    os.symlink(tmp_path, root / "dirlink")
    ws = Workspace(root)
    assert ws.resolve("sub/../a.obj") == root.resolve() / "a.obj"
    assert ws.resolve(str(root / "sub" / "b.obj")) == root.resolve() / "sub" / "b.obj"
    for bad in ("../secret.obj", "sub/../../secret.obj", str(tmp_path / "secret.obj"), "/etc/passwd",
                "link.obj", "dirlink/secret.obj"):
        with pytest.raises(SecurityError) as info:
            ws.resolve(bad)
        assert info.value.code == "path_outside_workspace"


def test_engine_refuses_paths_outside_its_workspace(engine, client):
    outside = engine.workspace.parent / "outside.obj"
    outside.write_bytes(shared_mesh_path("arm.obj").read_bytes())
    os.symlink(outside, engine.workspace / "escape.obj")
    for path in ("../outside.obj", str(outside), "escape.obj"):
        with pytest.raises(RemoteError) as info:
            client.load("x", path)
        assert info.value.code == "path_outside_workspace"
    V, F = grid(3)
    client.upload("g", V, F)
    for path in ("../scene.json", "/tmp/scene.json"):
        with pytest.raises(RemoteError) as info:
            client.save_scene(path)
        assert info.value.code == "path_outside_workspace"
    assert not (engine.workspace.parent / "scene.json").exists()


def test_loopback_detection():
    assert all(map(is_loopback, ["tcp://127.0.0.1:1", "tcp://localhost:1", "tcp://[::1]:1", "ipc:///tmp/x"]))
    assert not any(map(is_loopback, ["tcp://0.0.0.0:1", "tcp://*:1", "tcp://10.1.2.3:1", "tcp://eth0:1"]))


def serve_until_exit(workspace, endpoint):
    """``rigless serve`` on ``endpoint``, expected to refuse and exit: its completed process."""
    engine = EngineProcess(workspace)
    engine.endpoint = endpoint
    return subprocess.run(engine.command(), cwd=REPO, capture_output=True, text=True, timeout=30)


def test_non_loopback_bind_without_keys_refuses_to_start(tmp_path):
    run = serve_until_exit(tmp_path, f"tcp://0.0.0.0:{free_port()}")
    assert run.returncode == 2
    assert "refusing to bind" in run.stderr and "CURVE" in run.stderr


def test_a_port_already_taken_is_a_clear_error_at_once(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = "tcp://127.0.0.1:%d" % taken.getsockname()[1]
        start = time.monotonic()
        run = serve_until_exit(tmp_path, endpoint)
    assert run.returncode == 2 and time.monotonic() - start < 8
    assert f"cannot bind {endpoint}" in run.stderr and "Address already in use" in run.stderr
    assert "Traceback" not in run.stderr


def test_curve_engine_admits_only_known_client_keys(tmp_path):
    keys = generate_keys(tmp_path / "keys")
    port = free_port()
    engine = EngineProcess(tmp_path, extra=["--curve-secret", str(keys["server_secret"]),
                                            "--curve-clients", keys["clients_dir"]])
    engine.endpoint = f"tcp://0.0.0.0:{port}"
    engine.client = lambda **kw: Client(f"tcp://127.0.0.1:{port}", engine.events,
                                        curve={"server_public": keys["server_public"],
                                               "client_secret": keys["client_secret"]}, **{"timeout": 30, **kw})
    engine.start()
    try:
        with engine.client() as c:
            assert c.ping()["pong"]
        stranger = generate_keys(tmp_path / "other")
        with Client(f"tcp://127.0.0.1:{port}", engine.events, timeout=0.5,   # refused: never answered
                    curve={"server_public": keys["server_public"],
                           "client_secret": stranger["client_secret"]}) as c:
            with pytest.raises(RemoteError) as info:
                c.ping()
            assert info.value.code == "timeout"
            start = time.monotonic()   # refused, its connection may be gone: the send times out too
            with pytest.raises(RemoteError) as info:
                c.ping()
            assert info.value.code == "timeout" and time.monotonic() - start < 3
        with Client(f"tcp://127.0.0.1:{port}", engine.events, timeout=0.5) as c:
            with pytest.raises(RemoteError):
                c.ping()
    finally:
        engine.stop()


def test_vertex_limit_is_a_coded_error(tmp_path):
    engine = EngineProcess(tmp_path, extra=["--max-vertices", "10", "--max-message", "4096"]).start()
    try:
        with engine.client() as c:
            V, F = grid(4)
            with pytest.raises(RemoteError) as info:
                c.upload("big", V, F)
            assert info.value.code == "too_many_vertices"
            with pytest.raises(RemoteError) as info:
                c.call("ping", padding=b"x" * 6000)
            assert info.value.code == "message_too_large"
        with engine.client(timeout=1) as c:
            with pytest.raises(RemoteError):
                c.call("ping", padding=b"x" * 20000)  # beyond MAXMSGSIZE: ZeroMQ drops the peer
        with engine.client() as c:
            assert c.ping()["pong"]
    finally:
        engine.stop()
