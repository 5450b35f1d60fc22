"""Retargeting against linear blend skinning (issue 29): a skinned character's own animation
played by ``engine.retarget`` through its humanoid handles, and by the file's own skin weights.

Linear blend skinning is what a viewer shows: every vertex follows its joints' matrices,
``v' = sum_j w_j Delta_j(t) N_j B_j^-1 v``, with ``N_j`` and ``B_j`` the joint's node and bind
matrices (:class:`engine.core.skin.Skin`) and ``Delta_j(t)`` its motion relative to the file's
node pose (the clip's rest). The retarget sees only the clip's joints, never the weights. Per
clip: how far the retargeted surface is from the skinned one (mean and largest vertex distance,
fractions of the height), both surfaces' edge strain (largest and 99.9th percentile), the
retarget's knee correlation with the clip, and the time a frame of each.

Usage: .venv/bin/python bench/retarget.py [--character Michelle.glb] [--takes dance-01,Idle]
       [--fps 24] [--end 4] [--refine 2]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine import Deformer, Mesh, read_clip, retarget, rig_humanoid  # noqa: E402
from engine.core import walkmetrics  # noqa: E402

CHARACTERS = ROOT.parent / "shared" / "characters"


def skinned(mesh, clip):
    """``(N,n,3)`` the mesh skinned by its own weights to the clip's joint motion (same file)."""
    skin = mesh.skin
    ids = [clip.names.index(name) for name in skin.joint_names]
    R, P = clip.rotations[:, ids], clip.positions[:, ids]                   # (N,k,3,3), (N,k,3)
    Rr, Pr = clip.rest_rotations[ids], clip.rest_positions[ids]
    delta = np.tile(np.eye(4), R.shape[:2] + (1, 1))
    delta[..., :3, :3] = R @ np.swapaxes(Rr, 1, 2)[None]
    delta[..., :3, 3] = P - np.einsum("nkij,kj->nki", delta[..., :3, :3], Pr)
    placed = skin.node @ np.linalg.inv(skin.bind)                            # (k,4,4) rest skinning
    M = (delta @ placed[None])[..., :3, :].reshape(len(R), len(ids), 12)     # (N,k,12)
    W = skin.weights.tocsr()
    V = mesh.vertices
    out = np.empty((len(R), mesh.n_vertices, 3))
    for f in range(len(R)):
        A = np.asarray(W @ M[f]).reshape(-1, 3, 4)                           # per-vertex blended (3,4)
        out[f] = np.einsum("nij,nj->ni", A[:, :, :3], V) + A[:, :, 3]
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--character", default="Michelle.glb")
    parser.add_argument("--takes", default="dance-01,Idle")
    parser.add_argument("--fps", type=float, default=24.0)
    parser.add_argument("--end", type=float, default=4.0, help="seconds of each take (default 4)")
    parser.add_argument("--refine", type=int, default=2)
    args = parser.parse_args()
    path = CHARACTERS / args.character
    if not path.exists():
        sys.exit(f"{path} not found: the shared characters live beside the repository")
    mesh = Mesh.load(path)
    rig = rig_humanoid(mesh)
    deformer = Deformer(mesh, rig.handles)
    height = rig.frame.height
    print(f"{args.character}: {mesh.n_vertices} vertices, {len(mesh.skin.joint_names)} skin joints, "
          f"height {height:.3g}; refine {args.refine}, {args.fps:g} fps")
    print("| take | frames | mean / max distance (height) | strain retarget max / p99.9 | strain LBS max / p99.9 "
          "| knee correlation | retarget ms/frame | LBS ms/frame |")
    print("|---|---|---|---|---|---|---|---|")
    for take in args.takes.split(","):
        clip = read_clip(path, take=take, fps=args.fps)
        end = min(args.end, clip.duration)
        start = time.perf_counter()
        r = retarget(deformer, rig, clip, fps=args.fps, end=end, refine=args.refine)
        retarget_ms = 1e3 * (time.perf_counter() - start) / r.frames
        start = time.perf_counter()
        lbs = skinned(mesh, clip.resampled(args.fps, 0.0, end))
        lbs_ms = 1e3 * (time.perf_counter() - start) / len(lbs)
        distance = np.linalg.norm(r.vertices - lbs, axis=2) / height
        strain = [(walkmetrics.edge_strain(mesh, frames).max(), walkmetrics.edge_strain(mesh, frames, 99.9).max())
                  for frames in (r.vertices, lbs)]
        corr = "-" if r.knee_correlation is None else f"{r.knee_correlation:.3f}"
        print(f"| {take} | {r.frames} | {distance.mean():.4f} / {distance.max():.3f} | {strain[0][0]:.2f} / "
              f"{strain[0][1]:.2f} | {strain[1][0]:.2f} / {strain[1][1]:.2f} | {corr} | {retarget_ms:.0f} | "
              f"{lbs_ms:.1f} |")


if __name__ == "__main__":
    main()
