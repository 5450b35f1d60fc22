"""The posing set of a rigged humanoid: each pose moves its chain only, and drags of a hand, a
foot or the head behave like IK (issue 28)."""

import numpy as np
import pytest

from engine.core.rigging.characters import biped
from engine.core.deformation.deformer import Deformer
from engine.core.rigging.humanoid import rig_humanoid
from engine.core.geometry.mesh import Mesh
from engine.core.poses.posespace import Constraint, DragSearch, chain_poses
from engine.core.rigging.posingposes import posing_poses
from tests.helpers import shared_mesh_path

#: A drag's reach, and how far the limbs it must not move may move, fractions of the height.
REACH = 0.01
STILL = 0.001


class Rigged:
    """A rigged humanoid with its library and a drag search bounded by the posing ranges."""

    def __init__(self, mesh):
        self.mesh, self.rig = mesh, rig_humanoid(mesh)
        self.lib = self.rig.library()
        self.handles = {h.name: h for h in self.rig.handles}
        self.search = DragSearch(self.lib, mesh.vertices, self.rig.handles, bounds=self.rig.posing.bounds)
        self.height = self.rig.frame.height

    def vertex(self, handle, direction):
        """The rigid vertex of ``handle`` furthest along ``direction``."""
        h = self.handles[handle]
        ids = h.vertices[h.weights >= 1]
        return int(ids[np.argmax(self.mesh.vertices[ids] @ direction)])

    def drag(self, handle, vertex, target, mode="converge", start=None):
        tiers = chain_poses(self.rig.posing.chains, [handle])
        return self.search.solve([Constraint(handle, target, vertex=vertex)], mode=mode, start=start, poses=tiers)

    def maps(self, result):
        return self.lib.blend(result.weights, result.order)


@pytest.fixture(scope="module", params=["biped", "smpl"])
def body(request):
    mesh = biped().mesh if request.param == "biped" else Mesh.load(shared_mesh_path("human-smpl-man.obj"))
    return Rigged(mesh)


def _still(maps, handles, carrier=None):
    """Largest move of ``handles``' maps (mesh units per unit of offset) relative to ``carrier``'s."""
    base = np.eye(4) if carrier is None else maps.get(carrier, np.eye(4))
    return max(np.abs(maps.get(h, np.eye(4)) - base).max() for h in handles)


def _limb(side, part):
    return [f"{side}_{p}" for p in part]


ARM, LEG = ("upper_arm", "forearm", "hand"), ("thigh", "shin", "foot")


def test_every_posing_pose_moves_only_its_chain(body):
    chains, names = body.rig.posing.chains, body.rig.posing.names
    assert body.rig.sets["posing"] == names and set(body.rig.sets["walk"]).isdisjoint(names)
    for name in names:
        allowed = {h for h, tiers in chains.items() if any(name in tier for tier in tiers)}
        for weight in body.rig.posing.bounds[name]:
            if weight:
                moved = {h for h, M in body.lib.blend({name: weight}).items() if not np.allclose(M, np.eye(4))}
                assert moved and moved <= allowed, name


def test_posing_poses_are_plain_step_data_with_mirrored_sides(body):
    poses = {p["name"]: p for p in body.rig.posing.poses}
    frame = body.rig.frame
    for kind in ("shoulder_abduction", "hip_abduction", "elbow_flexion"):
        left, right = (np.array(poses[f"{side}_{kind}"]["steps"][0]["rotate"]["axis"]) for side in ("left", "right"))
        mirror = left - 2 * (left @ frame.left) * frame.left   # the left axis reflected across the midplane
        assert np.allclose(right, -mirror, atol=0.2), kind


def test_walk_options_hold_the_posing_poses_at_rest(body):
    bounds = body.rig.walk_options()["bounds"]
    assert all(bounds[name] == [0.0, 0.0] for name in body.rig.posing.names)


@pytest.mark.parametrize("offset", [(0.3, -0.3, 0.4), (0.0, 0.6, 0.2)])
def test_a_hand_drag_reaches_and_moves_only_its_arm(body, offset):
    """A target an arm pose reaches: the arm alone goes there, nothing else moves."""
    frame = body.rig.frame
    v = body.vertex("left_hand", frame.left)
    M = body.lib.blend({"left_shoulder_flexion": offset[0], "left_shoulder_abduction": offset[1],
                        "left_elbow_flexion": offset[2]})["left_hand"]
    target = M[:3, :3] @ body.mesh.vertices[v] + M[:3, 3]
    r = body.drag("left_hand", v, target)
    assert r.reached and r.error <= REACH * body.height
    assert set(r.moved) <= set(body.rig.posing.chains["left_hand"][0] + body.rig.posing.chains["left_hand"][1])
    maps = body.maps(r)
    others = ["pelvis", "chest", "head"] + _limb("right", ARM) + _limb("left", LEG) + _limb("right", LEG)
    assert _still(maps, others) <= STILL


def test_the_hand_follows_a_drag_up_in_six_steps_and_the_legs_stay(body):
    """The README's drag flow, in step mode: beyond the arm's reach the spine joins in; the
    other arm moves only as the chest carries it, the legs not at all, also on the mesh."""
    frame = body.rig.frame
    hand = body.handles["left_hand"]
    v = int(hand.vertices[hand.weights.argmax()])   # as the README picks it
    start, weights = body.mesh.vertices[v], {}
    for lift in np.linspace(0.05, 0.30, 6) * body.height / 1.8:
        r = body.drag("left_hand", v, start + lift * frame.up, mode="step", start=weights)
        weights = r.weights
        assert r.error <= REACH * body.height, lift
        maps = body.maps(r)
        assert _still(maps, ["pelvis"] + _limb("left", LEG) + _limb("right", LEG)) == 0
        assert _still(maps, _limb("right", ARM) + ["head"], carrier="chest") <= 1e-9
    d = Deformer(body.mesh, body.rig.handles)
    P = d.deform(body.maps(r))
    legs = np.concatenate([body.rig.parts[h] for h in _limb("left", LEG) + _limb("right", LEG)])
    assert np.linalg.norm(P[legs] - body.mesh.vertices[legs], axis=1).max() <= STILL * body.height


def test_an_unreachable_hand_target_stops_at_the_nearest_reachable_pose(body):
    frame = body.rig.frame
    v = body.vertex("left_hand", frame.left)
    p, shoulder = body.mesh.vertices[v], body.rig.joints["left_shoulder"]
    target = shoulder + 1.5 * body.height * (frame.left + frame.up) / np.sqrt(2)
    r = body.drag("left_hand", v, target)
    assert not r.reached
    # a straight arm pointed at the target, without the spine, is reachable: no worse than it
    assert r.error <= np.linalg.norm(target - shoulder) - np.linalg.norm(p - shoulder) + REACH * body.height
    assert _still(body.maps(r), _limb("left", LEG) + _limb("right", LEG)) == 0


def test_a_foot_drag_reaches_and_moves_only_its_leg(body):
    frame = body.rig.frame
    v = body.vertex("left_foot", -frame.up)
    for lift in (0.05, 0.1):
        target = body.mesh.vertices[v] + lift * body.height * (frame.front + frame.up)
        r = body.drag("left_foot", v, target)
        assert r.reached and r.error <= REACH * body.height
        others = ["pelvis", "chest", "head"] + _limb("left", ARM) + _limb("right", ARM) + _limb("right", LEG)
        assert _still(body.maps(r), others) == 0
    r = body.drag("left_foot", v, body.mesh.vertices[v] - 0.5 * body.height * frame.up)   # into the floor
    assert not r.reached and r.error <= 0.5 * body.height + REACH * body.height


def test_a_head_drag_uses_the_neck_first_and_the_spine_when_needed(body):
    frame = body.rig.frame
    v = body.vertex("head", frame.up)
    M = body.lib.blend({"neck_bend": 0.3, "head_turn": 0.2})["head"]
    r = body.drag("head", v, M[:3, :3] @ body.mesh.vertices[v] + M[:3, 3])
    assert r.reached and set(r.moved) <= set(body.rig.posing.chains["head"][0])
    assert _still(body.maps(r), ["chest"] + _limb("left", ARM) + _limb("right", ARM)) <= STILL
    M = body.lib.blend({"spine_bend": 0.4, "neck_bend": 0.3})["head"]   # a bow: beyond the neck's reach
    r = body.drag("head", v, M[:3, :3] @ body.mesh.vertices[v] + M[:3, 3])
    assert r.reached and r.weights["spine_bend"] > 0
    assert _still(body.maps(r), ["pelvis"] + _limb("left", LEG) + _limb("right", LEG)) == 0


def test_a_drag_holds_the_walk_poses_at_their_weights(body):
    frame = body.rig.frame
    v = body.vertex("left_hand", frame.left)
    start = {"left_knee_flexion": 0.3, "left_hip_flexion": -0.2}
    r = body.drag("left_hand", v, body.mesh.vertices[v] + 0.05 * body.height * frame.front, start=start)
    assert r.reached and all(r.weights[k] == w for k, w in start.items())


def test_chains_and_ranges_are_found_by_name_among_a_librarys_poses():
    from engine.core.rigging.posingposes import drag_bounds, drag_chains

    names = ["left_hip_flexion", "left_elbow_flexion", "spine_bend", "left_spine_bend", "arms_down"]
    chains = drag_chains(names)
    assert chains["left_hand"] == [["left_elbow_flexion"], ["spine_bend"]] and "left_foot" not in chains
    assert chains["right_hand"] == [["spine_bend"]] and "pelvis" not in chains
    assert drag_bounds(names) == {"left_elbow_flexion": [0.0, 1.0], "spine_bend": [-1.0, 1.0]}


def test_unknown_posing_amplitudes_are_refused(body):
    from engine.errors import ArgumentError

    with pytest.raises(ArgumentError) as info:
        posing_poses(body.rig.joints, body.rig.frame, {"elbow": 10})
    assert info.value.code == "rig_bad_amplitudes"


def test_a_foot_drag_turns_the_ankle_before_the_hip_and_leaves_the_other_leg(body):
    """A foot 5 % of the height forward and up: the hip turns a few degrees and the ankle the
    rest, so the other leg stays off the midline, and the crotch's midline, which the thighs'
    free zone shares, moves little (the fold took the hip 38 degrees: SMPL's crotch and the
    other inner thigh moved up to 4.9 % of the height)."""
    frame, V = body.rig.frame, body.mesh.vertices
    v = body.vertex("left_foot", -frame.up)
    r = body.drag("left_foot", v, V[v] + 0.05 * body.height * (frame.front + frame.up))
    assert r.reached and r.weights["left_leg_fold"] == 0 and abs(r.weights["left_thigh_flexion"]) < 0.1
    P = Deformer(body.mesh, body.rig.handles).deform(body.maps(r))
    leg = np.concatenate([body.rig.parts[h] for h in _limb("right", LEG)])
    moved = np.linalg.norm(P[leg] - V[leg], axis=1)
    edge = np.linalg.norm(V[body.mesh.edges[:, 0]] - V[body.mesh.edges[:, 1]], axis=1).mean()
    middle = 0.5 * (body.rig.joints["left_hip"] + body.rig.joints["right_hip"])
    off = np.abs((V[leg] - middle) @ frame.left) > 0.5 * edge
    assert moved[off].max() <= STILL * body.height and moved.max() <= 0.01 * body.height


def test_a_foot_drag_past_the_ankles_range_leaves_its_bound_for_the_fold(body):
    """The foot raised 10 % of the height: the ankle alone stops at its bound short of it; the
    next tier starts with the ankle back where it was, and the fold reaches."""
    foot = body.handles["left_foot"]
    v = int(foot.vertices[foot.weights.argmax()])   # as the README picks it
    r = body.drag("left_foot", v, body.mesh.vertices[v] + 0.1 * body.height * body.rig.frame.up)
    assert r.reached and r.error <= REACH * body.height and "left_leg_fold" in r.moved
