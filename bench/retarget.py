"""Retargeting against skinning (issue 29): skinned characters' own animations, and a synthetic
elbow bend and forearm twist, played three ways on the same mesh.

- LBS, linear blend skinning with the file's own weights (:func:`engine.core.deformation.skinning.linear_blend`);
- DQS, dual quaternion skinning with the same weights (:func:`engine.core.deformation.skinning.dual_quaternion`);
- rigless, ``engine.retarget`` through the humanoid handles (it sees the clip's joints only), by
  default (the volume kept), once more with ``volume=False`` ("rigless, volume free") and once
  with every split of its work in one thread ("rigless, one core",
  :func:`engine.core.deformation.cores.one_core`: the same frames, the baseline of its frame rate).

Skinning matrices come from the clip's own joints by name (:func:`engine.core.deformation.skinning.clip_matrices`).
Per clip and method:

- stretch: ``max(r, 1/r)`` of every edge and frame (``r`` its length over its rest length), mean
  and 99.9th percentile;
- volume: the largest ``|V(t)/V0 - 1|`` over the clip (signed volume by the divergence theorem,
  summed over all faces, so over the shells, with an open mesh's boundary loops capped by fans
  to their means, :class:`engine.core.deformation.volume.Caps`: what ``volume=True`` keeps);
- elbow, knee: the area of the section by the plane through the joint along the bisector of its
  two bones (perpendicular to the limb at the bend) at the clip's deepest bend, over the rest
  section's; twist: the section through the elbow perpendicular to the forearm at the clip's
  largest forearm twist (relative to the upper arm), over rest (bends and twists under 20 degrees
  are not measured);
  joints are the rig's, carried onto each surface by its nearest vertices; the largest loop
  centred within half the shorter bone of the joint counts (not a strap or buckle beside it);
- fps: frames a second of the method alone (rigless: the whole ``retarget`` call, planning
  included), the median of ``--repeat`` runs (the methods run in turn, every other round
  backwards, so the shared machine's drift falls on all of them alike); then, in brackets, the
  same by the process's CPU time (``time.process_time``, every thread of it): what the method
  costs the machine, whatever else it runs meanwhile (a wall-clock rate falls by a third or
  more whenever another process takes a core). A retarget splits its work over two cores, so
  its CPU rate is below its clock rate; the summary gives the clock rate against one core's.

The synthetic clips (on the Mannequin unless ``--no-synthetic``) start from its node pose: ``bend`` turns
the left elbow 0-150 degrees about the axis that folds the forearm forward, ``twist`` the left
forearm 0-180 degrees about its own bone, over 48 frames. Every clip's table is followed by the
older comparison with LBS: distance of the retarget from the skinned surface and knee correlation.

Usage: .venv/bin/python bench/retarget.py [--characters Michelle.glb,Mannequin.glb] [--takes dance-01,Idle]
       [--fps 24] [--end 2] [--refine 2] [--no-synthetic] [--repeat 3]
"""

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine import Deformer, Mesh, read_clip, retarget, rig_humanoid  # noqa: E402
from engine.core.deformation import cores  # noqa: E402
from engine.core.motion import walkmetrics  # noqa: E402
from engine.core.motion.clips import joint_map, takes  # noqa: E402
from engine.core.geometry.sections import Slicer  # noqa: E402
from engine.core.deformation.skinning import clip_matrices, dual_quaternion, linear_blend  # noqa: E402
from engine.core.deformation.quality import EdgeLengths  # noqa: E402
from engine.core.deformation.volume import Caps  # noqa: E402
from engine.errors import RiglessError  # noqa: E402

CHARACTERS = ROOT.parent / "shared" / "characters"
#: The takes played of each character by default (``None``: its first); Adventurer has none,
#: the Mannequin's one is a 2-frame pose (its synthetic clips are added).
TAKES = {"Mannequin.glb": None, "Michelle.glb": ["dance-01", "Idle"], "Ely.glb": None, "Adventurer.glb": None,
         "RobotExpressive.glb": ["Dance"], "Knight.glb": ["HumanArmature|Death"], "Saxon.glb": ["Idle"],
         "Kenney_female_a.glb": ["walk"]}
FIGURES = ("stretch", "volume", "elbow", "knee", "twist")
TARGET_FPS = 24.0
#: A bend or twist smaller than this (degrees) is not measured: the section is the rest one.
MIN_ANGLE = 20.0
#: Differences below these count as ties (the printed resolution): stretch mean, p99.9, volume, sections.
TIES = {"mean": 5e-4, "p99.9": 5e-3, "volume": 5e-4, "section": 5e-3}


def stretch(mesh, frames):
    """Mean and 99.9th percentile of ``max(r, 1/r)`` over all edges and frames."""
    edges = EdgeLengths(mesh)
    r = np.stack([edges.lengths(P) / edges.rest for P in frames])
    s = np.maximum(r, 1.0 / np.maximum(r, 1e-12))
    return float(s.mean()), float(np.percentile(s, 99.9))


def volumes(faces, frames):
    """``(N,)`` signed volumes of ``frames (N,n,3)``, holes capped (:class:`Caps`)."""
    caps = Caps(faces, frames.shape[1])
    return np.array([caps.volume(P) for P in frames])


def section_area(P, faces, point, normal, radius):
    """Area of the joint's loop in the section of ``P`` by the plane through ``point`` along
    ``normal``: the largest loop centred within ``radius`` of the point (not a strap or a buckle
    beside the limb), else the loop centred nearest it."""
    normal = normal / np.linalg.norm(normal)
    s = Slicer(P, faces).section(normal, float(point @ normal))
    if s.count == 0:
        return 0.0
    distance = np.linalg.norm(s.centroids - point, axis=1)
    near = np.flatnonzero(distance <= radius)
    pick = near[np.argmax(np.abs(s.areas[near]))] if len(near) else np.argmin(distance)
    return float(abs(s.areas[pick]))


def limb_angles(clip, mapping, a, b, c):
    """``(N,)`` bend at joint ``b`` of the clip (degrees from straight) and ``(N,)`` twist of ``b``'s
    joint relative to ``a``'s about the rest bone ``b -> c`` (degrees)."""
    ia, ib, ic = (clip.names.index(mapping[j]) for j in (a, b, c))
    P = clip.positions
    u, v = P[:, ia] - P[:, ib], P[:, ic] - P[:, ib]
    cos = np.einsum("ni,ni->n", u, v) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
    bend = 180.0 - np.degrees(np.arccos(np.clip(cos, -1, 1)))
    Da = clip.rotations[:, ia] @ clip.rest_rotations[ia].T
    Db = clip.rotations[:, ib] @ clip.rest_rotations[ib].T
    q = Rotation.from_matrix(np.swapaxes(Da, 1, 2) @ Db).as_quat()           # (x, y, z, w)
    axis = clip.rest_positions[ic] - clip.rest_positions[ib]
    axis /= np.linalg.norm(axis)
    twist = 2.0 * np.degrees(np.arctan2(np.abs(q[:, :3] @ axis), np.abs(q[:, 3])))
    return bend, twist


def sections(mesh, rig, clip, mapping, frames_by_method):
    """``{method: {figure: section / rest}}`` for elbow, knee and twist, ``{method: {figure: the
    surface's bend, degrees}}`` for elbow and knee, and the (joints, frame, clip angle) used."""
    V, F, J = mesh.vertices, mesh.faces, rig.joints
    picks = {}
    for figure, chain in (("elbow", ("shoulder", "elbow", "wrist")), ("knee", ("hip", "knee", "ankle")),
                          ("twist", ("shoulder", "elbow", "wrist"))):
        best = None
        for side in ("left", "right"):
            names = [f"{side}_{j}" for j in chain]
            if any(n not in mapping or n not in J for n in names):
                continue
            bend, twist = limb_angles(clip, mapping, *names)
            angle = twist if figure == "twist" else bend - bend[0]
            f = int(np.argmax(angle))
            if angle[f] >= MIN_ANGLE and (best is None or angle[f] > best[2]):
                best = (names, f, float(angle[f]))
        picks[figure] = best
    out = {m: {} for m in frames_by_method}
    bends = {m: {} for m in frames_by_method}
    for figure, pick in picks.items():
        if pick is None:
            continue
        names, f, _ = pick
        rest_points = np.array([J[n] for n in names])
        a, b, c = rest_points
        if figure == "twist":
            normal = c - b
        else:
            normal = (b - a) / np.linalg.norm(b - a) + (c - b) / np.linalg.norm(c - b)
        radius = 0.5 * min(np.linalg.norm(b - a), np.linalg.norm(c - b))
        rest = section_area(V, F, b, normal, radius)
        for method, frames in frames_by_method.items():
            p = walkmetrics.carried_points(V, frames[f:f + 1].astype(np.float64), rest_points)[0]
            if figure == "twist":
                n = p[2] - p[1]
            else:
                n = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0]) + (p[2] - p[1]) / np.linalg.norm(p[2] - p[1])
            out[method][figure] = section_area(frames[f].astype(np.float64), F, p[1], n, radius) / max(rest, 1e-30)
            if figure != "twist":
                bends[method][figure] = _bend(p) - _bend(rest_points)
    return out, bends, picks


def _bend(p):
    """Degrees from straight at ``p[1]`` of the chain ``p (3,3)``."""
    u, v = p[0] - p[1], p[2] - p[1]
    return 180.0 - np.degrees(np.arccos(np.clip(u @ v / (np.linalg.norm(u) * np.linalg.norm(v)), -1, 1)))


def synthetic(clip, rig, kind, frames=48):
    """The clip's rest pose with the left elbow bent 0-150 degrees (``bend``) or the left forearm
    twisted 0-180 degrees about its bone (``twist``), ``frames`` frames at the clip's rate."""
    mapping = joint_map(clip)
    e, w = clip.names.index(mapping["left_elbow"]), clip.names.index(mapping["left_wrist"])
    bone = clip.rest_positions[w] - clip.rest_positions[e]
    bone /= np.linalg.norm(bone)
    if kind == "twist":
        axis, total = bone, 180.0
    else:
        axis = np.cross(bone, rig.frame.front)
        axis /= np.linalg.norm(axis)
        total = 150.0
    below = np.zeros(len(clip.names), dtype=bool)   # the elbow joint and everything under it
    below[e] = True
    for j in range(len(clip.names)):
        p = clip.parents[j]
        while p >= 0 and not below[j]:
            below[j] = below[p]
            p = clip.parents[p]
    R = Rotation.from_rotvec(np.radians(np.linspace(0, total, frames))[:, None] * axis).as_matrix()   # (N,3,3)
    rotations = np.repeat(clip.rest_rotations[None], frames, axis=0)
    positions = np.repeat(clip.rest_positions[None], frames, axis=0)
    pivot = clip.rest_positions[e]
    rotations[:, below] = R[:, None] @ clip.rest_rotations[below][None]
    positions[:, below] = pivot + np.einsum("nij,kj->nki", R, clip.rest_positions[below] - pivot)
    return replace(clip, positions=positions, rotations=rotations, take=f"synthetic {kind} {total:g} deg")


def measure(mesh, rig, deformer, clip, refine, repeat=1):
    """Every figure of every method on one clip (already at the output rate), the picked joints
    and frames, the plain retarget and the LBS frames; each method's time is the median of
    ``repeat`` runs (the results are the same each run)."""
    skin = mesh.skin
    M = clip_matrices(skin, clip)
    runs = {"LBS": lambda: linear_blend(mesh.vertices, skin.weights, M),
            "DQS": lambda: dual_quaternion(mesh.vertices, skin.weights, M)}
    for method, volume in (("rigless", True), ("rigless, volume free", False)):
        runs[method] = lambda volume=volume: retarget(deformer, rig, clip, fps=clip.fps, refine=refine, volume=volume)

    def one_core(plain=runs["rigless"]):
        with cores.one_core():
            return plain()

    runs["rigless, one core"] = one_core
    results, times, cpu_times = {}, {method: [] for method in runs}, {method: [] for method in runs}
    for k in range(repeat):   # the methods in turn, every other round backwards: the machine's drift is shared
        for method in list(runs) if k % 2 == 0 else list(runs)[::-1]:
            start, cpu_start = time.perf_counter(), time.process_time()
            results[method] = runs[method]()
            times[method].append(time.perf_counter() - start)
            cpu_times[method].append(time.process_time() - cpu_start)
    seconds = {method: float(np.median(t)) for method, t in times.items()}
    cpu = {method: float(np.median(t)) for method, t in cpu_times.items()}
    plain = results["rigless"]
    frames = {method: getattr(r, "vertices", r) for method, r in results.items()}
    v0 = volumes(mesh.faces, mesh.vertices[None])[0]
    figures = {}
    for method, P in frames.items():
        figures[method] = {"stretch": stretch(mesh, P), "fps": len(P) / seconds[method], "frames": len(P),
                           "cpu fps": len(P) / max(cpu[method], 1e-9),
                           "volume": float(np.max(np.abs(volumes(mesh.faces, P) / v0 - 1.0)))}
    cuts, bends, picks = sections(mesh, rig, clip, joint_map(clip), frames)
    for method in frames:
        figures[method].update(cuts[method])
        figures[method]["bends"] = bends[method]
    return figures, picks, plain, frames["LBS"]


def compare(a, b, figure):
    """``1`` when figures ``a`` are better than ``b`` on ``figure``, ``0`` for a tie (within
    :data:`TIES`, or a figure not measured), ``-1`` when worse. Stretch needs mean and p99.9 both."""
    if figure not in a or figure not in b:
        return 0
    if figure == "stretch":
        mean = _sign(b["stretch"][0] - a["stretch"][0], TIES["mean"])
        tail = _sign(b["stretch"][1] - a["stretch"][1], TIES["p99.9"])
        return -1 if -1 in (mean, tail) else max(mean, tail)
    if figure == "volume":
        return _sign(b["volume"] - a["volume"], TIES["volume"])
    return _sign(abs(b[figure] - 1.0) - abs(a[figure] - 1.0), TIES["section"])


def _sign(x, tie):
    return 0 if abs(x) < tie else int(np.sign(x))


def table(mesh, height, name, clip, figures, picks, r, lbs):
    angles = {f: (f"{p[2]:.0f} deg at frame {p[1]}" if p else "-") for f, p in picks.items()}
    print(f"\n{name}, {clip.take}: {clip.frames} frames; deepest elbow {angles['elbow']}, knee {angles['knee']}; "
          f"largest forearm twist {angles['twist']} (sections: surface / rest, the surface's bend in brackets)")
    print("| method | stretch mean / p99.9 | volume change | elbow section | knee section | twist section | fps (CPU) |")
    print("|---|---|---|---|---|---|---|")
    for method, g in figures.items():
        cells = [(f"{g[f]:.2f}" + (f" ({g['bends'][f]:.0f} deg)" if f in g["bends"] else "")) if f in g else "-"
                 for f in ("elbow", "knee", "twist")]
        print(f"| {method} | {g['stretch'][0]:.4f} / {g['stretch'][1]:.3f} | {100 * g['volume']:.2f} % | "
              f"{' | '.join(cells)} | {g['fps']:.0f} ({g['cpu fps']:.0f}) |")
    distance = np.linalg.norm(r.vertices - lbs, axis=2) / height
    corr = "-" if r.knee_correlation is None else f"{r.knee_correlation:.3f}"
    strain = [(walkmetrics.edge_strain(mesh, P).max(), walkmetrics.edge_strain(mesh, P, 99.9).max())
              for P in (r.vertices, lbs)]
    print(f"rigless from LBS: mean / max distance {distance.mean():.4f} / {distance.max():.3f} of the height; "
          f"strain max / p99.9 rigless {strain[0][0]:.2f} / {strain[0][1]:.2f}, LBS {strain[1][0]:.2f} / "
          f"{strain[1][1]:.2f}; knee correlation {corr}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--characters", default=",".join(TAKES))
    parser.add_argument("--takes", help="comma-separated takes of every character (default: TAKES)")
    parser.add_argument("--fps", type=float, default=24.0)
    parser.add_argument("--end", type=float, default=2.0, help="seconds of each take (default 2)")
    parser.add_argument("--refine", type=int, default=2)
    parser.add_argument("--no-synthetic", action="store_true", help="skip the Mannequin's bend and twist")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each method timed (the median is printed)")
    args = parser.parse_args()
    results, failures = [], []
    for character in args.characters.split(","):
        path = CHARACTERS / character
        if not path.exists():
            sys.exit(f"{path} not found: the shared characters live beside the repository")
        try:
            mesh = Mesh.load(path)
            rig = rig_humanoid(mesh)
            deformer = Deformer(mesh, rig.handles)
        except RiglessError as error:  # a character the rig cannot take is reported, the others still run
            failures.append(f"{character}: {error}")
            print(f"\n{character}: not rigged ({error})")
            continue
        shape = f"open, {mesh.report.boundary_edges} boundary edges" if mesh.report.boundary_edges else "closed"
        print(f"\n## {character}: {mesh.n_vertices} vertices ({shape}), {len(mesh.skin.joint_names)} skin joints, "
              f"height {rig.frame.height:.3g}; refine {args.refine}, {args.fps:g} fps")
        clips = []
        chosen = args.takes.split(",") if args.takes else TAKES.get(character) or takes(path)[:1]
        for take in chosen:
            clip = read_clip(path, take=take)
            clips.append(clip.resampled(args.fps, 0.0, min(args.end, clip.duration)))
        if character == "Mannequin.glb" and not args.no_synthetic:
            base = clips[0] if clips else read_clip(path).resampled(args.fps)
            clips += [synthetic(base, rig, kind) for kind in ("bend", "twist")]
        if not clips:
            failures.append(f"{character}: no animation")
        for clip in clips:
            try:
                figures, picks, r, lbs = measure(mesh, rig, deformer, clip, args.refine, max(1, args.repeat))
            except RiglessError as error:   # a clip the retarget refuses (no knees, say)
                failures.append(f"{character} {clip.take}: {error}")
                print(f"\n{character}, {clip.take}: failed ({error})")
                continue
            table(mesh, rig.frame.height, character, clip, figures, picks, r, lbs)
            results.append((character, clip.take, mesh.n_vertices, figures))
    summary(results, failures)


def summary(results, failures):
    """Which targets hold over all measured clips (``results``: character, take, vertices, figures)."""
    print("\n## Targets")
    for method in ("rigless", "rigless, volume free"):
        against = {"LBS": FIGURES, "DQS": ("volume",)}
        for other, figures in against.items():
            lost, tied = [], 0
            measured = [(c, t, g) for c, t, _, g in results if method in g]
            for c, t, g in measured:
                outcome = {f: compare(g[method], g[other], f) for f in figures}
                tied += sum(v == 0 for v in outcome.values())
                if any(v < 0 for v in outcome.values()):
                    lost.append(f"{c} {t} ({', '.join(f for f, v in outcome.items() if v < 0)})")
            verdict = "not measured" if not measured else "holds" if not lost else "fails on " + "; ".join(lost)
            print(f"- {method} beats {other} on {', '.join(figures)} on every clip: {verdict} "
                  f"({len(measured)} clips, {tied} figures tied or not measured)")
    large = [(c, t, g) for c, t, n, g in results if n >= 14000 and g["rigless"]["frames"] >= 24]
    for method in ("rigless", "rigless, volume free", "rigless, one core"):
        rates = [g[method]["fps"] for _, _, g in large]
        verdict = "not measured" if not large else "holds" if min(rates) >= TARGET_FPS else "fails"
        listed = ", ".join(f"{c} {t} {rate:.0f}" for (c, t, _), rate in zip(large, rates))
        print(f"- {method} >= {TARGET_FPS:g} frames/s on the ~15k-vertex characters (clips of 24 frames or "
              f"more), by the clock: {verdict} ({listed})")
    if large:
        print("- rigless on two cores against one (the same frames): "
              + ", ".join(f"{c} {t} {g['rigless']['fps'] / g['rigless, one core']['fps']:.2f}x" for c, t, g in large))
    if failures:
        print("- not measured: " + "; ".join(failures))


if __name__ == "__main__":
    main()
