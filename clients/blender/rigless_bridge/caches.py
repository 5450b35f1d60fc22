"""Where baked PC2 files live: beside the .blend (``//rigless_cache``), relative, one file per object.

A file not saved yet has no folder of its own, so its caches wait in a temporary folder; saving
the file moves them to ``rigless_cache`` beside it and makes the Mesh Cache paths relative
(``//``), so the .blend and its caches move together. A re-bake of an object overwrites its file
and removes the one an earlier bake left elsewhere.
"""

import os
import shutil
import tempfile

import bpy
from bpy.app.handlers import persistent

#: The cache folder of a saved file, relative to it.
BESIDE = "//rigless_cache"


def waiting_dir():
    """The folder that holds the caches of a file not saved yet."""
    return os.path.join(tempfile.gettempdir(), f"rigless_cache-{os.getpid()}")


def cache_dir(settings):
    """Absolute folder for a new bake: the scene's Cache folder, else beside the .blend, else waiting."""
    if settings.cache_dir:
        return bpy.path.abspath(settings.cache_dir)
    return bpy.path.abspath(BESIDE) if bpy.data.filepath else waiting_dir()


def file_path(obj, folder):
    """``folder/<object>.pc2``: the one cache file of ``obj`` in ``folder``."""
    return os.path.join(folder, f"{bpy.path.clean_name(obj.name)}.pc2")


def replace(old, new):
    """After ``new`` is written: remove the file ``old`` of the bake it replaces, if it is another."""
    if old and os.path.abspath(old) != os.path.abspath(new) and os.path.isfile(old) and old.endswith(".pc2"):
        os.remove(old)


def _modifiers():
    from .results import BAKE_MODIFIER

    for obj in bpy.data.objects:
        modifier = obj.modifiers.get(BAKE_MODIFIER) if obj.type == "MESH" else None
        if modifier is not None and modifier.filepath and not modifier.filepath.startswith("//"):
            yield modifier


@persistent
def before_save(*args):
    """Move the waiting caches beside the file being saved and make every bake's path relative to it."""
    path = next((a for a in args if isinstance(a, str) and a), bpy.data.filepath)
    if not path:
        return
    folder = os.path.dirname(os.path.abspath(path))
    waiting = os.path.abspath(waiting_dir())
    for modifier in _modifiers():
        current = os.path.abspath(modifier.filepath)
        if os.path.dirname(current) == waiting and os.path.isfile(current):
            beside = os.path.join(folder, BESIDE[2:])
            os.makedirs(beside, exist_ok=True)
            moved = os.path.join(beside, os.path.basename(current))
            shutil.move(current, moved)
            current = moved
        try:
            modifier.filepath = "//" + os.path.relpath(current, folder).replace(os.sep, "/")
        except ValueError:  # another drive (Windows): stays absolute
            pass


def register():
    bpy.app.handlers.save_pre.append(before_save)


def unregister():
    bpy.app.handlers.save_pre.remove(before_save)


CLASSES = ()
