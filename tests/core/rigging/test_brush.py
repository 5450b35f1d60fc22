"""Rigidity brushes over geodesic distance: falloffs, paint modes, joint rings, coded errors."""


import numpy as np
import pytest

from engine.core.rigging import brush, selection as sel
from engine.core.deformation.deformer import Deformer
from engine.errors import SelectionError
from engine.core.rigging.handles import Handle
from engine.core.poses.transforms import Transform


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
        P = Deformer(hand, [base, h], rigidity="paint").deform({"tip": M})  # the paper's weights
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
