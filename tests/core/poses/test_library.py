"""Example poses: ordered fractional blending (eq. 4), multi-handle steps, undo, plain data."""

import numpy as np
import pytest

from engine.core.rigging.handles import Handle
from engine.core.deformation.deformer import Deformer
from engine.core.poses.library import PoseLibrary
from engine.errors import PoseError
from tests.core.limb import Y, library
from tests.helpers import apply


def test_poses_do_not_commute(limb):
    mesh, handles, d = limb
    lib = library(d)
    forward = lib.blend({"bend": 1, "lift": 1}, order=["bend", "lift"])
    backward = lib.blend({"bend": 1, "lift": 1}, order=["lift", "bend"])
    assert not np.allclose(forward["end"], backward["end"])
    gap = np.abs(d.deform(forward) - d.deform(backward)).max()
    assert gap > 0.05 * mesh.bbox_diagonal


def test_fractional_transforms_keep_limb_length_where_linear_interpolation_shortens_it(limb):
    mesh, handles, d = limb
    lib = PoseLibrary(d.centers)
    lib.create("fold")
    lib.step("fold", ["tip", "end"], rotate={"axis": Y, "angle": 150})
    end = handles[2].vertices
    joint = np.zeros(3)

    def reach(P):
        return np.linalg.norm(P[end].mean(axis=0) - joint)

    rest, full = mesh.vertices, d.deform(lib.blend({"fold": 1.0}))
    linear = 0.5 * (rest + full)
    blended = d.deform(lib.blend({"fold": 0.5}))
    assert reach(linear) < 0.5 * reach(rest)          # the chord of 150 degrees: cos(75) ~ 0.26
    assert reach(blended) == pytest.approx(reach(rest), rel=0.02)


def test_semi_rigid_weights_change_the_blended_pose(limb):
    mesh, handles, d = limb
    lib = library(d)
    z = mesh.vertices[:, 2]
    tip = handles[1].vertices
    graded = Handle("tip", tip, weights=np.clip((z[tip] - 0.1) / 0.3, 0, 1), center=(0, 0, 0))
    soft = Deformer(mesh, [handles[0], graded, handles[2]])
    M = lib.blend({"bend": 1.0})
    assert np.abs(soft.deform(M) - d.deform(M)).max() > 1e-3 * mesh.bbox_diagonal


def test_multi_handle_steps_rotate_about_the_first_handles_centre(limb):
    mesh, handles, d = limb
    lib = PoseLibrary(d.centers)
    lib.create("p")
    lib.step("p", ["end", "tip"], rotate={"axis": Y, "angle": 90})
    M = lib.blend({"p": 1})
    centre = d.centers["end"]
    assert np.allclose(apply(M["tip"], centre[None]), centre[None])   # the first centre is fixed
    assert np.allclose(M["tip"], M["end"])
    assert not np.allclose(apply(M["tip"], d.centers["tip"][None]), d.centers["tip"][None])


def test_undo_removes_the_last_step(limb):
    _, _, d = limb
    lib = library(d)
    lib.step("bend", ["end"], translate=(1, 0, 0))
    before = lib.blend({"bend": 1})["end"]
    lib.undo("bend")
    assert not np.allclose(lib.blend({"bend": 1})["end"], before)
    lib.undo("bend")
    with pytest.raises(PoseError) as err:
        lib.undo("bend")
    assert err.value.code == "pose_nothing_to_undo"


def test_library_round_trips_through_plain_data(limb):
    _, _, d = limb
    lib = library(d)
    again = PoseLibrary.from_dict(lib.to_dict(), d.centers)
    assert again.names == lib.names
    w = {"bend": 0.3, "lift": 1.7}
    assert all(np.allclose(lib.blend(w)[h], again.blend(w)[h]) for h in lib.blend(w))
