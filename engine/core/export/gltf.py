"""glTF 2.0 (``.glb`` / ``.gltf``): frames as morph targets, a few per node, normals, UVs (needs ``pygltflib``).

A morph target per frame on one mesh needs an ``N x N`` weights animation (one weight per
target per key), so the file grew with the square of the frame count. Here the frames are
cut into chunks of ``K`` consecutive frames (``targets_per_node``), each a mesh of its own on
a child node of one ``<name>`` node, and only one chunk is shown at a time:

* every chunk mesh shares the base attributes, frame 0's ``POSITION`` and ``NORMAL``, the
  ``TEXCOORD_0`` and the indices; its targets are its frames' displacements from frame 0
  (``POSITION`` and ``NORMAL``), and its weights animation is one-hot at its own key times;
* consecutive chunks share one frame (chunk ``c`` holds frames ``c(K-1) .. c(K-1)+K-1``), so
  the interpolation from a chunk's last-but-one frame to the next chunk's first stays inside
  one mesh; the shared frame's target is one accessor pair, referenced by both chunks;
* a ``STEP`` animation of each chunk node's ``scale`` (1 while it plays, 0 otherwise) switches
  chunks at their shared frame. Without animation only chunk 0 shows (frame 0).

The size is therefore linear in the frame count: ``N`` targets (a ``POSITION`` and a
``NORMAL`` displacement per vertex each) and about ``N K`` weights. At most two weights are
non-zero at any time (one with ``"STEP"``), so players that apply only a few targets at once
(three.js without morph textures: 8, 4 with normals) play it too. Morph targets, node
``scale`` and ``weights`` animations are core glTF 2.0: three.js, Blender and the Khronos
validator read them (tests/core/export/test_export_gltf.py plays the files in three.js and Blender).
"""

from pathlib import Path

import numpy as np

from engine.core.geometry.corners import split_corners, vertex_normals
from engine.core.export.common import MESH_NAME, START_FRAME, checked_frames, checked_uv
from engine.errors import ExportError

#: Morph targets per chunk node: few enough for any player, enough to keep the node count low.
TARGETS_PER_NODE = 16
_INTERPOLATIONS = ("LINEAR", "STEP")


def export_gltf(path, faces, frames_vertices, fps, start_frame=START_FRAME, uv=None, name=None,
                interpolation="LINEAR", loop=False, targets_per_node=TARGETS_PER_NODE):
    """glTF 2.0 with the frames as morph targets in chunks of nodes (see the module docstring).

    Frame ``k`` plays at time ``k / fps`` seconds. Vertices are split where corners have
    different UVs (glTF attributes are per vertex); normals are each frame's area-weighted
    vertex normals (:func:`engine.core.geometry.corners.vertex_normals`), so split vertices share them
    and seams stay smooth. ``.glb`` writes a binary container, ``.gltf`` JSON with the buffer
    embedded as a data URI.

    Parameters
    ----------
    path, faces, frames_vertices, fps
        As for :func:`engine.core.export.export`.
    start_frame : int
        The frame number of time 0, recorded in the animation's ``extras`` (glTF times are in
        seconds and start at 0); default :data:`~engine.core.export.common.START_FRAME`.
    uv : (m,3,2) array_like of float, optional
        Texture coordinates per face corner, ``v`` up from the bottom; written as
        ``TEXCOORD_0`` with glTF's ``v`` down from the top.
    name : str, optional
        Name of the node, meshes and animation; default :data:`~engine.core.export.common.MESH_NAME`.
    interpolation : {"LINEAR", "STEP"}
        ``"LINEAR"`` blends consecutive frames between key times, so playback at any rate is
        smooth; ``"STEP"`` holds each frame.
    loop : bool
        Add frame 0 again at time ``N / fps``, so the clip's last frame interpolates back to
        the first and a player looping the clip (duration ``N / fps``) shows no jump.
    targets_per_node : int
        ``K``, at least 2.

    Returns ``[path]`` as a :class:`pathlib.Path`; raises :class:`~engine.errors.ExportError`
    (``export_format_unsupported``, ``export_bad_option``, ``export_bad_uv`` or a frames, faces
    or fps code) before writing anything.
    """
    import pygltflib as gl

    F, frames, fps = checked_frames(faces, frames_vertices, fps)
    uv = checked_uv(uv, F)
    out = Path(path)
    if out.suffix.lower() not in (".glb", ".gltf"):
        raise ExportError(f"a glTF file must end in .glb or .gltf, got '{out.name}'",
                          code="export_format_unsupported")
    if interpolation not in _INTERPOLATIONS:
        raise ExportError(f"interpolation must be 'LINEAR' or 'STEP', got {interpolation!r}",
                          code="export_bad_option")
    if not isinstance(targets_per_node, (int, np.integer)) or targets_per_node < 2:
        raise ExportError(f"targets_per_node must be an integer of at least 2, got {targets_per_node!r}",
                          code="export_bad_option")
    name = name or MESH_NAME
    shown = np.arange(len(frames) + bool(loop)) % len(frames)  # the frame at each key time
    times = np.arange(len(shown)) / fps
    ids, split_faces, texcoords = (split_corners(F, uv) if uv is not None else
                                   (np.arange(frames.shape[1]), F, []))
    positions = frames[:, ids]
    normals = np.stack([vertex_normals(V, F)[ids] for V in frames])

    blob = _Blob(gl)
    base = gl.Attributes(POSITION=blob.add(positions[0], gl.ARRAY_BUFFER, bounds=True),
                         NORMAL=blob.add(normals[0], gl.ARRAY_BUFFER))
    if uv is not None:
        st = texcoords[0]
        base.TEXCOORD_0 = blob.add(np.column_stack([st[:, 0], 1.0 - st[:, 1]]), gl.ARRAY_BUFFER)
    indices = blob.add(split_faces.astype(np.uint32).ravel(), gl.ELEMENT_ARRAY_BUFFER)
    # one target per frame, referenced by every chunk that shows the frame (a chunk's last
    # frame is the next one's first; a loop ends on frame 0 again)
    targets = [gl.Attributes(POSITION=blob.add(P - positions[0], gl.ARRAY_BUFFER, bounds=True),
                             NORMAL=blob.add(N - normals[0], gl.ARRAY_BUFFER)) for P, N in zip(positions, normals)]
    chunks = _chunks(len(shown), targets_per_node - 1)
    # a plain grey material: players show the same surface, and readers keep TEXCOORD_0 (trimesh
    # reads UVs of primitives with a material only)
    material = gl.Material(name=name, pbrMetallicRoughness=gl.PbrMetallicRoughness(
        baseColorFactor=[0.8, 0.8, 0.8, 1.0], metallicFactor=0.0, roughnessFactor=0.8))
    doc = gl.GLTF2(scene=0, scenes=[gl.Scene(nodes=[0])], materials=[material],
                   nodes=[gl.Node(name=name, children=list(range(1, len(chunks) + 1)))])
    samplers, channels = [], []
    for c, J in enumerate(chunks):
        primitive = gl.Primitive(attributes=base, indices=indices, material=0,
                                 targets=[targets[j] for j in shown[J]])
        doc.meshes.append(gl.Mesh(primitives=[primitive], weights=[0.0] * len(J), name=f"{name}_{c}",
                                  extras={"targetNames": [f"frame_{start_frame + j}" for j in shown[J]]}))
        doc.nodes.append(gl.Node(mesh=c, name=f"{name}_{c}", scale=[1.0 if c == 0 else 0.0] * 3))
        animated = (("weights", interpolation, times[J], np.eye(len(J)).ravel()),
                    ("scale", "STEP", *_visibility(times, J, first=c == 0, last=c == len(chunks) - 1)))
        for target, mode, key_times, values in animated:
            samplers.append(gl.AnimationSampler(input=blob.add(key_times, bounds=True), output=blob.add(values),
                                                interpolation=mode))
            channels.append(gl.AnimationChannel(sampler=len(samplers) - 1,
                                                target=gl.AnimationChannelTarget(node=c + 1, path=target)))
    doc.animations.append(gl.Animation(samplers=samplers, channels=channels, name=name,
                                       extras={"fps": fps, "start_frame": start_frame, "frames": len(frames),
                                               "loop": bool(loop)}))
    blob.attach(doc)
    if out.suffix.lower() == ".gltf":
        doc.convert_buffers(gl.BufferFormat.DATAURI)
    doc.save(str(out))
    return [out]


def _chunks(count, stride):
    """Key ids of each chunk: ``stride + 1`` consecutive keys, consecutive chunks sharing one."""
    starts = range(0, max(count - 1, 1), stride)
    return [np.arange(s, min(s + stride, count - 1) + 1) for s in starts]


def _visibility(times, J, first, last):
    """``(key times (k,), scales (k,3))`` of a chunk's ``STEP`` visibility: scale 1 from its first
    frame until its last (the next chunk's first), 0 before and after."""
    keys = ([(0.0, 0.0)] if not first else []) + [(times[J[0]], 1.0)] + ([(times[J[-1]], 0.0)] if not last else [])
    key_times, scales = np.array(keys).T
    return key_times, np.repeat(scales[:, None], 3, axis=1)


class _Blob:
    """The binary buffer of a glTF document, with a buffer view and an accessor per array."""

    def __init__(self, gl):
        self.gl, self.data, self.views, self.accessors = gl, bytearray(), [], []

    def add(self, array, target=None, bounds=False):
        """Append ``array`` (``(k,)`` scalars, ``(k,2)`` or ``(k,3)`` vectors; uint32 stays, the rest
        becomes float32); returns its accessor's index. ``bounds`` records ``min``/``max``."""
        gl = self.gl
        data = np.ascontiguousarray(array if array.dtype == np.uint32 else array.astype(np.float32))
        flat = data.reshape(len(data), -1)
        self.views.append(gl.BufferView(buffer=0, byteOffset=len(self.data), byteLength=data.nbytes, target=target))
        self.data.extend(data.tobytes())
        extent = {"min": flat.min(axis=0).tolist(), "max": flat.max(axis=0).tolist()} if bounds else {}
        self.accessors.append(gl.Accessor(
            bufferView=len(self.views) - 1, count=len(flat), **extent,
            componentType=gl.UNSIGNED_INT if data.dtype == np.uint32 else gl.FLOAT,
            type={1: gl.SCALAR, 2: gl.VEC2, 3: gl.VEC3}[flat.shape[1]]))
        return len(self.accessors) - 1

    def attach(self, doc):
        doc.bufferViews, doc.accessors = self.views, self.accessors
        doc.buffers = [self.gl.Buffer(byteLength=len(self.data))]
        doc.set_binary_blob(bytes(self.data))
