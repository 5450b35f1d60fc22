"""Retargeting (issue 29): clips played on a rigged character through its handles, feet held in contact."""

import re
import threading
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from engine.core.rigging.characters import biped
from engine.core.motion.clips import read_clip
from engine.core.deformation.deformer import Deformer
from engine.core.deformation.volume import _STRAIN_CAP, Caps
from engine.core.rigging.humanoid import rig_humanoid
from engine.core.geometry.mesh import Mesh
import engine.core.motion.retarget as retargeting
from engine.core.motion.retarget import EASE_LEAST, _arc_offset, _eases, _limited, _soft_limit, _ZoneStrains, retarget
from engine.core.motion.walkmetrics import STRAIN_LIMIT
from engine.errors import ArgumentError, Cancelled, ClipError
from tests.core.motion.test_clips import MOTION, SKELETON, shared, write_bvh
from tests.helpers import shared_character_path, shared_mesh_path

THIGH = 0.42   # the test skeleton's thigh and shin


def handle_bend(rig, rest, frames, a, b):
    """``(N,)`` degrees between the rigid fits (Kabsch) of handles ``a`` and ``b``'s rigid cores
    from ``rest (n,3)`` to ``frames (N,n,3)``: how far one turned relative to the other."""
    by_name = {h.name: h for h in rig.handles}

    def fit(name):
        ids = by_name[name].vertices[by_name[name].weights >= 1]
        X = rest[ids] - rest[ids].mean(axis=0)
        Y = frames[:, ids] - frames[:, ids].mean(axis=1, keepdims=True)
        U, _, Wt = np.linalg.svd(np.einsum("ri,nrj->nij", X, Y))
        U[:, :, 2] *= np.sign(np.linalg.det(U @ Wt))[:, None]
        return np.transpose(U @ Wt, (0, 2, 1))

    relative = np.swapaxes(fit(a), 1, 2) @ fit(b)
    return np.degrees(np.arccos(np.clip((np.trace(relative, axis1=1, axis2=2) - 1) / 2, -1, 1)))


def rest_flexion(rig, side):
    """The character's own knee flexion at rest, degrees (the biped's knees are a little bent)."""
    hip, knee, ankle = (rig.joints[f"{side}_{j}"] for j in ("hip", "knee", "ankle"))
    a, b = hip - knee, ankle - knee
    return 180.0 - np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b)))


@pytest.fixture(scope="module")
def rigged():
    character = biped()
    rig = rig_humanoid(character.mesh)
    return Deformer(character.mesh, rig.handles), rig


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    folder = tmp_path_factory.mktemp("clips")
    bend = [{"LeftLeg": (60.0 * f / 12, 0.0, 0.0)} for f in range(13)]       # the left knee bends to 60
    squat = []
    for f in range(13):
        t = 40.0 * f / 12
        drop = 2 * THIGH * (1 - np.cos(np.radians(t)))       # the ankles stay where they are
        legs = {f"{s}{j}": (a, 0.0, 0.0) for s in ("Left", "Right")
                for j, a in (("UpLeg", -t), ("Leg", 2 * t), ("Foot", -t))}
        squat.append({"root": (0.0, 0.95 - drop, 0.0), **legs})
    walk = [{"root": (0.0, 0.95, 0.3 * f / 12)} for f in range(13)]      # gliding forward
    return {name: read_clip(write_bvh(folder / f"{name}.bvh", frames)) for name, frames in
            (("bend", bend), ("squat", squat), ("glide", walk))}


def test_a_bent_clip_knee_bends_the_characters_knee_by_about_as_much(rigged, clips):
    deformer, rig = rigged
    r = retarget(deformer, rig, clips["bend"], fps=24, refine=2)
    assert r.frames == 13 and r.mapping["left_knee"] == "LeftLeg"
    assert r.clip_knee_angles[-1, 0] == pytest.approx(60.0, abs=0.5)
    rest = deformer.mesh.vertices
    # the clip's straight rest leg straightens the character's slightly bent one: the handles
    # turn by the clip's angle less the character's rest flexion
    bend = handle_bend(rig, rest, r.vertices, "left_thigh", "left_shin")[-1]
    assert bend == pytest.approx(60.0 - rest_flexion(rig, "left"), abs=1.0)
    assert handle_bend(rig, rest, r.vertices, "right_thigh", "right_shin")[-1] < rest_flexion(rig, "right")
    # the surface's knee (points carried by the free zones between the handles) bends less
    assert 40.0 < r.knee_angles[-1, 0] < 62.0 and abs(r.knee_angles[-1, 1]) < 5.0
    assert r.stance[:, 1].all() and r.knee_correlation > 0.95


def test_feet_in_contact_stay_put_through_a_squat(rigged, clips):
    deformer, rig = rigged
    r = retarget(deformer, rig, clips["squat"], fps=24, refine=2)
    assert r.stance.all()
    height = rig.frame.height
    assert r.max_foot_slide <= 1e-3 * height / 1.8                        # 1 mm on a 1.8 m character
    assert r.max_foot_error <= 1e-3 * height / 1.8
    bends = [handle_bend(rig, deformer.mesh.vertices, r.vertices, f"{s}_thigh", f"{s}_shin")[-1]
             for s in ("left", "right")]
    # the hip and knee zones bend as arcs of their rest length, so a bent leg reaches farther
    # than two bones about their joints: held at the clip's hip height, its knees bend deeper
    clip_bend = [80.0 - rest_flexion(rig, s) for s in ("left", "right")]
    assert all(c + 5.0 < b < c + 35.0 for b, c in zip(bends, clip_bend))
    assert r.max_strain < 0.5 and not any("short" in w for w in r.warnings)


def test_a_bent_free_zone_keeps_its_rest_length_as_an_arc():
    u, l1, l2 = np.array([0.0, 0.0, 1.0]), 0.1, 0.3
    angles = np.radians([0.0, 45.0, 90.0, 150.0])
    R = Rotation.from_rotvec(angles[:, None] * [1.0, 0.0, 0.0]).as_matrix()
    shift = _arc_offset(R, l1, l2, u, u)
    start, end = -l1 * u, shift + np.einsum("nij,j->ni", R, l2 * u)   # the zone's two ends, joint at 0
    chord = (l1 + l2) * np.sinc(angles / (2 * np.pi))                     # an arc's: 2 sin(a/2) / a
    assert np.linalg.norm(end - start, axis=1) == pytest.approx(chord, rel=1e-9)
    # about the joint alone the ends would come closer: the inner side crushed
    pivot = np.linalg.norm(np.einsum("nij,j->ni", R, l2 * u) - start, axis=1)
    assert (pivot[1:] < chord[1:] - 0.01).all()
    assert np.allclose(shift[0], 0.0)
    twist = Rotation.from_rotvec([[0.0, 0.0, 1.2]]).as_matrix()            # about the bone: no bend
    assert np.allclose(_arc_offset(twist, l1, l2, u, u), 0.0)


def test_root_travel_scales_with_the_legs_and_in_place_removes_it(rigged, clips):
    deformer, rig = rigged
    moved = retarget(deformer, rig, clips["glide"], fps=12, refine=0)
    assert moved.scale == pytest.approx(rig.leg_length / (2 * THIGH), rel=1e-6)
    front = rig.frame.front
    travel = (moved.vertices[-1] - moved.vertices[0]).mean(axis=0) @ front
    assert travel == pytest.approx(0.3 * moved.scale, rel=0.05)
    still = retarget(deformer, rig, clips["glide"], fps=12, refine=0, in_place=True)
    assert abs((still.vertices[-1] - still.vertices[0]).mean(axis=0) @ front) < 1e-3 * rig.frame.height


def test_a_clip_without_legs_or_a_mesh_without_the_rig_is_refused_before_any_frame(rigged, tmp_path):
    deformer, rig = rigged
    armless = {k: v for k, v in SKELETON.items() if "Leg" not in k and "Foot" not in k and "Toe" not in k}
    clip = read_clip(write_bvh(tmp_path / "legless.bvh", [{}] * 3, skeleton=armless))
    with pytest.raises(ClipError) as e:
        retarget(deformer, rig, clip)
    assert e.value.code == "clip_unmapped" and "left_hip" in e.value.message
    bare = Deformer(deformer.mesh, [h for h in rig.handles if h.name != "left_foot"])
    with pytest.raises(ArgumentError) as e:
        retarget(bare, rig, clip)
    assert e.value.code == "unknown_handle"


def test_a_clip_whose_trunk_never_stands_is_refused_but_a_fall_plays(rigged, tmp_path):
    """A body lying forward in every frame (a bird's, a crawl's) is no standing humanoid's
    motion; one that stands for a few frames and then falls over (a death) is."""
    deformer, rig = rigged
    lying = read_clip(write_bvh(tmp_path / "lying.bvh", [{"Hips": (80.0, 0.0, 0.0)}] * 20))
    with pytest.raises(ClipError) as e:
        retarget(deformer, rig, lying)
    assert e.value.code == "clip_not_humanoid" and "start=/end=" in e.value.message
    falls = [{"Hips": (min(80.0, 8.0 * f), 0.0, 0.0)} for f in range(20)]     # upright for its first frames
    assert callable(retargeting.prepare(deformer, rig, read_clip(write_bvh(tmp_path / "fall.bvh", falls)), fps=24))


def test_a_joint_strained_over_the_limit_is_eased_there_and_only_there():
    """Each handle keeps less of its turn where its zone strains over the limit, within two
    frames of it (then averaged over five), never below EASE_LEAST; a zone within it is left
    alone."""
    strains = np.full((30, 3), 0.1)
    strains[12:15, 0] = 2.0 * STRAIN_LIMIT                     # handle "a" strained at frames 12-14
    strains[:, 1] = 0.9 * STRAIN_LIMIT                         # "b" never over the limit
    eases = _eases(strains, ["a", "b"])
    assert set(eases) == {"a"}
    share = eases["a"]
    assert np.all(share[:6] == 1.0) and np.all(share[21:] == 1.0)    # untouched far from it
    assert share[13] == pytest.approx(max(EASE_LEAST, 0.95 / 2.0))    # the limit's share of the strain
    assert np.all(share >= EASE_LEAST) and np.all(np.diff(share[:13]) <= 0) and np.all(np.diff(share[14:]) >= 0)


def test_zone_strains_take_each_edge_to_the_handle_of_its_nearest_joint_and_a_knees_to_the_foot():
    """A leg of five edges down the y axis: the hip's edge the thigh's, the knee's the foot's
    (the shin is never eased), the ankle's the foot's; the elbow, far from every edge, has none
    (reads 0, and its emptiness takes no edge from the others)."""
    from types import SimpleNamespace

    V = np.array([[0.0, y, 0.0] for y in (1.0, 0.9, 0.55, 0.45, 0.1, 0.0)])
    mesh = SimpleNamespace(vertices=V, edges=np.array([[k, k + 1] for k in range(5)]))
    joints = {"pelvis": np.array([0.0, 1.2, 0.0]), "left_hip": np.array([0.0, 0.95, 0.0]),
              "left_knee": np.array([0.0, 0.5, 0.0]), "left_ankle": np.array([0.0, 0.05, 0.0]),
              "left_elbow": np.array([5.0, 5.0, 5.0]), "left_shoulder": np.array([4.0, 5.0, 5.0])}
    zones = _ZoneStrains(mesh, joints, ["pelvis", "left_thigh", "left_shin", "left_foot", "left_forearm"])
    assert zones.names == ["left_thigh", "left_foot", "left_forearm"]
    for edge, column in ((0, 0), (2, 1), (4, 1)):
        P = V.copy()
        P[edge + 1:] += [0.0, -0.5 * np.linalg.norm(V[edge] - V[edge + 1]), 0.0]   # that edge 1.5 long
        strains = zones(P[None])[0]
        assert strains[column] == pytest.approx(0.5) and strains[-1] == pytest.approx(0.5)
        assert np.count_nonzero(strains[:-1] > 1e-9) == 1 and strains[2] == 0.0


def _unlimited(deformer, frames, limit, cancel=None, worst=None):
    """``strain_limited`` changing no frame."""
    return np.zeros(len(frames), dtype=bool)


def test_an_elbow_bent_past_what_its_zone_carries_is_eased_within_the_strain_limit(rigged, tmp_path, monkeypatch):
    """The biped's forearm folded 130 degrees: the tube's bend limit alone leaves the surface
    strained far over the limit; easing takes a third of that off, the elbow still bending with
    the clip (it keeps at least EASE_LEAST of its turn: fidelity over the last of the strain)."""
    deformer, rig = rigged
    folded = [{"LeftForeArm": (0.0, -130.0 * min(1.0, f / 6), 0.0)} for f in range(13)]
    clip = read_clip(write_bvh(tmp_path / "fold.bvh", folded))
    monkeypatch.setattr(retargeting, "strain_limited", _unlimited)       # the easing alone
    eased = retarget(deformer, rig, clip, fps=24, refine=2)
    monkeypatch.setattr(retargeting, "EASE_PASSES", 0)
    plain = retarget(deformer, rig, clip, fps=24, refine=2)
    assert plain.max_strain > 1.5 * STRAIN_LIMIT and eased.max_strain < 0.7 * plain.max_strain
    rest = deformer.mesh.vertices
    bend, unbent = (handle_bend(rig, rest, r.vertices, "left_upper_arm", "left_forearm") for r in (eased, plain))
    assert np.all(np.diff(bend[:7]) > 0)                               # rising as the clip folds it
    assert bend[-1] >= EASE_LEAST * unbent[-1] - 1.0


def test_a_fold_left_over_the_limit_is_brought_within_it_by_small_moves_last(rigged, tmp_path, monkeypatch):
    """The 130-degree fold played without easing strains the elbow far over the limit; a few
    of its edges carry most of it, so the strain limiter (after the settling, before the volume)
    brings them within it by moves under MOST_MOVE of the diagonal, the elbow bent as much."""
    from engine.core.deformation.strainlimit import MOST_MOVE

    deformer, rig = rigged
    folded = [{"LeftForeArm": (0.0, -130.0 * min(1.0, f / 6), 0.0)} for f in range(13)]
    clip = read_clip(write_bvh(tmp_path / "fold.bvh", folded))
    monkeypatch.setattr(retargeting, "EASE_PASSES", 0)
    limited = retarget(deformer, rig, clip, fps=24, refine=2)
    monkeypatch.setattr(retargeting, "strain_limited", _unlimited)
    raw = retarget(deformer, rig, clip, fps=24, refine=2)
    assert raw.max_strain > 1.3 * STRAIN_LIMIT and limited.max_strain <= STRAIN_LIMIT
    assert not any(w.startswith("strained") for w in limited.warnings)
    assert np.linalg.norm(limited.vertices - raw.vertices, axis=2).max() <= MOST_MOVE * deformer.mesh.bbox_diagonal
    rest = deformer.mesh.vertices
    bends = [handle_bend(rig, rest, r.vertices, "left_upper_arm", "left_forearm") for r in (limited, raw)]
    np.testing.assert_allclose(bends[0], bends[1], atol=1.0)


def test_a_clip_whose_toe_joints_hang_below_its_ankles_plays_with_its_feet_level(rigged, tmp_path):
    """Axis Neuron's rest pose puts ``ForeFoot`` straight below the foot joint: the toe bone
    gives no facing to align the foot by (its level part is nothing), so the foot keeps its
    own; the clip plays (it gave non-finite foot transforms)."""
    deformer, rig = rigged
    skeleton = {**SKELETON, **{f"{side}ToeBase": (f"{side}Foot", (0.0, -0.06, 0.0)) for side in ("Left", "Right")}}
    frames = [{"LeftUpLeg": (-20.0 * f / 6, 0.0, 0.0)} for f in range(7)]
    r = retarget(deformer, rig, read_clip(write_bvh(tmp_path / "down.bvh", frames, skeleton=skeleton)), fps=24)
    assert np.isfinite(r.vertices).all() and r.max_strain < 0.5
    foot = [h for h in deformer.handles if h.name == "right_foot"][0].vertices
    up = np.asarray(rig.frame.up)
    heights = r.vertices[:, foot] @ up - (deformer.mesh.vertices[foot] @ up)[None]
    assert np.ptp(heights, axis=1).max() < 0.005 * rig.frame.height     # the standing foot level, not tipped
    assert np.ptp(r.vertices[:, foot], axis=0).max() < 0.001 * rig.frame.height   # and still


def test_progress_counts_frames_and_cancel_stops_the_retarget(rigged, clips):
    deformer, rig = rigged
    seen = []
    retarget(deformer, rig, clips["bend"], fps=12, refine=0, progress=lambda x, f, m: seen.append((x, f)))
    assert [f for _, f in seen[:7]] == list(range(7)) and seen[-1] == (1.0, 6)   # every frame, then done
    assert all(a[0] <= b[0] for a, b in zip(seen, seen[1:]))                    # never backwards
    settling = []
    with pytest.MonkeyPatch.context() as patch:    # frames that spike are settled last: still forwards
        patch.setattr(retargeting, "_spikes", lambda strains: np.arange(len(strains)) % 3 == 1)
        retarget(deformer, rig, clips["bend"], fps=12, refine=1, progress=lambda x, f, m: settling.append((x, m)))
    assert any("settling" in m for _, m in settling) and all(a[0] <= b[0] for a, b in zip(settling, settling[1:]))
    stop = threading.Event()
    stop.set()
    with pytest.raises(Cancelled):
        retarget(deformer, rig, clips["bend"], fps=12, refine=0, cancel=stop)


def test_the_bvh_walk_on_the_smpl_man_reads_as_the_clip():
    mesh = Mesh.load(shared_mesh_path("human-smpl-man.obj"))
    clip = read_clip(shared(MOTION, "walk.bvh"))
    rig = rig_humanoid(mesh)
    # the file's first frame is its rest pose (every channel zero): start after it
    r = retarget(Deformer(mesh, rig.handles), rig, clip, fps=24, start=0.05)
    assert r.knee_correlation >= 0.8 and r.max_strain < 0.33   # its strained hips and elbows eased (0.35 before)
    assert 0.2 < r.stance.mean() < 0.8                                     # feet take turns on the ground
    assert r.max_foot_slide <= 1e-3 * rig.frame.height / 1.8
    assert r.max_folded_faces < 20
    # the soles stand on the floor the character stands on at rest (they sank 4.9 % of the height
    # under it, 7.6 % at worst; now 0.1 % over, 0.5 % under), and no swinging toe drags through it
    up = np.asarray(rig.frame.up)
    lowest = ((r.vertices @ up).min(axis=1) - (mesh.vertices @ up).min()) / rig.frame.height
    assert abs(np.median(lowest[r.stance.any(axis=1)])) < 0.01 and lowest.min() > -0.02
    assert not any("rises" in w for w in r.warnings)                # nothing but the feet reaches the floor


def test_a_crouch_on_bent_knees_keeps_its_held_feet_on_the_floor():
    """CMU 131_01 crouches from 2.8 s: SMPL's legs, bent less than the clip's where their zones
    limit them, pushed the held feet 15.6 % of the height under the floor when the body rose by
    one height for the clip. Each contact now rises as its foot will be held."""
    mesh = Mesh.load(shared_mesh_path("human-smpl-man.obj"))
    rig = rig_humanoid(mesh)
    r = retarget(Deformer(mesh, rig.handles), rig, read_clip(shared(MOTION, "cmu_131_01_start_walk_stop.bvh")),
                 fps=24, start=2.0, end=4.5)
    up = np.asarray(rig.frame.up)
    lowest = ((r.vertices @ up).min(axis=1) - (mesh.vertices @ up).min()) / rig.frame.height
    assert r.stance.any(axis=1).mean() > 0.5 and lowest.min() > -0.04
    assert r.knee_correlation >= 0.9 and r.max_foot_slide <= 1e-3 * rig.frame.height / 1.8


def test_a_roll_keeps_the_body_above_the_floor():
    """The Knight's own roll laid its shoulder 25 % of its height under the floor (a body
    thicker than the clip's, on the ground): every frame's handles now rise above it, smoothly."""
    path = shared_character_path("Knight.glb")
    mesh = Mesh.load(path)
    rig = rig_humanoid(mesh)
    r = retarget(Deformer(mesh, rig.handles), rig, read_clip(path, take="HumanArmature|Roll"), fps=24)
    up = np.asarray(rig.frame.up)
    lowest = ((r.vertices @ up).min(axis=1) - (mesh.vertices @ up).min()) / rig.frame.height
    assert lowest.min() > -0.12 and any("rises" in w for w in r.warnings)
    rise = np.diff(np.median(r.vertices @ up, axis=1)) / rig.frame.height
    assert np.abs(rise).max() < 0.2                                   # no frame jumps up


def test_kenneys_own_gltf_walk_plays_on_kenney():
    """Kenney's glTF walk (single-bone legs under a short torso, +Y by the glTF spec) plays on
    the character it came with: its boxes ride whole, so no edge strains. (Taking a clip's up
    from its spine, meant for Z-up BVH files, laid this one on its side: only BVH does it.)"""
    path = shared_character_path("Kenney_female_a.glb")
    mesh = Mesh.load(path)
    rig = rig_humanoid(mesh)
    r = retarget(Deformer(mesh, rig.handles), rig, read_clip(path, take="walk"), fps=24)
    assert r.max_strain < 0.05 and np.isfinite(r.vertices).all()


def test_an_in_place_game_walk_travels_as_its_feet_carry_it_and_they_are_held():
    """The Knight's own walk is a game's in-place take: its hips stay put and each planted foot
    slides back under them, so no foot was ever held. It now travels as its feet carry it, they
    are held while planted, and in_place=True keeps the body where it was."""
    path = shared_character_path("Knight.glb")
    mesh = Mesh.load(path)
    rig = rig_humanoid(mesh)
    d = Deformer(mesh, rig.handles)
    clip = read_clip(path, take="HumanArmature|Walking")
    r = retarget(d, rig, clip, fps=24)
    assert any("walks in place" in w for w in r.warnings)
    assert r.stance.any(axis=1).mean() > 0.5 and r.max_foot_slide <= 1e-3 * rig.frame.height
    travel = np.linalg.norm(r.vertices[-1].mean(axis=0) - r.vertices[0].mean(axis=0))
    assert travel > rig.leg_length and r.knee_correlation > 0.8
    kept = retarget(d, rig, clip, fps=24, in_place=True)
    assert np.linalg.norm(kept.vertices[-1].mean(axis=0) - kept.vertices[0].mean(axis=0)) < 0.2 * rig.leg_length


def test_a_clip_whose_feet_never_plant_says_so():
    """The Knight's in-place run lands for two frames at a time, its ankles still rolling over
    the ground: nothing is held, and a max_foot_slide of 0 would look perfect without a word."""
    path = shared_character_path("Knight.glb")
    mesh = Mesh.load(path)
    rig = rig_humanoid(mesh)
    r = retarget(Deformer(mesh, rig.handles), rig, read_clip(path, take="HumanArmature|Run"), fps=24)
    assert not r.stance.any() and any("no foot is planted" in w for w in r.warnings)


def test_a_root_rotation_its_hips_do_not_follow_leaves_the_pelvis_where_its_hips_go(rigged):
    """A video-estimated BVH spins its root 90 degrees above hip joints of its own (offset 0)
    that undo it: the pelvis turned with the root, the hips rose and the held feet floated a
    fifth of the height above the floor. The pelvis turns as the clip's hips and spine do."""
    d, rig = rigged
    clip = read_clip(shared(MOTION, "walk.bvh"), end=1.0)
    hips = clip.names.index("Hip")
    spun = clip.rotations.copy()
    spun[:, hips] = Rotation.from_euler("z", 90, degrees=True).as_matrix() @ spun[:, hips]
    plain = retarget(d, rig, clip, fps=24)
    turned = retarget(d, rig, replace(clip, rotations=spun), fps=24)
    assert any("root rotation" in w for w in turned.warnings) and not any("root rotation" in w for w in plain.warnings)
    gap = np.linalg.norm(turned.vertices - plain.vertices, axis=2).max() / rig.frame.height
    assert gap < 0.05 and turned.max_strain < plain.max_strain + 0.05


def test_a_clip_resting_on_a_bent_knee_is_scaled_by_its_whole_leg(rigged):
    """An animation-only glTF rests in a frame of its dance, one knee folded: its straight
    hip-to-ankle line made a Y Bot's dance 1.49 times its size, 18-36 cm above the floor. The
    scale sums the bones, so it is the straight-legged clip's."""
    d, rig = rigged
    clip = read_clip(shared(MOTION, "walk.bvh"), end=1.0)
    X = clip.rest_positions.copy()
    mapping = retargeting.joint_map(clip)
    knee, ankle = (clip.names.index(mapping[j]) for j in ("left_knee", "left_ankle"))
    below = [j for j in range(len(clip.names)) if _descends(clip.parents, j, knee) and j != knee]
    fold = Rotation.from_euler("x", 70, degrees=True).as_matrix()
    X[below] = X[knee] + (X[below] - X[knee]) @ fold.T
    bent = replace(clip, rest_positions=X)
    straight_scale = retarget(d, rig, clip, fps=12).scale
    hip = clip.names.index(mapping["left_hip"])
    assert np.linalg.norm(X[ankle] - X[hip]) < 0.9 * np.linalg.norm(clip.rest_positions[ankle] - clip.rest_positions[hip])
    assert retarget(d, rig, bent, fps=12).scale == pytest.approx(straight_scale, rel=1e-9)


def _descends(parents, j, ancestor):
    while j >= 0:
        if j == ancestor:
            return True
        j = parents[j]
    return False


def test_spikes_are_strained_frames_well_over_a_neighbour():
    strains = np.array([0.5, 0.2, 0.25, 0.45, 0.31, 0.32, 0.6, 0.58, 0.4])
    assert retargeting._spikes(strains).tolist() == [True, False, False, True, False, False, True, True, False]


def test_a_frame_whose_strain_spikes_is_settled_by_more_iterations(monkeypatch):
    """Michelle's swinging heel in the Poser walk spikes to 0.74 at the jobs' two iterations a
    frame (0.29 at six): frames that spike over their neighbours are refined again from their
    own result, and keep it only where it strains less. (The spike starts as a tear, which a
    cold restart now mends first: TORN is lifted here to see the settling alone.)"""
    import engine.core.deformation.deformer as deforming

    monkeypatch.setattr(deforming, "TORN", np.inf)
    mesh = Mesh.load(shared_character_path("Michelle.glb"))
    rig = rig_humanoid(mesh)
    deformer, clip = Deformer(mesh, rig.handles), read_clip(shared(MOTION, "walk.bvh"))
    settled = retarget(deformer, rig, clip, fps=24, end=1.4, volume=False)
    monkeypatch.setattr(retargeting, "_spikes", lambda strains: np.zeros(len(strains), dtype=bool))
    unsettled = retarget(deformer, rig, clip, fps=24, end=1.4, volume=False)
    assert settled.max_strain < unsettled.max_strain - 0.1
    assert np.isclose(settled.knee_correlation, unsettled.knee_correlation, atol=0.02)


def test_a_retarget_keeps_the_volume_by_default_and_strains_no_more(rigged, tmp_path):
    """Frames solved, eased and settled, then each moved along its normals to the rest volume:
    no edge strains past the correction's cap or its strain before."""
    deformer, rig = rigged
    frames = [{"LeftForeArm": (0.0, 0.0, 9.0 * f), "LeftLeg": (8.0 * f, 0.0, 0.0)} for f in range(13)]
    clip = read_clip(write_bvh(tmp_path / "bends.bvh", frames))
    kept, loose = retarget(deformer, rig, clip, refine=2), retarget(deformer, rig, clip, refine=2, volume=False)
    caps = Caps(deformer.mesh.faces, deformer.mesh.n_vertices)
    rest = caps.volume(deformer.mesh.vertices)

    def change(result):
        return max(abs(caps.volume(P.astype(np.float64)) / rest - 1.0) for P in result.vertices)

    assert change(loose) > 1e-3 and change(kept) < 1e-4
    assert kept.max_strain <= max(loose.max_strain, _STRAIN_CAP) + 1e-6
    assert np.abs(kept.vertices - loose.vertices).max() > 1e-4 * rig.frame.height


def test_a_clip_whose_legs_are_single_bones_swings_them_whole_from_what_they_hang_from(rigged, tmp_path):
    """Kenney's skeleton: a root on the floor, one bone per leg, a torso and a head."""
    deformer, rig = rigged
    kenney = {"root": (None, (0.0, 0.0, 0.0)), "leg-left": ("root", (0.1, 0.95, 0.0)),
              "leg-right": ("root", (-0.1, 0.95, 0.0)), "torso": ("root", (0.0, 0.95, 0.0)),
              "head": ("torso", (0.0, 0.6, 0.0))}
    frames = [{"root": (0.0, 0.0, 0.02 * f), "leg-left": (20.0 * np.sin(f / 3), 0, 0),
               "leg-right": (-20.0 * np.sin(f / 3), 0, 0)} for f in range(13)]
    clip = read_clip(write_bvh(tmp_path / "kenney.bvh", frames, skeleton=kenney))
    r = retarget(deformer, rig, clip, fps=24, refine=0)
    assert r.mapping["pelvis"] == "root" and r.mapping["left_hip"] == "leg-left"
    assert r.mapping["left_knee"] == "leg-left:knee" and any("single bones" in w for w in r.warnings)
    rest = deformer.mesh.vertices
    swing = handle_bend(rig, rest, r.vertices, "pelvis", "left_thigh")
    assert swing.max() > 15                                             # the leg swings ...
    knee = handle_bend(rig, rest, r.vertices, "left_thigh", "left_shin")
    assert np.ptp(knee) < 0.5 and knee.max() < rest_flexion(rig, "left") + 0.5      # ... whole, straight


def test_single_bone_legs_with_nothing_below_the_hips_are_unmapped_not_zero_long(rigged, tmp_path):
    """A BVH rests its root at the origin: single-bone legs there give no floor, so no leg length."""
    deformer, rig = rigged
    skeleton = {"Hips": (None, (0.0, 0.95, 0.0)), "LeftUpLeg": ("Hips", (0.1, -0.05, 0.0)),
                "RightUpLeg": ("Hips", (-0.1, -0.05, 0.0)), "Spine": ("Hips", (0.0, 0.1, 0.0)),
                "Head": ("Spine", (0.0, 0.5, 0.0))}
    frames = [{"root": (0.0, 0.95, 0.02 * f), "LeftUpLeg": (20.0 * np.sin(f / 3), 0, 0)} for f in range(6)]
    with pytest.raises(ClipError) as err:
        retarget(deformer, rig, read_clip(write_bvh(tmp_path / "hips.bvh", frames, skeleton=skeleton)), refine=0)
    assert err.value.code == "clip_unmapped"


def test_a_cmu_walk_on_bent_knees_keeps_them_bent_in_stance_and_reads_as_the_clip():
    """CMU 131_01 (start, walk, stop) stands and walks on knees bent 35-40 degrees: the held
    feet lower the pelvis to that bend instead of straightening the legs under it."""
    mesh = Mesh.load(shared_mesh_path("human-smpl-man.obj"))
    rig = rig_humanoid(mesh)
    r = retarget(Deformer(mesh, rig.handles), rig, read_clip(shared(MOTION, "cmu_131_01_start_walk_stop.bvh")),
                 fps=12, refine=0)
    assert r.knee_correlation >= 0.8
    for f in range(2):
        stance = r.stance[:, f]
        assert np.median(r.knee_angles[stance, f]) >= 0.5 * np.median(r.clip_knee_angles[stance, f])
    assert r.max_foot_slide <= 1e-3 * rig.frame.height / 1.8


@pytest.mark.parametrize("name, bound", [("human-smpl-man.obj", 0.45), ("Mannequin.glb", 0.5)])
def test_the_frames_after_a_clips_rest_frame_do_not_spike(name, bound):
    """walk.bvh's first frame is its rest pose, its second the walk: a jump. The frame after
    it starts from the rest result moved by the handles (not left where it was: SMPL's strain
    0.57), and the one after that does not repeat the jump (the Mannequin's hands: 0.84)."""
    from engine.core.motion.walkmetrics import edge_strain

    mesh = Mesh.load(shared_mesh_path(name) if name.endswith(".obj") else shared_character_path(name))
    rig = rig_humanoid(mesh)
    r = retarget(Deformer(mesh, rig.handles), rig, read_clip(shared(MOTION, "walk.bvh")), fps=24, end=0.5)
    assert edge_strain(mesh, r.vertices[1:4]).max() < bound


def test_an_easing_pass_that_strains_more_ends_the_easing(rigged, tmp_path, monkeypatch):
    """Michelle's dance strains 0.51 played and 0.96, then 0.91, eased: the second pass, from
    the worse first, cost a third of the job's time for nothing. Measured worse after a pass,
    the easing stops there, and the least strained run (the first) is what plays."""
    deformer, rig = rigged
    measure = retargeting._ZoneStrains.__call__
    calls = []

    def worse_each_time(self, frames):
        strains = measure(self, frames)
        calls.append(len(frames))
        strains[:, -1] = 0.5 + 0.2 * (len(calls) > 1)     # 0.5 played, 0.7 eased
        strains[:, self.names.index("left_forearm")] = strains[:, -1]   # the elbow's zone over the limit
        return strains

    monkeypatch.setattr(retargeting._ZoneStrains, "__call__", worse_each_time)
    monkeypatch.setattr(retargeting, "strain_limited", _unlimited)       # measures no frame again
    frames = [{"LeftForeArm": (0.0, 0.0, 9.0 * f)} for f in range(13)]        # the left elbow bends to 108
    retarget(deformer, rig, read_clip(write_bvh(tmp_path / "elbow.bvh", frames)), refine=2, volume=False)
    passes = [n for n in calls if n > 1]          # the settling after them measures a frame at a time
    assert len(passes) == 2, "the played clip and one easing pass, not a second from the worse"


def test_a_frame_a_handle_turns_far_into_starts_cold(rigged, tmp_path, monkeypatch):
    """A capture's T-posed first frame, then its walk: the second frame turns the arms 70 degrees
    at once. It is solved cold, with the cold iterations (a warm start's two left a fold every
    later frame inherited: an outside CMU walk strained 0.78, 0.30 with it cold); the frames after it,
    which turn little, warm."""
    from engine.core.motion.animation import COLD_REFINE

    frames = [{}] + [{"LeftArm": (0.0, 0.0, 70.0 - f), "RightArm": (0.0, 0.0, -70.0 + f)} for f in range(6)]
    clip = read_clip(write_bvh(tmp_path / "tpose_first.bvh", frames))
    deformer, rig = rigged
    asked = []
    deform = deformer.deform
    monkeypatch.setattr(deformer, "deform", lambda transforms, refine=0, **kw: asked.append(refine) or
                        deform(transforms, refine=refine, **kw))
    retarget(deformer, rig, clip, refine=2)
    assert asked[:4] == [COLD_REFINE, COLD_REFINE, 2, 2]
    assert retargeting._turns(np.tile(np.eye(4), (3, 2, 1, 1))).tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("name", ["Mannequin.glb", "Ely.glb"])
def test_a_clip_holding_the_characters_own_rest_pose_leaves_it_at_rest(name):
    """The character's own skeleton standing in its bind pose moves nothing: the feet are not
    tipped onto the clip's toe joint (the ball of the foot; Ely's feet moved 8 % of her
    height) and straight rest legs are not bent by the held feet (the Mannequin's knees, 1.4 %).
    What is left is the Mannequin's hands, 0.5 %: its hip joints lie 0.77 degrees off the
    across axis of its rig, and the clip's arms are turned relative to its hips."""
    path = shared_character_path(name)
    mesh = Mesh.load(path)
    rig = rig_humanoid(mesh)
    clip = read_clip(path)
    still = replace(clip, positions=np.repeat(clip.rest_positions[None], 6, axis=0),
                    rotations=np.repeat(clip.rest_rotations[None], 6, axis=0))
    r = retarget(Deformer(mesh, rig.handles), rig, still, fps=clip.fps, refine=2)
    moved = np.linalg.norm(r.vertices - mesh.vertices, axis=2).max()
    assert moved < 0.006 * rig.frame.height


def test_a_mixamo_gltf_dance_reads_as_the_clip_on_the_biped(rigged):
    deformer, rig = rigged
    clip = read_clip(shared_character_path("Michelle.glb"), take="dance-01", fps=12)   # rest: the nodes' TRS
    r = retarget(deformer, rig, clip, fps=12, end=5.0, refine=0)
    assert r.mapping["left_shoulder"] == "mixamorig:LeftArm" and r.frames == 61
    assert r.knee_correlation >= 0.8
    strained = [w for w in r.warnings if w.startswith("strained")]    # where and when, for the user
    assert r.strained and len(strained) == 1 and re.search(r"most at \d+\.\d\d s by the (left |right )?\w+", strained[0])
    assert r.max_foot_slide <= 1e-3 * rig.frame.height / 1.8


def test_a_character_in_other_axes_gets_the_motion_in_its_own_frame(clips):
    character = biped()
    R = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0]])   # y up -> z up, z front -> -x front
    R[1] = np.cross(R[2], R[0])
    mesh = Mesh(character.mesh.vertices @ R.T, character.mesh.faces)
    rig = rig_humanoid(mesh)
    assert np.allclose(rig.frame.up, (0, 0, 1)) and np.allclose(rig.frame.front, (-1, 0, 0))
    deformer = Deformer(mesh, rig.handles)
    bent = retarget(deformer, rig, clips["bend"], fps=12, refine=2)
    bend = handle_bend(rig, mesh.vertices, bent.vertices, "left_thigh", "left_shin")[-1]
    assert bend == pytest.approx(60.0 - rest_flexion(rig, "left"), abs=1.0)
    glide = retarget(deformer, rig, clips["glide"], fps=12, refine=0)
    travel = (glide.vertices[-1] - glide.vertices[0]).mean(axis=0)
    assert travel @ rig.frame.front == pytest.approx(0.3 * glide.scale, rel=0.05)
    assert abs(travel @ rig.frame.up) < 1e-3 * rig.frame.height


def test_the_soft_limit_keeps_small_angles_and_rises_slowly_with_large_ones():
    x = np.linspace(0.0, 5.0, 501)
    y = _soft_limit(x, 1.0)
    assert np.array_equal(y[x <= 0.5], x[x <= 0.5])
    assert (np.diff(y) > 0).all() and (y <= x).all()
    assert y[x == 1.0] == pytest.approx(0.5 * (1 + np.log(2))) and y[-1] < 2.0


def test_a_limited_rotation_bends_and_twists_within_its_limits_about_their_own_axes():
    axis = np.array([0.0, 1.0, 0.0])
    twist = Rotation.from_rotvec([0.0, 0.2, 0.0])
    bend = Rotation.from_rotvec([1.5, 0.0, 0.0])                 # swings the axis 86 degrees
    R = (bend * twist).as_matrix()[None]
    out = _limited(R, axis, 0.6, 0.9)[0]
    moved = out @ axis
    swing = np.arccos(moved @ axis)
    assert swing == pytest.approx(0.3 * (1 + np.log(5.0)))       # 1.5 rad against a limit of 0.6
    assert abs(moved[0]) < 1e-9                                   # still in the bend's own plane
    swing_only = Rotation.from_rotvec(np.cross(axis, moved) / np.sin(swing) * swing)
    rest_twist = (swing_only.inv() * Rotation.from_matrix(out)).as_rotvec()
    assert rest_twist == pytest.approx([0.0, 0.2, 0.0], abs=1e-9)  # below half its limit: kept
    assert np.allclose(_limited(np.eye(3)[None], axis, 0.6, 0.9), np.eye(3))


def test_hip_and_arm_zones_bend_a_smaller_share_of_the_strain_limit_than_the_knee(rigged):
    """The hip's and shoulder's zones meet the crotch and the armpit: they bend at most their
    BEND_SHARES of what a free tube of their size would, the knee less than its tube (it is
    never eased), the elbow its whole BEND_SHARE."""
    from engine.core.motion import walkmetrics
    from engine.core.motion.retarget import BEND_SHARE, BEND_SHARES, _zones

    deformer, rig = rigged
    zones = _zones({h.name: h for h in deformer.handles}, deformer.mesh, rig.joints)
    for name in ("left_thigh", "right_forearm", "left_shin"):   # a T-posed upper arm meets the chest at a corner
        zone = zones[name]
        share = BEND_SHARES.get(name.split("_", 1)[1], BEND_SHARE)
        tube = walkmetrics.STRAIN_LIMIT * (zone.l1 + zone.l2) / zone.radius
        assert zone.bend_limit == pytest.approx(share * tube)
    assert zones["left_thigh"].share < zones["left_shin"].share < zones["right_forearm"].share == BEND_SHARE


def test_an_a_posed_characters_upper_arm_zone_bends_its_share():
    """The Mannequin's A-posed arm runs on from the chest: its shoulder zone exists and bends at
    most BEND_SHARES["upper_arm"] of the tube's arc, its elbow the whole BEND_SHARE."""
    from engine.core.motion import walkmetrics
    from engine.core.motion.retarget import BEND_SHARE, BEND_SHARES, _zones

    mesh = Mesh.load(shared_character_path("Mannequin.glb"))
    rig = rig_humanoid(mesh)
    zones = _zones({h.name: h for h in rig.handles}, mesh, rig.joints)
    for name, share in (("left_upper_arm", BEND_SHARES["upper_arm"]), ("right_forearm", BEND_SHARE)):
        zone = zones[name]
        assert zone.bend_limit == pytest.approx(share * walkmetrics.STRAIN_LIMIT * (zone.l1 + zone.l2) / zone.radius)
    assert BEND_SHARES["upper_arm"] < BEND_SHARE


def test_an_arm_fused_to_the_body_is_carried_with_the_chest_not_turned_by_the_clip(rigged, tmp_path):
    """``rig.still_arms``: an arm found by proportion inside the body (none free) would tear what
    it is fused to if the clip turned it; it rides with the chest, the free arm follows the clip."""
    d, rig = rigged
    raise_arms = [{f"{s}Arm": (50.0 * f / 12, 0.0, 0.0) for s in ("Left", "Right")} for f in range(13)]   # forward
    clip = read_clip(write_bvh(tmp_path / "arms.bvh", raise_arms))
    free = retarget(d, rig, clip, fps=24)
    fused = retarget(d, replace(rig, still_arms=("left",)), clip, fps=24)
    rest = d.mesh.vertices
    for r in (free, fused):
        assert handle_bend(rig, rest, r.vertices, "chest", "right_upper_arm")[-1] > 30
    assert handle_bend(rig, rest, free.vertices, "chest", "left_upper_arm")[-1] > 30
    assert handle_bend(rig, rest, fused.vertices, "chest", "left_upper_arm").max() < 2
    assert any("left arm hangs fused" in w for w in fused.warnings)
    assert not any("fused" in w for w in free.warnings)


def test_a_body_gliding_past_its_planted_feet_is_held_back_not_dropped(rigged, tmp_path):
    """A clip whose root travels over feet held in contact farther than the legs reach (the
    stride its limited bends give is shorter than the clip's): the pelvis stays within the
    legs' reach of the held feet, at its height, and travels less than the clip's root, where
    it used to come down towards the ground to reach them."""
    deformer, rig = rigged
    slow = [{"root": (0.0, 0.95, 0.3 * f / 48)} for f in range(49)]      # 0.18 legs a second: in contact
    clip = read_clip(write_bvh(tmp_path / "slow.bvh", slow))
    r = retarget(deformer, rig, clip, fps=24, refine=0)
    assert r.stance.all() and r.max_foot_slide <= 1e-3 * rig.frame.height / 1.8
    up, front = rig.frame.up, rig.frame.front
    heights = r.vertices.mean(axis=1) @ up
    assert np.ptp(heights) < 0.005 * rig.frame.height
    travel = (r.vertices[-1] - r.vertices[0]).mean(axis=0) @ front
    assert travel < 0.5 * 0.3 * r.scale


def test_hips_with_no_width_between_them_are_a_coded_map_error_not_a_nan(rigged, tmp_path):
    deformer, rig = rigged
    narrow = {k: ((p, (0.0, -0.05, 0.0)) if k.endswith("UpLeg") else (p, o)) for k, (p, o) in SKELETON.items()}
    clip = read_clip(write_bvh(tmp_path / "narrow.bvh", [{}] * 3, skeleton=narrow))
    with pytest.raises(ClipError) as e:
        retarget(deformer, rig, clip)
    assert e.value.code == "clip_bad_map" and "LeftUpLeg" in e.value.message


def test_a_clip_whose_rest_pose_lies_on_its_side_plays_upright(rigged, tmp_path):
    """Bandai's BVH rests with its spine along +x and stands up by its root's rotation: the rest
    hips' axis runs along up, so the rest pose's own up is its spine's, not the clip's."""
    deformer, rig = rigged
    turn = Rotation.from_euler("z", -90.0, degrees=True)        # y (up) -> +x: lying on its side
    lying = {k: (p, tuple(turn.apply(o))) for k, (p, o) in SKELETON.items()}
    clip = read_clip(write_bvh(tmp_path / "lying.bvh", [{"Hips": (0.0, 0.0, 90.0)}] * 6, skeleton=lying))
    upright = read_clip(write_bvh(tmp_path / "upright.bvh", [{}] * 6))
    r, s = (retarget(deformer, rig, c, fps=24, refine=2) for c in (clip, upright))
    assert np.isfinite(r.vertices).all()
    assert np.linalg.norm(r.vertices - s.vertices, axis=2).max() < 1e-3 * rig.frame.height


def test_a_z_up_clip_plays_standing_on_the_characters_floor(rigged, tmp_path):
    """A Z-up export (its rest pose and its motion stand along +z; a BVH says nothing of its
    axes) walked the character into the floor: it plays as its Y-up twin does."""
    deformer, rig = rigged
    turn = Rotation.from_euler("x", 90.0, degrees=True)          # y (up) -> +z
    standing_on_z = {k: (p, tuple(turn.apply(o))) for k, (p, o) in SKELETON.items()}
    steps = [{"root": (0.0, 0.95, 0.3 * f / 12), "LeftUpLeg": (-20.0 * np.sin(f / 2), 0, 0),
              "LeftLeg": (30.0 * (1 - np.cos(f / 2)), 0, 0)} for f in range(13)]
    z_steps = [{**f, "root": tuple(turn.apply(f["root"]))} for f in steps]
    y_clip = read_clip(write_bvh(tmp_path / "y.bvh", steps))
    z_clip = read_clip(write_bvh(tmp_path / "z.bvh", z_steps, skeleton=standing_on_z))
    np.testing.assert_allclose(z_clip.positions, turn.apply(y_clip.positions.reshape(-1, 3)).reshape(
        y_clip.positions.shape), atol=1e-6)
    y, z = (retarget(deformer, rig, c, fps=24, refine=0) for c in (y_clip, z_clip))
    assert np.linalg.norm(y.vertices - z.vertices, axis=2).max() < 1e-3 * rig.frame.height


def test_a_rest_pose_lying_on_its_side_with_no_trunk_joint_is_a_coded_map_error(rigged, tmp_path):
    deformer, rig = rigged
    turn = Rotation.from_euler("z", -90.0, degrees=True)
    legs = {k: (p, tuple(turn.apply(o))) for k, (p, o) in SKELETON.items() if k == "Hips" or "Leg" in k or "Foot" in k}
    clip = read_clip(write_bvh(tmp_path / "lying_legs.bvh", [{"Hips": (0.0, 0.0, 90.0)}] * 4, skeleton=legs))
    with pytest.raises(ClipError) as e:
        retarget(deformer, rig, clip)
    assert e.value.code == "clip_bad_map" and "no up" in e.value.message


def test_a_foot_landing_again_within_its_release_keeps_the_drop_its_new_contact_needs(rigged):
    """The pelvis comes down for a held leg bent as the clip's knee makes it, and after a contact
    that drop eases out over the release; a foot that lands again within it gets at least the
    drop its new contact needs (the ease used to overwrite it, the leg then short of its foot)."""
    from types import SimpleNamespace

    from engine.core.motion.retarget import _Plan

    _, rig = rigged
    N, gap, up = 12, 5, np.array([0.0, 1.0, 0.0])
    hip = np.tile([0.0, 1.0, 0.0], (N, 1))
    bent = hip - np.outer(0.45 - 0.02 * np.arange(N), up)          # the clip's knee bends on
    positions = {f"{s}_{p}": x for s in ("left", "right") for p, x in (("thigh", hip), ("foot", bent))}
    held = np.tile([0.0, 0.3, 0.0], (N, 1))                          # 0.7 below the hip
    feet = [(None, held, None)] * 2

    def drop(contact):
        plan = SimpleNamespace(contact=contact, straightness={"left": 0.998, "right": 0.998}, joints=rig.joints, fps=24.0)
        return _Plan._drop(plan, positions, feet, up)

    always = np.zeros((N, 2), dtype=bool)
    always[:, 0] = True
    lifted = always.copy()
    lifted[gap, 0] = False
    need, got = drop(always), drop(lifted)
    assert (need > 0.2).all()
    assert (got[gap + 1:] >= need[gap + 1:] - 1e-12).all() and 0 < got[gap] < need[gap]


def test_a_robots_forearm_piece_turns_at_the_elbow_as_its_own_skinning_turns_it():
    """RobotExpressive's upper arm and forearm are separate pieces: no surface runs between their
    cores, so the elbow has no zone to limit (its tube's limit held the dance's 84-degree elbow to
    19 degrees) and the forearm turns as far as the file's own skinning turns it, within the limit."""
    from engine.core.deformation.skinning import clip_matrices, linear_blend
    from engine.core.motion import walkmetrics
    from engine.core.motion.retarget import _zones

    path = shared_character_path("RobotExpressive.glb")
    mesh = Mesh.load(path)
    rig = rig_humanoid(mesh)
    deformer = Deformer(mesh, rig.handles)
    zones = _zones({h.name: h for h in rig.handles}, mesh, rig.joints, deformer.shells.glue)
    assert "left_forearm" not in zones and "right_forearm" not in zones
    clip = read_clip(path, take="Dance").resampled(24, 0.0, 2.0)
    result = retarget(deformer, rig, clip, fps=24)
    skinned = linear_blend(mesh.vertices, mesh.skin.weights, clip_matrices(mesh.skin, clip))
    for side in ("left", "right"):
        chain = np.array([rig.joints[f"{side}_{j}"] for j in ("shoulder", "elbow", "wrist")])
        ours, theirs = (_elbow_bend(walkmetrics.carried_points(mesh.vertices, np.asarray(P, dtype=np.float64), chain))
                        for P in (result.vertices, skinned))
        assert theirs.max() > 60 and np.abs(ours - theirs).max() < 10, side
    assert result.max_strain <= STRAIN_LIMIT


def _elbow_bend(p):
    """``(N,)`` degrees from straight at ``p[:, 1]`` of the carried chains ``p (N,3,3)``."""
    u, v = p[:, 0] - p[:, 1], p[:, 2] - p[:, 1]
    cos = np.einsum("ni,ni->n", u, v) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
    return 180.0 - np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def test_cores_are_joined_by_free_surface_not_by_glue_from_core_to_core():
    """Two strips glued by free vertices make one surface between their cores (a head shell
    glued to its neck, a knee cover glued to a thigh and a shin: a tube's zone); two rigid
    pieces glued core to core (a robot's upper arm and forearm), or rim to rim, turn about
    their joint."""
    from engine.core.motion.retarget import _joined_cores
    from engine.core.rigging.handles import Handle

    strip = np.array([[0, 1, 2], [1, 3, 2]])
    V = np.array([[x, y, 0.0] for x in (0.0, 1.0) for y in (0.0, 1.0)])
    mesh = Mesh(np.vstack([V, V + (3.0, 0.0, 0.0)]), np.vstack([strip, strip + 4]))
    glue = np.array([[3, 4]])
    ends = {"a": Handle("a", [0]), "b": Handle("b", [7])}
    assert ("a", "b") in _joined_cores(ends, mesh, glue)
    assert ("a", "b") in _joined_cores({"a": Handle("a", [0]), "b": Handle("b", [4, 5, 6, 7])}, mesh, glue)
    pieces = {"a": Handle("a", [0, 1, 2, 3]), "b": Handle("b", [4, 5, 6, 7])}
    assert ("a", "b") not in _joined_cores(pieces, mesh, glue)
    assert ("a", "b") not in _joined_cores({"a": Handle("a", [0]), "b": Handle("b", [7])}, mesh, glue[:0])
    # two pieces whose glued rims bend (a robot's knee plates): glue from one handle to the other
    rims = {"a": Handle("a", [0, 1, 2, 3], weights=[1, 1, 1, 0.5]), "b": Handle("b", [4, 5, 6, 7], weights=[0.5, 1, 1, 1])}
    assert ("a", "b") not in _joined_cores(rims, mesh, glue)


def test_a_retarget_on_two_cores_gives_the_frames_of_one(rigged, tmp_path, monkeypatch):
    """The eased frames (each solved again from its own result), the local steps and the
    volume pass are split between two threads (engine.core.deformation.cores): the same frames
    to the bit as with every half in the caller's thread."""
    from engine.core.deformation import cores

    deformer, rig = rigged
    frames = [{"LeftUpLeg": (-7.0 * f, 0.0, 0.0), "LeftLeg": (14.0 * f, 0.0, 0.0), "LeftForeArm": (0.0, 0.0, 12.0 * f)}
              for f in range(13)]
    clip = read_clip(write_bvh(tmp_path / "deep.bvh", frames))
    again = []
    start = deformer.warm_start
    monkeypatch.setattr(deformer, "warm_start", lambda *a, **k: again.append(1) or start(*a, **k))
    two = retarget(deformer, rig, clip, refine=2)
    assert again, "no frame was solved again from its own result: the clip tests only the first pass"
    with cores.one_core():
        one = retarget(deformer, rig, clip, refine=2)
    np.testing.assert_array_equal(two.vertices, one.vertices)
    assert two.max_strain == one.max_strain
