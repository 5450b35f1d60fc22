"""Offscreen review rendering: stills, turntables, PNG sequences, H.264 videos and contact sheets.

Open3D renders in a separate worker process (:mod:`engine.render.worker`), so a crash or
hang there fails the job with a coded :class:`~engine.errors.RenderError` and never takes
the caller down. The caller's side is plain numpy: camera framing, overlay colours, text
burn-in (Pillow) and encoding (imageio-ffmpeg).

Two entry points:

``render_frames(faces, vertices, progress=None, cancelled=None, **options)``
    Returns the burnt-in frames as ``(N,h,w,3) uint8``. ``vertices`` is ``(n,3)`` for a still
    or ``(N,n,3)`` for an animation; ``options`` are the spec keys below.

``render_job(spec, progress=None, cancelled=None)``
    For the job system (call it from a thread): renders ``spec`` and streams frames to the
    requested outputs. Returns ``{"outputs": {kind: path}, "frames": N, "size": [w, h],
    "seconds": total, "startup_seconds": to first frame, "render_fps": later frames/s,
    "restarts": stalled workers replaced}``.

``progress(fraction, frame, message)`` gets ``fraction`` in [0, 1], the frame index just
finished (``None`` before the first) and a short message. ``cancelled`` is a callable
returning bool or a ``threading.Event``; when set the worker is killed and
``render_cancelled`` is raised. Other codes: ``render_failed`` (worker error or death),
``render_timeout`` (a frame took longer than ``frame_timeout``), ``render_output_failed``
(a file could not be written); a bad spec raises :class:`~engine.errors.ArgumentError`.

Spec keys (plain data; arrays may be nested lists):

- ``faces`` ``(m,3)`` int and ``vertices`` ``(n,3)`` or ``(N,n,3)`` float, mesh units (required).
- ``size`` ``[width, height]`` pixels, default ``[640, 480]``; even numbers for ``mp4``.
- ``fps`` frames per second of the video, default :data:`engine.core.motion.animation.DEFAULT_FPS`.
- ``camera`` one of :data:`CAMERAS`, default ``"three-quarter"``; ``up`` ``"x"``, ``"y"``
  or ``"z"``, default ``"y"``; ``fov`` vertical field of view in degrees, default 40;
  ``follow`` (bool) keeps the animation's per-frame centre in view horizontally (walks);
  ``turntable`` ``True`` orbits the camera once over the frames, or an int ``N`` shows a
  single pose over ``N`` orbiting frames. Framing uses the bounding box of the whole
  animation, so the camera never jumps.
- ``color`` base RGB in [0, 1]; ``background`` RGB; ``ground`` (bool, default True).
- ``handles`` list of ``{"vertices": ids, "weights": optional (k,) in [0, 1], "color":
  optional RGB, "name": optional}``: vertex colours blend the handle colour toward the
  base by ``1 - weight`` (rigidity shading).
- ``targets`` ``(k,3)`` or ``(N,k,3)`` constraint targets drawn as balls;
  ``target_colors`` ``(k,3)``.
- ``paths`` list of ``(p,3)`` polylines drawn as lines; ``path_colors`` ``(len(paths),3)``.
- ``scene_name`` str and ``burn_in`` (bool, default True): scene name and frame number
  drawn on each frame.
- ``outputs`` ``{"png": still path (first frame), "png_sequence": folder (writes
  ``frame_0000.png``...), "mp4": path, "contact_sheet": path}``; ``contact_frames`` (max
  thumbnails, default 16) and ``contact_columns`` (default 4).
- ``frame_timeout`` and ``startup_timeout`` seconds, default 20 and 120: allowed at most for
  each frame (the first too; one taking 8 times the worker's pace, past 5 s, counts as a
  stall sooner, see :class:`engine.render.worker.WorkerProcess`) and for start-up
  (importing Open3D and uploading every frame's geometry); ``restarts``
  (default 2): how many times a stalled worker is replaced by one resuming at the stalled
  frame before the job fails with ``render_timeout``.

Example
-------
>>> result = render_job({"faces": F, "vertices": frames, "camera": "side",   # doctest: +SKIP
...                      "outputs": {"mp4": "out/walk.mp4", "contact_sheet": "out/walk.png"}})
"""

import io
import os
import shutil
import tempfile
import time
from pathlib import Path, PurePath

import numpy as np

from engine.core import checks
from engine.core.motion.animation import DEFAULT_FPS
from engine.core.files import Workspace
from engine.core.poses.transforms import rotation_matrix
from engine.errors import ArgumentError, RenderError
from engine.render.worker import WorkerProcess, write_job

#: Camera presets: direction from the target to the eye as (forward, side, up) weights.
CAMERAS = {"front": (1.0, 0.0, 0.0), "side": (0.0, 1.0, 0.0),
           "three-quarter": (0.82, 0.82, 0.5), "top": (0.0, 0.0, 1.0)}
#: For each up axis, the "forward" axis the front camera looks back along.
_FORWARD = {"x": (0.0, 0.0, 1.0), "y": (0.0, 0.0, 1.0), "z": (0.0, -1.0, 0.0)}
#: Per-handle colours, cycled (a qualitative palette that stays apart under shading).
PALETTE = np.array([[0.90, 0.16, 0.16], [0.13, 0.45, 0.90], [0.15, 0.70, 0.25],
                    [0.95, 0.65, 0.05], [0.60, 0.25, 0.80], [0.05, 0.75, 0.80]])
_DEFAULTS = {"size": (640, 480), "fps": DEFAULT_FPS, "camera": "three-quarter", "up": "y", "fov": 40.0,
             "follow": False, "turntable": False, "color": (0.78, 0.78, 0.80),
             "background": (0.93, 0.94, 0.96), "ground": True, "handles": (), "targets": None,
             "target_colors": None, "paths": (), "path_colors": None, "scene_name": "",
             "burn_in": True, "outputs": {}, "contact_frames": 16, "contact_columns": 4,
             "frame_timeout": 20.0, "startup_timeout": 120.0, "restarts": 2}
_OUTPUTS = ("png", "png_sequence", "mp4", "contact_sheet")


def render_frames(faces, vertices, progress=None, cancelled=None, **options):
    """Render and return the frames, ``(N,h,w,3) uint8`` (see the module docstring)."""
    frames = []
    _run(_checked_spec(dict(options, faces=faces, vertices=vertices)), progress, cancelled,
         lambda i, image: frames.append(image))
    return np.stack(frames)


def render_job(spec, progress=None, cancelled=None, workspace=None):
    """Render ``spec`` to its ``outputs``; returns output paths and timing (module docstring).

    Outputs are written through ``workspace`` (an :class:`engine.core.files.Workspace`), so no
    folder on their way can be redirected while the job runs; relative output paths are inside
    it. Without one, outputs go anywhere, relative paths from the current directory.
    """
    spec = _checked_spec(spec)
    if not spec["outputs"]:
        raise ArgumentError(f"a render job needs outputs, one or more of {_OUTPUTS}",
                            code="render_no_outputs")
    if workspace is None:
        spec["outputs"] = {kind: os.path.abspath(path) for kind, path in spec["outputs"].items()}
        workspace = Workspace("/")
    sink = _Outputs(spec, workspace)
    try:
        stats = _run(spec, progress, cancelled, sink.add)
        outputs = sink.finish()
    finally:
        sink.close()
    return {"outputs": outputs, **stats}


def camera_path(frames, camera="three-quarter", up="y", size=(640, 480), fov=40.0,
                follow=False, turntable=False):
    """Per-frame look-at cameras framing the whole animation.

    Parameters
    ----------
    frames : (N,n,3) array
        Vertex positions of every frame, mesh units.
    camera, up, fov, follow, turntable
        As in the module docstring; ``fov`` in degrees.
    size : (2,) ints
        Image width and height in pixels (the aspect ratio sets the horizontal fov).

    Returns
    -------
    dict
        ``eyes (N,3)``, ``centers (N,3)``, ``up (3,)``, ``fov`` degrees, ``near``, ``far``
        (mesh units) and ``radius`` of the animation's bounding sphere.
    """
    if camera not in CAMERAS:
        raise ArgumentError(f"unknown camera '{camera}'; use one of {sorted(CAMERAS)}",
                            code="render_bad_camera")
    if up not in _FORWARD:
        raise ArgumentError(f"up must be 'x', 'y' or 'z', got {up!r}", code="render_bad_up")
    u = np.eye(3)["xyz".index(up)]
    forward = np.array(_FORWARD[up])
    side = np.cross(u, forward)
    lo, hi = frames.min(axis=(0, 1)), frames.max(axis=(0, 1))
    frame_centers = 0.5 * (frames.min(axis=1) + frames.max(axis=1))           # (N,3)
    if follow:
        extents = frames.max(axis=1) - frames.min(axis=1)
        radius = 0.5 * float(np.linalg.norm(extents, axis=1).max())
        centers = frame_centers - np.outer(frame_centers @ u, u) + 0.5 * (lo + hi) @ u * u
    else:
        radius = 0.5 * float(np.linalg.norm(hi - lo))
        centers = np.tile(0.5 * (lo + hi), (len(frames), 1))
    radius = max(radius, 1e-9)
    a, b, c = CAMERAS[camera]
    direction = a * forward + b * side + c * u
    direction /= np.linalg.norm(direction)
    if turntable:
        angles = 2 * np.pi * np.arange(len(frames)) / len(frames)
        directions = _rotated_about(direction, u, angles)
    else:
        directions = np.tile(direction, (len(frames), 1))
    half_v = np.radians(fov) / 2
    half = min(half_v, np.arctan(np.tan(half_v) * size[0] / size[1]))
    distance = 1.1 * radius / np.sin(half)
    view_up = -forward if camera == "top" else u
    return {"eyes": centers + distance * directions, "centers": centers, "up": view_up,
            "fov": float(fov), "near": distance * 0.02, "far": distance + 20 * radius,
            "radius": radius}


def project(points, eye, center, up, fov, size):
    """Pixel coordinates ``(k,2)`` (x right, y down) of ``points (k,3)`` seen by a look-at camera."""
    back = eye - center
    back = back / np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    true_up = np.cross(back, right)
    rel = np.asarray(points, float) - eye
    x, y, z = rel @ right, rel @ true_up, -(rel @ back)
    focal = 0.5 * size[1] / np.tan(np.radians(fov) / 2)
    return np.stack([0.5 * size[0] + focal * x / z, 0.5 * size[1] - focal * y / z], axis=1)


def vertex_colors(n, handles, base):
    """Per-vertex RGB ``(n,3)``: each handle's colour blended toward ``base`` by ``1 - weight``."""
    colors = np.tile(np.asarray(base, float), (n, 1))
    for k, h in enumerate(handles):
        ids = np.asarray(h["vertices"], dtype=np.int64)
        if len(ids) and (ids.min() < 0 or ids.max() >= n):
            raise ArgumentError(f"handle {h.get('name', k)!r} uses a vertex outside [0, {n})",
                                code="render_bad_handle")
        w = np.ones(len(ids)) if h.get("weights") is None else np.asarray(h["weights"], float)
        color = np.asarray(h.get("color", PALETTE[k % len(PALETTE)]), float)
        colors[ids] = colors[ids] + w[:, None] * (color - colors[ids])
    return colors


def burn_in(image, scene_name, label):
    """``image (h,w,3) uint8`` with the scene name top-left and ``label`` bottom-left."""
    from PIL import Image, ImageDraw, ImageFont

    canvas = Image.fromarray(image)
    draw = ImageDraw.Draw(canvas)
    font = ImageFont.load_default(size=max(12, image.shape[0] // 30))
    margin = max(6, image.shape[0] // 60)
    style = {"font": font, "fill": (255, 255, 255), "stroke_width": 2, "stroke_fill": (20, 20, 20)}
    if scene_name:
        draw.text((margin, margin), scene_name, **style)
    draw.text((margin, image.shape[0] - margin), label, anchor="ls", **style)
    return np.asarray(canvas)


def _run(spec, progress, cancelled, deliver):
    """Render a checked ``spec`` in a worker, passing each burnt-in frame to ``deliver(i, image)``."""
    report = progress or (lambda fraction, frame, message: None)
    stop = getattr(cancelled, "is_set", cancelled)
    job, count = _job_arrays(spec)
    job_dir = tempfile.mkdtemp(prefix="rigless-render-")
    start = time.perf_counter()
    try:
        write_job(job_dir, job)
        report(0.0, None, f"starting the renderer for {count} frame(s)")
        done, restarts, first = 0, 0, None
        while done < count:
            worker = WorkerProcess(job_dir, done, spec["startup_timeout"], spec["frame_timeout"], stop,
                                   pixels=spec["size"][0] * spec["size"][1])
            try:
                for i, image in worker.frames(count):
                    first = first or time.perf_counter()
                    if spec["burn_in"]:
                        image = burn_in(image, spec["scene_name"], f"frame {i:04d} / {count - 1:04d}")
                    deliver(i, image)
                    done = i + 1
                    report(done / count, i, f"frame {done}/{count}")
            except RenderError as exc:
                # Filament on llvmpipe occasionally stalls on a frame; a fresh worker resumes
                if exc.code != "render_timeout" or restarts >= spec["restarts"]:
                    raise
                restarts += 1
                report(done / count, None, f"renderer stalled at frame {done}; restarting it")
            finally:
                worker.close()
    finally:
        shutil.rmtree(job_dir, ignore_errors=True)
    end = time.perf_counter()
    return {"frames": count, "size": list(spec["size"]), "seconds": end - start,
            "startup_seconds": first - start, "restarts": restarts,
            "render_fps": (count - 1) / (end - first) if count > 1 else None}


#: Largest image side, pixels; most frames a turntable may orbit a still over.
MAX_SIZE, MAX_TURNTABLE = 4096, 3600


def check_options(spec):
    """``spec``'s renderer options (every key but ``faces`` and ``vertices``) with defaults, checked.

    Cheap (the frames are not touched), so a caller can refuse a bad render before queuing it.

    Raises
    ------
    ArgumentError
        ``render_bad_spec`` (or ``render_bad_camera``, ``render_bad_up``) naming the option.
    """
    def fail(message, code="render_bad_spec"):
        raise ArgumentError(message, code=code)

    def number(key, **bounds):
        return checks.scalar(out[key], key, ArgumentError, "render_bad_spec", **bounds)

    def colour(value, key, shape):
        return checks.array(value, key, shape, ArgumentError, "render_bad_spec")

    unknown = sorted(map(str, set(spec) - set(_DEFAULTS) - {"faces", "vertices"}))
    if unknown:
        fail(f"unknown render option(s) {unknown}")
    out = dict(_DEFAULTS, **{k: v for k, v in spec.items() if k not in ("faces", "vertices")})
    size = tuple(checks.scalar(v, "size", ArgumentError, "render_bad_spec", integer=True, minimum=16, maximum=MAX_SIZE)
                 for v in checks.vector(out["size"], "size", ArgumentError, "render_bad_spec", size=2))
    if not (isinstance(out["camera"], str) and out["camera"] in CAMERAS):
        fail(f"unknown camera {checks.show(out['camera'])}; use one of {sorted(CAMERAS)}", "render_bad_camera")
    if not (isinstance(out["up"], str) and out["up"] in _FORWARD):
        fail(f"up must be 'x', 'y' or 'z', got {checks.show(out['up'])}", "render_bad_up")
    for key in ("follow", "ground", "burn_in"):
        if not isinstance(out[key], bool):
            fail(f"{key} must be true or false, got {checks.show(out[key])}")
    if not isinstance(out["turntable"], bool):
        out["turntable"] = number("turntable", integer=True, minimum=1, maximum=MAX_TURNTABLE)
    if not isinstance(out["scene_name"], str):
        fail(f"scene_name must be a string, got {checks.show(out['scene_name'])}")
    outputs = out["outputs"]
    if not (isinstance(outputs, dict) and all(k in _OUTPUTS and isinstance(v, (str, PurePath)) for k, v in outputs.items())):
        fail(f"outputs must map some of {_OUTPUTS} to paths")
    if not isinstance(out["paths"], (list, tuple)) or not isinstance(out["handles"], (list, tuple)):
        fail("paths and handles must be lists")
    out.update(
        size=size, fps=number("fps", positive=True, maximum=1000), fov=number("fov", minimum=1, maximum=170),
        color=colour(out["color"], "color", (3,)), background=colour(out["background"], "background", (3,)),
        targets=None if out["targets"] is None else colour(out["targets"], "targets", None),
        target_colors=None if out["target_colors"] is None else colour(out["target_colors"], "target_colors", None),
        paths=[colour(p, f"paths[{k}]", (None, 3)) for k, p in enumerate(out["paths"])],
        path_colors=None if out["path_colors"] is None else colour(out["path_colors"], "path_colors", (None, 3)),
        contact_frames=number("contact_frames", integer=True, minimum=1, maximum=256),
        contact_columns=number("contact_columns", integer=True, minimum=1, maximum=64),
        frame_timeout=number("frame_timeout", positive=True, maximum=3600),
        startup_timeout=number("startup_timeout", positive=True, maximum=3600),
        restarts=number("restarts", integer=True, minimum=0, maximum=10))
    if out["targets"] is not None and (out["targets"].ndim not in (2, 3) or out["targets"].shape[-1] != 3):
        fail(f"targets must be (k,3) or (N,k,3), got shape {out['targets'].shape}")
    if out["target_colors"] is not None:
        k = 0 if out["targets"] is None else out["targets"].shape[-2]
        if out["target_colors"].shape not in ((3,), (k, 3)):
            fail(f"target_colors must be one RGB or one per target ({k}), got shape {out['target_colors'].shape}")
    if "mp4" in outputs and (size[0] % 2 or size[1] % 2):
        fail(f"H.264 needs even sizes, got {size[0]}x{size[1]}")
    return out


def _checked_spec(spec):
    out = check_options(spec)
    for key in ("faces", "vertices"):
        if key not in spec:
            raise ArgumentError(f"a render needs '{key}'", code="render_bad_spec")
    V = np.asarray(spec["vertices"], dtype=np.float64)
    if V.ndim == 2:
        V = V[None]
    if V.ndim != 3 or V.shape[2] != 3 or not V.size or not np.isfinite(V).all():
        raise ArgumentError(f"vertices must be finite (n,3) or (N,n,3), got shape {V.shape}",
                            code="render_bad_spec")
    F = np.asarray(spec["faces"])
    if F.ndim != 2 or F.shape[1] != 3 or not len(F) or F.min() < 0 or F.max() >= V.shape[1]:
        raise ArgumentError(f"faces must be (m,3) indices into {V.shape[1]} vertices",
                            code="render_bad_spec")
    turntable = out["turntable"]
    if turntable is not True and turntable and len(V) == 1:
        V = np.repeat(V, turntable, axis=0)
    out.update(vertices=V, faces=F.astype(np.int64))
    return out


def _job_arrays(spec):
    """The worker's job arrays (see :class:`engine.render.worker.ReviewScene`) and frame count."""
    V, size = spec["vertices"], spec["size"]
    count = len(V)
    cam = camera_path(V, spec["camera"], spec["up"], size, spec["fov"], spec["follow"],
                      bool(spec["turntable"]))
    radius = cam["radius"]
    targets = np.zeros((count, 0, 3)) if spec["targets"] is None else np.asarray(spec["targets"], float)
    if targets.ndim == 2:
        targets = np.broadcast_to(targets, (count,) + targets.shape)
    if targets.ndim != 3 or targets.shape[0] != count or targets.shape[2] != 3:
        raise ArgumentError(f"targets must be (k,3) or ({count},k,3), got {targets.shape}",
                            code="render_bad_spec")
    k = targets.shape[1]
    target_colors = (np.tile([1.0, 0.55, 0.0], (k, 1)) if spec["target_colors"] is None
                     else np.broadcast_to(np.asarray(spec["target_colors"], float), (k, 3)))
    up = np.eye(3)["xyz".index(spec["up"])]
    points, lines, path_colors = _path_arrays(spec["paths"], spec["path_colors"])
    return {
        "faces": spec["faces"], "vertices": V.astype(np.float32), "size": np.array(size),
        "colors": vertex_colors(V.shape[1], spec["handles"], spec["color"]),
        "eyes": cam["eyes"], "centers": cam["centers"], "up": cam["up"],
        "camera": np.array([cam["fov"], cam["near"], cam["far"]]),
        "background": np.asarray(spec["background"], float),
        "ground": _ground_box(V, up, radius) if spec["ground"] else np.zeros((2, 3)),
        "ground_pose": ground_pose(V, up),
        "ground_color": np.array([0.80, 0.80, 0.78]),
        "sun": _sun_direction(up, spec["up"]),
        "targets": np.ascontiguousarray(targets), "target_colors": target_colors,
        "target_radius": np.array(0.02 * radius),
        "path_points": points, "path_lines": lines, "path_colors": path_colors,
    }, count


def _path_arrays(paths, colors):
    """Polylines as line-set ``points (p,3)``, ``lines (q,2)`` and per-line ``colors (q,3)``."""
    polylines = [np.asarray(p, float).reshape(-1, 3) for p in paths]
    palette = PALETTE if colors is None else np.asarray(colors, float).reshape(-1, 3)
    points, lines, line_colors, offset = [np.zeros((0, 3))], [np.zeros((0, 2), int)], [np.zeros((0, 3))], 0
    for k, p in enumerate(polylines):
        seg = offset + np.stack([np.arange(len(p) - 1), np.arange(1, len(p))], axis=1)
        points.append(p)
        lines.append(seg)
        line_colors.append(np.tile(palette[k % len(palette)], (len(seg), 1)))
        offset += len(p)
    return np.concatenate(points), np.concatenate(lines), np.concatenate(line_colors)


def ground_pose(V, up, min_degrees=0.5):
    """``(4,4)`` rigid map tilting the level ground slab onto the plane the animation stands on.

    Each frame's lowest vertex along ``up`` (a planted foot, on a walk) is a contact point;
    the least-squares plane through them is the ground. A still, a level clip or a plane
    tilted less than ``min_degrees`` keeps the slab level (the identity).
    """
    contacts = V[np.arange(len(V)), np.argmin(V @ up, axis=1)]
    M = np.eye(4)
    _, spread, axes = np.linalg.svd(contacts - contacts.mean(axis=0), full_matrices=False)
    if len(contacts) < 2 or spread[0] < 1e-9:
        return M
    if len(contacts) >= 3 and spread[1] > 1e-3 * spread[0]:
        normal = axes[2]
    else:  # contacts on a line (a straight walk): the plane through it level across it
        side = np.cross(up, axes[0])
        if np.linalg.norm(side) < 1e-9:
            return M
        normal = np.cross(axes[0], side)
    normal = normal / np.linalg.norm(normal)
    normal = normal * np.sign(normal @ up)
    angle = np.arccos(np.clip(normal @ up, -1.0, 1.0))
    if np.degrees(angle) < min_degrees:
        return M
    axis = np.cross(up, normal) / np.sin(angle)
    R = rotation_matrix(axis, angle)
    pivot = contacts.mean(axis=0)
    M[:3, :3], M[:3, 3] = R, pivot - R @ pivot
    return M


def _ground_box(V, up, radius):
    """Min and max corners ``(2,3)`` of a thin slab under the whole animation."""
    lo, hi = V.min(axis=(0, 1)), V.max(axis=(0, 1))
    level = lo @ up
    horizontal = 1.0 - up
    lo = lo - 3 * radius * horizontal
    hi = hi + 3 * radius * horizontal
    lo = lo * horizontal + (level - 0.05 * radius) * up
    hi = hi * horizontal + (level - 0.001 * radius) * up
    return np.stack([lo, hi])


def _sun_direction(up, axis):
    """Direction the sun's light travels: mostly down, from the front-left of the figure."""
    forward, side = np.array(_FORWARD[axis]), np.cross(up, _FORWARD[axis])
    d = -up + 0.5 * side - 0.6 * forward
    return d / np.linalg.norm(d)


def _rotated_about(v, axis, angles):
    """``v (3,)`` rotated by each of ``angles (N,)`` radians about unit ``axis``: ``(N,3)``."""
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    return v * c + np.cross(axis, v) * s + (1 - c) * (axis @ v) * axis


class _Outputs:
    """Streams frames to the requested files through ``workspace`` (see
    :meth:`engine.core.files.Workspace.write`); keeps only contact-sheet thumbnails in memory."""

    def __init__(self, spec, workspace):
        self.workspace = workspace
        self.paths = {kind: Path(path) for kind, path in spec["outputs"].items()}
        self.count = len(spec["vertices"])
        self.fps = spec["fps"]
        picks = min(self.count, int(spec["contact_frames"]))
        self.picks = set(np.linspace(0, self.count - 1, picks).round().astype(int).tolist())
        self.columns = int(spec["contact_columns"])
        self.thumbs = []
        self.video = None
        self.staging = Path(tempfile.mkdtemp(prefix="rigless-render-out-"))  # ffmpeg needs a path
        if "mp4" in self.paths:
            import imageio.v2 as imageio

            try:
                self.video = imageio.get_writer(
                    self.staging / "video.mp4", format="FFMPEG", fps=self.fps, codec="libx264",
                    pixelformat="yuv420p", macro_block_size=2,
                    ffmpeg_params=["-preset", "veryfast", "-crf", "20"])
            except OSError as exc:
                raise RenderError(f"cannot start the video encoder: {exc}", code="render_output_failed") from exc

    def add(self, i, image):
        from PIL import Image

        try:
            still, sequence = i == 0 and "png" in self.paths, "png_sequence" in self.paths
            data = _png(image) if still or sequence else None   # encoded once for both outputs
            if still:
                self.workspace.write(self.paths["png"], data)
            if sequence:
                self.workspace.write(self.paths["png_sequence"] / f"frame_{i:04d}.png", data)
            if self.video is not None:
                self.video.append_data(image)
        except OSError as exc:
            raise RenderError(f"cannot write frame {i}: {exc}", code="render_output_failed") from exc
        if "contact_sheet" in self.paths and i in self.picks:
            thumb = Image.fromarray(image)
            thumb.thumbnail((320, 320))
            self.thumbs.append(np.asarray(thumb))

    def finish(self):
        """Close the video, write it and the contact sheet; returns ``{kind: path str}``."""
        try:
            if self.video is not None:
                self.video.close()
                self.video = None
                self.workspace.publish(self.staging / "video.mp4", self.paths["mp4"])
            if "contact_sheet" in self.paths:
                self.workspace.write(self.paths["contact_sheet"], _png(contact_sheet(self.thumbs, self.columns)))
        except OSError as exc:
            raise RenderError(f"cannot write render outputs: {exc}", code="render_output_failed") from exc
        return {kind: str(path) for kind, path in self.paths.items()}

    def close(self):
        if self.video is not None:
            self.video.close()
        shutil.rmtree(self.staging, ignore_errors=True)


def _png(image):
    """PNG file bytes of ``image (h,w,3) uint8``."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    return buffer.getvalue()


def contact_sheet(images, columns=4, gap=4, color=255):
    """A grid of equally sized ``images`` (each ``(h,w,3) uint8``) as one ``(H,W,3)`` image."""
    columns = max(1, min(columns, len(images)))
    rows = -(-len(images) // columns)
    h, w = images[0].shape[:2]
    sheet = np.full((rows * (h + gap) + gap, columns * (w + gap) + gap, 3), color, np.uint8)
    for k, image in enumerate(images):
        r, c = divmod(k, columns)
        sheet[gap + r * (h + gap):gap + r * (h + gap) + h, gap + c * (w + gap):gap + c * (w + gap) + w] = image
    return sheet
