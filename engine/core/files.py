"""Files the library reads and writes: paths kept inside a root, and atomic writes.

A :class:`Workspace` is the one directory every user-given path must resolve inside (the
engine's ``--workspace``, a batch job's folder); :func:`atomic_write` replaces a file
all at once, so readers and crash recovery never see half of it.
"""

import json
import os
from pathlib import Path

from engine.errors import SecurityError

#: Longest path and longest single name a user may give, bytes (Linux's PATH_MAX and NAME_MAX).
MAX_PATH, MAX_NAME = 4096, 255


class Workspace:
    """The directory every user-given path resolves inside.

    Parameters
    ----------
    root : str or os.PathLike
        Resolved (symlinks followed) once at construction.

    Examples
    --------
    >>> Workspace("/tmp").resolve("a/b.obj")            # doctest: +SKIP
    PosixPath('/tmp/a/b.obj')
    """

    def __init__(self, root):
        self.root = Path(root).resolve()

    def resolve(self, path):
        """``path`` (relative to the root, or absolute) as an absolute path inside the root.

        Symlinks are followed before the check, so a link pointing out is refused too.

        Raises
        ------
        SecurityError
            ``path_outside_workspace``; ``bad_argument`` for an empty or over-long path, one with
            NUL bytes, or one that cannot be resolved (a symlink loop).
        """
        if not isinstance(path, (str, os.PathLike)) or not str(path):
            raise SecurityError("a path must be a non-empty string", code="bad_argument")
        if "\x00" in str(path):
            raise SecurityError("a path must not contain NUL bytes", code="bad_argument")
        if len(os.fsencode(path)) > MAX_PATH or any(len(os.fsencode(p)) > MAX_NAME for p in Path(path).parts):
            raise SecurityError(f"a path may have {MAX_PATH} bytes and {MAX_NAME} per name, "
                                f"got {len(os.fsencode(path))}", code="bad_argument")
        try:
            resolved = (self.root / path).resolve()
        except (OSError, RuntimeError) as exc:  # a symlink loop, a name the file system refuses
            raise SecurityError(f"'{str(path):.80}' cannot be resolved: {exc}", code="bad_argument") from exc
        if resolved != self.root and self.root not in resolved.parents:
            raise SecurityError(f"'{path}' is outside the workspace {self.root}; "
                                "paths must stay inside it (see --workspace)")
        return resolved

    def relative(self, path):
        """``path`` (inside the root) relative to the root, as a POSIX string."""
        return Path(path).resolve().relative_to(self.root).as_posix()


def atomic_write(path, data, durable=False):
    """Replace ``path`` by ``data`` (bytes or str) via a temporary file and a rename.

    With ``durable`` the file and its directory are fsynced, so the new content survives a
    power cut once this returns (the engine's journal and snapshots need that).
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
        if durable:
            f.flush()
            os.fsync(f.fileno())
    os.replace(tmp, path)
    if durable:
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_json(path, data):
    """Write ``data`` as indented JSON (ending in a newline) atomically to ``path``."""
    atomic_write(path, json.dumps(data, indent=1) + "\n")
