"""The render worker process: one Open3D offscreen scene reused for every frame, and its pipe.

The child side (``python -m engine.render.worker JOB_DIR FD START``) reads
``JOB_DIR/job.npz`` (written by :func:`write_job`), builds a :class:`ReviewScene` and writes
one message per frame from ``START`` on to file descriptor ``FD``. The parent side, :class:`WorkerProcess`, starts it, reads
frames with a timeout each, and turns a crash, a hang or a cancel into a coded
:class:`~engine.errors.RenderError`; the caller's process never imports Open3D for this.

Messages are a little-endian ``int32`` header ``(kind, a, b)`` then a payload: first
``(-3, 0, 0)`` with none once Open3D is imported, then ``(-2, 0, 0)`` once the scene holds
every frame's geometry (start-up is over), then per frame ``(index, height, width)`` plus
``height*width*3`` RGB bytes; an error is ``(-1, length, 0)`` plus a UTF-8 message.
"""

import os
import select
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from engine.errors import RenderError

_HEADER = struct.Struct("<iii")
_ERROR = -1
_READY = -2
_IMPORTED = -3
#: A frame taking this many times the worker's pace is a stall (see :class:`WorkerProcess`).
STALL_FACTOR = 8.0
#: ... but only past this many seconds: for a first frame, this many per
#: :data:`STALL_FLOOR_PIXELS` of the image, when it is larger.
STALL_FLOOR = 5.0
STALL_FLOOR_PIXELS = 640 * 480
_ROOT = Path(__file__).resolve().parents[1]
#: Environment for Open3D's CPU path (Filament Vulkan on llvmpipe); an existing value wins,
#: so ``OPEN3D_CPU_RENDERING=false`` selects a GPU where one exists.
RENDER_ENV = {"EGL_PLATFORM": "surfaceless", "OPEN3D_CPU_RENDERING": "true"}


def write_job(job_dir, arrays):
    """Store a job's arrays (see :class:`ReviewScene` for the keys) as ``job_dir/job.npz``."""
    np.savez(Path(job_dir) / "job.npz", **arrays)


class WorkerProcess:
    """Parent-side handle on one worker rendering one job.

    Parameters
    ----------
    job_dir : str or os.PathLike
        Folder holding ``job.npz``; the worker's log goes to ``worker.log`` there.
    start : int
        First frame to render (a restarted worker resumes where a stalled one stopped).
    startup_timeout, frame_timeout : float
        Seconds allowed for start-up (importing Open3D, building the scene and uploading
        every frame's geometry) and at most for each frame, the first included. A frame is
        given up on sooner when it takes :data:`STALL_FACTOR` times the worker's own pace
        (the slowest frame so far; for the first, the scene's building and upload, which
        grow with the geometry as a frame does, while the import does not) and at least
        :data:`STALL_FLOOR` seconds (for the first, more on images beyond
        :data:`STALL_FLOOR_PIXELS`): Filament on llvmpipe now and then spins on a frame for
        minutes, and a fresh worker resumes faster.
    cancelled : callable returning bool, optional
        Polled about ten times a second while waiting; ``True`` kills the worker.
    pixels : int
        The image's width times height.
    """

    def __init__(self, job_dir, start=0, startup_timeout=120.0, frame_timeout=20.0, cancelled=None,
                 pixels=STALL_FLOOR_PIXELS):
        self.job_dir = Path(job_dir)
        self.start = start
        self.startup_timeout = startup_timeout
        self.frame_timeout = frame_timeout
        self.first_floor = STALL_FLOOR * max(1.0, pixels / STALL_FLOOR_PIXELS)
        self.cancelled = cancelled or (lambda: False)
        self._read_all = False
        env = dict(os.environ, **{k: os.environ.get(k, v) for k, v in RENDER_ENV.items()})
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(_ROOT), env.get("PYTHONPATH")]))
        self._log = open(self.job_dir / "worker.log", "ab")
        read_fd, write_fd = os.pipe()
        try:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "engine.render.worker", str(self.job_dir), str(write_fd), str(start)],
                pass_fds=(write_fd,), stdin=subprocess.DEVNULL, stdout=self._log, stderr=self._log,
                env=env, cwd=str(_ROOT))
        except BaseException:
            os.close(read_fd)
            self._log.close()
            raise
        finally:
            os.close(write_fd)
        self._fd = read_fd

    @property
    def pid(self):
        return self.process.pid

    def frames(self, count):
        """Yield ``(index, image (h,w,3) uint8)`` for frames ``start .. count-1``, in order.

        Raises
        ------
        RenderError
            ``render_failed`` (the worker reported an error or died), ``render_timeout``
            or ``render_cancelled``; the worker is killed first.
        """
        deadline = time.monotonic() + self.startup_timeout
        self._start_up(_IMPORTED, deadline, "importing Open3D")
        began = time.monotonic()
        self._start_up(_READY, deadline, "uploading the frames")
        pace = time.monotonic() - began
        for k in range(self.start, count):
            began = time.monotonic()
            floor = self.first_floor if k == self.start else STALL_FLOOR
            allowed = min(self.frame_timeout, max(floor, STALL_FACTOR * pace))
            (kind, a, b), limit = self._message(allowed, k, f"frame {k}")
            image = np.frombuffer(self._read(a * b * 3, limit, k, f"frame {k}"), np.uint8).reshape(a, b, 3)
            took = time.monotonic() - began
            pace = took if k == self.start else max(pace, took)   # then the slowest frame so far
            yield kind, image
        self._read_all = True

    def _start_up(self, kind, deadline, step):
        """Read the start-up message ``kind`` by ``deadline``, the end of ``step``."""
        (got, _, _), _ = self._message(max(0.0, deadline - time.monotonic()), self.start, f"start-up ({step})")
        if got != kind:
            self._fail(f"the render worker sent message {got} while {step}", "render_failed", self.start)

    def _message(self, timeout, frame, what):
        """``(header (kind, a, b), limit)``: the next header, read within ``timeout`` seconds
        (``limit`` is ``(deadline, timeout)``, for the payload); an error message raises."""
        limit = (time.monotonic() + timeout, timeout)
        kind, a, b = _HEADER.unpack(self._read(_HEADER.size, limit, frame, what))
        if kind == _ERROR:
            message = self._read(a, limit, frame, what).decode("utf-8", "replace")
            self._fail(f"the renderer failed at {what}: {message}", "render_failed", frame)
        return (kind, a, b), limit

    def close(self):
        """Release the pipe and the log: a worker that sent every frame gets a moment to exit
        cleanly, one whose frames the caller stopped reading (an output that failed) is killed."""
        try:
            self.process.wait(timeout=5 if self._read_all else 0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        os.close(self._fd)
        self._log.close()

    def kill(self):
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()

    def _read(self, size, limit, frame, what):
        (deadline, allowed), chunks, remaining = limit, [], size
        while remaining:
            if self.cancelled():
                self._fail(f"render cancelled at frame {frame}", "render_cancelled", frame)
            left = deadline - time.monotonic()
            if left <= 0:
                self._fail(f"{what} took longer than the {allowed:g} s allowed; the renderer was stopped",
                           "render_timeout", frame)
            ready, _, _ = select.select([self._fd], [], [], min(0.1, left))
            if not ready:
                continue
            chunk = os.read(self._fd, min(remaining, 1 << 20))
            if not chunk:
                code = self.process.wait()
                self._fail(f"the render worker exited (code {code}) at {what}"
                           f"{self._log_tail()}", "render_failed", frame)
            chunks.append(chunk)
            remaining -= len(chunk)
        return b"".join(chunks)

    def _fail(self, message, code, frame):
        self.kill()
        raise RenderError(message, code=code, frame=frame)

    def _log_tail(self):
        self._log.flush()
        lines = (self.job_dir / "worker.log").read_text(errors="replace").strip().splitlines()
        errors = [line for line in lines if "Open3D INFO" not in line]
        return f"; last log line: {errors[-1]}" if errors else ""


def _open3d():
    for key, value in RENDER_ENV.items():
        os.environ.setdefault(key, value)
    import open3d as o3d  # only ever imported here, after the environment is set

    return o3d


class ReviewScene:
    """One ``OffscreenRenderer`` and one scene; only the mesh and the targets change per frame.

    Parameters
    ----------
    job : mapping of str to array
        ``faces (m,3) int``, ``vertices (N,n,3) float``, ``colors (n,3)`` in [0, 1],
        ``size (2,) int`` as (width, height), ``eyes, centers (N,3)``, ``up (3,)``,
        ``camera (3,)`` as (vertical fov in degrees, near, far), ``background (3,)``,
        ``ground (2,3)`` as a box's min and max corners (all zero for no ground) and
        ``ground_pose (4,4)`` the map tilting it onto the ground's slope,
        ``ground_color (3,)``, ``sun (3,)`` the light's direction of travel,
        ``targets (N,k,3)``, ``target_colors (k,3)``, ``target_radius ()``,
        ``path_points (p,3)``, ``path_lines (q,2) int``, ``path_colors (q,3)``.
    """

    def __init__(self, job):
        o3d = _open3d()
        self._o3d = o3d
        rendering = o3d.visualization.rendering
        self.job = job
        width, height = (int(v) for v in job["size"])
        self.renderer = rendering.OffscreenRenderer(width, height)
        scene = self.renderer.scene
        view = scene.view
        # FXAA costs ~0.7 s a frame on llvmpipe (and can stall on some meshes): the frame
        # rate target needs it off; SSAO is cheap and grounds the figure.
        view.set_antialiasing(False)
        view.set_shadowing(True, view.ShadowType.PCF)
        scene.set_background(np.append(job["background"], 1.0).astype(np.float32))
        scene.set_lighting(scene.LightingProfile.SOFT_SHADOWS, job["sun"].astype(np.float32))
        # the profile's defaults wash vertex colours out to near white; dim both lights
        scene.scene.set_sun_light(job["sun"].astype(np.float32), np.ones(3, np.float32), 45000.0)
        scene.scene.set_indirect_light_intensity(25000.0)
        self._add_ground(rendering)
        self._add_paths(rendering)
        sphere = o3d.geometry.TriangleMesh.create_sphere(float(job["target_radius"]) or 1.0, 8)
        self._sphere_v = np.asarray(sphere.vertices)
        self._sphere_f = np.asarray(sphere.triangles)
        self._shown = None
        self._frames = {}      # frame index -> names of its (hidden until shown) geometries
        self._materials = {}   # colour -> material

    def upload(self, frames):
        """Add the meshes (and target balls) of ``frames`` to the scene, hidden.

        Two habits of Filament on llvmpipe shape this: it stalls for seconds whenever
        geometry is removed or added between rendered frames (buffers still in flight),
        and vertex colours (or several submeshes a frame) make it crawl. So every frame's
        geometry goes in before the first render, :meth:`render` only toggles which frame is
        visible, and colours come from a texture: each face samples its colour from a small
        palette image (handles shaded by rigidity), one mesh and one material a frame.
        (Normals handed in rather than computed by Open3D stall it too.)
        """
        job = self.job
        mesh_material, mesh_uvs = self._palette(job["faces"], job["colors"])
        for i in frames:
            self._frames[i] = [self._add(f"mesh{i}", job["vertices"][i], job["faces"], mesh_material, mesh_uvs)]
            if job["targets"].shape[1]:
                V, F, colors = self._spheres(job["targets"][i])
                material, uvs = self._palette(F, colors)
                self._frames[i].append(self._add(f"targets{i}", V, F, material, uvs))

    def render(self, i):
        """Frame ``i`` (uploaded before) as an ``(h,w,3) uint8`` image."""
        job, scene = self.job, self.renderer.scene
        for name in self._frames.get(self._shown, ()):
            scene.show_geometry(name, False)
        for name in self._frames[i]:
            scene.show_geometry(name, True)
        self._shown = i
        fov, near, far = (float(v) for v in job["camera"])
        self.renderer.setup_camera(fov, job["centers"][i].astype(np.float32),
                                   job["eyes"][i].astype(np.float32),
                                   job["up"].astype(np.float32), near, far)
        return np.asarray(self.renderer.render_to_image())

    def _add(self, name, V, F, material, uvs):
        """Add one hidden mesh ``V (n,3)``, ``F (m,3)`` with per-corner ``uvs (3m,2)``; returns its name."""
        o3d = self._o3d
        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F.astype(np.int32)))
        mesh.compute_vertex_normals()
        mesh.triangle_uvs = o3d.utility.Vector2dVector(uvs)
        scene = self.renderer.scene
        scene.add_geometry(name, mesh, material, False)
        scene.show_geometry(name, False)
        return name

    def _palette(self, faces, colors):
        """``(material, per-corner uvs (3m,2))``: a lit material whose albedo is a one-row image
        of the faces' colours (:func:`palette`), and each corner's texel centre."""
        image, uvs = palette(faces, colors)
        key = image.tobytes()
        if key not in self._materials:
            material = self._o3d.visualization.rendering.MaterialRecord()
            material.shader = "defaultLit"
            material.base_roughness = 0.7
            material.albedo_img = self._o3d.geometry.Image(image)
            self._materials[key] = material
        return self._materials[key], uvs

    def _spheres(self, centers):
        """Balls at ``centers (k,3)``: ``V (k*s,3)``, ``F``, per-vertex target colours."""
        s = len(self._sphere_v)
        V = (self._sphere_v[None] + centers[:, None]).reshape(-1, 3)
        F = (self._sphere_f[None] + s * np.arange(len(centers))[:, None, None]).reshape(-1, 3)
        return V, F, np.repeat(self.job["target_colors"], s, axis=0)

    def _add_ground(self, rendering):
        lo, hi = self.job["ground"]
        if not (hi - lo).all():
            return
        box = self._o3d.geometry.TriangleMesh.create_box(*(hi - lo)).translate(lo).transform(self.job["ground_pose"])
        box.compute_vertex_normals()
        # without UVs under defaultLit, some renderers were slow on every frame (0.4-3 s) and a
        # few never finished their first (20 slow and 5 stalled of 150; neither in 390 with UVs)
        box.triangle_uvs = self._o3d.utility.Vector2dVector(np.full((3 * len(box.triangles), 2), 0.5))
        material = rendering.MaterialRecord()
        material.shader = "defaultLit"
        material.base_color = np.append(self.job["ground_color"], 1.0).astype(np.float32)
        material.base_roughness = 0.9
        self.renderer.scene.add_geometry("ground", box, material, False)

    def _add_paths(self, rendering):
        lines = self.job["path_lines"]
        if not len(lines):
            return
        o3d = self._o3d
        paths = o3d.geometry.LineSet(o3d.utility.Vector3dVector(self.job["path_points"]),
                                     o3d.utility.Vector2iVector(lines.astype(np.int32)))
        paths.colors = o3d.utility.Vector3dVector(self.job["path_colors"])
        material = rendering.MaterialRecord()
        material.shader = "unlitLine"
        material.line_width = 3.0
        self.renderer.scene.add_geometry("paths", paths, material, False)


def palette(faces, colors, levels=16):
    """A face-colour palette: ``(image (2,K,3) uint8, uvs (3m,2))`` for ``faces (m,3)``.

    A face takes its first vertex's colour ``colors (n,3)`` in [0, 1], quantised to ``levels``
    steps per channel, so rigidity shading becomes a handful of bands; the ``K`` distinct
    colours are the image's columns (two rows: a texture needs some height) and every corner
    of a face samples the centre of its colour's texel, so filtering never mixes colours.
    """
    faces = np.asarray(faces)
    quantised = np.round(np.asarray(colors)[faces[:, 0]] * (levels - 1)) / (levels - 1)
    keys, group = np.unique(quantised, axis=0, return_inverse=True)
    image = np.ascontiguousarray(np.repeat(np.round(keys * 255).astype(np.uint8)[None], 2, axis=0))
    u = (group.ravel() + 0.5) / len(keys)
    uvs = np.repeat(np.stack([u, np.full_like(u, 0.5)], axis=1), 3, axis=0)
    return image, uvs


def _send(fd, header, payload):
    data = _HEADER.pack(*header) + payload
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def main(argv):
    """Render frames ``argv[2]..`` of ``argv[0]/job.npz`` to the pipe ``argv[1]``; 1 on error."""
    fd, start = int(argv[1]), int(argv[2])
    try:
        with np.load(Path(argv[0]) / "job.npz") as data:
            job = {key: data[key] for key in data.files}
        _open3d()
        _send(fd, (_IMPORTED, 0, 0), b"")
        scene = ReviewScene(job)
        scene.upload(range(start, len(job["vertices"])))
        _send(fd, (_READY, 0, 0), b"")
        for i in range(start, len(job["vertices"])):
            image = np.ascontiguousarray(scene.render(i))
            _send(fd, (i, image.shape[0], image.shape[1]), image.tobytes())
    except BrokenPipeError:  # the parent gave up on this job; nobody is left to tell
        return 1
    except Exception as exc:  # reported to the parent as a failed frame, never swallowed
        message = f"{type(exc).__name__}: {exc}".encode()
        _send(fd, (_ERROR, len(message), 0), message)
        return 1
    return 0


if __name__ == "__main__":
    # os._exit skips interpreter teardown, where Open3D's renderer destructor can stall
    os._exit(main(sys.argv[1:]))
