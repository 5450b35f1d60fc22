"""Motion clip files for Retarget: their takes, and the path the engine is sent (no bpy).

``motion.retarget`` reads a clip inside the engine's workspace: a BVH (one take, named after
the file) or a glTF/VRM animation (takes by name). The bridge only lists the take names, from
the file's header, so the panel can offer them.
"""

import json
import os
import struct

#: File endings ``motion.retarget`` reads.
KINDS = (".bvh", ".glb", ".gltf", ".vrm")


def takes(path):
    """Names of the takes in clip file ``path`` (``[]`` for a file that is missing or not a clip)."""
    kind = os.path.splitext(path)[1].lower()
    if kind not in KINDS or not os.path.isfile(path):
        return []
    if kind == ".bvh":
        return [os.path.splitext(os.path.basename(path))[0]]
    try:
        document = _gltf_json(path, kind)
    except (OSError, ValueError, struct.error):
        return []
    return [a["name"] for a in document.get("animations", []) if a.get("name")]


def _gltf_json(path, kind):
    """The JSON document of a ``.gltf``, or the JSON chunk of a binary ``.glb``/``.vrm``."""
    with open(path, "rb") as f:
        if kind == ".gltf":
            return json.loads(f.read().decode("utf-8"))
        magic, _, _ = struct.unpack("<4sII", f.read(12))
        length, chunk = struct.unpack("<I4s", f.read(8))
        if magic != b"glTF" or chunk != b"JSON":
            raise ValueError(f"{path} is not a binary glTF")
        return json.loads(f.read(length).decode("utf-8"))


def engine_path(path, workspace=""):
    """The clip's path for the engine: relative to ``workspace`` when it lies inside, else absolute.

    Raises
    ------
    ValueError
        Not a clip file the engine reads, or a file outside a known ``workspace``.
    """
    path = os.path.abspath(path)
    if os.path.splitext(path)[1].lower() not in KINDS:
        raise ValueError(f"'{os.path.basename(path)}' is not a motion clip: pick a {', '.join(KINDS)} file")
    if not workspace:
        return path  # the engine refuses it (path_outside_workspace) unless it lies in its workspace
    root = os.path.abspath(workspace)
    if os.path.commonpath([root, path]) != root:
        raise ValueError(f"the clip {path} is outside the engine's workspace {root}: the engine reads clips "
                         "from its workspace only; copy it there")
    return os.path.relpath(path, root).replace(os.sep, "/")
