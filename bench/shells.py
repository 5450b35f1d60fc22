"""Many-shell benchmark (issue 27): how shells follow the body, and the per-frame cost against pinning them and a single shell.

Handles are five bands of the bounding box (feet, pelvis, chest, head; y up) on the largest
shell only, so the other shells are glued on or bound (:mod:`engine.core.geometry.shells`). Each
frame is a walk-like pose (everything forward, the left foot lifted and turned, the chest
leaning), different per frame. Three deformers are timed in turn within each run: the
default (shells follow), ``pin_unconstrained=True`` (the earlier only way to build such a
deformer: free shells pinned at rest) and a single-shell tube of about the same vertex count
with five bands of handles. ``refine 1 warm`` runs the frames in order as an animation does.
Times are medians over ``--frames`` frames, milliseconds; ratios are over the tube's.

The first table measures the default and the pinned deformer on frame 10 of that motion (the
body 20% of the height forward) and on a rigid turn of all handles (70 degrees and a
translation): the smallest shell-centroid travel over the median vertex travel, the share of
vertices in shells whose centroid travels less than 0.7 of it ("left behind"), the largest
growth of a glue edge (touching shells drifting apart) and the rigid turn's largest error, both
over the height.

Usage: .venv/bin/python bench/shells.py [--frames 30] [--meshes Madara_Uchiha.obj,RobotExpressive.glb]
"""

import argparse
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.deform import interleaved_ms  # noqa: E402
from engine.core.deformation.deformer import Deformer  # noqa: E402
from engine.core.rigging.handles import Handle  # noqa: E402
from engine.core.geometry.mesh import Mesh  # noqa: E402
from engine.core.geometry.shapes import tube  # noqa: E402
from engine.core.poses.transforms import Transform  # noqa: E402

CHARACTERS = ROOT.parent / "shared" / "characters"
MESHES = ["Madara_Uchiha.obj", "Adventurer.glb", "RobotExpressive.glb"]
#: Bands of the height: (name, low, high, side: +1 left half, -1 right half, 0 both).
BANDS = [("left_foot", 0.0, 0.06, 1), ("right_foot", 0.0, 0.06, -1), ("pelvis", 0.46, 0.52, 0),
         ("chest", 0.68, 0.74, 0), ("head", 0.93, 1.01, 0)]


def band_handles(mesh, up, side, within=None):
    """Handles on the height bands of :data:`BANDS`, restricted to the vertices ``within``."""
    V = mesh.vertices
    lo, hi = V.min(axis=0), V.max(axis=0)
    t = (V[:, up] - lo[up]) / (hi[up] - lo[up])
    half = np.sign(V[:, side] - 0.5 * (lo[side] + hi[side]))
    keep = np.ones(len(V), bool) if within is None else within
    handles = []
    for name, a, b, s in BANDS:
        ids = np.flatnonzero(keep & (t >= a) & (t <= b) & ((half == s) | (s == 0)))
        if len(ids):
            handles.append(Handle(name, ids))
    return handles


def pose(d, up, side, k):
    """Frame ``k`` of a walk-like motion (module docstring), as handle transforms."""
    V = d.mesh.vertices
    h = np.ptp(V[:, up])
    front = ({0, 1, 2} - {up, side}).pop()
    phase = np.sin(k / 4.0)
    turns = {"left_foot": (25.0 * phase, 0.08 * h * abs(phase)), "chest": (10.0 * phase, 0.0)}
    out = {}
    for name in d.handle_names:
        angle, lift = turns.get(name, (0.0, 0.0))
        out[name] = Transform(axis=np.eye(3)[side], angle=angle, center=d.centers[name],
                              translation=0.02 * k * h * np.eye(3)[front] + lift * np.eye(3)[up]).matrix()
    return out


def figures(d, up, side, refine):
    """``(min centroid travel / handle travel, share left behind, glue growth / h, rigid error / h)``,
    the travels' reference being the median travel of the handle vertices' targets."""
    mesh = d.mesh
    V, labels = mesh.vertices, mesh.component_labels
    h = np.ptp(V[:, up])
    transforms = pose(d, up, side, 10)
    targets = np.concatenate([np.linalg.norm(V[x.vertices] @ (transforms[x.name][:3, :3].T - np.eye(3))
                                             + transforms[x.name][:3, 3], axis=1) for x in d.handles])
    P = d.deform(transforms, refine=refine)
    count = np.bincount(labels)
    moved = np.linalg.norm(np.stack([np.bincount(labels, weights=(P - V)[:, k]) for k in range(3)], axis=1),
                           axis=1) / count
    ratio = moved / np.median(targets)
    glue = d.shells.glue
    rest = np.linalg.norm(V[glue[:, 0]] - V[glue[:, 1]], axis=1)
    growth = (np.linalg.norm(P[glue[:, 0]] - P[glue[:, 1]], axis=1) - rest).max(initial=0.0)
    M = Transform(axis=(1, 2, 0.5), angle=70.0, center=V.mean(axis=0), translation=(0.3 * h, 0.0, 0.1 * h)).matrix()
    rigid = d.deform({name: M for name in d.handle_names}, refine=refine)
    error = np.abs(rigid - (V @ M[:3, :3].T + M[:3, 3])).max()
    return ratio.min(), count[ratio < 0.7].sum() / len(V), growth / h, error / h


def character(name):
    """The mesh, its up and sideways axes, and two handle layouts: the bands over every shell
    they cross, and the bands on the largest shell only."""
    mesh = Mesh.load(CHARACTERS / name)
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    side = 0 if hi[0] - lo[0] >= hi[2] - lo[2] else 2
    body = mesh.component_labels == np.argmax(np.bincount(mesh.component_labels))
    return mesh, 1, side, {"bands": band_handles(mesh, 1, side), "body shell": band_handles(mesh, 1, side, body)}


def single_shell(n):
    """A closed tube of about ``n`` vertices along z, taller than wide, with the same bands."""
    resolution = max(int(np.sqrt(n / 8.0)), 3)
    mesh = tube(0.1, 1.0, resolution, max(round((n - 2) / resolution) - 1, 1))
    return mesh, 2, 0, band_handles(mesh, 2, 0)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--meshes", default=",".join(MESHES))
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    print(f"# shells benchmark, {os.cpu_count()} cores, {time.strftime('%Y-%m-%d')}, median of {args.frames} "
          "frames, the three deformers timed in turn\n")
    print("| mesh | handles | deformer | refine | min centroid / handle travel | left behind | glue growth / h "
          "| rigid turn error / h |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    for name in args.meshes.split(","):
        mesh, up, side, layouts = character(name)
        for layout, handles in layouts.items():
            for label, pin in (("follow", False), ("pinned", True)):
                d = Deformer(mesh, handles, pin_unconstrained=pin)
                for refine in (0, 2):
                    low, behind, growth, error = figures(d, up, side, refine)
                    print(f"| {name} | {layout} | {label} | {refine} | {low:.2f} | {100 * behind:.0f}% "
                          f"| {100 * growth:.2f}% | {error:.1e} |", flush=True)
    print()
    print("| mesh | vertices | shells | glue edges | carried | bound | tube vertices | path | follow ms "
          "| pinned ms | tube ms | follow / tube | pinned / tube | follow precompute s |")
    print("|---|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|")
    for name in args.meshes.split(","):
        mesh, up, side, layouts = character(name)
        handles = layouts["body shell"]
        tube_mesh, tube_up, tube_side, tube_handles = single_shell(mesh.n_vertices)
        follow = Deformer(mesh, handles)
        pinned = Deformer(mesh, handles, pin_unconstrained=True)
        single = Deformer(tube_mesh, tube_handles)
        cases = [(follow, up, side), (pinned, up, side), (single, tube_up, tube_side)]
        frames = [[pose(d, u, s, k) for k in range(args.frames)] for d, u, s in cases]
        shells = follow.shells
        bound = 0 if shells.binding is None else len(shells.binding.vertices)
        facts = (f"| {name} | {mesh.n_vertices} | {mesh.report.components} | {len(shells.glue)} "
                 f"| {len(shells.carried)} | {bound} | {tube_mesh.n_vertices} ")
        for path, options in (("refine 0", {}), ("refine 1 warm", {"refine": 1, "warm": True})):
            for (d, _, _), poses in zip(cases, frames):   # warm up: factorisation, compilation
                d.deform(poses[0], **options)
            ms = interleaved_ms([lambda k, d=d, poses=poses: d.deform(poses[k], **options)
                                 for (d, _, _), poses in zip(cases, frames)], args.frames)
            print(f"{facts}| {path} | {ms[0]:.2f} | {ms[1]:.2f} | {ms[2]:.2f} | {ms[0] / ms[2]:.2f} "
                  f"| {ms[1] / ms[2]:.2f} | {follow.precompute_seconds:.2f} |", flush=True)


if __name__ == "__main__":
    main()
