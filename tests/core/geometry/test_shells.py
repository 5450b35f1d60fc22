"""Many-shell characters deform as one: touching shells glued, loose shells bound (engine.core.geometry.shells)."""

import logging

import numpy as np
import pytest

from engine.core.rigging import selection as sel
from engine.core.deformation.deformer import Deformer
from engine.core.motion.gait import walk
from engine.core.rigging.handles import Handle
from engine.core.geometry.mesh import Mesh
from engine.core.geometry.shapes import tube
from engine.core.geometry.shells import nearest_points
from engine.core.poses.transforms import Transform
from engine.errors import DeformError
from tests.helpers import apply, shared_character_path



def shifted(mesh, offset):
    return mesh.vertices + np.asarray(offset, dtype=np.float64), mesh.faces


def combined(*parts):
    """One mesh of several ``(V, F)`` shells, and each shell's vertex range."""
    V, F, ranges, start = [], [], [], 0
    for P, T in parts:
        V.append(P)
        F.append(T + start)
        ranges.append(np.arange(start, start + len(P)))
        start += len(P)
    return Mesh(np.vstack(V), np.vstack(F), name="shells"), ranges


def open_tube(radius, height, resolution, split):
    """A tube without its caps, ``(V, F)``."""
    t = tube(radius, height, resolution, split)
    sides = t.faces[(t.faces >= 2).all(axis=1)]
    return t.vertices[2:], sides - 2


def dressed_mesh(sleeve=True):
    """A closed tube body with handles at both ends, an eye 0.08 off it (a rigid part), a shoe
    touching its bottom cap (glued) and, with ``sleeve``, an open sleeve 0.025 off it (a
    layer); only the body has handles. Returns the mesh, the handles and each shell's vertices."""
    body = tube(0.1, 1.0, 16, 20)
    parts = [(body.vertices, body.faces), shifted(tube(0.02, 0.04, 8, 2), (0.2, 0.0, 0.4)),
             shifted(tube(0.1, 0.1, 16, 2), (0, 0, -0.55))]
    if sleeve:
        V, F = open_tube(0.125, 0.6, 20, 12)
        parts.append((V + (0, 0, 0.05), F))
    mesh, ranges = combined(*parts)
    z = mesh.vertices[:, 2]
    in_body = np.isin(np.arange(mesh.n_vertices), ranges[0])
    handles = [Handle("base", np.flatnonzero(in_body & (z < -0.35))),
               Handle("tip", np.flatnonzero(in_body & (z > 0.3)), center=(0, 0, 0.1))]
    return mesh, handles, ranges


@pytest.fixture(scope="module")
def dressed():
    return dressed_mesh()


def turn():
    return Transform(axis=(1, 2, 0.5), angle=70.0, center=(0.1, 0.2, 0.3), translation=(0.5, -0.2, 0.3)).matrix()


@pytest.mark.parametrize("system, kind", [("least_squares", "umbrella"), ("poisson", "umbrella"),
                                          ("least_squares", "cotangent")])
@pytest.mark.parametrize("sleeve", [True, False])   # without the open sleeve the mesh is closed: volume
def test_rigid_motion_of_all_handles_moves_every_shell_rigidly_on_every_path(system, kind, sleeve):
    mesh, handles, _ = dressed_mesh(sleeve)
    d = Deformer(mesh, handles, laplacian=kind, system=system)
    M = turn()
    moves = {h.name: M for h in handles}
    expected = apply(M, mesh.vertices)
    assert np.abs(d.smooth(moves) - apply(M, d.smooth({}))).max() <= 1e-6 * mesh.bbox_diagonal
    results = [d.deform(moves), d.deform(moves, refine=1), d.deform(moves, refine=1, warm=True)]
    if not sleeve:
        results += [d.deform(moves, volume=True), d.deform(moves, refine=1, warm=True, volume=True)]
    for P in results:
        assert np.abs(P - expected).max() <= 1e-6 * mesh.bbox_diagonal


def test_the_sleeve_is_bound_as_a_layer_the_eye_rigidly_and_the_shoe_is_glued(dressed):
    mesh, handles, ranges = dressed
    shells = Deformer(mesh, handles).shells
    assert shells.free_groups == 2
    binding = shells.binding
    assert sorted(binding.vertices.tolist()) == sorted(np.concatenate([ranges[1], ranges[3]]).tolist())
    layer = {k: bool(binding.layers[binding.groups[binding.vertices == ranges[k][0]][0]]) for k in (1, 3)}
    assert layer == {1: False, 3: True}                     # the eye rigid, the sleeve a layer
    assert np.isin(shells.glue, ranges[2]).any() and np.array_equal(shells.carried, ranges[2])


def test_a_card_far_off_leaves_a_sleeve_a_layer_and_an_eye_rigid():
    """What is a layer or a small piece is a share of the solved surface's size: a loose card
    twenty body lengths away, which widens the mesh's box twenty times, changes neither (the
    sleeve 0.03 off the body, beyond the glue's reach of half its edges either way)."""
    body = tube(0.1, 1.0, 16, 20)
    sleeve = open_tube(0.13, 0.6, 20, 12)
    card = np.array([[20.0, 0, 0], [20, 1, 0], [20, 1, 1], [20, 0, 1]]), np.array([[0, 1, 2], [0, 2, 3]])
    parts = [(body.vertices, body.faces), shifted(tube(0.02, 0.04, 8, 2), (0.2, 0.0, 0.4)), sleeve]
    z = body.vertices[:, 2]
    handles = [Handle("base", np.flatnonzero(z < -0.35)), Handle("tip", np.flatnonzero(z > 0.3))]
    for mesh, ranges in (combined(*parts), combined(*parts, card)):
        binding = Deformer(mesh, handles).shells.binding
        layers = [bool(binding.layers[binding.groups[binding.vertices == ids[0]][0]]) for ids in ranges[1:]]
        assert layers[:2] == [False, True] and not any(layers[2:]), mesh.bbox_diagonal


def test_shells_without_handles_follow_a_bend_and_touching_ones_stay_together(dressed):
    mesh, handles, ranges = dressed
    d = Deformer(mesh, handles)
    V = mesh.vertices
    bend = {"tip": Transform(axis=(0, 1, 0), angle=60, center=(0, 0, 0.1), translation=(0.3, 0, 0)).matrix(),
            "base": Transform(translation=(0.3, 0, 0)).matrix()}   # a step forward, the top bent
    for refine in (0, 2):
        P = d.deform(bend, refine=refine)
        assert np.isfinite(P).all()
        travel = np.linalg.norm(P - V, axis=1)
        for part in ranges:
            assert np.linalg.norm(P[part].mean(axis=0) - V[part].mean(axis=0)) >= 0.7 * np.median(travel)
        eye = ranges[1]   # moves rigidly: its edge lengths are kept
        E = mesh.edges[np.isin(mesh.edges[:, 0], eye)]
        assert np.allclose(np.linalg.norm(P[E[:, 0]] - P[E[:, 1]], axis=1),
                           np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1), rtol=1e-9)
        assert glue_growth(d, P) <= 0.015 * np.ptp(V[:, 2])


def legs_side_by_side():
    """Two closed tubes 0.002 apart along a line (a segmented character's legs together, touching
    but not welded) and a third clear above them (the pelvis), the mesh and each shell's vertices."""
    leg = tube(0.1, 1.0, 16, 20)
    return combined(shifted(leg, (-0.101, 0, 0)), shifted(leg, (0.101, 0, 0)),
                    shifted(tube(0.2, 0.2, 16, 2), (0, 0, 0.8)))


@pytest.mark.parametrize("kin", [False, True])
def test_segments_touching_side_by_side_part_when_their_handles_are_no_kin(kin):
    """Glued, the free lower half of the leg that stays is dragged after the one that steps;
    when both leg handles hang from the pelvis (``parent``), a shell held by one handle alone
    is glued only to its kin's shells: the legs part, each rigid."""
    mesh, (left, right, pelvis) = legs_side_by_side()
    z = mesh.vertices[:, 2]
    parent = "pelvis" if kin else None
    handles = [Handle("pelvis", pelvis), Handle("left", left[z[left] > 0.15], parent=parent),
               Handle("right", right[z[right] > 0.15], parent=parent)]
    d = Deformer(mesh, handles)
    shell = mesh.component_labels
    assert len(np.unique(shell[[left[0], right[0], pelvis[0]]])) == 3
    glued = shell[d.shells.glue]
    assert len(glued) == 0 if kin else (glued[:, 0] != glued[:, 1]).all() and len(glued) >= 10
    step = Transform(translation=(0.0, 0.3, 0.0)).matrix()
    P = d.deform({"left": step})
    V = mesh.vertices
    dragged = np.abs(P[right] - V[right]).max()
    if kin:
        assert dragged <= 1e-9 and np.abs(P[left] - apply(step, V[left])).max() <= 1e-9
    else:
        assert dragged >= 0.01


def test_a_small_plate_glued_in_a_bending_zone_moves_rigidly_and_stays_on():
    """A plate touching the body where it bends, without a handle: solved through its glue,
    then fitted rigidly (:class:`engine.core.geometry.shells.Pieces`), so its own short edges
    keep their lengths while it rides the bend; where the bend is too sharp for a rigid plate
    to stay on (60 degrees over its length), it goes as far towards rigid as keeps it on."""
    from engine.core.geometry.shells import PIECE_SLACK

    body = tube(0.1, 1.0, 16, 20)
    plate = shifted(tube(0.03, 0.06, 12, 3), (0.125, 0.0, 0.0))   # its inner side on the body
    mesh, (_, plate_ids) = combined((body.vertices, body.faces), plate)
    z = mesh.vertices[:, 2]
    in_body = np.arange(mesh.n_vertices) < len(body.vertices)
    handles = [Handle("base", np.flatnonzero(in_body & (z < -0.35))),
               Handle("tip", np.flatnonzero(in_body & (z > 0.3)), center=(0, 0, 0.1))]
    d = Deformer(mesh, handles)
    assert np.array_equal(np.sort(d.shells.pieces.vertices), plate_ids)
    np.testing.assert_allclose(d.deform({}), mesh.vertices, atol=1e-9)
    V = mesh.vertices
    E = mesh.edges[np.isin(mesh.edges[:, 0], plate_ids)]
    rest = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    for angle, rigid in ((30, True), (60, False)):
        bend = {"tip": Transform(axis=(0, 1, 0), angle=angle, center=(0, 0, 0.1)).matrix()}
        for refine in (0, 2):   # the paper's solve alone leaves the plate too bent to fit
            P = d.deform(bend, refine=refine)
            assert np.abs(P[plate_ids] - V[plate_ids]).max() > 0.01                    # it rode the bend
            assert glue_growth(d, P) <= PIECE_SLACK * mesh.bbox_diagonal
        strain = np.abs(np.linalg.norm(P[E[:, 0]] - P[E[:, 1]], axis=1) / rest - 1).max()
        assert strain <= 1e-9 if rigid else strain < 0.2    # refined, without the fit: 0.10 at 30, 0.24 at 60


def glue_growth(d, P):
    """The largest growth of a glue edge's length (the distance of touching shells), mesh units."""
    g, V = d.shells.glue, d.mesh.vertices
    return float((np.linalg.norm(P[g[:, 0]] - P[g[:, 1]], axis=1) - np.linalg.norm(V[g[:, 0]] - V[g[:, 1]], axis=1))
                 .max(initial=0.0))


@pytest.mark.parametrize("system", ["least_squares", "poisson"])
def test_pin_unconstrained_holds_shells_without_handles_at_rest(dressed, system):
    mesh, handles, ranges = dressed
    d = Deformer(mesh, handles, pin_unconstrained=True, system=system)
    assert d.shells.binding is None and not np.isin(d.shells.glue, np.concatenate(ranges[1:])).any()
    P = d.deform({h.name: turn() for h in handles})
    loose = np.concatenate(ranges[1:])
    assert np.abs(P[loose] - mesh.vertices[loose]).max() <= 1e-9
    assert np.abs(P[ranges[0]] - apply(turn(), mesh.vertices[ranges[0]])).max() <= 1e-6


def test_a_mesh_without_any_handle_on_a_shell_is_refused():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 1, 0], [9, 9, 9]], float)
    mesh = Mesh(V, [[0, 1, 2], [3, 4, 5]])
    for handles in ([], [Handle("stray", [6])]):
        with pytest.raises(DeformError) as err:
            Deformer(mesh, handles)
        assert err.value.code == "unconstrained_component" and "2 shells" in err.value.message


def test_degenerate_duplicate_non_manifold_and_open_shells_deform_without_nan(caplog):
    body = tube(0.1, 1.0, 12, 10)
    F = body.faces
    a, b = F[5, 0], F[5, 1]
    apex = len(body.vertices)
    V = np.vstack([body.vertices, [[0.3, 0.0, 0.0]]])
    strip = np.array([[0.2, 0, 0.5], [0.3, 0, 0.5], [0.2, 0.1, 0.5], [0.3, 0.1, 0.52]])   # an open shell, no handle
    extra = [F[:3], [[a, b, apex]], [[0, 0, 1]], np.array([[0, 1, 2], [1, 3, 2]]) + len(V)]   # duplicates, a fin,
    faces = np.vstack([F] + extra)                                                     # a degenerate face, the strip
    with caplog.at_level(logging.WARNING):
        mesh = Mesh(np.vstack([V, strip]), faces)
    z = mesh.vertices[:, 2]
    handles = [Handle("base", np.flatnonzero(z < -0.3)), Handle("tip", np.flatnonzero((z > 0.3) & (z < 0.45)))]
    d = Deformer(mesh, handles)
    bend = {"tip": Transform(axis=(0, 1, 0), angle=50, center=(0, 0, 0)).matrix()}
    for P in (d.deform(bend), d.deform(bend, refine=3), d.deform(bend, refine=1, warm=True), d.smooth(bend)):
        assert np.isfinite(P).all()
    assert np.linalg.norm(d.deform(bend)[-4:] - mesh.vertices[-4:], axis=1).min() > 0.05   # the strip followed


def test_closest_points_on_triangles_beat_a_dense_sampling():
    rng = np.random.default_rng(3)
    A, B, C, P = (rng.normal(size=(500, 3)) for _ in range(4))
    found, bary = np.empty(500), np.empty((500, 3))
    for i in range(500):      # one triangle each: its nearest point is the one examined
        distance, triangle, near = nearest_points(np.stack([A[i], B[i], C[i]]), np.array([[0, 1, 2]]), P[i:i + 1])
        found[i], bary[i] = distance[0], near[0]
        assert triangle[0] == 0
    assert (bary >= -1e-12).all() and np.allclose(bary.sum(axis=1), 1.0)
    on = bary[:, :1] * A + bary[:, 1:2] * B + bary[:, 2:] * C
    np.testing.assert_allclose(found, np.linalg.norm(P - on, axis=1))
    samples = rng.dirichlet([1, 1, 1], size=3000)
    X = samples @ np.stack([A, B, C], axis=1)               # (500, 3000, 3)
    assert (found <= np.linalg.norm(X - P[:, None], axis=2).min(axis=1) + 1e-12).all()


# -- real characters ---------------------------------------------------------------------------


def body_handles(mesh):
    """Feet, pelvis, chest and head bands as fractions of the bounding box (y up, as the files
    have it; sideways the longer of x and z), as selection boxes over whichever shells they cross."""
    V = mesh.vertices
    lo, hi = V.min(axis=0), V.max(axis=0)
    up = 1
    side = 0 if hi[0] - lo[0] >= hi[2] - lo[2] else 2
    middle = 0.5 * (lo + hi)

    def band(a, b, half=0):
        low, high = lo - 1.0, hi + 1.0
        low[up], high[up] = lo[up] + a * (hi - lo)[up], lo[up] + b * (hi - lo)[up]
        if half > 0:
            low[side] = middle[side]
        elif half < 0:
            high[side] = middle[side]
        return sel.box(mesh, low, high)

    bands = {"left_foot": band(0, 0.06, 1), "right_foot": band(0, 0.06, -1), "pelvis": band(0.46, 0.52),
             "chest": band(0.68, 0.74), "head": band(0.93, 1.01)}
    return [Handle(name, ids) for name, ids in bands.items() if len(ids)], up, side


def walk_pose(d, up, side):
    """A walk-like step: everything 15% of the height forward, the left foot lifted 8% and
    turned 25 degrees, the chest leaning 10 degrees forward and the head nodding 10 more."""
    h = np.ptp(d.mesh.vertices[:, up])
    front = ({0, 1, 2} - {up, side}).pop()
    axis = np.eye(3)[side]
    lean = 10.0 * np.sign(np.cross(axis, np.eye(3)[up])[front])   # tops forward
    turns = {"left_foot": (25.0, 0.08 * h * np.eye(3)[up]), "chest": (lean, 0.0), "head": (2 * lean, 0.0)}
    out = {}
    for name in d.handle_names:
        angle, lift = turns.get(name, (0.0, 0.0))
        out[name] = Transform(axis=axis, angle=angle, center=d.centers[name],
                              translation=0.15 * h * np.eye(3)[front] + lift).matrix()
    return out


def character(name):
    return Mesh.load(shared_character_path(name))


@pytest.mark.parametrize("name", ["Madara_Uchiha.obj", "RobotExpressive.glb", "Kenney_female_a.glb"])
def test_a_many_shell_character_walks_and_turns_as_one(name):
    mesh = character(name)
    handles, up, side = body_handles(mesh)
    d = Deformer(mesh, handles)
    V, labels = mesh.vertices, mesh.component_labels
    h = np.ptp(V[:, up])
    M = turn()
    M[:3, 3] *= h
    rigid = {n: M for n in d.handle_names}
    for P in (d.deform(rigid), d.deform(rigid, refine=1), d.deform(rigid, refine=1, warm=True)):
        assert np.abs(P - apply(M, V)).max() <= 1e-6 * h
    pose = walk_pose(d, up, side)
    count = np.bincount(labels).astype(float)
    for P in (d.deform(pose), d.deform(pose, refine=2), d.deform(pose, refine=1, warm=True)):
        assert np.isfinite(P).all()
        travel = np.linalg.norm(P - V, axis=1)
        moved = np.stack([np.bincount(labels, weights=(P - V)[:, k]) for k in range(3)], axis=1) / count[:, None]
        assert np.linalg.norm(moved, axis=1).min() >= 0.7 * np.median(travel)
        assert glue_growth(d, P) <= 0.015 * h


def test_a_walk_of_a_many_shell_character_keeps_touching_shells_together():
    mesh = character("RobotExpressive.glb")
    handles, up, side = body_handles(mesh)
    d = Deformer(mesh, handles)
    frames = np.asarray(walk(d, "left_foot", "right_foot", steps=2, refine=1, up=np.eye(3)[up]).vertices)
    assert np.isfinite(frames).all()
    assert max(glue_growth(d, P) for P in frames) <= 0.015 * np.ptp(mesh.vertices[:, up])
