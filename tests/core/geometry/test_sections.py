"""Plane sections: loops, perimeters and centroids of many planes cut in one pass."""

import numpy as np

from engine.core.geometry.sections import Slicer
from engine.core.geometry.shapes import tube

N = 16


def two_tubes():
    """A 0.1-radius tube at the origin and a 0.05-radius one at x = 0.5, both along z."""
    a, b = tube(radius=0.1, resolution=N, split=8), tube(radius=0.05, resolution=N, split=8)
    V = np.vstack([a.vertices, b.vertices + (0.5, 0, 0)])
    F = np.vstack([a.faces, b.faces + len(a.vertices)])
    return Slicer(V, F)


def perimeter(radius):
    return 2 * N * radius * np.sin(np.pi / N)


def test_planes_across_two_tubes_give_two_loops_longest_first_in_the_order_asked():
    offsets = np.array([0.3, -0.8, 0.0, 0.125, -0.21])   # 0.8 is past the ends; 0.125 holds a ring
    sections = two_tubes().sections((0, 0, 1), offsets)

    assert [s.offset for s in sections] == list(offsets)
    assert [s.count for s in sections] == [2, 0, 2, 2, 2]
    for s in (s for s in sections if s.count):
        np.testing.assert_allclose(s.lengths, [perimeter(0.1), perimeter(0.05)], rtol=1e-12)
        np.testing.assert_allclose(s.centroids, [[0, 0, s.offset], [0.5, 0, s.offset]], atol=1e-12)


def test_many_unsorted_planes_each_get_their_own_loops_and_a_lone_plane_the_same():
    slicer = two_tubes()
    offsets = np.random.default_rng(3).uniform(-0.7, 0.7, 60)    # the tubes span z in [-0.5, 0.5]
    offsets[10] = offsets[20]                                     # a plane asked for twice
    for offset, s in zip(offsets, slicer.sections((0, 0, 1), offsets)):
        assert s.offset == offset and s.count == (2 if abs(offset) < 0.5 else 0)
        if s.count:
            np.testing.assert_allclose(s.lengths, [perimeter(0.1), perimeter(0.05)], rtol=1e-12)
            np.testing.assert_allclose(s.centroids[:, 2], offset, atol=1e-12)
    one = slicer.section((0, 0, 1), offsets[0])
    np.testing.assert_allclose(one.lengths, [perimeter(0.1), perimeter(0.05)][:one.count], rtol=1e-12)
    assert slicer.sections((0, 0, 1), []) == []
    assert slicer.section((0, 0, 1), 2.0).lengths.dtype == np.float64   # nothing cut


def test_a_tilted_plane_cuts_each_tube_in_an_ellipse():
    normal = np.array([0.0, 1.0, 1.0]) / np.sqrt(2)    # 45 degrees to both axes
    (s,) = two_tubes().sections(normal, [0.0])
    assert s.count == 2
    a, b = 0.1 * np.sqrt(2), 0.1                        # the first tube's ellipse
    ellipse = np.pi * (3 * (a + b) - np.sqrt((3 * a + b) * (a + 3 * b)))
    assert 1.2 * perimeter(0.1) < s.lengths[0] < ellipse   # a polygon inscribed in it
    np.testing.assert_allclose(s.lengths[1], s.lengths[0] / 2, rtol=1e-12)
    np.testing.assert_allclose(s.centroids, [[0, 0, 0], [0.5, 0, 0]], atol=1e-12)
