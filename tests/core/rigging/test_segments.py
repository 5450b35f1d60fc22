"""Legs of three rigid pieces (a low-poly game character's thigh, shin and shoe as boxes)."""

import numpy as np
import pytest

from engine import Deformer, rig_humanoid, walk
from engine.core.geometry.mesh import Mesh


def box(lo, hi, n=2):
    """A closed box from corner ``lo`` to ``hi``, each face an ``n x n`` grid of quads."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    g = np.linspace(0.0, 1.0, n + 1)
    index, faces = {}, []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for side in (0.0, 1.0):
            ids = np.empty((n + 1, n + 1), dtype=int)
            for i, a in enumerate(g):
                for j, b in enumerate(g):
                    p = np.empty(3)
                    p[[axis, u, v]] = side, a, b
                    ids[i, j] = index.setdefault(tuple(lo + p * (hi - lo)), len(index))
            quads = [(ids[i, j], ids[i + 1, j], ids[i + 1, j + 1], ids[i, j + 1]) for i in range(n) for j in range(n)]
            outward = (side == 1.0) != (axis == 1)          # (u, v) is right-handed about x and z only
            for a, b, c, d in quads:
                faces += [(a, b, c), (a, c, d)] if outward else [(a, c, b), (a, d, c)]
    return np.array(list(index)), np.array(faces)


def blocks(thigh=(0.15, 0.26)):
    """A chibi of boxes, 1 unit tall: per leg a thigh (``thigh``: bottom and top), a shin
    (0.04-0.19) and a shoe (0-0.12) overlapping at the knee and the ankle; hips, torso, head and
    T-posed arms."""
    pieces = []
    for s in (1, -1):
        x0, x1 = sorted((s * 0.03, s * 0.15))
        pieces += [box((x0, thigh[0], -0.06), (x1, thigh[1], 0.06)), box((x0 + 0.01 * s, 0.04, -0.05), (x1 - 0.01 * s, 0.19, 0.05)),
                   box((x0 - 0.01, 0.0, -0.08), (x1 + 0.01, 0.12, 0.10))]
        a0, a1 = sorted((s * 0.2, s * 0.62))
        pieces.append(box((a0, 0.36, -0.05), (a1, 0.44, 0.05)))
    pieces += [box((-0.18, 0.23, -0.09), (0.18, 0.30, 0.09)), box((-0.2, 0.28, -0.1), (0.2, 0.50, 0.1)),
               box((-0.2, 0.50, -0.18), (0.2, 1.0, 0.2), n=4)]
    offsets = np.cumsum([0] + [len(P) for P, _ in pieces])
    return Mesh(np.vstack([P for P, _ in pieces]), np.vstack([F + k for (_, F), k in zip(pieces, offsets)]))


@pytest.fixture(scope="module")
def blocky():
    return blocks()


def test_a_long_layer_over_two_pieces_is_no_leg_of_pieces():
    """A trouser leg from hip to shin over the shin and the shoe is stacked too, but spans most
    of the leg: it bends as a surface, with band handles."""
    trousers = blocks(thigh=(0.05, 0.26))
    rig = rig_humanoid(trousers)
    thigh = next(h for h in rig.handles if h.name == "left_thigh")
    assert (trousers.component_labels == trousers.component_labels[thigh.vertices[0]]).sum() > len(thigh.vertices)


def test_each_leg_piece_is_one_whole_rigid_handle_and_the_joints_sit_where_the_pieces_overlap(blocky):
    rig = rig_humanoid(blocky)
    shells = blocky.component_labels
    for side in ("left", "right"):
        for part in ("thigh", "shin", "foot"):
            handle = next(h for h in rig.handles if h.name == f"{side}_{part}")
            piece = np.unique(shells[handle.vertices])
            assert len(piece) == 1 and (shells == piece[0]).sum() == len(handle.vertices), handle.name
            assert np.all(handle.weights == 1.0)
        np.testing.assert_allclose(rig.joints[f"{side}_knee"][1], 0.5 * (0.15 + 0.19))
        np.testing.assert_allclose(rig.joints[f"{side}_ankle"][1], 0.5 * (0.04 + 0.12))
    np.testing.assert_allclose(rig.frame.front, (0, 0, 1))        # the shoes reach forward of the shins


def test_a_walk_turns_the_pieces_rigidly_about_the_joints(blocky):
    rig = rig_humanoid(blocky)
    d = Deformer(blocky, rig.handles)
    clip = walk(d, steps=4, refine=2, **{**rig.walk_options(), "library": rig.library(d.centers)})
    assert clip.max_strain <= 0.3 and clip.knee_flexion >= 30
    V = blocky.vertices
    for name in ("left_thigh", "left_shin", "right_foot"):
        ids = next(h for h in rig.handles if h.name == name).vertices
        rest = np.linalg.norm(V[ids][:, None] - V[ids][None], axis=2)
        moved = np.linalg.norm(clip.vertices[:, ids][:, :, None] - clip.vertices[:, ids][:, None], axis=3)
        assert np.abs(moved - rest).max() < 1e-5, name


def test_rivets_on_the_pieces_leave_the_legs_pieces_and_their_joints(blocky):
    """Small shells on a leg's boxes (rivets, buckles) counted as more pieces than three, and
    their vertices as leg not covered by pieces: the boxes were bent by band handles (a chibi
    with 50 tiny studs walked at strain 1.28)."""
    studs = [box(np.subtract(c, 0.006), np.add(c, 0.006)) for c in ([0.09, 0.2, 0.062], [-0.09, 0.1, 0.052], [0.09, 0.06, 0.102],
                                                   [-0.15, 0.22, 0.0], [0.16, 0.08, 0.0], [-0.04, 0.15, 0.052])]
    pieces = [(blocky.vertices, blocky.faces)] + studs
    offsets = np.cumsum([0] + [len(P) for P, _ in pieces])
    studded = Mesh(np.vstack([P for P, _ in pieces]), np.vstack([F + k for (_, F), k in zip(pieces, offsets)]))
    rig, bare = rig_humanoid(studded), rig_humanoid(blocky)
    for side in ("left", "right"):
        for joint in ("knee", "ankle"):
            np.testing.assert_allclose(rig.joints[f"{side}_{joint}"][1], bare.joints[f"{side}_{joint}"][1], atol=1e-9)
        for part in ("thigh", "shin", "foot"):
            name = f"{side}_{part}"
            held = next(h for h in rig.handles if h.name == name)
            assert set(next(h for h in bare.handles if h.name == name).vertices) <= set(held.vertices), name
