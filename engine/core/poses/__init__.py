"""Poses: rigid :mod:`~engine.core.poses.transforms` of handles and their fractional powers
(axis-angle scaled by a weight, the paper's eq. 4), quaternion :mod:`~engine.core.poses.rotations`,
the example-pose :mod:`~engine.core.poses.library` and how its poses are blended in order
(:mod:`~engine.core.poses.blend`), point :mod:`~engine.core.poses.constraints`, and the
Hooke-Jeeves pose-space search that finds the weights of a drag
(:mod:`~engine.core.poses.posespace`, with its compiled loops in :mod:`~engine.core.poses.kernels`).
"""
