"""The ready scene files in ``scenes/``: each loads as a library file, through the protocol and the CLI."""

import shutil
import subprocess
import sys

import numpy as np
import pytest

from engine.core.files import Workspace
from engine.core.export.scenefile import read_scene
from tests.helpers import REPO

SCENES = REPO / "scenes"
READY = sorted(SCENES.glob("*.json"))


def test_there_are_at_least_three_ready_scenes_with_small_mesh_files_beside_them():
    assert len(READY) >= 3
    for path in SCENES.glob("*.obj"):
        assert path.stat().st_size <= 1 << 20, path


@pytest.mark.parametrize("path", READY, ids=lambda p: p.name)
def test_each_scene_reads_with_handles_and_poses(path):
    (mesh,) = read_scene(path, Workspace(SCENES))
    assert mesh.handles and mesh.library().names
    assert mesh.source is not None and mesh.source.parent == SCENES


def test_the_biped_scene_holds_a_walk_route_and_its_feet():
    (biped,) = read_scene(SCENES / "biped_walk.json", Workspace(SCENES))
    walk = biped.settings["walk"]
    assert {walk["left_foot"], walk["right_foot"], walk["root"]} <= {h.name for h in biped.handles}
    assert len(walk["path"]["points"]) >= 3


def test_the_fig2_tube_paints_the_papers_four_rigidity_bands():
    (tube,) = read_scene(SCENES / "tube_fig2.json", Workspace(SCENES))
    top = next(h for h in tube.handles if h.name == "top")
    np.testing.assert_allclose(sorted(set(np.round(top.weights, 6))), [0.0, 1 / 3, 2 / 3, 1.0], atol=1e-6)


@pytest.fixture(scope="module")
def scene_engine(tmp_path_factory):
    from tests.helpers import EngineProcess

    workspace = tmp_path_factory.mktemp("scenes-workspace")
    shutil.copytree(SCENES, workspace / "scenes")
    process = EngineProcess(workspace).start()
    yield process
    process.stop()


@pytest.mark.parametrize("path", READY, ids=lambda p: p.name)
def test_each_scene_loads_through_the_protocol(scene_engine, path):
    with scene_engine.client() as c:
        r = c.load_scene(f"scenes/{path.name}")
        (name,) = r["meshes"]
        (listed,) = [m for m in c.meshes() if m["mesh"] == name]
        assert listed["handles"] and listed["poses"]


def test_the_cli_loads_a_scene_and_walks_it_with_its_stored_settings(scene_engine):
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "clients.cli", *args, "--endpoint", scene_engine.endpoint,
                               "--events", scene_engine.events], cwd=REPO, capture_output=True, text=True,
                              timeout=120)

    loaded = cli("scene", "load", "scenes/biped_walk.json")
    assert loaded.returncode == 0 and "biped" in loaded.stdout, loaded.stderr
    walked = cli("walk", "biped", "--steps", "2", "--refine", "0")
    assert walked.returncode == 0, walked.stderr
    assert "job " in walked.stderr and "frames at" in walked.stdout
    looped = cli("walk", "biped", "--steps", "2", "--in-place", "--refine", "0")   # the stored route set aside
    assert looped.returncode == 0 and "loop error 0" in looped.stdout, looped.stderr
    sloped = cli("call", "walk", "mesh=biped", "in_place=true", "slope_deg=5")      # refused, not queued
    assert sloped.returncode == 1 and "walk_in_place_conflict" in sloped.stderr
