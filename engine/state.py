"""The engine's state: meshes with their handles, pose libraries and lazily built deformers.

Every change goes through :meth:`State.commit` as a plain-data *op* (``mesh.put``,
``mesh.delete``, ``handle.put``, ``handle.delete``, ``poses.put``). With a state directory the
op is appended to a CRC-framed journal and fsynced before ``commit`` returns, so a change the
engine acknowledged survives ``kill -9``; every :data:`SNAPSHOT_EVERY` ops the whole state is
written to ``snapshot`` atomically and the journal restarts. A truncated or corrupt journal
tail is never replayed: it is moved aside and reported in :attr:`State.recovery`.
"""

import logging
import os
import struct
import time
import zlib
from pathlib import Path

from clients.python.codec import decode_arrays, pack, unpack
from engine.deformer import Deformer
from engine.poses import PoseLibrary
from engine.errors import HandleError, RiglessError
from engine.handles import Handle
from engine.mesh import Mesh

log = logging.getLogger(__name__)

#: Ops between snapshots.
SNAPSHOT_EVERY = 200
_HEADER = struct.Struct("<II")  # payload length, CRC32 of the payload
_SNAPSHOT_MAGIC = b"RIGLESS-SNAPSHOT-1\n"


class StateError(RiglessError):
    """The state directory cannot be read or written (``state_*`` codes)."""

    code = "state_corrupt"


class MeshEntry:
    """One mesh and everything attached to it.

    Attributes
    ----------
    mesh : engine.mesh.Mesh
    handles : dict of str to engine.handles.Handle, in creation order
    poses : engine.poses.PoseLibrary or None
    source : str or None
        Workspace-relative file the mesh was loaded from (``None`` for uploads).
    last : (n,3) float64 array or None
        The most recent deformed positions.
    weights : dict or None
        The pose weights of the last ``drag``, where the next one starts.
    search : tuple or None
        ``(library, DragSearch)`` cached until the library object changes.
    """

    def __init__(self, mesh, source=None, pin_unconstrained=False):
        self.mesh = mesh
        self.source = source
        self.pin_unconstrained = pin_unconstrained
        self.handles = {}
        self.rules = {}  # handle name -> the selection rule it was made from, kept for scenes
        self.poses = None
        self.last = None
        self.weights = None
        self.search = None
        self._deformer = None
        self._geodesics = None

    def handle_spec(self, name):
        """Plain data of handle ``name``: ids, weights, centre, and its selection rule if any."""
        spec = self.handles[name].to_dict()
        if name in self.rules:
            spec["select"] = self.rules[name]
        return spec

    def geodesics(self):
        """The geodesic distance solver for rigidity brushes, built on first use."""
        if self._geodesics is None:
            from engine.brush import Geodesics

            self._geodesics = Geodesics(self.mesh)
        return self._geodesics

    @property
    def centers(self):
        """Rest rotation centre ``(3,)`` of each handle."""
        return {name: h.center_in(self.mesh.vertices) for name, h in self.handles.items()}

    def deformer(self):
        """The deformer for the current handle layout, built on first use after a change."""
        if not self.handles:
            raise HandleError(f"mesh '{self.mesh.name}' has no handles: add one with handle.set",
                              code="no_handles")
        if self._deformer is None:
            self._deformer = Deformer(self.mesh, list(self.handles.values()),
                                      pin_unconstrained=self.pin_unconstrained)
        return self._deformer

    def library(self):
        """The pose library, created (empty) on first use."""
        if self.poses is None:
            self.poses = PoseLibrary(self.centers)
        return self.poses

    def layout_changed(self):
        self._deformer = None
        self.last = self.weights = self.search = None
        if self.poses is not None:
            self.poses = type(self.poses).from_dict(self.poses.to_dict(), self.centers)


class State:
    """All meshes, plus the optional journal that makes changes durable.

    Parameters
    ----------
    directory : str or os.PathLike, optional
        Where ``journal`` and ``snapshot`` live; ``None`` keeps state in memory only.
    """

    def __init__(self, directory=None):
        self.meshes = {}
        self.recovery = {"snapshot_ops": 0, "journal_ops": 0, "corrupt_tail": None}
        self._dir = None if directory is None else Path(directory)
        self._seq = 0
        self._since_snapshot = 0
        self._journal = None
        if self._dir is not None:
            self._dir.mkdir(parents=True, exist_ok=True)
            self._recover()
            self._journal = open(self._dir / "journal", "ab")

    def entry(self, name):
        """The :class:`MeshEntry` called ``name`` or ``unknown_mesh``."""
        entry = self.meshes.get(name)
        if entry is None:
            raise RiglessError(f"no mesh named '{name}'; meshes are {sorted(self.meshes)}",
                               code="unknown_mesh")
        return entry

    def commit(self, op):
        """Apply ``op`` and, with a state directory, make it durable before returning."""
        self._apply(op)
        if self._journal is None:
            return
        self._seq += 1
        payload = pack(dict(op, seq=self._seq), float_dtype="<f8")
        self._journal.write(_HEADER.pack(len(payload), zlib.crc32(payload)) + payload)
        self._journal.flush()
        os.fsync(self._journal.fileno())
        self._since_snapshot += 1
        if self._since_snapshot >= SNAPSHOT_EVERY:
            self.snapshot()

    def snapshot(self):
        """Write every mesh to ``snapshot`` atomically and start an empty journal."""
        if self._dir is None:
            return
        body = pack({"seq": self._seq, "ops": self.ops()}, float_dtype="<f8")
        _atomic_write(self._dir / "snapshot",
                      _SNAPSHOT_MAGIC + _HEADER.pack(len(body), zlib.crc32(body)) + body)
        self._journal.close()
        _atomic_write(self._dir / "journal", b"")
        self._journal = open(self._dir / "journal", "ab")
        self._since_snapshot = 0

    def close(self):
        if self._journal is not None:
            self.snapshot()
            self._journal.close()
            self._journal = None

    def ops(self, names=None):
        """The ops that rebuild the named meshes (default all) from nothing."""
        out = []
        for name in names or self.meshes:
            entry = self.entry(name)
            out.append(mesh_op(name, entry.mesh, entry.source, entry.pin_unconstrained))
            out += [{"op": "handle.put", "mesh": name, "handle": entry.handle_spec(h.name)}
                    for h in entry.handles.values()]
            if entry.poses is not None:
                out.append({"op": "poses.put", "mesh": name, "library": entry.poses.to_dict()})
        return out

    # -- applying ops ---------------------------------------------------------------------

    def _apply(self, op):
        kind = op["op"]
        if kind == "mesh.put":
            mesh = Mesh(op["vertices"], op["faces"], name=op["mesh"])
            self.meshes[op["mesh"]] = MeshEntry(mesh, op.get("source"), bool(op.get("pin_unconstrained")))
        elif kind == "mesh.delete":
            self.entry(op["mesh"])
            del self.meshes[op["mesh"]]
        elif kind == "handle.put":
            entry = self.entry(op["mesh"])
            handle = Handle.from_dict(op["handle"])
            handle.check_against(entry.mesh.n_vertices)
            entry.handles[handle.name] = handle
            entry.rules.pop(handle.name, None)
            if "select" in op["handle"]:
                entry.rules[handle.name] = op["handle"]["select"]
            entry.layout_changed()
        elif kind == "handle.delete":
            entry = self.entry(op["mesh"])
            users = [p.name for p in entry.poses.poses if op["handle"] in p.handles] if entry.poses else []
            if users:
                raise HandleError(f"handle '{op['handle']}' is used by poses {users}: delete or undo "
                                  "those steps first", code="handle_in_use", poses=users)
            if entry.handles.pop(op["handle"], None) is None:
                raise HandleError(f"mesh '{op['mesh']}' has no handle '{op['handle']}'",
                                  code="unknown_handle")
            entry.rules.pop(op["handle"], None)
            entry.layout_changed()
        elif kind == "poses.put":
            entry = self.entry(op["mesh"])
            entry.poses = PoseLibrary.from_dict(op["library"], entry.centers)
            entry.weights = None
        else:
            raise StateError(f"unknown state op '{kind}'")

    # -- recovery -------------------------------------------------------------------------

    def _recover(self):
        snapshot = self._dir / "snapshot"
        if snapshot.exists():
            data = snapshot.read_bytes()
            body = data[len(_SNAPSHOT_MAGIC) + _HEADER.size:]
            if not data.startswith(_SNAPSHOT_MAGIC) or not _frame_ok(data[len(_SNAPSHOT_MAGIC):]):
                raise StateError(f"the snapshot {snapshot} is corrupt; refusing to start on it "
                                 "(move it away to start from the journal alone)")
            saved = decode_arrays(unpack(body))
            for op in saved["ops"]:
                self._apply(op)
            self._seq = saved["seq"]
            self.recovery["snapshot_ops"] = len(saved["ops"])
        journal = self._dir / "journal"
        if journal.exists():
            self._replay(journal)

    def _replay(self, journal):
        data = journal.read_bytes()
        offset = 0
        while offset < len(data):
            record = data[offset:]
            if not _frame_ok(record):
                self._set_aside(journal, data, offset)
                return
            length = _HEADER.unpack_from(record)[0]
            op = decode_arrays(unpack(record[_HEADER.size:_HEADER.size + length]))
            if op.get("seq", 0) > self._seq:
                self._apply(op)
                self._seq = op["seq"]
                self.recovery["journal_ops"] += 1
                self._since_snapshot += 1
            offset += _HEADER.size + length

    def _set_aside(self, journal, data, offset):
        """Move the bad tail of the journal to ``journal.corrupt-<time>`` and keep the good part."""
        aside = journal.with_name(f"journal.corrupt-{time.strftime('%Y%m%dT%H%M%S')}")
        _atomic_write(aside, data[offset:])
        _atomic_write(journal, data[:offset])
        self.recovery["corrupt_tail"] = {"offset": offset, "bytes": len(data) - offset,
                                         "moved_to": str(aside)}
        log.error("journal %s: %d corrupt or truncated byte(s) at offset %d were NOT loaded; "
                  "moved to %s", journal, len(data) - offset, offset, aside)


def mesh_op(name, mesh, source=None, pin_unconstrained=False):
    """The ``mesh.put`` op for ``mesh``."""
    return {"op": "mesh.put", "mesh": name, "vertices": mesh.vertices, "faces": mesh.faces,
            "source": source, "pin_unconstrained": bool(pin_unconstrained)}


def _frame_ok(record):
    if len(record) < _HEADER.size:
        return False
    length, crc = _HEADER.unpack_from(record)
    payload = record[_HEADER.size:_HEADER.size + length]
    return len(payload) == length and zlib.crc32(payload) == crc


def _atomic_write(path, data):
    """Write ``data`` to ``path`` via a fsynced temporary file and a rename."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)

