"""glTF 2.0 (``.glb`` / ``.gltf``): one morph target per frame, animated weights (needs ``pygltflib``)."""

from pathlib import Path

import numpy as np

from engine.errors import ExportError
from engine.core.export.common import checked_frames


def export_gltf(path, faces, frames_vertices, fps, interpolation="LINEAR"):
    """glTF 2.0 with one morph target per frame and an animation of the node's ``weights``.

    The base mesh is frame 0; target ``k`` holds the displacements ``frames[k] - frames[0]``
    and the weights are one-hot at frame ``k`` (time ``k / fps`` seconds). With ``"LINEAR"``
    interpolation a player blends consecutive frames between key times, so playback at any
    rate is smooth (at most two targets are non-zero at once); ``"STEP"`` holds each frame.
    ``.glb`` writes a binary container, ``.gltf`` JSON with the buffer embedded as a data URI.

    Returns
    -------
    list of pathlib.Path
    """
    import pygltflib as gl

    F, frames, fps = checked_frames(faces, frames_vertices, fps)
    out = Path(path)
    if out.suffix.lower() not in (".glb", ".gltf"):
        raise ExportError(f"a glTF file must end in .glb or .gltf, got '{out.name}'",
                          code="export_format_unsupported")
    if interpolation not in ("LINEAR", "STEP"):
        raise ExportError(f"interpolation must be 'LINEAR' or 'STEP', got {interpolation!r}",
                          code="export_bad_option")
    n_frames = len(frames)
    base = frames[0].astype(np.float32)
    displacements = (frames.astype(np.float32) - base).astype(np.float32)
    times = (np.arange(n_frames) / fps).astype(np.float32)
    weights = np.eye(n_frames, dtype=np.float32)

    doc = gl.GLTF2(scene=0, scenes=[gl.Scene(nodes=[0])], nodes=[gl.Node(mesh=0, name="rigless")])
    blob = bytearray()

    def add(array, kind, target=None, bounds=False):
        """Append ``array`` as a buffer view and an accessor; returns the accessor's index."""
        data = np.ascontiguousarray(array)
        doc.bufferViews.append(gl.BufferView(buffer=0, byteOffset=len(blob), byteLength=data.nbytes,
                                             target=target))
        blob.extend(data.tobytes())
        component = gl.UNSIGNED_INT if data.dtype == np.uint32 else gl.FLOAT
        width = 3 if kind == gl.VEC3 else 1
        flat = data.reshape(-1, width)
        extent = {"min": flat.min(axis=0).tolist(), "max": flat.max(axis=0).tolist()} if bounds else {}
        doc.accessors.append(gl.Accessor(bufferView=len(doc.bufferViews) - 1, componentType=component,
                                         count=len(flat), type=kind, **extent))
        return len(doc.accessors) - 1

    indices = add(F.astype(np.uint32).ravel(), gl.SCALAR, gl.ELEMENT_ARRAY_BUFFER)
    position = add(base, gl.VEC3, gl.ARRAY_BUFFER, bounds=True)
    targets = [gl.Attributes(POSITION=add(d, gl.VEC3, gl.ARRAY_BUFFER, bounds=True)) for d in displacements]
    primitive = gl.Primitive(attributes=gl.Attributes(POSITION=position), indices=indices, targets=targets)
    doc.meshes.append(gl.Mesh(primitives=[primitive], weights=weights[0].tolist(), name="rigless"))
    sampler = gl.AnimationSampler(input=add(times, gl.SCALAR, bounds=True), output=add(weights, gl.SCALAR),
                                  interpolation=interpolation)
    channel = gl.AnimationChannel(sampler=0, target=gl.AnimationChannelTarget(node=0, path="weights"))
    doc.animations.append(gl.Animation(samplers=[sampler], channels=[channel], name="rigless"))
    doc.buffers.append(gl.Buffer(byteLength=len(blob)))
    doc.set_binary_blob(bytes(blob))
    if out.suffix.lower() == ".gltf":
        doc.convert_buffers(gl.BufferFormat.DATAURI)
    doc.save(str(out))
    return [out]
