"""Motion commands: ``motion.retarget`` plays a BVH or glTF clip on a rigged mesh as a job.

The mesh needs the humanoid handles (``rig.humanoid`` proposes them); its rest joints and axes
come from the walk settings ``rig.humanoid`` stores, or from running the rig again on the mesh
when none are stored. The clip is read, mapped and planned before the job is queued, so a bad
file, take, range or map fails at once with its ``clip_*`` code; the job only deforms.
"""

import numpy as np

from engine.core.rigging.bodyframe import BodyFrame
from engine.core.motion.clips import read_clip
from engine.core.rigging.humanoid import HumanoidRig, rig_humanoid
from engine.core.rigging.joints import SIDES
from engine.core.motion.retarget import JOB_BYTES_PER_COORDINATE, prepare
from engine.server.commands.quality import quality
from engine.server.commands.table import command
from engine.server.filelimits import CheckedReads

#: Rest joints a retarget reads from the stored walk settings.
STORED_JOINTS = ("pelvis", "spine", "neck", "head_top") + tuple(
    f"{side}_{j}" for side in SIDES for j in ("hip", "knee", "ankle", "toe", "shoulder", "elbow", "wrist", "fingertip"))


@command("motion.retarget")
def motion_retarget(ctx, args):
    """Retarget a clip (``clip``: a workspace ``.bvh``, ``.glb``, ``.gltf`` or ``.vrm``) onto ``mesh``:
    :func:`engine.core.motion.retarget.retarget` with ``take``, ``map``, ``in_place``, ``fps``, ``start``,
    ``end``, ``refine`` and ``volume``."""
    entry = ctx.state.entry(args["mesh"])
    path = CheckedReads(ctx.workspace, ctx.limits).resolve(args["clip"])   # a glTF clip's buffers too
    fps, start, end = args["fps"], args["start"], args["end"]
    clip = read_clip(path, take=args["take"])
    duration = (clip.duration if end is None else end) - (0.0 if start is None else start)
    ctx.limits.check_job(int(max(duration, 0.0) * fps) + 2, entry.mesh.n_vertices, JOB_BYTES_PER_COORDINATE)
    deformer = entry.deformer()
    shape = quality(entry.settings, args, job=True, deformer=deformer, volume=True)
    run = prepare(deformer, _rig(entry), clip, in_place=args["in_place"], fps=fps, start=start, end=end,
                  map=args["map"], **shape)

    def work(progress, cancelled):
        result = run(progress, cancelled)
        warning = "; ".join(result.warnings) or None
        if warning:  # said on the job's topic too: the done event carries this message
            progress(1.0, message=warning)
        return {"frames": int(result.frames), "fps": float(result.fps), "vertices": result.vertices,
                "strained": bool(result.strained), "warning": warning, "quality": shape, "take": clip.take,
                "mapping": result.mapping, **result.facts()}

    return {"job": ctx.jobs.submit("retarget", work, entry.mesh, forked=True).id}


def _rig(entry):
    """The mesh's humanoid rig as a retarget reads it: rest joints and axes from the stored walk
    settings (``rig.humanoid``'s), or from the rig run again on the mesh when none are stored."""
    stored = entry.settings.get("walk", {})
    joints = stored.get("joints") or {}
    if not (set(STORED_JOINTS) <= set(joints) and stored.get("up") is not None and stored.get("direction") is not None):
        return rig_humanoid(entry.mesh)
    up = np.asarray(stored["up"], dtype=np.float64)
    front = np.asarray(stored["direction"], dtype=np.float64)
    heights = entry.mesh.vertices @ up
    frame = BodyFrame(up, front, np.cross(up, front), float(heights.min()), float(np.ptp(heights)))
    stored_still = entry.settings.get("rig", {}).get("still_arms") or ()
    still = tuple(side for side in SIDES if isinstance(stored_still, (list, tuple)) and side in stored_still)
    return HumanoidRig(frame, {k: np.asarray(v, dtype=np.float64) for k, v in joints.items()}, {}, [], [], {},
                       still_arms=still)
