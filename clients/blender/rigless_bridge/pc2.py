"""PC2 point caches (the format Blender's Mesh Cache modifier reads): write and read.

Layout, little-endian: ``b"POINTCACHE2\\0"``, int32 version (1), int32 point count, float32
start frame, float32 sample rate (frames per sample), int32 sample count, then float32 xyz for
every point of every sample.
"""

import struct

import numpy as np

MAGIC = b"POINTCACHE2\0"
_HEADER = struct.Struct("<iiffi")


def write_pc2(path, frames, start_frame=1.0, sample_rate=1.0):
    """Write ``frames (N,n,3)`` (positions per sample) to ``path``; returns ``path``."""
    P = np.ascontiguousarray(frames, dtype="<f4")
    if P.ndim != 3 or P.shape[2] != 3 or P.shape[0] < 1:
        raise ValueError(f"frames must be (samples, points, 3), got shape {P.shape}")
    with open(path, "wb") as f:
        f.write(MAGIC + _HEADER.pack(1, P.shape[1], float(start_frame), float(sample_rate), P.shape[0]))
        f.write(P.tobytes())
    return path


def read_pc2(path):
    """``(frames (N,n,3) float32, start_frame, sample_rate)`` from a PC2 file."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:len(MAGIC)] != MAGIC:
        raise ValueError(f"{path} is not a PC2 file")
    version, points, start, rate, samples = _HEADER.unpack_from(data, len(MAGIC))
    offset = len(MAGIC) + _HEADER.size
    P = np.frombuffer(data, dtype="<f4", count=samples * points * 3, offset=offset)
    return P.reshape(samples, points, 3), start, rate
