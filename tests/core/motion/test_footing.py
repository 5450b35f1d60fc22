"""Feet on the ground in a clip (engine.core.motion.footing): an in-place take's treadmill."""

import numpy as np

from engine.core.motion.footing import treadmill

FPS, LEG, UP = 30.0, 1.0, np.array([0.0, 1.0, 0.0])


def strides(speed, seconds=3.0, travel=True):
    """``(ankles (N,2,3), root (N,3))`` of a walk at ``speed`` legs a second along +z: each foot
    planted for 0.6 of its 1 s cycle, swung forward the rest; ``travel=False`` takes the root's
    motion out of every joint, as a game's in-place take does."""
    t = np.arange(int(seconds * FPS)) / FPS
    root = np.stack([0.03 * np.sin(2 * np.pi * t), np.full_like(t, 0.9), speed * t], axis=1)
    ankles = np.empty((len(t), 2, 3))
    for foot, phase in enumerate((0.0, 0.5)):
        u = (t + phase) % 1.0
        cycle = np.floor(t + phase)
        swing = np.clip((u - 0.6) / 0.4, 0.0, 1.0)
        ankles[:, foot, 2] = speed * (cycle + 0.3 + swing) - speed * phase
        ankles[:, foot, 1] = 0.08 + 0.1 * np.sin(np.pi * swing)
        ankles[:, foot, 0] = 0.1 * (1 - 2 * foot)
    if not travel:
        level = root.copy()
        level[:, 1] = 0.0
        ankles, root = ankles - level[:, None], root - level
    return ankles, root


def test_an_in_place_walk_gets_the_travel_its_planted_feet_imply():
    speed = 1.2
    ankles, root = strides(speed, travel=False)
    travel = treadmill(ankles, root, UP, LEG, FPS)
    assert travel is not None
    planted = ankles + travel[:, None]
    moving = np.linalg.norm(np.diff(planted, axis=0), axis=2) * FPS
    stance = ankles[1:, :, 1] < 0.081
    assert np.median(moving[stance]) < 0.05 * speed                       # planted feet stay put
    np.testing.assert_allclose(travel[-1, 2] / (len(ankles) - 1) * FPS, speed, rtol=0.05)


def test_a_travelling_walk_or_feet_shuffling_in_place_have_no_treadmill():
    ankles, root = strides(1.2)
    assert treadmill(ankles, root, UP, LEG, FPS) is None
    rng = np.random.default_rng(3)
    shuffle = np.cumsum(rng.normal(0.0, 0.02, (90, 2, 3)), axis=0) * [1.0, 0.0, 1.0]
    shuffle[..., 1] = 0.08
    assert treadmill(shuffle, np.zeros((90, 3)) + [0, 0.9, 0], UP, LEG, FPS) is None
