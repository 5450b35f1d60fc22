"""``mesh.load`` of a skinned character: its pose, skin and parts survive the journal, a restart and scenes."""

import shutil

import numpy as np
import pytest

from engine.core.files import Workspace
from engine.core.geometry.mesh import Mesh
from engine.core.export.scenefile import SceneMesh, read_scene, write_scene
from engine.errors import RiglessError
from engine.server.commands import builtin_commands
from engine.server.context import Context
from engine.server.state import State
from tests.helpers import shared_character_path


@pytest.fixture
def workspace(tmp_path):
    for name in ("Knight.glb", "Kenney_female_a.glb"):
        shutil.copy(shared_character_path(name), tmp_path / name)
    return tmp_path


def context(workspace, state):
    return Context(state=state, jobs=None, workspace=Workspace(workspace), publish=lambda *a: None,
                   commands=builtin_commands())


def same_skin(a, b):
    assert a.joint_names == b.joint_names and a.humanoid == b.humanoid and a.pose == b.pose
    np.testing.assert_array_equal(a.parents, b.parents)
    np.testing.assert_array_equal(a.bind, b.bind)
    np.testing.assert_array_equal(a.node, b.node)
    assert (a.weights != b.weights).nnz == 0


@pytest.mark.parametrize("close", [True, False], ids=["snapshot", "journal"])
def test_the_loaded_pose_skin_and_parts_survive_a_restart(workspace, close):
    state = State(workspace / "state")
    reply = context(workspace, state).call("mesh.load", {"mesh": "knight", "path": "Knight.glb", "pose": "node"})
    assert reply["report"]["skin_joints"] == 42 and reply["report"]["parts"] == 73
    before = state.entry("knight").mesh
    if close:
        state.close()
    after = State(workspace / "state").entry("knight").mesh
    np.testing.assert_array_equal(after.vertices, before.vertices)
    assert after.skin.pose == "node"
    same_skin(after.skin, before.skin)
    assert sorted(after.parts) == sorted(before.parts)
    assert all(np.array_equal(after.parts[k], before.parts[k]) for k in before.parts)


def test_mesh_load_defaults_to_the_bind_pose_and_refuses_an_unknown_one(workspace):
    ctx = context(workspace, State())
    ctx.call("mesh.load", {"mesh": "knight", "path": "Knight.glb"})
    mesh = ctx.state.entry("knight").mesh
    assert mesh.skin.pose == "bind" and np.ptp(mesh.vertices[:, 0]) > 600  # arms out
    with pytest.raises(RiglessError) as err:
        ctx.call("mesh.load", {"mesh": "knight", "path": "Knight.glb", "pose": "rest"})
    assert err.value.code == "bad_argument"


def test_a_scene_keeps_the_pose_its_mesh_was_loaded_in(workspace):
    ws = Workspace(workspace)
    mesh = Mesh.load(workspace / "Kenney_female_a.glb", name="kenney", pose="node")
    write_scene("scene.json", [SceneMesh("kenney", mesh, workspace / "Kenney_female_a.glb")], ws)
    assert '"pose": "node"' in (workspace / "scene.json").read_text()
    again = read_scene("scene.json", ws)[0].mesh
    np.testing.assert_array_equal(again.vertices, mesh.vertices)
    same_skin(again.skin, mesh.skin)
