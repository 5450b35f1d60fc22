"""Shipped gaits plugin: a run (with a flight phase) and a two-footed hop, on walk's machinery.

Both build an :class:`engine.core.motion.gait.FootSchedule` and hand it to
:func:`engine.core.motion.gait.gait`, which places the feet on the ground, moves the body along the
route and deforms every frame exactly as :func:`engine.core.motion.gait.walk` does.
"""

import numpy as np

from engine.core.motion.animation import DEFAULT_FPS
from engine.core.motion.gait import FootSchedule, gait
from engine.errors import ArgumentError

NAME = "gaits"
VERSION = "1.0"


def run(deformer, left_foot, right_foot, steps=6, step_length=None, cadence=2.8, stance=0.35, lift=None,
        hang=None, slope_deg=0.0, fps=30.0, direction=(0.0, 0.0, 1.0), up=(0.0, 1.0, 0.0), path=None,
        root=None, mode="direct", library=None, energy=None, progress=None, cancel=None):
    """Run: feet take turns like a walk, but each is planted for less than half its cycle, so
    both are off the ground between steps and the body rises by ``hang`` in that flight.

    ``step_length`` defaults to 0.8 leg lengths, ``lift`` to 0.1 and ``hang`` to 0.05;
    ``stance`` is in (0, 0.5); ``cadence`` is steps per second. Other parameters as for
    :func:`engine.core.motion.gait.walk`. Returns an :class:`engine.core.motion.gait.Walk`.
    """
    _check_count(steps, "steps")
    if not 0.0 < stance < 0.5:
        raise ArgumentError("a run's stance must be in (0, 0.5): otherwise there is no flight phase",
                            code="walk_bad_stance")
    T = _period(cadence, "cadence")

    def schedule(leg):
        length = _length(step_length, 0.8 * leg, "step_length")
        return FootSchedule.alternating(steps, length, T, 2.0 * T * (1.0 - stance), 0.25 * T,
                                        hang=_length(hang, 0.05 * leg, "hang", zero=True))

    return gait(deformer, left_foot, right_foot, schedule, lift, slope_deg, fps, direction,
                up, None, path, root, mode, library, energy, progress, cancel)


def hop(deformer, left_foot, right_foot, hops=3, hop_length=None, rate=1.5, air=0.5, lift=None, hang=None,
        slope_deg=0.0, fps=30.0, direction=(0.0, 0.0, 1.0), up=(0.0, 1.0, 0.0), path=None, root=None,
        mode="direct", library=None, energy=None, progress=None, cancel=None):
    """Hop with both feet together: ``hops`` jumps of ``hop_length`` (default 0.5 leg lengths),
    ``rate`` per second, in the air for the fraction ``air`` of each; the body rises by
    ``hang`` (default 0.15 leg lengths) and the feet by ``lift`` (default 0.1) at the top.

    Other parameters as for :func:`engine.core.motion.gait.walk`. Returns an :class:`engine.core.motion.gait.Walk`.
    """
    _check_count(hops, "hops")
    if not 0.0 < air < 1.0:
        raise ArgumentError("air (fraction of a hop off the ground) must be in (0, 1)", code="walk_bad_stance")
    T = _period(rate, "rate")

    def schedule(leg):
        length = _length(hop_length, 0.5 * leg, "hop_length")
        delay = 0.25 * T
        jumps = [(delay + k * T, delay + k * T + air * T, k * length, (k + 1) * length) for k in range(hops)]
        return FootSchedule([list(jumps), list(jumps)], delay + (hops - 1) * T + air * T + 0.25 * T,
                            (hops + 2) * length, hang=_length(hang, 0.15 * leg, "hang", zero=True))

    return gait(deformer, left_foot, right_foot, schedule, lift, slope_deg, fps, direction, up, None, path,
                root, mode, library, energy, progress, cancel)


def register(api):
    api.motion("run")(run)
    api.motion("hop")(hop)


def _check_count(n, what):
    if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1):
        raise ArgumentError(f"{what} must be a positive integer", code="walk_bad_steps")


def _period(per_second, what):
    if not (isinstance(per_second, (int, float)) and np.isfinite(per_second) and per_second > 0):
        raise ArgumentError(f"{what} (per second) must be positive", code="walk_bad_cadence")
    return 1.0 / per_second


def _length(value, default, what, zero=False):
    value = default if value is None else value
    if not (isinstance(value, (int, float, np.floating)) and np.isfinite(value) and (value >= 0 if zero else value > 0)):
        raise ArgumentError(f"{what} must be a {'non-negative' if zero else 'positive'} length",
                            code="walk_bad_gait")
    return float(value)
