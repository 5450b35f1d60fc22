"""Paths: polylines and Catmull-Rom splines sampled by arc length, with easing."""

import numpy as np
import pytest

from engine.core.motion.paths import Path
from engine.errors import ArgumentError


def test_a_polyline_is_traversed_at_constant_speed():
    path = Path([[0, 0, 0], [1, 0, 0], [1, 3, 0]])
    assert path.length == pytest.approx(4.0)
    np.testing.assert_allclose(path.at([0.0, 0.25, 0.5, 1.0]), [[0, 0, 0], [1, 0, 0], [1, 1, 0], [1, 3, 0]])


def test_a_catmull_rom_spline_passes_through_its_control_points():
    points = np.array([[0, 0, 0], [1, 1, 0], [2, 0, 0], [3, 1, 1]], float)
    path = Path(points, kind="catmull-rom")
    dense = path.at(np.linspace(0, 1, 2001))
    for p in points:
        assert np.linalg.norm(dense - p, axis=1).min() < 2e-3
    assert path.length > np.linalg.norm(np.diff(points, axis=0), axis=1).sum()  # a curve, not the chords


def test_in_out_easing_starts_and_stops_slowly_and_tangents_are_unit():
    eased, plain = Path([[0, 0, 0], [1, 0, 0]], ease="in-out"), Path([[0, 0, 0], [1, 0, 0]])
    assert eased.at([0.1])[0, 0] < plain.at([0.1])[0, 0] and eased.at([0.5])[0, 0] == pytest.approx(0.5)
    np.testing.assert_allclose(np.linalg.norm(eased.tangent([0.0, 0.3, 1.0]), axis=1), 1.0)


def test_of_accepts_a_path_points_or_a_scene_map():
    path = Path([[0, 0, 0], [0, 0, 2]])
    assert Path.of(path) is path
    assert Path.of([[0, 0, 0], [0, 0, 2]]).length == 2.0
    assert Path.of(path.to_dict()).to_dict() == path.to_dict()


@pytest.mark.parametrize("args, code", [
    (([[0, 0, 0]],), "path_bad_points"),
    (([[0, 0, 0], [np.nan, 0, 0]],), "path_bad_points"),
    (([[0, 0, 0], [1, 0, 0]], "bezier"), "path_bad_kind"),
    (([[0, 0, 0], [1, 0, 0]], "polyline", "bounce"), "path_bad_ease"),
])
def test_bad_paths_are_coded_errors(args, code):
    with pytest.raises(ArgumentError) as err:
        Path(*args)
    assert err.value.code == code
    with pytest.raises(ArgumentError):
        Path.of({"points": [[0, 0, 0], [1, 0, 0]], "speed": 2})
