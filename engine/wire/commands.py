"""Every built-in protocol command, declared once (see :mod:`engine.wire.declare`).

The engine reads requests through these declarations, ``docs/protocol.md``'s argument tables
are generated from them (``scripts/protocol_tables.py --write docs/protocol.md``;
``tests/server/test_declarations.py`` holds the file to them), and the CLI's options come
from them. Plugins declare their own commands' arguments themselves. Defaults that are
engine constants (the drag's settle budget, the refinement limits) are checked against the
engine's own by the same test.
"""

from engine.wire.declare import REQUIRED, Arg, Command, markdown

MESH = Arg("mesh", "str", "the mesh's name", default=REQUIRED)
HANDLE = Arg("handle", "str", "the handle's name", default=REQUIRED)
POSE = Arg("pose", "str", "the pose's name", default=REQUIRED)
JOB = Arg("job", "str", "the job's id", default=REQUIRED)
#: Result fields a review record (``job.note``, ``job.reviews``) copies from its job, and the review page shows.
REVIEW_FIGURES = ("frames", "fps", "max_strain", "strained", "knee_flexion", "knee_correlation", "max_foot_slide",
                  "max_foot_error", "max_folded_faces", "loop_error", "warning", "warnings", "quality", "take")
PATH = Arg("path", "str", "a path inside the workspace", default=REQUIRED)
PIN = Arg("pin_unconstrained", "bool", "hold shells without a handle at rest instead of letting them follow the "
          "surface they sit on", default=False)
#: Deformation quality (see Deformation quality): on interactive commands and jobs.
REFINE = Arg("refine", "any", "refinement iterations per deform (0: the paper's method, one solve), or "
             "`\"auto\"`: as many as fit `refine_budget_ms`; default `\"auto\"` for interactive commands, 2 per "
             "frame for jobs, unless the mesh's `settings.deform` says otherwise; `bad_refine` past 500",
             shows='integer 0..500 \\| "auto"')
REFINE_BUDGET = Arg("refine_budget_ms", "number", "the time an `\"auto\"` refinement aims at, ms; a target "
                    "that moved since the mesh's last request gets at most 2.5 bare solves of it (one iteration "
                    "or more), the same target sent again or a `settle` drag all of it",
                    default=10.0, positive=True, maximum=1000, code="bad_refine_budget")
VOLUME = Arg("volume", "bool", "keep the enclosed volume (an open mesh's holes capped); default false unless the mesh's "
             "`settings.deform` says otherwise")
BOUNDS = Arg("bounds", "any", "pose weight bounds: `[lo, hi]` for every pose, `null` for the paper's unbounded "
             "search, or `{pose: [lo, hi] or null}` for the named poses (the others `[0, 1]`); default `[0, 1]`, "
             "on a mesh rigged by `rig.humanoid` its posing poses' joint ranges",
             shows="[lo, hi] \\| null \\| {pose: [lo, hi]}")
ENERGY = Arg("energy", "map", "drag-search energy term weights: built-in `sum`, `one_minus_sum`, `example`, "
             "`last` as numbers, plugin terms as maps of their parameters (`bad_energy` else)",
             shows="{term: weight \\| {params}}")
ORDER = Arg("order", "names", "the blend order of the poses (default the library's)")

ENGINE = (
    Command("ping", "The engine's health, version and command list (answered by the gateway)."),
    Command("shutdown", "Write a snapshot and stop the engine."),
    Command("plugin.list", "The plugins found, loaded or failed."),
    Command("plugin.reload", "Re-import changed and failed plugins, keeping the state."),
    Command("motion", "A plugin motion (e.g. `run`, `hop`) as a job, like `walk`.", (
        MESH, Arg("generator", "str", "the plugin motion's name", default=REQUIRED)), open=True),
    Command("plugin.select", "The vertex ids a plugin selection tool (e.g. `below`) picks.", (
        MESH, Arg("tool", "str", "the plugin tool's name", default=REQUIRED)), open=True),
)

SCENES = (
    Command("scene.save", "Write the engine's meshes, handles, poses and settings to a scene file.", (
        PATH, Arg("meshes", "names", "the meshes to write (default all)"))),
    Command("scene.load", "Read a scene file into the engine (its meshes replace same-named ones).", (PATH,)),
)

MESHES = (
    Command("mesh.load", "Load a mesh file (OBJ, PLY, OFF, STL, glTF, VRM, binary FBX) from the workspace.", (
        MESH, Arg("path", "str", "the file, inside the workspace", default=REQUIRED),
        Arg("pose", "str", "where a skinned character is placed: its bind pose (at the file's root joint) or "
            "the file's node pose, what a glTF viewer shows", default="bind", choices=("bind", "node")), PIN)),
    Command("mesh.upload", "Store a mesh sent in the request.", (
        MESH, Arg("vertices", "array", "positions, mesh units", default=REQUIRED, shape=(None, 3)),
        Arg("faces", "ids", "triangles", default=REQUIRED, shape=(None, 3)), PIN)),
    Command("mesh.get", "A mesh's faces and positions.", (
        MESH, Arg("deformed", "bool", "the last deformed positions (rest if none) rather than the rest ones",
                  default=True))),
    Command("mesh.list", "Every mesh with its counts, handles and poses."),
    Command("mesh.delete", "Delete a mesh with its handles and poses.", (MESH,)),
)

HANDLES = (
    Command("handle.set", "Create or replace a handle from vertex ids.", (
        MESH, HANDLE, Arg("vertices", "ids", "the handle's vertices", default=REQUIRED),
        Arg("weights", "array", "rigidity per vertex, 0..1 (default 1)", shape=(None,)),
        Arg("center", "array", "the rotation centre at rest (default the vertices' centroid)", shape=(3,)),
        Arg("parent", "str", "the handle it hangs from: a shell that a handle of such a chain holds alone "
            "is glued only to shells its parent or children hold (see Meshes)"))),
    Command("handle.select", "The vertex ids one selection rule picks (pass them to `handle.set`); rules nest "
            "through `of` and are the maps scene files use (`docs/scenes.md`).", (
        MESH,
        Arg("sphere", "map", "vertices within `radius` of `center`", shows="{center (3,), radius}"),
        Arg("box", "map", "vertices in an axis-aligned box", shows="{min (3,), max (3,)}"),
        Arg("oriented_box", "map", "vertices in a rotated box", shows="{center, half_extents, axes?}"),
        Arg("screen_box", "map", "vertices drawn inside a rectangle of a camera's image (pixels, y down)",
            shows="{camera: {position, target, up?, fov?, width?, height?}, rect, visible_only?}"),
        Arg("component", "any", "the shell of a vertex, optionally within a rule", shows="vertex \\| {seed, within?}"),
        Arg("vertices", "ids", "these vertices"),
        Arg("weights", "map", "vertices whose weight reaches `threshold`", shows="{values: (n,) \\| {id: w}, threshold?}"),
        Arg("grow", "int", "rings added around the rule `of`", minimum=0),
        Arg("shrink", "int", "rings removed from the rule `of`", minimum=0),
        Arg("op", "str", "combine the rules `of`", choices=("union", "intersect", "subtract")),
        Arg("of", "any", "the rule (for `grow`/`shrink`) or rules (for `op`) it acts on", shows="rule \\| [rules]"))),
    Command("handle.paint", "One rigidity brush stroke on a handle (created if new), with a falloff over "
            "geodesic distance.", (
        MESH, Arg("handle", "str", "the handle painted (new or existing)", default=REQUIRED),
        Arg("at", "any", "the brush centre: a vertex id or a point", default=REQUIRED, shows="vertex \\| (3,)"),
        Arg("radius", "number", "geodesic radius, mesh units", default=REQUIRED, positive=True,
            code="selection_bad_radius"),
        Arg("value", "number", "the rigidity painted", default=1.0, minimum=0, maximum=1),
        Arg("falloff", "str", "how the stroke fades towards its radius", default="smooth",
            choices=("constant", "linear", "smooth")),
        Arg("mode", "str", "set the weights, scale them or add to them", default="set", choices=("set", "scale", "add")))),
    Command("handle.list", "A mesh's handles with their sizes and centres.", (MESH,)),
    Command("handle.get", "One handle whole: vertex ids, weights and rest centre (`unknown_handle` if none).",
            (MESH, HANDLE)),
    Command("handle.delete", "Delete a handle (`handle_in_use` while a pose step moves it).", (MESH, HANDLE)),
)

DEFORMATION = (
    Command("deform", "Deform a mesh by rigid handle transforms; handles not named stay at rest.", (
        MESH, Arg("transforms", "arrays", "a 4x4 rigid transform per handle", default=REQUIRED,
                  shows="{handle: (4,4)}"), REFINE, REFINE_BUDGET, VOLUME)),
)

POSES = (
    Command("pose.create", "Create an empty example pose.", (MESH, POSE)),
    Command("pose.step", "Add a step to a pose: rotate and/or translate handles (at least one of the two).", (
        MESH, POSE, Arg("handles", "names", "the handles the step moves", default=REQUIRED),
        Arg("rotate", "map", "a rotation (angle in degrees, about `center`, default the handles' centre)",
            shows="{axis (3,), angle, center? (3,)}"),
        Arg("translate", "array", "a translation, mesh units", shape=(3,)))),
    Command("pose.undo", "Remove the last step of a pose.", (MESH, POSE)),
    Command("pose.list", "A mesh's poses in blend order.", (MESH,)),
    Command("pose.delete", "Delete a pose.", (MESH, POSE)),
    Command("rig.humanoid", "Propose (and store) handles, joints, walk and posing poses for an upright humanoid.", (
        Arg("mesh", "str", "an upright humanoid, any unit and orientation, arms away from the body",
            default=REQUIRED),
        Arg("up", "array", "its up axis (default detected)", shape=(3,)),
        Arg("front", "array", "the direction it faces (default detected)", shape=(3,)),
        Arg("amplitudes", "map", "joint amplitudes of the poses, degrees", shows="{pose: degrees}"),
        Arg("joints", "arrays", "rest joints in mesh units replacing the found ones (`pelvis`, `spine`, `chest`, "
            "`neck`, `head_top` and per side `{left,right}_{hip,knee,ankle,heel,toe,shoulder,elbow,wrist,"
            "fingertip}`; another name is `rig_bad_joints`)", shows="{name: (3,)}"),
        Arg("use_skin", "bool", "take the axes, joints and body parts from the file's skin when its joint names "
            "give a humanoid (false: from the geometry)", default=True, flag="--no-skin"),
        Arg("apply", "bool", "store the handles, poses and walk settings (false: only report them)", default=True,
            flag="--dry-run"))),
    Command("pose.blend", "Deform a mesh to a blend of its example poses.", (
        MESH, Arg("weights", "map", "the weight of each pose", default=REQUIRED, shows="{pose: t}"),
        ORDER, REFINE, REFINE_BUDGET, VOLUME)),
    Command("drag", "Find the pose weights that bring constrained points to their targets (the pose-space "
            "search) and deform to them.", (
        MESH, Arg("constraints", "list", "the dragged points", default=REQUIRED,
                  shows="[{handle, vertex \\| point (3,), target (3,)}]"),
        ENERGY,
        Arg("mode", "str", "one pass per target move, passes until nothing improves, or the same within "
            "`budget_ms` (use it when the target stops moving)", default="step", choices=("step", "converge", "settle")),
        Arg("budget_ms", "number", "the time budget of `settle`, ms", default=50.0, positive=True, maximum=1000),
        BOUNDS, ORDER,
        Arg("poses", "list", "only these poses may change; tiers of them are searched in turn",
            shows="[poses] \\| [[poses], ...]"),
        Arg("chain", "bool", "on a mesh rigged by `rig.humanoid`, `poses` defaults to the dragged handles' "
            "chains (false: every pose)", default=True, flag="--no-chain"),
        REFINE, REFINE_BUDGET, VOLUME)),
)

#: Arguments of a walk (``engine.core.motion.gait.walk``); left out, they come from the mesh's
#: stored walk settings, then the walk's defaults (given in the text). The engine checks the
#: stored ones through these declarations too.
WALK_ARGS = (
    Arg("left_foot", "str", "the left foot's handle", flag="--left"),
    Arg("right_foot", "str", "the right foot's handle", flag="--right"),
    Arg("steps", "int", "number of steps (default 4; even in place)", minimum=1, maximum=10_000, code="walk_bad_steps"),
    Arg("step_length", "number", "stride, mesh units (default 0.45 leg lengths)", positive=True, code="walk_bad_gait"),
    Arg("slope_deg", "number", "ground slope, degrees, positive downhill (default 0)", minimum=-60 + 1e-9,
        maximum=60 - 1e-9, code="walk_bad_slope", flag="--slope"),
    Arg("cadence", "number", "steps per second (default 1.8)", positive=True, code="walk_bad_cadence"),
    Arg("lift", "number", "how high a swinging foot rises, mesh units (default 0.1 leg lengths)", minimum=0,
        code="walk_bad_gait"),
    Arg("stance", "number", "the part of a step a foot is on the ground (default 0.6)", minimum=0.5,
        maximum=1 - 1e-9, code="walk_bad_stance"),
    Arg("fps", "number", "frames per second (default 24)", positive=True, maximum=1000, code="animation_bad_timing"),
    Arg("direction", "array", "walking direction (default +z); must cross `up`", shape=(3,), code="walk_bad_direction"),
    Arg("up", "array", "up axis (default +y)", shape=(3,), code="walk_bad_direction"),
    Arg("path", "any", "a route to follow instead of a straight line", shows="(k,3) \\| {points, kind?, ease?}"),
    Arg("root", "str", "the pelvis/root handle that carries the body"),
    Arg("mode", "str", "move the handles directly, or through the example poses", choices=("direct", "pose")),
    ENERGY,
    Arg("handles", "names", "the handles the walk drives (default all)"),
    Arg("in_place", "bool", "one looping cycle, the root's travel removed (drops the stored `path` and `slope_deg`)"),
    Arg("hold", "map", "poses held throughout", shows="{pose: t}"),
    Arg("joints", "arrays", "rest `{left,right}_{hip,knee,ankle}`, for the knee flexion figure", shows="{name: (3,)}"),
    Arg("leg_length", "number", "leg length, mesh units (default measured from the feet and root)", positive=True,
        code="walk_bad_gait"),
    Arg("crouch", "number", "how far the pelvis sinks, mesh units (default 0)", minimum=0, code="walk_bad_gait"),
    Arg("swing_knee", "number", "with `joints`: the knee flexion (degrees) the first swing aims at: the lift is lowered "
        "where the knee bends more, raised where it bends much less and the strain allows (rig.humanoid stores 37; a "
        "request's `lift` drops the stored one)", minimum=0, maximum=180, code="walk_bad_gait"),
    BOUNDS,
)
#: Numbers a plugin motion (``motion``) may take besides the walk's, checked the same way.
MOTION_ARGS = (
    Arg("hops", "int", "number of hops", minimum=1, maximum=10_000, code="walk_bad_steps"),
    Arg("rate", "number", "hops per second", positive=True, code="walk_bad_cadence"),
    Arg("hop_length", "number", "length of a hop, mesh units", positive=True, code="walk_bad_gait"),
    Arg("hang", "number", "height of a hop's flight, leg lengths", minimum=0, code="walk_bad_gait"),
    Arg("air", "number", "the part of a hop in the air", code="walk_bad_stance"),
)

FPS = Arg("fps", "number", "frames per second", default=24.0, positive=True, maximum=1000, code="animation_bad_timing")
JOBS = (
    Command("animate", "Deform a sequence of frames as a job: one of `frames`, `weights` or `tracks`.", (
        MESH, Arg("frames", "list", "a transform map per frame", shows="[{handle: (4,4)}]"),
        Arg("weights", "list", "a pose blend per frame", shows="[{pose: t}]"),
        Arg("tracks", "list", "constraints moved along paths (`start`/`end` in seconds)",
            shows="[{handle, vertex, path: {points (k,3), kind?, ease?}, start?, end?}]"),
        Arg("duration", "number", "seconds, with `tracks` (default the last track's end)", positive=True),
        Arg("mode", "str", "with `tracks`: drag search through the example poses, or the handle following its "
            "path rigidly", default="pose", choices=("pose", "direct")),
        ENERGY, BOUNDS, FPS, REFINE, VOLUME)),
    Command("batch", "Run a batch job file (scenes x walk variations x outputs, `docs/batch.md`) on Dask.", (
        Arg("path", "str", "the job file, inside the workspace", default=REQUIRED),
        Arg("out", "str", "the output folder, inside the workspace (default the file's)"),
        Arg("scheduler", "str", "a Dask scheduler's address (default a local cluster)"),
        Arg("workers", "int", "local workers", positive=True, maximum=256))),
    Command("walk", "A walk cycle as a job; what the request leaves out comes from the mesh's stored walk "
            "settings, then the walk's defaults.", (MESH,) + WALK_ARGS + (REFINE, VOLUME)),
    Command("render", "Render a mesh, a pose blend, a finished job's frames or a scene file's mesh to "
            "images and video, as a job.", (
        Arg("mesh", "str", "the mesh (with `scene`: the scene's mesh of that name, default its first)"),
        Arg("scene", "str", "a scene file rendered on its own (the engine's meshes are untouched)"),
        Arg("job", "str", "a finished animate/walk/motion job of the mesh: every frame, on the mesh it animated "
            "(also once that mesh is replaced)"),
        Arg("weights", "map", "a pose blend to render", shows="{pose: t}"),
        Arg("outputs", "map", "workspace paths ending in `.png`, a folder, `.mp4`, `.png`", default=REQUIRED,
            shows="{png?, png_sequence?, mp4?, contact_sheet?}"),
        Arg("handles", "bool", "shade the handles by rigidity", default=True, flag="--no-handles"),
        Arg("camera", "str", "the view", choices=("front", "side", "three-quarter", "top"), code="render_bad_spec"),
        Arg("size", "array", "image width and height, pixels, 16..4096 (default 640x480)", shape=(2,),
            code="render_bad_spec"),
        Arg("fps", "number", "video frame rate (default the job's, else 24)", positive=True, code="render_bad_spec"),
        Arg("follow", "bool", "the camera follows the mesh"),
        Arg("turntable", "bool", "the camera orbits once over the frames"),
        REFINE, VOLUME), open=True),
    Command("export", "Write a finished animate/walk/motion job's frames to USD, PC2, glTF or OBJ/PLY "
            "sequences (or a plugin's format).", (
        Arg("job", "str", "a finished animate, walk or motion job", default=REQUIRED),
        Arg("path", "str", "the output, inside the workspace; its extension picks the writer", default=REQUIRED),
        Arg("format", "str", "usd, usda, usdc, pc2, glb, gltf, obj, ply or a plugin's: used and appended"),
        Arg("start_frame", "int", "number of the first frame (every format; default 1)", minimum=-(1 << 24),
            maximum=1 << 24),
        Arg("loop", "bool", "glTF: the clip plays back into its first frame (in-place cycles)"))),
    Command("job.status", "A job's state and progress.", (JOB,)),
    Command("job.result", "A finished job's result.", (
        JOB, Arg("vertices", "bool", "include the frames' positions", default=True))),
    Command("job.cancel", "Stop a job (a queued one at once, a running one within about a second).", (JOB,)),
    Command("job.list", "Every job's status."),
)

MOTION_CLIPS = (
    Command("motion.retarget", "Play a clip file's motion on a mesh rigged by `rig.humanoid`, as a job like `walk`.", (
        Arg("mesh", "str", "a mesh with `rig.humanoid`'s handles", default=REQUIRED),
        Arg("clip", "str", "a `.bvh`, `.glb`, `.gltf` or `.vrm` file in the workspace", default=REQUIRED),
        Arg("take", "str", "the glTF animation to play (default the file's first)"),
        Arg("map", "map", "clip joints given to rig joints, overriding the name conventions",
            shows="{clip joint: rig joint}"),
        Arg("in_place", "bool", "remove the root's travel across the ground", default=False),
        FPS, Arg("start", "number", "first second of the take (default 0)", minimum=0),
        Arg("end", "number", "last second of the take (default its end)", positive=True),
        REFINE, Arg("volume", "bool", "keep the enclosed volume (an open mesh's holes capped), each frame "
                    "corrected after the motion is solved; default true unless the mesh's `settings.deform` "
                    "says otherwise"))),
)

REVIEWS = (
    Command("job.note", "Add a note to a job and/or set its review status (at least one of the two).", (
        JOB, Arg("text", "str", "a note, 1 to 4 096 characters, appended"),
        Arg("status", "str", "the review status (`none` clears it)", choices=("approved", "needs_work", "none")))),
    Command("job.reviews", "Every review record, oldest first, including those of jobs no longer known."),
)

#: Sections of ``docs/protocol.md`` and their commands, in the order the file lists them.
SECTIONS = {"Engine": ENGINE, "Meshes": MESHES, "Handles": HANDLES, "Deformation": DEFORMATION, "Poses": POSES,
            "Jobs": JOBS, "Motion clips": MOTION_CLIPS, "Reviews": REVIEWS, "Scenes": SCENES}
#: Every built-in command by name.
COMMANDS = {c.name: c for section in SECTIONS.values() for c in section}


#: The lines of ``docs/protocol.md`` between which :func:`tables` goes.
BEGIN, END = "<!-- generated: do not edit by hand -->", "<!-- end of generated tables -->"


def tables():
    """The generated argument tables of ``docs/protocol.md``, one sub-section per section."""
    return "\n".join(f"### {title}: arguments\n\n{markdown(commands)}" for title, commands in SECTIONS.items())


def with_tables(document):
    """``document`` (the text of ``docs/protocol.md``) with :func:`tables` between its markers."""
    before, rest = document.split(BEGIN, 1)
    return f"{before}{BEGIN}\n\n{tables()}\n{END}{rest.split(END, 1)[1]}"

