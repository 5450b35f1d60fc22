"""Issue 19: refinement, rotation-blend carrier, volume keeping, calibrated rigidity, metrics.

Small meshes only (a 2.5k-vertex tube, the 6.9k SMPL man); the 40k-vertex numbers are in
bench/quality.py.
"""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from bench.quality_scenes import bend, fraction, scene, tube_mesh, tube_scene
from engine.core.deformation import quality
from engine.core.deformation.deformer import Deformer, WarmStart
from engine.core.deformation import volume as volume_module
from engine.core.deformation.quality import EdgeLengths
from engine.core.deformation.volume import Caps, VolumeKeeper
from engine.errors import ArgumentError
from engine.core.rigging.handles import Handle
from engine.core.geometry.mesh import Mesh
from engine.core.poses.rotations import extract_rotation, extrapolate, matrix_to_quat, quat_to_matrix
from engine.core.geometry.shapes import tube
from engine.core.poses.transforms import Transform, rotation_matrix
from tests.helpers import shared_mesh_path


def tube_metrics(sc, P):
    V = sc.mesh.vertices
    cs = quality.cross_sections(P, V, sc.rings)
    spacing = max(1, int(round(0.04 / np.diff(V[sc.side_lines[0], 2]).mean())))
    curvature = max(quality.line_curvature(P[s], spacing).max() for s in sc.side_lines)
    return {**quality.report(V, sc.mesh.faces, P), "cs_min": cs.min(), "cs_max": cs.max(), "curvature": curvature}


@pytest.fixture(scope="module")
def small_tube():
    return tube_mesh(2500)


@pytest.fixture(scope="module")
def bent(small_tube):
    sc = tube_scene("tube90", small_tube, bend(90.0))
    return sc, Deformer(sc.mesh, sc.handles)


def random_rotations(k, seed=0):
    from scipy.spatial.transform import Rotation

    return Rotation.random(k, random_state=seed).as_matrix()


# -- metrics ----------------------------------------------------------------------------------


def test_a_rigid_motion_has_no_strain_flip_or_arap_energy(small_tube):
    V, F = small_tube.vertices, small_tube.faces
    M = Transform(axis=(1, 2, 3), angle=70, center=(0.1, 0, 0), translation=(1, 2, 3)).matrix()
    r = quality.report(V, F, V @ M[:3, :3].T + M[:3, 3])
    assert r["strain_max"] < 1e-9 and r["flipped"] == 0 and r["degenerate"] == 0
    assert abs(r["volume_change"]) < 1e-9 and r["arap_per_area"] < 1e-12


def test_flips_degeneracy_and_volume_are_detected(small_tube):
    V, F = small_tube.vertices, small_tube.faces
    squashed = V * [1, 1, 0.5]
    assert quality.report(V, F, squashed)["volume_change"] == pytest.approx(-0.5)
    inverted = V.copy()
    inverted[F[0]] = V[F[0]][[0, 2, 1]]          # swap two corners of one face
    assert quality.report(V, F, inverted)["flipped"] >= 1
    flat = V.copy()
    flat[F[1, 2]] = 0.5 * (V[F[1, 0]] + V[F[1, 1]])
    assert quality.report(V, F, flat)["degenerate"] >= 1


def test_tube_cross_sections_of_the_rest_tube_are_one(small_tube):
    sc = tube_scene("t", small_tube, np.eye(4))
    assert np.allclose(quality.cross_sections(small_tube.vertices, small_tube.vertices, sc.rings), 1)


# -- rotations --------------------------------------------------------------------------------


def test_mueller_extraction_finds_the_polar_rotation():
    R = random_rotations(20)
    stretch = np.diag([2.0, 1.0, 0.5])
    for Rk in R:
        q = np.array([1.0, 0.0, 0.0, 0.0])
        extract_rotation(Rk @ stretch, q, 100)
        assert np.allclose(np.reshape(quat_to_matrix(*q), (3, 3)), Rk, atol=1e-6)


def test_quaternion_round_trip_and_extrapolation():
    from scipy.spatial.transform import Rotation

    a = Rotation.from_matrix(random_rotations(30, 1))
    b = a * Rotation.from_rotvec(np.tile([0.1, -0.2, 0.05], (30, 1)))
    qa, qb = matrix_to_quat(a.as_matrix()), matrix_to_quat(b.as_matrix())
    back = np.array([np.reshape(quat_to_matrix(*q), (3, 3)) for q in qa])
    assert np.allclose(back, a.as_matrix())
    out = np.empty_like(qa)
    extrapolate(qa, qb, out)
    expected = matrix_to_quat((b * (a.inv() * b)).as_matrix())
    assert np.allclose(np.abs(np.einsum("ij,ij->i", out, expected)), 1.0)


# -- the deformer's new paths -----------------------------------------------------------------


@pytest.mark.parametrize("kwargs", [{"refine": 5}, {"refine": 5, "volume": True}])
def test_identity_transforms_reproduce_the_rest_mesh(bent, kwargs):
    sc, d = bent
    d.carrier = "blend"
    for P in (d.deform({}, **kwargs), d.deform({"top": np.eye(4)})):
        assert np.abs(P - sc.mesh.vertices).max() < 1e-6
    d.carrier = "smooth"


def test_the_same_rigid_motion_of_every_handle_is_reproduced_rigidly(small_tube):
    sc = tube_scene("t", small_tube, np.eye(4))
    M = Transform(axis=(1, 1, 0), angle=120, center=(0, 0, 0.3), translation=(0.2, 0, 0)).matrix()
    d = Deformer(sc.mesh, sc.handles, carrier="blend")
    expected = sc.mesh.vertices @ M[:3, :3].T + M[:3, 3]
    for P in (d.deform({"bottom": M, "top": M}), d.deform({"bottom": M, "top": M}, refine=5)):
        assert np.abs(P - expected).max() < 1e-6


def test_refinement_energy_never_increases_and_stops_when_it_stalls(bent):
    sc, d = bent
    d.deform(sc.transforms, refine=200)
    stats = d.last_stats
    energy = np.array(stats["energy"])
    assert np.all(np.diff(energy) <= 1e-12 * energy[0])
    assert stats["iterations"] < 200 and energy[-1] < 0.8 * energy[0]


def test_the_local_step_skips_rigid_vertices_whose_spokes_are_all_rigid_and_the_result_is_the_same(bent):
    """A handle's core (rigid, every spoke to a rigid vertex) writes only rigid rows of the
    global step's right-hand side: the local step leaves it out, and a refined deform, cold and
    then warm, is the same to the bit as with every vertex visited."""
    sc, d = bent
    refiner = d.prepare_refinement()
    indptr, indices = refiner._spokes[:2]
    rigid = np.zeros(sc.mesh.n_vertices, dtype=bool)
    rigid[refiner.fixed] = True
    ring_rigid = np.array([rigid[indices[indptr[i]:indptr[i + 1]]].all() for i in range(len(rigid))])
    halves = refiner._halves
    skipped = np.setdiff1d(np.arange(len(rigid)), np.concatenate(halves))
    assert len(skipped) and np.array_equal(skipped, np.flatnonzero(rigid & ring_rigid))

    def clip():
        warm = WarmStart(restart=True)
        return [d.deform({"top": fraction(sc.transforms["top"], f / 8)}, refine=30 if f == 1 else 2, warm=warm)
                for f in range(1, 9)]

    skipping = clip()
    cut = halves[1][0]       # every vertex, cut where the halves are: each row sums in the same order
    refiner._halves = (np.arange(cut), np.arange(cut, sc.mesh.n_vertices))
    try:
        every = clip()
    finally:
        refiner._halves = halves
    for a, b in zip(skipping, every):
        np.testing.assert_array_equal(a, b)


def test_tube_bent_90_stays_round_and_bends_evenly(bent):
    sc, d = bent
    paper = tube_metrics(sc, d.deform(sc.transforms))
    m = tube_metrics(sc, d.deform(sc.transforms, refine=30, volume=True))
    assert 0.95 <= m["cs_min"] and m["cs_max"] <= 1.05
    assert abs(m["volume_change"]) <= 0.01 and m["flipped"] == 0
    assert m["curvature"] <= 2.5 < paper["curvature"]


def test_tube_bent_180_and_twisted_180_keep_their_cross_sections(small_tube):
    sc = tube_scene("tube180", small_tube, bend(180.0))
    m = tube_metrics(sc, Deformer(sc.mesh, sc.handles).deform(sc.transforms, refine=30, volume=True))
    assert m["cs_min"] >= 0.75 and m["cs_max"] <= 1.1 and abs(m["volume_change"]) <= 0.01 and m["flipped"] == 0
    sc = tube_scene("twist", small_tube, Transform(axis=(0, 0, 1), angle=180).matrix())
    d = Deformer(sc.mesh, sc.handles)
    assert tube_metrics(sc, d.deform(sc.transforms))["cs_min"] < 0.1          # the paper pinches
    assert tube_metrics(sc, d.deform(sc.transforms, refine=30))["cs_min"] >= 0.3


def test_smpl_hand_raise_has_no_flips_and_near_arap_energy():
    shared_mesh_path("human-smpl-man.obj")
    sc = scene("smpl_hand")
    d = Deformer(sc.mesh, sc.handles)
    paper = quality.report(sc.mesh.vertices, sc.mesh.faces, d.deform(sc.transforms))
    m = quality.report(sc.mesh.vertices, sc.mesh.faces, d.deform(sc.transforms, refine=30))
    assert paper["flipped"] > 0 and paper["arap_per_area"] > 0.05
    assert m["flipped"] == 0 and m["arap_per_area"] <= 0.010 and abs(m["volume_change"]) <= 0.02


def test_warm_started_animation_tracks_the_pose_with_one_iteration_per_frame(bent):
    sc, d = bent
    frames = 12
    for f in range(1, frames + 1):
        P = d.deform({"top": fraction(sc.transforms["top"], f / frames)}, refine=1, warm=f > 1)
        assert d.last_stats["iterations"] == 1 and d.last_stats["warm"] == (f > 1)
    cold = d.deform(sc.transforms, refine=30)
    warm, cold = quality.report(sc.mesh.vertices, sc.mesh.faces, P), quality.report(sc.mesh.vertices, sc.mesh.faces, cold)
    assert warm["arap_per_area"] <= 1.1 * cold["arap_per_area"] and warm["flipped"] == 0


def test_volume_is_restored_without_inflating_elsewhere(bent):
    sc, d = bent
    for refine in (0, 10):
        m = tube_metrics(sc, d.deform(sc.transforms, refine=refine, volume=True))
        assert abs(m["volume_change"]) <= 1e-6 and m["cs_max"] <= 1.1 and m["flipped"] == 0
        assert d.last_stats["volume_offset"] > 0


def test_an_open_mesh_encloses_the_volume_of_its_caps_wherever_it_stands():
    V = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    F = ConvexHull(V).simplices
    F = np.array([f if np.dot(np.cross(V[f[1]] - V[f[0]], V[f[2]] - V[f[0]]), V[f].mean(0) - 0.5) > 0
                  else f[::-1] for f in F])
    top = [k for k, f in enumerate(F) if (V[f, 2] == 1.0).all()]
    open_box = np.delete(F, top, axis=0)   # a unit box without its lid
    caps = Caps(open_box, len(V))
    assert caps.loops == 1 and len(caps.faces) == len(open_box) + 4
    for shift in ([0, 0, 0], [5.0, -3.0, 2.0]):
        assert caps.volume(V + shift) == pytest.approx(1.0)
    assert quality.signed_volume(V + [5.0, -3.0, 2.0], open_box) != pytest.approx(1.0)   # uncapped: not a volume
    assert Caps(F, len(V)).loops == 0 and Caps(F, len(V)).volume(V) == pytest.approx(1.0)


def test_volume_is_kept_on_an_open_mesh():
    mesh = Mesh.load(shared_mesh_path("hand-smpl-lowres.obj"))
    assert mesh.report.boundary_edges
    V = mesh.vertices
    up = V[:, 1] > np.quantile(V[:, 1], 0.9)
    d = Deformer(mesh, [Handle("base", np.flatnonzero(V[:, 1] < np.quantile(V[:, 1], 0.1))),
                        Handle("tip", np.flatnonzero(up))])
    M = np.eye(4)
    M[:3, :3] = rotation_matrix([0.0, 0.0, 1.0], np.radians(40))
    M[:3, 3] = V[up].mean(0) - M[:3, :3] @ V[up].mean(0) + [0.0, -0.2 * np.ptp(V[:, 1]), 0.0]
    caps = Caps(mesh.faces, mesh.n_vertices)
    rest = caps.volume(V)
    squashed = d.deform({"tip": M}, refine=2)
    kept = d.deform({"tip": M}, refine=2, volume=True)
    assert abs(caps.volume(squashed) / rest - 1) > 1e-3
    assert caps.volume(kept) / rest == pytest.approx(1.0, abs=1e-4)   # within what the strain cap lets it take
    edges = EdgeLengths(mesh)
    before, after = edges.strains(squashed), edges.strains(kept)
    assert np.all(after <= np.maximum(before, volume_module._STRAIN_CAP) + 1e-9)


def test_the_volume_correction_strains_no_edge_past_its_cap(bent, monkeypatch):
    """Pushed out along its normals where it lost area, a tube bent hard would stretch at the
    inside of the bend: the correction is cut there, and puts the volume back elsewhere."""
    sc, d = bent
    P = d.deform(sc.transforms, refine=2)
    edges = EdgeLengths(sc.mesh)
    local = VolumeKeeper(sc.mesh, d._volume_keeper().mobility, 1e-6)   # one averaging pass: most at the bend
    cap = float(np.quantile(edges.strains(P), 0.99))
    monkeypatch.setattr(volume_module, "_STRAIN_CAP", cap)
    kept, offset = local.correct(P)
    assert offset > 0 and local.caps.volume(kept) / local.rest_volume == pytest.approx(1.0, abs=1e-4)
    assert np.all(edges.strains(kept) <= np.maximum(edges.strains(P), cap) + 1e-9)
    monkeypatch.setattr(volume_module, "_STRAIN_CAP", np.inf)
    uncapped, _ = local.correct(P)
    assert np.any(edges.strains(uncapped) > np.maximum(edges.strains(P), cap) + 1e-3)


def test_the_volume_is_kept_on_a_mesh_with_an_unreferenced_vertex(bent):
    """A vertex no face uses has no area to lose (it had made every offset NaN)."""
    sc, _ = bent
    loose = Mesh(np.vstack([sc.mesh.vertices, [[9.0, 9.0, 9.0]]]), sc.mesh.faces)
    d = Deformer(loose, sc.handles)
    kept = d.deform(sc.transforms, refine=2, volume=True)
    caps = Caps(loose.faces, loose.n_vertices)
    assert np.isfinite(kept).all() and caps.volume(kept) / caps.volume(loose.vertices) == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("columns", [None, 2, 3, 4, 5])
def test_a_diffusion_averages_every_column_as_the_sparse_product_does(small_tube, columns):
    """Up to four columns go through one compiled sweep a pass; the result is the product's."""
    from engine.core.deformation.thickness import Diffusion

    spread = Diffusion(small_tube, 0.3)
    assert spread.passes > 1
    x = np.random.default_rng(0).random(small_tube.n_vertices if columns is None else (small_tube.n_vertices, columns))
    expected = x
    for _ in range(spread.passes):
        expected = spread.average @ expected
    np.testing.assert_allclose(spread(x), expected, rtol=0, atol=1e-14)


def test_offsets_that_turn_a_face_over_are_stilled_at_its_corners():
    P = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 1, 0], [9, 0, 0], [9, 0, 0], [9, 1, 0]])
    F = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])     # the last one flat
    D = np.zeros((9, 3))
    D[0] = [2.0, 2.0, 0.0]          # through the far edge: the first face turns over
    D[3] = [0.1, 0.1, 0.0]          # the second one only shrinks
    D[6] = [0.0, 0.0, 1.0]
    stilled = D.copy()
    assert volume_module._still_turned(P, stilled, 1.0, F)
    assert not stilled[:3].any() and np.array_equal(stilled[3:], D[3:])
    assert not volume_module._still_turned(P, stilled, 1.0, F)


# -- semi-rigid weights -----------------------------------------------------------------------


def band_rigidity(mesh, weights, rigidity, refine):
    """Effective rigidity ``1 - r(w)/r(0)`` of the lowest band of the top handle, bent 90 degrees."""
    z = mesh.vertices[:, 2]
    top = np.flatnonzero(z > 0.4 + 1e-9)
    band = z[top] <= 0.425 + 1e-9
    M = bend(90.0)
    target = mesh.vertices[top[band]] @ M[:3, :3].T + M[:3, 3]
    r = []
    for w in (0.0,) + tuple(weights):
        handles = [Handle("bottom", np.flatnonzero(z < -0.4 - 1e-9)), Handle("top", top, np.where(band, w, 1.0))]
        P = Deformer(mesh, handles, rigidity=rigidity).deform({"top": M}, refine=refine)
        r.append(np.linalg.norm(P[top[band]] - target, axis=1).mean())
    return 1.0 - np.array(r[1:]) / r[0]


@pytest.mark.parametrize("rigidity, refine", [("calibrated", 0), ("paint", 10)])
def test_semi_rigid_weights_mean_the_same_at_any_resolution(small_tube, rigidity, refine):
    weights = (1 / 3, 2 / 3)
    for mesh in (small_tube, tube_mesh(10_000)):
        eff = band_rigidity(mesh, (1 / 6,) + weights + (5 / 6,), rigidity, refine)
        assert np.all(np.diff(eff) > 0)
        assert np.abs(eff[1:3] - np.array(weights)).max() <= 0.1


def test_painted_weights_are_all_or_nothing_without_calibration():
    eff = band_rigidity(tube_mesh(10_000), (1 / 3,), "paint", 0)
    assert eff[0] > 0.9          # the paper's weights: 1/3 already acts rigid (issue 19)


def test_bad_options_are_coded_errors(small_tube):
    with pytest.raises(ArgumentError) as err:
        Deformer(small_tube, [Handle("a", [0])], carrier="frames")
    assert err.value.code == "bad_carrier"


def test_a_warm_start_does_not_overshoot_when_the_motion_stops():
    """A handle moving for 8 frames, then still: extrapolating the last step alone carried
    the first still frame on by a whole step (11 mm RMS from the converged shape against 3 mm
    while moving); the handles' own change corrects that."""
    mesh = tube(radius=0.1, height=1.0)
    z = mesh.vertices[:, 2]
    d = Deformer(mesh, [Handle("base", np.flatnonzero(z < -0.4)), Handle("top", np.flatnonzero(z > 0.4))])
    warm, errors = WarmStart(), []
    for f in range(14):
        T = np.eye(4)
        T[0, 3] = 0.04 * min(f, 8)
        P = d.deform({"top": T}, refine=1, warm=warm)
        converged = d.deform({"top": T}, refine=60, warm=False)
        errors.append(np.sqrt(((P - converged) ** 2).sum(axis=1).mean()))
    assert max(errors[9:]) <= 1.5 * errors[8], [round(e * 1e3, 2) for e in errors]


@pytest.mark.parametrize("restart", [False, True])
def test_a_clip_frame_whose_strain_jumps_is_solved_again_cold(bent, restart):
    """A clip's warm start (``WarmStart(restart=True)``) re-solves a frame cold when its
    largest edge strain rises by more than RESTART_RISE over the frame before, and keeps the
    lower-energy result; a drag's (``restart=False``) never does."""
    sc, d = bent
    warm = WarmStart(restart=restart)
    for f in (1, 2):   # the first frame cold and converged, as a clip's (frame_refine)
        d.deform({"top": fraction(sc.transforms["top"], f / 48)}, refine=30 if f == 1 else 1, warm=warm)
        assert "restarted" not in d.last_stats
    P = d.deform(sc.transforms, refine=1, warm=warm)   # 4 degrees to 90 in one frame
    cold = d.deform(sc.transforms, refine=30)
    energy = quality.report(sc.mesh.vertices, sc.mesh.faces, P)["arap_per_area"]
    converged = quality.report(sc.mesh.vertices, sc.mesh.faces, cold)["arap_per_area"]
    if restart:
        assert warm.stats.get("restarted") and energy <= 1.01 * converged
        assert len(warm.frames) == 1   # the next frame starts from the restart, no extrapolation
    else:
        assert "restarted" not in warm.stats and energy > 1.05 * converged


@pytest.mark.parametrize("torn, restarts", [(0.5, True), (0.7, False)])
def test_a_frame_that_tears_is_solved_again_cold_past_the_budget(bent, monkeypatch, torn, restarts):
    """With the restarts' budget spent, a warm frame whose strain rises is still solved again
    cold where it starts to tear an edge (over TORN, the frame before under it; the 90-degree
    jump of the bent tube strains 0.6), and is not where it does not."""
    import engine.core.deformation.deformer as deformer

    monkeypatch.setattr(deformer, "TORN", torn)
    sc, d = bent
    warm = WarmStart(restart=True)
    d.deform({"top": fraction(sc.transforms["top"], 1 / 48)}, refine=30, warm=warm)
    warm.restarts = 10 ** 6     # far past 1 + RESTART_SHARE of its warm frames
    P = d.deform(sc.transforms, refine=1, warm=warm)
    assert bool(warm.stats.get("restarted")) == restarts
    assert (d._largest_strain(P) < 0.5) == restarts


def test_restarts_are_budgeted_on_a_clip_that_jumps_all_along(bent):
    """A clip whose strain rises by more than RESTART_RISE every other frame is not solved
    cold every other frame: at most one restart plus RESTART_SHARE of its warm frames."""
    from engine.core.deformation.deformer import RESTART_SHARE

    sc, d = bent
    warm = WarmStart(restart=True)
    d.deform({"top": fraction(sc.transforms["top"], 1 / 48)}, refine=30, warm=warm)
    restarted = 0
    for f in range(20):
        d.deform(sc.transforms if f % 2 == 0 else {"top": fraction(sc.transforms["top"], 1 / 48)}, refine=1, warm=warm)
        restarted += bool(warm.stats.get("restarted"))
    assert 1 <= restarted <= 1 + RESTART_SHARE * 20 < 10   # unbudgeted, every frame restarts
