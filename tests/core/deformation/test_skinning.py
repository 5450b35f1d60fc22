import numpy as np
import scipy.sparse as sp
from scipy.spatial.transform import Rotation

from engine.core.motion.clips import Clip
from engine.core.geometry.sections import Slicer
from engine.core.geometry.shapes import tube
from engine.core.geometry.skin import Skin
from engine.core.deformation.skinning import clip_matrices, dual_quaternion, dual_quaternions, linear_blend


def _rigid(rotvec, t):
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    M[:3, 3] = t
    return M


def test_lbs_and_dqs_agree_for_a_single_rigid_joint():
    rng = np.random.default_rng(0)
    V = rng.normal(size=(50, 3))
    W = sp.csr_matrix(np.ones((50, 1)))
    M = _rigid([0.3, -1.2, 2.0], [0.5, -2.0, 1.0])[None]
    expected = V @ M[0, :3, :3].T + M[0, :3, 3]
    assert np.allclose(linear_blend(V, W, M), expected)
    assert np.allclose(dual_quaternion(V, W, M), expected)


def test_dqs_blends_the_short_way_round_whatever_the_quaternions_sign():
    # q and -q are one rotation: the blend must take the 20 degrees between +170 and -170
    # (through 180), and between +10 and -10 (through 0), whichever signs the quaternions get
    V = np.array([[1.0, 0.2, 0.3]])
    W = sp.csr_matrix([[0.5, 0.5]])
    for degrees, expected in ((170.0, [-1.0, -0.2, 0.3]), (10.0, [1.0, 0.2, 0.3])):
        M = np.stack([_rigid([0, 0, np.radians(degrees)], [0, 0, 0]),
                      _rigid([0, 0, np.radians(-degrees)], [0, 0, 0])])
        assert np.allclose(dual_quaternion(V, W, M), [expected])
    q = dual_quaternions(M)
    assert np.allclose(np.linalg.norm(q[:, :4], axis=1), 1.0)


def test_unweighted_vertices_stay_put_in_both():
    V = np.array([[1.0, 2.0, 3.0], [0.5, 0.0, 0.0]])
    W = sp.csr_matrix([[1.0], [0.0]])
    M = _rigid([0, 0, 1.0], [1.0, 0, 0])[None]
    for skinned in (linear_blend(V, W, M), dual_quaternion(V, W, M)):
        assert np.allclose(skinned[1], V[1])
        assert np.allclose(skinned[0], M[0, :3, :3] @ V[0] + M[0, :3, 3])


def test_frames_of_matrices_give_frames_of_positions():
    V = np.eye(3)
    W = sp.csr_matrix(np.ones((3, 1)))
    M = np.stack([_rigid([0, 0, a], [a, 0, 0]) for a in (0.0, 0.5, 1.0)])[:, None]
    assert linear_blend(V, W, M).shape == (3, 3, 3)
    assert np.allclose(linear_blend(V, W, M), dual_quaternion(V, W, M))


def test_dqs_keeps_a_half_turn_twist_section_where_lbs_collapses_it():
    mesh = tube(radius=0.1, height=1.0)
    V = mesh.vertices
    z = V[:, 2]
    # two joints along z with 50/50 weights in the middle band, blending linearly around z = 0
    top = np.clip((z + 0.1) / 0.2, 0.0, 1.0)
    W = sp.csr_matrix(np.stack([1.0 - top, top], axis=1))
    rest = Slicer(V, mesh.faces).section([0, 0, 1], 0.0).areas[0]
    for degrees in (90.0, 180.0):
        theta = np.radians(degrees)
        M = np.stack([np.eye(4), _rigid([0, 0, theta], [0, 0, 0])])
        lbs = Slicer(linear_blend(V, W, M), mesh.faces).section([0, 0, 1], 0.0).areas
        dqs = Slicer(dual_quaternion(V, W, M), mesh.faces).section([0, 0, 1], 0.0).areas
        shrink = abs(np.cos(theta / 2))
        assert abs(dqs[0] / rest - 1.0) < 0.02
        if degrees == 180.0:
            assert len(lbs) == 0 or abs(lbs[0]) / rest < 0.05    # collapsed to a point
        else:
            assert abs(lbs[0] / rest - shrink ** 2) < 0.05       # radius |cos(theta/2)|, area its square


def test_clip_matrices_carry_each_joint_motion_and_a_missing_joint_follows_its_parent():
    """A clip's rest is its file's bind pose: a mesh loaded in it moves by the clip's motion alone,
    one loaded in the node pose is taken back to the bind pose first."""
    bind = np.stack([np.eye(4), _rigid([0, 0, 0], [0, 1, 0]), _rigid([0, 0, 0], [0, 2, 0])])
    node = np.stack([_rigid([0, 0, 0.2], [0, 0, 0]), _rigid([0, 0, 0.2], [0, 1, 0]), _rigid([0, 0, 0.2], [0, 2, 0])])
    rest_R = bind[:2, :3, :3]
    rest_P = bind[:2, :3, 3]
    turn = Rotation.from_rotvec([0, 0, 0.5]).as_matrix()
    rotations = np.stack([rest_R, np.stack([rest_R[0], turn @ rest_R[1]])])        # frame 1: the arm turns
    positions = np.stack([rest_P, rest_P])
    clip = Clip(["root", "arm"], np.array([-1, 0]), 24.0, positions, rotations, rest_P, rest_R, np.array([0, 1, 0.0]))
    about_arm = np.eye(4)
    about_arm[:3, :3] = turn
    about_arm[:3, 3] = rest_P[1] - turn @ rest_P[1]
    for pose, rest in (("bind", bind), ("node", node)):
        skin = Skin(["root", "arm", "hand"], np.array([-1, 0, 1]), bind, node, sp.csr_matrix(np.eye(3)), pose=pose)
        M = clip_matrices(skin, clip)
        assert np.allclose(M[0], bind @ np.linalg.inv(rest))                       # at rest: the bind pose
        assert np.allclose(M[1, 1], about_arm @ bind[1] @ np.linalg.inv(rest[1]))
        assert np.allclose(M[1, 2], about_arm @ bind[2] @ np.linalg.inv(rest[2]))   # the hand rides the arm
        assert np.allclose(M[1, 0], M[0, 0])
