"""The quality benchmark's scenes (issue 19): tubes bent and twisted, SMPL arm raises, armadillo.

A scene is a mesh, its handles and one transform per moving handle; every other handle is
held at rest. ``scene(name)`` builds one; :data:`NAMES` lists them.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.core.rigging.handles import Handle
from engine.core.geometry.mesh import Mesh
from engine.core.deformation.quality import tube_rings
from engine.core.geometry.shapes import tube
from engine.core.poses.transforms import Transform

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
NAMES = ("tube90", "tube180", "twist180", "smpl_hand", "smpl_arm", "armadillo")


@dataclass
class Scene:
    """A benchmark scene: mesh, handles, the moving handles' ``(4,4)`` transforms, tube extras."""

    name: str
    mesh: Mesh
    handles: list
    transforms: dict
    rings: np.ndarray = None          # tube vertex rings, for cross-sections
    side_lines: tuple = ()            # tube side lines (vertex ids bottom to top), for curvature
    closed: bool = True
    volume: bool = False              # the scene's recommended ``volume`` flag

    def targets(self, transforms=None):
        """Constraint targets of every handle vertex: ``(ids (k,), positions (k,3))``."""
        transforms = self.transforms if transforms is None else transforms
        V = self.mesh.vertices
        ids = np.concatenate([h.vertices for h in self.handles])
        pos = np.concatenate([_apply(transforms.get(h.name, np.eye(4)), V[h.vertices]) for h in self.handles])
        return ids, pos


def _apply(M, X):
    return X @ M[:3, :3].T + M[:3, 3]


def tube_mesh(vertices=40_000, radius=0.1, length=1.0):
    """Open3D's closed cylinder along z, ``z`` in ``[-length/2, length/2]``, about ``vertices`` vertices.

    The ring count and the segments per ring keep the side quads near 2:3.
    """
    resolution = int(round(np.sqrt(vertices * 2 * np.pi * radius / length / 1.5) / 4) * 4)
    split = int(round(vertices / resolution)) - 1
    return tube(radius, length, resolution, split)


def bend(angle, free=0.8, bottom=-0.4):
    """The rigid map taking the top handle to the end of a circular arc of length ``free``.

    The free part ``z in [bottom, bottom + free]`` becomes an arc of radius
    ``free / angle`` in the xz plane, so the centre line keeps its length.
    """
    theta = np.radians(angle)
    R = free / theta
    center = np.array([R, 0.0, bottom])
    rot = Transform(axis=(0, 1, 0), angle=angle, center=center).matrix()
    lift = np.eye(4)
    lift[2, 3] = -free
    return rot @ lift


def tube_scene(name, mesh, transform):
    """Bottom tenth fixed, top tenth moved by ``transform``; rings and side lines for metrics."""
    V = mesh.vertices
    z = V[:, 2]
    handles = [Handle("bottom", np.flatnonzero(z < -0.4 - 1e-9)), Handle("top", np.flatnonzero(z > 0.4 + 1e-9))]
    rings = tube_rings(V)
    angle = np.arctan2(V[rings[0], 1], V[rings[0], 0])
    sides = tuple(rings[:, int(np.argmin(np.abs(angle - a)))] for a in (np.pi / 2, -np.pi / 2))
    return Scene(name, mesh, handles, {"top": transform}, rings=rings, side_lines=sides, volume=True)


def smpl_scene(name, arm_x):
    """SMPL man: feet and head fixed, the arm beyond ``x = arm_x`` raised 90 degrees about the shoulder."""
    mesh = Mesh.load(SHARED / "human-smpl-man.obj")
    V = mesh.vertices
    shoulder = (0.18, 1.43, -0.02)
    handles = [Handle("feet", np.flatnonzero(V[:, 1] < 0.1)), Handle("head", np.flatnonzero(V[:, 1] > 1.55)),
               Handle("arm", np.flatnonzero(V[:, 0] > arm_x), center=shoulder)]
    raise_ = Transform(axis=(0, 0, 1), angle=90.0, center=shoulder).matrix()
    return Scene(name, mesh, handles, {"arm": raise_})


def armadillo_scene():
    """Armadillo: feet and the top of the head fixed, a hand ball lowered 70 degrees about the shoulder."""
    mesh = Mesh.load(SHARED / "armadillo.obj")
    V = mesh.vertices
    ball = lambda c, r: np.flatnonzero(np.linalg.norm(V - np.asarray(c), axis=1) < r)  # noqa: E731
    hand = V[np.argmin(V[:, 0])]
    shoulder = np.array([-0.2, 0.12, 0.05])
    handles = [Handle("feet", np.flatnonzero(V[:, 1] < -0.5)), Handle("head", ball(V[np.argmax(V[:, 1])], 0.12)),
               Handle("hand", ball(hand, 0.07), center=shoulder)]
    lower = Transform(axis=(0, 0, 1), angle=70.0, center=shoulder).matrix()
    return Scene("armadillo", mesh, handles, {"hand": lower})


def scene(name, tube_vertices=40_000):
    """Build scene ``name`` (one of :data:`NAMES`)."""
    if name in ("tube90", "tube180", "twist180"):
        mesh = tube_mesh(tube_vertices)
        if name == "twist180":
            M = Transform(axis=(0, 0, 1), angle=180.0).matrix()
        else:
            M = bend(90.0 if name == "tube90" else 180.0)
        return tube_scene(name, mesh, M)
    if name == "smpl_hand":
        return smpl_scene(name, 0.75)
    if name == "smpl_arm":
        return smpl_scene(name, 0.30)
    if name == "armadillo":
        return armadillo_scene()
    raise ValueError(f"unknown scene {name!r}; scenes are {NAMES}")


def fraction(M, s):
    """The rigid map ``M`` ``(4,4)`` taken a fraction ``s`` of the way from the identity.

    Screw decomposition: the rotation angle is scaled about its own axis through the point
    the rotation keeps fixed (least squares), and the translation along the axis by ``s``.
    """
    from scipy.spatial.transform import Rotation

    R = M[:3, :3]
    rotvec = Rotation.from_matrix(R).as_rotvec()
    Rs = Rotation.from_rotvec(s * rotvec).as_matrix()
    A = np.eye(3) - R
    center = np.linalg.lstsq(A, M[:3, 3], rcond=None)[0]
    along = M[:3, 3] - A @ center
    out = np.eye(4)
    out[:3, :3] = Rs
    out[:3, 3] = center - Rs @ center + s * along
    return out
