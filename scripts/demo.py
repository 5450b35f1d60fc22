#!/usr/bin/env python3
"""``make demo``: walk the ready biped scene along its route, export, render and summarise.

Runs with no external data: ``scenes/biped_walk.json`` holds the generated character
(:mod:`engine.core.rigging.characters`, written by ``scripts/make_scenes.py``) with its handles, poses
and walk settings. Writes ``out/demo_walk.usda`` and ``out/demo_walk.pc2``, the review video
``out/demo_walk.mp4`` and its contact sheet ``out/demo_walk.png`` (plus a bent tube as PLY),
and prints what it did and how fast.
"""

import logging
import sys
import time
from pathlib import Path

import numpy as np

from engine import Deformer, Handle, Transform, export, walk
from engine.core.motion.animation import OFFLINE_REFINE
from engine.core.files import Workspace
from engine.core.export.scenefile import read_scene
from engine.core.geometry.shapes import tube
from engine.render import render_job

SCENES = Path(__file__).resolve().parents[1] / "scenes"


def bend_tube(out):
    """Two handles on a tube, the tip rotated 90 degrees: the deformer in one picture."""
    mesh = tube()
    z = mesh.vertices[:, 2]
    base, tip = Handle("base", np.flatnonzero(z < z.min() + 0.1)), Handle("tip", np.flatnonzero(z > z.max() - 0.1))
    deformer = Deformer(mesh, [base, tip])
    bend = Transform(axis=(0, 1, 0), angle=90.0, center=deformer.centers["tip"] - (0, 0, 0.4))
    start = time.perf_counter()
    P = deformer.deform({"tip": bend.matrix()})
    path = out / "demo_bend.ply"
    mesh.save(path, P)
    return mesh, deformer, time.perf_counter() - start, path


class _Bar:
    """A one-line text progress bar on stderr."""

    def __init__(self, label, width=30):
        self.label, self.width = label, width

    def __call__(self, fraction, frame, message):
        done = int(self.width * fraction)
        sys.stderr.write(f"\r  {self.label} [{'#' * done}{'.' * (self.width - done)}] {message}")
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()


def main(out_dir="out"):
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    out = Path(out_dir)
    out.mkdir(exist_ok=True)
    print("rigless demo")
    mesh, bender, bend_seconds, bend_path = bend_tube(out)
    print(f"  tube ({mesh.n_vertices} vertices): tip bent 90 degrees in {bend_seconds * 1e3:.1f} ms -> {bend_path}")

    start = time.perf_counter()
    (c,) = read_scene(SCENES / "biped_walk.json", Workspace(SCENES))
    loaded = time.perf_counter() - start
    settings = dict(c.settings["walk"])
    steps = settings["steps"]
    start = time.perf_counter()
    deformer = Deformer(c.mesh, c.handles)
    precompute = time.perf_counter() - start
    start = time.perf_counter()
    # refined like the engine's walk jobs (two warm local/global iterations a frame)
    anim = walk(deformer, **settings, library=c.library(), refine=OFFLINE_REFINE, progress=_Bar("walk"))
    walking = time.perf_counter() - start
    usd = export(out / "demo_walk.usda", c.mesh.faces, anim.vertices, anim.fps)[0]
    pc2 = export(out / "demo_walk.pc2", c.mesh.faces, anim.vertices, anim.fps)[0]
    # the feet's constraint targets as balls; handle colouring stays off for long clips, where
    # it makes Filament on llvmpipe stall (see engine.render.worker)
    video, sheet = out / "demo_walk.mp4", out / "demo_walk.png"
    review = render_job({"faces": c.mesh.faces, "vertices": anim.vertices, "fps": anim.fps, "size": [640, 480],
                         "camera": "three-quarter", "follow": True, "targets": anim.targets,
                         "scene_name": "rigless demo walk",
                         "outputs": {"mp4": video, "contact_sheet": sheet}},
                        progress=_Bar("render"))

    rows = [("character", f"{c.mesh.n_vertices} vertices, {len(c.mesh.faces)} faces, {len(c.handles)} handles, "
                          f"from scenes/biped_walk.json in {loaded:.2f} s"),
            ("walk", f"{steps} steps along the scene's route "
                     f"({settings.get('mode', 'direct')} mode: the feet drag the legs through the example poses)"),
            ("knees", f"{anim.knee_flexion:.0f} degrees of knee flexion at mid-swing"),
            ("quality", f"max edge strain {anim.max_strain:.2f}{' (STRAINED)' if anim.strained else ''}, "
                        f"{anim.max_folded_faces} folded faces, refine {OFFLINE_REFINE} a frame"),
            ("frames", f"{anim.frames} at {anim.fps:g} fps ({anim.frames / anim.fps:.1f} s of animation)"),
            ("precompute", f"{precompute * 1e3:.0f} ms ({deformer.backend})"),
            ("solve speed", f"{anim.frames / walking:.0f} frames/s"),
            ("max foot sliding", f"{anim.max_foot_slide * 1e3:.3f} mm ({100 * anim.max_foot_slide / anim.leg_length:.4f}% of leg)"),
            ("max foot error", f"{anim.max_foot_error * 1e3:.3f} mm"),
            ("render", f"{review['frames']} frames at 640x480, {review['render_fps']:.1f} frames/s "
                       f"after a {review['startup_seconds']:.1f} s start"),
            ("wrote", f"{usd}, {pc2}"),
            ("review", f"{video} (H.264), {sheet} (contact sheet)")]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"  {key:<{width}}  {value}")


if __name__ == "__main__":
    main()
