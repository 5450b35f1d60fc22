"""Feet on the ground in a motion clip: when a foot is planted, and whether the ground moves.

A foot is in contact while its ankle is near the clip's ground and slow (:func:`contacts`). A
game's in-place take (Mixamo's "in place" walks and runs) has no ground that stays: its root
stays put and each planted foot slides back under it, as on a treadmill; :func:`treadmill`
finds that and gives the travel the feet imply, so that a retarget plants them.
"""

import numpy as np
from scipy.ndimage import minimum_filter1d, uniform_filter1d

#: A foot is in contact while its ankle is this close to the clip's ground (fraction of the
#: clip's leg) ...
CONTACT_HEIGHT = 0.06
#: ... and slower than this (leg lengths per second).
CONTACT_SPEED = 0.6
#: Seconds either side of a frame over which the lower ankle's lowest height is its ground.
GROUND_WINDOW = 0.5
#: A contact over which the clip's root travels farther than this share of its leg is a step's
#: stance, and the body travels over it as far as the character's legs carry it (the BVH walks'
#: stances 0.59-0.69, CMU 131's 0.41-0.87; Michelle's dance sways 0.18 above shuffling feet).
PASS_OVER = 0.3
#: Contacts shorter than this (seconds) are not held.
MIN_CONTACT = 0.1
#: A clip walks in place when its root's level travel stays within this share of the travel its
#: sliding feet imply, over the whole clip (a hip swaying 0.4 legs over feet that slide 1.7) ...
TREADMILL_ROOT = 0.5
#: ... while its lower foot, near the ground, slides at a median of this many legs a second or
#: more (a planted foot's is near 0) ...
TREADMILL_SPEED = 0.3
#: ... one way: the mean of those velocities is at least this share of their mean length (a
#: dance's feet shuffle every way).
TREADMILL_HEADING = 0.7
#: Seconds over which the sliding feet's velocity is averaged.
TREADMILL_SMOOTHING = 0.1


def ground(heights, fps):
    """``(N,)`` the ground under ankles at ``heights (N,2)``: the lower one's lowest within
    :data:`GROUND_WINDOW` seconds, so a capture whose floor drifts keeps its later steps."""
    window = max(int(round(GROUND_WINDOW * fps)), 1)
    return minimum_filter1d(heights.min(axis=1), 2 * window + 1, mode="nearest")


def contacts(ankles, up, leg, fps):
    """``(N,2)`` bool: each ankle of ``ankles (N,2,3)`` (the clip's units, ``up (3,)``) within
    :data:`CONTACT_HEIGHT` of the clip's ``leg`` over the :func:`ground` (the Poser walk's floor
    rises 0.08 legs in 2.4 s) and slower than :data:`CONTACT_SPEED` legs a second at ``fps``;
    runs shorter than :data:`MIN_CONTACT` dropped."""
    heights = ankles @ up
    low = (heights - ground(heights, fps)[:, None]) < CONTACT_HEIGHT * leg
    speed = np.linalg.norm(np.gradient(ankles, axis=0), axis=2) * fps if len(ankles) > 1 else np.zeros(low.shape)
    contact = low & (speed < CONTACT_SPEED * leg)
    shortest = MIN_CONTACT * fps
    for f in range(2):
        for a, b in runs(contact[:, f]):
            if b - a < shortest:
                contact[a:b, f] = False
    return contact


def passed_over(contact, root, up, leg):
    """``(N,2)`` bool: the frames of each contact of ``contact (N,2)`` over which the clip's
    ``root (N,3)`` travels, across the ground ``up``, farther than :data:`PASS_OVER` of the
    clip's ``leg`` from where it was when the contact began: a step's stance, not a dance's
    sway above its feet."""
    out = np.zeros_like(contact)
    for f in range(2):
        for a, b in runs(contact[:, f]):
            moved = root[a:b] - root[a]
            out[a:b, f] = np.linalg.norm(moved - np.outer(moved @ up, up), axis=1).max() > PASS_OVER * leg
    return out


def treadmill(ankles, root, up, leg, fps):
    """``(N,3)`` the level travel that keeps an in-place clip's planted feet where they touch
    down, or None for a clip that is not one (see :data:`TREADMILL_ROOT`, :data:`TREADMILL_SPEED`,
    :data:`TREADMILL_HEADING`).

    Parameters
    ----------
    ankles : (N,2,3) float array
        The clip's ankles, its units.
    root : (N,3) float array
        The clip's root (between the hips).
    up : (3,) unit array
    leg, fps : float
        The clip's leg length (its units) and frame rate.

    The lower ankle, while near the ground (:data:`CONTACT_HEIGHT`), carries the ground's
    velocity, averaged over :data:`TREADMILL_SMOOTHING`; between such frames (a run's flight) it
    is interpolated. The travel is the integral of its opposite. (A run's stances, two or three
    frames at 24 fps, still slide 1-2 legs a second, over :data:`CONTACT_SPEED`: they are not
    held; one pace for the whole clip, the velocities' median, held half as many frames of the
    walks.)
    """
    if len(ankles) < 3:
        return None
    level = lambda x: x - np.multiply.outer(x @ up, up)   # noqa: E731 - the part across the ground
    heights = ankles @ up
    lower = np.argmin(heights, axis=1)
    frames = np.arange(len(ankles))
    low = heights[frames, lower] - ground(heights, fps) < CONTACT_HEIGHT * leg
    velocity = level(np.gradient(ankles, axis=0) * fps)[frames, lower]     # (N,3)
    if low.sum() < 3:
        return None
    sliding = velocity[low]
    speeds = np.linalg.norm(sliding, axis=1)
    heading = np.linalg.norm(sliding.mean(axis=0)) / max(float(speeds.mean()), 1e-300)
    if np.median(speeds) < TREADMILL_SPEED * leg or heading < TREADMILL_HEADING:
        return None
    ground_velocity = np.stack([np.interp(frames, frames[low], sliding[:, k]) for k in range(3)], axis=1)
    ground_velocity = uniform_filter1d(ground_velocity, max(int(round(TREADMILL_SMOOTHING * fps)), 1), axis=0,
                                       mode="nearest")
    steps = 0.5 * (ground_velocity[1:] + ground_velocity[:-1]) / fps
    travel = -np.vstack([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    swayed = np.linalg.norm(level(root - root[0]), axis=1).max()
    return travel if swayed <= TREADMILL_ROOT * np.linalg.norm(travel[-1]) else None


def runs(flags):
    """``[(start, stop)]`` of each run of true values in ``flags (N,)`` (stop exclusive)."""
    edges = np.diff(np.r_[0, np.asarray(flags, dtype=np.int8), 0])
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))
