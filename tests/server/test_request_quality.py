"""Deformation quality of requests: defaults, stored settings, meshes past the factor budget, and
interactive requests' ``refine: "auto"`` (warm-started per mesh, converging on a held target)."""

import numpy as np
import pytest

from engine.core.deformation.deformer import Deformer
from engine.core.rigging.handles import Handle
from engine.core.geometry.mesh import Mesh
from engine.errors import ArgumentError, DeformError, RiglessError
from engine.server.commands.quality import JOB_REFINE, MOVING_SOLVES, quality
from engine.server.protocol import Args
from tests.helpers import grid, local_context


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


# -- interactive requests: refine "auto" (issue 28) ---------------------------------------------

def bent(angle):
    """The tip's transform: a turn of ``angle`` degrees about y through the tip's base."""
    from engine.core.poses.transforms import Transform

    return {"tip": Transform((0, 1, 0), angle, (0, 0, 0.3)).matrix()}


@pytest.fixture
def ctx(tmp_path):
    """A local engine with a tube 'limb' held at its base, its tip a handle."""
    from engine.core.geometry.shapes import tube

    context = local_context(tmp_path)
    mesh = tube(radius=0.08, height=1.0, resolution=16, split=20)
    z = mesh.vertices[:, 2]
    context.call("mesh.upload", {"mesh": "limb", "vertices": mesh.vertices, "faces": mesh.faces})
    context.call("handle.set", {"mesh": "limb", "handle": "base", "vertices": np.flatnonzero(z < -0.35)})
    context.call("handle.set", {"mesh": "limb", "handle": "tip", "vertices": np.flatnonzero(z > 0.3)})
    return context


def deform(ctx, transforms, **extra):
    return ctx.call("deform", {"mesh": "limb", "transforms": transforms, **extra})


def test_interactive_requests_refine_auto_by_default(ctx):
    paper = deform(ctx, bent(60), refine=0)
    assert paper["quality"]["refine"] == 0 and paper["quality"]["iterations"] == 0
    auto = deform(ctx, bent(60))
    done = auto["quality"]
    assert done["refine"] == "auto" and done["iterations"] >= 1 and done["energy"] > 0
    assert np.abs(auto["vertices"] - paper["vertices"]).max() > 1e-3   # refined, not the paper's shape
    ctx.call("pose.create", {"mesh": "limb", "pose": "bend"})
    ctx.call("pose.step", {"mesh": "limb", "pose": "bend", "handles": ["tip"],
                           "rotate": {"axis": [0, 1, 0], "angle": 60, "center": [0, 0, 0.3]}})
    blended = ctx.call("pose.blend", {"mesh": "limb", "weights": {"bend": 0.5}})
    assert blended["quality"]["refine"] == "auto" and blended["quality"]["iterations"] >= 1


def test_refine_zero_is_the_papers_result(ctx):
    entry = ctx.state.entry("limb")
    deform(ctx, bent(30))   # an auto request before changes nothing of the paper's solve
    reply = deform(ctx, bent(60), refine=0)
    paper = Deformer(entry.mesh, list(entry.handles.values())).deform(bent(60))
    np.testing.assert_allclose(reply["vertices"], paper, atol=1e-12)
    assert reply["quality"]["converged"] is None


def test_the_warm_start_carries_across_requests_and_a_handle_change_resets_it(ctx):
    entry = ctx.state.entry("limb")
    assert deform(ctx, bent(10))["quality"]["warm"] is False   # the first request starts cold
    live = entry.live
    for angle in (20, 30, 40):
        assert deform(ctx, bent(angle))["quality"]["warm"] is True
    assert entry.live is live and len(live.warm.frames) == 2
    tip = np.flatnonzero(entry.mesh.vertices[:, 2] > 0.35)
    ctx.call("handle.set", {"mesh": "limb", "handle": "tip", "vertices": tip})
    assert entry.live is None
    assert deform(ctx, bent(40))["quality"]["warm"] is False
    assert deform(ctx, bent(40), refine=3)["quality"]["warm"] is False   # a number of iterations: from scratch
    assert deform(ctx, bent(40))["quality"]["warm"] is False


def test_the_same_target_sent_again_converges_to_the_refined_pose(ctx):
    entry = ctx.state.entry("limb")
    for angle in (15, 30, 45):   # a drag in motion, then held at 60 degrees
        deform(ctx, bent(angle), refine_budget_ms=0.1)   # one iteration each
    replies = [deform(ctx, bent(60), refine_budget_ms=0.1)["quality"]]
    while replies[-1]["iterations"] and len(replies) < 60:
        replies.append(deform(ctx, bent(60), refine_budget_ms=0.1)["quality"])
    energies = [q["energy"] for q in replies]
    assert len(replies) > 3 and np.all(np.diff(energies) <= 1e-12 * energies[0]), energies
    assert replies[-2]["converged"] and replies[-1] == {**replies[-2], "iterations": 0, "seconds": 0.0}
    cold = Deformer(entry.mesh, list(entry.handles.values())).deform(bent(60), refine=30)
    reached = deform(ctx, bent(60))["vertices"]
    assert np.abs(reached - cold).max() < 1e-2 * entry.mesh.bbox_diagonal


def test_a_settle_drag_keeps_refining_from_the_last_pose(ctx):
    V = ctx.state.entry("limb").mesh.vertices
    ctx.call("pose.create", {"mesh": "limb", "pose": "bend"})
    ctx.call("pose.step", {"mesh": "limb", "pose": "bend", "handles": ["tip"],
                           "rotate": {"axis": [0, 1, 0], "angle": 60, "center": [0, 0, 0.3]}})
    v = int(np.argmax(V[:, 2]))
    target = (V[v] + [0.2, 0, -0.05]).tolist()
    drag = {"mesh": "limb", "constraints": [{"handle": "tip", "vertex": v, "target": target}]}
    first = ctx.call("drag", drag)["quality"]
    settled = [ctx.call("drag", {**drag, "mode": "settle"})["quality"] for _ in range(4)]
    assert first["refine"] == "auto" and all(q["warm"] for q in settled)
    energies = [q["energy"] for q in settled]
    assert energies[-1] <= energies[0]


def test_stored_deform_settings_may_say_auto_or_a_number(ctx):
    ctx.state.commit({"op": "settings.put", "mesh": "limb", "settings": {"deform": {"refine": 0}}})
    assert deform(ctx, bent(30))["quality"]["refine"] == 0
    ctx.state.commit({"op": "settings.put", "mesh": "limb", "settings": {"deform": {"refine": "auto"}}})
    assert deform(ctx, bent(30))["quality"]["refine"] == "auto"
    assert deform(ctx, bent(30), refine=2)["quality"]["refine"] == 2


@pytest.mark.parametrize("extra, code", [({"refine": "fast"}, "bad_refine"), ({"refine": -1}, "bad_refine"),
                                         ({"refine": 2.5}, "bad_refine"),
                                         ({"refine_budget_ms": 0}, "bad_refine_budget"),
                                         ({"refine_budget_ms": "soon"}, "bad_refine_budget"),
                                         ({"refine_budget_ms": 5000}, "bad_refine_budget")])
def test_bad_interactive_quality_values_are_coded(ctx, extra, code):
    with pytest.raises(RiglessError) as err:
        deform(ctx, bent(30), **extra)
    assert err.value.code == code
    with pytest.raises(RiglessError) as err:
        ctx.call("pose.blend", {"mesh": "limb", "weights": {}, **extra})
    assert err.value.code == code


def test_auto_on_a_mesh_that_cannot_refine_is_the_papers_solve(tmp_path):
    ctx = local_context(tmp_path)
    V = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1]]   # vertex 3 unreferenced: no normal
    ctx.call("mesh.upload", {"mesh": "t", "vertices": V, "faces": [[0, 1, 2]]})
    ctx.call("handle.set", {"mesh": "t", "handle": "a", "vertices": [0]})
    M = np.eye(4)
    M[0, 3] = 0.1
    assert ctx.call("deform", {"mesh": "t", "transforms": {"a": M}})["quality"]["refine"] == 0
    assert ctx.call("deform", {"mesh": "t", "transforms": {"a": M}, "refine": 0})["quality"]["refine"] == 0
    with pytest.raises(RiglessError) as err:
        ctx.call("deform", {"mesh": "t", "transforms": {"a": M}, "refine": 2})
    assert err.value.code == "refine_no_normal"


def test_auto_iterations_follow_the_budget_at_the_measured_cost(ctx):
    for angle in (10, 20, 30):
        assert deform(ctx, bent(angle), refine_budget_ms=1e-3)["quality"]["iterations"] == 1   # at least one
    live = ctx.state.entry("limb").live
    assert live.per_iteration > 0 and live.solve_seconds > 0      # measured on the requests so far
    live.per_iteration = live.solve_seconds = 1e-3   # set, so what follows does not hang on timing
    done = deform(ctx, bent(60), refine_budget_ms=40.0)["quality"]   # 40 iterations' worth
    assert 1 <= done["iterations"] <= int(MOVING_SOLVES)             # a moving target: 2.5 solves' worth
    live.per_iteration = 1e-3
    held = deform(ctx, bent(60), refine_budget_ms=40.0)["quality"]   # the same target again: converging
    assert 5 <= held["iterations"] <= 30
