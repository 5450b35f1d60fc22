"""The ``render`` command: a job that renders in a worker process and writes into the workspace."""

import imageio.v3 as iio
import numpy as np
import pytest

from clients.python.client import RemoteError


def error_code(call, *args, **kwargs):
    with pytest.raises(RemoteError) as info:
        call(*args, **kwargs)
    return info.value.code


def test_render_a_still_and_an_animation_job(engine, client, grid_mesh):
    name, V, _ = grid_mesh
    job = client.call("render", mesh=name, outputs={"png": "renders/still.png"}, size=[320, 240])["job"]
    assert client.wait(job, timeout=180)["state"] == "done"
    still = iio.imread(engine.workspace / "renders/still.png")
    assert still.shape[:2] == (240, 320) and still.std() > 1  # not a blank image

    lift = np.eye(4)
    frames = [{"right": (lift + np.array([[0, 0, 0, 0], [0, 0, 0, 0.1 * k], [0, 0, 0, 0], [0, 0, 0, 0]])).tolist()}
              for k in range(6)]
    anim = client.call("animate", mesh=name, frames=frames, fps=12)["job"]
    assert client.wait(anim, timeout=60)["state"] == "done"
    seen = []
    job = client.call("render", mesh=name, job=anim, size=[320, 240], fps=12,
                      outputs={"mp4": "renders/anim.mp4", "contact_sheet": "renders/sheet.png"})["job"]
    assert client.wait(job, on_progress=seen.append, timeout=180)["state"] == "done"
    result = client.job_result(job)
    assert result["frames"] == 6 and result["outputs"]["mp4"] == "renders/anim.mp4"
    frames_read = list(iio.imiter(engine.workspace / "renders/anim.mp4"))
    assert len(frames_read) == 6 and frames_read[0].shape[:2] == (240, 320)
    assert any(s.get("message") for s in seen)
    assert error_code(client.call, "export", job=job, path="renders/a.usda") == "job_no_frames"  # a render job
    from tests.helpers import grid

    client.upload("other", *grid(4))
    with pytest.raises(RemoteError, match=f"job '{anim}' animates '{name}'") as info:
        client.call("render", mesh="other", job=anim, outputs={"png": "renders/other.png"})
    assert info.value.code == "render_bad_spec"


def test_a_job_renders_on_the_mesh_it_animated_after_that_mesh_is_replaced(engine, client, grid_mesh):
    """Export writes a finished job with the mesh it animated, but render took the engine's mesh of
    that name: once replaced, the job could not be rendered, with a message naming the mesh twice."""
    from tests.helpers import grid

    name, _, _ = grid_mesh
    anim = client.call("animate", mesh=name, frames=[{"right": np.eye(4).tolist()}] * 3, fps=12)["job"]
    assert client.wait(anim, timeout=60)["state"] == "done"
    client.upload(name, *grid(5))                                   # the name now holds another mesh
    job = client.call("render", mesh=name, job=anim, size=[160, 120], outputs={"png": "renders/replaced.png"})["job"]
    assert client.wait(job, timeout=180)["state"] == "done" and client.job_result(job)["frames"] == 3


def test_render_refuses_bad_requests_before_queuing(client, grid_mesh):
    name = grid_mesh[0]
    assert error_code(client.call, "render", mesh=name, outputs={}) == "render_no_outputs"
    assert error_code(client.call, "render", mesh=name, outputs={"gif": "a.gif"}) == "render_bad_spec"  # no such kind
    assert error_code(client.call, "render", mesh=name, outputs={"png": "../escape.png"}) == "path_outside_workspace"
    assert error_code(client.call, "render", mesh=name, job="nope", outputs={"png": "a.png"}) == "unknown_job"


def test_output_paths_must_match_their_kind(client, grid_mesh):
    name, _, _ = grid_mesh
    for outputs in ({"png": "a.gif"}, {"mp4": "a.gif"}, {"png_sequence": "frames.png"}, {"contact_sheet": "s.jpg"}):
        assert error_code(client.call, "render", mesh=name, outputs=outputs) == "render_bad_spec"


def test_rendering_a_scene_file_leaves_the_engines_meshes_untouched(engine, client, grid_mesh):
    import shutil

    from tests.helpers import REPO

    shutil.copytree(REPO / "scenes", engine.workspace / "scenes", dirs_exist_ok=True)
    name, V, _ = grid_mesh
    before = client.meshes()
    job = client.call("render", scene="scenes/tube_bend.json", weights={"bend": 1.0}, size=[160, 120],
                      outputs={"png": "renders/scene.png"})["job"]
    assert client.wait(job, timeout=120)["state"] == "done"
    assert iio.imread(engine.workspace / "renders/scene.png").shape == (120, 160, 3)
    assert client.meshes() == before and "tube" not in [m["mesh"] for m in client.meshes()]
