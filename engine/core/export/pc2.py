"""PointCache2 (``.pc2``): every frame's positions in one flat float32 file."""

import struct
from pathlib import Path

from engine.core.export.common import START_FRAME, checked_frames, checked_uv


def export_pc2(path, faces, frames_vertices, fps, start_frame=START_FRAME, sample_rate=1.0, uv=None, name=None):
    """A PointCache2 file (3ds Max's Point Cache 2, Blender's Mesh Cache modifier).

    Layout, little-endian: ``char[12] "POINTCACHE2\\0"``, ``int32`` version 1, ``int32``
    points per sample, ``float32`` start frame, ``float32`` sample rate (frames between
    samples), ``int32`` sample count, then ``float32`` x, y, z per point per sample. The
    format stores no faces (pair it with an OBJ of the same vertex order) and no frame rate:
    ``fps`` is checked but the reading application's scene rate applies. ``start_frame``
    defaults to :data:`~engine.core.export.common.START_FRAME`; ``uv`` and ``name`` are
    accepted for every writer's shared call, checked, and not stored (PC2 holds positions only).

    Returns
    -------
    list of pathlib.Path
    """
    F, frames, _ = checked_frames(faces, frames_vertices, fps)
    checked_uv(uv, F)
    out = Path(path)
    header = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, frames.shape[1], float(start_frame),
                         float(sample_rate), frames.shape[0])
    out.write_bytes(header + frames.astype("<f4").tobytes())
    return [out]
