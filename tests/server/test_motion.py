"""motion.retarget over the protocol: a clip file in the workspace played on a rigged mesh as a job."""

import numpy as np
import pytest

from clients.python.client import RemoteError
from tests.core.motion.test_clips import write_bvh


def error_code(call, *args, **kwargs):
    with pytest.raises(RemoteError) as info:
        call(*args, **kwargs)
    return info.value.code


@pytest.fixture(scope="module")
def rigged(engine):
    from engine.core.rigging.characters import biped

    c = biped()
    with engine.client() as client:
        client.upload("man", c.mesh.vertices, c.mesh.faces)
        client.upload("bare", c.mesh.vertices, c.mesh.faces)
        client.call("rig.humanoid", mesh="man")
    frames = [{"LeftLeg": (60.0 * f / 12, 0.0, 0.0), "root": (0.0, 0.95, 0.02 * f)} for f in range(13)]
    write_bvh(engine.workspace / "bend.bvh", frames)
    return c.mesh


def test_a_retarget_job_plays_the_clip_and_exports_like_a_walk(client, rigged):
    job = client.call("motion.retarget", mesh="man", clip="bend.bvh", fps=12, refine=0)["job"]
    assert client.wait(job, timeout=120)["state"] == "done"
    result = client.job_result(job)
    assert result["frames"] == 7 and result["fps"] == 12.0 and result["take"] == "bend"
    assert np.asarray(result["vertices"]).shape == (7, rigged.n_vertices, 3)
    assert result["mapping"]["left_knee"] == "LeftLeg" and result["knee_correlation"] > 0.9
    assert result["max_foot_slide"] < 1e-3 and result["quality"] == {"refine": 0, "volume": True}
    assert (result["warning"] is not None) == bool(result["warnings"])
    exported = client.call("export", job=job, path="bend.pc2")
    assert exported["frames"] == 7 and exported["paths"] == ["bend.pc2"]
    still = client.call("motion.retarget", mesh="man", clip="bend.bvh", fps=12, refine=0, in_place=True,
                        start=0.1, end=0.4)["job"]
    assert client.wait(still, timeout=120)["state"] == "done"
    assert client.job_result(still, vertices=False)["frames"] == 4


@pytest.mark.parametrize("extra, code", [({"clip": "none.bvh"}, "clip_file_not_found"),
                                         ({"clip": "bend.bvh", "take": "other"}, "clip_unknown_take"),
                                         ({"clip": "bend.bvh", "end": 60.0}, "clip_bad_range"),
                                         ({"clip": "bend.bvh", "map": {"Tail": "pelvis"}}, "clip_bad_map"),
                                         ({"clip": "../bend.bvh"}, "path_outside_workspace"),
                                         ({"clip": "bend.bvh", "mesh": "bare"}, "no_handles")])
def test_bad_clips_and_unrigged_meshes_are_refused_before_a_job(client, rigged, extra, code):
    assert error_code(client.call, "motion.retarget", **{"mesh": "man", **extra}) == code


def test_a_rig_whose_arms_hang_fused_carries_them_with_the_chest_in_a_retarget(client, engine):
    """rig.humanoid on a body without free arms stores ``settings.rig.still_arms``; the retarget
    job reads them there and says the arms ride with the chest."""
    from engine.core.rigging.characters import biped
    from tests.core.rigging.test_humanoid_real import _cut

    c = biped()
    arms = np.isin(np.arange(c.mesh.n_vertices), np.concatenate([c.regions[f"{s}_arm"] for s in ("left", "right")]))
    armless = _cut(c.mesh, ~arms)
    client.upload("armless", armless.vertices, armless.faces)
    assert client.call("rig.humanoid", mesh="armless")["still_arms"] == ["left", "right"]
    write_bvh(engine.workspace / "wave.bvh", [{"LeftArm": (50.0 * f / 6, 0.0, 0.0)} for f in range(7)])
    job = client.call("motion.retarget", mesh="armless", clip="wave.bvh", refine=0)["job"]
    assert client.wait(job, timeout=120)["state"] == "done"
    warnings = client.job_result(job, vertices=False)["warnings"]
    assert any("left and right arms hang fused" in w for w in warnings), warnings
