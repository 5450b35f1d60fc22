"""Fixtures of the core library tests."""

import numpy as np
import pytest

from scipy.spatial import cKDTree

from engine.core.rigging import selection as sel
from engine.core.deformation.deformer import Deformer
from engine.core.rigging.handles import Handle
from engine.core.geometry.mesh import Mesh
from engine.core.geometry.shapes import tube
from tests.core import gltfplay
from tests.helpers import shared_mesh_path

#: Run by Blender's Python, not importable here (doctest collection would try).
collect_ignore = ["blender_gltf_play.py"]


@pytest.fixture(scope="module")
def limb():
    """A tube along z with a fixed base, a free joint zone at z = 0 and a rigid tip half."""
    mesh = tube(radius=0.08, height=1.0, resolution=24, split=40)
    z = mesh.vertices[:, 2]
    handles = [Handle("base", np.flatnonzero(z < -0.35)),
               Handle("tip", np.flatnonzero(z > 0.1), center=(0.0, 0.0, 0.0)),
               Handle("end", np.flatnonzero(z > 0.45))]
    return mesh, handles, Deformer(mesh, handles)


@pytest.fixture(scope="module")
def armadillo():
    return Mesh.load(shared_mesh_path("armadillo.obj"))


@pytest.fixture(scope="module")
def hand():
    return Mesh.load(shared_mesh_path("hand-smpl-closed.obj"))


@pytest.fixture(scope="module")
def fingers(hand):
    """The tallest finger above y = 0.75 and the closest vertex pair to its neighbour."""
    V = hand.vertices
    tips = sel.box(hand, [-1, 0.75, -1], [1, 1, 1])
    finger = sel.component(hand, int(tips[np.argmax(V[tips, 1])]), within=tips)
    others = sel.subtract(tips, finger)
    gap, j = cKDTree(V[others]).query(V[finger])
    k = int(np.argmin(gap))
    neighbour = sel.component(hand, int(others[j[k]]), within=tips)
    return finger, neighbour, int(finger[k]), float(gap[k])


@pytest.fixture(scope="session")
def gltf_validator():
    """The Khronos glTF validator, ``issues(path) -> dict`` (see ``tests/core/gltfplay.py``)."""
    return gltfplay.validator()


@pytest.fixture(scope="session")
def three_player():
    """three.js playing a glTF in node, ``play(path, times) -> [...]`` (see ``tests/core/gltfplay.py``)."""
    return gltfplay.three_player()


@pytest.fixture(scope="session")
def blender_player():
    """Blender importing and playing a glTF, ``play(path, frames) -> [...]`` (see ``tests/core/gltfplay.py``)."""
    return gltfplay.blender_player()
