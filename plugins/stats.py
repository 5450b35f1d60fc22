"""Shipped statistics plugin: ``stats.distortion``, per-frame edge-length distortion to spot bad poses."""

import numpy as np

from engine.errors import ArgumentError

NAME = "stats"
VERSION = "1.0"


def edge_distortion(rest, frames, edges):
    """Relative edge-length change of every frame against rest.

    Parameters
    ----------
    rest : (n,3) array_like
    frames : (N,n,3) array_like
    edges : (e,2) int array

    Returns
    -------
    (N,e) array of ``|len_f - len_rest| / len_rest`` (degenerate rest edges count 0)
    """
    rest_len = np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)
    frame_len = np.linalg.norm(frames[:, edges[:, 0]] - frames[:, edges[:, 1]], axis=2)
    safe = np.where(rest_len > 0, rest_len, 1.0)
    return np.where(rest_len > 0, np.abs(frame_len - rest_len) / safe, 0.0)


def distortion(engine, args):
    """``stats.distortion {mesh, job?}``: ``{"frames", "max" (N,), "mean" (N,), "worst_frame",
    "worst_edge" [i, j], "worst"}`` for a job's frames, or else the mesh's last deformed pose."""
    mesh = engine.mesh(args.str("mesh"))
    if "job" in args:
        frames = engine.job_result(args.str("job")).get("vertices")
        if frames is None:
            raise ArgumentError(f"job '{args.str('job')}' has no vertices to measure", code="bad_argument")
    else:
        frames = (mesh.vertices if mesh.deformed is None else mesh.deformed)[None]
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 3 or frames.shape[1:] != mesh.vertices.shape:
        raise ArgumentError(f"frames of shape {frames.shape} do not belong to mesh '{mesh.name}' "
                            f"({len(mesh.vertices)} vertices)", code="bad_argument")
    edges = mesh.edges
    d = edge_distortion(mesh.vertices, frames, edges)
    frame, edge = np.unravel_index(np.argmax(d), d.shape)
    return {"frames": len(frames), "max": d.max(axis=1), "mean": d.mean(axis=1),
            "worst_frame": int(frame), "worst_edge": edges[edge].tolist(), "worst": float(d[frame, edge])}


def register(api):
    api.command("stats.distortion", timeout=60.0)(distortion)
