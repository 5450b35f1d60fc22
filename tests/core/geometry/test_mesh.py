import logging

import numpy as np
import pytest

from engine.errors import MeshError
from engine.core.geometry.mesh import Mesh
from tests.helpers import needs_fbx, shared_mesh_path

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
    assert mesh.faces.tolist() == [[0, 1, 2], [3, 2, 1]]              # the second turned to match the first
    assert mesh.report.duplicate_faces_dropped == 1 and mesh.report.faces_turned == 1
    assert mesh.report.degenerate_faces_dropped == 2
    assert "degenerate" in caplog.text and "duplicate" in caplog.text
    assert mesh.report.unreferenced_vertices == [4]


def test_faces_wound_against_their_neighbours_are_turned_over_to_match_with_their_corners():
    """An upload's flipped triangles (1 % of the knight's): each piece keeps its first face's
    winding, so the file's own comes back; corner attributes turn with their faces, and a mesh
    wound inside out as a whole is left so."""
    knight = Mesh.load(shared_mesh_path("decimated-knight.off"))
    flipped = np.random.default_rng(5).random(len(knight.faces)) < 0.01
    flipped[0] = False
    F = np.where(flipped[:, None], knight.faces[:, ::-1], knight.faces)
    uv = np.random.default_rng(6).random((len(F), 3, 2))
    mesh = Mesh(knight.vertices, F, uv=uv)
    np.testing.assert_array_equal(mesh.faces, knight.faces)
    np.testing.assert_array_equal(mesh.uv[flipped], uv[flipped][:, ::-1])
    np.testing.assert_array_equal(mesh.uv[~flipped], uv[~flipped])
    assert mesh.report.faces_turned == flipped.sum() > 0 and mesh.report.to_dict()["faces_turned"] == flipped.sum()
    inside_out = Mesh(knight.vertices, knight.faces[:, ::-1])
    assert inside_out.report.faces_turned == 0
    lone = Mesh(np.vstack([knight.vertices, TRIANGLE]), np.vstack([F, [[502, 503, 504]]]))   # a face of its own
    np.testing.assert_array_equal(lone.faces, np.vstack([knight.faces, [[502, 503, 504]]]))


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
    ("hello", ".blend", "mesh_format_unsupported"),
    pytest.param("hello", ".fbx", "mesh_parse_error", marks=needs_fbx),
    ("hello", ".glb", "mesh_parse_error"),
    ("hello", ".vrm", "mesh_parse_error"),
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


def test_obj_uvs_are_kept_per_face_corner_across_the_welded_seams():
    import trimesh

    mesh = Mesh.load(shared_mesh_path("spot.obj"))
    split = trimesh.load(shared_mesh_path("spot.obj"), process=False, skip_materials=True)
    assert mesh.uv.shape == (5856, 3, 2) and mesh.corner_normals is None  # spot has no vn lines
    np.testing.assert_array_equal(mesh.vertices[mesh.faces], split.vertices[split.faces])
    np.testing.assert_array_equal(mesh.uv, split.visual.uv[split.faces])
    corners = np.unique(np.c_[mesh.faces.reshape(-1, 1), mesh.uv.reshape(-1, 2)], axis=0)
    assert len(corners) == 3225, "a seam vertex keeps one UV per side"


def test_obj_normals_are_kept_per_corner_so_hard_edges_survive(tmp_path):
    path = tmp_path / "fold.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 1\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\n"
                    "vn 0 0 1\nvn 0 -2 2\nf 1/1/1 2/2/1 3/3/1\nf 2/2/2 4/4/2 3/3/2\n")
    mesh = Mesh.load(path)
    assert mesh.n_vertices == 4 and mesh.report.vertices_welded == 2
    np.testing.assert_allclose(mesh.corner_normals[0], [[0, 0, 1]] * 3)
    np.testing.assert_allclose(mesh.corner_normals[1], [[0, -0.5 ** 0.5, 0.5 ** 0.5]] * 3)
    np.testing.assert_array_equal(mesh.uv[1], [[1, 0], [1, 1], [0, 1]])


def test_vertices_a_rounding_apart_are_welded_and_a_thousandth_apart_are_not(tmp_path):
    """A seam whose two sides were rounded differently (1e-9 apart: Paladin's skinned seam) is
    one vertex, not an edge of rounding noise that any bend stretches many times over."""
    path = tmp_path / "seam.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nv 1.000000001 0 0\nv 0 1.001 0\n"
                    "f 1 2 3\nf 5 4 6\n")
    mesh = Mesh.load(path)
    assert mesh.n_vertices == 5 and mesh.report.vertices_welded == 1
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [1, 3, 4]])
    np.testing.assert_allclose(mesh.vertices[4], [0, 1.001, 0])


def test_ply_vertex_normals_are_kept_at_unit_length():
    mesh = Mesh.load(shared_mesh_path("horse.ply"))
    assert mesh.uv is None and mesh.report.vertices_welded == 0
    np.testing.assert_allclose(np.linalg.norm(mesh.corner_normals, axis=2), 1.0)
    # horse's faces and stored normals both point inward (see the meshes' README)
    faces = mesh.vertices[mesh.faces]
    face_normals = np.cross(faces[:, 1] - faces[:, 0], faces[:, 2] - faces[:, 0])
    assert (np.einsum("fc,fc->f", face_normals, mesh.corner_normals.mean(axis=1)) > 0).mean() > 0.99


def test_gltf_files_read_back_welded_with_their_uvs_and_normals(tmp_path):
    from engine.core.geometry.corners import vertex_normals
    from engine.core.export import export

    spot = Mesh.load(shared_mesh_path("spot.obj"))
    (path,) = export(tmp_path / "spot.glb", spot.faces, spot.vertices[None], 24, uv=spot.uv)
    again = Mesh.load(path)
    assert again.name == "spot" and again.n_vertices == 2930 and again.report.vertices_welded == 3225 - 2930
    np.testing.assert_array_equal(again.faces, spot.faces)
    np.testing.assert_allclose(again.vertices, spot.vertices, atol=1e-7)
    np.testing.assert_allclose(again.uv, spot.uv, atol=1e-7)
    np.testing.assert_allclose(again.corner_normals, vertex_normals(spot.vertices, spot.faces)[spot.faces], atol=1e-6)


def test_saving_an_obj_keeps_uvs_and_normals(tmp_path):
    spot = Mesh.load(shared_mesh_path("spot.obj"))
    normals = np.repeat(np.eye(3)[None, [2]], len(spot.faces), axis=0).repeat(3, axis=1)
    mesh = Mesh(spot.vertices, spot.faces, uv=spot.uv, corner_normals=normals)
    mesh.save(tmp_path / "a.obj")
    again = Mesh.load(tmp_path / "a.obj")
    np.testing.assert_array_equal(again.vertices, mesh.vertices)
    np.testing.assert_array_equal(again.uv, mesh.uv)
    np.testing.assert_array_equal(again.corner_normals, normals)
    mesh.save(tmp_path / "posed.obj", vertices=2 * mesh.vertices)
    assert Mesh.load(tmp_path / "posed.obj").corner_normals is None, "rest normals would be stale"


def test_corner_attributes_follow_the_faces_that_are_kept():
    V = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
    F = [[0, 1, 2], [0, 0, 1], [1, 3, 2], [2, 1, 0]]  # keep, degenerate, keep, duplicate
    uv = np.arange(24.0).reshape(4, 3, 2)
    mesh = Mesh(V, F, uv=uv, corner_normals=np.ones((4, 3, 3)))
    np.testing.assert_array_equal(mesh.uv, uv[[0, 2]])
    assert mesh.corner_normals.shape == (2, 3, 3)


@pytest.mark.parametrize("options, code", [
    ({"uv": np.zeros((1, 3))}, "mesh_bad_shape"),
    ({"uv": np.zeros((2, 3, 2))}, "mesh_bad_shape"),
    ({"uv": [[["a", "b"]] * 3]}, "mesh_bad_shape"),
    ({"corner_normals": np.zeros((1, 3, 2))}, "mesh_bad_shape"),
    ({"uv": np.full((1, 3, 2), np.nan)}, "mesh_non_finite"),
    ({"corner_normals": np.full((1, 3, 3), np.inf)}, "mesh_non_finite"),
])
def test_bad_corner_attributes_raise_coded_errors(options, code):
    with pytest.raises(MeshError) as err:
        Mesh(TRIANGLE, [[0, 1, 2]], **options)
    assert err.value.code == code
