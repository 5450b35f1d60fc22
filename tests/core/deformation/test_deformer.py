import numpy as np
import pytest
import scipy.sparse as sp

from engine.core.deformation.deformer import Deformer
from engine.errors import DeformError, HandleError
from engine.core.deformation.frames import to_global, to_local
from engine.core.rigging.handles import Handle
from engine.core.deformation.laplacian import laplacian
from engine.core.geometry.mesh import Mesh
from engine.core.geometry.shapes import tube
from engine.core.poses.transforms import Transform
from tests.helpers import apply, load_dmat, shared_mesh_path


def knight_handles(mesh):
    labels = load_dmat(shared_mesh_path("decimated-knight-selection.dmat")).ravel().astype(int)
    return [Handle(f"h{k}", np.flatnonzero(labels == k)) for k in range(3)]


def rigid(angle=70.0, axis=(1, 2, 0.5), center=(0.1, 0.2, 0.3), translation=(0.5, -0.2, 0.3)):
    return Transform(axis=axis, angle=angle, center=center, translation=translation).matrix()


@pytest.fixture(scope="module")
def armadillo():
    mesh = Mesh.load(shared_mesh_path("armadillo-odedstein-14k.obj"))
    V = mesh.vertices
    near = lambda c, r: np.flatnonzero(np.linalg.norm(V - c, axis=1) < r)  # noqa: E731
    body = np.flatnonzero((np.abs(V[:, 0]) < 0.1) & (V[:, 1] > -0.25) & (V[:, 1] < 0.05))
    upper_arm = np.flatnonzero((V[:, 0] > -0.25) & (V[:, 0] < -0.21) & (V[:, 1] > 0.05))
    handles = [Handle("body", body), Handle("left_upper_arm", upper_arm),
               Handle("left_hand", near(V[14285], 0.09)),
               Handle("left_foot", near(V[9691], 0.08)),
               Handle("right_foot", near([0.302, -0.569, 0.003], 0.08))]
    return mesh, handles


@pytest.mark.parametrize("name", ["decimated-knight.off", "hand-smpl-lowres.obj", "armadillo-odedstein-14k.obj"])
def test_identity_transforms_reproduce_the_rest_mesh(name):
    mesh = Mesh.load(shared_mesh_path(name))
    V = mesh.vertices
    handle = Handle("top", np.flatnonzero(V[:, 1] > np.percentile(V[:, 1], 95)))
    P = Deformer(mesh, [handle]).deform({"top": np.eye(4)})
    assert np.abs(P - V).max() <= 1e-8 * mesh.bbox_diagonal


@pytest.mark.parametrize("kind", ["umbrella", "cotangent"])
def test_same_rigid_motion_of_all_handles_moves_the_mesh_rigidly(kind):
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    handles = knight_handles(mesh)
    M = rigid()
    P = Deformer(mesh, handles, laplacian=kind).deform({h.name: M for h in handles})
    assert np.abs(P - apply(M, mesh.vertices)).max() <= 1e-6 * mesh.bbox_diagonal


def reference_frames(V, F, reference):
    """Frames ``(t, b, n)`` of ``V``, written out plainly from the paper's recipe: the
    area-weighted normal, the tangent toward one fixed neighbour (the one whose edge has the
    longest tangential part on the ``reference`` mesh), and their cross product."""
    def normals(X):
        face = np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])
        N = np.zeros_like(X)
        for k in range(3):
            np.add.at(N, F[:, k], face)
        return N / np.linalg.norm(N, axis=1, keepdims=True)

    def tangential(e, n):
        return e - (e @ n) * n

    neighbours = [set() for _ in V]
    for a, b in np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]):
        neighbours[a].add(b)
    Nr = normals(reference)
    pick = [max(sorted(js), key=lambda j: np.linalg.norm(tangential(reference[j] - reference[i], Nr[i])))
            for i, js in enumerate(neighbours)]
    N = normals(V)
    T = np.array([tangential(V[j] - V[i], N[i]) for i, j in enumerate(pick)])
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    return T, np.cross(N, T), N


def test_result_equals_a_dense_least_squares_solve_of_eqs_2_and_3():
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    handles = knight_handles(mesh)
    handles[1] = Handle("h1", handles[1].vertices, weights=np.linspace(1.0, 0.3, len(handles[1].vertices)))
    d = Deformer(mesh, handles, rigidity="paint")  # the paper's constraint weights
    transforms = {"h0": rigid(40, (0, 0, 1), d.centers["h0"], (0, 0.05, 0)),
                  "h2": rigid(-30, (1, 0, 0), d.centers["h2"], (0.02, 0, 0))}
    V, F, n = mesh.vertices, mesh.faces, mesh.n_vertices
    L = laplacian(mesh).toarray()
    rows, weights, targets = [], [], []
    for h in handles:
        M = transforms.get(h.name, np.eye(4))
        rows += list(h.vertices)
        weights += list(h.weights)
        targets.append(apply(M, V[h.vertices]))
    S = sp.csr_matrix((weights, (np.arange(len(rows)), rows)), shape=(len(rows), n)).toarray()
    WC = np.array(weights)[:, None] * np.concatenate(targets)
    WC_rest = np.array(weights)[:, None] * V[rows]
    L_ext = np.vstack([L, S])  # eq. (2): [D | w c]^T = [L ; I|0] P

    def lstsq(D, wc):
        return np.linalg.lstsq(L_ext, np.vstack([D, wc]), rcond=None)[0]  # eq. (3)

    zero = np.zeros((n, 3))
    rest_smooth, smooth = lstsq(zero, WC_rest), lstsq(zero, WC)
    local = to_local(L @ V, reference_frames(rest_smooth, F, rest_smooth))
    rotated = to_global(local, reference_frames(smooth, F, rest_smooth))
    expected = lstsq(rotated, WC)
    assert np.abs(d.deform(transforms) - expected).max() <= 1e-8 * mesh.bbox_diagonal


def test_rotation_invariance_plain_coordinates_break_under_large_rigid_motion():
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    handles = knight_handles(mesh)
    M = rigid(angle=120.0)
    transforms = {h.name: M for h in handles}
    expected = apply(M, mesh.vertices)
    ours = Deformer(mesh, handles).deform(transforms)
    plain = Deformer(mesh, handles, rotation_invariant=False).deform(transforms)
    ours_err = np.abs(ours - expected).max() / mesh.bbox_diagonal
    plain_err = np.abs(plain - expected).max() / mesh.bbox_diagonal
    print(f"relative max error under a 120 degree rigid motion: rotated coordinates {ours_err:.2e}, "
          f"plain coordinates {plain_err:.2e}")
    assert ours_err <= 1e-6
    assert plain_err >= 0.05


def test_bending_an_armadillo_arm_90_degrees_at_the_elbow_is_well_behaved(armadillo):
    mesh, handles = armadillo
    d = Deformer(mesh, handles)
    elbow = np.array([-0.3, 0.18, 0.06])
    hinge = np.cross([-0.1, 0.07, 0.09], [-0.12, 0.02, 0.1])  # forearm x upper arm directions
    M = Transform(axis=hinge, angle=90.0, center=elbow).matrix()
    P = d.deform({"left_hand": M})
    hand = handles[2].vertices
    target_err = np.linalg.norm(P[hand] - apply(M, mesh.vertices[hand]), axis=1).max()
    assert np.isfinite(P).all()
    assert target_err <= 0.005 * mesh.bbox_diagonal
    assert abs(mesh.surface_area(P) / mesh.surface_area() - 1) <= 0.03
    F = mesh.faces
    def normals(X):
        return np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])
    n0, n1 = normals(mesh.vertices), normals(P)
    cos = np.einsum("ij,ij->i", n0, n1) / (np.linalg.norm(n0, axis=1) * np.linalg.norm(n1, axis=1))
    assert (cos < np.cos(np.radians(135))).mean() < 1e-3  # no region turned inside out
    moved = np.linalg.norm(P[hand] - mesh.vertices[hand], axis=1).min()
    assert moved > 0.1 * mesh.bbox_diagonal  # the arm really moved


def test_semi_rigid_weights_change_the_result_smoothly_and_in_order():
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    handles = knight_handles(mesh)
    V = mesh.vertices
    h = handles[0]
    far = h.vertices[np.argsort(np.linalg.norm(V[h.vertices] - h.center_in(V), axis=1))][-6:]
    M = rigid(60, (0, 0, 1), h.center_in(V), (0, 0, 0))
    deviations = []
    for w in (1.0, 2 / 3, 1 / 3, 0.0):
        weights = np.where(np.isin(h.vertices, far), w, 1.0)
        graded = [Handle(h.name, h.vertices, weights, center=h.center_in(V))] + handles[1:]
        P = Deformer(mesh, graded).deform({h.name: M})
        deviations.append(np.linalg.norm(P[far] - apply(M, V[far]), axis=1).mean())
    assert all(a < b for a, b in zip(deviations, deviations[1:]))
    steps = np.diff(deviations)
    assert steps.max() < 4 * steps.min()  # smooth: no jump between neighbouring weights


@pytest.mark.parametrize("system", ["least_squares", "poisson"])
def test_a_component_without_a_handle_follows_or_is_pinned_and_no_handle_at_all_is_named(system):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 1, 0]], float)
    mesh = Mesh(V, [[0, 1, 2], [3, 4, 5]])
    P = Deformer(mesh, [Handle("a", [0, 1, 2])], system=system).deform({"a": rigid()})
    assert np.abs(P - apply(rigid(), V)).max() <= 1e-9   # the loose triangle moves with the handled one
    P = Deformer(mesh, [Handle("a", [0])], pin_unconstrained=True, system=system).deform({"a": rigid()})
    assert np.allclose(P[3:], V[3:])
    with pytest.raises(DeformError) as err:
        Deformer(Mesh(np.vstack([V, [[9, 9, 9]]]), [[0, 1, 2], [3, 4, 5]]), [Handle("a", [6])], system=system)
    assert err.value.code == "unconstrained_component"
    assert "none of the mesh's 2 shells" in err.value.message


@pytest.mark.parametrize("system", ["least_squares", "poisson"])
def test_unreferenced_vertices_stay_at_rest(system):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [9, 9, 9]], float)
    mesh = Mesh(V, [[0, 1, 2]])
    P = Deformer(mesh, [Handle("a", [0, 1, 2])], system=system).deform({"a": rigid()})
    assert np.allclose(P[3], V[3])


def test_unreferenced_vertices_stay_at_rest_when_refined():
    body = tube(0.1, 1.0, 8, 6)
    V = np.vstack([body.vertices, [[3.0, 3.0, 3.0]]])
    z = V[:, 2]
    d = Deformer(Mesh(V, body.faces), [Handle("a", np.flatnonzero(z < -0.3)),
                                       Handle("b", np.flatnonzero((z > 0.3) & (z < 1)))])
    P = d.deform({"b": rigid(30, (0, 1, 0), (0, 0, 0.3), (0, 0, 0))}, refine=2)
    assert np.isfinite(P).all() and np.array_equal(P[-1], V[-1])


@pytest.mark.parametrize("transforms, code", [
    ({"nope": np.eye(4)}, "unknown_handle"),
    ({"h0": np.full((4, 4), np.nan)}, "transform_non_finite"),
    ({"h0": np.eye(4) + np.array([[0, 0, 0, 0]] * 3 + [[0, 0, 1, 0]])}, "transform_not_affine"),
    ({"h0": np.eye(3)}, "bad_transform"),
    ({"h0": "rotate please"}, "bad_transform"),
])
def test_bad_transforms_raise_coded_errors(transforms, code):
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    d = Deformer(mesh, knight_handles(mesh))
    with pytest.raises(DeformError) as err:
        d.deform(transforms)
    assert err.value.code == code


def test_handle_ids_beyond_the_mesh_are_refused_by_the_deformer():
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    with pytest.raises(HandleError) as err:
        Deformer(mesh, [Handle("h", [0, 502])])
    assert err.value.code == "handle_vertex_out_of_range"


@pytest.mark.parametrize("backend", ["cholmod", "cholespy", "scipy"])
def test_every_solver_backend_gives_the_dense_result(backend):
    pytest.importorskip({"cholmod": "sksparse", "cholespy": "cholespy", "scipy": "scipy"}[backend])
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    handles = knight_handles(mesh)
    transforms = {"h0": rigid(30, (0, 0, 1), (0.5, 0.5, 0.5), (0, 0, 0))}
    d = Deformer(mesh, handles, solver=backend)
    assert d.backend == backend
    V, F = mesh.vertices, mesh.faces
    L = laplacian(mesh).toarray()
    S = np.zeros((mesh.n_vertices, mesh.n_vertices))
    wc, wc_rest = np.zeros_like(V), np.zeros_like(V)
    for h in handles:
        S[h.vertices, h.vertices] += h.weights ** 2
        wc[h.vertices] += (h.weights ** 2)[:, None] * apply(transforms.get(h.name, np.eye(4)), V[h.vertices])
        wc_rest[h.vertices] += (h.weights ** 2)[:, None] * V[h.vertices]
    A = L.T @ L + S  # the normal equations of eq. (3), solved densely
    rest_smooth, smooth = np.linalg.solve(A, wc_rest), np.linalg.solve(A, wc)
    local = to_local(L @ V, reference_frames(rest_smooth, F, rest_smooth))
    expected = np.linalg.solve(A, L.T @ to_global(local, reference_frames(smooth, F, rest_smooth)) + wc)
    assert np.abs(d.deform(transforms) - expected).max() <= 1e-8 * mesh.bbox_diagonal


def test_a_warm_frame_after_one_frame_starts_where_the_handles_moved_it():
    """The second frame of a clip has one frame to start from: that result moved by the
    smoothed mesh's change, not left where it was while the handles jump (SMPL retargeting a
    BVH whose first frame is a T-pose: that frame's strain 0.57, now 0.36)."""
    from engine.core.deformation.deformer import WarmStart
    from engine.core.poses.transforms import Transform

    t = tube(0.1, 1.0, 16, 20)
    mesh = Mesh(t.vertices, t.faces)
    z = mesh.vertices[:, 2]
    d = Deformer(mesh, [Handle("base", np.flatnonzero(z < -0.35)),
                        Handle("tip", np.flatnonzero(z > 0.3), center=(0, 0, 0.1))])
    bend = {"tip": Transform(axis=(0, 1, 0), angle=60, center=(0, 0, 0.1), translation=(0.2, 0, 0)).matrix()}
    converged = d.deform(bend, refine=60)
    clip = WarmStart()
    d.deform({}, refine=30, warm=clip)                 # the first frame, at rest
    second = d.deform(bend, refine=2, warm=clip)
    assert np.abs(second - converged).max() < 0.02     # of a 1.0-tall tube; 0.044 left where it was

