"""rig.humanoid's geometric path on characters as they come (issue 27): many shells, props,
arms down, low poly, robes; the generated biped made so, and the real files when present."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from engine.core.rigging.characters import biped
from engine.core.rigging.humanoid import _closed_body, rig_humanoid
from engine.core.geometry.mesh import Mesh
from engine.core.geometry.sections import Slicer
from engine.core.geometry.shapes import tube
from engine.core.poses.transforms import rotation_matrix
from engine.errors import RigError
from tests.helpers import shared_character_path, shared_mesh_path

PARTS = ["pelvis", "chest", "head"] + [f"{s}_{p}" for s in ("left", "right")
                                       for p in ("thigh", "shin", "foot", "upper_arm", "forearm", "hand")]


@pytest.fixture(scope="module")
def character():
    return biped()


def joined(*shells):
    """One mesh of several ``(V, F)`` shells."""
    offsets = np.cumsum([0] + [len(V) for V, _ in shells[:-1]])
    return Mesh(np.vstack([V for V, _ in shells]), np.vstack([F + o for (_, F), o in zip(shells, offsets)]))


def hull(P):
    """The closed convex shell around points ``P (k,3)``."""
    return P, ConvexHull(P).simplices.astype(np.int64)


def ellipsoid(centre, radii, k=10):
    u, v = np.meshgrid(np.linspace(0.1, np.pi - 0.1, k), np.linspace(0, 2 * np.pi, 2 * k, endpoint=False))
    P = np.stack([np.sin(u) * np.cos(v), np.cos(u), np.sin(u) * np.sin(v)], axis=-1).reshape(-1, 3)
    return hull(centre + radii * np.vstack([P, [[0, 1, 0], [0, -1, 0]]]))


def cylinder(a, b, radius, k=12):
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    ring = radius * np.stack([np.cos(t), np.zeros(k), np.sin(t)], axis=1)     # a rod along y
    return hull(np.vstack([ring + a, ring + b]))


def with_eyes_and_shoes(c):
    """The biped with two eyes half sunk in its face and two shoes around its feet, all separate shells."""
    j = c.joints
    eyes = [ellipsoid(np.array([x, 1.68, 0.09]), 0.018) for x in (0.035, -0.035)]
    shoes = [ellipsoid(0.5 * (j[f"{s}_heel"] + j[f"{s}_toe"]) * (1, 0, 1) + (0, 0.045, 0), np.array([0.06, 0.05, 0.14]))
             for s in ("left", "right")]
    return joined((c.mesh.vertices, c.mesh.faces), *eyes, *shoes)


def with_spear(c, down=0.6, up=1.0, radius=0.015):
    """The biped holding a spear upright in its left hand (a separate shell through the hand),
    from ``down`` below the grip to ``up`` above it, metres."""
    grip = 0.6 * c.joints["left_fingertip"] + 0.4 * c.joints["left_wrist"]
    return joined((c.mesh.vertices, c.mesh.faces), cylinder(grip - (0, down, 0), grip + (0, up, 0), radius))


def arms_lowered(c, degrees=35.0):
    """The biped with its arms turned ``degrees`` further down about the front axis (from 40 to 5
    degrees off vertical: the hands beside the thighs), blended in over the shoulder."""
    V = c.mesh.vertices.copy()
    for side, sign in (("left", 1), ("right", -1)):
        ids = c.regions[f"{side}_arm"]
        s = c.joints[f"{side}_shoulder"]
        w = np.clip((np.linalg.norm(V[ids] - s, axis=1) - 0.02) / 0.12, 0, 1)
        R = np.array([rotation_matrix(np.array([0, 0, -sign]), np.radians(degrees) * x) for x in w])
        V[ids] = s + np.einsum("nij,nj->ni", R, V[ids] - s)
    return Mesh(V, c.mesh.faces)


def with_robe(c, hem=0.40):
    """The biped in a solid robe (a closed shell) flaring from the waist to ``hem`` metres above
    the floor: the legs show only below the hem. (A single-layer open robe is thinner than the
    proxy's cells and leaves the legs inside it to be seen.)"""
    return joined((c.mesh.vertices, c.mesh.faces), hull(_robe_rings(hem)))


def _robe_rings(hem):
    """``(96,3)`` a robe's rings at the waist and at ``hem`` metres above the floor."""
    t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    return np.vstack([np.stack([rx * np.cos(t), np.full(48, h), rz * np.sin(t)], axis=1)
                      for h, rx, rz in ((0.98, 0.19, 0.13), (hem, 0.30, 0.20))])


def with_train(c, length=0.9):
    """The biped in a solid robe to the floor whose train lies on the floor behind it, ``length``
    metres from the heels: one shell, its floor patch running from the toes to the train's end."""
    end = np.array([[x, y, -length] for x in (-0.2, 0.2) for y in (0.0, 0.03)])
    return joined((c.mesh.vertices, c.mesh.faces), hull(np.vstack([_robe_rings(0.0), end])))


def with_dress(c):
    """The biped in a single-layer dress, an open tube from the waist to the floor."""
    t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    h = np.linspace(0.98, 0.02, 16)
    rx, rz = np.interp(h, [0.02, 0.98], [0.34, 0.19]), np.interp(h, [0.02, 0.98], [0.26, 0.13])
    P = np.stack([rx[:, None] * np.cos(t), np.broadcast_to(h[:, None], (16, 48)), rz[:, None] * np.sin(t)], -1)
    i, k = np.meshgrid(np.arange(15), np.arange(48), indexing="ij")
    a, b = i * 48 + k, i * 48 + (k + 1) % 48
    F = np.concatenate([np.stack([a, a + 48, b], -1), np.stack([b, a + 48, b + 48], -1)]).reshape(-1, 3)
    return joined((c.mesh.vertices, c.mesh.faces), (P.reshape(-1, 3), F))


def _limb_handle_distances(mesh, rig):
    """``[(handle, (k,) distances of its vertices to its limb's bones)]`` over the rig's limb handles."""
    from engine.core.rigging.humanoid import _LIMB_BONES, _to_segment

    out = []
    for h in rig.handles:
        side, part = h.name.split("_", 1) if "_" in h.name else (None, h.name)
        if part in _LIMB_BONES:
            out.append((h, np.min([_to_segment(mesh.vertices[h.vertices], rig.joints[f"{side}_{a}"],
                                               rig.joints[f"{side}_{b}"]) for a, b in _LIMB_BONES[part]], axis=0)))
    return out


def assert_plausible(rig):
    """Joints a humanoid could have: legs and spine stacked in order, hips below the navel,
    shoulders above the elbows, each side's joints on its side, left = up x front."""
    f, H = rig.frame, rig.frame.height
    q = {k: f.coords(v)[0] for k, v in rig.joints.items()}
    np.testing.assert_allclose(f.left, np.cross(f.up, f.front), atol=1e-12)
    assert q["neck"][1] > q["chest"][1] > q["spine"][1] > q["pelvis"][1]
    for side, sign in (("left", 1), ("right", -1)):
        height = {j: q[f"{side}_{j}"][1] for j in ("hip", "knee", "ankle", "shoulder", "elbow")}
        assert 0.6 * H > height["hip"] > height["knee"] > height["ankle"] > 0, (side, height)
        assert height["shoulder"] > height["elbow"] - 0.02 * H, side
        for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist", "fingertip"):
            assert sign * (q[f"{side}_{j}"][0] - q["pelvis"][0]) > 0, f"{side}_{j} is on the wrong side"


def assert_every_part_has_a_handle(mesh, rig):
    names = [h.name for h in rig.handles]
    assert sorted(names) == sorted(PARTS)
    owner = np.zeros(mesh.n_vertices, dtype=int)
    for h in rig.handles:
        assert len(h.vertices), h.name
        assert not owner[h.vertices].any(), f"{h.name} overlaps another handle"
        owner[h.vertices] = 1


def test_eyes_and_shoes_as_separate_shells_leave_the_joints_where_they_were(character):
    mesh = with_eyes_and_shoes(character)
    assert mesh.n_components == 5
    rig = rig_humanoid(mesh)
    assert rig.source == "geometry"
    assert_plausible(rig)
    assert_every_part_has_a_handle(mesh, rig)
    for name in ("left_hip", "right_knee", "left_ankle", "right_shoulder", "left_elbow"):
        assert np.linalg.norm(rig.joints[name] - character.joints[name]) < 0.05, name   # 3% of the height
    assert rig.frame.height == pytest.approx(np.ptp(character.mesh.vertices[:, 1]), rel=0.01)


@pytest.mark.parametrize("down, up, radius", [(0.6, 1.0, 0.015), (0.955, 0.9, 0.03)],
                         ids=["spear raised over the head", "staff planted beside the feet"])
def test_a_spear_in_the_hand_rides_with_the_hand_and_not_the_height(character, down, up, radius):
    mesh = with_spear(character, down, up, radius)
    rig = rig_humanoid(mesh)
    assert_plausible(rig)
    assert rig.frame.height == pytest.approx(np.ptp(character.mesh.vertices[:, 1]), rel=0.01), \
        "the spear above the head is not the body's height"
    spear = np.arange(character.mesh.n_vertices, mesh.n_vertices)
    hand = rig.parts["left_hand"]
    assert np.isin(spear[mesh.vertices[spear, 1] < 1.2], hand).mean() > 0.5
    assert np.linalg.norm(rig.joints["left_elbow"] - character.joints["left_elbow"]) < 0.05


@pytest.mark.parametrize("degrees", [20.0, 35.0])
def test_arms_held_down_beside_the_thighs_are_found(character, degrees):
    mesh = arms_lowered(character, degrees)
    rig = rig_humanoid(mesh)
    assert_plausible(rig)
    assert_every_part_has_a_handle(mesh, rig)
    for side in ("left", "right"):
        wrist, shoulder = rig.joints[f"{side}_wrist"], rig.joints[f"{side}_shoulder"]
        arm = (wrist - shoulder) / np.linalg.norm(wrist - shoulder)
        assert np.degrees(np.arccos(-arm[1])) < 40 - degrees + 12, "the arm points down along the body"
        assert np.linalg.norm(shoulder - character.joints[f"{side}_shoulder"]) < 0.06, side


def test_a_decimated_low_poly_copy_gets_a_handle_for_every_part(character):
    o3d = pytest.importorskip("open3d")
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(character.mesh.vertices),
                                  o3d.utility.Vector3iVector(character.mesh.faces))
    low = m.simplify_quadric_decimation(target_number_of_triangles=600)
    mesh = Mesh(np.asarray(low.vertices), np.asarray(low.triangles))
    assert mesh.n_vertices < 400
    rig = rig_humanoid(mesh)
    assert_plausible(rig)
    assert_every_part_has_a_handle(mesh, rig)


def test_a_low_poly_knight_whose_elbow_spikes_jut_past_its_lowered_arms_rigs_them_hanging():
    """libigl's 502-vertex knight: the side's extreme points are spikes on its elbows, which
    were taken for arms 5 % of the height long (a forearm handle got no vertex, then a
    StopIteration escaped): too short for arms, they hang by proportion, and the knight walks."""
    from engine.core.deformation.deformer import Deformer
    from engine.core.motion.gait import walk

    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    rig = rig_humanoid(mesh)
    assert rig.still_arms == ("left", "right") and all("too short for an arm" in n for n in rig.notes)
    assert_plausible(rig)
    assert_every_part_has_a_handle(mesh, rig)
    d = Deformer(mesh, rig.handles)
    clip = walk(d, steps=2, refine=2, **{**rig.walk_options(), "library": rig.library(d.centers)})
    assert clip.knee_flexion >= 30 and clip.max_foot_slide <= 0.005 * rig.frame.height


def test_a_many_shell_robe_decimated_to_a_few_hundred_vertices_is_refused_with_a_code():
    """Madara (64 shells) cut to 530 vertices leaves a thigh's handle nothing but pieces of
    small shells: a StopIteration escaped where ``rig_empty_handle`` names the part."""
    o3d = pytest.importorskip("open3d")
    mesh = _real("Madara_Uchiha.obj")
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces))
    low = m.simplify_quadric_decimation(target_number_of_triangles=600).remove_unreferenced_vertices()
    with pytest.raises(RigError) as err:
        rig_humanoid(Mesh(np.asarray(low.vertices), np.asarray(low.triangles)))
    assert err.value.code == "rig_empty_handle" and "joints=" in str(err.value)


def test_legs_inside_a_robe_get_the_crotch_from_proportions(character):
    mesh = with_robe(character)
    assert mesh.n_components == 2
    rig = rig_humanoid(mesh)
    assert_plausible(rig)
    assert_every_part_has_a_handle(mesh, rig)
    H = rig.frame.height
    for side in ("left", "right"):
        hip = rig.frame.coords(rig.joints[f"{side}_hip"])[0, 1]
        assert 0.45 * H < hip < 0.55 * H, "not at the robe's hem"
        assert np.linalg.norm(rig.joints[f"{side}_knee"] - character.joints[f"{side}_knee"]) < 0.05


def test_a_robe_to_the_floor_stands_on_y_facing_z_says_so_and_places_the_legs_by_proportion(character):
    mesh = with_robe(character, hem=0.0)
    rig = rig_humanoid(mesh)
    np.testing.assert_allclose(rig.frame.up, (0, 1, 0))
    np.testing.assert_allclose(rig.frame.front, (0, 0, 1))
    assert len(rig.notes) == 2 and "+Y" in rig.notes[0] and "+Z" in rig.notes[1]
    assert_plausible(rig)
    assert_every_part_has_a_handle(mesh, rig)
    for name in ("left_hip", "right_knee", "left_ankle", "right_shoulder"):
        assert np.linalg.norm(rig.joints[name] - character.joints[name]) < 0.05, name
    told = rig_humanoid(mesh, up=(0, 1, 0), front=(0, 0, 1))
    assert told.notes == [] and all(np.allclose(told.joints[k], rig.joints[k]) for k in rig.joints)


def test_a_robe_to_the_floor_saved_z_up_stands_on_z_facing_minus_y_as_blender_has_it(character):
    """A sculpt saved in a Z-up scene (Blender's, 3ds Max's) shows no legs either: it stands on
    +Z facing -Y, the joints those of the Y-up robe turned so, and the notes name the convention;
    an up given along +Z takes that front too."""
    R = rotation_matrix(np.array([1.0, 0, 0]), np.pi / 2)        # +Y -> +Z, +Z -> -Y
    robed = with_robe(character, hem=0.0)
    upright = rig_humanoid(robed)
    mesh = Mesh(robed.vertices @ R.T, robed.faces)
    rig = rig_humanoid(mesh)
    np.testing.assert_allclose(rig.frame.up, (0, 0, 1), atol=1e-12)
    np.testing.assert_allclose(rig.frame.front, (0, -1, 0), atol=1e-12)
    assert len(rig.notes) == 2 and "+Z, as Blender" in rig.notes[0] and "-Y, as Blender" in rig.notes[1]
    for name in ("left_hip", "right_knee", "left_ankle", "right_shoulder"):
        np.testing.assert_allclose(rig.joints[name], R @ upright.joints[name], atol=1e-4 * rig.frame.height)
    told = rig_humanoid(mesh, up=(0, 0, 1))
    np.testing.assert_allclose(told.frame.front, (0, -1, 0), atol=1e-12)


def test_a_robes_train_on_the_floor_is_no_heel_and_no_part_of_the_leg_handles(character):
    """The train joins the feet's patch of the floor: the heels come from an adult's foot behind
    the ankle (the train's end was the heel, 0.5 of the height behind it, and the feet's handles
    held the train), and no limb handle reaches past :data:`GUESSED_REACH` from its bones."""
    from engine.core.rigging import humanoid, joints

    mesh = with_train(character)
    rig = rig_humanoid(mesh)
    H, J = rig.frame.height, rig.joints
    for side in ("left", "right"):
        for end, reach in (("heel", joints.ROBED_HEEL), ("toe", joints.ROBED_TOE)):
            along = J[f"{side}_{end}"] - J[f"{side}_ankle"]
            assert np.linalg.norm(along - (along @ rig.frame.up) * rig.frame.up) <= reach * H + 1e-9, (side, end)
    assert (rig.frame.coords(J["left_heel"])[0, 2] - rig.frame.coords(J["left_ankle"])[0, 2]) < -0.01 * H
    for h, d in _limb_handle_distances(mesh, rig):
        assert d.max() <= humanoid.GUESSED_REACH * H + 1e-9, h.name


def test_a_robe_to_the_floor_lying_down_is_refused_with_the_hint(character):
    robed = with_robe(character, hem=0.0)
    with pytest.raises(RigError) as err:
        rig_humanoid(Mesh(robed.vertices[:, [1, 0, 2]], robed.faces))
    assert err.value.code == "rig_not_humanoid" and "up= and front=" in str(err.value)


def test_arms_fused_to_the_body_hang_by_proportion_and_do_not_swing(character):
    V, regions = character.mesh.vertices, character.regions
    arms = np.isin(np.arange(len(V)), np.concatenate([regions[f"{s}_arm"] for s in ("left", "right")]))
    mesh = _cut(character.mesh, ~arms)
    rig = rig_humanoid(mesh)
    assert sum("arm" in line for line in rig.notes) == 2, rig.notes
    assert_plausible(rig)
    H = rig.frame.height
    for side in ("left", "right"):
        shoulder, wrist = (rig.frame.coords(rig.joints[f"{side}_{j}"])[0] for j in ("shoulder", "wrist"))
        assert abs(shoulder[0] - wrist[0]) < 1e-9 and wrist[1] < shoulder[1] - 0.3 * H     # hanging straight
    walk_steps = [step for pose in rig.poses if pose["name"] in rig.sets["walk"] for step in pose["steps"]]
    assert walk_steps and not any("arm" in h for step in walk_steps for h in step["handles"])
    assert any("arm" in h for step in rig_humanoid(character.mesh).poses[0]["steps"] for h in step["handles"])
    one = rig_humanoid(_cut(character.mesh, ~np.isin(np.arange(len(V)), regions["left_arm"])))
    assert len(one.notes) == 1 and "left arm" in one.notes[0]
    swung = {h for pose in one.poses if pose["name"] in one.sets["walk"] for step in pose["steps"]
             for h in step["handles"] if "arm" in h}
    assert swung and all(h.startswith("right_") for h in swung)        # the free arm still swings


def test_legs_inside_an_open_dress_to_the_floor_are_still_seen(character):
    """A single-layer garment is thinner than the proxy's cells: it leaves the proxy, and the
    legs inside it give the crotch as on the bare body."""
    mesh = with_dress(character)
    rig = rig_humanoid(mesh)
    assert_plausible(rig)
    assert_every_part_has_a_handle(mesh, rig)
    for name in ("left_hip", "right_knee", "left_ankle", "right_shoulder"):
        assert np.linalg.norm(rig.joints[name] - character.joints[name]) < 0.05, name


def test_a_dress_to_the_floor_is_no_part_of_the_leg_handles_and_walks_untorn(character):
    """Its hem lies beside the feet and its skirt round the shins: in the limbs' rigid cores
    it tore between the legs as they parted (strain 2.0)."""
    from engine.core.deformation.deformer import Deformer
    from engine.core.motion.gait import walk

    mesh = with_dress(character)
    rig = rig_humanoid(mesh)
    dress = mesh.component_labels == mesh.component_labels[-1]
    for h in rig.handles:
        if h.name.endswith(("thigh", "shin", "foot")):
            assert not dress[h.vertices].any(), h.name
    d = Deformer(mesh, rig.handles)
    clip = walk(d, steps=2, refine=2, **{**rig.walk_options(), "library": rig.library(d.centers)})
    assert clip.max_strain <= 0.3 and clip.knee_flexion >= 30


def test_a_robed_sculpt_pushing_a_cart_rigs_with_no_hint_and_its_legs_bend_inside_the_robe():
    """Farmer: one shell, a robe to the floor fused with the arms and the cart. Its legs stand on
    +Y by glTF's convention, its arms hang, and the limb handles leave the robe's and the cart's
    far surface out (the cart in the thighs' cores tore it: strain 2.5, knee 24 degrees), none
    holding anything farther than :data:`GUESSED_REACH` from its bones (the cart's and the
    train's surface, half the height away, in the thighs' and feet's handles: strain 2.0; 1.0
    without, its hem between the striding feet still over the 0.3 target); its heels and toes
    are the feet's own patches of the floor."""
    from engine.core.rigging.humanoid import GUESSED_REACH
    from engine.core.deformation.deformer import Deformer
    from engine.core.motion.gait import walk

    mesh = _real("Farmer.glb")
    rig = rig_humanoid(mesh)
    assert len(rig.notes) == 4 and rig.source == "geometry"
    for side in ("left", "right"):      # the cart's wheel on the floor behind is no heel (0.46 H away)
        for end in ("heel", "toe"):
            along = rig.joints[f"{side}_{end}"] - rig.joints[f"{side}_ankle"]
            assert np.linalg.norm(along - (along @ rig.frame.up) * rig.frame.up) < 0.25 * rig.frame.height
    for h, d in _limb_handle_distances(mesh, rig):
        assert d.max() <= GUESSED_REACH * rig.frame.height or len(h.vertices) <= 4, h.name
    d = Deformer(mesh, rig.handles)
    clip = walk(d, steps=4, refine=2, **{**rig.walk_options(), "library": rig.library(d.centers)})
    assert clip.knee_flexion >= 30 and clip.max_foot_slide <= 0.005 * rig.frame.height
    assert clip.max_strain < 1.2


def test_a_stray_vertex_far_from_the_body_is_a_prop_with_no_surface_and_rigs(character):
    """An upload keeps unreferenced vertices: one far off is a shell of its own, a 'prop' with
    no faces to sample (it crashed the prop's ride)."""
    V = np.vstack([character.mesh.vertices, [[1.5, 1.0, 0.0]]])
    rig = rig_humanoid(Mesh(V, character.mesh.faces))
    assert sum(len(ids) for ids in rig.parts.values()) == len(V)


def _sphere(n=300):
    """A unit sphere of ``n`` Fibonacci points, hulled."""
    k = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * k / n), np.pi * (1 + 5 ** 0.5) * k
    P = np.stack([np.cos(theta) * np.sin(phi), np.cos(phi), np.sin(theta) * np.sin(phi)], axis=1)
    return Mesh(P, ConvexHull(P).simplices.astype(np.int64))


@pytest.mark.parametrize("name, code", [("cow.off", "rig_no_arms"), ("elephant.obj", "rig_not_humanoid"),
                                        ("spot.obj", "rig_not_humanoid")])
def test_four_legged_animals_are_refused_not_given_hanging_arms(name, code):
    """The cow's arms fail as a humanoid's fused arms do, but no head tops a standing trunk: the
    trunk lies along the ground (2.5 to 3.4 times the height around). The elephant and Spot the
    cow, taken as robes standing on +Y (no pair of legs on any axis within 25 degrees of a
    coordinate axis), are refused before: their trunks drift from the rump to the neck (Spot's
    0.37 of the height; a robed farmer's 0.06)."""
    mesh = Mesh.load(shared_mesh_path(name))
    with pytest.raises(RigError) as err:
        rig_humanoid(mesh)
    assert err.value.code == code and "joints=" in str(err.value)
    if code == "rig_no_arms":   # it says first that such a body is refused, not only how to fix arms
        assert "four-legged animal" in str(err.value)


def _cut(mesh, keep):
    """The faces of ``mesh`` whose vertices are all kept, vertices renumbered."""
    faces = keep[mesh.faces].all(axis=1)
    return Mesh(mesh.vertices[keep], (np.cumsum(keep) - 1)[mesh.faces[faces]])


@pytest.mark.parametrize("case", ["left half", "lying, told y is up", "flattened", "tube", "triangle", "sphere"])
def test_what_is_not_an_upright_humanoid_gets_a_coded_error_never_a_crash(character, case):
    V, regions = character.mesh.vertices, character.regions
    arms = np.isin(np.arange(len(V)), np.concatenate([regions[f"{s}_arm"] for s in ("left", "right")]))
    mesh, kwargs = {
        "left half": (_cut(character.mesh, V[:, 0] > 0.02), {}),
        "lying, told y is up": (Mesh(V[:, [1, 0, 2]], character.mesh.faces), {"up": (0, 1, 0), "front": (0, 0, 1)}),
        "flattened": (Mesh(V * (1, 1e-3, 1), character.mesh.faces), {}),
        "tube": (tube(), {"up": (0, 0, 1)}),
        "triangle": (Mesh(np.eye(3), np.array([[0, 1, 2]])), {}),
        "sphere": (_sphere(), {}),       # as tall on +Y as it is wide, but no head: no robed figure
    }[case]
    with pytest.raises(RigError) as err:
        rig_humanoid(mesh, **kwargs)
    assert err.value.code in {"rig_not_humanoid", "rig_no_arms"}
    assert "up=" in str(err.value)
    if case == "sphere":     # it is as tall as +Y needs: the message says what else is missing
        assert "no head tops it" in str(err.value)


def test_section_loops_carry_signed_areas_holes_negative():
    """A thick-walled pipe: its outer wall's loop encloses +pi R^2, its inner wall's (a hole, as
    inside a shoe or an open robe) -pi r^2, whichever way the plane faces."""
    outer, inner = tube(radius=0.1, resolution=32, split=8), tube(radius=0.05, resolution=32, split=8)
    V = np.vstack([outer.vertices, inner.vertices])
    F = np.vstack([outer.faces, inner.faces[:, ::-1] + len(outer.vertices)])
    polygon = 0.5 * 32 * np.sin(2 * np.pi / 32)
    for normal, offset in (((0, 0, 1.0), 0.1), ((0, 0, -1.0), -0.1)):
        s = Slicer(V, F).section(normal, offset)
        np.testing.assert_allclose(s.areas, [polygon * 0.1 ** 2, -polygon * 0.05 ** 2], rtol=1e-9)
    flipped = Slicer(V, F[:, ::-1]).section((0, 0, 1.0), 0.1)     # inside-out: turned outward
    np.testing.assert_allclose(flipped.areas, [polygon * 0.1 ** 2, -polygon * 0.05 ** 2], rtol=1e-9)


REAL = {"FAUST_tr_reg_025.ply": "a scan, arms down", "Madara_Uchiha.obj": "64 shells, robe, non-manifold",
        "Knight.glb": "480 vertices", "Kenney_female_a.glb": "33 segments, chibi",
        "Saxon.glb": "shield and spear", "Adventurer.glb": "27 shells: eyes, teeth, hair, clothes"}


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_characters_rig_from_their_geometry(name):
    path = shared_character_path(name)
    mesh = Mesh.load(path)
    rig = rig_humanoid(mesh, use_skin=False)
    assert rig.source == "geometry"
    np.testing.assert_allclose(rig.frame.up, [0, 1, 0], atol=0.05)       # all stand on +y, face +z
    np.testing.assert_allclose(rig.frame.front, [0, 0, 1], atol=0.05)
    assert_plausible(rig)
    assert_every_part_has_a_handle(mesh, rig)


def test_the_proxy_path_works_in_any_unit_and_orientation(character):
    """The voxel grid is centred on the bounding box, so a quarter turn and a change of unit
    turn and scale the proxy, and the joints with it."""
    mesh = with_eyes_and_shoes(character)
    R = rotation_matrix(np.array([1.0, 0, 0]), np.pi / 2)              # y up -> z up
    turned = Mesh(100.0 * mesh.vertices @ R.T, mesh.faces)               # centimetres
    rig, other = rig_humanoid(mesh), rig_humanoid(turned)
    np.testing.assert_allclose(other.frame.up, R @ [0, 1, 0], atol=1e-9)
    for name in ("left_knee", "right_hip", "left_shoulder", "right_elbow", "neck"):
        assert np.linalg.norm(other.joints[name] - 100.0 * R @ rig.joints[name]) < 0.5, name   # 5 mm


def test_a_stray_shell_far_off_leaves_the_proxys_cells_and_the_joints_as_they_were(character):
    """A card five heights to the side (a light, a prop set aside) stretched the voxel grid five
    times: the legs merged in cells of 4 cm and the character was refused as no humanoid."""
    mesh = with_eyes_and_shoes(character)
    card = np.array([[5.0, 0.6, -0.4], [5.0, 0.6, 0.4], [5.0, 1.4, 0.4], [5.0, 1.4, -0.4]])
    rig = rig_humanoid(mesh)
    strayed = rig_humanoid(joined((mesh.vertices, mesh.faces), (card, np.array([[0, 1, 2], [0, 2, 3]]))))
    np.testing.assert_allclose(strayed.frame.up, rig.frame.up, atol=1e-9)
    for name in ("left_knee", "right_hip", "left_shoulder", "right_elbow", "neck"):
        assert np.linalg.norm(strayed.joints[name] - rig.joints[name]) < 1e-6, name


def test_a_closed_body_with_a_stray_shell_far_off_is_still_sliced_as_it_is(character):
    """One closed shell and a card beside it went to the proxy, whose union fuses what only
    touches: the Mannequin's hips came 6 % of its height lower and its knees did not bend."""
    card = (np.array([[1.0, 0.6, -0.4], [1.0, 0.6, 0.4], [1.0, 1.4, 0.4], [1.0, 1.4, -0.4]]), np.array([[0, 1, 2], [0, 2, 3]]))
    strayed = rig_humanoid(joined((character.mesh.vertices, character.mesh.faces), card))
    bare = rig_humanoid(character.mesh)
    for name in bare.joints:
        assert np.linalg.norm(strayed.joints[name] - bare.joints[name]) < 1e-9, name
    near = (card[0] + [-0.7, 0, 0], card[1])                # beside the hand: no stray, the proxy's
    assert _closed_body(joined((character.mesh.vertices, character.mesh.faces), near)) is None


def test_a_closed_body_with_eyes_of_its_own_is_still_sliced_as_it_is(character):
    """Small shells (eyes, teeth, studs) sent a closed body to the proxy: SMPL's hips came 8 %
    of its height low there. Shoes are no small shells: they still go to the proxy."""
    eyes = [ellipsoid(np.array([x, 1.68, 0.09]), 0.018) for x in (0.035, -0.035)]
    rig = rig_humanoid(joined((character.mesh.vertices, character.mesh.faces), *eyes))
    bare = rig_humanoid(character.mesh)
    for name in bare.joints:
        assert np.linalg.norm(rig.joints[name] - bare.joints[name]) < 1e-9, name
    assert _closed_body(with_eyes_and_shoes(character)) is None


def test_a_body_with_a_small_hole_is_capped_and_sliced_as_it_is(character):
    """A scan's missing patch or an open neck made the body open, and the proxy's union of
    the pressed thighs placed the hips low; capped, the joints are the closed body's."""
    V, F = character.mesh.vertices, character.mesh.faces
    crown = V[F].mean(axis=1)[:, 1] > V[:, 1].max() - 0.02        # a patch on top of the head
    holed = Mesh(V, F[~crown])
    assert holed.report.boundary_edges > 0 and _closed_body(holed) is not None
    rig, bare = rig_humanoid(holed), rig_humanoid(character.mesh)
    for name in ("left_hip", "right_knee", "pelvis", "left_shoulder", "neck"):
        assert np.linalg.norm(rig.joints[name] - bare.joints[name]) < 0.005, name
    cut = Mesh(V, F[np.abs(V[F].mean(axis=1)[:, 0]) > 0.02])        # cut down the middle: no small hole
    assert _closed_body(cut) is None


def test_a_one_shell_sculpt_pushing_a_cart_is_no_prop_of_its_own_eye():
    """Farmer is one shell whose cart lies far from every bone, as a held prop's does: with an
    eye of its own it rode whole on the eye, every handle but the head's one vertex."""
    mesh = _real("Farmer.glb")
    bare = rig_humanoid(mesh)
    head = bare.joints["neck"] + 0.6 * (bare.joints["head_top"] - bare.joints["neck"])
    rig = rig_humanoid(joined((mesh.vertices, mesh.faces), ellipsoid(head, 0.02 * bare.frame.height)))
    for h, b in zip(rig.handles, bare.handles):
        assert h.name == b.name and set(b.vertices) <= set(h.vertices), h.name


def test_vertices_no_face_uses_make_no_shells_of_their_own_for_the_rig():
    """An upload keeps them: a hundred inside a segmented chibi's box were a hundred one-point
    shells, so its legs no longer counted three pieces each (walk strain 0.94, knee 22)."""
    mesh = _real("Kenney_female_a.glb")
    loose = mesh.vertices.min(axis=0) + np.random.default_rng(4).random((100, 3)) * np.ptp(mesh.vertices, axis=0)
    padded = Mesh(np.vstack([mesh.vertices, loose]), mesh.faces)
    rig, bare = rig_humanoid(padded), rig_humanoid(Mesh(mesh.vertices, mesh.faces))
    for name in bare.joints:
        np.testing.assert_array_equal(rig.joints[name], bare.joints[name], err_msg=name)
    for h, b in zip(rig.handles, bare.handles):
        assert h.name == b.name and np.array_equal(h.vertices, b.vertices)
    assert sum(len(ids) for ids in rig.parts.values()) == padded.n_vertices


def test_a_segmented_robots_limbs_that_fall_apart_in_the_proxy_stay_in_it():
    """RobotExpressive's geometry (62 shells) merges into a body, two arms and, at some cell
    sizes, a leg of their own (5-10 % of the proxy each): kept, not dropped as bubbles, so its
    T-pose's arm span and both legs are sliced; a box beside its hand, which coarsened the cells
    so that a leg fell off, rigs too."""
    from engine.core.geometry.proxy import proxy_surface

    mesh = _real("RobotExpressive.glb")
    P, _ = proxy_surface(mesh.vertices, mesh.faces)
    np.testing.assert_allclose(np.ptp(P, axis=0), np.ptp(mesh.vertices, axis=0), rtol=0.05)
    rig = rig_humanoid(mesh, use_skin=False)
    box = (rig.joints["right_fingertip"] + 0.5 * (rig.joints["right_fingertip"] - rig.joints["right_wrist"])
           + 0.14 * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]))
    held = rig_humanoid(joined((mesh.vertices, mesh.faces), hull(box)), use_skin=False)
    assert_plausible(held)
    for name in ("left_knee", "right_knee", "left_ankle", "right_ankle"):
        assert np.linalg.norm(held.joints[name] - rig.joints[name]) < 0.02 * rig.frame.height, name


def test_a_scan_with_arms_down_gets_its_joints_at_a_bodys_proportions():
    """FAUST's registered scan (6890 vertices, one shell, arms down, genitals between the
    thighs): hips, knees, neck and shoulders where an adult's are, as fractions of the height."""
    path = shared_character_path("FAUST_tr_reg_025.ply")
    rig = rig_humanoid(Mesh.load(path))
    height = {k: rig.frame.coords(v)[0, 1] / rig.frame.height for k, v in rig.joints.items()}
    for side in ("left", "right"):
        assert 0.45 < height[f"{side}_hip"] < 0.55 and 0.25 < height[f"{side}_knee"] < 0.32
        assert 0.75 < height[f"{side}_shoulder"] < 0.85 and height[f"{side}_wrist"] < 0.6
    assert 0.82 < height["neck"] < 0.9, "the neck, not the crown"


@pytest.mark.parametrize("name", ["FAUST_tr_reg_025.ply", "Adventurer.glb"])
def test_real_characters_rig_z_up_turned_and_in_centimetres(name):
    """Blender's OBJ export stands a character on +z facing -y; turned 30 degrees about up too,
    and in centimetres, the frame is found as turned (its own sections for the scan, the proxy
    for the 27-shell avatar)."""
    path = shared_character_path(name)
    mesh = Mesh.load(path)
    R = rotation_matrix(np.array([0, 0, 1.0]), np.radians(30)) @ rotation_matrix(np.array([1.0, 0, 0]), np.pi / 2)
    rig = rig_humanoid(Mesh(100.0 * mesh.vertices @ R.T, mesh.faces), use_skin=False)
    np.testing.assert_allclose(rig.frame.up, R @ [0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(rig.frame.front, R @ [0, 0, 1], atol=0.02)
    assert_plausible(rig)


def _real(name):
    path = shared_character_path(name)
    return Mesh.load(path)


@pytest.mark.parametrize("name", ["FAUST_tr_reg_025.ply"])
def test_real_characters_walk_within_issue_27s_targets(name):
    """Rigged with no hint and walked 4 steps at the jobs' refinement, as bench/characters.py
    does: edge strain <= 0.3, knee flexion >= 30 degrees, stance slide <= 0.5 % of the height,
    no shell left behind."""
    from engine.core.motion import walkmetrics
    from engine.core.deformation.deformer import Deformer
    from engine.core.motion.gait import walk

    mesh = _real(name)
    rig = rig_humanoid(mesh)
    d = Deformer(mesh, rig.handles)
    clip = walk(d, steps=4, refine=2, library=rig.library(d.centers), **rig.walk_options())
    assert clip.max_strain <= 0.3 and clip.knee_flexion >= 30
    assert clip.max_foot_slide <= 0.005 * rig.frame.height
    assert (walkmetrics.shell_travel(mesh, clip.vertices) >= 0.7).all()


@pytest.mark.parametrize("name", ["RobotExpressive.glb", "Ybot.fbx"])
def test_a_robots_plates_stay_together_through_a_walk(name):
    """Plates the skin carries rigidly on two bones (a robot's thigh and shin, its pelvis and
    thighs, its shins and feet) that touch at rest stay within 1.5 % of the height of each other
    through a 4-step walk, as bench/characters.py measures them (the Y Bot's hips parted by
    1.70 % with the knees' rims alone), and the walk keeps its strain within 0.3."""
    from engine.core.motion import walkmetrics
    from engine.core.deformation.deformer import Deformer
    from engine.core.motion.gait import walk

    mesh = _real(name)
    rig = rig_humanoid(mesh)
    d = Deformer(mesh, rig.handles)
    clip = walk(d, steps=4, refine=2, library=rig.library(d.centers), **rig.walk_options())
    height = rig.frame.height
    pairs = walkmetrics.contact_pairs(mesh, 0.005 * height)
    assert len(pairs)
    assert walkmetrics.contact_gap(mesh, clip.vertices, pairs) <= 0.015 * height
    assert clip.max_strain <= 0.3


@pytest.mark.parametrize("name", ["Adventurer.glb", "Michelle.glb", "Mannequin.glb"])
def test_a_skins_pelvis_handle_is_a_band_above_its_hips(name):
    """A skin's hips sit at the femur heads, higher than sections place them: the pelvis band,
    measured along the pelvis-to-spine segment, still holds vertices, so the pelvis handle is
    not the whole pelvis part down to the crotch."""
    mesh = _real(name)
    rig = rig_humanoid(mesh)
    assert rig.source == "skin"
    pelvis = next(h for h in rig.handles if h.name == "pelvis")
    hips = max(rig.joints[f"{s}_hip"] @ rig.frame.up for s in ("left", "right"))
    assert (mesh.vertices[pelvis.vertices] @ rig.frame.up > hips).all()
    assert len(pelvis.vertices) < len(rig.parts["pelvis"])


@pytest.mark.parametrize("name", ["Knight.glb", "Saxon.glb", "Kenney_female_a.glb"])
def test_no_mesh_edge_of_a_low_poly_character_joins_two_handles(name):
    """Edges longer than the handles' gap (3 to 12 % of the height) would be stretched by
    whatever their two handles do. The one exception: a part that no vertex was nearest to
    (Kenney's forearm, inside an arm of one rigid box) takes a single vertex of a piece."""
    mesh = _real(name)
    rig = rig_humanoid(mesh)
    label = np.full(mesh.n_vertices, -1)
    for k, h in enumerate(rig.handles):
        label[h.vertices] = k
    single = np.array([len(h.vertices) == 1 for h in rig.handles] + [False])
    a, b = label[mesh.edges[:, 0]], label[mesh.edges[:, 1]]
    joined = (a >= 0) & (b >= 0) & (a != b)
    assert not (joined & ~single[a] & ~single[b]).any()


def test_a_segmented_characters_rigidly_skinned_pieces_ride_whole_in_one_handle_each():
    """Kenney's skin weights each of its 30 boxes wholly to one of 7 joints, none of them a
    knee or an elbow (so the rig comes from the geometry): every box goes whole into one
    handle, rigid (but a vertex a part with no vertex of its own takes), and a walk bends none
    of them (0.34 strain when the boxes were split between handles)."""
    from engine.core.deformation.deformer import Deformer
    from engine.core.motion.gait import walk

    mesh = _real("Kenney_female_a.glb")
    rig = rig_humanoid(mesh)
    assert rig.source == "geometry"
    shells = mesh.component_labels
    owner = np.full(mesh.n_vertices, -1)
    for k, h in enumerate(rig.handles):
        owner[h.vertices[h.weights >= 1]] = k
    for shell in np.unique(shells):
        held = owner[shells == shell]
        assert (held >= 0).all(), shell                     # every box rigid in a handle ...
        assert np.bincount(held).max() >= len(held) - 1, shell   # ... one (a bone no vertex was nearest takes one)
    d = Deformer(mesh, rig.handles)
    clip = walk(d, steps=2, refine=2, **{**rig.walk_options(), "library": rig.library(d.centers)})
    assert clip.max_strain <= 0.1 and clip.max_foot_slide <= 0.005 * rig.frame.height


def test_a_robots_unweighted_segments_each_go_whole_to_one_part():
    """RobotExpressive's segments carry no skin weights: each is one rigid piece, in one part
    (by its name, FootL_1 to the left foot, else by its centroid), never split by a bone."""
    mesh = _real("RobotExpressive.glb")
    rig = rig_humanoid(mesh)
    part = np.zeros(mesh.n_vertices, dtype=int)
    for k, ids in enumerate(rig.parts.values()):
        part[ids] = k
    loose = mesh.skin.dominant() < 0
    for shell in np.unique(mesh.component_labels[loose]):
        assert len(np.unique(part[mesh.component_labels == shell])) == 1, shell
    assert np.isin(mesh.parts["FootL_1"], rig.parts["left_foot"]).all()


@pytest.mark.parametrize("name", ["Saxon.glb", "Adventurer.glb", "Michelle.glb"])
def test_a_walks_two_points_of_each_foot_hold_its_pitch(name):
    """Pose mode drags each foot by its sole vertex and one more; unless they lie apart along
    the walking direction the foot's pitch is free. Saxon's foot handle is mostly its toe
    block: its tip was 0.001 of the height ahead of the sole vertex (beside it), its heel is
    0.08 behind."""
    from engine.core.deformation.deformer import Deformer
    from engine.core.motion.gait import _GroundFrame

    mesh = _real(name)
    rig = rig_humanoid(mesh)
    up, front = rig.frame.up, rig.frame.front
    feet = _GroundFrame(Deformer(mesh, rig.handles), "left_foot", "right_foot", up, front, "pelvis")
    assert (np.abs(feet.toe_offsets @ front) >= 0.03 * rig.frame.height).all()
