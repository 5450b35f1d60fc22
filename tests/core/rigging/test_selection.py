"""Selections: shapes, screen boxes, picking, topology, set operations and rules as data."""

import json

import numpy as np
import pytest

from engine.core.rigging import selection as sel
from engine.errors import SelectionError
from engine.core.poses.transforms import Transform


def front_facing(mesh, eye):
    """``(n,)`` bool: the vertex touches a triangle whose normal faces ``eye``."""
    V, F = mesh.vertices, mesh.faces
    normal = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    view = V[F].mean(axis=1) - eye
    dot = (normal * view).sum(axis=1) / np.linalg.norm(normal, axis=1) / np.linalg.norm(view, axis=1)
    least = np.full(mesh.n_vertices, np.inf)
    for k in range(3):
        np.minimum.at(least, F[:, k], dot)
    return least < 1e-3


def test_visible_only_screen_box_selects_no_vertex_on_the_back(armadillo):
    cam = sel.Camera(position=(0, 0, 3), target=(0, -0.07, 0), fov=30, width=512, height=512)
    rect = [0, 0, 511, 511]
    seen = sel.screen_box(armadillo, cam, rect, visible_only=True)
    everything = sel.screen_box(armadillo, cam, rect)
    facing = front_facing(armadillo, cam.position)
    assert 0.3 * armadillo.n_vertices < len(seen) < 0.7 * armadillo.n_vertices
    assert facing[seen].all()
    assert len(everything) == armadillo.n_vertices
    assert (~facing[everything]).sum() > 0.3 * armadillo.n_vertices
    assert np.isin(seen, everything).all()


def test_screen_box_keeps_only_vertices_projecting_inside_the_rectangle(armadillo):
    cam = sel.Camera(position=(0, 0, 3), target=(0, 0, 0), fov=30, width=400, height=300)
    left = sel.screen_box(armadillo, cam, [0, 0, 199, 299])
    right = sel.screen_box(armadillo, cam, [200, 0, 399, 299])
    # the camera's right is +x when looking down -z from +z
    assert (armadillo.vertices[left, 0] <= 1e-9).all() and (armadillo.vertices[right, 0] >= -1e-3).all()
    assert len(sel.intersect(left, right)) == 0


def test_pick_lands_on_the_surface_under_the_pixel(armadillo):
    cam = sel.Camera(position=(0, 0, 3), target=(0, 0, 0), fov=30, width=400, height=400)
    p = sel.pick(armadillo, cam, (200, 200))
    pixel, depth = cam.project(p[None])
    assert np.allclose(pixel, [[200, 200]], atol=1e-3) and 0 < depth[0] < 3
    assert np.min(np.linalg.norm(armadillo.vertices - p, axis=1)) < 0.01
    with pytest.raises(SelectionError) as err:
        sel.pick(armadillo, cam, (5, 5))
    assert err.value.code == "selection_pick_missed"


def test_set_operations_return_sorted_unique_int64(hand):
    a, b = [5, 3, 3, 9], np.array([9, 1])
    assert sel.union(a, b).tolist() == [1, 3, 5, 9]
    assert sel.intersect(a, b).tolist() == [9]
    assert sel.subtract(a, b).tolist() == [3, 5]
    for ids in (sel.union(a, b), sel.sphere(hand, hand.vertices[0], 0.05), sel.grow(hand, [0], 2)):
        assert ids.dtype == np.int64 and np.all(np.diff(ids) > 0)


def test_shapes_agree_with_their_definitions(hand):
    V = hand.vertices
    c = V.mean(axis=0)
    assert np.array_equal(sel.sphere(hand, c, 0.1), np.flatnonzero(np.linalg.norm(V - c, axis=1) <= 0.1))
    lo, hi = c - 0.05, c + [0.05, 0.2, 0.05]
    aabb = sel.box(hand, lo, hi)
    assert np.array_equal(sel.oriented_box(hand, (lo + hi) / 2, (hi - lo) / 2), aabb)
    R = Transform(axis=(0, 0, 1), angle=90).matrix()[:3, :3]
    turned = sel.oriented_box(hand, (lo + hi) / 2, (hi - lo) / 2, axes=R)
    swapped = sel.oriented_box(hand, (lo + hi) / 2, ((hi - lo) / 2)[[1, 0, 2]])
    assert np.array_equal(turned, swapped)


def test_grow_and_shrink_by_rings(hand):
    seed = [100]
    one, two = sel.grow(hand, seed, 1), sel.grow(hand, seed, 2)
    assert np.array_equal(one, sel.union(seed, hand.adjacency[100].indices))
    assert np.isin(one, two).all() and len(two) > len(one)
    assert np.array_equal(sel.shrink(hand, two, 1), one)
    assert np.array_equal(sel.grow(hand, seed, 0), [100])
    patch = sel.sphere(hand, hand.vertices[100], 0.05)
    assert np.isin(sel.shrink(hand, sel.grow(hand, patch, 2), 2), sel.grow(hand, patch, 2)).all()
    assert np.isin(patch, sel.shrink(hand, sel.grow(hand, patch, 2), 2)).all()


def test_component_and_vertex_group_weights(hand):
    assert len(sel.component(hand, 0)) == hand.n_vertices
    w = np.zeros(hand.n_vertices)
    w[[4, 8, 15]] = [0.2, 0.6, 1.0]
    assert sel.by_weights(hand, w).tolist() == [4, 8, 15]
    assert sel.by_weights(hand, w, threshold=0.5).tolist() == [8, 15]
    assert sel.by_weights(hand, {"8": 0.6, 15: 1.0, 4: 0.2}, 0.5).tolist() == [8, 15]


def test_rules_evaluate_like_the_calls_and_survive_json(hand, fingers):
    finger, neighbour, seed, _ = fingers
    c = hand.vertices[seed].tolist()
    cam = {"position": [0, 0.5, 3], "target": [0, 0.5, 0], "fov": 30, "width": 300, "height": 300}
    rule = {"op": "union", "of": [
        {"op": "subtract", "of": [{"sphere": {"center": c, "radius": 0.1}},
                                  {"component": {"seed": int(neighbour[0]),
                                                 "within": {"box": {"min": [-1, 0.75, -1],
                                                                    "max": [1, 1, 1]}}}}]},
        {"grow": 2, "of": {"vertices": [int(finger[0])]}},
        {"shrink": 1, "of": {"weights": {"values": {"1": 1.0, "2": 1.0}, "threshold": 0.5}}},
        {"op": "intersect", "of": [{"screen_box": {"camera": cam, "rect": [0, 0, 150, 300],
                                                   "visible_only": True}},
                                   {"oriented_box": {"center": c, "half_extents": [0.05] * 3}}]},
    ]}
    expected = sel.union(
        sel.subtract(sel.sphere(hand, c, 0.1), neighbour),
        sel.grow(hand, [finger[0]], 2),
        sel.intersect(sel.screen_box(hand, sel.Camera(**cam), [0, 0, 150, 300], True),
                      sel.oriented_box(hand, c, [0.05] * 3)))
    ids = sel.select(hand, rule)
    assert np.array_equal(ids, expected)
    assert np.array_equal(sel.select(hand, json.loads(json.dumps(rule))), ids)
    resolved = {"vertices": ids.tolist()}
    assert np.array_equal(sel.select(hand, json.loads(json.dumps(resolved))), ids)
    assert np.array_equal(sel.select(hand, {"component": 0}), np.arange(hand.n_vertices))
    camera = sel.Camera(**cam)
    assert np.allclose(sel.Camera(**camera.to_dict()).project(hand.vertices)[0],
                       camera.project(hand.vertices)[0])


@pytest.mark.parametrize("rule, code", [
    ({"sphere": {"center": [9, 9, 9], "radius": 0.1}}, "selection_empty"),
    ({"op": "subtract", "of": [{"vertices": [1, 2]}, {"vertices": [1, 2]}]}, "selection_empty"),
    ({"sphere": {"center": [0, 0, 0], "radius": 0}}, "selection_bad_radius"),
    ({"sphere": {"center": [0, 0, 0], "radius": -1}}, "selection_bad_radius"),
    ({"sphere": {"center": [0, 0], "radius": 1}}, "selection_bad_point"),
    ({"sphere": {"centre": [0, 0, 0], "radius": 1}}, "selection_bad_rule"),
    ({"op": "xor", "of": [{"vertices": [1]}]}, "selection_unknown_op"),
    ({"lasso": {}}, "selection_unknown_op"),
    ({"op": "union", "of": []}, "selection_bad_rule"),
    ({"sphere": {}, "box": {}}, "selection_bad_rule"),
    ("sphere", "selection_bad_rule"),
    ({"grow": -1, "of": {"vertices": [1]}}, "selection_bad_rings"),
    ({"vertices": [10 ** 9]}, "selection_bad_vertex"),
    ({"component": 1.5}, "selection_bad_vertex"),
    ({"box": {"min": [1, 1, 1], "max": [0, 0, 0]}}, "selection_bad_box"),
    ({"screen_box": {"camera": {"position": [1, 2, 3], "target": [1, 2, 3]}, "rect": [0, 0, 9, 9]}},
     "selection_bad_camera"),
    ({"screen_box": {"camera": {"position": [0, 0, 3], "target": [0, 0, 0], "up": [0, 0, 1]},
                     "rect": [0, 0, 9, 9]}}, "selection_bad_camera"),
    ({"screen_box": {"camera": {"position": [0, 0, 3], "target": [0, 0, 0], "fov": 180},
                     "rect": [0, 0, 9, 9]}}, "selection_bad_camera"),
    ({"screen_box": {"camera": {"position": [0, 0, 3], "target": [0, 0, 0], "width": 0},
                     "rect": [0, 0, 9, 9]}}, "selection_bad_camera"),
    ({"screen_box": {"camera": {"position": [0, 0, 3], "target": [0, 0, 0]}, "rect": [9, 0, 0, 9]}},
     "selection_bad_rect"),
    ({"screen_box": {"camera": {"position": [0, 0, -3], "target": [0, 0, -6]}, "rect": [0, 0, 640, 480]}},
     "selection_empty"),
    ({"weights": {"values": [1.0, 2.0]}}, "selection_bad_weights"),
])
def test_bad_rules_give_coded_errors(hand, rule, code):
    with pytest.raises(SelectionError) as err:
        sel.select(hand, rule)
    assert err.value.code == code
    assert err.value.to_dict()["code"] == code


def _finishes(fn, seconds):
    """``fn()``'s value if it returns within ``seconds`` (on a thread), else fail."""
    import threading

    box = {}

    def run():
        try:
            box["value"] = fn()
        except Exception as exc:  # noqa: BLE001 - raised again in the test's thread
            box["error"] = exc

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(seconds)
    assert not worker.is_alive(), f"still running after {seconds} s"
    if "error" in box:
        raise box["error"]
    return box["value"]


def test_grow_and_shrink_by_huge_ring_counts_finish_at_once():
    from engine.core.geometry.shapes import tube

    mesh = tube(radius=0.1, height=1.0, resolution=12, split=40)  # ~500 vertices, a long diameter
    everything = _finishes(lambda: sel.select(mesh, {"grow": 1_000_000_000, "of": {"vertices": [0]}}), 5)
    assert len(everything) == mesh.n_vertices
    with pytest.raises(SelectionError) as info:
        _finishes(lambda: sel.select(mesh, {"shrink": 2 ** 64 - 1, "of": {"vertices": list(range(100))}}), 5)
    assert info.value.code == "selection_empty"
    near = sel.select(mesh, {"grow": 2, "of": {"vertices": [0]}})
    ring = set(mesh.adjacency[0].indices)
    assert ring <= set(near) and len(near) > len(ring) + 1


def test_a_rule_combining_too_many_rules_is_refused_before_any_work():
    from engine.core.geometry.shapes import tube

    mesh = tube(radius=0.1, height=1.0, resolution=8, split=4)
    rule = {"op": "union", "of": [{"sphere": {"center": [0, 0, 0], "radius": 1}}] * 100}
    with pytest.raises(SelectionError) as info:
        sel.select(mesh, rule)
    assert info.value.code == "selection_bad_rule"
