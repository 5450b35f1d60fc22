import logging

import numpy as np
import pytest

from engine.errors import MeshError
from engine.core.mesh import Mesh
from tests.helpers import shared_mesh_path

TRIANGLE = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]


@pytest.mark.parametrize("name, n, m", [("decimated-knight.off", 502, 1000),
                                        ("spot.obj", 2930, 5856),
                                        ("hand-smpl-lowres.obj", 810, 1602),
                                        ("horse.ply", 48485, 96966)])
def test_real_meshes_load_with_their_published_counts(name, n, m):
    mesh = Mesh.load(shared_mesh_path(name))
    assert mesh.vertices.shape == (n, 3) and mesh.vertices.dtype == np.float64
    assert mesh.faces.shape == (m, 3)
    assert mesh.n_components == 1


def test_obj_uv_seams_are_welded_back_to_positions():
    mesh = Mesh.load(shared_mesh_path("spot.obj"))
    assert mesh.report.vertices_welded == 3225 - 2930
    assert mesh.report.boundary_edges == 0


def test_open_boundary_is_allowed_and_reported():
    mesh = Mesh.load(shared_mesh_path("hand-smpl-lowres.obj"))
    assert mesh.report.boundary_edges == 16


def test_stl_round_trip_welds_the_triangle_soup(tmp_path):
    knight = Mesh.load(shared_mesh_path("decimated-knight.off"))
    knight.save(tmp_path / "k.stl")
    again = Mesh.load(tmp_path / "k.stl")
    assert again.n_vertices == knight.n_vertices and len(again.faces) == len(knight.faces)


def test_degenerate_and_duplicate_faces_are_dropped_with_a_warning(caplog):
    V = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 2, 0]]
    F = [[0, 1, 2], [2, 1, 0], [1, 2, 3], [0, 0, 1], [0, 3, 4]]  # dup (reversed), repeated index, zero area
    with caplog.at_level(logging.WARNING):
        mesh = Mesh(V, F)
    assert mesh.faces.tolist() == [[0, 1, 2], [1, 2, 3]]
    assert mesh.report.duplicate_faces_dropped == 1
    assert mesh.report.degenerate_faces_dropped == 2
    assert "degenerate" in caplog.text and "duplicate" in caplog.text
    assert mesh.report.unreferenced_vertices == [4]


def test_components_are_known():
    V = TRIANGLE + [[5, 0, 0], [6, 0, 0], [5, 1, 0]]
    mesh = Mesh(V, [[0, 1, 2], [3, 4, 5]])
    assert mesh.n_components == 2
    assert mesh.component_labels[0] != mesh.component_labels[3]


@pytest.mark.parametrize("vertices, faces, code", [
    ([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], "mesh_non_finite"),
    ([[0, 0, np.inf], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], "mesh_non_finite"),
    (TRIANGLE, [[0, 1, 3]], "mesh_index_out_of_range"),
    (TRIANGLE, [[0, 1, -1]], "mesh_index_out_of_range"),
    (TRIANGLE, [[0, 1, 2, 0]], "mesh_bad_shape"),
    ([[0, 0], [1, 0], [0, 1]], [[0, 1, 2]], "mesh_bad_shape"),
    (TRIANGLE, [], "mesh_empty"),
    (TRIANGLE, [[0, 0, 1]], "mesh_empty"),
])
def test_bad_arrays_raise_coded_errors(vertices, faces, code):
    with pytest.raises(MeshError) as err:
        Mesh(vertices, faces)
    assert err.value.code == code


@pytest.mark.parametrize("content, suffix, code", [
    (None, ".obj", "mesh_file_not_found"),
    ("hello", ".fbx", "mesh_format_unsupported"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", ".obj", "mesh_parse_error"),
    ("v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", ".obj", "mesh_non_finite"),
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n", ".off", "mesh_parse_error"),
    ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1\n", ".ply", "mesh_parse_error"),
    ("", ".obj", "mesh_empty"),
])
def test_bad_files_raise_coded_errors(tmp_path, content, suffix, code):
    path = tmp_path / f"bad{suffix}"
    if content is not None:
        path.write_text(content)
    with pytest.raises(MeshError) as err:
        Mesh.load(path)
    assert err.value.code == code
    assert err.value.message
