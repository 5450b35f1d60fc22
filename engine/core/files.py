"""Files the library reads and writes: paths kept inside a root, and atomic writes.

A :class:`Workspace` is the one directory every user-given path must resolve inside (the
engine's ``--workspace``, a batch job's folder). Its writers (:meth:`Workspace.write`,
:meth:`Workspace.publish`) check the path and then reach the file through directory
descriptors, one folder at a time from the root and never following a symlink, so a folder
swapped for a link to somewhere else after the check cannot redirect the write: it fails
with ``path_outside_workspace`` instead. Files appear whole (a temporary name, then a rename).
Writers that can only take a path (USD, glTF, ffmpeg) write into :func:`staging` first.
:func:`atomic_write` replaces a file all at once outside any workspace (the engine's state).
"""

import json
import os
import secrets
import shutil
import tempfile
from contextlib import contextmanager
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

    def write(self, path, data, mode=0o644):
        """Write ``data`` (bytes or str) to ``path`` in the workspace, whole and without following links.

        Missing folders are created. Returns the absolute path written.

        Raises
        ------
        SecurityError
            ``path_outside_workspace`` if the path leaves the workspace, now or while it is written.
        """
        return self._place(path, lambda out: out.write(data.encode() if isinstance(data, str) else data), mode)

    def write_json(self, path, data):
        """Write ``data`` as indented JSON (ending in a newline) to ``path``; see :meth:`write`."""
        return self.write(path, json.dumps(data, indent=1) + "\n")

    def publish(self, staged, path, mode=0o644):
        """Copy the finished file ``staged`` (outside the workspace, e.g. in :func:`staging`) to
        ``path`` in the workspace; see :meth:`write`."""
        with open(staged, "rb") as source:
            return self._place(path, lambda out: shutil.copyfileobj(source, out, 1 << 20), mode)

    def publish_folder(self, staged, path, mode=0o644):
        """Replace the folder ``path`` in the workspace by a copy of the files in the folder
        ``staged`` (a frame sequence); the old folder goes only once the new one is complete."""
        target = self._checked(path)
        folder = self._open_folder(target.parent)
        try:
            tmp = _temporary_name(target.name)
            os.mkdir(tmp, 0o755, dir_fd=folder)
            inner = os.open(tmp, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=folder)
            try:
                for file in sorted(Path(staged).iterdir()):
                    with open(file, "rb") as source:
                        _fill_new(inner, file.name, lambda out: shutil.copyfileobj(source, out, 1 << 20), mode)
            finally:
                os.close(inner)
            try:
                shutil.rmtree(target.name, dir_fd=folder)  # descriptor-based: never follows a link
            except NotADirectoryError:
                os.unlink(target.name, dir_fd=folder)
            except FileNotFoundError:
                pass
            os.rename(tmp, target.name, src_dir_fd=folder, dst_dir_fd=folder)
        finally:
            os.close(folder)
        return target

    def _checked(self, path):
        target = self.resolve(path)
        if target == self.root:
            raise SecurityError("cannot write over the workspace folder itself", code="bad_argument")
        return target

    def _place(self, path, fill, mode):
        """Check ``path``, open its folder by descriptors, ``fill(file)`` a temporary there and rename it."""
        target = self._checked(path)
        folder = self._open_folder(target.parent)
        try:
            _replace(folder, target.name, fill, mode)
        finally:
            os.close(folder)
        return target

    def _open_folder(self, folder):
        """A descriptor of ``folder`` (inside the root), opened one name at a time without following
        links; missing folders are created."""
        fd = os.open(self.root, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        try:
            for name in folder.relative_to(self.root).parts:
                try:
                    os.mkdir(name, 0o755, dir_fd=fd)
                except FileExistsError:
                    pass
                try:
                    inner = os.open(name, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=fd)
                except OSError as exc:  # ELOOP or ENOTDIR: a symlink (or a file) where a folder was
                    raise SecurityError(f"'{folder.relative_to(self.root)}' is no longer a folder inside the "
                                        f"workspace ('{name}' became a link or a file); nothing was written") from exc
                os.close(fd)
                fd = inner
        except BaseException:
            os.close(fd)
            raise
        return fd


def _temporary_name(name):
    return f".{name[:200]}.{secrets.token_hex(8)}.tmp"


def _replace(folder, name, fill, mode):
    """Replace the file ``name`` in the folder descriptor ``folder`` by a new one that
    ``fill(file)`` writes: a temporary of its own there, then a rename, so readers see the old
    or the new content and concurrent writers never mix theirs."""
    tmp = _temporary_name(name)
    _fill_new(folder, tmp, fill, mode)
    try:
        os.replace(tmp, name, src_dir_fd=folder, dst_dir_fd=folder)
    except BaseException:
        os.unlink(tmp, dir_fd=folder)
        raise


def _fill_new(folder, name, fill, mode):
    """Create the file ``name`` (it must not exist; links are not followed) in the folder descriptor
    ``folder`` and ``fill(file)`` it; removed again if that fails."""
    fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, mode, dir_fd=folder)
    try:
        with os.fdopen(fd, "wb") as out:
            fill(out)
    except BaseException:
        os.unlink(name, dir_fd=folder)
        raise


@contextmanager
def staging():
    """A private temporary folder for writers that need a file path; removed afterwards."""
    folder = tempfile.mkdtemp(prefix="rigless-out-")
    try:
        yield Path(folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def atomic_write(path, data, durable=False):
    """Replace ``path`` by ``data`` (bytes or str) via a temporary file of its own and a rename,
    so readers see the old or the new content and concurrent writers never mix theirs.

    With ``durable`` the file and its directory are fsynced, so the new content survives a
    power cut once this returns (the engine's journal and snapshots need that).
    """
    path = Path(path)

    def fill(out):
        out.write(data.encode() if isinstance(data, str) else data)
        if durable:
            out.flush()
            os.fsync(out.fileno())

    folder = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        _replace(folder, path.name, fill, 0o666)
        if durable:
            os.fsync(folder)
    finally:
        os.close(folder)

