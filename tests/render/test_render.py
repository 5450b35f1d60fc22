"""Offscreen review rendering: pixels, overlays, videos and a worker that can die safely."""

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from engine.core.deformation.deformer import Deformer
from engine.core.geometry.shapes import tube
from engine.errors import RenderError
from engine.core.rigging.handles import Handle
from engine.render.review import camera_path, project, render_frames, render_job
from engine.core.poses.transforms import Transform

BACKGROUND = (1.0, 1.0, 1.0)


@pytest.fixture(scope="module")
def bent_tube():
    """A tube's faces, its handles and two poses ``(2,n,3)``: at rest and tip bent 90 degrees."""
    mesh = tube()
    z = mesh.vertices[:, 2]
    base = Handle("base", np.flatnonzero(z < z.min() + 0.1))
    tip = Handle("tip", np.flatnonzero(z > z.max() - 0.1))
    deformer = Deformer(mesh, [base, tip])
    bend = Transform(axis=(0, 1, 0), angle=90.0, center=deformer.centers["tip"] - (0, 0, 0.4))
    frames = np.stack([deformer.deform({}), deformer.deform({"tip": bend.matrix()})])
    return mesh.faces, tip, frames


def _foreground(image):
    """Pixels ``(h,w) bool`` that differ from the background (read at a corner, after tone mapping)."""
    return np.abs(image.astype(int) - image[0, 0].astype(int)).max(axis=2) > 30


def test_still_is_not_blank_and_silhouette_follows_a_moved_handle(bent_tube):
    faces, _, frames = bent_tube
    images = render_frames(faces, frames, size=(320, 240), up="z", camera="front",
                           ground=False, background=BACKGROUND, burn_in=False)
    assert images.shape == (2, 240, 320, 3)
    rest, bent = _foreground(images[0]), _foreground(images[1])
    assert 0.01 < rest.mean() < 0.6
    assert 0.01 < bent.mean() < 0.6
    assert (rest ^ bent).mean() > 0.01


def test_24_frame_mp4_decodes_with_requested_size_and_sheet_is_written(bent_tube, tmp_path, monkeypatch):
    import imageio.v3 as iio

    faces, _, frames = bent_tube
    t = np.linspace(0, 1, 24)[:, None, None]
    animation = (1 - t) * frames[0] + t * frames[1]
    seen = []
    monkeypatch.chdir(tmp_path)          # relative outputs land in the current directory
    result = render_job({"faces": faces, "vertices": animation, "size": [320, 240], "up": "z",
                         "fps": 24, "scene_name": "bend",
                         "outputs": {"mp4": "bend.mp4", "contact_sheet": tmp_path / "sheet.png"}},
                        progress=lambda fraction, frame, message: seen.append(frame))
    assert result["outputs"]["mp4"] == str(tmp_path / "bend.mp4")
    video = iio.imread(tmp_path / "bend.mp4", plugin="pyav" if _has_pyav() else None)
    assert video.shape == (24, 240, 320, 3)
    assert Path(result["outputs"]["contact_sheet"]).stat().st_size > 0
    assert result["frames"] == 24 and seen[-1] == 23


def test_handle_overlay_colours_pixels_where_the_handle_projects(bent_tube):
    faces, tip, frames = bent_tube
    size = (320, 240)
    image = render_frames(faces, frames[0], size=size, up="z", camera="front", ground=False,
                          background=BACKGROUND, burn_in=False,
                          handles=[{"vertices": tip.vertices, "color": (1.0, 0.0, 0.0)}])[0]
    cam = camera_path(frames[:1], "front", "z", size)
    x, y = project(frames[0][tip.vertices].mean(axis=0)[None], cam["eyes"][0], cam["centers"][0],
                   cam["up"], cam["fov"], size)[0].round().astype(int)
    rgb = image.astype(int)
    red = (rgb[..., 0] > rgb[..., 1] + 60) & (rgb[..., 0] > rgb[..., 2] + 60)
    assert red.sum() > 50
    assert red[max(y - 6, 0):y + 7, max(x - 6, 0):x + 7].any()
    assert not red[size[1] // 2 + 20:].any()  # the lower tube, far from the handle, stays uncoloured


def test_killed_worker_fails_the_job_and_the_caller_carries_on(bent_tube, tmp_path):
    faces, _, frames = bent_tube
    many = np.repeat(frames[:1], 40, axis=0)

    def kill_worker_at_frame_2(fraction, frame, message):
        if frame == 2:
            for pid in _render_workers():
                os.kill(pid, signal.SIGKILL)

    with pytest.raises(RenderError) as failure:
        render_job({"faces": faces, "vertices": many, "size": [160, 120], "up": "z",
                    "outputs": {"png_sequence": tmp_path / "frames"}}, progress=kill_worker_at_frame_2)
    assert failure.value.code == "render_failed"
    assert not _render_workers()
    again = render_frames(faces, frames[0], size=(160, 120), up="z")
    assert again.shape == (1, 120, 160, 3)


def test_stalled_workers_are_replaced_at_their_own_pace_and_resume_the_job(bent_tube, tmp_path, monkeypatch):
    """The first worker stops after frame 1; its replacement stops before its first frame
    (frame 2), which is paced by the scene's upload, not by the start-up with Open3D's import."""
    from engine.render import worker

    faces, _, frames = bent_tube
    stops, caught, imported = [], [], []
    read_message = worker.WorkerProcess._message

    def stop_the_second_before_its_first_frame(self, timeout, frame, what):
        header = read_message(self, timeout, frame, what)
        if header[0][0] == worker._IMPORTED:
            imported.append(time.monotonic())
        elif header[0][0] == worker._READY and len(stops) == 1:
            stops.append(time.monotonic())
            os.kill(self.pid, signal.SIGSTOP)
            upload = stops[1] - imported[-1]    # its pace: the scene's building and upload
            stops.append(min(worker.STALL_FACTOR * upload, 20.0))
        return header

    def stop_the_first_after_frame_1(fraction, frame, message):
        if frame == 1 and not stops:
            (pid,) = _render_workers()
            stops.append(time.monotonic())
            os.kill(pid, signal.SIGSTOP)  # frame 2 never comes
        elif "stalled" in message:
            caught.append(time.monotonic())

    monkeypatch.setattr(worker.WorkerProcess, "_message", stop_the_second_before_its_first_frame)
    monkeypatch.setattr(worker, "STALL_FLOOR", 2.5)   # the 160x120 frames take 0.05-0.3 s
    result = render_job({"faces": faces, "vertices": np.repeat(frames[:1], 6, axis=0), "size": [160, 120],
                         "up": "z", "restarts": 4,
                         "outputs": {"png_sequence": tmp_path / "frames"}},
                        progress=stop_the_first_after_frame_1)
    assert len(stops) == 3 and result["restarts"] >= 2  # llvmpipe may add a stall of its own
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == [f"frame_{i:04d}.png" for i in range(6)]
    # timed from each stop to its restart, so the machine's load and other stalls do not count
    assert caught[0] - stops[0] < 15, "a stall is caught at the worker's pace, before the 20 s frame timeout"
    # at the floor or 8 times the upload, where 8 times a start-up with Open3D's import (1-3 s)
    # would be 8-24 s
    assert caught[1] - stops[1] < max(worker.STALL_FLOOR, stops[2]) + 3
    assert not _render_workers()


def test_cancel_stops_the_worker_with_render_cancelled(bent_tube):
    faces, _, frames = bent_tube
    stop = threading.Event()
    with pytest.raises(RenderError) as failure:
        render_frames(faces, np.repeat(frames[:1], 40, axis=0), size=(160, 120), up="z",
                      cancelled=stop, progress=lambda fraction, frame, message: frame == 1 and stop.set())
    assert failure.value.code == "render_cancelled"
    assert not _render_workers()


def test_an_output_that_fails_mid_job_fails_it_at_once_and_stops_the_worker(bent_tube, tmp_path, monkeypatch):
    """The caller stops reading frames, so the worker is killed, not given 5 s to finish them
    (2000 frames, more than 5 s of work: a worker waited for would take the whole 5 s; killed,
    it is gone in well under 4 s even on a machine as busy as a CI run beside benchmarks)."""
    from engine.render import review

    faces, _, frames = bent_tube
    failed = []
    add = review._Outputs.add

    def disk_full_at_frame_2(self, i, image):
        if i == 2:
            failed.append(time.monotonic())
            raise RenderError("cannot write frame 2: no space left on device", code="render_output_failed")
        add(self, i, image)

    monkeypatch.setattr(review._Outputs, "add", disk_full_at_frame_2)
    with pytest.raises(RenderError) as failure:
        render_job({"faces": faces, "vertices": np.repeat(frames[:1], 2000, axis=0), "size": [160, 120],
                    "up": "z", "outputs": {"png_sequence": tmp_path / "frames"}})
    assert failure.value.code == "render_output_failed"
    assert time.monotonic() - failed[0] < 4.0, "the worker was waited for (up to 5 s), not killed"
    assert not _render_workers()


def _render_workers():
    """Pids of this process's live render-worker children."""
    pids = []
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        for pid in (task / "children").read_text().split():
            cmdline = Path(f"/proc/{pid}/cmdline")
            if cmdline.exists() and b"engine.render.worker" in cmdline.read_bytes():
                pids.append(int(pid))
    return pids


def _has_pyav():
    try:
        import av  # noqa: F401
    except ImportError:
        return False
    return True


def test_the_ground_tilts_with_the_slope_a_walk_stands_on():
    from engine.render.review import ground_pose

    up = np.array([0.0, 1.0, 0.0])
    z = np.linspace(0.0, 2.0, 40)
    V = np.ones((40, 6, 3))
    V[:, 0] = np.stack([0.05 * np.sin(5 * z), -np.tan(np.radians(12)) * z, z], axis=1)  # the planted foot
    M = ground_pose(V, up)
    normal = M[:3, :3] @ up
    assert np.degrees(np.arccos(normal @ up)) == pytest.approx(12.0, abs=0.01) and normal[2] > 0
    on_plane = V[:, 0] - M[:3, 3]
    np.testing.assert_allclose(on_plane @ normal, (V[0, 0] - M[:3, 3]) @ normal, atol=0.02)
    V[:, 0, 1] = 0.0  # level ground, a still and a tilt below half a degree keep the slab level
    for frames in (V, V[:1]):
        np.testing.assert_array_equal(ground_pose(frames, up), np.eye(4))
