"""Job commands: ``animate``, ``walk`` and ``render`` start jobs; ``job.*`` inspect and stop them.

Arguments are checked before the job is queued, so a bad request fails at once with a coded
error instead of producing a failed job. A job works on the deformer (and library) of the
moment it was started; later edits do not affect it.
"""

import inspect
from pathlib import Path

import numpy as np

from engine.core import checks
from engine.core.motion.animation import Track, frame_refine, prepare
from engine.core.deformation.deformer import Deformer, WarmStart
from engine.core.export import export
from engine.core.files import staging
from engine.core.motion.gait import (checked_in_place, checked_layout, checked_lengths, checked_steps, rest_leg,
                              walk as walk_cycle)
from engine.core.motion.paths import Path as Route
from engine.core.poses.posespace import ENERGY_TERMS
from engine.core.export.scenefile import read_scene
from engine.core.motion.walkmetrics import STRAIN_LIMIT
from engine.errors import ArgumentError, Cancelled, RiglessError
from engine.render import check_options, render_job
from engine.server.commands.pose import checked_weights, search_bounds
from engine.server.commands.quality import quality
from engine.server.commands.table import command
from engine.server.filelimits import CheckedReads
from engine.server.protocol import Args
from engine.wire.codec import decode_arrays
from engine.wire.commands import MOTION_ARGS, WALK_ARGS


@command("animate")
def animate(ctx, args):
    """Deform a sequence of frames: transform maps, pose-weight maps, or constraint tracks."""
    entry, fps = ctx.state.entry(args["mesh"]), args["fps"]
    if "tracks" in args:
        return {"job": _track_job(ctx, entry, args, fps).id}
    if "frames" in args:
        frames = [Args({"t": f}).array_map("t") for f in args["frames"]]
    elif "weights" in args:
        lib = entry.library()
        frames = [lib.blend(checked_weights(Args({"w": w}).map("w"))) for w in args["weights"]]
    else:
        raise ArgumentError("animate needs 'frames' (transform maps), 'weights' (pose-weight maps) "
                            "or 'tracks' (constraints on paths)", code="missing_argument")
    if not frames:
        raise ArgumentError("animate needs at least one frame")
    ctx.limits.check_job(len(frames), entry.mesh.n_vertices, 8)
    deformer = entry.deformer()
    for transforms in frames:
        deformer.stack(transforms)  # raises the coded transform error now, not inside the job
    shape = quality(entry.settings, args, job=True, deformer=deformer)

    def work(progress, cancelled):
        out = np.empty((len(frames), deformer.mesh.n_vertices, 3))
        warm = WarmStart(restart=True)
        for k, transforms in enumerate(frames):
            if cancelled():
                raise Cancelled(f"cancelled at frame {k} of {len(frames)}")
            out[k] = checks.finite_positions(deformer.deform(transforms, refine=frame_refine(k, shape["refine"]),
                                                             volume=shape["volume"], warm=warm), f"frame {k}")
            progress((k + 1) / len(frames), frame=k, message=f"frame {k + 1}/{len(frames)}")
        return {"frames": len(frames), "fps": fps, "vertices": out, "quality": shape}

    return {"job": ctx.jobs.submit("animate", work, entry.mesh, forked=True).id}


def _track_job(ctx, entry, args, fps):
    """``tracks: [{handle, vertex, path: {points (k,3), kind?, ease?}, start?, end?}]``, ``duration``."""
    tracks = []
    for k, spec in enumerate(args["tracks"]):
        track = Args(spec) if isinstance(spec, dict) else None
        if track is None:
            raise ArgumentError(f"tracks[{k}] must be a map {{handle, vertex, path, start?, end?}}")
        path = track.sub("path")
        tracks.append(Track(track.str("handle"), track.number("vertex", integer=True),
                            Route(path.array("points", (None, 3)), path.str("kind", "polyline"),
                                  path.str("ease", "none")),
                            track.number("start", 0.0), track.number("end", 1.0)))
    if not tracks:
        raise ArgumentError("animate needs at least one track", code="animation_no_tracks")
    duration = args["duration"] or max(t.end for t in tracks)
    ctx.limits.check_job(duration * fps + 1, entry.mesh.n_vertices, 4)
    mode, energy = args["mode"], args["energy"]
    deformer = entry.deformer()
    shape = quality(entry.settings, args, job=True, deformer=deformer)
    run = prepare(deformer, tracks, duration, fps, mode=mode,
                  library=entry.library().copy() if mode == "pose" else None,
                  energy=None if energy is None else checked_energy(energy), bounds=search_bounds(args),
                  **shape)

    def work(progress, cancelled):
        result = run(progress, cancelled)
        checks.finite_positions(result.vertices, "the animation's frames")
        return {"frames": result.frames, "fps": fps, "vertices": result.vertices,
                "errors": result.errors, "weights": result.weights, "quality": shape}

    return ctx.jobs.submit("animate", work, entry.mesh, forked=True)


@command("walk")
def walk(ctx, args):
    """A walk cycle: any argument of :func:`engine.core.motion.gait.walk`; the mesh's stored walk
    settings (``settings.walk`` of its scene) fill in what the request does not give."""
    entry = ctx.state.entry(args["mesh"])
    given = {k: v for k, v in decode_arrays(args.values).items() if k not in ("mesh", "precision") and v is not None}
    options = checks.options(over_stored(entry.settings.get("walk", {}), given), walk_cycle,
                             exclude={"deformer", "ground", "library", "progress", "cancel"})
    missing = [foot for foot in ("left_foot", "right_foot") if options.get(foot) is None]
    if missing:
        raise ArgumentError(f"a walk needs {' and '.join(missing)}: name the foot handles (rigless walk "
                            "--left/--right), or store walk settings first (rig.humanoid does)",
                            code="missing_argument")
    _checked_leg(entry, checked_gait(ctx.limits, options, walk_cycle, entry.mesh.n_vertices, handles=entry.handles,
                                     size=entry.mesh.bbox_diagonal))
    deformer = entry.deformer()
    options.update(quality(entry.settings, args, job=True, deformer=deformer))
    if options.get("mode") == "pose" or options.get("hold"):
        options["library"] = entry.library().copy()
        if options.get("hold"):
            options["library"].checked_weights(options["hold"])  # unknown poses refused now, not in the job

    def work(progress, cancelled):
        result = walk_cycle(deformer, progress=progress, cancel=cancelled, **options)
        checks.finite_positions(result.vertices, "the walk's frames")
        said = ([f"strained: edges stretch by up to {result.max_strain:.1%} (limit {STRAIN_LIMIT:.0%}); "
                 "check the handles and poses"] if result.strained else []) + result.warnings
        warning = "; ".join(said) or None
        if warning:  # said on the job's topic too: the done event carries this message
            progress(1.0, message=warning)
        return {"frames": int(result.frames), "fps": float(result.fps), "vertices": result.vertices,
                "strained": bool(result.strained), "warning": warning,
                "quality": {k: options[k] for k in ("refine", "volume")}, **result.facts(), "warnings": said}

    return {"job": ctx.jobs.submit("walk", work, entry.mesh, forked=True).id}


#: Walk settings an in-place cycle cannot have (see :func:`engine.core.motion.gait.checked_in_place`).
IN_PLACE_CONFLICTS = ("path", "ground", "slope_deg")


def over_stored(stored, given):
    """A walk request's options ``given`` over the mesh's ``stored`` walk settings: a cycle in
    place drops the stored :data:`IN_PLACE_CONFLICTS`, and a lift asked for the stored
    ``swing_knee`` (which would lower or raise it), unless the request gives them too."""
    dropped = set(IN_PLACE_CONFLICTS if given.get("in_place") else ()) | ({"swing_knee"} if "lift" in given else set())
    return {**{k: v for k, v in stored.items() if k not in dropped}, **given}


#: Gait numbers (of :func:`engine.core.motion.gait.walk` and plugin motions) checked before a job is
#: queued, as their declarations say (:data:`engine.wire.commands.WALK_ARGS`, ``MOTION_ARGS``):
#: name -> (error code, bounds for :func:`engine.core.checks.scalar`). Stored walk settings and a
#: plugin motion's options are checked by them too; ``steps``/``hops`` are also bounded by
#: ``Limits.max_steps``, ``fps`` by ``Limits.max_fps`` and the lengths of :data:`GAIT_LENGTHS` by
#: the mesh's size.
GAIT_NUMBERS = {a.name: (a.code, {"integer": a.type == "int", "positive": a.positive, "minimum": a.minimum,
                                  "maximum": a.maximum})
                for a in WALK_ARGS + MOTION_ARGS if a.type in ("int", "number")}
#: Gait lengths (mesh units) bounded by the mesh's size: at most this many bounding-box
#: diagonals (a crouch below half the leg, which is shorter than the diagonal).
GAIT_LENGTHS = {"step_length": 10.0, "hop_length": 10.0, "lift": 10.0, "hang": 10.0, "leg_length": 10.0,
                "crouch": 0.5}


def checked_gait(limits, options, fn, n_vertices, handles=None, size=None):
    """Check the gait arguments in ``options`` (in place) for generator ``fn`` and bound its job.

    Numbers by :data:`GAIT_NUMBERS` (lengths by :data:`GAIT_LENGTHS` times ``size``, the
    mesh's bounding-box diagonal, when it is given), ``direction``/``up`` as 3-vectors, ``path`` as a route,
    the feet, ``root`` and ``mode`` as names, ``handles`` as a list of names, ``in_place`` as a flag, ``hold``
    as pose weights, ``joints`` as named points, ``bounds`` as a pair, null or per-pose pairs, and ``energy``
    as built-in term weights. With the mesh's ``handles`` (names), the feet, root and driven
    handles must be among them and the axes usable (:func:`engine.core.motion.gait.checked_layout`);
    an in-place walk needs even ``steps``. The frame count is at
    most ``(steps + 1) / cadence * fps + 1`` (a foot schedule never outlasts one step period per
    step and one more), which with ``n_vertices`` goes to :meth:`Limits.check_job`. Returns the
    options given over ``fn``'s defaults (those not ``None``).
    """
    maxima = {"steps": limits.max_steps, "hops": limits.max_steps, "fps": limits.max_fps}
    if size:
        maxima.update({key: factor * size for key, factor in GAIT_LENGTHS.items()})
    for key, (code, bounds) in GAIT_NUMBERS.items():
        if options.get(key) is not None:
            upper = [m for m in (bounds["maximum"], maxima.get(key)) if m is not None]
            options[key] = checks.scalar(options[key], f"'{key}'", ArgumentError, code,
                                         **{**bounds, "maximum": min(upper, default=None)})
    for key in ("direction", "up"):
        if options.get(key) is not None:
            options[key] = checks.vector(options[key], f"'{key}'", ArgumentError, "walk_bad_direction")
    if options.get("path") is not None:
        options["path"] = Route.of(options["path"])
    checked = Args(options)
    for key in ("left_foot", "right_foot", "root", "mode"):
        checked.str(key, None)
    checked.names("handles", None)
    checked.bool("in_place", None)
    if options.get("hold") is not None:
        options["hold"] = checked_weights(options["hold"])
    if options.get("joints") is not None:
        options["joints"] = {name: checks.vector(point, f"joints['{name}']")
                             for name, point in checked.map("joints").items()}
    if options.get("bounds") is not None:
        options["bounds"] = search_bounds(checked)
    if options.get("energy") is not None:
        options["energy"] = checked_energy(options["energy"])
    given = {k: v for k, v in {**_defaults(fn), **options}.items() if v is not None}
    if handles is not None and {"left_foot", "right_foot"} <= set(given):
        checked_layout(handles, given["left_foot"], given["right_foot"],
                       **{k: given[k] for k in ("root", "handles", "direction", "up") if k in given})
    if "in_place" in given:
        if "steps" in given:
            checked_steps(given["steps"], given["in_place"])
        checked_in_place(given["in_place"], **{k: given[k] for k in IN_PLACE_CONFLICTS if k in given})
    count, per_second = given.get("steps", given.get("hops")), given.get("cadence", given.get("rate"))
    if count is not None and per_second is not None and given.get("fps") is not None:
        limits.check_job((count + 1) / per_second * given["fps"] + 2, n_vertices, 4)
    return given


def _checked_leg(entry, given):
    """Refuse a walk (``given``: its options over the defaults) whose leg cannot walk on the mesh
    of ``entry`` (:func:`engine.core.motion.gait.checked_lengths`), before its job is queued."""
    leg = given.get("leg_length")
    if leg is None:
        up = checks.unit_vector(given["up"], "'up'", ArgumentError, "walk_bad_direction")
        root = given.get("root")
        leg = rest_leg(entry.mesh.vertices, entry.handles, given["left_foot"], given["right_foot"], up,
                       entry.centers[root] if root else None)
    checked_lengths(leg, given.get("crouch", 0.0))


def checked_energy(values):
    """Built-in drag-search energy term weights (``bad_energy`` for anything else)."""
    return checks.number_map(values, "energy", known=ENERGY_TERMS, code="bad_energy")


def _defaults(fn):
    """``fn``'s keyword defaults, ``{name: value}``."""
    return {name: p.default for name, p in inspect.signature(fn).parameters.items() if p.default is not p.empty}


#: Output kinds of ``render`` and the file extension each must have (``""``: a folder).
RENDER_OUTPUTS = {"png": ".png", "png_sequence": "", "mp4": ".mp4", "contact_sheet": ".png"}
#: Renderer options a request may pass through unchanged (see :mod:`engine.render.review`).
RENDER_OPTIONS = ("size", "fps", "camera", "up", "fov", "follow", "turntable", "color", "background",
                  "ground", "targets", "paths", "scene_name", "burn_in", "contact_frames",
                  "contact_columns", "frame_timeout")


@command("render")
def render(ctx, args):
    """Render a mesh (its deformed state, a pose blend, or every frame of a finished job) or a
    scene file (its first mesh, or ``mesh``, at rest or a pose blend) to files.

    ``outputs: {png?, png_sequence?, mp4?, contact_sheet?}`` workspace paths (``.png``, a
    folder, ``.mp4``, ``.png``); ``handles?`` (default true) colours the handles by rigidity;
    renderer options as in :mod:`engine.render.review`. A scene is read on its own: the
    engine's meshes are left as they are.
    """
    job_fps = None
    if "job" in args:   # the job's frames on the mesh it animated, as export writes them
        job, source = _finished_frames(ctx, args["job"])
        frames, job_fps = source["vertices"], source.get("fps")
        mesh, handles = _job_subject(ctx, args, job)
    else:
        mesh, handles, deformer, library, last, settings = _render_subject(ctx, args)
        if "weights" in args:
            deformer = deformer()
            shape = quality(settings, args, job=True, deformer=deformer)
            frames = deformer.deform(library().blend(checked_weights(args["weights"])),
                                     refine=frame_refine(0, shape["refine"]), volume=shape["volume"])
        else:
            frames = mesh.vertices if last is None else last
    outputs = args["outputs"]
    unknown = [kind for kind in outputs if kind not in RENDER_OUTPUTS]
    if unknown:
        raise ArgumentError(f"outputs has unknown kinds {unknown}; they are {list(RENDER_OUTPUTS)}",
                            code="render_bad_spec")
    if not outputs:
        raise ArgumentError(f"outputs must map some of {list(RENDER_OUTPUTS)} to workspace paths",
                            code="render_no_outputs")
    resolved = {}
    for kind, path in outputs.items():
        if not isinstance(path, str) or Path(path).suffix.lower() != RENDER_OUTPUTS[kind]:
            want = f"end in {RENDER_OUTPUTS[kind]}" if RENDER_OUTPUTS[kind] else "be a folder (no extension)"
            raise ArgumentError(f"outputs.{kind} must {want}, got {path!r}", code="render_bad_spec")
        resolved[kind] = str(ctx.workspace.resolve(path))
    spec = {k: decode_arrays(args.values[k]) for k in RENDER_OPTIONS if k in args}  # as sent: checked below
    spec.update(faces=mesh.faces, vertices=frames, outputs=resolved)
    spec.setdefault("scene_name", mesh.name)
    if job_fps is not None:
        spec.setdefault("fps", job_fps)  # a 24 fps walk plays at 24 fps unless told otherwise
    if args["handles"]:
        spec["handles"] = [{"name": h.name, "vertices": h.vertices, "weights": h.weights} for h in handles]
    check_options(spec)

    def work(progress, cancelled):
        result = render_job(spec, progress=progress, cancelled=cancelled, workspace=ctx.workspace)
        result["outputs"] = {k: ctx.workspace.relative(resolved[k]) for k in result["outputs"]}
        return result

    return {"job": ctx.jobs.submit("render", work).id}


def _job_subject(ctx, args, job):
    """``(mesh, handles)`` a finished ``job`` renders on: the mesh it animated, with the handles
    of the engine's mesh of that name while it is still that mesh (replaced or deleted since the
    job ran: no handles to shade; the frames are the job's either way)."""
    if "scene" in args:
        raise ArgumentError("render a job's frames with mesh= (or nothing), not scene=", code="render_bad_spec")
    if args["mesh"] is not None and args["mesh"] != job.mesh.name:
        raise ArgumentError(f"job '{job.id}' animates '{job.mesh.name}', not '{args['mesh']}': render it with "
                            f"mesh={job.mesh.name!r}, or no mesh", code="render_bad_spec")
    entry = ctx.state.meshes.get(job.mesh.name)
    return job.mesh, list(entry.handles.values()) if entry is not None and entry.mesh is job.mesh else []


def _render_subject(ctx, args):
    """``(mesh, handles, deformer(), library(), last deformed or None, settings)`` of a render: a
    scene file's mesh (read on its own) or one of the engine's meshes."""
    if "scene" not in args:
        entry = ctx.state.entry(args["mesh"])
        return entry.mesh, list(entry.handles.values()), entry.deformer, entry.library, entry.last, entry.settings
    meshes = read_scene(args["scene"], CheckedReads(ctx.workspace, ctx.limits))
    name = args["mesh"] or (meshes[0].name if meshes else None)
    found = next((m for m in meshes if m.name == name), None)
    if found is None:
        raise RiglessError(f"scene '{args['scene']}' has no mesh '{name}'; it has {[m.name for m in meshes]}",
                           code="unknown_mesh")
    deformer = lambda: Deformer(found.mesh, found.handles, pin_unconstrained=found.pin_unconstrained)  # noqa: E731
    return found.mesh, found.handles, deformer, found.library, None, found.settings


@command("export")
def export_job(ctx, args):
    """Write a finished animate/walk job's frames to ``path`` (format by extension, or ``format``)."""
    job, result = _finished_frames(ctx, args["job"])
    path = args["path"]
    if "format" in args:
        ext = "." + args["format"].lower().lstrip(".")
        path = path if path.lower().endswith(ext) else path + ext
    target = ctx.workspace.resolve(path)
    if target.is_dir():
        raise RiglessError(f"'{path}' is a folder: export needs a file path (the extension picks the format)",
                           code="path_not_a_file")
    options = {k: args[k] for k in ("start_frame", "loop") if k in args}
    mesh = job.mesh
    with staging() as folder:  # writers take paths; the files then go in through the workspace
        written = export(folder / target.name, mesh.faces, result["vertices"], result["fps"],
                         exporters=ctx.plugins.exporters(), uv=mesh.uv, name=mesh.name, **options)
        if any(Path(f).parent != folder for f in written):
            raise RiglessError(f"the {target.suffix} exporter wrote outside its folder", code="export_write_failed")
        written = [ctx.workspace.publish(f, target.parent / Path(f).name) for f in written]
    return {"job": job.id, "paths": [ctx.workspace.relative(p) for p in written],
            "frames": len(result["vertices"]), "fps": float(result["fps"])}


def _finished_frames(ctx, job_id):
    """``(job, result)`` of the finished animate/walk/motion job ``job_id`` (its own error,
    ``job_not_done``, ``job_no_frames`` or ``job_evicted`` otherwise)."""
    result, job = ctx.jobs.result(job_id), ctx.jobs.get(job_id)
    if "vertices" not in result or job.mesh is None:
        raise RiglessError(f"job '{job.id}' is a {job.kind} job: only animate, walk and motion jobs have "
                           "frames", code="job_no_frames")
    return job, result


@command("job.status")
def job_status(ctx, args):
    return ctx.jobs.get(args["job"]).status()


@command("job.result")
def job_result(ctx, args):
    result = ctx.jobs.result(args["job"])
    if args["vertices"]:
        return result
    return {k: v for k, v in result.items() if k != "vertices"}


@command("job.cancel")
def job_cancel(ctx, args):
    job = ctx.jobs.cancel(args["job"])
    return {"job": job.id, "state": job.state}


@command("job.list")
def job_list(ctx, args):
    return {"jobs": ctx.jobs.list()}
