"""Scene files: meshes (by file reference or inline), their handles, poses and settings.

The format is documented in ``docs/scenes.md``. :func:`write_scene` writes JSON (floats as
their shortest round-trip repr, so write -> read is exact); :func:`read_scene` reads
``.json`` or ``.toml`` into :class:`SceneMesh` objects, checking everything, so callers
(the engine's ``scene.load``, batch workers) get ready meshes, handles and pose libraries.
Paths inside a scene are relative to the scene file and must stay inside the workspace.
"""

import json
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from engine.core import checks
from engine.core.rigging.handles import Handle
from engine.core.geometry.mesh import Mesh
from engine.core.poses.library import PoseLibrary
from engine.core.rigging.selection import select
from engine.errors import RiglessError, SceneError

FORMAT = 1
#: Deepest nesting of lists and tables a scene file may have (a scene needs about 8).
MAX_NESTING = 64
#: Per-mesh settings a scene may carry, as plain maps: ``deform`` (quality options of
#: :meth:`engine.core.deformation.deformer.Deformer.deform`), ``walk`` (arguments of
#: :func:`engine.core.motion.gait.walk`, feet and route included) and ``rig`` (what
#: ``rig.humanoid`` found besides: ``still_arms``, the sides whose arm hangs fused).
SETTINGS = ("deform", "walk", "rig")


@dataclass
class SceneMesh:
    """One mesh of a scene with everything attached to it.

    ``source`` is the absolute path of the mesh file (None for inline geometry), read in the
    scene's ``pose`` (``bind``, the default, or ``node``; kept in ``mesh.skin.pose``); ``handles`` the
    :class:`~engine.core.rigging.handles.Handle` list in scene order; ``rules`` maps a handle name to
    the selection rule it was made from (kept so scenes stay editable); ``poses`` is the pose
    library as :meth:`~engine.core.poses.library.PoseLibrary.to_dict` data; ``settings`` holds the
    keys of :data:`SETTINGS`, each a plain map.
    """

    name: str
    mesh: Mesh
    source: Path = None
    handles: list = field(default_factory=list)
    rules: dict = field(default_factory=dict)
    poses: dict = None
    pin_unconstrained: bool = False
    settings: dict = field(default_factory=dict)

    def library(self):
        """The :class:`PoseLibrary` of these handles (empty without poses)."""
        centers = {h.name: h.center_in(self.mesh.vertices) for h in self.handles}
        return PoseLibrary.from_dict(self.poses or {}, centers)


def read_scene(path, workspace):
    """The meshes of the scene file ``path`` (``.json`` or ``.toml``), checked.

    Parameters
    ----------
    path : str or os.PathLike
        Resolved inside ``workspace``.
    workspace : engine.core.files.Workspace

    Returns
    -------
    list of SceneMesh

    Raises
    ------
    SceneError
        ``scene_not_found``, ``scene_invalid``; or the mesh, handle, selection or pose error
        a part of the scene raised.
    """
    path = workspace.resolve(path)
    scene = _parse(path)
    try:
        return [_scene_mesh(spec, k, path.parent, workspace) for k, spec in enumerate(scene.get("meshes", []))]
    except RiglessError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise SceneError(f"scene '{path.name}' has a malformed entry: {type(exc).__name__}: {exc}") from exc


def write_scene(path, meshes, workspace):
    """Write ``meshes`` (SceneMesh list) as the JSON scene ``path``; returns the written path."""
    path = workspace.resolve(path)
    if path.suffix.lower() != ".json":
        raise SceneError(f"scene files are written as JSON: use a .json path, not '{path.name}'")
    scene = {"rigless_scene": FORMAT, "meshes": [_entry(m, path.parent) for m in meshes]}
    return workspace.write_json(path, scene)


def _parse(path):
    if not path.is_file():
        raise SceneError(f"no scene file at '{path}'", code="scene_not_found")
    try:
        text = path.read_text()
        scene = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (ValueError, UnicodeDecodeError) as exc:
        raise SceneError(f"cannot parse scene '{path.name}': {exc}") from exc
    except RecursionError:  # the parsers recurse once per level
        raise SceneError(f"scene '{path.name}' nests lists and tables more than {MAX_NESTING} levels deep") from None
    checks.nesting(scene, f"scene '{path.name}'", MAX_NESTING, SceneError, "scene_invalid")
    if not isinstance(scene, dict) or scene.get("rigless_scene") != FORMAT:
        raise SceneError(f"'{path.name}' is not a rigless scene (needs rigless_scene = {FORMAT})")
    if not isinstance(scene.get("meshes", []), list):
        raise SceneError("'meshes' must be a list")
    return scene


def _scene_mesh(spec, k, scene_dir, workspace):
    if not isinstance(spec, dict) or not isinstance(spec.get("name"), str):
        raise SceneError(f"mesh {k} needs a 'name'")
    name, source = spec["name"], None
    if "path" in spec:
        source = workspace.resolve(Path(scene_dir, spec["path"]))
        mesh = Mesh.load(source, name=name, pose=spec.get("pose", "bind"))
    elif "vertices" in spec and "faces" in spec:
        mesh = Mesh(spec["vertices"], spec["faces"], name=name)
    else:
        raise SceneError(f"mesh '{name}' needs a 'path' or 'vertices' and 'faces'")
    out = SceneMesh(name, mesh, source, pin_unconstrained=bool(spec.get("pin_unconstrained", False)))
    for h in spec.get("handles", []):
        if not isinstance(h, dict) or not isinstance(h.get("name"), str):
            raise SceneError(f"mesh '{name}': every handle needs a 'name'")
        if "select" not in h and "vertices" not in h:
            raise SceneError(f"mesh '{name}': handle '{h['name']}' needs 'vertices' or 'select'")
        data = dict(h)
        if "select" in data:
            out.rules[h["name"]] = data.pop("select")
            data["vertices"] = select(mesh, out.rules[h["name"]])
        handle = Handle.from_dict(data)
        handle.check_against(mesh.n_vertices)
        out.handles.append(handle)
    if "poses" in spec:
        out.poses = spec["poses"]
        out.library()  # raises the pose error now, naming what is wrong
    unknown = sorted(set(spec.get("settings", {})) - set(SETTINGS))
    if not isinstance(spec.get("settings", {}), dict) or unknown:
        raise SceneError(f"mesh '{name}': 'settings' takes maps named {list(SETTINGS)}, got {unknown}")
    out.settings = {k: dict(v) for k, v in spec.get("settings", {}).items()}
    return out


def _entry(scene_mesh, scene_dir):
    m = scene_mesh
    out = {"name": m.name}
    if m.source is not None:
        out["path"] = os.path.relpath(m.source, scene_dir)
        if m.mesh.skin is not None:  # where the file's skinned mesh was placed
            out["pose"] = m.mesh.skin.pose
    else:
        out["vertices"] = m.mesh.vertices.tolist()
        out["faces"] = m.mesh.faces.tolist()
    if m.pin_unconstrained:
        out["pin_unconstrained"] = True
    out["handles"] = [_handle_entry(h, m.rules.get(h.name)) for h in m.handles]
    if m.poses is not None:
        out["poses"] = m.poses
    if m.settings:
        out["settings"] = m.settings
    return out


def _handle_entry(handle, rule):
    """A handle as a scene writes it: the rule it came from (so the scene stays editable), else ids."""
    spec = handle.to_dict()
    if rule is not None:
        spec["select"] = rule
        del spec["vertices"]
        if all(w == 1.0 for w in spec["weights"]):
            del spec["weights"]
    return spec
