"""Motion clips: joint motion read from BVH and glTF files, and its joints named after the rig's.

A :class:`Clip` is a skeleton's motion sampled at a fixed rate: per frame, every joint's world
position and rotation in the file's own units and axes (y up in both formats), plus the rest
pose the rotations are relative to. BVH files are read with ``bvhio`` (its parser and Euler
conversion; the world placement is one forward-kinematics pass here, ``world_j = world_parent
T(offset_j) R_j``, the BVH rule); glTF/VRM animations by sampling each node's translation,
rotation and scale channels (``LINEAR``, ``STEP`` or ``CUBICSPLINE``) at the clip's rate, the
rest pose being the file's bind pose as :mod:`engine.core.geometry.gltfread` places it (the
skins' joints at their bind matrices, the nodes' own TRS elsewhere), the pose the character was
skinned in and loads in: Blender writes an animation's current frame into the nodes, and
rotations relative to that frame played a walk backwards on its own character.

Joint names follow many conventions; :func:`joint_map` matches them to the rig's joints
(:mod:`engine.core.rigging.joints`: ``pelvis``, ``spine``, ``chest``, ``neck``, ``{left,right}_{hip,
knee,ankle,toe,shoulder,elbow,wrist}``, plus ``head``, the head's own pivot, which the rig does
not place) with the skin reader's normaliser (:func:`engine.core.rigging.skinrig.bone_kind`: Mixamo,
VRM, CMU/3ds Max, Poser, Blender ``.L``/``.R``, Kenney ``leg-left``; a sided ``shoulder`` is the
clavicle where the side also has an upper arm, a sided ``leg`` the shin where it also has a
thigh). Of several joints of one kind and side the one nearest the root counts (of those as
near, one that turns against its parent over one that only rides with it), except that
the spine's nearest joint is ``spine`` and its farthest ``chest``; with no hips-like name, the
joint both thighs hang from is the ``pelvis``. The tables are in
``docs/retarget.md``.
"""

import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from engine.core.checks import MAX_FPS
from engine.core.rigging import skinrig
from engine.core.geometry.skin import Skin
from engine.core.poses.rotations import nearest_rotations
from engine.errors import ClipError

#: File suffixes :func:`read_clip` reads.
BVH_SUFFIXES = (".bvh",)
GLTF_SUFFIXES = (".glb", ".gltf", ".vrm")
#: Rig joints a clip may drive.
TRUNK_JOINTS = ("pelvis", "spine", "chest", "neck", "head")
LIMB_JOINTS = ("hip", "knee", "ankle", "toe", "shoulder", "elbow", "wrist")
RIG_JOINTS = TRUNK_JOINTS + tuple(f"{side}_{j}" for side in ("left", "right") for j in LIMB_JOINTS)
#: Joints a clip must map for a retarget: the root and both legs.
REQUIRED_JOINTS = ("pelvis",) + tuple(f"{side}_{j}" for side in ("left", "right") for j in ("hip", "knee", "ankle"))
#: Rig joint of each bone kind of :func:`engine.core.rigging.skinrig.bone_kind` (sided kinds get the side).
KIND_JOINTS = {"hips": "pelvis", "neck": "neck", "head": "head", "thigh": "hip", "shin": "knee", "foot": "ankle",
               "toe": "toe", "upper_arm": "shoulder", "forearm": "elbow", "hand": "wrist"}


@dataclass
class Clip:
    """A skeleton's motion, sampled at ``fps``, in the file's units and axes.

    Attributes
    ----------
    names : list of str
        ``(k,)`` joint names as the file gives them.
    parents : (k,) int64 array
        Parent joint index, ``-1`` for a root; parents come before their children.
    fps : float
        Frames per second.
    positions : (N,k,3) float64 array
        World joint positions per frame, file units.
    rotations : (N,k,3,3) float64 array
        World joint rotations per frame.
    rest_positions : (k,3) float64 array
    rest_rotations : (k,3,3) float64 array
        The rest pose (BVH: every channel zero, so rotations are the identity; glTF: the
        nodes' own TRS). A joint's motion is its rotation relative to this.
    up : (3,) float64 array
        The file's up axis (``+y`` for BVH and glTF).
    take : str
        The animation's name (a BVH file has one take, its file stem).
    humanoid : dict of str to str
        A VRM file's humanoid map, bone name (``hips``, ``leftUpperLeg``, ...) -> joint name.
    """

    names: list
    parents: np.ndarray
    fps: float
    positions: np.ndarray
    rotations: np.ndarray
    rest_positions: np.ndarray
    rest_rotations: np.ndarray
    up: np.ndarray
    take: str = ""
    humanoid: dict = field(default_factory=dict)

    @property
    def frames(self):
        return len(self.positions)

    @property
    def duration(self):
        """Seconds from the first frame to the last."""
        return (self.frames - 1) / self.fps

    @property
    def times(self):
        """``(N,)`` seconds of each frame."""
        return np.arange(self.frames) / self.fps

    def resampled(self, fps=None, start=None, end=None):
        """The clip between ``start`` and ``end`` seconds (default all of it) at ``fps`` (default
        its own): positions interpolated linearly, rotations by normalised quaternion blending
        between the two nearest frames.

        Raises
        ------
        engine.errors.ClipError
            ``clip_bad_range`` for an ``fps`` not in ``(0, MAX_FPS]`` or a range outside the clip or empty;
            ``clip_too_short`` for a clip of one frame, or a range shorter than one frame at ``fps``.
        """
        if self.frames < 2:
            raise ClipError(f"take '{self.take}' holds a single frame: a pose, not a motion (a clip needs two "
                            "frames or more)", code="clip_too_short")
        fps = self.fps if fps is None else float(fps)
        start = 0.0 if start is None else float(start)
        end = self.duration if end is None else float(end)
        if not (np.isfinite(fps) and 0 < fps <= MAX_FPS):
            raise ClipError(f"fps must be positive and at most {MAX_FPS:g}, got {fps}", code="clip_bad_range")
        if not (np.isfinite(start) and np.isfinite(end) and 0 <= start < end <= self.duration + 1e-9):
            raise ClipError(f"start and end must satisfy 0 <= start < end <= {self.duration:.3f} s "
                            f"(the clip's length), got {start} and {end}", code="clip_bad_range")
        if fps == self.fps and start == 0 and end >= self.duration - 1e-9:
            return self
        times = start + np.arange(int(np.floor((end - start) * fps + 1e-9)) + 1) / fps
        if len(times) < 2:
            raise ClipError(f"take '{self.take}' from {start:.3f} to {end:.3f} s is shorter than one frame at {fps:g} "
                            "frames a second: it would play as a single pose (ask for a higher fps, or a longer "
                            "range)", code="clip_too_short")
        u = np.clip(times * self.fps, 0, self.frames - 1)
        i = np.minimum(np.floor(u).astype(np.int64), self.frames - 2) if self.frames > 1 else np.zeros(len(u), int)
        j = np.minimum(i + 1, self.frames - 1)
        a = (u - i)[:, None, None]
        positions = (1 - a) * self.positions[i] + a * self.positions[j]
        k = len(self.names)
        q = Rotation.from_matrix(self.rotations.reshape(-1, 3, 3)).as_quat().reshape(-1, k, 4)
        qi, qj = q[i], q[j]
        blend = (1 - a) * qi + a * _short_way(qi, qj)
        blend /= np.linalg.norm(blend, axis=2, keepdims=True)
        rotations = Rotation.from_quat(blend.reshape(-1, 4)).as_matrix().reshape(-1, k, 3, 3)
        return replace(self, fps=fps, positions=positions, rotations=rotations)


def read_clip(path, take=None, fps=None, start=None, end=None):
    """Read a motion clip from a ``.bvh``, ``.glb``, ``.gltf`` or ``.vrm`` file.

    Parameters
    ----------
    path : str or os.PathLike
    take : str, optional
        The glTF animation's name (default the file's first); a BVH file's only take is its stem.
    fps : float, optional
        Resample to this rate; default the file's own (a BVH's frame time; glTF: 30).
    start, end : float, optional
        Seconds: keep this part of the take (default all of it).

    Returns
    -------
    Clip

    Raises
    ------
    engine.errors.ClipError
        ``clip_file_not_found``, ``clip_format_unsupported``, ``clip_parse_error``,
        ``clip_unknown_take`` (with the file's takes in the message), ``clip_bad_range``.
    """
    path, suffix = _clip_file(path)
    if suffix in BVH_SUFFIXES:
        if take not in (None, path.stem):
            raise ClipError(f"a BVH file has one take, '{path.stem}', not '{take}'", code="clip_unknown_take")
        clip = _parsed(path, "BVH", _read_bvh, path)
    else:
        clip = _parsed(path, "glTF", _read_gltf, path, take, GLTF_FPS if fps is None else float(fps))
    return clip.resampled(fps, start, end)


def _parsed(path, kind, read, *args):
    """``read(*args)``, any failure but a :class:`ClipError` of its own being the user's file's:
    ``clip_parse_error`` (a malformed file breaks a reader in ways no check foresees)."""
    try:
        return read(*args)
    except ClipError:
        raise
    except Exception as e:
        raise ClipError(f"cannot parse '{Path(path).name}' as {kind}: {type(e).__name__}: {e}",
                        code="clip_parse_error") from e


def takes(path):
    """The names of the takes in a clip file: a glTF file's animations in order, a BVH's stem.
    Raises :class:`engine.errors.ClipError` as :func:`read_clip` does for the file."""
    path, suffix = _clip_file(path)
    if suffix in BVH_SUFFIXES:
        return [path.stem]
    return _parsed(path, "glTF", lambda: [name for name, _ in _gltf_animations(_document(path).gltf)])


def _clip_file(path):
    """``(path, suffix)`` of a clip file :func:`read_clip` reads; else ``clip_format_unsupported``
    (FBX with how to convert it) or ``clip_file_not_found``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in BVH_SUFFIXES + GLTF_SUFFIXES:
        hint = (": FBX motion (Mixamo's downloads) reads once converted, e.g. in Blender File > Import > FBX, "
                "then File > Export > glTF 2.0 with Animation on" if suffix == ".fbx" else "")
        raise ClipError(f"cannot read a motion clip from '{path.name}': use one of "
                        f"{list(BVH_SUFFIXES + GLTF_SUFFIXES)}{hint}", code="clip_format_unsupported")
    if not path.is_file():
        raise ClipError(f"no clip file '{path}'", code="clip_file_not_found")
    return path, suffix


def joint_map(clip, map=None):
    """Match a clip's joints to the rig's joints by name conventions (see the module docstring).

    Parameters
    ----------
    clip : Clip
        Its names, parents (for the joint nearest the root) and VRM ``humanoid`` map.
    map : dict of str to str, optional
        ``{clip joint: rig joint}`` overrides, applied after the conventions (an override
        takes the rig joint from whichever clip joint the conventions gave it).

    Returns
    -------
    dict of str to str
        ``{rig joint: clip joint}`` for every rig joint (:data:`RIG_JOINTS`) found.

    Raises
    ------
    engine.errors.ClipError
        ``clip_bad_map`` for an override naming a joint the clip lacks or no rig joint.
    """
    names = list(clip.names)
    kinds, sides = skinrig.bone_kinds(Skin(names, clip.parents, None, None, None, dict(clip.humanoid)),
                                      clip.rest_positions)
    depth = skinrig.joint_depths(clip.parents)
    found = {}
    apart = _apart_pairs(clip, kinds, sides)
    riding = _riding(clip)
    for kind, side in sorted(set(zip(kinds, sides)) - {(None, None)}, key=str):
        ids = np.flatnonzero((kinds == kind) & (sides == side) & apart)
        if not len(ids):
            continue
        ids = ids[depth[ids] == depth[ids].min()] if kind != "spine" else ids
        if (~riding[ids]).any():
            ids = ids[~riding[ids]]
        nearest = int(ids[np.argmin(depth[ids])])
        if kind == "spine":
            found["spine"], found["chest"] = names[nearest], names[int(ids[np.argmax(depth[ids])])]
        elif kind in KIND_JOINTS:
            found[f"{side}_{KIND_JOINTS[kind]}" if side else KIND_JOINTS[kind]] = names[nearest]
    if found.get("spine") == found.get("chest"):
        found.pop("spine", None)
    for clip_joint, rig_joint in (map or {}).items():
        if clip_joint not in names:
            raise ClipError(f"map names clip joint '{clip_joint}', which the clip lacks; its joints are "
                            f"{names}", code="clip_bad_map")
        if rig_joint not in RIG_JOINTS:
            raise ClipError(f"map sends '{clip_joint}' to '{rig_joint}', not a rig joint; they are "
                            f"{list(RIG_JOINTS)}", code="clip_bad_map")
        found = {r: c for r, c in found.items() if c != clip_joint}
        found[rig_joint] = clip_joint
    return {joint: found[joint] for joint in RIG_JOINTS if joint in found}


#: A joint whose rotation relative to its parent's varies by less than this (degrees, about: the
#: largest change of a matrix entry, in radians) over a clip rides with its parent.
RIDING_DEG = 0.5


def _riding(clip):
    """``(J,)`` bool: joints that turn with their parent in every frame (within
    :data:`RIDING_DEG`), helpers that stand for no joint of their own where a sibling of their
    kind does turn (RobotExpressive's ``LegL``, a twin of its thigh beside the real knee
    ``LowerLegL``: mapped to the knee, it kept the knee straight through a run). A clip of one
    frame, whose motion says nothing, has none."""
    parents = np.asarray(clip.parents)
    out = np.zeros(len(parents), dtype=bool)
    if clip.frames < 2:
        return out
    child = np.flatnonzero(parents >= 0)
    R = clip.rotations
    relative = np.swapaxes(R[:, parents[child]], -1, -2) @ R[:, child]        # (N,c,3,3) in the parent
    out[child] = np.ptp(relative.reshape(len(R), len(child), 9), axis=0).max(axis=1) <= np.radians(RIDING_DEG)
    return out


def _apart_pairs(clip, kinds, sides):
    """``(J,)`` bool: joints that may stand for their kind. A sided joint that rests where a
    joint of its kind on the other side rests is left out when its side has another of that
    kind that does not (MakeHuman's MHX ``__UpLeg_L`` and ``__UpLeg_R``, helpers on the
    midline above the real ``UpLeg_L`` and ``UpLeg_R``): a pair with no width gives no left
    and right."""
    X = clip.rest_positions
    size = max(float(np.ptp(X, axis=0).max()), 1e-300)
    sided = np.flatnonzero(sides != None)   # noqa: E711 (an object array)
    together = np.zeros(len(X), dtype=bool)
    for j in sided:
        others = sided[(kinds[sided] == kinds[j]) & (sides[sided] != sides[j])]
        together[j] = len(others) > 0 and np.linalg.norm(X[others] - X[j], axis=1).min() < 1e-6 * size
    keep = np.ones(len(X), dtype=bool)
    for j in np.flatnonzero(together):
        group = (kinds == kinds[j]) & (sides == sides[j])
        keep[j] = not (group & ~together).any()
    return keep


def _read_bvh(path):
    """A BVH file's clip at its own frame rate (see the module docstring)."""
    with warnings.catch_warnings():  # bvhio imports PyGLM by its old name, which PyGLM now warns about
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        import bvhio

    _check_bvh_layout(path)
    try:
        bvh = bvhio.readAsBvh(str(path))
    except (SyntaxError, ValueError, IndexError) as e:
        raise ClipError(f"cannot parse '{path.name}' as BVH: {e.args[0] if e.args else e}",
                        code="clip_parse_error")
    joints, parents = [], []
    stack = [(bvh.Root, -1)]
    while stack:
        joint, parent = stack.pop()
        parents.append(parent)
        me = len(joints)
        joints.append(joint)
        stack.extend((child, me) for child in reversed(joint.Children))
    N = len(bvh.Root.Keyframes)
    if N == 0 or not 0 < bvh.FrameTime < np.inf:
        raise ClipError(f"'{path.name}' has no frames or no frame time", code="clip_parse_error")
    local_t = np.array([[list(key.Position) for key in j.Keyframes] for j in joints]).transpose(1, 0, 2)
    local_q = np.array([[[key.Rotation.x, key.Rotation.y, key.Rotation.z, key.Rotation.w] for key in j.Keyframes]
                        for j in joints]).transpose(1, 0, 2)
    offsets = np.array([list(j.Offset) for j in joints], dtype=np.float64)
    for values, what in ((offsets[None], "an OFFSET"), (local_t, "a position channel"),
                         (local_q, "a rotation channel")):
        bad = ~np.isfinite(values).all(axis=-1)
        if bad.any():
            frame, joint = np.argwhere(bad)[0]
            where = "" if what == "an OFFSET" else f"frame {frame + 1}, "
            raise ClipError(f"'{path.name}' holds a value that is not a number (nan or inf) in {what}: "
                            f"{where}joint '{joints[joint].Name}'", code="clip_parse_error")
    local_r = Rotation.from_quat(local_q.reshape(-1, 4)).as_matrix().reshape(N, len(joints), 3, 3)
    positions, rotations = _forward(np.asarray(parents), local_t, local_r)
    rest_positions, rest_rotations = _forward(np.asarray(parents), offsets[None],
                                              np.broadcast_to(np.eye(3), (1, len(joints), 3, 3)))
    fps = 1.0 / bvh.FrameTime
    if abs(fps - round(fps)) < 1e-2:  # frame times are written to a few digits: .0083333 is 120 Hz
        fps = float(round(fps))
    clip = Clip([j.Name for j in joints], np.asarray(parents, dtype=np.int64), fps,
                positions, rotations, rest_positions[0], rest_rotations[0], np.array([0.0, 1.0, 0.0]), path.stem)
    return replace(clip, up=standing_up(clip))


#: A BVH whose spine leans further than this from +Y (degrees), at rest and over its frames, lies:
#: it stands on another axis (:func:`standing_up`).
LYING_SPINE_DEG = 45.0
#: Rig joints a clip's spine runs to from between its hips, the first one it maps.
TRUNK_JOINTS = ("neck", "chest", "spine", "head")


def standing_up(clip):
    """``(3,)`` the up a BVH ``clip`` stands on. A BVH says nothing of its axes and most are
    +Y up; one whose spine leans over :data:`LYING_SPINE_DEG` from +Y both at rest and on
    average over its frames (a Z-up export, standing along +z) stands on the coordinate axis
    nearest that average spine. A crawl keeps +Y (its rest pose stands), and so does a rest
    pose lying on its side over a standing motion (Bandai's). The spine runs from between the
    hips to the first trunk joint :func:`joint_map` finds of neck, chest, spine and head; a
    clip it cannot map keeps +Y."""
    up = clip.up / np.linalg.norm(clip.up)
    try:
        mapping = joint_map(clip)
    except ClipError:
        return up
    trunk = next((mapping[j] for j in TRUNK_JOINTS if j in mapping), None)
    if trunk is None or not all(f"{side}_hip" in mapping for side in ("left", "right")):
        return up
    hips = [clip.names.index(mapping[f"{side}_hip"]) for side in ("left", "right")]
    t = clip.names.index(trunk)
    leaning = np.cos(np.radians(LYING_SPINE_DEG))
    rest = clip.rest_positions[t] - clip.rest_positions[hips].mean(axis=0)
    moving = clip.positions[:, t] - clip.positions[:, hips].mean(axis=1)
    moving = (moving / np.maximum(np.linalg.norm(moving, axis=1, keepdims=True), 1e-300)).mean(axis=0)
    if rest @ up >= leaning * np.linalg.norm(rest) or moving @ up >= leaning * np.linalg.norm(moving):
        return up
    axis = int(np.argmax(np.abs(moving)))
    return np.eye(3)[axis] * np.sign(moving[axis])


def _check_bvh_layout(path):
    """Raise ``clip_parse_error`` unless ``path`` has a HIERARCHY whose braces close, a MOTION
    section with ``Frames:`` and ``Frame Time:``, and at least as many rows as it promises: the
    reader waits forever for the lines of a file cut short."""
    try:
        lines = [line.split() for line in Path(path).read_text().splitlines()]
    except (UnicodeDecodeError, OSError) as e:
        raise ClipError(f"cannot read '{path.name}' as BVH text: {e}", code="clip_parse_error")
    lines = [tokens for tokens in lines if tokens]
    motion = next((k for k, tokens in enumerate(lines) if tokens == ["MOTION"]), None)
    if motion is None:
        raise ClipError(f"'{path.name}' has no MOTION section: is it a BVH file, and whole?", code="clip_parse_error")
    braces = [t for tokens in lines[:motion] for t in tokens if t in ("{", "}")]
    if not braces or braces.count("{") != braces.count("}"):
        raise ClipError(f"'{path.name}': its HIERARCHY opens {braces.count('{')} blocks and closes "
                        f"{braces.count('}')}", code="clip_parse_error")
    header = lines[motion + 1:motion + 3]
    if len(header) < 2 or header[0][:1] != ["Frames:"] or header[1][:2] != ["Frame", "Time:"]:
        raise ClipError(f"'{path.name}': MOTION must start with 'Frames: N' and 'Frame Time: T'",
                        code="clip_parse_error")
    try:
        promised = int(header[0][1])
    except (IndexError, ValueError):
        raise ClipError(f"'{path.name}': 'Frames:' needs a whole number", code="clip_parse_error")
    rows = len(lines) - motion - 3
    if rows < promised:
        raise ClipError(f"'{path.name}' is cut short: it promises {promised} frames and holds {rows} "
                        f"(re-export it, or set 'Frames: {rows}')", code="clip_parse_error")


def _forward(parents, translations, rotations):
    """World positions ``(N,k,3)`` and rotations ``(N,k,3,3)`` from local ``translations (N,k,3)``
    and ``rotations (N,k,3,3)`` (parents before children): one pass over the joints."""
    P = np.empty(translations.shape)
    R = np.empty(np.broadcast_shapes(rotations.shape, translations.shape[:2] + (3, 3)))
    for j, p in enumerate(parents):
        if p < 0:
            P[:, j], R[:, j] = translations[:, j], rotations[:, j]
        else:
            P[:, j] = P[:, p] + np.einsum("nij,nj->ni", R[:, p], translations[:, j])
            R[:, j] = R[:, p] @ rotations[:, j]
    return P, R


#: Frames per second of a glTF clip unless told otherwise (glTF keys are times, not frames).
GLTF_FPS = 30.0


def _document(path):
    """The parsed glTF document of ``path`` (:class:`engine.core.geometry.gltfread.Document`)."""
    from engine.core.geometry.gltfread import Document

    try:
        doc = Document(Path(path))
    except (ValueError, KeyError, IndexError, UnicodeDecodeError) as e:  # JSON and chunk errors
        raise ClipError(f"cannot parse '{Path(path).name}' as glTF: {e}", code="clip_parse_error")
    doc.gltf.setdefault("animations", [])
    return doc


def _gltf_animations(gltf):
    """``[(name, animation)]`` with a name for every animation (``animation{i}`` when unnamed)."""
    return [(a.get("name") or f"animation{i}", a) for i, a in enumerate(gltf["animations"])]


def _read_gltf(path, take, fps):
    """The ``take`` animation of a glTF file sampled at ``fps`` (see the module docstring)."""
    from engine.core.geometry.gltfread import UnionJoints, humanoid_bones, local_matrix

    doc = _document(path)
    gltf = doc.gltf
    animations = _gltf_animations(gltf)
    if not animations:
        raise ClipError(f"'{path.name}' has no animations", code="clip_unknown_take")
    names = [name for name, _ in animations]
    if take is None:
        take = names[0]
    if take not in names:
        raise ClipError(f"'{path.name}' has no animation '{take}'; it has {names}", code="clip_unknown_take")
    animation = animations[names.index(take)][1]
    nodes = gltf["nodes"]
    world = doc.world_matrices()
    order = list(world)                           # every node of the scene, parents first
    index = {node: k for k, node in enumerate(order)}
    parent_of = doc.parents()
    parents = np.array([index.get(parent_of.get(node), -1) for node in order], dtype=np.int64)
    rest = np.stack([local_matrix(nodes[node]) for node in order])
    channels, end = {}, 0.0
    for channel in animation.get("channels", []):
        target = channel.get("target", {})
        if target.get("node") not in index or target.get("path") not in ("translation", "rotation", "scale"):
            continue
        sampler = animation["samplers"][channel["sampler"]]
        keys = doc.accessor(sampler["input"])[:, 0]
        channels[(index[target["node"]], target["path"])] = (keys, doc.accessor(sampler["output"]),
                                                              sampler.get("interpolation", "LINEAR"))
        end = max(end, float(keys[-1]))
    times = np.arange(int(np.floor(end * fps + 1e-9)) + 1) / fps
    N = len(times)
    scale = np.linalg.norm(rest[:, :3, :3], axis=1)                     # (k,3) column norms
    T = np.repeat(rest[None, :, :3, 3], N, axis=0)
    S = np.repeat(scale[None], N, axis=0)
    R = np.repeat((rest[:, :3, :3] / scale[:, None, :])[None], N, axis=0)
    for (k, kind), (keys, values, interpolation) in channels.items():
        sampled = _sample(keys, values, interpolation, times, kind == "rotation")
        if kind == "translation":
            T[:, k] = sampled
        elif kind == "scale":
            S[:, k] = sampled
        else:
            R[:, k] = Rotation.from_quat(sampled).as_matrix()
    positions, rotations = _forward(parents, T, R * S[:, :, None, :])
    bind = UnionJoints(doc, world)
    rest_world = np.stack([bind.bind_world(node) for node in order])    # a skin's joints at bind
    joint_names = [doc.node_name(node) for node in order]
    humanoid = {bone: joint_names[index[node]] for bone, node in humanoid_bones(gltf).items() if node in index}
    return Clip(joint_names, parents, fps, positions, nearest_rotations(rotations), rest_world[:, :3, 3],
                nearest_rotations(rest_world[:, :3, :3]), np.array([0.0, 1.0, 0.0]), take, humanoid)


def _sample(keys, values, interpolation, times, rotation):
    """``(N,w)`` channel values at ``times (N,)`` from key ``times (m,)`` and ``values``: glTF's
    STEP, LINEAR (normalised quaternion blend for rotations) or CUBICSPLINE (Hermite)."""
    m = len(keys)
    if interpolation == "CUBICSPLINE":  # each key holds (in-tangent, value, out-tangent)
        values = values.reshape(m, 3, -1)
        tangent_in, values, tangent_out = values[:, 0], values[:, 1], values[:, 2]
    i = np.clip(np.searchsorted(keys, times, side="right") - 1, 0, m - 1)
    j = np.minimum(i + 1, m - 1)
    span = np.where(j > i, keys[j] - keys[i], 1.0)
    u = np.clip((times - keys[i]) / span, 0.0, 1.0)[:, None]
    if interpolation == "STEP" or m == 1:
        out = values[i]
    elif interpolation == "CUBICSPLINE":
        u2, u3 = u * u, u * u * u
        d = span[:, None]
        out = ((2 * u3 - 3 * u2 + 1) * values[i] + d * (u3 - 2 * u2 + u) * tangent_out[i]
               + (-2 * u3 + 3 * u2) * values[j] + d * (u3 - u2) * tangent_in[j])
    else:
        b = _short_way(values[i], values[j]) if rotation else values[j]
        out = (1 - u) * values[i] + u * b
    if rotation:
        out = out / np.linalg.norm(out, axis=1, keepdims=True)
    return out


def _short_way(a, b):
    """Quaternions ``b (...,4)`` negated where they lie in the other hemisphere from ``a`` (``q``
    and ``-q`` are one rotation), so that blending ``a`` and ``b`` turns the short way round."""
    return np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -b, b)


