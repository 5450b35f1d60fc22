"""The ``rigless`` command line: call any engine command, and the common flows, over the protocol.

Imports stay light (numpy, msgpack, pyzmq and :mod:`engine.wire`) so every subcommand starts
fast. The subcommands that are not clients of a running engine (``serve``, ``keys``,
``batch``) belong to the engine and are handed over whole to their modules in
:data:`ENGINE_SUBCOMMANDS`, which load only then.
"""

import argparse
import importlib
import json
import os
import sys

from engine.wire import DEFAULT_ENDPOINT, DEFAULT_EVENTS, endpoints

#: Subcommand -> (module whose ``main(name, argv)`` runs it, one-line help).
ENGINE_SUBCOMMANDS = {
    "serve": ("engine.server.cli", "run the engine"),
    "keys": ("engine.server.cli", "generate CURVE key pairs for a non-loopback engine"),
    "batch": ("engine.batch.cli", "run a batch job file (scenes x walk variations x outputs) on Dask, in-process"),
}

EXAMPLES = """\
examples:
  rigless serve --state ./state --workspace .          run an engine (loopback only)
  rigless load arm meshes/arm.obj                      load a mesh from the workspace
  rigless select arm hand --sphere 0.4,0.1,0,0.08      make handle 'hand' from a sphere
  rigless pose arm wave --handles hand --rotate 0,0,1,45
  rigless drag arm hand 120 0.5,0.2,0                  drag vertex 120 of 'hand' to a point
  rigless walk man --left left_foot --right right_foot --steps 4 --step-length 0.3
  rigless scene load scenes/biped_walk.json            load a ready scene (meshes, handles, poses)
  rigless walk biped                                   walk it with the scene's stored walk settings
  rigless save scenes/arm.json                         write a scene file
  rigless batch walks.toml --workers 4                 scenes x walk variations on Dask (no engine needed)
  rigless call mesh.list                               any protocol command ...
  rigless call handle.select mesh=arm 'sphere={"center":[0,0,0],"radius":0.1}' --json

Endpoints default to @requests (requests) and @events (events), or $RIGLESS_ENDPOINT
and $RIGLESS_EVENTS. The protocol is documented in docs/protocol.md.
""".replace("@requests", DEFAULT_ENDPOINT).replace("@events", DEFAULT_EVENTS)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in ENGINE_SUBCOMMANDS:
        return importlib.import_module(ENGINE_SUBCOMMANDS[argv[0]][0]).main(argv[0], argv[1:])
    parser = _parser()
    opts = parser.parse_args(argv)
    if opts.command is None:
        parser.print_help()
        return 2
    from clients.python.client import Client, RemoteError

    try:
        with Client(opts.endpoint, opts.events, timeout=opts.timeout) as client:
            return opts.run(client, opts) or 0
    except RemoteError as exc:
        print(f"rigless: {exc.code}: {exc.message}", file=sys.stderr)
        return 3 if exc.code == "timeout" else 1
    except KeyboardInterrupt:
        return 130


def _parser():
    parser = argparse.ArgumentParser(prog="rigless", description="Skeleton-free pose editing engine and client.",
                                     epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    common = argparse.ArgumentParser(add_help=False)
    endpoint, events = endpoints()
    common.add_argument("--endpoint", default=endpoint, help="engine request endpoint")
    common.add_argument("--events", default=events, help="engine event endpoint")
    common.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for a reply (default 60)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help) in ENGINE_SUBCOMMANDS.items():
        sub.add_parser(name, help=help, add_help=False)  # handed to the engine's module before parsing

    def add(name, run, help, example):
        p = sub.add_parser(name, help=help, description=f"{help}\n\nexample:\n  {example}",
                           parents=[] if run is None else [common],
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.set_defaults(run=run)
        return p

    p = add("call", _call, "send any protocol command with key=value arguments (values are JSON)",
            "rigless call deform mesh=arm 'transforms={\"hand\": [[1,0,0,0],[0,1,0,0],[0,0,1,0.1],[0,0,0,1]]}'")
    p.add_argument("cmd")
    p.add_argument("args", nargs="*", metavar="key=value")
    p.add_argument("--json", action="store_true", help="print the full result as JSON (arrays as lists)")

    p = add("load", _load, "load a mesh file from the workspace", "rigless load arm meshes/arm.obj")
    p.add_argument("mesh")
    p.add_argument("path")

    p = add("select", _select, "make a handle from a selection rule",
            "rigless select arm hand --sphere 0.4,0.1,0,0.08")
    p.add_argument("mesh")
    p.add_argument("handle")
    rule = p.add_mutually_exclusive_group(required=True)
    rule.add_argument("--sphere", metavar="X,Y,Z,R")
    rule.add_argument("--box", metavar="X0,Y0,Z0,X1,Y1,Z1")
    rule.add_argument("--component", type=int, metavar="VERTEX")

    p = add("pose", _pose, "create a pose (if new) and add a step: rotate and/or translate handles",
            "rigless pose arm wave --handles hand --rotate 0,0,1,45 --center 0.3,0,0")
    p.add_argument("mesh")
    p.add_argument("pose")
    p.add_argument("--handles", required=True, help="comma-separated handle names")
    p.add_argument("--rotate", metavar="AX,AY,AZ,DEGREES")
    p.add_argument("--center", metavar="X,Y,Z")
    p.add_argument("--translate", metavar="X,Y,Z")

    p = add("drag", _drag, "drag one vertex of a handle to a target; poses are blended to follow",
            "rigless drag arm hand 120 0.5,0.2,0 --mode converge")
    p.add_argument("mesh")
    p.add_argument("handle")
    p.add_argument("vertex", type=int)
    p.add_argument("target", metavar="X,Y,Z")
    p.add_argument("--mode", choices=("step", "converge", "settle"), default="settle",
                   help="settle (default): passes until nothing improves or --budget-ms runs out")
    p.add_argument("--bounds", default="0,1", metavar="LO,HI",
                   help="pose weight bounds (default 0,1), or 'none' for the unbounded search")
    p.add_argument("--budget-ms", type=float, help="time budget of settle, milliseconds (default 50)")

    p = add("walk", _walk, "generate a walk cycle (a job, with a progress bar)",
            "rigless walk man --left left_foot --right right_foot --steps 4 --step-length 0.3")
    p.add_argument("mesh")
    p.add_argument("--left", help="left foot handle (default: the mesh's stored walk settings)")
    p.add_argument("--right", help="right foot handle (default: the mesh's stored walk settings)")
    p.add_argument("--steps", type=int, help="number of steps (default 4)")
    p.add_argument("--step-length", type=float, help="stride in mesh units (default 0.45 leg lengths)")
    p.add_argument("--slope", type=float, help="ground slope in degrees (default 0)")

    p = add("render", _render, "render a mesh, a scene or an animation job to MP4/PNG (a job, with a progress bar)",
            "rigless render man --job 3f2a --out review.mp4 --camera three-quarter --size 1280x720\n"
            "  rigless render scenes/arm.json --out arm.png --camera front")
    p.add_argument("target", metavar="SCENE_OR_MESH",
                   help="a mesh name, or a scene file (.json/.toml) whose first mesh is rendered")
    p.add_argument("--out", required=True,
                   help="output path in the workspace: .mp4 video, .png still, or a folder for a PNG sequence")
    p.add_argument("--camera", default="three-quarter", choices=("front", "side", "three-quarter", "top"))
    p.add_argument("--size", default="640x480", metavar="WxH")
    p.add_argument("--fps", type=float, help="video frame rate (default: the job's, else the engine's 24)")
    p.add_argument("--job", help="render every frame of this finished animate/walk job")
    p.add_argument("--contact-sheet", metavar="PNG", help="also write a grid of frames")
    p.add_argument("--follow", action="store_true", help="camera follows the mesh (walks)")
    p.add_argument("--turntable", action="store_true", help="orbit the camera once over the frames")

    p = add("export", _export, "write a finished animate/walk job to USD, PC2, glTF or OBJ/PLY sequences",
            "rigless export 3f2a out/walk.usdc --start-frame 1001")
    p.add_argument("job")
    p.add_argument("path", help="output path in the workspace; its extension picks the format")
    p.add_argument("--format", help="usda, usdc, pc2, glb, gltf, obj, ply (adds the extension)")
    p.add_argument("--start-frame", type=int, help="number of the first frame")

    p = add("save", _save, "write the engine's meshes, handles and poses to a scene file",
            "rigless save scenes/arm.json")
    p.add_argument("path")
    p.add_argument("--meshes", help="comma-separated mesh names (default all)")

    p = add("scene", _scene, "load a scene file into the engine, or save the engine's meshes to one",
            "rigless scene load scenes/biped_walk.json")
    p.add_argument("action", choices=("load", "save"))
    p.add_argument("path", help="scene file in the workspace (.json; .toml too for load)")
    p.add_argument("--meshes", help="save: comma-separated mesh names (default all)")

    return parser


# -- subcommands -------------------------------------------------------------------------

def _call(client, opts):
    result = client.call(opts.cmd, **_key_values(opts.args))
    print(json.dumps(result, default=_full if opts.json else _summary, indent=None if opts.json else 1))


def _load(client, opts):
    r = client.load(opts.mesh, opts.path)
    print(f"{r['mesh']}: {r['vertices']} vertices, {r['faces']} faces")


def _select(client, opts):
    if opts.sphere:
        x, y, z, r = _floats(opts.sphere, 4, "--sphere")
        rule = {"sphere": {"center": [x, y, z], "radius": r}}
    elif opts.box:
        b = _floats(opts.box, 6, "--box")
        rule = {"box": {"min": b[:3], "max": b[3:]}}
    else:
        rule = {"component": opts.component}
    ids = client.select(opts.mesh, **rule)
    client.set_handle(opts.mesh, opts.handle, ids)
    print(f"{opts.mesh}: handle '{opts.handle}' with {len(ids)} vertices")


def _pose(client, opts):
    if opts.pose not in client.poses(opts.mesh):
        client.pose_create(opts.mesh, opts.pose)
    rotate = None
    if opts.rotate:
        ax, ay, az, angle = _floats(opts.rotate, 4, "--rotate")
        rotate = {"axis": [ax, ay, az], "angle": angle}
        if opts.center:
            rotate["center"] = _floats(opts.center, 3, "--center")
    translate = _floats(opts.translate, 3, "--translate") if opts.translate else None
    client.pose_step(opts.mesh, opts.pose, opts.handles.split(","), rotate=rotate, translate=translate)
    print(f"{opts.mesh}: pose '{opts.pose}' updated")


def _drag(client, opts):
    bounds = None if opts.bounds.lower() == "none" else _floats(opts.bounds, 2, "--bounds")
    r = client.drag(opts.mesh, [{"handle": opts.handle, "vertex": opts.vertex,
                                 "target": _floats(opts.target, 3, "target")}], mode=opts.mode,
                    bounds=bounds, budget_ms=opts.budget_ms)
    weights = ", ".join(f"{k}={r['weights'][k]:.3f}" for k in r.get("moved", r["weights"]))
    print(f"{opts.mesh}: error {r['error']:.4g}{'' if r.get('reached') else ' (not reached)'}; {weights}")


def _walk(client, opts):
    given = {"left_foot": opts.left, "right_foot": opts.right, "steps": opts.steps,
             "step_length": opts.step_length, "slope_deg": opts.slope}
    job = client.call("walk", mesh=opts.mesh, **{k: v for k, v in given.items() if v is not None})["job"]
    print(f"job {job}", file=sys.stderr)
    return _follow(client, job, lambda r: f"{r['frames']} frames at {r['fps']:g} fps, "
                                          f"max foot slide {r.get('max_foot_slide', 0):.3g}")


def _render(client, opts):
    mesh = opts.target
    if mesh.lower().endswith((".json", ".toml")):
        mesh = client.load_scene(opts.target)["meshes"][0]
    try:
        width, height = (int(x) for x in opts.size.lower().split("x"))
    except ValueError:
        raise SystemExit(f"rigless: --size is WIDTHxHEIGHT, got '{opts.size}'") from None
    kind = {".mp4": "mp4", ".png": "png"}.get(os.path.splitext(opts.out)[1].lower(), "png_sequence")
    outputs = {kind: opts.out}
    if opts.contact_sheet:
        outputs["contact_sheet"] = opts.contact_sheet
    args = {"mesh": mesh, "outputs": outputs, "camera": opts.camera, "size": [width, height],
            "follow": opts.follow, "turntable": opts.turntable}
    if opts.fps is not None:
        args["fps"] = opts.fps
    if opts.job:
        args["job"] = opts.job
    job = client.call("render", **args)["job"]
    return _follow(client, job, lambda r: f"{r['frames']} frame(s) at {r['size'][0]}x{r['size'][1]}: "
                                          + ", ".join(f"{k} {v}" for k, v in r["outputs"].items()))


def _export(client, opts):
    given = {"format": opts.format, "start_frame": opts.start_frame}
    r = client.call("export", job=opts.job, path=opts.path, **{k: v for k, v in given.items() if v is not None})
    print(f"{r['frames']} frames at {r['fps']:g} fps -> {', '.join(r['paths'][:3])}"
          + (f" (+{len(r['paths']) - 3} more)" if len(r["paths"]) > 3 else ""))


def _save(client, opts):
    r = client.save_scene(opts.path, opts.meshes.split(",") if opts.meshes else None)
    print(f"wrote {r['path']} ({', '.join(r['meshes'])})")


def _scene(client, opts):
    if opts.action == "save":
        return _save(client, opts)
    r = client.load_scene(opts.path)
    print(f"loaded {r['path']}: {', '.join(r['meshes']) or 'no meshes'}")


# -- helpers -----------------------------------------------------------------------------

def _follow(client, job, describe):
    """Draw a progress bar from the job's events; print the result line; exit status."""
    status = client.wait(job, on_progress=_bar)
    sys.stderr.write("\n")
    if status["state"] != "done":
        error = status.get("error", {})
        print(f"rigless: job {job} {status['state']}: {error.get('message', '')}".rstrip(": "), file=sys.stderr)
        return 1
    print(describe(client.job_result(job, vertices=False)))


def _bar(status, width=30):
    filled = int(status.get("progress", 0) * width)
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {status.get('progress', 0):4.0%} "
                     f"{status.get('message') or status['state']:<24}")
    sys.stderr.flush()


def _key_values(pairs):
    args = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"rigless: arguments are key=value, got '{pair}'")
        try:
            args[key] = json.loads(value)
        except ValueError:
            args[key] = value  # a bare word is a string
    return args


def _floats(text, count, what):
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count:
        raise SystemExit(f"rigless: {what} needs {count} comma-separated numbers, got '{text}'")
    return values


def _summary(value):
    """JSON stand-in for arrays in human output: dtype and shape only."""
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist() if value.size <= 12 else f"<array {value.dtype} {list(value.shape)}>"
    return str(value)


def _full(value):
    import numpy as np

    return value.tolist() if isinstance(value, np.ndarray) else str(value)


if __name__ == "__main__":
    sys.exit(main())
