"""The Blender bridge (clients/blender) against a real engine and real Blender (bpy 5.0.1 as a module).

bpy pins numpy < 2 and needs Python 3.11, so Blender runs in its own environment
(``.venv-blender``, made by ``scripts/blender-venv.sh``; like a real Blender it has no pyzmq or
msgpack, so the extension must bring them). One scripted session
(``clients/blender/tests/blender_session.py``) installs the built extension and goes through the
bridge (a two-legged sheet, then a rigged humanoid, a lost second engine); the tests below
check what it saw against the engine. The bpy-free parts of the add-on (PC2, handle maths,
handle groups, walk figures, timeouts, clip takes, the build) are checked in this environment.
"""

import importlib.util
import json
import math
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import REPO, EngineProcess

BRIDGE = REPO / "clients" / "blender"
ADDON = BRIDGE / "rigless_bridge"
BLENDER_PYTHON = REPO / ".venv-blender" / "bin" / "python"
SESSION = BRIDGE / "tests" / "blender_session.py"
VALIDATE = "bpy/5.0/scripts/addons_core/bl_pkg/cli/blender_ext.py"


def _module(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


pc2 = _module("rigless_bridge_pc2", ADDON / "pc2.py")
rig = _module("rigless_bridge_rig", ADDON / "rig.py")
groups = _module("rigless_bridge_groups", ADDON / "groups.py")
health = _module("rigless_bridge_health", ADDON / "health.py")
clips = _module("rigless_bridge_clips", ADDON / "clips.py")
figures = _module("rigless_bridge_figures", ADDON / "figures.py")
build = _module("rigless_bridge_build", BRIDGE / "build.py")


def _bpy_works():
    if not BLENDER_PYTHON.exists():
        return False
    probe = [str(BLENDER_PYTHON), "-c", "import bpy, numpy"]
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
    """The built extension (its wheels from the cache in out/wheels, downloaded once)."""
    try:
        return build.build(tmp_path_factory.mktemp("addon") / "rigless_bridge.zip")
    except build.WheelsUnavailable as exc:
        pytest.skip(f"the extension bundles pyzmq and msgpack wheels and the package index is unreachable: {exc}")


def _write_obj(path, V, F):
    path.write_text("o biped\n" + "".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in V)
                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
    return path


@pytest.fixture(scope="module")
def session(engine, blender_python, addon_zip, tmp_path_factory):
    """Run the scripted Blender session once; its results (what Blender showed) as a dict.

    It gets a Y-up OBJ of the generated biped, a BVH clip in the engine's workspace and the
    command of a second engine, which it starts and kills itself.
    """
    from engine.core.rigging.characters import biped
    from tests.core.motion.test_clips import write_bvh

    work = tmp_path_factory.mktemp("blender")
    env = {**os.environ, **{f"BLENDER_USER_{k}": str(work / "user" / k.lower())
                            for k in ("RESOURCES", "SCRIPTS", "CONFIG", "DATAFILES", "EXTENSIONS")}}
    out = work / "session.npz"
    mesh = biped().mesh
    frames = [{"LeftLeg": (60.0 * f / 12, 0.0, 0.0), "root": (0.0, 0.95, 0.02 * f)} for f in range(13)]
    write_bvh(engine.workspace / "bend.bvh", frames)
    second = EngineProcess(tmp_path_factory.mktemp("workspace2"))  # started and killed by the session
    config = {"biped": str(_write_obj(work / "biped.obj", mesh.vertices, mesh.faces)),
              "clip": str(engine.workspace / "bend.bvh"),
              "workspace": str(engine.workspace), "repo": str(REPO),
              "engine2": {"command": second.command(), "endpoint": second.endpoint, "workspace": str(second.workspace)}}
    (work / "config.json").write_text(json.dumps(config))
    run = subprocess.run([str(blender_python), str(SESSION), engine.endpoint, str(addon_zip), str(out), str(work),
                          str(work / "config.json")], cwd=work, env=env, capture_output=True, text=True, timeout=600)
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


def test_world_walk_axes_of_a_y_up_import_are_its_own_y_up_and_z_forward():
    y_up_import = _affine(_rotation((1, 0, 0), 90), (1, 2, 0.5))  # what Blender's OBJ importer makes
    axes = rig.object_walk_axes(y_up_import, (0, 0, 1), (0, -1, 0), 0.3)
    assert np.allclose(axes["up"], (0, 1, 0)) and np.allclose(axes["direction"], (0, 0, 1))
    assert axes["step_length"] == pytest.approx(0.3)
    scaled = _affine(np.diag([2.0, 2.0, 2.0]) @ _rotation((0, 0, 1), 90))
    axes = rig.object_walk_axes(scaled, (0, 0, 5), (1, 0, 0), 0.3)
    assert np.allclose(axes["direction"], (0, -1, 0)) and axes["step_length"] == pytest.approx(0.15)
    with pytest.raises(ValueError):
        rig.object_walk_axes(np.eye(4), (0, 0, 0), (0, -1, 0), 0.3)


def test_handle_groups_are_picked_by_name_or_pattern_and_empty_ones_are_reported():
    counts = {"h_hand": 12, "h_foot": 9, "mask": 40, "h_spare": 0}
    assert groups.pick_handles(counts) == (["h_hand", "h_foot", "mask"], ["h_spare"])
    assert groups.pick_handles(counts, "h_*") == (["h_hand", "h_foot"], ["h_spare"])
    assert groups.pick_handles(counts, " mask , h_foot") == (["h_foot", "mask"], [])
    with pytest.raises(ValueError, match="no vertex group matches 'h_fot'"):
        groups.pick_handles(counts, "h_hand, h_fot")


def test_walk_figures_show_whichever_quality_figures_the_result_holds():
    assert figures.walk_figures({"frames": 3, "max_foot_error": 0.1, "knee_flexion": None, "loop_error": None,
                                 "strained": False, "warning": None}) == {}
    found = figures.walk_figures({"frames": 3, "max_foot_slide": 0.000412, "max_strain": 0.0312,
                                  "knee_flexion": 41.26, "max_folded_faces": 0, "loop_error": 0.0, "warning": None})
    assert list(found) == ["max_strain", "max_foot_slide", "knee_flexion", "max_folded_faces", "loop_error"]
    assert figures.describe(found) == ("max strain 0.0312, max foot slide 0.000412, knee flexion 41.3, "
                                       "max folded faces 0, loop error 0")
    strained = figures.walk_figures({"max_strain": 0.82, "strained": True, "warning": "strained: up to 82%"})
    assert figures.describe(strained) == "max strain 0.82, STRAINED: UP TO 82%"
    assert figures.describe({"knee_flexion": {"left": 41.26, "right": 39.9}}) == "knee flexion (left 41.3, right 39.9)"
    assert figures.describe({"knee_flexion": np.linspace(10, 50, 30)}) == "knee flexion 10..50"


def test_upload_timeout_grows_with_the_mesh_and_messages_tell_a_slow_engine_from_a_missing_one():
    assert health.upload_timeout(5.0, 0, 0) == 5.0
    assert health.upload_timeout(5.0, 1_000_000, 2_000_000) > 8.4 + 5.0  # the artist's 1M vertices took 8.4 s
    assert health.rig_timeout(5.0, 5500) > 5.0 + 0.6
    missing = health.timeout_message("mesh.upload", "tcp://e:1", 5.0, None)
    assert "no engine answers at tcp://e:1" in missing and "is the engine running" in missing
    busy = {"engine": {"requests": "busy", "busy_seconds": 6.2}}
    slow = health.timeout_message("mesh.upload", "tcp://e:1", 5.0, busy)
    assert "running but slow" in slow and "busy for 6.2 s" in slow and "is the engine running" not in slow
    stuck = health.timeout_message("deform", "tcp://e:1", 5.0, {"error": {"message": "the request loop is dead"}})
    assert "running but stuck" in stuck and "restart the engine" in stuck
    assert "went away" in health.lost_message("tcp://e:1", 1.5)
    assert "is stuck (the request loop is dead); restart it" in health.stuck_message("tcp://e:1",
                                                                                    "the request loop is dead")


def test_clips_list_their_takes_and_must_lie_in_the_engines_workspace(tmp_path):
    (tmp_path / "walk.bvh").write_text("HIERARCHY\n")
    assert clips.takes(str(tmp_path / "walk.bvh")) == ["walk"]
    document = json.dumps({"asset": {"version": "2.0"}, "animations": [{"name": "Idle"}, {}, {"name": "Run"}]}).encode()
    document += b" " * (-len(document) % 4)
    (tmp_path / "a.glb").write_bytes(b"glTF" + np.array([2, 20 + len(document), len(document)], "<u4").tobytes()
                                     + b"JSON" + document)
    assert clips.takes(str(tmp_path / "a.glb")) == ["Idle", "Run"]
    (tmp_path / "a.gltf").write_bytes(document)
    assert clips.takes(str(tmp_path / "a.gltf")) == ["Idle", "Run"]
    assert clips.takes(str(tmp_path / "none.bvh")) == [] and clips.takes(str(tmp_path / "a.txt")) == []
    assert clips.engine_path(str(tmp_path / "w" / "walk.bvh"), str(tmp_path)) == "w/walk.bvh"
    assert clips.engine_path(str(tmp_path / "walk.bvh")) == str(tmp_path / "walk.bvh")
    with pytest.raises(ValueError, match="outside the engine's workspace"):
        clips.engine_path(str(tmp_path / "walk.bvh"), str(tmp_path / "w"))
    with pytest.raises(ValueError, match="not a motion clip"):
        clips.engine_path(str(tmp_path / "walk.fbx"))


def test_held_poses_and_lengths_of_a_walk_in_the_mesh_objects_units():
    assert rig.parse_hold("lean=0.5, lift ,") == {"lean": 0.5, "lift": 1.0}
    assert rig.parse_hold("") == {}
    with pytest.raises(ValueError, match="must be a number"):
        rig.parse_hold("lean=much")
    scaled = _affine(np.diag([2.0, 2.0, 4.0]))
    assert rig.object_length(scaled, (0, 0, 1), 0.4) == pytest.approx(0.1)
    assert np.allclose(rig.to_object(_affine(t=(1, 2, 3)), [[1, 2, 3], [2, 2, 3]]), [[0, 0, 0], [1, 0, 0]])


def test_extension_zip_is_a_blender_extension_with_wheels_and_no_run_time_installs(addon_zip, blender_python):
    z = zipfile.ZipFile(addon_zip)
    names = set(z.namelist())
    manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
    assert manifest["id"] == "rigless_bridge" and manifest["type"] == "add-on"
    assert manifest["blender_version_min"] == "4.2.0" and "network" in manifest["permissions"]
    wheels = [w.removeprefix("./") for w in manifest["wheels"]]
    assert wheels and set(wheels) <= names
    for package in ("pyzmq", "msgpack"):
        assert any(w.startswith(f"wheels/{package}-") and "manylinux" in w and "x86_64" in w for w in wheels)
    assert "linux-x64" in manifest["platforms"] and set(manifest["platforms"]) <= set(build.PLATFORMS.values())
    assert {"__init__.py", "client.py", "codec.py", "wire.py", "errors.py"} <= names
    sources = {n: z.read(n).decode() for n in names if n.endswith(".py")}
    assert "bl_info" not in sources["__init__.py"]
    for name, source in sources.items():
        for barred in ("sys.path", "ensurepip", "pip install", "subprocess"):
            assert barred not in source, f"{name} uses {barred}"
    validator = next((BLENDER_PYTHON.parent.parent / "lib").glob(f"python3*/site-packages/{VALIDATE}"))
    run = subprocess.run([str(blender_python), str(validator), "validate", str(addon_zip)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr  # Blender's own (strict) manifest check


def _offline_pip(monkeypatch, find_links=None):
    """Make ``pip download`` see no configured index: only ``find_links`` (or an unreachable index)."""
    for key in [k for k in os.environ if k.startswith("PIP_")]:
        monkeypatch.delenv(key)
    monkeypatch.setenv("PIP_CONFIG_FILE", os.devnull)
    monkeypatch.setenv("PIP_RETRIES", "0")
    monkeypatch.setenv("PIP_TIMEOUT", "2")
    if find_links is None:
        monkeypatch.setenv("PIP_INDEX_URL", "http://127.0.0.1:9/simple")
    else:
        monkeypatch.setenv("PIP_NO_INDEX", "1")
        monkeypatch.setenv("PIP_FIND_LINKS", str(find_links))


def test_build_fails_with_a_clear_message_when_the_package_index_is_unreachable(tmp_path, monkeypatch):
    _offline_pip(monkeypatch)
    with pytest.raises(build.WheelsUnavailable, match="package index is unreachable"):
        build.fetch_wheels(tmp_path / "cache")
    assert not list((tmp_path / "cache").glob("*/*.whl"))  # nothing half-downloaded is cached
    run = subprocess.run([sys.executable, str(BRIDGE / "build.py"), "--out", str(tmp_path / "x.zip"),
                          "--wheels", str(tmp_path / "cache")], capture_output=True, text=True, timeout=120)
    assert run.returncode != 0 and "package index is unreachable" in run.stderr and not (tmp_path / "x.zip").exists()


def test_build_bundles_the_platforms_the_index_serves_and_leaves_the_others_out(addon_zip, tmp_path, monkeypatch,
                                                                               capsys):
    linux = build.WHEEL_CACHE / "manylinux_2_28_x86_64"
    _offline_pip(monkeypatch, find_links=linux)  # an "index" with the linux wheels only
    two = ("manylinux_2_28_x86_64", "win_amd64")  # two platforms are enough, and quicker
    monkeypatch.setattr(build, "PLATFORMS", {tag: build.PLATFORMS[tag] for tag in two})
    found = build.fetch_wheels(tmp_path / "cache")
    assert list(found) == ["manylinux_2_28_x86_64"]
    assert "windows-x64 is left out" in capsys.readouterr().err
    assert build.manifest([w.name for w in found["manylinux_2_28_x86_64"]], ["linux-x64"]).count(".whl") == 2


def test_addon_zip_bundles_the_client_and_talks_to_the_engine_without_blocking(engine, addon_zip, tmp_path):
    zipfile.ZipFile(addon_zip).extractall(tmp_path / "rigless_bridge")
    probe = f"""
import sys, time
sys.path.insert(0, {str(tmp_path)!r})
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
"""
    run = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr


def test_addon_in_a_repository_checkout_uses_clients_python(tmp_path):
    probe = f"""
import sys
sys.path[:0] = [{str(BRIDGE)!r}, {str(REPO)!r}]
from rigless_bridge import remote
assert remote.client.__name__ == "clients.python.client", remote.client.__name__
"""
    run = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr


# -- real Blender ------------------------------------------------------------------------------

def test_extension_installs_from_the_zip_and_imports_its_bundled_wheels(session):
    log = session["log"]
    assert log["install"] == ["FINISHED"]
    assert log["blender"].startswith("5.0") and log["numpy"].startswith("1.")
    assert log["client_module"] == "bl_ext.user_default.rigless_bridge.client"
    local = Path(log["extensions_dir"]) / ".local"
    for module in ("zmq_file", "msgpack_file"):
        assert Path(log[module]).is_relative_to(local), log[module]  # Blender installed the bundled wheel
    assert log["unregistered"] == {"panel": False, "scene": False, "object": False, "menus": [], "save_handlers": []}


def test_preferences_hold_the_connection_and_menus_offer_every_operator(session):
    log = session["log"]
    assert {"endpoint", "server_key", "client_key", "timeout"} <= set(log["preferences"])
    assert not {"endpoint", "server_key", "client_key"} & set(log["scene_settings"])
    assert log["menus"] == ["VIEW3D_MT_object", "VIEW3D_MT_object_context_menu"]
    operators = set(log["bl_options"])
    assert operators - {"rigless.connect"} <= set(log["drawn_connected"])
    assert {"rigless.connect"} == set(log["drawn_disconnected"])


def test_every_operator_that_changes_the_scene_is_undone_and_redone_in_blender(session):
    log = session["log"]
    for idname, options in log["bl_options"].items():
        expected = ["REGISTER"] if idname in ("rigless.connect", "rigless.disconnect") else ["REGISTER", "UNDO"]
        assert options == expected, idname
    assert set(log["undo"]) == {"add_empties", "send_mesh", "live_start", "live_stop", "store_pose", "restore_rest",
                                "bake_walk", "bake_timeline:HANDLES", "bake_timeline:POSES", "rig_humanoid",
                                "rig_accept", "bake_retarget"}
    for name, result in log["undo"].items():
        # the retarget re-bakes the walk's Mesh Cache into the same file: the scene reads the same
        changed = name != "bake_retarget"
        assert result == {"changed": changed, "undone": True, "redone": True}, name


def test_moving_a_handle_empty_shows_the_engines_deform_result_in_blender(session, client):
    log = session["log"]
    assert log["live_error"] is None and log["live_quiet"]
    assert log["live_slowest_tick"] < 0.1  # a tick never waits for the engine
    hips = {h["handle"]: h for h in client.handles("walker")}["hips"]
    c = np.asarray(hips["center"], float)
    assert np.allclose(c, log["hips_rest"], atol=1e-6)
    M = _affine(t=c + log["move"]) @ _affine(_rotation(log["turn_axis"], log["turn_deg"])) @ _affine(t=-c)
    expected = client.deform("walker", {"hips": M})
    assert np.abs(session["deformed"] - session["original"]).max() > 0.05
    np.testing.assert_allclose(session["deformed"], expected, atol=2e-5)


def test_live_results_go_to_a_shape_key_and_turning_the_bridge_off_shows_the_original(session):
    original = session["original"]
    np.testing.assert_array_equal(session["mesh_after_live"], original)  # the mesh data is never written
    np.testing.assert_array_equal(session["basis_after_live"], original)
    np.testing.assert_array_equal(session["display_off"], original)
    np.testing.assert_array_equal(session["display_live"], session["dragged"])
    np.testing.assert_array_equal(session["handles_off"], original)  # also with a shape-key bake
    assert session["log"]["shape_keys"] == ["Basis", "rigless"]


def test_sending_a_posed_mesh_keeps_the_rest_and_restore_rest_is_exact(session, client):
    log, original = session["log"], session["original"]
    assert np.abs(session["dragged"] - original).max() > 0.01  # it was sent while posed
    V, _ = client.get("walker", deformed=False)
    np.testing.assert_allclose(V, original, atol=1e-7)
    np.testing.assert_array_equal(session["basis_after_posed_send"], original)
    assert log["hips_rest_after_posed_send"] == log["hips_rest"]
    np.testing.assert_array_equal(session["restored"], original)
    rest, location = log["hips_after_restore"]
    assert np.allclose(rest, location, atol=1e-6)  # the empty went back too
    np.testing.assert_array_equal(session["basis_reloaded"], original)  # the rest survives save and reload
    np.testing.assert_array_equal(session["restored_reloaded"], original)
    assert log["reloaded"]["keys"] == ["Basis", "rigless"] and log["reloaded"]["poses"] == ["lean", "lift"]


def test_handles_are_the_chosen_vertex_groups_and_empty_groups_are_reported(session, client):
    log = session["log"]
    assert log["handles"] == ["left_foot", "right_foot", "hips"]  # "mask" is not picked, "spare" is empty
    assert sorted(h["handle"] for h in client.handles("walker")) == ["hips", "left_foot", "right_foot"]
    assert "empty vertex groups left out: spare" in log["status_sent"]
    assert "spare is not a handle of 'walker'" in log["walk_bad_foot"]


def test_a_released_drag_settles_with_one_converging_search(session):
    log = session["log"]
    assert log["drag_modes"] == ["step", "converge"]
    step, settled = log["drag_step"], log["drag_settled"]
    assert step["error_text"] is None and settled["error_text"] is None
    assert not step["settled"] and settled["settled"]
    assert log["drag_sent"] == {"step": 1, "converge": 1, "deform": 0} and log["drag_quiet"]
    assert settled["error"] < step["error"] / 3  # the step alone stops short
    assert settled["weights"]["lean"] == pytest.approx(0.5, abs=0.1)
    assert settled["weights"]["lift"] == pytest.approx(0.5, abs=0.1)


def _stretch(frames, rest, quads):
    edges = np.unique(np.sort(np.concatenate([quads[:, [i, (i + 1) % 4]] for i in range(4)]), axis=1), axis=0)
    length = np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)
    return (np.linalg.norm(frames[:, edges[:, 0]] - frames[:, edges[:, 1]], axis=2) / length).max()


def test_a_y_up_obj_import_walks_on_its_floor_with_the_world_space_defaults(session):
    log = session["log"]
    assert np.allclose(log["import_rotation_deg"], (90, 0, 0), atol=1e-4)  # Y-up data, Z-up object
    assert log["walk_axes_default"] == [[0, 0, 1], [0, -1, 0], "RIG"]
    world, rest = session["walk_played_world"], session["rest_world"]
    floor = rest[:, 2].min()
    assert world[:, :, 2].min() > floor - 1e-3  # never into the ground
    assert np.abs(world[:, :, 2].min(axis=1) - floor).max() < 1e-3  # a foot is always on it
    travel = (world[-1] - rest).mean(axis=0)
    assert travel[1] < -0.15 and abs(travel[0]) < 0.02 and abs(travel[2]) < 0.02  # toward -Y, level
    assert _stretch(session["walk_played"], session["original"], session["faces"]) < 1.5


def test_baked_walk_plays_back_in_blender_and_shows_its_quality_figures(session, client):
    walk = session["log"]["walk"]
    assert session["log"]["walk_modifier"] == {"type": "MESH_CACHE", "cache_format": "PC2", "index": 0}
    result = client.job_result(walk["job"])
    frames = np.asarray(result["vertices"])
    assert result["frames"] == len(frames) == len(session["walk_played"])
    assert session["log"]["walk_frame_range"] == [1, len(frames)]
    np.testing.assert_allclose(session["walk_played"], frames, atol=1e-6)
    np.testing.assert_array_equal(session["walk_cache"], frames.astype(np.float32))  # the file as baked
    assert walk["cache_timing"] == [1.0, 1.0]
    held = figures.walk_figures(result)
    assert {"max_foot_slide", "max_strain"} <= set(held) and walk["figures"] == pytest.approx(held)
    assert result["quality"] == {"refine": 2, "volume": False}  # the bridge's default bake quality, sent
    assert walk["status"].endswith(f"({figures.describe(held)})")


def test_keyframed_empties_bake_through_animate_into_shape_keys(session, client):
    bake = session["log"]["handles_bake"]
    n = bake["frames"]
    assert bake["keys"] == ["Basis", "rigless"] + [f"rigless bake {f:04d}" for f in range(1, n + 1)]
    assert bake["modifiers"] == []  # the shape keys replaced the walk's Mesh Cache
    frames = np.asarray(client.job_result(bake["job"])["vertices"])
    expected = [client.call("deform", mesh="walker", refine=0,  # the bake's quality (interactive commands: auto)
                            transforms={"hips": _affine(t=np.multiply(bake["key_move"], f / (n - 1)))})["vertices"]
                for f in range(n)]
    np.testing.assert_allclose(frames, np.stack(expected), atol=1e-5)
    np.testing.assert_allclose(session["handles_played"], frames, atol=1e-5)
    assert np.abs(frames[-1] - frames[0]).max() > 0.05
    waited = session["log"]["edit_mode_bake"]  # the job finished while the walker was in Edit Mode
    assert waited["state"] == "landing" and "lands when 'walker' is in Object Mode" in waited["status"]


def test_animated_pose_weights_bake_through_animate_into_a_mesh_cache(session, client):
    bake = session["log"]["poses_bake"]
    assert bake["keys"] == ["Basis", "rigless"] and bake["modifiers"] == ["rigless bake"]
    assert bake["path"] == session["log"]["walk"]["path"] and bake["cache_files"] == ["walker.pc2"]  # replaced
    frames = np.asarray(client.job_result(bake["job"])["vertices"])
    np.testing.assert_array_equal(pc2.read_pc2(bake["path"])[0], frames.astype(np.float32))
    expected = np.stack([client.call("pose.blend", mesh="walker", weights={"lean": w}, refine=0)["vertices"]
                         for w in bake["weights"]])
    np.testing.assert_allclose(frames, expected, atol=1e-5)
    np.testing.assert_allclose(session["poses_played"], frames, atol=1e-6)
    assert np.abs(frames[-1] - frames[0]).max() > 0.05


# -- issue 30: a humanoid in a new file, topology, shared meshes, caches, a lost engine ----------

def _world(W, P):
    W = np.asarray(W, float)
    return np.asarray(P, float) @ W[:3, :3].T + W[:3, 3]


@pytest.fixture(scope="module")
def biped_check(session, engine):
    """The engine's rig of what Blender sent (the biped's float32 rest and triangles): its result
    and its handles as a scene file holds them."""
    with engine.client() as c:
        c.upload("biped_check", session["biped_rest"].astype(np.float64), session["biped_faces"])
        result = c.call("rig.humanoid", mesh="biped_check")
        c.save_scene("biped_check.json", meshes=["biped_check"])
    scene = json.loads((engine.workspace / "biped_check.json").read_text())
    return result, {h["name"]: h for h in scene["meshes"][0]["handles"]}


def test_a_topology_change_after_sending_stops_live_and_every_bake_before_anything_is_written(session):
    log = session["log"]
    said = "'biped' was edited since it was sent (5472 vertices when sent, 5432 now); nothing was written: " \
           "send the mesh again"
    live = log["topology_live"]
    assert not live["running"] and live["error"] == f"live stopped: {said}" and live["status"] == live["error"]
    for target in ("SHAPE_KEYS", "MESH_CACHE"):
        report, status = log["topology_bakes"][target]
        assert said in report and status == f"error: {said}", target  # refused before a job starts
    assert log["topology_keys"][0] == log["topology_keys"][1] == ["Basis", "rigless"]  # nothing baked
    assert log["topology_after_send"] == ["done", "rigless bake 0032"]  # sending again makes it whole
    landing = log["topology_landing"]  # edited while the job ran
    assert landing["state"] == "failed" and landing["keys_unchanged"]
    assert "5432 vertices when sent, 5422 now" in landing["status"] and "send the mesh again" in landing["status"]


def test_a_lost_engine_stops_live_and_fails_a_bake_within_2_s_and_connect_and_send_recover(session):
    log = session["log"]
    live, bake = log["lost_live"], log["lost_bake"]
    assert live["in_flight_sent"] == 2  # a deform was in flight when the engine died
    assert not live["running"] and live["seconds"] < 2.0
    assert "went away" in live["error"] and live["status"] == live["error"]
    assert bake["state"] == "failed" and bake["seconds"] < 2.0
    assert bake["status"].startswith("bake failed: engine_lost: ") and "went away" in bake["status"]
    assert log["recovered_status"] == log["recovered_again"] == "sent 'biped' and rigged it again: 15 handles"


def test_timeouts_tell_a_slow_engine_from_a_missing_one(session):
    log = session["log"]
    report, status = log["lost_send"]
    assert "no engine answers at" in report and "nor to a ping" in report and "is the engine running" in report
    report, status = log["slow_send"]
    assert "is running but slow: 'mesh.upload' got no reply within 0.0001 s" in report
    assert "is the engine running" not in report


def test_rig_humanoid_shows_the_engines_handles_as_vertex_groups_and_its_joints_as_empties(session, biped_check):
    log = session["log"]
    result, handles = biped_check
    assert log["rig_status"].startswith("rig of 'biped' proposed (geometry): 15 handles")
    assert list(log["rig_groups"]) == result["handles"]
    for name, weights in log["rig_groups"].items():  # the engine's handles exactly, rims and all
        expected = dict(zip(handles[name]["vertices"], handles[name]["weights"]))
        assert {int(k): v for k, v in weights.items()} == pytest.approx(expected, abs=2e-5), name  # float32
    empties = log["rig_joint_empties"]
    assert set(empties) == set(result["joints"])
    for name, position in result["joints"].items():
        assert np.allclose(empties[name], _world(log["biped_world"], position), atol=1e-5), name
    state = log["rig_state"]
    assert state["state"] == "proposed" and state["handles"] == result["handles"] and state["hints"] is None
    assert {"rigless.rig_humanoid", "rigless.rig_accept"} <= set(log["drawn_rig"])


def test_rigging_again_with_hints_uses_them_and_accepting_swaps_the_joints_for_handle_empties(session):
    log = session["log"]
    hinted, W = log["rig_hinted"], np.asarray(log["biped_world"])[:3, :3]
    assert np.allclose(W @ hinted["up"], hinted["hints"]["up"], atol=1e-6)  # world hints, sent in object space
    assert np.allclose(W @ hinted["front"], hinted["hints"]["front"], atol=1e-6)
    accepted = log["rig_accepted"]
    assert accepted["state"] == "accepted" and accepted["joints"] == 0
    assert accepted["handle_empties"] == sorted(log["rig_state"]["handles"])


def test_a_walk_uses_the_rigs_feet_root_and_direction_unless_the_artist_sets_them(session, client):
    log = session["log"]
    assert log["rig_walk_defaults"] == {"left_foot": "", "right_foot": "", "root": "", "walk_axes": "RIG",
                                        "in_place": False, "lift": 0.0, "hold": ""}
    args = log["rig_walk"]["args"]
    assert not {"left_foot", "right_foot", "root", "up", "direction"} & set(args)  # the rig's stored settings
    frames = np.asarray(client.job_result(log["rig_walk"]["job"])["vertices"])
    np.testing.assert_allclose(session["rig_walk_played_world"],
                               _world(log["biped_world"], frames), atol=1e-5)
    travel = (session["rig_walk_played_world"][-1] - session["biped_rest_world"]).mean(axis=0) * (1, 1, 0)
    front = np.asarray(log["biped_world"])[:3, :3] @ log["rig_state"]["front"]  # turned 45 degrees
    assert np.dot(travel, front) > 0.2 and np.linalg.norm(np.cross(travel, front)) < 0.02 * np.linalg.norm(travel)
    assert log["rig_walk"]["figures"]["max_foot_slide"] < 1e-3  # not 0.106 as with the panel's -Y


def test_an_in_place_walk_sends_hold_and_lift_and_loops_and_a_path_curve_goes_in_object_space(session):
    walk = session["log"]["in_place_walk"]
    assert walk["state"] == "done" and walk["error"] is None
    assert walk["args"]["in_place"] is True and walk["args"]["hold"] == {"left_elbow_flexion": 0.5}
    assert walk["args"]["lift"] == pytest.approx(0.05)  # world units; the biped is not scaled
    assert walk["figures"]["loop_error"] == pytest.approx(0.0, abs=1e-6)
    log = session["log"]  # a curve to walk along is sent in the mesh object's space
    expected = _world(np.linalg.inv(log["biped_world"]), log["path_world"])
    np.testing.assert_allclose(log["path_request"]["points"], expected, atol=1e-6)


def test_retarget_bakes_a_bvh_take_from_the_engines_workspace(session, client):
    log = session["log"]
    assert log["clip_takes"] == ["bend"]
    retarget = log["retarget"]
    assert retarget["args"]["clip"] == "bend.bvh" and retarget["args"]["take"] == "bend"  # workspace-relative
    assert retarget["args"]["volume"] is True        # the retarget's own default, not the other bakes' False
    result = client.job_result(retarget["job"])
    assert result["quality"]["volume"] is True
    assert result["take"] == "bend" and result["frames"] == len(session["retarget_played"])
    np.testing.assert_allclose(session["retarget_played"], result["vertices"], atol=1e-5)
    report, _ = log["retarget_outside"]
    assert "outside the engine's workspace" in report


def test_a_shared_mesh_datablock_is_refused_with_a_clear_message(session):
    for name, (report, status) in session["log"]["shared"].items():
        assert "'biped' shares its mesh 'biped' with twin" in report and "Make Single User" in report, name
        assert status.startswith("error: 'biped' shares its mesh"), name


def test_caches_of_an_unsaved_file_move_beside_it_on_save_and_a_rebake_replaces_the_file(session):
    log = session["log"]
    assert log["unsaved"] == ""
    saved = log["caches_saved"]
    assert saved["waiting"].endswith("biped.pc2") and not saved["waiting"].startswith("//")
    assert not saved["waiting_left"] and saved["beside"] == ["biped.pc2"]  # moved, not copied
    assert saved["path"] == "//rigless_cache/biped.pc2"
    assert log["retarget"]["path"] == "//rigless_cache/biped.pc2" and log["retarget"]["beside"] == ["biped.pc2"]
