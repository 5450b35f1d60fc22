"""Walk plausibility benchmark (issue #14): the SMPL man and the generated biped, 4 steps.

Rows, per character (both rigged by ``engine.core.rigging.humanoid.rig_humanoid``):

- ``legacy``: the issue's set-up, feet + upper-body handles, only feet and pelvis driven (the
  old behaviour: every other handle stays at rest);
- ``direct``: the same handles, all driven (they ride with the body, arms held lowered);
- ``pose``: the full rig in pose mode (feet dragged through the example poses);
- ``pose-loop``: the same, ``in_place=True``.

Columns: knee flexion at mid-swing (min..max over the swings, degrees), stance-foot slide
(mm), max edge strain (and its 99.9th percentile in the worst frame), pelvis/feet travel
ratio, most faces folded by the deformation in a frame (faces folded at rest not counted),
in-place loop error (fraction of the height), frames per second of the whole walk (both
meshes are in metres). Targets: knee >= 35, slide <= 1 mm, strain <= 0.25, travel 1 +- 0.05,
0 folds, loop <= 1e-4. Writes ``out/walk/<character>_side.png`` contact sheets (pose mode).

Usage: EGL_PLATFORM=surfaceless OPEN3D_CPU_RENDERING=true .venv/bin/python bench/walk.py [--no-render]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine.core.motion import walkmetrics  # noqa: E402
from engine.core.rigging.characters import biped  # noqa: E402
from engine.core.deformation.deformer import Deformer  # noqa: E402
from engine.core.motion.gait import walk  # noqa: E402
from engine.core.rigging.humanoid import rig_humanoid  # noqa: E402
from engine.core.geometry.mesh import Mesh  # noqa: E402

SMPL = ROOT.parent / "shared" / "meshes" / "human-smpl-man.obj"
UPPER = ("pelvis", "chest", "head", "left_hand", "right_hand")


def characters():
    out = {"biped": biped().mesh}
    if SMPL.exists():
        out["smpl"] = Mesh.load(SMPL)
    return out


def runs(mesh, rig):
    """``{mode: (deformer, walk kwargs)}`` for the four rows."""
    full = Deformer(mesh, rig.handles)
    light = Deformer(mesh, [h for h in rig.handles if h.name in ("left_foot", "right_foot") + UPPER])
    pose = {**rig.walk_options(), "library": rig.library(full.centers)}
    direct = {k: v for k, v in pose.items() if k not in ("mode", "library", "leg_length", "crouch")}
    direct.update(mode="direct", library=rig.library())
    return {"legacy": (light, {**direct, "handles": ["left_foot", "right_foot", "pelvis"], "hold": {}}),
            "direct": (light, direct),
            "pose": (full, pose),
            "pose-loop": (full, {**pose, "in_place": True})}


def travel_ratio(clip, mesh, pelvis, forward):
    """Pelvis centroid travel over the feet's mean sole travel, along ``forward``."""
    feet = (clip.points[-1, :2].mean(axis=0) - clip.points[0, :2].mean(axis=0)) @ forward
    body = (clip.vertices[-1, pelvis].mean(axis=0) - clip.vertices[0, pelvis].mean(axis=0)) @ forward
    return float(body / feet)


def measure(name, mesh, mode, deformer, kwargs, refine=0, volume=False):
    t = time.perf_counter()
    clip = walk(deformer, steps=4, refine=refine, volume=volume, **kwargs)
    seconds = time.perf_counter() - t
    pelvis = next(h for h in deformer.handles if h.name == "pelvis").vertices
    forward = np.asarray(kwargs["direction"], dtype=float)
    worst = int(np.argmax(walkmetrics.edge_strain(mesh, clip.vertices)))
    p999 = walkmetrics.edge_strain(mesh, clip.vertices[worst:worst + 1], 99.9)[0]
    knees = clip.knee_flexions
    return {"character": name, "mode": mode,
            "knee": f"{knees.min():.0f}..{knees.max():.0f}" if knees is not None and len(knees) else "-",
            "slide_mm": "-" if clip.in_place else f"{clip.max_foot_slide * 1e3:.2f}",
            "strain": f"{clip.max_strain:.2f} ({p999:.2f})" + (" !" if clip.strained else ""),
            "travel": "-" if clip.in_place else f"{travel_ratio(clip, mesh, pelvis, forward):.3f}",
            "folds": str(clip.max_folded_faces),
            "loop": f"{clip.loop_error:.1e}" if clip.loop_error is not None else "-",
            "fps": f"{clip.frames / seconds:.0f}"}, clip


def contact_sheet(mesh, clip, path, count=8):
    from PIL import Image

    from engine.render.review import contact_sheet as sheet, render_frames

    picks = np.linspace(0, clip.frames - 1, count).round().astype(int)
    images = render_frames(mesh.faces, clip.vertices[picks], camera="side", size=(320, 400), follow=True,
                           burn_in=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(sheet(list(images), columns=count)).save(path)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--no-render", action="store_true")
    parser.add_argument("--refine", type=int, default=0, help="refinement iterations a frame (jobs use 2)")
    parser.add_argument("--volume", action="store_true", help="keep the enclosed volume")
    parser.add_argument("--modes", default="legacy,direct,pose,pose-loop", help="comma-separated rows")
    opts = parser.parse_args()
    modes = opts.modes.split(",")
    rows = []
    for name, mesh in characters().items():
        rig = rig_humanoid(mesh)
        for mode, (deformer, kwargs) in runs(mesh, rig).items():
            if mode not in modes:
                continue
            row, clip = measure(name, mesh, mode, deformer, kwargs, opts.refine, opts.volume)
            rows.append(row)
            print(" | ".join(f"{v}" for v in row.values()), flush=True)
            if mode == "pose" and not opts.no_render:
                contact_sheet(mesh, clip, ROOT / "out" / "walk" / f"{name}_side.png")
    columns = list(rows[0])
    print("\n| " + " | ".join(columns) + " |\n|" + "---|" * len(columns))
    for row in rows:
        print("| " + " | ".join(row[c] for c in columns) + " |")


if __name__ == "__main__":
    main()
