"""The compiled kernels against plain matrix products of :class:`Transform` (eq. 4, left to right)."""

import numpy as np
import pytest

from engine.core.poses import kernels
from engine.core.poses.library import PoseLibrary
from engine.core.poses.transforms import Transform

CENTERS = {"a": (0.0, 0.0, 0.0), "b": (1.0, 0.0, 0.0)}


@pytest.fixture(scope="module")
def library():
    lib = PoseLibrary(CENTERS)
    lib.create("bend")
    lib.step("bend", ["a", "b"], rotate={"axis": (0, 0, 1), "angle": 50})
    lib.step("bend", ["b"], rotate={"axis": (1, 0, 0), "angle": -30}, translate=(0, 0.2, 0))
    lib.create("lift")
    lib.step("lift", ["b"], translate=(0.1, 0.3, -0.2))
    return lib


def expected_maps(library, order, weights):
    """Eq. (4) with numpy: per handle, the product over poses (in order) of their scaled steps."""
    out = {h: np.eye(4) for h in CENTERS}
    for name in order:
        for step in library.get(name).steps:
            for h in step.handles:
                out[h] = out[h] @ step.transform.scaled(weights[name]).matrix()
    return out


@pytest.mark.parametrize("weights", [{"bend": 1.0, "lift": 0.0}, {"bend": 0.4, "lift": 0.7},
                                     {"bend": -0.5, "lift": 1.5}])
def test_blend_maps_equals_the_product_of_scaled_transforms(library, weights):
    compiled = library.compiled()
    order = library.indices(["bend", "lift"])
    maps = kernels.blend_maps(*compiled.arrays, order, np.array([weights["bend"], weights["lift"]]))
    expected = expected_maps(library, ["bend", "lift"], weights)
    for k, h in enumerate(compiled.handles):
        np.testing.assert_allclose(maps[k], expected[h][:3], atol=1e-12)


def test_pose_map_of_one_pose_and_alone_costs_agree_with_numpy(library):
    compiled = library.compiled()
    out = np.empty((3, 4))
    h = compiled.handles.index("b")
    kernels.pose_map(*compiled.arrays, 0, h, 0.5, out)
    # the two-handle step turns about the first handle's centre, the second step about b's own
    expected = (Transform((0, 0, 1), 25, CENTERS["a"]).matrix()
                @ Transform((1, 0, 0), -15, CENTERS["b"], (0, 0.1, 0)).matrix())
    np.testing.assert_allclose(out, expected[:3], atol=1e-12)
    points, targets = np.array([[2.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]])
    costs = kernels.alone_costs(*compiled.arrays, np.array([h]), points, targets)
    for p, name in enumerate(library.names):
        M = expected_maps(library, [name], {name: 1.0})["b"]
        assert costs[p] == pytest.approx(((M[:3, :3] @ points[0] + M[:3, 3] - targets[0]) ** 2).sum())
