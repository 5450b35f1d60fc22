"""The client subcommands of ``rigless``: each sends protocol commands and returns ``(result, text)``.

``result`` is the map ``--json`` prints; ``text`` the line for people. Jobs (walk, render) draw
a progress bar on stderr from the job's events and return the job's result.
"""

import json
import os
import sys

from clients.cli.options import declare, floats, json_or_text, sent
from engine.wire.commands import COMMANDS
from clients.cli.progress import JobProgress


class JobFailed(Exception):
    """A job the CLI followed ended failed or cancelled."""


# -- subcommands -------------------------------------------------------------------------

def call(client, opts):
    result = client.call(opts.cmd, **_key_values(opts.args, opts.cmd))
    return result, json.dumps(result, default=_summary, indent=1)


def load(client, opts):
    r = client.load(opts.mesh, opts.path, **sent(opts))
    return r, f"{r['mesh']}: {r['vertices']} vertices, {r['faces']} faces"


def select(client, opts):
    if opts.sphere:
        x, y, z, r = floats(opts.sphere, 4, "--sphere")
        rule = {"sphere": {"center": [x, y, z], "radius": r}}
    elif opts.box:
        b = floats(opts.box, 6, "--box")
        rule = {"box": {"min": b[:3], "max": b[3:]}}
    else:
        rule = {"component": opts.component}
    ids = client.select(opts.mesh, **rule)
    r = client.set_handle(opts.mesh, opts.handle, ids)
    return r, f"{opts.mesh}: handle '{opts.handle}' with {len(ids)} vertices"


def paint(client, opts):
    at = int(opts.at) if opts.at.lstrip("-").isdigit() else floats(opts.at, 3, "--at")
    r = client.call("handle.paint", mesh=opts.mesh, handle=opts.handle, at=at, **sent(opts))
    w = r["weights"]
    return r, f"{opts.mesh}: handle '{opts.handle}' has {r['vertices']} vertices, rigidity {w['min']:.3g}..{w['max']:.3g}"


def pose(client, opts):
    if opts.pose not in client.poses(opts.mesh):
        client.pose_create(opts.mesh, opts.pose)
    rotate = None
    if opts.rotate:
        ax, ay, az, angle = floats(opts.rotate, 4, "--rotate")
        rotate = {"axis": [ax, ay, az], "angle": angle}
        if opts.center:
            rotate["center"] = floats(opts.center, 3, "--center")
    step = {**sent(opts), **({"rotate": rotate} if rotate else {})}
    r = client.call("pose.step", mesh=opts.mesh, pose=opts.pose, **step)
    return r, f"{opts.mesh}: pose '{opts.pose}' updated"


def blend(client, opts):
    weights = {}
    for pair in opts.weights:
        name, sep, value = pair.partition("=")
        weights[name] = floats(value, 1, f"weight of '{name}'")[0] if sep else 1.0
    r = client.call("pose.blend", mesh=opts.mesh, weights=weights, **sent(opts))
    return r, f"{opts.mesh}: deformed to {', '.join(f'{k}={v:g}' for k, v in weights.items())}"


def drag(client, opts):
    bounds = ("default" if not opts.bounds   # the engine's: [0, 1], or a rigged humanoid's joint ranges
              else None if opts.bounds.lower() == "none" else floats(opts.bounds, 2, "--bounds"))
    r = client.drag(opts.mesh, [{"handle": opts.handle, "vertex": opts.vertex,
                                 "target": floats(opts.target, 3, "target")}], bounds=bounds, **sent(opts))
    weights = ", ".join(f"{k}={r['weights'][k]:.3f}" for k in r.get("moved", r["weights"]))
    return r, f"{opts.mesh}: error {r['error']:.4g}{'' if r.get('reached') else ' (not reached)'}; {weights}"


def walk(client, opts):
    job = client.call("walk", mesh=opts.mesh, **sent(opts))["job"]
    return motion_job(client, job)


def retarget(client, opts):
    given = {"map": _key_values(opts.map.split(","))} if opts.map else {}
    job = client.call("motion.retarget", mesh=opts.mesh, clip=opts.clip, **sent(opts), **given)["job"]
    return motion_job(client, job, (("knee_correlation", "knee correlation with the clip", ""),))


def motion_job(client, job, extra=()):
    """Follow a walk or retarget job with a progress bar; its result and a line of its quality figures."""
    print(f"job {job}", file=sys.stderr)
    r = follow(client, job)
    figures = [f"{r['frames']} frames at {r['fps']:g} fps"]
    figures += [f"{label} {r[key]:.3g}{unit}" for key, label, unit in (
        ("max_strain", "max strain", ""), ("max_foot_slide", "max foot slide", " (mesh units)"),
        ("knee_flexion", "knee flexion", " deg"), ("max_folded_faces", "folded faces", ""),
        ("loop_error", "loop error", " (fraction of the height)")) + tuple(extra) if r.get(key) is not None]
    if r.get("warning"):
        figures.append(r["warning"].upper())
    return {"job": job, **r}, f"job {job}: " + ", ".join(figures)


def render(client, opts):
    try:
        width, height = (int(x) for x in opts.size.lower().split("x"))
    except ValueError:
        raise SystemExit(f"rigless: --size is WIDTHxHEIGHT, got '{opts.size}'") from None
    kind = {".mp4": "mp4", ".png": "png", "": "png_sequence"}.get(os.path.splitext(opts.out)[1].lower())
    if kind is None:
        raise SystemExit(f"rigless: --out must end in .mp4 or .png, or be a folder for a PNG sequence, got '{opts.out}'")
    outputs = {kind: opts.out}
    if opts.contact_sheet:
        outputs["contact_sheet"] = opts.contact_sheet
    args = {"outputs": outputs, "size": [width, height], **sent(opts)}
    if opts.target.lower().endswith((".json", ".toml")):
        args["scene"] = opts.target  # rendered from the file: the engine's meshes stay as they are
    else:
        args["mesh"] = opts.target
    job = client.call("render", **args)["job"]
    r = follow(client, job)
    return r, (f"job {job}: {r['frames']} frame(s) at {r['size'][0]}x{r['size'][1]}: "
               + ", ".join(f"{k} {v}" for k, v in r["outputs"].items()))


def export(client, opts):
    r = client.call("export", job=opts.job, path=opts.path, **sent(opts))
    more = f" (+{len(r['paths']) - 3} more)" if len(r["paths"]) > 3 else ""
    return r, f"{r['frames']} frames at {r['fps']:g} fps -> {', '.join(r['paths'][:3])}{more}"


def save(client, opts):
    r = client.call("scene.save", path=opts.path, **sent(opts))
    return r, f"wrote {r['path']} ({', '.join(r['meshes'])})"


def scene(client, opts):
    if opts.action == "save":
        return save(client, opts)
    r = client.load_scene(opts.path)
    return r, f"loaded {r['path']}: {', '.join(r['meshes']) or 'no meshes'}"


def listing(client, opts):
    if opts.what in ("handles", "poses") and not opts.mesh:
        raise SystemExit(f"rigless: list {opts.what} needs a MESH")
    r = client.call({"meshes": "mesh.list", "handles": "handle.list", "poses": "pose.list", "jobs": "job.list"}[opts.what],
                    **({"mesh": opts.mesh} if opts.what in ("handles", "poses") else {}))
    rows = {"meshes": lambda m: f"{m['mesh']}: {m['vertices']} vertices, handles {', '.join(m['handles']) or '-'}, "
                                f"poses {', '.join(m['poses']) or '-'}",
            "handles": lambda h: f"{h['handle']}: {h['vertices']} vertices",
            "poses": str, "jobs": lambda j: f"{j['job']} {j['kind']} {j['state']} {j['progress']:.0%}"
                                                 f"{' (result evicted)' if j.get('evicted') else ''}{_review(j)}"}[opts.what]
    if opts.what == "jobs":  # reviewed jobs the engine no longer holds (after a restart) keep their notes
        known = {j["job"] for j in r["jobs"]}
        r["jobs"] += [{"job": v["job"], "kind": v["kind"], "state": "gone", "progress": 1.0,
                       "review": {"status": v["status"], "notes": v["notes"]}}
                      for v in client.call("job.reviews")["reviews"] if v["job"] not in known]
    return r, "\n".join(rows(item) for item in r[opts.what]) or f"no {opts.what}"


def _review(job):
    """`` [needs_work] 2 notes: "last note"`` for a reviewed job, else nothing."""
    review = job.get("review")
    if not review:
        return ""
    notes = review["notes"]
    last = f': "{notes[-1]["text"]}"' if notes else ""
    return f" [{review['status'] or 'no status'}] {len(notes)} note{'s' * (len(notes) != 1)}{last}"


def review(client, opts):
    """Serve the review page until interrupted (``clients.review.server``)."""
    from clients.review.server import serve

    client.close()  # the server's threads open their own connections
    serve(opts.endpoint, opts.events, opts.port, opts.workspace, opts.dir, opts.no_token, opts.assets)
    return {}, "rigless review: stopped"


def rig(client, opts):
    r = client.call("rig.humanoid", mesh=opts.mesh, **sent(opts))
    verb = "stored" if opts.apply else "proposed"
    return r, (f"{opts.mesh}: {verb} {len(r['handles'])} handles ({', '.join(r['handles'])}) and poses "
               f"{', '.join(r['poses'])} from its {r['source']} joints; height {r['height']:.3g}; "
               f"walk it with `rigless walk {opts.mesh}`"
               + "".join(f"\n  guessed: {line}" for line in r.get("notes", [])))


def undo(client, opts):
    r = client.pose_undo(opts.mesh, opts.pose)
    return r, f"{opts.mesh}: removed the last step of pose '{opts.pose}'"


def delete(client, opts):
    if opts.what != "mesh" and not opts.name:
        raise SystemExit(f"rigless: delete {opts.what} needs MESH and NAME")
    call_for = {"mesh": lambda: client.delete_mesh(opts.mesh), "handle": lambda: client.delete_handle(opts.mesh, opts.name),
                "pose": lambda: client.pose_delete(opts.mesh, opts.name)}
    r = call_for[opts.what]()
    return r, f"deleted {opts.what} {opts.name or opts.mesh}"


# -- arguments ---------------------------------------------------------------------------

def _call_args(p):
    p.add_argument("cmd")
    p.add_argument("args", nargs="*", metavar="key=value")


def _load_args(p):
    p.add_argument("mesh")
    p.add_argument("path")
    declare(p, "mesh.load", "pose")


def _select_args(p):
    p.add_argument("mesh")
    p.add_argument("handle")
    rule = p.add_mutually_exclusive_group(required=True)
    rule.add_argument("--sphere", metavar="X,Y,Z,R")
    rule.add_argument("--box", metavar="X0,Y0,Z0,X1,Y1,Z1")
    rule.add_argument("--component", type=int, metavar="VERTEX")


def _paint_args(p):
    p.add_argument("mesh")
    p.add_argument("handle", help="the handle painted (created if new)")
    p.add_argument("--at", required=True, metavar="VERTEX|X,Y,Z", help="brush centre: a vertex id or a point")
    declare(p, "handle.paint", "radius", "value", "falloff", "mode")


def _pose_args(p):
    p.add_argument("mesh")
    p.add_argument("pose")
    declare(p, "pose.step", "handles", "translate")
    p.add_argument("--rotate", metavar="AX,AY,AZ,DEGREES", help="a rotation of the handles, degrees")
    p.add_argument("--center", metavar="X,Y,Z", help="the rotation's centre (default the handles' centre)")


def _blend_args(p):
    p.add_argument("mesh")
    p.add_argument("weights", nargs="+", metavar="pose=weight")
    declare(p, "pose.blend", "order", "refine", "volume")


def _drag_args(p):
    p.add_argument("mesh")
    p.add_argument("handle")
    p.add_argument("vertex", type=int)
    p.add_argument("target", metavar="X,Y,Z")
    declare(p, "drag", "mode", "budget_ms", "poses", "chain", defaults={"mode": "settle"})
    p.add_argument("--bounds", metavar="LO,HI",
                   help="pose weight bounds (default 0,1, or a rigged humanoid's joint ranges), or 'none' "
                        "for the unbounded search")


def _walk_args(p):
    p.add_argument("mesh")
    p.description = (p.description or "") + "\n\nOptions left out come from the mesh's stored walk settings, then the defaults."
    declare(p, "walk", "left_foot", "right_foot", "root", "handles", "mode", "steps", "step_length", "slope_deg", "fps",
            "cadence", "direction", "up", "in_place", "refine", "volume")


def _retarget_args(p):
    p.add_argument("mesh", help="a mesh rigged with `rigless rig humanoid`")
    p.add_argument("clip", help="a .bvh, .glb, .gltf or .vrm file in the workspace")
    p.add_argument("--map", metavar="CLIP=RIG,...", help="clip joints given to rig joints, overriding the name conventions")
    declare(p, "motion.retarget", "take", "in_place", "fps", "start", "end", "refine", "volume",
            negatable=("volume",))


def _render_args(p):
    p.add_argument("target", metavar="SCENE_OR_MESH",
                   help="a mesh name, or a scene file (.json/.toml) whose first mesh is rendered at rest")
    p.add_argument("--out", required=True,
                   help="output path in the workspace: .mp4 video, .png still, or a folder (no extension) for PNGs")
    p.add_argument("--size", default="640x480", metavar="WxH", help="image size, pixels (default 640x480)")
    p.add_argument("--contact-sheet", metavar="PNG", help="also write a grid of frames")
    declare(p, "render", "camera", "fps", "job", "follow", "turntable", "handles")


def _export_args(p):
    p.add_argument("job")
    p.add_argument("path", help="output path in the workspace; its extension picks the format")
    declare(p, "export", "format", "start_frame", "loop")


def _save_args(p):
    p.add_argument("path")
    declare(p, "scene.save", "meshes")


def _scene_args(p):
    p.add_argument("action", choices=("load", "save"))
    _save_args(p)


def _list_args(p):
    p.add_argument("what", choices=("meshes", "handles", "poses", "jobs"))
    p.add_argument("mesh", nargs="?", help="the mesh, for handles and poses")


def _review_args(p):
    p.add_argument("--port", type=int, default=0, help="loopback port (default a free one)")
    p.add_argument("--workspace", default=".", help="the engine's workspace (default the current directory)")
    p.add_argument("--dir", default="review", help="workspace folder for the review files (default review/)")
    p.add_argument("--no-token", action="store_true", help="serve the API without the URL's random token")
    p.add_argument("--assets", help="npm folder holding node_modules/three (default out/review)")


def _rig_args(p):
    p.add_argument("kind", choices=("humanoid",), help="what to rig")
    p.add_argument("mesh")
    declare(p, "rig.humanoid", "up", "front", "apply", "use_skin")


def _undo_args(p):
    p.add_argument("mesh")
    p.add_argument("pose")


def _delete_args(p):
    p.add_argument("what", choices=("mesh", "handle", "pose"))
    p.add_argument("mesh")
    p.add_argument("name", nargs="?", help="the handle or pose")


#: ``(name, run, help, example, arguments)`` of every client subcommand, in ``--help`` order.
SUBCOMMANDS = [
    ("call", call, "send any protocol command with key=value arguments (values are JSON)",
     "rigless call deform mesh=arm 'transforms={\"hand\": [[1,0,0,0],[0,1,0,0],[0,0,1,0.1],[0,0,0,1]]}'", _call_args),
    ("load", load, "load a mesh file from the workspace", "rigless load arm meshes/arm.obj", _load_args),
    ("select", select, "make a handle from a selection rule", "rigless select arm hand --box -0.3,0,-1,0.3,1,1",
     _select_args),
    ("paint", paint, "paint rigidity on a handle with a geodesic brush (the handle is created if new)",
     "rigless paint arm hand --at 120 --radius 0.05 --value 0.5 --falloff smooth", _paint_args),
    ("pose", pose, "create a pose (if new) and add a step: rotate and/or translate handles",
     "rigless pose arm wave --handles hand --rotate 0,0,1,45 --center 0.3,0,0", _pose_args),
    ("blend", blend, "deform the mesh to a blend of example poses",
     "rigless blend arm wave=0.5 lift=0.25", _blend_args),
    ("drag", drag, "drag one vertex of a handle to a target; poses are blended to follow",
     "rigless drag arm hand 120 -0.5,0.2,0 --mode settle", _drag_args),
    ("walk", walk, "generate a walk cycle (a job, with a progress bar and quality figures)",
     "rigless walk man --left left_foot --right right_foot --root pelvis --steps 4 --in-place", _walk_args),
    ("retarget", retarget, "play a BVH or glTF motion clip on a rigged mesh (a job, with a progress bar)",
     "rigless retarget man walk.bvh --start 0.05 --in-place", _retarget_args),
    ("render", render, "render a mesh, a scene file or an animation job to MP4/PNG (a job, with a progress bar)",
     "rigless render man --job 3f2a --out review.mp4 --camera three-quarter --size 1280x720", _render_args),
    ("export", export, "write a finished animate/walk/motion job to USD, PC2, glTF or OBJ/PLY sequences",
     "rigless export 3f2a out/walk.usdc --start-frame 1001", _export_args),
    ("save", save, "write the engine's meshes, handles and poses to a scene file", "rigless save scenes/arm.json",
     _save_args),
    ("scene", scene, "load a scene file into the engine, or save the engine's meshes to one",
     "rigless scene load scenes/biped_walk.json", _scene_args),
    ("rig", rig, "propose and store handles, joints and walk poses for an upright humanoid",
     "rigless rig humanoid man", _rig_args),
    ("list", listing, "list meshes, a mesh's handles or poses, or jobs", "rigless list poses arm", _list_args),
    ("review", review, "serve a review page of the jobs on loopback: 3D clips side by side, figures, notes",
     "rigless review --port 8765", _review_args),
    ("undo", undo, "remove the last step of a pose", "rigless undo arm wave", _undo_args),
    ("delete", delete, "delete a mesh, a handle or a pose", "rigless delete pose arm wave", _delete_args),
]


# -- helpers -----------------------------------------------------------------------------

def follow(client, job):
    """Show the job's progress from its events until it ends; its result (no vertices)."""
    progress = JobProgress()
    try:
        status = client.wait(job, on_progress=progress)
    finally:
        progress.close()
    if status["state"] != "done":
        error = status.get("error", {})
        raise JobFailed(f"job {job} {status['state']}: {error.get('code', '')} {error.get('message', '')}".rstrip())
    return client.job_result(job, vertices=False)


def _key_values(pairs, command=None):
    """``{key: value}`` of ``key=value`` words, values as JSON (a bare word is a string); an
    argument that ``command``'s declaration types as a string keeps its text as it is, so a job
    id of digits alone (``job=451325323077``) is not sent as a number."""
    declared = {a.name: a.type for a in COMMANDS[command].args} if command in COMMANDS else {}
    args = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"rigless: arguments are key=value, got '{pair}'")
        parsed = json_or_text(value)
        args[key] = value if declared.get(key) == "str" and not isinstance(parsed, str) else parsed
    return args


def as_json(result):
    """``result`` as JSON text, arrays as lists."""
    return json.dumps(result, default=_full)


def _summary(value):
    """JSON stand-in for arrays in human output: dtype and shape only."""
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist() if value.size <= 12 else f"<array {value.dtype} {list(value.shape)}>"
    return str(value)


def _full(value):
    import numpy as np

    return value.tolist() if isinstance(value, np.ndarray) else str(value)
