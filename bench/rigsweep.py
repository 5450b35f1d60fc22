"""Robustness sweep (issue 27): ``rig.humanoid`` and a short walk on what uploads do to real characters.

Each character of ``../shared/characters`` (and the SMPL man and libigl's low-poly knight of
``../shared/meshes``) is read as vertices and faces alone (``Mesh(V, F)``: no skin, so the rig
reads the geometry, as for an upload) and changed one way at a time: turned about its up axis,
laid on +Z, scaled, moved far off, decimated, damaged (holes, duplicate, degenerate and flipped
faces, unused vertices), given extra shells (an eye, a box beside a hand, a card five heights
away, fifty studs) or jittered. Each variant is rigged with no hint and walked 2 steps at the
jobs' refinement. A cell is ``strain / knee`` of the walk, the code of a coded refusal, or
``CRASH <type>`` for anything else (a bug: the engine promises coded errors only); ``*`` marks a
strain over 0.3. The last lines count the outcomes. Seeds are fixed, so runs compare.

Usage: .venv/bin/python bench/rigsweep.py [--only NAME[,NAME]] [--variants NAME[,NAME]]
"""

import argparse
import logging
import sys
from pathlib import Path

import numpy as np
import open3d as o3d
from scipy.spatial import ConvexHull

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine import Deformer, Mesh, rig_humanoid, walk  # noqa: E402
from engine.core.poses.transforms import rotation_matrix  # noqa: E402
from engine.errors import RiglessError  # noqa: E402

SHARED = ROOT.parent / "shared"
EXTRA = ("meshes/human-smpl-man.obj", "meshes/decimated-knight.off")


def _hull(points):
    return points, ConvexHull(points).simplices.astype(np.int64)


def _cube(centre, half):
    return _hull(centre + half * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]))


def _with(V, F, *shells):
    for P, T in shells:
        V, F = np.vstack([V, P]), np.vstack([F, T + len(V)])
    return V, F


def _turned(V, F, rig, degrees):
    R = rotation_matrix(rig.frame.up, np.radians(degrees))
    return (V - V.mean(axis=0)) @ R.T + V.mean(axis=0), F


def _decimated(V, F, rig, vertices):
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F))
    m = m.simplify_quadric_decimation(target_number_of_triangles=2 * vertices).remove_unreferenced_vertices()
    return np.asarray(m.vertices), np.asarray(m.triangles)


def _some(F, share, seed):
    return np.random.default_rng(seed).random(len(F)) < share


def _studs(V, F, rig, count=50):
    """``count`` small tetrahedra on the surface, 0.6 % of the height across."""
    tet = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]]) * 0.003 * rig.frame.height
    at = np.random.default_rng(7).choice(np.unique(F), count, replace=False)
    return _with(V, F, *(_hull(V[i] + tet) for i in at))


def _card(V, F, rig, gap=5.0):
    """A quad ``gap`` heights to the character's left, half a height across."""
    f, H = rig.frame, rig.frame.height
    c, u, w = V.mean(axis=0) + gap * H * f.left, 0.25 * H * f.front, 0.25 * H * f.up
    return _with(V, F, (np.array([c - u - w, c + u - w, c + u + w, c - u + w]), np.array([[0, 1, 2], [0, 2, 3]])))


#: Variant name -> ``f(V, F, rig) -> (V, F)``, ``rig`` the unchanged character's.
VARIANTS = {
    "as read": lambda V, F, rig: (V, F),
    "turned 37": lambda V, F, rig: _turned(V, F, rig, 37),
    "turned 180": lambda V, F, rig: _turned(V, F, rig, 180),
    "Z up": lambda V, F, rig: (V @ rotation_matrix(np.array([1.0, 0, 0]), np.pi / 2).T, F),
    "x0.01": lambda V, F, rig: (0.01 * V, F),
    "x1000": lambda V, F, rig: (1000 * V, F),
    "+100 heights": lambda V, F, rig: (V + 100 * rig.frame.height, F),
    "300 vertices": lambda V, F, rig: _decimated(V, F, rig, 300),
    "holes 3 %": lambda V, F, rig: (V, F[~_some(F, 0.03, 1)]),
    "faces twice 5 %": lambda V, F, rig: (V, np.vstack([F, F[_some(F, 0.05, 2)]])),
    "degenerate faces": lambda V, F, rig: (V, np.vstack([F, F[_some(F, 0.01, 3)][:, [0, 0, 1]]])),
    "flipped faces": lambda V, F, rig: (V, np.where(_some(F, 0.01, 5)[:, None], F[:, ::-1], F)),
    "unused vertices": lambda V, F, rig: (np.vstack([V, V.min(0) + np.random.default_rng(4).random((100, 3)) * np.ptp(V, 0)]), F),
    "eye": lambda V, F, rig: _with(V, F, _cube(rig.joints["neck"] + 0.6 * (rig.joints["head_top"] - rig.joints["neck"]),
                                               0.01 * rig.frame.height)),
    "box at a hand": lambda V, F, rig: _with(V, F, _cube(rig.joints["right_fingertip"], 0.03 * rig.frame.height)),
    "card far off": _card,
    "studs": _studs,
    "jitter 0.2 %": lambda V, F, rig: (V + np.random.default_rng(8).normal(size=V.shape) * 0.002 * rig.frame.height, F),
}


def cell(V, F):
    """The sweep's cell for one variant (see the module docstring)."""
    try:
        mesh = Mesh(V, F, name="variant")
        rig = rig_humanoid(mesh)
        deformer = Deformer(mesh, rig.handles)
        clip = walk(deformer, steps=2, refine=2, **{**rig.walk_options(), "library": rig.library(deformer.centers)})
    except RiglessError as exc:
        return exc.code
    except Exception as exc:   # noqa: BLE001 - a bug to report, not to hide
        return f"CRASH {type(exc).__name__}"
    knee = "-" if clip.knee_flexion is None else f"{clip.knee_flexion:.0f}"
    return f"{clip.max_strain:.2f}{'*' if clip.max_strain > 0.3 else ''} / {knee}"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="comma-separated file names (default: every character)")
    parser.add_argument("--variants", help=f"comma-separated variants (default: all of {list(VARIANTS)})")
    args = parser.parse_args()
    logging.disable(logging.WARNING)                 # each damaged variant's load report would flood the table
    paths = sorted(p for p in (SHARED / "characters").iterdir() if p.suffix in (".glb", ".obj", ".ply", ".fbx"))
    paths += [SHARED / e for e in EXTRA if (SHARED / e).is_file()]
    if not paths:
        sys.exit(f"no characters under {SHARED}: put ../shared beside the repo")
    if args.only:
        paths = [p for p in paths if p.name in args.only.split(",")]
    variants = args.variants.split(",") if args.variants else list(VARIANTS)
    print("| character | " + " | ".join(variants) + " |\n|" + "---|" * (len(variants) + 1), flush=True)
    outcomes = []
    for path in paths:
        read = Mesh.load(path)
        V, F = read.vertices, read.faces
        try:
            rig = rig_humanoid(Mesh(V, F))
        except RiglessError as exc:                  # the variants need the character's own frame and joints
            print(f"| {path.name} | as read: {exc.code} |", flush=True)
            continue
        row = [cell(*VARIANTS[name](V, F, rig)) for name in variants]
        outcomes += row
        print(f"| {path.name} | " + " | ".join(row) + " |", flush=True)
    walked = [c for c in outcomes if "/" in c]
    print(f"\n{len(outcomes)} cases: {len(walked)} walked ({sum('*' in c for c in walked)} over 0.3 strain), "
          f"{sum(c.startswith('CRASH') for c in outcomes)} crashed, "
          f"{len(outcomes) - len(walked) - sum(c.startswith('CRASH') for c in outcomes)} refused with a code")


if __name__ == "__main__":
    main()
