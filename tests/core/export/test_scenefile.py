"""Scene files as library data: exact round trips, rules kept, settings, and coded errors."""

import json

import numpy as np
import pytest

from engine.core.files import Workspace
from engine.core.rigging.handles import Handle
from engine.core.export.scenefile import SceneMesh, read_scene, write_scene
from engine.core.geometry.shapes import tube
from engine.errors import RiglessError


@pytest.fixture
def scene(tmp_path):
    mesh = tube(radius=0.1, height=1.0, resolution=12, split=6)
    V = mesh.vertices
    bottom = Handle("bottom", np.flatnonzero(V[:, 2] < -0.4), weights=None)
    top = Handle("top", np.flatnonzero(V[:, 2] > 0.4), center=(0.0, 0.0, 0.5), parent="bottom")
    poses = {"poses": [{"name": "lift", "steps": [{"handles": ["top"], "transform": {
        "axis": [0.0, 0.0, 1.0], "angle": 0.0, "center": [0.0, 0.0, 0.5], "translation": [0.1, 0.0, 0.0]}}]}]}
    rule = {"box": {"min": [-1, -1, -1], "max": [1, 1, -0.4]}}
    return SceneMesh("tube", mesh, handles=[bottom, top], rules={"bottom": rule}, poses=poses,
                     settings={"deform": {"refine": 2}, "walk": {"steps": 3}}), Workspace(tmp_path)


def test_write_then_read_is_exact_and_keeps_rules_poses_and_settings(scene, tmp_path):
    original, ws = scene
    write_scene("a/t.json", [original], ws)
    data = json.loads((tmp_path / "a" / "t.json").read_text())
    assert data["meshes"][0]["handles"][0] == {"name": "bottom", "select": original.rules["bottom"]}
    (back,) = read_scene("a/t.json", ws)
    np.testing.assert_array_equal(back.mesh.vertices, original.mesh.vertices)
    for a, b in zip(back.handles, original.handles):
        assert a.name == b.name and a.vertices.tolist() == b.vertices.tolist() and a.parent == b.parent
    assert back.rules == original.rules and back.poses == original.poses and back.settings == original.settings
    assert back.library().names == ["lift"]


@pytest.mark.parametrize("change, code", [
    ({"rigless_scene": 2}, "scene_invalid"),
    ({"meshes": [{"name": "m"}]}, "scene_invalid"),
    ({"meshes": [{"name": "m", "path": "../outside.obj"}]}, "path_outside_workspace"),
    ({"meshes": [{"name": "m", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "faces": [[0, 1, 2]],
                  "handles": [{"name": "h", "vertices": [7]}]}]}, "handle_vertex_out_of_range"),
    ({"meshes": [{"name": "m", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "faces": [[0, 1, 2]],
                  "settings": {"colour": {}}}]}, "scene_invalid"),
    ({"meshes": [{"name": "m", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "faces": [[0, 1, 2]],
                  "handles": [{"name": "h", "vertices": [0], "parent": "h"}]}]}, "handle_bad_parent"),
])
def test_bad_scenes_are_coded_errors(tmp_path, change, code):
    (tmp_path / "bad.json").write_text(json.dumps({"rigless_scene": 1, "meshes": [], **change}))
    with pytest.raises(RiglessError) as err:
        read_scene("bad.json", Workspace(tmp_path))
    assert err.value.code == code
    with pytest.raises(RiglessError) as err:
        read_scene("missing.json", Workspace(tmp_path))
    assert err.value.code == "scene_not_found"
