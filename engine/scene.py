"""Scene files: meshes (by file reference or inline), their handles and poses, as JSON or TOML.

The format is documented in ``docs/scenes.md``. Saving writes JSON (floats as their shortest
round-trip repr, so save -> load is exact); loading reads ``.json`` or ``.toml``. Paths inside a
scene are relative to the scene file and must stay inside the workspace.
"""

import json
import os
import tomllib
from pathlib import Path

from engine.errors import RiglessError
from engine.mesh import Mesh
from engine.protocol import Args
from engine.state import State, mesh_op

FORMAT = 1


class SceneError(RiglessError):
    """A scene file that cannot be read or used."""

    code = "scene_invalid"


def save(state, path, workspace, names=None):
    """Write the named meshes (default all) of ``state`` to the JSON scene ``path``.

    Returns the written path (inside ``workspace``, a :class:`engine.security.Workspace`).
    """
    path = workspace.resolve(path)
    if path.suffix.lower() != ".json":
        raise SceneError(f"scene files are written as JSON: use a .json path, not '{path.name}'")
    scene = {"rigless_scene": FORMAT, "meshes": [_mesh_entry(state, n, path.parent, workspace)
                                                 for n in names or list(state.meshes)]}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(scene, indent=1) + "\n")
    os.replace(tmp, path)
    return path


def load(state, path, workspace, select):
    """Add the scene's meshes to ``state`` (replacing same-named ones); returns their names.

    The whole scene is first built in a scratch state, so a bad scene changes nothing.
    ``select(mesh, args)`` evaluates a handle's selection rule (see ``handle.select``).
    """
    path = workspace.resolve(path)
    scene = _read(path)
    ops = []
    scratch = State()
    try:
        for k, spec in enumerate(scene.get("meshes", [])):
            for op in _mesh_ops(spec, k, path.parent, workspace, select):
                scratch.commit(op)
                ops.append(op)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise SceneError(f"scene '{path.name}' has a malformed entry: {type(exc).__name__}: {exc}") from exc
    for op in ops:
        state.commit(op)
    return [op["mesh"] for op in ops if op["op"] == "mesh.put"]


def _read(path):
    if not path.is_file():
        raise SceneError(f"no scene file at '{path}'", code="scene_not_found")
    try:
        if path.suffix.lower() == ".toml":
            scene = tomllib.loads(path.read_text())
        else:
            scene = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise SceneError(f"cannot parse scene '{path.name}': {exc}") from exc
    if not isinstance(scene, dict) or scene.get("rigless_scene") != FORMAT:
        raise SceneError(f"'{path.name}' is not a rigless scene (needs rigless_scene = {FORMAT})")
    if not isinstance(scene.get("meshes", []), list):
        raise SceneError("'meshes' must be a list")
    return scene


def _mesh_entry(state, name, scene_dir, workspace):
    entry = state.entry(name)
    out = {"name": name}
    if entry.source is not None:
        out["path"] = os.path.relpath(workspace.root / entry.source, scene_dir)
    else:
        out["vertices"] = entry.mesh.vertices.tolist()
        out["faces"] = entry.mesh.faces.tolist()
    if entry.pin_unconstrained:
        out["pin_unconstrained"] = True
    out["handles"] = [_handle_entry(entry.handle_spec(h)) for h in entry.handles]
    if entry.poses is not None:
        out["poses"] = entry.poses.to_dict()
    return out


def _handle_entry(spec):
    """A handle as a scene writes it: the rule it came from (so the scene stays editable), else ids."""
    if "select" in spec:
        del spec["vertices"]
        if all(w == 1.0 for w in spec["weights"]):
            del spec["weights"]
    return spec


def _mesh_ops(spec, k, scene_dir, workspace, select):
    if not isinstance(spec, dict) or not isinstance(spec.get("name"), str):
        raise SceneError(f"mesh {k} needs a 'name'")
    name, source = spec["name"], None
    if "path" in spec:
        file = workspace.resolve(Path(scene_dir, spec["path"]))
        mesh, source = Mesh.load(file, name=name), workspace.relative(file)
    elif "vertices" in spec and "faces" in spec:
        mesh = Mesh(spec["vertices"], spec["faces"], name=name)
    else:
        raise SceneError(f"mesh '{name}' needs a 'path' or 'vertices' and 'faces'")
    yield mesh_op(name, mesh, source, bool(spec.get("pin_unconstrained", False)))
    for h in spec.get("handles", []):
        if not isinstance(h, dict) or not isinstance(h.get("name"), str):
            raise SceneError(f"mesh '{name}': every handle needs a 'name'")
        handle = dict(h)
        if "select" not in handle and "vertices" not in handle:
            raise SceneError(f"mesh '{name}': handle '{h['name']}' needs 'vertices' or 'select'")
        if "select" in handle:
            handle["vertices"] = select(mesh, Args(handle["select"])).tolist()
        yield {"op": "handle.put", "mesh": name, "handle": handle}
    if "poses" in spec:
        yield {"op": "poses.put", "mesh": name, "library": spec["poses"]}
