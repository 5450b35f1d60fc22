"""Deformation quality of requests: defaults, stored settings, and meshes past the factor budget."""

import numpy as np
import pytest

from engine.core.deformer import Deformer
from engine.core.handles import Handle
from engine.core.mesh import Mesh
from engine.errors import ArgumentError, DeformError
from engine.server.commands.quality import JOB_REFINE, quality
from engine.server.protocol import Args
from tests.helpers import grid


@pytest.fixture(scope="module")
def deformers():
    """``(fits, over)``: one grid mesh's deformers within and past their factor budget."""
    mesh = Mesh(*grid(30))
    x = mesh.vertices[:, 0]
    handles = [Handle("left", np.flatnonzero(x <= x.min() + 1e-9)),
               Handle("right", np.flatnonzero(x >= x.max() - 1e-9))]
    fits = Deformer(mesh, handles)
    over = Deformer(mesh, handles, max_factor_bytes=0.5 * fits.factor_bytes)
    assert over.over_budget and not fits.over_budget
    return fits, over


def test_jobs_refine_by_default_and_interactive_requests_refine_auto(deformers):
    fits, _ = deformers
    assert quality({}, Args({}), job=True, deformer=fits) == {"refine": JOB_REFINE, "volume": False}
    assert quality({}, Args({}), job=False) == {"refine": "auto", "volume": False}
    assert quality({"deform": {"refine": "auto"}}, Args({}), job=True)["refine"] == JOB_REFINE
    assert quality({"deform": {"refine": 5}}, Args({"volume": True}), job=True)["refine"] == 5


def test_a_mesh_past_the_budget_gets_unrefined_jobs_and_a_refine_request_is_refused(deformers):
    _, over = deformers
    assert quality({}, Args({}), job=True, deformer=over)["refine"] == 0
    assert quality({"deform": {"refine": 5}}, Args({}), job=True, deformer=over)["refine"] == 0
    with pytest.raises(DeformError) as err:
        quality({}, Args({"refine": 3}), job=True, deformer=over)
    assert err.value.code == "refine_too_large"
    assert quality({}, Args({"refine": 0}), job=True, deformer=over)["refine"] == 0


def test_bad_quality_values_are_coded(deformers):
    with pytest.raises(ArgumentError) as err:
        quality({}, Args({"refine": -1}), job=True)
    assert err.value.code == "bad_refine"
