"""rig.humanoid: axes, joints, handles and walk poses; the walk they drive (issue #14)."""

import json

import numpy as np
import pytest

from engine.core.motion import walkmetrics
from engine.core.rigging.characters import biped
from engine.core.deformation.deformer import Deformer
from engine.core.export import export
from engine.core.motion import gait
from engine.core.motion.gait import walk
from engine.core.rigging.humanoid import rig_humanoid
from engine.core.geometry.mesh import Mesh
from engine.core.geometry.shapes import tube
from engine.core.poses.transforms import rotation_matrix
from engine.errors import ArgumentError, RigError
from tests.helpers import shared_mesh_path

CHECKED_JOINTS = ["hip", "knee", "ankle", "shoulder", "elbow"]


@pytest.fixture(scope="module")
def character():
    return biped()


@pytest.fixture(scope="module")
def rig(character):
    return rig_humanoid(character.mesh)


@pytest.fixture(scope="module")
def rigged(character, rig):
    d = Deformer(character.mesh, rig.handles)
    return d, rig.library(d.centers)


@pytest.fixture(scope="module")
def smpl():
    return Mesh.load(shared_mesh_path("human-smpl-man.obj"))


def test_biped_axes_and_joints_are_found(character, rig):
    np.testing.assert_allclose(rig.frame.up, [0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(rig.frame.front, [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(rig.frame.left, [1, 0, 0], atol=1e-9)   # the biped's left is +x
    for side in ("left", "right"):
        for joint in CHECKED_JOINTS:
            name = f"{side}_{joint}"
            assert np.linalg.norm(rig.joints[name] - character.joints[name]) < 0.035, name


def test_a_mesh_without_a_skin_rigs_from_its_geometry(rig):
    assert rig.source == "geometry" and rig.to_dict()["source"] == "geometry"


def test_handles_are_disjoint_and_leave_the_joints_free(character, rig):
    V = character.mesh.vertices
    names = {h.name for h in rig.handles}
    assert {"pelvis", "chest", "head"} <= names
    assert all(f"{s}_{p}" in names for s in ("left", "right")
               for p in ("foot", "shin", "thigh", "hand", "forearm", "upper_arm"))
    owner = np.zeros(len(V), dtype=int)
    for h in rig.handles:
        assert not owner[h.vertices].any(), f"{h.name} overlaps another handle"
        owner[h.vertices] = 1
    for side in ("left", "right"):
        for joint in ("hip", "knee", "ankle", "shoulder", "elbow"):
            d = np.linalg.norm(V - rig.joints[f"{side}_{joint}"], axis=1)
            assert not owner[d < d.min() + 0.01].any(), f"the {side} {joint} is left free"
    np.testing.assert_allclose(rig.handles[[h.name for h in rig.handles].index("left_shin")].center,
                               rig.joints["left_knee"])


def _handle_gaps(mesh, handles):
    """Shortest distance between vertices of two different handles, fraction of the height."""
    from scipy.spatial import cKDTree

    label = np.full(mesh.n_vertices, -1)
    for k, h in enumerate(handles):
        label[h.vertices] = k
    ids = np.flatnonzero(label >= 0)
    d, j = cKDTree(mesh.vertices[ids]).query(mesh.vertices[ids], k=min(64, len(ids)))
    other = label[ids][j] != label[ids][:, None]
    return d[other].min() / np.ptp(mesh.vertices[:, 1])


def test_handles_of_touching_parts_are_kept_apart(character, rig, smpl):
    """SMPL's inner thighs touch at the crotch: its thigh handles shared edges there and a
    walk tore them apart (strain 3.5). Every two handles now keep HANDLE_GAP between them."""
    from engine.core.rigging.humanoid import HANDLE_GAP

    for mesh, handles in ((character.mesh, rig.handles), (smpl, rig_humanoid(smpl).handles)):
        assert _handle_gaps(mesh, handles) >= 0.99 * HANDLE_GAP
        a, b = mesh.edges.T
        label = np.full(mesh.n_vertices, -1)
        for k, h in enumerate(handles):
            label[h.vertices] = k
        assert not ((label[a] >= 0) & (label[b] >= 0) & (label[a] != label[b])).any()


def test_thigh_handles_keep_the_wider_gap_of_parts_that_share_no_joint(smpl):
    """The two thighs share no joint: their handles keep UNJOINED_GAP apart at the crotch,
    while a thigh and its shin, which meet at the knee, keep only HANDLE_GAP."""
    from engine.core.rigging.humanoid import HANDLE_GAP, UNJOINED_GAP

    handles = {h.name: h for h in rig_humanoid(smpl).handles}
    thighs = [handles["left_thigh"], handles["right_thigh"]]
    assert _handle_gaps(smpl, thighs) >= 0.99 * UNJOINED_GAP
    assert _handle_gaps(smpl, [handles["left_thigh"], handles["left_shin"]]) >= 0.99 * HANDLE_GAP
    assert _handle_gaps(smpl, [handles["left_forearm"], handles["left_hand"]]) < UNJOINED_GAP


def test_segments_side_by_side_keep_no_gap_between_unjoined_handles():
    """Two parts that share no joint, each on its own shell (a segmented character's feet 0.01
    of the height apart), see no gap between them; on one shell (the crotch) they keep it."""
    from engine.core.rigging.humanoid import _alone, _other_distance

    P = np.array([[0.0, 0, 0], [0.01, 0, 0], [1.0, 0, 0], [1.01, 0, 0]])
    label = np.array([0, 1, 0, 1])
    others = ~np.eye(2, dtype=bool)
    apart_shells = np.array([0, 1, 2, 2])      # the first pair on two shells, the second on one
    alone = _alone(apart_shells, label)
    assert alone.tolist() == [True, True, False, False]
    np.testing.assert_allclose(_other_distance(P, label, others, alone), [1.01, 0.99, 0.01, 0.01])
    np.testing.assert_allclose(_other_distance(P, label, others), [0.01, 0.01, 0.01, 0.01])


def test_the_rigs_handles_hang_from_their_parents_up_to_the_pelvis(rig):
    """Each handle names the one it hangs from (``Handle.parent``), so the deformer glues a
    segment only to its kin's: a foot's chain runs shin, thigh, pelvis; a hand's up to the chest."""
    handles = {h.name: h for h in rig.handles}
    assert handles["pelvis"].parent is None
    for name, h in handles.items():
        at = h
        for _ in range(len(handles)):
            at = handles[at.parent] if at.parent is not None else at
        assert at.name == "pelvis", name
    assert handles["left_foot"].parent == "left_shin" and handles["right_hand"].parent == "right_forearm"
    assert handles["left_upper_arm"].parent == "chest" and handles["head"].parent == "chest"


def test_handle_rims_are_tapered_so_bends_spread_into_them(character, rig, rigged):
    from engine.core.motion.gait import sole_vertex, _toe_vertex
    from engine.core.rigging.humanoid import TAPER

    mesh, width = character.mesh, TAPER * rig.frame.height
    free = np.ones(mesh.n_vertices, dtype=bool)
    for h in rig.handles:
        free[h.vertices] = False
    for h in rig.handles:   # the root and the feet too
        d = np.linalg.norm(mesh.vertices[h.vertices][:, None] - mesh.vertices[free][None], axis=2).min(axis=1)
        np.testing.assert_allclose(h.weights, np.minimum(1, d / min(width, d.max() / 2)), atol=1e-12)
        assert h.weights.min() > 0 and h.weights.max() == 1 and (h.weights < 1).any(), h.name
        if h.name.endswith("_foot"):   # what a walk plants stays rigid
            weight = dict(zip(h.vertices.tolist(), h.weights))
            sole = sole_vertex(mesh.vertices, h, rig.frame.up)
            assert weight[sole] == 1 and weight[_toe_vertex(mesh.vertices, h, rig.frame.front, sole)] == 1, h.name
    d, lib = rigged
    clip = walk(d, **{**rig.walk_options(), "library": lib, "steps": 2}, refine=2)
    assert not clip.strained and clip.max_strain < 0.3 and clip.max_foot_slide <= 1e-3


def test_a_shell_a_handle_holds_whole_is_rigid_not_a_rim():
    """A plate lying on a limb inside its handle: its vertices are nearest the skin beneath,
    outside the handle, but the plate is no rim of the limb (Madara's hip plates)."""
    from engine.core.rigging.humanoid import tapered

    limb = tube(0.1, 1.0, 16, 20)
    plate = tube(0.03, 0.06, 12, 3).vertices + (0.13, 0.0, 0.16)   # 0.03 from the rim's edge
    V = np.vstack([limb.vertices, plate])
    shells = np.repeat([0, 1], [len(limb.vertices), len(plate)])
    ids = np.flatnonzero((V[:, 2] > 0.1) & ((shells == 1) | (V[:, 2] < 0.35)))
    alone = tapered(V, ids, 0.05)
    held = tapered(V, ids, 0.05, shells)
    on_plate = shells[ids] == 1
    assert (alone[on_plate] < 1).any() and (held[on_plate] == 1).all()
    np.testing.assert_array_equal(held[~on_plate], alone[~on_plate])   # the limb's own rim as before
    assert (held[~on_plate] < 1).any()


def test_a_small_shell_across_a_handles_border_rides_whole_as_a_rigid_piece(character, rig):
    """A knot sunk into the thigh where its handle ends: the handle would hold part of it and
    the free zone stretch the rest (Madara's belt knots); it is left out and moves rigidly."""
    from engine.core.deformation.quality import EdgeLengths

    body, H = character.mesh, rig.frame.height
    thigh = np.zeros(body.n_vertices, dtype=bool)
    thigh[next(h for h in rig.handles if h.name == "left_thigh").vertices] = True
    e = body.edges
    border = np.unique(e[thigh[e[:, 0]] & ~thigh[e[:, 1]], 0])
    at = body.vertices[border[np.argmax(body.vertices[border] @ rig.frame.front)]]
    knot = tube(0.02 * H, 0.04 * H, 8, 4)
    mesh = Mesh(np.vstack([body.vertices, knot.vertices + at]), np.vstack([body.faces, knot.faces + body.n_vertices]))
    knotted = rig_humanoid(mesh)
    on_knot = np.arange(body.n_vertices, mesh.n_vertices)
    held = [np.isin(on_knot, h.vertices).sum() for h in knotted.handles]
    assert set(held) <= {0, len(on_knot)}, held
    d = Deformer(mesh, knotted.handles)
    clip = walk(d, steps=2, refine=2, **{**knotted.walk_options(), "library": knotted.library(d.centers)})
    edges = EdgeLengths(mesh)
    knot_edges = np.isin(edges.a, on_knot)
    assert max(edges.strains(P)[knot_edges].max() for P in clip.vertices) < 1e-3
    travel = np.linalg.norm(clip.vertices[-1] - clip.vertices[0], axis=1)
    assert travel[on_knot].mean() > 0.7 * np.median(travel)


def test_poses_are_plain_editable_data(rig, rigged):
    d, lib = rigged
    json.dumps(rig.to_dict())
    assert {"left_hip_flexion", "left_knee_flexion", "left_ankle_plantarflexion", "right_hip_flexion"} <= set(lib.names)
    P = d.deform(lib.blend({"left_knee_flexion": 1.0}))
    foot = [h for h in d.handles if h.name == "left_foot"][0].vertices
    assert P[foot, 1].mean() > d.mesh.vertices[foot, 1].mean() + 0.1, "a knee lift raises the foot"
    own = rig.library(d.centers)                # an ordinary library: users may edit it
    own.delete("right_ankle_plantarflexion")    # (a copy: the module's walks need every pose)
    assert "right_ankle_plantarflexion" not in own and "right_ankle_plantarflexion" in lib


def test_the_knee_pose_bends_the_knee_it_names(rig, rigged):
    d, lib = rigged
    P = d.deform(lib.blend({"left_knee_flexion": 1.0}))[None]
    joints = [rig.joints[f"{side}_{j}"] for side in ("left", "right") for j in ("hip", "knee", "ankle")]
    left = walkmetrics.knee_angles(d.mesh.vertices, P, *joints[:3])[0]
    right = walkmetrics.knee_angles(d.mesh.vertices, P, *joints[3:])[0]
    assert 40 < left < 80 and abs(right) < 2   # the 60-degree pose, measured through tapered rims


def test_unknown_pose_amplitudes_are_refused(character):
    with pytest.raises(ArgumentError) as err:
        rig_humanoid(character.mesh, amplitudes={"elbow_flexion": 10})
    assert err.value.code == "rig_bad_amplitudes"


def test_pose_walk_bends_the_knees_and_keeps_the_feet_planted(rig, rigged):
    d, lib = rigged
    clip = walk(d, library=lib, steps=2, **rig.walk_options())
    # unrefined, the first swing strains over the limit: the knee trades down to STRAINED_KNEE_DEG
    assert clip.knee_flexion >= 32 and (clip.knee_flexions >= 30).all()
    assert clip.max_foot_slide <= 1e-3
    assert clip.max_folded_faces == 0
    assert clip.strained == (clip.max_strain > 0.3)
    pelvis = [h for h in d.handles if h.name == "pelvis"][0].vertices
    body = clip.vertices[-1, pelvis].mean(axis=0) - clip.vertices[0, pelvis].mean(axis=0)
    feet = clip.points[-1, :2].mean(axis=0) - clip.points[0, :2].mean(axis=0)
    assert body[2] == pytest.approx(feet[2], rel=0.05)
    facts = clip.facts()
    json.dumps(facts)
    assert facts["knee_flexion"] == clip.knee_flexion and facts["loop_error"] is None
    assert clip.warnings == [] and facts["warnings"] == []


def test_a_walk_whose_knees_do_not_bend_says_so(character):
    """Knee poses that do not bend the knee (here of amplitude 0; a digitigrade mech's legs,
    bending another way, walked at 0 degrees with nothing said) leave the legs stiff."""
    rig = rig_humanoid(character.mesh, amplitudes={"knee_flexion": 0.0})
    d = Deformer(character.mesh, rig.handles)
    clip = walk(d, library=rig.library(d.centers), steps=2, **rig.walk_options())
    assert clip.knee_flexion < gait.STIFF_KNEE_DEG
    assert len(clip.warnings) == 1 and "knees barely bend" in clip.warnings[0]
    assert clip.facts()["warnings"] == clip.warnings


def test_a_refined_walk_is_strain_limited_with_its_feet_still_planted(rig, rigged, monkeypatch):
    """Limited at a limit lower than its strain, a refined walk's frames come within it by small
    moves, the same gait otherwise, its feet held where they were."""
    from engine.core.motion import animation, gait

    d, lib = rigged
    monkeypatch.setattr(gait, "strain_limited", lambda deformer, frames, limit, cancel=None: np.zeros(len(frames), bool))
    raw = walk(d, library=lib, steps=2, refine=2, **rig.walk_options())
    lower = 0.8 * raw.max_strain
    monkeypatch.setattr(gait, "strain_limited",
                        lambda deformer, frames, limit, cancel=None: animation.strain_limited(deformer, frames, lower, cancel))
    limited = walk(d, library=lib, steps=2, refine=2, **rig.walk_options())
    assert limited.max_strain <= lower < raw.max_strain
    assert np.abs(limited.vertices - raw.vertices).max() <= 0.01 * d.mesh.bbox_diagonal
    assert limited.max_foot_slide <= 1e-3 and limited.max_folded_faces == 0


def test_a_trailing_foot_rolls_onto_its_toe_before_it_swings(rig, rigged):
    """Heel-off: the leg of a foot left behind reaches it by the foot's roll, not by the body
    sinking; the front of the sole stays on the ground."""
    d, lib = rigged
    clip = walk(d, library=lib, steps=2, **rig.walk_options())
    V, up, front = d.mesh.vertices, rig.frame.up, rig.frame.front
    heel_rises = []
    for foot, name in enumerate(("left_foot", "right_foot")):
        h = next(x for x in d.handles if x.name == name)
        ids = h.vertices[h.weights > 0]
        bottom = ids[V[ids] @ up <= (V[ids] @ up).min() + 0.1 * np.ptp(V[ids] @ up)]
        along = V[bottom] @ front
        toe, heel = bottom[along >= np.quantile(along, 0.9)], bottom[along <= np.quantile(along, 0.1)]
        planted = clip.stance[:, foot]
        for f in np.flatnonzero(planted[:-1] & ~planted[1:]):    # last planted frame of a stance
            P = clip.vertices[f]
            assert abs(((P[toe] - V[toe]) @ up).mean()) < 1e-3   # the toe stays down
            heel_rises.append(((P[heel] - V[heel]) @ up).mean())
    assert max(heel_rises) > 5e-3 and clip.max_foot_slide <= 1e-3


def test_in_place_walk_loops(rig, rigged, tmp_path):
    d, lib = rigged
    said = []
    clip = walk(d, library=lib, steps=2, in_place=True, **rig.walk_options(),
                progress=lambda fraction, f, message: said.append(message))
    assert clip.loop_error <= 1e-4
    assert said[-1] == "closing the cycle" and said[-2] == f"frame {clip.frames}/{clip.frames}"   # as it holds
    span = np.ptp(clip.vertices[:, :, 2].mean(axis=1))
    assert span < 0.05, "the body's travel is removed"
    assert clip.looped.shape == (clip.frames + 1,) + clip.vertices.shape[1:]
    assert export(tmp_path / "loop.glb", d.mesh.faces, clip.looped, clip.fps)[0].stat().st_size > 0


def test_direct_walk_carries_every_driven_handle_with_the_body(character, rig):
    keep = ("left_foot", "right_foot", "pelvis", "head", "left_hand", "right_hand")
    d = Deformer(character.mesh, [h for h in rig.handles if h.name in keep])
    # refined: the paper's solve alone, with no leg handle between the tapered feet and the
    # pelvis, strains the biped's leg at knee height by 0.95 once the feet close (0.18 refined)
    clip = walk(d, "left_foot", "right_foot", steps=2, root="pelvis", refine=1)
    head = [h for h in d.handles if h.name == "head"][0].vertices
    pelvis = [h for h in d.handles if h.name == "pelvis"][0].vertices
    travel = lambda ids: clip.vertices[-1, ids, 2].mean() - clip.vertices[0, ids, 2].mean()  # noqa: E731
    assert travel(head) == pytest.approx(travel(pelvis), rel=1e-3)
    assert clip.knee_flexion is None, "no joints given"
    stuck = walk(d, "left_foot", "right_foot", steps=2, root="pelvis", handles=["pelvis"])
    assert stuck.strained, "handles left out of `handles` stay at rest, and the clip says so"
    assert clip.max_strain < 0.3 * stuck.max_strain


def test_smpl_rig_in_any_unit_and_orientation(smpl):
    rig = rig_humanoid(smpl)
    np.testing.assert_allclose(rig.frame.up, [0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(rig.frame.front, [0, 0, 1], atol=1e-9)
    assert set(rig.hold) == {"arms_down"}, "a T-pose gets its arms lowered for walking"
    R = rotation_matrix(np.array([1.0, 0, 0]), np.pi / 2)           # y up -> z up
    turned = Mesh(100.0 * smpl.vertices @ R.T, smpl.faces)           # centimetres
    other = rig_humanoid(turned)
    np.testing.assert_allclose(other.frame.up, R @ [0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(other.frame.front, R @ [0, 0, 1], atol=1e-9)
    for name in ("left_knee", "right_hip", "left_shoulder", "right_elbow", "neck"):
        assert np.linalg.norm(other.joints[name] - 100.0 * R @ rig.joints[name]) < 1.0, name  # 1 cm
    assert rig.joints["left_hip"][0] > 0 > rig.joints["right_hip"][0], "SMPL's left is +x"


def test_smpl_walks_in_pose_mode_with_planted_feet_and_a_closed_loop(smpl):
    rig = rig_humanoid(smpl)
    d = Deformer(smpl, rig.handles)
    options = {**rig.walk_options(), "library": rig.library(d.centers), "steps": 2}
    clip = walk(d, **options)
    assert clip.knee_flexion >= 35 and clip.max_foot_slide <= 1e-3
    refined = walk(d, refine=2, **options)             # what walk jobs run by default
    assert refined.max_strain < 0.45 and refined.max_folded_faces <= 3   # 3.46 with touching thighs
    loop = walk(d, in_place=True, **options)
    assert loop.loop_error <= 1e-4


@pytest.mark.parametrize("kwargs, code", [({}, "rig_not_humanoid"), ({"up": (0, 0, 0)}, "rig_bad_axis")])
def test_non_humanoids_raise_coded_errors(kwargs, code):
    with pytest.raises(RigError) as err:
        rig_humanoid(tube(), **kwargs)
    assert err.value.code == code


def test_front_parallel_to_up_is_refused(character):
    with pytest.raises(RigError) as err:
        rig_humanoid(character.mesh, up=(0, 1, 0), front=(0, 2, 0))
    assert err.value.code == "rig_bad_axis"


def _armless_leaning(character, lean):
    """The biped without its arms, everything above the pelvis sheared forward by ``lean``
    times its height above it (0: upright)."""
    V, F = character.mesh.vertices.copy(), character.mesh.faces
    arm = np.zeros(len(V), dtype=bool)
    for side in ("left", "right"):
        for part in ("upper_arm", "forearm", "hand"):
            arm[character.regions[f"{side}_{part}"]] = True
    faces = F[~arm[F].any(axis=1)]
    used = np.unique(faces)
    renumber = np.full(len(V), -1)
    renumber[used] = np.arange(len(used))
    above = V[:, 1] > character.joints["pelvis"][1]
    V[above, 2] += lean * (V[above, 1] - character.joints["pelvis"][1])
    return Mesh(V[used], renumber[faces])


def test_a_trunk_leaning_like_an_animals_gets_no_hanging_arms(character):
    """With no arms to find, an upright trunk gets arms hanging by proportion; one whose centre
    drifts more than LYING_DRIFT of the height from waist to chest (a body leaning 63 degrees
    forward over its legs, as a dinosaur's or a kangaroo's) is no humanoid's."""
    assert rig_humanoid(_armless_leaning(character, 0.0)).notes
    with pytest.raises(RigError) as err:
        rig_humanoid(_armless_leaning(character, 2.0))
    assert err.value.code == "rig_no_arms"


def test_a_body_whose_neck_is_not_over_its_hips_is_refused_unless_its_joints_are_given(character, rig):
    """Everything above the pelvis sheared forward 45 degrees (a bird's body, a rider seated on a
    bike: both were walked, the rider at strain 3.7): refused with the reason; leaned half as far
    (a hunched warrior) it still rigs, and with every joint given nothing is checked."""
    V, up = character.mesh.vertices, rig.frame.up
    def sheared(k):
        return V + np.maximum(V @ up - rig.joints["pelvis"] @ up, 0.0)[:, None] * k * rig.frame.front
    with pytest.raises(RigError) as err:
        rig_humanoid(Mesh(sheared(1.0), character.mesh.faces))
    assert err.value.code == "rig_not_humanoid" and "off the pelvis" in str(err.value)
    assert rig_humanoid(Mesh(sheared(0.3), character.mesh.faces)).source == "geometry"
    moved = {name: p + max(p @ up - rig.joints["pelvis"] @ up, 0.0) * rig.frame.front for name, p in rig.joints.items()}
    assert rig_humanoid(Mesh(sheared(1.0), character.mesh.faces), joints=moved).source == "user"


def test_planted_feet_stay_on_their_marks_where_the_legs_poses_cannot_reach(rig, rigged):
    """Knees and ankles held straight (a box leg has no knee): the search alone leaves the
    planted foot off its mark as the body passes over it (0.3 % of the height); the walk
    snaps it back."""
    d, lib = rigged
    options = rig.walk_options()
    for side in ("left", "right"):
        for kind in ("knee_flexion", "ankle_plantarflexion"):
            options["bounds"][f"{side}_{kind}"] = [0.0, 0.0]
    clip = walk(d, library=lib, steps=2, **options)
    height = rig.frame.height
    assert clip.max_foot_slide <= 1e-4 * height
    swing_error = np.linalg.norm(clip.points[:, :2] - clip.targets[:, :2], axis=2)[~clip.stance]
    assert swing_error.max() > 1e-3 * height          # the legs really cannot reach


def test_a_walk_strained_at_its_first_swing_trades_knee_bend_for_strain(rig, rigged, monkeypatch):
    """Unrefined, the biped's first swing strains 0.37, over the limit: the lift comes down
    until the knee bends ``STRAINED_KNEE_DEG``, kept because it strains less there. Under a
    limit it meets, the walk bends its knee as aimed."""
    d, lib = rigged
    options = {**rig.walk_options(), "library": lib, "steps": 2}
    traded = walk(d, **options)
    monkeypatch.setattr(walkmetrics, "STRAIN_LIMIT", 1.0)
    aimed = walk(d, **options)
    assert aimed.knee_flexions[0] == pytest.approx(options["swing_knee"], abs=3.0)
    assert traded.knee_flexions[0] == pytest.approx(gait.STRAINED_KNEE_DEG, abs=3.0)
    assert traded.knee_flexions[0] < aimed.knee_flexions[0] - 3 and traded.max_strain < aimed.max_strain
    assert traded.max_foot_slide <= 1e-3


def test_a_walk_aiming_its_knees_lowers_or_raises_its_lift(rig, rigged, monkeypatch):
    """``swing_knee``: the biped's first swing bends the knee about 45 degrees at the rig's
    lift; aimed at 38 the lift comes down and the knee lands near 38, aimed a little above its
    bend the walk is the one without an aim, and aimed far above it the lift rises (the biped's
    strain allows it)."""
    d, lib = rigged
    options = {**rig.walk_options(), "library": lib, "steps": 2}
    limit = walkmetrics.STRAIN_LIMIT
    monkeypatch.setattr(walkmetrics, "STRAIN_LIMIT", 1.0)     # unrefined walks strain more
    free = walk(d, **{**options, "swing_knee": None})
    first = free.knee_flexions[0]
    assert first > 42
    seen = []
    aimed = walk(d, **{**options, "swing_knee": 38.0}, progress=lambda f, k, m: seen.append((f, m)))
    assert aimed.knee_flexions[0] == pytest.approx(38.0, abs=3.0)
    probing = [f for f, m in seen if m.startswith("aiming the knees")]
    assert probing and set(probing) == {0.0} and seen[-1][0] == 1.0     # the probe reported, at 0
    assert aimed.max_foot_slide <= 1e-3 and (aimed.knee_flexions < free.knee_flexions).all()
    above = walk(d, **{**options, "swing_knee": first + 4})
    np.testing.assert_array_equal(above.vertices, free.vertices)
    # aimed 8 degrees higher, unrefined: the raised probe's strain rises 0.08 (0.51 -> 0.58), more
    # than RAISE_SLACK allows, so the lift stays; with a slack of 1 it rises
    assert walk(d, **{**options, "swing_knee": first + 8}).knee_flexions[0] == first
    slack = gait.RAISE_SLACK
    monkeypatch.setattr(gait, "RAISE_SLACK", 1.0)
    assert walk(d, **{**options, "swing_knee": first + 8}).knee_flexions[0] > first + 3
    monkeypatch.setattr(gait, "RAISE_SLACK", slack)
    # refined, the probes are strain-limited as the walk is, and a raise within the limit is kept:
    # under a limit of 0.25 the raised probe strains 0.26 as solved, within it once limited
    assert limit == 0.3
    monkeypatch.setattr(walkmetrics, "STRAIN_LIMIT", 0.25)
    refined = {**options, "refine": 2}
    base = walk(d, **{**refined, "swing_knee": None})
    raised = walk(d, **{**refined, "swing_knee": base.knee_flexions[0] + 8})
    assert raised.knee_flexions[0] > base.knee_flexions[0] + 3 and raised.max_strain <= 0.25


def test_legs_standing_off_the_up_a_gltf_declares_are_refused_unless_up_is_given(character, tmp_path):
    """A glTF stands on +Y: a pair of legs found on another axis is a horse's along its body or a
    seated driver's thighs (both were rigged and walked). The same mesh from an OBJ, which
    declares no up, rigs standing on +Z; the glTF does too with that up given."""
    V = character.mesh.vertices @ rotation_matrix([1.0, 0.0, 0.0], np.pi / 2).T      # +Y -> +Z
    lying = Mesh(V, character.mesh.faces)
    lying.save(tmp_path / "lying.glb")
    lying.save(tmp_path / "lying.obj")
    glb = Mesh.load(tmp_path / "lying.glb")
    assert glb.file_up.tolist() == [0.0, 1.0, 0.0] and Mesh.load(tmp_path / "lying.obj").file_up is None
    with pytest.raises(RigError) as err:
        rig_humanoid(glb)
    assert err.value.code == "rig_not_humanoid" and "declares" in str(err.value) and "up=" in str(err.value)
    assert np.allclose(rig_humanoid(Mesh.load(tmp_path / "lying.obj")).frame.up, [0, 0, 1])
    assert np.allclose(rig_humanoid(glb, up=(0, 0, 1)).frame.up, [0, 0, 1])
