"""The generated biped: closed manifold geometry, regions, default handles and example poses."""

import json

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from engine.core.rigging import characters
from engine.core.rigging.characters import biped
from engine.core.deformation.deformer import Deformer
from engine.core.poses.transforms import Transform

LEAF_PARTS = ["head", "neck", "torso", "pelvis"] + [
    f"{side}_{part}" for side in ("left", "right")
    for part in ("upper_arm", "forearm", "hand", "thigh", "shin", "foot")]
REQUIRED_REGIONS = ["head", "torso", "pelvis", "left_arm", "right_arm", "left_hand", "right_hand",
                    "left_leg", "right_leg", "left_foot", "right_foot", "left_thigh", "right_thigh",
                    "left_shin", "right_shin", "left_upper_arm", "right_upper_arm"]


@pytest.fixture(scope="module")
def character():
    return biped()


@pytest.fixture(scope="module")
def deformer(character):
    return Deformer(character.mesh, character.handles)


def fans_per_vertex(F, n):
    """Number of face fans around each vertex ``(n,)``: 1 everywhere on a vertex-manifold.

    Walks corner to corner around each vertex through the neighbouring face across the
    corner's outgoing edge; needs consistently oriented, edge-manifold faces.
    """
    m = len(F)
    corner_vertex = F.ravel()                                 # corner 3f+k is F[f,k]
    outgoing_to = np.roll(F, -1, axis=1).ravel()              # v -> next vertex of the face
    incoming_from = np.roll(F, 1, axis=1).ravel()             # previous vertex -> v
    incoming_key = incoming_from * n + corner_vertex
    order = np.argsort(incoming_key)
    # the corner of v in the face across edge v->a is the one whose incoming edge is a->v
    hit = np.searchsorted(incoming_key[order], outgoing_to * n + corner_vertex)
    nxt = order[hit]
    graph = coo_matrix((np.ones(3 * m), (np.arange(3 * m), nxt)), shape=(3 * m, 3 * m))
    _, labels = connected_components(graph, directed=False)
    fan_vertex = np.zeros(labels.max() + 1, dtype=np.int64)
    fan_vertex[labels] = corner_vertex
    return np.bincount(fan_vertex, minlength=n)


def test_biped_is_closed_manifold_and_outward_oriented(character):
    V, F = character.mesh.vertices, character.mesh.faces
    n = len(V)
    undirected = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, edge_uses = np.unique(undirected, axis=0, return_counts=True)
    assert (edge_uses == 2).all(), "every edge must bound exactly two faces (closed, edge-manifold)"
    directed = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed), "faces must be consistently wound"
    assert (fans_per_vertex(F, n) == 1).all(), "every vertex must have a single fan of faces"
    assert len(np.unique(F)) == n, "no unreferenced vertices"
    euler = n - len(edge_uses) + len(F)
    assert euler == 2, "one closed surface of genus 0"
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0 > 0.03, "outward normals enclose the body"


def test_fan_counter_detects_a_pinched_vertex():
    # two tetrahedra sharing only vertex 0: edge-manifold, closed, but not vertex-manifold
    tet = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    F = np.vstack([tet, np.where(tet == 0, 0, tet + 3)])
    assert fans_per_vertex(F, 7)[0] == 2


def test_biped_is_one_component_of_a_few_thousand_vertices(character):
    mesh = character.mesh
    assert mesh.n_components == 1
    assert mesh.report.boundary_edges == 0
    assert 3000 <= mesh.n_vertices <= 6000


def test_biped_stands_on_the_floor_facing_plus_z(character):
    V = character.mesh.vertices
    assert V[:, 1].min() == pytest.approx(0.0, abs=1e-12)
    assert 1.7 < V[:, 1].max() < 1.9
    for side in ("left", "right"):
        toe_side = V[character.regions[f"{side}_foot"], 2]
        assert toe_side.max() > character.joints[f"{side}_ankle"][2] + 0.1, "toes point to +z"
    assert character.leg_length == pytest.approx(character.joints["left_hip"][1])
    assert 0.85 < character.leg_length < 1.0


def test_biped_is_deterministic(character):
    again = biped()
    np.testing.assert_array_equal(characters._built()[0], character.mesh.vertices)   # built afresh
    np.testing.assert_array_equal(again.mesh.vertices, character.mesh.vertices)
    np.testing.assert_array_equal(again.mesh.faces, character.mesh.faces)
    assert [h.name for h in again.handles] == [h.name for h in character.handles]
    for h, g in zip(again.handles, character.handles):
        np.testing.assert_array_equal(h.vertices, g.vertices)
    assert again.poses == character.poses
    assert again.mesh is not character.mesh, "every call returns fresh objects"


def test_the_disk_cache_holds_the_built_surface_and_a_damaged_one_is_rebuilt(tmp_path, monkeypatch):
    built = characters._built()
    cached = tmp_path / "biped.npz"
    monkeypatch.setattr(characters, "_cache_path", lambda: cached)
    try:
        for state in ("missing", "written", "damaged"):
            if state == "damaged":
                cached.write_bytes(b"PK\x03\x04 not a zip")
            with monkeypatch.context() as m:
                if state == "written":   # read back, not built again
                    m.setattr(characters, "_built", lambda: pytest.fail("built although cached"))
                characters._geometry.cache_clear()
                geometry = characters._geometry()
            V, F, label, names, joints = geometry
            assert cached.stat().st_size > 100_000, state
            for got, want in zip((V, F, label), built):
                np.testing.assert_array_equal(got, want)
                assert not got.flags.writeable
            assert names == built[3] and list(joints) == list(built[4])
            for name, p in joints.items():
                np.testing.assert_array_equal(p, built[4][name])
    finally:
        characters._geometry.cache_clear()


def test_leaf_regions_partition_the_vertices_and_composites_are_unions(character):
    regions = character.regions
    assert set(REQUIRED_REGIONS) <= set(regions)
    leaves = np.concatenate([regions[p] for p in LEAF_PARTS])
    np.testing.assert_array_equal(np.sort(leaves), np.arange(character.mesh.n_vertices))
    for side in ("left", "right"):
        arm = np.concatenate([regions[f"{side}_{p}"] for p in ("upper_arm", "forearm", "hand")])
        np.testing.assert_array_equal(regions[f"{side}_arm"], np.sort(arm))
        leg = np.concatenate([regions[f"{side}_{p}"] for p in ("thigh", "shin", "foot")])
        np.testing.assert_array_equal(regions[f"{side}_leg"], np.sort(leg))


@pytest.mark.parametrize("side, sign", [("left", 1.0), ("right", -1.0)])
def test_default_handles_cover_the_parts_they_name(character, side, sign):
    V, j = character.mesh.vertices, character.joints
    for limb in ("foot", "hand", "thigh", "shin", "upper_arm", "forearm"):
        h = character.handle(f"{side}_{limb}")
        assert np.isin(h.vertices, character.regions[f"{side}_{limb}"]).all()
        assert (sign * V[h.vertices, 0] > 0).all(), f"{h.name} lies on the {side} (x sign {sign})"
    assert V[character.handle(f"{side}_foot").vertices, 1].max() < 0.15
    assert (sign * V[character.handle(f"{side}_hand").vertices, 0] > 0.45).all()
    knee_y, hip_y = j[f"{side}_knee"][1], j[f"{side}_hip"][1]
    thigh_y = V[character.handle(f"{side}_thigh").vertices, 1]
    assert (thigh_y > knee_y).all() and (thigh_y < hip_y).all()
    np.testing.assert_allclose(character.handle(f"{side}_thigh").center, j[f"{side}_hip"])
    np.testing.assert_allclose(character.handle(f"{side}_shin").center, j[f"{side}_knee"])
    np.testing.assert_allclose(character.handle(f"{side}_foot").center, j[f"{side}_ankle"])
    np.testing.assert_allclose(character.handle(f"{side}_upper_arm").center, j[f"{side}_shoulder"])
    np.testing.assert_allclose(character.handle(f"{side}_forearm").center, j[f"{side}_elbow"])
    assert V[character.handle("head").vertices, 1].min() > 1.5
    pelvis_y = V[character.handle("pelvis").vertices, 1]
    assert (pelvis_y > 0.8).all() and (pelvis_y < 1.1).all()


def test_joints_are_left_free_between_handles(character):
    V = character.mesh.vertices
    constrained = np.zeros(len(V), dtype=bool)
    for h in character.handles:
        assert not constrained[h.vertices].any(), f"{h.name} overlaps another handle"
        constrained[h.vertices] = True
    for side in ("left", "right"):
        for joint in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist"):
            distance = np.linalg.norm(V - character.joints[f"{side}_{joint}"], axis=1)
            ring = distance < distance.min() + 0.01   # the surface nearest the joint
            assert not constrained[ring].any(), f"the {side} {joint} is left free"


def test_deformer_bends_the_left_leg_30_degrees_at_the_hip(character, deformer):
    mesh = character.mesh
    hip = character.joints["left_hip"]
    M = Transform(axis=(1, 0, 0), angle=-30, center=hip).matrix()
    leg = ("left_thigh", "left_shin", "left_foot")
    P = deformer.deform({name: M for name in leg})
    assert np.isfinite(P).all()
    assert np.linalg.norm(np.ptp(P, axis=0)) < 1.2 * mesh.bbox_diagonal
    assert mesh.surface_area(P) == pytest.approx(mesh.surface_area(), rel=0.03)
    foot = character.handle("left_foot").vertices
    target = mesh.vertices[foot] @ M[:3, :3].T + M[:3, 3]
    assert np.abs(P[foot] - target).max() < 0.01, "the foot handle follows its transform"
    assert P[foot, 2].mean() > mesh.vertices[foot, 2].mean() + 0.3, "the foot swings forward"


def test_example_poses_are_plain_data_and_deform_plausibly(character, deformer):
    mesh = character.mesh
    names = [p["name"] for p in character.poses]
    assert {"left_step", "right_step", "left_arm_swing", "right_arm_swing"} <= set(names)
    json.dumps(character.poses)
    for pose in character.poses:
        P = deformer.deform(character.pose_matrices(pose))
        assert np.isfinite(P).all(), pose["name"]
        assert np.linalg.norm(np.ptp(P, axis=0)) < 1.2 * mesh.bbox_diagonal, pose["name"]
        assert mesh.surface_area(P) == pytest.approx(mesh.surface_area(), rel=0.03), pose["name"]


def test_left_step_moves_the_left_foot_forward_and_keeps_the_head(character, deformer):
    V = character.mesh.vertices
    P = deformer.deform(character.pose_matrices("left_step"))
    left, right = character.handle("left_foot").vertices, character.handle("right_foot").vertices
    assert P[left, 2].mean() - V[left, 2].mean() > 0.1
    assert P[right, 2].mean() < V[right, 2].mean()
    head = character.handle("head").vertices
    assert np.abs(P[head] - V[head]).max() < 0.02, "an unmoved handle stays put (soft constraints)"


def test_pose_matrices_at_weight_zero_are_the_identity(character):
    for M in character.pose_matrices("crouch", weight=0.0).values():
        np.testing.assert_allclose(M, np.eye(4), atol=1e-12)
