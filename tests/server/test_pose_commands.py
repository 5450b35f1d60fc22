"""Pose, blend, drag and walk commands over the protocol, and poses surviving a restart."""

import numpy as np
import pytest

from clients.python.client import RemoteError
from tests.helpers import EngineProcess

Y = [0.0, 1.0, 0.0]


def error_code(call, *args, **kwargs):
    with pytest.raises(RemoteError) as info:
        call(*args, **kwargs)
    return info.value.code


def limb(client, name):
    """A tube along z: fixed 'base', rigid 'tip' half rotating about the origin, 'end' cap."""
    from engine.core.geometry.shapes import tube

    mesh = tube(radius=0.08, height=1.0, resolution=16, split=20)
    V, F = mesh.vertices, mesh.faces
    z = V[:, 2]
    client.upload(name, V, F)
    client.set_handle(name, "base", np.flatnonzero(z < -0.35))
    client.set_handle(name, "tip", np.flatnonzero(z > 0.1), center=[0, 0, 0])
    client.set_handle(name, "end", np.flatnonzero(z > 0.45))
    return V


def sculpt(client, name):
    client.pose_create(name, "bend")
    client.pose_step(name, "bend", ["tip", "end"], rotate={"axis": Y, "angle": 60})
    client.pose_create(name, "lift")
    client.pose_step(name, "lift", ["tip", "end"], translate=[0.2, 0.1, 0.0])


def test_pose_create_step_undo_list_delete(client):
    limb(client, "p1")
    sculpt(client, "p1")
    assert client.poses("p1") == ["bend", "lift"]
    client.pose_step("p1", "lift", ["end"], rotate={"axis": Y, "angle": 10, "center": [0, 0, 0.5]})
    client.pose_undo("p1", "lift")
    client.pose_delete("p1", "lift")
    assert client.poses("p1") == ["bend"]
    assert error_code(client.pose_create, "p1", "bend") == "pose_exists"
    assert error_code(client.pose_step, "p1", "nope", ["tip"], translate=[0, 0, 1]) == "unknown_pose"
    assert error_code(client.pose_step, "p1", "bend", ["nope"], translate=[0, 0, 1]) == "unknown_handle"
    assert error_code(client.pose_step, "p1", "bend", ["tip"]) == "missing_argument"
    assert error_code(client.pose_step, "p1", "bend", ["tip"], rotate={"axis": [0, 0, 0], "angle": 5}) \
        == "pose_zero_axis"
    client.pose_create("p1", "empty")
    assert error_code(client.pose_undo, "p1", "empty") == "pose_nothing_to_undo"


def test_blend_of_one_pose_rotates_the_tip(client):
    V = limb(client, "p2")
    sculpt(client, "p2")
    rest = client.blend("p2", {"bend": 0.0})
    np.testing.assert_allclose(rest, V, atol=1e-4)
    bent = client.blend("p2", {"bend": 1.0})
    end = V[:, 2] > 0.45
    assert bent[end, 0].mean() > 0.3  # 60 degrees about y at the origin swings the end along +x
    ordered = client.blend("p2", {"bend": 1, "lift": 1}, order=["lift", "bend"])
    assert np.abs(ordered - client.blend("p2", {"bend": 1, "lift": 1}, order=["bend", "lift"])).max() > 0.01
    assert error_code(client.blend, "p2", {"nope": 1}) == "unknown_pose"
    assert error_code(client.blend, "p2", {"bend": "x"}) == "bad_argument"


def test_drag_finds_the_weights_of_a_sculpted_pose(client):
    V = limb(client, "p3")
    sculpt(client, "p3")
    v = int(np.flatnonzero(V[:, 2] > 0.45)[0])
    target = client.blend("p3", {"bend": 0.5}, order=["bend"])[v].astype(float)
    r = client.drag("p3", [{"handle": "end", "vertex": v, "target": target}], energy={}, mode="converge")
    assert r["error"] < 0.01 and r["reached"]
    np.testing.assert_allclose(r["vertices"][v], target, atol=0.01)
    assert set(r["weights"]) == {"bend", "lift"}
    assert error_code(client.drag, "p3", [{"handle": "end", "vertex": 10 ** 9, "target": [0, 0, 0]}]) \
        == "handle_vertex_out_of_range"
    assert error_code(client.drag, "p3", []) == "bad_argument"
    assert error_code(client.drag, "p3", [{"handle": "end", "vertex": v, "target": [0, 0, 0]}],
                      energy={"bogus": 1}) == "bad_energy"


def test_drag_holds_poses_off_the_constraints_bounds_weights_and_settles(client):
    V = limb(client, "p9")
    sculpt(client, "p9")
    client.pose_create("p9", "wave")
    client.pose_step("p9", "wave", ["base"], translate=[0.0, 0.0, -0.05])
    v = int(np.flatnonzero(V[:, 2] > 0.45)[0])
    far = (V[v] + [1.0, 0.5, 0.0]).tolist()  # lift at weight 5: out of the default bounds
    r = client.drag("p9", [{"handle": "end", "vertex": v, "target": far}], mode="settle", budget_ms=30)
    assert r["moved"] == ["bend", "lift"] or sorted(r["moved"]) == ["bend", "lift"]
    assert r["weights"]["wave"] == 0.0 and not r["reached"] and r["seconds"] < 0.5
    assert all(0.0 <= w <= 1.0 for w in r["weights"].values())
    free = client.drag("p9", [{"handle": "end", "vertex": v, "target": far}], mode="converge", bounds=None)
    assert free["error"] < 0.05 * r["error"] and free["weights"]["lift"] > 4
    per_pose = client.drag("p9", [{"handle": "end", "vertex": v, "target": far}], mode="converge",
                           bounds={"lift": [0, 3]})                 # lift on its own, the others [0, 1]
    assert 1.5 < per_pose["weights"]["lift"] <= 3 and 0 <= per_pose["weights"]["bend"] <= 1
    assert error_code(client.drag, "p9", [{"handle": "end", "vertex": v, "target": far}],
                      bounds={"lift": [0, 1, 2]}) == "bad_argument"
    assert error_code(client.drag, "p9", [{"handle": "end", "vertex": v, "target": far}], bounds=[1, 0]) \
        == "bad_argument"
    assert error_code(client.drag, "p9", [{"handle": "end", "vertex": v, "target": far}], mode="gently") \
        == "bad_argument"


def test_poses_survive_kill_9(tmp_path):
    engine = EngineProcess(tmp_path, state=tmp_path / "state").start()
    with engine.client() as c:
        limb(c, "limb")
        sculpt(c, "limb")
        before = c.blend("limb", {"bend": 0.7, "lift": 0.3})
    engine.kill()
    engine.start()
    try:
        with engine.client() as c:
            assert c.poses("limb") == ["bend", "lift"]
            np.testing.assert_allclose(c.blend("limb", {"bend": 0.7, "lift": 0.3}), before, atol=1e-6)
    finally:
        engine.stop()


def test_scene_round_trip_keeps_poses(client):
    limb(client, "p4")
    sculpt(client, "p4")
    before = client.blend("p4", {"bend": 0.4, "lift": 1.0})
    client.save_scene("poses.json", meshes=["p4"])
    client.delete_mesh("p4")
    client.load_scene("poses.json")
    np.testing.assert_array_equal(client.blend("p4", {"bend": 0.4, "lift": 1.0}), before)


def test_animate_with_pose_weights(client):
    limb(client, "p5")
    sculpt(client, "p5")
    job = client.call("animate", mesh="p5", weights=[{"bend": t} for t in np.linspace(0, 1, 5)], refine=0)["job"]
    assert client.wait(job, timeout=30)["state"] == "done"
    frames = client.job_result(job)["vertices"]
    paper = client.call("pose.blend", mesh="p5", weights={"bend": 1.0}, refine=0)["vertices"]
    np.testing.assert_allclose(frames[-1], paper, atol=1e-5)
    refined = client.call("animate", mesh="p5", weights=[{"bend": t} for t in np.linspace(0, 1, 5)])["job"]
    assert client.wait(refined, timeout=60)["state"] == "done"
    result = client.job_result(refined)
    assert result["quality"] == {"refine": 2, "volume": False}  # jobs refine by default
    assert np.abs(result["vertices"][-1] - frames[-1]).max() > 1e-4
    assert client.call("deform", mesh="p5", transforms={}, refine=3)["vertices"].shape == frames[-1].shape


def test_walk_job_reports_frames_and_foot_slide(client):
    from engine.core.rigging.characters import biped

    character = biped()
    V = character.mesh.vertices
    client.upload("man", V, character.mesh.faces)
    for h in character.handles:
        if h.name in ("left_foot", "right_foot", "pelvis"):
            client.set_handle("man", h.name, h.vertices, weights=h.weights, center=h.center)
    assert error_code(client.walk, "man", "left_foot", "right_foot", 2, 0.3, bogus=1) == "bad_argument"
    assert error_code(client.walk, "man", "left_foot", "nope", 2, 0.3) == "unknown_handle"
    jobs = client.call("job.list")["jobs"]
    for bad, code in [({"root": "nope"}, "unknown_handle"), ({"handles": ["left_foot", "nope"]}, "unknown_handle"),
                      ({"up": [0, 0, 0]}, "walk_bad_direction"), ({"direction": [0, 2, 0]}, "walk_bad_direction"),
                      ({"in_place": True, "steps": 3}, "walk_bad_steps")]:
        steps = bad.pop("steps", 2)
        assert error_code(client.walk, "man", "left_foot", "right_foot", steps, 0.3, **bad) == code, bad
    assert error_code(client.call, "walk", mesh="man", right_foot="right_foot") == "missing_argument"
    assert client.call("job.list")["jobs"] == jobs        # refused before any job was queued
    job = client.walk("man", "left_foot", "right_foot", steps=2, step_length=0.3, slope_deg=0.0,
                      root="pelvis", fps=12)
    seen = []
    assert client.wait(job, on_progress=seen.append, timeout=60)["state"] == "done"
    r = client.job_result(job)
    assert r["vertices"].shape == (r["frames"], len(V), 3) and r["fps"] == 12
    assert 0 <= r["max_foot_slide"] < 0.05
    assert r["max_strain"] >= 0 and r["max_folded_faces"] >= 0 and r["loop_error"] is None
    loop = client.walk("man", "left_foot", "right_foot", steps=2, step_length=0.3, slope_deg=0.0,
                       root="pelvis", fps=12, in_place=True)
    assert client.wait(loop, timeout=60)["state"] == "done"
    assert client.job_result(loop, vertices=False)["loop_error"] < 1e-6   # direct mode: exact


def test_animate_moves_a_constraint_along_a_path_through_the_poses(client):
    V = limb(client, "p6")
    sculpt(client, "p6")
    end = int(np.flatnonzero(V[:, 2] > 0.45)[0])
    goal = client.blend("p6", {"bend": 0.8})[end]
    track = {"handle": "end", "vertex": end, "path": {"points": [V[end].tolist(), goal.tolist()]}}
    assert error_code(client.call, "animate", mesh="p6", tracks=[{**track, "handle": "nope"}]) == "unknown_handle"
    job = client.call("animate", mesh="p6", tracks=[track], duration=1.0, fps=10)["job"]
    assert client.wait(job, timeout=60)["state"] == "done"
    r = client.job_result(job)
    assert r["frames"] == 11 and r["vertices"].shape == (11, len(V), 3)
    assert np.linalg.norm(r["vertices"][-1][end] - goal) < 0.02
    assert error_code(client.call, "handle.delete", mesh="p6", handle="end") == "handle_in_use"
    client.call("pose.delete", mesh="p6", pose="bend")
    client.call("pose.delete", mesh="p6", pose="lift")
    client.call("handle.delete", mesh="p6", handle="end")  # direct mode: no overlapping handle at rest
    track["handle"] = "tip"
    direct = client.call("animate", mesh="p6", tracks=[track], duration=1.0, fps=10, mode="direct")["job"]
    assert client.wait(direct, timeout=60)["state"] == "done"
    assert np.linalg.norm(client.job_result(direct)["vertices"][-1][end] - goal) < 1e-3


def test_rig_humanoid_stores_handles_poses_and_walk_settings_then_walk_uses_them(client):
    from engine.core.rigging.characters import biped

    c = biped()
    client.upload("man", c.mesh.vertices, c.mesh.faces)
    proposal = client.call("rig.humanoid", mesh="man", apply=False)
    assert not proposal["applied"] and client.call("handle.list", mesh="man")["handles"] == []
    r = client.call("rig.humanoid", mesh="man")
    assert r["notes"] == [] and r["source"] == "geometry"          # everything it needed showed
    assert r["still_arms"] == []                                   # both arms free: the clips turn them
    assert {"left_foot", "right_foot", "pelvis", "left_shin", "right_thigh", "head", "left_hand"} <= set(r["handles"])
    assert {h["handle"] for h in client.call("handle.list", mesh="man")["handles"]} == set(r["handles"])
    assert set(r["poses"]) <= set(client.poses("man")) and r["walk"]["mode"] == "pose"
    job = client.call("walk", mesh="man", steps=2, refine=0)["job"]    # refined walks: bench/walk.py
    assert client.wait(job, timeout=240)["state"] == "done"
    result = client.job_result(job, vertices=False)
    assert result["knee_flexion"] > 20 and isinstance(result["strained"], bool)
    assert (result["warning"] is not None) == result["strained"]
    assert error_code(client.call, "rig.humanoid", mesh="man", up=[0, 0, 0]) == "rig_bad_axis"


def test_a_hand_drag_on_a_rigged_humanoid_moves_only_its_chain(client):
    """rig.humanoid stores the posing chains and ranges; a drag uses them unless told otherwise."""
    from engine.core.rigging.characters import biped

    c = biped()
    V = c.mesh.vertices
    client.upload("poser", V, c.mesh.faces)
    rig = client.call("rig.humanoid", mesh="poser")
    assert "left_shoulder_abduction" in rig["sets"]["posing"] and "left_hip_flexion" in rig["sets"]["walk"]
    from engine.core.rigging.humanoid import rig_humanoid

    hand = next(h for h in rig_humanoid(c.mesh).handles if h.name == "left_hand")   # the same as the engine's
    v = int(hand.vertices[hand.weights >= 1][0])
    r = client.call("drag", mesh="poser", mode="converge",
                    constraints=[{"handle": "left_hand", "vertex": v, "target": (V[v] + [0, 0, 0.1]).tolist()}])
    assert r["reached"] and r["error"] <= 0.01 * 1.78
    assert all(p.startswith("left_") or p.startswith("spine_") for p in r["moved"])
    by_client = client.drag("poser", [{"handle": "left_hand", "vertex": v, "target": (V[v] + [0, 0, 0.1]).tolist()}],
                            mode="converge")   # the Python client leaves the bounds to the engine: the joints' ranges
    assert by_client["reached"] and min(by_client["weights"].values()) < 0   # a joint turned the other way
    legs = V[:, 1] < 0.75
    assert np.abs(np.asarray(r["vertices"])[legs] - V[legs]).max() <= 0.001 * 1.78
    far = (V[v] + [0, 3.0, 0]).tolist()   # out of reach: the joints go to their ends
    ranged = client.call("drag", mesh="poser", mode="converge", constraints=[{"handle": "left_hand", "vertex": v, "target": far}])
    unbounded = client.call("drag", mesh="poser", mode="converge", bounds=None,
                            constraints=[{"handle": "left_hand", "vertex": v, "target": far}])
    assert not ranged["reached"] and max(map(abs, ranged["weights"].values())) <= 2.0       # within the joint ranges
    assert max(map(abs, unbounded["weights"].values())) > 2.0                              # null: the paper's search
    free = client.call("drag", mesh="poser", chain=False, mode="step",
                       constraints=[{"handle": "left_hand", "vertex": v, "target": V[v].tolist()}])
    assert "left_hip_flexion" in free["moved"]   # the walk's pose swings the arm too
    client.pose_delete("poser", "left_shoulder_flexion")   # the chains are found by name: a deleted pose drops out
    r = client.call("drag", mesh="poser", constraints=[{"handle": "left_hand", "vertex": v, "target": V[v].tolist()}])
    assert "left_shoulder_abduction" in r["moved"] and "left_shoulder_flexion" not in r["moved"]
