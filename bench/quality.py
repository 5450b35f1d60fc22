"""Quality benchmark (issue 19): rigless against the paper's method and ARAP on bends, twists,
arm raises and the armadillo. Prints one markdown table per scene, the semi-rigid weight
table and the animation cost table; saves a side-by-side PNG per scene in out/quality/.

Usage: EGL_PLATFORM=surfaceless OPEN3D_CPU_RENDERING=true \\
       .venv/bin/python bench/quality.py [--scenes tube90,...] [--tube-vertices 40000] [--no-png]

Methods: ``paper`` is ``refine=0`` (frames of the smoothed mesh), ``blend`` is ``refine=0``
with the rotation-blend carrier, ``rigless kN`` is a cold ``deform(refine=N)``, ``rigless
anim FxK`` the last frame of a warm-started animation reaching the pose over ``F`` frames
with ``K`` iterations each, then Open3D's and libigl's ARAP with the same hard
constraints (libigl's row needs ``pip install -e ".[bench]"``; without it the row is left out
with a note). Tube scenes run with ``volume=True``. Times are per frame over one bare 3-column solve of the deformer's factor,
timed in turn (medians); ARAP is timed once.
"""

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.quality_scenes import NAMES, bend, fraction, scene, tube_mesh  # noqa: E402
from engine.core.deformation import quality  # noqa: E402
from engine.core.deformation.deformer import Deformer  # noqa: E402
from engine.core.rigging.handles import Handle  # noqa: E402

try:
    import igl
    HAVE_LIBIGL = True
except ImportError:
    HAVE_LIBIGL = False

OUT = ROOT / "out" / "quality"
_SLOW = {"frame_timeout": 600.0, "startup_timeout": 600.0}   # CPU rendering of 40k meshes on a busy box
RECOMMENDED = 30   # cold refinement iterations (stops early once the energy stalls)


def metrics(sc, P):
    """The issue's metrics of ``P`` on scene ``sc`` (tube ones only for tubes)."""
    V, F = sc.mesh.vertices, sc.mesh.faces
    out = quality.report(V, F, P)
    if sc.rings is not None:
        cs = quality.cross_sections(P, V, sc.rings)
        out["cs_min"], out["cs_max"] = float(cs.min()), float(cs.max())
        spacing = max(1, int(round(0.04 / np.diff(V[sc.side_lines[0], 2]).mean())))
        out["curvature"] = float(max(quality.line_curvature(P[s], spacing).max() for s in sc.side_lines))
    return out


def arap_open3d(sc, iterations):
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(sc.mesh.vertices),
                                     o3d.utility.Vector3iVector(sc.mesh.faces.astype(np.int32)))
    ids, pos = sc.targets()
    out = mesh.deform_as_rigid_as_possible(o3d.utility.IntVector(ids.astype(np.int32)),
                                           o3d.utility.Vector3dVector(pos), max_iter=iterations)
    return np.asarray(out.vertices)


def arap_libigl(sc, iterations):
    ids, pos = sc.targets()
    data = igl.ARAPData()
    data.max_iter = iterations
    igl.arap_precomputation(sc.mesh.vertices, sc.mesh.faces, 3, ids.astype(np.int32), data)
    start = sc.mesh.vertices.copy()
    start[ids] = pos
    return igl.arap_solve(pos, data, start)


def animate(d, sc, frames, k):
    """Warm-started animation to the scene's pose; returns the last frame and its mean cost (s)."""
    seconds = []
    for f in range(1, frames + 1):
        transforms = {name: fraction(M, f / frames) for name, M in sc.transforms.items()}
        start = time.perf_counter()
        P = d.deform(transforms, refine=k, volume=sc.volume, warm=f > 1)
        seconds.append(time.perf_counter() - start)
    return P, float(np.median(seconds[1:]))


def bare_solve(d):
    B = np.random.default_rng(0).standard_normal((d.mesh.n_vertices, 3))
    return lambda: d._factor.solve(B)


def timed(fn, bare, runs):
    """Median seconds of ``fn`` and of ``bare``, called in turn ``runs`` times; ``fn``'s last result."""
    t_fn, t_bare = [], []
    for _ in range(runs):
        start = time.perf_counter()
        result = fn()
        t_fn.append(time.perf_counter() - start)
        start = time.perf_counter()
        bare()
        t_bare.append(time.perf_counter() - start)
    return result, float(np.median(t_fn)), float(np.median(t_bare))


def run_scene(sc, runs, frames):
    """Rows ``(label, P, metrics, cost, iterations)`` of every method on ``sc``."""
    d = Deformer(sc.mesh, sc.handles)
    d.prepare_refinement()
    bare = bare_solve(d)
    rows = []

    def add(label, fn, n_runs, iterations=None):
        P, t, b = timed(fn, bare, n_runs)
        rows.append((label, P, metrics(sc, P), t / b, iterations(d) if iterations else ""))
        return b

    b = add("paper k0", lambda: d.deform(sc.transforms), runs)
    d.carrier = "blend"
    add("blend k0", lambda: d.deform(sc.transforms), runs)
    d.carrier = "smooth"
    its = lambda d: d.last_stats["iterations"]  # noqa: E731
    add(f"rigless k{RECOMMENDED}", lambda: d.deform(sc.transforms, refine=RECOMMENDED, volume=sc.volume), 2, its)
    add("rigless k10", lambda: d.deform(sc.transforms, refine=10, volume=sc.volume), 2, its)
    for k in (1, 2):
        P, t = animate(d, sc, frames, k)
        rows.append((f"rigless anim {frames}x{k}", P, metrics(sc, P), t / b, f"{frames}x{k}"))
    baselines = [("open3d arap 10", lambda: arap_open3d(sc, 10)), ("open3d arap 100", lambda: arap_open3d(sc, 100))]
    if HAVE_LIBIGL:
        baselines.append(("libigl arap 100", lambda: arap_libigl(sc, 100)))
    for label, fn in baselines:
        start = time.perf_counter()
        P = fn()
        rows.append((label, P, metrics(sc, P), (time.perf_counter() - start) / b, ""))
    return rows


COLUMNS = [("strain_mean", "strain mean", "{:.4f}"), ("strain_max", "strain max", "{:.3f}"),
           ("volume_change", "volume", "{:+.2%}"), ("flipped", "flips", "{}"), ("degenerate", "degen.", "{}"),
           ("arap_per_area", "ARAP/area", "{:.4f}"), ("cs_min", "cs min", "{:.3f}"), ("cs_max", "cs max", "{:.3f}"),
           ("curvature", "curv. peak", "{:.2f}")]


def print_table(sc, rows):
    cols = [c for c in COLUMNS if c[0] in rows[0][2]]
    print(f"\n### {sc.name} ({sc.mesh.n_vertices} vertices, volume={sc.volume})\n")
    print("| method | " + " | ".join(c[1] for c in cols) + " | time / bare solve | iterations |")
    print("|---|" + "---:|" * (len(cols) + 2))
    for label, _, m, cost, its in rows:
        print(f"| {label} | " + " | ".join(c[2].format(m[c[0]]) for c in cols) + f" | {cost:.2f} | {its} |")
    sys.stdout.flush()


def render(sc, rows, path):
    """One image per method, side by side, labelled with its ARAP energy and flips."""
    from PIL import Image

    from engine.render.review import burn_in, contact_sheet, render_frames

    up = "z" if sc.rings is not None else "y"
    frames = np.stack([P for _, P, _, _, _ in rows])
    handles = [h.to_dict() for h in sc.handles]
    images = render_frames(sc.mesh.faces, frames, camera="front", up=up, size=(360, 360), handles=handles,
                           burn_in=False, **_SLOW)
    labelled = [burn_in(img, label, f"ARAP {m['arap_per_area']:.4f}  flips {m['flipped']}")
                for img, (label, _, m, _, _) in zip(images, rows)]
    Image.fromarray(contact_sheet(labelled, columns=4)).save(path)


def semi_rigid(vertex_counts=(2500, 40000)):
    """Effective rigidity ``1 - r(w)/r(0)`` of one band of a bent tube's handle."""
    print("\n### Semi-rigid band: effective rigidity 1 - r(w)/r(0) (target: w +- 0.1)\n")
    print("| vertices | method | w=1/3 | w=2/3 | w=1 |")
    print("|---:|---|---:|---:|---:|")
    M = bend(90.0)
    for count in vertex_counts:
        mesh = tube_mesh(count)
        z = mesh.vertices[:, 2]
        top = np.flatnonzero(z > 0.4 + 1e-9)
        band = z[top] <= 0.425 + 1e-9
        target = mesh.vertices[top[band]] @ M[:3, :3].T + M[:3, 3]
        for label, mode, refine in (("paint, k0", "paint", 0), ("calibrated, k0", "calibrated", 0),
                                    ("refined k10", "paint", 10)):
            r = {}
            for w in (0.0, 1 / 3, 2 / 3, 1.0):
                handles = [Handle("bottom", np.flatnonzero(z < -0.4 - 1e-9)), Handle("top", top, np.where(band, w, 1.0))]
                P = Deformer(mesh, handles, rigidity=mode).deform({"top": M}, refine=refine)
                r[w] = np.linalg.norm(P[top[band]] - target, axis=1).mean()
            eff = [1 - r[w] / r[0.0] for w in (1 / 3, 2 / 3, 1.0)]
            print(f"| {mesh.n_vertices} | {label} | " + " | ".join(f"{e:.3f}" for e in eff) + " |")
    sys.stdout.flush()


def figure2(path, count=40000):
    """The paper's Fig. 2 bottom left: handle bands at rigidity 1, 2/3, 1/3, 0, bent 90 degrees."""
    from PIL import Image

    from engine.render.review import burn_in, contact_sheet, render_frames

    mesh = tube_mesh(count)
    z = mesh.vertices[:, 2]
    top = np.flatnonzero(z > 0.2 + 1e-9)
    weights = np.select([z[top] > 0.4, z[top] > 0.333, z[top] > 0.267], [1.0, 2 / 3, 1 / 3], 0.0)
    handles = [Handle("bottom", np.flatnonzero(z < -0.4 - 1e-9)), Handle("top", top, weights)]
    M = bend(90.0, free=0.6, bottom=-0.4)
    frames, labels = [], []
    for label, mode, refine in (("paint k0 (paper)", "paint", 0), ("calibrated k0", "calibrated", 0),
                                ("refined k10", "paint", 10)):
        frames.append(Deformer(mesh, handles, rigidity=mode).deform({"top": M}, refine=refine))
        labels.append(label)
    images = render_frames(mesh.faces, np.stack(frames), camera="front", up="z", size=(360, 360),
                           handles=[h.to_dict() for h in handles], burn_in=False, **_SLOW)
    sheet = [burn_in(img, label, "bands 1, 2/3, 1/3, 0") for img, label in zip(images, labels)]
    Image.fromarray(contact_sheet(sheet, columns=3)).save(path)


def animation_cost(frames, runs):
    """Armadillo: per-frame cost of refine=0, warm refined frames and a cold refined deform."""
    sc = scene("armadillo")
    d = Deformer(sc.mesh, sc.handles)
    start = time.perf_counter()
    d.prepare_refinement()
    prepare = time.perf_counter() - start
    bare = bare_solve(d)
    print(f"\n### Cost on {sc.mesh.n_vertices}-vertex armadillo (per frame / one bare 3-column solve)\n")
    print(f"Precompute: paper {d.precompute_seconds:.2f} s, refinement (second factor, diameters) {prepare:.2f} s\n")
    print("| path | time / bare solve | iterations | ARAP/area of the last frame |")
    print("|---|---:|---:|---:|")
    for label, carrier in (("refine=0 (paper)", "smooth"), ("refine=0, blend carrier", "blend")):
        d.carrier = carrier
        P, t, b = timed(lambda: d.deform(sc.transforms), bare, runs)
        print(f"| {label} | {t / b:.2f} | 0 | {metrics(sc, P)['arap_per_area']:.4f} |")
    d.carrier = "smooth"
    for k in (1, 2):
        steps = [{n: fraction(M, f / frames) for n, M in sc.transforms.items()} for f in range(1, frames + 1)]
        d.deform(steps[0], refine=k)
        ratios = []
        for f in range(1, frames):
            P, t, b = timed(lambda: d.deform(steps[f], refine=k, warm=True), bare, 1)
            ratios.append(t / b)
        print(f"| animation, warm, {frames} frames, k={k} | {np.median(ratios):.2f} | {k} per frame "
              f"| {metrics(sc, P)['arap_per_area']:.4f} |")
    for k in (10, RECOMMENDED):
        P, t, b = timed(lambda: d.deform(sc.transforms, refine=k), bare, 2)
        print(f"| cold deform, refine={k} | {t / b:.1f} | {d.last_stats['iterations']} "
              f"| {metrics(sc, P)['arap_per_area']:.4f} |")
    sys.stdout.flush()


def _guarded(render_fn, *args):
    """Rendering is a by-product: a failed render is reported, not fatal to the numbers."""
    from engine.errors import RenderError

    try:
        render_fn(*args)
    except RenderError as exc:
        print(f"\n(render of {args[-1].name} failed: {exc.message})")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default=",".join(NAMES))
    parser.add_argument("--tube-vertices", type=int, default=40_000)
    parser.add_argument("--runs", type=int, default=5, help="timed runs of the fast methods")
    parser.add_argument("--frames", type=int, default=30, help="animation length (frames)")
    parser.add_argument("--no-png", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("EGL_PLATFORM", "surfaceless")
    os.environ.setdefault("OPEN3D_CPU_RENDERING", "true")
    OUT.mkdir(parents=True, exist_ok=True)
    print(f"# quality benchmark, {os.cpu_count()} cores, {time.strftime('%Y-%m-%d %H:%M')}, "
          f"recommended refine={RECOMMENDED}, solidity='auto'")
    if not HAVE_LIBIGL:
        print("(libigl is not installed: its ARAP row is left out; pip install -e \".[bench]\" adds it)")
    for name in args.scenes.split(","):
        sc = scene(name, args.tube_vertices)
        rows = run_scene(sc, args.runs, args.frames)
        print_table(sc, rows)
        if not args.no_png:
            _guarded(render, sc, rows, OUT / f"{name}.png")
    semi_rigid()
    if not args.no_png:
        _guarded(figure2, OUT / "fig2_semirigid.png")
    animation_cost(args.frames, args.runs)


if __name__ == "__main__":
    main()
