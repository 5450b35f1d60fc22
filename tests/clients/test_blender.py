"""The Blender bridge (clients/blender) against a real engine and real Blender (bpy 5.0.1 as a module).

bpy pins numpy < 2 and needs Python 3.11, so Blender runs in its own environment
(``.venv-blender``, made by ``scripts/blender-venv.sh``); the engine and these checks run here.
The bpy-free parts of the add-on (PC2, handle maths, the bundled client) are also checked in
this environment's numpy 2.
"""

import importlib.util
import json
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import REPO
BRIDGE = REPO / "clients" / "blender"
BLENDER_PYTHON = REPO / ".venv-blender" / "bin" / "python"
SESSION = BRIDGE / "tests" / "blender_session.py"


def _module(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


pc2 = _module("rigless_bridge_pc2", BRIDGE / "rigless_bridge" / "pc2.py")
rig = _module("rigless_bridge_rig", BRIDGE / "rigless_bridge" / "rig.py")
build = _module("rigless_bridge_build", BRIDGE / "build.py")


def _bpy_works():
    if not BLENDER_PYTHON.exists():
        return False
    probe = [str(BLENDER_PYTHON), "-c", "import bpy, zmq, msgpack, numpy"]
    return subprocess.run(probe, capture_output=True, timeout=120).returncode == 0


@pytest.fixture(scope="module")
def blender_python():
    """Blender's Python, installing it first if needed; skips only if bpy cannot be installed here."""
    if not _bpy_works():
        run = subprocess.run(["bash", str(REPO / "scripts" / "blender-venv.sh")], cwd=REPO,
                             capture_output=True, text=True, timeout=1800)
        if not _bpy_works():
            pytest.skip("bpy==5.0.1 (Blender as a Python module) cannot be installed on this platform, "
                        f"so the Blender bridge is not tested here: {run.stderr.strip()[-500:]}")
    return BLENDER_PYTHON


@pytest.fixture(scope="module")
def addon_zip(tmp_path_factory):
    return build.build(tmp_path_factory.mktemp("addon") / "rigless_bridge.zip")


@pytest.fixture(scope="module")
def session(engine, blender_python, addon_zip, tmp_path_factory):
    """Run the scripted Blender session once; its results (what Blender showed) as a dict."""
    work = tmp_path_factory.mktemp("blender")
    env = {**os.environ, **{f"BLENDER_USER_{k}": str(work / "user" / k.lower())
                            for k in ("RESOURCES", "SCRIPTS", "CONFIG", "DATAFILES", "EXTENSIONS")}}
    out = work / "session.npz"
    run = subprocess.run([str(blender_python), str(SESSION), engine.endpoint, str(addon_zip), str(out),
                          str(work / "cache")], cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0 and out.exists(), f"Blender session failed:\n{run.stdout[-3000:]}\n{run.stderr[-3000:]}"
    data = dict(np.load(out))
    data["log"] = json.loads(str(data["log"]))
    return data


# -- bpy-free parts, in this environment's numpy -----------------------------------------------

def test_pc2_file_has_the_documented_header_and_round_trips(tmp_path):
    frames = np.random.default_rng(0).normal(size=(5, 7, 3))
    path = pc2.write_pc2(tmp_path / "a.pc2", frames, start_frame=3, sample_rate=1)
    data = Path(path).read_bytes()
    assert data[:12] == b"POINTCACHE2\0"
    assert np.frombuffer(data[12:20], "<i4").tolist() == [1, 7]
    assert np.frombuffer(data[20:28], "<f4").tolist() == [3.0, 1.0]
    assert np.frombuffer(data[28:32], "<i4").tolist() == [5]
    assert len(data) == 32 + 5 * 7 * 3 * 4
    back, start, rate = pc2.read_pc2(path)
    assert (start, rate) == (3.0, 1.0)
    np.testing.assert_array_equal(back, frames.astype(np.float32))


def _rotation(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = math.radians(degrees)
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def _affine(R=np.eye(3), t=(0, 0, 0)):
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, t
    return M


def test_handle_transform_is_relative_to_rest_in_mesh_space_and_ignores_moving_both():
    W = _affine(_rotation((0, 0, 1), 30), (1, 2, 0.5))
    rest_world = W @ _affine(t=(0.3, 0, 1.2))
    rest = rig.rest_local(W, rest_world)
    assert np.allclose(rig.handle_transform(W, rest_world, rest), np.eye(4))
    carried = _affine(_rotation((1, 1, 0), 50), (-3, 1, 2))
    assert np.allclose(rig.handle_transform(carried @ W, carried @ rest_world, rest), np.eye(4))
    moved = W @ _affine(_rotation((0, 1, 0), 20), (0.4, -0.2, 1.25))
    M = rig.handle_transform(W, moved, rest)
    c = np.array([0.3, 0, 1.2, 1])
    assert np.allclose(M @ c, [0.4, -0.2, 1.25, 1])  # the empty's rest point goes where it is now


@pytest.mark.parametrize("degrees", [0.0, 35.0, 180.0])
def test_pose_step_arguments_rebuild_the_rigid_map(degrees):
    c = np.array([0.2, -0.1, 0.7])
    M = _affine(t=c + [0.1, 0.2, 0.3]) @ _affine(_rotation((1, 2, 3), degrees)) @ _affine(t=-c)
    rotate, translate = rig.pose_step(M, c)
    rebuilt = _affine(t=translate if translate is not None else (0, 0, 0))
    if rotate is not None:
        center = np.asarray(rotate["center"])
        rebuilt = rebuilt @ _affine(t=center) @ _affine(_rotation(rotate["axis"], rotate["angle"])) @ _affine(t=-center)
    assert np.allclose(rebuilt, M, atol=1e-9)


def test_addon_zip_bundles_the_client_and_talks_to_the_engine_without_blocking(engine, addon_zip, tmp_path):
    names = zipfile.ZipFile(addon_zip).namelist()
    assert {"rigless_bridge/__init__.py", "rigless_bridge/client.py", "rigless_bridge/codec.py"} <= set(names)
    probe = f"""
import sys, time
sys.path.insert(0, {str(addon_zip)!r})
from rigless_bridge import remote
assert remote.client.__name__ == "rigless_bridge.client", remote.client.__name__
assert "clients" not in sys.modules
channel, replies = remote.Channel({engine.endpoint!r}), []
channel.request("ping", lambda ok, r: replies.append((ok, r)))
start = time.monotonic()
assert channel.poll() == 0 or replies  # returns at once, reply or not
assert time.monotonic() - start < 0.05
while not replies and time.monotonic() - start < 10:
    channel.poll()
    time.sleep(0.01)
assert replies and replies[0][0] and replies[0][1]["pong"], replies
import numpy; print(numpy.__version__)
"""
    run = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr


def test_addon_in_a_repository_checkout_uses_clients_python(tmp_path):
    probe = f"""
import sys
sys.path.insert(0, {str(BRIDGE)!r})
from rigless_bridge import remote
assert remote.client.__name__ == "clients.python.client", remote.client.__name__
"""
    run = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr


# -- real Blender ------------------------------------------------------------------------------

def test_addon_installs_from_the_zip_and_uses_its_bundled_client(session):
    log = session["log"]
    assert log["blender"].startswith("5.0") and log["numpy"].startswith("1.")
    assert log["client_module"] == "rigless_bridge.client"
    assert "scripts" in log["addon_file"] and log["unregistered"]


def test_moving_a_handle_empty_shows_the_engines_deform_result_in_blender(session, client):
    log = session["log"]
    assert log["live_error"] is None
    assert log["live_slowest_tick"] < 0.1  # a tick never waits for the engine
    hips = {h["handle"]: h for h in client.handles("walker")}["hips"]
    c = np.asarray(hips["center"], float)
    assert np.allclose(c, log["hips_rest_location"], atol=1e-6)
    s, co = math.sin(math.radians(log["turn_deg"])), math.cos(math.radians(log["turn_deg"]))
    R = np.array([[co, 0, s], [0, 1, 0], [-s, 0, co]])
    M = _affine(t=c + log["move"]) @ _affine(R) @ _affine(t=-c)
    expected = client.deform("walker", {"hips": M})
    assert np.abs(session["deformed"] - session["rest"]).max() > 0.05
    np.testing.assert_allclose(session["deformed"], expected, atol=2e-5)
    V, _ = client.get("walker", deformed=False)
    np.testing.assert_allclose(session["rest"], V, atol=1e-6)


def test_drag_to_a_halfway_empty_blends_about_half_of_the_stored_pose(session):
    drag = session["log"]["drag"]
    assert drag["runner_error"] is None
    assert 0.3 < drag["weights"]["lean"] < 0.7
    between = np.abs(session["dragged"] - session["rest"]).max()
    assert 0.01 < between < np.abs(session["deformed"] - session["rest"]).max()
    np.testing.assert_allclose(session["restored"], session["rest"], atol=1e-7)


def test_baked_walk_plays_back_in_blender_frame_by_frame(session, client):
    log = session["log"]
    assert log["bake_state"] == "done", log["bake_error"]
    assert log["modifier"]["type"] == "MESH_CACHE" and log["modifier"]["cache_format"] == "PC2"
    result = client.job_result(log["job"])
    frames = np.asarray(result["vertices"])
    assert result["frames"] == len(frames) == len(session["played"])
    assert log["frame_range"] == [1, len(frames)]
    np.testing.assert_allclose(session["played"], frames, atol=1e-6)
    assert np.abs(frames[-1] - frames[0]).max() > 0.1  # it walked
    cached, start, rate = pc2.read_pc2(log["pc2_path"])
    np.testing.assert_array_equal(cached, frames.astype(np.float32))
    assert (start, rate) == (1.0, 1.0)
