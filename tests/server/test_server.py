"""Every core command against a real engine subprocess: happy paths and their coded errors."""

import json

import numpy as np
import pytest

from clients.python.client import RemoteError
from tests.helpers import documented_commands, grid, shared_mesh_path


def lift(z):
    M = np.eye(4)
    M[2, 3] = z
    return M


def error_code(call, *args, **kwargs):
    with pytest.raises(RemoteError) as info:
        call(*args, **kwargs)
    return info.value.code


def test_ping_lists_every_command_the_protocol_document_specifies(client):
    commands = set(client.ping()["commands"])
    documented = documented_commands()
    assert len(documented) > 30 and documented <= commands
    assert {c for c in commands if "." not in c or c.split(".")[0] in {"mesh", "handle", "pose", "job", "scene",
                                                                       "plugin", "rig", "export"}} <= documented


def test_unknown_command_and_id_echo(client):
    assert error_code(client.call, "no.such") == "unknown_command"
    assert client.call("ping")["pong"] is True


def test_upload_get_list_and_delete_a_mesh(client):
    V, F = grid(5)
    r = client.upload("m", V, F)
    assert (r["mesh"], r["vertices"], r["faces"], r["report"]["components"]) == ("m", 25, 32, 1)
    rest, faces = client.get("m", precision="f8")
    np.testing.assert_array_equal(rest, V)
    np.testing.assert_array_equal(faces, F)
    assert client.get("m")[0].dtype == np.float32
    assert [m["mesh"] for m in client.meshes()].count("m") == 1
    client.delete_mesh("m")
    assert error_code(client.get, "m") == "unknown_mesh"
    assert error_code(client.delete_mesh, "m") == "unknown_mesh"


def test_upload_accepts_nested_lists(client):
    V, F = grid(3)
    assert client.call("mesh.upload", mesh="lists", vertices=V.tolist(), faces=F.tolist())["vertices"] == 9


@pytest.mark.parametrize("vertices, faces, code", [
    ([[0, 0, float("nan")], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], "bad_argument_non_finite"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 3]], "mesh_index_out_of_range"),
    ([[0, 0], [1, 0], [0, 1]], [[0, 1, 2]], "bad_argument"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1]], "bad_argument"),
    ({"dtype": "<f8", "shape": [3, 3], "data": b"\0" * 8}, [[0, 1, 2]], "bad_array"),
    ("vertices", [[0, 1, 2]], "bad_array"),
])
def test_bad_uploads_get_coded_errors(client, vertices, faces, code):
    assert error_code(client.call, "mesh.upload", mesh="bad", vertices=vertices, faces=faces) == code


def test_missing_arguments_are_named(client):
    with pytest.raises(RemoteError) as info:
        client.call("mesh.upload", mesh="x", faces=[[0, 1, 2]])
    assert info.value.code == "missing_argument" and "vertices" in info.value.message


def test_load_a_real_mesh_from_the_workspace(engine, client):
    (engine.workspace / "arm.obj").write_bytes(shared_mesh_path("arm.obj").read_bytes())
    r = client.load("arm", "arm.obj")
    assert r["vertices"] > 1000 and r["faces"] > 1000
    assert error_code(client.load, "x", "missing.obj") == "mesh_file_not_found"
    assert error_code(client.load, "x", "notes.txt") == "mesh_format_unsupported"


def test_select_by_sphere_box_and_component(client, grid_mesh):
    name, V, F = grid_mesh
    sphere = client.select(name, sphere={"center": [0, 0, 0], "radius": 0.2})
    np.testing.assert_array_equal(sphere, np.flatnonzero(np.linalg.norm(V, axis=1) <= 0.2))
    box = client.select(name, box={"min": [0.5, -1, -1], "max": [2, 2, 2]})
    np.testing.assert_array_equal(box, np.flatnonzero(V[:, 0] >= 0.5))
    assert len(client.select(name, component=3)) == len(V)
    assert error_code(client.select, name, component=len(V)) == "selection_bad_vertex"
    assert error_code(client.select, name) == "bad_argument"
    assert error_code(client.select, name, sphere={"center": [0, 0], "radius": 1}) == "selection_bad_point"
    assert error_code(client.select, name, sphere={"center": [0, 0, 0], "radius": -1}) == "selection_bad_radius"


def test_handles_set_list_and_delete(client, grid_mesh):
    name, V, _ = grid_mesh
    listed = {h["handle"]: h for h in client.handles(name)}
    assert set(listed) == {"left", "right"}
    np.testing.assert_allclose(listed["left"]["center"], V[V[:, 0] < 1e-9].mean(axis=0), atol=1e-6)
    client.set_handle(name, "mid", [27, 28], weights=[1, 0.5], center=[0.5, 0.5, 0], parent="left")
    assert client.handles(name)[-1] == {"handle": "mid", "vertices": 2, "center": pytest.approx([0.5, 0.5, 0])}
    whole = client.call("handle.get", mesh=name, handle="mid")
    assert list(whole["vertices"]) == [27, 28] and list(whole["weights"]) == [1.0, 0.5] and whole["parent"] == "left"
    assert client.call("handle.get", mesh=name, handle="left")["parent"] is None
    assert error_code(client.set_handle, name, "mid", [27, 28], parent="mid") == "handle_bad_parent"
    np.testing.assert_allclose(whole["center"], [0.5, 0.5, 0])
    client.delete_handle(name, "mid")
    assert error_code(client.call, "handle.get", mesh=name, handle="mid") == "unknown_handle"
    assert error_code(client.delete_handle, name, "mid") == "unknown_handle"
    assert error_code(client.set_handle, name, "h", [0, len(V)]) == "handle_vertex_out_of_range"
    assert error_code(client.set_handle, name, "h", [1, 1]) == "handle_duplicate_vertices"
    assert error_code(client.set_handle, name, "h", [1, 2], weights=[1, 2]) == "handle_bad_weights"
    assert error_code(client.set_handle, name, "h", []) == "handle_empty"
    assert error_code(client.set_handle, name, "h", [1, 2], weights=[1]) == "bad_argument"


def test_deform_moves_the_handle_and_mesh_get_returns_it(client, grid_mesh):
    name, V, _ = grid_mesh
    P = client.deform(name, {"right": lift(0.3)}, precision="f8")
    right = V[:, 0] > 1 - 1e-9
    np.testing.assert_allclose(P[right, 2], 0.3, atol=1e-2)
    np.testing.assert_allclose(P[V[:, 0] < 1e-9, 2], 0.0, atol=1e-2)
    np.testing.assert_allclose(client.get(name, precision="f8")[0], P)
    np.testing.assert_array_equal(client.get(name, deformed=False, precision="f8")[0], V)


def test_rigid_motion_of_every_handle_moves_the_whole_mesh_rigidly(client, grid_mesh):
    name, V, _ = grid_mesh
    P = client.deform(name, {"left": lift(1.0), "right": lift(1.0)}, precision="f8")
    np.testing.assert_allclose(P, V + [0, 0, 1.0], atol=1e-6)


@pytest.mark.parametrize("transforms, code", [
    ({"nope": np.eye(4)}, "unknown_handle"),
    ({"right": np.eye(3)}, "bad_transform"),
    ({"right": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 1]]}, "transform_not_affine"),
    ({"right": np.full((4, 4), np.nan)}, "transform_non_finite"),
    ({"right": "eye"}, "bad_array"),
    ([1, 2], "bad_argument"),
])
def test_bad_transforms_get_coded_errors(client, grid_mesh, transforms, code):
    assert error_code(client.call, "deform", mesh=grid_mesh[0], transforms=transforms) == code


def test_deform_without_handles_says_so(client):
    V, F = grid(3)
    client.upload("bare", V, F)
    assert error_code(client.deform, "bare", {}) == "no_handles"


def test_handle_changes_rebuild_the_deformer(client, grid_mesh):
    name, V, _ = grid_mesh
    before = client.deform(name, {"right": lift(0.3)})
    client.set_handle(name, "right", np.flatnonzero(V[:, 0] > 0.8))
    after = client.deform(name, {"right": lift(0.3)})
    assert np.abs(after - before).max() > 1e-3


def test_scene_save_and_load_round_trips_exactly(engine, client, grid_mesh):
    name, V, _ = grid_mesh
    saved = client.save_scene("scenes/grid.json", meshes=[name])
    assert saved["path"] == "scenes/grid.json"
    scene = json.loads((engine.workspace / "scenes" / "grid.json").read_text())
    assert scene["rigless_scene"] == 1 and scene["meshes"][0]["name"] == name
    before = client.handles(name)
    client.delete_mesh(name)
    assert client.load_scene("scenes/grid.json")["meshes"] == [name]
    after = client.handles(name)
    assert [(h["handle"], h["vertices"]) for h in after] == [(h["handle"], h["vertices"]) for h in before]
    np.testing.assert_array_equal([h["center"] for h in after], [h["center"] for h in before])
    np.testing.assert_array_equal(client.get(name, precision="f8")[0], V)


def test_scene_with_a_file_reference_and_a_selection_rule(engine, client):
    (engine.workspace / "arm.obj").write_bytes(shared_mesh_path("arm.obj").read_bytes())
    (engine.workspace / "arm.toml").write_text(
        'rigless_scene = 1\n[[meshes]]\nname = "armscene"\npath = "arm.obj"\n'
        '[[meshes.handles]]\nname = "all"\nselect = { component = 0 }\n')
    assert client.load_scene("arm.toml")["meshes"] == ["armscene"]
    assert client.handles("armscene")[0]["vertices"] == client.meshes()[-1]["vertices"]
    client.save_scene("arm2.json", meshes=["armscene"])
    saved = json.loads((engine.workspace / "arm2.json").read_text())["meshes"][0]
    assert saved["path"] == "arm.obj"
    assert saved["handles"][0]["select"] == {"component": 0} and "vertices" not in saved["handles"][0]
    assert client.load_scene("arm2.json")["meshes"] == ["armscene"]  # the rule survives a round trip
    assert client.handles("armscene")[0]["vertices"] == client.meshes()[-1]["vertices"]


def test_bad_scenes_change_nothing(engine, client):
    (engine.workspace / "bad.json").write_text('{"rigless_scene": 1, "meshes": [{"name": "ok", '
                                               '"vertices": [[0,0,0],[1,0,0],[0,1,0]], "faces": [[0,1,2]]}, '
                                               '{"name": "broken"}]}')
    assert error_code(client.load_scene, "bad.json") == "scene_invalid"
    assert "ok" not in [m["mesh"] for m in client.meshes()]
    (engine.workspace / "junk.json").write_text("{not json")
    assert error_code(client.load_scene, "junk.json") == "scene_invalid"
    assert error_code(client.load_scene, "none.json") == "scene_not_found"
    assert error_code(client.save_scene, "x.txt") == "scene_invalid"


def test_only_shipped_plugins_are_listed_without_a_plugin_dir(client):
    plugins = client.call("plugin.list")["plugins"]
    assert {p["name"] for p in plugins} == {"gaits", "ground", "stats"}
    assert all(p["source"] == "shipped" and p["state"] == "loaded" for p in plugins)
    assert client.call("plugin.reload") == client.call("plugin.list")


def test_plugins_add_commands_and_broken_ones_are_reported(tmp_path):
    from tests.helpers import EngineProcess

    plugins = tmp_path / "plugins"
    plugins.mkdir()
    (plugins / "hello.py").write_text(
        "def register(register):\n    register('hello', lambda ctx, args: {'hello': args.str('name', 'world')})\n")
    (plugins / "broken.py").write_text("raise RuntimeError('boom')\n")
    engine = EngineProcess(tmp_path, extra=["--plugins", str(plugins)]).start()
    try:
        with engine.client() as c:
            assert c.call("hello", name="rigless") == {"hello": "rigless"}
            listed = {p["name"]: p for p in c.call("plugin.list")["plugins"]}
            assert listed["hello"]["commands"] == ["hello"] and "boom" in listed["broken"]["error"]
            (plugins / "hello.py").write_text(
                "def register(register):\n    register('hello2', lambda ctx, args: {'v': 2})\n")
            c.call("plugin.reload")
            assert c.call("hello2") == {"v": 2}
            assert error_code(c.call, "hello") == "unknown_command"
    finally:
        engine.stop()


def test_richer_selection_rules_and_rigidity_painting_over_the_protocol(client, grid_mesh):
    name, V, _ = grid_mesh
    near = client.select(name, sphere={"center": V[0].tolist(), "radius": 0.15})
    grown = client.select(name, grow=1, of={"sphere": {"center": V[0].tolist(), "radius": 0.15}})
    assert set(near) < set(grown)
    both = client.select(name, op="subtract", of=[{"vertices": grown.tolist()}, {"vertices": near.tolist()}])
    assert set(both) == set(grown) - set(near)
    assert error_code(client.select, name, sphere={"center": [9, 9, 9], "radius": 0.01}) == "selection_empty"
    assert error_code(client.select, name, sphere={"center": [0, 0, 0], "radius": -1}) == "selection_bad_radius"
    painted = client.call("handle.paint", mesh=name, handle="brushed", at=0, radius=0.3, value=1.0)
    assert painted["vertices"] > 1 and painted["weights"]["max"] == pytest.approx(1.0)
    faded = client.call("handle.paint", mesh=name, handle="brushed", at=0, radius=0.3, value=0.0)
    assert faded["vertices"] < painted["vertices"]  # painting 0 removes vertices from the handle
    assert error_code(client.call, "handle.paint", mesh=name, handle="brushed", at=0, radius=0) == "selection_bad_radius"


@pytest.mark.serial
def test_slow_requests_run_off_the_request_loop_and_ping_never_waits(engine):
    """A 40k-vertex upload and its first deform (the deformer build, about a second) run while
    another client pings."""
    import threading
    import time

    V, F = grid(200)
    done, latencies = threading.Event(), []

    def slow():
        with engine.client(timeout=120) as c:
            c.upload("big", V, F)
            c.set_handle("big", "left", np.flatnonzero(V[:, 0] < 1e-9))
            c.set_handle("big", "right", np.flatnonzero(V[:, 0] > 1 - 1e-9))
            c.deform("big", {"right": lift(0.1)})
        done.set()

    with engine.client() as c:
        c.ping()
        worker = threading.Thread(target=slow)
        worker.start()
        while not done.is_set():
            start = time.perf_counter()
            c.ping()
            latencies.append(time.perf_counter() - start)
            time.sleep(0.005)
        worker.join()
    assert len(latencies) > 50
    assert max(latencies) < 0.1, f"slowest ping {max(latencies) * 1e3:.0f} ms of {len(latencies)}"


def test_an_engine_warms_up_as_it_starts_and_answers_meanwhile(tmp_path, client):
    """The readers and kernels a first load, rig and deform reach are loaded on a thread at start
    (the tests' engines skip it: ``off``); requests are answered while it runs."""
    import time

    from tests.helpers import EngineProcess

    assert client.ping()["engine"]["warm_up"] == "off"
    process = EngineProcess(tmp_path, warm_up=True).start()
    try:
        with process.client(timeout=30) as c:
            V, F = grid(5)
            assert c.upload("m", V, F)["vertices"] == 25
            c.set_handle("m", "left", np.flatnonzero(V[:, 0] < 1e-9))
            c.set_handle("m", "right", np.flatnonzero(V[:, 0] > 1 - 1e-9))
            job = c.animate("m", [{"right": lift(z)} for z in (0.0, 0.1, 0.2)], fps=30, refine=2)   # forked
            assert c.wait(job, timeout=120)["state"] == "done"
            deadline = time.monotonic() + 120
            while c.ping()["engine"]["warm_up"] == "running" and time.monotonic() < deadline:
                time.sleep(0.2)
            assert c.ping()["engine"]["warm_up"] == "done"
            assert c.call("mesh.list")["meshes"][0]["mesh"] == "m"
    finally:
        process.stop()
    assert "warmed up in" in "".join(path.read_text() for path in tmp_path.glob("engine-*.log"))
