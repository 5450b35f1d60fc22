"""Selections, rules, screen boxes, geodesic rigidity brushes and rotation centres."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from engine.core import brush, selection as sel
from engine.core.deformer import Deformer
from engine.errors import SelectionError
from engine.core.handles import Handle
from engine.core.mesh import Mesh
from engine.core.transforms import Transform

from tests.helpers import SHARED_MESHES


@pytest.fixture(scope="module")
def armadillo():
    return Mesh.load(SHARED_MESHES / "armadillo.obj")


@pytest.fixture(scope="module")
def hand():
    return Mesh.load(SHARED_MESHES / "hand-smpl-closed.obj")


@pytest.fixture(scope="module")
def fingers(hand):
    """The tallest finger above y = 0.75 and the closest vertex pair to its neighbour."""
    V = hand.vertices
    tips = sel.box(hand, [-1, 0.75, -1], [1, 1, 1])
    finger = sel.component(hand, int(tips[np.argmax(V[tips, 1])]), within=tips)
    others = sel.subtract(tips, finger)
    gap, j = cKDTree(V[others]).query(V[finger])
    k = int(np.argmin(gap))
    neighbour = sel.component(hand, int(others[j[k]]), within=tips)
    return finger, neighbour, int(finger[k]), float(gap[k])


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


# -- screen-space box ------------------------------------------------------------------------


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


# -- geodesic brush --------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["heat", "dijkstra"])
def test_geodesic_brush_does_not_bleed_to_the_neighbouring_finger(hand, fingers, method):
    finger, neighbour, seed, gap = fingers
    radius = 1.5 * gap
    ball = sel.sphere(hand, hand.vertices[seed], radius)
    ids, f = brush.footprint(hand, seed, radius, "linear", brush.Geodesics(hand, method))
    assert np.isin(ball, neighbour).sum() > 20
    assert not np.isin(ids, neighbour).any()
    assert seed in ids and len(ids) > 100
    assert f.max() == pytest.approx(1.0) and (f >= 0).all()


def test_heat_and_dijkstra_distances_agree_to_a_few_percent(hand, fingers):
    seed = fingers[2]
    heat = brush.Geodesics(hand, "heat").from_vertex(seed)
    edges = brush.Geodesics(hand, "dijkstra").from_vertex(seed)
    far = edges > 0.05
    ratio = heat[far] / edges[far]
    assert 0.85 < np.median(ratio) <= 1.01


def test_falloffs_run_from_one_at_the_centre_to_zero_at_the_radius(hand, fingers):
    seed, geo = fingers[2], brush.Geodesics(hand, "dijkstra")
    d = geo.from_vertex(seed)
    for name in ("linear", "smooth"):
        ids, f = brush.footprint(hand, seed, 0.05, name, geo)
        order = np.argsort(d[ids])
        assert f[order][0] == 1.0 and np.all(np.diff(f[order]) <= 1e-12)
    ids, f = brush.footprint(hand, hand.vertices[seed] + 1e-4, 0.05, "constant", geo)
    assert seed in ids and (f == 1).all()


def test_painting_set_scale_add_and_zero_removes(hand, fingers):
    finger, _, seed, _ = fingers
    geo = brush.Geodesics(hand, "dijkstra")
    h = Handle("finger", finger)
    ids, _ = brush.footprint(hand, seed, 0.03, "constant", geo)
    halved = brush.paint(hand, h, seed, 0.03, 0.5, "constant", "scale", geo)
    inside = np.isin(halved.vertices, ids)
    assert np.allclose(halved.weights[inside], 0.5) and np.allclose(halved.weights[~inside], 1)
    added = brush.paint(hand, halved, seed, 0.03, 0.25, "constant", "add", geo)
    was_in = np.isin(added.vertices, sel.intersect(ids, finger))
    joined = np.isin(added.vertices, sel.subtract(ids, finger))
    assert np.allclose(added.weights[was_in], 0.75) and np.allclose(added.weights[joined], 0.25)
    removed = brush.paint(hand, added, seed, 0.03, 0.0, "constant", "set", geo)
    assert not np.isin(removed.vertices, ids).any()
    assert len(removed.vertices) == len(sel.subtract(finger, ids))
    grown = brush.paint(hand, h, int(sel.subtract(sel.grow(hand, finger, 3), finger)[0]),
                        0.02, 1.0, "smooth", "set", geo)
    assert len(grown.vertices) > len(finger) and np.isin(finger, grown.vertices).all()


def test_painted_rigidity_one_two_thirds_one_third_gives_the_semirigid_bend(hand, fingers):
    """The paper's Fig. 2: weights 1, 2/3, 1/3 (then 0) from the tip soften the bend in order."""
    finger, _, _, _ = fingers
    V = hand.vertices
    tip = int(finger[np.argmax(V[finger, 1])])
    geo = brush.Geodesics(hand)
    d = geo.from_vertex(tip)
    length = d[finger].max()
    painted = "tip"
    for value, fraction in ((1 / 3, 0.75), (2 / 3, 0.5), (1.0, 0.25)):
        painted = brush.paint(hand, painted, tip, fraction * length, value, "constant", "set", geo)
    bands = [painted.vertices[np.isclose(painted.weights, w)] for w in (1, 2 / 3, 1 / 3)]
    assert all(len(b) > 20 for b in bands) and sum(map(len, bands)) == len(painted.vertices)

    base = Handle("palm", sel.box(hand, [-1, -1, -1], [1, 0.55, 1]))
    joint = brush.center(hand, {"joint": [{"vertices": finger.tolist()},
                                          {"op": "subtract", "of": [{"vertices": list(range(hand.n_vertices))},
                                                                   {"vertices": finger.tolist()}]}]})
    M = Transform(axis=(1, 0, 0), angle=40, center=joint).matrix()
    target = V @ M[:3, :3].T + M[:3, 3]

    def band_errors(s):
        """Mean distance from the rigid target per band, with weights ``1 - s (1 - w)``."""
        h = Handle("tip", painted.vertices, 1 - s * (1 - painted.weights))
        P = Deformer(hand, [base, h]).deform({"tip": M})
        return P, [float(np.linalg.norm(P[b] - target[b], axis=1).mean()) for b in bands]

    results = [band_errors(s) for s in np.linspace(0, 1, 6)]
    graded = results[-1][1]
    assert graded[0] < graded[1] < graded[2]
    third = [errors[2] for _, errors in results]
    assert np.all(np.diff(third) > 0)
    # smooth: equal steps in the weights move the surface by steps that grow gently, no jump
    steps = np.array([np.abs(b[0] - a[0]).max() for a, b in zip(results, results[1:])])
    assert np.all(steps > 0) and np.all(steps[1:] / steps[:-1] < 2.5)
    assert steps.max() < 0.5 * steps.sum()


# -- rotation centres ------------------------------------------------------------------------


def test_joint_ring_circle_fit_sits_on_the_finger_axis(hand, fingers):
    finger = fingers[0]
    rest = sel.subtract(np.arange(hand.n_vertices), finger)
    ring = brush.joint_ring(hand, finger, rest)
    c = brush.ring_center(hand, ring, "circle")
    r = np.linalg.norm(hand.vertices[ring] - c, axis=1)
    assert len(ring) > 10 and r.std() < 0.25 * r.mean()
    assert abs(c[1] - 0.75) < 0.01
    assert np.allclose(brush.ring_center(hand, ring, "centroid"), hand.vertices[ring].mean(axis=0))
    h = Handle("f", finger, np.linspace(0, 1, len(finger)))
    assert np.allclose(brush.weighted_centroid(hand, h),
                       (h.weights[:, None] * hand.vertices[finger]).sum(0) / h.weights.sum())
    assert np.allclose(brush.center(hand, {"vertex": int(finger[0])}), hand.vertices[finger[0]])
    assert np.allclose(brush.center(hand, {"centroid": {"vertices": finger.tolist()}}),
                       brush.centroid(hand, finger))
    with pytest.raises(SelectionError) as err:
        brush.ring_center(hand, finger[:2], "circle")
    assert err.value.code == "selection_degenerate_ring"


# -- composition, rules, topology ------------------------------------------------------------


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


# -- errors ----------------------------------------------------------------------------------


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


@pytest.mark.parametrize("kwargs, code", [
    ({"radius": 0}, "selection_bad_radius"),
    ({"radius": float("nan")}, "selection_bad_radius"),
    ({"falloff": "gaussian"}, "paint_bad_falloff"),
    ({"mode": "multiply"}, "paint_bad_mode"),
    ({"value": 1.5}, "paint_bad_value"),
    ({"value": -1, "mode": "scale"}, "paint_bad_value"),
    ({"at": [0, 0]}, "selection_bad_point"),
    ({"at": 10 ** 9}, "selection_bad_vertex"),
])
def test_bad_brush_strokes_give_coded_errors(hand, kwargs, code):
    args = {"at": 0, "radius": 0.01, "value": 1.0, "falloff": "smooth", "mode": "set"}
    args.update(kwargs)
    with pytest.raises(SelectionError) as err:
        brush.paint(hand, Handle("h", [0, 1, 2]), geodesics=brush.Geodesics(hand, "dijkstra"), **args)
    assert err.value.code == code


def test_painting_every_vertex_away_is_a_coded_error(hand):
    with pytest.raises(SelectionError) as err:
        brush.paint(hand, Handle("h", [0]), 0, 0.05, 0.0, "constant", "set", brush.Geodesics(hand, "dijkstra"))
    assert err.value.code == "paint_empty_handle"
    with pytest.raises(SelectionError) as err:
        brush.Geodesics(hand, "exact")
    assert err.value.code == "paint_bad_method"
