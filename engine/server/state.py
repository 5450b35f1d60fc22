"""The engine's state: meshes with their handles, pose libraries and lazily built deformers.

Every change goes through :meth:`State.commit` as a plain-data *op* (``mesh.put``,
``mesh.delete``, ``handle.put``, ``handle.delete``, ``poses.put``, ``settings.put``, and the
pose edits ``pose.create``, ``pose.step``, ``pose.undo``, ``pose.delete``, which carry only the
change, so a record stays small however large the library grows; ``review.put`` holds one job's
review notes and status, kept across restarts while jobs themselves are not). With a state directory
the op is made durable by the :class:`engine.server.journal.Journal` before ``commit``
returns, so a change the engine acknowledged survives ``kill -9``; every
:data:`SNAPSHOT_EVERY` ops the whole state is snapshotted and the journal restarts.
"""

from engine.server.journal import Journal
from engine.core.deformation.deformer import Deformer
from engine.core.poses.library import PoseLibrary
from engine.errors import HandleError, RiglessError, StateError
from engine.core.rigging.handles import Handle
from engine.core.geometry.mesh import Mesh
from engine.core.geometry.skin import Skin

#: Ops between snapshots.
SNAPSHOT_EVERY = 200
#: Pose-edit ops and the :class:`~engine.core.poses.library.PoseLibrary` method each applies.
POSE_EDITS = {"pose.create": "create", "pose.step": "step", "pose.undo": "undo", "pose.delete": "delete"}


class MeshEntry:
    """One mesh and everything attached to it.

    Attributes
    ----------
    mesh : engine.core.geometry.mesh.Mesh
    handles : dict of str to engine.core.rigging.handles.Handle, in creation order
    poses : engine.core.poses.library.PoseLibrary or None
    source : str or None
        Workspace-relative file the mesh was loaded from (``None`` for uploads).
    last : (n,3) float64 array or None
        The most recent deformed positions.
    weights : dict or None
        The pose weights of the last ``drag``, where the next one starts.
    settings : dict
        Per-mesh settings kept for scene files (``deform``, ``walk``; see ``docs/scenes.md``).
    search : tuple or None
        ``(library, DragSearch)`` cached until the library object changes.
    live : engine.server.commands.quality.LiveRefinement or None
        The interactive requests' refinement and its warm start, made by the first one and
        dropped with the handle layout.
    """

    def __init__(self, mesh, source=None, pin_unconstrained=False, settings=None):
        self.mesh = mesh
        self.source = source
        self.pin_unconstrained = pin_unconstrained
        self.settings = dict(settings or {})
        self.handles = {}
        self.rules = {}  # handle name -> the selection rule it was made from, kept for scenes
        self.poses = None
        self.last = None
        self.weights = None
        self.search = None
        self.live = None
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
            from engine.core.rigging.brush import Geodesics

            self._geodesics = Geodesics(self.mesh)
        return self._geodesics

    @property
    def centers(self):
        """Rest rotation centre ``(3,)`` of each handle."""
        return {name: h.center_in(self.mesh.vertices) for name, h in self.handles.items()}

    def deformer(self):
        """The deformer for the current handle layout, built on first use after a change."""
        if not self.handles:
            raise HandleError(f"mesh '{self.mesh.name}' has no handles: add one with handle.set, or rig a "
                              "humanoid with rig.humanoid (`rigless rig humanoid MESH`)", code="no_handles")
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
        self.last = self.weights = self.search = self.live = None
        if self.poses is not None:
            self.poses = type(self.poses).from_dict(self.poses.to_dict(), self.centers)


class State:
    """All meshes, plus the optional journal that makes changes durable.

    Parameters
    ----------
    directory : str or os.PathLike, optional
        Where ``journal`` and ``snapshot`` live; ``None`` keeps state in memory only.

    Attributes
    ----------
    recovery : dict
        What start-up replayed: ``snapshot_ops``, ``journal_ops`` and ``corrupt_tail`` (None,
        or where a truncated or corrupt journal tail was moved aside).
    reviews : dict of str to dict
        Review records by job id (``engine.server.commands.review``).
    """

    def __init__(self, directory=None):
        self.meshes = {}
        self.reviews = {}
        self.recovery = {"snapshot_ops": 0, "journal_ops": 0, "corrupt_tail": None}
        self._journal = None if directory is None else Journal(directory)
        self._since_snapshot = 0
        if self._journal is not None:
            snapshot_ops, journal_ops = self._journal.recover(self._apply)
            self._since_snapshot = journal_ops
            self.recovery = {"snapshot_ops": snapshot_ops, "journal_ops": journal_ops,
                             "corrupt_tail": self._journal.corrupt_tail}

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
        self._journal.append(op)
        self._since_snapshot += 1
        if self._since_snapshot >= SNAPSHOT_EVERY:
            self.snapshot()

    def snapshot(self):
        """Write every mesh to the snapshot atomically and start an empty journal."""
        if self._journal is not None:
            self._journal.snapshot(self.ops())
            self._since_snapshot = 0

    def close(self):
        if self._journal is not None:
            self.snapshot()
            self._journal.close()
            self._journal = None

    def ops(self, names=None):
        """The ops that rebuild the named meshes (default all, then the review records too) from nothing."""
        out = []
        for name in names or self.meshes:
            entry = self.entry(name)
            out.append(mesh_op(name, entry.mesh, entry.source, entry.pin_unconstrained, entry.settings))
            out += [{"op": "handle.put", "mesh": name, "handle": entry.handle_spec(h.name)}
                    for h in entry.handles.values()]
            if entry.poses is not None:
                out.append({"op": "poses.put", "mesh": name, "library": entry.poses.to_dict()})
        if names is None:
            out += [{"op": "review.put", "job": job, "review": review} for job, review in self.reviews.items()]
        return out

    # -- applying ops ---------------------------------------------------------------------

    def _apply(self, op):
        kind = op["op"]
        if kind == "mesh.put":
            mesh = Mesh(op["vertices"], op["faces"], name=op["mesh"], uv=op.get("uv"),
                        corner_normals=op.get("corner_normals"), parts=op.get("parts"),
                        skin=Skin.from_dict(op["skin"]) if op.get("skin") else None)
            self.meshes[op["mesh"]] = MeshEntry(mesh, op.get("source"), bool(op.get("pin_unconstrained")),
                                                op.get("settings"))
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
        elif kind == "settings.put":
            self.entry(op["mesh"]).settings.update(op["settings"])
        elif kind == "poses.put":
            entry = self.entry(op["mesh"])
            entry.poses = PoseLibrary.from_dict(op["library"], entry.centers)
            entry.weights = entry.search = None
        elif kind in POSE_EDITS:
            entry = self.entry(op["mesh"])
            lib = entry.library()
            if kind == "pose.step":
                lib.step(op["pose"], op["handles"], rotate=op.get("rotate"), translate=op.get("translate"))
            else:
                getattr(lib, POSE_EDITS[kind])(op["pose"])
            entry.weights = entry.search = None
        elif kind == "review.put":
            self.reviews[op["job"]] = op["review"]
        else:
            raise StateError(f"unknown state op '{kind}'")


def mesh_op(name, mesh, source=None, pin_unconstrained=False, settings=None):
    """The ``mesh.put`` op for ``mesh``; ``settings`` as in :class:`engine.core.export.scenefile.SceneMesh`."""
    op = {"op": "mesh.put", "mesh": name, "vertices": mesh.vertices, "faces": mesh.faces,
          "source": source, "pin_unconstrained": bool(pin_unconstrained), "settings": dict(settings or {})}
    for corners in ("uv", "corner_normals"):  # per face corner, (m,3,2) and (m,3,3)
        if getattr(mesh, corners) is not None:
            op[corners] = getattr(mesh, corners)
    if mesh.parts:
        op["parts"] = dict(mesh.parts)
    if mesh.skin is not None:  # sparse weights as CSR arrays, the pose the file was loaded in
        op["skin"] = mesh.skin.to_dict()
    return op
