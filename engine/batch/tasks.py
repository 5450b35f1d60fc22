"""One batch task, as a Dask worker runs it: load the scene, walk, export and render.

The scene is read with :func:`engine.core.export.scenefile.read_scene` (or built: the generated
biped), so a worker needs the library only, never the engine's server.
"""

import json
import os
import socket
import time
from functools import lru_cache
from pathlib import Path

from engine.core.rigging.characters import biped
from engine.core.deformation.deformer import Deformer
from engine.core.export import export
from engine.core.files import Workspace, staging
from engine.core.motion.gait import walk
from engine.core.poses.library import PoseLibrary
from engine.core.export.scenefile import SceneMesh, read_scene
from engine.errors import RiglessError, SceneError
from engine.batch.jobfile import BIPED, RESULT, SEQUENCES


def run_task(task):
    """Load ``task``'s scene, walk it, write its outputs; returns the task's record.

    Outputs are written in a private folder, then put in place whole through the task's anchor
    (never following a link swapped in on the way), and ``result.json`` is written last, so an
    interrupted task is never mistaken for a finished one.

    Raises
    ------
    RiglessError
        Any coded error of the scene, walk, export or render (the caller records it).
    """
    start = time.perf_counter()
    mesh, deformer, library = _walker(task.run, json.dumps(task.scene, sort_keys=True))
    loaded = time.perf_counter()
    options = dict(task.walk)
    if options.get("mode") == "pose" or options.get("hold"):
        options["library"] = library
    anim = walk(deformer, task.scene["left_foot"], task.scene["right_foot"], **options)
    walked = time.perf_counter()
    directory, place = Path(task.directory), Workspace(task.anchor)
    seconds = {"load": loaded - start, "walk": walked - loaded, "export": 0.0, "render": 0.0}
    outputs = []
    for fmt in task.outputs:
        clock = time.perf_counter()
        with staging() as folder:
            staged = folder / f"walk.{fmt}"  # a folder of frame files for OBJ/PLY sequences
            if fmt == "mp4":
                render_video(staged, mesh.faces, anim.vertices, anim.fps, task.render, task.label)
                seconds["render"] += time.perf_counter() - clock
            else:
                if fmt in SEQUENCES:
                    staged.mkdir()
                export(staged / f"walk.{fmt}" if fmt in SEQUENCES else staged, mesh.faces, anim.vertices,
                       anim.fps, uv=mesh.uv, name=mesh.name, start_frame=task.start_frame)
                seconds["export"] += time.perf_counter() - clock
            publish = place.publish_folder if staged.is_dir() else place.publish
            outputs.append(str(publish(staged, directory / staged.name)))
    seconds["total"] = time.perf_counter() - start
    record = {**base_record(task), "status": "done", "outputs": outputs, "frames": int(anim.frames),
              "fps": float(anim.fps), **anim.facts(),
              "quality": {"refine": task.walk.get("refine", 0), "volume": task.walk.get("volume", False)},
              "seconds": seconds,
              "worker": f"{socket.gethostname()}:{os.getpid()}", "error": None}
    place.write_json(directory / RESULT, record)
    return record


def render_video(path, faces, frames_vertices, fps, options, name=None):
    """Render ``frames_vertices (N,n,3)`` (metres) with ``faces (m,3)`` to the MP4 ``path``.

    ``options`` are :mod:`engine.render.review` spec keys (``size``, ``camera``, ...); the camera
    follows the walk and ``name`` is burnt in unless ``options`` say otherwise.

    Raises
    ------
    RiglessError
        The renderer's ``render_*`` codes.
    """
    from engine.render import render_job  # Open3D's worker only when a video is asked for

    spec = {"follow": True, "scene_name": name, "fps": fps, **options,
            "faces": faces, "vertices": frames_vertices, "outputs": {"mp4": str(path)}}
    return render_job({k: v for k, v in spec.items() if v is not None})


def base_record(task):
    """The fields every record of ``task`` has, whatever its outcome."""
    return {"scene": task.scene["name"], "key": task.key, "variation": task.variation,
            "directory": task.directory, "fingerprint": task.fingerprint}


@lru_cache(maxsize=4)
def _walker(run, scene_json):
    """``(Mesh, Deformer, PoseLibrary)`` of a scene entry, built once per worker and run."""
    scene = json.loads(scene_json)
    found = _scene_mesh(scene)
    by_name = {h.name: h for h in found.handles}
    names = scene.get("handles") or list(by_name)
    missing = sorted(set(names) - set(by_name))
    if missing:
        raise RiglessError(f"scene '{scene['name']}': mesh '{found.name}' has no handles {missing}; "
                           f"it has {sorted(by_name)}", code="unknown_handle")
    deformer = Deformer(found.mesh, [by_name[h] for h in names], pin_unconstrained=found.pin_unconstrained)
    return found.mesh, deformer, found.library()


def _scene_mesh(scene):
    """The :class:`~engine.core.export.scenefile.SceneMesh` a scene entry walks."""
    if scene["scene"] == BIPED:
        c = biped()
        return SceneMesh("biped", c.mesh, handles=c.handles,
                         poses=PoseLibrary.from_steps(c.poses, {h.name: h.center_in(c.mesh.vertices)
                                                                for h in c.handles}).to_dict())
    meshes = read_scene(scene["scene"], Workspace(scene["workspace"]))
    if not meshes:
        raise SceneError(f"scene '{scene['scene']}' has no meshes")
    names = [m.name for m in meshes]
    name = scene.get("mesh", names[0])
    if name not in names:
        raise RiglessError(f"scene '{scene['scene']}' has no mesh '{name}'; it has {names}", code="unknown_mesh")
    return meshes[names.index(name)]
