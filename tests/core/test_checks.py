"""Checked values: every validator refuses booleans, NaN, infinity and wrong shapes with the caller's code."""

import numpy as np
import pytest

from engine.core import checks
from engine.errors import ArgumentError, PoseError


@pytest.mark.parametrize("value", [True, "1", None, float("nan"), float("inf"), [1.0]])
def test_scalar_refuses_what_is_not_one_finite_number(value):
    with pytest.raises(PoseError) as err:
        checks.scalar(value, "angle", PoseError, "pose_bad_transform")
    assert err.value.code == "pose_bad_transform" and "angle" in err.value.message


def test_scalar_bounds_and_integers():
    assert checks.scalar(np.float32(2.5), "x") == 2.5 and checks.scalar(3.0, "n", integer=True) == 3
    for kwargs in ({"positive": True}, {"minimum": 1}, {"maximum": -1}, {"integer": True}):
        with pytest.raises(ArgumentError) as err:
            checks.scalar(0.5 if "integer" in kwargs else 0.0, "x", **kwargs)
        assert err.value.code == "bad_argument"


def test_vectors_arrays_and_unit_vectors():
    np.testing.assert_array_equal(checks.vector((1, 2, 3), "p"), [1, 2, 3])
    np.testing.assert_allclose(checks.unit_vector([0, 0, 5], "up"), [0, 0, 1])
    assert checks.array([[1, 2, 3]] * 4, "V", (None, 3)).shape == (4, 3)
    for bad in ("xyz", [1, 2], [1, 2, np.nan], {"x": 1}):
        with pytest.raises(ArgumentError):
            checks.vector(bad, "p")
    with pytest.raises(ArgumentError, match="non-zero"):
        checks.unit_vector([0, 0, 0], "up")
    with pytest.raises(ArgumentError, match=r"shape \(n,3\)"):
        checks.array([[1, 2]], "V", (None, 3))


def test_number_maps_check_names_and_values():
    assert checks.number_map({"a": 1, "b": 0.5}, "w") == {"a": 1.0, "b": 0.5}
    with pytest.raises(ArgumentError, match="unknown"):
        checks.number_map({"c": 1}, "w", known={"a", "b"})
    with pytest.raises(ArgumentError):
        checks.number_map({"a": -1}, "w", minimum=0)
    with pytest.raises(ArgumentError):
        checks.number_map([1, 2], "w")


def test_options_refuse_what_the_function_does_not_take_and_bind_checks_a_call():
    def walk(deformer, steps=4, fps=24.0, progress=None):
        return steps

    assert checks.options({"steps": 2}, walk, exclude={"deformer", "progress"}) == {"steps": 2}
    with pytest.raises(ArgumentError, match=r"does not take \['stride'\]"):
        checks.options({"stride": 2}, walk, exclude={"deformer"})
    with pytest.raises(ArgumentError, match="progress"):
        checks.options({"progress": 1}, walk, exclude={"deformer", "progress"})
    checks.bind(walk, "walk", (None,), {"steps": 1})
    with pytest.raises(PoseError) as err:
        checks.bind(walk, "walk", (None,), {"bogus": 1}, error=PoseError, code="bad_energy")
    assert err.value.code == "bad_energy"
    with pytest.raises(ArgumentError, match="names must be strings"):
        checks.bind(walk, "walk", (None,), {3: 1})  # a request's map may have any keys
