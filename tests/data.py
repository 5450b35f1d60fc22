"""Where the shared public test meshes live (``../shared/meshes`` beside the repo root)."""

from pathlib import Path

import pytest

SHARED_MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def shared_mesh_path(name):
    """Path of ``name`` in the shared meshes; skips the test when the folder is absent."""
    path = SHARED_MESHES / name
    if not path.exists():
        pytest.skip(f"shared mesh {name} not found at {SHARED_MESHES}")
    return path


def load_dmat(path):
    """Read a libigl ASCII or binary DMAT file as a ``(rows, cols)`` float array."""
    import numpy as np

    with open(path, "rb") as f:
        header = f.readline().split()
        cols, rows = int(header[0]), int(header[1])
        if cols == 0 and rows == 0:
            cols, rows = (int(x) for x in f.readline().split())
            data = np.frombuffer(f.read(8 * rows * cols), dtype="<f8")
        else:
            data = np.array(f.read().split(), dtype=float)
    return data.reshape(cols, rows).T
