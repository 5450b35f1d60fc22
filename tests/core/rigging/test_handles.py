"""Handles: checked vertex sets with rigidity weights and a rotation centre, as plain data."""

import numpy as np
import pytest

from engine.core.rigging.handles import Handle
from engine.errors import HandleError


def test_weights_default_to_rigid_and_the_centre_to_the_centroid():
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 4, 0], [9, 9, 9]], float)
    h = Handle("h", [0, 1, 2])
    np.testing.assert_array_equal(h.weights, [1.0, 1.0, 1.0])
    np.testing.assert_allclose(h.center_in(V), [2 / 3, 4 / 3, 0])
    assert Handle("g", [3], center=(1, 2, 3)).center_in(V).tolist() == [1.0, 2.0, 3.0]


def test_plain_data_round_trips():
    h = Handle("hand", [5, 3, 8], weights=[1.0, 0.5, 0.0], center=(0.1, 0.2, 0.3), parent="forearm")
    back = Handle.from_dict(h.to_dict())
    assert back.name == "hand" and back.vertices.tolist() == [5, 3, 8] and back.parent == "forearm"
    np.testing.assert_array_equal(back.weights, h.weights)
    np.testing.assert_array_equal(back.center, h.center)
    assert "parent" not in Handle("h", [0]).to_dict() and Handle.from_dict({"name": "h", "vertices": [0]}).parent is None


def test_ids_are_checked_against_the_mesh_size():
    Handle("h", [0, 4]).check_against(5)
    with pytest.raises(HandleError) as err:
        Handle("h", [0, 5]).check_against(5)
    assert err.value.code == "handle_vertex_out_of_range"


@pytest.mark.parametrize("kwargs, code", [
    ({"vertices": []}, "handle_empty"),
    ({"vertices": [0, 1, 1]}, "handle_duplicate_vertices"),
    ({"vertices": [0, -2]}, "handle_vertex_out_of_range"),
    ({"vertices": [0, 1], "weights": [1.0, 1.5]}, "handle_bad_weights"),
    ({"vertices": [0, 1], "weights": [1.0]}, "handle_bad_weights"),
    ({"vertices": [0, 1], "center": [0, np.nan, 0]}, "handle_bad_center"),
    ({"vertices": [0, 1], "parent": "h"}, "handle_bad_parent"),
    ({"vertices": [0, 1], "parent": ""}, "handle_bad_parent"),
    ({"vertices": [0, 1], "parent": 3}, "handle_bad_parent"),
])
def test_bad_handles_raise_coded_errors(kwargs, code):
    with pytest.raises(HandleError) as err:
        Handle("h", **kwargs)
    assert err.value.code == code
