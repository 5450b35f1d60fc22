"""Output folders swapped for links to outside the workspace after a job was accepted: render
frames, render stills and a batch's report and USD are refused, never written outside."""

import json
import os
import time

import numpy as np
import pytest

from engine.errors import RiglessError
from tests.helpers import grid, local_context


def lift(z):
    M = np.eye(4)
    M[2, 3] = z
    return M


def until(condition, timeout):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def swap_for_link(folder, outside):
    """What the attacker does: move the folder away and put a link to ``outside`` in its place."""
    folder.rename(folder.with_name(folder.name + ".moved"))
    os.symlink(outside, folder)


@pytest.fixture
def setup(tmp_path):
    workspace, outside = tmp_path / "ws", tmp_path / "outside"
    workspace.mkdir()
    outside.mkdir()
    finished = {}

    def publish(topic, payload):
        if payload.get("state") in ("done", "failed", "cancelled"):
            finished[payload["job"]] = payload

    ctx = local_context(workspace, publish)
    V, F = grid(6)
    ctx.call("mesh.upload", {"mesh": "g", "vertices": V, "faces": F})
    ctx.call("handle.set", {"mesh": "g", "handle": "left", "vertices": np.flatnonzero(V[:, 0] < 1e-9)})
    ctx.call("handle.set", {"mesh": "g", "handle": "right", "vertices": np.flatnonzero(V[:, 0] > 1 - 1e-9)})
    yield ctx, workspace, outside, finished
    ctx.jobs.shutdown(timeout=5)


def test_a_png_sequence_folder_swapped_mid_render_gets_no_frame_outside(setup):
    ctx, workspace, outside, finished = setup
    anim = ctx.call("animate", {"mesh": "g", "frames": [{"right": lift(z)} for z in np.linspace(0, 0.5, 40)]})["job"]
    until(lambda: anim in finished, 30)
    (workspace / "seq").mkdir()
    job = ctx.call("render", {"mesh": "g", "job": anim, "size": [64, 48], "outputs": {"png_sequence": "seq"}})["job"]
    until(lambda: (workspace / "seq" / "frame_0000.png").exists() or job in finished, 180)
    swap_for_link(workspace / "seq", outside)
    until(lambda: job in finished, 180)
    assert finished[job]["state"] == "failed" and finished[job]["error"]["code"] == "path_outside_workspace"
    assert list(outside.iterdir()) == []


def test_a_still_folder_swapped_after_acceptance_gets_nothing_outside(setup):
    ctx, workspace, outside, finished = setup
    (workspace / "stills").mkdir()
    job = ctx.call("render", {"mesh": "g", "size": [64, 48], "outputs": {"png": "stills/a.png",
                                                                         "contact_sheet": "stills/sheet.png"}})["job"]
    swap_for_link(workspace / "stills", outside)
    until(lambda: job in finished, 180)
    assert finished[job]["error"]["code"] == "path_outside_workspace"
    assert list(outside.iterdir()) == []


def test_a_batch_output_folder_swapped_after_acceptance_gets_no_report_or_usd_outside(setup):
    from engine import batch

    ctx, workspace, outside, finished = setup
    (workspace / "walks.json").write_text(json.dumps({
        "rigless_batch": 1, "outputs": ["usda"], "walk": {"steps": 1, "fps": 8},
        "scenes": [{"scene": "builtin:biped"}]}))
    (workspace / "b").mkdir()
    with batch.cluster(workers=1) as dask:
        job = ctx.call("batch", {"path": "walks.json", "out": "b", "scheduler": dask.scheduler.address})["job"]
        swap_for_link(workspace / "b", outside)
        until(lambda: job in finished, 120)
    assert finished[job]["state"] == "failed" and finished[job]["error"]["code"] == "path_outside_workspace"
    assert [p for p in outside.rglob("*") if p.is_file()] == []


def test_scene_save_and_export_never_write_through_a_link_out(setup):
    ctx, workspace, outside, finished = setup
    anim = ctx.call("animate", {"mesh": "g", "frames": [{"right": lift(0.1)}]})["job"]
    until(lambda: anim in finished, 30)
    os.symlink(outside, workspace / "link")
    for cmd, args in (("scene.save", {"path": "link/scene.json"}), ("export", {"job": anim, "path": "link/a.pc2"})):
        with pytest.raises(RiglessError) as info:
            ctx.call(cmd, args)
        assert info.value.code == "path_outside_workspace"
    assert list(outside.iterdir()) == []


def test_rigless_keys_writes_secrets_private_from_the_start(tmp_path):
    from engine.server.security import generate_keys

    paths = generate_keys(tmp_path / "keys")
    for secret in (paths["server_secret"], paths["client_secret"]):
        assert os.stat(secret).st_mode & 0o777 == 0o600
    assert (tmp_path / "keys" / "clients" / "client.key").read_bytes() == open(paths["client_public"], "rb").read()
