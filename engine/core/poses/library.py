"""Example poses sculpted as ordered handle transforms, and their blending by eq. (4).

A :class:`Pose` is an ordered list of :class:`Step` s; a step applies one
:class:`~engine.core.poses.transforms.Transform` to a selection of handles, all about the **first
selected handle's** rest centre (the paper's Fig. 1 right: rotate a whole arm about the
shoulder). Only the transforms are stored, never a hierarchy, matrices or positions.

Blending (eq. 4): for handle ``h`` with pose weights ``t_i``::

    M_h = prod_i prod_j T^h_{i,j}(t_i)

a left-to-right matrix product over the poses in the blend order and each pose's steps in
order. The rightmost factor acts first on a rest-space point, so a later step is expressed
in rest space and carried by the earlier ones: sculpt parent-first (whole arm about the
shoulder, then the forearm about the elbow), with axes and centres in rest space.
Because matrix products do not commute, pose order and step order both matter (Fig. 2 top).
"""

from dataclasses import dataclass

import numpy as np

from engine.core.poses import kernels
from engine.core import checks
from engine.errors import PoseError
from engine.core.poses.transforms import Transform


@dataclass(frozen=True)
class Step:
    """One sculpting action: ``transform`` applied to every handle in ``handles``."""

    handles: tuple
    transform: Transform

    def to_dict(self):
        return {"handles": list(self.handles), "transform": self.transform.to_dict()}


class Pose:
    """A named, ordered list of steps; build it through :meth:`PoseLibrary.step`."""

    def __init__(self, name, steps=()):
        self.name = name
        self.steps = list(steps)

    @property
    def handles(self):
        """Names of every handle some step of this pose moves, in first-use order."""
        return list(dict.fromkeys(h for s in self.steps for h in s.handles))

    def to_dict(self):
        return {"name": self.name, "steps": [s.to_dict() for s in self.steps]}

    def __repr__(self):
        return f"Pose({self.name!r}, {len(self.steps)} steps)"


class PoseLibrary:
    """The ordered example poses of one mesh and handle set.

    Parameters
    ----------
    centers : dict of str to (3,) array_like
        Rest-space rotation centre of every handle poses may use (e.g. ``Deformer.centers``).

    Examples
    --------
    >>> lib = PoseLibrary({"shin": (0, 0.5, 0), "foot": (0, 0.1, 0)})
    >>> _ = lib.create("kick")
    >>> _ = lib.step("kick", ["shin", "foot"], rotate={"axis": (1, 0, 0), "angle": 40})
    >>> sorted(lib.blend({"kick": 0.5}))
    ['foot', 'shin']
    """

    def __init__(self, centers):
        self.centers = {name: np.asarray(c, dtype=np.float64) for name, c in centers.items()}
        self._poses = {}
        self.revision = 0  # bumped by every change, so the compiled form knows when to rebuild
        self._compiled = None

    @property
    def names(self):
        """Pose names in library order (the default blend order)."""
        return list(self._poses)

    @property
    def poses(self):
        return list(self._poses.values())

    def __len__(self):
        return len(self._poses)

    def __contains__(self, name):
        return name in self._poses

    def create(self, name):
        """Start a new pose at rest, appended to the library order."""
        if not isinstance(name, str) or not name:
            raise PoseError("a pose needs a non-empty string name", code="pose_bad_name")
        if name in self._poses:
            raise PoseError(f"a pose named '{name}' already exists", code="pose_exists")
        self._poses[name] = Pose(name)
        self.revision += 1
        return self._poses[name]

    def get(self, name):
        try:
            return self._poses[name]
        except (KeyError, TypeError):
            raise PoseError(f"no pose named '{name}'; poses are {self.names}", code="unknown_pose") from None

    def delete(self, name):
        self.get(name)
        del self._poses[name]
        self.revision += 1

    def reorder(self, names):
        """Set the library order to ``names``, which must list every pose exactly once."""
        if sorted(names) != sorted(self._poses):
            raise PoseError(f"a new order must list every pose once: {self.names}", code="pose_bad_order")
        self._poses = {n: self._poses[n] for n in names}
        self.revision += 1

    def step(self, pose, handles, rotate=None, translate=None):
        """Append a step to ``pose``: rotate and/or translate the selected handles.

        Parameters
        ----------
        pose : str
        handles : list of str
            The selection; rotation is about the first handle's centre unless
            ``rotate["center"]`` is given.
        rotate : dict, optional
            ``{"axis": (3,), "angle": degrees, "center": (3,) optional}``.
        translate : (3,) array_like, optional
            Translation applied after the rotation.
        """
        target = self.get(pose)
        selection = self._checked_selection(handles)
        rotate = rotate or {}
        if not isinstance(rotate, dict):
            raise PoseError("rotate must be a map {axis, angle, center?}", code="pose_bad_transform")
        if rotate and "axis" not in rotate:
            raise PoseError("rotate needs an axis", code="pose_zero_axis")
        center = rotate.get("center")
        transform = Transform(axis=rotate.get("axis"), angle=rotate.get("angle", 0.0),
                              center=self.centers[selection[0]] if center is None else center,
                              translation=translate)
        step = Step(selection, transform)
        target.steps.append(step)
        self.revision += 1
        return step

    def add_step(self, pose, handles, transform):
        """Append a step with a ready :class:`Transform` (its centre taken as given)."""
        target = self.get(pose)
        step = Step(self._checked_selection(handles), transform)
        target.steps.append(step)
        self.revision += 1
        return step

    def undo(self, pose):
        """Remove and return the last step of ``pose``."""
        target = self.get(pose)
        if not target.steps:
            raise PoseError(f"pose '{pose}' has no step to undo", code="pose_nothing_to_undo")
        self.revision += 1
        return target.steps.pop()

    def blend(self, weights, order=None):
        """Eq. (4): handle matrices for pose weights.

        Parameters
        ----------
        weights : dict of str to float
            Weight per pose (finite; outside [0, 1] extrapolates). Missing poses weigh 0.
        order : list of str, optional
            Blend order; default the library order. Must contain every weighted pose.

        Returns
        -------
        dict of str to (4,4) float64 array
            A matrix for every handle some pose in the order moves (identity where the weights
            are zero), ready for ``Deformer.deform``.
        """
        order = self.checked_order(order)
        weights = self.checked_weights(weights)
        missing = [p for p in weights if p not in order]
        if missing:
            raise PoseError(f"poses {missing} have weights but are not in the order",
                            code="pose_bad_order")
        compiled = self.compiled()
        poses = self.indices(order)
        t = np.array([weights.get(name, 0.0) for name in order])
        maps = kernels.blend_maps(*compiled.arrays, poses, t)
        moved = compiled.n_steps[poses].sum(axis=0) > 0
        return {h: _homogeneous(maps[j]) for j, h in enumerate(compiled.handles) if moved[j]}

    def compiled(self):
        """The library as :class:`CompiledPoses` over every handle, rebuilt after changes."""
        if self._compiled is None or self._compiled[0] != self.revision:
            self._compiled = (self.revision, CompiledPoses(self, list(self.centers)))
        return self._compiled[1]

    def indices(self, names):
        """Library positions ``(k,) int64`` of pose ``names``."""
        position = {name: i for i, name in enumerate(self._poses)}
        return np.array([position[name] for name in names], dtype=np.int64)

    def checked_order(self, order):
        """``order`` (default the library order) as a list of known, distinct pose names."""
        if order is None:
            return self.names
        order = list(order)
        for name in order:
            self.get(name)
        if len(set(order)) != len(order):
            raise PoseError("a pose appears twice in the order", code="pose_bad_order")
        return order

    def checked_weights(self, weights):
        """``weights`` as ``{pose: float}`` over known poses (``unknown_pose`` otherwise), all finite."""
        for name in weights if isinstance(weights, dict) else ():
            self.get(name)
        return checks.number_map(weights, "weights", PoseError, "pose_bad_weights")

    def _checked_selection(self, handles):
        if isinstance(handles, str):
            handles = [handles]
        selection = tuple(handles or ())
        if not selection:
            raise PoseError("a step needs at least one handle", code="pose_no_handles")
        unknown = [h for h in selection if h not in self.centers]
        if unknown:
            raise PoseError(f"unknown handle(s) {unknown}; handles are {sorted(self.centers)}",
                            code="unknown_handle")
        if len(set(selection)) != len(selection):
            raise PoseError("a handle is selected twice in one step", code="pose_bad_selection")
        return selection

    def copy(self):
        """An independent library with the same poses (steps are immutable, so they are shared)."""
        out = PoseLibrary(self.centers)
        out._poses = {name: Pose(name, pose.steps) for name, pose in self._poses.items()}
        return out

    def to_dict(self):
        """Plain data: ``{"poses": [{"name", "steps": [...]}, ...]}`` in library order."""
        return {"poses": [p.to_dict() for p in self.poses]}

    @classmethod
    def from_steps(cls, poses, centers):
        """A library from poses given as API steps: ``[{"name", "steps": [{"handles",
        "rotate"?: {axis, angle, center?}, "translate"?}]}]`` (centres default per :meth:`step`)."""
        lib = cls(centers)
        for pose in poses:
            lib.create(pose["name"])
            for step in pose["steps"]:
                lib.step(pose["name"], step["handles"], rotate=step.get("rotate"), translate=step.get("translate"))
        return lib

    @classmethod
    def from_dict(cls, data, centers):
        lib = cls(centers)
        for pose in data.get("poses", []):
            lib.create(pose["name"])
            for step in pose["steps"]:
                lib.add_step(pose["name"], step["handles"], Transform.from_dict(step["transform"]))
        return lib


class CompiledPoses:
    """A pose library as padded arrays for :mod:`engine.core.poses.kernels`, one column per handle.

    ``n_steps (P,H)`` counts pose ``p``'s steps moving handle ``h``; ``angles (P,H,S)``
    (radians), ``axes``, ``centers``, ``translations (P,H,S,3)`` hold those steps in order,
    padded with identities. Poses are in library order, handles in ``handles`` order.
    """

    def __init__(self, library, handles):
        self.handles = list(handles)
        column = {h: k for k, h in enumerate(self.handles)}
        chains = [[[] for _ in self.handles] for _ in range(len(library))]
        for p, pose in enumerate(library.poses):
            for step in pose.steps:
                for h in step.handles:
                    if h in column:
                        chains[p][column[h]].append(step.transform)
        P, H = len(chains), len(self.handles)
        S = max([1] + [len(chain) for row in chains for chain in row])
        self.n_steps = np.zeros((P, H), dtype=np.int64)
        self.angles = np.zeros((P, H, S))
        self.axes, self.centers, self.translations = (np.zeros((P, H, S, 3)) for _ in range(3))
        for p, row in enumerate(chains):
            for h, chain in enumerate(row):
                self.n_steps[p, h] = len(chain)
                for s, tr in enumerate(chain):
                    self.angles[p, h, s] = np.radians(tr.angle)
                    self.axes[p, h, s], self.centers[p, h, s] = tr.axis, tr.center
                    self.translations[p, h, s] = tr.translation

    @property
    def arrays(self):
        """``(n_steps, angles, axes, centers, translations)``, the kernels' leading arguments."""
        return self.n_steps, self.angles, self.axes, self.centers, self.translations

    def select(self, handles):
        """The same poses restricted to ``handles`` (names), in that order."""
        columns = [self.handles.index(h) for h in handles]
        out = object.__new__(CompiledPoses)
        out.handles = list(handles)
        for name in ("n_steps", "angles", "axes", "centers", "translations"):
            setattr(out, name, np.ascontiguousarray(getattr(self, name)[:, columns]))
        return out


def _homogeneous(rigid):
    """``(4,4)`` matrix of a ``(3,4)`` map ``[R | x]``."""
    M = np.eye(4)
    M[:3] = rigid
    return M
