"""A generated biped: a closed, manifold test character with body-part regions, handles and poses.

``make demo`` and the walk tests must run with no external data, so the character is built
from nothing: a smooth union of tapered capsules and ellipsoids (signed distances blended by a
polynomial smooth-min, so joints are fleshy rather than creased), polygonised by marching
cubes (scikit-image) on a grid coarse enough to give the vertex count directly, then cleaned
and checked by Open3D to be one closed, edge- and vertex-manifold, outward-oriented surface.
Quadric decimation is deliberately not used: it collapses the near-cylindrical limbs into
long slivers along their axis, and Laplacian editing needs vertices along a limb to bend it.

Conventions: metres; Y up, feet on ``y = 0``, about 1.8 m tall, facing ``+z``. The
character's **left is ``+x``** (facing ``+z`` with ``+y`` up, its right hand points to
``-x``, as in glTF). Arms hang in an A-pose, 40 degrees from vertical, so hands stay clear
of the thighs.

Example poses are plain data (see :attr:`Character.poses`); :meth:`Character.pose_matrices`
turns one into per-handle ``(4,4)`` matrices for :class:`engine.core.deformation.deformer.Deformer`.

Building the surface takes a second or two (with Open3D's import), so its arrays are kept
beside this module (``__pycache__/biped-KEY.npz``, as numba keeps its kernels), keyed by
the sources that build it (this module, ``quality``) and the libraries' versions; engines, batch workers
and tests then load it in milliseconds. A read-only install just builds it every time.
"""

import hashlib
import io
import zipfile
from contextlib import suppress
from dataclasses import dataclass
from functools import cache
from importlib import metadata
from pathlib import Path

import numpy as np

from engine.core.files import atomic_write
from engine.errors import MeshError, PoseError
from engine.core.rigging.handles import Handle
from engine.core.geometry.mesh import Mesh
from engine.core.deformation.quality import signed_volume
from engine.core.poses.transforms import Transform

#: Grid spacing of the signed-distance volume, metres; sets the vertex count (about 5.5k).
VOXEL = 0.021
#: Taubin smoothing iterations after marching cubes.
SMOOTHING = 10
#: Smallest distance of the surface from a grid corner, in voxels (removes needles).
SNAP = 0.2
#: Blend radius of the smooth union, metres: larger fattens the joints, and must stay well
#: below the gaps that keep the legs apart and the arms off the torso.
BLEND = 0.03
_ARM = np.array([np.sin(np.radians(40.0)), -np.cos(np.radians(40.0)), 0.0])


def _joints():
    """Joint positions ``name -> (3,)`` of the left side (``+x``) and the midline, metres."""
    shoulder = np.array([0.19, 1.44, -0.01])
    elbow = shoulder + 0.29 * _ARM
    wrist = elbow + 0.26 * _ARM
    return {
        "pelvis": np.array([0.0, 0.95, -0.005]),
        "neck": np.array([0.0, 1.50, -0.01]),
        "head_top": np.array([0.0, 1.785, 0.015]),
        "hip": np.array([0.10, 0.92, 0.0]),
        "knee": np.array([0.105, 0.50, 0.012]),
        "ankle": np.array([0.11, 0.085, -0.02]),
        "heel": np.array([0.11, 0.045, -0.055]),
        "toe": np.array([0.115, 0.034, 0.16]),
        "shoulder": shoulder,
        "elbow": elbow,
        "wrist": wrist,
        "fingertip": wrist + 0.13 * _ARM,
    }


_SIDED = ("hip", "knee", "ankle", "heel", "toe", "shoulder", "elbow", "wrist", "fingertip")
_MIRROR = np.array([-1.0, 1.0, 1.0])


def _primitives(j):
    """``[(part, kind, params)]``: ``capsule (a, b, ra, rb)`` or ``ellipsoid (centre, radii)``."""
    def sided(side, sign):
        s = (lambda p: p) if sign > 0 else (lambda p: p * _MIRROR)
        return [
            (f"{side}_thigh", "capsule", (s(j["hip"]), s(j["knee"]), 0.078, 0.054)),
            (f"{side}_shin", "capsule", (s(j["knee"]), s(j["ankle"]), 0.052, 0.037)),
            (f"{side}_foot", "capsule", (s(j["heel"]), s(j["toe"]), 0.044, 0.031)),
            (f"{side}_upper_arm", "capsule", (s(j["shoulder"]), s(j["elbow"]), 0.052, 0.041)),
            (f"{side}_forearm", "capsule", (s(j["elbow"]), s(j["wrist"]), 0.040, 0.031)),
            (f"{side}_hand", "capsule", (s(j["wrist"]), s(j["fingertip"]), 0.034, 0.028)),
        ]
    shoulder = j["shoulder"]
    return [
        ("pelvis", "ellipsoid", (j["pelvis"], np.array([0.165, 0.11, 0.105]))),
        ("torso", "ellipsoid", (np.array([0.0, 1.13, 0.0]), np.array([0.145, 0.17, 0.10]))),
        ("torso", "ellipsoid", (np.array([0.0, 1.33, -0.005]), np.array([0.17, 0.17, 0.11]))),
        ("torso", "capsule", (shoulder * _MIRROR, shoulder, 0.05, 0.05)),
        ("neck", "capsule", (np.array([0.0, 1.42, -0.01]), np.array([0.0, 1.59, 0.0]), 0.05, 0.048)),
        ("head", "ellipsoid", (np.array([0.0, 1.665, 0.015]), np.array([0.085, 0.12, 0.10]))),
        *sided("left", 1), *sided("right", -1),
    ]


def _capsule_sdf(P, a, b, ra, rb):
    """Approximate signed distance ``(k,)`` of points ``P`` ``(k,3)`` to a tapered capsule."""
    ab = b - a
    t = np.clip((P - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(P - a - t[:, None] * ab, axis=1) - (ra + t * (rb - ra))


def _ellipsoid_sdf(P, centre, radii):
    """Approximate signed distance ``(k,)`` to an axis-aligned ellipsoid (Quilez's bound)."""
    q = P - centre
    k0 = np.linalg.norm(q / radii, axis=1)
    k1 = np.maximum(np.linalg.norm(q / radii ** 2, axis=1), 1e-12)
    return k0 * (k0 - 1.0) / k1


def _part_distances(P, primitives):
    """Signed distance of ``P`` ``(k,3)`` to every primitive, ``(len(primitives), k)``."""
    sdf = {"capsule": _capsule_sdf, "ellipsoid": _ellipsoid_sdf}
    return np.stack([sdf[kind](P, *params) for _, kind, params in primitives])


def _smooth_union(D, k):
    """Polynomial smooth-min over the rows of ``D`` ``(p,k)``, blend radius ``k`` metres."""
    d = D[0]
    for row in D[1:]:
        h = np.clip(0.5 + 0.5 * (row - d) / k, 0.0, 1.0)
        d = row * (1.0 - h) + d * h - k * h * (1.0 - h)
    return d


def _surface(primitives):
    """Marching-cubes surface of the blended field: ``(V (n,3), F (m,3))``, metres."""
    from skimage.measure import marching_cubes

    lo = np.array([-0.75, -0.05, -0.2])
    hi = np.array([0.75, 1.85, 0.25])
    axes = [np.arange(lo[i], hi[i] + VOXEL, VOXEL) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    field = _smooth_union(_part_distances(grid, primitives), BLEND)
    # Keep the zero crossing at least SNAP voxels from every grid corner: marching cubes
    # otherwise emits needle triangles wherever the surface grazes a corner.
    near = np.abs(field) < SNAP * VOXEL
    field[near] = np.where(field[near] < 0.0, -SNAP * VOXEL, SNAP * VOXEL)
    volume = field.reshape([len(a) for a in axes])
    V, F, _, _ = marching_cubes(volume, level=0.0, spacing=(VOXEL,) * 3, allow_degenerate=False)
    return V + lo, F


def _cleaned(V, F):
    """Open3D cleanup and checks: ``(V, F)`` of one closed, manifold, consistently wound surface.

    Raises
    ------
    MeshError
        ``mesh_not_manifold`` if the surface is not edge- and vertex-manifold and watertight.
    """
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F))
    mesh.remove_duplicated_vertices()
    mesh.remove_degenerate_triangles()
    mesh.remove_duplicated_triangles()
    labels, counts, _ = mesh.cluster_connected_triangles()
    mesh.remove_triangles_by_mask(np.asarray(labels) != int(np.argmax(counts)))
    mesh.remove_unreferenced_vertices()
    # Taubin smoothing irons out the voxel terracing without shrinking the limbs
    mesh = mesh.filter_smooth_taubin(number_of_iterations=SMOOTHING)
    checks = {"edge-manifold": mesh.is_edge_manifold(allow_boundary_edges=False),
              "vertex-manifold": mesh.is_vertex_manifold(), "watertight": mesh.is_watertight(),
              "orientable": mesh.is_orientable()}
    failed = [name for name, ok in checks.items() if not ok]
    if failed:
        raise MeshError(f"the generated biped is not {', '.join(failed)}; change VOXEL or BLEND",
                        code="mesh_not_manifold")
    mesh.orient_triangles()
    return np.asarray(mesh.vertices).copy(), np.asarray(mesh.triangles).astype(np.int64)


@cache
def _geometry():
    """The expensive, deterministic part: ``(V, F, part label per vertex, part names, joints)``,
    read-only arrays, from the on-disk cache when it holds them (module docstring)."""
    path = _cache_path()
    geometry = _read(path) if path else None
    if geometry is None:
        geometry = _built()
        if path:
            _write(path, geometry)
    for arr in geometry[:3]:
        arr.setflags(write=False)
    return geometry


def _read(path):
    """The geometry kept at ``path``, or ``None`` when it is not there or damaged."""
    try:
        with np.load(path) as saved:
            return (saved["V"], saved["F"], saved["label"], tuple(str(n) for n in saved["names"]),
                    dict(zip((str(n) for n in saved["joint_names"]), saved["joints"])))
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
        return None


def _write(path, geometry):
    """Keep ``geometry`` at ``path``, in place of any built by an older source; a read-only
    install keeps nothing (the cache only saves time)."""
    V, F, label, names, joints = geometry
    buffer = io.BytesIO()
    np.savez(buffer, V=V, F=F, label=label, names=np.array(names), joint_names=np.array(list(joints)),
             joints=np.array(list(joints.values())))
    with suppress(OSError):
        path.parent.mkdir(exist_ok=True)
        for stale in path.parent.glob("biped-*.npz"):
            stale.unlink()
        atomic_write(path, buffer.getvalue())


def _cache_path():
    """Where the built geometry is kept, keyed by the sources and libraries that build it;
    ``None`` when they cannot be read (a zipped install, an Open3D under another name)."""
    here = Path(__file__).parent
    try:
        key = hashlib.sha256(b"".join((here / name).read_bytes() for name in ("characters.py", "quality.py")))
        for library in ("numpy", "scikit-image", "open3d"):
            key.update(metadata.version(library).encode())
    except (OSError, metadata.PackageNotFoundError):
        return None
    return here / "__pycache__" / f"biped-{key.hexdigest()[:16]}.npz"


def _built():
    """Build the surface (marching cubes, Open3D's cleanup), its part labels and joints."""
    left = _joints()
    primitives = _primitives(left)
    V, F = _cleaned(*_surface(primitives))
    if signed_volume(V, F) < 0:
        F = F[:, ::-1].copy()
    lift = np.array([0.0, V[:, 1].min(), 0.0])
    V = V - lift
    names = sorted({part for part, _, _ in primitives})
    nearest = np.argmin(_part_distances(V + lift, primitives), axis=0)
    label = np.array([names.index(part) for part, _, _ in primitives])[nearest]
    joints = {}
    for name, p in left.items():
        if name in _SIDED:
            joints[f"left_{name}"] = p - lift
            joints[f"right_{name}"] = p * _MIRROR - lift
        else:
            joints[name] = p - lift
    return V, F, label, tuple(names), joints


@dataclass
class Character:
    """A posable biped.

    Attributes
    ----------
    mesh : engine.core.geometry.mesh.Mesh
        Closed, manifold, one component; metres, Y up, facing +z, left is +x.
    regions : dict of str to (k,) int64 array
        Body part -> vertex ids. Leaf parts partition the vertices; ``left_arm``,
        ``left_leg`` (and the right ones) are unions of their leaf parts.
    handles : list of engine.core.rigging.handles.Handle
        Default handles, rotation centres at their proximal joint; the zones around hips,
        knees, ankles, shoulders, elbows, wrists, the neck and the torso are left free.
    joints : dict of str to (3,) float64 array
        Joint positions in rest space, metres.
    poses : list of dict
        Example poses as plain data, ``{"name", "steps": [{"handles": [names],
        "rotate": {"axis": (3,), "angle": degrees, "center": (3,) (optional)},
        "translate": (3,) (optional)}]}``; see :meth:`pose_matrices` for the semantics.
    leg_length : float
        Hip joint height above the floor, metres.
    """

    mesh: Mesh
    regions: dict
    handles: list
    joints: dict
    poses: list
    leg_length: float

    def handle(self, name):
        """The handle called ``name``; raises ``PoseError`` ``unknown_handle`` otherwise."""
        for h in self.handles:
            if h.name == name:
                return h
        raise PoseError(f"no handle named '{name}'; handles are {[h.name for h in self.handles]}",
                        code="unknown_handle")

    def pose(self, name):
        """The example pose called ``name`` (a plain dict)."""
        for p in self.poses:
            if p["name"] == name:
                return p
        raise PoseError(f"no pose named '{name}'; poses are {[p['name'] for p in self.poses]}",
                        code="unknown_pose")

    def pose_matrices(self, pose, weight=1.0):
        """Per-handle ``(4,4)`` matrices of a pose, scaled by ``weight`` (0 = rest, 1 = pose).

        Steps compose in order: each is a rotation about its centre (default: the first
        listed handle's centre) followed by its translation, left-multiplied onto every
        handle it names. Centres are rest-space points; the example poses list their steps
        distal joint first (knee before hip), so no earlier step moves a later step's centre.

        Returns
        -------
        dict of str to (4,4) float64 array
            Only the handles the pose moves; the others stay at rest.
        """
        pose = self.pose(pose) if isinstance(pose, str) else pose
        matrices = {}
        for step in pose["steps"]:
            moved = [self.handle(name) for name in step["handles"]]   # raises unknown_handle
            rotate = step.get("rotate", {})
            centre = rotate.get("center")
            if centre is None:
                centre = moved[0].center_in(self.mesh.vertices)
            T = Transform(rotate.get("axis"), rotate.get("angle", 0.0), centre,
                          step.get("translate")).scaled(weight).matrix()
            for h in moved:
                matrices[h.name] = T @ matrices.get(h.name, np.eye(4))
        return matrices


#: Handles: ``limb -> (proximal joint, distal joint, band, clearance)``. The handle takes the
#: limb's region where the bone parameter (0 at the proximal joint, 1 at the distal one) is
#: inside ``band`` and the distance to the proximal joint is at least ``clearance`` metres;
#: ``None`` skips that test. The proximal joint is the rotation centre.
_LIMB_HANDLES = {
    "thigh": ("hip", "knee", (0.25, 0.72), None),
    "shin": ("knee", "ankle", (0.28, 0.80), None),
    "foot": ("ankle", None, None, 0.07),
    "upper_arm": ("shoulder", "elbow", (0.32, 0.75), None),
    "forearm": ("elbow", "wrist", (0.25, 0.80), None),
    "hand": ("wrist", None, None, 0.05),
}
#: The pelvis handle keeps the pelvis vertices with ``|x|`` below this fraction of the hip
#: joints' ``|x|``, so the hips stay free.
_PELVIS_CORE = 0.5


def _default_handles(V, regions, joints):
    handles = [Handle("head", regions["head"], center=joints["neck"])]
    pelvis = regions["pelvis"]
    core = pelvis[np.abs(V[pelvis, 0]) < _PELVIS_CORE * joints["left_hip"][0]]
    handles.append(Handle("pelvis", core, center=joints["pelvis"]))
    for side in ("left", "right"):
        for limb, (near, far, band, clearance) in _LIMB_HANDLES.items():
            ids = regions[f"{side}_{limb}"]
            a = joints[f"{side}_{near}"]
            if band is not None:
                ab = joints[f"{side}_{far}"] - a
                t = (V[ids] - a) @ ab / (ab @ ab)
                ids = ids[(t >= band[0]) & (t <= band[1])]
            if clearance is not None:
                ids = ids[np.linalg.norm(V[ids] - a, axis=1) >= clearance]
            handles.append(Handle(f"{side}_{limb}", ids, center=a))
    return handles


def _leg_pose(side, hip_deg, knee_deg, ankle_deg):
    """Steps bending one leg: ankle, then knee, then hip (distal first)."""
    x = (1.0, 0.0, 0.0)
    return [
        {"handles": [f"{side}_foot"], "rotate": {"axis": x, "angle": ankle_deg}},
        {"handles": [f"{side}_shin", f"{side}_foot"], "rotate": {"axis": x, "angle": knee_deg}},
        {"handles": [f"{side}_thigh", f"{side}_shin", f"{side}_foot"],
         "rotate": {"axis": x, "angle": hip_deg}},
    ]


def _arm_pose(side, shoulder_deg, elbow_deg):
    """Steps swinging one arm about the x axis: elbow, then shoulder."""
    x = (1.0, 0.0, 0.0)
    return [
        {"handles": [f"{side}_forearm", f"{side}_hand"], "rotate": {"axis": x, "angle": elbow_deg}},
        {"handles": [f"{side}_upper_arm", f"{side}_forearm", f"{side}_hand"],
         "rotate": {"axis": x, "angle": shoulder_deg}},
    ]


def _crouch(j, drop):
    """Knees forward, pelvis down by ``drop`` metres, feet planted, trunk leaning forward."""
    thigh = np.linalg.norm(j["left_knee"] - j["left_hip"])
    shin = np.linalg.norm(j["left_ankle"] - j["left_knee"])
    reach = np.linalg.norm(j["left_hip"] - j["left_ankle"]) - drop
    # triangle hip-knee-ankle with the hip straight above the ankle
    hip = np.degrees(np.arccos((thigh ** 2 + reach ** 2 - shin ** 2) / (2 * thigh * reach)))
    ankle = np.degrees(np.arccos((shin ** 2 + reach ** 2 - thigh ** 2) / (2 * shin * reach)))
    x = (1.0, 0.0, 0.0)
    down = (0.0, -float(drop), 0.0)
    upper = ["pelvis", "head"] + [f"{s}_{p}" for s in ("left", "right")
                                  for p in ("upper_arm", "forearm", "hand")]
    steps = [{"handles": upper, "rotate": {"axis": x, "angle": 10.0}, "translate": down}]
    for side in ("left", "right"):
        steps.append({"handles": [f"{side}_shin"], "rotate": {
            "axis": x, "angle": round(float(ankle), 3), "center": _point(j[f"{side}_ankle"])}})
        steps.append({"handles": [f"{side}_thigh"], "rotate": {"axis": x, "angle": round(-float(hip), 3)},
                      "translate": down})
    return steps


def _point(p):
    return tuple(round(float(c), 6) for c in p)


def _example_poses(j):
    return [
        {"name": "left_step", "steps": _leg_pose("left", -30.0, 35.0, -10.0)
         + _leg_pose("right", 12.0, 5.0, 0.0)},
        {"name": "right_step", "steps": _leg_pose("right", -30.0, 35.0, -10.0)
         + _leg_pose("left", 12.0, 5.0, 0.0)},
        {"name": "left_arm_swing", "steps": _arm_pose("left", -30.0, -20.0) + _arm_pose("right", 20.0, 0.0)},
        {"name": "right_arm_swing", "steps": _arm_pose("right", -30.0, -20.0) + _arm_pose("left", 20.0, 0.0)},
        {"name": "crouch", "steps": _crouch(j, 0.12)},
    ]


def biped():
    """The generated biped character (deterministic; the geometry is cached per process).

    Returns
    -------
    Character
        Fresh objects on every call (the cached arrays are copied), a few thousand vertices.

    Examples
    --------
    >>> c = biped()                                            # doctest: +SKIP
    >>> Deformer(c.mesh, c.handles).deform(c.pose_matrices("left_step"))  # doctest: +SKIP
    """
    V, F, label, names, joints = _geometry()
    mesh = Mesh(V.copy(), F.copy(), name="biped")
    regions = {name: np.flatnonzero(label == k) for k, name in enumerate(names)}
    for side in ("left", "right"):
        for limb, parts in (("arm", ("upper_arm", "forearm", "hand")), ("leg", ("thigh", "shin", "foot"))):
            regions[f"{side}_{limb}"] = np.sort(np.concatenate([regions[f"{side}_{p}"] for p in parts]))
    joints = {k: v.copy() for k, v in joints.items()}
    return Character(mesh=mesh, regions=regions, handles=_default_handles(mesh.vertices, regions, joints),
                     joints=joints, poses=_example_poses(joints), leg_length=float(joints["left_hip"][1]))
