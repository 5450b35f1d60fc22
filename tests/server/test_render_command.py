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


def test_render_refuses_bad_requests_before_queuing(client, grid_mesh):
    name = grid_mesh[0]
    assert error_code(client.call, "render", mesh=name, outputs={}) == "render_no_outputs"
    assert error_code(client.call, "render", mesh=name, outputs={"gif": "a.gif"}) == "render_no_outputs"
    assert error_code(client.call, "render", mesh=name, outputs={"png": "../escape.png"}) == "path_outside_workspace"
    assert error_code(client.call, "render", mesh=name, job="nope", outputs={"png": "a.png"}) == "unknown_job"
